"""Recording runs to rerun ``.rrd`` files — headless, buffered, and readable back without a viewer.

Overview
--------
:class:`Recorder` owns one ``rerun.RecordingStream`` per run (application id
``testbed``, a fresh recording id), saving straight to a file: it never spawns a
viewer and keeps no global recording state. Per-step values are buffered and sent
in columns (``send_columns``), about once a second, so recording costs little and
a run that is killed keeps everything flushed until then.

:class:`RecordRun` is a gymnasium wrapper that records one environment: the MJCF
world once as static geometry, body poses every step, the robot's trajectory as a
line strip, actions, rewards and observations as ``Scalars`` on a ``step`` sequence
timeline and a ``sim_time`` duration timeline, and ``qpos``/``qvel`` in float64 so
that ``testbed replay --verify`` can re-run the simulation and compare bit for bit.

:func:`read_recording` reads a file back with ``rerun.chunk.RrdReader``.

Example::

    import gymnasium as gym, sim
    from sim.recording import Recorder, RecordRun
    with Recorder("recordings/maze.rrd", metadata={"seed": 0}) as rec:
        env = RecordRun(gym.make("testbed/Maze-v0", layout="grid3x3"), rec)
        env.reset(seed=0)
        for a in (2, 2, 3, 3):
            env.step(a)
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

APPLICATION_ID = "testbed"


# -- run metadata ------------------------------------------------------------------------------
def package_versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0]}
    for pkg in ("testbed", "mujoco", "gymnasium", "filterpy", "rerun-sdk", "numpy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def git_commit(cwd: str | Path | None = None) -> str | None:
    """The commit of the checkout the code runs from, when there is one."""
    here = Path(cwd) if cwd else Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def check_writable(path: Path) -> None:
    """Create the folder of ``path`` if needed; ``ValueError`` now if nothing can be written there."""
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise ValueError(f"cannot write recordings to {folder}: {exc.strerror or exc}") from None


def default_blueprint(kind: str = "env") -> rrb.Blueprint:
    """A layout a new user can read at once: the world, the time series, the run's metadata."""
    series = [rrb.TimeSeriesView(origin="/metrics", name="rewards"),
              rrb.TimeSeriesView(origin="/actions", name="actions"),
              rrb.TimeSeriesView(origin="/sensors", name="sensors")]
    if kind == "learn":
        series = [rrb.TimeSeriesView(origin="/episodes", name="episodes"),
                  rrb.TensorView(origin="/learning/q", name="Q-table")] + series
    if kind == "estimate":
        series = [rrb.TimeSeriesView(origin="/estimation", name="estimates"),
                  rrb.Spatial2DView(origin="/particles", name="particles (x, v)")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="world"),
            rrb.Vertical(rrb.Tabs(*series), rrb.TextDocumentView(origin="/meta", name="run"), row_shares=[3, 1]),
            column_shares=[3, 2]),
        collapse_panels=True)


# -- the recorder ------------------------------------------------------------------------------
@dataclass
class _Buffer:
    kind: str  # "scalars" | "transform"
    timelines: tuple[str, ...]
    index: dict[str, list] = field(default_factory=dict)
    values: list = field(default_factory=list)
    extra: list = field(default_factory=list)


