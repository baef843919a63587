"""The sweep kernel's lanes: every operation, in every lane count, bit for bit as CasADi.

``lane_codegen`` writes a CasADi function for several runs at once (vector
types); the sweep kernel's records must not depend on it. Each operation is
checked on its own against CasADi's virtual machine (the accurate simulator's
arithmetic) on hostile values: signed zeros, ties, NaN, infinities,
subnormals, huge and tiny numbers. A NaN result is compared as NaN, not by its
sign and payload bits: to the kernel every NaN means the same (a diverged run).
"""

import ctypes
import itertools
import math

import casadi as ca
import numpy as np
import pytest

from flatdesign.compile_cache import build_shared_from_source
from flatdesign.errors import ParameterError
from flatdesign.simulation import fast_kernel as fk
from flatdesign.simulation import lane_codegen as lc

#: Values where an operation's rounding, sign or NaN rule shows.
HOSTILE = (0.0, -0.0, 1.0, -1.0, 0.5, -2.5, 3.0, 2.0, math.pi, 1e-310, -1e-310, 5e-324, 1e30, 1e308, -1e308,
           math.inf, -math.inf, math.nan, 0.7853981633974483, 1e22)
_A, _B = ca.SX.sym("a"), ca.SX.sym("b")
#: One expression per operation with a lane form; the test checks CasADi made it that operation.
EXPRESSIONS = {
    "OP_ADD": _A + _B, "OP_SUB": _A - _B, "OP_MUL": _A * _B, "OP_DIV": _A / _B, "OP_NEG": -_A,
    "OP_TWICE": 2 * _A, "OP_SQ": _A * _A, "OP_INV": 1 / _A, "OP_LT": _A < _B, "OP_LE": _A <= _B,
    "OP_EQ": _A == _B, "OP_NE": _A != _B, "OP_NOT": ca.logic_not(_A), "OP_AND": ca.logic_and(_A, _B),
    "OP_OR": ca.logic_or(_A, _B), "OP_IF_ELSE_ZERO": ca.if_else(_A, _B, 0), "OP_FABS": ca.fabs(_A),
    "OP_FMIN": ca.fmin(_A, _B), "OP_FMAX": ca.fmax(_A, _B), "OP_SIN": ca.sin(_A), "OP_COS": ca.cos(_A),
    "OP_TAN": ca.tan(_A), "OP_ASIN": ca.asin(_A), "OP_ACOS": ca.acos(_A), "OP_ATAN": ca.atan(_A),
    "OP_EXP": ca.exp(_A), "OP_LOG": ca.log(_A), "OP_SQRT": ca.sqrt(_A), "OP_FLOOR": ca.floor(_A),
    "OP_CEIL": ca.ceil(_A), "OP_SINH": ca.sinh(_A), "OP_COSH": ca.cosh(_A), "OP_TANH": ca.tanh(_A),
    "OP_ASINH": ca.asinh(_A), "OP_ACOSH": ca.acosh(_A), "OP_ATANH": ca.atanh(_A), "OP_ERF": ca.erf(_A),
    "OP_LOG1P": ca.log1p(_A), "OP_EXPM1": ca.expm1(_A), "OP_ATAN2": ca.atan2(_A, _B), "OP_POW": _A ** _B,
    "OP_CONSTPOW": _A ** 3.5, "OP_FMOD": ca.fmod(_A, _B), "OP_HYPOT": ca.hypot(_A, _B),
    "OP_COPYSIGN": ca.copysign(_A, _B),
}


def _runnable_lanes():
    """Lane counts this machine can run (the wider ones need its vector instructions)."""
    host = lc.host_lanes()
    return [n for n in lc.LANES if n <= max(host, 2)]


def _bits(values):
    return np.asarray(values, dtype=float).view(np.int64)


def _lane_library(f, lanes):
    """``f`` (one input of 2, one output) as the lane step, over n points given as (n/lanes) vectors."""
    step = lc.lane_step_source(f, "fd_lane_f")
    assert step is not None
    source = ("#include <math.h>\n#include <string.h>\n" + lc.lane_prelude() + step + r"""
void fd_eval(long n, const double *a, const double *b, double *y) {
  long i;
  for (i = 0; i < n; i += FD_LANES) {
    fd_v A[2], Y[1];
    const fd_v *arg[1] = {A};
    fd_v *const res[1] = {Y};
    memcpy(&A[0], a + i, sizeof(fd_v));
    memcpy(&A[1], b + i, sizeof(fd_v));
    fd_lane_f(arg, res);
    memcpy(y + i, &Y[0], sizeof(fd_v));
  }
}
""")
    lib = ctypes.CDLL(str(build_shared_from_source(source, "lanes", cflags=fk.KERNEL_CFLAGS + lc.lane_cflags(lanes))))
    lib.fd_eval.argtypes = [ctypes.c_long] + [ctypes.POINTER(ctypes.c_double)] * 3
    return lib


