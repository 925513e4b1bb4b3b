import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

from estimation.cart import SCENARIOS, CartProblem
from estimation.mcmc import autocorrelation, effective_sample_size, gibbs, metropolis_hastings, split_rhat
from estimation.sysid import identify, tuned_vs_mistuned
from learning.mc_eval import mc_evaluate, soft_shortest_path_policy
from learning.planning import model_arrays, policy_evaluation
from sim.discretize import MazeCells
from sim.layouts import load_layout
from sim.maze_model import tabular_model


def test_mh_conjugate_normal_mean():
    """x_i ~ N(mu, 1), mu ~ N(0, 10^2): the posterior is normal with known mean and variance."""
    rng = np.random.default_rng(0)
    data = rng.normal(1.5, 1.0, size=40)
    prec = 1 / 100 + len(data)
    post_mean, post_sd = data.sum() / prec, math.sqrt(1 / prec)
    res = metropolis_hastings(lambda m: -0.5 * m[0] ** 2 / 100 - 0.5 * np.sum((data - m[0]) ** 2), [0.0], 20000,
                              proposal_scale=0.3, adapt=True, burn_in=2000, seed=1)
    ess = effective_sample_size(res.samples[:, 0])
    assert abs(res.mean[0] - post_mean) < 4 * post_sd / math.sqrt(ess)
    assert res.samples[:, 0].std() == pytest.approx(post_sd, rel=0.05)


def test_mh_beta_binomial_with_a_non_symmetric_proposal():
    """7 successes in 20, Beta(2, 2) prior: posterior Beta(9, 15). Proposal: a logit-space walk."""
    k, n, a, b = 7, 20, 2, 2

    def logp(x):
        p = x[0]
        if not 0 < p < 1:
            return -np.inf
        return (k + a - 1) * math.log(p) + (n - k + b - 1) * math.log(1 - p)

    def draw(x, rng):
        z = math.log(x[0] / (1 - x[0])) + 0.8 * rng.standard_normal()
        return [1 / (1 + math.exp(-z))]

    def log_q(to, frm):  # density of `to` under a logit walk from `frm`: normal in z times |dz/dp|
        zt, zf = (math.log(v[0] / (1 - v[0])) for v in (to, frm))
        return -0.5 * ((zt - zf) / 0.8) ** 2 - math.log(to[0] * (1 - to[0]))

    res = metropolis_hastings(logp, [0.5], 20000, proposal=(draw, log_q), burn_in=1000, seed=2)
    post = stats.beta(k + a, n - k + b)
    ess = effective_sample_size(res.samples[:, 0])
    assert abs(res.mean[0] - post.mean()) < 4 * post.std() / math.sqrt(ess)
    assert res.samples[:, 0].std() == pytest.approx(post.std(), rel=0.06)
    lo, hi = res.interval()[0]
    assert lo == pytest.approx(post.ppf(0.025), abs=0.02) and hi == pytest.approx(post.ppf(0.975), abs=0.02)


def test_mh_acceptance_near_044_on_1d_normal_when_tuned():
    res = metropolis_hastings(lambda x: -0.5 * x[0] ** 2, [3.0], 20000, proposal_scale=10.0, adapt=True,
                              burn_in=5000, seed=3)
    assert 0.39 < res.acceptance_rate < 0.49
    assert 1.5 < res.scale < 3.5  # the optimal random-walk scale in 1-D is about 2.4


def test_gibbs_bivariate_normal_rho_09():
    rho = 0.9
    sd = math.sqrt(1 - rho**2)
    cond = [lambda x, rng: rho * x[1] + sd * rng.standard_normal(),
            lambda x, rng: rho * x[0] + sd * rng.standard_normal()]
    res = gibbs(cond, [0.0, 0.0], 30000, burn_in=500, seed=4)
    s = res.samples
    ess = min(effective_sample_size(s[:, 0]), effective_sample_size(s[:, 1]))
    assert np.all(np.abs(s.mean(axis=0)) < 4 / math.sqrt(ess))
    assert np.corrcoef(s.T)[0, 1] == pytest.approx(rho, abs=0.02)
    assert s.std(axis=0) == pytest.approx([1, 1], rel=0.05)
    assert ess < 0.3 * len(s)  # strong correlation makes Gibbs mix slowly


