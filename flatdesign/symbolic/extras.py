"""Typed plant extensions: what a plant may add to the generic stages (:class:`PlantExtras`).

A :class:`~flatdesign.symbolic.plant.PlantModel` carries one :class:`PlantExtras`
(``PlantModel(..., extras=PlantExtras(...))``). Every field is optional: a stage
that reads one does its generic work where it is ``None``. A misspelt field
fails at construction (:func:`named_fields_only`), and every value is
checked in ``__post_init__``: a wrong one raises
:class:`~flatdesign.errors.PlantTypeError` or
:class:`~flatdesign.errors.PlantDescriptionError` naming the field, what was
expected and what was given.

Examples
--------
>>> extras = PlantExtras(flat_speed_bound=lambda values: values["speed_max"])
>>> extras.flat_speed_bound({"speed_max": 2.0}), extras.c_api is None
(2.0, True)
>>> PlantExtras(flat_speed_bound=2.0)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
flatdesign.errors.PlantTypeError: PlantExtras.flat_speed_bound: expected a callable ..., got 2.0 (float)
>>> PlantExtras(flat_sped_bound=len)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
flatdesign.errors.PlantTypeError: PlantExtras: expected fields among (...), got 'flat_sped_bound' (did you mean ...?)
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

from flatdesign.errors import PlantDescriptionError, PlantTypeError, describe

__all__ = ["PlantExtras", "REPORTED_KEYS", "named_fields_only"]

#: The keys of :attr:`PlantExtras.reported`, each a text.
REPORTED_KEYS = ("source", "max_error_m", "settling_time_s", "steady_state_mean_error_m")

# The callable fields and the signature each error message states.
_SIGNATURES = {
    "article_checks": "(Derivation) -> sequence of checks with to_dict()",
    "c_api": "(CApiContext) -> {'declarations': str, 'definitions': str}",
    "flat_speed_bound": "(values: dict of str to float) -> float",
    "analytic_min_time": "(Design) -> dict or None",
}


def named_fields_only(cls):
    """Class decorator: a dataclass whose constructor names a wrong argument with a flatdesign error.

    The generated ``__init__`` raises a bare ``TypeError`` for an unknown
    keyword, too many positional arguments or a missing required field; the
    wrapped one raises :class:`~flatdesign.errors.PlantTypeError` instead
    (still a ``TypeError``), in the form ``Class: expected ..., got ...``, with
    the closest field name for a misspelt one. Its signature
    (:func:`inspect.signature`) stays the generated one's, and
    :func:`dataclasses.replace` goes through it too.
    """
    generated = cls.__init__
    fields = [f for f in dataclasses.fields(cls) if f.init]
    names = tuple(f.name for f in fields)
    positional = tuple(f.name for f in fields if not f.kw_only)
    required = tuple(f.name for f in fields
                     if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)
    where = cls.__name__

    @functools.wraps(generated)
    def __init__(self, *args, **kwargs):
        for key in kwargs:
            if key not in names:
                close = difflib.get_close_matches(key, names, 1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise PlantTypeError(f"{where}: expected fields among ({', '.join(names)}), got {key!r}{hint}")
        if len(args) > len(positional):
            allowed = f"at most {len(positional)} ({', '.join(positional)})" if positional else "none"
            raise PlantTypeError(f"{where}: expected fields by name (field=value), by position {allowed}, "
                                 f"got {len(args)} by position")
        given = set(positional[:len(args)])
        twice = [key for key in kwargs if key in given]
        if twice:
            raise PlantTypeError(f"{where}: expected each field once, got {twice[0]!r} by position and by name")
        missing = [key for key in required if key not in given and key not in kwargs]
        if missing:
            raise PlantTypeError(f"{where}: expected the fields ({', '.join(required)}), got none for "
                                 f"{', '.join(missing)}")
        generated(self, *args, **kwargs)

    cls.__init__ = __init__
    return cls


def _frozen_reported(value) -> Mapping:
    where = "PlantExtras.reported"
    if not isinstance(value, Mapping):
        raise PlantTypeError(f"{where}: expected a mapping with the keys {REPORTED_KEYS}, got {describe(value)}")
    if set(value) != set(REPORTED_KEYS):
        missing = [k for k in REPORTED_KEYS if k not in value]
        extra = sorted(map(str, set(value) - set(REPORTED_KEYS)))
        raise PlantDescriptionError(f"{where}: expected exactly the keys {REPORTED_KEYS}, got "
                                    f"{len(missing)} missing {tuple(missing)} and {len(extra)} unknown {tuple(extra)}")
    for key in REPORTED_KEYS:
        if not isinstance(value[key], str):
            raise PlantTypeError(f"{where}[{key!r}]: expected a text (str), got {describe(value[key])}")
    return MappingProxyType({key: value[key] for key in REPORTED_KEYS})


def _frozen_tables(value) -> Mapping:
    where = "PlantExtras.legacy_tables"
    if not isinstance(value, Mapping):
        raise PlantTypeError(f"{where}: expected a mapping {{table: (parameter keys...)}}, got {describe(value)}")
    out = {}
    for table, keys in value.items():
        if not isinstance(table, str) or not table.isidentifier():
            raise PlantTypeError(f"{where}: expected identifiers as table names, got {describe(table)}")
        if isinstance(keys, (str, bytes, Mapping, set, frozenset)) or not hasattr(keys, "__iter__"):
            raise PlantTypeError(f"{where}[{table!r}]: expected a tuple of parameter keys, got {describe(keys)}")
        keys = tuple(keys)
        if not keys:
            raise PlantDescriptionError(f"{where}[{table!r}]: expected at least one parameter key, got none")
        for key in keys:
            if not isinstance(key, str) or not key.isidentifier():
                raise PlantTypeError(f"{where}[{table!r}]: expected identifiers as parameter keys, got {describe(key)}")
        if len(set(keys)) != len(keys):
            raise PlantDescriptionError(f"{where}[{table!r}]: expected distinct parameter keys, got {keys}")
        out[table] = keys
    return MappingProxyType(out)


@named_fields_only
@dataclass(frozen=True, eq=False, kw_only=True)
class PlantExtras:
    """Optional plant-specific extensions of the generic stages, each a named, typed field.

    Parameters
    ----------
    article_checks : callable, optional
        ``(Derivation) -> sequence of checks``: the plant's comparison of its
        source publication's formulas with the derivation, printed by
        ``flatdesign derive`` and the reports
        (:func:`flatdesign.report.derivation.derivation_summary`). Each check
        has ``to_dict() -> {"name", "equation", "holds_on", "fails_on", "note"}``.
    reported : mapping of str to str, optional
        What the plant's source publication reports for its own run, as text:
        exactly the keys ``"source"``, ``"max_error_m"``, ``"settling_time_s"``
        and ``"steady_state_mean_error_m"`` (:data:`REPORTED_KEYS`); a row of
        the report's overview (:mod:`flatdesign.report.index_page`). Kept
        read-only.
    c_api : callable, optional
        ``(CApiContext) -> {"declarations": str, "definitions": str}``: the
        plant's own C API in an export, on top of the generic one
        (:class:`flatdesign.export.c_api.CApiContext`); either key may be left
        out.
    flat_speed_bound : callable, optional
        ``(values: dict of str to float) -> float``: the largest speed
        ``|y'|`` of the flat output the plant can reach, from its parameter
        values by TOML key; the plausibility check's speed bound
        (:attr:`flatdesign.simulation.design.Design.flat_speed_bound`).
        Without it the design's ``controller.speed_bound`` is used, else a
        multiple of the reference's peak speed.
    analytic_min_time : callable, optional
        ``(Design) -> dict or None``: the plant's analytic minimum catch-up
        time for ``flatdesign bound`` (:mod:`flatdesign.simulation.min_time`):
        ``{"min_time_s", "lower_bound_s", "exact"}`` and optionally ``"note"``
        and ``"path"`` (``[(actuators, duration), ...]``, a start for the
        optimizer); ``None`` where no analytic solution applies to the design.
    legacy_tables : mapping of str to tuple of str, optional
        ``{table: (parameter keys...)}``: older design-file tables the plant
        claims in place of ``[plant]`` (:func:`flatdesign.simulation.design.design_from_dict`),
        each with the parameter keys it must hold. Kept read-only, the keys as tuples;
        :class:`~flatdesign.symbolic.plant.PlantModel` checks that they are its parameters.

    Raises
    ------
    flatdesign.errors.PlantTypeError
        A field name that does not exist (the message gives the closest one),
        a field given by position (every field is keyword-only), or a field of
        the wrong type (a callable field that is not callable, a table that is
        not a mapping, a text that is not a ``str``).
    flatdesign.errors.PlantDescriptionError
        A table of the wrong shape (missing or unknown keys, an empty or
        repeated list of parameter keys).
    """

    article_checks: Callable | None = None
    reported: Mapping | None = None
    c_api: Callable | None = None
    flat_speed_bound: Callable | None = None
    analytic_min_time: Callable | None = None
    legacy_tables: Mapping | None = None

    def __post_init__(self):
        for name, signature in _SIGNATURES.items():
            value = getattr(self, name)
            if value is not None and not callable(value):
                raise PlantTypeError(f"PlantExtras.{name}: expected a callable {signature}, got {describe(value)}")
        if self.reported is not None:
            object.__setattr__(self, "reported", _frozen_reported(self.reported))
        if self.legacy_tables is not None:
            object.__setattr__(self, "legacy_tables", _frozen_tables(self.legacy_tables))
