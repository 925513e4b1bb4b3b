"""The reader: a ``.rrd`` file back as metadata, entities, timelines and Arrow tables.

Recommended use::

    from sim.recording import read_recording
    rec = read_recording("recordings/learn-….rrd")
    rec.metadata["config"], rec.status            # what was run, and how it ended
    rec.timelines                                  # {"step": (0, 12_345), "episode": (0, 299), …}
    steps, values = rec.series("/metrics/reward")  # numpy: the step index and an (n, 1) array
    table = rec.scalars("/metrics/reward")         # pyarrow: columns step, sim_time, value;
    table.to_pandas()                              # as a DataFrame with pandas (the pandas extra)
    q = rec.tensor("/learning/q")                  # the last Q-table, as a numpy array

It reads with ``rerun.chunk.RrdReader`` and pyarrow alone (no viewer, no query engine):
each chunk's record batch is kept, and an entity's rows are concatenated and sorted by
its timeline when asked for. A file that ends inside a message (a cut copy, a killed
writer, a full disk) is read up to the damage: :attr:`Recording.truncated` says so and
:attr:`Recording.chunks` how many chunks were read.
"""

from __future__ import annotations

import json
import os
import struct
import tempfile
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa

from .diff import ROW_ID, WALL_CLOCK, numeric_rows
from .writer import META_JSON, META_STATUS

#: Each message in an ``.rrd`` stream is a 16-byte header (kind, length) and a payload.
MESSAGE_HEADER = 16


class RecordingError(ValueError):
    """A file that cannot be read as a recording (missing, garbage, empty)."""


def _key(entity: str) -> str:
    return entity if entity.startswith("/") else "/" + entity


