"""The registry of experiments: each kind of run, its config class and its run function.

Every experiment module (:mod:`testbed.learn`, :mod:`testbed.estimate`,
:mod:`testbed.localize`, :mod:`testbed.identify`) has a config dataclass, the only source
of its defaults and options, and ``run(cfg, *, out, stem, progress, metadata)``, which
records to ``out/<stem>….rrd``. ``--verify`` re-runs a recording through this table; the
third entry, where there is one, shortens the config of a run recorded only in part.
"""

from __future__ import annotations

from . import control, estimate, identify, learn, localize, navigate

EXPERIMENTS = {
    "learn": (learn.LearnConfig, learn.run, learn.prefix_config),
    "estimate": (estimate.EstimateConfig, estimate.run, estimate.prefix_config),
    "localize": (localize.LocalizeConfig, localize.run, localize.prefix_config),
    "identify": (identify.IdentifyConfig, identify.run, identify.prefix_config),
    "navigate": (navigate.NavigateConfig, navigate.run, navigate.prefix_config),
    "control": (control.ControlConfig, control.run, control.prefix_config),
}

#: per experiment, entities a partial recording holds that its shortened re-run cannot reproduce
PARTIAL_IGNORE = {"estimate": estimate.PARTIAL_IGNORE, "control": control.PARTIAL_IGNORE}
