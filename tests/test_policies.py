"""Action selection by hand: schedules worked out at given episodes (an ε that does not end at 0,
a rate that is not 1/2), greedy ties picked from given uniforms, ε-greedy and softmax draws at the
edges of [0, 1), masks, the top end of the CDF, the ranges refused, and the dict round trip. The
laws (probabilities sum to 1, match their formula, a draw is always an allowed action) by
hypothesis. (Sampling frequencies are tested in test_learning.py.)"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from learning.policies import (Constant, EpsilonGreedy, Exponential, Greedy, Linear, Softmax, as_schedule,
                               greedy_action, policy_from_dict, schedule_from_dict, schedule_to_dict)

U_TOP = math.nextafter(1.0, 0.0)  # the largest uniform a Generator can return


# -- schedules ---------------------------------------------------------------------------------
def test_linear_schedule_by_hand():
    eps = Linear(0.8, 0.2, episodes=4)  # steps of 0.15, then flat at 0.2
    assert [eps(k) for k in (0, 1, 2, 4)] == pytest.approx([0.8, 0.65, 0.5, 0.2])
    assert eps(9) == pytest.approx(0.2)  # flat after the last episode, not extrapolated to -0.1
    assert Linear(1.0, 0.5, episodes=1)(1) == 0.5  # one episode is the shortest schedule
    assert eps.endpoints() == (0.8, 0.2)
    with pytest.raises(ValueError, match="Linear schedule: episodes must be >= 1, got 0"):
        Linear(1.0, 0.0, episodes=0)


def test_exponential_schedule_by_hand():
    tau = Exponential(2.0, 0.5, rate=0.9)  # v_k = 0.5 + 1.5 * 0.9^k
    assert tau(0) == 2.0
    assert tau(2) == pytest.approx(0.5 + 1.5 * 0.81)
    assert tau(200) == pytest.approx(0.5, abs=1e-8)  # decays to end, not to 0
    assert Exponential(2.0, 0.5, rate=1.0)(7) == 2.0  # rate 1 is allowed: a constant
    assert tau.endpoints() == (2.0, 0.5)
    for rate in (0.0, 1.5):
        with pytest.raises(ValueError, match=rf"Exponential schedule: rate must be in \(0, 1\], got {rate}"):
            Exponential(1.0, 0.0, rate=rate)


def test_constant_schedule():
    c = Constant(0.3)
    assert c(0) == c(1000) == 0.3 and c.endpoints() == (0.3,)


def test_as_schedule_keeps_schedules_and_checks_every_endpoint():
    lin = Linear(1.0, 0.1, 10)
    assert as_schedule(lin, "epsilon", 0.0, 1.0) is lin
    assert as_schedule(0.25, "epsilon", 0.0, 1.0) == Constant(0.25)
    assert as_schedule(1, "epsilon", 0.0, 1.0).value == 1.0  # both closed ends are inside
    assert as_schedule(0.0, "epsilon", 0.0, 1.0).value == 0.0
    with pytest.raises(ValueError, match=r"^epsilon must be in \[0.0, 1.0\], got 1.5$"):
        as_schedule(Linear(0.5, 1.5, 3), "epsilon", 0.0, 1.0)  # the end is checked, not only the start
    with pytest.raises(ValueError, match=r"^epsilon must be in \[0.0, 1.0\], got -0.5$"):
        as_schedule(Exponential(-0.5, 0.1, 0.5), "epsilon", 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^tau must be in \(0.0, inf\), got 0.0$"):
        as_schedule(0.0, "tau", 0.0, math.inf, low_open=True)
    with pytest.raises(ValueError, match=r"^tau must be in \(0.0, inf\), got inf$"):
        as_schedule(math.inf, "tau", 0.0, math.inf, low_open=True)  # inf <= inf, but not finite
    with pytest.raises(ValueError, match=r"got nan"):
        as_schedule(math.nan, "epsilon", 0.0, 1.0)


def test_policies_check_their_parameter():
    assert EpsilonGreedy().epsilon == 0.1 and Softmax().tau == 1.0  # the documented defaults
    assert EpsilonGreedy(0.0).epsilon == 0.0 and EpsilonGreedy(1.0).epsilon == 1.0  # ε's range is closed
    assert Softmax(1e-300).tau == 1e-300
    with pytest.raises(ValueError, match=r"^tau must be in \(0.0, inf\), got 0.0$"):
        Softmax(0.0)
    with pytest.raises(ValueError, match=r"^epsilon must be in \[0.0, 1.0\], got 1.01$"):
        EpsilonGreedy(1.01)


def test_schedules_and_policies_round_trip_through_dicts():
    for s in (Constant(0.2), Linear(1.0, 0.05, 300), Exponential(2.0, 0.1, 0.99)):
        assert schedule_from_dict(schedule_to_dict(s)) == s
    assert schedule_to_dict(Linear(1.0, 0.05, 300)) == {"type": "Linear", "start": 1.0, "end": 0.05, "episodes": 300}
    d = {"type": "Exponential", "start": 2.0, "end": 0.1, "rate": 0.99}
    schedule_from_dict(d)
    assert d["type"] == "Exponential"  # the caller's dict is not emptied
    assert Greedy().to_dict() == {"type": "Greedy"}
    assert EpsilonGreedy(0.3).to_dict() == {"type": "EpsilonGreedy", "epsilon": {"type": "Constant", "value": 0.3}}
    assert Softmax(Linear(2.0, 0.5, 10)).to_dict() == {
        "type": "Softmax", "tau": {"type": "Linear", "start": 2.0, "end": 0.5, "episodes": 10}}
    for pol in (Greedy(), EpsilonGreedy(Linear(1.0, 0.05, 300)), Softmax(Exponential(2.0, 0.1, 0.99))):
        back = policy_from_dict(pol.to_dict())
        assert type(back) is type(pol) and back.schedule == pol.schedule


def test_set_episode_moves_the_value_in_force():
    pol = EpsilonGreedy(Linear(0.9, 0.1, 4))
    assert pol.value == 0.9  # episode 0 before any set_episode
    pol.set_episode(2)
    assert pol.epsilon == pytest.approx(0.5)
    g = Greedy()
    g.set_episode(5)  # no schedule: nothing to move
    assert math.isnan(g.value) and g.schedule is None


# -- greedy ------------------------------------------------------------------------------------
def test_greedy_ties_are_picked_by_the_uniform():
    row = [1.0, 3.0, 0.0, 3.0, 3.0]  # three ties: u in [0, 1/3) -> 1, [1/3, 2/3) -> 3, [2/3, 1) -> 4
    assert [greedy_action(row, u) for u in (0.0, 0.33, 0.34, 0.66, 0.67, U_TOP)] == [1, 1, 3, 3, 4, 4]
    assert greedy_action([2.0, 5.0], U_TOP) == 1  # a single best is taken whatever u says
    assert greedy_action([5.0, 5.0], 0.75) == 1
    mask = [1, 0, 1, 1, 0]  # 1 and 4 are masked out: the ties left are 3 alone, then 0 and 2 of [2, 2]
    assert greedy_action(row, 0.0, mask) == 3
    assert [greedy_action([2.0, 9.0, 2.0, 1.0, 9.0], u, mask) for u in (0.2, 0.7)] == [0, 2]
    assert Greedy().select(np.array(row), 0.5) == 3


def test_greedy_refuses_no_actions():
    with pytest.raises(ValueError, match="^row must hold at least one action value, got none$"):
        greedy_action([], 0.5)
    with pytest.raises(ValueError, match="^action_mask allows no action$"):
        greedy_action([1.0, 2.0], 0.5, [0, 0])
    with pytest.raises(ValueError, match="^q_row must hold at least one action value, got none$"):
        Greedy().probs([])
    with pytest.raises(ValueError, match="^action_mask allows no action$"):
        Greedy().probs([1.0, 2.0], [0, 0])


def test_greedy_probs_split_ties_over_allowed_actions():
    q = [1.0, 3.0, 0.0, 3.0]
    np.testing.assert_array_equal(Greedy().probs(q), [0, 0.5, 0, 0.5])
    np.testing.assert_array_equal(Greedy().probs(q, [1, 0, 1, 0]), [1, 0, 0, 0])  # the best allowed, not the best
    np.testing.assert_array_equal(Greedy().probs(q, np.array([False, False, True, True])), [0, 0, 0, 1])


# -- ε-greedy ----------------------------------------------------------------------------------
def test_epsilon_greedy_probs_by_hand():
    pol = EpsilonGreedy(0.2)
    # ε/|A| = 0.05 each, the greedy action 1 − ε + ε/|A| = 0.85
    np.testing.assert_allclose(pol.probs([0.0, 2.0, 1.0, -1.0]), [0.05, 0.85, 0.05, 0.05])
    # two ties share 1 − ε; the mask leaves 3 actions, ε/3 each
    np.testing.assert_allclose(pol.probs([2.0, 2.0, 1.0, 9.0], [1, 1, 1, 0]),
                               [0.2 / 3 + 0.4, 0.2 / 3 + 0.4, 0.2 / 3, 0.0])
    with pytest.raises(ValueError, match="^action_mask allows no action$"):
        pol.probs([1.0, 2.0], [0, 0])


def test_epsilon_greedy_select_by_hand():
    pol = EpsilonGreedy(0.4)
    q = [0.0, 5.0, 1.0, 5.0]
    # u < ε explores: u/ε · 4 picks the action, 0.1 -> 1, 0.35 -> 3 (int(3.5))
    assert [pol.select(q, u) for u in (0.0, 0.1, 0.2, 0.35)] == [0, 1, 2, 3]
    # u ≥ ε exploits, with (u − ε)/(1 − ε) breaking the tie of 1 and 3: 0.6 -> 1/3 -> 1, 0.75 -> 0.583 -> 3
    assert pol.select(q, 0.4) == 1  # u = ε exactly exploits (it is not the (n+1)-th exploring action)
    assert [pol.select(q, u) for u in (0.6, 0.75, U_TOP)] == [1, 3, 3]
    mask = [0, 1, 1, 0]  # exploring picks among the allowed: 0.1 -> allowed[0] = 1, 0.3 -> allowed[1] = 2
    assert [pol.select(q, u, mask) for u in (0.1, 0.3, 0.9)] == [1, 2, 1]
    assert pol.select(np.array([3.0]), 0.1) == 0  # one action: exploring can only pick it


def test_epsilon_zero_and_one():
    q = [0.0, 5.0, 1.0]
    assert EpsilonGreedy(0.0).select(q, 0.0) == 1  # never explores, even at u = 0
    assert [EpsilonGreedy(1.0).select(q, u) for u in (0.0, 0.5, U_TOP)] == [0, 1, 2]  # always does
    with pytest.raises(ValueError, match="^q_row must hold at least one action value, got none$"):
        EpsilonGreedy(0.5).select([], 0.1)
    with pytest.raises(ValueError, match="^action_mask allows no action$"):
        EpsilonGreedy(0.5).select([1.0, 2.0], 0.1, [0, 0])


# -- softmax -----------------------------------------------------------------------------------
def test_softmax_probs_by_hand():
    q = np.array([1.0, 3.0, 2.0])
    p = Softmax(2.0).probs(q)  # exp(Q/τ) with τ = 2: e^0.5, e^1.5, e^1, normalised
    w = np.exp([0.5, 1.5, 1.0])
    np.testing.assert_allclose(p, w / w.sum(), rtol=1e-14)
    pm = Softmax(2.0).probs(q, [1, 0, 1])  # the mask takes action 1 out before normalising
    np.testing.assert_allclose(pm, np.array([math.exp(0.5), 0.0, math.exp(1.0)]) / (math.exp(0.5) + math.exp(1.0)),
                               rtol=1e-14)
    with pytest.raises(ValueError, match="^action_mask allows no action$"):
        Softmax(1.0).probs(q, [0, 0, 0])


def test_softmax_with_a_tau_that_rounded_to_zero_is_greedy_and_quiet():
    # a Linear schedule from 1 to 1e-300 ends at 1 + (1e-300 − 1) = 0.0 in floating point
    pol = Softmax(Linear(1.0, 1e-300, 1))
    pol.set_episode(1)
    assert pol.tau == 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no divide-by-zero or 0/0 warning on the way
        np.testing.assert_array_equal(pol.probs([1.0, 4.0, 4.0, 2.0]), [0, 0.5, 0.5, 0])
        p = Softmax(1e-300).probs([0.0, 1.0, 1e300])  # gaps of 1e300/1e-300: -inf, exp gives 0
    np.testing.assert_array_equal(p, [0, 0, 1])


def test_softmax_select_by_hand():
    pol = Softmax(1.0)
    q = np.log([1.0, 2.0, 1.0])  # probabilities 1/4, 1/2, 1/4: CDF 0.25, 0.75, 1
    assert [pol.select(q, u) for u in (0.0, 0.2499, 0.25, 0.7499, 0.75, U_TOP)] == [0, 0, 1, 1, 2, 2]
    # a masked first action has CDF 0 at its top: u = 0 is the first allowed action's, not action 0's
    assert pol.select(q, 0.0, [0, 1, 1]) == 1
    assert pol.select(q, U_TOP, [1, 1, 0]) == 1


def test_softmax_select_at_the_top_of_a_cdf_that_rounds_short():
    # here the CDF ends at 1 − 2^-53 while p sums to 1: the top uniform lands on or past its last entry
    q = [1.3, 0.8, 0.3, -0.3, 1.5, 2.0, 1.8, 1.3, 0.4]
    mask = [1] * 8 + [0]
    pol = Softmax(1.0)
    p = pol.probs(q, mask)
    assert np.cumsum(p)[-1] <= U_TOP * p.sum()
    assert pol.select(q, U_TOP, mask) == 7  # the last allowed action, not the masked 8 nor out of range


def test_softmax_select_maps_u_onto_the_total_probability():
    # p sums to 1 + 2^-52 here; u · Σp lands exactly on action 0's CDF top, which belongs to action 1
    q = [1.3, 0.9, -0.7, -1.3]
    pol = Softmax(1.0)
    p = pol.probs(q)
    u = 0.5319350088280588
    assert u * p.sum() == np.cumsum(p)[0] and p.sum() > 1.0
    assert pol.select(q, u) == 1


def test_softmax_computes_in_double_precision_whatever_the_q_dtype():
    q = np.array([0.0, 1.0, 1.05], dtype=np.float32)  # a float32 table: the gap 0.05 is not exact
    p = Softmax(0.01).probs(q)
    assert p.dtype == np.float64
    np.testing.assert_allclose(p, Softmax(0.01).probs(q.astype(np.float64)), rtol=1e-15)


# -- laws --------------------------------------------------------------------------------------
rows = st.lists(st.floats(-50, 50), min_size=1, max_size=6)


@st.composite
def row_and_mask(draw):
    q = draw(rows)
    mask = draw(st.lists(st.booleans(), min_size=len(q), max_size=len(q)).filter(any))
    return q, mask


@settings(max_examples=60, deadline=None)
@given(row_and_mask(), st.floats(0.0, 1.0), st.floats(0.05, 20.0), st.floats(0.0, U_TOP))
def test_probabilities_are_distributions_matching_their_formula(qm, eps, tau, u):
    q, mask = qm
    qa, m = np.array(q), np.array(mask)
    allowed = np.flatnonzero(m)
    best = qa[allowed].max()
    greedy = np.where(m & (qa == best), 1.0, 0.0)
    greedy /= greedy.sum()
    w = np.exp(np.where(m, qa - best, -np.inf) / tau)  # a masked-out action may be above the best
    expected = {"greedy": greedy, "eps": np.where(m, eps / len(allowed), 0.0) + (1 - eps) * greedy,
                "softmax": w / w.sum()}
    for name, pol in (("greedy", Greedy()), ("eps", EpsilonGreedy(eps)), ("softmax", Softmax(tau))):
        p = pol.probs(q, mask)
        assert p.sum() == pytest.approx(1.0) and np.all(p[~m] == 0.0)
        np.testing.assert_allclose(p, expected[name], rtol=1e-9, atol=1e-12)
        a = pol.select(q, u, mask)
        assert mask[a] and p[a] > 0, name  # every draw is an allowed action of positive probability
