"""``--record-video``: the top camera's frames logged into the run's own recording, so that the
rerun viewer plays the robot beside the plots.

The frames are the ones ``testbed video`` renders from the recording (:mod:`testbed.video`: the
recorded poses, no physics), encoded as AV1 in MP4 — the codec the viewer decodes by itself
(see :data:`sim.video.CODECS`) — and logged with :meth:`sim.recording.Recorder.video` under
``/video``. A learn run renders its chosen episodes as it trains (:class:`LearnVideo`), the
encoder working on the other core; localize and navigate runs are rendered from the recording
at their end (:func:`log_run_video`):

==========================  ==================================================================
``/video``                  ``learn``: training episodes 0, 1, 8, 27, 64, … (the cubes below
                            1000, then every 1000th: gymnasium ``RecordVideo``'s default
                            schedule) and the first evaluation episode, on ``step`` and
                            ``episode``
``/video/S``                ``localize``: seed S's walk with the MCL cloud and the estimates
``/video/S/POLICY``         ``navigate``: seed S's walk under POLICY with its belief
==========================  ==================================================================

:func:`read_video` reads one back as frames. An interrupted run keeps its recording without a
video: rendering after Ctrl-C would hold the user up.
"""

from __future__ import annotations

import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .config import ConfigError

VIDEO = "video"
#: Frames per second of the logged videos (the viewer shows frame i at step i whatever the rate).
FPS = 10.0


def parse_size(text: str) -> tuple[int, int]:
    """``"240x240"`` as ``(240, 240)``; ``ValueError`` naming the option unless both are even, 16–4096."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--video-size {text!r}: give it as WIDTHxHEIGHT, e.g. 240x240") from None
    for v in (w, h):
        if not 16 <= v <= 4096 or v % 2:
            raise ValueError(f"--video-size {text}: each side an even number in [16, 4096]")
    return w, h


def check_video_size(text: str) -> None:
    """``ConfigError`` for a ``video_size`` that :func:`parse_size` refuses."""
    try:
        parse_size(text)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def on_schedule(episode: int) -> bool:
    """Episodes 0, 1, 8, 27, … (perfect cubes below 1000), then every 1000th."""
    if episode < 1000:
        return round(episode ** (1.0 / 3.0)) ** 3 == episode
    return episode % 1000 == 0


class LearnVideo:
    """A learn run's ``/video``, made while it trains. The renderer process (``python -m
    testbed.record_video``) starts with the object, before the run's own imports and its world,
    so that its imports overlap theirs; :meth:`wrap` sends it the world and puts a :class:`sim.video.EpisodePoses` around the env. Each chosen episode's
    poses and caption, once it is over, are piped to the renderer, which draws the frames
    ``testbed video`` gives with :class:`sim.video.Scene` and feeds the AV1 encoder. The training
    waits for neither — on two cores they run beside it, where a thread would take turns with it
    for Python's lock — and :meth:`close` waits for both and logs the video into ``recorder``.
    Episodes ``0 … trained - 1`` are training, the next the first evaluation."""

    def __init__(self, env_id: str, size: tuple[int, int], trained: int):
        from .video import CAMERAS
        self.trained = trained
        camera, moving = CAMERAS[env_id]
        self._tmp = tempfile.TemporaryDirectory(prefix="testbed-video-")
        self.mp4 = Path(self._tmp.name) / "learn.mp4"
        self.env = None
        self.steps: list[np.ndarray] = []
        self.episodes: list[np.ndarray] = []
        self._proc = subprocess.Popen([sys.executable, "-m", "testbed.record_video", str(self.mp4),
                                       str(size[0]), str(size[1]), camera, *moving],
                                      stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def pick(self, episode: int) -> bool:
        return on_schedule(episode) if episode < self.trained else episode == self.trained

    def wrap(self, env):
        import mujoco

        from sim.video import EpisodePoses
        model = Path(self._tmp.name) / "model.mjb"
        mujoco.mj_saveModel(env.unwrapped.model, str(model), None)  # the renderer's own copy
        self._send(str(model))
        self.env = EpisodePoses(env, self.pick, self._episode)
        return self.env

    def _send(self, message) -> None:
        pickle.dump(message, self._proc.stdin)
        self._proc.stdin.flush()

    def _episode(self, episode: int, qpos: np.ndarray, steps: np.ndarray, episode_return: float) -> None:
        from .video import episode_caption
        self.steps.append(steps)
        self.episodes.append(np.full(len(steps), episode, dtype=np.int64))
        self._send((episode_caption(episode, self.trained, episode_return), qpos))

    def close(self, recorder) -> int:
        """Ends the last episode, waits for the frames and logs them; returns the frame count."""
        try:
            self.env.finish()
            self._proc.stdin.close()
            err = self._proc.stderr.read().decode(errors="replace").strip()
            if self._proc.wait() != 0:
                raise RuntimeError(f"--record-video: the renderer failed: {err.splitlines()[-1] if err else ''}")
            if not self.steps:
                return 0
            return recorder.video(VIDEO, self.mp4, step=np.concatenate(self.steps),
                                  episode=np.concatenate(self.episodes))
        finally:
            self.abort()

    def abort(self) -> None:
        """Drops the video (an interrupted run): the renderer stops, nothing is logged."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        for f in (self._proc.stdin, self._proc.stderr):
            try:
                f.close()
            except OSError:  # a pipe whose reader is gone
                pass
        self._tmp.cleanup()


