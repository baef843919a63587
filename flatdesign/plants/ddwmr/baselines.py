"""Baseline tracking controllers, compared with plant linearization on one simulator.

All controllers share the simulator's interface (``reset``/``step``, see
:class:`flatdesign.simulation.simulator.CasadiStepController`), the derived maps
of the DDWMR's :class:`~flatdesign.control.inner_loop.InnerLoop` (reference
heading ``theta_r``, speed ``v_r`` and rate ``omega_r`` from its feedforward
flat maps; wheel speeds from its inverse actuator model) and the saturation rule
(both wheels scaled by the same factor), and the controller's five-output
step interface with its bad-input rule (:func:`flatdesign.control.controller.overflow_guard`:
an overflowing step keeps the state and stops the wheels). Gains are matched to the design's
PD loop ``G = -(kp + kd s)``: ``wn = sqrt(kp)``, ``zeta = kd / (2 wn)``, so
all four have the same linearized error dynamics near the reference (any
other loop, such as the default PID, is matched by its decay rate with
``zeta = 1``; the feedforward baseline uses the design's own outer loop).

1. ``feedforward`` -- exact feedforward linearization (Hagenmeyer and
   Delaleau): ``a = p_d'' + Cd xi + Dd e + k_v e'`` as in the proposed
   controller, but the linearizing map is evaluated on the *reference*
   ``(theta_r, v_r)`` instead of the robot's state:
   ``(a_t, omega) = rho(theta_r, v_r, a)``, ``u' = a_t``. Near the reference
   it equals plant linearization; far from it the projection of ``a`` on the
   wrong heading degrades it.
2. ``kanayama`` -- Kanayama et al. (1990): robot-frame errors ``e_x, e_y,
   e_theta``; ``v = v_r cos e_theta + Kx e_x``,
   ``omega = omega_r + v_r (Ky e_y + Ktheta sin e_theta)`` with
   ``Kx = 2 zeta wn``, ``Ky = wn^2 / v0^2``, ``Ktheta = 2 zeta wn / v0``
   (``v0``: nominal reference speed), which gives ``s^2 + 2 zeta wn s + wn^2``
   for the linearized lateral error.
3. ``samson`` -- the nonlinear controller of Samson (1993) in the form of
   Canudas de Wit et al. (1993) / Siciliano et al., *Robotics* (2009), eq. 11.75:
   ``v = v_r cos e_theta + k1 e_x``,
   ``omega = omega_r + k2 v_r sinc(e_theta) e_y + k3 e_theta`` with
   ``k1 = k3 = 2 zeta sqrt(omega_r^2 + b v_r^2)``, ``k2 = b``,
   ``b = (wn^2 - omega0^2) / v0^2`` (globally convergent for constant gains).

Findings on the default circle (default grid of :func:`baseline_comparison_data`:
60 s runs, offsets 0.25 and 1 m outward/inward, heading errors 0, pi/2, pi;
the default PID loop ``(s + 3)^3`` for plant and feedforward linearization,
the matched ``wn = 3 rad/s, zeta = 1`` for Kanayama and Samson):

* plant linearization settles from all 12 starts: 3.1-3.9 s from 0.25 m,
  8.4-12.1 s from 1 m (limited by the wheel-speed limit);
* feedforward linearization with the same outer loop settles from only 3 of
  12: 17.7-20.5 s from 0.25 m outward, and not within 60 s from 0.25 m inward
  or from 1 m (max errors 2-4 m, wheels saturated throughout). The article's
  claim holds for this comparison;
* Kanayama (3.0-6.1 s and 8.8-13.6 s) and Samson (2.7-5.9 s and 7.5-14.2 s)
  also settle from every start, faster in some cases and slower with large
  heading errors. Plant linearization is not uniquely robust against these
  classical nonlinear laws; its advantage is the linear, SISO outer-loop
  design, certified exactly, and the freedom to put any linear loop there.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> c = make_baseline("kanayama", load_design("default"))
>>> c.reset(0.15)
>>> w, flags = c.step([1.5, 0.0, 1.5707963], [1.5, 0, 0, 0.15, -0.015, 0], [0, 0])
>>> bool(abs(w[0] - w[1]) < 1.0)
True
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np

from flatdesign.control.controller import (
    STEP_INPUTS,
    STEP_OUTPUTS,
    moderate,
    outer_loop_command,
    overflow_guard,
    saturate,
)
from flatdesign.control.inner_loop import inner_loop
from flatdesign.errors import ParameterError, describe
from flatdesign.simulation.metrics import simulation_metrics
from flatdesign.simulation.simulator import CasadiStepController, simulate

__all__ = ["BASELINES", "METHODS", "make_baseline", "baseline_comparison_data"]

BASELINES = ("feedforward", "kanayama", "samson")
METHODS = ("plant_linearization",) + BASELINES


def _pd_gains(design):
    """``(wn, zeta)`` of the design's loop, for gain matching.

    A PD loop gives its own; any other stable loop is matched by the critically
    damped pair with the same decay rate (``wn`` = decay rate, ``zeta = 1``), so
    for the default PID loop ``(s + 3)^3`` the baselines get ``(s + 3)^2``.
    """
    ctl = design.controller
    if ctl.type == "pd":
        if ctl.kp <= 0 or ctl.kd <= 0:
            raise ParameterError(f"controller: the baselines match gains to a PD loop with kp, kd > 0, "
                                 f"got kp={ctl.kp} kd={ctl.kd}")
        wn = math.sqrt(ctl.kp)
        return wn, ctl.kd / (2.0 * wn)
    cert = ctl.certificate
    if not cert.criterion1:
        raise ParameterError(f"controller: the baselines need a stable outer loop to match, got "
                             f"{cert.criterion1_reason}")
    return float(cert.decay_rate), 1.0


def _loop(design):
    return inner_loop(design.model)


def _feedforward_at(design, ref_row):
    """The DDWMR's flat maps at one reference sample (numbers): ``theta_r, v_r, omega_r``."""
    loop = _loop(design)
    ff = loop.feedforward(ref_row, design.plant.vector, loop.chart_for_direction(design.direction))
    return float(ff["x"][0, 2]), float(ff["zeta"][0, 0]), float(ff["u"][0, 1])


