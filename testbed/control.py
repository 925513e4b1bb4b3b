"""``testbed control``: the cart tracked in closed loop on each estimator's estimate.

Every (scenario, estimator) runs the same seeds in the real ``Cart-v0``
(:mod:`estimation.cart.closed_loop`): read z, update, act on x̂, predict with the force. The
controller is the LQR tracker of :mod:`estimation.cart.control` (gain from the discrete Riccati
equation of the exact cart model) or a ``testbed learn`` Q-table agent of Cart-v0 acting on
the discretised estimate. The table gives the cost per step with its 95% CI and its ratio to
acting on the truth on the same seeds, the RMS tracking error, the share of saturated
steps, the share of runs that stay within 0.5 m, the estimator's RMSE inside the loop and the
time per step; on linear-Gaussian scenarios also the separation principle's predicted
excess cost beside the measured one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from estimation.cart import SCENARIOS
from estimation.cart.scenarios import ESTIMATORS, applicable, parse_estimator

from .config import ConfigError, option, to_dict
from .interrupt import Interrupted, deferred

if TYPE_CHECKING:
    from estimation.cart.model import CartProblem

#: scenarios where the separation principle's prediction holds (linear dynamics, Gaussian noise)
LINEAR_GAUSSIAN = ("gaussian",)
#: after this many steps the estimate has settled: Σ and the excess cost are measured from here
BURN_IN = 20

#: what ``run`` imports when it runs (this module imports only what its options name, so that
#: ``--help`` comes back at once): a sweep's pool preloads them, so its workers start with them
RUNS_WITH = (
    "estimation.cart.closed_loop", "estimation.cart.compare", "estimation.cart.control",
    "estimation.cart.model", "estimation.record", "gymnasium", "learning", "sim.discretize", "sim.recording",
    "testbed.blueprints", "testbed.reports", "testbed.sweep.metrics", "tqdm",
)


@dataclass
class ControlConfig:
    """Every knob of a closed-loop comparison; the only place their defaults live."""

    scenarios: list = option(["gaussian", "outliers", "range"], "cart scenarios, comma-separated", item=str,
                             choices=tuple(SCENARIOS))
    estimators: list = option(["truth", "kf", "ukf", "pf"], "estimators the controller acts on: " +
                              ", ".join(ESTIMATORS) + ", or lag:L (the particle filter's fixed-lag estimate of L "
                              "steps back)", item=str)
    controller: str = option("lqr", "lqr, or q-table:FILE (a testbed learn agent of testbed/Cart-v0, acting on "
                             "the discretised estimate)")
    seeds: int = option(10, "seeded runs per scenario; every estimator runs on each", low=1, high=100_000)
    seed: int = option(0, "first seed: runs use seed, seed+1, ..., seed+seeds-1", low=0, high=2**32 - 1)
    steps: int = option(200, "steps per run", low=BURN_IN + 2, high=1_000_000)
    target: str = option("sine", "what the cart tracks: a sinusoid, or seeded random waypoints",
                         choices=("sine", "waypoints"))
    disturbance: float = option(None, "random force on the cart, N (none: each scenario's, 0.5 N)", kind=float,
                                optional=True, low=0.0, high=10.0)
    q_pos: float = option(100.0, "LQR weight of the position error² (Q[0, 0])", low=0.0, high=1e6, low_open=True)
    q_vel: float = option(1.0, "LQR weight of the velocity error² (Q[1, 1])", low=0.0, high=1e6)
    r: float = option(0.01, "LQR weight of the force² (R)", low=0.0, high=1e6, low_open=True)
    particles: int = option(1000, "particles of pf, apf and lag:L", low=10, high=1_000_000)
    record_seeds: int = option(1, "record every step of the first this many seeds of each scenario", low=0,
                               high=100_000)

    def check(self) -> None:
        for e in self.estimators:
            try:
                parse_estimator(e)
            except ValueError as exc:
                raise ConfigError(f"--estimators: {exc}") from None
        if self.controller != "lqr":
            kind, _, path = self.controller.partition(":")
            if kind != "q-table" or not path:
                raise ConfigError(f"--controller {self.controller!r}: must be lqr or q-table:FILE")
            if not Path(path).is_file():
                raise ConfigError(f"--controller {self.controller}: no agent file {path}")
        for name in self.scenarios:
            if not any(applicable(parse_estimator(e)[0], name) for e in self.estimators):
                raise ConfigError(f"--estimators {','.join(self.estimators)}: none applies to scenario {name!r}")

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        return np.diag([self.q_pos, self.q_vel]), np.array([[self.r]])


class QTableController:
    """A tabular agent of Cart-v0 acting on an estimate: the estimate and the reference become the
    observation ``[x̂, v̂, x_target, v_target]``, the agent's discretiser bins it, and its greedy
    action's force level is applied."""

    def __init__(self, path: str, Q: np.ndarray, R: np.ndarray):
        import gymnasium as gym

        from learning import load_agent
        from sim.discretize import discretize
        try:
            agent = load_agent(path)
            if agent.env_id != "testbed/Cart-v0" or not agent.discretizer:
                raise ValueError(f"trained on {agent.env_id}, not testbed/Cart-v0 (train one with testbed learn "
                                 "--env testbed/Cart-v0)")
            raw = gym.make("testbed/Cart-v0", **(agent.env_kwargs or {}))
            self.env = discretize(raw, agent.discretizer)
            load_agent(path, self.env)  # the same world: its fingerprint and the table's shape
        except ValueError as exc:
            raise ConfigError(f"--controller q-table:{path}: {exc}") from None
        self.agent, self.Q, self.R = agent, Q, R
        self.u_max = float(raw.unwrapped.action_space.high[0])
        self._chain = []  # the wrappers between the raw env and the agent, outermost first
        e = self.env
        while isinstance(e, gym.Wrapper):
            self._chain.append(e)
            e = e.env

    def state(self, obs: np.ndarray) -> int:
        import gymnasium as gym
        for w in reversed(self._chain):  # innermost observation wrapper first
            if isinstance(w, gym.ObservationWrapper):
                obs = w.observation(obs)
        return int(obs)

    def act(self, x_hat: np.ndarray, r: np.ndarray, r_next: np.ndarray) -> tuple[float, bool]:
        import gymnasium as gym
        a = int(np.argmax(self.agent.q[self.state(np.array([x_hat[0], x_hat[1], r[0], r[1]]))]))
        for w in self._chain:  # outermost action wrapper first
            if isinstance(w, gym.ActionWrapper):
                a = w.action(a)
        u = float(np.ravel(a)[0])
        return u, abs(u) >= self.u_max


