"""The sweep's spec, cells, aggregation and folder by hand-worked values and exact messages
(written for mutation testing: tests/MUTANTS.md)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from testbed.config import ConfigError
from testbed.sweep import aggregate as agg
from testbed.sweep import grid, store
from testbed.sweep import spec as sp

LEARN_FIELDS = ", ".join(sorted(f.name for f in dataclasses.fields(sp._cls("learn")) if "kind" in f.metadata))


SET_BY_SWEEP = ("is set by the sweep for each cell (from the master seed and the cell's key); set the sweep's "
                "top-level seed instead")


def _path(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text, encoding="utf-8")
    return p


def _load(tmp_path, text) -> sp.Spec:
    return sp.load_spec(_path(tmp_path, text))


def _refused(tmp_path, text) -> str:
    """load_spec's message for ``text``, less the ``PATH: `` it starts with."""
    p = _path(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        sp.load_spec(p)
    msg = str(exc.value)
    assert msg.startswith(f"{p}: "), msg
    return msg[len(f"{p}: "):]


def _spec(random=None, count=0, seed=0, grid=None) -> sp.Spec:
    return sp.Spec("learn", {}, grid or {}, random or {}, count, [0], seed, 10, "x.toml")


# -- spec.py -------------------------------------------------------------------------------------

def test_a_minimal_spec_takes_the_defaults(tmp_path):
    p = _path(tmp_path, 'experiment = "learn"\n')
    s = sp.load_spec(p)
    assert s == sp.Spec("learn", {}, {}, {}, 0, [0], 0, 10, str(p))
    assert s.canonical() == {"experiment": "learn", "base": {}, "grid": {}, "random": {}, "count": 0,
                             "seeds": [0], "seed": 0, "probe_every": 10}
    assert sp._draws(s) == [{}]


def test_canonical_holds_every_setting(tmp_path):
    s = _load(tmp_path, 'experiment = "learn"\nseeds = [4, 2]\nseed = 9\nprobe_every = 3\n'
                        '[base]\nepisodes = 5\n[grid]\nalpha = [0.1, 0.2]\n'
                        '[random]\ncount = 2\ngamma = { low = 0.5, high = 0.9 }\n')
    assert s.canonical() == {"experiment": "learn", "base": {"episodes": 5}, "grid": {"alpha": [0.1, 0.2]},
                             "random": {"gamma": {"low": 0.5, "high": 0.9}}, "count": 2, "seeds": [4, 2],
                             "seed": 9, "probe_every": 3}
    assert (s.count, s.replicates, s.seed, s.probe_every) == (2, [4, 2], 9, 3)
    assert type(s.count) is int and type(s.seed) is int and type(s.probe_every) is int


def test_flatten_names_nested_tables_with_dots_and_keeps_ranges_whole():
    assert sp._flatten({"a": {"b": {"c": [1]}, "d": [2]}, "e": 3}) == {"a.b.c": [1], "a.d": [2], "e": 3}
    assert sp._flatten({"g": {"low": 1, "high": 2}}) == {"g": {"low": 1, "high": 2}}
    assert sp._flatten({"g": {"low": 1}}) == {"g": {"low": 1}}
    assert sp._flatten({"g": {"high": 2}}) == {"g": {"high": 2}}
    assert sp._flatten({"t": {"g": {"low": 1, "high": 2, "log": True}}}) == {"t.g": {"low": 1, "high": 2, "log": True}}
    assert sp._flatten({"x": 1}, "p.") == {"p.x": 1}
    assert sp._flatten({}) == {}


@pytest.mark.parametrize("text, message", [
    ('experiment = "learn"\nworkers = 4\n',
     "unknown key 'workers' (known: experiment, seeds, seed, base, grid, random, probe_every)"),
    ('experiment = "learnn"\n',
     "experiment = 'learnn': must be one of learn, estimate, localize, identify, navigate, control"),
    ('seeds = 1\n', "experiment = None: must be one of learn, estimate, localize, identify, navigate, control"),
])
def test_unknown_keys_and_experiments_are_refused_with_the_known_ones(tmp_path, text, message):
    assert _refused(tmp_path, text) == message


@pytest.mark.parametrize("seeds, replicates", [("1", [0]), ("3", [0, 1, 2]), ("[0]", [0]), ("[5, 2, 0]", [5, 2, 0])])
def test_seeds_as_a_count_or_a_list(tmp_path, seeds, replicates):
    assert _load(tmp_path, f'experiment = "learn"\nseeds = {seeds}\n').replicates == replicates


@pytest.mark.parametrize("seeds, shown", [
    ("0", "0"), ("-1", "-1"), ("true", "True"), ("false", "False"), ("[]", "[]"), ("[-1]", "[-1]"),
    ("[1.5]", "[1.5]"), ("[true]", "[True]"), ("[0, false]", "[0, False]"), ('"3"', "'3'"), ("2.0", "2.0"),
    ("[1, -1]", "[1, -1]"), ("[[1]]", "[[1]]"),
])
def test_bad_seeds_are_refused(tmp_path, seeds, shown):
    assert _refused(tmp_path, f'experiment = "learn"\nseeds = {seeds}\n') == \
        f"seeds = {shown}: must be a count >= 1 or a non-empty list of integers >= 0"


def test_a_seed_listed_twice_is_refused(tmp_path):
    assert _refused(tmp_path, 'experiment = "learn"\nseeds = [1, 2, 1]\n') == "seeds = [1, 2, 1]: a seed is listed twice"


@pytest.mark.parametrize("value, ok", [("0", 0), ("12", 12), ("-1", None), ("true", None), ("1.0", None), ('"1"', None)])
def test_the_master_seed(tmp_path, value, ok):
    text = f'experiment = "learn"\nseed = {value}\n'
    if ok is None:
        shown = {"true": "True", '"1"': "'1'"}.get(value, value)
        assert _refused(tmp_path, text) == f"seed = {shown}: must be an integer >= 0"
    else:
        assert _load(tmp_path, text).seed == ok


@pytest.mark.parametrize("value, ok", [("1", 1), ("25", 25), ("0", None), ("-2", None), ("true", None), ("2.5", None)])
def test_probe_every(tmp_path, value, ok):
    text = f'experiment = "learn"\nprobe_every = {value}\n'
    if ok is None:
        shown = {"true": "True"}.get(value, value)
        assert _refused(tmp_path, text) == f"probe_every = {shown}: must be an integer >= 1"
    else:
        assert _load(tmp_path, text).probe_every == ok


@pytest.mark.parametrize("table, message", [
    ("[base]\nalhpa = 1\n", f"[base]: unknown parameter 'alhpa' for LearnConfig (known: {LEARN_FIELDS})"),
    ("[base]\nseed = 1\n", f"[base]: 'seed' {SET_BY_SWEEP}"),
    ('[base]\n"alpha.x" = 1\n', "[base]: 'alpha.x': alpha is not a table, so it has no key 'x'"),
    ("[grid]\nalpha = 0.1\n", "[grid] alpha = 0.1: must be a list of values"),
    ("[grid]\nalpha = []\n", "[grid] alpha = []: must name at least one value"),
    ("[grid]\nalpha = [0.1, 0.2, 0.1]\n",
     "[grid] alpha lists 0.1 twice: each value must be a different setting (replicates come from seeds)"),
    ('[grid]\nalgorithm = [["sarsa"], ["sarsa"]]\n',
     '[grid] algorithm lists ["sarsa"] twice: each value must be a different setting (replicates come from seeds)'),
    ("[grid]\nseed = [1, 2]\n", f"[grid]: 'seed' {SET_BY_SWEEP}"),
    ('[grid]\n"seed.x" = [1]\n', f"[grid]: 'seed.x' {SET_BY_SWEEP}"),
    ("[grid.alpha]\nx = [1]\n", "[grid]: 'alpha.x': alpha is not a table, so it has no key 'x'"),
    ("[grid]\nalhpa = [1]\n", f"[grid]: unknown parameter 'alhpa' for LearnConfig (known: {LEARN_FIELDS})"),
])
def test_base_and_grid_are_checked_by_name(tmp_path, table, message):
    assert _refused(tmp_path, 'experiment = "learn"\n' + table) == message


def test_base_grid_and_random_must_be_tables(tmp_path):
    assert _refused(tmp_path, 'experiment = "learn"\nbase = 3\n') == "[base] must be a table of LearnConfig options"
    assert _refused(tmp_path, 'experiment = "identify"\nbase = [1]\n') == \
        "[base] must be a table of IdentifyConfig options"
    # these were an AttributeError, a TypeError and a ValueError whose messages named no key
    assert _refused(tmp_path, 'experiment = "learn"\ngrid = 3\n') == "[grid] must be a table of LearnConfig options"
    assert _refused(tmp_path, 'experiment = "learn"\nrandom = 3\n') == "[random] must be a table of LearnConfig options"
    assert _refused(tmp_path, 'experiment = "learn"\nrandom = ["ab"]\n') == \
        "[random] must be a table of LearnConfig options"
    assert _refused(tmp_path, 'experiment = "learn"\nbase = 1\ngrid = 3\n') == \
        "[base] must be a table of LearnConfig options"


def test_dotted_names_reach_into_tables(tmp_path):
    s = _load(tmp_path, 'experiment = "learn"\n[base]\n"env_kwargs.slip" = 0.1\n'
                        '[grid.env_kwargs]\nlayout = ["grid3x3", "old_town"]\n'
                        '[random.env_kwargs]\nslip = { low = 0.0, high = 0.3 }\n[random]\ncount = 2\n')
    assert s.base == {"env_kwargs.slip": 0.1}
    assert s.grid == {"env_kwargs.layout": ["grid3x3", "old_town"]}
    assert s.random == {"env_kwargs.slip": {"low": 0.0, "high": 0.3}}


RANGE = "must be a list of choices or { low = …, high = … } (optional log = true, int = true)"


@pytest.mark.parametrize("table, message", [
    ("alpha = { low = 0.1, high = 0.2 }\n", "[random] count = 0: must be an integer >= 1"),
    ("count = 0\nalpha = { low = 0.1, high = 0.2 }\n", "[random] count = 0: must be an integer >= 1"),
    ("count = -3\nalpha = { low = 0.1, high = 0.2 }\n", "[random] count = -3: must be an integer >= 1"),
    ("count = true\nalpha = { low = 0.1, high = 0.2 }\n", "[random] count = True: must be an integer >= 1"),
    ("count = 2.0\nalpha = { low = 0.1, high = 0.2 }\n", "[random] count = 2.0: must be an integer >= 1"),
    ("count = 1\nalhpa = [1]\n", f"[random]: unknown parameter 'alhpa' for LearnConfig (known: {LEARN_FIELDS})"),
    ("count = 1\nseed = [1]\n", f"[random]: 'seed' {SET_BY_SWEEP}"),
    ("count = 1\nalpha = []\n", "[random] alpha = []: must name at least one choice"),
    ("count = 1\nalpha = [0.1, 0.2, 0.1]\n", "[random] alpha lists the choice 0.1 twice"),
    ('count = 1\nalgorithm = ["sarsa", "sarsa"]\n', '[random] algorithm lists the choice "sarsa" twice'),
    ("count = 1\nalpha = 0.5\n", "[random] alpha = 0.5: " + RANGE),
    ("count = 1\nalpha = { low = 0.1 }\n", "[random] alpha = {'low': 0.1}: " + RANGE),
    ("count = 1\nalpha = { high = 0.1 }\n", "[random] alpha = {'high': 0.1}: " + RANGE),
    ("count = 1\nalpha = { low = 0.1, high = 0.2, step = 0.1 }\n",
     "[random] alpha = {'low': 0.1, 'high': 0.2, 'step': 0.1}: " + RANGE),
    ("count = 1\nalpha = { low = 0.2, high = 0.2 }\n",
     "[random] alpha: needs finite low < high (and low > 0 with log), got low = 0.2, high = 0.2"),
    ("count = 1\nalpha = { low = 0.3, high = 0.2 }\n",
     "[random] alpha: needs finite low < high (and low > 0 with log), got low = 0.3, high = 0.2"),
    ("count = 1\nalpha = { low = 0.1, high = inf }\n",
     "[random] alpha: needs finite low < high (and low > 0 with log), got low = 0.1, high = inf"),
    ("count = 1\nalpha = { low = -inf, high = 0.1 }\n",
     "[random] alpha: needs finite low < high (and low > 0 with log), got low = -inf, high = 0.1"),
    ("count = 1\nalpha = { low = nan, high = 0.1 }\n",
     "[random] alpha: needs finite low < high (and low > 0 with log), got low = nan, high = 0.1"),
    ('count = 1\nalpha = { low = "0.1", high = 0.2 }\n',
     "[random] alpha: needs finite low < high (and low > 0 with log), got low = '0.1', high = 0.2"),
    ("count = 1\nalpha = { low = 0.1, high = true }\n",
     "[random] alpha: needs finite low < high (and low > 0 with log), got low = 0.1, high = True"),
    ("count = 1\nalpha = { low = 0, high = 1, log = true }\n",
     "[random] alpha: needs finite low < high (and low > 0 with log), got low = 0, high = 1"),
    ("count = 1\nalpha = { low = -0.5, high = 1.0, log = true }\n",
     "[random] alpha: needs finite low < high (and low > 0 with log), got low = -0.5, high = 1.0"),
])
def test_random_draws_are_checked(tmp_path, table, message):
    assert _refused(tmp_path, 'experiment = "learn"\n[random]\n' + table) == message


def test_every_draw_is_checked_those_after_a_list_of_choices_too(tmp_path):
    assert _refused(tmp_path, 'experiment = "learn"\n[random]\ncount = 1\nalpha = [0.1]\ngamma = { low = 1, high = 0 }\n') \
        == "[random] gamma: needs finite low < high (and low > 0 with log), got low = 1, high = 0"
    assert _refused(tmp_path, 'experiment = "learn"\n[random]\ncount = 1\nalpha = [0.1]\nalhpa = [0.2]\n').startswith(
        "[random]: unknown parameter 'alhpa' for LearnConfig")


def test_a_name_both_swept_and_drawn_is_refused(tmp_path):
    assert _refused(tmp_path, 'experiment = "learn"\n[grid]\nalpha = [0.1]\n[random]\ncount = 1\nalpha = [0.2]\n') \
        == "'alpha' is both in [grid] and in [random]"


def test_ranges_that_are_accepted(tmp_path):
    base = 'experiment = "learn"\n[random]\ncount = 1\n'
    assert _load(tmp_path, base + "gamma = { low = 0, high = 1, log = false }\n").random == \
        {"gamma": {"low": 0, "high": 1, "log": False}}
    assert _load(tmp_path, base + "q_init = { low = -1.5, high = -1.0 }\n").random == \
        {"q_init": {"low": -1.5, "high": -1.0}}
    assert _load(tmp_path, base + "episodes = { low = 1, high = 2, int = true }\n").count == 1
    assert _load(tmp_path, base + "alpha = [0.5]\n").random == {"alpha": [0.5]}
    assert _load(tmp_path, base + "alpha = { low = 1e-3, high = 1.0, log = true }\n").count == 1


def test_a_count_without_anything_to_draw_draws_nothing(tmp_path):
    for count in (0, 3):
        s = _load(tmp_path, f'experiment = "learn"\n[random]\ncount = {count}\n')
        assert (s.count, s.random) == (count, {}) and sp._draws(s) == [{}]
    # but it is an integer all the same (it was read as int(count): "x" raised a bare ValueError, 2.5 was 2),
    # and at least 0, as the message says (with something to draw, at least 1)
    for count, shown in (('"x"', "'x'"), ("2.5", "2.5"), ("true", "True"), ("false", "False"), ("-1", "-1")):
        assert _refused(tmp_path, f'experiment = "learn"\n[random]\ncount = {count}\n') == \
            f"[random] count = {shown}: must be an integer >= 0"


def test_draws_that_repeat_a_setting_are_refused_naming_the_first_repeat(tmp_path):
    assert _refused(tmp_path, 'experiment = "learn"\n[random]\ncount = 2\nalpha = [0.25]\n') == \
        '[random] draws the same setting {"alpha": 0.25} twice in 2 draws (too few choices or integers for the ' \
        "count): lower count, or widen the ranges"
    # seed 0 draws the choices a, b, b (the repeat is not the first draw), seed 5 three distinct ones
    text = 'experiment = "learn"\nseed = {}\n[random]\ncount = 3\nalgorithm = ["a", "b", "c"]\n'
    assert [d["algorithm"] for d in sp._draws(_spec({"algorithm": ["a", "b", "c"]}, 3))] == ["a", "b", "b"]
    assert _refused(tmp_path, text.format(0)) == \
        '[random] draws the same setting {"algorithm": "b"} twice in 3 draws (too few choices or integers for the ' \
        "count): lower count, or widen the ranges"
    assert [d["algorithm"] for d in sp._draws(_load(tmp_path, text.format(5)))] == ["a", "b", "c"]
    # as many distinct integers as there are: seed 4 draws 2, 1 (seed 1 draws 1 twice)
    ints = 'experiment = "learn"\nseed = {}\n[random]\ncount = 2\nepisodes = {{ low = 1, high = 2, int = true }}\n'
    assert sp._draws(_load(tmp_path, ints.format(4))) == [{"episodes": 2}, {"episodes": 1}]
    assert "draws the same setting {\"episodes\": 1} twice in 2 draws" in _refused(tmp_path, ints.format(1))


@pytest.mark.parametrize("values, repeated", [
    ([1, 2, 3], None), ([1, 2, 1], 1), ([0.5, 0.5], 0.5), ([1, 1.0], 1.0), ([1.0, 1], 1), ([2.0, 3, 2], 2),
    ([1.5, 1], None), ([1, 1.5], None), ([True, 1], None), ([1, True], None), ([True, 1.0], None),
    ([1.0, True], None), ([True, True], True), (["a", "b", "a"], "a"), ([[1], [1]], [1]),
    ([{"a": 1, "b": 2}, {"b": 2, "a": 1}], {"b": 2, "a": 1}), ([], None), ([None, None], None),
])
def test_repeated_values_compare_as_canonical_json(values, repeated):
    got = sp._repeated(values)
    assert got == repeated and type(got) is type(repeated)


def test_draws_by_hand_from_the_master_seed():
    r = {"gamma": {"low": 0.5, "high": 0.9}, "epsilon": {"low": 0.01, "high": 1.0, "log": True},
         "episodes": {"low": 3, "high": 5, "int": True}, "algorithm": [["q-learning"], ["sarsa"]]}
    got = sp._draws(_spec(r, 3, seed=4))
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([4, 0x5EED])))
    want = []
    for _ in range(3):  # the names in sorted order: algorithm, episodes, epsilon, gamma
        a = [["q-learning"], ["sarsa"]][int(rng.integers(2))]
        n = int(rng.integers(3, 6))
        e = math.exp(rng.uniform(math.log(0.01), math.log(1.0)))
        g = rng.uniform(0.5, 0.9)
        want.append({"algorithm": a, "episodes": n, "epsilon": e, "gamma": g})
    assert got == want
    assert got == [{"algorithm": ["sarsa"], "episodes": 3, "epsilon": 0.7227928326602688, "gamma": 0.5496322071135329},
                   {"algorithm": ["sarsa"], "episodes": 4, "epsilon": 0.031786321593664485, "gamma": 0.7197580214468259},
                   {"algorithm": ["sarsa"], "episodes": 4, "epsilon": 0.030666830176382665, "gamma": 0.5321688065150944}]
    for d in got:
        assert type(d["episodes"]) is int and type(d["epsilon"]) is float and type(d["gamma"]) is float
    # the order the names were given in does not matter, nor does the grid
    assert sp._draws(_spec(dict(reversed(list(r.items()))), 3, seed=4, grid={"alpha": [0.1, 0.2]})) == got
    assert sp._draws(_spec(r, 3, seed=5)) != got


