"""The subcommands of ``testbed``: one ``setup(parser)`` and one ``run(args)`` each."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import tomllib
from pathlib import Path

import gymnasium as gym

import sim
from sim.layouts import shipped_layouts

from .errors import CliError
from .experiments import EstimateConfig, LearnConfig, learning_table, run_estimation, run_learning


def stamp() -> str:
    return time.strftime("%Y%m%d-%H%M%S")


def apply_config(args: argparse.Namespace) -> None:
    """Fill options from ``--config FILE`` (TOML); options given on the command line win."""
    path = getattr(args, "config", None)
    if path is None:
        return
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise CliError(f"config file {path} not found", 2) from None
    except tomllib.TOMLDecodeError as exc:
        raise CliError(f"{path}: {exc}", 2) from None
    for key, value in data.items():
        dest = key.replace("-", "_")
        if not hasattr(args, dest) or dest in ("run", "subparser", "command", "config", "debug"):
            if dest == "env_kwargs" and args.command == "learn":
                continue  # a [env_kwargs] table, read by the learn command itself
            raise CliError(f"{path}: unknown option {key!r} for 'testbed {args.command}'", 2)
        if getattr(args, dest) == args.subparser.get_default(dest):
            setattr(args, dest, value)
    args.config_data = data


def _no_options(p: argparse.ArgumentParser) -> None:
    """Subcommands with only the common options."""


# -- worlds ------------------------------------------------------------------------------------

def _run_worlds(args) -> int:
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
def _run_demo(args) -> int:
    """Q-learning and SARSA on old_town, then PF against KF and UKF on the cart scenarios, all recorded."""
    from estimation.compare import markdown_table
    when = stamp()
    runs = []
    for algo in ("q-learning", "sarsa"):
        cfg = LearnConfig(algorithm=algo, seed=args.seed)
        if not args.quiet:
            print(f"[demo] {algo} on Maze-v0 old_town, {cfg.episodes} episodes, every step recorded ...",
                  file=sys.stderr)
        runs.append(run_learning(cfg, out=args.out, stem=f"demo-{when}-learn-{algo}", progress=not args.quiet,
                                 metadata={"demo": True}))
    ecfg = EstimateConfig(filters=["kf", "ukf", "pf"], particles=[1000], seeds=10, seed=args.seed)
    if not args.quiet:
        print(f"[demo] PF vs KF and UKF on the cart: {', '.join(ecfg.scenarios)} x {ecfg.seeds} seeds ...",
              file=sys.stderr)
    result, rrd, table = run_estimation(ecfg, out=args.out, stem=f"demo-{when}-estimate", progress=not args.quiet,
                                        metadata={"demo": True})
    print("## Learning: the lost traveller's old town (Maze-v0, cell discretiser)\n")
    print(learning_table(runs))
    print("\n## Estimation: the cart on its rail (truth from MuJoCo)\n")
    print(markdown_table(result.rows))
    print(f"\ntable: {table}")
    paths = [r.recording for r in runs] + [rrd]
    print("recordings:\n" + "\n".join(f"  {p}" for p in paths))
    print(open_hint(paths))
    return 0


# -- learn -------------------------------------------------------------------------------------
def parse_kv(items: list[str] | None) -> dict:
    """``["layout=old_town", "slip=0.2"]`` -> ``{"layout": "old_town", "slip": 0.2}`` (numbers, bools, JSON)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise CliError(f"--kw {item!r}: expected key=value")
        key, value = item.split("=", 1)
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


_LEARN_SKIP = {"env_kwargs", "seed"}


def _setup_learn(p: argparse.ArgumentParser) -> None:
    defaults = LearnConfig()
    p.add_argument("--kw", action="append", metavar="KEY=VALUE",
                   help="environment keyword argument (repeatable), e.g. --kw layout=grid3x3 --kw slip=0.2")
    for f in dataclasses.fields(LearnConfig):
        if f.name in _LEARN_SKIP:
            continue
        default = getattr(defaults, f.name)
        kind = type(default) if default is not None else float
        if f.name == "max_steps":
            kind = int
        help_ = "comma-separated to compare several" if f.name == "algorithm" else None
        p.add_argument("--" + f.name.replace("_", "-"), type=kind, default=default, help=help_)


