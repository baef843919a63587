"""Processor in the loop (issue 12, item 6): the exported controller of every built-in design
of every plant cross-compiled for a Cortex-M4F and run in QEMU (mps2-an386) for 60 simulated
seconds, against the host build of the same program, in float and in double; code size,
worst-case stack, and the DDWMR's flash/stack budget."""

from __future__ import annotations

import fcntl
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from export_helpers import BUILTIN

from flatdesign.errors import CompilerError, ExportError, ParameterError, ParameterTypeError
from flatdesign.export import pil
from flatdesign.export.c_export import export_c
from flatdesign.simulation.design import load_design

REASON = pil.missing_tools()
needs_pil = pytest.mark.skipif(REASON is not None, reason=f"PIL tools missing: {REASON}")
PRECISIONS = ["float", "double"]
SAMPLES_60_S = 6001   # 60 s at the default design's Ts = 0.01 s: t = 0, ..., 60 s
#: Samples between printed data lines in the tests (1 in benchmarks/bench_pil.py): fewer lines
#: through semihosting keep QEMU fast; every tenth sample is still compared.
PRINT_EVERY = 10
#: The float build against the double one in the loop (tests/test_c_sil.py states it).
FLOAT_TOLERANCE = 1e-4  # m
# Relative error put into one controller constant of the ARM build only: a wrong
# digit in the fourth place, as a miscompiled or misprinted constant would be.
MUTATION = 1e-3
# Stack-probe cases with the heading in (-pi, pi], the float header's precondition.
WRAPPED_CASES = ("tracking", "saturating", "standstill", "reverse", "bad_input")


