"""Exact polynomials over the rationals (SymPy's ``Poly`` over ``QQ``) and their one text form.

Every exact polynomial computation of the outer-loop modules goes through
here: coefficient lists of :class:`fractions.Fraction` (highest power first)
are turned into ``sympy.Poly`` objects over ``QQ`` and back, real roots are
isolated exactly (Sturm / continued fractions) and refined to a tolerance
*relative to the root*, and the roots of a polynomial are computed per factor
of its exact square-free factorization, so a repeated root is reported once
with its exact multiplicity instead of as a cluster of nearby floats.

The same module holds the one printer for polynomials, numbers and roots,
shared by ``flatdesign check`` and the report tables.

Examples
--------
>>> [(complex(z), m) for z, m in polynomial_roots([1, 6, 12, 8])]     # (s + 2)^3
[((-2+0j), 3)]
>>> polynomial_text([1, -3.2600000000000002, 0, 1])
's^3 - 3.26 s^2 + 1'
>>> roots_text(polynomial_roots([1, 6, 12, 8]))
'-2 (multiplicity 3)'
"""

from __future__ import annotations

import math
import numbers
from fractions import Fraction

import mpmath
import numpy as np
import sympy
from sympy import QQ, Poly

__all__ = [
    "POLE_RTOL", "REL_REFINE", "fraction", "fractions_of", "has_real_root", "number_text", "poly_divmod", "poly_gcd",
    "polynomial_roots", "polynomial_text", "qq_poly", "rational_float", "rational_sqrt_float",
    "real_roots", "roots_text",
]

X = sympy.Symbol("x")
#: Real roots are refined until their isolating interval is this narrow *relative to the root*.
REL_REFINE = Fraction(1, 2**40)  # about 9.1e-13
#: Every root from :func:`polynomial_roots` is proved within this of its value, relatively and
#: per part (real and imaginary): the floats are within a few units in the last place.
POLE_BITS = 50
POLE_RTOL = Fraction(1, 2**POLE_BITS)  # about 8.9e-16


def fraction(value) -> Fraction:
    """The exact rational value of an int, Fraction, float or NumPy scalar.

    Examples
    --------
    >>> fraction(0.5), fraction(3), fraction(Fraction(1, 3))
    (Fraction(1, 2), Fraction(3, 1), Fraction(1, 3))
    """
    if isinstance(value, Fraction):
        return value
    if isinstance(value, numbers.Integral):
        return Fraction(int(value))
    if isinstance(value, numbers.Rational):
        return Fraction(int(value.numerator), int(value.denominator))
    return Fraction(float(value))


def qq_poly(coeffs, var=X) -> Poly:
    """``sympy.Poly`` over ``QQ`` from exact coefficients, highest power first.

    Examples
    --------
    >>> qq_poly([Fraction(1, 2), 0, -1])
    Poly(1/2*x**2 - 1, x, domain='QQ')
    """
    values = [fraction(c) for c in coeffs] or [Fraction(0)]
    return Poly.from_list(values, var, domain=QQ)


def fractions_of(poly: Poly) -> list:
    """Coefficients of a ``Poly`` over ``QQ`` as Fractions, highest power first.

    Examples
    --------
    >>> fractions_of(qq_poly([Fraction(1, 2), 0, -1]))
    [Fraction(1, 2), Fraction(0, 1), Fraction(-1, 1)]
    """
    return [Fraction(int(c.p), int(c.q)) for c in poly.all_coeffs()]


def poly_divmod(num, den):
    """Exact ``(quotient, remainder)`` of two coefficient lists (highest power first).

    Examples
    --------
    >>> poly_divmod([1, 0, 0], [1, 1])
    ([Fraction(1, 1), Fraction(-1, 1)], [Fraction(1, 1)])
    """
    q, r = qq_poly(num).div(qq_poly(den))
    return fractions_of(q), fractions_of(r)


