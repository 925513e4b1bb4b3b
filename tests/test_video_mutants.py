"""sim/video.py by hand, fast enough to run for every mutant: the files :class:`VideoWriter` writes (each
codec's encoder, settings, size, rate and pixel format, read back from the file), the temporary part's
name, GIFs whatever the file is called, the missing-package messages; an episode handed over before its
first step; the camera's focal length at a field of view other than 90°; and :meth:`Scene.composite`'s drawing of a box, a large cylinder and a
small sphere (the ring's and heading line's widths, the shades, the order of overlapping geoms), and
:meth:`Scene.exact` against :meth:`Scene.background`.

Pixel ``i`` covers ``[i, i+1)``; a pixel is set when its centre is inside. The drawing scenes look
straight down from 1.2 m with ``fovy`` 90° on 80 × 80 frames: focal length 0.5 · 80 / tan 45° = 40 px,
so a point on the plane z = 0.2 (1 m below the camera) at world (x, y) lands at column 40 + 40x,
row 40 − 40y."""

import math
import os
import re
import subprocess
import sys
from types import SimpleNamespace

import gymnasium as gym
import mujoco
import numpy as np
import pytest

# -- writing ---------------------------------------------------------------------------------


def _gradient(n=4, h=32, w=48):
    """Frames with detail for the encoder to lose: colour ramps moving a little each frame."""
    y, x = np.mgrid[0:h, 0:w]
    return [np.stack([(5 * x + 7 * t) % 256, (7 * y) % 256, (3 * (x + y) + 11 * t) % 256], axis=2).astype(np.uint8)
            for t in range(n)]


def _write(path, frames, fps=5, **kw):
    from sim.video import VideoWriter
    with VideoWriter(path, fps, **kw) as w:
        for f in frames:
            w.write(f)
    return path


def _x264_options(path) -> dict:
    """The settings libx264 writes into its stream (an SEI text: ``x264 - core … options: k=v …``)."""
    m = re.search(rb"x264 - core [^\x00]*? options: ([^\x00]*)", path.read_bytes())
    assert m, "no x264 settings in the stream: not encoded by libx264"
    return dict(kv.split("=", 1) for kv in m.group(1).decode().split())


def _read_back(path):
    import imageio.v2 as iio
    reader = iio.get_reader(path, format="FFMPEG")
    meta = reader.get_meta_data()
    frames = [f for f in reader]
    reader.close()
    return meta, frames


def _error(a, b) -> float:
    return float(np.mean([np.abs(x.astype(int) - y.astype(int)).mean() for x, y in zip(a, b, strict=True)]))


def test_h264_is_libx264_veryfast_on_two_threads_at_crf_15_whatever_the_default_encoder(tmp_path, monkeypatch):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    # imageio-ffmpeg picks "the first available H.264 encoder" when none is named (and msmpeg4 for .wmv):
    # the writer names libx264, so another default changes nothing
    monkeypatch.setattr(imageio_ffmpeg._io, "get_first_available_h264_encoder", lambda: "libopenh264")
    opts = _x264_options(_write(tmp_path / "run.mp4", _gradient()))
    # quality 7 is imageio-ffmpeg's crf int((1 − 7/10) · 51) = 15; preset veryfast is x264's subme 2,
    # hexagon motion search, one reference frame and a 10-frame look-ahead (medium: 7, hex, 3, 40)
    assert (opts["rc"], opts["crf"], opts["threads"]) == ("crf", "15.0", "2")
    assert (opts["subme"], opts["me"], opts["ref"], opts["rc_lookahead"]) == ("2", "hex", "1", "10")


