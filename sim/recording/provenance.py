"""Where a run came from: the command line, package versions and the git commit."""

from __future__ import annotations

import subprocess
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

PACKAGES = ("testbed", "mujoco", "gymnasium", "filterpy", "rerun-sdk", "numpy")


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
