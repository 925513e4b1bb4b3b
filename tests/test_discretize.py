"""Discretisers (sim.discretize): the bin of hand-picked observations (edges, values out of range,
dimensions in another order, per-dimension bin counts), heading bins that wrap at ±π, the
cart's force levels and error bins, the argument checks, and rebuilding a wrapper from its spec.

Most checks run on :class:`Still`, an env that hands out the observation it is given, so an
observation's bin is worked by hand; the testbed's envs are made only where their own spaces
matter.
"""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.discretize import (DEFAULT_DISCRETIZERS, MazeCells, box_bins, cart_discretizer, discretize,
                            make_discretizer)
from sim.layouts import EAST, SOUTH, load_layout


def test_maze_cells_is_the_cell_index():
    env = MazeCells(gym.make("testbed/Maze-v0", layout="grid3x3"))
    lay = env.unwrapped.layout
    assert env.observation_space == spaces.Discrete(8)
    s, info = env.reset(seed=0)
    assert s == lay.cell_index(info["cell"]) == 0
    s, *_, info = env.step(EAST)
    assert s == lay.cell_index((0, 1)) == 1
    s, *_ = env.step(SOUTH)  # blocked by the obstacle: same cell
    assert s == 1


def test_maze_cells_with_headings():
    env = MazeCells(gym.make("testbed/Maze-v0", layout="grid3x3"), headings=4)
    assert env.observation_space.n == 32
    s, _ = env.reset(seed=0)
    assert s == 0  # cell 0, facing east
    s, *_ = env.step(SOUTH)  # to (1, 0), facing south: bin 3 of (E, N, W, S)
    assert s == env.unwrapped.layout.cell_index((1, 0)) * 4 + 3


def test_box_bins_uses_explicit_bounds_and_clips():
    env = box_bins(gym.make("testbed/Maze-v0", layout="grid3x3"), bins=[3, 3], low=[0, 0], high=[3, 3], dims=[0, 1])
    assert env.observation_space == spaces.Discrete(9)
    def state(x, y):  # both observation transforms of the stack: select and clip, then bin
        return env.observation(env.env.observation(np.array([x, y] + [0.0] * 11)))

    assert state(0.5, 2.5) == 0 * 3 + 2
    assert state(-5.0, 99.0) == 0 * 3 + 2  # clipped into the end bins
    assert state(2.9, 0.1) == 2 * 3 + 0
    assert state(1.5, 1.5) == 1 * 3 + 1


def test_box_bins_bad_bounds():
    base = gym.make("testbed/Maze-v0", layout="grid3x3")
    with pytest.raises(ValueError, match="one bound per dimension"):
        box_bins(base, 3, [0], [1, 2], dims=[0, 1])
    with pytest.raises(ValueError, match="finite with high > low"):
        box_bins(base, 3, [0, 0], [np.inf, 1], dims=[0, 1])
    with pytest.raises(ValueError, match=r"dims \[40\] out of range"):
        box_bins(base, 3, [0], [1], dims=[40])


def test_cart_discretizer_force_levels_and_bins():
    env = cart_discretizer(gym.make("testbed/Cart-v0"), force_levels=5, error_bins=7, velocity_bins=5)
    assert env.action_space == spaces.Discrete(5) and env.observation_space == spaces.Discrete(35)
    s, _ = env.reset(seed=0)
    assert 0 <= s < 35
    env.step(4)  # the largest force level: +8 N (bin centre)
    assert env.unwrapped.data.ctrl[0] == pytest.approx(8.0)
    env.step(2)
    assert env.unwrapped.data.ctrl[0] == pytest.approx(0.0)


def test_discretize_rebuilds_from_spec():
    for env in (MazeCells(gym.make("testbed/Maze-v0", layout="grid3x3"), headings=2),
                cart_discretizer(gym.make("testbed/Cart-v0"), force_levels=3)):
        again = discretize(gym.make(env.unwrapped.spec.id, **env.unwrapped.spec.kwargs), env.discretizer_spec)
        assert again.observation_space == env.observation_space and again.action_space == env.action_space
    with pytest.raises(ValueError, match="unknown discretiser"):
        discretize(gym.make("testbed/Cart-v0"), {"type": "nope"})


