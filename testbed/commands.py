"""The subcommands of ``testbed``: one ``setup(parser)`` and one ``run(args)`` each.

Experiment subcommands take their options from the experiment's config dataclass
(:mod:`testbed.config`); worlds, demo, pomdp and sweep are defined here, the commands that read
recordings in :mod:`testbed.recordings` (replay, plot, diff, video) and :mod:`testbed.viewer` (view).
Nothing heavy is imported here: each setup and run imports what its command needs when it
runs, so that ``testbed --help`` and usage errors answer at once.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

from .config import add_options, from_sources, load_toml
from .errors import CliError
from .recordings import (
    _run_diff,
    _run_plot,
    _run_replay,
    _run_video,
    _setup_diff,
    _setup_plot,
    _setup_replay,
    _setup_video,
)
from .viewer import _run_view, _setup_view


def stamp() -> str:
    return time.strftime("%Y%m%d-%H%M%S")


def progress_on(args) -> bool:
    """Bars only for a person watching: not with --quiet, not when stderr is a file or a pipe."""
    return not args.quiet and sys.stderr.isatty()


def note(args, text: str) -> None:
    if not args.quiet:
        print(text, file=sys.stderr)


def _config(args, cls):
    """The experiment's config: defaults < ``--config`` file < options typed."""
    data = load_toml(args.config) if args.config is not None else None
    return from_sources(cls, args, data, args.config)


def _add_run_options(p: argparse.ArgumentParser, cls) -> None:
    """The options of an experiment's config, and ``--config``."""
    add_options(p, cls)
    p.add_argument("--config", type=Path, help="TOML file of options; options typed here win")


def _run_options(module: str, cls_name: str):
    """A setup that adds the options of ``module.cls_name`` (imported only when it is set up)."""
    def setup(p: argparse.ArgumentParser) -> None:
        _add_run_options(p, getattr(importlib.import_module(module, __package__), cls_name))
    return setup


def open_hint(paths: list[Path]) -> str:
    return (f"inspect: testbed replay {paths[0]}   plot: testbed plot {paths[0]}   "
            f"open: rerun {' '.join(str(p) for p in paths)}")


# -- worlds ------------------------------------------------------------------------------------
def _setup_worlds(p: argparse.ArgumentParser) -> None:
    """No options."""


def _run_worlds(args) -> int:
    import gymnasium as gym

    import sim
    from sim.layouts import shipped_layouts
    print("Layouts (testbed/Maze-v0 layout=...):")
    for name in shipped_layouts():
        lay = sim.load_layout(name)
        print(f"  {name:12s} {lay.rows}x{lay.cols} cells, {lay.n_free} free")
    print("  random:RxC:SEED   a seeded perfect maze of R x C rooms")
    print("Environments:")
    for env_id in sim.ENVIRONMENTS:
        spec = gym.spec(env_id)
        print(f"  {env_id:26s} max_episode_steps={spec.max_episode_steps}")
    return 0


# -- demo --------------------------------------------------------------------------------------
def _setup_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="master seed (default: 0)")


def _run_demo(args) -> int:
    """Q-learning and SARSA on old_town, then PF against KF and UKF on the cart scenarios, all recorded."""
    from estimation.cart.compare import markdown_table

    from . import estimate, learn
    when = stamp()
    lcfg = learn.LearnConfig(algorithm=["q-learning", "sarsa"], seed=args.seed)
    note(args, f"[demo] q-learning and sarsa on Maze-v0 old_town, {lcfg.episodes} episodes each, every step recorded")
    runs = learn.run(lcfg, out=args.out, stem=f"demo-{when}-learn", progress=progress_on(args),
                     metadata={"demo": True})
    ecfg = estimate.EstimateConfig(filters=["kf", "ukf", "pf"], seeds=10, seed=args.seed)
    note(args, f"[demo] PF vs KF and UKF on the cart: {', '.join(ecfg.scenarios)} x {ecfg.seeds} seeds")
    result, rrd, table = estimate.run(ecfg, out=args.out, stem=f"demo-{when}-estimate", progress=progress_on(args),
                                      metadata={"demo": True})
    print("## Learning: the lost traveller's old town (Maze-v0, cell discretiser)\n")
    print(learn.table(runs))
    print("\n## Estimation: the cart on its rail (truth from MuJoCo)\n")
    print(markdown_table(result.rows))
    print(f"\ntable: {table}")
    paths = [r.recording for r in runs] + [rrd]
    print("recordings:\n" + "\n".join(f"  {p}" for p in paths))
    print(open_hint(paths))
    return 0


