"""Comparison harness: localisers × seeded walks of the maze robot, against MuJoCo's true pose.

Recommended use::

    from estimation.maze.compare import MazeSetup, compare, markdown_table
    result = compare(MazeSetup("labyrinth"), ["mcl", "hmm", "ukf"], seeds=range(10), steps=40)
    print(markdown_table(result.rows()))

Methods
-------
:func:`walk` makes one seeded random walk of ``Maze-v0`` with noisy ranges (optionally with a
kidnap: the robot is carried to a random free cell, unknown to the filters). Every method then
runs on that same walk:

- ``mcl`` — :class:`estimation.maze.mcl.MCL`, global (particles over all free space) or tracking
  (from the known start), with a fixed count or KLD-sampling, optionally with recovery;
- ``hmm`` — the grid HMM of :mod:`estimation.maze.localize`, forward filtering on the wall bits
  read from the same ranges; its estimate is the centre of the most probable cell, and it has
  no heading;
- ``ukf`` — filterpy's ``UnscentedKalmanFilter`` on ``(x, y, yaw)``, the expected ranges from
  the MuJoCo :class:`~estimation.maze.range_models.RangeTable` as its measurement function. One
  Gaussian cannot hold the many hypotheses of a global start: it tracks from the known start.

Metrics, per walk and then over seeds (mean and 95% CI), from :func:`score`: success (within
half a cell for the last ``tail`` steps), steps to converge, RMSE and heading error after
converging, recovery after a kidnap; and the calibration of each method's belief
(:func:`reliability`). One walk at a time::

    from estimation.maze.compare import MazeSetup, walk, run_mcl, score
    setup = MazeSetup("labyrinth")
    w = walk(setup, steps=40, seed=0)
    track = run_mcl(setup, w, n=5000, seed=0)
    score(w, track)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import METHODS
from .localize import read_symbol, sensor_matrix, transition_matrix
from .mcl import KLD, MCL, MotionModel, Recovery, sample_motion
from .problem import MazeSetup, Walk, walk  # the problem, as the harness takes it
from .range_models import beam_angles


def wrap(a):
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class Track:
    """One method's estimates along a walk."""

    method: str
    poses: np.ndarray  # (T+1, 3); yaw NaN where the method has none
    seconds: float  # filter time over the walk
    particles: np.ndarray | None = None  # (T+1,) particles used, for MCL
    cov: np.ndarray | None = None  # (T+1, 2, 2) position covariance of the estimate
    beliefs: np.ndarray | None = None  # (T+1, K) cell beliefs, for the HMM
    cells: np.ndarray | None = None  # (T+1,) the cell index reported (−1: none), for MCL and the HMM
    confidence: np.ndarray | None = None  # (T+1,) the probability given to that cell


#: called after every MCL step with (t, mcl): lets a recorder keep clouds without the filter knowing
CloudCallback = Callable[[int, MCL], None]


def run_mcl(setup: MazeSetup, w: Walk, *, n: int | None, seed: int, sensor: str = "beam", global_: bool = True,
            kld: KLD | None = None, recovery: Recovery | None = None, compass_sd: float | None = None,
            callback: CloudCallback | None = None) -> Track:
    """MCL along ``w``: global, or from the true start (``global_=False``, a tight cloud there);
    with ``compass_sd``, reading the compass too: the heading Maze-v0 reports, ``w.poses[t, 2]``."""
    rng = np.random.default_rng(seed)
    count = n if kld is None else kld.max_particles if global_ else kld.min_particles
    init = None
    if not global_:
        init = w.poses[0] + rng.standard_normal((count, 3)) * np.array([0.05, 0.05, 0.05])
    t0 = time.perf_counter()
    mcl = MCL(setup.walls, n=count, slip=setup.slip, sensor=setup.sensor(sensor), init=init, kld=kld,
              recovery=recovery, compass_sd=compass_sd, seed=rng)
    poses, used, covs, cells, conf = [], [], [], [], []
    elapsed = 0.0
    for t in range(w.steps + 1):
        if t:
            t0 = time.perf_counter()
            mcl.predict(int(w.actions[t - 1]))
        mcl.update(w.ranges[t], heading=None if compass_sd is None else float(w.poses[t, 2]))
        pose, cov = mcl.estimate()
        elapsed += time.perf_counter() - t0
        poses.append(pose)
        covs.append(cov)
        used.append(mcl.n)
        cell, p = mcl.confidence(pose)
        cells.append(cell)
        conf.append(p)
        if callback:
            callback(t, mcl)
    return Track("mcl", np.array(poses), elapsed, np.array(used), np.array(covs), cells=np.array(cells),
                 confidence=np.array(conf))


