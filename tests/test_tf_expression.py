"""Safe parsing of user-typed transfer functions."""

import ast
import inspect
import time
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

import flatdesign.control.tf_expression as tfx
from flatdesign.control.tf_expression import parse_polynomials, parse_transfer_function
from flatdesign.errors import ExpressionParseError, ParameterError, ParameterTypeError, TransferFunctionError

FAST_S = 0.1  # hostile input must be rejected well within this


@pytest.mark.parametrize("text, num, den", [
    ("-(2 + 2*s)", [-2.0, -2.0], [1.0]),
    ("-(3 + 1/s + 3*s)", [-3.0, -3.0, -1.0], [1.0, 0.0]),
    ("-(kp)".replace("kp", "4.5"), [-4.5], [1.0]),
    ("(s + 1)/(s**2 + 2*s + 5)", [1.0, 1.0], [1.0, 2.0, 5.0]),
    ("1/(s+1) + 1/(s+2)", [2.0, 3.0], [1.0, 3.0, 2.0]),
    ("1/s + 1/s", [2.0], [1.0, 0.0]),
    ("-(s + 1)**2 / (s + 4)", [-1.0, -2.0, -1.0], [1.0, 4.0]),
    ("+s - -s", [2.0, 0.0], [1.0]),
    ("s/2", [0.5, 0.0], [1.0]),
    ("1e-3*s + 2_000", [1e-3, 2000.0], [1.0]),
    ("s - s", [0.0], [1.0]),
    ("(s - 1)/(s - 1)", [1.0, -1.0], [1.0, -1.0]),  # typed cancellation is kept
])
def test_parses_expected_polynomials(text, num, den):
    G = parse_transfer_function(text)
    assert_allclose(G.num[0][0], num, rtol=1e-15)
    assert_allclose(G.den[0][0], den, rtol=1e-15)


def test_arithmetic_is_exact():
    num, den = parse_polynomials("s/3 + s/3 + s/3")
    assert num == [Fraction(1), Fraction(0)] and den == [Fraction(1)]
    num, _ = parse_polynomials("0.1 + 0.2")
    assert num == [Fraction(3, 10)]  # decimal literals as typed: 1/10 + 2/10, not the binary floats


@pytest.mark.parametrize("text, value", [
    ("0.1", Fraction(1, 10)), ("2501/100", Fraction(2501, 100)), ("1e-3", Fraction(1, 1000)),
    ("2_500.5e-2", Fraction(50010, 2000)), (".5", Fraction(1, 2)), ("5.", Fraction(5)), ("1E2", Fraction(100)),
    ("0x10", Fraction(16)), ("1e-400 * 1e300 * 1e100", Fraction(1)), ("3.14159265358979323846264338327950288",
                                                                     Fraction(314159265358979323846264338327950288,
                                                                              10**35)),
])
def test_literals_are_exact(text, value):
    num, den = parse_polynomials(text)
    assert num == [value] and den == [1]


def test_exact_coefficients_reach_the_certifier():
    from flatdesign.control.certification import certify
    from flatdesign.control.outer_loop import exact_polynomials

    G = parse_transfer_function("-(2501/100 + s/5)")
    assert exact_polynomials(G)[0] == [Fraction(-1, 5), Fraction(-2501, 100)]
    cert = certify(G)  # minimum exactly 1: fails (the float 25.01 would not decide this G)
    assert cert.criterion2_min == 1.0 and not cert.criterion2
    assert not certify(parse_transfer_function("-(25.01 + 0.2*s)")).criterion2


@pytest.mark.parametrize("order, ok", [(1, False), (2, False), (3, True), (4, True)])
def test_order_sets_the_allowed_improperness(order, ok):
    text = "-(8 + 12*s + 6*s**2)"
    if ok:
        assert parse_transfer_function(text, order=order).num[0][0].tolist() == [-6.0, -12.0, -8.0]
    else:
        with pytest.raises(TransferFunctionError, match=f"order {order}"):
            parse_transfer_function(text, order=order)


@pytest.mark.parametrize("text", ["1e-99999999999", "1e99999999999", "1" + "0" * 300 + "e-1000000"])
def test_huge_exponents_are_rejected_without_building_them(text):
    start = time.perf_counter()
    with pytest.raises(ExpressionParseError, match="too large or too finely specified|finite"):
        parse_transfer_function(text)
    assert time.perf_counter() - start < FAST_S


