"""What learning/train.py's mutation run found untested: the progress bar drawn without tqdm's
class-wide lock or monitor thread (a process forked from one that drew a bar can hang on them,
as mutmut's workers did), the quiet default, the success flags' dtype, the confidence interval of
exactly two episodes, the seed each of ``train_seeds``' envs is reset with, and the spaces a linear
agent needs, with their messages."""

import re
import threading

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from learning import QLearning, evaluate, train, train_seeds
from learning.train import check_discrete, check_spaces


class Script(gym.Env):
    """Four states, two actions; episode k replays ``episodes[k % len(episodes)]`` (the
    ``(s', r, terminated, truncated, info)`` of its steps); the reset seeds are kept."""

    observation_space = spaces.Discrete(4)
    action_space = spaces.Discrete(2)

    def __init__(self, episodes):
        self.episodes, self.seeds, self.actions = episodes, [], []

    def reset(self, *, seed=None, options=None):
        self.seeds.append(seed)
        self.steps = iter(self.episodes[(len(self.seeds) - 1) % len(self.episodes)])
        return 0, {}

    def step(self, a):
        self.actions.append(int(a))
        return next(self.steps)


class Numbered(Script):
    """One step an episode, whose reward is the episode's number."""

    def __init__(self):
        super().__init__([[None]])

    def step(self, a):
        return 1, float(len(self.seeds) - 1), True, False, {}


def quiet_tqdm(monkeypatch):
    """tqdm's clock stopped (no redraw but the forced ones, every rate '?'), no monitor thread,
    and a lock of this test's own."""
    monkeypatch.setattr("tqdm.std.time", lambda: 0.0)
    monkeypatch.setattr("tqdm.std.tqdm.monitor_interval", 0)
    monkeypatch.setattr("tqdm.std.tqdm._lock", threading.RLock(), raising=False)


def test_the_bar_is_off_by_default_and_shows_every_50th_return(capsys, monkeypatch):
    quiet_tqdm(monkeypatch)
    res = train(Numbered(), QLearning(4, 2, seed=0), 52)
    assert capsys.readouterr().err == ""  # no bar unless asked
    assert res.returns.tolist() == [float(k) for k in range(52)]
    train(Numbered(), QLearning(4, 2, seed=0), 52, progress=True)
    err = capsys.readouterr().err
    # drawn when made, and when the postfix is set after episodes 0 and 50 (counted one by one)
    assert re.findall(r"\| (\d+/\d+ \[[^\]]*\])", err) == [
        "0/52 [00:00<?, ?ep/s]", "1/52 [00:00<?, ?ep/s, ret=0.0]", "51/52 [00:00<?, ?ep/s, ret=50.0]"]
    assert err.endswith("\r") and "\n" not in err  # cleared at the end, not left on the screen


def test_evaluate_breaks_every_tie_with_a_generator_of_its_seed():
    env = Script([[(1, 0.0, True, False, {})]])
    evaluate(env, QLearning(4, 2, seed=0), 40, seed=8)  # an untrained table: both actions tie at every step
    assert env.actions == (np.random.default_rng(8).random(40) * 2).astype(int).tolist()
    assert 0 < sum(env.actions) < 40


def test_successes_are_bools():
    res = evaluate(Script([[(1, 1.0, True, False, {})], [(1, 0.0, True, False, {})]]), QLearning(4, 2), 2, seed=0)
    assert res.successes.dtype == np.bool_ and res.successes.tolist() == [True, False]
    assert res.success_rate == 0.5


def test_two_episodes_have_a_spread():
    # returns 1 and 3: sample sd sqrt(2), so the half-width is 1.96 · sqrt(2) / sqrt(2) = 1.96
    res = evaluate(Script([[(1, 1.0, True, False, {})], [(1, 3.0, True, False, {})]]), QLearning(4, 2), 2, seed=0)
    assert res.returns.tolist() == [1.0, 3.0]
    assert res.mean_return == 2.0 and res.ci95 == pytest.approx(1.96, abs=1e-12)


def test_train_seeds_resets_each_env_with_its_seed():
    made = []

    def make_env():
        made.append(Script([[(1, 1.0, True, False, {})]]))
        return made[-1]

    train_seeds(make_env, lambda s: QLearning(4, 2, seed=s), 3, [11, 12])
    assert [env.seeds for env in made] == [[11, None, None], [12, None, None]]


def test_check_discrete_names_the_observation_space():
    env = Script([[None]])
    env.observation_space = spaces.Box(0.0, 1.0, (2,))
    with pytest.raises(ValueError, match=r"^tabular agents need a Discrete observation space, got Box\(0\.0, 1\.0, "
                                         r"\(2,\), float32\); wrap the env in a discretiser \(sim\.discretize\)$"):
        check_discrete(env)
    with pytest.raises(ValueError, match="^tabular agents need a Discrete observation space"):
        train(env, QLearning(4, 2), 1)


class LinearAgent:
    """What check_spaces reads of a linear agent: 8 features, 2 actions."""

    linear, n_states, n_actions = True, 8, 2


def linear_env(obs, act=None):
    env = Script([[None]])
    env.observation_space, env.action_space = obs, act or spaces.Discrete(2)
    return env


def test_a_linear_agent_needs_tile_indices_and_discrete_actions():
    check_spaces(linear_env(spaces.MultiDiscrete([8, 8, 8])), LinearAgent())  # fits: no error
    wrong = {
        "a Discrete observation": (spaces.Discrete(8), spaces.Discrete(2), "Discrete(8) and Discrete(2)"),
        "another feature count": (spaces.MultiDiscrete([8, 9]), spaces.Discrete(2), "MultiDiscrete([8 9]) and Discrete(2)"),
        "Box actions": (spaces.MultiDiscrete([8, 8]), spaces.Box(-1.0, 1.0, (1,)),
                        "MultiDiscrete([8 8]) and Box(-1.0, 1.0, (1,), float32)"),
    }
    for obs, act, got in wrong.values():
        with pytest.raises(ValueError) as err:
            check_spaces(linear_env(obs, act), LinearAgent())
        assert str(err.value) == ("a linear agent of 8 features needs the active tile indices as its observation "
                                  f"(sim.tiles.TileObservation) and Discrete actions, got {got}")
    with pytest.raises(ValueError, match="^agent has 2 actions, the env 3$"):
        check_spaces(linear_env(spaces.MultiDiscrete([8, 8]), spaces.Discrete(3)), LinearAgent())


def test_a_tabular_agent_is_checked_on_its_table():
    check_spaces(Script([[None]]), QLearning(4, 2))  # fits: no error
    with pytest.raises(ValueError, match=r"^agent table is 4x3, env spaces are 4x2$"):
        check_spaces(Script([[None]]), QLearning(4, 3))
