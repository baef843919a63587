"""Time-optimal timing along a path within the actuator limits: what ``flatdesign plan`` computes.

A path is a reference's geometry ``gamma(s)`` on its own time ``s`` in
``[s_0, s_1]`` (:meth:`flatdesign.simulation.references.Reference.planning_path`;
a periodic path is one period). A *timing* is a monotone ``s(t)``, ``t`` in
``[0, T]``: the reference ``y(t) = gamma(s(t))`` goes along the same path at
another pace. Its derivatives follow from those of ``gamma`` and ``s``
(Faa di Bruno), so its feedforward (the flat maps,
:meth:`flatdesign.control.inner_loop.InnerLoop.feedforward`) is a function
of the timing alone. :func:`plan` finds the timing with the least ``T``
whose feedforward keeps every actuator within ``(1 - margin)`` of its limit,
leaving ``margin`` for the feedback:

* ``s(tau)``, ``tau = t / T``, is a clamped B-spline of degree
  ``p = max(5, r + 2)`` on ``intervals`` uniform knot intervals (``C^(p-1)``);
* not periodic: rest to rest, the first and last ``p`` coefficients equal
  ``s_0`` and ``s_1`` (derivatives ``1 .. p - 1`` of ``s`` vanish at both
  ends, so ``y`` starts and ends at rest as smoothly as the spline it
  becomes); periodic: ``s(1) = s_0 + P`` and every derivative of ``s``
  matches at ``tau = 0`` and ``1``;
* the coefficients increase (``s`` is monotone, strictly inside);
* at ``collocation`` points of ``(0, 1)``: ``|act_i| <= (1 - margin) limit_i``;
* minimize ``T``: CasADi Opti with IPOPT, from a feasible start (the
  uniform-pace timing, slowed until it is within the limits).

The optimum is the fastest timing *in this spline family*, constrained at
the collocation points and re-solved with a tightened bound until its peak
on a fine grid, resampled around the grid's highest peaks, is within
``1 - margin``: an upper bound on the least time over all smooth
timings, which refining ``intervals`` lowers (the unconstrained optimum is
bang-bang and not smooth). The result is sampled into a ``spline``
reference table (the design-ready output), whose own feedforward is then
checked on a fine grid (``output_peak_fraction``) with its distance to the
planned ``y(t)`` (``max_deviation``): the margin absorbs both.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> res = plan(load_design("rest_to_rest"), margin=0.2)  # doctest: +SKIP
>>> res.peak_fraction <= 0.8 + 1e-6  # doctest: +SKIP
True
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.errors import OptimizationError, ParameterError
from flatdesign.limits import PLAN_DEFAULT_INTERVALS as DEFAULT_INTERVALS
from flatdesign.limits import PLAN_DEFAULT_MARGIN as DEFAULT_MARGIN
from flatdesign.limits import PLAN_MARGIN_RANGE
from flatdesign.limits import PLAN_MAX_INTERVALS as MAX_INTERVALS
from flatdesign.simulation.design_file import dump_table
from flatdesign.simulation.feasibility import reference_feasibility
from flatdesign.simulation.references import MAX_POINTS, PERIOD_RANGE, SAME_POINT_RTOL, Spline
from flatdesign.simulation.references.piecewise import compose_jets
from flatdesign.simulation.references.splines import degree_for
from flatdesign.validation import check_int, check_real

__all__ = ["PlanResult", "plan", "check_margin", "reference_toml", "DEFAULT_MARGIN", "DEFAULT_INTERVALS",
           "MAX_INTERVALS", "MAX_WORK"]

#: Collocation points per knot interval.
COLLOCATION_PER_INTERVAL = 6
#: Most operations of the collocated feedforward (its operations per point times the collocation points,
#: ``6 intervals``): IPOPT's memory and time grow with it. Measured on the project's 2-core machine (shared
#: with other jobs): 400 waypoints at 32 intervals (2.7e6) solve in 17 s CPU and 690 MB, 100 waypoints at
#: 128 intervals (2.7e6) in 23 s and 800 MB, 2000 waypoints at 7 intervals (2.9e6) in 23 s and 700 MB;
#: 590 composite segments at 32 (3.0e6) take 36 s and 680 MB to reach IPOPT's iteration limit; 700
#: waypoints at 32 (4.7e6) had not finished after 300 s.
#: About 430 waypoints or spline points, or 600 composite segments, at the default 32 intervals.
MAX_WORK = 3_000_000
#: The output spline is refined until it stays this close to the planned path (fraction of the path's extent).
FIT_RTOL = 1e-4
#: Most points of an output spline refined automatically: export-c takes a C reference of at most
#: ``export.c_api.MAX_REFERENCE_OPERATIONS`` operations, about 200 spline points, so a plan stays exportable.
MAX_AUTO_OUTPUT_POINTS = 192
#: Least coefficient step of the timing spline, as a fraction of the path's span per coefficient (s strictly monotone).
MONOTONE_FLOOR = 1e-4
#: Points of the fine grid on which the planned timing and the output spline are checked.
CHECK_POINTS = 4001
#: The final check resamples the fine grid's highest local peaks (this many) at this many points each.
LOCAL_PEAKS = 16
LOCAL_POINTS = 33
#: IPOPT iterations at most per solve (a feasible plan takes well under a hundred).
MAX_ITER = 500
#: Re-solves at most with a tightened collocated bound while the checked peak exceeds ``1 - margin``.
REFINEMENTS = 6
#: Each tightening aims this fraction below ``1 - margin``, so that the next check lands within the cap.
PEAK_SLACK = 1e-7
#: The checked peak is never above ``1 - margin``, and the optimum uses what it may: it ends within this
#: fraction below (the tests' tightness tolerance).
PEAK_RTOL = 1e-3
#: Output points closer than this (times the coordinates' scale) to the previous one are left out: where the
#: timing is at rest the planned path barely moves between samples, and a spline's points must differ.
OUTPUT_SAME_POINT_RTOL = 1e3 * SAME_POINT_RTOL


def check_margin(value) -> float:
    """The feedback margin: a fraction in the open interval :data:`~flatdesign.limits.PLAN_MARGIN_RANGE`, (0, 1)."""
    value = check_real("margin", value)
    lo, hi = PLAN_MARGIN_RANGE
    if not lo < value < hi:  # an open interval, which check_real's closed ``within`` cannot say
        raise ParameterError(f"margin: expected a fraction in ({lo:g}, {hi:g}) of each actuator limit kept for the "
                             f"feedback, got {value!r}")
    return value


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A planned timing and the ``spline`` reference that carries it.

    ``total_time_s``: ``T``; ``reference``: the output
    :class:`~flatdesign.simulation.references.Spline`; ``table``: its design
    file table; ``peak_fraction``: the largest ``|act_i| / limit_i`` of the
    planned ``y(t)`` on a fine grid, resampled around its peaks (never above
    ``1 - margin``); ``output_peak_fraction``: the same for the output spline;
    ``max_deviation``: the largest distance between the two (flat-output
    units, m). ``t``, ``s``: the timing on the fine grid; ``coefficients``:
    the timing spline's (``s(tau)``, ``tau = t / T``). ``note``: why the
    plan differs from what was asked (e.g. a periodic path planned from rest
    to rest), else empty.
    """

    total_time_s: float
    reference: Spline
    table: dict
    margin: float
    peak_fraction: float
    output_peak_fraction: float
    peak_actuator: str
    max_deviation: float
    solver_status: str
    solve_time_s: float
    iterations: int
    intervals: int
    path_start: float
    path_end: float
    periodic: bool
    start_point: tuple
    start_direction: tuple
    t: np.ndarray
    s: np.ndarray
    coefficients: np.ndarray
    note: str = ""

    def summary(self) -> dict:
        """JSON-ready: the reference table, the total time and the checks."""
        return {"total_time_s": self.total_time_s, "reference": self.table, "margin": self.margin,
                "peak_fraction": self.peak_fraction, "output_peak_fraction": self.output_peak_fraction,
                "peak_actuator": self.peak_actuator, "max_deviation": self.max_deviation,
                "solver_status": self.solver_status, "solve_time_s": self.solve_time_s,
                "iterations": self.iterations, "intervals": self.intervals, "periodic": self.periodic,
                "path_span": [self.path_start, self.path_end], "start_point": list(self.start_point),
                "start_direction": list(self.start_direction), "note": self.note}


