"""Safe parser for transfer functions typed as text, e.g. ``"-(2 + 2*s)"``.

The text is parsed with :func:`ast.parse` (``mode='eval'``) and the tree is
walked against a whitelist: int/float literals, the name ``s``, binary
``+ - * / **`` (exponent: a non-negative integer literal at most
:data:`MAX_EXPONENT`), unary ``+``/``-`` and parentheses. Nothing is ever
evaluated by Python (no ``eval``, ``sympify`` or ``parse_expr``): the tree is
folded into an exact rational function with :class:`fractions.Fraction`
coefficients. Length, nesting depth, degree and coefficient size are capped
so hostile input is rejected quickly.

Sums are put over the least common denominator (``1/s + 1/s`` is ``2/s``);
products and quotients keep every factor as written, so a cancellation typed
by the user, such as ``(s - 1)/(s - 1)``, stays visible to the certifier.
"""

from __future__ import annotations

import ast
import math
from fractions import Fraction

from flatdesign.errors import ExpressionParseError, ParameterTypeError, describe
from flatdesign.control.outer_loop import make_outer_loop

__all__ = ["parse_transfer_function", "parse_polynomials",
           "MAX_LENGTH", "MAX_DEPTH", "MAX_EXPONENT", "MAX_DEGREE"]

MAX_LENGTH = 500
MAX_DEPTH = 50  # parentheses nesting
MAX_TREE_DEPTH = 300  # syntax-tree depth (long sums nest without parentheses)
MAX_EXPONENT = 12
MAX_DEGREE = 16
MAX_BITS = 4096  # per numerator/denominator of a coefficient

_ZERO, _ONE = Fraction(0), Fraction(1)


class _Reject(Exception):
    def __init__(self, message, node=None):
        col = getattr(node, "col_offset", None)
        super().__init__(message + (f" (at column {col + 1})" if col is not None else ""))


# Polynomials are lists of Fractions, lowest power first, no trailing zeros
# (the zero polynomial is []).
def _trim(p):
    while p and p[-1] == 0:
        p.pop()
    return p


def _deg(p):
    return len(p) - 1


def _add(p, q):
    out = [_ZERO] * max(len(p), len(q))
    for i, v in enumerate(p):
        out[i] += v
    for i, v in enumerate(q):
        out[i] += v
    return _trim(out)


def _scale(p, c):
    return _trim([v * c for v in p])


def _mul(p, q):
    if not p or not q:
        return []
    if _deg(p) + _deg(q) > MAX_DEGREE:
        raise _Reject(f"polynomial degree exceeds {MAX_DEGREE}")
    out = [_ZERO] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            out[i + j] += a * b
    return _check_bits(_trim(out))


def _divmod(p, q):
    """Polynomial division ``p = quot*q + rem`` over QQ (``q != 0``)."""
    rem = list(p)
    quot = [_ZERO] * max(len(p) - len(q) + 1, 0)
    while rem and len(rem) >= len(q):
        k = len(rem) - len(q)
        c = rem[-1] / q[-1]
        quot[k] = c
        for j, v in enumerate(q):
            rem[k + j] -= c * v
        rem.pop()  # leading term is now exactly zero
        _trim(rem)
    return _trim(quot), rem


def _gcd(p, q):
    """Monic gcd over QQ (Euclid; degrees are capped, so this stays cheap)."""
    while q:
        p, q = q, _divmod(p, q)[1]
    return _scale(p, 1 / p[-1])


def _check_bits(p):
    for v in p:
        if max(v.numerator.bit_length(), v.denominator.bit_length()) > MAX_BITS:
            raise _Reject("a coefficient is too large or too finely specified")
    return p


class _Rational:
    """Exact rational function ``num/den`` (``den`` never zero)."""

    __slots__ = ("num", "den")

    def __init__(self, num, den=None):
        self.num = num
        self.den = den if den is not None else [_ONE]
        if not self.num:
            self.den = [_ONE]

    def __add__(self, other):
        g = _gcd(self.den, other.den)
        a = _divmod(other.den, g)[0]  # other.den / g, exact
        b = _divmod(self.den, g)[0]
        num = _add(_mul(self.num, a), _mul(other.num, b))
        return _Rational(num, _mul(self.den, a))

    def __neg__(self):
        return _Rational(_scale(self.num, -1), self.den)

    def __mul__(self, other):
        return _Rational(_mul(self.num, other.num), _mul(self.den, other.den))

    def __truediv__(self, other):
        if not other.num:
            raise _Reject("division by zero")
        if _deg(other.num) == 0:  # dividing by a constant only rescales
            return _Rational(_check_bits(_scale(self.num, 1 / other.num[0])),
                             _mul(self.den, other.den))
        return _Rational(_mul(self.num, other.den), _mul(self.den, other.num))

    def power(self, n):
        degree = max(_deg(self.num), _deg(self.den))
        if degree * n > MAX_DEGREE:
            raise _Reject(f"polynomial degree exceeds {MAX_DEGREE}")
        out = _Rational([_ONE])
        for _ in range(n):  # n <= MAX_EXPONENT; _mul checks size at each step
            out = out * self
        return out


