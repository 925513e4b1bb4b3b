"""``testbed/Maze-v0``: a planar robot in a MuJoCo maze built from a text layout.

Actions are ``Discrete(5)``: stay, north, east, south, west. One step aims the
robot at the centre of the neighbouring cell and drives it there with velocity
actuators for a fixed physics time (``frame_skip`` MuJoCo steps: a move phase,
then a settle phase with zero velocity command). A wall stops the robot by
contact, not by a rule.

With ``slip=p`` the executed move veers 90° to the left or to the right of the
commanded one with probability p/2 each; ``slip=0.2`` is the classic
0.8 / 0.1 / 0.1 grid world.

Observation: ``Box`` ``[x, y, vx, vy, yaw, range_0 … range_{n-1}]`` with finite
bounds (metres, m/s, radians in [-π, π]); rangefinder ``k`` looks along
``yaw + 2πk/n``. ``info["cell"]`` is the robot's ``(row, col)``.

Rewards (each a keyword argument): ``reward_move`` (−1) per move,
``reward_stay`` (−5) for staying, ``reward_bump`` (−5) for a move that left the
robot in its cell, ``reward_goal`` (+100) for reaching a goal cell, which
terminates the episode. Episodes are cut off (``truncated``) only by a
``TimeLimit`` or by unstable physics (``info["unstable"] = True``).

Example::

    import gymnasium as gym, sim
    env = gym.make("testbed/Maze-v0", layout="grid3x3", slip=0.2)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(2)   # east
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from .layouts import HEADINGS, MOVES, Layout, left_of, load_layout, right_of
from .range_noise import BeamNoise
from .render import OffscreenRenderer
from .worlds import ROBOT, build_maze, went_unstable

_TWO_PI = 2.0 * math.pi


def _wrap(angle: float) -> float:
    return (angle + math.pi) % _TWO_PI - math.pi


def check_action(action: Any, n: int) -> int:
    """``action`` as an int in ``[0, n)``: a Python or numpy integer, or a 0-d integer array. Floats
    (even ``2.0``) and booleans are refused: ``ValueError`` naming the range."""
    if isinstance(action, np.ndarray) and action.shape == () and action.dtype.kind in "iu":
        action = action.item()
    ok = isinstance(action, (int, np.integer)) and not isinstance(action, (bool, np.bool_)) and 0 <= action < n
    if not ok:
        raise ValueError(f"action must be an integer in [0, {n - 1}] (Discrete({n})), got {action!r} "
                         f"({type(action).__name__})")
    return int(action)


class MazeEnv(gym.Env):
    """The maze robot as a gymnasium environment (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        layout: str | Layout = "old_town",
        frame_skip: int = 20,
        slip: float = 0.0,
        reward_move: float = -1.0,
        reward_stay: float = -5.0,
        reward_bump: float = -5.0,
        reward_goal: float = 100.0,
        n_rangefinders: int = 8,
        range_sigma_hit: float = 0.0,
        range_p_short: float = 0.0,
        range_lambda_short: float = 1.0,
        range_p_max: float = 0.0,
        range_p_rand: float = 0.0,
        render_mode: str | None = None,
        width: int = 320,
        height: int = 240,
    ):
        if not isinstance(frame_skip, (int, np.integer)) or frame_skip < 1:
            raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
        if not (isinstance(slip, (int, float)) and 0.0 <= slip <= 1.0):
            raise ValueError(f"slip must be a probability in [0, 1], got {slip!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        for key, value in dict(reward_move=reward_move, reward_stay=reward_stay,
                               reward_bump=reward_bump, reward_goal=reward_goal).items():
            if not math.isfinite(value):
                raise ValueError(f"{key} must be a finite number, got {value!r}")
        self.layout = load_layout(layout)
        self.frame_skip = int(frame_skip)
        self.slip = float(slip)
        self.rewards = dict(move=float(reward_move), stay=float(reward_stay),
                            bump=float(reward_bump), goal=float(reward_goal))
        self.render_mode = render_mode

        self.spec_mj = build_maze(self.layout, n_rangefinders=n_rangefinders)
        self.model = self.spec_mj.compile()
        self.data = mujoco.MjData(self.model)
        # MuJoCo computes sensors inside mj_step before integrating: after a step, sensordata belongs
        # to the state the step started from. So sensors stay off during the substeps (8 ray casts
        # each saved) and are computed once, for the pose the step reports (see _sense).
        flags = int(self.model.opt.disableflags)
        self._flags_on = flags & ~int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self._flags_off = flags | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self._opt = self.model.opt  # cached: each ``model.opt`` makes a new wrapper (~0.4 µs)
        self._opt.disableflags = self._flags_off
        # Views into MjData stay valid for its lifetime; making them once saves a view per access.
        self._qpos, self._qvel, self._ctrl = self.data.qpos, self.data.qvel, self.data.ctrl
        self._sensordata = self.data.sensordata
        self.dt = self.model.opt.timestep * self.frame_skip
        # Move phase then settle phase: the first-order velocity loop (time constant m/kv) integrates
        # to the commanded displacement once it has settled, so v = distance / move time.
        self._n_move = round(0.6 * self.frame_skip)  # >= 1: frame_skip >= 1 and round(0.6) = 1
        self._n_settle = self.frame_skip - self._n_move
        self._t_move = self._n_move * self.model.opt.timestep

        lay, s = self.layout, self.layout.cell_size
        self.range_max = math.hypot(lay.rows + 2, lay.cols + 2) * s
        self.range_noise = BeamNoise(sigma_hit=range_sigma_hit, p_short=range_p_short,
                                     lambda_short=range_lambda_short, p_max=range_p_max, p_rand=range_p_rand,
                                     z_max=self.range_max)
        self._exact_ranges = self.range_noise.exact
        n = n_rangefinders
        low = np.array([0.0, 0.0, -ROBOT["vmax"], -ROBOT["vmax"], -math.pi] + [0.0] * n)
        high = np.array([lay.cols * s, lay.rows * s, ROBOT["vmax"], ROBOT["vmax"], math.pi] + [self.range_max] * n)
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self.action_space = spaces.Discrete(5)
        self._vmax = ROBOT["vmax"]
        self._rows, self._cell_size, self._goals = lay.rows, lay.cell_size, lay.goals
        self._n_obs = low.shape[0]
        self._cell = lay.start
        self._heading = 0.0
        self._renderer = OffscreenRenderer(self.model, width, height, camera="top") if render_mode else None

    # -- gymnasium API -----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        start = self.layout.start
        if options and options.get("start") is not None:
            start = self._parse_start(options["start"])
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[0], d.qpos[1] = self.layout.cell_to_world(start)
        mujoco.mj_forward(m, d)
        self._sense()
        self._cell, self._heading = start, 0.0
        return self._obs(), {"cell": start, "ranges": self._sensordata.copy()}

    def step(self, action):
        # The common cases (a Python or numpy integer in range) skip the full check.
        if type(action) is int or isinstance(action, np.integer):
            a = int(action)
            if not 0 <= a < 5:
                check_action(action, 5)
        else:
            a = check_action(action, 5)
        if a and self.slip:
            u = self.np_random.random()
            if u < 0.5 * self.slip:
                a = left_of(a)
            elif u < self.slip:
                a = right_of(a)
        m, d = self.model, self.data
        row, col = cell = self._cell
        dr, dc = MOVES[a]
        s = self._cell_size
        tx, ty = (col + dc + 0.5) * s, (self._rows - row - dr - 0.5) * s  # a wall's centre too: contact stops it
        if a:
            self._heading = HEADINGS[a]
        x, y, yaw = self._qpos.tolist()
        t = self._t_move
        t_before = d.time
        ctrl = self._ctrl
        ctrl[0] = (tx - x) / t
        ctrl[1] = (ty - y) / t
        ctrl[2] = _wrap(self._heading - yaw) / t
        mujoco.mj_step(m, d, nstep=self._n_move)
        ctrl.fill(0.0)
        if self._n_settle:
            mujoco.mj_step(m, d, nstep=self._n_settle)

        # MuJoCo resets a diverging state (time back to 0) and only warns. The time tells, except when the
        # step began at time 0 and failed at once: then ask the warning counters.
        self._sense()
        if d.time < t_before + 0.5 * self.dt or (t_before == 0.0 and went_unstable(d)):
            self._cell = self.layout.world_to_cell(*d.qpos[:2])
            return self._obs(), 0.0, False, True, {"cell": self._cell, "move": a, "unstable": True,
                                                   "ranges": self._sensordata.copy()}

        obs, x, y = self._obs_xy()
        new = (self._rows - 1 - int(y // s), int(x // s))
        self._cell = new
        rewards = self.rewards
        terminated = new in self._goals
        if terminated:
            reward = rewards["goal"]
        elif not a:
            reward = rewards["stay"]
        elif new == cell:
            reward = rewards["bump"]
        else:
            reward = rewards["move"]
        return obs, reward, terminated, False, {"cell": new, "move": a, "ranges": self._sensordata.copy()}

    def render(self):
        if self._renderer is None:
            return None
        return self._renderer.render(self.data)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- helpers -----------------------------------------------------------------------------
    def _sense(self) -> None:
        """Kinematics and rangefinders for the current state (sensors are off inside mj_step)."""
        m, d, opt = self.model, self.data, self._opt
        mujoco.mj_kinematics(m, d)
        opt.disableflags = self._flags_on
        mujoco.mj_sensorPos(m, d)
        opt.disableflags = self._flags_off

    def _obs(self) -> np.ndarray:
        return self._obs_xy()[0]

    def _obs_xy(self) -> tuple[np.ndarray, float, float]:
        vmax = self._vmax
        x, y, yaw = self._qpos.tolist()
        vx, vy, _ = self._qvel.tolist()
        # Bounds hold by construction: the outer wall keeps x, y inside and gives every ray a hit
        # (so no -1 "no hit" readings) nearer than range_max; only the velocities need clamping.
        if not (-vmax <= vx <= vmax and -vmax <= vy <= vmax):
            vx, vy = min(max(vx, -vmax), vmax), min(max(vy, -vmax), vmax)
        obs = np.empty(self._n_obs)
        obs[5:] = self._sensordata if self._exact_ranges else self.range_noise.sample(self._sensordata, self.np_random)
        obs[0], obs[1], obs[2], obs[3], obs[4] = x, y, vx, vy, _wrap(yaw)
        return obs, x, y

    def _parse_start(self, start) -> tuple[int, int]:
        lay = self.layout
        if isinstance(start, str):
            cells = lay.squares().get(start)
            if not cells:
                raise ValueError(f"options['start']={start!r} names no square of layout {lay.name!r}")
            return cells[0]
        cell = tuple(int(v) for v in start)
        if len(cell) != 2 or not lay.is_free(cell):
            raise ValueError(f"options['start']={start!r} must be a free (row, col) of layout {lay.name!r}")
        return cell
