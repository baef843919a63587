"""C that evaluates one CasADi SX function for several runs at once, bit for bit as CasADi's own C.

A Monte Carlo sweep runs the same closed-loop step for many runs. CasADi's
code generator writes it for one run (scalar C); :func:`lane_step_source`
writes it for :data:`LANES` runs side by side, one run per lane of a GCC/Clang
vector type, from the function's own instruction list (no formula is written
here). Every lane does exactly the operation CasADi's C does, with the same
rounding:

* ``+ - * /``, negation, squares: the vector instructions are IEEE operations
  like the scalar ones (and ``-ffp-contract=off`` forbids fused multiply-adds);
* comparisons, ``!``, ``&&``, ``||`` and ``c ? y : 0`` as masks giving exactly
  ``1.0`` / ``+0.0`` (a NaN compares as in C);
* ``fabs`` clears the sign bit; ``fmin``/``fmax`` pick the lesser/greater value,
  ignore a NaN operand (C99) and, for two zeros of either sign, where C leaves
  the choice open, choose as CasADi does on this machine (asked once);
* every other function (``sin``, ``cos``, ``sqrt``, ``floor``, ``atan2``,
  ...) is the C library's scalar function called lane by lane; a ``sin`` and a
  ``cos`` of one value sit in one lane loop, where the compiler fuses them into
  one ``sincos`` (glibc's returns exactly ``sin`` and ``cos``).

A function with an operation outside :data:`LANE_OPS` has no lane form
(:func:`lane_step_source` returns ``None``); the kernel then runs CasADi's
scalar C once per lane instead.

Examples
--------
>>> import casadi as ca
>>> x = ca.SX.sym("x", 2)
>>> f = ca.Function("f", [x], [ca.fmin(x[0], ca.sin(x[1]))], ["x"], ["y"])
>>> src = lane_step_source(f, "fd_lane_f")
>>> "fd_lane_f" in src and "sin(" in src
True
"""

from __future__ import annotations

import ctypes
import functools
import math
import os
from typing import TYPE_CHECKING

from flatdesign.compile_cache import build_shared_from_source
from flatdesign.errors import ParameterError
from flatdesign.validation import check_choice

if TYPE_CHECKING:  # CasADi loads lazily
    import casadi as ca

__all__ = ["LANES", "LANES_ENV", "LANE_OPS", "operations", "lane_prelude", "lane_step_source", "lane_cflags", "host_lanes",
           "scalar_fmin_fmax"]

#: Lane counts a kernel can be built with, and the extra compiler flags of each: the widest vector
#: registers that hold that many doubles. Flags change no result (every lane is IEEE arithmetic or a libm
#: call, and the kernel's ``-ffp-contract=off`` forbids fused multiply-adds), only speed.
LANE_FLAGS = {1: (), 2: (), 4: ("-march=x86-64-v3",), 8: ("-march=x86-64-v4",)}
LANES = tuple(LANE_FLAGS)

_PROBE_C = r"""
/* The lanes of the widest vector registers this machine and its OS support (8 AVX-512, 4 AVX2, else 2). */
int fd_host_lanes(void) {
#if defined(__x86_64__) && defined(__GNUC__)
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
      __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw")) return 8;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return 4;
#endif
  return 2;
}
"""
_HOST: list = []
#: The environment variable that lowers the lane count (:func:`host_lanes`).
LANES_ENV = "FLATDESIGN_LANES"

# CasADi operation name -> C library function called lane by lane (the same function CasADi's C and its
# virtual machine call; both use the C library's <math.h>).
_LIBM_UNARY = {"OP_SIN": "sin", "OP_COS": "cos", "OP_TAN": "tan", "OP_ASIN": "asin", "OP_ACOS": "acos",
               "OP_ATAN": "atan", "OP_EXP": "exp", "OP_LOG": "log", "OP_SQRT": "sqrt", "OP_FLOOR": "floor",
               "OP_CEIL": "ceil", "OP_SINH": "sinh", "OP_COSH": "cosh", "OP_TANH": "tanh",
               "OP_ASINH": "asinh", "OP_ACOSH": "acosh", "OP_ATANH": "atanh", "OP_ERF": "erf",
               "OP_LOG1P": "log1p", "OP_EXPM1": "expm1"}
_LIBM_BINARY = {"OP_ATAN2": "atan2", "OP_POW": "pow", "OP_CONSTPOW": "pow", "OP_FMOD": "fmod",
                "OP_HYPOT": "hypot", "OP_COPYSIGN": "copysign"}
