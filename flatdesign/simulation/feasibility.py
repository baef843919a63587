"""Feasibility of a reference from the flat maps: what the actuators must deliver to follow it, before a run.

Along a reference ``y_d(t)`` the flat maps give every plant quantity from
``y_d, y_d', ..., y_d^(r)`` alone
(:meth:`flatdesign.control.inner_loop.InnerLoop.feedforward`): in
particular the actuator commands that make the plant follow the reference
exactly (motor speeds or torques, a speed and a steering angle). A reference
whose feedforward needs more than an actuator's limit cannot be tracked by
any controller; one that needs most of it leaves little for the feedback.

The commands check a design's reference over the whole run, between the
controller's samples too (:func:`feasibility_data`, :func:`between_times`):

* the grid is the controller's sample times plus, wherever the reference
  changes faster than that, a finer one: at most ``1 / POINTS_PER_SCALE``
  of the reference's own time scale ``tau`` (a circle's ``R / v``, a
  lemniscate's ``period / (4 pi)``, a polynomial piece's length over its
  degree, an arc's ``R / v``), and every break of a piecewise reference
  (and the left limit at a composite path's joints, where its jet steps);
  a periodic reference's feedforward repeats, so one period of fine grid
  suffices;
* then the final check: around every grid maximum of an actuator within
  :data:`PEAK_SLACK` of its largest one, a zoom of :data:`REFINE_LEVELS`
  levels of :data:`REFINE_POINTS` points locates the peak between the
  grid points;
* a reference whose motion (a move's duration, a path's time, a periodic
  reference's period) spans fewer than :data:`MIN_MOVE_SAMPLES` samples is
  refused however small its feedforward: the controller cannot see it.

The guarantee: every peak reported is attained by the reference (no
over-reading). If the feedforward varies on the reference's time scale
(its second derivative in time at most its peak over ``tau^2``), the
grid under-reads no peak by more than ``1 / (8 POINTS_PER_SCALE^2)``
(2e-3 of it), so the peak lies in the bracket of one of the grid maxima
within :data:`PEAK_SLACK` (four times that) of the largest, and the zoom
brings it to rounding where it is the only maximum in its bracket (at
most :data:`MAX_PEAKS` per actuator are zoomed: a periodic reference's
equal peaks need one). A reference type this module does not know (a
:class:`~flatdesign.simulation.references.FunctionReference`) is checked
on the sample times and zoomed only.

Where the quantity the linearizing feedback divides by (the plant's
:class:`~flatdesign.symbolic.plant.SingularityGuard`, e.g. the speed) is
below the guard floor, the controller evaluates its feedback at the floor.
The check then takes, per actuator, the larger of two needs, each attained:
what the controller commands at zero tracking error (the flat maps with the
guarded quantity at the floor) and what following the reference exactly
needs (the flat maps themselves, which divide by the small quantity). So a
slow tight path is judged by what it needs: a steering angle on a curve
tighter than the plant turns does not shrink with the pace, and the
controller's value at the floor under-reads it (0.73 against the exact 1.53
times the steering limit on a 0.2 m circle at 0.03 m/s). Only where the
reference *comes to rest* (a run of samples below the floor in which the
guarded quantity falls to :data:`REST_FRACTION` of its largest in the run,
changes sign, or the flat maps are not finite) is the controller's value alone checked: the
exact need grows without bound there (a steering angle tends to pi/2 on a
curve ending at rest) over a vanishing distance, and within rounding of rest
it is a ratio of rounding errors. Every sample below the floor is *singular*
(listed in the notes); only where the flat maps are not finite (the
reference at rest, or through zero flat velocity) is nothing checked.

:func:`require_feasible` is what the commands call (``simulate``, ``sweep``,
``export-c``): an infeasible reference is a
:class:`~flatdesign.errors.ParameterError` naming the time and the factor
unless ``allow`` is set, in which case it becomes a note.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> report = feasibility_data(load_design("default"))
>>> report.feasible, round(report.peak_ratio, 4), report.peak_actuator
(True, 0.7178, 'w_R')
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.control.inner_loop import inner_loop
from flatdesign.errors import ParameterError
from flatdesign.jsonio import json_ready
from flatdesign.simulation import references as refs

__all__ = ["FeasibilityReport", "reference_feasibility", "feasibility_data", "require_feasible", "between_times",
           "LIMIT_RTOL", "MAX_SAMPLES", "POINTS_PER_SCALE", "MIN_MOVE_SAMPLES", "REST_FRACTION"]

#: A feedforward within this relative excess of its limit is within it (rounding of the flat maps).
LIMIT_RTOL = 1e-9
#: Most samples checked; a longer run is checked on an even subsample of its sample times (and the finer grid).
MAX_SAMPLES = 200_000
#: Singular intervals listed in notes and summaries.
MAX_LISTED = 5
#: Grid points per time scale of the reference, at least (where the sample times are coarser).
POINTS_PER_SCALE = 8
#: A reference whose motion spans fewer samples than this is refused (the controller cannot see it).
MIN_MOVE_SAMPLES = 5
#: Grid maxima within this fraction of an actuator's largest are zoomed into (the grid's under-reading, bounded).
PEAK_SLACK = 1.0 / (2.0 * POINTS_PER_SCALE**2)
#: Most grid maxima zoomed into per actuator.
MAX_PEAKS = 4
#: Zoom levels around a grid maximum, and points per level (each level narrows the bracket by (REFINE_POINTS - 1) / 2).
REFINE_LEVELS = 4
REFINE_POINTS = 17
#: A run of samples below the guard floor in which the guarded quantity falls to this fraction of its largest in
#: the run comes to rest (a slow path keeps its pace): there only the controller's command is checked, not the
#: flat maps' need (unbounded near rest on a curve).
REST_FRACTION = 0.1
#: The left limit at a joint where the jet steps is taken this far (relative to ``max(1, t)``) before it.
JOINT_RTOL = 1e-9


def _digits(x, other=1.0, least=3):
    """``x`` with the fewest significant digits (at least ``least``) that keep its order against ``other``.

    A factor above 1 never reads as 1 (``1.000001``, not ``1``), nor a value above a limit as the limit.
    """
    side = (x > other) - (x < other)
    for d in range(least, 18):
        text = f"{x:.{d}g}"
        y = float(text)
        if (y > other) - (y < other) == side:
            return text
    return repr(x)


@dataclass(frozen=True, eq=False)
class FeasibilityReport:
    """The feedforward along a reference against the actuator limits.

    Attributes
    ----------
    t : (N,) s, the grid checked (sample times, and finer where the reference is faster)
    actuators : (N, n_act) feedforward actuator commands (NaN where the flat maps are not finite; at the
        singular samples, the larger of the controller's, with the guarded quantity at the floor, and the
        flat maps' where the reference does not come to rest there)
    ranges : ActuatorRanges, the actuators' ranges
    names, units : the actuators' names and the limits' units
    singular : (N,) bool, samples where the flat maps are singular (below the guard floor, or not finite)
    guard : name of the guarded quantity (``None``: the plant has no guard)
    guard_floor : its floor
    guard_unit : its unit
    zoom : ``(t, actuators, singular, controllers)`` at the points of the final check around the grid peaks
        (counted in the peaks; empty: none)
    move_time : s, the time the reference's motion spans (``None``: unknown, or no end)
    sample_time : s, the controller's (``None``: the move is not compared with it)
    monitored : ``(t, values)``, the feedforward of each monitored limit (``FlatPlant.limits``) at every
        point checked (grid and zoom); ``values`` is ``(n, k)``, NaN where the flat maps are not finite
    monitored_ranges : ActuatorRanges or None, their ranges (None: the plant has no monitored limit)
    monitored_names, monitored_units : their names and units
    controllers : (N, n_act) bool, the values that are the controller's at the guard floor (not the flat maps')
    """

    t: np.ndarray
    actuators: np.ndarray
    ranges: ActuatorRanges
    names: tuple
    units: tuple
    singular: np.ndarray
    guard: str | None
    guard_floor: float | None
    guard_unit: str = ""
    zoom: tuple = ()
    move_time: float | None = None
    sample_time: float | None = None
    monitored: tuple = ()
    monitored_ranges: ActuatorRanges | None = None
    monitored_names: tuple = ()
    monitored_units: tuple = ()
    controllers: np.ndarray | None = None

    @cached_property
    def _from_controller(self) -> np.ndarray:
        """``(N_points, n_act)`` bool over grid and zoom: the value checked is the controller's at the floor."""
        grid = (np.zeros(self.actuators.shape, dtype=bool) if self.controllers is None
                else np.asarray(self.controllers, dtype=bool))
        if not self.zoom:
            return grid
        return np.vstack([grid, np.asarray(self.zoom[3], dtype=bool)])

    @cached_property
    def _monitored_peak(self):
        """``(fraction, time, index, value)`` of the monitored limit that comes nearest its range, or None."""
        if self.monitored_ranges is None or not self.monitored:
            return None
        t, values = self.monitored
        with np.errstate(invalid="ignore"):
            r = self.monitored_ranges.fraction(values)
        if not np.any(np.isfinite(r)):
            return None
        k, j = divmod(int(np.nanargmax(r)), r.shape[1])
        return float(r[k, j]), float(t[k]), j, float(values[k, j])

    @property
    def monitored_peak_ratio(self) -> float:
        """The largest fraction of its range a monitored limit takes (:meth:`ActuatorRanges.fraction`); -inf without."""
        peak = self._monitored_peak
        return -math.inf if peak is None else peak[0]

    def monitored_per_limit(self) -> list:
        """Per monitored limit: ``{"name", "range", "unit", "min", "max", "fraction", "time_s"}`` (the peak's time)."""
        if self.monitored_ranges is None or not self.monitored:
            return []
        t, values = self.monitored
        with np.errstate(invalid="ignore"):
            r = self.monitored_ranges.fraction(values)
        out = []
        for j, name in enumerate(self.monitored_names):
            finite = np.isfinite(r[:, j])
            k = int(np.nanargmax(r[:, j])) if np.any(finite) else None
            out.append({"name": name, "range": [self.monitored_ranges.low[j], self.monitored_ranges.high[j]],
                        "unit": self.monitored_units[j],
                        "min": float(np.nanmin(values[:, j])) if k is not None else None,
                        "max": float(np.nanmax(values[:, j])) if k is not None else None,
                        "fraction": None if k is None else float(r[k, j]),
                        "time_s": None if k is None else float(t[k])})
        return out

    @property
    def within_monitored_limits(self) -> bool:
        """No point checked takes a monitored limit outside its range (to :data:`LIMIT_RTOL` of its half-width)."""
        peak = self._monitored_peak
        return peak is None or not peak[0] > 1.0 + LIMIT_RTOL

    @cached_property
    def ratios(self) -> np.ndarray:
        """``(N, n_act)``: the fraction of its range each actuator needs on the grid (``|act_i| / limit_i`` for
        a symmetric limit), NaN where the flat maps are not finite."""
        return self.ranges.fraction(self.actuators)

    @cached_property
    def _points(self):
        """Grid and zoom together: ``(t, actuators, ratios, singular)``."""
        if not self.zoom:
            return self.t, self.actuators, self.ratios, self.singular
        t, act, singular = self.zoom[:3]
        act = np.vstack([self.actuators, act])
        return np.r_[self.t, t], act, self.ranges.fraction(act), np.r_[self.singular, singular]

    @cached_property
    def _peak(self):
        r = self._points[2]
        if not np.any(np.isfinite(r)):
            return math.nan, -1, -1
        flat = int(np.nanargmax(r))
        k, i = divmod(flat, r.shape[1])
        return float(r[k, i]), k, i

    @property
    def peak_ratio(self) -> float:
        """Largest ``|act_i| / limit_i`` over the points checked (NaN if the flat maps are finite at none)."""
        return self._peak[0]

    @property
    def peak_time(self) -> float:
        k = self._peak[1]
        return float(self._points[0][k]) if k >= 0 else math.nan

    @property
    def peak_actuator(self) -> str | None:
        i = self._peak[2]
        return self.names[i] if i >= 0 else None

    @property
    def peak_value(self) -> float:
        k, i = self._peak[1:]
        return float(self._points[1][k, i]) if k >= 0 else math.nan

    @property
    def too_short(self) -> bool:
        """The reference's motion spans fewer than :data:`MIN_MOVE_SAMPLES` samples."""
        return (self.move_time is not None and self.sample_time is not None
                and self.move_time < MIN_MOVE_SAMPLES * self.sample_time)

    @property
    def within_limits(self) -> bool:
        """No point checked needs more than an actuator limit (to :data:`LIMIT_RTOL`), or leaves a monitored one."""
        return not self.peak_ratio > 1.0 + LIMIT_RTOL and self.within_monitored_limits

    @property
    def feasible(self) -> bool:
        """Within the limits everywhere, and the motion not too short for the controller's samples."""
        return self.within_limits and not self.too_short

    @cached_property
    def singular_intervals(self) -> list:
        """``[(t_first, t_last), ...]``: the runs of consecutive singular samples."""
        s = np.r_[False, self.singular, False].astype(int)
        starts, ends = np.flatnonzero(np.diff(s) == 1), np.flatnonzero(np.diff(s) == -1) - 1
        return [(float(self.t[a]), float(self.t[b])) for a, b in zip(starts, ends)]

    def per_actuator(self) -> list:
        """Per actuator: ``{"actuator", "peak", "limit", "unit", "fraction", "time_s"}`` over the points checked."""
        t, act, ratios, _ = self._points
        out = []
        for i, name in enumerate(self.names):
            r = ratios[:, i]
            if np.any(np.isfinite(r)):
                k = int(np.nanargmax(r))
                peak, frac, when = float(abs(act[k, i])), float(r[k]), float(t[k])
            else:
                peak = frac = when = None
            entry = {"actuator": name, "peak": peak, "limit": self.ranges.as_json()[i], "unit": self.units[i],
                     "fraction": json_ready(frac), "time_s": when}
            if not self.ranges.is_symmetric(i):
                entry["value"] = None if peak is None else float(act[k, i])  # the peak's sign says which bound
            out.append(entry)
        return out

    def summary(self) -> dict:
        """JSON-ready numbers: feasibility, the peak (fraction of its limit, time, actuator), singular intervals."""
        finite = json_ready  # a non-finite number is written as null
        return {"feasible": bool(self.feasible), "peak_fraction": finite(self.peak_ratio),
                "peak_time_s": finite(self.peak_time), "peak_actuator": self.peak_actuator,
                "peak_value": finite(self.peak_value),
                "actuators": self.per_actuator(), "samples": int(self.t.size),
                "move_time_s": self.move_time, "too_short": bool(self.too_short),
                "guard": self.guard, "guard_floor": self.guard_floor, "guard_unit": self.guard_unit,
                "singular_samples": int(np.count_nonzero(self.singular)),
                "singular_intervals": [list(iv) for iv in self.singular_intervals[:MAX_LISTED]],
                "singular_interval_count": len(self.singular_intervals),
                "monitored_limits": self.monitored_per_limit()}

    def _bound(self, i: int) -> float:
        """The bound of actuator ``i`` nearest the peak value (on its side of the range's middle)."""
        return self.ranges.high[i] if self.peak_value >= self.ranges.centre[i] else self.ranges.low[i]

    def _monitored_need(self) -> str:
        frac, when, j, value = self._monitored_peak
        ranges, unit = self.monitored_ranges, self.monitored_units[j]
        sep = f" {unit}" if unit else ""
        high = value >= ranges.centre[j]
        bound = ranges.high[j] if high else ranges.low[j]
        return (f"the feedforward takes the monitored limit {self.monitored_names[j]} to {_digits(value, bound, 4)}{sep} "
                f"at t = {when:.4g} s, {'above its upper' if high else 'below its lower'} bound {bound:.4g}{sep} "
                f"(range {ranges.text(j, unit)})")

    def _actuator_need(self) -> str:
        k, i = self._peak[1:]
        unit = f" {self.units[i]}" if self.units[i] else ""
        floor = ""
        if self._points[3][k]:
            floor = (f" (the controller's, with |{self.guard}| at its floor {self.guard_floor:g} {self.guard_unit})"
                     if self._from_controller[k, i] else
                     f" (the flat maps', with |{self.guard}| below its floor {self.guard_floor:g} {self.guard_unit})")
        if self.ranges.is_symmetric(i):
            limit = self.ranges.high[i]
            return (f"the feedforward{floor} needs |{self.peak_actuator}| = "
                    f"{_digits(abs(self.peak_value), limit, 4)}{unit} at t = {self.peak_time:.4g} s, "
                    f"{_digits(self.peak_ratio)} times its limit {limit:.4g}{unit}")
        bound = self._bound(i)
        side = "above its upper" if bound == self.ranges.high[i] else "below its lower"
        return (f"the feedforward{floor} needs {self.peak_actuator} = {_digits(self.peak_value, bound, 4)}{unit} at "
                f"t = {self.peak_time:.4g} s, {side} limit {bound:.4g}{unit} by "
                f"{abs(self.peak_value - bound):.3g}{unit} (range {self.ranges.text(i, self.units[i])}, "
                f"{_digits(self.peak_ratio)} times its half-width from the middle)")

    def _short(self) -> str:
        return (f"its motion takes {self.move_time:.4g} s, fewer than {MIN_MOVE_SAMPLES} samples of "
                f"{self.sample_time:g} s: the controller cannot see it")

    def _need(self) -> str:
        """What the reference needs beyond the limits: the actuator's excess, the monitored limit's, or both."""
        parts = [] if not self.peak_ratio > 1.0 + LIMIT_RTOL else [self._actuator_need()]
        return "; ".join(parts + ([] if self.within_monitored_limits else [self._monitored_need()]))

    def _problems(self) -> list:
        return ([self._short()] if self.too_short else []) + ([self._need()] if not self.within_limits else [])

    def message(self) -> str:
        """The one-line error for an infeasible reference."""
        what = "the actuators" if self.within_monitored_limits else "the plant's limits"
        return (f"reference: infeasible for {what}: {'; '.join(self._problems())}; slow the reference down "
                f"('flatdesign plan' finds the fastest timing within the limits) or pass --allow-infeasible")

    def text(self) -> str:
        """One line for the text output of the commands."""
        short = f"; {self._short()}" if self.too_short else ""
        if self.peak_actuator is None:
            state = "INFEASIBLE: " if self.too_short else ""
            return f"feasibility: {state}every sample is singular (the reference is at rest); nothing to check{short}"
        i = self._peak[2]
        unit = f" {self.units[i]}" if self.units[i] else ""
        state = "within the limits" if self.feasible else "INFEASIBLE"
        if self.ranges.is_symmetric(i):
            peak = f"|{self.peak_actuator}| = {_digits(abs(self.peak_value), self.ranges.high[i], 4)}{unit}"
            of = f"{_digits(self.peak_ratio)} of its limit"
        else:
            peak = f"{self.peak_actuator} = {_digits(self.peak_value, self._bound(i), 4)}{unit}"
            of = (f"{_digits(self.peak_ratio)} of the way from the middle of its range "
                  f"{self.ranges.text(i, self.units[i])} to a bound")
        monitored = ""
        if self._monitored_peak is not None:
            frac, when, j, _ = self._monitored_peak
            bounds = self.monitored_ranges.text(j, self.monitored_units[j])
            share = (f"of its limit {bounds}" if self.monitored_ranges.is_symmetric(j)
                     else f"of the way from the middle of its range {bounds} to a bound")
            monitored = (f"; nearest monitored limit {self.monitored_names[j]} at {_digits(frac)} {share} "
                         f"(t = {when:.4g} s)")
        return (f"feasibility: {state}: peak feedforward {peak} at t = {self.peak_time:.4g} s, "
                f"{of}{monitored}; {len(self.singular_intervals)} singular interval(s){short}")

    def notes(self) -> list:
        """Notes: an allowed infeasibility, the singular intervals."""
        out = [f"reference: {self._short()}: the tracking will fail (--allow-infeasible)"] if self.too_short else []
        if not self.within_limits:
            out.append(f"reference: {self._need()}: "
                       + ("the actuators will saturate" if self.peak_ratio > 1.0 + LIMIT_RTOL
                          else "the plant will leave it") + " (--allow-infeasible)")
        if self.singular_intervals:
            where = ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in self.singular_intervals[:MAX_LISTED])
            extra = len(self.singular_intervals) - MAX_LISTED
            more = f" and {extra} more" if extra > 0 else ""
            what = (f"|{self.guard}| is below the guard floor {self.guard_floor:g} {self.guard_unit}".rstrip()
                    if self.guard is not None
                    else "the flat maps are not finite")
            out.append(f"reference: the flat maps are singular on {len(self.singular_intervals)} interval(s), t in "
                       f"{where} s{more} ({what}: the reference is slow or at rest); the controller evaluates its "
                       f"feedback at the floor there, and the feedforward is checked both as it computes it and as "
                       f"the flat maps give it, only as it computes it where the reference comes to rest, and not "
                       f"at all at rest")
        return out


