"""Training and evaluation loops for tabular agents on any gymnasium env with discrete spaces.

Recommended use::

    import gymnasium as gym
    from learning import QLearning, EpsilonGreedy, train, evaluate
    env = gym.make("FrozenLake-v1")
    agent = QLearning(16, 4, alpha=0.1, gamma=0.99, policy=EpsilonGreedy(0.1), seed=0)
    result = train(env, agent, 2000, seed=0)        # result.returns, result.lengths, ...
    print(evaluate(env, agent, 500, seed=1))         # greedy: mean return ± 95% CI, success rate

One loop serves every agent: act, step, choose the next action, update — with
``terminated`` and ``truncated`` passed on separately so that the agent can tell a
terminal state from a time limit.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .agents import TabularAgent
from .policies import DivergedError, greedy_action


@dataclass
class TrainResult:
    """Per-episode curves of one training run (numpy arrays, one entry per episode)."""

    returns: np.ndarray
    lengths: np.ndarray
    param: np.ndarray  # the ε or τ in force (NaN for a greedy policy)
    wall_time: np.ndarray  # seconds since the start of training, at each episode's end
    steps: int = 0


@dataclass
class EvalResult:
    """Greedy-policy evaluation."""

    mean_return: float
    ci95: float  # half-width of the 95% confidence interval of the mean return
    success_rate: float
    mean_length: float
    returns: np.ndarray = field(repr=False)
    lengths: np.ndarray = field(default=None, repr=False)
    successes: np.ndarray = field(default=None, repr=False)  # bool, one per episode

    def __str__(self) -> str:
        return (f"return {self.mean_return:.2f} ± {self.ci95:.2f} (95% CI), success {100 * self.success_rate:.1f}%, "
                f"length {self.mean_length:.1f}")


@dataclass
class SeedsResult:
    """Curves of several seeds, with their mean and 95% confidence band."""

    seeds: list[int]
    returns: np.ndarray  # (n_seeds, episodes)
    lengths: np.ndarray
    mean: np.ndarray
    ci95: np.ndarray
    runs: list[TrainResult]
    agents: list[TabularAgent]


def check_discrete(env: gym.Env) -> tuple[int, int]:
    """``(n_states, n_actions)`` of an env with ``Discrete`` spaces; ``ValueError`` otherwise."""
    obs, act = env.observation_space, env.action_space
    for name, space in (("observation", obs), ("action", act)):
        if not isinstance(space, spaces.Discrete):
            raise ValueError(f"tabular agents need a Discrete {name} space, got {space}; "
                             "wrap the env in a discretiser (sim.discretize)")
    return int(obs.n), int(act.n)


def check_spaces(env: gym.Env, agent) -> None:
    """The env's spaces must be the agent's: ``Discrete`` states of its table, or, for a linear agent
    (:mod:`learning.linear`), the active feature indices of a tile coder of its features."""
    act = env.action_space
    if getattr(agent, "linear", False):
        obs = env.observation_space
        if not (isinstance(obs, spaces.MultiDiscrete) and np.all(obs.nvec == agent.n_states)
                and isinstance(act, spaces.Discrete)):
            raise ValueError(f"a linear agent of {agent.n_states} features needs the active tile indices as its "
                             f"observation (sim.tiles.TileObservation) and Discrete actions, got {obs} and {act}")
        if int(act.n) != agent.n_actions:
            raise ValueError(f"agent has {agent.n_actions} actions, the env {act.n}")
        return
    n_s, n_a = check_discrete(env)
    if (n_s, n_a) != (agent.n_states, agent.n_actions):
        raise ValueError(f"agent table is {agent.n_states}x{agent.n_actions}, env spaces are {n_s}x{n_a}")


def _mask(info: dict):
    return info.get("action_mask")


def default_success(terminated: bool, reward: float, info: dict) -> bool:
    """An episode succeeds when it terminates on a positive reward (goal, hostel, drop-off)."""
    return bool(terminated and reward > 0)


def train(env: gym.Env, agent: TabularAgent, episodes: int, *, seed: int | None = None,
          max_steps: int | None = None, callback: Callable[[int, dict], None] | None = None,
          progress: bool = False) -> TrainResult:
    """Train ``agent`` for ``episodes`` episodes.

    ``seed`` seeds the env's first reset (later resets continue its RNG);
    ``max_steps`` cuts an episode off (as truncation) on top of any ``TimeLimit``;
    ``callback(episode, stats)`` is called after every episode with its return,
    length and parameter.
    """
    check_spaces(env, agent)
    if episodes < 0:
        raise ValueError(f"episodes must be >= 0, got {episodes}")
    from tqdm import tqdm  # here: the command's help need not pay for it
    returns, params, walls = np.zeros(episodes), np.zeros(episodes), np.zeros(episodes)
    lengths = np.zeros(episodes, dtype=np.int64)
    bar = tqdm(total=episodes, unit="ep", leave=False, disable=not progress)
    t0 = time.perf_counter()
    total_steps = 0
    for ep in range(episodes):
        agent.begin_episode()
        s, info = env.reset(seed=seed if ep == 0 else None)
        g, t = 0.0, 0
        try:
            a = agent.act(s, _mask(info))
            while True:
                s2, r, terminated, truncated, info = env.step(a)
                t += 1
                if max_steps is not None and t >= max_steps:
                    truncated = True
                mask = _mask(info)
                a2 = None if terminated else agent.act(s2, mask)
                agent.update(s, a, r, s2, a2, terminated, truncated, mask)
                g += r
                if terminated or truncated:
                    break
                s, a = s2, a2
        except DivergedError as exc:
            raise DivergedError(f"training episode {ep}, choosing the action of step {t + 1}: {exc}") from None
        agent.end_episode()
        total_steps += t
        returns[ep], lengths[ep], params[ep] = g, t, agent.policy.value
        walls[ep] = time.perf_counter() - t0
        if callback is not None:
            callback(ep, {"return": g, "length": t, "param": agent.policy.value})
        bar.update(1)
        if progress and ep % 50 == 0:
            bar.set_postfix(ret=f"{g:.1f}")
    bar.close()
    return TrainResult(returns, lengths, params, walls, total_steps)


def evaluate(env: gym.Env, agent: TabularAgent, episodes: int, *, seed: int | None = None,
             max_steps: int | None = None, success: Callable = default_success) -> EvalResult:
    """Run the greedy policy; ties are broken by a Generator of ``seed``, not the agent's own."""
    check_spaces(env, agent)
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    rng = np.random.default_rng(seed)
    returns = np.zeros(episodes)
    lengths = np.zeros(episodes)
    wins = np.zeros(episodes, dtype=bool)
    for ep in range(episodes):
        s, info = env.reset(seed=None if seed is None or ep else seed)
        g, t = 0.0, 0
        while True:
            a = greedy_action(agent.values(s).tolist(), float(rng.random()), _mask(info))
            s, r, terminated, truncated, info = env.step(a)
            g += r
            t += 1
            if max_steps is not None and t >= max_steps:
                truncated = True
            if terminated or truncated:
                break
        wins[ep] = success(terminated, r, info)
        returns[ep], lengths[ep] = g, t
    sd = returns.std(ddof=1) if episodes > 1 else 0.0
    return EvalResult(float(returns.mean()), float(1.96 * sd / math.sqrt(episodes)), float(wins.mean()),
                      float(lengths.mean()), returns, lengths, wins)


def train_seeds(make_env: Callable[[], gym.Env], make_agent: Callable[[int], TabularAgent], episodes: int,
                seeds: Sequence[int], **kwargs) -> SeedsResult:
    """Train one fresh env and agent per seed (``make_agent(seed)``); curves with mean and 95% band."""
    if len(seeds) == 0:  # no curves to stack, no mean to take
        raise ValueError("seeds must name at least one seed, got none")
    runs, agents = [], []
    for s in seeds:
        agent = make_agent(s)
        runs.append(train(make_env(), agent, episodes, seed=s, **kwargs))
        agents.append(agent)
    R = np.stack([r.returns for r in runs])
    L = np.stack([r.lengths for r in runs])
    n = len(seeds)
    ci = 1.96 * R.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.zeros(episodes)
    return SeedsResult(list(seeds), R, L, R.mean(axis=0), ci, runs, agents)
