"""The tabular POMDP of learning/pomdp.py by hand: every check of the model with its exact message and
its boundaries, the belief filter and the observation probabilities on a 2-state model worked by
hand, conditioning on going on, simulation's discounted returns, the entropies, mdp_q, and the maze
as a POMDP on a 1×2 and a 2×2 maze (transitions with the slip, rewards, wall readings with the flip,
the start belief, the names)."""

import math
import re

import numpy as np
import pytest

from learning.pomdp import MAZE_ACTIONS, POMDP, entropy, expected_entropy, maze_pomdp, mdp_q, normalised_entropy


def _msg(message: str) -> str:
    return "^" + re.escape(message) + "$"


# two states, two actions, two observations, no row degenerate
T2 = np.array([[[0.7, 0.3], [0.2, 0.8]], [[0.1, 0.9], [0.6, 0.4]]])
O2 = np.array([[[0.9, 0.1], [0.3, 0.7]], [[0.6, 0.4], [0.25, 0.75]]])
R2 = np.array([[1.0, -2.0], [0.5, 3.0]])


def _model(**kw):
    args = dict(T=T2, O=O2, R=R2, gamma=0.9, start=[0.25, 0.75])
    args.update(kw)
    return POMDP(**args)


# -- the model's checks ------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, message", [
    (dict(T=np.eye(2)), "T must be (A, S, S) with A, S >= 1, got shape (2, 2)"),
    (dict(T=np.full((2, 2, 3), 1 / 3)), "T must be (A, S, S) with A, S >= 1, got shape (2, 2, 3)"),
    (dict(T=np.zeros((0, 2, 2))), "T must be (A, S, S) with A, S >= 1, got shape (0, 2, 2)"),
    (dict(T=np.zeros((2, 0, 0))), "T must be (A, S, S) with A, S >= 1, got shape (2, 0, 0)"),
    (dict(O=O2[0]), "O must be (A, S, Z) = (2, 2, Z) with Z >= 1, got shape (2, 2)"),
    (dict(O=np.full((1, 2, 2), 0.5)), "O must be (A, S, Z) = (2, 2, Z) with Z >= 1, got shape (1, 2, 2)"),
    (dict(O=np.full((2, 3, 2), 0.5)), "O must be (A, S, Z) = (2, 2, Z) with Z >= 1, got shape (2, 3, 2)"),
    (dict(O=np.zeros((2, 2, 0))), "O must be (A, S, Z) = (2, 2, Z) with Z >= 1, got shape (2, 2, 0)"),
    (dict(R=np.zeros(2)), "R must be (A, S) = (2, 2), got shape (2,)"),
    (dict(R=np.zeros((2, 3))), "R must be (A, S) = (2, 2), got shape (2, 3)"),
    (dict(T=np.where(np.arange(2)[None, None] == 1, np.nan, T2)), "T must hold probabilities (finite, >= 0)"),
    (dict(T=np.array([T2[0], [[np.inf, 0.0], [0.2, 0.8]]])), "T must hold probabilities (finite, >= 0)"),
    # a negative entry whose row still sums to 1
    (dict(T=np.array([T2[0], [[1.5, -0.5], [0.6, 0.4]]])), "T must hold probabilities (finite, >= 0)"),
    (dict(O=np.array([O2[0], [[0.6, 0.4], [1.25, -0.25]]])), "O must hold probabilities (finite, >= 0)"),
    # the first bad row is named: T[1, 0] sums to 1.1 (T[1, 1] too, to 0.9)
    (dict(T=np.array([T2[0], [[0.5, 0.6], [0.5, 0.4]]])), "T[1, 0, :] sums to 1.1, not 1"),
    (dict(O=np.array([O2[0], [[0.6, 0.4], [0.25, 0.7]]])), "O[1, 1, :] sums to 0.95, not 1"),
    # off by 2e-6, past the 1e-6 tolerance: the sum is shown to enough digits to see it
    (dict(T=np.array([[[0.7, 0.300002], [0.2, 0.8]], T2[1]])), "T[0, 0, :] sums to 1.000002, not 1"),
    (dict(R=np.array([[1.0, np.nan], [0.5, 3.0]])), "R must be finite"),
    (dict(R=np.array([[1.0, 2.0], [-np.inf, 3.0]])), "R must be finite"),
    (dict(gamma=-0.1), "gamma must be in [0, 1], got -0.1"),
    (dict(gamma=1.5), "gamma must be in [0, 1], got 1.5"),
    (dict(gamma=float("nan")), "gamma must be in [0, 1], got nan"),
    (dict(start=[1.0]), "start must be a probability vector over the 2 states"),
    (dict(start=[0.5, 0.25, 0.25]), "start must be a probability vector over the 2 states"),
    (dict(start=[1.5, -0.5]), "start must be a probability vector over the 2 states"),
    (dict(start=[0.5, 0.4]), "start must be a probability vector over the 2 states"),
    (dict(start=[0.5, 0.500002]), "start must be a probability vector over the 2 states"),
    (dict(terminal=[True, False, False]), "terminal must be (S,) = (2,), got shape (3,)"),
    (dict(states=["a", "b", "c"]), "states: 3 names for 2 states"),
    (dict(actions=["go"]), "actions: 1 names for 2 actions"),
    (dict(observations=["x", "x"]), "observations: a name is given twice"),
    (dict(states=["1", 1]), "states: a name is given twice"),  # names are compared as text
])
def test_a_model_that_is_not_a_pomdp_is_refused_with_its_reason(kw, message):
    with pytest.raises(ValueError, match=_msg(message)):
        _model(**kw)