@dataclass
class Recording:
    """What :func:`read_recording` found in a file (see the module docstring)."""

    path: Path
    complete: bool  # rerun's footer is there: the writer closed the file
    truncated: bool  # the file ended inside a message; everything before it was read
    chunks: int
    damage: str | None
    _static: dict[str, dict[str, pa.Array]] = field(repr=False)
    _temporal: dict[str, list[pa.Table]] = field(repr=False)
    timeline_names: set[str] = field(repr=False)
    timelines: dict[str, tuple[float, float]] = field(default_factory=dict)
    _tables: dict[str, pa.Table | None] = field(default_factory=dict, repr=False)

    # -- what is there ----------------------------------------------------------------------------
    @property
    def entities(self) -> list[str]:
        return sorted(set(self._static) | set(self._temporal))

    @cached_property
    def metadata(self) -> dict:
        """The run's metadata (``/meta/json``): command, config, seeds, versions, git commit."""
        return self.json(META_JSON) or {}

    @cached_property
    def status(self) -> dict | None:
        """How the run ended (``/meta/status``): ``{"status": "complete" | "interrupted" | "failed", …}``;
        None when the writer never got to say (a killed run)."""
        return self.json(META_STATUS)

    def components(self, entity: str) -> list[str]:
        e = _key(entity)
        comps = set(self._static.get(e, {}))
        for t in self._temporal.get(e, []):
            comps.update(c for c in t.column_names if c not in self.timeline_names and c != ROW_ID)
        return sorted(comps)

    # -- rows -------------------------------------------------------------------------------------
    def static(self, entity: str) -> dict[str, pa.Array]:
        """The entity's static components, the last value of each."""
        return self._static.get(_key(entity), {})

    def table(self, entity: str) -> pa.Table | None:
        """All temporal rows of ``entity`` (timeline columns and components; rerun's wall-clock
        timelines left out), sorted by its first timeline and then in logging order."""
        e = _key(entity)
        if e not in self._tables:
            parts = self._temporal.get(e)
            if not parts:
                self._tables[e] = None
            else:
                t = parts[0] if len(parts) == 1 else pa.concat_tables(parts, promote_options="permissive")
                t = t.drop_columns([c for c in WALL_CLOCK if c in t.column_names])
                tls = _ordered(c for c in t.column_names if c in self.timeline_names)
                t = t.select(tls + [c for c in t.column_names if c not in tls])
                keys = [(tls[0], "ascending")] if tls else []
                self._tables[e] = t.sort_by(keys + [(ROW_ID, "ascending")]) if keys else t
        return self._tables[e]

    def timeline_of(self, entity: str) -> str | None:
        """The timeline an entity's rows are indexed by: ``step``, ``episode`` or ``sample`` first."""
        t = self.table(entity)  # its timeline columns come first, in index order
        if t is None or not t.column_names or t.column_names[0] not in self.timeline_names:
            return None
        return t.column_names[0]

    def scalars(self, entity: str) -> pa.Table:
        """A ``Scalars`` entity as a table: its timeline columns, then ``value`` (one number per
        row) or ``value_0`` … ``value_{k-1}`` — plain float64 columns, so ``to_pandas()`` and
        ``polars.from_arrow`` take them without copying."""
        t = self.table(entity)
        if t is None or "Scalars:scalars" not in t.column_names:
            raise KeyError(f"{_key(entity)}: no Scalars in {self.path}")
        vals = _rows(t.column("Scalars:scalars"))
        cols = {c: t.column(c) for c in t.column_names if c in self.timeline_names}
        if vals.shape[1] == 1:
            cols["value"] = pa.array(vals[:, 0])
        else:
            cols.update({f"value_{j}": pa.array(vals[:, j]) for j in range(vals.shape[1])})
        return pa.table(cols)

    def series(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        """``(index, values)`` of a ``Scalars`` entity: the index on its first timeline (int64;
        seconds for ``sim_time``) and an ``(n, k)`` float64 array, NaN-padded."""
        t = self.table(entity)
        if t is None or "Scalars:scalars" not in t.column_names:
            raise KeyError(f"{_key(entity)}: no Scalars in {self.path}")
        tl = self.timeline_of(entity)
        return _index(t.column(tl)), _rows(t.column("Scalars:scalars"))

    def poses(self, entity: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(index, translation (n, 3), quaternion xyzw (n, 4))`` of a ``Transform3D`` entity."""
        t = self.table(entity)
        if t is None or "Transform3D:translation" not in t.column_names:
            raise KeyError(f"{_key(entity)}: no Transform3D in {self.path}")
        tl = self.timeline_of(entity)
        trans = numeric_rows(t.column("Transform3D:translation")).astype(np.float64)
        quat = numeric_rows(t.column("Transform3D:quaternion")).astype(np.float64)
        return _index(t.column(tl)), trans, quat

    def tensor(self, entity: str, at: int | None = None) -> np.ndarray:
        """The ``Tensor`` logged on ``entity`` as a numpy array: the static or latest one, or (``at``)
        the one logged at that index of the entity's timeline."""
        col = self.static(entity).get("Tensor:data") if at is None else None
        row = None
        if col is None:
            t = self.table(entity)
            if t is None or "Tensor:data" not in t.column_names:
                raise KeyError(f"{_key(entity)}: no Tensor in {self.path}")
            col = t.column("Tensor:data")
            if at is not None:
                hits = np.nonzero(_index(t.column(self.timeline_of(entity))) == at)[0]
                if not len(hits):
                    raise KeyError(f"{_key(entity)}: no Tensor at {self.timeline_of(entity)} {at} in {self.path}")
                row = int(hits[0])
        return _tensor(col[len(col) - 1 if row is None else row])

    def tensors(self, entity: str) -> tuple[np.ndarray, list[np.ndarray]]:
        """``(index, [array, …])``: every ``Tensor`` logged on ``entity``'s timeline, in order."""
        t = self.table(entity)
        if t is None or "Tensor:data" not in t.column_names:
            raise KeyError(f"{_key(entity)}: no Tensor rows in {self.path}")
        return _index(t.column(self.timeline_of(entity))), [_tensor(row) for row in t.column("Tensor:data")]

    def text(self, entity: str) -> str | None:
        """The last text document of ``entity`` (static first)."""
        col = self.static(entity).get("TextDocument:text")
        if col is None:
            t = self.table(entity)
            if t is None or "TextDocument:text" not in t.column_names:
                return None
            col = t.column("TextDocument:text")
        v = col[len(col) - 1].as_py()
        return v[0] if isinstance(v, list) else v

    def texts(self, entity: str) -> list[tuple[int, str]]:
        """``(index, text)`` of every text row logged on a timeline."""
        t = self.table(entity)
        if t is None or "TextDocument:text" not in t.column_names:
            return []
        idx = _index(t.column(self.timeline_of(entity)))
        docs = [d[0] if isinstance(d, list) else d for d in t.column("TextDocument:text").to_pylist()]
        return list(zip(idx.tolist(), docs))

    def video(self, entity: str) -> tuple[bytes, str, np.ndarray, np.ndarray]:
        """What :meth:`Recorder.video` logged at ``entity``: ``(mp4 bytes, media type, index, frame
        timestamps in ns)``, the index on the entity's first timeline, one per frame reference."""
        asset = self.static(entity)
        t = self.table(entity)
        if "AssetVideo:blob" not in asset or t is None or "VideoFrameReference:timestamp" not in t.column_names:
            raise KeyError(f"{_key(entity)}: no video in {self.path}")
        blob = asset["AssetVideo:blob"]
        data = blob[len(blob) - 1].values.flatten().to_numpy(zero_copy_only=False).tobytes()  # list<list<uint8>>
        media = asset.get("AssetVideo:media_type")
        media = (media[len(media) - 1].as_py() if media is not None else None) or ""
        media = media[0] if isinstance(media, list) else media
        stamps = numeric_rows(t.column("VideoFrameReference:timestamp")).astype(np.int64).ravel()
        return data, media, _index(t.column(self.timeline_of(entity))), stamps

    def json(self, entity: str):
        text = self.text(entity)
        if text is None:
            return None
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            raise RecordingError(f"{self.path}: {_key(entity)} is not valid JSON") from None

    def steps(self) -> int:
        """Rows on the ``step`` timeline: one more than its last index (0 when there is none)."""
        span = self.timelines.get("step")
        return int(span[1]) + 1 if span else 0

    # -- out --------------------------------------------------------------------------------------
    def export(self, folder: str | Path, *, csv: bool = False) -> list[Path]:
        """Every temporal entity to ``folder/<entity path with / as __>.parquet`` (and ``.csv`` for
        number series with ``csv=True``): Scalars as :meth:`scalars`; poses as translation and
        quaternion columns; tensors as their shape and their values (a list of numbers per row, since
        rerun's typed buffer is a union Parquet cannot hold); anything else as rerun's Arrow columns,
        with any union left in them as JSON text. ``ValueError`` naming the folder when it cannot
        be written; nothing is written then."""
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq
        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise ValueError(f"--export {folder}: a file, not a folder")
        tables = []
        for entity in self.entities:
            t = self.table(entity)
            if t is None:
                continue
            flat = True
            if "Scalars:scalars" in t.column_names:
                out = self.scalars(entity)
            elif "Transform3D:translation" in t.column_names:
                idx, trans, quat = self.poses(entity)
                out = pa.table({self.timeline_of(entity): idx, **{k: trans[:, j] for j, k in enumerate("xyz")},
                                **{f"q{k}": quat[:, j] for j, k in enumerate("xyzw")}})
            elif "Tensor:data" in t.column_names:
                idx, arrays = self.tensors(entity)
                out, flat = pa.table({self.timeline_of(entity): idx,
                                      "shape": pa.array([list(a.shape) for a in arrays], type=pa.list_(pa.int64())),
                                      "values": pa.array([a.ravel().astype(np.float64) for a in arrays],
                                                         type=pa.list_(pa.float64()))}), False
            else:
                out, flat = t.drop_columns([ROW_ID]), False
                out = pa.table({c: _parquet_safe(out.column(c)) for c in out.column_names})
            tables.append((entity.strip("/").replace("/", "__"), out, flat))
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"--export {folder}: cannot be made ({exc.strerror or exc})") from None
        written = []
        for stem, out, flat in tables:
            pq.write_table(out, folder / f"{stem}.parquet")
            written.append(folder / f"{stem}.parquet")
            if csv and flat:
                pcsv.write_csv(out, folder / f"{stem}.csv")
                written.append(folder / f"{stem}.csv")
        return written


def _tensor(row) -> np.ndarray:
    """One ``Tensor:data`` row as an array: the row's (only) tensor holds its shape and a buffer, a
    union over element types whose active child holds the numbers, typed."""
    tensor = row.values[0]
    return tensor["buffer"].value.values.to_numpy(zero_copy_only=False).reshape(tensor["shape"].as_py())


def _has_union(t: pa.DataType) -> bool:
    if pa.types.is_union(t):
        return True
    if pa.types.is_struct(t):
        return any(_has_union(f.type) for f in t)
    if pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t):
        return _has_union(t.value_type)
    return False


