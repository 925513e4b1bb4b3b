"""Maze localisation compared: walks, scoring, the UKF and HMM baselines, recovery with KLD, recording."""

import math

import numpy as np
import pytest

import sim  # noqa: F401
from estimation.maze.compare import Track, compare, run_hmm, run_mcl, run_ukf, score
from estimation.maze.mcl import KLD, MCL, Recovery
from estimation.maze.problem import MazeSetup, Walk, open_moves, walk


@pytest.fixture(scope="module")
def labyrinth():
    return MazeSetup("labyrinth")


def _walk(errors, kidnap=None):
    """A walk along x with a track ``errors`` metres off it, sideways."""
    T = len(errors)
    poses = np.column_stack([np.arange(T) + 0.5, np.full(T, 0.5), np.zeros(T)])
    w = Walk(poses, np.ones(T - 1, dtype=np.int64), np.zeros((T, 8)), np.arange(T), kidnap)
    est = poses.copy()
    est[:, 1] += errors
    return w, Track("x", est, 0.0)


def test_score_counts_success_convergence_and_recovery_by_hand():
    err = np.r_[3.0, 2.0, 0.4, 0.1, 0.6, 0.2, 0.3, 0.1, 0.1, 0.2, 0.1, 0.1]
    s = score(*_walk(err), tail=5)
    assert s.success and s.converged == 5  # the 0.6 at step 4 is the last miss
    assert s.rmse == pytest.approx(math.sqrt(np.mean(err[5:] ** 2)))
    assert s.heading == 0.0 and s.recovered is None
    assert not score(*_walk(np.r_[err[:-1], 0.5]), tail=5).success  # half a cell is not within it
    # kidnapped at step 6: converged before it from 5, recovered 2 moves after it
    err_k = np.r_[3.0, 0.1, 0.1, 0.1, 0.1, 0.1, 4.0, 3.0, 0.2, 0.1, 0.1, 0.1]
    k = score(*_walk(err_k, kidnap=6), tail=4, within=3)
    assert k.converged == 1 and k.recovery == 2 and k.recovered and k.success
    assert not score(*_walk(err_k, kidnap=6), tail=4, within=1).recovered  # not within 1 move


def test_open_moves_read_the_walls_from_the_robots_own_ranges():
    import gymnasium as gym
    env = gym.make("testbed/Maze-v0", layout="labyrinth").unwrapped  # exact ranges
    lay = env.layout
    for cell in [(1, 1), (5, 5), (9, 9), (3, 3)]:
        obs, _ = env.reset(seed=0, options={"start": cell})
        truth = [a for a in (1, 2, 3, 4) if lay.step(cell, a) != cell]
        assert open_moves(obs, lay.cell_size) == truth, cell


def test_the_kidnap_carries_the_robot_away_unannounced(labyrinth):
    lay = labyrinth.lay
    for seed in range(40):  # always more than two cells away
        w = walk(labyrinth, steps=3, seed=seed, kidnap=2)
        a, b = lay.free_cells[w.cells[1]], lay.free_cells[w.cells[2]]
        assert abs(a[0] - b[0]) + abs(a[1] - b[1]) > 2, seed
    w = walk(labyrinth, steps=12, seed=3, kidnap=6)
    assert w.actions[5] == 0
    assert np.all(w.actions[np.arange(12) != 5] > 0)
    again = walk(labyrinth, steps=12, seed=3, kidnap=6)
    assert again.poses.tobytes() == w.poses.tobytes() and again.ranges.tobytes() == w.ranges.tobytes()


def test_the_ukf_tracks_a_walk_without_slip():
    setup = MazeSetup("labyrinth", slip=0.0)
    found = [score(w, run_ukf(setup, w)) for w in (walk(setup, steps=25, seed=s) for s in range(3))]
    assert all(s.success for s in found)
    assert max(s.rmse for s in found) < 0.1 and max(s.heading for s in found) < math.radians(6)


def test_mcl_tracks_better_than_the_ukf_with_slip(labyrinth):
    walks = [walk(labyrinth, steps=25, seed=s) for s in range(3)]
    mcl = [score(w, run_mcl(labyrinth, w, n=2000, seed=s, global_=False)) for s, w in enumerate(walks)]
    ukf = [score(w, run_ukf(labyrinth, w)) for w in walks]
    assert all(s.success for s in mcl) and max(s.rmse for s in mcl) < 0.1
    assert sum(s.success for s in ukf) < 3  # a slip throws the one Gaussian off


def test_the_hmm_starts_on_the_known_cell_when_tracking(labyrinth):
    w = walk(labyrinth, steps=5, seed=1)
    tr = run_hmm(labyrinth, w, flip=0.1, start=int(w.cells[0]))
    assert tr.beliefs[0].argmax() == w.cells[0] and tr.beliefs.sum(axis=1) == pytest.approx(np.ones(6))
    assert np.isnan(tr.poses[:, 2]).all()
    lost = run_hmm(labyrinth, w, flip=0.1)
    assert lost.beliefs[0].max() < 0.5  # a uniform prior: many cells share the first reading