def test_docstring_examples_run():
    import doctest

    import sim.discretize
    result = doctest.testmod(sim.discretize)
    assert result.attempted >= 5 and result.failed == 0


class Still(gym.Env):
    """A one-state env: ``reset`` and ``step`` return ``obs`` (a Box of its size), with the grid3x3 layout."""

    def __init__(self, obs=(0.5, 2.5, 0.0, 0.0, 0.0), space=None):
        self.obs = np.asarray(obs, dtype=np.float64)
        self.observation_space = space or spaces.Box(-np.inf, np.inf, self.obs.shape, dtype=np.float64)
        self.action_space = spaces.Box(-10.0, 10.0, (1,), dtype=np.float32)
        self.layout = load_layout("grid3x3")
        self.last_action = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.obs.copy(), {}

    def step(self, action):
        self.last_action = action
        return self.obs.copy(), 0.0, False, False, {}


def state_of(env, obs):
    """``obs`` of the innermost env through every observation wrapper of the stack, innermost first."""
    chain = []
    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.ObservationWrapper):
            chain.append(env)
        env = env.env
    for w in reversed(chain):
        obs = w.observation(obs)
    return obs


def test_box_bins_per_dimension_counts_and_order():
    env = box_bins(Still(), bins=[2, 5], low=[0.0, -1.0], high=[1.0, 4.0], dims=[4, 1])  # yaw first, then y
    assert env.observation_space == spaces.Discrete(10)
    assert env.discretizer_spec == {"type": "box_bins", "bins": [2, 5], "low": [0.0, -1.0], "high": [1.0, 4.0],
                                    "dims": [4, 1]}
    obs = lambda y, yaw: np.array([9.0, y, 9.0, 9.0, yaw])  # noqa: E731
    assert state_of(env, obs(-1.0, 0.0)) == 0
    assert state_of(env, obs(0.0, 0.0)) == 1  # a bin edge belongs to the bin above it
    assert state_of(env, obs(3.99, 0.49)) == 4
    assert state_of(env, obs(1.5, 0.5)) == 1 * 5 + 2
    assert state_of(env, obs(4.0, 1.0)) == 1 * 5 + 4  # the upper bound: the last bin
    assert state_of(env, obs(-7.0, 3.0)) == 1 * 5 + 0  # out of range: clipped into the end bins


def test_box_bins_selection_stays_in_its_declared_space():
    # the inner wrapper clips too: what it hands on lies in the Box it declares
    env = box_bins(Still(), bins=3, low=[0.0, 0.0], high=[3.0, 3.0], dims=[0, 1])
    inner = env.env
    for x, y in ((-5.0, 99.0), (1.0, 2.0), (3.0, 0.0)):
        o = inner.observation(np.array([x, y, 0.0, 0.0, 0.0]))
        assert o.dtype == np.float64 and inner.observation_space.contains(o), (x, y)
    assert inner.observation(np.array([-5.0, 99.0, 0.0, 0.0, 0.0])).tolist() == [0.0, 3.0]
    assert inner.observation(np.array([1.0, 2.0, 0.0, 0.0, 0.0], dtype=np.float32)).dtype == np.float64  # a float32 Box


def test_box_bins_takes_whole_numbers_and_records_float_bounds():
    import json
    env = box_bins(Still(), bins=[2.0, 5.0], low=[0, -1], high=[1, 4], dims=[4, 1])  # e.g. read from a file
    assert env.observation_space == spaces.Discrete(10)
    assert state_of(env, np.array([9.0, 1.5, 9.0, 9.0, 0.5])) == 1 * 5 + 2
    assert json.dumps(env.discretizer_spec["low"]) == "[0.0, -1.0]" and json.dumps(env.discretizer_spec["high"]) == \
        "[1.0, 4.0]"