def test_draws_cover_their_ranges():
    got = sp._draws(_spec({"c": ["x", "y", "z"], "i": {"low": 0, "high": 2, "int": True},
                           "f": {"low": 1.0, "high": 2.0}, "l": {"low": 1.0, "high": 100.0, "log": True},
                           "fi": {"low": 0.0, "high": 1.5, "int": True}}, 400, seed=2))
    assert len(got) == 400
    assert {d["c"] for d in got} == {"x", "y", "z"}
    assert {d["i"] for d in got} == {0, 1, 2}
    assert {d["fi"] for d in got} == {0, 1}  # an int range of floats: int(low) to int(high)
    f = np.array([d["f"] for d in got])
    assert f.min() >= 1.0 and f.max() < 2.0 and f.min() < 1.01 and f.max() > 1.99
    lg = np.log10([d["l"] for d in got])  # log-uniform: uniform in its exponent over [0, 2)
    assert lg.min() >= 0.0 and lg.max() < 2.0 and abs(np.median(lg) - 1.0) < 0.15
    assert np.mean(lg < 1.0) == pytest.approx(0.5, abs=0.08)


# -- grid.py -------------------------------------------------------------------------------------

def _seed_by_hand(master: int, key: str) -> int:
    """SeedSequence(master, spawn_key = the first four little-endian 32-bit words of SHA-256(key))."""
    digest = hashlib.sha256(key.encode()).digest()
    words = tuple(int.from_bytes(digest[4 * i:4 * i + 4], "little") for i in range(4))
    return int(np.random.SeedSequence(master, spawn_key=words).generate_state(1)[0])


