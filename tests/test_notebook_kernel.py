"""The reports' notebook runner: no lost kernel reply, and a stalled kernel fails in one line.

The lost reply is reproduced exactly as it happened in ``make report`` on a loaded machine: the
client waits for a reply on the shell channel, the reply arrives while the event loop is busy,
and the client sends on that channel (nbclient's echo of an ``Output`` widget) before the loop
looks again. The send consumes ZeroMQ's edge-triggered wake-up, so a stock channel waits until its
timeout; :class:`RearmingChannel` must deliver the reply at once.
"""

from __future__ import annotations

import asyncio
import select
import time

import nbformat
import pytest
import zmq
import zmq.asyncio
from jupyter_client.session import Session

from flatdesign.errors import NotebookStallError
from flatdesign.report import notebook_kernel

# Generous: the fixed channel answers in milliseconds; the stock one never does (no timeout given).
REPLY_WAIT_S = 20.0
# Long enough for libzmq to process the reply's wake-up command inside the send (it throttles
# command processing to about once a millisecond).
LOOP_BUSY_S = 0.05
STALL_S = 3.0  # the watchdog's window in these tests (60 s in the reports)


def _notebook(path, *sources):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(s) for s in sources]
    nbformat.write(nb, path)
    return path


async def _reply_during_a_send(channel_class):
    plain = zmq.Context()
    kernel_side = plain.socket(zmq.ROUTER)
    port = kernel_side.bind_to_random_port("tcp://127.0.0.1")
    client_side = zmq.asyncio.Context.shadow(plain.underlying).socket(zmq.DEALER)
    client_side.connect(f"tcp://127.0.0.1:{port}")
    session = Session(key=b"test")
    channel = channel_class(client_side, session)
    try:
        channel.send(session.msg("execute_request", {}))
        assert kernel_side.poll(int(REPLY_WAIT_S * 1000)), "the request never reached the kernel side"
        ident = kernel_side.recv_multipart()[0]
        waiting = asyncio.ensure_future(channel.get_msg(timeout=None))
        await asyncio.sleep(LOOP_BUSY_S)  # the client is now waiting for the reply, its pipe empty
        session.send(kernel_side, "execute_reply", {"status": "ok"}, ident=ident)
        # the loop is busy (this coroutine does not yield): wait, without consuming it, until the
        # reply's wake-up is pending on the socket's file descriptor
        assert select.select([client_side.FD], [], [], REPLY_WAIT_S)[0], "the reply never signalled"
        time.sleep(LOOP_BUSY_S)
        channel.send(session.msg("comm_msg", {}))  # nbclient's Output-widget echo
        done, _ = await asyncio.wait({waiting}, timeout=REPLY_WAIT_S)
        return waiting.result()["msg_type"] if done else None
    finally:
        if not waiting.done():
            waiting.cancel()
            await asyncio.gather(waiting, return_exceptions=True)
        client_side.close(linger=0)
        kernel_side.close(linger=0)
        plain.term()


def test_a_reply_that_arrives_during_a_send_wakes_the_waiting_client():
    assert asyncio.run(_reply_during_a_send(notebook_kernel.RearmingChannel)) == "execute_reply"


def test_notebooks_run_on_the_rearming_kernel_client(tmp_path, monkeypatch):
    seen = []
    original = notebook_kernel.StallWatchingClient.async_execute_cell

    async def spy(self, *args, **kwargs):
        seen.append(type(self.kc))
        return await original(self, *args, **kwargs)

    monkeypatch.setattr(notebook_kernel.StallWatchingClient, "async_execute_cell", spy)
    notebook_kernel.execute_notebook(_notebook(tmp_path / "one.ipynb", "1 + 1"), cell_timeout_s=600)
    assert seen == [notebook_kernel.RearmingKernelClient]


def test_a_cell_waiting_on_an_idle_kernel_fails_in_one_line_naming_notebook_and_cell(tmp_path):
    nb = _notebook(tmp_path / "stalls.ipynb", "x = 1", "import time\ntime.sleep(120)")
    with pytest.raises(NotebookStallError) as info:
        notebook_kernel.execute_notebook(nb, cell_timeout_s=120, stall_s=STALL_S)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("stalls.ipynb: cell 1 ('import time'): no reply and an idle kernel for 3 s"), message


def test_a_computing_cell_is_not_taken_for_a_stall(tmp_path):
    # busy for longer than the window: its CPU time moves, so it is not a stall
    busy = f"import time\nend = time.monotonic() + {3 * STALL_S}\nwhile time.monotonic() < end:\n    pass\nprint('done')"
    nb = _notebook(tmp_path / "busy.ipynb", busy)
    ran = notebook_kernel.execute_notebook(nb, cell_timeout_s=600, stall_s=STALL_S)
    assert ran.cells[0].outputs[0]["text"] == "done\n"


def test_a_quiet_cell_of_a_child_process_is_not_taken_for_a_stall(tmp_path):
    # the kernel waits on a child that computes (as a notebook waits on gcc): the tree's CPU moves
    child = f"import subprocess, sys\nsubprocess.run([sys.executable, '-c', {_spin(3 * STALL_S)!r}], check=True)\nprint('done')"
    nb = _notebook(tmp_path / "child.ipynb", child)
    ran = notebook_kernel.execute_notebook(nb, cell_timeout_s=600, stall_s=STALL_S)
    assert ran.cells[0].outputs[0]["text"] == "done\n"


def _spin(seconds: float) -> str:
    return f"import time\nend = time.monotonic() + {seconds}\nwhile time.monotonic() < end:\n    pass"


def test_the_trees_cpu_keeps_a_child_that_ended():
    """A child's CPU stays in the tree once it ends (its parent's cutime): the time never moves backwards,
    which made a cell whose child had just finished look idle (seen as 'its CPU time moved -3.95 s')."""
    import os
    import subprocess
    import sys
    spin = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.5:\n    pass"
    before = notebook_kernel._process_tree_cpu_s(os.getpid())
    subprocess.run([sys.executable, "-c", spin], check=True)
    after = notebook_kernel._process_tree_cpu_s(os.getpid())
    assert after - before >= 0.45  # the child's half second, now in this process's cutime
