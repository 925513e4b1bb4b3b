"""Monte Carlo policy evaluation, first-visit and every-visit.

V^π(s) is estimated by averaging the discounted returns G_t = Σ_k γ^k r_{t+k+1} that
follow visits to s in episodes run under π: *first-visit* averages the return after
the first visit in each episode, *every-visit* after every visit. With exploring
starts (``starts``, one episode from each in turn) every state gets samples.

::

    est = mc_evaluate(env, pi, 2000, gamma=0.9, first_visit=True, seed=0, starts=cells)
    est.V, est.se     # estimate and its standard error per state
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from .policies import _clamp_allowed
from .train import check_discrete


@dataclass
class MCEvaluation:
    V: np.ndarray  # (n_states,) NaN where a state was never visited
    se: np.ndarray  # standard error of each estimate
    counts: np.ndarray  # returns averaged per state


def mc_evaluate(env: gym.Env, pi: np.ndarray, episodes: int, *, gamma: float, first_visit: bool = True,
                seed: int | None = None, starts: Sequence | None = None, max_steps: int = 1000) -> MCEvaluation:
    """Evaluate the stochastic policy ``pi[s, a]`` on ``env`` (discrete spaces) by Monte Carlo."""
    n_s, n_a = check_discrete(env)
    pi = np.asarray(pi, dtype=np.float64)
    if pi.shape != (n_s, n_a) or np.any(pi < 0) or not np.allclose(pi.sum(axis=1), 1.0):
        raise ValueError(f"pi must be a ({n_s}, {n_a}) array of action probabilities, rows summing to 1")
    if not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
    if episodes < 1 or max_steps < 1:  # no returns: every estimate would be NaN
        raise ValueError(f"episodes and max_steps must be >= 1, got {episodes} and {max_steps}")
    if starts is not None and len(starts) == 0:
        raise ValueError("starts must name at least one start (or be None for the env's own), got none")
    rng = np.random.default_rng(seed)
    cum = np.cumsum(pi, axis=1)
    total, total_sq, counts = np.zeros(n_s), np.zeros(n_s), np.zeros(n_s)
    for ep in range(episodes):
        options = {"start": starts[ep % len(starts)]} if starts is not None else None
        s, _ = env.reset(seed=seed if ep == 0 else None, options=options)
        states, rewards = [], []
        for _ in range(max_steps):
            # a row may sum to a rounding short of 1: a uniform past its end takes the last action
            # the row allows, not a trailing action of probability 0
            a = _clamp_allowed(int(np.searchsorted(cum[s], rng.random(), side="right")), pi[s])
            s2, r, terminated, truncated, _ = env.step(a)
            states.append(s)
            rewards.append(float(r))
            s = s2
            if terminated or truncated:
                break
        g = 0.0
        returns = np.empty(len(states))
        for t in range(len(states) - 1, -1, -1):
            g = rewards[t] + gamma * g
            returns[t] = g
        seen = set()
        for t, st in enumerate(states):
            if first_visit:
                if st in seen:
                    continue
                seen.add(st)
            total[st] += returns[t]
            total_sq[st] += returns[t] ** 2
            counts[st] += 1
    with np.errstate(invalid="ignore"):  # a state never visited: 0/0 is NaN (its totals are 0 too: no x/0)
        V = total / counts
        var = np.maximum(total_sq / counts - V**2, 0.0) * counts / np.maximum(counts - 1, 1)
        se = np.sqrt(var / counts)
    return MCEvaluation(V, se, counts)


def soft_shortest_path_policy(layout, epsilon: float = 0.3) -> np.ndarray:
    """A fixed stochastic policy on a maze: the first move of a shortest path to the goal with
    probability 1 − ε + ε/5, every other action ε/5 (goal cells and walled-in cells: uniform; a
    cell with no path to the goal: its first open move, north, east, south, west)."""
    dist = layout.distances_to_goal()
    pi = np.full((layout.n_free, 5), epsilon / 5)
    for cell in layout.free_cells:
        s = layout.cell_index(cell)
        moves = layout.neighbours(cell)
        if cell in layout.goals or not moves:  # a walled-in cell has no first move to favour
            pi[s] = 0.2
            continue
        best = min(moves.items(), key=lambda kv: dist.get(kv[1], math.inf))[0]
        pi[s, best] += 1 - epsilon
    return pi
