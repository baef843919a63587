"""Reference trajectories of the flat output ``y_d(t)`` and their derivatives.

Every reference evaluates, on a time grid, the jet the controller step needs
per sample: ``y_d, y_d', ..., y_d^(r)`` for a plant of relative degree ``r``
(:meth:`Reference.jet`, shape ``(N, r + 1, dim)``; :meth:`Reference.vector`
flattens it derivative by derivative, the controller's ``ref`` layout, e.g.
``(p_dx, p_dy, p_dx', p_dy', p_dx'', p_dy'')`` for a planar robot of relative degree 2). The
derivatives are exact (closed form), never finite differences, because the
feedforward ``y_d^(r)`` enters the linear error dynamics directly.

Types of design files (``[reference] type = ...``, :data:`REFERENCE_TYPES`):

``circle``, ``lemniscate``, ``line``
    Closed-form curves at constant speed (analytic: every derivative continuous).
``waypoints``
    A smooth path through points at a speed (one, or one per segment) or in a
    total time: a natural spline through the points, timed by the chord lengths,
    starting and ending at rest (or a periodic loop).
``spline``
    Points at given times, interpolated by a spline of odd ``degree`` (``C^(degree-1)``);
    periodic, or at rest at both ends. What ``flatdesign plan`` writes.
``composite``
    Lines and arcs in sequence at constant speed (``C^1``: the acceleration steps at
    the joints, see :class:`Composite`).
``rest_to_rest``
    A polynomial from ``start`` to ``goal`` with zero derivatives up to the plant's
    need at both ends (:class:`RestToRest`).

Each type has :meth:`Reference.casadi_jet`, the CasADi expression of the same
jet (the source of the C export's reference generator), and
:attr:`Reference.smoothness`, the number of continuous derivatives; a design
asks for ``r + 1`` of them (:meth:`Reference.with_continuity`).

Examples
--------
>>> import numpy as np
>>> ref = Circle(radius=1.5, speed=0.15)
>>> (np.round(ref.evaluate([0.0])[0], 6) + 0.0).tolist()
[1.5, 0.0, 0.0, 0.15, -0.015, 0.0]
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flatdesign.errors import DesignFileError, ParameterError, ParameterTypeError, describe
from flatdesign.limits import MAX_REFERENCE_DERIVATIVE
from flatdesign.simulation.piecewise import Piecewise, compose_jets, interpolating_spline, masks, ramp_timing, smoothstep
from flatdesign.validation import check_int, check_real, check_vector

__all__ = ["Reference", "Circle", "Lemniscate", "Line", "Waypoints", "Spline", "Composite", "RestToRest",
           "FunctionReference", "PlanningPath", "REFERENCE_TYPES", "reference_from_table", "reference_keys"]

#: Plausible ranges of reference quantities, with their reasons (design validation).
SPEED_RANGE = ((1e-6, 100.0), "a wheeled robot between 1 um/s and 100 m/s")
LENGTH_RANGE = ((1e-3, 1e5), "a path between 1 mm and 100 km across")
PERIOD_RANGE = ((1e-2, 1e7), "a period between 10 ms and about 4 months")
COORDINATE_RANGE = ((-1e7, 1e7), "coordinates within 10^4 km")



def _times(t):
    arr = np.atleast_1d(np.asarray(t, dtype=float))
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ParameterError(f"t: expected a finite 1-D array of times in s, got shape {arr.shape}")
    return arr


def _point(name, value):
    try:
        arr = np.asarray(value, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise ParameterTypeError(f"{name}: expected two numbers [x, y] in m, got {describe(value)}") from None
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: expected finite coordinates, got {value!r}")
    for i in range(2):
        check_real(f"{name}[{i}]", float(arr[i]), "m", within=COORDINATE_RANGE[0], reason=COORDINATE_RANGE[1])
    return (float(arr[0]), float(arr[1]))


def _length(name, value):
    return check_real(name, value, "m", positive=True, within=LENGTH_RANGE[0], reason=LENGTH_RANGE[1])


def _speed(name, value):
    return check_real(name, value, "m/s", positive=True, within=SPEED_RANGE[0], reason=SPEED_RANGE[1])


def _angle(name, value):
    return check_real(name, value, "rad", within=(-1e3, 1e3), reason="an angle beyond 1000 rad is a unit slip")


def _angle_notes(name, value) -> list:
    """A note when an angle exceeds ``2 pi`` in magnitude: likely typed in degrees."""
    if abs(value) > 2.0 * math.pi:
        return [f"{name}: {value:g} rad is more than 2 pi; did you mean degrees ({math.radians(value):.6g} rad)?"]
    return []


def _span(value):
    return check_real("span", value, "s", positive=True, within=PERIOD_RANGE[0], reason=PERIOD_RANGE[1])


class Reference:
    """Base class: subclasses implement :meth:`jet` (and set :attr:`dimension` if not planar)."""

    #: Number of flat-output components the reference describes.
    dimension = 2
    #: Number of continuous derivatives on ``t >= 0`` (``math.inf``: analytic; ``None``: unknown).
    smoothness = math.inf

    def with_continuity(self, order: int) -> Reference:
        """This reference with ``order`` continuous derivatives (``r + 1`` for a plant of relative degree ``r``).

        Types whose smoothness is a key (a spline's ``degree``, a rest-to-rest
        move's ``continuity``) fill an unset key from ``order`` and raise
        :class:`~flatdesign.errors.ParameterError` naming it when a set one
        is too low. The others return themselves; where they are less smooth
        (a composite path's joints) :meth:`notes` says what that means.
        """
        return self

    def notes(self, order: int | None = None) -> list:
        """Unit-sanity and continuity notes (not errors); ``order``: the derivatives the plant needs."""
        return []

    def planning_path(self, span: float | None = None) -> PlanningPath:
        """The path's geometry for :mod:`flatdesign.simulation.planning`: a regular parameterization.

        ``span`` (s of this reference's own time) sets where an endless path
        (a line) ends. Raises :class:`~flatdesign.errors.ParameterError` when
        the path has no end and no ``span`` is given.
        """
        if span is None:
            raise ParameterError(f"span: a {type(self).__name__} reference has no end; give the span of its own "
                                 f"time to plan (s)")
        return PlanningPath(self, 0.0, _span(span), False)

    def jet(self, t, order: int = 2) -> np.ndarray:  # pragma: no cover - abstract
        """``y_d^(k)(t_i)`` for ``k = 0..order``: array ``(N, order + 1, dimension)``."""
        raise NotImplementedError

    def vector(self, t, order: int = 2) -> np.ndarray:
        """The controller's ``ref`` input per sample: :meth:`jet` flattened derivative-major, ``(N, (order+1) dim)``."""
        out = self.jet(t, order)
        return out.reshape(out.shape[0], -1)

    def evaluate(self, t) -> np.ndarray:
        """``(p, p', p'')`` per sample, ``(N, 3 dimension)``: :meth:`vector` of order 2."""
        return self.vector(t, 2)

    def casadi_jet(self, t, order: int = 2):
        """The jet at a CasADi scalar ``t`` (SX), flattened like :meth:`vector`: ``((order+1) dim, 1)``.

        The one definition the C export's reference generator is generated
        from; it must agree with :meth:`jet` to rounding. A reference that
        cannot be written as a CasADi expression raises
        :class:`~flatdesign.errors.ParameterError` (it then cannot be exported).
        """
        raise ParameterError(f"reference: {type(self).__name__} has no CasADi form; it cannot be exported to C")


def _order(order):
    return check_int("order", order, minimum=0, maximum=MAX_REFERENCE_DERIVATIVE)


def _sin_shift(arg, k):
    """``sin(arg + k pi / 2)``, the k-th derivative of ``sin`` at ``arg``, with the shift taken exactly."""
    return (np.sin(arg), np.cos(arg), -np.sin(arg), -np.cos(arg))[k % 4]


def _harmonic_casadi(t, order, terms):
    """:func:`_harmonic_jet` at a CasADi scalar ``t``, flattened derivative-major."""
    import casadi as ca
    out = []
    for k in range(order + 1):
        for c, a, w, phase, q in terms:
            arg = w * t + phase
            shift = (ca.sin(arg), ca.cos(arg), -ca.sin(arg), -ca.cos(arg))[(k + q) % 4]
            out.append(a * w**k * shift + (c if k == 0 else 0.0))
    return ca.vertcat(*out)


def _harmonic_jet(t, order, terms):
    """Jet of components ``c + a sin(w t + phase + q pi/2)`` given as ``(c, a, w, phase, q)`` per component."""
    t = _times(t)
    out = np.empty((t.size, order + 1, len(terms)))
    for i, (c, a, w, phase, q) in enumerate(terms):
        arg = w * t + phase
        for k in range(order + 1):
            out[:, k, i] = a * w**k * _sin_shift(arg, k + q) + (c if k == 0 else 0.0)
    return out


@dataclass(frozen=True)
class Circle(Reference):
    """Circle of ``radius`` around ``center`` at constant ``speed`` (m/s).

    ``direction`` is ``"ccw"`` or ``"cw"``; ``phase`` (rad) is the polar
    angle of the starting point, so ``phase = 0`` starts at ``center + (R, 0)``.
    """

    radius: float = 1.5
    center: tuple = (0.0, 0.0)
    speed: float = 0.15
    direction: str = "ccw"
    phase: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "radius", _length("reference.radius", self.radius))
        object.__setattr__(self, "speed", _speed("reference.speed", self.speed))
        object.__setattr__(self, "phase", _angle("reference.phase", self.phase))
        object.__setattr__(self, "center", _point("reference.center", self.center))
        if self.direction not in ("ccw", "cw"):
            raise ParameterError(f"reference.direction: expected 'ccw' or 'cw', got {self.direction!r}")

    def jet(self, t, order=2):
        return _harmonic_jet(t, _order(order), self._terms())

    def _terms(self):
        s = 1.0 if self.direction == "ccw" else -1.0
        w = s * self.speed / self.radius
        R = self.radius
        # x = c_x + R cos(phi) = c_x + R sin(phi + pi/2), y = c_y + R sin(phi), phi = phase + w t
        return ((self.center[0], R, w, self.phase, 1), (self.center[1], R, w, self.phase, 0))

    def casadi_jet(self, t, order=2):
        return _harmonic_casadi(t, _order(order), self._terms())

    def notes(self, order=None):
        return _angle_notes("reference.phase", self.phase)

    def planning_path(self, span=None):
        return PlanningPath(self, 0.0, 2.0 * math.pi * self.radius / self.speed, True)


@dataclass(frozen=True)
class Lemniscate(Reference):
    """Figure eight (lemniscate of Gerono): ``c + a (sin phi, sin phi cos phi)``.

    ``phi = phase + 2 pi t / period``. The speed never vanishes (``cos phi``
    and ``cos 2 phi`` have no common zero), so the flat maps stay regular.
    """

    size: float = 1.0
    period: float = 60.0
    center: tuple = (0.0, 0.0)
    phase: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "size", _length("reference.size", self.size))
        object.__setattr__(self, "period", check_real("reference.period", self.period, "s", positive=True,
                                                      within=PERIOD_RANGE[0], reason=PERIOD_RANGE[1]))
        object.__setattr__(self, "phase", _angle("reference.phase", self.phase))
        object.__setattr__(self, "center", _point("reference.center", self.center))

    def jet(self, t, order=2):
        return _harmonic_jet(t, _order(order), self._terms())

    def _terms(self):
        w = 2.0 * math.pi / self.period
        a = self.size
        # x = c_x + a sin(phi), y = c_y + a sin(phi) cos(phi) = c_y + (a/2) sin(2 phi)
        return ((self.center[0], a, w, self.phase, 0), (self.center[1], 0.5 * a, 2.0 * w, 2.0 * self.phase, 0))

    def casadi_jet(self, t, order=2):
        return _harmonic_casadi(t, _order(order), self._terms())

    def notes(self, order=None):
        return _angle_notes("reference.phase", self.phase)

    def planning_path(self, span=None):
        return PlanningPath(self, 0.0, self.period, True)


@dataclass(frozen=True)
class Line(Reference):
    """Straight line from ``start`` along ``heading`` (rad) at constant ``speed``."""

    start: tuple = (0.0, 0.0)
    heading: float = 0.0
    speed: float = 0.15

    def __post_init__(self):
        object.__setattr__(self, "start", _point("reference.start", self.start))
        object.__setattr__(self, "heading", _angle("reference.heading", self.heading))
        object.__setattr__(self, "speed", _speed("reference.speed", self.speed))

    def jet(self, t, order=2):
        order = _order(order)
        t = _times(t)
        vx, vy = self.speed * math.cos(self.heading), self.speed * math.sin(self.heading)
        out = np.zeros((t.size, order + 1, 2))
        out[:, 0, 0], out[:, 0, 1] = self.start[0] + vx * t, self.start[1] + vy * t
        if order >= 1:
            out[:, 1, 0], out[:, 1, 1] = vx, vy
        return out

    def casadi_jet(self, t, order=2):
        import casadi as ca
        order = _order(order)
        vx, vy = self.speed * math.cos(self.heading), self.speed * math.sin(self.heading)
        rows = [self.start[0] + vx * t, self.start[1] + vy * t] + ([vx, vy] if order >= 1 else [])
        return ca.vertcat(*rows, *([0.0] * (2 * (order + 1) - len(rows))))

    def notes(self, order=None):
        return _angle_notes("reference.heading", self.heading)


@dataclass(frozen=True)
class FunctionReference(Reference):
    """Any callable ``t -> (y, y', ..., y^(k))`` (Python API only; not in TOML).

    The callable is called once per time with a float and returns at least
    ``order + 1`` vectors of ``dimension`` numbers: the value and its
    derivatives (the highest order a plant needs is its relative degree).
    It has no CasADi form, so a design with it simulates but does not export to C.

    Parameters
    ----------
    func : callable
        ``t -> (y, y', ..., y^(k))``: ``t`` in s, each entry ``dimension``
        numbers in the flat output's units (m, m/s, m/s^2, ... for a position).
    dimension : int
        Number of flat-output components, >= 1.

    Raises
    ------
    flatdesign.errors.ParameterTypeError
        ``func`` is not callable.
    flatdesign.errors.ParameterError
        ``dimension`` is not a positive integer; when evaluated, a callable
        that returns too few derivatives, vectors of the wrong size, or NaN.

    Examples
    --------
    >>> ref = FunctionReference(lambda t: ((t, 0.0), (1.0, 0.0), (0.0, 0.0)))
    >>> ref.evaluate([2.0]).tolist()
    [[2.0, 0.0, 1.0, 0.0, 0.0, 0.0]]
    """

    func: Callable = field(compare=False)
    dimension: int = 2

    def __post_init__(self):
        if not callable(self.func):
            raise ParameterTypeError(f"reference: expected a callable t -> (y, y', ...), got {describe(self.func)}")
        check_int("reference.dimension", self.dimension)

    def jet(self, t, order=2):
        order = _order(order)
        t = _times(t)
        out = np.empty((t.size, order + 1, self.dimension))
        for i, ti in enumerate(t):
            try:
                parts = [np.asarray(x, dtype=float).reshape(self.dimension) for x in self.func(float(ti))]
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"reference: the callable must return (y, y', ...) as vectors of "
                                     f"{self.dimension} numbers, failed at t={ti}: {exc}") from None
            if len(parts) < order + 1:
                raise ParameterError(f"reference: expected at least {order + 1} vectors (derivatives up to "
                                     f"order {order}), got {len(parts)}")
            out[i] = parts[:order + 1]
        if not np.all(np.isfinite(out)):
            raise ParameterError("reference: the callable returned NaN or inf")
        return out


