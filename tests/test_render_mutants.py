"""sim/render.py and sim/drawing.py by hand: frame shapes and dtypes, the camera and scene option a
frame is rendered with, the lazy GL context and its closing, and each overlay's pixels at positions
worked out by hand (pixel ``i`` covers ``[i, i+1)``; a pixel is set when its centre is inside)."""


import re
from types import SimpleNamespace

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from sim import drawing
from sim.render import OffscreenRenderer, gl_available

# a red box seen from a named camera above, and a rangefinder (in a body of its own: it ignores its
# own body's geoms) whose ray, drawn by default, crosses the view: frames tell camera and option apart
_XML = """
<mujoco>
  <worldbody>
    <light pos="0 0 3"/>
    <camera name="top" pos="0 0 2" xyaxes="1 0 0 0 1 0"/>
    <geom type="box" size="0.2 0.2 0.2" rgba="1 0 0 1"/>
    <body pos="-0.6 0.1 0.05"><site name="ray" zaxis="1 0 0"/></body>
  </worldbody>
  <sensor><rangefinder site="ray"/></sensor>
</mujoco>
"""


@pytest.fixture
def scene():
    model = mujoco.MjModel.from_xml_string(_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def _direct(model, data, w, h, camera, rays: bool):
    """The frame mujoco.Renderer makes itself, with rangefinder rays on or off."""
    opt = mujoco.MjvOption()
    opt.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = rays
    with mujoco.Renderer(model, h, w) as r:
        r.update_scene(data, camera=camera, scene_option=opt)
        return r.render().copy()


def test_default_frame_is_240_by_320_rgb_uint8(scene, needs_gl):
    model, data = scene
    r = OffscreenRenderer(model)
    assert (r.width, r.height, r.camera) == (320, 240, -1)
    frame = r.render(data)
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    r.close()


def test_frames_are_height_by_width_from_the_named_camera_without_rays(scene, needs_gl):
    model, data = scene
    r = OffscreenRenderer(model, width=48, height=32, camera="top")
    assert r._renderer is None  # no GL context until the first frame
    frame = r.render(data)
    assert frame.shape == (32, 48, 3)
    np.testing.assert_array_equal(frame, _direct(model, data, 48, 32, "top", rays=False))
    # the free camera gives another picture: the camera asked for is the one used
    assert not np.array_equal(frame, _direct(model, data, 48, 32, -1, rays=False))
    r.close()


def test_rangefinder_rays_are_hidden_and_only_they(scene, needs_gl):
    model, data = scene
    r = OffscreenRenderer(model, width=64, height=64, camera="top")
    assert r.option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] == 0
    # every other flag keeps MuJoCo's default
    default = mujoco.MjvOption().flags
    others = [i for i in range(len(default)) if i != mujoco.mjtVisFlag.mjVIS_RANGEFINDER]
    assert list(r.option.flags[others]) == list(default[others])
    frame = r.render(data)
    with_rays = _direct(model, data, 64, 64, "top", rays=True)
    assert not np.array_equal(with_rays, _direct(model, data, 64, 64, "top", rays=False))  # the ray shows
    np.testing.assert_array_equal(frame, _direct(model, data, 64, 64, "top", rays=False))
    r.close()


def test_the_context_is_made_once_and_close_lets_a_new_one_be_made(scene, needs_gl):
    model, data = scene
    r = OffscreenRenderer(model, width=16, height=16, camera="top")
    r.close()  # closing before any frame is harmless
    assert r._renderer is None
    first = r.render(data).copy()
    inner = r._renderer
    assert inner is not None
    r.render(data)
    assert r._renderer is inner  # reused, not remade per frame
    r.close()
    assert r._renderer is None
    r.close()  # twice is harmless too
    np.testing.assert_array_equal(r.render(data), first)  # a fresh context after closing
    r.close()


def _probe() -> bool:
    try:
        mujoco.GLContext(16, 16).free()
        return True
    except Exception:
        return False


def test_gl_available_says_what_a_probe_of_our_own_finds(monkeypatch):
    # not through needs_gl: that asks gl_available itself, and a wrong False would skip the test
    assert gl_available() is _probe()

    def no_gl(*_a, **_k):
        raise RuntimeError("no display")
    monkeypatch.setattr(mujoco, "GLContext", no_gl)
    assert gl_available() is False


