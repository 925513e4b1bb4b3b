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

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from sim.layouts import EAST, NORTH, SOUTH, WEST, Layout, left_of, load_layout, right_of

from .hmm import forward, forward_backward, viterbi

DIRECTIONS = (NORTH, EAST, SOUTH, WEST)
_HEADING = {NORTH: math.pi / 2, EAST: 0.0, SOUTH: -math.pi / 2, WEST: math.pi}


def wall_symbol(layout: Layout, cell) -> int:
    """The true 4-bit symbol of a cell: bit d set when direction d (N, E, S, W) is a wall."""
    return sum(1 << i for i, d in enumerate(DIRECTIONS) if layout.step(cell, d) == tuple(cell))


def read_symbol(obs: np.ndarray, cell_size: float = 1.0, threshold: float = 0.75) -> int:
    """The 4-bit symbol from a ``Maze-v0`` observation ``[x, y, vx, vy, yaw, ranges…]``."""
    yaw, ranges = float(obs[4]), np.asarray(obs[5:])
    n = ranges.size
    if n == 0:
        raise ValueError(f"obs must hold at least one range after [x, y, vx, vy, yaw], got {len(obs)} values")
    bits = 0
    for i, d in enumerate(DIRECTIONS):
        k = int(round((_HEADING[d] - yaw) / (2 * math.pi / n))) % n
        if ranges[k] < threshold * cell_size:
            bits |= 1 << i
    return bits


def sensor_matrix(layout: Layout, flip: float) -> np.ndarray:
    """``B[s, o]`` = Π_d (1 − flip if bit d of o matches cell s, else flip)."""
    if not 0.0 <= flip < 0.5:
        raise ValueError(f"flip must be in [0, 0.5), got {flip!r}")
    symbols = np.arange(16)
    B = np.empty((layout.n_free, 16))
    for cell in layout.free_cells:
        diff = symbols ^ wall_symbol(layout, cell)
        n_wrong = np.array([bin(v).count("1") for v in diff])
        B[layout.cell_index(cell)] = (1 - flip) ** (4 - n_wrong) * flip**n_wrong
    return B


def transition_matrix(layout: Layout, action: int, slip: float) -> np.ndarray:
    """``A[s, s']`` for one commanded action (no absorbing goal: the walk goes on)."""
    K = layout.n_free
    A = np.zeros((K, K))
    for cell in layout.free_cells:
        s = layout.cell_index(cell)
        if action == 0:
            A[s, s] = 1.0
            continue
        for move, p in ((action, 1 - slip), (left_of(action), slip / 2), (right_of(action), slip / 2)):
            A[s, layout.cell_index(layout.step(cell, move))] += p
    return A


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
    A = np.stack([per_action[a] for a in actions]) if actions else np.eye(lay.n_free)[None]
    pi = np.full(lay.n_free, 1.0 / lay.n_free)
    alpha, loglik = forward(pi, A, B, symbols)
    gamma, _ = forward_backward(pi, A, B, symbols)
    path, _ = viterbi(pi, A, B, symbols)
    return Localization(lay, np.array(cells), symbols, np.array(actions), alpha, gamma, path, loglik)


def belief_image(layout: Layout, belief: np.ndarray, true_cell: int | None = None, scale: int = 12) -> np.ndarray:
    """An RGB picture of a belief over the free cells: walls grey, belief white → red, the truth outlined."""
    if np.shape(belief) != (layout.n_free,):
        raise ValueError(f"belief must have one entry per free cell, shape ({layout.n_free},), got {np.shape(belief)}")
    img = np.full((layout.rows, layout.cols, 3), 70, dtype=np.uint8)
    b = belief / belief.max() if belief.max() > 0 else belief
    for cell in layout.free_cells:
        v = b[layout.cell_index(cell)]
        img[cell] = (255, int(255 * (1 - v)), int(255 * (1 - v)))
    img = np.kron(img, np.ones((scale, scale, 1), dtype=np.uint8))
    if true_cell is not None:  # outline the true cell, a border of scale/6 pixels
        r, c = layout.free_cells[true_cell]
        w = max(1, scale // 6)
        top, left = r * scale, c * scale
        for sl in (np.s_[top:top + scale, left:left + w], np.s_[top:top + scale, left + scale - w:left + scale],
                   np.s_[top:top + w, left:left + scale], np.s_[top + scale - w:top + scale, left:left + scale]):
            img[sl] = (0, 90, 255)
    return img
