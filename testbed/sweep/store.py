"""The sweep's folder: claimed for one spec, a row per finished cell, and the table.

``OUT/sweep.json`` holds the spec the folder was made for: another spec there is refused,
naming what changed. Each finished cell's row is written atomically to ``OUT/cells/ID.json``
(a temporary file and a rename), so that a sweep killed at any moment keeps every row it
finished, and :func:`load_rows` tells a resumed sweep which cells it need not run again.
:func:`write_table` writes the rows as ``results.parquet`` and ``results.csv``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from ..config import ConfigError
from .spec import Spec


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


def _spec_changes(old: dict, new: dict, prefix: str = "") -> list[str]:
    names = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            names += _spec_changes(a, b, f"{prefix}{k}.")
        elif a != b:
            names.append(f"{prefix}{k} ({json.dumps(a)} → {json.dumps(b)})")
    return names


def claim(spec: Spec, out: Path) -> None:
    """``out`` made a sweep folder for ``spec``: a folder of another spec, or not a sweep's, is refused."""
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
