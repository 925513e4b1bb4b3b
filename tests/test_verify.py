"""testbed replay --verify: every kind of recording re-runs bit for bit; tampering fails, naming what."""

import json

import gymnasium as gym
import numpy as np
import pytest
from rrd_edit import edit_scalar, edit_text, rewrite

from sim.recording import Recorder, RecordRun, read_recording
from testbed import estimate, identify, learn, localize
from testbed.verify import verify


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    return tmp_path_factory.mktemp("verify")


@pytest.fixture(scope="module")
def maze_learn(out):
    cfg = learn.LearnConfig(env_kwargs={"layout": "grid3x3", "slip": 0.2}, episodes=25, eval_episodes=5)
    return learn.run(cfg, out=out, stem="maze")[0].recording


def _status(path, mode="full"):
    return verify(read_recording(path), mode)


def test_fresh_learn_recording_verifies(maze_learn):
    v = _status(maze_learn)
    assert v.status == "ok" and "bit for bit" in v.message and v.mode == "full"
    assert _status(maze_learn, "actions").status == "ok"


@pytest.mark.parametrize("entity,col", [("/sensors/observation", 2), ("/metrics/reward", 0), ("/actions", 0),
                                        ("/physics/qvel", 1), ("/episodes/return", 0)])
def test_a_changed_value_fails_naming_entity_and_step(maze_learn, tmp_path, entity, col):
    bad = tmp_path / "bad.rrd"
    timeline = "episode" if entity.startswith("/episodes") else "step"
    assert rewrite(maze_learn, bad, edit_scalar(entity, 11, col, 62136.0, timeline)) == 1
    v = _status(bad)
    assert v.status == "failed"
    first = v.differences[0]
    assert (first.entity, first.timeline, first.index, first.recorded) == (entity, timeline, 11, 62136.0)
    assert "62136" in str(v) and entity in str(v)


@pytest.mark.parametrize("key,value", [("gamma", 0.5), ("episodes", 24), ("seed", 3), ("alpha", 0.3)])
def test_an_edited_config_fails(maze_learn, tmp_path, key, value):
    bad = tmp_path / "cfg.rrd"

    def change(text):
        meta = json.loads(text)
        meta["config"][key] = value
        return json.dumps(meta)
    rewrite(maze_learn, bad, edit_text("/meta/json", change))
    assert read_recording(bad).metadata["config"][key] == value
    v = _status(bad)
    assert v.status == "failed", str(v)


def test_an_invalid_recorded_config_fails(maze_learn, tmp_path):
    bad = tmp_path / "inv.rrd"
    rewrite(maze_learn, bad, edit_text("/meta/json", lambda t: t.replace('"gamma": 0.95', '"gamma": 7')))
    v = _status(bad)
    assert v.status == "failed" and "gamma = 7" in v.message


def test_a_changed_q_table_fails(maze_learn, tmp_path):
    import rerun as rr
    q = read_recording(maze_learn).tensor("/learning/q")
    bad = tmp_path / "q.rrd"
    changed = q.copy()
    changed[3, 2] += 1e-12
    rewrite(maze_learn, bad, lambda e, s, b: None if e == "/learning/q" else b,
            after=lambda rec: rec.log("learning/q", rr.Tensor(changed, dim_names=["state", "action"]), static=True))
    assert np.array_equal(read_recording(bad).tensor("/learning/q"), changed)
    v = _status(bad)
    assert v.status == "failed" and v.differences[0].entity == "/learning/q"


@pytest.mark.parametrize("env,kwargs", [("FrozenLake-v1", {"map_name": "4x4"}), ("Taxi-v4", {}),
                                        ("testbed/LostTraveller-v0", {}), ("testbed/Cart-v0", {})])
def test_every_world_verifies(out, env, kwargs):
    cfg = learn.LearnConfig(env=env, env_kwargs=kwargs, episodes=20, eval_episodes=3, max_steps=60)
    rrd = learn.run(cfg, out=out, stem=env.replace("/", "_"))[0].recording
    assert _status(rrd).status == "ok", str(_status(rrd))
    assert _status(rrd, "actions").status == "ok"


def test_estimate_records_every_seed_and_verifies(out, tmp_path):
    cfg = estimate.EstimateConfig(scenarios=["gaussian", "range"], filters=["ukf", "pf"], particles=[200], seeds=3,
                                  steps=30)
    _, rrd, _ = estimate.run(cfg, out=out, stem="est")
    rec = read_recording(rrd)
    for sc in ("gaussian", "range"):
        for s in range(3):
            assert f"/estimation/{sc}/seed{s}/truth" in rec.entities
            assert f"/estimation/{sc}/seed{s}/PF-200/position" in rec.entities
    assert _status(rrd).status == "ok"
    bad = tmp_path / "sc.rrd"
    rewrite(rrd, bad, edit_text("/meta/json", lambda t: t.replace('"range"', '"outliers"')))
    v = _status(bad)
    assert v.status == "failed" and "outliers" in str(v)
    bad2 = tmp_path / "pf.rrd"
    rewrite(rrd, bad2, edit_scalar("/estimation/range/seed2/PF-200/position", 5, 1, 0.123))
    v = _status(bad2)
    assert v.status == "failed" and v.differences[0].entity == "/estimation/range/seed2/PF-200/position"


