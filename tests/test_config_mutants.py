"""testbed/config.py by hand: option(), ranges with open and closed ends, choices, lists,
TOML loading and the argparse options, each checked against exact, hand-worked values."""

import argparse
import dataclasses
import io

import pytest

from testbed import config as C
from testbed.config import ConfigError, option


@dataclasses.dataclass
class Cfg:
    count: int = option(3, "how many", low=1, high=10)
    rate: float = option(0.5, "a rate", low=0.0, high=1.0, low_open=True, high_open=True)
    lo_only: float = option(1.0, "at least", low=0.0)
    lo_open: float = option(1.0, "above", low=0.0, low_open=True)
    hi_only: int = option(1, "at most", high=5)
    hi_open: int = option(1, "below", high=5, high_open=True)
    mode: str = option("a", "a mode", choices=("a", "b"))
    names: list = option(["x", "y"], "names", item=str, choices=("x", "y", "z"))
    sizes: list = option([1, 2], "sizes", item=int, low=1)
    weights: list = option([0.5], "weights", item=float)
    seed: int = option(None, "a seed", kind=int, optional=True)
    fast: bool = option(False, "go fast")
    table: dict = option({"k": 1}, "a table")
    hidden: int = option(7, "not on the command line", cli=False)
    renamed: str = option("r", "renamed", flag="other-name")
    pct: str = option("p", "50% of it")
    plain: int = 0  # not an option()


def F(name):
    return {f.name: f for f in dataclasses.fields(Cfg)}[name]


def chk(name, value):
    return C.check_value(F(name), value, name)


def err(name, value):
    with pytest.raises(ConfigError) as e:
        chk(name, value)
    return str(e.value)


# -- option() and defaults --------------------------------------------------------------------------
def test_option_metadata_and_defaults():
    m = F("rate").metadata
    assert dict(m) == {"help": "a rate", "kind": float, "item": None, "choices": None, "low": 0.0, "high": 1.0,
                       "low_open": True, "high_open": True, "optional": False, "cli": True, "flag": None}
    m = F("count").metadata
    assert (m["kind"], m["low_open"], m["high_open"], m["optional"], m["cli"], m["flag"]) == \
        (int, False, False, False, True, None)
    assert F("names").metadata["kind"] is list and F("names").metadata["item"] is str
    assert F("names").metadata["choices"] == ("x", "y", "z")
    assert F("table").metadata["kind"] is dict
    assert F("seed").metadata["kind"] is int and F("seed").metadata["optional"] is True
    assert F("hidden").metadata["cli"] is False and F("renamed").metadata["flag"] == "other-name"
    assert F("fast").metadata["kind"] is bool
    assert [f.name for f in C._fields(Cfg)][-1] == "pct"  # plain has no option metadata
    assert "plain" not in [f.name for f in C._fields(Cfg)]


def test_list_and_dict_defaults_are_fresh_copies():
    a, b = Cfg(), Cfg()
    assert a.names == ["x", "y"] and type(a.names) is list and a.table == {"k": 1} and type(a.table) is dict
    a.names.append("z")
    a.table["j"] = 2
    assert b.names == ["x", "y"] and b.table == {"k": 1} and Cfg().names == ["x", "y"]
    assert C._default(F("names")) == ["x", "y"] and C._default(F("count")) == 3 and C._default(F("seed")) is None
    assert F("count").default == 3 and F("names").default is dataclasses.MISSING


# -- type names and allowed ranges ----------------------------------------------------------------
@pytest.mark.parametrize("field, text", [
    ("count", "an integer"), ("rate", "a number"), ("mode", "a string"), ("fast", "true or false"),
    ("table", "a table"), ("names", "a list of strings"), ("sizes", "a list of integers"),
    ("weights", "a list of numbers"), ("seed", "an integer or none")])
def test_type_names(field, text):
    assert C._type_name(F(field).metadata) == text


@pytest.mark.parametrize("field, text", [
    ("count", "in [1, 10]"), ("rate", "in (0.0, 1.0)"), ("lo_only", ">= 0.0"), ("lo_open", "> 0.0"),
    ("hi_only", "<= 5"), ("hi_open", "< 5"), ("mode", "one of a, b"), ("names", "one of x, y, z"), ("fast", "")])
def test_allowed_texts(field, text):
    assert C._allowed(F(field).metadata) == text


def test_allowed_texts_combined():
    m = dict(F("count").metadata, choices=(1, 2), low_open=True)
    assert C._allowed(m) == "one of 1, 2, in (1, 10]"
    m = dict(F("count").metadata, high_open=True)
    assert C._allowed(m) == "in [1, 10)"


