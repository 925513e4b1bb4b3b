"""The sweep's backends, function by function: what the pool's forkserver preloads, the hand-over
from the driver to the pool, a dead worker and Ctrl-C, the workers' end with their driver, and the
check of a Ray address."""

import ctypes
import importlib
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import types
from multiprocessing import forkserver
from pathlib import Path

import pytest

from testbed import sweep
from testbed.config import ConfigError
from testbed.experiments import EXPERIMENTS, module_of
from testbed.sweep import backends
from testbed.sweep.metrics import run_cell

LINUX = sys.platform.startswith("linux")

SPEC = """
experiment = "learn"
seeds = 4
seed = 11

[base]
env = "testbed/Maze-v0"
episodes = 30
eval_episodes = 2
env_kwargs = { layout = "grid3x3", slip = 0.2 }

[grid]
alpha = [0.1, 0.5]
"""


def _learn_jobs(tmp_path, text=SPEC):
    (tmp_path / "spec.toml").write_text(text)
    spec = sweep.load_spec(tmp_path / "spec.toml")
    return backends._jobs(spec, sweep.cells(spec), None)


def _in_worker() -> bool:
    return multiprocessing.parent_process() is not None


# The cells below stand in for run_cell in the pool's tests; a worker finds them by this module's
# name (pickled by reference), so they live at module level.

def _cell_noting_pid(job):
    """The real cell, which process ran it, and when."""
    t0 = time.monotonic()
    row = run_cell(job)
    return {**row, "pid": os.getpid(), "span": (t0, time.monotonic()), "pdeathsig": _pdeathsig(),
            "threads": sorted(t.name for t in threading.enumerate())}


def _cell_dying_in_a_worker(job):
    if _in_worker():
        os._exit(3)
    time.sleep(0.3)  # long enough for a worker to come up and take the next cells
    return {"cell": job["id"], "status": "ok", "pid": os.getpid()}


def _cell_held_in_a_worker(job):
    """In a worker: note its pid, then run for a minute. In the driver: return once a worker has
    started a cell."""
    folder = Path(job["folder"])
    if _in_worker():
        (folder / f"started-{os.getpid()}").write_text("")
        time.sleep(60)
    deadline = time.time() + 30
    while time.time() < deadline and not list(folder.glob("started-*")):
        time.sleep(0.02)
    return {"cell": job["id"], "status": "ok"}


def _gone(pid: int, within: float) -> bool:
    deadline = time.time() + within
    while time.time() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def _warm_forkserver():
    """The forkserver up with its imports done, so that a pool's first worker starts in a moment."""
    ctx = backends.pool_context("learn")
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(1, mp_context=ctx) as pool:
        pool.submit(os.getpid).result()


# --- what the forkserver preloads ---------------------------------------------------------------

def test_preload_is_the_common_modules_then_the_experiments_own_without_repeats():
    learn = importlib.import_module("testbed.learn")
    got = backends.preload("learn")
    assert got[:len(backends.PRELOAD)] == list(backends.PRELOAD)
    assert got[len(backends.PRELOAD)] == "testbed.learn"
    assert set(got) == set(backends.PRELOAD) | {"testbed.learn", *learn.RUNS_WITH}
    assert "sim.recording" in learn.RUNS_WITH and got.count("sim.recording") == 1  # in both lists, once here
    assert len(got) == len(set(got))
    # a learn sweep's server imports no estimator
    assert not any(m in got for m in ("testbed.estimate", "testbed.localize", "scipy"))


def test_preload_of_no_experiment_is_every_experiments():
    got = backends.preload(None)
    assert got[:len(backends.PRELOAD)] == list(backends.PRELOAD) and len(got) == len(set(got))
    for e in EXPERIMENTS:
        assert module_of(e) in got and set(importlib.import_module(module_of(e)).RUNS_WITH) <= set(got), e


def test_every_preloaded_module_exists():
    # the forkserver skips a module it cannot import without a word: a misspelt name would only
    # make every worker slower
    for name in backends.preload(None):
        assert importlib.util.find_spec(name) is not None, name


