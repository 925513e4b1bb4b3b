"""Tabular POMDPs: the model, the belief filter, and simulation.

A POMDP has states s, actions a and observations z, with

    T[a, s, s'] = p(s' | s, a)      O[a, s', z] = p(z | s', a)      R[a, s] = E[r | s, a]

a discount γ and a start belief. The belief filter is the HMM's forward step with the
action's transition matrix:

    b'(s') ∝ O[a, s', z] Σ_s b(s) T[a, s, s'],      p(z | b, a) = Σ_s' O[a, s', z] (b T_a)(s')

States in ``terminal`` end an episode on arrival (the maze's goal): the filter of a run that
goes on then conditions on not having arrived (:meth:`POMDP.condition`).

Recommended use::

    from learning.pomdp import POMDP, read_pomdp
    model = read_pomdp("models/pomdp/tiger.pomdp")        # Cassandra's .POMDP format
    b, pz = model.update(model.start, a=0, z=1)           # one filter step
    returns = model.simulate(policy, episodes=1000, horizon=100, seed=0)

Solvers on the model: :mod:`learning.pbvi` (point-based value iteration with alpha
vectors); policies on a belief: :mod:`learning.belief_policies` (QMDP, most likely state,
voting, the dual with one step of information gain, PBVI's).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

#: rows of T and O must sum to 1 within this much
ROW_TOLERANCE = 1e-6


def _names(names, n: int, kind: str) -> tuple[str, ...]:
    if names is None:
        return tuple(str(i) for i in range(n))
    names = tuple(map(str, names))
    if len(names) != n:
        raise ValueError(f"{kind}: {len(names)} names for {n} {kind}")
    if len(set(names)) != n:
        raise ValueError(f"{kind}: a name is given twice")
    return names


@dataclass(frozen=True)
class POMDP:
    """A tabular POMDP (see the module docstring). Arrays are checked and made read-only."""

    T: np.ndarray  # (A, S, S)
    O: np.ndarray  # (A, S, Z)
    R: np.ndarray  # (A, S) expected immediate reward
    gamma: float
    start: np.ndarray  # (S,)
    states: tuple[str, ...] | None = None
    actions: tuple[str, ...] | None = None
    observations: tuple[str, ...] | None = None
    terminal: np.ndarray | None = None  # (S,) bool: arriving there ends the episode
    name: str = "pomdp"
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        T, O, R = (np.array(x, dtype=np.float64) for x in (self.T, self.O, self.R))
        if T.ndim != 3 or T.shape[1] != T.shape[2] or 0 in T.shape:
            raise ValueError(f"T must be (A, S, S) with A, S >= 1, got shape {T.shape}")
        A, S, _ = T.shape
        if O.ndim != 3 or O.shape[:2] != (A, S) or O.shape[2] < 1:
            raise ValueError(f"O must be (A, S, Z) = ({A}, {S}, Z) with Z >= 1, got shape {O.shape}")
        if R.shape != (A, S):
            raise ValueError(f"R must be (A, S) = ({A}, {S}), got shape {R.shape}")
        for name, M in (("T", T), ("O", O)):
            if not np.all(np.isfinite(M)) or (M < 0).any():
                raise ValueError(f"{name} must hold probabilities (finite, >= 0)")
            sums = M.sum(axis=2)
            bad = np.argwhere(np.abs(sums - 1.0) > ROW_TOLERANCE)
            if len(bad):
                a, s = map(int, bad[0])
                raise ValueError(f"{name}[{a}, {s}, :] sums to {sums[a, s]:.10g}, not 1")
        if not np.all(np.isfinite(R)):
            raise ValueError("R must be finite")
        if not 0.0 <= float(self.gamma) <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {self.gamma!r}")
        b0 = np.array(self.start, dtype=np.float64)
        if b0.shape != (S,) or (b0 < 0).any() or abs(b0.sum() - 1.0) > ROW_TOLERANCE:
            raise ValueError(f"start must be a probability vector over the {S} states")
        term = np.zeros(S, dtype=bool) if self.terminal is None else np.array(self.terminal, dtype=bool)
        if term.shape != (S,):
            raise ValueError(f"terminal must be (S,) = ({S},), got shape {term.shape}")
        for arr in (T, O, R, b0, term):
            arr.setflags(write=False)
        set_ = object.__setattr__
        set_(self, "T", T)
        set_(self, "O", O)
        set_(self, "R", R)
        set_(self, "start", b0)
        set_(self, "terminal", term)
        set_(self, "gamma", float(self.gamma))
        set_(self, "states", _names(self.states, S, "states"))
        set_(self, "actions", _names(self.actions, A, "actions"))
        set_(self, "observations", _names(self.observations, O.shape[2], "observations"))

    @property
    def n_states(self) -> int:
        return self.T.shape[1]

    @property
    def n_actions(self) -> int:
        return self.T.shape[0]

    @property
    def n_observations(self) -> int:
        return self.O.shape[2]

    # -- the belief filter ---------------------------------------------------------------------
    def predict(self, b: np.ndarray, a: int) -> np.ndarray:
        """b T_a: where the state is after action ``a``, before its observation."""
        return b @ self.T[a]

    def update(self, b: np.ndarray, a: int, z: int) -> tuple[np.ndarray, float]:
        """``(b', p(z | b, a))``: the forward step (see the module docstring). An observation that
        no state allows leaves the predicted belief, with p = 0 (as the HMM refuses to invent one)."""
        pred = b @ self.T[a]
        post = pred * self.O[a, :, z]
        pz = float(post.sum())
        if pz <= 0.0:
            return pred, 0.0
        return post / pz, pz

    def condition(self, b: np.ndarray) -> np.ndarray:
        """The belief given that the episode goes on: no mass on the terminal states."""
        if not self.terminal.any():
            return b
        kept = np.where(self.terminal, 0.0, b)
        total = kept.sum()
        return kept / total if total > 0 else b

    def observation_probs(self, b: np.ndarray, a: int) -> np.ndarray:
        """p(z | b, a) for every z, shape (Z,)."""
        return (b @ self.T[a]) @ self.O[a]

    # -- simulation -----------------------------------------------------------------------------
    def simulate(self, policy: Callable[[np.ndarray], int], *, episodes: int, horizon: int,
                 seed: int | np.random.Generator | None = None) -> np.ndarray:
        """The discounted return of each of ``episodes`` runs of ``policy(belief) -> action`` from a
        state drawn from the start belief, the policy fed the filtered belief; a run ends after
        ``horizon`` steps or on reaching a terminal state."""
        if episodes < 1 or horizon < 1:
            raise ValueError(f"episodes and horizon must be >= 1, got {episodes} and {horizon}")
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        S, Z = self.n_states, self.n_observations
        out = np.empty(episodes)
        for e in range(episodes):
            s = int(rng.choice(S, p=self.start))
            b = self.start.copy()
            total, disc = 0.0, 1.0
            for _ in range(horizon):
                a = int(policy(b))
                total += disc * self.R[a, s]
                disc *= self.gamma
                s = int(rng.choice(S, p=self.T[a, s]))
                z = int(rng.choice(Z, p=self.O[a, s]))
                b, _ = self.update(b, a, z)
                if self.terminal[s]:
                    break
            out[e] = total
        return out


def entropy(b: np.ndarray) -> float:
    """H(b) = −Σ b log b (nats), 0 log 0 = 0."""
    p = b[b > 0]
    return float(-(p * np.log(p)).sum())


def normalised_entropy(b: np.ndarray) -> float:
    """H(b) / log S: 0 for a point mass, 1 for the uniform belief."""
    return entropy(b) / math.log(len(b)) if len(b) > 1 else 0.0


def expected_entropy(model: POMDP, b: np.ndarray) -> np.ndarray:
    """E_z[H(b'_{a,z})] for every action, shape (A,): the belief's expected entropy one step on
    (its information gain is H(b T_a) − this)."""
    out = np.empty(model.n_actions)
    for a in range(model.n_actions):
        pred = b @ model.T[a]
        joint = pred[:, None] * model.O[a]  # (S, Z): p(s', z)
        pz = joint.sum(axis=0)
        seen = pz > 0
        post = joint[:, seen] / pz[seen]
        with np.errstate(divide="ignore", invalid="ignore"):
            h = -np.where(post > 0, post * np.log(post), 0.0).sum(axis=0)
        out[a] = float(pz[seen] @ h)
    return out


def hypotheses(b: np.ndarray, mass: float = 0.99, most: int = 32) -> np.ndarray:
    """The likeliest states that together hold ``mass`` of ``b`` (at most ``most`` of them),
    likeliest first."""
    if not 0.0 < mass <= 1.0:
        raise ValueError(f"mass must be in (0, 1], got {mass}")
    if most < 1:
        raise ValueError(f"most must be >= 1, got {most}")
    order = np.argsort(-b, kind="stable")
    k = int(np.searchsorted(np.cumsum(b[order]), mass * float(b.sum()))) + 1
    return order[:min(k, most)]


def telling_path(model: POMDP, states, actions, depth: int = 16) -> list[int] | None:
    """The shortest sequence of ``actions`` after which the ``states`` — hypotheses of where
    one is — would not all see the same observation, each following its most likely
    transition and seeing its most likely observation: the moves that tell look-alike places
    apart, when no single move does (the one-step information gain ties at zero among them).
    Breadth-first over the hypotheses' joint states, up to ``depth`` actions (an observation
    comes after an action, so hypotheses are compared after each); None if no sequence of at
    most ``depth`` actions tells them apart.

    Example: on a 1×4 corridor whose two middle cells look alike, "east" tells them apart
    only if the cell beyond one of them differs from the cell beyond the other."""
    states = tuple(int(s) for s in states)
    if depth < 0:
        raise ValueError(f"depth must be >= 0, got {depth}")
    nxt = model.T.argmax(axis=2)  # (A, S): the likeliest next state
    seen_as = model.O.argmax(axis=2)  # (A, S'): the likeliest observation there
    actions = [int(a) for a in actions]
    frontier = [(states, [])]
    visited = {states}
    for _ in range(depth):
        later = []
        for joint, path in frontier:
            for a in actions:
                after = tuple(int(nxt[a, s]) for s in joint)
                if len({int(seen_as[a, s]) for s in after}) > 1:
                    return path + [a]
                if after not in visited:
                    visited.add(after)
                    later.append((after, path + [a]))
        frontier = later
    return None


def mdp_q(model: POMDP) -> np.ndarray:
    """Q(s, a) of the fully observed model by value iteration (:mod:`learning.planning`): the
    table QMDP and the other belief policies act on, and an upper bound on every policy's value."""
    from .planning import value_iteration
    return value_iteration(np.transpose(model.T, (1, 0, 2)), model.R.T, model.gamma)[1]


#: Maze-v0's actions, in order
MAZE_ACTIONS = ("stay", "north", "east", "south", "west")


def maze_pomdp(layout, *, slip: float, flip: float, gamma: float = 0.95, start: np.ndarray | None = None,
               goal_terminal: bool = True, reward_move: float = -1.0, reward_stay: float = -5.0,
               reward_bump: float = -5.0, reward_goal: float = 100.0) -> POMDP:
    """The maze as a POMDP: states its free cells, actions Maze-v0's five, transitions and rewards
    those of :func:`sim.maze_model.tabular_model` (the goal absorbing and terminal), and
    observations the 4-bit wall symbol misread bit by bit with probability ``flip`` — the grid
    HMM's model (:func:`sim.maze_model.sensor_matrix`). The start belief is uniform over the cells
    that are not goals unless given. With ``goal_terminal=False`` the goal is a cell like any
    other (the HMM's :func:`sim.maze_model.transition_matrix`, for walks that go on)."""
    from sim.layouts import load_layout
    from sim.maze_model import sensor_matrix, tabular_model, transition_matrix

    lay = load_layout(layout)
    P = tabular_model(lay, slip=slip, reward_move=reward_move, reward_stay=reward_stay, reward_bump=reward_bump,
                      reward_goal=reward_goal)
    S, A = lay.n_free, len(MAZE_ACTIONS)
    T, R = np.zeros((A, S, S)), np.zeros((A, S))
    for s, by_action in P.items():
        for a, outcomes in by_action.items():
            for p, s2, r, _ in outcomes:
                T[a, s, s2] += p
                R[a, s] += p * r
    terminal = np.zeros(S, dtype=bool)
    if goal_terminal:
        terminal[[lay.cell_index(c) for c in lay.goals]] = True
    else:
        T = np.stack([transition_matrix(lay, a, slip) for a in range(A)])
    if start is None:
        start = np.where(terminal, 0.0, 1.0)
        start /= start.sum()
    O = np.broadcast_to(sensor_matrix(lay, flip), (A, S, 16))
    symbols = ["".join(ch if z >> i & 1 else "-" for i, ch in enumerate("NESW")) for z in range(16)]
    return POMDP(T, O, R, gamma, start, states=[f"r{r}c{c}" for r, c in lay.free_cells], actions=MAZE_ACTIONS,
                 observations=symbols, terminal=terminal, name=f"maze-{lay.name}")
