"""Sweeps at the cost limit: draws, noise, disturbance and metrics in the compiled batch kernel; streamed records.

The batch kernel (``fd_batch``) must draw exactly what ``sample_run``,
``MeasurementNoise.samples`` and ``Disturbance.samples`` draw, and score a
run as ``tracking_metrics`` does; the records file must survive an
interrupt, a torn row and a resume, with the same result as one sweep.
"""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flatdesign.cli import main
from flatdesign.errors import DesignFileError, ParameterError
from flatdesign.limits import MAX_RUNS, SEED_MAX
from flatdesign.simulation import sweeps as mc
from flatdesign.simulation.design import design_from_dict, load_design
from flatdesign.simulation.metrics import simulation_metrics
from flatdesign.simulation.noise import Disturbance, MeasurementNoise
from flatdesign.simulation.sweeps import sampling
from flatdesign.simulation.sweeps.records import RecordStore, read_header, record_layout

#: The compiled metrics against tracking_metrics on the same trajectory: only the sums may differ,
#: compensated summation (C) against numpy's pairwise summation, far below this.
METRIC_RTOL = 1e-12
SHORT = mc.SweepSpec(duration=10.0)
PLANTS = ("default", "dynamic")


@pytest.fixture(scope="module", params=PLANTS)
def plant_design(request):
    return load_design(request.param)


def _fields(job, out, i):
    values, pos = {}, 0
    for name, width in job.fields:
        values[name] = out.values[i, pos:pos + width]
        pos += width
    return values


@pytest.mark.parametrize("seed, start", [(0, 0), (7, 3), (2**32 + 5, 2**31 + 11), (SEED_MAX, MAX_RUNS - 3)])
def test_batch_draws_are_those_of_sample_run(plant_design, seed, start):
    """Seeds of one and two 32-bit words, run indices up to MAX_RUNS: the same draws, bit for bit."""
    job = mc.batch_job(plant_design, seed, mc.SweepSpec(duration=0.05))
    out = job.run(start, 3)
    for i in range(3):
        sample = mc.sample_run(plant_design, seed, start + i)
        got = _fields(job, out, i)
        assert out.ints[i, :3].tolist() == [sample.index, sample.noise_seed, sample.disturbance_seed]
        assert got["initial_state"].tolist() == list(sample.initial_state)
        assert got["plant"].tolist() == [sample.plant[k] for k in plant_design.plant.physical_keys]


def _python_run(design, spec, seed, index):
    """The reference path: the per-run kernel on NumPy's noise, scored by tracking_metrics."""
    runner = sampling._Runner(design, spec, None)  # the batch kernel's default plant step
    record, _ = runner.run(seed, index)
    return record


def _assert_metrics_agree(job, out, i, record):
    got = _fields(job, out, i)
    bits = int(out.ints[i, 3])
    assert bool(bits & 1) == record["diverged"] and bool(bits & 2) == record["settled"]
    assert bool(bits & 4) == record["actuator_limit_respected"]
    # the trajectory is bit-identical: maxima and times agree exactly
    for key in ("max_error_m", "max_error_per_channel_m", "peak_actuators", "settling_time_s", "saturated_fraction",
                "max_actuator_fraction"):
        assert np.array_equal(got[key], np.atleast_1d(record[key])), key
    for key in ("steady_state_mean_error_m", "iae_m_s", "actuator_energy"):
        want = np.atleast_1d(np.asarray(record[key], dtype=float))
        assert np.allclose(got[key], want, rtol=METRIC_RTOL, atol=0.0, equal_nan=True), key


def test_batch_metrics_are_tracking_metrics(plant_design):
    seed = 11
    job = mc.batch_job(plant_design, seed, SHORT)
    out = job.run(0, 4)
    for i in range(4):
        _assert_metrics_agree(job, out, i, _python_run(plant_design, SHORT, seed, i))