# --------------------------------------------------------------------------- piecewise references

#: Most points a spline or waypoint list may have (the CasADi jet grows linearly with them).
MAX_POINTS = 2000
#: Most segments of a composite path.
MAX_SEGMENTS = 1000
#: Spline degrees offered: odd, so that the knots sit at the data (or are averaged from them) symmetrically.
SPLINE_DEGREES = (3, 5, 7, 9)
#: Degree of a spline or waypoint path whose design does not need more (``C^4``: enough for ``r <= 3``).
DEFAULT_DEGREE = 5
#: Zero end derivatives of a rest-to-rest move used outside a design (enough for ``r <= 3``).
DEFAULT_CONTINUITY = 4
#: Most zero end derivatives of a rest-to-rest move (its polynomial has degree ``2 continuity + 1``).
MAX_CONTINUITY = 8
#: Two consecutive points closer than this fraction of the path's extent are the same point.
SAME_POINT_RTOL = 1e-12
#: A periodic composite path must close to this fraction of its length (position) and this angle (rad).
CLOSURE_RTOL = 1e-5


@dataclass(frozen=True)
class PlanningPath:
    """A path's geometry for planning: ``reference`` on its own times ``[start, end]`` (periodic: one period).

    The parameterization is regular (nonzero speed) wherever the path's
    geometry allows, so a new timing ``s(t)`` may go through it at any pace.
    """

    reference: Reference
    start: float
    end: float
    periodic: bool