class _Timing:
    """The timing spline ``s(tau)`` on ``[0, 1]``: basis matrices of its derivatives at given points."""

    def __init__(self, intervals, degree):
        from scipy.interpolate import BSpline  # SciPy: only once a plan is solved, not to check its inputs
        self.degree = p = degree
        self.size = intervals + p
        inner = np.linspace(0.0, 1.0, intervals + 1)
        self.knots = np.r_[[0.0] * p, inner, [1.0] * p]
        self._basis = BSpline(self.knots, np.eye(self.size), p, extrapolate=False)

    def matrices(self, tau, order):
        """``[B_j]``, ``B_j (len(tau), size)``: ``s^(j)(tau) = B_j c``, ``j = 0..order`` (derivatives in tau)."""
        tau = np.clip(np.asarray(tau, float), 0.0, 1.0)
        return [np.nan_to_num(self._basis(tau, nu=j)) if j <= self.degree else np.zeros((tau.size, self.size))
                for j in range(order + 1)]


def _limited_ranges(loop, params) -> ActuatorRanges:
    """The ranges the plan keeps: every actuator's, then every monitored limit's (``FlatPlant.limits``)."""
    act, monitored = loop.ranges(params), loop.monitored_ranges(params)
    if monitored is None:
        return act
    return ActuatorRanges(act.low + monitored.low, act.high + monitored.high)