def poly_gcd(a, b):
    """Monic greatest common divisor of two coefficient lists over ``QQ``.

    Examples
    --------
    >>> poly_gcd([1, -1, 0], [2, -2])
    [Fraction(1, 1), Fraction(-1, 1)]
    """
    return fractions_of(qq_poly(a).gcd(qq_poly(b)))


def _ratio(value) -> Fraction:
    """Fraction of a SymPy Rational / QQ element / int / Fraction."""
    if isinstance(value, Fraction):
        return value
    if hasattr(value, "p") and hasattr(value, "q"):
        return Fraction(int(value.p), int(value.q))
    if hasattr(value, "numerator"):
        return Fraction(int(value.numerator), int(value.denominator))
    return Fraction(value)


def rational_float(value) -> float:
    """Nearest float of an exact rational; ``+-inf`` beyond the float range.

    Examples
    --------
    >>> rational_float(Fraction(1, 3)) == 1 / 3
    True
    """
    q = _ratio(value)
    try:
        return float(q)
    except OverflowError:
        return math.copysign(math.inf, q)


def rational_sqrt_float(value) -> float:
    """``sqrt`` of a non-negative exact rational as a float, without underflow or overflow
    of the intermediate square (``sqrt(10**-340)`` is ``1e-170``, not 0).

    Examples
    --------
    >>> rational_sqrt_float(Fraction(1, 10**340))
    1e-170
    >>> rational_sqrt_float(Fraction(9, 4))
    1.5
    """
    q = _ratio(value)
    if q < 0:
        raise ValueError(f"square root of a negative number {q}")
    if q == 0:
        return 0.0
    p, d = q.numerator, q.denominator
    # Scale by 4^k so that the integer square root has about 64 significant bits.
    k = (128 - (p.bit_length() - d.bit_length())) // 2
    n = (p << (2 * k)) // d if k >= 0 else p // (d << (-2 * k))
    root = math.isqrt(n)
    exact = root * root == n and ((p << (2 * k)) % d == 0 if k >= 0 else p % (d << (-2 * k)) == 0)
    # Correct rounding of root * 2^-k: the floor plus a sticky bit decide it.
    try:
        return math.ldexp(float(Fraction(2 * root + (0 if exact else 1), 2)), -k)
    except OverflowError:
        return math.inf


def real_roots(poly: Poly, lower=None, upper=None, rel=REL_REFINE):
    """Real roots of ``poly`` in ``[lower, upper]`` as ``[(lo, hi, multiplicity)]``, sorted.

    Each root lies in the exact rational interval ``[lo, hi]`` (``lo == hi``
    for a root found exactly), refined until ``hi - lo <= rel * |root|``:
    the tolerance follows the root down to any magnitude, so a root at
    ``1e-12`` is located as precisely, relatively, as one at ``1``.
    ``None`` bounds are unbounded.

    Examples
    --------
    >>> [(round(float(lo), 9), m) for lo, hi, m in real_roots(qq_poly([1, 0, -2]), lower=0)]
    [(1.414213562, 1)]
    """
    rel = Fraction(rel)
    if poly.degree() <= 0:
        return []
    if lower is not None and upper is not None:
        return _real_roots_bounded(poly, Fraction(lower), Fraction(upper), rel)
    out = []
    zero_in = (lower is None or lower <= 0) and (upper is None or upper >= 0)
    for factor, mult in poly.sqf_list()[1]:
        if factor.eval(0) == 0:  # pull the root 0 out so intervals never straddle it for good
            if zero_in:
                out.append((Fraction(0), Fraction(0), mult))
            factor = factor.exquo(Poly(factor.gen, factor.gen, domain=QQ))
            if factor.degree() <= 0:
                continue
        bounds = {"inf": None if lower is None else sympy.Rational(lower),
                  "sup": None if upper is None else sympy.Rational(upper)}
        guesses = None
        for lo, hi in factor.intervals(**bounds, sqf=True):
            lo, hi = _ratio(lo), _ratio(hi)
            if lo != hi and not _narrow(lo, hi, rel):
                if guesses is None:  # float estimates, verified exactly below
                    coeffs = fractions_of(factor)
                    guesses = [z.real for z in _monic_float_roots(coeffs) if math.isfinite(z.real)]
                    integer = _integer_coefficients(coeffs)
                lo, hi = _bracket(integer, lo, hi, guesses, rel)
                if lo != hi and not _narrow(lo, hi, rel):
                    lo, hi = _bisect(integer, lo, hi, rel)
            out.append((lo, hi, mult))
    out.sort(key=lambda r: r[0])
    return out


