"""Monte Carlo sweeps: fast kernel == accurate simulator, statistics, seeds, chunks, CLI."""

import dataclasses
import json
import subprocess
import sys
import threading

import numpy as np
import pytest

from flatdesign.cli import main
from flatdesign.errors import ParameterError, ParameterTypeError
from flatdesign.limits import MAX_RUNS
from flatdesign.simulation import fast_kernel
from flatdesign.simulation import sweeps as mc
from flatdesign.simulation.design import load_design
from flatdesign.simulation.metrics import simulation_metrics
from flatdesign.simulation.sweeps import parts, sampling

SPEC = mc.SweepSpec(duration=20.0)


@pytest.fixture(scope="module")
def design():
    return load_design("default")


def test_kernel_matches_accurate_simulator(design):
    """Same plant step (the exact flow), same noise samples: the paths agree bit for bit."""
    runner = sampling._Runner(design, SPEC, None)
    for k in (0, 1, 2):
        sample, res = mc.replay(design, 11, k, SPEC)
        d = mc.run_design(design, sample, SPEC)
        out = runner.kernel.run(runner.ref, sample.initial_state, d.plant.replace(**sample.plant).vector,
                                d.initial.prolongation(), d.noise.samples(runner.t.size),
                                d.disturbance.samples(runner.t, 0.01))
        assert sample.plant != {k: design.plant.values[k] for k in sample.plant}  # a mismatched plant
        assert np.array_equal(out.states[:-1], res.state)
        assert np.array_equal(out.actuators, res.actuators)
        assert np.array_equal(out.flags > 0.5, res.flags)


def test_sweep_statistics_equal_accurate_simulator_statistics(design):
    res = mc.sweep(design, runs=5, seed=4, spec=SPEC, progress=False)
    ref_records = []
    for k in range(5):
        sample, sim = mc.replay(design, 4, k, SPEC)
        ref_records.append(dict(simulation_metrics(sim), index=k, diverged=False))
    fast, slow = res.summary(), mc.summarize(ref_records)
    assert fast["failed_to_settle"] == slow["failed_to_settle"]
    for name in mc.STAT_METRICS:
        for q in ("median", "p95"):
            a, b = fast["metrics"][name][q], slow["metrics"][name][q]
            assert (a is None and b is None) or a == pytest.approx(b, rel=1e-12, abs=1e-12), name


def test_summarize_known_case():
    recs = [dict({m: float(i) for m in mc.STAT_METRICS}, settled=i != 2, diverged=False,
                 actuator_limit_respected=True, index=i) for i in range(11)]
    recs[0]["steady_state_mean_error_m"] = float("nan")  # left out of that metric only
    s = mc.summarize(recs)
    assert s["metrics"]["max_error_m"] == {"median": 5.0, "p95": 9.5}
    assert s["metrics"]["steady_state_mean_error_m"]["median"] == 5.5
    assert s["failed_to_settle"] == 1 and s["runs"] == 11
    with pytest.raises(ParameterError, match="records"):
        mc.summarize([])


def test_seeds_deterministic_and_independent_of_sweep_size(design):
    assert mc.sample_run(design, 3, 7) == mc.sample_run(design, 3, 7)
    assert mc.sample_run(design, 3, 7) != mc.sample_run(design, 4, 7)
    a = np.random.default_rng(mc.run_seed_sequence(9, 2)).random(3)
    b = np.random.default_rng(np.random.SeedSequence(9).spawn(5)[2]).random(3)
    assert np.array_equal(a, b)
    x, y, th = design.initial.pose
    samples = [mc.sample_run(design, 0, k) for k in range(200)]
    offsets = np.array([[s.initial_state[0] - x, s.initial_state[1] - y, s.initial_state[2] - th] for s in samples])
    factors = np.array([[s.plant["wheel_radius"] / 0.033, s.plant["track_width"] / 0.16] for s in samples]) - 1
    assert np.all(np.hypot(offsets[:, 0], offsets[:, 1]) <= 0.3) and np.all(np.abs(offsets[:, 2]) <= 0.5)
    assert np.all(np.abs(factors) <= 0.1) and set(samples[0].plant) == {"wheel_radius", "track_width"}
    # the draws fill their ranges (a sampler stuck at the nominal values would pass the bounds above)
    assert np.max(np.hypot(offsets[:, 0], offsets[:, 1])) > 0.27 and np.max(np.abs(offsets[:, 2])) > 0.45
    assert np.min(factors) < -0.09 and np.max(factors) > 0.09
    r1 = mc.sweep(design, runs=4, seed=5, spec=SPEC, workers=1, progress=False)
    r2 = mc.sweep(design, runs=4, seed=5, spec=SPEC, workers=2, progress=False)
    assert json.dumps(r1.records) == json.dumps(r2.records)  # NaN-aware, exact