def test_box_bins_defaults_to_every_dimension():
    env = box_bins(Still(obs=(0.2, 0.7)), bins=2, low=[0.0, 0.0], high=[1.0, 1.0])
    assert env.observation_space == spaces.Discrete(4) and env.discretizer_spec["dims"] == [0, 1]
    assert env.reset(seed=0)[0] == 0 * 2 + 1
    assert env.step(np.zeros(1, np.float32))[:4] == (1, 0.0, False, False)  # rewards and flags pass through


@pytest.mark.parametrize("kw,message", [
    (dict(dims=[]), "^dims must name at least one observation dimension, got none$"),
    (dict(dims=[-1, 0]), r"dims \[-1\] out of range \[0, 4\]"),  # -1 would wrap round to the last one
    (dict(dims=[0, 5]), r"dims \[5\] out of range \[0, 4\]"),
    (dict(bins=[3]), r"bins must be an integer >= 1 or one such per dimension of dims \(2\), got \[3\]"),
    (dict(bins=[1, 0]), r"bins must be an integer >= 1 .*, got \[1, 0\]"),
    (dict(high=[3.0, 0.0]), r"bounds must be finite with high > low, got low=\[0.0, 0.0\] high=\[3.0, 0.0\]"),
    (dict(low=[np.nan, 0.0]), "bounds must be finite with high > low"),
    (dict(low=[-np.inf, 0.0]), "bounds must be finite with high > low"),
    (dict(low=[0.0]), r"low and high must have one bound per dimension of dims \(2\), got \(1,\) and \(2,\)"),
])
def test_box_bins_refusals(kw, message):
    args = dict(bins=3, low=[0.0, 0.0], high=[3.0, 3.0], dims=[0, 1]) | kw
    with pytest.raises(ValueError, match=message):
        box_bins(Still(), **args)


def test_box_bins_needs_a_box():
    env = MazeCells(Still())
    with pytest.raises(ValueError, match=r"box_bins needs a Box observation space, got Discrete\(8\)"):
        box_bins(env, 3, [0.0], [1.0])
    assert box_bins(Still(obs=(0.5,)), bins=1, low=[0.0], high=[1.0]).observation_space == spaces.Discrete(1)


@pytest.mark.parametrize("headings,yaw,want", [
    (4, 0.0, 0), (4, math.pi / 2, 1), (4, math.pi, 2), (4, -math.pi, 2), (4, -math.pi / 2, 3),
    (4, math.pi / 4 - 1e-9, 0), (4, math.pi / 4, 1), (4, -math.pi / 4 - 1e-9, 3),  # the edges between bins
    (3, 0.0, 0), (3, 2.0, 1), (3, -2.0, 2), (3, -1.04, 0),  # 120° bins: E, NW, SW
    (3, math.pi, 2), (3, -math.pi, 2),  # ±π is the edge between NW and SW: the bin above, both signs alike
])
def test_heading_bins_are_centred_on_the_compass(headings, yaw, want):
    env = MazeCells(Still(), headings=headings)
    cell = 6  # (2, 1): x = 1.5, y = 0.5
    assert env.observation(np.array([1.5, 0.5, 0.0, 0.0, yaw])) == cell * headings + want


@pytest.mark.parametrize("headings,yaw", [(2, -1.570796326794897), (4, -0.7853981633974485), (6, -0.523598775598299)])
def test_a_yaw_a_hair_clockwise_of_the_first_edge_is_in_the_last_bin(headings, yaw):
    # yaw + width/2 is -2e-16: modulo 2π it rounds up to 2π itself, one bin past the last
    env = MazeCells(Still(), headings=headings)
    s = env.observation(np.array([2.5, 0.5, 0.0, 0.0, yaw]))  # the last free cell
    assert s == 7 * headings + headings - 1 and s < env.observation_space.n


