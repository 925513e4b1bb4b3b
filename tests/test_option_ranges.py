"""Every numeric option's declared range is exactly what the code accepts.

For each field of each experiment's config dataclass, both ends of its range are tried: a
closed end must be taken by the config and then by a small run of the experiment (cut short
after a moment by a Ctrl-C the run must survive, so that huge counts cost nothing); an open
end, and a value just beyond a closed end, must be refused by the config with one message
naming the option and what is allowed.
"""

import dataclasses
import math
import signal
from contextlib import contextmanager

import pytest

from testbed import estimate, identify, learn, localize, navigate
from testbed.config import ConfigError, _allowed, from_dict

#: the smallest runs of each experiment; the field under test is set on top
SMALL = {
    learn.LearnConfig: dict(env="FrozenLake-v1", episodes=3, eval_episodes=2, decay_episodes=2),
    estimate.EstimateConfig: dict(scenarios=["gaussian"], filters=["kf", "pf"], particles=[20], seeds=1, steps=4,
                                  cloud_every=2),
    localize.LocalizeConfig: dict(layout="grid3x3", methods=["mcl", "hmm", "ukf"], seeds=1, steps=3,
                                  particles="50", min_particles=10, max_particles=200, record_seeds=1),
    identify.IdentifyConfig: dict(steps=10, samples=10, burn_in=2),
    navigate.NavigateConfig: dict(layout="grid3x3", seeds=1, max_steps=3, policies=["qmdp", "dual", "pbvi"],
                                  pbvi_beliefs=9, pbvi_tol=0.5),
}
#: fields whose ends need a companion setting to be valid at all (checked across fields)
COMPANION = {
    ("LocalizeConfig", "min_particles", "high"): dict(max_particles=localize.MAX_PARTICLES),
    ("LocalizeConfig", "max_particles", "low"): dict(min_particles=1),
    ("LocalizeConfig", "alpha_slow", "high"): dict(alpha_fast=1.0, recovery="on"),
    ("LocalizeConfig", "alpha_fast", "low"): None,  # below any alpha_slow: the pair's own check answers
    ("LocalizeConfig", "alpha_fast", "high"): dict(recovery="on"),
    ("LocalizeConfig", "kidnap", "low"): dict(steps=3),
    ("LocalizeConfig", "kidnap", "high"): dict(steps=localize.LocalizeConfig.__dataclass_fields__["steps"]
                                               .metadata["high"]),
    ("LocalizeConfig", "kld_epsilon", "low"): dict(particles="kld"),
    ("LocalizeConfig", "kld_quantile", "low"): dict(particles="kld"),
    ("NavigateConfig", "pbvi_beliefs", "low"): dict(pbvi_corners=False),  # 1 point: no room for grid3x3's 7 corners
    ("LearnConfig", "omega", "low"): dict(algorithm=["q-learning"]),
    ("LearnConfig", "alpha", "high"): dict(env="MountainCar-v0", features="tiles:4x4", tilings=64,
                                           algorithm=["sarsa"], time_limit=50),
    ("LearnConfig", "tau", "low"): dict(policy="softmax"),
    ("LearnConfig", "tau", "high"): dict(policy="softmax"),
    ("LearnConfig", "tau_end", "low"): dict(policy="softmax"),
    ("LearnConfig", "tau_end", "high"): dict(policy="softmax"),
}


def _numeric_fields():
    for cls in SMALL:
        for f in dataclasses.fields(cls):
            m = f.metadata
            kind = m.get("item") if m.get("kind") is list else m.get("kind")
            if kind in (int, float):
                yield cls, f, kind


def _ends(f, kind):
    """(which end, value, taken?) for both ends of the field's range, and just beyond a closed one."""
    m = f.metadata
    for side in ("low", "high"):
        bound = m[side]
        assert bound is not None, f"{f.name}: every numeric option needs a finite {side} bound"
        is_open = m[f"{side}_open"]
        yield side, kind(bound), not is_open
        if kind is int:
            beyond = bound - 1 if side == "low" else bound + 1
            inside = bound + 1 if side == "low" else bound - 1
        else:
            beyond = math.nextafter(bound, -math.inf if side == "low" else math.inf)
            inside = math.nextafter(bound, math.inf if side == "low" else -math.inf)
        if is_open:
            yield side, kind(inside), True  # the nearest value inside an open end is taken
        else:
            yield side, kind(beyond), False


@contextmanager
def _cut_after(seconds: float):
    """A Ctrl-C after ``seconds``: a run that started well is interrupted cleanly. The timer sends
    SIGINT itself, so that a run's sections that defer Ctrl-C (a part written whole) defer it as
    they would a user's; SIGINT's handler is Python's for the while (a test worker may ignore it)."""
    def fire(signum, frame):
        signal.raise_signal(signal.SIGINT)
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    old = signal.signal(signal.SIGALRM, fire)
    # then every 0.5 s: a KeyboardInterrupt raised inside a gc callback is reported and dropped
    signal.setitimer(signal.ITIMER_REAL, seconds, 0.5)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        signal.signal(signal.SIGINT, old_int)


RUN = {learn.LearnConfig: learn.run, estimate.EstimateConfig: estimate.run, localize.LocalizeConfig: localize.run,
       identify.IdentifyConfig: identify.run, navigate.NavigateConfig: navigate.run}


@pytest.fixture(scope="module", autouse=True)
def _warm(tmp_path_factory):
    """One uncut small run of each experiment first: the cuts below fire after 1 s, and on a loaded
    machine one that lands inside a first import (or numba's first compile, which imports its
    typing modules then) leaves that module half-initialised for every later test of the worker."""
    for cls, run in RUN.items():
        run(from_dict(cls, dict(SMALL[cls]), "cfg"), out=tmp_path_factory.mktemp("warm"), stem="w")


CASES = [(cls, f, kind, side, value, taken) for cls, f, kind in _numeric_fields() for side, value, taken in _ends(f, kind)]


@pytest.mark.parametrize("cls, f, kind, side, value, taken", CASES,
                         ids=[f"{c[0].__name__}.{c[1].name}-{c[3]}-{c[4]!r}" for c in CASES])
def test_both_ends_of_every_range(cls, f, kind, side, value, taken, tmp_path):
    companion = COMPANION.get((cls.__name__, f.name, side), {})
    data = {**SMALL[cls], **(companion or {})}
    data[f.name] = [value] if f.metadata["kind"] is list else value
    if companion is None and taken:  # an end that only another field's value can admit
        with pytest.raises(ConfigError, match=f.name.replace("_", "-")):
            from_dict(cls, data, "cfg")
        return
    if not taken:
        with pytest.raises(ConfigError) as info:
            from_dict(cls, data, "cfg")
        text = str(info.value)
        assert f.name in text and _allowed(f.metadata) in text and "\n" not in text
        return
    cfg = from_dict(cls, data, "cfg")
    try:
        with _cut_after(1.0):
            RUN[cls](cfg, out=tmp_path, stem="r")
    except KeyboardInterrupt:  # Interrupted, or cut before the run's recording began
        pass  # it ran until cut: a huge count is taken, as declared
