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

    with pytest.raises(AttributeError, match=re.escape("module 'estimation' has no attribute 'Nope'")):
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
    for name in estimation.cart.__all__:
        assert getattr(estimation.cart, name) is not None
    with pytest.raises(AttributeError, match=re.escape("module 'estimation.cart' has no attribute 'model_x'")):
        estimation.cart.model_x  # noqa: B018
    # a name of the model module that is not one of the exported five is refused too
    with pytest.raises(AttributeError, match=re.escape("module 'estimation.cart' has no attribute 'rollout'")):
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
