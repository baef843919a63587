"""Sweeps on a Dask cluster: a LocalCluster of 2 worker processes, on loopback, started and closed here.

The records must be bit-identical to the local sweep's and to chunks merged;
a worker killed mid-sweep loses nothing (its batch is retried elsewhere);
an unreachable scheduler is one line within a bounded time.
"""

import json
import os
import signal
import time

import pytest

from flatdesign.cli import main
from flatdesign.simulation import monte_carlo as mc
from flatdesign.simulation.design import load_design

distributed = pytest.importorskip("distributed")

SPEC = mc.SweepSpec(duration=10.0)


@pytest.fixture(scope="module")
def cluster():
    from dask.distributed import Client, LocalCluster
    # The dashboard on any free port: no warning when another cluster holds 8787.
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0", silence_logs=50) as lc, Client(lc, set_as_default=False) as client:
        client.wait_for_workers(2, timeout=60)
        yield lc, client


@pytest.mark.parametrize("name", ["default", "dynamic"])
def test_dask_records_are_bit_identical_to_local_and_to_merged_chunks(cluster, name):
    lc, client = cluster
    design = load_design(name)
    on_cluster = mc.sweep(design, runs=24, seed=5, spec=SPEC, scheduler=lc.scheduler_address, batch=5,
                          progress=False)
    local = mc.sweep(design, runs=24, seed=5, spec=SPEC, progress=False)
    assert json.dumps(on_cluster.records) == json.dumps(local.records)
    parts = [json.loads(json.dumps(mc.sweep(design, runs=24, seed=5, spec=SPEC, chunk=(i, 3), scheduler=client,
                                            progress=False).to_dict()))
             for i in (1, 2, 3)]
    merged = mc.merge_chunks(parts)
    assert merged["metrics"] == json.loads(json.dumps(local.summary()["metrics"]))
    # every worker process compiled (or loaded) the kernel once and ran batches
    pids = client.run(os.getpid)
    assert len(set(pids.values())) == 2 and set(pids.values()) != {os.getpid()}


def test_a_worker_killed_mid_sweep_loses_no_run(cluster, monkeypatch):
    """SIGKILL one worker process once the first batch is back: Dask reruns its batches elsewhere; nothing is lost."""
    lc, client = cluster
    design = load_design("default")
    spec = mc.SweepSpec(duration=60.0)
    local = mc.sweep(design, runs=40, seed=9, spec=spec, progress=False)
    victim = sorted(client.run(os.getpid).values())[0]
    columns, killed = mc._columns, []

    def kill_after_first_batch(job, out):
        if not killed:
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)
        return columns(job, out)
    monkeypatch.setattr(mc, "_columns", kill_after_first_batch)
    res = mc.sweep(design, runs=40, seed=9, spec=spec, scheduler=client, batch=2, progress=False)
    assert killed == [victim]
    assert json.dumps(res.records) == json.dumps(local.records)
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it


def test_unreachable_scheduler_is_one_line_exit_2_within_the_timeout(capsys):
    import socket
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.monotonic()
    code = main(["sweep", "--runs", "2", "--duration", "1", "--scheduler", f"tcp://127.0.0.1:{port}",
                 "--scheduler-timeout", "1"])
    elapsed = time.monotonic() - start
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and f"127.0.0.1:{port} within 1 s" in err[0], err
    assert elapsed < 30


class _Peer:
    """A loopback TCP server that is not a Dask scheduler: it accepts, then says ``reply`` (or nothing) and holds."""

    def __init__(self, reply: bytes | None, hold_s: float = 15.0):
        import socket
        import threading
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.sock.settimeout(hold_s)
        self.reply, self.hold_s = reply, hold_s
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    @property
    def address(self):
        return f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"

    def _serve(self):
        import contextlib
        with contextlib.suppress(OSError):
            conn, _ = self.sock.accept()
            with conn:
                if self.reply is not None:
                    conn.sendall(self.reply)
                self.done.wait(self.hold_s)  # then close: a client without a deadline would have hung so long

    def close(self):
        self.done.set()
        self.sock.close()
        self.thread.join(5)


@pytest.mark.parametrize("reply, needle", [
    (None, "got a connection but no Dask handshake"),  # e.g. a web server waiting for a request
    (b"HTTP/1.0 400 Bad Request\r\nContent-Length: 0\r\n\r\n", "is it a Dask scheduler's address"),
])
def test_a_peer_that_is_not_a_scheduler_is_one_line_within_the_timeout(capsys, monkeypatch, reply, needle):
    """The handshake is bounded too (distributed bounds only the connection), and a garbage answer is no
    'more memory than is available'; the scheduler is tried before the design is even loaded."""
    import flatdesign.simulation.design

    def boom(*args, **kwargs):
        raise AssertionError("loaded the design before the scheduler answered")
    monkeypatch.setattr(flatdesign.simulation.design, "load_design", boom)
    peer = _Peer(reply)
    try:
        code = main(["sweep", "--runs", "2", "--scheduler", peer.address, "--scheduler-timeout", "1"])
    finally:
        peer.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and needle in err[0] and "memory" not in err[0], err


@pytest.mark.parametrize("address", ["foo", "tcp://[::1", "tcp://127.0.0.1:99999", " "])
def test_a_malformed_address_is_one_line_and_builds_no_client(capsys, monkeypatch, address):
    """No half-built Client whose __del__ prints a traceback when it is collected."""
    import gc
    import sys
    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    assert main(["sweep", "--runs", "2", "--scheduler", address, "--scheduler-timeout", "1"]) == 2
    gc.collect()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expected the address of a Dask scheduler (tcp://host:8786)" in err[0], err
    assert unraisable == []


def test_a_cluster_without_workers_is_one_line_after_the_no_worker_timeout(capsys, monkeypatch):
    from dask.distributed import LocalCluster

    from flatdesign.simulation import sweep_engine
    monkeypatch.setattr(sweep_engine, "NO_WORKER_TIMEOUT_S", 0.5)
    with LocalCluster(n_workers=0, processes=True, host="127.0.0.1", dashboard_address=":0",
                      silence_logs=50) as lc:
        code = main(["sweep", "--runs", "2", "--duration", "1", "--scheduler", lc.scheduler_address])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "expected at least one worker on the cluster within 0.5 s" in err[0], err


def test_a_tls_address_without_a_tls_configuration_is_one_line(capsys):
    """distributed raises a TypeError there (not an OSError): it used to end in a traceback."""
    assert main(["sweep", "--runs", "2", "--scheduler", "tls://127.0.0.1:1", "--scheduler-timeout", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "TLS" in err[0] and "Traceback" not in err[0], err
