"""Eligibility traces: SARSA(λ), Watkins's Q(λ), true online SARSA(λ), and TD(λ) prediction.

Overview
--------
A trace ``e(s, a)`` remembers how recently and how often each pair was visited; every TD
error then updates all pairs in proportion to their trace, so one episode carries the
goal's reward back along the whole path. λ = 0 is the one-step agent, λ → 1 Monte Carlo::

    δ = r + γ Q(s', a') − Q(s, a)          (r − Q(s, a) at a terminal state)
    e(s, a) ← e(s, a) + 1                   accumulating
              1                             replacing
              (1 − α) e(s, a) + 1           dutch
    Q ← Q + α δ e,   then e ← γ λ e

Recommended import::

    from learning import SARSALambda, WatkinsQLambda, TrueOnlineSARSALambda
    agent = SARSALambda(n_states, n_actions, alpha=0.1, gamma=0.99, lam=0.9, trace="replacing",
                        policy=EpsilonGreedy(0.1), seed=0)

They are :class:`~learning.agents.TabularAgent`\\ s: ``train``, ``evaluate``, saving and the
recorder work as for the one-step agents. Traces start empty with every episode and end at
a terminal state; a time-limit cut (``truncated``) bootstraps as the one-step agents do.

Traces are sparse: only the visited pairs are updated, and a trace that decays below
``threshold`` (default 1e-12: at γλ = 0.9 a pair visited 260 steps ago) is dropped, so the
cost per step follows the live pairs, not the table's size.

For prediction, :class:`TDLambda` (accumulating or replacing traces) and
:class:`TrueOnlineTDLambda` learn state values of the policy that generates the data.
"""

from __future__ import annotations

import numpy as np

from .agents import TabularAgent

TRACES = ("accumulating", "replacing", "dutch")
#: Steps between two sweeps that drop negligible traces: the sweep costs more than the decay.
PRUNE_EVERY = 16


class _SparseTraces:
    """Live pairs and their traces, compact arrays; ``pos`` maps a flat pair index to its slot."""

    def __init__(self, size: int):
        self.pos = np.full(size, -1)  # -1: no slot; numpy 2 makes an int fill int64 on every platform
        self.idx = np.zeros(size, dtype=np.int64)
        self.val = np.zeros(size)
        self.n = 0

    def clear(self) -> None:
        self.pos[self.idx[:self.n]] = -1
        self.n = 0

    def slot(self, i: int) -> int:
        j = int(self.pos[i])
        if j < 0:
            j = self.n
            self.pos[i], self.idx[j], self.val[j] = j, i, 0.0
            self.n += 1
        return j

    def prune(self, threshold: float) -> None:
        """Drop the pairs whose trace fell below ``threshold`` (every kind of trace here is > 0)."""
        n = self.n
        v = self.val[:n]
        keep = v >= threshold
        if not keep.all():
            self.pos[self.idx[:n][~keep]] = -1
            k = int(keep.sum())
            self.idx[:k], self.val[:k] = self.idx[:n][keep], v[keep]
            self.pos[self.idx[:k]] = np.arange(k)
            self.n = k