def test_cell_seed_by_hand():
    for master, key, want in [(7, '{"replicate": 0}', 1582963164), (7, '{"replicate": 3}', 2848517746),
                              (0, "abc", 2113781065), (8, '{"replicate": 0}', 1762872943)]:
        got = grid.cell_seed(master, key)
        assert got == want == _seed_by_hand(master, key) and type(got) is int


def test_cells_in_order_with_their_keys_ids_and_seeds():
    s = sp.Spec("learn", {}, {"b": [1, 2], "a": ["x"]}, {}, 0, [3, 0], 7, 10, "x.toml")
    cs = grid.cells(s)
    assert [(c.params, c.replicate) for c in cs] == [({"a": "x", "b": 1}, 3), ({"a": "x", "b": 1}, 0),
                                                     ({"a": "x", "b": 2}, 3), ({"a": "x", "b": 2}, 0)]
    assert all(list(c.params) == ["a", "b"] for c in cs)
    c = cs[0]
    assert c.key == '{"params": {"a": "x", "b": 1}, "replicate": 3}'
    assert c.id == hashlib.sha256(c.key.encode()).hexdigest()[:16] and len(c.id) == 16
    assert [c.seed for c in cs] == [2848517746, 1582963164, 2848517746, 1582963164]


def test_cells_of_draws_take_each_draw_at_every_grid_point():
    r = {"gamma": {"low": 0.5, "high": 0.9}}
    s = sp.Spec("learn", {}, {"alpha": [0.1, 0.2]}, r, 2, [0, 1], 4, 10, "x.toml")
    draws = sp._draws(s)
    cs = grid.cells(s)
    want = [({"alpha": a, **d}, rep) for a in (0.1, 0.2) for d in draws for rep in (0, 1)]
    assert [(c.params, c.replicate) for c in cs] == want
    assert list(cs[0].params) == ["alpha", "gamma"]
    # the key's names sorted whatever their order in params: a grid's names first, then the draws'
    s = sp.Spec("learn", {}, {"gamma": [0.9]}, {"alpha": [0.1]}, 1, [0], 4, 10, "x.toml")
    (c,) = grid.cells(s)
    assert list(c.params) == ["gamma", "alpha"] and c.key == '{"params": {"alpha": 0.1, "gamma": 0.9}, "replicate": 0}'
    assert len({c.id for c in cs}) == 8
    # no grid: one point, the draws alone; no grid and no draws: one cell per seed with no parameters
    assert [c.params for c in grid.cells(sp.Spec("learn", {}, {}, r, 2, [5], 4, 10, "x"))] == draws
    only = grid.cells(sp.Spec("learn", {}, {}, {}, 0, [0, 1], 4, 10, "x"))
    assert [(c.params, c.key) for c in only] == [({}, '{"params": {}, "replicate": 0}'),
                                                  ({}, '{"params": {}, "replicate": 1}')]


