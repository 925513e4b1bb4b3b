"""Did a change keep the results? One small run of each experiment at REV and in this tree, compared.

    python bench/same_results.py REV [--keep DIR]

REV's code is checked out in a temporary git worktree and imported ahead of this tree's (its
``PYTHONPATH``); each experiment runs once from the same seeds under both, through the
``testbed`` command, and the recordings are compared with ``testbed diff`` (every entity,
bit for bit, metadata less run ids, times and versions) and the tables (CSV) column by column.
Timing columns (µs, ms per step) are expected to differ and are named, not counted. Exit code
0 when everything else is the same, 1 otherwise. For speed work: the results must not move.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMING = re.compile(r"^(us|ms)_|_seconds$|^wall_time$")

RUNS = {
    "learn": ["learn", "--kw", "layout=grid3x3", "--kw", "slip=0.2", "--episodes", "30",
              "--algorithm", "q-learning,sarsa-lambda"],
    "estimate": ["estimate", "--seeds", "2", "--filters", "kf,ukf,pf"],
    "smooth": ["estimate", "--seeds", "2", "--filters", "pf", "--smooth", "--scenarios", "gaussian"],
    "localize": ["localize", "--seeds", "2", "--global"],
    "identify": ["identify"],
    "navigate": ["navigate", "--layout", "grid3x3", "--seeds", "3", "--global", "--policies", "oracle,mls,qmdp,dual"],
    "control": ["control", "--seeds", "2", "--estimators", "truth,kf,pf,lag:3", "--scenarios", "gaussian,outliers"],
}


def run_all(out: Path, pythonpath: str | None) -> None:
    env = {**os.environ, "PYTHONPATH": pythonpath or ""}
    out.mkdir(parents=True, exist_ok=True)
    for name, args in RUNS.items():
        # run from the output folder: `-m` puts the working folder first on the path, which from
        # the checkout would shadow REV's code
        subprocess.run([sys.executable, "-m", "testbed.cli", *args, "--out", str(out / name), "--quiet"],
                       check=True, env=env, capture_output=True, cwd=out)


def _key(path: Path) -> str:  # the file's name without its time stamp
    return re.sub(r"-\d{8}-\d{6}", "", path.name)


def compare(old: Path, new: Path) -> bool:
    same = True
    for name in RUNS:
        a = {_key(p): p for p in (old / name).iterdir()}
        b = {_key(p): p for p in (new / name).iterdir()}
        for key in sorted(a):
            if key.endswith(".rrd"):
                res = subprocess.run([sys.executable, "-m", "testbed.cli", "diff", str(a[key]), str(b[key])],
                                     capture_output=True, text=True)
                lines = res.stdout.strip().splitlines()
                # the report's text holds the timing columns too: the CSV below says which differ
                differs = [ln for ln in lines[1:] if ln.strip() and "/meta/report/table" not in ln]
                ok = res.returncode == 0 or not differs
                print(f"{name}/{key}: {'same' if res.returncode == 0 else 'same but the report text' if ok else 'DIFFERENT'}")
                for ln in differs[:3]:
                    print("   ", ln)
                same &= ok
            elif key.endswith(".csv"):
                ra, rb = list(csv.DictReader(a[key].open())), list(csv.DictReader(b[key].open()))
                cols = {k for p, q in zip(ra, rb) for k in p if p[k] != q.get(k)} | ({"(rows)"} if len(ra) != len(rb) else set())
                timing = sorted(c for c in cols if TIMING.search(c))
                other = sorted(c for c in cols if not TIMING.search(c))
                print(f"{name}/{key}: {'same' if not other else 'DIFFERENT: ' + ', '.join(other)}"
                      + (f" (timing columns differ, as expected: {', '.join(timing)})" if timing else ""))
                same &= not other
    return same


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rev", help="the commit to compare with, e.g. HEAD~3")
    p.add_argument("--keep", type=Path, help="keep the runs in this folder")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        tree = Path(tmp) / "rev"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tree), args.rev], check=True)
        try:
            run_all(base / "old", str(tree))
            run_all(base / "new", None)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)
        same = compare(base / "old", base / "new")
    print("the results are the same" if same else "the results differ")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