def test_record_seeds_limits_what_is_kept(out):
    cfg = estimate.EstimateConfig(scenarios=["gaussian"], filters=["kf"], seeds=4, steps=20, record_seeds=2)
    _, rrd, _ = estimate.run(cfg, out=out, stem="est2")
    rec = read_recording(rrd)
    assert [e for e in rec.entities if e.endswith("/truth")] == ["/estimation/gaussian/seed0/truth",
                                                                 "/estimation/gaussian/seed1/truth"]
    assert rec.status["recorded_seeds"] == [0, 1] and _status(rrd).status == "ok"


def test_localize_and_identify_verify(out):
    cfg = localize.LocalizeConfig(layout="grid3x3", steps=10, seeds=2, particles="300", global_localization=True,
                                  kidnap=6, recovery="both")
    _, _, rrd = localize.run(cfg, out=out, stem="loc")
    assert _status(rrd).status == "ok"
    _, _, rrd = identify.run(identify.IdentifyConfig(steps=40, samples=60, burn_in=20), out=out, stem="id")
    assert _status(rrd).status == "ok"


def test_identify_from_a_recording_verifies_while_the_source_is_there(out, tmp_path):
    cfg = estimate.EstimateConfig(scenarios=["gaussian"], filters=["kf"], seeds=1, steps=40)
    _, src, _ = estimate.run(cfg, out=tmp_path, stem="src")
    _, _, rrd = identify.run(identify.IdentifyConfig(source=str(src), samples=60, burn_in=20), out=out, stem="idf")
    assert _status(rrd).status == "ok"
    src.unlink()
    v = _status(rrd)
    assert v.status == "cannot" and "not there" in v.message


def test_a_plain_env_recording_cannot_be_rerun_but_replays(tmp_path):
    path = tmp_path / "plain.rrd"
    with Recorder(path) as rec:
        env = RecordRun(gym.make("testbed/Maze-v0", layout="grid3x3"), rec)
        env.reset(seed=0)
        for a in (2, 3, 3):
            env.step(a)
        env.close()
    assert _status(path).status == "cannot"
    assert _status(path, "actions").status == "ok"


def test_a_truncated_recording_verifies_the_part_that_is_there(maze_learn, tmp_path):
    data = maze_learn.read_bytes()
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    rec = read_recording(cut)
    assert rec.truncated
    v = verify(rec)
    assert v.status == "ok" and "truncated" in v.message
    bad = tmp_path / "bad.rrd"
    rewrite(maze_learn, bad, edit_scalar("/actions", 3, 0, 4.0))
    data = bad.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    v = verify(read_recording(cut))
    assert v.status == "failed" and v.differences[0].entity == "/actions"


def test_interrupted_learn_keeps_the_agent_and_verifies(tmp_path, monkeypatch):
    from learning import load_agent
    import testbed.learn as L
    real = L.train

    def stop_after(env, agent, episodes, **kw):  # Ctrl-C arriving in episode 8
        cb = kw["callback"]

        def callback(ep, stats):
            cb(ep, stats)
            if ep == 7:
                raise KeyboardInterrupt
        kw["callback"] = callback
        return real(env, agent, episodes, **kw)
    monkeypatch.setattr(L, "train", stop_after)
    cfg = learn.LearnConfig(env_kwargs={"layout": "grid3x3"}, episodes=30)
    with pytest.raises(learn.Interrupted, match="interrupted at episode 8"):
        learn.run(cfg, out=tmp_path, stem="int")
    monkeypatch.setattr(L, "train", real)
    rrd = next(tmp_path.glob("int-*.rrd"))
    rec = read_recording(rrd)
    assert rec.status["status"] == "interrupted" and rec.status["episodes"] == 8
    agent = load_agent(rrd.with_suffix(".npz"))
    assert agent.episodes == 8 and np.abs(agent.q).sum() > 0
    v = verify(rec)
    assert v.status == "ok" and "interrupted" in v.message


def test_training_curves_read_back_with_the_episode_index(out):
    from learning.record import read_learning
    cfg = learn.LearnConfig(env_kwargs={"layout": "grid3x3"}, episodes=12, eval_episodes=4)
    run = learn.run(cfg, out=out, stem="curves")[0]
    log = read_learning(read_recording(run.recording))
    assert np.array_equal(log.episodes, np.arange(12))
    assert np.array_equal(log.returns, run.result.returns) and np.array_equal(log.lengths, run.result.lengths)
    assert np.array_equal(log.eval_returns, run.evaluation.returns) and len(log.eval_success) == 4
    assert np.array_equal(log.q, run.agent.q)


@pytest.mark.parametrize("delta", [1e-9, 5e-16])
def test_the_smallest_change_fails(maze_learn, tmp_path, delta):
    rec = read_recording(maze_learn)
    steps, obs = rec.series("/sensors/observation")
    value = float(obs[20, 5]) * (1 + delta) if obs[20, 5] else delta
    assert value != obs[20, 5]
    bad = tmp_path / "tiny.rrd"
    rewrite(maze_learn, bad, edit_scalar("/sensors/observation", 20, 5, value))
    v = _status(bad)
    assert v.status == "failed" and v.differences[0].index == 20


def test_numbers_compare_by_their_bits():
    from sim.recording.diff import first_difference
    idx = np.arange(2)
    assert first_difference("/x", "step", idx, np.array([[np.nan], [1.0]]), np.array([[np.nan], [1.0]])) is None
    d = first_difference("/x", "step", idx, np.array([[0.0], [1.0]]), np.array([[-0.0], [1.0]]))
    assert d is not None and d.index == 0
