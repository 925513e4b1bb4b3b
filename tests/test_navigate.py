"""testbed navigate, pomdp and localize --walk active: acting on the belief in the real Maze-v0,
end to end; the calibration of the reported cell probability."""

import json

import numpy as np
import pytest

from estimation.maze.compare import Track, Walk, reliability
from learning.pomdp import maze_pomdp
from learning.pomdp_file import read_pomdp
from sim.layouts import models_dir
from sim.recording import read_recording
from testbed import learn, localize, navigate
from testbed.config import ConfigError, from_dict
from testbed.verify import verify


class _Result:
    def __init__(self, code, out, err):
        self.returncode, self.stdout, self.stderr = code, out, err


@pytest.fixture
def cli(capsys):
    """The testbed command in this process (a child would spend seconds importing)."""
    from testbed.cli import main

    def run(*args):
        code = main([str(a) for a in args])
        out = capsys.readouterr()
        return _Result(code, out.out, out.err)
    return run


def test_the_oracle_takes_the_shortest_way_without_slip():
    cfg = navigate.NavigateConfig(layout="grid3x3", slip=0.0, seeds=4, max_steps=20, policies=["oracle", "qmdp"],
                                  range_outliers=0.0, range_sigma=0.0)
    world = navigate.World(cfg)
    policies, _ = navigate.make_policies(cfg, world)
    for seed in range(4):
        ep = navigate.run_episode(cfg, world, "oracle", None, seed)
        start = world.lay.free_cells[int(ep.cells[0])]
        goal = next(iter(world.lay.goals))
        # grid3x3 is a ring around its centre: the way is the Manhattan distance
        assert ep.success and ep.steps == abs(goal[0] - start[0]) + abs(goal[1] - start[1])
        q = navigate.run_episode(cfg, world, "qmdp", policies["qmdp"], seed)
        assert q.success and q.steps == ep.steps  # from the known start, exact readings: the same way
        assert ep.discounted_return == pytest.approx(sum(r * cfg.gamma**t for t, r in enumerate(ep.rewards)))


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("nav")
    cfg = navigate.NavigateConfig(layout="labyrinth", seeds=3, max_steps=60, global_localization=True,
                                  policies=["oracle", "mls", "qmdp", "voting", "dual"], record_seeds=1)
    return cfg, *navigate.run(cfg, out=out, stem="nav"), out


def test_a_run_gives_its_table_recording_and_verifies(small):
    cfg, result, rows, rrd, out = small
    assert [r["policy"] for r in rows] == cfg.policies
    for r in rows:
        eps = result.episodes[r["policy"]]
        assert r["success"] == np.mean([e.success for e in eps])
        steps = [e.steps for e in eps if e.success]
        assert r["steps_median"] == (np.median(steps) if steps else r["steps_median"])
        assert r["return"] == pytest.approx(np.mean([e.discounted_return for e in eps]))
    saved = json.loads(rrd.with_suffix(".json").read_text())
    assert [row["policy"] for row in saved] == cfg.policies
    rec = read_recording(rrd)
    from learning.record import read_navigation
    nav = read_navigation(rec)
    ep = result.episodes["dual"][0]
    run0 = nav["runs"][0]["dual"]
    assert np.array_equal(run0["pose"], ep.poses) and np.array_equal(run0["action"][:, 0], ep.actions)
    assert np.array_equal(run0["beliefs"], ep.beliefs)
    v = verify(rec)
    assert v.status == "ok", str(v)


def test_runs_are_deterministic(small):
    cfg, result, rows, _, out = small
    _, again, _ = navigate.run(cfg, out=out, stem="again")
    keys = navigate.DETERMINISTIC
    assert [[r[k] for k in keys] for r in rows] == [[r[k] for k in keys] for r in again]


