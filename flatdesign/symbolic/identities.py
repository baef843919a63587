"""Deciding one identity ``lhs = rhs``: proved, refuted (with a counterexample) or not proved.

:func:`decide` tries each of :data:`PROOF_STRATEGIES` (every one an
equivalence of SymPy's, so a zero is a proof); if none reduces the identity
to zero it looks for a counterexample at random points of the domain,
evaluated at :data:`REFUTE_DIGITS` digits and at twice that, and refutes only
on a gap far above the rounding (:data:`REFUTE_RTOL`). Otherwise the identity
is *not proved*, and the :class:`Verdict` keeps both sides, so that a report
can name it. :mod:`flatdesign.symbolic.proofs` builds the pipeline's proofs
from these verdicts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from flatdesign.errors import PlantTypeError

__all__ = ["PROVED", "REFUTED", "NOT_PROVED", "STATUSES", "Verdict", "PROOF_STRATEGIES", "decide",
           "find_counterexample", "is_identically_zero", "proving_strategy"]

PROVED, REFUTED, NOT_PROVED = "proved", "refuted", "not proved"
STATUSES = (PROVED, REFUTED, NOT_PROVED)

#: Working precision (decimal digits) of the counterexample search.
REFUTE_DIGITS = 40
#: A point refutes ``lhs = rhs`` when ``|lhs - rhs| > REFUTE_RTOL * max(1, |lhs|, |rhs|)`` at
#: REFUTE_DIGITS and at twice that: about 28 orders of magnitude above the rounding error.
REFUTE_RTOL = 1e-12
#: Random points tried per identity that SymPy did not reduce to zero.
REFUTE_SAMPLES = 8
#: Sampling box: real symbols in (-SAMPLE_SPAN, SAMPLE_SPAN), positive ones in (POSITIVE_MIN, SAMPLE_SPAN).
SAMPLE_SPAN = 3.0
POSITIVE_MIN = 0.2
SAMPLE_SEED = 0


@dataclass(frozen=True)
class Verdict:
    """Outcome of one identity: its status, the counterexample when refuted, its two sides when not proved."""

    status: str
    counterexample: dict | None = None
    identity: dict | None = None


def _factor_radicands(expr):
    """``expr`` with every radicand factored: ``sqrt(t**4 + 2 t**2 + 1)`` becomes ``sqrt((t**2 + 1)**2)``,
    which SymPy's own rules then take out where the base is known to be positive (``t**2 + 1``)."""
    return expr.replace(lambda e: e.is_Pow and e.exp.is_Rational and not e.exp.is_Integer,
                        lambda e: sp.Pow(sp.factor(e.base), e.exp))


def _reduces_to_zero(expr) -> bool:
    """SymPy's chain on one expression: cancel, then simplify, then trigonometric expansion and simplify."""
    if expr == 0:
        return True
    for step in (sp.cancel, sp.simplify, lambda e: sp.simplify(sp.trigsimp(sp.expand_trig(e)))):
        expr = step(expr)
        if expr == 0:
            return True
    return False


#: Functions with a left inverse wherever they are defined (``tan(atan(z)) = z``, ``sinh(asinh(z)) = z``,
#: complex ``z`` too), so ``f(a) = f(b)`` holds exactly where ``a = b`` does. Both are odd: ``-f(a) = f(-a)``.
_INJECTIVE = (sp.atan, sp.asinh)


def _injective_arguments(lhs, rhs):
    """``(a, b)`` when ``lhs = f(a)`` and ``rhs = f(b)`` for one of :data:`_INJECTIVE` (signs taken inside), else None."""

    def outer(e):
        sign = 1
        if e.is_Mul and len(e.args) == 2 and e.args[0] == -1:
            sign, e = -1, e.args[1]
        return (e.func, sign * e.args[0]) if isinstance(e, _INJECTIVE) else None

    a, b = outer(lhs), outer(rhs)
    return (a[1], b[1]) if a is not None and b is not None and a[0] == b[0] else None


def _same_arguments(lhs, rhs) -> bool:
    """``f(a) = f(b)`` of one injective ``f`` (a steering angle ``atan(...)`` on both sides): ``a = b`` decides it."""
    args = _injective_arguments(lhs, rhs)
    # the arguments' own cheapest route first: a flat map's sin^2 + cos^2 under a root
    return args is not None and (_trigonometry_first(*args) or any(reduces(*args) for _, reduces in PROOF_STRATEGIES[1:]))


