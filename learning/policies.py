"""Action selection for tabular agents: greedy, ε-greedy and softmax, with schedules.

Overview
--------
A policy maps one row of a Q-table to an action. Every policy has the same two
calls::

    p = policy.probs(q_row, mask=None)          # the action distribution, shape (n_actions,)
    a = policy.select(q_row, u, mask=None)      # an action from one uniform draw u ∈ [0, 1)

``select`` takes its randomness as an argument so the caller owns the
``numpy.random.Generator`` (no global random state). ``mask`` is an int/bool
array marking allowed actions (``info["action_mask"]``, as gymnasium's Taxi
gives it); masked-out actions get probability 0.

- :class:`Greedy` — argmax, ties broken uniformly at random;
- :class:`EpsilonGreedy` — uniform with probability ε, else greedy:
  P(greedy a) = 1 − ε + ε/|A|;
- :class:`Softmax` — P(a) = exp(Q(a)/τ) / Σ_b exp(Q(b)/τ), computed as
  exp((Q(a) − max Q)/τ), which cannot overflow for any finite Q and any τ > 0.

ε and τ take a schedule, advanced once per episode with ``policy.set_episode(k)``:
:class:`Constant`, :class:`Linear`, :class:`Exponential`.

Recommended import::

    from learning.policies import EpsilonGreedy, Linear
    policy = EpsilonGreedy(Linear(1.0, 0.05, episodes=300))
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


# -- schedules ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Constant:
    """v_k = value."""

    value: float

    def __call__(self, k: int) -> float:
        return self.value

    def endpoints(self) -> tuple[float, ...]:
        return (self.value,)


@dataclass(frozen=True)
class Linear:
    """v_k = start + (end − start)·min(k / episodes, 1): a straight line, then flat at ``end``."""

    start: float
    end: float
    episodes: int

    def __post_init__(self):
        if self.episodes < 1:
            raise ValueError(f"Linear schedule: episodes must be >= 1, got {self.episodes}")

    def __call__(self, k: int) -> float:
        return self.start + (self.end - self.start) * min(k / self.episodes, 1.0)

    def endpoints(self) -> tuple[float, ...]:
        return (self.start, self.end)


@dataclass(frozen=True)
class Exponential:
    """v_k = end + (start − end)·rate^k, with 0 < rate ≤ 1."""

    start: float
    end: float
    rate: float

    def __post_init__(self):
        if not 0.0 < self.rate <= 1.0:
            raise ValueError(f"Exponential schedule: rate must be in (0, 1], got {self.rate}")

    def __call__(self, k: int) -> float:
        return self.end + (self.start - self.end) * self.rate**k

    def endpoints(self) -> tuple[float, ...]:
        return (self.start, self.end)


Schedule = Constant | Linear | Exponential


def as_schedule(value: float | Schedule, name: str, low: float, high: float, low_open: bool = False) -> Schedule:
    """``value`` as a schedule whose values all lie in the parameter's range (``ValueError`` otherwise)."""
    sched = value if isinstance(value, (Constant, Linear, Exponential)) else Constant(float(value))
    for v in sched.endpoints():
        ok = (low < v if low_open else low <= v) and v <= high and math.isfinite(v)
        if not ok:
            lo = "(" if low_open else "["
            hi = "inf)" if high == math.inf else f"{high}]"
            raise ValueError(f"{name} must be in {lo}{low}, {hi}, got {v!r}")
    return sched


def schedule_to_dict(s: Schedule) -> dict:
    return {"type": type(s).__name__, **s.__dict__}


def schedule_from_dict(d: dict) -> Schedule:
    kinds = {"Constant": Constant, "Linear": Linear, "Exponential": Exponential}
    d = dict(d)
    return kinds[d.pop("type")](**d)


# -- policies ----------------------------------------------------------------------------------
_NO_VALUES = "q_row must hold at least one action value, got none"


class DivergedError(ValueError):
    """The action values are NaN: the value estimate diverged (too large a step size)."""


_NAN = "the action values are NaN: the value estimate diverged (a smaller alpha keeps it finite)"


def _allowed(n: int, mask) -> list[int]:
    out = list(range(n)) if mask is None else [i for i in range(n) if mask[i]]
    if not out:  # no distribution over no actions
        raise ValueError(_NO_VALUES if n == 0 else "action_mask allows no action")
    return out