# --- drawing: frames are (H, W, 3) uint8; pixel (col, row) has its centre at (col + 0.5, row + 0.5)


def _blank(h=12, w=12):
    return np.zeros((h, w, 3), dtype=np.uint8)


def _set(frame):
    """The (col, row) pixels that are not black."""
    rows, cols = np.nonzero(frame.any(axis=2))
    return set(zip(cols.tolist(), rows.tolist(), strict=True))


def test_hull_is_counter_clockwise_from_the_lowest_corner_without_inner_or_collinear_points():
    pts = np.array([[2, 2], [1, 1], [0, 0], [1, 0], [2, 0], [0, 2]], dtype=float)
    np.testing.assert_array_equal(drawing.hull(pts), [[0, 0], [2, 0], [2, 2], [0, 2]])


def test_disc_takes_the_centres_within_the_radius_boundary_included():
    f = _blank()
    drawing.draw_disc(f, (5.5, 5.5), 2.0, (9, 8, 7))
    # offsets (dx, dy) of pixel centres from the disc's centre with dx² + dy² <= 4: (±2, 0) on the edge
    want = {(5 + dx, 5 + dy) for dx in range(-2, 3) for dy in range(-2, 3) if dx * dx + dy * dy <= 4}
    assert _set(f) == want and len(want) == 13
    assert tuple(f[5, 7]) == (9, 8, 7)


def test_disc_and_shapes_off_the_frame_change_nothing():
    f = _blank()
    drawing.draw_disc(f, (-10, -10), 2.0, (255, 0, 0))
    drawing.draw_disc(f, (30, 5), 2.0, (255, 0, 0))
    drawing.draw_line(f, (20, 20), (30, 30), (255, 0, 0))
    drawing.draw_polygon(f, np.array([[20, 20], [30, 20], [30, 30.0]]), (255, 0, 0))
    drawing.shade_rect(f, 20, 20, 30, 30, (255, 0, 0), 0.5)
    assert not f.any()


def test_disc_clipped_at_the_frame_corner():
    f = _blank(4, 4)
    drawing.draw_disc(f, (0.5, 0.5), 1.0, (1, 1, 1))
    assert _set(f) == {(0, 0), (1, 0), (0, 1)}


def test_ring_keeps_the_band_between_radius_minus_width_and_radius():
    f = _blank()
    drawing.draw_ring(f, (5.5, 5.5), 2.0, (1, 2, 3))  # width 1: 1 <= d² <= 4, the centre left out
    want = {(5 + dx, 5 + dy) for dx in range(-2, 3) for dy in range(-2, 3) if 1 <= dx * dx + dy * dy <= 4}
    assert _set(f) == want and len(want) == 12
    g = _blank()
    drawing.draw_ring(g, (5.5, 5.5), 1.0, (1, 2, 3), width=3.0)  # wider than the radius: a full disc
    assert _set(g) == {(5, 5), (4, 5), (6, 5), (5, 4), (5, 6)}


def test_line_within_half_its_width_of_the_segment_ends_included():
    f = _blank()
    drawing.draw_line(f, (1, 5.5), (8, 5.5), (0, 255, 0))
    # width 1: centres at most 0.5 away, so columns 0 and 8 (0.5 past each end) are in, rows 4 and 6 are not
    assert _set(f) == {(c, 5) for c in range(0, 9)}
    g = _blank()
    drawing.draw_line(g, (1, 5.5), (8, 5.5), (0, 255, 0), width=3.0)
    assert {(c, r) for c in range(0, 10) for r in (4, 5, 6)} - {(9, 4), (9, 6)} == _set(g)


def test_a_diagonal_line_stops_at_its_ends():
    f = _blank()
    drawing.draw_line(f, (0.5, 0.5), (4.5, 4.5), (5, 5, 5))
    # the neighbours of the diagonal are 1/√2 away; (5, 5) lies √2 past the end
    assert _set(f) == {(i, i) for i in range(5)}


