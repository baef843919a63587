"""The DDWMR derivation: each map against its known closed form, both charts."""

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from flatdesign.plants import ddwmr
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
