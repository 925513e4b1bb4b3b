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
- each reading scored by the sensor model against all ``n`` poses: the filter's posterior over
  the lookahead's poses, summed by cell. A reading fools the filter when its heaviest cell
  is not the reading pose's.

Recommended use::

    from estimation.maze.active import SlipRisk
    risk = SlipRisk(setup)                # an estimation.maze.problem.MazeSetup
    risk(pose, action, rng)               # in [0, 1]; 0 for "stay"
"""

from __future__ import annotations

import numpy as np

from sim.range_noise import BeamNoise

from .mcl import MotionModel, sample_motion
from .problem import MazeSetup
from .range_models import beam_angles

MOTION = MotionModel()


class SlipRisk:
    """The probability that a move from ``pose`` leaves MCL's cell wrong (see the module docstring)."""

    def __init__(self, setup: MazeSetup, *, n: int = 300, m: int = 60, n_beams: int = 8,
                 motion: MotionModel = MOTION):
        if not 1 <= m <= n:
            raise ValueError(f"SlipRisk needs 1 <= m <= n, got m = {m}, n = {n}")
        self.setup, self.n, self.m, self.motion = setup, n, m, motion
        z_max = setup.walls.range_max
        self.truth = BeamNoise(z_max=z_max, **setup.noise)
        self.model = BeamNoise(z_max=z_max, **setup.model_noise)
        self.angles = beam_angles(n_beams)

    def __call__(self, pose, action: int, rng: np.random.Generator) -> float:
        setup = self.setup
        lay, s = setup.lay, setup.lay.cell_size
        after = sample_motion(np.tile(np.asarray(pose, dtype=np.float64), (self.n, 1)), int(action), rng,
                              walls=setup.walls, slip=setup.slip, model=self.motion)
        x, y = after[:, :1], after[:, 1:2]
        expected = setup.table.expected(x + 0.0 * self.angles, y + 0.0 * self.angles, after[:, 2:3] + self.angles)
        key = np.floor(y[:, 0] / s).astype(np.int64) * lay.cols + np.floor(x[:, 0] / s).astype(np.int64)
        cells, cell = np.unique(key, return_inverse=True)
        if len(cells) == 1:  # every outcome in one cell: nothing to confuse it with
            return 0.0
        read = rng.choice(self.n, self.m, replace=False)
        z = self.truth.sample(expected[read], rng)
        ll = self.model.logpdf(z[:, None, :], expected[None, :, :]).sum(axis=2)  # (m, n)
        post = np.exp(ll - ll.max(axis=1, keepdims=True))
        mass = post @ np.eye(len(cells))[cell]  # (m, cells): the posterior's mass in each cell
        return float(np.mean(mass.argmax(axis=1) != cell[read]))
