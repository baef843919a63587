"""Where a sweep's batches run: threads on this machine, or a Dask cluster.

A sweep is a list of *batches* (consecutive run indices); each runs as one
call of the compiled kernel (:meth:`flatdesign.simulation.fast_kernel.BatchJob.run`),
wherever it runs, so the records are bit-identical whichever engine ran
them and however the runs were batched.

* **Local** (the default): a thread pool on this machine; ctypes releases
  the GIL, so the threads use every core.
* **Dask** (``scheduler=``): a :mod:`dask.distributed` cluster, given by
  the address of its scheduler (``tcp://host:8786``) or a
  ``distributed.Client``. The job (the kernel's C source and its inputs) is
  scattered to every worker once; each worker compiles it once (its compile
  cache, :mod:`flatdesign.compile_cache`) and runs batches as tasks, and the
  records stream back as tasks complete. A batch whose worker died is
  retried by Dask on another worker (:data:`DASK_RETRIES` more times for
  other failures); the runs of a batch that still fails are reported as
  missing, the others are kept.

Both keep a bounded window of batches in flight, write each finished batch
to the sweep's :class:`~flatdesign.simulation.sweep_records.RecordStore` at
once, and on an interrupt (Ctrl-C) let the running batches finish, keep
them, and raise :class:`~flatdesign.errors.SweepInterrupted`.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass

from flatdesign.errors import ParameterError, ParameterTypeError, SweepInterrupted, describe

__all__ = ["Batch", "run_local", "run_dask", "connect", "SCHEDULER_TIMEOUT_S", "DASK_RETRIES",
           "NO_WORKER_TIMEOUT_S"]

#: Seconds to wait for a Dask scheduler to answer before giving up (``--scheduler-timeout``).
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


def _probe(address: str, timeout: float) -> None:
    """Fail unless a Dask scheduler at ``address`` completes the comm handshake within ``timeout`` seconds.

    ``distributed.Client`` bounds the TCP connection by its timeout but not the
    handshake that follows, so a peer that accepts the connection and never
    answers (any other TCP server) would hang it for ever; a peer that answers
    with something else can make it fail with any exception (a frame length
    read from an HTTP reply asks for exabytes). Here the whole exchange runs
    under one deadline, in a thread of its own (it works inside a running
    event loop too, e.g. in a notebook), and every failure is one
    :class:`~flatdesign.errors.ParameterError`. A malformed address fails
    at once, before any ``Client`` exists (a failed one prints its own
    traceback when collected).
    """
    import asyncio

    from distributed.comm import connect as comm_connect
    from distributed.comm import parse_address, registry
    from distributed.security import Security
    malformed = f"scheduler: expected the address of a Dask scheduler (tcp://host:8786), got {address[:100]!r}"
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
    args = Security().get_connection_args("client")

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
        raise ParameterError(f"{where}, got a connection but no Dask handshake (is it a Dask scheduler?)") from None
    if isinstance(exc, OSError):
        raise ParameterError(f"{where}, got {type(exc).__name__}: {str(exc)[:200]}") from None
    raise ParameterError(f"{where}, got {type(exc).__name__}: {str(exc)[:120]} from it (is it a Dask "
                         "scheduler's address?)") from None


def connect(scheduler, timeout: float = SCHEDULER_TIMEOUT_S):
    """A ``distributed.Client`` for ``scheduler`` (an address or a client); ``(client, owned)``.

    An unreachable scheduler, or a peer that is not a Dask scheduler, is a
    :class:`~flatdesign.errors.ParameterError` after at most ``timeout``
    seconds (:func:`_probe`); a malformed address is one at once.
    """
    try:
        from dask.distributed import Client
    except ImportError:  # pragma: no cover - dask[distributed] is a dependency
        raise ParameterError("scheduler: expected dask.distributed to be installed (pip install "
                             "'dask[distributed]'), got an import error") from None
    if isinstance(scheduler, Client):
        return scheduler, False
    if not isinstance(scheduler, str) or not scheduler or len(scheduler) > 300 or not scheduler.isprintable():
        raise ParameterTypeError(f"scheduler: expected the address of a Dask scheduler (tcp://host:8786) or a "
                                 f"distributed.Client, got {describe(scheduler)}")
    _probe(scheduler, timeout)
    try:
        client = Client(scheduler, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        message = (f"scheduler: expected a Dask scheduler answering at {scheduler} within {timeout:g} s, got "
                   f"{type(exc).__name__}: {str(exc)[:200]}")
    else:
        return client, True
    _collect_quietly()
    raise ParameterError(message)


def _collect_quietly() -> None:
    """Collect a half-built ``Client`` now, without the traceback its ``__del__`` prints when it cannot close."""
    import gc
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        gc.collect()
    finally:
        sys.unraisablehook = hook


def _run_batch(job, start, count, trace_stride):
    """The task a Dask worker runs (module level: pickled by reference)."""
    return job.run(start, count, trace_stride)


def run_dask(job, batches, store_batch, client, trace_stride=None) -> list:
    """Run ``batches`` as tasks on a Dask cluster; returns the batches that failed for good.

    Ctrl-C: the pending tasks are cancelled, the finished ones are stored,
    then :class:`SweepInterrupted`.
    """
    from dask.distributed import wait as dask_wait
    no_worker = ParameterError(f"scheduler: expected at least one worker on the cluster within "
                               f"{NO_WORKER_TIMEOUT_S:g} s, got none (start some: dask worker "
                               f"{str(getattr(client.scheduler, 'address', 'ADDRESS'))[:100]})")
    try:  # scatter fails at once on a cluster without workers; a cluster that is starting them gets time
        client.wait_for_workers(1, timeout=NO_WORKER_TIMEOUT_S)
        job_future = client.scatter(job, broadcast=True, hash=False)
    except TimeoutError:
        raise no_worker from None
    nthreads = sum((client.nthreads() or {}).values()) or 1
    window = max(8, 4 * nthreads)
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
            if not finished:  # nothing finished within the poll interval: is anyone working?
                if client.scheduler_info().get("workers"):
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
                    store_batch(batch, future.result())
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
                    store_batch(batch, future.result())
                else:
                    future.cancel()
        raise SweepInterrupted("interrupted") from None
    return failed
