"""The linear agents of learning/linear.py case by case, each value worked by hand: the one-step
updates (SARSA, Q-learning with and without a mask, Expected SARSA with a tie), SARSA(λ) with
replacing and accumulating traces, true online SARSA(λ), the traces' resets, a feature active
twice, λ = 0 as one-step SARSA, the refusals to their end and the save/load round trip."""

import re

import numpy as np
import pytest

from learning import EpsilonGreedy, Greedy, load_agent
from learning.linear import (LINEAR_AGENTS, LinearExpectedSARSA, LinearQLearning, LinearSARSA, LinearSARSALambda,
                             LinearTrueOnlineSARSALambda)

# 6 features x 3 actions. With 2 tilings a state is 2 active features:
#   s  = [0, 1]: values [1+2, 4−1, 0+0] = [3, 3, 0]    (a tie between actions 0 and 1)
#   s2 = [2, 4]: values [0.5, 1.5, 1.0]                 (max 1.5 at action 1)
#   s3 = [2, 3]: values [2, 2, 1]                       (a tie between actions 0 and 1)
W = np.array([[1.0, 4.0, 0.0],
              [2.0, -1.0, 0.0],
              [0.5, 1.5, 1.0],
              [1.5, 0.5, 0.0],
              [0.0, 0.0, 0.0],
              [0.0, 0.0, 0.0]])
S, S2, S3 = np.array([0, 1]), np.array([2, 4]), np.array([2, 3])


def _agent(cls, **kwargs):
    # alpha 0.5 over 2 tilings: each active weight moves by 0.25 of the error; gamma 0.9
    kw = dict(n_tilings=2, alpha=0.5, gamma=0.9, policy=Greedy(), seed=0) | kwargs
    agent = cls(6, 3, **kw)
    agent.q[:] = W
    return agent


def _moved(w00, w10):
    """W with only the two weights of (s, a) = ([0, 1], 0) changed."""
    out = W.copy()
    out[0, 0], out[1, 0] = w00, w10
    return out


def test_the_values_are_the_sums_of_the_active_rows():
    agent = _agent(LinearSARSA)
    assert agent.values(S).tolist() == [3.0, 3.0, 0.0] and agent.values(S2).tolist() == [0.5, 1.5, 1.0]
    assert agent._q(S2, 2) == 1.0


@pytest.mark.parametrize("terminated, truncated, w", [
    # target 1 + 0.9 Q(s2, 2) = 1 + 0.9 = 1.9, δ = 1.9 − 3 = −1.1: each weight −0.25·1.1 = −0.275
    (False, False, (0.725, 1.725)),
    (False, True, (0.725, 1.725)),  # a time limit still bootstraps
    # terminal: target 1, δ = −2, each weight −0.5
    (True, False, (0.5, 1.5)),
])
def test_linear_sarsa_by_hand(terminated, truncated, w):
    agent = _agent(LinearSARSA)
    agent.update(S, 0, 1.0, S2, 2, terminated, truncated)
    assert agent.q == pytest.approx(_moved(*w), abs=1e-12)
    # the state's own value moved by α δ: 3 − 0.5·1.1 = 2.45 (or 3 − 0.5·2 = 2)
    assert agent._q(S, 0) == pytest.approx(2.45 if not terminated else 2.0, abs=1e-12)


@pytest.mark.parametrize("mask, terminated, w", [
    # target 1 + 0.9 · max(0.5, 1.5, 1.0) = 2.35, δ = −0.65, each weight −0.1625
    (None, False, (0.8375, 1.8375)),
    # the best action masked out: max(0.5, 1.0) = 1.0, target 1.9, δ = −1.1, each −0.275
    ([True, False, True], False, (0.725, 1.725)),
    ([True, False, True], True, (0.5, 1.5)),  # terminal: target 1, the mask is not read
])
def test_linear_q_learning_by_hand(mask, terminated, w):
    agent = _agent(LinearQLearning)
    agent.update(S, 0, 1.0, S2, 2, terminated, False, mask)
    assert agent.q == pytest.approx(_moved(*w), abs=1e-12)