@pytest.mark.skipif(not LINUX, reason="forkserver is the start method where the platform has it")
def test_the_pool_forks_from_a_forkserver_with_the_experiments_preload():
    try:
        ctx = backends.pool_context("learn")
        assert ctx.get_start_method() == "forkserver"
        assert forkserver._forkserver._preload_modules == backends.preload("learn")
        assert backends.pool_context()._name == "forkserver"
        assert forkserver._forkserver._preload_modules == backends.preload(None)
    finally:
        backends.pool_context("learn")


def test_the_pool_is_spawned_where_there_is_no_forkserver(monkeypatch):
    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    assert backends.pool_context("learn").get_start_method() == "spawn"


@pytest.mark.skipif(not LINUX, reason="forkserver")
def test_warm_pool_starts_the_forkserver_at_once():
    forkserver._forkserver._stop()  # none running: no pool is open between tests
    assert forkserver._forkserver._forkserver_pid is None
    backends.warm_pool("learn")
    pid = forkserver._forkserver._forkserver_pid
    assert pid is not None and os.waitpid(pid, os.WNOHANG) == (0, 0)
    assert forkserver._forkserver._preload_modules == backends.preload("learn")  # not every experiment's


# --- the pool: the hand-over, a dead worker, Ctrl-C ----------------------------------------------

@pytest.mark.skipif(not LINUX, reason="timings of a forkserver")
def test_the_driver_runs_cells_until_a_worker_is_up_and_every_row_comes_once(tmp_path, monkeypatch):
    jobs = _learn_jobs(tmp_path)
    _warm_forkserver()
    monkeypatch.setattr(backends, "run_cell", _cell_noting_pid)
    rows, threads = [], []
    # the done callback runs in the driver's main thread, the one that runs cells itself
    backends._execute_pool(jobs, 2, lambda row: (rows.append(row), threads.append(threading.current_thread())))
    assert all(t is threading.main_thread() for t in threads)
    by = {}
    for r in rows:
        by.setdefault(r["pid"], []).append(r["cell"])
    me = os.getpid()
    # the first cells in the driver, the rest in the workers (a learn cell takes about 0.2 s)
    assert me in by and len(by) >= 2, by
    assert len(by[me]) < len(jobs)
    # and none in the driver once the pool has its first: each driver cell started before any worker's
    assert max(r["span"][0] for r in rows if r["pid"] == me) < min(r["span"][0] for r in rows if r["pid"] != me)
    # the two workers at once: each has its next cell waiting, so neither idles while the other runs
    spans = {pid: [r["span"] for r in rows if r["pid"] == pid] for pid in by if pid != me}
    # each worker was set to end with the driver before its first cell (_end_with_parent)
    assert all(r["pdeathsig"] == signal.SIGKILL and "sweep-parent-watch" in r["threads"] for r in rows if r["pid"] != me)
    assert len(spans) == 2 and any(a0 < b1 and b0 < a1 for a0, a1 in spans[min(spans)] for b0, b1 in spans[max(spans)])
    # every cell once, its row that of the cell run alone (whichever process ran it)
    assert sorted(r["cell"] for r in rows) == sorted(j["id"] for j in jobs)
    alone = {j["id"]: run_cell(j) for j in jobs}

    def same(r):
        return {k: v for k, v in r.items() if k not in ("wall_time", "pid", "span", "pdeathsig", "threads")}
    assert all(same(r) == same(alone[r["cell"]]) for r in rows)


@pytest.mark.skipif(not LINUX, reason="timings of a forkserver")
def test_a_sweep_of_one_cell_on_the_pool_gives_its_row(tmp_path, monkeypatch):
    jobs = _learn_jobs(tmp_path, SPEC.replace("seeds = 4", "seeds = 1").replace("alpha = [0.1, 0.5]", "alpha = [0.1]"))
    run_cell(jobs[0])  # the driver's imports done, as in a sweep
    # a cold forkserver: the driver has run the one cell before a worker is up, and stops the pool
    forkserver._forkserver._stop()
    rows = []
    backends._execute_pool(jobs, 2, rows.append)
    assert [r["cell"] for r in rows] == [jobs[0]["id"]] and rows[0]["status"] == "ok"


