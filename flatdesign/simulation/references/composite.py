"""Lines and arcs in sequence at constant speed: :class:`Composite`.

Its jet is one expression of the time into a segment and that segment's numbers (start time,
start point, tangent, normal, curvature), run by
:class:`~flatdesign.simulation.references.evaluation.Pieces`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from flatdesign.errors import DesignFileError, ParameterError, ParameterTypeError, describe
from flatdesign.simulation.references.base import (
    PlanningPath,
    Reference,
    angle_key,
    angle_notes,
    flag_key,
    length_key,
    point_key,
    speed_key,
)
from flatdesign.simulation.references.evaluation import Pieces, periodic_clock

__all__ = ["Composite", "MAX_SEGMENTS", "CLOSURE_RTOL"]

#: Most segments of a composite path.
MAX_SEGMENTS = 1000
#: A periodic composite path must close to this fraction of its length (position) and this angle (rad).
CLOSURE_RTOL = 1e-5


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
            out.append(("line", length_key(f"{where}.length", item["length"])))
        else:
            angle = angle_key(f"{where}.angle", item["angle"])
            if angle == 0.0:
                raise ParameterError(f"{where}.angle: expected a nonzero turn in rad (positive: left), got 0")
            out.append(("arc", length_key(f"{where}.radius", item["radius"]), angle))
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
        object.__setattr__(self, "start", point_key("reference.start", self.start))
        object.__setattr__(self, "heading", angle_key("reference.heading", self.heading))
        object.__setattr__(self, "speed", speed_key("reference.speed", self.speed))
        object.__setattr__(self, "periodic", flag_key("reference.periodic", self.periodic))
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

    def jet_source(self, order):
        rows = self.__dict__["_rows"]
        clock = periodic_clock(0.0, self.total_duration) if self.periodic else None
        return Pieces("composite", rows[:, 0], rows, lambda t, row: self._jet(t - row[0], row[1:], order), clock)

    def _jet(self, tau, r, order):
        """``(x, y, x', y', ...)`` at ``tau`` s into the segment of numbers ``r`` (line: ``kappa = 0``)."""
        px, py, Tx, Ty, Nx, Ny, kappa = (r[j] for j in range(7))
        v = self.speed
        arc = kappa != 0
        k_safe = ca.if_else(arc, kappa, 1.0)  # lines never divide by their zero curvature
        phi = kappa * v * tau
        along = ca.if_else(arc, ca.sin(phi) / k_safe, v * tau)
        side = ca.if_else(arc, (1.0 - ca.cos(phi)) / k_safe, 0.0 * tau)
        out = [px + along * Tx + side * Nx, py + along * Ty + side * Ny]
        shifts = (ca.cos(phi), -ca.sin(phi), -ca.cos(phi), ca.sin(phi))  # d^j/dphi^j cos(phi); sin's: shifted by one
        for k in range(1, order + 1):
            gain = v * (kappa * v) ** (k - 1) if k > 1 else v
            # p^(k) = v (kappa v)^(k-1) (cos^(k-1)(phi) T + sin^(k-1)(phi) N), sin^(j) = cos^(j-1)
            c, s = shifts[(k - 1) % 4], shifts[(k - 2) % 4]
            out += [gain * (c * Tx + s * Nx), gain * (c * Ty + s * Ny)]
        return ca.vertcat(*out)

    def notes(self, order=None):
        out = angle_notes("reference.heading", self.heading)
        for i, seg in enumerate(self.segments):
            if seg[0] == "arc":
                out += angle_notes(f"reference.segments[{i}].angle", seg[2])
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
