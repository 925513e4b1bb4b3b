"""Comparing recordings: the first place two runs differ, entity by entity, bit for bit.

:func:`diff` compares two :class:`~sim.recording.reader.Recording`\\ s component by
component: static values, then every temporal row in timeline order. Numbers compare by
their bits (so NaN equals NaN and −0.0 differs from 0.0); anything else by value. With
``prefix=True`` the first recording may be a cut copy of the second (a truncated file, an
interrupted run): its rows must equal the second's first rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from .provenance import VOLATILE

ROW_ID = "rerun.controls.RowId"
META_TEXT, META_JSON = "/meta", "/meta/json"  # the writer's metadata, as markdown and as JSON
#: Timelines rerun adds by itself (wall clock and log calls): never compared.
WALL_CLOCK = ("log_time", "log_tick")


@dataclass
class Difference:
    """Where two recordings first differ in one entity."""

    entity: str
    component: str  # "Scalars:scalars", "Transform3D:translation", … or "rows" / "entity" for a missing part
    timeline: str | None  # None for a static value
    index: int | None  # the step (episode, sample…) of the first differing row
    recorded: object
    resimulated: object
    max_abs: float | None = None  # the largest absolute difference over the entity's numbers, where comparable
    column: int | None = None  # which number of the row, for rows of numbers

    def __str__(self) -> str:
        where = f"{self.timeline} {self.index}" if self.timeline else "static"
        if self.column is not None:
            where += f", value {self.column}"
        big = f" (largest difference {self.max_abs:.6g})" if self.max_abs is not None else ""
        return (f"{self.entity} [{self.component}] at {where}: recorded {_short(self.recorded)}, "
                f"other {_short(self.resimulated)}{big}")


def _short(v, n: int = 120) -> str:
    text = np.array2string(v, precision=17, threshold=8) if isinstance(v, np.ndarray) else repr(v)
    return text if len(text) <= n else text[: n - 1] + "…"


def _bits(a: np.ndarray) -> np.ndarray:
    """A float array as unsigned integers of the same width: equal bits, equal numbers."""
    if a.dtype.kind == "f":
        return a.view({2: np.uint16, 4: np.uint32, 8: np.uint64}[a.dtype.itemsize])
    return a


def first_difference(entity: str, timeline: str, index: np.ndarray, recorded: np.ndarray,
                     other: np.ndarray, component: str = "Scalars:scalars") -> Difference | None:
    """Compare two ``(n, …)`` numeric arrays row by row, bit for bit; the first differing row."""
    recorded, other = np.asarray(recorded), np.asarray(other)
    if recorded.shape != other.shape:
        return Difference(entity, component, timeline, None, f"shape {recorded.shape}", f"shape {other.shape}")
    if recorded.dtype != other.dtype:
        other = other.astype(recorded.dtype)
    ne = _bits(np.ascontiguousarray(recorded)) != _bits(np.ascontiguousarray(other))
    rows = ne.reshape(len(ne), -1).any(axis=1)  # one flag per row (a 1-D ne is its own)
    if not rows.any():
        return None
    i = int(np.argmax(rows))
    with np.errstate(invalid="ignore", over="ignore"):
        delta = np.abs(recorded.astype(np.float64) - other.astype(np.float64))
    finite = delta[np.isfinite(delta)]
    big = float(finite.max()) if finite.size else float("nan")
    if recorded.ndim == 2:
        j = int(np.argmax(ne[i]))
        return Difference(entity, component, timeline, int(index[i]), recorded[i, j].item(), other[i, j].item(), big, j)
    return Difference(entity, component, timeline, int(index[i]), recorded[i], other[i], big)


def numeric_rows(col: pa.ChunkedArray | pa.Array) -> np.ndarray | None:
    """A list column whose rows all hold the same number of numbers, as an ``(n, k)`` array;
    None when it is not one (text, images of different sizes, nulls)."""
    col = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    n = len(col)
    arr = col
    while pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type) or pa.types.is_fixed_size_list(arr.type):
        if arr.null_count:
            return None
        arr = arr.flatten()
    if pa.types.is_duration(arr.type) or pa.types.is_timestamp(arr.type):
        arr = arr.cast(pa.int64())
    if not (pa.types.is_floating(arr.type) or pa.types.is_integer(arr.type)) or arr.null_count:
        return None
    flat = arr.to_numpy(zero_copy_only=False)
    if n == 0 or flat.size % n:
        return None
    # equal widths only if every row has the same length at the top level
    top = col.value_lengths().to_numpy(zero_copy_only=False) if hasattr(col, "value_lengths") else None
    if top is not None and not np.all(top == top[0]):  # n > 0 rows: top[0] is there
        return None
    return flat.reshape(n, flat.size // n)


def _compare_column(entity: str, component: str, timeline: str | None, index, a, b) -> Difference | None:
    if a.equals(b):
        return None
    na, nb = numeric_rows(a), numeric_rows(b)
    if na is not None and nb is not None and na.dtype == nb.dtype:
        return first_difference(entity, timeline, index if index is not None else np.zeros(len(na), int), na, nb,
                                component)
    la, lb = a.to_pylist(), b.to_pylist()
    for i, (x, y) in enumerate(zip(la, lb)):
        if not _same(x, y):
            return Difference(entity, component, timeline, int(index[i]) if index is not None else None, x, y)
    if len(la) != len(lb):
        return Difference(entity, component, timeline, None, f"{len(la)} rows", f"{len(lb)} rows")
    return None


def _same(x, y) -> bool:
    """Equal values, a NaN equal to a NaN at the same place: not to a null, nor to text that reads "nan"."""
    if isinstance(x, float) and isinstance(y, float) and x != x and y != y:
        return True
    if isinstance(x, list) and isinstance(y, list):
        return len(x) == len(y) and all(_same(a, b) for a, b in zip(x, y))
    if isinstance(x, dict) and isinstance(y, dict):
        return x.keys() == y.keys() and all(_same(x[k], y[k]) for k in x)
    return x == y


def _dict_changes(a: dict, b: dict, prefix: str = "") -> list[tuple[str, object, object]]:
    """``(dotted key, value in a, value in b)`` for every leaf where two nested dicts differ."""
    out = []
    for key in sorted(set(a) | set(b), key=str):
        va, vb = a.get(key, "(missing)"), b.get(key, "(missing)")
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _dict_changes(va, vb, f"{prefix}{key}.")
        elif va != vb:
            out.append((f"{prefix}{key}", va, vb))
    return out


def diff(a, b, *, ignore: tuple[str, ...] = (), prefix: bool = False) -> list[Difference]:
    """The first difference in every entity of ``a`` and ``b`` (recordings), in entity order.

    The metadata compares as a dict, less the fields that differ between any two runs
    (recording id, command line, creation time, versions, git commit).

    ``ignore`` lists entity prefixes left out (``"/meta"``). ``prefix=True`` lets ``a`` hold
    fewer rows than ``b`` and entities ``b`` has beyond them (``a`` a cut copy of ``b``).
    """
    skip = lambda e: any(e == p or e.startswith(p.rstrip("/") + "/") for p in ignore)  # noqa: E731
    out: list[Difference] = []
    if not skip(META_JSON) and not (prefix and not a.metadata):  # the metadata as data, less what differs between any two runs
        ma, mb = ({k: v for k, v in r.metadata.items() if k not in VOLATILE} for r in (a, b))
        changed = _dict_changes(ma, mb)
        if changed:  # every differing key named, with just its two values
            out.append(Difference(META_JSON, "metadata " + ", ".join(k for k, _, _ in changed), None, None,
                                  {k: va for k, va, _ in changed}, {k: vb for k, _, vb in changed}))
    for entity in sorted(set(a.entities) | set(b.entities)):
        if skip(entity) or entity in (META_TEXT, META_JSON):
            continue
        if entity not in b.entities:
            out.append(Difference(entity, "entity", None, None, "present", "missing"))
        elif entity not in a.entities:
            if not prefix:
                out.append(Difference(entity, "entity", None, None, "missing", "present"))
        else:
            d = diff_entity(a, b, entity, prefix=prefix)
            if d is not None:
                out.append(d)
    return out


def diff_entity(a, b, entity: str, *, prefix: bool = False) -> Difference | None:
    """The first difference between one entity of two recordings, static part first."""
    sa, sb = a.static(entity), b.static(entity)
    for comp in sorted(set(sa) | set(sb)):
        if comp not in sa or comp not in sb:
            if prefix and comp not in sa:
                continue
            return Difference(entity, comp, None, None, "present" if comp in sa else "missing",
                              "present" if comp in sb else "missing")
        d = _compare_column(entity, comp, None, None, sa[comp], sb[comp])
        if d is not None:
            return d
    ta, tb = a.table(entity), b.table(entity)
    if ta is None and tb is None:
        return None
    if ta is None or tb is None:
        if prefix and ta is None:
            return None
        return Difference(entity, "rows", None, None, f"{0 if ta is None else ta.num_rows} rows",
                          f"{0 if tb is None else tb.num_rows} rows")
    if prefix:
        if ta.num_rows > tb.num_rows:
            return Difference(entity, "rows", None, None, f"{ta.num_rows} rows", f"{tb.num_rows} rows")
        tb = tb.slice(0, ta.num_rows)
    elif ta.num_rows != tb.num_rows:
        return Difference(entity, "rows", None, None, f"{ta.num_rows} rows", f"{tb.num_rows} rows")
    timelines = [c for c in ta.column_names if c in a.timeline_names and c not in WALL_CLOCK]  # index order
    primary = timelines[0] if timelines else None
    index = ta.column(primary).to_numpy() if primary else np.arange(ta.num_rows)
    for tl in timelines:
        if tl not in tb.column_names:
            return Difference(entity, f"timeline {tl}", tl, None, "present", "missing")
        d = _compare_column(entity, f"timeline {tl}", primary, index, ta.column(tl), tb.column(tl))
        if d is not None:
            return d
    comps = [c for c in ta.column_names if c not in a.timeline_names and c != ROW_ID]
    for comp in sorted(set(comps) | {c for c in tb.column_names if c not in b.timeline_names and c != ROW_ID}):
        if comp not in ta.column_names or comp not in tb.column_names:
            return Difference(entity, comp, primary, None, "present" if comp in ta.column_names else "missing",
                              "present" if comp in tb.column_names else "missing")
        d = _compare_column(entity, comp, primary, index, ta.column(comp), tb.column(comp))
        if d is not None:
            return d
    return None
