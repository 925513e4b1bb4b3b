"""``testbed identify``: the MCMC posterior of the cart's damping and sensor noise.

From one run's readings — a fresh seeded run, or a Gaussian-scenario run of an
``estimate`` recording (``--from``) — Metropolis-Hastings samples (damping, σ) under a
Kalman-filter likelihood; a KF tuned from the posterior mean then filters fresh runs
beside a mistuned one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from estimation.cart import SCENARIOS

from .config import ConfigError, option, to_dict
from .interrupt import Interrupted, deferred

#: what ``run`` imports when it runs (this module imports only what its options name, so that
#: ``--help`` comes back at once): a sweep's pool preloads them, so its workers start with them
RUNS_WITH = (
    "estimation.cart.model", "estimation.cart.sysid", "estimation.record", "sim.recording",
    "testbed.blueprints", "testbed.reports",
)


@dataclass
class IdentifyConfig:
    """Every knob of an identification run; the only place their defaults live."""

    source: str = option(None, "an estimate recording to identify from (its first gaussian-scenario run); "
                               "none: a fresh run", kind=str, optional=True, flag="from")
    steps: int = option(150, "steps of the fresh run", low=10, high=1_000_000)
    samples: int = option(1500, "Metropolis-Hastings samples kept", low=10, high=10_000_000)
    burn_in: int = option(500, "samples discarded while the proposal scale adapts (0: no adaptation)", low=0,
                          high=10_000_000)
    seed: int = option(0, "seed of the fresh run, the chain and the comparison runs", low=0, high=2**32 - 1)


def source_run(cfg: IdentifyConfig):
    """``(problem, run)`` to identify from: read from ``cfg.source`` or simulated fresh."""
    from estimation.cart.model import CartProblem
    from estimation.record import read_cart_run
    from sim.recording import read_recording
    if cfg.source is not None:
        try:
            return read_cart_run(read_recording(cfg.source), "gaussian")
        except ValueError as exc:  # RecordingError included
            raise ConfigError(f"--from: {exc}") from None
    problem = CartProblem(dataclasses.replace(SCENARIOS["gaussian"], steps=cfg.steps))
    return problem, problem.simulate([cfg.seed])[0]


def run(cfg: IdentifyConfig, *, out: Path, stem: str, progress: bool = False, metadata: dict | None = None):
    """Sample the posterior, then compare the tuned and the mistuned KF; record to ``out/stem.rrd``.

    The chain is recorded in blocks of 100 samples as they are drawn: Ctrl-C or SIGTERM keeps them,
    summarises the posterior over them and raises :class:`~testbed.interrupt.Interrupted`."""
    from estimation.cart.sysid import identify, partial_posterior, tuned_vs_mistuned
    from estimation.record import IDENTIFY, log_cart_run, log_chain, log_posterior
    from sim.recording import Recorder, claim_path

    from .blueprints import blueprint
    from .reports import log_report
    problem, cart_run = source_run(cfg)  # a bad source fails before any file is created
    rrd = claim_path(out, stem, ".rrd")
    meta = {"kind": "identify", "seed": cfg.seed, "config": to_dict(cfg), **(metadata or {})}
    kept: list[tuple[np.ndarray, np.ndarray]] = []

    def chunk(start, damping, sigma):
        with deferred():
            log_chain(recorder, start, damping, sigma)
            kept.append((damping, sigma))

    with Recorder(rrd, metadata=meta, blueprint=blueprint("identify")) as recorder:
        log_cart_run(recorder, IDENTIFY, cart_run)
        post = None
        try:
            post = identify(problem, cart_run, n_samples=cfg.samples, burn_in=cfg.burn_in, seed=cfg.seed,
                            progress=progress, on_chunk=chunk)
            comparison = tuned_vs_mistuned(problem, post, [cfg.seed + 1000 + i for i in range(5)])
        except KeyboardInterrupt:
            k = sum(len(d) for d, _ in kept)
            recorder.progress.update(samples_done=k, samples=cfg.samples)
            if k < 2:
                raise Interrupted(f"during burn-in, before a block of samples was kept (of {cfg.samples}); the "
                                  f"recording {rrd} holds the run identified from") from None
            if post is None:  # else the chain was done, and the comparison of the two KFs was stopped
                post = partial_posterior(problem, np.concatenate([d for d, _ in kept]),
                                         np.concatenate([s for _, s in kept]))
            log_posterior(recorder, post, {})
            log_report(recorder, post.table())
            raise Interrupted(f"after {k} of {cfg.samples} samples; kept the recording {rrd} with the chain so far",
                              report=f"Posterior over the first {k} of {cfg.samples} samples (interrupted)\n\n"
                                     + post.table()) from None
        log_posterior(recorder, post, comparison)
        log_report(recorder, post.table())
    return post, comparison, rrd


def table(comparison: dict) -> str:
    rows = ["| Kalman filter | damping | sigma | position RMSE on 5 fresh runs |", "|---|---:|---:|---:|"]
    for label, r in comparison.items():
        rows.append(f"| {label} | {r['damping']:.4g} | {r['sigma']:.4g} | {r['pos_rmse']:.4f} |")
    return "\n".join(rows)


def prefix_config(cfg: IdentifyConfig, rec) -> IdentifyConfig:
    """For a recording of part of its run: the chain only as long as the part recorded (its first
    samples are the same whatever the length; the posterior is then over the same samples)."""
    done = (rec.status or {}).get("samples_done")
    if done is None:
        done = len(rec.series("mcmc/damping")[0]) if "/mcmc/damping" in rec.entities else 0
    return dataclasses.replace(cfg, samples=max(int(done), 10)) if done else cfg


# -- sweep metrics -----------------------------------------------------------------------------
#: an identify sweep's metrics in table order: groups are ranked by the first, ties broken by the next
#: (True: larger is better, False: smaller, None: not ranked)
SWEEP_COLUMNS = (("damping_error", False), ("damping", None), ("sigma", None), ("tuned_rmse", False))


def sweep_metrics(cfg: IdentifyConfig, out: Path, probe_every: int) -> tuple[dict, None]:
    """One sweep cell: the posterior mean damping, its error and the noise sigma, and the RMSE of a
    filter tuned to the posterior; no curve."""
    post, comparison, _ = run(cfg, out=out, stem="cell")
    s = post.summary()
    return {"damping": s["damping"]["mean"], "damping_error": abs(s["damping"]["mean"] - s["damping"]["true"]),
            "sigma": s["sigma"]["mean"], "tuned_rmse": comparison["posterior"]["pos_rmse"]}, None
