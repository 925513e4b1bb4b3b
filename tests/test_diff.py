"""Comparing recordings (sim.recording.diff) and where a run came from (sim.recording.provenance).

diff is checked on :class:`Rec`, a stand-in with a Recording's reading interface (metadata,
entities, static, table, timeline_names) holding hand-made Arrow columns, so each first
difference is known by hand: its entity, component, step, column and largest difference;
numbers by their bits (NaN equals NaN, −0.0 is not 0.0, float32 and float16 too), rows of
text by value, a cut copy against its whole (``prefix``). Provenance: the versions, the git
commit (the ``git`` call replaced by a stand-in), and the sentences that name what changed.
"""

import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

import sim.recording.provenance as prov
from sim.recording.diff import (META_JSON, ROW_ID, Difference, diff, diff_entity, first_difference,
                                numeric_rows)

# ---- a recording by hand ----------------------------------------------------------------------


class Rec:
    """What diff reads of a Recording: ``static`` {entity: {component: Array}}, ``temporal``
    {entity: Table}; rerun's wall-clock timelines are timelines too."""

    def __init__(self, metadata=None, static=None, temporal=None, timelines=("step", "episode")):
        self.metadata = metadata if metadata is not None else {"seed": 0}
        self._static, self._temporal = static or {}, temporal or {}
        self.timeline_names = set(timelines) | {"log_time", "log_tick"}

    @property
    def entities(self):
        return sorted(set(self._static) | set(self._temporal))

    def static(self, entity):
        return self._static.get(entity, {})

    def table(self, entity):
        return self._temporal.get(entity)


def rows(values, steps=None, **extra):
    """A temporal table: a ``step`` column, a list<float64> ``Scalars:scalars`` column, and ``extra``."""
    values = [list(map(float, v)) for v in values]
    steps = list(range(10, 10 + len(values))) if steps is None else steps
    cols = {"step": pa.array(steps, pa.int64()), "Scalars:scalars": pa.array(values, pa.list_(pa.float64()))}
    cols.update({k: pa.array(v) for k, v in extra.items()})
    return pa.table(cols)


# ---- first_difference: numbers by their bits --------------------------------------------------


def test_first_difference_names_row_column_and_largest_difference():
    rec = np.array([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0], [6.0, 7.0, 8.0]])
    other = rec.copy()
    other[1, 2] = 5.25  # the first differing row, and in it its first differing value
    other[2, 0] = 4.0  # a later row differs more
    d = first_difference("/x", "step", np.array([10, 20, 30]), rec, other)
    assert (d.entity, d.component, d.timeline, d.index, d.column) == ("/x", "Scalars:scalars", "step", 20, 2)
    assert (d.recorded, d.resimulated, d.max_abs) == (5.0, 5.25, 2.0)
    assert type(d.recorded) is float  # a plain number, printable
    assert str(d) == "/x [Scalars:scalars] at step 20, value 2: recorded 5.0, other 5.25 (largest difference 2)"
    assert first_difference("/x", "step", np.arange(3), rec, rec.copy()) is None


def test_first_difference_of_one_value_per_row():
    d = first_difference("/r", "episode", np.array([4, 5, 6]), np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.5, 3.5]),
                         component="Scalars:x")
    assert (d.component, d.index, d.column, d.recorded, d.resimulated, d.max_abs) == ("Scalars:x", 5, None, 2.0, 2.5,
                                                                                     0.5)
    assert str(d) == "/r [Scalars:x] at episode 5: recorded np.float64(2.0), other np.float64(2.5) " \
                     "(largest difference 0.5)"


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.float16])
def test_numbers_compare_by_their_bits(dtype):
    a = np.array([[np.nan, 1.0], [0.0, 2.0]], dtype=dtype)
    assert first_difference("/x", "step", np.arange(2), a, a.copy()) is None  # NaN equals NaN
    b = a.copy()
    b[1, 0] = -0.0
    d = first_difference("/x", "step", np.arange(2), a, b)
    assert (d.index, d.column, d.max_abs) == (1, 0, 0.0)  # −0.0 is not 0.0, though no number apart
    assert math.copysign(1, d.resimulated) == -1


