"""Tabular agents: Q-learning, SARSA, Expected SARSA, Double Q-learning, Monte Carlo control.

Overview
--------
Every agent is built the same way and keeps its table in ``agent.q``::

    agent = QLearning(n_states, n_actions, alpha=0.1, gamma=0.99,
                      policy=EpsilonGreedy(0.1), q_init=0.0, seed=0)
    a = agent.act(s)                      # through the policy
    agent.update(s, a, r, s2, a2, terminated, truncated)

The one-step targets (γ the discount, α the step size)::

    Q-learning       r + γ max_b Q(s', b)                     off-policy
    SARSA            r + γ Q(s', a')                          on-policy, a' the next action taken
    Expected SARSA   r + γ Σ_b π(b|s') Q(s', b)
    Double Q         r + γ Q_B(s', argmax_b Q_A(s', b))       A and B swap at random
    Q(s, a) ← Q(s, a) + α (target − Q(s, a))

Terminal versus cut-off: when ``terminated`` the future is worth nothing and the
target is ``r``; when only ``truncated`` (a time limit) the agent still
bootstraps from ``s'``. Monte Carlo control waits for the episode's end and
averages returns (first-visit or every-visit); a truncated episode's tail is
bootstrapped from ``max Q(s_T, ·)``.

α is constant, or with ``omega=ω`` it decays with the visit count as
α = 1 / n(s, a)^ω. All randomness — exploration and tie-breaking — comes from
the agent's own ``numpy.random.Generator`` (``seed``).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from .policies import EpsilonGreedy, Policy, greedy_action, policy_from_dict

_BLOCK = 4096


class TabularAgent:
    """Shared machinery: validation, the Q-table, step sizes, action choice, saving."""

    algorithm = "tabular"

    def __init__(self, n_states: int, n_actions: int, *, alpha: float = 0.1, gamma: float = 0.99,
                 policy: Policy | None = None, q_init: float = 0.0, omega: float | None = None,
                 seed: int | np.random.Generator | None = None):
        for name, v in (("n_states", n_states), ("n_actions", n_actions)):
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if not (isinstance(alpha, (int, float)) and 0.0 < alpha <= 1.0):
            raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
        if not (isinstance(gamma, (int, float)) and 0.0 <= gamma <= 1.0):
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
        if omega is not None and not (0.0 < omega <= 1.0):
            raise ValueError(f"omega must be in (0, 1] (alpha = 1/n^omega), got {omega!r}")
        if not math.isfinite(q_init):
            raise ValueError(f"q_init must be finite, got {q_init!r}")
        self.n_states, self.n_actions = int(n_states), int(n_actions)
        # ω as a Python float: a numpy float32 would be written to the agent file as a string
        self.omega = None if omega is None else float(omega)
        self.alpha, self.gamma, self.q_init = float(alpha), float(gamma), float(q_init)
        self.policy = policy if policy is not None else EpsilonGreedy(0.1)
        # a Generator is drawn from as it is; only an int seed can be saved with the agent (a numpy
        # integer as a Python int: JSON would write it as a string, which no Generator takes back)
        self.seed = None if isinstance(seed, np.random.Generator) else int(seed) if isinstance(seed, np.integer) else seed
        self.rng = np.random.default_rng(seed)
        self.q = np.full((self.n_states, self.n_actions), self.q_init)
        self.visits = np.zeros((self.n_states, self.n_actions), dtype=np.int64)
        self.episodes = 0  # episodes trained so far: the schedules' clock
        self._u = np.empty(0)
        self._k = 0

    # -- randomness: uniforms drawn from the agent's Generator in blocks (cheap per step) -------
    def _uniform(self) -> float:
        if self._k == len(self._u):
            self._u = self.rng.random(_BLOCK)
            self._k = 0
        u = self._u[self._k]
        self._k += 1
        return float(u)

    # -- acting ---------------------------------------------------------------------------------
    def values(self, state: int) -> np.ndarray:
        """The action values the agent acts on in ``state``."""
        return self.q[state]

    def act(self, state: int, mask=None) -> int:
        """An action from the policy (``mask``: ``info["action_mask"]``, or None)."""
        return self.policy.select(self.values(state).tolist(), self._uniform(), mask)

    def greedy(self, state: int, mask=None) -> int:
        """The greedy action, ties broken at random."""
        return greedy_action(self.values(state).tolist(), self._uniform(), mask)

    def begin_episode(self) -> None:
        self.policy.set_episode(self.episodes)

    def end_episode(self) -> None:
        self.episodes += 1

    def step_size(self, s: int, a: int) -> float:
        if self.omega is None:
            return self.alpha
        n = self.visits[s, a] = self.visits[s, a] + 1
        return 1.0 / n**self.omega

    def _max(self, s: int, mask) -> float:
        row = self.q[s].tolist()
        return max(row) if mask is None else max(v for v, m in zip(row, mask) if m)

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None) -> None:
        raise NotImplementedError

    # -- saving ---------------------------------------------------------------------------------
    def hyperparameters(self) -> dict:
        return {"alpha": self.alpha, "gamma": self.gamma, "omega": self.omega, "q_init": self.q_init,
                "seed": self.seed, "policy": self.policy.to_dict()}

    def _tables(self) -> dict[str, np.ndarray]:
        return {"q": self.q}

    def save(self, path: str | Path, *, env=None, env_id: str | None = None, env_kwargs: dict | None = None,
             discretizer: dict | None = None) -> Path:
        """Write ``.npz``: the tables, counters, RNG state and JSON metadata (enough to resume bit for bit).

        With ``env`` the file records its world's fingerprint (:func:`world_fingerprint`), which
        :func:`load_agent` checks; ``env_id`` / ``env_kwargs`` name the world without one."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            pkg = version("testbed")
        except PackageNotFoundError:
            pkg = "unknown"
        world = world_fingerprint(env) if env is not None else {"env_id": env_id, "env_kwargs": env_kwargs or {}}
        meta = {"format": FORMAT, "algorithm": self.algorithm, "n_states": self.n_states,
                "n_actions": self.n_actions, "hyperparameters": self.hyperparameters(), "episodes": self.episodes,
                "world": world, "discretizer": discretizer if discretizer is not None else
                getattr(env, "discretizer_spec", None), "package_version": pkg,
                "rng_state": self.rng.bit_generator.state, "extra": self._extra_meta()}
        # Written beside and then renamed: an interrupted save never leaves half a file.
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb") as fh:
                np.savez(fh, meta=np.array(json.dumps(meta, default=str)), visits=self.visits, u=self._u,
                         k=np.array(self._k), **self._tables())
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        return path

    def _extra_meta(self) -> dict:
        return {}

    def _restore(self, arrays, meta: dict) -> None:
        for name in self._tables():
            setattr(self, name, np.array(arrays[name], dtype=float))
        self.visits = np.array(arrays["visits"], dtype=np.int64)
        self._u, self._k = np.array(arrays["u"], dtype=float), int(arrays["k"])
        self.episodes = int(meta["episodes"])
        self.rng.bit_generator.state = meta["rng_state"]