def _limit_units(model, loop):
    """The unit of each actuator limit (:meth:`flatdesign.symbolic.plant.PlantModel.actuator_units`)."""
    return model.actuator_units(loop.actuators)


def _actuators(loop, reference, t, params, chart, guard, floor, sign, limits, resting=None):
    """Feedforward actuator commands at ``t``: ``(act, singular, monitored, controllers, resting)``.

    Below the floor, per actuator the larger of the flat maps' need and the controller's command at zero
    tracking error (``rho`` at the guarded quantity ``sign(q) max(|q|, floor)``, as
    :mod:`flatdesign.control.controller` guards it, the plant inputs from the actual prolongation states);
    only the controller's where the reference comes to rest (``resting``, per sample; ``None``: found from
    ``t`` as a grid, :func:`_resting_runs`). ``controllers`` marks the values that are the controller's.
    """
    t = np.asarray(t, dtype=float)
    jet = reference.vector(t, loop.order)
    ff = loop.feedforward(jet, params, chart)
    act = ff["act"]
    controllers = np.zeros(act.shape, dtype=bool)
    singular = ~np.all(np.isfinite(act), axis=1)
    if guard is None or floor is None:
        return act, singular, _monitored(loop, ff, act, params), controllers, np.zeros(t.shape, dtype=bool)
    x, zeta = ff["x"], ff["zeta"]
    if guard.quantity in loop.plant_states:
        where, k = x, loop.plant_states.index(guard.quantity)
    else:
        where, k = zeta, loop.prolongation_states.index(guard.quantity)
    q = where[:, k]
    with np.errstate(invalid="ignore"):
        low = ~(np.abs(q) >= floor)
    if resting is None:
        resting = _resting_runs(q, low, singular)
    singular = singular | low
    fix = low & np.all(np.isfinite(act), axis=1)
    if np.any(fix):
        n = int(np.count_nonzero(fix))
        xg, zg = x[fix].copy(), zeta[fix].copy()
        guarded = xg if where is x else zg
        qk = guarded[:, k]
        guarded[:, k] = np.where(qk > 0, np.maximum(qk, floor), np.where(qk < 0, np.minimum(qk, -floor), sign * floor))
        m, r = loop.flat_dimension, loop.order
        P = np.tile(np.asarray(params, dtype=float)[:, None], (1, n))
        with np.errstate(all="ignore"):
            w = loop.feedback.map(n)(xg.T, zg.T, jet[fix, m * r:].T, P)
            commanded = np.array(loop.guarded_actuator_commands.map(n)(x[fix].T, zeta[fix].T, zg.T, w, P)
                                 ).T.reshape(n, -1)
            exact = act[fix]
            # where the reference comes to rest only the controller's; elsewhere whichever needs more
            take = np.asarray(resting, dtype=bool)[fix][:, None] | ~(limits.fraction(exact) >= limits.fraction(commanded))
        act = act.copy()
        act[fix] = np.where(take, commanded, exact)
        controllers[fix] = take
    return act, singular, _monitored(loop, ff, act, params), controllers, np.asarray(resting, dtype=bool)