@pytest.mark.parametrize("mask, terminated, w", [
    # ε = 0.3 over 3 actions, s3's values [2, 2, 1] tie: π = 0.1 + 0.35, 0.1 + 0.35, 0.1, so the
    # expectation is 0.45·2 + 0.45·2 + 0.1·1 = 1.9; target 1 + 0.9·1.9 = 2.71, δ = −0.29, each −0.0725
    (None, False, (0.9275, 1.9275)),
    # action 0 masked: π = 0, 0.15 + 0.7, 0.15; expectation 1.7 + 0.15 = 1.85, target 2.665,
    # δ = −0.335, each −0.08375
    ([False, True, True], False, (0.91625, 1.91625)),
    (None, True, (0.5, 1.5)),  # terminal: target 1
])
def test_linear_expected_sarsa_by_hand(mask, terminated, w):
    agent = _agent(LinearExpectedSARSA, policy=EpsilonGreedy(0.3))
    agent.update(S, 0, 1.0, S3, 2, terminated, False, mask)
    assert agent.q == pytest.approx(_moved(*w), abs=1e-12)


@pytest.mark.parametrize("cls", [LinearSARSA, LinearQLearning, LinearExpectedSARSA])
def test_a_feature_active_twice_moves_twice(cls):
    # s = [1, 1] (two tilings on one hashed index): Q(s, 0) = 2 + 2 = 4; s2 = [2, 2] has values
    # [1, 3, 2], so SARSA's a2 = 1, the max and Greedy's expectation are all 3: target 1 + 2.7 = 3.7,
    # δ = −0.3, and the weight is in Q twice, so it moves twice: 2 − 2·0.25·0.3 = 1.85 (Q 3.7, the target:
    # the step along x, |x|² = 4, is 0.25·4 = 1)
    agent = _agent(cls)
    agent.update(np.array([1, 1]), 0, 1.0, np.array([2, 2]), 1, False, False)
    want = W.copy()
    want[1, 0] = 1.85
    assert agent.q == pytest.approx(want, abs=1e-12)


def _two_steps(agent):
    """From zero weights (6 features x 2 actions, step 0.25, γ 0.9, λ 0.5): ([0, 1], 0) gets reward 1
    and leads to ([1, 2], 0), which gets reward 2 and ends the episode (its successor ([0, 3], 0) is
    worth 0.25 then, which a terminal step must not read)."""
    agent.begin_episode()
    agent.update(np.array([0, 1]), 0, 1.0, np.array([1, 2]), 0, False, False)
    agent.update(np.array([1, 2]), 0, 2.0, np.array([0, 3]), 0, True, False)
    return agent.q[:, 0].tolist(), agent.q[:, 1].tolist()


@pytest.mark.parametrize("trace, w", [
    # step 1: δ = 1 − 0 = 1, z = 1 on features 0, 1: w0 = w1 = 0.25.
    # step 2: z ← 0.45 z; replacing sets z1 = z2 = 1 (z0 0.45), accumulating z1 = 1.45, z2 = 1;
    # δ = 2 − (w1 + w2) = 1.75, w += 0.25·1.75 z = 0.4375 z:
    #   replacing    w0 = 0.25 + 0.196875, w1 = 0.25 + 0.4375, w2 = 0.4375
    #   accumulating w0 = 0.25 + 0.196875, w1 = 0.25 + 0.634375, w2 = 0.4375
    ("replacing", [0.446875, 0.6875, 0.4375, 0.0, 0.0, 0.0]),
    ("accumulating", [0.446875, 0.884375, 0.4375, 0.0, 0.0, 0.0]),
])
def test_linear_sarsa_lambda_by_hand(trace, w):
    agent = LinearSARSALambda(6, 2, n_tilings=2, alpha=0.5, gamma=0.9, lam=0.5, trace=trace, policy=Greedy(), seed=0)
    w0, w1 = _two_steps(agent)
    assert w0 == pytest.approx(w, abs=1e-12) and w1 == [0.0] * 6
    assert not agent.z.any()  # the episode ended: its traces are gone


def test_an_accumulating_trace_counts_a_feature_active_twice_twice():
    # s = [1, 1], reward 1, terminal: z1 = 2 (replacing: 1); δ = 1, w1 = 0.25·2 = 0.5 (replacing 0.25)
    for trace, w1 in (("accumulating", 0.5), ("replacing", 0.25)):
        agent = LinearSARSALambda(6, 2, n_tilings=2, alpha=0.5, gamma=0.9, lam=0.5, trace=trace, seed=0)
        agent.update(np.array([1, 1]), 0, 1.0, np.array([2, 3]), 0, True, False)
        assert agent.q[1, 0] == w1 and np.count_nonzero(agent.q) == 1


