"""Small argument validators shared by the numerical modules.

One definition of "an integer in a range", so every function reports a bad
count the same way: a wrong *type* (``bool``, ``float``, ``str``...) raises
:class:`~flatdesign.errors.ParameterTypeError`, a wrong *value* raises
:class:`~flatdesign.errors.ParameterError`; both messages name the argument,
what was expected and what was received.

Examples
--------
>>> check_int("runs", 3)
3
>>> check_int("runs", 0)
Traceback (most recent call last):
...
flatdesign.errors.ParameterError: runs: expected an integer >= 1, got 0
>>> check_int("intervals", 5000, minimum=2, maximum=2000)
Traceback (most recent call last):
...
flatdesign.errors.ParameterError: intervals: expected an integer in [2, 2000], got 5000
"""

from __future__ import annotations

import numpy as np

from flatdesign.errors import ParameterError, ParameterTypeError, describe

__all__ = ["check_int"]


def check_int(name: str, value, minimum: int = 1, maximum: int | None = None) -> int:
    """``value`` as an ``int`` if it is an integer in ``[minimum, maximum]`` (no upper bound if ``None``)."""
    expected = f"an integer >= {minimum}" if maximum is None else f"an integer in [{minimum}, {maximum}]"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterTypeError(f"{name}: expected {expected}, got {describe(value)}")
    if value < minimum or (maximum is not None and value > maximum):
        raise ParameterError(f"{name}: expected {expected}, got {int(value)}")
    return int(value)
