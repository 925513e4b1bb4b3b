"""State estimation on the testbed's simulated robots, against MuJoCo's ground truth.

Recommended import::

    from estimation import ParticleFilter, resampling
    from estimation.compare import compare, markdown_table

- :class:`ParticleFilter` (:mod:`estimation.particle_filter`): a vectorised bootstrap filter
  with log-weights, ``predict(u)`` / ``update(z)``, in filterpy's style;
- :mod:`estimation.resampling`: ``multinomial``, ``stratified``, ``systematic``, ``residual``,
  each ``A = scheme(W, rng)``;
- :mod:`estimation.filters`: the one ``Filter`` protocol (``predict``, ``update`` with
  ``update(None)`` for a missing reading, ``x``, ``P``, ``log_likelihood``, ``y``, ``S``) over
  filterpy's ``KalmanFilter``, ``ExtendedKalmanFilter`` and ``UnscentedKalmanFilter`` and the
  particle filter (bootstrap or auxiliary), set up for the cart;
- :mod:`estimation.smoothing`: FFBS (exact, and the O(N) MCMC backward kernel), fixed-lag
  smoothing, and the RTS smoother with a known input;
- :mod:`estimation.cart`: the cart's exact linear model and the scenarios (a)–(d);
- :mod:`estimation.compare`: the comparison harness (RMSE, NEES, NIS, time, log-likelihood);
- :mod:`estimation.hmm` and :mod:`estimation.mcmc`: forward/Viterbi/Baum-Welch, and
  Metropolis-Hastings and Gibbs.
"""

from . import resampling
from .particle_filter import ParticleFilter

__all__ = ["ParticleFilter", "resampling"]
