"""The .POMDP format of learning/pomdp_file.py by hand: every statement form (one probability, a row,
a matrix, identity, uniform, wildcards, items by name and by index, later entries overwriting), the
start belief in each form, values: reward|cost, the discount at its bounds, comments and statements
running over lines; each error's exact message with its line and token; the rows' tolerance; the
writer's exact text, its safe names and comments, and UTF-8 whatever the locale."""

import locale
import re

import numpy as np
import pytest

from learning.pomdp import POMDP
from learning.pomdp_file import PomdpFileError, parse_pomdp, read_pomdp, write_pomdp


def _msg(message: str) -> str:
    return "^" + re.escape(message) + "$"


def _bad(text: str, message: str) -> None:
    with pytest.raises(PomdpFileError, match=_msg(message)):
        parse_pomdp(text)


# lines 1-4; every test below that names a line counts from here
HEAD = "discount: 0.9\nstates: a b\nactions: go stay\nobservations: x y\n"
# a valid rest: T identity for both actions, O uniform
VALID = "T: *\nidentity\nO: *\nuniform\n"

# Two states a b, two actions go stay, two observations x y; each form of the format once.
EVERY_FORM = """\
discount: 0.5
states: a b
actions: go stay
observations: x y
start: b
T: go
0.25 0.75
1 0
T: go : 0
0.5 0.5
T: stay
identity
T: stay : 1 : * 0.5
O: go
uniform
O: stay : a
0.8 0.2
O: stay : 1
uniform
O: stay : b : x 0.1
O: stay : b : y 0.9
R: go : a : * : * 2
R: go : b
1 2
3 4
R: stay : * : b
5 6
R: stay : a : a : y -1
"""


def test_every_statement_form_by_hand():
    m = parse_pomdp(EVERY_FORM)
    assert (m.states, m.actions, m.observations) == (("a", "b"), ("go", "stay"), ("x", "y"))
    assert m.gamma == 0.5 and m.start.tolist() == [0.0, 1.0]  # start: b, a state by name
    # T: go as a matrix, then its row 0 ("T: go : 0", by index) overwritten
    assert m.T[0].tolist() == [[0.5, 0.5], [1.0, 0.0]]
    # identity, then row b (index 1) set to 0.5 for every end state (*)
    assert m.T[1].tolist() == [[1.0, 0.0], [0.5, 0.5]]
    assert m.O[0].tolist() == [[0.5, 0.5], [0.5, 0.5]]
    # row a as a row; row b uniform, then each entry overwritten one by one
    assert m.O[1].tolist() == [[0.8, 0.2], [0.1, 0.9]]
    # R[a, s] = sum over s', z of T[a, s, s'] O[a, s', z] R(a, s, s', z):
    #   go, a:   2 everywhere                                       -> 2
    #   go, b:   T = [1, 0], O = [.5, .5], R(s'=a) = [1, 2]          -> 1.5
    #   stay, a: T = [1, 0], O(a) = [.8, .2], R(a, a) = [0, -1]       -> -0.2
    #   stay, b: T = [.5, .5]; s'=a: R = 0; s'=b: O = [.1, .9], R = [5, 6] -> 0.5 * 5.9 = 2.95
    assert m.R == pytest.approx(np.array([[2.0, 1.5], [-0.2, 2.95]]), abs=1e-12)


def test_without_a_values_line_rewards_are_rewards_and_cost_negates_them():
    plain = HEAD + VALID + "R: go : a : * : * 3\nR: stay : b : * : * -2\n"
    assert parse_pomdp(plain).R.tolist() == [[3.0, 0.0], [0.0, -2.0]]
    reward = plain.replace("discount: 0.9\n", "discount: 0.9\nvalues: reward\n")
    assert parse_pomdp(reward).R.tolist() == [[3.0, 0.0], [0.0, -2.0]]
    cost = plain.replace("discount: 0.9\n", "discount: 0.9\nvalues: cost\n")
    assert parse_pomdp(cost).R.tolist() == [[-3.0, 0.0], [0.0, 2.0]]


