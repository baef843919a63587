"""Where a sweep's batches run: threads on this machine, or a Dask cluster.

A sweep is a list of *batches* (consecutive run indices); each runs as one
call of the compiled kernel (:meth:`flatdesign.simulation.fast_kernel.BatchJob.run`),
wherever it runs, so the records are bit-identical whichever engine ran
them and however the runs were batched.

* **Local** (the default): a thread pool on this machine; ctypes releases
  the GIL, so the threads use every core.
* **Dask** (``scheduler=``): a :mod:`dask.distributed` cluster, given by
  the address of its scheduler (``tls://host:8786``, ``tcp://host:8786``) or
  a ``distributed.Client``. The job (the kernel's C source and its inputs) is
  scattered to every worker once; each worker compiles it once (its compile
  cache, :mod:`flatdesign.compile_cache`) and runs batches as tasks, and the
  records stream back as tasks complete. A batch whose worker died is
  retried by Dask on another worker (:data:`DASK_RETRIES` more times for
  other failures); the runs of a batch that still fails are reported as
  missing, the others are kept.

Trust model of the Dask engine: whoever can attach a worker to the
scheduler (or submit to it) can run code in the sweep. Dask's protocol
unpickles parts of what a worker sends (a task's exception, for one), which
flatdesign cannot change: use TLS with certificates only your nodes hold
(``tls://``, :func:`connect`'s ``security``) and a scheduler on a private
interface. What flatdesign does: a batch's result travels as plain bytes
and integers (:func:`_run_batch`) and is read with msgpack only
(:data:`RESULT_DESERIALIZERS`), never unpickled, then checked by
:func:`decode_batch` (types, shapes, run indices, ranges of the draws and
metrics) before it is stored; a record that is well formed but false is
found by replaying runs (``sweep --verify K``).

Both keep a bounded window of batches in flight, write each finished batch
to the sweep's :class:`~flatdesign.simulation.sweeps.records.RecordStore` at
once, and on an interrupt (Ctrl-C) let the running batches finish, keep
them, and raise :class:`~flatdesign.errors.SweepInterrupted`.
"""

from __future__ import annotations

import gc
import logging
import signal
import sys
import threading
import time
import weakref
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass

import numpy as np

from flatdesign.errors import ParameterError, ParameterTypeError, SweepInterrupted, describe
from flatdesign.simulation.fast_kernel import BatchOutput
from flatdesign.simulation.sweeps.records import FRACTION_METRICS, NULLABLE_METRICS

__all__ = ["Batch", "run_local", "run_dask", "connect", "close", "decode_batch", "SCHEDULER_TIMEOUT_S",
           "DASK_RETRIES", "NO_WORKER_TIMEOUT_S", "RESULT_DESERIALIZERS", "RESULT_TAG", "DRAW_SLACK"]

#: Seconds to wait for a Dask scheduler to answer before giving up (``--scheduler-timeout``), when
#: connecting and at every call of the sweep (its heartbeat: a scheduler that hangs is an error).
SCHEDULER_TIMEOUT_S = 10.0
#: Extra attempts Dask makes for a batch that raised (a dead worker's batch is rescheduled anyway).
DASK_RETRIES = 2
#: Seconds a cluster may have no worker at all before the sweep stops and reports the missing runs.
NO_WORKER_TIMEOUT_S = 60.0
#: Seconds the scheduler probe may overrun its timeout before it is given up (its thread is a daemon).
PROBE_GRACE_S = 2.0
#: Share of the timeout the probe spends on connection attempts; the rest is left for the handshake.
PROBE_CONNECT_SHARE = 0.8
#: Seconds between checks of a cluster whose tasks take long (a Ctrl-C is seen at once regardless).
_POLL_S = 2.0
#: The only serialization family a batch result is read with: msgpack, which cannot run code (not pickle,
#: nor Dask's own family, which unpickles the type it is told).
RESULT_DESERIALIZERS = ("msgpack",)
#: First item of a batch result; it names the layout, so a worker of another version is refused, not misread.
RESULT_TAG = "flatdesign-batch-1"
#: Slack of the range checks of a worker's draws: relative to the bound, and absolute per unit of the
#: nominal value (the kernel's draws are within their bounds up to a few roundings).
DRAW_SLACK = 1e-9
#: The clients :func:`connect` made (with :data:`RESULT_DESERIALIZERS`); another client gets a companion.
_SAFE_CLIENTS = weakref.WeakSet()