def _to_half_line(poly, lower, upper):
    """``(1 + t)^n p(lower + w t/(1 + t))`` with ``w = upper - lower``: roots of ``p`` in
    ``(lower, upper)`` become the positive roots, every root outside ``[lower, upper]`` a negative one."""
    width = upper - lower
    coeffs = list(reversed(fractions_of(poly)))  # coeffs[k] multiplies u^k
    n = len(coeffs) - 1
    one_plus_t = qq_poly([1, 1], poly.gen)
    arg = qq_poly([lower + width, lower], poly.gen)  # (1 + t) u = lower + (lower + w) t
    mapped = qq_poly([0], poly.gen)
    for k, ck in enumerate(coeffs):
        if ck:
            mapped += (arg**k * one_plus_t ** (n - k)).mul_ground(QQ(ck.numerator, ck.denominator))
    return mapped


def has_real_root(poly, lower, upper=None):
    """Whether ``poly`` has a real root in ``[lower, upper]`` (``upper=None``: unbounded), decided exactly.

    Exact root isolation (continued fractions), which stays fast where a Sturm
    count's rational coefficients swell; a bounded interval is first mapped to
    the half-line (see :func:`real_roots`).

    Examples
    --------
    >>> has_real_root(qq_poly([1, 0, -2]), 0), has_real_root(qq_poly([1, 0, -2]), 0, 1)
    (True, False)
    """
    if poly.degree() <= 0:
        return poly.is_zero
    lower = Fraction(lower)
    if upper is None:
        return bool(poly.intervals(inf=sympy.Rational(lower.numerator, lower.denominator)))
    upper = Fraction(upper)
    if any(_ratio(poly.eval(sympy.Rational(e.numerator, e.denominator))) == 0 for e in (lower, upper)):
        return True
    return bool(_to_half_line(poly, lower, upper).intervals(inf=0))


def _real_roots_bounded(poly, lower, upper, rel):
    """:func:`real_roots` on ``[lower, upper]``: the Moebius map ``u = lower + w t/(1 + t)``
    (``w = upper - lower``) takes the interval to ``t`` in ``[0, inf)`` and every root outside it to
    ``t < 0``, so the isolation never spends time on roots that do not matter (a root near
    ``1e16`` outside the interval took seconds to isolate)."""
    width = upper - lower

    def to_u(t):
        return lower + width * t / (1 + t)

    out = []
    for factor, mult in poly.sqf_list()[1]:
        for end in (lower, upper):
            if _ratio(factor.eval(sympy.Rational(end.numerator, end.denominator))) == 0:
                out.append((end, end, mult))
        mapped = _to_half_line(factor, lower, upper)
        for lo, hi, _ in real_roots(mapped, lower=0, rel=rel):
            if hi == 0:
                continue  # t = 0 is u = lower, found above
            lo_u, hi_u = to_u(lo), to_u(hi)
            if lo_u != hi_u and not _narrow(lo_u, hi_u, rel):  # only when lower != 0
                lo_u, hi_u = _bisect(_integer_coefficients(fractions_of(factor)), lo_u, hi_u, rel)
            out.append((lo_u, hi_u, mult))
    out.sort(key=lambda r: r[0])
    return out


