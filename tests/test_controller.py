"""The sampled controller step: saturation keeps curvature and never exceeds the limit; bad input,
outliers and windup never leave the controller in a state it cannot recover from."""

import dataclasses

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from flatdesign.control.controller import (
    AGE_NEVER,
    OVERFLOW_LIMIT,
    STEP_OUTPUTS,
    ControllerConfig,
    SampledController,
    controller_step_function,
)
from flatdesign.control.inner_loop import inner_loop
from flatdesign.control.outer_loop import discretize, make_outer_loop, pd_loop, pid_loop
from flatdesign.errors import ParameterError, ParameterTypeError
from flatdesign.plants import ddwmr

CURVATURE_RTOL = 1e-12
ANTIWINDUP_RTOL = 1e-12
#: A command recomputed from its gains: rounding of a few terms of order 1.
COMMAND_ATOL = 1e-12
PARAMS = (0.033, 0.16, 6.67)
REF = [1.5, 0.0, 0.0, 0.15, -0.015, 0.0]


@pytest.fixture
def config():
    return ddwmr.controller_config(*PARAMS, discretize(pd_loop(9.0, 6.0), 0.01))


@pytest.mark.parametrize("seed", range(5))
def test_saturation_is_exact_and_keeps_curvature(config, seed):
    rng = np.random.default_rng(seed)
    ctrl = SampledController(config)
    for _ in range(200):
        ctrl.reset(rng.uniform(-0.2, 0.2))
        pose = [*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]
        ref = [*rng.uniform(-2, 2, 2), *rng.uniform(-0.2, 0.2, 2), *rng.uniform(-1, 1, 2)]
        wheels, flags = ctrl.step(pose, ref)
        assert np.max(np.abs(wheels)) <= 6.67
        if flags[0]:
            assert np.isclose(np.max(np.abs(wheels)), 6.67, rtol=1e-15)


def test_saturated_wheels_are_a_scaled_copy(config):
    ctrl = SampledController(config)
    ctrl.reset(0.1)
    free = SampledController(ddwmr.controller_config(0.033, 0.16, 1e3, config.outer))
    free.reset(0.1)
    pose = [1.7, -0.2, np.pi / 2]
    w_sat, flags = ctrl.step(pose, REF)
    w_free, _ = free.step(pose, REF)
    assert flags[0]
    # The curvature omega / v = (2 / d) (w_R - w_L) / (w_R + w_L) is that of the unsaturated command.
    curvature = lambda w: (w[0] - w[1]) / (w[0] + w[1])  # noqa: E731
    assert_allclose(curvature(w_sat), curvature(w_free), rtol=CURVATURE_RTOL)
    assert abs(curvature(w_sat)) > 0.1  # a real turn, not a trivial straight line



#: The car's parameters (wheelbase, steering_max, speed_max), with different speed and steering limits.
CAR_PARAMS = (0.26, 0.3, 0.6)
#: A car reference 0.5 m to the robot's left (it drives along +x at 0.3 m/s): a sharp turn is asked.
CAR_TURN_REF = [0.0, 0.5, 0.3, 0.0, 0.0, 0.0]


@pytest.fixture
def car_config():
    from flatdesign.plants import car
    return ControllerConfig(car.MODEL, CAR_PARAMS, discretize(pd_loop(16.0, 8.0), 0.01))


def test_clip_flags_saturation_when_one_actuator_saturates():
    """The clip rule: each actuator clipped on its own, and the flag set as soon as any one is clipped."""
    from flatdesign.control.controller import saturate
    x = ca.SX.sym("x", 2)
    act, _, saturated = saturate(x, [1.0, 2.0], "clip")
    f = ca.Function("sat", [x], [act, saturated])
    for cmd, expected, flag in [([0.5, -1.5], [0.5, -1.5], 0), ([-3.0, 0.5], [-1.0, 0.5], 1),
                                ([0.5, 2.5], [0.5, 2.0], 1), ([3.0, -3.0], [1.0, -2.0], 1)]:
        a, s = (np.array(v).ravel() for v in f(cmd))
        assert a.tolist() == expected and s[0] == flag, cmd


