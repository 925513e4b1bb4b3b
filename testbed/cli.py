"""The ``testbed`` command: wires ``sim``, ``learning`` and ``estimation`` together.

Subcommands: ``demo``, ``learn``, ``estimate``, ``replay``, ``view``, ``worlds``,
``localize``. Each has ``--help``. Errors print one line and exit non-zero;
``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from . import commands
from .errors import CliError


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    p.add_argument("--out", type=Path, default=Path("recordings"), help="output folder (default recordings/)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--config", type=Path, help="TOML file with options (command-line options win)")
    p.add_argument("--debug", action="store_true", help="show tracebacks")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="testbed", description="Headless MuJoCo robotics testbed.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (setup, run, help_) in commands.COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        _common(p)
        setup(p)
        p.set_defaults(run=run, subparser=p)
    return parser


def _terminate(signum, frame):  # SIGTERM unwinds like Ctrl-C, so open recordings are closed
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    try:
        commands.apply_config(args)
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        print("testbed: interrupted (what was recorded so far is kept)", file=sys.stderr)
        return 130
    except Exception as exc:  # one line for the user, the traceback with --debug
        if getattr(args, "debug", False):
            raise
        code = getattr(exc, "code", 1) if isinstance(exc, CliError) else 1
        print(f"testbed {args.command}: error: {exc}", file=sys.stderr)
        return code


if __name__ == "__main__":
    raise SystemExit(main())
