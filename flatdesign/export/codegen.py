"""C code from CasADi functions: CasADi's code generator plus the few rewrites its output still needs.

:func:`generate_c_text` runs :class:`casadi.CodeGenerator` with
``static_aux=True`` (CasADi's scalar helpers such as ``casadi_fmax`` get
internal linkage, so the compiler may inline them into the step and they stay
out of the library's symbol table) and then applies what CasADi has no option for,
each checked to keep the C warning-free under ``gcc`` and ``clang`` with
``-Wall -Wextra -Werror -pedantic -Wdouble-promotion -Wfloat-conversion``
(``tests/test_c_export.py`` compiles every export that way):

* ``(void)param;`` in every generated function: CasADi's calling convention
  passes ``arg, res, iw, w, mem`` to every function, used or not, and
  ``-Wextra`` reports the unused ones (CasADi has no option to omit them);
* ``arg[i][j]`` instead of CasADi's NULL-guarded ``arg[i]? arg[i][j] : 0``,
  and ``res[i][j]=`` instead of ``if (res[i]!=0) res[i][j]=``: the wrappers
  always pass every input and output, and the branch per read stops gcc
  from fusing ``sin``/``cos`` into ``sincos`` and duplicates the step (about
  20 % of its time). Contract of the generated functions: every ``arg[i]`` and
  ``res[i]`` is non-NULL;
* ``(a!=0?x:0)``, ``(a==0)`` and ``(a!=0||b!=0)`` instead of ``(a?x:0)``,
  ``(!a)`` and ``(a||b)`` on reals (CasADi's ``if_else``, logical not, or and
  and): clang's ``-Wfloat-conversion`` rejects the implicit real-to-bool
  conversion. NaN behaves the same (``NaN != 0`` is true, ``NaN == 0`` false);
* ``casadi_fmax(x, y)`` as ``(x > y || y != y) ? x : y`` (``casadi_fmin`` alike)
  instead of a call of libm's ``fmax``: the same value for every pair of
  arguments, NaN and infinities included (C99 7.12.12: a NaN argument is
  treated as missing; the sign of a zero result, which C99 leaves unspecified
  and where gcc's constant folding and glibc already differ, aside;
  ``tests/test_c_export.py`` checks all pairs of special values against libm),
  but inlined, where the call costs the step about 15 % of its time (it
  evaluates about fifteen of them every sample: the generated step computes
  both branches of every selection);
* single precision (``use_float``): CasADi's ``casadi_real`` option sets the
  type only, so literals get the ``f`` suffix and libm calls their ``float``
  variants (``sin`` -> ``sinf``); otherwise ``-Wdouble-promotion`` fires and
  the arithmetic silently runs in double. Checked afterwards: no ``double``
  is left in the code.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import casadi as ca

from flatdesign.errors import ExportError

__all__ = ["generate_c_text"]

# libm functions CasADi may emit, mapped to their C99 float variants.
_MATH_FUNCTIONS = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh",
                   "asinh", "acosh", "atanh", "exp", "expm1", "log", "log1p", "log10", "pow",
                   "sqrt", "cbrt", "fabs", "fmax", "fmin", "floor", "ceil", "fmod", "copysign",
                   "erf", "erfc", "hypot", "remainder", "round", "trunc")
_MATH_CALL = re.compile(r"(?<![\w.])(" + "|".join(_MATH_FUNCTIONS) + r")\s*\(")
# A floating literal as CasADi prints it (``20.``, ``8.0000000000000002e-02``,
# ``1e-05``); integers such as array indices are left alone.
_FLOAT_LITERAL = re.compile(
    r"(?<![\w.])((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")
_REAL_VAR = r"(a\d+|w\[\d+\])"
_REAL_AS_CONDITION = re.compile(r"\(" + _REAL_VAR + r"\?")
_REAL_NOT = re.compile(r"\(!" + _REAL_VAR + r"\)")
_REAL_LOGIC = re.compile(r"\(" + _REAL_VAR + r"(\|\||&&)" + _REAL_VAR + r"\)")
_GUARDED_READ = re.compile(r"arg\[(\d+)\]\s*\?\s*arg\[\1\]\[(\d+)\]\s*:\s*0")
_GUARDED_WRITE = re.compile(r"if \(res\[(\d+)\]!=0\) res\[\1\]")
# CasADi's min/max helpers call fmax/fmin (or, before C99, a NaN-unaware ternary).
_HELPER_MINMAX = {"fmax": (re.compile(r"return x>y \? x : y;"), re.compile(r"return fmax\(x, y\);")),
                  "fmin": (re.compile(r"return x<y \? x : y;"), re.compile(r"return fmin\(x, y\);"))}
_EXACT_MINMAX = {"fmax": "return (x > y || y != y) ? x : y;", "fmin": "return (x < y || y != y) ? x : y;"}
_FUNC_DEF = re.compile(r"^(?P<head>[A-Za-z_][^\n;#=]*?\b\w+\((?P<params>[^()]*)\)\s*\{)", re.M)


def _inline_min_max(text: str) -> str:
    """CasADi's ``casadi_fmax``/``casadi_fmin`` as branch-free C with exactly C99 ``fmax``/``fmin``'s results."""
    for name, patterns in _HELPER_MINMAX.items():
        for pattern in patterns:
            text = pattern.sub(_EXACT_MINMAX[name], text)
    return text


def _floatify(text: str) -> str:
    """Make generated C single precision: ``f`` literals and ``sinf``-style calls."""
    out = []
    # Literals inside comments and strings are left as they are.
    for chunk in re.split(r"(/\*.*?\*/|\"(?:\\.|[^\"\\])*\")", text, flags=re.S):
        if chunk.startswith("/*") or chunk.startswith('"'):
            out.append(chunk)
            continue
        chunk = _FLOAT_LITERAL.sub(lambda m: m.group(1) + "f", chunk)
        chunk = _MATH_CALL.sub(lambda m: m.group(1) + "f(", chunk)
        out.append(chunk)
    return "".join(out)


def _silence_unused_parameters(text: str) -> str:
    """Add ``(void)param;`` to every generated function body (harmless where a parameter is used)."""
    def add_casts(match):
        names = []
        for param in match.group("params").split(","):
            param = param.strip()
            if param and param != "void":
                names.append(re.findall(r"\w+", param)[-1])
        if not names:
            return match.group(0)
        return match.group(0) + " " + " ".join(f"(void){n};" for n in names)

    return _FUNC_DEF.sub(add_casts, text)


def generate_c_text(functions, basename: str, use_float: bool = False, prefix: str | None = None,
                    real: str | None = None) -> tuple[str, str]:
    """Text of ``basename.c`` and ``basename.h`` for the CasADi ``functions``.

    Parameters
    ----------
    functions : sequence of casadi.Function
        Their names become the C symbols.
    basename : str
        File stem (a C identifier).
    use_float : bool
        Single precision throughout (``casadi_real = float``, float literals and calls).
    prefix : str, optional
        Prefix of CasADi's internal symbols (default ``basename + "_"``), so that
        several generated files link together.
    real : str, optional
        Name of the real type in the generated code (default ``float``/``double``).

    Returns
    -------
    (str, str)
        The C source and its header.
    """
    opts = {"with_header": True, "casadi_real": real or ("float" if use_float else "double"),
            "casadi_int": "int", "main": False, "mex": False, "with_mem": False, "static_aux": True,
            "prefix": prefix or f"{basename}_"}
    cg = ca.CodeGenerator(basename, opts)
    for f in functions:
        cg.add(f)
    # CodeGenerator.generate writes into the working directory unless given a
    # prefix path; a temporary directory keeps partial output out of the export.
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(str(Path(tmp)) + "/")
        c_text = (Path(tmp) / f"{basename}.c").read_text()
        h_text = (Path(tmp) / f"{basename}.h").read_text()
    c_text = _silence_unused_parameters(c_text)
    c_text = _inline_min_max(c_text)
    c_text = _GUARDED_READ.sub(r"arg[\1][\2]", c_text)
    c_text = _GUARDED_WRITE.sub(r"res[\1]", c_text)
    c_text = _REAL_AS_CONDITION.sub(r"(\1!=0?", c_text)
    c_text = _REAL_NOT.sub(r"(\1==0)", c_text)
    c_text = _REAL_LOGIC.sub(r"(\1!=0\2\3!=0)", c_text)
    if use_float:
        c_text, h_text = _floatify(c_text), _floatify(h_text)
        if re.search(r"\b(double)\b", c_text.split("*/", 1)[-1]):
            raise ExportError("float export: generated code still mentions double")
    return c_text, h_text
