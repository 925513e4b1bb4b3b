"""sim.recording's scene, diff, writer, RecordRun wrapper and reader, checked value by value
against hand-worked ones.

The scene is logged into a stand-in recorder (it only calls ``static``), so each archetype's
components are read back exactly: a small model with every drawn geom type, rotations that tell
a matrix from its transpose, colours out of range, unnamed geoms and bodies, and a mesh and a
height field that are not drawn. diff runs on tests/test_diff.py's stand-in recording. The
writer writes real files, read back (with the writer still open, as a killed run leaves them)
to see when rows reach the disk: a full table, so many rows, so long on a clock moved by hand;
and the free-space check at its exact boundary, every error's whole message, the metadata's
text and how a run ended. RecordRun wraps small envs of its own (no MuJoCo with a Box action
and a 2 x 2 observation; the scene's model with two moving bodies) whose every stream is read
back and replayed. The reader reads a recording with one entity of each kind, files cut at
each boundary of the ``.rrd`` framing, and exports to Parquet and CSV.
"""

import math
import os
import re
import stat
import struct
import uuid
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from rrd_edit import edit_scalar, rewrite
from test_diff import Rec, rows
from test_recording import _boundaries

import sim.recording.provenance as prov
from sim.recording import (
    RecordingError,
    RecordRun,
    read_env_run,
    read_recording,
    reader,
    replay,
    scene,
    wrapper,
    writer,
)
from sim.recording.diff import ROW_ID, Difference, diff, diff_entity

S = math.sqrt(0.5)  # cos and sin of 45°: the quaternions of quarter turns

# ---- the scene ----------------------------------------------------------------------------------

WORLD = """<mujoco><asset><mesh name="m" vertex="0 0 0 1 0 0 0 1 0 0 0 1"/>
<hfield name="h" nrow="2" ncol="2" size="1 1 1 0.1"/></asset><worldbody>
  <body name="arm" pos="0 0 1"><joint type="hinge" axis="0 1 0"/>
    <geom name="rod" type="capsule" size="0.05 0.3" pos="0 0 -0.4" euler="90 0 0" rgba="0 0.2 0.4 1"/>
    <geom name="egg" type="ellipsoid" size="0.1 0.2 0.3" pos="0.5 0 0"/>
    <body pos="1 0 0"><geom name="hand" type="sphere" size="0.1" pos="0 0 0.2"/></body>
  </body>
  <geom name="floor" type="plane" size="0 3 0.1" pos="0 0 -1" euler="90 0 0"/>
  <geom name="wall" type="plane" size="2 0 0.1"/>
  <geom type="box" size="0.1 0.2 0.3" pos="1 2 3" euler="0 0 90"/>
  <geom name="can" type="cylinder" size="0.1 0.2" pos="0 0 2" euler="0 90 0"/>
  <geom name="tri" type="mesh" mesh="m"/>
  <geom name="hill" type="hfield" hfield="h"/>
  <body name="shelf" pos="0 1 0"><geom name="board" type="box" size="1 1 1"/></body>
</worldbody></mujoco>"""


class Statics:
    """What log_world needs of a Recorder: ``static(entity, archetype)``, kept by entity."""

    def __init__(self):
        self.logged = {}

    def static(self, entity, archetype):
        assert entity not in self.logged
        self.logged[entity] = archetype


def fields(arch) -> dict:
    """An archetype's components as ``{"Boxes3D:centers": [...], ...}``."""
    return {c.component_descriptor().component: c.as_arrow_array().to_pylist() for c in arch.as_component_batches()}


def packed(r, g, b, a):
    return (r << 24) | (g << 16) | (b << 8) | a


GREY = packed(128, 128, 128, 255)  # MuJoCo's default rgba 0.5 0.5 0.5 1, 0.5 * 255 rounded half to even
SOLID = [3]  # rerun's FillMode.Solid


def check(arch, expected: dict):
    got = fields(arch)
    assert sorted(got) == sorted(expected)
    for k, v in expected.items():
        if k.endswith(("colors", "fill_mode", "triangle_indices")):
            assert got[k] == v, k
        else:  # rerun keeps positions and sizes as float32
            assert np.allclose(got[k], v, atol=1e-6), (k, got[k], v)


@pytest.fixture  # not module-scoped: mutmut runs, for each mutant, only the tests during which it was called
def world():
    model = mujoco.MjModel.from_xml_string(WORLD)
    box = 2  # the unnamed box: the world's geoms come first, in document order
    assert model.geom(box).name == "" and int(model.geom_type[box]) == mujoco.mjtGeom.mjGEOM_BOX
    model.geom_rgba[box] = [1.2, -0.1, 0.6, 0.5]  # out of range both ways: clipped after rounding
    rec = Statics()
    moving = scene.log_world(rec, model, mujoco.MjData(model))
    return model, moving, rec.logged


def test_moving_bodies_are_those_with_dofs_and_below_them(world):
    model, moving, _ = world
    assert [model.body(b).name for b in moving] == ["arm", ""]  # the unnamed child rides on the arm
    assert scene.moving_bodies(model) == moving == [1, 2]
    assert scene.body_entity(model, 1) == "world/bodies/arm" and scene.body_entity(model, 2) == "world/bodies/body2"


def test_log_world_puts_each_drawn_geom_under_its_entity(world):
    _, _, logged = world
    assert sorted(logged) == ["world", "world/bodies/arm/egg", "world/bodies/arm/rod", "world/bodies/body2/hand",
                              "world/static/board", "world/static/can", "world/static/floor", "world/static/geom2",
                              "world/static/wall"]  # no mesh, no height field
    assert logged["world"] == rr.ViewCoordinates.RIGHT_HAND_Z_UP


def test_moving_geoms_are_in_their_body_frames(world):
    _, _, logged = world
    # capsule: a quarter turn about x takes +z to -y; rerun's starts half its length (0.3) back along that axis
    check(logged["world/bodies/arm/rod"], {
        "Capsules3D:lengths": [0.6], "Capsules3D:radii": [0.05], "Capsules3D:translations": [[0, 0.3, -0.4]],
        "Capsules3D:quaternions": [[S, 0, 0, S]], "Capsules3D:colors": [packed(0, 51, 102, 255)]})
    check(logged["world/bodies/arm/egg"], {
        "Ellipsoids3D:centers": [[0.5, 0, 0]], "Ellipsoids3D:half_sizes": [[0.1, 0.2, 0.3]],
        "Ellipsoids3D:quaternions": [[0, 0, 0, 1]], "Ellipsoids3D:colors": [GREY], "Ellipsoids3D:fill_mode": SOLID})
    check(logged["world/bodies/body2/hand"], {  # a sphere: its one radius three times
        "Ellipsoids3D:centers": [[0, 0, 0.2]], "Ellipsoids3D:half_sizes": [[0.1, 0.1, 0.1]],
        "Ellipsoids3D:quaternions": [[0, 0, 0, 1]], "Ellipsoids3D:colors": [GREY], "Ellipsoids3D:fill_mode": SOLID})


def test_fixed_geoms_are_in_world_coordinates(world):
    _, _, logged = world
    # the box: a quarter turn about z; its colour 1.2, -0.1, 0.6, 0.5 times 255: 306 clipped to 255, -25.5
    # clipped to 0, 153 (not 154: times 255, not 256), 127.5 rounded half to even 128
    check(logged["world/static/geom2"], {
        "Boxes3D:centers": [[1, 2, 3]], "Boxes3D:half_sizes": [[0.1, 0.2, 0.3]], "Boxes3D:quaternions": [[0, 0, S, S]],
        "Boxes3D:colors": [packed(255, 0, 153, 128)], "Boxes3D:fill_mode": SOLID})
    check(logged["world/static/board"], {  # its body's position, not the geom's own (0, 0, 0)
        "Boxes3D:centers": [[0, 1, 0]], "Boxes3D:half_sizes": [[1, 1, 1]], "Boxes3D:quaternions": [[0, 0, 0, 1]],
        "Boxes3D:colors": [GREY], "Boxes3D:fill_mode": SOLID})
    check(logged["world/static/can"], {  # a quarter turn about y
        "Cylinders3D:lengths": [0.4], "Cylinders3D:radii": [0.1], "Cylinders3D:centers": [[0, 0, 2]],
        "Cylinders3D:quaternions": [[0, S, 0, S]], "Cylinders3D:colors": [GREY], "Cylinders3D:fill_mode": SOLID})


