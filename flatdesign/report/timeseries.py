"""The time series of one run as a table, written to CSV or NPZ (``flatdesign simulate --save FILE``).

Columns, for any plant (names from its description, units from
:mod:`flatdesign.report.units`):

* ``t`` (s);
* the plant state (for a wheeled robot, e.g. ``p_x, p_y, theta``);
* the reference jet, derivative-major as the controller reads it:
  ``ref_<y>`` then ``ref_<y>_d1`` ... ``ref_<y>_d<r>`` for each flat-output
  component ``y`` (``<y>_d<k>`` is its ``k``-th derivative);
* the actuator commands, held from ``t`` to the next sample;
* the prolongation states, ``prolongation_<z>`` for each (the controller's integrated inputs:
  e.g. a speed, a force, a chain's acceleration), none for a plant without prolongations;
* the flags ``saturated``, ``singular`` (the controller's) and ``rejected``
  (the sample was refused as bad input), 0 or 1.

CSV: one header row ``name [unit]`` (``[1]`` for the flags), then one row
per sample, every number with 17 significant digits so that it reads back
exactly. NPZ: arrays ``t``, ``state``, ``ref``, ``actuators``, ``prolongation``, ``flags``
(bool) and, for each group, ``<group>_names`` and ``<group>_units``; plus
``design`` and ``plant``. No pickles: ``numpy.load(path)`` reads it with its
default ``allow_pickle=False``. Either file is written atomically (a
temporary file beside it, then a rename), so a reader never sees half of one.

Examples
--------
>>> import dataclasses, pathlib, tempfile
>>> from flatdesign.simulation.design import load_design
>>> from flatdesign.simulation.simulator import simulate
>>> d = dataclasses.replace(load_design("default"), duration=1.0)
>>> ts = time_series(simulate(d), d)
>>> ts.columns[:4], ts.units[:4]
(('t', 'p_x', 'p_y', 'theta'), ('s', 'm', 'm', 'rad'))
>>> path = write_time_series(pathlib.Path(tempfile.mkdtemp()) / "run.csv", ts)
>>> bool((read_time_series(path).values == ts.values).all())
True
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flatdesign import files
from flatdesign.errors import OutputPathError, ParameterError
from flatdesign.files import write_bytes_atomic, write_text_atomic
from flatdesign.report.units import (
    actuator_units,
    derivative_unit,
    flat_output_units,
    prolongation_units,
    state_units,
)

__all__ = ["TIME_SERIES_FORMATS", "FLAG_NAMES", "TimeSeries", "time_series", "time_series_format",
           "write_time_series", "read_time_series", "TIME_SERIES_MAX_BYTES"]

#: File formats of ``--save``, by file-name extension.
TIME_SERIES_FORMATS = ("csv", "npz")
#: The flag columns, in order: the controller's two flags, then the rejection of bad input.
FLAG_NAMES = ("saturated", "singular", "rejected")
#: Largest time-series file :func:`read_time_series` reads (a run's memory is bounded at 1 GiB too).
TIME_SERIES_MAX_BYTES = 1 << 30
_GROUPS = ("state", "ref", "actuators", "prolongation", "monitored", "flags")
#: The CSV's prefix of a prolongation column: what tells it from an actuator when the file is read back.
PROLONGATION_PREFIX = "prolongation_"
#: The CSV's prefix of a monitored limit's column (``limit_<expression>``).
MONITORED_PREFIX = "limit_"
_HEADER = re.compile(r"(?P<name>[^\[\]]+?) \[(?P<unit>[^\[\]]*)\]")


@dataclass(frozen=True, eq=False)
class TimeSeries:
    """A run's signals as named columns with units; ``values`` (N, columns), flags as 0.0 / 1.0.

    ``groups`` maps ``state``, ``ref``, ``actuators``, ``prolongation``,
    ``monitored`` and ``flags`` to their column slices (``t`` is column 0).
    """

    design: str
    plant: str
    columns: tuple
    units: tuple
    values: np.ndarray
    groups: dict

    def __post_init__(self):
        if len(set(self.columns)) != len(self.columns):
            raise ParameterError(f"columns: expected distinct names, got {self.columns}")
        if self.values.ndim != 2 or self.values.shape[1] != len(self.columns) or len(self.units) != len(self.columns):
            raise ParameterError(f"values: expected shape (N, {len(self.columns)}) with one unit per column, "
                                 f"got {self.values.shape} and {len(self.units)} units")

    def column(self, name: str) -> np.ndarray:
        """One column by name."""
        try:
            return self.values[:, self.columns.index(name)]
        except ValueError:
            raise ParameterError(f"column: expected one of {', '.join(self.columns)}, got {name!r}") from None

    def group(self, name: str) -> np.ndarray:
        """The columns of a group (``state``, ``ref``, ``actuators``, ``prolongation``, ``monitored``, ``flags``), (N, k)."""
        if name not in self.groups:
            raise ParameterError(f"group: expected one of {', '.join(_GROUPS)}, got {name!r}")
        return self.values[:, self.groups[name]]


def _slices(sizes) -> dict:
    out, k = {}, 1
    for name, n in zip(_GROUPS, sizes):
        out[name] = slice(k, k + n)
        k += n
    return out


def time_series(result, design) -> TimeSeries:
    """The columns of ``result`` (a :class:`~flatdesign.simulation.simulator.SimulationResult` of ``design``).

    Parameters
    ----------
    result : flatdesign.simulation.simulator.SimulationResult
        A run.
    design : flatdesign.simulation.design.Design
        The design it ran: its name, and its plant's names and units.

    Returns
    -------
    TimeSeries
        Columns ``t``, the plant state, the reference jet (``ref_<y>``,
        ``ref_<y>_d<j>``), the actuator commands, the prolongation states
        (``prolongation_<z>``), the monitored limits' quantities (``limit_<expression>``) and the
        flags :data:`FLAG_NAMES`, each with its SI unit.

    Examples
    --------
    >>> import dataclasses
    >>> from flatdesign.simulation.design import load_design
    >>> from flatdesign.simulation.simulator import simulate
    >>> design = dataclasses.replace(load_design("default"), duration=1.0)
    >>> ts = time_series(simulate(design), design)
    >>> ts.values.shape, ts.columns[:4], ts.units[:4]
    ((101, 16), ('t', 'p_x', 'p_y', 'theta'), ('s', 'm', 'm', 'rad'))
    """

    model = design.model
    names = result.names
    flat = tuple(names["flat_output"])
    m = len(flat)
    r = result.ref.shape[1] // m - 1
    ref_names = [f"ref_{y}" if j == 0 else f"ref_{y}_d{j}" for j in range(r + 1) for y in flat]
    ref_units = [derivative_unit(u, j) for j in range(r + 1) for u in flat_output_units(model)]
    zeta = tuple(PROLONGATION_PREFIX + z for z in names["prolongation"])
    limits = tuple(MONITORED_PREFIX + name for name in names.get("monitored", ()))
    columns = ("t",) + tuple(names["state"]) + tuple(ref_names) + tuple(names["actuators"]) + zeta + limits \
        + FLAG_NAMES
    units = ("s",) + state_units(model) + tuple(ref_units) + actuator_units(model) + prolongation_units(model) \
        + model.monitored_units() + ("1",) * len(FLAG_NAMES)
    flags = np.column_stack([result.flags[:, 0], result.flags[:, 1], result.rejected]).astype(float)
    prolongation = np.asarray(result.prolongation, dtype=float).reshape(result.t.size, len(zeta))
    monitored = (np.zeros((result.t.size, 0)) if result.monitored is None
                 else np.asarray(result.monitored, dtype=float).reshape(result.t.size, len(limits)))
    values = np.column_stack([result.t, result.state, result.ref, result.actuators, prolongation, monitored,
                              flags]).astype(float)
    sizes = (result.state.shape[1], result.ref.shape[1], result.actuators.shape[1], len(zeta), len(limits),
             len(FLAG_NAMES))
    return TimeSeries(design.name, model.name, columns, units, values, _slices(sizes))


def time_series_format(path) -> str:
    """``"csv"`` or ``"npz"`` from ``path``'s extension (any case); else :class:`~flatdesign.errors.OutputPathError`.

    Examples
    --------
    >>> time_series_format("run.NPZ")
    'npz'
    >>> time_series_format("run.txt")
    Traceback (most recent call last):
    ...
    flatdesign.errors.OutputPathError: save: run.txt: expected a file name ending in .csv or .npz, got '.txt'
    """
    suffix = Path(path).suffix
    fmt = suffix.lower().lstrip(".")
    if fmt not in TIME_SERIES_FORMATS:
        raise OutputPathError(f"save: {path}: expected a file name ending in "
                              f"{' or '.join('.' + f for f in TIME_SERIES_FORMATS)}, got {suffix or 'no extension'!r}")
    return fmt


def _csv_text(ts: TimeSeries) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([f"{c} [{u}]" for c, u in zip(ts.columns, ts.units)])
    flag_cols = set(range(ts.groups["flags"].start, ts.groups["flags"].stop))
    formats = ["%d" if k in flag_cols else "%.17g" for k in range(len(ts.columns))]
    np.savetxt(buf, ts.values, fmt=formats, delimiter=",")
    return buf.getvalue()


def _npz_bytes(ts: TimeSeries) -> bytes:
    arrays = {"t": ts.values[:, 0], "design": np.array(ts.design), "plant": np.array(ts.plant)}
    for name in _GROUPS:
        sl = ts.groups[name]
        values = ts.values[:, sl]
        arrays[name] = values.astype(bool) if name == "flags" else values
        arrays[f"{name}_names"] = np.array(ts.columns[sl])
        arrays[f"{name}_units"] = np.array(ts.units[sl])
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def write_time_series(path, ts: TimeSeries) -> Path:
    """Write ``ts`` to ``path`` as CSV or NPZ (by its extension), atomically; return the path."""

    if time_series_format(path) == "csv":
        return write_text_atomic(path, _csv_text(ts), "save", OutputPathError)
    return write_bytes_atomic(path, _npz_bytes(ts), "save", OutputPathError)


def _read_csv(path) -> TimeSeries:

    text = files.read_text(path, "time series", TIME_SERIES_MAX_BYTES)
    head, _, body = text.partition("\n")
    columns, units = [], []
    for cell in next(csv.reader([head])):
        match = _HEADER.fullmatch(cell)
        if match is None:
            raise ParameterError(f"time series: {path}: expected header cells 'name [unit]', got {cell[:40]!r}")
        columns.append(match["name"])
        units.append(match["unit"])
    values = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2) if body.strip() else np.zeros((0, len(columns)))
    # the groups by position: state columns, then the ref_ ones, the actuators, the prolongation_ ones,
    # the limit_ ones, the flags
    middle = columns[1:len(columns) - len(FLAG_NAMES)]
    refs = [k for k, c in enumerate(middle) if c.startswith("ref_")]
    first, last = (refs[0], refs[-1] + 1) if refs else (len(middle), len(middle))
    n_zeta = sum(1 for c in middle[last:] if c.startswith(PROLONGATION_PREFIX))
    n_limits = sum(1 for c in middle[last:] if c.startswith(MONITORED_PREFIX))
    sizes = (first, last - first, len(middle) - last - n_zeta - n_limits, n_zeta, n_limits, len(FLAG_NAMES))
    return TimeSeries("", "", tuple(columns), tuple(units), values, _slices(sizes))


def _read_npz(path) -> TimeSeries:
    with np.load(path) as f:
        # a file written before monitored limits existed has no such group: it had none
        groups = [name for name in _GROUPS if name in f]
        parts = [f[name].astype(float).reshape(f["t"].size, -1) if name in f else np.zeros((f["t"].size, 0))
                 for name in _GROUPS]
        columns = ("t",) + tuple(c for name in groups for c in f[f"{name}_names"].tolist())
        units = ("s",) + tuple(u for name in groups for u in f[f"{name}_units"].tolist())
        values = np.column_stack([f["t"]] + parts)
        return TimeSeries(str(f["design"]), str(f["plant"]), columns, units, values,
                          _slices(p.shape[1] for p in parts))


def read_time_series(path) -> TimeSeries:
    """Read a file :func:`write_time_series` wrote (CSV or NPZ, by extension).

    A CSV file does not record the design and plant names: they come back
    empty (the NPZ file keeps them). NPZ files are read without pickles.

    Parameters
    ----------
    path : path-like
        A ``.csv`` or ``.npz`` file (any case).

    Returns
    -------
    TimeSeries

    Raises
    ------
    flatdesign.errors.OutputPathError
        Another extension.
    flatdesign.errors.ParameterError
        A CSV header that is not ``name [unit]`` cells, or a file beyond
        :data:`TIME_SERIES_MAX_BYTES`.

    Examples
    --------
    >>> import dataclasses, pathlib, tempfile
    >>> from flatdesign.simulation.design import load_design
    >>> from flatdesign.simulation.simulator import simulate
    >>> design = dataclasses.replace(load_design("default"), duration=1.0)
    >>> ts = time_series(simulate(design), design)
    >>> path = write_time_series(pathlib.Path(tempfile.mkdtemp()) / "run.csv", ts)
    >>> back = read_time_series(path)
    >>> back.columns == ts.columns, bool((back.values == ts.values).all()), back.design
    (True, True, '')
    """
    return _read_csv(path) if time_series_format(path) == "csv" else _read_npz(path)