# CasADi operation name -> vector expression of the operands a, b (CasADi's printed C, lane by lane).
_VECTOR = {"OP_ADD": "{a} + {b}", "OP_SUB": "{a} - {b}", "OP_MUL": "{a} * {b}", "OP_DIV": "{a} / {b}",
           "OP_NEG": "-{a}", "OP_TWICE": "FD_TWO * {a}", "OP_SQ": "{a} * {a}", "OP_INV": "FD_ONE / {a}",
           "OP_LT": "fd_true({a} < {b})", "OP_LE": "fd_true({a} <= {b})", "OP_EQ": "fd_true({a} == {b})",
           "OP_NE": "fd_true({a} != {b})", "OP_NOT": "fd_true({a} == FD_ZERO)",
           "OP_AND": "fd_true(({a} != FD_ZERO) & ({b} != FD_ZERO))",
           "OP_OR": "fd_true(({a} != FD_ZERO) | ({b} != FD_ZERO))",
           "OP_IF_ELSE_ZERO": "fd_where({a} != FD_ZERO, {b})", "OP_FABS": "fd_fabs({a})",
           "OP_FMIN": "fd_fmin({a}, {b})", "OP_FMAX": "fd_fmax({a}, {b})"}
#: Operations with a lane form (the others make :func:`lane_step_source` return ``None``).
LANE_OPS = frozenset(_VECTOR) | frozenset(_LIBM_UNARY) | frozenset(_LIBM_BINARY) | {
    "OP_INPUT", "OP_OUTPUT", "OP_CONST"}


def host_lanes() -> int:
    """The lane count for this machine (its widest vector registers; probed once per process).

    ``$FLATDESIGN_LANES`` (1, 2, 4 or 8, at most the machine's) overrides it; results do not depend on it.
    More lanes than the machine has are refused: their instructions (AVX2, AVX-512) would kill the
    process with an illegal instruction.

    Raises
    ------
    flatdesign.errors.ParameterError
        ``$FLATDESIGN_LANES`` is not 1, 2, 4 or 8, or more than this machine runs.

    Examples
    --------
    >>> host_lanes() in LANES
    True
    """

    forced = os.environ.get(LANES_ENV)
    if forced:
        forced = int(check_choice(LANES_ENV, forced, [str(n) for n in LANES]))
    if not _HOST:
        _HOST.append(int(ctypes.CDLL(str(build_shared_from_source(_PROBE_C, "fd_lanes"))).fd_host_lanes()))
    if forced:
        if forced > _HOST[0]:
            raise ParameterError(f"{LANES_ENV}: expected at most {_HOST[0]} on this machine (its widest "
                                 f"vector registers), got {forced}")
        return forced
    return _HOST[0]


def lane_cflags(lanes: int) -> tuple:
    """Compiler flags that build a kernel source with ``lanes`` lanes.

    Examples
    --------
    >>> lane_cflags(8)
    ('-DFD_LANES=8', '-march=x86-64-v4')
    """
    lanes = check_choice("lanes", lanes, LANES)
    return (f"-DFD_LANES={lanes}", *LANE_FLAGS[lanes])


@functools.cache  # one CasADi evaluation per process: the answer is the VM's, fixed
def _zero_rule(name: str) -> str:
    """C for what CasADi's ``fmin``/``fmax`` (``name``) gives for the zeros ``a == b`` here.

    C99 leaves the sign open; CasADi's virtual machine (the accurate
    simulator) answers with its C library's choice, found by asking it.
    """

    import casadi as ca  # CasADi: only to generate; the kernel runs without it
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    f = ca.Function("zeros", [a, b], [getattr(ca, name)(a, b)])
    signs = (math.copysign(1.0, float(f(0.0, -0.0))) < 0, math.copysign(1.0, float(f(-0.0, 0.0))) < 0)
    return {(False, True): "a", (True, False): "b", (False, False): "(fd_v)((fd_m)a & (fd_m)b)",
            (True, True): "(fd_v)((fd_m)a | (fd_m)b)"}[signs]


def _fmin_fmax(zeros_min: str, zeros_max: str) -> str:
    """C of ``fd_fmin``/``fd_fmax`` for CasADi's choice between two zeros (:func:`_zero_rule`)."""
    if zeros_min == zeros_max == "a":
        # The first operand on a tie (glibc's choice): a unless b is strictly beyond it or a is NaN.
        return """FD_HELPER fd_v fd_fmin(fd_v a, fd_v b) { return fd_select((b < a) | (a != a), b, a); }
FD_HELPER fd_v fd_fmax(fd_v a, fd_v b) { return fd_select((a < b) | (a != a), b, a); }
"""
    return f"""FD_HELPER fd_v fd_fmin(fd_v a, fd_v b) {{
  fd_v r = fd_select(a < b, a, b);
  r = fd_select((a == b) & (a == FD_ZERO), {zeros_min}, r);
  return fd_select(b != b, a, r);
}}
FD_HELPER fd_v fd_fmax(fd_v a, fd_v b) {{
  fd_v r = fd_select(b < a, a, b);
  r = fd_select((a == b) & (a == FD_ZERO), {zeros_max}, r);
  return fd_select(b != b, a, r);
}}
"""


