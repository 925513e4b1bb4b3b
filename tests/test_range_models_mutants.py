"""The range models' edges, checks and hand-worked values: the wall map's pixels and margins, the
field's outer ring and skipped max readings, the range table's grid and angles, the beam model's
mixture at chosen ranges (tests written against mutmut's survivors)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import sim  # noqa: F401
from estimation.maze.range_models import (
    BeamModel,
    LikelihoodField,
    RangeTable,
    WallMap,
    beam_angles,
)
from sim.layouts import load_layout
from sim.range_noise import BeamNoise

# two rows of four 1 m cells, a wall block in the bottom row's second cell: x in [1, 2], y in [0, 1]
STRIP = "S...\n.#.G"


@pytest.fixture(scope="module")
def strip():
    lay = load_layout(STRIP)
    env = gym.make("testbed/Maze-v0", layout=lay).unwrapped
    walls = WallMap(lay)
    return env, walls, RangeTable(env.model, walls, resolution=0.5, n_angles=4)


# --- beam angles and the checks shared by both models ---------------------------------------------

def test_beam_angles_are_evenly_spaced_from_the_heading():
    np.testing.assert_allclose(beam_angles(4), [0.0, math.pi / 2, math.pi, 1.5 * math.pi])
    np.testing.assert_allclose(beam_angles(1), [0.0])


def test_both_models_need_a_beam_and_one_reading_per_beam(strip):
    _, walls, table = strip
    noise = BeamNoise(sigma_hit=0.1, z_max=walls.range_max)
    with pytest.raises(ValueError, match=r"^n_beams must be >= 1, got 0$"):
        LikelihoodField(walls, n_beams=0)
    with pytest.raises(ValueError, match=r"^n_beams must be >= 1, got 0$"):
        BeamModel(table, walls, noise, n_beams=0)
    pose = np.array([[0.5, 1.5, 0.0]])
    for model in (LikelihoodField(walls, n_beams=1), BeamModel(table, walls, noise, n_beams=1)):
        assert np.isfinite(model.logpdf(pose, [1.0])[0])  # one beam is enough
    for model in (LikelihoodField(walls, n_beams=3), BeamModel(table, walls, noise, n_beams=3)):
        with pytest.raises(ValueError, match=r"^z must hold one range per beam, shape \(3,\), got shape \(2,\)$"):
            model.logpdf(pose, [1.0, 1.0])
        with pytest.raises(ValueError, match=r"^z must hold one range per beam, shape \(3,\), got shape \(\)$"):
            model.logpdf(pose, 1.0)
    with pytest.raises(ValueError, match=r"^the beam model needs some noise \(sigma_hit > 0 or a mixture weight\)$"):
        BeamModel(table, walls, BeamNoise(z_max=walls.range_max))


# --- the wall map ---------------------------------------------------------------------------------

def test_the_wall_maps_pixels_divide_a_cell_evenly():
    assert WallMap("grid3x3", resolution=0.3).resolution == pytest.approx(1 / 3)  # round(1 / 0.3) = 3 per cell
    coarse = WallMap("grid3x3", resolution=5.0)  # coarser than a cell: one pixel per cell, not zero
    assert coarse.resolution == 1.0 and coarse.ring == 1 and coarse.occupied.shape == (3, 3)
    walls = WallMap(STRIP, resolution=0.25)
    assert (walls.height, walls.width, walls.ring) == (8, 16, 4)
    block = np.zeros((8, 16), dtype=bool)
    block[4:, 4:8] = True  # the bottom row's second cell; row 0 of the grid is the top
    np.testing.assert_array_equal(walls.occupied, block)
    assert walls.ringed_field.shape == (16, 24) and walls.field.shape == (8, 16)


def test_the_range_limit_is_the_ringed_layouts_diagonal():
    assert WallMap(STRIP).range_max == pytest.approx(math.hypot(4, 6))  # 2 + 2 rows, 4 + 2 columns
    assert WallMap(load_layout(STRIP, cell_size=2.0)).range_max == pytest.approx(2 * math.hypot(4, 6))


def test_distances_count_the_outer_wall_and_the_block():
    walls = WallMap(STRIP)  # 0.05 m pixels
    # (0.5, 1.5) is pixel row 9, column 10: 10 pixel centres below the top wall's last row, 11 right of
    # the left wall's last column (the EDT is between pixel centres): 10 pixels = 0.5 m
    assert walls.distance(np.array([0.5]), np.array([1.5]))[0] == pytest.approx(0.5)
    # (3.9, 0.5): column 78, two pixels from the ring's first column 80 on the right
    assert walls.distance(np.array([3.9]), np.array([0.5]))[0] == pytest.approx(0.1)
    # on the block: 0, and off the map: 0
    assert walls.distance(np.array([1.5]), np.array([0.5]))[0] == 0.0
    assert walls.distance(np.array([-0.5, 4.5, 1.0, 1.0]), np.array([1.0, 1.0, -0.5, 2.5])).tolist() == [0.0] * 4


def test_pixels_at_the_maps_edges_are_on_it_and_beyond_them_clamped_and_off():
    walls = WallMap(STRIP)  # 80 x 40 pixels
    x = np.array([0.0, -1e-9, 3.999, 4.0, 2.0, 2.0, 2.0, 2.0])
    y = np.array([1.0, 1.0, 1.0, 1.0, 0.0, -1e-9, 1.999, 2.0])
    i, on = walls.pixel(x, y)
    assert on.tolist() == [True, False, True, False, True, False, True, False]
    row_of_y1 = 40 - 1 - 20  # y = 1.0 is pixel row 19 (row 0 is the top)
    assert i.tolist() == [row_of_y1 * 80 + 0, row_of_y1 * 80 + 0, row_of_y1 * 80 + 79, row_of_y1 * 80 + 79,
                          39 * 80 + 40, 39 * 80 + 40, 0 * 80 + 40, 0 * 80 + 40]


def test_a_point_is_free_at_exactly_half_the_robots_radius_from_a_wall():
    walls = WallMap(STRIP)
    d = walls.distance(np.array([0.5]), np.array([1.5]))[0]  # 0.5 m, see above
    at = WallMap(STRIP, robot_radius=2 * d)
    assert at.robot_radius == 2 * d and at.free(np.array([0.5]), np.array([1.5]))[0]
    assert not WallMap(STRIP, robot_radius=2 * d + 1e-9).free(np.array([0.5]), np.array([1.5]))[0]
    # with no radius every pixel of the map is free, but a point off the map still is not
    bare = WallMap(STRIP, robot_radius=0.0)
    assert bare.free(np.array([0.01, 1.5, -0.01, 4.01]), np.array([1.0, 0.5, 1.0, 1.0])).tolist() == \
        [True, True, False, False]


def test_sampled_poses_are_in_the_free_cells_inner_sixty_percent():
    walls = WallMap(STRIP)
    with pytest.raises(ValueError, match=r"^n must be >= 0, got -1$"):
        walls.sample_free(-1, 0)
    assert walls.sample_free(0, 0).shape == (0, 3)
    poses = walls.sample_free(4000, np.random.default_rng(7))
    assert poses.shape == (4000, 3)
    cells = {walls.layout.world_to_cell(x, y) for x, y in poses[:, :2]}
    assert cells == set(walls.layout.free_cells)  # all seven free cells, never the block
    frac = poses[:, :2] % 1.0
    assert frac.min() >= 0.2 and frac.max() <= 0.8 and frac.min() < 0.21 and frac.max() > 0.79
    assert poses[:, 2].min() >= -math.pi and poses[:, 2].max() < math.pi and np.ptp(poses[:, 2]) > 6.2
    for col in (0, 1):  # each pose its own offset in x and in y, not one shared by all
        assert frac[:, col].min() < 0.21 and frac[:, col].max() > 0.79 and np.unique(frac[:, col]).size == 4000
    # a Generator is used as it is: the same draws as its seed, and it moves on
    rng = np.random.default_rng(3)
    np.testing.assert_array_equal(walls.sample_free(5, rng), walls.sample_free(5, 3))
    assert not np.array_equal(walls.sample_free(5, rng), walls.sample_free(5, 3))


def test_sampled_poses_scale_with_the_cell_size():
    walls = WallMap(load_layout(STRIP, cell_size=2.0))  # 8 m by 4 m
    poses = walls.sample_free(2000, np.random.default_rng(8))
    assert {walls.layout.world_to_cell(x, y) for x, y in poses[:, :2]} == set(walls.layout.free_cells)
    frac = (poses[:, :2] / 2.0) % 1.0  # within the inner 60% of 2 m cells: 0.4 m to 1.6 m into each
    assert frac.min() >= 0.2 and frac.max() <= 0.8
    assert poses[:, 0].max() > 7.5 and poses[:, 1].max() > 3.5


# --- the likelihood field -------------------------------------------------------------------------

def test_field_defaults_are_nav2s():
    field = LikelihoodField(WallMap("grid3x3"))
    assert (field.z_hit, field.z_rand, field.sigma_hit, len(field.angles)) == (0.5, 0.5, 0.2, 8)


def test_field_weights_and_sigma_are_checked_with_their_names():
    walls = WallMap("grid3x3")
    for kw, msg in (({"z_hit": -0.1}, r"^z_hit must be in \[0, 1\], got -0.1$"),
                    ({"z_hit": 1.5}, r"^z_hit must be in \[0, 1\], got 1.5$"),
                    ({"z_rand": -0.1}, r"^z_rand must be in \[0, 1\], got -0.1$"),
                    ({"z_rand": 1.5}, r"^z_rand must be in \[0, 1\], got 1.5$"),
                    ({"sigma_hit": 0.0}, r"^sigma_hit must be a number > 0, got 0.0$"),
                    ({"sigma_hit": -1.0}, r"^sigma_hit must be a number > 0, got -1.0$"),
                    ({"sigma_hit": math.inf}, r"^sigma_hit must be a number > 0, got inf$"),
                    ({"sigma_hit": math.nan}, r"^sigma_hit must be a number > 0, got nan$")):
        with pytest.raises(ValueError, match=msg):
            LikelihoodField(walls, **kw)
    for z_hit, z_rand in ((0.0, 1.0), (1.0, 0.0)):  # the ends of [0, 1] are allowed
        f = LikelihoodField(walls, z_hit=z_hit, z_rand=z_rand)
        assert (f.z_hit, f.z_rand) == (z_hit, z_rand)
    f = LikelihoodField(walls, sigma_hit=0.3, n_beams=5)
    assert f.sigma_hit == 0.3 and f.z_max == walls.range_max and f.angles.shape == (5,)


def test_field_beam_likelihood_by_hand():
    walls = WallMap("grid3x3")  # z_max = 5 sqrt 2 = 7.0711
    field = LikelihoodField(walls, z_hit=0.6, z_rand=0.3, sigma_hit=0.2)
    # 0.6 exp(-0.125) / (0.2 sqrt(2 pi)) + 0.3 / 7.0711 = 1.05620 + 0.04243 = 1.09862
    assert field.beam_likelihood(np.array(0.1)) == pytest.approx(1.0986223871640912, rel=1e-12)
    # far from any wall only the random term is left: 0.3 / 7.0711
    assert field.beam_likelihood(np.array(5.0)) == pytest.approx(0.3 / (5 * math.sqrt(2)), rel=1e-9)


def test_field_scores_turned_poses_by_the_beams_end_points():
    walls = WallMap("grid3x3")
    field = LikelihoodField(walls, z_hit=0.6, z_rand=0.3, sigma_hit=0.2, n_beams=4)
    x, y, yaw = 0.5, 2.5, math.pi / 6  # top-left cell, turned 30 degrees
    z = np.array([1.2, 0.4, 0.3, 0.35])
    a = yaw + np.arange(4) * math.pi / 2
    ex, ey = x + z * np.cos(a), y + z * np.sin(a)  # all four end points on the map
    want = np.log(field.beam_likelihood(walls.distance(ex, ey))).sum()
    assert field.logpdf(np.array([[x, y, yaw]]), z)[0] == pytest.approx(want, rel=1e-12)
    # each particle its own score: the same readings from the bottom-right cell, facing west
    x2, y2, yaw2 = 2.5, 0.5, math.pi
    a2 = yaw2 + np.arange(4) * math.pi / 2
    want2 = np.log(field.beam_likelihood(walls.distance(x2 + z * np.cos(a2), y2 + z * np.sin(a2)))).sum()
    both = field.logpdf(np.array([[x, y, yaw], [x2, y2, yaw2]]), z)
    assert abs(want2 - want) > 0.5 and both.tolist() == pytest.approx([want, want2], rel=1e-12)


@pytest.mark.parametrize("yaw, reach, ring", [(0.0, 3.475, True), (0.0, 3.525, False),     # east: ring x in [3, 4]
                                              (math.pi, 1.475, True), (math.pi, 1.525, False),  # west: [-1, 0]
                                              (math.pi / 2, 3.475, True), (math.pi / 2, 3.525, False),  # north
                                              (-math.pi / 2, 1.475, True), (-math.pi / 2, 1.525, False)])  # south
def test_a_beam_ending_in_the_outer_ring_is_a_hit_and_beyond_it_random(yaw, reach, ring):
    walls = WallMap("grid3x3")  # 3 m square, its ring one 1 m cell thick
    field = LikelihoodField(walls, z_hit=0.6, z_rand=0.3, sigma_hit=0.2, n_beams=1)
    ll = field.logpdf(np.array([[0.5, 0.5, yaw]]), [reach])[0]
    if ring:  # 2.5 cm inside the ring's far edge: on a wall pixel, d = 0
        assert ll == pytest.approx(math.log(field.beam_likelihood(np.array(0.0))))
    else:  # 2.5 cm beyond it: off the map, z_rand / z_max alone
        assert ll == pytest.approx(math.log(0.3 / walls.range_max))


def test_field_without_random_term_rules_out_beams_beyond_the_ring():
    walls = WallMap("grid3x3")
    field = LikelihoodField(walls, z_hit=1.0, z_rand=0.0, n_beams=1)
    assert field.logpdf(np.array([[0.5, 0.5, 0.0]]), [3.6])[0] == -math.inf
    assert np.isfinite(field.logpdf(np.array([[0.5, 0.5, 0.0]]), [2.5])[0])  # the ring's first pixels


def test_a_reading_exactly_at_max_range_is_skipped_and_just_below_is_scored():
    walls = WallMap("grid3x3")
    field = LikelihoodField(walls, z_hit=0.6, z_rand=0.3, n_beams=2)
    pose = np.array([[0.5, 0.5, 0.0]])
    assert field.logpdf(pose, [walls.range_max, walls.range_max])[0] == 0.0  # nothing said: log 1
    # just below z_max the east beam ends far off the map: z_rand / z_max
    below = np.nextafter(walls.range_max, 0.0)
    assert field.logpdf(pose, [below, walls.range_max])[0] == pytest.approx(math.log(0.3 / walls.range_max))


def test_field_scores_poses_off_the_map_or_in_a_wall_minus_inf():
    walls = WallMap("grid3x3")
    field = LikelihoodField(walls, n_beams=1)
    poses = np.array([[-0.5, 1.5, 0.0], [1.5, 1.5, 0.0], [0.5, 1.5, 0.0]])
    assert field.logpdf(poses, [0.5]).tolist()[:2] == [-math.inf, -math.inf]
    assert np.isfinite(field.logpdf(poses, [0.5])[2])


# --- the range table ------------------------------------------------------------------------------

def test_range_table_checks_its_grid_with_both_values_named(strip):
    env, walls, _ = strip
    for res, n, shown in ((0.0, 180, "0.0 and 180"), (-0.1, 180, "-0.1 and 180"), (math.inf, 180, "inf and 180"),
                          (math.nan, 180, "nan and 180"), (0.1, 0, "0.1 and 0")):
        with pytest.raises(ValueError, match=rf"^resolution must be a number > 0 and n_angles >= 1, got {shown}$"):
            RangeTable(env.model, walls, resolution=res, n_angles=n)
    assert RangeTable(env.model, walls, resolution=0.5, n_angles=1).table.shape == (4, 8, 1)


def test_range_table_grid_and_casts_on_a_strip(strip):
    _, walls, table = strip
    assert (table.nx, table.ny, table.n_angles, table.resolution) == (8, 4, 4, 0.5)
    assert RangeTable(strip[0].model, walls, resolution=0.3, n_angles=2).table.shape == (7, 14, 2)  # ceil(2/.3), ceil(4/.3)
    assert table.cast == (32 - 4) * 4  # the 4 points on the block cast no rays
    # from (0.25, 0.25), beside the block: east 0.75 to it, north 1.75 to the top wall, west and south 0.25
    np.testing.assert_allclose(table.table[0, 0], [0.75, 1.75, 0.25, 0.25], atol=1e-6)
    # from (2.75, 1.25): east 1.25, north 0.75, west 2.75, south 1.25
    np.testing.assert_allclose(table.table[2, 5], [1.25, 0.75, 2.75, 1.25], atol=1e-6)
    np.testing.assert_array_equal(table.table[:2, 2:4], 0.0)  # points on the block
    assert table.levels.dtype == np.uint16 and table.levels.reshape(4, 8, 4)[0, 0].tolist() == [75, 175, 25, 25]
    assert table.n_levels == int(table.levels.max()) + 1
    assert table.table.max() == pytest.approx(3.75)  # along the top row: n_levels 376
    assert table.n_levels == 376


def test_range_table_defaults_are_a_tenth_of_a_metre_and_two_degrees(strip):
    env, walls, _ = strip
    table = RangeTable(env.model, walls)
    assert (table.resolution, table.n_angles, table.nx, table.ny) == (0.1, 180, 40, 20)
    # single precision: 4 bytes an entry, half the memory of doubles on a large maze
    assert table.table.dtype == np.float32 and table.table.nbytes == 40 * 20 * 180 * 4


def test_range_table_grid_scales_with_the_cell_size():
    lay = load_layout(STRIP, cell_size=2.0)  # 8 m by 4 m
    env = gym.make("testbed/Maze-v0", layout=lay).unwrapped
    table = RangeTable(env.model, WallMap(lay), resolution=1.0, n_angles=4)
    assert (table.nx, table.ny) == (8, 4)
    # from (0.5, 0.5), beside the 2 m block at x in [2, 4]: 1.5 m east to it, 3.5 m north to the top wall
    np.testing.assert_allclose(table.table[0, 0, :2], [1.5, 3.5], atol=1e-6)


def test_a_ray_starting_on_a_walls_face_reads_zero_not_a_miss(strip):
    env, walls, _ = strip
    # 2 m points: the one at (1, 1) is the block's top-left corner, free on the map (the cell above it);
    # MuJoCo finds the block at distance 0 along every ray from there, a hit, not a miss at z_max
    table = RangeTable(env.model, walls, resolution=2.0, n_angles=4)
    np.testing.assert_array_equal(table.table[0, 0], 0.0)
    assert table.table[0, 1].tolist() == pytest.approx([1.0, 1.0, 3.0, 1.0])  # from (3, 1)


def test_a_ray_that_meets_nothing_reads_max_range(strip):
    env, walls, _ = strip
    high = RangeTable(env.model, walls, resolution=0.5, n_angles=4, height=10.0)  # above every wall
    free = ~np.zeros((4, 8), dtype=bool)
    free[:2, 2:4] = False
    np.testing.assert_allclose(high.table[free], walls.range_max, rtol=1e-6)
    assert sorted(set(high.levels.tolist())) == [0, 721] and high.n_levels == 722  # 7.2111 m -> 721 cm


def test_range_table_looks_up_the_nearest_angle_and_clamps_points(strip):
    _, _, table = strip  # 4 angles, a quarter turn apart
    q = math.pi / 2
    k = table.flat_index(np.full(6, 0.25), np.full(6, 0.25), np.array([0.49 * q, 0.51 * q, 2 * math.pi, -q,
                                                                        3.4 * q, 3.6 * q]))
    assert (k % 4).tolist() == [0, 1, 0, 3, 3, 0]
    idx = table.flat_index(np.array([2.75, -3.0, 9.0, 3.99]), np.array([1.25, -3.0, 9.0, 0.0]), np.zeros(4))
    assert idx.tolist() == [(2 * 8 + 5) * 4, 0, (3 * 8 + 7) * 4, 7 * 4]
    e = table.expected(np.array([0.25, 2.75]), np.array([0.25, 1.25]), np.array([q, -q]))
    assert e.dtype == np.float64 and e.tolist() == pytest.approx([1.75, 1.25])


# --- the beam model -------------------------------------------------------------------------------

NOISE = {"sigma_hit": 0.1, "p_short": 0.1, "lambda_short": 2.0, "p_max": 0.05, "p_rand": 0.05}


def test_beam_model_by_hand_at_a_table_point(strip):
    _, walls, table = strip
    zm = walls.range_max  # sqrt(52) = 7.2111
    beam = BeamModel(table, walls, BeamNoise(**NOISE, z_max=zm), n_beams=4)
    # at (0.25, 0.25) facing east the expected ranges are 0.75, 1.75, 0.25, 0.25 (E, N, W, S); p_hit 0.8
    #   z = 0.75 = z*: 0.8 / (0.1 sqrt(2 pi)) + 0.1 * 2 e^-1.5 / (1 - e^-1.5) + 0.05 / zm = 3.25592
    #   z = 1.6, z* 1.75: 0.8 N(1.5 sd) + 0.1 * 2 e^-3.2 / (1 - e^-3.5) + 0.05 / zm = 1.05148
    #   z = 0.1, z* 0.25: 0.8 N(1.5 sd) + 0.1 * 2 e^-0.2 / (1 - e^-0.5) + 0.05 / zm = 1.45923
    #   z = zm: the point mass p_max (the hits clipped there are nil) = 0.05
    # log(3.25592 * 1.05148 * 1.45923 * 0.05) = -1.38715
    z = np.array([0.75, 1.6, 0.1, zm])
    assert beam.logpdf(np.array([[0.25, 0.25, 0.0]]), z)[0] == pytest.approx(-1.3871474442644458, rel=1e-9)
    # turned a quarter left, beam k looks where beam k + 1 did: the same readings rolled back
    turned = beam.logpdf(np.array([[0.25, 0.25, math.pi / 2]]), np.roll(z, -1))[0]
    assert turned == pytest.approx(-1.3871474442644458, rel=1e-9)


def test_beam_model_reads_each_particles_own_point(strip):
    _, walls, table = strip
    noise = BeamNoise(**NOISE, z_max=walls.range_max)
    beam = BeamModel(table, walls, noise, n_beams=2)
    poses = np.array([[0.25, 0.25, 0.0], [2.75, 1.25, 0.0], [1.5, 0.5, 0.0], [-0.3, 1.0, 0.0]])
    z = np.array([1.0, 0.8])
    got = beam.logpdf(poses, z)
    # two beams, east and west: (0.25, 0.25) expects 0.75 and 0.25, (2.75, 1.25) 1.25 and 2.75;
    # the block and off the map: -inf
    want = [noise.logpdf(z, np.array([0.75, 0.25])).sum(), noise.logpdf(z, np.array([1.25, 2.75])).sum()]
    assert got[:2].tolist() == pytest.approx(want, rel=1e-9)
    assert got[2:].tolist() == [-math.inf, -math.inf]


def test_one_beams_density_integrates_to_one_over_zero_to_max_range(strip):
    _, walls, table = strip
    zm = walls.range_max
    beam = BeamModel(table, walls, BeamNoise(**NOISE, z_max=zm), n_beams=1)
    pose = np.array([[0.25, 0.25, 0.0]])  # z* = 0.75
    zs = np.linspace(0.0, zm, 3001)[:-1]  # 2.4 mm steps
    dens = np.exp([beam.logpdf(pose, [z])[0] for z in zs])
    mass = np.trapezoid(dens, zs) + math.exp(beam.logpdf(pose, [zm])[0])  # the density, then p_max at z_max
    assert mass == pytest.approx(1.0, abs=2e-3)
