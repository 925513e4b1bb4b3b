"""The loops by hand, on scripted worlds whose every step is given: what ``train`` passes the agent
(next action, terminated against truncated, the mask of each step), the cut at ``max_steps``, the
seeding of the first reset only, the curves and the callback; ``evaluate``'s greedy tie-breaks,
success and confidence interval worked out; ``train_seeds``' band; and Monte Carlo evaluation's
returns, means and standard errors worked out for first and every visit, with exploring starts
and a policy row that sums a rounding short of 1. (Learning whole tasks is tested in
test_learning.py and test_mcmc.py.)"""

import math
import warnings

import numpy as np
import pytest
from fakes import Uniforms
from gymnasium import spaces

import gymnasium as gym
from learning import EpsilonGreedy, Greedy, QLearning, Softmax, evaluate, train, train_seeds
from learning.policies import DivergedError, greedy_action
from learning.mc_eval import mc_evaluate, soft_shortest_path_policy
from learning.train import EvalResult, check_discrete, default_success
from sim.layouts import load_layout

MASK = np.array([1, 0], dtype=np.int8)


class Scripted(gym.Env):
    """Four states, two actions; episode k replays ``episodes[k % len(episodes)]``, a list of the
    ``(s', r, terminated, truncated, info)`` its steps return, whatever the action. It records the
    reset seeds and options and the actions taken."""

    observation_space = spaces.Discrete(4)
    action_space = spaces.Discrete(2)

    def __init__(self, episodes, start=0, start_info=None):
        self.episodes, self.start, self.start_info = episodes, start, start_info or {}
        self.seeds, self.options, self.actions = [], [], []

    def reset(self, *, seed=None, options=None):
        self.seeds.append(seed)
        self.options.append(options)
        self.steps = iter(self.episodes[(len(self.seeds) - 1) % len(self.episodes)])
        return self.start, dict(self.start_info)

    def step(self, a):
        self.actions.append(int(a))
        return next(self.steps)


def forever(r=1.0):
    """An episode that never ends by itself (the loop must cut it)."""
    return [(1, r, False, False, {})] * 50


class Policy:
    def __init__(self):
        self.value = 0.0


class Recorder:
    """An agent that acts 1 and records what the loop tells it; its parameter is 0.1 · episode."""

    n_states, n_actions = 4, 2

    def __init__(self):
        self.policy, self.calls, self.episodes = Policy(), [], 0

    def begin_episode(self):
        self.policy.value = 0.1 * self.episodes
        self.calls.append("begin")

    def end_episode(self):
        self.episodes += 1
        self.calls.append("end")

    def act(self, s, mask=None):
        self.calls.append(("act", s, None if mask is None else mask.tolist()))
        return 1

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        self.calls.append(("update", s, a, r, s2, a2, terminated, truncated, None if mask is None else mask.tolist()))


# -- train -------------------------------------------------------------------------------------
def test_train_passes_the_agent_each_step_by_hand():
    env = Scripted([[(1, 1.0, False, False, {"action_mask": MASK}), (2, 2.0, True, False, {})],
                    [(3, 0.5, False, True, {"action_mask": MASK})]], start_info={"action_mask": np.array([1, 1])})
    agent, seen = Recorder(), []
    res = train(env, agent, 2, seed=7, callback=lambda ep, stats: seen.append((ep, stats)))
    assert agent.calls == [
        "begin", ("act", 0, [1, 1]),
        ("act", 1, [1, 0]), ("update", 0, 1, 1.0, 1, 1, False, False, [1, 0]),
        ("update", 1, 1, 2.0, 2, None, True, False, None),  # terminal: no next action is chosen
        "end",
        "begin", ("act", 0, [1, 1]),
        ("act", 3, [1, 0]), ("update", 0, 1, 0.5, 3, 1, False, True, [1, 0]),  # cut off: it still has one
        "end"]
    assert env.seeds == [7, None]  # the first reset is seeded; later ones continue the env's RNG
    assert res.returns.tolist() == [3.0, 0.5] and res.lengths.tolist() == [2, 1] and res.steps == 3
    assert res.lengths.dtype == np.int64 and res.param.tolist() == [0.0, 0.1]
    assert seen == [(0, {"return": 3.0, "length": 2, "param": 0.0}), (1, {"return": 0.5, "length": 1, "param": 0.1})]
    assert np.all(np.diff(res.wall_time) >= 0) and 0 <= res.wall_time[0] <= res.wall_time[-1] < 60


