"""Per-run records of a sweep, column by column, in memory or in a file on disk, and their statistics.

A sweep's records are a table with one row per run and one column per
number (run index, seeds, the random draws, the metrics of
:func:`flatdesign.simulation.metrics.tracking_metrics`): :func:`record_layout`
names the columns, :func:`batch_columns` takes them from the kernel's output
and :func:`record_dicts` gives them back as the dicts of a part file.
:class:`RecordStore`
keeps the columns in memory (a Python caller's sweep) or in a *records
file* (the CLI's, ``--records`` / ``--resume``), so that a million runs cost
a few bytes of memory per run and per column read, not a Python object per
run. Statistics (:func:`summary_of_columns`, :func:`summarize`) are exact:
the median and 95th percentile of each metric are :func:`numpy.percentile`
(linear interpolation) of the column's finite values, read one column at a
time.

Records file layout (little-endian, version :data:`RECORDS_VERSION`): the
line ``FLATDESIGN-SWEEP-RECORDS``, a JSON header (sweep identity, spec,
columns) padded to :data:`HEADER_BYTES`, then each column as one
contiguous block (aligned to 4096 bytes) of ``slots`` values. A batch of
runs is written column by column with ``pwrite``, its row checksums
(:func:`row_checksums`) next and its ``done`` flags last, so a run counts
as finished only once every number of it is on disk: an interrupted or
killed sweep leaves a file that ``--resume`` continues, re-running any row
whose checksum does not match (a torn write). The checksums are keyed by
the whole header (:func:`header_key`: fingerprint, seed, runs, slots), so
another sweep's rows under this header never count as this sweep's runs: a
file none of whose finished rows belongs to its header is refused.

Examples
--------
>>> import numpy as np
>>> store = RecordStore.memory({"index": ("<i8", 1), "x": ("<f8", 2)}, first=10, slots=3)
>>> store.write(1, {"index": np.array([11]), "x": np.array([[0.5, 1.5]])})
>>> store.done_count(), store.column("x").tolist()
(1, [[0.5, 1.5]])
"""

from __future__ import annotations

import hashlib
import json
import os
import stat

import numpy as np

from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.errors import OutputPathError, ParameterError
from flatdesign.simulation.metrics import METRIC_NAMES, SCALAR_METRICS

#: Metrics summarized by median and 95th percentile (the booleans are counted instead).
STAT_METRICS = SCALAR_METRICS
#: Keys every per-run record of a chunk file must have (what :func:`summarize` reads).
RECORD_KEYS = ("index",) + STAT_METRICS + ("settled", "actuator_limit_respected")
#: Metrics that may be null in a run that did not diverge: the steady-state mean of a run that
#: never settled has no sample to average. In a diverged run every metric may be null.
NULLABLE_METRICS = ("steady_state_mean_error_m",)
#: Metrics that are shares of the run, in [0, 1].
FRACTION_METRICS = ("saturated_fraction",)

__all__ = ["RecordStore", "RECORDS_VERSION", "HEADER_BYTES", "row_checksums", "header_key", "percentiles",
           "NULLABLE_METRICS", "FRACTION_METRICS", "STAT_METRICS", "RECORD_KEYS", "read_header", "looks_like_records",
           "check_new_records", "record_layout", "batch_columns", "record_dicts", "summary_of_columns", "summarize"]

RECORDS_VERSION = 2
_MAGIC = b"FLATDESIGN-SWEEP-RECORDS\n"
#: Bytes reserved for the magic line and the JSON header (the spec and the column list fit with room).
HEADER_BYTES = 65536
_ALIGN = 4096
#: Rows read at once when a column is scanned (bounded memory whatever the file's size).
_BLOCK_ROWS = 1 << 16
_FNV_OFFSET, _FNV_PRIME = np.uint64(0xCBF29CE484222325), np.uint64(0x100000001B3)


def _words(values) -> np.ndarray:
    """Each row of ``values`` (1-D or 2-D) as 64-bit words."""
    arr = np.ascontiguousarray(values)
    if arr.dtype.itemsize == 8:
        words = arr.view(np.uint64)
    else:
        words = arr.astype(np.uint64)
    # an explicit width: a plant without physical parameters has a column of width 0
    return words.reshape(arr.shape[0], int(np.prod(arr.shape[1:], dtype=np.int64)))


