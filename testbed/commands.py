"""The subcommands of ``testbed``: one ``setup(parser)`` and one ``run(args)`` each."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np

import sim
from sim.layouts import shipped_layouts

from .errors import CliError
from .experiments import LearnConfig, learning_table, run_learning


def apply_config(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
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
    sub = parser._subparsers._group_actions[0].choices[args.command]  # the subcommand's parser
    defaults = {a.dest: a.default for a in sub._actions}
    for key, value in data.items():
        dest = key.replace("-", "_")
        if dest not in defaults:
            raise CliError(f"{path}: unknown option {key!r} for 'testbed {args.command}'", 2)
        if getattr(args, dest) == defaults[dest]:
            setattr(args, dest, value)
    args.config_data = data


# -- worlds ------------------------------------------------------------------------------------
def _setup_worlds(p: argparse.ArgumentParser) -> None:
    pass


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
def _setup_demo(p: argparse.ArgumentParser) -> None:
    pass


def _run_demo(args) -> int:
    rng = np.random.default_rng(args.seed)
    env = gym.make("testbed/Maze-v0", layout="old_town")
    obs, info = env.reset(seed=args.seed)
    cells = [info["cell"]]
    total = 0.0
    for _ in range(50):
        obs, r, term, trunc, info = env.step(int(rng.integers(5)))
        total += r
        cells.append(info["cell"])
        if term or trunc:
            break
    print(f"maze old_town: 50 random steps, return {total:.0f}, visited {len(set(cells))} cells, "
          f"robot at x={obs[0]:.2f} y={obs[1]:.2f}")
    cart = gym.make("testbed/Cart-v0")
    obs, info = cart.reset(seed=args.seed)
    err = []
    for _ in range(200):
        u = np.clip(20.0 * (obs[2] - obs[0]) + 5.0 * (obs[3] - obs[1]), -10, 10)
        obs, r, *_ = cart.step(np.array([u], dtype=np.float32))
        err.append(obs[0] - obs[2])
    print(f"cart: 200 steps of a PD controller, tracking RMSE {np.sqrt(np.mean(np.square(err))):.3f} m")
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
    for cfg in learn_configs(args):
        if not args.quiet:
            print(f"training {cfg.algorithm} on {cfg.env} {cfg.env_kwargs} for {cfg.episodes} episodes ...",
                  file=sys.stderr)
        runs.append(run_learning(cfg, progress=not args.quiet, out=args.out))
    print(learning_table(runs))
    for r in runs:
        print(f"saved {r.saved}")
    return 0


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
    from estimation.compare import compare, markdown_table
    if args.seeds < 1:
        raise CliError(f"--seeds must be >= 1, got {args.seeds}")
    res = compare(args.scenarios, args.filters, particles=args.particles,
                  seeds=range(args.seed, args.seed + args.seeds), steps=args.steps, progress=not args.quiet,
                  resample=args.resample, ess_threshold=args.ess_threshold)
    print(markdown_table(res.rows))
    path = res.write(Path(args.out) / f"estimate.{args.format}")
    print(f"table written to {path}")
    return 0


COMMANDS = {
    "estimate": (_setup_estimate, _run_estimate, "compare the particle filter with filterpy's Kalman filters on the cart"),
    "learn": (_setup_learn, _run_learn, "train tabular agents on a discretised world and evaluate them"),
    "demo": (_setup_demo, _run_demo, "the main job: a short tour of the testbed"),
    "worlds": (_setup_worlds, _run_worlds, "list the maze layouts and the environments"),
}
