"""Eligibility traces: λ = 0 is one-step, Sutton & Barto's 19-state random walk, the online λ-return;
and by hand: an episode of each control rule (γλ < 1, a mask, a revisited pair), the sparse store
and its sweep every PRUNE_EVERY steps, TD(λ) prediction, and the settings refused at their ends."""

import math

import gymnasium as gym
import numpy as np
import pytest

from learning import (SARSA, EpsilonGreedy, Linear, QLearning, SARSALambda, TDLambda, TrueOnlineSARSALambda,
                      TrueOnlineTDLambda, WatkinsQLambda, load_agent, train)
from learning.traces import PRUNE_EVERY


def _policy():
    return EpsilonGreedy(Linear(1.0, 0.05, 150))


@pytest.mark.parametrize("trace", ["replacing", "accumulating", "dutch"])
@pytest.mark.parametrize("one_step,traced", [(SARSA, SARSALambda), (QLearning, WatkinsQLambda)])
def test_lambda_zero_is_the_one_step_agent_bit_for_bit(one_step, traced, trace):
    a = one_step(16, 4, alpha=0.3, gamma=0.95, policy=_policy(), seed=3)
    b = traced(16, 4, alpha=0.3, gamma=0.95, lam=0.0, trace=trace, policy=_policy(), seed=3)
    ra = train(gym.make("FrozenLake-v1"), a, 300, seed=3)
    rb = train(gym.make("FrozenLake-v1"), b, 300, seed=3)
    assert a.q.tobytes() == b.q.tobytes() and np.array_equal(ra.returns, rb.returns)


# -- the 19-state random walk (Sutton & Barto, 2nd ed., ch. 12) -----------------------------------
N_STATES = 19
TRUE_V = np.arange(1, N_STATES + 1) / 10.0 - 1.0  # -0.9 … 0.9
LEFT, RIGHT = -1, N_STATES  # the two terminal states


