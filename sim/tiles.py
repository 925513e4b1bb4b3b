"""Tile coding: several offset grids over a continuous observation, each point active in one tile
of each (Sutton & Barto, *Reinforcement Learning*, §9.5.4).

A :class:`TileCoder` has ``n_tilings`` grids of ``tiles[d]`` tiles across ``[low[d], high[d]]``
per dimension. Tiling t is displaced by t · (1, 3, 5, …)[d] / n_tilings of a tile in dimension
d — the asymmetric offsets the book recommends over a uniform diagonal shift — so each grid
has one more tile per dimension to cover the shifted range (a wrapping dimension, an angle,
has none: its tiles go round). The active tile of tiling t for a point x is::

    c_d = floor((x_d − low_d) / (high_d − low_d) · tiles_d + t · (2d + 1) / n_tilings)

and its feature index t · Π(tiles_d + 1) + ravel(c); points are clipped to the bounds first.
Two points share a tiling's tile in proportion to their closeness along each dimension.
With ``hash_size`` the indices go through an index-hash table: each new tile gets the next
free index until ``hash_size`` are taken, then tiles share indices by hash, and the
collisions are counted (with a warning at the first).

:class:`TileObservation` is the wrapper that hands any agent the active indices as the
observation. Example::

    >>> import gymnasium as gym
    >>> from sim.tiles import TileCoder, TileObservation
    >>> env = TileObservation(gym.make("MountainCar-v0"), tiles=(8, 8), n_tilings=8)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, env.coder.n_features
    ((8,), 648)
"""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .discretize import CART_VELOCITIES, cart_view