def test_cell_config_lays_the_parameters_over_a_copy_of_base():
    base = {"episodes": 5, "env_kwargs": {"layout": "grid3x3", "slip": 0.2}}
    s = sp.Spec("learn", base, {}, {}, 0, [0], 0, 10, "x")
    cell = grid.Cell({"env_kwargs.slip": 0.0, "alpha": 0.3, "episodes": 9, "q_init.x.y": 1}, 0, "k", "i", 123)
    cfg = grid.cell_config(s, cell)
    assert cfg == {"episodes": 9, "env_kwargs": {"layout": "grid3x3", "slip": 0.0}, "alpha": 0.3,
                   "q_init": {"x.y": 1}, "seed": 123}
    assert base == {"episodes": 5, "env_kwargs": {"layout": "grid3x3", "slip": 0.2}}  # untouched
    cfg["env_kwargs"]["layout"] = "old_town"
    assert base["env_kwargs"]["layout"] == "grid3x3"
    assert grid.cell_config(s, grid.Cell({}, 0, "k", "i", 5)) == {**base, "seed": 5}


def test_cell_config_leaves_the_spec_and_the_cell_as_they_were(tmp_path):
    # a whole table swept with one of its keys: each config its own table (every cell ran slip 0.2, the last one
    # laid over the spec's own table, which sweep.json and the rows then showed)
    s = _load(tmp_path, 'experiment = "learn"\n[grid]\nenv_kwargs = [{ layout = "grid3x3" }]\n'
                        '"env_kwargs.slip" = [0.1, 0.2]\n')
    cs = grid.cells(s)
    cfgs = [grid.cell_config(s, c) for c in cs]
    assert [c["env_kwargs"] for c in cfgs] == [{"layout": "grid3x3", "slip": 0.1}, {"layout": "grid3x3", "slip": 0.2}]
    assert s.grid == {"env_kwargs": [{"layout": "grid3x3"}], "env_kwargs.slip": [0.1, 0.2]}
    assert [c.params for c in cs] == [{"env_kwargs": {"layout": "grid3x3"}, "env_kwargs.slip": 0.1},
                                      {"env_kwargs": {"layout": "grid3x3"}, "env_kwargs.slip": 0.2}]
    r = _load(tmp_path, 'experiment = "learn"\n[random]\ncount = 2\nenv_kwargs = [{ layout = "old_town" }]\n'
                        '"env_kwargs.slip" = { low = 0.0, high = 0.3 }\n')
    slips = [d["env_kwargs.slip"] for d in sp._draws(r)]
    assert [grid.cell_config(r, c)["env_kwargs"] for c in grid.cells(r)] == \
        [{"layout": "old_town", "slip": slips[0]}, {"layout": "old_town", "slip": slips[1]}]
    assert r.random == {"env_kwargs": [{"layout": "old_town"}], "env_kwargs.slip": {"low": 0.0, "high": 0.3}}


class _Worlds:
    """learn.check_world stood in for: the worlds it was asked to make, and one it cannot."""

    def __init__(self, bad=None):
        self.made, self.bad = [], bad

    def __call__(self, cfg):
        self.made.append((cfg.env, cfg.env_kwargs, cfg.discretizer, cfg.algorithm))
        if self.bad is not None and cfg.env_kwargs.get("layout") == self.bad:
            raise ConfigError(f"layout {self.bad!r} is not there")


LEARN = {"env": "testbed/Maze-v0", "episodes": 5, "env_kwargs": {"layout": "grid3x3"}}


