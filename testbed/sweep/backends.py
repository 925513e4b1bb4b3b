"""The backends: the cells run serially, on a pool of processes, or on a Ray cluster.

:func:`execute` runs the cells on one of them and saves each row as it comes; a cell's row is
the same bit for bit on every backend, with any number of workers, in any order. The process
pool forks its workers from a forkserver that has imported :data:`PRELOAD`, and the driver
runs cells itself until the first worker is up; each worker ends with the driver, even when
the driver is killed. Ctrl-C ends the workers and raises :class:`SweepInterrupted`, the rows
so far kept.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time
from pathlib import Path

from ..config import ConfigError
from .grid import Cell, cell_config
from .metrics import run_cell
from .spec import Spec
from .store import load_rows, save_row

BACKENDS = ("process", "serial", "ray")


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep, after the rows so far were kept; the message says how to resume."""


def _jobs(spec: Spec, todo: list[Cell], record_dir: Path | None) -> list[dict]:
    return [{"id": c.id, "replicate": c.replicate, "seed": c.seed, "params": c.params, "experiment": spec.experiment,
             "config": cell_config(spec, c), "probe_every": spec.probe_every,
             "record_dir": str(record_dir) if record_dir else None} for c in todo]


def execute(spec: Spec, out: Path, todo: list[Cell], *, backend: str, workers: int, ray_address: str | None,
            record: str, progress: bool, on_row=None) -> None:
    """Run ``todo``; each row is saved as it comes. Ctrl-C ends the workers and raises SweepInterrupted."""
    from tqdm import tqdm

    record_dir = out / "cells-rrd" if record == "all" else None
    if record_dir:
        record_dir.mkdir(exist_ok=True)
    jobs = _jobs(spec, todo, record_dir)
    # tqdm's default lock is a multiprocessing semaphore, which spawned workers' resource tracker then
    # reports as leaked at exit; the bar lives in this process only, so a thread lock does
    tqdm.set_lock(threading.RLock())
    bar = tqdm(total=len(jobs), unit="cell", disable=not progress, smoothing=0.1)
    failed = 0

    def done(row):
        nonlocal failed
        save_row(out, row)
        failed += row["status"] != "ok"
        bar.update(1)
        bar.set_postfix(failed=failed)
        if on_row:
            on_row(row)

    try:
        if backend == "serial" or not jobs:
            for job in jobs:
                done(run_cell(job))
        elif backend == "process":
            _execute_pool(jobs, workers, done)
        else:
            _execute_ray(jobs, workers, ray_address, done)
    except KeyboardInterrupt:
        bar.close()
        raise SweepInterrupted(f"interrupted: {len(load_rows(out))} of the sweep's cells are kept in {out}; run the "
                               "same command again to run the rest") from None
    bar.close()


#: what every cell imports, whatever its experiment: a pool worker forked from the warm server
#: starts with them loaded, and with its experiment's module (:func:`preload`)
PRELOAD = ("numpy", "mujoco", "gymnasium", "rerun", "sim", "sim.recording", "testbed.experiments",
           "testbed.sweep.metrics", "testbed.sweep.backends")


def preload(experiment: str | None) -> list[str]:
    """:data:`PRELOAD`, the experiment's own module and what its run imports (its ``RUNS_WITH``):
    a learn sweep's server imports no estimator (nor scipy), which took it 2 s before its first
    worker; None: every experiment's."""
    import importlib

    from ..experiments import EXPERIMENTS, module_of
    out = list(PRELOAD)
    for e in [experiment] if experiment else EXPERIMENTS:
        out += [module_of(e), *importlib.import_module(module_of(e)).RUNS_WITH]
    return list(dict.fromkeys(out))


