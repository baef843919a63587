"""C export (issue 5): files, warning-free builds, API contract, and agreement
of the compiled C with the CasADi functions it is generated from."""

from __future__ import annotations

import ctypes
import dataclasses
import errno
import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from flatdesign.control.controller import AGE_NEVER
from flatdesign.control.inner_loop import inner_loop
from flatdesign.plants import ddwmr
from flatdesign.export.c_export import export_c, generate_c
from flatdesign.export.c_runtime import FD_BAD_INPUT, FD_SATURATED, FD_SINGULAR, CController, build_shared
from flatdesign.cli import main as cli_main
from flatdesign.simulation.design import load_design
from flatdesign.errors import ExportError

HERE = Path(__file__).resolve().parent
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion",
          "-Wfloat-conversion"]
COMPILERS = [c for c in ("gcc", "clang") if shutil.which(c)]

pytestmark = pytest.mark.skipif(not shutil.which("cc") and not COMPILERS, reason="no C compiler")


def _pd_design():
    """An explicit PD outer loop: the built-in ``default`` is a PID since its redesign."""
    base = load_design("default")
    ctl = dataclasses.replace(base.controller, type="pd", kp=9.0, kd=6.0, ki=0.0)
    return dataclasses.replace(base, controller=ctl, name="pd")


@pytest.fixture(scope="session")
def designs():
    # pd: FD_OUTER_ORDER 0 (no xi member); pid: the built-in default, FD_OUTER_ORDER 1
    return {"pd": _pd_design(), "pid": load_design("default")}


@pytest.fixture(scope="session")
def exports(tmp_path_factory, designs):
    """One export per (outer loop, precision), shared by the module."""
    root = tmp_path_factory.mktemp("c_export")
    out = {}
    for name, design in designs.items():
        for use_float in (False, True):
            key = (name, use_float)
            out[key] = root / f"{name}_{'float' if use_float else 'double'}"
            export_c(design, out[key], use_float=use_float)
    return out


@pytest.fixture(scope="session")
def c_pid(exports):
    return CController(exports[("pid", False)])


@pytest.fixture(scope="session")
def c_pd(exports):
    return CController(exports[("pd", False)])


def test_fixtures_cover_both_outer_loop_orders(designs, exports):
    assert designs["pd"].controller_config().outer_order == 0
    assert designs["pid"].controller_config().outer_order == 1
    for (name, use_float), d in exports.items():
        header = (d / "flatdesign_controller.h").read_text()
        order = "0" if name == "pd" else "1"
        assert re.search(rf"#define FD_OUTER_ORDER\s+{order}\b", header), (name, use_float)
        assert ("fd_real xi[2]" in header) == (name == "pid")


def test_header_documents_theta_wrapping_for_float(exports):
    header = (exports[("pd", True)] / "flatdesign_controller.h").read_text()
    comment = header.split("#ifndef", 1)[0]
    assert "--float" in comment and "[-pi, pi)" in comment and "wrapped" in comment


@pytest.mark.parametrize("turns", [0, 1, 1000, -1000, 10**6])
def test_any_finite_heading_gives_the_wrapped_headings_command(c_pd, turns):
    """The step reduces theta itself: a heading k full turns away gives the same wheels (to rounding)."""
    ref = [1.5, 0.0, 0.0, 0.15, -0.015, 0.0]
    theta = math.pi / 2 + 0.1
    wheels = []
    for th in (theta, theta + 2 * math.pi * turns):
        c_pd.reset(0.12)
        w, code = c_pd.step_plain([1.52, -0.01, th], ref)
        assert code >= 0
        wheels.append(w)
    tol = 1e-12 * max(1, abs(turns)) * 2 * math.pi * 6.67  # the rounding of theta + 2 pi k itself
    assert np.max(np.abs(wheels[0] - wheels[1])) <= tol


# --------------------------------------------------------------------------- files and CLI

def test_export_writes_the_documented_files(exports):
    d = exports[("pd", False)]
    for rel in ("flatdesign_controller.h", "flatdesign_controller.c", "fd_controller_gen.c",
                "fd_controller_gen.h", "Makefile", "example/main.c", "example/Makefile",
                "flatdesign_export.json"):
        assert (d / rel).is_file(), rel
    manifest = json.loads((d / "flatdesign_export.json").read_text())
    assert manifest["generator"] == "flatdesign" and manifest["float"] is False