@pytest.mark.skipif(not LINUX, reason="timings of a forkserver")
def test_one_worker_is_one_process(tmp_path, monkeypatch):
    jobs = _learn_jobs(tmp_path, SPEC.replace("seeds = 4", "seeds = 3").replace("episodes = 30", "episodes = 10"))
    _warm_forkserver()
    monkeypatch.setattr(backends, "run_cell", _cell_noting_pid)
    rows = []
    backends._execute_pool(jobs, 1, rows.append)
    assert len({r["pid"] for r in rows} - {os.getpid()}) <= 1 and len(rows) == len(jobs)


@pytest.mark.skipif(not LINUX, reason="timings of a forkserver")
def test_a_dead_worker_ends_the_sweep_with_how_to_go_on(monkeypatch):
    _warm_forkserver()
    monkeypatch.setattr(backends, "run_cell", _cell_dying_in_a_worker)
    jobs = [{"id": f"c{i}", "experiment": "learn"} for i in range(8)]
    rows = []
    with pytest.raises(RuntimeError) as err:
        backends._execute_pool(jobs, 2, rows.append)
    msg = str(err.value)
    assert msg.startswith("a sweep worker died (") and msg.endswith(
        "); the rows so far are kept, run the same command again to go on"), msg
    assert err.value.__suppress_context__ and err.value.__cause__ is None
    assert rows and all(r["pid"] == os.getpid() for r in rows)  # the driver's, passed on before the end


@pytest.mark.skipif(not LINUX, reason="timings of a forkserver")
def test_ctrl_c_stops_the_workers_running_cells_at_once(tmp_path, monkeypatch):
    _warm_forkserver()
    monkeypatch.setattr(backends, "run_cell", _cell_held_in_a_worker)
    jobs = [{"id": f"c{i}", "experiment": "learn", "folder": str(tmp_path)} for i in range(6)]

    def done(row):
        raise KeyboardInterrupt  # Ctrl-C while the driver saves its first row

    try:
        t0 = time.time()
        with pytest.raises(KeyboardInterrupt):
            backends._execute_pool(jobs, 2, done)
        assert time.time() - t0 < 20
        pids = [int(p.name.split("-")[1]) for p in tmp_path.glob("started-*")]
        assert pids
        # each worker ended, though its cell had a minute to go
        assert all(_gone(pid, within=5.0) for pid in pids), pids
    finally:
        for p in tmp_path.glob("started-*"):
            try:
                os.kill(int(p.name.split("-")[1]), signal.SIGKILL)
            except ProcessLookupError:
                pass


# --- a worker ends with its driver ---------------------------------------------------------------

class _Exit(Exception):
    pass


class _Thread:
    """Stands in for threading.Thread: keeps what it was given, starts nothing."""
    made: list = []

    def __init__(self, **kw):
        self.kw, self.started = kw, False
        _Thread.made.append(self)

    def start(self):
        self.started = True


@pytest.fixture
def worker_side(monkeypatch):
    """_end_with_parent's os._exit, time.sleep and thread, watched; os.kill is the real one."""
    calls = types.SimpleNamespace(exits=[], sleeps=[], on_sleep=None)

    def _exit(code):
        calls.exits.append(code)
        raise _Exit(code)

    def sleep(s):
        calls.sleeps.append(s)
        if len(calls.sleeps) > 5:
            raise AssertionError("the watch went on after its driver died")
        if calls.on_sleep:
            calls.on_sleep(len(calls.sleeps))

    monkeypatch.setattr(backends, "os", types.SimpleNamespace(kill=os.kill, _exit=_exit))
    monkeypatch.setattr(backends, "time", types.SimpleNamespace(sleep=sleep))
    monkeypatch.setattr(backends, "threading", types.SimpleNamespace(Thread=_Thread))
    _Thread.made = []
    return calls