def test_rows_and_start_within_the_tolerance_and_gamma_at_its_bounds_are_kept_as_given():
    # off by 1e-7: within the 1e-6 tolerance, kept as written (not renormalised)
    T = np.array([[[0.7, 0.3000001], [0.2, 0.8]], T2[1]])
    O = np.array([O2[0], [[0.6, 0.4], [0.25, 0.7499999]]])
    m = _model(T=T, O=O, start=[0.25, 0.7500001])
    assert m.T[0, 0, 1] == 0.3000001 and m.O[1, 1, 1] == 0.7499999 and m.start[1] == 0.7500001
    for gamma in (0, 1):
        g = _model(gamma=gamma).gamma
        assert g == gamma and type(g) is float
    assert type(_model(gamma=np.float32(0.5)).gamma) is float


def test_the_models_arrays_are_float_copies_made_read_only():
    T = T2.copy()
    m = _model(T=T, R=np.array([[1, -2], [0, 3]]), terminal=[0, 1])
    T[0, 0, 0] = 0.0
    assert m.T[0, 0, 0] == 0.7  # a copy: the caller's array is not the model's
    assert m.R.dtype == np.float64 and m.terminal.dtype == bool and m.terminal.tolist() == [False, True]
    for arr in (m.T, m.O, m.R, m.start, m.terminal):
        assert not arr.flags.writeable
        with pytest.raises(ValueError):
            arr[(0,) * arr.ndim] = 1
    # none given: no state is terminal, still a mask (b[m.terminal] selects, not indexes)
    free = _model()
    assert free.terminal.dtype == bool and free.terminal.tolist() == [False, False]
    assert np.array([0.25, 0.75])[free.terminal].size == 0
    # an integer start belief is made float: the filter's beliefs are written into its copies
    m = _model(start=[0, 1])
    assert m.start.dtype == np.float64 and m.start.tolist() == [0.0, 1.0]


def test_names_default_to_indices_and_are_made_text():
    # three states, two actions, four observations: the counts are told apart
    T = np.broadcast_to(np.eye(3), (2, 3, 3))
    O = np.full((2, 3, 4), 0.25)
    m = POMDP(T, O, np.zeros((2, 3)), 0.5, [1.0, 0.0, 0.0], actions=[7, "go"])
    assert (m.n_states, m.n_actions, m.n_observations) == (3, 2, 4)
    assert m.states == ("0", "1", "2") and m.actions == ("7", "go") and m.observations == ("0", "1", "2", "3")
    assert m.name == "pomdp"


