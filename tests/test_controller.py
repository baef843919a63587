"""The sampled controller step: saturation keeps curvature and never exceeds the limit."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from flatdesign.control.controller import ControllerConfig, SampledController
from flatdesign.errors import ParameterError, ParameterTypeError
from flatdesign.control.outer_loop import discretize, pd_loop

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


ANTIWINDUP_RTOL = 1e-12


def _expected_speed_update(cfg, state, pose, accel):
    """``scale``, the scaled wheels and ``clip(scale u + Ts a_t, +-r w_max)`` recomputed from the step's ``a``."""
    from flatdesign.control import inner_loop
    u, theta = float(state[0]), float(pose[2])
    assert abs(u) >= cfg.u_min  # no zero-speed guard in this test: rho is evaluated at u itself
    params = [cfg.wheel_radius, cfg.track_width]
    a_t, omega = inner_loop.feedback_function()(theta, u, accel)
    cmd = np.array(inner_loop.wheel_speed_function()(u, omega, params)).ravel()
    scale = min(1.0, cfg.wheel_speed_max / np.max(np.abs(cmd)))
    v_max = cfg.wheel_radius * cfg.wheel_speed_max
    return scale, scale * cmd, float(np.clip(scale * u + cfg.sample_time * float(a_t), -v_max, v_max))


def test_anti_windup_freezes_integrator_and_follows_applied_speed():
    from flatdesign.control.controller import controller_step_function
    from flatdesign.control.outer_loop import pid_loop
    cfg = ControllerConfig(0.033, 0.16, 6.67, discretize(pid_loop(27.0, 27.0, 9.0), 0.01))
    assert cfg.outer_order == 1
    step = controller_step_function(cfg)
    state = np.array([0.1, 0.03, -0.02])  # u, xi_x, xi_y
    ref = [1.5, 0.0, 0.0, 0.15, -0.015, 0.0]
    # Far from the reference: the wheels saturate.
    pose = [1.7, -0.2, np.pi / 2]
    state_next, wheels, flags, accel, valid = (np.array(v).ravel() for v in step(state, pose, ref, [0.0, 0.0]))
    assert valid[0] == 1
    assert flags[0] == 1
    scale, wheels_expected, u_expected = _expected_speed_update(cfg, state, pose, accel)
    assert scale < 1
    assert_allclose(wheels, wheels_expected, rtol=ANTIWINDUP_RTOL)
    assert state_next[0] == pytest.approx(u_expected, rel=ANTIWINDUP_RTOL)
    assert np.array_equal(state_next[1:], state[1:])  # integrator frozen exactly
    # Close to the reference: no saturation, the integrator runs (xi+ = Ad xi + Bd e) and u+ = u + Ts a_t.
    pose = [1.5, 0.001, np.pi / 2]
    state = np.array([0.15, 0.03, -0.02])
    state_next, wheels, flags, accel, valid = (np.array(v).ravel() for v in step(state, pose, ref, [0.0, 0.0]))
    assert valid[0] == 1
    assert flags[0] == 0
    scale, _, u_expected = _expected_speed_update(cfg, state, pose, accel)
    assert scale == 1.0
    assert state_next[0] == pytest.approx(u_expected, rel=ANTIWINDUP_RTOL)
    e = np.array(pose[:2]) - np.array(ref[:2])
    Ad, Bd = cfg.outer.Ad[0, 0], cfg.outer.Bd[0, 0]
    assert_allclose(state_next[1:], Ad * state[1:] + Bd * e, rtol=ANTIWINDUP_RTOL)


# --------------------------------------------------------------------------- bad input (Python contract)

def _wild_inputs(pose, ref):
    """Finite but absurd samples, and NaN/Inf ones: each must be rejected as bad input."""
    cases = []
    for i in range(3):
        if i == 2:
            continue  # a heading of 1e308 is a legal angle (sin/cos are finite): not an overflow
        for big in (1e308, -1e308):
            p = list(pose); p[i] = big; cases.append((p, ref, (0.0, 0.0)))
    p = [1e308, 1e308, 1e308]; cases.append((p, ref, (0.0, 0.0)))
    for i in range(6):
        for big in (1e308, -1e308, np.nan, np.inf):
            r = list(ref); r[i] = big; cases.append((pose, r, (0.0, 0.0)))
    for big in (1e308, np.nan, -np.inf):
        cases.append((pose, ref, (big, 0.0)))
        cases.append((pose, ref, (0.0, big)))
    cases.append(([np.nan, 0.0, 0.0], ref, (0.0, 0.0)))
    return cases


@pytest.mark.parametrize("outer", ["pd", "pid"])
def test_overflow_is_bad_input_and_is_forgotten(outer):
    """Python mirrors FD_BAD_INPUT: an overflowing (or NaN/Inf) sample gives wheels (0, 0),
    flags False, last_valid False and leaves the state exactly unchanged, so the next
    samples equal those of a twin controller that never saw the bad one."""
    from flatdesign.control.controller import OVERFLOW_LIMIT, STEP_OUTPUTS
    from flatdesign.control.outer_loop import pid_loop
    loop = pd_loop(9.0, 6.0) if outer == "pd" else pid_loop(27.0, 27.0, 9.0)
    cfg = ControllerConfig(0.033, 0.16, 6.67, discretize(loop, 0.01))
    assert cfg.step_function.name_out() == list(STEP_OUTPUTS) and OVERFLOW_LIMIT == 1e30
    pose, ref = [1.52, -0.01, np.pi / 2 + 0.02], [1.5, 0.0, 0.0, 0.15, -0.015, 0.0]
    for bad_pose, bad_ref, bad_dist in _wild_inputs(pose, ref):
        hit, twin = SampledController(cfg), SampledController(cfg)
        for c in (hit, twin):
            c.reset(0.12)
            for _ in range(5):
                c.step(pose, ref)
        assert hit.last_valid
        before = hit.state.copy()
        wheels, flags = hit.step(bad_pose, bad_ref, bad_dist)
        assert not hit.last_valid, (bad_pose, bad_ref, bad_dist)
        assert np.array_equal(wheels, [0.0, 0.0]) and not flags.any()
        assert np.array_equal(hit.state, before) and np.array_equal(hit.state, twin.state)
        for k in range(5):
            p = [pose[0] + 0.01 * k, pose[1], pose[2]]
            w_hit, f_hit = hit.step(p, ref)
            w_twin, f_twin = twin.step(p, ref)
            assert hit.last_valid and np.array_equal(w_hit, w_twin) and np.array_equal(f_hit, f_twin)
            assert np.array_equal(hit.state, twin.state)


def test_large_but_moderate_input_is_still_valid(config):
    """1e20 m/s^2 is absurd but does not overflow: a valid, saturated step, as before."""
    ctrl = SampledController(config)
    ctrl.reset(0.1)
    wheels, flags = ctrl.step([1.5, 0.0, np.pi / 2], [1.5, 0.0, 0.0, 0.15, 1e20, 0.0])
    assert ctrl.last_valid and flags[0]
    assert np.isclose(np.max(np.abs(wheels)), 6.67, rtol=1e-15)
    assert abs(ctrl.state[0]) <= 0.033 * 6.67


def test_step_function_reports_valid_and_selects(config):
    step = config.step_function
    state = np.array([0.1])
    out = [np.array(v).ravel() for v in step(state, [1e308, 0.0, 0.0], [0.0] * 6, [0.0, 0.0])]
    state_next, wheels, flags, _, valid = out
    assert valid[0] == 0 and np.array_equal(state_next, state)
    assert np.array_equal(wheels, [0.0, 0.0]) and np.array_equal(flags, [0.0, 0.0])
