"""How long the command takes to answer: help, usage errors and the listing of worlds.

    python bench/startup.py [--repeats 7]

Each command runs in a fresh interpreter (``python -m testbed.cli …``, as the ``testbed``
script does), from a warm disk cache (one untimed run first), ``--repeats`` times interleaved;
the median is reported beside the interpreter's own start-up (``python -c pass``) measured in
the same run. Targets (issue 25): ``testbed --help``, ``testbed learn --help`` and a usage
error each ≤ 0.3 s; every other command's help is timed too.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

import _isolate  # noqa: F401

COMMANDS = {
    "python -c pass (the interpreter alone)": ["-c", "pass"],
    "testbed --help": ["-m", "testbed.cli", "--help"],
    "testbed learn --help": ["-m", "testbed.cli", "learn", "--help"],
    "testbed learn --alpha x (usage error)": ["-m", "testbed.cli", "learn", "--alpha", "x"],
    **{f"testbed {c} --help": ["-m", "testbed.cli", c, "--help"]
       for c in ("estimate", "localize", "identify", "navigate", "control", "sweep", "video")},
    "testbed estimate --filters bogus (usage error)": ["-m", "testbed.cli", "estimate", "--filters", "bogus"],
    "testbed worlds": ["-m", "testbed.cli", "worlds"],
}


def once(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], capture_output=True)
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args()
    for cmd in COMMANDS.values():  # warm the disk cache
        once(cmd)
    times: dict[str, list[float]] = {name: [] for name in COMMANDS}
    for _ in range(args.repeats):
        for name, cmd in COMMANDS.items():
            times[name].append(once(cmd))
    base = statistics.median(times[next(iter(COMMANDS))])
    print(f"| command | median of {args.repeats} | beyond the interpreter's start-up |")
    print("|---|---:|---:|")
    for name, ts in times.items():
        m = statistics.median(ts)
        print(f"| `{name}` | {m:.3f} s | {m - base:+.3f} s |")
    print("\ntarget: help and usage errors <= 0.3 s each")


if __name__ == "__main__":
    main()
