"""Minimum-time benchmark: how fast can the plant catch the reference at all, within its actuator limits?

Optimal control problem on the plant driven by its actuators (the derived
actuated dynamics, with the design's parameters): the actuators are the
controls, piecewise constant on ``N`` intervals of free length and bounded
by their limits; the final time ``T`` is their total. At ``T`` the plant must
be *on* the moving reference: its state equals the flat map of the
reference's jet at ``T`` (angles compared through sine and cosine), and each
plant input that a prolongation carries (a kinematic robot's speed, a dynamic
model's force) equals its reference value, through one final hold interval
of free length ``h_end`` in ``[0, Ts]`` (the controller's sample time): the
actuators can jump, so that condition needs an interval of its own. A
plant's monitored limits (``FlatPlant.limits``) are constraints too, at every
node (the state there with the actuators held from it); a quantity can cross
its bound between nodes by what the held interval lets it move.

Direct multiple shooting with the simulator's integrator
(:func:`flatdesign.simulation.simulator.plant_step_function` with a variable
step): the plant's exact held-input flow where it has one (a constant command
held over an interval is then integrated without error), else RK4 substeps;
solved by IPOPT through CasADi Opti. Since the reference at
the unknown ``T`` is not a CasADi expression, its jet is replaced by a
second-order Taylor expansion around the previous estimate ``T0`` and the
problem is re-solved (warm-started) until ``T`` stops moving or the terminal
conditions hold for the true reference to 1e-10.

What ``T*`` is, honestly: the least catch-up time over actuator commands
that are piecewise constant on ``N`` intervals of free length, found by a
local solver from several starting points. Every such control is admissible
in continuous time, so ``T*`` is an *upper* bound on the continuous-time
minimum (exactly so on an exact flow; up to the RK4 error otherwise); refining ``N`` can only lower its global
optimum. The starts do not depend on the design's gains: the closed loop of
the design's own controller, the closed loops of gain-independent pole
placements, and, where the plant knows one (``PlantExtras.analytic_min_time``,
a differential-drive robot's spin-straight-spin path), the analytic solution, whose time the
result must then match. Every start is solved and the best converged one
wins; an unconverged start's last estimate is no bound (its terminal
conditions do not hold for the true reference) and is reported as such.

If IPOPT finds no solution from any start an
:class:`~flatdesign.errors.OptimizationError` is raised; a result whose
re-expansion loop did not finish has ``converged`` False.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> res = minimum_time(load_design("default"), intervals=40)  # doctest: +SKIP
>>> res.min_time_s > 0, res.converged  # doctest: +SKIP
(True, True)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.errors import OptimizationError, ParameterError
from flatdesign.limits import BOUND_DEFAULT_INTERVALS as DEFAULT_INTERVALS
from flatdesign.limits import BOUND_MAX_INTERVALS as MAX_INTERVALS
from flatdesign.simulation.fast_kernel import FastKernel
from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M, simulation_metrics
from flatdesign.simulation.simulator import plant_integrator, plant_step_function, simulate
from flatdesign.validation import check_int, check_substeps

__all__ = ["MinTimeResult", "MinTimeData", "MAX_INTERVALS", "minimum_time", "bound_summary", "min_time_data"]

#: Terminal-condition violation below which the Taylor re-expansion has converged.
_RESIDUAL_TOL = 1e-10
#: Error poles (rad/s) of the gain-independent pole-placement starts.
SEED_POLES = (1.0, 3.0)
#: A converged T* this close to a proved lower bound is the global minimum: the other starts are skipped.
LOWER_BOUND_RTOL = 1e-7


@dataclass(frozen=True, eq=False)
class MinTimeResult:
    """Optimal catch-up: ``t`` (N+2,), ``states`` (N+2, n_x), ``actuators`` (N+1, n_act) per interval.

    The last interval is the free-length hold (``hold_time_s``, in ``[0, Ts]``).
    ``integrator`` says how the plant was stepped (exact flow or RK4).
    ``converged`` is True only when the last IPOPT solve succeeded and the
    Taylor re-expansion loop finished (``T`` stopped moving, or the terminal
    conditions already hold for the true reference to 1e-10); otherwise
    ``min_time_s`` is the last estimate and must not be used as a bound.
    ``start`` names the starting point that won; ``starts`` lists every
    start's ``(name, T, converged)``.
    """

    min_time_s: float
    t: np.ndarray
    states: np.ndarray
    actuators: np.ndarray
    hold_time_s: float
    iterations: int
    terminal_residual: float
    solver_status: str
    converged: bool
    start: str = ""
    starts: tuple = ()
    integrator: str = ""


class _Problem:
    """Everything the OCP needs from a design, computed once."""

    def __init__(self, design, substeps=None):
        self.design = design
        self.loop = loop = design.inner
        self.params = design.plant.vector
        self.ranges = loop.ranges(self.params)
        self.Ts = design.controller.sample_time
        step = plant_step_function(design.model, None, substeps)
        self.integrator = plant_integrator(design.model, substeps)
        x, a, h = ca.SX.sym("x", len(loop.plant_states)), ca.SX.sym("act", len(loop.actuators)), ca.SX.sym("h")
        self.shoot = ca.Function("fd_shoot", [x, a, h], [step(x, a, ca.DM(self.params), h)],
                                 ["x", "act", "h"], ["x_next"])
        self.chart = loop.chart_for_direction(design.direction)
        self.feedforward = loop.feedforward_function(self.chart)
        self.angles = [i for i, s in enumerate(loop.plant_states) if s in set(loop.plant.angles)]
        index = {u: j for j, u in enumerate(loop.plant_inputs)}
        self.carried = [(i, index[u]) for i, s in enumerate(loop.prolongation_states)
                        if (u := loop.carried_inputs.get(s)) is not None]
        self.order = loop.order
        self.m = loop.flat_dimension
        self.monitored = self._monitored_function(loop)

    def _monitored_function(self, loop):
        """``(x, act) -> (value, low, high)`` of the monitored limits, or None without any.

        The OCP has the plant's state and actuators only: a carried prolongation state is the plant
        input it carries (the actuators' own, through the actuator map); a monitored limit on
        another prolongation state (a chain's) cannot be stated here and is refused.
        """
        ranges = loop.monitored_ranges(self.params)
        if ranges is None:
            return None
        carried = set(loop.carried_inputs)
        for m in loop.plant.monitored_limits:
            stray = [s.name for s in m.expression.free_symbols & set(loop.prolongation_states) if s not in carried]
            if stray:
                raise ParameterError(f"bound: the monitored limit {m.name} depends on {', '.join(sorted(stray))}, a "
                                     f"prolongation state the minimum-time problem does not have (it steers the "
                                     f"actuators of the plant directly)")
        x, a = ca.SX.sym("x", len(loop.plant_states)), ca.SX.sym("act", len(loop.actuators))
        p = ca.DM(self.params)
        u = loop.actuator_map(x, a, p)
        index = {s: j for j, s in enumerate(loop.plant_inputs)}
        zeta = ca.vertcat(*[u[index[loop.carried_inputs[s]]] if s in carried else ca.SX(0)
                            for s in loop.prolongation_states]) if loop.prolongation_states else ca.SX(0, 1)
        value = loop.monitored_function(x, zeta, a, p)
        return ca.Function("fd_bound_monitored", [x, a], [value], ["x", "act"], ["value"]), ranges

    def reference_jet(self, T0, T):
        """Second-order Taylor expansion of ``y_d, ..., y_d^(r)`` at ``T`` around ``T0`` (CasADi in ``T``)."""
        jet = self.design.reference.jet([T0], self.order + 2)[0]
        dt = T - T0
        rows = [jet[j] + jet[j + 1] * dt + 0.5 * jet[j + 2] * dt**2 for j in range(self.order + 1)]
        return ca.vertcat(*[rows[j][i] for j in range(self.order + 1) for i in range(self.m)])

    def terminal(self, x_end, act_end, jet):
        """Terminal equalities and inequalities: state on the reference, carried inputs matched."""
        X, Z, _, _, _ = self.feedforward(jet, ca.DM(self.params))
        eqs, ineqs = [], []
        for i in range(len(self.loop.plant_states)):
            if i in self.angles:
                # on the circle: sin of the difference vanishes, cos is positive (one equation: LICQ holds)
                eqs.append(ca.sin(x_end[i] - X[i]))
                ineqs.append(ca.cos(x_end[i] - X[i]))
            else:
                eqs.append(x_end[i] - X[i])
        u_end = self.loop.actuator_map(x_end, act_end, ca.DM(self.params))
        for i, j in self.carried:
            eqs.append(u_end[j] - Z[i])
        return ca.vertcat(*eqs), ca.vertcat(*ineqs) if ineqs else None

    def residual(self, x_last, act_end, h_end, T):
        """``(state at T, max violation of the terminal conditions for the true reference at T)``."""
        x_end = np.array(self.shoot(x_last, act_end, h_end)).reshape(-1)
        jet = self.design.reference_vector([T])[0]
        eqs, ineqs = self.terminal(ca.DM(x_end), ca.DM(act_end), ca.DM(jet))
        viol = float(np.max(np.abs(np.array(eqs)))) if eqs.numel() else 0.0
        if ineqs is not None:
            viol = max(viol, float(np.max(np.maximum(0.0, -np.array(ineqs)))))
        return x_end, viol


def _check_reachable(design):
    """Each carried plant input must be reachable at the reference somewhere on the horizon."""
    loop = design.inner
    ranges = loop.carried_input_ranges(design.plant.vector)
    chart = loop.chart_for_direction(design.direction)
    t = design.sample_times()[:: max(1, design.n_samples // 4000)]
    ff = loop.feedforward(design.reference_vector(t), design.plant.vector, chart)
    for i, s in enumerate(loop.prolongation_states):
        if s not in ranges:
            continue
        low, high = ranges[s]
        need = ff["zeta"][:, i]
        need = need[np.isfinite(need)]
        # how far the reference's value is outside the range at its nearest sample (0: reachable there)
        gap = np.maximum(need - high, low - need)
        if not (gap.size and float(gap.min()) <= 0.0):
            within = f"|{s.name}| <= {high:.6g}" if low == -high else f"{low:.6g} <= {s.name} <= {high:.6g}"
            nearest = f"{float(need[np.argmin(gap)]):.6g}" if gap.size else "no finite value"
            raise ParameterError(
                f"reference: expected {within} (what the actuators deliver) somewhere on the "
                f"horizon, got {nearest} at the nearest: no controller can catch this reference")


def _closed_loop_run(design, controller_spec=None):
    """Nominal closed loop from the fast kernel: ``(t, states, actuators)`` of the design or a variant."""
    if controller_spec is not None:
        design = dataclasses.replace(design, controller=controller_spec)
    t = design.sample_times()
    out = FastKernel(design.controller_config()).run(design.reference_vector(t), design.initial.plant_state(),
                                                     design.plant.vector, design.initial.prolongation())
    return t, out.states[:t.size], out.actuators


def _cut_at_catch(design, t, states, actuators, tol):
    """Cut a run where it first comes within ``tol`` of the reference: ``(T, X, A)``."""
    loop = design.inner
    flat = [loop.plant_states.index(c) for c in loop.flat_output]
    err = np.linalg.norm(states[:, flat] - design.reference_vector(t)[:, :loop.flat_dimension], axis=1)
    finite = np.all(np.isfinite(states), axis=1)
    inside = np.flatnonzero((err <= tol) & finite)
    k = int(inside[0]) if inside.size else int(np.flatnonzero(finite)[-1])
    k = max(k, 10)
    return float(t[k]), states[: k + 1], actuators[: k + 1]


def _resample(t, states, actuators, N):
    """``N`` equal intervals over ``[0, t[-1]]``: ``(X (n_x, N+1), A (n_a, N), h (N,))``."""
    T = float(t[-1])
    tk = np.linspace(0.0, T, N + 1)
    X = np.vstack([np.interp(tk, t, states[:, i]) for i in range(states.shape[1])])
    mid = 0.5 * (tk[:-1] + tk[1:])
    A = np.vstack([np.interp(mid, t, actuators[:, i]) for i in range(actuators.shape[1])])
    return X, A, np.full(N, T / N)


def _starts(design, problem, N, tol, guess, analytic):
    """The starting points, lazily: ``(name, (X, A, h, A_end, h_end))``; gain-independent ones included.

    The analytic path comes first: when it reaches the proved lower bound the
    other starts (each a closed-loop run, some compiled anew) are skipped.
    """
    if guess is not None:
        T, X, A = guess
        X = np.asarray(X, float).reshape(len(problem.loop.plant_states), N + 1)
        A = np.asarray(A, float).reshape(len(problem.loop.actuators), N)
        yield "given", (X, A, np.full(N, float(T) / N), A[:, -1], 0.0)
        return
    if analytic is not None and analytic.get("path") is not None:
        yield "analytic path", _path_start(problem, analytic["path"], N)
    runs = [("design's closed loop", None)]
    for lam in SEED_POLES:
        try:
            spec = dataclasses.replace(design.controller, type="poles", pole=lam, integral=False)
        except ParameterError:
            continue
        runs.append((f"pole placement at -{lam:g}", spec))
    for name, spec in runs:
        try:
            t, states, actuators = _closed_loop_run(design, spec)
        except (ParameterError, ValueError):
            continue
        T, S, A = _cut_at_catch(design, t, states, actuators, tol)
        X, Ak, h = _resample(t[: S.shape[0]], S, A, N)
        yield name, (X, Ak, h, Ak[:, -1], 0.0)


def _path_start(problem, path, N):
    """A start from a piecewise-constant path ``[(actuators, duration), ...]`` spread over ``N`` intervals."""
    x = problem.design.initial.plant_state()
    segments = [(np.asarray(a, float), float(h)) for a, h in path if h > 0]
    n_a = len(problem.loop.actuators)
    A, H = np.zeros((n_a, N)), np.zeros(N)
    # each segment gets a share of the intervals (at least one), the rest hold still with zero length
    counts = [max(1, int(N * h / sum(hh for _, hh in segments))) for _, h in segments]
    while sum(counts) > N:
        counts[int(np.argmax(counts))] -= 1
    k = 0
    for (a, h), c in zip(segments, counts):
        A[:, k:k + c] = a[:, None]
        H[k:k + c] = h / c
        k += c
    X = np.zeros((len(x), N + 1))
    X[:, 0] = x
    for i in range(N):
        X[:, i + 1] = np.array(problem.shoot(X[:, i], A[:, i], H[i])).reshape(-1)
    return X, A, H, A[:, max(k - 1, 0)], 0.0


def _solve_from(problem, start, N, max_iter, verbose):
    """Taylor re-expansion loop from one start; returns a MinTimeResult (unconverged ones flagged)."""
    design = problem.design
    loop = problem.loop
    n_x, n_a = len(loop.plant_states), len(loop.actuators)
    X_init, A_init, h_init, Ae_init, he_init = start
    T0 = float(np.sum(h_init) + he_init)
    low, high = ca.DM(problem.ranges.low), ca.DM(problem.ranges.high)
    status, it, converged = "not run", 0, False
    solved = False
    for it in range(1, max_iter + 1):  # noqa: B007 (the count of rounds is reported)
        opti = ca.Opti()
        X = opti.variable(n_x, N + 1)
        A = opti.variable(n_a, N)
        h = opti.variable(N)
        Ae = opti.variable(n_a)
        h_end = opti.variable()
        T = ca.sum1(h) + h_end
        opti.minimize(T)
        opti.subject_to(X[:, 0] == ca.DM(design.initial.plant_state()))
        for k in range(N):
            opti.subject_to(X[:, k + 1] == problem.shoot(X[:, k], A[:, k], h[k]))
        x_end = problem.shoot(X[:, N], Ae, h_end)
        eqs, ineqs = problem.terminal(x_end, Ae, problem.reference_jet(T0, T))
        opti.subject_to(eqs == 0)
        if ineqs is not None:
            opti.subject_to(ineqs >= 0)
        opti.subject_to(opti.bounded(ca.repmat(low, 1, N), A, ca.repmat(high, 1, N)))
        opti.subject_to(opti.bounded(low, Ae, high))
        if problem.monitored is not None:
            # each monitored limit at every node: its state with the actuators held from it
            f, ranges = problem.monitored
            for k in range(N):
                opti.subject_to(opti.bounded(ca.DM(ranges.low), f(X[:, k], A[:, k]), ca.DM(ranges.high)))
            opti.subject_to(opti.bounded(ca.DM(ranges.low), f(X[:, N], Ae), ca.DM(ranges.high)))
        opti.subject_to(opti.bounded(0.0, h, 10.0 * max(T0, problem.Ts)))
        opti.subject_to(opti.bounded(0.0, h_end, problem.Ts))
        opti.set_initial(X, X_init)
        opti.set_initial(A, problem.ranges.clip(np.asarray(A_init).T).T)
        opti.set_initial(h, np.maximum(h_init, 1e-6))
        opti.set_initial(Ae, problem.ranges.clip(Ae_init))
        opti.set_initial(h_end, he_init)
        opts = {"ipopt.print_level": 5 if verbose else 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": 3000, "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-11}
        opti.solver("ipopt", opts)
        try:
            sol = opti.solve()
        except RuntimeError:
            status = _return_status(opti, "failed")
            converged = False
            break
        solved = True
        status = _return_status(opti, "ok")
        X_init, A_init = np.array(sol.value(X)).reshape(n_x, N + 1), np.array(sol.value(A)).reshape(n_a, N)
        h_init = np.maximum(np.array(sol.value(h)).reshape(N), 0.0)
        Ae_init, he_init = np.array(sol.value(Ae)).reshape(n_a), float(np.clip(sol.value(h_end), 0.0, problem.Ts))
        T_new = float(np.sum(h_init) + he_init)
        # Done when T stops moving, or when the Taylor model is already exact enough at the
        # solution: the terminal conditions hold for the true reference.
        moved = abs(T_new - T0) > 1e-9 * max(1.0, T_new)
        T0 = T_new
        _, residual = problem.residual(X_init[:, N], Ae_init, he_init, T0)
        converged = status == "Solve_Succeeded" and (not moved or residual <= _RESIDUAL_TOL)
        if converged:
            break
    if not solved:
        return None, status
    grid = np.r_[0.0, np.cumsum(h_init), T0]
    x_end, residual = problem.residual(X_init[:, N], Ae_init, he_init, T0)
    states = np.vstack([X_init.T, x_end])
    actuators = np.vstack([A_init.T, Ae_init])
    return MinTimeResult(T0, grid, states, actuators, he_init, it, residual, status, bool(converged)), status


def minimum_time(design, intervals: int = DEFAULT_INTERVALS, substeps: int | None = None, tol: float = SETTLING_TOLERANCE_M,
                 max_iter: int = 20, guess=None, verbose: bool = False) -> MinTimeResult:
    """Least time ``T*`` to bring the design's plant onto its moving reference within the actuator limits.

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
        Plant, reference, initial state and sample time (the hold interval bound).
    intervals : int
        Piecewise-constant control intervals (of free length).
    substeps : int or None
        RK4 steps per interval; None (the default): the plant's exact
        held-input flow where it has one, else the simulator's default RK4.
    tol : float
        Error (m) at which the closed-loop starts are cut.
    max_iter : int
        Taylor re-expansions of the reference at most, per start.
    guess : tuple or None
        ``(T, X (n_x, N+1), A (n_act, N))``: one start of your own instead of the built-in ones.
    verbose : bool
        Let IPOPT print its iterations.

    Returns
    -------
    MinTimeResult
        ``min_time_s`` (``T*``, s, an upper estimate of the continuous-time
        minimum that tightens with ``intervals``), the optimal states and
        actuator commands, and ``converged``: use ``T*`` as a bound only when
        it is True.

    Raises
    ------
    flatdesign.errors.OptimizationError
        No start gave IPOPT a solution (the statuses are listed).
    flatdesign.errors.ParameterError
        ``intervals``, ``substeps`` or ``max_iter`` out of range, or a
        reference the plant cannot reach.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> minimum_time(load_design("default"), intervals=30).min_time_s < 20  # doctest: +SKIP
    True
    """
    N = check_int("intervals", intervals, 2, MAX_INTERVALS)
    M = check_substeps(substeps)
    max_iter = check_int("max_iter", max_iter)
    _check_reachable(design)
    problem = _Problem(design, M)
    known = design.model.extras.analytic_min_time
    analytic = known(design) if known is not None and guess is None else None
    lower = analytic["lower_bound_s"] if analytic is not None else None
    best, tried, statuses = None, [], []
    for name, start in _starts(design, problem, N, tol, guess, analytic):
        if best is not None and best.converged and lower is not None \
                and best.min_time_s <= lower * (1 + LOWER_BOUND_RTOL):
            break  # at the proved lower bound: the global minimum
        result, status = _solve_from(problem, start, N, max_iter, verbose)
        statuses.append(f"{name}: {status}")
        if result is None:
            continue
        tried.append((name, result.min_time_s, result.converged))
        better = best is None or (result.converged, -result.min_time_s) > (best.converged, -best.min_time_s)
        if better:
            best = dataclasses.replace(result, start=name)
    if best is None:
        raise OptimizationError(f"design: expected a feasible minimum-time problem, got no solution from IPOPT "
                                f"with {N} intervals ({'; '.join(statuses)})")
    return dataclasses.replace(best, starts=tuple(tried), integrator=problem.integrator)


def _return_status(opti, default):
    try:
        return str(opti.stats().get("return_status", default))
    except RuntimeError:  # no solver statistics at all
        return default


def _design_metrics(design):
    """Tracking metrics of the design's own controller (accurate simulator + :mod:`flatdesign.simulation.metrics`)."""
    return simulation_metrics(simulate(design))


def bound_summary(design, intervals: int = DEFAULT_INTERVALS, result: MinTimeResult | None = None, metrics: dict | None = None,
                  **kwargs) -> dict:
    """Summary: ``min_time_s``, ``settling_time_s``, ``settling_ratio``, ``converged``, the analytic check.

    ``starts`` lists every start: a converged one with its ``min_time_s``
    (a bound), an unconverged one with ``last_estimate_s`` instead (no bound).
    ``settling_ratio`` is the design's settling time (``|e| <=``
    :data:`~flatdesign.simulation.metrics.SETTLING_TOLERANCE_M`) over ``T*``,
    the one place it is computed. ``analytic`` holds the plant's analytic
    minimum time where one applies (``{"min_time_s", "lower_bound_s",
    "exact", "matches"}``: ``matches`` when ``T*`` agrees with it to 1e-4 s),
    else ``None`` with ``analytic_note`` saying why. ``result`` and
    ``metrics`` reuse earlier computations. Values may be ``inf``: pass the
    dict through :func:`flatdesign.jsonio.json_ready` before writing JSON.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> sorted(bound_summary(load_design("default"), intervals=30))[:3]  # doctest: +SKIP
    ['analytic', 'analytic_note', 'converged']
    """
    res = result if result is not None else minimum_time(design, intervals=intervals, **kwargs)
    metrics = metrics if metrics is not None else _design_metrics(design)
    settling = float(metrics["settling_time_s"])
    known = design.model.extras.analytic_min_time
    analytic, note = None, f"plant {design.model.name!r} knows no analytic minimum time"
    if known is not None:
        found = known(design)
        if found is None:
            note = "no analytic minimum time applies to this scenario"
        else:
            analytic = {k: found[k] for k in ("min_time_s", "lower_bound_s", "exact")}
            analytic["matches"] = bool(abs(res.min_time_s - found["min_time_s"]) <= 1e-4)
            note = found.get("note", "")
    return {
        "design": design.name,
        "plant": design.model.name,
        "min_time_s": res.min_time_s,
        "settling_time_s": settling,
        "settling_ratio": settling / res.min_time_s if res.min_time_s > 0 else math.inf,
        "max_error_m": float(metrics["max_error_m"]),
        "intervals": int(res.actuators.shape[0] - 1),
        "hold_time_s": res.hold_time_s,
        "terminal_residual": res.terminal_residual,
        "taylor_iterations": res.iterations,
        "solver_status": res.solver_status,
        "converged": res.converged,
        "start": res.start,
        "integrator": res.integrator,
        "starts": [_start_entry(n, t, c) for n, t, c in res.starts],
        "analytic": analytic,
        "analytic_note": note,
    }


def _start_entry(name, T, converged):
    """One start in the summary: a converged start's ``T`` is a bound, an unconverged one's only its last estimate."""
    if converged:
        return {"start": name, "converged": True, "min_time_s": T}
    return {"start": name, "converged": False, "last_estimate_s": T,
            "note": "not converged: its terminal conditions do not hold, so this time is no bound"}


@dataclass(frozen=True, eq=False)
class MinTimeData:
    """Numbers behind :func:`flatdesign.report.min_time_figures.min_time_plot`: optimal vs closed-loop runs.

    ``summary`` is the :func:`bound_summary` of the same result (settling
    time and ratio come from there).
    """

    min_time_s: float
    settling_time_s: float
    optimal_t: np.ndarray
    optimal_states: np.ndarray
    optimal_actuators: np.ndarray
    closed_loop_t: np.ndarray
    closed_loop_states: np.ndarray
    closed_loop_actuators: np.ndarray
    reference: np.ndarray  # (K, m) on closed_loop_t
    flat_indices: tuple
    actuator_ranges: ActuatorRanges
    actuator_names: tuple
    summary: dict
    settling_tolerance_m: float = SETTLING_TOLERANCE_M


def min_time_data(design, intervals: int = DEFAULT_INTERVALS, horizon: float | None = None, result=None) -> MinTimeData:
    """Optimal trajectory and the controller's, over ``horizon`` s (default ``1.5 max(T*, settling)``).

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
        The design; its own scenario is simulated for the closed-loop run.
    intervals : int
        Control intervals of a new :func:`minimum_time` solve.
    horizon : float, optional
        End of the closed-loop trajectory kept (s).
    result : MinTimeResult, optional
        A solve of the same design already done (then ``intervals`` is not used).

    Returns
    -------
    MinTimeData
        ``T*``, the settling time, the optimal and the closed-loop states and
        actuator commands, the reference, the actuator limits and the
        :func:`bound_summary`.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> data = min_time_data(load_design("default"), intervals=30)  # doctest: +SKIP
    >>> data.optimal_states.shape[1]  # doctest: +SKIP
    3
    """
    res = result if result is not None else minimum_time(design, intervals=intervals)
    summary = bound_summary(design, result=res)
    settling = summary["settling_time_s"]
    t, states, actuators = _closed_loop_run(design)
    loop = design.inner
    ref = design.reference_vector(t)[:, :loop.flat_dimension]
    horizon = horizon if horizon is not None else 1.5 * max(res.min_time_s, settling)
    keep = t <= horizon
    flat = tuple(loop.plant_states.index(c) for c in loop.flat_output)
    return MinTimeData(res.min_time_s, settling, res.t, res.states, res.actuators, t[keep], states[keep],
                       actuators[keep], ref[keep], flat, loop.ranges(design.plant.vector), loop.actuator_names,
                       summary)
