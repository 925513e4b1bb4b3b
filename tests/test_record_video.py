"""``--record-video``: the camera's frames inside the run's recording, as an AV1 video whose
frames are the ones ``testbed video`` renders, on the right steps and episodes, the same bytes
for the same seed; the episode schedule, the frame size option, and what an interrupt leaves."""

import io
import pickle
import sys

import numpy as np
import pytest

from sim.recording import read_recording
from testbed import record_video as rv
from testbed import video as tv
from testbed.cli import main

pytest.importorskip("imageio_ffmpeg")


@pytest.fixture(scope="module")
def runs(tmp_path_factory, needs_gl_module):
    out = tmp_path_factory.mktemp("record-video")
    learn = ["learn", "--quiet", "--kw", "layout=grid3x3", "--episodes", "10", "--eval-episodes", "2",
             "--record-video", "--video-size", "64x48"]
    assert main(learn + ["--out", str(out / "a")]) == 0
    assert main(learn + ["--out", str(out / "b")]) == 0
    assert main(["learn", "--quiet", "--kw", "layout=grid3x3", "--episodes", "10", "--eval-episodes", "2",
                 "--out", str(out / "plain")]) == 0
    assert main(["localize", "--quiet", "--seeds", "2", "--record-seeds", "2", "--global", "--steps", "6",
                 "--particles", "200", "--methods", "mcl,hmm", "--layout", "grid3x3", "--record-video",
                 "--video-size", "64x64", "--out", str(out / "loc")]) == 0
    assert main(["navigate", "--quiet", "--seeds", "1", "--record-seeds", "1", "--policies", "mls,qmdp",
                 "--layout", "grid3x3", "--max-steps", "6", "--record-video", "--video-size", "64x64",
                 "--out", str(out / "nav")]) == 0
    return {k: read_recording(next((out / k).glob("*.rrd"))) for k in ("a", "b", "plain", "loc", "nav")}


@pytest.mark.parametrize("episode,shown", [(0, True), (1, True), (2, False), (7, False), (8, True), (9, False),
                                           (26, False), (27, True), (28, False), (729, True), (999, False),
                                           (1000, True), (1001, False), (1500, False), (2000, True)])
def test_the_schedule_is_the_cubes_below_1000_then_every_1000th(episode, shown):
    assert rv.on_schedule(episode) is shown


def _chosen(track):
    """Frame indices of the episodes the learn video shows: 0, 1, 8 of 10, and evaluation 0."""
    return np.nonzero(np.isin(track.episode, [0, 1, 8, track.trained]))[0]


def test_a_learn_video_holds_the_chosen_episodes_on_their_steps(runs):
    rec = runs["a"]
    data, media, steps, stamps = rec.video("/video")
    assert media == "video/mp4" and data[4:8] == b"ftyp"
    track = tv.plan(rec)
    keep = _chosen(track)
    assert np.array_equal(steps, track.steps[keep])
    episodes = np.asarray(rec.table("/video").column("episode").to_numpy())
    assert np.array_equal(episodes, track.episode[keep]) and set(episodes) == {0, 1, 8, 10}
    assert np.all(np.diff(stamps) > 0)  # one frame per step, in order
    # the video decodes to the frames testbed video renders of those steps, up to the codec's loss
    got_steps, got = rv.read_video(rec)
    assert got.shape == (len(keep), 48, 64, 3) and np.array_equal(got_steps, steps)
    want = np.stack(list(tv.frames(track.take(keep), width=64, height=48)))
    err = np.abs(got.astype(int) - want).mean(axis=(1, 2, 3))
    assert err.max() < 6.0, err.max()
    # ...and not to those of other steps: frame 1 against frame 0's picture
    moved = np.abs(want[1:].astype(int) - want[:-1]).mean(axis=(1, 2, 3)) > 1.0
    assert moved.any()


def test_the_same_seed_gives_the_same_video_bytes(runs):
    assert runs["a"].video("/video")[0] == runs["b"].video("/video")[0]


def test_recording_the_video_changes_nothing_else(runs):
    from sim.recording import diff
    assert [d for d in diff(runs["a"], runs["plain"]) if not d.entity.startswith("/meta")
            and not d.entity.startswith("/video")] == []
    assert not any(e.startswith("/video") for e in runs["plain"].entities)