def test_quality_sets_x264s_rate_factor_and_the_error_follows(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    frames = _gradient()
    low = _write(tmp_path / "low.mp4", frames, quality=1)
    mid = _write(tmp_path / "mid.mp4", frames)
    top = _write(tmp_path / "top.mp4", frames, quality=10)
    # quality q → crf int((1 − q/10) · 51): 1 → 45; 10 → 0, which x264 codes as constant qp 0 (lossless in YUV)
    assert _x264_options(low)["crf"] == "45.0"
    assert (_x264_options(top)["rc"], _x264_options(top)["qp"]) == ("cqp", "0")
    errs = [_error(_read_back(p)[1], frames) for p in (low, mid, top)]
    assert errs[0] > errs[1] > errs[2]  # the 4:2:0 chroma keeps even qp 0 from reading back exactly
    assert low.stat().st_size < mid.stat().st_size < top.stat().st_size


def test_av1_is_svt_av1_at_preset_12_in_real_time_mode_unresized_at_its_rate(tmp_path, monkeypatch, capfd):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    monkeypatch.delenv("SVT_LOG", raising=False)
    frames = [np.full((16, 24, 3), v, np.uint8) for v in (0, 128, 255)]
    path = _write(tmp_path / "run.mp4", frames, codec="av1")
    assert capfd.readouterr().err == ""  # SVT-AV1 prints its whole configuration unless SVT_LOG says errors only
    assert os.environ["SVT_LOG"] == "1"
    meta, back = _read_back(path)
    # 24 × 16 kept (a macro block of 2: 16 would pad to 32 × 16, 3 to 24 × 18), 5 frames/s, 4:2:0
    assert (meta["codec"], meta["size"], meta["fps"]) == ("av1", (24, 16), 5.0) and "yuv420p" in meta["pix_fmt"]
    assert [round(f.mean()) for f in back] == [0, 128, 255]
    # the same bytes as ffmpeg makes itself with SVT-AV1's fastest preset in its real-time mode (rtc: no
    # look-ahead); the default preset, or the default mode, gives other bytes (one thread either way: here
    # the thread count does not change the bytes, but a machine with more cores should not have to agree)
    raw = b"".join(f.tobytes() for f in frames)
    ref = tmp_path / "ref.mp4"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", "24x16",
                    "-r", "5", "-i", "-", "-c:v", "libsvtav1", "-pix_fmt", "yuv420p", "-preset", "12", "-threads", "1",
                    "-svtav1-params", "lp=1:rtc=1", str(ref)], input=raw, check=True, env={**os.environ, "SVT_LOG": "1"})
    assert path.read_bytes() == ref.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ref.mp4", "run.mp4"]


def test_av1_keeps_an_svt_log_level_already_set(tmp_path, monkeypatch):
    pytest.importorskip("imageio_ffmpeg")
    monkeypatch.setenv("SVT_LOG", "2")
    _write(tmp_path / "run.mp4", [np.zeros((16, 16, 3), np.uint8)], codec="av1")
    assert os.environ["SVT_LOG"] == "2"


