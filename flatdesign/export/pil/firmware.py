"""The firmware build: an export's ``pil/Makefile`` driven from Python, always from clean.

:func:`build` cross-compiles the controller library and the closed-loop program
``example/main.c`` for the Cortex-M4F (newlib, semihosting through librdimon),
the host build of the same program, and optionally the size and stack probes,
with the same Makefile ``make -C OUT pil`` uses. :func:`run_make` is the one
way this package calls ``make``; :func:`export_precision` checks that a
directory is an export with a ``pil/`` and says whether it is a float one.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from flatdesign.errors import CompilerError, ExportError, ParameterError, ParameterTypeError, describe
from flatdesign.export.c_export import MANIFEST
from flatdesign.export.pil.tools import PilTools, find_tools
from flatdesign.validation import check_int

__all__ = ["PIL_DURATION_S", "OPTIMIZATIONS", "build", "export_precision", "run_make"]

#: Simulated time of the PIL run (s), the pil/Makefile's PIL_DURATION.
PIL_DURATION_S = 60
#: The optimization flags a build accepts.
OPTIMIZATIONS = ("-O0", "-O1", "-O2", "-O3", "-Os")
_MAX_DURATION_S = 3600


def export_precision(export_dir: Path) -> bool:
    """``True`` for a float export (the manifest says), checking that ``export_dir`` is one."""
    try:
        manifest = json.loads((export_dir / MANIFEST).read_text())
        is_float = manifest["float"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ExportError(f"export_dir: {export_dir} is not a flatdesign export "
                          f"(no readable {MANIFEST})") from exc
    if not isinstance(is_float, bool) or not (export_dir / "pil" / "Makefile").is_file():
        raise ExportError(f"export_dir: {export_dir} has no pil/Makefile (re-export it with this "
                          "flatdesign version)")
    return is_float


def run_make(tools: PilTools, pil_dir: Path, *args: str, timeout_s: float = 600.0) -> str:
    """``make -s -C pil_dir ARGS``'s standard output; a failure or a timeout is one error."""
    cmd = [tools.make, "-s", "-C", str(pil_dir), *args]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        raise ExportError(f"make: {' '.join(args)} did not finish in {timeout_s:g} s") from exc
    if proc.returncode != 0:
        raise CompilerError(f"make {' '.join(args)} failed (exit {proc.returncode}) in {pil_dir}:\n"
                            f"{(proc.stdout + proc.stderr).strip()[-4000:]}")
    return proc.stdout


def build(export_dir, tools: PilTools | None = None, *, duration_s: int = PIL_DURATION_S,
          print_every: int = 1, opt: str = "-O2", measure: bool = True) -> Path:
    """Build the ARM and host programs and the size probes of an export's ``pil/``.

    Always a clean build: make does not track its variables, so an object built
    with other ``FD_EXAMPLE_*`` settings is never reused.

    Parameters
    ----------
    export_dir : path-like
        A flatdesign export (``flatdesign_export.json`` and ``pil/Makefile``).
    tools : PilTools, optional
        Default :func:`~flatdesign.export.pil.tools.find_tools` (QEMU not required).
    duration_s : int
        Simulated seconds (``-DFD_EXAMPLE_DURATION``), 1 to 3600.
    print_every : int
        Samples between data lines (``-DFD_EXAMPLE_PRINT_EVERY``); 0: summary only.
    opt : str
        Optimization flag of both builds, one of ``-O0 -O1 -O2 -O3 -Os``.
    measure : bool
        Also build the size and stack probes (``make -C pil measure``), which
        :func:`~flatdesign.export.pil.footprint.code_size`,
        :func:`~flatdesign.export.pil.footprint.stack_usage` and
        :func:`~flatdesign.export.pil.footprint.measured_stack` read.

    Returns
    -------
    Path
        The ``pil`` directory (ARM objects in ``arm/``, host program in ``host/``).
    """
    duration_s = check_int("duration_s", duration_s, 1, _MAX_DURATION_S)
    print_every = check_int("print_every", print_every, 0, 10**6)
    if opt not in OPTIMIZATIONS:
        raise ParameterError(f"opt: expected one of {' '.join(OPTIMIZATIONS)}, got {describe(opt)}")
    export_dir = Path(export_dir)
    export_precision(export_dir)
    tools = tools or find_tools(qemu=False)
    pil_dir = export_dir / "pil"
    run_make(tools, pil_dir, "clean")
    if not isinstance(measure, bool):
        raise ParameterTypeError(f"measure: expected True or False, got {describe(measure)}")
    run_make(tools, pil_dir, "all", *(("measure",) if measure else ()), f"ARM_CC={tools.arm_cc}",
             f"ARM_AR={tools.arm_ar}", f"HOST_CC={tools.host_cc}", f"OPT={opt}", f"PIL_DURATION={duration_s}",
             f"PIL_PRINT_EVERY={print_every}")
    return pil_dir
