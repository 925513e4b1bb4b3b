"""The compass: the heading Maze-v0 reports (``obs[4]``), as MCL and its slip-risk lookahead
weigh it.

The model is a normal on the wrapped heading error,
``log p(h | yaw) = −½ (wrap(yaw − h) / σ)² − log(σ √(2π))``, with ``wrap`` into [−π, π): an
error of 2π − 0.1 is an error of −0.1. Maze-v0's heading is exact; σ is the filter's, wider, as
it also absorbs the motion model's errors (MCL's ``compass_sd``).

Recommended use::

    from estimation.maze.compass import compass_logpdf
    compass_logpdf(particles[:, 2], obs[4], sd=0.15)   # one log-likelihood per particle
"""

from __future__ import annotations

import math

import numpy as np


def compass_logpdf(yaw, heading, sd: float) -> np.ndarray:
    """``log N(wrap(yaw − heading); 0, sd²)``, broadcast over ``yaw`` and ``heading`` (rad)."""
    d = (np.asarray(yaw) - heading + math.pi) % (2.0 * math.pi) - math.pi  # + pi makes it a float
    return -0.5 * (d / sd) ** 2 - math.log(sd * math.sqrt(2.0 * math.pi))
