"""Monte Carlo localisation of the maze robot: a particle filter on its rangefinders.

Overview
--------
The state is the robot's pose ``(x, y, yaw)``. Each step:

- **predict** (:func:`sample_motion`): every particle makes the commanded move — to the
  centre of the neighbouring cell, or up against the wall when there is one — veering left
  or right with probability slip/2 each, as Maze-v0 does. Maze-v0's yaw servo does not
  finish its turn within one move: measured on random walks, a free move turns 0.95 of the
  commanded angle (sd 0.06 of it), a move into a wall 0.38 (sd 0.32: contact friction). The
  model samples that response, plus odometry noise in the style of *Probabilistic
  Robotics* (α1 rotation from rotation, α2 rotation from translation, α3 translation from
  translation, α4 translation from rotation);
- **update**: a range model of :mod:`estimation.range_models` (the likelihood field by
  default) weights the particles; one inside a wall gets zero weight.

Recommended use::

    from estimation.mcl import MCL
    from estimation.range_models import WallMap
    mcl = MCL(WallMap(layout), n=5000, slip=0.2, seed=0)   # global: particles over all free space
    mcl.predict(action); mcl.update(obs[5:])                # after each Maze-v0 step
    mcl.pose                                                # weighted mean, circular in yaw

The weights live in log scale in :class:`~estimation.particle_filter.ParticleFilter`, which
does the weighting, the ESS and the resampling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.layouts import HEADINGS

from .particle_filter import ParticleFilter
from .range_models import LikelihoodField, WallMap


@dataclass(frozen=True)
class MotionModel:
    """Maze-v0's move as the filter believes it (see the module docstring)."""

    turn_free: float = 0.95  # share of the commanded turn done in a free move
    turn_free_sd: float = 0.06
    turn_blocked: float = 0.38  # ... and in a move into a wall
    turn_blocked_sd: float = 0.32
    alpha1: float = 0.01  # rotation noise from rotation
    alpha2: float = 0.001  # rotation noise from translation
    alpha3: float = 0.002  # translation noise from translation
    alpha4: float = 0.001  # translation noise from rotation
    position_sd: float = 0.03  # where the servo leaves the robot around its target (m)
    blocked_position_sd: float = 0.08


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def sample_motion(particles: np.ndarray, action: int, rng: np.random.Generator, *, walls: WallMap, slip: float,
                  model: MotionModel = MotionModel()) -> np.ndarray:
    """Every particle after the commanded ``action`` (0 stay, 1–4 N E S W)."""
    if action == 0:
        return particles.copy()
    n = len(particles)
    x, y, yaw = particles[:, 0], particles[:, 1], particles[:, 2]
    u = rng.random(n)  # the executed move veers left (+90°) or right (−90°) with probability slip/2 each
    heading = HEADINGS[action] + np.where(u < 0.5 * slip, 0.5 * math.pi, np.where(u < slip, -0.5 * math.pi, 0.0))
    s = walls.layout.cell_size
    cx, cy = (np.floor(x / s) + 0.5) * s, (np.floor(y / s) + 0.5) * s
    dx, dy = np.rint(np.cos(heading)), np.rint(np.sin(heading))
    blocked = ~walls.free(cx + dx * s, cy + dy * s)
    reach = np.where(blocked, 0.5 * s - walls.robot_radius, s)  # up against the wall, or the next centre
    pos_sd = np.where(blocked, model.blocked_position_sd, model.position_sd)
    tx = cx + dx * reach + pos_sd * rng.standard_normal(n)
    ty = cy + dy * reach + pos_sd * rng.standard_normal(n)
    trans = np.hypot(tx - x, ty - y)
    turn = _wrap(heading - yaw)
    share = np.where(blocked, model.turn_blocked + model.turn_blocked_sd * rng.standard_normal(n),
                     model.turn_free + model.turn_free_sd * rng.standard_normal(n))
    a = model
    rot_sd = np.sqrt(a.alpha1 * turn ** 2 + a.alpha2 * trans ** 2)
    trans_sd = np.sqrt(a.alpha3 * trans ** 2 + a.alpha4 * turn ** 2)
    out = np.empty_like(particles)
    step = trans + trans_sd * rng.standard_normal(n)
    direction = np.arctan2(ty - y, tx - x)
    out[:, 0] = x + step * np.cos(direction)
    out[:, 1] = y + step * np.sin(direction)
    out[:, 2] = _wrap(yaw + share * turn + rot_sd * rng.standard_normal(n))
    return out


def sample_free(walls: WallMap, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` poses uniform over the free cells (their inner 60%), uniform yaw."""
    lay = walls.layout
    cells = np.array(lay.free_cells)
    pick = cells[rng.integers(len(cells), size=n)]
    s = lay.cell_size
    return np.column_stack([(pick[:, 1] + rng.uniform(0.2, 0.8, n)) * s,
                            (lay.rows - 1 - pick[:, 0] + rng.uniform(0.2, 0.8, n)) * s,
                            rng.uniform(-math.pi, math.pi, n)])


class MCL:
    """Monte Carlo localisation (see the module docstring); ``init`` poses, or global when None."""

    def __init__(self, walls: WallMap, *, n: int, slip: float, sensor=None, motion: MotionModel = MotionModel(),
                 init: np.ndarray | None = None, resample: str = "systematic", ess_threshold: float = 0.5,
                 seed: int | np.random.Generator | None = None):
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.walls, self.slip, self.motion = walls, float(slip), motion
        self.sensor = sensor if sensor is not None else LikelihoodField(walls)
        particles = sample_free(walls, n, rng) if init is None else np.array(init, dtype=np.float64)
        self.pf = ParticleFilter(particles, self._transition, self.sensor.logpdf, resample=resample,
                                 ess_threshold=ess_threshold, seed=rng)

    def _transition(self, particles, action, rng):
        return sample_motion(particles, int(action), rng, walls=self.walls, slip=self.slip, model=self.motion)

    def predict(self, action: int) -> None:
        self.pf.predict(action)

    def update(self, ranges) -> None:
        self.pf.update(ranges)

    @property
    def pose(self) -> np.ndarray:
        """The estimate: the weighted mean (circular in yaw) of the particles within half a cell of
        the heaviest cell's best particle — the mode's cluster, since a mean over several
        hypotheses (early in global localisation, after a slip) lies between them, in no cell."""
        w, p = self.pf.weights, self.pf.particles
        s = self.walls.layout.cell_size
        cells = np.floor(p[:, 0] / s) * 100_003 + np.floor(p[:, 1] / s)
        keys, inv = np.unique(cells, return_inverse=True)
        mass = np.bincount(inv, weights=w, minlength=len(keys))
        in_mode = inv == int(np.argmax(mass))
        centre = p[in_mode][int(np.argmax(w[in_mode]))]
        near = np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) < 0.5 * s
        wn = w[near] / w[near].sum()
        pn = p[near]
        yaw = math.atan2(float(wn @ np.sin(pn[:, 2])), float(wn @ np.cos(pn[:, 2])))
        return np.array([float(wn @ pn[:, 0]), float(wn @ pn[:, 1]), yaw])
