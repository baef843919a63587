"""Reference trajectories of the flat output ``y_d(t)`` and their derivatives: one module per family of types.

Every reference evaluates, on a time grid, the jet the controller step needs
per sample: ``y_d, y_d', ..., y_d^(r)`` for a plant of relative degree ``r``
(:meth:`Reference.jet`, shape ``(N, r + 1, dim)``; :meth:`Reference.vector`
flattens it derivative by derivative, the controller's ``ref`` layout, e.g.
``(p_dx, p_dy, p_dx', p_dy', p_dx'', p_dy'')`` for a planar robot of relative degree 2). The
derivatives are exact (closed form), never finite differences, because the
feedforward ``y_d^(r)`` enters the linear error dynamics directly.

Types of design files (``[reference] type = ...``, :data:`REFERENCE_TYPES`):

``circle``, ``lemniscate`` (:mod:`.periodic`), ``line`` (:mod:`.line`)
    Closed-form curves at constant speed (analytic: every derivative continuous).
``waypoints`` (:mod:`.splines`)
    A smooth path through points at a speed (one, or one per segment) or in a
    total time: a natural spline through the points, timed by the chord lengths,
    starting and ending at rest (or a periodic loop).
``spline`` (:mod:`.splines`)
    Points at given times, interpolated by a spline of odd ``degree`` (``C^(degree-1)``);
    periodic, or at rest at both ends. What ``flatdesign plan`` writes.
``composite`` (:mod:`.composite`)
    Lines and arcs in sequence at constant speed (``C^1``: the acceleration steps at
    the joints, see :class:`Composite`).
``rest_to_rest`` (:mod:`.rest_to_rest`)
    A polynomial from ``start`` to ``goal`` with zero derivatives up to the plant's
    need at both ends (:class:`RestToRest`).

Each type writes its jet once (:meth:`Reference.jet_source`, :mod:`.base`): named CasADi functions
(:mod:`.evaluation`) that :meth:`Reference.jet` runs with NumPy over every time at once and
:meth:`Reference.casadi_jet` calls on a CasADi symbol, the source of the C export's reference
generator; so the simulated and the exported jet are one expression. :attr:`Reference.smoothness`
is the number of continuous derivatives; a design asks for ``r + 1`` of them
(:meth:`Reference.with_continuity`). :class:`FunctionReference` (:mod:`.function`) wraps any Python
callable (no CasADi form). A new type is a module here plus one line in :data:`REFERENCE_TYPES`
(:mod:`.table`).

Examples
--------
>>> import numpy as np
>>> ref = Lemniscate(size=2.0, period=40.0)
>>> (np.round(ref.jet([10.0], 1)[0], 6) + 0.0).tolist()
[[2.0, 0.0], [0.0, -0.314159]]
"""

from flatdesign.simulation.references.base import (
    COORDINATE_RANGE,
    LENGTH_RANGE,
    MAX_POINTS,
    MAX_REFERENCE_DERIVATIVE,
    PERIOD_RANGE,
    SAME_POINT_RTOL,
    SPEED_RANGE,
    PlanningPath,
    Reference,
)
from flatdesign.simulation.references.composite import CLOSURE_RTOL, MAX_SEGMENTS, Composite
from flatdesign.simulation.references.function import FunctionReference
from flatdesign.simulation.references.line import Line
from flatdesign.simulation.references.periodic import Circle, Lemniscate
from flatdesign.simulation.references.piecewise import PiecewiseReference
from flatdesign.simulation.references.rest_to_rest import DEFAULT_CONTINUITY, MAX_CONTINUITY, RestToRest
from flatdesign.simulation.references.splines import DEFAULT_DEGREE, SPLINE_DEGREES, Spline, Waypoints
from flatdesign.simulation.references.table import REFERENCE_TYPES, reference_from_table, reference_keys

__all__ = ["Reference", "Circle", "Lemniscate", "Line", "Waypoints", "Spline", "Composite", "RestToRest",
           "FunctionReference", "PlanningPath", "PiecewiseReference", "REFERENCE_TYPES", "reference_from_table",
           "reference_keys", "SPEED_RANGE", "LENGTH_RANGE", "PERIOD_RANGE", "COORDINATE_RANGE", "MAX_POINTS",
           "MAX_SEGMENTS", "SPLINE_DEGREES", "DEFAULT_DEGREE", "DEFAULT_CONTINUITY", "MAX_CONTINUITY",
           "SAME_POINT_RTOL", "CLOSURE_RTOL", "MAX_REFERENCE_DERIVATIVE"]