# -- learn -------------------------------------------------------------------------------------
def _setup_learn(p: argparse.ArgumentParser) -> None:
    from . import learn
    _add_run_options(p, learn.LearnConfig)
    p.add_argument("--kw", action="append", metavar="KEY=VALUE",
                   help="an env keyword argument, a TOML literal (repeatable): --kw layout=grid3x3 --kw slip=0.2 "
                        "--kw is_slippery=false; on top of a config file's [env_kwargs]")


def learn_config(args):
    from . import learn
    cfg = _config(args, learn.LearnConfig)
    if args.kw:
        cfg.env_kwargs = {**cfg.env_kwargs, **learn.parse_kw(args.kw)}
        cfg.check()
    return cfg


def _run_learn(args) -> int:
    from . import learn
    cfg = learn_config(args)
    learn.check_world(cfg)  # a world that cannot be made is refused before anything is said or written
    note(args, f"training {', '.join(cfg.algorithm)} on {cfg.env} {cfg.env_kwargs or ''} for {cfg.episodes} episodes")
    runs = learn.run(cfg, out=args.out, stem=f"learn-{stamp()}", progress=progress_on(args))
    print(learn.table(runs))
    for r in runs:
        print(f"recording {r.recording}   agent {r.saved}")
    print(open_hint([r.recording for r in runs]))
    return 0


# -- estimate ----------------------------------------------------------------------------------
def _run_estimate(args) -> int:
    from . import estimate
    cfg = _config(args, estimate.EstimateConfig)  # a usage error before the estimators load
    from estimation.cart.compare import markdown_table
    result, rrd, table = estimate.run(cfg, out=args.out, stem=f"estimate-{stamp()}", progress=progress_on(args))
    print(markdown_table(result.rows))
    print(f"table {table}   recording {rrd}")
    print(open_hint([rrd]))
    return 0


# -- localize ----------------------------------------------------------------------------------
def _run_localize(args) -> int:
    from . import localize
    cfg = _config(args, localize.LocalizeConfig)  # a usage error before the localisers load
    from estimation.maze.compare import markdown_table as markdown_table_localize
    results, rows, rrd = localize.run(cfg, out=args.out, stem=f"localize-{stamp()}", progress=progress_on(args))
    print(localize.describe(cfg) + "\n")
    print(markdown_table_localize(rows))
    calibration = localize.calibration(results)
    if calibration:
        print("\nCalibration: the probability each method gives its cell, against how often that cell is right\n")
        print(calibration)
    print(f"\ntable {rrd.with_suffix('.csv')} and {rrd.with_suffix('.json').name}\nrecording {rrd}")
    print(open_hint([rrd]))
    return 0


# -- control -----------------------------------------------------------------------------------
def _run_control(args) -> int:
    from . import control
    cfg = _config(args, control.ControlConfig)
    _, rows, rrd = control.run(cfg, out=args.out, stem=f"control-{stamp()}", progress=progress_on(args))
    print(f"The cart tracking a {cfg.target} target in closed loop, {cfg.controller} controller (Q = diag({cfg.q_pos}, "
          f"{cfg.q_vel}), R = {cfg.r}), {cfg.seeds} seeds of {cfg.steps} steps\n")
    print(control.markdown_table(rows))
    print(f"\ntable {rrd.with_suffix('.csv')} and {rrd.with_suffix('.json').name}\nrecording {rrd}")
    print(open_hint([rrd]))
    return 0