@pytest.fixture(scope="module")
def runs(tmp_path_factory, worker_id):
    """``runs(design, precision) -> (export_dir, PilResult)`` for a built-in design.

    The exports, the builds and the 60 s runs of a design (both precisions: the float
    bound needs the double run) happen once per test session: pytest-xdist workers share
    them through the session's base directory (under a lock); each worker only re-reads
    the outputs and re-measures (fast).
    """
    shared = tmp_path_factory.getbasetemp()
    if worker_id != "master":
        shared = shared.parent
    cache = {}

    def get(name, precision):
        if (name, precision) not in cache:
            root = shared / f"pil_{name}"
            with open(shared / f"pil_{name}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                if not (root / "done").is_file():
                    shutil.rmtree(root, ignore_errors=True)
                    tools = pil.find_tools()
                    for p in PRECISIONS:
                        export_c(name, root / p, use_float=p == "float", allow_uncertified=True)
                        pil.build(root / p, tools, print_every=PRINT_EVERY)
                        (root / f"qemu_{p}.txt").write_text(pil.run_qemu(root / p, tools))
                        (root / f"host_{p}.txt").write_text(pil.run_host(root / p))
                    (root / "done").write_text("")
            for p in PRECISIONS:
                cache[name, p] = root / p, pil.analyse(
                    root / p, (root / f"qemu_{p}.txt").read_text(), (root / f"host_{p}.txt").read_text(),
                    double_host_output=(root / "host_double.txt").read_text())
        return cache[name, precision]

    return get


def _copy(export_dir: Path, tmp_path: Path) -> Path:
    """A built export to mutate (copy2 keeps the mtimes: make rebuilds only what changes)."""
    target = tmp_path / "copy"
    shutil.copytree(export_dir, target, symlinks=True)
    return target


# --------------------------------------------------------------------------- QEMU against host

@needs_pil
@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("name", BUILTIN)
def test_qemu_matches_the_host_build(runs, name, precision):
    """Every built-in design of every plant: QEMU and the host agree on every printed sample,
    to 1e-9 m in double and within the float bound in float."""
    _, result = runs(name, precision)
    design = load_design(name)
    samples = int(round(pil.PIL_DURATION_S / design.controller.sample_time)) + 1
    cmp = result.comparison
    assert result.pil.summary["samples"] == result.host.summary["samples"] == samples
    assert cmp.samples == (samples - 1) // PRINT_EVERY + 1
    assert result.pil.column("k")[-1] == (samples - 1) // PRINT_EVERY * PRINT_EVERY
    if precision == "double":
        assert cmp.tolerance_m == pil.DOUBLE_POSITION_TOL_M == 1e-9
    else:
        # what float allows: at least half a float spacing at the largest coordinate, else the
        # float build's own distance from the double build, which is within the float bound of the
        # software-in-the-loop tests (a saturating or switching loop carries roundings further)
        scale = np.max(np.abs(result.host.data[:, result.host.length_columns]))
        spacing = float(np.spacing(np.float32(scale)))
        assert 0.5 * spacing <= cmp.tolerance_m <= FLOAT_TOLERANCE
    assert cmp.within_tolerance, (cmp.max_length_difference_m, cmp.tolerance_m)
    assert set(cmp.max_abs_difference) == set(result.pil.columns)
    assert len(result.pil.length_columns) >= 3  # the flat outputs and the error norm, in metres


@needs_pil
@pytest.mark.parametrize("precision", PRECISIONS)
def test_the_comparison_catches_a_perturbed_constant_in_the_arm_build(runs, precision, tmp_path):
    export_dir, result = runs("default", precision)
    d = _copy(export_dir, tmp_path)
    header = (d / "flatdesign_controller.h").read_text()
    radius = float(re.search(r"#define FD_WHEEL_RADIUS\s+([0-9.eE+-]+)f?", header).group(1))
    gen = d / "fd_controller_gen.c"
    text = gen.read_text()
    literal = re.compile(r"(?<![\w.])(\d+\.\d*(?:e[+-]?\d+)?)(f?)(?![\w.])")
    hits = [m for m in literal.finditer(text) if abs(float(m.group(1)) - radius) <= 1e-7 * radius]
    assert hits, "the wheel radius is a literal of the generated step"
    m = hits[0]
    gen.write_text(text[:m.start()] + repr(radius * (1 + MUTATION)) + m.group(2) + text[m.end():])
    tools = pil.find_tools()
    subprocess.run([tools.make, "-s", "-C", str(d / "pil"), "arm/fd_example.elf"], check=True,
                   capture_output=True)
    mutated = pil.parse_output(pil.run_qemu(d, tools))
    cmp = pil.compare(mutated, result.host, result.comparison.tolerance_m)
    assert not cmp.within_tolerance, cmp.max_length_difference_m


@needs_pil
def test_make_pil_is_the_documented_command(runs, tmp_path):
    """``make -C OUT pil`` on a fresh export builds and runs the same program as run_pil."""
    _, result = runs("default", "float")
    out = tmp_path / "ctrl"
    export_c("default", out, use_float=True)
    # the PIL Makefile's defaults print every sample; the shared runs print every tenth
    proc = subprocess.run(["make", "-s", "-C", str(out), "pil"], capture_output=True, text=True,
                          timeout=pil.PIL_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-2000:]
    again = pil.parse_output(proc.stdout, "make pil")
    assert np.array_equal(again.data[::PRINT_EVERY], result.pil.data) and again.summary == result.pil.summary
    host = subprocess.run(["make", "-s", "-C", str(out), "pil-host"], capture_output=True, text=True,
                          timeout=pil.PIL_TIMEOUT_S)
    assert np.array_equal(pil.parse_output(host.stdout, "make pil-host").data[::PRINT_EVERY], result.host.data)


@needs_pil
def test_exit_status_faults_and_timeout(runs, tmp_path):
    export_dir, _ = runs("default", "float")
    tools = pil.find_tools()
    d = _copy(export_dir, tmp_path)
    main = d / "example" / "main.c"
    original = main.read_text()
    # a firmware that never exits (not a slow scenario: the scenario's length is no timeout)
    main.write_text(original.replace("    fd_init_state(&state", "    for (;;) {\n    }\n    fd_init_state(&state"))
    subprocess.run([tools.make, "-s", "-C", str(d / "pil"), "arm/fd_example.elf"], check=True, capture_output=True)
    with pytest.raises(ExportError, match=r"no exit after 0\.2 s"):
        pil.run_qemu(d, tools, timeout_s=0.2)
    for change, status in ((("    fd_init_state(&state", "    return 3;\n    fd_init_state(&state"), 3),
                           # a store to an unmapped address: bus fault, the start-up's handler exits 1
                           (("    fd_init_state(&state",
                             "    *(volatile int *)0xE0100000u = 1;\n    fd_init_state(&state"), 1)):
        assert change[0] in original, change[0]
        main.write_text(original.replace(change[0], change[1]))
        subprocess.run([tools.make, "-s", "-C", str(d / "pil"), "arm/fd_example.elf"], check=True,
                       capture_output=True)
        with pytest.raises(ExportError, match=rf"qemu-system-arm: exit status {status}\b"):
            pil.run_qemu(d, tools, timeout_s=60)


# --------------------------------------------------------------------------- size and stack

@needs_pil
def test_float_build_meets_the_flash_and_stack_budget(runs):
    """The DDWMR's float build: at most 16 KiB of flash and 512 B of stack (issue 12)."""
    _, result = runs("default", "float")
    size = result.size
    assert 0 < size.objects_text + size.objects_rodata <= size.linked_flash <= pil.FLASH_BUDGET_FLOAT_B
    assert size.linked_data == 0   # no mutable globals, nothing copied to RAM
    assert result.stack_wrapped_heading.bytes <= pil.STACK_BUDGET_FLOAT_B
    assert max(result.stack_measured[c] for c in WRAPPED_CASES) <= pil.STACK_BUDGET_FLOAT_B


@needs_pil
def test_float_stack_budget_holds_for_any_heading(runs):
    """The step reduces every angle to [-pi, pi) before sinf/cosf, so newlib's large-argument reduction
    (__kernel_rem_pio2f, a 416 B frame, reached for |theta| > 201 rad) never runs: a heading of 1e7 rad
    needs the stack of a wrapped one. The static bound still counts that path (it cannot know the
    argument's range); without it the chain meets the budget, and the measurement agrees."""
    _, result = runs("default", "float")
    assert result.stack_measured["large_heading"] <= result.stack_wrapped_heading.bytes <= pil.STACK_BUDGET_FLOAT_B


@needs_pil
@pytest.mark.parametrize("precision", PRECISIONS)
@pytest.mark.parametrize("name", BUILTIN)
def test_stack_analysis_agrees_with_gcc_and_with_the_target(runs, name, precision):
    export_dir, result = runs(name, precision)
    static, wrapped, measured = result.stack, result.stack_wrapped_heading, result.stack_measured
    # the chain starts with the controller's own functions, sized by gcc
    names = [n for n, _, _ in static.chain]
    assert names[:3] == ["fd_step_plant", "fd_step_plant_disturbed", "fdgen_step"]
    assert {src for _, _, src in static.chain[:3]} == {"gcc -fstack-usage"}
    # the disassembly parser, used for libm and libgcc, gives gcc's frames where both exist
    disasm = pil.stack_usage(export_dir, frames_from="disassembly")
    own = [name for name, _, src in static.chain if src == "gcc -fstack-usage"]
    assert all(disasm.frames[n] == static.frames[n] for n in own), own
    # every call gcc's -fcallgraph-info reports is an edge of the analysed graph
    for caller, callee in pil.callgraph_edges(export_dir):
        if caller in static.calls:
            assert static.aliases.get(callee, callee) in static.calls[caller], (caller, callee)
    # painted-stack measurement in QEMU: never above the static bound, which is tight
    assert set(measured) == {*WRAPPED_CASES, "large_heading"}
    assert max(measured[c] for c in WRAPPED_CASES) <= wrapped.bytes
    # a huge heading is reduced inside the step: it takes the wrapped heading's stack
    assert measured["large_heading"] <= wrapped.bytes <= static.bytes
    assert max(measured.values()) >= 0.9 * wrapped.bytes  # the bound is tight


# --------------------------------------------------------------------------- protocol and bad input

GOOD = ("# fd-example 1\n# columns: k t[s] x[m] w[rad/s]\n0 0 1.25 3\n1 0.01 1.5 2.5\n"
        "# a comment\nsummary samples=2 final_error=1e-3 saturated=0\n")


def test_parse_output_reads_the_protocol():
    out = pil.parse_output(GOOD)
    assert out.columns == ("k", "t", "x", "w") and out.units == ("", "s", "m", "rad/s")
    assert out.length_columns == (2,)
    assert np.array_equal(out.column("x"), [1.25, 1.5])
    assert out.summary == {"samples": 2.0, "final_error": 1e-3, "saturated": 0.0}
    with pytest.raises(ParameterError, match="name"):
        out.column("y")


@pytest.mark.parametrize("text, message", [
    ("", "line 1: expected '# fd-example 1'"),
    ("# fd-example 2\n", "line 1"),
    (GOOD.replace("# columns: k t[s] x[m] w[rad/s]\n", ""), "line 2: data line before"),
    (GOOD.replace("0 0 1.25 3", "0 0 1.25"), "line 3: expected 4 values, got 3"),
    (GOOD.replace("0 0 1.25 3", "0 0 x 3"), "line 3: a value is not a number"),
    (GOOD.replace("summary samples=2 final_error=1e-3 saturated=0\n", ""), "no summary line"),
    (GOOD + "0 0 1 1\n", "nothing may follow the summary"),
    (GOOD.replace("samples=2", "samples"), "expected 'summary NAME=VALUE"),
    (GOOD.replace("# columns: k", "# columns: 9k"), "bad or repeated columns"),
])
def test_parse_output_rejects_what_breaks_the_protocol(text, message):
    with pytest.raises(ExportError, match=re.escape(message)):
        pil.parse_output(text, "output")


def test_compare_needs_the_same_samples():
    a = pil.parse_output(GOOD)
    b = pil.parse_output(GOOD.replace("1 0.01 1.5 2.5\n", ""))
    with pytest.raises(ExportError, match="different samples"):
        pil.compare(a, b, 1e-9)
    c = pil.compare(a, pil.parse_output(GOOD.replace("1.5 2.5", "1.5000001 2.5")), 1e-9)
    assert not c.within_tolerance and c.max_length_difference_m == pytest.approx(1e-7)


def _path_with(tmp_path, names, fake=None):
    """A PATH holding only links to ``names`` (and ``fake`` scripts)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name in names:
        if shutil.which(name):
            os.symlink(shutil.which(name), bin_dir / name)
    for name, script in (fake or {}).items():
        (bin_dir / name).write_text(script)
        (bin_dir / name).chmod(0o755)
    return str(bin_dir)


def test_missing_tools_give_one_line_errors(tmp_path, monkeypatch):
    if not shutil.which("make"):
        pytest.skip("make not available")
    monkeypatch.setenv("PATH", _path_with(tmp_path, ["make"]))
    with pytest.raises(CompilerError, match=r"^arm-none-eabi-gcc: not found on PATH \(.*Debian: gcc-arm-none-eabi\)$"):
        pil.find_tools()
    assert pil.missing_tools().startswith("arm-none-eabi-gcc: not found")


def test_missing_newlib_is_named(tmp_path, monkeypatch):
    if not shutil.which("make"):
        pytest.skip("make not available")
    # a cross compiler without newlib: -print-file-name finds nothing
    fake = {f"arm-none-eabi-{t}": "#!/bin/sh\nexit 1\n" for t in ("ar", "size", "objdump")}
    fake["arm-none-eabi-gcc"] = "#!/bin/sh\nfor a; do case $a in -print-file-name=*) echo ${a#*=};; esac; done\n"
    monkeypatch.setenv("PATH", _path_with(tmp_path, ["make"], fake))
    with pytest.raises(CompilerError, match=r"newlib's rdimon\.specs not found .*libnewlib-arm-none-eabi"):
        pil.find_tools()


@needs_pil
def test_missing_qemu_is_named(tmp_path, monkeypatch):
    cc = Path(pil.find_tools().host_cc).name
    tools = ["make", cc, *(f"arm-none-eabi-{t}" for t in ("gcc", "ar", "size", "objdump"))]
    monkeypatch.setenv("PATH", _path_with(tmp_path, tools))
    with pytest.raises(ExportError, match=r"^qemu-system-arm: not found on PATH \(install QEMU; Debian: qemu-system-arm\)$"):
        pil.find_tools()
    assert pil.find_tools(qemu=False).qemu is None


def test_bad_arguments_are_named(tmp_path):
    (tmp_path / "notes.txt").write_text("not an export")
    with pytest.raises(ExportError, match="export_dir: .* is not a flatdesign export"):
        pil.build(tmp_path)
    with pytest.raises(ParameterError, match="duration_s: expected an integer in"):
        pil.build(tmp_path, duration_s=0)
    with pytest.raises(ParameterTypeError, match="duration_s"):
        pil.build(tmp_path, duration_s=60.0)
    with pytest.raises(ParameterError, match="opt: expected one of"):
        pil.build(tmp_path, opt="-O2; rm -rf /")
    with pytest.raises(ParameterError, match="timeout_s"):
        pil.run_host(tmp_path, timeout_s=float("nan"))
    with pytest.raises(ParameterTypeError, match="text"):
        pil.parse_output(b"# fd-example 1")
