"""The packages' ``__init__`` modules: what each exports, that lazy names resolve to the real objects,
the errors for unknown names, and that a light package stays light (no MuJoCo, numba or rerun)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _modules_after(code: str) -> set[str]:
    # a fresh interpreter: what importing alone loads, untouched by the rest of the suite
    probe = code + "\nimport sys\nprint(' '.join(sorted({m.split('.')[0] for m in sys.modules})))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT)
    return set(out.stdout.strip().splitlines()[-1].split())


def _exactly(message: str) -> str:
    # pytest.raises' match searches: anchored, the message must be this text and no more
    return f"^{re.escape(message)}$"


def test_estimations_particle_filter_is_lazy_and_the_real_class():
    import estimation
    from estimation.particle_filter import ParticleFilter

    assert estimation.ParticleFilter is ParticleFilter
    from estimation import ParticleFilter as again
    assert again is ParticleFilter
    assert sorted(estimation.__all__) == ["ParticleFilter", "resampling"]
    import estimation.resampling
    assert estimation.resampling is sys.modules["estimation.resampling"]


def test_estimation_refuses_unknown_names_with_the_modules_name():
    import estimation

    with pytest.raises(AttributeError, match=_exactly("module 'estimation' has no attribute 'Nope'")):
        estimation.Nope  # noqa: B018
    # an unknown name is not quietly the filter, and hasattr sees the refusal
    assert not hasattr(estimation, "particle_filter_class")


def test_importing_estimation_loads_no_numba():
    assert "numba" not in _modules_after("import estimation\nestimation.resampling.systematic")
    # ...until the filter is asked for
    assert "numba" in _modules_after("import estimation\nestimation.ParticleFilter")


@pytest.mark.parametrize("name", ["CartProblem", "CartRun", "LinearCart", "cart_mass_damping", "linear_cart"])
def test_the_carts_model_names_resolve_to_the_models_objects(name):
    import estimation.cart
    from estimation.cart import model

    assert getattr(estimation.cart, name) is getattr(model, name)


def test_the_carts_exports_and_unknown_names():
    import estimation.cart
    from estimation.cart import scenarios

    assert estimation.cart.SCENARIOS is scenarios.SCENARIOS
    assert estimation.cart.get_scenario is scenarios.get_scenario
    assert sorted(estimation.cart.__all__) == sorted(
        ["SCENARIOS", "CartProblem", "CartRun", "LinearCart", "Scenario", "cart_mass_damping", "get_scenario",
         "linear_cart"])
    from estimation.cart import model
    for name in estimation.cart.__all__:  # each the object of its own module, the model's lazily
        home = scenarios if name in ("SCENARIOS", "Scenario", "get_scenario") else model
        assert getattr(estimation.cart, name) is getattr(home, name)
    with pytest.raises(AttributeError, match=_exactly("module 'estimation.cart' has no attribute 'model_x'")):
        estimation.cart.model_x  # noqa: B018
    # a name of the model module that is not one of the exported five is refused too
    with pytest.raises(AttributeError, match=_exactly("module 'estimation.cart' has no attribute 'rollout'")):
        estimation.cart.rollout  # noqa: B018


def test_the_carts_scenarios_load_no_mujoco():
    assert "mujoco" not in _modules_after("import estimation.cart\nestimation.cart.get_scenario('gaussian')")
    assert "mujoco" in _modules_after("import estimation.cart\nestimation.cart.CartProblem")


def test_the_mazes_option_names_load_nothing_heavy():
    loaded = _modules_after("from estimation.maze import METHODS, SENSOR_MODELS")
    assert not loaded & {"mujoco", "gymnasium", "numba", "rerun", "scipy"}
    from estimation.maze import METHODS, SENSOR_MODELS
    assert METHODS == ("mcl", "hmm", "ukf")
    assert SENSOR_MODELS == ("beam", "likelihood-field")


def test_sim_registers_its_environments_without_mujoco():
    import gymnasium as gym

    import sim

    assert sim.ENVIRONMENTS == {
        "testbed/Maze-v0": ("sim.maze_env:MazeEnv", 200),
        "testbed/Cart-v0": ("sim.cart_env:CartEnv", 500),
        "testbed/LostTraveller-v0": ("sim.traveller_env:LostTravellerEnv", 100),
    }
    for env_id, (entry, steps) in sim.ENVIRONMENTS.items():
        spec = gym.registry[env_id]
        assert (spec.entry_point, spec.max_episode_steps) == (entry, steps)
    assert sim.__version__ == "0.1.0"
    for name in sim.__all__:
        assert hasattr(sim, name)
    assert "mujoco" not in _modules_after("import sim\nsim.load_layout")


def test_sim_recordings_and_learnings_exports_resolve():
    import learning
    import sim.recording

    for package in (sim.recording, learning):
        assert len(set(package.__all__)) == len(package.__all__)
        for name in package.__all__:
            assert hasattr(package, name), (package.__name__, name)
    # the package's AGENTS knows the λ and linear agents by name (make_agent and load_agent use it)
    from learning.agents import AGENTS
    from learning.linear import LINEAR_AGENTS
    from learning.traces import LAMBDA_AGENTS
    assert learning.AGENTS is AGENTS
    assert set(LAMBDA_AGENTS) | set(LINEAR_AGENTS) <= set(AGENTS)


# testbed.sweep's driver: a one-cell learn sweep on the serial backend, run in this process
TINY = """
experiment = "learn"
seeds = 2
seed = 7