#: The scalar form of each :func:`_zero_rule` (operands ``x``, ``y``).
_SCALAR_ZEROS = {"a": "x", "b": "y", "(fd_v)((fd_m)a & (fd_m)b)": "(signbit(x) && signbit(y) ? -0.0 : 0.0)",
                 "(fd_v)((fd_m)a | (fd_m)b)": "(signbit(x) || signbit(y) ? -0.0 : 0.0)"}


def scalar_fmin_fmax() -> tuple:
    """Scalar C bodies (``x``, ``y`` -> ``return ...;``) of ``fmin`` and ``fmax`` as the lanes compute them.

    CasADi's C calls the C library's ``fmin``/``fmax``, which on two zeros may
    choose otherwise than CasADi's virtual machine (glibc keeps the second, the
    VM the first); the kernel's scalar step uses these instead, so its every
    path chooses as the VM and the lanes (:func:`lane_prelude`).

    Examples
    --------
    >>> "return" in scalar_fmin_fmax()[0]
    True
    """
    zmin, zmax = _SCALAR_ZEROS[_zero_rule("fmin")], _SCALAR_ZEROS[_zero_rule("fmax")]
    return (f"{{ const casadi_real r = x == y && x == 0 ? {zmin} : (x < y ? x : y); return y != y ? x : r; }}",
            f"{{ const casadi_real r = x == y && x == 0 ? {zmax} : (y < x ? x : y); return y != y ? x : r; }}")


def _splat(value: float) -> str:
    """``value`` in every lane, exact (a C99 hexadecimal floating constant)."""
    if value != value:
        text = "NAN"
    elif value in (float("inf"), float("-inf")):
        text = "INFINITY" if value > 0 else "-INFINITY"
    else:
        text = float(value).hex()
    return f"FD_SPLAT({text})"


def lane_prelude() -> str:
    """The vector type and the helpers the lane steps use (emit once per translation unit).

    The number of lanes is the macro ``FD_LANES`` (1, 2, 4 or 8; default 1),
    given with the compiler flags (:func:`lane_cflags`), so one source serves
    every machine.

    Examples
    --------
    >>> "fd_fmin" in lane_prelude()
    True
    """
    fmin_fmax = _fmin_fmax(_zero_rule("fmin"), _zero_rule("fmax"))
    splats = "\n".join(f"#elif FD_LANES == {n}\n#define FD_SPLAT(x) {{{', '.join(['x'] * n)}}}"
                        for n in (2, 4, 8))
    return rf"""
#ifndef FD_LANES
#define FD_LANES 1
#endif
#if FD_LANES == 1
#define FD_SPLAT(x) {{x}}
{splats}
#else
#error "FD_LANES must be 1, 2, 4 or 8"
#endif
typedef double fd_v __attribute__((vector_size(8 * FD_LANES)));
typedef long long fd_m __attribute__((vector_size(8 * FD_LANES)));  /* lane masks: -1 true, 0 false */
#define FD_SPLAT_V(x) ((fd_v)FD_SPLAT(x))
#define FD_ZERO FD_SPLAT_V(0.0)
#define FD_ONE FD_SPLAT_V(1.0)
#define FD_TWO FD_SPLAT_V(2.0)
#define FD_INLINE static inline __attribute__((always_inline))
/* the helpers below: a step without some operation leaves some unused (Clang warns of those) */
#define FD_HELPER FD_INLINE __attribute__((unused))
/* y where m, +0.0 elsewhere (C's c ? y : 0) */
FD_HELPER fd_v fd_where(fd_m m, fd_v y) {{ return (fd_v)(m & (fd_m)y); }}
FD_HELPER fd_v fd_true(fd_m m) {{ return fd_where(m, FD_ONE); }}
FD_HELPER fd_v fd_select(fd_m m, fd_v a, fd_v b) {{ return (fd_v)((m & (fd_m)a) | (~m & (fd_m)b)); }}
FD_HELPER fd_v fd_fabs(fd_v a) {{
  const fd_m magnitude = (fd_m)FD_ZERO + 0x7fffffffffffffffLL;
  return (fd_v)((fd_m)a & magnitude);
}}
FD_HELPER int fd_any(fd_m m) {{
  long long acc = 0;
  int l;
  for (l = 0; l < FD_LANES; ++l) acc |= m[l];
  return acc != 0;
}}
/* fmin/fmax as C99 says (a NaN operand is ignored) and, where C leaves it open (two zeros of either sign),
   as the accurate simulator's CasADi does on this machine (lane_prelude asks it). No libm call: the
   compiler may implement one with an instruction that chooses otherwise. */
{fmin_fmax}"""


