"""Processor in the loop (PIL): the exported controller on an emulated Cortex-M4F.

``flatdesign export-c`` writes a ``pil/`` folder (start-up code, linker script,
Makefile) into every export. ``make -C OUT pil`` cross-compiles the controller
library and the closed-loop program ``example/main.c`` with ``arm-none-eabi-gcc``
(``-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard -mthumb``, newlib, semihosting
through librdimon) and runs it for 60 simulated seconds in ``qemu-system-arm -M
mps2-an386``. This module drives the same Makefile from Python: it finds the tools,
builds, runs QEMU and the host build of the same program, parses their output,
compares them, and reads the controller's code size and worst-case stack.

Output protocol ``fd-example 1`` (every example program follows it, see
``example/main.c``):

* comment lines start with ``#``; the first line is ``# fd-example 1`` and a line
  ``# columns: NAME[UNIT] ...`` names the data columns before the first data line;
* a data line holds one number per column: ``k`` (sample), ``t[s]``, the plant state,
  the actuator commands, the error norm; doubles are printed with ``%.17g`` and
  ``fd_real`` values with ``%.9g`` when it is ``float``, so every value round-trips;
* the last line of a complete run is ``summary NAME=VALUE ...`` (``samples``,
  ``final_error``, ``max_error``, ``saturated``, ``singular``).

Comparison bounds (QEMU against the host build of the same precision, on every
column whose unit is ``m``, at every printed sample):

* double: :data:`DOUBLE_POSITION_TOL_M` = 1e-9 m;
* float: what the float build itself deviates from the double build of the same design
  (the host runs of both, every printed sample), and at least half the float spacing at
  the run's largest coordinate (:func:`position_tolerance`). Both builds do the same IEEE
  single-precision operations in the same order (``-ffp-contract=off`` on both sides;
  x86-64 evaluates float in float); only libm differs: newlib's ``sinf``/``cosf`` differ
  from glibc's by one unit in the last place on about one argument in ten. Such a
  difference is a rounding of the float computation like any other, so the closed loop
  carries it no further than it carries the float build's own roundings away from the
  double build: the bound asks QEMU to stay as close to the host as float is to double.
  A loop that saturates or integrates amplifies roundings (the ``default`` design's PID
  loop saturates for its first 4.4 s): there the float-vs-double difference is about two
  float spacings, not half of one. Without the double run the bound is the half spacing
  alone (stricter). Measured per plant in ``benchmarks/README.md`` (bench_pil.py).

Examples
--------
>>> from flatdesign.export.pil import parse_output
>>> out = parse_output("# fd-example 1\\n# columns: k t[s] x[m]\\n0 0 1.5\\n"
...                    "summary samples=1 final_error=0.25\\n")
>>> out.columns, out.units, out.summary["samples"]
(('k', 't', 'x'), ('', 's', 'm'), 1.0)
"""

from __future__ import annotations

import json
import math
import re
import shlex
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flatdesign.compile_cache import find_compiler
from flatdesign.errors import CompilerError, ExportError, ParameterError, ParameterTypeError, describe
from flatdesign.export.c_export import MANIFEST
from flatdesign.validation import check_int, check_real

__all__ = ["PROTOCOL", "DOUBLE_POSITION_TOL_M", "FLOAT_POSITION_SPACINGS", "PIL_DURATION_S",
           "FLASH_BUDGET_FLOAT_B", "STACK_BUDGET_FLOAT_B", "LARGE_ARGUMENT_REDUCTION",
           "PilTools", "ExampleOutput", "Comparison", "CodeSize", "StackUsage", "PilResult",
           "find_tools", "missing_tools", "build", "run_qemu", "run_host", "parse_output",
           "position_tolerance", "compare", "code_size", "stack_usage", "callgraph_edges", "measured_stack",
           "analyse", "run_pil"]

PROTOCOL = "fd-example 1"
#: QEMU against host, double precision, every ``[m]`` column.
DOUBLE_POSITION_TOL_M = 1e-9
#: QEMU against host, float: this many float spacings at the run's largest coordinate.
FLOAT_POSITION_SPACINGS = 0.5
#: Simulated time of the PIL run (s), the pil/Makefile's PIL_DURATION.
PIL_DURATION_S = 60
PIL_TIMEOUT_S = 300.0
#: The float build's budget: flash the controller adds, and stack.
FLASH_BUDGET_FLOAT_B = 16 * 1024
STACK_BUDGET_FLOAT_B = 512
#: newlib's Payne-Hanek argument reduction, called by sinf/cosf only for
#: |x| > 2^7 pi/2 = 201 rad (sin/cos: |x| > 2^20 pi/2 = 1.6e6 rad): unreachable
#: when the heading is wrapped into (-pi, pi], as the float header asks.
LARGE_ARGUMENT_REDUCTION = ("__kernel_rem_pio2f", "__kernel_rem_pio2")

