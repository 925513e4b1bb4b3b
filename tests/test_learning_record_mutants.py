"""learning/record.py written and read back by hand: the training curves (the agent's own episode
clock across a resumed run, the exploration parameter's name), the greedy evaluation, the Q-table,
the policy arrows on a 2 × 2 maze of 2 m cells, and a navigation walk and summary with
``read_navigation`` skipping what it does not know."""

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import rerun as rr
from gymnasium import spaces

from learning import EpsilonGreedy, Greedy, QLearning, Softmax, evaluate, train
from learning.record import (
    LearningLog,
    episode_logger,
    log_evaluation,
    log_navigation_summary,
    log_navigation_walk,
    log_policy_arrows,
    log_q_table,
    read_learning,
    read_navigation,
)
from sim.layouts import parse_layout
from sim.maze_model import belief_image
from sim.recording import Recorder, read_recording


class Script(gym.Env):
    """Four states, two actions; episode k replays ``episodes[k % len(episodes)]``."""

    observation_space = spaces.Discrete(4)
    action_space = spaces.Discrete(2)

    def __init__(self, episodes):
        self.episodes, self.k = episodes, 0

    def reset(self, *, seed=None, options=None):
        self.steps = iter(self.episodes[self.k % len(self.episodes)])
        self.k += 1
        return 0, {}

    def step(self, a):
        return next(self.steps)


# returns 1, 5 and 0.5 in 1, 2 and 1 steps
EPISODES = [[(1, 1.0, True, False, {})], [(1, 2.0, False, False, {}), (2, 3.0, True, False, {})],
            [(3, 0.5, False, True, {})]]


def record(path, write):
    with Recorder(path) as rec:
        write(rec)
    return read_recording(path)


def test_training_curves_on_the_agents_clock_across_a_resumed_run(tmp_path):
    agent = QLearning(4, 2, policy=EpsilonGreedy(0.25), seed=0)
    progress = []

    def write(rec):
        log = episode_logger(rec, agent)
        train(Script(EPISODES), agent, 2, callback=log)
        progress.append(dict(rec.progress))
        train(Script(EPISODES[2:]), agent, 1, callback=log)  # resumed: the clock goes on
        progress.append(dict(rec.progress))

    rec = record(tmp_path / "a.rrd", write)
    assert progress == [{"episodes": 2}, {"episodes": 3}]
    for name in ("return", "length", "epsilon"):  # each curve on the episode timeline, at its episode
        assert rec.timeline_of(f"/episodes/{name}") == "episode"
        assert rec.series(f"/episodes/{name}")[0].tolist() == [0, 1, 2], name
    log = read_learning(rec)
    assert log.episodes.tolist() == [0, 1, 2]
    assert log.returns.tolist() == [1.0, 5.0, 0.5]
    assert log.lengths.dtype == np.int64 and log.lengths.tolist() == [1, 2, 1]
    assert log.param_name == "epsilon" and log.param.tolist() == [0.25] * 3
    assert log.train_steps == 4 and isinstance(log.train_steps, int)
    # no evaluation, no table: empty, and None
    assert log.eval_returns.shape == log.eval_lengths.shape == log.eval_success.shape == (0,)
    assert log.eval_lengths.dtype == np.int64 and log.eval_success.dtype == np.bool_
    assert log.eval_steps == 0 and log.q is None
    assert rec.status == {"status": "complete", "episodes": 3}


def test_the_parameters_name_softmax_and_greedy(tmp_path):
    soft = QLearning(4, 2, policy=Softmax(0.5), seed=0)
    rec = record(tmp_path / "t.rrd", lambda r: train(Script(EPISODES), soft, 1, callback=episode_logger(r, soft)))
    log = read_learning(rec)
    assert "/episodes/tau" in rec.entities and log.param_name == "tau" and log.param.tolist() == [0.5]
    greedy = QLearning(4, 2, policy=Greedy(), seed=0)
    rec = record(tmp_path / "g.rrd", lambda r: train(Script(EPISODES), greedy, 2, callback=episode_logger(r, greedy)))
    log = read_learning(rec)
    assert log.param_name == "param" and np.isnan(log.param).all() and log.param.shape == (2,)