def test_planes_are_two_triangles_ten_metres_where_mujoco_says_infinite(world):
    _, _, logged = world
    # floor: half sizes 0 (so 10) by 3, turned a quarter about x ((x, y, 0) -> (x, 0, y)), centred 1 m down
    check(logged["world/static/floor"], {
        "Mesh3D:vertex_positions": [[-10, 0, -4], [10, 0, -4], [10, 0, 2], [-10, 0, 2]],
        "Mesh3D:triangle_indices": [[0, 1, 2], [0, 2, 3]], "Mesh3D:vertex_colors": [GREY] * 4})
    check(logged["world/static/wall"], {  # 2 by 0 (so 10), unturned
        "Mesh3D:vertex_positions": [[-2, -10, 0], [2, -10, 0], [2, 10, 0], [-2, 10, 0]],
        "Mesh3D:triangle_indices": [[0, 1, 2], [0, 2, 3]], "Mesh3D:vertex_colors": [GREY] * 4})


def test_geom_archetype_takes_plain_lists(world):
    """A pose given as Python lists of ints (the identity [1, 0, 0, 0]), not MuJoCo's float64 arrays."""
    model, _, _ = world
    rod = scene.geom_archetype(model, model.geom("rod").id, [0, 0, 1], [1, 0, 0, 0])
    check(rod, {"Capsules3D:lengths": [0.6], "Capsules3D:radii": [0.05], "Capsules3D:translations": [[0, 0, 0.7]],
                "Capsules3D:quaternions": [[0, 0, 0, 1]], "Capsules3D:colors": [packed(0, 51, 102, 255)]})
    wall = scene.geom_archetype(model, model.geom("wall").id, [1, 0, 0], [1, 0, 0, 0])
    assert fields(wall)["Mesh3D:vertex_positions"] == [[-1, -10, 0], [3, -10, 0], [3, 10, 0], [-1, 10, 0]]
    assert scene.geom_archetype(model, model.geom("tri").id, [0, 0, 0], [1, 0, 0, 0]) is None


# ---- diff ---------------------------------------------------------------------------------------


def test_array_values_print_every_digit_and_summarise_past_eight():
    d = Difference("/v", "c", None, None, np.array([0.1 + 0.2, 0.5]), np.arange(9.0))
    # 17 significant digits tell 0.1 + 0.2 from 0.3; nine values are cut to six, eight are kept whole
    assert str(d) == ("/v [c] at static: recorded [0.30000000000000004 0.5                ], "
                      "other [0. 1. 2. ... 6. 7. 8.]")
    assert str(Difference("/v", "c", None, None, np.arange(8.0), 1)) == \
        "/v [c] at static: recorded [0. 1. 2. 3. 4. 5. 6. 7.], other 1"


def test_metadata_keys_only_one_side_has_and_changes_at_two_depths():
    a = {"a": 1, "config": {"gamma": 0.9, "old": True}, "gone": 3}
    b = {"a": 2, "config": {"gamma": 0.5}}
    [d] = diff(Rec(a), Rec(b))
    assert d.component == "metadata a, config.gamma, config.old, gone"
    assert d.recorded == {"a": 1, "config.gamma": 0.9, "config.old": True, "gone": 3}
    assert d.resimulated == {"a": 2, "config.gamma": 0.5, "config.old": "(missing)", "gone": "(missing)"}


def test_rows_compared_by_value_name_their_entity_timeline_and_step():
    t = pa.table({"step": [3, 4], "Text:text": ["a", "b"]})
    u = pa.table({"step": [3, 4], "Text:text": ["a", "c"]})
    [d] = diff(Rec(temporal={"/e": t}), Rec(temporal={"/e": u}))
    assert (d.entity, d.component, d.timeline, d.index, d.recorded, d.resimulated) == ("/e", "Text:text", "step", 4,
                                                                                       "b", "c")
    [d] = diff(Rec(static={"/s": {"Text:text": pa.array(["x"])}}),
               Rec(static={"/s": {"Text:text": pa.array(["x", "y"])}}))
    assert (d.entity, d.component, d.timeline, d.index) == ("/s", "Text:text", None, None)


def test_structs_and_lists_compare_as_such():
    nan = float("nan")
    same = pa.array([{"a": nan, "b": 1.0}])  # Arrow's own equality says NaN is not NaN: compared by value
    assert diff(Rec(static={"/s": {"S:s": same}}), Rec(static={"/s": {"S:s": same}})) == []
    for x, y in (([{"a": 1.0, "b": 1.0}], [{"a": 2.0, "b": 1.0}]), ([{"a": nan, "b": 1.0}], [{"a": nan, "b": 2.0}]),
                 ([{"a": 1.0}], [{"b": 1.0}]), ([{"a": 1.0}], ["a"]), ([["a", "b"]], ["ab"]), (["ab"], [["a", "b"]])):
        [d] = diff(Rec(static={"/s": {"S:s": pa.array(x)}}), Rec(static={"/s": {"S:s": pa.array(y)}}))
        assert (d.entity, d.component, d.index) == ("/s", "S:s", None)
        assert (repr(d.recorded), repr(d.resimulated)) == (repr(x[0]), repr(y[0]))  # repr: a NaN equal to itself


def test_ignored_prefixes_end_at_a_slash():
    a = Rec(temporal={"/camX/depth": rows([[1]]), "/cam/depth": rows([[1]])})
    b = Rec(temporal={"/camX/depth": rows([[2]]), "/cam/depth": rows([[2]])})
    assert [d.entity for d in diff(a, b, ignore=("/camX",))] == ["/cam/depth"]
    assert [d.entity for d in diff(a, b, ignore=("/camX/",))] == ["/cam/depth"]


def test_diff_entity_names_the_entity_and_is_no_prefix_by_default():
    full, cut = Rec(temporal={"/a": rows([[1], [2], [3]])}), Rec(temporal={"/a": rows([[1], [2]])})
    d = diff_entity(cut, full, "/a")
    assert (d.entity, d.component, d.recorded, d.resimulated) == ("/a", "rows", "2 rows", "3 rows")
    d = diff_entity(full, cut, "/a", prefix=True)
    assert (d.entity, d.component, d.recorded, d.resimulated) == ("/a", "rows", "3 rows", "2 rows")
    static_only = Rec(static={"/a": {"Text:text": pa.array(["x"])}})
    text_and_rows = Rec(static={"/a": {"Text:text": pa.array(["x"])}}, temporal={"/a": rows([[1], [2], [3]])})
    d = diff_entity(static_only, text_and_rows, "/a")
    assert (d.entity, d.component, d.recorded, d.resimulated) == ("/a", "rows", "0 rows", "3 rows")
    d = diff_entity(static_only, Rec(), "/a")
    assert (d.entity, d.component, d.recorded, d.resimulated) == ("/a", "Text:text", "present", "missing")
    with_episode = Rec(temporal={"/a": rows([[1]], episode=[0])})
    d = diff_entity(with_episode, Rec(temporal={"/a": rows([[1]])}), "/a")
    assert (d.entity, d.component, d.timeline, d.recorded, d.resimulated) == ("/a", "timeline episode", "episode",
                                                                              "present", "missing")
    d = diff_entity(Rec(temporal={"/a": rows([[1]], **{"T:t": ["x"]})}), Rec(temporal={"/a": rows([[1]])}), "/a")
    assert (d.entity, d.component, d.timeline, d.recorded, d.resimulated) == ("/a", "T:t", "step", "present", "missing")


# ---- the writer ---------------------------------------------------------------------------------


def test_claim_path_numbers_its_claims_and_skips_taken_siblings(tmp_path):
    old = os.umask(0)  # the mode asked for, not the one a umask leaves
    try:
        first = writer.claim_path(tmp_path / "new" / "deep", "run")  # missing folders are made
    finally:
        os.umask(old)
    assert first == tmp_path / "new" / "deep" / "run.rrd" and first.read_bytes() == b""
    assert stat.S_IMODE(first.stat().st_mode) == 0o644
    assert [writer.claim_path(first.parent, "run").name for _ in range(2)] == ["run-2.rrd", "run-3.rrd"]
    assert writer.claim_path(tmp_path, "run", ".npz").name == "run.npz"
    # a sibling that is there already: its name is skipped, whichever of the suffixes it has
    (tmp_path / "s.json").write_text("")
    (tmp_path / "s-2.npz").write_text("")
    assert writer.claim_path(tmp_path, "s", also=(".npz", ".json")).name == "s-3.rrd"
    assert not (tmp_path / "s.rrd").exists() and not (tmp_path / "s-2.rrd").exists()


