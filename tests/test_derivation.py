"""The derivations: each map against its known closed form, both charts, for every built-in plant."""

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from flatdesign import registry
from flatdesign.plants import car, car_trailer, ddwmr, ddwmr_dynamic, planar_vtol
from flatdesign.symbolic.derivation import derive_model
from flatdesign.symbolic.plant import jet_symbol
from flatdesign.symbolic.proofs import is_identically_zero

ODE_RTOL = 1e-11
MAP_RTOL = 1e-7  # flat maps evaluated on an ODE solution: limited by the solver's accuracy

th, u, v, om = ddwmr.theta, ddwmr.u, ddwmr.v, ddwmr.omega
r, d = ddwmr.r, ddwmr.d


def test_prolonged_system_is_class_one(ddwmr_derivation):
    D = ddwmr_derivation
    assert D.prolonged.state == (ddwmr.p_x, ddwmr.p_y, th, u)
    assert D.prolonged.inputs == (ddwmr.a_t, om)
    assert D.prolonged.dynamics == (u * sp.cos(th), u * sp.sin(th), om, ddwmr.a_t)
    assert D.relative_degrees == (2, 2)


def test_feedback_rho_closed_form(ddwmr_derivation):
    D = ddwmr_derivation
    ax, ay = D.command
    assert is_identically_zero(D.feedback[ddwmr.a_t] - (ax * sp.cos(th) + ay * sp.sin(th)))
    assert is_identically_zero(D.feedback[om] - (ay * sp.cos(th) - ax * sp.sin(th)) / u)
    assert D.determinant == u
    assert D.singular_set == (u,)


def test_wheel_speeds_are_right_handed(ddwmr_derivation):
    D = ddwmr_derivation
    wR, wL = D.actuator_inverse[ddwmr.w_R], D.actuator_inverse[ddwmr.w_L]
    # theta' = r (w_R - w_L) / d and v = r (w_R + w_L) / 2
    assert is_identically_zero(r * (wR - wL) / d - om)
    assert is_identically_zero(r * (wR + wL) / 2 - v)


@pytest.mark.parametrize("chart, sign", [("forward", 1), ("reverse", -1)])
def test_flat_maps_closed_form(ddwmr_derivation, chart, sign):
    c = next(c for c in ddwmr_derivation.charts if c.name == chart)
    x1, y1 = jet_symbol(ddwmr.p_x, 1), jet_symbol(ddwmr.p_y, 1)
    x2, y2 = jet_symbol(ddwmr.p_x, 2), jet_symbol(ddwmr.p_y, 2)
    speed = sp.sqrt(x1**2 + y1**2)
    assert is_identically_zero(c.state[u] - sign * speed)
    assert is_identically_zero(c.inputs[ddwmr.a_t] - sign * (x1 * x2 + y1 * y2) / speed)
    assert is_identically_zero(c.inputs[om] - (x1 * y2 - y1 * x2) / speed**2)
    assert is_identically_zero(sp.cos(c.state[th]) - sign * x1 / speed)


@pytest.mark.parametrize("direction", [1, -1])
def test_flat_maps_rebuild_a_simulated_trajectory(direction):
    """Numeric complement of the symbolic round trip: integrate model A, rebuild from p."""
    v_of_t = lambda t: direction * (0.3 + 0.1 * np.sin(t))  # noqa: E731
    vdot = lambda t: direction * 0.1 * np.cos(t)  # noqa: E731
    om_of_t = lambda t: 0.5 * np.cos(0.7 * t)  # noqa: E731

    def f(t, x):
        return [v_of_t(t) * np.cos(x[2]), v_of_t(t) * np.sin(x[2]), om_of_t(t)]

    ts = np.linspace(0, 8, 50)
    sol = solve_ivp(f, (0, 8), [0.1, -0.2, 2.5], t_eval=ts, rtol=ODE_RTOL, atol=1e-12)
    x, y, theta = sol.y
    p_dot = np.stack([v_of_t(ts) * np.cos(theta), v_of_t(ts) * np.sin(theta)], axis=1)
    p_ddot = np.stack([vdot(ts) * np.cos(theta) - v_of_t(ts) * om_of_t(ts) * np.sin(theta),
                       vdot(ts) * np.sin(theta) + v_of_t(ts) * om_of_t(ts) * np.cos(theta)], axis=1)
    maps = ddwmr.flat_map(p_dot, p_ddot, r=0.033, d=0.16, direction=direction)
    assert_allclose(np.cos(maps["theta"]), np.cos(theta), atol=MAP_RTOL)
    assert_allclose(np.sin(maps["theta"]), np.sin(theta), atol=MAP_RTOL)
    assert_allclose(maps["u"], v_of_t(ts), rtol=MAP_RTOL)
    assert_allclose(maps["a_t"], vdot(ts), rtol=MAP_RTOL, atol=1e-12)
    assert_allclose(maps["omega"], om_of_t(ts), rtol=MAP_RTOL)
    wR, wL = maps["wheels"].T
    assert_allclose(0.033 * (wR - wL) / 0.16, om_of_t(ts), rtol=MAP_RTOL)
    assert_allclose(0.033 * (wR + wL) / 2, v_of_t(ts), rtol=MAP_RTOL)