def test_a_line_of_one_point_is_a_dot_of_half_a_pixel():
    f = _blank()
    drawing.draw_line(f, (3.5, 3.5), (3.5, 3.5), (5, 5, 5), width=0.2)  # at least half a pixel
    assert _set(f) == {(3, 3)}


def test_polygon_either_way_round_boundary_included():
    sq = np.array([[1.5, 1.5], [3.5, 1.5], [3.5, 3.5], [1.5, 3.5]])
    want = {(c, r) for c in (1, 2, 3) for r in (1, 2, 3)}
    for pts in (sq, sq[::-1]):
        f = _blank()
        drawing.draw_polygon(f, pts, (7, 7, 7))
        assert _set(f) == want
    tri = np.array([[0.5, 0.5], [6.5, 0.5], [0.5, 6.5]])
    f = _blank()
    drawing.draw_polygon(f, tri, (7, 7, 7))
    assert _set(f) == {(c, r) for c in range(7) for r in range(7) if c + r <= 6}
    # its first three points in a line: the orientation is taken as counter-clockwise (in pixel terms)
    g = _blank()
    drawing.draw_polygon(g, np.array([[0.5, 0.5], [3.5, 0.5], [6.5, 0.5], [0.5, 6.5]]), (7, 7, 7))
    assert _set(g) == _set(f)


def test_polygon_of_fewer_than_three_points_draws_nothing():
    f = _blank()
    drawing.draw_polygon(f, np.array([[1.0, 1.0], [5.0, 5.0]]), (7, 7, 7))
    assert not f.any()


def test_rect_inclusive_either_corner_first():
    for args in ((1.5, 1.5, 3.5, 4.5), (3.5, 4.5, 1.5, 1.5)):
        f = _blank()
        drawing.draw_rect(f, *args, (3, 3, 3))
        assert _set(f) == {(c, r) for c in (1, 2, 3) for r in (1, 2, 3, 4)}


def test_shade_rect_blends_rounds_and_clips():
    f = _blank()
    f[:] = 200
    drawing.shade_rect(f, 1.5, 1.5, 2.5, 2.5, (0, 40, 101), 0.5)
    # 0.5·200 + 0.5·(0, 40, 101) = (100, 120, 150.5 -> 150, round half to even)
    assert tuple(f[1, 1]) == (100, 120, 150) and tuple(f[2, 2]) == (100, 120, 150)
    assert tuple(f[0, 0]) == (200, 200, 200) and tuple(f[3, 3]) == (200, 200, 200)
    g = _blank()
    g[:] = 1
    drawing.shade_rect(g, 0.5, 0.5, 0.5, 0.5, (4, 0, 0), 0.375)  # 0.625 + 1.5 = 2.125 -> 2; 0.625 -> 1
    assert tuple(g[0, 0]) == (2, 1, 1)
    h = _blank()
    h[:] = 200
    drawing.shade_rect(h, 0.5, 0.5, 1.5, 0.5, (255, 0, 0), 1.5)  # past 1: clipped to 0..255, not wrapped
    assert tuple(h[0, 0]) == (255, 0, 0) and tuple(h[0, 1]) == (255, 0, 0)
    k = _blank()
    k[:] = 200
    drawing.shade_rect(k, 0.5, 0.5, 5.5, 5.5, (0, 0, 0), -0.5)  # no opacity: nothing
    drawing.shade_rect(k, 0.5, 0.5, 5.5, 5.5, (0, 0, 0), 0.0)
    assert (k == 200).all()


