"""Learning benchmark: what the agent itself costs per step.

Prints, in one run:
- the agent's own cost per step on FrozenLake-v1 (action selection + update, µs), timed
  around exactly those calls, beside a minimal plain-Python Q-learning loop written here
  as the reference and timed the same way;
- training steps/s on ``Maze-v0`` (cell discretiser) against stepping the same env
  with random actions: the share the agent adds;
- eligibility traces: the cost per step of SARSA(λ), Q(λ) and true online SARSA(λ) at
  λ = 0.9 against one-step SARSA's, on FrozenLake-v1 and on Maze-v0 ``labyrinth`` (long
  episodes: many live traces); and, on ``labyrinth`` with slip 0.2 over 20 seeds, the
  episodes until the greedy policy first reaches the goal (followed on the noise-free
  grid from the start, after every training episode), mean and 95% CI.

Run: ``python bench/learning.py [--episodes 3000] [--repeats 5] [--seeds 20]``.
"""

from __future__ import annotations

import argparse
import time

import _isolate  # noqa: E402, F401  (this file shares its name with the package it measures)

import gymnasium as gym
import numpy as np

import sim  # noqa: E402, F401
from learning import EpsilonGreedy, QLearning, train
from sim.discretize import MazeCells

perf = time.perf_counter_ns


def ours_per_step(episodes: int, seed: int, make=None, env=None) -> float:
    """µs per step inside agent.act + agent.update, in the same loop shape as learning.train."""
    env = env if env is not None else gym.make("FrozenLake-v1")
    agent = (make or (lambda n_s, n_a, seed: QLearning(n_s, n_a, alpha=0.1, gamma=0.99, policy=EpsilonGreedy(0.1),
                                                        seed=seed)))(env.observation_space.n, env.action_space.n,
                                                                     seed)
    spent, steps = 0, 0
    for ep in range(episodes):
        agent.begin_episode()
        t0 = perf()
        s, info = env.reset(seed=seed if ep == 0 else None)
        t1 = perf()
        a = agent.act(s)
        spent += perf() - t1
        while True:
            s2, r, term, trunc, info = env.step(a)
            t0 = perf()
            a2 = None if term else agent.act(s2)
            agent.update(s, a, r, s2, a2, term, trunc)
            spent += perf() - t0
            steps += 1
            if term or trunc:
                break
            s, a = s2, a2
        agent.end_episode()
    return spent / steps / 1e3


def reference_per_step(episodes: int, seed: int) -> float:
    """The textbook loop: numpy table, Generator draws, argmax and max — timed the same way."""
    env = gym.make("FrozenLake-v1")
    rng = np.random.default_rng(seed)
    Q = np.zeros((16, 4))
    alpha, gamma, eps = 0.1, 0.99, 0.1
    spent, steps = 0, 0
    for ep in range(episodes):
        s, info = env.reset(seed=seed if ep == 0 else None)
        while True:
            t0 = perf()
            a = int(rng.integers(4)) if rng.random() < eps else int(np.argmax(Q[s]))
            spent += perf() - t0
            s2, r, term, trunc, info = env.step(a)
            t0 = perf()
            Q[s, a] += alpha * (r + (0.0 if term else gamma * np.max(Q[s2])) - Q[s, a])
            spent += perf() - t0
            steps += 1
            if term or trunc:
                break
            s = s2
    return spent / steps / 1e3


class _Tape(gym.Wrapper):
    """Records the actions a run takes (outermost, so its cost is paid by training only)."""

    def __init__(self, env):
        super().__init__(env)
        self.actions = []

    def step(self, action):
        self.actions.append(action)
        return self.env.step(action)


def _step_through(actions, seed: int) -> float:
    env = MazeCells(gym.make("testbed/Maze-v0", layout="old_town"))
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return len(actions) / (time.perf_counter() - t0)


def maze_rates(episodes: int, seed: int) -> tuple[float, float, float]:
    """Steps/s: Q-learning training; random actions; the training's own actions replayed without the agent."""
    env = _Tape(MazeCells(gym.make("testbed/Maze-v0", layout="old_town")))
    agent = QLearning(env.observation_space.n, 5, alpha=0.2, gamma=0.95, policy=EpsilonGreedy(0.2), seed=seed)
    t0 = time.perf_counter()
    res = train(env, agent, episodes, seed=seed)
    train_rate = res.steps / (time.perf_counter() - t0)
    random_actions = np.random.default_rng(seed).integers(5, size=res.steps).tolist()
    return train_rate, _step_through(random_actions, seed), _step_through(env.actions, seed)


