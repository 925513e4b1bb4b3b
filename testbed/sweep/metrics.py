"""One cell: its config built and run in a worker, its metrics the experiment's own, its row.

Each experiment gives its metrics in its own module: ``sweep_metrics(cfg, out, probe_every)``
returns ``(metrics, curve)`` (a dict of numbers; the return of each episode, or None), and
:data:`testbed.experiments.SWEEP_METRICS` registers it with the experiment's metric columns.
:func:`run_cell` looks it up there; a cell that raises is a failed row, not the end of the
sweep. :func:`flat_metrics` names the metrics of the several rows that one cell runs (two
filters, three scenarios) ``label.metric``.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from ..config import from_dict
from .spec import _cls


def flat_metrics(rows: list[dict], keys: list[str], columns: dict[str, str]) -> dict:
    """The rows' metrics under ``label.metric``, the label from the row keys ``keys`` — those a cell
    itself runs several of (two filters, three scenarios). What the sweep varies from cell to cell is
    a column of the table instead, so every cell of a sweep has the same metric columns."""
    if len(rows) > 1 and not keys:
        raise ValueError("several rows need a label")
    out = {}
    for row in rows:
        label = ".".join(str(row[k]) for k in keys if row.get(k) not in (None, ""))
        out.update({(f"{label}.{new}" if label else new): row[old] for new, old in columns.items()})
    return out


def _experiment_metrics(experiment: str, cfg, out: Path, probe_every: int) -> tuple[dict, list | None]:
    """The experiment's own ``sweep_metrics`` (its module's, registered in :mod:`testbed.experiments`)."""
    from ..experiments import SWEEP_METRICS
    return SWEEP_METRICS[experiment].metrics(cfg, out, probe_every)


def run_cell(job: dict) -> dict:
    """One cell, in a worker: build its config, run it, return its row (never raises)."""
    t0 = time.perf_counter()
    row = {"cell": job["id"], "replicate": job["replicate"], "seed": job["seed"], **job["params"]}
    if job["record_dir"]:
        scratch = Path(job["record_dir"]) / job["id"]
        shutil.rmtree(scratch, ignore_errors=True)  # a killed earlier attempt's partial recording
    else:
        scratch = Path(tempfile.mkdtemp(prefix="cell-"))
    try:
        cfg = from_dict(_cls(job["experiment"]), job["config"], f"cell {job['id']}")
        metrics, curve = _experiment_metrics(job["experiment"], cfg, scratch, job["probe_every"])
        row.update(metrics, status="ok", error="")
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # a failed cell is a row, not the end of the sweep
        curve = None
        row.update(status="failed", error=f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
    finally:
        if not job["record_dir"]:
            shutil.rmtree(scratch, ignore_errors=True)
    row["wall_time"] = time.perf_counter() - t0
    row["_curve"] = curve
    return row
