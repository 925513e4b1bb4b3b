"""The registry of experiments: each kind of run, its config class and its run function.

Every experiment module (:mod:`testbed.learn`, :mod:`testbed.estimate`,
:mod:`testbed.localize`, :mod:`testbed.identify`, :mod:`testbed.navigate`,
:mod:`testbed.control`) has a config dataclass, the only source of its defaults and
options, and ``run(cfg, *, out, stem, progress, metadata)``, which records to
``out/<stem>….rrd``. ``--verify`` re-runs a recording through this table; the third entry,
where there is one, shortens the config of a run recorded only in part. Each module also
gives its metrics as one cell of a sweep (:data:`SWEEP_METRICS`): a new experiment sweeps
once it is listed here.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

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


class SweepMetrics(NamedTuple):
    """What ``testbed sweep`` needs of an experiment, given in the experiment's own module."""

    #: ``sweep_metrics(cfg, out, probe_every) -> (metrics, curve)``: one cell run, recorded in
    #: ``out``; its metrics a dict of numbers, its curve each episode's return (or None)
    metrics: Callable
    #: ``SWEEP_COLUMNS``: ``(metric, larger is better: True, False, or None: not ranked)`` in table
    #: order; groups are ranked by the first ranked one, ties broken by the next
    columns: tuple


#: per experiment, its metrics as a sweep's cell: :mod:`testbed.sweep` looks them up here
SWEEP_METRICS = {
    "learn": SweepMetrics(learn.sweep_metrics, learn.SWEEP_COLUMNS),
    "estimate": SweepMetrics(estimate.sweep_metrics, estimate.SWEEP_COLUMNS),
    "localize": SweepMetrics(localize.sweep_metrics, localize.SWEEP_COLUMNS),
    "identify": SweepMetrics(identify.sweep_metrics, identify.SWEEP_COLUMNS),
    "navigate": SweepMetrics(navigate.sweep_metrics, navigate.SWEEP_COLUMNS),
    "control": SweepMetrics(control.sweep_metrics, control.SWEEP_COLUMNS),
}