def learn_configs(args) -> list[LearnConfig]:
    env_kwargs = dict(getattr(args, "config_data", {}).get("env_kwargs", {}))
    env_kwargs.update(parse_kv(args.kw))
    if not env_kwargs and args.env == LearnConfig.env:
        env_kwargs = LearnConfig().env_kwargs
    base = {f.name: getattr(args, f.name) for f in dataclasses.fields(LearnConfig) if f.name not in _LEARN_SKIP}
    algos = [a.strip() for a in str(base.pop("algorithm")).split(",") if a.strip()]
    return [LearnConfig(**base, algorithm=a, env_kwargs=env_kwargs, seed=args.seed) for a in algos]


def _run_learn(args) -> int:
    runs = []
    when = stamp()
    for cfg in learn_configs(args):
        if not args.quiet:
            print(f"training {cfg.algorithm} on {cfg.env} {cfg.env_kwargs} for {cfg.episodes} episodes ...",
                  file=sys.stderr)
        runs.append(run_learning(cfg, out=args.out, stem=f"learn-{when}-{cfg.algorithm}", progress=not args.quiet))
    print(learning_table(runs))
    for r in runs:
        print(f"recording {r.recording}   Q-table {r.saved}")
    print(open_hint([r.recording for r in runs]))
    return 0


def open_hint(paths: list[Path]) -> str:
    from sim.recording import viewer_command
    cmd, _ = viewer_command(paths[0])
    return (f"inspect: testbed replay {paths[0]}   open: {' '.join(cmd[:-1])} {' '.join(str(p) for p in paths)}")


# -- estimate ----------------------------------------------------------------------------------
def _csv_list(kind):
    def parse(text: str):
        try:
            return [kind(t.strip()) for t in str(text).split(",") if t.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}") from None
    return parse


def _setup_estimate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenarios", type=_csv_list(str), default=["gaussian", "outliers", "range", "mismatch"],
                   help="comma-separated: gaussian, outliers, range, mismatch")
    p.add_argument("--filters", type=_csv_list(str), default=["kf", "ekf", "ukf", "pf"],
                   help="comma-separated: kf, ekf, ukf, pf")
    p.add_argument("--particles", type=_csv_list(int), default=[1000], help="comma-separated particle counts")
    p.add_argument("--seeds", type=int, default=10, help="number of seeds (runs) per scenario")
    p.add_argument("--steps", type=int, default=None, help="steps per run (scenario default 200)")
    p.add_argument("--resample", default="systematic", help="multinomial, stratified, systematic, residual")
    p.add_argument("--ess-threshold", type=float, default=0.5)
    p.add_argument("--format", choices=["csv", "json"], default="csv", help="table file format")


def _run_estimate(args) -> int:
    from estimation.compare import markdown_table
    cfg = EstimateConfig(scenarios=args.scenarios, filters=args.filters, particles=args.particles, seeds=args.seeds,
                         steps=args.steps, resample=args.resample, ess_threshold=args.ess_threshold, seed=args.seed)
    result, rrd, table = run_estimation(cfg, out=args.out, stem=f"estimate-{stamp()}", progress=not args.quiet,
                                        table_format=args.format)
    print(markdown_table(result.rows))
    print(f"table {table}   recording {rrd}")
    print(open_hint([rrd]))
    return 0


# -- replay and view ---------------------------------------------------------------------------
def _setup_replay(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, help="a .rrd recording")
    p.add_argument("--verify", action="store_true",
                   help="re-run the simulation from the recorded config, seeds and actions; compare bit for bit")


def _read(path: Path):
    from sim.recording import RecordingError, read_recording
    try:
        return read_recording(path)
    except RecordingError as exc:
        raise CliError(str(exc), 2) from None


def _run_replay(args) -> int:
    from sim.recording import summarise, verify_recording
    rec = _read(args.file)
    print(summarise(rec))
    if args.verify:
        if rec.metadata.get("kind") == "estimate":
            from estimation.record import verify_comparison
            ok, message = verify_comparison(rec)
        else:
            ok, message = verify_recording(rec)
        print(("verify: OK, " if ok else "verify: FAILED, ") + message)
        return 0 if ok else 1
    return 0


