"""filterpy's Kalman filters set up for the cart — used as they are, not rewritten.

- :func:`kalman` — ``filterpy.kalman.KalmanFilter`` with the exact linear cart model;
- :func:`extended` — ``ExtendedKalmanFilter``: the same prediction, the sensor linearised by its Jacobian;
- :func:`unscented` — ``UnscentedKalmanFilter`` with Merwe's scaled sigma points.

Each returns a :class:`Baseline`, with the same step interface as the particle-filter
adapter in :mod:`estimation.compare`: ``step(u, z)`` runs predict then update and
returns the step's log-likelihood and NIS, computed here from the innovation ``y``
and its covariance ``S`` (filterpy's ``log_likelihood`` property is computed lazily with
scipy on every read, about 70 µs each).
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter

from .cart import LinearCart

_LOG_2PI = math.log(2 * math.pi)


def innovation_stats(y: np.ndarray, S: np.ndarray) -> tuple[float, float]:
    """``(log N(y; 0, S), yᵀ S⁻¹ y)`` for innovation ``y`` and covariance ``S``."""
    y = np.ravel(y)
    if y.size == 1:  # the cart's sensors: scalar arithmetic, no linear algebra
        v, s = float(y[0]), float(np.ravel(S)[0])
        nis = v * v / s
        return -0.5 * (nis + math.log(s) + _LOG_2PI), nis
    S = np.atleast_2d(S)
    sol = np.linalg.solve(S, y)
    nis = float(y @ sol)
    _, logdet = np.linalg.slogdet(S)
    return -0.5 * (nis + logdet + y.size * _LOG_2PI), nis


class Baseline:
    """A filterpy filter behind ``step(u, z) -> (loglik, nis)``, with ``x`` and ``P``."""

    def __init__(self, name: str, kf, predict, update):
        self.name, self.kf, self._predict, self._update = name, kf, predict, update

    @property
    def x(self) -> np.ndarray:
        return np.ravel(self.kf.x)

    @property
    def P(self) -> np.ndarray:
        return self.kf.P

    def step(self, u: float, z: np.ndarray) -> tuple[float, float]:
        self._predict(u)
        self._update(z)
        return innovation_stats(self.kf.y, self.kf.S)


def kalman(lin: LinearCart, sensor, Q: np.ndarray, x0: np.ndarray, P0: np.ndarray) -> Baseline:
    """Linear KF; the sensor must be linear (its ``H`` is taken at x0)."""
    kf = KalmanFilter(dim_x=2, dim_z=sensor.dim_z, dim_u=1)
    kf.F, kf.B, kf.Q = lin.F.copy(), lin.G.reshape(2, 1), Q.copy()
    kf.H, kf.R = sensor.H(x0), sensor.R.copy()
    kf.x, kf.P = np.array(x0, dtype=float), np.array(P0, dtype=float)
    return Baseline("KF", kf, lambda u: kf.predict(u=np.array([u])), kf.update)


def extended(lin: LinearCart, sensor, Q: np.ndarray, x0: np.ndarray, P0: np.ndarray) -> Baseline:
    """EKF: linear prediction, measurement linearised with ``sensor.H`` at the prior mean."""
    kf = ExtendedKalmanFilter(dim_x=2, dim_z=sensor.dim_z, dim_u=1)
    kf.F, kf.B, kf.Q, kf.R = lin.F.copy(), lin.G.reshape(2, 1), Q.copy(), sensor.R.copy()
    kf.x, kf.P = np.array(x0, dtype=float), np.array(P0, dtype=float)
    return Baseline("EKF", kf, lambda u: kf.predict(u=np.array([u])),
                    lambda z: kf.update(z, HJacobian=sensor.H, Hx=sensor.h))


def unscented(lin: LinearCart, sensor, Q: np.ndarray, x0: np.ndarray, P0: np.ndarray, *,
              alpha: float = 0.5, beta: float = 2.0, kappa: float = 1.0) -> Baseline:
    """UKF with Merwe's scaled sigma points (α, β, κ)."""
    F, G = lin.F, lin.G
    points = MerweScaledSigmaPoints(2, alpha=alpha, beta=beta, kappa=kappa)
    kf = UnscentedKalmanFilter(dim_x=2, dim_z=sensor.dim_z, dt=lin.dt, points=points,
                               fx=lambda x, dt, u=0.0: F @ x + G * u, hx=sensor.h)
    kf.Q, kf.R = Q.copy(), sensor.R.copy()
    kf.x, kf.P = np.array(x0, dtype=float), np.array(P0, dtype=float)
    return Baseline("UKF", kf, lambda u: kf.predict(u=u), kf.update)


BASELINES = {"kf": kalman, "ekf": extended, "ukf": unscented}
