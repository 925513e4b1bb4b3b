"""The cart's system identification, LQR control, linear model and closed loop, worked by hand
(the mutation triage of estimation/cart/sysid.py, control.py, model.py and closed_loop.py)."""

import dataclasses
import math
import re
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

import estimation.cart.closed_loop as closed_loop
import estimation.cart.compare as compare
import estimation.cart.sysid as sysid
from estimation.cart import SCENARIOS, CartProblem, CartRun
from estimation.cart.compare import filter_for
from estimation.cart.control import Tracker, excess_cost, lqr
from estimation.cart.model import cart_mass_damping, linear_cart
from estimation.mcmc import MCMCResult, effective_sample_size
from estimation.smoothing import FixedLag
from sim.worlds import load_model, model_path


def raises(message):
    return pytest.raises(ValueError, match="^" + re.escape(message) + "$")


@pytest.fixture(scope="module")
def short():
    """The Gaussian scenario cut to 6 steps (fast), and its run of seed 3."""
    problem = CartProblem(dataclasses.replace(SCENARIOS["gaussian"], steps=6))
    return problem, problem.simulate([3])[0]


@pytest.fixture(scope="module")
def other_cart(tmp_path_factory):
    """models/cart.xml with another mass (3 kg), damping (0.7 N s/m), step (0.02 s) and sensor σ (0.03 m)."""
    text = model_path("cart.xml").read_text()
    for old, new in (('timestep="0.01"', 'timestep="0.02"'), ('damping="1.0"', 'damping="0.7"'),
                     ('mass="2.0"', 'mass="3.0"'), ('noise="0.05"', 'noise="0.03"')):
        assert old in text
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("cart") / "cart.xml"
    path.write_text(text)
    return str(path)


def _run(problem, controls, measurements, x0, P0):
    n = len(controls)
    return CartRun(problem.scenario, 0, np.zeros((n, 2)), np.asarray(controls, dtype=float),
                   np.asarray(measurements, dtype=float).reshape(n, 1), np.arange(n) * 0.05, np.asarray(x0, float),
                   np.asarray(P0, float), np.random.SeedSequence(0))


# -- sysid ------------------------------------------------------------------------------------------------
def test_kalman_loglik_is_the_sum_of_the_innovations_log_densities_by_hand(short):
    problem, _ = short
    b, sigma = 1.7, 0.08
    lin = linear_cart(problem.model, problem.scenario.frame_skip, damping=b)
    Q = lin.Q(problem.scenario.disturbance_std)
    x0, P0 = np.array([0.2, -0.1]), np.diag([0.04, 0.09])
    run = _run(problem, [1.5, -2.0, 0.5], [0.25, 0.21, 0.1], x0, P0)
    # predict x = F x + G u, P = F P Fᵀ + Q; then y = z − x₀, S = P₀₀ + σ², K = P[:, 0] / S;
    # each step adds −½ (y²/S + log S + log 2π)
    x, P, want = x0.copy(), P0.copy(), 0.0
    for u, z in zip(run.controls, run.measurements[:, 0], strict=True):
        x, P = lin.F @ x + lin.G * u, lin.F @ P @ lin.F.T + Q
        y, S = z - x[0], P[0, 0] + sigma * sigma
        want += -0.5 * (y * y / S + math.log(S) + math.log(2 * math.pi))
        K = P[:, 0] / S
        x, P = x + K * y, P - np.outer(K, P[0, :])
    got = sysid.kalman_loglik(problem, run, b, sigma)
    assert got == pytest.approx(want, rel=1e-10)
    # a filter handed in (identify reuses one) is reset to the run's start: a stale one gives the same
    stale = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    stale.x, stale.P = np.array([5.0, 5.0]), np.eye(2) * 100
    assert sysid.kalman_loglik(problem, run, b, sigma, stale) == pytest.approx(want, rel=1e-10)
    assert run.x0_mean.tolist() == [0.2, -0.1] and run.P0.tolist() == [[0.04, 0.0], [0.0, 0.09]]


def test_a_posteriors_summary_and_table_by_hand(short):
    problem, _ = short
    # 41 evenly spaced samples: numpy's linear quantiles 0.025 and 0.975 sit at indices 1 and 39 exactly
    damping = np.linspace(0.5, 2.5, 41)[::-1].copy()  # 2.45 and 0.55: the order of the chain does not matter
    sigma = np.linspace(0.01, 0.09, 41)
    post = sysid.Posterior(damping, sigma, 1.0, 0.05, MCMCResult(np.log(np.column_stack([damping, sigma])), 0.3456))
    s = post.summary()
    assert s["damping"] == pytest.approx({"mean": 1.5, "lo": 0.55, "hi": 2.45, "true": 1.0,
                                          "ess": effective_sample_size(damping)})
    assert s["sigma"] == pytest.approx({"mean": 0.05, "lo": 0.012, "hi": 0.088, "true": 0.05,
                                        "ess": effective_sample_size(sigma)})
    assert s["acceptance_rate"] == 0.3456
    ess_b, ess_s = effective_sample_size(damping), effective_sample_size(sigma)
    assert post.table() == (
        "| parameter | true (models/cart.xml) | posterior mean | 95% credible interval | ESS |\n"
        "|---|---:|---:|---:|---:|\n"
        f"| damping (N s/m) | 1 | 1.5 | [0.55, 2.45] | {ess_b:.0f} |\n"
        f"| sigma (m) | 0.05 | 0.05 | [0.012, 0.088] | {ess_s:.0f} |\n"
        "\nMetropolis-Hastings acceptance rate 0.35")
    stopped = sysid.partial_posterior(problem, damping, sigma)
    assert stopped.table().endswith("\n\nMetropolis-Hastings acceptance rate not known (the chain was stopped)")


