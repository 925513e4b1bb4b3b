"""The second mutation triage of estimation/maze/mcl.py (the slide, _random_moves, the compass):
the slip's exact left/right thresholds, blocked moves at 2 m cells, the centred boundary,
_random_moves' seeding, MCL's start checks, the compass draw's sign, and recovery's branches,
each worked by hand from seeded draws replayed in the test. Cell (5, 5) of the labyrinth, centre
(5.5, 5.5), has walls north and west only."""

import math
import warnings
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from estimation.maze.mcl import (
    KLD,
    MCL,
    MotionModel,
    Recovery,
    _random_moves,
    measure_slides,
    measure_turns,
    sample_motion,
)
from estimation.maze.range_models import WallMap
from sim.layouts import HEADINGS, load_layout

EXACT = MotionModel.exact()
NORTH, EAST, SOUTH, WEST = 1, 2, 3, 4
X, Y = 5.5, 5.5


@pytest.fixture
def walls():
    return WallMap("labyrinth")


def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# -- sample_motion ------------------------------------------------------------------------------

def _south(walls, slip, n=1, seed=2):
    """Commanded south from (5, 5)'s centre facing south: straight on reaches (5.5, 4.5); the left
    veer (east) reaches (6.5, 5.5); the right veer (west) is blocked and ends at x = 5.3."""
    pose = np.tile([X, Y, -math.pi / 2], (n, 1))
    return sample_motion(pose, SOUTH, np.random.default_rng(seed), walls=walls, slip=slip, model=EXACT)


def test_the_slip_veers_left_below_half_the_slip_and_right_below_the_slip(walls):
    u = np.random.default_rng(1).random(8)  # sample_motion's first draw: 0.512 0.950 0.144 0.949 0.312 ...
    out = _south(walls, slip=1.0, n=8, seed=1)
    left = u < 0.5
    assert left.tolist() == [False, False, True, False, True, True, False, True]
    assert np.allclose(out[left, :2], [X + 1.0, Y])  # veered left of south: east, free
    assert np.allclose(out[~left, 0], X - 0.2)  # veered right of south: west, against the wall


def test_the_slip_thresholds_are_strict(walls):
    u0 = np.random.default_rng(2).random()  # 0.2616...: the draw of the one particle
    assert u0 == pytest.approx(0.2616121342493164)
    # slip = 2 u0: u0 is exactly slip / 2, not below it: the right veer (west, blocked), not the left
    assert _south(walls, slip=2 * u0)[0, 0] == pytest.approx(X - 0.2)
    # slip = u0: u0 is not below the slip: no veer, straight south to the next centre
    assert _south(walls, slip=u0)[0, :2] == pytest.approx([X, Y - 1.0])
    # just above the draw each threshold takes it
    assert _south(walls, slip=2 * u0 + 1e-9)[0, :2] == pytest.approx([X + 1.0, Y])
    assert _south(walls, slip=u0 + 1e-9)[0, 0] == pytest.approx(X - 0.2)


def test_a_blocked_move_at_2_m_cells_ends_against_the_wall():
    big = WallMap(load_layout("grid3x3", cell_size=2.0))  # (1, 1) is a wall
    x, y = big.layout.cell_to_world((0, 1))
    assert (x, y) == (3.0, 5.0)
    out = sample_motion(np.array([[x, y, -math.pi / 2]]), SOUTH, np.random.default_rng(0), walls=big, slip=0.0,
                        model=EXACT)
    assert out[0].tolist() == pytest.approx([3.0, 5.0 - (1.0 - 0.3), -math.pi / 2])  # half a 2 m cell less 0.3
    x, y = big.layout.cell_to_world((1, 0))  # (1, 3): the wall east
    out = sample_motion(np.array([[x, y, 0.0]]), EAST, np.random.default_rng(0), walls=big, slip=0.0, model=EXACT)
    assert out[0].tolist() == pytest.approx([1.7, 3.0, 0.0])


