"""``testbed navigate``: the maze robot acts on what it believes.

Every policy runs in the real ``Maze-v0`` (slip, noisy rangefinders) from the same seeded
starts, with a belief over the maze's cells from the grid HMM's forward filter on the wall
symbols it reads (``--belief hmm``) or from MCL's particle weight per cell (``--belief
mcl``). The policies (:mod:`learning.belief_policies`) see the belief alone; ``oracle`` sees
the true cell. Q is value iteration on the maze's tabular model (:func:`learning.pomdp.mdp_q`),
or a ``testbed learn`` agent's table for ``learned:FILE``. The table gives success (the goal
within ``--max-steps``), steps to it, the discounted return, the localisation error on the way
and the time per decision; the recording holds each step's pose, belief, action and values.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import ConfigError, option, to_dict
from .interrupt import Interrupted, deferred
from .record_video import check_video_size, log_run_video, parse_size

POLICIES = ("oracle", "mls", "qmdp", "voting", "dual", "pbvi")
BELIEFS = ("hmm", "mcl")
#: PBVI keeps an (A, Z, S, S) array of γ T O and backs up hundreds of beliefs a stage
MAX_PBVI_CELLS = 400

#: what ``run`` imports when it runs (this module imports only what its options name, so that
#: ``--help`` comes back at once): a sweep's pool preloads them, so its workers start with them
RUNS_WITH = (
    "estimation.cart.compare", "estimation.maze.compare", "estimation.maze.mcl", "gymnasium", "learning",
    "learning.belief_policies", "learning.pbvi", "learning.pomdp", "learning.record", "sim.discretize",
    "sim.layouts", "sim.maze_model", "sim.recording", "testbed.blueprints", "testbed.reports",
    "testbed.sweep.metrics", "tqdm",
)


@dataclass
class NavigateConfig:
    """Every knob of a navigation comparison; the only place their defaults live."""

    layout: str = option("labyrinth", "maze layout: a shipped name, a file, or random:RxC:SEED")
    policies: list = option(list(POLICIES), "policies, comma-separated: " + ", ".join(POLICIES) + ", and "
                            "learned:FILE (a testbed learn agent of this maze, run on the most likely cell)",
                            item=str)
    belief: str = option("hmm", "where the belief over cells comes from: the grid HMM's forward filter on the "
                         "wall symbols read, or MCL's particle weight per cell", choices=BELIEFS)
    compass_sd: float = option(0.15, "--belief mcl: the spread (rad) MCL reads the heading Maze-v0 reports with, "
                               "as the HMM reads its wall symbols by it (0: MCL without a compass)", low=0.0,
                               high=1.0)
    seeds: int = option(10, "seeded starts; every policy runs from each", low=1, high=100_000)
    seed: int = option(0, "first seed: starts use seed, seed+1, ..., seed+seeds-1", low=0, high=2**32 - 1)
    max_steps: int = option(100, "moves allowed to reach the goal", low=1, high=100_000)
    global_localization: bool = option(False, "start lost: the belief uniform over the maze (else the start "
                                       "cell is known)", flag="global")
    slip: float = option(0.2, "probability of veering left or right", low=0.0, high=1.0)
    range_sigma: float = option(0.05, "true range noise: Gaussian hit sigma (m)", low=0.0, high=10.0)
    range_outliers: float = option(0.02, "true range noise: each of short, max-range and random readings, "
                                   "per beam", low=0.0, high=0.3)
    flip: float = option(0.1, "the HMM's and the POMDP's sensor model: probability that a wall bit is misread",
                         low=0.0, high=0.5, high_open=True)
    sigma_hit: float = option(0.15, "MCL's range model: hit sigma (m)", low=0.001, high=10.0)
    gamma: float = option(0.99, "discount of the returns and of the planners (0.95 hides a goal 60 moves away: "
                          "its reward falls below what slipping into walls costs on the way)", low=0.0, high=1.0,
                          high_open=True)
    threshold: float = option(0.5, "dual: the normalised belief entropy at and above which it moves to learn "
                              "where it is", low=0.0, high=1.0)
    pbvi_beliefs: int = option(500, "pbvi: belief points (a round)", low=1, high=10_000)
    pbvi_corners: bool = option(True, "pbvi: the belief points include the point mass of every cell, so that the "
                                "robot has backed-up values wherever it ends up once it knows where it is "
                                "(--pbvi-beliefs counts them)")
    pbvi_rounds: int = option(1, "pbvi: rounds of belief points; each after the first adds as many again, "
                              "beliefs that the policy so far meets, and solves on from its vectors", low=1,
                              high=20)
    pbvi_tol: float = option(1e-3, "pbvi: stop when no belief's value rises by more than this in a stage",
                             low=0.0, high=1.0, low_open=True)
    record_seeds: int = option(1, "record every step of the first this many seeds", low=0, high=100_000)
    export_pomdp: str = option(None, "write the maze's POMDP to this .POMDP file and stop", kind=str,
                               optional=True)
    record_video: bool = option(False, "also log the top camera into the recording as a video the viewer plays "
                                "(each recorded seed and policy, with its belief)")
    video_size: str = option("240x240", "--record-video's frame size, WIDTHxHEIGHT")

    def check(self) -> None:
        from sim.layouts import load_layout
        check_video_size(self.video_size)
        try:
            lay = load_layout(self.layout)
        except ValueError as exc:
            raise ConfigError(f"--layout: {exc}") from None
        for p in self.policies:
            if p.startswith("learned:"):
                path = Path(p[len("learned:"):])
                if not path.is_file():
                    raise ConfigError(f"--policies {p}: no agent file {path}")
            elif p not in POLICIES:
                raise ConfigError(f"--policies {p!r}: must be one of {', '.join(POLICIES)}, or learned:FILE")
        if "pbvi" in self.policies and lay.n_free > MAX_PBVI_CELLS:
            raise ConfigError(f"--layout {self.layout}: {lay.n_free} free cells; pbvi is for mazes of at most "
                              f"{MAX_PBVI_CELLS} (leave it out of --policies)")
        if not lay.goals:
            raise ConfigError(f"--layout {self.layout}: no goal cell to navigate to")
        corners = lay.n_free - len(lay.goals)  # the goal is terminal: no point mass there
        if "pbvi" in self.policies and self.pbvi_corners and self.pbvi_beliefs <= corners:
            raise ConfigError(f"--pbvi-beliefs = {self.pbvi_beliefs}: must be > {corners} on {self.layout} with "
                              f"--pbvi-corners (a point mass for each of its {corners} cells off the goal, and at "
                              "least one reached belief), or give --no-pbvi-corners")


@dataclass
class Episode:
    """One policy from one start: what happened at each step (t = 0 the start)."""

    policy: str
    seed: int
    poses: np.ndarray  # (T+1, 3) true x, y, yaw
    cells: np.ndarray  # (T+1,) true cell index
    beliefs: np.ndarray  # (T+1, K)
    actions: np.ndarray  # (T,)
    values: np.ndarray  # (T, A) the policy's score of each action
    errors: np.ndarray  # (T+1,) distance of the believed position from the truth (m)
    rewards: np.ndarray  # (T,)
    success: bool
    seconds: float  # deciding, over the episode
    gamma: float = 0.95
    informing: np.ndarray | None = field(default=None)  # dual: the steps it moved for information

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def discounted_return(self) -> float:
        return float(np.sum(self.rewards * self.gamma ** np.arange(len(self.rewards))))


class World:
    """The maze, its POMDP and Q, built once for every policy and seed."""

    def __init__(self, cfg: NavigateConfig):
        from estimation.maze.compare import MazeSetup
        from learning.pomdp import maze_pomdp, mdp_q
        o = cfg.range_outliers
        self.setup = MazeSetup(cfg.layout, slip=cfg.slip,
                               noise=dict(sigma_hit=cfg.range_sigma, p_short=o, p_max=o, p_rand=o),
                               model_noise=dict(sigma_hit=cfg.sigma_hit, p_short=0.05, p_max=0.02, p_rand=0.05))
        self.lay = self.setup.lay
        rewards = {f"reward_{k}": v for k, v in self.setup.env.unwrapped.rewards.items()}
        self.model = maze_pomdp(self.lay, slip=cfg.slip, flip=cfg.flip, gamma=cfg.gamma, **rewards)
        self.Q = mdp_q(self.model)
        self.centres = np.array([self.lay.cell_to_world(c) for c in self.lay.free_cells])
        self.starts = [c for c in self.lay.free_cells if c not in self.lay.goals]


def make_policies(cfg: NavigateConfig, world: World) -> tuple[dict, dict]:
    """``{name: policy}`` (``oracle`` is None: it acts on the true cell) and what building them cost."""
    import gymnasium as gym

    from learning import load_agent
    from learning.belief_policies import (
        QMDP,
        AlphaPolicy,
        Dual,
        MostLikelyState,
        Voting,
    )
    from learning.pbvi import pbvi
    from sim.discretize import MazeCells
    out, cost = {}, {}
    for name in cfg.policies:
        t0 = time.perf_counter()
        if name == "oracle":
            out[name] = None
        elif name == "mls":
            out[name] = MostLikelyState(world.Q)
        elif name == "qmdp":
            out[name] = QMDP(world.Q)
        elif name == "voting":
            out[name] = Voting(world.Q)
        elif name == "dual":
            out[name] = Dual(world.model, world.Q, threshold=cfg.threshold, moves=(1, 2, 3, 4))
        elif name == "pbvi":
            alphas = pbvi(world.model, n_beliefs=cfg.pbvi_beliefs, corners=cfg.pbvi_corners,
                          rounds=cfg.pbvi_rounds, tol=cfg.pbvi_tol, seed=cfg.seed)
            out[name] = AlphaPolicy(alphas, world.model.n_actions)
        else:  # learned:FILE, checked against this maze
            path = name[len("learned:"):]
            env = MazeCells(gym.make("testbed/Maze-v0", layout=cfg.layout, slip=cfg.slip))
            try:
                agent = load_agent(path, env)
            except ValueError as exc:
                raise ConfigError(f"--policies: {exc}") from None
            finally:
                env.close()
            out[name] = MostLikelyState(agent.q)
        cost[name] = time.perf_counter() - t0
    return out, cost


def _observe(model, b: np.ndarray, z: int) -> np.ndarray:
    """The start's reading: b ∝ b O(z | s) (the maze's readings do not depend on the action)."""
    post = b * model.O[0, :, z]
    return post / post.sum() if post.sum() > 0 else b


def run_episode(cfg: NavigateConfig, world: World, name: str, policy, seed: int) -> Episode:
    """``policy`` (None: the oracle) from seed ``seed``'s start until the goal or ``max_steps``."""
    from estimation.maze.mcl import KLD, MCL
    from sim.maze_model import read_symbol
    lay, model, env = world.lay, world.model, world.setup.env
    rng = np.random.default_rng(seed)
    start = world.starts[int(rng.integers(len(world.starts)))]
    obs, info = env.reset(seed=seed, options={"start": start})
    s0 = lay.cell_index(start)
    mcl, compass = None, cfg.compass_sd or None
    if cfg.belief == "hmm":
        b = model.start.copy() if cfg.global_localization else np.eye(model.n_states)[s0]
        b = _observe(model, b, read_symbol(obs, lay.cell_size))
    else:
        kld = KLD(min_particles=2000, max_particles=100_000 if cfg.global_localization else 20_000)
        init = None if cfg.global_localization else \
            obs[[0, 1, 4]] + rng.standard_normal((kld.min_particles, 3)) * 0.05
        mcl = MCL(world.setup.walls, n=kld.max_particles if init is None else kld.min_particles, slip=cfg.slip,
                  sensor=world.setup.sensor("beam"), init=init, kld=kld, compass_sd=compass, seed=rng)
        mcl.update(obs[5:], heading=None if compass is None else float(obs[4]))
        b = model.condition(_normalised(mcl.cell_belief()))
    poses, cells, beliefs, errors = [obs[[0, 1, 4]]], [s0], [b], [_error(world, mcl, b, obs)]
    actions, values, rewards, informing = [], [], [], []
    spent, success = 0.0, False
    for _ in range(cfg.max_steps):
        t0 = time.perf_counter()
        v = world.Q[cells[-1]] if policy is None else policy.values(b)
        a = int(np.argmax(v))
        spent += time.perf_counter() - t0
        informing.append(bool(getattr(policy, "informing", False)))
        obs, r, terminated, truncated, info = env.step(a)
        actions.append(a)
        values.append(np.asarray(v, dtype=np.float64))
        rewards.append(r)
        if mcl is None:
            b, _ = model.update(b, a, read_symbol(obs, lay.cell_size))
        else:
            mcl.predict(a)
            mcl.update(obs[5:], heading=None if compass is None else float(obs[4]))
            b = _normalised(mcl.cell_belief())
        if not terminated:
            b = model.condition(b)  # it goes on, so it is not at the goal
        poses.append(obs[[0, 1, 4]])
        cells.append(lay.cell_index(info["cell"]))
        beliefs.append(b)
        errors.append(_error(world, mcl, b, obs))
        if terminated:
            success = True
            break
        if truncated:  # unstable physics
            break
    return Episode(name, seed, np.array(poses), np.array(cells), np.array(beliefs), np.array(actions, dtype=np.int64),
                   np.array(values), np.array(errors), np.array(rewards), success, spent, cfg.gamma,
                   np.array(informing))


