"""The straight line at constant speed: :class:`Line`.

Examples
--------
>>> Line(start=(1.0, 2.0), speed=0.5).jet([2.0], 2)[0].tolist()
[[2.0, 2.0], [0.5, 0.0], [0.0, 0.0]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from flatdesign.simulation.references.base import Reference, angle_key, angle_notes, point_key, speed_key
from flatdesign.simulation.references.evaluation import ClosedForm

__all__ = ["Line"]


@dataclass(frozen=True)
class Line(Reference):
    """Straight line from ``start`` along ``heading`` (rad) at constant ``speed``."""

    start: tuple = (0.0, 0.0)
    heading: float = 0.0
    speed: float = 0.15

    def __post_init__(self):
        object.__setattr__(self, "start", point_key("reference.start", self.start))
        object.__setattr__(self, "heading", angle_key("reference.heading", self.heading))
        object.__setattr__(self, "speed", speed_key("reference.speed", self.speed))

    def jet_source(self, order):
        vx, vy = self.speed * math.cos(self.heading), self.speed * math.sin(self.heading)

        def jet(t):
            rows = [self.start[0] + vx * t, self.start[1] + vy * t] + ([vx, vy] if order >= 1 else [])
            return ca.vertcat(*rows, *([0.0] * (2 * (order + 1) - len(rows))))
        return ClosedForm("line_jet", jet, 2 * (order + 1))

    def notes(self, order=None):
        return angle_notes("reference.heading", self.heading)
