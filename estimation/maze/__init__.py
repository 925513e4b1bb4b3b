"""The maze robot localising itself from its 8 rangefinders: Monte Carlo localisation, the range
models it weighs readings with, the grid HMM, and the harness that compares them.

- :mod:`~estimation.maze.problem` — a layout with its noisy ``Maze-v0`` and seeded walks: the truth;
- :mod:`~estimation.maze.mcl` — MCL on the particle filter: motion model, KLD-sampling, recovery;
- :mod:`~estimation.maze.range_models` — the beam model and the likelihood field over the maze's walls;
- :mod:`~estimation.maze.compass` — the compass model: a normal on the wrapped heading error;
- :mod:`~estimation.maze.localize` — the maze as a grid HMM (transition and sensor matrices) and its belief;
- :mod:`~estimation.maze.compare` — the localiser harness: walks, MCL, the HMM and a UKF on the same
  seeded walks, scored against MuJoCo's true pose (success, convergence, RMSE, calibration).

Recommended import::

    from estimation.maze.compare import MazeSetup, compare, markdown_table

Example::

    from estimation.maze.compare import MazeSetup, compare, markdown_table
    res = compare(MazeSetup("grid3x3"), ["mcl", "hmm"], range(2), steps=10, global_=True)
    print(markdown_table(res.rows()))
"""

# The names a command's options offer, here where importing them loads nothing (the harness
# imports gymnasium and the layouts)
#: the localisers :func:`estimation.maze.compare.compare` runs
METHODS = ("mcl", "hmm", "ukf")
#: MCL's range models (:mod:`estimation.maze.range_models`)
SENSOR_MODELS = ("beam", "likelihood-field")
