"""Sweep throughput: a 64-cell learning sweep, serial against the process pool (and Ray).

    python bench/sweep.py [--workers 2] [--ray] [--repeats 3]

Then a small sweep the way a user starts one, ``testbed sweep`` in a fresh process (imports,
spec checks and the pool's start-up included): 12 cells of about 0.3 s, serial against the
default backend, each timed ``--repeats`` times, interleaved, median. Targets (issue 25): the
default backend ≤ 0.8× serial on 12 cells, ≤ 0.55× on 64.

Each backend runs the 64 cells ``--repeats`` times, interleaved, and the median is shown with
each repeat's ratio to the serial run beside it. The cells: Q-learning and SARSA × α ∈ {0.1, 0.3, 0.5, 0.7} × 8 seeds on Maze-v0 ``grid3x3``
(slip 0.2, 120 episodes each). Both backends run the same cells into fresh folders in this
run; the table is checked to be the same bit for bit. Target (issue 12): the process pool
with 2 workers takes ≤ 0.6× the serial time on a 2-core machine. The overhead per cell —
scheduling plus writing its row — is the wall time not spent inside the cells, per cell.
"""

from __future__ import annotations

import argparse
import pickle
import tempfile
import time
from pathlib import Path

try:
    import _isolate  # noqa: F401
except ImportError:  # a spawned sweep worker re-imports this file with bench/ already off its path
    pass

from testbed import sweep

SPEC = """
experiment = "learn"
seeds = 8
seed = 1

[base]
env = "testbed/Maze-v0"
episodes = 120
eval_episodes = 5
env_kwargs = { layout = "grid3x3", slip = 0.2 }

[grid]
alpha = [0.1, 0.3, 0.5, 0.7]
algorithm = ["q-learning", "sarsa"]
"""


SMALL = SPEC.replace("seeds = 8", "seeds = 3").replace("alpha = [0.1, 0.3, 0.5, 0.7]", "alpha = [0.1, 0.5]")


def small_sweep(tmp: Path, workers: int, repeats: int) -> None:
    """12 cells through the command, in fresh processes: what a user waits for."""
    import statistics
    import subprocess
    import sys
    path = tmp / "small.toml"
    path.write_text(SMALL)
    times: dict[str, list[float]] = {"serial": [], "process": []}
    for k in range(repeats):
        for backend in times:
            out = tmp / f"small-{backend}-{k}"
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "testbed.cli", "sweep", str(path), "--out", str(out), "--backend",
                            backend, "--workers", str(workers), "--quiet"], check=True, capture_output=True)
            times[backend].append(time.perf_counter() - t0)
    ser, pool = statistics.median(times["serial"]), statistics.median(times["process"])
    print(f"12-cell sweep through `testbed sweep` (fresh process, median of {repeats}): serial {ser:.2f} s, "
          f"process pool ({workers} workers) {pool:.2f} s, {pool / ser:.2f}x serial (target <= 0.8x)")


def timed(spec, out: Path, **kw) -> tuple[float, dict]:
    t0 = time.perf_counter()
    res = sweep.sweep(spec, out, **kw)
    return time.perf_counter() - t0, res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--ray", action="store_true", help="also time the Ray backend (local cluster)")
    p.add_argument("--repeats", type=int, default=3, help="runs of each backend, interleaved, in each sweep")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path = tmp / "spec.toml"
        path.write_text(SPEC)
        spec = sweep.load_spec(path)
        backends = [("serial", dict(backend="serial")),
                    (f"process, {args.workers} workers", dict(backend="process", workers=args.workers))] + \
                   ([(f"ray, {args.workers} CPUs", dict(backend="ray", workers=args.workers))] if args.ray else [])
        runs: dict[str, list] = {name: [] for name, _ in backends}
        for k in range(args.repeats):  # interleaved: a machine that slows down slows every backend
            for name, kw in backends:
                runs[name].append(timed(spec, tmp / f"{name.split(',')[0]}-{k}", **kw))
        results = {name: sorted(r, key=lambda tr: tr[0])[len(r) // 2] for name, r in runs.items()}
        base_t, base = results["serial"]
        job = sweep._jobs(spec, sweep.cells(spec)[:1], None)[0]
        row = dict(base["rows"][0])
        curve = row.pop("_curve") or []
        print(f"what travels per cell: the job {len(pickle.dumps(job))} bytes; back, the row "
              f"{len(pickle.dumps(row))} bytes and the curve {len(pickle.dumps(curve))} bytes "
              f"({len(curve)} episodes)")
        if args.ray:
            import ray
            t0 = time.perf_counter()
            ray.init(num_cpus=args.workers, include_dashboard=False, log_to_driver=False)
            t1 = time.perf_counter()
            ray.shutdown()
            print(f"a local Ray with {args.workers} CPUs: start {t1 - t0:.1f} s, shutdown "
                  f"{time.perf_counter() - t1:.1f} s")
        strip = [{k: v for k, v in r.items() if k != "wall_time"} for r in base["rows"]]
        print(f"64-cell learning sweep (grid3x3, 120 episodes a cell), same run, median of {args.repeats} interleaved:")
        for name, (t, res) in results.items():
            inside = sum(r["wall_time"] for r in res["rows"])
            workers = 1 if name == "serial" else args.workers
            overhead = (t * workers - inside) / len(res["rows"])
            same = all([{k: v for k, v in r.items() if k != "wall_time"} for r in res_k["rows"]] == strip
                       for _, res_k in runs[name])
            ratios = sorted(tr[0] / sr[0] for tr, sr in zip(runs[name], runs["serial"]))
            print(f"  {name:22s} {t:6.2f} s  {t / base_t:5.2f}x serial (each repeat: "
                  f"{', '.join(f'{r:.2f}' for r in ratios)})  cell {1e3 * inside / len(res['rows']):6.1f} ms"
                  f"  overhead {1e3 * overhead:6.1f} ms per cell  tables (every repeat) same as serial: {same}")
        print("  target: process pool <= 0.55x serial")
        small_sweep(tmp, args.workers, args.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