def _narrow(lo, hi, rel):
    return lo * hi > 0 and hi - lo <= rel * min(abs(lo), abs(hi))


def _integer_coefficients(coeffs):
    scale = math.lcm(*(c.denominator for c in coeffs))
    return [int(c * scale) for c in coeffs]


def _sign_at(integer, x):
    """Exact sign of the polynomial (integer coefficients, highest first) at the rational ``x``."""
    p, q = x.numerator, x.denominator
    n = len(integer) - 1
    # q^n f(p/q) = sum_j c_j p^(n-j) q^j has the sign of f(p/q) (q > 0).
    total = sum(c * p ** (n - j) * q**j for j, c in enumerate(integer))
    return (total > 0) - (total < 0)


def _bisect(integer, lo, hi, rel):
    """Exact bisection of the isolating interval ``(lo, hi)`` of a simple root (root-relative width ``rel``).

    Geometric steps (powers of two) while the interval spans more than a factor of two, so a root
    at ``1e-300`` costs about ten steps more than one at 1; arithmetic steps after. Midpoints
    stay short dyadic rationals and each sign is one exact integer evaluation.
    """
    s_lo, s_hi = _sign_at(integer, lo), _sign_at(integer, hi)
    if s_lo == 0:
        return lo, lo
    if s_hi == 0:
        return hi, hi
    while not _narrow(lo, hi, rel):
        if lo < 0 < hi:
            mid = Fraction(0)  # a sign of 0 there means 0 is the root
        elif lo >= 0 and (lo == 0 or hi > 2 * lo):
            mid = _power_of_two_between(lo, hi)
        elif hi <= 0 and (hi == 0 or lo < 2 * hi):
            mid = -_power_of_two_between(-hi, -lo)
        else:
            mid = (lo + hi) / 2
        s_mid = _sign_at(integer, mid)
        if s_mid == 0:
            return mid, mid
        if s_mid == s_lo:
            lo = mid
        else:
            hi = mid
    return lo, hi


def _power_of_two_between(lo, hi):
    """A power of two strictly inside ``(lo, hi)`` near their geometric mean (``0 <= lo``, ``hi > 2 lo``)."""
    top = _log2(hi)
    bottom = _log2(lo) if lo > 0 else top - 64
    k = (top + bottom) // 2
    mid = Fraction(2) ** k
    while not lo < mid < hi:  # the bit-length estimates are off by at most one
        mid = mid / 2 if mid >= hi else mid * 2
    return mid


def _bracket(integer, lo, hi, guesses, rel):
    """Shrink the isolating interval ``(lo, hi)`` of a simple root to a sign-verified bracket
    of relative width ``rel`` around a float guess; ``(lo, hi)`` unchanged if no guess works."""
    for g in guesses:
        if not (lo < g < hi) or g == 0.0:
            continue
        centre = Fraction(g)
        half = abs(centre) * rel / 4
        a, b = max(lo, centre - half), min(hi, centre + half)
        sa, sb = _sign_at(integer, a), _sign_at(integer, b)
        if sa == 0:
            return a, a
        if sb == 0:
            return b, b
        if sa != sb and _narrow(a, b, rel):
            return a, b
    return lo, hi


def _monic_float_roots(coeffs):
    """All roots of an exact polynomial by ``numpy.roots``, scaled by a power of two
    so the float coefficients neither overflow nor underflow."""
    lead = coeffs[0]
    # Fujiwara's bound: every root is below 2 max_i |c_i / c_0|^(1/i) (log2 from bit lengths).
    logs = [(_log2(c) - _log2(lead)) / i for i, c in enumerate(coeffs) if i > 0 and c != 0]
    k = math.ceil(max(logs, default=0.0))
    # p(2^k t) / (c_0 2^(k n)) is monic in t with roots of modulus about one.
    scaled = [float(c / lead / Fraction(2) ** (k * i)) for i, c in enumerate(coeffs)]
    return np.roots(scaled) * 2.0**k