# -- navigate ----------------------------------------------------------------------------------
def _run_navigate(args) -> int:
    from . import navigate
    cfg = _config(args, navigate.NavigateConfig)
    if cfg.export_pomdp is not None:
        return _export_pomdp(cfg)
    result, rows, rrd = navigate.run(cfg, out=args.out, stem=f"navigate-{stamp()}", progress=progress_on(args))
    start = "a uniform belief (lost)" if cfg.global_localization else "the known start cell"
    print(f"Navigation on {cfg.layout}: {cfg.seeds} starts, {cfg.belief} belief from {start}, slip {cfg.slip}, "
          f"at most {cfg.max_steps} moves, discount {cfg.gamma}\n")
    print(navigate.markdown_table(rows))
    if "pbvi" in result.build_seconds:
        print(f"\npbvi: {cfg.pbvi_beliefs} belief points a round"
              f"{' (a point mass on each cell among them)' if cfg.pbvi_corners else ''}, {cfg.pbvi_rounds} round(s), "
              f"solved in {result.build_seconds['pbvi']:.1f} s")
    print(f"\ntable {rrd.with_suffix('.csv')} and {rrd.with_suffix('.json').name}\nrecording {rrd}")
    print(open_hint([rrd]))
    return 0


def _export_pomdp(cfg) -> int:
    from learning.pomdp_file import write_pomdp

    from . import navigate
    world = navigate.World(cfg)
    path = Path(cfg.export_pomdp)
    if path.is_dir() or not path.parent.is_dir():
        raise CliError(f"--export-pomdp {path}: " + ("a folder" if path.is_dir() else f"{path.parent} is not a folder")
                       + "; give a .pomdp file in an existing folder", 2)
    m = world.model
    write_pomdp(m, path, comment=f"testbed navigate --layout {cfg.layout} --slip {cfg.slip} --flip {cfg.flip}: "
                                 "states are free cells r<row>c<col>, observations the wall bits N E S W; the "
                                 "goal is absorbing (zero reward once there)")
    print(f"wrote {path}: {m.n_states} states, {m.n_actions} actions, {m.n_observations} observations, "
          f"discount {m.gamma}")
    return 0


# -- pomdp -------------------------------------------------------------------------------------
def _setup_pomdp(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, help="a POMDP in Cassandra's .POMDP format (pomdp-solve, SARSOP)")
    p.add_argument("--solver", choices=("qmdp", "pbvi"), default="pbvi", help="qmdp: the MDP's Q on the belief (an "
                   "upper bound); pbvi: point-based value iteration (Perseus) (default: pbvi)")
    p.add_argument("--simulate", type=int, default=1000, metavar="N",
                   help="episodes simulated with the solution's policy on the filtered belief (default: 1000)")
    p.add_argument("--horizon", type=int, default=None, help="steps per simulated episode (default: until the "
                   "discount has fallen below 0.001)")
    p.add_argument("--beliefs", type=int, default=500, help="pbvi: belief points (default: 500)")
    p.add_argument("--corners", action="store_true", help="pbvi: the belief points include the point mass of "
                   "every non-terminal state (--beliefs counts them)")
    p.add_argument("--rounds", type=int, default=1, help="pbvi: rounds of belief points; each after the first adds "
                   "--beliefs more, those that the policy so far meets (default: 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the belief points and the simulation (default: 0)")
    p.add_argument("--json", type=Path, default=None, help="also write the result as JSON to this file")