# -- the belief filter ---------------------------------------------------------------------------------
def test_one_belief_update_by_hand():
    m = _model()
    b = np.array([0.25, 0.75])
    # b T_0 = [0.25·0.7 + 0.75·0.2, 0.25·0.3 + 0.75·0.8] = [0.325, 0.675]
    assert m.predict(b, 0) == pytest.approx([0.325, 0.675], abs=1e-15)
    # z = 1: [0.325·0.1, 0.675·0.7] = [0.0325, 0.4725], p(z) = 0.505, b' = [0.0325, 0.4725] / 0.505
    post, pz = m.update(b, 0, 1)
    assert pz == pytest.approx(0.505, abs=1e-15) and type(pz) is float
    assert post == pytest.approx([0.0325 / 0.505, 0.4725 / 0.505], abs=1e-15)
    # z = 0: [0.2925, 0.2025] / 0.495
    post, pz = m.update(b, 0, 0)
    assert pz == pytest.approx(0.495) and post == pytest.approx([0.2925 / 0.495, 0.2025 / 0.495])
    # action 1, z = 0: b T_1 = [0.025 + 0.45, 0.225 + 0.3] = [0.475, 0.525]; ∘ [0.6, 0.25] = [0.285, 0.13125]
    post, pz = m.update(b, 1, 0)
    assert pz == pytest.approx(0.41625) and post == pytest.approx([0.285 / 0.41625, 0.13125 / 0.41625])
    # p(z | b, a) for both z: [0.495, 0.505] for a = 0, [0.41625, 0.58375] for a = 1
    assert m.observation_probs(b, 0) == pytest.approx([0.495, 0.505])
    assert m.observation_probs(b, 1) == pytest.approx([0.41625, 0.58375])


def test_an_observation_no_state_allows_leaves_the_predicted_belief_with_probability_0():
    O = np.array([[[1.0, 0.0], [1.0, 0.0]], [[0.5, 0.5], [0.5, 0.5]]])
    m = _model(O=O)
    with np.errstate(all="raise"):  # no 0 / 0 on the way
        post, pz = m.update(np.array([0.25, 0.75]), 0, 1)
    assert pz == 0.0 and post == pytest.approx([0.325, 0.675])


def test_conditioning_on_going_on_renormalises_over_the_states_that_are_not_terminal():
    T = np.broadcast_to(np.eye(3), (1, 3, 3))
    m = POMDP(T, np.ones((1, 3, 1)), np.zeros((1, 3)), 0.9, [0.2, 0.5, 0.3], terminal=[False, True, False])
    # [0.2, 0, 0.3] / 0.5
    assert m.condition(np.array([0.2, 0.5, 0.3])) == pytest.approx([0.4, 0.0, 0.6], abs=1e-15)
    # all the mass on the terminal state: nothing to condition on, the belief is kept
    all_in = np.array([0.0, 1.0, 0.0])
    assert m.condition(all_in).tolist() == [0.0, 1.0, 0.0]
    # no terminal state: the belief itself, unchanged
    free = POMDP(T, np.ones((1, 3, 1)), np.zeros((1, 3)), 0.9, [0.2, 0.5, 0.3])
    b = np.array([0.2, 0.5, 0.3])
    assert free.condition(b) is b


# -- simulation -------------------------------------------------------------------------------------------
def _chain(terminal=None):
    # action 0 moves 0 → 1 and stays in 1; rewards 2 in state 0, 3 in state 1; the state is observed
    T = np.array([[[0.0, 1.0], [0.0, 1.0]]])
    return POMDP(T, np.broadcast_to(np.eye(2), (1, 2, 2)), [[2.0, 3.0]], 0.5, [1.0, 0.0], terminal=terminal)


def test_simulated_returns_are_discounted_and_end_on_arrival_at_a_terminal_state():
    seen = []

    def policy(b):
        seen.append(b.copy())
        return 0

    # 2 + 0.5·3 + 0.25·3 = 4.25 over three steps
    assert _chain().simulate(policy, episodes=2, horizon=3, seed=0).tolist() == [4.25, 4.25]
    # the policy is fed the start belief, then the filtered one (the state is seen: a point mass on 1)
    assert [b.tolist() for b in seen[:3]] == [[1.0, 0.0], [0.0, 1.0], [0.0, 1.0]] and len(seen) == 6
    # one step: 2; arriving in terminal state 1 ends the run after its step's reward, 2
    assert _chain().simulate(policy, episodes=1, horizon=1, seed=0).tolist() == [2.0]
    assert _chain([False, True]).simulate(policy, episodes=1, horizon=5, seed=0).tolist() == [2.0]


