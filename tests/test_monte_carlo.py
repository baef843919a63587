"""Monte Carlo sweeps: fast kernel == accurate simulator, statistics, seeds, chunks, CLI."""

import json
import subprocess
import sys
import threading

import numpy as np
import pytest

from flatdesign import fast_kernel
from flatdesign import monte_carlo as mc
from flatdesign.cli import main
from flatdesign.design import load_design
from flatdesign.errors import ParameterError
from flatdesign.metrics import simulation_metrics

SPEC = mc.SweepSpec(duration=20.0)


@pytest.fixture(scope="module")
def design():
    return load_design("default")


def test_kernel_matches_accurate_simulator(design):
    """Same RK4 substeps (4), same noise samples: the paths agree to 1e-9 m (in practice bit for bit)."""
    runner = mc._Runner(design, SPEC, 4)
    for k in (0, 1, 2):
        sample, res = mc.replay(design, 11, k, SPEC)
        d = mc.run_design(design, sample, SPEC)
        out = runner.kernel.run(runner.ref, sample.pose0, sample.plant, d.initial.speed,
                                d.noise.samples(runner.t.size), d.disturbance.samples(runner.t, 0.01))
        assert sample.plant != tuple(design.robot.params)  # a mismatched plant really is simulated
        assert np.max(np.abs(out.poses[:-1] - res.pose)) <= 1e-9
        assert np.max(np.abs(out.wheels - res.wheels)) <= 1e-9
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
                 wheel_limit_respected=True, index=i) for i in range(11)]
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
    s = mc.sample_run(design, 0, 1)
    x, y, th = design.initial.pose
    assert np.hypot(s.pose0[0] - x, s.pose0[1] - y) <= 0.3 and abs(s.pose0[2] - th) <= 0.5
    assert abs(s.plant[0] / design.robot.wheel_radius - 1) <= 0.1
    assert abs(s.plant[1] / design.robot.track_width - 1) <= 0.1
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
    for key in ("runs", "metrics", "failed_to_settle", "diverged", "wheel_limit_violations", "seed"):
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
    # the source and its library, and no temporary files left behind
    assert sorted(p.suffix for p in tmp_path.iterdir()) == [".c", ".so"]
    import ctypes
    assert ctypes.CDLL(str(paths[0])).fd_seven() == 7


def test_kernel_input_validation(design):
    kernel = fast_kernel.FastKernel(design.controller_config())
    ref = np.zeros((10, 6))
    with pytest.raises(ParameterError, match="ref"):
        kernel.run(np.zeros((10, 5)), [0, 0, 0], [0.033, 0.16])
    with pytest.raises(ParameterError, match="noise"):
        kernel.run(ref, [0, 0, 0], [0.033, 0.16], noise=np.zeros((9, 3)))
    with pytest.raises(ParameterError, match="plant"):
        kernel.run(ref, [0, 0, 0], [0.033, -1.0])


def test_robustness_figures(design):
    from flatdesign import robustness_figures as rf
    sens = rf.sensitivity_data(design, mismatch=0.1, n=3, duration=40.0)
    assert sens.steady_state_error_m.shape == (3, 3)
    assert sens.steady_state_error_m[1, 1] < 1e-3  # no mismatch: essentially exact tracking
    assert sens.steady_state_error_m[2, 1] > sens.steady_state_error_m[1, 1]  # r error -> offset
    env = rf.error_envelope_data(design, runs=4, spec=mc.SweepSpec(duration=10.0), stride=20)
    assert env.paths.shape == (4, env.t.size, 2)
    assert np.all(env.median <= env.p95 + 1e-12) and np.all(env.p95 <= env.max + 1e-12)
    rf.sensitivity_plot(sens)
    rf.error_envelope_plot(env)


def test_kernel_applies_the_bad_input_rule_like_the_simulator(design):
    """An overflowing sample (a finite 1e308 m/s^2 disturbance) in the compiled kernel: wheels 0,
    flags clear, state unchanged, and the same trajectory as the accurate simulator."""
    import dataclasses

    from flatdesign.simulator import simulate
    d = dataclasses.replace(design, duration=5.0)
    t = d.sample_times()
    dist = d.disturbance.samples(t, d.controller.sample_time).copy()
    dist[200, 0] = 1e308
    noise = d.noise.samples(t.size)
    res = simulate(d, disturbance=dist, noise=noise)
    kernel = fast_kernel.FastKernel(d.controller_config())
    out = kernel.run(d.reference.evaluate(t), d.initial.pose, d.robot.params, d.initial.speed, noise, dist)
    assert out.failed_at is None
    assert np.array_equal(out.wheels[200], [0.0, 0.0]) and not out.flags[200].any()
    assert np.max(np.abs(out.poses[:-1] - res.pose)) <= 1e-9
    assert np.max(np.abs(out.wheels - res.wheels)) <= 1e-9
    assert np.array_equal(out.flags > 0.5, res.flags)


def test_missing_compiler_is_one_line_exit_2(monkeypatch, capsys):
    # The sweep compiles its kernel: a missing compiler is reported, not a traceback.
    from flatdesign.cli import main as cli_main
    monkeypatch.setenv("CC", "no-such-compiler-xyz")
    monkeypatch.setenv("FLATDESIGN_CACHE_DIR", str(__import__("tempfile").mkdtemp()))
    assert cli_main(["sweep", "--runs", "2", "--duration", "1", "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "CC" in err[0]
