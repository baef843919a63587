"""The sampled controller step: saturation keeps curvature and never exceeds the limit."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from flatdesign.controller import ControllerConfig, SampledController
from flatdesign.errors import ParameterError, ParameterTypeError
from flatdesign.outer_loop import discretize, pd_loop

CURVATURE_RTOL = 1e-12


@pytest.fixture
def config():
    return ControllerConfig(0.033, 0.16, 6.67, discretize(pd_loop(9.0, 6.0), 0.01))


@pytest.mark.parametrize("seed", range(5))
def test_saturation_is_exact_and_keeps_curvature(config, seed):
    rng = np.random.default_rng(seed)
    ctrl = SampledController(config)
    for _ in range(200):
        ctrl.reset(rng.uniform(-0.3, 0.3))
        pose = [*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]
        ref = [*rng.uniform(-2, 2, 2), *rng.uniform(-0.2, 0.2, 2), *rng.uniform(-1, 1, 2)]
        wheels, flags = ctrl.step(pose, ref)
        assert np.max(np.abs(wheels)) <= 6.67
        if flags[0]:
            assert np.isclose(np.max(np.abs(wheels)), 6.67, rtol=1e-15)


def test_saturated_wheels_are_a_scaled_copy(config):
    ctrl = SampledController(config)
    ctrl.reset(0.1)
    unsat = ControllerConfig(0.033, 0.16, 1e6, config.outer)
    free = SampledController(unsat)
    free.reset(0.1)
    pose, ref = [1.7, -0.2, np.pi / 2], [1.5, 0.0, 0.0, 0.15, -0.015, 0.0]
    w_sat, flags = ctrl.step(pose, ref)
    w_free, _ = free.step(pose, ref)
    assert flags[0]
    assert_allclose(w_sat[0] / w_sat[1], w_free[0] / w_free[1], rtol=CURVATURE_RTOL)


def test_start_from_rest_is_finite_and_flagged(config):
    ctrl = SampledController(config)
    ctrl.reset(0.0)
    wheels, flags = ctrl.step([0.0, 0.0, 0.0], [0.5, 0.5, 0.0, 0.0, 0.0, 0.0])
    assert np.all(np.isfinite(wheels)) and flags[1]


@pytest.mark.parametrize("kwargs, error", [
    (dict(wheel_radius=-1.0), ParameterError),
    (dict(wheel_speed_max=float("nan")), ParameterError),
    (dict(track_width="0.16"), ParameterTypeError),
    (dict(direction=0), ParameterError),
    (dict(outer=object()), ParameterTypeError),
])
def test_config_validation(config, kwargs, error):
    fields = dict(wheel_radius=0.033, track_width=0.16, wheel_speed_max=6.67, outer=config.outer)
    fields.update(kwargs)
    with pytest.raises(error):
        ControllerConfig(**fields)