def test_zero_speed_conventions():
    maps = ddwmr.flat_map([0.0, 0.0], [1.0, 2.0], r=0.033, d=0.16)
    assert maps["a_t"][0] == 0.0 and maps["omega"][0] == 0.0
    assert np.all(maps["wheels"] == 0.0)
    assert np.all(np.isfinite(maps["theta"]))


def test_jacobians_match_derivatives(ddwmr_derivation):
    D = ddwmr_derivation
    J = D.jacobians["feedback_wrt_command"]
    ax, ay = D.command
    assert is_identically_zero(J[1, 0] + sp.sin(th) / u)
    assert is_identically_zero(J[0, 1] - sp.sin(th))
    Jx = D.jacobians["feedback_wrt_state"]
    assert is_identically_zero(Jx[1, 3] + (ay * sp.cos(th) - ax * sp.sin(th)) / u**2)
    for chart in D.charts:
        assert D.jacobians[f"{chart.name}_state_wrt_jet"].shape == (4, 6)


def test_dynamic_model_goes_through_the_same_pipeline(dynamic_derivation):
    D = dynamic_derivation
    assert D.relative_degrees == (3, 3)
    assert len(D.prolonged.state) == 6
    assert D.singular_set == (sp.Symbol("v", real=True),)


# ----------------------------------------------------------------- every built-in plant

#: (relative degrees, det M) of each built-in plant, derived by hand.
EXPECTED = {
    "ddwmr": ((2, 2), ddwmr.u),
    "ddwmr_dynamic": ((3, 3), ddwmr_dynamic.v / (ddwmr_dynamic.m * ddwmr_dynamic.J)),
    "car": ((2, 2), car.u**2),
    "car_trailer": ((3, 3), car_trailer.s**2 / (car_trailer.d * sp.cos(car_trailer.psi) ** 2)),
    "planar_vtol": ((4, 4), planar_vtol.f / (planar_vtol.J * planar_vtol.m**2)),
}


@pytest.mark.parametrize("name", registry.BUILTIN_PLANTS)
def test_every_plant_linearizes_with_its_guard_on_the_singular_set(name):
    model = registry.get(name)
    D = derive_model(model)
    degrees, det = EXPECTED[name]
    assert D.relative_degrees == degrees
    assert sum(D.relative_degrees) == len(D.prolonged.state)
    assert is_identically_zero(D.determinant - det)
    assert model.plant.guard.quantity in D.singular_set
    assert D is derive_model(model)  # cached per process


@pytest.mark.parametrize("name", registry.BUILTIN_PLANTS)
def test_actuator_inverse_inverts_the_actuator_model(name):
    D = derive_model(registry.get(name))
    act = D.plant.actuators
    if act is None:  # the plant inputs are the actuators
        assert D.actuator_inverse == {}
        return
    for u0 in D.plant.inputs:
        assert is_identically_zero(act.plant_inputs[u0].subs(D.actuator_inverse) - u0)


@pytest.mark.parametrize("name", registry.BUILTIN_PLANTS)
def test_chart_maps_carry_the_chart_domain(name):
    D = derive_model(registry.get(name))
    for chart, described in zip(D.charts, D.plant.charts):
        assert chart.name == described.name and chart.intervals == described.intervals
        assert chart.domain == described.domain


def test_car_closed_forms():
    D = car.derivation()
    ax, ay = D.command
    th, u = car.theta, car.u
    assert D.actuator_inverse == {car.delta: sp.atan(car.L * car.kappa), car.v_cmd: car.v}
    assert is_identically_zero(D.feedback[car.a_t] - (ax * sp.cos(th) + ay * sp.sin(th)))
    assert is_identically_zero(D.feedback[car.kappa] - (ay * sp.cos(th) - ax * sp.sin(th)) / u**2)
    # model B is the real car: theta' = v tan(delta) / L
    assert D.actuated_dynamics[2] == car.v_cmd * sp.tan(car.delta) / car.L
    assert D.singular_set == (u,)


