"""``flatdesign check``: certify an outer loop G of order r against Criteria 1 and 2.

Examples
--------
``flatdesign check --pd 2 2``, ``flatdesign check --json --tf "-(3 + 1/s + 3*s)"``,
``flatdesign check --num -2 -2 --den 1`` (coefficients highest power first),
``flatdesign check --order 3 --poles 2`` (every error pole at -2),
``flatdesign check --order 3 --chain 8 12 6 --ki 1``.
Numbers are read exactly as typed (``0.1`` is 1/10). Exit status: 0 when both
criteria hold, 1 when either fails, 2 on bad input.
"""

from __future__ import annotations

import json
import math

from flatdesign.control.certification import certify, criterion2_expression
from flatdesign.control.outer_loop import MAX_ORDER, chain_loop, make_outer_loop, pole_placement_loop
from flatdesign.control.polynomials import polynomial_text
from flatdesign.control.tf_expression import exact_decimal, parse_transfer_function
from flatdesign.errors import ExpressionParseError, ParameterError

NAME = "check"
HELP = "certify an outer loop G (Criterion 1: stability, Criterion 2: |(iw)^r - G(iw)| > 1)"
#: Longest number accepted on the command line (a float needs at most about 25 characters).
MAX_NUMBER_LENGTH = 200


def add_arguments(parser):
    """Register the options of ``flatdesign check``."""
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--pd", nargs=2, metavar=("KP", "KD"), help="PD loop G = -(KP + KD s)")
    group.add_argument("--pid", nargs=3, metavar=("KP", "KI", "KD"),
                       help="PID loop G = -(KP + KI/s + KD s)")
    group.add_argument("--chain", nargs="+", metavar="K",
                       help="chain loop G = -(K0 + K1 s + ... + K{R-1} s^(R-1)) [- KI/s]: R gains for --order R")
    group.add_argument("--poles", metavar="LAMBDA",
                       help="chain loop with every error pole at -LAMBDA: error polynomial (s + LAMBDA)^R, "
                            "or (s + LAMBDA)^(R+1) with --integral")
    group.add_argument("--num", nargs="+", metavar="C",
                       help="numerator coefficients, highest power first (with --den)")
    group.add_argument("--tf", metavar="EXPR",
                       help='expression in s, e.g. --tf="-(2 + 2*s)" (use = when EXPR starts with -)')
    parser.add_argument("--den", nargs="+", metavar="C",
                        help="denominator coefficients, highest power first (with --num)")
    parser.add_argument("--order", default="2", metavar="R",
                        help=f"relative degree r of the channel, y^(r) = v (1 to {MAX_ORDER}, default 2); "
                             "G may be improper by up to r - 1 degrees")
    parser.add_argument("--ki", metavar="KI", help="integral gain of --chain")
    parser.add_argument("--integral", action="store_true", help="add the integral term to --poles")
    parser.add_argument("--json", action="store_true", help="print the certificate as JSON")


def parse_number(option, text):
    """The exact value (a :class:`~fractions.Fraction`) of a number typed for ``option``.

    Decimal text is read exactly (``0.1`` is 1/10); the value must be finite
    and within the float range. Raises :class:`ParameterError` naming ``option``.

    Examples
    --------
    >>> parse_number("--pd", "2.5"), parse_number("--pd", "-1e-3")
    (Fraction(5, 2), Fraction(-1, 1000))
    """
    if not isinstance(text, str) or len(text) > MAX_NUMBER_LENGTH or not text.isascii():
        shown = text if isinstance(text, str) and len(text) <= 40 else f"{str(text)[:37]}..."
        raise ParameterError(f"{option} expects numbers (ASCII, at most {MAX_NUMBER_LENGTH} characters), "
                             f"got {shown!r}")
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(f"{option} expects numbers, got {text!r}") from None
    if not math.isfinite(value):
        raise ParameterError(f"{option} expects finite numbers, got {text!r}")
    body = text.strip()
    sign = -1 if body.startswith("-") else 1
    try:
        return sign * exact_decimal(body.lstrip("+-"))
    except ExpressionParseError:
        raise ParameterError(f"{option} expects decimal numbers of a sensible size, got {text!r} "
                             "(too large or too finely specified)") from None


def parse_order(text):
    """The ``--order`` value as an int in ``[1, MAX_ORDER]``.

    Examples
    --------
    >>> parse_order("3")
    3
    """
    body = str(text).strip()
    if not (body.isascii() and body.isdigit() and len(body) <= 3) or not 1 <= int(body) <= MAX_ORDER:
        raise ParameterError(f"--order expects an integer from 1 to {MAX_ORDER}, got {str(text)[:40]!r}")
    return int(body)


def _build(args, order):
    if args.den is not None and args.num is None:
        raise ParameterError("--den is only valid together with --num")
    if args.ki is not None and args.chain is None:
        raise ParameterError("--ki is only valid together with --chain")
    if args.integral and args.poles is None:
        raise ParameterError("--integral is only valid together with --poles")
    if args.pd is not None:
        kp, kd = (parse_number("--pd", v) for v in args.pd)
        return make_outer_loop([-kd, -kp], [1], order=order)
    if args.pid is not None:
        kp, ki, kd = (parse_number("--pid", v) for v in args.pid)
        return make_outer_loop([-kd, -kp, -ki], [1, 0], order=order)
    if args.chain is not None:
        if len(args.chain) != order:
            raise ParameterError(f"--chain expects R = {order} gains (K0 ... K{order - 1}) for --order {order}, "
                                 f"got {len(args.chain)}")
        gains = [parse_number("--chain", v) for v in args.chain]
        ki = parse_number("--ki", args.ki) if args.ki is not None else 0
        return chain_loop(gains, ki=ki)
    if args.poles is not None:
        lam = parse_number("--poles", args.poles)
        if not lam > 0:
            raise ParameterError(f"--poles expects LAMBDA > 0 (poles at -LAMBDA), got {args.poles!r}")
        return pole_placement_loop(order, lam, integral=args.integral)
    if args.num is not None:
        if args.den is None:
            raise ParameterError("--num needs --den (denominator coefficients)")
        return make_outer_loop([parse_number("--num", v) for v in args.num],
                               [parse_number("--den", v) for v in args.den], order=order)
    return parse_transfer_function(args.tf, order=order)


def run(args):
    """Certify the loop; print the verdict; return 0 (pass) or 1 (fail)."""
    order = parse_order(args.order)
    G = _build(args, order)
    cert = certify(G, order=order)
    if args.json:
        print(json.dumps(cert.to_dict(), indent=2))
    else:
        print(f"G(s) = ({polynomial_text(cert.num)}) / ({polynomial_text(cert.den)}), order {order}")
        print(f"Criterion 1 (stable error dynamics): {'PASS' if cert.criterion1 else 'FAIL'} - "
              f"{cert.criterion1_reason}")
        print(f"  closed-loop poles: {cert.poles_text}")
        print(f"Criterion 2 ({criterion2_expression(order)} > 1): {'PASS' if cert.criterion2 else 'FAIL'} - "
              f"{cert.criterion2_reason}")
        for note in cert.notes:
            print(f"Note: {note}")
        print("Verdict: " + ("both criteria hold" if cert.ok else "G is NOT certified"))
    return 0 if cert.ok else 1
