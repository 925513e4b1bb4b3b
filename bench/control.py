"""What estimation costs in control: ``testbed control``'s table on 50 seeds, and the targets of
issue 21 in one run.

    python bench/control.py [--seeds 50] [--steps 200]

- (a) gaussian: KF and PF (N = 1,000) beside the truth, with the separation principle's
  predicted excess cost from each one's measured Σ against the measured excess (paired by seed);
  the fixed-lag PF at L = 1 and 5 shows the price of delay;
- (b) outliers: the PF's cost against the truth's, the KF beside it;
- (c) range: the PF and the UKF, and the share of runs that stay within 0.5 m;
- the controller's time per step against the estimator's own.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import _isolate  # noqa: F401


def main() -> None:
    from testbed import control
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--steps", type=int, default=200)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cfg = control.ControlConfig(scenarios=["gaussian", "outliers", "range"],
                                    estimators=["truth", "kf", "ukf", "pf", "lag:1", "lag:5"], seeds=args.seeds,
                                    steps=args.steps, record_seeds=0)
        t0 = time.perf_counter()
        _, rows, _ = control.run(cfg, out=Path(tmp), stem="c")
        spent = time.perf_counter() - t0
    print(f"{args.seeds} seeds of {args.steps} steps, sine target, LQR Q = diag({cfg.q_pos}, {cfg.q_vel}), R = {cfg.r}; "
          f"{spent:.0f} s\n")
    print(control.markdown_table(rows), "\n")
    for r in rows:
        if r["predicted_excess"] == r["predicted_excess"]:
            gap = r["measured_excess"] / r["predicted_excess"] - 1
            print(f"- {r['scenario']} {r['estimator']}: measured excess {r['measured_excess']:.4f} ± "
                  f"{r['measured_excess_ci']:.4f} against {r['predicted_excess']:.4f} predicted ({100 * gap:+.1f}%)")
        if r["estimator"] != "truth":
            print(f"- {r['scenario']} {r['estimator']}: cost {r['ratio']:.3f}× the truth's; the controller adds "
                  f"{100 * r['us_controller'] / r['us_estimator']:.1f}% to the estimator's step "
                  f"({r['us_controller']:.1f} of {r['us_estimator']:.0f} µs); within 0.5 m in {100 * r['within_05']:.0f}%")


if __name__ == "__main__":
    main()