@pytest.mark.parametrize("gamma", ["0", "1", "0.0", "1.0"])
def test_the_discount_may_be_0_or_1(gamma):
    assert parse_pomdp(HEAD.replace("0.9", gamma) + VALID).gamma == float(gamma)


@pytest.mark.parametrize("line, message", [
    ("discount: 1.5", "<text>:1: discount must be in [0, 1] (token '1.5')"),
    ("discount: -0.1", "<text>:1: discount must be in [0, 1] (token '-0.1')"),
    ("discount: 0.9 0.8", "<text>:1: discount: expected one number"),
    ("discount: inf", "<text>:1: expected a finite number (token 'inf')"),
    ("discount: nan", "<text>:1: expected a finite number (token 'nan')"),
    ("discount: high", "<text>:1: expected a number (token 'high')"),
])
def test_a_bad_discount_names_its_token(line, message):
    _bad(HEAD.replace("discount: 0.9", line) + VALID, message)


def test_comments_end_at_the_first_hash():
    # "# both actions # all rows": were the comment cut at the last '#', "#" and "stays" would be values
    text = "# a model\n" + HEAD + "T: *  # both actions # all rows\nidentity\nO: * # uniform\nuniform\n"
    assert parse_pomdp(text).T.tolist() == [np.eye(2).tolist()] * 2


def test_a_keyword_alone_on_its_line_takes_the_next_lines():
    text = ("discount:\n0.9\nstates:\na b c\nactions:\ngo\nobservations:\nx\n"
            "start include:\n0 c\nT: go\nidentity\nO: go\nuniform\n")
    m = parse_pomdp(text)
    assert m.gamma == 0.9 and m.states == ("a", "b", "c") and m.start.tolist() == [0.5, 0.0, 0.5]


# -- the start belief ------------------------------------------------------------------------------
S3 = "discount: 0.9\nstates: a b c\nactions: go\nobservations: x\nT: go\nidentity\nO: go\nuniform\n"


@pytest.mark.parametrize("start, belief", [
    ("", [1 / 3, 1 / 3, 1 / 3]),  # no start line: uniform
    ("start: uniform", [1 / 3, 1 / 3, 1 / 3]),
    ("start: b", [0.0, 1.0, 0.0]),  # a state by name
    ("start: 0.25 0 0.75", [0.25, 0.0, 0.75]),  # a probability may be 0
    ("start:\n0.25\n0 0.75", [0.25, 0.0, 0.75]),
    ("start include: a c", [0.5, 0.0, 0.5]),
    ("start include: 2", [0.0, 0.0, 1.0]),  # by index
    ("start include: *", [1 / 3, 1 / 3, 1 / 3]),
    ("start exclude: b", [0.5, 0.0, 0.5]),
    ("start exclude: 0", [0.0, 0.5, 0.5]),
    ("start exclude: a b", [0.0, 0.0, 1.0]),
])
def test_the_start_belief_in_each_form(start, belief):
    assert parse_pomdp(S3 + start + "\n").start.tolist() == belief


