"""Recording runs to rerun ``.rrd`` files — headless, buffered, readable back without a viewer.

Overview
--------
- :mod:`~sim.recording.writer` — :class:`Recorder`: one run's stream saved to a file, per-step
  rows buffered in tables and sent in columns; :func:`claim_path` gives concurrent runs
  distinct files; the run's metadata and how it ended (``/meta``, ``/meta/status``).
- :mod:`~sim.recording.scene` — :func:`log_world`: a compiled MuJoCo model as static rerun
  geometry, moving bodies under ``/world/bodies``.
- :mod:`~sim.recording.wrapper` — :class:`RecordRun`: a gymnasium wrapper that records an
  environment step by step; :func:`read_env_run` and :func:`replay` read and re-step it.
- :mod:`~sim.recording.reader` — :func:`read_recording`: a file back as metadata, entities,
  timelines and Arrow tables, truncated files up to the damage.
- :mod:`~sim.recording.diff` — :func:`diff`: where two recordings first differ.

This package names no entity path of the layers above it: those that record something
(``learning``, ``estimation``) own a module that writes and reads their own paths.

Recommended import::

    from sim.recording import Recorder, RecordRun, read_recording

Example (recording: see :class:`RecordRun`)::

    from sim.recording import read_recording, diff
    rec = read_recording("recordings/maze.rrd")
    rec.series("/metrics/reward")                  # (steps, values) as numpy arrays
    rec.scalars("/metrics/reward").to_pandas()     # step, sim_time, value (pip install ".[pandas]")
    diff(rec, read_recording("recordings/again.rrd"))  # [] when they hold the same data
"""

from .diff import Difference, diff
from .reader import Recording, RecordingError, read_recording
from .scene import body_entity, geom_archetype, log_world, moving_bodies
from .writer import OutputFolderError, Recorder, RecordingWriteError, StepTable, claim_path
from .wrapper import EnvRun, RecordRun, read_env_run, replay

__all__ = ["Difference", "EnvRun", "OutputFolderError", "Recorder", "RecordRun", "Recording", "RecordingError",
           "RecordingWriteError",
           "StepTable", "body_entity", "claim_path", "diff", "geom_archetype", "log_world", "moving_bodies",
           "read_env_run", "read_recording", "replay"]
