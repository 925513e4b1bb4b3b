"""Point-based value iteration (Perseus) of learning/pbvi.py by hand on a 2-state problem: the point
backup against one worked by hand, one stage from the blind lower bound, the converged value at its
fixed point, never above the MDP's; the belief points (the start first, distinct, restarting after
the horizon or a terminal state, conditioned on going on); the alpha vectors' queries; each error's
exact message."""

import re

import numpy as np
import pytest

from learning.pbvi import AlphaVectors, _backup, belief_points, pbvi
from learning.pomdp import POMDP, maze_pomdp, mdp_q


def _msg(message: str) -> str:
    return "^" + re.escape(message) + "$"


def _listen_or_reset(gamma=0.5):
    """Two states; action 0 listens (the state stays, heard right with 0.8 in state 0, 0.7 in state 1,
    costing 1), action 1 resets (to ½ / ½, nothing heard, rewarding 4 in state 0 and −6 in state 1)."""
    T = np.array([np.eye(2), np.full((2, 2), 0.5)])
    O = np.array([[[0.8, 0.2], [0.3, 0.7]], np.full((2, 2), 0.5)])
    R = np.array([[-1.0, -1.0], [4.0, -6.0]])
    return POMDP(T, O, R, gamma, [0.5, 0.5])


B3 = np.array([[0.6, 0.4], [0.9, 0.1], [0.2, 0.8]])


def test_the_point_backup_by_hand():
    m = _listen_or_reset()
    V = np.array([[10.0, 0.0], [0.0, 8.0]])
    alphas, acts = _backup(np.array([[0.6, 0.4], [0.9, 0.1]]), V, m)
    # at b = [0.6, 0.4], listening: z = 0 gives b P = [0.48, 0.12], best α_1 (4.8 > 0.96); z = 1 gives
    # [0.12, 0.28], best α_2 (2.24 > 1.2); Σ_z P α = [0.8·10 + 0.2·0, 0.3·0 + 0.7·8] = [8, 5.6],
    # α = [−1, −1] + 0.5 [8, 5.6] = [3, 1.8], worth 2.52 at b. Resetting: both z see [0.25, 0.25], best
    # α_1; α = [4, −6] + 0.5 · [5, 5] = [6.5, −3.5], worth 2.5. Listening wins.
    # at b = [0.9, 0.1]: listening picks α_1 for both z, α = [−1, −1] + 0.5 [10, 0] = [4, −1], worth 3.5;
    # resetting is worth 5.85 − 0.35 = 5.5 and wins.
    assert alphas == pytest.approx(np.array([[3.0, 1.8], [6.5, -3.5]]), abs=1e-12)
    assert acts.tolist() == [0, 1]


def test_one_stage_from_the_blind_lower_bound_by_hand():
    m = _listen_or_reset()
    # the bound: min R / (1 − γ) = −6 / 0.5 = −12 everywhere. Backing it up: R[a] + γ · −12, so
    # listening [−7, −7] and resetting [−2, −12]; resetting is better where b(0) > ½
    res = pbvi(m, beliefs=B3, max_stages=1, seed=0)
    assert res.stages == 1 and not res.converged
    assert [res.value(b) for b in B3] == pytest.approx([-6.0, -3.0, -7.0], abs=1e-12)
    assert [res.action(b) for b in B3] == [1, 1, 0]
    assert np.array(sorted(map(tuple, res.vectors.tolist()))) == pytest.approx(np.array([[-7.0, -7.0], [-2.0, -12.0]]),
                                                                              abs=1e-12)


def test_one_undiscounted_stage_starts_from_the_least_reward_and_keeps_a_vector_no_backup_beats():
    # γ = 1: the bound is min R itself, −6 everywhere. Backing it up: R[a] − 6, listening [−7, −7] and
    # resetting [−2, −12]. At b = [0.2, 0.8] both are worse than −6 (−7, −10): the old vector stays
    # there, with its action 0; at [0.6, 0.4] resetting ties it (−6) and at [0.9, 0.1] beats it (−3)
    m = _listen_or_reset(gamma=1.0)
    res = pbvi(m, beliefs=B3, max_stages=1, seed=0)
    assert sorted(zip(map(tuple, res.vectors.tolist()), res.actions.tolist(), strict=True)) == [((-6.0, -6.0), 0),
                                                                                 ((-2.0, -12.0), 1)]
    assert [res.value(b) for b in B3] == pytest.approx([-6.0, -3.0, -6.0], abs=1e-12) and res.action(B3[2]) == 0


