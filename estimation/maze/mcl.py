"""Monte Carlo localisation of the maze robot: a particle filter on its rangefinders.

Overview
--------
The state is the robot's pose ``(x, y, yaw)``. Each step:

- **predict** (:func:`sample_motion`): every particle makes the commanded move — to the
  centre of the neighbouring cell, or up against the wall when there is one — veering left
  or right with probability slip/2 each, as Maze-v0 does. How much of the commanded turn
  Maze-v0's yaw servo makes depends on the move: from the cell's centre into free space it
  makes all of it (to 0.003 rad), but a robot pressed against a wall by its last move scrapes
  it and falls short by 0.1–0.16 rad, and a move into a wall turns about 0.6 of the angle
  from the centre and 0–0.64 of it off it, by the angle. Turning against the wall, the robot
  rolls along it: from the centre it ends 0.129 m along the wall per rad turned (0.12 m for a
  quarter turn), the other way to its turn, and off the centre friction holds 0.78 of the offset
  along the wall it had. The model samples that response from tables (:class:`MotionModel`,
  measured by :func:`measure_turns` and :func:`measure_slides`), plus odometry
  noise in the style of *Probabilistic Robotics* (α1 rotation from rotation, α2 rotation
  from translation, α3 translation from translation, α4 translation from rotation);
- **update**: a range model of :mod:`estimation.maze.range_models` (the likelihood field by
  default) weights the particles; one inside a wall gets zero weight. With ``compass_sd``, a
  compass reading (Maze-v0 reports its heading, ``obs[4]``, the one the grid HMM reads the wall
  symbols with) weighs them too, by a normal on the wrapped heading error. Without it, places
  that look alike turned by a quarter or half turn can only be told apart by the moves.

Two options from *Probabilistic Robotics* (ch. 8):

- :class:`KLD` sampling (Fox, 2003) draws particles, after the motion, until there are
  enough for the occupied histogram bins: ``n = (k−1)/(2ε) (1 − 2/(9(k−1)) + √(2/(9(k−1))) z)³``
  for k bins, with z the standard normal's quantile (``Φ⁻¹(0.99) = 2.326``; nav2 passes the raw
  0.99 as z, a known quirk), between ``min_particles`` and ``max_particles``;
- :class:`Recovery` (augmented MCL) keeps short- and long-term averages of the measurement
  likelihood, w_fast and w_slow, and replaces each particle by a random free pose with
  probability max(0, 1 − w_fast / w_slow): a kidnapped robot is found again.

Recommended use::

    from estimation.maze.mcl import MCL
    from estimation.maze.range_models import WallMap
    mcl = MCL(WallMap(layout), n=5000, slip=0.2, compass_sd=0.15, seed=0)  # global: over all free space
    mcl.update(obs[5:], heading=obs[4])                     # the start's reading
    mcl.predict(action); mcl.update(obs[5:], heading=obs[4])  # after each Maze-v0 step
    mcl.pose                                                # weighted mean, circular in yaw

The weights live in log scale in :class:`~estimation.particle_filter.ParticleFilter`, which
does the weighting, the ESS and the resampling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from sim.layouts import HEADINGS

from ..particle_filter import ParticleFilter
from .compass import compass_logpdf
from .range_models import LikelihoodField, WallMap

#: the upper edges (rad) of the |commanded turn| bins of :class:`MotionModel`'s turn table: about
#: none, a quarter turn either side of 1.57, and a half turn (the last bin runs to π)
TURN_EDGES = (0.3, 1.3, 1.8, 2.9)
#: the rows of the turn table: where the move starts and where it ends
SITUATIONS = ("free, from the centre", "free, off the centre", "blocked, from the centre", "blocked, off the centre")


@dataclass(frozen=True)
class MotionModel:
    """Maze-v0's move as the filter believes it (see the module docstring).

    ``turn_share[k][j]`` is the share of the commanded turn the yaw servo makes in situation k
    (:data:`SITUATIONS`: free or blocked, starting within ``centred`` of the cell's centre or
    not) for a turn in bin j (:data:`TURN_EDGES`), ``turn_sd[k][j]`` the spread of the turn
    made (rad, at least ``turn_sd_min``). In a blocked move the robot ends against the wall at
    ``slide_keep[o] · a + slide_roll[o] · θ`` along it, with ``a`` its offset along the wall
    before the move, ``θ`` the mean turn made, and o = 0 from the centre, 1 off it. The defaults
    are :func:`measure_turns` and :func:`measure_slides` on 6,000 random moves of ``labyrinth``
    (seed 1), rounded (the slides' spread about that fit: 0.0007 m from the centre, 0.025 m off
    it)."""

    turn_share: tuple = ((1.005, 1.005, 0.999, 0.999, 0.999),
                         (0.69, 0.865, 0.897, 0.93, 0.999),
                         (0.838, 0.838, 0.596, 0.596, 0.585),
                         (0.001, -0.003, 0.279, 0.637, 0.637))
    turn_sd: tuple = ((0.001, 0.001, 0.001, 0.001, 0.001),
                      (0.003, 0.009, 0.001, 0.086, 0.0),
                      (0.001, 0.001, 0.023, 0.023, 0.0),
                      (0.0, 0.058, 0.041, 0.055, 0.055))
    turn_sd_min: float = 0.02  # a floor: a particle's yaw is not the robot's, and the filter needs spread
    centred: float = 0.1  # a move starts "from the centre" within this distance of it (m); a blocked move
    # leaves the robot 0.2 m off it (half a cell less its radius)
    alpha1: float = 0.0001  # rotation noise from rotation
    alpha2: float = 0.001  # rotation noise from translation
    alpha3: float = 0.002  # translation noise from translation
    alpha4: float = 0.001  # translation noise from rotation
    position_sd: float = 0.03  # where the servo leaves the robot around its target (m)
    blocked_position_sd: float = 0.08
    slide_keep: tuple = (0.471, 0.777)  # blocked, (from the centre, off it): share kept of the offset along the wall
    slide_roll: tuple = (-0.129, -0.044)  # blocked: metres along the wall per rad turned

    @classmethod
    def exact(cls) -> MotionModel:
        """The mean move, without noise: every spread 0 (the UKF's process model, and tests')."""
        zeros = tuple((0.0,) * (len(TURN_EDGES) + 1) for _ in SITUATIONS)
        return cls(turn_sd=zeros, turn_sd_min=0.0, alpha1=0, alpha2=0, alpha3=0, alpha4=0, position_sd=0,
                   blocked_position_sd=0)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _situation(blocked: np.ndarray, off: np.ndarray) -> np.ndarray:
    return 2 * blocked.astype(np.int64) + off.astype(np.int64)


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
    turn = _wrap(heading - yaw)
    off = np.hypot(x - cx, y - cy) > model.centred
    k = _situation(blocked, off)
    j = np.searchsorted(TURN_EDGES, np.abs(turn), side="right")
    share = np.asarray(model.turn_share)[k, j]
    # Against a wall the turning robot rolls along it, and friction holds part of its offset along
    # it; the servo's pull back to the centre line does not win against that friction.
    o = off.astype(np.int64)
    along = (y - cy) * dx - (x - cx) * dy  # offset along the wall, on the axis (-dy, dx): 90° left of the move
    slide = np.where(blocked, np.asarray(model.slide_keep)[o] * along + np.asarray(model.slide_roll)[o] * share * turn,
                     0.0)
    tx = cx + dx * reach - dy * slide + pos_sd * rng.standard_normal(n)
    ty = cy + dy * reach + dx * slide + pos_sd * rng.standard_normal(n)
    trans = np.hypot(tx - x, ty - y)
    turn_sd = np.maximum(np.asarray(model.turn_sd)[k, j], model.turn_sd_min)
    a = model
    rot_sd = np.sqrt(a.alpha1 * turn ** 2 + a.alpha2 * trans ** 2 + turn_sd ** 2)
    trans_sd = np.sqrt(a.alpha3 * trans ** 2 + a.alpha4 * turn ** 2)
    out = np.empty_like(particles)
    step = trans + trans_sd * rng.standard_normal(n)
    direction = np.arctan2(ty - y, tx - x)
    out[:, 0] = x + step * np.cos(direction)
    out[:, 1] = y + step * np.sin(direction)
    out[:, 2] = _wrap(yaw + share * turn + rot_sd * rng.standard_normal(n))
    return out


def _random_moves(env, moves: int, seed: int):
    """``moves`` uniformly random moves of a Maze-v0 ``env`` (seeded): for each one that does not
    end the episode, ``((x, y, yaw) before, the cell before, obs after, info after, cell size)``."""
    base = getattr(env, "unwrapped", env)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    s = base.layout.cell_size
    for _ in range(moves):
        before, cell0 = (float(obs[0]), float(obs[1]), float(obs[4])), info["cell"]
        obs, _, terminated, truncated, info = env.step(int(rng.integers(1, 5)))
        if terminated or truncated:
            obs, info = env.reset(seed=int(rng.integers(2**31)))
            continue
        yield before, cell0, obs, info, s


def measure_turns(env, moves: int = 6000, seed: int = 1, centred: float = 0.1):
    """Maze-v0's yaw response, measured: ``(share, sd, count)``, each (4, 5) — situation
    (:data:`SITUATIONS`) by |commanded turn| bin (:data:`TURN_EDGES`) — from ``moves`` uniformly
    random moves of ``env`` (a Maze-v0, slip included: the turn is the one to the executed
    move's heading). ``share`` is the least-squares slope of the turn made on the turn
    commanded, ``sd`` the spread of the turn made about it (rad); a bin never seen takes the
    nearest seen bin's figures of its situation (count 0)."""
    turns, made, where = [], [], []
    for before, cell0, obs, info, s in _random_moves(env, moves, seed):
        x, y, yaw0 = before
        off = math.hypot(x - (math.floor(x / s) + 0.5) * s, y - (math.floor(y / s) + 0.5) * s) > centred
        turns.append(float(_wrap(np.float64(HEADINGS[info["move"]] - yaw0))))
        made.append(float(_wrap(np.float64(obs[4] - yaw0))))
        where.append(2 * (info["cell"] == cell0) + off)
    turns, made, where = np.array(turns), np.array(made), np.array(where)
    j = np.searchsorted(TURN_EDGES, np.abs(turns), side="right")
    shape = (len(SITUATIONS), len(TURN_EDGES) + 1)
    share, sd, count = np.full(shape, np.nan), np.full(shape, np.nan), np.zeros(shape, dtype=np.int64)
    for k in range(shape[0]):
        for b in range(shape[1]):
            sel = (where == k) & (j == b)
            count[k, b] = int(sel.sum())
            if count[k, b] and np.any(turns[sel] != 0):
                t, m = turns[sel], made[sel]
                share[k, b] = float(t @ m / (t @ t))
                sd[k, b] = float(np.sqrt(np.mean((m - share[k, b] * t) ** 2)))
        seen = np.nonzero(~np.isnan(share[k]))[0]
        for b in range(shape[1]):
            if np.isnan(share[k, b]) and len(seen):
                near = seen[np.argmin(np.abs(seen - b))]
                share[k, b], sd[k, b] = share[k, near], sd[k, near]
    return share, sd, count


def measure_slides(env, moves: int = 6000, seed: int = 1, centred: float = 0.1):
    """Maze-v0's slide along the wall in a blocked move, measured: ``(keep, roll, sd, count)``,
    each of 2 (from the centre, off it), from ``moves`` random moves as :func:`measure_turns`
    makes them. With ``a`` the robot's offset from its cell's centre along the wall (on the axis
    90° left of the executed move) before the move and ``θ`` the turn it made, the offset after
    is fitted by least squares as ``keep · a + roll · θ``; ``sd`` is the spread about the fit (m).
    A situation never seen gives NaN (count 0)."""
    rows = []
    for (x, y, yaw0), cell0, obs, info, s in _random_moves(env, moves, seed):
        if info["cell"] != cell0:
            continue
        cx, cy = (math.floor(x / s) + 0.5) * s, (math.floor(y / s) + 0.5) * s
        h = HEADINGS[info["move"]]
        ax, ay = -round(math.sin(h)), round(math.cos(h))  # along the wall: 90° left of the move
        rows.append((math.hypot(x - cx, y - cy) > centred, (x - cx) * ax + (y - cy) * ay,
                     (float(obs[0]) - cx) * ax + (float(obs[1]) - cy) * ay,
                     float(_wrap(np.float64(obs[4] - yaw0)))))
    r = np.array(rows, dtype=np.float64).reshape(-1, 4)
    keep, roll, sd, count = np.full(2, np.nan), np.full(2, np.nan), np.full(2, np.nan), np.zeros(2, dtype=np.int64)
    for k in range(2):
        sel = r[r[:, 0] == k]
        count[k] = len(sel)
        if len(sel):
            a = sel[:, [1, 3]]
            (keep[k], roll[k]), *_ = np.linalg.lstsq(a, sel[:, 2], rcond=None)
            sd[k] = float(np.sqrt(np.mean((sel[:, 2] - a @ np.array([keep[k], roll[k]])) ** 2)))
    return keep, roll, sd, count


Z_99 = 2.3263478740408408  # Φ⁻¹(0.99)


def kld_counts(k: np.ndarray, epsilon: float, z: float) -> np.ndarray:
    """Particles enough for each of an array of occupied-bin counts (Fox, 2003)."""
    k = np.asarray(k, dtype=np.float64)
    km1 = np.maximum(k - 1.0, 1.0)
    a = 2.0 / (9.0 * km1)
    with np.errstate(over="ignore"):  # a tiny epsilon asks for more than any count: capped, not wrapped
        n = np.minimum(np.ceil(km1 / (2.0 * epsilon) * (1.0 - a + np.sqrt(a) * z) ** 3), 2.0 ** 62)
    return np.where(k <= 1, 1, n).astype(np.int64)


def kld_count(k: int, epsilon: float = 0.05, z: float = Z_99) -> int:
    """Particles enough for ``k`` occupied bins (Fox, 2003; see the module docstring)."""
    return int(kld_counts(np.array([k]), epsilon, z)[0])


@dataclass(frozen=True)
class KLD:
    """KLD-sampling settings: error bound, quantile, histogram bin sizes, particle limits."""

    epsilon: float = 0.05
    quantile: float = 0.99
    bin_xy: float = 0.5
    bin_yaw: float = math.radians(10.0)
    min_particles: int = 500
    max_particles: int = 20_000

    @property
    def z(self) -> float:
        """The standard normal's ``quantile`` (2.326 for 0.99)."""
        return NormalDist().inv_cdf(self.quantile)

    def __post_init__(self):
        if not 0 < self.epsilon < 1 or not 0.5 < self.quantile < 1:
            raise ValueError(f"KLD epsilon must be in (0, 1) and quantile in (0.5, 1), got {self.epsilon}, "
                             f"{self.quantile}")
        if not 1 <= self.min_particles <= self.max_particles:
            raise ValueError(f"KLD needs 1 <= min_particles <= max_particles, got {self.min_particles}, "
                             f"{self.max_particles}")


@dataclass(frozen=True)
class Recovery:
    """Augmented MCL: the rates of the long- and short-term likelihood averages (α_slow < α_fast)."""

    alpha_slow: float = 0.001
    alpha_fast: float = 0.1

    def __post_init__(self):
        if not 0 < self.alpha_slow < self.alpha_fast <= 1:
            raise ValueError(f"recovery needs 0 < alpha_slow < alpha_fast <= 1, got {self.alpha_slow}, "
                             f"{self.alpha_fast}")


def _average(log_w: float, alpha: float, ll: float) -> float:
    """log of the running average w ← w + α (exp(ll) − w), on the log scale; α = 1 keeps the last."""
    if alpha >= 1.0:
        return ll
    return float(np.logaddexp(math.log1p(-alpha) + log_w, math.log(alpha) + ll))


class MCL:
    """Monte Carlo localisation (see the module docstring); ``init`` poses, or global when None."""

    def __init__(self, walls: WallMap, *, n: int, slip: float, sensor=None, motion: MotionModel = MotionModel(),
                 init: np.ndarray | None = None, resample: str = "systematic", ess_threshold: float = 0.5,
                 kld: KLD | None = None, recovery: Recovery | None = None, compass_sd: float | None = None,
                 seed: int | np.random.Generator | None = None):
        # a normal on the wrapped error is a density on the circle only for a spread well below pi
        if compass_sd is not None and not 0 < compass_sd <= 1.0:
            raise ValueError(f"compass_sd must be in (0, 1] rad, or None for no compass, got {compass_sd!r}")
        self.compass_sd = compass_sd
        self._heading: float | None = None  # the compass reading of the update under way
        self._fresh = init is None  # a global start before its first update: its headings may be drawn then
        self.rng = rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.walls, self.slip, self.motion, self.kld, self.recovery = walls, float(slip), motion, kld, recovery
        self.sensor = sensor if sensor is not None else LikelihoodField(walls)
        self.resample_name = resample
        # with KLD, predict() resamples every step; the filter's own ESS rule then never fires
        self.ess_threshold = 1e-12 if kld is not None else ess_threshold
        if init is None and n < 1:  # name the argument given, not the particle filter's
            raise ValueError(f"n must be >= 1, got {n}")
        particles = walls.sample_free(n, rng) if init is None else np.array(init, dtype=np.float64)
        if init is not None and (particles.ndim != 2 or len(particles) < 1):
            raise ValueError(f"init must be an (N, 3) array of poses with N >= 1, got shape {particles.shape}")
        self.pf = self._filter(particles)
        self.log_w_slow = self.log_w_fast = None
        self.injected = 0  # random poses injected at the last update
        self._lookup: np.ndarray | None = None  # (rows, cols) -> free-cell index, made when first needed

    def _filter(self, particles: np.ndarray) -> ParticleFilter:
        return ParticleFilter(particles, self._transition, self._loglik, resample=self.resample_name,
                              ess_threshold=self.ess_threshold, seed=self.rng)

    def _loglik(self, particles: np.ndarray, ranges: np.ndarray) -> np.ndarray:
        ll = self.sensor.logpdf(particles, ranges)
        if self._heading is None:
            return ll
        return ll + compass_logpdf(particles[:, 2], self._heading, self.compass_sd)

    def _compass_draw(self, n: int, heading: float) -> np.ndarray:
        return _wrap(heading + self.compass_sd * self.rng.standard_normal(n))

    def _transition(self, particles, action, rng):
        return sample_motion(particles, int(action), rng, walls=self.walls, slip=self.slip, model=self.motion)

    @property
    def n(self) -> int:
        return self.pf.N

    def predict(self, action: int) -> None:
        self._fresh = False  # moved: the headings are no longer the uniform prior a compass may draw
        if self.kld is None:
            self.pf.predict(action)
            return
        # KLD: candidates drawn from the weighted set, moved and binned a batch at a time (the first the
        # size of the current set, then doubling), kept up to the first count that is enough for the
        # bins occupied so far. Drawing all max_particles at once would cost that many moves every step.
        k, rng = self.kld, self.rng
        parts, seen = [], np.empty(0, dtype=np.int64)
        total, batch = 0, max(k.min_particles, self.pf.N)
        m = None
        while m is None and total < k.max_particles:
            size = min(batch, k.max_particles - total)
            idx = self.pf.resample_fn(self.pf.weights, rng, size)
            moved = self._transition(self.pf.particles[rng.permutation(idx)], action, rng)
            key = (np.floor(moved[:, 0] / k.bin_xy).astype(np.int64) * 1_000_003
                   + np.floor(moved[:, 1] / k.bin_xy).astype(np.int64)) * 1_000 \
                + np.floor((moved[:, 2] + math.pi) / k.bin_yaw).astype(np.int64)
            # occupied bins after each candidate: the bins seen before, plus first sightings in this batch
            uniq, first_at = np.unique(key, return_index=True)
            new = ~np.isin(uniq, seen, assume_unique=True)
            first = np.zeros(size, dtype=bool)
            first[first_at[new]] = True
            bins = len(seen) + np.cumsum(first)
            seen = np.union1d(seen, uniq)
            need = np.maximum(kld_counts(bins, k.epsilon, k.z), k.min_particles)
            enough = np.nonzero(total + np.arange(1, size + 1) >= need)[0]
            parts.append(moved)
            if len(enough):
                m = total + int(enough[0]) + 1
            total += size
            batch *= 2
        particles = np.concatenate(parts)[:m if m is not None else total]
        self.pf = self._filter(particles.copy())

    def update(self, ranges, heading: float | None = None) -> None:
        """Weight by the ranges and, with ``compass_sd``, the compass ``heading`` (rad; None: no
        reading this step). A global start's first compass reading, before any move, draws its
        headings from the compass's normal instead of weighting uniform ones: the same posterior
        (for ``compass_sd`` well below π), with no particle spent on headings the compass rules
        out. With recovery, give a heading at every update or at none: the averages of the
        likelihood compare updates, and the compass's factor is in each one that reads it."""
        if heading is not None and self.compass_sd is None:
            raise ValueError("update got a compass heading, but this MCL has no compass (compass_sd=None)")
        if heading is not None and not math.isfinite(heading):
            raise ValueError(f"heading must be a finite angle (rad), got {heading!r}")
        pf = self.pf
        drawn = heading is not None and self._fresh
        if drawn:
            uniform = pf.particles[:, 2].copy()
            pf.particles[:, 2] = self._compass_draw(pf.N, heading)
        self._heading = None if drawn else heading  # drawn from the compass: weighting again would count it twice
        try:
            pf.update(ranges)
        except Exception:
            if drawn:  # a refused reading leaves the start as it was
                pf.particles[:, 2] = uniform
            raise
        finally:
            self._heading = None
        self._fresh = False
        self.injected = 0
        # the drawn start's evidence lacks the compass's factor that later updates have: the
        # likelihood averages start from the next update instead
        if self.recovery is None or drawn or not math.isfinite(pf.log_likelihood):
            return
        r = self.recovery
        ll = pf.log_likelihood  # log of the average likelihood under the previous weights
        if self.log_w_slow is None:
            self.log_w_slow = self.log_w_fast = ll
        else:
            self.log_w_slow = _average(self.log_w_slow, r.alpha_slow, ll)
            self.log_w_fast = _average(self.log_w_fast, r.alpha_fast, ll)
        p = max(0.0, 1.0 - math.exp(self.log_w_fast - self.log_w_slow))
        if p <= 0.0:
            return
        # both averages start again from the next update, as nav2's AMCL does after an injection:
        # otherwise the long-term average, still that of the lost cloud, keeps injecting for many moves
        self.log_w_slow = self.log_w_fast = None
        if self.kld is None:
            # a fixed count: each particle is replaced by a random pose with probability p
            if not pf.resampled:
                pf.resample()  # injection replaces particles of equal weight
            swap = self.rng.random(pf.N) < p
            self.injected = int(swap.sum())
            if self.injected:
                pf.particles[swap] = self._random_poses(self.injected, heading)
            return
        # KLD: the same mixture, (1 - p) the cloud and p uniform, but with the uniform part drawn
        # at up to max_particles poses (a few hundred random poses cannot find a robot in a maze);
        # KLD's next predict then keeps as many of the mixture's draws as its bins need.
        m = int(self.rng.binomial(self.kld.max_particles, p))
        if m == 0:
            return
        self.injected = m
        logw = np.concatenate([pf.logw + math.log1p(-p) if p < 1.0 else np.full(pf.N, -math.inf),
                               np.full(m, math.log(p) - math.log(m))])
        self.pf = self._filter(np.vstack([pf.particles, self._random_poses(m, heading)]))
        self.pf.logw = logw
        self.pf.weights = np.exp(logw)

    def _random_poses(self, m: int, heading: float | None) -> np.ndarray:
        """Recovery's random poses: uniform over free space, headed by the compass when it read."""
        poses = self.walls.sample_free(m, self.rng)
        if heading is not None:
            poses[:, 2] = self._compass_draw(m, heading)
        return poses

    def _mode(self) -> tuple[np.ndarray, np.ndarray]:
        """The particles within half a cell of the heaviest cell's best particle, and their
        normalised weights."""
        w, p = self.pf.weights, self.pf.particles
        s = self.walls.layout.cell_size
        cells = np.floor(p[:, 0] / s) * 100_003 + np.floor(p[:, 1] / s)
        keys, inv = np.unique(cells, return_inverse=True)
        mass = np.bincount(inv, weights=w, minlength=len(keys))
        in_mode = inv == int(np.argmax(mass))
        centre = p[in_mode][int(np.argmax(w[in_mode]))]
        near = np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1]) < 0.5 * s
        return p[near], w[near] / w[near].sum()

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """``(pose, cov)``: the weighted mean (circular in yaw) of the particles within half a cell
        of the heaviest cell's best particle — the mode's cluster, since a mean over several
        hypotheses (early in global localisation, after a slip) lies between them, in no cell —
        and the weighted covariance (2 x 2) of their positions."""
        pn, wn = self._mode()
        xy = wn @ pn[:, :2]
        d = pn[:, :2] - xy
        yaw = math.atan2(float(wn @ np.sin(pn[:, 2])), float(wn @ np.cos(pn[:, 2])))
        return np.array([xy[0], xy[1], yaw]), (d * wn[:, None]).T @ d

    def cell_belief(self) -> np.ndarray:
        """The particles' weight in each free cell of the layout, shape (n_free,): MCL's belief over
        cells, summing to the weight of the particles that lie in free cells (1 unless some are
        in a wall)."""
        lay = self.walls.layout
        p, s = self.pf.particles, lay.cell_size
        rows = lay.rows - 1 - np.floor(p[:, 1] / s).astype(np.int64)
        cols = np.floor(p[:, 0] / s).astype(np.int64)
        on = (rows >= 0) & (rows < lay.rows) & (cols >= 0) & (cols < lay.cols)
        index = self._cell_lookup()[np.where(on, rows, 0), np.where(on, cols, 0)]
        ok = on & (index >= 0)
        return np.bincount(index[ok], weights=self.pf.weights[ok], minlength=lay.n_free)

    def _cell_lookup(self) -> np.ndarray:
        """(rows, cols) → free-cell index, −1 for walls; made once."""
        if self._lookup is None:
            lay = self.walls.layout
            self._lookup = np.full((lay.rows, lay.cols), -1, dtype=np.int64)
            for i, (r, c) in enumerate(lay.free_cells):
                self._lookup[r, c] = i
        return self._lookup

    def confidence(self, pose: np.ndarray | None = None) -> tuple[int, float]:
        """``(cell, p)``: the free cell of the estimate (``pose``, by default :meth:`estimate`'s) and the
        weight of the particles in it — the probability MCL gives that the robot is in the cell it
        reports (−1 and 0 for a pose in no free cell)."""
        pose = self.estimate()[0] if pose is None else pose
        lay = self.walls.layout
        cell = lay.world_to_cell(float(pose[0]), float(pose[1]))
        index = lay.cell_index(cell) if lay.is_free(cell) else -1
        return index, float(self.cell_belief()[index]) if index >= 0 else 0.0

    @property
    def pose(self) -> np.ndarray:
        """The estimate's pose (see :meth:`estimate`)."""
        return self.estimate()[0]

    @property
    def cov(self) -> np.ndarray:
        """The estimate's position covariance (see :meth:`estimate`)."""
        return self.estimate()[1]
