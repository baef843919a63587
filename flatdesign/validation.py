"""Argument validators: the one place that says what a valid number, vector or name is.

Every validator names the argument (``name``, usually the design-file key
path such as ``reference.radius``), what was expected and what was got. A
wrong *type* (``bool``, ``str`` where a number belongs) raises
:class:`~flatdesign.errors.ParameterTypeError`, a wrong *value* raises
:class:`~flatdesign.errors.ParameterError`.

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
>>> check_real("reference.radius", -1.0, "m", positive=True)
Traceback (most recent call last):
...
flatdesign.errors.ParameterError: reference.radius: expected a positive number in m, got -1.0
>>> check_real("controller.sample_time", 1e300, "s", within=(1e-5, 10.0), reason="a controller's period")
Traceback (most recent call last):
...
flatdesign.errors.ParameterError: controller.sample_time: expected a number in [1e-05, 10] s (a controller's period), got 1e+300
"""

from __future__ import annotations

import math
import numbers
import re

import numpy as np

from flatdesign.errors import ParameterError, ParameterTypeError, describe

__all__ = ["check_int", "check_substeps", "MAX_SUBSTEPS", "check_real", "check_vector", "check_name", "check_text",
           "describe_number", "NAME_PATTERN", "check_choice"]

#: Names that may reach file names and generated C comments: letters, digits, ``_ . -``, at most 64.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
#: Longest free text (a design's description) accepted.
MAX_TEXT = 500


def check_int(name: str, value, minimum: int = 1, maximum: int | None = None) -> int:
    """``value`` as an ``int`` if it is an integer in ``[minimum, maximum]`` (no upper bound if ``None``)."""
    expected = f"an integer >= {minimum}" if maximum is None else f"an integer in [{minimum}, {maximum}]"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterTypeError(f"{name}: expected {expected}, got {describe(value)}")
    if value < minimum or (maximum is not None and value > maximum):
        raise ParameterError(f"{name}: expected {expected}, got {int(value)}")
    return int(value)


def check_choice(name: str, value, choices):
    """``value`` if it is one of ``choices`` (compared with ``==``, so ``True`` is not ``1``)."""
    expected = f"{name}: expected one of {', '.join(map(str, choices))}, got {describe(value)}"
    if not any(type(choice) is type(value) for choice in choices):
        raise ParameterTypeError(expected)
    for choice in choices:
        if choice == value:
            return choice
    raise ParameterError(expected)


#: Most RK4 substeps per sample accepted: the step's expression graph grows linearly with them.
MAX_SUBSTEPS = 100


def check_substeps(value) -> int | None:
    """``substeps`` of the simulators: None (the plant's exact flow if it has one, else RK4) or 1..MAX_SUBSTEPS."""
    return None if value is None else check_int("substeps", value, 1, MAX_SUBSTEPS)


def _fmt(x) -> str:
    return f"{x:g}"


#: Longest ``repr`` of a value shown as it is in a message; a longer one is described by its size.
_MAX_SHOWN = 60


def _magnitude(value) -> str:
    """A short description of a number that may lie beyond the float range (``a rational of about 1e-400``)."""
    if isinstance(value, numbers.Integral):
        n = abs(int(value))  # str() of an int above 4300 digits raises: count them by the logarithm
        return f"an integer of {len(str(n)) if n.bit_length() < 4000 else int(math.log10(n)) + 1} digits"
    if isinstance(value, numbers.Rational) and value != 0:
        num, den = abs(int(value.numerator)), int(value.denominator)
        exponent = round(math.log10(num) - math.log10(den))
        return f"a rational of about {'-' if value < 0 else ''}1e{exponent}"
    return describe(value)


def describe_number(value) -> str:
    """``repr(value)``, or its size when that is long (a huge integer or a finely specified rational).

    Examples
    --------
    >>> from fractions import Fraction
    >>> describe_number(-1.5), describe_number(10**100), describe_number(Fraction(1, 10**400))
    ('-1.5', 'an integer of 101 digits', 'a rational of about 1e-400')
    """
    try:
        text = repr(value)
    except ValueError:  # an integer part beyond Python's 4300-digit conversion limit
        return _magnitude(value)
    return text if len(text) <= _MAX_SHOWN else _magnitude(value)