def test_the_converged_value_is_the_hand_fixed_point_and_below_the_mdps():
    m = _listen_or_reset()
    # listening for ever is worth −1 / (1 − γ) = −2 everywhere; resetting then doing so is
    # [4, −6] + γ · −2 = [3, −7]. At the three beliefs: max(−2, 3 b0 − 7 b1) = −1, 2, −2
    res = pbvi(m, beliefs=B3, seed=0)
    assert res.converged and 1 < res.stages < 1000
    assert [res.value(b) for b in B3] == pytest.approx([-1.0, 2.0, -2.0], abs=1e-5)
    assert [res.action(b) for b in B3] == [1, 1, 0]
    # the fully observed MDP: V = [14/3, −2] (reset from state 0: 4 + ½ · ½ (V0 + V1) …); PBVI is below
    v_mdp = mdp_q(m).max(axis=1)
    assert v_mdp == pytest.approx([14 / 3, -2.0])
    for b in B3:
        assert res.value(b) <= b @ v_mdp + 1e-9
    # the vectors kept are only those best at some belief of the set: two here
    assert len(res.vectors) == 2 and res.vectors.shape == (2, 2) and res.actions.dtype.kind == "i"


def test_the_stage_limit_and_the_tolerance_end_the_iteration():
    m = _listen_or_reset()
    three = pbvi(m, beliefs=B3, max_stages=3, seed=0)
    assert three.stages == 3 and not three.converged
    # a tolerance as large as any rise: the first stage (from −12 up to −6, −3, −7) is the last
    loose = pbvi(m, beliefs=B3, tol=9.0, seed=0)
    assert loose.converged and loose.stages == 1
    assert pbvi(m, beliefs=B3, tol=8.9, seed=0).stages > 1  # the rise at b = [0.9, 0.1] is 9


def test_every_stage_raises_the_value_at_every_belief_of_the_set():
    m = _listen_or_reset(gamma=0.9)
    B = belief_points(m, 20, seed=np.random.default_rng(1))
    last = np.full(len(B), -np.inf)
    for stages in range(1, 8):
        res = pbvi(m, beliefs=B, max_stages=stages, batch=3, seed=np.random.default_rng(2))
        now = np.array([res.value(b) for b in B])
        assert np.all(now >= last - 1e-9)
        last = now


def test_pbvi_is_reproducible_by_seed_and_batch_size_does_not_change_the_fixed_point():
    m = _listen_or_reset(gamma=0.9)
    a = pbvi(m, n_beliefs=15, seed=3)
    b = pbvi(m, n_beliefs=15, seed=np.random.default_rng(3))
    assert np.array_equal(a.vectors, b.vectors) and np.array_equal(a.actions, b.actions)
    B = belief_points(m, 15, seed=3)
    one = pbvi(m, beliefs=B, batch=1, seed=0)
    all_ = pbvi(m, beliefs=B, batch=100, seed=0)
    assert [one.value(x) for x in B] == pytest.approx([all_.value(x) for x in B], abs=1e-4)


@pytest.mark.parametrize("beliefs, shape", [
    (np.array([0.5, 0.5]), "(2,)"),
    (np.zeros((0, 2)), "(0, 2)"),
    (np.full((3, 3), 1 / 3), "(3, 3)"),
])
def test_pbvi_refuses_beliefs_that_are_not_a_set_over_the_states(beliefs, shape):
    with pytest.raises(ValueError, match=_msg(f"beliefs must be (n, S) = (n, 2) with n >= 1, got shape {shape}")):
        pbvi(_listen_or_reset(), beliefs=beliefs)


# -- the belief points -----------------------------------------------------------------------------------
def _leak():
    # state 0 leaks to state 1 with 0.2 a step, whatever the action; nothing is seen: after k steps the
    # belief is [0.8^k, 1 − 0.8^k], a new one every step
    T = np.broadcast_to(np.array([[0.8, 0.2], [0.0, 1.0]]), (2, 2, 2))
    return POMDP(T, np.ones((2, 2, 1)), np.zeros((2, 2)), 0.9, [1.0, 0.0])