[base]
env = "testbed/Maze-v0"
episodes = 3
eval_episodes = 1
env_kwargs = { layout = "grid3x3" }

[grid]
alpha = [0.1]
"""


def _tiny(tmp_path):
    from testbed import sweep
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return sweep.load_spec(p)


def test_sweeps_metrics_are_the_experiments_columns_made_when_asked():
    from testbed import sweep
    from testbed.experiments import SWEEP_METRICS

    assert sweep.METRICS == {e: list(entry.columns) for e, entry in SWEEP_METRICS.items()}
    assert all(type(cols) is list for cols in sweep.METRICS.values())
    with pytest.raises(AttributeError, match=_exactly("module 'testbed.sweep' has no attribute 'METRIC'")):
        sweep.METRIC  # noqa: B018


def test_prepare_refuses_more_cells_than_the_limit_and_claims_the_folder(tmp_path):
    from testbed import sweep

    spec = _tiny(tmp_path)
    out = tmp_path / "out"
    with pytest.raises(sweep.ConfigError, match=_exactly(
            f"{spec.source}: 2 cells (grid points × draws × seeds) is more than --max-cells 1")):
        sweep.prepare(spec, out, max_cells=1)
    assert not out.exists()  # refused before anything is written
    every = sweep.prepare(spec, out, max_cells=2)  # the limit itself is allowed
    assert [c.id for c in every] == [c.id for c in sweep.cells(spec)]
    assert (out / "sweep.json").exists() and (out / "cells").is_dir()


def test_sweep_refuses_an_unknown_backend_and_ray_when_missing(tmp_path, monkeypatch):
    from testbed import sweep

    spec = _tiny(tmp_path)
    with pytest.raises(sweep.ConfigError, match=_exactly("backend must be one of process, serial, ray, got 'nope'")):
        sweep.sweep(spec, tmp_path / "out", backend="nope")
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(sweep.ConfigError, match=_exactly('--backend ray needs Ray: pip install ".[ray]"')):
        sweep.sweep(spec, tmp_path / "out", backend="ray")
    assert not (tmp_path / "out").exists()


def test_a_serial_sweep_returns_and_writes_its_table(tmp_path):
    from testbed import sweep

    spec = _tiny(tmp_path)
    out = tmp_path / "out"
    import time
    t0 = time.perf_counter()
    res = sweep.sweep(spec, out, backend="serial", workers=1)
    took = time.perf_counter() - t0
    assert (res["cells"], res["ran"], res["failed"]) == (2, 2, 0)
    assert [r["cell"] for r in res["rows"]] == [c.id for c in sweep.cells(spec)]
    assert (out / "summary.md").read_text() == res["table"] + "\n"
    assert res["parquet"].exists() and res["csv"].exists() and res["summary"] is None
    assert res["table"] == sweep.markdown("learn", res["groups"], ["alpha"])
    assert 0 <= res["elapsed"] <= took and len(res["groups"]) == 1 and res["groups"][0]["cells"] == 2
    again = sweep.sweep(spec, out, backend="serial")
    assert (again["cells"], again["ran"]) == (2, 0)  # nothing left to run


def test_retry_failed_reruns_only_the_failed_cells(tmp_path, monkeypatch):
    from testbed import sweep

    spec = _tiny(tmp_path)
    out = tmp_path / "out"
    first = sweep.sweep(spec, out, backend="serial")
    row = dict(first["rows"][1], status="failed", error="RuntimeError: no")
    sweep.save_row(out, row)
    seen = []
    real = sweep.execute

    def spy(spec, out, todo, **kw):
        seen.append([c.id for c in todo])
        return real(spec, out, todo, **kw)

    monkeypatch.setattr(sweep, "execute", spy)
    kept = sweep.sweep(spec, out, backend="serial")
    assert seen[-1] == [] and kept["failed"] == 1
    retried = sweep.sweep(spec, out, backend="serial", retry_failed=True)
    assert seen[-1] == [row["cell"]] and (retried["ran"], retried["failed"]) == (1, 0)


def test_a_missing_row_and_an_unwritable_table_are_said(tmp_path, monkeypatch):
    from testbed import sweep

    p = tmp_path / "two.toml"
    p.write_text(TINY.replace("seeds = 2", "seeds = 1").replace("alpha = [0.1]", "alpha = [0.1, 0.5]"))
    spec = sweep.load_spec(p)  # two grid points, so the first missing cell's params are told apart
    out = tmp_path / "out"
    monkeypatch.setattr(sweep, "execute", lambda *a, **k: None)  # the rows never come
    first = sweep.cells(spec)[0]
    with pytest.raises(RuntimeError, match=_exactly(
            f"2 of 2 cells have no row in {out / 'cells'} (first: {first.params}, replicate {first.replicate}); "
            "run the same command again")):
        sweep.sweep(spec, out, backend="serial")
    monkeypatch.undo()

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(sweep, "write_table", full)
    with pytest.raises(sweep.SweepWriteError, match=_exactly(
            f"cannot write the table in {out}: No space left on device; the rows are kept in {out / 'cells'}, "
            "run the same command again once there is room")):
        sweep.sweep(spec, out, backend="serial")


def test_sweeps_defaults_reach_the_backend(tmp_path, monkeypatch):
    from testbed import sweep

    spec = _tiny(tmp_path)
    calls = {}
    real_execute, real_prepare = sweep.execute, sweep.prepare

    def execute(spec, out, todo, **kw):
        calls["execute"] = kw
        return real_execute(spec, out, todo, **{**kw, "backend": "serial"})  # no pool in a unit test

    def prepare(spec, out, *, max_cells):
        calls["max_cells"] = max_cells
        return real_prepare(spec, out, max_cells=max_cells)

    monkeypatch.setattr(sweep, "execute", execute)
    monkeypatch.setattr(sweep, "prepare", prepare)
    monkeypatch.setattr(sweep, "warm_pool", lambda experiment: calls.setdefault("warm", experiment))
    monkeypatch.setattr(sweep.os, "cpu_count", lambda: 2)
    sweep.sweep(spec, tmp_path / "out")
    assert calls["execute"] == {"backend": "process", "workers": 2, "ray_address": None, "record": "none",
                                "progress": False}
    assert calls["max_cells"] == 10_000 and calls["warm"] == "learn"  # a pool of 2 is warmed for the experiment
    calls.clear()
    sweep.sweep(spec, tmp_path / "one", workers=1, ray_address="auto")  # one worker: no pool to warm
    assert "warm" not in calls and calls["execute"]["workers"] == 1 and calls["execute"]["ray_address"] == "auto"
    calls.clear()
    monkeypatch.setattr(sweep.os, "cpu_count", lambda: None)  # the count unknown: one worker
    sweep.sweep(spec, tmp_path / "unknown")
    assert "warm" not in calls and calls["execute"]["workers"] == 1


@pytest.mark.parametrize("record", ["summary", "all"])
def test_a_recorded_summary_replaces_the_last(tmp_path, monkeypatch, record):
    from testbed import sweep

    spec = _tiny(tmp_path)
    out = tmp_path / "out"
    logged = []

    def log_summary(path, spec_, groups, metadata):
        assert not path.exists()  # the old summary is gone before the new is written
        logged.append((path, spec_, groups, metadata))
        path.write_text("rrd")

    monkeypatch.setattr(sweep, "log_summary", log_summary)
    monkeypatch.setattr(sweep, "execute", lambda *a, **k: sweep.backends.execute(*a, **{**k, "record": "none"}))
    res = sweep.sweep(spec, out, backend="serial", record=record)
    again = sweep.sweep(spec, out, backend="serial", record=record, metadata={"run": "b"})
    assert res["summary"] == again["summary"] == out / "summary.rrd"
    assert logged[0][1:] == (spec, res["groups"], {}) and logged[1][3] == {"run": "b"}
    none = sweep.sweep(spec, out, backend="serial")
    assert none["summary"] is None and len(logged) == 2


def test_a_ray_address_is_checked_unless_auto(tmp_path, monkeypatch):
    import types

    from testbed import sweep

    spec = _tiny(tmp_path)
    checked = []

    class Stop(Exception):
        pass

    def prepare(*a, **k):
        raise Stop  # the address check comes first; nothing past it is needed here

    monkeypatch.setitem(sys.modules, "ray", types.ModuleType("ray"))
    monkeypatch.setattr(sweep, "_check_reachable", checked.append)
    monkeypatch.setattr(sweep, "prepare", prepare)
    for address in (None, "auto", "10.0.0.1:6379"):
        with pytest.raises(Stop):
            sweep.sweep(spec, tmp_path / "out", backend="ray", ray_address=address)
    assert checked == ["10.0.0.1:6379"]