def test_true_online_sarsa_lambda_by_hand():
    # step 1: Q = Q' = 0, δ = 1, zᵀx = 0: z0 = z1 = 1, w += 0.25·(1 + 0 − 0) z: w0 = w1 = 0.25; Q_old = 0.
    # step 2: Q = w1 + w2 = 0.25, terminal Q' = 0, δ = 1.75, zᵀx = z1 + z2 = 1;
    #   z ← 0.45 z + (1 − 0.25·0.9·0.5·1) x: z0 = 0.45, z1 = 0.45 + 0.8875 = 1.3375, z2 = 0.8875;
    #   w += 0.25·(1.75 + 0.25 − 0) z = 0.5 z: w0 = 0.475, w1 = 0.91875, w2 = 0.44375;
    #   w −= 0.25·(0.25 − 0) x: w1 = 0.85625, w2 = 0.38125
    agent = LinearTrueOnlineSARSALambda(6, 2, n_tilings=2, alpha=0.5, gamma=0.9, lam=0.5, policy=Greedy(), seed=0)
    w0, w1 = _two_steps(agent)
    assert w0 == pytest.approx([0.475, 0.85625, 0.38125, 0.0, 0.0, 0.0], abs=1e-12) and w1 == [0.0] * 6
    assert not agent.z.any() and agent.q_old == 0.0


def test_true_online_sarsa_lambda_with_a_feature_active_twice():
    # s = [1, 1], reward 1, terminal, from zero weights: δ = 1, zᵀx = 0, z1 = 2·(1 − 0) = 2 (x1 = 2),
    # w1 = 0.25·(1 + 0 − 0)·2 = 0.5, so Q(s) = 2·0.5 = 1 (with x1 counted once: z1 = 1, w1 = 0.25)
    agent = LinearTrueOnlineSARSALambda(6, 2, n_tilings=2, alpha=0.5, gamma=0.9, lam=0.5, seed=0)
    agent.update(np.array([1, 1]), 0, 1.0, np.array([2, 3]), 0, True, False)
    assert agent.q[1, 0] == 0.5 and np.count_nonzero(agent.q) == 1
    # then from w1 = 0.5 (Q = 1), non-terminal, reward 0 to ([2, 3], 0) worth 0: δ = −1, zᵀx = 0 (reset);
    # z1 = 2, w += 0.25·(−1 + 1 − 0)·z = 0, w −= 0.25·(1 − 0)·x: w1 = 0.5 − 0.5 = 0
    agent.update(np.array([1, 1]), 0, 0.0, np.array([2, 3]), 0, False, False)
    assert agent.q[1, 0] == 0.0 and agent.z[1, 0] == 2.0


def _states_with_repeats(rng, n, d, size):
    states = [rng.integers(d, size=n) for _ in range(size)]
    assert any(len(set(s.tolist())) < n for s in states)  # some feature is active twice somewhere
    return states


@pytest.mark.parametrize("make", [
    lambda **kw: LinearSARSALambda(lam=0.0, trace="accumulating", **kw),
    lambda **kw: LinearTrueOnlineSARSALambda(lam=0.0, **kw),
], ids=["accumulating", "true-online"])
def test_lambda_zero_is_one_step_sarsa_even_with_a_feature_active_twice(make):
    # λ = 0: z = x after every step, so w += α/n δ x, one-step SARSA's update (true online: the two
    # Q − Q_old terms cancel); γ < 1, α/n = 0.2 with n = 3, episodes ending by both kinds of end
    rng = np.random.default_rng(7)
    d, A, n = 5, 2, 3
    kw = dict(n_tilings=n, alpha=0.6, gamma=0.8, policy=Greedy(), seed=0)
    one, lam0 = LinearSARSA(d, A, **kw), make(n_features=d, n_actions=A, **kw)
    states = _states_with_repeats(rng, n, d, 13)
    actions, rewards = rng.integers(A, size=13), rng.normal(size=12)
    for agent in (one, lam0):
        agent.begin_episode()
        for t in range(12):
            agent.update(states[t], int(actions[t]), float(rewards[t]), states[t + 1], int(actions[t + 1]),
                         t == 5, t == 11)
    assert np.abs(one.q).sum() > 1.0 and lam0.q == pytest.approx(one.q, abs=1e-12)