@pytest.mark.parametrize("lanes", _runnable_lanes())
@pytest.mark.parametrize("op", sorted(EXPRESSIONS))
def test_every_lane_operation_is_casadis_bit_for_bit(op, lanes):
    expr = EXPRESSIONS[op]
    f = ca.Function("f", [ca.vertcat(_A, _B)], [expr], ["ab"], ["y"])
    assert op in lc.operations(f)
    pairs = np.array(list(itertools.product(HOSTILE, HOSTILE)))
    n = -(-len(pairs) // lanes) * lanes
    pairs = np.concatenate([pairs, np.ones((n - len(pairs), 2))])
    a, b, y = np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1]), np.empty(n)
    dp = ctypes.POINTER(ctypes.c_double)
    _lane_library(f, lanes).fd_eval(n, a.ctypes.data_as(dp), b.ctypes.data_as(dp), y.ctypes.data_as(dp))
    want = np.array([float(f([x, z])) for x, z in pairs])
    bad = np.flatnonzero((_bits(y) != _bits(want)) & ~(np.isnan(y) & np.isnan(want)))
    assert bad.size == 0, [(a[i], b[i], y[i], want[i]) for i in bad[:5]]


def test_sin_and_cos_of_one_value_share_one_lane_loop():
    """A sin and a cos of the same value are computed together (one sincos), not twice."""
    f = ca.Function("f", [_A], ca.cse([ca.sin(_A) * ca.cos(_A), ca.cos(ca.sin(_A))]))
    src = lc.lane_step_source(f, "g")
    loops = [line for line in src.splitlines() if "for (l = 0; l < FD_LANES; ++l) {" in line]
    assert len(loops) == 2  # sin(a) with cos(a); then cos(sin(a)) alone: its argument is another value
    assert "sin(" in loops[0] and "cos(" in loops[0] and loops[1].count("cos(") == 1


def test_an_operation_without_a_lane_form_leaves_the_scalar_step():
    assert lc.lane_step_source(ca.Function("f", [_A], [ca.sign(_A)]), "g") is None
    assert lc.lane_step_source(ca.Function("f", [_A], [ca.erfinv(_A)]), "g") is None


@pytest.mark.parametrize("value", ["3", "16", "eight", "0"])
def test_lanes_override_is_validated(monkeypatch, value):
    monkeypatch.setenv("FLATDESIGN_LANES", value)
    with pytest.raises(ParameterError, match=f"FLATDESIGN_LANES: expected one of 1, 2, 4, 8, got '{value}'"):
        lc.host_lanes()


def test_lane_flags_refuse_other_counts():
    with pytest.raises(ParameterError, match="lanes: expected one of 1, 2, 4, 8, got 3"):
        lc.lane_cflags(3)


@pytest.mark.parametrize("rule", ["a", "b", "(fd_v)((fd_m)a & (fd_m)b)", "(fd_v)((fd_m)a | (fd_m)b)"],
                         ids=["first", "second", "plus-zero", "minus-zero"])
@pytest.mark.parametrize("op", ["OP_FMIN", "OP_FMAX"])
def test_fmin_fmax_follow_any_c_librarys_choice_between_zeros(monkeypatch, op, rule):
    """On another C library CasADi may choose the other zero: every choice is followed, all else unchanged."""
    monkeypatch.setattr(lc, "_zero_rule", lambda name: rule)
    f = ca.Function("f", [ca.vertcat(_A, _B)], [EXPRESSIONS[op]], ["ab"], ["y"])
    pairs = np.array(list(itertools.product(HOSTILE, HOSTILE)))
    lanes = lc.host_lanes()
    n = -(-len(pairs) // lanes) * lanes
    pairs = np.concatenate([pairs, np.ones((n - len(pairs), 2))])
    a, b, y = np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1]), np.empty(n)
    dp = ctypes.POINTER(ctypes.c_double)
    _lane_library(f, lanes).fd_eval(n, a.ctypes.data_as(dp), b.ctypes.data_as(dp), y.ctypes.data_as(dp))
    zeros = (a == 0) & (b == 0)
    chosen = {"a": a, "b": b, "(fd_v)((fd_m)a & (fd_m)b)": np.where(np.signbit(a) & np.signbit(b), -0.0, 0.0),
              "(fd_v)((fd_m)a | (fd_m)b)": np.where(np.signbit(a) | np.signbit(b), -0.0, 0.0)}[rule]
    want = np.where(zeros, chosen, [float(f([x, z])) for x, z in pairs])
    bad = np.flatnonzero((_bits(y) != _bits(want)) & ~(np.isnan(y) & np.isnan(want)))
    assert bad.size == 0, [(a[i], b[i], y[i], want[i]) for i in bad[:5]]