def _log2(q):
    q = abs(q)
    return q.numerator.bit_length() - q.denominator.bit_length()


def polynomial_roots(coeffs):
    """Roots of a real polynomial with exact multiplicities: ``[(root, multiplicity)]``.

    The polynomial (exact coefficients, highest power first) is split by its
    exact square-free factorization over ``QQ``; each factor has simple roots.
    Rational and quadratic roots are computed in closed form from the exact
    coefficients (a pair on the imaginary axis has real part exactly 0). For
    higher factors, exact real-root isolation fixes how many roots are real
    and brackets each; every value is refined from ``numpy.roots``'s estimate
    until an exact test places it within :data:`POLE_RTOL` of the root, in its
    real and its imaginary part separately (a real root by an exact sign change,
    a complex one by a disc that provably holds it alone; complex roots come in
    exact conjugate pairs). Sorted by real part, then imaginary part.

    Examples
    --------
    >>> polynomial_roots([1, 0, 4])
    [(-2j, 1), (2j, 1)]
    >>> polynomial_roots([1, 2, 1])
    [((-1+0j), 2)]
    """
    values = [fraction(c) for c in coeffs]
    while len(values) > 1 and values[0] == 0:
        values.pop(0)
    if len(values) <= 1:
        return []
    out = []
    for factor, mult in qq_poly(values).sqf_list()[1]:
        f = fractions_of(factor)
        for z in _factor_roots(f, factor):
            out.append((z, mult))
    # Sorted by real part, then imaginary part; real parts that agree to 12 digits count as equal,
    # so pairs with one real part keep the order of their imaginary parts despite float noise.
    out.sort(key=lambda r: (float(f"{r[0].real:.12g}"), r[0].imag))
    return out


