"""Minimum-time benchmark: how fast can the robot catch the reference at all?

Optimal control problem on model B (:func:`flatdesign.control.inner_loop.model_b_function`,
the derived dynamics, with the design's ``r, d``): wheel speeds are the
controls, piecewise constant on a uniform grid and bounded by the wheel-speed
limit; the final time ``T`` is free (time is scaled, ``t = T tau``). At ``T``
the robot must be on the moving reference: position ``p(T) = p_d(T)``,
heading direction ``(cos theta, sin theta) = s p_d'(T) / |p_d'(T)|`` and
signed speed ``v = s |p_d'(T)|`` (``s`` = the design's driving direction).

Direct multiple shooting, RK4 substeps per interval (the simulator's own
integrator, :func:`flatdesign.simulation.simulator.plant_step_function` with a variable
step), solved by IPOPT through CasADi Opti.

What ``T*`` is, honestly: the least catch-up time over wheel speeds that
are piecewise constant on ``N`` uniform intervals (plus the hold), found by a
local solver. Every such control is admissible in continuous time, so ``T*``
is an *upper* bound on the continuous-time minimum (up to the RK4 integration
error), not a lower bound; refining the grid (``N`` -> ``2N`` nests the
control sets) can only lower its global optimum, and it tends to the continuous minimum as
``N`` grows (on a straight catch-up, where full speed is optimal, it is exact
for any ``N``). It is therefore a benchmark of how fast catching up *can* be
done, close to the true limit for a generous ``N``, rather than a proven
limit no controller can beat. Two details keep the discretization gap small
and the terminal conditions exact:

* In model B the speed is an input, so it can jump; the speed condition is
  carried by one final hold interval of free length ``h_end`` in ``[0, Ts]``
  (the controller's sample time). A uniform grid alone would force the last
  grid interval to crawl at the reference speed and overestimate ``T*`` by
  a factor ``N / (N - 1)`` on a straight catch-up.
* ``p_d(T)`` of an arbitrary reference is not a CasADi expression; it is
  replaced by its second-order Taylor expansion around the previous estimate
  ``T0`` and the problem is re-solved (warm-started) until ``T`` stops moving
  or the terminal conditions hold for the true reference to 1e-10.

The initial guess comes from the closed-loop simulation of the design (the
fast kernel): its trajectory and wheel speeds up to the time it first comes
within ``tol`` of the reference.

If IPOPT finds no solution at all (infeasible problem) an
:class:`~flatdesign.errors.OptimizationError` is raised; a result whose
re-expansion loop did not finish, or whose last solve failed, has
``converged`` False.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> res = minimum_time(load_design("default"), intervals=40)  # doctest: +SKIP
>>> res.min_time_s > 0, res.converged  # doctest: +SKIP
(True, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from flatdesign.control import inner_loop
from flatdesign.errors import OptimizationError, ParameterError
from flatdesign.report.figures import new_figure
from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M
from flatdesign.validation import check_int

__all__ = ["MinTimeResult", "MinTimeData", "MAX_INTERVALS", "minimum_time", "bound_summary", "min_time_data",
           "min_time_plot"]

#: Upper limit of ``intervals`` (the NLP grows linearly; beyond this IPOPT takes minutes to hours).
MAX_INTERVALS = 2000
#: Upper limit of ``substeps`` (RK4 steps per interval).
MAX_SUBSTEPS = 100
#: Terminal-condition violation (m, 1, m/s) below which the Taylor re-expansion has converged.
_RESIDUAL_TOL = 1e-10


@dataclass(frozen=True, eq=False)
class MinTimeResult:
    """Optimal catch-up: ``t`` (N+2,), ``poses`` (N+2, 3), ``wheels`` (N+1, 2) per interval.

    The last interval is the free-length hold (``hold_time_s``, in ``[0, Ts]``).
    ``converged`` is True only when the last IPOPT solve succeeded and the
    Taylor re-expansion loop finished (``T`` stopped moving, or the terminal
    conditions already hold for the true reference to 1e-10); otherwise
    ``min_time_s`` is the last estimate and must not be used as a bound.
    """

    min_time_s: float
    t: np.ndarray
    poses: np.ndarray
    wheels: np.ndarray
    hold_time_s: float
    iterations: int
    terminal_residual: float
    solver_status: str
    converged: bool


def _shooting_map(r, d, substeps):
    """``fd_shoot(pose, wheels, h) -> pose_next``: the simulator's RK4 over ``h``, wheels held, plant ``(r, d)``."""
    from flatdesign.simulation.simulator import plant_step_function
    rk4 = plant_step_function(None, substeps)
    x, w, h = ca.SX.sym("pose", 3), ca.SX.sym("wheels", 2), ca.SX.sym("h")
    y = rk4(x, w, ca.DM([r, d]), h)
    return ca.Function("fd_shoot", [x, w, h], [y], ["pose", "wheels", "h"], ["pose_next"])


