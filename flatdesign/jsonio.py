"""JSON in and out, strictly: the one JSON helper of the package.

* :func:`json_ready` turns NumPy scalars into Python ones and non-finite
  floats into ``None``, so the output is standard JSON;
* :func:`dumps` writes standard JSON only (``allow_nan=False``: a NaN that
  reached it is a bug, raised as ``ValueError``);
* :func:`loads` reads JSON a user supplies (e.g. a part file of
  ``sweep --chunk``): no ``NaN``/``Infinity`` literals and no number that
  overflows to infinity (``1e400``), no key twice in one object, at most
  :data:`~flatdesign.files.MAX_NESTING` levels of objects and arrays, and
  integers within Python's conversion limit (4300 digits). The size cap is
  the reader's (:func:`flatdesign.files.read_text`).

Examples
--------
>>> import math
>>> dumps(json_ready({"a": math.nan, "b": [1.5]}))
'{"a": null, "b": [1.5]}'
>>> loads('{"a": NaN}', "part")
Traceback (most recent call last):
...
flatdesign.errors.ParameterError: part: expected finite numbers, got the literal NaN (not standard JSON)
>>> loads('{"a": 1, "a": 2}', "part")
Traceback (most recent call last):
...
flatdesign.errors.ParameterError: part: expected each key once per object, got 'a' twice
"""

from __future__ import annotations

import json
import math

import numpy as np

from flatdesign.errors import ParameterError
from flatdesign.files import MAX_NESTING, nesting_depth

__all__ = ["json_ready", "dumps", "loads"]


def json_ready(value):
    """Replace non-finite floats by ``None`` (recursively) so ``json.dumps`` writes valid JSON.

    NumPy booleans, integers and floats become their Python types; tuples become lists.

    Examples
    --------
    >>> import numpy as np
    >>> json_ready({"x": (np.float64(1.0), float("inf")), "ok": np.bool_(True)})
    {'x': [1.0, None], 'ok': True}
    """
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def dumps(value, indent=None) -> str:
    """``json.dumps(value, allow_nan=False, indent=indent)``: standard JSON or a ``ValueError``."""
    return json.dumps(value, indent=indent, allow_nan=False)


class _Refused(Exception):
    """Raised inside the decoder's hooks; not a ValueError, so it is told apart from a syntax error."""


def _constant(name):
    raise _Refused(f"expected finite numbers, got the literal {name} (not standard JSON)")


def _float(text):
    value = float(text)
    if not math.isfinite(value):
        raise _Refused(f"expected finite numbers, got {text[:40]} (beyond the range of a float)")
    return value


def _object(pairs):
    out = {}
    for key, value in pairs:
        if key in out:
            raise _Refused(f"expected each key once per object, got {key[:60]!r} twice")
        out[key] = value
    return out


def loads(text: str, what: str, error=ParameterError, max_depth: int = MAX_NESTING):
    """Parse user-supplied JSON strictly (see the module docstring); every failure is one ``error``.

    Parameters
    ----------
    text : str
    what : str
        Names the input in messages (e.g. ``"merge: part3.json"``).
    error : type
        Exception class raised on failure.
    max_depth : int
        Most levels of objects and arrays allowed.

    Examples
    --------
    >>> loads('{"runs": [1, 2.5, null]}', "part")
    {'runs': [1, 2.5, None]}
    >>> loads("[" * 40 + "]" * 40, "part")
    Traceback (most recent call last):
    ...
    flatdesign.errors.ParameterError: part: expected objects and arrays nested at most 32 deep, got deeper nesting
    """
    if not isinstance(text, str):
        raise error(f"{what}: expected JSON text, got {type(text).__name__}")
    deeper = error(f"{what}: expected objects and arrays nested at most {max_depth} deep, got deeper nesting")
    try:
        value = json.loads(text, parse_constant=_constant, parse_float=_float, object_pairs_hook=_object)
    except _Refused as exc:
        raise error(f"{what}: {exc}") from None
    except RecursionError:
        raise deeper from None
    except json.JSONDecodeError as exc:
        raise error(f"{what}: expected JSON, got invalid JSON ({exc})") from None
    except ValueError as exc:  # an integer beyond the int max str digits limit
        raise error(f"{what}: expected JSON numbers Python can convert, got {str(exc).split(';')[0]}") from None
    if nesting_depth(value) > max_depth:
        raise deeper
    return value
