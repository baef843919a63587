"""Any callable as a reference: :class:`FunctionReference` (Python API only, not in design files).

The one type whose jet is not a CasADi expression: it simulates, but it cannot be exported to C.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flatdesign.errors import ParameterError, ParameterTypeError, describe
from flatdesign.simulation.references.base import Reference, check_order, check_times
from flatdesign.validation import check_int

__all__ = ["FunctionReference"]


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
        order = check_order(order)
        t = check_times(t)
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