@pytest.mark.parametrize("start, message", [
    ("start exclude: *", "<text>:9: start exclude: leaves no state to start in"),
    ("start include: d", "<text>:9: not one of the 3 states (token 'd')"),
    ("start: d", "<text>:9: not one of the 3 states (token 'd')"),
    # a single number is a probability vector, not a state index
    ("start: 1", "<text>:9: start: expected 3 probabilities, got 1"),
    ("start: 0.5 0.5", "<text>:9: start: expected 3 probabilities, got 2"),
    ("start: 0.5 0.6 0", "<text>:9: start: the probabilities sum to 1.1, not 1"),
    # the sum is 1, the entry is not a probability: the message names it, on its own line
    ("start:\n1.5\n0 -0.5", "<text>:11: start: a probability must be >= 0 (token '-0.5')"),
    ("start: 0.5 x 0.5", "<text>:9: expected a number (token 'x')"),
    ("start: uniform\nstart exclude: a", "<text>:10: 'start exclude:' and 'start:' both given"),
    ("start: uniform\nstart include: a", "<text>:10: 'start include:' and 'start:' both given"),
    ("start include: a\nstart exclude: b", "<text>:10: 'start exclude:' and 'start include:' both given"),
    ("start: uniform\nstart: b", "<text>:10: 'start:' given twice (first on line 9)"),
    ("start exclude: a\nstart exclude: b", "<text>:10: 'start exclude:' given twice (first on line 9)"),
])
def test_a_bad_start_names_its_line(start, message):
    _bad(S3 + start + "\n", message)


# -- the preamble ----------------------------------------------------------------------------------
@pytest.mark.parametrize("text, message", [
    ("discount: 0.9\nstates: 0\nactions: 1\nobservations: 1\n", "<text>:2: states: need at least one (token '0')"),
    ("discount: 0.9\nstates:\nactions: 1\nobservations: 1\n", "<text>:2: states: give a count or the names"),
    ("discount: 0.9\nstates: 1\nactions: 1\nobservations: x y y\n",
     "<text>:4: observations: a name given twice (token 'y')"),
    ("discount: 0.9\ndiscount: 0.8\nstates: 1\nactions: 1\nobservations: 1\n",
     "<text>:2: 'discount:' given twice (first on line 1)"),
    ("discount: 0.9\nvalues: utility\nstates: 1\nactions: 1\nobservations: 1\n",
     "<text>:2: values: must be reward or cost (token 'utility')"),
    ("discount: 0.9\nvalues: reward cost\nstates: 1\nactions: 1\nobservations: 1\n",
     "<text>:2: values: must be reward or cost (token 'reward cost')"),
    ("discount: 0.9\nactions: 1\nobservations: 1\n", "<text>: no 'states:' line"),
    ("discount: 0.9\nstates: 1\nobservations: 1\n", "<text>: no 'actions:' line"),
    ("discount: 0.9\nstates: 1\nactions: 1\n", "<text>: no 'observations:' line"),
    ("\n# nothing yet\nhello: 1\n", "<text>:3: expected a preamble line such as 'discount: 0.95' (token 'hello')"),
])
def test_a_bad_preamble_names_its_line_and_token(text, message):
    _bad(text, message)


def test_a_count_is_an_ascii_or_unicode_decimal_and_any_other_digit_is_a_name():
    # '²' is a digit to str.isdigit but not a number to int(): it names a state (it used to crash
    # with a ValueError that named no line)
    m = parse_pomdp("discount: 0.9\nstates: ²\nactions: 1\nobservations: 1\nT: * : * : * 1\nO: * : * : * 1\n")
    assert m.states == ("²",)
    _bad(HEAD + "T: go : ² : a 1\n", "<text>:5: not one of the 2 states (token '²')")
    assert parse_pomdp("discount: 0.9\nstates: ٣\nactions: 1\nobservations: 1\n"
                       "T: *\nidentity\nO: *\nuniform\n").states == ("0", "1", "2")  # Arabic-Indic 3


def test_items_are_named_by_name_then_by_index():
    # named states, reached by their 0-based index too
    m = parse_pomdp(HEAD + "T: 0 : 1 : 0 1\nT: 0 : 1 : b 0\nT: 0 : 0 : a 1\nT: 1\nidentity\nO: *\nuniform\n")
    assert m.T[0].tolist() == [[1.0, 0.0], [1.0, 0.0]]
    _bad(HEAD + "T: go : 2 : a 1\n", "<text>:5: not one of the 2 states (token '2')")
    _bad("discount: 0.9\nstates: 2\nactions: 1\nobservations: 1\nT: 0 : 2 : 0 1\n",
         "<text>:5: not one of the 2 states (token '2')")
    _bad(HEAD + "T: jump : a : a 1\n", "<text>:5: not one of the 2 actions (token 'jump')")
    _bad(HEAD + "O: go : a : z 1\n", "<text>:5: not one of the 2 observations (token 'z')")


