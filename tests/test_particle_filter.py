"""The particle filter's edges: its state before any reading, what it refuses and how it says so, the
ESS rule at its boundary, resampling by hand, roughening's exact jitter, and the auxiliary filter's
two stages worked by hand."""

import copy
import math
import re
import tracemalloc

import numpy as np
import pytest

from estimation import ParticleFilter
from estimation.resampling import systematic


def _still(n=4, **kw) -> ParticleFilter:
    """Particles 0, 1, …, n − 1 on a line that does not move; the reading alone weighs them."""
    return ParticleFilter(np.arange(float(n))[:, None], lambda p, u, r: p, lambda p, z: np.zeros(len(p)), **kw)


def _walk(n=40, seed=3, **kw) -> ParticleFilter:
    rng = np.random.default_rng(seed)
    return ParticleFilter(rng.normal(size=(n, 2)), lambda p, u, r: p + 0.1 * r.standard_normal(p.shape),
                          lambda p, z: -0.5 * ((z[0] - p[:, 0]) / 0.3) ** 2, seed=seed, **kw)


# -- before any reading, and what it shows ---------------------------------------------------------
def test_a_new_filter_has_seen_nothing():
    pf = _still(4, resample="residual")
    assert pf.ess == 4.0 and pf.log_likelihood == 0.0 and pf.total_log_likelihood == 0.0
    assert pf.resampled is False and pf.steps == 0 and pf.n_resamples == 0
    assert pf.x.tolist() == [1.5] and pf.P.tolist() == [[1.25]]
    assert repr(pf) == "ParticleFilter(N=4, dim=1, resample='residual', ess=4.0, x=[1.5])"
    thirds = ParticleFilter(np.array([[0.0, 2.0], [0.0, 0.0], [1.0, 0.0]]), lambda p, u, r: p,
                            lambda p, z: np.zeros(3))
    assert repr(thirds) == "ParticleFilter(N=3, dim=2, resample='systematic', ess=3.0, x=[0.3333 0.6667])"


def test_a_single_particle_is_a_filter():
    pf = ParticleFilter(np.array([[2.0, -1.0]]), lambda p, u, r: p + 1.0, lambda p, z: -(z[0] - p[:, 0]) ** 2,
                        seed=0)
    pf.predict()
    pf.update(np.array([2.5]))
    assert pf.x.tolist() == [3.0, 0.0] and pf.P.tolist() == [[0.0, 0.0], [0.0, 0.0]]
    assert pf.ess == 1.0 and pf.log_likelihood == -0.25


def test_integer_particles_become_floats_and_keep_their_jitter():
    pf = ParticleFilter(np.array([[0], [1], [2], [3]]), lambda p, u, r: p, lambda p, z: np.zeros(len(p)),
                        roughening=0.5, seed=0)
    assert pf.particles.dtype == np.float64
    pf.resample()
    assert pf.particles.dtype == np.float64 and not np.array_equal(pf.particles, np.round(pf.particles))


# -- refusals, named to the end --------------------------------------------------------------------
def test_bad_particles_and_callables_are_refused_with_the_whole_message():
    ok = (lambda p, u, r: p, lambda p, z: np.zeros(len(p)))
    with pytest.raises(ValueError, match=r"^particles must be finite$"):
        ParticleFilter(np.array([[0.0], [np.nan]]), *ok)
    message = r"^transition_fn and loglik_fn must be callables$"
    with pytest.raises(ValueError, match=message):
        ParticleFilter(np.zeros((3, 1)), None, ok[1])
    with pytest.raises(ValueError, match=message):
        ParticleFilter(np.zeros((3, 1)), ok[0], "loglik")


def test_callables_returning_no_array_are_named_by_their_type():
    pf = ParticleFilter(np.zeros((3, 1)), lambda p, u, r: [0.0, 0.0, 0.0], lambda p, z: [0.0] * 3, seed=0)
    with pytest.raises(ValueError, match=r"^transition_fn must return an array of shape \(3, 1\), got list$"):
        pf.predict()
    with pytest.raises(ValueError, match=r"^loglik_fn must return an array of shape \(3,\), got list$"):
        pf.update(np.array([0.0]))