def test_a_heading_bin_is_the_floor_of_the_exact_quotient():
    # with 6 bins this yaw lands a hair under the edge at 150°: bin 2, though the rounded quotient is 3.0
    env = MazeCells(Still(), headings=6)
    assert env.observation(np.array([0.5, 2.5, 0.0, 0.0, 2.617993877991494])) == 2


@settings(max_examples=40, deadline=None)
@given(headings=st.integers(1, 9), yaw=st.floats(-math.pi, math.pi))
def test_a_heading_bin_holds_the_yaw_within_half_a_bin(headings, yaw):
    env = MazeCells(Still(), headings=headings)
    k = env.observation(np.array([0.5, 2.5, 0.0, 0.0, yaw]))  # cell 0
    assert 0 <= k < headings
    width = 2 * math.pi / headings
    off = (yaw - k * width + math.pi) % (2 * math.pi) - math.pi  # from the bin's centre, wrapped to ±π
    assert abs(off) <= width / 2 + 1e-9


def test_maze_cells_spaces_spec_and_refusals():
    env = MazeCells(Still())
    assert env.observation_space == spaces.Discrete(8) and env.discretizer_spec == {"type": "maze_cells", "headings": 1}
    assert env.observation(np.array([2.5, 0.5, 0.0, 0.0, 1.0])) == 7  # the last free cell, no heading bin
    assert MazeCells(Still(), headings=3).discretizer_spec == {"type": "maze_cells", "headings": 3}
    with pytest.raises(ValueError, match="headings must be >= 1, got 0"):
        MazeCells(Still(), headings=0)


def test_cart_error_and_velocity_bins_by_hand():
    env = cart_discretizer(Still(obs=(0.0, 0.0, 0.0, 0.0)), force_levels=4, error_bins=4, velocity_bins=3,
                           error_range=2.0, velocity_range=1.5)
    assert env.observation_space == spaces.Discrete(12) and env.action_space == spaces.Discrete(4)
    # error x - x_target in 4 bins over ±2 (edges -1, 0, 1), velocity in 3 over ±1.5 (edges -0.5, 0.5)
    assert state_of(env, np.array([0.3, 0.0, 1.0, 9.0])) == 1 * 3 + 1  # error -0.7, v 0
    assert state_of(env, np.array([1.0, -0.6, 0.0, 9.0])) == 3 * 3 + 0  # error 1 (an edge), v -0.6
    assert state_of(env, np.array([-9.0, 9.0, 0.0, 0.0])) == 0 * 3 + 2  # clipped at both ends
    # 4 levels: the centres of [-10, -5], [-5, 0], [0, 5], [5, 10]
    base = env.unwrapped
    for level, force in enumerate((-7.5, -2.5, 2.5, 7.5)):
        env.step(level)
        assert float(base.last_action[0]) == pytest.approx(force)
    assert env.discretizer_spec == {"type": "cart", "force_levels": 4, "error_bins": 4, "velocity_bins": 3,
                                    "error_range": 2.0, "velocity_range": 1.5}


@pytest.mark.parametrize("kw,message", [
    (dict(force_levels=1), "force_levels must be >= 2, got 1"),
    (dict(error_bins=0), "error_bins must be >= 1, got 0"),
    (dict(velocity_bins=0), "velocity_bins must be >= 1, got 0"),
    (dict(error_range=0.0), "error_range must be a finite number > 0, got 0.0"),
    (dict(velocity_range=math.inf), "velocity_range must be a finite number > 0, got inf"),
])
def test_cart_discretizer_refusals(kw, message):
    with pytest.raises(ValueError, match=message):
        cart_discretizer(Still(obs=(0.0, 0.0, 0.0, 0.0)), **kw)