class TileCoder:
    """``coder(x)`` → the ``n_tilings`` active feature indices of a point (see the module docstring);
    ``x`` of shape ``(d,)`` gives ``(n_tilings,)``, a batch ``(B, d)`` gives ``(B, n_tilings)``."""

    def __init__(self, low, high, tiles, n_tilings: int = 8, *, wrap=None, hash_size: int | None = None):
        low = np.atleast_1d(np.asarray(low, dtype=np.float64))
        high = np.atleast_1d(np.asarray(high, dtype=np.float64))
        tiles = np.atleast_1d(np.asarray(tiles))
        d = len(low)
        if low.shape != high.shape or tiles.shape != (d,) or low.ndim != 1 or d < 1:
            raise ValueError(f"low, high and tiles must be 1-D of one length (the dimensions), got {low.shape}, "
                             f"{high.shape} and {tiles.shape}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError(f"tile coding needs finite bounds, got low {low.tolist()}, high {high.tolist()}")
        bad = np.nonzero(low >= high)[0]
        if len(bad):
            i = int(bad[0])
            raise ValueError(f"bounds of dimension {i}: low {low[i]} must be < high {high[i]}")
        if not all(float(t).is_integer() and t >= 1 for t in tiles):
            raise ValueError(f"tiles must be integers >= 1 per dimension, got {tiles.tolist()}")
        if not (isinstance(n_tilings, (int, np.integer)) and n_tilings >= 1 and n_tilings & (n_tilings - 1) == 0):
            raise ValueError(f"n_tilings must be a power of 2 (1, 2, 4, 8, …), got {n_tilings!r}")
        if n_tilings < 4 * d and n_tilings > 1:
            warnings.warn(f"{n_tilings} tilings for {d} dimensions: the book advises at least 4 x the "
                          "dimensions, and a power of 2", stacklevel=2)
        wrap = np.zeros(d, dtype=bool) if wrap is None else np.broadcast_to(np.asarray(wrap, dtype=bool), (d,)).copy()
        self.low, self.high, self.tiles = low, high, tiles.astype(np.int64)
        self.n_tilings, self.dims, self.wrap = int(n_tilings), d, wrap
        self.scale = self.tiles / (high - low)
        # displacement of tiling t in tile units: t (2d + 1) / n, wrapped into [0, 1) (a shift of a
        # whole tile is no shift)
        disp = 2 * np.arange(d) + 1
        self.offsets = (np.arange(self.n_tilings)[:, None] * disp[None, :] / self.n_tilings) % 1.0  # (n, d)
        self.per_dim = np.where(wrap, self.tiles, self.tiles + 1)  # tiles per dimension of one tiling
        self.per_tiling = int(np.prod(self.per_dim))
        self.strides = np.concatenate([np.cumprod(self.per_dim[::-1])[::-1][1:], [1]]).astype(np.int64)
        self.raw_features = self.n_tilings * self.per_tiling
        if hash_size is not None and not (isinstance(hash_size, (int, np.integer)) and hash_size >= 1):
            raise ValueError(f"hash_size must be an integer >= 1, got {hash_size!r}")
        self.hash_size = None if hash_size is None else int(hash_size)
        self._table: dict[int, int] = {}
        self.collisions = 0  # lookups of a new tile that found the table full and shared an index
        self._warned = False

    @property
    def n_features(self) -> int:
        return self.raw_features if self.hash_size is None else self.hash_size

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        single = x.ndim == 1
        X = x[None] if single else x
        if X.ndim != 2 or X.shape[1] != self.dims:
            raise ValueError(f"the tile coder has {self.dims} dimensions; got an observation of shape {x.shape}")
        if not np.all(np.isfinite(X)):
            raise ValueError("tile coding needs finite observations")
        s = (np.where(self.wrap, X, np.clip(X, self.low, self.high)) - self.low) * self.scale  # (B, d) in tiles
        c = np.floor(s[:, None, :] + self.offsets[None, :, :]).astype(np.int64)  # (B, n, d)
        c = np.where(self.wrap, c % self.tiles, c)
        flat = (c @ self.strides) + np.arange(self.n_tilings) * self.per_tiling  # (B, n)
        if self.hash_size is not None:
            flat = self._hashed(flat)
        return flat[0] if single else flat

    def _hashed(self, flat: np.ndarray) -> np.ndarray:
        """Each raw tile index through the index-hash table (see the module docstring)."""
        keys, inverse = np.unique(flat, return_inverse=True)
        out = np.empty(len(keys), dtype=np.int64)
        table = self._table
        for i, k in enumerate(keys.tolist()):
            j = table.get(k)
            if j is None:
                if len(table) < self.hash_size:
                    j = table[k] = len(table)
                else:  # full: share an index, and count it
                    j = hash(k) % self.hash_size
                    self.collisions += 1
                    if not self._warned:
                        self._warned = True
                        warnings.warn(f"the tile coder's hash table is full ({self.hash_size} tiles): new tiles "
                                      "now share indices (coder.collisions counts them)", stacklevel=3)
            out[i] = j
        return out[inverse].reshape(flat.shape)

    def spec(self) -> dict:
        """What rebuilds this coder (for an agent file)."""
        return {"type": "tiles", "low": self.low.tolist(), "high": self.high.tolist(), "tiles": self.tiles.tolist(),
                "n_tilings": self.n_tilings, "wrap": self.wrap.tolist(), "hash_size": self.hash_size}


class TileObservation(gym.ObservationWrapper):
    """Changes the observation to its ``n_tilings`` active tile indices (``MultiDiscrete``, each
    index in ``[0, n_features)``), from a :class:`TileCoder` over ``dims`` of a ``Box`` observation
    (all by default) between ``low`` and ``high`` (default: the space's own bounds, which must then
    be finite). Rewards, termination and ``info`` pass through unchanged.

    Example::

        >>> env = TileObservation(gym.make("MountainCar-v0"), tiles=(8, 8), n_tilings=8)
        >>> env.observation_space
        MultiDiscrete([648 648 648 648 648 648 648 648])
    """

    def __init__(self, env: gym.Env, *, tiles, n_tilings: int = 8, dims=None, low=None, high=None, wrap=None,
                 hash_size: int | None = None):
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Box) or len(space.shape) != 1:
            raise ValueError(f"tile coding needs a 1-D Box observation, got {space}")
        dims = list(range(space.shape[0])) if dims is None else [int(i) for i in dims]
        if any(not 0 <= i < space.shape[0] for i in dims):
            raise ValueError(f"dims {dims}: the observation has {space.shape[0]} dimensions")
        low = space.low[dims] if low is None else np.asarray(low, dtype=np.float64)
        high = space.high[dims] if high is None else np.asarray(high, dtype=np.float64)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError(f"the observation's bounds over dims {dims} are not finite ({low.tolist()}, "
                             f"{high.tolist()}): give low and high")
        tiles = np.broadcast_to(np.asarray(tiles), (len(dims),))
        self.dims = dims
        self.coder = TileCoder(low, high, tiles, n_tilings, wrap=wrap, hash_size=hash_size)
        self.observation_space = spaces.MultiDiscrete(np.full(n_tilings, self.coder.n_features, dtype=np.int64))
        self.discretizer_spec = {**self.coder.spec(), "dims": dims}

    def observation(self, observation):
        return self.coder(np.asarray(observation, dtype=np.float64)[self.dims])


