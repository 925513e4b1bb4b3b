"""Help comes back at once: building any command's parser imports none of the heavy libraries,
and what an experiment imports when it runs is what a sweep's pool preloads (its ``RUNS_WITH``)."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from testbed.experiments import EXPERIMENTS, module_of
from testbed.sweep.backends import preload

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("rerun", "scipy", "filterpy", "mujoco", "gymnasium", "numba", "pyarrow")
COMMANDS = ("learn", "estimate", "localize", "identify", "navigate", "control", "pomdp", "sweep", "video",
            "replay", "plot", "diff", "view", "worlds", "demo")


def _imported_by_help(command: str, *argv: str) -> set[str]:
    args = [command, *(argv or ("--help",))]
    code = ("import sys\nfrom testbed.cli import main\n"
            f"try:\n    main({args!r})\nexcept SystemExit:\n    pass\n"
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    return set(out.stdout.strip().splitlines()[-1].split())


def test_the_check_sees_a_heavy_import():
    # the probe itself: a replay of a recording loads rerun, and the probe says so
    code = "import sys\nimport sim.recording\nprint(' '.join(sorted({m.split('.')[0] for m in sys.modules})))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert "rerun" in out.stdout.split()


def test_no_command_help_imports_a_heavy_library():
    # learn names gymnasium's registry (its --env choices), so it alone may load gymnasium
    for command in COMMANDS:
        loaded = _imported_by_help(command) & set(HEAVY)
        allowed = {"gymnasium"} if command == "learn" else set()
        assert loaded <= allowed, f"testbed {command} --help imports {sorted(loaded - allowed)}"


@pytest.mark.parametrize("argv", [("estimate", "--filters", "bogus"), ("localize", "--methods", "bogus"),
                                  ("control", "--estimators", "bogus"), ("navigate", "--belief", "bogus"),
                                  ("identify", "--steps", "x")])
def test_a_usage_error_imports_no_heavy_library(argv):
    assert not _imported_by_help(*argv) & set(HEAVY), f"testbed {' '.join(argv)}"


def _run_time_imports(module: str) -> set[str]:
    tree = ast.parse((ROOT / (module.replace(".", "/") + ".py")).read_text())
    mods = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for n in ast.walk(fn):
                if isinstance(n, ast.ImportFrom) and n.module:
                    mods.add(("testbed." if n.level == 1 else "") + n.module)
                elif isinstance(n, ast.Import):
                    mods.update(a.name for a in n.names)
    return {m for m in mods if m.split(".")[0] not in sys.stdlib_module_names}


@pytest.mark.parametrize("experiment", list(EXPERIMENTS))
def test_a_sweeps_pool_preloads_what_its_experiment_runs_with(experiment):
    import importlib
    module = importlib.import_module(module_of(experiment))
    assert _run_time_imports(module_of(experiment)) == set(module.RUNS_WITH)
    assert set(module.RUNS_WITH) <= set(preload(experiment)) and module_of(experiment) in preload(experiment)