def test_chunks_merge_to_the_full_sweep(design):
    full = mc.sweep(design, runs=5, seed=2, spec=SPEC, progress=False)
    parts = [json.loads(json.dumps(mc.sweep(design, runs=5, seed=2, spec=SPEC, chunk=(i, 3),
                                            progress=False).to_dict()))
             for i in (1, 2, 3)]
    assert [len(p["records"]) for p in parts] == [1, 2, 2]
    merged = mc.merge_chunks(parts[::-1])
    expect = full.summary()
    for key in ("runs", "metrics", "failed_to_settle", "diverged", "actuator_limit_violations", "seed"):
        assert merged[key] == expect[key], key
    with pytest.raises(ParameterError, match="exactly once"):
        mc.merge_chunks(parts[:2])
    other = dict(parts[0], seed=99)
    with pytest.raises(ParameterError, match="seed"):
        mc.merge_chunks([other, parts[1], parts[2]])


def test_chunk_parsing():
    assert mc.parse_chunk("3/4") == (3, 4)
    for bad in ("0/4", "5/4", "a/b", "3", "1/2/3"):
        with pytest.raises(ParameterError, match="chunk"):
            mc.parse_chunk(bad)
    covered = [k for i in range(1, 8) for k in mc.chunk_indices(23, (i, 7))]
    assert covered == list(range(23))


def test_cli_sweep_chunk_and_merge(tmp_path, capsys):
    files = []
    for i in (1, 2):
        path = tmp_path / f"part{i}.json"
        assert main(["sweep", "--runs", "3", "--duration", "10", "--chunk", f"{i}/2", "--output", str(path)]) == 0
        files.append(str(path))
    capsys.readouterr()
    assert main(["sweep", "--merge", *files, "--json"]) == 0
    merged = json.loads(capsys.readouterr().out)
    assert main(["sweep", "--runs", "3", "--duration", "10", "--json"]) == 0
    full = json.loads(capsys.readouterr().out)
    assert merged["metrics"] == full["metrics"] and merged["runs"] == full["runs"] == 3
    assert {"runs", "wall_time_s", "seed", "failed_to_settle", "metrics"} <= set(full)
    assert main(["sweep", "--replay", "1", "--duration", "10", "--json"]) == 0
    replayed = json.loads(capsys.readouterr().out)
    chunk2 = json.loads((tmp_path / "part2.json").read_text())
    rec = next(r for r in chunk2["records"] if r["index"] == 1)
    assert replayed["metrics"]["max_error_m"] == pytest.approx(rec["max_error_m"], abs=1e-12)


