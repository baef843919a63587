"""The spreads of a sweep, all generated from one table: :data:`flatdesign.limits.SWEEP_SPREADS`.

Each row of the table (a :class:`~flatdesign.limits.Spread`) becomes

* a field of :class:`SweepSpreads`, a design file's ``[sweep]`` table
  (``None``: unset), and a key the loader accepts there;
* a field of :class:`SweepSpec`, what a sweep randomizes, with the row's
  default; both check their values with :func:`check_spread` (the row's
  range) and :func:`check_sizes` (one number per plant state, or one or one
  per flat-output channel);
* a flag of ``flatdesign sweep`` (:func:`add_spread_arguments`,
  :func:`flag_of`, :func:`from_flag`, :func:`to_flag`);
* where the row names a ``job_field``, a ``double`` of the batch kernel's C
  struct ``fd_job``, whose two sides, the C declaration
  (:func:`job_declaration`) and the ctypes structure (:func:`job_structure`),
  come from one list of fields (:func:`job_fields`).

The classes are built when this module is first imported, from the table as
it is then, so a new spread is one row there (``tests/test_sweep_spec.py``
adds one and follows it to every place above). This module is light: it
imports nothing heavier than NumPy (``flatdesign sweep --help`` builds its
flags here).

Examples
--------
>>> SweepSpec(heading_offset_rad=0.2).parameter_mismatch
0.1
>>> flag_of("parameter_mismatch"), from_flag("disturbance_std", [0.1])
('--parameter-mismatch', 0.1)
>>> "double mismatch;" in job_declaration()
True
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from flatdesign.errors import DesignFileError, ParameterError
from flatdesign.limits import SWEEP_SPREADS
from flatdesign.validation import check_real, check_vector

__all__ = ["SPREADS", "SweepSpreads", "SweepSpec", "check_spread", "check_sizes", "add_spread_arguments", "flag_of",
           "from_flag", "to_flag", "job_fields", "job_declaration", "job_structure", "job_spreads"]

#: The table's rows by key, in its order.
SPREADS = {row.key: row for row in SWEEP_SPREADS}
_SIZES = ("one", "per_state", "per_channel")
_TYPES = {"one": "float", "per_state": "tuple", "per_channel": "float or tuple"}
for _row in SWEEP_SPREADS:
    if _row.size not in _SIZES or not _row.flag.startswith("--"):
        raise ValueError(f"SWEEP_SPREADS: {_row.key}: expected a size in {_SIZES} and a flag --..., got "
                         f"{_row.size!r} and {_row.flag!r}")


# --------------------------------------------------------------------------- checks

def check_spread(key: str, value, name: str | None = None):
    """One validated spread of a sweep: a number (or, for a spread of several values, numbers) within its row's range.

    Examples
    --------
    >>> check_spread("heading_offset_rad", 0.2)
    0.2
    >>> check_spread("heading_offset_rad", 30.0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flatdesign.errors.ParameterError: sweep.heading_offset_rad: expected a number in [0, 3.14159] rad (...), got 30
    """
    name = name or f"sweep.{key}"
    row = SPREADS.get(key)
    if row is None:
        raise DesignFileError(f"{name}: unknown spread (allowed: {', '.join(SPREADS)})")
    if row.size != "one" and not isinstance(value, (int, float, np.integer, np.floating)):
        return check_vector(name, value, None, row.unit, within=row.within, reason=row.reason)
    return check_real(name, value, row.unit, within=row.within, reason=row.reason)


def check_sizes(values: dict, states: tuple, channels: int, prefix: str = "", hint=None) -> None:
    """The spreads ``values`` (key -> value) fit the plant: ``states`` (names) and ``channels`` (flat outputs).

    A ``per_state`` spread has one number per plant state; a ``per_channel``
    spread one number, or one per channel. ``prefix`` starts the name in a
    message (``"sweep."``), ``hint(row)`` ends it (where the value came from).
    """
    for key, value in values.items():
        row = SPREADS[key]
        if value is None or row.size == "one":
            continue
        got = len(value) if isinstance(value, tuple) else 1
        if row.size == "per_state" and (got != len(states) or not isinstance(value, tuple)):
            want = f"{len(states)} values, one per plant state ({', '.join(states)})"
        elif row.size == "per_channel" and got not in (1, channels):
            want = f"1 or {channels} values (one per flat-output channel)"
        else:
            continue
        raise ParameterError(f"{prefix}{key}: expected {want}, got {got}{hint(row) if hint else ''}")


# --------------------------------------------------------------------------- the two classes

def _parameters(default) -> str:
    """The numpydoc ``Parameters`` entries of the table's fields, ``default(row)`` their default."""
    out = []
    for row in SWEEP_SPREADS:
        value = default(row)
        low, high = row.within
        unit = f" {row.unit}" if row.unit else ""
        if value is not None:
            then = f"default {value!r}"
        elif row.default is None:
            then = f"``None``: {row.unset}"
        else:
            then = "``None``: the sweep's default"
        text = row.help[0].upper() + row.help[1:]
        out.append(f"    {row.key} : {_TYPES[row.size]}{' or None' if value is None else ''}\n"
                   f"        {text}; within [{low:g}, {high:g}]{unit}; {then}.")
    return "\n".join(out)


def _table_fields(default):
    """A class decorator: one field per row of the table, ``default(row)`` its default, then a frozen dataclass.

    The class's docstring gets its ``Parameters`` from the rows (``{parameters}`` in it).
    """
    def build(cls):
        cls.__annotations__ = {row.key: _TYPES[row.size].replace(" or ", " | ")
                               + (" | None" if default(row) is None else "") for row in SWEEP_SPREADS}
        for row in SWEEP_SPREADS:
            setattr(cls, row.key, default(row))
        cls.__doc__ = cls.__doc__.replace("{parameters}", _parameters(default).lstrip())
        return dataclass(frozen=True)(cls)
    return build


def _checked(obj, name) -> None:
    for key in SPREADS:
        value = getattr(obj, key)
        if value is not None:
            object.__setattr__(obj, key, check_spread(key, value, name(key)))


@_table_fields(lambda row: None)
class SweepSpreads:
    """The design's ``[sweep]`` table: the random spreads of its Monte Carlo sweeps (``None``: the sweep's default).

    Each value is checked by :func:`check_spread`, and its size against the
    plant by :class:`~flatdesign.simulation.design.Design`
    (:func:`check_sizes`). The sweep (:class:`SweepSpec`) takes these over
    its defaults, and ``flatdesign sweep``'s flags over these.

    Parameters
    ----------
    {parameters}
    """

    def __post_init__(self):
        _checked(self, lambda key: None)

    def given(self) -> dict:
        """The spreads the table sets (key -> value)."""
        return {k: getattr(self, k) for k in SPREADS if getattr(self, k) is not None}


@_table_fields(lambda row: row.default)
class SweepSpec:
    """What a sweep randomizes, and how much: one field per row of :data:`~flatdesign.limits.SWEEP_SPREADS`.

    Every value is checked by :func:`check_spread` (its row's range).

    Parameters
    ----------
    {parameters}

    Raises
    ------
    flatdesign.errors.ParameterError
        A spread outside its plausible range, named ``spec.<field>``.

    Examples
    --------
    >>> SweepSpec(heading_offset_rad=0.2).parameter_mismatch
    0.1
    """

    def __post_init__(self):
        _checked(self, lambda key: f"spec.{key}")

    @classmethod
    def from_design(cls, design, **overrides) -> SweepSpec:
        """The spreads of ``design``'s ``[sweep]`` table over the defaults, and ``overrides`` (not ``None``) over those.

        Examples
        --------
        >>> from flatdesign.simulation.design import load_design
        >>> SweepSpec.from_design(load_design("default"), heading_offset_rad=0.1).heading_offset_rad
        0.1
        """
        values = dict(design.sweep.given()) if getattr(design, "sweep", None) is not None else {}
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)