def _point_function(loop, path_ref, chart):
    """SX function ``(s_jet (r + 1), params) -> act``: the feedforward of ``gamma(s(t))`` from ``s, s', ..., s^(r)``.

    ``act`` holds the actuators, then the monitored quantities (the order of :func:`_limited_ranges`).
    """
    r, m = loop.order, loop.flat_dimension
    sj = ca.SX.sym("s_jet", r + 1)
    params = ca.SX.sym("params", len(loop.parameters))
    g = path_ref.casadi_jet(sj[0], r)
    gamma = [g[j * m:(j + 1) * m] for j in range(r + 1)]
    y = compose_jets(gamma, [sj[j] for j in range(r + 1)])
    x, zeta, _, _, act = loop.feedforward_function(chart)(ca.vertcat(*y), params)
    limited = ca.vertcat(act, loop.monitored_function(x, zeta, act, params))
    return ca.Function("fd_plan_feedforward", [sj, params], [limited], ["s_jet", "params"], ["act"])


def _time_jets(B, c, T):
    """``s^(j)(t) = B_j c / T^j`` as rows of a ``(r + 1, K)`` matrix (NumPy or CasADi)."""
    rows = [(B[j] @ c) / T**j for j in range(len(B))]
    return ca.horzcat(*rows).T if isinstance(c, (ca.MX, ca.SX)) else np.vstack(rows)


def _y_jet(path_ref, s_jets, order):
    """Jet of ``y = gamma(s(t))`` in NumPy: ``(K, order + 1, m)`` from ``s_jets (order + 1, K)``."""
    g = path_ref.jet(s_jets[0], order)
    y = compose_jets([g[:, j, :] for j in range(order + 1)], [s_jets[j][:, None] for j in range(order + 1)])
    return np.stack(y, axis=1)


def _ratios(loop, f_map, s_jets, params, ranges):
    """The fraction of its range each actuator's feedforward needs, ``(K, n_act)``."""
    act = np.array(f_map(s_jets, np.tile(params[:, None], (1, s_jets.shape[1])))).T
    return ranges.fraction(act)