def _trigonometry_first(lhs, rhs) -> bool:
    """``trigsimp``, then the radicands factored, then ``cancel``: ``(v^2 sin^2 + v^2 cos^2)^(3/2)`` is ``v^3``."""
    return sp.cancel(_factor_radicands(sp.trigsimp(lhs - rhs))) == 0


#: The strategies :func:`decide` tries, cheapest first; the first that reduces the identity to
#: exactly zero proves it. Each rewriting is an equivalence (no ``force=True``, no branch chosen),
#: so a zero is a proof. "each side" simplifies the two sides apart before subtracting (SymPy's
#: heuristics can reach one normal form from each side and miss it from their difference);
#: "radicands factored" also factors under every root, so ``sqrt(t**4 + 2 t**2 + 1)`` is
#: ``t**2 + 1``; "injective function stripped" decides ``atan(a) = atan(b)`` by ``a = b`` (a steering
#: angle from a trailer's flat output); "trigonometry first" simplifies the trigonometry before the
#: roots, so that ``(v^2 sin^2 + v^2 cos^2)^(3/2)`` becomes ``v^3``.
PROOF_STRATEGIES = (
    # first: where it applies its arguments are far smaller than the two sides (a steering angle's atan)
    ("injective function stripped", lambda lhs, rhs: _same_arguments(lhs, rhs)),
    ("normal form", lambda lhs, rhs: _reduces_to_zero(lhs - rhs)),
    ("each side", lambda lhs, rhs: _reduces_to_zero(sp.simplify(lhs) - sp.simplify(rhs))),
    ("radicands factored", lambda lhs, rhs: _reduces_to_zero(_factor_radicands(sp.simplify(lhs))
                                                             - _factor_radicands(sp.simplify(rhs)))),
    ("trigonometry first", _trigonometry_first),
)


def proving_strategy(lhs, rhs) -> str | None:
    """The name of the first of :data:`PROOF_STRATEGIES` that reduces ``lhs - rhs`` to zero, or None.

    Examples
    --------
    >>> import sympy as sp
    >>> x = sp.Symbol("x", real=True)
    >>> proving_strategy(sp.sin(x) ** 2 + sp.cos(x) ** 2, 1)
    'normal form'
    >>> proving_strategy(x * sp.sqrt(x**4 + 2 * x**2 + 1), x**3 + x)
    'radicands factored'
    >>> proving_strategy(-sp.atan((1 - x**2) / (x - 1)), sp.atan(x + 1))
    'injective function stripped'
    >>> proving_strategy(sp.sin(x), 1) is None
    True
    """
    for value, what in ((lhs, "lhs"), (rhs, "rhs")):
        if isinstance(value, str):
            # Never sympify text: that would execute it.
            raise PlantTypeError(f"{what}: expected a SymPy expression or a number, got the string {value!r}")
    lhs, rhs = sp.sympify(lhs), sp.sympify(rhs)
    if lhs - rhs == 0:
        return "as written"
    for name, reduces in PROOF_STRATEGIES:
        if reduces(lhs, rhs):
            return name
    return None


def is_identically_zero(expr) -> bool:
    """True when one of :data:`PROOF_STRATEGIES` reduces ``expr`` to exactly zero."""
    if isinstance(expr, str):
        raise PlantTypeError(f"expr: expected a SymPy expression or a number, got the string {expr!r}")
    return proving_strategy(expr, 0) is not None


def _sample_value(sym, rng):
    if sym.is_positive:
        return rng.uniform(POSITIVE_MIN, SAMPLE_SPAN)
    if sym.is_negative:
        return -rng.uniform(POSITIVE_MIN, SAMPLE_SPAN)
    return rng.uniform(-SAMPLE_SPAN, SAMPLE_SPAN)


def _number(value):
    """``value`` (evaluated) as a Python complex, or None when it is not a finite number."""
    if not isinstance(value, sp.Expr) or not value.is_number or value.has(sp.nan, sp.zoo, sp.oo, -sp.oo):
        return None
    try:
        out = complex(value)
    except (TypeError, ValueError):
        return None
    return out if np.isfinite(out.real) and np.isfinite(out.imag) else None


