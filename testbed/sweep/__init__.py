"""``testbed sweep``: seeds × settings × worlds, one run per cell, on a process pool or a Ray cluster.

A spec (TOML) names the experiment, a base config, a grid (and/or random draws) of its
options, and the seeds::

    experiment = "learn"
    seeds = 5                       # or a list: [0, 1, 2]
    seed = 0                        # the master seed

    [base]
    env = "testbed/Maze-v0"
    episodes = 150
    env_kwargs = { layout = "grid3x3", slip = 0.2 }

    [grid]
    alpha = [0.1, 0.5]
    algorithm = ["q-learning", "sarsa"]
    "env_kwargs.layout" = ["grid3x3", "old_town"]

    [random]                        # optional: draws combined with every grid point
    count = 4
    gamma = { low = 0.9, high = 0.99 }
    epsilon = { low = 0.02, high = 0.3, log = true }

Every cell — a grid point × a seed — is one run of the experiment's config. Its seed comes
from the master seed and the cell's replicate through ``numpy.random.SeedSequence``: every
grid point runs on the same seeds (common random numbers), so that what differs between
two groups is their settings, not their noise, and a cell gives the same result bit for bit
on any backend, with any worker count, in any order, however the grid grows. Each finished cell's row is written atomically to
``OUT/cells/``; a sweep started again with the same spec and ``--out`` runs only the
missing cells. The table (``results.parquet``, ``results.csv``) has one row per cell; the
groups of cells that differ only by seed are summarised as mean ± 95% CI, best first.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import multiprocessing
import os
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ConfigError, _fields, from_dict, load_toml

SPEC_KEYS = ("experiment", "seeds", "seed", "base", "grid", "random", "probe_every")
BACKENDS = ("process", "serial", "ray")
RECORD = ("none", "summary", "all")

#: each experiment's metrics in table order; groups are ranked by the first, ties broken by the next
#: (True: larger is better)
METRICS = {
    "learn": [("success_rate", True), ("episodes_to_success", False), ("eval_return", True),
              ("final_return", True), ("mean_return", True), ("train_steps", False)],
    "estimate": [("rmse", False), ("vel_rmse", False), ("nees", None), ("nis", None), ("loglik", True)],
    "localize": [("success", True), ("rmse", False), ("converge", False), ("heading_deg", False)],
    "identify": [("damping_error", False), ("damping", None), ("sigma", None), ("tuned_rmse", False)],
    "control": [("cost", False), ("ratio", False), ("rms_error", False), ("saturated", False),
                ("estimator_rmse", False)],
    "navigate": [("success", True), ("steps_median", False), ("return", True), ("error", False)],
}


# -- the spec ------------------------------------------------------------------------------------
@dataclass
class Spec:
    experiment: str
    base: dict
    grid: dict  # dotted name -> list of values
    random: dict  # dotted name -> {low, high, log, int} or a list of choices
    count: int  # random draws per grid point (0: none)
    replicates: list  # the seed list: replicate ids
    seed: int  # master seed
    probe_every: int  # learn: episodes between greedy probes
    source: str

    def canonical(self) -> dict:
        return {"experiment": self.experiment, "base": self.base, "grid": self.grid, "random": self.random,
                "count": self.count, "seeds": self.replicates, "seed": self.seed, "probe_every": self.probe_every}


def _flatten(table: dict, prefix: str = "") -> dict:
    """``{"env_kwargs": {"layout": [...]}}`` → ``{"env_kwargs.layout": [...]}``."""
    out = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict) and not ({"low", "high"} & set(v)):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out


def _cls(experiment: str):
    from ..experiments import EXPERIMENTS
    return EXPERIMENTS[experiment][0]


def _check_name(cls, name: str, where: str) -> None:
    fields = {f.name: f for f in _fields(cls)}
    head, _, rest = name.partition(".")
    f = fields.get(head)
    if f is None:
        raise ConfigError(f"{where}: unknown parameter {name!r} for {cls.__name__} (known: "
                          f"{', '.join(sorted(fields))})")
    if head == "seed":
        raise ConfigError(f"{where}: {name!r} is set by the sweep for each cell (from the master seed and the "
                          "cell's key); set the sweep's top-level seed instead")
    if rest and f.metadata["kind"] is not dict:
        raise ConfigError(f"{where}: {name!r}: {head} is not a table, so it has no key {rest!r}")


def load_spec(path: Path) -> Spec:
    """The spec at ``path``, checked: unknown keys and parameters, empty lists, bad draws."""
    data = load_toml(Path(path))
    src = str(path)
    for k in data:
        if k not in SPEC_KEYS:
            raise ConfigError(f"{src}: unknown key {k!r} (known: {', '.join(SPEC_KEYS)})")
    from ..experiments import EXPERIMENTS
    experiment = data.get("experiment")
    if experiment not in EXPERIMENTS:
        raise ConfigError(f"{src}: experiment = {experiment!r}: must be one of {', '.join(EXPERIMENTS)}")
    cls = _cls(experiment)
    seeds = data.get("seeds", 1)
    if isinstance(seeds, bool) or not (isinstance(seeds, int) and seeds >= 1 or isinstance(seeds, list)
                                       and seeds and all(isinstance(s, int) and not isinstance(s, bool)
                                                         and s >= 0 for s in seeds)):
        raise ConfigError(f"{src}: seeds = {seeds!r}: must be a count >= 1 or a non-empty list of integers >= 0")
    replicates = list(range(seeds)) if isinstance(seeds, int) else list(seeds)
    if len(set(replicates)) != len(replicates):
        raise ConfigError(f"{src}: seeds = {seeds!r}: a seed is listed twice")
    master = data.get("seed", 0)
    if isinstance(master, bool) or not isinstance(master, int) or master < 0:
        raise ConfigError(f"{src}: seed = {master!r}: must be an integer >= 0")
    probe = data.get("probe_every", 10)
    if isinstance(probe, bool) or not isinstance(probe, int) or probe < 1:
        raise ConfigError(f"{src}: probe_every = {probe!r}: must be an integer >= 1")
    base = data.get("base", {})
    if not isinstance(base, dict):
        raise ConfigError(f"{src}: [base] must be a table of {cls.__name__} options")
    for name in base:
        _check_name(cls, name, f"{src}: [base]")
    grid = _flatten(data.get("grid", {}))
    for name, values in grid.items():
        _check_name(cls, name, f"{src}: [grid]")
        if not isinstance(values, list):
            raise ConfigError(f"{src}: [grid] {name} = {values!r}: must be a list of values")
        if not values:
            raise ConfigError(f"{src}: [grid] {name} = []: must name at least one value")
        dup = _repeated(values)
        if dup is not None:
            raise ConfigError(f"{src}: [grid] {name} lists {json.dumps(dup)} twice: each value must be a different "
                              "setting (replicates come from seeds)")
    rnd = dict(data.get("random", {}))
    count = rnd.pop("count", 0)
    if rnd and (isinstance(count, bool) or not isinstance(count, int) or count < 1):
        raise ConfigError(f"{src}: [random] count = {count!r}: must be an integer >= 1")
    rnd = _flatten(rnd)
    for name, d in rnd.items():
        _check_name(cls, name, f"{src}: [random]")
        if name in grid:
            raise ConfigError(f"{src}: {name!r} is both in [grid] and in [random]")
        if isinstance(d, list):
            if not d:
                raise ConfigError(f"{src}: [random] {name} = []: must name at least one choice")
            dup = _repeated(d)
            if dup is not None:
                raise ConfigError(f"{src}: [random] {name} lists the choice {json.dumps(dup)} twice")
            continue
        if not isinstance(d, dict) or set(d) - {"low", "high", "log", "int"} or not {"low", "high"} <= set(d):
            raise ConfigError(f"{src}: [random] {name} = {d!r}: must be a list of choices or "
                              "{ low = …, high = … } (optional log = true, int = true)")
        lo, hi = d["low"], d["high"]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in (lo, hi)) \
                or not lo < hi or (d.get("log") and lo <= 0):
            raise ConfigError(f"{src}: [random] {name}: needs finite low < high (and low > 0 with log), got "
                              f"low = {lo!r}, high = {hi!r}")
    spec = Spec(experiment, base, grid, rnd, int(count), replicates, int(master), int(probe), src)
    draws = [json.dumps(d, sort_keys=True) for d in _draws(spec)]
    if len(set(draws)) < len(draws):
        first = next(d for i, d in enumerate(draws) if d in draws[:i])
        raise ConfigError(f"{src}: [random] draws the same setting {first} twice in {count} draws (too few "
                          "choices or integers for the count): lower count, or widen the ranges")
    return spec


def _repeated(values: list):
    """The first value listed twice (compared as canonical JSON: 1 and 1.0 are one setting), or None."""
    seen = set()
    for v in values:
        key = json.dumps(v, sort_keys=True)
        if key in seen or (isinstance(v, float) and v.is_integer() and json.dumps(int(v)) in seen) \
                or (isinstance(v, int) and not isinstance(v, bool) and json.dumps(float(v)) in seen):
            return v
        seen.add(key)
    return None


# -- cells ---------------------------------------------------------------------------------------
@dataclass
class Cell:
    params: dict  # dotted name -> value
    replicate: int
    key: str  # canonical JSON of params and replicate
    id: str  # a short hash of the key: the row's file name
    seed: int  # from the master seed and the replicate: the same at every grid point


def _draws(spec: Spec) -> list[dict]:
    if not spec.random:
        return [{}]
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([spec.seed, 0x5EED])))
    out = []
    for _ in range(spec.count):
        d = {}
        for name, r in sorted(spec.random.items()):
            if isinstance(r, list):
                d[name] = r[int(rng.integers(len(r)))]
            elif r.get("int"):
                d[name] = int(rng.integers(int(r["low"]), int(r["high"]) + 1))
            elif r.get("log"):
                d[name] = float(math.exp(rng.uniform(math.log(r["low"]), math.log(r["high"]))))
            else:
                d[name] = float(rng.uniform(r["low"], r["high"]))
        out.append(d)
    return out


def cell_seed(master: int, key: str) -> int:
    """A seed from ``SeedSequence(master, spawn_key=…)`` of ``key``'s SHA-256 words (a cell's key is
    its replicate's, so grid points share their seeds)."""
    words = np.frombuffer(hashlib.sha256(key.encode()).digest()[:16], dtype=np.uint32).tolist()
    return int(np.random.SeedSequence(master, spawn_key=tuple(words)).generate_state(1)[0])