def test_the_largest_difference_leaves_out_what_is_not_finite():
    a = np.array([[1.0, np.inf, np.inf, 1e308], [2.0, np.nan, 0.0, 0.0]])
    b = np.array([[1.0, -np.inf, np.inf, -1e308], [2.5, 3.0, 0.0, 0.0]])  # inf - inf, and 2e308: no warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert first_difference("/x", "step", np.arange(2), a, b).max_abs == 0.5
    d = first_difference("/x", "step", np.arange(2), np.array([[np.inf]]), np.array([[np.nan]]))
    assert d.index == 0 and math.isnan(d.max_abs)
    assert "largest difference nan" in str(d)


def test_rows_of_a_wider_shape_and_other_shapes():
    a = np.zeros((2, 2, 2))
    b = a.copy()
    b[1, 1, 0] = 1.0
    d = first_difference("/img", "step", np.array([7, 8]), a, b)
    assert d.index == 8 and d.column is None and d.recorded.shape == (2, 2) and d.max_abs == 1.0
    d = first_difference("/x", "step", np.arange(2), np.zeros((2, 1)), np.zeros((3, 1)))
    assert (d.index, d.recorded, d.resimulated, d.max_abs) == (None, "shape (2, 1)", "shape (3, 1)", None)
    assert str(d) == "/x [Scalars:scalars] at step None: recorded 'shape (2, 1)', other 'shape (3, 1)'"


def test_other_dtypes_compare_in_the_recorded_one():
    a = np.array([[1], [2]], dtype=np.int64)
    assert first_difference("/n", "step", np.arange(2), a, np.array([[1.0], [2.0]])) is None
    d = first_difference("/n", "step", np.arange(2), a, np.array([[1], [4]], dtype=np.int32))
    assert (d.index, d.recorded, d.resimulated, d.max_abs) == (1, 2, 4, 2.0)


def test_long_values_are_cut_short_in_the_message():
    d = Difference("/t", "Text:text", None, None, "a" * 200, np.arange(20.0))
    text = str(d)
    assert text.startswith("/t [Text:text] at static: recorded 'aaa")
    recorded = text.split("recorded ")[1].split(", other")[0]
    assert len(recorded) == 120 and recorded.endswith("…")
    assert text.endswith("other [ 0.  1.  2. ... 17. 18. 19.]")  # arrays summarised past 8 values
    # the quoted text: 121 characters are cut to 120, 120 are kept whole
    assert str(Difference("/t", "c", None, None, "x" * 119, 1)).endswith(f"recorded '{'x' * 118}…, other 1")
    assert str(Difference("/t", "c", None, None, "x" * 118, 0.1 + 0.2)) == \
        f"/t [c] at static: recorded '{'x' * 118}', other 0.30000000000000004"


# ---- numeric_rows: which Arrow columns are rows of numbers -------------------------------------


def test_numeric_rows_of_equal_width():
    assert numeric_rows(pa.array([[1.0, 2.0], [3.0, 4.0]])).tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert numeric_rows(pa.array([[1, 2]], pa.list_(pa.int32(), 2))).dtype == np.int32
    assert numeric_rows(pa.array([[1.0]], pa.large_list(pa.float64()))).tolist() == [[1.0]]
    nested = pa.array([[[1.0, 2.0], [3.0, 4.0]], [[5.0, 6.0], [7.0, 8.0]]])
    assert numeric_rows(nested).tolist() == [[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, 8.0]]
    assert numeric_rows(pa.array([5, 6])).tolist() == [[5], [6]]  # plain numbers: one per row
    chunked = pa.chunked_array([pa.array([[1.0, 2.0]]), pa.array([[3.0, 4.0]])])
    assert numeric_rows(chunked).tolist() == [[1.0, 2.0], [3.0, 4.0]]
    assert numeric_rows(pa.array([[1, 2]], pa.list_(pa.duration("ms")))).tolist() == [[1, 2]]  # as int64
    assert numeric_rows(pa.array([0], pa.timestamp("s"))).dtype == np.int64


@pytest.mark.parametrize("col", [
    pa.array([[1.0, 2.0], [3.0]]),  # 3 numbers in 2 rows
    pa.array([[1.0, 2.0, 3.0], [4.0]]),  # 4 numbers in 2 rows, but not 2 and 2
    pa.array([[1.0], None]),  # a null row
    pa.array([[1.0], [None]]),  # a null number
    pa.array([None, 1.0]),
    pa.array([["a"], ["b"]]),
    pa.array([], pa.list_(pa.float64())),
], ids=["ragged", "unequal", "null-row", "null-value", "null-plain", "text", "empty"])
def test_numeric_rows_refuses_what_is_not_rows_of_numbers(col):
    assert numeric_rows(col) is None


