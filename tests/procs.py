"""Starting the testbed command in a child process, as the tests that signal it need."""

import signal
import subprocess
import sys


def default_sigint() -> None:
    """Run in the child before it starts: a suite started as a background job (``pytest &``)
    inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler, so a
    Ctrl-C sent to the child would do nothing."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(*args, **kw) -> subprocess.Popen:
    """``python -m testbed.cli ARGS`` with SIGINT at its default, pipes for stdout and stderr."""
    kw.setdefault("stdout", subprocess.PIPE)
    kw.setdefault("stderr", subprocess.PIPE)
    return subprocess.Popen([sys.executable, "-m", "testbed.cli", *map(str, args)], preexec_fn=default_sigint, **kw)
