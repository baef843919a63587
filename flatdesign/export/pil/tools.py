"""The programs the processor in the loop needs, found on ``PATH`` or named in one line.

:func:`find_tools` returns the absolute paths of ``make``, the Arm cross tools
(``arm-none-eabi-gcc``, ``-ar``, ``-size``, ``-objdump``) with newlib's
semihosting libraries and headers for the Cortex-M4F multilib, the host C
compiler and, unless told otherwise, ``qemu-system-arm``. A missing one is
one error naming it and the Debian package that brings it;
:func:`missing_tools` gives that line instead of raising (the tests skip on it).
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from flatdesign.compile_cache import find_compiler
from flatdesign.errors import CompilerError, ExportError

__all__ = ["ARCH", "PilTools", "find_tools", "missing_tools"]

#: The target of every ARM build: a Cortex-M4 with its single-precision FPU, hard-float ABI, Thumb.
ARCH = ("-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb")
_NEWLIB_HINT = "install newlib for the cross compiler; Debian: libnewlib-arm-none-eabi"


@dataclass(frozen=True)
class PilTools:
    """Absolute paths of the programs the PIL needs."""

    make: str
    arm_cc: str
    arm_ar: str
    arm_size: str
    arm_objdump: str
    host_cc: str
    qemu: str | None


def _which(name: str, hint: str, error=CompilerError) -> str:
    path = shutil.which(name)
    if path is None:
        raise error(f"{name}: not found on PATH ({hint})")
    return path


def _check_newlib(arm_cc: str) -> None:
    """newlib's semihosting specs, libraries and headers for the Cortex-M4F multilib."""
    for name in ("rdimon.specs", "libc.a", "libm.a", "librdimon.a"):
        proc = subprocess.run([arm_cc, *ARCH, f"-print-file-name={name}"], capture_output=True,
                              text=True, timeout=30)
        if proc.returncode != 0 or not Path(proc.stdout.strip()).is_absolute():
            raise CompilerError(f"arm-none-eabi-gcc: newlib's {name} not found ({_NEWLIB_HINT})")
    proc = subprocess.run([arm_cc, *ARCH, "-E", "-x", "c", "-", "-o", "/dev/null"],
                          input="#include <math.h>\n#include <stdio.h>\n", capture_output=True,
                          text=True, timeout=30)
    if proc.returncode != 0:
        raise CompilerError(f"arm-none-eabi-gcc: newlib's headers not found ({_NEWLIB_HINT})")


def find_tools(qemu: bool = True, cc: str | None = None) -> PilTools:
    """Find make, the ARM cross tools with newlib, the host compiler and QEMU.

    Parameters
    ----------
    qemu : bool
        Also require ``qemu-system-arm`` (not needed to build or to measure sizes).
    cc : str, optional
        Host compiler (default ``$CC`` or ``cc``).

    Returns
    -------
    PilTools

    Raises
    ------
    CompilerError
        A missing cross tool or newlib, one line naming it and the Debian package.
    ExportError
        ``make`` or ``qemu-system-arm`` missing.

    Examples
    --------
    >>> tools = find_tools() if missing_tools() is None else None
    >>> tools is None or Path(tools.arm_cc).name == "arm-none-eabi-gcc"
    True
    """
    make = _which("make", "install make", ExportError)
    hint = "install the Arm cross compiler; Debian: gcc-arm-none-eabi"
    arm_cc = _which("arm-none-eabi-gcc", hint)
    arm_ar, arm_size, arm_objdump = (_which(f"arm-none-eabi-{t}", hint) for t in ("ar", "size", "objdump"))
    _check_newlib(arm_cc)
    host_cc = find_compiler(cc)
    qemu_path = _which("qemu-system-arm", "install QEMU; Debian: qemu-system-arm", ExportError) if qemu else None
    return PilTools(make, arm_cc, arm_ar, arm_size, arm_objdump, host_cc, qemu_path)


def missing_tools(qemu: bool = True) -> str | None:
    """One-line reason why the PIL cannot run here, or None (the tests skip on it).

    Examples
    --------
    >>> reason = missing_tools()
    >>> reason is None or isinstance(reason, str)
    True
    """
    try:
        find_tools(qemu=qemu)
    except (CompilerError, ExportError) as exc:
        return str(exc)
    return None