def _setup_view(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, help="a .rrd recording")


def _run_view(args) -> int:
    import shutil
    import subprocess

    from sim.recording import viewer_command
    _read(args.file)  # a clear error for a bad file, before anything is started
    cmd, has_screen = viewer_command(args.file)
    exe = shutil.which("rerun")
    if has_screen and exe:
        subprocess.Popen([exe, *cmd[1:]], start_new_session=True)
        print(f"opened {args.file} in the rerun viewer")
    else:
        why = "no screen here" if not has_screen else "the rerun command is not on PATH"
        print(f"{why}; open it with:  {' '.join(cmd)}")
    return 0


# -- localize ----------------------------------------------------------------------------------
def _setup_localize(p: argparse.ArgumentParser) -> None:
    p.add_argument("--layout", default="labyrinth", help="maze layout (shipped name, file or random:RxC:SEED)")
    p.add_argument("--slip", type=float, default=0.2, help="probability of veering left or right, in [0, 1]")
    p.add_argument("--flip", type=float, default=0.1, help="probability that a wall bit is misread, in [0, 0.5)")
    p.add_argument("--steps", type=int, default=80, help="moves of the random walk")


def _run_localize(args) -> int:
    from .experiments import run_localization
    result, rrd = run_localization(args.layout, slip=args.slip, flip=args.flip, steps=args.steps, seed=args.seed,
                                   out=args.out, stem=f"localize-{stamp()}")
    print(f"HMM grid localisation on {result.layout.name}: {args.steps} moves, slip {args.slip}, "
          f"bit flips {args.flip}, log P(obs) = {result.loglik:.1f}\n")
    print(result.table())
    print(f"\nrecording {rrd}")
    print(open_hint([rrd]))
    return 0


# -- identify ----------------------------------------------------------------------------------
def _setup_identify(p: argparse.ArgumentParser) -> None:
    p.add_argument("--from", dest="source", type=Path, default=None,
                   help="an estimate recording to identify from (its gaussian-scenario run); default: a fresh run")
    p.add_argument("--steps", type=int, default=150, help="steps of the fresh run")
    p.add_argument("--samples", type=int, default=1500, help="Metropolis-Hastings samples kept")
    p.add_argument("--burn-in", type=int, default=500, help="samples discarded while the scale adapts")


def _run_identify(args) -> int:
    from .experiments import run_identification
    source = _read(args.source) if args.source is not None else None  # a bad file: one line, exit 2
    post, comparison, rrd = run_identification(steps=args.steps, samples=args.samples, burn_in=args.burn_in,
                                               seed=args.seed, out=args.out, stem=f"identify-{stamp()}",
                                               source=source)
    print("Bayesian identification of the cart (models/cart.xml) from noisy positions\n")
    print(post.table())
    print("\n| Kalman filter | damping | sigma | position RMSE on 5 fresh runs |\n|---|---:|---:|---:|")
    for label, r in comparison.items():
        print(f"| {label} | {r['damping']:.4g} | {r['sigma']:.4g} | {r['pos_rmse']:.4f} |")
    print(f"\nrecording {rrd}")
    return 0


COMMANDS = {
    "demo": (_no_options, _run_demo, "the main job: train Q-learning and SARSA on old_town, compare PF with "
                                     "KF and UKF on the cart, record everything"),
    "learn": (_setup_learn, _run_learn, "train tabular agents on a discretised world and evaluate them"),
    "estimate": (_setup_estimate, _run_estimate, "compare the particle filter with filterpy's Kalman filters on the cart"),
    "localize": (_setup_localize, _run_localize, "HMM localisation of the maze robot: filter, smooth, Viterbi"),
    "identify": (_setup_identify, _run_identify, "MCMC posterior of the cart's damping and sensor noise, and a KF "
                                                 "tuned from it"),
    "replay": (_setup_replay, _run_replay, "summarise a recording from the terminal (and --verify it)"),
    "view": (_setup_view, _run_view, "open a recording in the rerun viewer, or print how to"),
    "worlds": (_no_options, _run_worlds, "list the maze layouts and the environments"),
}