def test_max_steps_cuts_an_episode_as_truncation():
    env, agent = Scripted([forever(2.0)]), Recorder()
    res = train(env, agent, 1, max_steps=3)
    updates = [c for c in agent.calls if c[0] == "update"]
    assert [u[7] for u in updates] == [False, False, True]  # the third step is the cut, not the fourth
    assert res.lengths.tolist() == [3] and res.returns.tolist() == [6.0] and env.seeds == [None]
    res = train(Scripted([forever()]), Recorder(), 1, max_steps=1)
    assert res.lengths.tolist() == [1]


def test_a_q_learner_on_the_script():
    # two steps, α = 1, γ = 0.5: Q(1, ·) ← 2 (terminal), and Q(0, 1) bootstrapped before it moved
    env = Scripted([[(1, 1.0, False, False, {}), (2, 2.0, True, False, {})]])
    agent = QLearning(4, 2, alpha=1.0, gamma=0.5, policy=Greedy(), seed=0)
    res = train(env, agent, 2, seed=0)
    assert res.param.shape == (2,) and np.isnan(res.param).all()  # a greedy policy has no parameter
    assert agent.q[0].max() == pytest.approx(1.0 + 0.5 * 2.0) and agent.q[1].max() == 2.0


def test_a_diverged_estimate_is_named_with_its_episode_and_step():
    # Q-learning, α = 1, γ = 0.5, greedy. Episode 1: Q(0, a) ← inf, then Q(1, a') ← −inf + 0.5 · inf
    # = NaN; its last step is terminal, so no action is chosen at state 1. Episode 2 starts at
    # state 0, whose Q(0, a) ← 0 − inf + inf = NaN at the end of episode 1: no action has a value
    # to choose by, and the error says where training was, not "list index out of range"
    env = Scripted([[(1, 1.0, False, False, {}), (0, 0.0, True, False, {})],
                    [(1, math.inf, False, False, {}), (0, -math.inf, False, False, {}), (1, 0.0, True, False, {})]])
    agent = QLearning(4, 2, alpha=1.0, gamma=0.5, policy=Greedy(), seed=0)
    with np.errstate(invalid="ignore"), pytest.raises(
            DivergedError, match=r"^training episode 2, choosing the action of step 1: the action values are NaN: "
                                 r"the value estimate diverged \(a smaller alpha keeps it finite\)$"):
        train(env, agent, 3)
    assert np.isnan(agent.q[0]).any() and np.isnan(agent.q[1]).any()
    # and mid-episode: at state 1 of episode 1 after a NaN was put there
    agent = QLearning(4, 2, alpha=1.0, gamma=0.5, policy=Greedy(), seed=0)
    agent.q[1, 1] = math.nan
    with pytest.raises(DivergedError, match=r"^training episode 0, choosing the action of step 2: "):
        train(Scripted([[(1, 1.0, False, False, {}), (0, 0.0, True, False, {})]]), agent, 1)


def test_nan_action_values_are_refused_by_greedy_and_softmax_choices():
    for row, mask in (([math.nan, math.nan], None), ([1.0, math.nan], None), ([math.nan, 2.0], np.array([1, 0]))):
        with pytest.raises(DivergedError, match="the action values are NaN"):
            greedy_action(row, 0.5, mask)
    assert greedy_action([math.nan, 2.0], 0.5, np.array([0, 1])) == 1  # the NaN is masked out: no error
    with pytest.raises(DivergedError, match="the action values are NaN"):
        Softmax(1.0).select([0.0, math.nan], 0.5)
    assert issubclass(DivergedError, ValueError)


def test_zero_episodes_and_the_refusals():
    res = train(Scripted([forever()]), Recorder(), 0)
    assert res.returns.shape == res.lengths.shape == res.param.shape == res.wall_time.shape == (0,)
    assert res.steps == 0
    with pytest.raises(ValueError, match="^episodes must be >= 0, got -1$"):
        train(Scripted([forever()]), Recorder(), -1)
    with pytest.raises(ValueError, match=r"^agent table is 5x2, env spaces are 4x2$"):
        train(Scripted([forever()]), QLearning(5, 2), 1)
    box = Scripted([forever()])
    box.action_space = spaces.Box(-1.0, 1.0, (1,))
    with pytest.raises(ValueError, match=r"^tabular agents need a Discrete action space, got Box.*; wrap the env "
                                         r"in a discretiser \(sim.discretize\)$"):
        check_discrete(box)
    assert check_discrete(Scripted([forever()])) == (4, 2)