# -- values at and beyond each end ---------------------------------------------------------------------
def test_closed_ends_are_taken_and_beyond_refused():
    assert chk("count", 1) == 1 and chk("count", 10) == 10
    assert err("count", 0) == "count = 0: must be in [1, 10]"
    assert err("count", 11) == "count = 11: must be in [1, 10]"
    assert chk("lo_only", 0.0) == 0.0 and chk("lo_only", 0) == 0.0 and type(chk("lo_only", 0)) is float
    assert err("lo_only", -0.5) == "lo_only = -0.5: must be >= 0.0"
    assert chk("hi_only", 5) == 5
    assert err("hi_only", 6) == "hi_only = 6: must be <= 5"


def test_open_ends_refuse_the_bound_itself():
    assert err("rate", 0.0) == "rate = 0.0: must be in (0.0, 1.0)"
    assert err("rate", 1.0) == "rate = 1.0: must be in (0.0, 1.0)"
    assert err("rate", 0) == "rate = 0.0: must be in (0.0, 1.0)"
    assert chk("rate", 1e-9) == 1e-9 and chk("rate", 1 - 1e-9) == 1 - 1e-9
    assert err("rate", 1.5) == "rate = 1.5: must be in (0.0, 1.0)"
    assert err("lo_open", 0.0) == "lo_open = 0.0: must be > 0.0"
    assert chk("lo_open", 1e-12) == 1e-12
    assert err("hi_open", 5) == "hi_open = 5: must be < 5"
    assert chk("hi_open", 4) == 4
    assert chk("hi_only", -100) == -100 and chk("lo_only", 1e300) == 1e300


def test_types_bools_and_finiteness():
    assert err("count", 2.0) == "count = 2.0: expected an integer"
    assert err("count", True) == "count = True: expected an integer"
    assert err("rate", True) == "rate = True: expected a number"
    assert err("rate", "0.5") == "rate = '0.5': expected a number"
    assert err("fast", 1) == "fast = 1: expected true or false"
    assert chk("fast", True) is True and chk("fast", False) is False
    assert err("mode", 3) == "mode = 3: expected a string"
    assert err("lo_only", float("inf")) == "lo_only = inf: must be finite"
    assert err("rate", float("nan")) == "rate = nan: must be finite"
    assert chk("count", 5) == 5 and type(chk("count", 5)) is int


def test_none_and_optional():
    assert chk("seed", None) is None
    assert chk("seed", 4) == 4
    assert err("count", None) == "count: a value is required (an integer)"
    assert err("seed", "x") == "seed = 'x': expected an integer or none"


def test_choices():
    assert chk("mode", "b") == "b"
    assert err("mode", "c") == "mode = 'c': must be one of a, b"
    assert err("names", ["x", "w"]) == "names = 'w': must be one of x, y, z"


# -- lists ---------------------------------------------------------------------------------------------
def test_comma_separated_lists():
    assert chk("names", " x , ,z,") == ["x", "z"]
    assert chk("names", ["y"]) == ["y"]
    assert chk("sizes", 3) == [3]
    assert chk("weights", 2) == [2.0] and type(chk("weights", 2)[0]) is float
    assert chk("weights", 0.25) == [0.25]
    assert err("sizes", True) == "sizes = True: expected a list of integers"
    assert err("sizes", (1, 2)) == "sizes = (1, 2): expected a list of integers"
    assert err("names", "") == "names: must name at least one value (one of x, y, z)"
    assert err("names", " , ") == "names: must name at least one value (one of x, y, z)"
    assert err("sizes", []) == "sizes: must name at least one value"
    assert err("sizes", [1, 0]) == "sizes = 0: must be >= 1"
    assert err("sizes", [1, 2, 1]) == "sizes = 1,2,1: lists 1 twice"
    assert err("names", ["x", "y", "y"]) == "names = x,y,y: lists y twice"
    assert err("sizes", "1,2") == "sizes = '1': expected a list of integers"


def test_tables():
    assert chk("table", {"a": 1}) == {"a": 1}
    t = {"a": 1}
    assert chk("table", t) is not t
    assert err("table", [1]) == "table = [1]: expected a table"


# -- dicts, TOML ------------------------------------------------------------------------------------------
def test_from_dict_and_to_dict_round_trip():
    cfg = C.from_dict(Cfg, {"count": 4, "lo-only": 2, "names": "z,x", "seed": None})
    assert (cfg.count, cfg.lo_only, cfg.names, cfg.seed) == (4, 2.0, ["z", "x"], None)
    d = C.to_dict(cfg)
    assert d["count"] == 4 and d["plain"] == 0 and list(d) == [f.name for f in dataclasses.fields(Cfg)]
    d.pop("plain")
    assert C.from_dict(Cfg, d) == cfg