def _nearest(grid, times):
    """Index of the grid point (sorted) nearest each of ``times``."""
    if grid.size < 2:
        return np.zeros(np.shape(times), dtype=int)
    j = np.clip(np.searchsorted(grid, times), 1, grid.size - 1)
    return np.where(np.abs(times - grid[j - 1]) <= np.abs(grid[j] - times), j - 1, j)


def _resting_runs(q, low, not_finite):
    """Per sample of a time-ordered grid: in a run of samples below the floor where the reference comes to rest.

    A run comes to rest where the flat maps or the guarded quantity ``q`` are not finite in it, ``q`` falls to
    :data:`REST_FRACTION` of its largest in the run, or changes sign (the reference passes through rest
    between two samples); a slow path keeps its pace and does not.
    """
    out = np.zeros(q.shape, dtype=bool)
    edges = np.diff(np.r_[0, low.astype(np.int8), 0])
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        run = q[a:b]
        if np.any(not_finite[a:b]) or not np.all(np.isfinite(run)):
            out[a:b] = True
            continue
        size = np.abs(run)
        out[a:b] = size.min() <= REST_FRACTION * size.max() or run.min() < 0.0 < run.max()
    return out


def _monitored(loop, ff, act, params):
    """The monitored quantities along the feedforward (``(n, 0)`` for a plant without monitored limits)."""
    return loop.monitored_values(ff["x"], ff["zeta"], act, params)