@pytest.mark.parametrize("episodes, horizon", [(0, 5), (3, 0), (-1, -2)])
def test_simulation_needs_an_episode_and_a_step(episodes, horizon):
    with pytest.raises(ValueError, match=_msg(f"episodes and horizon must be >= 1, got {episodes} and {horizon}")):
        _chain().simulate(lambda b: 0, episodes=episodes, horizon=horizon)


def test_simulation_draws_the_start_state_from_the_start_belief_reproducibly_by_seed():
    # one step, start 0.25 / 0.75 over states rewarding 2 and 3: the mean is 2.75
    m = POMDP(np.broadcast_to(np.eye(2), (1, 2, 2)), np.ones((1, 2, 1)), [[2.0, 3.0]], 0.9, [0.25, 0.75])
    r = m.simulate(lambda b: 0, episodes=2000, horizon=1, seed=7)
    assert set(r.tolist()) == {2.0, 3.0} and r.mean() == pytest.approx(2.75, abs=0.03)
    again = m.simulate(lambda b: 0, episodes=2000, horizon=1, seed=np.random.default_rng(7))
    assert np.array_equal(r, again)  # a seed or a Generator of that seed: the same runs


# -- entropies --------------------------------------------------------------------------------------------
def test_entropies_by_hand():
    # H([½, ¼, ¼, 0]) = ½ log 2 + 2 · ¼ log 4 = 1.5 log 2; over log 4: 0.75
    b = np.array([0.5, 0.25, 0.25, 0.0])
    assert entropy(b) == pytest.approx(1.5 * math.log(2), abs=1e-15) and type(entropy(b)) is float
    assert normalised_entropy(b) == pytest.approx(0.75, abs=1e-15)
    assert normalised_entropy(np.array([0.5, 0.5])) == pytest.approx(1.0)
    assert normalised_entropy(np.array([1.0])) == 0.0 and entropy(np.array([0.0, 1.0])) == 0.0


def test_expected_entropy_by_hand_with_an_observation_that_cannot_occur():
    # one action that keeps the state, three observations, the third impossible in both states
    O = np.array([[[0.8, 0.2, 0.0], [0.4, 0.6, 0.0]], [[0.5, 0.5, 0.0], [0.5, 0.5, 0.0]]])
    m = POMDP(np.broadcast_to(np.eye(2), (2, 2, 2)), O, np.zeros((2, 2)), 0.9, [0.5, 0.5])

    def h(*p):
        return -sum(x * math.log(x) for x in p)

    # from ½ / ½: p(z) = [0.6, 0.4, 0]; posteriors [⅔, ⅓] and [¼, ¾]; the blind action keeps log 2
    with np.errstate(all="raise"):
        e = expected_entropy(m, np.array([0.5, 0.5]))
        assert e == pytest.approx([0.6 * h(2 / 3, 1 / 3) + 0.4 * h(0.25, 0.75), math.log(2)], abs=1e-15)
        # a point mass stays one whatever is seen: 0 (its posteriors hold zeros, 0 log 0 = 0)
        assert expected_entropy(m, np.array([1.0, 0.0])).tolist() == [0.0, 0.0]


# -- the MDP's Q ---------------------------------------------------------------------------------------------
def test_mdp_q_of_a_two_cell_maze_by_hand():
    m = maze_pomdp("SG\n", slip=0.2, flip=0.1, gamma=0.9)
    q = mdp_q(m)
    # from the start: east reaches the goal with 0.8 (+100) and bumps with 0.2 (−5): R = 79, and
    # V = 79 + 0.9 · 0.2 V, so V = 79 / 0.82. North and south reach it with 0.1 (slipping east):
    # R = 0.9 · −5 + 0.1 · 100 = 5.5, Q = 5.5 + 0.9 · 0.9 V; stay and west bump for sure: −5 + 0.9 V
    V = 79 / 0.82
    assert q.shape == (2, 5)
    assert q[0] == pytest.approx([-5 + 0.9 * V, 5.5 + 0.81 * V, V, 5.5 + 0.81 * V, -5 + 0.9 * V], abs=1e-9)
    assert q[1] == pytest.approx(np.zeros(5), abs=1e-12)  # the goal absorbs, rewarding nothing more


