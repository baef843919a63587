"""C export (issues 5 and 12): every built-in design of every plant exports, compiles warning-free,
reproduces its own scenario in C, records what it was exported from, is refused when uncertified,
keeps the DDWMR's API, and computes what the CasADi functions it is generated from compute.

Directory safety (re-export, locks, links) and hostile names are in test_c_export_safety.py."""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import json
import math
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from export_helpers import (
    BUILTIN,
    COMPILERS,
    HERE,
    PRECISIONS,
    STRICT,
    build_example,
    compile_strict,
    pd_design,
    relative_agreement,
    step_points,
    summary_of,
)

from flatdesign import __version__, compile_cache
from flatdesign.cli import main as cli_main
from flatdesign.control.controller import AGE_NEVER, SampledController, limit_check_function
from flatdesign.control.inner_loop import inner_loop
from flatdesign.errors import ExportError, ParameterError
from flatdesign.export.c_export import export_c, generate_c
from flatdesign.export.c_runtime import FD_BAD_INPUT, FD_LIMIT_EXCEEDED, FD_SATURATED, FD_SINGULAR, CController
from flatdesign.export.record import canonical_design_toml, design_identity, export_record
from flatdesign.plants import ddwmr
from flatdesign.simulation import references
from flatdesign.simulation.design import (
    builtin_design_text,
    design_from_dict,
    load_design,
)
from flatdesign.simulation.simulator import simulate

pytestmark = pytest.mark.skipif(not COMPILERS, reason="no C compiler (gcc or clang)")
#: The example in double prints what `flatdesign simulate` computes (issue 12, item 5).
EXAMPLE_TOLERANCE = 1e-9      # m
#: The float build against the double one: see test_c_sil.py (FLOAT_TOLERANCE).
FLOAT_EXAMPLE_TOLERANCE = 1e-4  # m
#: The C step against CasADi's virtual machine, relative (same operations, no contraction).
STEP_RTOL = 1e-12


@pytest.fixture(scope="session")
def designs():
    """Every built-in design, plus the default circle with a PD loop (FD_OUTER_ORDER 0)."""
    return {"pd": pd_design(), **{name: load_design(name) for name in BUILTIN}}


class _Exports(dict):
    """``exports[(name, precision)]``: one export per design and precision, made on first use."""

    def __init__(self, root, designs):
        super().__init__()
        self.root, self.designs = root, designs

    def __missing__(self, key):
        name, precision = key
        out = self.root / f"{name}_{precision}"
        # built-in designs by name, as `export-c --design NAME` does (identified by their file)
        source = name if name in BUILTIN else self.designs[name]
        export_c(source, out, use_float=precision == "float", allow_uncertified=True)
        self[key] = out
        return out


@pytest.fixture(scope="session")
def exports(tmp_path_factory, designs):
    return _Exports(tmp_path_factory.mktemp("c_export"), designs)


@pytest.fixture(scope="session")
def runs():
    """Python simulations of the designs, once each."""
    cache = {}

    def get(design):
        if id(design) not in cache:
            cache[id(design)] = simulate(design)
        return cache[id(design)]
    return get


@pytest.fixture(scope="session")
def c_pid(exports):
    ctrl = CController(exports[("default", "double")])
    lib = ctrl._lib  # the DDWMR's own entry points (the runtime binds the generic ones only)
    lib.fd_init.argtypes, lib.fd_init.restype = [ctypes.c_void_p, ctypes.c_double], None
    lib.fd_step.argtypes, lib.fd_step.restype = [ctypes.c_void_p] * 4, ctypes.c_int
    return ctrl


@pytest.fixture(scope="session")
def c_pd(exports):
    return CController(exports[("pd", "double")])


def _macros(header: str) -> dict:
    return dict(re.findall(r"#define (FD_\w+)\s+(.+?)(?:\s*/\*.*)?$", header, flags=re.M))


def _real(text: str) -> float:
    return float(text.strip().rstrip("f"))


# --------------------------------------------------------------------------- every design exports

@pytest.mark.parametrize("name", BUILTIN)
def test_every_builtin_design_exports_or_is_refused_for_its_reason(designs, tmp_path, name):
    design = designs[name]
    refusals = export_record(design, design_identity(name)).refusals()
    out = tmp_path / "ctrl"
    if refusals:
        with pytest.raises(ExportError, match="not certified.*--allow-uncertified"):
            export_c(name, out)
        assert not out.exists()  # refused before anything was written
        export_c(name, out, allow_uncertified=True)
    else:
        export_c(name, out)
    manifest = json.loads((out / "flatdesign_export.json").read_text())
    assert manifest["certified"] is (not refusals) and manifest["certificate"]["refusals"] == refusals
    header = (out / "flatdesign_controller.h").read_text()
    first = "\n".join(header.splitlines()[:6])
    assert ("UNCERTIFIED" in first) is bool(refusals) and ("UNCERTIFIED" in header) is bool(refusals)
    for reason in refusals:
        assert reason.split(" (")[0] in header


