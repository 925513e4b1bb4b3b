import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from rerun.chunk import RrdReader

from sim.recording import Recorder, RecordingError, RecordRun, read_recording, summarise, verify_recording


def record_maze(path, steps=120, seed=0, wrapper=RecordRun):
    logged = {"actions": [], "rewards": [], "qpos": [], "obs": []}
    with Recorder(path, metadata={"seed": seed}) as rec:
        env = wrapper(gym.make("testbed/Maze-v0", layout="grid3x3", slip=0.2), rec)
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        for k in range(steps):
            a = int(rng.integers(5))
            obs, r, term, trunc, _ = env.step(a)
            logged["actions"].append(a)
            logged["rewards"].append(r)
            logged["qpos"].append(env.unwrapped.data.qpos.copy())
            logged["obs"].append(obs.copy())
            if term or trunc:
                env.reset(options={"start": [0, 2]} if k % 2 else None)
        env.close()
    return logged


def test_round_trip_reads_back_what_was_logged(tmp_path):
    path = tmp_path / "sub" / "dir" / "maze.rrd"  # missing folders are created
    logged = record_maze(path)
    rec = read_recording(path)
    assert rec.complete and rec.steps == 120 and rec.n_episodes >= 2
    steps, actions = rec.series("/actions")
    assert np.array_equal(steps, np.arange(120)) and np.array_equal(actions[:, 0], logged["actions"])
    assert np.array_equal(rec.series("/metrics/reward")[1][:, 0], logged["rewards"])
    assert rec.series("/physics/qpos")[1].tobytes() == np.array(logged["qpos"]).tobytes()
    assert np.array_equal(rec.series("/sensors/observation")[1], np.array(logged["obs"]))
    assert rec.env == {"env_id": "testbed/Maze-v0", "env_kwargs": {"layout": "grid3x3", "slip": 0.2},
                       "action_space": {"type": "Discrete", "n": 5}}
    assert rec.metadata["seed"] == 0 and rec.metadata["versions"]["mujoco"].startswith("4")
    assert set(rec.timelines) >= {"step", "sim_time", "episode"}
    assert 0 < rec.timelines["sim_time"][1] <= 120 * 0.4 + 1e-9  # MuJoCo time, restarting each episode
    assert "/world/static/wall0" in rec.entities and "/world/bodies/robot/chassis" in rec.entities
    assert "/world/trajectory" in rec.entities
    blueprints = RrdReader(str(path)).blueprints()  # the default layout travels in the file
    assert len(blueprints) == 1 and blueprints[0].application_id == "testbed"


def test_static_geometry_and_poses_are_logged(tmp_path):
    path = tmp_path / "m.rrd"
    record_maze(path, steps=10)
    chunks = {ch.entity_path: ch for ch in RrdReader(str(path)).stream()}
    assert chunks["/world/static/wall0"].is_static
    assert "Boxes3D:half_sizes" in chunks["/world/static/wall0"].to_record_batch().schema.names
    assert "Cylinders3D:radii" in chunks["/world/bodies/robot/chassis"].to_record_batch().schema.names
    poses = [ch for ch in RrdReader(str(path)).stream().filter(content="/world/bodies/robot", is_static=False)]
    rows = sum(ch.num_rows for ch in poses)
    assert rows >= 11  # the reset pose and one per step


def test_verify_passes_fresh_and_fails_doctored(tmp_path):
    good = tmp_path / "good.rrd"
    record_maze(good)
    ok, msg = verify_recording(read_recording(good))
    assert ok, msg

    class Doctored(RecordRun):
        def step(self, action):
            out = self.env.step(action)
            self.env_step_count = getattr(self, "env_step_count", 0) + 1
            fake = (action + 1) % 5 if self.env_step_count == 40 else action
            k, t = self.step_index, self.data.time
            self.recorder.scalars("actions", np.array([fake], dtype=np.float64), step=k, sim_time=t)
            self.recorder.scalars("physics/qpos", self.data.qpos.copy(), step=k, sim_time=t)
            self.recorder.scalars("physics/qvel", self.data.qvel.copy(), step=k, sim_time=t)
            self.step_index += 1
            return out

    bad = tmp_path / "bad.rrd"
    record_maze(bad, wrapper=Doctored)
    ok, msg = verify_recording(read_recording(bad))
    assert not ok and "step 39" in msg


