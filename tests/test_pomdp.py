"""Tabular POMDPs: the belief filter against the HMM's forward step, the .POMDP format, QMDP, PBVI
(Perseus) on the tiger problem, information gain, and the maze as a POMDP."""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimation.hmm import forward
from learning.belief_policies import QMDP, AlphaPolicy, Dual, MostLikelyState, Voting
from learning.pbvi import AlphaVectors, belief_points, pbvi
from learning.pomdp import POMDP, entropy, expected_entropy, maze_pomdp, mdp_q, normalised_entropy
from learning.pomdp_file import PomdpFileError, parse_pomdp, read_pomdp, write_pomdp
from sim.layouts import load_layout, models_dir
from sim.maze_model import sensor_matrix, transition_matrix

TIGER = models_dir() / "pomdp" / "tiger.pomdp"


def _random_model(rng, S, A, Z, gamma=0.9):
    T = rng.dirichlet(np.ones(S), size=(A, S))
    O = rng.dirichlet(np.ones(Z), size=(A, S))
    R = rng.normal(size=(A, S))
    return POMDP(T, O, R, gamma, rng.dirichlet(np.ones(S)))


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 6), st.integers(1, 4), st.integers(1, 5), st.integers(0, 2**31 - 1))
def test_law_the_filter_is_the_hmms_forward_step(S, A, Z, seed):
    rng = np.random.default_rng(seed)
    m = _random_model(rng, S, A, Z)
    acts = rng.integers(A, size=4)
    obs = rng.integers(Z, size=5)
    # the HMM: one observation matrix, a transition matrix per step (time-varying A)
    a_obs = int(rng.integers(A))
    m1 = POMDP(m.T, np.broadcast_to(m.O[a_obs], m.O.shape), m.R, m.gamma, m.start)
    alpha, _ = forward(m1.start, np.stack([m1.T[a] for a in acts]), m1.O[a_obs], obs)
    b = m1.start * m1.O[0, :, obs[0]]
    b = b / b.sum()
    assert b == pytest.approx(alpha[0], abs=1e-12)
    for t, a in enumerate(acts):
        b, pz = m1.update(b, int(a), int(obs[t + 1]))
        assert b == pytest.approx(alpha[t + 1], abs=1e-10) and 0 < pz <= 1 + 1e-12
        assert b.sum() == pytest.approx(1.0)  # a probability vector
        assert pz == pytest.approx(float(m1.observation_probs(alpha[t], int(a))[obs[t + 1]]), rel=1e-9)


def test_one_filter_step_by_hand():
    # two states, "listen": stays; hears the truth with 0.85. From 0.5/0.5, hearing "left" twice:
    m = read_pomdp(TIGER)
    b, pz = m.update(m.start, 0, 0)
    assert b == pytest.approx([0.85, 0.15]) and pz == pytest.approx(0.5)
    b, pz = m.update(b, 0, 0)
    assert b == pytest.approx([0.85**2 / (0.85**2 + 0.15**2), 0.15**2 / (0.85**2 + 0.15**2)])
    assert pz == pytest.approx(0.85 * 0.85 + 0.15 * 0.15)
    # opening a door starts again: the belief is uniform whatever was heard
    assert m.update(b, 1, 1)[0] == pytest.approx([0.5, 0.5])


def test_tiger_is_read_as_its_textbook_definition():
    m = read_pomdp(TIGER)
    assert m.states == ("tiger-left", "tiger-right") and m.actions == ("listen", "open-left", "open-right")
    assert m.gamma == 0.95 and m.start == pytest.approx([0.5, 0.5])
    assert m.R.tolist() == [[-1.0, -1.0], [-100.0, 10.0], [10.0, -100.0]]
    assert np.array_equal(m.T[0], np.eye(2)) and m.T[1] == pytest.approx(np.full((2, 2), 0.5))
    assert m.O[0].tolist() == [[0.85, 0.15], [0.15, 0.85]]


def test_pbvis_later_rounds_find_the_beliefs_two_random_ones_miss_on_tiger():
    m = read_pomdp(TIGER)
    # 2 random beliefs: the start and one after a listen, too few to learn that opening pays; the
    # blind bound's listening for ever is worth −1 / (1 − 0.95) = −20. Two more rounds of 2 beliefs
    # each, those the policy so far meets, reach SARSOP's 19.3714
    assert pbvi(m, n_beliefs=2, seed=0).value(m.start) == pytest.approx(-20.0, abs=1e-4)
    assert pbvi(m, n_beliefs=2, rounds=3, seed=0).value(m.start) == pytest.approx(19.3714, rel=1e-4)


