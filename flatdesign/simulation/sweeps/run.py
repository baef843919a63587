"""A sweep from plan to result: which runs, where they run (threads or Dask), and the records they leave.

:func:`sweep` plans the runs (all of them, chunk ``i/n`` of them
(:func:`parse_chunk`, :func:`chunk_indices`), explicit indices, or the
missing ones of a records file to ``resume``), cuts them into batches of
consecutive runs, executes each batch as one call of the compiled kernel
(:func:`~flatdesign.simulation.sweeps.sampling.batch_job`) on a thread pool
or a Dask cluster (:mod:`flatdesign.simulation.sweeps.engine`), and collects
the batches' records column by column into memory or a records file
(:mod:`flatdesign.simulation.sweeps.records`), which an interrupted sweep
keeps and ``resume`` continues. The records are bit-identical whichever way
the sweep runs. Statistics are computed from the records only
(:meth:`SweepResult.summary`), so chunks run anywhere and merged
(:func:`~flatdesign.simulation.sweeps.parts.merge_chunks`) give the same
numbers as one full sweep.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> res = sweep(load_design("default"), runs=4, seed=1, spec=SweepSpec(duration=20.0), progress=False)
>>> stats = res.summary()
>>> stats["runs"], sorted(stats["metrics"]["max_error_m"])
(4, ['median', 'p95'])
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from flatdesign.errors import OutputPathError, ParameterError, ParameterTypeError, SweepInterrupted, describe
from flatdesign.jsonio import json_ready
from flatdesign.limits import MAX_RUNS, SEED_MAX, SWEEP_DEFAULT_RUNS, SWEEP_DEFAULT_SEED
from flatdesign.simulation.sweeps import engine
from flatdesign.simulation.sweeps.parts import verify_indices, verify_record
from flatdesign.simulation.sweeps.records import (
    RecordStore,
    batch_columns,
    record_dicts,
    record_layout,
    summary_of_columns,
)
from flatdesign.simulation.sweeps.sampling import base_design, batch_job, design_fingerprint
from flatdesign.simulation.sweeps.spec import SweepSpec
from flatdesign.validation import check_int, check_real, check_substeps

__all__ = ["SweepResult", "sweep", "parse_chunk", "chunk_indices", "BATCH_SAMPLES", "MAX_BATCH"]

_CHUNK = re.compile(r"([0-9]{1,8})/([0-9]{1,8})")


def parse_chunk(text: str) -> tuple:
    """``"i/n"`` (1-based, ``1 <= i <= n <= MAX_RUNS``, ASCII digits) -> ``(i, n)``.

    Examples
    --------
    >>> parse_chunk("2/8")
    (2, 8)
    """
    match = _CHUNK.fullmatch(text) if isinstance(text, str) else None
    ok = match is not None and 1 <= int(match[1]) <= int(match[2]) <= MAX_RUNS
    if not ok:
        shown = repr(text) if not isinstance(text, str) or len(text) <= 40 else repr(text[:40] + "...")
        raise ParameterError(f"chunk: expected i/n with 1 <= i <= n <= {MAX_RUNS} (e.g. 2/8), got {shown}")
    return int(match[1]), int(match[2])


def chunk_indices(runs: int, chunk) -> range:
    """Run indices of chunk ``(i, n)``: contiguous slices as even as possible (``runs <= MAX_RUNS``).

    Examples
    --------
    >>> list(chunk_indices(10, (2, 3)))
    [3, 4, 5]
    """
    runs = check_int("runs", runs, 1, MAX_RUNS)
    if chunk is None:
        return range(runs)
    i, n = chunk
    return range((i - 1) * runs // n, i * runs // n)


#: Runs' worth of samples one batch aims at (about half a second of kernel time): short enough for a
#: smooth progress bar and for losing little to an interrupt, long enough that a task's overhead is noise.
BATCH_SAMPLES = 2_000_000
#: Most runs in one batch.
MAX_BATCH = 4096


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Per-run records of a sweep (or chunk) and how they were produced.

    ``store`` holds the records column by column
    (:class:`~flatdesign.simulation.sweeps.records.RecordStore`, in memory or
    a records file); :attr:`records` gives them as dicts. ``traces``
    (optional) holds, per run, ``|e|`` and the first two flat outputs every
    ``keep_stride`` samples, on times ``trace_t``.
    """

    design_name: str
    fingerprint: str
    seed: int
    runs_total: int
    chunk: tuple | None
    store: object
    wall_time_s: float
    spec: SweepSpec
    physical_keys: tuple = ()
    actuator_limits: tuple = ()
    trace_t: np.ndarray | None = None
    traces: list | None = None
    monitored_limits: tuple = ()

    @cached_property
    def records(self) -> list:
        """The per-run records as dicts, in run order (a chunk file's ``records``)."""
        return record_dicts(self.store, self.physical_keys, self.actuator_limits, monitored=self.monitored_limits)

    def summary(self) -> dict:
        """Statistics of these records (:func:`~flatdesign.simulation.sweeps.records.summarize`), identity and spreads.

        A chunk may hold no run (more chunks than runs): its statistics are then empty.

        Returns
        -------
        dict
            :func:`~flatdesign.simulation.sweeps.records.summarize`'s ``runs``, ``metrics`` (``{metric: {"median", "p95"}}``
            over :data:`~flatdesign.simulation.sweeps.records.STAT_METRICS`), ``failed_to_settle``, ``diverged`` and
            ``actuator_limit_violations``, plus ``wall_time_s``, ``seed``,
            ``design``, ``fingerprint``, ``spec`` (the spreads), ``runs_total``
            and ``chunk``.

        Raises
        ------
        flatdesign.errors.ParameterError
            A whole sweep (not a chunk) without any finished run.

        Examples
        --------
        >>> from flatdesign.simulation.design import load_design
        >>> result = sweep(load_design("default"), runs=2, seed=1, spec=SweepSpec(duration=2.0), progress=False)
        >>> summary = result.summary()
        >>> summary["runs"], summary["seed"], sorted(summary["metrics"]["max_error_m"])
        (2, 1, ['median', 'p95'])
        """
        n = self.store.done_count()
        if not n and self.chunk is None:
            raise ParameterError("records: expected at least one run, got none")
        names = tuple(name for name, _, _ in self.monitored_limits)
        violated = None
        if names:
            first = np.asarray(self.store.column("monitored_first_violation_s")).reshape(n, len(names))
            diverged = (np.asarray(self.store.column("bits")) & 1).astype(bool)[:, None]
            violated = ~np.isnan(first) | diverged
        out = summary_of_columns(n, self.store.column, self.store.column("bits"), names, violated)
        out.update({"wall_time_s": self.wall_time_s, "seed": self.seed, "design": self.design_name,
                    "fingerprint": self.fingerprint, "spec": dataclasses.asdict(self.spec),
                    "runs_total": self.runs_total, "chunk": list(self.chunk) if self.chunk else None})
        return out

    def verify(self, design, k: int, progress=None) -> list:
        """Replay ``k`` of the finished runs in the accurate simulator, as ``sweep --verify K`` does; their indices.

        The runs are drawn from the seed (:func:`~flatdesign.simulation.sweeps.parts.verify_indices` over the
        finished runs), so a check is reproducible; a record whose draws or
        metrics differ from the replay's (:data:`~flatdesign.simulation.sweeps.parts.VERIFY_RTOL`) is refused.
        It detects false records among the runs it replays, e.g. from a
        cluster's worker, it does not authenticate the others.

        Raises
        ------
        flatdesign.errors.ParameterError
            ``design`` is not the one swept, or a record that does not match,
            naming its run and the first key that differs.

        Examples
        --------
        >>> from flatdesign.simulation.design import load_design
        >>> d = load_design("default")
        >>> sweep(d, runs=4, seed=1, spec=SweepSpec(duration=2.0), progress=False).verify(d, 1)
        [3]
        """
        n = self.store.done_count()
        k = check_int("verify", k, 1, max(1, n))
        expected = design_fingerprint(base_design(design, self.spec), self.spec)
        if expected != self.fingerprint:
            raise ParameterError(f"verify: expected the design the sweep ran (fingerprint {self.fingerprint}), got "
                                 f"one of fingerprint {expected}")
        rows = verify_indices(self.seed, n, k)
        if progress is None:
            progress = sys.stderr.isatty()
        from tqdm import tqdm  # optional: tqdm
        records = record_dicts(self.store, self.physical_keys, self.actuator_limits, rows, self.monitored_limits)
        for record in tqdm(records, disable=not progress, desc="verify", unit="run"):
            verify_record(design, self.spec, self.seed, json_ready(record), "verify")
        return sorted(r["index"] for r in records)

    def to_dict(self, include_records: bool = True) -> dict:
        """JSON-ready dict (non-finite numbers -> ``None``); chunk files carry the records so they can be merged."""
        out = self.summary()
        if include_records:
            out["records"] = list(self.records)
        return json_ready(out)