# --------------------------------------------------------------------------- flatdesign sweep's flags

def add_spread_arguments(group) -> None:
    """Add one option per spread to the argparse ``group`` (``dest``: the key; a list for a spread of several values)."""
    for row in SWEEP_SPREADS:
        group.add_argument(row.flag, dest=row.key, type=float, nargs=None if row.size == "one" else "+",
                           default=None, metavar=row.metavar, help=row.help.replace("%", "%%"))


def flag_of(key: str) -> str:
    """The flag of spread ``key`` (``--position-offset``)."""
    return SPREADS[key].flag


def from_flag(key: str, value):
    """A spread's value as argparse gives it (a list for a spread of several values) -> as :class:`SweepSpec` takes it.

    One number of a ``per_channel`` spread is that number; the numbers of a ``per_state`` one a tuple.
    """
    if isinstance(value, list):
        return value[0] if len(value) == 1 and SPREADS[key].size == "per_channel" else tuple(value)
    return value


def to_flag(key: str, value):
    """A spread's value as a sweep's ``spec`` records it (JSON) -> as argparse would give it."""
    if isinstance(value, list):
        return list(value)
    return [value] if SPREADS[key].size != "one" else value


# --------------------------------------------------------------------------- the kernel's job struct

#: Fields of the batch kernel's job struct ``fd_job`` before the spreads and after them:
#: ``(name, C type, array length or None, comment)``. The spreads with a ``job_field`` stand in between.
_JOB_BEFORE = (("samples", "long", None, "K"), ("sample_time", "double", None, "Ts (s)"),
               ("tolerance", "double", None, "settling tolerance (m)"), ("seed", "uint64_t", None, "master seed"))