class QLearning(TabularAgent):
    """Off-policy TD control: target r + γ max_b Q(s', b)."""

    algorithm = "q-learning"

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        target = r if terminated else r + self.gamma * self._max(s2, mask)
        q = self.q
        q[s, a] += self.step_size(s, a) * (target - q[s, a])


class SARSA(TabularAgent):
    """On-policy TD control: target r + γ Q(s', a') with a' the action the policy takes next."""

    algorithm = "sarsa"

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        q = self.q
        target = r if terminated else r + self.gamma * q[s2, a2]
        q[s, a] += self.step_size(s, a) * (target - q[s, a])


class ExpectedSARSA(TabularAgent):
    """TD control on the expectation: target r + γ Σ_b π(b|s') Q(s', b)."""

    algorithm = "expected-sarsa"

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        q = self.q
        if terminated:
            target = r
        else:
            target = r + self.gamma * float(self.policy.probs(q[s2], mask) @ q[s2])
        q[s, a] += self.step_size(s, a) * (target - q[s, a])


class DoubleQLearning(TabularAgent):
    """Two tables against maximisation bias: one picks argmax, the other values it; they swap at random.

    ``agent.q`` is their mean, which is what the agent acts on.
    """

    algorithm = "double-q-learning"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.qa, self.qb = self.q.copy(), self.q.copy()

    def _tables(self):
        return {"q": self.q, "qa": self.qa, "qb": self.qb}

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        first, second = (self.qa, self.qb) if self._uniform() < 0.5 else (self.qb, self.qa)
        if terminated:
            target = r
        else:
            best = greedy_action(first[s2].tolist(), self._uniform(), mask)
            target = r + self.gamma * second[s2, best]
        first[s, a] += self.step_size(s, a) * (target - first[s, a])
        self.q[s, a] = 0.5 * (self.qa[s, a] + self.qb[s, a])