def _normalised(b: np.ndarray) -> np.ndarray:
    total = b.sum()
    return b / total if total > 0 else np.full(len(b), 1.0 / len(b))


def _error(world: World, mcl, b: np.ndarray, obs: np.ndarray) -> float:
    """How far the believed position is from the truth: MCL's estimate, or the most likely cell's centre."""
    est = mcl.estimate()[0][:2] if mcl is not None else world.centres[int(np.argmax(b))]
    return float(math.hypot(est[0] - obs[0], est[1] - obs[1]))


def _ci95(v) -> float:
    v = np.asarray(v, dtype=np.float64)
    return float(1.96 * v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.nan


def summarise(name: str, episodes: list[Episode]) -> dict:
    """A policy's row: success rate; steps to the goal (median and mean with 95% CI, over the
    successes); discounted return (mean, 95% CI, over every run); mean localisation error; ms per decision."""
    steps = [e.steps for e in episodes if e.success]
    returns = [e.discounted_return for e in episodes]
    decisions = sum(e.steps for e in episodes)
    return {"policy": name, "seeds": len(episodes), "success": float(np.mean([e.success for e in episodes])),
            "steps_median": float(np.median(steps)) if steps else math.nan,
            "steps_mean": float(np.mean(steps)) if steps else math.nan, "steps_ci": _ci95(steps) if steps else math.nan,
            "return": float(np.mean(returns)), "return_ci": _ci95(returns),
            "error": float(np.mean(np.concatenate([e.errors for e in episodes]))),
            "ms_per_decision": 1e3 * sum(e.seconds for e in episodes) / max(decisions, 1)}


#: the figures of :func:`summarise` that a re-run reproduces bit for bit (not the timings)
DETERMINISTIC = ("success", "steps_median", "steps_mean", "steps_ci", "return", "return_ci", "error")


def markdown_table(rows: list[dict]) -> str:
    def num(v, fmt):
        return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

    out = ["| policy | success | steps to goal (median) | steps (mean, 95% CI) | discounted return (95% CI) | "
           "localisation error | ms/decision |", "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['policy']} | {100 * r['success']:.0f}% of {r['seeds']} | {num(r['steps_median'], '.0f')} | "
                   f"{num(r['steps_mean'], '.1f')} ± {num(r['steps_ci'], '.1f')} | {num(r['return'], '.2f')} ± "
                   f"{num(r['return_ci'], '.2f')} | {num(r['error'], '.2f')} m | {r['ms_per_decision']:.3f} |")
    return "\n".join(out)


@dataclass
class NavigateResult:
    seeds: list
    episodes: dict  # policy -> [Episode] in seed order
    build_seconds: dict

    def rows(self) -> list[dict]:
        return [summarise(name, eps) for name, eps in self.episodes.items() if eps]


def compare(cfg: NavigateConfig, world: World, policies: dict, *, on_seed=None, progress: bool = False) -> NavigateResult:
    """Every policy from every seed's start; ``on_seed(i, result)`` when seed i is done by all."""
    from tqdm import tqdm
    seeds = list(range(cfg.seed, cfg.seed + cfg.seeds))
    result = NavigateResult(seeds, {name: [] for name in policies}, {})
    for i, seed in enumerate(tqdm(seeds, unit="seed", leave=False, disable=not progress)):
        for name, policy in policies.items():
            result.episodes[name].append(run_episode(cfg, world, name, policy, seed))
        if on_seed is not None:
            on_seed(i, result)
    return result


def run(cfg: NavigateConfig, *, out: Path, stem: str, progress: bool = False, metadata: dict | None = None):
    """Compare the policies; record to ``out/stem.rrd``, the table to ``stem.csv`` and ``stem.json``.
    Each seed is recorded as soon as every policy has run from it; Ctrl-C keeps the finished seeds."""
    from estimation.cart.compare import write_rows
    from learning.pomdp import MAZE_ACTIONS
    from learning.record import log_navigation_summary, log_navigation_walk
    from sim.recording import Recorder, claim_path

    from .blueprints import of_config
    from .reports import log_report
    world = World(cfg)
    policies, cost = make_policies(cfg, world)  # a bad agent file fails before any file is created
    rrd = claim_path(out, stem, ".rrd", also=(".csv", ".json"))
    meta = {"kind": "navigate", "seed": cfg.seed, "config": to_dict(cfg), **(metadata or {})}
    so_far: list = []  # (seeds done, the result then)

    def seed_done(i, result):
        with deferred():
            if i < cfg.record_seeds:
                for eps in result.episodes.values():
                    log_navigation_walk(recorder, world.lay, eps[i], MAZE_ACTIONS)
            so_far[:] = [(i + 1, result)]

    def finish(result, k):
        rows = [summarise(name, eps[:k]) for name, eps in result.episodes.items()]
        log_navigation_summary(recorder, rows, DETERMINISTIC)
        log_report(recorder, markdown_table(rows))
        write_rows(rows, rrd.with_suffix(".csv"))
        write_rows(rows, rrd.with_suffix(".json"))
        return rows

    with Recorder(rrd, metadata=meta, blueprint=of_config("navigate", cfg)) as recorder:
        try:
            result = compare(cfg, world, policies, on_seed=seed_done, progress=progress)
        except KeyboardInterrupt:
            k, partial = so_far[0] if so_far else (0, None)
            recorder.progress.update(seeds_done=k, seeds=cfg.seeds)
            if not k:
                raise Interrupted(f"before the first of {cfg.seeds} seeds was done; the recording {rrd} holds its "
                                  "metadata only") from None
            rows = finish(partial, k)
            raise Interrupted(f"after {k} of {cfg.seeds} seeds; kept the recording {rrd} and the table over "
                              f"the finished seeds, {rrd.with_suffix('.csv')}", report=markdown_table(rows)) from None
        result.build_seconds = cost
        rows = finish(result, cfg.seeds)
        if cfg.record_video:
            log_run_video(recorder, parse_size(cfg.video_size))
    return result, rows, rrd


def prefix_config(cfg: NavigateConfig, rec) -> NavigateConfig:
    """For a recording of part of its run: the seeds it finished."""
    from dataclasses import replace
    done = (rec.status or {}).get("seeds_done")
    return replace(cfg, seeds=int(done)) if done else cfg


# -- sweep metrics -----------------------------------------------------------------------------
#: a navigate sweep's metrics in table order: groups are ranked by the first, ties broken by the next
#: (True: larger is better, False: smaller, None: not ranked)
SWEEP_COLUMNS = (("success", True), ("steps_median", False), ("return", True), ("loc_error", False))


def sweep_metrics(cfg: NavigateConfig, out: Path, probe_every: int) -> tuple[dict, None]:
    """One sweep cell: each policy's success rate, median steps, return and mean localisation
    error (``loc_error``: a row's ``error`` is its failure message), labelled by policy where the
    cell runs more than one; no curve."""
    from .sweep.metrics import flat_metrics
    _, rows, _ = run(cfg, out=out, stem="cell")
    return flat_metrics(rows, ["policy"] if len(rows) > 1 else [],
                        {"success": "success", "steps_median": "steps_median", "return": "return",
                         "loc_error": "error"}), None
