"""CasADi functions compiled from SymPy equal the SymPy expressions (property test)."""

import math

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from flatdesign.control.inner_loop import inner_loop
from flatdesign.plants import ddwmr
from flatdesign.symbolic.casadi_bridge import make_function, sympy_to_casadi
from flatdesign.symbolic.plant import jet_symbol

RTOL = 1e-12


def assert_relative(got, want, scale):
    """|got - want| <= RTOL * max(|want|, scale), elementwise.

    ``scale`` is the magnitude of the terms each output sums (e.g. ``|a| / |u|``
    for omega): where the terms cancel, the value is near zero and a bare
    relative test would demand more digits than double precision holds.
    """
    got, want = np.asarray(got, float), np.asarray(want, float)
    bound = RTOL * np.maximum(np.abs(want), scale)
    assert np.all(np.abs(got - want) <= bound), (got, want, bound)

angles = st.floats(-math.pi, math.pi)
speeds = st.floats(0.01, 3.0).flatmap(lambda s: st.sampled_from([s, -s]))
accels = st.floats(-10.0, 10.0)
lengths = st.floats(0.01, 0.5)


def _lambdified(exprs, symbols):
    return sp.lambdify(symbols, exprs, "math")


LOOP = inner_loop(ddwmr.MODEL)
PARAMS = [0.033, 0.16, 6.67]


@settings(max_examples=200, deadline=None)
@given(theta=angles, u=speeds, ax=accels, ay=accels)
def test_rho_matches_sympy(theta, u, ax, ay):
    D = ddwmr.derivation()
    ref = _lambdified([D.feedback[ddwmr.a_t], D.feedback[ddwmr.omega]], [ddwmr.theta, ddwmr.u, *D.command])
    got = np.array(LOOP.feedback([0.0, 0.0, theta], [u], [ax, ay], PARAMS)).ravel()
    terms = abs(ax) + abs(ay)
    assert_relative(got, ref(theta, u, ax, ay), np.array([terms, terms / abs(u)]))


@settings(max_examples=200, deadline=None)
@given(theta=angles, u=speeds, ax=accels, ay=accels)
def test_rho_jacobian_matches_sympy(theta, u, ax, ay):
    D = ddwmr.derivation()
    J = D.jacobians["feedback_wrt_command"]
    ref = _lambdified([J[0, 0], J[1, 0], J[0, 1], J[1, 1]], [ddwmr.theta, ddwmr.u, *D.command])
    _, d_a = LOOP.feedback_jacobian([0.0, 0.0, theta], [u], [ax, ay], PARAMS)
    # entries are +-cos, +-sin (over u): the scale of a unit trigonometric term
    assert_relative(np.array(d_a).ravel(), ref(theta, u, ax, ay), np.array([1.0, 1 / abs(u), 1.0, 1 / abs(u)]))


@settings(max_examples=200, deadline=None)
@given(vx=accels, vy=accels, ax=accels, ay=accels, r=lengths, d=lengths, chart=st.sampled_from(["forward", "reverse"]))
def test_flat_maps_match_sympy(vx, vy, ax, ay, r, d, chart):
    if vx * vx + vy * vy < 1e-6:
        return  # the zero-speed convention is tested separately
    D = ddwmr.derivation()
    c = next(c for c in D.charts if c.name == chart)
    jet = [jet_symbol(ddwmr.p_x, 1), jet_symbol(ddwmr.p_y, 1), jet_symbol(ddwmr.p_x, 2), jet_symbol(ddwmr.p_y, 2)]
    exprs = [c.state[ddwmr.theta], c.state[ddwmr.u], c.inputs[ddwmr.a_t], c.inputs[ddwmr.omega],
             c.actuators[ddwmr.w_R], c.actuators[ddwmr.w_L]]
    ref = _lambdified(exprs, [*jet, ddwmr.r, ddwmr.d])(vx, vy, ax, ay, r, d)
    x, zeta, w, _, act = LOOP.feedforward_function(chart)([0.0, 0.0, vx, vy, ax, ay], [r, d, 6.67])
    got = np.concatenate([np.array(o).ravel() for o in (x[2], zeta, w, act)])
    speed = math.hypot(vx, vy)
    acc = abs(ax) + abs(ay)
    # term scales: theta ~ pi, u ~ |p'|, a_t ~ |p''|, omega ~ |p''|/|p'|, wheels ~ (|p'| + d|p''|/|p'|)/r
    wheel = (speed + d * acc / speed) / r
    assert_relative(got, ref, np.array([math.pi, speed, acc, acc / speed, wheel, wheel]))


@settings(max_examples=100, deadline=None)
@given(v=accels, om=accels, r=lengths, d=lengths)
def test_wheel_map_roundtrip(v, om, r, d):
    pose = [0.0, 0.0, 0.0]  # the differential drive's model does not read the state
    wheels = LOOP.actuator_commands(pose, [v, om], [r, d, 6.67])
    back = np.array(LOOP.actuator_map(pose, wheels, [r, d, 6.67])).ravel()
    assert_allclose(back, [v, om], rtol=RTOL, atol=1e-12)


def test_functions_have_names_and_named_io():
    f = LOOP.feedback
    assert f.name() == "fd_rho"
    assert f.name_in() == ["x", "zeta", "command", "params"]
    assert f.name_out() == ["w"]
    for fn in (LOOP.actuator_commands, LOOP.actuated_dynamics, LOOP.feedforward_function("reverse"),
               LOOP.feedback_jacobian, LOOP.flat_coordinates, LOOP.actuator_map, LOOP.plant_input_function):
        assert fn.name().startswith("fd_")
        assert all(fn.name_in()) and all(fn.name_out())


@pytest.mark.parametrize("expr_fn, point", [
    (lambda x, y: sp.Piecewise((x / y, y > 0), (0, True)), (1.0, 2.0)),
    (lambda x, y: sp.Max(x, y) - sp.Min(x, y) + sp.Abs(x) ** 3, (-1.5, 0.5)),
    (lambda x, y: sp.atan2(y, x) + sp.sqrt(x**2 + y**2) ** 3 + sp.Abs(x) ** sp.Rational(3, 2), (0.3, -0.7)),
    (lambda x, y: sp.exp(x) * sp.log(y) + sp.tanh(x) / y**2 + sp.pi, (0.3, 1.7)),
])
def test_translation_of_supported_nodes(expr_fn, point):
    x, y = sp.symbols("x y", real=True)
    expr = expr_fn(x, y)
    f = make_function("f", [("x", [x]), ("y", [y])], [("out", [expr])])
    assert_allclose(float(f(*point)), float(expr.subs({x: point[0], y: point[1]})), rtol=RTOL)


@pytest.mark.parametrize("value", [0.0, -0.0, 5e-324, 1e-300, 1e-9, -0.5, 3.0, math.pi, 1e6])
def test_sinc_is_finite_and_exact_everywhere(value):
    # sin(a)/a in full precision, and exactly 1 at a = 0 without dividing by zero (both if_else branches run).
    x = sp.Symbol("x", real=True)
    f = make_function("f", [("x", [x])], [("out", [sp.sinc(x)])])
    expected = 1.0 if value == 0 else math.sin(value) / value
    assert float(f(value)) == expected


def test_unsupported_node_raises():
    x = sp.Symbol("x")
    with pytest.raises(NotImplementedError, match="gamma"):
        sympy_to_casadi(sp.gamma(x), {x: 1.0})
