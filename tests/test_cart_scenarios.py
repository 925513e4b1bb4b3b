"""The cart's scenarios and which estimators apply to each: the names the commands' options offer."""

import dataclasses
import re

import pytest

from estimation.cart.scenarios import (ESTIMATORS, FILTERS, SCENARIOS, Scenario, applicable, get_scenario,
                                       parse_estimator)


def test_the_four_scenarios_and_their_sensors():
    assert list(SCENARIOS) == ["gaussian", "outliers", "range", "mismatch"]
    assert {k: s.sensor for k, s in SCENARIOS.items()} == {"gaussian": "gaussian", "outliers": "outliers",
                                                           "range": "beacon", "mismatch": "gaussian"}
    assert SCENARIOS["outliers"].sensor_kwargs == {"p_outlier": 0.08, "low": -4.0, "high": 4.0}
    assert SCENARIOS["range"].x0_std == (0.5, 0.1) and SCENARIOS["gaussian"].x0_std == (0.1, 0.1)
    assert SCENARIOS["mismatch"].damping_factor == 4.0 and SCENARIOS["gaussian"].damping_factor == 1.0
    g = SCENARIOS["gaussian"]
    assert (g.steps, g.frame_skip, g.control_amplitude, g.control_period, g.disturbance_std) == (200, 5, 2.0, 4.0, 0.5)


@pytest.mark.parametrize("field", ["steps", "frame_skip"])
def test_a_scenario_needs_a_step_and_a_physics_step(field):
    assert getattr(Scenario("s", **{field: 1}), field) == 1  # the boundary is allowed
    with pytest.raises(ValueError, match=re.escape(f"scenario 's': {field} must be >= 1, got 0")):
        Scenario("s", **{field: 0})


def test_get_scenario_by_name_or_as_given():
    assert get_scenario("range") is SCENARIOS["range"]
    own = dataclasses.replace(SCENARIOS["gaussian"], steps=7)
    assert get_scenario(own) is own
    with pytest.raises(ValueError, match=re.escape("scenario must be one of ['gaussian', 'mismatch', 'outliers', "
                                                   "'range'], got 'rain'")):
        get_scenario("rain")


def test_the_linear_kf_needs_a_linear_sensor_and_the_others_take_any():
    assert FILTERS == ("kf", "ekf", "ukf", "pf", "apf")
    assert [s for s in SCENARIOS if applicable("kf", s)] == ["gaussian", "outliers", "mismatch"]
    assert all(applicable(f, s) for f in FILTERS[1:] for s in SCENARIOS)
    assert not applicable("kf", SCENARIOS["range"]) and applicable("kf", Scenario("x", "outliers"))
    assert not applicable("kf", Scenario("x", "beacon"))


def test_estimators_are_the_truth_the_filters_and_a_lagged_pf():
    assert ESTIMATORS == ("truth", "kf", "ekf", "ukf", "pf", "apf")
    assert [parse_estimator(e) for e in ESTIMATORS] == [(e, 0) for e in ESTIMATORS]
    assert parse_estimator("lag:5") == ("pf", 5)
    assert parse_estimator("lag:1") == ("pf", 1) and parse_estimator("lag:1000") == ("pf", 1000)


@pytest.mark.parametrize("name", ["lag:0", "lag:1001", "lag:x", "lag:", "lag:-3", "lag:2.5"])
def test_a_bad_lag_is_named(name):
    with pytest.raises(ValueError, match=re.escape(f"estimator {name!r}: the lag must be an integer in [1, 1000] "
                                                   "(lag:5)")):
        parse_estimator(name)


def test_an_unknown_estimator_is_named_with_the_choices():
    with pytest.raises(ValueError, match=re.escape("estimator must be one of truth, kf, ekf, ukf, pf, apf or lag:L, "
                                                   "got 'lqr'")):
        parse_estimator("lqr")