def test_belief_points_restart_after_the_horizon():
    # the start and then one belief per step: 1 + 30 with the default horizon, 1 + 5 with 5
    m = _leak()
    B = belief_points(m, 100, seed=0)
    assert B.shape == (31, 2) and B[0].tolist() == [1.0, 0.0]
    assert B[:, 0] == pytest.approx(0.8 ** np.arange(31))
    assert belief_points(m, 100, seed=0, horizon=5)[:, 0] == pytest.approx(0.8 ** np.arange(6))
    # as many as asked for when there are
    assert belief_points(m, 4, seed=0)[:, 0] == pytest.approx([1.0, 0.8, 0.64, 0.512])
    assert belief_points(m, 1, seed=0).tolist() == [[1.0, 0.0]]


def test_belief_points_on_a_maze_are_distinct_and_conditioned_on_going_on():
    m = maze_pomdp("S.\n.G\n", slip=0.2, flip=0.1)
    B = belief_points(m, 25, seed=np.random.default_rng(4))
    assert B.shape == (25, 4) and B[0] == pytest.approx([1 / 3, 1 / 3, 1 / 3, 0.0])
    assert np.all(B[:, 3] == 0.0) and B.sum(axis=1) == pytest.approx(np.ones(25))
    assert len({row.round(9).tobytes() for row in B}) == 25


def test_belief_points_stop_at_a_terminal_state():
    # from state 0 every action reaches the terminal state 1: no belief after the start is ever kept
    T = np.broadcast_to(np.array([[0.0, 1.0], [0.0, 1.0]]), (2, 2, 2))
    m = POMDP(T, np.broadcast_to(np.eye(2), (2, 2, 2)), np.zeros((2, 2)), 0.9, [1.0, 0.0], terminal=[False, True])
    assert belief_points(m, 5, seed=0).tolist() == [[1.0, 0.0]]


@pytest.mark.parametrize("n", [0, -3])
def test_belief_points_need_at_least_one(n):
    with pytest.raises(ValueError, match=_msg(f"n must be >= 1, got {n}")):
        belief_points(_leak(), n)


# -- the alpha vectors ------------------------------------------------------------------------------------
def test_alpha_vectors_value_action_and_each_actions_best():
    av = AlphaVectors(np.array([[1.0, 0.0], [0.0, 2.0], [0.6, 0.6]]), np.array([2, 0, 2]))
    assert av.stages == 0 and not av.converged
    b = np.array([0.75, 0.25])
    # values 0.75, 0.5, 0.6: the first vector, action 2
    assert av.value(b) == 0.75 and type(av.value(b)) is float and av.action(b) == 2 and type(av.action(b)) is int
    assert av.action(np.array([0.2, 0.8])) == 0  # values 0.2, 1.6, 0.6
    # per action the best vector starting with it: action 0 0.5, action 1 none, action 2 max(0.75, 0.6)
    assert av.action_values(b, 3).tolist() == [0.5, -np.inf, 0.75]


def test_a_single_belief_is_a_set_and_the_stage_limit_reports_not_converged():
    m = _listen_or_reset()
    # one belief, one stage: the reset backup there, [−2, −12], worth −3 at [0.9, 0.1]
    res = pbvi(m, beliefs=B3[1:2], max_stages=1, seed=0)
    assert res.value(B3[1]) == pytest.approx(-3.0, abs=1e-12) and res.converged is False


def test_a_backup_that_improves_every_belief_ends_the_stage():
    # batch 1: the first belief backed up gives a vector better than the bound (−12) at all three —
    # resetting's [−2, −12] (−6, −3, −10) or listening's [−7, −7] — so Perseus backs up no other
    for seed in range(4):
        res = pbvi(_listen_or_reset(), beliefs=B3, max_stages=1, batch=1, seed=seed)
        assert len(res.vectors) == 1


def test_belief_points_agreeing_to_9_decimals_are_one_and_are_reproducible_by_seed():
    # nothing changes the belief [⅓, ⅔] (digits past the 9th): the start is the only point
    still = POMDP(np.broadcast_to(np.eye(2), (2, 2, 2)), np.ones((2, 2, 1)), np.zeros((2, 2)), 0.9, [1 / 3, 2 / 3])
    assert belief_points(still, 5, seed=0).tolist() == [[1 / 3, 2 / 3]]
    m = maze_pomdp("S.\n.G\n", slip=0.2, flip=0.1)
    assert np.array_equal(belief_points(m, 10, seed=5), belief_points(m, 10, seed=5))