def test_claim_path_names_the_folder_it_cannot_write_to(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(writer.OutputFolderError,
                       match=re.escape(f"cannot write recordings to {tmp_path / 'f' / 'sub'}: Not a directory")):
        writer.claim_path(tmp_path / "f" / "sub", "r")
    with pytest.raises(writer.OutputFolderError, match=re.escape(f"cannot write recordings to {tmp_path}: "
                                                                 "File name too long")):
        writer.claim_path(tmp_path, "x" * 300)


def test_step_table_layout_and_its_refusals():
    t = writer.StepTable({"a": ("scalars", 2, 0), "p": ("pose", 7, 1), "b": ("scalars", 1, 0)}, capacity=3)
    assert t.slices == {"a": ("scalars", slice(0, 2), 0), "p": ("pose", slice(2, 9), 1),
                        "b": ("scalars", slice(9, 10), 0)}
    assert t.width == 10 and t.data.shape == (3, 10) and t.times.shape == (3, 2) and t.n == 0
    assert t.timelines == ("step", "sim_time") and not t.full
    assert writer.StepTable({"a": ("scalars", 1, 0)}).data.shape == (4096, 1)
    r = t.row(4, 0.5)
    r[:] = np.arange(10)
    assert t.n == 1 and t.times[0].tolist() == [4, 0.5] and t.data[0].tolist() == list(range(10))
    t.row(5)  # fewer times than timelines: the rest stay as they were (zero)
    assert not t.full and t.times[1].tolist() == [5, 0]
    t.row(6, 1.0)
    assert t.full and t.n == 3
    for layout, got in ((("image", 3, 0), "'image' x 3"), (("pose", 6, 0), "'pose' x 6"),
                        (("pose", 8, 0), "'pose' x 8")):
        with pytest.raises(ValueError, match=re.escape(f"x: kind must be 'scalars' or a 7-wide 'pose', got {got}")):
            writer.StepTable({"x": layout})


def test_a_step_table_sends_each_entity_at_its_own_offset(tmp_path):
    path = tmp_path / "t.rrd"
    with writer.Recorder(path) as rec:
        t = rec.table({"a": ("scalars", 2, 0), "p": ("pose", 7, 1)}, capacity=8,
                      timelines=("step", "sim_time", "episode"))
        for k in range(3):  # poses as MuJoCo gives them: position, then w, x, y, z
            t.row(k, 0.25 * k, 7)[:] = [k, -k, 10 + k, 20, 30, 0.1 + k, 0.2, 0.3, 0.4]
            rec.tick(t)
        rec.flush()
        assert t.n == 0
        t.send(rec.rec)  # nothing buffered: nothing sent
    r = read_recording(path)
    steps, values = r.series("/a")
    assert steps.tolist() == [0, 1, 2] and values.tolist() == [[0, 0], [1, -1], [2, -2]]
    table = r.table("/a")
    assert table.column("episode").to_pylist() == [7, 7, 7]
    assert (table.column("sim_time").cast("int64").to_pylist() == [0, 250_000_000, 500_000_000])  # seconds, as ns
    idx, trans, quat = r.poses("/p")
    assert idx.tolist() == [1, 2, 3]  # every sequence index shifted by the offset, the time in seconds not
    assert r.table("/p").column("episode").to_pylist() == [8, 8, 8]
    assert r.table("/p").column("sim_time").cast("int64").to_pylist() == [0, 250_000_000, 500_000_000]
    assert trans.tolist() == [[10, 20, 30], [11, 20, 30], [12, 20, 30]]
    assert np.allclose(quat, [[0.2, 0.3, 0.4, 0.1 + k] for k in range(3)], atol=1e-6)  # x, y, z, w (float32)


def test_the_metadata_comes_first_as_markdown_and_as_json(tmp_path, monkeypatch):
    monkeypatch.setattr(prov.sys, "argv", ["testbed", "learn"])
    monkeypatch.setattr(prov.time, "time", lambda: 12.5)
    monkeypatch.setattr(prov, "git_commit", lambda: "cafe")
    monkeypatch.setattr(prov, "package_versions", lambda: {"numpy": "9"})
    path = tmp_path / "a" / "b" / "m.rrd"  # missing folders are made
    with writer.Recorder(path, metadata={"seed": 3, "out": tmp_path, "command": "mine"}) as rec:
        assert read_recording(path).metadata["seed"] == 3  # on disk before the first row: a cut copy says what ran
    assert uuid.UUID(rec.recording_id).version == 4
    # the recording id first, then the provenance, then the caller's (which win over the provenance's)
    assert list(rec.metadata.items()) == [("recording_id", rec.recording_id), ("command", "mine"), ("created", 12.5),
                                          ("versions", {"numpy": "9"}), ("git_commit", "cafe"), ("seed", 3),
                                          ("out", tmp_path)]
    text = (f'{{\n  "recording_id": "{rec.recording_id}",\n  "command": "mine",\n  "created": 12.5,\n'
            f'  "versions": {{\n    "numpy": "9"\n  }},\n  "git_commit": "cafe",\n  "seed": 3,\n'
            f'  "out": "{tmp_path}"\n}}')
    r = read_recording(path)
    assert r.text("/meta/json") == text and r.metadata["out"] == str(tmp_path)  # a path as its text
    assert r.text("/meta") == f"# testbed run\n\n```json\n{text}\n```\n"
    assert r.static("/meta")["TextDocument:media_type"].to_pylist() == [["text/markdown"]]
    assert r.static("/meta/json")["TextDocument:media_type"].to_pylist() == [["text/plain"]]
    assert r.status == {"status": "complete"}
    # the file's own recording id (the viewer's) is the metadata's
    [store] = RrdReader(str(path)).recordings()
    assert (store.application_id, store.recording_id) == ("testbed", rec.recording_id)


def test_a_recording_that_cannot_be_saved_says_where(tmp_path):
    with pytest.raises(ValueError, match=re.escape(f"cannot write recording {tmp_path}: Failed to create file: "
                                                   "Is a directory")):
        writer.Recorder(tmp_path)


def test_one_off_rows_at_their_times(tmp_path):
    path = tmp_path / "o.rrd"
    with writer.Recorder(path) as rec:
        rec.log("a", rr.Scalars([1.5]), step=np.int64(4), sim_time=np.float32(0.75), episode=2)
        rec.log("b", rr.Scalars([2.5]))  # no times: the last ones are not kept
        rec.static("c", rr.TextDocument("hello"))
        rec.row("summary", {"x": 1, "z": 3.5, "other": 9}, ["x", "y", "z"])  # y missing: NaN
    r = read_recording(path)
    a = r.table("/a")
    assert a.column("step").to_pylist() == [4] and a.column("episode").to_pylist() == [2]
    assert a.column("sim_time").cast("int64").to_pylist() == [750_000_000]
    assert str(a.schema.field("sim_time").type) == "duration[ns]"
    assert r.table("/b").column_names == [ROW_ID, "Scalars:scalars"]
    assert r.text("/c") == "hello" and r.table("/c") is None
    steps, v = r.series("/summary")
    assert steps.tolist() == [0] and v[0, 0] == 1 and math.isnan(v[0, 1]) and v[0, 2] == 3.5 and v.shape == (1, 3)


def test_whole_series_at_once(tmp_path):
    path = tmp_path / "s.rrd"
    with writer.Recorder(path) as rec:
        rec.columns("c", [[1, 2], [3, 4], [5, 6]], step=[0, 2, 4], sim_time=[0.0, 0.5, 1.0])
        rec.columns("one", np.array([7, 8], dtype=np.int32), episode=[3, 4])
        rec.poses("p", [[1, 2, 3], [4, 5, 6]], [[0, 0, 0, 1], [0.6, 0, 0, 0.8]], step=[5, 6])
    r = read_recording(path)
    steps, v = r.series("/c")
    assert steps.tolist() == [0, 2, 4] and v.tolist() == [[1, 2], [3, 4], [5, 6]]
    assert r.table("/c").column("Scalars:scalars").type.value_type == "double"  # ints sent as float64
    assert r.table("/c").column("sim_time").cast("int64").to_pylist() == [0, 500_000_000, 1_000_000_000]
    assert r.series("/one")[0].tolist() == [3, 4] and r.series("/one")[1].tolist() == [[7], [8]]
    idx, trans, quat = r.poses("/p")
    assert idx.tolist() == [5, 6] and trans.tolist() == [[1, 2, 3], [4, 5, 6]]
    assert np.allclose(quat, [[0, 0, 0, 1], [0.6, 0, 0, 0.8]], atol=1e-7)  # xyzw, as given


def test_buffered_rows_and_poses(tmp_path):
    path = tmp_path / "b.rrd"
    with writer.Recorder(path) as rec:
        for k in range(3):
            rec.scalars("x", [k, 2 * k], step=k, episode=1)
            rec.scalars("n", 0.5 * k, step=k)  # a number: a row of one
            rec.pose("p", [k, 0, 1], [0.1 + k, 0.2, 0.3, 0.4], step=k)  # MuJoCo's w, x, y, z
        with pytest.raises(ValueError, match=re.escape("x: rows of width 2 at ('step', 'episode'), got width 1 at "
                                                       "('step', 'episode')")):
            rec.scalars("x", [1.0], step=3, episode=1)
        with pytest.raises(ValueError, match=re.escape("x: rows of width 2 at ('step', 'episode'), got width 2 at "
                                                       "('step',)")):
            rec.scalars("x", [1.0, 2.0], step=3)
    r = read_recording(path)
    assert r.series("/x")[1].tolist() == [[0, 0], [1, 2], [2, 4]]
    assert r.table("/x").column("episode").to_pylist() == [1, 1, 1]
    assert r.series("/n")[1].tolist() == [[0], [0.5], [1]]
    idx, trans, quat = r.poses("/p")
    assert idx.tolist() == [0, 1, 2] and trans.tolist() == [[0, 0, 1], [1, 0, 1], [2, 0, 1]]
    assert np.allclose(quat, [[0.2, 0.3, 0.4, 0.1 + k] for k in range(3)], atol=1e-6)  # x, y, z, w (float32)


def on_disk(path, entity="/x") -> int:
    """How many rows of ``entity`` a reader finds in the file now (the writer still open)."""
    r = read_recording(path)
    return 0 if entity not in r.entities else len(r.series(entity)[0])


class Clock:
    """``time.monotonic`` for the writer, moved by hand."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_rows_reach_the_file_when_a_table_fills_up(tmp_path):
    path = tmp_path / "f.rrd"
    with writer.Recorder(path, flush_seconds=1e9, flush_rows=10**9) as rec:
        for k in range(255):
            rec.scalars("x", float(k), step=k)
        assert on_disk(path) == 0  # a buffered series holds 256 rows
        rec.scalars("x", 255.0, step=255)
        assert on_disk(path) == 256
        t = rec.table({"y": ("scalars", 1, 0)}, capacity=2)
        t.row(0)[:] = 1.0
        rec.tick(t)
        assert on_disk(path, "/y") == 0
        t.row(1)[:] = 2.0
        rec.tick(t)
        assert on_disk(path, "/y") == 2


def test_rows_reach_the_file_after_so_many_rows(tmp_path):
    path = tmp_path / "r.rrd"
    with writer.Recorder(path, flush_seconds=1e9, flush_rows=3) as rec:
        rec.scalars("x", 0.0, step=0)
        rec.scalars("x", 1.0, step=1)
        assert on_disk(path) == 0
        rec.scalars("x", 2.0, step=2)  # the third row since the last flush: flushed
        assert on_disk(path) == 3
        rec.scalars("x", 3.0, step=3)
        rec.scalars("x", 4.0, step=4)  # counting starts again after each flush
        assert on_disk(path) == 3


def test_rows_reach_the_file_after_so_long(tmp_path, monkeypatch):
    clock = Clock()
    monkeypatch.setattr(writer.time, "monotonic", clock)
    path = tmp_path / "s.rrd"
    with writer.Recorder(path, flush_seconds=2, flush_rows=10**9) as rec:
        clock.now += 2.0  # exactly the interval: not yet
        rec.scalars("x", 0.0, step=0)
        assert on_disk(path) == 0
        clock.now += 0.001
        rec.scalars("x", 1.0, step=1)
        assert on_disk(path) == 2
        clock.now += 1.5  # the interval counts from the last flush
        rec.scalars("x", 2.0, step=2)
        assert on_disk(path) == 2
    path = tmp_path / "d.rrd"
    with writer.Recorder(path) as rec:  # by default, about once a second
        clock.now += 1.0
        rec.scalars("x", 0.0, step=0)
        assert on_disk(path) == 0
        clock.now += 0.001
        rec.scalars("x", 1.0, step=1)
        assert on_disk(path) == 2


def test_by_default_rows_reach_the_file_every_20000(tmp_path, monkeypatch):
    monkeypatch.setattr(writer.time, "monotonic", Clock())
    path = tmp_path / "n.rrd"
    with writer.Recorder(path) as rec:
        t = rec.table({"x": ("scalars", 1, 0)}, capacity=20_001)
        assert t.timelines == ("step", "sim_time")
        assert rec.table({"y": ("scalars", 1, 0)}).data.shape == (4096, 1)
        for k in range(19_999):
            t.row(k, 0.0)[0] = k
            rec.tick(t)
        assert on_disk(path) == 0
        t.row(19_999, 0.0)[0] = 19_999
        rec.tick(t)
        assert on_disk(path) == 20_000


def test_a_flush_leaves_the_margin_free(tmp_path, monkeypatch):
    path = tmp_path / "d.rrd"
    with writer.Recorder(path, flush_seconds=1e9) as rec:
        for k in range(5):  # 5 rows of 3 numbers and 2 times: 5 * 5 * 8 = 200 bytes
            rec.scalars("x", [k, k, k], step=k, episode=0)
        monkeypatch.setattr(rec, "_free", lambda: 200 + (1 << 20))  # exactly enough with a 1 MiB margin
        rec.flush()
        assert on_disk(path) == 5
        for k in range(5, 10):
            rec.scalars("x", [k, k, k], step=k, episode=0)
        monkeypatch.setattr(rec, "_free", lambda: 200 + (1 << 20) - 1)
        with pytest.raises(writer.RecordingWriteError, match=re.escape(
                f"cannot write recording {path} in {tmp_path}: no space left on device; what was written before "
                "is kept")):
            rec.flush()
        monkeypatch.setattr(rec, "_free", lambda: 10**12)
        rec.flush()  # once failed, a flush does nothing
        rec.scalars("x", [0, 0, 0], step=10, episode=0)
    # closing still writes the status (it is small), not the rows left in the buffer
    assert read_recording(path).status == {"status": "complete"} and on_disk(path) == 5


def test_no_free_space_reading_is_no_check(tmp_path, monkeypatch):
    def gone(_):
        raise OSError("no such device")
    monkeypatch.setattr(writer.shutil, "disk_usage", gone)
    with writer.Recorder(tmp_path / "n.rrd") as rec:
        assert rec._free() is None
        rec.scalars("x", 1.0, step=0)
    assert on_disk(tmp_path / "n.rrd") == 1


def test_a_file_writer_that_stops_is_named(tmp_path, monkeypatch):
    path = tmp_path / "w.rrd"
    rec = writer.Recorder(path)
    real = rec.rec.flush

    def stopped(**kw):
        raise RuntimeError("writer gone")
    monkeypatch.setattr(rec.rec, "flush", stopped)
    with pytest.raises(writer.RecordingWriteError, match=re.escape(
            f"cannot write recording {path} in {tmp_path}: the file writer stopped (writer gone); what was written "
            "before is kept")):
        rec.flush()
    # the same failure with less than the 1 MiB margin left: told as a full disk; with the margin left, not
    for left, why in (((1 << 20) - 1, "no space left on device"), (1 << 20, "the file writer stopped (writer gone)")):
        monkeypatch.setattr(rec, "_failed", False)
        free = iter([10**12, left])  # the check before the flush, then the one that explains its failure
        monkeypatch.setattr(rec, "_free", lambda free=free: next(free))
        with pytest.raises(writer.RecordingWriteError, match=re.escape(f"{tmp_path}: {why}; what")):
            rec.flush()
    monkeypatch.setattr(rec.rec, "flush", real)
    rec.close()


def test_how_a_run_ended(tmp_path):
    with pytest.raises(RuntimeError, match="^first line\nsecond line$"):
        with writer.Recorder(tmp_path / "m.rrd") as rec:
            rec.progress["episode"] = 4
            raise RuntimeError("first line\nsecond line")
    assert read_recording(tmp_path / "m.rrd").status == {"status": "failed", "episode": 4, "error": "first line"}
    with pytest.raises(ValueError, match="^$"):
        with writer.Recorder(tmp_path / "e.rrd"):
            raise ValueError()  # no message: the exception's name
    assert read_recording(tmp_path / "e.rrd").status == {"status": "failed", "error": "ValueError"}
    rec = writer.Recorder(tmp_path / "done.rrd")
    assert rec.closed is False
    rec.close()
    r = read_recording(tmp_path / "done.rrd")
    assert r.status == {"status": "complete"}  # by default
    # static, like the metadata: how the run ended, at any time the viewer shows
    assert r.static("/meta/status")["TextDocument:media_type"].to_pylist() == [["text/plain"]]
    assert r.table("/meta/status") is None
    rec = writer.Recorder(tmp_path / "c.rrd")
    rec.progress["episode"] = 2
    rec.close("interrupted", episode=5, note=tmp_path)  # the detail after the progress; anything as text
    rec.close("complete")  # closed already: nothing more
    assert rec.closed
    assert read_recording(tmp_path / "c.rrd").status == {"status": "interrupted", "episode": 5, "note": str(tmp_path)}


def test_a_write_error_on_leaving_gives_way_to_the_runs_own(tmp_path, monkeypatch):
    with pytest.raises(KeyError, match="the run's"):
        with writer.Recorder(tmp_path / "k.rrd") as rec:
            monkeypatch.setattr(rec, "_free", lambda: 0)
            raise KeyError("the run's")
    assert read_recording(tmp_path / "k.rrd").status["status"] == "failed"
    with pytest.raises(writer.RecordingWriteError, match="no space left on device"):
        with writer.Recorder(tmp_path / "ok.rrd") as rec:
            monkeypatch.setattr(rec, "_free", lambda: 0)
    assert rec.closed


# ---- the RecordRun wrapper ----------------------------------------------------------------------


class Boxy(gym.Env):
    """No MuJoCo, a 2-wide float32 Box action and a 2 x 2 observation (not flat): the observation is
    the action times a tenth, worked in the action's own dtype (a float64 action reads differently),
    so replay must cast the recorded actions back to float32. Ends (terminated) at step ``end``."""

    action_space = gym.spaces.Box(-1, 1, (2,), np.float32)
    observation_space = gym.spaces.Box(-10, 10, (2, 2), np.float64)
    closed = 0

    def __init__(self, end=3):
        self.end, self.k = end, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros((2, 2)), {}

    def step(self, action):
        self.k += 1
        tenth = action * 0.1
        obs = np.array([[tenth[0], tenth[1]], [self.k, -self.k]], dtype=np.float64)
        return obs, self.k + 0.5, self.k == self.end, False, {}

    def close(self):
        Boxy.closed += 1


if "testbed-tests/Boxy-v0" not in gym.registry:
    gym.register("testbed-tests/Boxy-v0", entry_point=Boxy)

ENV_JSON = {"type": "Box", "shape": [2], "dtype": "float32"}


def test_record_run_without_physics_records_each_step(tmp_path):
    path = tmp_path / "b.rrd"
    with writer.Recorder(path) as rec:
        env = RecordRun(Boxy(), rec)  # no spec: the class's name, no keyword arguments
        assert env.env_id == "Boxy" and env.env_kwargs == {} and env.model is None
        env.reset(seed=3)
        for a in ([0.5, -0.25], [1.0, 0.0], [0.0, 1.0]):
            env.step(np.array(a, dtype=np.float32))
        env.reset(options={"start": 2})  # no seed: -1; options: flagged and kept as JSON
        env.step(np.array([0.25, 0.5], dtype=np.float32))
        env.reset(seed=0, options={})  # seed 0 is a seed; empty options are none
        env.close()
        env.close()  # closed already: no second episode return
        assert env.episode == -1
    r = read_recording(path)
    assert r.json("/meta/env") == {"env_id": "Boxy", "env_kwargs": {}, "action_space": ENV_JSON}
    assert r.static("/meta/env")["TextDocument:media_type"].to_pylist() == [["text/plain"]]
    for entity in ("/actions", "/metrics/reward", "/metrics/return", "/sensors/observation", "/events/done"):
        assert r.series(entity)[0].tolist() == [0, 1, 2, 3], entity  # the step they were taken at
    actions = r.series("/actions")[1]
    assert actions.tolist() == [[0.5, -0.25], [1, 0], [0, 1], [0.25, 0.5]]
    assert r.series("/metrics/reward")[1].tolist() == [[1.5], [2.5], [3.5], [1.5]]
    assert r.series("/metrics/return")[1].tolist() == [[1.5], [4], [7.5], [1.5]]  # restarts each episode
    obs = r.series("/sensors/observation")[1]
    assert obs.shape == (4, 4) and obs[0].tolist() == [np.float32(0.05), np.float32(-0.025), 1, -1]
    assert obs[3, 2:].tolist() == [1, -1]
    assert r.series("/events/done")[1].tolist() == [[0, 0], [0, 0], [1, 0], [0, 0]]
    # no physics: sim_time is the step, in seconds
    assert r.table("/actions").column("sim_time").cast("int64").to_pylist() == [k * 10**9 for k in range(4)]
    reset_steps, resets = r.series("/events/reset")
    assert reset_steps.tolist() == [0, 3, 4] and resets.tolist() == [[3, 0], [-1, 1], [0, 0]]
    assert r.texts("/events/reset_options") == [(3, '{"start": 2}')]
    ep, ret = r.series("/metrics/episode_return")
    assert ep.tolist() == [0, 1, 2] and ret.tolist() == [[7.5], [1.5], [0]]
    assert not any(e.startswith(("/physics", "/world")) for e in r.entities)
    run = read_env_run(r)
    assert run.resets == {0: (3, None), 3: (None, {"start": 2}), 4: (0, None)} and run.steps == 4
    assert run.qpos is None and run.qvel is None and run.env_kwargs == {}


def test_record_run_names_the_env_as_told_or_by_its_spec(tmp_path):
    with writer.Recorder(tmp_path / "s.rrd") as rec:
        env = RecordRun(gym.make("testbed-tests/Boxy-v0", end=5), rec)
        assert (env.env_id, env.env_kwargs) == ("testbed-tests/Boxy-v0", {"end": 5})
        told = RecordRun(gym.make("testbed-tests/Boxy-v0", end=5), rec, env_id="mine", env_kwargs={})
        assert (told.env_id, told.env_kwargs) == ("mine", {})  # empty keyword arguments win over the spec's
        kw = {"end": 2}
        told = RecordRun(Boxy(), rec, env_kwargs=kw)
        kw["end"] = 9  # a copy is kept
        assert told.env_kwargs == {"end": 2}
    assert read_recording(tmp_path / "s.rrd").json("/meta/env") == {
        "env_id": "Boxy", "env_kwargs": {"end": 2}, "action_space": ENV_JSON}  # the last one logged


def test_space_meta_of_each_kind():
    assert wrapper._space_meta(gym.spaces.Discrete(4, start=1)) == {"type": "Discrete", "n": 4}
    assert wrapper._space_meta(gym.spaces.Box(0, 1, (3, 2), np.int64)) == {"type": "Box", "shape": [3, 2],
                                                                            "dtype": "int64"}
    assert wrapper._space_meta(gym.spaces.MultiBinary(3)) == {"type": "MultiBinary"}


class Swing(gym.Env):
    """The scene's WORLD as an env: the action (0, 1, 2) sets the arm's hinge speed to -1, 0 or 1 and
    steps MuJoCo once. Two moving bodies (the arm and its unnamed child), one joint."""

    action_space = gym.spaces.Discrete(3)
    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)

    def __init__(self):
        self.model = mujoco.MjModel.from_xml_string(WORLD)
        self.data = mujoco.MjData(self.model)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        return np.array([self.data.qpos[0], self.data.qvel[0]]), {}

    def step(self, action):
        self.data.qvel[0] = int(action) - 1
        mujoco.mj_step(self.model, self.data)
        return np.array([self.data.qpos[0], self.data.qvel[0]]), float(self.data.qpos[0]), False, False, {}


for _id, _entry in (("testbed-tests/Boxy-v0", Boxy), ("testbed-tests/Swing-v0", Swing)):
    if _id not in gym.registry:
        gym.register(_id, entry_point=_entry)


def test_record_run_with_physics_poses_and_trajectories(tmp_path):
    path = tmp_path / "w.rrd"
    after = []  # (time, qpos, qvel, the two bodies' xpos and xquat) after each step
    with writer.Recorder(path) as rec:
        env = RecordRun(Swing(), rec)
        d = env.unwrapped.data
        assert env._moving == [1, 2] and env._entities == ["world/bodies/arm", "world/bodies/body2"]
        env.reset()
        start = (d.xpos[1:3].copy(), d.xquat[1:3].copy())
        for episode_steps in ((2,), (), (0, 2)):  # 2 points on the first path, 1 (none drawn), then 3
            if after:
                env.reset()
            for a in episode_steps:
                env.step(a)
                after.append((d.time, d.qpos.copy(), d.qvel.copy(), d.xpos[1:3].copy(), d.xquat[1:3].copy()))
        env.close()
    r = read_recording(path)
    assert r.series("/physics/qpos")[1].tolist() == [q.tolist() for _, q, _, _, _ in after]
    assert r.series("/physics/qpos")[0].tolist() == r.series("/physics/qvel")[0].tolist() == [0, 1, 2]
    assert r.series("/physics/qvel")[1].tolist() == [v.tolist() for _, _, v, _, _ in after]
    assert r.series("/sensors/observation")[1].tolist() == [[q[0], v[0]] for _, q, v, _, _ in after]
    assert r.series("/actions")[1].tolist() == [[2], [0], [2]]
    times = [round(t * 1e9) for t, *_ in after]  # MuJoCo's clock, restarting at each reset
    assert r.table("/actions").column("sim_time").cast("int64").to_pylist() == times and times[0] == times[1]
    for body, entity in enumerate(("/world/bodies/arm", "/world/bodies/body2")):
        idx, trans, quat = r.poses(entity)
        # the reset poses at steps 0, 1, 1; after step k, at k + 1
        assert idx.tolist() == [0, 1, 1, 1, 2, 3]
        assert np.allclose(trans[0], start[0][body], atol=1e-6)
        w, x, y, z = start[1][body]
        assert np.allclose(quat[0], [x, y, z, w], atol=1e-6)
        for i, k in ((4, 1), (5, 2)):  # the rows after steps 1 and 2, alone at their index
            assert np.allclose(trans[i], after[k][3][body], atol=1e-6)
            w, x, y, z = after[k][4][body]
            assert np.allclose(quat[i], [x, y, z, w], atol=1e-6)
        # the reset poses at MuJoCo's time 0, the others at the time after their step
        dt = Swing().model.opt.timestep
        assert np.allclose(sorted(r.table(entity).column("sim_time").cast("int64").to_pylist()),
                           np.array([0, 0, 0, dt, dt, 2 * dt]) * 1e9)
    assert not np.allclose(after[2][4][0], start[1][0])  # the arm turned: its poses tell rows apart
    t = r.table("/world/trajectory")  # the first moving body's path (the arm's hinge, fixed at 0 0 1)
    assert t.column("step").to_pylist() == [1, 3]  # logged at the step its episode ended
    assert t.column("LineStrips3D:strips").to_pylist() == [[[[0, 0, 1]] * 2], [[[0, 0, 1]] * 3]]
    assert np.allclose(t.column("LineStrips3D:radii").to_pylist(), [[0.02], [0.02]])
    assert t.column("LineStrips3D:colors").to_pylist() == [[packed(30, 120, 220, 255)]] * 2
    ep, ret = r.series("/metrics/episode_return")
    assert ep.tolist() == [0, 1, 2] and ret[1].tolist() == [0]


def env_recording(path, *, env=True, actions=(0, 1, 2), options=(), **series):
    """A recording with RecordRun's entities written by hand: ``/meta/env`` (no keyword arguments
    given), ``/actions`` at the given steps, ``/events/reset_options`` as ``(step, text)`` and each
    ``series`` entity (``__`` for ``/``) as ``{step: row}``."""
    with writer.Recorder(path) as rec:
        for k, text in options:
            rec.log("events/reset_options", rr.TextDocument(text), step=k)
        if env:
            rec.static("meta/env", rr.TextDocument('{"env_id": "testbed-tests/Boxy-v0"}'))
        for k in actions:
            rec.scalars("actions", [0.5, -0.5], step=k)
        for entity, rows_ in series.items():
            for k, row in rows_.items():
                rec.scalars(entity.replace("__", "/"), row, step=k)
    return read_recording(path)


def test_read_env_run_takes_the_streams_as_long_as_the_actions(tmp_path):
    r = env_recording(tmp_path / "e.rrd", metrics__reward={0: 1.0, 1: 2.0},  # one short: left out
                      sensors__observation={k: [k, -k] for k in range(4)},  # one long: cut
                      physics__qpos={k: [k] for k in range(3)},  # exactly as long: kept
                      events__reset={0: [-1, 0], 1: [0, 1], 2: [7, 0]},
                      options=((1, '{"a": [1]}'), (2, '{"b": 2}')))  # options at 1 and 2, flagged at 1 only
    run = read_env_run(r)
    assert (run.env_id, run.env_kwargs, run.steps) == ("testbed-tests/Boxy-v0", {}, 3)
    assert run.actions.tolist() == [[0.5, -0.5]] * 3
    assert run.rewards is None and run.done is None and run.qvel is None
    assert run.observations.tolist() == [[0, 0], [1, -1], [2, -2]] and run.qpos.tolist() == [[0], [1], [2]]
    assert run.resets == {0: (None, None), 1: (0, {"a": [1]}), 2: (7, None)}
    r = env_recording(tmp_path / "r.rrd", metrics__reward={k: k + 0.5 for k in range(3)}, events__reset={0: [1, 0]})
    assert read_env_run(r).rewards.tolist() == [0.5, 1.5, 2.5]  # the first column, as a vector


def test_read_env_run_refuses_what_is_no_run(tmp_path):
    for name, kw in (("none", {"env": False}), ("bare", {"actions": ()}), ("noenv", {"env": False, "actions": (0,)})):
        path = tmp_path / f"{name}.rrd"
        with pytest.raises(ValueError, match=re.escape(f"{path}: the recording holds no environment run")):
            read_env_run(env_recording(path, **kw))
    path = tmp_path / "gap.rrd"
    with pytest.raises(ValueError, match=re.escape(f"{path}: the recorded steps are not contiguous")):
        read_env_run(env_recording(path, actions=(0, 2)))
    path = tmp_path / "late.rrd"  # steps 1, 2: as long as 0, 1 but not from 0
    with pytest.raises(ValueError, match=re.escape(f"{path}: the recorded steps are not contiguous")):
        read_env_run(env_recording(path, actions=(1, 2)))
    path = tmp_path / "nostart.rrd"
    with pytest.raises(ValueError, match=re.escape(f"{path}: the recording does not start with a reset")):
        replay(env_recording(path, events__reset={1: [0, 0]}))


def test_replay_re_steps_with_the_recorded_actions_and_resets(tmp_path):
    path = tmp_path / "b.rrd"
    with writer.Recorder(path) as rec:
        env = RecordRun(gym.make("testbed-tests/Boxy-v0", end=2), rec)
        env.reset(seed=1)
        for _ in range(4):
            _, _, term, _, _ = env.step(np.array([0.3, 0.7], dtype=np.float32))  # float32 * 0.1 != float64's
            if term:
                env.reset(options={"any": 1})
        env.close()
    closed = Boxy.closed
    assert replay(read_recording(path)) == ([], 4)  # the resets put k back to 0: the same observations
    assert Boxy.closed == closed + 1  # the replayed env is closed
    bad = tmp_path / "bad.rrd"
    assert rewrite(path, bad, edit_scalar("/metrics/reward", 3, 0, 9.0)) == 1
    [d] = replay(read_recording(bad))[0]
    # rewards are one number a step: no column
    assert (d.entity, d.timeline, d.index, d.column, d.recorded, d.resimulated) == ("/metrics/reward", "step", 3,
                                                                                    None, 9.0, 2.5)
    path = tmp_path / "s.rrd"
    with writer.Recorder(path) as rec:
        env = RecordRun(gym.make("testbed-tests/Swing-v0"), rec)
        env.reset()
        for a in (2, 1, 0):
            env.step(a)
        env.close()
    assert replay(read_recording(path)) == ([], 3)
    bad = tmp_path / "bad-s.rrd"
    assert rewrite(path, bad, edit_scalar("/physics/qvel", 1, 0, 5.0)) == 1
    assert [(d.entity, d.index) for d in replay(read_recording(bad))[0]] == [("/physics/qvel", 1)]
    bare = tmp_path / "bare-s.rrd"  # without its physics: the rest is still compared
    assert rewrite(path, bare, lambda e, _, b: None if e.startswith("/physics") else b) == 2
    assert replay(read_recording(bare)) == ([], 3)


# ---- the reader ---------------------------------------------------------------------------------


def kinds_recording(path):
    """One entity of each kind the reader reads back, with values that tell rows apart."""
    with writer.Recorder(path) as rec:
        rec.static("q", rr.Tensor(np.array([[1, 2], [3, 4]], dtype=np.int32)))  # static and temporal
        for k in range(3):
            rec.log("q", rr.Tensor(np.full((1, 3), k, dtype=np.float32)), step=k)
            rec.log("w", rr.Tensor(np.arange(2, dtype=np.uint8) + k), episode=k)  # temporal only
            rec.log("notes", rr.TextDocument(f"note {k}"), step=2 * k)
        # every kind of timeline at once: the index order is step, episode, sample, others, sim_time
        rec.log("many", rr.Scalars([1.0]), zz=3, sim_time=0.5, sample=2, aa=4, episode=1, step=7)
        rec.log("many", rr.Scalars([2.0, 5.0]), step=8)  # a ragged row: padded with NaN
        rec.columns("c", [1.0, 2.0], step=[0, 1])
        rec.poses("p", [[1, 2, 3]], [[0.6, 0, 0, 0.8]], step=[4])
        rec.log("s", rr.TextDocument("once"), step=0)
        rec.log("s", rr.Scalars([3.0]), step=1)  # a text and a number on one entity
    return read_recording(path)


def test_tensor_static_first_at_an_index_and_the_last(tmp_path):
    path = tmp_path / "k.rrd"
    r = kinds_recording(path)
    assert r.tensor("/q").tolist() == [[1, 2], [3, 4]] and r.tensor("q").dtype == np.int32  # the static one
    assert r.tensor("/q", at=1).tolist() == [[1, 1, 1]] and r.tensor("/q", at=0).dtype == np.float32
    assert r.tensor("/w").tolist() == [2, 3]  # the last of three
    assert r.tensor("/w", at=1).tolist() == [1, 2]  # at the entity's own timeline (episode)
    idx, arrays = r.tensors("/q")
    assert idx.tolist() == [0, 1, 2] and [a.tolist() for a in arrays] == [[[0, 0, 0]], [[1, 1, 1]], [[2, 2, 2]]]
    with pytest.raises(KeyError, match=re.escape(f"/w: no Tensor at episode 3 in {path}")):
        r.tensor("/w", at=3)
    for entity in ("/c", "/nothing"):
        with pytest.raises(KeyError, match=re.escape(f"{entity}: no Tensor in {path}")):
            r.tensor(entity)
        with pytest.raises(KeyError, match=re.escape(f"{entity}: no Tensor rows in {path}")):
            r.tensors(entity)
    with pytest.raises(KeyError, match=re.escape(f"/nothing: no Transform3D in {path}")):
        r.poses("nothing")
    with pytest.raises(KeyError, match=re.escape(f"/c: no Transform3D in {path}")):
        r.poses("/c")
    for entity in ("p", "/nothing"):
        with pytest.raises(KeyError, match=re.escape(f"/{entity.strip('/')}: no Scalars in {path}")):
            r.series(entity)
        with pytest.raises(KeyError, match=re.escape(f"/{entity.strip('/')}: no Scalars in {path}")):
            r.scalars(entity)


def test_texts_components_and_timelines(tmp_path):
    r = kinds_recording(tmp_path / "k.rrd")
    assert r.text("/notes") == "note 2" and r.texts("/notes") == [(0, "note 0"), (2, "note 1"), (4, "note 2")]
    assert r.text("/c") is None and r.texts("/c") == [] and r.texts("/nothing") == []
    assert r.components("/q") == ["Tensor:data"] and r.components("s") == ["Scalars:scalars", "TextDocument:text"]
    assert r.table("/many").column_names[:6] == ["step", "episode", "sample", "aa", "zz", "sim_time"]
    assert r.timeline_of("/many") == "step" and r.timeline_of("/w") == "episode" and r.timeline_of("/x") is None
    steps, v = r.series("/many")
    assert steps.tolist() == [7, 8] and v[1].tolist() == [2, 5] and v[0, 0] == 1 and math.isnan(v[0, 1])
    # each timeline's span over every entity; sim_time in seconds; rerun's wall clock left out
    assert r.timelines == {"step": (0, 8), "episode": (0, 2), "sample": (2, 2), "aa": (4, 4), "zz": (3, 3),
                           "sim_time": (0.5, 0.5)}
    assert r.steps() == 9 and read_recording(tmp_path / "k.rrd").chunks == r.chunks > 0


def test_export_every_kind_with_its_columns(tmp_path):
    import pyarrow.parquet as pq
    r = kinds_recording(tmp_path / "k.rrd")
    out = tmp_path / "a" / "b"  # missing folders are made
    written = r.export(out, csv=True)
    # CSV for number series and poses alone; the tensors and texts are not flat
    assert [p.relative_to(out).as_posix() for p in written] == [
        "c.parquet", "c.csv", "many.parquet", "many.csv", "notes.parquet", "p.parquet", "p.csv", "q.parquet",
        "s.parquet", "s.csv", "w.parquet"]
    p = pq.read_table(out / "p.parquet").to_pydict()
    assert p == {"step": [4], "x": [1], "y": [2], "z": [3], "qx": [pytest.approx(0.6)], "qy": [0], "qz": [0],
                 "qw": [pytest.approx(0.8)]}
    w = pq.read_table(out / "w.parquet")
    assert w.to_pydict() == {"episode": [0, 1, 2], "shape": [[2]] * 3, "values": [[0, 1], [1, 2], [2, 3]]}
    assert w.schema.field("values").type == pa.list_(pa.float64())
    assert pq.read_table(out / "c.parquet").to_pydict() == {"step": [0, 1], "value": [1, 2]}
    assert (out / "c.csv").read_text() == '"step","value"\n0,1\n1,2\n'
    assert r.export(out) == [p for p in written if p.suffix == ".parquet"]  # into a folder that is there: again
    notes = pq.read_table(out / "notes.parquet")
    assert notes.column("step").to_pylist() == [0, 2, 4] and ROW_ID not in notes.column_names
    assert notes.column("TextDocument:text").to_pylist() == [["note 0"], ["note 1"], ["note 2"]]


def test_export_refusals_name_the_folder(tmp_path):
    r = kinds_recording(tmp_path / "k.rrd")
    (tmp_path / "f").write_text("")
    with pytest.raises(ValueError, match=re.escape(f"--export {tmp_path / 'f'}: a file, not a folder")):
        r.export(tmp_path / "f")
    with pytest.raises(ValueError, match=re.escape(f"--export {tmp_path / 'f' / 'x'}: cannot be made "
                                                   "(Not a directory)")):
        r.export(tmp_path / "f" / "x")


def small_rrd(path):
    with writer.Recorder(path) as rec:
        rec.scalars("x", 1.0, step=0)
    data = path.read_bytes()
    starts = _boundaries(data)  # the data messages', then the end message's offset
    return data, starts


def test_scan_names_where_a_file_ends_to_the_byte(tmp_path):
    data, starts = small_rrd(tmp_path / "s.rrd")
    end_msg = starts[-1]
    _, length = struct.unpack_from("<QQ", data, end_msg)
    footer_end = end_msg + 16 + length
    assert footer_end + 32 == len(data)  # the end message's payload, then the 32-byte trailer
    second = starts[1]
    _, length = struct.unpack_from("<QQ", data, second)
    cases = {  # bytes kept: (good, damage)
        3: (0, "the file ends inside its header (byte 3 of 12)"),
        11: (0, "the file ends inside its header (byte 11 of 12)"),
        12: (12, None),
        second: (second, None),
        second + 15: (second, f"the file ends inside a message header (byte {second + 15})"),
        second + 16: (second, f"the file ends inside a message (byte {second + 16} of {second + 16 + length})"),
        end_msg + 16: (end_msg, f"the file ends inside its footer (byte {end_msg + 16} of {footer_end + 32}); every "
                                "data message is there"),
        len(data) - 1: (end_msg, f"the file ends inside its footer (byte {len(data) - 1} of {len(data)}); every data "
                                 "message is there"),
    }
    for n, (good, damage) in cases.items():
        cut = tmp_path / f"c{n}.rrd"
        cut.write_bytes(data[:n])
        assert reader.scan(cut) == reader.Framing(n, good, False, damage), n
    whole = tmp_path / "s.rrd"
    assert reader.scan(whole) == reader.Framing(len(data), len(data), True, None)
    two = tmp_path / "two.rrd"  # two streams, one after the other: read through
    two.write_bytes(data + data)
    assert reader.scan(two) == reader.Framing(2 * len(data), 2 * len(data), True, None)
    more = tmp_path / "more.rrd"
    more.write_bytes(data + b"RR")
    assert reader.scan(more) == reader.Framing(len(data) + 2, end_msg, False, f"unexpected bytes after the footer "
                                                                             f"(bytes {len(data)} to {len(data) + 2})")
    empty = tmp_path / "e.rrd"
    empty.write_bytes(b"")
    assert reader.scan(empty) == reader.Framing(0, 0, False, "the file is empty")
    (tmp_path / "g.rrd").write_bytes(b"RRG" + data[3:])
    assert reader.scan(tmp_path / "g.rrd") is None


def test_read_recording_says_what_is_wrong_with_the_file(tmp_path):
    data, starts = small_rrd(tmp_path / "s.rrd")
    for n, why in ((12, ""), (11, " (the file ends inside its header (byte 11 of 12))")):
        cut = tmp_path / f"c{n}.rrd"
        cut.write_bytes(data[:n])
        with pytest.raises(RecordingError, match="^" + re.escape(f"{cut}: the recording holds no data{why}") + "$"):
            read_recording(cut)
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[:starts[-1] + 16])
    r = read_recording(cut)  # every data message there: all read
    assert r.truncated and not r.complete and r.series("/x")[1].tolist() == [[1]]
    assert r.damage.startswith("the file ends inside its footer")
    whole = read_recording(tmp_path / "s.rrd")
    assert whole.complete and not whole.truncated and whole.damage is None and r.chunks == whole.chunks
    bad = tmp_path / "bad.rrd"  # whole messages, but not rerun's: rerun's reason, without its own "Failed to read"
    bad.write_bytes(data[:12] + struct.pack("<QQ", 1, 5) + b"hello")
    with pytest.raises(RecordingError, match="^" + re.escape(f"{bad}: not a readable rerun recording: Protobuf "
                                                             "error: ")):
        read_recording(bad)
    bad.write_bytes(data[:12] + struct.pack("<QQ", 1, 5) + b"hello" + struct.pack("<QQ", 1, 50))
    with pytest.raises(RecordingError, match="^" + re.escape(
            f"{bad}: not a readable rerun recording: the file ends inside a message (byte 49 of 99), and the part "
            "before is damaged too (Protobuf error: ")):
        read_recording(bad)


def test_unreadable_messages_keep_their_first_line_or_name():
    e = reader._not_readable(Path("/r/x.rrd"), RuntimeError("Failed to read RRD file at /r/x.rrd: bad\nmore"))
    assert str(e) == "/r/x.rrd: not a readable rerun recording: bad"
    assert str(reader._not_readable(Path("/r/x.rrd"), ValueError())) == "/r/x.rrd: not a readable rerun recording: " \
                                                                        "ValueError"


def test_record_run_keeps_what_json_cannot_hold_as_text(tmp_path):
    with writer.Recorder(tmp_path / "j.rrd") as rec:
        env = RecordRun(Boxy(), rec, env_kwargs={"out": tmp_path})
        env.reset(options={"map": tmp_path / "m"})
        env.close()
    r = read_recording(tmp_path / "j.rrd")
    assert r.json("/meta/env")["env_kwargs"] == {"out": str(tmp_path)}
    assert r.texts("/events/reset_options") == [(0, f'{{"map": "{tmp_path / "m"}"}}')]


def test_record_run_steps_before_a_reset_and_fills_its_table(tmp_path):
    # an env without gym's order check may be stepped before any reset: the return starts at 0, no path
    with writer.Recorder(tmp_path / "n.rrd") as rec:
        env = RecordRun(Swing(), rec)
        env.step(1)
        q = env.unwrapped.data.qpos[0]
        env.close()  # no episode began: nothing to close
    r = read_recording(tmp_path / "n.rrd")
    assert r.series("/metrics/return")[1].tolist() == [[q]] and r.series("/physics/qpos")[1].tolist() == [[q]]
    assert "/metrics/episode_return" not in r.entities and "/world/trajectory" not in r.entities
    path = tmp_path / "f.rrd"
    with writer.Recorder(path, flush_seconds=1e9, flush_rows=10**9) as rec:
        env = RecordRun(Boxy(end=10**9), rec)
        for _ in range(4095):
            env.step(np.zeros(2, dtype=np.float32))
        assert on_disk(path, "/actions") == 0
        env.step(np.zeros(2, dtype=np.float32))  # the table's 4096th row: flushed when full
        assert on_disk(path, "/actions") == 4096
        env.step(np.zeros(2, dtype=np.float32))
    assert read_recording(path).series("/metrics/return")[1][:3].tolist() == [[1.5], [4], [7.5]]


class FlatList(Boxy):
    """A flat observation given as a list, not an array."""

    observation_space = gym.spaces.Box(-10, 10, (2,), np.float64)

    def step(self, action):
        obs, *rest = super().step(action)
        return [float(obs[1, 0]), float(obs[1, 1])], *rest


def test_record_run_takes_a_flat_observation_as_a_list(tmp_path):
    with writer.Recorder(tmp_path / "l.rrd") as rec:
        env = RecordRun(FlatList(), rec)
        env.reset()
        env.step(np.zeros(2, dtype=np.float32))
        env.step(np.zeros(2, dtype=np.float32))
    assert read_recording(tmp_path / "l.rrd").series("/sensors/observation")[1].tolist() == [[1, -1], [2, -2]]


def test_a_video_reads_back_as_its_bytes_type_and_frames(tmp_path):
    from sim.video import VideoWriter
    mp4 = tmp_path / "v.mp4"
    with VideoWriter(mp4, fps=2) as v:
        for k in range(3):
            v.write(np.full((16, 16, 3), 80 * k, dtype=np.uint8))
    path = tmp_path / "v.rrd"
    with writer.Recorder(path) as rec:
        assert rec.video("clip", mp4, step=[0, 2, 4]) == 3
        rec.static("still", rr.AssetVideo(path=str(mp4)))  # an asset without frames is no video
        frames = rr.VideoFrameReference.columns_nanos([0, 500_000_000])
        rec.rec.send_columns("loose", indexes=[rr.TimeColumn("step", sequence=[0, 1])], columns=frames)  # nor frames
        rec.static("bare", rr.AssetVideo(contents=mp4.read_bytes()))  # bytes of no named type
        rec.rec.send_columns("bare", indexes=[rr.TimeColumn("episode", sequence=[3, 4])], columns=frames)
    r = read_recording(path)
    data, media, idx, stamps = r.video("/clip")
    assert data == mp4.read_bytes() and media == "video/mp4" and idx.tolist() == [0, 2, 4]
    assert stamps.dtype == np.int64 and stamps.tolist() == [0, 500_000_000, 1_000_000_000]  # at 2 frames a second
    _, media, idx, _ = r.video("/bare")
    assert media == "" and idx.tolist() == [3, 4]  # on its own timeline
    for entity in ("/still", "/loose", "/nothing"):
        with pytest.raises(KeyError, match=re.escape(f"{entity}: no video in {path}")):
            r.video(entity)


def test_export_writes_unions_as_json_text(tmp_path):
    import pyarrow.parquet as pq
    path = tmp_path / "u.rrd"
    with writer.Recorder(path) as rec:  # a bar chart's values are a tensor: a union over element types
        rec.log("bars", rr.BarChart(np.array([1, 2, 3], dtype=np.int16)), step=0)
        rec.log("X/halfX", rr.BarChart(np.array([1.5, 2], dtype=np.float16)), step=1)
    r = read_recording(path)
    assert [p.name for p in r.export(tmp_path / "x")] == ["X__halfX.parquet", "bars.parquet"]  # only / and its ends
    bars = pq.read_table(tmp_path / "x" / "bars.parquet")
    assert bars.to_pydict() == {"step": [0],
                                "BarChart:values": ['[{"shape": [3], "names": null, "buffer": [1, 2, 3]}]']}
    assert bars.schema.field("BarChart:values").type == pa.string()
    assert pq.read_table(tmp_path / "x" / "X__halfX.parquet").column("BarChart:values").to_pylist() == [
        '[{"shape": [2], "names": null, "buffer": [1.5, 2.0]}]']
    assert not reader._has_union(pa.list_(pa.struct([("a", pa.int64())])))
    assert reader._has_union(pa.large_list(pa.struct([("a", pa.dense_union([pa.field("x", pa.int8())]))])))
    assert reader._has_union(pa.list_(pa.dense_union([pa.field("x", pa.int8())]), 2))


def test_a_stream_of_rerun_s_own_properties_holds_no_data(tmp_path):
    path = tmp_path / "p.rrd"
    stream = rr.RecordingStream("testbed", recording_id="r")  # no row logged: only rerun's /__properties
    stream.save(str(path))
    stream.disconnect()
    with pytest.raises(RecordingError, match="^" + re.escape(f"{path}: the recording holds no data") + "$"):
        read_recording(path)
    cut = tmp_path / "c.rrd"
    data = path.read_bytes()
    cut.write_bytes(data[:-1])
    with pytest.raises(RecordingError, match="^" + re.escape(
            f"{cut}: the recording holds no data (the file ends inside its footer (byte {len(data) - 1} of "
            f"{len(data)}); every data message is there)") + "$"):
        read_recording(cut)


def test_copy_prefix_copies_so_many_bytes_in_blocks(tmp_path):
    src = tmp_path / "src"
    src.write_bytes(np.random.default_rng(0).bytes((1 << 22) + 5))
    for n in (1, (1 << 22) + 1, (1 << 22) + 5, (1 << 22) + 99):  # one byte past a 4 MiB block; the file's end
        reader._copy_prefix(src, tmp_path / "dst", n)
        assert (tmp_path / "dst").read_bytes() == src.read_bytes()[:n], n
