"""The data of a PIL run: the ``fd-example 1`` output protocol, parsed, and two runs compared.

Output protocol ``fd-example 1`` (every example program follows it, see
``example/main.c``):

* comment lines start with ``#``; the first line is ``# fd-example 1`` and a line
  ``# columns: NAME[UNIT] ...`` names the data columns before the first data line;
* a data line holds one number per column: ``k`` (sample), ``t[s]``, the plant state,
  the actuator commands, the error norm; doubles are printed with ``%.17g`` and
  ``fd_real`` values with ``%.9g`` when it is ``float``, so every value round-trips;
* the last line of a complete run is ``summary NAME=VALUE ...`` (``samples``,
  ``final_error``, ``max_error``, ``saturated``, ``singular``).

Comparison bounds (QEMU against the host build of the same precision, on every
column whose unit is ``m``, at every printed sample):

* double: :data:`DOUBLE_POSITION_TOL_M` = 1e-9 m;
* float: what the float build itself deviates from the double build of the same design
  (the host runs of both, every printed sample), and at least half the float spacing at
  the run's largest coordinate (:func:`position_tolerance`). Both builds do the same IEEE
  single-precision operations in the same order (``-ffp-contract=off`` on both sides;
  x86-64 evaluates float in float); only libm differs: newlib's ``sinf``/``cosf`` differ
  from glibc's by one unit in the last place on about one argument in ten. Such a
  difference is a rounding of the float computation like any other, so QEMU's float build is
  held to the same distance from the double build as the host's float build; the two float
  builds then differ by at most twice that distance (:data:`FLOAT_BUILDS_FACTOR`, the
  triangle inequality). Once the bound was that distance alone, which the planar VTOL's
  relative-degree-4 loop with an integrator exceeded (1.01e-5 m against 8.1e-6 m): two float
  builds need not sit on the same side of the double one.
  A loop that saturates or integrates amplifies roundings (the ``default`` design's PID
  loop saturates for its first 4.4 s): there the float-vs-double difference is about two
  float spacings, not half of one. Without the double run the bound is the half spacing
  alone (stricter). Measured per plant in ``benchmarks/README.md`` (bench_pil.py).

Examples
--------
>>> from flatdesign.export.pil.protocol import parse_output
>>> out = parse_output("# fd-example 1\\n# columns: k t[s] x[m]\\n0 0 1.5\\n"
...                    "summary samples=1 final_error=0.25\\n")
>>> out.columns, out.units, out.summary["samples"]
(('k', 't', 'x'), ('', 's', 'm'), 1.0)
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from flatdesign.errors import ExportError, ParameterError, ParameterTypeError, describe

__all__ = ["PROTOCOL", "DOUBLE_POSITION_TOL_M", "FLOAT_POSITION_SPACINGS", "FLOAT_BUILDS_FACTOR", "ExampleOutput", "Comparison",
           "parse_output", "position_tolerance", "compare"]

PROTOCOL = "fd-example 1"
#: QEMU against host, double precision, every ``[m]`` column.
DOUBLE_POSITION_TOL_M = 1e-9
#: QEMU against host, float: this many float spacings at the run's largest coordinate.
FLOAT_POSITION_SPACINGS = 0.5
#: Two float builds, each within the float build's distance from the double build, differ by at most this times it.
FLOAT_BUILDS_FACTOR = 2.0


_COLUMN = re.compile(r"^([A-Za-z_]\w*)(?:\[([^\]\s]*)\])?$")
_FIELD = re.compile(r"^([A-Za-z_]\w*)=(\S+)$")


@dataclass(frozen=True, eq=False)
class ExampleOutput:
    """A parsed ``fd-example 1`` run: ``data[i, j]`` is column ``j`` of the ``i``-th data line."""

    columns: tuple
    units: tuple
    data: np.ndarray
    summary: dict
    comments: tuple = ()

    def column(self, name: str) -> np.ndarray:
        """The values of column ``name``."""
        if name not in self.columns:
            raise ParameterError(f"name: expected one of {', '.join(self.columns)}, got {describe(name)}")
        return self.data[:, self.columns.index(name)]

    @property
    def length_columns(self) -> tuple:
        """Indices of the columns in metres (positions and the error norm)."""
        return tuple(j for j, unit in enumerate(self.units) if unit == "m")


def parse_output(text: str, source: str = "output") -> ExampleOutput:
    """Parse the output of an example program (protocol ``fd-example 1``).

    Raises
    ------
    ExportError
        Naming ``source`` and the line, if the text does not follow the protocol.
    """
    if not isinstance(text, str):
        raise ParameterTypeError(f"text: expected str, got {describe(text)}")
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines or lines[0].strip() != f"# {PROTOCOL}":
        raise ExportError(f"{source}: line 1: expected '# {PROTOCOL}', got {describe(lines[0] if lines else '')}")
    columns = units = None
    rows, comments, summary = [], [], None
    for number, line in enumerate(lines, start=1):
        if summary is not None:
            raise ExportError(f"{source}: line {number}: nothing may follow the summary line")
        if line.startswith("#"):
            comments.append(line[1:].strip())
            if line.startswith("# columns:"):
                names = line.split(":", 1)[1].split()
                parsed = [_COLUMN.match(name) for name in names]
                if not names or not all(parsed) or columns is not None:
                    raise ExportError(f"{source}: line {number}: bad or repeated columns line")
                columns = tuple(m.group(1) for m in parsed)
                units = tuple(m.group(2) or "" for m in parsed)
            continue
        if line.startswith("summary"):
            fields = [_FIELD.match(item) for item in line.split()[1:]]
            if not all(fields):
                raise ExportError(f"{source}: line {number}: expected 'summary NAME=VALUE ...'")
            try:
                summary = {m.group(1): float(m.group(2)) for m in fields}
            except ValueError as exc:
                raise ExportError(f"{source}: line {number}: a summary value is not a number") from exc
            continue
        if columns is None:
            raise ExportError(f"{source}: line {number}: data line before the '# columns:' line")
        values = line.split()
        if len(values) != len(columns):
            raise ExportError(f"{source}: line {number}: expected {len(columns)} values, got {len(values)}")
        try:
            rows.append([float(v) for v in values])
        except ValueError as exc:
            raise ExportError(f"{source}: line {number}: a value is not a number") from exc
    if summary is None:
        raise ExportError(f"{source}: no summary line (the run did not complete)")
    data = np.array(rows, dtype=float).reshape(len(rows), len(columns or ()))
    return ExampleOutput(columns or (), units or (), data, summary, tuple(comments))


# --------------------------------------------------------------------------- comparison

@dataclass(frozen=True)
class Comparison:
    """Differences between a PIL run and the host run of the same program."""

    samples: int
    max_abs_difference: dict     # column -> max |pil - host|
    max_length_difference_m: float
    tolerance_m: float

    @property
    def within_tolerance(self) -> bool:
        return self.max_length_difference_m <= self.tolerance_m


def position_tolerance(host: ExampleOutput, use_float: bool, double_host: ExampleOutput | None = None) -> float:
    """The bound on ``|pil - host|`` in the ``[m]`` columns (see the module docstring).

    ``double_host`` is the host run of the double-precision export of the same design
    (float only): the bound is then at least :data:`FLOAT_BUILDS_FACTOR` times its largest difference from ``host``.

    Examples
    --------
    >>> out = parse_output("# fd-example 1\\n# columns: k x[m]\\n0 1.2\\nsummary samples=1\\n")
    >>> position_tolerance(out, use_float=False)
    1e-09
    >>> print(f"{position_tolerance(out, use_float=True):.3g}")
    5.96e-08
    >>> dbl = parse_output("# fd-example 1\\n# columns: k x[m]\\n0 1.2000002\\nsummary samples=1\\n")
    >>> print(f"{position_tolerance(out, use_float=True, double_host=dbl):.3g}")
    4e-07
    """
    if not use_float:
        return DOUBLE_POSITION_TOL_M
    cols = host.length_columns
    if not cols or host.data.shape[0] == 0:
        raise ExportError("host output: no data line with a column in metres to set the float bound")
    scale = float(np.max(np.abs(host.data[:, cols])))
    bound = FLOAT_POSITION_SPACINGS * float(np.spacing(np.float32(scale)))
    if double_host is not None:
        bound = max(bound, FLOAT_BUILDS_FACTOR * compare(host, double_host, math.inf).max_length_difference_m)
    return bound


def compare(pil: ExampleOutput, host: ExampleOutput, tolerance_m: float) -> Comparison:
    """Compare two runs sample by sample (same columns, same samples ``k``)."""
    if pil.columns != host.columns or pil.units != host.units:
        raise ExportError(f"pil and host outputs have different columns: {pil.columns} vs {host.columns}")
    if pil.data.shape != host.data.shape or not np.array_equal(pil.data[:, :1], host.data[:, :1]):
        raise ExportError(f"pil and host outputs have different samples: {pil.data.shape[0]} vs "
                          f"{host.data.shape[0]} data lines")
    if pil.summary.get("samples") != host.summary.get("samples"):
        raise ExportError("pil and host summaries report different sample counts")
    diff = np.abs(pil.data - host.data)
    diff[np.isnan(diff)] = np.inf
    per_column = {name: float(diff[:, j].max(initial=0.0)) for j, name in enumerate(pil.columns)}
    cols = pil.length_columns
    worst = float(diff[:, cols].max(initial=0.0)) if cols else math.inf
    return Comparison(int(pil.data.shape[0]), per_column, worst, float(tolerance_m))