def test_lanes_beyond_the_machines_are_refused_not_a_crash(monkeypatch):
    """8 lanes are AVX-512 code: forced on a machine without it the kernel would die of SIGILL."""
    monkeypatch.delenv("FLATDESIGN_LANES", raising=False)
    host = lc.host_lanes()
    monkeypatch.setattr(lc, "_HOST", [2])  # as on a machine with 128-bit vectors only
    monkeypatch.setenv("FLATDESIGN_LANES", "8")
    with pytest.raises(ParameterError, match="FLATDESIGN_LANES: expected at most 2 on this machine .*, got 8"):
        lc.host_lanes()
    monkeypatch.setenv("FLATDESIGN_LANES", "1")
    assert lc.host_lanes() == 1
    monkeypatch.setattr(lc, "_HOST", [host])
    monkeypatch.setenv("FLATDESIGN_LANES", str(host))
    assert lc.host_lanes() == host


@pytest.mark.parametrize("lane_form", [True, False], ids=["lane-step", "scalar-step"])
@pytest.mark.parametrize("lanes", lc.LANES)
@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_the_kernel_compiles_without_warnings(tmp_path, monkeypatch, cc, lanes, lane_form):
    """-Wall -Wextra for every lane count, with and without the lane step (CasADi's unused parameters aside)."""
    import shutil
    import subprocess

    from flatdesign.simulation.design import load_design
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    if not lane_form:  # as for a plant with an operation that has no lane form
        monkeypatch.setattr(fk, "lane_step_source", lambda f, name: None)
    source = tmp_path / "kernel.c"
    source.write_text(fk.kernel_source(load_design("default").controller_config()))
    flags = [f for f in fk.KERNEL_CFLAGS if cc == "gcc" or f != "-fno-thread-jumps"]
    proc = subprocess.run([cc, *flags, *lc.lane_cflags(lanes), "-Wall", "-Wextra", "-Wno-unused-parameter",
                           "-c", str(source), "-o", str(tmp_path / "kernel.o")], capture_output=True, text=True)
    assert proc.returncode == 0 and "warning" not in proc.stderr, proc.stderr[:2000]


def test_the_kernels_scalar_step_chooses_between_zeros_as_the_lanes_do():
    """fmin/fmax of +0 and -0: CasADi's C calls the C library's fmin (glibc: the second zero), its virtual
    machine keeps the first. The kernel's scalar step (fd_run, and the lanes of a step without a lane form)
    must choose as its lane step and the VM, or a sign (1/fmin(0, -0) = +-inf) depends on the path."""
    x = ca.SX.sym("x", 2)
    f = ca.Function("fd_zeros", [x], [ca.vertcat(1 / ca.fmin(x[0], x[1]), 1 / ca.fmax(x[0], x[1]))], ["x"], ["y"])
    gen = ca.CodeGenerator("fd_zeros.c", {"with_header": False, "casadi_real": "double",
                                          "casadi_int": "long long int", "static_aux": True})
    gen.add(f)
    body = fk.vm_fmin_fmax(gen.dump())
    lib = ctypes.CDLL(str(build_shared_from_source(body, "zeros", cflags=fk.KERNEL_CFLAGS)))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.fd_zeros.argtypes = [ctypes.POINTER(dp), ctypes.POINTER(dp), ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    for a, b in ((0.0, -0.0), (-0.0, 0.0), (0.0, 0.0), (-0.0, -0.0), (math.nan, -0.0), (-0.0, math.nan)):
        xin, y = np.array([a, b]), np.empty(2)
        args, res = (dp * 1)(xin.ctypes.data_as(dp)), (dp * 1)(y.ctypes.data_as(dp))
        assert lib.fd_zeros(args, res, None, None, 0) == 0
        want = np.array(f([a, b])).ravel()
        assert y.tobytes() == want.tobytes(), (a, b, y, want)
