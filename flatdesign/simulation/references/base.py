"""What every reference type shares: the :class:`Reference` contract, its jet from one source, and the key checks.

A type writes its jet once, in :meth:`Reference.jet_source`, as a source of
:mod:`~flatdesign.simulation.references.evaluation` (named CasADi functions); :meth:`Reference.jet`
(NumPy, every time at once) and :meth:`Reference.casadi_jet` (the C export's reference generator,
the planner) both evaluate that source, which is built once per instance and order. The checks of
a design file's keys (points, lengths, speeds, angles) and their plausible ranges live here too.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from flatdesign.errors import ParameterError, ParameterTypeError, describe
from flatdesign.limits import MAX_REFERENCE_DERIVATIVE
from flatdesign.validation import check_int, check_real

__all__ = ["Reference", "PlanningPath", "SPEED_RANGE", "LENGTH_RANGE", "PERIOD_RANGE", "COORDINATE_RANGE",
           "MAX_POINTS", "SAME_POINT_RTOL", "MAX_REFERENCE_DERIVATIVE"]

#: Plausible ranges of reference quantities, with their reasons (design validation).
SPEED_RANGE = ((1e-6, 100.0), "a wheeled robot between 1 um/s and 100 m/s")
LENGTH_RANGE = ((1e-3, 1e5), "a path between 1 mm and 100 km across")
PERIOD_RANGE = ((1e-2, 1e7), "a period between 10 ms and about 4 months")
COORDINATE_RANGE = ((-1e7, 1e7), "coordinates within 10^4 km")
#: Most points a spline or waypoint list may have (the CasADi jet grows linearly with them).
MAX_POINTS = 2000
#: Two consecutive points closer than this fraction of the path's extent are the same point.
SAME_POINT_RTOL = 1e-12


class Reference:
    """Base class: a type writes its jet once, in :meth:`jet_source` (and sets :attr:`dimension` if not planar).

    A type with no CasADi form (a Python callable) overrides :meth:`jet` instead;
    :meth:`casadi_jet` then refuses it.
    """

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
        return PlanningPath(self, 0.0, span_key(span), False)

    def jet_source(self, order: int):
        """The jet ``y_d, ..., y_d^(order)``, written once: a source of :mod:`~flatdesign.simulation.references.evaluation`.

        Its ``numpy(t)`` gives ``(N, (order + 1) dimension)``, its ``casadi(t)`` the
        same numbers as a CasADi column, flattened derivative-major. ``None``: the
        type has no CasADi form.
        """
        return None

    def _source(self, order):
        cache = self.__dict__.setdefault("_sources", {})
        if order not in cache:
            cache[order] = self.jet_source(order)
        return cache[order]

    def __getstate__(self):  # the built sources are a cache: rebuilt where the reference is unpickled
        return {k: v for k, v in self.__dict__.items() if k != "_sources"}

    def jet(self, t, order: int = 2) -> np.ndarray:
        """``y_d^(k)(t_i)`` for ``k = 0..order``: array ``(N, order + 1, dimension)``."""
        order = check_order(order)
        t = check_times(t)
        source = self._source(order)
        if source is None:  # pragma: no cover - a subclass implements jet_source or jet
            raise NotImplementedError(f"{type(self).__name__} implements neither jet_source nor jet")
        return source.numpy(t).reshape(t.size, order + 1, -1)

    def vector(self, t, order: int = 2) -> np.ndarray:
        """The controller's ``ref`` input per sample: :meth:`jet` flattened derivative-major, ``(N, (order+1) dim)``."""
        out = self.jet(t, order)
        return out.reshape(out.shape[0], -1)

    def evaluate(self, t) -> np.ndarray:
        """``(p, p', p'')`` per sample, ``(N, 3 dimension)``: :meth:`vector` of order 2."""
        return self.vector(t, 2)

    def casadi_jet(self, t, order: int = 2):
        """The jet at a CasADi scalar ``t`` (SX), flattened like :meth:`vector`: ``((order+1) dim, 1)``.

        The C export's reference generator is generated from it; it is the
        expression :meth:`jet` evaluates (:meth:`jet_source`). A reference
        that cannot be written as a CasADi expression raises
        :class:`~flatdesign.errors.ParameterError` (it then cannot be exported).
        """
        source = self._source(check_order(order))
        if source is None:
            raise ParameterError(f"reference: {type(self).__name__} has no CasADi form; it cannot be exported to C")
        return source.casadi(t)


@dataclasses.dataclass(frozen=True)
class PlanningPath:
    """A path's geometry for planning: ``reference`` on its own times ``[start, end]`` (periodic: one period).

    The parameterization is regular (nonzero speed) wherever the path's
    geometry allows, so a new timing ``s(t)`` may go through it at any pace.
    """

    reference: Reference
    start: float
    end: float
    periodic: bool


def replace(ref, **changes):
    """``ref`` with ``changes`` to its keys (validated again)."""
    return dataclasses.replace(ref, **changes)


# --------------------------------------------------------------------------- checks of the keys

def check_order(order):
    return check_int("order", order, minimum=0, maximum=MAX_REFERENCE_DERIVATIVE)


def check_times(t):
    arr = np.atleast_1d(np.asarray(t, dtype=float))
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ParameterError(f"t: expected a finite 1-D array of times in s, got shape {arr.shape}")
    return arr


def point_key(name, value):
    try:
        arr = np.asarray(value, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise ParameterTypeError(f"{name}: expected two numbers [x, y] in m, got {describe(value)}") from None
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: expected finite coordinates, got {value!r}")
    for i in range(2):
        check_real(f"{name}[{i}]", float(arr[i]), "m", within=COORDINATE_RANGE[0], reason=COORDINATE_RANGE[1])
    return (float(arr[0]), float(arr[1]))


def length_key(name, value):
    return check_real(name, value, "m", positive=True, within=LENGTH_RANGE[0], reason=LENGTH_RANGE[1])


def speed_key(name, value):
    return check_real(name, value, "m/s", positive=True, within=SPEED_RANGE[0], reason=SPEED_RANGE[1])


def period_key(name, value):
    return check_real(name, value, "s", positive=True, within=PERIOD_RANGE[0], reason=PERIOD_RANGE[1])


def angle_key(name, value):
    return check_real(name, value, "rad", within=(-1e3, 1e3), reason="an angle beyond 1000 rad is a unit slip")


def angle_notes(name, value) -> list:
    """A note when an angle exceeds ``2 pi`` in magnitude: likely typed in degrees."""
    if abs(value) > 2.0 * math.pi:
        return [f"{name}: {value:g} rad is more than 2 pi; did you mean degrees ({math.radians(value):.6g} rad)?"]
    return []


def span_key(value):
    return check_real("span", value, "s", positive=True, within=PERIOD_RANGE[0], reason=PERIOD_RANGE[1])


def flag_key(name, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterTypeError(f"{name}: expected true or false, got {describe(value)}")
    return bool(value)


def points_key(name, value, minimum=2) -> np.ndarray:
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