def trace_agents():
    from learning import SARSA, SARSALambda, TrueOnlineSARSALambda, WatkinsQLambda
    kw = dict(alpha=0.2, gamma=0.95)
    return {"sarsa": lambda n, m, seed: SARSA(n, m, policy=EpsilonGreedy(0.1), seed=seed, **kw),
            "sarsa-lambda": lambda n, m, seed: SARSALambda(n, m, lam=0.9, policy=EpsilonGreedy(0.1), seed=seed, **kw),
            "q-lambda": lambda n, m, seed: WatkinsQLambda(n, m, lam=0.9, policy=EpsilonGreedy(0.1), seed=seed, **kw),
            "true-online-sarsa": lambda n, m, seed: TrueOnlineSARSALambda(n, m, lam=0.9, policy=EpsilonGreedy(0.1),
                                                                          seed=seed, **kw)}


def greedy_reaches_goal(agent, layout) -> bool:
    """The greedy action from the start, cell to cell on the noise-free grid, reaches a goal."""
    cell, seen = layout.start, set()
    while cell not in layout.goals:
        if cell in seen:
            return False
        seen.add(cell)
        cell = layout.step(cell, int(np.argmax(agent.q[layout.cell_index(cell)])))
    return True


def episodes_to_first_success(make, seed: int, max_episodes: int = 300) -> int:
    from learning import Linear
    env = MazeCells(gym.make("testbed/Maze-v0", layout="labyrinth", slip=0.2))
    agent = make(env.observation_space.n, 5, seed)
    agent.policy = EpsilonGreedy(Linear(1.0, 0.05, 150))
    for ep in range(max_episodes):
        train(env, agent, 1, seed=seed if ep == 0 else None)
        if greedy_reaches_goal(agent, env.layout):
            return ep + 1
    return max_episodes + 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3000, help="FrozenLake episodes per timing")
    p.add_argument("--maze-episodes", type=int, default=40)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--seeds", type=int, default=20, help="seeds of the labyrinth episodes-to-success figure")
    args = p.parse_args(argv)
    ours, ref = [], []
    for r in range(args.repeats):  # alternate, so drift on a shared machine hits both
        ours.append(ours_per_step(args.episodes, r))
        ref.append(reference_per_step(args.episodes, r))
    o, f = float(np.median(ours)), float(np.median(ref))
    print("FrozenLake-v1, agent's own cost per step (action selection + update):")
    print(f"  ours (learning.QLearning, ε-greedy, random tie-breaks): {o:.2f} µs")
    print(f"  reference plain-Python Q-learning loop:                 {f:.2f} µs")
    print(f"  ratio ours / reference: {o / f:.2f} (target <= 1.0)")
    tr, rr, sr = np.median([maze_rates(args.maze_episodes, r) for r in range(3)], axis=0)
    print("Maze-v0 old_town (cell discretiser):")
    print(f"  training {tr:,.0f} steps/s; random actions {rr:,.0f} steps/s; the training's own actions "
          f"replayed without the agent {sr:,.0f} steps/s")
    print(f"  the agent adds {100 * (rr / tr - 1):.1f}% against random actions, {100 * (sr / tr - 1):.1f}% against "
          f"the same trajectory (target <= 20%; random actions press walls more, which costs MuJoCo more)")
    agents = trace_agents()
    print("Eligibility traces, agent's own cost per step (lambda = 0.9, replacing traces; median of runs):")
    for world, episodes, make_env in (("FrozenLake-v1", args.episodes, lambda: gym.make("FrozenLake-v1")),
                                      ("Maze-v0 labyrinth", 20,
                                       lambda: MazeCells(gym.make("testbed/Maze-v0", layout="labyrinth")))):
        cost = {name: [] for name in agents}
        for r in range(args.repeats if world == "FrozenLake-v1" else 2):
            for name, make in agents.items():  # alternate agents within a repeat: drift hits all alike
                cost[name].append(ours_per_step(episodes, r, make, make_env()))
        base = float(np.median(cost["sarsa"]))
        print(f"  {world}: " + "; ".join(f"{n} {float(np.median(c)):.2f} µs ({float(np.median(c)) / base:.2f}x)"
                                         for n, c in cost.items()) + "  (target <= 3x sarsa)")
    print(f"Maze-v0 labyrinth, slip 0.2: episodes until the greedy policy first reaches the goal "
          f"({args.seeds} seeds, mean ± 95% CI):")
    for name in ("sarsa", "sarsa-lambda", "q-lambda", "true-online-sarsa"):
        n = np.array([episodes_to_first_success(agents[name], seed) for seed in range(args.seeds)], dtype=float)
        half = 1.96 * n.std(ddof=1) / np.sqrt(len(n)) if len(n) > 1 else 0.0
        print(f"  {name:18s} {n.mean():6.1f} ± {half:.1f}   (min {n.min():.0f}, max {n.max():.0f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