def test_partial_posterior_keeps_the_samples_and_refuses_bad_shapes(short):
    problem, _ = short
    one = sysid.partial_posterior(problem, [1.2], [0.04])  # one sample is enough
    assert one.damping.tolist() == [1.2] and one.sigma.tolist() == [0.04]
    assert one.chain.samples.tolist() == [[math.log(1.2), math.log(0.04)]]
    assert math.isnan(one.chain.acceptance_rate)
    assert (one.true_damping, one.true_sigma) == (1.0, 0.05)  # models/cart.xml's damping and σ
    for d, s in (([[1.0]], [[0.05]]), ([1.0, 2.0], [0.05])):
        with raises(f"damping and sigma must be 1-D arrays of the same non-zero length, got shapes "
                    f"{np.shape(d)} and {np.shape(s)}"):
            sysid.partial_posterior(problem, d, s)


def test_identify_refuses_a_sensor_other_than_the_gaussian():
    with raises("identify needs the Gaussian position sensor, scenario 'range' has 'beacon'"):
        sysid.identify(CartProblem("range"), None, n_samples=10, burn_in=0)


def test_identify_hands_the_chain_its_log_posterior_start_and_settings(short, monkeypatch):
    problem, run = short
    seen = {}

    def fake_mh(log_density, x0, n_samples, **kw):
        seen.update(log_density=log_density, x0=x0.copy(), n_samples=n_samples, **kw)
        kw["on_chunk"] and kw["on_chunk"](100, np.log([[2.0, 0.1], [0.5, 0.02]]))
        return MCMCResult(np.log([[2.0, 0.1], [0.5, 0.02], [1.0, 0.04]]), 0.25)

    monkeypatch.setattr(sysid, "metropolis_hastings", fake_mh)
    chunks = []
    post = sysid.identify(problem, run, n_samples=3, burn_in=7, prior_damping=2.0, prior_sigma=0.05, seed=11,
                          progress=True, on_chunk=lambda start, b, s: chunks.append((start, b.tolist(), s.tolist())))
    assert seen["x0"].tolist() == pytest.approx([math.log(2.0), math.log(0.05)])
    assert (seen["n_samples"], seen["adapt"], seen["burn_in"], seen["seed"], seen["progress"]) == (3, True, 7, 11, True)
    assert seen["proposal_scale"].tolist() == [0.2, 0.1]
    # log prior: −½ Σ ((θ − μ) / 1.5)², μ = log(2, 0.05); at θ = log(0.5, 0.1) that is −½ (log 4 / 1.5)² − ½ (log 2 / 1.5)²
    theta = np.log([0.5, 0.1])
    prior = -0.5 * (math.log(4.0) / 1.5) ** 2 - 0.5 * (math.log(2.0) / 1.5) ** 2
    want = prior + sysid.kalman_loglik(problem, run, 0.5, 0.1)
    assert seen["log_density"](theta) == pytest.approx(want, rel=1e-12)
    assert want != pytest.approx(prior + sysid.kalman_loglik(problem, run, 1.0, 0.1))  # b matters (1.0 is the model's)
    # the samples back on the natural scale, and each block as (start, dampings, sigmas)
    assert post.damping.tolist() == pytest.approx([2.0, 0.5, 1.0]) and post.sigma.tolist() == pytest.approx(
        [0.1, 0.02, 0.04])
    assert (post.true_damping, post.true_sigma, post.chain.acceptance_rate) == (1.0, 0.05, 0.25)
    assert chunks == [(100, pytest.approx([2.0, 0.5]), pytest.approx([0.1, 0.02]))]
    # without burn-in there is nothing to adapt on; with no on_chunk the chain gets none; the defaults
    sysid.identify(problem, run, n_samples=3, burn_in=0)
    assert (seen["adapt"], seen["on_chunk"], seen["progress"], seen["seed"]) == (False, None, False, None)
    assert seen["x0"].tolist() == pytest.approx([0.0, math.log(0.1)])
    sysid.identify(problem, run, n_samples=3, burn_in=1)
    assert seen["adapt"] is True


def test_identify_builds_one_kalman_filter_for_the_whole_chain(short, monkeypatch):
    # the chain evaluates its log posterior thousands of times: one filter, reset by each evaluation
    problem, run = short
    built = []

    class Counted(KalmanFilter):
        def __init__(self, *a, **kw):
            built.append(kw)
            super().__init__(*a, **kw)

    def fake_mh(log_density, x0, n_samples, **kw):
        values = [log_density(np.log([b, 0.06])) for b in (0.5, 1.5, 0.5)]
        assert values[0] == values[2] != values[1]
        return MCMCResult(np.zeros((1, 2)), 0.5)

    monkeypatch.setattr(sysid, "KalmanFilter", Counted)
    monkeypatch.setattr(sysid, "metropolis_hastings", fake_mh)
    sysid.identify(problem, run, n_samples=1, burn_in=0)
    assert len(built) == 1


