"""``testbed/Cart-v0``: a cart on a rail (``models/cart.xml``) following a moving target.

The action is the motor force, ``Box([-F], [F])`` with ``F`` the actuator's
control range (10 N). The observation is ``[x, v, x_target, v_target]``. The
reward is ``−(x − x_target)² − control_cost · u²``. The target is a sinusoid
(``target="sine"``, ``amplitude``, ``period``) or piecewise-linear moves between
seeded random waypoints (``target="waypoints"``).

An optional random disturbance force, N(0, ``disturbance_std``²) newtons drawn
each step, pushes the cart as well. ``info["truth"]`` is the exact state from
MuJoCo and ``info["measurement"]`` a reading of the seeded sensor model
``sensor`` (``gaussian``, ``outliers`` or ``beacon``, see :mod:`sim.sensors`).

The episode never terminates by itself; wrap it in a ``TimeLimit`` (``gymnasium.make``
does, 500 steps). Unstable physics truncates with ``info["unstable"] = True``.

Example::

    import gymnasium as gym, sim
    env = gym.make("testbed/Cart-v0", target="waypoints")
    obs, info = env.reset(seed=1)
    obs, reward, terminated, truncated, info = env.step([2.0])
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from .render import OffscreenRenderer
from .sensors import make_sensor
from .worlds import load_model, model_path, went_unstable

V_MAX = 10.0


class CartEnv(gym.Env):
    """The cart-tracking task (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        target: str = "sine",
        amplitude: float = 1.0,
        period: float = 4.0,
        frame_skip: int = 5,
        control_cost: float = 1e-3,
        disturbance_std: float = 0.0,
        sensor: str = "gaussian",
        sensor_kwargs: dict | None = None,
        model_file: str | None = None,
        render_mode: str | None = None,
        width: int = 320,
        height: int = 240,
    ):
        if target not in ("sine", "waypoints"):
            raise ValueError(f"target must be 'sine' or 'waypoints', got {target!r}")
        if not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
            raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"period must be a finite number > 0, got {period!r}")
        if not (control_cost >= 0 and disturbance_std >= 0):
            raise ValueError("control_cost and disturbance_std must be >= 0, "
                             f"got {control_cost!r} and {disturbance_std!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.model = load_model(model_file or model_path("cart.xml"))
        self.data = mujoco.MjData(self.model)
        lo, hi = self.model.jnt_range[0]
        if not (0 < amplitude <= min(-lo, hi)):
            raise ValueError(f"amplitude must be in (0, {min(-lo, hi)}] (the rail), got {amplitude!r}")
        self.target, self.amplitude, self.period = target, float(amplitude), float(period)
        self.frame_skip, self.control_cost = int(frame_skip), float(control_cost)
        self.disturbance_std = float(disturbance_std)
        self.dt = self.model.opt.timestep * self.frame_skip
        self.sensor = make_sensor(sensor, self.model, **(sensor_kwargs or {}))
        self.render_mode = render_mode

        f_lo, f_hi = self.model.actuator_ctrlrange[0]
        self._f_lo, self._f_hi = float(f_lo), float(f_hi)
        self.action_space = spaces.Box(np.float32(f_lo), np.float32(f_hi), shape=(1,), dtype=np.float32)
        self._rail = (float(lo), float(hi))
        self.observation_space = spaces.Box(np.array([lo, -V_MAX, lo, -V_MAX]), np.array([hi, V_MAX, hi, V_MAX]),
                                            dtype=np.float64)
        self._renderer = OffscreenRenderer(self.model, width, height, camera="side") if render_mode else None
        self._waypoints = np.zeros(2)

    # -- target ------------------------------------------------------------------------------
    def target_at(self, t: float) -> tuple[float, float]:
        """Target position and velocity at time ``t`` seconds."""
        if self.target == "sine":
            w = 2.0 * math.pi / self.period
            return self.amplitude * math.sin(w * t), self.amplitude * w * math.cos(w * t)
        k, frac = divmod(t / self.period, 1.0)
        k = int(k) % (len(self._waypoints) - 1)
        a, b = self._waypoints[k], self._waypoints[k + 1]
        return a + (b - a) * frac, (b - a) / self.period

    # -- gymnasium API -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        if self.target == "waypoints":
            self._waypoints = np.concatenate(([0.0], self.np_random.uniform(-self.amplitude, self.amplitude, 64)))
        if options and "x0" in options:
            self.data.qpos[0] = float(options["x0"])
        mujoco.mj_forward(self.model, self.data)
        obs = self._obs()
        return obs, self._info()

    def step(self, action):
        u = self._check_action(action)
        m, d = self.model, self.data
        d.ctrl[0] = u
        if self.disturbance_std:
            d.qfrc_applied[0] = self.disturbance_std * self.np_random.standard_normal()
        mujoco.mj_step(m, d, nstep=self.frame_skip)
        obs = self._obs()
        if went_unstable(d):  # MuJoCo has reset the diverged state: end the episode instead
            return obs, 0.0, False, True, {**self._info(), "unstable": True}
        err = obs[0] - obs[2]
        reward = -(err * err) - self.control_cost * u * u
        return obs, float(reward), False, False, self._info()

    def render(self):
        return None if self._renderer is None else self._renderer.render(self.data)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- helpers -----------------------------------------------------------------------------
    def _check_action(self, action) -> float:
        if type(action) is np.ndarray and action.shape == (1,):
            u = float(action[0])
            if self._f_lo <= u <= self._f_hi:  # False for NaN too
                return u
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (1,) or not math.isfinite(a[0]) or not (self._f_lo <= a[0] <= self._f_hi):
            raise ValueError(f"action must be one finite force in [{self._f_lo}, {self._f_hi}] N, got {action!r}")
        return float(a[0])

    def _obs(self) -> np.ndarray:
        d = self.data
        xt, vt = self.target_at(d.time)
        lo, hi = self._rail
        # The end stops are soft constraints: pressed hard, the cart sinks a few mm past them. The
        # observation stays in its Box; info["truth"] keeps the exact state.
        x = min(max(float(d.qpos[0]), lo), hi)
        v = min(max(float(d.qvel[0]), -V_MAX), V_MAX)
        return np.array((x, v, xt, vt))  # the target lies on the rail by construction

    def _info(self) -> dict:
        truth = np.array((self.data.qpos[0], self.data.qvel[0]))
        return {"truth": truth, "measurement": self.sensor.sample(truth, self.np_random), "time": self.data.time}
