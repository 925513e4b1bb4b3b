"""The sweep's summary recording and its cells' metrics by hand (the mutation triage of
testbed/sweep/summary.py and testbed/sweep/metrics.py): each group's band and metrics written and
read back, best first past ten groups; metric labels; a failed cell's row."""

import math
import re
from types import SimpleNamespace

import numpy as np
import pytest

from sim.recording import read_recording
from testbed.sweep import metrics as sweep_metrics
from testbed.sweep.metrics import flat_metrics, run_cell
from testbed.sweep.summary import (
    group_label,
    log_summary,
    read_summary_curves,
    read_summary_metrics,
)


def test_group_labels():
    assert group_label({"alpha": 0.1, "policy": "softmax"}) == "alpha=0.1, policy=softmax"
    assert group_label({}) == "all"


def _group(i, curves, **metrics):
    return {"params": {"a": i}, "cells": len(curves), "failed": 0, "_curves": curves, **metrics}


def _groups():
    # 13 groups, so that g10 and up come after g2 only if the order is numeric. g0: three curves of
    # lengths 4, 3 and 3 (the band is over the shortest, 3 episodes); g1: one curve (no spread: ci 0);
    # g2: a failed cell's None curve beside one curve; g3–g11 one curve each; g12 none. A metric name
    # holds what rerun escapes in a path (":" and ".") and a "/" (a learned policy's file)
    gs = [_group(0, [[1.0, 2.0, 3.0, 99.0], [3.0, 2.0, 6.0], [5.0, 8.0, 0.0]], success=0.5, success_ci=0.25,
                 steps=12.0),
          _group(1, [[4.0, 5.0]], success=1.0, success_ci=0.0, steps=7.0),
          _group(2, [None, [1.0]], success=0.0, success_ci=0.1, steps=math.nan)]
    gs += [_group(i, [[float(i)]], success=i / 20, success_ci=0.0, steps=float(i)) for i in range(3, 12)]
    gs += [_group(12, [], **{"success": 0.0, "learned:runs/a.npz.success": 0.75, "learned:runs/a.npz.success_ci": 0.5})]
    return gs


@pytest.fixture
def summary(tmp_path):
    # function-scoped: each test writes its own, so that the tests reaching log_summary are the ones
    # that check what it wrote
    return read_recording(log_summary(tmp_path / "summary.rrd", SimpleNamespace(experiment="learn"), _groups(),
                                      {"spec": "s.toml"}))


def test_the_summary_opens_with_the_sweep_layout_of_its_groups(monkeypatch, tmp_path):
    import sim.recording
    import testbed.blueprints

    calls, made, given = [], [], []
    real_bp, real_rec = testbed.blueprints.blueprint, sim.recording.Recorder
    monkeypatch.setattr(testbed.blueprints, "blueprint", lambda kind, **kw: calls.append((kind, kw)) or
                        made.append(real_bp(kind, **kw)) or made[-1])
    monkeypatch.setattr(sim.recording, "Recorder", lambda path, **kw: given.append(kw["blueprint"]) or
                        real_rec(path, **kw))
    log_summary(tmp_path / "s.rrd", SimpleNamespace(experiment="learn"), _groups()[:5], {})
    assert calls == [("sweep", {"groups": 5})] and len(given) == 1 and given[0] is made[0]  # opens with that layout


def test_the_band_is_mean_and_95_percent_interval_over_the_shortest_curve(summary):
    curves = read_summary_curves(summary)
    assert list(curves) == [f"a={i}" for i in range(12)]  # g12, without curves, has no band
    # g0 over 3 episodes: means [3, 4, 3]; sample sds [2, 3.4641, 3] (e.g. episode 0: 1, 3, 5 → var 4);
    # ci = 1.96 sd / √3 = [2.2632, 3.92, 3.3948]
    ci = 1.96 * np.array([2.0, math.sqrt(12.0), 3.0]) / math.sqrt(3.0)
    mean = np.array([3.0, 4.0, 3.0])
    assert curves["a=0"] == pytest.approx(np.column_stack([mean - ci, mean, mean + ci]), abs=1e-12)
    assert curves["a=1"].tolist() == [[4.0, 4.0, 4.0], [5.0, 5.0, 5.0]]  # one curve: ci 0
    assert curves["a=2"].tolist() == [[1.0, 1.0, 1.0]]  # the failed cell's None curve left out


