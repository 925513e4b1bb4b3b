"""``testbed estimate``: the particle filter against filterpy's Kalman filters on the cart.

Every (scenario, filter, particle count) runs on the same seeded runs; the table gives
RMSE, NEES, NIS, time per step and log-likelihood, and the recording holds every recorded
seed's truth, readings and estimates.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from estimation.cart import SCENARIOS
from estimation.compare import FILTERS, CompareResult, applicable, compare, markdown_table
from estimation.record import log_comparison
from estimation.resampling import SCHEMES
from sim.recording import Recorder, claim_path

from .blueprints import blueprint
from .config import ConfigError, option, to_dict
from .reports import log_report


@dataclass
class EstimateConfig:
    """Every knob of an estimator comparison; the only place their defaults live."""

    scenarios: list = option(["gaussian", "outliers", "range", "mismatch"], "cart scenarios, comma-separated",
                             item=str, choices=tuple(SCENARIOS))
    filters: list = option(list(FILTERS), "filters, comma-separated", item=str, choices=FILTERS)
    particles: list = option([1000], "particle counts for pf and apf, comma-separated", item=int, low=10)
    seeds: int = option(10, "seeded runs per scenario", low=1)
    steps: int = option(None, "steps per run (each scenario's own when none: 200)", kind=int, optional=True, low=2)
    resample: str = option("systematic", "particle filter resampling scheme", choices=tuple(SCHEMES))
    ess_threshold: float = option(0.5, "resample when ESS < this x N", low=0.0, high=1.0)
    cloud_every: int = option(10, "record the first seed's particle cloud every this many steps (0: never)", low=0)
    record_seeds: int = option(None, "record the first this many seeds of each scenario (none: all)", kind=int,
                               optional=True, low=1)
    smooth: bool = option(False, "also smooth every run given the whole of it (FFBS for pf and apf, RTS for kf) "
                          "and add the smoothed position RMSE")
    format: str = option("csv", "table file format", choices=("csv", "json"))
    seed: int = option(0, "first seed: runs use seed, seed+1, ..., seed+seeds-1", low=0)

    def check(self) -> None:
        for name in self.scenarios:
            if not any(applicable(f, name) for f in self.filters):
                raise ConfigError(f"--filters {','.join(self.filters)}: none applies to scenario {name!r} "
                                  f"(kf needs a linear sensor; {name} has a {SCENARIOS[name].sensor} sensor)")


def run(cfg: EstimateConfig, *, out: Path, stem: str, progress: bool = False,
        metadata: dict | None = None) -> tuple[CompareResult, Path, Path]:
    """Compare the filters; record to ``out/stem.rrd``, the table to ``out/stem.csv`` (or ``.json``)."""
    rrd = claim_path(out, stem, ".rrd", also=("." + cfg.format,))
    meta = {"kind": "estimate", "seed": cfg.seed, "config": to_dict(cfg), **(metadata or {})}
    with Recorder(rrd, metadata=meta, blueprint=blueprint("estimate")) as recorder:
        result = compare(cfg.scenarios, cfg.filters, particles=cfg.particles,
                         seeds=range(cfg.seed, cfg.seed + cfg.seeds), steps=cfg.steps, keep_clouds=cfg.cloud_every,
                         progress=progress, resample=cfg.resample, ess_threshold=cfg.ess_threshold,
                         smoothing=cfg.smooth)
        recorded = log_comparison(recorder, result, record_seeds=cfg.record_seeds)
        recorder.progress["recorded_seeds"] = recorded
        log_report(recorder, markdown_table(result.rows))
    table = result.write(rrd.with_suffix("." + cfg.format))
    return result, rrd, table