def test_cart_discretizer_defaults_and_its_spaces():
    env = cart_discretizer(Still(obs=(0.0, 0.0, 0.0, 0.0)))
    assert env.action_space == spaces.Discrete(5) and env.observation_space == spaces.Discrete(81)
    assert env.discretizer_spec == {"type": "cart", "force_levels": 5, "error_bins": 9, "velocity_bins": 9,
                                    "error_range": 1.0, "velocity_range": 3.0}
    # error 0.3 in 9 bins over ±1: bin 5 (from 0.111 to 0.333); v 2.9 in 9 over ±3: bin 8, -2.9: bin 0
    assert state_of(env, np.array([0.8, 2.9, 0.5, 0.0])) == 5 * 9 + 8
    assert state_of(env, np.array([0.8, -2.9, 0.5, 0.0])) == 5 * 9 + 0
    # what each wrapper of the stack hands on lies in the space it declares
    wrappers, e = [], env
    while isinstance(e, gym.Wrapper):
        if isinstance(e, gym.ObservationWrapper):
            wrappers.append(e)
        e = e.env
    for raw in (np.array([0.8, 2.9, 0.5, 0.0]), np.array([-50.0, -70.0, 40.0, 1.0])):
        o = raw
        for w in reversed(wrappers):
            o = w.observation(o)
            assert w.observation_space.contains(o), (w, o)


def test_cart_discretizer_smallest_settings():
    env = cart_discretizer(Still(obs=(0.0, 0.0, 0.0, 0.0)), force_levels=2, error_bins=1, velocity_bins=1)
    assert env.action_space == spaces.Discrete(2) and env.observation_space == spaces.Discrete(1)


def test_discretize_rebuilds_each_kind_and_passes_none():
    base = Still()
    assert discretize(base, None) is base and discretize(base, {}) is base
    again = discretize(Still(), {"type": "maze_cells", "headings": 4})
    assert isinstance(again, MazeCells) and again.headings == 4
    spec = box_bins(Still(), [2, 3], [0.0, 0.0], [1.0, 1.0], dims=[1, 0]).discretizer_spec
    assert discretize(Still(), spec).discretizer_spec == spec
    cart = discretize(Still(obs=(0.0,) * 4), {"type": "cart", "force_levels": 3, "error_bins": 2, "velocity_bins": 5,
                                               "error_range": 1.0, "velocity_range": 3.0})
    assert cart.action_space == spaces.Discrete(3) and cart.observation_space == spaces.Discrete(10)


def test_make_discretizer_by_name():
    maze, cart = gym.make("testbed/Maze-v0", layout="grid3x3"), gym.make("testbed/Cart-v0")
    assert DEFAULT_DISCRETIZERS == {"testbed/Maze-v0": "maze_cells", "testbed/Cart-v0": "cart"}
    auto = make_discretizer(maze, "auto", "testbed/Maze-v0")
    assert isinstance(auto, MazeCells) and auto.headings == 1
    assert make_discretizer(cart, "auto", "testbed/Cart-v0").discretizer_spec["type"] == "cart"
    assert make_discretizer(cart, "cart", "testbed/Cart-v0").action_space == spaces.Discrete(5)
    assert make_discretizer(maze, "maze_cells", "testbed/Maze-v0").observation_space == spaces.Discrete(8)
    other = Still()
    assert make_discretizer(other, "auto", "Other-v0") is other  # no default for it: left alone
    assert make_discretizer(maze, "none", "testbed/Maze-v0") is maze
    with pytest.raises(ValueError, match="discretizer maze_cells works on testbed/Maze-v0, not on testbed/Cart-v0"):
        make_discretizer(cart, "maze_cells", "testbed/Cart-v0")
    with pytest.raises(ValueError, match="discretizer cart works on testbed/Cart-v0, not on testbed/Maze-v0"):
        make_discretizer(maze, "cart", "testbed/Maze-v0")
    with pytest.raises(ValueError, match="discretizer must be one of auto, none, maze_cells, cart, got 'bins'"):
        make_discretizer(maze, "bins", "testbed/Maze-v0")