class Counting(Scripted):
    """One step per episode whose reward is the episode's number: the bar's postfix shows which."""

    def __init__(self):
        super().__init__([[(1, 0.0, True, False, {})]])

    def step(self, a):
        return 1, float(len(self.seeds) - 1), True, False, {}


def test_progress_bar_shows_the_return_every_50_episodes(capsys):
    train(Counting(), Recorder(), 52, progress=False)
    assert capsys.readouterr().err == ""  # quiet unless asked
    train(Counting(), Recorder(), 52, progress=True)
    err = capsys.readouterr().err
    assert "ret=0.0" in err and "ret=50.0" in err and "ret=1.0" not in err and "ret=51.0" not in err
    assert "?ep/s" in err and not err.endswith("\n")  # episodes per second; the bar is cleared at the end
    assert "| 1/52 [" in err and "| 51/52 [" in err  # one step per episode


# -- evaluate ----------------------------------------------------------------------------------
def test_evaluate_breaks_ties_with_its_own_seed_and_honours_the_mask():
    episode = [(1, 0.0, False, False, {"action_mask": MASK}), (2, 1.0, True, False, {})]
    env = Scripted([episode], start_info={"action_mask": np.array([1, 1])})
    agent = QLearning(4, 2, seed=0)  # all ties
    res = evaluate(env, agent, 3, seed=5)
    u = np.random.default_rng(5).random(6)  # one per step: the first steps tie, the second are masked to 0
    assert env.actions == [int(u[0] * 2), 0, int(u[2] * 2), 0, int(u[4] * 2), 0]
    assert env.seeds == [5, None, None]
    assert res.success_rate == 1.0 and res.mean_length == 2.0 and res.mean_return == 1.0 and res.ci95 == 0.0
    env2 = Scripted([episode])
    evaluate(env2, agent, 2)
    assert env2.seeds == [None, None]


def test_evaluate_statistics_by_hand():
    env = Scripted([[(1, 1.0, True, False, {})], [(1, 0.0, True, False, {})], [(1, 1.0, False, False, {}),
                                                                                  (1, 2.0, False, True, {})]])
    res = evaluate(env, QLearning(4, 2, seed=0), 3, seed=0)
    assert res.returns.tolist() == [1.0, 0.0, 3.0] and res.lengths.tolist() == [1, 1, 2]
    assert res.successes.tolist() == [True, False, False]  # a return of 0, a cut-off: not successes
    assert res.mean_return == pytest.approx(4 / 3) and res.mean_length == pytest.approx(4 / 3)
    # sample sd of (1, 0, 3) is sqrt(7/3): the half-width is 1.96 · sqrt(7/3) / sqrt(3)
    assert res.ci95 == pytest.approx(1.96 * math.sqrt(7 / 3) / math.sqrt(3))
    assert res.success_rate == pytest.approx(1 / 3)
    assert str(res) == "return 1.33 ± 1.73 (95% CI), success 33.3%, length 1.3"
    one = evaluate(Scripted([[(1, 5.0, True, False, {})]]), QLearning(4, 2), 1, seed=0)
    assert (one.mean_return, one.ci95) == (5.0, 0.0)  # a single episode has no spread to report


def test_evaluate_max_steps_and_a_custom_success():
    seen = []

    def reached(terminated, reward, info):
        seen.append((terminated, reward, info))
        return reward == 1.0

    res = evaluate(Scripted([forever(1.0)]), QLearning(4, 2), 2, max_steps=2, success=reached)
    assert res.lengths.tolist() == [2, 2] and res.returns.tolist() == [2.0, 2.0]
    assert seen == [(False, 1.0, {})] * 2 and res.success_rate == 1.0  # judged on the last step
    with pytest.raises(ValueError, match="^episodes must be >= 1, got 0$"):
        evaluate(Scripted([forever()]), QLearning(4, 2), 0)
    assert [default_success(*args) for args in ((True, 1.0, {}), (True, 0.0, {}), (False, 1.0, {}))] == \
        [True, False, False]
    assert isinstance(res, EvalResult)