def test_unknown_keys_and_bad_values_name_the_source():
    known = ", ".join(sorted(f.name for f in C._fields(Cfg)))
    with pytest.raises(ConfigError) as e:
        C.from_dict(Cfg, {"bogus": 1}, "f.toml")
    assert str(e.value) == f"f.toml: unknown key 'bogus' (known: {known})"
    with pytest.raises(ConfigError) as e:
        C.from_dict(Cfg, {"plain": 1}, "f.toml")
    assert str(e.value).startswith("f.toml: unknown key 'plain'")
    with pytest.raises(ConfigError) as e:
        C.from_dict(Cfg, {"hi-open": 5})
    assert str(e.value) == "config: hi-open = 5: must be < 5"


@dataclasses.dataclass
class Checked:
    a: int = option(1, "a")
    b: int = option(2, "b")

    def check(self):
        if self.a > self.b:
            raise ConfigError(f"a = {self.a} must not exceed b = {self.b}")


def test_check_hook_names_the_source():
    with pytest.raises(ConfigError) as e:
        C.from_dict(Checked, {"a": 3}, "x.toml")
    assert str(e.value) == "x.toml: a = 3 must not exceed b = 2"
    with pytest.raises(ConfigError) as e:
        C._build(Checked, {"a": 3})
    assert str(e.value) == "a = 3 must not exceed b = 2"
    assert C._build(Checked, {"a": 2}) == Checked(2, 2)


