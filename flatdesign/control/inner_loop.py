"""The DDWMR inner loop as named CasADi functions, compiled from the derivation.

The inner loop is the nonlinear half of the two-loop controller (article,
Figs. 8-11): the prolongation state ``u`` (speed, ``u' = a_t``) and the static
feedback ``rho`` mapping a commanded planar acceleration ``a`` to
``(a_t, omega)``, then to the wheel speeds of model B.

Every function here is built by :mod:`flatdesign.symbolic.casadi_bridge` from the SymPy
expressions of :func:`flatdesign.plants.ddwmr.derivation`; none is written by hand.
Parameters ``(r, d)`` are a function input, so one compiled function serves
every robot.

Examples
--------
>>> from flatdesign.control import inner_loop
>>> rho = inner_loop.feedback_function()
>>> a_t, omega = rho(0.0, 0.5, [0.1, 0.2])
>>> round(float(a_t), 12), round(float(omega), 12)
(0.1, 0.4)
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np
import sympy as sp

from flatdesign.plants import ddwmr
from flatdesign.symbolic.casadi_bridge import make_function
from flatdesign.errors import ParameterError
from flatdesign.symbolic.plant import jet_symbol

CHARTS = ("forward", "reverse")
PARAMS = (ddwmr.r, ddwmr.d)


def _derivation():
    return ddwmr.derivation()


def _chart(name):
    if name not in CHARTS:
        raise ParameterError(f"chart: expected one of {CHARTS}, got {name!r}")
    return next(c for c in _derivation().charts if c.name == name)


def direction_chart(direction) -> str:
    """Chart name for a driving direction: +1 forward, -1 reverse."""
    if direction in (1, 1.0):
        return "forward"
    if direction in (-1, -1.0):
        return "reverse"
    raise ParameterError(f"direction: expected +1 (forward) or -1 (reverse), got {direction!r}")


@lru_cache(maxsize=None)
def feedback_function() -> ca.Function:
    """``rho``: ``(theta, u, a) -> (a_t, omega)`` with ``p'' = a`` exactly for u != 0."""
    D = _derivation()
    return make_function(
        "fd_rho",
        [("theta", [ddwmr.theta]), ("u", [ddwmr.u]), ("a", list(D.command))],
        [("a_t", [D.feedback[ddwmr.a_t]]), ("omega", [D.feedback[ddwmr.omega]])])


@lru_cache(maxsize=None)
def flat_velocity_function() -> ca.Function:
    """``(theta, u) -> p'``: the flat output's velocity, a flat coordinate of system Q."""
    D = _derivation()
    coords = dict(zip(D.coordinate_jet, D.flat_coordinates))
    p_dot = [coords[jet_symbol(ddwmr.p_x, 1)], coords[jet_symbol(ddwmr.p_y, 1)]]
    return make_function("fd_flat_velocity", [("theta", [ddwmr.theta]), ("u", [ddwmr.u])],
                         [("p_dot", p_dot)])


@lru_cache(maxsize=None)
def wheel_speed_function() -> ca.Function:
    """Inverse actuator map of model B: ``(v, omega, [r, d]) -> [w_R, w_L]`` (rad/s)."""
    D = _derivation()
    return make_function(
        "fd_wheel_speeds",
        [("v", [ddwmr.v]), ("omega", [ddwmr.omega]), ("params", list(PARAMS))],
        [("wheels", [D.actuator_inverse[ddwmr.w_R], D.actuator_inverse[ddwmr.w_L]])])


@lru_cache(maxsize=None)
def body_rates_function() -> ca.Function:
    """Model B's actuator map: ``([w_R, w_L], [r, d]) -> (v, omega)``."""
    plant = ddwmr.plant()
    act = plant.actuators
    return make_function(
        "fd_body_rates",
        [("wheels", [ddwmr.w_R, ddwmr.w_L]), ("params", list(PARAMS))],
        [("v", [act.plant_inputs[ddwmr.v]]), ("omega", [act.plant_inputs[ddwmr.omega]])])


@lru_cache(maxsize=None)
def model_b_function() -> ca.Function:
    """Model B's dynamics: ``(pose, wheels, [r, d]) -> pose'``."""
    D = _derivation()
    return make_function(
        "fd_model_b",
        [("pose", [ddwmr.p_x, ddwmr.p_y, ddwmr.theta]), ("wheels", [ddwmr.w_R, ddwmr.w_L]),
         ("params", list(PARAMS))],
        [("pose_dot", list(D.actuated_dynamics))])