def test_a_learned_agent_runs_on_the_most_likely_cell(tmp_path, cli):
    agent = learn.run(learn.LearnConfig(env_kwargs={"layout": "grid3x3", "slip": 0.2}, episodes=60, eval_episodes=2),
                      out=tmp_path, stem="agent")[0].saved
    cfg = navigate.NavigateConfig(layout="grid3x3", seeds=3, max_steps=30, policies=["oracle", f"learned:{agent}"],
                                  record_seeds=0)
    _, rows, _ = navigate.run(cfg, out=tmp_path, stem="nav")
    assert rows[1]["policy"] == f"learned:{agent}" and rows[1]["success"] > 0
    other = tmp_path / "other"
    res = cli("navigate", "--layout", "labyrinth", "--policies", f"learned:{agent}", "--seeds", "1", "--quiet",
               "--out", other)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "Q-table is 8 states x 5 actions, the environment has 50 x 5" in res.stderr
    assert not other.exists() or not any(other.iterdir())


@pytest.mark.parametrize("args, message", [
    (["--policies", "qmdp,magic"], "--policies 'magic': must be one of oracle, mls, qmdp, voting, dual, pbvi"),
    (["--policies", "learned:/no/such.npz"], "no agent file /no/such.npz"),
    (["--policies", "qmdp,qmdp"], "lists qmdp twice"),
    (["--belief", "ukf"], "must be one of hmm, mcl"),
    (["--layout", "random:15x15:1", "--policies", "pbvi"], "pbvi is for mazes of at most 400"),
    (["--layout", "labyrinth", "--policies", "pbvi", "--pbvi-beliefs", "49"],
     "--pbvi-beliefs = 49: must be > 49 on labyrinth with --pbvi-corners (a point mass for each of its 49 cells "
     "off the goal, and at least one reached belief), or give --no-pbvi-corners"),
])
def test_bad_navigate_input_is_one_line_and_writes_nothing(tmp_path, cli, args, message):
    out = tmp_path / "o"
    res = cli("navigate", *args, "--quiet", "--out", out)
    assert res.returncode == 2 and message in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert not out.exists() or not any(out.iterdir())


def test_the_maze_pomdp_exported_is_the_one_navigated(tmp_path, cli):
    path = tmp_path / "maze.pomdp"
    res = cli("navigate", "--layout", "labyrinth", "--export-pomdp", path, "--out", tmp_path / "o")
    assert res.returncode == 0 and "50 states, 5 actions, 16 observations" in res.stdout
    back, m = read_pomdp(path), maze_pomdp("labyrinth", slip=0.2, flip=0.1)
    assert np.array_equal(back.T, m.T) and np.array_equal(back.O, m.O) and back.R == pytest.approx(m.R)
    assert not (tmp_path / "o").exists()  # exporting runs nothing


def test_the_pomdp_command_on_tiger_and_on_a_bad_file(tmp_path, cli):
    tiger = models_dir() / "pomdp" / "tiger.pomdp"
    res = cli("pomdp", tiger, "--solver", "pbvi", "--beliefs", "40", "--simulate", "300", "--json", tmp_path / "t.json")
    assert res.returncode == 0, res.stderr
    out = json.loads((tmp_path / "t.json").read_text())
    assert out["value"] == pytest.approx(19.37, rel=0.01) and abs(out["simulated_mean"] - out["value"]) < 3 * out["simulated_ci95"]
    bad = tmp_path / "bad.pomdp"
    bad.write_text(tiger.read_text().replace("O: listen : tiger-left : tiger-right 0.15",
                                             "O: listen : tiger-left : tiger-right 0.25"))
    res = cli("pomdp", bad, "--json", tmp_path / "b.json")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert "O: listen : tiger-left: the probabilities over each observation sum to 1.1" in res.stderr
    assert "bad.pomdp:" in res.stderr and not (tmp_path / "b.json").exists()