@pytest.mark.parametrize("disturbance", [
    Disturbance(type="gaussian", std=(0.05, 0.03), bandwidth_hz=0.5, channels=2),
    Disturbance(type="gaussian", std=(0.05, 0.03), bandwidth_hz=0.005, channels=2),
    Disturbance(type="step", value=(0.05, -0.03), time=3.0, channels=2),
], ids=["filtered-0.5Hz", "filtered-0.005Hz", "step"])
def test_batch_disturbance_and_noise_are_the_designs(disturbance):
    """The design's own noise and disturbance models (filtered Gaussian starts in its stationary state)."""
    design = dataclasses.replace(load_design("default"), disturbance=disturbance,
                                 noise=MeasurementNoise(std=(0.001, 0.0, 0.01), seed=3, states=3))
    job = mc.batch_job(design, 5, SHORT)
    out = job.run(2, 2)
    for i in range(2):
        _assert_metrics_agree(job, out, i, _python_run(design, SHORT, 5, 2 + i))


def test_replay_reproduces_a_sweep_run_in_the_accurate_simulator(plant_design):
    res = mc.sweep(plant_design, runs=3, seed=2, spec=SHORT, progress=False)
    rec = res.records[2]
    _, sim = mc.replay(plant_design, 2, 2, SHORT)
    replayed = simulation_metrics(sim)
    for key in ("max_error_m", "peak_actuators", "settling_time_s", "settled", "saturated_fraction"):
        assert replayed[key] == rec[key], key
    assert replayed["iae_m_s"] == pytest.approx(rec["iae_m_s"], rel=METRIC_RTOL)


def test_batching_and_threads_do_not_change_a_record():
    design = load_design("default")
    ref = mc.sweep(design, runs=9, seed=4, spec=SHORT, workers=1, batch=9, progress=False)
    for workers, batch in ((2, 1), (2, 4)):
        res = mc.sweep(design, runs=9, seed=4, spec=SHORT, workers=workers, batch=batch, progress=False)
        assert json.dumps(res.records) == json.dumps(ref.records)
    part = mc.sweep(design, runs=9, seed=4, spec=SHORT, indices=[7, 2, 3], progress=False)
    assert json.dumps(part.records) == json.dumps([ref.records[k] for k in (7, 2, 3)])


def test_records_file_equals_memory_and_resume_reruns_missing_and_torn_rows(tmp_path, capsys):
    design = load_design("default")
    path = tmp_path / "sweep.rec"
    mem = mc.sweep(design, runs=12, seed=3, spec=SHORT, progress=False, batch=5)
    disk = mc.sweep(design, runs=12, seed=3, spec=SHORT, progress=False, batch=5, records=path)
    assert json.dumps(disk.records) == json.dumps(mem.records) and disk.summary()["metrics"] == mem.summary()["metrics"]
    layout = disk.store.layout
    disk.store.close()
    # an interrupted sweep: two runs never finished, one torn (its numbers changed after its checksum)
    store = RecordStore.open(path, layout)
    store.clear(np.isin(np.arange(12), [4, 9]))
    head = store.header
    off = {c[0]: c[3] for c in head["columns"]}["max_error_m"]
    os.pwrite(store._fd, np.array([1.0]).tobytes(), off + 8 * 6)
    assert store.done_count() == 9 and store.flagged_but_invalid() == 1
    store.close()
    resumed = mc.sweep(design, runs=12, seed=3, spec=SHORT, progress=False, resume=path)
    assert "1 records" in capsys.readouterr().err
    assert json.dumps(resumed.records) == json.dumps(mem.records)
    with pytest.raises(ParameterError, match=r"expected --runs 12 .* got --runs 13"):
        mc.sweep(design, runs=13, seed=3, spec=SHORT, progress=False, resume=path)
    with pytest.raises(ParameterError, match="seed"):
        mc.sweep(design, runs=12, seed=4, spec=SHORT, progress=False, resume=path)
    with pytest.raises(ParameterError, match="existing"):
        mc.sweep(design, runs=12, seed=3, spec=SHORT, progress=False, records=path)


