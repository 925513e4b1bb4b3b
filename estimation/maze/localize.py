"""Grid localisation of the maze robot with an HMM.

The hidden state is the robot's cell. Each step the robot reads its rangefinders;
the reading looking north, east, south and west (picked by the robot's yaw) says
*wall* when it is shorter than 0.75 of a cell — four bits, one symbol in 0..15. The
sensor-error model flips each bit with probability ``flip`` (and the walk injects
exactly such flips, seeded, into MuJoCo's exact readings). The transition model
follows the commanded action and the slip: the intended move with probability
1 − slip, each side with slip/2, a wall keeping the robot in place — one matrix per
step, so ``A`` is time-varying ``(T−1, K, K)``.

``forward`` localises online, ``forward_backward`` smooths, ``viterbi`` gives the most
likely path; :func:`localize` runs a seeded random walk in MuJoCo and scores all three
against the true cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from sim.layouts import Layout, load_layout
# the maze's cell-level models live with the maze; the HMM names them here too
from sim.maze_model import (DIRECTIONS, belief_image, read_symbol, sensor_matrix,  # noqa: F401
                            transition_matrix, wall_symbol)

from ..hmm import forward, forward_backward, viterbi

@dataclass
class Localization:
    layout: Layout
    cells: np.ndarray  # (T,) true cell index
    symbols: np.ndarray  # (T,) observed symbols
    actions: np.ndarray  # (T-1,) commanded actions
    alpha: np.ndarray  # (T, K) filtered beliefs
    gamma: np.ndarray  # (T, K) smoothed beliefs
    path: np.ndarray  # (T,) Viterbi path
    loglik: float

    def accuracy(self, skip: int = 0) -> dict[str, float]:
        """Share of the steps after the first ``skip`` on which each method picks the true cell."""
        if not 0 <= skip < len(self.cells):
            raise ValueError(f"skip must be in [0, {len(self.cells) - 1}] for a walk of {len(self.cells)} cells, "
                             f"got {skip}")
        c = self.cells[skip:]
        return {"forward (filtering)": float(np.mean(self.alpha[skip:].argmax(axis=1) == c)),
                "forward-backward (smoothing)": float(np.mean(self.gamma[skip:].argmax(axis=1) == c)),
                "viterbi (most likely path)": float(np.mean(self.path[skip:] == c))}

    def table(self, skip: int = 10) -> str:
        skip = min(skip, len(self.cells) // 2)  # a short walk: its second half
        full, late = self.accuracy(), self.accuracy(skip)
        rows = [f"| method | accuracy, all {len(self.cells)} steps | after the first {skip} |", "|---|---:|---:|"]
        for k in full:
            rows.append(f"| {k} | {100 * full[k]:.0f}% | {100 * late[k]:.0f}% |")
        return "\n".join(rows)


def localize(layout: str | Layout, *, slip: float, flip: float, steps: int, seed: int,
             env: gym.Env | None = None, progress: bool = False) -> Localization:
    """A seeded random walk of ``steps`` moves in ``Maze-v0``, then filtering, smoothing and Viterbi.

    Every knob is required: ``testbed localize`` takes its defaults from one place, its config."""
    lay = load_layout(layout)
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    rng = np.random.default_rng(seed)
    env = env if env is not None else gym.make("testbed/Maze-v0", layout=lay, slip=slip)
    start = lay.free_cells[int(rng.integers(lay.n_free))]
    obs, info = env.reset(seed=seed, options={"start": start})
    cells, readings, actions = [lay.cell_index(info["cell"])], [read_symbol(obs, lay.cell_size)], []
    for _ in tqdm(range(steps), unit="move", leave=False, disable=not progress, mininterval=0.5):
        a = int(rng.integers(1, 5))
        obs, _, _, _, info = env.step(a)  # the goal does not stop the walk: localisation ignores rewards
        actions.append(a)
        cells.append(lay.cell_index(info["cell"]))
        readings.append(read_symbol(obs, lay.cell_size))
    flips = rng.random((len(readings), 4)) < flip
    symbols = np.array(readings) ^ (flips @ (1 << np.arange(4)))
    B = sensor_matrix(lay, flip)
    per_action = {a: transition_matrix(lay, a, slip) for a in set(actions)}  # four matrices, not one a step
    A = np.stack([per_action[a] for a in actions])  # steps >= 1: at least one move
    pi = np.full(lay.n_free, 1.0 / lay.n_free)
    alpha, loglik = forward(pi, A, B, symbols)
    gamma, _ = forward_backward(pi, A, B, symbols)
    path, _ = viterbi(pi, A, B, symbols)
    return Localization(lay, np.array(cells), symbols, np.array(actions), alpha, gamma, path, loglik)