def test_the_pomdp_commands_rounds_of_belief_points(tmp_path, cli):
    tiger = models_dir() / "pomdp" / "tiger.pomdp"
    # 2 random beliefs alone give the blind −20 (listening for ever); 2 more in each of two more rounds,
    # those the policy so far meets, reach SARSOP's 19.3714
    res = cli("pomdp", tiger, "--beliefs", "2", "--rounds", "3", "--simulate", "50", "--json", tmp_path / "t.json")
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "t.json").read_text())["value"] == pytest.approx(19.3714, rel=0.001)
    res = cli("pomdp", tiger, "--corners", "--beliefs", "2")
    assert res.returncode == 2 and res.stderr.strip().splitlines() == [
        "testbed pomdp: error: --beliefs = 2: must be > 2 with --corners (a point mass for each of the 2 "
        "non-terminal states, and at least one reached belief)"]
    res = cli("pomdp", tiger, "--corners", "--beliefs", "40", "--simulate", "50", "--json", tmp_path / "c.json")
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "c.json").read_text())["value"] == pytest.approx(19.3714, rel=0.001)
    res = cli("pomdp", tiger, "--rounds", "0")
    assert res.returncode == 2 and res.stderr.strip().splitlines() == ["testbed pomdp: error: --rounds = 0: must be >= 1"]


def test_the_active_walk_runs_beside_the_random_one(tmp_path):
    cfg = localize.LocalizeConfig(layout="labyrinth", seeds=2, steps=12, global_localization=True,
                                  particles="2000", methods=["mcl", "hmm"], walk=["random", "active"])
    results, rows, _ = localize.run(cfg, out=tmp_path, stem="a")
    assert [r["method"] for r in rows] == ["mcl-random", "hmm-random", "mcl-active", "hmm-active"]
    assert not np.array_equal(results["random"].walks[0].actions, results["active"].walks[0].actions)
    again, rows2, _ = localize.run(cfg, out=tmp_path, stem="b")
    assert np.array_equal(again["active"].walks[1].actions, results["active"].walks[1].actions)
    assert [r["success"] for r in rows2] == [r["success"] for r in rows]


def test_the_expected_calibration_error_by_hand():
    # 4 steps: reported 0.95 (right), 0.95 (wrong), 0.35 (right), 0.35 (right)
    w = Walk(np.zeros((4, 3)), np.zeros(3, dtype=int), np.zeros((4, 8)), np.array([0, 1, 2, 3]))
    tr = Track("mcl", np.zeros((4, 3)), 0.0, cells=np.array([0, 5, 2, 3]), confidence=np.array([0.95, 0.95, 0.35, 0.35]))
    table, ece = reliability([w], [tr])
    assert [(r["lo"], r["steps"], r["right"]) for r in table] == [(0.3, 2, 1.0), (0.9, 2, 0.5)]
    assert ece == pytest.approx(0.5 * abs(1.0 - 0.35) + 0.5 * abs(0.5 - 0.95))
    with pytest.raises(ConfigError, match="walk = 'spiral': must be one of random, active"):
        from_dict(localize.LocalizeConfig, {"walk": ["spiral"]})


@pytest.mark.parametrize("policies", [["qmdp"], ["oracle", "qmdp"]])
def test_a_navigate_cell_keeps_its_localisation_error_beside_its_status(policies):
    # a row's "error" is its failure message: the metric is loc_error, with one policy or several
    from testbed.config import to_dict
    from testbed.sweep.metrics import run_cell
    cfg = navigate.NavigateConfig(layout="grid3x3", seeds=2, max_steps=20, policies=policies, record_seeds=0)
    row = run_cell({"id": "c0", "replicate": 0, "seed": 0, "params": {}, "record_dir": None, "experiment": "navigate",
                    "config": to_dict(cfg), "probe_every": 0})
    assert row["status"] == "ok" and row["error"] == ""
    names = [f"{p}.loc_error" for p in policies] if len(policies) > 1 else ["loc_error"]
    assert all(isinstance(row[n], float) and 0.0 <= row[n] < 3.0 for n in names)
    assert [c for c, _ in navigate.SWEEP_COLUMNS] == ["success", "steps_median", "return", "loc_error"]