def _points(name, value, minimum=2) -> np.ndarray:
    """A list of at least ``minimum`` points of one dimension, finite, no two consecutive ones equal."""
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__"):
        raise ParameterTypeError(f"{name}: expected a list of points [x, y] in m, got {describe(value)}")
    items = list(value)
    if len(items) < minimum:
        raise ParameterError(f"{name}: expected at least {minimum} points, got {len(items)}")
    if len(items) > MAX_POINTS:
        raise ParameterError(f"{name}: expected at most {MAX_POINTS} points, got {len(items)}")
    first = items[0]
    if isinstance(first, (str, bytes, dict)) or not hasattr(first, "__len__") or not 1 <= len(first) <= 6:
        raise ParameterTypeError(f"{name}[0]: expected a point of 1 to 6 coordinates in m, got {describe(first)}")
    dim = len(first)
    out = np.empty((len(items), dim))
    for i, item in enumerate(items):
        if isinstance(item, (str, bytes, dict)) or not hasattr(item, "__len__") or len(item) != dim:
            raise ParameterTypeError(f"{name}[{i}]: expected a point of {dim} coordinates (like {name}[0]) in m, "
                                     f"got {describe(item)}")
        for j, x in enumerate(item):
            out[i, j] = check_real(f"{name}[{i}][{j}]", x, "m", within=COORDINATE_RANGE[0], reason=COORDINATE_RANGE[1])
    scale = max(1.0, float(np.max(np.abs(out))))
    gaps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    for i in np.flatnonzero(gaps <= SAME_POINT_RTOL * scale):
        raise ParameterError(f"{name}[{i + 1}]: repeats {name}[{i}] ({out[i].tolist()}); consecutive points "
                             f"must differ")
    return out


