"""Linear control on active binary features (tile coding): semi-gradient TD with eligibility traces.

The observation is the list of a state's active feature indices F(s), one per tiling
(:class:`sim.tiles.TileObservation`), and

    Q(s, a) = Σ_{i ∈ F(s)} w[i, a]

Each agent's ``alpha`` is the step of the whole estimate, as in Sutton & Barto §9.5.4 and
§10.1: every active weight moves by α/n for n tilings, so that a state's own value moves by
about α of its error. The one-step targets are those of :mod:`learning.agents` (δ the TD
error, α/n the weight step):

    SARSA           δ = r + γ Q(s', a') − Q(s, a)        w[F(s), a] += α/n δ
    Q-learning      δ = r + γ max_b Q(s', b) − Q(s, a)
    Expected SARSA  δ = r + γ Σ_b π(b | s') Q(s', b) − Q(s, a)

SARSA(λ) keeps a trace z of every weight: z ← γλ z, then z[F(s), a] = 1 (replacing) or += 1
(accumulating), and w += α/n δ z. True online SARSA(λ) (van Seijen et al., 2016; the book's
§12.8) is the exact online λ-return algorithm for linear features x = x(s, a):

    δ = r + γ Q' − Q,   z ← γλ z + (1 − α γ λ zᵀx) x,   w ← w + α (δ + Q − Q_old) z − α (Q − Q_old) x

A feature that two tilings share (a full hash table's collision) is in F(s) twice: it counts
twice in Q and, Q's gradient being x, its weight moves twice (and its trace grows twice when
accumulating). Traces start at zero each episode and a terminal state's values are 0. With
one tiling over a grid, linear SARSA is tabular SARSA on that grid, bit for bit (tested). All
randomness is the agent's own Generator, drawn exactly as the tabular agents draw it.

    from learning.linear import LinearSARSALambda
    agent = LinearSARSALambda(coder.n_features, 3, n_tilings=8, alpha=0.5, gamma=1.0, lam=0.9,
                              policy=Greedy(), seed=0)
"""

from __future__ import annotations

import numpy as np

from .agents import TabularAgent


class LinearAgent(TabularAgent):
    """Shared machinery: ``q`` holds the weights (n_features × n_actions); a state is the array of
    its active features; ``values(state)`` is Σ of their rows."""

    algorithm = "linear"
    linear = True

    def __init__(self, n_features: int, n_actions: int, *, n_tilings: int, alpha: float = 0.5, gamma: float = 1.0,
                 policy=None, q_init: float = 0.0, seed=None, **kwargs):
        if not (isinstance(n_tilings, (int, np.integer)) and n_tilings >= 1):
            raise ValueError(f"n_tilings must be an integer >= 1, got {n_tilings!r}")
        if not (isinstance(alpha, (int, float)) and 0.0 < alpha <= float(n_tilings)):
            raise ValueError(f"alpha must be in (0, {n_tilings}] (the step of the whole estimate; each of the "
                             f"{n_tilings} active weights moves by alpha/{n_tilings}), got {alpha!r}")
        if kwargs.get("omega") is not None:  # the base would keep it, and the updates never read it
            raise ValueError(f"omega: the linear agents use a constant alpha, got omega={kwargs['omega']!r}")
        # the base checks alpha in (0, 1]: give it the weight step, then keep the step of the estimate
        super().__init__(n_features, n_actions, alpha=min(1.0, float(alpha)), gamma=gamma, policy=policy,
                         q_init=q_init / n_tilings, seed=seed, **kwargs)
        self.alpha, self.n_tilings = float(alpha), int(n_tilings)
        self.step = self.alpha / self.n_tilings  # each active weight's step
        self.q_init = float(q_init)

    def values(self, state) -> np.ndarray:
        return self.q[state].sum(axis=0)

    def _q(self, state, a: int) -> float:
        return float(self.q[state, a].sum())

    def _max(self, state, mask) -> float:
        row = self.values(state).tolist()
        return max(row) if mask is None else max(v for v, m in zip(row, mask) if m)

    def hyperparameters(self) -> dict:
        return {**super().hyperparameters(), "alpha": self.alpha, "q_init": self.q_init, "n_tilings": self.n_tilings}