def reference_feasibility(reference, model, params, t, direction: int = 1,
                          guard_floor: float | None = None, sample_time: float | None = None) -> FeasibilityReport:
    """The feedforward of ``reference`` on plant ``model`` (parameter vector ``params``) at the times ``t``.

    Parameters
    ----------
    reference : flatdesign.simulation.references.Reference
    model : flatdesign.symbolic.plant.PlantModel
    params : array_like
        ``FlatPlant.parameters`` (``Design.plant.vector``), limits included.
    t : array_like
        Times (s): the controller's samples, or any grid.
    direction : {1, -1}
        The driving direction: selects the chart of the flat maps.
    guard_floor : float, optional
        Floor of the guarded quantity (default: the plant's).
    sample_time : float, optional
        The controller's sample time (s). Given, the check covers all of ``[t[0], t[-1]]``
        (:func:`between_times`, and the zoom around the peaks) and a motion shorter than
        :data:`MIN_MOVE_SAMPLES` samples is infeasible; otherwise only the times ``t`` are checked.

    Returns
    -------
    FeasibilityReport
    """
    loop = inner_loop(model)
    t = np.asarray(t, dtype=float).reshape(-1)
    params = loop.parameter_vector(params)
    limits = loop.ranges(params)
    chart = loop.chart_for_direction(direction)
    guard = loop.plant.guard
    name = floor = None
    unit = ""
    if guard is not None:
        unit, name = guard.unit, guard.quantity.name
        floor = float(guard_floor if guard_floor is not None else guard.floor)
    move = None
    if sample_time is not None and t.size:
        spacing = float(np.max(np.diff(t))) if t.size > 1 else float(sample_time)
        t = np.union1d(t, between_times(reference, float(t[0]), float(t[-1]), spacing))
        move = _move_time(reference, float(t[-1]))

    act, singular, monitored, controllers, resting = _actuators(loop, reference, t, params, chart, guard, floor,
                                                                float(direction), limits)

    def evaluate(times):
        # a zoom point belongs to the run (resting or not) of its nearest grid point
        near = resting[_nearest(t, times)]
        return _actuators(loop, reference, times, params, chart, guard, floor, float(direction), limits, near)[:4]

    zoom = _zoom(t, limits.fraction(act), limits, evaluate) if sample_time is not None else ()
    points = (t, monitored)
    if zoom:
        points = (np.r_[t, zoom[0]], np.vstack([monitored, zoom[3]]))
    return FeasibilityReport(t, act, limits, loop.actuator_names, _limit_units(model, loop), singular, name, floor,
                             unit, zoom[:3] + zoom[4:], move, None if sample_time is None else float(sample_time),
                             points, loop.monitored_ranges(params), loop.monitored_names, model.monitored_units(),
                             controllers)