def test_evaluation_and_q_table_read_back(tmp_path):
    agent = QLearning(4, 2, policy=EpsilonGreedy(0.1), seed=0)
    agent.q[:] = np.arange(8.0).reshape(4, 2) / 4
    ev = evaluate(Script([[(1, 1.0, True, False, {})], [(1, 0.0, True, False, {})],
                          [(1, 1.0, False, False, {}), (1, 2.0, False, True, {})]]), agent, 3, seed=0)
    expected = []

    def write(rec):
        train(Script(EPISODES), agent, 1, callback=episode_logger(rec, agent))
        log_evaluation(rec, ev)
        expected.append(agent.q.copy())
        log_q_table(rec, agent)
        agent.q[:] = -1.0  # the table logged is the one at the call

    rec = record(tmp_path / "e.rrd", write)
    log = read_learning(rec)
    assert log.eval_returns.tolist() == [1.0, 0.0, 3.0]
    assert log.eval_lengths.dtype == np.int64 and log.eval_lengths.tolist() == [1, 1, 2]
    assert log.eval_success.dtype == np.bool_ and log.eval_success.tolist() == [True, False, False]
    assert log.eval_steps == 4 and isinstance(log.eval_steps, int)
    for name in ("return", "length", "success"):
        assert rec.timeline_of(f"/learning/eval/{name}") == "eval_episode"
        assert rec.series(f"/learning/eval/{name}")[0].tolist() == [0, 1, 2]
    assert rec.series("/learning/eval/success")[1][:, 0].tolist() == [1.0, 0.0, 0.0]
    assert log.q.dtype == np.float64 and np.array_equal(log.q, expected[0])
    assert rec.static("/learning/q")["Tensor:data"].to_pylist()[0][0]["names"] == ["state", "action"]


def test_a_table_of_another_dtype_is_recorded_as_float64(tmp_path):
    agent = SimpleNamespace(q=np.array([[0.1, 0.2]], dtype=np.float32))
    rec = record(tmp_path / "q.rrd", lambda r: log_q_table(r, agent))
    q = rec.tensor("/learning/q")
    assert q.dtype == np.float64 and q.tolist() == [[float(np.float32(0.1)), float(np.float32(0.2))]]
    assert read_learning(rec) is None  # a table alone is no learning run


def test_read_learning_takes_the_parameter_and_no_other_path(tmp_path):
    def write(rec):
        for ep in range(2):
            rec.scalars("episodes/return", float(ep), episode=ep)
            rec.scalars("episodes/length", 3.0, episode=ep)
            rec.scalars("episodes/epsilon", 0.5 - ep / 4, episode=ep)
        rec.scalars("other/episodes/beta", 9.0, episode=0)
        rec.scalars("episodes_old/gamma", 9.0, episode=0)

    log = read_learning(record(tmp_path / "p.rrd", write))
    assert isinstance(log, LearningLog)
    assert log.param_name == "epsilon" and log.param.tolist() == [0.5, 0.25]
    assert log.returns.tolist() == [0.0, 1.0] and log.lengths.tolist() == [3, 3]


# -- the policy's arrows ------------------------------------------------------------------------
# free cells (0, 0) S, (0, 1), (1, 0), (1, 1) G; 2 m cells: centres (1, 3), (3, 3), (1, 1), (3, 1)
LAYOUT = parse_layout("S.\n.G", cell_size=2.0)
BEST = [1, 2, 3, 4]  # north, east, south, west


def q_table(headings):
    """Each cell's heading-0 row prefers BEST; its other headings' rows prefer stay."""
    q = np.zeros((4 * headings, 5))
    q[:, 0] = 1.0
    for i, a in enumerate(BEST):
        q[i * headings] = 0.0
        q[i * headings, a] = 1.0
    return q


def arrows(rec):
    st = rec.static("/world/policy")
    return (np.array(st["Arrows3D:origins"].to_pylist()[0]), np.array(st["Arrows3D:vectors"].to_pylist()[0]),
            st["Arrows3D:colors"].to_pylist()[0], st["Arrows3D:radii"].to_pylist()[0])


