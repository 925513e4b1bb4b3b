"""The cart tracked in closed loop: a controller acting on an estimator's estimate, in Cart-v0.

Each step, in this order: read the noisy reading z_k, ``update`` the estimator, act on its
estimate x̂_k (certainty equivalence), step the real ``testbed/Cart-v0`` with the force, then
``predict`` with the force applied. The estimators are those of the comparison harness
(:func:`estimation.cart.compare.filter_for`: ``kf``, ``ekf``, ``ukf``, ``pf``, ``apf``), ``truth``
(MuJoCo's exact state: the lower bound) and ``lag:L`` (the particle filter's fixed-lag
smoothed estimate of the state L steps back: what delay costs). Every estimator of one seed
sees the same start, disturbances and readings (Cart-v0 draws them from its seeded
generator in an order that does not depend on the forces), so costs compare in pairs.

The cost of a run is the mean over its steps of eᵀQe + R u², e = x − r the true tracking
error; with it come the RMS tracking error, the share of steps the force saturated, the
estimator's RMSE inside the loop and the time per step of the estimator and of the controller.

    from estimation.cart.closed_loop import run_loop
    run = run_loop(problem, "pf", tracker, seed=0, steps=200)
    run.cost, run.rms_error, run.saturated.mean()
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

import sim  # noqa: F401  (registers the environments)

from ..smoothing import FixedLag
from .compare import filter_for
from .model import CartProblem
from .scenarios import applicable, parse_estimator


@dataclass
class LoopRun:
    """One estimator and controller on one seed: each step's true state, reference, estimate acted
    on, force and cost (index k: the state when acting at step k)."""

    scenario: str
    estimator: str
    seed: int
    truth: np.ndarray  # (T, 2)
    reference: np.ndarray  # (T, 2)
    estimate: np.ndarray  # (T, 2) the x̂ the controller acted on
    filtered: np.ndarray  # (T, 2) the estimator's x̂_{k|k} (its own RMSE)
    forces: np.ndarray  # (T,)
    costs: np.ndarray  # (T,) eᵀQe + R u²
    saturated: np.ndarray  # (T,) bool
    seconds_estimator: float
    seconds_controller: float

    @property
    def cost(self) -> float:
        return float(self.costs.mean())

    @property
    def rms_error(self) -> float:
        return float(np.sqrt(np.mean((self.truth[:, 0] - self.reference[:, 0]) ** 2)))

    @property
    def estimator_rmse(self) -> float:
        return float(np.sqrt(np.mean((self.filtered[:, 0] - self.truth[:, 0]) ** 2)))

    @property
    def max_error(self) -> float:
        return float(np.max(np.abs(self.truth[:, 0] - self.reference[:, 0])))


def make_env(problem: CartProblem, *, target: str = "sine", disturbance_std: float | None = None,
             amplitude: float = 1.0, period: float = 4.0):
    """Cart-v0 with the scenario's sensor, physics step and disturbance (unwrapped: no time limit)."""
    sc = problem.scenario
    return gym.make("testbed/Cart-v0", target=target, amplitude=amplitude, period=period, frame_skip=sc.frame_skip,
                    sensor=sc.sensor, sensor_kwargs=dict(sc.sensor_kwargs),
                    disturbance_std=sc.disturbance_std if disturbance_std is None else disturbance_std,
                    max_episode_steps=None).unwrapped


