"""Shared by the C export tests: the designs every test runs over, strict flags, small helpers."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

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
