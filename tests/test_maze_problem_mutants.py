"""estimation/maze/problem.py by hand: the setup's defaults and sensors, open_moves' beams and
boundaries, and walk's moves, kidnaps and records on a scripted environment whose readings are
set by hand (tests/MUTANTS.md: the mutants these kill)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

import sim  # noqa: F401
from estimation.maze.problem import WALKS, MazeSetup, Walk, open_moves, walk
from estimation.maze.range_models import BeamModel, LikelihoodField
from sim.layouts import load_layout


@pytest.fixture(scope="module")
def grid():
    return MazeSetup("grid3x3")


def test_the_setup_builds_maze_v0_with_its_defaults(grid):
    assert grid.layout == "grid3x3" and grid.slip == 0.2
    assert grid.noise == {"sigma_hit": 0.05, "p_short": 0.02, "p_max": 0.02, "p_rand": 0.02}
    assert grid.model_noise == {"sigma_hit": 0.15, "p_short": 0.05, "p_max": 0.02, "p_rand": 0.05}
    raw = grid.env.unwrapped
    assert grid.env.spec.id == "testbed/Maze-v0" and raw.layout.name == "grid3x3" and raw.slip == 0.2
    n = raw.range_noise
    assert (n.sigma_hit, n.p_short, n.p_max, n.p_rand, n.lambda_short) == (0.05, 0.02, 0.02, 0.02, 1.0)
    assert grid.lay.name == "grid3x3" and grid.lay.n_free == 8
    assert grid.walls.layout.name == "grid3x3"
    assert grid.table.table.shape == (30, 30, 180)


def test_the_setup_has_no_time_limit():
    """A walk or a navigation run is as long as its caller says: no truncation at Maze-v0's 200.
    (A setup of its own: mutmut runs a mutant of __post_init__ only with the tests that build one.)"""
    setup = MazeSetup("grid3x3")
    setup.env.reset(seed=0, options={"start": (0, 0)})
    for _ in range(201):
        _, _, terminated, truncated, _ = setup.env.step(0)
        assert not terminated and not truncated
    assert setup.env.spec.max_episode_steps is None


def test_a_given_env_is_used_and_read(grid):
    import gymnasium as gym
    env = gym.make("testbed/Maze-v0", layout="grid3x3", max_episode_steps=-1)
    s = MazeSetup("grid3x3", env=env)
    assert s.env is env and s.table.table.shape == (30, 30, 180)
    w = walk(s, steps=2, seed=4)
    assert w.poses.shape == (3, 3)


def test_the_sensors_score_with_the_model_noise(grid):
    beam = grid.sensor("beam")
    assert isinstance(beam, BeamModel) and beam.table is grid.table and beam.walls is grid.walls
    n = beam.noise
    assert (n.sigma_hit, n.p_short, n.p_max, n.p_rand, n.lambda_short) == (0.15, 0.05, 0.02, 0.05, 1.0)
    assert n.z_max == grid.walls.range_max
    field = grid.sensor("likelihood-field")
    assert isinstance(field, LikelihoodField) and field.walls is grid.walls and field.sigma_hit == 0.15
    with pytest.raises(ValueError) as e:
        grid.sensor("lidar")
    assert str(e.value) == "sensor model must be one of beam, likelihood-field, got 'lidar'"


def _obs(ranges, yaw=0.0):
    return np.array([9.0, 9.0, 0.0, 0.0, yaw, *ranges])


def test_open_moves_by_hand():
    # four beams at yaw 0 point east, north, west, south
    assert open_moves(_obs([1.0, 0.2, 0.75, 0.8]), 1.0) == [2, 3]  # west's 0.75 is not more than 0.75
    assert open_moves(_obs([0.76, 0.76, 0.76, 0.76]), 1.0) == [1, 2, 3, 4]
    assert open_moves(_obs([0.75, 0.75, 0.75, 0.75]), 1.0) == []
    # the threshold is a share of the cell: 1.5 m of a 2 m cell
    assert open_moves(_obs([1.5, 1.51, 0.2, 3.0]), 2.0) == [1, 3]
    assert open_moves(_obs([1.0, 0.2, 0.75, 0.8]), 1.0, threshold=0.5) == [2, 3, 4]
    assert open_moves(_obs([1.0, 0.2, 0.75, 0.8]), 1.0, threshold=0.9) == [2]
    # turned a quarter left, beam 0 points north, beam 1 west, beam 2 south, beam 3 east
    assert open_moves(_obs([1.0, 0.2, 0.3, 0.4], yaw=0.5 * math.pi), 1.0) == [1]
    assert open_moves(_obs([0.1, 1.0, 0.3, 0.4], yaw=0.5 * math.pi), 1.0) == [4]
    assert open_moves(_obs([0.1, 0.2, 1.0, 0.4], yaw=0.5 * math.pi), 1.0) == [3]
    assert open_moves(_obs([0.1, 0.2, 0.3, 1.0], yaw=0.5 * math.pi), 1.0) == [2]
    # the nearest beam, rounded: at yaw -0.9 north is 1.57 beams round (beam 2), east 0.57 (beam 1)
    assert open_moves(_obs([0.1, 0.2, 1.0, 0.1], yaw=-0.9), 1.0) == [1]
    assert open_moves(_obs([0.1, 1.0, 0.1, 0.1], yaw=-0.9), 1.0) == [2]
    # eight beams, 45 degrees apart: north is beam 2, west 4, south 6
    eight = [0.1] * 8
    eight[2], eight[6], eight[1] = 1.0, 1.0, 1.0
    assert open_moves(_obs(eight), 1.0) == [1, 3]
    # one beam sees every direction
    assert open_moves(_obs([1.0]), 1.0) == [1, 2, 3, 4]


def test_open_moves_needs_a_range():
    with pytest.raises(ValueError) as e:
        open_moves(np.zeros(5), 1.0)
    assert str(e.value) == "obs must hold at least one range after [x, y, vx, vy, yaw], got 5 values"


class Scripted:
    """An environment on ``lay`` whose four beams (east, north, west, south, yaw ``0.01 * cell``)
    read 1.6 m where the grid is open and 1.2 m at a wall (2 m cells: open is more than 1.5 m),
    or 1.2 m everywhere with ``blind``; it logs every call."""

    def __init__(self, lay, blind=False):
        self.lay, self.blind, self.calls = lay, blind, []

    def _obs(self):
        x, y = self.lay.cell_to_world(self.cell)
        yaw = 0.01 * self.lay.cell_index(self.cell)
        ranges = [1.2 if self.blind or self.lay.step(self.cell, a) == self.cell else 1.6 for a in (2, 1, 4, 3)]
        return np.array([x, y, 7.0, 8.0, yaw, *ranges])

    def reset(self, *, seed=None, options=None):
        self.calls.append(("reset", seed, tuple(options["start"])))
        self.cell = tuple(options["start"])
        return self._obs(), {"cell": self.cell}

    def step(self, a):
        self.calls.append(("step", a))
        self.cell = self.lay.step(self.cell, a) if a else self.cell
        return self._obs(), -1.0, False, False, {"cell": self.cell}


@pytest.fixture
def scripted():
    lay = load_layout("grid3x3", cell_size=2.0)
    env = Scripted(lay)
    return SimpleNamespace(lay=lay, env=env), env


def test_the_walk_records_poses_ranges_cells_and_moves(scripted):
    setup, env = scripted
    lay = setup.lay
    w = walk(setup, steps=6, seed=5)
    rng = np.random.default_rng(5)
    cell = lay.free_cells[int(rng.integers(8))]
    assert env.calls[0] == ("reset", 5, cell)
    want_cells, want_moves = [cell], []
    for _ in range(6):
        moves = [a for a in (1, 2, 3, 4) if lay.step(cell, a) != cell]
        a = moves[int(rng.integers(len(moves)))]
        cell = lay.step(cell, a)
        want_moves.append(a)
        want_cells.append(cell)
    assert env.calls[1:] == [("step", a) for a in want_moves]
    assert w.actions.tolist() == want_moves and w.actions.dtype == np.int64
    assert w.cells.tolist() == [lay.cell_index(c) for c in want_cells]
    xy = np.array([lay.cell_to_world(c) for c in want_cells])
    yaw = 0.01 * w.cells
    np.testing.assert_array_equal(w.poses, np.column_stack([xy, yaw]))
    assert w.ranges.shape == (7, 4) and set(np.unique(w.ranges)) == {1.2, 1.6}
    assert w.ranges[0].tolist() == [1.2 if lay.step(want_cells[0], a) == want_cells[0] else 1.6 for a in (2, 1, 4, 3)]
    assert w.kidnap is None and w.cell_size == 2.0 and w.steps == 6


def test_a_walk_of_no_steps_is_its_start(scripted):
    setup, env = scripted
    w = walk(setup, steps=0, seed=1)
    assert env.calls == [("reset", 1, setup.lay.free_cells[int(np.random.default_rng(1).integers(8))])]
    assert w.poses.shape == (1, 3) and w.ranges.shape == (1, 4) and w.cells.shape == (1,)
    assert w.actions.shape == (0,) and w.actions.dtype == np.int64 and w.steps == 0


def test_the_uniform_walk_draws_any_of_the_four(scripted):
    setup, _env = scripted
    w = walk(setup, steps=40, seed=2, policy="uniform")
    rng = np.random.default_rng(2)
    rng.integers(8)
    assert w.actions.tolist() == [int(rng.integers(1, 5)) for _ in range(40)]
    assert set(w.actions.tolist()) == {1, 2, 3, 4}


def test_a_walk_that_sees_no_opening_draws_any_of_the_four():
    lay = load_layout("grid3x3", cell_size=2.0)
    env = Scripted(lay, blind=True)
    w = walk(SimpleNamespace(lay=lay, env=env), steps=40, seed=3)
    rng = np.random.default_rng(3)
    rng.integers(8)
    assert w.actions.tolist() == [int(rng.integers(1, 5)) for _ in range(40)]


def test_the_kidnap_and_the_chooser_by_hand(scripted):
    setup, env = scripted
    lay = setup.lay
    seen = []

    def choose(t, obs, info):
        seen.append((t, obs.copy(), info["cell"]))
        return np.float64(2.0) if t < 2 else np.int64(3)

    w = walk(setup, steps=5, seed=4, kidnap=3, choose=choose)
    rng = np.random.default_rng(4)
    start = lay.free_cells[int(rng.integers(8))]
    assert start == (2, 0)  # then east to (2, 1), (2, 2), carried off after move 2
    others = [(0, 0), (0, 1), (1, 0)]  # more than two cells from (2, 2)
    there = others[int(rng.integers(3))]
    assert there == (1, 0)
    assert env.calls == [("reset", 4, (2, 0)), ("step", 2), ("step", 2), ("reset", None, (1, 0)), ("step", 3),
                         ("step", 3)]
    assert w.actions.tolist() == [2, 2, 0, 3, 3] and w.actions.dtype == np.int64
    path = [(2, 0), (2, 1), (2, 2), (1, 0), (2, 0), (2, 0)]  # south of (2, 0) is the outer wall
    assert w.cells.tolist() == [lay.cell_index(c) for c in path]
    assert w.kidnap == 3 and w.cell_size == 2.0
    # called at every move but the kidnap's, with the last step's observation and info
    assert [t for t, _, _ in seen] == [0, 1, 3, 4]
    assert [c for _, _, c in seen] == [(2, 0), (2, 1), (1, 0), (2, 0)]
    for t, obs, _ in seen:
        np.testing.assert_array_equal(obs[[0, 1, 4]], w.poses[t])
        np.testing.assert_array_equal(obs[5:], w.ranges[t])


def test_the_kidnap_goes_more_than_two_cells(scripted):
    setup, env = scripted
    lay = setup.lay
    for seed in range(30):
        env.calls.clear()
        w = walk(setup, steps=1, seed=seed, kidnap=1)
        rng = np.random.default_rng(seed)
        a = lay.free_cells[int(rng.integers(8))]
        others = [c for c in lay.free_cells if abs(c[0] - a[0]) + abs(c[1] - a[1]) > 2]
        b = others[int(rng.integers(len(others)))]
        assert env.calls == [("reset", seed, a), ("reset", None, b)]
        assert w.actions.tolist() == [0] and w.cells.tolist() == [lay.cell_index(a), lay.cell_index(b)]
    # from a corner the far cells are the two beside the opposite corner and that corner itself
    hits = set()
    for seed in range(60):
        if lay.free_cells[int(np.random.default_rng(seed).integers(8))] == (0, 0):
            hits.add(lay.free_cells[walk(setup, steps=1, seed=seed, kidnap=1).cells[1]])
    assert hits == {(1, 2), (2, 1), (2, 2)}


def test_a_kidnap_past_the_walk_never_happens(scripted):
    setup, env = scripted
    w = walk(setup, steps=3, seed=0, kidnap=4)
    assert [c[0] for c in env.calls] == ["reset", "step", "step", "step"] and 0 not in w.actions


def test_the_walk_refusals(scripted):
    setup, _ = scripted
    assert WALKS == ("open", "uniform")
    with pytest.raises(ValueError) as e:
        walk(setup, steps=3, seed=0, policy="greedy")
    assert str(e.value) == "policy must be one of open, uniform, got 'greedy'"
    with pytest.raises(ValueError) as e:
        walk(setup, steps=-1, seed=0)
    assert str(e.value) == "steps must be >= 0, got -1"


def test_walk_defaults_and_an_env_of_its_own(scripted):
    setup, env = scripted
    other = Scripted(setup.lay)
    w = walk(setup, steps=2, seed=0, env=other)
    assert env.calls == [] and len(other.calls) == 3 and w.steps == 2
    v = Walk(np.zeros((1, 3)), np.zeros(0, dtype=np.int64), np.zeros((1, 8)), np.zeros(1, dtype=np.int64))
    assert v.kidnap is None and v.cell_size == 1.0 and v.steps == 0