def test_tuned_vs_mistuned_runs_each_kf_on_the_fresh_runs(other_cart, monkeypatch):
    # a cart of damping 0.7 and σ 0.03 (other_cart, above): the default mistuning is 4 × 0.7 and 0.2 × 0.03
    problem = CartProblem(dataclasses.replace(SCENARIOS["gaussian"], steps=6), model_file=other_cart)
    calls = []

    def fake_run_filter(name, tuned, run):
        calls.append((name, tuned.assumed.damping, tuned.sensor.sigma, run.seed))
        lin = linear_cart(problem.model, problem.scenario.frame_skip, damping=tuned.assumed.damping)
        assert np.array_equal(tuned.assumed.F, lin.F)
        assert np.array_equal(tuned.Q, lin.Q(0.5)) and np.array_equal(tuned.sensor.R, [[tuned.sensor.sigma ** 2]])
        return SimpleNamespace(pos_rmse=tuned.assumed.damping + run.seed)  # a value each run makes its own

    monkeypatch.setattr(compare, "run_filter", fake_run_filter)
    post = sysid.partial_posterior(problem, np.array([1.0, 2.0, 3.0, 6.0]), np.array([0.02, 0.04, 0.06, 0.08]))
    out = sysid.tuned_vs_mistuned(problem, post, [4, 9])
    # the posterior means 3 and 0.05; the default mistuning 4 × b = 2.8 and 0.2 × σ = 0.006; RMSE the mean of b + seed
    assert out == {"posterior": {"damping": 3.0, "sigma": pytest.approx(0.05), "pos_rmse": 3.0 + 6.5},
                   "mistuned": {"damping": pytest.approx(2.8), "sigma": pytest.approx(0.006),
                                "pos_rmse": pytest.approx(2.8 + 6.5)}}
    assert [c[0] for c in calls] == ["kf"] * 4 and [c[3] for c in calls] == [4, 9, 4, 9]
    assert [c[2] for c in calls] == pytest.approx([0.05, 0.05, 0.006, 0.006])  # each KF's sensor has its σ
    assert sysid.tuned_vs_mistuned(problem, post, [4], mistuned=(0.9, 0.3))["mistuned"] == {
        "damping": 0.9, "sigma": 0.3, "pos_rmse": 4.9}
    with raises("seeds must name at least one seed, got none"):
        sysid.tuned_vs_mistuned(problem, post, [])


# -- control ----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lin(short):
    return short[0].true_model


def test_lqr_of_the_cart_solves_the_riccati_equation(lin):
    Q, R = np.diag([30.0, 2.0]), np.array([[0.05]])
    L, S = lqr(lin.F, lin.G, Q, R)  # G as the model gives it, shape (2,)
    F, G = lin.F, lin.G.reshape(2, 1)
    # S = Q + FᵀSF − FᵀSG (R + GᵀSG)⁻¹ GᵀSF, and L = (R + GᵀSG)⁻¹ GᵀSF
    gain = np.linalg.solve(R + G.T @ S @ G, G.T @ S @ F)
    assert np.allclose(S, Q + F.T @ S @ F - F.T @ S @ G @ gain, rtol=1e-10, atol=0)
    assert L.shape == (1, 2) and np.allclose(L, gain, rtol=1e-12, atol=0)
    assert np.all(np.abs(np.linalg.eigvals(F - G @ L)) < 1)
    # two inputs (force and a second push on the velocity), a full R: L is (2, 2)
    G2, R2 = np.column_stack([lin.G, [0.0, 0.01]]), np.array([[0.05, 0.01], [0.01, 0.2]])
    L2, S2 = lqr(F, G2, Q, R2)
    gain2 = np.linalg.solve(R2 + G2.T @ S2 @ G2, G2.T @ S2 @ F)
    assert L2.shape == (2, 2) and np.allclose(L2, gain2, rtol=1e-12, atol=0)
    assert np.allclose(S2, Q + F.T @ S2 @ F - F.T @ S2 @ G2 @ gain2, rtol=1e-10, atol=0)


def test_lqr_takes_integer_weights_and_a_scalar_r(lin):
    L, S = lqr(lin.F.tolist(), lin.G.tolist(), [[30, 0], [0, 2]], 1)
    L_f, S_f = lqr(lin.F, lin.G, np.diag([30.0, 2.0]), np.array([[1.0]]))
    assert np.allclose(L, L_f, rtol=1e-12, atol=0) and np.allclose(S, S_f, rtol=1e-12, atol=0)