def walks(runs: int, episodes: int, seed: int = 0) -> list[list[list[tuple[int, float, int, bool]]]]:
    """Per run, per episode, the transitions (s, r, s', terminated) of a walk from the centre."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(runs):
        run = []
        for _ in range(episodes):
            s, ep = N_STATES // 2, []
            while True:
                s2 = s + (1 if rng.random() < 0.5 else -1)
                done = s2 in (LEFT, RIGHT)
                ep.append((s, -1.0 if s2 == LEFT else 1.0 if s2 == RIGHT else 0.0, s2, done))
                if done:
                    break
                s = s2
            run.append(ep)
        out.append(run)
    return out


WALKS = walks(100, 10)


def rms_error(make) -> float:
    """RMS error of the values over the first 10 episodes, averaged over the 100 runs."""
    errors = []
    for run in WALKS:
        learner = make()
        for ep in run:
            learner.begin_episode()
            for s, r, s2, done in ep:
                learner.update(s, r, s2 if not done else 0, done)
            errors.append(math.sqrt(np.mean((learner.v - TRUE_V) ** 2)))
    return float(np.mean(errors))


ALPHAS = (0.05, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0)


def curves() -> dict:
    out = {}
    for lam in (0.0, 0.4, 0.8, 0.9):
        for name, cls in (("accumulating", TDLambda), ("true-online", TrueOnlineTDLambda)):
            out[name, lam] = [rms_error(lambda: cls(N_STATES, alpha=a, gamma=1.0, lam=lam)) for a in ALPHAS]
    return out


def test_alpha_zero_keeps_the_initial_error():
    # the book's value, sqrt(mean(v_true^2)) = sqrt(0.3) with values initialised to 0
    assert rms_error(lambda: TDLambda(N_STATES, alpha=0.0, gamma=1.0, lam=0.8)) == pytest.approx(0.5477, abs=1e-4)


def test_td_lambda_has_the_books_shape_and_true_online_is_steadier():
    # one test that computes its curves (about 10 s) in its own call, not in a fixture: mutmut times
    # a test by its call alone and runs the quickest first, so a fixture's cost would make every
    # mutant of TDLambda a timeout before the tests by hand got to kill it
    curves_ = curves()
    _books_shape(curves_)
    _true_online_at_least_as_good(curves_)


def _books_shape(curves):
    best = {lam: ALPHAS[int(np.argmin(curves["accumulating", lam]))] for lam in (0.0, 0.4, 0.8, 0.9)}
    assert best[0.0] >= best[0.4] >= best[0.8] >= best[0.9] and best[0.0] > best[0.9]  # the best α shrinks
    assert min(curves["accumulating", 0.8]) < min(curves["accumulating", 0.0])  # λ = 0.8 beats λ = 0
    assert curves["accumulating", 0.9][-1] > 0.5  # large α with large λ goes wrong, as in the book


def _true_online_at_least_as_good(curves):
    for lam in (0.0, 0.4, 0.8, 0.9):  # each method at its own best α
        assert min(curves["true-online", lam]) <= min(curves["accumulating", lam]) + 1e-12, lam
    assert curves["true-online", 0.0] == pytest.approx(curves["accumulating", 0.0], abs=1e-12)  # λ = 0: TD(0)
    assert max(curves["true-online", 0.9]) < max(curves["accumulating", 0.9])  # and far steadier at large α


def online_lambda_return(transitions, v0: np.ndarray, alpha: float, gamma: float, lam: float) -> list[np.ndarray]:
    """The online λ-return algorithm (Sutton & Barto, 2nd ed., §12.4): at every horizon h, redo the
    episode's updates from ``v0`` toward the truncated λ-returns G_t^{λ|h}, bootstrapping from the
    values of the horizon that reached each state. Returns the values after each step. O(T³)."""
    T = len(transitions)
    states = [t[0] for t in transitions] + [transitions[-1][2]]
    rewards = [t[1] for t in transitions]
    done_at_end = transitions[-1][3]
    diag = [v0.copy()]  # theta_k^k, k = 0..T
    for h in range(1, T + 1):
        def boot(k):  # value of S_k under the weights of horizon k - 1 (0 at a terminal state)
            if k == T and done_at_end:
                return 0.0
            return diag[k - 1][states[k]]
        theta = v0.copy()
        for t in range(h):
            n_max = h - t
            returns = []
            for n in range(1, n_max + 1):
                g = sum(gamma ** (i - 1) * rewards[t + i - 1] for i in range(1, n + 1)) + gamma ** n * boot(t + n)
                returns.append(g)
            g_lam = (1 - lam) * sum(lam ** (n - 1) * returns[n - 1] for n in range(1, n_max)) \
                + lam ** (n_max - 1) * returns[n_max - 1]
            theta[states[t]] += alpha * (g_lam - theta[states[t]])
        diag.append(theta)
    return diag[1:]


def test_true_online_td_equals_the_online_lambda_return_at_every_step():
    ep = min((e for run in WALKS for e in run if len(e) >= 25), key=len)  # a whole episode, ending in a reward
    assert ep[-1][3] and ep[-1][1] != 0.0
    v0 = np.random.default_rng(7).normal(0, 0.5, N_STATES)  # values that every step changes
    for lam, gamma in ((0.8, 1.0), (0.5, 0.9)):
        ref = online_lambda_return(ep, v0, 0.3, gamma, lam)
        td = TrueOnlineTDLambda(N_STATES, alpha=0.3, gamma=gamma, lam=lam)
        td.v[:] = v0
        td.begin_episode()
        for k, (s, r, s2, done) in enumerate(ep):
            td.update(s, r, s2 if not done else 0, done)
            assert np.max(np.abs(td.v - ref[k])) < 1e-10, (lam, k)
            assert np.max(np.abs(td.v - v0)) > 0
    accumulating = TDLambda(N_STATES, alpha=0.3, gamma=1.0, lam=0.8)
    accumulating.v[:] = v0
    for s, r, s2, done in ep:
        accumulating.update(s, r, s2 if not done else 0, done)
    assert np.max(np.abs(accumulating.v - online_lambda_return(ep, v0, 0.3, 1.0, 0.8)[-1])) > 1e-6


# -- control: traces, cuts, cut-offs --------------------------------------------------------------
def test_traces_start_empty_and_end_at_a_terminal_state():
    agent = SARSALambda(4, 2, alpha=0.5, gamma=1.0, lam=1.0, trace="accumulating", seed=0)
    agent.begin_episode()
    agent.update(0, 1, 0.0, 1, 1, False, False)
    agent.update(1, 1, 0.0, 2, 0, False, False)
    assert agent._e.n == 2
    agent.update(2, 0, 1.0, 3, None, True, False)
    assert agent._e.n == 0
    assert agent.q[2, 0] == agent.q[1, 1] == agent.q[0, 1] == pytest.approx(0.5)  # λ = γ = 1: the whole path
    agent.update(0, 1, 0.0, 1, 1, False, False)
    agent.begin_episode()
    assert agent._e.n == 0


def test_a_cut_off_bootstraps_and_the_trace_kinds_differ():
    for trace, expected in (("accumulating", 2.0), ("replacing", 1.0), ("dutch", 1.5)):
        agent = SARSALambda(2, 2, alpha=0.5, gamma=1.0, lam=1.0, trace=trace, seed=0)
        agent.begin_episode()
        agent.update(0, 0, 0.0, 0, 0, False, False)  # a self-loop: the pair is visited twice
        agent._visit(0, 0)
        assert agent._e.val[0] == pytest.approx(expected), trace
    agent = SARSALambda(3, 2, alpha=1.0, gamma=0.5, lam=0.0, seed=0)
    agent.q[2, 1] = 8.0
    agent.update(0, 0, 1.0, 2, 1, False, True)  # truncated: r + γ Q(s', a')
    assert agent.q[0, 0] == pytest.approx(5.0)


def test_watkins_cuts_traces_after_an_exploratory_action_not_after_a_tie():
    agent = WatkinsQLambda(3, 3, alpha=0.5, gamma=1.0, lam=1.0, seed=0)
    agent.begin_episode()
    agent.q[1] = [1.0, 1.0, 0.0]
    agent.update(0, 0, 0.0, 1, 1, False, False)  # a' = 1 ties for the max: greedy, the trace lives on
    assert agent._e.n == 1
    agent.q[2] = [0.0, 3.0, 0.0]
    agent.update(1, 1, 0.0, 2, 0, False, False)  # a' = 0 is not greedy at s' = 2: traces cut
    assert agent._e.n == 0
    sarsa = SARSALambda(3, 3, alpha=0.5, gamma=1.0, lam=1.0, seed=0)
    sarsa.q[1] = [1.0, 1.0, 0.0]
    sarsa.q[2] = [0.0, 3.0, 0.0]
    sarsa.update(0, 0, 0.0, 1, 1, False, False)
    sarsa.update(1, 1, 0.0, 2, 0, False, False)
    assert sarsa._e.n == 2  # SARSA(λ) never cuts


def test_sparse_traces_drop_only_negligible_pairs():
    runs = []
    for threshold in (0.0, 1e-12):
        agent = SARSALambda(16, 4, alpha=0.2, gamma=0.99, lam=0.95, policy=_policy(), seed=1, threshold=threshold)
        train(gym.make("FrozenLake-v1"), agent, 200, seed=1)
        runs.append(agent.q.copy())
    assert np.max(np.abs(runs[0] - runs[1])) < 1e-9


def test_trace_agents_save_load_and_resume_bit_for_bit(tmp_path):
    for cls in (SARSALambda, WatkinsQLambda, TrueOnlineSARSALambda):
        kw = {} if cls is TrueOnlineSARSALambda else {"trace": "accumulating"}
        straight = cls(16, 4, alpha=0.2, gamma=0.95, lam=0.8, policy=_policy(), seed=5, **kw)
        env = gym.make("FrozenLake-v1")
        train(env, straight, 200, seed=5)
        paused = cls(16, 4, alpha=0.2, gamma=0.95, lam=0.8, policy=_policy(), seed=5, **kw)
        env2 = gym.make("FrozenLake-v1")
        train(env2, paused, 80, seed=5)
        resumed = load_agent(paused.save(tmp_path / f"{cls.algorithm}.npz", env=env2), env2)
        assert (resumed.lam, resumed.trace) == (0.8, kw.get("trace", "dutch"))
        train(env2, resumed, 120)
        assert resumed.q.tobytes() == straight.q.tobytes(), cls


def test_bad_trace_settings_are_refused():
    with pytest.raises(ValueError, match="lam must be in"):
        SARSALambda(2, 2, lam=1.5)
    with pytest.raises(ValueError, match="trace must be one of dutch for true-online-sarsa"):
        TrueOnlineSARSALambda(2, 2, trace="replacing")
    with pytest.raises(ValueError, match="trace must be one of"):
        WatkinsQLambda(2, 2, trace="sticky")


def test_trace_agents_learn_the_maze_from_the_cli(tmp_path):
    from testbed.cli import main
    code = main(["learn", "--kw", "layout=grid3x3", "--episodes", "60", "--eval-episodes", "10", "--algorithm",
                 "sarsa-lambda,q-lambda,true-online-sarsa", "--lam", "0.9", "--quiet", "--out", str(tmp_path)])
    assert code == 0
    from sim.recording import read_recording
    from testbed.verify import verify
    for algo in ("sarsa-lambda", "q-lambda", "true-online-sarsa"):
        rrd = next(tmp_path.glob(f"learn-*-{algo}.rrd"))
        rec = read_recording(rrd)
        assert rec.metadata["config"]["lam"] == 0.9
        from learning.record import read_learning
        assert read_learning(rec).eval_success.mean() == 1.0, algo
        assert verify(rec).status == "ok"


@pytest.mark.parametrize("trace", ["accumulating", "replacing"])
def test_with_one_action_sarsa_lambda_is_td_lambda(trace):
    """With a single action, Q(s, 0) is V(s) and SARSA(λ) is TD(λ): the control agents' traces,
    decay (γλ with γ < 1) and terminal handling are those of the prediction rules tested above."""
    for control, prediction in ((SARSALambda(N_STATES, 1, alpha=0.3, gamma=0.9, lam=0.7, trace=trace, seed=0),
                                 TDLambda(N_STATES, alpha=0.3, gamma=0.9, lam=0.7, trace=trace)),
                                (TrueOnlineSARSALambda(N_STATES, 1, alpha=0.3, gamma=0.9, lam=0.7, seed=0),
                                 TrueOnlineTDLambda(N_STATES, alpha=0.3, gamma=0.9, lam=0.7))):
        for ep in WALKS[5][:4]:
            control.begin_episode()
            prediction.begin_episode()
            for s, r, s2, done in ep:
                control.update(s, 0, r, s2 if not done else 0, None if done else 0, done, False)
                prediction.update(s, r, s2 if not done else 0, done)
            assert np.max(np.abs(control.q[:, 0] - prediction.v)) < 1e-12, type(control).__name__


def test_dutch_traces_on_repeated_visits():
    agent = SARSALambda(2, 2, alpha=0.5, gamma=1.0, lam=1.0, trace="dutch", seed=0)
    agent.begin_episode()
    for expected in (1.0, 1.5, 1.75):
        agent._visit(0, 0)
        assert agent._e.val[0] == pytest.approx(expected)


# -- by hand: one episode of updates, the sparse store, the settings refused -----------------------
def test_sarsa_lambda_episode_by_hand():
    # α = 0.5, γ = 0.9, λ = 0.5 (γλ = 0.45), replacing traces, Q(1, 1) = 2 to start
    agent = SARSALambda(4, 2, alpha=0.5, gamma=0.9, lam=0.5, trace="replacing", seed=0)
    agent.q[1, 1] = 2.0
    agent.begin_episode()
    agent.update(0, 0, 1.0, 1, 1, False, False)  # δ = 1 + 0.9·2 − 0 = 2.8: Q(0,0) = 1.4, e(0,0) -> 0.45
    assert agent.q[0, 0] == pytest.approx(1.4)
    agent.update(1, 1, 0.0, 2, 0, False, False)  # δ = 0 − 2 = −2: Q(0,0) −= 0.45, Q(1,1) −= 1
    assert (agent.q[0, 0], agent.q[1, 1]) == pytest.approx((0.95, 1.0))
    agent.update(2, 0, 3.0, 3, None, True, False)  # δ = 3: traces 0.2025, 0.45, 1
    np.testing.assert_allclose(agent.q[:3], [[0.95 + 1.5 * 0.2025, 0.0], [0.0, 1.0 + 1.5 * 0.45], [1.5, 0.0]])
    assert agent._e.n == 0


def test_watkins_q_lambda_by_hand_with_a_mask():
    # the max, and whether a' is greedy, are judged over the allowed actions only
    agent = WatkinsQLambda(3, 3, alpha=0.5, gamma=0.5, lam=1.0, seed=0)
    agent.q[1] = [4.0, 9.0, 2.0]
    agent.begin_episode()
    agent.update(0, 0, 1.0, 1, 0, False, False, mask=[1, 0, 1])  # target 1 + 0.5·4; a' = 0 is greedy there
    assert agent.q[0, 0] == pytest.approx(1.5) and agent._e.n == 1
    assert agent._e.val[0] == pytest.approx(0.5)  # decayed by γλ
    agent.update(1, 0, 0.0, 2, 1, False, False)  # Q(2, ·) all 0: a' = 1 ties for the max, the traces live
    assert agent._e.n == 2
    agent.update(2, 1, 2.0, 0, None, True, False)  # a terminal step: traces end
    assert agent._e.n == 0


def test_true_online_sarsa_by_hand():
    # α = 0.5, γ = 1, λ = 0.5: the dutch trace and the Q_old correction, step by step
    agent = TrueOnlineSARSALambda(3, 2, alpha=0.5, gamma=1.0, lam=0.5, seed=0)
    agent.q[1, 0] = 2.0
    agent.begin_episode()
    agent.update(0, 1, 1.0, 1, 0, False, False)
    # δ = 1 + 2 − 0 = 3; e(0,1) = 1; Q(0,1) += 0.5·(3 + 0 − 0)·1 − 0.5·(0 − 0) = 1.5; Q_old = 2
    assert agent.q[0, 1] == pytest.approx(1.5) and agent._q_old == 2.0
    agent.update(1, 0, 0.0, 2, 1, False, False)
    # δ = 0 + 0 − 2 = −2; e(0,1) = 0.5, e(1,0) = 1 − 0.5·0.5·0 = 1
    # Q += 0.5·(−2 + 2 − 2)·e: Q(0,1) = 1.5 − 0.5, Q(1,0) = 2 − 1 − 0.5·(2 − 2) = 1
    assert (agent.q[0, 1], agent.q[1, 0]) == pytest.approx((1.0, 1.0)) and agent._q_old == 0.0
    agent.update(1, 0, 4.0, 2, None, True, False)  # the pair again: e(1,0) = 0.5·1 + 1 − 0.5·0.5·1 = 1.25
    # δ = 4 − 1 = 3; Q(1,0) += 0.5·(3 + 1 − 0)·1.25 − 0.5·(1 − 0) = 2; e(0,1) = 0.25: Q(0,1) += 0.5
    assert (agent.q[0, 1], agent.q[1, 0]) == pytest.approx((1.5, 3.0))
    assert agent._e.n == 0 and agent._q_old == 0.0
    agent.q[1, 0] = 7.0
    agent._q_old = 5.0
    agent.begin_episode()  # Q_old starts each episode at 0
    assert agent._q_old == 0.0


def test_sparse_traces_by_hand():
    from learning.traces import _SparseTraces
    e = _SparseTraces(6)
    assert [e.slot(4), e.slot(2), e.slot(4), e.slot(5)] == [0, 1, 0, 2]
    e.val[:3] = [0.5, 1e-3, 1e-2]
    e.prune(1e-2)  # 1e-3 goes; 1e-2 is at the threshold and stays
    assert e.n == 2 and e.idx[:2].tolist() == [4, 5] and e.val[:2].tolist() == [0.5, 1e-2]
    assert e.pos.tolist() == [-1, -1, -1, -1, 0, 1]
    e.prune(1e-3)  # nothing below: nothing moves
    assert e.n == 2 and e.idx[:2].tolist() == [4, 5]
    assert e.slot(2) == 2 and e.val[2] == 0.0  # a dropped pair comes back with an empty trace
    e.clear()
    assert e.n == 0 and e.pos.tolist() == [-1] * 6
    e.prune(0.5)  # an empty store prunes to nothing
    assert e.n == 0


def test_traces_are_pruned_every_16_steps():
    # γλ = 0.5 and threshold 0.1: after step k, the pair visited j steps before has 0.5^(j+1)
    agent = SARSALambda(40, 1, alpha=0.1, gamma=1.0, lam=0.5, trace="replacing", threshold=0.1, seed=0)
    agent.begin_episode()
    for k in range(PRUNE_EVERY - 1):
        agent.update(k, 0, 0.0, k + 1, 0, False, False)
    assert agent._e.n == PRUNE_EVERY - 1  # not yet: the small traces go on decaying
    agent.update(PRUNE_EVERY - 1, 0, 0.0, PRUNE_EVERY, 0, False, False)
    assert agent._e.n == 3  # 0.5, 0.25, 0.125 stay; 0.0625 and below go
    for k in range(PRUNE_EVERY, 2 * PRUNE_EVERY - 1):
        agent.update(k, 0, 0.0, k + 1, 0, False, False)
    assert agent._e.n == 3 + PRUNE_EVERY - 1  # the counter started again at the sweep
    true_online = TrueOnlineSARSALambda(40, 1, alpha=0.1, gamma=1.0, lam=0.5, threshold=0.1, seed=0)
    true_online.begin_episode()
    for k in range(PRUNE_EVERY - 1):
        true_online.update(k, 0, 0.0, k + 1, 0, False, False)
    assert true_online._e.n == PRUNE_EVERY - 1
    true_online.update(PRUNE_EVERY - 1, 0, 0.0, PRUNE_EVERY, 0, False, False)
    assert true_online._e.n == 4  # its newest trace is 1 after the step, not 0.5: 1, 0.5, 0.25, 0.125 stay
    for k in range(PRUNE_EVERY, 2 * PRUNE_EVERY - 1):
        true_online.update(k, 0, 0.0, k + 1, 0, False, False)
    assert true_online._e.n == 4 + PRUNE_EVERY - 1  # its counter, too, starts again at 0
    true_online.update(2 * PRUNE_EVERY - 1, 0, 0.0, 2 * PRUNE_EVERY, 0, False, False)
    assert true_online._e.n == 4


def test_lambda_settings_at_their_ends():
    for lam in (0.0, 1.0):
        assert SARSALambda(2, 2, lam=lam).lam == lam
    assert SARSALambda(2, 2, threshold=0.0).threshold == 0.0
    agent = WatkinsQLambda(2, 2, alpha=0.2, gamma=0.9, lam=0.7, trace="dutch", threshold=1e-9, seed=3)
    hp = agent.hyperparameters()
    assert "omega" not in hp and (hp["lam"], hp["trace"], hp["threshold"]) == (0.7, "dutch", 1e-9)
    assert SARSALambda(2, 2).trace == "replacing" and TrueOnlineSARSALambda(2, 2).trace == "dutch"
    assert SARSALambda(2, 2).lam == 0.9 and SARSALambda(2, 2).threshold == 1e-12
    assert SARSALambda(2, 2, q_init=2.0).q.tolist() == [[2.0, 2.0]] * 2


def test_true_online_sarsa_needs_no_begin_episode_call():
    # a fresh agent starts as a begun one, bit for bit: Q_old = 0 (on the first pair the correction
    # cancels in exact arithmetic, α(δ + Q − Q_old) − α(Q − Q_old) = αδ, but not in floating point)
    fresh = TrueOnlineSARSALambda(3, 2, alpha=0.3, gamma=0.9, lam=0.5, seed=0)
    begun = TrueOnlineSARSALambda(3, 2, alpha=0.3, gamma=0.9, lam=0.5, seed=0)
    begun.begin_episode()
    for agent in (fresh, begun):
        agent.q[0, 1], agent.q[1, 0] = 0.1, 0.2
        agent.update(0, 1, 0.1, 1, 0, False, False)
    assert fresh.q.tobytes() == begun.q.tobytes()
    assert fresh.q[0, 1] == pytest.approx(0.1 + 0.3 * (0.1 + 0.9 * 0.2 - 0.1))


def test_true_online_td_needs_no_begin_episode_call():
    # as for the control agent: V_old = 0 from the start (V_old = 1 gives 0.15400000000000003 here)
    fresh = TrueOnlineTDLambda(3, alpha=0.3, gamma=0.9, lam=0.5)
    begun = TrueOnlineTDLambda(3, alpha=0.3, gamma=0.9, lam=0.5)
    begun.begin_episode()
    for td in (fresh, begun):
        td.v[:2] = 0.1, 0.2
        td.update(0, 0.1, 1, False)
    assert fresh.v.tobytes() == begun.v.tobytes()
    assert fresh.v[0] == 0.154


@pytest.mark.parametrize("kwargs,message", [
    ({"lam": -0.1}, r"^lam must be in \[0, 1\], got -0.1$"),
    ({"lam": "0.5"}, r"^lam must be in \[0, 1\], got '0.5'$"),
    ({"threshold": 1.0}, r"^threshold must be in \[0, 1\), got 1.0$"),
    ({"threshold": -1e-3}, r"^threshold must be in \[0, 1\), got -0.001$"),
    ({"threshold": None}, r"^threshold must be in \[0, 1\), got None$"),
    ({"trace": "sticky"}, "^trace must be one of accumulating, replacing, dutch for sarsa-lambda, got 'sticky'$"),
])
def test_lambda_settings_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SARSALambda(2, 2, **kwargs)


@pytest.mark.parametrize("kwargs,message", [
    ({"trace": "dutch"}, "^trace must be accumulating or replacing, got 'dutch'$"),
    ({"n_states": 0}, "^n_states must be >= 1, got 0$"),
    ({"alpha": 1.5}, r"^alpha, gamma and lam must be in \[0, 1\], got 1.5, 0.9, 0.5$"),
    ({"gamma": -0.5}, r"^alpha, gamma and lam must be in \[0, 1\], got 0.1, -0.5, 0.5$"),
    ({"lam": 2.0}, r"^alpha, gamma and lam must be in \[0, 1\], got 0.1, 0.9, 2.0$"),
    ({"gamma": 1.5}, r"^alpha, gamma and lam must be in \[0, 1\], got 0.1, 1.5, 0.5$"),
])
def test_td_lambda_settings_refused(kwargs, message):
    args = {"n_states": 3, "alpha": 0.1, "gamma": 0.9, "lam": 0.5, **kwargs}
    with pytest.raises(ValueError, match=message):
        TDLambda(args.pop("n_states"), **args)


def test_td_lambda_settings_at_their_ends():
    for ends in ({"alpha": 0.0, "gamma": 0.0, "lam": 0.0}, {"alpha": 1.0, "gamma": 1.0, "lam": 1.0}):
        td = TDLambda(1, **ends)  # one state is enough
        assert (td.alpha, td.gamma, td.lam, td.v.shape) == (ends["alpha"], ends["gamma"], ends["lam"], (1,))


def test_td_lambda_by_hand():
    for trace, second in (("accumulating", 2.0), ("replacing", 1.0)):
        td = TDLambda(3, alpha=0.5, gamma=1.0, lam=1.0, trace=trace, v_init=1.0)
        assert td.v.tolist() == [1.0, 1.0, 1.0]
        td.begin_episode()
        td.update(0, 0.0, 0, False)  # a self-loop: δ = 0 + 1 − 1 = 0, e(0) = 1
        td.update(0, 2.0, 1, True)  # δ = 2 − 1 = 1: e(0) is 2 accumulating, 1 replacing
        assert td.v[0] == pytest.approx(1.0 + 0.5 * second), trace
    td = TDLambda(3, alpha=0.5, gamma=0.5, lam=0.5)
    td.v[:] = [0.0, 4.0, 0.0]
    td.update(0, 1.0, 1, False)  # δ = 1 + 0.5·4 = 3
    assert td.v[0] == 1.5 and td.e[0] == 0.25
    td.begin_episode()
    assert td.e.tolist() == [0.0, 0.0, 0.0]
    tot = TrueOnlineTDLambda(3, alpha=0.5, gamma=1.0, lam=0.5, v_init=2.0)
    assert tot.v.tolist() == [2.0, 2.0, 2.0]
    tot.update(0, 1.0, 1, False)  # δ = 1 + 2 − 2 = 1: V(0) += 0.5·(1 + 2 − 0)·1 − 0.5·(2 − 0) = 0.5
    assert tot.v[0] == pytest.approx(2.5) and tot.v_old == 2.0
    tot.v_old = 9.0
    tot.begin_episode()
    assert tot.v_old == 0.0 and tot.e.tolist() == [0.0, 0.0, 0.0]
