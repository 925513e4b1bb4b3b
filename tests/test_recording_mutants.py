"""sim.recording's scene, diff and writer, checked value by value against hand-worked ones.

The scene is logged into a stand-in recorder (it only calls ``static``), so each archetype's
components are read back exactly: a small model with every drawn geom type, rotations that tell
a matrix from its transpose, colours out of range, unnamed geoms and bodies, and a mesh and a
height field that are not drawn. diff runs on tests/test_diff.py's stand-in recording. The
writer writes real files, read back (with the writer still open, as a killed run leaves them)
to see when rows reach the disk: a full table, so many rows, so long on a clock moved by hand;
and the free-space check at its exact boundary, every error's whole message, the metadata's
text and how a run ended.
"""

import math
import os
import re
import stat
import uuid

import mujoco
import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from test_diff import Rec, rows

import sim.recording.provenance as prov
from sim.recording import read_recording, scene, writer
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
