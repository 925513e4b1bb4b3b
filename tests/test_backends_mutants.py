"""The sweep's backends, call by call: which backend ``execute`` hands the cells to and with what,
the bar it draws, what the Ray backend asks of Ray (its own cluster of ``workers`` CPUs, no
dashboard, no worker logs on the terminal, one row at a time, the cells killed on Ctrl-C, the
cluster stopped after, a cluster it did not start left alone), and the pool's hand-over on an
executor of threads whose workers come up when the test says.

Ray here is a stand-in module, checked against the real one's signatures; one real Ray run is in
tests/test_sweep.py (test_ray_gives_the_same_table_as_the_process_pool)."""

import concurrent.futures
import inspect
import multiprocessing
import os
import sys
import threading
import types
from concurrent.futures import Future, ThreadPoolExecutor
from multiprocessing import forkserver
from typing import ClassVar

import pytest
import tqdm as tqdm_module

from testbed import sweep
from testbed.sweep import backends

SPEC = """
experiment = "learn"
seeds = 1
seed = 11

[base]
env = "testbed/Maze-v0"
episodes = 5
eval_episodes = 2
env_kwargs = { layout = "grid3x3", slip = 0.2 }

[grid]
alpha = [0.1, 0.2, 0.3]
"""


def _row(job, **extra):
    return {"cell": job["id"], "status": "ok", **extra}


def _fake_jobs(n):
    return [{"id": f"c{i}", "experiment": "learn"} for i in range(n)]


def _in_thread(fn, timeout=10.0):
    """fn() in a daemon thread, failing if it has not returned within ``timeout`` (a loop that never
    ends fails the test instead of hanging it); its exception, if any, re-raised here."""
    box = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            box["error"] = exc
    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), f"still running after {timeout} s"
    if "error" in box:
        raise box["error"]
    return box.get("value")


# --- execute: which backend runs the cells, with what ---------------------------------------------

@pytest.fixture
def sweep_dir(tmp_path):
    (tmp_path / "spec.toml").write_text(SPEC)
    spec = sweep.load_spec(tmp_path / "spec.toml")
    out = tmp_path / "out"
    return spec, out, sweep.prepare(spec, out, max_cells=100)


@pytest.fixture
def backends_seen(monkeypatch):
    """execute's three ways, recorded: run_cell (serial), _execute_pool and _execute_ray, each
    passing every job's row to ``done`` as a real backend would."""
    seen = []

    def cell(job):
        seen.append(("serial", job["id"]))
        return _row(job)

    def pool(jobs, workers, done):
        seen.append(("process", [j["id"] for j in jobs], workers))
        for j in jobs:
            done(_row(j))

    def ray(jobs, workers, address, done):
        seen.append(("ray", [j["id"] for j in jobs], workers, address))
        for j in jobs:
            done(_row(j))
    monkeypatch.setattr(backends, "run_cell", cell)
    monkeypatch.setattr(backends, "_execute_pool", pool)
    monkeypatch.setattr(backends, "_execute_ray", ray)
    return seen


def test_the_process_backend_hands_every_cell_to_the_pool_with_its_workers(sweep_dir, backends_seen):
    spec, out, todo = sweep_dir
    backends.execute(spec, out, todo, backend="process", workers=2, ray_address=None, record="none", progress=False)
    # the pool, not the driver alone, and not Ray
    assert backends_seen == [("process", [c.id for c in todo], 2)]
    assert sorted(sweep.load_rows(out)) == sorted(c.id for c in todo)  # the rows it passed on, saved


@pytest.mark.parametrize("address", [None, "10.1.2.3:6379"])
def test_the_ray_backend_gets_the_workers_and_the_address(sweep_dir, backends_seen, address):
    spec, out, todo = sweep_dir
    backends.execute(spec, out, todo, backend="ray", workers=3, ray_address=address, record="none", progress=False)
    assert backends_seen == [("ray", [c.id for c in todo], 3, address)]
    assert sorted(sweep.load_rows(out)) == sorted(c.id for c in todo)


def test_the_serial_backend_runs_each_cell_in_order_here(sweep_dir, backends_seen):
    spec, out, todo = sweep_dir
    backends.execute(spec, out, todo, backend="serial", workers=4, ray_address=None, record="none", progress=False)
    assert backends_seen == [("serial", c.id) for c in todo]