def cells(spec: Spec) -> list[Cell]:
    names = sorted(spec.grid)
    points = [dict(zip(names, combo)) for combo in itertools.product(*(spec.grid[n] for n in names))]
    out = []
    for point in points:
        for draw in _draws(spec):
            params = {**point, **draw}
            for r in spec.replicates:
                key = json.dumps({"params": params, "replicate": r}, sort_keys=True)
                out.append(Cell(params, r, key, hashlib.sha256(key.encode()).hexdigest()[:16],
                                cell_seed(spec.seed, json.dumps({"replicate": r}))))
    return out


def cell_config(spec: Spec, cell: Cell) -> dict:
    """The experiment's config, as a dict, for one cell: base, then the cell's parameters, then its seed."""
    data = json.loads(json.dumps(spec.base))
    for name, value in cell.params.items():
        head, _, rest = name.partition(".")
        if rest:
            data.setdefault(head, {})[rest] = value
        else:
            data[head] = value
    data["seed"] = cell.seed
    return data


def check_cells(spec: Spec, todo: list[Cell]) -> None:
    """Every cell's config built and checked before anything runs; the first bad one is named."""
    cls = _cls(spec.experiment)
    seen, worlds = set(), set()
    for cell in todo:
        key = json.dumps(cell.params, sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        where = f"{spec.source}: cell {cell.params}"
        cfg = from_dict(cls, cell_config(spec, cell), where)
        if spec.experiment == "learn":  # the world itself, made once per distinct one (a layout that is not there)
            from .. import learn
            world = json.dumps([cfg.env, cfg.env_kwargs, cfg.discretizer, cfg.algorithm], sort_keys=True)
            if world not in worlds:
                worlds.add(world)
                try:
                    learn.check_world(cfg)
                except ConfigError as exc:
                    raise ConfigError(f"{where}: {exc}") from None


# -- one cell ------------------------------------------------------------------------------------
def _learn_metrics(cfg, out: Path, probe_every: int) -> tuple[dict, list]:
    from learning import evaluate
    from .. import learn
    algo = cfg.algorithm[0]
    probe_env, _ = learn.build(cfg, algo)
    first = [math.nan]

    def probe(ep, stats, agent):
        if math.isnan(first[0]) and (ep + 1) % probe_every == 0:
            e = evaluate(probe_env, agent, 1, seed=cfg.seed + 20_000 + ep, max_steps=cfg.max_steps)
            if e.success_rate > 0:
                first[0] = float(ep + 1)

    run = learn.run_one(cfg, out=out, stem="cell", on_episode=probe)
    probe_env.close()
    r, e = run.result.returns, run.evaluation
    tail = r[-max(1, len(r) // 10):]
    return ({"final_return": float(tail.mean()), "mean_return": float(r.mean()), "eval_return": e.mean_return,
             "success_rate": e.success_rate, "episodes_to_success": first[0], "train_steps": int(run.result.steps)},
            r.tolist())


def _flat(rows: list[dict], keys: list[str], columns: dict[str, str]) -> dict:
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
    if experiment == "learn":
        return _learn_metrics(cfg, out, probe_every)
    if experiment == "estimate":
        from .. import estimate
        result, _, _ = estimate.run(cfg, out=out, stem="cell")
        several = {"scenario": len(cfg.scenarios), "filter": len(cfg.filters), "particles": len(cfg.particles)}
        return _flat(result.rows, [k for k, n in several.items() if n > 1],
                     {"rmse": "pos_rmse", "vel_rmse": "vel_rmse", "nees": "nees", "nis": "nis",
                      "loglik": "loglik"}), None
    if experiment == "localize":
        from .. import localize
        _, rows, _ = localize.run(cfg, out=out, stem="cell")
        rows = [r for r in rows if not r.get("note")]
        return _flat(rows, ["method"] if len(rows) > 1 else [],
                     {"success": "success", "rmse": "rmse", "converge": "converge_median",
                      "heading_deg": "heading_deg"}), None
    if experiment == "control":
        from .. import control
        _, rows, _ = control.run(cfg, out=out, stem="cell")
        several = {"scenario": len(cfg.scenarios), "estimator": len(cfg.estimators)}
        return _flat(rows, [k for k, n in several.items() if n > 1],
                     {"cost": "cost", "ratio": "ratio", "rms_error": "rms_error", "saturated": "saturated",
                      "estimator_rmse": "estimator_rmse"}), None
    if experiment == "navigate":
        from .. import navigate
        _, rows, _ = navigate.run(cfg, out=out, stem="cell")
        return _flat(rows, ["policy"] if len(rows) > 1 else [],
                     {"success": "success", "steps_median": "steps_median", "return": "return",
                      "error": "error"}), None
    from .. import identify
    post, comparison, _ = identify.run(cfg, out=out, stem="cell")
    s = post.summary()
    return {"damping": s["damping"]["mean"], "damping_error": abs(s["damping"]["mean"] - s["damping"]["true"]),
            "sigma": s["sigma"]["mean"], "tuned_rmse": comparison["posterior"]["pos_rmse"]}, None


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


# -- results -------------------------------------------------------------------------------------
class SweepWriteError(RuntimeError):
    """A row, table or spec file of the sweep could not be written (full disk, folder gone)."""


def _write_atomic(path: Path, text: str) -> None:
    """``text`` to ``path`` through a temporary file and a rename: a reader sees the old file or
    the whole new one. On failure the temporary file is removed and the error names the folder."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise SweepWriteError(f"cannot write {path.name} in {path.parent}: {exc.strerror or exc}; the rows "
                              "written before are kept, run the same command again once there is room") from None


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else v
    return v


def save_row(out: Path, row: dict) -> None:
    _write_atomic(out / "cells" / f"{row['cell']}.json", json.dumps({k: _jsonable(v) for k, v in row.items()}))


def load_rows(out: Path) -> dict[str, dict]:
    """The rows saved in ``out/cells``, by cell id. A file there that is not a row this sweep wrote
    (damaged, another tool's, a folder, a row under another cell's name) is left out: its cell runs
    again."""
    rows = {}
    for p in sorted((out / "cells").glob("*.json")):
        try:
            row = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            continue  # a row is written atomically; anything else there is not one
        if not isinstance(row, dict) or row.get("cell") != p.stem or row.get("status") not in ("ok", "failed"):
            continue
        rows[row["cell"]] = {k: (math.nan if v is None and k != "_curve" else v) for k, v in row.items()}
    return rows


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
    """The metric columns of every group (a group whose cells all failed has none) in :data:`METRICS`
    order, with their ``label.`` prefixes (``gaussian.PF.rmse``), then any others."""
    names = list(dict.fromkeys(k for g in gs for k in g if k not in ("params", "cells", "failed", "_curves")
                               and not k.endswith("_ci")))
    out = []
    for metric, larger in METRICS[experiment]:
        out += [(k, larger) for k in names if k == metric or k.endswith("." + metric)]
    return out + [(k, None) for k in names if k not in {c for c, _ in out}]


def _metric_value(g: dict, metric: str) -> float:
    """A group's value of ``metric``: the metric itself, or the mean over its labelled columns (every
    scenario × filter of an estimate cell, every method of a localize cell), NaN when it has none."""
    vals = [g[k] for k in g if (k == metric or k.endswith("." + metric)) and not k.endswith("_ci")]
    vals = [v for v in vals if isinstance(v, (int, float)) and not math.isnan(v)]
    return float(np.mean(vals)) if vals else math.nan


def rank(experiment: str, gs: list[dict]) -> list[dict]:
    """Best first: by the first ranked metric of :data:`METRICS` (for several labelled columns of it,
    their mean: a swept setting that moves one filter's RMSE moves the mean by as much, the others'
    columns being the same in every group), ties broken by the next; NaN last."""
    keys = [(m, larger) for m, larger in METRICS[experiment] if larger is not None]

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


def write_table(out: Path, rows: list[dict]) -> tuple[Path, Path]:
    import csv

    import pyarrow as pa
    import pyarrow.parquet as pq

    keys = list(dict.fromkeys(k for r in rows for k in r if k != "_curve"))
    cols = {}
    for k in keys:
        vals = [r.get(k) for r in rows]
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) or v is None for v in vals):
            vals = [math.nan if v is None else v for v in vals]
            cols[k] = pa.array(vals, type=pa.int64() if all(isinstance(v, int) for v in vals) else pa.float64())
        else:
            cols[k] = pa.array([None if v is None else str(v) for v in vals], type=pa.string())
    table = pa.table(cols)
    parquet = out / "results.parquet"
    tmp = out / ".results.parquet.tmp"
    pq.write_table(table, tmp)
    os.replace(tmp, parquet)
    csv_path = out / "results.csv"
    with open(out / ".results.csv.tmp", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    os.replace(out / ".results.csv.tmp", csv_path)
    return parquet, csv_path


# -- the summary recording -----------------------------------------------------------------------
SWEEP = "sweep"


def group_label(params: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in params.items()) or "all"


def log_summary(path: Path, spec: Spec, gs: list[dict], metadata: dict) -> Path:
    """Per group (best first) ``/sweep/gK/label`` (its parameters, static text), ``/sweep/gK/return``
    ``[mean − ci, mean, mean + ci]`` on the ``episode`` timeline (learn sweeps), and
    ``/sweep/gK/METRIC`` ``[mean, ci]`` at step 0."""
    import rerun as rr

    from sim.recording import Recorder
    with Recorder(path, metadata={"kind": "sweep", "experiment": spec.experiment, **metadata}) as recorder:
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


# -- the sweep -----------------------------------------------------------------------------------
class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep, after the rows so far were kept; the message says how to resume."""


def _spec_changes(old: dict, new: dict, prefix: str = "") -> list[str]:
    names = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            names += _spec_changes(a, b, f"{prefix}{k}.")
        elif a != b:
            names.append(f"{prefix}{k} ({json.dumps(a)} → {json.dumps(b)})")
    return names


def prepare(spec: Spec, out: Path, *, max_cells: int) -> list[Cell]:
    """All cells, checked; ``out`` claimed for this spec (a different spec there is refused)."""
    every = cells(spec)
    if len(every) > max_cells:
        raise ConfigError(f"{spec.source}: {len(every):,} cells (grid points × draws × seeds) is more than "
                          f"--max-cells {max_cells:,}")
    check_cells(spec, every)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: a file, not a folder")
    stored = out / "sweep.json"
    if out.is_dir() and not stored.exists() and any(out.iterdir()):
        raise ConfigError(f"--out {out}: a folder that holds no sweep (no sweep.json) but other files; give "
                          "an empty or new folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "cells").mkdir(exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot be made a sweep folder ({exc.strerror or exc})") from None
    canon = spec.canonical()
    if stored.exists():
        try:
            old = json.loads(stored.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{stored}: not the spec this tool wrote ({type(exc).__name__}); move the folder "
                              "away or give another --out") from None
        if not isinstance(old, dict):
            raise ConfigError(f"{stored}: not the spec this tool wrote; move the folder away or give another --out")
        changes = _spec_changes(old, canon)
        if changes:
            raise ConfigError(f"{out} holds a sweep of another spec: changed {'; '.join(changes)} (use another "
                              "--out, or the old spec to resume)")
    else:
        _write_atomic(stored, json.dumps(canon, indent=2, sort_keys=True))
    for name in ("cells", "results.parquet", "results.csv", "summary.md", "summary.rrd", "cells-rrd"):
        path = out / name
        if path.exists() and path.is_dir() != (name in ("cells", "cells-rrd")):
            kind = "a file" if path.is_file() else "a folder"
            raise ConfigError(f"{path}: {kind} where the sweep writes its {name}; move it away")
    return every


def _jobs(spec: Spec, todo: list[Cell], record_dir: Path | None) -> list[dict]:
    return [{"id": c.id, "replicate": c.replicate, "seed": c.seed, "params": c.params, "experiment": spec.experiment,
             "config": cell_config(spec, c), "probe_every": spec.probe_every,
             "record_dir": str(record_dir) if record_dir else None} for c in todo]


def execute(spec: Spec, out: Path, todo: list[Cell], *, backend: str, workers: int, ray_address: str | None,
            record: str, progress: bool, on_row=None) -> None:
    """Run ``todo``; each row is saved as it comes. Ctrl-C ends the workers and raises SweepInterrupted."""
    from tqdm import tqdm

    record_dir = out / "cells-rrd" if record == "all" else None
    if record_dir:
        record_dir.mkdir(exist_ok=True)
    jobs = _jobs(spec, todo, record_dir)
    # tqdm's default lock is a multiprocessing semaphore, which spawned workers' resource tracker then
    # reports as leaked at exit; the bar lives in this process only, so a thread lock does
    tqdm.set_lock(threading.RLock())
    bar = tqdm(total=len(jobs), unit="cell", disable=not progress, smoothing=0.1)
    failed = 0

    def done(row):
        nonlocal failed
        save_row(out, row)
        failed += row["status"] != "ok"
        bar.update(1)
        bar.set_postfix(failed=failed)
        if on_row:
            on_row(row)

    try:
        if backend == "serial" or not jobs:
            for job in jobs:
                done(run_cell(job))
        elif backend == "process":
            _execute_pool(jobs, workers, done)
        else:
            _execute_ray(jobs, workers, ray_address, done)
    except KeyboardInterrupt:
        bar.close()
        raise SweepInterrupted(f"interrupted: {len(load_rows(out))} of the sweep's cells are kept in {out}; run the "
                               "same command again to run the rest") from None
    bar.close()


#: what every cell imports: a pool worker forked from the warm server starts with them loaded
PRELOAD = ("numpy", "scipy.stats", "mujoco", "gymnasium", "rerun", "sim", "sim.recording", "learning",
           "estimation", "testbed.experiments", "testbed.sweep")


def pool_context():
    """The pool's start method. forkserver where the platform has it: its server is a fresh
    process (no MuJoCo or rerun thread state of the driver's is carried over, which plain fork
    would do), it imports :data:`PRELOAD` once, and each worker forks from it with all that
    loaded. A spawned worker instead spends about 2.5 s importing before its first cell, which
    made a 12-cell sweep of 0.3 s cells slower on 2 processes than serially. spawn elsewhere."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))
    return ctx


def warm_pool() -> None:
    """Start the forkserver now, so that its imports run while the driver checks the spec."""
    ctx = pool_context()
    if ctx.get_start_method() == "forkserver":
        from multiprocessing import forkserver
        forkserver.ensure_running()


def _end_with_parent(driver: int) -> None:
    """A pool worker's initializer: the worker ends when the sweep's driver does, even by SIGKILL
    (workers otherwise outlive it, each holding a few hundred MB). On Linux the kernel sends
    SIGKILL when the worker's parent dies (``PR_SET_PDEATHSIG``): the driver, or the forkserver,
    which itself ends when the driver does. Everywhere, a thread checks that the driver lives."""
    import signal
    if sys.platform.startswith("linux"):
        import ctypes
        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGKILL))  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass

    def alive() -> bool:
        try:
            os.kill(driver, 0)
        except ProcessLookupError:
            return False
        except PermissionError:  # a pid taken by another user's process: the driver is gone
            return False
        return True

    if not alive():  # the driver died before the line above took effect
        os._exit(1)

    def watch():
        while True:
            time.sleep(1.0)
            if not alive():
                os._exit(1)
    threading.Thread(target=watch, daemon=True, name="sweep-parent-watch").start()


def _ready() -> int:
    """A pool worker's first task: it answers once the worker is up, with what each cell imports."""
    return os.getpid()


def _stop(pool) -> None:
    # Python 3.11's executor has no public way to stop running workers (terminate_workers() is
    # 3.14): end them through its process table, so that no cell goes on after Ctrl-C
    for proc in list(getattr(pool, "_processes", {}).values()):
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def _execute_pool(jobs: list[dict], workers: int, done) -> None:
    """The cells on ``workers`` processes. Until the first worker is up (a forkserver's imports,
    about 2 s here), the driver, which has loaded everything already, runs cells itself: a sweep
    smaller than the pool's start-up runs as fast as serially, a larger one hands over to the
    pool, with no estimate of the work needed. Which process ran a cell changes nothing in its row."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    # The executor (not multiprocessing.Pool, which respawns a worker that dies on start-up and
    # waits forever) raises BrokenProcessPool when a worker dies.
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=pool_context(),
                               initializer=_end_with_parent, initargs=(os.getpid(),))
    pings: list = []

    def start() -> None:  # a worker's start blocks until the forkserver has done its imports
        try:
            pings.extend(pool.submit(_ready) for _ in range(workers))
        except RuntimeError:  # the pool was shut down meanwhile: every cell ran in the driver
            pass

    starter = threading.Thread(target=start, daemon=True, name="sweep-pool-start")
    try:
        queue = list(reversed(jobs))  # popped from the end: in order
        starter.start()
        while queue and not any(p.done() for p in list(pings)):
            done(run_cell(queue.pop()))
        starter.join()
        for p in pings:
            if p.done():
                p.result()  # a worker that died on start-up raises here
        running = set()
        while queue or running:
            while queue and len(running) < 2 * workers:
                running.add(pool.submit(run_cell, queue.pop()))
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                done(fut.result())
    except BrokenProcessPool as exc:
        _stop(pool)
        raise RuntimeError(f"a sweep worker died ({exc}); the rows so far are kept, run the same command "
                           "again to go on") from None
    except BaseException:
        _stop(pool)
        raise
    if all(p.done() for p in pings):
        pool.shutdown()
    else:  # every cell ran here before a worker was up: no need to wait for them
        _stop(pool)


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """A HOST:PORT that nothing answers is an error now: ``ray.init`` retries it for minutes."""
    import socket
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ConfigError(f"--ray-address {address!r}: must be auto or HOST:PORT")
    try:
        socket.create_connection((host.removeprefix("ray://"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ConfigError(f"--ray-address {address}: no Ray cluster answers there ({exc})") from None


def _execute_ray(jobs: list[dict], workers: int, address: str | None, done) -> None:
    import ray
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(run_cell)
        pending = [remote.remote(job) for job in jobs]
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    done(ray.get(ref))
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()


def sweep(spec: Spec, out: Path, *, backend: str = "process", workers: int | None = None,
          ray_address: str | None = None, record: str = "none", max_cells: int = 10_000, retry_failed: bool = False,
          progress: bool = False, metadata: dict | None = None) -> dict:
    """Run the missing cells of ``spec`` into ``out``; write the table and (``record``) the summary."""
    workers = workers or os.cpu_count() or 1
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "ray":  # before anything is written
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigError('--backend ray needs Ray: pip install ".[ray]"') from None
        if ray_address and ray_address != "auto":
            _check_reachable(ray_address)
    if backend == "process" and workers > 1:
        warm_pool()  # its imports overlap the checks below
    every = prepare(spec, out, max_cells=max_cells)
    have = load_rows(out)
    keep = {k: r for k, r in have.items() if not (retry_failed and r["status"] != "ok")}
    todo = [c for c in every if c.id not in keep]
    t0 = time.perf_counter()
    execute(spec, out, todo, backend=backend, workers=workers, ray_address=ray_address, record=record,
            progress=progress)
    elapsed = time.perf_counter() - t0
    ids = {c.id for c in every}
    rows_by_id = load_rows(out)
    rows = [rows_by_id[c.id] for c in every if c.id in rows_by_id]
    if len(rows) != len(ids):  # a row file removed or damaged while the sweep ran
        missing = [c for c in every if c.id not in rows_by_id]
        raise RuntimeError(f"{len(missing)} of {len(ids)} cells have no row in {out / 'cells'} (first: "
                           f"{missing[0].params}, replicate {missing[0].replicate}); run the same command again")
    params = sorted(spec.grid) + sorted(spec.random)
    try:
        parquet, csv_path = write_table(out, rows)
    except OSError as exc:
        raise SweepWriteError(f"cannot write the table in {out}: {exc.strerror or exc}; the rows are kept in "
                              f"{out / 'cells'}, run the same command again once there is room") from None
    gs = rank(spec.experiment, groups(rows, params))
    table = markdown(spec.experiment, gs, params)
    _write_atomic(out / "summary.md", table + "\n")
    summary = None
    if record in ("summary", "all"):
        summary = out / "summary.rrd"
        if summary.exists():
            summary.unlink()
        log_summary(summary, spec, gs, metadata or {})
    return {"cells": len(rows), "ran": len(todo), "failed": sum(r["status"] != "ok" for r in rows),
            "elapsed": elapsed, "table": table, "parquet": parquet, "csv": csv_path, "summary": summary,
            "rows": rows, "groups": gs}