# ---- diff: entity by entity ---------------------------------------------------------------------


def test_same_recordings_and_the_first_difference_in_each_entity():
    base = {"/a": rows([[1, 2], [3, 4]]), "/b": rows([[5], [6], [7]])}
    changed = {"/a": rows([[1, 2], [3, 9]]), "/b": rows([[5], [6.5], [8]])}
    assert diff(Rec(temporal=base), Rec(temporal=dict(base))) == []
    ds = diff(Rec(temporal=base), Rec(temporal=changed))
    assert [(d.entity, d.timeline, d.index, d.column, d.recorded, d.resimulated) for d in ds] == \
        [("/a", "step", 11, 1, 4.0, 9.0), ("/b", "step", 11, 0, 6.0, 6.5)]
    assert ds[1].max_abs == 1.0


def test_metadata_compares_key_by_key_less_what_differs_between_runs():
    a = {"config": {"gamma": 0.95, "eps": 0.1}, "seed": 0, "command": "a", "created": 1.0, "git_commit": "x",
         "versions": {"numpy": "1"}, "recording_id": "r1"}
    b = {"config": {"gamma": 0.5, "eps": 0.1}, "seed": 0, "extra": 1, "command": "b", "created": 2.0,
         "git_commit": "y", "versions": {"numpy": "2"}, "recording_id": "r2"}
    [d] = diff(Rec(a), Rec(b))
    assert (d.entity, d.component, d.timeline, d.index) == (META_JSON, "metadata config.gamma, extra", None, None)
    assert d.recorded == {"config.gamma": 0.95, "extra": "(missing)"} and d.resimulated == {"config.gamma": 0.5,
                                                                                           "extra": 1}
    assert diff(Rec(a), Rec(b), ignore=("/meta",)) == [] and diff(Rec(a), Rec(b), ignore=("/meta/",)) == []
    assert diff(Rec(a), Rec(b), ignore=(META_JSON,)) == []  # the entity itself
    assert len(diff(Rec(a), Rec(b), ignore=("/met",))) == 1  # a prefix ends at a path's slash
    assert len(diff(Rec(a), Rec(b), prefix=True)) == 1  # a cut copy that kept its metadata: compared
    assert diff(Rec({}), Rec(b), prefix=True) == []  # one cut before its metadata was written: not
    [d] = diff(Rec({"config": 1}), Rec({"config": {"gamma": 1}}))
    assert d.recorded == {"config": 1}  # a value against a dict: the whole value
    [d] = diff(Rec({2: "a", "b": 1}), Rec({2: "c", "b": 2}))  # metadata given in Python: keys of any kind
    assert d.component == "metadata 2, b"


def test_entities_one_side_lacks_and_ignored_ones():
    a = Rec(temporal={"/a": rows([[1]]), "/only_a": rows([[1]]), "/world/x": rows([[1]]), "/worldwide": rows([[1]])},
            static={"/meta": {"Text:text": pa.array(["a"])}, META_JSON: {"Text:text": pa.array(["{}"])}})
    b = Rec(temporal={"/a": rows([[1]]), "/only_b": rows([[1]]), "/world/x": rows([[2]]), "/worldwide": rows([[2]])},
            static={"/meta": {"Text:text": pa.array(["b"])}, META_JSON: {"Text:text": pa.array(["{1}"])}})
    ds = diff(a, b, ignore=("/world",))
    assert [(d.entity, d.component, d.recorded, d.resimulated) for d in ds] == [
        ("/only_a", "entity", "present", "missing"), ("/only_b", "entity", "missing", "present"),
        ("/worldwide", "Scalars:scalars", 1.0, 2.0)]  # the metadata's own entities compare as metadata
    assert [d.entity for d in diff(a, b, prefix=True, ignore=("/world/",))] == ["/only_a", "/worldwide"]