@pytest.mark.parametrize("backend", ["process", "ray", "serial"])
def test_nothing_to_run_starts_no_pool_and_no_cluster(sweep_dir, backends_seen, backend):
    spec, out, _ = sweep_dir
    backends.execute(spec, out, [], backend=backend, workers=2, ray_address=None, record="none", progress=False)
    assert backends_seen == []


def test_ctrl_c_says_how_many_cells_are_kept_and_how_to_go_on(sweep_dir, backends_seen, monkeypatch):
    spec, out, todo = sweep_dir
    backends.execute(spec, out, todo[:1], backend="serial", workers=1, ray_address=None, record="none", progress=False)

    def pool(jobs, workers, done):  # one row, then Ctrl-C
        done(_row(jobs[0]))
        raise KeyboardInterrupt
    monkeypatch.setattr(backends, "_execute_pool", pool)
    with pytest.raises(backends.SweepInterrupted) as err:
        backends.execute(spec, out, todo[1:], backend="process", workers=2, ray_address=None, record="none",
                         progress=False)
    # the rows of this run and of the earlier one: all that the same command will not run again
    assert str(err.value) == (f"interrupted: 2 of the sweep's cells are kept in {out}; "
                              "run the same command again to run the rest")
    assert isinstance(err.value, KeyboardInterrupt) and err.value.__suppress_context__ and err.value.__cause__ is None
    assert len(sweep.load_rows(out)) == 2


class _Bar(tqdm_module.tqdm):
    made: ClassVar[list] = []

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        _Bar.made.append((self, kw))


@pytest.mark.parametrize("progress", [True, False])
def test_the_bars_rate_follows_the_recent_cells(sweep_dir, backends_seen, monkeypatch, progress):
    # tqdm's exponential moving average of the rate: 0.1, so the rate and the time left follow the
    # last ten cells or so (tqdm's default 0.3 jumps with each slow or fast cell; above 1 it is no average)
    spec, out, todo = sweep_dir
    _Bar.made = []
    monkeypatch.setattr(tqdm_module, "tqdm", _Bar)
    backends.execute(spec, out, todo, backend="serial", workers=1, ray_address=None, record="none", progress=progress)
    [(bar, kw)] = _Bar.made
    assert kw["smoothing"] == 0.1 and bar.total == len(todo) and kw["unit"] == "cell" and kw["disable"] is (not progress)
    if progress:
        assert bar.smoothing == 0.1 and bar.unit == "cell" and bar.n == len(todo)


def test_the_bar_counts_the_failed_cells(sweep_dir, backends_seen, monkeypatch):
    spec, out, todo = sweep_dir
    _Bar.made = []
    monkeypatch.setattr(tqdm_module, "tqdm", _Bar)
    status = iter(["ok", "failed", "ok"])
    monkeypatch.setattr(backends, "run_cell", lambda job: {"cell": job["id"], "status": next(status)})
    postfixes = []
    backends.execute(spec, out, todo, backend="serial", workers=1, ray_address=None, record="none", progress=True,
                     on_row=lambda row: postfixes.append(_Bar.made[0][0].postfix))
    assert postfixes == ["failed=0", "failed=1", "failed=1"]


# --- the Ray backend, against a stand-in Ray ------------------------------------------------------

class _Ref:
    def __init__(self, fn, job):
        self.fn, self.job = fn, job