def _parquet_safe(col):
    """A column Parquet can hold: as it is, or (a union inside) each row as JSON text."""
    if not _has_union(col.type):
        return col
    return pa.array([None if v is None else json.dumps(v, default=str) for v in col.to_pylist()], type=pa.string())


def _ordered(timelines) -> list[str]:
    """Timelines in index order: step, episode, sample, other sequences, then sim_time."""
    rank = {"step": 0, "episode": 1, "sample": 2, "sim_time": 9}
    return sorted(timelines, key=lambda t: (rank.get(t, 5), t))


def _index(col) -> np.ndarray:
    arr = np.asarray(col.to_numpy() if hasattr(col, "to_numpy") else col)
    if arr.dtype.kind == "m":  # durations come back as timedelta64[ns]
        return arr.astype("int64") / 1e9
    return arr.astype(np.int64)


def _rows(col) -> np.ndarray:
    """A ``Scalars:scalars`` list column as an ``(n, width)`` float64 array, NaN-padded."""
    fast = numeric_rows(col)
    if fast is not None:
        return fast.astype(np.float64)
    rows = col.to_pylist()
    width = max((len(v) for v in rows if v is not None), default=1)
    out = np.full((len(rows), width), np.nan)
    for i, v in enumerate(rows):
        if v is not None:
            out[i, :len(v)] = v
    return out


