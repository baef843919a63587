"""Feasibility of a reference from the flat maps: what the actuators must deliver to follow it, before a run.

Along a reference ``y_d(t)`` the flat maps give every plant quantity from
``y_d, y_d', ..., y_d^(r)`` alone
(:meth:`flatdesign.control.inner_loop.InnerLoop.feedforward`): in
particular the actuator commands that make the plant follow the reference
exactly (wheel speeds, wheel torques, speed and steering angle). A reference
whose feedforward needs more than an actuator's limit cannot be tracked by
any controller; one that needs most of it leaves little for the feedback.

The check runs on the controller's sample times (what the controller sees):

* per sample, the feedforward actuator commands and their ratio to the
  limits; the peak ratio, its time and actuator;
* the singular samples: where the quantity the linearizing feedback divides
  by (the plant's :class:`~flatdesign.symbolic.plant.SingularityGuard`,
  e.g. the speed) is below the guard floor, or the flat maps are not
  finite (the reference is at rest, or passes through zero speed). There
  the flat maps are singular, the controller evaluates its feedback at the
  floor, and the feedforward is not checked against the limits (near zero
  speed it is a ratio of rounding errors).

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

from flatdesign.errors import ParameterError
from flatdesign.jsonio import json_ready

__all__ = ["FeasibilityReport", "reference_feasibility", "feasibility_data", "require_feasible", "LIMIT_RTOL",
           "MAX_SAMPLES"]

#: A feedforward within this relative excess of its limit is within it (rounding of the flat maps).
LIMIT_RTOL = 1e-9
#: Most samples checked; a longer run is checked on an even subsample of its sample times.
MAX_SAMPLES = 200_000
#: Singular intervals listed in notes and summaries.
MAX_LISTED = 5


@dataclass(frozen=True, eq=False)
class FeasibilityReport:
    """The feedforward along a reference against the actuator limits.

    Attributes
    ----------
    t : (N,) s, the sample times checked
    actuators : (N, n_act) feedforward actuator commands (NaN where the flat maps are not finite)
    limits : (n_act,) the limits, ``|act_i| <= limits_i``
    names, units : the actuators' names and the limits' units
    singular : (N,) bool, samples where the flat maps are singular (not checked against the limits)
    guard : name of the guarded quantity (``None``: the plant has no guard)
    guard_floor : its floor
    guard_unit : its unit
    """

    t: np.ndarray
    actuators: np.ndarray
    limits: np.ndarray
    names: tuple
    units: tuple
    singular: np.ndarray
    guard: str | None
    guard_floor: float | None
    guard_unit: str = ""

    @cached_property
    def ratios(self) -> np.ndarray:
        """``(N, n_act)``: ``|act_i| / limit_i``, NaN at singular samples."""
        out = np.abs(self.actuators) / self.limits[None, :]
        out[self.singular] = np.nan
        return out

    @cached_property
    def _peak(self):
        r = self.ratios
        if not np.any(np.isfinite(r)):
            return math.nan, -1, -1
        flat = int(np.nanargmax(r))
        k, i = divmod(flat, r.shape[1])
        return float(r[k, i]), k, i

    @property
    def peak_ratio(self) -> float:
        """Largest ``|act_i| / limit_i`` over the regular samples (NaN if none is regular)."""
        return self._peak[0]

    @property
    def peak_time(self) -> float:
        k = self._peak[1]
        return float(self.t[k]) if k >= 0 else math.nan

    @property
    def peak_actuator(self) -> str | None:
        i = self._peak[2]
        return self.names[i] if i >= 0 else None

    @property
    def peak_value(self) -> float:
        k, i = self._peak[1:]
        return float(self.actuators[k, i]) if k >= 0 else math.nan

    @property
    def feasible(self) -> bool:
        """No regular sample needs more than a limit (to :data:`LIMIT_RTOL`)."""
        return not self.peak_ratio > 1.0 + LIMIT_RTOL

    @cached_property
    def singular_intervals(self) -> list:
        """``[(t_first, t_last), ...]``: the runs of consecutive singular samples."""
        s = np.r_[False, self.singular, False].astype(int)
        starts, ends = np.flatnonzero(np.diff(s) == 1), np.flatnonzero(np.diff(s) == -1) - 1
        return [(float(self.t[a]), float(self.t[b])) for a, b in zip(starts, ends)]

    def per_actuator(self) -> list:
        """Per actuator: ``{"actuator", "peak", "limit", "unit", "fraction", "time_s"}`` over the regular samples."""
        out = []
        for i, name in enumerate(self.names):
            r = self.ratios[:, i]
            if np.any(np.isfinite(r)):
                k = int(np.nanargmax(r))
                peak, frac, when = float(abs(self.actuators[k, i])), float(r[k]), float(self.t[k])
            else:
                peak = frac = when = None
            out.append({"actuator": name, "peak": peak, "limit": float(self.limits[i]), "unit": self.units[i],
                        "fraction": frac, "time_s": when})
        return out

    def summary(self) -> dict:
        """JSON-ready numbers: feasibility, the peak (fraction of its limit, time, actuator), singular intervals."""
        finite = json_ready  # a non-finite number is written as null
        return {"feasible": bool(self.feasible), "peak_fraction": finite(self.peak_ratio),
                "peak_time_s": finite(self.peak_time), "peak_actuator": self.peak_actuator,
                "peak_value": finite(self.peak_value),
                "actuators": self.per_actuator(), "samples": int(self.t.size),
                "guard": self.guard, "guard_floor": self.guard_floor, "guard_unit": self.guard_unit,
                "singular_samples": int(np.count_nonzero(self.singular)),
                "singular_intervals": [list(iv) for iv in self.singular_intervals[:MAX_LISTED]],
                "singular_interval_count": len(self.singular_intervals)}

    def _need(self) -> str:
        i = self._peak[2]
        unit = f" {self.units[i]}" if self.units[i] else ""
        return (f"the feedforward needs |{self.peak_actuator}| = {abs(self.peak_value):.4g}{unit} at "
                f"t = {self.peak_time:.4g} s, {self.peak_ratio:.3g} times its limit {self.limits[i]:.4g}{unit}")

    def message(self) -> str:
        """The one-line error for an infeasible reference."""
        return (f"reference: infeasible for the actuators: {self._need()}; slow the reference down "
                f"('flatdesign plan' finds the fastest timing within the limits) or pass --allow-infeasible")

    def text(self) -> str:
        """One line for the text output of the commands."""
        if self.peak_actuator is None:
            return "feasibility: every sample is singular (the reference is at rest); nothing to check"
        i = self._peak[2]
        unit = f" {self.units[i]}" if self.units[i] else ""
        state = "within the limits" if self.feasible else "INFEASIBLE"
        return (f"feasibility: {state}: peak feedforward |{self.peak_actuator}| = {abs(self.peak_value):.4g}{unit} "
                f"at t = {self.peak_time:.4g} s, {self.peak_ratio:.3g} of its limit; "
                f"{len(self.singular_intervals)} singular interval(s)")

    def notes(self) -> list:
        """Notes: an allowed infeasibility, the singular intervals."""
        out = []
        if not self.feasible:
            out.append(f"reference: {self._need()}: the actuators will saturate (--allow-infeasible)")
        if self.singular_intervals:
            where = ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in self.singular_intervals[:MAX_LISTED])
            extra = len(self.singular_intervals) - MAX_LISTED
            more = f" and {extra} more" if extra > 0 else ""
            what = (f"|{self.guard}| is below the guard floor {self.guard_floor:g} {self.guard_unit}".rstrip()
                    if self.guard is not None
                    else "the flat maps are not finite")
            out.append(f"reference: the flat maps are singular on {len(self.singular_intervals)} interval(s), t in "
                       f"{where} s{more} ({what}: the reference is at or near rest); the feedforward is not "
                       f"checked there and the controller evaluates its feedback at the floor")
        return out


def _limit_units(model, loop):
    """The unit of each actuator limit: that of the parameter the limit is (empty if it is an expression)."""
    by_symbol = {p.symbol: p.unit for p in model.parameters}
    limits = loop.plant.actuator_limits
    return tuple(by_symbol.get(limits[a], "") for a in loop.actuators)


def reference_feasibility(reference, model, params, t, direction: int = 1,
                          guard_floor: float | None = None) -> FeasibilityReport:
    """The feedforward of ``reference`` on plant ``model`` (parameter vector ``params``) at the times ``t``.

    Parameters
    ----------
    reference : flatdesign.simulation.references.Reference
    model : flatdesign.symbolic.plant.PlantModel
    params : array_like
        ``FlatPlant.parameters`` (``Design.plant.vector``), limits included.
    t : array_like
        Sample times (s).
    direction : {1, -1}
        The driving direction: selects the chart of the flat maps.
    guard_floor : float, optional
        Floor of the guarded quantity (default: the plant's).

    Returns
    -------
    FeasibilityReport
    """
    from flatdesign.control.inner_loop import inner_loop
    loop = inner_loop(model)
    t = np.asarray(t, dtype=float).reshape(-1)
    params = loop.parameter_vector(params)
    limits = loop.limits(params)
    ff = loop.feedforward(reference.vector(t, loop.order), params, loop.chart_for_direction(direction))
    act = ff["act"]
    singular = ~np.all(np.isfinite(act), axis=1)
    guard = loop.plant.guard
    name = floor = None
    unit = ""
    if guard is not None:
        unit = guard.unit
        floor = float(guard_floor if guard_floor is not None else guard.floor)
        name = guard.quantity.name
        if guard.quantity in loop.plant_states:
            q = ff["x"][:, loop.plant_states.index(guard.quantity)]
        else:
            q = ff["zeta"][:, loop.prolongation_states.index(guard.quantity)]
        with np.errstate(invalid="ignore"):
            singular |= ~(np.abs(q) >= floor)
    return FeasibilityReport(t, act, limits, loop.actuator_names, _limit_units(model, loop), singular, name, floor,
                             unit)


def _sample_times(design, duration=None):
    Ts = design.controller.sample_time
    duration = design.duration if duration is None else float(duration)
    n = int(round(duration / Ts)) + 1
    stride = max(1, -(-n // MAX_SAMPLES))
    return np.arange(0, n, stride) * Ts


def feasibility_data(design, duration: float | None = None) -> FeasibilityReport:
    """:func:`reference_feasibility` of a design's reference on its sample times (over ``duration`` if given).

    The guard floor is the design's (``controller.guard_floor``) or the plant's.
    """
    return reference_feasibility(design.reference, design.model, design.plant.vector,
                                 _sample_times(design, duration), design.direction, design.controller.guard_floor)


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