def test_static_components():
    one = {"/s": {"Color:rgb": pa.array([[1, 2, 3]], pa.list_(pa.uint8(), 3)), "Text:text": pa.array(["hi"])}}
    two = {"/s": {"Color:rgb": pa.array([[1, 2, 4]], pa.list_(pa.uint8(), 3)), "Text:text": pa.array(["hi"])}}
    [d] = diff(Rec(static=one), Rec(static=two))
    assert (d.component, d.timeline, d.index, d.column, d.recorded, d.resimulated) == ("Color:rgb", None, 0, 2, 3, 4)
    assert str(d).startswith("/s [Color:rgb] at static, value 2: recorded 3, other 4")
    # the first differing component in name order, whatever the order given
    [d] = diff(Rec(static={"/s": {"B:x": pa.array([1.0]), "A:y": pa.array(["p"])}}),
               Rec(static={"/s": {"B:x": pa.array([2.0]), "A:y": pa.array(["q"])}}))
    assert (d.component, d.recorded) == ("A:y", "p")
    # more static rows on one side; numbers against text
    [d] = diff(Rec(static={"/s": {"Text:text": pa.array(["x"])}}), Rec(static={"/s": {"Text:text": pa.array(["x", "y"])}}))
    assert (d.index, d.recorded, d.resimulated) == (None, "1 rows", "2 rows")
    [d] = diff(Rec(static={"/s": {"V:v": pa.array([1.0])}}), Rec(static={"/s": {"V:v": pa.array([1.0, 2.0])}}))
    assert (d.recorded, d.resimulated) == ("shape (1, 1)", "shape (2, 1)")
    [d] = diff(Rec(static={"/s": {"V:v": pa.array([[1.0]])}}), Rec(static={"/s": {"V:v": pa.array([["1"]])}}))
    assert (d.index, d.recorded, d.resimulated) == (None, [1.0], ["1"])
    [d] = diff(Rec(static={"/s": {"V:v": pa.array([["1"]])}}), Rec(static={"/s": {"V:v": pa.array([[1.0]])}}))
    assert (d.recorded, d.resimulated) == (["1"], [1.0])
    text = {"/s": {"Text:text": pa.array(["ho"])}}
    [d] = diff(Rec(static={"/s": {"Text:text": pa.array(["hi"])}}), Rec(static=text))
    assert (d.component, d.index, d.recorded, d.resimulated) == ("Text:text", None, "hi", "ho")
    # a component on one side only; a cut copy may lack the other's
    lacks = {"/s": {"Text:text": pa.array(["hi"])}}
    [d] = diff(Rec(static=lacks), Rec(static=one))
    assert (d.component, d.recorded, d.resimulated) == ("Color:rgb", "missing", "present")
    assert diff(Rec(static=lacks), Rec(static=one), prefix=True) == []
    [d] = diff(Rec(static=one), Rec(static=lacks), prefix=True)
    assert (d.component, d.recorded, d.resimulated) == ("Color:rgb", "present", "missing")
    # lacking one static component, a cut copy still compares the next
    [d] = diff(Rec(static={"/s": {"Text:text": pa.array(["hi"])}}),
               Rec(static={"/s": {"Color:rgb": one["/s"]["Color:rgb"], "Text:text": pa.array(["ho"])}}), prefix=True)
    assert d.component == "Text:text"


def test_row_counts_and_cut_copies():
    full = Rec(temporal={"/a": rows([[1], [2], [3]])})
    cut = Rec(temporal={"/a": rows([[1], [2]])})
    [d] = diff(cut, full)
    assert (d.component, d.timeline, d.recorded, d.resimulated) == ("rows", None, "2 rows", "3 rows")
    assert diff(cut, full, prefix=True) == []
    assert diff(full, full, prefix=True) == []  # as many rows: still a prefix
    [d] = diff(full, cut, prefix=True)
    assert (d.recorded, d.resimulated) == ("3 rows", "2 rows")
    bad = Rec(temporal={"/a": rows([[1], [5]])})
    [d] = diff(bad, full, prefix=True)
    assert (d.index, d.recorded, d.resimulated) == (11, 5.0, 2.0)
    # an entity with static rows only on one side and rows on the other
    static_only = Rec(static={"/a": {"Text:text": pa.array(["x"])}})
    both = Rec(static={"/a": {"Text:text": pa.array(["x"])}}, temporal={"/a": rows([[1]])})
    [d] = diff(static_only, both)
    assert (d.component, d.recorded, d.resimulated) == ("rows", "0 rows", "1 rows")
    [d] = diff(both, static_only, prefix=True)
    assert (d.recorded, d.resimulated) == ("1 rows", "0 rows")
    assert diff(static_only, both, prefix=True) == [] and diff(static_only, static_only) == []