def test_pbvi_on_tiger_is_within_1_percent_of_sarsops_value():
    m = read_pomdp(TIGER)
    alphas = pbvi(m, n_beliefs=50, seed=0, tol=1e-7, max_stages=3000)
    # 19.3714: SARSOP's converged bound at the uniform start (pomdp_py's documented run)
    assert alphas.value(m.start) == pytest.approx(19.3714, rel=0.01)
    assert alphas.converged
    policy = AlphaPolicy(alphas, m.n_actions)
    assert policy(m.start) == 0  # listen first
    assert policy(np.array([0.99, 0.01])) == 2  # sure the tiger is left: open the right door
    returns = m.simulate(policy, episodes=600, horizon=120, seed=1)
    ci = 1.96 * returns.std(ddof=1) / math.sqrt(len(returns))
    assert abs(returns.mean() - alphas.value(m.start)) < ci  # the simulated return agrees within its CI


def test_pbvi_never_exceeds_the_mdp_and_improves_on_the_blind_bound():
    rng = np.random.default_rng(4)
    m = _random_model(rng, 5, 3, 3, gamma=0.9)
    V_mdp = mdp_q(m).max(axis=1)
    alphas = pbvi(m, n_beliefs=40, seed=2, tol=1e-8)
    probe = np.vstack([belief_points(m, 60, seed=9), rng.dirichlet(np.ones(5), size=60)])
    for b in probe:
        assert alphas.value(b) <= b @ V_mdp + 1e-9
    assert alphas.value(m.start) > m.R.min() / (1 - m.gamma)


def test_qmdp_is_the_mdp_policy_on_a_point_mass():
    m = maze_pomdp("labyrinth", slip=0.2, flip=0.1)
    Q = mdp_q(m)
    q, mls, vote = QMDP(Q), MostLikelyState(Q), Voting(Q)
    for s in range(m.n_states):
        b = np.eye(m.n_states)[s]
        best = int(np.argmax(Q[s]))
        assert q(b) == mls(b) == vote(b) == best
    # on a split belief QMDP weighs the values; voting counts the states' choices
    b = np.zeros(m.n_states)
    b[[3, 17]] = [0.6, 0.4]
    assert q.values(b) == pytest.approx(0.6 * Q[3] + 0.4 * Q[17])
    votes = vote.values(b)
    assert votes[int(np.argmax(Q[3]))] >= 0.6 and votes.sum() == pytest.approx(1.0)


def test_information_gain_is_zero_for_a_move_that_cannot_change_the_belief():
    rng = np.random.default_rng(0)
    S = 4
    T = np.stack([np.eye(S), rng.dirichlet(np.ones(S), size=S)])
    O = np.stack([np.full((S, 3), 1 / 3), rng.dirichlet(np.ones(3), size=S)])  # action 0 hears nothing
    m = POMDP(T, O, np.zeros((2, S)), 0.9, np.full(S, 0.25))
    b = rng.dirichlet(np.ones(S))
    h = expected_entropy(m, b)
    assert h[0] == pytest.approx(entropy(b), abs=1e-12)  # stays put, learns nothing: gain 0
    assert h[1] < entropy(b @ T[1]) + 1e-12  # a reading never raises the expected entropy
    # the maze without slip: from a known cell a move lands in a known cell, nothing to learn
    maze = maze_pomdp("labyrinth", slip=0.0, flip=0.1)
    point = np.eye(maze.n_states)[5]
    assert expected_entropy(maze, point) == pytest.approx(np.zeros(5), abs=1e-12)
    # hand-worked: a uniform belief over 2 states that one perfect bit tells apart
    two = POMDP(np.eye(2)[None], np.eye(2)[None], np.zeros((1, 2)), 0.9, np.array([0.5, 0.5]))
    assert expected_entropy(two, two.start)[0] == 0.0 and entropy(two.start) == pytest.approx(math.log(2))


def test_the_dual_informs_when_lost_and_plans_when_sure():
    m = maze_pomdp("labyrinth", slip=0.2, flip=0.1)
    Q = mdp_q(m)
    dual = Dual(m, Q, threshold=0.5, moves=(1, 2, 3, 4))
    a = dual(m.start)
    assert dual.informing and a in (1, 2, 3, 4)
    assert a == int(np.argmin(np.where([False, True, True, True, True], expected_entropy(m, m.start), np.inf)))
    sure = np.eye(m.n_states)[7]
    assert dual(sure) == QMDP(Q)(sure) and not dual.informing
    assert normalised_entropy(m.start) == pytest.approx(math.log(m.n_states - 1) / math.log(m.n_states))


