"""Execute a notebook headless on a private kernel that cannot lose a reply, and never wait on a stall.

:func:`execute_notebook` is what the reports run each notebook through. Three things set it apart
from a bare ``nbclient.NotebookClient``:

* **The kernel talks over Unix sockets in a private (0700) directory** (:func:`kernel_socket_dir`):
  over localhost TCP any local user could reach it.
* **No reply is lost** (:class:`RearmingKernelClient`). ``jupyter_client``'s ``Session.send`` writes
  through a synchronous *shadow* of the client's asyncio socket. ZeroMQ's file descriptor is
  edge-triggered: any operation on a socket may consume the signal that a message arrived, and the
  user must then re-read ``zmq.EVENTS`` (libzmq's ``ZMQ_FD`` contract). The shadow send does not, so
  a reply that arrives while the client sends, and while the event loop is not looking, sits in
  the socket with nothing to wake the waiting coroutine until that wait times out. nbclient sends on
  the shell channel while it waits for a cell's reply whenever the cell writes into an ipywidgets
  ``Output`` (it echoes the captured outputs back to the kernel), so on a loaded machine such a
  cell waited the whole cell timeout, 600 s, and then went on. Re-reading ``zmq.EVENTS`` through
  the asyncio socket after every send is pyzmq's documented way to hand it back the signal.
* **A stall fails in one line** (:class:`StallWatchingClient`): while a cell runs, a watchdog samples
  the CPU time of the kernel and of every process under it and the time of the last message from
  it. After ``stall_s`` seconds with neither (less than :data:`IDLE_CPU_FRACTION` of one core and
  no message), the cell fails with :class:`~flatdesign.errors.NotebookStallError` naming the
  notebook and the cell, instead of waiting out the cell timeout. A cell that sleeps that long
  without computing is taken for a stall too; none of the project's notebooks does.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import tempfile
import time
from pathlib import Path

import zmq
from jupyter_client.asynchronous import AsyncKernelClient
from jupyter_client.channels import AsyncZMQSocketChannel
from nbclient import NotebookClient
from nbclient.exceptions import DeadKernelError
from traitlets import Type
from traitlets.config import Config

from flatdesign.errors import NotebookStallError

__all__ = ["IDLE_CPU_FRACTION", "STALL_S", "RearmingKernelClient", "StallWatchingClient", "execute_notebook",
           "kernel_socket_dir"]

#: Seconds with an idle kernel and no message from it after which a cell is taken for stalled.
STALL_S = 60.0
#: Below this share of one core over the window, the kernel and its children count as idle.
IDLE_CPU_FRACTION = 0.01
#: How often the watchdog samples the kernel.
WATCH_INTERVAL_S = 1.0
#: Longest Unix socket path (sun_path is 108 bytes on Linux, 104 on the BSDs), with room for the port suffix.
MAX_SOCKET_PATH = 100


def kernel_socket_dir():
    """A private (0700) temporary directory for the notebook kernel's Unix sockets, or a null context.

    A temporary directory too deep for a socket path falls back to ``/tmp``; without Unix sockets
    (Windows) the kernel keeps TCP.
    """
    if os.name != "posix":
        return contextlib.nullcontext(None)
    base = tempfile.gettempdir()
    longest = os.path.join(base, "flatdesign-kernel-" + "x" * 8, "kernel-99999")
    if len(longest.encode()) > MAX_SOCKET_PATH:
        base = "/tmp"
    return tempfile.TemporaryDirectory(prefix="flatdesign-kernel-", dir=base)


class RearmingChannel(AsyncZMQSocketChannel):
    """An asyncio channel that hands the socket's wake-up back after each send, and notes each message.

    ``last_message_at`` is the ``time.monotonic()`` of the last message received (the watchdog's
    sign of life).
    """

    def __init__(self, socket, session, loop=None):
        super().__init__(socket, session, loop)
        self.last_message_at = time.monotonic()

    def send(self, msg):
        super().send(msg)
        # The shadow send may have consumed the signal of a message that arrived meanwhile; reading
        # EVENTS through the asyncio socket reschedules its waiters if one is ready.
        self.socket.get(zmq.EVENTS)

    async def get_msg(self, timeout=None):
        msg = await super().get_msg(timeout)
        self.last_message_at = time.monotonic()
        return msg


class RearmingKernelClient(AsyncKernelClient):
    """nbclient's kernel client with :class:`RearmingChannel` on every ZeroMQ channel."""

    shell_channel_class = Type(RearmingChannel)
    iopub_channel_class = Type(RearmingChannel)
    stdin_channel_class = Type(RearmingChannel)
    control_channel_class = Type(RearmingChannel)


