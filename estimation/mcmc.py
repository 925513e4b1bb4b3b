"""Markov chain Monte Carlo: random-walk Metropolis-Hastings, Gibbs sampling, and diagnostics.

::

    res = metropolis_hastings(log_density, x0, 5000, proposal_scale=0.5, adapt=True, burn_in=1000, seed=0)
    res.samples, res.acceptance_rate, res.scale
    res = gibbs([draw_x_given_y, draw_y_given_x], x0, 5000, seed=0)
    effective_sample_size(res.samples[:, 0]);  split_rhat(np.stack([chain1, chain2]))

Metropolis-Hastings accepts x' ~ q(· | x) with probability
min(1, p(x') q(x | x') / (p(x) q(x' | x))); the default q is a Gaussian random walk
(symmetric, so the q terms cancel). With ``adapt=True`` the walk's scale is tuned during
burn-in (Robbins-Monro on log σ) toward the acceptance rate that is efficient for the
dimension — 0.44 in 1-D, 0.234 in many — and then frozen, so the kept chain is a proper
Markov chain. ``proposal=(draw, log_q)`` gives a non-symmetric proposal:
``draw(x, rng) -> x'`` and ``log_q(x_to, x_from) -> float``.

Gibbs sampling cycles through the components: ``conditionals[i](x, rng)`` returns a
draw of component i from its full conditional given the rest of ``x``.

All randomness comes from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm


@dataclass
class MCMCResult:
    samples: np.ndarray  # (n_samples, d), burn-in excluded
    acceptance_rate: float  # over the kept samples (NaN for Gibbs)
    scale: float | None = None  # the random walk's final scale
    log_density: np.ndarray | None = None  # log p at each kept sample

    def __post_init__(self):
        if np.ndim(self.samples) != 2 or len(self.samples) < 1:  # else mean is NaN and interval fails
            raise ValueError(f"samples must be an (n_samples, d) array with n_samples >= 1, got shape "
                             f"{np.shape(self.samples)}")

    @property
    def mean(self) -> np.ndarray:
        return self.samples.mean(axis=0)

    def interval(self, level: float = 0.95) -> np.ndarray:
        """Equal-tailed credible interval per component, ``(d, 2)``."""
        q = (1 - level) / 2
        return np.quantile(self.samples, [q, 1 - q], axis=0).T


def target_acceptance(d: int) -> float:
    """Efficient random-walk acceptance: 0.44 in 1-D falling to 0.234 in high dimension."""
    if d < 1:
        raise ValueError(f"d (the dimension) must be >= 1, got {d}")
    return 0.234 + (0.44 - 0.234) / d  # exactly 0.44 at d = 1 in floating point too


def metropolis_hastings(log_density: Callable[[np.ndarray], float], x0, n_samples: int, *,
                        proposal_scale: float | np.ndarray = 1.0, adapt: bool = False, burn_in: int = 0,
                        proposal: tuple[Callable, Callable] | None = None,
                        seed: int | np.random.Generator | None = None, progress: bool = False,
                        on_chunk: Callable[[int, np.ndarray], None] | None = None, chunk: int = 100) -> MCMCResult:
    """``n_samples`` kept draws after ``burn_in`` (see the module docstring).

    A log-density of NaN or +inf at a proposed point is a bug in the model, not a rejection:
    it raises ``ValueError`` naming the iteration and the point (−inf rejects as usual).
    ``progress`` shows a tqdm bar. ``on_chunk(start, samples)`` is given each ``chunk`` kept
    samples as they are drawn (the last block may be shorter), so that a caller can keep them
    before the chain ends."""
    x = np.atleast_1d(np.asarray(x0, dtype=np.float64)).copy()
    d = x.size
    if d < 1:
        raise ValueError(f"x0 must hold at least one component, got shape {np.shape(x0)}")
    if n_samples < 1 or burn_in < 0:
        raise ValueError(f"n_samples must be >= 1 and burn_in >= 0, got {n_samples} and {burn_in}")
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    scale = np.broadcast_to(np.asarray(proposal_scale, dtype=np.float64), (d,)).copy()
    if not np.all(scale > 0) or not np.all(np.isfinite(scale)):
        raise ValueError(f"proposal_scale must be > 0, got {proposal_scale!r}")
    if adapt and burn_in < 1:
        raise ValueError("adapt=True tunes the scale during burn-in: give burn_in >= 1")
    rng = np.random.default_rng(seed)  # a Generator is returned as it is
    lp = float(log_density(x))
    if not math.isfinite(lp):
        raise ValueError(f"log_density(x0) must be finite, got {lp}")
    target = target_acceptance(d)
    log_s = 0.0  # adapted multiplier of the scale, on the log scale
    out = np.empty((n_samples, d))
    lps = np.empty(n_samples)
    accepted = 0
    bar = tqdm(total=burn_in + n_samples, unit="sample", leave=False, disable=not progress, mininterval=0.5)
    for i in range(burn_in + n_samples):
        bar.update(1)
        if proposal is None:
            y = x + math.exp(log_s) * scale * rng.standard_normal(d)
            log_ratio_q = 0.0
        else:
            draw, log_q = proposal
            y = np.atleast_1d(np.asarray(draw(x, rng), dtype=np.float64))
            log_ratio_q = log_q(x, y) - log_q(y, x)
        lp_y = float(log_density(y))
        if math.isnan(lp_y) or lp_y == math.inf:
            bar.close()
            raise ValueError(f"log_density returned {lp_y} at iteration {i} (point {y.tolist()}): "
                             "it must be finite or -inf")
        # lp is finite, so lp_y = -inf gives -inf (or NaN against an infinite proposal ratio): rejected alike
        log_alpha = lp_y - lp + log_ratio_q
        u = rng.random()
        accept = (math.log(u) if u > 0.0 else -math.inf) < log_alpha  # u = 0 is a draw a Generator can make
        if accept:
            x, lp = y, lp_y
        if i < burn_in:
            if adapt and proposal is None:
                log_s += (math.exp(min(log_alpha, 0.0)) - target) / (i + 1) ** 0.6  # min: α ≤ 1, and no overflow
        else:
            k = i - burn_in
            out[k], lps[k] = x, lp
            accepted += accept
            if on_chunk is not None and ((k + 1) % chunk == 0 or k + 1 == n_samples):
                start = k + 1 - ((k % chunk) + 1)
                on_chunk(start, out[start:k + 1].copy())
    bar.close()
    return MCMCResult(out, accepted / n_samples, float(math.exp(log_s) * scale.mean()), lps)


def gibbs(conditionals: Sequence[Callable[[np.ndarray, np.random.Generator], float]], x0, n_samples: int, *,
          burn_in: int = 0, seed: int | np.random.Generator | None = None) -> MCMCResult:
    """Systematic-scan Gibbs: each sweep draws every component from its full conditional."""
    x = np.atleast_1d(np.asarray(x0, dtype=np.float64)).copy()
    if x.size < 1:
        raise ValueError(f"x0 must hold at least one component, got shape {np.shape(x0)}")
    if len(conditionals) != x.size:
        raise ValueError(f"need one conditional per component: {x.size} components, {len(conditionals)} given")
    if n_samples < 1 or burn_in < 0:
        raise ValueError(f"n_samples must be >= 1 and burn_in >= 0, got {n_samples} and {burn_in}")
    rng = np.random.default_rng(seed)  # a Generator is returned as it is
    out = np.empty((n_samples, x.size))
    for i in range(burn_in + n_samples):
        for j, draw in enumerate(conditionals):
            x[j] = draw(x, rng)
        if i >= burn_in:
            out[i - burn_in] = x
    return MCMCResult(out, math.nan)


def _chain(chain) -> np.ndarray:
    x = np.asarray(chain, dtype=np.float64)
    if x.ndim != 1 or x.size < 1:  # no samples: no variance to normalise by, no lag to sum over
        raise ValueError(f"chain must be a non-empty 1-D array, got shape {x.shape}")
    return x


def autocorrelation(chain: np.ndarray) -> np.ndarray:
    """Normalised autocorrelation of a 1-D chain at every lag (via FFT)."""
    x = _chain(chain)
    x = x - x.mean()  # the mean of the float64 copy: a float32 chain's own mean is rounded to float32
    n = x.size
    f = np.fft.rfft(x, n=2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    return acf / acf[0] if acf[0] > 0 else np.zeros(n)


def effective_sample_size(chain: np.ndarray) -> float:
    """ESS = n / (1 + 2 Σ ρ_k), the sum truncated by Geyer's initial positive sequence."""
    rho = autocorrelation(chain)
    n = rho.size
    total = 0.0
    for k in range(1, n - 1, 2):
        pair = rho[k] + rho[k + 1]
        if pair < 0:
            break
        total += pair
    return float(n / (1.0 + 2.0 * total))


def split_rhat(chains: np.ndarray) -> float:
    """Split-R̂ (Gelman et al.) of ``(m, n)`` chains: each chain halved, then between/within variance."""
    chains = np.asarray(chains, dtype=np.float64)
    if chains.ndim != 2 or chains.shape[0] < 1 or chains.shape[1] < 4:
        raise ValueError(f"chains must be (m, n) with m >= 1 and n >= 4, got shape {chains.shape}")
    half = chains.shape[1] // 2
    parts = np.concatenate([chains[:, :half], chains[:, half:2 * half]])
    n = parts.shape[1]
    W = parts.var(axis=1, ddof=1).mean()
    B = n * parts.mean(axis=1).var(ddof=1)
    var = (n - 1) / n * W + B / n
    return float(math.sqrt(var / W)) if W > 0 else math.nan