def test_points_are_squares_clipped_later_over_earlier():
    f = _blank(6, 6)
    uv = np.array([[2.7, 3.2], [5.9, 0.0], [6.0, 0.0], [-0.1, 1.0], [1.0, 6.0], [0.0, -0.5]])
    colors = np.arange(18, dtype=np.uint8).reshape(6, 3) + 1
    drawing.draw_points(f, uv, colors)
    assert _set(f) == {(2, 3), (5, 0)}
    assert tuple(f[3, 2]) == (1, 2, 3) and tuple(f[0, 5]) == (4, 5, 6)
    g = _blank(6, 6)
    drawing.draw_points(g, np.array([[2.5, 2.5], [3.5, 3.5]]), np.array([[1, 1, 1], [2, 2, 2]], np.uint8), size=3)
    assert _set(g) == {(c, r) for c in range(1, 5) for r in range(1, 5)} - {(4, 1), (1, 4)}
    # the second covers the first where they overlap (it did not: the squares were drawn offset by
    # offset, so the first square's far corner was written over the second's near one)
    assert tuple(g[2, 2]) == (2, 2, 2) and tuple(g[3, 3]) == (2, 2, 2) and tuple(g[1, 1]) == (1, 1, 1)
    one = _blank(2, 2)
    drawing.draw_points(one, np.array([[1.2, 1.2], [1.7, 1.9]]), np.array([[1, 1, 1], [2, 2, 2]], np.uint8))
    assert tuple(one[1, 1]) == (2, 2, 2)
    h = _blank(6, 6)
    drawing.draw_points(h, np.array([[2.5, 2.5]]), np.array([[1, 1, 1]], np.uint8), size=2)
    assert _set(h) == {(2, 2), (3, 2), (2, 3), (3, 3)}  # an even size grows right and down


def test_weight_colors_blue_to_red_relative_to_the_heaviest():
    got = drawing.weight_colors(np.array([0.0, 1.0, 2.0]))
    # r = 0, 0.5, 1: (40 + 215r, 60 + 40(1 - r), 255(1 - r)); 147.5 and 127.5 round to even
    np.testing.assert_array_equal(got, [[40, 100, 255], [148, 80, 128], [255, 60, 0]])
    assert got.dtype == np.uint8
    np.testing.assert_array_equal(drawing.weight_colors(np.zeros(2)), [[40, 100, 255]] * 2)
    assert drawing.weight_colors(np.array([])).shape == (0, 3)


def _caption(text, w, strip_h, color, background):
    """The strip by hand: pillow's default font at 3/4 of its height, left-centred strip_h / 4 in."""
    from PIL import Image, ImageDraw, ImageFont
    img = Image.new("RGB", (w, strip_h), background)
    font = ImageFont.load_default(size=max(8, int(strip_h * 0.75)))
    ImageDraw.Draw(img).text((max(2, strip_h // 4), strip_h // 2), text, fill=color, font=font, anchor="lm")
    return np.asarray(img, dtype=np.uint8)


def test_text_strip_across_the_top_only():
    f = _blank(280, 120)
    f[:] = 77
    drawing.draw_text(f, "Step 12", color=(255, 255, 0), background=(0, 0, 90))
    # 280 // 14 = 20 rows of caption, the rest untouched
    np.testing.assert_array_equal(f[:20], _caption("Step 12", 120, 20, (255, 255, 0), (0, 0, 90)))
    assert (f[20:] == 77).all()
    assert tuple(f[0, 0]) == (0, 0, 90) and (f[:20] == (255, 255, 0)).all(axis=2).any()
    g = _blank(28, 64)  # a small frame: at least 10 rows, white on black by default
    drawing.draw_text(g, "ab")
    np.testing.assert_array_equal(g[:10], _caption("ab", 64, 10, (255, 255, 255), (0, 0, 0)))
    assert not g[10:].any()
    k = _blank(40, 64)
    drawing.draw_text(k, "xy", height=16)
    np.testing.assert_array_equal(k[:16], _caption("xy", 64, 16, (255, 255, 255), (0, 0, 0)))
    assert not k[16:].any()


def test_text_strip_taller_than_the_frame_is_cut():
    f = _blank(6, 40)
    drawing.draw_text(f, "hi", height=12)
    np.testing.assert_array_equal(f, _caption("hi", 40, 12, (255, 255, 255), (0, 0, 0))[:6])


def test_text_cache_holds_at_most_257_strips_then_starts_over():
    drawing._FONT_CACHE.clear()
    f = _blank(14, 16)
    for i in range(257):
        drawing.draw_text(f, str(i))
    assert len(drawing._FONT_CACHE) == 257
    again = drawing._FONT_CACHE[("0", 16, 10, (255, 255, 255), (0, 0, 0))]
    drawing.draw_text(f, "0")  # cached: the same strip, the cache not cleared
    assert drawing._FONT_CACHE[("0", 16, 10, (255, 255, 255), (0, 0, 0))] is again
    drawing.draw_text(f, "new")
    assert list(drawing._FONT_CACHE) == [("new", 16, 10, (255, 255, 255), (0, 0, 0))]


def test_hull_keeps_a_vertex_barely_outside_and_sorts_by_x_first():
    pts = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, -0.2]], dtype=float)
    np.testing.assert_array_equal(drawing.hull(pts), [[0, 0], [1, -0.2], [2, 0], [2, 2], [0, 2]])
    pts = np.array([[3, 4], [2, 2], [0, 0], [4, 1], [1, 3]], dtype=float)  # (2, 2) inside
    np.testing.assert_array_equal(drawing.hull(pts), [[0, 0], [4, 1], [3, 4], [1, 3]])