def test_beliefs_are_one_when_they_agree_to_9_decimals_and_not_to_10():
    # nothing changes the start [¼, ¾]: a known belief 3e-10 off it (the same to 9 decimals, not
    # to 10) is the start, so none is new; one 6e-10 off it rounds to another 9th decimal and is not
    still = POMDP(np.broadcast_to(np.eye(2), (2, 2, 2)), np.ones((2, 2, 1)), np.zeros((2, 2)), 0.9, [0.25, 0.75])
    assert belief_points(still, 2, seed=0, known=np.array([[0.25 + 3e-10, 0.75 - 3e-10]])).shape == (0, 2)
    assert belief_points(still, 2, seed=0, known=np.array([[0.25 + 6e-10, 0.75 - 6e-10]])).tolist() == [[0.25, 0.75]]


def _seen_three_ways():
    """Three states, one action that keeps the state and shows it exactly (z = s); the start belief
    [½, ½, 0]. The only beliefs: the start, [1, 0, 0] and [0, 1, 0]."""
    return POMDP(np.eye(3)[None], np.eye(3)[None], np.zeros((1, 3)), 0.9, [0.5, 0.5, 0.0])


def test_belief_points_give_up_after_50_n_moves_and_draw_the_state_from_the_start_belief(monkeypatch):
    # with a horizon of 1 every episode is one move, so the budget of 50 n moves is exactly 50 n
    # forward steps when the beliefs run out (3 exist, 5 are asked for); and as the true state comes
    # from the start belief, no observation is ever impossible under the filter's belief (p > 0)
    calls = []
    update = POMDP.update

    def counted(self, b, a, z):
        out = update(self, b, a, z)
        calls.append(out[1])
        return out

    monkeypatch.setattr(POMDP, "update", counted)
    B = belief_points(_seen_three_ways(), 5, seed=0, horizon=1)
    assert sorted(map(tuple, B.tolist())) == [(0.0, 1.0, 0.0), (0.5, 0.5, 0.0), (1.0, 0.0, 0.0)]
    assert len(calls) == 250
    assert min(calls) == 0.5


def test_pbvis_defaults_500_beliefs_1000_stages_and_batches_of_8(monkeypatch):
    import learning.pbvi as mod

    asked, sizes = [], []
    points, backup = mod.belief_points, mod._backup
    monkeypatch.setattr(mod, "belief_points", lambda model, n, **kw: asked.append(n) or points(model, n, **kw))
    monkeypatch.setattr(mod, "_backup", lambda Bs, V, model: sizes.append(len(Bs)) or backup(Bs, V, model))
    m = _listen_or_reset()
    pbvi(m, seed=0, max_stages=1)
    assert asked == [500]
    assert sizes[0] == 8
    # a tolerance below zero is never met (no stage lowers a value): the default limit of 1000 stages
    res = pbvi(m, beliefs=B3[:1], tol=-1.0, seed=0)
    assert (res.stages, res.converged) == (1000, False)


def test_a_batch_never_backs_up_a_belief_twice(monkeypatch):
    import learning.pbvi as mod

    rows = []
    backup = mod._backup
    monkeypatch.setattr(mod, "_backup", lambda Bs, V, model: rows.append(Bs.copy()) or backup(Bs, V, model))
    # 8 of 20 drawn with replacement would repeat one in 4 of 5 draws: over 5 stages, all but surely
    m = _listen_or_reset()
    pbvi(m, beliefs=belief_points(m, 20, seed=3), batch=8, max_stages=5, seed=1)
    assert len(rows) >= 5 and all(len(Bs) == 8 for Bs in rows)
    for Bs in rows:
        assert len({r.tobytes() for r in Bs}) == len(Bs)


def test_at_the_fixed_point_a_belief_that_kept_its_value_is_skipped(monkeypatch):
    import learning.pbvi as mod

    # γ = 0: stage 1 backs up the bound to R itself, and stage 2 gives exactly the same vectors. The
    # same belief twice, backed up one at a time: in each stage the first backup gives the second at
    # least its old value (exactly its old value in stage 2), so Perseus skips it: one backup a stage.
    # The value, 0.9 · 4 − 0.1 · 6 = 3 by resetting, is far from 0 (|V| > 1), where a slack of the
    # wrong sign would call an unchanged value a fall
    m = _listen_or_reset(gamma=0.0)
    calls = []
    backup = mod._backup
    monkeypatch.setattr(mod, "_backup", lambda Bs, V, model: calls.append(len(Bs)) or backup(Bs, V, model))
    res = pbvi(m, beliefs=np.array([[0.9, 0.1], [0.9, 0.1]]), batch=1, seed=0)
    assert (res.stages, res.converged) == (2, True)
    assert res.value(np.array([0.9, 0.1])) == pytest.approx(3.0, abs=1e-12)
    assert calls == [1, 1]


