"""Translate SymPy expressions into named CasADi functions.

This is the only road from the symbolic derivation to numbers and C code, so
no formula is ever written twice. The translation walks the SymPy tree and
maps each node to the CasADi operation of the same meaning; an unsupported
node raises instead of being approximated.

``Piecewise`` becomes CasADi ``if_else``, which evaluates *both* branches:
callers that export C must keep every branch finite (guard denominators),
which is why the inner loop's zero-speed guard acts on ``u`` before ``rho``.
For the same reason ``sinc(a)`` becomes ``sin(b) / b`` with ``b = a`` except
at ``a = 0`` (then ``b = 1`` and the result 1): no branch divides by zero,
and ``sin(a) / a`` keeps full relative precision for every other ``a``.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import sympy as sp

from flatdesign.errors import PlantTypeError

_UNARY = {
    sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.exp: ca.exp, sp.log: ca.log,
    sp.asin: ca.asin, sp.acos: ca.acos, sp.atan: ca.atan, sp.sinh: ca.sinh, sp.cosh: ca.cosh,
    sp.tanh: ca.tanh, sp.Abs: ca.fabs, sp.sign: ca.sign,
}


def _relational(node, conv):
    lhs, rhs = conv(node.lhs), conv(node.rhs)
    op = node.rel_op
    if op == ">":
        return lhs > rhs
    if op == ">=":
        return lhs >= rhs
    if op == "<":
        return lhs < rhs
    if op == "<=":
        return lhs <= rhs
    if op == "==":
        return lhs == rhs
    if op == "!=":
        return lhs != rhs
    raise NotImplementedError(f"relational {op!r}")


def sympy_to_casadi(expr, mapping: dict):
    """Translate one SymPy expression, with ``mapping`` from SymPy symbols to CasADi SX/MX."""
    cache: dict = {}

    def conv(node):
        if node in cache:
            return cache[node]
        out = _conv(node)
        cache[node] = out
        return out

    def _conv(node):
        if isinstance(node, sp.Symbol):
            if node not in mapping:
                raise KeyError(f"symbol {node} has no CasADi counterpart")
            return mapping[node]
        if node is sp.true:
            return ca.DM(1)
        if node is sp.false:
            return ca.DM(0)
        if node.is_Number or isinstance(node, sp.NumberSymbol):
            return float(node)
        if isinstance(node, sp.Add):
            terms = [conv(a) for a in node.args]
            total = terms[0]
            for t in terms[1:]:
                total = total + t
            return total
        if isinstance(node, sp.Mul):
            factors = [conv(a) for a in node.args]
            prod = factors[0]
            for f in factors[1:]:
                prod = prod * f
            return prod
        if isinstance(node, sp.Pow):
            base, exp = node.args
            b = conv(base)
            if exp == sp.Rational(1, 2):
                return ca.sqrt(b)
            if exp == sp.Rational(-1, 2):
                return 1 / ca.sqrt(b)
            if exp.is_Integer:
                n = int(exp)
                if n == -1:
                    return 1 / b
                if n >= 0:
                    return ca.constpow(b, n)
                return 1 / ca.constpow(b, -n)
            if exp.is_Rational and exp.q == 2:
                return ca.constpow(ca.sqrt(b), int(exp.p))
            return ca.power(b, conv(exp))
        if isinstance(node, sp.atan2):
            return ca.atan2(conv(node.args[0]), conv(node.args[1]))
        if isinstance(node, (sp.Max, sp.Min)):
            fn = ca.fmax if isinstance(node, sp.Max) else ca.fmin
            args = [conv(a) for a in node.args]
            acc = args[0]
            for a in args[1:]:
                acc = fn(acc, a)
            return acc
        if isinstance(node, sp.Piecewise):
            # Build from the last branch backwards; SymPy's last branch is the default.
            result = None
            for value, cond in reversed(node.args):
                val = conv(value)
                if result is None:
                    if cond is not sp.true:
                        raise NotImplementedError("Piecewise without a default branch")
                    result = val
                else:
                    result = ca.if_else(conv(cond), val, result)
            return result
        if isinstance(node, sp.core.relational.Relational):
            return _relational(node, conv)
        if isinstance(node, sp.And):
            args = [conv(a) for a in node.args]
            acc = args[0]
            for a in args[1:]:
                acc = ca.logic_and(acc, a)
            return acc
        if isinstance(node, sp.Or):
            args = [conv(a) for a in node.args]
            acc = args[0]
            for a in args[1:]:
                acc = ca.logic_or(acc, a)
            return acc
        if isinstance(node, sp.sinc):
            a = conv(node.args[0])
            at_zero = a == 0
            safe = ca.if_else(at_zero, 1.0, a)
            return ca.if_else(at_zero, 1.0, ca.sin(safe) / safe)
        for sym_fn, ca_fn in _UNARY.items():
            if isinstance(node, sym_fn):
                return ca_fn(conv(node.args[0]))
        raise NotImplementedError(f"no CasADi translation for SymPy node {type(node).__name__}: {node}")

    if isinstance(expr, str):
        # Never sympify text: that would execute it.
        raise PlantTypeError(f"expr: expected a SymPy expression or a number, got the string {expr!r}")
    return conv(sp.sympify(expr))


def make_function(name: str, inputs: Sequence[tuple[str, Sequence[sp.Symbol]]],
                  outputs: Sequence[tuple[str, Sequence[sp.Expr]]], sx: bool = True) -> ca.Function:
    """Build a named :class:`casadi.Function` from SymPy expressions.

    Parameters
    ----------
    name : str
        Function name (also the C symbol name when generated).
    inputs : sequence of (name, symbols)
        Each input is a column vector of the listed SymPy symbols.
    outputs : sequence of (name, expressions)
        Each output is a column vector of the listed expressions.

    Examples
    --------
    >>> import sympy as sp
    >>> x, y = sp.symbols("x y")
    >>> f = make_function("f", [("x", [x]), ("y", [y])], [("z", [sp.sin(x) * y])])
    >>> float(f(0.5, 2.0))  # doctest: +ELLIPSIS
    0.958851...
    """
    Sym = ca.SX if sx else ca.MX
    mapping, ca_inputs = {}, []
    for in_name, symbols in inputs:
        vec = Sym.sym(in_name, len(symbols))
        ca_inputs.append(vec)
        for i, s in enumerate(symbols):
            mapping[s] = vec[i]
    ca_outputs = []
    for _, exprs in outputs:
        ca_outputs.append(ca.vertcat(*[sympy_to_casadi(e, mapping) for e in exprs]))
    return ca.Function(name, ca_inputs, ca_outputs,
                       [n for n, _ in inputs], [n for n, _ in outputs])
