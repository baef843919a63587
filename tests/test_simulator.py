"""Simulator: RK4 plant, eq. 43 in continuous time, singular starts, reverse, lemniscate, saturation."""

import dataclasses
import math

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from flatdesign import inner_loop
from flatdesign.controller import SampledController
from flatdesign.design import Disturbance, load_design
from flatdesign.metrics import simulation_metrics
from flatdesign.outer_loop import error_system
from flatdesign.references import Circle, FunctionReference, Lemniscate
from flatdesign.simulator import plant_step_function, simulate, simulate_continuous

RK4_TOL = 1e-9          # m / rad over one sample
LINEAR_TOL = 1e-6       # m, brief: eq. 43 to 1e-6 m
PATH_EQUAL_TOL = 1e-12


@pytest.fixture(scope="module")
def default():
    return load_design("default")


def short(design, duration, **changes):
    return dataclasses.replace(design, duration=duration, **changes)


@pytest.mark.parametrize("wheels", [(5.0, 5.0), (6.0, -2.0), (-3.0, 4.0)])
def test_rk4_matches_solve_ivp(wheels):
    params = [0.033, 0.16]
    f = inner_loop.model_b_function()
    x0 = np.array([0.3, -0.1, 0.7])
    Ts = 0.05
    ref = solve_ivp(lambda t, x: np.array(f(x, wheels, params)).reshape(-1), (0, Ts), x0,
                    rtol=1e-10, atol=1e-12, method="DOP853").y[:, -1]
    got = np.array(plant_step_function(Ts, 4)(x0, wheels, params)).reshape(-1)
    assert_allclose(got, ref, atol=RK4_TOL)


def test_object_path_equals_fast_path(default):
    d = short(default, 5.0)
    fast = simulate(d)
    slow = simulate(d, controller=SampledController(d.controller_config()), fast=False)
    assert_allclose(slow.pose, fast.pose, atol=PATH_EQUAL_TOL)
    assert_allclose(slow.u, fast.u, atol=PATH_EQUAL_TOL)


def _linear_prediction(design, t):
    sys = error_system(design.controller.transfer_function)
    p0 = np.array(design.initial.pose[:2])
    th0, u0 = design.initial.pose[2], design.initial.speed
    ref0 = design.reference.evaluate([0.0])[0]
    e0 = p0 - ref0[:2]
    ed0 = u0 * np.array([math.cos(th0), math.sin(th0)]) - ref0[2:4]
    out = []
    for axis in range(2):
        x0 = np.zeros(sys.nstates)
        x0[0], x0[1] = e0[axis], ed0[axis]
        out.append(control.initial_response(sys, T=t, X0=x0).outputs[0])
    return np.column_stack(out)


@pytest.mark.parametrize("ctl", [dict(type="pd", kp=2.0, kd=3.0, ki=0.0), dict(type="pid", kp=3.0, ki=0.5, kd=3.0)])
def test_continuous_error_is_linear_prediction(default, ctl):
    # Unsaturated regime: start close to the reference with a slow-enough loop.
    d = short(default, 20.0, controller=dataclasses.replace(default.controller, **ctl),
              initial=dataclasses.replace(default.initial, pose=(1.55, -0.03, math.pi / 2 + 0.1), speed=0.14))
    res = simulate_continuous(d)
    assert not res.flags.any(), "test must stay unsaturated and away from u = 0"
    assert_allclose(res.error, _linear_prediction(d, res.t), atol=LINEAR_TOL)


def test_continuous_step_disturbance_forced_response(default):
    d = short(default, 10.0, controller=dataclasses.replace(default.controller, type="pd", kp=2.0, kd=3.0, ki=0.0),
              initial=dataclasses.replace(default.initial, pose=(1.5, 0.0, math.pi / 2), speed=0.15))
    n = np.array([0.01, -0.02])
    res = simulate_continuous(d, disturbance=lambda t: n)
    sys = error_system(d.controller.transfer_function)
    # W_f = 1/(s^2 - G): add the disturbance as an input to the e'' row
    B = np.zeros((sys.nstates, 1))
    B[1, 0] = 1.0
    forced = control.ss(sys.A, B, sys.C[0:1], 0)
    for axis in range(2):
        y = control.forced_response(forced, T=res.t, U=np.full(res.t.size, n[axis])).outputs
        assert_allclose(res.error[:, axis], y, atol=LINEAR_TOL)


@pytest.mark.parametrize("pose, speed", [((1.7, -0.2, math.pi / 2), 0.0), ((1.5, 0.0, math.pi / 2), 0.0),
                                         ((1.5, 0.0, -math.pi / 2), 0.0)])
def test_from_rest_no_nan_and_converges(default, pose, speed):
    d = short(default, 60.0, initial=dataclasses.replace(default.initial, pose=pose, speed=speed))
    res = simulate(d)
    assert np.all(np.isfinite(res.pose)) and np.all(np.isfinite(res.wheels))
    m = simulation_metrics(res)
    assert m["settled"] and m["wheel_limit_respected"]


def test_reverse_driving_converges(default):
    # the circle driven backwards: robot heading opposite to the path tangent, u < 0
    d = short(default, 60.0, controller=dataclasses.replace(default.controller, direction=-1),
              initial=dataclasses.replace(default.initial, pose=(1.7, -0.2, -math.pi / 2), speed=-0.1))
    res = simulate(d)
    m = simulation_metrics(res)
    assert m["settled"] and m["wheel_limit_respected"]
    assert np.all(res.u[-100:] < 0)


def test_lemniscate_tracking(default):
    d = short(default, 120.0, reference=Lemniscate(size=1.0, period=60.0),
              initial=dataclasses.replace(default.initial, pose=(0.1, -0.1, 0.8), speed=0.05))
    m = simulation_metrics(simulate(d))
    assert m["settled"] and m["steady_state_mean_error_m"] < 1e-3 and m["wheel_limit_respected"]


def test_callable_reference_equals_circle(default):
    circle = Circle(radius=1.5, speed=0.15)
    func = FunctionReference(lambda t: tuple(circle.evaluate([t])[0].reshape(3, 2)))
    a = simulate(short(default, 3.0))
    b = simulate(short(default, 3.0, reference=func))
    assert_allclose(a.pose, b.pose, atol=PATH_EQUAL_TOL)


@pytest.mark.parametrize("limit", [3.0, 6.67])
def test_saturation_never_exceeded(default, limit):
    d = short(default, 30.0, robot=dataclasses.replace(default.robot, wheel_speed_max=limit))
    res = simulate(d)
    assert np.max(np.abs(res.wheels)) <= limit * (1 + 1e-12)
    assert res.flags[:, 0].any()


def test_disturbance_and_noise_reach_controller(default):
    d = short(default, 30.0, disturbance=Disturbance(type="gaussian", std=0.05, seed=3, bandwidth_hz=2.0))
    clean, noisy = simulate(short(default, 30.0)), simulate(d)
    assert np.max(np.abs(noisy.pose - clean.pose)) > 1e-4
    assert np.all(np.isfinite(noisy.pose))


def test_model_mismatch_changes_path(default):
    d = short(default, 10.0)
    a, b = simulate(d), simulate(d, plant_params=[0.035, 0.16])
    assert np.max(np.abs(a.pose - b.pose)) > 1e-3