def test_a_name_without_suffix_gets_the_formats_own_on_its_part(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    from sim.video import VideoWriter
    frame = np.zeros((8, 8, 3), np.uint8)
    gif = VideoWriter(tmp_path / "anim", 4, gif=True)
    assert gif.part == tmp_path / ".anim.part.gif"
    gif.write(frame)
    gif.close()
    mp4 = VideoWriter(tmp_path / "clip", 4)
    assert mp4.part == tmp_path / ".clip.part.mp4"
    mp4.write(frame)
    mp4.close()
    assert (tmp_path / "anim").read_bytes()[:6] == b"GIF89a" and (tmp_path / "clip").read_bytes()[4:8] == b"ftyp"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["anim", "clip"]


def test_h264_goes_through_ffmpeg_whatever_the_files_name(tmp_path):
    # imageio would not pick its ffmpeg plugin for .mpg by itself; ffmpeg muxes the H.264 as MPEG-PS
    pytest.importorskip("imageio_ffmpeg")
    path = _write(tmp_path / "clip.mpg", [np.full((16, 24, 3), v, np.uint8) for v in (0, 128, 255)])
    meta, back = _read_back(path)
    assert (meta["codec"], meta["size"]) == ("h264", (24, 16)) and [round(f.mean()) for f in back] == [0, 128, 255]


def test_gif_whatever_the_files_name_and_without_ffmpeg(tmp_path, monkeypatch):
    from PIL import Image
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")

    def missing():
        raise RuntimeError("no ffmpeg")
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", missing)  # a GIF needs pillow only
    path = _write(tmp_path / "preview.img", [np.full((8, 8, 3), v, np.uint8) for v in (0, 255)], fps=4, gif=True)
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 2 and im.info["duration"] == 250


def test_a_slide_show_gif_holds_each_frame_its_whole_period(tmp_path):
    from PIL import Image
    # 0.1 frames/s: 1000 / 0.1 = 10 000 ms a frame, 1000 of the GIF's centiseconds (a 0.1% longer one would be 1001)
    path = _write(tmp_path / "slow.gif", [np.full((8, 8, 3), v, np.uint8) for v in (0, 255)], fps=0.1, gif=True)
    with Image.open(path) as im:
        assert im.info["duration"] == 10000


def test_a_with_block_failing_before_the_first_frame_leaves_nothing_and_keeps_its_error(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    from sim.video import VideoWriter
    for name, kw in (("run.mp4", {}), ("run.gif", {"gif": True})):
        with pytest.raises(KeyError, match="stop"), VideoWriter(tmp_path / name, 5, **kw):
            raise KeyError("stop")  # ffmpeg has not made its file yet: the abort finds no part to remove
    assert not list(tmp_path.iterdir())


def test_check_writer_names_gif_when_pillow_is_missing(monkeypatch):
    from sim import video
    monkeypatch.setitem(sys.modules, "PIL", None)  # import PIL then raises ImportError
    with pytest.raises(video.VideoError) as err:
        video.check_writer(True)
    assert re.fullmatch(r'cannot write GIF here \(.*PIL.*\); install the video extra: pip install "\.\[video\]"',
                        str(err.value))


# -- capturing a run ------------------------------------------------------------------------
class _Still(gym.Env):
    """A stand-in MuJoCo env with two joints that never move, reward 1 a step; it keeps the actions."""

    observation_space = action_space = gym.spaces.Discrete(2)

    def __init__(self):
        self.model, self.data = SimpleNamespace(nq=2), SimpleNamespace(qpos=np.zeros(2))
        self.actions = []

    def reset(self, *, seed=None, options=None):
        return 0, {}

    def step(self, action):
        self.actions.append(action)
        return 0, 1.0, False, False, {}


def test_an_episode_picked_and_ended_before_its_first_step_hands_over_empty_typed_arrays():
    from sim.video import EpisodePoses
    got = []
    env = EpisodePoses(_Still(), lambda e: True, lambda *a: got.append(a))
    env.reset()
    env.finish()
    ((e, qpos, steps, ret),) = got
    assert (e, ret) == (0, 0.0)
    assert qpos.shape == (0, 2) and qpos.dtype == np.float64
    assert steps.shape == (0,) and steps.dtype == np.int64  # np.array([]) alone would be float64


def test_episode_poses_hands_each_action_to_the_env():
    from sim.video import EpisodePoses
    inner = _Still()
    env = EpisodePoses(inner, lambda e: False, lambda *a: None)
    env.reset()
    assert env.step(1) == (0, 1.0, False, False, {}) and env.step(0)[1] == 1.0
    assert inner.actions == [1, 0]


# -- the camera ------------------------------------------------------------------------------
def test_projection_at_a_60_degree_field_of_view():
    from sim.video import Projection
    model = mujoco.MjModel.from_xml_string("""
    <mujoco><worldbody><camera name="c" pos="0 0 2" xyaxes="1 0 0 0 1 0" fovy="60"/></worldbody></mujoco>""")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    proj = Projection(model, data, "c", 64, 48)
    # focal = 0.5 · 48 / tan 30° = 24√3 px; a point 1 m right and 0.5 m up, 2 m below: 12√3 and 6√3 px off centre
    assert proj.focal == pytest.approx(24 * math.sqrt(3))
    np.testing.assert_allclose(proj(np.array([1.0, 0.5, 0])), [[32 + 12 * math.sqrt(3), 24 - 6 * math.sqrt(3)]])
    assert proj.scale(np.array([0, 0, 0.0])) == pytest.approx(12 * math.sqrt(3))


# -- drawing ---------------------------------------------------------------------------------
def _scene(bodies: str, moving: list[str], extra: str = ""):
    from sim.video import Scene
    model = mujoco.MjModel.from_xml_string(f"""
    <mujoco>
      <visual><global offwidth="80" offheight="80"/></visual>
      <worldbody>
        <camera name="down" pos="0 0 1.2" xyaxes="1 0 0 0 1 0" fovy="90"/>
        <geom type="plane" size="3 3 0.1" rgba="0 0 0 1"/>
        {bodies}
      </worldbody>{extra}
    </mujoco>""")
    return Scene(model, 80, 80, "down", moving)


# rgba 0.4 0.2 0.8: the disc (102, 51, 204), its ring × 0.6 (61, 31, 122), its heading line × 0.3 (31, 15, 61)
PURPLE, RING, LINE = (102, 51, 204), (61, 31, 122), (31, 15, 61)


def test_a_box_is_its_top_faces_rectangle_and_turns_with_its_body(needs_gl):
    # a box 0.5 × 0.25 m from the origin to (0.5, 0.25), its top at z = 0.2, turning about its centre
    scene = _scene("""<body name="crate" pos="0.25 0.125 0.1"><joint type="hinge" axis="0 0 1"/>
                      <geom type="box" size="0.25 0.125 0.1" rgba="0.4 0.2 0.8 1"/></body>""", ["crate"])
    bg = scene.background()
    frame = scene.composite(np.array([0.0]))
    # the top face: columns 40 + 40 · [0, 0.5] = [40, 60], rows 40 − 40 · [0.25, 0] = [30, 40] (the bottom face,
    # 1.2 m away, is drawn smaller, inside it)
    box = np.zeros((80, 80), bool)
    box[30:40, 40:60] = True
    assert (frame[box] == PURPLE).all()
    np.testing.assert_array_equal(frame[~box], bg[~box])
    # turned 30° anticlockwise: the pixel (56, 31), world (0.4125, 0.2125), is 0.18 m along the box from its
    # centre and 0.01 m across it, inside; its mirror image in the box's axis, (56, 38), is 0.16 m across, outside
    turned = scene.composite(np.array([math.radians(30)]))
    assert tuple(turned[31, 56]) == PURPLE and tuple(turned[38, 56]) == tuple(bg[38, 56])
    scene.close()


def test_a_box_off_centre_shows_the_side_facing_the_camera(needs_gl):
    # a block 0.25 m square from x = 0.5 to 0.75, 0.2 m tall: its top (1 m below the camera) spans columns
    # [60, 70], its bottom (1.2 m below) columns 40 + 40 / 1.2 · [0.5, 0.75] = [56.7, 65]: the polygon of all
    # eight corners reaches 3.3 px left of the top face, over the side wall the camera sees
    scene = _scene("""<body name="block" pos="0.625 0 0.1"><joint type="slide" axis="1 0 0"/>
                      <geom type="box" size="0.125 0.125 0.1" rgba="0.4 0.2 0.8 1"/></body>""", ["block"])
    frame = scene.composite(np.array([0.0]))
    assert tuple(frame[40, 65]) == PURPLE  # the top face
    assert tuple(frame[40, 58]) == PURPLE  # (58.5, 40.5): the side, left of the top face
    assert tuple(frame[40, 55]) == tuple(scene.background()[40, 55])  # left of the bottom's edge too
    scene.close()


def test_a_large_cylinder_ring_and_heading_widths_and_its_shades(needs_gl):
    # radius 0.825 m with its top 1 m below the camera: r = 33 px about (40, 40); the ring r / 10 = 3.3 px wide,
    # the heading line r / 6 = 5.5 px wide from the centre to (73, 40)
    scene = _scene("""<body name="bot" pos="0 0 0.1"><joint type="slide" axis="1 0 0"/>
                      <geom type="cylinder" size="0.825 0.1" rgba="0.4 0.2 0.8 1"/></body>""", ["bot"])
    bg = scene.background()
    frame = scene.composite(np.array([0.0]))
    assert tuple(frame[50, 50]) == PURPLE  # 14.8 px from the centre
    assert tuple(frame[69, 44]) == RING  # (44.5, 69.5): 29.84 px out, within 3.3 px of the edge (not 3)
    assert tuple(frame[71, 40]) == RING  # 31.5 px out: the top face's radius (the middle's would be 33 / 1.1 = 30)
    assert tuple(frame[42, 60]) == LINE  # 2.5 px beside the line: within 2.75 (not 2.36)
    assert tuple(frame[44, 60]) == PURPLE  # 4.5 px beside it
    assert tuple(frame[40, 71]) == LINE  # on the line, 1.5 px short of the rim
    assert tuple(frame[40, 76]) == tuple(bg[40, 76])  # 3.5 px past the rim: neither line nor disc
    assert tuple(frame[74, 44]) == tuple(bg[74, 44])  # 34.8 px out
    scene.close()


def test_a_small_sphere_has_a_ring_and_a_heading_line_one_pixel_wide(needs_gl):
    # radius 0.1 m at (−0.75, 0.76875), its top 1 m below the camera: r = 4 px about (10, 9.25); the ring
    # max(1, 0.4) = 1 px wide (not 2), the heading line max(1, 0.67) = 1 px wide (not 2) to (14, 9.25)
    scene = _scene("""<body name="ball" pos="-0.75 0.76875 0.1"><joint type="slide" axis="1 0 0"/>
                      <geom type="sphere" size="0.1" rgba="0.4 0.2 0.8 1"/></body>""", ["ball"])
    frame = scene.composite(np.array([0.0]))
    assert tuple(frame[11, 11]) == PURPLE  # (11.5, 11.5): 2.70 px out
    assert tuple(frame[11, 12]) == RING  # (12.5, 11.5): 3.36 px out
    assert tuple(frame[9, 12]) == LINE  # 0.25 px off the line
    assert tuple(frame[8, 12]) == PURPLE  # 0.75 px off it: beyond half of 1 px (not of 2)
    assert tuple(frame[9, 15]) == tuple(scene.background()[9, 15])  # 1.5 px past the line's end
    scene.close()


def test_the_geom_with_the_higher_top_is_drawn_over_whatever_their_order_and_under_goes_beneath(needs_gl):
    # a green mast from the ground to 4 cm above a chassis that hovers from 0.05 to 0.2 m, listed first: its top
    # is the higher, so it is drawn last (though its bottom is the lower)
    scene = _scene("""<body name="bot" pos="0 0 0"><joint type="slide" axis="1 0 0"/>
                        <geom type="box" pos="0 -0.3 0.12" size="0.05 0.05 0.12" rgba="0 1 0 1"/>
                        <geom type="cylinder" pos="0 0 0.125" size="0.5 0.075" rgba="0.4 0.2 0.8 1"/></body>""", ["bot"])
    marks = []

    def under(frame):
        marks.append(frame)
        frame[40:50, 20:30] = (0, 0, 255)  # beneath the chassis: hidden where it is drawn
        frame[0:2, 0:2] = (0, 0, 255)  # beyond it: kept

    frame = scene.composite(np.array([0.0]), under)
    assert marks and marks[0] is frame
    # the mast's top, 0.96 m below the camera, is 0.05 · 40 / 0.96 = 2.08 px either side of (40, 40 + 12.5)
    assert tuple(frame[52, 40]) == (0, 255, 0)
    assert tuple(frame[45, 25]) == PURPLE and tuple(frame[0, 0]) == (0, 0, 255)
    assert tuple(scene.background()[0, 0]) != (0, 0, 255)  # drawn on a copy
    scene.close()


def test_an_over_bright_colour_is_clipped_at_255(needs_gl):
    # MuJoCo takes an rgba above 1: red 1.5 · 255 = 382 is drawn as 255
    scene = _scene("""<body name="crate" pos="0.25 0.125 0.1"><joint type="slide" axis="1 0 0"/>
                      <geom type="box" size="0.25 0.125 0.1" rgba="1.5 0.2 0.8 1"/></body>""", ["crate"])
    assert tuple(scene.composite(np.array([0.0]))[35, 50]) == (255, 51, 204)
    scene.close()


def test_the_background_leaves_out_rangefinder_rays(needs_gl):
    # a fixed rangefinder 5 cm above the ground looking along +x at a fixed box: MuJoCo draws its ray by default
    scene = _scene("""<body pos="-0.6 0.1 0.05"><site name="ray" zaxis="1 0 0"/></body>
                      <geom type="box" pos="0.5 0 0.1" size="0.1 0.4 0.1" rgba="1 1 1 1"/>
                      <body name="bot" pos="0 -0.6 0.1"><joint type="slide" axis="1 0 0"/>
                        <geom type="sphere" size="0.05"/></body>""", ["bot"],
                   extra='<sensor><rangefinder site="ray"/></sensor>')
    bg = scene.background().copy()
    scene.close()
    frames = []
    for rays in (False, True):
        opt = mujoco.MjvOption()
        opt.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = rays
        with mujoco.Renderer(scene.model, 80, 80) as r:
            r.update_scene(scene.data, camera="down", scene_option=opt)
            frames.append(r.render().copy())
    assert (frames[0] != frames[1]).any()  # the ray is in view
    np.testing.assert_array_equal(bg, frames[0])


def test_exact_renders_the_moving_bodies_where_qpos_puts_them_without_their_sites(needs_gl):
    # a red cylinder with a big green site on top; the background has neither
    scene = _scene("""<body name="bot" pos="0 0 0.1"><joint type="slide" axis="1 0 0"/>
                        <geom type="cylinder" size="0.2 0.1" rgba="1 0 0 1"/>
                        <site type="sphere" pos="0 0 0.15" size="0.1" rgba="0 1 0 1"/></body>""", ["bot"])
    bg = scene.background().astype(int)
    exact = scene.exact(np.array([0.5])).astype(int)

    def red(img):
        return (img[:, :, 0] > 100) & (img[:, :, 0] > 3 * img[:, :, 1:].max(axis=2))

    # at x = 0.5 the top face, 8 px in radius, is about column 40 + 20 = 60; the origin is bare again
    assert red(exact)[36:45, 56:65].all() and not red(bg).any()
    assert not red(exact)[:, :50].any() and (exact[40, 40] == bg[40, 40]).all()
    assert not ((exact[:, :, 1] > 2 * exact[:, :, 0]) & (exact[:, :, 1] > 60)).any()  # no green site
    scene.close()