class LinearSARSA(LinearAgent):
    """Semi-gradient one-step SARSA."""

    algorithm = "linear-sarsa"

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        target = r if terminated else r + self.gamma * self._q(s2, a2)
        np.add.at(self.q, (s, a), self.step * (target - self._q(s, a)))  # a feature active twice moves twice


class LinearQLearning(LinearAgent):
    """Semi-gradient Q-learning."""

    algorithm = "linear-q-learning"

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        target = r if terminated else r + self.gamma * self._max(s2, mask)
        np.add.at(self.q, (s, a), self.step * (target - self._q(s, a)))


class LinearExpectedSARSA(LinearAgent):
    """Semi-gradient Expected SARSA."""

    algorithm = "linear-expected-sarsa"

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        if terminated:
            target = r
        else:
            v = self.values(s2)
            target = r + self.gamma * float(self.policy.probs(v, mask) @ v)
        np.add.at(self.q, (s, a), self.step * (target - self._q(s, a)))


TRACES = ("replacing", "accumulating")


class LinearSARSALambda(LinearAgent):
    """SARSA(λ) with replacing or accumulating traces over the weights."""

    algorithm = "linear-sarsa-lambda"

    def __init__(self, *args, lam: float = 0.9, trace: str = "replacing", **kwargs):
        super().__init__(*args, **kwargs)
        if not 0.0 <= lam <= 1.0:
            raise ValueError(f"lam must be in [0, 1], got {lam!r}")
        if trace not in TRACES:
            raise ValueError(f"trace must be one of {', '.join(TRACES)}, got {trace!r}")
        self.lam, self.trace = float(lam), trace
        self.z = np.zeros_like(self.q)

    def hyperparameters(self):
        return {**super().hyperparameters(), "lam": self.lam, "trace": self.trace}

    def begin_episode(self):
        super().begin_episode()
        self.z[:] = 0.0

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        z = self.z
        z *= self.gamma * self.lam
        if self.trace == "replacing":
            z[s, a] = 1.0
        else:
            np.add.at(z, (s, a), 1.0)  # a feature active twice (hash collisions) counts twice
        target = r if terminated else r + self.gamma * self._q(s2, a2)
        delta = target - self._q(s, a)
        self.q += (self.step * delta) * z
        if terminated or truncated:
            z[:] = 0.0


class LinearTrueOnlineSARSALambda(LinearAgent):
    """True online SARSA(λ) (the module docstring), binary features of the chosen action."""

    algorithm = "linear-true-online-sarsa"

    def __init__(self, *args, lam: float = 0.9, **kwargs):
        super().__init__(*args, **kwargs)
        if not 0.0 <= lam <= 1.0:
            raise ValueError(f"lam must be in [0, 1], got {lam!r}")
        self.lam = float(lam)
        self.z = np.zeros_like(self.q)
        self.q_old = 0.0

    def hyperparameters(self):
        return {**super().hyperparameters(), "lam": self.lam}

    def begin_episode(self):
        super().begin_episode()
        self.z[:] = 0.0
        self.q_old = 0.0

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        al, g, lam, z = self.step, self.gamma, self.lam, self.z
        Q = self._q(s, a)
        Q2 = 0.0 if terminated else self._q(s2, a2)
        delta = r + g * Q2 - Q
        zx = float(z[s, a].sum())  # zᵀx for the x of (s, a): 1 per active feature, 2 if active twice
        z *= g * lam
        np.add.at(z, (s, a), 1.0 - al * g * lam * zx)  # + (1 − αγλ zᵀx) x, a repeated feature twice
        self.q += (al * (delta + Q - self.q_old)) * z
        np.add.at(self.q, (s, a), -al * (Q - self.q_old))
        self.q_old = Q2
        if terminated or truncated:
            z[:] = 0.0
            self.q_old = 0.0


LINEAR_AGENTS = {cls.algorithm: cls for cls in (LinearSARSA, LinearQLearning, LinearExpectedSARSA, LinearSARSALambda,
                                                LinearTrueOnlineSARSALambda)}
#: the tabular algorithm each linear agent generalises (``testbed learn --features tiles:…``)
LINEAR_OF = {"sarsa": "linear-sarsa", "q-learning": "linear-q-learning", "expected-sarsa": "linear-expected-sarsa",
             "sarsa-lambda": "linear-sarsa-lambda", "true-online-sarsa": "linear-true-online-sarsa"}