# -- entries ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("entry, message", [
    ("T: go : a : b : a 1", "<text>:5: T: expected at most 3 fields separated by ':'"),
    ("R: go : a : b : x : y 1", "<text>:5: R: expected at most 4 fields separated by ':'"),
    ("T: go : : a 1", "<text>:5: T: field 2 is empty"),
    ("T: : a : a 1", "<text>:5: T: field 1 is empty"),  # it said "expected at most 3 fields"
    ("O:", "<text>:5: O: field 1 is empty"),
    ("T: go : a :", "<text>:5: T: field 3 is empty"),
    ("T: go : a\nb : a 1", "<text>:6: T: one name per field (token 'b')"),  # the line of the second name
    ("R: go 5", "<text>:5: R: give at least the action and the start state (R: a : s …)"),
    ("T: go : a : a", "<text>:5: T: expected one number, got 0"),
    ("T: go : a : a 1 0.5", "<text>:5: T: expected one number, got 2 (token '0.5')"),
    ("T: go : a\n1 0\n0.5", "<text>:7: T: expected 2 numbers, got 3 (token '0.5')"),  # the first one too many
    ("T: go : a\n\n1", "<text>:7: T: expected 2 numbers, got 1"),  # the line of the first value
    ("R: go : a\n1 2 3", "<text>:6: R: expected 2 x 2 numbers, got 3"),
    ("O: go : a\nidentity", "<text>:6: O: expected 2 numbers, got 1"),  # identity is T's alone
    ("T: go : a\nidentity", "<text>:6: T: expected 2 numbers, got 1"),  # and for a whole matrix
    ("R: go : a : a\nuniform", "<text>:6: R: expected 2 numbers, got 1"),  # uniform is T's and O's
    ("T: go : a : a inf", "<text>:5: expected a finite number (token 'inf')"),
    ("T: go : a\n0 -0.5 1.5", "<text>:6: T: expected 2 numbers, got 3 (token '1.5')"),
    ("T: go : a\n0 -0.5", "<text>:6: T: a probability must be >= 0 (token '-0.5')"),
    ("O: go : a\n0\n-0.5", "<text>:7: O: a probability must be >= 0 (token '-0.5')"),
])
def test_a_bad_entry_names_its_line_and_token(entry, message):
    _bad(HEAD + entry + "\n" + VALID, message)


def test_the_first_negative_probability_is_named_not_a_zero_before_it():
    text = "discount: 0.9\nstates: 3\nactions: 1\nobservations: 1\nT: 0 : 0\n0 1.5 -0.5\n"
    _bad(text, "<text>:6: T: a probability must be >= 0 (token '-0.5')")


def test_a_reward_may_be_negative_and_an_entry_may_be_a_whole_matrix_over_observations():
    # R: a : s  is an S x Z matrix; R: a : s : s'  a row over Z
    m = parse_pomdp(HEAD + VALID + "R: go : b\n-1 -2\n-3 -4\nR: stay : a : b\n-5 -6\n")
    # go, b: T = [0, 1] (identity), O = [.5, .5], R(s'=b) = [-3, -4] -> -3.5;  stay, a: T = [1, 0] -> 0
    assert m.R.tolist() == [[0.0, -3.5], [0.0, 0.0]]


@pytest.mark.parametrize("stray", ["start uniform", "start include", "start exclude a"])
def test_a_start_line_without_its_colon_is_not_ignored(stray):
    # no colon: the line continues the entry before it, whose count then fails on it
    got = len(stray.split()) + 1
    _bad(HEAD + VALID + "T: go : a : a 1\n" + stray + "\n",
         f"<text>:10: T: expected one number, got {got} (token 'start')")


