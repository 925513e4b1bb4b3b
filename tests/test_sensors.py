"""The cart's sensor models (sim.sensors): readings worked by hand from given draws, the
likelihoods term by term, the parameters' edges, and which σ and beacon ``make_sensor`` takes
from an MJCF model.

The draws come from :class:`Draws`, a stand-in for numpy's ``Generator`` that hands out given
numbers, so a reading is a hand-worked value: ``x + σ·n`` for the normal draw ``n``.
"""

import math

import mujoco
import numpy as np
import pytest

from sim.sensors import BeaconRange, GaussianPosition, OutlierPosition, make_sensor, model_sigma

LOG_2PI = math.log(2 * math.pi)


class Draws:
    """A Generator that returns given numbers: ``random`` and ``uniform`` from ``u``, ``standard_normal``
    from ``n`` (one at a time, or ``size`` of them)."""

    def __init__(self, u=(), n=()):
        self.u, self.n = list(u), list(n)

    def random(self):
        return self.u.pop(0)

    def uniform(self, low, high):
        return low + self.u.pop(0) * (high - low)

    def standard_normal(self, size=None):
        if size is None:
            return self.n.pop(0)
        return np.array([self.n.pop(0) for _ in range(size)])


def log_normal(z, mu, sigma):
    return -0.5 * ((z - mu) / sigma) ** 2 - 0.5 * LOG_2PI - math.log(sigma)


def cart_like(noise: str = 'noise="0.2"', site: str = '<site name="beacon" pos="1.5 -0.4 0"/>') -> mujoco.MjModel:
    """A slider with a position sensor (its MJCF ``noise`` attribute as given) and a beacon site."""
    return mujoco.MjModel.from_xml_string(f"""
        <mujoco><worldbody>{site}
          <body><joint name="slider" type="slide"/><geom size="0.1"/></body></worldbody>
          <sensor><jointpos name="position" joint="slider" {noise}/>
                  <jointvel name="velocity" joint="slider" noise="0.3"/></sensor></mujoco>""")


def test_gaussian_position_reading_likelihood_and_jacobian():
    s = GaussianPosition(0.2)
    assert s.R.tolist() == [[pytest.approx(0.04)]] and s.H(np.zeros(2)).tolist() == [[1.0, 0.0]]
    assert s.sample(np.array([0.7, -1.0]), Draws(n=[1.5])).tolist() == [pytest.approx(0.7 + 0.2 * 1.5)]
    states = np.array([[0.7, 0.0], [1.0, 3.0]])
    assert s.h(states).tolist() == [[0.7], [1.0]]
    assert s.logpdf(np.array([0.9]), states) == pytest.approx([log_normal(0.9, 0.7, 0.2), log_normal(0.9, 1.0, 0.2)],
                                                               rel=1e-12)


def test_default_noise_is_five_centimetres():
    # models/cart.xml's noise attribute, and the σ the filters assume when none is given
    assert GaussianPosition().sigma == OutlierPosition().sigma == BeaconRange().sigma == 0.05
    o = OutlierPosition()
    assert (o.p_outlier, o.low, o.high) == (0.08, -4.0, 4.0)
    assert (BeaconRange().bx, BeaconRange().by) == (0.5, 1.0)


@pytest.mark.parametrize("make", [GaussianPosition, OutlierPosition, lambda sigma: BeaconRange(sigma=sigma)])
def test_sigma_must_be_positive(make):
    with pytest.raises(ValueError, match=r"sigma must be > 0, got 0\.0"):
        make(sigma=0.0)
    assert make(sigma=1e-9).sigma == 1e-9


def test_outlier_share_and_range_edges():
    assert OutlierPosition(p_outlier=0.0).p_outlier == 0.0  # no outliers: the Gaussian sensor
    for p in (1.0, -0.1):
        with pytest.raises(ValueError, match=rf"p_outlier must be in \[0, 1\), got {p}"):
            OutlierPosition(p_outlier=p)
    with pytest.raises(ValueError, match=r"outlier range must have high > low, got \[2.0, 2.0\]"):
        OutlierPosition(low=2.0, high=2.0)


def test_outlier_readings_from_given_draws():
    s = OutlierPosition(0.1, p_outlier=0.25, low=-2.0, high=6.0)
    x = np.array([0.7, 0.0])
    assert s.sample(x, Draws(u=[0.1, 0.75])).tolist() == [-2.0 + 0.75 * 8.0]  # an outlier: uniform on [low, high]
    assert s.sample(x, Draws(u=[0.25], n=[-2.0])).tolist() == [pytest.approx(0.5)]  # u = p: an inlier


def test_outlier_likelihood_is_the_mixture():
    s = OutlierPosition(0.1, p_outlier=0.25, low=-2.0, high=6.0)
    states = np.array([[0.7, 0.0], [3.0, 0.0]])
    for z in (0.8, -2.0, 6.0):  # both ends of the outlier range count
        want = [math.log(0.75 * math.exp(log_normal(z, mu, 0.1)) + 0.25 / 8.0) for mu in (0.7, 3.0)]
        assert s.logpdf(np.array([z]), states) == pytest.approx(want, rel=1e-9), z
    # outside [low, high]: only an inlier can read it
    assert s.logpdf(np.array([6.5]), states) == pytest.approx(
        [math.log(0.75) + log_normal(6.5, mu, 0.1) for mu in (0.7, 3.0)], rel=1e-12)
    none = OutlierPosition(0.1, p_outlier=0.0)
    assert none.logpdf(np.array([0.8]), states) == pytest.approx(GaussianPosition(0.1).logpdf(np.array([0.8]), states),
                                                                 rel=1e-15)


