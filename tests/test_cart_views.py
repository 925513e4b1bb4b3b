"""The cart's two views (sim.discretize.cart_view): its own velocity (the default) or the velocity
relative to the target's, for the binning (``cart_discretizer(velocity=...)``) and the tiles
(``tiles:AxB:relative``): hand-worked bins and tiles, the start of a sine episode, the specs that
rebuild them, and the one-line refusals."""

import re

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.classic_control.mountain_car import MountainCarEnv

from learning import train
from sim.discretize import CART_VELOCITIES, cart_discretizer, cart_view, discretize
from sim.tiles import tiles_for
from testbed import learn
from testbed.config import ConfigError


def observe(env, raw):
    """``raw`` through every observation wrapper of the stack, innermost first."""
    wrappers, e = [], env
    while isinstance(e, gym.Wrapper):
        if isinstance(e, gym.ObservationWrapper):
            wrappers.append(e)
        e = e.env
    o = np.asarray(raw, dtype=np.float64)
    for w in reversed(wrappers):
        o = w.observation(o)
    return o


def test_cart_view_subtracts_the_targets_velocity_only_when_relative():
    o = np.array([0.5, 1.2, -0.4, 0.7])
    assert CART_VELOCITIES == ("cart", "relative")
    assert cart_view()(o).tolist() == pytest.approx([0.9, 1.2])
    assert cart_view("cart")(o).tolist() == pytest.approx([0.9, 1.2])
    assert cart_view("relative")(o).tolist() == pytest.approx([0.9, 0.5])


def test_binning_relative_by_hand():
    # 9 x 9 bins over ±1 m and ±3 m/s (widths 2/9 and 2/3). x 0.8, target 0.5: error 0.3, bin 5.
    # v 2.9 is bin 8; relative to a target moving at 1.5 it is 1.4: (1.4 + 3) · 1.5 = 6.6, bin 6
    cart = cart_discretizer(gym.make("testbed/Cart-v0"))
    rel = cart_discretizer(gym.make("testbed/Cart-v0"), velocity="relative")
    o = [0.8, 2.9, 0.5, 1.5]
    assert observe(cart, o) == 5 * 9 + 8 and observe(rel, o) == 5 * 9 + 6
    # clipped like the cart's own velocity: -2.9 - 1.5 = -4.4 lands in bin 0
    assert observe(rel, [0.8, -2.9, 0.5, 1.5]) == 5 * 9 + 0
    assert rel.observation_space == gym.spaces.Discrete(81) and rel.action_space == gym.spaces.Discrete(5)


def test_the_start_of_a_sine_episode_differs_only_in_the_velocity_bin():
    # at t = 0 the cart stands at 0 and the target passes 0 at 2π/4 = 1.571 m/s: error 0, bin 4 of 9;
    # the cart's v = 0 is bin 4, the relative -1.571 is (−1.571 + 3) · 1.5 = 2.14, bin 2
    cart = cart_discretizer(gym.make("testbed/Cart-v0"))
    rel = cart_discretizer(gym.make("testbed/Cart-v0"), velocity="relative")
    assert cart.reset(seed=0)[0] == 4 * 9 + 4
    assert rel.reset(seed=0)[0] == 4 * 9 + 2


def test_tiles_relative_by_hand():
    # 4 x 4 tiles over ±1, ±3, one tiling (5 x 5): error 0.5 − (−0.4) = 0.9 is tile floor(1.9 · 2) = 3;
    # the cart's v 1.2 is tile floor(4.2 · 4/6) = 2 (index 17), relative 1.2 − (−0.6) = 1.8 is
    # floor(4.8 · 4/6) = 3 (index 18)
    o = [0.5, 1.2, -0.4, -0.6]
    plain = tiles_for(gym.make("testbed/Cart-v0"), "tiles:4x4", 1)
    named = tiles_for(gym.make("testbed/Cart-v0"), "tiles:4x4:cart", 1)
    rel = tiles_for(gym.make("testbed/Cart-v0"), "tiles:4x4:relative", 1)
    assert observe(plain, o).tolist() == observe(named, o).tolist() == [17]
    assert observe(rel, o).tolist() == [18]
    assert rel.env.coder.low.tolist() == [-1.0, -3.0] and rel.env.coder.high.tolist() == [1.0, 3.0]
    assert rel.action_space == gym.spaces.Discrete(5) and rel.observation_space == gym.spaces.MultiDiscrete([25])


