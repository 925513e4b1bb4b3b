"""Acting on the belief, measured: the targets of issue 20 in one run.

    python bench/navigate.py [--seeds 50] [--only navigate,active,tiger,calibration,cost]

- navigate: every policy from the same 50 seeded global starts on ``labyrinth`` and on the
  random maze ``random:9x9:1`` (slip 0.2, noisy ranges, the HMM's belief), with
  ``testbed navigate``'s defaults and 300 moves allowed; ``learned`` is a Q-learning agent
  trained by ``testbed learn`` on the true cells of the same maze;
- active: global localisation, 20 seeds of 40 moves, the random walk against the active one;
- tiger: PBVI's value at the start belief against SARSOP's 19.3714, and its simulated return;
- calibration: MCL's reported probability of its cell over 20 global walks (ECE);
- cost: a QMDP decision and an information-gain move at about 100 cells, and PBVI's solve
  time with 500 belief points.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import _isolate  # noqa: F401
import numpy as np


def navigate_table(layout: str, seeds: int, max_steps: int) -> str:
    from testbed import learn, navigate
    with tempfile.TemporaryDirectory() as tmp:
        lay_cfg = learn.LearnConfig(env_kwargs={"layout": layout, "slip": 0.2}, episodes=1500, decay_episodes=1000,
                                    eval_episodes=10, seed=7)
        t0 = time.perf_counter()
        agent = learn.run(lay_cfg, out=Path(tmp), stem="agent")[0]
        trained = time.perf_counter() - t0
        cfg = navigate.NavigateConfig(layout=layout, seeds=seeds, max_steps=max_steps, global_localization=True,
                                      policies=[*navigate.POLICIES, f"learned:{agent.saved}"], record_seeds=0)
        t0 = time.perf_counter()
        result, rows, _ = navigate.run(cfg, out=Path(tmp), stem="nav")
        spent = time.perf_counter() - t0
    for r in rows:
        if r["policy"].startswith("learned:"):
            r["policy"] = "learned (Q-learning, 1,500 episodes)"
    oracle = next(r for r in rows if r["policy"] == "oracle")["steps_median"]
    lines = [f"### {layout}: {seeds} global starts, at most {max_steps} moves ({spent:.0f} s; the agent trained in "
             f"{trained:.0f} s, PBVI solved in {result.build_seconds.get('pbvi', math.nan):.0f} s)", "",
             navigate.markdown_table(rows), ""]
    lines += [f"- {r['policy']}: median steps {r['steps_median'] / oracle:.2f}× the oracle's" for r in rows
              if r["policy"] != "oracle" and r["steps_median"] == r["steps_median"]]
    return "\n".join(lines)


def active_table(layout: str, seeds: int) -> str:
    from testbed import localize
    with tempfile.TemporaryDirectory() as tmp:
        cfg = localize.LocalizeConfig(layout=layout, seeds=seeds, steps=40, global_localization=True,
                                      methods=["mcl", "hmm"], walk=["random", "active"], record_seeds=0)
        _, rows, _ = localize.run(cfg, out=Path(tmp), stem="loc")
    from estimation.maze.compare import markdown_table
    return f"### active localisation on {layout}: {seeds} global walks of 40 moves\n\n" + markdown_table(rows)


def tiger() -> str:
    from learning.belief_policies import AlphaPolicy
    from learning.pbvi import pbvi
    from learning.pomdp_file import read_pomdp
    from sim.layouts import models_dir
    m = read_pomdp(models_dir() / "pomdp" / "tiger.pomdp")
    t0 = time.perf_counter()
    alphas = pbvi(m, n_beliefs=500, seed=0, tol=1e-9, max_stages=5000)
    spent = time.perf_counter() - t0
    v = alphas.value(m.start)
    ret = m.simulate(AlphaPolicy(alphas, m.n_actions), episodes=20_000, horizon=135, seed=1)
    ci = 1.96 * ret.std(ddof=1) / math.sqrt(len(ret))
    return (f"### tiger (γ = 0.95)\n\nPBVI value at the start belief {v:.4f} (SARSOP 19.3714: "
            f"{100 * (v / 19.3714 - 1):+.3f}%), {len(alphas.vectors)} vectors, {alphas.stages} stages, {spent:.1f} s; "
            f"simulated return {ret.mean():.3f} ± {ci:.3f} over 20,000 episodes of 135 steps")


def calibration(layout: str, seeds: int) -> str:
    from testbed import localize
    with tempfile.TemporaryDirectory() as tmp:
        cfg = localize.LocalizeConfig(layout=layout, seeds=seeds, steps=40, global_localization=True,
                                      methods=["mcl", "hmm"], record_seeds=0)
        results, rows, _ = localize.run(cfg, out=Path(tmp), stem="loc")
    return (f"### calibration on {layout}: {seeds} global walks of 40 moves\n\n"
            + localize.calibration(results))


def cost() -> str:
    from learning.belief_policies import QMDP, Dual
    from learning.pbvi import pbvi
    from learning.pomdp import expected_entropy, maze_pomdp, mdp_q
    m = maze_pomdp("random:7x7:1", slip=0.2, flip=0.1)
    Q = mdp_q(m)
    rng = np.random.default_rng(0)
    beliefs = rng.dirichlet(np.ones(m.n_states) * 0.1, size=2000)
    q = QMDP(Q)
    t0 = time.perf_counter()
    for b in beliefs:
        q(b)
    qmdp_us = 1e6 * (time.perf_counter() - t0) / len(beliefs)
    dual = Dual(m, Q, threshold=0.0, moves=(1, 2, 3, 4))
    t0 = time.perf_counter()
    for b in beliefs[:300]:
        dual(b)
    info_ms = 1e3 * (time.perf_counter() - t0) / 300
    t0 = time.perf_counter()
    for b in beliefs[:300]:
        expected_entropy(m, b)
    entropy_ms = 1e3 * (time.perf_counter() - t0) / 300
    solves = []
    for corners in (False, True):  # reached beliefs only; with a point mass on each cell (navigate's default)
        t0 = time.perf_counter()
        alphas = pbvi(m, n_beliefs=500, corners=corners, seed=0, tol=1e-3)
        solves.append(f"{time.perf_counter() - t0:.1f} s ({len(alphas.vectors)} vectors, {alphas.stages} stages, "
                      f"converged {alphas.converged})")
    return (f"### cost on random:7x7:1 ({m.n_states} cells, 5 actions, 16 observations)\n\n"
            f"- a QMDP decision: {qmdp_us:.1f} µs\n- an information-gain move (the dual lost): {info_ms:.3f} ms "
            f"(the expected entropies alone {entropy_ms:.3f} ms)\n- PBVI with 500 belief points: {solves[0]}; "
            f"with the {int((~m.terminal).sum())} cells' point masses among them: {solves[1]}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--max-steps", type=int, default=300)
    p.add_argument("--only", default="navigate,active,tiger,calibration,cost")
    args = p.parse_args()
    only = set(args.only.split(","))
    if "cost" in only:
        print(cost(), "\n", flush=True)
    if "tiger" in only:
        print(tiger(), "\n", flush=True)
    if "calibration" in only:
        print(calibration("labyrinth", 20), "\n", flush=True)
    if "active" in only:
        for lay in ("labyrinth", "random:9x9:1"):
            print(active_table(lay, 20), "\n", flush=True)
    if "navigate" in only:
        for lay in ("labyrinth", "random:9x9:1"):
            print(navigate_table(lay, args.seeds, args.max_steps), "\n", flush=True)


if __name__ == "__main__":
    main()
