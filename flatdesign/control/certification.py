"""Exact certification of an outer loop ``G`` against Criteria 1 and 2.

Criterion 1 (article eq. 44): the error dynamics ``e'' = G e`` are stable,
i.e. with ``G = N/D`` every root of ``C(s) = s^2 D(s) - N(s)`` lies in the
open left half-plane. Decided exactly with a Routh table over the rationals;
common roots of ``N`` and ``D`` in the closed right half-plane (unstable
cancellations, hidden internal instability) also fail it.

Criterion 2 (eq. 45): ``|G(iw) + w^2| > 1`` for every ``w >= 0``. Since
``N(iw) + w^2 D(iw) = -C(iw)``, it is equivalent to the real polynomial
``F(x) = |C(iw)|^2 - |D(iw)|^2`` in ``x = w^2`` being positive on
``[0, inf)``. Float coefficients are converted to the exact rationals they
represent and positivity is decided by Sturm root counting over QQ, so no
frequency grid can miss a narrow violation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import sympy
from sympy import QQ, Poly

from flatdesign.control.outer_loop import outer_loop_polynomials

__all__ = ["Certificate", "certify", "criterion2_polynomials", "is_hurwitz"]

_X = sympy.Symbol("x")
# Critical points are refined to this relative width in x = w^2; the minimum
# of |G(iw) + w^2| is flat there, so its error is far below 1e-6 relative.
_REL_REFINE = sympy.Rational(1, 10**12)


def _exact(coeffs):
    """Exact rationals of float coefficients (highest power first)."""
    return [Fraction(float(c)) for c in coeffs]


def _qq(coeffs):
    return Poly.from_list([QQ(c.numerator, c.denominator) for c in coeffs], _X, domain=QQ)


def is_hurwitz(coeffs):
    """Exact test that every root of a real polynomial lies in Re(s) < 0.

    Routh table over the rationals: the polynomial is Hurwitz if and only if
    the first column has no zero and no sign change.

    Parameters
    ----------
    coeffs : sequence of float, int or Fraction
        Highest power first; the leading coefficient must be nonzero.

    Examples
    --------
    >>> is_hurwitz([1, 2, 1]), is_hurwitz([1, 0, 1]), is_hurwitz([1, -1])
    (True, False, False)
    """
    c = [Fraction(v) for v in coeffs]
    if c[0] < 0:
        c = [-v for v in c]
    n = len(c) - 1
    if n == 0:
        return True
    width = n // 2 + 2
    rows = [c[0::2], c[1::2]]
    rows = [r + [Fraction(0)] * (width - len(r)) for r in rows]
    for _ in range(n - 1):
        upper, lower = rows[-2], rows[-1]
        if lower[0] <= 0:
            return False
        new = [(lower[0] * upper[j + 1] - upper[0] * lower[j + 1]) / lower[0] for j in range(width - 1)]
        rows.append(new + [Fraction(0)])
    return all(row[0] > 0 for row in rows[: n + 1])


def _abs2_on_axis(p):
    """``|P(iw)|^2`` as a QQ polynomial in ``x = w^2`` (``p`` highest first)."""
    low = list(reversed(p))  # low[k] multiplies s^k
    even = [low[k] * (-1) ** (k // 2) for k in range(0, len(low), 2)]
    odd = [low[k] * (-1) ** (k // 2) for k in range(1, len(low), 2)]
    A = _qq(list(reversed(even)) or [Fraction(0)])
    B = _qq(list(reversed(odd)) or [Fraction(0)])
    return A * A + Poly(_X, _X, domain=QQ) * B * B


def _split_common(N, D):
    """``(g, N/g, D/g)`` with ``g = gcd(N, D)`` monic over QQ (``N != 0``)."""
    PN, PD = _qq(N), _qq(D)
    g = PN.gcd(PD)
    if g.degree() <= 0:
        return None, N, D
    return g, _fractions(PN.exquo(g)), _fractions(PD.exquo(g))


def _fractions(poly):
    return [Fraction(int(c.numerator), int(c.denominator)) for c in poly.all_coeffs()]


def _char_poly(N, D):
    """``s^2 D - N`` (lists of Fractions, highest first)."""
    out = list(D) + [Fraction(0), Fraction(0)]
    offset = len(out) - len(N)
    for i, v in enumerate(N):
        out[offset + i] -= v
    while len(out) > 1 and out[0] == 0:
        out.pop(0)
    return out


def criterion2_polynomials(G):
    """``(R, S)`` with ``R = |C(iw)|^2`` and ``S = |D(iw)|^2`` over QQ in ``x = w^2``.

    Common factors of ``N`` and ``D`` are removed first, because the
    frequency response of ``G`` is that of the reduced fraction; then at a
    pole of ``G`` on the imaginary axis ``S = 0 < R``, so ``R - S > 0`` there
    is equivalent to ``|G(iw) + w^2| = inf > 1`` and the squared form stays
    exact. Criterion 2 holds if and only if ``R - S > 0`` on ``[0, inf)``.

    Examples
    --------
    >>> from flatdesign.control.outer_loop import pd_loop
    >>> R, S = criterion2_polynomials(pd_loop(1.25, 1.0))
    >>> (R - S).all_coeffs()
    [1, -3/2, 9/16]
    """
    num, den = outer_loop_polynomials(G)
    N, D = _exact(num), _exact(den)
    if any(N):
        _, N, D = _split_common(N, D)
    return _abs2_on_axis(_char_poly(N, D)), _abs2_on_axis(D)


def _roots_from(poly, lower=0):
    """Real roots of ``poly`` in ``[lower, inf)``: ``[(x_lo, x_hi, multiplicity)]``.

    Exact isolating intervals (sympy, Sturm/continued fractions over QQ),
    refined to relative width ``_REL_REFINE``; sorted by position.
    """
    if poly.degree() <= 0:
        return []
    out = []
    for factor, mult in poly.sqf_list()[1]:
        for lo, hi in factor.intervals(inf=lower, sqf=True):
            if lo != hi:
                eps = _REL_REFINE * max(abs(lo), abs(hi))
                lo, hi = factor.refine_root(lo, hi, eps=eps)
            out.append((lo, hi, mult))
    out.sort(key=lambda r: r[0])
    return out


def _criterion2(G):
    """Decide criterion 2 exactly; locate its minimum and violation bands."""
    R, S = criterion2_polynomials(G)
    F = R - S
    ok = F.eval(0) > 0 and F.count_roots(0, None) == 0

    # Minimum of h(x) = R/S over x >= 0: at x = 0 or at a root of (R/S)'.
    # h -> inf as x -> inf (deg R = deg S + 2) and at imaginary-axis poles.
    # An error pole on the imaginary axis (R = 0) makes the minimum exactly 0;
    # handle it apart because sqrt(R) is not flat there and would refine poorly.
    zero_at = _roots_from(R)
    Q = R.diff(_X) * S - R * S.diff(_X)
    candidates = [sympy.Integer(0)] + [(lo + hi) / 2 for lo, hi, _ in _roots_from(Q)]
    best_x, best_h2 = None, None
    if zero_at:
        lo, hi, _ = zero_at[0]
        best_x, best_h2, candidates = (lo + hi) / 2, sympy.Integer(0), []
    for x in candidates:
        s_val = S.eval(x)
        if s_val == 0:
            continue
        h2 = R.eval(x) / s_val
        if best_h2 is None or h2 < best_h2:
            best_x, best_h2 = x, h2
    if best_h2 is None:  # S vanishes at every candidate: h is infinite there
        best_x, best_h2 = sympy.Integer(0), sympy.oo
    h_min = math.inf if best_h2 is sympy.oo else math.sqrt(float(best_h2))
    w_min = math.sqrt(float(best_x))

    bands = []
    if not ok:
        roots = _roots_from(F)
        edges = [sympy.Integer(0)] + [(lo + hi) / 2 for lo, hi, _ in roots]
        for a, b in zip(edges, edges[1:]):
            if F.eval((a + b) / 2) < 0:
                bands.append((math.sqrt(float(a)), math.sqrt(float(b))))
        if F.eval(0) < 0 and not roots:  # pragma: no cover - lc(F) > 0 forbids it
            bands.append((0.0, math.inf))
        for lo, hi, mult in roots:  # touching points: |G + w^2| == 1 exactly
            w = math.sqrt(float((lo + hi) / 2))
            if mult % 2 == 0 and not any(a <= w <= b for a, b in bands):
                bands.append((w, w))
        if F.eval(0) == 0 and not any(a == 0.0 for a, _ in bands):
            bands.append((0.0, 0.0))
        bands.sort()
    if ok:
        reason = (f"|G(iw) + w^2| > 1 for all w >= 0 (exact); minimum {h_min:.6g} "
                  f"at w = {w_min:.6g} rad/s")
    else:
        where = ", ".join(f"[{a:.6g}, {b:.6g}]" for a, b in bands)
        reason = (f"|G(iw) + w^2| <= 1 for w in {where} rad/s; minimum {h_min:.6g} "
                  f"at w = {w_min:.6g} rad/s (equality counts as failure)")
    return ok, h_min, w_min, tuple(bands), reason


def _criterion1(num, den):
    N, D = _exact(num), _exact(den)
    C = _char_poly(N, D)
    stable = is_hurwitz(C)
    poles = np.roots([float(c) for c in C])
    poles = tuple(sorted((complex(p) for p in poles), key=lambda z: (z.real, z.imag)))
    common = ()
    unstable_common = False
    if any(N):
        g, _, _ = _split_common(N, D)
        if g is not None:
            gc = _fractions(g)
            common = tuple(complex(z) for z in np.roots([float(c) for c in gc]))
            unstable_common = not is_hurwitz(gc)
    decay = -max(p.real for p in poles) if poles else math.inf
    if unstable_common:
        reason = ("G has a pole/zero cancellation with Re(s) >= 0 at "
                  + ", ".join(_fmt(z) for z in common)
                  + ": it hides an unstable mode of the error dynamics")
    elif stable:
        reason = f"all {len(poles)} roots of s^2 - G lie in Re(s) < 0 (exact Routh test)"
        if common:
            reason += "; G has stable pole/zero cancellations at " + ", ".join(_fmt(z) for z in common)
    else:
        bad = [p for p in poles if p.real >= -1e-9 * max(1.0, abs(p))]
        reason = ("s^2 - G has roots in Re(s) >= 0 (exact Routh test)"
                  + (": " + ", ".join(_fmt(z) for z in bad) if bad else ""))
    return stable and not unstable_common, poles, decay, common, reason


def _fmt(z):
    return f"{z.real:.6g}{z.imag:+.6g}j"


@dataclass(frozen=True)
class Certificate:
    """Verdict of :func:`certify` for one outer loop ``G``.

    Attributes
    ----------
    criterion1, criterion2 : bool
        Whether each criterion holds (decided exactly).
    criterion2_min : float
        ``min_w |G(iw) + w^2|`` over ``w >= 0`` (1e-6 relative or better).
    criterion2_omega : float
        Frequency (rad/s) of that minimum.
    closed_loop_poles : tuple of complex
        Roots of ``s^2 D - N``, sorted by real part.
    decay_rate : float
        ``-max Re(closed_loop_poles)``.
    criterion1_reason, criterion2_reason : str
        Why each criterion holds or fails.
    cancellations : tuple of complex
        Exact common roots of the numerator and denominator of ``G``.
    criterion2_violations : tuple of (float, float)
        Frequency bands (rad/s) where ``|G(iw) + w^2| <= 1``.
    num, den : tuple of float
        Coefficients of ``G``, highest power first.
    """

    criterion1: bool
    criterion2: bool
    criterion2_min: float
    criterion2_omega: float
    closed_loop_poles: tuple
    decay_rate: float
    criterion1_reason: str
    criterion2_reason: str
    cancellations: tuple = ()
    criterion2_violations: tuple = ()
    num: tuple = ()
    den: tuple = ()

    def __post_init__(self):
        for name in ("criterion1", "criterion2"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"{name} must be a bool")
        for name in ("closed_loop_poles", "cancellations", "criterion2_violations", "num", "den"):
            object.__setattr__(self, name, tuple(getattr(self, name)))

    @property
    def ok(self):
        """True when both criteria hold."""
        return self.criterion1 and self.criterion2

    @property
    def reasons(self):
        """``(criterion1_reason, criterion2_reason)``."""
        return (self.criterion1_reason, self.criterion2_reason)

    def to_dict(self):
        """JSON-ready dictionary (complex numbers as ``[re, im]``)."""
        def finite(v):
            return v if math.isfinite(v) else None
        return {
            "criterion1": self.criterion1,
            "criterion2": self.criterion2,
            "criterion2_min": finite(self.criterion2_min),
            "criterion2_omega": self.criterion2_omega,
            "closed_loop_poles": [[p.real, p.imag] for p in self.closed_loop_poles],
            "decay_rate": finite(self.decay_rate),
            "criterion1_reason": self.criterion1_reason,
            "criterion2_reason": self.criterion2_reason,
            "cancellations": [[z.real, z.imag] for z in self.cancellations],
            "criterion2_violations": [[a, b] for a, b in self.criterion2_violations],
            "num": list(self.num),
            "den": list(self.den),
        }


def certify(G, order=2):
    """Certify an outer loop ``G`` against Criteria 1 and 2 exactly.

    Parameters
    ----------
    G : control.TransferFunction
        Continuous SISO outer loop, improper by at most one degree.

    Returns
    -------
    Certificate

    Examples
    --------
    >>> from flatdesign.control.outer_loop import pd_loop
    >>> cert = certify(pd_loop(2.0, 2.0))      # G = -(2 + 2 s)
    >>> cert.criterion1, cert.criterion2, round(cert.criterion2_min, 6)
    (True, True, 2.0)
    >>> certify(pd_loop(1.25, 1.0)).criterion2   # touches 1 at w = sqrt(0.75)
    False
    """
    num, den = outer_loop_polynomials(G)
    c1, poles, decay, common, reason1 = _criterion1(num, den)
    c2, h_min, w_min, bands, reason2 = _criterion2(G)
    return Certificate(
        criterion1=bool(c1), criterion2=bool(c2), criterion2_min=h_min, criterion2_omega=w_min,
        closed_loop_poles=poles, decay_rate=decay, criterion1_reason=reason1,
        criterion2_reason=reason2, cancellations=common, criterion2_violations=bands,
        num=tuple(float(v) for v in num), den=tuple(float(v) for v in den),
    )
