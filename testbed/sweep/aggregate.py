"""Aggregation: the rows in groups by their settings, the groups ranked, the markdown table.

The cells that differ only by seed are a group; each metric is summarised as its mean and
95% CI (:func:`groups`). :func:`rank` puts the best group first by the experiment's first
ranked metric, ties broken by the next. Each experiment names its metrics in table order,
and which way is better, in its own module (``SWEEP_COLUMNS``, registered in
:data:`testbed.experiments.SWEEP_METRICS`; :func:`metric_columns` looks them up).
"""

from __future__ import annotations

import json
import math

import numpy as np


def metric_columns(experiment: str) -> list[tuple[str, bool | None]]:
    """``experiment``'s metrics in table order; groups are ranked by the first, ties broken by the
    next (True: larger is better, False: smaller, None: not ranked)."""
    from ..experiments import SWEEP_METRICS
    return list(SWEEP_METRICS[experiment].columns)


def _ci(values: np.ndarray) -> float:
    v = values[np.isfinite(values)]
    return float(1.96 * v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.nan


def groups(rows: list[dict], params: list[str]) -> list[dict]:
    """Rows differing only by seed, each group's metrics as mean and 95% CI."""
    skip = {"cell", "replicate", "seed", "status", "error", "wall_time", "_curve", *params}
    by: dict = {}
    for row in rows:
        by.setdefault(json.dumps([row.get(p) for p in params]), []).append(row)
    out = []
    for key, members in by.items():
        ok = [r for r in members if r["status"] == "ok"]
        g = {"params": dict(zip(params, json.loads(key))), "cells": len(members), "failed": len(members) - len(ok)}
        metrics = sorted({k for r in ok for k in r if k not in skip and isinstance(r[k], (int, float))})
        for m in metrics:
            v = np.array([float(r.get(m, math.nan)) for r in ok])
            g[m] = float(np.nanmean(v)) if np.isfinite(v).any() else math.nan
            g[m + "_ci"] = _ci(v)
        curves = [r["_curve"] for r in ok if r.get("_curve")]
        g["_curves"] = curves
        out.append(g)
    return out


def _columns(experiment: str, gs: list[dict]) -> list[tuple[str, bool | None]]:
    """The metric columns of every group (a group whose cells all failed has none) in
    :func:`metric_columns` order, with their ``label.`` prefixes (``gaussian.PF.rmse``), then any others."""
    names = list(dict.fromkeys(k for g in gs for k in g if k not in ("params", "cells", "failed", "_curves")
                               and not k.endswith("_ci")))
    out = []
    for metric, larger in metric_columns(experiment):
        out += [(k, larger) for k in names if k == metric or k.endswith("." + metric)]
    return out + [(k, None) for k in names if k not in {c for c, _ in out}]


def _metric_value(g: dict, metric: str) -> float:
    """A group's value of ``metric``: the metric itself, or the mean over its labelled columns (every
    scenario × filter of an estimate cell, every method of a localize cell), NaN when it has none."""
    vals = [g[k] for k in g if (k == metric or k.endswith("." + metric)) and not k.endswith("_ci")]
    vals = [v for v in vals if isinstance(v, (int, float)) and not math.isnan(v)]
    return float(np.mean(vals)) if vals else math.nan


def rank(experiment: str, gs: list[dict]) -> list[dict]:
    """Best first: by the first ranked metric of :func:`metric_columns` (for several labelled columns
    of it, their mean: a swept setting that moves one filter's RMSE moves the mean by as much, the others'
    columns being the same in every group), ties broken by the next; NaN last."""
    keys = [(m, larger) for m, larger in metric_columns(experiment) if larger is not None]

    def order(g):
        out = []
        for m, larger in keys:
            v = _metric_value(g, m)
            out += [math.isnan(v), 0.0 if math.isnan(v) else (-v if larger else v)]
        return out
    return sorted(gs, key=order)


def markdown(experiment: str, gs: list[dict], params: list[str], *, width: int = 6) -> str:
    """The groups as a markdown table: parameters, cells, the first ``width`` metrics (mean ± 95% CI)."""
    if not gs:
        return "(no cells)"
    metrics = [k for k, _ in _columns(experiment, gs)][:width]
    lines = ["| " + " | ".join(params + ["cells"] + metrics) + " |",
             "|" + "---|" * len(params) + "---:|" + "---:|" * len(metrics)]
    for g in gs:
        cells_ = f"{g['cells']}" + (f" ({g['failed']} failed)" if g["failed"] else "")
        vals = []
        for m in metrics:
            v, ci = g.get(m, math.nan), g.get(m + "_ci", math.nan)
            vals.append("—" if math.isnan(v) else f"{v:.4g}" + ("" if math.isnan(ci) else f" ± {ci:.2g}"))
        lines.append("| " + " | ".join([str(g["params"][p]) for p in params] + [cells_] + vals) + " |")
    return "\n".join(lines)