def pool_context(experiment: str | None = None):
    """The pool's start method. forkserver where the platform has it: its server is a fresh
    process (no MuJoCo or rerun thread state of the driver's is carried over, which plain fork
    would do), it imports :func:`preload` once, and each worker forks from it with all that
    loaded. A spawned worker instead spends about 2.5 s importing before its first cell, which
    made a 12-cell sweep of 0.3 s cells slower on 2 processes than serially. spawn elsewhere.
    The server is started once per process, with the preload of the first sweep that asks."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(preload(experiment))
    return ctx


def warm_pool(experiment: str | None = None) -> None:
    """Start the forkserver now, so that its imports run while the driver checks the spec."""
    ctx = pool_context(experiment)
    if ctx.get_start_method() == "forkserver":
        from multiprocessing import forkserver
        forkserver.ensure_running()


def _end_with_parent(driver: int) -> None:
    """A pool worker's initializer: the worker ends when the sweep's driver does, even by SIGKILL
    (workers otherwise outlive it, each holding a few hundred MB). On Linux the kernel sends
    SIGKILL when the worker's parent dies (``PR_SET_PDEATHSIG``): the driver, or the forkserver,
    which itself ends when the driver does. Everywhere, a thread checks that the driver lives."""
    import signal
    if sys.platform.startswith("linux"):
        import ctypes
        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGKILL))  # 1 = PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass

    def alive() -> bool:
        try:
            os.kill(driver, 0)
        except ProcessLookupError:
            return False
        except PermissionError:  # a pid taken by another user's process: the driver is gone
            return False
        return True

    if not alive():  # the driver died before the line above took effect
        os._exit(1)

    def watch():
        while True:
            time.sleep(1.0)
            if not alive():
                os._exit(1)
    threading.Thread(target=watch, daemon=True, name="sweep-parent-watch").start()


def _ready() -> int:
    """A pool worker's first task: it answers once the worker is up, with what each cell imports."""
    return os.getpid()


def _stop(pool) -> None:
    # Python 3.11's executor has no public way to stop running workers (terminate_workers() is
    # 3.14): end them through its process table, so that no cell goes on after Ctrl-C
    for proc in list(getattr(pool, "_processes", {}).values()):
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


def _execute_pool(jobs: list[dict], workers: int, done) -> None:
    """The cells on ``workers`` processes. Until the first worker is up (the forkserver's imports,
    about 0.6 s here), the driver, which has loaded everything already, runs cells itself: a sweep
    smaller than the pool's start-up has its rows as fast as serially (the call still returns only
    once that start-up has ended: the executor's first ``submit`` holds its lock until then, and
    its shutdown waits for it), a larger one hands over to the pool, with no estimate of the work
    needed. The hand-over does not wait for the driver's cell:
    the moment a worker is up, a thread gives the pool its first cells, and the driver takes no
    more once it has finished the one it was running. Which process ran a cell changes nothing
    in its row."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    # The executor (not multiprocessing.Pool, which respawns a worker that dies on start-up and
    # waits forever) raises BrokenProcessPool when a worker dies.
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=pool_context(jobs[0]["experiment"]),
                               initializer=_end_with_parent, initargs=(os.getpid(),))
    queue = list(reversed(jobs))  # popped from the end: in order
    lock, handed = threading.Lock(), threading.Event()
    pings: list = []
    running: set = set()
    depth = 2 * workers  # cells in flight: each worker has its next one waiting

    def hand_over() -> None:  # a worker's start blocks until the forkserver has done its imports
        try:
            pings.extend(pool.submit(_ready) for _ in range(workers))
            wait(pings, return_when=FIRST_COMPLETED)
            with lock:
                if not handed.is_set():  # the driver has not given up on the pool
                    while queue and len(running) < depth:
                        running.add(pool.submit(run_cell, queue.pop()))
                    handed.set()
        except RuntimeError:  # the pool was shut down meanwhile: every cell ran in the driver
            pass

    starter = threading.Thread(target=hand_over, daemon=True, name="sweep-pool-start")
    try:
        starter.start()
        while True:
            with lock:
                if handed.is_set() or not queue:
                    handed.set()  # from now on the pool is the driver's to feed, or not needed
                    break
                job = queue.pop()
            done(run_cell(job))
        for p in list(pings):
            if p.done():
                p.result()  # a worker that died on start-up raises here
        while queue or running:
            while queue and len(running) < depth:
                running.add(pool.submit(run_cell, queue.pop()))
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for fut in finished:
                done(fut.result())
    except BrokenProcessPool as exc:
        _stop(pool)
        raise RuntimeError(f"a sweep worker died ({exc}); the rows so far are kept, run the same command "
                           "again to go on") from None
    except BaseException:
        _stop(pool)
        raise
    if pings and all(p.done() for p in pings):
        pool.shutdown()
    else:  # every cell ran here before a worker was up: no need to wait for them
        _stop(pool)


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """A HOST:PORT that nothing answers is an error now: ``ray.init`` retries it for minutes."""
    import socket
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ConfigError(f"--ray-address {address!r}: must be auto or HOST:PORT")
    try:
        socket.create_connection((host.removeprefix("ray://"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ConfigError(f"--ray-address {address}: no Ray cluster answers there ({exc})") from None


def _execute_ray(jobs: list[dict], workers: int, address: str | None, done) -> None:
    import ray
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(run_cell)
        pending = [remote.remote(job) for job in jobs]
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    done(ray.get(ref))
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()