class StepTable:
    """Per-step rows for several entities at once, in one preallocated float64 array.

    A recorder that logs a dozen values every step pays for each Python call and each
    list-to-array conversion; a table row is filled in place and flushed as one
    ``send_columns`` per entity. ``layout`` maps entity -> (kind, width, index offset), kind
    ``"scalars"`` or ``"pose"`` (7 columns: position, then quaternion w, x, y, z as MuJoCo
    gives it). ``offset`` shifts that entity's step index (a pose taken after step k is the
    pose at the start of step k + 1).
    """

    def __init__(self, layout: dict[str, tuple[str, int, int]], capacity: int = 4096):
        self.slices: dict[str, tuple[str, slice, int]] = {}
        start = 0
        for entity, (kind, width, offset) in layout.items():
            self.slices[entity] = (kind, slice(start, start + width), offset)
            start += width
        self.data = np.zeros((capacity, start))
        self.steps = np.zeros(capacity, dtype=np.int64)
        self.times = np.zeros(capacity)
        self.n = 0

    def row(self, step: int, sim_time: float) -> np.ndarray:
        """The next row to fill (a view into the table)."""
        i = self.n
        self.steps[i], self.times[i] = step, sim_time
        self.n = i + 1
        return self.data[i]

    @property
    def full(self) -> bool:
        return self.n == len(self.steps)

    def send(self, rec: rr.RecordingStream) -> None:
        n = self.n
        if not n:
            return
        for entity, (kind, cols, offset) in self.slices.items():
            block = self.data[:n, cols]
            indexes = _time_columns({"step": self.steps[:n] + offset, "sim_time": self.times[:n]})
            if kind == "pose":
                columns = rr.Transform3D.columns(translation=block[:, 0:3].copy(),
                                                 quaternion=block[:, [4, 5, 6, 3]])  # wxyz -> xyzw
            else:
                columns = rr.Scalars.columns(scalars=block.copy())
            rec.send_columns(entity, indexes=indexes, columns=columns)
        self.n = 0


def _time_columns(times: dict) -> list:
    """``rr.TimeColumn``s: ``sim_time`` a duration in seconds, every other timeline a sequence."""
    return [rr.TimeColumn(name, duration=np.asarray(v, dtype=np.float64)) if name == "sim_time"
            else rr.TimeColumn(name, sequence=np.asarray(v, dtype=np.int64)) for name, v in times.items()]


