import gymnasium as gym
import pytest

import sim  # noqa: F401  (registers the environments)
from sim.render import gl_available

_GL = None


@pytest.fixture
def needs_gl():
    global _GL
    if _GL is None:
        _GL = gl_available()
    if not _GL:
        pytest.skip("no offscreen GL context (set MUJOCO_GL=egl with Mesa installed)")


@pytest.fixture
def maze3():
    env = gym.make("testbed/Maze-v0", layout="grid3x3")
    yield env
    env.close()
