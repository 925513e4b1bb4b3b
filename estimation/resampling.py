"""Resampling schemes for particle filters.

Every scheme has the same signature::

    A = scheme(W, rng, M=None)

``W`` are normalised weights (N,), ``rng`` a ``numpy.random.Generator`` (no global
random state), ``M`` the number of draws (default N); ``A`` are the ancestor
indices (M,), sorted. All four are unbiased: E[#copies of i] = M·W_i.

- :func:`multinomial` — M independent draws from W;
- :func:`stratified` — one uniform in each of the M strata [k/M, (k+1)/M);
- :func:`systematic` — one uniform shifted through all strata (lowest variance in practice, O(N));
- :func:`residual` — floor(M·W_i) copies deterministically, the remaining R draws multinomially
  from the residuals (M·W_i − floor(M·W_i)) / R. (filterpy's ``residual_resample`` scales the
  residuals wrongly, its issue #290; this one is checked for unbiasedness in the tests.)

Example::

    from estimation.resampling import systematic
    A = systematic(W, rng); particles = particles[A]
"""

from __future__ import annotations

import numpy as np


def _cdf(W: np.ndarray) -> np.ndarray:
    c = np.cumsum(W)
    c /= c[-1]  # exact 1 at the end: no draw can fall past the last particle
    return c


def _check(W: np.ndarray, M: int | None) -> int:
    if W.ndim != 1 or W.size < 1:
        raise ValueError(f"weights must be a non-empty 1-D array, got shape {W.shape}")
    M = W.size if M is None else int(M)
    if M < 1:
        raise ValueError(f"M must be >= 1, got {M}")
    return M


def multinomial(W: np.ndarray, rng: np.random.Generator, M: int | None = None) -> np.ndarray:
    """M i.i.d. draws from the categorical distribution W."""
    M = _check(W, M)
    return np.sort(np.searchsorted(_cdf(W), rng.random(M), side="right"))


def stratified(W: np.ndarray, rng: np.random.Generator, M: int | None = None) -> np.ndarray:
    """u_k = (k + U_k) / M with independent U_k ~ U[0, 1)."""
    M = _check(W, M)
    u = (np.arange(M) + rng.random(M)) / M
    return np.searchsorted(_cdf(W), u, side="right")


def systematic(W: np.ndarray, rng: np.random.Generator, M: int | None = None) -> np.ndarray:
    """u_k = (k + U) / M with a single U ~ U[0, 1).

    Particle i gets as many copies as there are k with c_{i-1} ≤ u_k < c_i, i.e.
    ceil(M·c_i − U) − ceil(M·c_{i−1} − U): counted in O(N), no search.
    """
    M = _check(W, M)
    # the cdf rises to exactly 1, so M·c_i − U lies in (−1, M]: its ceiling is already a count in [0, M]
    n_below = np.ceil(M * _cdf(W) - rng.random())
    counts = np.diff(n_below, prepend=0.0).astype(np.intp)
    return np.repeat(np.arange(W.size), counts)


def residual(W: np.ndarray, rng: np.random.Generator, M: int | None = None) -> np.ndarray:
    """floor(M·W_i) copies of each i, then R = M − Σ floor draws from the normalised residuals."""
    M = _check(W, M)
    scaled = M * (W / W.sum())
    counts = np.floor(scaled).astype(np.intp)
    R = M - int(counts.sum())
    if R > 0:
        extra = np.searchsorted(_cdf(scaled - counts), rng.random(R), side="right")
        counts += np.bincount(extra, minlength=W.size)
    return np.repeat(np.arange(W.size), counts)


SCHEMES = {"multinomial": multinomial, "stratified": stratified, "systematic": systematic, "residual": residual}


def get_scheme(name: str):
    """A scheme by name (``ValueError`` naming the known ones)."""
    if name not in SCHEMES:
        raise ValueError(f"resample must be one of {sorted(SCHEMES)}, got {name!r}")
    return SCHEMES[name]
