"""The Ctrl-C/SIGTERM helpers of testbed.interrupt, unit by unit: stop, _in_finaliser, deferred, Interrupted."""

import gc
import os
import signal
import subprocess
import sys
import threading
import time
import weakref
from pathlib import Path

import pytest

from testbed import interrupt
from testbed.interrupt import Interrupted, _in_finaliser, deferred, stop

ROOT = Path(__file__).resolve().parent.parent


def _here():
    """The caller's frame, as a signal handler would be given it."""
    return sys._getframe(1)


def test_a_del_anywhere_below_the_frame_is_a_finaliser():
    seen = []

    def flush():  # what __del__ calls: the signal lands in here, two frames above __del__
        seen.append(_in_finaliser(_here()))

    class Stream:
        def __del__(self):
            flush()

    Stream()
    gc.collect()
    assert seen == [True]


def test_a_weakref_finalize_callback_is_a_finaliser():
    seen = []

    class Obj:
        pass

    obj = Obj()
    weakref.finalize(obj, lambda: seen.append(_in_finaliser(_here())))
    del obj
    gc.collect()
    assert seen == [True]


def test_ordinary_code_and_other_weakref_code_are_not_finalisers():
    assert not _in_finaliser(_here())
    assert not _in_finaliser(None)

    class Callable:
        def __call__(self):  # a __call__ outside weakref.py
            return _in_finaliser(_here())

    assert Callable()() is False
    seen = []

    class Key:  # hashed inside WeakKeyDictionary.__getitem__, a weakref.py frame that is not __call__
        def __hash__(self):
            seen.append(_in_finaliser(_here()))
            return 1

    key = Key()
    d = weakref.WeakKeyDictionary({key: 1})
    seen.clear()
    assert d[key] == 1 and seen and not any(seen)


def test_stop_raises_at_once_outside_a_finaliser_and_later_inside_one(monkeypatch):
    with pytest.raises(KeyboardInterrupt):
        stop(signal.SIGINT, _here())
    monkeypatch.setattr(interrupt, "RETRY_S", 0.3)  # long enough to look before it fires on a busy machine
    got, seen = [], []
    old = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        class Stream:
            def __del__(self):
                before = set(threading.enumerate())
                stop(signal.SIGINT, _here())  # returns: no exception to be dropped
                seen.append((list(got), [t for t in threading.enumerate() if t not in before]))

        t0 = time.monotonic()
        Stream()
        (early, retry), = seen
        assert early == []  # not yet
        # the retry does not hold the process's exit (a daemon thread): see the exit test below
        assert len(retry) == 1 and retry[0].daemon
        while not got and time.monotonic() < t0 + 10:
            time.sleep(0.005)
        assert got == [signal.SIGINT] and time.monotonic() - t0 >= 0.3
    finally:
        signal.signal(signal.SIGINT, old)


def test_a_retry_pending_at_a_clean_exit_does_not_hold_it_back_to_print_an_interrupt():
    code = ("import signal, sys\n"
            "from testbed.interrupt import stop\n"
            "signal.signal(signal.SIGINT, stop)\n"
            "class Stream:\n"
            "    def __del__(self): stop(signal.SIGINT, sys._getframe())\n"
            "Stream()\n"
            "print('done')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30, cwd=os.getcwd(),
                         env={**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), str(ROOT)])})
    assert out.returncode == 0 and out.stdout == "done\n" and "KeyboardInterrupt" not in out.stderr, out.stderr


def test_deferred_holds_a_signal_back_until_the_end_then_acts_on_it():
    got = []
    handlers = {s: (lambda signum, frame, s=s: got.append((s, signum, frame))) for s in (signal.SIGINT, signal.SIGTERM)}
    old = {s: signal.signal(s, h) for s, h in handlers.items()}
    try:
        with deferred():
            signal.raise_signal(signal.SIGTERM)
            signal.raise_signal(signal.SIGINT)
            assert got == []  # held back while the part is recorded
            assert signal.getsignal(signal.SIGINT) is not handlers[signal.SIGINT]
        # the first that came, handed once to its own handler (SIGTERM's, not SIGINT's)
        assert got == [(signal.SIGTERM, signal.SIGTERM, None)]
        assert all(signal.getsignal(s) is h for s, h in handlers.items())
        with deferred():
            pass
        assert len(got) == 1  # nothing came: nothing done
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def test_deferred_under_the_command_handler_raises_keyboard_interrupt_after_the_block():
    old = signal.signal(signal.SIGINT, stop)
    done = []
    try:
        with pytest.raises(KeyboardInterrupt):
            with deferred():
                signal.raise_signal(signal.SIGINT)
                done.append("recorded")
        assert done == ["recorded"]  # the part was kept whole
        assert signal.getsignal(signal.SIGINT) is stop
    finally:
        signal.signal(signal.SIGINT, old)


def test_deferred_with_an_ignored_signal_ignores_it():
    old = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        with deferred():
            signal.raise_signal(signal.SIGTERM)
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, old)


def test_deferred_with_the_default_sigterm_ends_the_process_after_the_block():
    code = ("import signal\n"
            "from testbed.interrupt import deferred\n"
            "signal.signal(signal.SIGTERM, signal.SIG_DFL)\n"
            "with deferred():\n"
            "    signal.raise_signal(signal.SIGTERM)\n"
            "    print('kept', flush=True)\n"
            "print('after')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), str(ROOT)])})
    assert out.returncode == -signal.SIGTERM and out.stdout == "kept\n", (out.returncode, out.stderr)


def test_deferred_off_the_main_thread_changes_nothing():
    errors = []

    def work():
        try:
            with deferred():
                errors.append("ran")
        except Exception as exc:  # signal.signal off the main thread would raise ValueError
            errors.append(exc)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert errors == ["ran"]


def test_interrupted_is_a_keyboard_interrupt_with_its_message_and_report():
    exc = Interrupted("interrupted after 2 of 4 seeds", report="| mcl |")
    assert isinstance(exc, KeyboardInterrupt) and str(exc) == "interrupted after 2 of 4 seeds"
    assert exc.report == "| mcl |" and Interrupted("x").report is None


def test_a_signal_dropped_in_a_plain_weakref_callback_is_raised_again():
    """A ``weakref.ref`` callback shows no finaliser in its frames: the KeyboardInterrupt raised in it
    is dropped by Python, and the unraisable hook that stop installs raises the signal again."""
    import weakref

    from testbed.interrupt import RETRY_S, stop

    class Thing:
        pass

    old_hook = sys.unraisablehook
    old = signal.signal(signal.SIGINT, stop)
    try:
        with pytest.raises(KeyboardInterrupt):
            try:
                stop(signal.SIGINT, sys._getframe())  # the hook goes in with the first Ctrl-C
            except KeyboardInterrupt:
                pass
            thing = Thing()
            ref = weakref.ref(thing, lambda r: stop(signal.SIGINT, sys._getframe()))
            del thing  # the callback raises; Python prints the exception and drops it
            assert ref() is None
            deadline = time.monotonic() + 20 * RETRY_S
            while time.monotonic() < deadline:
                time.sleep(0.005)
    finally:
        signal.signal(signal.SIGINT, old)
        sys.unraisablehook = old_hook