def _speed(wheels, r, d):
    """Model B's speed ``v`` of wheel speeds ``wheels`` (CasADi or numbers), from the derived actuator map."""
    v, _ = inner_loop.body_rates_function()(wheels, ca.vertcat(r, d))
    return v


def _check_reachable(design):
    """The terminal speed condition needs ``|p_d'(T)| <= r w_max`` for some ``T``: reject hopeless references."""
    r, w_max = design.robot.wheel_radius, design.robot.wheel_speed_max
    v_max = r * w_max
    ref = design.reference.evaluate(design.sample_times())
    slowest = float(np.min(np.hypot(ref[:, 2], ref[:, 3])))
    if not slowest < v_max:
        raise ParameterError(f"reference.speed: expected below r*w_max = {v_max:.6g} m/s (wheel_radius {r:g} m "
                             f"x wheel_speed_max {w_max:g} rad/s) somewhere on the horizon, got {slowest:.6g} m/s "
                             f"or more: no controller can catch this reference")


def _closed_loop_guess(design, tol):
    """Nominal closed loop (no noise, exact plant) from the fast kernel: (t, poses, wheels, t_hit)."""
    from flatdesign.simulation.fast_kernel import FastKernel
    config = design.controller_config()
    t = design.sample_times()
    ref = design.reference.evaluate(t)
    out = FastKernel(config).run(ref, design.initial.pose, design.robot.params, design.initial.speed)
    poses = out.poses[:t.size]  # the simulator's convention: row k at t_k, wheels held on [t_k, t_k+1)
    err = np.hypot(*(poses[:, :2] - ref[:, :2]).T)
    inside = np.flatnonzero(err <= tol)
    t_hit = float(t[inside[0]]) if inside.size else float(t[-1])
    return t, poses, out.wheels, max(t_hit, 10 * config.sample_time)


def _resample_guess(t, poses, wheels, T, N):
    tk = np.linspace(0.0, T, N + 1)
    X = np.vstack([np.interp(tk, t, poses[:, i]) for i in range(3)])
    mid = 0.5 * (tk[:-1] + tk[1:])
    W = np.vstack([np.interp(mid, t, wheels[:, i]) for i in range(2)])
    return X, W


def _reference_taylor(reference, T0, T):
    """Second-order expansion of ``p_d`` (first-order of ``p_d'``) around ``T0``, as CasADi expressions."""
    row = reference.evaluate([T0])[0]
    dt = T - T0
    p = ca.vertcat(*[row[i] + row[2 + i] * dt + 0.5 * row[4 + i] * dt**2 for i in range(2)])
    v = ca.vertcat(*[row[2 + i] + row[4 + i] * dt for i in range(2)])
    return p, v


