"""How an experiment says it was stopped (Ctrl-C or SIGTERM) after keeping what it finished."""

from __future__ import annotations

import signal
import sys
import threading
from contextlib import contextmanager


class Interrupted(KeyboardInterrupt):
    """Raised by an experiment's ``run`` once what was finished is recorded; ``str(exc)`` says what
    was kept and where, ``report`` (when there is one) is the table over the finished part, which
    the command prints as it would a finished run's."""

    def __init__(self, message: str, report: str | None = None):
        super().__init__(message)
        self.report = report


#: How long a signal that landed in a finaliser waits before it is raised again.
RETRY_S = 0.05


def _in_finaliser(frame) -> bool:
    while frame is not None:
        code = frame.f_code
        if code.co_name == "__del__" or (code.co_filename.endswith("weakref.py") and code.co_name == "__call__"):
            return True
        frame = frame.f_back
    return False


def _retry(signum: int) -> None:
    timer = threading.Timer(RETRY_S, signal.raise_signal, (signum,))
    timer.daemon = True
    timer.start()


#: the signal :func:`stop` raised last, for the unraisable hook to raise again
_last = [signal.SIGINT]


def _retrying(hook):
    """``sys.unraisablehook`` that also raises the last signal again when the exception Python
    drops is the KeyboardInterrupt :func:`stop` raised (in a callback :func:`_in_finaliser` cannot
    tell: a plain ``weakref.ref`` callback, as numba's registry runs)."""
    def unraisable(info):
        if isinstance(info.exc_value, KeyboardInterrupt):
            _retry(_last[0])
        hook(info)
    unraisable.testbed_retry = True
    return unraisable


def stop(signum: int, frame) -> None:
    """The command's handler of Ctrl-C and SIGTERM: ``KeyboardInterrupt``, so that open recordings
    are closed on the way out. Python prints and drops an exception raised inside a finaliser
    (an object's ``__del__``, a ``weakref`` callback: rerun's recording stream flushes in one), and
    the run would go on as if no key had been pressed; a signal that lands there is raised again
    :data:`RETRY_S` later, outside it: at once where the frame shows a finaliser, and through
    ``sys.unraisablehook`` where it does not."""
    if _in_finaliser(frame):
        _retry(signum)
        return
    _last[0] = signum
    if not getattr(sys.unraisablehook, "testbed_retry", False):
        sys.unraisablehook = _retrying(sys.unraisablehook)
    raise KeyboardInterrupt


@contextmanager
def deferred():
    """Hold Ctrl-C and SIGTERM back while a finished part is recorded and counted, so that the
    part is kept whole or not at all; a signal that came meanwhile is acted on at the end.

    The handlers are swapped rather than the signals masked: a signal mask is per thread, and
    the process signal then goes to one of rerun's writer threads, whose C handler still has
    Python raise KeyboardInterrupt in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    old = {s: signal.signal(s, lambda signum, frame: came.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        if came:
            handler = old[came[0]]
            if callable(handler):
                handler(came[0], None)  # Python's own (KeyboardInterrupt) or the command's
            elif handler == signal.SIG_DFL:
                signal.raise_signal(came[0])
