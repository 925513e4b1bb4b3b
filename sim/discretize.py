"""Discretisers: wrappers that turn the testbed's ``Box`` worlds into ``Discrete`` ones for tabular agents.

One wrapper per concern, built on gymnasium's own ``DiscretizeObservation`` and
``DiscretizeAction`` where they fit:

- :func:`box_bins` — uniform bins over chosen observation dimensions between
  explicit bounds, values outside clipped into the end bins;
- :class:`MazeCells` — the maze robot's cell index (optionally × a heading bin);
- :func:`cart_discretizer` — a few force levels, binned tracking error and velocity (the
  cart's own or, :func:`cart_view`, relative to the target's).

Each discretised env carries ``discretizer_spec``, a JSON-able dict that
:func:`discretize` turns back into the same wrapper stack (saved with Q-tables).

Example::

    import gymnasium as gym, sim
    from sim.discretize import MazeCells
    env = MazeCells(gym.make("testbed/Maze-v0", layout="grid3x3"))
    env.observation_space        # Discrete(8)
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import DiscretizeAction, DiscretizeObservation, TransformObservation


def box_bins(env: gym.Env, bins: int | list[int], low: list[float], high: list[float],
             dims: list[int] | None = None) -> gym.Env:
    """``Discrete`` observations: ``bins`` uniform bins per dimension of ``dims`` over ``[low, high]``.

    Changes only the observation: the chosen dimensions are selected, clipped into
    ``[low, high]`` (so out-of-range values land in the end bins), and flattened to one
    index by gymnasium's ``DiscretizeObservation`` (row-major over ``dims``). Actions,
    rewards, ``terminated``/``truncated`` and ``info`` pass through unchanged.

    Example — the maze robot's position on a 3 × 3 grid of bins::

        >>> import gymnasium as gym, sim
        >>> env = box_bins(gym.make("testbed/Maze-v0", layout="grid3x3"), bins=3, low=[0, 0], high=[3, 3],
        ...                dims=[0, 1])
        >>> env.observation_space
        Discrete(9)
        >>> env.reset(seed=0)[0]            # x = 0.5, y = 2.5: bin (0, 2)
        2
    """
    box = env.observation_space
    if not isinstance(box, spaces.Box):
        raise ValueError(f"box_bins needs a Box observation space, got {box}")
    dims = list(range(box.shape[0])) if dims is None else [int(i) for i in dims]
    if not dims:
        raise ValueError("dims must name at least one observation dimension, got none")
    low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
    if not (low.shape == high.shape == (len(dims),)):
        raise ValueError(f"low and high must have one bound per dimension of dims ({len(dims)}), "
                         f"got {low.shape} and {high.shape}")
    counts = [bins] * len(dims) if isinstance(bins, int) else list(bins)
    if len(counts) != len(dims) or any(int(b) < 1 for b in counts):  # gymnasium takes -1 as one bin
        raise ValueError(f"bins must be an integer >= 1 or one such per dimension of dims ({len(dims)}), got {bins!r}")
    bad = [i for i in dims if not 0 <= i < box.shape[0]]
    if bad:
        raise ValueError(f"dims {bad} out of range [0, {box.shape[0] - 1}]")
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(high > low)):
        raise ValueError(f"bounds must be finite with high > low, got low={low.tolist()} high={high.tolist()}")
    selected = spaces.Box(low, high, dtype=np.float64)
    # float64 whatever the env's dtype: the bounds are float64 arrays, and np.clip promotes to them
    clipped = TransformObservation(env, lambda o: np.clip(np.asarray(o)[dims], low, high), selected)
    out = DiscretizeObservation(clipped, bins=bins if isinstance(bins, int) else tuple(int(b) for b in bins))
    out.discretizer_spec = {"type": "box_bins", "bins": bins, "low": low.tolist(), "high": high.tolist(), "dims": dims}
    return out


class MazeCells(gym.ObservationWrapper):
    """Observation → the robot's cell index in the layout's free cells (× a heading bin).

    With ``headings=h`` the yaw is cut into ``h`` bins centred on east, north, …
    and the state is ``cell * h + heading_bin``. Only the observation changes;
    rewards, termination and ``info`` pass through.
    """

    def __init__(self, env: gym.Env, headings: int = 1):
        super().__init__(env)
        if headings < 1:
            raise ValueError(f"headings must be >= 1, got {headings}")
        self.layout = env.unwrapped.layout
        self.headings = int(headings)
        self.observation_space = spaces.Discrete(self.layout.n_free * self.headings)
        self.discretizer_spec = {"type": "maze_cells", "headings": self.headings}

    def observation(self, obs):
        cell = self.layout.world_to_cell(obs[0], obs[1])
        index = self.layout.cell_index(cell)
        if self.headings == 1:
            return index
        width = 2 * math.pi / self.headings
        # a yaw a hair clockwise of the first bin's edge wraps to a hair under 2π, which rounds up to 2π:
        # it lies in the last bin, not in bin `headings` (the next cell's first)
        turn = int(((obs[4] + width / 2) % (2 * math.pi)) // width)
        return index * self.headings + min(turn, self.headings - 1)


#: what the cart's velocity dimension can be: its own ``v`` (the default) or ``v − v_target``
CART_VELOCITIES = ("cart", "relative")


def cart_view(velocity: str = "cart"):
    """The cart's 2-D view of its observation ``[x, v, x_target, v_target]``: ``(x − x_target, v)``
    with ``velocity="cart"`` (the default), ``(x − x_target, v − v_target)`` with ``"relative"``
    (the error's own rate, which the cart's velocity alone leaves hidden: the target's phase)."""
    if velocity not in CART_VELOCITIES:
        raise ValueError(f"velocity must be one of {', '.join(CART_VELOCITIES)}, got {velocity!r}")
    if velocity == "relative":
        return lambda o: np.array([o[0] - o[2], o[1] - o[3]])
    return lambda o: np.array([o[0] - o[2], o[1]])


def cart_discretizer(env: gym.Env, force_levels: int = 5, error_bins: int = 9, velocity_bins: int = 9,
                     error_range: float = 1.0, velocity_range: float = 3.0, velocity: str = "cart") -> gym.Env:
    """The cart with ``force_levels`` discrete forces and binned tracking error and velocity.

    Changes the action: ``Discrete(force_levels)``, each level the centre of one of
    ``force_levels`` equal slices of the motor's range (gymnasium's ``DiscretizeAction``;
    with an odd count the middle level is zero force). Changes the observation: the state
    is the bin of ``(x − x_target, v)``, ``error_bins × velocity_bins`` uniform bins over
    ``±error_range`` and ``±velocity_range``, clipped at the ends. With ``velocity="relative"``
    the second dimension is ``v − v_target`` instead of ``v`` (:func:`cart_view`; same bins and
    range); the spec then records ``"velocity": "relative"`` (the default leaves it out). Rewards
    and ``info`` (truth, noisy measurement) pass through.

    Example::

        >>> import gymnasium as gym, sim
        >>> env = cart_discretizer(gym.make("testbed/Cart-v0"), force_levels=5)
        >>> env.action_space, env.observation_space
        (Discrete(5), Discrete(81))
    """
    if force_levels < 2:
        raise ValueError(f"force_levels must be >= 2, got {force_levels}")
    for name, v in (("error_bins", error_bins), ("velocity_bins", velocity_bins)):
        if v < 1:
            raise ValueError(f"{name} must be >= 1, got {v}")
    for name, v in (("error_range", error_range), ("velocity_range", velocity_range)):
        if not (v > 0 and math.isfinite(v)):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    err = TransformObservation(
        env, cart_view(velocity),
        spaces.Box(np.array([-math.inf, -math.inf]), np.array([math.inf, math.inf]), dtype=np.float64))
    out = box_bins(err, [error_bins, velocity_bins], [-error_range, -velocity_range], [error_range, velocity_range])
    out = DiscretizeAction(out, bins=force_levels)
    out.discretizer_spec = {"type": "cart", "force_levels": force_levels, "error_bins": error_bins,
                            "velocity_bins": velocity_bins, "error_range": error_range,
                            "velocity_range": velocity_range}
    if velocity != "cart":
        out.discretizer_spec["velocity"] = velocity
    return out


def discretize(env: gym.Env, spec: dict | None) -> gym.Env:
    """Rebuild the discretiser described by ``spec`` (a ``discretizer_spec``) around ``env``."""
    if not spec:
        return env
    kind = spec.get("type")
    kwargs = {k: v for k, v in spec.items() if k != "type"}
    if kind == "maze_cells":
        return MazeCells(env, **kwargs)
    if kind == "box_bins":
        return box_bins(env, **kwargs)
    if kind == "cart":
        return cart_discretizer(env, **kwargs)
    if kind == "tiles":
        from .tiles import tiles_for
        return tiles_for(env, kwargs["features"], kwargs["n_tilings"], kwargs.get("hash_size"))
    raise ValueError(f"unknown discretiser type {kind!r} (known: maze_cells, box_bins, cart, tiles)")


#: The discretiser a tabular agent gets on each of the testbed's envs when none is chosen.
DEFAULT_DISCRETIZERS = {"testbed/Maze-v0": "maze_cells", "testbed/Cart-v0": "cart"}
#: What each named discretiser needs of the env it wraps.
DISCRETIZER_ENVS = {"maze_cells": ("testbed/Maze-v0",), "cart": ("testbed/Cart-v0",)}
DISCRETIZERS = ("auto", "none", "maze_cells", "cart")


def make_discretizer(env: gym.Env, name: str, env_id: str) -> gym.Env:
    """Wrap ``env`` (made from ``env_id``) in the named discretiser: ``auto`` (the table
    :data:`DEFAULT_DISCRETIZERS`, nothing for envs with discrete spaces), ``none``,
    ``maze_cells`` or ``cart``. ``ValueError`` naming the discretiser and the env when they
    do not fit."""
    if name not in DISCRETIZERS:
        raise ValueError(f"discretizer must be one of {', '.join(DISCRETIZERS)}, got {name!r}")
    if name == "auto":
        name = DEFAULT_DISCRETIZERS.get(env_id, "none")
    if name == "none":
        return env
    if env_id not in DISCRETIZER_ENVS[name]:
        raise ValueError(f"discretizer {name} works on {', '.join(DISCRETIZER_ENVS[name])}, not on {env_id}")
    return MazeCells(env) if name == "maze_cells" else cart_discretizer(env)