def _run_pomdp(args) -> int:
    import json
    import math

    import numpy as np

    from learning.belief_policies import QMDP, AlphaPolicy
    from learning.pbvi import pbvi
    from learning.pomdp import mdp_q
    from learning.pomdp_file import PomdpFileError, read_pomdp
    for name, v, low in (("--simulate", args.simulate, 1), ("--beliefs", args.beliefs, 1),
                         ("--rounds", args.rounds, 1), ("--seed", args.seed, 0)):
        if v < low:
            raise CliError(f"{name} = {v}: must be >= {low}", 2)
    if args.horizon is not None and args.horizon < 1:
        raise CliError(f"--horizon = {args.horizon}: must be >= 1", 2)
    if args.json is not None and (args.json.is_dir() or not args.json.parent.is_dir()):
        raise CliError(f"--json {args.json}: give a file in an existing folder", 2)
    try:
        model = read_pomdp(args.file)
    except PomdpFileError as exc:
        raise CliError(str(exc), 2) from None
    t0 = time.perf_counter()
    if args.solver == "qmdp":
        Q = mdp_q(model)
        policy, value = QMDP(Q), float(np.max(model.start @ Q))
        detail = "the MDP's values on the start belief: an upper bound"
    else:
        corners = int((~model.terminal).sum())
        if args.corners and args.beliefs <= corners:
            raise CliError(f"--beliefs = {args.beliefs}: must be > {corners} with --corners (a point mass for each "
                           f"of the {corners} non-terminal states, and at least one reached belief)", 2)
        alphas = pbvi(model, n_beliefs=args.beliefs, corners=args.corners, rounds=args.rounds, seed=args.seed)
        policy, value = AlphaPolicy(alphas, model.n_actions), alphas.value(model.start)
        detail = f"{len(alphas.vectors)} alpha vectors, {alphas.stages} stages" + \
            ("" if alphas.converged else " (stopped before converging)")
    solved = time.perf_counter() - t0
    g = model.gamma
    horizon = args.horizon or (int(math.ceil(math.log(1e-3) / math.log(g))) if 0 < g < 1 else 100)
    returns = model.simulate(policy, episodes=args.simulate, horizon=horizon, seed=args.seed)
    mean = float(returns.mean())
    ci = float(1.96 * returns.std(ddof=1) / math.sqrt(len(returns))) if len(returns) > 1 else math.nan
    print(f"{args.file}: {model.n_states} states, {model.n_actions} actions, {model.n_observations} observations, "
          f"discount {g}")
    print(f"{args.solver}: value at the start belief {value:.4f} ({detail}; solved in {solved:.2f} s)")
    print(f"simulated: mean discounted return {mean:.4f} ± {ci:.4f} (95% CI) over {args.simulate} episodes of "
          f"{horizon} steps")
    if args.json is not None:
        args.json.write_text(json.dumps({"file": str(args.file), "solver": args.solver, "value": value,
                                         "simulated_mean": mean, "simulated_ci95": ci, "episodes": args.simulate,
                                         "horizon": horizon, "seed": args.seed, "seconds": solved}, indent=2))
        print(f"wrote {args.json}")
    return 0


# -- identify ----------------------------------------------------------------------------------
def _run_identify(args) -> int:
    from . import identify
    cfg = _config(args, identify.IdentifyConfig)
    post, comparison, rrd = identify.run(cfg, out=args.out, stem=f"identify-{stamp()}", progress=progress_on(args))
    print("Bayesian identification of the cart (models/cart.xml) from noisy positions\n")
    print(post.table())
    print("\n" + identify.table(comparison))
    print(f"\nrecording {rrd}")
    return 0


# -- sweep -------------------------------------------------------------------------------------
def _setup_sweep(p: argparse.ArgumentParser) -> None:
    from . import sweep
    p.add_argument("spec", type=Path, help="the sweep's TOML spec: experiment, [base], [grid], [random], seeds")
    p.add_argument("--backend", choices=sweep.BACKENDS, default="process",
                   help="where cells run: a process pool (default), one after another, or Ray")
    p.add_argument("--workers", type=int, default=None, help="parallel workers (default: the machine's cores)")
    p.add_argument("--ray-address", default=None, help="join this Ray cluster (auto or HOST:PORT); default: start "
                                                       "a local one with --workers CPUs")
    p.add_argument("--out", type=Path, default=None, help="the sweep's folder (default: recordings/sweep-SPECNAME); "
                                                          "the same folder resumes the sweep")
    p.add_argument("--record", choices=sweep.RECORD, default="none",
                   help="none; summary: one recording of the aggregated curves; all: every cell's recording too")
    p.add_argument("--max-cells", type=int, default=10_000, help="refuse a sweep of more cells (default 10000)")
    p.add_argument("--retry-failed", action="store_true", help="run the failed cells again")


