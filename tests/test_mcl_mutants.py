"""MCL's checks, its motion model at another cell size, KLD's bins and recovery's mixture,
worked by hand (the mutation triage of estimation/maze/mcl.py)."""

import math
import re

import numpy as np
import pytest

from estimation.maze.mcl import KLD, MCL, MotionModel, Recovery, kld_count, measure_turns, sample_motion
from estimation.maze.range_models import WallMap
from sim.layouts import EAST, load_layout

EXACT = MotionModel.exact()


@pytest.fixture(scope="module")
def walls():
    return WallMap("labyrinth")


def test_kld_and_recovery_refuse_their_edges_with_the_message():
    for kw, msg in (({"epsilon": 1.0}, "got 1.0, 0.99"), ({"quantile": 0.5}, "got 0.05, 0.5"),
                    ({"epsilon": 0.0}, "got 0.0, 0.99")):
        with pytest.raises(ValueError, match=r"^KLD epsilon must be in \(0, 1\) and quantile in \(0.5, 1\), "
                                             + msg.replace(".", r"\.") + "$"):
            KLD(**kw)
    assert KLD(min_particles=1, max_particles=1).min_particles == 1
    for slow, fast in ((0.0, 0.1), (0.1, 0.1), (0.1, 1.5)):
        with pytest.raises(ValueError, match=f"^recovery needs 0 < alpha_slow < alpha_fast <= 1, got {slow}, {fast}$"):
            Recovery(slow, fast)
    assert Recovery(0.5, 1.0).alpha_fast == 1.0


def test_the_exact_motion_model_has_no_spread_at_all():
    m = MotionModel.exact()
    assert (m.alpha1, m.alpha2, m.alpha3, m.alpha4, m.position_sd, m.blocked_position_sd, m.turn_sd_min) == (0,) * 7
    assert np.asarray(m.turn_sd).shape == (4, 5) and not np.asarray(m.turn_sd).any()
    assert m.turn_share == MotionModel().turn_share  # the mean move kept


def test_a_move_at_a_2_m_cell_size_reaches_the_next_centre():
    big = WallMap(load_layout("grid3x3", cell_size=2.0))
    x, y = big.layout.cell_to_world((1, 1))
    out = sample_motion(np.array([[x, y, 0.0]]), EAST, np.random.default_rng(0), walls=big, slip=0.0, model=EXACT)
    assert out[0, :2].tolist() == pytest.approx([x + 2.0, y])


class _Servo:
    """A stand-in Maze-v0 of 2 m cells whose robot sits at ``(x, y)`` (a cell's centre by default),
    moves to the other of two cells every move, and turns 0.8 of each commanded turn; every
    ``end_every``-th move ends an episode (None: never)."""

    def __init__(self, x=1.0, y=1.0, end_every=3):
        self.x, self.y, self.yaw, self.t, self.cell, self.end_every = x, y, 0.0, 0, (0, 0), end_every

        class unwrapped:  # noqa: N801
            class layout:  # noqa: N801
                cell_size = 2.0
        self.unwrapped = unwrapped

    def _obs(self):
        return np.array([self.x, self.y, 0, 0, self.yaw])

    def reset(self, seed=None):
        self.yaw = 0.0
        return self._obs(), {"cell": self.cell}

    def step(self, a):
        self.t += 1
        heading = {1: math.pi / 2, 2: 0.0, 3: -math.pi / 2, 4: math.pi}[a]
        turn = (heading - self.yaw + math.pi) % (2 * math.pi) - math.pi
        self.yaw = (self.yaw + 0.8 * turn + math.pi) % (2 * math.pi) - math.pi
        self.cell = (0, 1) if self.cell == (0, 0) else (0, 0)
        ended = self.end_every is not None and self.t % self.end_every == 0
        return self._obs(), 0.0, ended, False, {"cell": self.cell, "move": a}


def test_measure_turns_finds_the_centre_at_any_cell_size_and_skips_episode_ends():
    _, _, count = measure_turns(_Servo(), moves=300, seed=0)
    assert count.sum() == 200  # every third move ended an episode
    assert count[1:].sum() == 0  # (1, 1) is the centre of a 2 m cell: never off it
    off = measure_turns(_Servo(1.5, 1.0), moves=30, seed=0)[2]
    assert off[0].sum() == 0 and off[1].sum() == 20  # 0.5 m off the centre


def test_measure_turns_takes_the_least_squares_slope_by_hand():
    share, sd, count = measure_turns(_Servo(end_every=None), moves=300, seed=0)
    for k, j in np.argwhere(count > 0):
        assert share[k, j] == pytest.approx(0.8) and sd[k, j] == pytest.approx(0.0, abs=1e-12)
    assert count[2:].sum() == 0 and count.sum() == 300  # never blocked: the cell always changes


def test_mcl_checks_its_start_and_starts_with_nothing_injected(walls):
    for init, shape in ((np.zeros((0, 3)), "(0, 3)"), (np.zeros(3), "(3,)")):
        with pytest.raises(ValueError, match=rf"^init must be an \(N, 3\) array of poses with N >= 1, got shape "
                                             rf"{re.escape(shape)}$"):
            MCL(walls, n=10, slip=0.2, init=init)
    x, y = walls.layout.cell_to_world((5, 5))
    mcl = MCL(walls, n=5, slip=0.0, init=np.tile([x, y, 0.0], (5, 1)), motion=EXACT, seed=0)
    assert mcl.injected == 0
    belief = mcl.cell_belief()  # the cell lookup made when first needed
    assert belief[walls.layout.cell_index((5, 5))] == pytest.approx(1.0) and belief.sum() == pytest.approx(1.0)
    mcl.predict(EAST)  # with the exact model it was given: all five at the next centre
    assert mcl.pf.particles[:, :2].tolist() == [list(walls.layout.cell_to_world((5, 6)))] * 5