def test_toml_round_trip_and_errors(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('count = 10\nrate = 0.25\nnames = ["z"]\nsizes = [3, 4]\nfast = true\n[table]\nq = 2\n',
                 encoding="utf-8")
    cfg = C.from_dict(Cfg, C.load_toml(p), p)
    assert (cfg.count, cfg.rate, cfg.names, cfg.sizes, cfg.fast, cfg.table) == (10, 0.25, ["z"], [3, 4], True,
                                                                                {"q": 2})
    p.write_text("count = 11\n", encoding="utf-8")
    with pytest.raises(ConfigError) as e:
        C.from_dict(Cfg, C.load_toml(p), p)
    assert str(e.value) == f"{p}: count = 11: must be in [1, 10]"
    p.write_text("count = 1\nrate = = 2\n", encoding="utf-8")
    with pytest.raises(ConfigError) as e:
        C.load_toml(p)
    assert str(e.value).startswith(f"{p}: ") and "line 2" in str(e.value)
    missing = tmp_path / "none.toml"
    with pytest.raises(ConfigError) as e:
        C.load_toml(missing)
    assert str(e.value) == f"config file {missing} not found"
    with pytest.raises(ConfigError) as e:
        C.load_toml(tmp_path)
    assert str(e.value).startswith(f"config file {tmp_path}: not a TOML text file (")
    b = tmp_path / "b.toml"
    b.write_bytes(b"a = '\xff\xfe'\n")
    with pytest.raises(ConfigError) as e:
        C.load_toml(b)
    assert str(e.value).startswith(f"config file {b}: not a TOML text file (") and "utf-8" in str(e.value)
    u = tmp_path / "u.toml"
    u.write_text("mode = 'é'\n", encoding="utf-8")
    assert C.load_toml(u) == {"mode": "é"}


# -- the command line ---------------------------------------------------------------------------------
def parser():
    p = argparse.ArgumentParser(prog="t")
    C.add_options(p, Cfg)
    return p


def test_flags_and_cli_types():
    assert C._flag(F("lo_only")) == "--lo-only" and C._flag(F("renamed")) == "--other-name"
    t = C._cli_type(F("sizes"))
    assert t(" 1, 2 ,,") == [1, 2] and t.__name__ == "a list of integers"
    with pytest.raises(argparse.ArgumentTypeError) as e:
        t("1,x")
    assert str(e.value) == "expected a list of integers, comma-separated, got '1,x'"
    s = C._cli_type(F("seed"))
    assert s(" None ") is None and s("4") == 4 and s.__name__ == "an integer or none"
    with pytest.raises(argparse.ArgumentTypeError) as e:
        s("x")
    assert str(e.value) == "expected an integer or none, got 'x'"
    with pytest.raises(argparse.ArgumentTypeError):
        C._cli_type(F("count"))("none")
    assert C._cli_type(F("rate"))("0.5") == 0.5


def test_add_options_help_and_absent_unless_typed():
    p = parser()
    acts = {a.dest: a for a in p._actions}
    assert "hidden" not in acts and "plain" not in acts
    assert acts["count"].help == "how many (in [1, 10]; default: 3)"
    assert acts["names"].help == "names (one of x, y, z; default: x,y)"
    assert acts["mode"].help == "a mode (one of a, b; default: a)"
    assert acts["fast"].help == "go fast (default: False)"
    assert acts["pct"].help == "50%% of it (default: p)"
    assert acts["count"].metavar == "COUNT" and acts["renamed"].option_strings == ["--other-name"]
    assert isinstance(acts["fast"], argparse.BooleanOptionalAction)
    assert "--no-fast" in acts["fast"].option_strings
    assert acts["count"].default is argparse.SUPPRESS and acts["fast"].default is argparse.SUPPRESS
    assert vars(p.parse_args([])) == {}
    ns = p.parse_args(["--count", "3", "--names", "z", "--no-fast", "--seed", "none", "--other-name", "q"])
    assert vars(ns) == {"count": 3, "names": ["z"], "fast": False, "seed": None, "renamed": "q"}
    assert "50% of it" in p.format_help()


def test_from_sources_precedence(tmp_path):
    p = parser()
    path = tmp_path / "c.toml"
    cfg = C.from_sources(Cfg, p.parse_args(["--count", "3"]), {"count": 5, "mode": "b"}, path)
    assert (cfg.count, cfg.mode, cfg.rate) == (3, "b", 0.5)  # typed default wins over the file
    assert C.from_sources(Cfg, p.parse_args([])) == Cfg()
    ns = argparse.Namespace(hidden=9)
    assert C.from_sources(Cfg, ns).hidden == 7  # not a CLI option: ignored
    with pytest.raises(ConfigError) as e:
        C.from_sources(Cfg, p.parse_args(["--count", "0"]))
    assert str(e.value) == "--count = 0: must be in [1, 10]"
    with pytest.raises(ConfigError) as e:
        C.from_sources(Cfg, argparse.Namespace(), {"bad": 1}, path)
    assert str(e.value).startswith(f"{path}: unknown key 'bad'")
    with pytest.raises(ConfigError) as e:
        C.from_sources(Checked, argparse.Namespace(a=5))
    assert str(e.value) == "a = 5 must not exceed b = 2"


def test_option_called_inside_a_test():
    """option() again, called here rather than at import (mutmut's stats see only calls made in a test)."""
    @dataclasses.dataclass
    class Local:
        n: int = option(2, "n", low=0, high_open=True, high=9, choices=(1, 2), flag="en")
        xs: list = option([1.5], "xs", item=float, optional=True, cli=False, low_open=True)
        t: dict = option({"a": [1]}, "t")
        k: object = option(3, "k", kind=float)

    fs = {f.name: f for f in dataclasses.fields(Local)}
    assert dict(fs["n"].metadata) == {"help": "n", "kind": int, "item": None, "choices": (1, 2), "low": 0,
                                      "high": 9, "low_open": False, "high_open": True, "optional": False,
                                      "cli": True, "flag": "en"}
    assert dict(fs["xs"].metadata) == {"help": "xs", "kind": list, "item": float, "choices": None, "low": None,
                                       "high": None, "low_open": True, "high_open": False, "optional": True,
                                       "cli": False, "flag": None}
    assert fs["t"].metadata["kind"] is dict and fs["k"].metadata["kind"] is float
    assert fs["n"].default == 2 and fs["k"].default == 3 and fs["xs"].default is dataclasses.MISSING
    a, b = Local(), Local()
    assert (a.n, a.xs, a.t, a.k) == (2, [1.5], {"a": [1]}, 3)
    assert type(a.xs) is list and type(a.t) is dict and a.xs is not b.xs and a.t is not b.t


def test_toml_is_read_as_utf8_whatever_the_locale(tmp_path, monkeypatch):
    """A config file is UTF-8 (as TOML requires), not the locale's encoding: with a latin-1 locale
    (as pathlib's read_text sees it), 'é' still reads as 'é', not 'Ã©'."""
    real = io.text_encoding
    monkeypatch.setattr(io, "text_encoding", lambda enc, stacklevel=2: "latin-1" if enc is None else real(enc))
    u = tmp_path / "u.toml"
    u.write_bytes("mode = 'é'\n".encode())
    assert u.read_text() == "mode = 'Ã©'\n"  # the patched locale is in force
    assert C.load_toml(u) == {"mode": "é"}


def test_a_renamed_boolean_flag_sets_its_field():
    """A bool option whose flag differs from its name (like localize's --global for global_localization)
    is stored under the field's name, both ways, so from_sources finds it."""
    @dataclasses.dataclass
    class Flags:
        global_: bool = option(False, "everywhere", flag="global")

    p = argparse.ArgumentParser(prog="t")
    C.add_options(p, Flags)
    assert vars(p.parse_args(["--global"])) == {"global_": True}
    assert vars(p.parse_args(["--no-global"])) == {"global_": False}
    assert C.from_sources(Flags, p.parse_args(["--global"])) == Flags(True)