def test_a_move_starting_exactly_centred_away_is_from_the_centre(walls):
    # 0.25 m east of the centre (exactly: hypot(0.25, 0) = 0.25), facing north, commanded east (a
    # right quarter turn into free space). At centred = 0.25 it starts from the centre (share
    # 0.999 of the turn); any closer bound and it starts off it (0.897).
    pose = np.array([[X + 0.25, Y, math.pi / 2]])
    for centred, share in ((0.25, 0.999), (0.2499, 0.897)):
        out = sample_motion(pose, EAST, np.random.default_rng(0), walls=walls, slip=0.0,
                            model=replace(EXACT, centred=centred))[0]
        assert out.tolist() == pytest.approx([X + 1.0, Y, math.pi / 2 - share * math.pi / 2])


# -- _random_moves, measure_turns, measure_slides -------------------------------------------------

class _Stub:
    """A stand-in Maze-v0 of 2 m cells, with its layout on itself (no ``unwrapped``): the robot stays
    at ``(x, y)``; each move turns it to the move's heading plus ``overshoot``; the cell changes
    every move unless ``blocked``; every ``end_every``-th move ends the episode. It records the
    reset seeds and the actions it was given."""

    def __init__(self, x=1.0, y=1.0, overshoot=0.0, blocked=False, end_every=3):
        self.layout = SimpleNamespace(cell_size=2.0)
        self.x, self.y, self.overshoot, self.blocked, self.end_every = x, y, overshoot, blocked, end_every
        self.resets, self.actions, self.t, self.cell, self.yaw = [], [], 0, 0, 0.0

    def _obs(self):
        return np.array([self.x, self.y, 0.0, 0.0, self.yaw])

    def reset(self, seed=None):
        self.resets.append(seed)
        self.yaw = _wrap(self.overshoot)
        return self._obs(), {"cell": self.cell}

    def step(self, a):
        self.actions.append(a)
        self.t += 1
        self.yaw = _wrap(HEADINGS[a] + self.overshoot)
        if not self.blocked:
            self.cell += 1
        ended = self.end_every is not None and self.t % self.end_every == 0
        return self._obs(), 0.0, ended, False, {"cell": self.cell, "move": a}


def _replay(seed, moves, end_every=3):
    """The actions and reset seeds _random_moves gives a _Stub, drawn by hand from default_rng(seed)."""
    rng = np.random.default_rng(seed)
    actions, resets = [], [seed]
    for t in range(1, moves + 1):
        actions.append(int(rng.integers(1, 5)))
        if t % end_every == 0:
            resets.append(int(rng.integers(2**31)))
    return actions, resets


def test_random_moves_draws_its_moves_and_reset_seeds_from_the_seed():
    env = _Stub()
    got = list(_random_moves(env, 30, seed=5))
    actions, resets = _replay(5, 30)
    assert env.actions == actions and env.resets == resets
    assert set(actions) == {1, 2, 3, 4}  # 1 (north) included
    assert len(resets) == 11 and all(0 <= r < 2**31 for r in resets[1:]) and max(resets[1:]) > 2**30
    assert len(got) == 20  # the 10 moves that ended an episode are not yielded
    before, cell0, _, info, s = got[0]
    assert before == (1.0, 1.0, 0.0) and cell0 == 0 and info == {"cell": 1, "move": actions[0]} and s == 2.0
    again = _Stub()
    list(_random_moves(again, 30, seed=5))
    assert again.actions == env.actions and again.resets == env.resets


@pytest.mark.parametrize("measure", [measure_turns, measure_slides])
def test_the_measures_pass_their_seed_on_and_default_to_6000_moves_of_seed_1(measure):
    env = _Stub(blocked=measure is measure_slides)
    measure(env, moves=12, seed=7)
    assert (env.actions, env.resets) == _replay(7, 12)
    env = _Stub(blocked=measure is measure_slides)
    measure(env)
    assert len(env.actions) == 6000 and env.resets[0] == 1 and env.actions[:10] == _replay(1, 10)[0]


def test_the_counts_are_integers_and_a_never_seen_spread_is_nan():
    share, sd, count = measure_turns(_Stub(), moves=30, seed=0)
    assert count.dtype == np.int64 and sd.dtype == np.float64 and share.dtype == np.float64
    assert np.isnan(sd[1:]).all() and np.isnan(share[1:]).all()  # never off the centre, never blocked
    *_, count = measure_slides(_Stub(blocked=True), moves=30, seed=0)
    assert count.dtype == np.int64 and count.tolist() == [20, 0]


