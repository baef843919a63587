"""Metrics on hand-made signals with known answers."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from flatdesign.errors import ParameterError
from flatdesign.simulation.metrics import LIMIT_METRICS, METRIC_NAMES, tracking_metrics

TOL = 1e-12


def test_known_case():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    e = np.array([[0.3, -0.4], [0.0, 0.02], [0.0, 0.005], [0.003, 0.004], [0.0, 0.0]])
    w = np.array([[1.0, -2.0], [3.0, 0.0], [0.0, 0.0], [1.0, 1.0], [9.0, 9.0]])
    m = tracking_metrics(t, e, w, [True, False, False, True, False], actuator_limits=[3.0, 3.0])
    assert set(m) == set(METRIC_NAMES + LIMIT_METRICS)
    assert_allclose(m["max_error_m"], 0.5, atol=TOL)
    assert_allclose(m["max_error_per_channel_m"], [0.3, 0.4], atol=TOL)
    assert m["settling_time_s"] == 1.0 and m["settled"]
    assert_allclose(m["steady_state_mean_error_m"], (0.005 + 0.005 + 0.0) / 3, atol=TOL)
    assert_allclose(m["iae_m_s"], 0.5 * (0.5 + 0.02) + 0.5 * (0.02 + 0.005) + 0.5 * (0.005 + 0.005)
                    + 0.5 * 0.005, atol=TOL)
    # last sample's wheels are not held over any interval
    assert_allclose(m["actuator_energy"], 5.0 + 9.0 + 0.0 + 2.0, atol=TOL)
    assert m["peak_actuators"] == [9.0, 9.0] and not m["actuator_limit_respected"]
    assert m["max_actuator_fraction"] == 3.0
    assert m["saturated_fraction"] == 0.4


def test_per_actuator_limits_and_three_channels():
    t = np.arange(3.0)
    e = np.array([[0.0, 0.0, 0.02], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    m = tracking_metrics(t, e, [[1.0, 0.5], [2.0, -0.4], [0.0, 0.0]], None, [2.0, 0.5])
    assert m["max_error_m"] == 0.02 and m["settling_time_s"] == 0.0
    assert m["max_actuator_fraction"] == 1.0 and m["actuator_limit_respected"]


def test_never_above_tolerance():
    t = np.linspace(0, 1, 11)
    m = tracking_metrics(t, np.full((11, 2), 0.001))
    assert m["settling_time_s"] == 0.0
    assert_allclose(m["steady_state_mean_error_m"], np.hypot(0.001, 0.001), atol=TOL)


def test_never_settles():
    t = np.linspace(0, 10, 11)
    m = tracking_metrics(t, np.column_stack([np.linspace(0, 1, 11), np.zeros(11)]))
    assert m["settling_time_s"] == 10.0 and not m["settled"]
    assert np.isnan(m["steady_state_mean_error_m"])


def test_limit_is_exact():
    # The controller clamps after scaling, so even one ulp above the limit is a violation.
    over = tracking_metrics([0.0, 1.0], np.zeros((2, 2)), [[6.670000000000001, 0.0], [0.0, 0.0]], None, [6.67] * 2)
    at = tracking_metrics([0.0, 1.0], np.zeros((2, 2)), [[6.67, -6.67], [0.0, 0.0]], None, [6.67] * 2)
    assert not over["actuator_limit_respected"] and at["actuator_limit_respected"]


@pytest.mark.parametrize("t, e", [([0.0, 1.0], np.zeros((3, 2))), ([1.0, 0.0], np.zeros((2, 2)))])
def test_bad_shapes(t, e):
    with pytest.raises(ParameterError):
        tracking_metrics(t, e)