def _look_or_wait():
    """Three states that never change; action 0 shows the state (z = s), action 1 shows nothing
    (always z = 0... read as no news: every state gives it). Start [½, ½, 0]."""
    O = np.array([np.eye(3), np.tile([1.0, 0.0, 0.0], (3, 1))])
    return POMDP(np.array([np.eye(3)] * 2), O, np.zeros((2, 3)), 0.9, [0.5, 0.5, 0.0])


def test_belief_points_follow_a_given_policy_and_its_epsilon():
    m = _look_or_wait()
    # always waiting, the belief never leaves the start: the start alone, once the budget is spent
    waited = belief_points(m, 3, seed=0, policy=lambda b: 1, epsilon=0.0)
    assert waited.tolist() == [[0.5, 0.5, 0.0]]
    # always looking: the start and the two cells it can be in, nothing else
    looked = belief_points(m, 3, seed=0, policy=lambda b: 1 - 1, epsilon=0.0)
    assert sorted(map(tuple, looked.tolist())) == [(0.0, 1.0, 0.0), (0.5, 0.5, 0.0), (1.0, 0.0, 0.0)]
    # waiting but with ε = 1: every action random, so it looks in time
    assert len(belief_points(m, 3, seed=0, policy=lambda b: 1, epsilon=1.0)) == 3
    for eps in (-0.1, 1.5):
        with pytest.raises(ValueError, match=_msg(f"epsilon must be in [0, 1], got {eps}")):
            belief_points(m, 3, policy=lambda b: 1, epsilon=eps)


