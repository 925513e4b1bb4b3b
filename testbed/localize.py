"""``testbed localize``: Monte Carlo localisation of the maze robot against the HMM and a UKF.

Every method runs on the same seeded random walks of ``Maze-v0`` with noisy rangefinders
(:mod:`estimation.maze.compare`): MCL (global with ``--global``, else tracking from the known
start; a fixed ``--particles N`` or ``kld``; augmented-MCL recovery), the grid HMM on the walls
read from the same ranges, and filterpy's UKF (tracking only). With ``--kidnap STEP`` the robot
is carried off at that step; ``--recovery both`` runs MCL with and without recovery. The table goes to the terminal
and to ``--out`` as CSV and JSON; the recording shows the clouds, estimates, rays and beliefs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from estimation.maze import METHODS, SENSOR_MODELS

from .config import ConfigError, option, to_dict
from .interrupt import Interrupted, deferred
from .record_video import check_video_size, log_run_video, parse_size

if TYPE_CHECKING:
    from estimation.maze.compare import MazeSetup

WALKS = ("random", "active")
#: An HMM over K cells keeps K x K transition matrices, one per action: 5 K^2 doubles.
MAX_CELLS = 4000
#: the most particles MCL may use (a million poses and their 8 beams: about 200 MB at a time)
MAX_PARTICLES = 1_000_000

#: what ``run`` imports when it runs (this module imports only what its options name, so that
#: ``--help`` comes back at once): a sweep's pool preloads them, so its workers start with them
RUNS_WITH = (
    "estimation.cart.compare", "estimation.maze.active", "estimation.maze.compare", "estimation.maze.mcl",
    "estimation.maze.problem",
    "estimation.record", "learning.pomdp", "numpy", "sim.layouts", "sim.maze_model", "sim.recording",
    "testbed.blueprints", "testbed.reports", "testbed.sweep.metrics",
)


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
    compass_sd: float = option(0.15, "MCL's compass: the spread (rad) it reads the heading Maze-v0 reports with, "
                               "the heading the grid HMM reads its wall symbols by; wider than the truth's (exact), "
                               "as it also absorbs the motion's errors (0: MCL without a compass)", low=0.0,
                               high=1.0)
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
    walk: list = option(["random"], "how the robot moves: random (among the moves its rangefinders see open), "
                        "active (moves chosen on the grid HMM's belief: towards where look-alike places differ, "
                        "the dual policy's information step, and once localised the move least likely to let a slip "
                        "fool MCL), or both: random,active", item=str,
                        choices=WALKS)
    active_confidence: float = option(0.9, "active walk: above this probability of its likeliest cell the robot "
                                      "counts as localised and takes the move least likely to let a slip fool MCL "
                                      "(1: never)", low=0.5, high=1.0)
    record_video: bool = option(False, "also log the top camera into the recording as a video the viewer plays "
                                "(each recorded seed, with the MCL cloud and the estimates)")
    video_size: str = option("240x240", "--record-video's frame size, WIDTHxHEIGHT")

    def check(self) -> None:
        from sim.layouts import load_layout
        check_video_size(self.video_size)
        try:
            lay = load_layout(self.layout)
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
        from estimation.maze.compare import MazeSetup
        o = self.range_outliers
        return MazeSetup(self.layout, slip=self.slip,
                         noise=dict(sigma_hit=self.range_sigma, p_short=o, p_max=o, p_rand=o),
                         model_noise=dict(sigma_hit=self.sigma_hit, p_short=0.05, p_max=0.02, p_rand=0.05))


def active_chooser(setup: MazeSetup, cfg: LocalizeConfig):
    """A ``chooser(seed)`` for :func:`estimation.maze.compare.compare`: each walk's robot keeps
    the grid HMM's belief over cells (the maze POMDP's filter on the wall symbols it reads) and
    moves by it, among the moves its rangefinders see open, ties drawn at random (seeded):

    - lost among look-alikes (the two likeliest cells read alike and no single move tells them
      apart): the first move of the shortest sequence that does (:func:`learning.pomdp.telling_path`);
    - lost otherwise: the move whose next belief has the least expected entropy, the dual
      policy's information step;
    - localised (the likeliest cell holds more than ``cfg.active_confidence``): the move least
      likely to let a slip fool MCL (:class:`estimation.maze.active.SlipRisk`, from that cell's
      centre at the compass heading the wall symbols are read with)."""
    import numpy as np

    from estimation.maze.active import SlipRisk
    from estimation.maze.problem import open_moves
    from learning.pomdp import expected_entropy, hypotheses, maze_pomdp, telling_path
    from sim.maze_model import read_symbol

    lay = setup.lay
    model = maze_pomdp(lay, slip=cfg.slip, flip=cfg.flip, goal_terminal=False,
                       start=np.full(lay.n_free, 1.0 / lay.n_free))
    symbol = model.O[0].argmax(axis=1)  # each cell's wall symbol
    risk = SlipRisk(setup, compass_sd=cfg.compass_sd or None)

    def factory(seed: int):
        rng = np.random.default_rng([seed, 0xAC71])
        state: dict = {"b": None, "a": None, "t": -1}

        def least(moves: list[int], cost) -> int:
            cost = np.asarray(cost, dtype=np.float64)
            best = [m for m, v in zip(moves, cost) if v <= cost.min() + 1e-12]
            return int(best[int(rng.integers(len(best)))])

        def choose(t: int, obs, info) -> int:
            z = read_symbol(obs, lay.cell_size)
            if state["b"] is None:  # the start: the prior, then the first reading
                b = model.start if cfg.global_localization else np.eye(lay.n_free)[lay.cell_index(info["cell"])]
                post = b * model.O[0, :, z]
                b = post / post.sum() if post.sum() > 0 else b
            else:
                b = state["b"] if t == state["t"] + 1 else state["b"] @ model.T[0]  # a kidnap's "stay" between
                b, _ = model.update(b, state["a"], z)
            moves = open_moves(obs, lay.cell_size) or [1, 2, 3, 4]
            alike = hypotheses(b, mass=0.999)
            alike = alike[symbol[alike] == symbol[alike[0]]][:2]
            path = telling_path(model, alike, (1, 2, 3, 4)) if len(alike) > 1 else None
            if path is not None and len(path) > 1:
                a = int(path[0])
            elif b.max() > cfg.active_confidence:
                x, y = lay.cell_to_world(lay.free_cells[int(b.argmax())])
                a = least(moves, [risk(np.array([x, y, float(obs[4])]), m, rng) for m in moves])
            else:
                a = least(moves, expected_entropy(model, b)[moves])
            state.update(b=b, a=a, t=t)
            return a
        return choose
    return factory


def label(rows: list[dict], walk: str, several: bool) -> list[dict]:
    """Rows of one kind of walk: with several kinds, each method is named with its walk."""
    return [{**r, "method": f"{r['method']}-{walk}", "walk": walk} if several else r for r in rows]


def run(cfg: LocalizeConfig, *, out: Path, stem: str, progress: bool = False, metadata: dict | None = None):
    """Compare the methods; record to ``out/stem.rrd``, the table to ``stem.csv`` and ``stem.json``.
    With several ``walk`` kinds every method runs on each kind's walks (from the same seeds), the
    rows named ``METHOD-KIND``; the first kind's walks are the ones pictured in the recording.
    Returns ``(results by walk kind, rows, recording)``.

    Each walk is recorded as soon as every method has finished it. Ctrl-C or SIGTERM keeps the
    finished walks, writes the table over them, and raises :class:`~testbed.interrupt.Interrupted`."""
    from estimation.cart.compare import write_rows
    from estimation.maze.compare import DETERMINISTIC, compare, markdown_table
    from estimation.maze.mcl import KLD, Recovery
    from estimation.record import log_localization_summary, log_map, log_walk
    from sim.recording import Recorder, claim_path

    from .blueprints import of_config
    from .reports import log_report
    rrd = claim_path(out, stem, ".rrd", also=(".csv", ".json"))
    meta = {"kind": "localize", "seed": cfg.seed, "config": to_dict(cfg), **(metadata or {})}
    setup = cfg.setup()
    kld = None if cfg.particles != "kld" else KLD(epsilon=cfg.kld_epsilon, quantile=cfg.kld_quantile,
                                                  min_particles=cfg.min_particles,
                                                  max_particles=cfg.max_particles)
    recovery = Recovery(cfg.alpha_slow, cfg.alpha_fast) if cfg.recovery != "off" else None
    seeds = list(range(cfg.seed, cfg.seed + cfg.seeds))
    recorded = set(seeds[:cfg.record_seeds])
    kinds, several = list(cfg.walk), len(cfg.walk) > 1
    clouds: dict = {}
    finished: dict = {}  # walk kind -> the result over its walks done so far

    def keep(method, seed, t, mcl):
        if method == "mcl" and seed in recorded:
            clouds.setdefault(seed, []).append((mcl.pf.particles.copy(), mcl.pf.weights.copy()))

    def walk_done(kind):
        def done(i, so_far):
            with deferred():
                if kind == kinds[0] and so_far.seeds[i] in recorded:
                    log_walk(recorder, so_far, i, setup, clouds.pop(so_far.seeds[i], None))
                finished[kind] = so_far
        return done

    def finish(results):
        rows = [r for kind, res in results.items() for r in label(res.rows(), kind, several)]
        log_localization_summary(recorder, rows, DETERMINISTIC)
        log_report(recorder, markdown_table(rows))
        write_rows(rows, rrd.with_suffix(".csv"))
        write_rows(rows, rrd.with_suffix(".json"))
        return rows

    results = {}
    with Recorder(rrd, metadata=meta, blueprint=of_config("localize", cfg)) as recorder:
        log_map(recorder, setup.lay)
        try:
            for kind in kinds:
                results[kind] = compare(
                    setup, cfg.methods, seeds, steps=cfg.steps, global_=cfg.global_localization, kidnap=cfg.kidnap,
                    particles=None if kld else int(cfg.particles), kld=kld, recovery=recovery,
                    both=cfg.recovery == "both", sensor=cfg.sensor_model, flip=cfg.flip,
                    compass_sd=cfg.compass_sd or None,
                    callback=keep if kind == kinds[0] else None, on_walk=walk_done(kind),
                    chooser=active_chooser(setup, cfg) if kind == "active" else None, progress=progress)
        except KeyboardInterrupt:
            k = sum(len(r.walks) for r in finished.values())
            total = cfg.seeds * len(kinds)
            done_first = len(finished[kinds[0]].walks) if kinds[0] in finished else 0
            recorder.progress.update(seeds_done=k, seeds=total,
                                     recorded_seeds=[s for s in seeds[:done_first] if s in recorded])
            if not k:
                raise Interrupted(f"before the first of {total} walks was done; the recording "
                                  f"{rrd} holds its setup only") from None
            rows = finish(finished)
            raise Interrupted(f"after {k} of {total} seeds; kept the recording {rrd} and the "
                              f"table over the finished seeds, {rrd.with_suffix('.csv')}",
                              report=describe(cfg) + f" (interrupted: {k} of {total} seeds)\n\n"
                              + markdown_table(rows)) from None
        rows = finish(results)
        recorder.progress["recorded_seeds"] = seeds[:cfg.record_seeds]
        if cfg.record_video:
            log_run_video(recorder, parse_size(cfg.video_size))
    return results, rows, rrd


def calibration(results: dict) -> str:
    """The reliability table of MCL's and the HMM's reported probability of their cell, per walk kind."""
    from estimation.maze.compare import reliability_table
    parts = []
    for kind, res in results.items():
        table = reliability_table(res)
        if table:
            parts.append((f"{kind} walk:\n" if len(results) > 1 else "") + table)
    return "\n\n".join(parts)


def describe(cfg: LocalizeConfig) -> str:
    mode = "global localisation" if cfg.global_localization else "pose tracking from the known start"
    kid = f", kidnapped at step {cfg.kidnap}" if cfg.kidnap is not None else ""
    parts = "KLD-sampling" if cfg.particles == "kld" else f"{int(cfg.particles):,} particles"
    parts += {"off": "", "on": ", recovery", "both": ", with and without recovery"}[cfg.recovery]
    walk = " and ".join(cfg.walk) + " walk" + ("s" if len(cfg.walk) > 1 else "")
    return (f"Maze localisation on {cfg.layout}: {mode}{kid}; {cfg.seeds} seeds of {cfg.steps} moves ({walk}), slip "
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


# -- sweep metrics -----------------------------------------------------------------------------
#: a localize sweep's metrics in table order: groups are ranked by the first, ties broken by the next
#: (True: larger is better, False: smaller, None: not ranked)
SWEEP_COLUMNS = (("success", True), ("rmse", False), ("converge", False), ("heading_deg", False))


def sweep_metrics(cfg: LocalizeConfig, out: Path, probe_every: int) -> tuple[dict, None]:
    """One sweep cell: each method's success rate, RMSE, median convergence and heading error,
    labelled by method where the cell runs more than one; no curve."""
    from .sweep.metrics import flat_metrics
    _, rows, _ = run(cfg, out=out, stem="cell")
    rows = [r for r in rows if not r.get("note")]
    return flat_metrics(rows, ["method"] if len(rows) > 1 else [],
                        {"success": "success", "rmse": "rmse", "converge": "converge_median",
                         "heading_deg": "heading_deg"}), None
