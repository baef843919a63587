"""The one source of every reference jet: named CasADi functions, called by CasADi or run by NumPy.

A reference type writes its jet once, as a CasADi SX expression, wrapped in a named
:class:`casadi.Function` with named inputs and outputs. Both uses come from that function:

* :meth:`ClosedForm.casadi` (and the other sources' ``casadi``): the jet as an expression of a
  CasADi symbol, by calling the function on it: the C export's reference generator and the
  planner's collocation;
* :meth:`ClosedForm.numpy`: the jet at an array of times, by :class:`NumpyFunction`, which runs
  the function's own instruction list with one NumPy operation per instruction over all the times
  at once (in chunks of :data:`CHUNK`; a few times on Python floats). Each operation is the IEEE
  operation or C library function that CasADi's virtual machine and its generated C perform, in
  the same order, so the values are CasADi's to rounding (the same bits, but where NumPy's ``sin``
  or ``pow`` and the C library's differ in the last place), with no compiler in the loop.
  ``tests/test_references.py`` checks every operation on hostile values, and every type's jet.

Three shapes of source cover the reference types: :class:`ClosedForm`, ``name(t) -> jet``;
:class:`Pieces`, one function ``name(t, piece) -> jet`` of the time and the numbers of the piece
that holds it (a spline, lines and arcs), and :class:`Retimed`, a path's jet composed with a
timing's. Which piece holds a time is a lookup, not arithmetic, done exactly both ways:
:func:`numpy.searchsorted` for arrays, 0/1 masks for CasADi (:func:`masks`: exactly one is 1, so
the C has no branch and selects without rounding).

Examples
--------
>>> import numpy as np
>>> src = ClosedForm("ramp_jet", lambda t: ca.vertcat(2.0 * t + 1.0, 2.0), 2)
>>> src.numpy(np.array([0.0, 1.5])).tolist()
[[1.0, 2.0], [4.0, 2.0]]
>>> src.casadi(ca.DM(1.5)).full().ravel().tolist()
[4.0, 2.0]
"""

from __future__ import annotations

import math
import operator

import casadi as ca
import numpy as np

from flatdesign.errors import ParameterError
from flatdesign.simulation.lane_codegen import operations

__all__ = ["NumpyFunction", "ClosedForm", "Pieces", "Retimed", "masks", "periodic_clock", "CHUNK"]

#: Times evaluated per pass of :class:`NumpyFunction` (its work arrays stay in the CPU's cache).
CHUNK = 4096


def _flag(test):
    return lambda *x: np.where(test(*x), 1.0, 0.0)


#: CasADi operations with their NumPy form: the same IEEE operation or C library function.
_UNARY = {"OP_NEG": np.negative, "OP_SQ": np.square, "OP_TWICE": lambda x: x + x,
          "OP_INV": np.reciprocal, "OP_FABS": np.fabs, "OP_SQRT": np.sqrt, "OP_SIN": np.sin, "OP_COS": np.cos,
          "OP_FLOOR": np.floor, "OP_CEIL": np.ceil, "OP_NOT": _flag(lambda x: x == 0)}
_BINARY = {"OP_ADD": np.add, "OP_SUB": np.subtract, "OP_MUL": np.multiply, "OP_DIV": np.divide,
           "OP_CONSTPOW": np.power, "OP_POW": np.power,
           "OP_LT": _flag(np.less), "OP_LE": _flag(np.less_equal), "OP_EQ": _flag(np.equal),
           "OP_NE": _flag(np.not_equal), "OP_AND": _flag(lambda x, y: (x != 0) & (y != 0)),
           "OP_OR": _flag(lambda x, y: (x != 0) | (y != 0)),
           "OP_IF_ELSE_ZERO": lambda c, y: np.where(c == 0, 0.0, y)}
#: Every operation :class:`NumpyFunction` runs.
NUMPY_OPS = frozenset(_UNARY) | frozenset(_BINARY) | {"OP_INPUT", "OP_OUTPUT", "OP_CONST"}


def _truth(test):
    return lambda *x: 1.0 if test(*x) else 0.0


#: The same operations on Python floats, for a few points (a NumPy call costs microseconds, a float
#: operation tens of nanoseconds). Where C would give inf or NaN, Python raises instead: such a
#: call runs the NumPy forms.
_UNARY_FLOAT = {"OP_NEG": operator.neg, "OP_SQ": lambda x: x * x, "OP_TWICE": lambda x: x + x,
                "OP_INV": lambda x: 1.0 / x, "OP_FABS": math.fabs, "OP_SQRT": math.sqrt, "OP_SIN": math.sin,
                "OP_COS": math.cos, "OP_FLOOR": lambda x: math.copysign(math.floor(x), x),  # floor(-0.0) = -0.0
                "OP_CEIL": lambda x: math.copysign(math.ceil(x), x), "OP_NOT": _truth(lambda x: x == 0)}
