"""Monte Carlo localisation of the maze robot: the motion model, determinism, a small global run."""

import math

import gymnasium as gym
import numpy as np
import pytest

import sim  # noqa: F401
from estimation.maze.mcl import MCL, MotionModel, sample_motion
from estimation.maze.range_models import BeamModel, RangeTable, WallMap
from sim.layouts import EAST, NORTH
from sim.range_noise import BeamNoise

EXACT = MotionModel.exact()


@pytest.fixture(scope="module")
def walls():
    return WallMap("labyrinth")


def test_a_free_move_reaches_the_next_centre_and_a_blocked_one_the_wall(walls):
    rng = np.random.default_rng(0)
    # (5, 5) in the labyrinth: row 5 is "#...#...#.#", so east and west of col 5 are free
    x, y = 5.5, walls.layout.rows - 1 - 5 + 0.5
    p = np.array([[x, y, 0.0]])
    east = sample_motion(p, EAST, rng, walls=walls, slip=0.0, model=EXACT)[0]
    assert east[:2] == pytest.approx([6.5, y]) and east[2] == 0.0  # facing east already: no turn
    north = sample_motion(p, NORTH, rng, walls=walls, slip=0.0, model=EXACT)[0]
    blocked = walls.layout.grid[4][5] == "#"
    expected_y = y + (0.5 - walls.robot_radius if blocked else 1.0)
    share = 0.596 if blocked else 0.999  # a quarter turn from the centre (the table's third bin)
    # blocked, the robot turning left rolls right along the wall: 0.129 m a radian turned
    expected_x = x + (0.129 * share * math.pi / 2 if blocked else 0.0)
    assert north[1] == pytest.approx(expected_y) and north[0] == pytest.approx(expected_x)
    assert north[2] == pytest.approx(share * math.pi / 2)


def test_slip_veers_left_and_right_half_the_time_each(walls):
    rng = np.random.default_rng(1)
    x, y = 5.5, walls.layout.rows - 1 - 5 + 0.5
    p = np.tile([x, y, math.pi / 2], (20_000, 1))
    out = sample_motion(p, NORTH, rng, walls=walls, slip=0.4, model=EXACT)
    dx = np.round(out[:, 0] - x, 6)
    # north as commanded (x unchanged) 60%; veered west (left) or east (right) 20% each
    assert abs(np.mean(dx == 0) - 0.6) < 0.02 and abs(np.mean(dx < 0) - 0.2) < 0.02 and abs(np.mean(dx > 0) - 0.2) < 0.02
    assert sample_motion(p[:3], 0, rng, walls=walls, slip=0.4).tolist() == p[:3].tolist()  # stay: no move


def test_free_space_samples_are_free(walls):
    poses = walls.sample_free(5000, np.random.default_rng(2))
    assert walls.free(poses[:, 0], poses[:, 1]).all()
    assert np.all(np.abs(poses[:, 2]) <= math.pi)


def _run(layout, seed, n, steps=40):
    return _run_with(layout, seed, dict(n=n), steps)


def test_global_localisation_on_the_labyrinth():
    """Small and seeded; the 20-seed figures are in the closing note and the benchmark to come."""
    walls = WallMap("labyrinth")
    start = walls.sample_free(3000, np.random.default_rng(0))
    assert len({(int(x), int(y)) for x, y in start[:, :2]}) > 0.9 * walls.layout.n_free  # it starts lost
    found = 0
    for seed in range(5):
        errors, mcl = _run("labyrinth", seed, 3000)
        found += bool(np.all(errors[-10:] < 0.5))
    assert found >= 4


def test_the_same_seed_gives_the_same_cloud():
    _, a = _run("grid3x3", 3, 500, steps=8)
    _, b = _run("grid3x3", 3, 500, steps=8)
    assert a.pf.particles.tobytes() == b.pf.particles.tobytes()


def test_the_estimate_is_the_heaviest_hypothesis_not_the_mean_between(walls):
    a = np.tile([5.5, 5.5, 0.1], (60, 1))
    b = np.tile([1.5, 1.5, 2.0], (40, 1))
    mcl = MCL(walls, n=100, slip=0.2, init=np.vstack([a, b]), seed=0)
    pose = mcl.pose
    assert pose == pytest.approx([5.5, 5.5, 0.1])
    mcl.pf.weights[:] = np.r_[np.full(60, 0.2 / 60), np.full(40, 0.8 / 40)]
    assert mcl.pose == pytest.approx([1.5, 1.5, 2.0])