def header_key(header: dict) -> int:
    """A 64-bit key of ``header`` (its canonical JSON's SHA-256), which :func:`row_checksums` hashes first."""
    text = json.dumps(header, sort_keys=True, separators=(",", ":"), default=str)
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")


def row_checksums(columns: dict, key: int = 0) -> np.ndarray:
    """FNV-1a-style 64-bit hash of each row over ``key`` then ``columns`` (name -> array), in sorted name order.

    It tells a complete row from a torn one (or an edited one, if nobody
    recomputed the hash), and, keyed by :func:`header_key`, a row of this
    header's sweep from another sweep's; it is not a signature.
    """
    n = len(next(iter(columns.values())))
    h = np.full(n, _FNV_OFFSET, dtype=np.uint64)
    with np.errstate(over="ignore"):
        h = (h ^ np.uint64(key)) * _FNV_PRIME
        for name in sorted(columns):
            for word in _words(columns[name]).T:
                h = (h ^ word) * _FNV_PRIME
    h = h ^ (h >> np.uint64(29))
    return h | np.uint64(1)  # never 0: an unwritten (zero) row never matches


def percentiles(values, qs=(50, 95)) -> list:
    """``numpy.percentile`` of the finite ``values`` at ``qs``, or ``None`` each if there are none."""
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    if not arr.size:
        return [None] * len(qs)
    return [float(v) for v in np.percentile(arr, qs)]