def _flag(name, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterTypeError(f"{name}: expected true or false, got {describe(value)}")
    return bool(value)


def _degree(name, value):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value not in SPLINE_DEGREES:
        raise ParameterError(f"{name}: expected an odd spline degree in {SPLINE_DEGREES}, got {describe(value)}")
    return int(value)


def _degree_for(order):
    """The least odd degree >= max(DEFAULT_DEGREE, order + 1): ``C^(degree - 1)`` covers ``order``."""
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


def _stack_casadi(parts):
    import casadi as ca
    return ca.vertcat(*parts)


class PiecewiseReference(Reference):
    """Shared evaluation of the piecewise types: :meth:`_build` returns a :class:`Piecewise`."""

    def _pieces(self) -> Piecewise:
        return self.__dict__["_piecewise"]

    @property
    def dimension(self):
        return self._pieces().dim

    def jet(self, t, order=2):
        order = _order(order)
        return self._pieces().jet(_times(t), order)

    def casadi_jet(self, t, order=2):
        return _stack_casadi(self._pieces().casadi(t, _order(order)))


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
        pts = _points("reference.points", self.points)
        times = _times_key("reference.times", self.times, len(pts))
        periodic = _flag("reference.periodic", self.periodic)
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
                           interpolating_spline(times, pts, k, "periodic" if periodic else "rest"))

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
        natural = interpolating_spline(chord, pts, self._pieces().degree, "natural")
        return PlanningPath(_Path(natural), 0.0, float(chord[-1]), False)


