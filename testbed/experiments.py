"""The registry of experiments: each kind of run, its config class and its run function.

Every experiment module (:mod:`testbed.learn`, :mod:`testbed.estimate`,
:mod:`testbed.localize`, :mod:`testbed.identify`) has a config dataclass, the only source
of its defaults and options, and ``run(cfg, *, out, stem, progress, metadata)``, which
records to ``out/<stem>….rrd``. ``--verify`` re-runs a recording through this table.
"""

from __future__ import annotations

from . import estimate, identify, learn, localize

EXPERIMENTS = {
    "learn": (learn.LearnConfig, learn.run),
    "estimate": (estimate.EstimateConfig, estimate.run),
    "localize": (localize.LocalizeConfig, localize.run),
    "identify": (identify.IdentifyConfig, identify.run),
}