def run_hmm(setup: MazeSetup, w: Walk, *, flip: float, start: int | None = None) -> Track:
    """Forward filtering of the grid HMM on the walls read from ``w``'s ranges, from a uniform
    belief or (``start``) the known cell. ``track.beliefs`` holds the (T+1, K) beliefs."""
    lay = setup.lay
    t0 = time.perf_counter()
    B = sensor_matrix(lay, flip)
    per_action = {a: transition_matrix(lay, a, setup.slip) for a in range(5)}
    belief = np.full(lay.n_free, 1.0 / lay.n_free)
    if start is not None:
        belief = np.eye(lay.n_free)[int(start)]
    beliefs = []
    for t in range(w.steps + 1):
        if t:
            belief = belief @ per_action[int(w.actions[t - 1])]
        obs = np.r_[0.0, 0.0, 0.0, 0.0, w.poses[t, 2], w.ranges[t]]  # the walls are read at the true yaw's beams
        belief = belief * B[:, read_symbol(obs, lay.cell_size)]
        total = belief.sum()
        belief = belief / total if total > 0 else np.full(lay.n_free, 1.0 / lay.n_free)
        beliefs.append(belief)
    beliefs = np.array(beliefs)
    s = lay.cell_size
    centres = np.array([[(c + 0.5) * s, (lay.rows - r - 0.5) * s] for r, c in lay.free_cells])
    best = beliefs.argmax(axis=1)
    est = centres[best]
    seconds = time.perf_counter() - t0
    return Track("hmm", np.column_stack([est, np.full(len(est), np.nan)]), seconds, beliefs=beliefs, cells=best,
                 confidence=beliefs[np.arange(len(best)), best])


def run_ukf(setup: MazeSetup, w: Walk, *, sigma: float = 0.2, gate: float = 3.0, q: float = 0.15) -> Track:
    """filterpy's UKF on ``(x, y, yaw)`` from the true start. Process model: the mean commanded
    move (slip ignored, its veers become process noise); measurement: the expected ranges of the
    table. A reading more than ``gate`` σ from its prediction, or at max range, is given a huge
    variance: one outlier would otherwise throw the single Gaussian off the maze."""
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

    walls, table = setup.walls, setup.table
    angles = beam_angles(w.ranges.shape[1])
    exact = MotionModel.exact()
    rng = np.random.default_rng(0)  # the exact model draws nothing but its slip coin; slip is 0

    def fx(x, dt, action=0):
        return sample_motion(np.atleast_2d(x), int(action), rng, walls=walls, slip=0.0, model=exact)[0]

    def hx(x):
        return table.expected(np.full(len(angles), x[0]), np.full(len(angles), x[1]), x[2] + angles)

    def x_mean(sigmas, wm):
        yaw = math.atan2(float(wm @ np.sin(sigmas[:, 2])), float(wm @ np.cos(sigmas[:, 2])))
        return np.array([wm @ sigmas[:, 0], wm @ sigmas[:, 1], yaw])

    def residual_x(a, b):
        d = np.subtract(a, b)
        d[2] = wrap(d[2])
        return d

    # alpha = 1, kappa = 0: no negative weight, so the predicted covariance stays positive definite
    # even when the walls make the motion strongly non-linear
    points = MerweScaledSigmaPoints(3, alpha=1.0, beta=2.0, kappa=0.0, subtract=residual_x)
    ukf = UnscentedKalmanFilter(dim_x=3, dim_z=len(angles), dt=1.0, hx=hx, fx=fx, points=points,
                                x_mean_fn=x_mean, residual_x=residual_x)
    ukf.x = w.poses[0].copy()
    ukf.P = np.diag([0.05, 0.05, 0.05]) ** 2
    ukf.Q = np.diag([q, q, 0.7 * q]) ** 2
    z_max = walls.range_max
    t0 = time.perf_counter()
    poses, covs = [], []
    for t in range(w.steps + 1):
        if t:
            ukf.predict(action=int(w.actions[t - 1]))
        z = w.ranges[t]
        r = np.full(len(z), sigma ** 2)
        r[(np.abs(z - hx(ukf.x)) > gate * math.sqrt(sigma ** 2 + ukf.P[0, 0] + ukf.P[1, 1])) | (z >= z_max)] = 1e6
        ukf.update(z, R=np.diag(r))
        ukf.x[2] = wrap(ukf.x[2])
        # the table's expected ranges are piecewise constant and the update can leave P indefinite:
        # clip its eigenvalues (at 1 mm², 1 mrad²) to keep the sigma points' Cholesky factor defined
        vals, vecs = np.linalg.eigh(0.5 * (ukf.P + ukf.P.T))
        ukf.P = (vecs * np.maximum(vals, 1e-6)) @ vecs.T
        poses.append(ukf.x.copy())
        covs.append(ukf.P[:2, :2].copy())
    return Track("ukf", np.array(poses), time.perf_counter() - t0, cov=np.array(covs))