def _pdeathsig() -> int:
    sig = ctypes.c_int()
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(2, ctypes.byref(sig))  # 2 = PR_GET_PDEATHSIG
    return sig.value


def test_a_worker_watches_its_driver_and_ends_when_it_does(worker_side):
    driver = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        backends._end_with_parent(driver.pid)
        assert driver.poll() is None  # the check sends no signal to the driver
        assert worker_side.exits == [] and len(_Thread.made) == 1
        t = _Thread.made[0]
        # a daemon thread, named in a dump of the worker: it must not keep a finished worker alive
        assert t.started and t.kw["daemon"] is True and t.kw["name"] == "sweep-parent-watch"

        def kill_the_driver(n):
            if n == 2:
                driver.kill()
                driver.wait()  # reaped: its pid is free
        worker_side.on_sleep = kill_the_driver
        with pytest.raises(_Exit):
            t.kw["target"]()
        # once a second; the driver alive after the first second, gone after the second
        assert worker_side.sleeps == [1.0, 1.0] and worker_side.exits == [1]
    finally:
        driver.kill()
        driver.wait()


def test_a_worker_whose_driver_is_already_gone_ends_at_once(worker_side):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    with pytest.raises(_Exit):
        backends._end_with_parent(gone.pid)
    assert worker_side.exits == [1] and _Thread.made == []


def test_a_driver_pid_taken_by_another_users_process_is_a_dead_driver(worker_side, monkeypatch):
    def kill(pid, sig):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(backends.os, "kill", kill)
    with pytest.raises(_Exit):
        backends._end_with_parent(12345)
    assert worker_side.exits == [1]


@pytest.mark.skipif(not LINUX, reason="PR_SET_PDEATHSIG is Linux's")
def test_a_worker_asks_the_kernel_for_sigkill_when_its_parent_dies(worker_side):
    before = _pdeathsig()
    try:
        ctypes.CDLL("libc.so.6").prctl(1, 0)
        backends._end_with_parent(os.getpid())
        assert _pdeathsig() == signal.SIGKILL
    finally:
        ctypes.CDLL("libc.so.6").prctl(1, before)  # this test process's own setting back


def test_a_worker_without_prctl_still_watches_its_driver(worker_side, monkeypatch):
    def no_libc(*a, **kw):
        raise OSError("libc.so.6: cannot open shared object file")
    monkeypatch.setattr(ctypes, "CDLL", no_libc)
    backends._end_with_parent(os.getpid())
    assert worker_side.exits == [] and len(_Thread.made) == 1 and _Thread.made[0].started


# --- a Ray address ----------------------------------------------------------------------------

@pytest.mark.parametrize("address", ["localhost", "127.0.0.1:port", "12345", "ray://host:"])
def test_a_ray_address_that_is_not_host_port_is_refused(address):
    with pytest.raises(ConfigError) as err:
        backends._check_reachable(address)
    assert str(err.value) == f"--ray-address {address!r}: must be auto or HOST:PORT"


def test_a_closed_port_is_no_ray_cluster():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    with pytest.raises(ConfigError) as err:
        backends._check_reachable(f"127.0.0.1:{port}")
    assert str(err.value) == f"--ray-address 127.0.0.1:{port}: no Ray cluster answers there ([Errno 111] Connection refused)"


@pytest.mark.parametrize("prefix", ["", "ray://"])
def test_a_listening_address_is_reachable_with_or_without_ray_scheme(prefix):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(4)
        backends._check_reachable(f"{prefix}127.0.0.1:{s.getsockname()[1]}")  # no error


