"""The resampling schemes by hand: each draw worked out from given uniforms, M ≠ N, zero weights
at the boundary, unnormalised weights, and the arguments refused. (Unbiasedness is tested in
test_estimation.py.)"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimation.resampling import SCHEMES, multinomial, residual, stratified, systematic


class Uniforms:
    """A stand-in Generator whose ``random`` returns given numbers, in order."""

    def __init__(self, *values):
        self.values = list(values)

    def random(self, size=None):
        v = self.values.pop(0)
        if size is None:
            return float(v)
        out = np.asarray(v, dtype=float)
        assert out.shape == (size,), f"asked for {size} uniforms, the test gave {out.shape}"
        return out


W = np.array([0.2, 0.3, 0.5])  # cdf 0.2, 0.5, 1.0


def test_multinomial_by_hand():
    # 0.1 < 0.2 -> 0; 0.5 is the cdf of particle 1 exactly: the draw is particle 2's (c_{i-1} <= u < c_i)
    assert multinomial(W, Uniforms([0.9, 0.1, 0.5, 0.45]), 4).tolist() == [0, 1, 2, 2]


def test_stratified_by_hand():
    # u_k = (k + U_k)/3 = 0.0333, 0.6333, 0.8333: one uniform per stratum (systematic would give 0, 1, 2)
    assert stratified(W, Uniforms([0.1, 0.9, 0.5])).tolist() == [0, 2, 2]


def test_systematic_by_hand():
    # u_k = (k + 0.1)/3 = 0.0333, 0.3667, 0.7: one uniform shifted through the strata
    assert systematic(W, Uniforms(0.1)).tolist() == [0, 1, 2]
    assert systematic(W, Uniforms(0.7), 4).tolist() == [0, 1, 2, 2]  # (k + 0.7)/4 = .175 .425 .675 .925


def test_residual_by_hand():
    # M W = 0.6, 0.9, 1.5: one copy of particle 2 for sure; R = 2 drawn from residuals .6 .9 .5 (cdf .3 .75 1)
    assert residual(W, Uniforms([0.5, 0.8])).tolist() == [1, 2, 2]
    # M = 3 on two equal weights: floor 1 + 1, and exactly one residual draw (R = 1)
    assert residual(np.array([0.5, 0.5]), Uniforms([0.6]), 3).tolist() == [0, 1, 1]


@pytest.mark.parametrize("name", sorted(SCHEMES))
def test_m_draws_other_than_n(name):
    rng = np.random.default_rng(3)
    for M in (1, 2, 7, 1000):
        a = SCHEMES[name](W, rng, M)
        assert a.shape == (M,) and a.dtype.kind == "i" and (np.diff(a) >= 0).all() and a.min() >= 0 and a.max() < 3


@pytest.mark.parametrize("name", ["multinomial", "stratified", "residual"])
def test_a_uniform_at_a_zero_weight_boundary_never_picks_that_particle(name):
    # cdf 0, 0, 1: a uniform of exactly 0 must land on particle 2, never on the weightless 0 or 1
    w = np.array([0.0, 0.0, 1.0])
    zeros = Uniforms(np.zeros(3))
    assert SCHEMES[name](w, zeros).tolist() == [2, 2, 2]


def test_residual_draws_at_a_zero_residual_boundary():
    # M W = 1, .5, .5: particle 0's residual is 0, and a residual uniform of exactly 0 must not pick it
    assert residual(np.array([0.5, 0.25, 0.25]), Uniforms([0.0]), 2).tolist() == [0, 1]


def test_systematic_at_a_zero_weight_boundary():
    assert systematic(np.array([0.0, 0.0, 1.0]), Uniforms(0.0)).tolist() == [2, 2, 2]
    assert systematic(np.array([0.0, 1.0, 0.0]), Uniforms(0.0)).tolist() == [1, 1, 1]


@pytest.mark.parametrize("name", sorted(SCHEMES))
def test_unnormalised_weights_resample_as_their_normalised_selves(name):
    raw = np.array([2.0, 3.0, 5.0, 0.5, 7.0])
    a = SCHEMES[name](raw, np.random.default_rng(11), 9)
    b = SCHEMES[name](raw / raw.sum(), np.random.default_rng(11), 9)
    assert np.array_equal(a, b)


@pytest.mark.parametrize("name", sorted(SCHEMES))
def test_a_single_particle_and_bad_arguments(name):
    scheme = SCHEMES[name]
    assert scheme(np.array([1.0]), np.random.default_rng(0)).tolist() == [0]
    assert scheme(np.array([1.0]), np.random.default_rng(0), 3).tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match=r"weights must be a non-empty 1-D array, got shape \(2, 2\)"):
        scheme(np.full((2, 2), 0.25), np.random.default_rng(0))
    with pytest.raises(ValueError, match="M must be >= 1, got 0"):
        scheme(W, np.random.default_rng(0), 0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 10.0), min_size=1, max_size=12).filter(lambda w: sum(w) > 0),
       st.integers(1, 40), st.integers(0, 2**32 - 1), st.sampled_from(sorted(SCHEMES)))
def test_law_counts_lie_within_one_of_m_w_for_the_low_variance_schemes(w, M, seed, name):
    """Systematic and residual give each particle floor(M W_i) or more copies, and systematic at
    most ceil(M W_i); no scheme ever picks a particle of weight 0."""
    w = np.array(w)
    a = SCHEMES[name](w, np.random.default_rng(seed), M)
    counts = np.bincount(a, minlength=len(w))
    mw = M * w / w.sum()
    assert counts.sum() == M and not counts[w == 0].any()
    if name == "systematic":
        assert (counts >= np.floor(mw - 1e-9)).all() and (counts <= np.ceil(mw + 1e-9)).all()
    if name == "residual":
        assert (counts >= np.floor(mw * (1 - 1e-12))).all()