def test_specs_rebuild_the_relative_views_and_leave_the_default_spec_as_it_was():
    assert "velocity" not in cart_discretizer(gym.make("testbed/Cart-v0")).discretizer_spec
    rel = cart_discretizer(gym.make("testbed/Cart-v0"), error_bins=4, velocity_bins=3, velocity="relative")
    assert rel.discretizer_spec == {"type": "cart", "force_levels": 5, "error_bins": 4, "velocity_bins": 3,
                                    "error_range": 1.0, "velocity_range": 3.0, "velocity": "relative"}
    again = discretize(gym.make("testbed/Cart-v0"), rel.discretizer_spec)
    tiled = tiles_for(gym.make("testbed/Cart-v0"), "tiles:3x3:relative", 8, hash_size=200)
    tiled_again = discretize(gym.make("testbed/Cart-v0"), tiled.discretizer_spec)
    rng = np.random.default_rng(3)
    for o in rng.uniform(-2.0, 2.0, (20, 4)):
        assert observe(again, o) == observe(rel, o)
        assert observe(tiled_again, o).tolist() == observe(tiled, o).tolist()


@pytest.mark.parametrize("make, message", [
    (lambda: cart_discretizer(gym.make("testbed/Cart-v0"), velocity="target"),
     "velocity must be one of cart, relative, got 'target'"),
    (lambda: tiles_for(gym.make("testbed/Cart-v0"), "tiles:4x4:target", 8),
     "features tiles:4x4:target: the view after the tiles must be one of cart, relative, got 'target'"),
    (lambda: tiles_for(gym.make("testbed/Cart-v0"), "tiles:4x4:", 8),
     "features tiles:4x4:: the view after the tiles must be one of cart, relative, got ''"),
    (lambda: tiles_for(gym.make("MountainCar-v0"), "tiles:8x8:relative", 8),
     ("features tiles:8x8:relative: a view after the tiles (:relative) is testbed/Cart-v0's only, not "
      "MountainCar-v0's")),
    (lambda: tiles_for(MountainCarEnv(), "tiles:8x8:relative", 8),  # made without gym.make: no spec, no id
     "features tiles:8x8:relative: a view after the tiles (:relative) is testbed/Cart-v0's only, not the env's"),
    (lambda: tiles_for(gym.make("testbed/Cart-v0"), "tiles:4:relative", 8),
     "features tiles:4:relative: 1 dimensions of tiles, the world has 2 (the tracking error and the velocity)"),
])
def test_refusals_are_one_line(make, message):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        make()


def test_learn_builds_and_trains_linear_sarsa_on_the_relative_tiles():
    cfg = learn.LearnConfig(env="testbed/Cart-v0", features="tiles:3x3:relative", tilings=4, algorithm=["sarsa"],
                            alpha=0.1, episodes=2, seed=0)
    with pytest.warns(UserWarning, match="4 tilings for 2 dimensions"):
        env, agent = learn.build(cfg, "sarsa")
    assert agent.q.shape == (64, 5) and env.discretizer_spec["features"] == "tiles:3x3:relative"
    r = train(env, agent, 2, seed=0, max_steps=20)
    assert len(r.returns) == 2 and np.all(np.asarray(r.returns) < 0)  # every step costs the squared error
    bad = learn.LearnConfig(env="MountainCar-v0", features="tiles:8x8:relative", algorithm=["sarsa"])
    with pytest.raises(ConfigError, match=r"^--features: features tiles:8x8:relative: a view after the tiles"):
        learn.build(bad, "sarsa")
