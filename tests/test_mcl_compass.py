"""MCL's compass (estimation.maze.mcl.MCL's compass_sd): the heading Maze-v0 reports weighs the
particles by a normal on the wrapped heading error, a global start draws its headings from it,
recovery heads its random poses by it; and the pieces that pass it on (the walk's headings,
run_mcl, SlipRisk, the localize and navigate configs)."""

import math

import numpy as np
import pytest

from estimation.maze.active import SlipRisk
from estimation.maze.compare import compare, run_mcl
from estimation.maze.mcl import KLD, MCL, Recovery
from estimation.maze.problem import MazeSetup, Walk, walk
from estimation.maze.range_models import WallMap

Y5 = 11 - 1 - 5 + 0.5  # row 5 of the labyrinth's 11


class _Flat:
    """A range model that finds every pose equally likely: the compass's weights alone."""

    def logpdf(self, particles, ranges):
        return np.zeros(len(particles))


@pytest.fixture
def walls():
    return WallMap("labyrinth")


def _at(yaws, x=5.5, y=Y5):
    return np.column_stack([np.full(len(yaws), x), np.full(len(yaws), y), yaws])


@pytest.mark.parametrize("sd", [0.0, -0.1, 1.0 + 1e-9, math.nan, math.inf])
def test_the_compass_spread_must_be_in_0_to_1(walls, sd):
    with pytest.raises(ValueError, match=r"^compass_sd must be in \(0, 1\] rad, or None for no compass, got "):
        MCL(walls, n=10, slip=0.2, compass_sd=sd)
    MCL(walls, n=10, slip=0.2, compass_sd=1.0)  # the edge is allowed


def test_a_heading_needs_a_compass_and_must_be_finite(walls):
    plain = MCL(walls, n=10, slip=0.2, seed=0)
    with pytest.raises(ValueError, match=r"^update got a compass heading, but this MCL has no compass \(compass_sd=None\)$"):
        plain.update(np.ones(8), heading=0.0)
    with pytest.raises(ValueError, match=r"^heading must be a finite angle \(rad\), got nan$"):
        MCL(walls, n=10, slip=0.2, compass_sd=0.1).update(np.ones(8), heading=math.nan)


def test_the_compass_weighs_by_a_normal_on_the_wrapped_error(walls):
    sd = 0.2
    yaws = np.array([1.0, 1.2, 0.6, math.pi - 0.05])
    mcl = MCL(walls, n=4, slip=0.0, sensor=_Flat(), init=_at(yaws), compass_sd=sd, seed=0,
              ess_threshold=1e-12)
    mcl.update(np.ones(8), heading=1.0)
    d = np.array([0.0, 0.2, -0.4, math.pi - 1.05])
    dens = np.exp(-0.5 * (d / sd) ** 2) / (sd * math.sqrt(2 * math.pi))
    assert mcl.pf.weights == pytest.approx(dens / dens.sum(), rel=1e-12)
    assert mcl.pf.log_likelihood == pytest.approx(math.log(dens.mean()), rel=1e-12)  # the normaliser included
    # across the cut at +-pi: a heading of -pi + 0.05 is 0.1 from pi - 0.05, not 2 pi - 0.1
    near = MCL(walls, n=2, slip=0.0, sensor=_Flat(), init=_at(np.array([math.pi - 0.05, 0.0])), compass_sd=sd,
               seed=0, ess_threshold=1e-12)
    near.update(np.ones(8), heading=-math.pi + 0.05)
    ratio = math.exp(-0.5 * (0.1 / sd) ** 2) / math.exp(-0.5 * ((math.pi - 0.05) / sd) ** 2)
    assert near.pf.weights[0] / near.pf.weights[1] == pytest.approx(ratio, rel=1e-9)


def test_without_a_heading_the_compass_leaves_the_weights_to_the_ranges(walls):
    mcl = MCL(walls, n=3, slip=0.0, sensor=_Flat(), init=_at(np.array([0.0, 1.0, 2.0])), compass_sd=0.1, seed=0,
              ess_threshold=1e-12)
    mcl.update(np.ones(8))
    assert mcl.pf.weights == pytest.approx([1 / 3] * 3)
    mcl.update(np.ones(8), heading=1.0)  # the reading after it weighs as usual
    assert mcl.pf.weights.argmax() == 1 and mcl.pf.weights[1] > 0.99