def test_the_weights_are_refused_with_the_message(lin):
    for Q, R, message in (
            (np.eye(3), [[0.01]], "Q must be (2, 2) and R (1, 1), got shapes (3, 3) and (1, 1)"),
            (np.eye(2), np.eye(2), "Q must be (2, 2) and R (1, 1), got shapes (2, 2) and (2, 2)"),
            ([[1.0, 2.0], [0.0, 1.0]], [[0.01]], "Q must be symmetric positive semi-definite, got [[1.0, 2.0], [0.0, 1.0]]"),
            (np.diag([1.0, -1e-3]), [[0.01]], "Q must be symmetric positive semi-definite, got [[1.0, 0.0], [0.0, -0.001]]"),
            (np.eye(2), [[0.0]], "R must be symmetric positive definite, got [[0.0]]"),
            (np.eye(2), -0.5, "R must be symmetric positive definite, got [[-0.5]]")):
        with raises(message):
            Tracker(lin, Q, R, u_max=10.0)
    with raises("R must be symmetric positive definite, got [[1.0, 0.5], [0.0, 1.0]]"):
        lqr(lin.F, np.column_stack([lin.G, lin.G[::-1]]), np.eye(2), [[1.0, 0.5], [0.0, 1.0]])
    # a Q with a zero eigenvalue is semi-definite: kept (the velocity left free)
    t = Tracker(lin, np.diag([1.0, 0.0]), 0.01, u_max=10.0)
    assert t.Q.tolist() == [[1.0, 0.0], [0.0, 0.0]] and t.R.tolist() == [[0.01]]
    for bad in (0, -1.0, float("nan")):
        with raises(f"u_max must be > 0, got {bad!r}"):
            Tracker(lin, np.eye(2), 0.01, u_max=bad)
    assert Tracker(lin, np.eye(2), 0.01, u_max=1e-9).u_max == 1e-9


def test_the_tracker_acts_by_the_control_law_by_hand(lin):
    Q, R = np.diag([40.0, 3.0]), 0.02
    t = Tracker(lin, Q, R, u_max=50.0)
    L, _ = lqr(lin.F, lin.G, Q, R)
    assert np.array_equal(t.L, L) and t.G.shape == (2, 1) and t.u_max == 50.0 and type(t.u_max) is float
    r, r_next, x_hat = np.array([0.3, -0.2]), np.array([0.28, -0.25]), np.array([0.35, -0.1])
    # u = G⁺ (r' − F r) − L (x̂ − r), G⁺ = Gᵀ / (GᵀG)
    ff = float(lin.G @ (r_next - lin.F @ r) / (lin.G @ lin.G))
    assert t.feed_forward(r, r_next) == pytest.approx(ff, rel=1e-12)
    u = ff - float(L[0] @ (x_hat - r))
    assert abs(u) < 50.0
    assert t.act(x_hat, r, r_next) == (pytest.approx(u, rel=1e-12), False)
    # the bound itself does not count as saturation; half of it does
    exact = t.act(x_hat, r, r_next)[0]
    assert Tracker(lin, Q, R, u_max=abs(exact)).act(x_hat, r, r_next) == (exact, False)
    below = Tracker(lin, Q, R, u_max=abs(u) * 0.5)
    assert below.act(x_hat, r, r_next) == (math.copysign(abs(u) * 0.5, u), True)
    # the excess cost of an estimate error Σ, by the formula
    Sigma = np.array([[0.01, 0.002], [0.002, 0.03]])
    G = lin.G.reshape(2, 1)
    want = float(np.trace(L.T @ (G.T @ t.S @ G + R) @ L @ Sigma))
    assert t.excess(Sigma) == pytest.approx(want, rel=1e-12) and want > 0


def test_the_tracker_keeps_integer_weights_as_floats_and_takes_any_two_state_model():
    # a model whose position feeds the velocity (F₁₀ ≠ 0), unlike the cart's
    lin = SimpleNamespace(F=np.array([[1.0, 0.1], [0.3, 0.9]]), G=np.array([0.02, 0.2]))
    t = Tracker(lin, [[4, 0], [0, 1]], 1, u_max=100.0)
    assert t.Q.dtype == np.float64 and t.R.dtype == np.float64  # so that a weight scaled in place keeps its fractions
    r, r_next = np.array([0.5, -1.0]), np.array([0.4, 0.2])
    # G⁺ (r' − F r) = Gᵀ (r' − F r) / GᵀG: F r = (0.4, −0.75), r' − F r = (0, 0.95), so 0.19 / 0.0404
    assert t.feed_forward(r, r_next) == pytest.approx(0.19 / 0.0404, rel=1e-12)


def test_excess_cost_takes_a_flat_g_and_a_scalar_r():
    # L² (b² S + r) σ² with L = 2, S = 3, b = 0.5, r = 0.1, σ² = 0.04: 4 · 0.85 · 0.04 = 0.136
    assert excess_cost(np.array([[2.0]]), np.array([[3.0]]), [0.5], 0.1, [[0.04]]) == pytest.approx(0.136)
    # two states, two inputs: G (2, 2) passed flat in row order
    L, S, G = np.array([[1.0, 0.5], [0.0, 2.0]]), np.diag([2.0, 1.0]), np.array([[1.0, 0.0], [0.5, 1.0]])
    R, Sigma = np.diag([0.1, 0.2]), np.diag([0.3, 0.05])
    want = float(np.trace(L.T @ (G.T @ S @ G + R) @ L @ Sigma))
    assert excess_cost(L, S, G.ravel(), R, Sigma) == pytest.approx(want, rel=1e-12)