def check_real(name: str, value, unit: str = "", *, positive: bool = False, nonnegative: bool = False,
               within: tuple | None = None, reason: str = "") -> float:
    """``value`` as a finite ``float``, optionally positive, non-negative or within a closed range.

    Parameters
    ----------
    name : str
        The argument's name for the message.
    value : real number
        The value to check: an int, float, NumPy scalar or any other
        :class:`numbers.Real` such as a :class:`~fractions.Fraction` (``bool``
        is refused).
    unit : str
        Its SI unit, for the message.
    positive, nonnegative : bool
        Require ``> 0`` or ``>= 0``.
    within : (lo, hi), optional
        Require ``lo <= value <= hi``: a plausibility range.
    reason : str
        Why the range is what it is (shown in the message).

    Returns
    -------
    float
    """
    in_unit = f" in {unit}" if unit else ""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ParameterTypeError(f"{name}: expected a number{in_unit}, got {describe(value)}")
    try:
        out = float(value)
    except OverflowError:  # a huge Python int or Fraction
        raise ParameterError(f"{name}: expected a finite number{in_unit} (within the float range), got "
                             f"{_magnitude(value)}") from None
    if not math.isfinite(out):
        raise ParameterError(f"{name}: expected a finite number{in_unit}, got {describe_number(value)}")
    if positive and not out > 0:
        raise ParameterError(f"{name}: expected a positive number{in_unit}, got {describe_number(value)}")
    if nonnegative and not out >= 0:
        raise ParameterError(f"{name}: expected a non-negative number{in_unit}, got {describe_number(value)}")
    if within is not None:
        lo, hi = within
        if not lo <= out <= hi:
            why = f" ({reason})" if reason else ""
            raise ParameterError(f"{name}: expected a number in [{_fmt(lo)}, {_fmt(hi)}]{' ' + unit if unit else ''}"
                                 f"{why}, got {out:g}")
    return out


def check_vector(name: str, value, n: int | None, unit: str = "", **kwargs) -> tuple:
    """A sequence of ``n`` numbers (any length if ``n`` is None), each checked by :func:`check_real`."""
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__"):
        what = "numbers" if n is None else f"{n} numbers"
        raise ParameterTypeError(f"{name}: expected a list of {what}{' in ' + unit if unit else ''}, "
                                 f"got {describe(value)}")
    items = list(value)
    if n is not None and len(items) != n:
        raise ParameterError(f"{name}: expected a list of {n} numbers{' in ' + unit if unit else ''}, "
                             f"got {len(items)}")
    return tuple(check_real(f"{name}[{i}]", v, unit, **kwargs) for i, v in enumerate(items))


def check_name(name: str, value) -> str:
    """A name that may reach file names and generated code: :data:`NAME_PATTERN`."""
    if not isinstance(value, str):
        raise ParameterTypeError(f"{name}: expected a string, got {describe(value)}")
    if not NAME_PATTERN.fullmatch(value):
        raise ParameterError(f"{name}: expected 1 to 64 letters, digits, '_', '.' or '-', starting with a letter "
                             f"or digit, got {describe(value)}")
    return value


def check_text(name: str, value, max_length: int = MAX_TEXT) -> str:
    """Free text (one paragraph): printable characters only, at most ``max_length``."""
    if not isinstance(value, str):
        raise ParameterTypeError(f"{name}: expected a string, got {describe(value)}")
    if len(value) > max_length:
        raise ParameterError(f"{name}: expected at most {max_length} characters, got {len(value)}")
    bad = next((c for c in value if not c.isprintable()), None)
    if bad is not None:
        raise ParameterError(f"{name}: expected printable text on one line, got the character {bad!r}")
    return value