@dataclass
class Score:
    """A method's figures on one walk (see :func:`score`)."""

    success: bool
    converged: int | None  # first step from which the error stays under half a cell (before any kidnap)
    rmse: float  # position RMSE after converging (NaN if never)
    heading: float  # mean |yaw error| (rad) after converging (NaN if never or no heading)
    recovered: bool | None = None
    recovery: int | None = None  # moves from the kidnap to re-convergence


def _settle(err: np.ndarray, ok: float, start: int, stop: int) -> int | None:
    """The first t in [start, stop) from which ``err[t:stop] < ok`` holds to ``stop``."""
    bad = np.nonzero(err[start:stop] >= ok)[0]
    t = start if len(bad) == 0 else start + int(bad[-1]) + 1
    return t if t < stop else None


def score(w: Walk, track: Track, *, tail: int = 10, within: int = 40) -> Score:
    """Success: within half a cell of the truth for the last ``tail`` steps of the walk (of the
    stretch before a kidnap for ``converged``; after it for ``recovered``, which must also come
    within ``within`` moves of the kidnap)."""
    if tail < 1:  # success over no steps would hold for any track
        raise ValueError(f"tail must be >= 1, got {tail}")
    half = 0.5 * w.cell_size
    err = np.hypot(*(track.poses[:, :2] - w.poses[:, :2]).T)
    T1 = len(err)
    success = bool(np.all(err[max(0, T1 - tail):] < half))
    stop = w.kidnap if w.kidnap is not None else T1
    conv = _settle(err, half, 0, stop)
    after = slice(conv, stop) if conv is not None else slice(0, 0)
    rmse = float(np.sqrt(np.mean(err[after] ** 2))) if conv is not None else math.nan
    yaw_err = np.abs(wrap(track.poses[after, 2] - w.poses[after, 2]))
    heading = float(np.mean(yaw_err)) if conv is not None and not np.isnan(yaw_err).any() else math.nan
    out = Score(success, conv, rmse, heading)
    if w.kidnap is not None:
        back = _settle(err, half, w.kidnap, T1)
        out.recovered = bool(back is not None and back - w.kidnap <= within and success)
        out.recovery = back - w.kidnap if back is not None else None
    return out


@dataclass
class LocalizeResult:
    """Every method on every walk: ``tracks[method][i]`` and ``scores[method][i]`` for ``walks[i]``."""

    layout: str
    seeds: list
    walks: list
    tracks: dict
    scores: dict
    global_: bool

    def rows(self) -> list[dict]:
        """One row per method (see :func:`summarise`); none before the first walk is done."""
        if not self.walks:
            return []
        return [summarise(m, self.walks, self.tracks[m], self.scores[m], global_=self.global_) for m in self.tracks]

    def head(self, k: int) -> "LocalizeResult":
        """The first ``k`` walks alone (what an interrupted comparison finished)."""
        return LocalizeResult(self.layout, self.seeds[:k], self.walks[:k], {m: t[:k] for m, t in self.tracks.items()},
                              {m: s[:k] for m, s in self.scores.items()}, self.global_)


def _ci95(values: np.ndarray) -> float:
    return float(1.96 * values.std(ddof=1) / math.sqrt(len(values))) if len(values) > 1 else math.nan