_ARCH = ("-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb")
_OPTIMIZATIONS = ("-O0", "-O1", "-O2", "-O3", "-Os")
_CONTROLLER_OBJECTS = ("flatdesign_controller.o", "fd_controller_gen.o")
_MAX_DURATION_S = 3600
_PROGRAMS = ("arm/fd_example.elf", "arm/stack_probe.elf")
_MAX_OUTPUT_CHARS = 64 * 1024 * 1024
_NEWLIB_HINT = "install newlib for the cross compiler; Debian: libnewlib-arm-none-eabi"


# --------------------------------------------------------------------------- tools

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
        proc = subprocess.run([arm_cc, *_ARCH, f"-print-file-name={name}"], capture_output=True,
                              text=True, timeout=30)
        if proc.returncode != 0 or not Path(proc.stdout.strip()).is_absolute():
            raise CompilerError(f"arm-none-eabi-gcc: newlib's {name} not found ({_NEWLIB_HINT})")
    proc = subprocess.run([arm_cc, *_ARCH, "-E", "-x", "c", "-", "-o", "/dev/null"],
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


# --------------------------------------------------------------------------- build and run

def _export_precision(export_dir: Path) -> bool:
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


def _make(tools: PilTools, pil_dir: Path, *args: str, timeout_s: float = 600.0) -> str:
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
        Default :func:`find_tools` (QEMU not required).
    duration_s : int
        Simulated seconds (``-DFD_EXAMPLE_DURATION``), 1 to 3600.
    print_every : int
        Samples between data lines (``-DFD_EXAMPLE_PRINT_EVERY``); 0: summary only.
    opt : str
        Optimization flag of both builds, one of ``-O0 -O1 -O2 -O3 -Os``.
    measure : bool
        Also build the size and stack probes (``make -C pil measure``), which
        :func:`code_size`, :func:`stack_usage` and :func:`measured_stack` read.

    Returns
    -------
    Path
        The ``pil`` directory (ARM objects in ``arm/``, host program in ``host/``).
    """
    duration_s = check_int("duration_s", duration_s, 1, _MAX_DURATION_S)
    print_every = check_int("print_every", print_every, 0, 10**6)
    if opt not in _OPTIMIZATIONS:
        raise ParameterError(f"opt: expected one of {' '.join(_OPTIMIZATIONS)}, got {describe(opt)}")
    export_dir = Path(export_dir)
    _export_precision(export_dir)
    tools = tools or find_tools(qemu=False)
    pil_dir = export_dir / "pil"
    _make(tools, pil_dir, "clean")
    if not isinstance(measure, bool):
        raise ParameterTypeError(f"measure: expected True or False, got {describe(measure)}")
    _make(tools, pil_dir, "all", *(("measure",) if measure else ()), f"ARM_CC={tools.arm_cc}", f"ARM_AR={tools.arm_ar}",
          f"HOST_CC={tools.host_cc}", f"OPT={opt}", f"PIL_DURATION={duration_s}",
          f"PIL_PRINT_EVERY={print_every}")
    return pil_dir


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
    if elf not in _PROGRAMS:
        raise ParameterError(f"elf: expected one of {', '.join(_PROGRAMS)}, got {describe(elf)}")
    tools = tools or find_tools()
    if tools.qemu is None:
        raise ExportError("qemu-system-arm: not found on PATH (install QEMU; Debian: qemu-system-arm)")
    pil_dir = export_dir / "pil"
    if not (pil_dir / elf).is_file():
        raise ExportError(f"export_dir: {pil_dir / elf} is missing; build it first (build())")
    command = shlex.split(_make(tools, pil_dir, "qemu-command"))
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


# --------------------------------------------------------------------------- protocol

_COLUMN = re.compile(r"^([A-Za-z_]\w*)(?:\[([^\]\s]*)\])?$")
_FIELD = re.compile(r"^([A-Za-z_]\w*)=(\S+)$")


@dataclass(frozen=True, eq=False)
class ExampleOutput:
    """A parsed ``fd-example 1`` run: ``data[i, j]`` is column ``j`` of the ``i``-th data line."""

    columns: tuple
    units: tuple
    data: np.ndarray
    summary: dict
    comments: tuple = ()

    def column(self, name: str) -> np.ndarray:
        """The values of column ``name``."""
        if name not in self.columns:
            raise ParameterError(f"name: expected one of {', '.join(self.columns)}, got {describe(name)}")
        return self.data[:, self.columns.index(name)]

    @property
    def length_columns(self) -> tuple:
        """Indices of the columns in metres (positions and the error norm)."""
        return tuple(j for j, unit in enumerate(self.units) if unit == "m")


def parse_output(text: str, source: str = "output") -> ExampleOutput:
    """Parse the output of an example program (protocol ``fd-example 1``).

    Raises
    ------
    ExportError
        Naming ``source`` and the line, if the text does not follow the protocol.
    """
    if not isinstance(text, str):
        raise ParameterTypeError(f"text: expected str, got {describe(text)}")
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines or lines[0].strip() != f"# {PROTOCOL}":
        raise ExportError(f"{source}: line 1: expected '# {PROTOCOL}', got {describe(lines[0] if lines else '')}")
    columns = units = None
    rows, comments, summary = [], [], None
    for number, line in enumerate(lines, start=1):
        if summary is not None:
            raise ExportError(f"{source}: line {number}: nothing may follow the summary line")
        if line.startswith("#"):
            comments.append(line[1:].strip())
            if line.startswith("# columns:"):
                names = line.split(":", 1)[1].split()
                parsed = [_COLUMN.match(name) for name in names]
                if not names or not all(parsed) or columns is not None:
                    raise ExportError(f"{source}: line {number}: bad or repeated columns line")
                columns = tuple(m.group(1) for m in parsed)
                units = tuple(m.group(2) or "" for m in parsed)
            continue
        if line.startswith("summary"):
            fields = [_FIELD.match(item) for item in line.split()[1:]]
            if not all(fields):
                raise ExportError(f"{source}: line {number}: expected 'summary NAME=VALUE ...'")
            try:
                summary = {m.group(1): float(m.group(2)) for m in fields}
            except ValueError as exc:
                raise ExportError(f"{source}: line {number}: a summary value is not a number") from exc
            continue
        if columns is None:
            raise ExportError(f"{source}: line {number}: data line before the '# columns:' line")
        values = line.split()
        if len(values) != len(columns):
            raise ExportError(f"{source}: line {number}: expected {len(columns)} values, got {len(values)}")
        try:
            rows.append([float(v) for v in values])
        except ValueError as exc:
            raise ExportError(f"{source}: line {number}: a value is not a number") from exc
    if summary is None:
        raise ExportError(f"{source}: no summary line (the run did not complete)")
    data = np.array(rows, dtype=float).reshape(len(rows), len(columns or ()))
    return ExampleOutput(columns or (), units or (), data, summary, tuple(comments))


# --------------------------------------------------------------------------- comparison

@dataclass(frozen=True)
class Comparison:
    """Differences between a PIL run and the host run of the same program."""

    samples: int
    max_abs_difference: dict     # column -> max |pil - host|
    max_length_difference_m: float
    tolerance_m: float

    @property
    def within_tolerance(self) -> bool:
        return self.max_length_difference_m <= self.tolerance_m


def position_tolerance(host: ExampleOutput, use_float: bool, double_host: ExampleOutput | None = None) -> float:
    """The bound on ``|pil - host|`` in the ``[m]`` columns (see the module docstring).

    ``double_host`` is the host run of the double-precision export of the same design
    (float only): the bound is then at least its largest difference from ``host``.

    Examples
    --------
    >>> out = parse_output("# fd-example 1\\n# columns: k x[m]\\n0 1.2\\nsummary samples=1\\n")
    >>> position_tolerance(out, use_float=False)
    1e-09
    >>> print(f"{position_tolerance(out, use_float=True):.3g}")
    5.96e-08
    >>> dbl = parse_output("# fd-example 1\\n# columns: k x[m]\\n0 1.2000002\\nsummary samples=1\\n")
    >>> print(f"{position_tolerance(out, use_float=True, double_host=dbl):.3g}")
    2e-07
    """
    if not use_float:
        return DOUBLE_POSITION_TOL_M
    cols = host.length_columns
    if not cols or host.data.shape[0] == 0:
        raise ExportError("host output: no data line with a column in metres to set the float bound")
    scale = float(np.max(np.abs(host.data[:, cols])))
    bound = FLOAT_POSITION_SPACINGS * float(np.spacing(np.float32(scale)))
    if double_host is not None:
        bound = max(bound, compare(host, double_host, math.inf).max_length_difference_m)
    return bound


def compare(pil: ExampleOutput, host: ExampleOutput, tolerance_m: float) -> Comparison:
    """Compare two runs sample by sample (same columns, same samples ``k``)."""
    if pil.columns != host.columns or pil.units != host.units:
        raise ExportError(f"pil and host outputs have different columns: {pil.columns} vs {host.columns}")
    if pil.data.shape != host.data.shape or not np.array_equal(pil.data[:, :1], host.data[:, :1]):
        raise ExportError(f"pil and host outputs have different samples: {pil.data.shape[0]} vs "
                          f"{host.data.shape[0]} data lines")
    if pil.summary.get("samples") != host.summary.get("samples"):
        raise ExportError("pil and host summaries report different sample counts")
    diff = np.abs(pil.data - host.data)
    diff[np.isnan(diff)] = np.inf
    per_column = {name: float(diff[:, j].max(initial=0.0)) for j, name in enumerate(pil.columns)}
    cols = pil.length_columns
    worst = float(diff[:, cols].max(initial=0.0)) if cols else math.inf
    return Comparison(int(pil.data.shape[0]), per_column, worst, float(tolerance_m))


# --------------------------------------------------------------------------- code size

@dataclass(frozen=True)
class CodeSize:
    """Flash of the controller on the Cortex-M4F, bytes.

    ``objects_*``: the controller objects as compiled (every function, before the
    linker drops the unused ones); ``linked_*``: what linking ``fd_init_state`` and
    ``fd_step_plant`` adds to a program (``pil/footprint.c`` with and without the call),
    libm and libgcc code included.
    """

    objects_text: int
    objects_rodata: int
    linked_text: int
    linked_rodata: int
    linked_data: int

    @property
    def linked_flash(self) -> int:
        return self.linked_text + self.linked_rodata + self.linked_data


def _sections(tools: PilTools, path: Path) -> dict:
    proc = subprocess.run([tools.arm_size, "-A", str(path)], capture_output=True, text=True, timeout=60)
    if proc.returncode != 0:
        raise ExportError(f"arm-none-eabi-size: cannot read {path}: {proc.stderr.strip()}")
    sizes = {}
    for line in proc.stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].startswith(".") and parts[1].isdigit():
            sizes[parts[0]] = sizes.get(parts[0], 0) + int(parts[1])
    return sizes


def _total(sizes: dict, prefix: str) -> int:
    return sum(n for name, n in sizes.items() if name == prefix or name.startswith(prefix + "."))


def code_size(export_dir, tools: PilTools | None = None) -> CodeSize:
    """Code size of the controller in a built ``pil/`` (see :class:`CodeSize`)."""
    tools = tools or find_tools(qemu=False)
    arm = Path(export_dir) / "pil" / "arm"
    objects = [_sections(tools, arm / name) for name in _CONTROLLER_OBJECTS]
    full, base = _sections(tools, arm / "footprint.elf"), _sections(tools, arm / "footprint_base.elf")
    delta = {s: _total(full, s) - _total(base, s) for s in (".text", ".rodata", ".data")}
    return CodeSize(sum(_total(o, ".text") for o in objects), sum(_total(o, ".rodata") for o in objects),
                    delta[".text"], delta[".rodata"], delta[".data"])


# --------------------------------------------------------------------------- stack

@dataclass(frozen=True)
class StackUsage:
    """Worst-case stack of a call from ``root``, bytes.

    ``chain``: the deepest call chain as ``(function, frame_bytes, source)``, where
    source is ``"gcc -fstack-usage"`` (the controller's own functions) or
    ``"disassembly"`` (library code: libm, libgcc); ``frames`` and ``calls`` hold every
    reachable function's frame and callees; ``excluded``: callees left out (see
    ``exclude``).
    """

    root: str
    bytes: int
    chain: tuple
    frames: dict = field(default_factory=dict)
    calls: dict = field(default_factory=dict)
    excluded: tuple = ()
    aliases: dict = field(default_factory=dict)   # symbol -> the name used above (same address)


_FUNC_HEAD = re.compile(r"^([0-9a-f]+) <([^>]+)>:$")
_SYMBOL = re.compile(r"^([0-9a-f]{8}) .{7} \.text\s+[0-9a-f]+\s+(?:\.hidden\s+)?(\S+)$")
_INSN = re.compile(r"^\s*[0-9a-f]+:\s+([a-z][\w.]*)\s*(.*)$")
_TARGET = re.compile(r"^[0-9a-f]+ <([^>+]+)>$")
_SUB_SP = re.compile(r"^sp, (?:sp, )?#(\d+)")
_PRE_DEC = re.compile(r"\[sp, #-(\d+)\]!")


def _disassemble(tools: PilTools, elf: Path) -> tuple[dict, dict]:
    """``{function: [(mnemonic, operands), ...]}`` of an ELF's code, and ``{symbol: function}``
    for the symbols that share a function's address (``__aeabi_dadd`` is ``__adddf3``)."""
    proc = subprocess.run([tools.arm_objdump, "-d", "-t", "--no-show-raw-insn", str(elf)],
                          capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        raise ExportError(f"arm-none-eabi-objdump: cannot read {elf}: {proc.stderr.strip()}")
    functions, current, heads, symbols = {}, None, {}, []
    for line in proc.stdout.splitlines():
        symbol = _SYMBOL.match(line)
        if symbol:
            symbols.append((int(symbol.group(1), 16) & ~1, symbol.group(2)))
            continue
        head = _FUNC_HEAD.match(line)
        if head:
            current = functions.setdefault(head.group(2), [])
            heads[int(head.group(1), 16)] = head.group(2)
            continue
        insn = _INSN.match(line)
        if insn and current is not None:
            current.append((insn.group(1), insn.group(2).split(";")[0].split("@")[0].strip()))
    aliases = {name: heads[addr] for addr, name in symbols if addr in heads and name != heads[addr]}
    return functions, aliases


def _register_bytes(operands: str) -> int:
    """Bytes of a register list such as ``{r4, r5, lr}`` or ``{d8-d15}``."""
    inside = operands[operands.index("{") + 1:operands.index("}")]
    total = 0
    for item in inside.split(","):
        item = item.strip()
        size = 8 if item.startswith("d") else 4
        if "-" in item:
            lo, hi = item.split("-")
            total += size * (int(hi.strip()[1:]) - int(lo.strip()[1:]) + 1)
        else:
            total += size
    return total


def _frame_and_calls(name: str, insns) -> tuple[int, set]:
    """Stack a function reserves (sum of every decrement: an upper bound) and its callees."""
    frame, calls = 0, set()
    for mnemonic, operands in insns:
        base = mnemonic.split(".")[0]
        if base in ("push", "vpush") or (base in ("stmdb", "stmfd", "vstmdb") and operands.startswith("sp!")):
            frame += _register_bytes(operands)
        elif base in ("sub", "subw", "subs") and operands.startswith("sp,"):
            match = _SUB_SP.match(operands)
            if not match:
                raise ExportError(f"stack analysis: {name} adjusts sp by a register ({mnemonic} {operands}): "
                                  "unbounded")
            frame += int(match.group(1))
        elif base.startswith("str") and _PRE_DEC.search(operands):
            frame += int(_PRE_DEC.search(operands).group(1))
        if base in ("blx",) and not _TARGET.match(operands):
            raise ExportError(f"stack analysis: {name} makes an indirect call ({mnemonic} {operands})")
        if base.startswith("b") and base not in ("bic", "bics", "bfc", "bfi", "bkpt"):
            target = _TARGET.match(operands)
            if target and target.group(1) != name:
                calls.add(target.group(1))
    return frame, calls


def _read_su(arm: Path) -> dict:
    """``{function: bytes}`` from gcc's ``-fstack-usage`` files of the controller objects."""
    frames = {}
    for obj in _CONTROLLER_OBJECTS:
        su = arm / (Path(obj).stem + ".su")
        try:
            text = su.read_text()
        except OSError as exc:
            raise ExportError(f"stack analysis: cannot read {su}: {exc.strerror}") from exc
        for line in text.splitlines():
            location, size, kind = line.rsplit("\t", 2)
            if kind not in ("static", "dynamic,bounded"):
                raise ExportError(f"stack analysis: {location} has {kind} stack usage: unbounded")
            frames[location.rsplit(":", 1)[-1]] = int(size)
    return frames


def callgraph_edges(export_dir) -> set:
    """``{(caller, callee)}`` from gcc's ``-fcallgraph-info=su`` files of the controller objects.

    gcc names a static function ``file:name``; the file is dropped, as in the disassembly.
    """
    arm = Path(export_dir) / "pil" / "arm"
    edges = set()
    for obj in _CONTROLLER_OBJECTS:
        text = (arm / (Path(obj).stem + ".ci")).read_text()
        for caller, callee in re.findall(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', text):
            edges.add((caller.rsplit(":", 1)[-1], callee.rsplit(":", 1)[-1]))
    return edges


def stack_usage(export_dir, tools: PilTools | None = None, root: str = "fd_step_plant",
                exclude=(), frames_from: str = "gcc") -> StackUsage:
    """Worst-case stack of ``root`` in the linked ``pil/arm/footprint.elf``.

    The call graph comes from the disassembly (every ``bl`` and tail-call branch,
    including libm and libgcc); each frame is gcc's ``-fstack-usage`` figure for the
    controller's own functions and the sum of every stack decrement of the
    disassembly for library functions (an upper bound). Recursion, indirect calls
    and stack adjustments by a register raise :class:`ExportError`.

    Parameters
    ----------
    root : str
        Entry point, ``fd_step_plant`` by default (a plant's own step function, where it has
        one, is the same call under its own name).
    exclude : sequence of str
        Callees not followed (e.g. :data:`LARGE_ARGUMENT_REDUCTION`, unreachable for a
        wrapped heading); they are listed in the result.
    frames_from : {"gcc", "disassembly"}
        Where the controller's frames come from (``"disassembly"`` for cross-checks).
    """
    if frames_from not in ("gcc", "disassembly"):
        raise ParameterError(f"frames_from: expected 'gcc' or 'disassembly', got {describe(frames_from)}")
    tools = tools or find_tools(qemu=False)
    arm = Path(export_dir) / "pil" / "arm"
    functions, aliases = _disassemble(tools, arm / "footprint.elf")
    su = _read_su(arm) if frames_from == "gcc" else {}
    if root not in functions:
        raise ParameterError(f"root: expected a function of footprint.elf, got {describe(root)}")
    exclude = tuple(exclude)
    memo, frames, graph = {}, {}, {}

    def worst(name: str, path: tuple) -> tuple[int, tuple]:
        if name in path:
            raise ExportError(f"stack analysis: recursion {' -> '.join(path + (name,))}: unbounded")
        if name in memo:
            return memo[name]
        if name not in functions:
            raise ExportError(f"stack analysis: {path[-1]} calls {name}, which is not in footprint.elf")
        frame, calls = _frame_and_calls(name, functions[name])
        source = "disassembly"
        if name in su:
            frame, source = su[name], "gcc -fstack-usage"
        frames[name], graph[name] = frame, tuple(sorted(calls))
        best = (0, ())
        for callee in sorted(calls - set(exclude)):
            candidate = worst(callee, path + (name,))
            if candidate[0] > best[0]:
                best = candidate
        memo[name] = (frame + best[0], ((name, frame, source),) + best[1])
        return memo[name]

    total, chain = worst(root, ())
    reachable = {a: f for a, f in aliases.items() if f in frames}
    return StackUsage(root, total, chain, frames, graph, exclude, reachable)


_PROBE_LINE = re.compile(r"^case=(\w+) bytes=(\d+)$")


def measured_stack(export_dir, tools: PilTools | None = None, timeout_s: float = 60.0) -> dict:
    """``{case: bytes}``: stack fd_init_state + fd_step_plant used in QEMU (``pil/stack_probe.c``).

    The stack is painted before each call and the deepest overwritten word is
    found after it, so each figure is the stack that case really used: at most the
    static worst case of :func:`stack_usage`.
    """
    text = run_qemu(export_dir, tools, timeout_s, elf="arm/stack_probe.elf")
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines or lines[0] != "# fd-stack-probe 1":
        raise ExportError("stack probe output: line 1: expected '# fd-stack-probe 1'")
    result = {}
    for number, line in enumerate(lines[1:], start=2):
        match = _PROBE_LINE.match(line)
        if not match:
            raise ExportError(f"stack probe output: line {number}: expected 'case=NAME bytes=N'")
        result[match.group(1)] = int(match.group(2))
    return result


# --------------------------------------------------------------------------- all together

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
    use_float = _export_precision(export_dir)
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
