"""Maze localisation at scale: the figures of ``testbed localize`` over 20 seeds per setting.

    python bench/localize.py [--seeds 20] [--only global,kld,kidnap,tracking]

With ``testbed localize``'s defaults (its config is their only source), on noisy ranges
(σ 0.05 m, 2% of each outlier kind), slip 0.2, walks of 40 moves:

- global localisation on ``labyrinth`` and on the random mazes ``random:9x9:1`` … ``:4``
  (a quarter of the seeds each), KLD-sampling against a fixed 20,000 particles;
- the kidnapped robot on ``labyrinth``: 60 moves, carried off at move 20, MCL with and
  without recovery;
- pose tracking from the known start: MCL against filterpy's UKF and the grid HMM.

Targets (issue 11): success ≥ 95% of 20 seeds within 40 moves; KLD ≤ 5,000 particles on
average with the success of a fixed 20,000; recovery ≥ 90% within 40 moves of the kidnap;
tracking RMSE ≤ 0.1 cell. Times are per step of the filter alone, same run.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import _isolate  # noqa: F401

from estimation.maze.compare import compare, markdown_table, summarise
from estimation.maze.mcl import KLD, Recovery
from testbed.localize import LocalizeConfig


def table(cfg: LocalizeConfig, layouts: list[str], seeds: int) -> list[dict]:
    """Every method of ``cfg`` on ``seeds`` walks shared out over ``layouts``; one row per method."""
    kld = None if cfg.particles != "kld" else KLD(epsilon=cfg.kld_epsilon, quantile=cfg.kld_quantile,
                                                  min_particles=cfg.min_particles, max_particles=cfg.max_particles)
    recovery = Recovery(cfg.alpha_slow, cfg.alpha_fast) if cfg.recovery != "off" else None
    per = -(-seeds // len(layouts))
    results = []
    for i, lay in enumerate(layouts):
        setup = dataclasses.replace(cfg, layout=lay).setup()
        results.append(compare(setup, cfg.methods, range(i * per, min(seeds, (i + 1) * per)),
                                          steps=cfg.steps, global_=cfg.global_localization, kidnap=cfg.kidnap,
                                          particles=None if kld else int(cfg.particles), kld=kld,
                                          recovery=recovery, both=cfg.recovery == "both",
                                          sensor=cfg.sensor_model, flip=cfg.flip, compass_sd=cfg.compass_sd or None))
    rows = []
    for m in results[0].tracks:
        walks = [w for r in results for w in r.walks]
        tracks = [t for r in results for t in r.tracks[m]]
        scores = [s for r in results for s in r.scores[m]]
        rows.append(summarise(m, walks, tracks, scores, global_=cfg.global_localization))
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--only", default="global,kidnap,tracking")
    args = p.parse_args(argv)
    only = set(args.only.split(","))
    base = LocalizeConfig(methods=["mcl"], seeds=args.seeds)
    random_mazes = [f"random:9x9:{k}" for k in range(1, 5)]
    runs = []
    if "global" in only:
        for layouts in (["labyrinth"], random_mazes):
            for particles in ("kld", "20000"):
                runs.append((f"global, {'labyrinth' if len(layouts) == 1 else 'random:9x9:1-4'}, particles "
                             f"{particles}", dataclasses.replace(base, global_localization=True, particles=particles),
                             layouts))
    if "kidnap" in only:
        runs.append(("kidnap at move 20 of 60, labyrinth, global start",
                     dataclasses.replace(base, global_localization=True, steps=60, kidnap=20, recovery="both"), ["labyrinth"]))
    if "tracking" in only:
        runs.append(("tracking from the known start, labyrinth",
                     dataclasses.replace(base, methods=["mcl", "ukf", "hmm"]), ["labyrinth"]))
    for name, cfg, layouts in runs:
        t0 = time.perf_counter()
        rows = table(cfg, layouts, args.seeds)
        print(f"\n### {name} ({args.seeds} seeds, {time.perf_counter() - t0:.0f} s)\n")
        print(markdown_table(rows), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