def test_metrics_read_back_with_their_ci_best_first_past_ten_groups(summary):
    got = read_summary_metrics(summary)
    assert list(got) == [f"a={i}" for i in range(13)]
    assert got["a=0"]["success"] == (0.5, 0.25)
    assert math.isnan(got["a=0"]["steps"][1])  # a metric without its _ci gets nan
    assert got["a=0"]["steps"][0] == 12.0
    assert set(got["a=1"]) == {"success", "steps"}  # neither params, cells, failed, curves nor the _ci columns
    assert got["a=11"]["success"] == (0.55, 0.0)
    assert math.isnan(got["a=2"]["steps"][0])
    assert got["a=12"] == {"success": (0.0, pytest.approx(math.nan, nan_ok=True)),
                           "learned:runs/a.npz.success": (0.75, 0.5)}  # the name as it was, unescaped
    assert summary.series("/sweep/g0/success")[0].tolist() == [0]  # at step 0
    assert summary.metadata["kind"] == "sweep" and summary.metadata["experiment"] == "learn"
    assert summary.metadata["spec"] == "s.toml"


def test_flat_metrics_label_each_rows_metrics():
    rows = [{"filter": "kf", "scenario": "", "rmse_m": 0.5}, {"filter": "pf", "scenario": "gaussian", "rmse_m": 0.25}]
    assert flat_metrics(rows, ["filter", "scenario"], {"rmse": "rmse_m"}) == {"kf.rmse": 0.5,
                                                                              "pf.gaussian.rmse": 0.25}
    assert flat_metrics(rows[:1], [], {"rmse": "rmse_m", "again": "rmse_m"}) == {"rmse": 0.5, "again": 0.5}
    assert flat_metrics([{"filter": None, "x": 1}], ["filter"], {"x": "x"}) == {"x": 1}
    with pytest.raises(ValueError, match="^" + re.escape("several rows need a label") + "$"):
        flat_metrics(rows, [], {"rmse": "rmse_m"})


def _job(tmp_path=None, **over):
    job = {"id": "c3", "replicate": 1, "seed": 42, "params": {"alpha": 0.5}, "experiment": "learn",
           "config": {"env": "FrozenLake-v1", "episodes": 2}, "probe_every": 0,
           "record_dir": None if tmp_path is None else str(tmp_path)}
    job.update(over)
    return job


def test_a_cell_that_raises_is_a_failed_row_with_its_first_line(monkeypatch, tmp_path):
    def boom(experiment, cfg, out, probe_every):
        assert out == tmp_path / "c3" and not out.exists()  # the earlier attempt's partial recording gone
        raise RuntimeError("first line\nsecond line")

    (tmp_path / "c3").mkdir()
    (tmp_path / "c3" / "old.rrd").write_text("partial")
    monkeypatch.setattr(sweep_metrics, "_experiment_metrics", boom)
    row = run_cell(_job(tmp_path))
    assert {k: row[k] for k in ("cell", "replicate", "seed", "alpha", "status", "error")} == {
        "cell": "c3", "replicate": 1, "seed": 42, "alpha": 0.5, "status": "failed",
        "error": "RuntimeError: first line"}
    assert row["_curve"] is None and 0.0 <= row["wall_time"] < 60.0  # seconds this cell took
    monkeypatch.setattr(sweep_metrics, "_experiment_metrics",
                        lambda *a: (_ for _ in ()).throw(ValueError()))
    assert run_cell(_job())["error"] == "ValueError: "


def test_a_cell_that_works_has_its_metrics_and_curve_and_leaves_no_scratch(monkeypatch):
    seen = {}

    def fine(experiment, cfg, out, probe_every):
        seen.update(experiment=experiment, episodes=cfg.episodes, out=out, probe_every=probe_every)
        (out / "x").write_text("scratch")
        return {"success": 1.0}, [1.0, 2.0]

    monkeypatch.setattr(sweep_metrics, "_experiment_metrics", fine)
    row = run_cell(_job(probe_every=5))
    assert (row["status"], row["error"], row["success"], row["_curve"]) == ("ok", "", 1.0, [1.0, 2.0])
    assert seen["experiment"] == "learn" and seen["episodes"] == 2 and seen["probe_every"] == 5
    assert not seen["out"].exists() and seen["out"].name.startswith("cell-")  # a temporary folder, removed

    def tidy(experiment, cfg, out, probe_every):
        out.rmdir()  # the experiment removed its folder itself: the cell must still not raise
        return {"success": 0.5}, None

    monkeypatch.setattr(sweep_metrics, "_experiment_metrics", tidy)
    assert run_cell(_job())["status"] == "ok"


def test_a_cell_keeps_its_recording_folder_and_lets_ctrl_c_through(monkeypatch, tmp_path):
    monkeypatch.setattr(sweep_metrics, "_experiment_metrics", lambda e, c, out, p: (out.mkdir(parents=True),
                                                                                    ({}, None))[1])
    run_cell(_job(tmp_path))
    assert (tmp_path / "c3").is_dir()  # --record all keeps it

    def interrupted(*a):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_metrics, "_experiment_metrics", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_cell(_job())


def test_a_bad_cell_config_is_a_failed_row_naming_the_cell():
    row = run_cell(_job(config={"episodes": -3}))
    assert (row["status"], row["error"]) == ("failed", "ConfigError: cell c3: episodes = -3: must be in [1, 10000000]")