def make_controller(cfg: ControlConfig, problem: CartProblem):
    from estimation.cart.closed_loop import make_env
    from estimation.cart.control import Tracker
    Q, R = cfg.weights()
    if cfg.controller == "lqr":
        env = make_env(problem)
        return Tracker(problem.true_model, Q, R, u_max=float(env.action_space.high[0]))
    return QTableController(cfg.controller.partition(":")[2], Q, R)


def _ci95(v) -> float:
    v = np.asarray(v, dtype=np.float64)
    return float(1.96 * v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.nan


def summarise(scenario: str, estimator: str, runs: list, truth_runs: list | None, controller) -> dict:
    """A (scenario, estimator) row (see the module docstring)."""
    from estimation.cart.closed_loop import measured_sigma, paired_excess
    from estimation.cart.control import Tracker
    costs = np.array([r.cost for r in runs])
    row = {"scenario": scenario, "estimator": estimator, "seeds": len(runs), "cost": float(costs.mean()),
           "cost_ci": _ci95(costs), "ratio": math.nan, "rms_error": float(np.mean([r.rms_error for r in runs])),
           "saturated": float(np.mean([r.saturated.mean() for r in runs])),
           "within_05": float(np.mean([np.max(np.abs(r.truth[BURN_IN:, 0] - r.reference[BURN_IN:, 0])) < 0.5
                                       for r in runs])),
           "estimator_rmse": float(np.mean([r.estimator_rmse for r in runs])),
           "us_estimator": 1e6 * sum(r.seconds_estimator for r in runs) / sum(len(r.costs) for r in runs),
           "us_controller": 1e6 * sum(r.seconds_controller for r in runs) / sum(len(r.costs) for r in runs),
           "predicted_excess": math.nan, "measured_excess": math.nan, "measured_excess_ci": math.nan}
    if truth_runs is not None:
        by_seed = {r.seed: r for r in truth_runs}
        row["ratio"] = float(np.mean([r.cost / by_seed[r.seed].cost for r in runs]))
        if estimator != "truth" and scenario in LINEAR_GAUSSIAN and isinstance(controller, Tracker):
            row["predicted_excess"] = controller.excess(measured_sigma(runs, BURN_IN))
            row["measured_excess"], row["measured_excess_ci"] = paired_excess(runs, truth_runs, BURN_IN)
    return row


#: the figures of a row that a re-run reproduces bit for bit (not the timings)
DETERMINISTIC = ("cost", "cost_ci", "ratio", "rms_error", "saturated", "within_05", "estimator_rmse",
                 "predicted_excess", "measured_excess", "measured_excess_ci")


def markdown_table(rows: list[dict]) -> str:
    def num(v, fmt):
        return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

    theory = any(not math.isnan(r["predicted_excess"]) for r in rows)
    head = ("| scenario | estimator | cost/step (95% CI) | × truth | RMS error (m) | saturated | within 0.5 m | "
            "estimator RMSE (m) | µs/step: estimator, controller |")
    rule = "|---|---|---:|---:|---:|---:|---:|---:|---:|"
    if theory:
        head += " excess: predicted | measured (95% CI) |"
        rule += "---:|---:|"
    out = [head, rule]
    for r in rows:
        line = (f"| {r['scenario']} | {r['estimator']} | {num(r['cost'], '.4f')} ± {num(r['cost_ci'], '.4f')} | "
                f"{num(r['ratio'], '.3f')} | {num(r['rms_error'], '.4f')} | {100 * r['saturated']:.1f}% | "
                f"{100 * r['within_05']:.0f}% | {num(r['estimator_rmse'], '.4f')} | {r['us_estimator']:.0f}, "
                f"{r['us_controller']:.1f} |")
        if theory:
            line += (f" {num(r['predicted_excess'], '.4f')} | {num(r['measured_excess'], '.4f')} ± "
                     f"{num(r['measured_excess_ci'], '.4f')} |")
        out.append(line)
    return "\n".join(out)


def run(cfg: ControlConfig, *, out: Path, stem: str, progress: bool = False, metadata: dict | None = None):
    """Every (scenario, estimator) on every seed; record to ``out/stem.rrd``, the table to ``stem.csv``
    and ``stem.json``. Returns ``(runs, rows, recording)``. Each seed is recorded when every estimator
    has run on it; Ctrl-C keeps the finished seeds."""
    from tqdm import tqdm

    from estimation.cart.closed_loop import make_env, run_loop
    from estimation.cart.compare import write_rows
    from estimation.cart.model import CartProblem
    from estimation.record import log_control_rows, log_control_run
    from sim.recording import Recorder, claim_path

    from .blueprints import of_config
    from .reports import log_report
    problems = {name: CartProblem(name) for name in cfg.scenarios}
    controllers = {name: make_controller(cfg, p) for name, p in problems.items()}  # a bad agent fails here
    rrd = claim_path(out, stem, ".rrd", also=(".csv", ".json"))
    meta = {"kind": "control", "seed": cfg.seed, "config": to_dict(cfg), **(metadata or {})}
    seeds = list(range(cfg.seed, cfg.seed + cfg.seeds))
    runs: dict = {}
    done = [0]

    def rows_of(runs_):
        rows = []
        for (sc, est), rs in runs_.items():
            if rs:
                truth = runs_.get((sc, "truth"))
                rows.append(summarise(sc, est, rs, truth[:len(rs)] if truth else None, controllers[sc]))
        return rows

    def finish(rows):
        log_control_rows(recorder, rows, DETERMINISTIC)
        log_report(recorder, markdown_table(rows))
        write_rows(rows, rrd.with_suffix(".csv"))
        write_rows(rows, rrd.with_suffix(".json"))

    total = len(cfg.scenarios) * len(seeds)
    with Recorder(rrd, metadata=meta, blueprint=of_config("control", cfg)) as recorder, \
            tqdm(total=total, unit="seed", leave=False, disable=not progress) as bar:
        try:
            for sc, problem in problems.items():
                ests = [e for e in cfg.estimators if applicable(parse_estimator(e)[0], sc)]
                env = make_env(problem, target=cfg.target, disturbance_std=cfg.disturbance)
                Q, R = cfg.weights()
                for i, seed in enumerate(seeds):
                    seed_runs = {e: run_loop(problem, e, controllers[sc], seed=seed, steps=cfg.steps,
                                             n_particles=cfg.particles, env=env, Q=Q, R=R) for e in ests}
                    with deferred():
                        for e, r in seed_runs.items():
                            runs.setdefault((sc, e), []).append(r)
                            if i < cfg.record_seeds:
                                log_control_run(recorder, r)
                        done[0] += 1
                    bar.update(1)
        except KeyboardInterrupt:
            recorder.progress.update(runs_done=done[0], runs=total)
            if not done[0]:
                raise Interrupted(f"before the first of {total} seeds was done; the recording {rrd} holds its "
                                  "metadata only") from None
            rows = rows_of(runs)
            finish(rows)
            raise Interrupted(f"after {done[0]} of {total} runs (scenario × seed); kept the recording {rrd} and "
                              f"the table over them, {rrd.with_suffix('.csv')}", report=markdown_table(rows)) from None
        rows = rows_of(runs)
        finish(rows)
    return runs, rows, rrd


def prefix_config(cfg: ControlConfig, rec) -> ControlConfig:
    """For a recording of part of its run: the scenarios it reached (the first one's finished seeds
    when it stopped there)."""
    from dataclasses import replace
    done = (rec.status or {}).get("runs_done")
    if done is None:
        return cfg
    reached = -(-int(done) // cfg.seeds)
    return replace(cfg, scenarios=cfg.scenarios[:max(reached, 1)], seeds=min(cfg.seeds, max(int(done), 1)))


#: entities of a partial recording that the shortened re-run cannot reproduce
PARTIAL_IGNORE = ("/control/summary",)


# -- sweep metrics -----------------------------------------------------------------------------
#: a control sweep's metrics in table order: groups are ranked by the first, ties broken by the next
#: (True: larger is better, False: smaller, None: not ranked)
SWEEP_COLUMNS = (("cost", False), ("ratio", False), ("rms_error", False), ("saturated", False),
                 ("estimator_rmse", False))


def sweep_metrics(cfg: ControlConfig, out: Path, probe_every: int) -> tuple[dict, None]:
    """One sweep cell: each estimator's cost per step and its ratio, RMS tracking error, saturation and
    estimator RMSE, labelled by scenario and estimator where the cell runs more than one; no curve."""
    from .sweep.metrics import flat_metrics
    _, rows, _ = run(cfg, out=out, stem="cell")
    several = {"scenario": len(cfg.scenarios), "estimator": len(cfg.estimators)}
    return flat_metrics(rows, [k for k, n in several.items() if n > 1],
                        {"cost": "cost", "ratio": "ratio", "rms_error": "rms_error", "saturated": "saturated",
                         "estimator_rmse": "estimator_rmse"}), None