def test_the_renderer_draws_exactly_testbed_videos_frames(runs, tmp_path, monkeypatch):
    """The renderer process's loop, run here on the pickles the run sends it, with a writer that
    keeps the frames: bit for bit what testbed video renders."""
    import mujoco

    from sim import video as sv
    rec = runs["a"]
    track = tv.plan(rec)
    keep = _chosen(track)
    shown = track.take(keep)
    model = tmp_path / "m.mjb"
    mujoco.mj_saveModel(tv.plan(rec).model, str(model), None)
    stdin = io.BytesIO()
    pickle.dump(str(model), stdin)  # the world first, then the episodes
    for e in (0, 1, 8, 10):
        rows = shown.episode == e
        pickle.dump((shown.captions[int(np.nonzero(rows)[0][0])], shown.qpos[rows]), stdin)
    stdin.seek(0)
    written = []

    class Keep:
        def __init__(self, *a, **k):
            pass

        def write(self, frame):
            written.append(frame.copy())

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return None
    monkeypatch.setattr(sv, "VideoWriter", Keep)
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(stdin))
    monkeypatch.setattr("os.nice", lambda n: 0)
    rv._render([str(tmp_path / "x.mp4"), "64", "48", "top", "robot"])
    want = list(tv.frames(shown, width=64, height=48))
    assert len(written) == len(want) and all(np.array_equal(a, b) for a, b in zip(written, want))


def test_localize_and_navigate_videos_per_seed_and_walk(runs):
    loc = runs["loc"]
    for seed in (0, 1):
        steps, frames = rv.read_video(loc, f"/video/{seed}")
        assert np.array_equal(steps, np.arange(7)) and frames.shape == (7, 64, 64, 3)  # the start and 6 moves
    _, first = rv.read_video(loc, "/video/1")
    track = tv.plan(loc, seed=1)
    want = np.stack(list(tv.frames(track, width=64, height=64, overlays=["particles", "estimate"])))
    assert np.abs(first.astype(int) - want).mean() < 6.0
    nav = runs["nav"]
    walks = tv.navigate_walks(nav)
    assert walks[0] == ["mls", "qmdp"]  # in the run's order
    with pytest.raises(ValueError, match="policy voting: no walk of it from seed 0; recorded: mls, qmdp$"):
        tv.plan(nav, seed=0, policy="voting")
    for policy in walks[0]:
        steps, frames = rv.read_video(nav, f"/video/0/{policy}")
        track = tv.plan(nav, seed=0, policy=policy)
        assert np.array_equal(steps, track.steps) and len(frames) == len(track.steps)


@pytest.mark.parametrize("size,words", [("240", "WIDTHxHEIGHT"), ("0x240", "[16, 4096]"), ("241x240", "even"),
                                        ("240x5000", "[16, 4096]"), ("axb", "WIDTHxHEIGHT")])
def test_a_bad_video_size_is_one_line_and_nothing_written(tmp_path, capsys, size, words):
    assert main(["learn", "--quiet", "--record-video", "--video-size", size, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--video-size" in err[0] and words in err[0], err
    assert list(tmp_path.iterdir()) == []


def test_no_camera_no_video(tmp_path, capsys):
    assert main(["learn", "--quiet", "--env", "FrozenLake-v1", "--record-video", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no camera for FrozenLake-v1" in err[0]
    assert list(tmp_path.iterdir()) == []


def test_an_aborted_video_stops_its_renderer_and_leaves_nothing(tmp_path, needs_gl_module):
    import gymnasium as gym

    from sim.recording import Recorder
    with Recorder(tmp_path / "r.rrd"):
        video = rv.LearnVideo("testbed/Maze-v0", (64, 64), trained=5)
        env = video.wrap(gym.make("testbed/Maze-v0", layout="grid3x3"))
        env.reset(seed=0)
        for _ in range(3):
            env.step(env.action_space.sample())
        env.reset(seed=1)  # episode 0 handed over
        scratch = video._tmp.name
        video.abort()
        assert video._proc.poll() is not None
        from pathlib import Path
        assert not Path(scratch).exists()
    assert not any(e.startswith("/video") for e in read_recording(tmp_path / "r.rrd").entities)


def test_a_run_that_fails_before_its_world_is_built_stops_the_renderer(tmp_path, monkeypatch):
    # the renderer starts with the run, before the world is built; building it fails here
    import testbed.learn as tl
    started = []
    real = rv.LearnVideo.__init__

    def spy(self, *a, **k):
        real(self, *a, **k)
        started.append(self)
    monkeypatch.setattr(rv.LearnVideo, "__init__", spy)

    def no_world(*a, **k):
        raise ValueError("no world")
    monkeypatch.setattr(tl, "build", no_world)
    with pytest.raises(ValueError, match="no world"):
        tl.run_one(tl.LearnConfig(record_video=True, episodes=2), out=tmp_path, stem="s")
    assert len(started) == 1 and started[0]._proc.poll() is not None
    from pathlib import Path
    assert not Path(started[0]._tmp.name).exists()


def test_the_renderer_told_nothing_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO()))
    monkeypatch.setattr("os.nice", lambda n: 0)
    rv._render([str(tmp_path / "x.mp4"), "64", "48", "top", "robot"])
    assert list(tmp_path.iterdir()) == []