def _zoom(t, ratios, limits, evaluate):
    """``(t, actuators, singular, monitored, controllers)`` around each actuator's grid maxima (the final check).

    Each grid maximum within :data:`PEAK_SLACK` of the actuator's largest (at most :data:`MAX_PEAKS`) is
    bracketed by its neighbours and the bracket narrowed :data:`REFINE_LEVELS` times on
    :data:`REFINE_POINTS` points; every point evaluated is returned (the peaks are among them), ``()`` if none.
    """
    if t.size < 2:
        return ()
    centres = []
    for i in range(ratios.shape[1]):
        r = np.where(np.isfinite(ratios[:, i]), ratios[:, i], -np.inf)
        top = float(np.max(r))
        if not np.isfinite(top) or top <= 0.0:
            continue
        left, right = np.r_[-np.inf, r[:-1]], np.r_[r[1:], -np.inf]
        peaks = np.flatnonzero((r >= left) & (r >= right) & (r >= top * (1.0 - PEAK_SLACK)))
        peaks = peaks[np.argsort(-r[peaks], kind="stable")][:MAX_PEAKS]
        centres += [(i, int(k)) for k in peaks]
    if not centres:
        return ()
    lo = np.array([t[max(k - 1, 0)] for _, k in centres])
    hi = np.array([t[min(k + 1, t.size - 1)] for _, k in centres])
    which = np.array([i for i, _ in centres])
    frac = np.linspace(0.0, 1.0, REFINE_POINTS)
    out = []
    for _ in range(REFINE_LEVELS):
        pts = (lo[:, None] + (hi - lo)[:, None] * frac[None, :]).reshape(-1)
        act, singular, monitored, controllers = evaluate(pts)
        out.append((pts, act, singular, monitored, controllers))
        r = limits.fraction(act).reshape(len(centres), REFINE_POINTS, -1)[np.arange(len(centres)), :, which]
        best = np.argmax(np.where(np.isfinite(r), r, -np.inf), axis=1)
        step = (hi - lo) / (REFINE_POINTS - 1)
        centre = lo + best * step
        lo, hi = np.maximum(centre - step, lo), np.minimum(centre + step, hi)
    return tuple(np.concatenate(parts) for parts in zip(*out))