def summarise(method: str, walks: list, tracks: list, scores: list, *, global_: bool) -> dict:
    """A method's row: success rate; median steps to converge; RMSE after converging (mean over the
    seeds that converged, 95% CI); heading error (degrees); particles used; ms per step; recovery."""
    if not walks:  # no tracks either, and not because the method cannot run here
        raise ValueError("walks must hold at least one walk, got none")
    if not tracks:  # the method cannot run in this setting (the UKF, globally)
        return {"method": method, "note": "cannot localise globally (one Gaussian, one hypothesis)"}
    conv = np.array([s.converged for s in scores if s.converged is not None], dtype=float)
    rmse = np.array([s.rmse for s in scores if s.converged is not None])
    heading = np.array([s.heading for s in scores if s.converged is not None and not math.isnan(s.heading)])
    steps = sum(w.steps + 1 for w in walks)
    row = {"method": method, "seeds": len(scores),
           "success": float(np.mean([s.success for s in scores])),
           "converge_median": float(np.median(conv)) if len(conv) else math.nan,
           "rmse": float(rmse.mean()) if len(rmse) else math.nan, "rmse_ci": _ci95(rmse),
           "heading_deg": float(np.degrees(heading.mean())) if len(heading) else math.nan,
           "particles": float(np.mean([t.particles.mean() for t in tracks])) if tracks[0].particles is not None
           else math.nan,
           "ms_per_step": 1e3 * sum(t.seconds for t in tracks) / steps, "note": ""}
    if walks[0].kidnap is not None:
        rec = [s.recovery for s in scores if s.recovered]
        row["recovered"] = float(np.mean([bool(s.recovered) for s in scores]))
        row["recovery_median"] = float(np.median(rec)) if rec else math.nan
    if tracks[0].confidence is not None:
        row["ece"] = reliability(walks, tracks)[1]
    return row


def reliability(walks: list, tracks: list, bins: int = 10) -> tuple[list[dict], float]:
    """How well a method's reported probability of its cell matches how often that cell is right,
    over every step of every walk: per bin of width 1/bins, the steps, their mean reported
    probability and the share right; and the expected calibration error
    ECE = Σ_bins (n_bin / n) |share right − mean probability|."""
    conf = np.concatenate([t.confidence for t in tracks])
    right = np.concatenate([t.cells == w.cells for t, w in zip(tracks, walks)])
    k = np.minimum((conf * bins).astype(np.int64), bins - 1)  # p = 1 goes in the top bin
    table, ece = [], 0.0
    for j in range(bins):
        inside = k == j
        n = int(inside.sum())
        if n:
            p, acc = float(conf[inside].mean()), float(right[inside].mean())
            ece += n / len(conf) * abs(acc - p)
            table.append({"lo": j / bins, "hi": (j + 1) / bins, "steps": n, "reported": p, "right": acc})
    return table, float(ece)


#: the figures of :func:`summarise` that are the same bit for bit on a re-run (not the timings)
DETERMINISTIC = ("success", "converge_median", "rmse", "rmse_ci", "heading_deg", "particles", "recovered",
                 "recovery_median")