class Recorder:
    """One run's rerun stream, saved to ``path`` (see the module docstring).

    Per-step data goes through :meth:`scalars` and :meth:`transform` (buffered, sent in
    columns) or, for rows filled in place, a :meth:`table`; a series already in arrays goes
    whole through :meth:`columns` and :meth:`poses`; one-off data through :meth:`log` and
    :meth:`static`.
    Close it (or use ``with``) to write the footer; data flushed before a crash
    stays readable.
    """

    def __init__(self, path: str | Path, *, metadata: dict | None = None, kind: str = "env",
                 flush_seconds: float = 1.0, flush_rows: int = 20_000):
        self.path = Path(path)
        check_writable(self.path)
        self.recording_id = str(uuid.uuid4())
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=self.recording_id)
        self.rec.save(str(self.path), default_blueprint=default_blueprint(kind))
        self.flush_seconds, self.flush_rows = float(flush_seconds), int(flush_rows)
        self._buffers: dict[str, _Buffer] = {}
        self._tables: list[StepTable] = []
        self._pending = 0
        self._last_flush = time.monotonic()
        self.closed = False
        self.metadata = self.log_metadata(metadata or {})

    # context manager: close on success, on error and on Ctrl-C alike
    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def log_metadata(self, metadata: dict) -> dict:
        """The run's metadata as static text: command line, config, seeds, versions, git commit."""
        meta = {"recording_id": self.recording_id, "command": " ".join(sys.argv), "created": time.time(),
                "versions": package_versions(), "git_commit": git_commit(), **metadata}
        text = json.dumps(meta, indent=2, default=str)
        self.rec.log("meta", rr.TextDocument(f"# testbed run\n\n```json\n{text}\n```\n",
                                             media_type=rr.MediaType.MARKDOWN), static=True)
        self.rec.log("meta/json", rr.TextDocument(text, media_type=rr.MediaType.TEXT), static=True)
        return meta

    def static(self, entity: str, archetype) -> None:
        self.rec.log(entity, archetype, static=True)

    def log(self, entity: str, archetype, **times: float | int) -> None:
        """One row now, at the given times (``step=``, ``sim_time=``, ``episode=``)."""
        for name, value in times.items():
            if name == "sim_time":
                self.rec.set_time(name, duration=float(value))
            else:
                self.rec.set_time(name, sequence=int(value))
        self.rec.log(entity, archetype)
        self.rec.reset_time()

    def _buffer(self, entity: str, kind: str, times: dict) -> _Buffer:
        buf = self._buffers.get(entity)
        if buf is None:
            buf = self._buffers[entity] = _Buffer(kind, tuple(times), {t: [] for t in times})
        for name, value in times.items():
            buf.index[name].append(value)
        return buf

    def scalars(self, entity: str, value, **times) -> None:
        """Buffer one ``Scalars`` row (a number or a 1-D array of them) at ``step=…, sim_time=…``."""
        self._buffer(entity, "scalars", times).values.append(value)
        self._tick()

    def transform(self, entity: str, translation, quaternion_xyzw, **times) -> None:
        """Buffer one ``Transform3D`` row (pose of an entity) at the given times."""
        buf = self._buffer(entity, "transform", times)
        buf.values.append(translation)
        buf.extra.append(quaternion_xyzw)
        self._tick()

    def columns(self, entity: str, values, **times) -> None:
        """Send a whole series at once: ``values`` ``(n,)`` or ``(n, k)`` Scalars at the time arrays
        ``step=…``, ``sim_time=…``, ``episode=…`` (each of length n), in one ``send_columns``."""
        self.rec.send_columns(entity, indexes=_time_columns(times),
                              columns=rr.Scalars.columns(scalars=np.array(values, dtype=np.float64)))

    def poses(self, entity: str, translations, quaternions_xyzw, **times) -> None:
        """Send a whole pose series (``Transform3D``) at once, like :meth:`columns`."""
        self.rec.send_columns(entity, indexes=_time_columns(times), columns=rr.Transform3D.columns(
            translation=np.array(translations, dtype=np.float64),
            quaternion=np.array(quaternions_xyzw, dtype=np.float64)))

    def table(self, layout: dict[str, tuple[str, int, int]], capacity: int = 4096) -> StepTable:
        """A :class:`StepTable` flushed with this recorder; fill rows with :meth:`StepTable.row`
        and call :meth:`tick` after each."""
        t = StepTable(layout, capacity)
        self._tables.append(t)
        return t

    def tick(self, table: StepTable | None = None) -> None:
        """Count one buffered row; flush when a table is full, or about once a second."""
        if table is not None and table.full:
            self.flush()
        else:
            self._tick()

    def _tick(self) -> None:
        self._pending += 1
        if self._pending >= self.flush_rows or time.monotonic() - self._last_flush > self.flush_seconds:
            self.flush()

    def flush(self) -> None:
        """Send every buffered column and push it to the file."""
        for t in self._tables:
            t.send(self.rec)
        for entity, buf in self._buffers.items():
            if not buf.values:
                continue
            indexes = _time_columns(buf.index)
            if buf.kind == "scalars":
                values = np.asarray(buf.values, dtype=np.float64)
                columns = rr.Scalars.columns(scalars=values)
            else:
                columns = rr.Transform3D.columns(translation=np.asarray(buf.values, dtype=np.float64),
                                                 quaternion=np.asarray(buf.extra, dtype=np.float64))
            self.rec.send_columns(entity, indexes=indexes, columns=columns)
            buf.values.clear()
            buf.extra.clear()
            for v in buf.index.values():
                v.clear()
        self.rec.flush()
        self._pending = 0
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.flush()
        finally:
            self.rec.disconnect()


# -- MuJoCo geometry ---------------------------------------------------------------------------
def _xyzw(q_wxyz) -> np.ndarray:
    return np.array([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]], dtype=np.float64)


def _rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    return np.clip(np.round(model.geom_rgba[g] * 255), 0, 255).astype(np.uint8)


