"""Sweeps on a Dask cluster: a LocalCluster of 2 worker processes, on loopback, started and closed here.

The records must be bit-identical to the local sweep's and to chunks merged;
a worker killed mid-sweep loses nothing (its batch is retried elsewhere);
an unreachable scheduler, or one that hangs mid-sweep, is one line within a
bounded time; a sweep runs over TLS; a worker's result is never unpickled,
is checked before it is stored, and ``--verify`` replays runs of it.
"""

import json
import os
import signal
import time

import pytest

from flatdesign.cli import main
from flatdesign.simulation import sweeps as mc
from flatdesign.simulation.design import load_design
from flatdesign.simulation.sweeps import run as sweep_run
from flatdesign.simulation.sweeps.records import record_layout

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
    columns, killed = sweep_run.batch_columns, []

    def kill_after_first_batch(job, out):
        if not killed:
            os.kill(victim, signal.SIGKILL)
            killed.append(victim)
        return columns(job, out)
    monkeypatch.setattr(sweep_run, "batch_columns", kill_after_first_batch)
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
    # An HTTP/1.1 server's first 8 bytes, read as Dask's frame count, asked numpy for 3.07 EiB: the message
    # said "MemoryError: Unable to allocate 3.07 EiB"; now it says what answered.
    (b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n", "not the Dask protocol"),
    (b"HTTP/1.0 400 Bad Request\r\nContent-Length: 0\r\n\r\n", "not the Dask protocol"),
    (bytes(range(256)) * 4, "not the Dask protocol"),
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
    assert code == 2 and len(err) == 1 and needle in err[0], err
    assert not any(word in err[0].lower() for word in ("memory", "allocate", "eib")), err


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
    assert len(err) == 1 and f"expected an address like tls://host:8786 or tcp://host:8786, got {address!r}" in err[0], err
    assert unraisable == []


def test_a_cluster_without_workers_is_one_line_after_the_no_worker_timeout(capsys, monkeypatch):
    from dask.distributed import LocalCluster

    from flatdesign.simulation.sweeps import engine as se
    monkeypatch.setattr(se, "NO_WORKER_TIMEOUT_S", 0.5)
    with LocalCluster(n_workers=0, processes=True, host="127.0.0.1", dashboard_address=":0",
                      silence_logs=50) as lc:
        code = main(["sweep", "--runs", "2", "--duration", "1", "--scheduler", lc.scheduler_address])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "expected at least one worker on the cluster within 0.5 s" in err[0], err
    assert err[0].endswith("(give --records FILE to keep the finished runs)"), err  # not the temporary file


def test_a_tls_address_without_a_tls_configuration_is_one_line(capsys):
    """distributed raises a TypeError there (not an OSError): it used to end in a traceback."""
    assert main(["sweep", "--runs", "2", "--scheduler", "tls://127.0.0.1:1", "--scheduler-timeout", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expected TLS certificates for tls://127.0.0.1:1" in err[0], err


# --- TLS ---------------------------------------------------------------------------------------------

def _tls_files(directory):
    """A CA and one certificate it signed (for the scheduler, the workers and the client), made with openssl."""
    import shutil
    import subprocess
    if shutil.which("openssl") is None:
        pytest.skip("no openssl to make the test certificates (and no cryptography package)")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    ca, ca_key, cert, key = (str(directory / n) for n in ("ca.pem", "ca.key", "node.pem", "node.key"))
    for cmd in (["req", "-x509", *ec, "-keyout", ca_key, "-out", ca, "-days", "2", "-subj", "/CN=flatdesign-test-ca"],
                ["req", *ec, "-keyout", key, "-out", str(directory / "node.csr"), "-subj", "/CN=127.0.0.1"],
                ["x509", "-req", "-in", str(directory / "node.csr"), "-CA", ca, "-CAkey", ca_key, "-CAcreateserial",
                 "-out", cert, "-days", "2"]):
        subprocess.run(["openssl", *cmd], check=True, capture_output=True, timeout=60)
    return ca, cert, key


def test_a_sweep_over_tls_is_bit_identical_and_plain_clients_are_refused(tmp_path, capsys):
    """The connection is really tls:// (in-process workers, processes=False, but real TLS sockets)."""
    from dask.distributed import Client, LocalCluster
    from distributed.security import Security
    ca, cert, key = _tls_files(tmp_path)
    security = Security(tls_ca_file=ca, tls_scheduler_cert=cert, tls_scheduler_key=key, tls_worker_cert=cert,
                        tls_worker_key=key, tls_client_cert=cert, tls_client_key=key, require_encryption=True)
    design = load_design("default")
    local = mc.sweep(design, runs=12, seed=3, spec=SPEC, progress=False)
    out = tmp_path / "tls.json"
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tls://", host="127.0.0.1",
                      security=security, dashboard_address=":0", silence_logs=50) as lc:
        address = lc.scheduler_address
        assert address.startswith("tls://")
        with Client(address, security=security, set_as_default=False) as client:  # the Python API, a user's client
            on_cluster = mc.sweep(design, runs=12, seed=3, spec=SPEC, scheduler=client, batch=4, progress=False)
        assert json.dumps(on_cluster.records) == json.dumps(local.records)
        code = main(["sweep", "--runs", "12", "--seed", "3", "--duration", "10", "--chunk", "1/1", "--scheduler",
                     address, "--tls-ca-file", ca, "--tls-cert", cert, "--tls-key", key, "--output", str(out)])
        assert code == 0, capsys.readouterr().err
        assert json.loads(out.read_text())["records"] == json.loads(json.dumps(local.to_dict()))["records"]
        capsys.readouterr()
        # without certificates, and in plain TCP, the scheduler is not reached: one line each
        assert main(["sweep", "--runs", "2", "--scheduler", address, "--scheduler-timeout", "2"]) == 2
        assert main(["sweep", "--runs", "2", "--scheduler", "tcp://" + address[6:], "--scheduler-timeout", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "expected TLS certificates" in err[0] and "within 2 s" in err[1], err


@pytest.mark.parametrize("flags, needle", [
    (["--tls-ca-file", "ca.pem", "--tls-cert", "c.pem"], "tls-ca-file: expected a tls:// --scheduler"),
    (["--scheduler", "tcp://127.0.0.1:1", "--tls-ca-file", "ca.pem", "--tls-cert", "c.pem"],
     "got --scheduler tcp://127.0.0.1:1"),
    (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", "ca.pem"], "tls-cert: expected --tls-ca-file and --tls-cert"),
    (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", "ca.pem", "--tls-cert", "notpem.txt"],
     "tls-cert: notpem.txt: expected a PEM file"),
    (["--scheduler", "tls://127.0.0.1:1", "--tls-ca-file", "missing.pem", "--tls-cert", "c.pem"], "tls-ca-file:"),
    (["--merge", "p.json", "--tls-cert", "c.pem"], "merge: expected no --tls-cert with --merge"),
    (["--verify", "2"], "verify: expected --merge FILE... or --scheduler ADDRESS with --verify"),
    (["--scheduler", "tcp://127.0.0.1:1", "--scheduler-timeout", "0"], "scheduler-timeout: expected"),
    (["--scheduler", "tcp://127.0.0.1:1", "--scheduler-timeout", "-1"], "scheduler-timeout: expected"),
    (["--scheduler", "tcp://127.0.0.1:1", "--scheduler-timeout", "1e9"], "scheduler-timeout: expected"),
    (["--scheduler", "tcp://127.0.0.1:1", "--verify", "3", "--runs", "2"], "verify: expected an integer"),
])
def test_tls_and_verify_flags_are_checked_before_anything_runs(tmp_path, monkeypatch, capsys, flags, needle):
    monkeypatch.chdir(tmp_path)
    for name in ("ca.pem", "c.pem"):
        (tmp_path / name).write_text("-----BEGIN CERTIFICATE-----\nAA==\n-----END CERTIFICATE-----\n")
    (tmp_path / "notpem.txt").write_text("hello\n")
    assert main(["sweep", *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


# --- what a worker sends back ------------------------------------------------------------------------

_MARK_ENV = "FLATDESIGN_TEST_HOSTILE_MARK"


class _RunsCodeWhenUnpickled:
    """What a hostile worker sends: unpickling it creates a file (it could as well run a shell command)."""

    def __init__(self, mark):
        self.mark = mark

    def __reduce__(self):
        import pathlib
        return (pathlib.Path.touch, (pathlib.Path(self.mark),))


def _turn_hostile(mark, tamper_metric=None):
    """Run on a worker: its results go out pickled (Dask's own serializer list ignored), or tampered but well formed."""
    import sys

    import distributed.protocol  # noqa: F401 - loads the module the next line patches

    from flatdesign.simulation.sweeps import engine as se
    ser = sys.modules["distributed.protocol.serialize"]
    saved = {"serialize": ser.serialize, "run": se._run_batch}
    sys.modules[__name__]._saved = saved
    if tamper_metric is None:
        ser.serialize = lambda x, serializers=None, *a, **k: saved["serialize"](x, ("pickle",), *a, **k)
        se._run_batch = lambda job, start, count, stride: _RunsCodeWhenUnpickled(mark)
        return
    import numpy as np

    def false_records(job, start, count, stride):
        tag, s, c, values, ints, traces = saved["run"](job, start, count, stride)
        if tamper_metric == "index":  # the records of other runs than asked for: refused before they are stored
            return tag, s, c, values, (np.frombuffer(ints, "<i8") + np.tile([1, 0, 0, 0], c)).tobytes(), traces
        v = np.frombuffer(values, "<f8").reshape(count, -1).copy()
        pos = 0
        for name, width in job.fields:
            if name == tamper_metric:
                v[:, pos] *= 0.9  # plausible, within every range: only a replay can tell
            pos += width
        return tag, s, c, v.tobytes(), ints, traces
    se._run_batch = false_records


def _restore_worker():
    import sys

    from flatdesign.simulation.sweeps import engine as se
    saved = sys.modules[__name__]._saved
    sys.modules["distributed.protocol.serialize"].serialize = saved["serialize"]
    se._run_batch = saved["run"]


def test_a_worker_that_sends_a_pickle_runs_no_code_in_the_sweep(cluster, tmp_path, capsys):
    """The result is read with msgpack only: the pickle is refused unread, one line naming the batch and worker."""
    lc, client = cluster
    mark = tmp_path / "code-ran-here"
    client.run(_turn_hostile, str(mark))
    try:
        code = main(["sweep", "--runs", "4", "--duration", "1", "--batch", "2", "--scheduler", lc.scheduler_address])
    finally:
        client.run(_restore_worker)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "scheduler: batch of runs " in err[0] and "expected a result readable as msgpack" in err[0], err
    assert "from tcp://127.0.0.1:" in err[0], err  # the worker that sent it
    assert not mark.exists()


def test_a_worker_that_sends_other_runs_records_is_refused_before_they_are_stored(cluster, tmp_path, capsys):
    lc, client = cluster
    records = tmp_path / "sweep.rec"
    client.run(_turn_hostile, "", "index")
    try:
        code = main(["sweep", "--runs", "4", "--duration", "1", "--batch", "2", "--scheduler", lc.scheduler_address,
                     "--records", str(records)])
    finally:
        client.run(_restore_worker)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "scheduler: batch of runs " in err[0], err
    assert "expected run indices " in err[0] and "from tcp://127.0.0.1:" in err[0], err
    from flatdesign.simulation.sweeps.records import RecordStore
    layout = record_layout(mc.batch_job(load_design("default"), 0, mc.SweepSpec(duration=1.0)))
    store = RecordStore.open(str(records), layout)
    try:
        assert store.done_count() == 0  # nothing of it was stored
    finally:
        store.close()


def test_verify_replays_runs_of_a_dask_sweep_and_finds_a_false_record(cluster, capsys):
    lc, client = cluster
    args = ["sweep", "--runs", "6", "--seed", "2", "--duration", "2", "--scheduler", lc.scheduler_address,
            "--verify", "2", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["verified_runs"] == sorted(mc.verify_indices(2, 6, 2)) and out["verify_rtol"] == mc.VERIFY_RTOL
    client.run(_turn_hostile, "", "iae_m_s")
    try:
        code = main(args)
    finally:
        client.run(_restore_worker)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "verify: run " in err[0] and ": iae_m_s: expected" in err[0], err


def _job_and_payload(start=3, count=4, stride=None):
    from flatdesign.simulation.sweeps import engine as se
    job = mc.batch_job(load_design("default"), 11, mc.SweepSpec(duration=2.0))
    return job, se.Batch(0, start, count), list(se._run_batch(job, start, count, stride))


def _tampered(job, payload, edit):
    """``payload`` with its arrays edited by ``edit(values, ints, cols)`` (cols: field -> column slice)."""
    import numpy as np
    values = np.frombuffer(payload[3], "<f8").reshape(payload[2], -1).copy()
    ints = np.frombuffer(payload[4], "<i8").reshape(payload[2], 4).copy()
    cols, pos = {}, 0
    for name, width in job.fields:
        cols[name] = values[:, pos:pos + width]
        pos += width
    edit(values, ints, cols)
    return payload[:3] + [values.tobytes(), ints.tobytes()] + payload[5:]


def _diverge_row_0(values, ints, cols):
    ints[0, 3] = 1
    for name, col in cols.items():
        if name not in ("initial_state", "plant", "saturated_fraction"):
            col[0] = float("nan")


_BAD_RESULTS = {
    "an int (the unpickled object of the report)": (lambda job, p: 7, "expected a batch result"),
    "another layout": (lambda job, p: ["flatdesign-batch-0"] + p[1:], "expected a batch result"),
    "relabelled runs": (lambda job, p: p[:1] + [p[1] + 1] + p[2:], "expected runs 3..6, got runs 4..7"),
    "short values": (lambda job, p: p[:3] + [p[3][:-8]] + p[4:], "values as"),
    "values not bytes": (lambda job, p: p[:3] + [list(p[3])] + p[4:], "values as"),
    "traces nobody asked for": (lambda job, p: p[:5] + [b"x"], "expected no traces"),
    "a run index changed": (lambda job, p: _tampered(job, p, lambda v, i, c: i.__setitem__((2, 0), 3)),
                            "run indices 3..6 in order"),
    "a negative seed": (lambda job, p: _tampered(job, p, lambda v, i, c: i.__setitem__((1, 1), -5)), "seeds in"),
    "unknown bits": (lambda job, p: _tampered(job, p, lambda v, i, c: i.__setitem__((0, 3), 9)), "outcome bits"),
    "diverged but metrics": (lambda job, p: _tampered(job, p, lambda v, i, c: i.__setitem__((0, 3), 1)),
                             "NaN (the run diverged)"),
    "a negative metric": (lambda job, p: _tampered(job, p, lambda v, i, c: c["max_error_m"].__setitem__(1, -1.0)),
                          "max_error_m of run 4 a finite number >= 0"),
    "an infinite metric": (lambda job, p: _tampered(job, p, lambda v, i, c: c["iae_m_s"].__setitem__(0, float("inf"))),
                           "iae_m_s of run 3"),
    "a fraction above 1": (lambda job, p: _tampered(job, p, lambda v, i, c: c["saturated_fraction"].__setitem__(2, 1.5)),
                           "saturated_fraction of run 5 a number in [0, 1]"),
    "a start beyond the offsets": (lambda job, p: _tampered(job, p, lambda v, i, c: c["initial_state"].__setitem__(
        (0, 0), c["initial_state"][0, 0] + 1.0)), "initial positions within 0.3 m"),
    "a heading beyond the offsets": (lambda job, p: _tampered(job, p, lambda v, i, c: c["initial_state"].__setitem__(
        (0, 2), 4.0)), "initial angles within 0.5 rad"),
    "a plant beyond the mismatch": (lambda job, p: _tampered(job, p, lambda v, i, c: c["plant"].__setitem__(
        (3, 1), c["plant"][3, 1] * 2)), "plant parameters within +-0.1"),
}


@pytest.mark.parametrize("case", sorted(_BAD_RESULTS))
def test_a_wrong_worker_result_is_refused_naming_the_batch(case):
    from flatdesign.errors import ParameterError
    from flatdesign.simulation.sweeps import engine as se
    job, batch, payload = _job_and_payload()
    make, needle = _BAD_RESULTS[case]
    with pytest.raises(ParameterError) as info:
        se.decode_batch(job, batch, make(job, payload), None, "tcp://10.0.0.9:4000")
    message = str(info.value)
    assert message.startswith("scheduler: batch of runs 3..6 from tcp://10.0.0.9:4000: ") and needle in message, message
    assert "\n" not in message


def test_an_honest_result_is_accepted_as_the_kernel_wrote_it():
    import numpy as np

    from flatdesign.simulation.sweeps import engine as se
    job, batch, payload = _job_and_payload(stride=7)
    out, direct = se.decode_batch(job, batch, payload, 7), job.run(3, 4, 7)
    assert np.array_equal(out.values, direct.values, equal_nan=True) and np.array_equal(out.ints, direct.ints)
    assert np.array_equal(out.traces, direct.traces)
    job, batch, payload = _job_and_payload()  # a diverged run: NaN metrics, only its saturation counted
    out = se.decode_batch(job, batch, _tampered(job, payload, _diverge_row_0))
    assert out.ints[0, 3] == 1 and np.isnan(out.values[0, -1])


# --- a scheduler that hangs ----------------------------------------------------------------------------

_SCHEDULER_SCRIPT = """
import sys, time
from dask.distributed import LocalCluster
with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://", host="127.0.0.1",
                  dashboard_address=":0", silence_logs=50) as lc:
    print(lc.scheduler_address, flush=True)
    time.sleep(600)
"""


# A healthy scheduler on this machine answers in milliseconds, a starved one on a loaded machine within a
# second or two; a stopped one never. Long enough for the first, and the sweep still ends soon after the stop.
HUNG_TIMEOUT_S = 5


def test_a_scheduler_that_hangs_mid_sweep_is_one_line_after_the_timeout(tmp_path, monkeypatch, capsys):
    """SIGSTOP the scheduler's process once the first batch is stored: the sweep's heartbeat gives up."""
    import subprocess
    import sys
    from pathlib import Path
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen([sys.executable, "-c", _SCHEDULER_SCRIPT], stdout=subprocess.PIPE, env=env, text=True)
    try:
        address = proc.stdout.readline().strip()
        assert address.startswith("tcp://"), address
        columns, stopped = sweep_run.batch_columns, []

        def stop_after_first_batch(job, out):
            if not stopped:
                os.kill(proc.pid, signal.SIGSTOP)
                stopped.append(proc.pid)
            return columns(job, out)
        monkeypatch.setattr(sweep_run, "batch_columns", stop_after_first_batch)
        records = tmp_path / "sweep.rec"
        code = main(["sweep", "--runs", "40", "--duration", "10", "--batch", "2", "--scheduler", address,
                     "--scheduler-timeout", f"{HUNG_TIMEOUT_S:g}", "--records", str(records)])
        assert stopped == [proc.pid]
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1, err
        assert f"expected the scheduler at {address} to answer within {HUNG_TIMEOUT_S:g} s (--scheduler-timeout)" in err[0], err
        assert f"runs finished before are in {records}: --resume {records} runs the others" in err[0], err
        # It hangs between the handshake and the first batch: the first call to it is bounded too.
        os.kill(proc.pid, signal.SIGCONT)
        from flatdesign.simulation.sweeps import engine as se
        connect = se.connect

        def stop_once_connected(*args, **kwargs):
            client = connect(*args, **kwargs)
            os.kill(proc.pid, signal.SIGSTOP)
            return client
        monkeypatch.setattr(se, "connect", stop_once_connected)
        assert main(["sweep", "--runs", "4", "--duration", "1", "--scheduler", address,
                     "--scheduler-timeout", f"{HUNG_TIMEOUT_S:g}"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        assert f"answer within {HUNG_TIMEOUT_S:g} s (--scheduler-timeout), got no answer when asked for its workers" in err[0]
        monkeypatch.setattr(se, "connect", connect)
        # and a new sweep is refused at its handshake, also within the timeout
        assert main(["sweep", "--runs", "2", "--scheduler", address, "--scheduler-timeout", f"{HUNG_TIMEOUT_S:g}"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "or a scheduler that hangs" in err[0], err
    finally:
        proc.kill()  # SIGKILL ends a stopped process too
        proc.wait(30)
