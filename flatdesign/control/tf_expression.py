"""Safe parser for transfer functions typed as text, e.g. ``"-(2 + 2*s)"``.

The text is parsed with :func:`ast.parse` (``mode='eval'``) and the tree is
walked against a whitelist: int/float literals, the name ``s``, binary
``+ - * / **`` (exponent: a non-negative integer literal at most
:data:`MAX_EXPONENT`), unary ``+``/``-`` and parentheses. Nothing is ever
evaluated by Python (no ``eval``, ``sympify`` or ``parse_expr``): the tree is
folded into an exact rational function of ``sympy.Poly`` over ``QQ``.
Literals are exact: ``0.1`` is ``1/10`` (read from the typed digits, not the
float nearest to it), and ``2501/100`` stays that rational, so the certifier
decides on the numbers typed (see
:func:`flatdesign.control.outer_loop.exact_polynomials`). Length, nesting
depth, degree, exponents and coefficient size are capped so hostile input is
rejected quickly.

Sums are put over the least common denominator (``1/s + 1/s`` is ``2/s``);
products and quotients keep every factor as written, so a cancellation typed
by the user, such as ``(s - 1)/(s - 1)``, stays visible to the certifier.
"""

from __future__ import annotations

import ast
import math
import re
from fractions import Fraction

import sympy

from flatdesign.control.outer_loop import MAX_COEFFICIENT_BITS, make_outer_loop
from flatdesign.control.outer_loop import MAX_DEGREE as _LOOP_MAX_DEGREE
from flatdesign.control.polynomials import fractions_of, qq_poly
from flatdesign.errors import ExpressionParseError, ParameterTypeError, describe

__all__ = ["exact_decimal", "parse_transfer_function", "parse_polynomials",
           "MAX_LENGTH", "MAX_DEPTH", "MAX_EXPONENT", "MAX_DEGREE", "MAX_DECIMAL_EXPONENT"]

MAX_LENGTH = 500
MAX_DEPTH = 50  # parentheses nesting
MAX_TREE_DEPTH = 300  # syntax-tree depth (long sums nest without parentheses)
MAX_EXPONENT = 12
MAX_DEGREE = _LOOP_MAX_DEGREE  # of every intermediate polynomial, as for G itself
MAX_BITS = MAX_COEFFICIENT_BITS  # per numerator/denominator of a coefficient
MAX_DECIMAL_EXPONENT = 1000  # |exponent| of a decimal literal, so 10**exponent stays cheap

_S = sympy.Symbol("s")


class _Reject(Exception):
    def __init__(self, message, node=None):
        col = getattr(node, "col_offset", None)
        super().__init__(message + (f" (at column {col + 1})" if col is not None else ""))


def _poly(coeffs):
    """``sympy.Poly`` over QQ in ``s`` from Fractions, highest power first."""
    return qq_poly(coeffs, _S)


_ONE = _poly([1])


def _check(p):
    """Cap the degree and the coefficient size of a product or sum."""
    if p.degree() > MAX_DEGREE:
        raise _Reject(f"polynomial degree exceeds {MAX_DEGREE}")
    for c in p.rep.to_list():
        if max(int(c.numerator).bit_length(), int(c.denominator).bit_length()) > MAX_BITS:
            raise _Reject("a coefficient is too large or too finely specified")
    return p


def _mul(p, q):
    if p.degree() + q.degree() > MAX_DEGREE:  # checked before multiplying
        raise _Reject(f"polynomial degree exceeds {MAX_DEGREE}")
    return _check(p * q)


class _Rational:
    """Exact rational function ``num/den`` of ``sympy.Poly`` over QQ (``den`` never zero)."""

    __slots__ = ("num", "den")

    def __init__(self, num, den=None):
        self.num = num
        self.den = _ONE if den is None or num.is_zero else den

    def __add__(self, other):
        # Over the least common denominator, so 1/s + 1/s is 2/s.
        g = self.den.gcd(other.den)
        a = other.den.exquo(g)
        b = self.den.exquo(g)
        return _Rational(_check(_mul(self.num, a) + _mul(other.num, b)), _mul(self.den, a))

    def __neg__(self):
        return _Rational(-self.num, self.den)

    def __mul__(self, other):
        # Products keep every factor as written: a typed cancellation stays visible.
        return _Rational(_mul(self.num, other.num), _mul(self.den, other.den))

    def __truediv__(self, other):
        if other.num.is_zero:
            raise _Reject("division by zero")
        if other.num.degree() == 0:  # dividing by a constant only rescales
            return _Rational(_check(self.num.quo_ground(other.num.LC())), _mul(self.den, other.den))
        return _Rational(_mul(self.num, other.den), _mul(self.den, other.num))

    def power(self, n):
        degree = max(self.num.degree(), self.den.degree())
        if degree * n > MAX_DEGREE:
            raise _Reject(f"polynomial degree exceeds {MAX_DEGREE}")
        out = _Rational(_ONE)
        for _ in range(n):  # n <= MAX_EXPONENT; _mul checks size at each step
            out = out * self
        return out


# A decimal literal as typed: digits with optional fraction and exponent (underscores removed).
_DECIMAL = r"(?P<int>[0-9]*)(?:\.(?P<frac>[0-9]*))?(?:[eE](?P<exp>[+-]?[0-9]+))?"