# -- train_seeds -------------------------------------------------------------------------------
def test_train_seeds_band_by_hand():
    scripts = {3: [(1, 1.0, True, False, {})], 4: [(1, 1.0, False, False, {}), (1, 2.0, True, False, {})]}
    made = []

    def make_env():
        return Scripted([scripts[made[-1]]])  # make_agent(seed) comes first

    def make(seed):
        made.append(seed)
        return QLearning(4, 2, policy=EpsilonGreedy(0.5), seed=seed)

    res = train_seeds(make_env, make, 2, [3, 4], max_steps=5)
    assert made == [3, 4] and res.seeds == [3, 4] and len(res.runs) == len(res.agents) == 2
    assert res.agents[0].seed == 3 and res.agents[1].seed == 4
    assert res.returns.tolist() == [[1.0, 1.0], [3.0, 3.0]] and res.lengths.tolist() == [[1, 1], [2, 2]]
    assert res.mean.tolist() == [2.0, 2.0]
    assert res.ci95 == pytest.approx([1.96 * math.sqrt(2) / math.sqrt(2)] * 2)  # sd of (1, 3) is √2
    capped = train_seeds(lambda: Scripted([forever()]), make, 1, [0], max_steps=4)  # kwargs reach train
    assert capped.lengths.tolist() == [[4]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one seed: a zero band, not a NaN one with a warning
        single = train_seeds(lambda: Scripted([scripts[4]]), make, 3, [9])
    assert single.ci95.tolist() == [0.0, 0.0, 0.0] and single.mean.tolist() == [3.0] * 3
    with pytest.raises(ValueError, match="^seeds must name at least one seed, got none$"):
        train_seeds(make_env, make, 2, [])


# -- Monte Carlo evaluation --------------------------------------------------------------------
class Walk(Scripted):
    """The scripted states: s' is given; the reset state is the episode's first ``start``."""

    def __init__(self, episodes, starts):
        super().__init__(episodes)
        self.starts = starts

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed, options=options)
        return self.starts[(len(self.seeds) - 1) % len(self.starts)], {}


UNIFORM = np.full((4, 2), 0.5)
# episode A: 0 -> 1 -> 0 -> end, rewards 1, 2, 4; episode B: 0 -> end, reward 2
A = [(1, 1.0, False, False, {}), (0, 2.0, False, False, {}), (3, 4.0, True, False, {})]
B = [(3, 2.0, True, False, {})]


def test_mc_evaluation_first_visit_by_hand():
    # γ = 0.5, returns backwards in A: 4, then 2 + 2 = 4, then 1 + 2 = 3; in B: 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # states never visited are NaN, quietly
        est = mc_evaluate(Walk([A, B], [0]), UNIFORM, 2, gamma=0.5, first_visit=True, seed=0)
    assert est.counts.tolist() == [2, 1, 0, 0]
    assert est.V[:2].tolist() == [2.5, 4.0] and np.isnan(est.V[2:]).all()
    # the unbiased variance of (3, 2) is 0.5, so se = sqrt(0.5 / 2) = 0.5; one sample: se 0
    assert est.se[:2].tolist() == pytest.approx([0.5, 0.0]) and np.isnan(est.se[2:]).all()


def test_mc_evaluation_every_visit_by_hand():
    est = mc_evaluate(Walk([A, B], [0]), UNIFORM, 2, gamma=0.5, first_visit=False, seed=0)
    # state 0: returns 3 and 4 from A, 2 from B: mean 3, unbiased variance 1, se sqrt(1/3)
    assert est.counts.tolist() == [3, 1, 0, 0]
    assert est.V[:2].tolist() == pytest.approx([3.0, 4.0])
    assert est.se[0] == pytest.approx(math.sqrt(1 / 3))


def test_mc_evaluation_steps_and_starts():
    env = Walk([[(2, 1.0, False, False, {})] * 5, [(1, 3.0, False, True, {}), (2, 9.0, False, False, {})]], [0, 1])
    est = mc_evaluate(env, UNIFORM, 3, gamma=1.0, seed=4, starts=["a", "b"], max_steps=2)
    assert env.seeds == [4, None, None]
    assert env.options == [{"start": "a"}, {"start": "b"}, {"start": "a"}]  # exploring starts, in turn
    # episode 1 is cut at 2 steps: 0 -> 2 -> 2 with returns 2, 1; episode 2 stops at its truncation: 1 alone, 3;
    # episode 3 is like the first
    assert len(env.actions) == 2 + 1 + 2
    assert est.counts.tolist() == [2, 1, 2, 0]
    assert est.V[:3].tolist() == [2.0, 3.0, 1.0]
    plain = Walk([B], [0])
    mc_evaluate(plain, UNIFORM, 2, gamma=0.9)
    assert plain.options == [None, None] and plain.seeds == [None, None]