@pytest.mark.skipif(not shutil.which("make"), reason="make not available")
@pytest.mark.parametrize("precision", PRECISIONS)
def test_the_example_refuses_a_bad_duration_in_one_line(exports, tmp_path, precision):
    """A NaN, infinite, huge (its sample count would overflow), zero, negative or unparsable duration: exit 2,
    one line on stderr, nothing on stdout; a short valid one runs its samples."""
    exe = build_example(exports[("pd", precision)], tmp_path)
    for argv in (["nan"], ["inf"], ["-inf"], ["1e308"], ["3e9"], ["-5"], ["0"], ["-0"], ["abc"], ["10x"], [""],
                 ["1", "2"]):
        run = subprocess.run([str(exe), *argv], capture_output=True, text=True, timeout=60)
        err = run.stderr.strip().splitlines()
        assert run.returncode == 2 and run.stdout == "" and len(err) == 1, (argv, run)
        assert err[0].startswith("fd_example: ") and "expected" in err[0], (argv, err)
        if len(argv) == 1:
            assert "duration_s: expected a finite number of seconds > 0" in err[0] and f"got '{argv[0]}'" in err[0]
    run = subprocess.run([str(exe), "0.05"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and summary_of(run.stdout)["samples"] == 6, run.stderr  # t = 0, Ts, ..., 0.05 s


def test_the_fixtures_cover_both_outer_loop_shapes_and_an_uncertified_design(designs, exports):
    assert designs["pd"].controller_config().outer_order == 0
    assert designs["default"].controller_config().outer_order == 1
    assert export_record(designs["paper"], design_identity("paper")).refusals()  # Criterion 2 fails
    for name, order in (("pd", "0"), ("default", "1")):
        header = (exports[(name, "double")] / "flatdesign_controller.h").read_text()
        assert _macros(header)["FD_OUTER_ORDER"] == order
        assert ("fd_real xi[FD_FLAT_OUTPUTS][FD_OUTER_ORDER];" in header) == (order != "0")


@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("name", ["pd", *BUILTIN])
@pytest.mark.parametrize("compiler", COMPILERS)
def test_warning_free_build(exports, tmp_path, compiler, name, precision):
    compile_strict(compiler, exports[(name, precision)], tmp_path)


def test_no_mutable_globals(exports, tmp_path):
    if not shutil.which("nm"):
        pytest.skip("nm not available")
    d = exports[("default", "double")]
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


@pytest.mark.skipif(not shutil.which("make"), reason="make not available")
@pytest.mark.parametrize("name", BUILTIN)
def test_example_runs_the_designs_scenario_and_prints_what_simulate_computes(exports, designs, runs, tmp_path, name):
    """example/ runs the design's reference, initial state and duration; in double its final and
    maximum errors are those of `flatdesign simulate` to 1e-9 m, in float within the float bound."""
    design = designs[name]
    py = runs(design)
    for precision, tol in (("double", EXAMPLE_TOLERANCE), ("float", FLOAT_EXAMPLE_TOLERANCE)):
        exe = build_example(exports[(name, precision)], tmp_path / precision)
        run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
        summary = summary_of(run.stdout)
        assert summary["samples"] == design.n_samples == py.t.size
        assert abs(summary["final_error"] - py.error_norm[-1]) <= tol, precision
        assert abs(summary["max_error"] - py.error_norm.max()) <= tol, precision
        if precision == "double":
            assert summary["saturated"] == py.flags[:, 0].sum() and summary["singular"] == py.flags[:, 1].sum()


@pytest.mark.skipif(not shutil.which("make"), reason="make not available")
def test_example_prints_the_protocol_and_the_documented_one_line_build_works(exports, tmp_path):
    d = exports[("default", "double")]
    exe = tmp_path / "one_line"
    subprocess.run(f"cc -std=c99 -O2 -I{d} {d}/example/main.c {d}/example/fd_example_plant.c "
                   f"{d}/flatdesign_controller.c {d}/fd_controller_gen.c -lm -o {exe}", shell=True, check=True)
    out = subprocess.run([str(exe), "1"], capture_output=True, text=True, check=True).stdout
    lines = out.splitlines()
    assert lines[0] == "# fd-example 1"
    assert "# columns: k t[s] p_x[m] p_y[m] theta[rad] w_R[rad/s] w_L[rad/s] err[m]" in lines
    assert summary_of(out)["samples"] == 101  # 1 s at 100 Hz, t = 0 and t = 1 included


# --------------------------------------------------------------------------- header and manifest

@pytest.mark.parametrize("name", ["pd", *BUILTIN])
def test_header_dimensions_and_constants_match_the_design(exports, designs, name):
    design = designs[name]
    cfg = design.controller_config()
    loop = cfg.inner
    for precision in PRECISIONS:
        header = (exports[(name, precision)] / "flatdesign_controller.h").read_text()
        macros = _macros(header)
        ints = {k: int(macros[k]) for k in ("FD_PLANT_STATE_SIZE", "FD_FLAT_OUTPUTS", "FD_ORDER", "FD_REF_SIZE",
                                            "FD_ACTUATORS", "FD_PROLONGATION_STATES", "FD_OUTER_ORDER",
                                            "FD_STATE_SIZE", "FD_DIRECTION")}
        assert ints == {"FD_PLANT_STATE_SIZE": len(loop.plant_states), "FD_FLAT_OUTPUTS": loop.flat_dimension,
                        "FD_ORDER": loop.order, "FD_REF_SIZE": (loop.order + 1) * loop.flat_dimension,
                        "FD_ACTUATORS": len(loop.actuators), "FD_PROLONGATION_STATES": len(loop.prolongation_states),
                        "FD_OUTER_ORDER": cfg.outer_order, "FD_STATE_SIZE": cfg.state_size,
                        "FD_DIRECTION": cfg.direction}
        assert _real(macros["FD_SAMPLE_TIME"]) == pytest.approx(cfg.sample_time, rel=1e-7)
        for key, value in zip(design.model.parameter_keys, cfg.params):
            assert _real(macros[f"FD_PARAM_{key.upper()}"]) == pytest.approx(value, rel=1e-7)
        def initializer(key, macros=macros):
            return [_real(v) for v in macros[key].strip("{} ").split(",")]
        assert initializer("FD_ACTUATOR_LOW") == pytest.approx(list(cfg.ranges.low), rel=1e-7)
        assert initializer("FD_ACTUATOR_HIGH") == pytest.approx(list(cfg.ranges.high), rel=1e-7)
        if cfg.ranges.is_symmetric():
            assert initializer("FD_ACTUATOR_LIMITS") == pytest.approx(list(cfg.ranges.high), rel=1e-7)
        else:  # a push-only thrust: no |act| <= limit form to offer
            assert "FD_ACTUATOR_LIMITS" not in macros
        assert (macros["FD_OK"], macros["FD_SATURATED"], macros["FD_SINGULAR"], macros["FD_BAD_INPUT"]) \
            == ("0", "1", "2", "(-1)")
        assert f"typedef {precision} fd_real;" in header
        # the reference layout is spelled out, derivative-major
        names = [c.name for c in loop.flat_output]
        assert f"ref[{loop.flat_dimension}] = {names[0]}'" in header
        comment = header.split("#ifndef", 1)[0]
        assert "--float" in comment and "[-pi, pi)" in comment and "wrapped" in comment


def test_ddwmr_header_keeps_its_constants(exports, designs):
    header = (exports[("default", "float")] / "flatdesign_controller.h").read_text()
    cfg = designs["default"].controller_config()
    macros = _macros(header)
    r, d, w_max = cfg.params
    assert _real(macros["FD_WHEEL_RADIUS"]) == r and _real(macros["FD_TRACK_WIDTH"]) == d
    assert _real(macros["FD_WHEEL_SPEED_MAX"]) == w_max
    assert _real(macros["FD_U_MIN"]) == cfg.guard_floor
    assert _real(macros["FD_U_MAX"]) == pytest.approx(r * w_max, rel=1e-7)
    assert macros["FD_STATE_SIZE"] == "6" and macros["FD_OUTER_ORDER"] == "1"
    assert "int fd_step(fd_state *s, const fd_real pose[3], const fd_real ref[6], fd_real wheel[2]);" in header
    assert "void fd_init(fd_state *s, fd_real initial_speed);" in header
    assert re.search(r"typedef struct \{\n    fd_real u;.*\n    fd_real xi\[FD_FLAT_OUTPUTS\]\[FD_OUTER_ORDER\];.*\n"
                     r"    fd_real y_last\[FD_FLAT_OUTPUTS\];.*\n    fd_real age;.*\n\} fd_state;", header)


MINMAX_CHECK_C = r"""
#include <math.h>
#include <stdio.h>
#define casadi_real REAL
HELPERS
int main(void)
{
    static volatile REAL v[] = {0.0, -0.0, 1.0, -1.0, 0.5, -2.5, 1e-40, -1e-40, 1e30, -1e30, NAN, -NAN,
                                INFINITY, -INFINITY};
    const int n = (int)(sizeof v / sizeof v[0]);
    int i, j, bad = 0;
    for (i = 0; i < n; ++i) for (j = 0; j < n; ++j) {
        const REAL got[2] = {casadi_fmax(v[i], v[j]), casadi_fmin(v[i], v[j])};
        const REAL want[2] = {FMAX(v[i], v[j]), FMIN(v[i], v[j])};
        int k;
        for (k = 0; k < 2; ++k) {
            /* equal values (+0 == -0: C99 F.10.9.2 leaves the sign of a zero result unspecified,
             * and gcc's constant folding and glibc's fmax differ there themselves) or both NaN */
            if (isnan(want[k]) ? !isnan(got[k]) : got[k] != want[k]) {
                ++bad;
            }
        }
    }
    printf("%d %d\n", n * n, bad);
    return 0;
}
"""


def test_inline_min_max_helpers_give_libms_results(exports, tmp_path):
    """The export writes CasADi's casadi_fmax/casadi_fmin without a libm call (codegen.py): for every
    pair of special values (signed zeros, subnormals, huge, NaN, infinities) they equal fmax/fmin,
    a NaN argument being ignored as C99 says."""
    for precision in PRECISIONS:
        gen = (exports[("default", precision)] / "fd_controller_gen.c").read_text()
        helpers = re.findall(r"^static casadi_real casadi_fm(?:ax|in)\(casadi_real x, casadi_real y\) \{.*?^\}",
                             gen, flags=re.S | re.M)
        assert len(helpers) == 2 and not re.search(r"\bfm(ax|in)f?\(", "".join(helpers))
        suffix = "f" if precision == "float" else ""
        program = (MINMAX_CHECK_C.replace("HELPERS", "\n".join(helpers)).replace("FMAX", "fmax" + suffix)
                   .replace("FMIN", "fmin" + suffix).replace("REAL", precision))
        src, exe = tmp_path / f"minmax_{precision}.c", tmp_path / f"minmax_{precision}"
        src.write_text(program)
        subprocess.run(["cc", "-std=c99", "-O2", str(src), "-lm", "-o", str(exe)], check=True)
        pairs, bad = map(int, subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split())
        assert pairs == 196 and bad == 0


def test_float_export_is_single_precision_throughout(exports):
    gen = (exports[("default", "float")] / "fd_controller_gen.c").read_text()
    code = re.sub(r"/\*.*?\*/", "", gen, flags=re.S)
    assert "double" not in code
    assert re.search(r"\bsinf\(", code) and not re.search(r"(?<![\w.])(sin|cos|fmax|fabs)\(", code)
    # every floating literal carries the f suffix
    assert not re.search(r"(?<![\w.])\d+\.\d*(?:e[+-]?\d+)?(?![\w.f])", code)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_manifest_and_header_record_the_design(exports, designs):
    design = designs["default"]
    out = exports[("default", "double")]
    manifest = json.loads((out / "flatdesign_export.json").read_text())
    header = (out / "flatdesign_controller.h").read_text()
    cert = design.controller.certificate
    digest = hashlib.sha256(builtin_design_text("default").encode()).hexdigest()
    assert manifest["design"]["name"] == manifest["design_name"] == "default"
    assert manifest["design"]["sha256"] == digest and digest in header
    assert manifest["design"]["sha256_of"] == "built-in design file flatdesign/designs/default.toml"
    canonical = hashlib.sha256(canonical_design_toml(design).encode()).hexdigest()
    assert manifest["design"]["canonical_sha256"] == canonical and canonical in header
    assert manifest["plant"]["model"] == "ddwmr" and 'plant "ddwmr"' in header
    assert {k: v["value"] for k, v in manifest["plant"]["parameters"].items()} == design.plant.values
    assert manifest["plant"]["parameters"]["wheel_radius"]["unit"] == "m"
    for key, value in design.plant.values.items():
        assert f"{key} = {value!r}" in header
    outer = manifest["outer_loop"]
    assert outer["num"] == list(cert.num) == [-9.0, -27.0, -27.0] and outer["den"] == list(cert.den) == [1.0, 0.0]
    assert "numerator   [-9.0, -27.0, -27.0]" in header and "denominator [1.0, 0.0]" in header
    assert outer["sample_time_s"] == 0.01 and outer["discretization"] == "zoh"
    assert "sampled at 0.01 s (zoh" in header
    c = manifest["certificate"]
    assert c["criterion1"]["holds"] is True and c["criterion2"]["holds"] is True
    assert c["criterion2"]["minimum"] == cert.criterion2_min and c["criterion2"]["omega_rad_s"] == cert.criterion2_omega
    assert f"minimum {cert.criterion2_min:.6g} at w = {cert.criterion2_omega:.6g} rad/s" in header
    assert c["sampled"]["stable"] is True and c["scenario"]["settled"] is True
    assert manifest["version"] == manifest["flatdesign"] == __version__ and f"flatdesign {__version__}" in header
    assert manifest["api"]["reference_size"] == 6 and manifest["precision"] == "double"
    assert manifest["feasibility"]["feasible"] is True and "Feasibility of its reference" in header
    # every file's hash, and nothing else
    files = manifest["files"]
    on_disk = {str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} - {"flatdesign_export.json"}
    assert set(files) == on_disk
    assert all(_sha(out / rel) == digest for rel, digest in files.items())


def test_two_gain_sets_under_one_name_are_told_apart(tmp_path, designs):
    """A design file is identified by its bytes, a design built in Python by its canonical TOML."""
    text = builtin_design_text("default")
    path = tmp_path / "mine.toml"
    path.write_text(text.replace("kp = 27.0", "kp = 26.0"))
    export_c(path, tmp_path / "a")
    record = json.loads((tmp_path / "a" / "flatdesign_export.json").read_text())["design"]
    assert record["name"] == "default"  # the same name as the built-in design ...
    assert record["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()  # ... told apart by the hash
    assert record["sha256"] != hashlib.sha256(text.encode()).hexdigest()
    assert record["sha256_of"] == f"design file {path}"
    pd = designs["pd"]
    export_c(pd, tmp_path / "b")
    record = json.loads((tmp_path / "b" / "flatdesign_export.json").read_text())["design"]
    assert record["sha256"] == hashlib.sha256(canonical_design_toml(pd).encode()).hexdigest()
    assert record["sha256_of"] == "canonical TOML (built in Python)"
    other = dataclasses.replace(pd, controller=dataclasses.replace(pd.controller, kd=6.5))
    assert design_identity(other).sha256 != record["sha256"]


@pytest.mark.parametrize("name", ["pd", *BUILTIN])
def test_canonical_toml_holds_every_field(designs, name):
    """The canonical TOML is a design file that loads back to the very same design: a faithful identity."""
    design = designs[name]
    rebuilt = design_from_dict(tomllib.loads(canonical_design_toml(design)))
    assert rebuilt == design
    assert canonical_design_toml(rebuilt) == canonical_design_toml(design)


# --------------------------------------------------------------------------- certified or refused

def _one_line_error(capsys):
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in captured.err, captured.err
    return err[0]


def test_cli_refuses_an_uncertified_design_unless_allowed(tmp_path, capsys):
    out = tmp_path / "ctrl"
    assert cli_main(["export-c", "--out", str(out), "--design", "paper"]) == 2
    line = _one_line_error(capsys)
    assert "'paper' is not certified: Criterion 2 fails" in line and "--allow-uncertified" in line
    assert not out.exists()
    assert cli_main(["export-c", "--out", str(out), "--design", "paper", "--allow-uncertified"]) == 0
    assert "UNCERTIFIED" in capsys.readouterr().out
    assert "UNCERTIFIED" in "\n".join((out / "flatdesign_controller.h").read_text().splitlines()[:4])


@pytest.mark.parametrize("change, reason", [
    # a sample time the PID loop cannot stand: the sampled error dynamics are unstable
    (lambda d: dataclasses.replace(d, controller=dataclasses.replace(d.controller, sample_time=0.5)),
     "the sampled error dynamics are unstable at Ts = 0.5 s"),
    # the default design settles at 4.6 s: stopped at 3 s, its own scenario has not
    (lambda d: dataclasses.replace(d, duration=3.0), "its own scenario does not settle"),
])
def test_refused_designs_name_the_reason(designs, tmp_path, change, reason):
    design = change(designs["default"])
    with pytest.raises(ExportError, match=re.escape(reason)):
        export_c(design, tmp_path / "ctrl")
    assert not (tmp_path / "ctrl").exists()
    export_c(design, tmp_path / "ctrl", allow_uncertified=True)
    head = "\n".join((tmp_path / "ctrl" / "flatdesign_controller.h").read_text().splitlines()[:8])
    assert "UNCERTIFIED" in head and reason in head


def test_an_infeasible_reference_is_refused_unless_allowed(designs, tmp_path, capsys):
    """A circle faster than the rim speed (0.3 > r w_max = 0.22 m/s): no controller can follow it."""
    base = designs["default"]
    fast = dataclasses.replace(base, reference=dataclasses.replace(base.reference, speed=0.3), duration=20.0)
    with pytest.raises(ParameterError, match="infeasible for the actuators.*--allow-infeasible"):
        export_c(fast, tmp_path / "ctrl", allow_uncertified=True)
    assert not (tmp_path / "ctrl").exists()
    export_c(fast, tmp_path / "ctrl", allow_uncertified=True, allow_infeasible=True)
    head = "\n".join((tmp_path / "ctrl" / "flatdesign_controller.h").read_text().splitlines()[:14])
    assert "WARNING: the reference is infeasible for the actuators (exported with --allow-infeasible)" in head
    manifest = json.loads((tmp_path / "ctrl" / "flatdesign_export.json").read_text())
    assert manifest["feasibility"]["feasible"] is False and manifest["allow_infeasible"] is True
    assert manifest["feasibility"]["peak_fraction"] > 1


def test_cli_export_c(tmp_path, capsys):
    assert cli_main(["export-c", "--out", str(tmp_path / "a"), "--float"]) == 0
    assert "certified" in capsys.readouterr().out
    assert (tmp_path / "a" / "flatdesign_controller.h").is_file()
    assert cli_main(["export-c", "--out", str(tmp_path / "c"), "--design", "no-such-design"]) == 2
    assert "no-such-design" in _one_line_error(capsys)


def test_generate_c_write_error_is_an_export_error(tmp_path):
    x = ca.SX.sym("x")
    f = ca.Function("fdtest_sq", [x], [x ** 2])
    with pytest.raises(ExportError, match="cannot write"):
        generate_c([f], "fd_test_gen", tmp_path / "missing")


# --------------------------------------------------------------------------- the DDWMR's API, unchanged

def _ddwmr_exports(designs):
    return [(name, p) for name in ("pd", *BUILTIN) if designs[name].model.name == "ddwmr" for p in PRECISIONS]


def _build_program(source: Path, export_dir: Path, exe: Path, compiler: str = "cc"):
    cmd = [compiler, *STRICT, "-O2", f"-I{export_dir}", str(source), str(export_dir / "flatdesign_controller.c"),
           str(export_dir / "fd_controller_gen.c"), "-lm", "-o", str(exe)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0 and not proc.stderr, f"{' '.join(cmd)}\n{proc.stderr}"
    return exe


def _lines(text):
    return {line.split()[0]: line.split()[1:] for line in text.splitlines()}


@pytest.mark.parametrize("compiler", COMPILERS)
def test_programs_written_against_the_ddwmr_api_compile_warning_free(exports, designs, compiler):
    """tests/c/legacy_api.c (every symbol of the DDWMR's API as exports had it) and the example
    program exports shipped before (tests/c/legacy_example_main.c, verbatim) compile with -Werror
    against every DDWMR export (what they compute is checked below)."""
    for name, precision in _ddwmr_exports(designs):
        for program in ("legacy_api.c", "legacy_example_main.c"):
            cmd = [compiler, *STRICT, "-O2", "-fsyntax-only", f"-I{exports[(name, precision)]}",
                   str(HERE / "c" / program)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            assert proc.returncode == 0 and not proc.stderr, f"{' '.join(cmd)}\n{proc.stderr}"


def test_code_written_against_the_ddwmr_api_behaves_the_same(exports, designs, tmp_path):
    """legacy_api.c computes, through fd_init, fd_step and fd_step_disturbed, what the CasADi step computes."""
    for name, precision in _ddwmr_exports(designs):
        d = exports[(name, precision)]
        exe = _build_program(HERE / "c" / "legacy_api.c", d, tmp_path / f"api_{name}_{precision}")
        got = _lines(subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout)
        cfg = designs[name].controller_config()
        r, dw, w_max = cfg.params
        real = np.float32 if precision == "float" else np.float64
        const = [float(v) for v in got["constants"]]
        expected = [cfg.sample_time, r, dw, w_max, cfg.guard_floor, r * w_max, cfg.direction, cfg.outer_order,
                    cfg.state_size]
        assert const == pytest.approx(expected, rel=1e-7)
        assert got["codes"] == ["0", "1", "2", "-1", "1" if precision == "float" else "0"]
        size = np.dtype(real).itemsize
        assert got["sizes"] == [str(size), str(cfg.state_size * size), "0"]
        if cfg.outer_order:
            assert got["xi_offset"] == [str(size)]
        # fd_init, fd_step, fd_step_disturbed against the CasADi step from the same state
        tol = 1e-12 if precision == "double" else 1e-5
        state = cfg.initial_state(0.1)
        assert float(got["init"][0]) == pytest.approx(0.1, rel=1e-7)
        if cfg.outer_order:
            state[cfg.state_layout["xi"]] = [0.01, -0.01]
        pose = np.array([1.7, -0.2, 1.5], real).astype(float)
        ref = np.array([1.5, 0.0, 0.0, 0.15, -0.015, 0.0], real).astype(float)
        nxt, wheels, flags, _, valid = (np.array(v).ravel() for v in cfg.step_function(state, pose, ref, [0, 0]))
        code = int(flags[0]) * FD_SATURATED + int(flags[1]) * FD_SINGULAR
        assert int(got["step"][0]) == code and valid[0] == 1
        assert np.allclose([float(v) for v in got["wheel"]], wheels, rtol=tol, atol=tol * w_max)
        assert float(got["u"][0]) == pytest.approx(nxt[0], rel=tol, abs=tol)
        dist = np.array([0.01, -0.02], real).astype(float)
        _, wheels2, flags2, _, _ = (np.array(v).ravel() for v in cfg.step_function(nxt, pose, ref, dist))
        assert np.allclose([float(v) for v in got["wheel_disturbed"]], wheels2, rtol=tol, atol=tol * w_max)
        assert got["bad"] == ["-1"] and got["wheel_bad"] == ["0", "0"]
        assert float(got["init_clamped"][0]) == pytest.approx(r * w_max, rel=1e-7)


@pytest.mark.parametrize("name", ["pd", "default"])
def test_the_previous_example_program_still_runs_the_same(exports, designs, tmp_path, name):
    """The example program exports shipped before (tests/c/legacy_example_main.c, verbatim) builds
    against the new export with -Werror and prints the errors the simulator computes for its circle."""
    design = designs[name]
    exe = _build_program(HERE / "c" / "legacy_example_main.c", exports[(name, "double")], tmp_path / "legacy")
    out = subprocess.run([str(exe), "60"], capture_output=True, text=True, check=True).stdout
    summary = summary_of(out)
    r, w_max = design.plant.wheel_radius, design.plant.wheel_speed_max
    speed = 0.25 * w_max * r
    scenario = dataclasses.replace(design, reference=references.Circle(radius=1.0, speed=speed), duration=60.0,
                                   initial=design.initial.replace(pose=(1.2, -0.1, 1.3), speed=speed))
    # the exported controller (its integral limit comes from the design's own reference)
    py = simulate(scenario, controller=SampledController(design.controller_config()), substeps=10)
    n = int(summary["samples"])
    assert n == 6000
    assert abs(summary["final_error"] - py.error_norm[n - 1]) <= EXAMPLE_TOLERANCE
    assert abs(summary["max_error"] - py.error_norm[:n].max()) <= EXAMPLE_TOLERANCE
    assert summary["final_error"] < 1e-3


# --------------------------------------------------------------------------- agreement with CasADi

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
    lib = ctypes.CDLL(str(compile_cache.build_shared([build / "fd_test_gen.c", build / "rho_batch.c"], [build],
                                                     name="libfdtest")))
    rng = np.random.default_rng(5)
    theta, u, a = _rho_points(rng, 12000)
    n = theta.size
    a_t, omega = np.zeros(n), np.zeros(n)
    dbl = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
    lib.fdtest_rho_many.argtypes = [ctypes.c_int, dbl, dbl, dbl, dbl, dbl]
    lib.fdtest_rho_many(n, theta, u, np.ascontiguousarray(a), a_t, omega)
    ref_at, ref_om = rho.map(n)(theta[None, :], u[None, :], a.T)
    assert relative_agreement(a_t, np.array(ref_at).ravel()) <= STEP_RTOL
    assert relative_agreement(omega, np.array(ref_om).ravel()) <= STEP_RTOL


@pytest.mark.parametrize("name", ["pd", *BUILTIN])
def test_compiled_step_matches_casadi(exports, designs, runs, name):
    design = designs[name]
    cfg = design.controller_config()
    ctrl = CController(exports[(name, "double")])
    v, x, ref, dist = step_points(design, runs(design), np.random.default_rng(6), 10000)
    v_next, act, codes = ctrl.step_many(v, x, ref, dist)
    n = v.shape[0]
    res = cfg.step_function.map(n)(v.T, x.T, ref.T, dist.T)
    py_v, py_act, py_flags, _, py_valid = (np.array(r).T for r in res)
    valid = py_valid[:, 0] > 0.5
    assert relative_agreement(v_next, py_v) <= STEP_RTOL
    assert relative_agreement(act[valid], py_act[valid]) <= STEP_RTOL
    crossed = np.zeros(n)
    if cfg.inner.monitored_names:  # the step's FD_LIMIT_EXCEEDED bit, at the state it measured
        check = limit_check_function(cfg)
        crossed = np.max(np.array(check.map(n)(v.T, x.T, py_act.T)), axis=0).ravel() > 0.5
    expected = np.where(valid, py_flags[:, 0] * FD_SATURATED + py_flags[:, 1] * FD_SINGULAR
                        + crossed * FD_LIMIT_EXCEEDED, FD_BAD_INPUT)
    assert np.array_equal(codes, expected)
    assert np.all(act[~valid] == 0.0)
    # the sample covers every branch: guard (with or without saturation: a car inside the guard
    # steers to its limit), saturation, neither, bad input and outliers
    assert {-1, 0, 1} <= set(codes.tolist()) and {2, 3} & set(codes.tolist())
    assert np.any(py_flags[:, 2] > 0.5)


@pytest.mark.parametrize("name", BUILTIN)
def test_compiled_reference_matches_the_python_reference(exports, designs, name):
    design = designs[name]
    ctrl = CController(exports[(name, "double")])
    t = np.linspace(0.0, design.duration, 97)
    got = np.array([ctrl.reference(ti) for ti in t])
    want = design.reference_vector(t)
    assert np.max(np.abs(got - want)) <= 1e-12 * max(1.0, np.max(np.abs(want)))


# --------------------------------------------------------------------------- API contract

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


def _nominal(design):
    return design.initial.plant_state(), design.reference_vector([0.0])[0]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("name", BUILTIN)
def test_bad_input_leaves_state_unchanged(exports, designs, name, bad):
    design = designs[name]
    ctrl = CController(exports[(name, "double")])
    x, ref = _nominal(design)
    ctrl.reset(design.initial.prolongation())
    ctrl.step(x, ref)  # non-trivial state
    good_state = ctrl.state_bytes()
    for slot in range(x.size + ref.size):
        p, r = x.copy(), ref.copy()
        if slot < x.size:
            p[slot] = bad
        else:
            r[slot - x.size] = bad
        act, code = ctrl.step_plain(p, r)
        assert code == FD_BAD_INPUT and np.array_equal(act, np.zeros_like(act))
        assert ctrl.state_bytes() == good_state
    dist = np.zeros(design.inner.flat_dimension)
    dist[0] = bad
    ctrl.step(x, ref, dist)
    assert ctrl.status == FD_BAD_INPUT and ctrl.state_bytes() == good_state
    # the next valid call works and equals a call from the same state
    before = ctrl.state
    act, code = ctrl.step_plain(x, ref)
    _, act_ref, _ = ctrl.step_many(before[None, :], x, ref)
    assert code >= 0 and np.array_equal(act, act_ref[0])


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
        c_pid._lib.fd_init(c_pid._state, ctypes.c_double(speed))  # the DDWMR's own entry point
        assert np.array_equal(c_pid.state, [speed, 0.0, 0.0, 0.0, 0.0, AGE_NEVER])


@pytest.mark.parametrize("speed", [3.3e28, -1e29, 0.3, float("inf")])
def test_init_clamps_to_the_rim_speed_so_the_controller_recovers(c_pid, speed):
    """fd_init with an absurd speed used to leave every later fd_step at FD_BAD_INPUT."""
    c_pid._lib.fd_init(c_pid._state, ctypes.c_double(speed))
    u = c_pid.state[0]
    assert abs(u) <= 0.033 * 6.67 and (u == 0.0 if not math.isfinite(speed) else abs(u) == pytest.approx(0.22011))
    _, code = c_pid.step_plain([1.5, 0.0, math.pi / 2], [1.5, 0, 0, 0.15, -0.015, 0])
    assert code >= 0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -1e30, 1e300])
@pytest.mark.parametrize("name", BUILTIN)
def test_state_set_refuses_a_state_the_step_never_recovers_from(exports, designs, name, bad):
    """fd_state_set with NaN, Inf or an entry of 1e30 or more (or a negative age) returns FD_BAD_INPUT and
    keeps the old state, so the next step is valid; every state fd_state_get gives is taken back unchanged."""
    design = designs[name]
    ctrl = CController(exports[(name, "double")])
    x, ref = _nominal(design)
    ctrl.reset(design.initial.prolongation())
    ctrl.step(x, ref)
    good, saved = ctrl.state_bytes(), ctrl.state
    ctrl.state = saved  # a saved state restores exactly
    assert ctrl.state_bytes() == good
    wrong = [(slot, bad) for slot in range(saved.size)] + [(saved.size - 1, -1.0)]
    for slot, value in wrong:
        v = saved.copy()
        v[slot] = value
        assert ctrl._lib.fd_state_set(ctrl._state, ctrl._ptr(v)) == FD_BAD_INPUT, slot
        assert ctrl.state_bytes() == good, slot
        with pytest.raises(ParameterError, match="fd_state_set refused it, the state is unchanged"):
            ctrl.state = v
    assert ctrl._lib.fd_state_set(None, ctrl._ptr(saved)) == FD_BAD_INPUT
    assert ctrl._lib.fd_state_set(ctrl._state, None) == FD_BAD_INPUT and ctrl.state_bytes() == good
    _, code = ctrl.step_plain(x, ref)
    assert code != FD_BAD_INPUT


@pytest.mark.parametrize("speed", [3.3e28, -1e29])
def test_state_set_clamps_a_carried_input_as_init_does(c_pid, speed):
    """A speed beyond the rim speed (but below 1e30) is clamped, as fd_init does: the controller recovers."""
    c_pid._lib.fd_init(c_pid._state, ctypes.c_double(speed))
    by_init = c_pid.state[0]
    assert by_init == math.copysign(by_init, speed) and abs(by_init) == pytest.approx(0.22011)
    c_pid.reset(0.0)
    v = c_pid.state
    v[0] = speed
    c_pid.state = v
    assert c_pid.state[0] == by_init
    _, code = c_pid.step_plain([1.5, 0.0, math.pi / 2], [1.5, 0, 0, 0.15, -0.015, 0])
    assert code >= 0


def test_the_ddwmr_step_is_the_generic_step(c_pid):
    """fd_step is fd_step_plant under the DDWMR's names: the same numbers and codes."""
    pose, ref = [1.6, -0.1, 1.4], [1.5, 0.0, 0.0, 0.15, -0.015, 0.0]
    results = []
    for call in ("generic", "ddwmr"):
        c_pid.reset(0.1)
        if call == "generic":
            act, code = c_pid.step_plain(pose, ref)
        else:
            c_pid._x[:] = pose
            c_pid._ref[:] = ref
            code = c_pid._lib.fd_step(c_pid._state_p, c_pid._x_p, c_pid._ref_p, c_pid._act_p)
            act = c_pid._act.astype(float)
        results.append((act.tolist(), code, c_pid.state_bytes()))
    assert results[0] == results[1]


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
    return run.state[k], run.ref[k], dist[k], run.prolongation[500, 0]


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
@pytest.mark.parametrize("name", ["pd", "default"])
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
    c_lib = {"pd": c_pd, "default": c_pid}[name]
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
    design = designs["default"]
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
        assert np.max(np.abs(w_py - w_c)) <= 1e-12 * max(cfg.ranges.high)
        assert np.array_equal(f_py, f_c)


@pytest.mark.parametrize("kind", ["ref", "pose"])
@pytest.mark.parametrize("name", ["pd", "default"])
@pytest.mark.parametrize("runtime", ["python", "c"])
def test_closed_loop_recovers_from_one_huge_sample(designs, c_pd, c_pid, name, kind, runtime):
    """In closed loop one 1e308 sample is rejected: the robot coasts one sample with stopped
    wheels (it stands still, model B), the controller keeps its state, and the trajectory
    rejoins the undisturbed one to 1e-9 m within 15 s; Python and C alike."""
    from flatdesign.simulation.simulator import simulate

    design = dataclasses.replace(designs[name], duration=30.0)
    cfg = design.controller_config()
    ctrl = _controller(runtime, cfg, {"pd": c_pd, "default": c_pid}[name])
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
    assert np.array_equal(hit.actuators[k0], [0.0, 0.0]) and not hit.flags[k0].any()
    assert np.array_equal(hit.state[k0 + 1], hit.state[k0])  # stopped wheels: it stands still
    assert hit.prolongation[k0 + 1, 0] == hit.prolongation[k0, 0]  # state unchanged
    assert np.all(np.isfinite(hit.actuators)) and np.all(np.isfinite(hit.state))
    deviation = np.max(np.abs(hit.state[:, :2] - nominal.state[:, :2]), axis=1)
    assert deviation[:k0 + 1].max() <= 1e-9 and 1e-4 < deviation.max() < 0.02
    assert deviation[k0 + 1500:].max() <= 1e-9


def _waypoints_design_file(tmp_path, count):
    """The built-in waypoints design on ``count`` waypoints (a zigzag, 0.5 m apart)."""
    text = builtin_design_text("waypoints")
    points = ", ".join(f"[{0.5 * k}, {0.3 * (k % 2)}]" for k in range(count))
    text = re.sub(r"^points = .*$", f"points = [{points}]", text, count=1, flags=re.M)
    text = re.sub(r"^duration = .*$", "duration = 1000.0", text, count=1, flags=re.M)
    path = tmp_path / f"w{count}.toml"
    path.write_text(text)
    return path


def test_a_reference_too_large_for_c_is_refused_in_one_line_before_anything_is_written(tmp_path, capsys):
    from flatdesign.export.c_api import MAX_REFERENCE_OPERATIONS, check_reference_size
    out = tmp_path / "out"
    assert cli_main(["export-c", "--out", str(out), "--design", str(_waypoints_design_file(tmp_path, 400))]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"design.reference: expected a reference whose C jet takes at most {MAX_REFERENCE_OPERATIONS} operations" \
        in err
    assert not out.exists()
    check_reference_size(load_design(_waypoints_design_file(tmp_path, 150)))  # within the cap: no error
