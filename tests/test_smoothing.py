"""Smoothing: RTS against filterpy's, FFBS against RTS, the O(N) sampler against the exact one, fixed lag."""

import dataclasses
import math

import numpy as np
import pytest

from estimation.cart import SCENARIOS, CartProblem
from estimation.compare import SMOOTHING_JITTER, compare, run_filter
from estimation.smoothing import FixedLag, History, ffbs_exact, ffbs_mcmc, gaussian_transition, rts


@pytest.fixture(scope="module")
def cart():
    problem = CartProblem(dataclasses.replace(SCENARIOS["gaussian"], steps=80))
    return problem, problem.simulate([0, 1, 2])


def _rmse(x, run):
    return math.sqrt(np.mean((x[:, 0] - run.truth[:, 0]) ** 2))


def test_rts_equals_filterpys_smoother_without_input(cart):
    from filterpy.kalman import KalmanFilter
    problem, runs = cart
    lin, run = problem.assumed, runs[0]
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.F, kf.Q, kf.H, kf.R = lin.F, problem.Q, np.array([[1.0, 0.0]]), problem.sensor.R
    kf.x, kf.P = run.x0_mean.copy(), run.P0.copy()
    xs, Ps, _, _ = kf.batch_filter(run.measurements)
    ref, Pref, _, _ = kf.rts_smoother(xs, Ps)
    ours, Pours = rts(xs, Ps, lin.F, problem.Q, lin.G, np.zeros(len(xs)))
    assert np.allclose(ours, ref, atol=1e-12) and np.allclose(Pours, Pref, atol=1e-14)


def test_rts_beats_the_filter_and_needs_the_input(cart):
    problem, runs = cart
    lin = problem.assumed
    for run in runs:
        kf = run_filter("kf", problem, run)
        good = rts(kf.x, kf.P, lin.F, problem.Q, lin.G, run.controls)[0]
        blind = rts(kf.x, kf.P, lin.F, problem.Q, lin.G, np.zeros_like(run.controls))[0]
        assert _rmse(good, run) < 0.7 * kf.pos_rmse and _rmse(good, run) < _rmse(blind, run)


def test_ffbs_matches_rts_on_the_linear_gaussian_cart(cart):
    problem, runs = cart
    for run in runs:
        tr = run_filter("pf", problem, run, 1000, smoothing=True)
        kf = run_filter("kf", problem, run, smoothing=True)
        assert tr.smoothed_rmse < 0.75 * tr.pos_rmse
        assert abs(tr.smoothed_rmse - kf.smoothed_rmse) < 0.1 * kf.smoothed_rmse
        assert np.abs(tr.smoothed[:, 0] - kf.smoothed[:, 0]).max() < 0.01  # 1 cm, against a 5 cm sensor


def test_the_o_n_sampler_draws_what_the_exact_one_draws(cart):
    problem, runs = cart
    run = runs[1]
    hist = History()
    run_filter("pf", problem, run, 400, on_step=hist)
    lin = problem.assumed
    log_f = gaussian_transition(lin.F, lin.G, problem.Q + SMOOTHING_JITTER, run.controls)
    exact = ffbs_exact(hist, log_f, 400, seed=1)
    fast = ffbs_mcmc(hist, log_f, 400, seed=2)
    for t in (0, 20, 40, 79):
        a, b = exact[t, :, 0], fast[t, :, 0]
        se = math.sqrt(a.var() / len(a) + b.var() / len(b))
        assert abs(a.mean() - b.mean()) < 4 * se + 1e-4, t
        assert 0.6 < b.std() / a.std() < 1.6, t


def test_the_mcmc_kernel_starts_from_the_genealogy(cart):
    problem, runs = cart
    hist = History()
    run_filter("pf", problem, runs[0], 300, on_step=hist)
    assert any(not np.array_equal(a, np.arange(300)) for a in hist.ancestors)  # it resampled
    lin = problem.assumed
    log_f = gaussian_transition(lin.F, lin.G, problem.Q + SMOOTHING_JITTER, runs[0].controls)
    # with no MH moves a trajectory is a line of the genealogy: each state is its successor's parent
    paths = ffbs_mcmc(hist, log_f, 300, seed=0, moves=0)
    for t in (5, 50):
        parents = {tuple(p) for p in hist.particles[t][hist.ancestors[t + 1]]}
        assert all(tuple(x) in parents for x in paths[t])


def test_fixed_lag_sits_between_the_filter_and_the_smoother(cart):
    problem, runs = cart
    gains = []
    for run in runs:
        lag = FixedLag(8)
        tr = run_filter("pf", problem, run, 1000, on_step=lag, smoothing=True)
        est = lag.finish()
        assert est.shape == (80, 2)
        gains.append((tr.pos_rmse, _rmse(est, run), tr.smoothed_rmse))
    f, lagged, full = np.mean(gains, axis=0)
    assert full <= lagged < f


def test_compare_adds_smoothed_columns_where_a_smoother_applies():
    res = compare(["gaussian", "range"], ["kf", "ukf", "pf"], particles=[300], seeds=range(2), steps=40,
                  smoothing=True)
    rows = {(r["scenario"], r["filter"]): r for r in res.rows}
    assert "smoothed_rmse" in rows["gaussian", "KF"] and "smoothed_rmse" in rows["range", "PF"]
    assert "smoothed_rmse" not in rows["range", "UKF"]
    assert rows["gaussian", "PF"]["smoothed_rmse"] < rows["gaussian", "PF"]["pos_rmse"]


def test_backward_sampling_weighs_each_parent_by_its_filter_weight_and_transition():
    """Two parents equally far from the one child: drawn 9 to 1, as their filter weights."""
    hist = History()
    hist.particles = [np.array([[0.0], [10.0]]), np.array([[5.0], [5.0]])]
    hist.logw = [np.log([0.9, 0.1]), np.log([0.5, 0.5])]
    hist.ancestors = [np.arange(2), np.array([0, 1])]

    def log_f(t, x_prev, x_next):
        return -0.5 * ((x_next - x_prev)[..., 0] / 10.0) ** 2

    for sampler in (ffbs_exact, ffbs_mcmc):
        paths = sampler(hist, log_f, 2, seed=0) if sampler is ffbs_mcmc else sampler(hist, log_f, 4000, seed=0)
        if sampler is ffbs_mcmc:  # M <= N: repeat over seeds
            draws = np.concatenate([ffbs_mcmc(hist, log_f, 2, seed=s, moves=5)[0, :, 0] for s in range(2000)])
        else:
            draws = paths[0, :, 0]
        assert abs(np.mean(draws == 0.0) - 0.9) < 0.03, sampler.__name__
    # a nearer parent wins in proportion to the transition density too
    hist.particles[1] = np.array([[2.0], [2.0]])
    draws = ffbs_exact(hist, log_f, 4000, seed=1)[0, :, 0]
    p0 = 0.9 * math.exp(-0.5 * 0.2 ** 2)
    p1 = 0.1 * math.exp(-0.5 * 0.8 ** 2)
    assert abs(np.mean(draws == 0.0) - p0 / (p0 + p1)) < 0.03