def test_cli_replay_prints_text_and_json_only_with_json(capsys):
    """``--replay K`` prints text, like the other commands; the same run as JSON only with ``--json``."""
    argv = ["sweep", "--replay", "2", "--runs", "5", "--duration", "5"]
    assert main(argv + ["--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert main(argv) == 0
    text = capsys.readouterr().out
    with pytest.raises(json.JSONDecodeError):
        json.loads(text)
    lines = text.splitlines()
    assert lines[0] == "replay of run 2 of 5 of the sweep of default (seed 0) in the accurate simulator"
    assert f"  noise seed {data['noise_seed']}, disturbance seed {data['disturbance_seed']}" in lines
    metric = next(line.split() for line in lines if line.split()[:1] == ["max_error_m"])
    assert metric == ["max_error_m", f"{data['metrics']['max_error_m']:.6g}"]
    assert any(line.startswith("  feasibility: ") for line in lines)


@pytest.mark.parametrize("argv, needle", [
    (["sweep", "--runs", "0"], "runs"),
    (["sweep", "--chunk", "3/2"], "chunk"),
    (["sweep", "--merge", "/nonexistent/part.json"], "merge"),
    (["sweep", "--design", "no-such-design"], "design"),
    (["sweep", "--runs", "many"], "runs"),
    (["bound", "--intervals", "1"], "intervals"),
])
def test_cli_bad_input_exits_2_with_one_line(argv, needle, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse type errors exit from the parser
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err


def test_cli_bad_input_in_a_subprocess():
    proc = subprocess.run([sys.executable, "-m", "flatdesign", "sweep", "--chunk", "0/4"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "chunk" in proc.stderr


def test_merge_rejects_non_chunk_json(tmp_path):
    path = tmp_path / "x.json"
    path.write_text("not json")
    assert main(["sweep", "--merge", str(path)]) == 2


def test_compile_cache_is_content_addressed_and_thread_safe(tmp_path, monkeypatch):
    monkeypatch.setenv("FLATDESIGN_CACHE_DIR", str(tmp_path))
    src = "int fd_seven(void) { return 7; }\n"
    paths = []
    threads = [threading.Thread(target=lambda: paths.append(fast_kernel.compile_library(src))) for _ in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(set(paths)) == 1 and paths[0].parent == tmp_path
    # the source, its library, the library's checksum and lock, and no temporary files left behind
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".c", ".lock", ".sha256", ".so"]
    import ctypes
    assert ctypes.CDLL(str(paths[0])).fd_seven() == 7


def test_kernel_input_validation(design):
    kernel = fast_kernel.FastKernel(design.controller_config())
    ref = np.zeros((10, 6))
    with pytest.raises(ParameterError, match="ref"):
        kernel.run(np.zeros((10, 5)), [0, 0, 0], [0.033, 0.16, 6.67])
    with pytest.raises(ParameterError, match="noise"):
        kernel.run(ref, [0, 0, 0], [0.033, 0.16, 6.67], noise=np.zeros((9, 3)))
    with pytest.raises(ParameterError, match="plant"):
        kernel.run(ref, [0, 0, 0], [0.033, -1.0, 6.67])
    with pytest.raises(ParameterError, match="plant"):
        kernel.run(ref, [0, 0, 0], [0.033, 0.16])


def test_robustness_figures(design):
    from flatdesign.report import robustness_figures as rf
    from flatdesign.simulation import robustness
    sens = robustness.sensitivity_data(design, mismatch=0.1, n=3, duration=40.0)
    assert sens.steady_state_error_m.shape == (3, 3)
    # No mismatch: the "steady-state" mean is over the samples after settling (4.6 s), so on a
    # 40 s run it is dominated by the tail of the exponential decay below 0.01 m: 1.42e-4 m
    # (deterministic: no noise; it falls to 5e-5 m on 100 s). 2e-4 m leaves room for rounding
    # only, and is 3x below the +10 % r mismatch's 6.4e-4 m, so an offset would not pass.
    assert sens.steady_state_error_m[1, 1] < 2e-4
    assert sens.steady_state_error_m[2, 1] > 3 * sens.steady_state_error_m[1, 1]  # r error -> offset
    res = mc.sweep(design, runs=4, seed=0, spec=mc.SweepSpec(duration=10.0), keep_stride=20, progress=False)
    env = robustness.error_envelope_data(design, result=res)
    assert env.paths.shape == (4, env.t.size, 2)
    # the envelope is the percentiles of the runs' own traces (not a statistic that holds by construction)
    norms = np.vstack([tr[0] for tr in res.traces]).astype(float)
    assert np.array_equal(env.max, norms.max(axis=0)) and np.array_equal(env.median, np.median(norms, axis=0))
    # every trace is the run's own error: sampled every 20th step, it never exceeds the run's max |e|
    for trace, record in zip(res.traces, res.records):
        assert 0 < trace[0].max() <= record["max_error_m"] * (1 + 1e-6)
    rf.sensitivity_plot(sens)
    rf.error_envelope_plot(env)


def test_kernel_applies_the_bad_input_rule_like_the_simulator(design):
    """An overflowing sample (a finite 1e308 m/s^2 disturbance) in the compiled kernel: wheels 0,
    flags clear, state unchanged, and the same trajectory as the accurate simulator."""
    import dataclasses

    from flatdesign.simulation.simulator import simulate
    d = dataclasses.replace(design, duration=5.0)
    t = d.sample_times()
    dist = d.disturbance.samples(t, d.controller.sample_time).copy()
    dist[200, 0] = 1e308
    noise = d.noise.samples(t.size)
    res = simulate(d, disturbance=dist, noise=noise)
    kernel = fast_kernel.FastKernel(d.controller_config())
    out = kernel.run(d.reference_vector(t), d.initial.plant_state(), d.plant.vector, d.initial.prolongation(),
                     noise, dist)
    assert out.failed_at is None
    assert np.array_equal(out.actuators[200], [0.0, 0.0]) and not out.flags[200].any()
    assert np.max(np.abs(out.states[:-1] - res.state)) <= 1e-9
    assert np.max(np.abs(out.actuators - res.actuators)) <= 1e-9
    assert np.array_equal(out.flags > 0.5, res.flags)


def test_missing_compiler_is_one_line_exit_2(monkeypatch, capsys, tmp_path):
    # The sweep compiles its kernel: a missing compiler is reported, not a traceback.
    from flatdesign.cli import main as cli_main
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    monkeypatch.setenv("FLATDESIGN_CACHE_DIR", str(tmp_path))
    assert cli_main(["sweep", "--runs", "2", "--duration", "1", "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "CC" in err[0]


def _one_line_exit_2(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def chunk_file(tmp_path_factory):
    """A real chunk file (2 runs of 3, short) to corrupt."""
    path = tmp_path_factory.mktemp("chunks") / "good.json"
    res = mc.sweep(load_design("default"), runs=3, seed=0, spec=mc.SweepSpec(duration=2.0), chunk=(2, 2),
                   progress=False)
    path.write_text(json.dumps(res.to_dict(), allow_nan=False))
    return path


def _corrupt(chunk):
    good = json.loads(chunk.read_text())
    no_index = json.loads(chunk.read_text())
    del no_index["records"][0]["index"]
    no_metric = json.loads(chunk.read_text())
    del no_metric["records"][1]["max_error_m"]
    str_index = json.loads(chunk.read_text())
    str_index["records"][0]["index"] = "1"
    return {"list": [1, 2], "string": "str", "no-records": {k: v for k, v in good.items() if k != "records"},
            "records-not-list": dict(good, records={"a": 1}), "record-not-object": dict(good, records=[3]),
            "no-index": no_index, "string-index": str_index, "no-metric": no_metric,
            "index-out-of-range": dict(good, runs_total=1)}


@pytest.mark.parametrize("case", ["list", "string", "no-records", "records-not-list", "record-not-object",
                                  "no-index", "string-index", "no-metric", "index-out-of-range"])
def test_merge_rejects_valid_json_that_is_not_a_chunk(case, chunk_file, tmp_path, capsys):
    path = tmp_path / f"{case}.json"
    path.write_text(json.dumps(_corrupt(chunk_file)[case]))
    line = _one_line_exit_2(["sweep", "--merge", str(path)], capsys)
    assert str(path) in line and "merge" in line
    assert '"' not in line  # readable: no JSON-quoted values
    with pytest.raises(ParameterError, match="chunk 1"):
        mc.merge_chunks([_corrupt(chunk_file)[case]])  # Python callers get the same check, named by position


def test_merge_mismatch_messages_name_the_files(chunk_file, tmp_path, capsys):
    other = tmp_path / "other-seed.json"
    other.write_text(json.dumps(dict(json.loads(chunk_file.read_text()), seed=99)))
    line = _one_line_exit_2(["sweep", "--merge", str(chunk_file), str(other)], capsys)
    assert "seed" in line and f"0 in {chunk_file}" in line and f"99 in {other}" in line and '"' not in line
    line = _one_line_exit_2(["sweep", "--merge", str(chunk_file), str(chunk_file)], capsys)
    assert "exactly once" in line and str(chunk_file) in line


def test_empty_chunks_are_valid_and_merge(design, tmp_path, capsys):
    """A scheduler may start more chunks than runs: 3 runs in 5 chunks."""
    files = []
    for i in range(1, 6):
        path = tmp_path / f"part{i}.json"
        assert main(["sweep", "--runs", "3", "--duration", "2", "--chunk", f"{i}/5", "--output", str(path)]) == 0
        files.append(str(path))
    capsys.readouterr()
    sizes = [len(json.loads(open(f).read())["records"]) for f in files]
    assert sum(sizes) == 3 and 0 in sizes
    empty = json.loads(open(files[sizes.index(0)]).read())
    assert empty["runs"] == 0 and empty["metrics"]["max_error_m"] == {"median": None, "p95": None}
    assert main(["sweep", "--merge", *files, "--json"]) == 0
    merged = json.loads(capsys.readouterr().out)
    full = mc.sweep(design, runs=3, seed=0, spec=mc.SweepSpec(duration=2.0), progress=False).summary()
    assert merged["runs"] == 3 and merged["metrics"] == json.loads(json.dumps(full["metrics"]).replace("NaN", "null"))
    assert mc.sweep(design, runs=3, seed=0, chunk=(1, 5), progress=False).records == []


@pytest.mark.parametrize("argv, needle", [
    (["sweep", "--runs", "3", "--replay", "3"], "replay"),
    (["sweep", "--replay", "1000"], "0..999"),
    (["sweep", "--replay", "-1"], "replay"),
    (["sweep", "--replay", "1", "--chunk", "1/2"], "--chunk"),
    (["sweep", "--merge", "x.json", "--seed", "3"], "--seed"),
    (["sweep", "--merge", "x.json", "--design", "default"], "--design"),
    (["sweep", "--merge", "x.json", "--runs", "10"], "--runs"),
])
def test_cli_contradictory_flags_exit_2(argv, needle, capsys):
    assert needle in _one_line_exit_2(argv, capsys)


def test_cli_unwritable_output_is_checked_before_the_sweep(monkeypatch, tmp_path, capsys):
    def boom(*a, **k):
        raise AssertionError("the sweep ran before --output was checked")
    monkeypatch.setattr(mc, "sweep", boom)
    monkeypatch.setattr(mc, "replay", boom)
    bad = str(tmp_path / "no-such-dir" / "out.json")
    for argv in (["sweep", "--runs", "3", "--output", bad], ["sweep", "--replay", "0", "--output", bad],
                 ["sweep", "--runs", "3", "--output", str(tmp_path)]):
        assert "output" in _one_line_exit_2(argv, capsys)
    assert not (tmp_path / "no-such-dir").exists()


def test_json_output_is_strict_json_and_limit_is_not_a_statistic(design):
    res = mc.sweep(design, runs=2, seed=0, spec=mc.SweepSpec(duration=2.0), chunk=(1, 1), progress=False)
    assert any(not np.isfinite(r["steady_state_mean_error_m"]) for r in res.records)  # NaN present...
    text = json.dumps(res.to_dict(), allow_nan=False)  # ...and written as null
    assert "NaN" not in text
    assert "actuator_limits" not in res.summary()["metrics"] and "actuator_limits" not in mc.STAT_METRICS


def test_run_sample_validates_its_fields(design):
    good = mc.sample_run(design, 0, 0)
    assert mc.RunSample(good.index, list(good.initial_state), dict(good.plant), good.noise_seed,
                        good.disturbance_seed) == good
    for field, value, exc in (("index", -1, ParameterError), ("index", 1.0, ParameterTypeError),
                              ("initial_state", "ab", ParameterTypeError),
                              ("initial_state", (0.0, float("nan"), 0.0), ParameterError),
                              ("plant", {"wheel_radius": 0.0}, ParameterError), ("plant", "ab", ParameterTypeError),
                              ("noise_seed", -5, ParameterError), ("disturbance_seed", 2**64, ParameterError),
                              ("noise_seed", None, ParameterTypeError)):
        with pytest.raises(exc, match=f"sample.{field}"):
            mc.RunSample(**dict(vars(good), **{field: value}))


def test_one_positive_integer_validator():
    from flatdesign.simulation import min_time
    from flatdesign.simulation import robustness as rf
    from flatdesign.validation import check_int
    d = load_design("default")
    calls = [lambda v: mc.sweep(d, runs=v), lambda v: fast_kernel.FastKernel(d.controller_config(), v),
             lambda v: rf.sensitivity_data(d, n=v), lambda v: min_time.minimum_time(d, substeps=v)]
    names = ["runs", "substeps", "n", "substeps"]
    for call, name in zip(calls, names):
        with pytest.raises(ParameterError, match=f"^{name}: expected an integer (>= 1|in \\[1, \\d+\\]), got 0$"):
            call(0)  # a value error, not a type error
        with pytest.raises(ParameterTypeError, match=f"^{name}: expected an integer"):
            call(1.5)
    assert check_int("k", np.int64(3)) == 3


def test_kernel_and_c_runtime_share_the_matching_flags(design, monkeypatch):
    """Both compile through compile_cache.build_shared with MATCHING_CFLAGS (no fused multiply-add: CasADi's
    roundings); the kernel adds only -fno-math-errno, -fno-thread-jumps and its lanes' instruction set, which
    change no arithmetic (the lanes: test_sweep_lanes_agree_bit_for_bit)."""
    from flatdesign import compile_cache
    from flatdesign.export.c_runtime import CController
    from flatdesign.simulation.lane_codegen import host_lanes, lane_cflags
    host_lanes()  # its probe is built once per process, before the spy
    build = compile_cache.build_shared
    flags = []

    def spy(sources, include_dirs=(), cflags=compile_cache.MATCHING_CFLAGS, *args, **kwargs):
        flags.append(tuple(cflags))
        return build(sources, include_dirs, cflags, *args, **kwargs)
    monkeypatch.setattr(compile_cache, "build_shared", spy)
    source = "int fd_flags(void) { return 0; }\n"
    fast_kernel.compile_library(source, numpy_random=True)  # how load_kernel builds the sweep kernel
    fast_kernel.compile_library(source)
    CController(dataclasses.replace(design, duration=1.0))  # short: the export simulates it
    matching = compile_cache.MATCHING_CFLAGS
    assert "-ffp-contract=off" in matching
    kernel, plain, runtime = flags
    assert plain == runtime == matching
    assert kernel[:len(matching)] == matching
    assert sorted(kernel[len(matching):]) == sorted(["-fno-math-errno", "-fno-thread-jumps",
                                                      *lane_cflags(host_lanes())])


# --------------------------------------------------------------------------- merge integrity

VERIFY_SPEC = mc.SweepSpec(duration=2.0)


@pytest.fixture(scope="module")
def genuine_parts(tmp_path_factory):
    """Two genuine part files of a 3-run sweep (seed 0, 2 s runs), as dicts."""
    d = load_design("default")
    return [json.loads(json.dumps(mc.sweep(d, runs=3, seed=0, spec=VERIFY_SPEC, chunk=(i, 2),
                                           progress=False).to_dict(), allow_nan=False))
            for i in (1, 2)]


def _write_parts(tmp_path, parts, text_edit=None):
    paths = []
    for i, part in enumerate(parts, 1):
        text = json.dumps(part, allow_nan=False)
        if text_edit and i == len(parts):
            text = text_edit(text)
        path = tmp_path / f"part{i}.json"
        path.write_text(text)
        paths.append(str(path))
    return paths


def _edited(parts, run, key, value):
    out = json.loads(json.dumps(parts))
    for part in out:
        for rec in part["records"]:
            if rec["index"] == run:
                rec[key] = value
    return out


def test_genuine_merge_passes_verify(genuine_parts, tmp_path, capsys):
    paths = _write_parts(tmp_path, genuine_parts)
    assert main(["sweep", "--merge", *paths, "--verify", "3", "--json"]) == 0
    merged = json.loads(capsys.readouterr().out)
    assert merged["verified_runs"] == [0, 1, 2] and merged["runs"] == 3
    assert main(["sweep", "--merge", *paths, "--verify", "1"]) == 0
    assert "verified: 1 runs replayed" in capsys.readouterr().out
    assert main(["sweep", "--merge", *paths, "--verify", "2", "--design", "default"]) == 0


def test_verify_picks_runs_from_the_seed_alone():
    assert mc.verify_indices(0, 1000, 5) == mc.verify_indices(0, 1000, 5)
    assert mc.verify_indices(0, 1000, 5) != mc.verify_indices(1, 1000, 5)
    assert mc.verify_indices(7, 10, 10) == list(range(10))
    rng = np.random.default_rng(np.random.SeedSequence(3, spawn_key=(2**32,)))
    assert mc.verify_indices(3, 50, 4) == sorted(rng.choice(50, size=4, replace=False).tolist())


def test_relabelled_seed_is_refused_by_verify(genuine_parts, tmp_path, capsys):
    """Consistent tampering: every part claims seed 5; the merge alone cannot tell."""
    relabelled = [dict(p, seed=5) for p in genuine_parts]
    paths = _write_parts(tmp_path, relabelled)
    assert main(["sweep", "--merge", *paths]) == 0
    capsys.readouterr()
    run = mc.verify_indices(5, 3, 1)[0]
    line = _one_line_exit_2(["sweep", "--merge", *paths, "--verify", "1"], capsys)
    assert f"run {run}: initial_state: expected" in line and "drawn from seed 5" in line and "relabelled" in line


def test_relabelled_run_index_is_refused_by_verify(genuine_parts, tmp_path, capsys):
    swapped = json.loads(json.dumps(genuine_parts))
    a, b = swapped[1]["records"]  # runs 1 and 2 trade their labels
    a["index"], b["index"] = b["index"], a["index"]
    paths = _write_parts(tmp_path, swapped)
    line = _one_line_exit_2(["sweep", "--merge", *paths, "--verify", "3"], capsys)
    assert paths[1] in line and "run 1: initial_state" in line


def test_edited_metric_is_refused_by_verify(genuine_parts, tmp_path, capsys):
    run = mc.verify_indices(0, 3, 1)[0]
    rec = next(r for p in genuine_parts for r in p["records"] if r["index"] == run)
    edited = _edited(genuine_parts, run, "max_error_m", rec["max_error_m"] * (1 + 1e-6))
    paths = _write_parts(tmp_path, edited)
    line = _one_line_exit_2(["sweep", "--merge", *paths, "--verify", "1"], capsys)
    assert f"run {run}: max_error_m: expected {rec['max_error_m']!r}" in line and "replayed" in line
    edited = _edited(genuine_parts, run, "settled", not rec["settled"])
    line = _one_line_exit_2(["sweep", "--merge", *_write_parts(tmp_path, edited), "--verify", "1"], capsys)
    assert f"run {run}: settled" in line


def test_verify_needs_the_parts_design(genuine_parts, tmp_path, capsys):
    paths = _write_parts(tmp_path, genuine_parts)
    line = _one_line_exit_2(["sweep", "--merge", *paths, "--verify", "1", "--design", "paper"], capsys)
    assert "fingerprint" in line and "paper" in line
    (tmp_path / "renamed").mkdir()
    renamed = _write_parts(tmp_path / "renamed", [dict(p, design="my-robot") for p in genuine_parts])
    line = _one_line_exit_2(["sweep", "--merge", *renamed, "--verify", "1"], capsys)
    assert "expected --design" in line and "my-robot" in line
    assert "at most runs_total = 3" in _one_line_exit_2(["sweep", "--merge", *paths, "--verify", "4"], capsys)


def _sub(key, value):
    """Edit the JSON text of a part: the first ``"key": <scalar>`` gets ``value`` (verbatim), in the
    records for a record key, else at the top level."""
    import re
    pattern = re.compile(rf'"{key}": (?:"[^"]*"|[^,}}\]{{\[]+)')

    def edit(text):
        start = text.index('"records"') if key in parts.CHUNK_RECORD_KEYS else 0
        return text[:start] + pattern.sub(lambda m: f'"{key}": {value}', text[start:], count=1)
    return edit


@pytest.mark.parametrize("edit, needle", [
    (_sub("iae_m_s", "NaN"), "literal NaN"),
    (_sub("iae_m_s", "Infinity"), "literal Infinity"),
    (_sub("iae_m_s", "-Infinity"), "literal -Infinity"),
    (_sub("iae_m_s", "1e999"), "beyond the range of a float"),
    (_sub("diverged", '"no"'), "diverged: expected a boolean (true or false), got a string"),
    (_sub("settled", "1"), "settled: expected a boolean (true or false), got an integer"),
    (_sub("seed", "0.0"), "seed: expected an integer"),
    (_sub("runs_total", "true"), "runs_total: expected an integer"),
    (_sub("runs_total", "1000000000"), "runs_total: expected an integer in 1..10000000"),
    (_sub("noise_seed", "1.5"), "noise_seed: expected an integer"),
    (_sub("index", "1.0"), "index: expected an integer"),
    (_sub("max_error_m", "null"), "max_error_m: expected a finite number (null only in a diverged run)"),
    (_sub("max_error_m", "-1.0"), "max_error_m: expected a finite number >= 0"),
    (_sub("saturated_fraction", "2.0"), "saturated_fraction: expected a number in [0, 1]"),
    (_sub("wheel_radius", "-0.03"), "plant: expected an object of positive finite parameters"),
    (lambda text: text.replace('"actuator_limits": [6.67', '"actuator_limits": [0.0', 1),
     "actuator_limits: expected a list of limits"),
    (_sub("index", '1, "bonus": 1'), "got also bonus"),
    (_sub("index", '1, "index": 2'), "'index' twice"),
    (_sub("fingerprint", '"xyz"'), "fingerprint: expected a string of 16"),
    (_sub("runs", "1"), "runs: expected the number of records (2)"),
])
def test_merge_refuses_loose_types_and_nonstandard_json(edit, needle, genuine_parts, tmp_path, capsys):
    paths = _write_parts(tmp_path, genuine_parts, edit)
    assert edit(json.dumps(genuine_parts[1], allow_nan=False)) != json.dumps(genuine_parts[1], allow_nan=False)
    line = _one_line_exit_2(["sweep", "--merge", *paths], capsys)
    assert needle in line and paths[1] in line, line


def test_merge_accepts_null_where_a_metric_is_undefined(genuine_parts):
    parts = _edited(genuine_parts, 0, "steady_state_mean_error_m", None)  # a run that never settled
    assert mc.merge_chunks(parts)["runs"] == 3
    diverged = _edited(_edited(genuine_parts, 2, "diverged", True), 2, "max_error_m", None)
    assert mc.merge_chunks(diverged)["diverged"] == 1
    nan = _edited(genuine_parts, 1, "iae_m_s", float("nan"))  # a Python caller's NaN is refused too
    with pytest.raises(ParameterError, match="iae_m_s: expected a finite number >= 0 or null, got nan"):
        mc.merge_chunks(nan)


def test_huge_runs_total_is_refused_before_allocating(genuine_parts):
    """``runs_total = 10**9`` ended in a MemoryError (a set of every missing run)."""
    with pytest.raises(ParameterError, match="runs_total: expected an integer in 1..10000000"):
        mc.merge_chunks([dict(genuine_parts[0], runs_total=10**9)])
    big = dict(genuine_parts[0], runs_total=MAX_RUNS)  # the largest allowed: missing runs listed lazily
    with pytest.raises(ParameterError, match=r"missing 9999999: 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, \.\.\."):
        mc.merge_chunks([big])
    with pytest.raises(ParameterError, match="runs: expected an integer in"):
        mc.chunk_indices(10**9, None)