def _nominal(design):
    _, v_r, omega_r = _feedforward_at(design, design.reference_vector([0.0])[0])
    v0 = abs(v_r)
    if not v0 > 0:
        raise ParameterError("reference: the baselines need a moving reference at t = 0, got zero speed")
    return v0, omega_r


def _saturate(v, omega, design):
    """``(wheels, scale, saturated, wheels_cmd)``."""
    loop = _loop(design)
    params = ca.DM(design.plant.vector)
    cmd = loop.actuator_commands(ca.DM.zeros(len(loop.plant_states)), ca.vertcat(v, omega), params)  # state-free
    return (*saturate(cmd, loop.ranges(design.plant.vector), "scale"), cmd)


def _step(name, state, pose, ref, dist, state_next, wheels, flags, accel, checked):
    """The step function with the controller's five outputs and bad-input rule."""
    valid = moderate([pose, ref, dist, *checked])
    flags = ca.vertcat(flags, 0)  # [saturated, singular, implausible]: no plausibility check here
    state_next, wheels, flags = overflow_guard(valid, state, state_next, wheels, flags)
    return ca.Function(name, [state, pose, ref, dist], [state_next, wheels, flags, accel, valid],
                       list(STEP_INPUTS), list(STEP_OUTPUTS))


def _symbols(n_state):
    return (ca.SX.sym("state", n_state), ca.SX.sym("plant_state", 3), ca.SX.sym("ref", 6),
            ca.SX.sym("disturbance", 2))


def _reference_flat(design, ref, params):
    loop = _loop(design)
    x_r, zeta_r, _, u_r, _ = loop.feedforward_function(loop.chart_for_direction(design.direction))(ref, params)
    return x_r[2], zeta_r[0], u_r[1]


def _robot_frame_errors(pose, ref, theta_r):
    th = pose[2]
    dx, dy = ref[0] - pose[0], ref[1] - pose[1]
    ex = ca.cos(th) * dx + ca.sin(th) * dy
    ey = -ca.sin(th) * dx + ca.cos(th) * dy
    eth = ca.atan2(ca.sin(theta_r - th), ca.cos(theta_r - th))  # wrapped to (-pi, pi]
    return ex, ey, eth


def _feedforward(design):
    config = design.controller_config()
    loop = _loop(design)
    n = config.outer_order
    params = ca.DM(design.plant.vector)
    state, pose, ref, dist = _symbols(1 + 2 * n)  # [u, xi_x, xi_y]
    u = state[0]
    theta_r, v_r, _ = _reference_flat(design, ref, params)
    e_jet = loop.flat_coordinates(pose, u, params) - ref[0:4]
    xi = [state[1 + i * n: 1 + (i + 1) * n] for i in range(2)]
    a, xi_next = outer_loop_command(config.outer, xi, e_jet, ref[4:6], dist, 2, 2)
    # Feedforward linearization: rho on the reference (theta_r, v_r), not on the robot's (theta, u).
    floor = config.guard_floor
    v_guard = ca.if_else(ca.fabs(v_r) < floor, config.direction * floor, v_r)
    a_t, omega = ca.vertsplit(loop.feedback(ca.vertcat(pose[0], pose[1], theta_r), v_guard, a, params))
    wheels, scale, saturated, cmd = _saturate(u, omega, design)
    parts = [scale * u + config.sample_time * a_t]
    for axis, xn in enumerate(xi_next):
        parts.append(ca.if_else(saturated, xi[axis], xn))
    f = _step("fd_feedforward_step", state, pose, ref, dist, ca.vertcat(*parts), wheels,
              ca.vertcat(saturated, ca.fabs(u) < floor), a, [a, a_t, omega, cmd])
    return CasadiStepController(f, 1 + 2 * n, 1)