def test_beacon_range_by_hand():
    s = BeaconRange((0.5, 1.0), 0.2)  # at x = 1.25 the beacon is 0.75 along and 1.0 across: 1.25 away
    x = np.array([1.25, 2.0])
    assert s.R.tolist() == [[pytest.approx(0.04)]]
    assert s.h(x).tolist() == [1.25]
    assert s.H(x).tolist() == [[pytest.approx(0.6), 0.0]]  # d range / dx = 0.75 / 1.25, nothing in v
    assert s.sample(x, Draws(n=[-0.5])).tolist() == [pytest.approx(1.25 - 0.1)]
    states = np.array([[1.25, 0.0], [0.5, 0.0]])
    assert s.logpdf(np.array([1.3]), states) == pytest.approx([log_normal(1.3, 1.25, 0.2), log_normal(1.3, 1.0, 0.2)],
                                                              rel=1e-12)


@pytest.mark.parametrize("sensor", [GaussianPosition(0.2), OutlierPosition(0.2, p_outlier=0.5), BeaconRange(sigma=0.2)],
                         ids=["gaussian", "outliers", "beacon"])
def test_a_reading_needs_x_alone(sensor):
    # every model reads the position: a state of x alone reads as [x, v] does, with the same draws
    alone = sensor.sample(np.array([0.7]), Draws(u=[0.9], n=[1.5]))
    assert np.array_equal(alone, sensor.sample(np.array([0.7, -3.0]), Draws(u=[0.9], n=[1.5])))
    assert alone.shape == (1,)


@pytest.mark.parametrize("sensor", [GaussianPosition(), OutlierPosition(), BeaconRange()],
                         ids=["gaussian", "outliers", "beacon"])
def test_empty_readings_and_states_are_refused(sensor):
    with pytest.raises(ValueError, match=r"^z must be a non-empty 1-D array, got shape \(0,\)$"):
        sensor.logpdf(np.zeros(0), np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"^state must hold \[x, v\], got shape \(0,\)$"):
        sensor.sample(np.zeros(0), Draws(u=[0.0], n=[0.0]))
    if isinstance(sensor, BeaconRange):  # its Jacobian reads the state; the others' is constant
        with pytest.raises(ValueError, match=r"^state must hold \[x, v\], got shape \(0,\)$"):
            sensor.H(np.zeros(0))


def test_model_sigma_reads_the_mjcf_noise_attribute():
    model = cart_like()
    assert model_sigma(model) == pytest.approx(0.2)
    assert model_sigma(model, "velocity") == pytest.approx(0.3)
    assert model_sigma(model, "nothing") is None
    assert model_sigma(cart_like(noise="")) is None  # no noise attribute: 0, not a σ


def test_make_sensor_takes_sigma_and_beacon_from_the_model():
    model = cart_like()
    g = make_sensor("gaussian", model)
    assert type(g) is GaussianPosition and g.sigma == pytest.approx(0.2)
    assert make_sensor("gaussian", model, sigma=0.4).sigma == 0.4  # given wins
    assert make_sensor("gaussian").sigma == 0.05
    assert make_sensor("gaussian", cart_like(noise="")).sigma == 0.05  # the model has none: the default
    o = make_sensor("outliers", model, p_outlier=0.3)
    assert type(o) is OutlierPosition and (o.sigma, o.p_outlier) == (pytest.approx(0.2), 0.3)
    b = make_sensor("beacon", model)
    assert (b.bx, b.by, b.sigma) == (1.5, pytest.approx(-0.4), pytest.approx(0.2))
    b = make_sensor("beacon", model, sigma=0.4)
    assert (b.bx, b.by, b.sigma) == (1.5, pytest.approx(-0.4), 0.4)
    b = make_sensor("beacon", model, beacon=(2.0, 3.0))  # a given beacon wins over the site
    assert (b.bx, b.by, b.sigma) == (2.0, 3.0, pytest.approx(0.2))
    b = make_sensor("beacon")
    assert (b.bx, b.by, b.sigma) == (0.5, 1.0, 0.05)
    with pytest.raises(ValueError, match=r"sensor must be one of \['beacon', 'gaussian', 'outliers'\], got 'sonar'"):
        make_sensor("sonar")


def test_beacon_from_model_site():
    b = BeaconRange.from_model(cart_like())
    assert (b.bx, b.by, b.sigma) == (1.5, pytest.approx(-0.4), 0.05)
    b = BeaconRange.from_model(cart_like(site='<site name="lamp" pos="-1 2 0"/>'), sigma=0.3, site="lamp")
    assert (b.bx, b.by, b.sigma) == (-1.0, 2.0, 0.3)
