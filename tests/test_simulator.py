"""Simulator: RK4 plant, eq. 43 in continuous time, the sampled-data prediction, singular starts, reverse,
lemniscate, saturation, shared outer-loop law and named CasADi functions."""

import dataclasses
import math

import control
import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from flatdesign.control.controller import SampledController, controller_step_function
from flatdesign.control.inner_loop import inner_loop
from flatdesign.control.outer_loop import error_system, sampled_error_matrix
from flatdesign.errors import ParameterError, ParameterTypeError
from flatdesign.plants import ddwmr
from flatdesign.simulation.design import load_design
from flatdesign.simulation.metrics import simulation_metrics
from flatdesign.simulation.noise import Disturbance, MeasurementNoise
from flatdesign.simulation.references import Circle, FunctionReference, Lemniscate
from flatdesign.simulation.simulator import (
    _closed_loop_function,
    _continuous_rhs,
    plant_integrator,
    plant_step_function,
    simulate,
    simulate_continuous,
)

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
    params = [0.033, 0.16, 6.67]
    f = inner_loop(ddwmr.MODEL).actuated_dynamics
    x0 = np.array([0.3, -0.1, 0.7])
    Ts = 0.05
    ref = solve_ivp(lambda t, x: np.array(f(x, wheels, params)).reshape(-1), (0, Ts), x0,
                    rtol=1e-10, atol=1e-12, method="DOP853").y[:, -1]
    got = np.array(plant_step_function(ddwmr.MODEL, Ts, 4)(x0, wheels, params)).reshape(-1)
    assert_allclose(got, ref, atol=RK4_TOL)


def test_object_path_equals_fast_path(default):
    d = short(default, 5.0)
    fast = simulate(d)
    slow = simulate(d, controller=SampledController(d.controller_config()), fast=False)
    assert_allclose(slow.state, fast.state, atol=PATH_EQUAL_TOL)
    assert_allclose(slow.prolongation[:, 0], fast.prolongation[:, 0], atol=PATH_EQUAL_TOL)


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
              initial=default.initial.replace(pose=(1.55, -0.03, math.pi / 2 + 0.1), speed=0.14))
    res = simulate_continuous(d)
    assert not res.flags.any(), "test must stay unsaturated and away from u = 0"
    assert_allclose(res.error, _linear_prediction(d, res.t), atol=LINEAR_TOL)


def test_continuous_step_disturbance_forced_response(default):
    d = short(default, 10.0, controller=dataclasses.replace(default.controller, type="pd", kp=2.0, kd=3.0, ki=0.0),
              initial=default.initial.replace(pose=(1.5, 0.0, math.pi / 2), speed=0.15))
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
    d = short(default, 60.0, initial=default.initial.replace(pose=pose, speed=speed))
    res = simulate(d)
    assert np.all(np.isfinite(res.state)) and np.all(np.isfinite(res.actuators))
    m = simulation_metrics(res)
    assert m["settled"] and m["actuator_limit_respected"]


def test_reverse_driving_converges(default):
    # the circle driven backwards: robot heading opposite to the path tangent, u < 0
    d = short(default, 60.0, controller=dataclasses.replace(default.controller, direction=-1),
              initial=default.initial.replace(pose=(1.7, -0.2, -math.pi / 2), speed=-0.1))
    res = simulate(d)
    m = simulation_metrics(res)
    assert m["settled"] and m["actuator_limit_respected"]
    assert np.all(res.prolongation[-100:, 0] < 0)


def test_lemniscate_tracking(default):
    d = short(default, 120.0, reference=Lemniscate(size=1.0, period=60.0),
              initial=default.initial.replace(pose=(0.1, -0.1, 0.8), speed=0.05))
    m = simulation_metrics(simulate(d))
    assert m["settled"] and m["steady_state_mean_error_m"] < 1e-3 and m["actuator_limit_respected"]



def test_dynamic_design_settles():
    """The order-3 loop of the dynamic DDWMR (gains on e, e' and e'') catches up from 0.5 m behind within
    4 s and stays within the settling band, its torques within their limits."""
    d = short(load_design("dynamic"), 4.0)
    res = simulate(d)
    assert res.error_norm[0] == pytest.approx(0.5)
    m = simulation_metrics(res)
    assert m["settled"] and m["actuator_limit_respected"]

