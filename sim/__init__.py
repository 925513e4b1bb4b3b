"""The testbed's simulation layer: MuJoCo worlds as gymnasium environments.

Importing ``sim`` registers the environments:

- ``testbed/Maze-v0`` — the maze robot (:mod:`sim.maze_env`);
- ``testbed/Cart-v0`` — the cart on a rail (:mod:`sim.cart_env`);
- ``testbed/LostTraveller-v0`` — the story's reward-matrix world (:mod:`sim.traveller_env`).

Also here: layouts (:mod:`sim.layouts`), world building (:mod:`sim.worlds`),
sensor models (:mod:`sim.sensors`), discretisers (:mod:`sim.discretize`) and the
rerun recorder (:mod:`sim.recording`).

Example::

    import gymnasium as gym
    import sim  # registers the environments
    env = gym.make("testbed/Maze-v0", layout="old_town")
"""

import os

# Headless first: with no display, render through EGL (must be set before mujoco is imported).
if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402

# mujoco itself is imported by the worlds (sim.worlds), when an env is first made: registering
# the environments and reading layouts need none of it

from .layouts import Layout, load_layout, parse_layout, shipped_layouts  # noqa: E402

__version__ = "0.1.0"

ENVIRONMENTS = {
    "testbed/Maze-v0": ("sim.maze_env:MazeEnv", 200),
    "testbed/Cart-v0": ("sim.cart_env:CartEnv", 500),
    "testbed/LostTraveller-v0": ("sim.traveller_env:LostTravellerEnv", 100),
}

for _id, (_entry, _steps) in ENVIRONMENTS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry, max_episode_steps=_steps)

__all__ = ["ENVIRONMENTS", "Layout", "load_layout", "parse_layout", "shipped_layouts", "__version__"]
