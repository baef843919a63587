"""The actuators' ranges as numbers: ``low_i <= act_i <= high_i``.

One home for what every stage asks of a limit: whether a command is
within it, how much of it a command uses, and how to write it. A
symmetric limit ``|act_i| <= L_i`` is the range ``(-L_i, L_i)``; for it
every answer here is the one the stages gave before ranges existed
(``|act_i| / L_i``, ``[L_1, ...]`` in JSON), to the last bit.

The *fraction* of its range a command uses is its distance from the
middle of the range over the half-width, ``|act - c| / h`` with ``c =
(low + high) / 2`` and ``h = (high - low) / 2``: 0 in the middle, 1 on
either bound, above 1 beyond. A rotor thrust of ``(0, T_max)`` at rest
(thrust 0) is on its bound, as it is at ``T_max``: it can only move one
way, so both ends leave the feedback no room.

Examples
--------
>>> import numpy as np
>>> ranges = ActuatorRanges(low=(0.0, -2.0), high=(10.0, 2.0))
>>> ranges.fraction(np.array([[5.0, -3.0], [0.0, 1.0], [-1.0, 0.0]])).tolist()
[[0.0, 1.5], [1.0, 0.5], [1.2, 0.0]]
>>> ranges.as_json()
[[0.0, 10.0], 2.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatdesign.errors import ParameterError, describe

__all__ = ["ActuatorRanges"]


@dataclass(frozen=True)
class ActuatorRanges:
    """``low[i] <= act_i <= high[i]`` for each actuator, in the loop's actuator order.

    Parameters
    ----------
    low, high : sequences of float
        Finite bounds with ``low[i] < high[i]``.
    """

    low: tuple
    high: tuple

    def __post_init__(self):
        low, high = (np.asarray(v, dtype=float).reshape(-1) for v in (self.low, self.high))
        if low.shape != high.shape or low.size == 0:
            raise ParameterError(f"ActuatorRanges: expected as many low as high bounds (at least one), "
                                 f"got {low.size} and {high.size}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
            raise ParameterError(f"ActuatorRanges: expected finite bounds with low < high, "
                                 f"got low {describe(low.tolist())}, high {describe(high.tolist())}")
        object.__setattr__(self, "low", tuple(float(v) for v in low))
        object.__setattr__(self, "high", tuple(float(v) for v in high))

    @classmethod
    def symmetric(cls, limits) -> ActuatorRanges:
        """``|act_i| <= limits[i]``."""
        lim = np.asarray(limits, dtype=float).reshape(-1)
        return cls(tuple(-lim), tuple(lim))

    @property
    def size(self) -> int:
        return len(self.high)

    @property
    def low_array(self) -> np.ndarray:
        return np.array(self.low)

    @property
    def high_array(self) -> np.ndarray:
        return np.array(self.high)

    def is_symmetric(self, i: int | None = None) -> bool:
        """True when actuator ``i`` (every actuator if None) has ``low = -high``."""
        pairs = zip(self.low, self.high) if i is None else [(self.low[i], self.high[i])]
        return all(lo == -hi for lo, hi in pairs)

    @property
    def centre(self) -> np.ndarray:
        """``(low + high) / 2`` (0 for a symmetric limit, exactly)."""
        return 0.5 * (self.low_array + self.high_array)

    @property
    def half_width(self) -> np.ndarray:
        """``(high - low) / 2`` (the limit itself for a symmetric one, exactly)."""
        return 0.5 * (self.high_array - self.low_array)

    def fraction(self, act) -> np.ndarray:
        """``|act - c| / h``: the fraction of its range each command uses (module docstring); shape of ``act``."""
        a = np.asarray(act, dtype=float)
        if a.shape[-1:] != (self.size,):
            raise ParameterError(f"act: expected a last axis of {self.size} actuators, got shape {a.shape}")
        return np.abs(a - self.centre) / self.half_width

    def fraction_of_extremes(self, least, most) -> np.ndarray:
        """The largest :meth:`fraction` of samples whose least and largest values per quantity are given.

        ``|q - c| / h`` is largest at the least or the largest ``q``: the sweep kernel's running
        extremes give the same number as the samples themselves, to the bit.

        >>> ActuatorRanges((0.0,), (10.0,)).fraction_of_extremes([1.0], [6.0]).tolist()
        [0.8]
        """
        c, h = self.centre, self.half_width
        return np.maximum((np.asarray(most, dtype=float) - c) / h, (c - np.asarray(least, dtype=float)) / h)

    def signed_fraction(self, act) -> np.ndarray:
        """``(act - c) / h``: -1 on the lower bound, +1 on the upper (``act / L`` for a symmetric limit)."""
        return (np.asarray(act, dtype=float) - self.centre) / self.half_width

    def within(self, act) -> np.ndarray:
        """``low <= act <= high`` elementwise, exactly (NaN is not within)."""
        a = np.asarray(act, dtype=float)
        return (a >= self.low_array) & (a <= self.high_array)

    def clip(self, act) -> np.ndarray:
        return np.clip(np.asarray(act, dtype=float), self.low_array, self.high_array)

    def shrunk(self, factor: float) -> ActuatorRanges:
        """Each range shrunk about its middle to ``factor`` in (0, 1] of its width (a planning margin)."""
        c, h = self.centre, factor * self.half_width
        return ActuatorRanges(tuple(c - h), tuple(c + h))

    def as_json(self) -> list:
        """Per actuator its limit ``L`` where the range is ``(-L, L)``, else ``[low, high]``."""
        return [hi if lo == -hi else [lo, hi] for lo, hi in zip(self.low, self.high)]

    def text(self, i: int, unit: str = "") -> str:
        """Actuator ``i``'s range for messages: ``|act| <= 0.6 m/s`` reads ``0.6 m/s``, else ``[0, 12] N``."""
        sep = f" {unit}" if unit else ""
        lo, hi = self.low[i], self.high[i]
        return f"{hi:.4g}{sep}" if lo == -hi else f"[{lo:.4g}, {hi:.4g}]{sep}"