def test_a_start_exactly_centred_away_counts_as_from_the_centre():
    # (1.25, 1): 0.25 m (exactly) from the centre of its 2 m cell
    count = measure_turns(_Stub(x=1.25), moves=30, seed=0, centred=0.25)[2]
    assert count[0].sum() == 20 and count[1].sum() == 0
    assert measure_turns(_Stub(x=1.25), moves=30, seed=0, centred=0.2499)[2][1].sum() == 20
    count = measure_slides(_Stub(x=1.25, blocked=True), moves=30, seed=0, centred=0.25)[3]
    assert count.tolist() == [20, 0]
    assert measure_slides(_Stub(x=1.25, blocked=True), moves=30, seed=0, centred=0.2499)[3].tolist() == [0, 20]


def test_a_bin_of_zero_turns_is_filled_from_its_neighbour_without_dividing_by_zero():
    # the servo turns exactly to each move's heading: a move along the heading commands a turn of
    # exactly 0, so bin 0 has moves but no slope; it takes the nearest seen bin's (2, the quarter turns)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        share, sd, count = measure_turns(_Stub(end_every=None), moves=200, seed=0)
    assert count[0, 0] > 0 and count[0, 2] > 0 and count[0, 4] > 0 and count[0, 1] == count[0, 3] == 0
    assert share[0].tolist() == [1.0] * 5 and sd[0].tolist() == [0.0] * 5


def test_an_unseen_bin_takes_the_nearest_seen_bins_figures():
    # the servo overshoots every heading by 0.1 rad: a move along the heading commands -0.1 and
    # makes 0 (bin 0, share 0); quarter turns command pi/2 -+ 0.1 (bin 2), half turns pi - 0.1
    # (bin 4). Bin 3 is nearest bin 2 (and 4, the first of the two wins); bin 1 is nearest bin 0.
    share, sd, count = measure_turns(_Stub(overshoot=0.1, end_every=None), moves=200, seed=0)
    assert count[0, 1] == count[0, 3] == 0 and count[0, [0, 2, 4]].min() > 0
    assert share[0, 0] == 0.0 and share[0, 2] == pytest.approx(1.0, abs=0.01)
    assert share[0, 3] == share[0, 2] and sd[0, 3] == sd[0, 2]
    assert share[0, 1] == share[0, 0] and sd[0, 1] == sd[0, 0]


# -- MCL: the start ------------------------------------------------------------------------------

class _Sensor:
    """A stand-in range model: log-likelihood ``z[0] + z[1] · x`` for a particle at x."""

    def logpdf(self, particles, z):
        return z[0] + z[1] * particles[:, 0]


def test_n_must_be_at_least_1_for_a_global_start_only(walls):
    with pytest.raises(ValueError, match=r"^n must be >= 1, got 0$"):
        MCL(walls, n=0, slip=0.2, seed=0)
    assert MCL(walls, n=1, slip=0.2, seed=0).n == 1
    init = np.array([[X, Y, 0.0]])
    one = MCL(walls, n=0, slip=0.2, init=init, seed=0)  # n is not read when init is given
    assert one.n == 1 and one.pf.particles.tolist() == init.tolist()


def test_init_takes_integer_poses_as_floats(walls):
    mcl = MCL(walls, n=1, slip=0.0, init=[[5, 5, 0]], motion=EXACT, seed=0)
    assert mcl.pf.particles.dtype == np.float64
    mcl.predict(EAST)  # from (5, 5), in the cell of centre (5.5, 5.5), to the next centre
    assert mcl.pf.particles.tolist() == [[6.5, 5.5, 0.0]]
    # converted straight to float64: a complex pose is refused, not cast with its imaginary part dropped
    with pytest.raises(TypeError, match="complex"):
        MCL(walls, n=1, slip=0.0, init=[[5.5 + 1j, 5.5, 0.0]], seed=0)


def test_with_kld_the_filters_own_ess_rule_never_resamples(walls):
    init = np.column_stack([np.linspace(4.5, 6.5, 10), np.full(10, Y), np.zeros(10)])
    mcl = MCL(walls, n=10, slip=0.0, sensor=_Sensor(), init=init, kld=KLD(min_particles=1, max_particles=50), seed=0)
    assert mcl.ess_threshold == 1e-12
    mcl.update([0.0, 5.0])  # weights proportional to exp(5 x): ESS about 1.3 of 10
    assert mcl.pf.ess < 2 and not mcl.pf.resampled
    w = np.exp(5.0 * init[:, 0])
    assert mcl.pf.weights == pytest.approx(w / w.sum())