# -- model ------------------------------------------------------------------------------------------------
def test_the_linear_cart_of_implicit_damping_by_hand(other_cart):
    model = load_model(other_cart)
    assert cart_mass_damping(model) == (pytest.approx(3.0), 0.7)
    # one physics step: v' = (m v + h u) / (m + h b), x' = x + h v', so with k = 1 / (m + h b)
    # A = [[1, h m k], [0, m k]], B = [h² k, h k]; three steps F = A³, G = A² B + A B + B
    h, m, b = 0.02, 3.0, 0.7
    k = 1 / (m + h * b)
    A, B = np.array([[1, h * m * k], [0, m * k]]), np.array([h * h * k, h * k])
    lin = linear_cart(model, 3)
    assert np.allclose(lin.F, A @ A @ A, rtol=1e-12, atol=0)
    assert np.allclose(lin.G, A @ A @ B + A @ B + B, rtol=1e-12, atol=0)
    assert (lin.dt, lin.mass, lin.damping) == (pytest.approx(0.06), pytest.approx(3.0), 0.7)
    one = linear_cart(model, 1)  # the boundary: one step is A and B themselves
    assert np.allclose(one.F, A, rtol=1e-12, atol=0) and np.allclose(one.G, B, rtol=1e-12, atol=0)
    # an assumed mass and damping replace the model's
    m2, b2 = 5.0, 2.5
    k2 = 1 / (m2 + h * b2)
    other = linear_cart(model, 1, damping=b2, mass=m2)
    assert np.allclose(other.F, [[1, h * m2 * k2], [0, m2 * k2]], rtol=1e-12, atol=0)
    assert np.allclose(other.G, [h * h * k2, h * k2], rtol=1e-12, atol=0) and (other.mass, other.damping) == (5.0, 2.5)
    with raises("frame_skip must be >= 1, got 0"):
        linear_cart(model, 0)
    # Q = σ² G Gᵀ
    assert np.allclose(lin.Q(0.4), 0.16 * np.outer(lin.G, lin.G), rtol=1e-12, atol=0)


def test_a_problem_derives_what_it_is_not_given(other_cart):
    sc = dataclasses.replace(SCENARIOS["mismatch"], frame_skip=2, disturbance_std=0.3)
    p = CartProblem(sc, model_file=other_cart)
    assert p.scenario is sc and p.true_model.damping == 0.7 and p.true_model.dt == pytest.approx(0.04)
    assert p.assumed.damping == pytest.approx(4.0 * 0.7) and p.assumed.mass == pytest.approx(3.0)
    assert np.allclose(p.assumed.F, linear_cart(p.model, 2, damping=2.8).F, rtol=1e-12, atol=0)
    assert np.allclose(p.Q, p.assumed.Q(0.3), rtol=1e-12, atol=0)  # the assumed model's G, not the true one's
    assert type(p.sensor).__name__ == "GaussianPosition" and p.sensor.sigma == 0.03  # σ from the MJCF's noise
    out = CartProblem("outliers", model_file=other_cart).sensor
    assert (type(out).__name__, out.sigma, out.p_outlier) == ("OutlierPosition", 0.03, 0.08)
    assert CartProblem("gaussian").sensor.sigma == 0.05  # models/cart.xml by default
    wide = dataclasses.replace(SCENARIOS["outliers"], sensor_kwargs={"sigma": 0.2, "p_outlier": 0.3})
    assert (CartProblem(wide).sensor.sigma, CartProblem(wide).sensor.p_outlier) == (0.2, 0.3)  # the scenario's kwargs
    given_lin, given_Q, given_sensor = linear_cart(p.model, 2, damping=9.0), np.diag([1e-3, 2e-3]), object()
    q = CartProblem(sc, model_file=other_cart, sensor=given_sensor, assumed=given_lin, Q=given_Q)
    assert q.assumed is given_lin and q.Q is given_Q and q.sensor is given_sensor
    assert np.allclose(CartProblem(sc, model_file=other_cart, assumed=given_lin).Q, given_lin.Q(0.3), rtol=1e-12,
                       atol=0)


def test_a_simulated_run_is_the_linear_model_driven_by_its_seeded_draws(other_cart):
    sc = dataclasses.replace(SCENARIOS["gaussian"], steps=5, frame_skip=3, control_amplitude=1.5,
                             control_period=0.5, disturbance_std=0.3, x0_std=(0.2, 0.05))
    p = CartProblem(sc, model_file=other_cart)
    F, G = p.true_model.F, p.true_model.G
    assert p.simulate([]) == []
    runs = p.simulate([7, 12])
    assert [r.seed for r in runs] == [7, 12] and runs[0].scenario is sc
    t = np.arange(5) * 0.06  # steps of 3 × 0.02 s
    u = 1.5 * np.cos(2 * math.pi * t / 0.5)
    for run in runs:
        truth_ss, meas_ss, filt_ss = np.random.SeedSequence(run.seed).spawn(3)
        rng = np.random.default_rng(truth_ss)
        x = rng.normal(0.0, (0.2, 0.05))
        w = 0.3 * rng.standard_normal(5)
        truth = []
        for k in range(5):  # x_{k+1} = F x_k + G (u_k + w_k): MuJoCo's implicit damping is this model exactly
            x = F @ x + G * (u[k] + w[k])
            truth.append(x)
        assert np.allclose(run.truth, truth, rtol=0, atol=1e-12) and run.truth.shape == (5, 2)
        meas = np.random.default_rng(meas_ss)
        z = [xk[0] + 0.03 * meas.standard_normal() for xk in truth]
        assert run.measurements.shape == (5, 1) and np.allclose(run.measurements[:, 0], z, rtol=0, atol=1e-12)
        assert np.allclose(run.controls, u, rtol=1e-12, atol=0) and np.allclose(run.times, t + 0.06, rtol=1e-12)
        assert run.x0_mean.tolist() == [0.0, 0.0] and np.allclose(run.P0, np.diag([0.04, 0.0025]), rtol=1e-12)
        assert (run.filter_seed.entropy, run.filter_seed.spawn_key) == (filt_ss.entropy, filt_ss.spawn_key) == (
            run.seed, (2,))
    assert not np.allclose(runs[0].truth, runs[1].truth)
    # one seed alone gives the same run as in a batch
    assert np.array_equal(p.simulate([12])[0].truth, runs[1].truth)


