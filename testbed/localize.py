"""``testbed localize``: Monte Carlo localisation of the maze robot against the HMM and a UKF.

Every method runs on the same seeded random walks of ``Maze-v0`` with noisy rangefinders
(:mod:`estimation.maze_compare`): MCL (global with ``--global``, else tracking from the known
start; a fixed ``--particles N`` or ``kld``; augmented-MCL recovery), the grid HMM on the walls
read from the same ranges, and filterpy's UKF (tracking only). With ``--kidnap STEP`` the robot
is carried off at that step; ``--recovery both`` runs MCL with and without recovery. The table goes to the terminal
and to ``--out`` as CSV and JSON; the recording shows the clouds, estimates, rays and beliefs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import sim  # noqa: F401  (registers the environments)
from estimation.maze_compare import (DETERMINISTIC, METHODS, SENSOR_MODELS, MazeSetup, compare_localizers,
                                     markdown_table)
from estimation.compare import write_rows
from estimation.mcl import KLD, Recovery
from estimation.record import log_localization_summary, log_map, log_walk
from sim.recording import Recorder, claim_path

from .blueprints import blueprint
from .config import ConfigError, option, to_dict
from .interrupt import Interrupted, deferred
from .reports import log_report

#: An HMM over K cells keeps K x K transition matrices, one per action: 5 K^2 doubles.
MAX_CELLS = 4000
#: the most particles MCL may use (a million poses and their 8 beams: about 200 MB at a time)
MAX_PARTICLES = 1_000_000


@dataclass
class LocalizeConfig:
    """Every knob of a localisation comparison; the only place their defaults live."""

    layout: str = option("labyrinth", "maze layout: a shipped name, a file, or random:RxC:SEED")
    methods: list = option(list(METHODS), "methods, comma-separated", item=str, choices=METHODS)
    seeds: int = option(5, "seeded walks; every method runs on each", low=1, high=100_000)
    seed: int = option(0, "first seed: walks use seed, seed+1, ..., seed+seeds-1", low=0, high=2**32 - 1)
    steps: int = option(40, "moves of each random walk", low=1, high=100_000)
    global_localization: bool = option(False, "start lost: MCL's particles (and the HMM's belief) over all "
                                       "free space; the UKF cannot, and says so", flag="global")
    kidnap: int = option(None, "carry the robot to a random cell at this step (the filters are not told)",
                         kind=int, optional=True, low=1, high=99_999)
    particles: str = option("kld", "MCL particles: a count in [10, 1000000], or kld for KLD-sampling")
    sensor_model: str = option("beam", "MCL's range model", choices=SENSOR_MODELS)
    slip: float = option(0.2, "probability of veering left or right", low=0.0, high=1.0)
    range_sigma: float = option(0.05, "true range noise: Gaussian hit sigma (m)", low=0.0, high=10.0)
    range_outliers: float = option(0.02, "true range noise: each of short, max-range and random readings, "
                                   "per beam", low=0.0, high=0.3)
    sigma_hit: float = option(0.15, "sensor model's hit sigma (m), wider than the truth's: it also absorbs "
                              "the pose's and the table's errors", low=0.001, high=10.0)
    kld_epsilon: float = option(0.05, "KLD error bound", low=0.0, high=1.0, low_open=True, high_open=True)
    kld_quantile: float = option(0.99, "KLD upper quantile (z is its normal quantile)", low=0.5, high=1.0,
                                 low_open=True, high_open=True)
    min_particles: int = option(2000, "KLD's least particle count", low=1, high=MAX_PARTICLES)
    max_particles: int = option(100_000, "KLD's largest particle count (and a global start's)", low=1,
                                high=MAX_PARTICLES)
    recovery: str = option("off", "augmented MCL's random-pose injection: off (as nav2's default), on, or both "
                           "(two MCL rows, for a kidnap)", choices=("off", "on", "both"))
    alpha_slow: float = option(0.001, "recovery: long-term likelihood average rate (< alpha-fast)", low=0.0,
                               high=1.0, low_open=True, high_open=True)
    alpha_fast: float = option(0.5, "recovery: short-term likelihood average rate (nav2 suggests 0.1 for long "
                               "runs; 40 moves need faster)", low=0.0, high=1.0, low_open=True)
    flip: float = option(0.1, "HMM's sensor model: probability that a wall bit is misread", low=0.0, high=0.5,
                         high_open=True)
    record_seeds: int = option(1, "record the full picture (clouds, rays, beliefs) of the first this many seeds",
                               low=0, high=100_000)

    def check(self) -> None:
        try:
            lay = sim.load_layout(self.layout)
        except ValueError as exc:
            raise ConfigError(f"--layout: {exc}") from None
        if "hmm" in self.methods and lay.n_free > MAX_CELLS:
            raise ConfigError(f"--layout {self.layout}: {lay.n_free} free cells; the grid HMM keeps five "
                              f"{lay.n_free}x{lay.n_free} transition matrices "
                              f"({5 * lay.n_free ** 2 * 8 / 2**30:.1f} GiB), at most {MAX_CELLS} cells here "
                              f"(leave hmm out of --methods for larger mazes)")
        if self.particles != "kld" and not (self.particles.isdigit() and 10 <= int(self.particles) <= MAX_PARTICLES):
            raise ConfigError(f"--particles = {self.particles!r}: must be an integer in [10, {MAX_PARTICLES}], or kld")
        if self.kidnap is not None and self.kidnap >= self.steps:
            raise ConfigError(f"--kidnap = {self.kidnap}: must be a step before the walk's end (< --steps "
                              f"{self.steps})")
        if self.min_particles > self.max_particles:
            raise ConfigError(f"--min-particles = {self.min_particles}: must be <= --max-particles "
                              f"({self.max_particles})")
        if self.alpha_slow >= self.alpha_fast:
            raise ConfigError(f"--alpha-slow = {self.alpha_slow}: must be < --alpha-fast ({self.alpha_fast})")

    def setup(self) -> MazeSetup:
        o = self.range_outliers
        return MazeSetup(self.layout, slip=self.slip,
                         noise=dict(sigma_hit=self.range_sigma, p_short=o, p_max=o, p_rand=o),
                         model_noise=dict(sigma_hit=self.sigma_hit, p_short=0.05, p_max=0.02, p_rand=0.05))


def run(cfg: LocalizeConfig, *, out: Path, stem: str, progress: bool = False, metadata: dict | None = None):
    """Compare the methods; record to ``out/stem.rrd``, the table to ``stem.csv`` and ``stem.json``.

    Each walk is recorded as soon as every method has finished it. Ctrl-C or SIGTERM keeps the
    finished walks, writes the table over them, and raises :class:`~testbed.interrupt.Interrupted`."""
    rrd = claim_path(out, stem, ".rrd", also=(".csv", ".json"))
    meta = {"kind": "localize", "seed": cfg.seed, "config": to_dict(cfg), **(metadata or {})}
    setup = cfg.setup()
    kld = None if cfg.particles != "kld" else KLD(epsilon=cfg.kld_epsilon, quantile=cfg.kld_quantile,
                                                  min_particles=cfg.min_particles,
                                                  max_particles=cfg.max_particles)
    recovery = Recovery(cfg.alpha_slow, cfg.alpha_fast) if cfg.recovery != "off" else None
    seeds = list(range(cfg.seed, cfg.seed + cfg.seeds))
    recorded = set(seeds[:cfg.record_seeds])
    clouds: dict = {}
    finished = []  # the result over the walks done so far

    def keep(method, seed, t, mcl):
        if method == "mcl" and seed in recorded:
            clouds.setdefault(seed, []).append((mcl.pf.particles.copy(), mcl.pf.weights.copy()))

    def walk_done(i, so_far):
        with deferred():
            if so_far.seeds[i] in recorded:
                log_walk(recorder, so_far, i, setup, clouds.pop(so_far.seeds[i], None))
            finished[:] = [so_far]

    def finish(result):
        rows = result.rows()
        log_localization_summary(recorder, rows, DETERMINISTIC)
        log_report(recorder, markdown_table(rows))
        write_rows(rows, rrd.with_suffix(".csv"))
        write_rows(rows, rrd.with_suffix(".json"))
        return rows

    with Recorder(rrd, metadata=meta, blueprint=blueprint("localize", seed=cfg.seed)) as recorder:
        log_map(recorder, setup.lay)
        try:
            result = compare_localizers(setup, cfg.methods, seeds, steps=cfg.steps, global_=cfg.global_localization,
                                        kidnap=cfg.kidnap, particles=None if kld else int(cfg.particles), kld=kld,
                                        recovery=recovery, both=cfg.recovery == "both", sensor=cfg.sensor_model,
                                        flip=cfg.flip, callback=keep, on_walk=walk_done, progress=progress)
        except KeyboardInterrupt:
            done = finished[0] if finished else None
            k = len(done.walks) if done else 0
            recorder.progress.update(seeds_done=k, seeds=cfg.seeds, recorded_seeds=[s for s in seeds[:k] if s in recorded])
            if not k:
                raise Interrupted(f"before the first of {cfg.seeds} walks was done; the recording "
                                  f"{rrd} holds its setup only") from None
            rows = finish(done)
            raise Interrupted(f"after {k} of {cfg.seeds} seeds; kept the recording {rrd} and the "
                              f"table over the finished seeds, {rrd.with_suffix('.csv')}",
                              report=describe(cfg) + f" (interrupted: {k} of {cfg.seeds} seeds)\n\n"
                              + markdown_table(rows)) from None
        rows = finish(result)
        recorder.progress["recorded_seeds"] = seeds[:cfg.record_seeds]
    return result, rows, rrd


def describe(cfg: LocalizeConfig) -> str:
    mode = "global localisation" if cfg.global_localization else "pose tracking from the known start"
    kid = f", kidnapped at step {cfg.kidnap}" if cfg.kidnap is not None else ""
    parts = "KLD-sampling" if cfg.particles == "kld" else f"{int(cfg.particles):,} particles"
    parts += {"off": "", "on": ", recovery", "both": ", with and without recovery"}[cfg.recovery]
    return (f"Maze localisation on {cfg.layout}: {mode}{kid}; {cfg.seeds} walk{'s' if cfg.seeds > 1 else ''} of {cfg.steps} moves, slip "
            f"{cfg.slip}, range noise σ {cfg.range_sigma} m + {cfg.range_outliers:.0%} outliers of each kind; "
            f"MCL: {parts}, {cfg.sensor_model} model")


def prefix_config(cfg: LocalizeConfig, rec) -> LocalizeConfig:
    """For a recording of part of its run: the walks it finished (the status says how many; a killed
    run's are counted from the recorded walks), so that ``--verify`` re-runs only those. The table
    over K walks is the table the interrupted run wrote."""
    from dataclasses import replace
    done = (rec.status or {}).get("seeds_done")
    if done is None:
        done = sum(f"/localize/{s}/truth" in rec.entities for s in range(cfg.seed, cfg.seed + cfg.seeds))
    return replace(cfg, seeds=int(done)) if done else cfg
