"""Processor in the loop (PIL): the exported controller on an emulated Cortex-M4F.

``flatdesign export-c`` writes a ``pil/`` folder (start-up code, linker script,
Makefile) into every export. ``make -C OUT pil`` cross-compiles the controller
library and the closed-loop program ``example/main.c`` with ``arm-none-eabi-gcc``
(``-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard -mthumb``, newlib, semihosting
through librdimon) and runs it for 60 simulated seconds in ``qemu-system-arm -M
mps2-an386``. This package drives the same Makefile from Python, one module per step:

========================================== =====================================================
:mod:`~flatdesign.export.pil.tools`        finding make, the cross tools with newlib, QEMU
:mod:`~flatdesign.export.pil.firmware`     the clean build of the ARM and host programs
:mod:`~flatdesign.export.pil.emulator`     running them: QEMU with semihosting, and the host
:mod:`~flatdesign.export.pil.protocol`     the ``fd-example 1`` output, parsed; two runs compared
:mod:`~flatdesign.export.pil.footprint`    code size, worst-case stack, measured stack
:mod:`~flatdesign.export.pil.analysis`     all together: :func:`run_pil` and :class:`PilResult`
========================================== =====================================================

The names below are the package's face: ``from flatdesign.export import pil``
then ``pil.run_pil(out)``, ``pil.parse_output(text)``.

Examples
--------
>>> from flatdesign.export.pil import parse_output
>>> out = parse_output("# fd-example 1\\n# columns: k t[s] x[m]\\n0 0 1.5\\n"
...                    "summary samples=1 final_error=0.25\\n")
>>> out.columns, out.units, out.summary["samples"]
(('k', 't', 'x'), ('', 's', 'm'), 1.0)
"""

from flatdesign.export.pil.analysis import PilResult, analyse, run_pil
from flatdesign.export.pil.emulator import PIL_TIMEOUT_S, run_host, run_qemu
from flatdesign.export.pil.firmware import PIL_DURATION_S, build
from flatdesign.export.pil.footprint import (
    FLASH_BUDGET_FLOAT_B,
    LARGE_ARGUMENT_REDUCTION,
    STACK_BUDGET_FLOAT_B,
    CodeSize,
    StackUsage,
    callgraph_edges,
    code_size,
    measured_stack,
    stack_usage,
)
from flatdesign.export.pil.protocol import (
    DOUBLE_POSITION_TOL_M,
    FLOAT_POSITION_SPACINGS,
    PROTOCOL,
    Comparison,
    ExampleOutput,
    compare,
    parse_output,
    position_tolerance,
)
from flatdesign.export.pil.tools import PilTools, find_tools, missing_tools

__all__ = ["PROTOCOL", "DOUBLE_POSITION_TOL_M", "FLOAT_POSITION_SPACINGS", "PIL_DURATION_S", "PIL_TIMEOUT_S",
           "FLASH_BUDGET_FLOAT_B", "STACK_BUDGET_FLOAT_B", "LARGE_ARGUMENT_REDUCTION",
           "PilTools", "ExampleOutput", "Comparison", "CodeSize", "StackUsage", "PilResult",
           "find_tools", "missing_tools", "build", "run_qemu", "run_host", "parse_output",
           "position_tolerance", "compare", "code_size", "stack_usage", "callgraph_edges", "measured_stack",
           "analyse", "run_pil"]
