"""The minimum of a ratio ``R/S`` of exact polynomials on an interval, proved to a relative accuracy.

Criterion 2, continuous and sampled, is ``R - S > 0`` on an interval for two
polynomials over QQ (``R = |C|^2``, ``S = |D|^2`` on the imaginary axis or the
unit circle). Its verdict is decided exactly elsewhere; this module finds the
value reported beside it, ``h* = min R/S``, with a proof of its accuracy:

* ``U = R/S`` evaluated exactly at a candidate point is an upper bound of ``h*``;
* ``R - L S > 0`` on the whole interval, decided by exact real-root isolation,
  proves ``h* > L``.

``L`` is chosen so that both ``h*`` and its distance from the threshold 1
are known to :data:`MIN_RTOL`, however small either is: a minimum of ``4e-28``
(``|G(iw) + w^2|`` of ``2e-14``) or a margin ``h* - 1`` of ``1e-16``. The
candidates are the interval's ends and the critical points of ``R/S``, first
located on 256-bit roundings of ``R`` and ``S`` (fast; see
:data:`CRITICAL_POINT_BITS`) and refined until the values of ``R/S`` over each
point's interval agree to the accuracy sought; when the proof still fails, the
critical points of the exact ratio in the bands where ``R - L S < 0`` are used,
each round finer, until it holds.

Examples
--------
>>> from fractions import Fraction
>>> from flatdesign.control.polynomials import qq_poly
>>> R, S = qq_poly([1, -2, 1 + Fraction(4, 10**28)]), qq_poly([1])   # (x - 1)^2 + 4e-28
>>> x, h2 = minimum_of_ratio(R, S, 0, None)
>>> abs(h2 / Fraction(4, 10**28) - 1) <= MIN_RTOL
True
"""

from __future__ import annotations

from fractions import Fraction

import sympy
from sympy import QQ

from flatdesign.control.polynomials import REL_REFINE, X, fractions_of, has_real_root, qq_poly, real_roots

__all__ = ["CRITICAL_POINT_BITS", "MIN_RTOL", "decide_above_one", "minimum_of_ratio", "negative_bands", "ratio_at"]

#: ``h* = min R/S`` and ``h* - 1`` are each proved within this relative to their exact values
#: (the reported square root ``min |.|`` and its margin to 1 within about 1e-9).
MIN_RTOL = Fraction(1, 2**31)  # about 4.7e-10

# The critical points of R/S are first located on R and S rounded to this many significant bits per
# coefficient: exact coefficients of a sampled loop carry ~4000 bits, and R'S - RS' twice as many,
# which made its root isolation take seconds. Values at the candidates and every proof stay exact.
CRITICAL_POINT_BITS = 256

# A tight minimum's critical point is refined by this factor more each round (2^-40 -> 2^-60 -> ...).
_REFINE_STEP = Fraction(1, 2**20)
_MAX_ROUNDS = 64


def ratio_at(P, x):
    """The exact value of ``P`` (a ``Poly`` over QQ) at the rational ``x``, as a Fraction.

    Parameters
    ----------
    P : sympy.Poly
        Over ``QQ``.
    x : Fraction
        The point.

    Returns
    -------
    Fraction

    Examples
    --------
    >>> from flatdesign.control.polynomials import qq_poly
    >>> ratio_at(qq_poly([1, 0, -2]), Fraction(1, 2))
    Fraction(-7, 4)
    """
    v = P.eval(sympy.Rational(x.numerator, x.denominator))
    return Fraction(int(v.p), int(v.q))


def _value(R, S, x):
    """``R/S`` at ``x`` exactly (``None`` where ``S = 0``: the ratio is infinite there)."""
    s = ratio_at(S, x)
    return None if s == 0 else ratio_at(R, x) / s


def _midpoint(root):
    lo, hi, _ = root
    return (lo + hi) / 2


def _gap(U):
    """The accuracy sought at the value ``U``: ``MIN_RTOL`` of ``U`` and of ``|U - 1|``."""
    return MIN_RTOL * (min(U, abs(U - 1)) if U != 1 else U)


