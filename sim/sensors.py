"""Seeded sensor models for the cart (MuJoCo 4 ignores the MJCF ``noise`` attribute).

Each model turns the true state ``[x, v]`` into a noisy reading and knows its
own likelihood, so filters can use the very model that produced the data:

- ``h(states) -> (..., dim_z)``: the noise-free reading;
- ``sample(state, rng) -> (dim_z,)``: one noisy reading, drawn with the caller's ``Generator``;
- ``logpdf(z, states) -> (...)``: log p(z | state), vectorised over a stack of states;
- ``H(state)``: the Jacobian of ``h`` (for the EKF); ``R``: the nominal noise covariance.

Models: :class:`GaussianPosition` (z = x + ε), :class:`OutlierPosition` (the same, with
a share of wild readings), :class:`BeaconRange` (distance to a beacon off the rail).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

_LOG_2PI = math.log(2.0 * math.pi)


def _empty(name: str, value) -> ValueError:
    return ValueError(f"{name} must be a non-empty 1-D array, got shape {np.shape(value)}")


def _check_state(state) -> None:
    if np.size(state) < 1:
        raise ValueError(f"state must hold [x, v], got shape {np.shape(state)}")


class GaussianPosition:
    """z = x + ε, ε ~ N(0, σ²)."""

    dim_z = 1

    def __init__(self, sigma: float = 0.05):
        if not sigma > 0:
            raise ValueError(f"sigma must be > 0, got {sigma!r}")
        self.sigma = float(sigma)
        self.R = np.array([[self.sigma**2]])

    def h(self, states: np.ndarray) -> np.ndarray:
        return np.asarray(states)[..., 0:1]

    def H(self, state: np.ndarray) -> np.ndarray:
        return np.array([[1.0, 0.0]])

    def sample(self, state: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        _check_state(state)
        return np.array((state[0] + self.sigma * rng.standard_normal(),))

    def logpdf(self, z: np.ndarray, states: np.ndarray) -> np.ndarray:
        try:  # free when z holds its reading: this runs on every particle filter update
            z0 = z[0]
        except IndexError:
            raise _empty("z", z) from None
        r = (z0 - np.asarray(states)[..., 0]) / self.sigma
        return -0.5 * (r * r + _LOG_2PI) - math.log(self.sigma)


class OutlierPosition(GaussianPosition):
    """z = x + ε with probability 1 − p, else a wild reading uniform on ``[low, high]``."""

    def __init__(self, sigma: float = 0.05, p_outlier: float = 0.08, low: float = -4.0, high: float = 4.0):
        super().__init__(sigma)
        if not 0.0 <= p_outlier < 1.0:
            raise ValueError(f"p_outlier must be in [0, 1), got {p_outlier!r}")
        if not high > low:
            raise ValueError(f"outlier range must have high > low, got [{low}, {high}]")
        self.p_outlier, self.low, self.high = float(p_outlier), float(low), float(high)

    def sample(self, state: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        _check_state(state)  # before the draw: an outlier would not look at the state
        if rng.random() < self.p_outlier:
            return np.array([rng.uniform(self.low, self.high)])
        return super().sample(state, rng)

    def logpdf(self, z: np.ndarray, states: np.ndarray) -> np.ndarray:
        inlier = math.log1p(-self.p_outlier) + super().logpdf(z, states)
        if self.p_outlier == 0.0:
            return inlier
        outlier = math.log(self.p_outlier) - math.log(self.high - self.low) if self.low <= z[0] <= self.high else -np.inf
        return np.logaddexp(inlier, outlier)


class BeaconRange:
    """z = √((x − b_x)² + b_y²) + ε: the range from a beacon at ``(b_x, b_y)`` beside the rail."""

    dim_z = 1

    def __init__(self, beacon: tuple[float, float] = (0.5, 1.0), sigma: float = 0.05):
        if not sigma > 0:
            raise ValueError(f"sigma must be > 0, got {sigma!r}")
        self.bx, self.by = float(beacon[0]), float(beacon[1])
        self.sigma = float(sigma)
        self.R = np.array([[self.sigma**2]])

    @classmethod
    def from_model(cls, model: mujoco.MjModel, sigma: float = 0.05, site: str = "beacon") -> "BeaconRange":
        """The beacon at the model's ``site`` (its x and its offset y from the rail)."""
        pos = model.site(site).pos
        return cls((float(pos[0]), float(pos[1])), sigma)

    def h(self, states: np.ndarray) -> np.ndarray:
        dx = np.asarray(states)[..., 0:1] - self.bx
        return np.sqrt(dx * dx + self.by * self.by)

    def H(self, state: np.ndarray) -> np.ndarray:
        _check_state(state)
        dx = float(state[0]) - self.bx
        return np.array([[dx / math.hypot(dx, self.by), 0.0]])

    def sample(self, state: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        _check_state(state)  # h of an empty state is empty, and so would the reading be
        return self.h(state) + self.sigma * rng.standard_normal(1)

    def logpdf(self, z: np.ndarray, states: np.ndarray) -> np.ndarray:
        try:
            z0 = z[0]
        except IndexError:
            raise _empty("z", z) from None
        r = (z0 - self.h(states)[..., 0]) / self.sigma
        return -0.5 * (r * r + _LOG_2PI) - math.log(self.sigma)


SENSORS = {"gaussian": GaussianPosition, "outliers": OutlierPosition, "beacon": BeaconRange}


def model_sigma(model: mujoco.MjModel, sensor: str = "position") -> float | None:
    """The ``noise`` attribute of a sensor in the MJCF (MuJoCo stores it but adds no noise)."""
    try:
        noise = float(model.sensor(sensor).noise[0])
    except KeyError:
        return None
    return noise if noise > 0 else None


def make_sensor(name: str, model: mujoco.MjModel | None = None, **kwargs):
    """A sensor model by name: ``gaussian``, ``outliers`` or ``beacon``.

    With ``model``, σ defaults to the MJCF position sensor's ``noise`` attribute (0.05 m in
    ``models/cart.xml``) and the beacon stands at the model's ``beacon`` site.
    """
    if name not in SENSORS:
        raise ValueError(f"sensor must be one of {sorted(SENSORS)}, got {name!r}")
    if model is not None and "sigma" not in kwargs and model_sigma(model) is not None:
        kwargs["sigma"] = model_sigma(model)
    if name == "beacon" and model is not None and "beacon" not in kwargs:
        return BeaconRange.from_model(model, **kwargs)
    return SENSORS[name](**kwargs)