# -- the compass ---------------------------------------------------------------------------------

def test_a_global_start_draws_its_headings_as_the_reading_plus_sd_times_a_normal(walls):
    # the MCL's rng draws the 4 poses, then the normals: the first is -1.2459 (default_rng(0))
    mcl = MCL(walls, n=4, slip=0.2, sensor=_Sensor(), compass_sd=0.1, seed=0)
    mcl.update([0.0, 0.0], heading=0.5)
    rng = np.random.default_rng(0)
    walls.sample_free(4, rng)
    z = rng.standard_normal(4)
    assert z[0] == pytest.approx(-1.24591095)
    assert mcl.pf.particles[0, 2] == pytest.approx(0.5 - 0.124591095)
    assert mcl.pf.particles[:, 2] == pytest.approx(_wrap(0.5 + 0.1 * z))


def test_the_filter_weighs_by_the_ranges_alone_outside_an_update(walls):
    # no compass reading is pending before the first update nor after one: the particle filter
    # MCL hands out weighs by the range model only
    init = np.column_stack([np.full(3, X), np.full(3, Y), [0.0, 1.0, 2.0]])
    for updated in (False, True):
        mcl = MCL(walls, n=3, slip=0.0, sensor=_Sensor(), init=init, compass_sd=0.1, ess_threshold=1e-12, seed=0)
        if updated:
            mcl.update([0.0, 0.0], heading=1.0)
            mcl.pf.weights[:], mcl.pf.logw[:] = 1 / 3, -math.log(3)
        mcl.pf.update([0.0, 0.0])
        assert mcl.pf.weights.tolist() == pytest.approx([1 / 3] * 3)


# -- recovery ------------------------------------------------------------------------------------

def _lost(walls, *, kld=None, ess=1e-12, seed=0, n=6):
    """An MCL of ``n`` poses along y = 5.5, the sensor stand-in, recovery (α_slow 0.5, α_fast 1)
    and one update that agrees with every particle (ll 0)."""
    init = np.column_stack([np.linspace(5.0, 6.0, n), np.full(n, Y), np.zeros(n)])
    mcl = MCL(walls, n=n, slip=0.0, sensor=_Sensor(), init=init, recovery=Recovery(0.5, 1.0), kld=kld,
              ess_threshold=ess, seed=seed)
    mcl.update([0.0, 0.0])
    assert mcl.injected == 0 and mcl.log_w_slow == mcl.log_w_fast == 0.0
    return mcl


def _p(ll):
    """Recovery's p after a start at ll 0 and one update of average log-likelihood ``ll``, by hand:
    w_fast = e^ll, w_slow = (1 + e^ll) / 2."""
    return max(0.0, 1.0 - math.exp(ll - float(np.logaddexp(math.log(0.5), math.log(0.5) + ll))))


def test_recovery_resamples_an_unresampled_cloud_before_it_swaps(walls):
    mcl = _lost(walls)  # the filter's own ESS rule never fires (threshold 1e-12)
    mcl.update([-3.2, 0.4])  # uneven weights (ll -1.2 to -0.8), a lower likelihood: p about 0.46
    ll = mcl.pf.log_likelihood
    p = _p(ll)
    assert 0.4 < p < 0.5 and not mcl.pf.resampled
    rng = np.random.default_rng(0)
    rng.random()  # recovery's resampling (systematic: one uniform)
    swap = rng.random(6) < p
    poses = walls.sample_free(int(swap.sum()), rng)  # from the MCL's own rng: the same for the same seed
    assert mcl.injected == swap.sum() == 3
    assert mcl.pf.particles[swap].tolist() == poses.tolist()
    assert mcl.pf.weights.tolist() == [1 / 6] * 6  # resampled: the swapped-in poses weigh as the rest
    assert mcl.log_w_slow is None and mcl.log_w_fast is None
    mcl.update([0.0, 0.0])  # the averages start again from the next update
    assert mcl.log_w_slow == mcl.log_w_fast == mcl.pf.log_likelihood