@pytest.mark.parametrize("name, values", [
    ("alpha", [0.1, 0.5]), ("env_kwargs.layout", ["grid3x3", "old_town"]), ("env", ["testbed/Maze-v0", "testbed/Cart-v0"]),
    ("discretizer", ["auto", "maze_cells"]), ("algorithm", [["q-learning"], ["sarsa"]]),
])
def test_check_cells_makes_each_distinct_world_once(monkeypatch, name, values):
    from testbed import learn
    worlds = _Worlds()
    monkeypatch.setattr(learn, "check_world", worlds)
    base = {"episodes": 5} if name == "env" else LEARN
    s = sp.Spec("learn", base, {name: values}, {}, 0, [0, 1, 2], 0, 10, "x.toml")
    assert grid.check_cells(s, grid.cells(s)) is None
    assert len(worlds.made) == (1 if name == "alpha" else 2)


def test_check_cells_makes_a_world_once_whatever_the_order_of_its_keys(monkeypatch):
    from testbed import learn
    worlds = _Worlds()
    monkeypatch.setattr(learn, "check_world", worlds)
    # two tables, each with slip then laid over with 0.0: the same world, its keys in two orders
    s = sp.Spec("learn", {"episodes": 5}, {"env_kwargs": [{"layout": "grid3x3", "slip": 0.1},
                                                          {"slip": 0.2, "layout": "grid3x3"}],
                                           "env_kwargs.slip": [0.0]}, {}, 0, [0], 0, 10, "x.toml")
    cfgs = [grid.cell_config(s, c)["env_kwargs"] for c in grid.cells(s)]
    assert [list(c) for c in cfgs] == [["layout", "slip"], ["slip", "layout"]] and cfgs[0] == cfgs[1]
    grid.check_cells(s, grid.cells(s))
    assert worlds.made == [("testbed/Maze-v0", {"layout": "grid3x3", "slip": 0.0}, "auto", ["q-learning"])]


def test_check_cells_builds_each_distinct_config_once(monkeypatch):
    from testbed import learn
    monkeypatch.setattr(learn, "check_world", _Worlds())
    built = []
    real = grid.from_dict
    monkeypatch.setattr(grid, "from_dict", lambda cls, data, where: built.append(where) or real(cls, data, where))
    s = sp.Spec("learn", LEARN, {"alpha": [0.1, 0.5]}, {}, 0, [0, 1, 2], 0, 10, "x.toml")
    grid.check_cells(s, grid.cells(s))
    assert built == ["x.toml: cell {'alpha': 0.1}", "x.toml: cell {'alpha': 0.5}"]


def test_check_cells_names_the_first_bad_cell(monkeypatch):
    from testbed import learn
    worlds = _Worlds(bad="nosuch")
    monkeypatch.setattr(learn, "check_world", worlds)
    s = sp.Spec("learn", LEARN, {"env_kwargs.layout": ["grid3x3", "nosuch"]}, {}, 0, [0, 1], 0, 10, "x.toml")
    with pytest.raises(ConfigError) as exc:
        grid.check_cells(s, grid.cells(s))
    assert str(exc.value) == "x.toml: cell {'env_kwargs.layout': 'nosuch'}: layout 'nosuch' is not there"
    assert exc.value.__cause__ is None and exc.value.__suppress_context__
    assert len(worlds.made) == 2
    # the config itself is checked in every distinct cell, those after a repeated one too
    s = sp.Spec("learn", LEARN, {"alpha": [0.1, 1.5]}, {}, 0, [0, 1], 0, 10, "x.toml")
    with pytest.raises(ConfigError, match=r"^x\.toml: cell \{'alpha': 1\.5\}: --alpha = 1\.5: tabular agents need"):
        grid.check_cells(s, grid.cells(s))
    # only the cells given are checked
    assert grid.check_cells(s, grid.cells(s)[:2]) is None


def test_check_cells_makes_no_world_for_other_experiments(monkeypatch):
    from testbed import learn
    worlds = _Worlds()
    monkeypatch.setattr(learn, "check_world", worlds)
    s = sp.Spec("identify", {"samples": 60}, {"steps": [30, 40]}, {}, 0, [0], 0, 10, "x.toml")
    grid.check_cells(s, grid.cells(s))
    assert worlds.made == []
    bad = sp.Spec("identify", {}, {"steps": [30, -1]}, {}, 0, [0], 0, 10, "y.toml")
    with pytest.raises(ConfigError, match=r"^y\.toml: cell \{'steps': -1\}: "):
        grid.check_cells(bad, grid.cells(bad))


# -- aggregate.py --------------------------------------------------------------------------------

