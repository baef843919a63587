"""Reference trajectories of the flat output ``p_d(t)`` and their derivatives.

Every reference evaluates, on a time grid, the six numbers the controller
step needs per sample: ``(p_dx, p_dy, p_dx', p_dy', p_dx'', p_dy'')``
(:meth:`Reference.evaluate`, shape ``(N, 6)``). The derivatives are exact
(closed form), never finite differences, because the controller's
feedforward ``p_d''`` enters the linear error dynamics directly.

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

from flatdesign.errors import ParameterError, ParameterTypeError, describe

__all__ = ["Reference", "Circle", "Lemniscate", "Line", "FunctionReference"]


def _times(t):
    arr = np.atleast_1d(np.asarray(t, dtype=float))
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise ParameterError(f"t: expected a finite 1-D array of times in s, got shape {arr.shape}")
    return arr


def _finite(name, value, unit="", positive=False, nonnegative=False):
    """Validate a real number; messages read ``name: expected a positive number in m, got -1.0``."""
    in_unit = f" in {unit}" if unit else ""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterTypeError(f"{name}: expected a number{in_unit}, got {describe(value)}")
    if not math.isfinite(value):
        raise ParameterError(f"{name}: expected a finite number{in_unit}, got {value!r}")
    if positive and not value > 0:
        raise ParameterError(f"{name}: expected a positive number{in_unit}, got {value!r}")
    if nonnegative and not value >= 0:
        raise ParameterError(f"{name}: expected a non-negative number{in_unit}, got {value!r}")
    return float(value)


def _point(name, value):
    try:
        arr = np.asarray(value, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise ParameterTypeError(f"{name}: expected two numbers [x, y] in m, got {describe(value)}") from None
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: expected finite coordinates, got {value!r}")
    return (float(arr[0]), float(arr[1]))


class Reference:
    """Base class: subclasses implement :meth:`evaluate`."""

    def evaluate(self, t) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, t):
        """``t -> (p, p', p'')`` (each ``(N, 2)``), the :mod:`flatdesign.control.loop_search` convention."""
        out = self.evaluate(t)
        return out[:, 0:2], out[:, 2:4], out[:, 4:6]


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
        object.__setattr__(self, "radius", _finite("reference.radius", self.radius, "m", positive=True))
        object.__setattr__(self, "speed", _finite("reference.speed", self.speed, "m/s", positive=True))
        object.__setattr__(self, "phase", _finite("reference.phase", self.phase, "rad"))
        object.__setattr__(self, "center", _point("reference.center", self.center))
        if self.direction not in ("ccw", "cw"):
            raise ParameterError(f"reference.direction: expected 'ccw' or 'cw', got {self.direction!r}")

    def evaluate(self, t):
        t = _times(t)
        s = 1.0 if self.direction == "ccw" else -1.0
        w = s * self.speed / self.radius
        phi = self.phase + w * t
        c, sn = np.cos(phi), np.sin(phi)
        R = self.radius
        return np.column_stack([self.center[0] + R * c, self.center[1] + R * sn,
                                -R * w * sn, R * w * c, -R * w * w * c, -R * w * w * sn])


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
        object.__setattr__(self, "size", _finite("reference.size", self.size, "m", positive=True))
        object.__setattr__(self, "period", _finite("reference.period", self.period, "s", positive=True))
        object.__setattr__(self, "phase", _finite("reference.phase", self.phase, "rad"))
        object.__setattr__(self, "center", _point("reference.center", self.center))

    def evaluate(self, t):
        t = _times(t)
        w = 2.0 * math.pi / self.period
        phi = self.phase + w * t
        a = self.size
        s1, c1, s2, c2 = np.sin(phi), np.cos(phi), np.sin(2 * phi), np.cos(2 * phi)
        # y = a sin(phi) cos(phi) = (a/2) sin(2 phi)
        return np.column_stack([self.center[0] + a * s1, self.center[1] + 0.5 * a * s2,
                                a * w * c1, a * w * c2, -a * w * w * s1, -2.0 * a * w * w * s2])


@dataclass(frozen=True)
class Line(Reference):
    """Straight line from ``start`` along ``heading`` (rad) at constant ``speed``."""

    start: tuple = (0.0, 0.0)
    heading: float = 0.0
    speed: float = 0.15

    def __post_init__(self):
        object.__setattr__(self, "start", _point("reference.start", self.start))
        object.__setattr__(self, "heading", _finite("reference.heading", self.heading, "rad"))
        object.__setattr__(self, "speed", _finite("reference.speed", self.speed, "m/s", positive=True))

    def evaluate(self, t):
        t = _times(t)
        vx, vy = self.speed * math.cos(self.heading), self.speed * math.sin(self.heading)
        z = np.zeros_like(t)
        return np.column_stack([self.start[0] + vx * t, self.start[1] + vy * t, z + vx, z + vy, z, z])


@dataclass(frozen=True)
class FunctionReference(Reference):
    """Any callable ``t -> (p, p', p'')`` (Python API only; not in TOML).

    The callable is called once per time with a float and must return three
    pairs; it may also accept an array and return ``(N, 2)`` arrays.

    Examples
    --------
    >>> ref = FunctionReference(lambda t: ((t, 0.0), (1.0, 0.0), (0.0, 0.0)))
    >>> ref.evaluate([2.0]).tolist()
    [[2.0, 0.0, 1.0, 0.0, 0.0, 0.0]]
    """

    func: Callable = field(compare=False)

    def __post_init__(self):
        if not callable(self.func):
            raise ParameterTypeError(f"reference: expected a callable t -> (p, p', p''), got {describe(self.func)}")

    def evaluate(self, t):
        t = _times(t)
        rows = []
        for ti in t:
            try:
                parts = [np.asarray(x, dtype=float).reshape(2) for x in self.func(float(ti))]
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"reference: the callable must return (p, p', p'') as three pairs, "
                                     f"failed at t={ti}: {exc}") from None
            if len(parts) != 3:
                raise ParameterError(f"reference: expected three pairs (p, p', p''), got {len(parts)}")
            rows.append(np.concatenate(parts))
        out = np.array(rows).reshape(len(t), 6)
        if not np.all(np.isfinite(out)):
            raise ParameterError("reference: the callable returned NaN or inf")
        return out
