"""The ``RecordRun`` wrapper: an environment's run, step by step, into a :class:`Recorder`.

It writes and reads back these entities (``step`` and ``sim_time`` timelines unless said):

=============================  ================================================================
``/meta/env``                  static JSON: env id, keyword arguments, action space
``/actions``                   the action, as the wrapped env received it
``/metrics/reward``            the reward; ``/metrics/return`` the return so far this episode
``/sensors/observation``       the observation (float64: float32 values convert exactly)
``/events/done``               ``[terminated, truncated]``
``/physics/qpos``, ``qvel``    MuJoCo's state after the step, float64 (MuJoCo envs only)
``/world/bodies/<body>``       each moving body's pose (``Transform3D``) at the start of a step
``/events/reset``              ``[seed or −1, options given]`` at the step an episode starts
``/events/reset_options``      the options, as JSON text, when there were any
``/metrics/episode_return``    each episode's return, on the ``episode`` timeline
``/world/trajectory``          the robot's path through each episode, a line strip
=============================  ================================================================

:func:`read_env_run` reads them back as arrays, and :func:`replay` re-steps the recorded
environment with the recorded actions and compares every stream above bit for bit — a
quick check of the environment alone (``testbed replay --verify --mode actions``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np
import rerun as rr

from .diff import Difference, first_difference
from .scene import body_entity, log_world
from .writer import Recorder

ENV, ACTIONS, REWARD, RETURN = "meta/env", "actions", "metrics/reward", "metrics/return"
OBSERVATION, DONE, QPOS, QVEL = "sensors/observation", "events/done", "physics/qpos", "physics/qvel"
RESET, RESET_OPTIONS, EPISODE_RETURN, TRAJECTORY = ("events/reset", "events/reset_options",
                                                    "metrics/episode_return", "world/trajectory")


class RecordRun(gym.Wrapper):
    """Records an environment's run to a :class:`Recorder`; changes nothing the agent sees.

    Put it directly around the ``gym.make`` env — inside discretisers — so that it sees the
    raw actions and observations. Environments without MuJoCo (``FrozenLake``, ``Taxi``,
    ``LostTraveller``) record everything but poses and physics.

    Example::

        import gymnasium as gym, sim
        from sim.recording import Recorder, RecordRun, read_recording
        with Recorder("recordings/maze.rrd", metadata={"seed": 0}) as rec:
            env = RecordRun(gym.make("testbed/Maze-v0", layout="grid3x3"), rec)
            env.reset(seed=0)
            for a in (2, 2, 3, 3):
                env.step(a)
            env.close()
        read_recording("recordings/maze.rrd").series("/actions")   # (steps, actions)
    """

    def __init__(self, env: gym.Env, recorder: Recorder, *, env_id: str | None = None,
                 env_kwargs: dict | None = None):
        super().__init__(env)
        self.recorder = recorder
        base = env.unwrapped
        spec = base.spec
        self.env_id = env_id or (spec.id if spec else type(base).__name__)
        self.env_kwargs = dict(env_kwargs if env_kwargs is not None else (spec.kwargs if spec else {}))
        self.model: mujoco.MjModel | None = getattr(base, "model", None)
        self.data: mujoco.MjData | None = getattr(base, "data", None)
        self.step_index = 0
        self.episode = -1
        self._return = 0.0
        self._trail: list[list[float]] = []
        self._moving: list[int] = []
        self._entities: list[str] = []
        recorder.static(ENV, rr.TextDocument(json.dumps(
            {"env_id": self.env_id, "env_kwargs": self.env_kwargs,
             "action_space": _space_meta(env.action_space)}, default=str), media_type=rr.MediaType.TEXT))
        if self.model is not None:
            self._moving = log_world(recorder, self.model, self.data)
            self._entities = [body_entity(self.model, b) for b in self._moving]
        width = lambda space: int(np.prod(space.shape)) if space.shape else 1  # noqa: E731
        layout = {ACTIONS: ("scalars", width(env.action_space), 0), REWARD: ("scalars", 1, 0),
                  RETURN: ("scalars", 1, 0), OBSERVATION: ("scalars", width(env.observation_space), 0),
                  DONE: ("scalars", 2, 0)}
        if self.model is not None:
            layout[QPOS] = ("scalars", self.model.nq, 0)
            layout[QVEL] = ("scalars", self.model.nv, 0)
            for entity in self._entities:
                layout[entity] = ("pose", 7, 1)  # taken after step k: the pose at the start of step k + 1
        self._table = recorder.table(layout)  # columns in the order step() appends them
        self._scalar_action = not env.action_space.shape
        self._scalar_obs = not env.observation_space.shape
        self._flat_obs = len(env.observation_space.shape or ()) == 1
        if self.data is not None:
            self._qpos, self._qvel = self.data.qpos, self.data.qvel
        recorder.flush()  # the world's description before its first step, for cut copies

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._end_episode()
        obs, info = self.env.reset(seed=seed, options=options)
        self.episode += 1
        self._return = 0.0
        self.recorder.scalars(RESET, [-1.0 if seed is None else float(seed), 0.0 if not options else 1.0],
                              step=self.step_index)
        if options:
            self.recorder.log(RESET_OPTIONS, rr.TextDocument(json.dumps(options, default=str)), step=self.step_index)
        self._trail = []
        if self.data is not None:
            d, k = self.data, self.step_index
            for b, entity in zip(self._moving, self._entities):
                self.recorder.pose(entity, d.xpos[b], d.xquat[b], step=k, sim_time=d.time)
            if self._moving:
                self._trail.append(d.xpos[self._moving[0]].tolist())
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        d = self.data
        self._return += float(reward)
        # One row, built as a list and written in one assignment: cheaper than a slice per entity.
        vals = [float(action)] if self._scalar_action else np.ravel(action).tolist()
        vals.append(reward)
        vals.append(self._return)
        if self._scalar_obs:
            vals.append(float(obs))
        elif self._flat_obs and type(obs) is np.ndarray:
            vals += obs.tolist()
        else:
            vals += np.ravel(obs).tolist()
        vals.append(float(terminated))
        vals.append(float(truncated))
        if d is not None:
            vals += self._qpos.tolist()
            vals += self._qvel.tolist()
            xpos, xquat = d.xpos, d.xquat
            for b in self._moving:
                vals += xpos[b].tolist()
                vals += xquat[b].tolist()
            if self._moving:  # the first moving body's path: the robot's trajectory
                self._trail.append(xpos[self._moving[0]].tolist())
        self._table.row(self.step_index, d.time if d is not None else float(self.step_index))[:] = vals
        self.step_index += 1
        self.recorder.tick(self._table)
        return obs, reward, terminated, truncated, info

    def _end_episode(self) -> None:
        if self.episode >= 0:
            self.recorder.scalars(EPISODE_RETURN, self._return, episode=self.episode)
            if len(self._trail) > 1:
                self.recorder.log(TRAJECTORY, rr.LineStrips3D([np.array(self._trail)], radii=0.02,
                                                              colors=[(30, 120, 220)]), step=self.step_index)

    def close(self):
        self._end_episode()
        self.episode = -1
        return super().close()


def _space_meta(space) -> dict:
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n)}
    if isinstance(space, gym.spaces.Box):
        return {"type": "Box", "shape": list(space.shape), "dtype": str(space.dtype)}
    return {"type": type(space).__name__}


# -- reading back ------------------------------------------------------------------------------
@dataclass
class EnvRun:
    """One recorded environment run, as arrays indexed by step."""

    env_id: str
    env_kwargs: dict
    actions: np.ndarray  # (T, action width)
    rewards: np.ndarray  # (T,)
    observations: np.ndarray  # (T, observation width)
    done: np.ndarray  # (T, 2): terminated, truncated
    qpos: np.ndarray | None
    qvel: np.ndarray | None
    resets: dict[int, tuple[int | None, dict | None]]  # step -> (seed, options)

    @property
    def steps(self) -> int:
        return len(self.actions)


def read_env_run(rec) -> EnvRun:
    """The environment run in a :class:`~sim.recording.reader.Recording`; ``ValueError`` if it has none."""
    env = rec.json(ENV)
    if env is None or f"/{ACTIONS}" not in rec.entities:
        raise ValueError(f"{rec.path}: the recording holds no environment run")
    steps, actions = rec.series(ACTIONS)
    if not np.array_equal(steps, np.arange(len(steps))):
        raise ValueError(f"{rec.path}: the recorded steps are not contiguous")
    T = len(steps)

    def take(entity):
        if f"/{entity}" not in rec.entities:
            return None
        idx, vals = rec.series(entity)
        return vals[:T] if len(idx) >= T else None

    options = {k: json.loads(t) for k, t in rec.texts(RESET_OPTIONS)}
    reset_steps, resets = rec.series(RESET)
    reset_at = {int(k): (None if v[0] < 0 else int(v[0]), options.get(int(k)) if v[1] else None)
                for k, v in zip(reset_steps, resets)}
    rewards = take(REWARD)
    return EnvRun(env["env_id"], env.get("env_kwargs", {}), actions,
                  rewards[:, 0] if rewards is not None else None, take(OBSERVATION), take(DONE),
                  take(QPOS), take(QVEL), reset_at)


def replay(rec) -> tuple[list[Difference], int]:
    """Re-step the recorded env with the recorded actions from the recorded resets; compare
    observations, rewards, terminated/truncated and ``qpos``/``qvel`` bit for bit.
    Returns the differences (first one per entity) and the number of steps checked."""
    import sim  # noqa: F401  (registers the testbed's environments)
    run = read_env_run(rec)
    if 0 not in run.resets:
        raise ValueError(f"{rec.path}: the recording does not start with a reset")
    env = gym.make(run.env_id, **run.env_kwargs)
    space = env.action_space
    base = env.unwrapped
    data = getattr(base, "data", None)
    streams = {OBSERVATION: run.observations, REWARD: run.rewards, DONE: run.done, QPOS: run.qpos, QVEL: run.qvel}
    resim = {k: np.full_like(v, np.nan, dtype=np.float64) for k, v in streams.items() if v is not None}
    for k in range(run.steps):
        if k in run.resets:
            seed, options = run.resets[k]
            env.reset(seed=seed, options=options)
        a = run.actions[k]
        action = int(a[0]) if isinstance(space, gym.spaces.Discrete) else a.astype(space.dtype)
        obs, reward, terminated, truncated, _ = env.step(action)
        if OBSERVATION in resim:
            resim[OBSERVATION][k] = np.ravel(obs)
        if REWARD in resim:
            resim[REWARD][k] = reward
        if DONE in resim:
            resim[DONE][k] = (terminated, truncated)
        if data is not None and QPOS in resim:
            resim[QPOS][k], resim[QVEL][k] = data.qpos, data.qvel
    env.close()
    diffs = []
    for entity, values in resim.items():
        d = first_difference(f"/{entity}", "step", np.arange(run.steps), streams[entity], values)
        if d is not None:
            diffs.append(d)
    return diffs, run.steps
