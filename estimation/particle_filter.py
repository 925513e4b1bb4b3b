"""A vectorised bootstrap (SIR) particle filter, in filterpy's style, with an auxiliary option.

Overview
--------
The state is a cloud of N particles, an ``(N, d)`` array, with log-weights. Each
step the user calls ``predict(u)`` then ``update(z)``::

    predict:  x_i ← f(x_i, u, rng)                            (transition_fn, all particles at once)
    update:   log w_i ← log w_i + log p(z | x_i)             (loglik_fn)
              log p(z | z_1:k−1) ≈ log Σ_i W_i p(z | x_i)     (W the normalised weights before the update)
              resample when ESS = 1 / Σ W_i² < ess_threshold · N

Weights live on the log scale and are normalised with the max trick, so a
measurement that every particle finds wildly unlikely does not make NaN: the
weights still normalise, and if it is *impossible* under every particle
(log-likelihood −inf everywhere) the update is skipped, ``log_likelihood`` is
−inf and the filter goes on.

``update(None)`` skips a missing reading, as filterpy does. With ``lookahead(particles, u, z)``
(a log-guess of how well each particle will explain the next reading), ``update`` runs
Pitt & Shephard's auxiliary particle filter instead: it resamples the previous cloud by
W_i exp(lookahead_i), moves the survivors again and corrects the weights by
p(z | x') / exp(lookahead), keeping the evidence estimate unbiased.

After ``update``: ``x`` (weighted mean), ``P`` (weighted covariance), ``ess``,
``log_likelihood`` and ``total_log_likelihood`` (the particle estimate of the
log marginal likelihood, unbiased on the natural scale). ``x`` and ``P`` are computed when
first read, of the cloud the update weighed (a caller reading ``x`` alone skips P's two
passes). No Python loop runs over particles (numpy, and two loops compiled with numba); all
randomness comes from the filter's ``Generator``.

The genealogy is kept only on request (``track_ancestors=True``, or setting the attribute, as
the smoothers in :mod:`estimation.smoothing` do when attached): then ``ancestors[i]`` = a_i, the
index of particle i's parent in the cloud the previous update left, composed over every
resampling since (the auxiliary filter's first stage, then the ESS rule's). Otherwise
``ancestors`` is None. Turning tracking on after an update still gives that update's ancestors:
the filter keeps references to the resampling indices of the current step whether or not it tracks.

Example::

    import numpy as np
    from estimation import ParticleFilter
    rng = np.random.default_rng(0)
    pf = ParticleFilter(rng.normal(size=(1000, 1)),
                        transition_fn=lambda p, u, rng: p + 0.1 * rng.standard_normal(p.shape),
                        loglik_fn=lambda p, z: -0.5 * ((z[0] - p[:, 0]) / 0.2) ** 2,
                        seed=1)
    pf.predict(); pf.update(np.array([0.3])); pf.x, pf.P
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np

from .resampling import get_scheme, systematic


# Two loops compiled with numba, each one pass over the cloud where numpy takes several. Every
# operation in them is exactly rounded (IEEE +, −, ×, ÷, ceil; the cumulative sum adds in order,
# as numpy's cumsum does), so they give numpy's results bit for bit (tested).
@numba.njit(cache=True, nogil=True)
def _centre(p: np.ndarray, x: np.ndarray, w: np.ndarray, dT: np.ndarray, dwT: np.ndarray) -> None:
    """dT[j, i] = p[i, j] − x[j] and dwT[j, i] = dT[j, i] · w[i]: the covariance's two factors.
    Two dimensions a pass: four output streams keep the memory busy where numpy's three passes
    (one per column, then the product) each wait on it."""
    n, d = p.shape
    for j in range(0, d - 1, 2):
        xa, xb = x[j], x[j + 1]
        for i in range(n):
            a, b, wi = p[i, j] - xa, p[i, j + 1] - xb, w[i]
            dT[j, i], dT[j + 1, i], dwT[j, i], dwT[j + 1, i] = a, b, a * wi, b * wi
    if d % 2:
        j = d - 1
        xj = x[j]
        for i in range(n):
            v = p[i, j] - xj
            dT[j, i], dwT[j, i] = v, v * w[i]


@numba.njit(cache=True, nogil=True)
def _systematic_into(W: np.ndarray, u: float, cdf: np.ndarray, marks: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Systematic resampling's indices into ``idx``: with n_i = ceil(N·c_i − U) the draws below the
    normalised cdf c_i, draw k goes to #{i < N−1 : n_i ≤ k}: a mark at each n_i, then their running
    count (no branch on the data, unlike a merge)."""
    n = W.shape[0]
    s = 0.0
    for i in range(n):
        s += W[i]
        cdf[i] = s
    last = cdf[n - 1]
    marks[:] = 0
    for i in range(n - 1):  # c_i / c_N ≤ 1, so n_i is in [0, N]: a valid mark
        marks[math.ceil(cdf[i] / last * n - u)] += 1
    count = 0
    for k in range(n):
        count += marks[k]
        idx[k] = count
    return idx


