"""Rewriting recordings for tests: the same chunks, one of them altered."""

from __future__ import annotations

import pyarrow as pa
import rerun as rr
from rerun.chunk import Chunk, RrdReader


def rewrite(src, dst, edit, after=None) -> int:
    """Copy ``src`` to ``dst`` chunk by chunk; ``edit(entity, is_static, batch)`` returns the batch to
    write (or None to drop the chunk); ``after(rec)`` may log more. Returns how many batches
    ``edit`` changed."""
    rec = rr.RecordingStream("testbed", recording_id="rewritten")
    rec.save(str(dst))
    chunks, changed = [], 0
    for ch in RrdReader(str(src)).stream():
        if ch.entity_path.startswith("/__"):
            continue
        batch = ch.to_record_batch()
        new = edit(ch.entity_path, ch.is_static, batch)
        if new is None:
            changed += 1
            continue
        changed += new is not batch
        out = Chunk.from_record_batch(new)
        chunks += out if isinstance(out, list) else [out]
    rr.send_chunks(chunks, recording=rec)
    if after is not None:
        after(rec)
    rec.disconnect()
    return changed


def set_column(batch: pa.RecordBatch, name: str, rows: list) -> pa.RecordBatch:
    i = batch.schema.get_field_index(name)
    return batch.set_column(i, batch.schema.field(i), pa.array(rows, type=batch.schema.field(i).type))


def edit_scalar(entity: str, index: int, col: int, value: float, timeline: str = "step"):
    """An ``edit`` that sets number ``col`` of the row of ``entity`` at ``timeline`` = ``index``."""
    done = []

    def edit(e, is_static, batch):
        if e != entity or is_static or done or timeline not in batch.schema.names:
            return batch
        at = batch.column(timeline).to_pylist()
        if index not in at:
            return batch
        rows = batch.column("Scalars:scalars").to_pylist()
        rows[at.index(index)][col] = value
        done.append(True)
        return set_column(batch, "Scalars:scalars", rows)
    return edit


def edit_text(entity: str, change):
    """An ``edit`` that replaces the static text of ``entity`` by ``change(text)``."""
    def edit(e, is_static, batch):
        if e != entity or not is_static or "TextDocument:text" not in batch.schema.names:
            return batch
        rows = batch.column("TextDocument:text").to_pylist()
        rows = [[change(r[0])] if isinstance(r, list) else change(r) for r in rows]
        return set_column(batch, "TextDocument:text", rows)
    return edit
