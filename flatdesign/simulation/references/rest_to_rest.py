"""The rest-to-rest move: :class:`RestToRest`, a polynomial from ``start`` to ``goal`` at rest at both ends.

Its jet is one piece of :class:`~flatdesign.simulation.references.piecewise.Piecewise`, held
before and after the move, the polynomial a scaled
:func:`~flatdesign.simulation.references.piecewise.smoothstep`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatdesign.errors import ParameterError, describe
from flatdesign.simulation.references.base import SAME_POINT_RTOL, PlanningPath, period_key, points_key, replace
from flatdesign.simulation.references.piecewise import Piecewise, PiecewisePath, PiecewiseReference, smoothstep
from flatdesign.validation import check_real

__all__ = ["RestToRest", "DEFAULT_CONTINUITY", "MAX_CONTINUITY"]

#: Zero end derivatives of a rest-to-rest move used outside a design (enough for ``r <= 3``).
DEFAULT_CONTINUITY = 4
#: Most zero end derivatives of a rest-to-rest move (its polynomial has degree ``2 continuity + 1``).
MAX_CONTINUITY = 8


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
        start = points_key("reference.start", [self.start], minimum=1)[0]
        goal = points_key("reference.goal", [self.goal], minimum=1)[0]
        if goal.shape != start.shape:
            raise ParameterError(f"reference.goal: expected {start.size} coordinates like reference.start, "
                                 f"got {goal.size}")
        if np.linalg.norm(goal - start) <= SAME_POINT_RTOL * max(1.0, float(np.max(np.abs([start, goal])))):
            raise ParameterError(f"reference.goal: equals reference.start ({start.tolist()}); a rest-to-rest move "
                                 f"needs two different points")
        pts = np.array([start, goal])
        move = period_key("reference.move_time", self.move_time)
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
        object.__setattr__(self, "_piecewise", Piecewise([t0, t0 + move], coefs[None], "hold", "rest_to_rest"))

    @property
    def smoothness(self):
        return (self._pieces().degree - 1) // 2

    def with_continuity(self, order):
        if self.continuity is None:
            return replace(self, continuity=max(1, min(order, MAX_CONTINUITY)))
        if self.continuity < order:
            raise ParameterError(f"reference.continuity: {self.continuity} zero end derivatives leave the reference "
                                 f"C^{self.continuity}; this plant needs {order} (its relative degree plus one)")
        return self

    def planning_path(self, span=None):
        # the straight segment at unit speed: s is the distance travelled
        delta = np.subtract(self.goal, self.start)
        length = float(np.linalg.norm(delta))
        line = Piecewise([0.0, length], np.array([[self.start, delta / length]]), "extend", "path")
        return PlanningPath(PiecewisePath(line), 0.0, length, False)