class _LambdaAgent(TabularAgent):
    def __init__(self, n_states: int, n_actions: int, *, alpha: float = 0.1, gamma: float = 0.99,
                 lam: float = 0.9, trace: str = "replacing", policy=None, q_init: float = 0.0,
                 seed=None, threshold: float = 1e-12):
        super().__init__(n_states, n_actions, alpha=alpha, gamma=gamma, policy=policy, q_init=q_init, seed=seed)
        if not (isinstance(lam, (int, float)) and 0.0 <= lam <= 1.0):
            raise ValueError(f"lam must be in [0, 1], got {lam!r}")
        if trace not in self.traces:
            raise ValueError(f"trace must be one of {', '.join(self.traces)} for {self.algorithm}, got {trace!r}")
        if not (isinstance(threshold, (int, float)) and 0.0 <= threshold < 1.0):
            raise ValueError(f"threshold must be in [0, 1), got {threshold!r}")
        self.lam, self.trace, self.threshold = float(lam), trace, float(threshold)
        self._e = _SparseTraces(self.n_states * self.n_actions)
        self._since_prune = 0
        self._qf = self.q.ravel()  # a flat view: the live pairs' indexes address it

    traces = TRACES

    def hyperparameters(self) -> dict:
        hp = super().hyperparameters()
        del hp["omega"]  # traces use a constant alpha
        return {**hp, "lam": self.lam, "trace": self.trace, "threshold": self.threshold}

    def _restore(self, arrays, meta: dict) -> None:
        super()._restore(arrays, meta)
        self._qf = self.q.ravel()

    def begin_episode(self) -> None:
        super().begin_episode()
        self._e.clear()

    def _visit(self, s: int, a: int) -> None:
        e = self._e
        j = e.slot(s * self.n_actions + a)
        if self.trace == "accumulating":
            e.val[j] += 1.0
        elif self.trace == "replacing":
            e.val[j] = 1.0
        else:
            e.val[j] = (1.0 - self.alpha) * e.val[j] + 1.0

    def _backup(self, delta: float, decay: float) -> None:
        """Q ← Q + α δ e over the live pairs, then e ← decay · e; every ``PRUNE_EVERY`` steps the
        pairs below threshold are dropped (they go on decaying until then)."""
        e = self._e
        n = e.n
        val = e.val[:n]
        self._qf[e.idx[:n]] += (self.alpha * delta) * val
        if decay == 0.0:
            e.clear()
            return
        val *= decay
        self._since_prune += 1
        if self._since_prune >= PRUNE_EVERY:
            self._since_prune = 0
            e.prune(self.threshold)


class SARSALambda(_LambdaAgent):
    """SARSA(λ): on-policy TD control with traces; target r + γ Q(s', a')."""

    algorithm = "sarsa-lambda"

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        q = self.q
        target = r if terminated else r + self.gamma * q[s2, a2]
        delta = target - q[s, a]
        self._visit(s, a)
        self._backup(delta, 0.0 if terminated else self.gamma * self.lam)


class WatkinsQLambda(_LambdaAgent):
    """Watkins's Q(λ): off-policy, target r + γ max_b Q(s', b); the traces are cut to zero
    whenever the next action a' is not greedy, since from there on the return no longer
    follows the greedy policy that Q estimates. An action tied for the maximum counts as
    greedy (any of them is an argmax)."""

    algorithm = "q-lambda"

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        q = self.q
        if terminated:
            target, greedy = r, False
        else:
            best = self._max(s2, mask)
            target = r + self.gamma * best
            greedy = a2 is not None and q[s2, a2] == best  # judged on Q before this update
        delta = target - q[s, a]
        self._visit(s, a)
        self._backup(delta, self.gamma * self.lam if greedy else 0.0)


class TrueOnlineSARSALambda(_LambdaAgent):
    """True online SARSA(λ) (van Seijen et al., 2016), tabular: dutch traces and a correction
    that makes the online updates equal the online λ-return algorithm's::

        δ = r + γ Q(s', a') − Q(s, a)
        e ← γλ e + (1 − α γ λ e(s, a)) 1_(s,a)
        Q ← Q + α (δ + Q(s, a) − Q_old) e − α (Q(s, a) − Q_old) 1_(s,a);   Q_old ← Q(s', a')
    """

    algorithm = "true-online-sarsa"
    traces = ("dutch",)

    def __init__(self, *args, trace: str = "dutch", **kwargs):
        super().__init__(*args, trace=trace, **kwargs)
        self._q_old = 0.0

    def begin_episode(self) -> None:
        super().begin_episode()
        self._q_old = 0.0

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        q, e = self.q, self._e
        q_sa = float(q[s, a])
        q_next = 0.0 if terminated else float(q[s2, a2])
        delta = r + self.gamma * q_next - q_sa
        gl = self.gamma * self.lam
        j = e.slot(s * self.n_actions + a)
        old = e.val[j]
        e.val[:e.n] *= gl
        e.val[j] += 1.0 - self.alpha * gl * old
        n = e.n
        self._qf[e.idx[:n]] += (self.alpha * (delta + q_sa - self._q_old)) * e.val[:n]
        q[s, a] -= self.alpha * (q_sa - self._q_old)
        self._q_old = q_next
        self._since_prune += 1
        if terminated:
            e.clear()
        elif self._since_prune >= PRUNE_EVERY:
            self._since_prune = 0
            e.prune(self.threshold)