def run_loop(problem: CartProblem, estimator: str, controller, *, seed: int, steps: int, n_particles: int = 1000,
             env=None, target: str = "sine", disturbance_std: float | None = None, Q=None, R=None) -> LoopRun:
    """One closed-loop run (see the module docstring). ``controller.act(x̂, r, r_next) -> (u, saturated)``;
    Q, R (default: the controller's) weigh the cost."""
    base, lag = parse_estimator(estimator)
    if not applicable(base, problem.scenario):
        raise ValueError(f"{estimator} does not apply to scenario {problem.scenario.name!r} (its sensor is "
                         f"{problem.scenario.sensor})")
    env = env if env is not None else make_env(problem, target=target, disturbance_std=disturbance_std)
    Q = np.asarray(controller.Q if Q is None else Q, dtype=np.float64)
    R = float(np.ravel(controller.R if R is None else R)[0])
    sc = problem.scenario
    truth_ss, filter_ss = np.random.SeedSequence(seed).spawn(2)
    x0 = float(np.random.default_rng(truth_ss).normal(0.0, sc.x0_std[0]))
    P0 = np.diag(np.square(sc.x0_std))
    _, info = env.reset(seed=seed, options={"x0": x0})
    f = None if base == "truth" else filter_for(base, problem, np.zeros(2), P0, seed=filter_ss,
                                                n_particles=n_particles)
    smoother = FixedLag(lag) if lag else None
    dt = env.dt
    T = int(steps)
    truth, ref, used, filt = (np.zeros((T, 2)) for _ in range(4))
    forces, costs, sat = np.zeros(T), np.zeros(T), np.zeros(T, dtype=bool)
    t_est = t_ctrl = 0.0
    for k in range(T):
        x_true, z, t = info["truth"], info["measurement"], info["time"]
        t0 = time.perf_counter()
        if f is None:
            x_hat = filt[k] = x_true
        else:
            f.update(None if np.isnan(z).any() else z)
            filt[k] = f.x
            x_hat = f.x
            if smoother is not None:
                smoother(k, f)
                back = smoother.estimates.get(k - lag)
                x_hat = back if back is not None else smoother._estimate(min(k, lag))
        r, r_next = env.target_at(t), env.target_at(t + dt)  # the task's, not the controller's work
        t1 = time.perf_counter()
        u, saturated = controller.act(x_hat, r, r_next)
        t2 = time.perf_counter()
        r = np.array(r)
        e = x_true - r
        truth[k], ref[k], used[k], forces[k], sat[k] = x_true, r, x_hat, u, saturated
        costs[k] = float(e @ Q @ e) + R * u * u
        t_est += t1 - t0  # counted before the step: a run cut short keeps its last step's times
        t_ctrl += t2 - t1
        _, _, _, truncated, info = env.step(np.array([u], dtype=np.float32))
        if truncated:  # unstable physics: the run ends here
            T = k + 1
            break
        t3 = time.perf_counter()
        if f is not None:
            f.predict(float(np.float32(u)))  # the force the env applied: the float32 action
        t_est += time.perf_counter() - t3
    return LoopRun(sc.name, estimator, seed, truth[:T], ref[:T], used[:T], filt[:T], forces[:T], costs[:T], sat[:T],
                   t_est, t_ctrl)


def measured_sigma(runs: list[LoopRun], burn_in: int = 20) -> np.ndarray:
    """The covariance of the estimate acted on minus the truth, pooled over the runs' steps after
    ``burn_in`` (the Σ of the separation principle, as the loop saw it)."""
    err = np.concatenate([r.estimate[burn_in:] - r.truth[burn_in:] for r in runs])
    if len(err) < 3:
        raise ValueError(f"measured_sigma needs runs longer than burn_in = {burn_in}")
    return np.cov(err.T)


def paired_excess(runs: list[LoopRun], truth_runs: list[LoopRun], burn_in: int = 20) -> tuple[float, float]:
    """``(mean, 95% CI)`` of the cost per step above acting on the truth, seed by seed (after
    ``burn_in``, when the estimate has settled)."""
    by_seed = {r.seed: r for r in truth_runs}
    d = np.array([r.costs[burn_in:].mean() - by_seed[r.seed].costs[burn_in:].mean() for r in runs])
    ci = 1.96 * d.std(ddof=1) / math.sqrt(len(d)) if len(d) > 1 else math.nan
    return float(d.mean()), float(ci)
