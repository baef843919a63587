"""What the controller costs on the Cortex-M4F: its flash, its worst-case stack, and the stack it used.

* :func:`code_size`: the controller objects as compiled, and what linking
  ``fd_init_state`` and ``fd_step_plant`` adds to a program (``arm-none-eabi-size``
  of ``pil/footprint.elf`` against ``pil/footprint_base.elf``).
* :func:`stack_usage`: a static upper bound on the stack of one call from a
  root, over the call graph of the linked program's disassembly (libm and libgcc
  included), with gcc's ``-fstack-usage`` frames for the controller's own code.
  Recursion, indirect calls and a stack adjusted by a register are refused as
  unbounded.
* :func:`measured_stack`: what each case of ``pil/stack_probe.c`` really used in
  QEMU (painted stack), at most the static bound.

The budgets of a float build are :data:`FLASH_BUDGET_FLOAT_B` and
:data:`STACK_BUDGET_FLOAT_B`. Every figure needs a build with the probes
(:func:`~flatdesign.export.pil.firmware.build` with ``measure=True``).
"""

from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from flatdesign.errors import ExportError, ParameterError, describe
from flatdesign.export.pil.emulator import run_qemu
from flatdesign.export.pil.tools import PilTools, find_tools

__all__ = ["FLASH_BUDGET_FLOAT_B", "STACK_BUDGET_FLOAT_B", "LARGE_ARGUMENT_REDUCTION", "CodeSize", "StackUsage",
           "code_size", "stack_usage", "callgraph_edges", "measured_stack"]

#: The float build's budget: flash the controller adds, and stack.
FLASH_BUDGET_FLOAT_B = 16 * 1024
STACK_BUDGET_FLOAT_B = 512
#: newlib's Payne-Hanek argument reduction, called by sinf/cosf only for
#: |x| > 2^7 pi/2 = 201 rad (sin/cos: |x| > 2^20 pi/2 = 1.6e6 rad): unreachable
#: when the heading is wrapped into (-pi, pi], as the float header asks.
LARGE_ARGUMENT_REDUCTION = ("__kernel_rem_pio2f", "__kernel_rem_pio2")
_CONTROLLER_OBJECTS = ("flatdesign_controller.o", "fd_controller_gen.o")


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