# -- prediction -------------------------------------------------------------------------------
class TDLambda:
    """TD(λ) policy evaluation with accumulating or replacing traces (online, per step)::

        δ = r + γ V(s') − V(s);   e(s) ← e(s) + 1  (or 1);   V ← V + α δ e;   e ← γ λ e
    """

    def __init__(self, n_states: int, *, alpha: float, gamma: float, lam: float, trace: str = "accumulating",
                 v_init: float = 0.0):
        if trace not in ("accumulating", "replacing"):
            raise ValueError(f"trace must be accumulating or replacing, got {trace!r}")
        if int(n_states) < 1:
            raise ValueError(f"n_states must be >= 1, got {n_states!r}")
        if not 0.0 <= lam <= 1.0 or not 0.0 <= alpha <= 1.0 or not 0.0 <= gamma <= 1.0:
            raise ValueError(f"alpha, gamma and lam must be in [0, 1], got {alpha}, {gamma}, {lam}")
        self.alpha, self.gamma, self.lam, self.trace = float(alpha), float(gamma), float(lam), trace
        self.v = np.full(int(n_states), float(v_init))
        self.e = np.zeros(int(n_states))

    def begin_episode(self) -> None:
        self.e[:] = 0.0

    def update(self, s: int, r: float, s2: int, terminated: bool) -> None:
        v = self.v
        delta = r + (0.0 if terminated else self.gamma * v[s2]) - v[s]
        if self.trace == "accumulating":
            self.e[s] += 1.0
        else:
            self.e[s] = 1.0
        v += self.alpha * delta * self.e
        self.e *= self.gamma * self.lam


class TrueOnlineTDLambda(TDLambda):
    """True online TD(λ) (van Seijen & Sutton, 2014), tabular: its values after every step equal
    the online λ-return algorithm's::

        δ = r + γ V(s') − V(s);   e ← γλ e + (1 − α γ λ e(s)) 1_s
        V ← V + α (δ + V(s) − V_old) e − α (V(s) − V_old) 1_s;   V_old ← V(s')
    """

    def __init__(self, n_states: int, *, alpha: float, gamma: float, lam: float, v_init: float = 0.0):
        super().__init__(n_states, alpha=alpha, gamma=gamma, lam=lam, v_init=v_init)  # update keeps its own trace: the kind is never read
        self.v_old = 0.0

    def begin_episode(self) -> None:
        super().begin_episode()
        self.v_old = 0.0

    def update(self, s: int, r: float, s2: int, terminated: bool) -> None:
        v, e = self.v, self.e
        v_s = float(v[s])
        v_next = 0.0 if terminated else float(v[s2])
        delta = r + self.gamma * v_next - v_s
        gl = self.gamma * self.lam
        old = e[s]
        e *= gl
        e[s] += 1.0 - self.alpha * gl * old
        v += self.alpha * (delta + v_s - self.v_old) * e
        v[s] -= self.alpha * (v_s - self.v_old)
        self.v_old = v_next


LAMBDA_AGENTS = {cls.algorithm: cls for cls in (SARSALambda, WatkinsQLambda, TrueOnlineSARSALambda)}