def test_float_underflow_is_rejected():
    with pytest.raises(ParameterError, match="underflow"):
        parse_transfer_function("1e-400*s + 1")


coefficient = st.floats(-1e3, 1e3, allow_nan=False).filter(lambda v: abs(v) >= 1e-3)


@settings(max_examples=50, deadline=None)
@given(st.lists(coefficient, min_size=1, max_size=5), st.lists(coefficient, min_size=1, max_size=5))
def test_roundtrip_of_written_polynomials(num, den):
    num = num[: len(den) + 1]

    def text(coeffs):
        n = len(coeffs) - 1
        return " + ".join(f"({c!r})*s**{n - i}" for i, c in enumerate(coeffs))

    G = parse_transfer_function(f"({text(num)}) / ({text(den)})")
    points = np.array([0.5j, 1.0 + 1.0j, 3.0j])
    assert_allclose(G(points), np.polyval(num, points) / np.polyval(den, points), rtol=1e-12)
    if len(den) > 1:  # a polynomial denominator is kept exactly as written
        assert G.den[0][0].tolist() == den and G.num[0][0].tolist() == num


@pytest.mark.parametrize("text, match", [
    ("__import__('os')", "function calls"),
    ("__import__('os').system('echo hacked')", "function calls"),
    ("s.__class__", "attribute"),
    ("().__class__.__bases__[0]", "subscripts"),
    ("(lambda: 0)()", "function calls"),
    ("lambda s: s", "lambda"),
    ("x + 1", "unknown name 'x'"),
    ("os", "unknown name 'os'"),
    ("S + 1", "unknown name 'S'"),
    ("s**99999999", "exponent: expected an integer literal"),
    ("9**9**9", "exponent: expected an integer literal"),
    ("s**-1", "exponent: expected an integer literal"),
    ("s**0.5", "exponent: expected an integer literal"),
    ("s**13", "exponent: expected an integer literal"),
    ("s**True", "exponent: expected an integer literal"),
    ("(s**12)**12", "degree"),
    ("(s + 1)**11 * (s + 1)**11", "degree exceeds 20"),
    ("(1e300)**12", "too large"),
    ("((1e300**12)**12)**12", "too large"),
    ("(" * 60 + "s" + ")" * 60, "nests parentheses"),
    ("-" * 450 + "s", "nests deeper"),
    ("s + " * 200 + "s", "at most 500"),
    ("1j", "real number"),
    ("'s'", "real number"),
    ("True", "real number"),
    ("1e999", "finite"),
    ("1/(s - s)", "division by zero"),
    ("1/0", "division by zero"),
    ("s if s else 1", "conditional"),
    ("[s]", "List"),
    ("s == 1", "comparison"),
    ("s % 2", "operator Mod"),
    ("s @ s", "operator MatMult"),
    ("(s := 1)", "assignment"),
    ("s; import os", "cannot parse"),
    ("-(2 + 2*s", "cannot parse"),
    ("s\x00", "cannot parse"),
    ("", "empty"),
    ("   ", "empty"),
])
def test_rejects_hostile_or_invalid_input_quickly(text, match):
    start = time.perf_counter()
    with pytest.raises(ExpressionParseError, match=match):
        parse_transfer_function(text)
    assert time.perf_counter() - start < FAST_S


def test_huge_integer_literal_is_rejected_cleanly():
    with pytest.raises(ExpressionParseError, match="too large for a float"):
        parse_transfer_function("1" * 400)


def test_second_derivative_rejected_as_transfer_function_error():
    with pytest.raises(TransferFunctionError, match="second derivative"):
        parse_transfer_function("s**2 + 1")


def test_non_string_rejected():
    with pytest.raises(ParameterTypeError, match="expected a str"):
        parse_transfer_function(b"s")


def test_errors_are_value_errors():
    with pytest.raises(ValueError):
        parse_transfer_function("os.system")


def test_module_never_calls_eval_like_functions():
    tree = ast.parse(inspect.getsource(tfx))
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    names |= {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    assert not names & {"eval", "exec", "compile", "sympify", "parse_expr", "__import__"}


def test_deepest_allowed_nesting_parses():
    text = "(" * tfx.MAX_DEPTH + "s + 1" + ")" * tfx.MAX_DEPTH
    assert np.array_equal(parse_transfer_function(text).num[0][0], [1.0, 1.0])
