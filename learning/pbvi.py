"""Point-based value iteration on a tabular POMDP: Perseus (Spaan & Vlassis, 2005).

The value function is a set of alpha vectors, V(b) = max_k α_k · b, each with its action.
A point-based backup at belief b makes the best vector there:

    α_a = R[a] + γ Σ_z P_{a,z} α_{k*(a,z)},   k*(a,z) = argmax_k (b P_{a,z}) · α_k
    backup(b) = argmax_a α_a · b,             P_{a,z}[s, s'] = T[a, s, s'] O[a, s', z]

Perseus backs up a fixed set of beliefs, gathered by simulating random actions from the
start belief, in random order, skipping those an earlier backup of the stage already
improved; each stage's value never falls at any belief of the set. Starting from the
lower bound min R / (1 − γ), every vector is the value of a policy, so V(b) never exceeds
the true optimum, nor the MDP's V(b) = Σ_s b(s) V_MDP(s).

Random actions can miss the beliefs that a good policy meets. With ``corners`` the set holds
the point mass of every non-terminal state (the beliefs of a robot that knows where it is), so
that wherever the robot ends up once localised a vector was backed up there, and the rest of
the set is reached beliefs. With ``rounds`` > 1 the set grows by the beliefs met by the policy
found so far (PBVI's belief expansion by simulation), and Perseus goes on from its vectors,
so no value of the set ever falls.

    from learning.pbvi import pbvi
    alphas = pbvi(model, n_beliefs=500, corners=True, seed=0)
    alphas.value(model.start), alphas.action(b)
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Callable

import numpy as np

from .pomdp import POMDP


@dataclass(frozen=True)
class AlphaVectors:
    """A value function as alpha vectors ``vectors`` (K, S), each the value of ``actions[k]`` first."""

    vectors: np.ndarray
    actions: np.ndarray
    stages: int = 0  # Perseus stages run
    converged: bool = False

    def value(self, b: np.ndarray) -> float:
        return float(np.max(self.vectors @ b))

    def action(self, b: np.ndarray) -> int:
        return int(self.actions[int(np.argmax(self.vectors @ b))])

    def action_values(self, b: np.ndarray, n_actions: int) -> np.ndarray:
        """Per action, the best value of a vector that starts with it (−inf where none does)."""
        v = self.vectors @ b
        out = np.full(n_actions, -np.inf)
        np.maximum.at(out, self.actions, v)
        return out


def belief_points(model: POMDP, n: int, *, seed: int | np.random.Generator | None = None,
                  horizon: int = 30, policy: Callable[[np.ndarray], int] | None = None, epsilon: float = 0.2,
                  known: np.ndarray | None = None) -> np.ndarray:
    """``n`` distinct beliefs reached from the start belief (restarting after ``horizon`` steps or
    a terminal state), the start belief first: shape (n, S). The actions are random, or with
    ``policy`` its own (a random one with probability ``epsilon``), so that the beliefs are those
    the policy meets. With ``known`` (k, S), only beliefs not already there are returned."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if not 0.0 <= epsilon <= 1.0:
        raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    S, A, Z = model.n_states, model.n_actions, model.n_observations
    seen = set() if known is None else {_key(b) for b in np.asarray(known, dtype=np.float64)}
    out = []
    if _key(model.start) not in seen:
        out.append(model.start.copy())
        seen.add(_key(model.start))
    attempts = 0
    while len(out) < n and attempts < 50 * n:
        s = int(rng.choice(S, p=model.start))
        b = model.start.copy()
        for _ in range(horizon):
            attempts += 1
            a = int(rng.integers(A)) if policy is None or rng.random() < epsilon else int(policy(b))
            s = int(rng.choice(S, p=model.T[a, s]))
            z = int(rng.choice(Z, p=model.O[a, s]))
            b, _ = model.update(b, a, z)
            if model.terminal[s]:
                break
            b = model.condition(b)
            key = _key(b)
            if key not in seen:
                seen.add(key)
                out.append(b.copy())
                if len(out) == n:
                    break
    return np.array(out).reshape(len(out), S)


def _key(b: np.ndarray) -> bytes:
    """Beliefs that agree to 9 decimals are one belief of the set."""
    return b.round(9).tobytes()