class RecordStore:
    """Columns of per-run records for slots ``0..slots-1`` (run ``first + slot``), in memory or in a file.

    Build with :meth:`memory`, :meth:`create` or :meth:`open`. Writes take
    whole columns of a batch of consecutive slots; ``done`` marks the slots
    written. Not thread-safe: the sweep writes from one thread.
    """

    def __init__(self, layout, first, slots, header=None, path=None, fd=None, offsets=None):
        self.layout = {k: (np.dtype(v[0]).str, int(v[1])) for k, v in layout.items()}
        self.first, self.slots = int(first), int(slots)
        self.header = dict(header or {})
        self._key = header_key(self.header)
        self.path, self._fd, self._offsets = path, fd, offsets
        self._mem = None
        if fd is None:
            self._mem = {k: np.zeros((self.slots, w) if w != 1 else self.slots, dtype=dt)
                         for k, (dt, w) in self._all_columns().items()}

    def _all_columns(self) -> dict:
        return dict(self.layout, check=("<u8", 1), done=("u1", 1))

    # ------------------------------------------------------------------ construction

    @classmethod
    def memory(cls, layout, first, slots, header=None) -> RecordStore:
        """A store in memory (a Python caller's sweep; lost with the process)."""
        return cls(layout, first, slots, header)

    @classmethod
    def create(cls, path, layout, first, slots, header) -> RecordStore:
        """A new records file at ``path`` (refused if something exists there: resume it instead)."""
        cols = dict(layout, check=("<u8", 1), done=("u1", 1))
        offsets, pos = {}, HEADER_BYTES
        for name, (dt, w) in cols.items():
            offsets[name] = pos
            pos += -(-(slots * w * np.dtype(dt).itemsize) // _ALIGN) * _ALIGN
        head = dict(header, format="flatdesign sweep records", version=RECORDS_VERSION, first=int(first),
                    slots=int(slots),
                    columns=[[k, np.dtype(dt).str, int(w), offsets[k]] for k, (dt, w) in cols.items()])
        text = _MAGIC + json.dumps(head, allow_nan=False).encode() + b"\n"
        head = json.loads(text[len(_MAGIC):])  # as open() will read it back, so the rows' key is the same
        if len(text) > HEADER_BYTES:
            raise ParameterError(f"records: expected a header within {HEADER_BYTES} bytes, got {len(text)}")
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o600)
        except FileExistsError:
            raise _existing(path) from None
        except OSError as exc:
            raise ParameterError(f"records: cannot create {path} ({exc.strerror})") from None
        try:
            os.ftruncate(fd, pos)  # sparse: unwritten slots cost no disk
            os.pwrite(fd, text.ljust(HEADER_BYTES, b" "), 0)
        except OSError as exc:
            os.close(fd)
            raise ParameterError(f"records: cannot write {path} ({exc.strerror})") from None
        return cls(layout, first, slots, head, path, fd, offsets)

    @classmethod
    def open(cls, path, layout) -> RecordStore:
        """An existing records file, to resume; its header and columns are checked (``layout`` expected)."""
        where = f"resume: {path}"
        fd, st, head = _open_header(path, os.O_RDWR)
        try:
            cols = dict(layout, check=("<u8", 1), done=("u1", 1))
            want = [[k, np.dtype(dt).str, int(w)] for k, (dt, w) in cols.items()]
            got = head.get("columns")
            slots, first = head.get("slots"), head.get("first")
            if not (isinstance(got, list) and all(isinstance(c, list) and len(c) == 4 for c in got)
                    and [c[:3] for c in got] == want):
                raise ParameterError(f"{where}: expected the columns of this design's records, got others "
                                     "(another plant, or another flatdesign version)")
            if not (_is_int(slots) and _is_int(first) and 0 < slots <= 10**8 and 0 <= first):
                raise ParameterError(f"{where}: expected a valid slot range in its header, got first={first!r}, "
                                     f"slots={slots!r}")
            offsets = {c[0]: c[3] for c in got}
            if not all(_is_int(v) and v >= HEADER_BYTES for v in offsets.values()):
                raise ParameterError(f"{where}: expected column offsets after the header, got others")
            end = max(offsets[k] + slots * w * np.dtype(dt).itemsize for k, (dt, w) in cols.items())
            if st.st_size < end:
                raise ParameterError(f"{where}: expected {end} bytes of columns, got a file of {st.st_size} "
                                     "bytes (truncated?)")
        except BaseException:
            os.close(fd)
            raise
        return cls(layout, first, slots, head, path, fd, offsets)

    def close(self) -> None:
        """Close the file (a memory store stays readable)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = -1

    # ------------------------------------------------------------------ writing and reading

    def write(self, slot: int, columns: dict) -> None:
        """Write a batch of consecutive slots from ``slot``: every layout column (arrays of the batch's rows)."""
        n = len(columns["index"])
        if not 0 <= slot <= self.slots - n:
            raise ParameterError(f"slot: expected a batch within 0..{self.slots - 1}, got {slot}..{slot + n - 1}")
        # each column as (n, w), or (n,) for one value: a zero-width column (no physical parameters) keeps its n rows
        columns = {k: np.ascontiguousarray(columns[k], dtype=dt).reshape((n, w) if w != 1 else n)
                   for k, (dt, w) in self.layout.items()}
        columns.update(check=row_checksums(columns, self._key), done=np.ones(n, dtype=np.uint8))
        for name, (dt, w) in self._all_columns().items():  # check, then done, last
            data = columns[name]
            if self._mem is not None:
                self._mem[name][slot:slot + n] = data
            else:
                size = np.dtype(dt).itemsize * w
                view = memoryview(data.reshape(-1).view(np.uint8))
                pos = self._offsets[name] + slot * size
                try:
                    while len(view):  # pwrite may write less than asked
                        written = os.pwrite(self._fd, view, pos)
                        view, pos = view[written:], pos + written
                except OSError as exc:  # a full disk: this batch's rows stay not done, the others are kept
                    raise OutputPathError(f"records: cannot write {self.path} ({exc.strerror or exc})") from None

    def _read(self, name, lo, hi) -> np.ndarray:
        dt, w = self._all_columns()[name]
        if self._mem is not None:
            return self._mem[name][lo:hi]
        size = np.dtype(dt).itemsize * w
        data = os.pread(self._fd, (hi - lo) * size, self._offsets[name] + lo * size)
        arr = np.frombuffer(data, dtype=dt)
        return arr.reshape(hi - lo, w) if w != 1 else arr  # w = 0: a plant without physical parameters

    def column(self, name, only_done: bool = True) -> np.ndarray:
        """One column (of the finished runs, in slot order), read in blocks: memory of that column only."""
        parts = []
        for lo in range(0, self.slots, _BLOCK_ROWS):
            hi = min(self.slots, lo + _BLOCK_ROWS)
            values = self._read(name, lo, hi)
            parts.append(values[self._read("done", lo, hi) == 1] if only_done else values)
        return np.concatenate(parts) if parts else np.zeros(0)

    def done_mask(self) -> np.ndarray:
        """Slots whose record is complete: ``done`` set and the checksum matching the row."""
        out = np.zeros(self.slots, dtype=bool)
        for lo in range(0, self.slots, _BLOCK_ROWS):
            hi = min(self.slots, lo + _BLOCK_ROWS)
            done = self._read("done", lo, hi) == 1
            if done.any():
                rows = {k: self._read(k, lo, hi) for k in self.layout}
                done &= row_checksums(rows, self._key) == self._read("check", lo, hi)
            out[lo:hi] = done
        return out

    def check_rows_belong(self) -> None:
        """Refuse a file whose rows marked done are all another header's (stops at the first row of this one).

        A torn row among this sweep's rows is only run again (see
        :meth:`done_mask`); rows of which not one has this header's key are
        another sweep's, and reporting them under this header would be wrong.
        """
        flagged = 0
        for lo in range(0, self.slots, _BLOCK_ROWS):
            hi = min(self.slots, lo + _BLOCK_ROWS)
            done = self._read("done", lo, hi) == 1
            if done.any():
                rows = {k: self._read(k, lo, hi) for k in self.layout}
                if (done & (row_checksums(rows, self._key) == self._read("check", lo, hi))).any():
                    return
                flagged += int(done.sum())
        if flagged:
            raise ParameterError(f"resume: {self.path}: expected finished rows of the sweep its header names, got "
                                 f"{flagged} rows none of which belongs to it (another sweep's rows, or an edited "
                                 "header): remove it and run the sweep again")

    def done_count(self) -> int:
        return int(self.done_mask().sum())

    def flagged_but_invalid(self) -> int:
        """Rows marked done whose checksum does not match (torn or edited): they are run again."""
        flagged = sum(int((self._read("done", lo, min(self.slots, lo + _BLOCK_ROWS)) == 1).sum())
                      for lo in range(0, self.slots, _BLOCK_ROWS))
        return flagged - self.done_count()

    def clear(self, mask) -> None:
        """Mark the slots of ``mask`` as not done (before they are run again)."""
        for slot in np.flatnonzero(mask):
            if self._mem is not None:
                self._mem["done"][slot] = 0
            else:
                os.pwrite(self._fd, b"\0", self._offsets["done"] + int(slot))


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _existing(path) -> ParameterError:
    return ParameterError(f"records: expected a new file, got an existing {path} (continue it with --resume {path}, "
                          "or remove it)")


def looks_like_records(path) -> bool:
    """True when ``path`` is a regular file that starts like a records file (for a helpful message only)."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except (OSError, TypeError, ValueError):
        return False
    try:
        return stat.S_ISREG(os.fstat(fd).st_mode) and os.pread(fd, len(_MAGIC), 0) == _MAGIC
    except OSError:
        return False
    finally:
        os.close(fd)


def check_new_records(path) -> None:
    """Fail now, not after the sweep's set-up, if a records file cannot be created at ``path`` because one exists.

    Examples
    --------
    >>> check_new_records("/")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flatdesign.errors.ParameterError: records: expected a new file, got an existing / ...
    """
    if os.path.lexists(path):
        raise _existing(path)


def _open_header(path, mode):
    """``(fd, stat, header)`` of a records file; one-line errors for anything else."""
    where = f"resume: {path}"
    try:
        fd = os.open(path, mode | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise ParameterError(f"{where}: expected a records file written by 'sweep --records', got no such "
                             "file") from None
    except OSError as exc:
        if os.path.islink(path):  # O_NOFOLLOW's ELOOP
            raise ParameterError(f"{where}: expected a regular file, got a symbolic link (not followed; give the "
                                 "link's target instead)") from None
        raise ParameterError(f"{where}: cannot open it ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ParameterError(f"{where}: expected a regular file, got something else")
        text = os.pread(fd, HEADER_BYTES, 0)
        if not text.startswith(_MAGIC):
            raise ParameterError(f"{where}: expected a records file written by 'sweep --records', got other "
                                 "content")
        try:
            head = json.loads(text[len(_MAGIC):].split(b"\n", 1)[0])
        except (ValueError, RecursionError):
            raise ParameterError(f"{where}: expected its JSON header, got a damaged one") from None
        if not isinstance(head, dict) or head.get("version") != RECORDS_VERSION:
            got = head.get("version") if isinstance(head, dict) else "none"
            older = " (an earlier flatdesign's, whose rows are not tied to their header: run the sweep again)" \
                if _is_int(got) and 0 < got < RECORDS_VERSION else ""
            raise ParameterError(f"{where}: expected records of format version {RECORDS_VERSION}, got {got}{older}")
    except BaseException:
        os.close(fd)
        raise
    return fd, st, head


def read_header(path) -> dict:
    """The JSON header of the records file ``path`` (sweep identity and spec), checked for its format only.

    Examples
    --------
    >>> read_header("/no/such/records")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flatdesign.errors.ParameterError: resume: /no/such/records: expected a records file ... got no such file
    """
    fd, _, head = _open_header(path, os.O_RDONLY)
    os.close(fd)
    return head


# --------------------------------------------------------------------------- a run's record

def record_layout(job) -> dict:
    """Columns of a sweep's records (name -> (dtype, width)): identity, seeds, outcome bits, the kernel's numbers."""
    layout = {"index": ("<i8", 1), "noise_seed": ("<i8", 1), "disturbance_seed": ("<i8", 1), "bits": ("u1", 1)}
    layout.update({name: ("<f8", width) for name, width in job.fields})
    return layout


def batch_columns(job, out) -> dict:
    """A :class:`~flatdesign.simulation.fast_kernel.BatchOutput` as record columns."""
    cols = {"index": out.ints[:, 0], "noise_seed": out.ints[:, 1], "disturbance_seed": out.ints[:, 2],
            "bits": out.ints[:, 3].astype(np.uint8)}
    pos = 0
    for name, width in job.fields:
        cols[name] = out.values[:, pos:pos + width] if width != 1 else out.values[:, pos]  # width 0: no parameters
        pos += width
    return cols


_BITS = {"diverged": 1, "settled": 2, "actuator_limit_respected": 4}
_LISTS = ("initial_state", "max_error_per_channel_m", "peak_actuators")


def record_dicts(store, physical_keys, limits, rows=None, monitored=()) -> list:
    """The store's finished records (or those at positions ``rows`` among them) as a part file's dicts.

    ``monitored``: ``(name, low, high)`` of each monitored limit (the kernel's ``monitored_*`` columns).
    """
    cols = {k: store.column(k) if rows is None else store.column(k)[rows] for k in store.layout}
    n = len(cols["index"])
    as_rows = {k: (v.reshape(n, v.size // max(n, 1)) if k in _LISTS or k == "plant" else v).tolist()
               for k, v in cols.items()}
    # per actuator its limit, or [low, high] for an asymmetric range (ActuatorRanges.as_json)
    limits = [[float(x) for x in v] if isinstance(v, (list, tuple)) else float(v) for v in limits]
    extremes = _monitored_columns(cols, n, monitored)
    out = []
    for i in range(n):
        bits = as_rows["bits"][i]
        rec = {"index": as_rows["index"][i], "initial_state": as_rows["initial_state"][i],
               "plant": dict(zip(physical_keys, as_rows["plant"][i])), "noise_seed": as_rows["noise_seed"][i],
               "disturbance_seed": as_rows["disturbance_seed"][i], "diverged": bool(bits & 1)}
        for key in METRIC_NAMES:
            if key in _BITS:
                rec[key] = bool(bits & _BITS[key])
            elif key == "actuator_limits":
                rec[key] = [list(v) if isinstance(v, list) else v for v in limits]
            else:
                rec[key] = as_rows[key][i]
        rec["limits_respected"] = rec["actuator_limit_respected"]  # the kernel's bit 4 covers every limit
        rec["monitored_limits"] = _monitored_records(extremes, i, monitored, rec["diverged"])
        out.append(rec)
    return out


def _monitored_columns(cols, n, monitored):
    """``(least, largest, fraction, first violation)``, each ``(n, k)``, of the kernel's monitored columns; or None."""
    if not monitored:
        return None
    least, most, first = (np.asarray(cols[k]).reshape(n, -1) for k in
                          ("monitored_min", "monitored_max", "monitored_first_violation_s"))
    ranges = ActuatorRanges(tuple(low for _, low, _ in monitored), tuple(high for _, _, high in monitored))
    return least, most, ranges.fraction_of_extremes(least, most), first


def _monitored_records(extremes, i, monitored, diverged) -> list:
    """Run ``i``'s ``monitored_limits`` metric (:func:`~flatdesign.simulation.metrics.monitored_limit_metrics`)."""
    if extremes is None:
        return []
    least, most, fraction, first = (column[i] for column in extremes)
    return [{"name": name, "range": [low, high], "min": float(least[j]), "max": float(most[j]),
             "fraction": float(fraction[j]), "respected": not diverged and bool(np.isnan(first[j])),
             "first_violation_s": None if np.isnan(first[j]) else float(first[j])}
            for j, (name, low, high) in enumerate(monitored)]


def summary_of_columns(n, metric_column, bits, monitored_names=(), monitored_violated=None) -> dict:
    """The statistics of :func:`summarize`, from columns (``metric_column(name)`` -> values, ``bits``).

    ``monitored_violated`` (n, k) bool: which runs left each monitored limit (named ``monitored_names``).
    ``limit_violations`` counts the runs outside any limit, actuator or monitored
    (``actuator_limit_violations`` is that count under its name before monitored limits, kept for one
    release); ``monitored_limit_violations`` gives per monitored limit the runs that left it.
    """
    bits = np.asarray(bits, dtype=np.uint8)
    metrics = {}
    for m in STAT_METRICS:
        median, p95 = percentiles(metric_column(m))
        metrics[m] = {"median": median, "p95": p95}
    violated = np.zeros((int(n), len(monitored_names)), bool) if monitored_violated is None else monitored_violated
    outside = int(np.count_nonzero((bits & 4) == 0))
    return {"runs": int(n), "metrics": metrics,
            "failed_to_settle": int(np.count_nonzero((bits & 2) == 0)),
            "diverged": int(np.count_nonzero(bits & 1)),
            "limit_violations": outside, "actuator_limit_violations": outside,
            "monitored_limit_violations": {name: int(np.count_nonzero(violated[:, j]))
                                           for j, name in enumerate(monitored_names)}}


def summarize(records, allow_empty: bool = False) -> dict:
    """Median and 95th percentile of each metric in :data:`STAT_METRICS` over ``records``.

    Non-finite values (e.g. the steady-state error of a run that never
    settled) are left out of a metric's statistics; ``failed_to_settle``
    counts runs whose last sample is still outside the tolerance. No
    records is an error unless ``allow_empty`` (an empty chunk): then every
    statistic is ``None`` and every count 0. The numbers are those of
    :meth:`~flatdesign.simulation.sweeps.run.SweepResult.summary` for the same runs (one definition, on columns).

    Examples
    --------
    >>> recs = [dict({m: float(i) for m in STAT_METRICS}, settled=i < 3, diverged=False,
    ...              actuator_limit_respected=True, index=i) for i in range(5)]
    >>> s = summarize(recs)
    >>> s["metrics"]["max_error_m"], s["failed_to_settle"]
    ({'median': 2.0, 'p95': 3.8}, 2)
    """
    records = list(records)
    if not records and not allow_empty:
        raise ParameterError("records: expected at least one run, got none")
    bits = np.array([(1 if r.get("diverged") else 0) | (2 if r["settled"] else 0)
                     | (4 if r["actuator_limit_respected"] else 0) for r in records], dtype=np.uint8)
    column = (lambda m: np.array([np.nan if r[m] is None else r[m] for r in records], dtype=float))
    names = [m["name"] for m in records[0].get("monitored_limits", [])] if records else []
    violated = np.array([[not m["respected"] for m in r.get("monitored_limits", [])] for r in records],
                        dtype=bool).reshape(len(records), len(names))
    return summary_of_columns(len(records), column, bits, names, violated)