# -- the maze as a POMDP --------------------------------------------------------------------------------
def test_a_two_cell_maze_by_hand():
    m = maze_pomdp("name: two\nSG\n", slip=0.2, flip=0.1)
    assert m.name == "maze-two" and m.states == ("r0c0", "r0c1") and m.actions == MAZE_ACTIONS
    assert MAZE_ACTIONS == ("stay", "north", "east", "south", "west") and m.gamma == 0.95
    assert m.terminal.tolist() == [False, True] and m.start.tolist() == [1.0, 0.0]
    # from the start: east 0.8 to the goal; north and south slip east with 0.1; stay and west stay
    assert m.T[:, 0, 1] == pytest.approx([0.0, 0.1, 0.8, 0.1, 0.0])
    assert m.T[:, 0].sum(axis=1) == pytest.approx(np.ones(5))
    assert m.T[:, 1].tolist() == [[0.0, 1.0]] * 5  # the goal absorbs
    # rewards: stay −5, north 0.9 · −5 + 0.1 · 100 = 5.5, east 0.8 · 100 + 0.2 · −5 = 79, west −5; the goal 0
    assert m.R[:, 0] == pytest.approx([-5.0, 5.5, 79.0, 5.5, -5.0]) and m.R[:, 1].tolist() == [0.0] * 5
    # walls: the start N, S and W (bits 0, 2, 3: 13, "N-SW"); the goal N, E and S (7, "NES-")
    assert m.observations[13] == "N-SW" and m.observations[7] == "NES-"
    assert m.observations[0] == "----" and m.observations[15] == "NESW" and len(m.observations) == 16
    # each bit misread with 0.1: the true symbol 0.9⁴, one bit off 0.9³ · 0.1, all four 0.1⁴
    assert m.O[0, 0, 13] == pytest.approx(0.9**4) and m.O[0, 0, 12] == pytest.approx(0.9**3 * 0.1)
    assert m.O[0, 0, 2] == pytest.approx(0.1**4) and m.O[3, 1, 7] == pytest.approx(0.9**4)
    assert np.array_equal(m.O[4], m.O[0]) and m.O.sum(axis=2) == pytest.approx(np.ones((5, 2)))


def test_a_two_by_two_maze_with_its_own_rewards_by_hand():
    lay = "S.\n.G\n"
    m = maze_pomdp(lay, slip=0.2, flip=0.1, reward_move=-2.0, reward_stay=-7.0, reward_bump=-3.0, reward_goal=50.0,
                   gamma=0.8)
    assert m.gamma == 0.8 and m.states == ("r0c0", "r0c1", "r1c0", "r1c1")
    # uniform over the three cells that are not the goal
    assert m.start == pytest.approx([1 / 3, 1 / 3, 1 / 3, 0.0]) and m.terminal.tolist() == [False, False, False, True]
    # from r0c0 east: to r0c1 0.8 (move), north 0.1 (bump), south to r1c0 0.1 (move): R = 0.9 · −2 + 0.1 · −3
    assert m.T[2, 0] == pytest.approx([0.1, 0.8, 0.1, 0.0]) and m.R[2, 0] == pytest.approx(-2.1)
    # from r0c1 south: to the goal 0.8 (+50), east 0.1 (bump −3, stays), west to r0c0 0.1 (move −2): 39.5
    assert m.T[3, 1] == pytest.approx([0.1, 0.1, 0.0, 0.8]) and m.R[3, 1] == pytest.approx(39.5)
    assert m.R[0, :3].tolist() == [-7.0] * 3 and m.R[:, 3].tolist() == [0.0] * 5


def test_a_maze_whose_goal_is_a_cell_like_any_other():
    m = maze_pomdp("SG\n", slip=0.2, flip=0.1, goal_terminal=False)
    assert not m.terminal.any() and m.start.tolist() == [0.5, 0.5]
    # from the goal west: back to the start 0.8, the slips north and south bump
    assert m.T[4, 1] == pytest.approx([0.8, 0.2]) and m.T[0].tolist() == [[1.0, 0.0], [0.0, 1.0]]
    given = maze_pomdp("SG\n", slip=0.2, flip=0.1, start=np.array([0.25, 0.75]))
    assert given.start.tolist() == [0.25, 0.75]