def test_a_global_start_draws_its_headings_from_the_first_reading(walls):
    sd = 0.1
    mcl = MCL(walls, n=20_000, slip=0.0, sensor=_Flat(), compass_sd=sd, seed=3, ess_threshold=1e-12)
    mcl.update(np.ones(8), heading=3.1)
    yaw = mcl.pf.particles[:, 2]
    err = np.angle(np.exp(1j * (yaw - 3.1)))
    assert abs(err.mean()) < 0.003 and err.std() == pytest.approx(sd, rel=0.03)
    assert np.abs(yaw).max() <= math.pi  # wrapped
    assert mcl.pf.weights == pytest.approx(np.full(20_000, 1 / 20_000))  # drawn, not weighted again
    mcl.update(np.ones(8), heading=3.1)  # the next reading weighs
    w = mcl.pf.weights
    assert w.max() / w.min() > 50


def test_only_a_fresh_global_start_is_drawn(walls):
    # a known start's cloud is weighted, never redrawn
    known = MCL(walls, n=2, slip=0.0, sensor=_Flat(), init=_at(np.array([0.0, 2.0])), compass_sd=0.1, seed=0,
                ess_threshold=1e-12)
    known.update(np.ones(8), heading=2.0)
    assert known.pf.particles[:, 2].tolist() == [0.0, 2.0] and known.pf.weights[1] > 0.999
    # a global start whose first update had no heading keeps its uniform headings afterwards
    late = MCL(walls, n=5000, slip=0.0, sensor=_Flat(), compass_sd=0.1, seed=1, ess_threshold=1e-12)
    late.update(np.ones(8))
    before = late.pf.particles[:, 2].copy()
    late.update(np.ones(8), heading=0.5)
    assert np.array_equal(late.pf.particles[:, 2], before) and np.ptp(before) > 6.0


def test_recovery_heads_its_random_poses_by_the_compass(walls):
    truth = np.array([5.5, Y5, 0.0])
    kld = KLD(min_particles=100, max_particles=2000)
    mcl = MCL(walls, n=400, slip=0.0, init=np.tile(truth, (400, 1)), kld=kld, recovery=Recovery(0.001, 0.5),
              compass_sd=0.05, seed=0)
    good = np.array([2.5, 0.707, 0.5, 0.707, 0.5, 0.707, 2.5, 0.707])  # what the robot sees at (5, 5)
    for _ in range(5):
        mcl.update(good, heading=0.0)
    assert mcl.injected == 0
    mcl.update(np.full(8, 0.05), heading=-2.0)  # lost: random poses mixed in, headed by the compass
    m = mcl.injected
    assert m > 0
    new = mcl.pf.particles[400:]
    err = np.angle(np.exp(1j * (new[:, 2] + 2.0)))
    assert np.abs(err).max() < 0.3 and err.std() == pytest.approx(0.05, rel=0.3)
    assert np.ptp(new[:, :2], axis=0).min() > 3.0  # still over the whole maze
    # a fixed count swaps particles in place, also headed by the compass
    fixed = MCL(walls, n=400, slip=0.0, init=np.tile(truth, (400, 1)), recovery=Recovery(0.001, 0.5),
                compass_sd=0.05, seed=0)
    for _ in range(5):
        fixed.update(good, heading=0.0)
    fixed.update(np.full(8, 0.05), heading=-2.0)
    moved = fixed.pf.particles[np.hypot(*(fixed.pf.particles[:, :2] - truth[:2]).T) > 1e-9]
    assert fixed.injected > 0 and len(moved) == fixed.injected
    assert np.abs(np.angle(np.exp(1j * (moved[:, 2] + 2.0)))).max() < 0.3


def test_run_mcl_reads_the_compass_from_the_walks_headings():
    # Maze-v0 reports its heading exactly, so the walk's yaw is the compass reading: a walk whose
    # yaws are turned 0.3 rad (the same ranges) pulls MCL's heading estimate after them
    setup = MazeSetup("labyrinth")
    w = walk(setup, steps=3, seed=0)
    turned = Walk(w.poses + np.array([0.0, 0.0, 0.3]), w.actions, w.ranges, w.cells)
    a = run_mcl(setup, w, n=300, seed=0, global_=False, compass_sd=0.05)
    b = run_mcl(setup, turned, n=300, seed=0, global_=False, compass_sd=0.05)
    assert np.angle(np.exp(1j * (b.poses[:, 2] - a.poses[:, 2]))).mean() > 0.1
    plain = run_mcl(setup, w, n=300, seed=0, global_=False)
    assert not np.array_equal(a.poses, plain.poses)  # the compass took part


def test_compare_passes_the_compass_to_mcl():
    setup = MazeSetup("labyrinth")
    r = compare(setup, ["mcl"], [4], steps=3, particles=300, compass_sd=0.15)
    direct = run_mcl(setup, r.walks[0], n=300, seed=4, global_=False, compass_sd=0.15)
    assert r.tracks["mcl"][0].poses.tolist() == direct.poses.tolist()