def geom_archetype(model: mujoco.MjModel, g: int, pos, quat_wxyz):
    """A rerun archetype for geom ``g`` at ``pos`` / ``quat`` (box, sphere, ellipsoid, capsule,
    cylinder, plane); None for types not drawn (meshes, height fields)."""
    T = mujoco.mjtGeom
    size, color, q = model.geom_size[g], _rgba(model, g), _xyzw(quat_wxyz)
    kind = T(int(model.geom_type[g]))  # an enum: numpy ints do not compare equal to mujoco's enums
    if kind == T.mjGEOM_BOX:
        return rr.Boxes3D(centers=[pos], half_sizes=[size], quaternions=[q], colors=[color],
                          fill_mode=rr.components.FillMode.Solid)
    if kind in (T.mjGEOM_SPHERE, T.mjGEOM_ELLIPSOID):
        half = [size[0]] * 3 if kind == T.mjGEOM_SPHERE else size
        return rr.Ellipsoids3D(centers=[pos], half_sizes=[half], quaternions=[q], colors=[color],
                               fill_mode=rr.components.FillMode.Solid)
    if kind == T.mjGEOM_CAPSULE:
        # rerun's capsule runs from its origin along +z; MuJoCo's is centred: shift by half its length.
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, dtype=np.float64))
        start = np.asarray(pos) - R.reshape(3, 3)[:, 2] * size[1]
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[start], quaternions=[q],
                             colors=[color])
    if kind == T.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], centers=[pos], quaternions=[q],
                              colors=[color], fill_mode=rr.components.FillMode.Solid)
    if kind == T.mjGEOM_PLANE:
        sx, sy = (size[0] or 10.0), (size[1] or 10.0)  # 0 means infinite in MuJoCo: draw 10 m
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, dtype=np.float64))
        R = R.reshape(3, 3)
        corners = np.array([[-sx, -sy, 0], [sx, -sy, 0], [sx, sy, 0], [-sx, sy, 0]]) @ R.T + np.asarray(pos)
        return rr.Mesh3D(vertex_positions=corners, triangle_indices=[[0, 1, 2], [0, 2, 3]],
                         vertex_colors=[color] * 4)
    return None


def moving_bodies(model: mujoco.MjModel) -> list[int]:
    """Bodies that move: those with degrees of freedom or below one that has them."""
    moving = [False] * model.nbody
    for b in range(1, model.nbody):
        moving[b] = model.body_dofnum[b] > 0 or moving[model.body_parentid[b]]
    return [b for b in range(model.nbody) if moving[b]]


def body_entity(model: mujoco.MjModel, b: int) -> str:
    return f"world/bodies/{model.body(b).name or f'body{b}'}"