def test_a_non_finite_input_is_refused_and_any_other_input_reaches_the_transition():
    seen = []
    pf = ParticleFilter(np.zeros((3, 1)), lambda p, u, r: seen.append(u) or p, lambda p, z: np.zeros(len(p)))
    for u in (np.nan, np.array([0.0, np.inf]), complex(np.nan, 0)):
        with pytest.raises(ValueError, match=r"^input u must be finite, got "):
            pf.predict(u)
    assert seen == []
    command = {"force": 1.0}  # the transition's own business: not a number, not checked
    pf.predict(command)
    pf.predict(3)
    assert seen == [command, 3]


def test_nan_log_likelihoods_are_refused_with_the_whole_message():
    pf = _still(5)
    pf.loglik_fn = lambda p, z: np.array([0.0, np.nan, 0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match=r"^loglik_fn returned NaN for 2 of 5 particles \(first: particle 1\) at "
                                         r"update 1; log-likelihoods must be finite or -inf$"):
        pf.update(np.array([0.0]))


def test_the_reading_reaches_the_log_likelihood_as_float64():
    got = []
    pf = ParticleFilter(np.zeros((3, 1)), lambda p, u, r: p, lambda p, z: got.append(z) or np.zeros(len(p)))
    pf.update([1, 2])
    pf.update(np.array([0.1], dtype=np.float32))
    assert [z.dtype for z in got] == [np.float64, np.float64] and got[0].tolist() == [1.0, 2.0]
    assert got[1][0] == float(np.float32(0.1))


# -- the ESS rule and missing or impossible readings ------------------------------------------------
def test_an_ess_exactly_at_the_threshold_does_not_resample():
    pf = _still(4, ess_threshold=0.5, resample="residual")
    pf.loglik_fn = lambda p, z: np.array([0.0, 0.0, -np.inf, -np.inf])  # weights ½, ½, 0, 0: ESS exactly 2
    pf.update(np.array([0.0]))
    assert pf.ess == 2.0 and not pf.resampled and pf.n_resamples == 0
    assert repr(pf) == "ParticleFilter(N=4, dim=1, resample='residual', ess=2.0, x=[0.5])"
    flat = _still(4, ess_threshold=1.0)  # uniform weights: ESS exactly N, not below it
    flat.update(np.array([0.0]))
    assert flat.ess == 4.0 and not flat.resampled


def test_a_missing_or_impossible_reading_does_not_resample():
    pf = _walk(ess_threshold=1.0)
    pf.update(np.array([0.3]))
    assert pf.resampled
    pf.update(None)
    assert pf.resampled is False and pf.log_likelihood == 0.0
    pf.update(np.array([0.3]))
    total = pf.total_log_likelihood
    assert pf.resampled and math.isfinite(total)
    pf.loglik_fn = lambda p, z: np.full(len(p), -np.inf)
    pf.update(np.array([0.3]))
    assert pf.resampled is False and pf.log_likelihood == -math.inf and pf.total_log_likelihood == -math.inf


def test_after_a_missing_reading_the_estimate_is_of_the_cloud_it_left():
    """update(None) keeps the cloud and its weights; x and P read after a resampling by hand are theirs."""
    eager, late = _walk(ess_threshold=1e-9), _walk(ess_threshold=1e-9)
    for pf in (eager, late):
        pf.predict()
        pf.update(np.array([0.4]))  # unequal weights, no resampling
        pf.predict()
        pf.update(None)
    x, P = eager.x.copy(), eager.P.copy()
    eager.resample()
    late.resample()
    assert late.x.tobytes() == x.tobytes() and late.P.tobytes() == P.tobytes()


def test_estimates_read_in_part_before_a_resampling_by_hand_are_of_the_weighed_cloud():
    eager, late = _walk(ess_threshold=1e-9), _walk(ess_threshold=1e-9)
    for pf in (eager, late):
        pf.predict()
        pf.update(np.array([0.4]))
    x, P = eager.x.copy(), eager.P.copy()
    late.x  # noqa: B018  (x read, P not yet)
    eager.resample()
    late.resample()
    assert late.P.tobytes() == P.tobytes() and late.x.tobytes() == x.tobytes()


def test_a_prediction_resampled_by_hand_is_estimated_as_it_is_then():
    pf = _walk(ess_threshold=1e-9)
    pf.update(np.array([0.4]))
    pf.predict()
    pf.resample()
    assert np.allclose(pf.x, pf.particles.mean(axis=0), rtol=0, atol=1e-12)


# -- resampling by hand, roughening ----------------------------------------------------------------
@pytest.mark.parametrize("scheme", ["residual", "multinomial", "stratified"])
def test_resampling_by_hand_again_and_again_keeps_the_genealogy(scheme):
    pf = _walk(ess_threshold=1.0, resample=scheme, track_ancestors=True)
    pf.predict()
    before = pf.particles.copy()
    pf.update(np.array([0.2]))
    for _ in range(3):  # four resamplings since the update, unread: the lines compose
        pf.resample()
    assert np.array_equal(pf.particles, before[pf.ancestors])
    pf.resample()  # and read after each
    assert np.array_equal(pf.particles, before[pf.ancestors])
    pf.predict()
    before = pf.particles.copy()
    pf.update(np.array([0.1]))
    assert pf.resampled and np.array_equal(pf.particles, before[pf.ancestors])


def test_roughening_adds_gordons_jitter_exactly():
    """σ_j = K · range_j · N^(−1/d) times the filter's next standard normals, added to each particle."""
    rng = np.random.default_rng(5)
    before = rng.uniform([0.0, -1.0], [4.0, 1.0], size=(6, 2))
    pf = ParticleFilter(before.copy(), lambda p, u, r: p, lambda p, z: np.zeros(len(p)), roughening=0.3, seed=9)
    pf.resample_fn = lambda W, rng: np.arange(len(W))  # every particle in place: only the jitter moves them
    draws = copy.deepcopy(pf.rng).standard_normal((6, 2))
    pf.resample()
    spread = np.ptp(before, axis=0) * 0.3 * 6 ** -0.5
    assert pf.particles.tobytes() == (before + draws * spread).tobytes()


def test_the_first_update_allocates_no_particle_sized_array():
    n = 200_000
    rng = np.random.default_rng(0)
    ll = -0.5 * rng.standard_normal(n) ** 2
    warm = ParticleFilter(np.zeros((4, 1)), lambda p, u, r: p, lambda p, z: np.zeros(4), ess_threshold=1e-9)
    warm.update(np.array([0.0]))  # numpy's own first-call set-up, apart
    pf = ParticleFilter(rng.normal(size=(n, 1)), lambda p, u, r: p, lambda p, z: ll, ess_threshold=1e-9, seed=1)
    tracemalloc.start()
    try:
        pf.update(np.array([0.0]))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert not pf.resampled and peak < n * 8 // 4, peak


# -- the auxiliary filter ---------------------------------------------------------------------------
def _aux(g, p_hit=(0.2, 0.6), seen=None):
    """Two still particles at 0 and 1 whose readings have probabilities p_hit, lookahead g."""
    def lookahead(p, u, z):
        if seen is not None:
            seen.append(u)
        return np.log(np.asarray(g, dtype=float)) if not callable(g) else g(p)
    a, b = p_hit
    return ParticleFilter(np.array([[0.0], [1.0]]), lambda p, u, r: p, lambda p, z: np.log(a + (b - a) * p[:, 0]),
                          lookahead=lookahead, ess_threshold=1e-9, seed=0)


def test_the_auxiliary_evidence_by_hand():
    """g = 0.3 for both: the first stage keeps both (stage 1: log Σ ½·0.3 = log 0.3); the second weighs
    by p/g, (1/2)(0.2 + 0.6)/0.3; the step's evidence is their product, Σ W p = 0.4, the bootstrap's."""
    pf = _aux([0.3, 0.3], seen=[])
    pf.predict(0.7)
    pf.update(np.array([1.0]))
    assert pf.log_likelihood == pytest.approx(math.log(0.4), abs=1e-15)
    assert pf.total_log_likelihood == pf.log_likelihood and pf.steps == 1
    assert pf.weights.tolist() == pytest.approx([0.25, 0.75], abs=1e-15)


def test_the_auxiliary_first_stage_resamples_by_normalised_w_times_g_and_passes_the_input():
    seen, given = [], []
    pf = _aux([0.1, 0.3], seen=seen)
    pf.resample_fn = lambda W, rng: given.append(W.copy()) or systematic(W, rng)
    for k in range(3):
        pf.predict(0.5 + k)
        pf.update(np.array([1.0]))
    assert seen == [0.5, 1.5, 2.5] and pf.steps == 3
    for W in given:
        assert W.sum() == pytest.approx(1.0, abs=1e-15)
    assert given[0].tolist() == pytest.approx([0.25, 0.75], abs=1e-15)  # W_i g_i / Σ: ½·0.1, ½·0.3


def test_an_auxiliary_step_no_guess_can_explain_is_a_plain_update():
    plain = ParticleFilter(np.array([[0.0], [1.0], [2.0]]), lambda p, u, r: p + r.standard_normal(p.shape),
                           lambda p, z: -(z[0] - p[:, 0]) ** 2, seed=4, ess_threshold=1.0)
    aux = ParticleFilter(np.array([[0.0], [1.0], [2.0]]), lambda p, u, r: p + r.standard_normal(p.shape),
                         lambda p, z: -(z[0] - p[:, 0]) ** 2, seed=4, ess_threshold=1.0,
                         lookahead=lambda p, u, z: np.full(len(p), -np.inf))
    for pf in (plain, aux):
        pf.predict()
        pf.update(np.array([1.2]))
    assert aux.steps == plain.steps == 1 and aux.log_likelihood == plain.log_likelihood
    assert aux.particles.tobytes() == plain.particles.tobytes() and aux.x.tobytes() == plain.x.tobytes()


@pytest.mark.parametrize("g", [[0.0, np.nan], [np.inf, 0.0], [0.0, None], [0.0, 0.0, 0.0]],
                         ids=["nan", "inf", "none", "shape"])
def test_a_bad_lookahead_is_refused_with_the_whole_message(g):
    pf = _aux(lambda p: g)
    pf.predict()
    with pytest.raises(ValueError, match="^" + re.escape("lookahead must return a finite or -inf array of shape (2,)")
                                         + "$"):
        pf.update(np.array([1.0]))


# -- the compiled loops give numpy's results bit for bit -------------------------------------------
@pytest.mark.parametrize("n, seed, zeros", [(1, 0, 0), (2, 1, 1), (7, 2, 3), (1000, 3, 0), (1000, 4, 400)])
def test_the_filters_systematic_resampling_is_the_public_schemes_bit_for_bit(n, seed, zeros):
    rng = np.random.default_rng(seed)
    W = rng.random(n) ** 4  # uneven, and some exactly 0 (first, last and inside) where a count can be 0
    W[rng.choice(n, size=min(zeros, n), replace=False)] = 0.0
    if W.sum() == 0.0:
        W[-1] = 1.0
    W /= W.sum()
    pf = _still(n, seed=seed)
    pf.weights[:] = W
    expected = systematic(W, copy.deepcopy(pf.rng))
    got = pf._systematic(pf.weights)
    assert got.dtype == expected.dtype and got.tobytes() == expected.tobytes()


def test_systematic_resampling_by_hand_in_the_filters_buffers():
    # c = (0.1, 0.1, 0.7, 1.0), U = 0.5, N = 4: n_i = ceil(4 c_i − 0.5) = (0, 0, 3, 4), so draws 0–2 go
    # to particle 2 (the first with n_i > k) and draw 3 to particle 3: a zero weight inside gets none
    pf = _still(4)
    pf.rng = type("U", (), {"random": lambda self: 0.5})()
    assert pf._systematic(np.array([0.1, 0.0, 0.6, 0.3])).tolist() == [2, 2, 2, 3]
    assert pf._systematic(np.array([0.0, 0.0, 0.0, 1.0])).tolist() == [3, 3, 3, 3]
    assert pf._systematic(np.array([1.0, 0.0, 0.0, 0.0])).tolist() == [0, 0, 0, 0]


@pytest.mark.parametrize("d", [1, 2, 3])
def test_the_covariance_is_numpys_formula_bit_for_bit(d):
    rng = np.random.default_rng(d)
    n = 500
    particles = rng.normal(loc=3.0, size=(n, d)) * np.arange(1, d + 1)
    pf = ParticleFilter(particles, lambda p, u, r: p, lambda p, z: -0.5 * (p[:, 0] - z[0]) ** 2, ess_threshold=1e-9)
    pf.update(np.array([3.2]))
    w = pf.weights

    def numpys(p):
        x = w @ p
        dT = (p - x).T.copy()
        return x, np.multiply(dT, w) @ dT.T

    x, expected = numpys(pf.particles)
    assert pf.x.tobytes() == x.tobytes() and pf.P.tobytes() == expected.tobytes()
    assert np.allclose(pf.P, np.cov(pf.particles.T, aweights=w, bias=True), rtol=1e-12, atol=0)
    # an F-ordered cloud from the transition is read as it is
    pf.particles = np.asfortranarray(pf.particles)
    pf._defer((w, pf.particles))
    x, expected = numpys(pf.particles)
    assert pf.x.tobytes() == x.tobytes() and pf.P.tobytes() == expected.tobytes()
