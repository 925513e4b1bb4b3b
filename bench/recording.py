"""Recording benchmark: what recording every step adds to a ``Maze-v0`` run.

Runs the same seeded action sequence on ``Maze-v0`` (old_town) with and without
:class:`sim.recording.RecordRun` (every step: action, reward, return, observation,
qpos, qvel, the robot's pose; buffered and sent with ``send_columns``), alternating
the two so that drift on a shared machine hits both, and prints the medians and the
overhead. A naive variant that calls ``rec.log`` once per value per step is timed
too, for comparison. Target: recording adds at most 15%.

Run: ``python bench/recording.py [--steps 3000] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import rerun as rr

import sim  # noqa: F401
from sim.recording import Recorder, RecordRun


def run(actions, seed: int, folder: Path | None, naive: bool = False) -> float:
    env = gym.make("testbed/Maze-v0", layout="old_town")
    rec = None
    if folder is not None:
        rec = Recorder(folder / f"bench-{time.perf_counter_ns()}.rrd")
        if not naive:
            env = RecordRun(env, rec)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for k, a in enumerate(actions):
        obs, r, term, trunc, _ = env.step(a)
        if naive:  # one log call per value per step: what the buffered recorder avoids
            rec.rec.set_time("step", sequence=k)
            rec.rec.log("metrics/reward", rr.Scalars(r))
            rec.rec.log("actions", rr.Scalars(float(a)))
            rec.rec.log("sensors/observation", rr.Scalars(obs.copy()))
            rec.rec.log("physics/qpos", rr.Scalars(env.unwrapped.data.qpos.copy()))
        if term or trunc:
            env.reset()
    if rec is not None:
        rec.close()
    return (time.perf_counter() - t0) / len(actions)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    actions = np.random.default_rng(0).integers(5, size=args.steps).tolist()
    plain, recorded, naive = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeats):
            plain.append(run(actions, 0, None))
            recorded.append(run(actions, 0, Path(tmp)))
            naive.append(run(actions, 0, Path(tmp), naive=True))
    p_, r_, n_ = (float(np.median(x)) * 1e6 for x in (plain, recorded, naive))
    print(f"Maze-v0 old_town, {args.steps} steps, median of {args.repeats} (µs per step, close and flush included):")
    print(f"  no recording:                  {p_:8.1f}")
    print(f"  RecordRun (buffered, columns): {r_:8.1f}   +{100 * (r_ / p_ - 1):.1f}% (target <= 15%)")
    print(f"  naive rec.log per value:       {n_:8.1f}   +{100 * (n_ / p_ - 1):.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