def _nan_free(x):
    """``x`` with every NaN as the string "nan" (NaN is not equal to itself)."""
    if isinstance(x, dict):
        return {k: _nan_free(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan_free(v) for v in x]
    return "nan" if isinstance(x, float) and math.isnan(x) else x


def test_metric_columns_are_the_experiments_own():
    assert agg.metric_columns("learn") == [("success_rate", True), ("episodes_to_success", False),
                                           ("eval_return", True), ("final_return", True), ("mean_return", True),
                                           ("train_steps", False)]
    assert agg.metric_columns("estimate") == [("rmse", False), ("vel_rmse", False), ("nees", None), ("nis", None),
                                              ("loglik", True)]


def test_ci_by_hand():
    assert agg._ci(np.array([1.0, 2.0, 3.0, np.nan, np.inf])) == pytest.approx(1.96 / math.sqrt(3), rel=1e-15)
    assert agg._ci(np.array([1.0, 3.0])) == pytest.approx(1.96, rel=1e-15)
    assert agg._ci(np.array([2.0, 2.0])) == 0.0
    for v in ([5.0], [5.0, np.nan], [], [np.nan, np.nan]):
        assert math.isnan(agg._ci(np.array(v, dtype=float)))
    assert type(agg._ci(np.array([1.0, 3.0]))) is float


def test_one_seed_and_all_nan_metrics_give_nan_without_warnings():
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(agg._ci(np.array([5.0])))
        (g,) = agg.groups([{"cell": "a", "status": "ok", "x": 1.0, "z": math.nan}], [])
        assert _nan_free(g) == {"params": {}, "cells": 1, "failed": 0, "x": 1.0, "x_ci": "nan", "z": "nan",
                                "z_ci": "nan", "_curves": []}
        assert math.isnan(agg._metric_value({"rmse_ci": 1.0, "cells": 1}, "rmse"))
        assert [g["params"]["i"] for g in agg.rank("learn", [_g(0), _g(1, success_rate=1.0)])] == [1, 0]


def test_groups_by_hand():
    rows = [
        {"cell": "a", "replicate": 0, "seed": 11, "status": "ok", "wall_time": 1.5, "_curve": [1.0, 2.0],
         "alpha": 0.1, "x": 1.0, "y": 2, "label": "s", "v": 4.0},
        {"cell": "b", "replicate": 1, "seed": 12, "status": "ok", "wall_time": 2.5, "_curve": [3.0, 4.0],
         "alpha": 0.1, "x": 3.0, "y": math.nan},
        {"cell": "c", "replicate": 2, "seed": 13, "status": "failed", "error": "RuntimeError: no", "wall_time": 0.1,
         "alpha": 0.1, "x": 100.0, "w": 7.0},
        {"cell": "d", "replicate": 0, "seed": 11, "status": "ok", "wall_time": 1.0, "_curve": None, "alpha": 0.5,
         "x": 5.0, "z": math.nan},
        {"cell": "e", "replicate": 1, "seed": 12, "status": "ok", "wall_time": 1.0, "_curve": [], "x": 6.0},
    ]
    gs = agg.groups(rows, ["alpha"])
    assert _nan_free(gs) == [
        {"params": {"alpha": 0.1}, "cells": 3, "failed": 1, "v": 4.0, "v_ci": "nan", "x": 2.0,
         "x_ci": pytest.approx(1.96, rel=1e-15), "y": 2.0, "y_ci": "nan", "_curves": [[1.0, 2.0], [3.0, 4.0]]},
        {"params": {"alpha": 0.5}, "cells": 1, "failed": 0, "x": 5.0, "x_ci": "nan", "z": "nan", "z_ci": "nan",
         "_curves": []},
        {"params": {"alpha": None}, "cells": 1, "failed": 0, "x": 6.0, "x_ci": "nan", "_curves": []},
    ]
    assert list(gs[0]) == ["params", "cells", "failed", "v", "v_ci", "x", "x_ci", "y", "y_ci", "_curves"]
    # two parameters: a group per pair, in the order first met; a group whose cells all failed has no metrics
    rows = [{"cell": str(i), "status": s, "a": a, "b": b, "m": float(i)} for i, (s, a, b) in
            enumerate([("ok", 1, "u"), ("ok", 1, "v"), ("failed", 2, "u"), ("ok", 1, "u")])]
    gs = agg.groups(rows, ["a", "b"])
    assert [(g["params"], g["cells"], g["failed"]) for g in gs] == [({"a": 1, "b": "u"}, 2, 0), ({"a": 1, "b": "v"}, 1, 0),
                                                                    ({"a": 2, "b": "u"}, 1, 1)]
    assert list(gs[0]["params"]) == ["a", "b"] and gs[0]["m"] == 1.5 and "m" not in gs[2]
    assert agg.groups([], ["a"]) == []


def test_columns_in_the_experiments_order_then_the_others():
    gs = [{"params": {}, "cells": 1, "failed": 0, "_curves": [], "zeta": 1.0, "zeta_ci": 0.1, "eval_return": 2.0,
           "eval_return_ci": 0.0, "xsuccess_rate": 3.0, "success_rate": 1.0, "success_rate_ci": math.nan},
          {"params": {}, "cells": 1, "failed": 1, "_curves": []},
          {"params": {}, "cells": 1, "failed": 0, "_curves": [], "a.episodes_to_success": 4.0, "b.success_rate": 0.5}]
    assert agg._columns("learn", gs) == [("success_rate", True), ("b.success_rate", True),
                                         ("a.episodes_to_success", False), ("eval_return", True),
                                         ("zeta", None), ("xsuccess_rate", None)]
    assert agg._columns("estimate", [{"params": {}, "cells": 1, "failed": 0, "_curves": [], "KF.nees": 1.0,
                                      "KF.rmse": 2.0}]) == [("KF.rmse", False), ("KF.nees", None)]


def test_metric_value_is_the_mean_of_its_labelled_columns():
    g = {"params": {"rmse": 9.0}, "KF.rmse": 1.0, "PF.rmse": 3.0, "PF.rmse_ci": 100.0, "xrmse": 50.0,
         "UKF.rmse": math.nan, "rmse_ci": 7.0, "cells": 2}
    assert agg._metric_value(g, "rmse") == 2.0 and type(agg._metric_value(g, "rmse")) is float
    assert agg._metric_value({"rmse": 4, "a.rmse": "n/a"}, "rmse") == 4.0
    assert agg._metric_value({"rmse": 4.0, "a.rmse": 6.0}, "rmse") == 5.0
    assert math.isnan(agg._metric_value({"KF.rmse": math.nan}, "rmse"))
    assert math.isnan(agg._metric_value({"xrmse": 1.0}, "rmse"))


def _g(i, **m):
    return {"params": {"i": i}, "cells": 1, "failed": 0, "_curves": [], **m}


def test_rank_by_each_metric_in_turn_nan_last():
    # success_rate larger is better, then episodes_to_success smaller, then eval_return larger
    gs = [_g(0, success_rate=1.0, episodes_to_success=20.0, eval_return=1.0),
          _g(1, success_rate=1.0, episodes_to_success=math.nan, eval_return=9.0),
          _g(2, success_rate=1.0, episodes_to_success=20.0, eval_return=3.0),
          _g(3, success_rate=math.nan, episodes_to_success=1.0, eval_return=9.0),
          _g(4, success_rate=0.5, episodes_to_success=10.0, eval_return=9.0),
          _g(5, success_rate=1.0, episodes_to_success=10.0, eval_return=0.0),
          _g(6, success_rate=-1.0, episodes_to_success=10.0, eval_return=0.0),
          _g(7, success_rate=math.nan, episodes_to_success=0.5, eval_return=0.0)]
    # two groups without the first metric: ordered by the next among themselves
    assert [g["params"]["i"] for g in agg.rank("learn", gs)] == [5, 2, 0, 1, 4, 6, 7, 3]
    # the labelled columns' mean; the unranked nees and nis do not order; equal groups keep their order
    est = [_g(0, **{"KF.rmse": 1.0, "PF.rmse": 3.0, "KF.nees": 0.0}), _g(1, **{"KF.rmse": 1.0, "PF.rmse": 2.0}),
           _g(2, **{"KF.rmse": 1.0, "PF.rmse": 2.0, "KF.nees": -5.0, "KF.nis": -5.0}),
           _g(3, **{"KF.rmse": 1.0, "PF.rmse": 2.0, "KF.loglik": 3.0})]
    assert [g["params"]["i"] for g in agg.rank("estimate", est)] == [3, 1, 2, 0]
    # negative values: larger is better is -v, not 1 / v or |v|
    assert [g["params"]["i"] for g in agg.rank("estimate", [_g(0, loglik=-3.0), _g(1, loglik=-1.0),
                                                           _g(2, loglik=2.0)])] == [2, 1, 0]


def test_markdown_by_hand():
    gs = [_g(0, success_rate=1.0, success_rate_ci=math.nan, eval_return=12.3456, eval_return_ci=0.01234),
          {**_g(1, success_rate=0.5, success_rate_ci=0.125, eval_return=math.nan, eval_return_ci=math.nan),
           "cells": 3, "failed": 2},
          _g(2)]
    assert agg.markdown("learn", gs, ["i"]) == (
        "| i | cells | success_rate | eval_return |\n"
        "|---|---:|---:|---:|\n"
        "| 0 | 1 | 1 | 12.35 ± 0.012 |\n"
        "| 1 | 3 (2 failed) | 0.5 ± 0.12 | — |\n"
        "| 2 | 1 | — | — |")
    assert agg.markdown("learn", gs, ["i"], width=1) == (
        "| i | cells | success_rate |\n|---|---:|---:|\n| 0 | 1 | 1 |\n| 1 | 3 (2 failed) | 0.5 ± 0.12 |\n| 2 | 1 | — |")
    assert agg.markdown("learn", [], ["i"]) == "(no cells)"
    two = [{"params": {"a": 1, "b": "x"}, "cells": 2, "failed": 0, "_curves": [], "m": 0.000123456}]
    assert agg.markdown("learn", two, ["a", "b"]) == "| a | b | cells | m |\n|---|---|---:|---:|\n| 1 | x | 2 | 0.0001235 |"
    assert agg.markdown("learn", two, []) == "| cells | m |\n|---:|---:|\n| 2 | 0.0001235 |"


def test_markdown_shows_six_metrics_unless_told():
    g = _g(0, **{f"m{k}": float(k) for k in range(8)})
    header = agg.markdown("learn", [g], ["i"]).splitlines()[0]
    assert header == "| i | cells | m0 | m1 | m2 | m3 | m4 | m5 |"
    assert agg.markdown("learn", [g], ["i"], width=8).splitlines()[2] == "| 0 | 1 | 0 | 1 | 2 | 3 | 4 | 5 | 6 | 7 |"


# -- store.py ------------------------------------------------------------------------------------

def test_write_atomic_writes_through_a_synced_temporary_file(tmp_path, monkeypatch):
    import os
    seen = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        tmp = tmp_path / f".f.json.{os.getpid()}.tmp"
        seen.append(("fsync", tmp.read_text(encoding="utf-8"), (tmp_path / "f.json").read_text()))
        real_fsync(fd)

    def replace(a, b):
        seen.append(("replace", Path(a).name, Path(b).name))
        real_replace(a, b)

    (tmp_path / "f.json").write_text("old")
    monkeypatch.setattr(store.os, "fsync", fsync)
    monkeypatch.setattr(store.os, "replace", replace)
    store._write_atomic(tmp_path / "f.json", "new → ü")
    # the whole text on disk and synced before the rename; the old file whole until then
    assert seen == [("fsync", "new → ü", "old"), ("replace", f".f.json.{os.getpid()}.tmp", "f.json")]
    assert (tmp_path / "f.json").read_bytes() == "new → ü".encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.json"]


def test_write_atomic_failures_name_the_folder_and_leave_no_temporary_file(tmp_path):
    import os
    with pytest.raises(store.SweepWriteError) as exc:
        store._write_atomic(tmp_path / "gone" / "r.json", "x")
    assert str(exc.value) == (f"cannot write r.json in {tmp_path / 'gone'}: No such file or directory; the rows "
                              "written before are kept, run the same command again once there is room")
    assert exc.value.__cause__ is None and exc.value.__suppress_context__
    target = tmp_path / "r.json"
    target.mkdir()
    (target / "inside").write_text("x")  # a folder in the way: the rename fails after the write
    with pytest.raises(store.SweepWriteError, match=r"^cannot write r\.json in .*: (Is a directory|Directory not empty)"):
        store._write_atomic(target, "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]
    assert not (tmp_path / f".r.json.{os.getpid()}.tmp").exists()
    assert issubclass(store.SweepWriteError, RuntimeError)


def test_a_row_saved_and_loaded_keeps_its_values(tmp_path):
    (tmp_path / "cells").mkdir()
    row = {"cell": "abc", "status": "ok", "x": math.nan, "y": math.inf, "z": -math.inf, "n": 3, "s": "t",
           "_curve": None, "e": None}
    store.save_row(tmp_path, row)
    text = (tmp_path / "cells" / "abc.json").read_text()
    assert text == ('{"cell": "abc", "status": "ok", "x": null, "y": Infinity, "z": -Infinity, "n": 3, "s": "t", '
                    '"_curve": null, "e": null}')
    got = store.load_rows(tmp_path)
    assert list(got) == ["abc"]
    assert _nan_free(got["abc"]) == {"cell": "abc", "status": "ok", "x": "nan", "y": math.inf, "z": -math.inf,
                                     "n": 3, "s": "t", "_curve": None, "e": "nan"}
    assert [store._jsonable(v) for v in (1.5, 2, "a", None, math.inf)] == [1.5, 2, "a", None, math.inf]
    assert store._jsonable(math.nan) is None


def test_load_rows_keeps_only_the_rows_this_sweep_wrote(tmp_path):
    cells = tmp_path / "cells"
    cells.mkdir()
    for name, body in [("b", {"cell": "b", "status": "failed", "error": "E"}), ("a", {"cell": "a", "status": "ok"}),
                       ("c", {"cell": "other", "status": "ok"}), ("d", {"cell": "d", "status": "running"}),
                       ("e", {"cell": "e"}), ("f", ["f", "ok"])]:
        (cells / f"{name}.json").write_text(json.dumps(body))
    (cells / "g.json").write_text("{not json")
    (cells / "h.json").write_bytes(b'{"cell": "h", "status": "ok", "s": "\xff"}')
    (cells / "i.json").mkdir()
    (cells / "j.txt").write_text(json.dumps({"cell": "j", "status": "ok"}))
    (cells / "k.json").write_text(json.dumps({"cell": "k", "status": "ok"}))  # a row after the others: read too
    got = store.load_rows(tmp_path)
    assert list(got) == ["a", "b", "k"] and got["b"] == {"cell": "b", "status": "failed", "error": "E"}
    assert store.load_rows(tmp_path / "nowhere") == {}


def test_write_table_by_hand(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq
    rows = [{"cell": "a", "n": 1, "x": 1.5, "m": 2, "b": True, "_curve": [1.0], "s": None, "o": 1},
            {"cell": "b", "n": 2, "x": None, "m": 2.5, "b": False, "_curve": None, "s": "t", "p": 4.0}]
    parquet, csv_path = store.write_table(tmp_path, rows)
    assert (parquet, csv_path) == (tmp_path / "results.parquet", tmp_path / "results.csv")
    t = pq.read_table(parquet)
    assert t.column_names == ["cell", "n", "x", "m", "b", "s", "o", "p"]
    assert t.schema.field("n").type == pa.int64() and t.schema.field("x").type == pa.float64()
    assert t.schema.field("m").type == pa.float64() and t.schema.field("o").type == pa.float64()
    assert t.schema.field("b").type == pa.string() and t.schema.field("cell").type == pa.string()
    d = t.to_pydict()
    assert _nan_free(d) == {"cell": ["a", "b"], "n": [1, 2], "x": [1.5, "nan"], "m": [2.0, 2.5], "b": ["True", "False"],
                            "s": [None, "t"], "o": [1.0, "nan"], "p": ["nan", 4.0]}
    assert csv_path.read_bytes() == (b"cell,n,x,m,b,s,o,p\r\na,1,1.5,2,True,,1,\r\nb,2,,2.5,False,t,,4.0\r\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv", "results.parquet"]
    # written again over the old table
    store.write_table(tmp_path, rows[:1])
    assert pq.read_table(parquet).num_rows == 1 and csv_path.read_text().count("\n") == 2


def test_spec_changes_name_each_changed_setting():
    old = {"base": {"episodes": 30, "env_kwargs": {"slip": 0.2}}, "seed": 0, "grid": {"a": [1]}, "count": 0}
    new = {"base": {"episodes": 31, "env_kwargs": {"slip": 0.2, "x": 1}}, "seed": 1, "grid": {"a": [1, 2]},
           "random": {}}
    assert store._spec_changes(old, new) == [
        "base.env_kwargs.x (null → 1)", "base.episodes (30 → 31)", "count (0 → null)", "grid.a ([1] → [1, 2])",
        "random (null → {})", "seed (0 → 1)"]
    assert store._spec_changes(old, old) == []
    assert store._spec_changes({"a": {"b": 1}}, {"a": 2}, "p.") == ['p.a ({"b": 1} → 2)']


def _claim_spec(tmp_path, text='experiment = "learn"\n[base]\nepisodes = 30\n'):
    return _load(tmp_path, text)


def test_claim_makes_a_new_folder_and_writes_its_spec(tmp_path):
    s = _claim_spec(tmp_path)
    out = tmp_path / "a" / "b"
    store.claim(s, out)
    assert sorted(p.name for p in out.iterdir()) == ["cells", "sweep.json"] and (out / "cells").is_dir()
    assert (out / "sweep.json").read_text(encoding="utf-8") == json.dumps(s.canonical(), indent=2, sort_keys=True)
    store.claim(s, out)  # the same spec again: resumed
    empty = tmp_path / "empty"
    empty.mkdir()
    store.claim(s, empty)
    assert (empty / "sweep.json").exists()


def test_claim_refuses_another_spec_naming_what_changed(tmp_path):
    s = _claim_spec(tmp_path)
    out = tmp_path / "out"
    store.claim(s, out)
    other = _claim_spec(tmp_path, 'experiment = "learn"\nseed = 2\n[base]\nepisodes = 31\n')
    with pytest.raises(ConfigError) as exc:
        store.claim(other, out)
    assert str(exc.value) == (f"{out} holds a sweep of another spec: changed base.episodes (30 → 31); seed (0 → 2) "
                              "(use another --out, or the old spec to resume)")
    assert json.loads((out / "sweep.json").read_text()) == s.canonical()


@pytest.mark.parametrize("text, kind", [("{not json", "JSONDecodeError"), (b"\xff\xfe", "UnicodeDecodeError"),
                                        (None, "IsADirectoryError")])
def test_claim_refuses_a_spec_file_it_did_not_write(tmp_path, text, kind):
    out = tmp_path / "out"
    out.mkdir()
    stored = out / "sweep.json"
    if text is None:
        stored.mkdir()
    elif isinstance(text, bytes):
        stored.write_bytes(text)
    else:
        stored.write_text(text)
    with pytest.raises(ConfigError) as exc:
        store.claim(_claim_spec(tmp_path), out)
    assert str(exc.value) == f"{stored}: not the spec this tool wrote ({kind}); move the folder away or give another --out"
    assert exc.value.__cause__ is None and exc.value.__suppress_context__


def test_claim_refuses_a_spec_that_is_not_a_table(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "sweep.json").write_text("[1, 2]")
    with pytest.raises(ConfigError) as exc:
        store.claim(_claim_spec(tmp_path), out)
    assert str(exc.value) == f"{out / 'sweep.json'}: not the spec this tool wrote; move the folder away or give another --out"


def test_claim_refuses_what_is_not_a_sweep_folder(tmp_path):
    s = _claim_spec(tmp_path)
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ConfigError) as exc:
        store.claim(s, f)
    assert str(exc.value) == f"--out {f}: a file, not a folder"
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError) as exc:
        store.claim(s, other)
    assert str(exc.value) == (f"--out {other}: a folder that holds no sweep (no sweep.json) but other files; give "
                              "an empty or new folder")
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]
    with pytest.raises(ConfigError) as exc:
        store.claim(s, f / "sub")
    assert str(exc.value) == f"--out {f / 'sub'}: cannot be made a sweep folder (Not a directory)"
    assert exc.value.__cause__ is None and exc.value.__suppress_context__
    cells_file = tmp_path / "cf"
    cells_file.mkdir()
    store.claim(s, cells_file)
    (cells_file / "cells").rmdir()
    (cells_file / "cells").write_text("x")
    with pytest.raises(ConfigError) as exc:
        store.claim(s, cells_file)
    assert str(exc.value) == f"--out {cells_file}: cannot be made a sweep folder (File exists)"