# -- closed loop ------------------------------------------------------------------------------------------
class _Scripted:
    """A controller that plays given forces and records what it was asked."""

    def __init__(self, forces, Q=((3.0, 0.0), (0.0, 0.5)), R=((0.2,),)):
        self.forces, self.Q, self.R, self.asked = list(forces), np.array(Q), np.array(R), []

    def act(self, x_hat, r, r_next):
        self.asked.append((np.array(x_hat, dtype=float), tuple(r), tuple(r_next)))
        u = self.forces[len(self.asked) - 1]
        return u, abs(u) > 2.0


class _Watched:
    """Cart-v0 seen through: each step's info and action kept; a reading made NaN, or a truncation, on cue."""

    def __init__(self, env, nan_at=(), truncate_at=None):
        self.env, self.nan_at, self.truncate_at, self.infos, self.actions = env, nan_at, truncate_at, [], []
        self.dt = env.dt

    def target_at(self, t):
        return self.env.target_at(t)

    def _keep(self, info):
        if len(self.infos) in self.nan_at:
            info = {**info, "measurement": np.full(1, np.nan)}
        self.infos.append(info)
        return info

    def reset(self, seed=None, options=None):
        self.reset_args = (seed, options)
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, self._keep(info)

    def step(self, action):
        self.actions.append(action)
        obs, rew, term, trunc, info = self.env.step(action)
        return obs, rew, term, trunc or len(self.actions) == self.truncate_at, self._keep(info)


@pytest.fixture
def ticking(monkeypatch):
    """closed_loop's clock made a counter: each perf_counter() call one second later."""
    count = iter(range(10**6))
    monkeypatch.setattr(closed_loop, "time", SimpleNamespace(perf_counter=lambda: float(next(count))))


def test_the_truth_loop_acts_on_the_state_and_costs_by_hand(short, ticking):
    problem = CartProblem(dataclasses.replace(SCENARIOS["gaussian"], x0_std=(0.3, 0.05)))
    forces = [1.5, -2.5, 0.75, 3.0, -0.5]
    ctl = _Scripted(forces)
    env = _Watched(closed_loop.make_env(problem, disturbance_std=0.0))
    run = closed_loop.run_loop(problem, "truth", ctl, seed=5, steps=5, env=env)
    # the start: x0 ~ N(0, 0.3²) from the seed's first child, at rest
    x0 = np.random.default_rng(np.random.SeedSequence(5).spawn(2)[0]).normal(0.0, 0.3)
    assert env.reset_args == (5, {"x0": x0}) and run.truth[0].tolist() == [x0, 0.0]
    # no disturbance: x_{k+1} = F x_k + G u_k, the force as the float32 action Cart-v0 took
    F, G = problem.true_model.F, problem.true_model.G
    x = run.truth[0]
    for k in range(4):
        x = F @ x + G * float(np.float32(forces[k]))
        assert np.allclose(run.truth[k + 1], x, rtol=0, atol=1e-12)
    assert [a.dtype for a in env.actions] == [np.float32] * 5 and [a.tolist() for a in env.actions] == [
        [np.float32(u)] for u in forces]
    # the sine target, A = 1 m, period 4 s: r(t) = (sin(π t / 2), π/2 cos(π t / 2)), t = 0.05 k
    t = 0.05 * np.arange(5)
    ref = np.column_stack([np.sin(np.pi * t / 2), np.pi / 2 * np.cos(np.pi * t / 2)])
    assert np.allclose(run.reference, ref, rtol=0, atol=1e-12)
    nxt = np.column_stack([np.sin(np.pi * (t + 0.05) / 2), np.pi / 2 * np.cos(np.pi * (t + 0.05) / 2)])
    for k, (x_hat, r, r_next) in enumerate(ctl.asked):
        assert np.array_equal(x_hat, run.truth[k]) and np.allclose(r, ref[k]) and np.allclose(r_next, nxt[k])
    assert np.array_equal(run.estimate, run.truth) and np.array_equal(run.filtered, run.truth)
    assert run.forces.tolist() == forces and run.saturated.tolist() == [False, True, False, True, False]
    assert run.forces[run.saturated].tolist() == [-2.5, 3.0]  # a mask that picks the saturated steps
    # cost eᵀQe + R u², Q = diag(3, 0.5), R = 0.2 (the controller's)
    e = run.truth - ref
    costs = 3.0 * e[:, 0] ** 2 + 0.5 * e[:, 1] ** 2 + 0.2 * np.square(forces)
    assert np.allclose(run.costs, costs, rtol=1e-12, atol=0)
    assert (run.scenario, run.estimator, run.seed) == ("gaussian", "truth", 5)
    # the summaries: mean cost, RMS and max |x − r|, the estimator's RMSE (0 on the truth)
    assert run.cost == pytest.approx(costs.mean(), rel=1e-12)
    assert run.rms_error == pytest.approx(math.sqrt(np.mean(e[:, 0] ** 2)), rel=1e-12)
    assert run.max_error == pytest.approx(np.abs(e[:, 0]).max(), rel=1e-12) and run.estimator_rmse == 0.0
    # five clock reads a step (t0, t1, t2, t3 and the end): estimator 2 s a step, controller 1 s
    assert (run.seconds_estimator, run.seconds_controller) == (10.0, 5.0)
    # Q and R given weigh the cost instead
    again = closed_loop.run_loop(problem, "truth", _Scripted(forces), seed=5, steps=5, disturbance_std=0.0,
                                 Q=np.diag([1.0, 2.0]), R=[[0.4]])
    assert np.allclose(again.costs, e[:, 0] ** 2 + 2.0 * e[:, 1] ** 2 + 0.4 * np.square(forces), rtol=1e-12, atol=0)


