"""State estimation on the testbed's simulated robots, against MuJoCo's ground truth.

The general tools are here; the two robots' problems are below them:

- :class:`ParticleFilter` (:mod:`estimation.particle_filter`): a vectorised bootstrap filter
  with log-weights, ``predict(u)`` / ``update(z)``, in filterpy's style;
- :mod:`estimation.resampling`: ``multinomial``, ``stratified``, ``systematic``, ``residual``,
  each ``A = scheme(W, rng)``;
- :mod:`estimation.filters`: the one ``Filter`` protocol (``predict``, ``update`` with
  ``update(None)`` for a missing reading, ``x``, ``P``, ``log_likelihood``, ``y``, ``S``) over
  filterpy's ``KalmanFilter``, ``ExtendedKalmanFilter`` and ``UnscentedKalmanFilter`` and the
  particle filter (bootstrap or auxiliary);
- :mod:`estimation.smoothing`: FFBS (exact, and the O(N) MCMC backward kernel), fixed-lag
  smoothing, and the RTS smoother with a known input;
- :mod:`estimation.hmm` and :mod:`estimation.mcmc`: forward/Viterbi/Baum-Welch, and
  Metropolis-Hastings and Gibbs;
- :mod:`estimation.cart`: the cart on its rail — its exact linear model and scenarios, the filter
  harness (:mod:`estimation.cart.compare`), system identification, LQR on the estimate;
- :mod:`estimation.maze`: the maze robot — MCL, range models, the grid HMM, and the localiser
  harness (:mod:`estimation.maze.compare`), which reads like the cart's;
- :mod:`estimation.record`: the entity paths both record, written and read back.

Recommended import::

    from estimation import ParticleFilter, resampling
    from estimation.cart.compare import compare, markdown_table
"""

from . import resampling


def __getattr__(name: str):
    # the filter imports numba (0.2-0.3 s): only when asked for, so that the package's light names
    # (the resampling schemes, the cart's scenarios) load without it
    if name == "ParticleFilter":
        from .particle_filter import ParticleFilter
        return ParticleFilter
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = ["ParticleFilter", "resampling"]