def test_float32_logged_then_changed_in_place_is_not_changed(tmp_path):
    path = tmp_path / "f.rrd"
    with Recorder(path) as rec:
        buf = np.zeros(3, dtype=np.float32)
        for k in range(5):
            buf[:] = k
            rec.scalars("sensors/x", buf.copy(), step=k)
    _, values = read_recording(path).series("/sensors/x")
    assert np.array_equal(values[:, 0], [0, 1, 2, 3, 4])


def test_unwritable_folder_fails_before_the_run(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(ValueError, match="cannot write recordings to"):
        Recorder(blocker / "sub" / "r.rrd")


def test_garbage_and_truncated_files(tmp_path):
    garbage = tmp_path / "g.rrd"
    garbage.write_bytes(b"this is not a recording" * 10)
    with pytest.raises(RecordingError, match="not a readable rerun recording"):
        read_recording(garbage)
    good = tmp_path / "ok.rrd"
    record_maze(good, steps=50)
    data = good.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match="cut.rrd: not a readable rerun recording.*truncated"):
        read_recording(cut)
    with pytest.raises(RecordingError, match="no such recording"):
        read_recording(tmp_path / "missing.rrd")


def test_summary_text(tmp_path):
    path = tmp_path / "s.rrd"
    record_maze(path, steps=30)
    text = summarise(read_recording(path))
    assert "steps: 30" in text and "testbed/Maze-v0" in text and "timeline step: 0" in text


def test_lost_traveller_records_without_physics(tmp_path):
    path = tmp_path / "t.rrd"
    with Recorder(path) as rec:
        env = RecordRun(gym.make("testbed/LostTraveller-v0"), rec)
        env.reset(seed=0, options={"start": "A"})
        for a in (1, 2, 5):
            env.step(a)
        env.close()
    r = read_recording(path)
    assert r.steps == 3 and r.series("/metrics/return")[1][-1, 0] == 100.0
    ok, msg = verify_recording(r)
    assert not ok and "no physics" in msg


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "testbed.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300, **kw)


def _wait_for_steps(path: Path, timeout: float = 60.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if path.exists() and path.stat().st_size > 200_000:
            return
        time.sleep(0.3)
    raise AssertionError(f"{path} did not grow")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT, signal.SIGTERM])
