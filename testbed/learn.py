"""``testbed learn``: train tabular agents on a discretised world, evaluate them greedily.

Each algorithm is one run: its own recording (every env step, every episode, the final
Q-table) and its saved agent, ``out/<stem>-<algorithm>.rrd`` and ``.npz``.
"""

from __future__ import annotations

import dataclasses
import inspect
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path

import gymnasium as gym

import sim  # noqa: F401  (registers the environments)
from learning import (AGENTS, LAMBDA_AGENTS, Constant, EpsilonGreedy, Exponential, Greedy, Linear, Softmax, TabularAgent, evaluate,
                      make_agent, train)
from learning.linear import LINEAR_AGENTS, LINEAR_OF
from learning.linear import TRACES as LINEAR_TRACES
from learning.traces import TRACES
from sim.discretize import DISCRETIZERS, MazeCells, make_discretizer
from sim.tiles import tiles_for

from .config import ConfigError, option, to_dict
from .interrupt import Interrupted
from .record_video import LearnVideo, check_video_size, parse_size

POLICIES = ("greedy", "epsilon-greedy", "softmax")
DECAYS = ("constant", "linear", "exponential")

#: what ``run`` imports when it runs (this module imports only what its options name, so that
#: ``--help`` comes back at once): a sweep's pool preloads them, so its workers start with them
RUNS_WITH = (
    "learning.record", "learning.train", "sim.recording", "testbed.blueprints", "testbed.video",
)