def test_header_constants_match_the_design(exports, designs):
    header = (exports[("pid", True)] / "flatdesign_controller.h").read_text()
    cfg = designs["pid"].controller_config()
    macros = dict(re.findall(r"#define (FD_\w+)\s+(\S+)", header))
    assert float(macros["FD_SAMPLE_TIME"].rstrip("f")) == cfg.sample_time
    r, d, w_max = cfg.params
    assert float(macros["FD_WHEEL_RADIUS"].rstrip("f")) == r
    assert float(macros["FD_TRACK_WIDTH"].rstrip("f")) == d
    assert float(macros["FD_WHEEL_SPEED_MAX"].rstrip("f")) == w_max
    assert float(macros["FD_U_MAX"].rstrip("f")) == pytest.approx(r * w_max, rel=1e-7)
    assert macros["FD_STATE_SIZE"] == "6" and macros["FD_OUTER_ORDER"] == "1"
    assert (macros["FD_OK"], macros["FD_SATURATED"], macros["FD_SINGULAR"], macros["FD_BAD_INPUT"]) \
        == ("0", "1", "2", "(-1)")
    assert "typedef float fd_real;" in header
    assert "int fd_step(fd_state *s, const fd_real pose[3], const fd_real ref[6], fd_real wheel[2]);" \
        in header


def test_float_export_is_single_precision_throughout(exports):
    gen = (exports[("pid", True)] / "fd_controller_gen.c").read_text()
    code = re.sub(r"/\*.*?\*/", "", gen, flags=re.S)
    assert "double" not in code
    assert re.search(r"\bsinf\(", code) and not re.search(r"(?<![\w.])(sin|cos|fmax|fabs)\(", code)
    # every floating literal carries the f suffix
    assert not re.search(r"(?<![\w.])\d+\.\d*(?:e[+-]?\d+)?(?![\w.f])", code)


def test_refuses_to_overwrite_foreign_directories(tmp_path, designs):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(ExportError, match="refusing to overwrite"):
        export_c(designs["pd"], foreign)
    assert (foreign / "notes.txt").read_text() == "mine"
    (tmp_path / "file").write_text("x")
    with pytest.raises(ExportError, match="not a directory"):
        export_c(designs["pd"], tmp_path / "file")
    with pytest.raises(ExportError):
        export_c(42, tmp_path / "new")


def test_re_export_over_a_previous_export(tmp_path, designs):
    out = tmp_path / "ctrl"
    export_c(designs["pd"], out)
    (out / "fd_controller_gen.o").write_bytes(b"stale")
    paths = export_c(designs["pid"], out, use_float=True)
    assert not (out / "fd_controller_gen.o").exists()
    assert all(p.is_file() for p in paths)
    assert json.loads((out / "flatdesign_export.json").read_text())["float"] is True


