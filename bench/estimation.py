"""Estimation benchmark: the particle filter's cost per particle per step, on one core.

Prints, in one run, on the 2-D cart model of scenario (a):
- PF time per step at N = 1,000, 10,000 and 100,000 in ns per particle per step, split
  into the two callables (transition, log-likelihood) and the filter's own work
  (weights, ESS, estimates, resampling);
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
from estimation.filters import kalman  # noqa: E402
from estimation.cart import CartProblem  # noqa: E402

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


def ours(problem, run, n: int, ess_threshold: float, seed: int) -> dict:
    transition, loglik = callables(problem)
    tr, ll = Timed(transition), Timed(loglik)
    rng = np.random.default_rng(seed)
    pf = ParticleFilter(rng.multivariate_normal(run.x0_mean, run.P0, size=n), tr, ll,
                        ess_threshold=ess_threshold, seed=rng)
    t0 = perf()
    for k in range(len(run.truth)):
        pf.predict(run.controls[k])
        pf.update(run.measurements[k])
    total = perf() - t0
    steps = len(run.truth)
    return {"total": total / steps / n, "transition": tr.ns / steps / n, "loglik": ll.ns / steps / n,
            "own": (total - tr.ns - ll.ns) / steps / n, "resamples": pf.n_resamples}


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
            "own": (total - tr.ns - ll.ns) / steps / n}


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
    print("ns per particle per step (median of repeats; ours and the reference alternate):")
    print("| N | filter | total | transition | log-lik | filter's own work | resamples |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    ratios = {}
    for n in (1_000, 10_000, 100_000):
        res = {"ours (ESS < N/2)": [], "ours (every step)": [], "reference (every step)": []}
        for r in range(args.repeats):
            res["ours (ESS < N/2)"].append(ours(problem, run, n, 0.5, r))
            res["ours (every step)"].append(ours(problem, run, n, 1.0, r))
            res["reference (every step)"].append(reference(problem, run, n, r))
        med = {k: {f: float(np.median([d[f] for d in v])) for f in v[0]} for k, v in res.items()}
        for name, m in med.items():
            print(f"| {n:,} | {name} | {m['total']:.1f} | {m['transition']:.1f} | {m['loglik']:.1f} | "
                  f"{m['own']:.1f} | {int(m.get('resamples', args.steps))} |")
        ratios[n] = (med["ours (ESS < N/2)"]["total"] / med["reference (every step)"]["total"],
                     med["ours (every step)"]["total"] / med["reference (every step)"]["total"],
                     med["ours (ESS < N/2)"]["own"], med["ours (every step)"]["own"])
    print()
    for n, (a, b, own_a, own_b) in ratios.items():
        print(f"N={n:,}: whole filter / reference = {a:.2f} (ESS < N/2), {b:.2f} (every step); "
              f"filter's own work {own_a:.1f} / {own_b:.1f} ns per particle per step")
    print("targets at N=100,000: own work <= 15 ns, whole filter / reference <= 1.0")
    print(f"filterpy KalmanFilter: {kf_us(problem, run, args.repeats):.1f} µs per step (predict + update)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
