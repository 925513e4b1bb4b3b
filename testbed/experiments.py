"""Experiment orchestration: builds worlds, agents and filters from plain configs and runs them.

Everything here is wiring: the algorithms live in ``learning`` and ``estimation``,
the worlds in ``sim``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
from gymnasium import spaces

import sim  # noqa: F401  (registers the environments)
from learning import (Constant, EpsilonGreedy, Exponential, Greedy, Linear, Softmax, TabularAgent, evaluate,
                      make_agent, train)
from sim.discretize import MazeCells, cart_discretizer, discretize


@dataclass
class LearnConfig:
    """All the knobs of one tabular-learning run, in one place."""

    env: str = "testbed/Maze-v0"
    env_kwargs: dict = field(default_factory=lambda: {"layout": "old_town"})
    discretizer: str = "auto"  # auto | none | maze_cells | cart
    algorithm: str = "q-learning"
    policy: str = "epsilon-greedy"  # greedy | epsilon-greedy | softmax
    epsilon: float = 1.0
    epsilon_end: float = 0.05
    tau: float = 5.0
    tau_end: float = 0.1
    decay: str = "linear"  # constant | linear | exponential
    decay_episodes: int = 150
    alpha: float = 0.2
    gamma: float = 0.95
    omega: float | None = None
    q_init: float = 0.0
    episodes: int = 300
    eval_episodes: int = 50
    max_steps: int | None = None
    seed: int = 0


def make_world(env_id: str, env_kwargs: dict, discretizer: str | dict = "auto") -> gym.Env:
    """``gym.make(env_id, **env_kwargs)`` with a discretiser: ``auto`` picks the cell one for mazes,
    the force/error one for the cart, none for envs that are already discrete."""
    try:
        env = gym.make(env_id, **env_kwargs)
    except gym.error.Error as exc:
        raise ValueError(f"environment {env_id!r}: {exc}") from None
    except TypeError as exc:
        raise ValueError(f"environment {env_id!r}: bad keyword arguments {env_kwargs}: {exc}") from None
    if isinstance(discretizer, dict):
        return discretize(env, discretizer)
    if discretizer == "auto":
        if isinstance(env.observation_space, spaces.Discrete) and isinstance(env.action_space, spaces.Discrete):
            return env
        name = getattr(env.unwrapped.spec, "id", "") or ""
        discretizer = "maze_cells" if "Maze" in name else "cart" if "Cart" in name else "none"
    if discretizer == "maze_cells":
        return MazeCells(env)
    if discretizer == "cart":
        return cart_discretizer(env)
    if discretizer == "none":
        return env
    raise ValueError(f"discretizer must be auto, none, maze_cells or cart, got {discretizer!r}")


def make_policy(cfg: LearnConfig):
    def sched(start: float, end: float):
        if cfg.decay == "constant":
            return Constant(start)
        if cfg.decay == "linear":
            return Linear(start, end, cfg.decay_episodes)
        if cfg.decay == "exponential":  # reach ~1% of the gap after decay_episodes
            return Exponential(start, end, 0.01 ** (1.0 / max(cfg.decay_episodes, 1)))
        raise ValueError(f"decay must be constant, linear or exponential, got {cfg.decay!r}")

    if cfg.policy == "greedy":
        return Greedy()
    if cfg.policy == "epsilon-greedy":
        return EpsilonGreedy(sched(cfg.epsilon, cfg.epsilon_end))
    if cfg.policy == "softmax":
        return Softmax(sched(cfg.tau, cfg.tau_end))
    raise ValueError(f"policy must be greedy, epsilon-greedy or softmax, got {cfg.policy!r}")


@dataclass
class LearnRun:
    config: LearnConfig
    env: gym.Env
    agent: TabularAgent
    result: object
    evaluation: object
    saved: Path | None = None


def run_learning(cfg: LearnConfig, *, progress: bool = False, callback=None, out: Path | None = None,
                 tag: str = "learn") -> LearnRun:
    """Train ``cfg.algorithm`` on ``cfg.env``, evaluate greedily, save the agent under ``out``."""
    env = make_world(cfg.env, cfg.env_kwargs, cfg.discretizer)
    n_s = getattr(env.observation_space, "n", None)
    n_a = getattr(env.action_space, "n", None)
    if n_s is None or n_a is None:
        raise ValueError(f"{cfg.env} has spaces {env.observation_space} / {env.action_space}: "
                         "choose a discretizer (maze_cells, cart)")
    agent = make_agent(cfg.algorithm, int(n_s), int(n_a), alpha=cfg.alpha, gamma=cfg.gamma,
                       policy=make_policy(cfg), q_init=cfg.q_init, omega=cfg.omega, seed=cfg.seed)
    result = train(env, agent, cfg.episodes, seed=cfg.seed, max_steps=cfg.max_steps, callback=callback,
                   progress=progress)
    evaluation = evaluate(env, agent, cfg.eval_episodes, seed=cfg.seed + 10_000, max_steps=cfg.max_steps)
    saved = None
    if out is not None:
        saved = agent.save(Path(out) / f"{tag}-{cfg.algorithm}.npz", env_id=cfg.env, env_kwargs=cfg.env_kwargs,
                           discretizer=getattr(env, "discretizer_spec", None))
    return LearnRun(cfg, env, agent, result, evaluation, saved)


def learning_table(runs: list[LearnRun]) -> str:
    """A markdown table of the final greedy evaluations."""
    rows = ["| algorithm | env | episodes | train steps | eval return (95% CI) | success | length |",
            "|---|---|---:|---:|---:|---:|---:|"]
    for r in runs:
        e = r.evaluation
        kw = ",".join(f"{k}={v}" for k, v in r.config.env_kwargs.items())
        rows.append(f"| {r.config.algorithm} | {r.config.env}{' ' + kw if kw else ''} | {r.config.episodes} | "
                    f"{r.result.steps} | {e.mean_return:.2f} ± {e.ci95:.2f} | {100 * e.success_rate:.0f}% | "
                    f"{e.mean_length:.1f} |")
    return "\n".join(rows)


def config_dict(cfg) -> dict:
    d = asdict(cfg)
    return json.loads(json.dumps(d, default=str))


def finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None
