"""``flatdesign check``: certify an outer loop G of order r against Criteria 1 and 2.

Examples
--------
``flatdesign check --pd 2 2``, ``flatdesign check --json --tf "-(3 + 1/s + 3*s)"``,
``flatdesign check --num -2 -2 --den 1`` (coefficients highest power first),
``flatdesign check --order 3 --poles 2`` (every error pole at -2),
``flatdesign check --order 3 --chain 8 12 6 --ki 1``,
``flatdesign check --design default`` (the design's own loop at its plant's
order, continuous *and* sampled at its sample time), ``flatdesign check
--design default --region`` (also the region of attraction under saturation).
Numbers are read exactly as typed (``0.1`` is 1/10). Exit status: 0 when both
criteria hold (for ``--design``: continuous and sampled), 1 when either fails,
2 on bad input.
"""

from __future__ import annotations

import math

from flatdesign.errors import ExpressionParseError, ParameterError
from flatdesign.limits import MAX_ORDER
from flatdesign.simulation.controller_types import LOOP_TYPES

# The control modules (SymPy, python-control) are imported where they are used, so that
# `flatdesign --help` stays fast.

NAME = "check"
PLANT_FILE = True
HELP = "certify an outer loop G (Criterion 1: stability, Criterion 2: |(iw)^r - G(iw)| > 1)"
#: Longest number accepted on the command line (a float needs at most about 25 characters).
MAX_NUMBER_LENGTH = 200


def add_arguments(parser):
    """Register the options of ``flatdesign check``: one selecting option per loop type of the registry."""
    group = parser.add_mutually_exclusive_group(required=True)
    for loop in LOOP_TYPES.values():
        loop.FLAGS[0].add_to(group)
    group.add_argument("--design", metavar="FILE|NAME",
                       help="a design's own loop, at its plant's order, continuous and sampled at its sample time")
    parser.add_argument("--region", action="store_true",
                        help="with --design: estimate the region of attraction under saturation (simulated grid)")
    parser.add_argument("--order", default="2", metavar="R",
                        help=f"relative degree r of the channel, y^(r) = v (1 to {MAX_ORDER}, default 2); "
                             "G may be improper by up to r - 1 degrees")
    for flag in _secondary_flags():
        flag.add_to(parser)
    parser.add_argument("--json", action="store_true", help="print the certificate as JSON")


def _secondary_flags():
    """The options that only refine a loop type (``--den``, ``--ki``, ``--integral``), in registry order."""
    return [flag for loop in LOOP_TYPES.values() for flag in loop.FLAGS[1:]]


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
    from flatdesign.control.tf_expression import exact_decimal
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
    for loop in LOOP_TYPES.values():
        main = loop.FLAGS[0]
        for flag in loop.FLAGS[1:]:
            if getattr(args, flag.dest) not in (None, False) and getattr(args, main.dest) is None:
                raise ParameterError(f"{flag.name} is only valid together with {main.name}")
    loop = next(loop for loop in LOOP_TYPES.values() if getattr(args, loop.FLAGS[0].dest) is not None)
    return loop.from_flags(args, order, parse_number).transfer_function(order)


def _print_certificate(cert, order):
    from flatdesign.control.certification import criterion2_expression
    from flatdesign.control.polynomials import polynomial_text
    print(f"G(s) = ({polynomial_text(cert.num)}) / ({polynomial_text(cert.den)}), order {order}")
    print(f"Criterion 1 (stable error dynamics): {'PASS' if cert.criterion1 else 'FAIL'} - "
          f"{cert.criterion1_reason}")
    print(f"  closed-loop poles: {cert.poles_text} (rad/s)")
    print(f"Criterion 2 ({criterion2_expression(order)} > 1): {'PASS' if cert.criterion2 else 'FAIL'} - "
          f"{cert.criterion2_reason}")


def _run_design(args):
    """``--design``: the design's loop continuous and sampled (and ``--region``)."""
    from flatdesign.control.certification import certify_sampled
    from flatdesign.simulation.design import load_design
    design = load_design(args.design)
    spec = design.controller
    order = spec.order
    cert = spec.certificate
    sampled = certify_sampled(spec.transfer_function, spec.sample_time, spec.discretization, order=order)
    region = None
    if args.region:
        from flatdesign.simulation.region import region_of_attraction
        region = region_of_attraction(design)
    ok = cert.ok and sampled.criterion1 and sampled.criterion2
    if args.json:
        from flatdesign.jsonio import dumps
        print(dumps({"design": design.name, "plant": design.model.name, "order": order,
                     "sample_time": spec.sample_time, "discretization": spec.discretization,
                     "certified": ok, "continuous": cert.to_dict(), "sampled": sampled.to_dict(),
                     "region": None if region is None else region.to_dict()}, indent=2))
        return 0 if ok else 1
    print(f"design {design.name} (plant {design.model.name}, {spec.type} loop, sampled at {spec.sample_time:g} s, "
          f"{spec.discretization})")
    _print_certificate(cert, order)
    print(f"Sampled Criterion 1 (spectral radius < 1): {'PASS' if sampled.criterion1 else 'FAIL'} - "
          f"{sampled.criterion1_reason}")
    print(f"Sampled Criterion 2 (disturbance filter gain < 1 on the unit circle): "
          f"{'PASS' if sampled.criterion2 else 'FAIL'} - {sampled.criterion2_reason}")
    for note in cert.notes:
        print(f"Note: {note}")
    if region is not None:
        bound = ("every grid run settled: the region reaches at least the grid's maximum"
                 if region.first_failure is None else
                 f"first failure at {region.first_failure['position_offset_m']:.3g} m, "
                 f"{region.first_failure['heading_offset_rad']:+.3g} rad")
        print(f"Region of attraction (grid of {region.runs} runs, {region.duration_s:g} s each): every run settles "
              f"from up to {region.position_offset_m:.3g} m and {region.heading_offset_rad:.3g} rad off; {bound}")
    print("Verdict: " + ("both criteria hold, continuous and sampled" if ok else "the loop is NOT certified"))
    return 0 if ok else 1


def run(args):
    """Certify the loop; print the verdict; return 0 (pass) or 1 (fail)."""
    if args.design is not None:
        extra = [flag.name for flag in _secondary_flags()]
        if args.order != "2" or any(getattr(args, flag.dest) not in (None, False) for flag in _secondary_flags()):
            raise ParameterError("--design takes the loop, its order and its sampling from the design file; "
                                 f"expected no --order, {', '.join(extra[:-1])} or {extra[-1]} with it")
        return _run_design(args)
    if args.region:
        raise ParameterError("--region needs --design (it simulates the design's own scenario)")
    from flatdesign.control.certification import certify
    order = parse_order(args.order)
    G = _build(args, order)
    cert = certify(G, order=order)
    if args.json:
        from flatdesign.jsonio import dumps
        print(dumps(cert.to_dict(), indent=2))
    else:
        _print_certificate(cert, order)
        for note in cert.notes:
            print(f"Note: {note}")
        print("Verdict: " + ("both criteria hold" if cert.ok else "G is NOT certified"))
    return 0 if cert.ok else 1
