"""The cart's scenarios, and which estimators each admits: names and settings only.

This module imports nothing heavy (no MuJoCo, no filterpy), so that a command's options and
``--help`` can name the scenarios and filters without loading them; :mod:`estimation.cart.model`
builds the problem from a scenario, and re-exports these names.

(a) ``gaussian`` position sensor; (b) ``outliers``: the same with ~8% wild readings; (c) ``range``
from a beacon standing off the rail (nonlinear); (d) ``mismatch``: the Gaussian sensor, but every
filter assumes the wrong damping.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Scenario:
    """One estimation problem on the cart; every field has a sensible default."""

    name: str
    sensor: str = "gaussian"
    sensor_kwargs: dict = field(default_factory=dict)
    damping_factor: float = 1.0  # the filters assume damping × this factor
    steps: int = 200
    frame_skip: int = 5
    control_amplitude: float = 2.0  # N, the known input u_k = A cos(2π t / period)
    control_period: float = 4.0  # s
    disturbance_std: float = 0.5  # N
    x0_std: tuple[float, float] = (0.1, 0.1)  # prior std of position and velocity (mean 0)

    def __post_init__(self):
        for name in ("steps", "frame_skip"):
            if getattr(self, name) < 1:
                raise ValueError(f"scenario {self.name!r}: {name} must be >= 1, got {getattr(self, name)}")


SCENARIOS = {
    # σ comes from the position sensor's noise attribute in models/cart.xml (0.05 m)
    "gaussian": Scenario("gaussian", "gaussian"),
    "outliers": Scenario("outliers", "outliers", {"p_outlier": 0.08, "low": -4.0, "high": 4.0}),
    # The beacon stands 0.3 m off the rail at x = 0.2 (models/cart.xml) and the start is uncertain (0.5 m):
    # the range alone cannot tell which side of the beacon the cart is on.
    "range": Scenario("range", "beacon", x0_std=(0.5, 0.1)),
    "mismatch": Scenario("mismatch", "gaussian", damping_factor=4.0),
}


def get_scenario(name: str | Scenario) -> Scenario:
    if isinstance(name, Scenario):
        return name
    if name not in SCENARIOS:
        raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {name!r}")
    return SCENARIOS[name]


#: the filters :mod:`estimation.cart.compare` runs
FILTERS = ("kf", "ekf", "ukf", "pf", "apf")
#: what a closed-loop run (:mod:`estimation.cart.closed_loop`) may act on: the truth or a filter's estimate
ESTIMATORS = ("truth", *FILTERS)


def applicable(name: str, scenario: str | Scenario) -> bool:
    """The linear KF needs a linear sensor; the others take any."""
    return name != "kf" or get_scenario(scenario).sensor in ("gaussian", "outliers")


def parse_estimator(name: str) -> tuple[str, int]:
    """``(base, lag)``: ``lag:5`` → ``("pf", 5)``; every other name has lag 0."""
    if name.startswith("lag:"):
        tail = name[4:]
        if not tail.isdigit() or not 1 <= int(tail) <= 1000:
            raise ValueError(f"estimator {name!r}: the lag must be an integer in [1, 1000] (lag:5)")
        return "pf", int(tail)
    if name not in ESTIMATORS:
        raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)} or lag:L, got {name!r}")
    return name, 0