def test_car_steering_alone_saturating_sets_the_flag(car_config):
    """The car's speed actuator is the speed state, bounded by its limit: only the steering saturates
    in practice, so the flag (which stops the integrator) must come from the steering alone."""
    ctrl = SampledController(car_config)
    ctrl.reset(0.3)
    act, flags = ctrl.step([0.0, 0.0, 0.0], CAR_TURN_REF)
    assert abs(act[0]) < CAR_PARAMS[2] and abs(act[1]) == CAR_PARAMS[1]
    assert flags[0]
    ctrl.reset(0.3)
    act, flags = ctrl.step([0.0, 0.0, 0.0], [0.0, 0.002, 0.3, 0.0, 0.0, 0.0])  # a gentle turn
    assert abs(act[1]) < CAR_PARAMS[1] and not flags[0]


def test_car_limits_each_act_on_their_own_actuator(car_config):
    """Speed limit 0.6 m/s, steering limit 0.3 rad: the steering is clipped at 0.3 rad, a speed of
    0.5 m/s (above the steering's number) passes unclipped, and the speed state is bounded by 0.6 m/s."""
    _, steering_max, speed_max = CAR_PARAMS
    assert car_config.inner.actuator_names == ("v_cmd", "delta")
    assert car_config.ranges.high == (speed_max, steering_max)
    ctrl = SampledController(car_config)
    ctrl.reset(0.5)
    act, flags = ctrl.step([0.0, 0.0, 0.0], [0.0, 0.5, 0.5, 0.0, 0.0, 0.0])
    assert flags[0] and act[0] == 0.5 and act[1] == steering_max
    ctrl.reset(0.5)
    act, flags = ctrl.step([0.0, 0.0, 0.0], [0.0, 0.0, 0.5, 0.0, 0.0, 0.0])  # on the reference
    assert not flags[0] and act.tolist() == [0.5, 0.0]
    assert car_config.initial_state(5.0)[0] == speed_max and car_config.initial_state(-5.0)[0] == -speed_max

def test_start_from_rest_is_finite_and_flagged(config):
    ctrl = SampledController(config)
    ctrl.reset(0.0)
    wheels, flags = ctrl.step([0.0, 0.0, 0.0], [0.5, 0.5, 0.0, 0.0, 0.0, 0.0])
    assert np.all(np.isfinite(wheels)) and flags[1]


