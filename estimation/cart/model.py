"""The cart on its rail as an estimation problem: its exact linear model, and seeded scenarios.

Linear model
------------
MuJoCo integrates the rail's viscous damping implicitly. For one physics step h
with mass m, damping b and force u (Euler / implicitfast)::

    v' = (m v + h u) / (m + h b),     x' = x + h v'

so one environment step (``frame_skip`` physics steps, the force held) is exactly
``x_{k+1} = F x_k + G (u_k + w_k)`` with ``x = [position, velocity]``. A random
disturbance force w_k ~ N(0, σ_w²) enters like the control, so the process noise
is ``Q = σ_w² G Gᵀ``: on scenario (a) the Kalman filter is the optimal filter.

Scenarios
---------
(a) ``gaussian`` position sensor; (b) ``outliers``: the same with ~8% wild readings;
(c) ``range`` from a beacon standing off the rail (nonlinear); (d) ``mismatch``: the
Gaussian sensor, but every filter assumes the wrong damping. The truth comes from
MuJoCo (``mujoco.rollout``, one batch over the seeds), the readings from
:mod:`sim.sensors`; every random number from the seed's ``SeedSequence``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np

from sim.sensors import make_sensor
from sim.worlds import load_model, model_path

from .scenarios import Scenario, get_scenario


@dataclass(frozen=True)
class LinearCart:
    """``x' = F x + G u`` for one env step, and the physical constants it came from."""

    F: np.ndarray
    G: np.ndarray  # (2,)
    dt: float
    mass: float
    damping: float

    def Q(self, disturbance_std: float) -> np.ndarray:
        """Process-noise covariance of a force disturbance N(0, σ²) held over the step."""
        return disturbance_std**2 * np.outer(self.G, self.G)


def cart_mass_damping(model: mujoco.MjModel) -> tuple[float, float]:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)  # MuJoCo 4 has no d.qM: mj_fullM fills the dense mass matrix
    return float(M[0, 0]), float(model.dof_damping[0])


def linear_cart(model: mujoco.MjModel, frame_skip: int, *, damping: float | None = None,
                mass: float | None = None) -> LinearCart:
    """The exact discrete model of ``frame_skip`` physics steps (optionally with assumed mass/damping)."""
    if frame_skip < 1:  # zero physics steps would be the identity, not a model of the cart
        raise ValueError(f"frame_skip must be >= 1, got {frame_skip}")
    m0, b0 = cart_mass_damping(model)
    m = m0 if mass is None else float(mass)
    b = b0 if damping is None else float(damping)
    h = float(model.opt.timestep)
    k = 1.0 / (m + h * b)
    A = np.array([[1.0, h * m * k], [0.0, m * k]])
    B = np.array([h * h * k, h * k])
    F, G = np.eye(2), np.zeros(2)
    for _ in range(frame_skip):
        F, G = A @ F, A @ G + B
    return LinearCart(F, G, h * frame_skip, m, b)


@dataclass
class CartRun:
    """One seeded run: truth from MuJoCo, the known controls, the readings."""

    scenario: Scenario
    seed: int
    truth: np.ndarray  # (T, 2): position, velocity after each step
    controls: np.ndarray  # (T,): the force applied during step k
    measurements: np.ndarray  # (T, dim_z)
    times: np.ndarray  # (T,) seconds
    x0_mean: np.ndarray
    P0: np.ndarray
    filter_seed: np.random.SeedSequence


@dataclass(frozen=True, eq=False)
class CartProblem:
    """The model, sensor and the filters' assumed dynamics for a scenario. Frozen: a variant (a
    tuned filter's assumed damping, another sensor) is ``dataclasses.replace(problem, assumed=…,
    Q=…, sensor=…)``; what is not given is derived from the scenario."""

    scenario: Scenario | str
    model_file: str | None = None
    sensor: object = None
    assumed: LinearCart | None = None
    Q: np.ndarray | None = None

    def __post_init__(self):
        sc = get_scenario(self.scenario)
        model = load_model(self.model_file or model_path("cart.xml"))
        true_model = linear_cart(model, sc.frame_skip)
        assumed = self.assumed if self.assumed is not None else \
            linear_cart(model, sc.frame_skip, damping=true_model.damping * sc.damping_factor)
        for name, value in (("scenario", sc), ("model", model), ("true_model", true_model), ("assumed", assumed),
                            ("sensor", self.sensor if self.sensor is not None else
                             make_sensor(sc.sensor, model, **sc.sensor_kwargs)),
                            ("Q", self.Q if self.Q is not None else assumed.Q(sc.disturbance_std))):
            object.__setattr__(self, name, value)  # a frozen dataclass sets its derived fields once, here

    def simulate(self, seeds: list[int]) -> list[CartRun]:
        """Truth for every seed in one ``mujoco.rollout`` batch, then each seed's readings (no seeds:
        no runs)."""
        if len(seeds) == 0:  # mujoco.rollout crashes the interpreter on a batch of no states
            return []
        sc, m = self.scenario, self.model
        T, fs = sc.steps, sc.frame_skip
        t = np.arange(T) * sc.frame_skip * m.opt.timestep
        u = sc.control_amplitude * np.cos(2 * math.pi * t / sc.control_period)
        spec_full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        nstate = mujoco.mj_stateSize(m, spec_full)
        d = mujoco.MjData(m)
        init = np.zeros((len(seeds), nstate))
        controls = np.zeros((len(seeds), T * fs, 2))  # [ctrl, qfrc_applied] held over each frame
        keys = []
        for i, seed in enumerate(seeds):
            truth_ss, meas_ss, filt_ss = np.random.SeedSequence(seed).spawn(3)
            rng = np.random.default_rng(truth_ss)
            x0 = rng.normal(0.0, sc.x0_std)
            mujoco.mj_resetData(m, d)
            d.qpos[0], d.qvel[0] = x0
            mujoco.mj_getState(m, d, init[i], spec_full)
            w = sc.disturbance_std * rng.standard_normal(T)
            controls[i, :, 0] = np.repeat(u, fs)
            controls[i, :, 1] = np.repeat(w, fs)
            keys.append((meas_ss, filt_ss))
        state, _ = mujoco.rollout.rollout(
            m, d, init, controls,
            control_spec=mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED)
        # FULLPHYSICS layout starts [time, qpos (nq), qvel (nv), ...]; keep the state after each frame.
        frames = state[:, fs - 1::fs, :]
        truth = frames[:, :, 1:1 + m.nq + m.nv][:, :, [0, m.nq]]
        runs = []
        for i, seed in enumerate(seeds):
            meas_rng = np.random.default_rng(keys[i][0])
            z = np.stack([self.sensor.sample(x, meas_rng) for x in truth[i]])
            runs.append(CartRun(sc, seed, truth[i].copy(), u.copy(), z, t + sc.frame_skip * m.opt.timestep,
                                np.zeros(2), np.diag(np.square(sc.x0_std)), keys[i][1]))
        return runs