def test_policy_arrows_by_hand(tmp_path):
    agent = SimpleNamespace(q=q_table(1))
    origins, vectors, colors, radii = arrows(record(tmp_path / "a.rrd", lambda r: log_policy_arrows(r, agent, LAYOUT)))
    # each starts 0.2 of a cell behind the centre and is 0.4 of a cell long, at z = 0.35
    assert origins == pytest.approx(np.array([[1, 2.6, 0.35], [2.6, 3, 0.35], [1, 1.4, 0.35], [3.4, 1, 0.35]]))
    assert vectors == pytest.approx(np.array([[0, 0.8, 0], [0.8, 0, 0], [0, -0.8, 0], [-0.8, 0, 0]]))
    assert colors == [(20 << 24) | (160 << 16) | (60 << 8) | 255]  # (20, 160, 60), opaque
    assert radii == pytest.approx([0.03])


def test_policy_arrows_read_heading_bin_zero_and_take_z(tmp_path):
    agent = SimpleNamespace(q=q_table(4))
    origins, vectors, _, _ = arrows(record(tmp_path / "h.rrd",
                                           lambda r: log_policy_arrows(r, agent, LAYOUT, headings=4, z=1.5)))
    assert origins == pytest.approx(np.array([[1, 2.6, 1.5], [2.6, 3, 1.5], [1, 1.4, 1.5], [3.4, 1, 1.5]]))
    assert vectors == pytest.approx(np.array([[0, 0.8, 0], [0.8, 0, 0], [0, -0.8, 0], [-0.8, 0, 0]]))


# -- navigation ---------------------------------------------------------------------------------
def walk(seed=3, policy="qmdp/x", steps=2):
    T = steps + 1
    return SimpleNamespace(
        seed=seed, policy=policy, steps=steps,
        poses=np.array([[1.0, 3.0, 0.0], [3.0, 3.0, 0.5], [3.0, 1.0, -1.0]])[:T],
        errors=np.array([0.0, 0.25, 2.0])[:T],
        actions=np.array([2, 3], dtype=np.int64)[:steps],
        values=np.array([[-np.inf, 1.0, 2.0, 0.5, np.inf], [0.0, -1.0, np.nan, 3.0, 1.0]])[:steps],
        beliefs=np.array([[0.7, 0.1, 0.1, 0.1], [0.1, 0.6, 0.2, 0.1], [0.0, 0.0, 0.2, 0.8]], dtype=np.float32)[:T],
        cells=np.array([0, 1, 3])[:T])


NAMES = ["stay", "north", "east", "south", "west"]


def test_a_navigation_walk_read_back(tmp_path):
    ep = walk()
    rec = record(tmp_path / "n.rrd", lambda r: log_navigation_walk(r, LAYOUT, ep, NAMES))
    base = "/navigate/3/qmdp_x"
    assert rec.text(f"{base}/actions") == "stay, north, east, south, west"
    for name in ("pose", "error", "action", "values", "belief"):
        assert rec.timeline_of(f"{base}/{name}") == "step"
    assert rec.series(f"{base}/pose")[0].tolist() == [0, 1, 2]
    assert rec.series(f"{base}/action")[0].tolist() == [0, 1]  # a move between two poses
    assert rec.series(f"{base}/values")[0].tolist() == [0, 1]
    idx, beliefs = rec.tensors(f"{base}/belief")
    assert idx.tolist() == [0, 1, 2] and all(b.dtype == np.float64 for b in beliefs)
    maps = rec.table(f"{base}/belief/map")
    assert maps.column("step").to_pylist() == [0, 1, 2]
    for t, buf in enumerate(maps.column("Image:buffer").to_pylist()):
        expected = belief_image(LAYOUT, ep.beliefs[t].astype(np.float64), int(ep.cells[t]))
        assert np.array_equal(np.array(buf[0], dtype=np.uint8), expected.ravel()), t
    nav = read_navigation(rec)
    assert nav["summary"] == {} and list(nav["runs"]) == [3] and list(nav["runs"][3]) == ["qmdp_x"]
    run = nav["runs"][3]["qmdp_x"]
    assert sorted(run) == ["action", "beliefs", "error", "pose", "values"]
    assert np.array_equal(run["pose"], ep.poses) and run["error"][:, 0].tolist() == [0.0, 0.25, 2.0]
    assert run["action"].dtype == np.float64 and run["action"][:, 0].tolist() == [2.0, 3.0]
    v = run["values"]  # what the policy would never take, ±inf, is NaN
    assert np.isnan(v[0, [0, 4]]).all() and v[0, 1:4].tolist() == [1.0, 2.0, 0.5]
    assert v[1, [0, 1, 3, 4]].tolist() == [0.0, -1.0, 3.0, 1.0] and np.isnan(v[1, 2])
    assert run["beliefs"].dtype == np.float64 and np.array_equal(run["beliefs"], ep.beliefs.astype(np.float64))