def _process_tree_cpu_s(pid: int) -> float:
    """User plus system CPU seconds of ``pid`` and every process below it (Linux ``/proc``).

    A live process counts its own time; one that ended and was waited for counts in its
    parent's ``cutime``/``cstime``. Without those, the tree's CPU would drop when a child
    ends (a finished ``gcc`` would make a busy cell look idle, the time moving backwards).
    """
    tick = os.sysconf("SC_CLK_TCK")
    total, todo, seen = 0.0, [pid], set()
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        try:
            with open(f"/proc/{p}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            # utime, stime, cutime, cstime (fields 14 to 17 of proc(5), counted after the state)
            total += sum(int(v) for v in fields[11:15]) / tick
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as f:
                    todo.extend(int(c) for c in f.read().split())
        except (OSError, ValueError, IndexError):
            continue  # the process ended meanwhile
    return total


class StallWatchingClient(NotebookClient):
    """A ``NotebookClient`` whose cells fail in one line when the kernel stalls (see the module docstring).

    Parameters
    ----------
    nb : nbformat.NotebookNode
    name : str
        The notebook's name, for the error.
    stall_s : float
        Seconds without kernel CPU and without a message after which a cell is stalled.
    **kw
        Passed to ``NotebookClient``.
    """

    def __init__(self, nb, name: str, stall_s: float = STALL_S, **kw):
        super().__init__(nb, **kw)
        self.notebook_name = name
        self.stall_s = stall_s
        self._running_cell, self._stall = (0, None), None

    def _kernel_pid(self):
        provisioner = getattr(self.km, "provisioner", None)
        process = getattr(provisioner, "process", None)
        return getattr(process, "pid", None)

    def _last_message_at(self) -> float:
        channels = (self.kc.shell_channel, self.kc.iopub_channel)
        return max(getattr(c, "last_message_at", 0.0) for c in channels)

    def _stalled(self, samples, pid) -> str | None:
        """The stall message once ``stall_s`` passed with an idle kernel tree and no message, else None."""
        now, cpu = time.monotonic(), _process_tree_cpu_s(pid)
        samples.append((now, cpu))
        while len(samples) > 1 and now - samples[1][0] >= self.stall_s:
            samples.pop(0)  # keep the oldest sample at least stall_s old
        start, cpu0 = samples[0]
        # a drop is a process of the tree that ended before its parent waited for it: activity, not idleness
        idle = now - start >= self.stall_s and 0.0 <= cpu - cpu0 < IDLE_CPU_FRACTION * (now - start)
        if not idle or now - self._last_message_at() < self.stall_s:
            return None
        index, cell = self._running_cell
        source = cell.source.strip().splitlines()
        first = source[0][:60] if source else ""
        return (f"{self.notebook_name}: cell {index} ({first!r}): no reply and an idle kernel "
                f"for {self.stall_s:.0f} s (its CPU time moved {cpu - cpu0:.2f} s)")

    async def _async_poll_kernel_alive(self) -> None:
        # nbclient runs this beside every cell and cancels the wait for the reply when the kernel
        # dies; a stall ends that wait the same way, so nbclient tidies up its own tasks.
        pid = self._kernel_pid()
        # without /proc's lists of children the CPU of a child (gcc) is not seen: no watch then
        watch = pid is not None and os.path.exists(f"/proc/{pid}/task/{pid}/children")
        samples = [(time.monotonic(), _process_tree_cpu_s(pid))] if watch else []
        while True:
            await asyncio.sleep(WATCH_INTERVAL_S)
            try:
                await self._async_check_alive()
            except DeadKernelError:
                self.task_poll_for_reply.cancel()
                return
            self._stall = self._stalled(samples, pid) if watch else None
            if self._stall is not None:
                self.task_poll_for_reply.cancel()
                return

    async def async_execute_cell(self, cell, cell_index, execution_count=None, store_history=True):
        self._running_cell, self._stall = (cell_index, cell), None
        try:
            return await super().async_execute_cell(cell, cell_index, execution_count, store_history)
        except DeadKernelError:
            if self._stall is not None:
                raise NotebookStallError(self._stall) from None
            raise


def execute_notebook(path: Path, cell_timeout_s: float, kernel_name: str = "python3", stall_s: float = STALL_S):
    """Execute the notebook at ``path`` headless and return it with its outputs.

    Parameters
    ----------
    path : Path
    cell_timeout_s : float
        nbclient's limit for one cell.
    kernel_name : str
    stall_s : float
        See :class:`StallWatchingClient`.

    Returns
    -------
    nbformat.NotebookNode

    Raises
    ------
    nbclient.exceptions.CellExecutionError
        A cell raised.
    NotebookStallError
        A cell waited ``stall_s`` on an idle kernel.
    """
    import nbformat  # optional: the notebooks extra

    nb = nbformat.read(path, as_version=4)
    os.environ["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    with kernel_socket_dir() as private:
        config = Config()
        config.KernelManager.client_factory = RearmingKernelClient
        if private is not None:
            config.KernelManager.transport = "ipc"
            config.KernelManager.ip = os.path.join(private, "kernel")
        client = StallWatchingClient(nb, path.name, stall_s=stall_s, timeout=cell_timeout_s, kernel_name=kernel_name,
                                     config=config, resources={"metadata": {"path": str(path.parent)}})
        client.execute()  # raises CellExecutionError on any cell error
    return nb
