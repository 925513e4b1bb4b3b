"""Model-based baselines: value iteration and iterative policy evaluation on a tabular model.

The model is gymnasium's toy-text format, ``P[s][a] = [(prob, s2, reward, terminated), ...]``
(``env.unwrapped.P`` of FrozenLake, CliffWalking, Taxi). The learners' tests check
against these exact answers.

    V(s) ← max_a Σ p (r + γ V(s') [not terminated])        value iteration
    V(s) ← Σ_a π(a|s) Σ p (r + γ V(s') [not terminated])   policy evaluation
"""

from __future__ import annotations

import numpy as np


def model_arrays(P: dict, n_states: int, n_actions: int) -> tuple[np.ndarray, np.ndarray]:
    """``T[s, a, s']`` (probability of s' and going on) and ``R[s, a]`` (expected reward)."""
    T = np.zeros((n_states, n_actions, n_states))
    R = np.zeros((n_states, n_actions))
    for s in range(n_states):
        for a in range(n_actions):
            for p, s2, r, done in P[s][a]:
                R[s, a] += p * r
                if not done:
                    T[s, a, s2] += p
    return T, R


def q_from_v(T: np.ndarray, R: np.ndarray, V: np.ndarray, gamma: float) -> np.ndarray:
    return R + gamma * T @ V


def value_iteration(T: np.ndarray, R: np.ndarray, gamma: float, *, tol: float = 1e-12,
                    max_iter: int = 100_000) -> tuple[np.ndarray, np.ndarray]:
    """Optimal ``(V, Q)`` by value iteration until the update is below ``tol``."""
    V = np.zeros(T.shape[0])
    for _ in range(max_iter):
        Q = q_from_v(T, R, V, gamma)
        V_new = Q.max(axis=1)
        if np.max(np.abs(V_new - V)) < tol:
            return V_new, q_from_v(T, R, V_new, gamma)
        V = V_new
    raise RuntimeError(f"value iteration did not converge in {max_iter} iterations")


def policy_evaluation(T: np.ndarray, R: np.ndarray, pi: np.ndarray, gamma: float, *, tol: float = 1e-12,
                      max_iter: int = 100_000) -> np.ndarray:
    """``V^π`` for the stochastic policy ``pi[s, a]`` by iterative policy evaluation."""
    V = np.zeros(T.shape[0])
    for _ in range(max_iter):
        V_new = np.sum(pi * q_from_v(T, R, V, gamma), axis=1)
        if np.max(np.abs(V_new - V)) < tol:
            return V_new
        V = V_new
    raise RuntimeError(f"policy evaluation did not converge in {max_iter} iterations")
