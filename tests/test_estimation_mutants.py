"""estimation's maze localisation, cart comparison, recordings and maze comparison by hand: the
results' numbers worked out from their definitions, boundaries and exact messages
(tests/MUTANTS.md: the mutants these kill)."""

import re
import threading

import numpy as np
import pytest

import sim  # noqa: F401
from estimation.hmm import forward, forward_backward, viterbi
from estimation.maze.localize import Localization, localize
from sim.layouts import parse_layout
from sim.maze_model import sensor_matrix, transition_matrix, wall_symbol

# -- estimation/maze/localize.py -------------------------------------------------------------

#: 3×3 with a centre wall, 2 m cells: a reading of 1.4 m is a wall (< 0.75 · 2), 1.6 m is open;
#: with the default 1 m cell both would be open
GRID = parse_layout("S..\n.#.\n..G", name="g", cell_size=2.0)


class ScriptedMaze:
    """Maze-v0's interface without MuJoCo: moves exactly as commanded (no slip), yaw 0, and ranges
    (E, N, W, S at yaw 0) that say the cell's walls. Each step advances ``clock`` by 0.1 s."""

    def __init__(self, lay):
        self.lay, self.cell, self.resets, self.clock = lay, None, [], 0.0

    def _obs(self):
        sym = wall_symbol(self.lay, self.cell)  # bits N, E, S, W
        wall = [bool(sym >> i & 1) for i in range(4)]
        ranges = [1.4 if w else 1.6 for w in (wall[1], wall[0], wall[3], wall[2])]
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, *ranges])

    def reset(self, *, seed, options):
        self.resets.append((seed, options))
        self.cell = tuple(options["start"])
        return self._obs(), {"cell": self.cell}

    def step(self, a):
        self.clock += 0.1
        self.cell = self.lay.step(self.cell, a)
        return self._obs(), -1.0, False, False, {"cell": self.cell}


def hand_walk(lay, steps, seed, flip):
    """localize's draws replayed from the same seed: start, actions, then the bit flips."""
    rng = np.random.default_rng(seed)
    cell = lay.free_cells[int(rng.integers(lay.n_free))]
    start, cells, actions = cell, [cell], []
    for _ in range(steps):
        a = int(rng.integers(1, 5))
        cell = lay.step(cell, a)
        actions.append(a)
        cells.append(cell)
    flips = rng.random((steps + 1, 4)) < flip
    symbols = np.array([wall_symbol(lay, c) for c in cells]) ^ (flips @ np.array([1, 2, 4, 8]))
    return start, [lay.cell_index(c) for c in cells], actions, symbols


def test_localize_on_a_scripted_walk_is_the_hmm_of_its_draws():
    env = ScriptedMaze(GRID)
    r = localize(GRID, slip=0.2, flip=0.1, steps=12, seed=3, env=env)
    start, cells, actions, symbols = hand_walk(GRID, 12, 3, 0.1)
    assert env.resets == [(3, {"start": start})]
    assert r.layout is GRID and r.cells.tolist() == cells and r.actions.tolist() == actions
    assert r.symbols.tolist() == symbols.tolist()
    assert sorted(set(actions)) == [1, 2, 3, 4] and len(set(cells)) > 3  # every move drawn, a real walk
    true = [wall_symbol(GRID, GRID.free_cells[c]) for c in cells]
    assert 0 < np.count_nonzero(symbols != np.array(true)) < 13  # some readings flipped, not all
    # the HMM by hand: uniform prior over the 8 cells, one transition matrix per commanded move
    pi = np.full(8, 1 / 8)
    A = np.stack([transition_matrix(GRID, a, 0.2) for a in actions])
    B = sensor_matrix(GRID, 0.1)
    alpha, ll = forward(pi, A, B, symbols)
    np.testing.assert_array_equal(r.alpha, alpha)
    assert r.loglik == ll
    np.testing.assert_array_equal(r.gamma, forward_backward(pi, A, B, symbols)[0])
    np.testing.assert_array_equal(r.path, viterbi(pi, A, B, symbols)[0])


def test_localize_without_flips_reads_the_walls_and_one_step_is_enough():
    env = ScriptedMaze(GRID)
    r = localize(GRID, slip=0.0, flip=0.0, steps=1, seed=5, env=env)
    start, cells, actions, _ = hand_walk(GRID, 1, 5, 0.0)
    assert r.cells.tolist() == cells and r.actions.tolist() == actions and r.alpha.shape == (2, 8)
    assert r.symbols.tolist() == [wall_symbol(GRID, GRID.free_cells[c]) for c in cells]
    with pytest.raises(ValueError, match=re.escape("steps must be >= 1, got 0")):
        localize(GRID, slip=0.0, flip=0.0, steps=0, seed=5, env=env)