_BINARY_FLOAT = {"OP_ADD": operator.add, "OP_SUB": operator.sub, "OP_MUL": operator.mul, "OP_DIV": operator.truediv,
                 "OP_CONSTPOW": math.pow, "OP_POW": math.pow,
                 "OP_LT": _truth(operator.lt), "OP_LE": _truth(operator.le), "OP_EQ": _truth(operator.eq),
                 "OP_NE": _truth(operator.ne), "OP_AND": _truth(lambda x, y: x != 0 and y != 0),
                 "OP_OR": _truth(lambda x, y: x != 0 or y != 0),
                 "OP_IF_ELSE_ZERO": lambda c, y: 0.0 if c == 0 else y}
#: Most points evaluated by the float forms (one point at a time); more go to NumPy, all at once.
FEW_POINTS = 4

_INPUT, _OUTPUT, _CONST, _ONE, _TWO = range(5)


class NumpyFunction:
    """A CasADi SX function run by NumPy over many points at once, operation for operation.

    ``NumpyFunction(f)(*args)``: ``args[i]`` is ``(N, n_i)`` (input ``i`` at each of ``N``
    points; a 1-D array is ``(N, 1)``), the result a list of ``(N, m_j)`` arrays, the outputs.
    Inputs and outputs are dense column vectors. An operation outside :data:`NUMPY_OPS` is
    refused when the function is wrapped. Up to :data:`FEW_POINTS` points run the same
    instructions on Python floats instead (the ``math`` module's functions: the C library's),
    one point at a time.
    """

    def __init__(self, function: ca.Function):
        self.function = function
        for i in range(function.n_in()):
            if not (function.sparsity_in(i).is_dense() and function.size2_in(i) == 1):
                raise ParameterError(f"{function.name()}: input {function.name_in(i)} is not a dense column")
        self._sizes = [function.nnz_out(j) for j in range(function.n_out())]
        for j in range(function.n_out()):
            if not (function.sparsity_out(j).is_dense() and function.size2_out(j) == 1):
                raise ParameterError(f"{function.name()}: output {function.name_out(j)} is not a dense column")
        program, floats = [], []
        for k, op in enumerate(operations(function)):
            out, ins = function.instruction_output(k), function.instruction_input(k)
            if op == "OP_INPUT":
                step = (_INPUT, None, out[0], ins[0], ins[1])
            elif op == "OP_OUTPUT":
                step = (_OUTPUT, None, ins[0], out[0], out[1])
            elif op == "OP_CONST":
                step = (_CONST, function.instruction_constant(k), out[0], 0, 0)
            elif op in _UNARY:
                step = (_ONE, _UNARY[op], out[0], ins[0], 0)
                floats.append((_ONE, _UNARY_FLOAT[op]) + step[2:])
            elif op in _BINARY:
                step = (_TWO, _BINARY[op], out[0], ins[0], ins[1])
                floats.append((_TWO, _BINARY_FLOAT[op]) + step[2:])
            else:
                raise ParameterError(f"{function.name()}: the CasADi operation {op} has no NumPy form here")
            program.append(step)
            if step[0] not in (_ONE, _TWO):
                floats.append(step)
        self._program, self._floats = program, floats
        self._work = function.sz_w()

    def __call__(self, *args) -> list:
        cols = [np.asarray(a, dtype=float) for a in args]
        n = cols[0].shape[0] if cols else 0
        cols = [np.ascontiguousarray(c.reshape(n, -1).T) for c in cols]
        for i, c in enumerate(cols):
            if c.shape[0] != self.function.nnz_in(i):
                raise ParameterError(f"{self.function.name()}: input {self.function.name_in(i)} expects "
                                     f"{self.function.nnz_in(i)} numbers per point, got {c.shape[0]}")
        outs = [np.zeros((size, n)) for size in self._sizes]
        if n <= FEW_POINTS and self._run_floats(cols, n, outs):
            return [out.T for out in outs]
        w = [None] * self._work
        with np.errstate(all="ignore"):  # as in C: an overflow on a branch not taken is no error
            for lo in range(0, n, CHUNK):
                _execute(self._program, w, cols, outs, slice(lo, min(n, lo + CHUNK)))
        return [out.T for out in outs]

    def _run_floats(self, cols, n, outs) -> bool:
        """The program on Python floats, point by point, into ``outs``; ``False`` where Python raises."""
        w, floats = [0.0] * self._work, [c.tolist() for c in cols]
        try:
            for p in range(n):
                _execute(self._floats, w, floats, outs, p)
        except (ArithmeticError, ValueError):
            return False
        return True


def _execute(program, w, inputs, outputs, where):
    """Run ``program`` on the work list ``w`` at the points ``where`` (an index or a slice) of each input row."""
    for kind, fn, o, a, b in program:
        if kind == _TWO:
            w[o] = fn(w[a], w[b])
        elif kind == _ONE:
            w[o] = fn(w[a])
        elif kind == _INPUT:
            w[o] = inputs[a][b][where]
        elif kind == _CONST:
            w[o] = fn
        else:
            outputs[a][b][where] = w[o]


def _named(name, inputs, names, output):
    return ca.Function(name, inputs, [ca.densify(ca.vec(output))], names, ["jet"])