class _FakeRay(types.ModuleType):
    """What _execute_ray uses of Ray, with Ray's signatures and defaults (checked against the real
    module below). Every call is logged in ``log``; the refs complete last submitted first."""

    def __init__(self, initialized=False, log=None):
        super().__init__("ray")
        self.initialized = initialized
        self.log = [] if log is None else log

    def is_initialized(self):
        return self.initialized

    def init(self, address=None, **kw):
        if self.initialized:
            raise RuntimeError("Maybe you called ray.init twice by accident?")
        self.initialized = True
        self.log.append(("init", {"address": address, **kw}))

    def shutdown(self):
        self.initialized = False
        self.log.append(("shutdown",))

    def remote(self, *args, **options):
        assert not args, "ray.remote used bare"
        cpus = options.pop("num_cpus", None)
        self.log.append(("remote", 1 if cpus is None else cpus, options))  # a task's default: 1 CPU

        def wrap(fn):
            return types.SimpleNamespace(remote=lambda job: (self.log.append(("submit", job["id"])), _Ref(fn, job))[1])
        return wrap

    def wait(self, refs, *, num_returns=1, timeout=None, fetch_local=True):
        if num_returns > len(refs):
            raise ValueError("num_returns cannot be greater than the number of ray_waitables provided to ray.wait.")
        self.log.append(("wait", len(refs), num_returns))
        return refs[len(refs) - num_returns:], refs[:len(refs) - num_returns]

    def get(self, ref, *, timeout=None):
        return ref.fn(ref.job)

    def cancel(self, ref, *, force=False, recursive=True):
        self.log.append(("cancel", ref.job["id"], force))


@pytest.fixture
def fake_ray(monkeypatch):
    ray = _FakeRay()
    monkeypatch.setitem(sys.modules, "ray", ray)
    monkeypatch.setattr(backends, "run_cell", lambda job: (ray.log.append(("ran", job["id"])), _row(job))[1])
    return ray


def test_the_stand_in_takes_what_ray_takes_with_its_defaults():
    ray = pytest.importorskip("ray")
    real = {f: inspect.signature(getattr(ray, f)).parameters for f in ("init", "wait", "cancel", "shutdown", "get")}
    assert real["init"]["address"].default is None
    for name in ("num_cpus", "include_dashboard", "log_to_driver"):  # None: all CPUs, a dashboard, logs shown
        assert real["init"][name].default is None and real["init"][name].kind is inspect.Parameter.KEYWORD_ONLY
    assert real["wait"]["num_returns"].default == 1 and real["cancel"]["force"].default is False
    assert list(real["shutdown"]) == ["wait_for_processes", "_exiting_interpreter"]  # nothing needed
    for f in ("wait", "cancel"):
        fake = inspect.signature(getattr(_FakeRay(), f)).parameters
        assert {k: (p.kind, p.default) for k, p in fake.items() if k in real[f]} == {
            k: (p.kind, p.default) for k, p in real[f].items() if k in fake}


def test_ray_starts_its_own_cluster_of_the_workers_cpus_and_stops_it_after(fake_ray):
    jobs = _fake_jobs(3)
    backends._execute_ray(jobs, 3, None, lambda row: fake_ray.log.append(("row", row["cell"])))
    # no dashboard, and the workers' output not copied to the terminal (where the bar is)
    assert fake_ray.log == [
        ("init", {"address": None, "num_cpus": 3, "include_dashboard": False, "log_to_driver": False}),
        ("remote", 1, {}),  # one CPU a cell: 3 cells at once on 3 CPUs
        ("submit", "c0"), ("submit", "c1"), ("submit", "c2"),
        # each row passed on the moment its cell is done, one at a time
        ("wait", 3, 1), ("ran", "c2"), ("row", "c2"),
        ("wait", 2, 1), ("ran", "c1"), ("row", "c1"),
        ("wait", 1, 1), ("ran", "c0"), ("row", "c0"),
        ("shutdown",)]
    assert not fake_ray.initialized


def test_ray_joins_a_cluster_at_its_address_without_asking_for_cpus(fake_ray):
    backends._execute_ray(_fake_jobs(2), 4, "10.1.2.3:6379", lambda row: None)
    # Ray refuses num_cpus when it connects to a cluster: the cluster has its own
    assert fake_ray.log[0] == ("init", {"address": "10.1.2.3:6379", "include_dashboard": False, "log_to_driver": False})
    assert fake_ray.log[-1] == ("shutdown",) and not fake_ray.initialized


def test_a_ray_already_running_in_this_process_is_used_and_left_running(fake_ray):
    fake_ray.initialized = True  # e.g. a notebook's own ray.init
    rows = []
    backends._execute_ray(_fake_jobs(3), 2, None, lambda row: rows.append(row["cell"]))
    assert rows == ["c2", "c1", "c0"]
    assert [e[0] for e in fake_ray.log if e[0] in ("init", "shutdown")] == [] and fake_ray.initialized