@pytest.mark.parametrize("direction", [1, -1])
def test_guard_at_rest_uses_the_design_direction(direction):
    """At u = 0 rho is evaluated at direction * u_min: a reverse design turns the reverse way."""
    cfg = ddwmr.controller_config(*PARAMS, discretize(pd_loop(9.0, 6.0), 0.01), direction=direction)
    ctrl = SampledController(cfg)
    ctrl.reset(0.0)
    # Reference to the left of the robot: forward driving turns left (omega > 0), reverse turns right.
    wheels, flags = ctrl.step([0.0, 0.0, 0.0], [0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    omega = 0.033 * (wheels[0] - wheels[1]) / 0.16
    assert flags[1] and np.sign(omega) == direction


@pytest.mark.parametrize("direction", [1, -1])
@pytest.mark.parametrize("name", ["default", "dynamic"])
def test_guard_at_rest_turns_the_design_direction_way_for_either_guarded_quantity(name, direction):
    """The guard's sign at zero is the design's, whether the guarded speed is a prolongation state
    (kinematic DDWMR: u) or a plant state (dynamic DDWMR: v). From rest with the reference to the
    left, a forward design turns left (right wheel ahead: w_R > w_L, tau_R > tau_L), a reverse one right."""
    from flatdesign.simulation.design import load_design
    cfg = dataclasses.replace(load_design(name).controller_config(), direction=direction)
    ctrl = SampledController(cfg)
    ctrl.reset()
    ref = np.zeros(cfg.inner.reference_size)
    ref[1] = 0.5
    act, flags = ctrl.step(np.zeros(len(cfg.inner.plant_states)), ref)
    assert cfg.inner.actuator_names[0].endswith("_R") and cfg.inner.actuator_names[1].endswith("_L")
    assert flags[1] and np.sign(act[0] - act[1]) == direction


@pytest.mark.parametrize("kwargs, error", [
    (dict(params=(-1.0, 0.16, 6.67)), ParameterError),
    (dict(params=(0.033, 0.16, float("nan"))), ParameterError),
    (dict(params=(0.033, "0.16", 6.67)), ParameterTypeError),
    (dict(direction=0), ParameterError),
    (dict(outer=object()), ParameterTypeError),
    (dict(jump_margin=0.0), ParameterError),
])
def test_config_validation(config, kwargs, error):
    fields = dict(model=ddwmr.MODEL, params=PARAMS, outer=config.outer)
    fields.update(kwargs)
    with pytest.raises(error):
        ControllerConfig(**fields)


def test_outer_loop_order_must_fit_the_plant(config):
    from flatdesign.plants import ddwmr_dynamic  # relative degree 3
    if not hasattr(ddwmr_dynamic, "MODEL"):
        pytest.skip("the dynamic DDWMR has no PlantModel yet")
    with pytest.raises(ParameterError, match="order 3"):
        ControllerConfig(ddwmr_dynamic.MODEL, tuple(ddwmr_dynamic.MODEL.parameter(k).plausible[0]
                                                    for k in ddwmr_dynamic.MODEL.parameter_keys), config.outer)


def _expected_speed_update(cfg, state, pose, accel):
    """``scale``, the scaled wheels and ``clip(u_applied + Ts a_t, +-r w_max)`` recomputed from the step's ``v``."""
    loop = inner_loop(ddwmr.MODEL)
    u = float(state[0])
    assert abs(u) >= cfg.guard_floor  # no zero-speed guard in this test: rho is evaluated at u itself
    a_t, omega = np.array(loop.feedback(pose, [u], accel, cfg.params)).ravel()
    cmd = np.array(loop.actuator_commands(pose, [u, omega], cfg.params)).ravel()
    scale = min(1.0, 6.67 / np.max(np.abs(cmd)))
    v_max = 0.033 * 6.67
    applied = 0.033 * (scale * cmd).sum() / 2  # the speed of the applied wheels
    return scale, scale * cmd, float(np.clip(applied + cfg.sample_time * a_t, -v_max, v_max))


def _state(cfg, u, xi, y_last=(0.0, 0.0), age=AGE_NEVER):
    return np.array([u, *xi, *y_last, age])


def test_anti_windup_freezes_integrator_and_follows_applied_speed():
    cfg = ddwmr.controller_config(*PARAMS, discretize(pid_loop(27.0, 27.0, 9.0), 0.01))
    assert cfg.outer_order == 1 and cfg.state_layout["xi"] == slice(1, 3)
    step = controller_step_function(cfg)
    state = _state(cfg, 0.1, (0.03, -0.02))
    # Far from the reference: the wheels saturate.
    pose = [1.7, -0.2, np.pi / 2]
    state_next, wheels, flags, accel, valid = (np.array(v).ravel() for v in step(state, pose, REF, [0.0, 0.0]))
    assert valid[0] == 1 and flags[0] == 1
    scale, wheels_expected, u_expected = _expected_speed_update(cfg, state, pose, accel)
    assert scale < 1
    assert_allclose(wheels, wheels_expected, rtol=ANTIWINDUP_RTOL)
    assert state_next[0] == pytest.approx(u_expected, rel=ANTIWINDUP_RTOL)
    assert np.array_equal(state_next[1:3], state[1:3])  # integrator frozen exactly
    # Close to the reference: no saturation, the integrator runs (xi+ = Ad xi + Bd e) and u+ = u + Ts a_t.
    pose = [1.5, 0.001, np.pi / 2]
    state = _state(cfg, 0.15, (0.03, -0.02))
    state_next, wheels, flags, accel, valid = (np.array(v).ravel() for v in step(state, pose, REF, [0.0, 0.0]))
    assert valid[0] == 1 and flags[0] == 0
    scale, _, u_expected = _expected_speed_update(cfg, state, pose, accel)
    assert scale == 1.0
    assert state_next[0] == pytest.approx(u_expected, rel=ANTIWINDUP_RTOL)
    e = np.array(pose[:2]) - np.array(REF[:2])
    Ad, Bd = cfg.outer.Ad[0, 0], cfg.outer.Bd[0, 0]
    assert_allclose(state_next[1:3], Ad * state[1:3] + Bd * e, rtol=ANTIWINDUP_RTOL)


def test_velocity_error_uses_the_prolongation_state():
    """e' = u n(theta) - p_d': changing u alone changes the command by k_v * delta(u n(theta))."""
    cfg = ddwmr.controller_config(*PARAMS, discretize(pd_loop(9.0, 6.0), 0.01))
    step = cfg.step_function
    pose = [1.5, 0.0, np.pi / 2]
    a1 = np.array(step(_state(cfg, 0.15, ()), pose, REF, [0, 0])[3]).ravel()
    a2 = np.array(step(_state(cfg, 0.10, ()), pose, REF, [0, 0])[3]).ravel()
    # kd = 6: the command's y component differs by -6 * (0.10 - 0.15) = +0.3, x by 0 (heading along y)
    assert_allclose(a2 - a1, [0.0, 0.3], atol=1e-12)



def test_order_three_command_uses_every_derivative_gain():
    """The dynamic DDWMR's jerk command ``Dd e + k_1 e' + k_2 e''``: each error derivative moved alone (by the
    position, the speed, the yaw rate and the force state) changes the command by its own gain times its
    change (y' = v n(theta), y'' = (f / m) n + v omega n^perp, m = 1 kg)."""
    from flatdesign.control.controller import derivative_gains
    from flatdesign.simulation.design import load_design
    cfg = load_design("dynamic").controller_config()
    assert [s.name for s in cfg.inner.plant_states] == ["p_x", "p_y", "theta", "v", "omega"]
    assert dict(zip(cfg.model.parameter_keys, cfg.params))["mass"] == 1.0
    gains = derivative_gains(cfg.outer)
    assert gains == pytest.approx((-34.15, -7.531), rel=1e-12) and cfg.outer_order == 0
    step = cfg.step_function
    ref = np.zeros(cfg.inner.reference_size)
    ref[[0, 3]] = 1.5, 0.15  # on the robot, moving along +y at its speed
    base = np.array([1.5, 0.0, np.pi / 2, 0.15, 0.0])  # heading +y: n = (0, 1), n^perp = (-1, 0)

    def command(x, force=0.0):
        out = [np.array(v).ravel() for v in step(cfg.initial_state(force), x, ref, [0.0, 0.0])]
        assert out[4][0] == 1
        return out[3]

    c0 = command(base)
    moved = {"e": (base + [0.01, 0, 0, 0, 0], 0.0, [-61.49 * 0.01, 0.0]),
             "e'": (base + [0, 0, 0, -0.05, 0], 0.0, [0.0, gains[0] * -0.05]),
             "e'' (yaw rate)": (base + [0, 0, 0, 0, 0.1], 0.0, [gains[1] * -0.15 * 0.1, 0.0]),
             "e'' (force)": (base, 0.05, [0.0, gains[1] * 0.05])}
    for what, (x, force, expected) in moved.items():
        assert_allclose(command(x, force) - c0, expected, atol=COMMAND_ATOL, err_msg=what)


# --------------------------------------------------------------------------- bad input (Python contract)

def _wild_inputs(pose, ref):
    """Finite but absurd samples, and NaN/Inf ones: each must be rejected as bad input."""
    cases = []
    for i in range(3):
        if i == 2:
            continue  # a heading of 1e308 is a legal angle (sin/cos are finite): not an overflow
        for big in (1e308, -1e308):
            p = list(pose)
            p[i] = big
            cases.append((p, ref, (0.0, 0.0)))
    cases.append(([1e308, 1e308, 1e308], ref, (0.0, 0.0)))
    for i in range(6):
        for big in (1e308, -1e308, np.nan, np.inf):
            r = list(ref)
            r[i] = big
            cases.append((pose, r, (0.0, 0.0)))
    for big in (1e308, np.nan, -np.inf):
        cases.append((pose, ref, (big, 0.0)))
        cases.append((pose, ref, (0.0, big)))
    cases.append(([np.nan, 0.0, 0.0], ref, (0.0, 0.0)))
    cases.append(([0.0, 0.0, np.nan], ref, (0.0, 0.0)))
    return cases


OUTER_LOOPS = {
    "pd": pd_loop(9.0, 6.0),
    "pid": pid_loop(27.0, 27.0, 9.0),
    # strictly proper part (D = 0): a NaN in e reaches only xi, never the command directly
    "strictly_proper": make_outer_loop([-4.0, -1.0], [1.0, 4.0, 6.0]),
    "lead": make_outer_loop([-20.0, -9.0], [0.1, 1.0]),
    "filtered_pid": make_outer_loop([-9.0, -27.0, -27.0], [0.02, 1.0, 0.0]),
}


@pytest.mark.parametrize("outer", sorted(OUTER_LOOPS))
def test_bad_input_is_rejected_before_it_touches_the_state(outer):
    """Python mirrors FD_BAD_INPUT: an overflowing (or NaN/Inf) sample gives wheels (0, 0), flags
    False, last_valid False and leaves the state exactly unchanged (for every shape of G), so
    the next samples equal those of a twin controller that never saw the bad one."""
    cfg = ddwmr.controller_config(*PARAMS, discretize(OUTER_LOOPS[outer], 0.01))
    assert cfg.step_function.name_out() == list(STEP_OUTPUTS) and OVERFLOW_LIMIT == 1e30
    pose = [1.52, -0.01, np.pi / 2 + 0.02]
    for bad_pose, bad_ref, bad_dist in _wild_inputs(pose, REF):
        hit, twin = SampledController(cfg), SampledController(cfg)
        for c in (hit, twin):
            c.reset(0.12)
            for _ in range(5):
                c.step(pose, REF)
        assert hit.last_valid
        before = hit.state.copy()
        wheels, flags = hit.step(bad_pose, bad_ref, bad_dist)
        assert not hit.last_valid, (bad_pose, bad_ref, bad_dist)
        assert np.array_equal(wheels, [0.0, 0.0]) and not flags.any()
        assert np.array_equal(hit.state, before) and np.array_equal(hit.state, twin.state)
        for k in range(5):
            p = [pose[0] + 0.001 * k, pose[1], pose[2]]
            w_hit, f_hit = hit.step(p, REF)
            w_twin, f_twin = twin.step(p, REF)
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
    state = config.initial_state(0.1)
    out = [np.array(v).ravel() for v in step(state, [1e308, 0.0, 0.0], [0.0] * 6, [0.0, 0.0])]
    state_next, wheels, flags, _, valid = out
    assert valid[0] == 0 and np.array_equal(state_next, state)
    assert np.array_equal(wheels, [0.0, 0.0]) and np.array_equal(flags, [0.0, 0.0, 0.0])


# --------------------------------------------------------------------------- outliers and extreme starts

def test_initial_speed_beyond_the_rim_speed_is_clamped(config):
    """fd_init's contract in Python: any finite initial speed gives a state the controller recovers from."""
    for speed in (3.3e28, -1e29, 1e300):
        state = config.initial_state(speed)
        assert abs(state[0]) == pytest.approx(0.033 * 6.67)
        ctrl = SampledController(config)
        ctrl.reset(speed)
        ctrl.step([1.5, 0.0, np.pi / 2], REF)
        assert ctrl.last_valid


def test_a_position_jump_is_flagged_and_held(config):
    """A jump the robot cannot make in one sample is bad input: flagged, the state held but for its counter."""
    ctrl = SampledController(config)
    ctrl.reset(0.15)
    pose = [1.5, 0.0, np.pi / 2]
    ctrl.step(pose, REF)
    before = ctrl.state.copy()
    age = config.state_layout["age"]
    out = [np.array(v).ravel() for v in config.step_function(before, [101.5, 0.0, np.pi / 2], REF, [0, 0])]
    assert out[4][0] == 0 and out[2][2] == 1  # invalid, flagged implausible
    wheels, _ = ctrl.step([101.5, 0.0, np.pi / 2], REF)
    assert not ctrl.last_valid and np.array_equal(wheels, [0.0, 0.0])
    mask = np.ones(before.size, bool)
    mask[age] = False
    assert np.array_equal(ctrl.state[mask], before[mask]) and ctrl.state[age][0] == before[age][0] + 1
    # a small, plausible move is accepted and resets the counter
    ctrl.step([1.5, 0.0015, np.pi / 2], REF)
    assert ctrl.last_valid and ctrl.state[age][0] == 0


def test_a_displacement_that_stays_is_accepted_eventually(config):
    """A real displacement (the robot was carried 0.5 m) is accepted once the robot could have got there."""
    ctrl = SampledController(config)
    ctrl.reset(0.15)
    ctrl.step([1.5, 0.0, np.pi / 2], REF)
    moved = [2.0, 0.0, np.pi / 2]
    v_ts = 0.033 * 6.67 * 0.01
    rejected = 0
    while True:
        ctrl.step(moved, REF)
        if ctrl.last_valid:
            break
        rejected += 1
        assert rejected < 1000
    # accepted at the first sample with (age + 1) V Ts + margin >= 0.5 m
    assert rejected == int(np.ceil((0.5 - config.jump_margin) / v_ts)) - 1


def test_integral_state_is_bounded():
    """|Cd xi| never exceeds the integral limit, however long a (plausible, unsaturating) error persists.

    The robot is held 0.1 m behind a reference that stands still, facing it: the speed state
    climbs to the rim speed, the wheels sit exactly at their limit (not above: no saturation
    flag), so conditional integration alone would let the integrator wind up without end."""
    G = pid_loop(27.0, 27.0, 9.0)
    ref = [1.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    finals = {}
    for limit in (None, 0.5):
        cfg = ddwmr.controller_config(*PARAMS, discretize(G, 0.01), integral_limit=limit)
        ctrl = SampledController(cfg)
        ctrl.reset(0.15)
        Cd = cfg.outer.Cd.ravel()
        for _ in range(3000):
            _, flags = ctrl.step([1.4, 0.0, 0.0], ref)
            assert not flags[0]
            if limit is not None:
                xi = ctrl.state[cfg.state_layout["xi"]]
                assert abs(Cd @ xi[:1]) <= limit * (1 + 1e-12) and abs(Cd @ xi[1:]) <= limit * (1 + 1e-12)
        finals[limit] = abs(Cd @ ctrl.state[cfg.state_layout["xi"]][:1])
    assert finals[0.5] == pytest.approx(0.5)  # it did reach the limit
    assert finals[None] > 50  # without it: 81 m/s^2 after 30 s, and growing



def test_integral_limit_is_shared_by_every_integrating_state():
    """With two integrators (G = -(12 s^3 + 54 s^2 + 108 s + 81) / s^2, error poles at -3) both outer-loop
    states carry the command: the limit is split between them, so their sum ``|Cd xi|`` stays within it too.
    The robot is held 0.1 m behind a reference at rest, as above: both states wind up to their bounds."""
    G = make_outer_loop([-12.0, -54.0, -108.0, -81.0], [1.0, 0.0, 0.0])
    limit = 0.5
    cfg = ddwmr.controller_config(*PARAMS, discretize(G, 0.01), integral_limit=limit)
    n = cfg.outer_order
    Cd = cfg.outer.Cd.ravel()
    assert n == 2 and np.all(Cd != 0)
    ctrl = SampledController(cfg)
    ctrl.reset(0.15)
    peak = 0.0
    for _ in range(1500):
        _, flags = ctrl.step([1.4, 0.0, 0.0], [1.5, 0.0, 0.0, 0.0, 0.0, 0.0])
        assert not flags[0]
        xi = ctrl.state[cfg.state_layout["xi"]]
        peak = max(peak, abs(Cd @ xi[:n]), abs(Cd @ xi[n:]))
    assert peak <= limit * (1 + 1e-12)
    assert peak == pytest.approx(limit)  # it did reach the limit

def test_designs_bound_the_integrator_by_the_command_authority():
    """The default integral limit is derived from the design: the command change the actuators can realize."""
    from flatdesign.simulation.design import load_design
    design = load_design("default")
    limit = design.controller_config().integral_limit
    # The speed state may go from 0.15 m/s (the reference) to -r w_max within one sample: (0.15 + 0.22) / 0.01.
    assert limit == pytest.approx((0.15 + 0.033 * 6.67) / 0.01, rel=1e-6)