def test_kld_count_matches_the_formula_by_hand():
    from estimation.maze.mcl import Z_99, KLD, kld_count, kld_counts
    # k = 2: (1 / 0.1) (1 - 2/9 + sqrt(2/9) 2.3263)^3 = 10 * 1.87448^3 = 65.86 -> 66
    assert kld_count(2) == 66 and kld_count(10) == 217 and kld_count(100) == 1347 and kld_count(1000) == 11060
    assert kld_count(1) == 1 and Z_99 == pytest.approx(2.3263478740408408)
    assert kld_counts(np.array([1, 2, 10, 100, 1000]), 0.05, Z_99).tolist() == [1, 66, 217, 1347, 11060]
    assert kld_count(100, z=0.99) < kld_count(100)  # nav2's raw 0.99 asks for far fewer particles
    with pytest.raises(ValueError, match="min_particles <= max_particles"):
        KLD(min_particles=10, max_particles=5)


def test_kld_uses_fewer_particles_once_the_robot_is_found(walls):
    from estimation.maze.mcl import KLD
    errors, mcl = _run_with("labyrinth", 0, dict(n=20_000, kld=KLD()))
    assert mcl.n < 5000 and np.all(errors[-10:] < 0.5)


def test_recovery_injects_random_poses_when_the_likelihood_falls(walls):
    from estimation.maze.mcl import Recovery
    truth = np.array([5.5, walls.layout.rows - 1 - 5 + 0.5, 0.0])
    mcl = MCL(walls, n=400, slip=0.0, init=np.tile(truth, (400, 1)), recovery=Recovery(0.001, 0.5), seed=0)
    good = np.array([2.5, 0.707, 0.5, 0.707, 0.5, 0.707, 2.5, 0.707])  # what the robot sees at (5, 5)
    for _ in range(5):
        mcl.update(good)
    assert mcl.injected == 0
    mcl.update(np.full(8, 0.05))  # a reading the cloud cannot explain: w_fast drops below w_slow
    assert mcl.injected > 0
    spread = np.ptp(mcl.pf.particles[:, :2], axis=0)
    assert spread.min() > 3.0  # injected poses lie all over the maze


def _run_with(layout, seed, kw, steps=40):
    walls = WallMap(layout)
    env = gym.make("testbed/Maze-v0", layout=layout, slip=0.2, range_sigma_hit=0.05, range_p_short=0.02,
                   range_p_max=0.02, range_p_rand=0.02).unwrapped
    sensor = BeamModel(RangeTable(env.model, walls), walls,
                       BeamNoise(sigma_hit=0.2, p_short=0.05, p_max=0.02, p_rand=0.05, z_max=walls.range_max))
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed, options={"start": env.layout.free_cells[int(rng.integers(env.layout.n_free))]})
    mcl = MCL(walls, slip=0.2, sensor=sensor, seed=seed, **kw)
    mcl.update(obs[5:])
    errors = []
    for _ in range(steps):
        a = int(rng.integers(1, 5))
        obs, *_ = env.step(a)
        mcl.predict(a)
        mcl.update(obs[5:])
        errors.append(math.hypot(*(mcl.pose[:2] - obs[:2])))
    return np.array(errors), mcl


def test_kld_keeps_an_unbiased_share_of_each_hypothesis(walls):
    from estimation.maze.mcl import KLD
    a = np.tile([5.5, 5.5, 0.0], (5000, 1))
    b = np.tile([1.5, 1.5, 0.0], (5000, 1))
    mcl = MCL(walls, n=10_000, slip=0.0, init=np.vstack([a, b]), kld=KLD(min_particles=600, max_particles=10_000),
              seed=0)
    mcl.predict(0)  # stay: the candidates are the resampled set itself, in random order
    share = np.mean(mcl.pf.particles[:, 0] > 5.0)
    assert 600 <= mcl.n < 10_000 and 0.4 < share < 0.6


def test_the_estimates_covariance_is_its_clusters_spread(walls):
    near = np.array([[5.4, 5.5, 0.0], [5.6, 5.5, 0.0], [5.5, 5.3, 0.0], [5.5, 5.7, 0.0]])
    far = np.tile([1.5, 1.5, 0.0], (2, 1))  # another, lighter hypothesis: not in the spread
    mcl = MCL(walls, n=6, slip=0.2, init=np.vstack([near, far]), seed=0)
    pose, cov = mcl.estimate()
    assert pose[:2] == pytest.approx([5.5, 5.5])
    assert cov == pytest.approx(np.diag([0.005, 0.02]))
    assert mcl.cov == pytest.approx(cov) and mcl.pose == pytest.approx(pose)