@dataclass(frozen=True)
class Batch:
    """Runs ``start .. start + count - 1``, stored from slot ``slot`` on."""

    slot: int
    start: int
    count: int


class _Interrupt:
    """Ctrl-C while the running batches finish: ignored (a second one would lose them)."""

    def __enter__(self):
        self.old = None
        if threading.current_thread() is threading.main_thread():
            self.old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        return self

    def __exit__(self, *exc):
        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)
        return False


def run_local(job, batches, store_batch, workers: int, trace_stride=None) -> list:
    """Run ``batches`` on ``workers`` threads; ``store_batch(batch, output)`` is called as each finishes.

    Returns the batches that failed (none: a failure raises). Ctrl-C: the
    running batches finish and are stored, then :class:`SweepInterrupted`.
    """
    todo = iter(batches)
    window = 2 * workers
    with ThreadPoolExecutor(max_workers=workers) as pool:
        pending = {}

        def fill():
            while len(pending) < window:
                batch = next(todo, None)
                if batch is None:
                    return
                pending[pool.submit(job.run, batch.start, batch.count, trace_stride)] = batch
        try:
            fill()
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    store_batch(pending.pop(future), future.result())
                fill()
        except KeyboardInterrupt:
            with _Interrupt():
                for future in pending:
                    future.cancel()
                for future, batch in pending.items():
                    if not future.cancelled() and future.exception() is None:
                        store_batch(batch, future.result())
            raise SweepInterrupted("interrupted") from None
    return []


#: How the address of a scheduler looks, in messages.
_ADDRESS_LIKE = "an address like tls://host:8786 or tcp://host:8786"


def _probe(address: str, timeout: float, security=None) -> None:
    """Fail unless a Dask scheduler at ``address`` completes the comm handshake within ``timeout`` seconds.

    ``distributed.Client`` bounds the TCP connection by its timeout but not the
    handshake that follows, so a peer that accepts the connection and never
    answers (any other TCP server, or a scheduler that hangs) would hang it for
    ever; a peer that answers with something else can make it fail with any
    exception (the first 8 bytes of an HTTP reply, read as a frame count, ask
    for exabytes). Here the whole exchange runs under one deadline, in a
    thread of its own (it works inside a running event loop too, e.g. in a
    notebook), and every failure is one
    :class:`~flatdesign.errors.ParameterError` saying what answered. A
    malformed address fails at once, before any ``Client`` exists (a failed
    one prints its own traceback when collected).
    """
    import asyncio  # optional: dask/distributed, and asyncio only with them

    from distributed.comm import connect as comm_connect
    from distributed.comm import parse_address, registry
    from distributed.security import Security
    malformed = f"scheduler: expected {_ADDRESS_LIKE}, got {address[:100]!r}"
    try:
        scheme, location = parse_address(address)
        backend = registry.get_backend(scheme)
        try:
            host, port = backend.get_address_host_port(location)
        except NotImplementedError:  # inproc://: an in-process scheduler, no host or port
            host = port = None
    except (ValueError, TypeError) as exc:
        raise ParameterError(f"{malformed} ({str(exc)[:200]})") from None
    if port is not None and not (host and 0 < port < 65536):
        raise ParameterError(f"{malformed} (expected a host and a port in 1..65535)")
    args = (Security() if security is None else security).get_connection_args("client")
    if scheme == "tls" and args.get("ssl_context") is None:  # Dask's TLS is mutual: the client needs its own
        raise ParameterError(f"scheduler: expected TLS certificates for {address[:100]} (--tls-ca-file and "
                             "--tls-cert, or distributed.comm.tls.ca-file and .client.cert in Dask's configuration), "
                             "got none")

    async def handshake():
        # The connection attempts stop first (an OSError: nothing answered), the handshake's deadline after.
        comm = await comm_connect(address, timeout=PROBE_CONNECT_SHARE * timeout, **args)
        await comm.close()

    async def bounded():
        await asyncio.wait_for(handshake(), timeout)

    outcome = []

    def target():
        try:
            asyncio.run(bounded())
            outcome.append(None)
        except BaseException as exc:  # reported by the caller's thread
            outcome.append(exc)
    thread = threading.Thread(target=target, name="flatdesign-scheduler-probe", daemon=True)
    thread.start()
    thread.join(timeout + PROBE_GRACE_S)
    exc = outcome[0] if outcome else TimeoutError()
    if exc is None:
        return
    where = f"scheduler: expected a Dask scheduler answering at {address[:100]} within {timeout:g} s"
    if isinstance(exc, (asyncio.TimeoutError, TimeoutError)):
        raise ParameterError(f"{where}, got a connection but no Dask handshake (another service on that port, "
                             "or a scheduler that hangs)") from None
    if isinstance(exc, OSError):
        raise ParameterError(f"{where}, got {type(exc).__name__}: {str(exc)[:200]}") from None
    if isinstance(exc, (MemoryError, OverflowError)) or "msgpack" in type(exc).__module__:
        # A frame count or length read from another protocol's bytes; what numpy or msgpack said of it is noise.
        raise ParameterError(f"{where}, got an answer that is not the Dask protocol (its first bytes, read as "
                             "Dask's frame sizes, make no sense): another service listens there (an HTTP server?); "
                             "check the host and port") from None
    raise ParameterError(f"{where}, got {type(exc).__name__}: {str(exc)[:120]} from it (another service, or "
                         "a TLS setting that does not match the scheduler's?)") from None


