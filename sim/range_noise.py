"""The beam model of a rangefinder's errors (Thrun, Burgard & Fox, *Probabilistic Robotics*, ch. 6).

MuJoCo's rangefinders return the exact distance ``z*`` to the first geom along the ray; a
real one errs four ways, mixed with probabilities that sum to one::

    hit     z ~ N(z*, σ_hit²), clipped to [0, z_max]          probability 1 − p_short − p_max − p_rand
    short   z ~ Exp(λ_short) truncated to [0, z*]              p_short   (something unexpected in the way)
    max     z = z_max                                          p_max     (no echo)
    rand    z ~ U[0, z_max)                                    p_rand

Example::

    noise = BeamNoise(sigma_hit=0.05, p_short=0.05, p_max=0.02, p_rand=0.02, z_max=15.0)
    z = noise.sample(exact_ranges, rng)          # rng: the env's numpy Generator
    noise.logpdf(z, expected_ranges)             # log p(z | z*), elementwise

``logpdf`` is a density on [0, z_max) plus a point mass ``p_max`` at ``z_max``: the readings
it is given are those :meth:`sample` makes.
"""

from __future__ import annotations

import math

import numpy as np

_LOG_2PI = math.log(2.0 * math.pi)


class BeamNoise:
    """The four-part beam model above; ``sigma_hit = 0`` and all ``p = 0`` is exact readings."""

    def __init__(self, *, sigma_hit: float = 0.0, p_short: float = 0.0, lambda_short: float = 1.0,
                 p_max: float = 0.0, p_rand: float = 0.0, z_max: float = 10.0):
        for name, v, lo, hi in (("sigma_hit", sigma_hit, 0.0, math.inf), ("p_short", p_short, 0.0, 1.0),
                                ("p_max", p_max, 0.0, 1.0), ("p_rand", p_rand, 0.0, 1.0)):
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and lo <= v <= hi and math.isfinite(v)):
                raise ValueError(f"range noise {name} must be a number in [{lo}, {hi}], got {v!r}")
        if not (isinstance(lambda_short, (int, float)) and lambda_short > 0 and math.isfinite(lambda_short)):
            raise ValueError(f"range noise lambda_short must be a number > 0, got {lambda_short!r}")
        if p_short + p_max + p_rand > 1.0 + 1e-12:
            raise ValueError(f"range noise p_short + p_max + p_rand must be <= 1, got {p_short + p_max + p_rand:g}")
        if not (z_max > 0 and math.isfinite(z_max)):
            raise ValueError(f"z_max must be a positive number, got {z_max!r}")
        self.sigma_hit, self.p_short, self.lambda_short = float(sigma_hit), float(p_short), float(lambda_short)
        self.p_max, self.p_rand, self.z_max = float(p_max), float(p_rand), float(z_max)
        # weights that sum to one can leave -6e-17 here (0.8 + 0.2): no hits, not a negative share
        self.p_hit = max(0.0, 1.0 - self.p_short - self.p_max - self.p_rand)

    @property
    def exact(self) -> bool:
        return self.sigma_hit == 0.0 and self.p_hit == 1.0

    def sample(self, z_true: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy readings of the exact ranges ``z_true`` (any shape), drawn with ``rng``."""
        z_true = np.asarray(z_true, dtype=np.float64)
        if self.exact:
            return z_true.copy()
        u = rng.random(z_true.shape)
        hit = np.clip(z_true + self.sigma_hit * rng.standard_normal(z_true.shape), 0.0, self.z_max)
        # truncated exponential on [0, z*] by inversion: z = −ln(1 − v (1 − e^{−λ z*})) / λ
        v = rng.random(z_true.shape)
        short = -np.log1p(-v * -np.expm1(-self.lambda_short * z_true)) / self.lambda_short
        rand = self.z_max * rng.random(z_true.shape)
        out = hit
        c1 = self.p_short
        c2 = c1 + self.p_max
        c3 = c2 + self.p_rand
        out = np.where(u < c1, short, out)
        out = np.where((u >= c1) & (u < c2), self.z_max, out)
        return np.where((u >= c2) & (u < c3), rand, out)

    def logpdf(self, z: np.ndarray, z_true: np.ndarray) -> np.ndarray:
        """log p(z | z*) elementwise (broadcasting): the mixture's density on [0, z_max), and the
        point mass p_max (plus the hits clipped there) at z = z_max."""
        z, zt = np.broadcast_arrays(np.asarray(z, dtype=np.float64), np.asarray(z_true, dtype=np.float64))
        at_max = z >= self.z_max
        dens = np.zeros(z.shape)
        if self.p_hit:
            if self.sigma_hit > 0:
                g = np.exp(-0.5 * ((z - zt) / self.sigma_hit) ** 2 - 0.5 * _LOG_2PI) / self.sigma_hit
                dens += self.p_hit * g
            else:
                dens += np.where(z == zt, np.inf, 0.0)
        if self.p_short:
            lam = self.lambda_short
            norm = -np.expm1(-lam * zt)
            with np.errstate(divide="ignore", invalid="ignore"):
                short = np.where((z <= zt) & (norm > 0), lam * np.exp(-lam * z) / norm, 0.0)
            dens += self.p_short * short
        if self.p_rand:
            dens += self.p_rand / self.z_max
        with np.errstate(divide="ignore"):
            out = np.array(np.log(dens))  # dens is float64: an array, writable even when 0-d
            if at_max.any():  # the point mass: no echo, or a hit clipped to z_max (rare: only there)
                zt_max = zt[at_max]
                # exact hits (sigma_hit = 0) reach z_max only from an expected range at or beyond it
                hits = _normal_sf(self.z_max, zt_max, self.sigma_hit) if self.sigma_hit else zt_max >= self.z_max
                out[at_max] = np.log(self.p_max + self.p_hit * hits)
        return out


def _normal_sf(x: float, mu: np.ndarray, sigma: float) -> np.ndarray:
    """P(N(mu, sigma²) >= x): the hits that clipping puts at z_max."""
    from math import sqrt

    from scipy.special import erfc
    return 0.5 * erfc((x - mu) / (sigma * sqrt(2.0)))
