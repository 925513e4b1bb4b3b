"""The maze robot as a localisation problem: a layout with its noisy ``Maze-v0`` and the maps
its sensor models read (:class:`MazeSetup`), and seeded walks through it (:func:`walk`): the
truth every localiser in :mod:`estimation.maze.compare` is scored against, as
:mod:`estimation.cart.model` is the cart's.

Example::

    from estimation.maze.problem import MazeSetup, walk
    w = walk(MazeSetup("labyrinth"), steps=40, seed=0)   # w.poses: the true (x, y, yaw) per step
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from sim.layouts import load_layout
from sim.range_noise import BeamNoise

from . import SENSOR_MODELS
from .range_models import BeamModel, LikelihoodField, RangeTable, WallMap


@dataclass
class MazeSetup:
    """A layout with its noisy Maze-v0, wall map and MuJoCo range table, built once per layout.

    The sensor models score readings with ``model_noise``, wider than the true ``noise``: the
    filter must also absorb the table's discretisation and the pose's motion blur."""

    layout: str
    slip: float = 0.2
    noise: dict = field(default_factory=lambda: {"sigma_hit": 0.05, "p_short": 0.02, "p_max": 0.02, "p_rand": 0.02})
    model_noise: dict = field(default_factory=lambda: {"sigma_hit": 0.15, "p_short": 0.05, "p_max": 0.02, "p_rand": 0.05})
    env: gym.Env | None = None

    def __post_init__(self):
        kw = {f"range_{k}": v for k, v in self.noise.items()}
        # no TimeLimit: a walk or a run is as long as its caller says (Maze-v0's registered limit is 200;
        # gym.make reads max_episode_steps=None as that limit, -1 as none)
        self.env = self.env if self.env is not None else gym.make("testbed/Maze-v0", layout=self.layout,
                                                                   slip=self.slip, max_episode_steps=-1, **kw)
        self.lay = load_layout(self.layout)
        self.walls = WallMap(self.lay)
        self.table = RangeTable(self.env.unwrapped.model, self.walls)

    def sensor(self, name: str):
        if name == "beam":
            noise = BeamNoise(z_max=self.walls.range_max, **self.model_noise)
            return BeamModel(self.table, self.walls, noise)
        if name == "likelihood-field":
            return LikelihoodField(self.walls, sigma_hit=self.model_noise["sigma_hit"])
        raise ValueError(f"sensor model must be one of {', '.join(SENSOR_MODELS)}, got {name!r}")


@dataclass
class Walk:
    """A seeded random walk: ``poses[t]`` the true ``(x, y, yaw)`` after move t (t = 0: the start),
    ``actions[t]`` the move commanded before ``poses[t + 1]``, ``ranges[t]`` the noisy readings.
    Maze-v0 reports its heading exactly (``obs[4]``, the compass the grid HMM reads its wall
    symbols by), so ``poses[t, 2]`` is also the compass reading."""

    poses: np.ndarray  # (T+1, 3)
    actions: np.ndarray  # (T,)
    ranges: np.ndarray  # (T+1, n)
    cells: np.ndarray  # (T+1,) true cell index
    kidnap: int | None = None  # poses[kidnap] is the first pose after the kidnap
    cell_size: float = 1.0

    @property
    def steps(self) -> int:
        return len(self.actions)


WALKS = ("open", "uniform")


def open_moves(obs: np.ndarray, cell_size: float, threshold: float = 0.75) -> list[int]:
    """The moves (1–4: N E S W) whose direction the robot's own rangefinders see open: the beam
    nearest that compass direction reads more than ``threshold`` of a cell."""
    yaw, ranges = float(obs[4]), obs[5:]
    n = len(ranges)
    if n == 0:
        raise ValueError(f"obs must hold at least one range after [x, y, vx, vy, yaw], got {len(obs)} values")
    out = []
    for a, heading in ((1, 0.5 * math.pi), (2, 0.0), (3, -0.5 * math.pi), (4, math.pi)):
        k = round((heading - yaw) / (2.0 * math.pi / n)) % n
        if ranges[k] > threshold * cell_size:
            out.append(a)
    return out


def walk(setup: MazeSetup, *, steps: int, seed: int, kidnap: int | None = None, policy: str = "open",
         env: gym.Env | None = None, choose: Callable[[int, np.ndarray, dict], int] | None = None) -> Walk:
    """``steps`` random moves from a random free cell; with ``kidnap=k`` the robot is carried, after
    move k − 1, to another random free cell (a reset the filters are not told of) and moves on.

    ``policy="open"`` picks each move uniformly among those its rangefinders see open (a robot
    exploring, which a perfect maze's dead ends would otherwise hold for many moves); ``"uniform"``
    picks any of the four, walls included. ``choose(t, obs, info) -> move`` picks instead of the
    policy (an active walk: the moves a planner chooses from what the robot has seen); it is
    called at every move but a kidnap's, and given the observation and info of the last step."""
    if policy not in WALKS:
        raise ValueError(f"policy must be one of {', '.join(WALKS)}, got {policy!r}")
    if steps < 0:  # steps = 0 is the start alone, a walk of one pose
        raise ValueError(f"steps must be >= 0, got {steps}")
    env = env if env is not None else setup.env
    lay = setup.lay
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed, options={"start": lay.free_cells[int(rng.integers(lay.n_free))]})
    poses, ranges, cells, actions = [obs[[0, 1, 4]]], [obs[5:]], [lay.cell_index(info["cell"])], []
    for t in range(steps):
        if kidnap is not None and t + 1 == kidnap:
            here = info["cell"]
            others = [c for c in lay.free_cells if abs(c[0] - here[0]) + abs(c[1] - here[1]) > 2]
            obs, info = env.reset(options={"start": others[int(rng.integers(len(others)))]})
            a = 0  # the kidnap replaces this step's move; the filters are told "stay"
        else:
            if choose is not None:
                a = int(choose(t, obs, info))
            else:
                moves = open_moves(obs, lay.cell_size) if policy == "open" else []
                a = int(moves[int(rng.integers(len(moves)))]) if moves else int(rng.integers(1, 5))
            obs, _, _, _, info = env.step(a)
        actions.append(a)
        poses.append(obs[[0, 1, 4]])
        ranges.append(obs[5:])
        cells.append(lay.cell_index(info["cell"]))
    return Walk(np.array(poses), np.array(actions, dtype=np.int64), np.array(ranges), np.array(cells), kidnap,
                lay.cell_size)