def tiles_for(env: gym.Env, spec: str, n_tilings: int, hash_size: int | None = None) -> gym.Env:
    """``tiles:8x8`` (tiles per dimension) around the testbed's and gymnasium's continuous worlds:
    MountainCar (position, velocity), Cart-v0 (tracking error, velocity: as the binning sees
    them), Maze-v0 (its continuous pose x, y, yaw, the yaw wrapping). Its ``discretizer_spec``
    rebuilds it (:func:`sim.discretize.discretize`).

    On Cart-v0 only, ``tiles:AxB:relative`` codes the velocity relative to the target's,
    ``v − v_target``, over the same ±3 m/s instead of the cart's own ``v`` (``tiles:AxB:cart``
    is the default view; :func:`sim.discretize.cart_view`); nothing else changes."""
    out = _tiles_for(env, spec, n_tilings, hash_size)
    out.discretizer_spec = {"type": "tiles", "features": spec, "n_tilings": n_tilings, "hash_size": hash_size}
    return out


def _tiles_for(env: gym.Env, spec: str, n_tilings: int, hash_size: int | None) -> gym.Env:
    if not spec.startswith("tiles:"):
        raise ValueError(f"features must be tiles:AxB…, got {spec!r}")
    shape, colon, view = spec[len("tiles:"):].partition(":")
    try:
        tiles = [int(t) for t in shape.split("x")]
    except ValueError:
        raise ValueError(f"features {spec!r}: the tiles per dimension must be integers, as in tiles:8x8") from None
    env_id = env.spec.id if env.spec else ""
    if colon and env_id != "testbed/Cart-v0":
        raise ValueError(f"features {spec}: a view after the tiles (:{view}) is testbed/Cart-v0's only, "
                         f"not {env_id or 'the env'}'s")
    if env_id == "testbed/Cart-v0":  # the binning's view and its five force levels (sim.discretize.cart_discretizer)
        from gymnasium.wrappers import DiscretizeAction, TransformObservation
        if colon and view not in CART_VELOCITIES:
            raise ValueError(f"features {spec}: the view after the tiles must be one of "
                             f"{', '.join(CART_VELOCITIES)}, got {view!r}")
        err = TransformObservation(env, cart_view(view or "cart"),
                                   spaces.Box(np.array([-1.0, -3.0]), np.array([1.0, 3.0]), dtype=np.float64))
        _need(tiles, 2, spec, "the tracking error and the velocity")
        return DiscretizeAction(TileObservation(err, tiles=tiles, n_tilings=n_tilings, hash_size=hash_size), bins=5)
    if env_id == "testbed/Maze-v0":
        lay = env.unwrapped.layout
        s = lay.cell_size
        _need(tiles, 3, spec, "x, y and yaw")
        return TileObservation(env, tiles=tiles, n_tilings=n_tilings, dims=[0, 1, 4], low=[0.0, 0.0, -math.pi],
                               high=[lay.cols * s, lay.rows * s, math.pi], wrap=[False, False, True],
                               hash_size=hash_size)
    if not isinstance(env.observation_space, spaces.Box) or len(env.observation_space.shape) != 1:
        raise ValueError(f"features {spec}: tile coding needs a 1-D Box observation, {env_id or 'the env'} has "
                         f"{env.observation_space}")
    _need(tiles, env.observation_space.shape[0], spec, "the observation's dimensions")
    return TileObservation(env, tiles=tiles, n_tilings=n_tilings, hash_size=hash_size)


def _need(tiles, d: int, spec: str, what: str) -> None:
    if len(tiles) != d:
        raise ValueError(f"features {spec}: {len(tiles)} dimensions of tiles, the world has {d} ({what})")
