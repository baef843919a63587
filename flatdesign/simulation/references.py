"""Reference trajectories of the flat output ``y_d(t)`` and their derivatives.

Every reference evaluates, on a time grid, the jet the controller step needs
per sample: ``y_d, y_d', ..., y_d^(r)`` for a plant of relative degree ``r``
(:meth:`Reference.jet`, shape ``(N, r + 1, dim)``; :meth:`Reference.vector`
flattens it derivative by derivative, the controller's ``ref`` layout, e.g.
``(p_dx, p_dy, p_dx', p_dy', p_dx'', p_dy'')`` for the DDWMR). The
derivatives are exact (closed form), never finite differences, because the
feedforward ``y_d^(r)`` enters the linear error dynamics directly.

Examples
--------
>>> import numpy as np
>>> ref = Circle(radius=1.5, speed=0.15)
>>> (np.round(ref.evaluate([0.0])[0], 6) + 0.0).tolist()
[1.5, 0.0, 0.0, 0.15, -0.015, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flatdesign.errors import DesignFileError, ParameterError, ParameterTypeError, describe
from flatdesign.validation import check_real

__all__ = ["Reference", "Circle", "Lemniscate", "Line", "FunctionReference", "REFERENCE_TYPES", "reference_from_table"]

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


#: Highest derivative order a reference evaluates (relative degree + margin for feedforward derivatives).
MAX_ORDER = 8


class Reference:
    """Base class: subclasses implement :meth:`jet` (and set :attr:`dimension` if not planar)."""

    #: Number of flat-output components the reference describes.
    dimension = 2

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
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 0 <= order <= MAX_ORDER:
        raise ParameterError(f"order: expected an integer derivative order in [0, {MAX_ORDER}], got {describe(order)}")
    return int(order)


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


@dataclass(frozen=True)
class FunctionReference(Reference):
    """Any callable ``t -> (y, y', ..., y^(k))`` (Python API only; not in TOML).

    The callable is called once per time with a float and returns at least
    ``order + 1`` vectors of ``dimension`` numbers: the value and its
    derivatives (the highest order a plant needs is its relative degree).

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
        if isinstance(self.dimension, bool) or not isinstance(self.dimension, int) or self.dimension < 1:
            raise ParameterError(f"reference.dimension: expected a positive integer, got {describe(self.dimension)}")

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


#: Reference types of design files: ``[reference] type = "..."`` -> class; its keys are the class's fields.
REFERENCE_TYPES = {"circle": Circle, "lemniscate": Lemniscate, "line": Line}


def reference_keys(kind: str) -> tuple:
    """The keys of ``[reference]`` for ``type = kind`` (its dataclass fields)."""
    import dataclasses
    return tuple(f.name for f in dataclasses.fields(REFERENCE_TYPES[kind]))


def reference_from_table(table: dict, where: str = "reference") -> Reference:
    """Build a reference from a design file's ``[reference]`` table (``type`` plus the type's keys).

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