def test_with_the_compass_a_turned_look_alike_does_not_fool_the_risk():
    # labyrinth (7.5, 3.5) facing north: without a compass a slip of the move south or west reads
    # like the commanded move at a turned look-alike 5% and 4% of the time
    setup = MazeSetup("labyrinth")
    pose = np.array([7.5, 3.5, math.pi / 2])
    plain = SlipRisk(setup, n=1000, m=300)
    compass = SlipRisk(setup, n=1000, m=300, compass_sd=0.15)
    rng = np.random.default_rng(0)
    assert plain(pose, 3, rng) > 0.02 and plain(pose, 4, rng) > 0.02
    assert compass(pose, 3, rng) == 0.0 and compass(pose, 4, rng) == 0.0
    for bad in (0, math.inf, 1.5):
        with pytest.raises(ValueError, match=rf"^SlipRisk needs compass_sd in \(0, 1\] rad or None, got {bad}$"):
            SlipRisk(setup, compass_sd=bad)


def test_localize_and_navigate_read_the_compass_unless_it_is_0(tmp_path):
    from testbed import localize, navigate
    cfg = localize.LocalizeConfig(layout="grid3x3", steps=3, seeds=1, particles="200", methods=["mcl"],
                                  record_seeds=0)
    assert cfg.compass_sd == 0.15
    setup = cfg.setup()
    for sd in (0.15, 0.0):
        import dataclasses
        c = dataclasses.replace(cfg, compass_sd=sd)
        results, _, _ = localize.run(c, out=tmp_path, stem=f"loc{sd}")
        res = results["random"]
        direct = run_mcl(setup, res.walks[0], n=200, seed=0, global_=False, compass_sd=sd or None)
        assert res.tracks["mcl"][0].poses.tolist() == direct.poses.tolist()
    assert navigate.NavigateConfig().compass_sd == 0.15


def test_a_move_before_the_first_reading_ends_the_fresh_start(walls):
    # predicted first, the headings are the motion's, not the uniform prior: the compass weighs them
    mcl = MCL(walls, n=5000, slip=0.0, sensor=_Flat(), compass_sd=0.1, seed=2, ess_threshold=1e-12)
    mcl.predict(1)
    moved = mcl.pf.particles[:, 2].copy()
    mcl.update(np.ones(8), heading=math.pi / 2)
    assert np.array_equal(mcl.pf.particles[:, 2], moved)
    w = mcl.pf.weights
    assert w.max() / w.min() > 50


def test_a_refused_first_reading_leaves_the_start_fresh(walls):
    mcl = MCL(walls, n=2000, slip=0.0, sensor=_Flat(), compass_sd=0.1, seed=4, ess_threshold=1e-12)
    before = mcl.pf.particles[:, 2].copy()
    with pytest.raises(ValueError, match="finite"):
        mcl.update(np.array([1.0, math.nan]), heading=0.5)  # the filter refuses the reading
    assert np.array_equal(mcl.pf.particles[:, 2], before)
    mcl.update(np.ones(8), heading=0.5)  # drawn now, once: uniform weights
    assert mcl.pf.weights == pytest.approx(np.full(2000, 1 / 2000))
    assert np.angle(np.exp(1j * (mcl.pf.particles[:, 2] - 0.5))).std() == pytest.approx(0.1, rel=0.1)


def test_recovery_starts_its_averages_after_the_drawn_start(walls):
    mcl = MCL(walls, n=300, slip=0.0, compass_sd=0.15, recovery=Recovery(0.001, 0.5), seed=0)
    good = np.array([2.5, 0.707, 0.5, 0.707, 0.5, 0.707, 2.5, 0.707])
    mcl.update(good, heading=0.0)  # drawn: no average yet
    assert mcl.log_w_slow is None and mcl.log_w_fast is None
    mcl.update(good, heading=0.0)
    assert mcl.log_w_slow == mcl.log_w_fast == mcl.pf.log_likelihood


def test_navigate_on_mcl_reads_the_compass_unless_it_is_0():
    import dataclasses

    from testbed import navigate
    cfg = navigate.NavigateConfig(layout="grid3x3", belief="mcl", seeds=1, max_steps=4, policies=["qmdp"])
    world = navigate.World(cfg)
    policies, _ = navigate.make_policies(cfg, world)
    beliefs = {}
    for sd in (0.15, 0.0):
        c = dataclasses.replace(cfg, compass_sd=sd)
        beliefs[sd] = navigate.run_episode(c, world, "qmdp", policies["qmdp"], 0).beliefs
    again = navigate.run_episode(cfg, world, "qmdp", policies["qmdp"], 0).beliefs
    assert np.array_equal(again, beliefs[0.15])  # deterministic
    assert beliefs[0.15].shape != beliefs[0.0].shape or not np.array_equal(beliefs[0.15], beliefs[0.0])
