"""estimation.maze.compass: the wrapped normal on the heading error, worked by hand."""

import math

import numpy as np
import pytest

from estimation.maze.compass import compass_logpdf

NORM = math.log(0.2 * math.sqrt(2 * math.pi))  # sd 0.2: log(σ √(2π)) = -0.6905


def test_the_log_density_by_hand():
    # yaw 1.3 against 1.0: an error of 0.3, 1.5 sd; -0.5 * 2.25 - log(0.2 sqrt(2 pi)) = -0.4345
    assert compass_logpdf(1.3, 1.0, 0.2) == pytest.approx(-1.125 - NORM, rel=1e-12)
    assert compass_logpdf(1.0, 1.0, 0.2) == pytest.approx(-NORM, rel=1e-12)  # the peak, 1.9947 density
    assert math.exp(compass_logpdf(0.7, 1.0, 0.2)) == pytest.approx(0.6476, abs=1e-4)  # symmetric


def test_the_error_wraps_at_pi():
    # pi - 0.05 against -pi + 0.05 is 0.1 apart, not 2 pi - 0.1
    assert compass_logpdf(math.pi - 0.05, -math.pi + 0.05, 0.2) == pytest.approx(-0.125 - NORM, rel=1e-12)
    assert compass_logpdf(-math.pi + 0.05, math.pi - 0.05, 0.2) == pytest.approx(-0.125 - NORM, rel=1e-12)
    assert compass_logpdf(1.0 + 4 * math.pi, 1.0, 0.2) == pytest.approx(-NORM, abs=1e-12)
    # an error of exactly pi wraps to -pi: the far side, the least likely
    assert compass_logpdf(math.pi, 0.0, 0.2) == pytest.approx(-0.5 * (math.pi / 0.2) ** 2 - NORM, rel=1e-12)


def test_it_broadcasts_over_yaws_and_headings():
    yaw = np.array([[0.0, 0.1, 0.2]])
    heading = np.array([[0.0], [0.2]])
    out = compass_logpdf(yaw, heading, 0.1)
    assert out.shape == (2, 3)
    norm = math.log(0.1 * math.sqrt(2 * math.pi))
    assert out == pytest.approx(np.array([[0.0, -0.5, -2.0], [-2.0, -0.5, 0.0]]) - norm, abs=1e-12)
    assert compass_logpdf([0, 1], 0.0, 1.0).dtype == np.float64