def _bump(agent):
    # a step whose result shows every trace: s = [3, 4], reward 1 to ([5, 5], 1)
    agent.update(np.array([3, 4]), 1, 1.0, np.array([5, 5]), 1, False, False)


@pytest.mark.parametrize("cls, kw", [(LinearSARSALambda, dict(trace="replacing")),
                                     (LinearSARSALambda, dict(trace="accumulating")),
                                     (LinearTrueOnlineSARSALambda, {})])
@pytest.mark.parametrize("terminated, truncated", [(True, False), (False, True)])
def test_an_episodes_end_clears_the_traces(cls, kw, terminated, truncated):
    # after an end (terminal or a time limit) the next step starts from zero traces (and Q_old 0),
    # begin_episode or not: it moves the weights exactly as it would on a fresh agent with these weights
    agent = _agent(cls, lam=0.5, **kw)
    agent.update(S, 0, 1.0, S2, 2, False, False)
    agent.update(S2, 2, 2.0, S3, 1, terminated, truncated)
    assert not agent.z.any()
    fresh = _agent(cls, lam=0.5, **kw)
    fresh.q[:] = agent.q
    _bump(agent)
    _bump(fresh)
    assert np.array_equal(agent.q, fresh.q) and np.array_equal(agent.z, fresh.z)


@pytest.mark.parametrize("cls, kw", [(LinearSARSALambda, dict(trace="replacing")),
                                     (LinearSARSALambda, dict(trace="accumulating")),
                                     (LinearTrueOnlineSARSALambda, {})])
def test_begin_episode_clears_the_traces_of_an_abandoned_episode(cls, kw):
    agent = _agent(cls, lam=0.5, **kw)
    agent.update(S, 0, 1.0, S3, 1, False, False)  # the episode left mid-way: z ≠ 0, Q_old = Q(s3, 1) = 2
    assert agent.z.any()
    agent.begin_episode()
    fresh = _agent(cls, lam=0.5, **kw)  # as it is made: begin_episode leaves the agent so
    fresh.q[:] = agent.q
    assert np.array_equal(agent.z, fresh.z) and getattr(agent, "q_old", 0.0) == getattr(fresh, "q_old", 0.0) == 0.0
    _bump(agent)
    _bump(fresh)
    assert np.array_equal(agent.q, fresh.q)


def test_true_online_sarsa_lambda_needs_no_begin_episode_call():
    # a fresh agent starts with zero traces and Q_old 0, as begin_episode leaves it
    a, b = _agent(LinearTrueOnlineSARSALambda, lam=0.5), _agent(LinearTrueOnlineSARSALambda, lam=0.5)
    assert a.q_old == 0.0 and not a.z.any()
    b.begin_episode()
    for agent in (a, b):
        agent.update(S, 0, 1.0, S2, 2, False, False)
    # Q = 3, Q' = 1, δ = 1 + 0.9 − 3 = −1.1, zᵀx = 0, z = x; w += 0.25·(−1.1 + 3 − 0) x − 0.25·3 x
    # = 0.25·(−1.1) x: the one-step update, each weight −0.275
    assert np.array_equal(a.q, b.q) and a.q == pytest.approx(_moved(0.725, 1.725), abs=1e-12)


# --- construction: the defaults, the boundaries, the refusals to their end -------------------------

def test_the_defaults():
    agent = LinearSARSALambda(6, 3, n_tilings=1)
    assert (agent.alpha, agent.step, agent.gamma, agent.lam, agent.trace) == (0.5, 0.5, 1.0, 0.9, "replacing")
    assert LinearTrueOnlineSARSALambda(6, 3, n_tilings=1).lam == 0.9


def test_alpha_is_the_whole_estimates_step_up_to_the_number_of_tilings():
    # α = n is allowed (each weight then moves by the whole error: step 1), and α in (1, n] too
    for alpha, step in ((4.0, 1.0), (1.5, 0.375), (4, 1.0)):
        agent = LinearSARSA(6, 3, n_tilings=4, alpha=alpha)
        assert agent.alpha == alpha and agent.step == step and agent.hyperparameters()["alpha"] == alpha


