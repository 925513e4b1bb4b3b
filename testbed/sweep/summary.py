"""The summary recording: a sweep's groups, best first, in one ``.rrd`` file — and read back.

``--record summary`` writes ``OUT/summary.rrd`` (:func:`log_summary`); ``--record all`` also
keeps each cell's own recording in ``OUT/cells-rrd/ID/``. :func:`read_summary_metrics` and
:func:`read_summary_curves` read a summary back, for ``testbed plot``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .spec import Spec

#: ``--record``: nothing, the summary recording, or it and every cell's own recording
RECORD = ("none", "summary", "all")

#: the summary recording's root entity
SWEEP = "sweep"


def group_label(params: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in params.items()) or "all"


def log_summary(path: Path, spec: Spec, gs: list[dict], metadata: dict) -> Path:
    """Per group (best first) ``/sweep/gK/label`` (its parameters, static text), ``/sweep/gK/return``
    ``[mean − ci, mean, mean + ci]`` on the ``episode`` timeline (learn sweeps), and
    ``/sweep/gK/METRIC`` ``[mean, ci]`` at step 0."""
    import rerun as rr

    from sim.recording import Recorder
    from ..blueprints import blueprint
    with Recorder(path, metadata={"kind": "sweep", "experiment": spec.experiment, **metadata},
                  blueprint=blueprint("sweep", groups=len(gs))) as recorder:
        for i, g in enumerate(gs):
            base = f"{SWEEP}/g{i}"
            recorder.static(f"{base}/label", rr.TextDocument(group_label(g["params"])))
            curves = [c for c in g["_curves"] if c]
            if curves:
                n = min(len(c) for c in curves)
                arr = np.array([c[:n] for c in curves], dtype=np.float64)
                mean = arr.mean(axis=0)
                ci = 1.96 * arr.std(axis=0, ddof=1) / math.sqrt(len(arr)) if len(arr) > 1 else np.zeros(n)
                recorder.columns(f"{base}/return", np.column_stack([mean - ci, mean, mean + ci]),
                                 episode=np.arange(n))
            for m, v in g.items():
                if m in ("params", "cells", "failed", "_curves") or m.endswith("_ci"):
                    continue
                recorder.log(f"{base}/{m}", rr.Scalars([v, g.get(m + "_ci", math.nan)]), step=0)
    return path


def read_summary_metrics(rec) -> dict[str, dict[str, tuple[float, float]]]:
    """``{group label: {metric: (mean, ci)}}`` from a sweep's summary recording, best group first."""
    prefix = f"/{SWEEP}/g"
    groups_: dict[int, dict] = {}
    for entity in rec.entities:
        if not entity.startswith(prefix):
            continue
        head, _, metric = entity[len(prefix):].partition("/")
        if metric in ("label", "return") or not head.isdigit():
            continue
        mean, ci = rec.series(entity)[1][-1].tolist()
        groups_.setdefault(int(head), {})[metric.replace("\\", "")] = (mean, ci)
    return {(rec.text(f"{SWEEP}/g{k}/label") or f"g{k}"): groups_[k] for k in sorted(groups_)}


def read_summary_curves(rec) -> dict[str, np.ndarray]:
    """``{group label: (n, 3) [lo, mean, hi]}`` from a sweep's summary recording, best group first."""
    out = {}
    prefix = f"/{SWEEP}/g"
    found = [e for e in rec.entities if e.startswith(prefix) and e.endswith("/return")]
    for entity in sorted(found, key=lambda e: int(e[len(prefix):-len("/return")])):
        label = rec.text(entity[:-len("/return")] + "/label") or entity
        out[label] = rec.series(entity)[1]
    return out