def _with_degree(ref, order):
    need = _degree_for(order)
    if ref.degree is None:
        return _replace(ref, degree=need)
    if ref.degree - 1 < order:
        raise ParameterError(f"reference.degree: a spline of degree {ref.degree} has {ref.degree - 1} continuous "
                             f"derivatives; this plant needs {order} (its relative degree plus one): use "
                             f"degree >= {need}")
    return ref


def _replace(ref, **changes):
    import dataclasses
    return dataclasses.replace(ref, **changes)


class _Path(PiecewiseReference):
    """A :class:`Piecewise` as a reference (the geometric paths that planning retimes)."""

    def __init__(self, pieces):
        self.__dict__["_piecewise"] = pieces

    @property
    def smoothness(self):
        return self._pieces().degree - 1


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
        periodic = _flag("reference.periodic", self.periodic)
        pts = _points("reference.points", self.points)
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
                speeds = (_speed("reference.speed", self.speed),) * len(chords)
                speed_value = speeds[0]
            seg = chords / np.asarray(speeds)
        else:
            total = check_real("reference.total_time", self.total_time, "s", positive=True,
                               within=PERIOD_RANGE[0], reason=PERIOD_RANGE[1])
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
            object.__setattr__(self, "_piecewise", interpolating_spline(knots, pts, k, "periodic"))
            object.__setattr__(self, "_timing", None)
            object.__setattr__(self, "total_duration", float(knots[-1]))
            return
        path = interpolating_spline(knots, pts, k, "natural")
        timing = ramp_timing(knots[-1], seg[0], seg[-1], k - 2)
        object.__setattr__(self, "_piecewise", path)
        object.__setattr__(self, "_timing", timing)
        #: Time from the start to the arrival at rest at the last point (s); the period if periodic.
        object.__setattr__(self, "total_duration", float(timing.breaks[-1]))

    @property
    def smoothness(self):
        return self._pieces().degree - 1

    def with_continuity(self, order):
        return _with_degree(self, order)

    def jet(self, t, order=2):
        order = _order(order)
        t = _times(t)
        timing = self.__dict__["_timing"]
        if timing is None:
            return self._pieces().jet(t, order)
        s = timing.jet(t, order)  # (N, order + 1, 1)
        g = self._pieces().jet(s[:, 0, 0], order)
        y = compose_jets([g[:, m, :] for m in range(order + 1)], [s[:, j, :] for j in range(order + 1)])
        return np.stack(y, axis=1)

    def casadi_jet(self, t, order=2):
        order = _order(order)
        timing = self.__dict__["_timing"]
        if timing is None:
            return _stack_casadi(self._pieces().casadi(t, order))
        s = timing.casadi(t, order)
        g = self._pieces().casadi(s[0][0], order)
        return _stack_casadi(compose_jets(g, [x[0] for x in s]))

    def planning_path(self, span=None):
        pieces = self._pieces()
        return PlanningPath(_Path(pieces), float(pieces.breaks[0]), float(pieces.breaks[-1]), self.periodic)


