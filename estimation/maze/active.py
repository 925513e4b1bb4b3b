"""Moves that keep a localised robot localised: the risk that a slip fools MCL.

Maze-v0 veers 90° left or right of the commanded move with probability slip/2 each. At some
corners the veer leaves the robot where its beams, in its own frame, read almost as they
would after the commanded move: the two places differ in one or two beams, and when one of
those reads an outlier the filter's prior for the commanded move (1 − slip against slip/2)
wins, and its estimate sits a cell away until the next reading. A localised robot that
chooses its moves can keep away from such corners.

The risk of a move from a pose is the probability that the reading after it gives another
cell than the robot's the most mass, estimated by a small simulated lookahead:

- ``n`` poses after the move, drawn from MCL's motion model (:func:`~estimation.maze.mcl.sample_motion`,
  slip included), and each one's expected ranges from the range table;
- ``m`` of them, the robot's possible outcomes, read with the true noise;
- each reading scored by the sensor model (and, with ``compass_sd``, by MCL's compass model on
  the reading pose's heading) against all ``n`` poses: the filter's posterior over the
  lookahead's poses, summed by cell. A reading fools the filter when its heaviest cell is not
  the reading pose's.

Recommended use::

    from estimation.maze.active import SlipRisk
    risk = SlipRisk(setup)                # an estimation.maze.problem.MazeSetup
    risk(pose, action, rng)               # in [0, 1]; 0 for "stay"
"""

from __future__ import annotations

import numpy as np

from sim.range_noise import BeamNoise

from .compass import compass_logpdf
from .mcl import MotionModel, sample_motion
from .problem import MazeSetup
from .range_models import beam_angles

MOTION = MotionModel()


class SlipRisk:
    """The probability that a move from ``pose`` leaves MCL's cell wrong (see the module docstring)."""

    def __init__(self, setup: MazeSetup, *, n: int = 300, m: int = 60, n_beams: int = 8,
                 motion: MotionModel = MOTION, compass_sd: float | None = None):
        if not 1 <= m <= n:
            raise ValueError(f"SlipRisk needs 1 <= m <= n, got m = {m}, n = {n}")
        if compass_sd is not None and not 0 < compass_sd <= 1.0:
            raise ValueError(f"SlipRisk needs compass_sd in (0, 1] rad or None, got {compass_sd!r}")
        self.setup, self.n, self.m, self.motion, self.compass_sd = setup, n, m, motion, compass_sd
        z_max = setup.walls.range_max
        self.truth = BeamNoise(z_max=z_max, **setup.noise)
        self.model = BeamNoise(z_max=z_max, **setup.model_noise)
        self.angles = beam_angles(n_beams)

    def outcomes(self, pose, action: int, rng: np.random.Generator):
        """The lookahead's ``n`` poses after ``action`` from ``pose``, shape (n, 3); their expected
        ranges, (n, beams); and each one's cell as an index into the cells they reach, (n,)."""
        setup = self.setup
        s = setup.lay.cell_size
        after = sample_motion(np.tile(np.asarray(pose, dtype=np.float64), (self.n, 1)), int(action), rng,
                              walls=setup.walls, slip=setup.slip, model=self.motion)
        expected = setup.table.expected(after[:, 0, None], after[:, 1, None], after[:, 2, None] + self.angles)
        return after, expected, np.unique(np.floor(after[:, :2] / s), axis=0, return_inverse=True)[1]

    def __call__(self, pose, action: int, rng: np.random.Generator) -> float:
        after, expected, cell = self.outcomes(pose, action, rng)
        if cell.max() == 0:  # every outcome in one cell: nothing to confuse it with
            return 0.0
        read = rng.choice(self.n, self.m, replace=False)
        z = self.truth.sample(expected[read], rng)
        ll = self.model.logpdf(z[:, None, :], expected[None, :, :]).sum(axis=2)
        if self.compass_sd is not None:  # the compass reads the reading pose's heading, exact as in Maze-v0
            ll = ll + compass_logpdf(after[None, :, 2], after[read, None, 2], self.compass_sd)
        return fooled(ll, cell, cell[read])


def fooled(ll: np.ndarray, cell: np.ndarray, truth: np.ndarray) -> float:
    """The share of readings whose heaviest cell is not their own: ``ll[i, j]`` is reading i's
    log-likelihood at pose j, ``cell[j]`` the pose's cell, ``truth[i]`` the reading's. Each row
    is shifted by its own maximum before the exponential, so that no reading's mass underflows."""
    post = np.exp(ll - ll.max(axis=1, keepdims=True))
    mass = post @ np.eye(int(cell.max()) + 1)[cell]  # (readings, cells)
    return float(np.mean(mass.argmax(axis=1) != truth))
