"""Ctrl-C or SIGTERM in the middle of a run keeps what was finished: the recording, the table over
the finished part, a status that says how far it got, and a --verify of that part."""

import csv
import json
import signal
import sys
import time

import numpy as np
import procs
import pytest

import estimation.cart.compare as cart_compare
import estimation.cart.sysid as sysid
import estimation.maze.compare as maze_compare
from sim.recording import RecordingError, read_recording
from testbed import estimate, identify, localize
from testbed.interrupt import Interrupted
from testbed.summary import summarise
from testbed.verify import verify


def _stop_after(module, name, keyword, k, monkeypatch):
    """Wrap ``module.name`` so that its ``keyword`` callback raises KeyboardInterrupt after k calls."""
    real = getattr(module, name)

    def wrapped(*args, **kw):
        inner, calls = kw[keyword], [0]

        def cb(*a):
            inner(*a)
            calls[0] += 1
            if calls[0] == k:
                raise KeyboardInterrupt
        kw[keyword] = cb
        return real(*args, **kw)
    monkeypatch.setattr(module, name, wrapped)


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_localize_keeps_the_finished_walks(tmp_path, monkeypatch):
    cfg = localize.LocalizeConfig(layout="grid3x3", seeds=4, steps=6, particles="300", methods=["mcl", "hmm"],
                                  record_seeds=4)
    _stop_after(maze_compare, "compare", "on_walk", 2, monkeypatch)  # what localize runs
    with pytest.raises(Interrupted, match="after 2 of 4 seeds") as info:
        localize.run(cfg, out=tmp_path, stem="loc")
    assert "| mcl |" in info.value.report and "2 of 4 seeds" in info.value.report
    rec = read_recording(tmp_path / "loc.rrd")
    assert rec.status["status"] == "interrupted" and rec.status["seeds_done"] == 2
    assert "status: interrupted after 2 of 4 seeds" in summarise(rec)
    assert {e for e in rec.entities if e.endswith("/truth") and "view" not in e} == {"/localize/0/truth",
                                                                                   "/localize/1/truth"}
    rows = _rows(tmp_path / "loc.csv")
    assert [r["method"] for r in rows] == ["mcl", "hmm"] and {r["seeds"] for r in rows} == {"2"}
    assert json.loads((tmp_path / "loc.json").read_text())[0]["seeds"] == 2
    # the table is the one a run of those 2 seeds gives
    monkeypatch.undo()
    _, whole, _ = localize.run(localize.LocalizeConfig(**{**cfg.__dict__, "seeds": 2}), out=tmp_path, stem="two")
    assert [r["success"] for r in whole] == [float(r["success"]) for r in rows]
    v = verify(rec)
    assert v.status == "ok" and "interrupted" in v.message, str(v)


def test_localize_stopped_before_any_walk_cannot_be_verified(tmp_path, monkeypatch):
    cfg = localize.LocalizeConfig(layout="grid3x3", seeds=3, steps=5, particles="200", methods=["hmm"])

    def stop_now(*a, **kw):
        raise KeyboardInterrupt
    monkeypatch.setattr(maze_compare, "compare", stop_now)
    with pytest.raises(Interrupted, match="before the first of 3 walks"):
        localize.run(cfg, out=tmp_path, stem="none")
    assert not (tmp_path / "none.csv").exists()
    rec = read_recording(tmp_path / "none.rrd")
    v = verify(rec)
    assert v.status == "cannot" and "holds no rows" in v.message, str(v)


def test_identify_keeps_the_chain_so_far(tmp_path, monkeypatch):
    cfg = identify.IdentifyConfig(steps=40, samples=500, burn_in=50)
    _stop_after(sysid, "identify", "on_chunk", 3, monkeypatch)
    with pytest.raises(Interrupted, match="after 300 of 500 samples") as info:
        identify.run(cfg, out=tmp_path, stem="id")
    assert "first 300 of 500" in info.value.report
    rec = read_recording(tmp_path / "id.rrd")
    assert rec.status["samples_done"] == 300 and "interrupted after 300 of 500 samples" in summarise(rec)
    steps, chain = rec.series("mcmc/damping")
    assert np.array_equal(steps, np.arange(300))
    mean = rec.series("estimation/identify/damping")[1][-1][0]
    assert mean == pytest.approx(chain[:, 0].mean(), rel=1e-12)
    monkeypatch.undo()
    post, _, whole = identify.run(cfg, out=tmp_path, stem="whole")
    assert np.array_equal(post.damping[:300], chain[:, 0])  # the kept samples are the chain's first
    v = verify(rec)
    assert v.status == "ok" and "interrupted" in v.message, str(v)


def test_estimate_keeps_the_finished_runs(tmp_path, monkeypatch):
    cfg = estimate.EstimateConfig(scenarios=["gaussian", "outliers"], filters=["kf", "pf"], particles=[200],
                                  seeds=3, steps=30)
    _stop_after(cart_compare, "compare", "on_run", 4, monkeypatch)
    with pytest.raises(Interrupted, match="after 4 of 6 runs"):
        estimate.run(cfg, out=tmp_path, stem="est")
    rec = read_recording(tmp_path / "est.rrd")
    assert rec.status["runs_done"] == 4
    rows = _rows(tmp_path / "est.csv")
    assert [(r["scenario"], r["filter"], r["seeds"]) for r in rows] == \
        [("gaussian", "KF", "3"), ("gaussian", "PF", "3"), ("outliers", "KF", "1"), ("outliers", "PF", "1")]
    assert "/estimation/outliers/seed0/PF-200/position" in rec.entities
    assert "/estimation/outliers/seed1/truth" not in rec.entities
    monkeypatch.undo()
    v = verify(rec)
    assert v.status == "ok" and "interrupted" in v.message, str(v)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_localize_keeps_the_table(tmp_path, sig):
    proc = procs.start("localize", "--layout", "labyrinth", "--seeds", "40", "--steps", "30", "--particles", "2000",
                       "--methods", "mcl,hmm", "--record-seeds", "1", "--quiet", "--out", tmp_path, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline:  # until the first walk is recorded: it is finished then
            files = list(tmp_path.glob("localize-*.rrd"))
            try:
                if files and "/localize/0/truth" in read_recording(files[0]).entities:
                    break
            except RecordingError:  # not written yet
                pass
            time.sleep(0.3)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted: after" in err and "of 40 seeds" in err and ".csv" in err
    assert "| mcl |" in out  # the table over the finished walks, on stdout
    rrd = next(tmp_path.glob("localize-*.rrd"))
    rows = _rows(rrd.with_suffix(".csv"))
    k = read_recording(rrd).status["seeds_done"]
    assert 1 <= k < 40 and {r["seeds"] for r in rows} == {str(k)}


def test_a_signal_that_lands_in_a_finaliser_is_raised_again_outside_it():
    """Python drops an exception raised in ``__del__`` (rerun's stream flushes in one): the command's
    handler raises the signal again just after, so that Ctrl-C is not lost."""
    import gc

    from testbed.interrupt import RETRY_S, stop

    class Flushes:
        def __del__(self):
            stop(signal.SIGINT, sys._getframe())  # as if the signal came while this ran

    old = signal.signal(signal.SIGINT, stop)
    try:
        with pytest.raises(KeyboardInterrupt):
            Flushes()
            gc.collect()
            deadline = time.monotonic() + 20 * RETRY_S
            while time.monotonic() < deadline:
                time.sleep(0.005)
        with pytest.raises(KeyboardInterrupt):
            stop(signal.SIGINT, sys._getframe())  # anywhere else: at once
    finally:
        signal.signal(signal.SIGINT, old)
