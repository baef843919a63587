"""The periodic closed-form curves: :class:`Circle` and :class:`Lemniscate`, sums of harmonics.

Each component is ``c + a sin(w t + phase + q pi/2)``; its ``k``-th derivative is
``a w^k sin(w t + phase + (q + k) pi/2)``, the shift taken exactly (a sign and a swap of sine
and cosine). That is the one expression (:func:`harmonic_jet`) of both types' jets.

Examples
--------
>>> import numpy as np
>>> ref = Circle(radius=1.5, speed=0.15)
>>> (np.round(ref.evaluate([0.0])[0], 6) + 0.0).tolist()
[1.5, 0.0, 0.0, 0.15, -0.015, 0.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from flatdesign.errors import ParameterError
from flatdesign.simulation.references.base import (
    PlanningPath,
    Reference,
    angle_key,
    angle_notes,
    length_key,
    period_key,
    point_key,
    speed_key,
)
from flatdesign.simulation.references.evaluation import ClosedForm

__all__ = ["Circle", "Lemniscate", "harmonic_jet"]


def harmonic_jet(t, order, terms):
    """Jet of components ``c + a sin(w t + phase + q pi/2)``, ``terms`` one ``(c, a, w, phase, q)`` each, at CasADi ``t``.

    Flattened derivative-major: ``y_0, y_1, ..., y_0', y_1', ...``.
    """
    out = []
    for k in range(order + 1):
        for c, a, w, phase, q in terms:
            arg = w * t + phase
            shift = (ca.sin(arg), ca.cos(arg), -ca.sin(arg), -ca.cos(arg))[(k + q) % 4]
            out.append(a * w**k * shift + (c if k == 0 else 0.0))
    return ca.vertcat(*out)


class _Harmonic(Reference):
    """A reference whose components are harmonics (:meth:`_terms`)."""

    def jet_source(self, order):
        terms = self._terms()
        return ClosedForm(f"{self._kind}_jet", lambda t: harmonic_jet(t, order, terms), (order + 1) * len(terms))

    def notes(self, order=None):
        return angle_notes("reference.phase", self.phase)


@dataclass(frozen=True)
class Circle(_Harmonic):
    """Circle of ``radius`` around ``center`` at constant ``speed`` (m/s).

    ``direction`` is ``"ccw"`` or ``"cw"``; ``phase`` (rad) is the polar
    angle of the starting point, so ``phase = 0`` starts at ``center + (R, 0)``.
    """

    radius: float = 1.5
    center: tuple = (0.0, 0.0)
    speed: float = 0.15
    direction: str = "ccw"
    phase: float = 0.0

    _kind = "circle"

    def __post_init__(self):
        object.__setattr__(self, "radius", length_key("reference.radius", self.radius))
        object.__setattr__(self, "speed", speed_key("reference.speed", self.speed))
        object.__setattr__(self, "phase", angle_key("reference.phase", self.phase))
        object.__setattr__(self, "center", point_key("reference.center", self.center))
        if self.direction not in ("ccw", "cw"):
            raise ParameterError(f"reference.direction: expected 'ccw' or 'cw', got {self.direction!r}")

    def _terms(self):
        s = 1.0 if self.direction == "ccw" else -1.0
        w = s * self.speed / self.radius
        R = self.radius
        # x = c_x + R cos(phi) = c_x + R sin(phi + pi/2), y = c_y + R sin(phi), phi = phase + w t
        return ((self.center[0], R, w, self.phase, 1), (self.center[1], R, w, self.phase, 0))

    def planning_path(self, span=None):
        return PlanningPath(self, 0.0, 2.0 * math.pi * self.radius / self.speed, True)


@dataclass(frozen=True)
class Lemniscate(_Harmonic):
    """Figure eight (lemniscate of Gerono): ``c + a (sin phi, sin phi cos phi)``.

    ``phi = phase + 2 pi t / period``. The speed never vanishes (``cos phi``
    and ``cos 2 phi`` have no common zero), so the flat maps stay regular.
    """

    size: float = 1.0
    period: float = 60.0
    center: tuple = (0.0, 0.0)
    phase: float = 0.0

    _kind = "lemniscate"

    def __post_init__(self):
        object.__setattr__(self, "size", length_key("reference.size", self.size))
        object.__setattr__(self, "period", period_key("reference.period", self.period))
        object.__setattr__(self, "phase", angle_key("reference.phase", self.phase))
        object.__setattr__(self, "center", point_key("reference.center", self.center))

    def _terms(self):
        w = 2.0 * math.pi / self.period
        a = self.size
        # x = c_x + a sin(phi), y = c_y + a sin(phi) cos(phi) = c_y + (a/2) sin(2 phi)
        return ((self.center[0], a, w, self.phase, 0), (self.center[1], 0.5 * a, 2.0 * w, 2.0 * self.phase, 0))

    def planning_path(self, span=None):
        return PlanningPath(self, 0.0, self.period, True)