def test_a_filter_in_the_loop_is_updated_then_acted_on_then_predicted(ticking):
    problem = CartProblem(dataclasses.replace(SCENARIOS["gaussian"], x0_std=(0.3, 0.05)))
    forces = [1.0, -0.5, 2.5, 0.25, -1.0, 0.5]
    ctl = _Scripted(forces)
    env = _Watched(closed_loop.make_env(problem), nan_at=(2,), truncate_at=5)
    run = closed_loop.run_loop(problem, "kf", ctl, seed=8, steps=6, env=env)
    assert len(run.truth) == len(run.forces) == len(run.costs) == len(run.saturated) == 5  # truncated at step 5
    # the truncated step's update and control are timed (the per-step time divides by 5 steps); no predict follows
    assert (run.seconds_estimator, run.seconds_controller) == (9.0, 5.0)
    # the same KF by hand: prior N(0, diag(0.3², 0.05²)), the reading (none when NaN), act, predict
    kf = filter_for("kf", problem, np.zeros(2), np.diag([0.09, 0.0025]), seed=np.random.SeedSequence(8).spawn(2)[1])
    for k in range(5):
        z = env.infos[k]["measurement"]
        kf.update(None if k == 2 else z)
        assert np.allclose(run.filtered[k], kf.x, rtol=1e-12, atol=0) and np.array_equal(ctl.asked[k][0], run.filtered[k])
        assert np.array_equal(run.truth[k], env.infos[k]["truth"])
        kf.predict(float(np.float32(forces[k])))
    assert np.array_equal(run.estimate, run.filtered)
    assert run.estimator_rmse == pytest.approx(math.sqrt(np.mean((run.filtered[:, 0] - run.truth[:, 0]) ** 2)))


def test_a_lagged_estimate_is_the_smoothers_l_steps_back():
    problem = CartProblem("gaussian")
    forces = [1.0, -0.5, 2.5, 0.25, -1.0, 0.5]
    ctl = _Scripted(forces)
    env = _Watched(closed_loop.make_env(problem))
    run = closed_loop.run_loop(problem, "lag:2", ctl, seed=4, steps=6, n_particles=40, env=env)
    pf = filter_for("pf", problem, np.zeros(2), np.diag([0.01, 0.01]), seed=np.random.SeedSequence(4).spawn(2)[1],
                    n_particles=40)
    lag = FixedLag(2)
    for k in range(6):
        pf.update(env.infos[k]["measurement"])
        assert np.array_equal(run.filtered[k], pf.x)
        lag(k, pf)
        # before two steps have passed, the estimate of the first state given all so far
        want = lag.estimates[k - 2] if k >= 2 else lag._estimate(k)
        assert np.array_equal(run.estimate[k], want) and np.array_equal(ctl.asked[k][0], want)
        pf.predict(float(np.float32(forces[k])))
    assert not np.array_equal(run.estimate, run.filtered)


def test_run_loop_makes_its_env_with_the_target_and_its_filter_with_1000_particles(monkeypatch):
    problem = CartProblem("gaussian")
    made = []

    def spy(name, problem, x0, P0, **kw):
        made.append((name, kw["n_particles"]))
        return filter_for(name, problem, x0, P0, **kw)

    monkeypatch.setattr(closed_loop, "filter_for", spy)
    run = closed_loop.run_loop(problem, "pf", _Scripted([0.5, 0.5]), seed=2, steps=2, target="waypoints")
    assert made == [("pf", 1000)]
    # the waypoints of Cart-v0 reset with the run's seed: the target moves from 0 towards the first one in 4 s
    env = closed_loop.make_env(problem, target="waypoints")
    env.reset(seed=2)
    assert np.allclose(run.reference, [env.target_at(0.0), env.target_at(0.05)], rtol=1e-12, atol=0)
    assert run.reference[0].tolist() == [0.0, env._waypoints[1] / 4.0]