class MonteCarloControl(TabularAgent):
    """On-policy Monte Carlo control: Q(s, a) moves toward the return G observed after (s, a).

    ``first_visit=True`` counts only each pair's first visit in an episode. With
    ``alpha`` the step is constant; with ``omega=1`` it is the sample average.
    """

    algorithm = "monte-carlo"

    def __init__(self, *args, first_visit: bool = True, **kwargs):
        super().__init__(*args, **kwargs)
        self.first_visit = bool(first_visit)
        self._episode: list[tuple[int, int, float]] = []

    def hyperparameters(self):
        return {**super().hyperparameters(), "first_visit": self.first_visit}

    def begin_episode(self):
        super().begin_episode()
        self._episode = []

    def update(self, s, a, r, s2, a2, terminated, truncated, mask=None):
        self._episode.append((s, a, r))
        if not (terminated or truncated):
            return
        g = 0.0 if terminated else self._max(s2, mask)  # a cut-off tail is bootstrapped
        first = {}
        if self.first_visit:
            for t, (si, ai, _) in enumerate(self._episode):
                first.setdefault((si, ai), t)
        q = self.q
        for t in range(len(self._episode) - 1, -1, -1):
            si, ai, ri = self._episode[t]
            g = ri + self.gamma * g
            if self.first_visit and first[(si, ai)] != t:
                continue
            q[si, ai] += self.step_size(si, ai) * (g - q[si, ai])
        self._episode = []


AGENTS = {cls.algorithm: cls for cls in (QLearning, SARSA, ExpectedSARSA, DoubleQLearning, MonteCarloControl)}


def make_agent(algorithm: str, n_states: int, n_actions: int, **kwargs) -> TabularAgent:
    """An agent by name: ``q-learning``, ``sarsa``, ``expected-sarsa``, ``double-q-learning``, ``monte-carlo``."""
    if algorithm not in AGENTS:
        raise ValueError(f"algorithm must be one of {sorted(AGENTS)}, got {algorithm!r}")
    return AGENTS[algorithm](n_states, n_actions, **kwargs)


FORMAT = "testbed-agent/2"  # 2 added the world's fingerprint; 1 named only the env id
READS = ("testbed-agent/1", FORMAT)


def world_fingerprint(env) -> dict:
    """What identifies an agent's world: the env id, its keyword arguments (less ``render_mode``)
    and, for maze worlds, a SHA-256 of the layout's grid (two layouts of the same size differ)."""
    base = env.unwrapped
    spec = base.spec
    kwargs = {k: v for k, v in (spec.kwargs if spec else {}).items() if k != "render_mode"}
    fp = {"env_id": spec.id if spec else type(base).__name__, "env_kwargs": json.loads(json.dumps(kwargs, default=str)),
          "measured": True}
    grid = getattr(getattr(base, "layout", None), "grid", None)
    if grid is not None:
        fp["layout_sha256"] = hashlib.sha256("\n".join(grid).encode()).hexdigest()
    return fp


def _field(meta: dict, key: str, path: Path, kind=None):
    if key not in meta:
        raise ValueError(f"{path}: agent file lacks the field {key!r}")
    if kind is not None and not isinstance(meta[key], kind):
        raise ValueError(f"{path}: field {key!r} is {type(meta[key]).__name__}, expected {kind.__name__}")
    return meta[key]