def exact_decimal(text):
    """The exact rational value of a decimal literal such as ``"0.1"`` or ``"2.5e-3"``.

    ``"0.1"`` is ``1/10``, not the float nearest to it. The exponent is
    capped at :data:`MAX_DECIMAL_EXPONENT`, so the value stays small to build.

    Parameters
    ----------
    text : str
        ASCII digits with an optional fraction and exponent (and ``_``
        separators, as in Python literals); no sign.

    Returns
    -------
    fractions.Fraction

    Raises
    ------
    ExpressionParseError
        Not a decimal literal, or an exponent beyond the cap.

    Examples
    --------
    >>> exact_decimal("0.1"), exact_decimal("2_500e-2"), exact_decimal("1.")
    (Fraction(1, 10), Fraction(25, 1), Fraction(1, 1))
    """
    body = text.replace("_", "") if isinstance(text, str) else ""
    match = re.fullmatch(_DECIMAL, body) if body.isascii() else None
    if match is None or not (match["int"] or match["frac"]):
        raise ExpressionParseError(f"expected a decimal number, got {describe(text)}")
    digits = (match["int"] or "") + (match["frac"] or "")
    exponent = int(match["exp"] or "0") - len(match["frac"] or "")
    if abs(exponent) > MAX_DECIMAL_EXPONENT or len(digits) > MAX_LENGTH:
        raise ExpressionParseError(f"number {describe(text)} is too large or too finely specified")
    mantissa = int(digits)
    return Fraction(mantissa * 10**exponent) if exponent >= 0 else Fraction(mantissa, 10**-exponent)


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


def _literal(node, source):
    """Exact value of a number literal: ints as they are, floats from their typed digits."""
    value = node.value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _Reject(f"only real number literals are allowed, got {describe(value)}", node)
    if isinstance(value, int):
        return Fraction(value)
    if not math.isfinite(value):
        raise _Reject(f"number literal: expected a finite number (within the float range), got {value!r}", node)
    text = ast.get_source_segment(source, node) or ""
    try:
        return exact_decimal(text)
    except ExpressionParseError as exc:
        raise _Reject(str(exc), node) from None


def _fold(node, source, depth=0):
    if depth > MAX_TREE_DEPTH:
        raise _Reject(f"expression nests deeper than {MAX_TREE_DEPTH} levels")
    if isinstance(node, ast.Constant):
        return _Rational(_check(_poly([_literal(node, source)])))
    if isinstance(node, ast.Name):
        if node.id != "s":
            raise _Reject(f"unknown name {node.id[:20]!r}; the only variable allowed is 's'", node)
        return _Rational(_poly([1, 0]))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        operand = _fold(node.operand, source, depth + 1)
        return -operand if isinstance(node.op, ast.USub) else operand
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        if isinstance(node.op, ast.Pow):
            n = node.right
            if not (isinstance(n, ast.Constant) and type(n.value) is int and 0 <= n.value <= MAX_EXPONENT):
                got = ast.get_source_segment(source, n) or type(n).__name__
                raise _Reject(f"exponent: expected an integer literal between 0 and {MAX_EXPONENT}, "
                              f"got {got[:40]!r}", node.right)
            return _fold(node.left, source, depth + 1).power(n.value)
        left, right = _fold(node.left, source, depth + 1), _fold(node.right, source, depth + 1)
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
    >>> parse_polynomials("-(2501/100 + 0.2*s)")[0]
    [Fraction(-1, 5), Fraction(-2501, 100)]
    """
    if not isinstance(text, str):
        raise ParameterTypeError(f"transfer-function expression: expected a str, got {describe(text)}")
    if len(text) > MAX_LENGTH:
        raise ExpressionParseError(
            f"transfer-function expression: expected at most {MAX_LENGTH} characters, got {len(text)}")
    if not text.strip():
        raise ExpressionParseError("transfer-function expression is empty")
    # Checked before ast.parse so deeply nested input never reaches the parser.
    if _paren_depth(text) > MAX_DEPTH:
        raise ExpressionParseError(
            f"transfer-function expression nests parentheses deeper than {MAX_DEPTH}")
    source = text.strip()
    try:
        tree = ast.parse(source, mode="eval")
    except (SyntaxError, ValueError, MemoryError, RecursionError) as exc:
        detail = getattr(exc, "msg", None) or str(exc) or type(exc).__name__
        raise ExpressionParseError(f"cannot parse transfer-function expression {describe(text)}: {detail}") from None
    try:
        value = _fold(tree.body, source)
    except _Reject as exc:
        raise ExpressionParseError(f"rejected transfer-function expression {describe(text)}: {exc}") from None
    return fractions_of(value.num), fractions_of(value.den)


def parse_transfer_function(text, order=2):
    """Parse a user-typed transfer function in ``s`` into a TransferFunction.

    The exact coefficients are kept on the result for the certifier (see
    :func:`flatdesign.control.outer_loop.exact_polynomials`).

    Parameters
    ----------
    text : str
        Expression such as ``"-(2 + 2*s)"`` or ``"-(3 + 1/s + 3*s)"``.
    order : int
        Relative degree ``r`` of the channel: ``G`` may be improper by up to
        ``r - 1`` degrees.

    Returns
    -------
    control.TransferFunction
        Validated outer loop.

    Raises
    ------
    ExpressionParseError
        Disallowed syntax, names, exponents, sizes or division by zero.
    TransferFunctionError
        The result is not a valid outer loop of that order (e.g. ``s**2`` for order 2).

    Examples
    --------
    >>> G = parse_transfer_function("-(2 + 2*s)")
    >>> G.num[0][0].tolist(), G.den[0][0].tolist()
    ([-2.0, -2.0], [1.0])
    >>> parse_transfer_function("-(8 + 12*s + 6*s**2)", order=3).num[0][0].tolist()
    [-6.0, -12.0, -8.0]
    """
    num, den = parse_polynomials(text)
    try:
        for c in num + den:
            float(c)
    except OverflowError:
        raise ExpressionParseError(
            f"a coefficient of {describe(text)} is too large for a float") from None
    return make_outer_loop(num, den, order=order)