def test_timelines_and_components_of_temporal_rows():
    a = rows([[1], [2]], episode=[0, 0], **{ROW_ID: ["r1", "r2"], "log_time": [1, 2]})
    b = rows([[1], [2]], episode=[0, 1], **{ROW_ID: ["s1", "s2"], "log_time": [5, 6]})
    [d] = diff(Rec(temporal={"/e": a}), Rec(temporal={"/e": b}))  # row ids and wall clocks are not compared
    assert (d.component, d.timeline, d.index, d.recorded, d.resimulated) == ("timeline episode", "step", 11, 0, 1)
    no_episode = rows([[1], [2]])
    [d] = diff(Rec(temporal={"/e": a}), Rec(temporal={"/e": no_episode}))
    assert (d.component, d.timeline, d.recorded, d.resimulated) == ("timeline episode", "episode", "present", "missing")
    steps = rows([[1], [2]], steps=[10, 12])
    [d] = diff(Rec(temporal={"/e": rows([[1], [2]])}), Rec(temporal={"/e": steps}))
    assert (d.component, d.index, d.recorded, d.resimulated) == ("timeline step", 11, 11, 12)
    # a component on one side only, and text rows by value
    extra = rows([[1], [2]], **{"Text:text": ["a", "b"]})
    other = rows([[1], [2]], **{"Text:text": ["a", "c"]})
    [d] = diff(Rec(temporal={"/e": no_episode}), Rec(temporal={"/e": extra}))
    assert (d.component, d.timeline, d.index, d.recorded, d.resimulated) == ("Text:text", "step", None, "missing",
                                                                           "present")
    [d] = diff(Rec(temporal={"/e": extra}), Rec(temporal={"/e": no_episode}))
    assert (d.recorded, d.resimulated) == ("present", "missing")
    [d] = diff(Rec(temporal={"/e": extra}), Rec(temporal={"/e": other}))
    assert (d.component, d.index, d.recorded, d.resimulated) == ("Text:text", 11, "b", "c")
    # three components differ: the first by name ("B:b", before "Scalars:scalars" and "Z:z")
    two_a = rows([[1], [2]], **{"Z:z": [1.0, 2.0], "B:b": ["a", "b"]})
    two_b = rows([[1], [3]], **{"Z:z": [1.0, 5.0], "B:b": ["a", "x"]})
    [d] = diff(Rec(temporal={"/e": two_a}), Rec(temporal={"/e": two_b}))
    assert (d.component, d.recorded, d.resimulated) == ("B:b", "b", "x")


def test_rows_without_a_timeline_count_from_zero():
    t = pa.table({"Scalars:scalars": pa.array([[1.0], [2.0]])})
    u = pa.table({"Scalars:scalars": pa.array([[1.0], [3.0]])})
    d = diff_entity(Rec(temporal={"/e": t}), Rec(temporal={"/e": u}), "/e")
    assert (d.timeline, d.index, d.recorded, d.resimulated) == (None, 1, 2.0, 3.0)


def test_rows_that_are_not_numbers_compare_by_value():
    nan = float("nan")
    with_null = pa.array([[1.0], [None], [nan]])  # a null: not rows of numbers
    same = pa.table({"step": [0, 1, 2], "Scalars:scalars": with_null})
    assert diff(Rec(temporal={"/e": same}), Rec(temporal={"/e": same})) == []  # NaN equals NaN here too
    for a, b, where in [([[1.0], [None], [nan]], [[1.0], [nan], [nan]], 1),  # a null is not a NaN
                        ([[1.0], [None], [nan, nan]], [[1.0], [None], [nan]], 2),  # nor two NaNs one
                        ([["a"], [None], ["nan"]], [["a"], [None], ["NaN"]], 2)]:  # text that reads as NaN
        ta = pa.table({"step": [0, 1, 2], "Scalars:scalars": pa.array(a)})
        tb = pa.table({"step": [0, 1, 2], "Scalars:scalars": pa.array(b)})
        [d] = diff(Rec(temporal={"/e": ta}), Rec(temporal={"/e": tb}))
        assert d.index == where, (a, b)
    # one side's numbers are integers, the other's floats: by value, row by row
    ints = pa.table({"step": [0, 1], "Scalars:scalars": pa.array([[1], [2]])})
    floats = pa.table({"step": [0, 1], "Scalars:scalars": pa.array([[1.0], [2.5]])})
    [d] = diff(Rec(temporal={"/e": ints}), Rec(temporal={"/e": floats}))
    assert (d.index, d.recorded, d.resimulated, d.max_abs) == (1, [2], [2.5], None)


