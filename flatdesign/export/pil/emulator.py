"""Running a built program: the ARM one in QEMU with semihosting, and the host build of the same program.

:func:`run_qemu` runs ``qemu-system-arm -M mps2-an386`` with the command line
the export's ``pil/Makefile`` prints (``make -C pil qemu-command``), so
``make pil`` and Python run the same machine; the program writes through
semihosting and its exit status is QEMU's (a processor fault gives 1).
:func:`run_host` runs ``pil/host/fd_example``. Each returns the program's
standard output (at most 64 MiB of it); a non-zero exit, or no exit within the
wall-clock ``timeout_s``, is one :class:`~flatdesign.errors.ExportError`.
"""

from __future__ import annotations

import shlex
import subprocess
from pathlib import Path

from flatdesign.errors import ExportError, ParameterError, describe
from flatdesign.export.pil.firmware import run_make
from flatdesign.export.pil.tools import PilTools, find_tools
from flatdesign.validation import check_real

__all__ = ["PIL_TIMEOUT_S", "PROGRAMS", "run_host", "run_qemu"]

#: Wall-clock seconds a program may run by default.
PIL_TIMEOUT_S = 300.0
#: The ARM programs a build makes: the closed loop and the stack probe.
PROGRAMS = ("arm/fd_example.elf", "arm/stack_probe.elf")
_MAX_OUTPUT_CHARS = 64 * 1024 * 1024


def _check_timeout(timeout_s) -> float:
    return check_real("timeout_s", timeout_s, "s", positive=True)


def _run_program(cmd, cwd: Path, timeout_s: float, what: str) -> str:
    try:
        proc = subprocess.run(cmd, cwd=cwd, capture_output=True, timeout=timeout_s,
                              stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:
        raise ExportError(f"{what}: no exit after {timeout_s:g} s wall clock (timeout_s)") from exc
    stdout = proc.stdout[:_MAX_OUTPUT_CHARS].decode("utf-8", "replace")
    if proc.returncode != 0:
        stderr = proc.stderr.decode("utf-8", "replace").strip().splitlines()
        tail = "; ".join(line for line in stderr[-3:] if "has no peer" not in line)
        raise ExportError(f"{what}: exit status {proc.returncode}" + (f" ({tail})" if tail else ""))
    return stdout


def run_qemu(export_dir, tools: PilTools | None = None, timeout_s: float = PIL_TIMEOUT_S,
             elf: str = "arm/fd_example.elf") -> str:
    """Run a built ARM program of ``export_dir/pil`` in QEMU; return its standard output.

    The command line is the pil/Makefile's (``make -C pil qemu-command``), so
    ``make pil`` and this function run the same machine. The board's Ethernet
    controller has no network attached (``-nic none``; QEMU warns "has no peer").

    Raises
    ------
    ExportError
        No exit within ``timeout_s`` wall-clock seconds, or a non-zero exit status
        (the program's, through semihosting; a processor fault gives 1).
    """
    export_dir = Path(export_dir)
    timeout_s = _check_timeout(timeout_s)
    if elf not in PROGRAMS:
        raise ParameterError(f"elf: expected one of {', '.join(PROGRAMS)}, got {describe(elf)}")
    tools = tools or find_tools()
    if tools.qemu is None:
        raise ExportError("qemu-system-arm: not found on PATH (install QEMU; Debian: qemu-system-arm)")
    pil_dir = export_dir / "pil"
    if not (pil_dir / elf).is_file():
        raise ExportError(f"export_dir: {pil_dir / elf} is missing; build it first (build())")
    command = shlex.split(run_make(tools, pil_dir, "qemu-command"))
    if not command or Path(command[0]).name != "qemu-system-arm":
        raise ExportError(f"pil/Makefile: qemu-command printed {describe(' '.join(command))}")
    command[0] = tools.qemu
    return _run_program([*command, "-kernel", elf], pil_dir, timeout_s, "qemu-system-arm")


def run_host(export_dir, timeout_s: float = PIL_TIMEOUT_S) -> str:
    """Run the host build of the PIL program (``pil/host/fd_example``); return its output."""
    pil_dir = Path(export_dir) / "pil"
    timeout_s = _check_timeout(timeout_s)
    exe = pil_dir / "host" / "fd_example"
    if not exe.is_file():
        raise ExportError(f"export_dir: {exe} is missing; build it first (build())")
    return _run_program([str(exe)], pil_dir, timeout_s, "host fd_example")