@pytest.mark.parametrize("error", [KeyboardInterrupt, RuntimeError])
def test_ctrl_c_or_an_error_kills_every_cell_still_on_ray_and_stops_it(fake_ray, error):
    def done(row):
        raise error("stop")  # Ctrl-C while the first row is saved, or a row that cannot be
    with pytest.raises(error):
        backends._execute_ray(_fake_jobs(4), 2, None, done)
    # force: the cell's worker is killed, even in the middle of a physics step that ignores a
    # KeyboardInterrupt; the cluster this sweep started is stopped
    cancels = [e for e in fake_ray.log if e[0] == "cancel"]
    assert cancels == [("cancel", "c0", True), ("cancel", "c1", True), ("cancel", "c2", True)]
    assert fake_ray.log[-1] == ("shutdown",) and not fake_ray.initialized


def test_an_odd_number_of_cells_each_comes_on_its_own(fake_ray):
    rows = []
    backends._execute_ray(_fake_jobs(5), 2, None, lambda row: rows.append(row["cell"]))
    assert rows == ["c4", "c3", "c2", "c1", "c0"]
    assert [e for e in fake_ray.log if e[0] == "wait"] == [("wait", n, 1) for n in (5, 4, 3, 2, 1)]


# --- the pool's hand-over, on threads ------------------------------------------------------------

class _Proc:
    def __init__(self, log):
        self.log = log

    def terminate(self):
        self.log.append("terminate")


class _ThreadPool(ThreadPoolExecutor):
    """ProcessPoolExecutor's place: the cells run on ``max_workers`` threads. Of the workers'
    first tasks (backends._ready), the first ``up`` answer at once and the others never (until
    the pool is shut down): a worker that is still starting."""
    up = 2
    made: ClassVar[list] = []

    def __init__(self, max_workers, mp_context=None, initializer=None, initargs=()):
        super().__init__(max_workers=max_workers, thread_name_prefix="pool")
        self.args = (max_workers, mp_context, initializer, initargs)
        self.log, self.pings, self.starting = [], [], []
        self.handed = threading.Event()  # the pool has been given its first cell
        self._processes = {i: _Proc(self.log) for i in range(max_workers)}
        _ThreadPool.made.append(self)

    def submit(self, fn, *args):
        if fn is backends._ready:
            t = threading.current_thread()
            self.pings.append((t.name, t.daemon))
            f = Future()
            if len(self.pings) > self.up:
                self.starting.append(f)
            else:
                f.set_result(os.getpid())  # up the moment it is asked
            return f
        self.handed.set()
        return super().submit(fn, *args)

    def shutdown(self, wait=True, *, cancel_futures=False):
        # whether it waits for the workers; cancel_futures is not logged: the workers are ended
        # first or have nothing queued, so nothing queued runs either way
        self.log.append(("shutdown", bool(wait)))
        for f in self.starting:
            f.cancel()
        super().shutdown(wait=True, cancel_futures=cancel_futures)


@pytest.fixture
def thread_pool(monkeypatch):
    _ThreadPool.made, _ThreadPool.up = [], 2
    monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", _ThreadPool)
    monkeypatch.setattr(backends, "pool_context", lambda experiment: f"context of {experiment}")
    return _ThreadPool


def _pool_cell(job):
    """In the driver: the first cell returns once the pool has a cell (or after 2 s)."""
    t = threading.current_thread()
    if not t.name.startswith("pool") and not job.get("later"):
        _ThreadPool.made[0].handed.wait(2.0)
    return _row(job, thread=t.name)


def test_the_pool_takes_cells_once_one_worker_is_up_though_the_other_still_starts(thread_pool, monkeypatch):
    thread_pool.up = 1
    monkeypatch.setattr(backends, "run_cell", _pool_cell)
    jobs = _fake_jobs(6)
    for j in jobs[1:]:
        j["later"] = True
    rows = []
    _in_thread(lambda: backends._execute_pool(jobs, 2, rows.append))
    [pool] = thread_pool.made
    assert pool.args == (2, "context of learn", backends._end_with_parent, (os.getpid(),))
    assert sorted(r["cell"] for r in rows) == [j["id"] for j in jobs]
    assert any(r["thread"].startswith("pool") for r in rows), rows  # not every cell left to the driver
    # the second worker never came up: the pool is stopped (its workers ended), not waited for
    assert pool.log == ["terminate", "terminate", ("shutdown", False)]


