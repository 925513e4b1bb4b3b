"""``testbed localize``: HMM grid localisation of the maze robot on a recorded random walk.

The robot walks at random in ``Maze-v0`` (every step recorded); its rangefinders, read as
four wall bits with seeded bit flips, feed the forward filter, the forward-backward
smoother and Viterbi. The recording holds the belief maps and the cells each picks.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym

import sim  # noqa: F401  (registers the environments)
from estimation.localize import localize
from estimation.record import log_localization
from sim.recording import Recorder, RecordRun, claim_path

from .blueprints import blueprint
from .config import ConfigError, option, to_dict
from .reports import log_report

#: An HMM over K cells keeps K x K transition matrices, one per action: 4 K^2 doubles.
MAX_CELLS = 4000


@dataclass
class LocalizeConfig:
    """Every knob of a localisation run; the only place their defaults live."""

    layout: str = option("labyrinth", "maze layout: a shipped name, a file, or random:RxC:SEED")
    slip: float = option(0.2, "probability of veering left or right", low=0.0, high=1.0)
    flip: float = option(0.1, "probability that each wall bit is misread", low=0.0, high=0.5, high_open=True)
    steps: int = option(80, "moves of the random walk", low=1)
    seed: int = option(0, "seed of the walk, its start and the bit flips", low=0)

    def check(self) -> None:
        try:
            lay = sim.load_layout(self.layout)
        except ValueError as exc:
            raise ConfigError(f"--layout: {exc}") from None
        if lay.n_free > MAX_CELLS:
            raise ConfigError(f"--layout {self.layout}: {lay.n_free} free cells; the grid HMM keeps four "
                              f"{lay.n_free}x{lay.n_free} transition matrices "
                              f"({4 * lay.n_free ** 2 * 8 / 2**30:.1f} GiB), at most {MAX_CELLS} cells here")


def run(cfg: LocalizeConfig, *, out: Path, stem: str, progress: bool = False, metadata: dict | None = None):
    rrd = claim_path(out, stem, ".rrd")
    meta = {"kind": "localize", "seed": cfg.seed, "config": to_dict(cfg), **(metadata or {})}
    with Recorder(rrd, metadata=meta, blueprint=blueprint("localize")) as recorder:
        kwargs = {"layout": cfg.layout, "slip": cfg.slip}
        env = RecordRun(gym.make("testbed/Maze-v0", **kwargs), recorder, env_kwargs=kwargs)
        result = localize(cfg.layout, slip=cfg.slip, flip=cfg.flip, steps=cfg.steps, seed=cfg.seed, env=env,
                          progress=progress)
        log_localization(recorder, result)
        log_report(recorder, result.table())
        env.close()
    return result, rrd