def test_ring_off_centre_with_a_wide_hole():
    f = _blank()
    drawing.draw_ring(f, (4.5, 6.5), 3.0, (1, 2, 3))  # width 1: 4 <= d² <= 9, (±2, 0) on the inner edge
    want = {(4 + dx, 6 + dy) for dx in range(-3, 4) for dy in range(-3, 4) if 4 <= dx * dx + dy * dy <= 9}
    assert _set(f) == want and (6, 6) in want


def test_line_short_segment_and_no_extension_past_its_start():
    f = _blank()
    drawing.draw_line(f, (3.5, 3.5), (4.5, 3.5), (5, 5, 5))  # one pixel long: both ends' pixels
    assert _set(f) == {(3, 3), (4, 3)}
    g = _blank()
    # (1, 7)'s centre lies on the line through the ends, √2 before the start: more than half of 2 away
    drawing.draw_line(g, (2.5, 6.5), (6.5, 2.5), (5, 5, 5), width=2.0)
    assert (2, 6) in _set(g) and (1, 7) not in _set(g) and (7, 1) not in _set(g)


def test_polygon_away_from_the_diagonal():
    want = {(c, r) for c in (1, 2, 3) for r in (5, 6, 7)}
    f = _blank()
    drawing.draw_polygon(f, np.array([[1.5, 5.5], [3.5, 5.5], [3.5, 7.5], [1.5, 7.5]]), (7, 7, 7))
    assert _set(f) == want
    g = _blank()
    drawing.draw_polygon(g, np.array([[5.5, 1.5], [8.5, 1.5], [8.5, 3.5], [5.5, 3.5]]), (7, 7, 7))
    assert _set(g) == {(c, r) for c in (5, 6, 7, 8) for r in (1, 2, 3)}


def test_shade_rect_leaves_the_pixels_beside_it():
    f = _blank()
    f[:] = 200
    drawing.shade_rect(f, 1.5, 1.5, 2.5, 2.5, (0, 0, 0), 0.5)
    assert _set(f) == {(c, r) for c in range(12) for r in range(12)}  # nothing black
    assert {(c, r) for c in range(12) for r in range(12) if f[r, c, 0] != 200} == {(1, 1), (2, 1), (1, 2), (2, 2)}


def test_points_at_the_left_edge_in_a_tall_frame_and_repeats_keep_the_last():
    f = _blank(5, 2)
    drawing.draw_points(f, np.array([[0.2, 4.0], [1.5, 0.5], [0.5, 2.5]]), np.full((3, 3), 9, np.uint8))
    assert _set(f) == {(0, 4), (1, 0), (0, 2)}
    g = _blank(6, 6)
    drawing.draw_points(g, np.array([[1, 1], [1.5, 1.5], [4, 4]]), np.array([[1] * 3, [2] * 3, [3] * 3], np.uint8))
    assert tuple(g[1, 1]) == (2, 2, 2) and tuple(g[4, 4]) == (3, 3, 3)


def test_weight_colors_light_weights_and_out_of_range_ones():
    # the heaviest weight is red even below 1; r = 0.3: 104.5 and 178.5 round to even
    np.testing.assert_array_equal(drawing.weight_colors(np.array([0.0, 0.5])), [[40, 100, 255], [255, 60, 0]])
    np.testing.assert_array_equal(drawing.weight_colors(np.array([3.0, 10.0])), [[104, 88, 178], [255, 60, 0]])
    # a negative weight stays a colour: clipped into 0..255, not wrapped
    np.testing.assert_array_equal(drawing.weight_colors(np.array([-1.0, 1.0])), [[0, 140, 255], [255, 60, 0]])