def test_diagnostics():
    rng = np.random.default_rng(5)
    iid = rng.standard_normal(4000)
    assert effective_sample_size(iid) == pytest.approx(4000, rel=0.15)
    ar = np.zeros(4000)
    for t in range(1, 4000):
        ar[t] = 0.9 * ar[t - 1] + rng.standard_normal()
    assert effective_sample_size(ar) == pytest.approx(4000 * 0.1 / 1.9, rel=0.35)
    assert autocorrelation(ar)[1] == pytest.approx(0.9, abs=0.03)
    good = rng.standard_normal((4, 1000))
    assert split_rhat(good) < 1.01
    stuck = good + np.array([[0], [0], [0], [3]])
    assert split_rhat(stuck) > 1.2


def test_mh_bad_inputs():
    with pytest.raises(ValueError, match="proposal_scale must be > 0"):
        metropolis_hastings(lambda x: 0.0, [0.0], 10, proposal_scale=0.0)
    with pytest.raises(ValueError, match="log_density\\(x0\\) must be finite"):
        metropolis_hastings(lambda x: -np.inf, [0.0], 10)
    with pytest.raises(ValueError, match="burn_in >= 1"):
        metropolis_hastings(lambda x: 0.0, [0.0], 10, adapt=True)
    with pytest.raises(ValueError, match="one conditional per component"):
        gibbs([lambda x, r: 0.0], [0.0, 0.0], 10)


def test_cart_system_identification_covers_the_truth_and_tunes_a_kf():
    problem = CartProblem(dataclasses.replace(SCENARIOS["gaussian"], steps=100))
    run = problem.simulate([11])[0]
    post = identify(problem, run, n_samples=500, burn_in=300, seed=0)
    s = post.summary()
    for name in ("damping", "sigma"):
        assert s[name]["lo"] < s[name]["true"] < s[name]["hi"], (name, s[name])
    assert s["sigma"]["hi"] - s["sigma"]["lo"] < 0.03  # σ is well identified from 100 readings
    cmp = tuned_vs_mistuned(problem, post, [200, 201])
    assert cmp["posterior"]["pos_rmse"] < cmp["mistuned"]["pos_rmse"]
    assert "| damping (N s/m) | 1 |" in post.table()


@pytest.mark.parametrize("first_visit", [True, False])
def test_mc_evaluation_matches_policy_evaluation_on_the_stochastic_grid(first_visit):
    gamma, lay = 0.9, load_layout("grid3x3")
    P = tabular_model(lay, slip=0.2)
    T, R = model_arrays(P, lay.n_free, 5)
    pi = soft_shortest_path_policy(lay, epsilon=0.3)
    V = policy_evaluation(T, R, pi, gamma)
    env = MazeCells(gym.make("testbed/Maze-v0", layout="grid3x3", slip=0.2))
    starts = [c for c in lay.free_cells if c not in lay.goals]
    est = mc_evaluate(env, pi, 1400, gamma=gamma, first_visit=first_visit, seed=6, starts=starts)
    for cell in starts:
        s = lay.cell_index(cell)
        assert abs(est.V[s] - V[s]) < 4 * est.se[s], (cell, est.V[s], V[s], est.se[s])
    # a crude check that the estimates are informative, not just wide
    assert np.nanmax(est.se[[lay.cell_index(c) for c in starts]]) < 3.0


def test_tabular_model_matches_the_physics():
    lay = load_layout("labyrinth")
    P = tabular_model(lay, slip=0.0)
    env = gym.make("testbed/Maze-v0", layout="labyrinth").unwrapped
    for cell in lay.free_cells[::5]:
        if cell in lay.goals:
            continue
        for a in range(5):
            env.reset(seed=0, options={"start": cell})
            _, r, term, _, info = env.step(a)
            (p, s2, r_model, done), = P[lay.cell_index(cell)][a]
            assert (lay.cell_index(info["cell"]), r, term) == (s2, r_model, done)