def test_recovery_with_kld_adds_the_uniform_share_and_restarts_its_averages(labyrinth):
    walls = labyrinth.walls
    truth = np.array([5.5, walls.layout.rows - 1 - 5 + 0.5, 0.0])
    kld = KLD(min_particles=300, max_particles=4000)
    mcl = MCL(walls, n=400, slip=0.0, init=np.tile(truth, (400, 1)), kld=kld, recovery=Recovery(0.001, 0.5),
              sensor=labyrinth.sensor("beam"), seed=0)
    good = labyrinth.table.expected(np.full(8, truth[0]), np.full(8, truth[1]), np.arange(8) * math.pi / 4)
    for _ in range(4):
        mcl.update(good)
    assert mcl.injected == 0 and mcl.n == 400
    mcl.update(np.full(8, 0.05))  # nothing explains this: w_fast falls under w_slow
    p = mcl.injected / kld.max_particles
    assert mcl.injected > 0 and mcl.n == 400 + mcl.injected
    assert mcl.pf.weights.sum() == pytest.approx(1.0)
    assert mcl.pf.weights[400:].sum() == pytest.approx(p, rel=0.1)  # the uniform part carries p
    assert np.ptp(mcl.pf.particles[400:, :2], axis=0).min() > 3.0
    assert mcl.log_w_slow is None and mcl.log_w_fast is None
    mcl.predict(0)
    assert mcl.n >= kld.min_particles


def test_global_mcl_beats_the_hmm_on_the_same_walks(labyrinth):
    r = compare(labyrinth, ["mcl", "hmm"], range(3), steps=25, global_=True, kidnap=None, particles=None,
                           kld=KLD(min_particles=1000, max_particles=30_000), recovery=None, sensor="beam", flip=0.1)
    mcl, hmm = r.rows()
    assert mcl["success"] == 1.0 and mcl["rmse"] < 0.1 and mcl["particles"] < 5000
    assert hmm["converge_median"] > mcl["converge_median"] + 3, (hmm, mcl)


@pytest.mark.parametrize("layout", ["grid3x3", "labyrinth"])  # no inner walls, and many
def test_the_recorded_cloud_reads_back(tmp_path, layout):
    from estimation.record import read_cloud, read_localization, read_map
    from sim.recording import read_recording
    from testbed import localize

    cfg = localize.LocalizeConfig(layout=layout, steps=4, seeds=1, particles="200", methods=["mcl", "hmm"])
    results, rows, rrd = localize.run(cfg, out=tmp_path, stem="loc")
    result = results["random"]
    rec = read_recording(rrd)
    loc = read_localization(rec)
    assert set(loc["seeds"][0]["poses"]) == {"mcl", "hmm"}
    assert loc["seeds"][0]["truth"] == pytest.approx(result.walks[0].poses, abs=1e-9)
    assert loc["seeds"][0]["poses"]["mcl"] == pytest.approx(result.tracks["mcl"][0].poses, abs=1e-9)
    assert loc["summary"]["mcl"][0] == rows[0]["success"]
    # the last step's cloud, as MCL left it (Arrows2D keep float32)
    kept = []
    run_mcl(cfg.setup(), result.walks[0], n=200, seed=0, global_=False, compass_sd=cfg.compass_sd,
            callback=lambda t, m: kept.append((m.pf.particles.copy(), m.pf.weights.copy())))
    poses, weights = read_cloud(rec, 0, 4)
    assert poses[:, :2] == pytest.approx(kept[4][0][:, :2], abs=1e-5)
    assert np.abs(np.angle(np.exp(1j * (poses[:, 2] - kept[4][0][:, 2])))).max() < 1e-5
    assert weights == pytest.approx(kept[4][1], rel=1e-5)
    assert rrd.with_suffix(".csv").read_text().startswith("method,")
    occupied, cell = read_map(rec)
    assert cell == 1.0 and occupied.tolist() == [[ch == "#" for ch in row] for row in sim.load_layout(layout).grid]


def test_kld_keeps_enough_particles_for_every_bin_it_kept(labyrinth):
    """Candidates come in doubling batches: the count must cover the bins of all of them, not the last batch's."""
    import math as m
    from estimation.maze.mcl import kld_count
    walls = labyrinth.walls
    rng = np.random.default_rng(0)
    # 600 poses over three cells and every heading: a few hundred bins, several batches' worth
    cells = np.array([[1.5, 9.5], [2.5, 9.5], [3.5, 9.5]])
    init = np.column_stack([cells[rng.integers(3, size=600)] + rng.uniform(-0.3, 0.3, (600, 2)),
                            rng.uniform(-m.pi, m.pi, 600)])
    kld = KLD(min_particles=300, max_particles=50_000)
    mcl = MCL(walls, n=600, slip=0.0, init=init, kld=kld, seed=1)
    mcl.predict(0)
    p = mcl.pf.particles
    keys = {(int(np.floor(x / kld.bin_xy)), int(np.floor(y / kld.bin_xy)), int(np.floor((t + m.pi) / kld.bin_yaw)))
            for x, y, t in p}
    assert 600 < mcl.n < kld.max_particles
    assert mcl.n >= kld_count(len(keys), kld.epsilon, kld.z)