@dataclass
class LearnConfig:
    """Every knob of a tabular-learning run; the only place their defaults live."""

    env: str = option("testbed/Maze-v0", "gymnasium environment id (any registered one, e.g. FrozenLake-v1)")
    env_kwargs: dict = option({}, "the env's keyword arguments ([env_kwargs] in TOML, --kw on the command line)",
                              cli=False)
    discretizer: str = option("auto", "observation/action discretiser (auto: by env id)", choices=DISCRETIZERS)
    algorithm: list = option(["q-learning"], "agents to train, comma-separated (with --features tiles: sarsa, "
                             "q-learning, expected-sarsa, sarsa-lambda or true-online-sarsa, linear)", item=str,
                             choices=tuple(a for a in AGENTS if a not in LINEAR_AGENTS))
    policy: str = option("epsilon-greedy", "behaviour policy while training", choices=POLICIES)
    epsilon: float = option(1.0, "epsilon-greedy: exploration rate at the start", low=0.0, high=1.0)
    epsilon_end: float = option(0.05, "epsilon-greedy: exploration rate after decay-episodes", low=0.0, high=1.0)
    tau: float = option(5.0, "softmax: temperature at the start", low=0.0, high=1e6, low_open=True)
    tau_end: float = option(0.1, "softmax: temperature after decay-episodes", low=0.0, high=1e6, low_open=True)
    decay: str = option("linear", "schedule of epsilon or tau over episodes", choices=DECAYS)
    decay_episodes: int = option(150, "episodes over which epsilon or tau decays", low=1, high=10_000_000)
    alpha: float = option(0.2, "step size; with --features tiles the step of the whole estimate, each of the "
                          "--tilings active weights moving by alpha/tilings, as in Sutton & Barto (tabular agents: "
                          "at most 1)", low=0.0, high=64.0, low_open=True)
    gamma: float = option(0.95, "discount factor", low=0.0, high=1.0)
    omega: float = option(None, "visit-count step size alpha = 1/n^omega instead of a constant alpha",
                          kind=float, optional=True, low=0.0, high=1.0, low_open=True)
    q_init: float = option(0.0, "initial Q-values (optimistic when high)", low=-1e9, high=1e9)
    lam: float = option(0.9, "trace decay lambda of sarsa-lambda, q-lambda and true-online-sarsa", low=0.0, high=1.0)
    trace: str = option("replacing", "eligibility trace of sarsa-lambda and q-lambda (true-online-sarsa: always "
                                     "dutch)", choices=TRACES)
    episodes: int = option(300, "training episodes", low=1, high=10_000_000)
    eval_episodes: int = option(50, "greedy evaluation episodes after training", low=1, high=1_000_000)
    max_steps: int = option(None, "cut episodes off after this many steps (on top of the env's TimeLimit)",
                            kind=int, optional=True, low=1, high=10_000_000)
    seed: int = option(0, "master seed: training resets, agent, evaluation", low=0, high=2**32 - 1)
    features: str = option("none", "none: a tabular agent on the discretiser's states; tiles:AxB…: a linear agent "
                           "on tile-coded features, A x B … tiles per dimension (MountainCar: position, velocity; "
                           "Cart-v0: tracking error, velocity, or with tiles:AxB:relative the velocity relative to "
                           "the target's; Maze-v0: x, y, yaw)")
    tilings: int = option(8, "tilings of --features tiles (a power of 2; the book advises 4 x the dimensions)",
                          low=1, high=64)
    hash_size: int = option(None, "tiles: hash the features into a table of this many (none: one weight per tile)",
                            kind=int, optional=True, low=1, high=100_000_000)
    time_limit: int = option(None, "the env's episode limit: none keeps its registered TimeLimit, 0 removes it "
                             "(the book's Mountain Car has none), N sets it to N steps", kind=int, optional=True,
                             low=0, high=10_000_000)
    record_video: bool = option(False, "also log the top camera into the recording as a video the viewer plays "
                                "(training episodes 0, 1, 8, 27, ... and the first evaluation episode)")
    video_size: str = option("240x240", "--record-video's frame size, WIDTHxHEIGHT")

    def check(self) -> None:
        check_video_size(self.video_size)
        if self.record_video:
            from .video import CAMERAS
            if self.env not in CAMERAS:
                raise ConfigError(f"--record-video: no camera for {self.env} (testbed/Maze-v0 and testbed/Cart-v0)")
        if self.env not in gym.registry:
            import difflib
            close = difflib.get_close_matches(self.env, list(gym.registry), n=3)
            raise ConfigError(f"env = {self.env!r}: not a registered environment"
                              + (f" (did you mean {', '.join(close)}?)" if close else ""))
        check_env_kwargs(self.env, self.env_kwargs)
        if self.features != "none":
            if not self.features.startswith("tiles:"):
                raise ConfigError(f"--features {self.features!r}: must be none or tiles:AxB… (tiles per dimension)")
            if self.tilings & (self.tilings - 1):
                raise ConfigError(f"--tilings = {self.tilings}: must be a power of 2 (1, 2, 4, 8, 16, 32, 64)")
            other = [a for a in self.algorithm if a not in LINEAR_OF]
            if other:
                raise ConfigError(f"--algorithm {','.join(other)}: no linear version; with --features tiles use "
                                  f"{', '.join(LINEAR_OF)}")
            if self.alpha > self.tilings:
                raise ConfigError(f"--alpha = {self.alpha}: must be <= --tilings ({self.tilings}): each weight's "
                                  f"step alpha/tilings at most 1")
            if self.omega is not None:
                raise ConfigError("--omega: the linear agents use a constant alpha; drop --omega")
        elif self.alpha > 1.0:
            raise ConfigError(f"--alpha = {self.alpha}: tabular agents need alpha in (0, 1] (above 1 only with "
                              "--features tiles)")
        traced = [a for a in self.algorithm if a in LAMBDA_AGENTS]
        if traced and self.omega is not None:
            raise ConfigError(f"--omega: the trace agents ({', '.join(traced)}) use a constant alpha; "
                              "drop --omega or train them separately")


def parse_kw(items: list[str] | None) -> dict:
    """``["layout=old_town", "slip=0.2", "is_slippery=false"]`` -> a dict; each value a TOML literal
    (``true``, ``0.2``, ``"name"``, ``[1, 2]``), a bare word a string, True/False booleans."""
    out = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--kw {item!r}: expected KEY=VALUE")
        text = text.strip()
        if text.lower() in ("true", "false"):
            value = text.lower() == "true"
        else:
            try:
                value = tomllib.loads(f"v = {text}")["v"]
            except tomllib.TOMLDecodeError:
                value = text
        out[key.strip()] = value
    return out