class ClosedForm:
    """A jet that is one expression of the time: the function ``name(t) -> jet`` (``size`` numbers).

    ``expression(t)`` builds it from a CasADi SX scalar ``t``.
    """

    def __init__(self, name: str, expression, size: int):
        t = ca.SX.sym("t")
        self.function = _named(name, [t], ["t"], expression(t))
        if self.function.nnz_out(0) != size:
            raise ParameterError(f"{name}: the jet has {self.function.nnz_out(0)} entries, expected {size}")
        self._numpy = NumpyFunction(self.function)

    def numpy(self, t: np.ndarray) -> np.ndarray:
        """The jet at the 1-D array of times ``t``: ``(N, size)``."""
        return self._numpy(t)[0]

    def casadi(self, t):
        """The jet at the CasADi scalar ``t``: a ``(size, 1)`` expression."""
        return self.function(t)


def masks(t, starts):
    """CasADi 0/1 indicators of the piece ``i`` with ``starts[i] <= t < starts[i+1]`` (first/last piece beyond).

    Exactly one is 1, so ``sum(mask_i * number_i)`` selects one piece's number
    without rounding: the same number :func:`numpy.searchsorted` picks.
    """
    n = len(starts)
    if n == 1:
        return [1]
    steps = [t >= starts[i] for i in range(1, n)]
    return [1 - steps[0]] + [steps[i - 1] - steps[i] for i in range(1, n - 1)] + [steps[-1]]


def periodic_clock(origin: float, period: float):
    """``t -> origin + ((t - origin) mod period)`` on CasADi expressions: where in its period ``t`` falls."""
    def clock(t):
        u = t - origin
        return origin + (u - period * ca.floor(u / period))
    return clock


class Pieces:
    """A jet written once for every piece: ``name(t, piece) -> jet``, ``piece`` the numbers of the piece holding ``t``.

    Piece ``i`` holds ``starts[i] <= t < starts[i + 1]`` (the first one also before, the
    last one also after); ``rows[i]`` are its numbers. ``expression(t, row)`` builds the jet
    from CasADi SX ``t`` and ``row``. ``clock`` (a CasADi expression of ``t``, e.g.
    :func:`periodic_clock`), when given, maps the time first: the function ``name_clock(t) ->
    t_clock``, and the pieces are looked up and evaluated at its value.
    """

    def __init__(self, name: str, starts, rows, expression, clock=None):
        self.starts = np.asarray(starts, dtype=float)
        self.rows = np.asarray(rows, dtype=float)
        t, row = ca.SX.sym("t"), ca.SX.sym("piece", self.rows.shape[1])
        self.function = _named(f"{name}_piece", [t, row], ["t", "piece"], expression(t, row))
        self._numpy = NumpyFunction(self.function)
        self.clock = None
        if clock is not None:
            self.clock = ca.Function(f"{name}_clock", [t], [clock(t)], ["t"], ["t_clock"])
            self._numpy_clock = NumpyFunction(self.clock)

    def numpy(self, t: np.ndarray) -> np.ndarray:
        """The jet at the 1-D array of times ``t``: ``(N, size)``."""
        if self.clock is not None:
            t = self._numpy_clock(t)[0][:, 0]
        return self._numpy(t, self.rows[np.searchsorted(self.starts[1:], t, side="right")])[0]

    def casadi(self, t):
        """The jet at the CasADi scalar ``t``, the piece selected by masks: a column expression."""
        if self.clock is not None:
            t = self.clock(t)
        which = masks(t, self.starts)
        row = [sum(m * self.rows[i, j] for i, m in enumerate(which)) for j in range(self.rows.shape[1])]
        return self.function(t, ca.vertcat(*row))


class Retimed:
    """``y(t) = gamma(s(t))``: a path's jet (``path``, at ``s``) composed with a timing's (``timing``, at ``t``).

    The composition (Faa di Bruno, :func:`~flatdesign.simulation.references.piecewise.compose_jets`)
    is the function ``name(timing_jet, path_jet) -> jet``; ``timing`` and ``path`` are sources of
    this module, of ``order + 1`` and ``(order + 1) dim`` numbers.
    """

    def __init__(self, name: str, timing, path, order: int, dim: int, compose):
        self.timing, self.path = timing, path
        s, g = ca.SX.sym("timing_jet", order + 1), ca.SX.sym("path_jet", (order + 1) * dim)
        y = compose([g[m * dim:(m + 1) * dim] for m in range(order + 1)], [s[j] for j in range(order + 1)])
        self.function = _named(name, [s, g], ["timing_jet", "path_jet"], ca.vertcat(*y))
        self._numpy = NumpyFunction(self.function)

    def numpy(self, t: np.ndarray) -> np.ndarray:
        """The jet at the 1-D array of times ``t``: ``(N, (order + 1) dim)``."""
        s = self.timing.numpy(t)
        return self._numpy(s, self.path.numpy(s[:, 0]))[0]

    def casadi(self, t):
        """The jet at the CasADi scalar ``t``: a column expression."""
        s = self.timing.casadi(t)
        return self.function(s, self.path.casadi(s[0]))
