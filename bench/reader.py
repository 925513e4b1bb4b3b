"""Reading a recording back: our pyarrow reader against rerun's DataFusion query API.

    python bench/reader.py [FILE.rrd]

Without a file it records a Q-learning run on Maze-v0 ``labyrinth`` long enough for
10,000+ env steps. Times, best of five, in the same process:

- ``read_recording`` + every ``Scalars`` series on the ``step`` timeline as numpy arrays
  (what ``replay``, ``--verify`` and ``plot`` do), the core install;
- the same series through ``RrdReader(path).stream().collect().reader(index="step",
  contents=…)`` converted to pyarrow, which needs ``pip install "rerun-sdk[catalog]"``
  (DataFusion and pandas); skipped when they are not installed.
"""

from __future__ import annotations

import _isolate  # noqa: F401  (keeps bench/learning.py from shadowing the learning package)
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def best(fn, repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    from sim.recording import read_recording
    if len(sys.argv) > 1:
        path = Path(sys.argv[1])
    else:
        from testbed.learn import LearnConfig, run
        tmp = Path(tempfile.mkdtemp())
        path = run(LearnConfig(env_kwargs={"layout": "labyrinth"}, episodes=60, eval_episodes=5), out=tmp,
                   stem="bench")[0].recording
    rec = read_recording(path)
    step_entities = [e for e in rec.entities if rec.timeline_of(e) == "step" and "Scalars:scalars" in rec.components(e)]
    steps = len(rec.series("/actions")[0])
    print(f"{path.name}: {path.stat().st_size / 1e6:.1f} MB, {steps} env steps, {len(step_entities)} Scalars "
          f"entities on the step timeline")

    def ours():
        r = read_recording(path)
        return [r.series(e) for e in step_entities]

    t_ours = best(ours)
    print(f"pyarrow reader (core install): {1e3 * t_ours:.1f} ms")
    try:
        import datafusion  # noqa: F401
    except ImportError:
        print("DataFusion query API: skipped (pip install \"rerun-sdk[catalog]\")")
        return
    from rerun.chunk import RrdReader

    def query():
        store = RrdReader(str(path)).stream().collect()
        df = store.reader(index="step", contents=step_entities)
        table = df.to_arrow_table()
        return [table.column(f"{e}:Scalars:scalars") for e in step_entities]

    t_q = best(query)
    print(f"DataFusion query API (rerun-sdk[catalog]): {1e3 * t_q:.1f} ms  ({t_q / t_ours:.2f}x the pyarrow reader)")
    np.testing.assert_equal(len(query()), len(ours()))


if __name__ == "__main__":
    main()