def check_env_kwargs(env_id: str, kwargs: dict) -> None:
    """Each keyword must be one the env's constructor takes, of the type of its default."""
    entry = gym.spec(env_id).entry_point
    cls = gym.envs.registration.load_env_creator(entry) if isinstance(entry, str) else entry
    try:
        params = inspect.signature(cls).parameters
    except (TypeError, ValueError):
        return
    if any(p.kind == p.VAR_KEYWORD for p in params.values()):
        return
    accepted = [n for n, p in params.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    for key, value in kwargs.items():
        if key not in accepted:
            raise ConfigError(f"--kw {key}: {env_id} takes no keyword {key!r} (it takes: {', '.join(accepted)})")
        default = params[key].default
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, (int, float)):
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        elif isinstance(default, str):
            ok = isinstance(value, str)
        else:
            ok = True
        if not ok:
            raise ConfigError(f"--kw {key}={value!r}: {env_id} expects {type(default).__name__} "
                              f"like its default {default!r}")


#: worlds whose every reward is negative, where reaching the end is the success (not a positive reward)
REACH_IS_SUCCESS = ("MountainCar-v0", "CliffWalking-v1")


def success_of(env_id: str):
    """How an evaluation episode counts as a success in ``env_id``."""
    from learning.train import default_success
    if env_id in REACH_IS_SUCCESS:
        return lambda terminated, reward, info: bool(terminated)
    return default_success


def make_policy(cfg: LearnConfig):
    def schedule(start: float, end: float):
        if cfg.decay == "constant":
            return Constant(start)
        if cfg.decay == "linear":
            return Linear(start, end, cfg.decay_episodes)
        return Exponential(start, end, 0.01 ** (1.0 / cfg.decay_episodes))  # ~1% of the gap left at the end

    if cfg.policy == "greedy":
        return Greedy()
    if cfg.policy == "epsilon-greedy":
        return EpsilonGreedy(schedule(cfg.epsilon, cfg.epsilon_end))
    return Softmax(schedule(cfg.tau, cfg.tau_end))


def build(cfg: LearnConfig, algorithm: str, recorder=None) -> tuple[gym.Env, TabularAgent]:
    """The world (recorded when a recorder is given: innermost, so it sees the raw actions) and a
    fresh agent. ``ConfigError`` for a world a tabular agent cannot use."""
    try:
        spec = gym.spec(cfg.env)
        if cfg.time_limit is not None:  # 0: no TimeLimit at all
            spec = dataclasses.replace(spec, max_episode_steps=cfg.time_limit or None)
        env = gym.make(spec, **cfg.env_kwargs)
    except gym.error.Error as exc:
        raise ConfigError(f"env {cfg.env!r}: {exc}") from None
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"env {cfg.env!r} with {cfg.env_kwargs}: {exc}") from None
    if recorder is not None:
        from sim.recording import RecordRun
        env = RecordRun(env, recorder, env_id=cfg.env, env_kwargs=cfg.env_kwargs)
    if cfg.features != "none":
        try:
            env = tiles_for(env, cfg.features, cfg.tilings, cfg.hash_size)
        except ValueError as exc:
            env.close()
            raise ConfigError(f"--features: {exc}") from None
        n_f, n_a = int(env.observation_space.nvec[0]), int(env.action_space.n)
        extra = {"lam": cfg.lam} if algorithm in LAMBDA_AGENTS else {}
        if algorithm == "sarsa-lambda":
            if cfg.trace not in LINEAR_TRACES:
                env.close()
                raise ConfigError(f"--trace {cfg.trace}: the linear SARSA(lambda) takes {', '.join(LINEAR_TRACES)}")
            extra["trace"] = cfg.trace
        agent = make_agent(LINEAR_OF[algorithm], n_f, n_a, n_tilings=cfg.tilings, alpha=cfg.alpha, gamma=cfg.gamma,
                           policy=make_policy(cfg), q_init=cfg.q_init, seed=cfg.seed, **extra)
        return env, agent
    try:
        env = make_discretizer(env, cfg.discretizer, cfg.env)
    except ValueError as exc:
        env.close()
        raise ConfigError(f"--discretizer: {exc}") from None
    n_s, n_a = getattr(env.observation_space, "n", None), getattr(env.action_space, "n", None)
    if n_s is None or n_a is None:
        env.close()
        raise ConfigError(f"{cfg.env} has {env.observation_space} observations and {env.action_space} actions: "
                          "tabular agents need Discrete ones, and no discretiser for it is known "
                          "(--discretizer maze_cells or cart fit the testbed's own envs)")
    if algorithm in LAMBDA_AGENTS:
        extra = {"lam": cfg.lam} | ({} if algorithm == "true-online-sarsa" else {"trace": cfg.trace})
    else:
        extra = {"omega": cfg.omega}
    agent = make_agent(algorithm, int(n_s), int(n_a), alpha=cfg.alpha, gamma=cfg.gamma, policy=make_policy(cfg),
                       q_init=cfg.q_init, seed=cfg.seed, **extra)
    return env, agent


