"""The beam model of rangefinder errors (sim.range_noise.BeamNoise): its parameters' edges, readings
worked by hand from given draws, and its density worked by hand term by term.

Readings come from :class:`Draws`, a stand-in for numpy's ``Generator`` that hands out given
numbers, so each of the four parts shows, and the uniform draw ``u`` exactly on an edge between
two parts (``u = p_short`` is no longer short) picks the part above it.

Each of the four parts is checked on its own and mixed: the Gaussian hit, the truncated
exponential ``short`` (its edge at z = z*, an expected range of zero), the uniform ``rand``
and the point mass at z_max (no echo, or a hit clipped there, exact hits included). The
law: the density on [0, z_max) and the mass at z_max hold all the probability but the hits
that clipping puts at 0. Impossible readings score -inf, silently: a particle filter takes
the log-likelihood of every particle.
"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import erfc

from sim.range_noise import BeamNoise


class Draws:
    """A Generator whose ``random`` calls return the given arrays in turn (u, then v, then the uniform
    reading's draw), and ``standard_normal`` the given normal draws."""

    def __init__(self, *uniforms, normal):
        self.uniforms, self.normal = list(uniforms), np.asarray(normal, dtype=np.float64)

    def random(self, shape):
        out = np.asarray(self.uniforms.pop(0), dtype=np.float64)
        assert out.shape == shape
        return out

    def standard_normal(self, shape):
        assert self.normal.shape == shape
        return self.normal


def normal(z, mu, sigma):
    return math.exp(-0.5 * ((z - mu) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))


def short(z, zt, lam):
    """The truncated exponential on [0, z*]."""
    return lam * math.exp(-lam * z) / (1 - math.exp(-lam * zt)) if z <= zt else 0.0


#: every part at once, none of weight 1: p_hit = 0.6
MIX = dict(sigma_hit=0.5, p_short=0.2, lambda_short=0.5, p_max=0.1, p_rand=0.1, z_max=10.0)


@pytest.mark.parametrize("kw,message", [
    (dict(sigma_hit=-0.1), r"range noise sigma_hit must be a number in \[0.0, inf\], got -0.1"),
    (dict(sigma_hit=math.inf), "range noise sigma_hit must be a number in"),
    (dict(p_short=1.5), r"range noise p_short must be a number in \[0.0, 1.0\], got 1.5"),
    (dict(p_max=1.5), r"range noise p_max must be a number in \[0.0, 1.0\], got 1.5"),
    (dict(p_rand=1.5), r"range noise p_rand must be a number in \[0.0, 1.0\], got 1.5"),
    (dict(p_rand=True), r"range noise p_rand must be a number in \[0.0, 1.0\], got True"),
    (dict(p_short=0.5, p_max=0.4, p_rand=0.2), r"range noise p_short \+ p_max \+ p_rand must be <= 1, got 1.1$"),
    (dict(lambda_short=0.0), "range noise lambda_short must be a number > 0, got 0.0"),
    (dict(lambda_short=math.inf), "range noise lambda_short must be a number > 0, got inf"),
    (dict(z_max=0.0), "^z_max must be a positive number, got 0.0$"),
    (dict(z_max=-1.0), "^z_max must be a positive number, got -1.0$"),
    (dict(z_max=math.inf), "^z_max must be a positive number, got inf$"),
])
def test_parameters_out_of_range_are_named(kw, message):
    with pytest.raises(ValueError, match=message):
        BeamNoise(**kw)


def test_parameter_edges_are_allowed():
    assert BeamNoise().z_max == 10.0 and BeamNoise().exact
    BeamNoise(p_short=1.0)  # each share may be all of it
    BeamNoise(p_max=1.0)
    BeamNoise(p_rand=1.0)
    edge = BeamNoise(p_short=0.5, p_max=0.25, p_rand=0.25 + 1e-12)  # the sum is 1 + 1e-12 exactly: rounding
    assert edge.p_hit == 0.0  # not -1e-12
    assert BeamNoise(lambda_short=1e-9, z_max=1e-9).lambda_short == 1e-9


def test_each_part_from_given_draws():
    noise = BeamNoise(**MIX)  # the parts' edges on u: short [0, 0.2), max [0.2, 0.3), rand [0.3, 0.4), hit above
    c1, c2, c3 = 0.2, 0.2 + 0.1, 0.2 + 0.1 + 0.1  # as sample adds them up
    u = np.array([0.1, c1, 0.25, c2, 0.35, c3, 0.9, 0.9, 0.9])
    zt = np.array([4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 0.2, 9.8])
    n = np.array([0, 0, 0, 0, 0, 1.0, 1.2, -2.0, 2.0])
    v = np.full(9, 0.5)
    r = np.full(9, 0.75)
    z = noise.sample(zt, Draws(u, v, r, normal=n))
    short = -math.log(1 - 0.5 * (1 - math.exp(-0.5 * 4.0))) / 0.5  # the truncated exponential's inverse cdf
    assert z.tolist() == [pytest.approx(short), 10.0, 10.0, 7.5, 7.5, 4.5, 4.6,
                          0.0, 10.0]  # hits clipped to [0, z_max]
    # with no part above it, the edge of the last part is a hit
    only_short = BeamNoise(sigma_hit=0.5, p_short=0.2, z_max=10.0)
    assert only_short.sample([4.0], Draws([0.2], [0.5], [0.75], normal=[1.0])).tolist() == [4.5]
    no_rand = BeamNoise(sigma_hit=0.5, p_short=0.2, p_max=0.1, z_max=10.0)
    assert no_rand.sample([4.0], Draws([0.2 + 0.1], [0.5], [0.75], normal=[1.0])).tolist() == [4.5]


def test_exact_readings_are_float_copies():
    z = np.array([3, 4])
    out = BeamNoise().sample(z, np.random.default_rng(0))
    assert out.dtype == np.float64 and out.tolist() == [3.0, 4.0]
    ranges = np.array([3.0, 4.0])
    out = BeamNoise().sample(ranges, np.random.default_rng(0))
    out[0] = 99.0
    assert ranges[0] == 3.0  # the env's own sensordata stays as it was
    noisy = BeamNoise(p_rand=0.5).sample([3, 4], np.random.default_rng(0))
    assert noisy.dtype == np.float64


def logpdf_quiet(noise, z, zt):
    """logpdf with every numpy warning an error: impossible readings must not warn."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return noise.logpdf(z, zt)


def test_the_mixture_term_by_term():
    noise = BeamNoise(**MIX)
    assert noise.p_hit == pytest.approx(0.6)
    z = np.array([2.0, 3.0, 4.5, 10.0])
    got = logpdf_quiet(noise, z, 3.0)
    want = [math.log(0.6 * normal(2.0, 3.0, 0.5) + 0.2 * short(2.0, 3.0, 0.5) + 0.01),
            math.log(0.6 * normal(3.0, 3.0, 0.5) + 0.2 * short(3.0, 3.0, 0.5) + 0.01),  # z = z*: still short
            math.log(0.6 * normal(4.5, 3.0, 0.5) + 0.01),  # beyond z*: no short reading
            math.log(0.1 + 0.6 * 0.5 * math.erfc(7.0 / (0.5 * math.sqrt(2))))]  # no echo, or a hit clipped
    assert got == pytest.approx(want, rel=1e-12)
    # broadcasting: one reading against a row of expected ranges
    assert logpdf_quiet(noise, 2.0, np.array([3.0, 2.0])) == pytest.approx(
        [want[0], math.log(0.6 * normal(2.0, 2.0, 0.5) + 0.2 * short(2.0, 2.0, 0.5) + 0.01)], rel=1e-12)


def test_float32_inputs_score_as_their_float64_values():
    # a gymnasium Box hands out float32: exp(-λ z) must not be taken in single precision
    noise = BeamNoise(**MIX)
    z, zt = np.array([0.25, 2.0, 3.0]), np.array([3.0, 3.0, 3.5])
    exact = noise.logpdf(z, zt)
    assert np.array_equal(noise.logpdf(z.astype(np.float32), zt), exact)
    assert np.array_equal(noise.logpdf(z, zt.astype(np.float32)), exact)
    assert exact[1] == pytest.approx(math.log(0.6 * normal(2.0, 3.0, 0.5) + 0.2 * short(2.0, 3.0, 0.5) + 0.01),
                                     rel=1e-14)


def test_exact_hits_are_a_point_mass_at_the_expected_range():
    # sigma_hit = 0 with other parts: a hit reads z* itself, and z_max when z* is at or beyond it
    noise = BeamNoise(p_short=0.2, lambda_short=0.5, p_max=0.1, p_rand=0.1, z_max=10.0)
    assert not noise.exact
    got = logpdf_quiet(noise, np.array([3.0, 2.0, 4.0, 10.0]), 3.0)
    assert got[0] == math.inf
    assert got[1:] == pytest.approx([math.log(0.2 * short(2.0, 3.0, 0.5) + 0.01), math.log(0.01), math.log(0.1)],
                                    rel=1e-12)
    at_max = logpdf_quiet(noise, np.array([10.0, 10.0, 10.0]), np.array([9.5, 10.0, 12.0]))
    assert at_max == pytest.approx([math.log(0.1), math.log(0.7), math.log(0.7)], rel=1e-12)
    # what sample makes of an expected range beyond z_max: the hits all read z_max
    z = noise.sample(np.full(20_000, 12.0), np.random.default_rng(0))
    assert np.mean(z == 10.0) == pytest.approx(0.7, abs=0.01)


def test_an_expected_range_of_zero_has_no_short_readings_and_warns_nothing():
    # the robot against a wall: 1 - e^{-λ·0} = 0, so the short part is empty, not λ/0
    noise = BeamNoise(sigma_hit=0.5, p_short=0.2, lambda_short=100.0, p_rand=0.1, z_max=10.0)
    got = logpdf_quiet(noise, np.array([0.0, 9.0]), 0.0)  # 9.0: λz = 900, e^{-λz} = 0, 0/0
    assert got == pytest.approx([math.log(0.7 * normal(0.0, 0.0, 0.5) + 0.01),
                                 math.log(0.7 * normal(9.0, 0.0, 0.5) + 0.01)], rel=1e-12)


def test_weights_summing_to_one_leave_no_hits():
    # 1 - 0.8 - 0.2 is -5.6e-17 in floating point: a reading past z* is impossible (-inf), not NaN
    noise = BeamNoise(sigma_hit=0.1, p_short=0.8, p_max=0.2, z_max=10.0)
    assert noise.p_hit == 0.0
    got = logpdf_quiet(noise, np.array([2.0, 3.05, 5.0]), 3.0)
    assert got[0] == pytest.approx(math.log(0.8 * short(2.0, 3.0, 1.0)), rel=1e-12)
    assert got[1] == got[2] == -math.inf


@settings(max_examples=15, deadline=None)
@given(sigma=st.floats(0.05, 1.0), lam=st.floats(0.1, 3.0), z_max=st.floats(1.0, 15.0),
       weights=st.tuples(st.floats(0, 0.3), st.floats(0, 0.3), st.floats(0, 0.3)), where=st.floats(0.01, 1.0))
def test_the_density_and_the_mass_at_z_max_hold_everything_but_the_hits_clipped_to_zero(sigma, lam, z_max, weights,
                                                                                        where):
    p_short, p_max, p_rand = weights
    noise = BeamNoise(sigma_hit=sigma, p_short=p_short, lambda_short=lam, p_max=p_max, p_rand=p_rand, z_max=z_max)
    zt = where * z_max  # z* > 0: at z* = 0 every short reading is a point mass at 0, which logpdf does not hold
    total = 0.0
    for lo, hi in ((0.0, zt), (zt, z_max)):  # midpoints, split where the short part ends
        n = 100_000
        mids = lo + (np.arange(n) + 0.5) * (hi - lo) / n
        total += float(np.exp(noise.logpdf(mids, zt)).sum()) * (hi - lo) / n
    total += float(np.exp(noise.logpdf(z_max, zt)))
    clipped_to_zero = noise.p_hit * 0.5 * erfc(zt / (sigma * math.sqrt(2)))
    assert total + clipped_to_zero == pytest.approx(1.0, abs=1e-6)
