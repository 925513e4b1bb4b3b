"""Loading and building MuJoCo worlds.

- :func:`model_path` finds a file shipped in ``models/`` (works installed, not only in a checkout).
- :func:`load_model` compiles an MJCF file and names the file in any error.
- :func:`build_maze` turns a :class:`~sim.layouts.Layout` into an ``MjSpec``: a floor,
  wall boxes, and a planar robot (x and y slide joints, a yaw hinge, velocity
  actuators on all three, a ring of rangefinders).

Example::

    import mujoco
    from sim.layouts import load_layout
    from sim.worlds import build_maze
    spec = build_maze(load_layout("grid3x3"))
    model = spec.compile(); data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=100)
"""

from __future__ import annotations

import logging
from pathlib import Path

import mujoco
import numpy as np

from .layouts import WALL, Layout, models_dir

# MuJoCo's default warning handler appends to MUJOCO_LOG.TXT in the current directory whenever a
# simulation goes unstable; route its warnings to Python logging instead (the envs report
# instability through info["unstable"]). Only when nobody installed a handler before us.
if mujoco.get_mju_user_warning() is None:
    mujoco.set_mju_user_warning(logging.getLogger("mujoco").warning)

#: Physics settings of the maze robot (SI units).
ROBOT = dict(radius=0.3, half_height=0.1, mass=1.0, kv=40.0, kv_yaw=2.0, z=0.15, vmax=20.0, wmax=40.0)
TIMESTEP = 0.02
WALL_HEIGHT = 0.25


_QPOS, _QVEL, _QACC = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
                       int(mujoco.mjtWarning.mjWARN_BADQACC))


def went_unstable(data: mujoco.MjData) -> bool:
    """True once MuJoCo has found NaN or huge qpos, qvel or qacc since the last ``mj_resetData``.

    MuJoCo then resets the state itself and only warns; the counters survive its reset.
    """
    w = data.warning.number
    return bool(w[_QPOS] + w[_QVEL] + w[_QACC])


def model_path(name: str) -> Path:
    """Path of a file shipped in ``models/`` (``"cart.xml"``, ``"mazes/old_town.txt"``)."""
    path = models_dir() / name
    if not path.is_file():
        raise ValueError(f"{name!r} is not a file shipped in models/ ({path})")
    return path