def _run_sweep(args) -> int:
    from . import sweep
    if args.workers is not None and args.workers < 1:
        raise CliError(f"--workers = {args.workers}: must be >= 1", 2)
    if args.max_cells < 1:
        raise CliError(f"--max-cells = {args.max_cells}: must be >= 1", 2)
    spec = sweep.load_spec(args.spec)
    out = args.out if args.out is not None else Path("recordings") / f"sweep-{args.spec.stem}"
    res = sweep.sweep(spec, out, backend=args.backend, workers=args.workers, ray_address=args.ray_address,
                      record=args.record, max_cells=args.max_cells, retry_failed=args.retry_failed,
                      progress=progress_on(args), metadata={"spec": spec.canonical()})
    print(f"sweep {args.spec} ({spec.experiment}): {res['cells']} cells, {res['ran']} run now on {args.backend} "
          f"in {res['elapsed']:.1f} s, {res['failed']} failed\n")
    print(res["table"])
    print(f"\ntable {res['parquet']} and {res['csv'].name}")
    if res["summary"] is not None:
        print(f"summary recording {res['summary']}   plot: testbed plot {res['summary']}")
    if res["failed"]:
        print(f"{res['failed']} of {res['cells']} cells failed (their errors are in the table); --retry-failed "
              "runs them again")
        return 1  # one code for "cells failed", whatever their number: 2 and 3 mean other things
    return 0


COMMANDS = {
    "demo": (_setup_demo, _run_demo, "the main job: train Q-learning and SARSA on old_town, compare PF with "
                                     "KF and UKF on the cart, record everything"),
    "learn": (_setup_learn, _run_learn, "train tabular agents on a discretised world and evaluate them"),
    "estimate": (_run_options(".estimate", "EstimateConfig"), _run_estimate,
                 "compare the particle filter with filterpy's Kalman filters on the cart"),
    "localize": (_run_options(".localize", "LocalizeConfig"), _run_localize,
                 "localise the maze robot: MCL against the grid HMM and a UKF"),
    "control": (_run_options(".control", "ControlConfig"), _run_control,
                "the cart tracked in closed loop on each estimator's estimate: what estimation costs in control"),
    "navigate": (_run_options(".navigate", "NavigateConfig"), _run_navigate,
                 "the maze robot acts on its belief: QMDP, most likely cell, voting, the dual, PBVI, a learned "
                 "agent, against the oracle"),
    "pomdp": (_setup_pomdp, _run_pomdp, "solve a .POMDP file (QMDP or PBVI) and simulate its policy"),
    "identify": (_run_options(".identify", "IdentifyConfig"), _run_identify,
                 "MCMC posterior of the cart's damping and sensor noise, and a KF tuned from it"),
    "sweep": (_setup_sweep, _run_sweep, "run an experiment over a grid of settings and seeds, on a process pool "
                                        "or Ray; one row per cell, resumable"),
    "replay": (_setup_replay, _run_replay, "summarise a recording in the terminal; --verify it, --export it"),
    "plot": (_setup_plot, _run_plot, "draw a PNG of a run from its recording (learning curves, estimator errors, "
                                     "localisation)"),
    "diff": (_setup_diff, _run_diff, "whether two recordings hold the same data, and where they first differ"),
    "view": (_setup_view, _run_view, "open a recording in the rerun viewer, or print how to; --screenshot "
                                      "saves what a headless viewer shows as a PNG"),
    "video": (_setup_video, _run_video, "render a recording headless to an MP4 or a GIF: the robot or the cart "
                                        "from its recorded poses, with the estimates drawn over it"),
    "worlds": (_setup_worlds, _run_worlds, "list the maze layouts and the environments"),
}
#: Subcommands that write into --out.
WRITES = ("demo", "learn", "estimate", "localize", "identify", "navigate", "control")