def test_resume_refusals_are_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "r.rec"
    assert main(["sweep", "--runs", "4", "--duration", "2", "--records", str(path)]) == 0
    assert read_header(path)["runs_total"] == 4
    capsys.readouterr()
    for argv, needle in ((["--resume", str(path), "--runs", "5"], "expected --runs 4"),
                         (["--resume", str(path), "--heading-offset", "0.1"], "fingerprint"),
                         (["--resume", str(path), "--records", str(path)], "either --records"),
                         (["--resume", str(tmp_path / "none.rec")], "no such file"),
                         (["--resume", str(tmp_path)], "regular file"),
                         (["--records", str(path), "--runs", "4"], "existing")):
        assert main(["sweep", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0], err
    assert main(["sweep", "--resume", str(path), "--json"]) == 0  # the file's runs, seed and spreads
    assert json.loads(capsys.readouterr().out)["runs"] == 4


def _done_rows(path):
    head = read_header(path)
    off = {c[0]: c[3] for c in head["columns"]}["done"]
    with open(path, "rb") as fh:
        fh.seek(off)
        return sum(fh.read(head["slots"]))


def test_sigint_keeps_the_finished_runs_and_resume_finishes_them(tmp_path):
    """A real Ctrl-C mid-sweep: exit 130, one line naming the file; --resume then equals an uninterrupted sweep."""
    path = tmp_path / "big.rec"
    argv = [sys.executable, "-m", "flatdesign", "sweep", "--runs", "2000", "--duration", "40", "--workers", "1",
            "--batch", "10", "--records", str(path)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and os.path.getsize(path) > 0 and _done_rows(path) >= 20:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    done = _done_rows(path)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and f"--resume {path}" in lines[0] and f"after {done} of 2000" in lines[0]
    assert 20 <= done < 2000
    assert main(["sweep", "--resume", str(path), "--output", str(tmp_path / "resumed.json")]) == 0
    resumed = json.loads((tmp_path / "resumed.json").read_text())
    full = mc.sweep(load_design("default"), runs=2000, seed=0, spec=mc.SweepSpec(duration=40.0),
                    progress=False).summary()
    assert resumed["runs"] == 2000 and resumed["metrics"] == json.loads(json.dumps(full["metrics"]))


def test_progress_bar_shows_an_eta(capsys):
    mc.sweep(load_design("default"), runs=6, seed=0, spec=mc.SweepSpec(duration=1.0), batch=1, progress=True)
    err = capsys.readouterr().err
    assert "6/6" in err and "<" in err and "run/s" in err  # tqdm: elapsed<remaining, rate


def test_fingerprint_is_the_same_in_every_process():
    """Chunks made by different processes must merge: no memory address or hash order in the fingerprint."""
    code = ("from flatdesign.simulation import sweeps as mc; from flatdesign.simulation.design import "
            "load_design; print(mc.design_fingerprint(load_design('car'), mc.SweepSpec(duration=3.0)))")
    other = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env=dict(os.environ, PYTHONHASHSEED="12345")).stdout.strip()
    assert other == mc.design_fingerprint(load_design("car"), mc.SweepSpec(duration=3.0))


# --------------------------------------------------------------------------- [sweep] spreads

def _design_dict(**sweep_table):
    import tomllib

    from flatdesign.simulation.design import builtin_design_text
    data = tomllib.loads(builtin_design_text("default"))
    data["sweep"] = sweep_table
    return data


def test_sweep_table_sets_the_spreads_and_flags_override_it(capsys):
    design = design_from_dict(_design_dict(heading_offset_rad=0.1, parameter_mismatch=0.05,
                                           noise_std=[0.001, 0.001, 0.002], disturbance_std=[0.01, 0.02],
                                           duration=5.0))
    spec = mc.SweepSpec.from_design(design)
    assert (spec.heading_offset_rad, spec.parameter_mismatch, spec.noise_std, spec.duration) == \
        (0.1, 0.05, (0.001, 0.001, 0.002), 5.0)
    assert spec.position_offset_m == mc.SweepSpec().position_offset_m  # not in the table: the default
    assert mc.SweepSpec.from_design(design, heading_offset_rad=0.3).heading_offset_rad == 0.3
    samples = [mc.sample_run(design, 0, k, spec) for k in range(50)]
    heading = np.array([s.initial_state[2] for s in samples]) - design.initial.pose[2]
    assert 0.08 < np.max(np.abs(heading)) <= 0.1  # the table's spread, not the default 0.5


def test_sweep_output_records_the_spreads_next_to_the_fingerprint(tmp_path, capsys):
    path = tmp_path / "d.toml"
    from flatdesign.simulation.design import builtin_design_text
    path.write_text(builtin_design_text("default") + "\n[sweep]\nheading_offset_rad = 0.2\nduration = 2.0\n")
    assert main(["sweep", "--design", str(path), "--runs", "3", "--parameter-mismatch", "0.02", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["spec"]["heading_offset_rad"] == 0.2 and out["spec"]["parameter_mismatch"] == 0.02
    assert out["spec"]["duration"] == 2.0 and len(out["fingerprint"]) == 16


@pytest.mark.parametrize("table, needle", [
    ({"heading_offset_rad": 30.0}, "sweep.heading_offset_rad: expected a number in [0, 3.14159] rad (beyond pi"),
    ({"parameter_mismatch": 1.5}, "sweep.parameter_mismatch: expected a number in [0, 0.9]"),
    ({"position_offset_m": -1.0}, "sweep.position_offset_m"),
    ({"noise_std": [0.1, 0.1]}, "sweep.noise_std: expected 3 values"),
    ({"disturbance_std": [0.1, 0.1, 0.1]}, "sweep.disturbance_std: expected 1 or 2 values (one per flat-output channel), got 3"),
    ({"disturbance_std": "big"}, "sweep.disturbance_std"),
    ({"duration": 0.0}, "sweep.duration"),
    ({"heading_offset": 0.1}, "did you mean 'heading_offset_rad'"),
])
def test_sweep_table_is_validated_like_every_design_key(table, needle):
    with pytest.raises(DesignFileError) as info:
        design_from_dict(_design_dict(**table))
    assert needle in str(info.value)


@pytest.mark.parametrize("argv, needle", [
    (["--heading-offset", "30"], "--heading-offset: expected a number in [0, 3.14159] rad"),
    (["--noise-std", "0.1"], "noise_std: expected 3 values"),
    (["--parameter-mismatch", "0.95"], "--parameter-mismatch"),
    (["--merge", "x.json", "--noise-std", "0.1"], "--noise-std"),
    (["--replay", "1", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler"),
    (["--batch", "0"], "batch"),
    (["--scheduler-timeout", "5"], "scheduler-timeout: expected --scheduler ADDRESS"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "workers: expected no --workers with --scheduler"),
])
def test_spread_and_scale_flags_bad_input_is_one_line(argv, needle, capsys):
    assert main(["sweep", "--duration", "1", "--runs", "2", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err


# --------------------------------------------------------------------------- hostile or careless use

def _full_disk_after(monkeypatch, batches, ncols):
    """``os.pwrite`` that fails with ENOSPC once the header and ``batches`` batches of ``ncols`` columns are written."""
    import errno
    real, calls = os.pwrite, [0]

    def pwrite(fd, data, pos):
        calls[0] += 1
        if calls[0] > 1 + batches * ncols:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data, pos)
    monkeypatch.setattr(os, "pwrite", pwrite)


def _record_columns(design, spec):
    return len(record_layout(mc.batch_job(design, 0, spec))) + 2  # with the checksum and the done flag


def test_a_full_disk_keeps_the_finished_runs_and_resume_finishes_them(tmp_path, capsys, monkeypatch):
    """ENOSPC mid-sweep: one line, exit 2, the batches written before are kept; --resume equals one sweep."""
    path = tmp_path / "r.rec"
    argv = ["sweep", "--runs", "10", "--duration", "2", "--workers", "1", "--batch", "2", "--json"]
    ncols = _record_columns(load_design("default"), mc.SweepSpec(duration=2.0))
    _full_disk_after(monkeypatch, 2, ncols)
    assert main(argv + ["--records", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left on device" in err[0] and f"--resume {path}" in err[0], err
    assert "the 4 runs finished before" in err[0] and _done_rows(path) == 4
    # without --records the temporary file's error says where to make room, and offers no --resume
    monkeypatch.undo()
    _full_disk_after(monkeypatch, 2, ncols)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "TMPDIR" in err[0] and "--resume" not in err[0], err
    monkeypatch.undo()
    assert main(argv[:-1] + ["--resume", str(path), "--json"]) == 0
    resumed = json.loads(capsys.readouterr().out)
    assert main(argv) == 0
    full = json.loads(capsys.readouterr().out)
    for key in ("metrics", "runs", "failed_to_settle", "fingerprint"):
        assert resumed[key] == full[key]


def _rewrite_header(path, **changes):
    from flatdesign.simulation.sweeps import records as records_module
    with open(path, "r+b") as fh:
        text = fh.read(records_module.HEADER_BYTES)
        head = json.loads(text[len(records_module._MAGIC):].split(b"\n", 1)[0])
        head.update(changes)
        fh.seek(0)
        fh.write((records_module._MAGIC + json.dumps(head).encode() + b"\n").ljust(records_module.HEADER_BYTES, b" "))


@pytest.mark.parametrize("slots", [2, 6])
def test_a_header_with_other_slots_is_refused_in_one_line(tmp_path, capsys, slots):
    path = tmp_path / "r.rec"
    assert main(["sweep", "--runs", "4", "--duration", "1", "--records", str(path)]) == 0
    _rewrite_header(path, slots=slots)
    capsys.readouterr()
    assert main(["sweep", "--resume", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"expected slots for runs 0..3, got runs 0..{slots - 1}" in err[0], err


def test_output_never_replaces_the_records_and_an_existing_records_file_fails_first(tmp_path, capsys, monkeypatch):
    path = tmp_path / "r.rec"
    assert main(["sweep", "--runs", "2", "--duration", "1", "--records", str(path), "--output", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other than the records file" in err[0] and not path.exists(), err
    assert main(["sweep", "--runs", "2", "--duration", "1", "--records", str(path)]) == 0
    before = path.read_bytes()
    capsys.readouterr()
    link = tmp_path / "same.rec"
    os.link(path, link)  # another name of the same file
    for argv in (["--resume", str(path), "--output", str(link)], ["--resume", str(path), "--output", str(path)]):
        assert main(["sweep", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "would replace the records" in err[0], err
    assert path.read_bytes() == before
    import flatdesign.simulation.design

    def boom(*args, **kwargs):
        raise AssertionError("loaded the design although the records file exists")
    monkeypatch.setattr(flatdesign.simulation.design, "load_design", boom)
    assert main(["sweep", "--runs", "2", "--records", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expected a new file, got an existing" in err[0], err


def test_resume_names_a_symbolic_link(tmp_path, capsys):
    link = tmp_path / "l.rec"
    link.symlink_to(tmp_path / "r.rec")
    assert main(["sweep", "--resume", str(link)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "got a symbolic link" in err[0], err


def test_fingerprint_covers_how_the_plant_is_stepped(tmp_path):
    """Records made with RK4 substeps differ in the last digits from exact-flow ones: never resumed together."""
    spec = mc.SweepSpec(duration=0.5)
    default, dynamic = load_design("default"), load_design("dynamic")
    assert mc.design_fingerprint(default, spec) != mc.design_fingerprint(default, spec, 4)  # exact flow vs RK4
    assert mc.design_fingerprint(dynamic, spec) == mc.design_fingerprint(dynamic, spec, 4)  # RK4 either way
    path = tmp_path / "rk4.rec"
    mc.sweep(default, runs=2, seed=1, spec=spec, progress=False, records=path, substeps=4)
    with pytest.raises(ParameterError, match="fingerprint"):
        mc.sweep(default, runs=2, seed=1, spec=spec, progress=False, resume=path)



def test_fingerprint_covers_the_batch_kernels_own_code(tmp_path, monkeypatch):
    """Another kernel revision (its loops, draws or metrics) may round a sum otherwise: never resumed together."""
    from flatdesign.simulation import fast_kernel
    spec = mc.SweepSpec(duration=0.5)
    path = tmp_path / "old.rec"
    mc.sweep(load_design("default"), runs=2, seed=1, spec=spec, progress=False, records=path)
    before = mc.design_fingerprint(load_design("default"), spec)
    monkeypatch.setattr(fast_kernel, "_BATCH_C", fast_kernel._BATCH_C + "/* another revision */\n")
    assert mc.design_fingerprint(load_design("default"), spec) != before
    with pytest.raises(ParameterError, match="fingerprint"):
        mc.sweep(load_design("default"), runs=2, seed=1, spec=spec, progress=False, resume=path)

def test_output_never_replaces_the_design_or_a_merged_part(tmp_path, capsys):
    design = tmp_path / "my_design.toml"
    design.write_text((Path(__file__).resolve().parents[1] / "flatdesign" / "designs" / "default.toml").read_text())
    before = design.read_bytes()
    link = tmp_path / "alias.toml"
    os.link(design, link)  # another name of the same file (a symbolic link is refused as an output anyway)
    for out in (design, link):
        assert main(["sweep", "--design", str(design), "--runs", "2", "--duration", "1", "--output", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "other than the --design file" in err[0], err
    assert design.read_bytes() == before
    part = tmp_path / "part1.json"
    assert main(["sweep", "--runs", "2", "--duration", "1", "--chunk", "1/1", "--output", str(part)]) == 0
    kept = part.read_bytes()
    capsys.readouterr()
    assert main(["sweep", "--merge", str(part), "--output", str(part)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other than the --merge file" in err[0], err
    assert part.read_bytes() == kept


def test_merge_of_a_records_file_says_what_it_is(tmp_path, capsys):
    path = tmp_path / "r.rec"
    assert main(["sweep", "--runs", "3", "--duration", "1", "--records", str(path)]) == 0
    capsys.readouterr()
    assert main(["sweep", "--merge", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "got a records file of 'sweep --records'" in err[0] and f"--resume {path}" in err[0], err
    binary = tmp_path / "other.bin"
    binary.write_bytes(b"\xff\xfe\x00 not a records file")
    assert main(["sweep", "--merge", str(binary)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "records file" not in err[0], err  # any other binary: read_text's own message


def test_another_sweeps_rows_under_a_swapped_header_are_refused_in_one_line(tmp_path, capsys):
    """Seed-8 rows under the header of a seed-7 file are never reported as seed 7's runs."""
    from flatdesign.simulation.sweeps import records as records_module
    seven, eight = tmp_path / "s7.rec", tmp_path / "s8.rec"
    for path, seed in ((seven, "7"), (eight, "8")):
        assert main(["sweep", "--runs", "4", "--duration", "1", "--seed", seed, "--records", str(path)]) == 0
    with open(seven, "rb") as fh:
        header = fh.read(records_module.HEADER_BYTES)
    with open(eight, "r+b") as fh:
        fh.write(header)
    assert read_header(eight)["seed"] == 7
    capsys.readouterr()
    assert main(["sweep", "--resume", str(eight), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "4 rows none of which belongs to it" in err[0] and str(eight) in err[0], err
    assert main(["sweep", "--resume", str(seven), "--json"]) == 0  # its own header's rows: finished, resumed as is
    assert json.loads(capsys.readouterr().out)["runs"] == 4


def test_records_of_an_earlier_format_are_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "r.rec"
    assert main(["sweep", "--runs", "2", "--duration", "1", "--records", str(path)]) == 0
    _rewrite_header(path, version=1)
    capsys.readouterr()
    assert main(["sweep", "--resume", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "format version 2, got 1 (an earlier flatdesign's" in err[0], err


@pytest.mark.parametrize("change, field", [({"runs_total": -5}, "header runs_total"), ({"seed": "x"}, "header seed"),
                                           ({"spec": {"heading_offset_rad": 99.0}}, "header spec.heading_offset_rad"),
                                           ({"spec": {"duration": -1.0}}, "header spec.duration")])
def test_a_tampered_header_value_is_named_as_the_files_not_as_a_flag(tmp_path, capsys, change, field):
    path = tmp_path / "r.rec"
    assert main(["sweep", "--runs", "4", "--duration", "1", "--records", str(path)]) == 0
    _rewrite_header(path, **change)
    capsys.readouterr()
    assert main(["sweep", "--resume", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"resume: {path}: {field}: expected" in err[0], err


def _lane_batch(monkeypatch, lanes, scalar_step, overflow):
    """Runs 3..13 of a sweep with noise, a filtered disturbance and traces, built for ``lanes`` lanes."""
    from flatdesign.simulation import fast_kernel
    monkeypatch.setenv("FLATDESIGN_LANES", str(lanes))
    if scalar_step:  # as for a plant with an operation that has no lane form
        monkeypatch.setattr(fast_kernel, "lane_step_source", lambda f, name: None)
    design = dataclasses.replace(
        load_design("default"), noise=MeasurementNoise(std=(0.001, 0.002, 0.01), seed=3, states=3),
        disturbance=Disturbance(type="gaussian", std=(0.05, 0.03), bandwidth_hz=0.5, channels=2))
    job = mc.batch_job(design, 9, mc.SweepSpec(duration=3.0, parameter_mismatch=0.5))
    if overflow:  # a wheel radius at the edge of the doubles: the runs drawn above it overflow, at different times
        job.plant0 = job.plant0.copy()
        job.plant0[job.structure["physical"][0]] = 1.5e308
    return job, design, job.run(3, 11, trace_stride=7)


def _scalar_outcome(job, design, out, i):
    """Run i of a batch again in FastKernel (scalar C, NumPy's noise): diverged?, saturated fraction."""
    from flatdesign.simulation.fast_kernel import FastKernel
    spec = mc.SweepSpec(duration=3.0, parameter_mismatch=0.5)
    base = sampling.base_design(design, spec)
    got = _fields(job, out, i)
    d = mc.run_design(base, mc.sample_run(base, 9, int(out.ints[i, 0]), spec), spec)
    t = base.sample_times()
    plant = job.plant0.copy()
    plant[job.structure["physical"]] = got["plant"]
    run = FastKernel(base.controller_config()).run(base.reference_vector(t), got["initial_state"], plant,
                                                    d.initial.prolongation(), d.noise.samples(t.size),
                                                    d.disturbance.samples(t, d.controller.sample_time))
    return run.failed_at is not None, np.count_nonzero(run.flags[:, 0] > 0.5) / t.size


@pytest.mark.parametrize("overflow", [False, True], ids=["finite", "diverging"])
def test_sweep_lanes_agree_bit_for_bit(monkeypatch, overflow):
    """Every lane count, and CasADi's scalar step lane by lane, give the same records (11 runs: a partial group)."""
    from flatdesign.simulation.lane_codegen import LANES, host_lanes
    runnable = [n for n in LANES if n <= max(host_lanes(), 2)]  # the wider ones need the machine's vectors
    job, design, ref = _lane_batch(monkeypatch, 1, False, overflow)
    if overflow:
        bits = ref.ints[:, 3]
        assert 0 < np.count_nonzero(bits & 1) < len(bits)  # some runs diverge, not all
        checked = 0
        for i in range(len(bits)):
            if np.all(np.isfinite(_fields(job, ref, i)["plant"])):  # FastKernel takes finite parameters only
                want = _scalar_outcome(job, design, ref, i)
                assert (bool(bits[i] & 1), _fields(job, ref, i)["saturated_fraction"][0]) == want, i
                checked += want[0]
        assert checked  # a run with a finite plant diverged too
    for lanes in runnable:
        for scalar_step in (False, True):
            with monkeypatch.context() as m:
                out = _lane_batch(m, lanes, scalar_step, overflow)[2]
            assert out.values.tobytes() == ref.values.tobytes(), (lanes, scalar_step)
            assert out.ints.tobytes() == ref.ints.tobytes() and out.traces.tobytes() == ref.traces.tobytes()


@pytest.mark.skipif(__import__("shutil").which("clang") is None, reason="clang not installed")
def test_a_kernel_built_by_clang_gives_the_same_records(monkeypatch):
    """The kernel's flags suit Clang too (it has no -fno-thread-jumps), and its arithmetic is the same."""
    design = dataclasses.replace(load_design("default"),
                                 noise=MeasurementNoise(std=(0.001, 0.002, 0.01), seed=3, states=3))
    spec = mc.SweepSpec(duration=2.0)
    gcc = mc.batch_job(design, 4, spec).run(0, 9)
    monkeypatch.setenv("CC", "clang")
    clang = mc.batch_job(design, 4, spec).run(0, 9)
    assert clang.values.tobytes() == gcc.values.tobytes() and clang.ints.tobytes() == gcc.ints.tobytes()


def test_a_compiler_that_cannot_target_the_machines_vectors_gets_two_lanes(monkeypatch):
    """Wide vectors on the machine, an older compiler without their -march: the kernel is built with 2 lanes."""
    from flatdesign.simulation import fast_kernel, lane_codegen
    if lane_codegen.host_lanes() <= 2:
        pytest.skip("this machine has no vectors wider than 2 lanes")
    spec = mc.SweepSpec(duration=1.0)
    want = mc.batch_job(load_design("default"), 3, spec).run(0, 5)
    monkeypatch.setitem(lane_codegen.LANE_FLAGS, lane_codegen.host_lanes(), ("-march=no-such-machine",))
    job = mc.batch_job(load_design("default"), 3, spec)
    job.source += "/* not the cached library */\n"
    got = job.run(0, 5)
    assert fast_kernel.load_kernel(job.source).fd_lanes() == 2
    assert got.values.tobytes() == want.values.tobytes() and got.ints.tobytes() == want.ints.tobytes()


def test_batch_filtered_disturbance_is_the_designs_bit_for_bit():
    """The filtered disturbance the kernel feeds a run is Disturbance.samples' own, bit for bit.

    The filter's initial state is two products summed per channel; numpy's ``L @ g`` hands that to BLAS,
    whose kernels fuse multiply-adds on FMA machines (OpenBLAS on AVX2/AVX-512), while the kernel (like
    CasADi) rounds each product. With ``L @ g`` one run in four or so starts its filter an ulp apart, and
    the paper design's run 0 (seed 5, 2 s) then ends with another maximum error than the accurate simulator.
    """
    import ctypes
    design = dataclasses.replace(load_design("default"), disturbance=Disturbance(
        type="gaussian", std=(0.05, 0.03), bandwidth_hz=0.5, channels=2))
    job = mc.batch_job(design, 5, SHORT)
    c_job, lib = job._struct()
    base = sampling.base_design(design, SHORT)
    t, K = base.sample_times(), job.samples
    for index in range(12):
        scratch = np.empty(lib.fd_lanes() * K * 2)
        values, ints = np.empty((1, job.width)), np.zeros((1, 4), dtype=np.int64)
        assert lib.fd_batch(ctypes.byref(c_job), index, 1, values.ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                            ints.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
                            scratch.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), None, 0) == 0
        d = mc.run_design(base, mc.sample_run(base, 5, index, SHORT), SHORT)
        want = d.disturbance.samples(t, d.controller.sample_time)
        assert scratch[:K * 2].reshape(K, 2).tobytes() == want.tobytes(), index