def test_callable_reference_equals_circle(default):
    circle = Circle(radius=1.5, speed=0.15)
    func = FunctionReference(lambda t: tuple(circle.jet([t], 2)[0]))
    a = simulate(short(default, 3.0))
    b = simulate(short(default, 3.0, reference=func))
    assert_allclose(a.state, b.state, atol=PATH_EQUAL_TOL)


@pytest.mark.parametrize("limit", [3.0, 6.67])
def test_saturation_never_exceeded(default, limit):
    d = short(default, 30.0, plant=default.plant.replace(wheel_speed_max=limit),
              initial=default.initial.replace(speed=min(0.1, 0.9 * 0.033 * limit)))  # within the rim speed
    res = simulate(d)
    assert np.max(np.abs(res.actuators)) <= limit * (1 + 1e-12)
    assert res.flags[:, 0].any()


@pytest.mark.parametrize("what", ["disturbance", "noise"])
def test_disturbance_and_noise_reach_controller(default, what):
    change = ({"disturbance": Disturbance(type="gaussian", std=0.05, seed=3, bandwidth_hz=2.0)} if what == "disturbance"
              else {"noise": MeasurementNoise(std=(0.002, 0.002, 0.005), seed=4)})
    d = short(default, 30.0, **change)
    clean, perturbed = simulate(short(default, 30.0)), simulate(d)
    assert np.max(np.abs(perturbed.state - clean.state)) > 1e-4
    assert np.all(np.isfinite(perturbed.state))
    # the noise is on the measurement only: the true pose is integrated from the plant, never noisy itself
    steps = np.abs(np.diff(perturbed.state[:, :2], axis=0)).max()
    assert steps <= 0.033 * 6.67 * 0.01 * (1 + 1e-9)


def test_model_mismatch_changes_path(default):
    d = short(default, 10.0)
    a, b = simulate(d), simulate(d, plant_params=[0.035, 0.16])
    assert np.max(np.abs(a.state - b.state)) > 1e-3


# --------------------------------------------------------------------------- sampled loop vs sampled-data prediction

def _sampled_prediction(design, n):
    """Linear sampled-data prediction: ``x_{k+1} = M x_k`` per axis, ``x = [e, e', xi]``, ``xi_0 = 0``."""
    M = sampled_error_matrix(design.controller.transfer_function, design.controller.sample_time,
                             design.controller.discretization)
    ref0 = design.reference.evaluate([0.0])[0]
    th0, u0 = design.initial.pose[2], design.initial.speed
    e0 = np.array(design.initial.pose[:2]) - ref0[:2]
    ed0 = u0 * np.array([math.cos(th0), math.sin(th0)]) - ref0[2:4]
    out = np.empty((n, 2))
    for axis in range(2):
        x = np.zeros(M.shape[0])
        x[0], x[1] = e0[axis], ed0[axis]
        for k in range(n):
            out[k, axis] = x[0]
            x = M @ x
    return out


def _near_start(design, Ts, ctl):
    return short(design, 20.0, controller=dataclasses.replace(design.controller, sample_time=Ts, **ctl),
                 initial=design.initial.replace(pose=(1.55, -0.03, math.pi / 2 + 0.1), speed=0.14))