@lru_cache(maxsize=None)
def feedback_jacobian_function() -> ca.Function:
    """Jacobians of ``rho`` with respect to ``(theta, u)`` and ``a``, from the symbolic ones."""
    D = _derivation()
    J_x = D.jacobians["feedback_wrt_state"]
    J_a = D.jacobians["feedback_wrt_command"]
    order = list(D.prolonged.state)
    cols = [order.index(ddwmr.theta), order.index(ddwmr.u)]
    return make_function(
        "fd_rho_jacobian",
        [("theta", [ddwmr.theta]), ("u", [ddwmr.u]), ("a", list(D.command))],
        [("d_rho_d_theta_u", [J_x[i, j] for j in cols for i in range(2)]),
         ("d_rho_d_a", [J_a[i, j] for j in range(2) for i in range(2)])])


def _jet_symbols():
    return ([jet_symbol(ddwmr.p_x, 1), jet_symbol(ddwmr.p_y, 1)],
            [jet_symbol(ddwmr.p_x, 2), jet_symbol(ddwmr.p_y, 2)])


@lru_cache(maxsize=None)
def flat_map_function(chart: str = "forward") -> ca.Function:
    """Flat maps on a chart: ``(p', p'', [r, d]) -> (theta, u, a_t, omega, wheels)``.

    At zero flat velocity the article's conventions apply (eqs. 30 and 34):
    ``T = 0`` and ``Omega = 0``, hence ``a_t = omega = 0`` and the wheels stop.
    """
    c = _chart(chart)
    d1, d2 = _jet_symbols()
    moving = sp.Gt(d1[0] ** 2 + d1[1] ** 2, 0)

    def convention(expr):
        return sp.Piecewise((expr, moving), (0, True))

    outputs = [
        ("theta", [c.state[ddwmr.theta]]),
        ("u", [c.state[ddwmr.u]]),
        ("a_t", [convention(c.inputs[ddwmr.a_t])]),
        ("omega", [convention(c.inputs[ddwmr.omega])]),
        ("wheels", [convention(c.actuators[ddwmr.w_R]), convention(c.actuators[ddwmr.w_L])]),
    ]
    return make_function(f"fd_flat_map_{chart}",
                         [("p_dot", d1), ("p_ddot", d2), ("params", list(PARAMS))], outputs)


def _as_rows(name, value, width):
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ParameterError(f"{name}: expected shape (N, {width}) or ({width},), got {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: expected finite values, got NaN or inf")
    return arr


def flat_map(p_dot, p_ddot, r, d, direction=1) -> dict:
    """Vectorized flat maps: returns arrays ``theta, u, a_t, omega`` (N,) and ``wheels`` (N, 2)."""
    pd1 = _as_rows("p_dot", p_dot, 2)
    pd2 = _as_rows("p_ddot", p_ddot, 2)
    if pd1.shape != pd2.shape:
        raise ParameterError(f"p_ddot: expected the shape of p_dot {pd1.shape}, got {pd2.shape}")
    for name, value in (("r", r), ("d", d)):
        if not (np.isfinite(value) and value > 0):
            raise ParameterError(f"{name}: expected a positive finite length in m, got {value!r}")
    n = pd1.shape[0]
    f = flat_map_function(direction_chart(direction)).map(n)
    out = f(pd1.T, pd2.T, np.tile([[r], [d]], (1, n)))
    names = f.name_out()
    res = {k: np.array(v).T for k, v in zip(names, out)}
    return {k: (v[:, 0] if v.shape[1] == 1 else v) for k, v in res.items()}


def wheel_speeds_from_flat_output(p_dot, p_ddot, r, d, direction=1) -> np.ndarray:
    """Wheel speeds ``(N, 2)`` (columns w_R, w_L, rad/s) that realize a flat trajectory.

    Examples
    --------
    >>> import numpy as np
    >>> w = wheel_speeds_from_flat_output([0.2, 0.0], [0.0, 0.0], r=0.033, d=0.16)
    >>> np.allclose(w, 0.2 / 0.033)
    True
    """
    return flat_map(p_dot, p_ddot, r, d, direction)["wheels"]
