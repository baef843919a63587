"""The whole processor-in-the-loop run of one export: build, run in QEMU and on the host, compare, measure.

:func:`run_pil` is :func:`~flatdesign.export.pil.firmware.build`, then
:func:`~flatdesign.export.pil.emulator.run_qemu` and
:func:`~flatdesign.export.pil.emulator.run_host`, then :func:`analyse`: the two
outputs parsed and compared (:mod:`~flatdesign.export.pil.protocol`), the code
size, the static stack bounds and the measured stack
(:mod:`~flatdesign.export.pil.footprint`), in one :class:`PilResult`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flatdesign.export.pil.emulator import PIL_TIMEOUT_S, run_host, run_qemu
from flatdesign.export.pil.firmware import PIL_DURATION_S, build, export_precision
from flatdesign.export.pil.footprint import (
    LARGE_ARGUMENT_REDUCTION,
    CodeSize,
    StackUsage,
    code_size,
    measured_stack,
    stack_usage,
)
from flatdesign.export.pil.protocol import Comparison, ExampleOutput, compare, parse_output, position_tolerance
from flatdesign.export.pil.tools import PilTools, find_tools

__all__ = ["PilResult", "analyse", "run_pil"]


@dataclass(frozen=True, eq=False)
class PilResult:
    """Everything :func:`run_pil` measured for one export."""

    use_float: bool
    pil: ExampleOutput
    host: ExampleOutput
    comparison: Comparison
    size: CodeSize
    stack: StackUsage
    stack_wrapped_heading: StackUsage
    stack_measured: dict


def analyse(export_dir, pil_output: str, host_output: str, tools: PilTools | None = None,
            timeout_s: float = PIL_TIMEOUT_S, double_host_output: str | None = None) -> PilResult:
    """Compare the outputs of a built ``pil/`` and measure its size and stack.

    ``pil_output`` and ``host_output`` are what ``make pil`` and ``make pil-host``
    (or :func:`run_qemu` and :func:`run_host`) printed; the stack probe runs here.
    ``double_host_output``: for a float export, the host output of the double export
    of the same design (sets the float bound, :func:`position_tolerance`).
    """
    export_dir = Path(export_dir)
    use_float = export_precision(export_dir)
    tools = tools or find_tools()
    pil = parse_output(pil_output, "qemu-system-arm output")
    host = parse_output(host_output, "host output")
    double_host = None if double_host_output is None else parse_output(double_host_output, "double host output")
    comparison = compare(pil, host, position_tolerance(host, use_float, double_host if use_float else None))
    return PilResult(use_float, pil, host, comparison, code_size(export_dir, tools),
                     stack_usage(export_dir, tools),
                     stack_usage(export_dir, tools, exclude=LARGE_ARGUMENT_REDUCTION),
                     measured_stack(export_dir, tools, timeout_s))


def run_pil(export_dir, tools: PilTools | None = None, *, duration_s: int = PIL_DURATION_S,
            print_every: int = 1, opt: str = "-O2", timeout_s: float = PIL_TIMEOUT_S,
            double_host_output: str | None = None) -> PilResult:
    """Build, run in QEMU and on the host, compare, and measure size and stack.

    The steps are :func:`build`, :func:`run_qemu`, :func:`run_host` and
    :func:`analyse`; needs ``arm-none-eabi-gcc``, ``qemu-system-arm`` and a host compiler.

    Parameters
    ----------
    export_dir : path-like
        A flatdesign export (``flatdesign_export.json`` and ``pil/Makefile``).
    tools : PilTools, optional
        Default :func:`find_tools`.
    duration_s : int
        Simulated seconds of the closed loop, 1 to 3600.
    print_every : int
        Samples between data lines; 0: summary only.
    opt : str
        Optimization flag of both builds, one of ``-O0 -O1 -O2 -O3 -Os``.
    timeout_s : float
        Wall-clock seconds each program may run.
    double_host_output : str, optional
        For a float export, the host output of the double export of the same
        design: it sets the float bound (:func:`position_tolerance`).

    Returns
    -------
    PilResult
        Both outputs, their comparison (``comparison.within_tolerance``),
        the code size, the static stack bounds and the measured stack.

    Raises
    ------
    flatdesign.errors.ExportError
        A tool missing, a build that fails, a program that fails or times out.
    flatdesign.errors.ParameterError
        An argument out of range.

    Examples
    --------
    >>> from flatdesign.export.c_export import export_c
    >>> import tempfile
    >>> out = Path(tempfile.mkdtemp()) / "ctrl"
    >>> _ = export_c("default", out, use_float=True)        # doctest: +SKIP
    >>> result = run_pil(out)                                # doctest: +SKIP
    >>> result.comparison.within_tolerance                   # doctest: +SKIP
    True
    """
    tools = tools or find_tools()
    build(export_dir, tools, duration_s=duration_s, print_every=print_every, opt=opt)
    return analyse(export_dir, run_qemu(export_dir, tools, timeout_s), run_host(export_dir, timeout_s),
                   tools, timeout_s, double_host_output)
