"""Experiment orchestration: builds worlds, agents and filters from plain configs and runs them.

Everything here is wiring: the algorithms live in ``learning`` and ``estimation``,
the worlds in ``sim``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import rerun as rr

import sim  # noqa: F401  (registers the environments)
from estimation.compare import compare
from estimation.record import log_comparison
from learning import (Constant, EpsilonGreedy, Exponential, Greedy, Linear, Softmax, TabularAgent, evaluate,
                      make_agent, train)
from learning.record import episode_logger, log_policy_arrows, log_q_table
from sim.discretize import MazeCells, cart_discretizer, discretize
from sim.recording import Recorder, RecordRun


@dataclass
class LearnConfig:
    """All the knobs of one tabular-learning run, in one place."""

    env: str = "testbed/Maze-v0"
    env_kwargs: dict = field(default_factory=lambda: {"layout": "old_town"})
    discretizer: str = "auto"  # auto | none | maze_cells | cart
    algorithm: str = "q-learning"
    policy: str = "epsilon-greedy"  # greedy | epsilon-greedy | softmax
    epsilon: float = 1.0
    epsilon_end: float = 0.05
    tau: float = 5.0
    tau_end: float = 0.1
    decay: str = "linear"  # constant | linear | exponential
    decay_episodes: int = 150
    alpha: float = 0.2
    gamma: float = 0.95
    omega: float | None = None
    q_init: float = 0.0
    episodes: int = 300
    eval_episodes: int = 50
    max_steps: int | None = None
    seed: int = 0


def make_world(env_id: str, env_kwargs: dict, discretizer: str | dict = "auto", recorder=None) -> gym.Env:
    """``gym.make(env_id, **env_kwargs)``, recorded when a recorder is given, with a discretiser:
    ``auto`` picks the cell one for mazes, the force/error one for the cart, none for discrete envs."""
    try:
        env = gym.make(env_id, **env_kwargs)
    except gym.error.Error as exc:
        raise ValueError(f"environment {env_id!r}: {exc}") from None
    except TypeError as exc:
        raise ValueError(f"environment {env_id!r}: bad keyword arguments {env_kwargs}: {exc}") from None
    if recorder is not None:  # innermost: it sees the raw actions that replay --verify re-runs
        env = RecordRun(env, recorder, env_id=env_id, env_kwargs=env_kwargs)
    if isinstance(discretizer, dict):
        return discretize(env, discretizer)
    if discretizer == "auto":
        if isinstance(env.observation_space, spaces.Discrete) and isinstance(env.action_space, spaces.Discrete):
            return env
        discretizer = "maze_cells" if "Maze" in env_id else "cart" if "Cart" in env_id else "none"
    if discretizer == "maze_cells":
        return MazeCells(env)
    if discretizer == "cart":
        return cart_discretizer(env)
    if discretizer == "none":
        return env
    raise ValueError(f"discretizer must be auto, none, maze_cells or cart, got {discretizer!r}")


def make_policy(cfg: LearnConfig):
    def sched(start: float, end: float):
        if cfg.decay == "constant":
            return Constant(start)
        if cfg.decay == "linear":
            return Linear(start, end, cfg.decay_episodes)
        if cfg.decay == "exponential":  # reach ~1% of the gap after decay_episodes
            return Exponential(start, end, 0.01 ** (1.0 / max(cfg.decay_episodes, 1)))
        raise ValueError(f"decay must be constant, linear or exponential, got {cfg.decay!r}")

    if cfg.policy == "greedy":
        return Greedy()
    if cfg.policy == "epsilon-greedy":
        return EpsilonGreedy(sched(cfg.epsilon, cfg.epsilon_end))
    if cfg.policy == "softmax":
        return Softmax(sched(cfg.tau, cfg.tau_end))
    raise ValueError(f"policy must be greedy, epsilon-greedy or softmax, got {cfg.policy!r}")


@dataclass
class LearnRun:
    config: LearnConfig
    env: gym.Env
    agent: TabularAgent
    result: object
    evaluation: object
    saved: Path | None = None
    recording: Path | None = None


def unique_path(folder: Path, stem: str, suffix: str) -> Path:
    """``folder/stem.suffix``, or ``stem-2``, ``stem-3``… when that exists already."""
    path = Path(folder) / f"{stem}{suffix}"
    k = 2
    while path.exists():
        path = Path(folder) / f"{stem}-{k}{suffix}"
        k += 1
    return path


def run_learning(cfg: LearnConfig, *, out: Path, stem: str, progress: bool = False,
                 metadata: dict | None = None) -> LearnRun:
    """Train ``cfg.algorithm`` on ``cfg.env`` with every step recorded to ``out/stem.rrd``,
    evaluate greedily, save the agent to ``out/stem.npz``."""
    rrd = unique_path(out, stem, ".rrd")
    with Recorder(rrd, kind="learn", metadata={"kind": "learn", "seed": cfg.seed, "config": config_dict(cfg),
                                               **(metadata or {})}) as recorder:
        env = make_world(cfg.env, cfg.env_kwargs, cfg.discretizer, recorder=recorder)
        n_s = getattr(env.observation_space, "n", None)
        n_a = getattr(env.action_space, "n", None)
        if n_s is None or n_a is None:
            raise ValueError(f"{cfg.env} has spaces {env.observation_space} / {env.action_space}: "
                             "choose a discretizer (maze_cells, cart)")
        agent = make_agent(cfg.algorithm, int(n_s), int(n_a), alpha=cfg.alpha, gamma=cfg.gamma,
                           policy=make_policy(cfg), q_init=cfg.q_init, omega=cfg.omega, seed=cfg.seed)
        result = train(env, agent, cfg.episodes, seed=cfg.seed, max_steps=cfg.max_steps,
                       callback=episode_logger(recorder, agent), progress=progress)
        evaluation = evaluate(env, agent, cfg.eval_episodes, seed=cfg.seed + 10_000, max_steps=cfg.max_steps)
        log_q_table(recorder, agent)
        if isinstance(env, MazeCells):
            log_policy_arrows(recorder, agent, env.layout, env.headings)
        for key, value in (("mean_return", evaluation.mean_return), ("success_rate", evaluation.success_rate),
                           ("mean_length", evaluation.mean_length)):
            recorder.log(f"learning/eval/{key}", rr.Scalars(value), step=result.steps)
        saved = agent.save(rrd.with_suffix(".npz"), env_id=cfg.env, env_kwargs=cfg.env_kwargs,
                           discretizer=getattr(env, "discretizer_spec", None))
        env.close()
    return LearnRun(cfg, env, agent, result, evaluation, saved, rrd)


def learning_table(runs: list[LearnRun]) -> str:
    """A markdown table of the final greedy evaluations."""
    rows = ["| algorithm | env | episodes | train steps | eval return (95% CI) | success | length |",
            "|---|---|---:|---:|---:|---:|---:|"]
    for r in runs:
        e = r.evaluation
        kw = ",".join(f"{k}={v}" for k, v in r.config.env_kwargs.items())
        rows.append(f"| {r.config.algorithm} | {r.config.env}{' ' + kw if kw else ''} | {r.config.episodes} | "
                    f"{r.result.steps} | {e.mean_return:.2f} ± {e.ci95:.2f} | {100 * e.success_rate:.0f}% | "
                    f"{e.mean_length:.1f} |")
    return "\n".join(rows)


@dataclass
class EstimateConfig:
    """All the knobs of one estimator comparison, in one place."""

    scenarios: list = field(default_factory=lambda: ["gaussian", "outliers", "range", "mismatch"])
    filters: list = field(default_factory=lambda: ["kf", "ekf", "ukf", "pf"])
    particles: list = field(default_factory=lambda: [1000])
    seeds: int = 10
    steps: int | None = None
    resample: str = "systematic"
    ess_threshold: float = 0.5
    seed: int = 0
    cloud_every: int = 10


def run_estimation(cfg: EstimateConfig, *, out: Path, stem: str, progress: bool = False,
                   metadata: dict | None = None, table_format: str = "csv"):
    """Compare the filters, record truth, readings, estimates and particles to ``out/stem.rrd``
    and write the table to ``out/stem.csv`` (or ``.json``)."""
    if cfg.seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {cfg.seeds}")
    rrd = unique_path(out, stem, ".rrd")
    with Recorder(rrd, kind="estimate", metadata={"kind": "estimate", "seed": cfg.seed, "config": config_dict(cfg),
                                                  **(metadata or {})}) as recorder:
        result = compare(cfg.scenarios, cfg.filters, particles=cfg.particles,
                         seeds=range(cfg.seed, cfg.seed + cfg.seeds), steps=cfg.steps, keep_clouds=cfg.cloud_every,
                         progress=progress, resample=cfg.resample, ess_threshold=cfg.ess_threshold)
        log_comparison(recorder, result)
    table = result.write(rrd.with_suffix("." + table_format))
    return result, rrd, table


def run_localization(layout: str, *, slip: float, flip: float, steps: int, seed: int, out: Path, stem: str):
    """HMM localisation on a recorded random walk; the belief maps go to the same recording."""
    from estimation.localize import belief_image, localize
    rrd = unique_path(out, stem, ".rrd")
    config = {"layout": layout, "slip": slip, "flip": flip, "steps": steps, "seed": seed}
    with Recorder(rrd, metadata={"kind": "localize", "seed": seed, "config": config}) as recorder:
        env = make_world("testbed/Maze-v0", {"layout": layout, "slip": slip}, "none", recorder=recorder)
        result = localize(layout, slip=slip, flip=flip, steps=steps, seed=seed, env=env)
        lay = result.layout
        for k in range(len(result.cells)):
            recorder.log("localize/belief/filtered", rr.Image(belief_image(lay, result.alpha[k], result.cells[k])),
                         step=k)
            recorder.log("localize/belief/smoothed", rr.Image(belief_image(lay, result.gamma[k], result.cells[k])),
                         step=k)
        # [true cell, filtered argmax, smoothed argmax, Viterbi] per step
        recorder.columns("localize/cell", np.column_stack([result.cells, result.alpha.argmax(axis=1),
                                                           result.gamma.argmax(axis=1), result.path]),
                         step=np.arange(len(result.cells)))
        for name, acc in result.accuracy().items():
            recorder.log(f"localize/accuracy/{name.split()[0]}", rr.Scalars(acc), step=len(result.cells) - 1)
        recorder.static("meta/table", rr.TextDocument(result.table(), media_type=rr.MediaType.MARKDOWN))
        env.close()
    return result, rrd


def cart_run_from_recording(rec, seed: int | None = None):
    """The Gaussian-scenario run of an estimate recording (a ``sim.recording.Recording``: its readings
    and controls) as a CartRun."""
    from estimation.cart import CartProblem, CartRun
    path = rec.path
    prefix = "/estimation/gaussian/seed"
    seeds = sorted({int(e[len(prefix):].split("/")[0]) for e in rec.entities if e.startswith(prefix)})
    if not seeds:
        raise ValueError(f"{path}: no gaussian-scenario run recorded (record one with testbed estimate)")
    k = seeds[0] if seed is None else seed
    if k not in seeds:
        raise ValueError(f"{path}: seed {k} not recorded; the recording has seeds {seeds}")
    base = f"{prefix}{k}"
    try:
        _, z = rec.series(f"{base}/measurement")
        _, u = rec.series(f"{base}/control")
        _, truth = rec.series(f"{base}/truth")
    except KeyError as exc:
        raise ValueError(f"{path}: the run lacks {exc.args[0]} (recorded by an older testbed?)") from None
    problem = CartProblem("gaussian")
    sc = problem.scenario
    times = (np.arange(len(z)) + 1) * sc.frame_skip * problem.model.opt.timestep
    run = CartRun(sc, k, truth, u[:, 0], z, times, np.zeros(2), np.diag(np.square(sc.x0_std)),
                  np.random.SeedSequence(k))
    return problem, run


def run_identification(*, steps: int, samples: int, burn_in: int, seed: int, out: Path, stem: str,
                       source=None):
    """MH posterior over the cart's damping and sensor σ, from ``source`` (a read recording) or a fresh
    recorded run."""
    import dataclasses

    from estimation.cart import SCENARIOS, CartProblem
    from estimation.sysid import identify, tuned_vs_mistuned
    rrd = unique_path(out, stem, ".rrd")
    config = {"steps": steps, "samples": samples, "burn_in": burn_in, "seed": seed,
              "source": str(source.path) if source else None}
    with Recorder(rrd, kind="estimate", metadata={"kind": "identify", "seed": seed, "config": config}) as recorder:
        if source is not None:
            problem, run = cart_run_from_recording(source)
        else:
            problem = CartProblem(dataclasses.replace(SCENARIOS["gaussian"], steps=steps))
            run = problem.simulate([seed])[0]
            times = {"step": np.arange(len(run.truth)), "sim_time": run.times}
            recorder.columns("estimation/identify/truth", run.truth, **times)
            recorder.columns("estimation/identify/measurement", run.measurements, **times)
            recorder.columns("estimation/identify/control", run.controls, **times)
        post = identify(problem, run, n_samples=samples, burn_in=burn_in, seed=seed)
        chain = np.arange(len(post.damping))
        recorder.columns("mcmc/damping", post.damping, sample=chain)
        recorder.columns("mcmc/sigma", post.sigma, sample=chain)
        comparison = tuned_vs_mistuned(problem, post, [seed + 1000 + i for i in range(5)])
        summary = post.summary()
        for name in ("damping", "sigma"):
            recorder.log(f"estimation/summary/identify/{name}_mean", rr.Scalars(summary[name]["mean"]), step=0)
        recorder.static("meta/table", rr.TextDocument(post.table(), media_type=rr.MediaType.MARKDOWN))
    return post, comparison, rrd


def config_dict(cfg) -> dict:
    d = asdict(cfg)
    return json.loads(json.dumps(d, default=str))