# --------------------------------------------------------------------------- the reference's time scales

def _pieces_spans(pieces, lo, hi):
    """``[(a, b, spacing)]``: a :class:`~flatdesign.simulation.references.piecewise.Piecewise`'s pieces within ``[lo, hi]``.

    The spacing is the piece's length over its degree and :data:`POINTS_PER_SCALE`; outside the
    breaks a held piecewise is constant. Periodic: one period from ``lo`` (the feedforward repeats).
    """
    b = pieces.breaks
    spacing = np.diff(b) / (POINTS_PER_SCALE * max(pieces.degree, 1))
    if pieces.outside != "periodic":
        return [(max(b[i], lo), min(b[i + 1], hi), spacing[i]) for i in range(b.size - 1)
                if b[i + 1] > lo and b[i] < hi]
    P = b[-1] - b[0]
    hi = min(hi, lo + P)
    out = []
    for turn in range(int(math.floor((lo - b[0]) / P)), int(math.floor((hi - b[0]) / P)) + 1):
        shift = turn * P
        out += [(max(b[i] + shift, lo), min(b[i + 1] + shift, hi), spacing[i]) for i in range(b.size - 1)
                if b[i + 1] + shift > lo and b[i] + shift < hi]
    return out


def _waypoint_spans(ref, lo, hi):
    """The timing's pieces and the path's pieces mapped to time (the timing's ``s' <= 1``: no shorter in time)."""
    timing, path = ref.__dict__["_timing"], ref._pieces()
    spans = _pieces_spans(timing, lo, hi)
    tb = timing.breaks
    tg = np.unique(np.concatenate([np.linspace(a, b, 257) for a, b in zip(tb[:-1], tb[1:])]))
    s = timing.jet(tg, 0)[:, 0, 0]
    pad = float(np.max(np.diff(tg)))
    edges = np.interp(path.breaks, s, tg)
    spacing = np.diff(path.breaks) / (POINTS_PER_SCALE * max(path.degree, 1))
    for i in range(path.breaks.size - 1):
        a, b = max(edges[i] - pad, lo), min(edges[i + 1] + pad, hi)
        if b > a:
            spans.append((a, b, spacing[i]))
    return spans