@dataclass
class LearnRun:
    config: LearnConfig
    agent: TabularAgent
    result: object
    evaluation: object
    saved: Path
    recording: Path


def check_world(cfg: LearnConfig) -> None:
    """Build every world and agent of ``cfg`` once and close them: ``ConfigError`` for a world that
    cannot be made (``--kw layout=nosuch``) or that a tabular agent cannot use."""
    for algo in cfg.algorithm:
        env, _ = build(cfg, algo)
        env.close()


def run(cfg: LearnConfig, *, out: Path, stem: str, progress: bool = False, metadata: dict | None = None,
        record_seeds: int | None = None) -> list[LearnRun]:
    """Train and evaluate every algorithm of ``cfg``, each recorded to ``out/<stem>-<algorithm>.rrd``.
    Every world and agent is built once before any file is created."""
    check_world(cfg)
    return [run_one(replace(cfg, algorithm=[algo]), out=out, stem=f"{stem}-{algo}", progress=progress,
                    metadata=metadata) for algo in cfg.algorithm]


def run_one(cfg: LearnConfig, *, out: Path, stem: str, progress: bool = False, metadata: dict | None = None,
            on_episode=None) -> LearnRun:
    """One algorithm (``cfg.algorithm[0]``): train, evaluate, save the agent beside the recording.
    ``on_episode(episode, stats, agent)`` is called after each training episode, after it is recorded."""
    algo = cfg.algorithm[0]
    # the renderer starts first: its imports run while this process imports and builds the world
    video = LearnVideo(cfg.env, parse_size(cfg.video_size), cfg.episodes) if cfg.record_video else None
    try:
        return _run_one(cfg, algo, video, out=out, stem=stem, progress=progress, metadata=metadata,
                        on_episode=on_episode)
    except BaseException:
        if video is not None:
            video.abort()
        raise