def _batches(indices, slots, batch) -> list:
    """Batches of at most ``batch`` consecutive run indices (``indices[p]`` stored in slot ``slots[p]``)."""
    out = []
    p, n = 0, len(indices)
    while p < n:
        q = p + 1
        while q < n and q - p < batch and indices[q] == indices[q - 1] + 1 and slots[q] == slots[q - 1] + 1:
            q += 1
        out.append(engine.Batch(int(slots[p]), int(indices[p]), q - p))
        p = q
    return out


def _batch_size(samples, todo, workers, batch):
    if batch is not None:
        return check_int("batch", batch, 1, MAX_BATCH)
    size = max(1, min(MAX_BATCH, BATCH_SAMPLES // max(1, samples)))
    return max(1, min(size, -(-todo // (4 * workers))))  # at least 4 batches per thread when there are few runs


def _header(design, fingerprint, seed, runs, chunk, spec) -> dict:
    return {"design": design.name, "fingerprint": fingerprint, "seed": seed, "runs_total": runs,
            "chunk": list(chunk) if chunk else None, "spec": json_ready(dataclasses.asdict(spec))}


def _resume_store(path, layout, header, first, slots):
    """The records file ``path``, checked against this sweep (one line naming what differs)."""
    store = RecordStore.open(path, layout)
    try:
        got = store.header
        where = f"resume: {path}"
        if got.get("runs_total") != header["runs_total"]:
            raise ParameterError(f"{where}: expected --runs {got.get('runs_total')} (the runs these records are "
                                 f"for), got --runs {header['runs_total']}")
        for key, flag in (("seed", "--seed"), ("chunk", "--chunk"), ("fingerprint", "--design and spreads"),
                          ("spec", "spreads")):
            if got.get(key) != header[key]:
                raise ParameterError(f"{where}: expected the {key} of these records ({str(got.get(key))[:80]}), "
                                     f"got {str(header[key])[:80]}: give the same {flag} as the interrupted sweep")
        if (store.first, store.slots) != (first, slots):  # an edited header: its slots are not this sweep's runs
            raise ParameterError(f"{where}: expected slots for runs {first}..{first + slots - 1}, got runs "
                                 f"{store.first}..{store.first + store.slots - 1} in its header (edited?)")
        store.check_rows_belong()
    except BaseException:
        store.close()
        raise
    return store


def sweep(design, runs: int = SWEEP_DEFAULT_RUNS, seed: int = SWEEP_DEFAULT_SEED, spec: SweepSpec | None = None, chunk=None,
          workers: int | None = None, progress=None, substeps: int | None = None, keep_stride: int | None = None,
          indices=None, scheduler=None, records=None, resume=None, batch: int | None = None,
          scheduler_timeout: float | None = None) -> SweepResult:
    """Run the Monte Carlo sweep (or chunk ``(i, n)`` of it) on all cores, or on a Dask cluster.

    Every run executes in the compiled kernel (:func:`~flatdesign.simulation.sweeps.sampling.batch_job`), in batches
    of consecutive runs, so the records are bit-identical whichever way the
    sweep runs: in one call, on a cluster, chunked and merged, or resumed.

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
    runs : int
        Runs in the full sweep (``N``).
    seed : int
        Master seed; run ``k`` is reproducible alone (:func:`~flatdesign.simulation.sweeps.sampling.replay`).
    spec : SweepSpec, optional
    chunk : tuple (i, n), optional
        Run only slice ``i`` of ``n`` (:func:`chunk_indices`), same seeds as the full sweep.
    workers : int, optional
        Threads on this machine (default: the number of CPUs); ignored with ``scheduler``.
    progress : bool, optional
        tqdm bar with an ETA; default only when stderr is a terminal.
    substeps : int or None
        None (default): the plant's exact held-input flow when it declares one, else
        4 RK4 steps per sample; an integer: that many RK4 steps per sample. The
        accurate simulator's default too.
    keep_stride : int, optional
        Keep ``|e|`` and the path every ``keep_stride`` samples (for figures; memory per run).
    indices : iterable of int, optional
        Explicit run indices (overrides ``chunk``).
    scheduler : str or distributed.Client, optional
        Run the batches on a Dask cluster (:mod:`flatdesign.simulation.sweeps.engine`; a client's
        scheduler gets a connection of the sweep's own, which reads results with msgpack only).
    records : path, optional
        Write the per-run records to this new file as the sweep goes
        (:mod:`flatdesign.simulation.sweeps.records`): memory stays bounded,
        and an interrupted sweep keeps its finished runs.
    resume : path, optional
        Continue the records file of an interrupted sweep with the same
        design, spreads, seed, runs and chunk: only its missing runs run.
    batch : int, optional
        Runs per batch (a task on a cluster); default about half a second of work.
    scheduler_timeout : float, optional
        Seconds the scheduler has to answer, when connecting and at every call during the sweep
        (default :data:`~flatdesign.simulation.engine.SCHEDULER_TIMEOUT_S`).

    Returns
    -------
    SweepResult

    Raises
    ------
    flatdesign.errors.SweepInterrupted
        On Ctrl-C, after the running batches finished and were stored.
    flatdesign.errors.ParameterError
        Bad input, an unreachable scheduler, or runs that failed on the
        cluster (the others are kept in ``records``).
    """
    spec = SweepSpec.from_design(design) if spec is None else spec
    if not isinstance(spec, SweepSpec):
        raise ParameterTypeError(f"spec: expected a SweepSpec, got {describe(spec)}")
    seed = check_int("seed", seed, 0, SEED_MAX)
    runs = check_int("runs", runs, 1, MAX_RUNS)
    if chunk is not None:
        chunk = parse_chunk(chunk) if isinstance(chunk, str) else tuple(chunk)
        if len(chunk) != 2:
            raise ParameterError(f"chunk: expected (i, n) with 1 <= i <= n, got {chunk!r}")
        parse_chunk(f"{chunk[0]}/{chunk[1]}")
    if indices is not None:
        todo = [check_int(f"indices[{i}]", k, 0, runs - 1) for i, k in enumerate(indices)]
        first, slots = 0, np.arange(len(todo))
    else:
        todo = chunk_indices(runs, chunk)  # may be empty: more chunks than runs
        first, slots = todo.start, None
    if keep_stride is not None:
        keep_stride = check_int("keep_stride", keep_stride, 1)
    workers = check_int("workers", workers, 1) if workers is not None else (os.cpu_count() or 1)
    substeps = check_substeps(substeps)
    if records is not None and resume is not None:
        raise ParameterError("records: expected either a new records file or --resume of an old one, got both")
    start = time.perf_counter()
    base = base_design(design, spec)
    fingerprint = design_fingerprint(base, spec, substeps)
    job = batch_job(design, seed, spec, substeps) if len(todo) else None
    layout = record_layout(job) if job is not None else {"index": ("<i8", 1), "bits": ("u1", 1)}
    header = _header(design, fingerprint, seed, runs, chunk, spec)
    n_slots = len(todo)
    if resume is not None:
        if indices is not None:
            raise ParameterError("resume: expected a sweep of whole runs or a chunk, got explicit indices")
        store = _resume_store(resume, layout, header, first, n_slots)
    elif records is not None and n_slots:
        store = RecordStore.create(records, layout, first, n_slots, header)
    else:
        store = RecordStore.memory(layout, first, n_slots, header)
    path = resume if resume is not None else records
    traces = [None] * n_slots if keep_stride else None
    try:
        if n_slots:
            index_of = np.asarray(todo)
            slot_of = np.arange(n_slots) if slots is None else slots
            done = store.done_mask()
            bad = store.flagged_but_invalid() if resume is not None else 0
            if bad:
                print(f"flatdesign: note: resume: {bad} records of {path} failed their checksum (a torn write "
                      "or an edit): they run again", file=sys.stderr)
            missing = ~done
            batch_size = _batch_size(job.samples, int(missing.sum()), workers, batch)
            batches = _batches(index_of[missing], slot_of[missing], batch_size)
            if progress is None:
                progress = sys.stderr.isatty()
            from tqdm import tqdm  # optional: tqdm
            bar = tqdm(total=n_slots, initial=int(done.sum()), disable=not progress, desc="sweep", unit="run",
                       smoothing=0.05, dynamic_ncols=True)

            def store_batch(b, out):
                store.write(b.slot, batch_columns(job, out))
                if traces is not None:
                    for i in range(b.count):
                        tr = out.traces[i]
                        traces[b.slot + i] = (tr[:, 0].copy(), tr[:, 1:].copy())
                bar.update(b.count)
            job._struct()  # compile (or load) before any thread starts: a compiler error is one message
            try:
                if scheduler is None:
                    failed = engine.run_local(job, batches, store_batch, workers, keep_stride)
                else:
                    timeout = engine.SCHEDULER_TIMEOUT_S if scheduler_timeout is None else \
                        check_real("scheduler_timeout", scheduler_timeout, "s", positive=True)
                    client, owned = engine.connect(scheduler, timeout)
                    try:
                        failed = engine.run_dask(job, batches, store_batch, client, keep_stride, timeout)
                    except ParameterError as exc:  # a hung scheduler, a refused result: what is done is kept
                        if not path:
                            raise
                        raise ParameterError(f"{exc}; the {store.done_count()} runs finished before are in {path}: "
                                             f"--resume {path} runs the others") from None
                    finally:
                        if owned:
                            engine.close(client, timeout)
            except OutputPathError as exc:  # the records file could not be written (a full disk)
                total_done = store.done_count()
                raise OutputPathError(f"{exc}; the {total_done} runs finished before are in it: make room and "
                                      f"continue with --resume {path}") from None
            except SweepInterrupted:
                total_done = store.done_count()
                where = (f"; the {total_done} finished runs are in {path}: continue with --resume {path}"
                         if path else " (give --records FILE to keep the finished runs)")
                raise SweepInterrupted(f"interrupted after {total_done} of {n_slots} runs{where}",
                                       total_done, n_slots, path) from None
            finally:
                bar.close()
            if failed:
                lost = sorted((b.start, b.start + b.count - 1) for b in failed)
                shown = ", ".join(f"{a}..{b}" if b > a else f"{a}" for a, b in lost[:5]) + \
                    (", ..." if len(lost) > 5 else "")
                kept = (f"; the other runs are in {path}: --resume {path} runs the missing ones" if path
                        else " (give --records FILE to keep the finished runs)")
                raise ParameterError(f"scheduler: expected every batch to finish, got "
                                     f"{sum(b.count for b in failed)} runs missing ({shown}: their worker "
                                     f"failed or the cluster lost every worker){kept}")
    except BaseException:
        store.close()  # the file keeps what is done
        raise
    wall = time.perf_counter() - start
    trace_t = base.sample_times()[::keep_stride] if keep_stride else None
    limits = tuple(job.ranges.as_json()) if job is not None else ()
    ranges = base.inner.monitored_ranges(base.plant.vector)
    monitored = () if ranges is None else tuple(zip(base.inner.monitored_names, ranges.low, ranges.high))
    return SweepResult(design.name, fingerprint, seed, runs, chunk, store, wall, spec,
                       tuple(base.plant.physical_keys), limits, trace_t, traces, monitored)


