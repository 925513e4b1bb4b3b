"""KLD-sampling's bins in MCL.predict, counted by hand: a cloud that fills a known number of
(x, y, yaw) histogram bins (0.5 m, 0.5 m, 10 degrees by default) and stays put ("stay" moves
nothing) must end with exactly kld_count(bins) particles, however many batches that takes,
and never more than max_particles."""

import math

import numpy as np

from estimation.maze.mcl import KLD, MCL, kld_count
from estimation.maze.range_models import WallMap


def _cloud(nx: int, ny: int, nyaw: int, per: int) -> np.ndarray:
    """``per`` copies of a pose at the centre of each of nx × ny × nyaw bins."""
    b, byaw = 0.5, math.radians(10.0)
    poses = [[(i + 0.5) * b, (j + 0.5) * b, -math.pi + (k + 0.5) * byaw]
             for i in range(nx) for j in range(ny) for k in range(nyaw)]
    return np.repeat(np.array(poses), per, axis=0)


def _count(cloud: np.ndarray, kld: KLD) -> int:
    mcl = MCL(WallMap("labyrinth"), n=len(cloud), slip=0.0, init=cloud, kld=kld, seed=0)
    mcl.predict(0)
    return mcl.n


# KLD stops at the first count that is enough for the bins seen so far; 70 draws at least (fewer
# than any count below asks for) see every bin of these clouds first
KLD70 = KLD(min_particles=70, max_particles=100_000)


def test_each_axis_has_its_own_bins():
    kld = KLD70
    # 3 x 2 x 2 = 12 bins: every axis counts, at its own bin size
    assert _count(_cloud(3, 2, 2, 10), kld) == kld_count(12) == 248
    assert _count(_cloud(3, 1, 1, 10), kld) == kld_count(3)  # x alone
    assert _count(_cloud(1, 3, 1, 10), kld) == kld_count(3)  # y alone
    assert _count(_cloud(1, 1, 3, 10), kld) == kld_count(3)  # yaw alone
    assert kld_count(3) == 93 and kld_count(2) == 66  # one bin lost would show


def test_the_count_is_exact_over_several_batches():
    # a cloud of 12 asks for 248 particles: batches of 70, 140 and 280, the last cut at 248
    assert _count(_cloud(3, 2, 2, 1), KLD70) == 248


def test_the_count_stops_at_max_particles():
    # 200 bins ask for 2,484, more than 1,000: batches of 70, 140, 280 and the last cut to 510
    assert kld_count(200) == 2484
    assert _count(_cloud(10, 10, 2, 1), KLD(min_particles=70, max_particles=1000)) == 1000