# ---- provenance ---------------------------------------------------------------------------------


def test_package_versions(monkeypatch):
    from importlib.metadata import version
    v = prov.package_versions()
    assert list(v) == ["python", *prov.PACKAGES]
    assert v["python"] == sys.version.split()[0] and v["numpy"] == version("numpy") == np.__version__
    monkeypatch.setattr(prov, "PACKAGES", ("numpy", "no-such-package-here"))
    assert prov.package_versions() == {"python": sys.version.split()[0], "numpy": np.__version__,
                                       "no-such-package-here": "not installed"}


class Git:
    """``subprocess.run`` for git_commit: records the call, then returns ``code`` and ``out`` or raises ``error``."""

    def __init__(self, code=0, out="abc123\n", error=None):
        self.code, self.out, self.error, self.calls = code, out, error, []

    def __call__(self, args, **kw):
        self.calls.append((args, kw))
        if self.error:
            raise self.error
        return subprocess.CompletedProcess(args, self.code, self.out, "")


def test_git_commit(monkeypatch, tmp_path):
    git = Git()
    monkeypatch.setattr(prov.subprocess, "run", git)
    assert prov.git_commit() == "abc123"
    args, kw = git.calls[0]
    assert args == ["git", "rev-parse", "HEAD"]
    assert kw == {"cwd": Path(prov.__file__).resolve().parent, "capture_output": True, "text": True, "timeout": 5}
    assert prov.git_commit(str(tmp_path)) == "abc123" and git.calls[1][1]["cwd"] == tmp_path
    for stand_in in (Git(code=128, out=""), Git(error=OSError("no git")),
                     Git(error=subprocess.TimeoutExpired("git", 5))):
        monkeypatch.setattr(prov.subprocess, "run", stand_in)
        assert prov.git_commit() is None


def test_provenance_fields(monkeypatch):
    monkeypatch.setattr(prov.sys, "argv", ["testbed", "learn", "--seed", "3"])
    monkeypatch.setattr(prov.time, "time", lambda: 1234.5)
    monkeypatch.setattr(prov, "git_commit", lambda: "cafe")
    monkeypatch.setattr(prov, "package_versions", lambda: {"numpy": "9"})
    assert prov.provenance() == {"command": "testbed learn --seed 3", "created": 1234.5, "versions": {"numpy": "9"},
                                 "git_commit": "cafe"}
    assert set(prov.VOLATILE) == {"recording_id", "command", "created", "versions", "git_commit"}


def test_version_changes_and_their_sentence(monkeypatch):
    recorded = {"mujoco": "3.9.9", "numpy": "2.0", "gone": "1"}
    now = {"mujoco": "4.0.1", "numpy": "2.0", "new": "5"}
    changes = prov.version_changes(recorded, now)
    assert changes == ["mujoco 3.9.9 → 4.0.1"]  # packages one side does not list are left out
    assert prov.version_changes(None, now) == [] and prov.version_changes({}, now) == []
    monkeypatch.setattr(prov, "package_versions", lambda: {"numpy": "2.1", "mujoco": "3.9.9"})
    assert prov.version_changes(recorded) == ["numpy 2.0 → 2.1"]  # against what is installed
    two = ["mujoco 3.9.9 → 4.0.1", "numpy 2.0 → 2.1"]
    assert prov.describe_changes(two) == "recorded with mujoco 3.9.9, running 4.0.1; recorded with numpy 2.0, running 2.1"
    assert prov.describe_changes(two[:1], now=False) == "the first with mujoco 3.9.9, the second with 4.0.1"
    assert prov.describe_changes([]) == ""
