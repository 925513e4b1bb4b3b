"""``testbed replay --verify``: re-run a recording and compare it with itself, bit for bit.

``full`` (the default) re-runs the recorded experiment from the recorded config and seeds —
agent, exploration, environment, filters — into a scratch folder and compares every
recorded stream with the new run (:func:`sim.recording.diff`): actions, observations,
rewards, terminated/truncated, ``qpos``/``qvel``, poses, readings, estimates, episode
returns, the final Q-table. ``actions`` re-steps the recorded environment with the recorded
actions only (:func:`sim.recording.replay`): quicker, and it checks the env alone.

A truncated or interrupted recording is compared as far as it goes. Outcomes: ``ok``;
``failed`` with the first difference (entity, timeline, index, recorded and re-run values);
``cannot`` when the run cannot be re-simulated, and why.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from sim.recording import Difference, Recording, diff, read_recording, replay
from sim.recording.provenance import VOLATILE, describe_changes, version_changes

from .config import ConfigError, from_dict
from .experiments import EXPERIMENTS, PARTIAL_IGNORE
from .reports import REPORT

EXIT = {"ok": 0, "failed": 1, "cannot": 3}


@dataclass
class Verdict:
    status: str  # ok | failed | cannot
    mode: str
    message: str
    differences: list[Difference] = field(default_factory=list)
    versions: list[str] = field(default_factory=list)  # packages recorded under another version than now

    def __str__(self) -> str:
        head = {"ok": "verify: OK", "failed": "verify: FAILED", "cannot": "cannot verify"}[self.status]
        lines = [f"{head} ({self.mode} mode): {self.message}"]
        lines += [f"  first difference: {d}" for d in self.differences[:1]]
        if len(self.differences) > 1:
            lines.append(f"  {len(self.differences) - 1} more entities differ: "
                         + ", ".join(d.entity for d in self.differences[1:6]) + (" …" if len(self.differences) > 6 else ""))
        if self.versions:
            why = ("the likely cause of the difference" if self.status == "failed"
                   else "the results still match" if self.status == "ok" else "note")
            lines.append(f"  versions: {describe_changes(self.versions)} ({why})")
        return "\n".join(lines)


def _partial(rec: Recording) -> str | None:
    """Why the recording holds only part of its run, or None when it is whole."""
    status = (rec.status or {}).get("status")
    if rec.truncated:
        return f"truncated ({rec.chunks} chunks read)"
    if status == "interrupted":
        return "interrupted"
    if status is None:
        return "not closed (no status: the writer was killed)"
    if status == "failed":
        return "failed"
    return None


def verify(rec: Recording, mode: str = "full", *, progress: bool = False) -> Verdict:
    """Re-run ``rec`` (``full``) or re-step its env (``actions``) and compare; ``progress`` shows
    the re-run's bars. The verdict names the packages recorded under other versions than now."""
    verdict = _verify(rec, mode, progress=progress)
    verdict.versions = version_changes(rec.metadata.get("versions"))
    return verdict


def _verify(rec: Recording, mode: str, *, progress: bool) -> Verdict:
    if mode == "actions":
        try:
            diffs, steps = replay(rec)
        except ValueError as exc:
            return Verdict("cannot", mode, str(exc))
        except Exception as exc:  # the env itself cannot be made again (a layout file gone, …)
            return Verdict("cannot", mode, f"the recorded environment cannot be re-made: {exc}")
        if diffs:
            return Verdict("failed", mode, f"re-stepped {steps} recorded actions", diffs)
        return Verdict("ok", mode, f"observations, rewards, terminated/truncated and physics match bit for bit "
                                   f"over {steps} re-stepped actions (the agent was not re-run)")
    kind = rec.metadata.get("kind")
    if kind not in EXPERIMENTS:
        return Verdict("cannot", mode, f"the recording names no testbed experiment (kind {kind!r}); "
                                       "try --mode actions for an environment run")
    cls, run, shorten = EXPERIMENTS[kind]
    try:
        cfg = from_dict(cls, rec.metadata.get("config", {}), source=f"{rec.path}: recorded config")
    except ConfigError as exc:
        return Verdict("failed", mode, f"the recorded config cannot have produced this run: {exc}")
    source = getattr(cfg, "source", None)
    if source is not None and not Path(source).is_file():
        return Verdict("cannot", mode, f"the run read {source}, which is not there any more")
    extra = {k: v for k, v in rec.metadata.items() if k not in (*VOLATILE, "kind", "seed", "config")}
    partial = _partial(rec)
    data = [e for e in rec.entities if not e.startswith("/meta") and rec.table(e) is not None]
    if not data:
        return Verdict("cannot", mode, f"the recording is {partial or 'complete'} but holds no rows of its run to "
                                       "compare (it stopped before anything was finished)")
    if partial and shorten is not None:
        cfg = shorten(cfg, rec)  # the re-run's own config then differs: the metadata is not compared
    with tempfile.TemporaryDirectory(prefix="testbed-verify-") as tmp:
        run(cfg, out=Path(tmp), stem="verify", metadata=extra, progress=progress)
        again = read_recording(next(Path(tmp).glob("*.rrd")))
        ignore = (f"/{REPORT}",) + (("/meta/status", "/meta/json", *PARTIAL_IGNORE.get(kind, ())) if partial else ())
        diffs = diff(rec, again, ignore=ignore, prefix=partial is not None)
        rows = sum(rec.table(e).num_rows for e in data)
    what = f"re-ran {kind} from the recorded config and seeds"
    if diffs:
        return Verdict("failed", mode, what, diffs)
    part = f"; the recording is {partial}, so only the part that is there was compared" if partial else ""
    return Verdict("ok", mode, f"{what}: {len(rec.entities)} entities, {rows} rows match bit for bit{part}")