def _factor_roots(f, factor):
    d = len(f) - 1
    if d == 1:
        return [complex(rational_float(-f[1] / f[0]), 0.0)]
    if d == 2:
        a, b, c = f
        disc = b * b - 4 * a * c  # never 0: the factor is square-free
        if disc > 0:
            sq = rational_sqrt_float(disc)
            q = -(rational_float(b) + math.copysign(sq, rational_float(b) or 1.0)) / 2.0
            r1, r2 = q / rational_float(a), rational_float(c) / q
            return [complex(r1, 0.0), complex(r2, 0.0)]
        re = rational_float(-b / (2 * a))
        im = rational_sqrt_float(-disc / (4 * a * a))
        return [complex(re, -im), complex(re, im)]
    # Exact isolating intervals count the real roots and bracket each; every value, real or
    # complex, is refined from numpy's estimate until an exact test puts it within POLE_RTOL.
    integer = _integer_coefficients(f)
    guesses = _monic_float_roots(f)
    intervals = factor.intervals(sqf=True)
    if sum(1 for z in guesses if z.imag == 0) != len(intervals):  # numpy is off: improve its estimates
        guesses = _aberth(integer, guesses) or guesses
    reals = []
    for lo, hi in intervals:
        lo, hi = _ratio(lo), _ratio(hi)
        if lo != hi:
            lo, hi = _refined_real_root(integer, lo, hi, guesses)
        reals.append(rational_float((lo + hi) / 2))
    on_axis = _imaginary_axis_roots(f)
    pairs = _complex_roots(integer, guesses, on_axis, (d - len(reals)) // 2 - len(on_axis))
    out = [complex(r, 0.0) for r in reals]
    for z in pairs + [complex(0.0, y) for y in on_axis]:
        out += [complex(z.real, -z.imag), complex(z.real, z.imag)]
    return out


def _refined_real_root(integer, lo, hi, guesses):
    """The isolating interval ``(lo, hi)`` of a simple real root shrunk to relative width ``POLE_RTOL``:
    around numpy's nearest estimate after exact Newton steps, verified by exact signs; else by bisection."""
    flo, fhi = float(lo), float(hi)
    near = sorted((z.real for z in guesses if math.isfinite(z.real)),
                  key=lambda g: max(flo - g, g - fhi, 0.0))
    for g in near[:2]:
        x = _newton(integer, Fraction(g), 0, real=True, rtol_bits=POLE_BITS + 3)
        if x is not None and lo < x[0] < hi:
            a, b = _bracket(integer, lo, hi, [x[0]], POLE_RTOL)
            if a == b or _narrow(a, b, POLE_RTOL):
                return a, b
    return _bisect(integer, lo, hi, POLE_RTOL)


def _scaled_horner(integer, a, b, e):
    """``f`` and ``f'`` at ``z = (a + b i) / 2^e`` (``e >= 0``), exactly, as Gaussian integers:
    ``f(z) = P / 2^(e n)`` and ``f'(z) = D / 2^(e (n - 1))``; returns ``(P, D)`` as ``(re, im)`` pairs."""
    pr, pi, dr, di = integer[0], 0, 0, 0
    for k, c in enumerate(integer[1:], start=1):
        # D_k = D_(k-1) w + P_(k-1) and P_k = P_(k-1) w + c_k 2^(e k), with w = a + b i
        dr, di = dr * a - di * b + pr, dr * b + di * a + pi
        pr, pi = pr * a - pi * b + (c << (e * k)), pr * b + pi * a
    return (pr, pi), (dr, di)


def _round_div(num, den):
    """``num / den`` rounded to the nearest integer (``den > 0``)."""
    return (2 * num + den) // (2 * den)


def _newton(integer, re, im, real=False, rtol_bits=POLE_BITS, max_steps=40):
    """Exact Newton steps on dyadic points ``(a + b i) / 2^e`` from ``re + i im`` until the disc
    ``|z - z_k| <= n |f(z_k) / f'(z_k)|`` (which holds a root of ``f``) has a radius within ``2^-rtol_bits``
    of each part (of the real part alone when ``real``). Returns ``(re, im, radius bound)`` as
    Fractions, or ``None`` when the steps do not get there."""
    n = len(integer) - 1
    re, im = Fraction(re), Fraction(im)
    if max(abs(re), abs(im)) == 0:
        return None
    e = max(0, 64 + rtol_bits - _log2(max(abs(re), abs(im))))
    a, b = round(re * (1 << e)), 0 if real else round(im * (1 << e))
    for _ in range(max_steps):
        small = abs(a) if real else min(abs(a), abs(b))
        if small == 0:
            return None
        # keep 64 bits below the tolerance on the smaller part (at most 4096 bits in all)
        shift = 64 + rtol_bits - small.bit_length()
        if shift > 0:
            a, b, e = a << shift, b << shift, e + shift
        elif shift < -64 and e > 0:
            shift = min(-shift - 32, e)
            a, b, e = _round_div(a, 1 << shift), _round_div(b, 1 << shift), e - shift
        if max(abs(a), abs(b)).bit_length() > 4096:
            return None
        (pr, pi), (dr, di) = _scaled_horner(integer, a, b, e)
        d2 = dr * dr + di * di
        if d2 == 0:
            return None
        small = abs(a) if real else min(abs(a), abs(b))
        # r <= t with r = n |P| / (2^e |D|) and t = 2^-rtol_bits small / 2^e, in integers
        if (n * n * (pr * pr + pi * pi)) << (2 * rtol_bits) <= small * small * d2:
            scale = 1 << e
            return Fraction(a, scale), Fraction(b, scale), Fraction(small, scale << rtol_bits)
        # w - P / D is the next point in units of 2^-e
        a -= _round_div(pr * dr + pi * di, d2)
        if not real:
            b -= _round_div(pi * dr - pr * di, d2)
    return None


def _step_at(integer, z):
    """``f(z) / f'(z)`` as a complex float, from an exact evaluation at the float ``z``."""
    size = max(abs(z.real), abs(z.imag))
    e = max(0, 60 - math.frexp(size)[1]) if size > 0 else 60
    a, b = int(math.ldexp(z.real, e)), int(math.ldexp(z.imag, e))
    (pr, pi), (dr, di) = _scaled_horner(integer, a, b, e)
    d2 = dr * dr + di * di
    if d2 == 0:
        return None
    try:
        return complex(math.ldexp((pr * dr + pi * di) / d2, -e), math.ldexp((pi * dr - pr * di) / d2, -e))
    except OverflowError:
        return None


def _aberth(integer, estimates, max_steps=60):
    """All roots by Aberth-Ehrlich iterations from ``estimates``, in floats but with ``f/f'`` evaluated
    exactly, so they converge where ``numpy.roots`` is off on an ill-conditioned polynomial."""
    z = np.array(estimates, dtype=complex)
    if len(z) != len(integer) - 1 or not np.all(np.isfinite(z)):
        return []
    done = [False] * len(z)
    for _ in range(max_steps):
        worst = 0.0
        for k in range(len(z)):
            if done[k]:
                continue
            w = _step_at(integer, complex(z[k]))
            if w is None:
                continue
            others = z[k] - np.delete(z, k)
            if np.any(others == 0):
                z[k] += 1e-8 * (abs(z[k]) + 1e-300) * (1 + 1j)
                worst = math.inf
                continue
            step = w / (1 - w * complex(np.sum(1.0 / others)))
            z[k] -= step
            done[k] = abs(step) < 1e-15 * abs(z[k])
            worst = max(worst, abs(step) / max(abs(z[k]), 1e-300))
        if worst < 1e-15:
            break
    return [complex(v) for v in z]


def _polyroots_estimates(integer, precision):
    """Every root by mpmath's ``polyroots`` at ``precision`` bits (``[]`` if it does not converge)."""

    with mpmath.workprec(precision):
        try:
            roots = mpmath.polyroots([mpmath.mpf(c) for c in integer], maxsteps=400, extraprec=precision)
        except mpmath.libmp.NoConvergence:
            return []
        return [complex(z) for z in roots]


def _complex_roots(integer, guesses, on_axis, count):
    """The ``count`` roots with ``Im z > 0`` off the imaginary axis, each part within ``POLE_RTOL``.

    Exact Newton steps from numpy's estimates (improved by Aberth-Ehrlich iterations with exact
    evaluation, then by mpmath's ``polyroots``, when those do not all converge); each root is proved
    by its disc ``|z - z_k| <= n |f/f'|(z_k)``, which holds a root: the discs are disjoint, clear of
    both axes (the real and the imaginary-axis roots are counted exactly) and as many as the roots
    left, so each holds exactly one.
    """
    if count <= 0:
        return []
    for method in ("numpy", "aberth", 128, 512):
        if method == "numpy":
            estimates = list(guesses)
        elif method == "aberth":
            estimates = _aberth(integer, guesses)
        else:
            estimates = _polyroots_estimates(integer, method)
        for y in on_axis:  # those roots are exact already
            for target in (1j * y, -1j * y):
                if estimates:
                    estimates.pop(min(range(len(estimates)), key=lambda i: abs(estimates[i] - target)))
        starts = [z for z in sorted(estimates, key=lambda z: -abs(z.imag))[: 2 * count] if z.imag > 0]
        found = [_newton(integer, Fraction(z.real), Fraction(z.imag)) for z in starts]
        if len(found) == count and all(found) and _disjoint(found):
            return [complex(rational_float(re), rational_float(im)) for re, im, _ in found]
    raise ArithmeticError("complex roots not refined to POLE_RTOL (mpmath's polyroots did not converge)")


def _disjoint(discs):
    for i, (ar, ai, at) in enumerate(discs):
        for br, bi, bt in discs[i + 1:]:
            if (ar - br) ** 2 + (ai - bi) ** 2 <= (at + bt) ** 2:
                return False
    return True


def _imaginary_axis_roots(f):
    """The ``y > 0`` with ``f(iy) = 0``, from ``gcd(Re f(iy), Im f(iy))`` over QQ, each within ``POLE_RTOL``."""
    low = list(reversed(f))  # low[k] multiplies s^k; i^k cycles 1, i, -1, -i
    re = [low[k] * (-1) ** (k // 2) if k % 2 == 0 else 0 for k in range(len(low))]
    im = [low[k] * (-1) ** (k // 2) if k % 2 == 1 else 0 for k in range(len(low))]
    g = qq_poly(list(reversed(re))).gcd(qq_poly(list(reversed(im))))
    if g.degree() <= 0:
        return []
    return sorted(rational_float((lo + hi) / 2) for lo, hi, _ in real_roots(g, lower=0, rel=POLE_RTOL) if hi > 0)


def number_text(value, digits=6) -> str:
    """A number with ``digits`` significant digits (``3.26``, not ``3.2600000000000002``).

    Examples
    --------
    >>> number_text(3.2600000000000002), number_text(-0.0), number_text(1e-170)
    ('3.26', '0', '1e-170')
    """
    text = f"{float(value):.{int(digits)}g}"
    return "0" if text == "-0" else text


def polynomial_text(coeffs, digits=6, var="s") -> str:
    """``c_n s^n + ... + c_0`` from coefficients highest power first (zero terms left out,
    unit coefficients written as the bare power).

    Parameters
    ----------
    coeffs : sequence of real
        Coefficients, highest power first.
    digits : int or None
        Significant digits of each coefficient (:func:`number_text`); ``None``
        writes the exact ``repr`` of each float (``1.0``, ``-27.0``), which
        round-trips: the form of the export's header and manifest.
    var : str
        Name of the variable.

    Returns
    -------
    str

    Examples
    --------
    >>> polynomial_text([-4.0, -4.0]), polynomial_text([1, 0, 2.5]), polynomial_text([0.0])
    ('-4 s - 4', 's^2 + 2.5', '0')
    >>> polynomial_text([-9.0, -27.0, -27.0], digits=None), polynomial_text([1, 0.1, 3e-17], digits=None)
    ('-9.0 s^2 - 27.0 s - 27.0', '1.0 s^2 + 0.1 s + 3e-17')
    """
    coeffs = list(coeffs)
    n = len(coeffs) - 1
    terms = []
    for i, c in enumerate(coeffs):
        if c == 0:
            continue
        p = n - i
        mag = repr(abs(float(c))) if digits is None else number_text(abs(float(c)), digits)
        power = "" if p == 0 else var if p == 1 else f"{var}^{p}"
        body = mag if p == 0 else (power if mag == "1" else f"{mag} {power}")
        terms.append(("- " if c < 0 else "+ ") + body)
    if not terms:
        return "0" if digits is not None else "0.0"
    text = " ".join(terms)
    return text[2:] if text.startswith("+ ") else "-" + text[2:]


def roots_text(groups, digits=6) -> str:
    """Roots with multiplicities, conjugate pairs written once: ``-2 (multiplicity 3), -1 +/- 2j``.

    ``groups`` is ``[(root, multiplicity)]`` as from :func:`polynomial_roots`.

    Examples
    --------
    >>> roots_text([(-1 - 2j, 1), (-1 + 2j, 1), (-3 + 0j, 2)])
    '-1 +/- 2j, -3 (multiplicity 2)'
    """
    parts = []
    for z, mult in groups:
        z = complex(z)
        if z.imag < 0:
            continue  # written with its conjugate
        text = number_text(z.real, digits)
        if z.imag > 0:
            text += f" +/- {number_text(z.imag, digits)}j"
        parts.append(text + (f" (multiplicity {mult})" if mult > 1 else ""))
    return ", ".join(parts) if parts else "none"