def test_run_loop_refuses_an_estimator_the_scenario_does_not_admit():
    with raises("kf does not apply to scenario 'range' (its sensor is beacon)"):
        closed_loop.run_loop(CartProblem("range"), "kf", _Scripted([0.0]), seed=0, steps=1)


def test_make_env_takes_the_scenarios_settings():
    sc = dataclasses.replace(SCENARIOS["outliers"], frame_skip=3, disturbance_std=0.7)
    env = closed_loop.make_env(CartProblem(sc))
    assert type(env).__name__ == "CartEnv"  # unwrapped: no time limit
    assert (env.target, env.amplitude, env.period, env.frame_skip, env.disturbance_std) == ("sine", 1.0, 4.0, 3, 0.7)
    assert env.dt == pytest.approx(0.03) and type(env.sensor).__name__ == "OutlierPosition"
    assert (env.sensor.p_outlier, env.sensor.low, env.sensor.high) == (0.08, -4.0, 4.0)
    other = closed_loop.make_env(CartProblem(sc), target="waypoints", disturbance_std=0.0, amplitude=0.5, period=2.0)
    assert (other.target, other.amplitude, other.period, other.disturbance_std) == ("waypoints", 0.5, 2.0, 0.0)


def _loop(seed, estimate, truth, costs=None):
    return SimpleNamespace(seed=seed, estimate=np.asarray(estimate, float), truth=np.asarray(truth, float),
                           costs=np.asarray(costs if costs is not None else np.zeros(len(truth)), float))


def test_measured_sigma_pools_the_errors_after_burn_in_by_hand():
    truth = np.zeros((4, 2))
    # errors after burn-in 1: (1, 0), (−1, 2), (0, −2) and, from the second run, (2, 2), (−2, −2), (0, 0)
    a = _loop(0, [[50.0, 50.0], [1.0, 0.0], [-1.0, 2.0], [0.0, -2.0]], truth)
    b = _loop(1, [[-9.0, 9.0], [2.0, 2.0], [-2.0, -2.0], [0.0, 0.0]], truth)
    # mean 0; Σ = Σ e eᵀ / 5: xx = (1 + 1 + 4 + 4) / 5 = 2, vv = (4 + 4 + 4 + 4) / 5 = 3.2, xv = (−2 + 4 + 4) / 5 = 1.2
    assert closed_loop.measured_sigma([a, b], burn_in=1) == pytest.approx(np.array([[2.0, 1.2], [1.2, 3.2]]))
    # three errors are the fewest a covariance is taken from (burn-in 20 by default)
    est = np.arange(46.0).reshape(23, 2) ** 2 / 100
    assert closed_loop.measured_sigma([_loop(0, est, np.zeros((23, 2)))]) == pytest.approx(np.cov(est[20:].T))
    with raises("measured_sigma needs runs longer than burn_in = 20"):
        closed_loop.measured_sigma([_loop(0, est[:22], np.zeros((22, 2)))])
    with raises("measured_sigma needs runs longer than burn_in = 2"):
        closed_loop.measured_sigma([a], burn_in=2)


def test_paired_excess_pairs_each_run_with_its_seeds_truth_by_hand():
    # costs after burn-in 1: run means 3, 6, 2; truth means (by seed) 1, 2, 1: d = 2, 4, 1
    runs = [_loop(7, [[0, 0]] * 3, [[0, 0]] * 3, [100.0, 2.0, 4.0]),
            _loop(3, [[0, 0]] * 3, [[0, 0]] * 3, [100.0, 6.0, 6.0]),
            _loop(5, [[0, 0]] * 3, [[0, 0]] * 3, [-50.0, 1.0, 3.0])]
    truth = [_loop(3, [[0, 0]] * 3, [[0, 0]] * 3, [9.0, 1.0, 3.0]), _loop(5, [[0, 0]] * 3, [[0, 0]] * 3, [0.0, 1.0, 1.0]),
             _loop(7, [[0, 0]] * 3, [[0, 0]] * 3, [0.0, 0.5, 1.5])]
    # mean 7/3; sample sd √(((2 − 7/3)² + (4 − 7/3)² + (1 − 7/3)²) / 2) = √(7/3); CI 1.96 · sd / √3
    mean, ci = closed_loop.paired_excess(runs, truth, burn_in=1)
    assert mean == pytest.approx(7 / 3) and ci == pytest.approx(1.96 * math.sqrt(7 / 3) / math.sqrt(3))
    mean, ci = closed_loop.paired_excess(runs[:2], truth, burn_in=1)  # two seeds: d = 2, 4, sd √2
    assert mean == pytest.approx(3.0) and ci == pytest.approx(1.96 * math.sqrt(2) / math.sqrt(2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one seed: no interval, and no warning from a spread of one value
        mean, ci = closed_loop.paired_excess(runs[:1], truth, burn_in=1)
    assert mean == pytest.approx(2.0) and math.isnan(ci)
    # the default burn-in of 20 steps
    long = [_loop(0, np.zeros((22, 2)), np.zeros((22, 2)), [1000.0] * 20 + [3.0, 5.0])]
    assert closed_loop.paired_excess(long, [_loop(0, np.zeros((22, 2)), np.zeros((22, 2)), np.ones(22))]) == (
        pytest.approx(3.0), pytest.approx(math.nan, nan_ok=True))