_JOB_AFTER = (
    ("x0", "const double *", None, "FD_NX nominal plant state"),
    ("state0", "const double *", None, "FD_NS initial controller state"),
    ("plant0", "const double *", None, "FD_NP nominal plant parameters"),
    ("flat", "const long *", None, "FD_NM indices of the flat output in x"),
    ("angles", "const long *", None, "FD_NANG indices of the angles in x"),
    ("physical", "const long *", None, "FD_NPHYS indices of the physical parameters in the plant vector"),
    ("noise_on", "int", None, "measurement noise drawn"),
    ("noise_std", "const double *", None, "FD_NX"),
    ("dist_mode", "int", None, "0: dist_table (K x FD_NM), 1: white Gaussian, 2: filtered Gaussian"),
    ("dist_std", "const double *", None, "FD_NM"),
    ("dist_table", "const double *", None, "K x FD_NM, or NULL"),
    ("fb", "double", 3, "Butterworth b"),
    ("fa", "double", 3, "Butterworth a"),
    ("fl", "double", 4, "Cholesky factor of its stationary state"),
    ("fsd", "double", None, "sqrt(variance)"),
    ("limit_low", "const double *", None, "FD_NA, each actuator's lower bound"),
    ("limit_high", "const double *", None, "FD_NA, each actuator's upper bound"),
    ("ref", "const double *", None, "K x FD_NR"),
)


def job_fields() -> tuple:
    """``(name, C type, array length or None, comment)`` of each field of ``fd_job``, in order.

    Examples
    --------
    >>> [f[0] for f in job_fields()][3:7]
    ['seed', 'position_offset', 'heading_offset', 'mismatch']
    """
    spreads = tuple((row.job_field, "double", None, f"{row.key} ({row.flag})")
                    for row in SWEEP_SPREADS if row.job_field)
    return _JOB_BEFORE + spreads + _JOB_AFTER


def job_declaration() -> str:
    """The C declaration of ``fd_job`` (the kernel's ``kernel_c/batch_loop.c`` reads it; :func:`job_structure` fills it).

    Examples
    --------
    >>> print(job_declaration().splitlines()[2])
      long samples;  /* K */
    """
    lines = ["/* The job of a batch: generated from flatdesign.simulation.sweeps.spec.job_fields, as its ctypes side. */",
             "typedef struct {"]
    for name, ctype, length, comment in job_fields():
        space = "" if ctype.endswith("*") else " "
        lines.append(f"  {ctype}{space}{name}{f'[{length}]' if length else ''};  /* {comment} */")
    return "\n".join(lines + ["} fd_job;", ""])


def job_spreads(spec: SweepSpec) -> dict:
    """The spreads ``spec`` hands the kernel in its job struct: job field -> value.

    Examples
    --------
    >>> job_spreads(SweepSpec())
    {'position_offset': 0.3, 'heading_offset': 0.5, 'mismatch': 0.1}
    """
    return {row.job_field: float(getattr(spec, row.key)) for row in SWEEP_SPREADS if row.job_field}


@functools.cache
def job_structure() -> type:
    """The ctypes ``Structure`` of ``fd_job``, field by field as :func:`job_declaration`.

    Examples
    --------
    >>> job_structure()(mismatch=0.1).mismatch
    0.1
    """
    import ctypes  # light for --help: only the C job struct
    types = {"long": ctypes.c_long, "int": ctypes.c_int, "double": ctypes.c_double, "uint64_t": ctypes.c_uint64,
             "const double *": ctypes.POINTER(ctypes.c_double), "const long *": ctypes.POINTER(ctypes.c_long)}
    fields = [(name, types[ctype] * length if length else types[ctype]) for name, ctype, length, _ in job_fields()]
    return type("fd_job", (ctypes.Structure,), {"_fields_": fields, "__doc__": "``fd_job`` (job_declaration)."})