@dataclass(frozen=True)
class RestToRest(PiecewiseReference):
    """From ``start`` to ``goal`` in ``move_time`` s, starting at ``start_time``: a polynomial at rest at both ends.

    ``y(t) = start + (goal - start) sigma((t - start_time) / move_time)`` with
    ``sigma`` of degree ``2 continuity + 1``, ``sigma(0) = 0``, ``sigma(1) = 1``
    and derivatives ``1 .. continuity`` zero at both ends; the reference
    holds ``start`` before and ``goal`` after, so it is ``C^continuity``.
    ``continuity`` unset: what the design's plant needs (``r + 1``); set
    below that: an error. The path is the straight segment; the peak speed
    is ``sigma'(1/2) |goal - start| / move_time`` (1.875 times the mean speed
    for ``continuity = 2``, 2.46 for 4).

    Examples
    --------
    >>> ref = RestToRest(start=[0, 0], goal=[2, 0], move_time=10.0, continuity=2)
    >>> (np.round(ref.jet([0.0, 5.0, 10.0], 1)[:, :, 0], 12) + 0.0).tolist()
    [[0.0, 0.0], [1.0, 0.375], [2.0, 0.0]]
    """

    start: tuple = (0.0, 0.0)
    goal: tuple = (1.0, 0.0)
    move_time: float = 10.0
    start_time: float = 0.0
    continuity: int | None = None

    def __post_init__(self):
        start = _points("reference.start", [self.start], minimum=1)[0]
        goal = _points("reference.goal", [self.goal], minimum=1)[0]
        if goal.shape != start.shape:
            raise ParameterError(f"reference.goal: expected {start.size} coordinates like reference.start, "
                                 f"got {goal.size}")
        if np.linalg.norm(goal - start) <= SAME_POINT_RTOL * max(1.0, float(np.max(np.abs([start, goal])))):
            raise ParameterError(f"reference.goal: equals reference.start ({start.tolist()}); a rest-to-rest move "
                                 f"needs two different points")
        pts = np.array([start, goal])
        move = check_real("reference.move_time", self.move_time, "s", positive=True, within=PERIOD_RANGE[0],
                          reason=PERIOD_RANGE[1])
        t0 = check_real("reference.start_time", self.start_time, "s", nonnegative=True, within=(0.0, 1e7),
                        reason="a start within about 4 months")
        q = self.continuity
        if q is not None and (isinstance(q, bool) or not isinstance(q, (int, np.integer))
                              or not 1 <= q <= MAX_CONTINUITY):
            raise ParameterError(f"reference.continuity: expected an integer in [1, {MAX_CONTINUITY}] (zero "
                                 f"derivatives at both ends), got {describe(q)}")
        object.__setattr__(self, "start", tuple(pts[0].tolist()))
        object.__setattr__(self, "goal", tuple(pts[1].tolist()))
        object.__setattr__(self, "move_time", move)
        object.__setattr__(self, "start_time", t0)
        object.__setattr__(self, "continuity", None if q is None else int(q))
        sigma = smoothstep(DEFAULT_CONTINUITY if q is None else int(q)).coef
        delta = pts[1] - pts[0]
        coefs = np.array([sigma[p] * move ** (-p) * delta for p in range(sigma.size)])
        coefs[0] += pts[0]
        object.__setattr__(self, "_piecewise", Piecewise([t0, t0 + move], coefs[None], "hold"))

    @property
    def smoothness(self):
        return (self._pieces().degree - 1) // 2

    def with_continuity(self, order):
        if self.continuity is None:
            return _replace(self, continuity=max(1, min(order, MAX_CONTINUITY)))
        if self.continuity < order:
            raise ParameterError(f"reference.continuity: {self.continuity} zero end derivatives leave the reference "
                                 f"C^{self.continuity}; this plant needs {order} (its relative degree plus one)")
        return self

    def planning_path(self, span=None):
        # the straight segment at unit speed: s is the distance travelled
        delta = np.subtract(self.goal, self.start)
        length = float(np.linalg.norm(delta))
        line = Piecewise([0.0, length], np.array([[self.start, delta / length]]), "extend")
        return PlanningPath(_Path(line), 0.0, length, False)


_SEGMENT_KEYS = {"line": ("length",), "arc": ("radius", "angle")}


def _segments(value) -> tuple:
    """``[{type = "line", length}, {type = "arc", radius, angle}, ...]`` -> ``(("line", L), ("arc", R, A), ...)``."""
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__"):
        raise ParameterTypeError(f"reference.segments: expected a list of tables (type = \"line\" or \"arc\"), "
                                 f"got {describe(value)}")
    items = list(value)
    if not items:
        raise ParameterError("reference.segments: expected at least one segment, got none")
    if len(items) > MAX_SEGMENTS:
        raise ParameterError(f"reference.segments: expected at most {MAX_SEGMENTS} segments, got {len(items)}")
    out = []
    for i, item in enumerate(items):
        where = f"reference.segments[{i}]"
        if isinstance(item, tuple) and item and item[0] in _SEGMENT_KEYS:
            item = dict(zip(("type",) + _SEGMENT_KEYS[item[0]], item))
        if not isinstance(item, dict):
            raise ParameterTypeError(f"{where}: expected a table with type = \"line\" or \"arc\", got {describe(item)}")
        kind = item.get("type")
        if kind not in _SEGMENT_KEYS:
            raise ParameterError(f"{where}.type: expected 'line' or 'arc', got {describe(kind)}")
        for key in item:
            if key != "type" and key not in _SEGMENT_KEYS[kind]:
                raise DesignFileError(f"{where}.{key}: unknown key for a {kind} (allowed: "
                                      f"{', '.join(('type',) + _SEGMENT_KEYS[kind])})")
        for key in _SEGMENT_KEYS[kind]:
            if key not in item:
                raise DesignFileError(f"{where}.{key}: missing key (a {kind} needs {', '.join(_SEGMENT_KEYS[kind])})")
        if kind == "line":
            out.append(("line", _length(f"{where}.length", item["length"])))
        else:
            angle = _angle(f"{where}.angle", item["angle"])
            if angle == 0.0:
                raise ParameterError(f"{where}.angle: expected a nonzero turn in rad (positive: left), got 0")
            out.append(("arc", _length(f"{where}.radius", item["radius"]), angle))
    return tuple(out)