def plan(design, margin: float = DEFAULT_MARGIN, intervals: int = DEFAULT_INTERVALS, span: float | None = None,
         points: int | None = None, verbose: bool = False) -> PlanResult:
    """The fastest timing of ``design``'s reference path within its plant's actuator limits, less ``margin``.

    A periodic path whose constant pace needs no actuator effort at any
    speed (a torque-driven robot on a circle: the model limits no speed) has
    no fastest periodic timing; it is planned for one lap from rest to rest
    instead, and ``note`` says so.

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
        The plant, its limits and the path (its reference's geometry).
    margin : float
        Fraction in (0, 1) of each actuator limit kept for the feedback.
    intervals : int
        Knot intervals of the timing spline (4 .. :data:`MAX_INTERVALS`).
    span : float, optional
        Where an endless path (a line) ends, in s of the reference's own time.
    points : int, optional
        Points of the output spline (default: refined until within :data:`FIT_RTOL`); fewer where the
        timing rests (samples within :data:`OUTPUT_SAME_POINT_RTOL` of the previous one are left out).
    verbose : bool
        Let IPOPT print its iterations.

    Returns
    -------
    PlanResult
        The total time ``T`` (s), the ``spline`` reference and its design-file
        table, the peak actuator fraction along it and the solver's status.

    Raises
    ------
    flatdesign.errors.OptimizationError
        If IPOPT finds no timing (the message carries its status), or the
        checked peak stays above ``1 - margin`` after :data:`REFINEMENTS`
        tightenings.
    flatdesign.errors.ParameterError
        A margin outside (0, 1), ``intervals`` or ``points`` out of range, an
        endless path without ``span``, a path and ``intervals`` whose
        collocated feedforward exceeds :data:`MAX_WORK` operations (refused
        before any solve), or a plan longer than a reference may last.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> result = plan(load_design("rest_to_rest"), intervals=8)
    >>> result.solver_status, round(result.peak_fraction, 6)      # 1 - margin of the limit, no more
    ('Solve_Succeeded', 0.8)
    >>> result.table["type"], result.reference.times[-1] == result.total_time_s
    ('spline', True)
    """
    margin = check_margin(margin)
    L = check_int("intervals", intervals, 4, MAX_INTERVALS)
    if points is not None:
        points = check_int("points", points, 3, MAX_POINTS)
    loop = design.inner
    params = design.plant.vector
    limits = _limited_ranges(loop, params)
    if span is not None:
        try:
            design.reference.planning_path(None)
        except ParameterError:  # an endless path: span says where it ends
            pass
        else:
            raise ParameterError(f"span: expected no span for a {type(design.reference).__name__} reference (its "
                                 f"path has an end of its own; span is for an endless line), got {span!r}")
    path = design.reference.planning_path(span)
    ref, s0, s1, periodic = path.reference, path.start, path.end, path.periodic
    r = loop.order
    p = max(5, r + 2)
    if not periodic and L < p:  # p coefficients are fixed at each end: fewer intervals leave no step free
        raise ParameterError(f"intervals: expected at least {p} for a path with two ends on a plant of relative "
                             f"degree {r} (its timing spline has degree {p}), got {L}")
    timing = _Timing(L, p)
    M = timing.size
    K = COLLOCATION_PER_INTERVAL * L
    tau = (np.arange(K) + 0.5) / K
    B = timing.matrices(tau, r)
    chart = loop.chart_for_direction(design.direction)
    f_point = _point_function(loop, ref, chart)
    if f_point.n_instructions() * K > MAX_WORK:  # before any solve: IPOPT's memory and time grow with it
        raise ParameterError(_too_large(f_point.n_instructions(), L))
    f_map = f_point.map(K)
    cap = limits.shrunk(1.0 - margin)

    # start: uniform pace between the fixed ends, slowed until feasible
    note = ""
    c_init = _start_coefficients(timing, s0, s1, periodic)
    T0, worst, unbounded = _feasible_start(loop, f_map, B, c_init, params, limits, 1.0 - margin, s1 - s0)
    if unbounded and periodic:  # no fastest periodic timing: one lap from rest to rest has one
        path = dataclasses.replace(path, periodic=False)
        periodic = False
        note = ("the path is periodic, but its constant pace needs no actuator effort at any speed (the model "
                "limits no speed), so there is no fastest periodic timing: planned for one lap from rest to rest")
        c_init = _start_coefficients(timing, s0, s1, periodic)
        T0, worst, unbounded = _feasible_start(loop, f_map, B, c_init, params, limits, 1.0 - margin, s1 - s0)
    if unbounded:
        raise OptimizationError("plan: no fastest timing: the feedforward stays within the limits at every pace "
                                "tried (the model limits nothing this path reaches)")

    opti = ca.Opti()
    c = opti.variable(M)
    T = opti.variable()
    opti.minimize(T)
    if periodic:
        ends = timing.matrices([0.0, 1.0], p - 1)
        opti.subject_to(ca.mtimes(ca.DM(ends[0][:1]), c) == s0)
        opti.subject_to(ca.mtimes(ca.DM(ends[0][1:]), c) == s1)
        for j in range(1, p):
            opti.subject_to(ca.mtimes(ca.DM(ends[j][1:] - ends[j][:1]), c) == 0)
        steps = range(M - 1)
    else:
        opti.subject_to(c[:p] == s0)
        opti.subject_to(c[M - p:] == s1)
        steps = range(p - 1, M - p)
    floor = MONOTONE_FLOOR * (s1 - s0) / M
    opti.subject_to(ca.vertcat(*[c[i + 1] - c[i] for i in steps]) >= floor)
    opti.subject_to(opti.bounded(1e-6 * T0, T, 1e3 * T0))
    act = f_map(_time_jets([ca.DM(b) for b in B], c, T), ca.repmat(ca.DM(params), 1, K))
    shrink = opti.parameter()  # tightens the collocated bound when the fine grid finds an excess between points
    opti.subject_to(opti.bounded(ca.repmat(ca.DM(cap.low), 1, K) * shrink, act,
                                 ca.repmat(ca.DM(cap.high), 1, K) * shrink))
    opti.set_initial(c, c_init)
    opti.set_initial(T, T0)
    # expand: the NLP in SX, several times faster to evaluate than the MX graph
    opti.solver("ipopt", {"expand": True, "print_time": False, "ipopt.print_level": 5 if verbose else 0,
                          "ipopt.sb": "yes", "ipopt.max_iter": MAX_ITER, "ipopt.tol": 1e-9})
    fine = _FineGrid(timing, f_point, r, params, limits)
    target = 1.0 - margin
    factor, solve_time, iters = 1.0, 0.0, 0
    tried = []  # (collocated bound factor, the peak it gave between the points)
    for _ in range(REFINEMENTS + 1):
        opti.set_value(shrink, factor)
        start = time.process_time()
        try:
            sol = opti.solve()
        except RuntimeError:
            raise OptimizationError(_failure(opti, margin, worst)) from None
        finally:
            solve_time += time.process_time() - start
        iters += int(opti.stats().get("iter_count", 0))
        c_opt, T_opt = np.array(sol.value(c)).reshape(-1), float(sol.value(T))
        peak = fine.peak(c_opt, T_opt)[0]
        if peak <= target:
            break
        tried.append((factor, peak))
        factor = _tightened(tried, target)
        opti.set_initial(c, c_opt)
        opti.set_initial(T, T_opt)
    else:
        raise OptimizationError(f"plan: the timing still needs {peak:.9g} of a limit between its collocation points, "
                                f"above {target:g}, after {REFINEMENTS} tightenings; try more --intervals")
    longest = PERIOD_RANGE[0][1]
    if T_opt > longest:
        raise ParameterError(f"margin: expected a margin whose plan lasts at most {longest:g} s (what a reference may "
                             f"last), got {margin!r}: the fastest timing within {target:g} of the limits takes "
                             f"{T_opt:.4g} s; take a smaller margin")
    return _result(design, loop, ref, timing, c_opt, T_opt, path, margin, fine, params,
                   str(opti.stats().get("return_status", "")), solve_time, iters, L, points, note)