@pytest.mark.parametrize("ctl", [dict(type="pd", kp=2.0, kd=3.0, ki=0.0), dict(type="pid", kp=3.0, ki=0.5, kd=3.0)])
def test_sampled_error_is_sampled_data_prediction(default, ctl):
    # The sampled-data model (outer_loop.sampled_error_matrix) holds the commanded acceleration a_k over a
    # sample (ZOH double integrator). The real loop holds the wheel speeds, i.e. the speed u_k and the rate
    # omega_k: the robot drives an arc, and its speed jumps to u_k + Ts a_t at the next sample. Both give the
    # same velocity at t_{k+1} to O(Ts^2), but the arc misses the tangential part of the held acceleration in
    # the position, (Ts^2 / 2) a_t per sample. Summed over the run that is at most (Ts / 2) sum_k Ts |a_t,k|
    # = (Ts / 2) TV(u) (total variation of the speed state), an O(Ts) bound, which the stable error dynamics
    # do not amplify here (observed: 0.5 of the bound for PD and PID, Ts = 5-50 ms).
    deviations = {}
    for Ts in (0.01, 0.02):
        d = _near_start(default, Ts, ctl)
        res = simulate(d)
        assert not res.flags.any(), "test must stay unsaturated and away from u = 0"
        dev = np.max(np.abs(res.error - _sampled_prediction(d, res.t.size)))
        bound = 0.5 * Ts * np.sum(np.abs(np.diff(res.prolongation[:, 0])))
        assert dev <= bound, (Ts, dev, bound)
        deviations[Ts] = dev
    # ... and the deviation is the first-order sampling effect: it halves with the sample time.
    assert 1.8 <= deviations[0.02] / deviations[0.01] <= 2.2


# --------------------------------------------------------------------------- shared laws, named functions

def test_continuous_loop_uses_the_controllers_outer_law(default):
    # PD: G_p = -kp (no state) in both loops, so the continuous loop's command a must equal the
    # sampled controller's for the same pose, speed and reference (one law, in controller.py).
    d = short(default, 1.0, controller=dataclasses.replace(default.controller, type="pd", kp=2.0, kd=3.0, ki=0.0))
    f, n = _continuous_rhs(d)
    assert n == 0
    config = d.controller_config()
    step = controller_step_function(config)
    rng = np.random.default_rng(0)
    for _ in range(20):
        pose = [*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]
        u = rng.uniform(0.05, 0.2)
        ref = rng.uniform(-1, 1, 6)
        dist = rng.uniform(-0.1, 0.1, 2)
        _, _, a_cont = f([*pose, u], ref, dist, d.plant.vector)
        _, _, _, a_samp, _ = step(config.initial_state(u), pose, ref, dist)
        assert_allclose(np.array(a_cont).ravel(), np.array(a_samp).ravel(), rtol=1e-14, atol=1e-14)
        # and the velocity term is there: a different speed gives a different command
        _, _, _, a_other, _ = step(config.initial_state(u + 0.05), pose, ref, dist)
        assert np.max(np.abs(np.array(a_other) - np.array(a_samp))) > 1e-3


def test_loop_functions_have_named_inputs_and_outputs(default):
    config = default.controller_config()
    F = _closed_loop_function(default.model, config.step_function, config.state_size, 1, config.sample_time, 4)
    assert F.name() == "fd_closed_loop"
    assert F.name_in() == ["z", "ref", "disturbance", "noise", "params"]
    assert F.name_out() == ["z_next", "out"]
    f, _ = _continuous_rhs(default)
    assert f.name() == "fd_continuous_loop"
    assert f.name_in() == ["X", "ref", "disturbance", "params"]
    assert f.name_out() == ["X_dot", "actuators", "command"]


# --------------------------------------------------------------------------- bad input in the fast path

def _wild_disturbance(design, k0):
    """The design's disturbance with one finite but overflowing sample (1e308 m/s^2) at k0."""
    t = design.sample_times()
    dist = design.disturbance.samples(t, design.controller.sample_time).copy()
    dist[k0, 0] = 1e308
    return dist


def test_fast_path_rejects_an_overflowing_sample_like_the_python_loop(default):
    """The mapaccum closed loop applies the same bad-input rule as SampledController.step:
    wheels 0 and flags clear on the wild sample, state unchanged, same trajectory."""
    d = short(default, 12.0)
    k0 = 300
    dist = _wild_disturbance(d, k0)
    fast = simulate(d, disturbance=dist)
    slow = simulate(d, disturbance=dist, fast=False)
    nominal = simulate(d)
    assert np.array_equal(fast.actuators[k0], [0.0, 0.0]) and not fast.flags[k0].any()
    assert np.array_equal(fast.state[k0 + 1], fast.state[k0]) and fast.prolongation[k0 + 1, 0] == fast.prolongation[k0, 0]
    assert np.max(np.abs(fast.state - slow.state)) <= PATH_EQUAL_TOL
    assert np.max(np.abs(fast.actuators - slow.actuators)) <= PATH_EQUAL_TOL
    assert np.array_equal(fast.flags, slow.flags)
    assert np.array_equal(fast.state[:k0 + 1], nominal.state[:k0 + 1])
    assert np.all(np.isfinite(fast.state)) and np.max(np.abs(fast.error[-100:])) < 1e-2


