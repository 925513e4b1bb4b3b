import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from sim.discretize import MazeCells, box_bins, cart_discretizer, discretize
from sim.layouts import EAST, SOUTH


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