def _composite_spans(ref, lo, hi):
    """A composite path's arcs (spacing ``R / v`` over :data:`POINTS_PER_SCALE`) and its joints."""
    rows = ref.__dict__["_rows"]
    starts = rows[:, 0]
    ends = np.r_[starts[1:], ref.total_duration if ref.periodic else np.inf]
    P = ref.total_duration
    turns = range(int(math.floor(lo / P)), int(math.floor(min(hi, lo + P) / P)) + 1) if ref.periodic else (0,)
    hi = min(hi, lo + P) if ref.periodic else hi
    spans, joints = [], []
    for turn in turns:
        shift = turn * P if ref.periodic else 0.0
        for a, b, kappa in zip(starts + shift, ends + shift, rows[:, 7]):
            if lo <= a <= hi:
                joints.append(a)
            if kappa != 0.0 and b > lo and a < hi:
                spans.append((max(a, lo), min(b, hi), 1.0 / (abs(kappa) * ref.speed * POINTS_PER_SCALE)))
    joints = np.array(joints)
    left = joints - JOINT_RTOL * np.maximum(1.0, np.abs(joints))
    return spans, np.r_[joints, left[left >= lo]]


def _spans(reference, lo, hi):
    """``([(a, b, spacing)], points)``: where the grid must be at most ``spacing``, and times it must hold."""
    if isinstance(reference, (refs.Circle, refs.Lemniscate)):
        if isinstance(reference, refs.Circle):
            tau, period = reference.radius / reference.speed, 2.0 * math.pi * reference.radius / reference.speed
        else:
            tau, period = reference.period / (4.0 * math.pi), reference.period
        return [(lo, min(hi, lo + period), tau / POINTS_PER_SCALE)], np.zeros(0)
    if isinstance(reference, refs.Composite):
        return _composite_spans(reference, lo, hi)
    if isinstance(reference, refs.Waypoints) and reference.__dict__["_timing"] is not None:
        spans = _waypoint_spans(reference, lo, hi)
    elif isinstance(reference, refs.PiecewiseReference):
        spans = _pieces_spans(reference._pieces(), lo, hi)
    else:  # a line's jet is constant; a reference of unknown type: the sample times (and the zoom) only
        return [], np.zeros(0)
    return spans, np.array([x for a, b, _ in spans for x in (a, b)])