def pbvi(model: POMDP, *, n_beliefs: int = 500, beliefs: np.ndarray | None = None, corners: bool = False,
         rounds: int = 1, max_stages: int = 1000, tol: float = 1e-6, batch: int = 8,
         seed: int | np.random.Generator | None = None) -> AlphaVectors:
    """Perseus on ``beliefs`` (default: :func:`belief_points` of ``n_beliefs``; with ``corners``,
    the point masses of the non-terminal states and as many reached beliefs as make
    ``n_beliefs``) until no belief's value rises by more than ``tol`` in a stage, or
    ``max_stages``; ``batch`` beliefs are backed up at a time. Each of ``rounds − 1`` further
    rounds adds up to ``n_beliefs`` beliefs that the policy so far meets (ε = 0.2) and goes on
    from its vectors, so that the set also holds the beliefs that policy reaches (whether that
    helps depends on the problem: see the navigation guide's measurements)."""
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if beliefs is not None:
        if corners:
            raise ValueError("give beliefs or corners=True, not both: the corners are part of the set pbvi builds")
        B = np.asarray(beliefs, dtype=np.float64)
    elif corners:
        C = np.eye(model.n_states)[~model.terminal]
        if n_beliefs <= len(C):
            raise ValueError(f"n_beliefs must be > {len(C)} with corners=True (the point masses of the "
                             f"{len(C)} non-terminal states, and at least one reached belief), got {n_beliefs}")
        B = np.vstack([belief_points(model, n_beliefs - len(C), seed=rng, known=C), C])
    else:
        B = belief_points(model, n_beliefs, seed=rng)
    if B.ndim != 2 or B.shape[1] != model.n_states or len(B) < 1:
        raise ValueError(f"beliefs must be (n, S) = (n, {model.n_states}) with n >= 1, got shape {B.shape}")
    g = model.gamma
    low = model.R.min() / (1.0 - g) if g < 1.0 else model.R.min()
    V = np.full((1, model.n_states), low)
    acts = np.zeros(1, dtype=np.int64)
    stages = 0
    for r in range(rounds):
        if r:
            more = belief_points(model, n_beliefs, seed=rng, policy=AlphaVectors(V, acts).action, known=B)
            if not len(more):
                break
            B = np.vstack([B, more])
        V, acts, ran, converged = _perseus(B, V, acts, model, rng, max_stages=max_stages, tol=tol, batch=batch)
        stages += ran
    return AlphaVectors(V, acts, stages, converged)


def _perseus(B: np.ndarray, V: np.ndarray, acts: np.ndarray, model: POMDP, rng: np.random.Generator, *,
             max_stages: int, tol: float, batch: int) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """Perseus' stages on the beliefs ``B`` from the vectors ``V`` (and their actions):
    ``(V, actions, stages run, converged)``."""
    values = B @ V.T
    for stage in range(1, max_stages + 1):
        old = values.max(axis=1)  # V(b) for each belief of the set
        new_V: list[np.ndarray] = []
        new_a: list[np.ndarray] = []
        best = np.full(len(B), -np.inf)  # V'(b) so far this stage
        done = np.zeros(len(B), dtype=bool)
        todo = np.arange(len(B))
        slack = 1e-12 * (1.0 + np.abs(old))
        while len(todo):
            # a few beliefs at a time, backed up together: the randomised order of Perseus, with
            # numpy's work in batches rather than one small contraction per belief
            pick = rng.choice(todo, size=min(batch, len(todo)), replace=False)
            alphas, a = _backup(B[pick], V, model)
            worse = np.einsum("ks,ks->k", alphas, B[pick]) < old[pick]
            if worse.any():  # no better than before there: keep the old best vector
                k = np.argmax(B[pick[worse]] @ V.T, axis=1)
                alphas[worse], a[worse] = V[k], acts[k]
            new_V.append(alphas)
            new_a.append(a)
            best = np.maximum(best, (B @ alphas.T).max(axis=1))
            done[pick] = True  # backed up: V'(b) >= V(b), whatever the last bit of a dot product says
            todo = np.nonzero(~done & (best < old - slack))[0]
        V, acts = np.concatenate(new_V), np.concatenate(new_a)
        # keep only the vectors that are the best at some belief of the set: V is unchanged on the
        # set, and every later backup costs in proportion to the vectors kept
        keep = np.unique(np.argmax(B @ V.T, axis=1))
        V, acts = V[keep], acts[keep]
        values = B @ V.T
        if np.max(values.max(axis=1) - old) <= tol:
            return V, acts, stage, True
    return V, acts, max_stages, False


def _backup(Bs: np.ndarray, V: np.ndarray, model: POMDP) -> tuple[np.ndarray, np.ndarray]:
    """The point-based backup at each belief of ``Bs`` (m, S) (see the module docstring):
    ``(α (m, S), their actions (m,))``. P_{a,z} = T_a diag(O_a[:, z]) is never formed: b P_{a,z} is
    (b T_a) ∘ O_a[:, z], and Σ_z P_{a,z} α_z is T_a (Σ_z O_a[:, z] ∘ α_z)."""
    T, O, g = model.T, model.O, model.gamma
    pred = np.einsum("bs,ast->bat", Bs, T)  # b T_a: (m, A, S')
    W = pred[:, :, None, :] * np.transpose(O, (0, 2, 1))[None]  # b P_{a,z} / γ: (m, A, Z, S')
    k = np.argmax(W @ V.T, axis=3)  # the best vector for each (b, a, z)
    inner = np.einsum("azt,bazt->bat", np.transpose(O, (0, 2, 1)), V[k])  # Σ_z O_a[:, z] ∘ α_k(a,z): (m, A, S')
    alphas = model.R + g * np.einsum("ast,bat->bas", T, inner)  # (m, A, S)
    a = np.argmax(np.einsum("bas,bs->ba", alphas, Bs), axis=1)
    return alphas[np.arange(len(Bs)), a], a