def compare(setup: MazeSetup, methods=METHODS, seeds=range(10), *, steps: int = 40, global_: bool = False,
            kidnap: int | None = None, particles: int | None = 2000, kld: KLD | None = None,
            recovery: Recovery | None = None, sensor: str = "beam", flip: float = 0.1, both: bool = False,
            compass_sd: float | None = None, callback: Callable[[str, int, int, object], None] | None = None,
            on_walk: Callable[[int, LocalizeResult], None] | None = None,
            chooser: Callable[[int], Callable] | None = None, progress: bool = False) -> LocalizeResult:
    """Every method on the same seeded walks, rows over seeds (as :func:`estimation.cart.compare.compare`
    does for the cart's filters). ``particles``: MCL's fixed count, or None with ``kld``; ``flip``:
    the HMM's wall-bit misreading probability; ``sensor``: MCL's range model, one of
    :data:`~estimation.maze.problem.SENSOR_MODELS`. ``mcl`` runs with ``recovery`` (None: without); with
    ``both``, ``mcl`` runs without it and ``mcl+recovery`` with it, side by side (the kidnap's table);
    ``compass_sd``: MCL reads the compass with this spread (rad; None: no compass).
    ``callback(method, seed, t, state)`` sees each MCL step (state: the :class:`MCL`);
    ``on_walk(i, result)`` is called when walk ``i`` is done by every method, with the result so far;
    ``chooser(seed)`` makes each walk's ``choose`` (see :func:`walk`): an active walk."""
    from tqdm import tqdm

    seeds = list(seeds)
    names = list(methods)
    if both and "mcl" in names:
        names.insert(names.index("mcl") + 1, "mcl+recovery")
    tracks = {m: [] for m in names}
    scores = {m: [] for m in names}
    walks = []
    result = LocalizeResult(setup.layout, seeds, walks, tracks, scores, global_)
    for i, seed in enumerate(tqdm(seeds, unit="seed", leave=False, disable=not progress)):
        w = walk(setup, steps=steps, seed=seed, kidnap=kidnap, choose=chooser(seed) if chooser else None)
        walks.append(w)
        for m in names:
            if m in ("mcl", "mcl+recovery"):
                cb = (lambda t, state, m=m, seed=seed: callback(m, seed, t, state)) if callback else None
                rec = recovery if m == "mcl+recovery" or not both else None
                tr = run_mcl(setup, w, n=particles, kld=kld, recovery=rec, compass_sd=compass_sd,
                             sensor=sensor, global_=global_, seed=seed, callback=cb)
            elif m == "hmm":
                tr = run_hmm(setup, w, flip=flip, start=None if global_ else w.cells[0])
            elif m == "ukf":
                if global_:
                    continue
                tr = run_ukf(setup, w, sigma=setup.model_noise["sigma_hit"])
            else:
                raise ValueError(f"method must be one of {', '.join(METHODS)}, got {m!r}")
            tracks[m].append(tr)
            scores[m].append(score(w, tr))
        if on_walk is not None:
            on_walk(i, result.head(i + 1))
    return result


def markdown_table(rows: list[dict]) -> str:
    kidnap = any("recovered" in r for r in rows)
    calibrated = any("ece" in r for r in rows)
    head = "| method | success | steps to converge (median) | RMSE after (95% CI) | heading error | particles | ms/step |"
    rule = "|---|---:|---:|---:|---:|---:|---:|"
    if kidnap:
        head += " recovered | recovery (median moves) |"
        rule += "---:|---:|"
    if calibrated:
        head += " ECE |"
        rule += "---:|"
    out = [head, rule]

    def num(v, fmt):
        return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

    for r in rows:
        if r.get("note"):
            out.append(f"| {r['method']} | {r['note']} |" + " |" * (rule.count("|") - 3))
            continue
        line = (f"| {r['method']} | {100 * r['success']:.0f}% of {r['seeds']} | {num(r['converge_median'], '.0f')} | "
                f"{num(r['rmse'], '.3f')} ± {num(r['rmse_ci'], '.3f')} | {num(r['heading_deg'], '.1f')}° | "
                f"{num(r['particles'], ',.0f')} | {r['ms_per_step']:.2f} |")
        if kidnap:
            line += f" {num(r.get('recovered'), '.0%')} | {num(r.get('recovery_median'), '.0f')} |"
        if calibrated:
            line += f" {num(r.get('ece'), '.3f')} |"
        out.append(line)
    return "\n".join(out)


def reliability_table(result: "LocalizeResult", bins: int = 10) -> str:
    """Each method's reliability diagram as a markdown table: reported probability of its cell,
    in bins, against how often the cell was right."""
    methods = [m for m, tracks in result.tracks.items() if tracks and tracks[0].confidence is not None]
    if not methods:
        return ""
    tables = {m: reliability(result.walks, result.tracks[m], bins) for m in methods}
    head = "| reported p(cell) | " + " | ".join(f"{m}: steps, right" for m in methods) + " |"
    out = [head, "|---|" + "---:|" * len(methods)]
    for j in range(bins):
        cellsp = []
        for m in methods:
            hit = next((r for r in tables[m][0] if r["lo"] == j / bins), None)
            cellsp.append("—" if hit is None else f"{hit['steps']}, {100 * hit['right']:.0f}%")
        out.append(f"| {j / bins:.1f}–{(j + 1) / bins:.1f} | " + " | ".join(cellsp) + " |")
    out.append("| ECE | " + " | ".join(f"{tables[m][1]:.3f}" for m in methods) + " |")
    return "\n".join(out)