def minimum_time(design, intervals: int = 60, substeps: int = 4, tol: float = SETTLING_TOLERANCE_M,
                 max_iter: int = 20,
                 guess=None, verbose: bool = False) -> MinTimeResult:
    """Least time ``T*`` to bring the design's robot onto its moving reference.

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
        Robot, reference, initial pose and sample time (the hold interval bound).
    intervals : int
        Piecewise-constant control intervals on the scaled grid.
    substeps : int
        RK4 steps per interval.
    tol : float
        Error (m) at which the closed-loop guess is cut.
    max_iter : int
        Taylor re-expansions of the reference at most.
    guess : tuple or None
        ``(T, X (3, N+1), W (2, N))`` to override the closed-loop guess.

    Returns
    -------
    MinTimeResult

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> minimum_time(load_design("default"), intervals=30).min_time_s < 20  # doctest: +SKIP
    True
    """
    N = check_int("intervals", intervals, 2, MAX_INTERVALS)
    M = check_int("substeps", substeps, 1, MAX_SUBSTEPS)
    max_iter = check_int("max_iter", max_iter)
    _check_reachable(design)
    r, d = design.robot.wheel_radius, design.robot.track_width
    w_max = design.robot.wheel_speed_max
    Ts = design.controller.sample_time
    s = float(design.direction)
    F = _shooting_map(r, d, M).map(N)
    F1 = _shooting_map(r, d, M)

    if guess is None:
        t, poses, wheels, T_guess = _closed_loop_guess(design, tol)
        X0, W0 = _resample_guess(t, poses, wheels, T_guess, N)
    else:
        T_guess, X0, W0 = guess
        X0, W0 = np.asarray(X0, float).reshape(3, N + 1), np.asarray(W0, float).reshape(2, N)
    W0 = np.clip(W0, -w_max, w_max)

    T0 = float(T_guess)
    X_init, W_init, h_init = X0, W0, 0.0
    We_init = W0[:, -1]
    status, it, converged = "not run", 0, False
    for it in range(1, max_iter + 1):
        opti = ca.Opti()
        T = opti.variable()
        h_end = opti.variable()
        X = opti.variable(3, N + 1)
        W = opti.variable(2, N)
        We = opti.variable(2)
        opti.minimize(T)
        h = (T - h_end) / N
        opti.subject_to(X[:, 0] == ca.DM(list(design.initial.pose)))
        opti.subject_to(X[:, 1:] == F(X[:, :-1], W, ca.repmat(h, 1, N)))
        x_end = F1(X[:, N], We, h_end)
        p_ref, v_ref = _reference_taylor(design.reference, T0, T)
        speed_ref = ca.norm_2(v_ref)
        opti.subject_to(x_end[0:2] == p_ref)
        # (cos, sin) parallel to s p_d': one equation (cross product) plus a sign.
        # Two equations would be dependent (LICQ fails) since both sides are unit vectors.
        c, sn = ca.cos(x_end[2]), ca.sin(x_end[2])
        opti.subject_to(c * v_ref[1] - sn * v_ref[0] == 0)
        opti.subject_to(s * (c * v_ref[0] + sn * v_ref[1]) >= 0)
        opti.subject_to(_speed(We, r, d) == s * speed_ref)
        opti.subject_to(opti.bounded(-w_max, ca.vec(W), w_max))
        opti.subject_to(opti.bounded(-w_max, We, w_max))
        opti.subject_to(opti.bounded(0.0, h_end, Ts))
        opti.subject_to(T >= h_end + 1e-6)
        opti.set_initial(T, T0)
        opti.set_initial(X, X_init)
        opti.set_initial(W, W_init)
        opti.set_initial(We, We_init)
        opti.set_initial(h_end, h_init)
        opts = {"ipopt.print_level": 5 if verbose else 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": 3000, "ipopt.tol": 1e-9, "ipopt.constr_viol_tol": 1e-10}
        opti.solver("ipopt", opts)
        try:
            sol = opti.solve()
        except RuntimeError:
            status = _return_status(opti, "failed")
            if it == 1:
                raise OptimizationError(
                    f"design: expected a feasible minimum-time problem, got no solution from IPOPT ({status}) "
                    f"with {N} intervals") from None
            converged = False  # keep the last solved iterate, flagged
            break
        status = _return_status(opti, "ok")
        T_new = float(sol.value(T))
        X_init, W_init = np.array(sol.value(X)), np.array(sol.value(W)).reshape(2, N)
        We_init, h_init = np.array(sol.value(We)).reshape(2), float(sol.value(h_end))
        # Done when T stops moving, or when the Taylor model is already exact enough at the
        # solution: the terminal conditions hold for the true reference (this also ends a
        # warm start bouncing between two nearby local optima, both feasible).
        moved = abs(T_new - T0) > 1e-9 * max(1.0, T_new)
        T0 = T_new
        h_val = float(np.clip(h_init, 0.0, Ts))  # IPOPT honours bounds only up to its tolerance
        x_end, residual = _terminal_residual(design, F1, X_init[:, N], We_init, h_val, T0)
        converged = status == "Solve_Succeeded" and (not moved or residual <= _RESIDUAL_TOL)
        if converged:
            break

    h_val = float(np.clip(h_init, 0.0, Ts))
    grid = np.r_[np.linspace(0.0, T0 - h_val, N + 1), T0]
    x_end, residual = _terminal_residual(design, F1, X_init[:, N], We_init, h_val, T0)
    poses = np.vstack([X_init.T, x_end])
    wheels = np.vstack([W_init.T, We_init])
    return MinTimeResult(T0, grid, poses, wheels, h_val, it, residual, status, bool(converged))


def _return_status(opti, default):
    try:
        return str(opti.stats().get("return_status", default))
    except RuntimeError:  # no solver statistics at all
        return default


def _terminal_residual(design, F1, x_last, We, h, T):
    """``(pose at T, max violation of the terminal conditions for the true reference at T)``."""
    r, d, s = design.robot.wheel_radius, design.robot.track_width, float(design.direction)
    x_end = np.array(F1(x_last, We, h)).reshape(3)
    row = design.reference.evaluate([T])[0]
    v = row[2:4]
    speed = math.hypot(*v)
    v_end = float(_speed(ca.DM(We), r, d))
    residual = max(float(np.max(np.abs(x_end[:2] - row[:2]))),
                   abs(math.cos(x_end[2]) - s * v[0] / speed), abs(math.sin(x_end[2]) - s * v[1] / speed),
                   abs(v_end - s * speed))
    return x_end, residual


def _design_metrics(design):
    """Tracking metrics of the design's own controller (accurate simulator + :mod:`flatdesign.simulation.metrics`)."""
    from flatdesign.simulation.metrics import simulation_metrics
    from flatdesign.simulation.simulator import simulate
    return simulation_metrics(simulate(design))


def bound_summary(design, intervals: int = 60, result: MinTimeResult | None = None, **kwargs) -> dict:
    """Summary: ``min_time_s``, ``settling_time_s``, ``settling_ratio``, ``converged`` and solver facts.

    ``settling_ratio`` is the design's settling time (``|e| <=``
    :data:`~flatdesign.simulation.metrics.SETTLING_TOLERANCE_M`) over ``T*``, the one
    place it is computed. ``result`` reuses a :func:`minimum_time` result
    (then ``intervals`` and ``kwargs`` are not used). Values may be ``inf``:
    pass the dict through :func:`flatdesign.report.tables.json_ready` before
    writing JSON.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> sorted(bound_summary(load_design("default"), intervals=30))[:3]  # doctest: +SKIP
    ['converged', 'design', 'hold_time_s']
    """
    res = result if result is not None else minimum_time(design, intervals=intervals, **kwargs)
    metrics = _design_metrics(design)
    settling = float(metrics["settling_time_s"])
    return {
        "design": design.name,
        "min_time_s": res.min_time_s,
        "settling_time_s": settling,
        "settling_ratio": settling / res.min_time_s if res.min_time_s > 0 else math.inf,
        "max_error_m": float(metrics["max_error_m"]),
        "intervals": int(res.wheels.shape[0] - 1),
        "hold_time_s": res.hold_time_s,
        "terminal_residual": res.terminal_residual,
        "taylor_iterations": res.iterations,
        "solver_status": res.solver_status,
        "converged": res.converged,
    }


@dataclass(frozen=True, eq=False)
class MinTimeData:
    """Numbers behind :func:`min_time_plot`: optimal vs closed-loop paths and errors.

    ``summary`` is the :func:`bound_summary` of the same result (settling
    time and ratio come from there).
    """

    min_time_s: float
    settling_time_s: float
    optimal_t: np.ndarray
    optimal_poses: np.ndarray
    optimal_wheels: np.ndarray
    closed_loop_t: np.ndarray
    closed_loop_poses: np.ndarray
    closed_loop_wheels: np.ndarray
    reference: np.ndarray  # (K, 6) on closed_loop_t
    wheel_speed_max: float
    summary: dict
    settling_tolerance_m: float = SETTLING_TOLERANCE_M


def min_time_data(design, intervals: int = 60, horizon: float | None = None, result=None) -> MinTimeData:
    """Optimal trajectory and the controller's, over ``horizon`` s (default ``1.5 max(T*, settling)``).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> data = min_time_data(load_design("default"), intervals=30)  # doctest: +SKIP
    >>> data.optimal_poses.shape[1]  # doctest: +SKIP
    3
    """
    res = result if result is not None else minimum_time(design, intervals=intervals)
    summary = bound_summary(design, result=res)
    settling = summary["settling_time_s"]
    t, poses, wheels, _ = _closed_loop_guess(design, SETTLING_TOLERANCE_M)
    ref = design.reference.evaluate(t)
    horizon = horizon if horizon is not None else 1.5 * max(res.min_time_s, settling)
    keep = t <= horizon
    return MinTimeData(res.min_time_s, settling, res.t, res.poses, res.wheels, t[keep], poses[keep],
                       wheels[keep], ref[keep], design.robot.wheel_speed_max, summary)


def min_time_plot(data: MinTimeData):
    """Figure: paths in the plane, distance to the reference and wheel speeds, optimal vs controller."""
    fig, axes = new_figure(1, 3, figsize=(13, 4))
    ax = axes[0]
    ax.plot(data.reference[:, 0], data.reference[:, 1], "k:", label="reference")
    ax.plot(data.closed_loop_poses[:, 0], data.closed_loop_poses[:, 1], label="controller")
    ax.plot(data.optimal_poses[:, 0], data.optimal_poses[:, 1], "o-", ms=2, label=f"time-optimal (T*={data.min_time_s:.2f} s)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    ax = axes[1]
    err = np.hypot(*(data.closed_loop_poses[:, :2] - data.reference[:, :2]).T)
    ax.semilogy(data.closed_loop_t, np.maximum(err, 1e-6), label="controller |e|")
    ax.axvline(data.min_time_s, color="C1", label="T*")
    ax.axvline(data.settling_time_s, color="C0", ls="--", label=f"settling ({data.settling_tolerance_m:g} m)")
    ax.axhline(data.settling_tolerance_m, color="gray", lw=0.5)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|p - p_d| (m)")
    ax.legend(fontsize=8)
    ax = axes[2]
    ax.step(data.optimal_t[:-1], data.optimal_wheels, where="post")
    ax.plot(data.closed_loop_t, data.closed_loop_wheels, lw=0.8, alpha=0.6)
    ax.axhline(data.wheel_speed_max, color="k", lw=0.5)
    ax.axhline(-data.wheel_speed_max, color="k", lw=0.5)
    ax.set_xlim(0, data.closed_loop_t[-1])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("wheel speed (rad/s)")
    return fig