# -- the rows of T and O ---------------------------------------------------------------------------
def test_a_bad_row_names_the_line_that_set_it_last():
    _bad(HEAD + "T: *\nidentity\nO: *\nuniform\nO: stay : b\n0.5 0.25\n",
         "<text>:9: O: stay : b: the probabilities over each observation sum to 0.75, not 1 (row line 9)")
    _bad(HEAD + "T: *\nidentity\nT: stay : b : a 1\nO: *\nuniform\n",
         "<text>:7: T: stay : b: the probabilities over each end state sum to 2, not 1 (row line 7)")


def test_a_row_never_set_is_named_as_such():
    _bad(HEAD + "T: go\nidentity\nT: stay : a\n1 0\nO: *\nuniform\n",
         "<text>:0: T: stay : b: the probabilities over each end state sum to 0, not 1 (row never set)")
    _bad(HEAD + "T: *\nidentity\nO: go\nuniform\n",
         "<text>:0: O: stay : a: the probabilities over each observation sum to 0, not 1 (row never set)")


def test_rows_sum_to_1_within_the_tolerance_and_are_kept_as_written():
    # ROW_TOLERANCE is 1e-6: off by 1e-7 is accepted (and kept exactly), off by 2e-6 is not
    m = parse_pomdp(HEAD + "T: *\n0.5 0.5000001\n0 0.9999999\nO: *\nuniform\nstart: 0.4999999 0.5\n")
    assert m.T[0, 0].tolist() == [0.5, 0.5000001] and m.T[0, 1].tolist() == [0.0, 0.9999999]
    assert m.start.tolist() == [0.4999999, 0.5]
    # the sum is shown to 10 digits: "1.000002", where 6 said "1" (sum to 1, not 1)
    _bad(HEAD + "T: *\n0.5 0.500002\n0 1\nO: *\nuniform\n",
         "<text>:5: T: go : a: the probabilities over each end state sum to 1.000002, not 1 (row line 5)")
    _bad(HEAD + VALID + "start: 0.5 0.499998\n", "<text>:9: start: the probabilities sum to 0.999998, not 1")


# -- files -----------------------------------------------------------------------------------------
def test_errors_name_the_file_and_the_model_is_named_by_it(tmp_path):
    good = tmp_path / "grid.pomdp"
    good.write_text(HEAD + VALID, encoding="utf-8")
    assert read_pomdp(good).name == "grid" and read_pomdp(str(good)).name == "grid"
    assert parse_pomdp(HEAD + VALID, "models/x/maze.pomdp").name == "maze"
    bad = tmp_path / "bad.pomdp"
    bad.write_text(HEAD + "T: go : c : a 1\n", encoding="utf-8")
    with pytest.raises(PomdpFileError, match=_msg(f"{bad}:5: not one of the 2 states (token 'c')")):
        read_pomdp(bad)
    binary = tmp_path / "binary.pomdp"
    binary.write_bytes(b"discount: 0.9\n\xff\xfe\n")
    with pytest.raises(PomdpFileError, match=_msg(f"{binary}: not a text file")):
        read_pomdp(binary)


@pytest.fixture
def ascii_locale():
    """The C locale's ASCII as the default text encoding (this process is not in UTF-8 mode)."""
    saved = locale.setlocale(locale.LC_CTYPE)
    locale.setlocale(locale.LC_CTYPE, "C")
    try:
        if locale.getpreferredencoding(False).lower().replace("-", "") in ("utf8",):
            pytest.skip("the C locale is UTF-8 here (UTF-8 mode)")
        yield
    finally:
        locale.setlocale(locale.LC_CTYPE, saved)