def test_recovery_does_not_resample_a_cloud_just_resampled(walls):
    mcl = _lost(walls, ess=1.0)  # resampled by the filter at any uneven update
    mcl.update([-3.2, 0.4])
    assert mcl.pf.resampled
    p = _p(mcl.pf.log_likelihood)
    rng = np.random.default_rng(0)
    rng.random()  # the filter's resampling, the only one
    swap = rng.random(6) < p
    assert mcl.injected == swap.sum() == 3
    assert mcl.pf.particles[swap].tolist() == walls.sample_free(3, rng).tolist()


class _Pinned(np.random.Generator):
    """A Generator whose next draw of ``size`` uniforms, once armed, is ``value()`` each."""

    armed = None

    def random(self, size=None, *args, **kwargs):
        if self.armed is not None and size == self.armed[0]:
            size, value = self.armed
            self.armed = None
            return np.full(size, value())
        return super().random(size, *args, **kwargs)


def test_a_particle_whose_draw_is_exactly_p_is_kept(walls):
    init = np.column_stack([np.linspace(5.0, 6.0, 6), np.full(6, Y), np.zeros(6)])
    rng = _Pinned(np.random.PCG64(0))
    mcl = MCL(walls, n=6, slip=0.0, sensor=_Sensor(), init=init, recovery=Recovery(0.5, 1.0), seed=rng)
    mcl.update([0.0, 0.0])
    rng.armed = (6, lambda: _p(mcl.pf.log_likelihood))  # the swap draws: each exactly p
    mcl.update([-1.0, 0.0])
    assert rng.armed is None and 0 < _p(-1.0) < 1
    assert mcl.injected == 0 and mcl.pf.particles.tolist() == init.tolist()


def test_kld_recovery_injects_nothing_when_the_binomial_draws_0_and_one_pose_when_1(walls):
    kld = KLD(min_particles=1, max_particles=1)
    for seed, m in ((1, 0), (0, 1)):
        mcl = _lost(walls, kld=kld, seed=seed)
        old = mcl.pf  # replaced by the mixture's filter, if there is one
        mcl.update([-1.0, 0.0])  # every particle alike: ll -1, p = (1 - e^-1) / (1 + e^-1) = 0.462
        p = _p(old.log_likelihood)
        assert p == pytest.approx((1 - math.exp(-1)) / (1 + math.exp(-1)))
        rng = np.random.default_rng(seed)
        assert int(rng.binomial(1, p)) == m
        assert mcl.injected == m and mcl.n == 6 + m
        if m:
            assert mcl.pf.particles[6].tolist() == walls.sample_free(1, rng)[0].tolist()
            assert mcl.pf.weights.tolist() == pytest.approx([(1 - p) / 6] * 6 + [p])
            assert mcl.pf.logw.tolist() == pytest.approx(np.log(mcl.pf.weights).tolist())


def test_kld_recovery_at_p_1_gives_every_old_particle_weight_0(walls):
    mcl = _lost(walls, kld=KLD(min_particles=1, max_particles=4))
    old = mcl.pf
    mcl.update([-1e4, 0.0])  # w_fast / w_slow = e^-10000 / 0.5: 0 in floating point
    assert _p(old.log_likelihood) == 1.0
    assert mcl.injected == 4 and mcl.n == 10
    assert mcl.pf.logw.tolist() == [-math.inf] * 6 + [-math.log(4)] * 4
    assert mcl.pf.weights.tolist() == [0.0] * 6 + [0.25] * 4
    mcl.update([0.0, 0.0])  # the mixture's log-weights carry on into the next update
    assert mcl.pf.weights.tolist() == [0.0] * 6 + [0.25] * 4
    assert mcl.log_w_slow == mcl.log_w_fast == mcl.pf.log_likelihood == pytest.approx(0.0, abs=1e-12)


def test_recovery_poses_come_from_the_mcls_own_seed(walls):
    runs = []
    for _ in range(2):
        mcl = _lost(walls, kld=KLD(min_particles=1, max_particles=50), seed=3)
        mcl.update([-1e4, 0.0])
        runs.append(mcl.pf.particles[6:].copy())
    assert len(runs[0]) == 50 and np.array_equal(runs[0], runs[1])
    rng = np.random.default_rng(3)
    rng.binomial(50, 1.0)
    assert runs[0].tolist() == walls.sample_free(50, rng).tolist()