def _tightened(tried, target):
    """The next factor on the collocated bound, from the ``(factor, peak)`` pairs tried so far.

    The first step takes the excess between the collocation points off proportionally; a
    tightened bound lowers the peak between the points by only part of what it takes off the
    points, so from the second step on the peak's response to the factor is read from the last
    two tries (a secant), and the step is never smaller than the proportional one.
    """
    factor, peak = tried[-1]
    aim = target * (1.0 - PEAK_SLACK)
    step = factor * target / peak * (1.0 - PEAK_SLACK)  # the excess between the collocation points, taken off
    if len(tried) >= 2:
        (f0, p0), (f1, p1) = tried[-2:]
        slope = (p1 - p0) / (f1 - f0) if f1 != f0 else 0.0
        if slope > 0.0:
            step = min(step, f1 + (aim - p1) / slope)
    return step


def _start_coefficients(timing, s0, s1, periodic):
    """The uniform pace: ``s(tau) = s0 + (s1 - s0) tau`` exactly if periodic, else between the fixed ends."""
    M, p = timing.size, timing.degree
    if periodic:
        return s0 + (s1 - s0) * _greville(timing)
    return s0 + (s1 - s0) * np.clip((np.arange(M) - (p - 1)) / (M - 2 * p + 1), 0.0, 1.0)


