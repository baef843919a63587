"""``flatdesign check``: certify an outer loop G against Criteria 1 and 2.

Examples
--------
``flatdesign check --pd 2 2``, ``flatdesign check --json --tf "-(3 + 1/s + 3*s)"``,
``flatdesign check --num -2 -2 --den 1`` (coefficients highest power first).
Exit status: 0 when both criteria hold, 1 when either fails, 2 on bad input.
"""

from __future__ import annotations

import json
import math

from flatdesign.control.certification import certify
from flatdesign.errors import ParameterError
from flatdesign.control.outer_loop import make_outer_loop, pd_loop, pid_loop
from flatdesign.control.tf_expression import parse_transfer_function

NAME = "check"
HELP = "certify an outer loop G (Criterion 1: stability, Criterion 2: |G(iw)+w^2| > 1)"


def add_arguments(parser):
    """Register the options of ``flatdesign check``."""
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--pd", nargs=2, metavar=("KP", "KD"), help="PD loop G = -(KP + KD s)")
    group.add_argument("--pid", nargs=3, metavar=("KP", "KI", "KD"),
                       help="PID loop G = -(KP + KI/s + KD s)")
    group.add_argument("--num", nargs="+", metavar="C",
                       help="numerator coefficients, highest power first (with --den)")
    group.add_argument("--tf", metavar="EXPR", help='expression in s, e.g. --tf="-(2 + 2*s)" (use = when EXPR starts with -)')
    parser.add_argument("--den", nargs="+", metavar="C",
                        help="denominator coefficients, highest power first (with --num)")
    parser.add_argument("--json", action="store_true", help="print the certificate as JSON")


def parse_number(option, text):
    """``float(text)`` or a :class:`ParameterError` naming ``option``.

    Examples
    --------
    >>> parse_number("--pd", "2.5")
    2.5
    """
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(f"{option} expects numbers, got {text!r}") from None
    if not math.isfinite(value):
        raise ParameterError(f"{option} expects finite numbers, got {text!r}")
    return value


def _build(args):
    if args.den is not None and args.num is None:
        raise ParameterError("--den is only valid together with --num")
    if args.pd is not None:
        return pd_loop(*(parse_number("--pd", v) for v in args.pd))
    if args.pid is not None:
        return pid_loop(*(parse_number("--pid", v) for v in args.pid))
    if args.num is not None:
        if args.den is None:
            raise ParameterError("--num needs --den (denominator coefficients)")
        return make_outer_loop([parse_number("--num", v) for v in args.num],
                               [parse_number("--den", v) for v in args.den])
    return parse_transfer_function(args.tf)


def _poly_text(coeffs):
    n = len(coeffs) - 1
    terms = [f"{c:.6g}" + ("" if n - i == 0 else " s" if n - i == 1 else f" s^{n - i}")
             for i, c in enumerate(coeffs) if c != 0]
    return " + ".join(terms).replace("+ -", "- ") or "0"


def run(args):
    """Certify the loop; print the verdict; return 0 (pass) or 1 (fail)."""
    G = _build(args)
    cert = certify(G)
    if args.json:
        print(json.dumps(cert.to_dict(), indent=2))
    else:
        print(f"G(s) = ({_poly_text(cert.num)}) / ({_poly_text(cert.den)})")
        print(f"Criterion 1 (stable error dynamics): {'PASS' if cert.criterion1 else 'FAIL'} - "
              f"{cert.criterion1_reason}")
        poles = ", ".join(f"{p.real:.6g}{p.imag:+.6g}j" for p in cert.closed_loop_poles)
        print(f"  closed-loop poles: {poles}")
        print(f"Criterion 2 (|G(iw) + w^2| > 1): {'PASS' if cert.criterion2 else 'FAIL'} - "
              f"{cert.criterion2_reason}")
        print("Verdict: " + ("both criteria hold" if cert.ok else "G is NOT certified"))
    return 0 if cert.ok else 1