@dataclass(frozen=True)
class Composite(Reference):
    """Lines and arcs in sequence, from ``start`` along ``heading`` (rad) at constant ``speed`` (m/s).

    ``segments``: ``{type = "line", length = L}`` or ``{type = "arc", radius
    = R, angle = A}`` (``A`` in rad, positive turns left). The path is
    tangent-continuous, so the reference is ``C^1``: position and velocity
    are continuous at the joints, the acceleration steps there (from 0 on a
    line to ``speed^2 / R`` on an arc). Hence the feedforward at a joint:
    for a plant of relative degree 2 (a kinematic robot) the actuator
    commands step (finite: motor speeds, steering angle jump); for relative
    degree 3 (a robot driven by torques) the jerk ``y_d'''`` would be an impulse that
    the jet leaves out (it reports the one-sided values), so each joint
    starts a transient of the tracking error. After the last segment the
    path goes on straight; ``periodic = true`` loops instead (the path must
    then end where it starts, with the start heading, to
    :data:`CLOSURE_RTOL`). At a joint, :meth:`jet` and :meth:`casadi_jet`
    give the segment that starts there.

    Examples
    --------
    >>> ref = Composite(speed=0.5, segments=({"type": "line", "length": 1.0},
    ...                                     {"type": "arc", "radius": 1.0, "angle": math.pi / 2}))
    >>> ref.total_duration, (np.round(ref.jet([2.0 + math.pi], 0)[0, 0], 12) + 0.0).tolist()
    (5.141592653589793, [2.0, 1.0])
    """

    start: tuple = (0.0, 0.0)
    heading: float = 0.0
    speed: float = 0.15
    segments: tuple = ()
    periodic: bool = False

    def __post_init__(self):
        object.__setattr__(self, "start", _point("reference.start", self.start))
        object.__setattr__(self, "heading", _angle("reference.heading", self.heading))
        object.__setattr__(self, "speed", _speed("reference.speed", self.speed))
        object.__setattr__(self, "periodic", _flag("reference.periodic", self.periodic))
        segments = _segments(self.segments)
        object.__setattr__(self, "segments", segments)
        v = self.speed
        rows, t, p, h = [], 0.0, np.array(self.start), self.heading
        length = 0.0
        for seg in segments:
            T, N = np.array([math.cos(h), math.sin(h)]), np.array([-math.sin(h), math.cos(h)])
            if seg[0] == "line":
                L, kappa = seg[1], 0.0
                end = p + L * T
                h_end = h
            else:
                R, A = seg[1], seg[2]
                L, kappa = R * abs(A), math.copysign(1.0 / R, A)
                end = p + (math.sin(A) / kappa) * T + ((1.0 - math.cos(A)) / kappa) * N
                h_end = h + A
            rows.append((t, p[0], p[1], T[0], T[1], N[0], N[1], kappa))
            t, p, h, length = t + L / v, end, h_end, length + L
        if self.periodic:
            gap = float(np.linalg.norm(p - np.array(self.start)))
            turn = abs(math.remainder(h - self.heading, 2.0 * math.pi))
            if gap > CLOSURE_RTOL * length or turn > CLOSURE_RTOL:
                raise ParameterError(f"reference.segments: a periodic composite path must end where it starts, with "
                                     f"the start heading (to {CLOSURE_RTOL:g} of its length and {CLOSURE_RTOL:g} rad),"
                                     f" got an end {gap:.3g} m from the start and {turn:.3g} rad off its heading "
                                     f"(write angles to full precision, e.g. pi/2 = 1.5707963267948966)")
        else:  # the path goes on straight after the last segment
            rows.append((t, p[0], p[1], math.cos(h), math.sin(h), -math.sin(h), math.cos(h), 0.0))
        object.__setattr__(self, "_rows", np.array(rows))
        #: Time to run through every segment once (s): the period if periodic.
        object.__setattr__(self, "total_duration", t)

    smoothness = 1

    def _wrap(self, t, floor):
        if not self.periodic:
            return t
        P = self.total_duration
        return t - P * floor(t / P)

    def jet(self, t, order=2):
        order = _order(order)
        rows = self.__dict__["_rows"]
        tt = self._wrap(_times(t), np.floor)
        r = rows[np.clip(np.searchsorted(rows[:, 0], tt, side="right") - 1, 0, len(rows) - 1)]
        parts = self._jet_parts(tt - r[:, 0], [r[:, j] for j in range(1, 8)], order, np.sin, np.cos, np.where)
        return np.stack([np.stack(p, axis=-1) for p in parts], axis=1)

    def casadi_jet(self, t, order=2):
        import casadi as ca
        order = _order(order)
        rows = self.__dict__["_rows"]
        tt = self._wrap(t, ca.floor)
        r = [sum(m * rows[i, j] for i, m in enumerate(masks(tt, rows[:, 0]))) for j in range(8)]
        parts = self._jet_parts(tt - r[0], r[1:], order, ca.sin, ca.cos, ca.if_else)
        return ca.vertcat(*[x for p in parts for x in p])

    def _jet_parts(self, tau, r, order, sin, cos, where):
        """``[(x^(k), y^(k)) for k = 0..order]`` on the selected segment (line: ``kappa = 0``)."""
        px, py, Tx, Ty, Nx, Ny, kappa = r
        v = self.speed
        arc = kappa != 0
        k_safe = where(arc, kappa, 1.0)  # lines never divide by their zero curvature
        phi = kappa * v * tau
        along = where(arc, sin(phi) / k_safe, v * tau)
        side = where(arc, (1.0 - cos(phi)) / k_safe, 0.0 * tau)
        out = [(px + along * Tx + side * Nx, py + along * Ty + side * Ny)]
        shifts = (cos(phi), -sin(phi), -cos(phi), sin(phi))  # d^j/dphi^j cos(phi); sin's are shifted by one
        for k in range(1, order + 1):
            gain = v * (kappa * v) ** (k - 1) if k > 1 else v
            # p^(k) = v (kappa v)^(k-1) (cos^(k-1)(phi) T + sin^(k-1)(phi) N), sin^(j) = cos^(j-1)
            c, s = shifts[(k - 1) % 4], shifts[(k - 2) % 4]
            out.append((gain * (c * Tx + s * Nx), gain * (c * Ty + s * Ny)))
        return out

    def notes(self, order=None):
        out = _angle_notes("reference.heading", self.heading)
        for i, seg in enumerate(self.segments):
            if seg[0] == "arc":
                out += _angle_notes(f"reference.segments[{i}].angle", seg[2])
        joints = sum(1 for a, b in zip(self.segments, self.segments[1:] + (self.segments[:1] if self.periodic
                                                                             else (("line", 0.0),)))
                     if _curvature(a) != _curvature(b))
        if order is not None and joints:
            if order == 3:
                out.append(f"reference: the composite path's acceleration steps at its {joints} line/arc joints "
                           f"(C^1); the feedforward actuator commands step there")
            if order >= 4:
                out.append(f"reference: the composite path's acceleration steps at its {joints} line/arc joints "
                           f"(C^1); this plant's feedforward would need a jerk impulse there, so each joint starts "
                           f"a tracking transient (use a spline or waypoints for a smooth path)")
        return out

    def planning_path(self, span=None):
        return PlanningPath(self, 0.0, self.total_duration, self.periodic)