def log_world(recorder: Recorder, model: mujoco.MjModel, data: mujoco.MjData) -> list[int]:
    """Log the world once, statically: fixed geoms in world coordinates, moving bodies' geoms in
    their body frames (their poses then come per step). Returns the moving bodies."""
    mujoco.mj_forward(model, data)
    moving = moving_bodies(model)
    moving_set = set(moving)
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        name = model.geom(g).name or f"geom{g}"
        if b in moving_set:
            arch = geom_archetype(model, g, model.geom_pos[g], model.geom_quat[g])
            entity = f"{body_entity(model, b)}/{name}"
        else:
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, data.geom_xmat[g])
            arch = geom_archetype(model, g, data.geom_xpos[g], q)
            entity = f"world/static/{name}"
        if arch is not None:
            recorder.static(entity, arch)
    recorder.static("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    return moving


# -- the env wrapper ---------------------------------------------------------------------------
class RecordRun(gym.Wrapper):
    """Records an environment's run to a :class:`Recorder`; changes nothing the agent sees.

    Per step it buffers: the action (``/actions``), reward and return (``/metrics``; each
    episode's return on the ``episode`` timeline as ``/metrics/episode_return``), the
    observation (``/sensors/observation``), ``qpos``/``qvel`` in float64 (``/physics``), the
    pose of every moving body, and each reset with its seed (``/events/reset``, −1 for none).
    Put it directly around the ``gym.make`` env — inside discretisers — so that it sees the
    raw actions that ``testbed replay --verify`` replays. Environments without MuJoCo
    (``LostTraveller``) record everything but poses and physics.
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
        recorder.static("meta/env", rr.TextDocument(json.dumps(
            {"env_id": self.env_id, "env_kwargs": self.env_kwargs,
             "action_space": _space_meta(env.action_space)}, default=str), media_type=rr.MediaType.TEXT))
        if self.model is not None:
            self._moving = log_world(recorder, self.model, self.data)
            self._entities = [body_entity(self.model, b) for b in self._moving]
        width = lambda space: int(np.prod(space.shape)) if space.shape else 1  # noqa: E731
        layout = {"actions": ("scalars", width(env.action_space), 0), "metrics/reward": ("scalars", 1, 0),
                  "metrics/return": ("scalars", 1, 0),
                  "sensors/observation": ("scalars", width(env.observation_space), 0)}
        if self.model is not None:
            layout["physics/qpos"] = ("scalars", self.model.nq, 0)
            layout["physics/qvel"] = ("scalars", self.model.nv, 0)
            for entity in self._entities:
                layout[entity] = ("pose", 7, 1)  # taken after step k: the pose at the start of step k + 1
        self._table = recorder.table(layout)  # columns in the order step() appends them
        self._scalar_action = isinstance(env.action_space, gym.spaces.Discrete)
        self._scalar_obs = isinstance(env.observation_space, gym.spaces.Discrete)
        if self.data is not None:
            self._qpos, self._qvel = self.data.qpos, self.data.qvel

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._end_episode()
        obs, info = self.env.reset(seed=seed, options=options)
        self.episode += 1
        self._return = 0.0
        self.recorder.scalars("events/reset", [-1.0 if seed is None else float(seed),
                                               0.0 if not options else 1.0], step=self.step_index)
        if options:
            self.recorder.log("events/reset_options", rr.TextDocument(json.dumps(options, default=str)),
                              step=self.step_index)
        self._trail = []
        self._record_reset_pose()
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
        else:
            vals += np.ravel(obs).tolist()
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

    def _record_reset_pose(self) -> None:
        """Poses after a reset: the state at the start of step ``step_index``."""
        if self.data is None:
            return
        d, k = self.data, self.step_index
        for b, entity in zip(self._moving, self._entities):
            self.recorder.transform(entity, d.xpos[b].copy(), _xyzw(d.xquat[b]), step=k, sim_time=d.time)
        if self._moving:
            self._trail.append(d.xpos[self._moving[0]].tolist())

    def _end_episode(self) -> None:
        if self.episode >= 0:
            self.recorder.scalars("metrics/episode_return", self._return, episode=self.episode)
            if len(self._trail) > 1:
                self.recorder.log("world/trajectory", rr.LineStrips3D([np.array(self._trail)], radii=0.02,
                                                                       colors=[(30, 120, 220)]),
                                  step=self.step_index)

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
class RecordingError(ValueError):
    """A recording that cannot be read (garbage, truncated mid-frame, missing)."""


@dataclass
class Recording:
    """What :func:`read_recording` found in a file."""

    path: Path
    metadata: dict
    env: dict
    entities: list[str]
    timelines: dict[str, tuple[float, float]]
    columns: dict[str, dict]  # entity -> {"step": array, "values": array} for Scalars on the step timeline
    episodes: dict[str, dict]  # entity -> {"episode": array, "values": array}
    static_text: dict[str, str]
    events: dict[str, list]  # entity -> [(step, text)] for text logged on the step timeline
    complete: bool  # the file has rerun's footer (closed cleanly)

    @property
    def steps(self) -> int:
        steps = [c["index"].max() + 1 for c in self.columns.values() if c["timeline"] == "step" and len(c["index"])]
        return int(max(steps)) if steps else 0

    @property
    def n_episodes(self) -> int:
        if "/events/reset" in self.columns:
            return len(self.columns["/events/reset"]["index"])
        eps = [len(c["index"]) for c in self.episodes.values()]
        return max(eps) if eps else 0

    def series(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        """``(index, values)`` of a Scalars entity, sorted by its timeline."""
        c = self.columns.get(entity) or self.episodes.get(entity)
        if c is None:
            raise KeyError(entity)
        return c["index"], c["values"]


def read_recording(path: str | Path) -> Recording:
    """Read a ``.rrd`` file with ``rerun.chunk.RrdReader`` (no viewer); ``RecordingError`` if it cannot."""
    import warnings

    from rerun.chunk import RrdReader
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording")
    chunks = []
    try:
        with warnings.catch_warnings(record=True) as caught:  # rerun warns when the footer is missing
            warnings.simplefilter("always")
            reader = RrdReader(str(path))
        complete = not any("no footer" in str(w.message) for w in caught)
        for ch in reader.stream():
            chunks.append(ch)
    except (RuntimeError, ValueError, OSError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        first = first.replace(f"Failed to read RRD file at {path}: ", "")
        if "exceeds file size" in first:
            first += " (the file ends inside a frame: truncated)"
        where = f" after {len(chunks)} readable chunks" if chunks else ""
        raise RecordingError(f"{path}: not a readable rerun recording{where}: {first}") from None
    if not chunks:
        raise RecordingError(f"{path}: the recording holds no data")

    entities: set[str] = set()
    timelines: dict[str, list[float]] = {}
    raw: dict[str, dict] = {}
    text: dict[str, str] = {}
    events: dict[str, list] = {}
    for ch in chunks:
        entity = ch.entity_path
        if entity.startswith("/__"):
            continue
        entities.add(entity)
        batch = ch.to_record_batch()
        names = batch.schema.names
        for tl in ch.timeline_names:
            col = batch.column(tl).to_numpy(zero_copy_only=False)
            if col.size:
                vals = col.astype("int64").astype(float) if col.dtype.kind in "mM" else col.astype(float)
                if col.dtype.kind == "m":
                    vals = vals / 1e9  # durations come back in nanoseconds
                timelines.setdefault(tl, []).extend([float(vals.min()), float(vals.max())])
        if "TextDocument:text" in names:
            docs = [d[0] if isinstance(d, list) else d for d in batch.column("TextDocument:text").to_pylist()]
            if ch.is_static:
                text[entity] = docs[-1]
            elif "step" in ch.timeline_names:
                at = batch.column("step").to_numpy(zero_copy_only=False).astype(np.int64)
                events.setdefault(entity, []).extend(zip(at.tolist(), docs))
        if "Scalars:scalars" in names and not ch.is_static:
            tl = next((t for t in ("step", "episode", "sample") if t in ch.timeline_names), None)
            if tl is None:
                continue
            idx = batch.column(tl).to_numpy(zero_copy_only=False).astype(np.int64)
            entry = raw.setdefault(entity, {"timeline": tl, "index": [], "values": []})
            entry["index"].append(idx)
            entry["values"].append(_scalar_rows(batch.column("Scalars:scalars")))
    columns, episodes = {}, {}
    for entity, entry in raw.items():
        idx = np.concatenate(entry["index"])
        order = np.argsort(idx, kind="stable")
        width = max(v.shape[1] for v in entry["values"])
        arr = np.concatenate([np.pad(v, ((0, 0), (0, width - v.shape[1])), constant_values=np.nan)
                              for v in entry["values"]])
        out = {"timeline": entry["timeline"], "index": idx[order], "values": arr[order]}
        (columns if entry["timeline"] == "step" else episodes)[entity] = out
    meta = json.loads(text.get("/meta/json", "{}"))
    env = json.loads(text.get("/meta/env", "{}"))
    spans = {tl: (min(v), max(v)) for tl, v in timelines.items()}
    return Recording(path, meta, env, sorted(entities), spans, columns, episodes, text, events, complete)


def _scalar_rows(col) -> np.ndarray:
    """A ``Scalars:scalars`` list column as an ``(n, width)`` float array, NaN-padded, without a
    Python loop over rows in the usual case of equal lengths and no nulls."""
    col = col.combine_chunks() if hasattr(col, "combine_chunks") else col
    n = len(col)
    lengths = col.value_lengths().to_numpy(zero_copy_only=False)
    if col.null_count == 0 and n and np.all(lengths == lengths[0]):
        flat = col.flatten().to_numpy(zero_copy_only=False).astype(np.float64)
        return flat.reshape(n, int(lengths[0]))
    rows = col.to_pylist()
    width = max((len(v) for v in rows if v is not None), default=1)
    out = np.full((n, width), np.nan)
    for i, v in enumerate(rows):
        if v is not None:
            out[i, :len(v)] = v
    return out


def _fmt(v: float) -> str:
    return f"{v:.6g}" if math.isfinite(v) else str(v)


def summarise(rec: Recording) -> str:
    """A text summary for the terminal: metadata, entities, timelines, steps, episodes, final metrics."""
    lines = [f"recording {rec.path}" + ("" if rec.complete else "  (no footer: the run was stopped early)")]
    m = rec.metadata
    for key in ("recording_id", "command", "git_commit"):
        if m.get(key):
            lines.append(f"  {key}: {m[key]}")
    for key in ("kind", "seed", "config"):
        if key in m:
            lines.append(f"  {key}: {json.dumps(m[key], default=str)}")
    if rec.env:
        lines.append(f"  env: {rec.env.get('env_id')} {json.dumps(rec.env.get('env_kwargs', {}))}")
    versions = m.get("versions", {})
    if versions:
        lines.append("  versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()))
    lines.append(f"  entities ({len(rec.entities)}): " + ", ".join(rec.entities[:12])
                 + (" …" if len(rec.entities) > 12 else ""))
    for tl, (lo, hi) in sorted(rec.timelines.items()):
        if tl in ("log_time", "log_tick"):  # rerun's own wall-clock timelines
            continue
        lines.append(f"  timeline {tl}: {_fmt(lo)} … {_fmt(hi)}")
    lines.append(f"  steps: {rec.steps}   episodes: {rec.n_episodes}")
    finals = []
    for entity in sorted(rec.columns) + sorted(rec.episodes):
        if entity.startswith(("/metrics", "/episodes", "/estimation/summary", "/learning/eval", "/localize/accuracy")):
            _, vals = rec.series(entity)
            if len(vals):
                finals.append(f"{entity} = {', '.join(_fmt(v) for v in vals[-1][:4])}")
    if finals:
        lines.append("  final: " + "; ".join(finals))
    return "\n".join(lines)


def verify_recording(rec: Recording) -> tuple[bool, str]:
    """Re-run the recorded env from its config, seeds and actions; compare qpos/qvel bit for bit."""
    if not rec.env or "/actions" not in rec.columns:
        return False, "the recording holds no environment run to verify"
    if "/physics/qpos" not in rec.columns:
        return False, "the recording holds no physics state (not a MuJoCo environment)"
    import sim  # noqa: F401  (registers the environments)
    env = gym.make(rec.env["env_id"], **rec.env.get("env_kwargs", {})).unwrapped
    space = env.action_space
    steps_a, actions = rec.series("/actions")
    steps_q, qpos = rec.series("/physics/qpos")
    _, qvel = rec.series("/physics/qvel")
    steps_r, resets = rec.series("/events/reset")
    if not (np.array_equal(steps_a, np.arange(len(steps_a))) and np.array_equal(steps_a, steps_q)):
        return False, "the recorded steps are not contiguous"
    reset_at = {int(k): v for k, v in zip(steps_r, resets)}
    options_at = {k: json.loads(t) for k, t in rec.events.get("/events/reset_options", [])}
    for k in range(len(steps_a)):
        if k in reset_at:
            seed = int(reset_at[k][0])
            env.reset(seed=None if seed < 0 else seed, options=options_at.get(k) if reset_at[k][1] else None)
        a = actions[k]
        action = int(a[0]) if isinstance(space, gym.spaces.Discrete) else a.astype(space.dtype)
        env.step(action)
        if env.data.qpos.tobytes() != qpos[k, :env.model.nq].tobytes() or \
                env.data.qvel.tobytes() != qvel[k, :env.model.nv].tobytes():
            return False, f"trajectory differs at step {k}: qpos {qpos[k, :env.model.nq]} recorded, " \
                          f"{env.data.qpos} re-simulated"
    return True, f"trajectory matches bit for bit over {len(steps_a)} steps and {len(reset_at)} episodes"


def viewer_command(path: str | Path) -> tuple[list[str], bool]:
    """The command that opens ``path`` in the rerun viewer, and whether a screen seems available."""
    has_screen = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform == "darwin"
    cmd = ["rerun", str(path)] if has_screen else ["rerun", "--web-viewer", str(path)]
    return cmd, has_screen


__all__ = ["Recorder", "RecordRun", "Recording", "RecordingError", "read_recording", "summarise",
           "verify_recording", "viewer_command", "log_world", "geom_archetype", "check_writable"]