def test_the_maze_pomdp_is_the_hmms_model():
    lay = load_layout("labyrinth")
    m = maze_pomdp(lay, slip=0.2, flip=0.1)
    goal = m.terminal
    assert goal.sum() == 1 and m.start[goal].sum() == 0
    for a in range(5):
        assert np.array_equal(m.T[a][~goal], transition_matrix(lay, a, 0.2)[~goal])
        assert np.array_equal(m.O[a], sensor_matrix(lay, 0.1))
    # rewards by hand: a move north from the start cell r1c1 (row 1 is free there? the wall above it is not)
    s = lay.cell_index(lay.start)
    assert m.R[0, s] == -5.0  # staying
    assert m.T[:, goal][:, :, goal].tolist() == [[[1.0]]] * 5  # the goal absorbs
    walkers = maze_pomdp(lay, slip=0.2, flip=0.1, goal_terminal=False)
    assert not walkers.terminal.any() and np.array_equal(walkers.T[2], transition_matrix(lay, 2, 0.2))


def test_conditioning_on_going_on_drops_the_goal():
    m = maze_pomdp("labyrinth", slip=0.2, flip=0.1)
    b = np.full(m.n_states, 1.0 / m.n_states)
    c = m.condition(b)
    assert c[m.terminal].sum() == 0 and c.sum() == pytest.approx(1.0)
    assert c[~m.terminal] == pytest.approx(b[~m.terminal] / b[~m.terminal].sum())


# -- the file format ---------------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(st.integers(1, 5), st.integers(1, 3), st.integers(1, 4), st.integers(0, 2**31 - 1), st.booleans())
def test_law_a_written_model_reads_back_the_same(S, A, Z, seed, named):
    import tempfile
    from pathlib import Path
    rng = np.random.default_rng(seed)
    m = _random_model(rng, S, A, Z, gamma=float(rng.uniform(0, 1)))
    if named:
        m = POMDP(m.T, m.O, m.R, m.gamma, m.start, states=[f"s-{i}" for i in range(S)],
                  actions=[f"act{i}" for i in range(A)], observations=[f"z{i}" for i in range(Z)])
    with tempfile.TemporaryDirectory() as tmp:
        back = read_pomdp(write_pomdp(m, Path(tmp) / "m.pomdp"))
    for k in ("T", "O", "start"):
        assert np.array_equal(getattr(back, k), getattr(m, k)), k
    assert back.R == pytest.approx(m.R, abs=1e-12) and back.gamma == m.gamma
    assert (back.states, back.actions, back.observations) == (m.states, m.actions, m.observations)


def test_the_formats_forms_wildcards_and_costs():
    text = """
    discount: 0.9
    values: cost
    states: 3
    actions: a b
    observations: x y
    start include: 0 2
    T: * : 0 : 1 1.0
    T: * : 1
    0 0 1
    T: a : 2
    uniform
    T: b : 2 : 2 1.0
    O: *
    uniform
    O: b : 2
    1.0 0.0
    R: * : * : * : * 1
    R: b : 0 : * : * 3
    """
    m = parse_pomdp(text)
    assert m.start.tolist() == [0.5, 0.0, 0.5]
    assert m.T[0].tolist() == [[0, 1, 0], [0, 0, 1], [1 / 3, 1 / 3, 1 / 3]]
    assert m.T[1, 2].tolist() == [0, 0, 1] and m.O[1, 2].tolist() == [1, 0] and m.O[0, 2].tolist() == [0.5, 0.5]
    assert m.R == pytest.approx(np.array([[-1, -1, -1], [-3, -1, -1]]))  # costs are negated rewards


@pytest.mark.parametrize("text, message", [
    ("discount: 0.9\nstates: 2\nactions: 1\nobservations: 1\nT: 0\n1 0\n0 0.5\nO: *\nuniform\n",
     r"<text>:5: T: 0 : 1: the probabilities over each end state sum to 0.5, not 1"),
    ("discount: 0.9\nstates: a b\nactions: go\nobservations: 1\nT: go : c : a 1\n", r"<text>:5: not one of the 2 states \(token 'c'\)"),
    ("discount: 0.9\nstates: 2\nactions: 1\nobservations: 1\nT: 0\n1 0 0\n", r"<text>:6: T: expected 2 x 2 numbers, got 3"),
    ("discount: 0.9\nstates: 2\nactions: 1\nobservations: 1\nT: 0 : 0 : 1 x\n", r"<text>:5: expected a number \(token 'x'\)"),
    ("discount: 1.5\nstates: 2\nactions: 1\nobservations: 1\n", r"<text>:1: discount must be in \[0, 1\]"),
    ("states: 2\nactions: 1\nobservations: 1\n", "<text>: no 'discount:' line"),
    ("hello\n", r"<text>:1: expected a preamble line"),
    ("discount: 0.9\nstates: a a\nactions: 1\nobservations: 1\n", r"<text>:2: states: a name given twice \(token 'a'\)"),
    ("discount: 0.9\nvalues: utility\nstates: 1\nactions: 1\nobservations: 1\n", "values: must be reward or cost"),
    ("discount: 0.9\nstates: 2\nactions: 1\nobservations: 1\nstart: 0.5 0.6\n", "start: the probabilities sum to 1.1"),
    ("discount: 0.9\nstates: 2\nactions: 1\nobservations: 1\nT: 0 : 0 : 1 -0.5\n", r"a probability must be >= 0 \(token '-0.5'\)"),
])
def test_bad_files_name_the_line_and_the_token(text, message):
    with pytest.raises(PomdpFileError, match=message):
        parse_pomdp(text)


