"""Policies that act on a belief: a probability vector over the states of a tabular model.

Every policy is ``policy(b) -> action`` with ``policy.values(b)``, its score of each action
(what it maximises), so that a run can record why an action was chosen. ``Q`` is an
``(S, A)`` table of state-action values — value iteration on the underlying MDP
(:mod:`learning.planning`), or a learned agent's table.

- :class:`QMDP` — argmaxₐ Σₛ b(s) Q(s, a): act as if the state became known after one step;
- :class:`MostLikelyState` — the best action of the most likely state (``mls``);
- :class:`Voting` — each state votes for its best action with weight b(s);
- :class:`Dual` — QMDP when the belief's normalised entropy H(b)/log S is below ``threshold``,
  else the move whose next belief has the least expected entropy (one step of exact
  information gain, :func:`learning.pomdp.expected_entropy`);
- :class:`AlphaPolicy` — the action of the best alpha vector (:mod:`learning.pbvi`).

Ties go to the lowest action index. The policies know nothing of how the belief was made
(an HMM's forward filter, a particle filter's mass per cell).

    from learning.belief_policies import QMDP
    policy = QMDP(Q)
    a = policy(b); policy.values(b)
"""

from __future__ import annotations

import numpy as np

from .pbvi import AlphaVectors
from .pomdp import POMDP, expected_entropy, normalised_entropy


def _check_q(Q) -> np.ndarray:
    Q = np.asarray(Q, dtype=np.float64)
    if Q.ndim != 2 or 0 in Q.shape or not np.all(np.isfinite(Q)):
        raise ValueError(f"Q must be a finite (S, A) table with S, A >= 1, got shape {Q.shape}")
    return Q


class BeliefPolicy:
    """``policy(b)`` is the first action of the highest ``values(b)``."""

    name = "policy"

    def values(self, b: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, b: np.ndarray) -> int:
        return int(np.argmax(self.values(b)))


class QMDP(BeliefPolicy):
    """argmaxₐ Σₛ b(s) Q(s, a)."""

    name = "qmdp"

    def __init__(self, Q):
        self.Q = _check_q(Q)

    def values(self, b: np.ndarray) -> np.ndarray:
        return b @ self.Q


class MostLikelyState(BeliefPolicy):
    """Q(argmaxₛ b(s), ·): the belief's mode treated as the state."""

    name = "mls"

    def __init__(self, Q):
        self.Q = _check_q(Q)

    def values(self, b: np.ndarray) -> np.ndarray:
        return self.Q[int(np.argmax(b))]


class Voting(BeliefPolicy):
    """votes(a) = Σₛ b(s) [a is state s's best action]."""

    name = "voting"

    def __init__(self, Q):
        self.Q = _check_q(Q)
        self.best = np.argmax(self.Q, axis=1)

    def values(self, b: np.ndarray) -> np.ndarray:
        return np.bincount(self.best, weights=b, minlength=self.Q.shape[1])


class Dual(BeliefPolicy):
    """QMDP below the entropy ``threshold``, else the move of least expected next entropy.

    ``moves`` are the actions the information step may choose (the maze's four moves: staying
    costs a step and can only re-read the same walls). In the information step ``values`` is
    minus the expected entropy (−inf for actions not among ``moves``)."""

    name = "dual"

    def __init__(self, model: POMDP, Q, *, threshold: float = 0.5, moves=None):
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must be in [0, 1], got {threshold!r}")
        self.model, self.Q, self.threshold = model, _check_q(Q), float(threshold)
        moves = range(model.n_actions) if moves is None else moves
        self.moves = np.zeros(model.n_actions, dtype=bool)
        self.moves[list(moves)] = True
        if not self.moves.any():
            raise ValueError("moves must name at least one action")
        self.informing = False  # whether the last call took the information step

    def values(self, b: np.ndarray) -> np.ndarray:
        self.informing = normalised_entropy(b) >= self.threshold
        if not self.informing:
            return b @ self.Q
        return np.where(self.moves, -expected_entropy(self.model, b), -np.inf)


class AlphaPolicy(BeliefPolicy):
    """The action of the best alpha vector at b; ``values`` are each action's best vector's value."""

    name = "pbvi"

    def __init__(self, alphas: AlphaVectors, n_actions: int):
        self.alphas, self.n_actions = alphas, int(n_actions)

    def values(self, b: np.ndarray) -> np.ndarray:
        return self.alphas.action_values(b, self.n_actions)

    def __call__(self, b: np.ndarray) -> int:
        return self.alphas.action(b)
