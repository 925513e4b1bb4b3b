"""Comparison harness: scenarios × filters × particle counts × seeds of the cart, against MuJoCo's truth.

Recommended use::

    from estimation.cart.compare import compare, markdown_table
    result = compare(["gaussian", "outliers"], ["kf", "ukf", "pf", "apf"], particles=[1000], seeds=range(10),
                     smoothing=True)   # adds smoothed_rmse: RTS for kf, FFBS for pf and apf
    print(markdown_table(result.rows))
    result.write("recordings/estimate.csv")      # or .json

Metrics, per run and then over seeds (mean and 95% CI):

- position and velocity RMSE;
- NEES = eᵀ P⁻¹ e (e = estimate − truth, n_x = 2) and NIS = yᵀ S⁻¹ y (n_z = 1; for the
  particle filter y and S are the predictive mean and variance of z). For M runs the
  run-average at each step should lie in the χ² band [χ²_{.025}(M n)/M, χ²_{.975}(M n)/M];
  the table gives the overall average, the band and the share of steps inside it;
- time per step (predict + update), and the total log-likelihood log p(z_1:T).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..filters import BASELINES, Filter, innovation_stats, particle
from .model import CartProblem, CartRun
from .scenarios import FILTERS, applicable, get_scenario

PARTICLE_FILTERS = ("pf", "apf")


def make_filter(name: str, problem: CartProblem, run: CartRun, n_particles: int = 1000, **pf_kwargs) -> Filter:
    """A :class:`~estimation.filters.Filter` by name (``kf``, ``ekf``, ``ukf``, ``pf``, ``apf``) set
    up for ``run``'s prior; the particle filters are seeded from the run's own filter seed."""
    return filter_for(name, problem, run.x0_mean, run.P0, seed=pf_kwargs.pop("seed", run.filter_seed),
                      n_particles=n_particles, **pf_kwargs)


def filter_for(name: str, problem: CartProblem, x0: np.ndarray, P0: np.ndarray, *, seed=None,
               n_particles: int = 1000, **pf_kwargs) -> Filter:
    """A :class:`~estimation.filters.Filter` by name for the prior N(x0, P0) (``seed``: the particle
    filters' ``SeedSequence``, ``Generator`` or int)."""
    if name in ("pf", "apf"):
        return particle(problem.assumed, problem.sensor, problem.scenario.disturbance_std, x0, P0, n_particles,
                        seed=seed, auxiliary=name == "apf", **pf_kwargs)
    if name not in BASELINES:
        raise ValueError(f"filter must be one of {list(FILTERS)}, got {name!r}")
    return BASELINES[name](problem.assumed, problem.sensor, problem.Q, x0, P0)


@dataclass
class FilterTrace:
    """One filter on one run: estimates, covariances and per-step statistics."""

    scenario: str
    filter: str
    particles: int | None
    seed: int
    x: np.ndarray  # (T, 2)
    P: np.ndarray  # (T, 2, 2)
    nees: np.ndarray  # (T,)
    nis: np.ndarray  # (T,)
    loglik: np.ndarray  # (T,)
    seconds: float
    pos_rmse: float
    vel_rmse: float
    clouds: list = field(default_factory=list, repr=False)  # (step, particles, weights) when asked
    smoothed: np.ndarray | None = None  # (T, 2) given the whole run: FFBS for particle filters, RTS for the KF
    smoothed_rmse: float = math.nan


#: The cart's process noise enters through the force alone (Q has rank 1), so the transition
#: density between two particles is zero off a line and backward sampling would only retrace
#: the genealogy. The smoothers' transition adds this much independent noise (1 mm, 1 mm/s);
#: measured on scenario (a) over 20 runs, FFBS then comes within 2% of RTS.
SMOOTHING_JITTER = np.diag([1e-3 ** 2, 1e-3 ** 2])


def smooth(name: str, trace: FilterTrace, problem: CartProblem, run: CartRun, history=None, *,
           seed=None) -> np.ndarray | None:
    """The trace's states given the whole run: RTS for ``kf``, FFBS (the O(N) MCMC backward kernel,
    as many trajectories as particles) for ``pf``/``apf``; None where no smoother applies."""
    from ..smoothing import ffbs_mcmc, gaussian_transition, rts
    lin = problem.assumed
    if name == "kf":
        return rts(trace.x, trace.P, lin.F, problem.Q, lin.G, run.controls)[0]
    if name in PARTICLE_FILTERS and history is not None:
        log_f = gaussian_transition(lin.F, lin.G, problem.Q + SMOOTHING_JITTER, run.controls)
        rng = seed if seed is not None else np.random.default_rng(np.random.SeedSequence(run.seed, spawn_key=(7,)))
        return ffbs_mcmc(history, log_f, len(history.logw[-1]), rng).mean(axis=1)
    return None


class CloudKeeper:
    """A step callback that keeps a particle filter's cloud every ``every`` steps, as
    ``(step, particles, weights)`` — a collector in the style of the particles package."""

    def __init__(self, every: int):
        if int(every) < 1:
            raise ValueError(f"every must be >= 1 (steps between kept clouds), got {every}")
        self.every, self.clouds = int(every), []

    def __call__(self, k: int, f) -> None:
        if k % self.every == 0:
            self.clouds.append((k, f.particles.copy(), f.weights.copy()))


def _both(first, second):
    return first if second is None else (lambda k, f: (first(k, f), second(k, f)))


def run_filter(name: str, problem: CartProblem, run: CartRun, n_particles: int = 1000,
               keep_clouds: int = 0, on_step=None, smoothing: bool = False, **pf_kwargs) -> FilterTrace:
    """Filter one run through the :class:`~estimation.filters.Filter` protocol alone. A reading
    that is NaN (missing) is passed as ``update(None)``. ``on_step(k, f)`` is called after each
    step; ``keep_clouds=k`` keeps a particle filter's cloud every k steps (for recordings)."""
    if len(run.truth) < 1:  # the RMSEs over no steps would be NaN
        raise ValueError(f"run must have at least one step, got seed {run.seed} with none")
    f = make_filter(name, problem, run, n_particles, **pf_kwargs)
    clouds = CloudKeeper(keep_clouds) if keep_clouds and name in PARTICLE_FILTERS else None
    if clouds is not None:
        on_step = _both(clouds, on_step)
    history = None
    if smoothing and name in PARTICLE_FILTERS:
        from ..smoothing import History
        history = History()
        on_step = _both(history, on_step)
    T = len(run.truth)
    xs, Ps = np.zeros((T, 2)), np.zeros((T, 2, 2))
    nis, ll = np.full(T, np.nan), np.zeros(T)
    spent = 0.0
    for k in range(T):
        z = run.measurements[k]
        t0 = time.perf_counter()
        f.predict(run.controls[k])
        f.update(None if np.isnan(z).any() else z)
        spent += time.perf_counter() - t0
        ll[k] = f.log_likelihood
        if f.y is not None:
            nis[k] = innovation_stats(f.y, f.S)[1]
        xs[k], Ps[k] = f.x, f.P
        if on_step is not None:
            on_step(k, f)
    e = xs - run.truth
    nees = nees_steps(e, Ps)
    trace = FilterTrace(problem.scenario.name, f.name, n_particles if name in PARTICLE_FILTERS else None, run.seed,
                        xs, Ps, nees, nis, ll, spent, float(np.sqrt(np.mean(e[:, 0] ** 2))),
                        float(np.sqrt(np.mean(e[:, 1] ** 2))), clouds.clouds if clouds is not None else [])
    if smoothing:
        trace.smoothed = smooth(name, trace, problem, run, history)
        if trace.smoothed is not None:
            trace.smoothed_rmse = float(np.sqrt(np.mean((trace.smoothed[:, 0] - run.truth[:, 0]) ** 2)))
    return trace


def nees_steps(e: np.ndarray, Ps: np.ndarray) -> np.ndarray:
    """NEES per step, e_tᵀ P_t⁻¹ e_t, for errors (T, d) and covariances (T, d, d). A step whose P is
    not positive definite in floating point (a small particle cloud resampled onto one or two
    points) gives inf: the filter claimed a certainty it did not have. Its inverse would give
    rounding, of any size and sign (−2e17 on a 20-particle cloud), and the comparison would
    average it in, or crash on an exactly singular P."""
    singular = np.linalg.eigvalsh(Ps)[:, 0] <= 0.0
    safe = np.where(singular[:, None, None], np.eye(Ps.shape[-1]), Ps)
    with np.errstate(all="ignore"):
        out = np.einsum("ti,tij,tj->t", e, np.linalg.inv(safe), e)
    out[singular | ~(out >= 0.0)] = math.inf  # a negative quadratic form is rounding on a near-singular P
    return out


def chi2_band(dof_per_run: int, runs: int) -> tuple[float, float]:
    """95% band for the average of ``runs`` χ²(dof_per_run) variables."""
    if dof_per_run < 1 or runs < 1:
        raise ValueError(f"dof_per_run and runs must be >= 1, got {dof_per_run} and {runs}")
    from scipy.stats import chi2  # 0.4 s to import: only where a band is asked for
    n = dof_per_run * runs
    return float(chi2.ppf(0.025, n) / runs), float(chi2.ppf(0.975, n) / runs)


def _mean_ci(v: np.ndarray) -> tuple[float, float]:
    v = np.asarray(v, dtype=float)
    ci = 1.96 * v.std(ddof=1) / math.sqrt(len(v)) if len(v) > 1 else 0.0
    return float(v.mean()), float(ci)


def summarise(traces: list[FilterTrace]) -> dict:
    """One table row from the traces of one (scenario, filter, N) over seeds."""
    M = len(traces)
    if M < 1:
        raise ValueError("traces must hold at least one trace, got none")
    nees = np.stack([t.nees for t in traces]).mean(axis=0)  # run-average at each step
    nis = np.nanmean(np.stack([t.nis for t in traces]), axis=0)  # NaN: a step with no reading
    nees_band, nis_band = chi2_band(2, M), chi2_band(1, M)
    pos, pos_ci = _mean_ci([t.pos_rmse for t in traces])
    vel, vel_ci = _mean_ci([t.vel_rmse for t in traces])
    ll, ll_ci = _mean_ci([t.loglik.sum() for t in traces])
    steps = sum(len(t.nees) for t in traces)
    return {"scenario": traces[0].scenario, "filter": traces[0].filter, "particles": traces[0].particles,
            "seeds": M, "pos_rmse": pos, "pos_rmse_ci": pos_ci, "vel_rmse": vel, "vel_rmse_ci": vel_ci,
            "nees": float(nees.mean()), "nees_lo": nees_band[0], "nees_hi": nees_band[1],
            "nees_in_band": float(np.mean((nees >= nees_band[0]) & (nees <= nees_band[1]))),
            "nis": float(nis.mean()), "nis_lo": nis_band[0], "nis_hi": nis_band[1],
            "nis_in_band": float(np.mean((nis >= nis_band[0]) & (nis <= nis_band[1]))),
            "us_per_step": 1e6 * sum(t.seconds for t in traces) / steps, "loglik": ll, "loglik_ci": ll_ci,
            **_smoothed(traces)}


def _smoothed(traces: list[FilterTrace]) -> dict:
    if all(t.smoothed is None for t in traces):
        return {}
    v, ci = _mean_ci([t.smoothed_rmse for t in traces])
    return {"smoothed_rmse": v, "smoothed_rmse_ci": ci}


@dataclass
class CompareResult:
    rows: list[dict]
    traces: list[FilterTrace]
    runs: dict  # scenario name -> list[CartRun]

    def summary(self) -> list[dict]:
        """One row per (scenario, filter, N) over the seeds its traces cover, in the order they ran."""
        groups: dict[tuple, list[FilterTrace]] = {}
        for t in self.traces:
            groups.setdefault((t.scenario, t.filter, t.particles), []).append(t)
        order = {sc: i for i, sc in enumerate(self.runs)}
        return [summarise(g) for _, g in sorted(groups.items(), key=lambda kv: order.get(kv[0][0], 0))]

    def write(self, path: str | Path) -> Path:
        """The table as CSV (``.csv``) or JSON (``.json``)."""
        return write_rows(self.rows, path)


def write_rows(rows: list[dict], path: str | Path) -> Path:
    """Table rows as CSV (``.csv``; the columns are every key any row has) or JSON (``.json``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".json":
        path.write_text(json.dumps(rows, indent=2))
    elif path.suffix == ".csv":
        with open(path, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))
            w.writeheader()
            w.writerows(rows)
    else:
        raise ValueError(f"{path}: the table is written as .csv or .json")
    return path


def compare(scenarios: Iterable[str] = ("gaussian", "outliers", "range", "mismatch"),
            filters: Iterable[str] = FILTERS, *, particles: Sequence[int] = (1000,),
            seeds: Iterable[int] = range(10), steps: int | None = None, keep_clouds: int = 0,
            progress: bool = False, smoothing: bool = False, on_run=None, **pf_kwargs) -> CompareResult:
    """Run every applicable (scenario, filter, N) on every seed; rows aggregate over seeds. With
    ``smoothing``, rows where a smoother applies get ``smoothed_rmse`` (see :func:`smooth`).

    Runs go scenario by scenario, seed by seed, every filter on a seed before the next seed;
    ``on_run(run, traces, result)`` is called when a seed is done, with its traces and the result
    so far (:meth:`CompareResult.rows` over the finished seeds)."""
    seeds = list(seeds)
    filters = list(filters)
    for f in filters:
        if f not in FILTERS:
            raise ValueError(f"filter must be one of {list(FILTERS)}, got {f!r}")
    for n in particles:
        if int(n) < 1:
            raise ValueError(f"particle counts must be >= 1, got {n}")
    pfs = [f for f in filters if f in PARTICLE_FILTERS]
    if pfs and len(particles) == 0:  # else the particle filters would silently not run
        raise ValueError(f"particles must name at least one count to run {', '.join(pfs)}, got none")
    jobs: dict[str, list] = {}
    problems = {}
    for name in scenarios:
        sc = get_scenario(name)
        if steps is not None:
            sc = dataclasses.replace(sc, steps=int(steps))
        problems[sc.name] = CartProblem(sc)
        jobs[sc.name] = [(f, n) for f in filters if applicable(f, sc)
                         for n in (particles if f in PARTICLE_FILTERS else [None])]
    result = CompareResult([], [], {})
    with tqdm(total=sum(map(len, jobs.values())) * len(seeds), unit="run", leave=False,
              disable=not progress) as bar:
        for sc_name, problem in problems.items():
            result.runs[sc_name] = []
            for run in problem.simulate(seeds):
                traces = []
                for f, n in jobs[sc_name]:
                    traces.append(run_filter(f, problem, run, n or 0, keep_clouds=keep_clouds,
                                             smoothing=smoothing, **pf_kwargs))
                    bar.update(1)
                result.runs[sc_name].append(run)
                result.traces += traces
                if on_run is not None:
                    on_run(run, traces, result)
    result.rows = result.summary()
    return result


def markdown_table(rows: list[dict]) -> str:
    smoothed = any("smoothed_rmse" in r for r in rows)
    head = ("| scenario | filter | N | pos RMSE (95% CI) | vel RMSE (95% CI) | NEES [band] in-band | "
            "NIS [band] in-band | µs/step | log-lik |" + (" smoothed pos RMSE |" if smoothed else ""))
    out = [head, "|---|---|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if smoothed else "")]
    for r in rows:
        line = (f"| {r['scenario']} | {r['filter']} | {r['particles'] or ''} | {r['pos_rmse']:.4f} ± {r['pos_rmse_ci']:.4f} "
                f"| {r['vel_rmse']:.4f} ± {r['vel_rmse_ci']:.4f} | {r['nees']:.2f} [{r['nees_lo']:.2f}, {r['nees_hi']:.2f}] "
                f"{100 * r['nees_in_band']:.0f}% | {r['nis']:.2f} [{r['nis_lo']:.2f}, {r['nis_hi']:.2f}] "
                f"{100 * r['nis_in_band']:.0f}% | {r['us_per_step']:.0f} | {r['loglik']:.1f} |")
        if smoothed:
            line += (f" {r['smoothed_rmse']:.4f} ± {r['smoothed_rmse_ci']:.4f} |" if "smoothed_rmse" in r
                     else " — |")
        out.append(line)
    return "\n".join(out)