def test_q_init_is_the_whole_estimates_start():
    # q_init 3 over 2 tilings: each weight 1.5, every state's value 3
    agent = LinearSARSA(6, 3, n_tilings=2, q_init=3.0)
    assert np.all(agent.q == 1.5) and agent.values(S).tolist() == [3.0] * 3 and agent.q_init == 3.0


def test_the_given_policy_is_kept():
    policy = EpsilonGreedy(0.3)
    assert LinearSARSA(6, 3, n_tilings=2, policy=policy).policy is policy


def _refused(message, *args, cls=LinearSARSA, **kwargs):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        cls(*args, **kwargs)


@pytest.mark.parametrize("n_tilings", [0, 2.5, "2"])
def test_bad_tilings_are_refused_with_the_whole_message(n_tilings):
    _refused(f"n_tilings must be an integer >= 1, got {n_tilings!r}", 6, 3, n_tilings=n_tilings)


@pytest.mark.parametrize("alpha", [0, 0.0, -0.5, 4.5, "0.5", None])
def test_bad_alphas_are_refused_with_the_whole_message(alpha):
    _refused(f"alpha must be in (0, 4] (the step of the whole estimate; each of the 4 active weights moves by "
             f"alpha/4), got {alpha!r}", 6, 3, n_tilings=4, alpha=alpha)


def test_omega_is_refused_and_other_unknown_keywords_too():
    # the weights' step is constant: a visit-count step size would be kept and never used
    _refused("omega: the linear agents use a constant alpha, got omega=0.5", 6, 3, n_tilings=2, omega=0.5)
    assert LinearSARSA(6, 3, n_tilings=2, omega=None).hyperparameters()["omega"] is None  # as load_agent passes it
    with pytest.raises(TypeError, match="unexpected keyword argument 'lamda'"):
        LinearSARSA(6, 3, n_tilings=2, lamda=0.9)


@pytest.mark.parametrize("cls", [LinearSARSALambda, LinearTrueOnlineSARSALambda])
def test_lambda_is_in_the_closed_unit_interval(cls):
    for lam in (0.0, 1.0, 0):
        assert cls(6, 3, n_tilings=2, lam=lam).lam == lam
    for lam in (-0.1, 1.5, 2.0):
        _refused(f"lam must be in [0, 1], got {lam!r}", 6, 3, cls=cls, n_tilings=2, lam=lam)


def test_an_unknown_trace_is_refused_with_the_whole_message():
    _refused("trace must be one of replacing, accumulating, got 'dutch'", 6, 3, cls=LinearSARSALambda,
             n_tilings=2, trace="dutch")


# --- saving and loading ------------------------------------------------------------------------------

@pytest.mark.parametrize("algorithm", sorted(LINEAR_AGENTS))
def test_each_linear_agent_round_trips_through_its_file(tmp_path, algorithm):
    cls = LINEAR_AGENTS[algorithm]
    extra = {"linear-sarsa-lambda": dict(lam=0.7, trace="accumulating"),
             "linear-true-online-sarsa": dict(lam=0.7)}.get(algorithm, {})
    # α 1.5 over 2 tilings: above the tabular agents' 1, which the file must bring back
    agent = cls(6, 3, n_tilings=2, alpha=1.5, gamma=0.9, q_init=2.0, policy=EpsilonGreedy(0.2), seed=4, **extra)
    rng = np.random.default_rng(11)
    for _ in range(5):
        s, s2 = rng.integers(6, size=2), rng.integers(6, size=2)
        agent.update(s, agent.act(s), float(rng.normal()), s2, agent.act(s2), False, False)
    back = load_agent(agent.save(tmp_path / "agent.npz"))
    assert type(back) is cls and back.algorithm == algorithm
    want = {"alpha": 1.5, "gamma": 0.9, "omega": None, "q_init": 2.0, "seed": 4, "n_tilings": 2,
            "policy": EpsilonGreedy(0.2).to_dict(), **extra}
    assert agent.hyperparameters() == want and back.hyperparameters() == want
    assert back.step == 0.75 and np.array_equal(back.q, agent.q)
    states = [rng.integers(6, size=2) for _ in range(20)]
    assert [back.act(s) for s in states] == [agent.act(s) for s in states]  # the Generator resumed too
