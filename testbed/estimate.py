"""``testbed estimate``: the particle filter against filterpy's Kalman filters on the cart.

Every (scenario, filter, particle count) runs on the same seeded runs; the table gives
RMSE, NEES, NIS, time per step and log-likelihood, and the recording holds every recorded
seed's truth, readings and estimates.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from estimation.cart import SCENARIOS
from estimation.cart.scenarios import FILTERS, applicable
from estimation.resampling import SCHEMES

from .config import ConfigError, option, to_dict
from .interrupt import Interrupted, deferred

if TYPE_CHECKING:
    from estimation.cart.compare import CompareResult

#: what ``run`` imports when it runs (this module imports only what its options name, so that
#: ``--help`` comes back at once): a sweep's pool preloads them, so its workers start with them
RUNS_WITH = (
    "estimation.cart.compare", "estimation.record", "sim.recording", "testbed.blueprints", "testbed.reports",
    "testbed.sweep.metrics",
)


@dataclass
class EstimateConfig:
    """Every knob of an estimator comparison; the only place their defaults live."""

    scenarios: list = option(["gaussian", "outliers", "range", "mismatch"], "cart scenarios, comma-separated",
                             item=str, choices=tuple(SCENARIOS))
    filters: list = option(list(FILTERS), "filters, comma-separated", item=str, choices=FILTERS)
    particles: list = option([1000], "particle counts for pf and apf, comma-separated", item=int, low=10, high=1_000_000)
    seeds: int = option(10, "seeded runs per scenario", low=1, high=100_000)
    steps: int = option(None, "steps per run (each scenario's own when none: 200)", kind=int, optional=True, low=2, high=1_000_000)
    resample: str = option("systematic", "particle filter resampling scheme", choices=tuple(SCHEMES))
    ess_threshold: float = option(0.5, "resample when ESS < this x N (1: every step)", low=0.0, high=1.0,
                                  low_open=True)
    cloud_every: int = option(10, "record the first seed's particle cloud every this many steps (0: never)", low=0, high=1_000_000)
    record_seeds: int = option(None, "record the first this many seeds of each scenario (none: all)", kind=int,
                               optional=True, low=1, high=100_000)
    smooth: bool = option(False, "also smooth every run given the whole of it (FFBS for pf and apf, RTS for kf) "
                          "and add the smoothed position RMSE")
    format: str = option("csv", "table file format", choices=("csv", "json"))
    seed: int = option(0, "first seed: runs use seed, seed+1, ..., seed+seeds-1", low=0, high=2**32 - 1)

    def check(self) -> None:
        for name in self.scenarios:
            if not any(applicable(f, name) for f in self.filters):
                raise ConfigError(f"--filters {','.join(self.filters)}: none applies to scenario {name!r} "
                                  f"(kf needs a linear sensor; {name} has a {SCENARIOS[name].sensor} sensor)")


def run(cfg: EstimateConfig, *, out: Path, stem: str, progress: bool = False,
        metadata: dict | None = None) -> tuple[CompareResult, Path, Path]:
    """Compare the filters; record to ``out/stem.rrd``, the table to ``out/stem.csv`` (or ``.json``).

    Each seed is recorded as soon as every filter has run on it. Ctrl-C or SIGTERM keeps the
    finished seeds, writes the table over them and raises :class:`~testbed.interrupt.Interrupted`."""
    from estimation.cart.compare import compare, markdown_table
    from estimation.record import log_compared_run, log_comparison_rows
    from sim.recording import Recorder, claim_path

    from .blueprints import of_config
    from .reports import log_report
    rrd = claim_path(out, stem, ".rrd", also=("." + cfg.format,))
    meta = {"kind": "estimate", "seed": cfg.seed, "config": to_dict(cfg), **(metadata or {})}
    shown: list[int] = []
    so_far: list[CompareResult] = []

    def run_done(run, traces, result):
        i = len(result.runs[run.scenario.name]) - 1
        with deferred():
            if cfg.record_seeds is None or i < cfg.record_seeds:
                log_compared_run(recorder, run, traces, first=i == 0, world=not shown)
                shown.append(run.seed)
            so_far[:] = [result]

    def finish(result):
        log_comparison_rows(recorder, result.rows)
        recorder.progress["recorded_seeds"] = sorted(set(shown))
        log_report(recorder, markdown_table(result.rows))
        return result.write(rrd.with_suffix("." + cfg.format))

    with Recorder(rrd, metadata=meta, blueprint=of_config("estimate", cfg)) as recorder:
        try:
            result = compare(cfg.scenarios, cfg.filters, particles=cfg.particles,
                             seeds=range(cfg.seed, cfg.seed + cfg.seeds), steps=cfg.steps,
                             keep_clouds=cfg.cloud_every, progress=progress, resample=cfg.resample,
                             ess_threshold=cfg.ess_threshold, smoothing=cfg.smooth, on_run=run_done)
        except KeyboardInterrupt:
            done = so_far[0] if so_far else None
            n = sum(len(r) for r in done.runs.values()) if done else 0
            total = cfg.seeds * len(cfg.scenarios)
            recorder.progress.update(runs_done=n, runs=total)
            if done is None:
                raise Interrupted(f"before the first of {total} runs was done; the recording {rrd} holds its "
                                  "metadata only") from None
            done.rows = done.summary()
            table = finish(done)
            raise Interrupted(f"after {n} of {total} runs (scenario × seed); kept the recording {rrd} and the table "
                              f"over the finished runs, {table}", report=markdown_table(done.rows)) from None
        table = finish(result)
    return result, rrd, table


def prefix_config(cfg: EstimateConfig, rec) -> EstimateConfig:
    """For a recording of part of its run: only the scenarios it reached, and when it stopped in the
    first one, only the seeds it finished there. The rows of a scenario cut short are over fewer
    seeds than the re-run's, so the partial run's table is not compared (:data:`PARTIAL_IGNORE`)."""
    from dataclasses import replace
    done = (rec.status or {}).get("runs_done")
    if done is None:
        return cfg
    reached = -(-int(done) // cfg.seeds)
    return replace(cfg, scenarios=cfg.scenarios[:max(reached, 1)], seeds=min(cfg.seeds, max(int(done), 1)))


#: entities of a partial estimate recording that the shortened re-run cannot reproduce
PARTIAL_IGNORE = ("/estimation/summary",)


# -- sweep metrics -----------------------------------------------------------------------------
#: an estimate sweep's metrics in table order: groups are ranked by the first, ties broken by the next
#: (True: larger is better, False: smaller, None: not ranked)
SWEEP_COLUMNS = (("rmse", False), ("vel_rmse", False), ("nees", None), ("nis", None), ("loglik", True))


def sweep_metrics(cfg: EstimateConfig, out: Path, probe_every: int) -> tuple[dict, None]:
    """One sweep cell: each filter's position and velocity RMSE, NEES, NIS and log-likelihood,
    labelled by scenario, filter and particle count where the cell runs more than one; no curve."""
    from .sweep.metrics import flat_metrics
    result, _, _ = run(cfg, out=out, stem="cell")
    several = {"scenario": len(cfg.scenarios), "filter": len(cfg.filters), "particles": len(cfg.particles)}
    return flat_metrics(result.rows, [k for k, n in several.items() if n > 1],
                        {"rmse": "pos_rmse", "vel_rmse": "vel_rmse", "nees": "nees", "nis": "nis",
                         "loglik": "loglik"}), None