def test_dynamic_wheel_torques_are_right_handed():
    D = ddwmr_dynamic.derivation()
    m = ddwmr_dynamic
    act = D.plant.actuators.plant_inputs
    # a larger right-wheel torque pushes forward and turns counter-clockwise
    assert sp.diff(act[m.F], m.tau_R) == 1 / m.r and sp.diff(act[m.tau], m.tau_R) == m.d / (2 * m.r)
    assert sp.diff(act[m.tau], m.tau_L) == -m.d / (2 * m.r)
    tau_R, tau_L = D.actuator_inverse[m.tau_R], D.actuator_inverse[m.tau_L]
    assert is_identically_zero(tau_R - (m.F * m.r / 2 + m.r * m.tau / m.d))
    assert is_identically_zero(tau_L - (m.F * m.r / 2 - m.r * m.tau / m.d))


@pytest.mark.parametrize("direction", [1, -1])
def test_car_flat_maps_rebuild_a_simulated_car(direction):
    """Numeric complement of the car's round trip: integrate the real car (model B), rebuild its inputs from p."""
    L = 0.3
    speed = lambda t: direction * (0.5 + 0.2 * np.sin(t))  # noqa: E731
    steer = lambda t: 0.6 * np.sin(0.8 * t)  # noqa: E731
    D = car.derivation()
    chart = next(c for c in D.charts if c.signs[car.u] == direction)

    def f(t, x):
        return [speed(t) * np.cos(x[2]), speed(t) * np.sin(x[2]), speed(t) * np.tan(steer(t)) / L]

    ts = np.linspace(0, 6, 40)
    sol = solve_ivp(f, (0, 6), [0.0, 0.0, 0.4], t_eval=ts, rtol=ODE_RTOL, atol=1e-12)
    x_dot = np.array([f(t, x) for t, x in zip(ts, sol.y.T)])
    speed_dot = direction * 0.2 * np.cos(ts)
    kappa = np.tan(steer(ts)) / L
    x_ddot = np.stack([speed_dot * np.cos(sol.y[2]) - speed(ts) ** 2 * kappa * np.sin(sol.y[2]),
                       speed_dot * np.sin(sol.y[2]) + speed(ts) ** 2 * kappa * np.cos(sol.y[2])], axis=1)
    jet = [jet_symbol(car.p_x, 1), jet_symbol(car.p_y, 1), jet_symbol(car.p_x, 2), jet_symbol(car.p_y, 2)]
    rebuild = sp.lambdify([*jet, car.L], [chart.actuators[car.v_cmd], chart.actuators[car.delta],
                                         chart.state[car.theta]], "numpy")
    v_cmd, delta, theta = rebuild(x_dot[:, 0], x_dot[:, 1], x_ddot[:, 0], x_ddot[:, 1], L)
    assert_allclose(v_cmd, speed(ts), rtol=MAP_RTOL)
    assert_allclose(delta, steer(ts), atol=MAP_RTOL)
    assert_allclose(np.cos(theta), np.cos(sol.y[2]), atol=MAP_RTOL)


def test_a_derivation_reports_its_stages_to_a_listener_only():
    """What a terminal sees of a long derivation (flatdesign.symbolic.progress): every stage, in order."""
    from plants import point_mass

    from flatdesign.symbolic.derivation import derive
    from flatdesign.symbolic.progress import reporting
    from flatdesign.symbolic.proofs import verify
    seen = []
    with reporting(seen.append):
        D = derive(point_mass.plant())
        verify(D)
    assert seen == ["plant point_mass: prolongations and relative degrees",
                    "plant point_mass: decoupling matrix and the linearizing feedback rho",
                    "plant point_mass: flat maps of 1 chart(s)",
                    "plant point_mass: proof condition1", "plant point_mass: proof condition2",
                    "plant point_mass: proof flat_output_roundtrip",
                    "plant point_mass: proof flat_output_roundtrip, chart everywhere"]


def test_the_cli_shows_the_stages_of_a_long_derivation_on_a_terminal_only(monkeypatch, capsys):
    import io

    from flatdesign import cli
    from flatdesign.symbolic import progress
    terminal = io.StringIO()
    terminal.isatty = lambda: True
    monkeypatch.setattr(progress, "QUIET_S", 0.0)
    monkeypatch.setattr(progress.TerminalProgress.__init__, "__defaults__", (0.0, progress.time.monotonic))
    monkeypatch.setattr(cli.sys, "stderr", terminal)
    with cli._derivation_progress():
        progress.stage("plant x: proof condition1")
    assert terminal.getvalue().startswith("derive: plant x: proof condition1 (")
    monkeypatch.setattr(cli.sys, "stderr", io.StringIO())  # a file or a pipe: nothing
    with cli._derivation_progress():
        progress.stage("plant x: proof condition1")
    assert cli.sys.stderr.getvalue() == ""