def load_model(path: str | Path) -> mujoco.MjModel:
    """Compile an MJCF file; a missing or malformed file raises ``ValueError`` naming it."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: MJCF file not found")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:  # MuJoCo reports XML and compile errors as ValueError, with line numbers
        raise ValueError(f"{path}: {exc}") from None


def _wall_runs(layout: Layout) -> list[tuple[int, int, int]]:
    """Horizontal runs of wall cells, ``(row, first col, last col)``, including the outer wall."""
    cols = layout.cols
    padded = [WALL * (cols + 2)] + [WALL + row + WALL for row in layout.grid] + [WALL * (cols + 2)]
    runs = []
    for r, row in enumerate(padded):
        c = 0
        while c < len(row):
            if row[c] == WALL:
                c0 = c
                while c < len(row) and row[c] == WALL:
                    c += 1
                runs.append((r - 1, c0 - 1, c - 2))
            else:
                c += 1
    return runs


def _yaw_quat(yaw: float, pitch_down: bool = False) -> np.ndarray:
    q = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    if not pitch_down:
        return q
    # A rangefinder looks along the site's +z axis: tilt +z onto +x (90° about y), then yaw.
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, q, np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]))
    return out


def build_maze(layout: Layout, *, n_rangefinders: int = 8, timestep: float = TIMESTEP) -> mujoco.MjSpec:
    """An ``MjSpec`` of ``layout``: floor, wall boxes, robot at the start cell, a top-down camera ``"top"``."""
    if n_rangefinders < 1:
        raise ValueError(f"n_rangefinders must be >= 1, got {n_rangefinders}")
    s = layout.cell_size
    spec = mujoco.MjSpec()
    spec.modelname = f"maze_{layout.name}".replace(":", "_")
    spec.option.timestep = timestep
    # Velocity actuators diverged with the Euler integrator in a probe; implicitfast is stable.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -9.81]
    width, height = layout.cols * s, layout.rows * s
    world = spec.worldbody
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[width / 2 + s, height / 2 + s, 0.05],
                   pos=[width / 2, height / 2, 0.0], rgba=[0.85, 0.85, 0.8, 1.0], contype=0, conaffinity=0)
    for i, (r, c0, c1) in enumerate(_wall_runs(layout)):
        n = c1 - c0 + 1
        world.add_geom(name=f"wall{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=[n * s / 2, s / 2, WALL_HEIGHT],
                       pos=[(c0 + n / 2) * s, (layout.rows - r - 0.5) * s, WALL_HEIGHT],
                       rgba=[0.35, 0.35, 0.45, 1.0])
    for cell in sorted(layout.goals):
        x, y = layout.cell_to_world(cell)
        world.add_site(name=f"goal_{cell[0]}_{cell[1]}", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=[0.45 * s, 0.45 * s, 0.005], pos=[x, y, 0.005], rgba=[0.2, 0.8, 0.3, 0.6])
    world.add_light(name="sun", pos=[width / 2, height / 2, 10.0], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    world.add_camera(name="top", pos=[width / 2, height / 2, 0.9 * max(width, height) + 1.0], quat=[1, 0, 0, 0],
                     fovy=60.0)

    x0, y0 = layout.cell_to_world(layout.start)
    robot = world.add_body(name="robot", pos=[x0, y0, ROBOT["z"]])
    # ref = start position, so qpos is the world position and mj_resetData puts the robot on the start.
    for name, jtype, axis, ref in (("x", mujoco.mjtJoint.mjJNT_SLIDE, [1, 0, 0], x0),
                                   ("y", mujoco.mjtJoint.mjJNT_SLIDE, [0, 1, 0], y0),
                                   ("yaw", mujoco.mjtJoint.mjJNT_HINGE, [0, 0, 1], 0.0)):
        robot.add_joint(name=name, type=jtype, axis=axis, ref=ref)
    robot.add_geom(name="chassis", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                   size=[ROBOT["radius"] * s, ROBOT["half_height"], 0], mass=ROBOT["mass"],
                   rgba=[0.9, 0.4, 0.1, 1.0], friction=[0.1, 0.005, 0.0001])
    robot.add_geom(name="nose", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05 * s, 0.05 * s, 0.02],
                   pos=[0.8 * ROBOT["radius"] * s, 0, ROBOT["half_height"] + 0.02], mass=0.001,
                   contype=0, conaffinity=0, rgba=[0.1, 0.1, 0.1, 1.0])
    for k in range(n_rangefinders):
        yaw = 2 * np.pi * k / n_rangefinders
        robot.add_site(name=f"rf{k}", pos=[0, 0, 0], quat=_yaw_quat(yaw, pitch_down=True))
        sensor = spec.add_sensor(name=f"range{k}", type=mujoco.mjtSensor.mjSENS_RANGEFINDER,
                                 objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"rf{k}")
        # Required through MjSpec (XML sets it by default), else compile fails: report the distance.
        sensor.intprm[0] = 1 << int(mujoco.mjtRayDataField.mjRAYDATA_DIST)
    for joint, kv, limit in (("x", ROBOT["kv"], ROBOT["vmax"]), ("y", ROBOT["kv"], ROBOT["vmax"]),
                             ("yaw", ROBOT["kv_yaw"], ROBOT["wmax"])):
        act = spec.add_actuator(name=f"v{joint}", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_velocity(kv=kv)
        act.ctrllimited = True
        act.ctrlrange = [-limit, limit]
    return spec