def connect(scheduler, timeout: float = SCHEDULER_TIMEOUT_S, security=None):
    """A ``distributed.Client`` for ``scheduler`` that reads results with msgpack only; ``(client, owned)``.

    Parameters
    ----------
    scheduler : str or distributed.Client
        The scheduler's address (``tls://host:8786``), or a client: the
        sweep then opens a companion client to its scheduler, with its
        security, that reads batch results with :data:`RESULT_DESERIALIZERS`
        only (``owned``: the caller closes it with :func:`close`).
    timeout : float
        Seconds the scheduler has to answer.
    security : distributed.security.Security, optional
        TLS certificates; default Dask's configuration
        (``distributed.comm.tls.*``).

    Returns
    -------
    tuple
        ``(client, owned)``.

    Raises
    ------
    flatdesign.errors.ParameterError
        An unreachable scheduler, or a peer that is not a Dask scheduler,
        after at most ``timeout`` seconds (:func:`_probe`); a malformed
        address at once.
    """
    try:
        from dask.distributed import Client  # optional: dask/distributed
    except ImportError:  # pragma: no cover - dask[distributed] is a dependency
        raise ParameterError("scheduler: expected dask.distributed to be installed (pip install "
                             "'dask[distributed]'), got an import error") from None
    if isinstance(scheduler, Client):
        if scheduler in _SAFE_CLIENTS:
            return scheduler, False
        security = scheduler.security if security is None else security
        scheduler = scheduler.scheduler.address
    if not isinstance(scheduler, str) or not scheduler or len(scheduler) > 300 or not scheduler.isprintable():
        raise ParameterTypeError(f"scheduler: expected {_ADDRESS_LIKE} or a distributed.Client, got "
                                 f"{describe(scheduler)}")
    _probe(scheduler, timeout, security)
    try:
        client = Client(scheduler, timeout=timeout, set_as_default=False, security=security,
                        deserializers=list(RESULT_DESERIALIZERS))
    except (OSError, TimeoutError, ValueError) as exc:
        message = (f"scheduler: expected a Dask scheduler answering at {scheduler} within {timeout:g} s, got "
                   f"{type(exc).__name__}: {str(exc)[:200]}")
    else:
        _SAFE_CLIENTS.add(client)
        return client, True
    _collect_quietly()
    raise ParameterError(message)


def close(client, timeout: float = SCHEDULER_TIMEOUT_S) -> None:
    """Close ``client`` within about ``2 * timeout`` seconds, quietly: a scheduler that hangs is reported once."""
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL + 1)  # its "failed to close" noise after the error that explains it
    try:
        client.close(timeout=2 * timeout)
    except Exception:  # noqa: BLE001 - the sweep's own outcome is what the caller reports
        pass
    finally:
        quiet.setLevel(level)


def _collect_quietly() -> None:
    """Collect a half-built ``Client`` now, without the traceback its ``__del__`` prints when it cannot close."""
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        gc.collect()
    finally:
        sys.unraisablehook = hook