def test_the_workers_are_started_from_a_daemon_thread(thread_pool, monkeypatch):
    # an exit while the forkserver still imports (Ctrl-C, an error) does not wait for it. Called
    # from the main thread, as a sweep is: a thread started from a daemon thread is one already
    monkeypatch.setattr(backends, "run_cell", _pool_cell)
    backends._execute_pool(_fake_jobs(3), 2, lambda row: None)
    [pool] = thread_pool.made
    assert pool.pings == [("sweep-pool-start", True)] * 2


def test_a_pool_whose_workers_are_up_is_shut_down_once_its_cells_are_done(thread_pool, monkeypatch):
    monkeypatch.setattr(backends, "run_cell", _pool_cell)
    rows = []
    _in_thread(lambda: backends._execute_pool(_fake_jobs(5), 2, rows.append))
    [pool] = thread_pool.made
    assert sorted(r["cell"] for r in rows) == [f"c{i}" for i in range(5)]
    assert pool.log == [("shutdown", True)]


def test_a_sweep_smaller_than_the_pools_room_hands_over_without_an_error(thread_pool, monkeypatch):
    # 3 cells, room for 4 in flight on 2 workers: the hand-over gives the pool all 3 and stops; an
    # exception in its thread would print a traceback over the bar, though every row came
    errors = []
    monkeypatch.setattr(threading, "excepthook", lambda args: errors.append((args.thread.name, args.exc_type)))
    monkeypatch.setattr(backends, "run_cell", _pool_cell)
    rows = []
    _in_thread(lambda: backends._execute_pool(_fake_jobs(3), 2, rows.append))
    assert sorted(r["cell"] for r in rows) == ["c0", "c1", "c2"] and errors == []


def test_each_row_is_passed_on_when_its_cell_is_done_not_with_the_others(thread_pool, monkeypatch):
    # the pool's first cell takes until the driver has passed on a row of another worker's cell:
    # rows come one by one as cells end, not once every cell in flight has
    passed = threading.Event()
    first, lock, waited = [], threading.Lock(), {}

    def cell(job):
        t = threading.current_thread()
        if not t.name.startswith("pool"):
            _ThreadPool.made[0].handed.wait(2.0)
            return _row(job, thread=t.name)
        with lock:
            slow = not first
            first.append(job["id"])
        if slow:
            waited["in time"] = passed.wait(3.0)
        return _row(job, thread=t.name)

    def done(row):
        if row["thread"].startswith("pool") and row["cell"] != first[0]:
            passed.set()
    monkeypatch.setattr(backends, "run_cell", cell)
    _in_thread(lambda: backends._execute_pool(_fake_jobs(6), 2, done))
    assert waited == {"in time": True}


# --- a worker's watch and the warm forkserver -----------------------------------------------------

def test_a_worker_checks_its_driver_without_signalling_it(monkeypatch):
    sent = []
    monkeypatch.setattr(backends, "sys", types.SimpleNamespace(platform="test"))  # no prctl on this process
    monkeypatch.setattr(backends, "os", types.SimpleNamespace(kill=lambda pid, sig: sent.append((pid, sig)),
                                                              _exit=os._exit))
    monkeypatch.setattr(backends, "threading", types.SimpleNamespace(Thread=lambda **kw: types.SimpleNamespace(
        start=lambda: None)))
    backends._end_with_parent(12345)
    assert sent == [(12345, 0)]  # signal 0: is it there; 1 would hang up the driver


def test_warm_pool_starts_the_forkserver_and_only_a_forkserver(monkeypatch):
    started = []
    monkeypatch.setattr(forkserver, "ensure_running", lambda: started.append(True))
    monkeypatch.setattr(backends, "pool_context", lambda e: multiprocessing.get_context("forkserver"))
    backends.warm_pool("learn")
    assert started == [True]
    monkeypatch.setattr(backends, "pool_context", lambda e: multiprocessing.get_context("spawn"))
    backends.warm_pool("learn")
    assert started == [True]