def test_mc_evaluation_samples_actions_from_the_rows_cdf():
    pi = np.array([[0.5, 0.5], [0.0, 1.0], [0.7, 0.3], [0.5, 0.5]])
    env = Walk([[(1, 0.0, False, False, {}), (2, 0.0, False, False, {}), (2, 0.0, False, False, {}),
                 (0, 0.0, False, False, {}), (3, 0.0, True, False, {})]], [0])
    # 0.5 is the first action's upper end: the second's; u = 0 at state 1 cannot take action 0 (probability 0)
    mc_evaluate(env, pi, 1, gamma=1.0, seed=Uniforms(0.5, 0.0, 0.69, 0.7, 0.49))
    assert env.actions == [1, 1, 0, 1, 0]


def test_mc_evaluation_a_row_a_rounding_short_of_one_never_takes_an_impossible_action():
    row = [0.7, 0.2, 0.1, 0.0]  # sums to 1 − 2^-53 in floating point
    assert np.cumsum(row)[-1] < 1.0
    env = Walk([[(0, 0.0, True, False, {})]], [0])
    env.action_space = spaces.Discrete(4)
    mc_evaluate(env, np.array([row] * 4), 1, gamma=1.0, seed=Uniforms(math.nextafter(1.0, 0.0)))
    assert env.actions == [2]  # the last action the row allows, not 3


@pytest.mark.parametrize("kwargs,message", [
    ({"pi": np.full((4, 3), 1 / 3)}, r"^pi must be a \(4, 2\) array of action probabilities, rows summing to 1$"),
    ({"pi": np.array([[1.5, -0.5]] * 4)}, r"^pi must be a \(4, 2\) array"),
    ({"pi": np.full((4, 2), 0.6)}, r"^pi must be a \(4, 2\) array"),
    ({"gamma": 1.5}, r"^gamma must be in \[0, 1\], got 1.5$"),
    ({"gamma": -0.5}, r"^gamma must be in \[0, 1\], got -0.5$"),
    ({"episodes": 0}, "^episodes and max_steps must be >= 1, got 0 and 1000$"),
    ({"max_steps": 0}, "^episodes and max_steps must be >= 1, got 1 and 0$"),
    ({"starts": []}, r"^starts must name at least one start \(or be None for the env's own\), got none$"),
])
def test_mc_evaluation_refusals(kwargs, message):
    args = {"pi": UNIFORM, "episodes": 1, "gamma": 0.9, **kwargs}
    with pytest.raises(ValueError, match=message):
        mc_evaluate(Walk([B], [0]), args.pop("pi"), args.pop("episodes"), **args)


def test_mc_evaluation_edges_of_the_ranges_are_accepted():
    for gamma in (0.0, 1.0):
        est = mc_evaluate(Walk([A], [0]), UNIFORM, 1, gamma=gamma, max_steps=1)
        assert est.V[0] == 1.0  # one step only: the first reward


def test_soft_shortest_path_policy_by_hand():
    lay = load_layout("grid3x3")  # S.. / .#. / ..G, five actions
    pi = soft_shortest_path_policy(lay, epsilon=0.2)
    assert np.allclose(pi.sum(axis=1), 1.0)
    goal = lay.cell_index((2, 2))
    assert pi[goal].tolist() == [0.2] * 5  # goal cells: uniform
    # from (1, 2), action 3 leads to the goal: 1 − ε + ε/5 = 0.84, the others ε/5 = 0.04
    assert pi[lay.cell_index((1, 2))].tolist() == pytest.approx([0.04, 0.04, 0.04, 0.84, 0.04])
    assert pi[lay.cell_index((2, 1))].tolist() == pytest.approx([0.04, 0.04, 0.84, 0.04, 0.04])
    default = soft_shortest_path_policy(lay)
    assert default[lay.cell_index((0, 0))].max() == pytest.approx(1 - 0.3 + 0.06)  # ε = 0.3 by default