def load_agent(path: str | Path, env=None) -> TabularAgent:
    """Load an agent saved with :meth:`TabularAgent.save`; check it against ``env`` when given.

    ``ValueError`` naming the file and the field for: a missing file, anything that is not a
    testbed agent file, an unknown format version, missing fields, tables of the wrong shape or
    holding NaN or inf, and (with ``env``) another world than the one it was trained on."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: agent file not found")
    import zipfile
    if not zipfile.is_zipfile(path):  # an .npz is a zip archive; anything else is refused unread
        raise ValueError(f"{path}: not a testbed agent file (not an .npz archive)")
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except ValueError:  # an array of Python objects: it would need unpickling, which is never done here
        raise ValueError(f"{path}: not a testbed agent file (it holds Python objects, not numbers)") from None
    except Exception as exc:
        raise ValueError(f"{path}: not a testbed agent file (a damaged .npz archive: {type(exc).__name__})") from None
    raw = sorted(k for k, v in arrays.items() if not isinstance(v, np.ndarray))
    if raw:  # np.load hands back the bytes of a member that is not a .npy file
        raise ValueError(f"{path}: not a testbed agent file (member {raw[0]!r} is not a numpy array)")
    if not isinstance(arrays, dict) or "meta" not in arrays:
        raise ValueError(f"{path}: not a testbed agent file (no 'meta' field)")
    try:
        meta = json.loads(str(arrays["meta"]))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: field 'meta' is not JSON ({exc})") from None
    fmt = meta.get("format") if isinstance(meta, dict) else None
    if fmt not in READS:
        raise ValueError(f"{path}: format {fmt!r} is not one this version reads ({', '.join(READS)})")
    algorithm = _field(meta, "algorithm", path, str)
    if algorithm not in AGENTS:
        raise ValueError(f"{path}: field 'algorithm' is {algorithm!r}, not one of {sorted(AGENTS)}")
    n_s, n_a = _field(meta, "n_states", path, int), _field(meta, "n_actions", path, int)
    hp = dict(_field(meta, "hyperparameters", path, dict))
    for key in ("episodes", "rng_state"):
        _field(meta, key, path)
    try:
        policy = policy_from_dict(hp.pop("policy"))
        agent = make_agent(algorithm, n_s, n_a, policy=policy, **hp)  # Monte Carlo's first_visit among them
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: field 'hyperparameters' does not make a {algorithm} agent ({exc})") from None
    shape = (agent.n_states, agent.n_actions)
    for name in agent._tables():
        if name not in arrays or arrays[name].shape != shape:
            got = arrays[name].shape if name in arrays else "missing"
            raise ValueError(f"{path}: table {name!r} has shape {got}, metadata says {shape}")
        bad = ~np.isfinite(arrays[name])
        if bad.any():
            s, a = map(int, np.argwhere(bad)[0])
            raise ValueError(f"{path}: table {name!r} holds {arrays[name][s, a]} at state {s}, action {a} "
                             f"({int(bad.sum())} entries not finite)")
    for name in ("visits", "u", "k"):
        if name not in arrays:
            raise ValueError(f"{path}: agent file lacks the array {name!r}")
    try:
        agent._restore(arrays, meta)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: the saved RNG state or counters cannot be restored ({exc})") from None
    world = meta.get("world") or {"env_id": meta.get("env_id"), "env_kwargs": meta.get("env_kwargs", {})}
    agent.world, agent.env_id, agent.env_kwargs = world, world.get("env_id"), world.get("env_kwargs", {})
    agent.discretizer = meta.get("discretizer")
    if env is not None:
        check_agent_fits(agent, env, source=str(path))
    return agent


def check_agent_fits(agent: TabularAgent, env, source: str = "agent") -> None:
    """``ValueError`` unless the agent's table matches ``env``'s discrete spaces and, when the agent
    knows its world, ``env`` is that world (id, keyword arguments, layout)."""
    n_s = getattr(env.observation_space, "n", None)
    n_a = getattr(env.action_space, "n", None)
    if getattr(agent, "linear", False):  # its observation: the active indices of its features
        nvec = getattr(env.observation_space, "nvec", None)
        n_s = int(nvec[0]) if nvec is not None and len(set(np.ravel(nvec).tolist())) == 1 else None
    if (n_s, n_a) != (agent.n_states, agent.n_actions):
        raise ValueError(f"{source}: Q-table is {agent.n_states} states x {agent.n_actions} actions, "
                         f"the environment has {n_s} x {n_a}")
    trained = getattr(agent, "world", None) or {}
    if not trained.get("env_id"):
        return
    here = world_fingerprint(env)
    if trained["env_id"] != here["env_id"]:
        raise ValueError(f"{source}: trained on {trained['env_id']}, used with {here['env_id']}")
    if "layout_sha256" in trained and trained["layout_sha256"] != here.get("layout_sha256"):
        raise ValueError(f"{source}: trained on another layout ({trained['env_kwargs'].get('layout')!r}, "
                         f"sha256 {trained['layout_sha256'][:12]}…) than this env's "
                         f"({here['env_kwargs'].get('layout')!r}, sha256 {str(here.get('layout_sha256'))[:12]}…)")
    if not trained.get("measured"):
        return  # the world was only named (``save(env_id=…)``): its id is all there is to check
    # the layout may be named differently (a shipped name, a file, its text): its hash was compared
    a = {k: v for k, v in trained["env_kwargs"].items() if k != "layout"}
    b = {k: v for k, v in here["env_kwargs"].items() if k != "layout"}
    if a != b:
        raise ValueError(f"{source}: trained on {trained['env_id']} with {a}, used with {b}")