def _too_large(per_point, L):
    """The refusal of a path and ``intervals`` beyond :data:`MAX_WORK` (one line, the cap and the way out)."""
    K = COLLOCATION_PER_INTERVAL * L
    most = MAX_WORK // (COLLOCATION_PER_INTERVAL * per_point)
    got = f"{per_point} operations per point times {K} collocation points = {per_point * K}"
    cap = (f"the collocated feedforward within {MAX_WORK} operations, what plan solves in about a minute and 1 GB: "
           f"about 430 waypoints or 600 composite segments at {DEFAULT_INTERVALS} intervals")
    if most >= 4:
        return f"intervals: expected at most {most} for this path ({cap}), got {L} ({got})"
    return f"design.reference: expected a path that plan can solve ({cap}), got {got}; use fewer points or segments"


class _FineGrid:
    """The planned feedforward on :data:`CHECK_POINTS` points of ``[0, 1]`` (ends excluded: at rest, singular).

    The peak is then resampled between the neighbours of each of the
    :data:`LOCAL_PEAKS` highest local maxima of the grid, at
    :data:`LOCAL_POINTS` points each: the excess of a smooth peak between
    samples falls with the square of their spacing.
    """

    def __init__(self, timing, f_point, order, params, limits):
        self.tau = np.linspace(0.0, 1.0, CHECK_POINTS)
        self.B = timing.matrices(self.tau, order)
        self.f = f_point.map(CHECK_POINTS - 2)
        self.f_local = f_point.map(LOCAL_PEAKS * LOCAL_POINTS)
        self.timing, self.order = timing, order
        self.params, self.limits = params, limits

    def peak(self, c, T):
        """``(largest |act_i| / limit_i, index of its actuator)`` of the timing ``(c, T)``."""
        s_jets = _time_jets(self.B, c, T)[:, 1:-1]
        ratio = _ratios(None, self.f, s_jets, self.params, self.limits)
        worst = np.nan_to_num(np.nanmax(ratio, axis=1, initial=-np.inf), nan=-np.inf)
        # interior point i sits at tau[i + 1]; its neighbours bound the interval resampled
        high = np.r_[True, worst[1:] >= worst[:-1]] & np.r_[worst[:-1] >= worst[1:], True]
        local = np.flatnonzero(high)
        local = local[np.argsort(-worst[local])][:LOCAL_PEAKS]
        local = np.resize(local, LOCAL_PEAKS)
        tau = np.concatenate([np.linspace(self.tau[i], self.tau[i + 2], LOCAL_POINTS) for i in local])
        tau = np.clip(tau, self.tau[1], self.tau[-2])  # never the ends themselves
        near = _ratios(None, self.f_local, _time_jets(self.timing.matrices(tau, self.order), c, T), self.params,
                       self.limits)
        both = np.vstack([ratio, near])
        return float(np.nanmax(both)), int(np.nanargmax(np.nanmax(both, axis=0)))


def _failure(opti, margin, worst):
    hint = ""
    if worst is not None:
        hint = (f"; even the slowest start tried needs |{worst[0]}| at {worst[1]:.3g} times its limit: the path's "
                f"geometry alone may exceed it")
    return (f"plan: IPOPT found no timing within {1 - margin:g} of the actuator limits (status {_status(opti)})"
            f"{hint}")


def _greville(timing):
    """Greville abscissae of the timing spline: coefficients there give ``s(tau) = tau`` exactly."""
    p, t = timing.degree, timing.knots
    return np.array([np.mean(t[i + 1:i + p + 1]) for i in range(timing.size)])


def _feasible_start(loop, f_map, B, c, params, limits, cap, span):
    """``(T0, worst, unbounded)``: a duration at which the start timing keeps every ``|act_i| / limit_i <= cap``.

    ``worst`` is ``None``, or ``(actuator, fraction)`` when even the slowest
    duration tried (``1.5^60`` times the span) needs more: a limit that no
    pace satisfies (e.g. a steering angle set by the curvature alone).
    ``unbounded``: the start stays within the limits at every faster pace
    tried too (``1.2^-60`` times the feasible duration): no limit bounds
    the pace.
    """
    T = span
    for _ in range(60):
        ratio = _ratios(loop, f_map, _time_jets(B, c, T), params, limits)
        if np.all(np.isfinite(ratio)) and np.max(ratio) <= cap:
            break
        T *= 1.5
    else:
        ratio = np.where(np.isfinite(ratio), ratio, np.inf)
        i = int(np.argmax(np.max(ratio, axis=0)))
        return T, ((loop.actuator_names + loop.monitored_names)[i], float(np.max(ratio[:, i]))), False
    for _ in range(60):  # as tight as the start allows: IPOPT then starts near the optimum's scale
        ratio = _ratios(loop, f_map, _time_jets(B, c, T / 1.2), params, limits)
        if not (np.all(np.isfinite(ratio)) and np.max(ratio) <= cap):
            return T, None, False
        T /= 1.2
    return T, None, True