def _run_batch(job, start, count, trace_stride):
    """The task a Dask worker runs (module level: pickled by reference); returns plain bytes and integers.

    ``(RESULT_TAG, start, count, values, ints, traces)``: the
    :class:`~flatdesign.simulation.fast_kernel.BatchOutput` arrays as
    little-endian bytes (``traces`` ``None`` without ``trace_stride``), so the
    client reads it with msgpack, never with pickle (:func:`decode_batch`).
    """
    out = job.run(start, count, trace_stride)
    traces = None if out.traces is None else np.ascontiguousarray(out.traces, "<f4").tobytes()
    return (RESULT_TAG, start, count, np.ascontiguousarray(out.values, "<f8").tobytes(),
            np.ascontiguousarray(out.ints, "<i8").tobytes(), traces)


def _field_columns(job, values) -> dict:
    """``values`` (count, width) split into the job's fields, each (count, width of the field)."""
    cols, pos = {}, 0
    for name, width in job.fields:
        cols[name] = values[:, pos:pos + width]
        pos += width
    return cols


def decode_batch(job, batch, payload, trace_stride=None, worker="a worker"):
    """The :class:`~flatdesign.simulation.fast_kernel.BatchOutput` in a worker's answer for ``batch``, checked.

    A worker's answer is data from whoever runs that worker. It must be
    :func:`_run_batch`'s tuple for exactly this batch: byte strings of the
    shapes the job implies, run indices ``batch.start ..``, seeds >= 0,
    outcome bits within 1 | 2 | 4 (a diverged run neither settled nor within
    its limits), initial states and plant parameters within the spreads of
    the job around its nominal values (:data:`DRAW_SLACK`), metrics finite
    and >= 0 (NaN where a run diverged, and the steady-state mean of a run
    that never settled; ``saturated_fraction`` in [0, 1]).

    Parameters
    ----------
    job : flatdesign.simulation.fast_kernel.BatchJob
        The sweep's job: its fields, nominal values and spreads.
    batch : Batch
        The batch the task was asked to run.
    payload : object
        What the worker sent (read with msgpack: tuples, bytes, numbers).
    trace_stride : int, optional
        The stride the task was given (traces expected), or None.
    worker : str or callable
        The worker's address, for the message; a callable is asked only when the result is refused
        (finding the address costs a call to the scheduler).

    Returns
    -------
    flatdesign.simulation.fast_kernel.BatchOutput

    Raises
    ------
    flatdesign.errors.ParameterError
        One line naming the batch, the worker and what was wrong.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> from flatdesign.simulation.sweeps import SweepSpec, batch_job
    >>> job = batch_job(load_design("default"), 0, SweepSpec(duration=1.0))
    >>> decode_batch(job, Batch(0, 3, 2), _run_batch(job, 3, 2, None)).ints[:, 0].tolist()
    [3, 4]
    >>> decode_batch(job, Batch(0, 5, 2), _run_batch(job, 3, 2, None))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    flatdesign.errors.ParameterError: scheduler: batch of runs 5..6 from a worker: expected runs 5..6, got runs 3..4 ...
    """
    n = batch.count

    def refuse(expected, got):
        name = worker() if callable(worker) else worker
        raise ParameterError(f"scheduler: batch of runs {batch.start}..{batch.start + n - 1} from {str(name)[:100]}: "
                             f"expected {expected}, got {got} (refused; see the trust model of "
                             "flatdesign.simulation.sweeps.engine)")
    if not (isinstance(payload, (tuple, list)) and len(payload) == 6 and type(payload[0]) is str
            and payload[0] == RESULT_TAG):
        refuse(f"a batch result ({RESULT_TAG!r} and 5 items)", describe(payload)[:80])
    _, start, count, values, ints, traces = payload
    if not (type(start) is int and type(count) is int and (start, count) == (batch.start, n)):
        shown = f"runs {start}..{start + count - 1}" if type(start) is int and type(count) is int else \
            f"{describe(start)[:40]} and {describe(count)[:40]}"
        refuse(f"runs {batch.start}..{batch.start + n - 1}", shown)

    def array(buf, dtype, shape, name):
        size = int(np.prod(shape)) * np.dtype(dtype).itemsize
        if type(buf) is not bytes or len(buf) != size:
            refuse(f"{name} as {size} bytes", f"{len(buf)} bytes" if type(buf) is bytes else describe(buf)[:60])
        return np.frombuffer(buf, dtype).reshape(shape).astype(np.dtype(dtype).newbyteorder("="))
    values = array(values, "<f8", (n, job.width), "values")
    ints = array(ints, "<i8", (n, 4), "ints")
    if trace_stride is None:
        if traces is not None:
            refuse("no traces", describe(traces)[:60])
    else:
        traces = array(traces, "<f4", (n, -(-job.samples // trace_stride), 1 + min(len(job.dist_std), 2)), "traces")
    index = ints[:, 0]
    if not np.array_equal(index, np.arange(batch.start, batch.start + n)):
        refuse(f"run indices {batch.start}..{batch.start + n - 1} in order", f"{index.min()}..{index.max()}")
    if (ints[:, 1:3] < 0).any():
        refuse("seeds in 0..2**63-1", f"{ints[:, 1:3].min()}")
    bits = ints[:, 3]
    diverged = (bits & 1) == 1
    if ((bits < 0) | (bits > 7)).any() or (bits[diverged] & 6).any():
        refuse("outcome bits of 1 (diverged), 2 (settled), 4 (within the limits), a diverged run neither settled "
               "nor within its limits", f"bits {sorted(set(bits.tolist()))[:8]}")
    cols = _field_columns(job, values)
    _check_draws(job, cols, refuse)
    for name, v in cols.items():
        if name in ("initial_state", "plant"):
            continue
        ok = np.where(diverged[:, None], np.isnan(v), np.isfinite(v) & (v >= 0))
        if name in NULLABLE_METRICS:
            ok |= np.isnan(v)
        if name in FRACTION_METRICS:  # counted in a diverged run too
            ok = np.isfinite(v) & (v >= 0) & (v <= 1)
        if not ok.all():
            row = int(np.argmin(ok.all(axis=1)))
            kind = "a number in [0, 1]" if name in FRACTION_METRICS else \
                "NaN (the run diverged)" if diverged[row] else "a finite number >= 0"
            refuse(f"{name} of run {batch.start + row} {kind}", f"{v[row].tolist()}"[:80])
    return BatchOutput(values, ints, traces)


def _check_draws(job, cols, refuse) -> None:
    """The initial states and plant parameters within the job's spreads around its nominal values."""
    x = cols["initial_state"]
    position, heading, mismatch = (job.spreads[k] for k in ("position_offset", "heading_offset", "mismatch"))
    flat, angles = job.structure["flat"][:2], job.structure["angles"]
    slack = DRAW_SLACK * (1 + np.abs(job.x0))
    if not np.isfinite(x).all():
        refuse("finite initial states", "a non-finite one")
    dx = x - job.x0
    radius = np.sqrt((dx[:, flat] ** 2).sum(axis=1))
    fixed = np.ones(job.x0.size, dtype=bool)
    fixed[flat] = fixed[angles] = False
    if (radius > position * (1 + DRAW_SLACK) + slack[flat].max()).any():
        refuse(f"initial positions within {position:g} m of the nominal one", f"{radius.max():.6g} m")
    if (np.abs(dx[:, angles]) > heading * (1 + DRAW_SLACK) + slack[angles]).any():
        refuse(f"initial angles within {heading:g} rad of the nominal ones", f"{np.abs(dx[:, angles]).max():.6g} rad")
    if (np.abs(dx[:, fixed]) > slack[fixed]).any():
        refuse("the other initial states at their nominal values", "a different one")
    nominal = job.plant0[job.structure["physical"]]
    p = cols["plant"]
    if not np.isfinite(p).all() or (np.abs(p - nominal) > mismatch * (1 + DRAW_SLACK) * np.abs(nominal)
                                    + DRAW_SLACK * np.abs(nominal)).any():
        refuse(f"plant parameters within +-{mismatch:g} (relative) of {nominal.tolist()}"[:160], "one outside")


def run_dask(job, batches, store_batch, client, trace_stride=None, timeout: float = SCHEDULER_TIMEOUT_S) -> list:
    """Run ``batches`` as tasks on a Dask cluster; returns the batches that failed for good.

    Every call to the scheduler is bounded by ``timeout`` seconds (a
    scheduler that hangs is a :class:`~flatdesign.errors.ParameterError`),
    and every result is checked by :func:`decode_batch` before
    ``store_batch`` sees it. Ctrl-C: the pending tasks are cancelled, the
    finished ones are stored, then :class:`SweepInterrupted`.
    """
    from dask.distributed import wait as dask_wait  # optional: dask/distributed
    address = str(getattr(client.scheduler, "address", "ADDRESS"))[:100]
    no_worker = ParameterError(f"scheduler: expected at least one worker on the cluster within "
                               f"{NO_WORKER_TIMEOUT_S:g} s, got none (start some: dask worker {address})")

    def hung(doing):
        return ParameterError(f"scheduler: expected the scheduler at {address} to answer within {timeout:g} s "
                              f"(--scheduler-timeout), got no answer {doing}: it hangs, or the network to it is down")

    def workers():
        """The cluster's worker -> threads, asked under the deadline (the heartbeat)."""
        try:
            return client.nthreads(callback_timeout=timeout) or {}
        except TimeoutError:
            raise hung("when asked for its workers") from None
    since = time.monotonic()  # scatter fails at once on a cluster without workers: give one that is starting time
    while not workers():
        if time.monotonic() - since > NO_WORKER_TIMEOUT_S:
            raise no_worker
        time.sleep(min(0.2, NO_WORKER_TIMEOUT_S))
    try:
        job_future = client.scatter(job, broadcast=True, hash=False, timeout=timeout)
    except TimeoutError:
        raise hung("to the scatter of the job") from None
    window = max(8, 4 * (sum(workers().values()) or 1))
    todo = iter(batches)
    pending = {}
    failed = []

    def fill():
        while len(pending) < window:
            batch = next(todo, None)
            if batch is None:
                return
            future = client.submit(_run_batch, job_future, batch.start, batch.count, trace_stride, pure=False,
                                   retries=DASK_RETRIES)
            pending[future.key] = (future, batch)

    def store(future, batch):
        try:
            payload = future.result(timeout=timeout)
        except TimeoutError:
            raise hung(f"with the result of runs {batch.start}..{batch.start + batch.count - 1}") from None
        except Exception as exc:  # noqa: BLE001 - e.g. a result that is not msgpack: refused, not unpickled
            payload = exc
        def worker():  # only for a refusal's message: one more call to the scheduler
            try:
                held = client.sync(client.scheduler.who_has, keys=[future.key], callback_timeout=timeout)
                return ", ".join(map(str, held.get(future.key, ()))) or "a worker"
            except Exception:  # noqa: BLE001 - only for the message
                return "a worker"
        if isinstance(payload, Exception):
            raise ParameterError(f"scheduler: batch of runs {batch.start}..{batch.start + batch.count - 1} from "
                                 f"{worker()[:100]}: expected a result readable as msgpack, got "
                                 f"{type(payload).__name__}: {str(payload)[:120]} (refused; see the trust model "
                                 "of flatdesign.simulation.sweeps.engine)") from None
        store_batch(batch, decode_batch(job, batch, payload, trace_stride, worker))
    try:
        fill()
        idle_since = None
        while pending:
            try:
                with client.as_current():  # wait() finds its client there (ours is not the default)
                    finished = dask_wait([f for f, _ in pending.values()], timeout=_POLL_S,
                                         return_when="FIRST_COMPLETED").done
            except TimeoutError:
                finished = ()
            if not finished:  # nothing finished within the poll interval: is the scheduler there, anyone working?
                if workers():
                    idle_since = None
                elif idle_since is None:
                    idle_since = time.monotonic()
                elif time.monotonic() - idle_since > NO_WORKER_TIMEOUT_S:
                    failed.extend(batch for _, batch in pending.values())
                    for future, _ in pending.values():
                        future.cancel()
                    pending.clear()
                continue
            for done in finished:
                future, batch = pending[done.key]
                if future.status == "finished":
                    store(future, batch)
                elif future.status in ("lost", "pending"):
                    # it finished on a worker that died before its result was fetched: Dask computes it again
                    continue
                else:
                    failed.append(batch)
                del pending[done.key]
                future.release()
            fill()
    except KeyboardInterrupt:
        with _Interrupt():
            for future, batch in list(pending.values()):
                if future.status == "finished":
                    store(future, batch)
                else:
                    future.cancel()
        raise SweepInterrupted("interrupted") from None
    return failed