def _gap(lhs, rhs, point, digits):
    """(relative gap, lhs, rhs) at ``point``, the gap computed at ``digits`` digits (not in doubles)."""
    lv, rv = lhs.evalf(digits, subs=point), rhs.evalf(digits, subs=point)
    lv_num, rv_num = _number(lv), _number(rv)
    if lv_num is None or rv_num is None:
        return None
    # evalf of the difference itself adapts its precision to the cancellation
    diff = _number(sp.Abs(lhs - rhs).evalf(digits, subs=point))
    if diff is None:
        return None
    return abs(diff) / max(1.0, abs(lv_num), abs(rv_num)), lv_num, rv_num


def find_counterexample(lhs, rhs, domain=None, samples=REFUTE_SAMPLES, seed=SAMPLE_SEED) -> dict | None:
    """A point where ``lhs = rhs`` clearly fails, or None.

    The free symbols are sampled by their assumptions (positive symbols in
    ``(POSITIVE_MIN, SAMPLE_SPAN)``, others in ``(-SAMPLE_SPAN, SAMPLE_SPAN)``),
    so every point lies in the chart's domain once its bijections are
    substituted. A point counts only when both sides evaluate to finite
    numbers and the relative gap exceeds :data:`REFUTE_RTOL` at
    :data:`REFUTE_DIGITS` digits and at twice as many.

    Parameters
    ----------
    lhs, rhs : sympy.Expr
    domain : mapping symbol -> expr, optional
        The chart's substitution (original symbol -> bijection); the
        counterexample reports the original symbols' values too.

    Examples
    --------
    >>> import sympy as sp
    >>> t = sp.Symbol("t", real=True)
    >>> find_counterexample(sp.atan(sp.tan(2 * sp.atan(t))), 2 * sp.atan(t)) is not None
    True
    >>> find_counterexample(sp.atan(sp.tan(sp.atan(t))), sp.atan(t)) is None
    True
    >>> find_counterexample(t + 1, t)["relative_gap"] != ""  # a constant gap between non-constant sides
    True
    """
    lhs, rhs = sp.sympify(lhs), sp.sympify(rhs)
    # The symbols of both sides, not of their difference: theta + 1 - theta has none, yet both sides need a value.
    free = sorted(lhs.free_symbols | rhs.free_symbols, key=lambda s: s.name)
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        point = {s: sp.Float(_sample_value(s, rng), REFUTE_DIGITS) for s in free}
        coarse = _gap(lhs, rhs, point, REFUTE_DIGITS)
        if coarse is None or coarse[0] <= REFUTE_RTOL:
            continue
        fine = _gap(lhs, rhs, point, 2 * REFUTE_DIGITS)
        if fine is None or fine[0] <= REFUTE_RTOL:
            continue
        out = {"point": {s.name: f"{float(v):.12g}" for s, v in point.items()},
               "lhs": f"{fine[1].real:.15g}" + (f"{fine[1].imag:+.3g}j" if fine[1].imag else ""),
               "rhs": f"{fine[2].real:.15g}" + (f"{fine[2].imag:+.3g}j" if fine[2].imag else ""),
               "relative_gap": f"{fine[0]:.3g}"}
        if domain:
            values = {}
            for s, expr in domain.items():
                val = _number(sp.sympify(expr).evalf(REFUTE_DIGITS, subs=point))
                if val is not None and (expr.free_symbols <= set(point)):
                    values[s.name] = f"{val.real:.12g}"
            out["domain_point"] = values
        return out
    return None


def decide(lhs, rhs, domain=None) -> Verdict:
    """Decide ``lhs = rhs``: proved (SymPy reduces it to zero), refuted (a counterexample) or not proved.

    Examples
    --------
    >>> import sympy as sp
    >>> x = sp.Symbol("x", real=True)
    >>> decide(sp.sin(x) ** 2 + sp.cos(x) ** 2, 1).status
    'proved'
    >>> decide(sp.sin(x) ** 2, 1).status
    'refuted'
    """
    if proving_strategy(lhs, rhs) is not None:
        return Verdict(PROVED)
    example = find_counterexample(lhs, rhs, domain)
    if example is not None:
        return Verdict(REFUTED, example)
    return Verdict(NOT_PROVED, identity={"lhs": _text(lhs), "rhs": _text(rhs)})


#: Characters of an unproved identity's side kept in a report (a side can be pages long).
IDENTITY_TEXT_CHARS = 400


def _text(expr) -> str:
    text = str(expr)
    return text if len(text) <= IDENTITY_TEXT_CHARS else text[:IDENTITY_TEXT_CHARS] + " ..."