@dataclass(frozen=True)
class Framing:
    """What the ``.rrd`` framing says of a file, read from its headers alone.

    A file is a stream header (``RRF`` magic, 12 bytes), then messages of a 16-byte header
    (kind, payload length; little-endian u64) and a payload. The writer ends a stream with an
    end message (kind 0) whose payload is the footer, then a 32-byte trailer ending in
    ``RRF2FOOT`` and a u32. ``good`` is the byte after the last whole data message."""

    size: int
    good: int  # bytes that hold whole messages (and, when complete, the footer too)
    complete: bool  # the end message and its trailer are there
    damage: str | None  # where the file ends inside something, or None


_MAGIC = b"RRF"
_STREAM_HEADER = 12
_TRAILER = 32
_TRAILER_MAGIC = b"RRF2FOOT"


def scan(path: Path) -> Framing | None:
    """The framing of ``path`` (see :class:`Framing`); None when it does not start as an ``.rrd``
    stream. Every rerun version this project allows
    writes this framing; deciding truncation here keeps the verdict the same whichever of them
    is installed (0.41 refuses a file cut inside a message, 0.46 reads it with a warning)."""
    size = path.stat().st_size
    if size == 0:
        return Framing(0, 0, False, "the file is empty")
    with open(path, "rb") as f:
        if f.read(3) != _MAGIC:
            return None
        if size < _STREAM_HEADER:
            return Framing(size, 0, False, f"the file ends inside its header (byte {size} of {_STREAM_HEADER})")
        off = _STREAM_HEADER
        while off < size:
            f.seek(off)
            head = f.read(MESSAGE_HEADER)
            if len(head) < MESSAGE_HEADER:
                return Framing(size, off, False, f"the file ends inside a message header (byte {size})")
            kind, length = struct.unpack("<QQ", head)
            end = off + MESSAGE_HEADER + length
            if kind != 0:  # a data message
                if end > size:
                    return Framing(size, off, False, f"the file ends inside a message (byte {size} of {end})")
                off = end
                continue
            # the end of a stream: its payload is the footer, then (rerun >= 0.41) the trailer
            f.seek(end)
            trailer = f.read(_TRAILER)
            nxt = end + _TRAILER if len(trailer) == _TRAILER and trailer[20:28] == _TRAILER_MAGIC else end
            if nxt == end and length and (end + _TRAILER > size or end > size):  # a footer needs its trailer
                return Framing(size, off, False, f"the file ends inside its footer (byte {size} of "
                                                 f"{end + _TRAILER}); every data message is there")
            if nxt == size:
                return Framing(size, size, True, None)
            f.seek(nxt)
            if f.read(3) != _MAGIC:
                return Framing(size, off, False, f"unexpected bytes after the footer (bytes {nxt} to {size})")
            off = nxt + _STREAM_HEADER  # another stream follows (files concatenated)
        # the last whole message ends the file, with no end of stream: a writer that was killed
        return Framing(size, off, False, None)


