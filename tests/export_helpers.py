"""Shared by the C export tests: the designs every test runs over, strict flags, small helpers."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np

from flatdesign.control.controller import AGE_NEVER
from flatdesign.simulation.design import BUILTIN_DESIGNS, load_design

HERE = Path(__file__).resolve().parent
#: What every exported C file must compile with, warning-free (issue 12, "Done when").
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wdouble-promotion", "-Wfloat-conversion"]
COMPILERS = [c for c in ("gcc", "clang") if shutil.which(c)]
PRECISIONS = ("double", "float")
#: Every built-in design of every plant (a design the lead adds is covered at once).
BUILTIN = tuple(BUILTIN_DESIGNS)
#: The exported C files compiled for the host (pil/stack_probe.c holds ARM assembly).
HOST_SOURCES = ("flatdesign_controller.c", "fd_controller_gen.c", "example/main.c", "example/fd_example_plant.c",
                "pil/footprint.c")


def pd_design():
    """The default design with an explicit PD outer loop (FD_OUTER_ORDER 0; the built-in one is a PID)."""
    base = load_design("default")
    ctl = dataclasses.replace(base.controller, type="pd", kp=9.0, kd=6.0, ki=0.0)
    return dataclasses.replace(base, controller=ctl, name="pd")


def strip_comments(text: str) -> str:
    """C text without its comments (block and line), string literals kept."""
    out, i, n = [], 0, len(text)
    while i < n:
        if text.startswith("/*", i):
            j = text.find("*/", i + 2)
            i = n if j < 0 else j + 2
            out.append(" ")
        elif text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text[i] == '"':
            m = re.match(r'"(?:\\.|[^"\\\n])*"', text[i:])
            out.append(m.group(0))
            i += len(m.group(0))
        else:
            out.append(text[i])
            i += 1
    return "".join(out)


def compile_strict(compiler: str, export_dir: Path, out_dir: Path, sources=HOST_SOURCES) -> None:
    """Compile the export's host sources with :data:`STRICT` -O2; raise with the diagnostics on any output."""
    for rel in sources:
        src = export_dir / rel
        cmd = [compiler, *STRICT, "-O2", f"-I{export_dir}", f"-I{src.parent}", "-c", str(src), "-o",
               str(out_dir / (src.stem + ".o"))]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0 or proc.stderr:
            raise AssertionError(f"{' '.join(cmd)}\n{proc.stderr}")


def summary_of(text: str) -> dict:
    """The ``summary NAME=VALUE ...`` line of an example's output."""
    line = next(line for line in text.splitlines() if line.startswith("summary "))
    return {k: float(v) for k, v in (item.split("=") for item in line.split()[1:])}


def build_example(export_dir: Path, tmp_path: Path) -> Path:
    """Copy an export and build its example/ with :data:`STRICT` -O2 (no warning); the executable."""
    d = tmp_path / "copy"
    shutil.copytree(export_dir, d)
    proc = subprocess.run(["make", "-s", "-C", str(d), "example", "CFLAGS=" + " ".join(STRICT + ["-O2"])],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "warning" not in proc.stderr, proc.stderr
    return d / "example" / "fd_example"


def relative_agreement(c_values, py_values) -> float:
    """The largest relative difference of two arrays (relative to the second)."""
    c_values, py_values = np.asarray(c_values), np.asarray(py_values)
    scale = np.maximum(np.abs(py_values), 1e-300)
    return np.max(np.abs(c_values - py_values) / scale)


def step_points(design, run, rng, n):
    """Inputs around the design's own closed loop: its states, measurements and references,
    perturbed (far off the path too), the prolongation states across their whole range and
    around the singularity guard, outer-loop states, recent and old measurements (outliers)."""
    cfg = design.controller_config()
    loop = cfg.inner
    layout = cfg.state_layout
    k = rng.integers(0, run.t.size, n)
    x = run.state[k] + rng.normal(0, 1, (n, run.state.shape[1])) * 10.0 ** rng.uniform(-3, 0.5, (n, 1))
    ref = run.ref[k] * (1 + rng.normal(0, 0.2, (n, run.ref.shape[1])))
    ref[: n // 10] *= 10.0 ** rng.uniform(0, 2, (n // 10, 1))  # large references and derivatives
    v = np.zeros((n, cfg.state_size))
    # a carried state within its range (a push-only thrust's [0, T_max]): fd_state_set clamps it there
    low, high = (np.array([cfg.carried_ranges.get(s, (-10.0, 10.0))[j] for s in loop.prolongation_states])
                 for j in (0, 1))
    v[:, layout["zeta"]] = rng.uniform(low, high, (n, low.size))
    guard = loop.plant.guard
    if guard is not None and guard.quantity in loop.prolongation_states:
        i = loop.prolongation_states.index(guard.quantity)
        v[: n // 10, i] = rng.uniform(-1.5, 1.5, n // 10) * cfg.guard_floor
        v[n // 10: n // 10 + 3, i] = [0.0, cfg.guard_floor, -cfg.guard_floor]
        v[:, i] = np.clip(v[:, i], low[i], high[i])
    width = layout["xi"].stop - layout["xi"].start
    v[:, layout["xi"]] = rng.normal(0, 0.5, (n, width))
    v[:, layout["age"]] = AGE_NEVER
    recent = slice(n // 5, 2 * n // 5)
    y = x[:, [loop.plant_states.index(c) for c in loop.flat_output]]
    v[recent, layout["age"]] = rng.integers(0, 3, n // 5)[:, None]
    v[recent, layout["y_last"]] = y[recent] + rng.normal(0, 0.03, (n // 5, y.shape[1])) * 10.0 ** rng.uniform(
        -1, 1.5, (n // 5, 1))
    dist = rng.normal(0, 0.1, (n, loop.flat_dimension))
    return v, x, ref, dist


def pil_against_host(design, out_dir: Path, duration_s: float):
    """Export ``design`` to ``out_dir``, run it ``duration_s`` on the emulated Cortex-M4F and on this host,
    and return :func:`flatdesign.export.pil.analyse`'s comparison of the two."""
    from flatdesign.export import pil
    from flatdesign.export.c_export import export_c
    export_c(design, out_dir)
    tools = pil.find_tools()
    pil.build(out_dir, tools, duration_s=duration_s, print_every=10)
    return pil.analyse(out_dir, pil.run_qemu(out_dir, tools), pil.run_host(out_dir), tools)