class ParticleFilter:
    """Bootstrap particle filter over an ``(N, d)`` particle array (see the module docstring)."""

    def __init__(self, particles: np.ndarray, transition_fn: Callable, loglik_fn: Callable, *,
                 resample: str = "systematic", ess_threshold: float = 0.5, roughening: float = 0.0,
                 seed: int | np.random.Generator | None = None, lookahead: Callable | None = None,
                 track_ancestors: bool = False):
        particles = np.array(particles, dtype=np.float64)
        if particles.ndim == 1:
            particles = particles[:, None]
        if particles.ndim != 2 or particles.shape[0] < 1 or particles.shape[1] < 1:
            raise ValueError(f"particles must be an (N, d) array with N >= 1 and d >= 1, got shape {particles.shape}")
        if not np.all(np.isfinite(particles)):
            raise ValueError("particles must be finite")
        if not (isinstance(ess_threshold, (int, float)) and 0.0 < ess_threshold <= 1.0):
            raise ValueError(f"ess_threshold must be in (0, 1], got {ess_threshold!r}")
        if not (roughening >= 0.0 and math.isfinite(roughening)):
            raise ValueError(f"roughening must be a finite number >= 0, got {roughening!r}")
        if not callable(transition_fn) or not callable(loglik_fn):
            raise ValueError("transition_fn and loglik_fn must be callables")
        self.resample_fn = get_scheme(resample)
        self.resample_name = resample
        self.transition_fn, self.loglik_fn, self.lookahead = transition_fn, loglik_fn, lookahead
        self._prev, self._u = None, None  # the cloud before the last predict, for the auxiliary filter
        self.ess_threshold, self.roughening = float(ess_threshold), float(roughening)
        self.rng = np.random.default_rng(seed)  # a Generator is returned as it is
        self.N, self.dim = particles.shape
        # Work arrays are allocated once: fresh N-sized temporaries each step cost more in page faults
        # than the arithmetic itself at N = 100,000. Attributes are updated in place: copy to keep them.
        self._pool = (np.empty_like(particles), np.empty_like(particles))
        self._dT, self._dwT = np.empty((self.dim, self.N)), np.empty((self.dim, self.N))
        self._lw = np.empty(self.N)
        self._w_spare = np.empty(self.N)  # resampling's uniform weights, while the update's await the estimate
        # systematic resampling's cdf, marks and indices: ~8 N-sized temporaries a resampling otherwise
        self._cdf = np.empty(self.N)
        self._marks = np.empty(self.N + 1, dtype=np.intp)
        self._idx = np.empty(self.N, dtype=np.intp)
        # The resampling indices since the last update, in order (references only: the arrays exist
        # anyway). The ancestors are their composition, made only when read.
        self._lineage: list[np.ndarray] = []
        self._iota: np.ndarray | None = None  # the identity ancestry, allocated once tracking is asked for
        self.track_ancestors = track_ancestors
        self.particles = particles
        self.logw = np.full(self.N, -math.log(self.N))
        self.weights = np.full(self.N, 1.0 / self.N)
        self.ess = float(self.N)
        self.log_likelihood = 0.0
        self.total_log_likelihood = 0.0
        self.resampled = False
        self.n_resamples = 0
        self.steps = 0  # updates so far
        self._defer((self.weights, self.particles))
        self._mean()
        self._cov()

    # -- filterpy-style API ------------------------------------------------------------------
    def predict(self, u=None) -> None:
        """Move every particle one step: ``particles = transition_fn(particles, u, rng)``. ``x`` and
        ``P`` are then the prediction's (computed when first read)."""
        if u is not None and np.asarray(u).dtype.kind in "fc" and not np.all(np.isfinite(u)):
            raise ValueError(f"input u must be finite, got {u!r}")
        if self.lookahead is not None:
            self._prev, self._u = self.particles.copy(), u
        self.particles = self._move(self.particles, u)
        self._defer(None)

    @property
    def track_ancestors(self) -> bool:
        """Whether :attr:`ancestors` is kept (settable; a smoother attached to the filter sets it)."""
        return self._iota is not None

    @track_ancestors.setter
    def track_ancestors(self, on: bool) -> None:
        if on and self._iota is None:
            self._iota = np.arange(self.N)
            self._iota.flags.writeable = False
        elif not on:
            self._iota = None

    @property
    def ancestors(self) -> np.ndarray | None:
        """a_i, the index of particle i's parent in the cloud the previous update left (None unless
        :attr:`track_ancestors`). Read-only and reused by the next resampling: copy it to keep it."""
        if self._iota is None:
            return None
        if not self._lineage:
            return self._iota
        if len(self._lineage) > 1:
            self._lineage = [self._composed()]
        view = self._lineage[0].view()
        view.flags.writeable = False
        return view

    def _composed(self) -> np.ndarray:
        # a(i) through successive resamplings A1, A2, ...: A1[A2[...]], a fresh array (rare: the
        # auxiliary filter's two stages, or resample() called by hand after an update)
        first, *rest = self._lineage
        if not rest:
            return first.copy()
        for b in rest:
            first = first[b]
        return first

    @property
    def x(self) -> np.ndarray:
        """The weighted mean Σ W_i x_i of the cloud: the filtered estimate after ``update`` (of the
        cloud it weighed, before any resampling), the prediction after ``predict``. Computed when
        first read."""
        if self._x is None:
            self._mean()
        return self._x

    @property
    def P(self) -> np.ndarray:
        """The weighted covariance Σ W_i (x_i − x)(x_i − x)ᵀ of the cloud (see :attr:`x`)."""
        if self._P is None:
            self._cov()
        return self._P

    def _move(self, particles: np.ndarray, u) -> np.ndarray:
        new = self.transition_fn(particles, u, self.rng)
        if not isinstance(new, np.ndarray) or new.shape != (self.N, self.dim):
            got = getattr(new, "shape", type(new).__name__)
            raise ValueError(f"transition_fn must return an array of shape ({self.N}, {self.dim}), got {got}")
        return new

    def _loglik(self, z) -> np.ndarray:
        ll = self.loglik_fn(self.particles, z)
        if not isinstance(ll, np.ndarray) or ll.shape != (self.N,):
            got = getattr(ll, "shape", type(ll).__name__)
            raise ValueError(f"loglik_fn must return an array of shape ({self.N},), got {got}")
        return ll

    def update(self, z) -> None:
        """Weight by ``loglik_fn(particles, z)``, estimate, and resample if the ESS is low.
        ``update(None)``: no reading this step, as in filterpy — the predicted cloud stands, its
        weights unchanged, and ``log_likelihood`` is 0."""
        if z is None:
            self.log_likelihood, self.resampled, self._prev = 0.0, False, None
            self._lineage.clear()
            self._defer((self.weights, self.particles))
            return
        z = np.asarray(z, dtype=np.float64)
        if not np.all(np.isfinite(z)):
            raise ValueError(f"measurement z must be finite, got {z!r}")
        if self.lookahead is not None and self._prev is not None:
            return self._auxiliary_update(z)
        self.steps += 1
        self._lineage.clear()
        self._weight(self._loglik(z))

    def _weight(self, ll: np.ndarray) -> None:
        lw = np.add(self.logw, ll, out=self._lw)
        top = lw.max()
        if math.isnan(top) or top == math.inf:  # a bug in the model, not an unlikely reading: say where
            bad = np.isnan(ll) | (ll == math.inf)
            raise ValueError(f"loglik_fn returned {'NaN' if math.isnan(top) else '+inf'} for {int(bad.sum())} of "
                             f"{self.N} particles (first: particle {int(np.argmax(bad))}) at update {self.steps}; "
                             "log-likelihoods must be finite or -inf")
        if top == -math.inf:  # impossible under every particle: keep the weights, go on
            self.log_likelihood = -math.inf
            self.total_log_likelihood = -math.inf
            self.resampled = False
            return
        w = np.subtract(lw, top, out=self.weights)
        np.exp(w, out=w)
        total = w.sum()
        w *= 1.0 / total
        # Σ_i W_prev,i p(z|x_i) = exp(top)·Σ exp(lw − top), since the previous log-weights were normalised.
        log_z = top + math.log(total)
        self.log_likelihood = float(log_z)
        self.total_log_likelihood += self.log_likelihood
        lw -= log_z
        self._lw, self.logw = self.logw, lw
        self.ess = float(1.0 / np.dot(w, w))
        self._defer((w, self.particles))
        self.resampled = self.ess < self.ess_threshold * self.N
        if self.resampled:
            self.resample()

    def _auxiliary_update(self, z: np.ndarray) -> None:
        """Pitt & Shephard (1999): resample the previous cloud by W_i g_i, with g_i = exp(lookahead(
        x_i, u, z)) a guess of each particle's fit to z, move the survivors again, and correct by
        p(z | x') / g. The evidence p̂(z) = Σ W_i g_i · (1/N) Σ p(z | x'_j) / g_{a_j} stays unbiased."""
        prev, u = self._prev, self._u
        self._prev = None
        g = np.asarray(self.lookahead(prev, u, z), dtype=np.float64)
        if g.shape != (self.N,) or np.isnan(g).any() or (g == math.inf).any():
            raise ValueError(f"lookahead must return a finite or -inf array of shape ({self.N},)")
        self.steps += 1
        first = self.logw + g
        top1 = first.max()
        self._lineage.clear()
        if top1 == -math.inf:  # no particle can explain z, even roughly: weigh predict()'s cloud instead
            return self._weight(self._loglik(z))
        lam = np.exp(first - top1)
        s1 = lam.sum()
        ancestors = self.resample_fn(lam / s1, self.rng)
        self._lineage.append(ancestors)
        self.particles = self._move(prev[ancestors], u)
        # the survivors carry equal weight; the second stage is a plain update by p(z | x') / g, whose
        # evidence (1/N) Σ p/g times the first stage's Σ W g is the step's p̂(z)
        self.logw.fill(-math.log(self.N))
        self._weight(self._loglik(z) - g[ancestors])
        if math.isfinite(self.log_likelihood):
            stage1 = top1 + math.log(s1)
            self.log_likelihood += stage1
            self.total_log_likelihood += stage1

    def resample(self) -> None:
        """Resample now with the chosen scheme; weights become uniform; optional roughening."""
        if self.resample_fn is systematic:
            if any(a is self._idx for a in self._lineage):  # the buffer is about to be reused
                self._lineage = [self._composed()]
            idx = self._systematic(self.weights)
        else:
            idx = self.resample_fn(self.weights, self.rng)
        self._lineage.append(idx)
        if len(self._lineage) > 2:  # resample() called again and again by hand: keep the list bounded
            self._lineage = [self._composed()]
        out = self._pool[0] if self._pool[0] is not self.particles else self._pool[1]
        if self._src is not None and (self._x is None or self._P is None):
            # estimates not read yet are of the weighed cloud: keep it from being overwritten
            if self._src[1] is out:  # the weighed cloud is a pool buffer (no predict, or one returning its input)
                self._cov()
            if self._src[0] is self.weights:
                self.weights, self._w_spare = self._w_spare, self.weights
        # mode='clip': the indices are in range, and the default 'raise' buffers out= (a copy more)
        self.particles = np.take(self.particles, idx, axis=0, out=out, mode="clip")
        self.logw.fill(-math.log(self.N))
        self.weights.fill(1.0 / self.N)
        self.n_resamples += 1
        if self.roughening > 0.0:
            # Gordon et al. (1993): jitter with σ_j = K · range_j · N^(−1/d) against sample impoverishment.
            spread = np.ptp(self.particles, axis=0) * self.roughening * self.N ** (-1.0 / self.dim)
            jitter = self.rng.standard_normal(self.particles.shape)
            jitter *= spread
            self.particles += jitter  # the pool buffer just filled: nothing else holds it

    def _systematic(self, W: np.ndarray) -> np.ndarray:
        """:func:`~estimation.resampling.systematic` into the filter's buffers, the same indices bit
        for bit."""
        return _systematic_into(W, self.rng.random(), self._cdf, self._marks, self._idx)

    # -- estimates ---------------------------------------------------------------------------
    def _defer(self, src: tuple[np.ndarray, np.ndarray] | None) -> None:
        # x and P of (weights, particles) when first read; None: of the cloud as it is then (a
        # prediction). Most callers read x alone, and P costs two passes over the cloud more.
        self._src, self._x, self._P = src, None, None

    def _mean(self) -> None:
        if self._src is None:
            self._src = (self.weights, self.particles)
        w, p = self._src
        self._x = w @ p

    def _cov(self) -> None:
        if self._x is None:
            self._mean()
        (w, p), x = self._src, self._x
        _centre(p, x, w, self._dT, self._dwT)
        self._P = self._dwT @ self._dT.T

    def __repr__(self) -> str:
        return (f"ParticleFilter(N={self.N}, dim={self.dim}, resample={self.resample_name!r}, "
                f"ess={self.ess:.1f}, x={np.array2string(self.x, precision=4)})")
