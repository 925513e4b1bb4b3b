"""The subcommands of ``testbed``: one ``setup(parser)`` and one ``run(args)`` each."""

from __future__ import annotations

import argparse
import tomllib

import gymnasium as gym
import numpy as np

import sim
from sim.layouts import shipped_layouts

from .errors import CliError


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


COMMANDS = {
    "demo": (_setup_demo, _run_demo, "the main job: a short tour of the testbed"),
    "worlds": (_setup_worlds, _run_worlds, "list the maze layouts and the environments"),
}