def test_an_address_that_never_answers_is_refused_after_the_timeout():
    # a listener whose backlog is full drops new connections: the connect waits, as for a
    # firewalled host
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(0)
        port = s.getsockname()[1]
        fill = []
        for _ in range(3):
            c = socket.socket()
            c.setblocking(False)
            c.connect_ex(("127.0.0.1", port))
            fill.append(c)
        time.sleep(0.05)
        got = []
        t = threading.Thread(target=lambda: got.append(pytest.raises(ConfigError, backends._check_reachable,
                                                                      f"127.0.0.1:{port}", timeout=0.3)), daemon=True)
        t0 = time.time()
        t.start()
        t.join(5.0)
        assert not t.is_alive(), "the check waited past its timeout"
        assert 0.25 < time.time() - t0 < 3.0
        assert str(got[0].value) == f"--ray-address 127.0.0.1:{port}: no Ray cluster answers there (timed out)"
        for c in fill:
            c.close()


def test_the_ray_check_waits_five_seconds_by_default(monkeypatch):
    seen = []

    def create_connection(address, timeout=None):
        seen.append((address, timeout))
        raise TimeoutError("timed out")
    monkeypatch.setattr(socket, "create_connection", create_connection)
    with pytest.raises(ConfigError, match=r"^--ray-address 10.1.2.3:6379: no Ray cluster answers there \(timed out\)$"):
        backends._check_reachable("10.1.2.3:6379")
    assert seen == [(("10.1.2.3", 6379), 5.0)]


# --- execute: rows saved as they come, the bar, the recordings ------------------------------------

TINY = SPEC.replace("seeds = 4", "seeds = 1").replace("episodes = 30", "episodes = 5")


def test_execute_saves_each_row_and_draws_its_bar_with_the_failures(tmp_path, monkeypatch, capsys):
    real = sweep.metrics._experiment_metrics

    def flaky(experiment, cfg, out, probe_every):
        if cfg.alpha >= 0.5:
            raise RuntimeError("no")
        return real(experiment, cfg, out, probe_every)
    monkeypatch.setattr(sweep.metrics, "_experiment_metrics", flaky)
    monkeypatch.chdir(tmp_path)
    text = TINY.replace("alpha = [0.1, 0.5]", "alpha = [0.1, 0.5, 0.6]")
    (tmp_path / "spec.toml").write_text(text)
    spec = sweep.load_spec(tmp_path / "spec.toml")
    out = tmp_path / "out"
    todo = sweep.prepare(spec, out, max_cells=100)
    seen = []
    capsys.readouterr()
    backends.execute(spec, out, todo, backend="serial", workers=1, ray_address=None, record="none", progress=True,
                     on_row=lambda row: seen.append((row["cell"], sorted(sweep.load_rows(out)))))
    err = capsys.readouterr().err
    # each row saved before the next cell: on_row sees it in the folder already
    assert [c for c, _ in seen] == [c.id for c in todo]
    assert all(c in saved and len(saved) == i + 1 for i, (c, saved) in enumerate(seen))
    assert "3/3" in err and "failed=2" in err and "cell" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "spec.toml"]  # no recording anywhere
    assert not (out / "cells-rrd").exists()
    again = tmp_path / "again"
    backends.execute(spec, again, sweep.prepare(spec, again, max_cells=100), backend="serial", workers=1, ray_address=None,
                     record="none", progress=False)
    assert capsys.readouterr().err == ""  # no bar when asked for none


def test_execute_records_every_cell_and_resumes_into_the_same_folder(tmp_path):
    (tmp_path / "spec.toml").write_text(TINY)
    spec = sweep.load_spec(tmp_path / "spec.toml")
    out = tmp_path / "out"
    todo = sweep.prepare(spec, out, max_cells=100)
    backends.execute(spec, out, todo[:1], backend="serial", workers=1, ray_address=None, record="all", progress=False)
    backends.execute(spec, out, todo[1:], backend="serial", workers=1, ray_address=None, record="all", progress=False)
    assert sorted(p.parent.name for p in (out / "cells-rrd").glob("*/cell.rrd")) == sorted(c.id for c in todo)
    assert sorted(sweep.load_rows(out)) == sorted(c.id for c in todo)