def test_a_walk_of_no_steps_has_no_moves(tmp_path):
    rec = record(tmp_path / "z.rrd", lambda r: log_navigation_walk(r, LAYOUT, walk(steps=0), NAMES))
    run = read_navigation(rec)["runs"][3]["qmdp_x"]
    assert sorted(run) == ["beliefs", "error", "pose"] and run["pose"].shape == (1, 3)


def test_the_summary_and_what_read_navigation_skips(tmp_path):
    def write(rec):
        log_navigation_summary(rec, [{"policy": "a/b", "success": 0.5, "steps": 4}], ["success", "steps", "x"])
        log_navigation_summary(rec, [{"policy": "a/b", "success": 1.0, "steps": 6},
                                     {"policy": "mls", "success": 0.0}], ["success", "steps", "x"])
        rec.scalars("navigate/summary/a/b", 1.0, step=0)  # paths the writer does not make
        rec.scalars("navigate/7/p/extra", 1.0, step=0)
        rec.scalars("navigate/x/p/pose", 1.0, step=0)
        rec.scalars("navigate/7/p", 1.0, step=0)
        rec.scalars("other/navigate/7/p/pose", 1.0, step=0)
        rec.static("navigate/notes", rr.TextDocument("notes"))

    nav = read_navigation(record(tmp_path / "s.rrd", write))
    assert nav["runs"] == {} and sorted(nav["summary"]) == ["a_b", "mls"]
    assert nav["summary"]["a_b"][:2].tolist() == [1.0, 6.0] and np.isnan(nav["summary"]["a_b"][2])  # the last row
    assert nav["summary"]["mls"][0] == 0.0 and np.isnan(nav["summary"]["mls"][1:]).all()


def test_runs_come_in_seed_order_and_nothing_is_none(tmp_path):
    def write(rec):
        for seed in (10, 2):  # "/navigate/10" sorts before "/navigate/2" as text
            log_navigation_walk(rec, LAYOUT, walk(seed=seed, policy="mls"), NAMES)
            log_navigation_walk(rec, LAYOUT, walk(seed=seed, policy="dual", steps=1), NAMES)

    nav = read_navigation(record(tmp_path / "r.rrd", write))
    assert list(nav["runs"]) == [2, 10] and sorted(nav["runs"][2]) == ["dual", "mls"]
    assert nav["runs"][10]["dual"]["pose"].shape == (2, 3)
    empty = record(tmp_path / "e.rrd", lambda r: r.scalars("metrics/reward", 1.0, step=0))
    assert read_navigation(empty) is None and read_learning(empty) is None


def test_policy_names_come_back_as_written_not_as_rerun_escapes_them(tmp_path):
    name = "learned:runs/agent 1.npz"  # rerun keeps learned\:runs_agent\ 1.npz

    def write(rec):
        log_navigation_walk(rec, LAYOUT, walk(seed=0, policy=name), NAMES)
        log_navigation_summary(rec, [{"policy": name, "success": 1.0}], ["success"])

    rec = record(tmp_path / "l.rrd", write)
    assert "/navigate/summary/learned\\:runs_agent\\ 1.npz" in rec.entities
    nav = read_navigation(rec)
    assert list(nav["summary"]) == ["learned:runs_agent 1.npz"] and nav["summary"]["learned:runs_agent 1.npz"] == [1.0]
    assert list(nav["runs"][0]) == ["learned:runs_agent 1.npz"]
    assert sorted(nav["runs"][0]["learned:runs_agent 1.npz"]) == ["action", "beliefs", "error", "pose", "values"]