@pytest.mark.parametrize("name, folder", [("results.parquet", True), ("results.csv", True), ("summary.md", True),
                                          ("summary.rrd", True), ("cells-rrd", False)])
def test_claim_refuses_a_file_or_folder_where_the_sweep_writes(tmp_path, name, folder):
    s = _claim_spec(tmp_path)
    out = tmp_path / "out"
    store.claim(s, out)
    path = out / name
    if folder:
        path.mkdir()
    else:
        path.write_text("x")
    with pytest.raises(ConfigError) as exc:
        store.claim(s, out)
    kind = "a folder" if folder else "a file"
    assert str(exc.value) == f"{path}: {kind} where the sweep writes its {name}; move it away"
    path.rmdir() if folder else path.unlink()
    (path.mkdir() if not folder else path.write_text("x"))
    store.claim(s, out)  # each of the right kind is fine


@pytest.fixture
def ascii_locale():
    """LC_CTYPE set to C, whose encoding is ASCII: a file opened without an encoding cannot hold "→"."""
    import locale
    old = locale.setlocale(locale.LC_CTYPE)
    locale.setlocale(locale.LC_CTYPE, "C")
    try:
        if locale.getencoding().lower().replace("-", "") in ("utf8",):
            pytest.skip("the C locale is UTF-8 here")
        yield
    finally:
        locale.setlocale(locale.LC_CTYPE, old)


