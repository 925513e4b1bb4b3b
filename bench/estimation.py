"""Estimation benchmark: the particle filter's cost per particle per step, on one core.

Prints, in one run, on the 2-D cart model of scenario (a):
- PF time per step at N = 1,000, 10,000 and 100,000 in ns per particle per step, split
  into the two callables (transition, log-likelihood) and the filter's own work
  (weights, ESS, estimates, resampling). The estimates are computed when read: the plain
  rows read ``x`` and ``P`` after every update (all the filter gave before they became lazy),
  the "x only" rows read ``x`` alone, as the reference computes it alone;
- the PF with smoothing on: a ``FixedLag(10)`` or a ``History`` (FFBS's storage) attached,
  which switches the genealogy on; the callback's own time is its column, apart from the
  filter's;
- a plain vectorised numpy bootstrap loop written here as the reference (same callables,
  systematic resampling by ``searchsorted`` every step), timed the same way;
- filterpy's KalmanFilter in µs per step.

Run: ``python bench/estimation.py [--steps 200] [--repeats 5]``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import _isolate  # noqa: E402, F401  (this file shares its name with the package it measures)

import numpy as np  # noqa: E402

from estimation import ParticleFilter  # noqa: E402
from estimation.cart import CartProblem  # noqa: E402
from estimation.filters import kalman  # noqa: E402
from estimation.smoothing import FixedLag, History  # noqa: E402

perf = time.perf_counter_ns


class Timed:
    """Wraps a callable and adds up the ns spent in it."""

    def __init__(self, fn):
        self.fn, self.ns = fn, 0

    def __call__(self, *args):
        t0 = perf()
        out = self.fn(*args)
        self.ns += perf() - t0
        return out


def callables(problem: CartProblem):
    lin, sensor, sw = problem.assumed, problem.sensor, problem.scenario.disturbance_std
    F_T, G = lin.F.T.copy(), lin.G.copy()

    def transition(p, u, rng):
        force = u + sw * rng.standard_normal(p.shape[0])
        out = p @ F_T
        out += force[:, None] * G
        return out

    def loglik(p, z):
        return sensor.logpdf(z, p)

    return transition, loglik


def ours(problem, run, n: int, ess_threshold: float, seed: int, *, read: str = "xP", smoother=None) -> dict:
    """``read``: the estimates read after each update (``xP`` or ``x``); ``smoother``: a step
    callback ``(k, pf)`` run after the update and timed apart."""
    transition, loglik = callables(problem)
    tr, ll = Timed(transition), Timed(loglik)
    cb = Timed(smoother) if smoother is not None else None
    rng = np.random.default_rng(seed)
    pf = ParticleFilter(rng.multivariate_normal(run.x0_mean, run.P0, size=n), tr, ll,
                        ess_threshold=ess_threshold, seed=rng)
    both = read == "xP"
    t0 = perf()
    for k in range(len(run.truth)):
        pf.predict(run.controls[k])
        pf.update(run.measurements[k])
        pf.x  # noqa: B018  (the estimate a user reads)
        if both:
            pf.P  # noqa: B018
        if cb is not None:
            cb(k, pf)
    total = perf() - t0
    steps = len(run.truth)
    side = cb.ns if cb is not None else 0
    return {"total": (total - side) / steps / n, "transition": tr.ns / steps / n, "loglik": ll.ns / steps / n,
            "smoother": side / steps / n, "own": (total - side - tr.ns - ll.ns) / steps / n,
            "resamples": pf.n_resamples}


def reference(problem, run, n: int, seed: int) -> dict:
    """The textbook vectorised bootstrap filter: predict, weight, estimate, resample every step."""
    transition, loglik = callables(problem)
    tr, ll = Timed(transition), Timed(loglik)
    rng = np.random.default_rng(seed)
    p = rng.multivariate_normal(run.x0_mean, run.P0, size=n)
    offsets = np.arange(n)
    t0 = perf()
    for k in range(len(run.truth)):
        p = tr(p, run.controls[k], rng)
        logw = ll(p, run.measurements[k])
        w = np.exp(logw - logw.max())
        w /= w.sum()
        x = w @ p  # noqa: F841  (the estimate a user would read)
        c = np.cumsum(w)
        c[-1] = 1.0
        p = p[np.searchsorted(c, (rng.random() + offsets) / n)]
    total = perf() - t0
    steps = len(run.truth)
    return {"total": total / steps / n, "transition": tr.ns / steps / n, "loglik": ll.ns / steps / n,
            "smoother": 0.0, "own": (total - tr.ns - ll.ns) / steps / n}


def kf_us(problem, run, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        f = kalman(problem.assumed, problem.sensor, problem.Q, run.x0_mean, run.P0)
        t0 = perf()
        for k in range(len(run.truth)):
            f.kf.predict(u=np.array([run.controls[k]]))
            f.kf.update(run.measurements[k])
        best = min(best, (perf() - t0) / len(run.truth) / 1e3)
    return best


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    import dataclasses

    from estimation.cart import SCENARIOS
    problem = CartProblem(dataclasses.replace(SCENARIOS["gaussian"], steps=args.steps))
    run = problem.simulate([0])[0]
    print("ns per particle per step (median of repeats; the rows alternate within each repeat). "
          "total: the filter, without the smoother's callback, which has its own column.")
    print("| N | filter | total | transition | log-lik | smoother | filter's own work | resamples |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|")
    plain, x_only, every, lag, hist, ref = ("ours (ESS < N/2)", "ours (ESS < N/2), x only", "ours (every step)",
                                            "ours + FixedLag(10)", "ours + History", "reference (every step)")
    runs = {
        plain: lambda n, r: ours(problem, run, n, 0.5, r),
        x_only: lambda n, r: ours(problem, run, n, 0.5, r, read="x"),
        every: lambda n, r: ours(problem, run, n, 1.0, r),
        lag: lambda n, r: ours(problem, run, n, 0.5, r, smoother=FixedLag(10)),
        hist: lambda n, r: ours(problem, run, n, 0.5, r, smoother=History()),
        ref: lambda n, r: reference(problem, run, n, r),
    }
    meds = {}
    for n in (1_000, 10_000, 100_000):
        res = {name: [] for name in runs}
        for r in range(args.repeats):
            for name, fn in runs.items():
                res[name].append(fn(n, r))
        med = meds[n] = {k: {f: float(np.median([d[f] for d in v])) for f in v[0]} for k, v in res.items()}
        for name, m in med.items():
            print(f"| {n:,} | {name} | {m['total']:.1f} | {m['transition']:.1f} | {m['loglik']:.1f} | "
                  f"{m['smoother']:.1f} | {m['own']:.1f} | {int(m.get('resamples', args.steps))} |")
    print()
    for n, med in meds.items():
        r = med[ref]["total"]
        print(f"N={n:,}: whole filter / reference = {med[x_only]['total'] / r:.2f} (x only, as the reference), "
              f"{med[plain]['total'] / r:.2f} (x and P), {med[every]['total'] / r:.2f} (every step, x and P); "
              f"filter's own work {med[plain]['own']:.1f} (x and P) / {med[x_only]['own']:.1f} (x only) / "
              f"{med[every]['own']:.1f} (every step) ns per particle per step")
    m = meds[100_000]
    r = m[ref]["total"]
    calls = m[x_only]["transition"] + m[x_only]["loglik"]
    print(f"N=100,000, smoothing on (ancestry tracked): filter's own work {m[lag]['own']:.1f} with FixedLag(10) "
          f"(+{m[lag]['smoother']:.1f} in the callback), {m[hist]['own']:.1f} with History "
          f"(+{m[hist]['smoother']:.1f}), against {m[plain]['own']:.1f} plain")
    print(f"N=100,000: the callables alone take {calls:.1f} ns, {calls / r:.2f}x the reference's total: the "
          f"floor of the whole-filter ratio")
    print("targets at N=100,000: own work <= 11 ns, whole filter / reference <= 0.7")
    print(f"filterpy KalmanFilter: {kf_us(problem, run, args.repeats):.1f} µs per step (predict + update)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
