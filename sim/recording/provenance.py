"""Where a run came from: the command line, package versions and the git commit."""

from __future__ import annotations

import subprocess
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

#: what a result can depend on: a re-run under other versions of these may differ in the last bits
PACKAGES = ("testbed", "mujoco", "gymnasium", "filterpy", "rerun-sdk", "numpy", "scipy", "numba")


def package_versions() -> dict[str, str]:
    out = {"python": sys.version.split()[0]}
    for pkg in PACKAGES:
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def git_commit(cwd: str | Path | None = None) -> str | None:
    """The commit of the checkout the code runs from, when there is one."""
    here = Path(cwd) if cwd else Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def provenance() -> dict:
    """The fields every recording's metadata starts with."""
    return {"command": " ".join(sys.argv), "created": time.time(), "versions": package_versions(),
            "git_commit": git_commit()}


#: Metadata fields that differ between two runs of the same config (``testbed diff`` and
#: ``--verify`` leave them out).
VOLATILE = ("recording_id", "command", "created", "versions", "git_commit")


def version_changes(recorded: dict | None, other: dict | None = None) -> list[str]:
    """``["mujoco 4.0.1 → 4.1.0", …]``: the packages whose version differs between a recording's
    ``versions`` and ``other`` (by default, what is installed now). Packages one side does not
    list are left out."""
    other = package_versions() if other is None else other
    return [f"{k} {v} → {other[k]}" for k, v in (recorded or {}).items() if k in other and other[k] != v]


def describe_changes(changes: list[str], *, now: bool = True) -> str:
    """One clause naming the changed versions: ``recorded with mujoco 4.0.1, running 4.1.0`` (against
    what is installed), or with ``now=False`` ``the first with mujoco 4.0.1, the second with 4.1.0``."""
    parts = []
    for c in changes:
        name, _, span = c.partition(" ")
        old, _, new = span.partition(" → ")
        parts.append(f"recorded with {name} {old}, running {new}" if now
                     else f"the first with {name} {old}, the second with {new}")
    return "; ".join(parts)