def test_the_sweeps_files_are_utf8_whatever_the_locale(tmp_path, ascii_locale):
    s = _claim_spec(tmp_path, 'experiment = "learn"\n[base]\nenv_kwargs = { layout = "S→G" }\n')
    out = tmp_path / "out"
    store.claim(s, out)
    assert json.loads((out / "sweep.json").read_bytes().decode("utf-8")) == s.canonical()
    store.claim(s, out)  # read back
    row = {"cell": "c1", "status": "failed", "error": "ValueError: slip → 1.5", "layout": "S→G"}
    store.save_row(out, row)
    assert json.loads((out / "cells" / "c1.json").read_bytes().decode("utf-8")) == row
    (out / "cells" / "c2.json").write_bytes('{"cell": "c2", "status": "ok", "layout": "S→G"}'.encode())
    assert store.load_rows(out) == {"c1": row, "c2": {"cell": "c2", "status": "ok", "layout": "S→G"}}
    _, csv_path = store.write_table(out, [row])
    assert csv_path.read_bytes().decode("utf-8") == "cell,status,error,layout\r\nc1,failed,ValueError: slip → 1.5,S→G\r\n"
    # the rows and the spec are JSON's ASCII, but the summary's table is not; and a spec file written as
    # UTF-8 by hand (JSON's own encoding) is read as the spec it is
    store._write_atomic(out / "summary.md", "| 0.5 ± 0.1 | — |\n")
    assert (out / "summary.md").read_bytes() == "| 0.5 ± 0.1 | — |\n".encode()
    (out / "sweep.json").write_bytes(json.dumps(s.canonical(), ensure_ascii=False).encode())
    assert "S→G".encode() in (out / "sweep.json").read_bytes()
    store.claim(s, out)