def test_files_are_utf8_whatever_the_locale(tmp_path, ascii_locale):
    m = POMDP(np.stack([np.eye(2)]), np.full((1, 2, 1), 1.0), np.array([[1.0, 2.0]]), 0.9, np.array([0.5, 0.5]),
              states=["café", "thé"], actions=["boire"], observations=["rien"])
    path = write_pomdp(m, tmp_path / "m.pomdp", comment="à la carte")
    assert "café thé".encode("utf-8") in path.read_bytes() and "# à la carte".encode("utf-8") in path.read_bytes()
    back = read_pomdp(path)
    assert back.states == ("café", "thé") and back.R.tolist() == [[1.0, 2.0]]


# -- writing ---------------------------------------------------------------------------------------
def test_the_written_text_by_hand(tmp_path):
    m = POMDP(np.array([[[1.0, 0.0], [0.25, 0.75]]]), np.array([[[0.5, 0.5], [0.1, 0.9]]]),
              np.array([[-1.0, 0.1]]), 0.95, np.array([0.2, 0.8]))
    path = write_pomdp(m, tmp_path / "m.pomdp", comment="two states\none action")
    assert path == tmp_path / "m.pomdp"
    assert path.read_text(encoding="utf-8") == (
        "# two states\n# one action\n"
        "discount: 0.95\nvalues: reward\nstates: 2\nactions: 1\nobservations: 2\nstart: 0.2 0.8\n\n"
        "T: 0\n1.0 0.0\n0.25 0.75\nO: 0\n0.5 0.5\n0.1 0.9\n"
        "R: 0 : 0 : * : * -1.0\nR: 0 : 1 : * : * 0.1\n")


def test_names_are_made_safe_and_fall_back_to_indices_when_they_collide(tmp_path):
    T, O = np.stack([np.eye(4)]), np.full((1, 4, 2), 0.5)
    m = POMDP(T, O, np.zeros((1, 4)), 0.9, np.full(4, 0.25), states=["tiger left", "a:b#c", "1st", "*"],
              actions=["go"], observations=["x y", "z"])
    path = write_pomdp(m, tmp_path / "safe.pomdp")
    text = path.read_text(encoding="utf-8")
    assert "states: tiger_left a_b_c s1st _\n" in text and "observations: x_y z\n" in text
    back = read_pomdp(path)
    assert back.states == ("tiger_left", "a_b_c", "s1st", "_") and back.observations == ("x_y", "z")
    # "a b" and "a:b" are both a_b: the states are then written by their count
    m2 = POMDP(np.stack([np.eye(2)]), np.full((1, 2, 1), 1.0), np.zeros((1, 2)), 0.9, np.full(2, 0.5),
               states=["a b", "a:b"], actions=["go"], observations=["z"])
    path2 = write_pomdp(m2, tmp_path / "collide.pomdp")
    assert "states: 2\n" in path2.read_text(encoding="utf-8") and "R: go : 1 : * : * 0.0" in path2.read_text()
    assert read_pomdp(path2).states == ("0", "1")


def test_a_random_model_reads_back_bit_for_bit(tmp_path):
    rng = np.random.default_rng(19)
    S, A, Z = 4, 3, 3
    m = POMDP(rng.dirichlet(np.ones(S), size=(A, S)), rng.dirichlet(np.ones(Z), size=(A, S)),
              rng.normal(size=(A, S)), 0.97, rng.dirichlet(np.ones(S)),
              states=[f"room {i}" for i in range(S)], actions=["n", "s", "e"], observations=["wall", "door", "0"])
    back = read_pomdp(write_pomdp(m, tmp_path / "r.pomdp"))
    for k in ("T", "O", "start"):
        assert np.array_equal(getattr(back, k), getattr(m, k)), k
    # R is written as R: a : s : * : *, and read back as sum over s', z of T O R = R (the rows sum to ~1)
    assert back.R == pytest.approx(m.R, abs=1e-12) and back.gamma == 0.97
    assert back.states == ("room_0", "room_1", "room_2", "room_3") and back.observations == ("wall", "door", "s0")
