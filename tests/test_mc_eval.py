"""Monte Carlo evaluation (learning.mc_eval) by hand, beyond test_train.py's: first visit as the
default and the states after a revisit still counted, a float32 policy's cdf summed in double,
and the soft shortest-path policy on a maze with a region cut off from the goal and a walled-in
cell (every row a distribution)."""

import numpy as np
import pytest
from fakes import Uniforms
from gymnasium import spaces

import gymnasium as gym
from learning.mc_eval import mc_evaluate, soft_shortest_path_policy
from sim.layouts import parse_layout


class Replay(gym.Env):
    """Starts in state 0 and replays the given ``(s', r, terminated)`` steps, whatever the action;
    it records the actions taken."""

    observation_space = spaces.Discrete(4)
    action_space = spaces.Discrete(2)

    def __init__(self, steps):
        self.script, self.actions = steps, []

    def reset(self, *, seed=None, options=None):
        self.steps = iter(self.script)
        return 0, {}

    def step(self, a):
        self.actions.append(int(a))
        s2, r, terminated = next(self.steps)
        return s2, r, terminated, False, {}




UNIFORM = np.full((4, 2), 0.5)
# states 0 -> 1 -> 0 -> 2 -> end, rewards 1, 2, 4, 8; with γ = 0.5 the returns, backwards: 8, 4 + 4 = 8,
# 2 + 4 = 6, 1 + 3 = 4
REVISIT = [(1, 1.0, False), (0, 2.0, False), (2, 4.0, False), (3, 8.0, True)]


def test_first_visit_is_the_default_and_a_revisit_skips_only_itself():
    est = mc_evaluate(Replay(REVISIT), UNIFORM, 1, gamma=0.5, seed=0)
    assert est.counts.tolist() == [1, 1, 1, 0]  # state 2, after the revisit of 0, is still counted
    assert est.V[:3].tolist() == [4.0, 6.0, 8.0]
    every = mc_evaluate(Replay(REVISIT), UNIFORM, 1, gamma=0.5, first_visit=False, seed=0)
    assert every.counts.tolist() == [2, 1, 1, 0] and every.V[:3].tolist() == [6.0, 6.0, 8.0]


def test_a_float32_policy_is_summed_into_its_cdf_in_double_precision():
    # float32 0.1 + 0.2 is 0.30000000447 exactly, 0.30000001192 rounded to single precision: a draw
    # between the two is past the second action's share, so it takes the third
    row = np.array([0.1, 0.2, 0.7], dtype=np.float32)
    exact, single = float(row[0]) + float(row[1]), float(np.cumsum(row)[1])
    assert exact < 0.300000008 < single
    env = Replay([(3, 0.0, True)])
    env.action_space = spaces.Discrete(3)
    for u in (0.2, 0.300000004, 0.300000008):
        mc_evaluate(env, np.array([row] * 4), 1, gamma=1.0, seed=Uniforms(u))
    assert env.actions == [1, 1, 2]


def test_soft_shortest_path_policy_on_cells_that_cannot_reach_the_goal():
    lay = parse_layout("S.G#\n####\n...#\n###.")  # the goal is not the last cell; row 2 is cut off; (3, 3) walled in
    pi = soft_shortest_path_policy(lay, epsilon=0.2)
    assert pi.shape == (7, 5) and np.allclose(pi.sum(axis=1), 1.0)
    east, west = [0.04, 0.04, 0.84, 0.04, 0.04], [0.04, 0.04, 0.04, 0.04, 0.84]
    assert pi[lay.cell_index((0, 1))].tolist() == pytest.approx(east)  # towards the goal, not back to S
    assert pi[lay.cell_index((0, 2))].tolist() == [0.2] * 5
    # no path: the first open move, east before west, even where both are open
    assert pi[lay.cell_index((2, 0))].tolist() == pytest.approx(east)
    assert pi[lay.cell_index((2, 1))].tolist() == pytest.approx(east)
    assert pi[lay.cell_index((2, 2))].tolist() == pytest.approx(west)
    assert pi[lay.cell_index((3, 3))].tolist() == [0.2] * 5  # walled in: nowhere to go, uniform