def _curvature(seg):
    return 0.0 if seg[0] == "line" else math.copysign(1.0 / seg[1], seg[2])


#: Reference types of design files: ``[reference] type = "..."`` -> class; its keys are the class's fields.
REFERENCE_TYPES = {"circle": Circle, "lemniscate": Lemniscate, "line": Line, "waypoints": Waypoints,
                   "spline": Spline, "composite": Composite, "rest_to_rest": RestToRest}


def reference_keys(kind: str) -> tuple:
    """The keys of ``[reference]`` for ``type = kind`` (its dataclass fields)."""
    import dataclasses
    return tuple(f.name for f in dataclasses.fields(REFERENCE_TYPES[kind]))


def reference_from_table(table: dict, where: str = "reference") -> Reference:
    """Build a reference from a design file's ``[reference]`` table (``type`` plus the type's keys).

    Parameters
    ----------
    table : dict
        ``type`` (one of :data:`REFERENCE_TYPES`, default ``"circle"``) and
        that type's keys (:func:`reference_keys`), in SI units; a missing key
        takes the type's default.
    where : str
        Key path that prefixes error messages.

    Returns
    -------
    Reference
        An instance of the type's class (:class:`Circle`, :class:`Line`, ...).

    Raises
    ------
    flatdesign.errors.DesignFileError
        Not a table, an unknown type or an unknown key (the allowed keys are listed).
    flatdesign.errors.ParameterError
        A value the type's class refuses, named by its key.

    Examples
    --------
    >>> reference_from_table({"type": "line", "speed": 0.2}).speed
    0.2
    """
    if not isinstance(table, dict):
        raise DesignFileError(f"{where}: expected a table, got {describe(table)}")
    kind = table.get("type", "circle")
    if kind not in REFERENCE_TYPES:
        raise DesignFileError(f"{where}.type: expected one of {tuple(REFERENCE_TYPES)}, got {describe(kind)}")
    allowed = set(reference_keys(kind))
    for key in table:
        if key != "type" and key not in allowed:
            raise DesignFileError(f"{where}.{key}: unknown key for type {kind!r} "
                                  f"(allowed: {', '.join(sorted(allowed | {'type'}))})")
    return REFERENCE_TYPES[kind](**{k: v for k, v in table.items() if k != "type"})
