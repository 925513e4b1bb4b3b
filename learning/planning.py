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


def _check_model(T: np.ndarray, R: np.ndarray) -> None:
    if np.ndim(T) != 3 or np.shape(T)[0] != np.shape(T)[2] or np.shape(R) != np.shape(T)[:2]:
        raise ValueError(f"T must be (S, A, S) and R (S, A), got shapes {np.shape(T)} and {np.shape(R)}")
    if np.shape(T)[1] < 1:  # no action: no max, no policy
        raise ValueError(f"the model must have at least one action, got T of shape {np.shape(T)}")


def q_from_v(T: np.ndarray, R: np.ndarray, V: np.ndarray, gamma: float) -> np.ndarray:
    return R + gamma * T @ V


def value_iteration(T: np.ndarray, R: np.ndarray, gamma: float, *, tol: float = 1e-12,
                    max_iter: int = 100_000) -> tuple[np.ndarray, np.ndarray]:
    """Optimal ``(V, Q)`` by value iteration until the update is below ``tol`` (no states: empty)."""
    _check_model(T, R)
    V = np.zeros(T.shape[0])
    if V.size == 0:
        return V, q_from_v(T, R, V, gamma)
    for _ in range(max_iter):
        Q = q_from_v(T, R, V, gamma)
        V_new = Q.max(axis=1)
        if np.max(np.abs(V_new - V)) < tol:
            return V_new, q_from_v(T, R, V_new, gamma)
        V = V_new
    raise RuntimeError(f"value iteration did not converge in {max_iter} iterations")


def policy_evaluation(T: np.ndarray, R: np.ndarray, pi: np.ndarray, gamma: float, *, tol: float = 1e-12,
                      max_iter: int = 100_000) -> np.ndarray:
    """``V^π`` for the stochastic policy ``pi[s, a]`` by iterative policy evaluation (no states: empty)."""
    _check_model(T, R)
    if np.shape(pi) != np.shape(R):
        raise ValueError(f"pi must be (S, A) = {np.shape(R)} like R, got shape {np.shape(pi)}")
    V = np.zeros(T.shape[0])
    if V.size == 0:
        return V
    for _ in range(max_iter):
        V_new = np.sum(pi * q_from_v(T, R, V, gamma), axis=1)
        if np.max(np.abs(V_new - V)) < tol:
            return V_new
        V = V_new
    raise RuntimeError(f"policy evaluation did not converge in {max_iter} iterations")