def _render(argv: list[str]) -> None:
    """The renderer process: ``OUT.mp4 WIDTH HEIGHT CAMERA BODY…``, then on stdin the pickled path
    of the world's ``.mjb`` and ``(caption, qpos)`` pickles until it closes. Its imports run
    before the world arrives."""
    import os
    os.nice(10)  # behind the training on a shared core; the encoder it starts inherits this
    from sim.drawing import draw_text  # first: sim chooses MuJoCo's GL backend
    from sim.video import Scene, VideoWriter

    import mujoco
    width, height = int(argv[1]), int(argv[2])
    stdin = sys.stdin.buffer
    writer = VideoWriter(argv[0], FPS, codec="av1")
    try:
        model = mujoco.MjModel.from_binary_path(pickle.load(stdin))
    except EOFError:  # the run ended before it built its world
        writer.abort()
        return
    scene = Scene(model, width, height, argv[3], argv[4:])
    try:
        with writer:
            while True:
                try:
                    caption, qpos = pickle.load(stdin)
                except EOFError:
                    break
                for q in qpos:
                    frame = scene.composite(q)
                    draw_text(frame, caption)
                    writer.write(frame)
    finally:
        scene.close()


def tracks(rec):
    """``[(entity, track, overlays, times)]``: what :func:`log_run_video` logs for a localize or
    navigate recording ``rec``."""
    from .video import navigate_walks, plan
    kind = rec.metadata.get("kind")
    out = []
    if kind == "localize":
        from estimation.record import read_localization
        loc = read_localization(rec) or {"seeds": {}}
        for k in [s for s, v in loc["seeds"].items() if "truth" in v]:
            track = plan(rec, seed=k)
            overlays = [o for o in ("particles", "estimate") if o in track.overlays]
            out.append((f"{VIDEO}/{k}", track, overlays, {"step": track.steps}))
    elif kind == "navigate":
        for k, policies in navigate_walks(rec).items():
            for policy in policies:
                track = plan(rec, seed=k, policy=policy)
                out.append((f"{VIDEO}/{k}/{policy}", track, list(track.overlays), {"step": track.steps}))
    else:
        raise ValueError(f"--record-video: no video made after a {kind} run (localize and navigate)")
    for _, track, _, _ in out[1:]:  # one recording, one world: built once, its background rendered once
        track.model = out[0][1].model
    return out


def log_run_video(recorder, size: tuple[int, int]) -> list[tuple[str, int]]:
    """Renders what ``recorder`` has written so far and logs it under ``/video`` (see the module
    docstring); returns ``[(entity, frames)]``."""
    from sim.recording import read_recording
    from sim.video import Scene, VideoWriter

    from .video import frames
    recorder.flush()
    rec = read_recording(recorder.path)
    logged = []
    todo = [t for t in tracks(rec) if len(t[1].steps)]
    if not todo:
        return logged
    first = todo[0][1]
    scene = Scene(first.model, size[0], size[1], first.camera, first.moving)
    try:
        with tempfile.TemporaryDirectory(prefix="testbed-video-") as tmp:
            for n, (entity, track, overlays, times) in enumerate(todo):
                mp4 = Path(tmp) / f"{n}.mp4"
                with VideoWriter(mp4, FPS, codec="av1") as writer:
                    for frame in frames(track, width=size[0], height=size[1], overlays=overlays, scene=scene):
                        writer.write(frame)
                logged.append((entity, recorder.video(entity, mp4, **times)))
                mp4.unlink()
    finally:
        scene.close()
    recorder.flush()
    return logged


def read_video(rec, entity: str = VIDEO) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, frames)``: a logged video decoded, ``frames`` ``(n, H, W, 3)`` uint8."""
    import imageio.v2 as iio
    data, _, steps, _ = rec.video(entity)
    with tempfile.NamedTemporaryFile(suffix=".mp4") as f:
        f.write(data)
        f.flush()
        reader = iio.get_reader(f.name, format="FFMPEG")
        try:
            images = np.stack([np.asarray(im) for im in reader])
        finally:
            reader.close()
    return steps, images


if __name__ == "__main__":
    _render(sys.argv[1:])