def _run_one(cfg: LearnConfig, algo: str, video, *, out: Path, stem: str, progress: bool, metadata: dict | None,
             on_episode) -> LearnRun:
    from learning.record import episode_logger, log_evaluation, log_policy_arrows, log_q_table
    from sim.recording import Recorder, claim_path

    from .blueprints import of_config
    rrd = claim_path(out, stem, ".rrd", also=(".npz",))
    npz = rrd.with_suffix(".npz")
    meta = {"kind": "learn", "seed": cfg.seed, "config": to_dict(cfg), **(metadata or {})}
    with Recorder(rrd, metadata=meta, blueprint=of_config("learn", cfg)) as recorder:
        env, agent = build(cfg, algo, recorder)
        run_env = video.wrap(env) if video is not None else env  # the same steps, filmed
        recorder.progress.update(phase="training", episodes=0)
        try:
            log = episode_logger(recorder, agent)

            def callback(ep, stats):
                log(ep, stats)
                if on_episode is not None:
                    on_episode(ep, stats, agent)

            result = train(run_env, agent, cfg.episodes, seed=cfg.seed, max_steps=cfg.max_steps, callback=callback,
                           progress=progress)
            recorder.progress["phase"] = "evaluation"
            evaluation = evaluate(run_env, agent, cfg.eval_episodes, seed=cfg.seed + 10_000, max_steps=cfg.max_steps,
                                  success=success_of(cfg.env))
        except KeyboardInterrupt:
            if video is not None:
                video.abort()  # before the agent is saved: the renderer's work is no longer wanted
            # the agent's own count: an interrupt between an episode's end and its callback leaves the
            # recorded curve one episode short of it
            recorder.progress["episodes"] = agent.episodes
            agent.save(npz, env=env)
            raise Interrupted(f"{algo} interrupted at episode {agent.episodes} ({recorder.progress['phase']}); "
                              f"kept the recording {rrd} and the agent trained so far, {npz}") from None
        recorder.progress["phase"] = "done"
        log_evaluation(recorder, evaluation)
        log_q_table(recorder, agent)
        if isinstance(env, MazeCells):
            log_policy_arrows(recorder, agent, env.layout, env.headings)
        if video is not None:
            video.close(recorder)
        saved = agent.save(npz, env=env)
        env.close()
    return LearnRun(cfg, agent, result, evaluation, saved, rrd)


def prefix_config(cfg: LearnConfig, rec) -> LearnConfig:
    """For a recording that holds only the start of its run (interrupted, cut, killed): the same
    run, trained only as far as the recording goes (the episode in progress included), so that
    ``--verify`` does not re-train what is not there to compare."""
    from learning.record import read_learning
    log = read_learning(rec)
    if log is None or len(log.eval_returns):
        return cfg
    return replace(cfg, episodes=min(cfg.episodes, len(log.returns) + 1))


def table(runs: list[LearnRun]) -> str:
    """A markdown table of the final greedy evaluations."""
    rows = ["| algorithm | env | episodes | train steps | eval return (95% CI) | success | length |",
            "|---|---|---:|---:|---:|---:|---:|"]
    for r in runs:
        e = r.evaluation
        kw = ",".join(f"{k}={v}" for k, v in r.config.env_kwargs.items())
        rows.append(f"| {r.config.algorithm[0]} | {r.config.env}{' ' + kw if kw else ''} | {r.config.episodes} | "
                    f"{r.result.steps} | {e.mean_return:.2f} ± {e.ci95:.2f} | {100 * e.success_rate:.0f}% | "
                    f"{e.mean_length:.1f} |")
    return "\n".join(rows)


# -- sweep metrics -----------------------------------------------------------------------------
#: a learn sweep's metrics in table order: groups are ranked by the first, ties broken by the next
#: (True: larger is better, False: smaller, None: not ranked)
SWEEP_COLUMNS = (("success_rate", True), ("episodes_to_success", False), ("eval_return", True),
                 ("final_return", True), ("mean_return", True), ("train_steps", False))


def sweep_metrics(cfg: LearnConfig, out: Path, probe_every: int) -> tuple[dict, list]:
    """One sweep cell (``cfg.algorithm[0]``): its returns, its greedy evaluation, and the first
    episode after which a greedy probe (one every ``probe_every`` episodes) succeeds; and its
    curve, the return of every episode."""
    import math
    algo = cfg.algorithm[0]
    probe_env, _ = build(cfg, algo)
    first = [math.nan]

    def probe(ep, stats, agent):
        if math.isnan(first[0]) and (ep + 1) % probe_every == 0:
            e = evaluate(probe_env, agent, 1, seed=cfg.seed + 20_000 + ep, max_steps=cfg.max_steps)
            if e.success_rate > 0:
                first[0] = float(ep + 1)

    trained = run_one(cfg, out=out, stem="cell", on_episode=probe)
    probe_env.close()
    r, e = trained.result.returns, trained.evaluation
    tail = r[-max(1, len(r) // 10):]
    return ({"final_return": float(tail.mean()), "mean_return": float(r.mean()), "eval_return": e.mean_return,
             "success_rate": e.success_rate, "episodes_to_success": first[0],
             "train_steps": int(trained.result.steps)}, r.tolist())