def _first_outputs(step, n_out):
    """``step`` cut down to its first ``n_out`` outputs (the old four-output interface)."""
    import casadi as ca
    sx = step.sx_in()
    return ca.Function("old_step", sx, step(*sx)[:n_out], step.name_in(), step.name_out()[:n_out])


def test_casadi_step_controller_requires_the_five_outputs(default):
    from flatdesign.errors import ParameterTypeError
    from flatdesign.simulation.simulator import CasadiStepController
    step = default.controller_config().step_function
    size = step.size1_in(0)
    with pytest.raises(ParameterTypeError, match="valid"):
        CasadiStepController(_first_outputs(step, 4), size)
    ctrl = CasadiStepController(step, size)
    ctrl.reset(0.1)
    wheels, flags = ctrl.step([1e308, 0.0, 0.0], [0.0] * 6)
    assert not ctrl.last_valid and np.array_equal(wheels, [0.0, 0.0]) and not flags.any()
    assert np.array_equal(ctrl.state, ctrl.initial_state(0.1))


def test_simulate_accepts_a_name_or_a_path(default, tmp_path):
    """simulate("file.toml") works like the rest of the API (it raised AttributeError)."""
    from importlib import resources
    path = tmp_path / "mine.toml"
    path.write_text((resources.files("flatdesign") / "designs" / "default.toml").read_text().replace(
        "duration = 300.0", "duration = 2.0"))
    by_path, by_design = simulate(str(path)), simulate(short(default, 2.0))
    assert np.array_equal(by_path.state, by_design.state)
    assert simulate("paper").state.shape == (30001, 3)


def test_initial_speed_beyond_the_rim_speed_is_rejected(default):
    from flatdesign.errors import ParameterError
    with pytest.raises(ParameterError, match="initial: u = -1 is beyond what the actuators can deliver"):
        dataclasses.replace(default, initial=default.initial.replace(speed=-1.0))
    with pytest.raises(ParameterError, match="initial.speed"):
        default.initial.replace(speed=-1e29)


# --------------------------------------------------------------------------- outliers in closed loop

@pytest.mark.parametrize("jump", [100.0, 1e3, 1e6, -1e6])
def test_one_outlier_is_forgotten_within_twice_the_settling_time(default, jump):
    """One sample of the measured x jumps by ``jump`` m (a localization glitch). It used to wind up
    the integrator: 20 s to recover after 100 m, 235 s after 1 km, never after 1e6 m. Now the
    measurement is implausible (the robot cannot move that far in one sample): bad input, the state
    is held, and the loop is back within 0.01 m in at most twice the design's settling time."""
    from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M
    d = short(default, 40.0)
    nominal = simulate(d)
    settling = simulation_metrics(nominal)["settling_time_s"]
    k0 = 1000  # at 10 s, in steady state
    noise = np.zeros((d.n_samples, 3))
    noise[k0, 0] = jump
    hit = simulate(d, noise=noise)
    assert hit.rejected[k0] and hit.rejected.sum() == 1
    assert np.array_equal(hit.actuators[k0], [0.0, 0.0])
    late = np.flatnonzero(hit.error_norm > SETTLING_TOLERANCE_M)
    late = late[late > k0]
    back = (late[-1] + 1 - k0) * d.controller.sample_time if late.size else 0.0
    assert back <= 2 * settling
    # and it is the same loop afterwards: the deviation from the nominal run dies out
    assert np.max(np.abs(hit.state[-100:, :2] - nominal.state[-100:, :2])) < 1e-4


# --------------------------------------------------------------------------- the exact held-input flow

FLOW_ROUNDING = 2e-14  # m / rad: rounding of 64 RK4 substeps of unit-size states
RK4_VISIBLE = 1e-11    # RK4 with 32 substeps this far from the flow: its error dominates rounding