def test_text_strip_of_odd_height_centres_on_the_whole_row():
    f = _blank(20, 64)
    drawing.draw_text(f, "Tg", height=11)
    np.testing.assert_array_equal(f[:11], _caption("Tg", 64, 11, (255, 255, 255), (0, 0, 0)))


# --- video: the camera's projection by hand, the writer's errors and its all-or-nothing file

_CAM_XML = """
<mujoco>
  <worldbody>
    <camera name="down" pos="0 0 2" xyaxes="1 0 0 0 1 0" fovy="90"/>
    <camera name="turned" pos="0 0 2" xyaxes="0 1 0 -1 0 0" fovy="90"/>
    <geom type="plane" size="1 1 0.1"/>
  </worldbody>
</mujoco>
"""


def _projection(camera):
    from sim.video import Projection
    model = mujoco.MjModel.from_xml_string(_CAM_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return Projection(model, data, camera, 64, 48)


def test_projection_by_hand():
    # fovy 90: focal = 0.5 · 48 / tan 45° = 24 pixels; the ground is 2 m below the camera
    proj = _projection("down")
    pts = np.array([[0, 0, 0], [1, 0.5, 0], [1, 0, 1.0]])
    np.testing.assert_allclose(proj(pts), [[32, 24], [32 + 24 / 2, 24 - 24 * 0.5 / 2], [32 + 24, 24]])
    assert proj.scale(np.array([0, 0, 0.0])) == pytest.approx(12) and proj.scale(np.array([0, 0, 1.0])) == pytest.approx(24)
    # a camera turned 90°: its x is the world's y, its y the world's −x; by index as well as by name
    np.testing.assert_allclose(_projection("turned")(np.array([1.0, 0, 0])), [[32, 24 + 24 / 2]])
    np.testing.assert_allclose(_projection(1)(np.array([0, 1.0, 0])), [[32 + 24 / 2, 24]])


def test_writer_refuses_an_unknown_codec_and_names_the_missing_package(monkeypatch, tmp_path):
    from sim import video
    with pytest.raises(video.VideoError, match=re.escape("codec 'vp9': choose from h264, av1")):
        video.VideoWriter(tmp_path / "x.mp4", 5, codec="vp9")
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")

    def missing():
        raise RuntimeError("no ffmpeg")
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", missing)
    msg = 'cannot write MP4 here (no ffmpeg); install the video extra: pip install ".[video]"'
    with pytest.raises(video.VideoError, match=re.escape(msg)):
        video.check_writer(False)
    video.check_writer(True)  # a GIF needs no ffmpeg
    assert not list(tmp_path.iterdir())


def test_gif_appears_only_when_closed_with_its_frame_duration_and_loop(tmp_path):
    from PIL import Image

    from sim import video
    path = tmp_path / "run.gif"
    w = video.VideoWriter(path, 4, gif=True)
    assert w.part == tmp_path / ".run.gif.part.gif"
    for v in (0, 255):
        w.write(np.full((8, 8, 3), v, np.uint8))
    assert w.frames == 2 and not path.exists()
    assert w.close() == path and path.exists() and not w.part.exists()
    with Image.open(path) as im:
        assert im.n_frames == 2 and im.info["duration"] == 250 and im.info["loop"] == 0


def test_a_failed_with_block_leaves_no_file(tmp_path):
    from sim import video
    path = tmp_path / "run.gif"
    with pytest.raises(KeyError), video.VideoWriter(path, 4, gif=True) as w:
        w.write(np.zeros((8, 8, 3), np.uint8))
        raise KeyError("stop")
    assert not list(tmp_path.iterdir())
    with video.VideoWriter(path, 4, gif=True) as w:
        w.write(np.zeros((8, 8, 3), np.uint8))
    assert [p.name for p in tmp_path.iterdir()] == ["run.gif"]


class _Counter(gym.Env):
    """A stand-in MuJoCo env: qpos (t, −t) after step t, reward t."""

    observation_space = action_space = gym.spaces.Discrete(2)

    def __init__(self):
        self.model, self.data, self.t = SimpleNamespace(nq=2), SimpleNamespace(qpos=np.zeros(2)), 0

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return 0, {}

    def step(self, action):
        self.t += 1
        self.data.qpos[:] = (self.t, -self.t)
        return 0, float(self.t), False, False, {}


def test_episode_poses_keeps_the_picked_episodes_with_run_steps_and_returns():
    from sim.video import EpisodePoses
    got = []
    env = EpisodePoses(_Counter(), lambda e: e != 1, lambda *a: got.append(a))
    for steps in (2, 1, 3):
        env.reset()
        for _ in range(steps):
            env.step(0)
    assert [g[0] for g in got] == [0]  # episode 1 not picked; episode 2 still open
    env.finish()
    env.finish()  # handed over once
    (e0, q0, s0, r0), (e2, q2, s2, r2) = got
    assert (e0, r0, e2, r2) == (0, 3.0, 2, 6.0)
    np.testing.assert_array_equal(q0, [[1, -1], [2, -2]])
    np.testing.assert_array_equal(s0, [0, 1])
    np.testing.assert_array_equal(s2, [3, 4, 5])  # the run's step count goes on through episode 1
    assert q2.dtype == np.float64 and s2.dtype == np.int64 and q2.shape == (3, 2)


_BOT_XML = """
<mujoco>
  <visual><global offwidth="32" offheight="32"/></visual>
  <worldbody>
    <camera name="down" pos="0 0 2" xyaxes="1 0 0 0 1 0" fovy="90"/>
    <geom type="plane" size="2 2 0.1" rgba="0 0 1 1"/>
    <body name="bot" pos="0 0 0.1">
      <joint type="slide" axis="1 0 0"/>
      <geom type="cylinder" size="0.25 0.1" rgba="1 0 0 1"/>
      <site name="s"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_scene_draws_a_cylinder_as_disc_ring_and_heading(needs_gl):
    from sim.video import HIDDEN_GROUP, Scene
    model = mujoco.MjModel.from_xml_string(_BOT_XML)
    scene = Scene(model, 64, 48, "down", ["bot"])
    assert (model.vis.global_.offwidth, model.vis.global_.offheight) == (64, 48)  # grown to the frame
    assert list(model.geom_group) == [0, HIDDEN_GROUP] and list(model.site_group) == [HIDDEN_GROUP]
    bg = scene.background()
    assert bg.shape == (48, 64, 3) and not bg.flags.writeable and scene.background() is bg
    assert not (bg[20:28, 28:36] == (255, 0, 0)).all(axis=2).any()  # the bot is not in the background
    frame = scene.composite(np.array([0.0]))
    # the top face is 1.8 m below the camera: 24 / 1.8 px/m, so r = 0.25 · 24 / 1.8 = 3.33 px about (32, 24)
    assert tuple(frame[24, 30]) == (255, 0, 0)  # inside: 1.58 px from the centre
    assert tuple(frame[24, 29]) == (153, 0, 0)  # the ring: 2.55 px out, within 1 px of the edge
    assert tuple(frame[24, 34]) == (76, 0, 0)  # the heading line, along +x
    assert tuple(frame[24, 26]) == tuple(bg[24, 26])  # outside: the background
    moved = scene.composite(np.array([0.5]))  # 0.5 m along x: 6.67 px right
    assert tuple(moved[24, 37]) == (255, 0, 0) and tuple(moved[24, 30]) == tuple(bg[24, 30])
    scene.close()
    assert scene._renderer is None


def test_mp4_h264_in_yuv420p_at_its_frame_rate(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as iio

    from sim import video
    path = tmp_path / "run.mp4"
    with video.VideoWriter(path, 5) as w:
        for v in (0, 128, 255):
            w.write(np.full((16, 24, 3), v, np.uint8))
    reader = iio.get_reader(path, format="FFMPEG")
    meta = reader.get_meta_data()
    assert meta["fps"] == 5 and meta["size"] == (24, 16) and meta["codec"] == "h264"
    assert "yuv420p" in meta["pix_fmt"]
    frames = [f for f in reader]
    reader.close()
    assert len(frames) == 3 and abs(int(frames[1].mean()) - 128) <= 2
    assert [p.name for p in tmp_path.iterdir()] == ["run.mp4"]
