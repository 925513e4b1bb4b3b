"""Frames per second of ``testbed video`` at 480×480, rendering and H.264 encoding together, and
what ``--record-video`` adds to a ``testbed learn`` run.

    python bench/video.py [--frames 300] [--exact-frames 20] [--layout labyrinth] [--learn-runs 5]

Three figures in one run, on the same walk of the maze robot (one move per frame through
free cells, seeded): the fast path (one MuJoCo render of the static maze, the robot drawn
per frame) without overlay; the same with a 10,000-particle cloud drawn each frame (the
clouds made beforehand, as a recording's would be read); and ``--exact`` (a full MuJoCo render
per frame). Each goes through :func:`testbed.video.render` into an MP4 in a temporary folder,
so the figure includes the one background render and the encoder's start and finish.
Reading a recorded cloud back (:func:`estimation.record.read_cloud`) is not in these figures.

Then ``testbed learn``'s default run (old_town, 300 episodes, every step recorded), without and
with ``--record-video`` at 240×240, alternately ``--learn-runs`` times each, two ways: the
command as a user runs it, in a fresh process (what the user waits for: the renderer starts
before the run's imports, so its own start-up overlaps theirs), and the run alone in this
process (from the start of ``run_one`` to the recording closed, every import already done,
so the renderer's start-up shows in full). Each figure is the ratio of the medians.

Targets (issue 23): ≥ 200 frames/s without overlay, ≥ 60 with the particles, ≤ 25% added
run time with ``--record-video``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import _isolate  # noqa: F401
import numpy as np


def walk(lay, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 3)`` poses: a random walk of the robot from cell to neighbouring free cell."""
    from sim.layouts import MOVES
    cell, out = lay.start, []
    for _ in range(n):
        a = int(rng.integers(1, 5))
        cell = lay.step(cell, a)
        x, y = lay.cell_to_world(cell)
        dr, dc = MOVES[a]
        out.append((x, y, float(np.arctan2(-dr, dc))))
    return np.array(out)


def clouds(lay, poses: np.ndarray, n: int, rng: np.random.Generator) -> list:
    """A cloud of ``n`` particles per frame around each pose, with random weights."""
    s = lay.cell_size
    out = []
    for p in poses:
        xy = p[:2] + rng.normal(0.0, 0.6 * s, (n, 2))
        out.append((np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)]), rng.random(n)))
    return out


def timed(track, overlays, exact: bool, folder: Path, size: int) -> float:
    from testbed.video import render
    t0 = time.perf_counter()
    n = render(track, folder / "bench.mp4", width=size, height=size, fps=10, overlays=overlays, exact=exact)
    return n / (time.perf_counter() - t0)


def learn_commands(n: int, folder: Path) -> tuple[float, float]:
    """Median seconds of ``testbed learn --quiet`` in a fresh process, without and with
    ``--record-video``, interleaved."""
    import subprocess
    import sys
    plain, video = [], []
    for k in range(n):
        for flag, times in (([], plain), (["--record-video"], video)):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "testbed.cli", "learn", "--quiet", "--out",
                            str(folder / f"cmd-{k}-{bool(flag)}"), *flag], check=True, capture_output=True)
            times.append(time.perf_counter() - t0)
    return float(np.median(plain)), float(np.median(video))


def learn_runs(n: int, folder: Path) -> tuple[float, float, int, int]:
    """Median seconds of the default learn run without and with ``--record-video``, the frames it
    logged and the bytes the video added to the recording."""
    from dataclasses import replace

    from sim.recording import read_recording
    from testbed.learn import LearnConfig, run_one
    plain, video, sizes = [], [], {}
    for k in range(n):
        for on, times in ((False, plain), (True, video)):
            cfg = replace(LearnConfig(), record_video=on)
            t0 = time.perf_counter()
            run = run_one(cfg, out=folder, stem=f"learn-{k}-{on}")
            times.append(time.perf_counter() - t0)
            sizes[on] = run.recording.stat().st_size
    frames = len(read_recording(run.recording).video("/video")[2])
    return float(np.median(plain)), float(np.median(video)), frames, sizes[True] - sizes[False]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--exact-frames", type=int, default=20)
    p.add_argument("--particles", type=int, default=10_000)
    p.add_argument("--layout", default="labyrinth")
    p.add_argument("--size", type=int, default=480)
    p.add_argument("--learn-runs", type=int, default=5, help="runs of each for the --record-video figure (0: skip)")
    args = p.parse_args()

    from sim.drawing import draw_points, weight_colors
    from sim.layouts import load_layout
    from sim.worlds import ROBOT, build_maze
    from testbed.video import Track

    rng = np.random.default_rng(0)
    lay = load_layout(args.layout)
    poses = walk(lay, args.frames, rng)
    cloud = clouds(lay, poses, args.particles, rng)

    def track(n: int) -> Track:
        def particles(frame, i, proj):
            pts, w = cloud[i]
            order = np.argsort(w, kind="stable")
            uv = proj(np.column_stack([pts[order, :2], np.full(len(order), ROBOT["z"])]))
            draw_points(frame, uv, weight_colors(w[order]), size=max(1, frame.shape[1] // 240))
        return Track(build_maze(lay).compile(), "top", ["robot"], np.arange(n), poses[:n], "bench", None,
                     {"particles": particles})

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        timed(track(10), [], False, folder, args.size)  # warm: imports, the GL context, ffmpeg's start
        fast = timed(track(args.frames), [], False, folder, args.size)
        cloudy = timed(track(args.frames), ["particles"], False, folder, args.size)
        exact = timed(track(args.exact_frames), [], True, folder, args.size)
        learn = learn_runs(args.learn_runs, folder) if args.learn_runs else None
        command = learn_commands(args.learn_runs, folder) if args.learn_runs else None
    print(f"maze {args.layout}, {args.size}x{args.size}, MP4 (H.264), rendering and encoding:")
    print("| path | frames | frames/s | target |")
    print("|---|---:|---:|---:|")
    print(f"| fast, no overlay | {args.frames} | {fast:.0f} | ≥ 200 |")
    print(f"| fast, {args.particles:,} particles | {args.frames} | {cloudy:.0f} | ≥ 60 |")
    print(f"| --exact (MuJoCo per frame) | {args.exact_frames} | {exact:.1f} | |")
    if learn is not None:
        plain, video, frames, extra = learn
        print(f"\ntestbed learn (defaults), median of {args.learn_runs} runs each, --record-video at 240x240 "
              f"({frames} frames, AV1, {extra / 1e3:.0f} kB added to the recording):")
        print("| run | seconds | ratio | target |")
        print("|---|---:|---:|---:|")
        cmd_plain, cmd_video = command
        print(f"| the command, without | {cmd_plain:.3f} | 1.00 | |")
        print(f"| the command, with --record-video | {cmd_video:.3f} | {cmd_video / cmd_plain:.2f} | ≤ 1.25 |")
        print(f"| the run in this process, without | {plain:.3f} | 1.00 | |")
        print(f"| the run in this process, with --record-video | {video:.3f} | {video / plain:.2f} | |")


if __name__ == "__main__":
    main()