_BINARY = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_FORBIDDEN = {
    ast.Call: "function calls are not allowed",
    ast.Attribute: "attribute access is not allowed",
    ast.Subscript: "subscripts are not allowed",
    ast.Lambda: "lambda expressions are not allowed",
    ast.Compare: "comparisons are not allowed",
    ast.BoolOp: "boolean operators are not allowed",
    ast.IfExp: "conditional expressions are not allowed",
    ast.NamedExpr: "assignment expressions are not allowed",
}


def _fold(node, depth=0):
    if depth > MAX_TREE_DEPTH:
        raise _Reject(f"expression nests deeper than {MAX_TREE_DEPTH} levels")
    if isinstance(node, ast.Constant):
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _Reject(f"only real number literals are allowed, got {describe(value)}", node)
        if isinstance(value, float) and not math.isfinite(value):
            raise _Reject(f"number literals must be finite, got {value!r}", node)
        return _Rational(_check_bits(_trim([Fraction(value)])))
    if isinstance(node, ast.Name):
        if node.id != "s":
            raise _Reject(f"unknown name {node.id[:20]!r}; the only variable allowed is 's'", node)
        return _Rational([_ZERO, _ONE])
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        operand = _fold(node.operand, depth + 1)
        return -operand if isinstance(node.op, ast.USub) else operand
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        if isinstance(node.op, ast.Pow):
            n = node.right
            if not (isinstance(n, ast.Constant) and type(n.value) is int and 0 <= n.value <= MAX_EXPONENT):
                raise _Reject(
                    f"exponents must be integer literals between 0 and {MAX_EXPONENT}", node.right)
            return _fold(node.left, depth + 1).power(n.value)
        left, right = _fold(node.left, depth + 1), _fold(node.right, depth + 1)
        if isinstance(node.op, ast.Add):
            return left + right
        if isinstance(node.op, ast.Sub):
            return left + (-right)
        if isinstance(node.op, ast.Mult):
            return left * right
        return left / right
    for kind, message in _FORBIDDEN.items():
        if isinstance(node, kind):
            raise _Reject(message, node)
    if isinstance(node, (ast.BinOp, ast.UnaryOp)):
        raise _Reject(f"operator {type(node.op).__name__} is not allowed; use + - * / **", node)
    raise _Reject(f"syntax {type(node).__name__} is not allowed", node)


def _paren_depth(text):
    depth = deepest = 0
    for ch in text:
        if ch in "([{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in ")]}":
            depth -= 1
    return deepest


def parse_polynomials(text):
    """Exact ``(num, den)`` Fraction coefficients of ``text``, highest power first.

    Examples
    --------
    >>> num, den = parse_polynomials("1/s + 1/s")
    >>> [str(c) for c in num], [str(c) for c in den]
    (['2'], ['1', '0'])
    """
    if not isinstance(text, str):
        raise ParameterTypeError(f"transfer-function expression must be a str, got {describe(text)}")
    if len(text) > MAX_LENGTH:
        raise ExpressionParseError(
            f"transfer-function expression must be at most {MAX_LENGTH} characters, got {len(text)}")
    if not text.strip():
        raise ExpressionParseError("transfer-function expression is empty")
    # Checked before ast.parse so deeply nested input never reaches the parser.
    if _paren_depth(text) > MAX_DEPTH:
        raise ExpressionParseError(
            f"transfer-function expression nests parentheses deeper than {MAX_DEPTH}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, MemoryError, RecursionError) as exc:
        detail = getattr(exc, "msg", None) or str(exc) or type(exc).__name__
        raise ExpressionParseError(f"cannot parse transfer-function expression {describe(text)}: {detail}") from None
    try:
        value = _fold(tree.body)
    except _Reject as exc:
        raise ExpressionParseError(f"rejected transfer-function expression {describe(text)}: {exc}") from None
    num = list(reversed(value.num)) or [_ZERO]
    return num, list(reversed(value.den))


def parse_transfer_function(text):
    """Parse a user-typed transfer function in ``s`` into a TransferFunction.

    Parameters
    ----------
    text : str
        Expression such as ``"-(2 + 2*s)"`` or ``"-(3 + 1/s + 3*s)"``.

    Returns
    -------
    control.TransferFunction
        Validated outer loop (improper by at most one degree).

    Raises
    ------
    ExpressionParseError
        Disallowed syntax, names, exponents, sizes or division by zero.
    TransferFunctionError
        The result is not a valid outer loop (e.g. ``s**2``).

    Examples
    --------
    >>> G = parse_transfer_function("-(2 + 2*s)")
    >>> G.num[0][0].tolist(), G.den[0][0].tolist()
    ([-2.0, -2.0], [1.0])
    """
    num, den = parse_polynomials(text)
    try:
        num_f, den_f = [float(c) for c in num], [float(c) for c in den]
    except OverflowError:
        raise ExpressionParseError(
            f"a coefficient of {describe(text)} is too large for a float") from None
    return make_outer_loop(num_f, den_f)