def greedy_action(row: list[float], u: float, mask=None) -> int:
    """argmax of ``row`` over allowed actions; ``u`` ∈ [0, 1) picks among ties uniformly."""
    if mask is None:
        try:  # free on the hot path; max() of nothing would only say "empty sequence"
            best = max(row)
        except ValueError:
            raise ValueError("row must hold at least one action value, got none") from None
        total = sum(row)  # NaN if any value is, or if +inf meets -inf: diverged either way
        ties = [i for i, v in enumerate(row) if v == best]
    else:
        allowed = [i for i, m in enumerate(mask) if m]
        if not allowed:
            raise ValueError("action_mask allows no action")
        best = max(row[i] for i in allowed)
        total = sum(row[i] for i in allowed)  # a masked action's value is never read
        ties = [i for i in allowed if row[i] == best]
    if total != total:  # max() skips a NaN that is not first, so the sum is checked
        raise DivergedError(_NAN)
    return ties[int(u * len(ties))]  # a single best: int(u) = 0 for u in [0, 1)


class Policy:
    """Base: holds a schedule for its parameter; ``value`` is the one in force."""

    param: str | None = None

    def __init__(self, schedule: Schedule | None = None):
        self.schedule = schedule
        self.value = schedule(0) if schedule is not None else math.nan

    def set_episode(self, k: int) -> None:
        if self.schedule is not None:
            self.value = self.schedule(k)

    def to_dict(self) -> dict:
        return {"type": type(self).__name__,
                **({self.param: schedule_to_dict(self.schedule)} if self.schedule is not None else {})}


class Greedy(Policy):
    """Always the best action; ties broken at random."""

    def __init__(self):
        super().__init__(None)

    def probs(self, q_row, mask=None) -> np.ndarray:
        q = np.asarray(q_row)  # compared only: any numeric dtype gives the same ties
        allowed = np.asarray(_allowed(len(q), mask))
        best = q[allowed].max()
        p = np.zeros(len(q))
        ties = allowed[q[allowed] == best]
        p[ties] = 1.0 / len(ties)
        return p

    def select(self, q_row, u: float, mask=None) -> int:
        return greedy_action(list(q_row), u, mask)


class EpsilonGreedy(Policy):
    """With probability ε a uniformly random (allowed) action, otherwise the greedy one."""

    param = "epsilon"

    def __init__(self, epsilon: float | Schedule = 0.1):
        super().__init__(as_schedule(epsilon, "epsilon", 0.0, 1.0))

    @property
    def epsilon(self) -> float:
        return self.value

    def probs(self, q_row, mask=None) -> np.ndarray:
        n = len(q_row)
        allowed = _allowed(n, mask)
        p = np.zeros(n)
        p[allowed] = self.value / len(allowed)
        return p + (1.0 - self.value) * Greedy().probs(q_row, mask)

    def select(self, q_row, u: float, mask=None) -> int:
        eps = self.value
        if u < eps:  # one uniform draw does both jobs: explore, and which action
            allowed = _allowed(len(q_row), mask)  # refuses no actions, as greedy_action would
            return allowed[int(u / eps * len(allowed))]
        return greedy_action(list(q_row), (u - eps) / (1.0 - eps), mask)


class Softmax(Policy):
    """Boltzmann exploration: P(a) ∝ exp(Q(a)/τ); τ → 0 is greedy, τ → ∞ uniform."""

    param = "tau"

    def __init__(self, tau: float | Schedule = 1.0):
        super().__init__(as_schedule(tau, "tau", 0.0, math.inf, low_open=True))

    @property
    def tau(self) -> float:
        return self.value

    def probs(self, q_row, mask=None) -> np.ndarray:
        q = np.asarray(q_row, dtype=float)
        allowed = np.zeros(len(q), dtype=bool)
        allowed[_allowed(len(q), mask)] = True
        z = np.where(allowed, q, -np.inf)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            d = z - z[allowed].max()  # ≤ 0: exp cannot overflow; the max gives exp(0) = 1
            # a huge gap may round to -inf (exp gives 0, as it should); a τ decayed into the
            # subnormals may round to 0, where the best actions must still get exp(0), not 0/0
            z = np.where(d == 0.0, 0.0, d / self.value)
        p = np.exp(z)
        return p / p.sum()

    def select(self, q_row, u: float, mask=None) -> int:
        p = self.probs(q_row, mask)
        total = p.sum()
        if total != total:  # NaN: the CDF would pick action 0 whatever the values
            raise DivergedError(_NAN)
        k = int(np.searchsorted(np.cumsum(p), u * total, side="right"))
        return _clamp_allowed(k, p)


def _clamp_allowed(k: int, p: np.ndarray) -> int:
    k = min(k, len(p) - 1)
    while p[k] == 0.0:  # rounding at the top end of the CDF: step back to an allowed action
        k -= 1
    return k


def policy_from_dict(d: dict) -> Policy:
    kinds = {"Greedy": Greedy, "EpsilonGreedy": EpsilonGreedy, "Softmax": Softmax}
    d = dict(d)
    cls = kinds[d.pop("type")]
    return cls(*(schedule_from_dict(v) for v in d.values()))