def test_belief_points_leave_out_the_known_ones():
    m = _look_or_wait()
    new = belief_points(m, 5, seed=0, known=np.array([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0]]))
    assert new.tolist() == [[0.0, 1.0, 0.0]]  # neither the start nor the known cell again
    none = belief_points(m, 5, seed=0, known=np.array([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    assert none.shape == (0, 3)


def test_later_rounds_add_the_beliefs_the_policy_meets_and_go_on_from_its_vectors(monkeypatch):
    import learning.pbvi as mod

    calls = []
    points = mod.belief_points

    def traced(model, n, **kw):
        out = points(model, n, **kw)
        calls.append((n, kw.get("policy") is not None, None if kw.get("known") is None else len(kw["known"]), len(out)))
        return out

    monkeypatch.setattr(mod, "belief_points", traced)
    m = _listen_or_reset(gamma=0.9)
    one = pbvi(m, n_beliefs=6, seed=0)
    calls.clear()
    three = pbvi(m, n_beliefs=6, rounds=3, seed=0)
    # round 1 as before; rounds 2 and 3 each ask the policy so far for 6 new beliefs beyond the set
    assert [c[:3] for c in calls] == [(6, False, None), (6, True, 6), (6, True, 12)]
    assert three.stages > one.stages and three.converged
    # going on from its own vectors, a later round never lowers the value of a belief of the first set
    # (the same seed draws the same first set)
    first = belief_points(m, 6, seed=0)
    assert all(three.value(b) >= one.value(b) - 1e-12 for b in first)
    assert any(three.value(b) > one.value(b) + 1e-3 for b in first)


def test_rounds_stop_when_no_new_belief_is_met_and_must_be_at_least_one():
    m = _seen_three_ways()
    one, more = pbvi(m, n_beliefs=3, seed=0), pbvi(m, n_beliefs=3, rounds=4, seed=0)
    assert (more.stages, more.converged) == (one.stages, True)  # all 3 beliefs are in the first set
    with pytest.raises(ValueError, match=_msg("rounds must be >= 1, got 0")):
        pbvi(m, rounds=0)


def test_known_beliefs_are_matched_to_9_decimals_whatever_their_dtype():
    m = _listen_or_reset(gamma=0.9)
    B = belief_points(m, 6, seed=0)
    # the same seed walks the same way, meeting B's beliefs (listening: 0.8 / 0.3 likelihoods, far from
    # round numbers) first: every one is known, so none comes back
    more = belief_points(m, 6, seed=0, known=B)
    assert not any(np.allclose(r, b) for r in more for b in B)
    # known beliefs given as ints are the same beliefs
    m3 = _look_or_wait()
    new = belief_points(m3, 5, seed=0, known=np.array([[1, 0, 0], [0, 1, 0]]))
    assert new.tolist() == [[0.5, 0.5, 0.0]]
    # a start belief of a third is known when given
    third = POMDP(np.eye(2)[None], np.full((1, 2, 1), 1.0), np.zeros((1, 2)), 0.9, [1 / 3, 2 / 3])
    assert belief_points(third, 2, seed=0, known=np.array([[1 / 3, 2 / 3]])).shape == (0, 2)


def test_pbvi_with_rounds_is_reproducible_by_seed():
    m = _listen_or_reset(gamma=0.9)
    a, b = pbvi(m, n_beliefs=3, rounds=3, seed=4), pbvi(m, n_beliefs=3, rounds=3, seed=4)
    assert np.array_equal(a.vectors, b.vectors) and np.array_equal(a.actions, b.actions) and a.stages == b.stages
    g = np.random.default_rng(4)
    c = pbvi(m, n_beliefs=3, rounds=3, seed=g)
    assert np.array_equal(c.vectors, a.vectors)  # a Generator is used as it is


def test_corners_give_every_known_cell_the_mdps_value():
    # with no slip a robot that knows its cell knows it ever after, so the POMDP's value of that
    # point mass is the MDP's V(s). 12 reached beliefs leave two cells of this maze unbacked (3.95
    # and 2.70 short); with corners every one is at V(s), and the start belief gains too
    m = maze_pomdp("S..#\n.#..\n...G\n", slip=0.0, flip=0.1, gamma=0.9)
    V = mdp_q(m).max(axis=1)
    known = np.eye(m.n_states)[~m.terminal]
    plain = pbvi(m, n_beliefs=12, seed=0, tol=1e-9)
    full = pbvi(m, n_beliefs=12, corners=True, seed=0, tol=1e-9)
    short = V[~m.terminal] - np.array([plain.value(b) for b in known])
    assert np.sort(short)[-2:] == pytest.approx([2.7038, 3.9454], abs=1e-4) and np.sum(short > 1e-6) == 2
    assert np.array([full.value(b) for b in known]) == pytest.approx(V[~m.terminal], abs=1e-6)
    assert full.value(m.start) > plain.value(m.start) + 0.2


def _trace_perseus(monkeypatch) -> dict:
    """``seen["B"]``: the belief set pbvi hands to Perseus."""
    import learning.pbvi as mod
    seen = {}
    perseus = mod._perseus

    def traced(B, V, acts, model, rng, **kw):
        seen["B"] = B.copy()
        return perseus(B, V, acts, model, rng, **kw)

    monkeypatch.setattr(mod, "_perseus", traced)
    return seen


def test_corners_are_the_non_terminal_point_masses_and_the_rest_reached(monkeypatch):
    seen = _trace_perseus(monkeypatch)
    m = maze_pomdp("S.\n.G\n", slip=0.2, flip=0.1)  # 4 cells, the goal (index 3) terminal
    pbvi(m, n_beliefs=7, corners=True, seed=5)
    reached = belief_points(m, 4, seed=5, known=np.eye(4)[:3])
    assert seen["B"].shape == (7, 4)
    assert np.array_equal(seen["B"][:4], reached) and np.array_equal(seen["B"][4:], np.eye(4)[:3])
    with pytest.raises(ValueError, match=_msg("n_beliefs must be > 3 with corners=True (the point masses of the 3 "
                                              "non-terminal states, and at least one reached belief), got 3")):
        pbvi(m, n_beliefs=3, corners=True)
    pbvi(m, n_beliefs=4, corners=True, max_stages=1)  # one reached belief is enough: the start
    assert np.array_equal(seen["B"], np.vstack([m.start, np.eye(4)[:3]]))
    with pytest.raises(ValueError, match=_msg("give beliefs or corners=True, not both: the corners are part of "
                                              "the set pbvi builds")):
        pbvi(m, beliefs=np.eye(4), corners=True)


def test_corners_are_not_backed_up_twice_when_the_walk_meets_them(monkeypatch):
    # no slip and no misreading: after its first reading the robot on this 2 × 2 maze knows its cell,
    # so every belief its walks meet beyond the start is a corner. The set is the start and the 3
    # corners, each once: a corner met again would only cost a backup a stage
    seen = _trace_perseus(monkeypatch)
    m = maze_pomdp("S.\n.G\n", slip=0.0, flip=0.0)
    assert len(belief_points(m, 5, seed=0)) == 4  # the start and the 3 point masses are all it meets
    pbvi(m, n_beliefs=8, corners=True, seed=0)
    assert np.array_equal(seen["B"], np.vstack([m.start, np.eye(4)[:3]]))