def _copy_prefix(src: Path, dst: Path, n: int) -> None:
    with open(src, "rb") as a, open(dst, "wb") as b:
        while n > 0:
            buf = a.read(min(n, 1 << 22))
            if not buf:
                break
            b.write(buf)
            n -= len(buf)


def _quiet_rerun() -> None:
    """rerun's Rust side logs to stderr (``WARN re_log_encoding …``); the testbed says what matters
    in its own words, so only rerun's errors may pass."""
    os.environ.setdefault("RUST_LOG", "error")


def _load(path: Path) -> tuple[list, bool]:
    """The chunks of ``path`` as (entity, is_static, timelines, record batch), and whether rerun
    found its footer. ``RuntimeError`` from rerun passes through."""
    _quiet_rerun()
    from rerun.chunk import RrdReader
    with warnings.catch_warnings(record=True) as caught:  # rerun warns when the footer is missing
        warnings.simplefilter("always")
        chunks = [(ch.entity_path, ch.is_static, tuple(ch.timeline_names), ch.to_record_batch())
                  for ch in RrdReader(str(path)).stream()]
    return chunks, not any("footer" in str(w.message) for w in caught)


def _reason(exc: Exception, read: Path) -> str:
    """rerun's first line, without its "Failed to read RRD file at <the file it read>: "."""
    message = str(exc)
    first = message.splitlines()[0] if message else type(exc).__name__
    return first.replace(f"Failed to read RRD file at {read}: ", "")


def _not_readable(path: Path, exc: Exception) -> RecordingError:
    return RecordingError(f"{path}: not a readable rerun recording: {_reason(exc, path)}")


def read_recording(path: str | Path) -> Recording:
    """Open a ``.rrd`` file (see the module docstring); ``RecordingError`` with one line if it cannot."""
    path = Path(path)
    if path.is_dir():
        raise RecordingError(f"{path}: a folder, not a recording")
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording")
    try:
        framing = scan(path)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if framing is None:
        raise RecordingError(f"{path}: not a rerun recording (it does not start with the .rrd header)")
    damage = framing.damage
    truncated = damage is not None
    if framing.good <= _STREAM_HEADER:
        raise RecordingError(f"{path}: the recording holds no data" + (f" ({damage})" if damage else ""))
    part = path  # the file rerun reads: a whole copy of the part before the damage when truncated
    try:
        if not truncated:
            chunks, complete = _load(path)
        else:  # read only the whole messages: a well-formed stream with no footer
            with tempfile.TemporaryDirectory() as tmp:
                part = Path(tmp) / path.name
                _copy_prefix(path, part, framing.good)
                chunks, _ = _load(part)
    except (RuntimeError, ValueError, OSError) as exc:
        if truncated:
            raise RecordingError(f"{path}: not a readable rerun recording: {damage}, and the part before is "
                                 f"damaged too ({_reason(exc, part)})") from None
        raise _not_readable(path, exc) from None
    complete = framing.complete
    chunks = [c for c in chunks if not c[0].startswith("/__")]  # rerun's own properties
    if not chunks:
        raise RecordingError(f"{path}: the recording holds no data" + (f" ({damage})" if damage else ""))
    static: dict[str, dict[str, pa.Array]] = {}
    temporal: dict[str, list[pa.Table]] = {}
    timeline_names: set[str] = set()
    spans: dict[str, list[float]] = {}
    for entity, is_static, tls, batch in chunks:
        names = batch.schema.names
        if is_static:
            comps = static.setdefault(entity, {})
            for c in names:
                if c != ROW_ID:
                    comps[c] = batch.column(c).slice(len(batch) - 1)
            continue
        timeline_names.update(tls)
        table = pa.table({c: batch.column(c) for c in names})  # without rerun's field metadata
        temporal.setdefault(entity, []).append(table)
        for tl in tls:
            vals = _index(batch.column(tl)) if len(batch) else None
            if vals is not None and tl not in WALL_CLOCK:
                spans.setdefault(tl, []).extend([float(vals.min()), float(vals.max())])
    return Recording(path, complete, truncated, len(chunks), damage, static, temporal, timeline_names,
                     {tl: (min(v), max(v)) for tl, v in spans.items()})