def between_times(reference, lo: float, hi: float, spacing: float) -> np.ndarray:
    """Times in ``[lo, hi]`` that a grid of ``spacing`` (s) needs added to resolve ``reference``'s time scale.

    Where the reference's own time scale over :data:`POINTS_PER_SCALE` is finer than ``spacing``: an
    even grid that fine; and the breaks of a piecewise reference (and left limits at its joints).

    Examples
    --------
    >>> from flatdesign.simulation.references import RestToRest
    >>> between_times(RestToRest(start=[0, 0], goal=[1, 0], move_time=0.01, start_time=5.0), 0.0, 10.0, 0.01).size
    73
    """
    spans, points = _spans(reference, lo, hi)
    out = [np.asarray(points, dtype=float)]
    for a, b, step in spans:
        if step < spacing and b > a:
            out.append(np.linspace(a, b, int(math.ceil((b - a) / step)) + 1))
    t = np.concatenate(out) if out else np.zeros(0)
    return np.unique(t[(t >= lo) & (t <= hi)])


def _move_time(reference, end):
    """The time the reference's motion spans (a move, a path to rest, a period) if it starts by ``end``.

    ``None``: the motion has no end (a line, a composite path that is not periodic) or the type is unknown.
    """
    if isinstance(reference, refs.Circle):
        return 2.0 * math.pi * reference.radius / reference.speed
    if isinstance(reference, refs.Lemniscate):
        return reference.period
    if isinstance(reference, refs.RestToRest):
        start, span = reference.start_time, reference.move_time
    elif isinstance(reference, refs.Spline):
        start, span = reference.times[0], reference.times[-1] - reference.times[0]
    elif isinstance(reference, refs.Waypoints) or (isinstance(reference, refs.Composite) and reference.periodic):
        start, span = 0.0, reference.total_duration
    else:  # a line, a composite path that goes on straight after its segments, a type this module does not know
        return None
    return float(span) if start <= end else None


def _sample_times(design, duration=None):
    Ts = design.controller.sample_time
    duration = design.duration if duration is None else float(duration)
    n = int(round(duration / Ts)) + 1
    stride = max(1, -(-n // MAX_SAMPLES))
    return np.arange(0, n, stride) * Ts


def feasibility_data(design, duration: float | None = None) -> FeasibilityReport:
    """:func:`reference_feasibility` of a design's reference over its run (over ``duration`` if given).

    On the sample times, finer where the reference is faster, and zoomed at the peaks (the module's
    guarantee); a motion shorter than :data:`MIN_MOVE_SAMPLES` samples is infeasible. The guard floor
    is the design's (``controller.guard_floor``) or the plant's.
    """
    return reference_feasibility(design.reference, design.model, design.plant.vector,
                                 _sample_times(design, duration), design.direction, design.controller.guard_floor,
                                 design.controller.sample_time)


def require_feasible(design, allow: bool = False, duration: float | None = None) -> FeasibilityReport:
    """The design's :class:`FeasibilityReport`; an infeasible reference raises unless ``allow``.

    The one check ``simulate``, ``sweep`` and ``export-c`` share: call it
    with the command's ``--allow-infeasible`` flag and add
    ``report.notes()`` to the command's notes (with ``allow`` an infeasible
    reference is a note there instead of an error).

    Raises
    ------
    flatdesign.errors.ParameterError
        If the feedforward needs more than an actuator limit somewhere and
        ``allow`` is false; the message names the actuator, the time and the
        factor by which it exceeds the limit.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> require_feasible(load_design("default")).feasible
    True
    """
    report = feasibility_data(design, duration)
    if not report.feasible and not allow:
        raise ParameterError(report.message())
    return report