def test_localize_builds_maze_v0_with_the_layout_and_slip(monkeypatch):
    # no env given: Maze-v0 is made with the walk's layout and slip
    made = []

    def make(*args, **kwargs):
        made.append((args, kwargs))
        return ScriptedMaze(kwargs["layout"])

    monkeypatch.setattr("gymnasium.make", make)
    r = localize(GRID, slip=0.2, flip=0.0, steps=3, seed=0)
    assert made == [(("testbed/Maze-v0",), {"layout": GRID, "slip": 0.2})]
    assert r.cells.tolist() == hand_walk(GRID, 3, 0, 0.0)[1]


def test_localize_progress_bar(capsys, monkeypatch):
    env = ScriptedMaze(GRID)
    localize(GRID, slip=0.2, flip=0.1, steps=30, seed=3, env=env)
    assert capsys.readouterr().err == ""
    # tqdm's clock is the walk's (0.1 s a move), no monitor thread, a lock of its own
    monkeypatch.setattr("tqdm.std.time", lambda: env.clock)
    monkeypatch.setattr("tqdm.std.tqdm.monitor_interval", 0)
    monkeypatch.setattr("tqdm.std.tqdm._lock", threading.RLock(), raising=False)
    localize(GRID, slip=0.2, flip=0.1, steps=30, seed=3, env=env, progress=True)
    err = capsys.readouterr().err
    assert "move/s]" in err and not err.endswith("\n")  # counted in moves; cleared at the end
    drawn = [int(n) for n in re.findall(r"(\d+)/30 ", err)]
    assert drawn[0] == 0 and drawn[-1] >= 25 and set(np.diff(drawn)) <= {5, 6}  # every half second of the walk


def toy(cells, alpha_top, gamma_top, path):
    """A Localization whose beliefs put their mass on the given cells."""
    T, K = len(cells), 4
    alpha, gamma = np.full((T, K), 0.1), np.full((T, K), 0.1)
    alpha[np.arange(T), alpha_top] = 0.7
    gamma[np.arange(T), gamma_top] = 0.7
    return Localization(GRID, np.array(cells), np.zeros(T, int), np.ones(T - 1, int), alpha, gamma,
                        np.array(path), -3.0)


def test_accuracy_and_its_skip_boundaries():
    r = toy([0, 1, 2, 3], [0, 1, 0, 3], [0, 0, 2, 3], [1, 1, 2, 3])
    assert r.accuracy() == {"forward (filtering)": 0.75, "forward-backward (smoothing)": 0.75,
                            "viterbi (most likely path)": 0.75}
    # after the first: filter 1, 0, 3 vs 1, 2, 3 → 2/3; smoother 0, 2, 3 → 2/3; Viterbi 1, 2, 3 → 1
    assert r.accuracy(1) == {"forward (filtering)": 2 / 3, "forward-backward (smoothing)": 2 / 3,
                             "viterbi (most likely path)": 1.0}
    assert r.accuracy(3) == {"forward (filtering)": 1.0, "forward-backward (smoothing)": 1.0,
                             "viterbi (most likely path)": 1.0}  # the last step alone
    for bad in (4, -1):
        with pytest.raises(ValueError, match=re.escape(
                f"skip must be in [0, 3] for a walk of 4 cells, got {bad}")):
            r.accuracy(bad)


def test_table_caps_the_skip_at_half_the_walk():
    r = toy([0, 1, 2, 3, 0, 1], [0, 1, 0, 3, 0, 2], [0, 0, 2, 3, 0, 1], [1, 1, 2, 3, 0, 1])
    # skip 10 → 6 // 2 = 3; filter 4/6 = 67%, then 0, 2 vs 0, 1 (and 3 right) → 2/3; smoother 5/6, 3/3
    assert r.table() == "\n".join([
        "| method | accuracy, all 6 steps | after the first 3 |", "|---|---:|---:|",
        "| forward (filtering) | 67% | 67% |",
        "| forward-backward (smoothing) | 83% | 100% |",
        "| viterbi (most likely path) | 83% | 100% |"])
    assert r.table(skip=1).splitlines()[0] == "| method | accuracy, all 6 steps | after the first 1 |"
    assert r.table(skip=1).splitlines()[2] == "| forward (filtering) | 67% | 60% |"  # 3 of 5
    long = toy([0] * 24, [0] * 24, [0] * 24, [0] * 24)  # 24 // 2 = 12 > 10: the default skip itself
    assert long.table().splitlines()[0] == "| method | accuracy, all 24 steps | after the first 10 |"
