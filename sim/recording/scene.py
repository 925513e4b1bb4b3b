"""The scene: a compiled MuJoCo model as rerun archetypes.

:func:`log_world` logs the world once, statically — fixed geoms in world coordinates under
``/world/static``, the geoms of moving bodies in their body frames under
``/world/bodies/<body>`` — so that per-step poses of those bodies (``Transform3D``) move them.
Boxes, spheres, ellipsoids, capsules, cylinders and planes are drawn; meshes and height
fields are not (rerun has no MJCF loader).
"""

from __future__ import annotations

import mujoco
import numpy as np
import rerun as rr

from .writer import Recorder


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
    """The entity path of body ``b``: ``world/bodies/<name>``."""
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