def test_kld_counts_the_yaw_bins_of_a_cloud_by_hand(walls):
    # 5 poses at one point, their yaws in 5 different 10° bins: once all 5 bins are drawn KLD
    # needs kld_count(5) = 134 draws (ε = 0.05, z = Φ⁻¹(0.99)) and stops there; min_particles = 2
    # keeps it from stopping at its first draw (1 bin, kld_count(1) = 1)
    x, y = walls.layout.cell_to_world((5, 5))
    yaws = np.radians([-175.0, -95.0, 5.0, 85.0, 175.0])
    init = np.column_stack([np.full(5, x), np.full(5, y), yaws])
    mcl = MCL(walls, n=5, slip=0.0, init=init, motion=EXACT, kld=KLD(min_particles=2, max_particles=5000), seed=0)
    mcl.predict(0)
    assert mcl.n == kld_count(5) == 134
    spread = MCL(walls, n=20_000, slip=0.2, kld=KLD(min_particles=100, max_particles=20_000), seed=0)
    spread.predict(0)  # a lost cloud occupies thousands of bins: far more than the least count
    assert spread.n > 5000


def test_recovery_with_kld_mixes_in_uniform_poses_with_weight_p(walls):
    truth = np.array([5.5, walls.layout.rows - 1 - 5 + 0.5, 0.0])
    kld = KLD(min_particles=100, max_particles=2000)
    mcl = MCL(walls, n=400, slip=0.0, init=np.tile(truth, (400, 1)), kld=kld, recovery=Recovery(0.001, 0.5), seed=0)
    good = np.array([2.5, 0.707, 0.5, 0.707, 0.5, 0.707, 2.5, 0.707])  # what the robot sees at (5, 5)
    for _ in range(5):
        mcl.update(good)
    assert mcl.injected == 0 and mcl.n == 400
    mcl.update(np.full(8, 0.05))  # w_fast falls below w_slow: p = 1 - w_fast / w_slow
    m = mcl.injected
    assert m > 0 and mcl.n == 400 + m
    w = mcl.pf.weights
    p = float(w[400:].sum())
    assert w.sum() == pytest.approx(1.0) and np.allclose(w[400:], p / m)  # p spread evenly over the m poses
    assert abs(m / kld.max_particles - p) < 4 * math.sqrt(p * (1 - p) / kld.max_particles) + 1e-9  # m ~ B(2000, p)
    assert np.ptp(mcl.pf.particles[400:, :2], axis=0).min() > 3.0  # uniform over the maze


def test_the_estimate_is_the_heaviest_cells_cluster_within_half_a_cell(walls):
    x, y = walls.layout.cell_to_world((5, 5))
    # A: 60 poses of weight 0.01 in (5, 5); B: 4 of weight 0.1 one cell north, at the same yaw;
    # C: one pose exactly half a cell east of A, weight 1e-6 (not "within" half a cell)
    a = np.tile([x, y, 0.1], (60, 1))
    b = np.tile([x, y + 1.0, 0.1], (4, 1))
    c = np.array([[x + 0.5, y, 0.1]])
    mcl = MCL(walls, n=65, slip=0.2, init=np.vstack([a, b, c]), seed=0)
    w = np.r_[np.full(60, 0.01), np.full(4, 0.1), 1e-6]
    mcl.pf.weights[:] = w / w.sum()
    assert mcl.pose.tolist() == pytest.approx([x, y, 0.1], abs=1e-12)


def test_the_cell_belief_counts_free_cells_only_at_any_cell_size():
    big = WallMap(load_layout("grid3x3", cell_size=2.0))
    lay = big.layout
    x, y = lay.cell_to_world((2, 1))
    # one pose in cell (2, 1); one west of the map in a row it has; one north of it in a column it has
    init = np.array([[x, y, 0.0], [-3.0, y, 0.0], [x, 100.0, 0.0]])
    mcl = MCL(big, n=3, slip=0.0, init=init, seed=0)
    mcl.pf.weights[:] = [0.5, 0.25, 0.25]
    belief = mcl.cell_belief()
    assert belief[lay.cell_index((2, 1))] == pytest.approx(0.5) and belief.sum() == pytest.approx(0.5)


def test_the_estimates_cluster_is_half_a_cell_wide_at_2_m_cells():
    big = WallMap(load_layout("grid3x3", cell_size=2.0))
    x, y = big.layout.cell_to_world((1, 1))
    # 10 poses of weight 0.09 at the centre and one of weight 0.1 0.8 m east, inside half a 2 m cell:
    # the mean is x + 0.1 · 0.8 = x + 0.08 (at 1 m cells' half width, 0.5 m, it would be left out)
    init = np.vstack([np.tile([x, y, 0.0], (10, 1)), [[x + 0.8, y, 0.0]]])
    mcl = MCL(big, n=11, slip=0.0, init=init, seed=0)
    mcl.pf.weights[:] = np.r_[np.full(10, 0.09), 0.1]
    assert mcl.pose[:2].tolist() == pytest.approx([x + 0.08, y], abs=1e-12)