def _lower_target(U):
    """A short dyadic ``L`` just below ``U - gap`` (the bound the proof is asked for)."""
    gap = _gap(U)
    target = U - gap
    k = (gap.numerator.bit_length() - gap.denominator.bit_length()) - 21  # resolution below gap / 2^20
    scale = Fraction(2) ** -k
    return Fraction(int(target * scale // 1)) / scale  # floor


def _rounded(poly, bits=CRITICAL_POINT_BITS):
    """``poly`` with every coefficient rounded to ``bits`` significant bits (dyadic rationals)."""
    out = []
    for c in fractions_of(poly):
        if c == 0:
            out.append(c)
            continue
        shift = bits - (c.numerator.bit_length() - c.denominator.bit_length())
        scaled = c * Fraction(2) ** shift
        out.append(Fraction(round(scaled)) / Fraction(2) ** shift)
    return qq_poly(out, poly.gen)


def _positive(P, lower, upper):
    """``P > 0`` on ``[lower, upper]`` (``upper=None``: ``[lower, inf)``, ``P -> +inf``), exactly."""
    return ratio_at(P, Fraction(lower)) > 0 and not has_real_root(P, lower, upper)


def negative_bands(F, lower, upper):
    """The intervals of ``[lower, upper]`` where ``F < 0``, and its touching points, as exact ends.

    Parameters
    ----------
    F : sympy.Poly
        Over ``QQ``; unbounded above (``upper=None``) only when ``F -> +inf``.
    lower, upper : Fraction or int or None
        The interval.

    Returns
    -------
    bands : list of (Fraction, Fraction)
        Sorted; ends are midpoints of the refined roots of ``F`` (``REL_REFINE``); a touching point
        (a root with ``F >= 0`` on both sides) is ``(x, x)``.

    Examples
    --------
    >>> from flatdesign.control.polynomials import qq_poly
    >>> negative_bands(qq_poly([1, 0, -4]), 0, None)
    [(Fraction(0, 1), Fraction(2, 1))]
    """
    return [(a, b) for a, b, _, _ in _bands(F, lower, upper)]


def _bands(F, lower, upper):
    """:func:`negative_bands` as ``(a, b, outer_a, outer_b)``: the outer ends are those of the roots'
    isolating intervals, so the band lies inside ``[outer_a, outer_b]`` for certain."""
    roots = real_roots(F, lower, upper)
    upper_end = [] if upper is None else [(Fraction(upper), Fraction(upper), 1)]
    edges = [(Fraction(lower), Fraction(lower), 1)] + list(roots) + upper_end
    # F's sign between two roots is read strictly between their (disjoint) isolating intervals
    bands = [(_midpoint(r), _midpoint(t), r[0], t[1]) for r, t in zip(edges, edges[1:])
             if _midpoint(r) != _midpoint(t) and ratio_at(F, (r[1] + t[0]) / 2) < 0]
    for root in roots:
        x = _midpoint(root)
        if not any(a <= x <= b for a, b, _, _ in bands):
            bands.append((x, x, root[0], root[1]))
    return sorted(set(bands))


def _refined_critical_point(R, S, Q, root, rel=REL_REFINE, guide=None):
    """The exact value of ``R/S`` at a root of ``Q`` in ``root = (lo, hi, m)``, the interval refined until
    ``R/S`` at its ends is within a quarter of the accuracy sought of its value at the middle (read on
    ``guide = (R', S')``, cheaper roundings of ``R`` and ``S``, when given: a heuristic only, as the
    proof follows). Returns ``(x, R/S at x)`` exactly (``None`` for an infinite value)."""
    GR, GS = guide if guide is not None else (R, S)
    lo, hi, _ = root
    for _ in range(_MAX_ROUNDS):
        mid = (lo + hi) / 2
        if lo == hi:
            break
        middle = _value(GR, GS, mid)
        ends = [v for v in (_value(GR, GS, lo), _value(GR, GS, hi)) if v is not None]
        if middle is None or not ends or max(ends) - middle <= _gap(middle) / 4:
            break
        rel *= _REFINE_STEP
        inner = real_roots(Q, lo, hi, rel)
        if not inner:
            break
        lo, hi, _ = min(inner, key=lambda r: abs(_midpoint(r) - mid))
    mid = (lo + hi) / 2
    return mid, _value(R, S, mid)


def minimum_of_ratio(R, S, lower, upper):
    """``min R/S`` over ``[lower, upper]`` (``upper=None``: unbounded, ``R/S -> inf``), proved to ``MIN_RTOL``.

    Parameters
    ----------
    R, S : sympy.Poly
        Over ``QQ`` in ``x``, with ``S >= 0`` and ``R > 0`` where ``S = 0``.
    lower, upper : Fraction or int or None
        The interval.

    Returns
    -------
    x : Fraction
        Where the reported value is attained, exactly (at a zero of ``R``: within ``REL_REFINE`` of it).
    value : Fraction or None
        ``R/S`` at ``x``, exactly (``None`` for an infinite minimum): an upper bound ``U`` of the
        minimum ``h*`` with ``h*`` proved above ``U - MIN_RTOL min(U, |U - 1|)`` (exactly 0 at a
        zero of ``R``). The minimum must not be exactly 1 (a touching point of ``R = S``, which the
        caller knows exactly from the roots of ``R - S``): it could never be proved apart from 1.

    Examples
    --------
    >>> from flatdesign.control.polynomials import qq_poly
    >>> minimum_of_ratio(qq_poly([1, 0, 9]), qq_poly([1]), 0, None)
    (Fraction(0, 1), Fraction(9, 1))
    """
    x, U = _estimate(R, S, lower, upper)
    return (x, U) if U is None or U == 0 else _prove(R, S, lower, upper, x, U)


def decide_above_one(R, S, lower, upper):
    """Whether ``R - S > 0`` on ``[lower, upper]`` (Criterion 2), decided exactly, with ``min R/S``.

    Parameters
    ----------
    R, S : sympy.Poly
        As for :func:`minimum_of_ratio` (``S >= 0`` on the interval).
    lower, upper : Fraction or int or None
        The interval (``upper=None``: unbounded, ``R - S -> +inf``).

    Returns
    -------
    ok : bool
        ``R - S > 0`` on the whole interval.
    x : Fraction
        Where the reported minimum is attained.
    value : Fraction or None
        ``min R/S`` as for :func:`minimum_of_ratio`, and exactly 1 when ``R - S >= 0`` only touches 0.
    bands : list of (Fraction, Fraction)
        :func:`negative_bands` of ``R - S`` (empty when ``ok``).

    Examples
    --------
    >>> from flatdesign.control.polynomials import qq_poly
    >>> decide_above_one(qq_poly([1, -2, 2]), qq_poly([1]), 0, None)   # R - S = (x - 1)^2 touches 0
    (False, Fraction(1, 1), Fraction(1, 1), [(Fraction(1, 1), Fraction(1, 1))])
    >>> decide_above_one(qq_poly([1, 0, 4]), qq_poly([1]), 0, None)
    (True, Fraction(0, 1), Fraction(4, 1), [])
    """
    x, U = _estimate(R, S, lower, upper)
    if U is not None and U > 1:
        L = _lower_target(U)  # > 1, so R - S = (R - L S) + (L - 1) S >= R - L S as S >= 0
        if _positive(R - S.mul_ground(QQ(L.numerator, L.denominator)), lower, upper):
            return True, x, U, []
    F = R - S
    ok = _positive(F, lower, upper)
    bands = [] if ok else negative_bands(F, lower, upper)
    if U != 0 and bands and all(a == b for a, b in bands):
        return ok, bands[0][0], Fraction(1), bands  # R >= S everywhere, equal at the touching points
    if U is None or U == 0:
        return ok, x, U, bands
    x, U = _prove(R, S, lower, upper, x, U)
    return ok, x, U, bands


def _estimate(R, S, lower, upper):
    """The best exact value of ``R/S`` at the ends and the (rounded-polynomial) critical points:
    ``(x, value)``; exactly 0 at a zero of ``R``, ``None`` if infinite everywhere tried."""
    zeros = real_roots(R, lower, upper)
    if zeros:
        return _midpoint(zeros[0]), Fraction(0)
    Rr, Sr = _rounded(R), _rounded(S)
    Qr = Rr.diff(X) * Sr - Rr * Sr.diff(X)
    ends = [Fraction(lower)] + ([Fraction(upper)] if upper is not None else [])
    points = [(x, _value(R, S, x)) for x in ends]
    points += [_refined_critical_point(R, S, Qr, r, guide=(Rr, Sr)) for r in real_roots(Qr, lower, upper)]
    finite = [p for p in points if p[1] is not None]
    if not finite:
        return Fraction(lower), None
    return min(finite, key=lambda p: p[1])


def _prove(R, S, lower, upper, x_best, U):
    """Lower ``U`` (attained at ``x_best``) until ``R - L S > 0`` proves ``min R/S > L = U - gap``."""
    Q = None
    rel = REL_REFINE
    for _ in range(_MAX_ROUNDS):
        L = _lower_target(U)
        P = R - S.mul_ground(QQ(L.numerator, L.denominator))
        if _positive(P, lower, upper):
            return x_best, U
        # R/S < L somewhere: look for the critical points of the exact ratio where P < 0
        if Q is None:
            Q = R.diff(X) * S - R * S.diff(X)
        rel *= _REFINE_STEP
        for a, b, outer_a, outer_b in _bands(P, lower, upper):
            found = [((a + b) / 2, _value(R, S, (a + b) / 2))]
            if outer_a != outer_b:
                found += [_refined_critical_point(R, S, Q, r, rel) for r in real_roots(Q, outer_a, outer_b, rel)]
            for x, v in found:
                if v is not None and v < U:
                    x_best, U = x, v
    raise ArithmeticError("minimum_of_ratio: the minimum was not proved to MIN_RTOL "
                          f"in {_MAX_ROUNDS} rounds (last value {float(U)!r})")