def test_reading_a_missing_file_or_a_folder(tmp_path):
    with pytest.raises(PomdpFileError, match="no such file"):
        read_pomdp(tmp_path / "nope.pomdp")
    with pytest.raises(PomdpFileError, match="a folder"):
        read_pomdp(tmp_path)


# -- the belief policies at their edges, by hand -----------------------------------------------------
def _msg(message: str) -> str:
    return "^" + re.escape(message) + "$"


def _two_state():
    """Two states, two actions: action 0 stays and hears nothing, action 1 stays and reads the state."""
    T = np.stack([np.eye(2), np.eye(2)])
    O = np.stack([np.full((2, 2), 0.5), np.eye(2)])
    return POMDP(T, O, np.zeros((2, 2)), 0.9, np.array([0.5, 0.5]))


@pytest.mark.parametrize("Q", [[1.0, 2.0], [[np.nan, 1.0]], [[1.0, np.inf]], [[None, 1.0]], np.zeros((0, 3)),
                               np.zeros((3, 0)), np.zeros((1, 2, 2))])
def test_belief_policies_refuse_a_q_that_is_not_a_finite_table(Q):
    shape = np.shape(np.asarray(Q, dtype=object))
    for cls in (QMDP, MostLikelyState, Voting):
        with pytest.raises(ValueError, match=_msg(f"Q must be a finite (S, A) table with S, A >= 1, got shape {shape}")):
            cls(Q)


def test_belief_policies_of_one_state_and_one_action_and_of_integer_tables():
    for cls in (QMDP, MostLikelyState, Voting):
        p = cls([[3]])
        assert p(np.array([1.0])) == 0 and p.values(np.array([1.0])).tolist() == [3.0 if cls is not Voting else 1.0]
        v = cls([[0, 2], [5, 1]]).values(np.array([0.25, 0.75]))
        assert v.dtype == np.float64, cls.__name__
    assert MostLikelyState([[0, 2], [5, 1]]).values(np.array([0.25, 0.75])).tolist() == [5.0, 1.0]


def test_voting_scores_every_action_even_one_that_no_state_prefers():
    vote = Voting([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])  # action 2 is no state's best
    assert vote.values(np.array([0.3, 0.7])).tolist() == [0.3, 0.7, 0.0]


def test_the_dual_at_its_thresholds_and_its_moves():
    m, Q = _two_state(), [[1.0, 0.0], [0.0, 1.0]]
    sure, lost = np.array([1.0, 0.0]), np.array([0.5, 0.5])  # normalised entropy −0.0 and exactly 1
    always = Dual(m, Q, threshold=0.0)
    assert always.informing is False  # no call yet
    assert always(sure) == 0 and always.informing  # H = 0 is not below 0: it informs, and ties go to 0
    assert always.values(lost).tolist() == [-math.log(2), -0.0]  # reading the state leaves no entropy
    never = Dual(m, Q, threshold=1.0)
    assert never(np.array([0.6, 0.4])) == 0 and not never.informing
    assert never(lost) == 1 and never.informing  # H = 1 is not below 1: it informs
    assert Dual(m, Q).threshold == 0.5 and Dual(m, Q).moves.tolist() == [True, True]
    only = Dual(m, Q, threshold=0.0, moves=[0])
    assert only.values(lost).tolist() == [-math.log(2), -np.inf] and only(lost) == 0
    for bad in (-0.1, 1.5, math.nan):
        with pytest.raises(ValueError, match=_msg(f"threshold must be in [0, 1], got {bad!r}")):
            Dual(m, Q, threshold=bad)
    with pytest.raises(ValueError, match=_msg("moves must name at least one action")):
        Dual(m, Q, moves=[])


def test_alpha_policy_values_are_each_actions_best_vector():
    alphas = AlphaVectors(np.array([[1.0, 0.0], [0.0, 1.0], [0.4, 0.4]]), np.array([0, 0, 2]))
    policy = AlphaPolicy(alphas, 3)
    b = np.array([0.3, 0.7])
    assert policy.values(b) == pytest.approx([0.7, -np.inf, 0.4]) and policy(b) == 0