def _unicycle_law(design, law):
    wn, zeta = _pd_gains(design)
    v0, omega0 = _nominal(design)
    params = ca.DM(design.plant.vector)
    state, pose, ref, dist = _symbols(1)
    theta_r, v_r, omega_r = _reference_flat(design, ref, params)
    ex, ey, eth = _robot_frame_errors(pose, ref, theta_r)
    if law == "kanayama":
        kx, ky, kth = 2 * zeta * wn, wn**2 / v0**2, 2 * zeta * wn / v0
        v = v_r * ca.cos(eth) + kx * ex
        omega = omega_r + v_r * (ky * ey + kth * ca.sin(eth))
    else:
        b = max(wn**2 - omega0**2, 1e-6) / v0**2
        k1 = 2 * zeta * ca.sqrt(omega_r**2 + b * v_r**2)
        small = ca.fabs(eth) < 1e-6
        eth_safe = ca.if_else(small, 1e-6, eth)  # both branches are evaluated: keep them finite
        sinc = ca.if_else(small, 1 - eth**2 / 6, ca.sin(eth_safe) / eth_safe)
        v = v_r * ca.cos(eth) + k1 * ex
        omega = omega_r + b * v_r * sinc * ey + k1 * eth
    wheels, scale, saturated, cmd = _saturate(v, omega, design)
    nan2 = ca.DM([np.nan, np.nan])
    f = _step(f"fd_{law}_step", state, pose, ref, dist, scale * v, wheels, ca.vertcat(saturated, 0),
              nan2, [v, omega, cmd])
    return CasadiStepController(f, 1, 1)


def make_baseline(name: str, design):
    """Controller ``name`` (one of :data:`BASELINES`) with gains matched to ``design``.

    Returns a :class:`~flatdesign.simulation.simulator.CasadiStepController`.
    """
    if name == "feedforward":
        return _feedforward(design)
    if name in ("kanayama", "samson"):
        return _unicycle_law(design, name)
    raise ParameterError(f"name: expected one of {BASELINES}, got {describe(name)}")


def baseline_comparison_data(design, offsets=(0.25, 1.0), bearings=(0.0, math.pi), headings=(0.0, math.pi / 2, math.pi),
                             duration=60.0, methods=METHODS) -> list:
    """Metrics of every method over a grid of initial offsets from the reference.

    The robot starts at ``p_d(0) + offset (cos bearing, sin bearing)`` with
    heading ``theta_r(0) + heading`` and the reference speed; no disturbance.

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
        A design of the kinematic DDWMR: reference, outer loop, robot and
        sample time; its initial state is replaced by each start of the grid.
    offsets : sequence of float
        Distances of the initial position from ``p_d(0)`` (m).
    bearings : sequence of float
        Directions of those offsets in the plane (rad).
    headings : sequence of float
        Initial heading errors (rad).
    duration : float
        Simulated time per run (s).
    methods : sequence of str
        Controllers to compare, from :data:`METHODS`: ``"plant_linearization"``
        (the design's own two-loop controller) and the :data:`BASELINES`.

    Returns
    -------
    list of dict
        One row per (method, offset, bearing, heading), in that nesting
        order: ``method``, ``offset_m``, ``bearing_rad``,
        ``heading_error_rad``, ``finite`` (the run stayed finite), the
        metrics of :func:`flatdesign.simulation.metrics.simulation_metrics`
        and ``final_error_m`` (NaN when not finite).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> rows = baseline_comparison_data(load_design("default"), offsets=(0.2,), bearings=(0.0,),
    ...                                 headings=(0.0,), duration=5.0, methods=("kanayama",))
    >>> rows[0]["method"], rows[0]["final_error_m"] < 0.2
    ('kanayama', True)
    """
    ref0 = design.reference_vector([0.0])[0]
    v0, _ = _nominal(design)
    theta0, _, _ = _feedforward_at(design, ref0)
    base = dataclasses.replace(design, duration=float(duration),
                               initial=design.initial.replace(speed=design.direction * v0))
    controllers = {m: (None if m == "plant_linearization" else make_baseline(m, base)) for m in methods}
    rows = []
    for method in methods:
        for offset in offsets:
            for bearing in bearings:
                for heading in headings:
                    pose0 = (ref0[0] + offset * math.cos(bearing), ref0[1] + offset * math.sin(bearing),
                             theta0 + heading)
                    res = simulate(base, controllers[method], initial_state=pose0)
                    m = simulation_metrics(res)
                    finite = bool(np.all(np.isfinite(res.state)))
                    rows.append({"method": method, "offset_m": float(offset), "bearing_rad": float(bearing),
                                 "heading_error_rad": float(heading), "finite": finite,
                                 "final_error_m": float(res.error_norm[-1]) if finite else float("nan"), **m})
    return rows
