"""The design file's ``[reference]`` table: ``type = "..."`` names a class, its keys are the class's fields.

A new reference type is one module of this package plus one line in :data:`REFERENCE_TYPES`.
"""

from __future__ import annotations

import dataclasses

from flatdesign.errors import DesignFileError, describe
from flatdesign.simulation.references.base import Reference
from flatdesign.simulation.references.composite import Composite
from flatdesign.simulation.references.line import Line
from flatdesign.simulation.references.periodic import Circle, Lemniscate
from flatdesign.simulation.references.rest_to_rest import RestToRest
from flatdesign.simulation.references.splines import Spline, Waypoints

__all__ = ["REFERENCE_TYPES", "reference_keys", "reference_from_table"]


#: Reference types of design files: ``[reference] type = "..."`` -> class; its keys are the class's fields.
REFERENCE_TYPES = {"circle": Circle, "lemniscate": Lemniscate, "line": Line, "waypoints": Waypoints,
                   "spline": Spline, "composite": Composite, "rest_to_rest": RestToRest}


def reference_keys(kind: str) -> tuple:
    """The keys of ``[reference]`` for ``type = kind`` (its dataclass fields)."""
    return tuple(f.name for f in dataclasses.fields(REFERENCE_TYPES[kind]))


def reference_from_table(table: dict, where: str = "reference") -> Reference:
    """Build a reference from a design file's ``[reference]`` table (``type`` plus the type's keys).

    Parameters
    ----------
    table : dict
        ``type`` (one of :data:`REFERENCE_TYPES`, default ``"circle"``) and
        that type's keys (:func:`reference_keys`), in SI units; a missing key
        takes the type's default.
    where : str
        Key path that prefixes error messages.

    Returns
    -------
    Reference
        An instance of the type's class (:class:`Circle`, :class:`Line`, ...).

    Raises
    ------
    flatdesign.errors.DesignFileError
        Not a table, an unknown type or an unknown key (the allowed keys are listed).
    flatdesign.errors.ParameterError
        A value the type's class refuses, named by its key.

    Examples
    --------
    >>> reference_from_table({"type": "line", "speed": 0.2}).speed
    0.2
    """
    if not isinstance(table, dict):
        raise DesignFileError(f"{where}: expected a table, got {describe(table)}")
    kind = table.get("type", "circle")
    if kind not in REFERENCE_TYPES:
        raise DesignFileError(f"{where}.type: expected one of {tuple(REFERENCE_TYPES)}, got {describe(kind)}")
    allowed = set(reference_keys(kind))
    for key in table:
        if key != "type" and key not in allowed:
            raise DesignFileError(f"{where}.{key}: unknown key for type {kind!r} "
                                  f"(allowed: {', '.join(sorted(allowed | {'type'}))})")
    return REFERENCE_TYPES[kind](**{k: v for k, v in table.items() if k != "type"})