def _random_samples(model, n=60, seed=3):
    loop = inner_loop(model)
    rng = np.random.default_rng(seed)
    values = np.array([p.plausible for p in model.parameters])
    for k in range(n):
        x = rng.uniform(-2, 2, len(loop.plant_states))
        params = rng.uniform(values[:, 0], values[:, 1])
        limits = np.array(loop.ranges(params).high)
        act = rng.uniform(-1, 1, len(loop.actuators)) * limits
        if k % 4 == 0:
            act[:] = act[0]  # equal actuators: zero turn rate for two wheels (sinc at 0)
        if k % 4 == 1:
            act[:] = 0.0
        yield x, act, params


@pytest.mark.parametrize("plant", ["ddwmr", "car"])
def test_exact_flow_is_the_limit_of_rk4(plant):
    from flatdesign import registry
    model = registry.get(plant)
    exact, fine, coarse = (plant_step_function(model, 0.01, s) for s in (None, 64, 32))
    assert exact.name() == "fd_plant_step" and plant_integrator(model) == "exact flow"
    for x, act, params in _random_samples(model):
        e, f, c = (np.array(g(x, act, params)).ravel() for g in (exact, fine, coarse))
        assert np.all(np.isfinite(e))
        if np.abs(c - e).max() > RK4_VISIBLE:
            # a fast turn within the sample: RK4 converges to the flow at fourth order (halving the step
            # divides its error by 16), not to something else that is merely close
            assert 12 < np.abs(c - e).max() / np.abs(f - e).max() < 20
        else:
            # a gentle sample: halving RK4's step brings it closer to the flow, down to rounding
            assert np.abs(f - e).max() <= np.abs(c - e).max() / 8 + FLOW_ROUNDING


def test_variable_period_flow_equals_the_fixed_one():
    f_fixed = plant_step_function(ddwmr.MODEL, 0.037)
    f_var = plant_step_function(ddwmr.MODEL, None)
    x, act, p = [0.3, -0.2, 1.1], [5.0, 2.0], [0.033, 0.16, 6.67]
    assert np.array_equal(np.array(f_fixed(x, act, p)), np.array(f_var(x, act, p, 0.037)))


def test_plant_without_a_flow_takes_rk4_substeps():
    from flatdesign import registry
    model = registry.get("ddwmr_dynamic")
    assert plant_integrator(model) == "RK4, 4 substeps" and plant_integrator(model, 7) == "RK4, 7 substeps"
    x = np.linspace(0.1, 0.5, len(inner_loop(model).plant_states))
    act = np.ones(len(inner_loop(model).actuators))
    params = [np.mean(p.plausible) for p in model.parameters]
    assert np.array_equal(np.array(plant_step_function(model, 0.01)(x, act, params)),
                          np.array(plant_step_function(model, 0.01, 4)(x, act, params)))


@pytest.mark.parametrize("substeps, error", [(0, ParameterError), (101, ParameterError), (2.0, ParameterTypeError),
                                             (True, ParameterTypeError)])
def test_substeps_are_bounded(default, substeps, error):
    with pytest.raises(error, match="substeps: expected an integer in \\[1, 100\\]"):
        simulate(short(default, 0.1), substeps=substeps)


def test_a_refuted_flow_is_never_simulated():
    from flatdesign.errors import PlantDescriptionError
    from flatdesign.symbolic.plant import HeldInputFlow, PlantModel
    m = ddwmr
    wrong = HeldInputFlow(m.h, (m.p_x + m.v * m.h * sp.cos(m.theta), m.p_y + m.v * m.h * sp.sin(m.theta),
                                m.theta + m.omega * m.h))  # Euler: not the flow
    plant = dataclasses.replace(m.plant(), held_flow=wrong)
    model = PlantModel(name="euler_ddwmr", description="wrong flow", flat_plant=lambda: plant,
                       parameters=m.MODEL.parameters, initial=m.MODEL.initial, command_names=m.COMMAND_NAMES)
    with pytest.raises(PlantDescriptionError, match="held_flow: expected the exact flow .* got one that is refuted"):
        plant_step_function(model, 0.01)
    assert plant_step_function(model, 0.01, 4).name() == "fd_plant_step"  # RK4 asked for explicitly still works