def test_killed_run_leaves_a_readable_recording(tmp_path, sig):
    proc = subprocess.Popen([sys.executable, "-m", "testbed.cli", "learn", "--episodes", "100000", "--quiet",
                             "--out", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 60
        files = []
        while time.time() < deadline and not files:
            files = list(tmp_path.glob("learn-*.rrd"))
            time.sleep(0.2)
        assert files, "no recording was started"
        _wait_for_steps(files[0])
        proc.send_signal(sig)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    if sig != signal.SIGKILL:  # Ctrl-C and SIGTERM unwind: the recording is closed with its footer
        assert proc.returncode == 130
        assert "interrupted" in proc.stderr.read().decode()
    rec = read_recording(files[0])
    assert rec.steps > 100 and rec.complete == (sig != signal.SIGKILL)
    out = _cli("replay", files[0])
    assert out.returncode == 0 and "steps:" in out.stdout


def test_cli_replay_errors_are_one_line_exit_2(tmp_path):
    garbage = tmp_path / "g.rrd"
    garbage.write_bytes(b"\x00garbage" * 100)
    for target in (garbage, tmp_path / "missing.rrd"):
        out = _cli("replay", target)
        assert out.returncode == 2
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    out = _cli("replay", garbage, "--debug")
    assert out.returncode != 0 and "Traceback" in out.stderr


def test_cli_learn_replay_verify_view(tmp_path):
    out = _cli("learn", "--kw", "layout=grid3x3", "--kw", "slip=0.2", "--episodes", "60", "--quiet",
               "--algorithm", "q-learning,sarsa", "--out", tmp_path)
    assert out.returncode == 0, out.stderr
    assert "| q-learning |" in out.stdout and "| sarsa |" in out.stdout
    rrds = sorted(tmp_path.glob("learn-*.rrd"))
    assert len(rrds) == 2 and all(p.with_suffix(".npz").exists() for p in rrds)
    out = _cli("replay", rrds[0], "--verify")
    assert out.returncode == 0 and "verify: OK" in out.stdout, out.stdout + out.stderr
    assert "/learning/eval/success_rate" in out.stdout
    view = _cli("view", rrds[0], env={k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")})
    assert view.returncode == 0 and f"rerun --web-viewer {rrds[0]}" in view.stdout


def test_cli_learn_into_unwritable_folder(tmp_path):
    blocker = tmp_path / "f"
    blocker.write_text("")
    t0 = time.time()
    out = _cli("learn", "--episodes", "100000", "--quiet", "--out", blocker / "x")
    assert out.returncode == 1 and "cannot write recordings" in out.stderr and time.time() - t0 < 30


def test_cli_estimate(tmp_path):
    out = _cli("estimate", "--scenarios", "gaussian,range", "--filters", "kf,ukf,pf", "--particles", "300",
               "--seeds", "2", "--steps", "40", "--quiet", "--format", "json", "--out", tmp_path)
    assert out.returncode == 0, out.stderr
    assert "| range | PF | 300 |" in out.stdout
    rrd = next(tmp_path.glob("estimate-*.rrd"))
    rec = read_recording(rrd)
    assert "/estimation/gaussian/seed0/truth" in rec.entities and "/estimation/range/seed1/PF-300/position" in rec.entities
    assert any(e.startswith("/particles/range") for e in rec.entities)
    truth = rec.series("/estimation/gaussian/seed0/truth")[1]
    assert truth.shape == (40, 2)
    assert rrd.with_suffix(".json").exists()
    out = _cli("replay", rrd, "--verify")
    assert out.returncode == 0 and "verify: OK, truth and readings match bit for bit in 4" in out.stdout


def test_cli_demo_end_to_end(tmp_path):
    out = _cli("demo", "--quiet", "--out", tmp_path)
    assert out.returncode == 0, out.stderr
    assert "| q-learning | testbed/Maze-v0 layout=old_town" in out.stdout and "| sarsa |" in out.stdout
    assert "| range | PF | 1000 |" in out.stdout and "| gaussian | KF |" in out.stdout
    assert "100%" in out.stdout
    assert len(list(tmp_path.glob("demo-*.rrd"))) == 3
    assert "rerun" in out.stdout


def test_cli_localize_records_beliefs(tmp_path):
    out = _cli("localize", "--steps", "30", "--quiet", "--out", tmp_path)
    assert out.returncode == 0, out.stderr
    assert "| forward (filtering) |" in out.stdout and "| viterbi (most likely path) |" in out.stdout
    rrd = next(tmp_path.glob("localize-*.rrd"))
    rec = read_recording(rrd)
    assert "/localize/belief/filtered" in rec.entities and rec.series("/localize/cell")[1].shape == (31, 4)
    assert verify_recording(rec)[0]
    bad = _cli("localize", "--flip", "0.9", "--quiet", "--out", tmp_path)
    assert bad.returncode == 1 and "flip must be in [0, 0.5)" in bad.stderr


def test_cli_identify_from_a_recording(tmp_path):
    est = _cli("estimate", "--scenarios", "gaussian", "--filters", "kf", "--seeds", "1", "--steps", "100",
               "--quiet", "--out", tmp_path)
    assert est.returncode == 0, est.stderr
    src = next(tmp_path.glob("estimate-*.rrd"))
    out = _cli("identify", "--from", src, "--samples", "300", "--burn-in", "200", "--quiet", "--out", tmp_path)
    assert out.returncode == 0, out.stderr
    assert "| damping (N s/m) | 1 |" in out.stdout and "| posterior |" in out.stdout and "| mistuned |" in out.stdout
    rec = read_recording(next(tmp_path.glob("identify-*.rrd")))
    assert rec.series("/mcmc/damping")[1].shape == (300, 1)
    bad = _cli("identify", "--from", tmp_path / "nope.rrd", "--quiet", "--out", tmp_path)
    assert bad.returncode == 2 and "no such recording" in bad.stderr


@pytest.mark.parametrize("cmd", ["demo", "learn", "estimate", "replay", "view", "worlds", "localize", "identify"])
def test_every_subcommand_has_help(cmd):
    out = _cli(cmd, "--help")
    assert out.returncode == 0 and "--seed" in out.stdout and "--out" in out.stdout


def test_every_geom_type_becomes_an_archetype(tmp_path):
    import mujoco

    from sim.recording import log_world
    xml = """<mujoco><worldbody>
      <geom name="ground" type="plane" size="2 2 0.1"/>
      <geom name="crate" type="box" size="0.1 0.2 0.3" pos="1 0 0.3"/>
      <body name="arm" pos="0 0 1"><joint type="hinge" axis="0 1 0"/>
        <geom name="ball" type="sphere" size="0.1"/>
        <geom name="egg" type="ellipsoid" size="0.1 0.2 0.3" pos="0.5 0 0"/>
        <geom name="rod" type="capsule" size="0.05 0.3" pos="0 0 -0.4"/>
        <geom name="can" type="cylinder" size="0.1 0.2" pos="0 0.5 0"/>
      </body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    path = tmp_path / "geoms.rrd"
    with Recorder(path) as rec:
        moving = log_world(rec, model, mujoco.MjData(model))
    assert [model.body(b).name for b in moving] == ["arm"]
    kinds = {}
    for ch in RrdReader(str(path)).stream():
        names = ch.to_record_batch().schema.names
        kinds[ch.entity_path] = {n.split(":")[0] for n in names if ":" in n}
    assert "Mesh3D" in kinds["/world/static/ground"] and "Boxes3D" in kinds["/world/static/crate"]
    assert "Ellipsoids3D" in kinds["/world/bodies/arm/ball"] and "Ellipsoids3D" in kinds["/world/bodies/arm/egg"]
    assert "Capsules3D" in kinds["/world/bodies/arm/rod"] and "Cylinders3D" in kinds["/world/bodies/arm/can"]
    # the capsule starts half its length below its MuJoCo centre (rerun's capsules run along +z)
    cap = next(ch for ch in RrdReader(str(path)).stream() if ch.entity_path == "/world/bodies/arm/rod")
    start = cap.to_record_batch().column("Capsules3D:translations").to_pylist()[0][0]
    assert start == pytest.approx([0, 0, -0.7])


def test_cli_learn_from_a_toml_config(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text('env = "testbed/LostTraveller-v0"\nalgorithm = "expected-sarsa"\nepisodes = 80\ngamma = 0.8\n'
                   'policy = "softmax"\ntau = 5.0\ntau_end = 0.5\n[env_kwargs]\nreward_stay = -2.0\n')
    out = _cli("learn", "--config", cfg, "--quiet", "--out", tmp_path, "--gamma", "0.9")
    assert out.returncode == 0, out.stderr
    assert "| expected-sarsa | testbed/LostTraveller-v0 reward_stay=-2.0 | 80 |" in out.stdout
    rec = read_recording(next(tmp_path.glob("learn-*.rrd")))
    assert rec.metadata["config"]["gamma"] == 0.9 and rec.metadata["config"]["policy"] == "softmax"  # CLI wins
    assert "/episodes/tau" in rec.entities
    assert rec.env["env_kwargs"] == {"reward_stay": -2.0}
    bad = tmp_path / "bad.toml"
    bad.write_text("alhpa = 0.1\n")
    out = _cli("learn", "--config", bad, "--quiet", "--out", tmp_path)
    assert out.returncode == 2 and "unknown option 'alhpa'" in out.stderr