def _status(opti):
    try:
        return str(opti.stats().get("return_status", "failed"))
    except RuntimeError:
        return "failed"


def _result(design, loop, ref, timing, c, T, path, margin, fine, params, status, solve_time, iters, L, points, note):
    tau = fine.tau
    s_jets = _time_jets(fine.B, c, T)
    peak, which = fine.peak(c, T)
    peak_actuator = (loop.actuator_names + loop.monitored_names)[which]
    y_fine = _y_jet(ref, s_jets, 0)[:, 0, :]
    extent = max(float(np.max(np.ptp(y_fine, axis=0))), 1e-12)
    n = points if points is not None else min(max(2 * L + 1, 16), MAX_AUTO_OUTPUT_POINTS)
    while True:
        table, spline = _output(ref, timing, c, T, n, path.periodic, degree_for(loop.order + 1))
        deviation = float(np.max(np.linalg.norm(spline.jet(tau * T, 0)[:, 0, :] - y_fine, axis=1)))
        if points is not None or deviation <= FIT_RTOL * extent or n >= MAX_AUTO_OUTPUT_POINTS:
            break
        n = min(2 * n, MAX_AUTO_OUTPUT_POINTS)
    check = reference_feasibility(spline, design.model, params, tau * T, design.direction,
                                  design.controller.guard_floor)
    g1 = ref.jet([path.start], 1)[0, 1]
    direction = g1 / np.linalg.norm(g1) if np.linalg.norm(g1) > 0 else g1
    output_peak = max(float(check.peak_ratio), check.monitored_peak_ratio)
    return PlanResult(T, spline, table, margin, peak, output_peak, peak_actuator, deviation, status,
                      solve_time, iters, L, path.start, path.end, path.periodic, tuple(y_fine[0].tolist()),
                      tuple(float(x) for x in direction), tau * T, s_jets[0], np.array(c), note)


def _output(ref, timing, c, T, n, periodic, degree):
    """The planned ``y`` sampled at ``n`` times (closing point included if periodic) as a ``spline`` table.

    ``degree``: the least the plant needs (:func:`~flatdesign.simulation.references.splines.degree_for`), so
    that ``simulate`` takes the table as printed.
    """
    tau = np.linspace(0.0, 1.0, n)
    y = _y_jet(ref, _time_jets(timing.matrices(tau, 0), c, T), 0)[:, 0, :]
    if periodic:
        y[-1] = y[0]  # the closing point, exactly
    keep = _distinct(y, OUTPUT_SAME_POINT_RTOL * max(1.0, float(np.max(np.abs(y)))))
    y, tau = y[keep], tau[keep]
    times = [float(x) for x in tau * T]
    table = {"type": "spline", "points": [[float(v) for v in row] for row in y], "times": times,
             "periodic": bool(periodic), "degree": degree}
    return table, Spline(points=table["points"], times=times, periodic=periodic, degree=degree)


def _distinct(y, tol):
    """Indices of the rows of ``y`` kept, first and last included, each more than ``tol`` from the previous one."""
    keep = [0]
    for i in range(1, len(y) - 1):
        if np.linalg.norm(y[i] - y[keep[-1]]) > tol:
            keep.append(i)
    while len(keep) > 1 and np.linalg.norm(y[-1] - y[keep[-1]]) <= tol:
        keep.pop()  # the last point stays; an interior one too close to it goes
    return keep + [len(y) - 1]


def reference_toml(table: dict) -> str:
    """A ``[reference]`` table as TOML text (numbers to full precision, one point per line).

    Written by the design files' one writer, :func:`flatdesign.simulation.design_file.dump_table`.
    """
    return dump_table("reference", table)
