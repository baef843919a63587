"""The spline types: :class:`Spline` (points at times) and :class:`Waypoints` (points at a speed).

Both are :class:`~flatdesign.simulation.references.piecewise.Piecewise` polynomials of odd degree
(:func:`~flatdesign.simulation.references.piecewise.interpolating_spline`); a waypoint path from
rest to rest is its spline retimed by a ramp (:class:`~flatdesign.simulation.references.evaluation.Retimed`).
Each jet is one expression (:meth:`~flatdesign.simulation.references.base.Reference.jet_source`).

Examples
--------
>>> loop = Waypoints(points=[[0, 0], [1, 0], [1, 1]], speed=0.25, periodic=True)
>>> round(loop.total_duration, 9), (np.round(loop.jet([loop.total_duration], 0)[0, 0], 12) + 0.0).tolist()
(13.656854249, [0.0, 0.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatdesign.errors import ParameterError, ParameterTypeError, describe
from flatdesign.simulation.references.base import (
    PERIOD_RANGE,
    SPEED_RANGE,
    PlanningPath,
    flag_key,
    period_key,
    points_key,
    replace,
    speed_key,
)
from flatdesign.simulation.references.evaluation import Retimed
from flatdesign.simulation.references.piecewise import (
    PiecewisePath,
    PiecewiseReference,
    compose_jets,
    interpolating_spline,
    ramp_timing,
)
from flatdesign.validation import check_real, check_vector

__all__ = ["Spline", "Waypoints", "SPLINE_DEGREES", "DEFAULT_DEGREE", "degree_for"]

#: Spline degrees offered: odd, so that the knots sit at the data (or are averaged from them) symmetrically.
SPLINE_DEGREES = (3, 5, 7, 9)
#: Degree of a spline or waypoint path whose design does not need more (``C^4``: enough for ``r <= 3``).
DEFAULT_DEGREE = 5


def _degree(name, value):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value not in SPLINE_DEGREES:
        raise ParameterError(f"{name}: expected an odd spline degree in {SPLINE_DEGREES}, got {describe(value)}")
    return int(value)


def degree_for(order):
    """The least odd degree >= max(DEFAULT_DEGREE, order + 1): ``C^(degree - 1)`` covers ``order``.

    A plant of relative degree ``r`` needs ``order = r + 1``: 5 up to ``r = 3``, 7 for ``r = 4``.

    >>> degree_for(3), degree_for(5)
    (5, 7)
    """
    k = max(DEFAULT_DEGREE, order + 1)
    return k + 1 - k % 2


def _times_key(name, value, count) -> np.ndarray:
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__"):
        raise ParameterTypeError(f"{name}: expected a list of {count} times in s, got {describe(value)}")
    items = list(value)
    if len(items) != count:
        raise ParameterError(f"{name}: expected {count} times in s (one per point), got {len(items)}")
    out = np.array([check_real(f"{name}[{i}]", v, "s", within=(0.0, PERIOD_RANGE[0][1]),
                               reason="a time between 0 and about 4 months") for i, v in enumerate(items)])
    steps = np.diff(out)
    for i in np.flatnonzero(~(steps > 1e-9 * max(1.0, out[-1]))):
        raise ParameterError(f"{name}[{i + 1}]: expected times increasing strictly, got {out[i + 1]:g} after "
                             f"{out[i]:g}")
    return out


@dataclass(frozen=True)
class Spline(PiecewiseReference):
    """A spline of odd ``degree`` through ``points`` at ``times``: ``C^(degree - 1)``.

    Not periodic: it starts and ends at rest (derivatives ``1 .. degree - 1``
    zero at the first and last time) and holds the first point before and
    the last point after, so it stays ``C^(degree - 1)`` there too; give the
    first and last intervals time to accelerate. Periodic: the last point
    must equal the first; the spline repeats with period
    ``times[-1] - times[0]`` with every derivative continuous. ``degree``
    unset: the least odd degree (at least 5) that the design's plant needs
    (``degree - 1 >= r + 1``); a set degree below that is an error.
    This is the table ``flatdesign plan`` writes.

    Examples
    --------
    >>> ref = Spline(points=[[0, 0], [1, 1], [2, 0]], times=[0, 10, 20])
    >>> ref.smoothness, (np.round(ref.evaluate([10.0])[0, :2], 12) + 0.0).tolist()
    (4, [1.0, 1.0])
    """

    points: tuple = ()
    times: tuple = ()
    periodic: bool = False
    degree: int | None = None

    def __post_init__(self):
        pts = points_key("reference.points", self.points)
        times = _times_key("reference.times", self.times, len(pts))
        periodic = flag_key("reference.periodic", self.periodic)
        degree = _degree("reference.degree", self.degree)
        if periodic and not np.array_equal(pts[0], pts[-1]):
            raise ParameterError(f"reference.points: a periodic spline must end where it starts (last point = "
                                 f"first point {pts[0].tolist()}), got {pts[-1].tolist()}")
        if periodic and len(pts) < 3:
            raise ParameterError("reference.points: a periodic spline needs at least 3 points (two distinct ones "
                                 "and the closing one), got 2")
        object.__setattr__(self, "points", tuple(tuple(p) for p in pts.tolist()))
        object.__setattr__(self, "times", tuple(times.tolist()))
        object.__setattr__(self, "periodic", periodic)
        object.__setattr__(self, "degree", degree)
        k = DEFAULT_DEGREE if degree is None else degree
        object.__setattr__(self, "_piecewise",
                           interpolating_spline(times, pts, k, "periodic" if periodic else "rest", "spline"))

    @property
    def smoothness(self):
        return self._pieces().degree - 1

    def with_continuity(self, order):
        return _with_degree(self, order)

    def planning_path(self, span=None):
        if self.periodic:
            return PlanningPath(self, self.times[0], self.times[-1], True)
        # the same points with natural ends, at their chord lengths rather than their times: regular even where
        # the spline rests (plan's own output is at rest at its ends; the rest is the new timing's job)
        pts = np.asarray(self.points, float)
        chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
        natural = interpolating_spline(chord, pts, self._pieces().degree, "natural", "path")
        return PlanningPath(PiecewisePath(natural), 0.0, float(chord[-1]), False)


def _with_degree(ref, order):
    need = degree_for(order)
    if ref.degree is None:
        return replace(ref, degree=need)
    if ref.degree - 1 < order:
        raise ParameterError(f"reference.degree: a spline of degree {ref.degree} has {ref.degree - 1} continuous "
                             f"derivatives; this plant needs {order} (its relative degree plus one): use "
                             f"degree >= {need}")
    return ref


@dataclass(frozen=True)
class Waypoints(PiecewiseReference):
    """A smooth path through ``points`` at ``speed`` (m/s; one, or one per segment) or in ``total_time`` (s).

    The path is a natural spline of odd ``degree`` through the points (see
    :class:`Spline` for ``degree``), each segment timed by its chord length
    over its speed. Not periodic: the robot starts at rest at the first
    point and ramps up over the first half of the first segment, and ramps
    down over the second half of the last one (a time scaling that is
    ``C^(degree - 1)``, with derivatives zero at both ends), then holds the
    last point; this adds half the first and half the last segment's time.
    Periodic: the path returns from the last point to the first and loops.
    The speed is nominal: along curved stretches the spline's speed departs
    from it by a few per cent (check with :mod:`flatdesign.simulation.feasibility`).

    Examples
    --------
    >>> ref = Waypoints(points=[[0, 0], [1, 0]], speed=0.5)
    >>> T = ref.total_duration
    >>> T, round(float(ref.jet([T / 2], 1)[0, 1, 0]), 12)
    (4.0, 0.5)
    """

    points: tuple = ()
    speed: object = None
    total_time: float | None = None
    periodic: bool = False
    degree: int | None = None

    def __post_init__(self):
        periodic = flag_key("reference.periodic", self.periodic)
        pts = points_key("reference.points", self.points)
        if periodic:
            if np.array_equal(pts[0], pts[-1]):
                pts = pts[:-1]  # the closing point may be given or not
            if len(pts) < 2:
                raise ParameterError("reference.points: a periodic waypoint loop needs at least 2 distinct points, "
                                     "got 1")
            pts = np.vstack([pts, pts[:1]])
        chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        if (self.speed is None) == (self.total_time is None):
            raise ParameterError("reference.speed: waypoints need either a speed (m/s, one number or one per "
                                 "segment) or a total_time (s), " + ("got both" if self.speed is not None
                                                                     else "got neither"))
        if self.speed is not None:
            if hasattr(self.speed, "__len__") and not isinstance(self.speed, (str, bytes, dict)):
                speeds = check_vector("reference.speed", self.speed, len(chords), "m/s", positive=True,
                                      within=SPEED_RANGE[0], reason=SPEED_RANGE[1])
                speed_value = tuple(speeds)
            else:
                speeds = (speed_key("reference.speed", self.speed),) * len(chords)
                speed_value = speeds[0]
            seg = chords / np.asarray(speeds)
        else:
            total = period_key("reference.total_time", self.total_time)
            seg = chords / np.sum(chords)
            seg = seg * total / (np.sum(seg) + (0.0 if periodic else 0.5 * (seg[0] + seg[-1])))
            speed_value = None
            object.__setattr__(self, "total_time", total)
        degree = _degree("reference.degree", self.degree)
        object.__setattr__(self, "points", tuple(tuple(p) for p in (pts[:-1] if periodic else pts).tolist()))
        object.__setattr__(self, "speed", speed_value)
        object.__setattr__(self, "periodic", periodic)
        object.__setattr__(self, "degree", degree)
        k = DEFAULT_DEGREE if degree is None else degree
        knots = np.r_[0.0, np.cumsum(seg)]
        if periodic:
            object.__setattr__(self, "_piecewise", interpolating_spline(knots, pts, k, "periodic", "waypoints"))
            object.__setattr__(self, "_timing", None)
            object.__setattr__(self, "total_duration", float(knots[-1]))
            return
        path = interpolating_spline(knots, pts, k, "natural", "waypoints_path")
        timing = ramp_timing(knots[-1], seg[0], seg[-1], k - 2, "waypoints_timing")
        object.__setattr__(self, "_piecewise", path)
        object.__setattr__(self, "_timing", timing)
        #: Time from the start to the arrival at rest at the last point (s); the period if periodic.
        object.__setattr__(self, "total_duration", float(timing.breaks[-1]))

    @property
    def smoothness(self):
        return self._pieces().degree - 1

    def with_continuity(self, order):
        return _with_degree(self, order)

    def jet_source(self, order):
        timing = self.__dict__["_timing"]
        if timing is None:
            return self._pieces().source(order)
        return Retimed("waypoints_jet", timing.source(order), self._pieces().source(order), order, self.dimension,
                       compose_jets)

    def planning_path(self, span=None):
        pieces = self._pieces()
        return PlanningPath(PiecewisePath(pieces), float(pieces.breaks[0]), float(pieces.breaks[-1]), self.periodic)