def test_cli_export_c(tmp_path, capsys):
    assert cli_main(["export-c", "--out", str(tmp_path / "a"), "--float"]) == 0
    assert (tmp_path / "a" / "flatdesign_controller.h").is_file()
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "x").write_text("x")
    assert cli_main(["export-c", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refusing to overwrite" in err[0]
    assert cli_main(["export-c", "--out", str(tmp_path / "c"), "--design", "no-such-design"]) == 2


def _one_line_error(capsys):
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in captured.err, captured.err
    return err[0]


def _assert_complete_export(out):
    manifest = json.loads((out / "flatdesign_export.json").read_text())
    assert manifest["complete"] is True
    for rel in manifest["files"]:
        assert (out / rel).is_file() and (out / rel).stat().st_size > 0, rel
    assert not list(out.rglob(".*.tmp"))


def test_cli_export_over_an_export_whose_example_is_a_file(tmp_path, capsys):
    out = tmp_path / "ctrl"
    assert cli_main(["export-c", "--out", str(out), "--design", "default"]) == 0
    shutil.rmtree(out / "example")
    (out / "example").write_text("not a directory")
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    capsys.readouterr()
    assert cli_main(["export-c", "--out", str(out)]) == 2
    line = _one_line_error(capsys)
    assert "--out" in line and str(out / "example") in line and "not a directory" in line
    # refused before anything was removed: the previous export is untouched
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    (out / "example").unlink()
    assert cli_main(["export-c", "--out", str(out)]) == 0
    _assert_complete_export(out)


def test_cli_export_where_a_target_file_is_a_directory(tmp_path, capsys):
    out = tmp_path / "ctrl"
    assert cli_main(["export-c", "--out", str(out)]) == 0
    (out / "Makefile").unlink()
    (out / "Makefile").mkdir()
    capsys.readouterr()
    assert cli_main(["export-c", "--out", str(out)]) == 2
    line = _one_line_error(capsys)
    assert "--out" in line and str(out / "Makefile") in line
    (out / "Makefile").rmdir()
    assert cli_main(["export-c", "--out", str(out)]) == 0
    _assert_complete_export(out)


@pytest.mark.parametrize("fail_at", ["flatdesign_export.json", "fd_controller_gen.c", "example/Makefile"])
def test_write_failure_half_way_is_one_line_and_re_export_recovers(tmp_path, capsys, monkeypatch,
                                                                    fail_at):
    out = tmp_path / "ctrl"
    real_replace = os.replace
    calls = {"n": 0}

    def failing_replace(src, dst):
        if Path(dst) == out / fail_at and calls["n"] == 0:
            calls["n"] += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", failing_replace)
    assert cli_main(["export-c", "--out", str(out), "--float"]) == 2
    line = _one_line_error(capsys)
    assert "--out" in line and str(out / fail_at) in line and os.strerror(errno.ENOSPC) in line
    assert not list(out.rglob(".*.tmp")), "temporary file left behind"
    if (out / "flatdesign_export.json").exists():   # a partial export is marked as such ...
        assert json.loads((out / "flatdesign_export.json").read_text())["complete"] is False
        with pytest.raises(ExportError, match="incomplete export"):
            CController(out)
    # ... and the next export into the same directory completes it
    assert cli_main(["export-c", "--out", str(out)]) == 0
    _assert_complete_export(out)
    assert json.loads((out / "flatdesign_export.json").read_text())["float"] is False


def test_generate_c_write_error_is_an_export_error(tmp_path):
    x = ca.SX.sym("x")
    f = ca.Function("fdtest_sq", [x], [x ** 2])
    with pytest.raises(ExportError, match="cannot write"):
        generate_c([f], "fd_test_gen", tmp_path / "missing")


# --------------------------------------------------------------------------- builds

@pytest.mark.parametrize("compiler", COMPILERS)
@pytest.mark.parametrize("variant", [("pd", False), ("pd", True), ("pid", False), ("pid", True)])
def test_warning_free_build(exports, tmp_path, compiler, variant):
    d = exports[variant]
    for src in [*sorted(d.glob("*.c")), d / "example" / "main.c"]:
        cmd = [compiler, *STRICT, "-O2", f"-I{d}", "-c", str(src), "-o", str(tmp_path / (src.stem + ".o"))]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0 and not proc.stderr, f"{' '.join(cmd)}\n{proc.stderr}"


def test_no_mutable_globals(exports, tmp_path):
    if not shutil.which("nm"):
        pytest.skip("nm not available")
    d = exports[("pid", False)]
    objs = []
    for src in sorted(d.glob("*.c")):
        obj = tmp_path / (src.stem + ".o")
        subprocess.run(["cc", "-std=c99", "-O2", "-fno-common", "-c", str(src), "-o", str(obj)], check=True)
        objs.append(str(obj))
    symbols = subprocess.run(["nm", *objs], capture_output=True, text=True, check=True).stdout
    # D/d data, B/b bss, C common, G/g/S/s small data: all writable storage.
    writable = [line for line in symbols.splitlines() if re.match(r"^\S*\s+[DdBbCGgSs]\s", line)]
    assert not writable, writable
    assert not re.search(r"\b(malloc|calloc|realloc|free)\b", symbols)


def test_makefile_builds_the_static_library_and_example(exports, tmp_path):
    if not shutil.which("make"):
        pytest.skip("make not available")
    d = tmp_path / "copy"
    shutil.copytree(exports[("pd", True)], d)
    subprocess.run(["make", "-s", "-C", str(d), "example"], check=True, capture_output=True)
    assert (d / "libflatdesign_controller.a").is_file()
    run = subprocess.run([str(d / "example" / "fd_example"), "60"], capture_output=True, text=True, timeout=30)
    assert run.returncode == 0, run.stderr
    final = float(re.search(r"final error (\S+) m", run.stdout).group(1))
    assert final < 1e-3
    # the documented one-line build also works
    exe = tmp_path / "one_line"
    subprocess.run(f"cc -std=c99 -O2 -I{d} {d}/example/main.c {d}/flatdesign_controller.c "
                   f"{d}/fd_controller_gen.c -lm -o {exe}", shell=True, check=True)


# --------------------------------------------------------------------------- agreement with CasADi

def _relative_agreement(c_values, py_values, rtol=1e-12):
    c_values, py_values = np.asarray(c_values), np.asarray(py_values)
    scale = np.maximum(np.abs(py_values), 1e-300)
    return np.max(np.abs(c_values - py_values) / scale)


def _rho_points(rng, n):
    theta = rng.uniform(-math.pi, math.pi, n)
    u = rng.choice([-1, 1], n) * 10.0 ** rng.uniform(-2, 1, n)
    a = rng.normal(0, 1, (n, 2)) * 10.0 ** rng.uniform(-3, 3, (n, 1))
    # edge cases: theta at and next to +-pi, 0; |u| tiny (rho itself divides
    # by u: it is only ever called with |u| >= u_min); huge accelerations
    eps = np.finfo(float).eps
    edge_theta = np.array([math.pi, -math.pi, np.nextafter(math.pi, 0), np.nextafter(-math.pi, 0),
                           0.0, 1e-300, math.pi / 2, -math.pi / 2])
    edge_u = np.array([0.02, -0.02, 0.02 * (1 + eps), 1e-6, -1e-6, 1e3])
    tt, uu = np.meshgrid(edge_theta, edge_u)
    m = tt.size
    edge_a = np.tile([[1e6, -1e6]], (m, 1))
    return (np.r_[theta, tt.ravel()], np.r_[u, uu.ravel()], np.r_[a, edge_a])


def test_compiled_rho_matches_casadi(tmp_path_factory):
    build = tmp_path_factory.mktemp("rho_c")
    loop = inner_loop(ddwmr.MODEL)
    th, u_, a_ = ca.SX.sym("theta"), ca.SX.sym("u"), ca.SX.sym("a", 2)
    # rho depends on the heading and the speed only: (theta, u, a) -> (a_t, omega)
    w = loop.feedback(ca.vertcat(0, 0, th), u_, a_, ca.DM([0.033, 0.16, 6.67]))
    rho = ca.Function("fdtest_rho", [th, u_, a_], [w[0], w[1]], ["theta", "u", "a"], ["a_t", "omega"])
    generate_c([rho], "fd_test_gen", build)
    shutil.copyfile(HERE / "c" / "rho_batch.c", build / "rho_batch.c")
    lib = ctypes.CDLL(str(build_shared([build / "fd_test_gen.c", build / "rho_batch.c"], [build],
                                       name="libfdtest")))
    rng = np.random.default_rng(5)
    theta, u, a = _rho_points(rng, 12000)
    n = theta.size
    a_t, omega = np.zeros(n), np.zeros(n)
    dbl = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    lib.fdtest_rho_many.argtypes = [ctypes.c_int, dbl, dbl, dbl, dbl, dbl]
    lib.fdtest_rho_many(n, theta, u, np.ascontiguousarray(a), a_t, omega)
    ref_at, ref_om = rho.map(n)(theta[None, :], u[None, :], a.T)
    assert _relative_agreement(a_t, np.array(ref_at).ravel()) <= 1e-12
    assert _relative_agreement(omega, np.array(ref_om).ravel()) <= 1e-12


def _step_points(rng, n, cfg):
    layout = cfg.state_layout
    x = np.zeros((n, cfg.state_size))
    x[:, 0] = rng.choice([-1, 1], n) * 10.0 ** rng.uniform(-4, 0.5, n)
    x[: n // 10, 0] = rng.uniform(-0.03, 0.03, n // 10)   # around and inside the guard
    x[n // 10: n // 10 + 3, 0] = [0.0, cfg.guard_floor, -cfg.guard_floor]
    x[:, layout["xi"]] = rng.normal(0, 0.5, (n, layout["xi"].stop - layout["xi"].start))
    pose = np.column_stack([rng.normal(0, 2, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    # the plausibility check: most points have no measurement yet, a fifth a recent one
    # near (accepted) or far (an outlier) from the measured position
    x[:, layout["age"]] = AGE_NEVER
    recent = slice(n // 5, 2 * n // 5)
    x[recent, layout["age"]] = rng.integers(0, 3, n // 5)[:, None]
    x[recent, layout["y_last"]] = pose[recent, 0:2] + rng.normal(0, 0.03, (n // 5, 2)) * 10.0 ** rng.uniform(
        -1, 1.5, (n // 5, 1))
    pose[:50, 2] = np.repeat([math.pi, -math.pi], 25)
    ref = rng.normal(0, 1, (n, 6)) * 10.0 ** rng.uniform(-2, 2, (n, 1))  # large accelerations too
    dist = rng.normal(0, 0.1, (n, 2))
    # inside the guard but within the wheel limit (stiff gains saturate the
    # random points above): on the path, at the speed the state says
    m = slice(n - 20, n)
    x[m, 0] = rng.uniform(-0.019, 0.019, 20)
    x[m, layout["xi"]] = 0.0
    ref[m, 0:2] = pose[m, 0:2]
    ref[m, 2:4] = x[m, 0:1] * np.column_stack([np.cos(pose[m, 2]), np.sin(pose[m, 2])])
    ref[m, 4:6] = 0.0
    dist[m] = 0.0
    return x, pose, ref, dist


@pytest.mark.parametrize("name", ["pd", "pid"])
def test_compiled_step_matches_casadi(c_pd, c_pid, designs, name):
    cfg = designs[name].controller_config()
    ctrl = {"pd": c_pd, "pid": c_pid}[name]
    x, pose, ref, dist = _step_points(np.random.default_rng(6), 10000, cfg)
    x_next, wheels, codes = ctrl.step_many(x, pose, ref, dist)
    n = x.shape[0]
    res = cfg.step_function.map(n)(x.T, pose.T, ref.T, dist.T)
    py_x, py_w, py_flags, _, py_valid = (np.array(r).T for r in res)
    valid = py_valid[:, 0] > 0.5
    assert _relative_agreement(x_next, py_x) <= 1e-12
    assert _relative_agreement(wheels[valid], py_w[valid]) <= 1e-12
    expected = np.where(valid, py_flags[:, 0] * FD_SATURATED + py_flags[:, 1] * FD_SINGULAR, FD_BAD_INPUT)
    assert np.array_equal(codes, expected)
    assert np.all(wheels[~valid] == 0.0)
    # the sample covers every branch: guard, saturation, both, neither, and outliers
    assert {-1, 0, 1, 2, 3} <= set(codes.tolist())
    assert np.any(py_flags[:, 2] > 0.5)


# --------------------------------------------------------------------------- API contract

def _nominal(design):
    ref = design.reference.evaluate([0.0])[0]
    return np.array(design.initial.pose), ref


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_bad_input_leaves_state_unchanged(c_pid, designs, bad):
    pose, ref = _nominal(designs["pid"])
    c_pid.reset(0.1)
    c_pid.step(pose, ref)  # non-trivial state
    good_state = c_pid.state_bytes()
    for slot in range(9):
        p, r = pose.copy(), ref.copy()
        (p if slot < 3 else r)[slot if slot < 3 else slot - 3] = bad
        wheels, code = c_pid.step_plain(p, r)
        assert code == FD_BAD_INPUT and np.array_equal(wheels, [0.0, 0.0])
        assert c_pid.state_bytes() == good_state
    wheels, flags = c_pid.step([0.0, 0.0, 0.0], ref, (bad, 0.0))
    assert c_pid.status == FD_BAD_INPUT and c_pid.state_bytes() == good_state
    # the next valid call works and equals a call from the same state
    x_before = c_pid.state
    wheels, code = c_pid.step_plain(pose, ref)
    _, w_ref, _ = c_pid.step_many(x_before[None, :], pose, ref)
    assert code >= 0 and np.array_equal(wheels, w_ref[0])


def test_saturated_and_singular_together_give_3(c_pid):
    c_pid.reset(0.0)  # from rest: the guard is active
    _, code = c_pid.step_plain([5.0, 5.0, 0.0], [0, 0, 0, 0, 0, 0])
    assert code == FD_SATURATED | FD_SINGULAR == 3
    c_pid.reset(-0.1)  # reverse, within the limit: guard inactive
    _, code = c_pid.step_plain([0.0, 0.0, 0.0], [0, 0, -0.1, 0, 0, 0])
    assert code == 0


def test_init_from_rest_and_reverse(c_pid):
    for speed in (0.0, -0.2, 0.2):
        c_pid.reset(speed)
        assert np.array_equal(c_pid.state, [speed, 0.0, 0.0, 0.0, 0.0, AGE_NEVER])


@pytest.mark.parametrize("speed", [3.3e28, -1e29, 0.3, float("inf")])
def test_init_clamps_to_the_rim_speed_so_the_controller_recovers(c_pid, speed):
    """fd_init with an absurd speed used to leave every later fd_step at FD_BAD_INPUT."""
    import ctypes
    c_pid._lib.fd_init(c_pid._state, ctypes.c_double(speed))
    u = c_pid.state[0]
    assert abs(u) <= 0.033 * 6.67 and (u == 0.0 if not math.isfinite(speed) else abs(u) == pytest.approx(0.22011))
    _, code = c_pid.step_plain([1.5, 0.0, math.pi / 2], [1.5, 0, 0, 0.15, -0.015, 0])
    assert code >= 0


# --------------------------------------------------------------------------- huge finite inputs

def _wild(pose, ref, kind):
    pose, ref = np.array(pose, float), np.array(ref, float)
    if kind == "ref":
        ref[4] = 1e308          # p_dx'' finite but absurd
    elif kind == "ref_y":
        ref[5] = -1e308         # p_dy''
    else:
        pose[:] = 1e308
    return pose, ref


def _normal_inputs(design, n=60):
    """A short stretch of a closed-loop run: the inputs a controller normally sees."""
    from flatdesign.simulation.simulator import simulate
    run = simulate(dataclasses.replace(design, duration=(n + 500) * design.controller.sample_time))
    dist = design.disturbance.samples(run.t, design.controller.sample_time)
    k = slice(500, 500 + n)
    return run.pose[k], run.ref[k], dist[k], run.u[500]


def _controller(runtime, cfg, c_lib):
    from flatdesign.control.controller import SampledController
    if runtime == "python":
        return SampledController(cfg)
    ctrl = CController.__new__(CController)  # a second handle on the cached library
    ctrl.__dict__.update(c_lib.__dict__)
    ctrl._state = ctypes.create_string_buffer(ctrl._lib.fdrt_state_size())
    ctrl._state_p = ctypes.cast(ctrl._state, ctypes.c_void_p)
    return ctrl


def _state_of(ctrl):
    """Exact state: the C struct's bytes, or the Python array's bytes."""
    return ctrl.state_bytes() if isinstance(ctrl, CController) else np.asarray(ctrl.state).tobytes()


@pytest.mark.parametrize("kind", ["ref", "ref_y", "pose"])
@pytest.mark.parametrize("name", ["pd", "pid"])
@pytest.mark.parametrize("runtime", ["python", "c"])
def test_huge_finite_input_is_bad_input(designs, c_pd, c_pid, name, kind, runtime):
    """One sample with p_d'' = +-1e308 (or pose = 1e308) overflows inside the step, so it is
    bad input although finite: FD_BAD_INPUT in C, ``last_valid`` False in Python, wheels
    (0, 0), flags clear, state exactly unchanged. The following normal samples then give
    exactly what a twin controller that never saw the wild sample gives.

    (Before the overflow check the clamps turned the NaN into bounded garbage, e.g. both
    wheels at -w_max, full reverse, in answer to a huge forward request.)
    """
    design = designs[name]
    cfg = design.controller_config()
    c_lib = {"pd": c_pd, "pid": c_pid}[name]
    pose, ref, dist, u0 = _normal_inputs(design)
    hit, twin = _controller(runtime, cfg, c_lib), _controller(runtime, cfg, c_lib)
    for ctrl in (hit, twin):
        ctrl.reset(u0)
        for k in range(10):
            ctrl.step(pose[k], ref[k], dist[k])
    before = _state_of(hit)
    assert before == _state_of(twin)
    wheels, flags = hit.step(*_wild(pose[10], ref[10], kind), dist[10])
    assert not hit.last_valid
    if runtime == "c":
        assert hit.status == FD_BAD_INPUT
    assert np.array_equal(wheels, [0.0, 0.0]) and not np.any(flags)
    assert _state_of(hit) == before
    # the twin skips sample 10 altogether
    for k in range(11, len(pose)):
        w_hit, f_hit = hit.step(pose[k], ref[k], dist[k])
        w_twin, f_twin = twin.step(pose[k], ref[k], dist[k])
        assert hit.last_valid and np.all(np.isfinite(w_hit))
        assert np.array_equal(w_hit, w_twin) and np.array_equal(f_hit, f_twin), k
        assert _state_of(hit) == _state_of(twin), k


def test_huge_finite_input_python_and_c_agree(designs, c_pid):
    """Same verdict and the same numbers in both runtimes around the wild sample."""
    design = designs["pid"]
    cfg = design.controller_config()
    pose, ref, dist, u0 = _normal_inputs(design, n=30)
    py, c = _controller("python", cfg, c_pid), _controller("c", cfg, c_pid)
    for ctrl in (py, c):
        ctrl.reset(u0)
    for k in range(len(pose)):
        p, r = _wild(pose[k], ref[k], "ref") if k == 10 else (pose[k], ref[k])
        w_py, f_py = py.step(p, r, dist[k])
        w_c, f_c = c.step(p, r, dist[k])
        assert py.last_valid == c.last_valid == (k != 10)
        assert np.max(np.abs(w_py - w_c)) <= 1e-12 * max(cfg.limits)
        assert np.array_equal(f_py, f_c)


@pytest.mark.parametrize("kind", ["ref", "pose"])
@pytest.mark.parametrize("name", ["pd", "pid"])
@pytest.mark.parametrize("runtime", ["python", "c"])
def test_closed_loop_recovers_from_one_huge_sample(designs, c_pd, c_pid, name, kind, runtime):
    """In closed loop one 1e308 sample is rejected: the robot coasts one sample with stopped
    wheels (it stands still, model B), the controller keeps its state, and the trajectory
    rejoins the undisturbed one to 1e-9 m within 15 s; Python and C alike."""
    from flatdesign.simulation.simulator import simulate

    design = dataclasses.replace(designs[name], duration=30.0)
    cfg = design.controller_config()
    ctrl = _controller(runtime, cfg, {"pd": c_pd, "pid": c_pid}[name])
    k0 = 1000

    class OneWildSample:
        def __init__(self):
            self.k = 0
            self.valid = []

        def reset(self, speed):
            ctrl.reset(speed)
            self.k = 0

        @property
        def state(self):
            return ctrl.state

        def step(self, pose, ref, dist):
            if self.k == k0:
                pose, ref = _wild(pose, ref, kind)
            self.k += 1
            out = ctrl.step(pose, ref, dist)
            self.valid.append(ctrl.last_valid)
            return out

    nominal = simulate(design)
    wrapper = OneWildSample()
    hit = simulate(design, controller=wrapper)
    assert [k for k, v in enumerate(wrapper.valid) if not v] == [k0]
    assert np.array_equal(hit.wheels[k0], [0.0, 0.0]) and not hit.flags[k0].any()
    assert np.array_equal(hit.pose[k0 + 1], hit.pose[k0])  # stopped wheels: it stands still
    assert hit.u[k0 + 1] == hit.u[k0]                      # state unchanged
    assert np.all(np.isfinite(hit.wheels)) and np.all(np.isfinite(hit.pose))
    deviation = np.max(np.abs(hit.pose[:, :2] - nominal.pose[:, :2]), axis=1)
    assert deviation[:k0 + 1].max() <= 1e-9 and 1e-4 < deviation.max() < 0.02
    assert deviation[k0 + 1500:].max() <= 1e-9