def operations(f: ca.Function) -> list:
    """The names of ``f``'s CasADi instructions, in order (``"OP_ADD"``, ...; ``"?"`` for an unknown code).

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x")
    >>> operations(ca.Function("g", [x], [ca.sin(x) + 1]))
    ['OP_INPUT', 'OP_SIN', 'OP_CONST', 'OP_ADD', 'OP_OUTPUT']
    """
    import casadi as ca  # CasADi: only to generate; the kernel runs without it
    names = {getattr(ca, n): n for n in dir(ca) if n.startswith("OP_")}
    return [names.get(f.instruction_id(k), "?") for k in range(f.n_instructions())]


def lane_step_source(f: ca.Function, name: str) -> str | None:
    """C of ``void name(const fd_v *const *arg, fd_v *const *res)``: ``f`` for ``FD_LANES`` runs at once.

    ``arg[i][j]`` is nonzero ``j`` of input ``i`` (one run per lane),
    ``res[i][j]`` the same for outputs; every input and output must be
    given. Needs :func:`lane_prelude` before it.

    Parameters
    ----------
    f : casadi.Function
        An SX function (its instruction list is translated).
    name : str
        The C function's name (a C identifier).

    Returns
    -------
    str or None
        The C source, or ``None`` when ``f`` uses an operation outside
        :data:`LANE_OPS`.

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.SX.sym("x")
    >>> lane_step_source(ca.Function("g", [x], [ca.erfinv(x)]), "g") is None
    True
    """
    ops = operations(f)
    if not set(ops) <= LANE_OPS:
        return None
    # Single assignment: CasADi reuses its work slots; every instruction result gets its own variable here
    # (v<k>), so a later instruction's operand is the value its slot held at that point.
    slot: dict[int, int] = {}
    operands: list[list[int]] = []
    for k, op in enumerate(ops):
        if op in ("OP_INPUT", "OP_CONST"):
            operands.append([])
        else:
            operands.append([slot[w] for w in f.instruction_input(k)])
        if op != "OP_OUTPUT":
            slot[f.instruction_output(k)[0]] = k
    # A sin and a cos of one value are computed together, at the first of the two.
    partner: dict[int, int] = {}
    first_of: dict[tuple, int] = {}
    for k, op in enumerate(ops):
        if op in ("OP_SIN", "OP_COS"):
            key = ("OP_COS" if op == "OP_SIN" else "OP_SIN", operands[k][0])
            if key in first_of and first_of[key] not in partner:
                partner[first_of[key]] = k
                partner[k] = first_of[key]
            else:
                first_of.setdefault((op, operands[k][0]), k)
    lines = []
    for k, op in enumerate(ops):
        args = [f"v{j}" for j in operands[k]]
        if op == "OP_INPUT":
            i, nz = f.instruction_input(k)
            lines.append(f"const fd_v v{k} = arg[{i}][{nz}];")
        elif op == "OP_CONST":
            lines.append(f"const fd_v v{k} = {_splat(f.instruction_constant(k))};")
        elif op == "OP_OUTPUT":
            i, nz = f.instruction_output(k)
            lines.append(f"res[{i}][{nz}] = {args[0]};")
        elif op in _VECTOR:
            expr = _VECTOR[op].format(a=args[0], b=args[1] if len(args) > 1 else "")
            lines.append(f"const fd_v v{k} = {expr};")
        elif k in partner and partner[k] < k:
            continue  # computed with its partner
        else:
            targets = [k] + ([partner[k]] if k in partner else [])
            calls = []
            for t in targets:
                fn = _LIBM_UNARY.get(ops[t]) or _LIBM_BINARY[ops[t]]
                lane_args = ", ".join(f"v{j}[l]" for j in operands[t])
                calls.append(f"v{t}[l] = {fn}({lane_args});")
            lines.append(f"fd_v {', '.join(f'v{t}' for t in targets)};")
            lines.append(f"for (l = 0; l < FD_LANES; ++l) {{ {' '.join(calls)} }}")
    body = "\n  ".join(lines)
    return (f"/* {f.name()} for FD_LANES runs at once ({f.n_instructions()} CasADi instructions) */\n"
            f"FD_INLINE void {name}(const fd_v *const *arg, fd_v *const *res) {{\n  int l;\n  {body}\n"
            f"  (void)l;\n}}\n")
