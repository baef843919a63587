"""Exact certification of an outer loop ``G`` of order ``r`` against Criteria 1 and 2.

With ``G = N/D`` and the error dynamics ``e^(r) = G e``:

Criterion 1: the error dynamics are stable, i.e. every root of
``C(s) = s^r D(s) - N(s)`` lies in the open left half-plane. Decided exactly
with a Routh table over the rationals; common roots of ``N`` and ``D`` in the
closed right half-plane (unstable cancellations, hidden internal
instability) also fail it.

Criterion 2: ``|(iw)^r - G(iw)| > 1`` for every ``w >= 0`` (for ``r = 2``
the article's ``|G(iw) + w^2| > 1``, eq. 45; equality fails). Since
``(iw)^r - G(iw) = C(iw)/D(iw)``, it is equivalent to the real polynomial
``F(x) = |C(iw)|^2 - |D(iw)|^2`` in ``x = w^2`` being positive on
``[0, inf)``. The coefficients are exact rationals (those ``G`` was built
from, see :func:`flatdesign.control.outer_loop.exact_polynomials`, or the
exact values of its floats) and positivity is decided by Sturm root counting
over QQ, so no frequency grid can miss a narrow violation. The minimum is
evaluated exactly at its frequency and proved to within 1e-9 relative, both
itself and its distance from 1 (:mod:`flatdesign.control.ratio_minimum`);
its square root is taken without underflow.

Both criteria are linear: they say nothing about actuator limits.

:func:`certify_sampled` decides the same two questions for the loop as it
runs, sampled at ``Ts``: the spectral radius of the sampled error dynamics,
and the gain of the sampled disturbance filter on the unit circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from sympy import QQ
from sympy.polys.matrices import DomainMatrix

from flatdesign.control.outer_loop import (
    chain_zoh,
    check_order,
    derivative_names,
    discretize,
    exact_polynomials,
    sampled_error_matrix,
)
from flatdesign.control.polynomials import (
    fraction,
    fractions_of,
    number_text,
    poly_gcd,
    polynomial_roots,
    qq_poly,
    rational_float,
    rational_sqrt_float,
    roots_text,
)
from flatdesign.control.ratio_minimum import decide_above_one
from flatdesign.errors import ParameterTypeError, describe
from flatdesign.jsonio import json_ready

__all__ = ["SATURATION_NOTE", "Certificate", "SampledCertificate", "certify", "certify_sampled",
           "criterion2_expression", "criterion2_polynomials", "derivative_note", "is_hurwitz", "is_schur"]

# Display only (the verdicts are exact): a pole counts as "in Re(s) >= 0" in the
# failure text when its real part is above -this * max(1, |pole|).
RHP_DISPLAY_RTOL = 1e-9


def criterion2_expression(order=2):
    """The Criterion-2 magnitude as text: ``|G(iw) + w^2|`` for order 2, ``|(iw)^r - G(iw)|`` otherwise.

    Examples
    --------
    >>> criterion2_expression(2), criterion2_expression(3), criterion2_expression(1)
    ('|G(iw) + w^2|', '|(iw)^3 - G(iw)|', '|iw - G(iw)|')
    """
    order = check_order(order)
    if order == 2:
        return "|G(iw) + w^2|"
    return "|iw - G(iw)|" if order == 1 else f"|(iw)^{order} - G(iw)|"


def _char_text(order):
    return "s - G" if order == 1 else f"s^{order} - G"


def derivative_note(order):
    """What the improper part of ``G`` means for order ``r`` (stated in every certificate).

    Examples
    --------
    >>> derivative_note(1)
    'order 1: G must be proper (no derivative of the error is measured)'
    """
    order = check_order(order)
    if order == 1:
        return "order 1: G must be proper (no derivative of the error is measured)"
    derivs = derivative_names(order)
    terms = "its s term acts" if order == 2 else f"its s^j terms (j <= {order - 1}) act"
    return (f"order {order}: G may be improper by up to {order - 1} degree(s) because {terms} on the "
            f"measured error derivatives {derivs}, which come from the flat map of the measured state "
            "and the prolongation states")


SATURATION_NOTE = ("both criteria are linear: they certify the loop without actuator limits and say nothing "
                   "about saturation; a certified loop can still saturate and diverge (simulate the design)")


def _exact(coeffs):
    return [fraction(c) for c in coeffs]


def is_hurwitz(coeffs):
    """Exact test that every root of a real polynomial lies in Re(s) < 0.

    Routh table over the rationals: the polynomial is Hurwitz if and only if
    the first column has no zero and no sign change.

    Parameters
    ----------
    coeffs : sequence of float, int or Fraction
        Highest power first; the leading coefficient must be nonzero.

    Returns
    -------
    bool

    Examples
    --------
    >>> is_hurwitz([1, 2, 1]), is_hurwitz([1, 0, 1]), is_hurwitz([1, -1])
    (True, False, False)
    """
    c = _exact(coeffs)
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


def is_schur(coeffs):
    """Exact test that every root of a real polynomial lies strictly inside the unit circle.

    The Moebius map ``z = (1 + s)/(1 - s)`` takes the unit disc to
    ``Re(s) < 0``; ``q(s) = (1 - s)^n p((1 + s)/(1 - s))`` is tested with
    :func:`is_hurwitz` (a drop in degree means a root at ``z = -1``).

    Parameters
    ----------
    coeffs : sequence of float, int or Fraction
        Highest power first; the leading coefficient must be nonzero.

    Returns
    -------
    bool

    Examples
    --------
    >>> is_schur([1, -0.5]), is_schur([1, 1]), is_schur([1, 0, 0.25]), is_schur([1, -2.5, 1])
    (True, False, True, False)
    """
    c = _exact(coeffs)
    n = len(c) - 1
    plus, minus = qq_poly([1, 1]), qq_poly([-1, 1])
    q = qq_poly([0])
    for i, ck in enumerate(c):
        k = n - i  # ck multiplies z^k
        q += (plus**k * minus ** (n - k)).mul_ground(QQ(ck.numerator, ck.denominator))
    if q.degree() < n:
        return False
    return is_hurwitz(fractions_of(q))


def _abs2_on_axis(p):
    """``|P(iw)|^2`` as a QQ polynomial in ``x = w^2`` (``p`` highest first)."""
    low = list(reversed(p))  # low[k] multiplies s^k
    even = [low[k] * (-1) ** (k // 2) for k in range(0, len(low), 2)]
    odd = [low[k] * (-1) ** (k // 2) for k in range(1, len(low), 2)]
    A = qq_poly(list(reversed(even)) or [0])
    B = qq_poly(list(reversed(odd)) or [0])
    return A * A + qq_poly([1, 0]) * B * B


def _split_common(N, D):
    """``(g, N/g, D/g)`` with ``g = gcd(N, D)`` monic over QQ (``N != 0``)."""
    PN, PD = qq_poly(N), qq_poly(D)
    g = PN.gcd(PD)
    if g.degree() <= 0:
        return None, N, D
    return fractions_of(g), fractions_of(PN.exquo(g)), fractions_of(PD.exquo(g))


def _loop_polynomial(N, D, order):
    """``s^r D - N``, the continuous loop's characteristic polynomial from ``G = N/D`` (Fractions, highest first)."""
    out = list(D) + [Fraction(0)] * order
    offset = len(out) - len(N)
    for i, v in enumerate(N):
        out[offset + i] -= v
    while len(out) > 1 and out[0] == 0:
        out.pop(0)
    return out


def criterion2_polynomials(G, order=2):
    """``(R, S)`` with ``R = |C(iw)|^2`` and ``S = |D(iw)|^2`` over QQ in ``x = w^2``.

    Common factors of ``N`` and ``D`` are removed first, because the
    frequency response of ``G`` is that of the reduced fraction; then at a
    pole of ``G`` on the imaginary axis ``S = 0 < R``, so ``R - S > 0`` there
    is equivalent to ``|(iw)^r - G(iw)| = inf > 1`` and the squared form
    stays exact. Criterion 2 holds if and only if ``R - S > 0`` on ``[0, inf)``.

    Returns
    -------
    R, S : sympy.Poly
        Over ``QQ`` in ``x``.

    Examples
    --------
    >>> from flatdesign.control.outer_loop import pd_loop
    >>> R, S = criterion2_polynomials(pd_loop(1.25, 1.0))
    >>> (R - S).all_coeffs()
    [1, -3/2, 9/16]
    """
    order = check_order(order)
    N, D = exact_polynomials(G, order)
    if any(N):
        _, N, D = _split_common(N, D)
    return _abs2_on_axis(_loop_polynomial(N, D, order)), _abs2_on_axis(D)


def _minimum_and_margin(h2):
    """``(sqrt(h2), sqrt(h2) - 1)`` as floats, the margin without the cancellation of ``h - 1``."""
    if h2 is None:
        return math.inf, math.inf
    h = rational_sqrt_float(h2)
    return h, rational_float(h2 - 1) / (1.0 + h)


def threshold_text(value, margin, digits=6):
    """``value`` as text that never reads as the threshold 1 unless it is exactly 1.

    Criterion 2 is strict (``> 1`` passes, equality fails), so a minimum of ``1 + 1e-16`` is written
    ``1 + 1e-16``, not ``1``: when ``digits`` significant digits would put it at 1 or on the wrong
    side of it, the text is ``1 + margin`` or ``1 - |margin|`` (3 digits of the margin).

    Parameters
    ----------
    value : float
        The number (a minimum, or a gain).
    margin : float
        ``value - 1``, computed without cancellation; 0 exactly when ``value`` is exactly 1.
    digits : int
        Significant digits of ``value`` when those are enough.

    Returns
    -------
    str

    Examples
    --------
    >>> threshold_text(1.0, 1e-16), threshold_text(1.0000001, 1e-07), threshold_text(2.5, 1.5)
    ('1 + 1e-16', '1 + 1e-07', '2.5')
    >>> threshold_text(1.0, 0.0), threshold_text(0.99999999, -1e-08)
    ('1', '1 - 1e-08')
    """
    text = number_text(value, digits)
    if margin == 0 or not math.isfinite(value) or not math.isfinite(margin):
        return text
    shown = float(text)
    if shown != 1 and (shown > 1) == (margin > 0):
        return text
    return f"1 {'+' if margin > 0 else '-'} {number_text(abs(margin), 3)}"


def _criterion2(N, D, order):
    """Decide criterion 2 exactly; locate its minimum and violation bands."""
    if any(N):
        _, N, D = _split_common(N, D)
    R, S = _abs2_on_axis(_loop_polynomial(N, D, order)), _abs2_on_axis(D)
    ok, x_min, h2, x_bands = decide_above_one(R, S, 0, None)
    h_min, margin = _minimum_and_margin(h2)
    w_min = rational_sqrt_float(x_min)
    bands = tuple(sorted({(rational_sqrt_float(a), rational_sqrt_float(b)) for a, b in x_bands}))
    expr = criterion2_expression(order)
    if ok:
        reason = (f"{expr} > 1 for all w >= 0 (exact); minimum {threshold_text(h_min, margin)} "
                  f"at w = {number_text(w_min)} rad/s")
    else:
        where = ", ".join(f"[{number_text(a)}, {number_text(b)}]" for a, b in bands)
        reason = (f"{expr} <= 1 for w in {where} rad/s; minimum {threshold_text(h_min, margin)} "
                  f"at w = {number_text(w_min)} rad/s (equality counts as failure)")
    return ok, h_min, margin, w_min, bands, reason


def _flatten(groups):
    return tuple(z for z, m in groups for _ in range(m))


def _criterion1(N, D, order):
    C = _loop_polynomial(N, D, order)
    stable = is_hurwitz(C)
    groups = polynomial_roots(C)
    common_groups = []
    unstable_common = False
    if any(N):
        g, _, _ = _split_common(N, D)
        if g is not None:
            common_groups = polynomial_roots(g)
            unstable_common = not is_hurwitz(g)
    poles = _flatten(groups)
    decay = -max(p.real for p in poles) if poles else math.inf
    char = _char_text(order)
    if unstable_common:
        reason = (f"G has a pole/zero cancellation with Re(s) >= 0 at {roots_text(common_groups)}: "
                  "it hides an unstable mode of the error dynamics")
    elif stable:
        reason = f"all {len(poles)} roots of {char} lie in Re(s) < 0 (exact Routh test)"
        if common_groups:
            reason += f"; G has stable pole/zero cancellations at {roots_text(common_groups)}"
    else:
        bad = [(p, m) for p, m in groups if p.real >= -RHP_DISPLAY_RTOL * max(1.0, abs(p))]
        reason = f"{char} has roots in Re(s) >= 0 (exact Routh test)" + (f": {roots_text(bad)}" if bad else "")
    return stable and not unstable_common, groups, decay, common_groups, reason


@dataclass(frozen=True)
class Certificate:
    """Verdict of :func:`certify` for one outer loop ``G`` of order ``r``.

    Attributes
    ----------
    criterion1, criterion2 : bool
        Whether each criterion holds (decided exactly).
    criterion2_min : float
        ``min_w |(iw)^r - G(iw)|`` over ``w >= 0``, proved within 1e-9 relative of
        the exact minimum however small (:data:`~flatdesign.control.ratio_minimum.MIN_RTOL`
        on its square).
    criterion2_omega : float
        Frequency (rad/s) of that minimum.
    closed_loop_poles : tuple of complex
        Roots of ``s^r D - N``, sorted by real part, each repeated by its
        multiplicity; each part proved within
        :data:`~flatdesign.control.polynomials.POLE_RTOL` (2^-50) of the exact root.
    decay_rate : float
        ``-max Re(closed_loop_poles)``.
    criterion1_reason, criterion2_reason : str
        Why each criterion holds or fails.
    cancellations : tuple of complex
        Exact common roots of the numerator and denominator of ``G``.
    criterion2_margin : float
        ``criterion2_min - 1`` without the cancellation of the subtraction, proved within 1e-9
        relative of its exact value: its sign is the verdict (0 exactly for a minimum of exactly 1,
        which fails), so a pass by ``1e-16`` reads as one. ``nan`` when not given.
    criterion2_violations : tuple of (float, float)
        Frequency bands (rad/s) where ``|(iw)^r - G(iw)| <= 1``.
    num, den : tuple of float
        Coefficients of ``G``, highest power first.
    order : int
        Relative degree ``r`` of the channel.
    pole_multiplicities : tuple of (complex, int)
        The distinct closed-loop poles with their exact multiplicities
        (from the exact square-free factorization of ``s^r D - N``).
    derivative_note : str
        ``G`` may be improper by up to ``r - 1`` degrees: its derivative
        terms act on measured error derivatives.
    saturation_note : str
        Both criteria are linear and say nothing about actuator limits.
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
    order: int = 2
    pole_multiplicities: tuple = ()
    derivative_note: str = ""
    saturation_note: str = SATURATION_NOTE
    criterion2_margin: float = math.nan

    def __post_init__(self):
        for name in ("criterion1", "criterion2"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterTypeError(f"{name}: expected a bool, got {describe(getattr(self, name))}")
        for name in ("closed_loop_poles", "cancellations", "criterion2_violations", "num", "den",
                     "pole_multiplicities"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        object.__setattr__(self, "order", check_order(self.order))
        if not self.derivative_note:
            object.__setattr__(self, "derivative_note", derivative_note(self.order))

    @property
    def ok(self):
        """True when both criteria hold."""
        return self.criterion1 and self.criterion2

    @property
    def reasons(self):
        """``(criterion1_reason, criterion2_reason)``."""
        return (self.criterion1_reason, self.criterion2_reason)

    @property
    def notes(self):
        """``(derivative_note, saturation_note)``."""
        return (self.derivative_note, self.saturation_note)

    @property
    def poles_text(self):
        """The closed-loop poles as text, with exact multiplicities."""
        return roots_text(self.pole_multiplicities)

    def to_dict(self):
        """JSON-ready dictionary (complex numbers as ``[re, im]``, non-finite numbers as ``None``)."""
        return json_ready({
            "order": self.order,
            "criterion1": self.criterion1,
            "criterion2": self.criterion2,
            "criterion2_min": self.criterion2_min,
            "criterion2_margin": self.criterion2_margin,
            "criterion2_omega": self.criterion2_omega,
            "closed_loop_poles": [[p.real, p.imag] for p in self.closed_loop_poles],
            "pole_multiplicities": [[p.real, p.imag, m] for p, m in self.pole_multiplicities],
            "decay_rate": self.decay_rate,
            "criterion1_reason": self.criterion1_reason,
            "criterion2_reason": self.criterion2_reason,
            "cancellations": [[z.real, z.imag] for z in self.cancellations],
            "criterion2_violations": [[a, b] for a, b in self.criterion2_violations],
            "num": list(self.num),
            "den": list(self.den),
            "derivative_note": self.derivative_note,
            "saturation_note": self.saturation_note,
        })


def certify(G, order=2):
    """Certify an outer loop ``G`` of order ``r`` against Criteria 1 and 2 exactly.

    Parameters
    ----------
    G : control.TransferFunction
        Continuous SISO outer loop, improper by at most ``order - 1`` degrees.
        Exact coefficients recorded on ``G`` (by
        :func:`~flatdesign.control.outer_loop.make_outer_loop`, the chain
        helpers or the ``--tf`` parser) are used instead of its floats.
    order : int
        Relative degree ``r`` of the channel (``e^(r) = G e``), 1 to
        :data:`~flatdesign.control.outer_loop.MAX_ORDER`.

    Returns
    -------
    Certificate

    Examples
    --------
    >>> from flatdesign.control.outer_loop import pd_loop, pole_placement_loop
    >>> cert = certify(pd_loop(2.0, 2.0))      # G = -(2 + 2 s)
    >>> cert.criterion1, cert.criterion2, round(cert.criterion2_min, 6)
    (True, True, 2.0)
    >>> certify(pd_loop(1.25, 1.0)).criterion2   # touches 1 at w = sqrt(0.75)
    False
    >>> c3 = certify(pole_placement_loop(3, 2), order=3)
    >>> c3.ok, c3.criterion2_min, c3.criterion2_omega, c3.poles_text
    (True, 8.0, 0.0, '-2 (multiplicity 3)')
    """
    order = check_order(order)
    N, D = exact_polynomials(G, order)
    c1, groups, decay, common, reason1 = _criterion1(N, D, order)
    c2, h_min, margin, w_min, bands, reason2 = _criterion2(N, D, order)
    return Certificate(
        criterion1=bool(c1), criterion2=bool(c2), criterion2_min=h_min, criterion2_omega=w_min,
        criterion2_margin=margin, closed_loop_poles=_flatten(groups), decay_rate=decay, criterion1_reason=reason1,
        criterion2_reason=reason2, cancellations=_flatten(common), criterion2_violations=bands,
        num=tuple(float(v) for v in N), den=tuple(float(v) for v in D), order=order,
        pole_multiplicities=tuple(groups),
    )


# ---------------------------------------------------------------------------------------------
# Sampled certification


@dataclass(frozen=True)
class SampledCertificate:
    """Verdict of :func:`certify_sampled`: both criteria for the loop sampled at ``Ts``.

    Attributes
    ----------
    order : int
        Relative degree ``r``.
    sample_time : float
        ``Ts`` (s).
    method : str
        Discretization of the proper part of ``G`` (``zoh`` or ``tustin``).
    criterion1 : bool
        Every eigenvalue of the sampled error dynamics lies strictly inside
        the unit circle (decided exactly).
    spectral_radius : float
        Largest eigenvalue modulus (floating point, for display).
    criterion2 : bool
        The sampled disturbance filter ``W_f`` (disturbance added to the
        command and held over a sample, to the error at the samples) has
        gain below 1 on the unit circle: ``|1/W_f(e^{i w Ts})| > 1`` for
        ``w`` in ``[0, pi/Ts]`` (decided exactly; equality fails).
    criterion2_min : float
        ``min |1/W_f(e^{i w Ts})|`` over that band (``1/`` the peak gain), proved
        within 1e-9 relative of the exact minimum however small
        (:data:`~flatdesign.control.ratio_minimum.MIN_RTOL` on its square).
    criterion2_margin : float
        ``criterion2_min - 1`` without the cancellation of the subtraction, proved within 1e-9
        relative of its exact value: its sign is the verdict (0 exactly for a minimum of exactly 1,
        which fails), so a pass by ``1e-16`` reads as one. ``nan`` when not given.
    criterion2_omega : float
        Frequency (rad/s) of that minimum.
    criterion2_violations : tuple of (float, float)
        Frequency bands (rad/s) where ``|1/W_f| <= 1``.
    criterion1_reason, criterion2_reason : str
        Why each criterion holds or fails.
    closed_loop_poles : tuple of complex
        Eigenvalues of the sampled error dynamics (z-plane, floating point).
    saturation_note : str
        Both criteria are linear and say nothing about actuator limits.
    """

    order: int
    sample_time: float
    method: str
    criterion1: bool
    spectral_radius: float
    criterion2: bool
    criterion2_min: float
    criterion2_omega: float
    criterion2_violations: tuple
    criterion1_reason: str
    criterion2_reason: str
    closed_loop_poles: tuple = ()
    saturation_note: str = SATURATION_NOTE
    criterion2_margin: float = math.nan

    def __post_init__(self):
        for name in ("criterion1", "criterion2"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterTypeError(f"{name}: expected a bool, got {describe(getattr(self, name))}")
        for name in ("criterion2_violations", "closed_loop_poles"):
            object.__setattr__(self, name, tuple(getattr(self, name)))

    @property
    def ok(self):
        """True when both sampled criteria hold."""
        return self.criterion1 and self.criterion2

    def to_dict(self):
        """JSON-ready dictionary (non-finite numbers as ``None``)."""
        return json_ready({
            "order": self.order,
            "sample_time": self.sample_time,
            "method": self.method,
            "criterion1": self.criterion1,
            "spectral_radius": self.spectral_radius,
            "criterion2": self.criterion2,
            "criterion2_min": self.criterion2_min,
            "criterion2_margin": self.criterion2_margin,
            "criterion2_omega": self.criterion2_omega,
            "criterion2_violations": [[a, b] for a, b in self.criterion2_violations],
            "criterion1_reason": self.criterion1_reason,
            "criterion2_reason": self.criterion2_reason,
            "closed_loop_poles": [[p.real, p.imag] for p in self.closed_loop_poles],
            "saturation_note": self.saturation_note,
        })


def _sampled_loop_exact(loop):
    """Exact closed-loop matrix ``M`` and disturbance column ``B`` of the sampled error dynamics.

    The chain's ZOH matrices are computed exactly from the rational value of
    ``Ts``; the controller matrices are the exact values of their floats.
    """
    r, n = loop.order, loop.n_states
    phi, gamma = chain_zoh(r, Fraction(loop.Ts))
    q = np.vectorize(fraction, otypes=[object])
    Ad, Bd, Cd = q(loop.Ad), q(loop.Bd), q(loop.Cd)
    feedback = [fraction(loop.Dd[0, 0])] + [fraction(k) for k in loop.k_derivatives]
    size = r + n
    M = [[Fraction(0)] * size for _ in range(size)]
    for i in range(r):
        for j in range(r):
            M[i][j] = phi[i][j] + gamma[i] * feedback[j]
        for j in range(n):
            M[i][r + j] = gamma[i] * Cd[0, j]
    for i in range(n):
        M[r + i][0] = Bd[i, 0]
        for j in range(n):
            M[r + i][r + j] = Ad[i, j]
    B = list(gamma) + [Fraction(0)] * n
    return M, B


def _matrix_charpoly(M):
    """``det(zI - M)`` of a square matrix of Fractions, exactly over QQ (Fractions, highest first)."""
    size = len(M)
    dm = DomainMatrix([[QQ(v.numerator, v.denominator) for v in row] for row in M], (size, size), QQ)
    return [Fraction(int(c.numerator), int(c.denominator)) for c in dm.charpoly()]


def _abs2_on_circle(p):
    """``|P(e^{i theta})|^2`` as a QQ polynomial in ``u = 1 - cos(theta)`` (``u`` in ``[0, 2]``).

    ``|P|^2 = a_0 + 2 sum_m a_m cos(m theta)`` with the autocorrelation
    ``a_m = sum_j p_j p_{j+m}``, and ``cos(m theta) = T_m(1 - u)`` (Chebyshev).
    """
    coeffs = list(p)
    n = len(coeffs)
    c = qq_poly([-1, 1])  # cos(theta) = 1 - u
    t_prev, t_cur = qq_poly([1]), c
    out = qq_poly([sum(v * v for v in coeffs)])
    for m in range(1, n):
        a_m = 2 * sum(coeffs[j] * coeffs[j + m] for j in range(n - m))
        out += t_cur.mul_ground(QQ(a_m.numerator, a_m.denominator))
        t_prev, t_cur = t_cur, (c * t_cur).mul_ground(2) - t_prev
    return out


def _u_to_omega(Ts):
    def convert(u):
        # theta = 2 asin(sqrt(u/2)): accurate at low frequency, where u is tiny.
        return 2.0 * math.asin(min(1.0, rational_sqrt_float(Fraction(u) / 2))) / Ts
    return convert


def certify_sampled(G, Ts, method="zoh", order=2):
    """Certify the outer loop as it runs, sampled at ``Ts``: both criteria for the sampled loop.

    The chain of ``r`` integrators is discretized exactly with ZOH (the
    command is held over a sample) and closed with the
    :class:`~flatdesign.control.outer_loop.DiscreteOuterLoop` of ``G``
    (``discretize(G, Ts, method, order)``).

    * Sampled Criterion 1: every eigenvalue of the closed-loop matrix lies
      strictly inside the unit circle. Decided exactly (:func:`is_schur` on
      its characteristic polynomial over QQ); the spectral radius is
      reported in floating point.
    * Sampled Criterion 2: the sampled disturbance filter ``W_f(z)`` (a
      disturbance added to the command, held over a sample, to the error
      ``e`` at the samples; the sampled counterpart of ``1/(s^r - G)``) has
      gain below 1 on the unit circle, i.e. ``|1/W_f(e^{i w Ts})| > 1``
      for ``w`` in ``[0, pi/Ts]``.

    Criterion 2 is decided exactly for the float matrices the controller
    runs (their exact rational values) and the exact ZOH chain at the
    rational value of ``Ts``: with ``W_f = P/Q`` (``Q = det(zI - M)``,
    ``P = det(zI - M + B C) - Q``, computed over QQ), ``|Q|^2 - |P|^2`` on
    the unit circle is a polynomial in ``u = 1 - cos(w Ts)`` whose
    positivity on ``[0, 2]`` is decided by exact real-root isolation. The
    minimum is evaluated exactly at its critical point and proved to 1e-9
    relative (:func:`~flatdesign.control.ratio_minimum.minimum_of_ratio`); the frequency comes from
    ``u`` by the half-angle formula, without the cancellation of ``1 - cos`` at low frequency.

    Parameters
    ----------
    G : control.TransferFunction
        Outer loop, improper by at most ``order - 1`` degrees.
    Ts : float
        Sample time (s), > 0.
    method : {'zoh', 'tustin'}
        Discretization of the proper part of ``G``.
    order : int
        Relative degree ``r``.

    Returns
    -------
    SampledCertificate

    Examples
    --------
    >>> from flatdesign.control.outer_loop import pd_loop
    >>> cert = certify_sampled(pd_loop(2.0, 2.0), 0.01)
    >>> cert.ok, round(cert.criterion2_min, 2), round(cert.spectral_radius, 4)
    (True, 2.0, 0.99)
    >>> certify_sampled(pd_loop(2.0, 2.0), 1.5).criterion1   # too slow a sample rate
    False
    """
    order = check_order(order)
    loop = discretize(G, Ts, method, order)
    Ts = loop.Ts
    M, B = _sampled_loop_exact(loop)
    Q = _matrix_charpoly(M)
    closed = [row[:] for row in M]
    for i, b in enumerate(B):
        closed[i][0] -= b  # M - B C with C = e_1^T (the output is e)
    P = [a - b for a, b in zip(_matrix_charpoly(closed), Q)]
    stable = is_schur(Q)
    eig = np.linalg.eigvals(sampled_error_matrix(G, Ts, method, order))
    rho = float(np.max(np.abs(eig)))
    poles = tuple(sorted((complex(z) for z in eig), key=lambda z: (-abs(z), z.imag)))
    if stable:
        reason1 = (f"all {len(Q) - 1} eigenvalues of the sampled error dynamics lie inside the unit circle "
                   f"(exact Schur test); spectral radius {number_text(rho, 9)}")
    else:
        reason1 = (f"the sampled error dynamics at Ts = {number_text(Ts)} s are not stable (exact Schur test); "
                   f"spectral radius {number_text(rho, 9)}")

    P, Q_red = _strip_leading(P), Q
    if any(P):
        g = poly_gcd(P, Q)
        if len(g) > 1:
            P = fractions_of(qq_poly(P).exquo(qq_poly(g)))
            Q_red = fractions_of(qq_poly(Q).exquo(qq_poly(g)))
    A2, B2 = _abs2_on_circle(Q_red), _abs2_on_circle(P)
    ok2, u_min, h2, u_bands = decide_above_one(A2, B2, 0, 2)
    to_omega = _u_to_omega(Ts)
    h_min, margin = _minimum_and_margin(h2)
    w_min = to_omega(u_min)
    bands = tuple(sorted({(to_omega(a), to_omega(b)) for a, b in u_bands}))
    nyquist = number_text(math.pi / Ts)
    if ok2:
        gain = 1.0 / h_min if h_min else math.inf
        reason2 = (f"|1/W_f(e^(i w Ts))| > 1 for all w in [0, {nyquist}] rad/s (exact); minimum "
                   f"{threshold_text(h_min, margin)} at w = {number_text(w_min)} rad/s (peak disturbance gain "
                   f"{threshold_text(gain, -margin / h_min)})")
    else:
        where = ", ".join(f"[{number_text(a)}, {number_text(b)}]" for a, b in bands)
        reason2 = (f"|1/W_f(e^(i w Ts))| <= 1 for w in {where} rad/s; minimum {threshold_text(h_min, margin)} at "
                   f"w = {number_text(w_min)} rad/s (equality counts as failure)")
    return SampledCertificate(
        order=order, sample_time=Ts, method=loop.method, criterion1=bool(stable), spectral_radius=rho,
        criterion2=bool(ok2), criterion2_min=h_min, criterion2_omega=w_min, criterion2_violations=bands,
        criterion2_margin=margin,
        criterion1_reason=reason1, criterion2_reason=reason2, closed_loop_poles=poles,
    )


def _strip_leading(values):
    values = list(values)
    while len(values) > 1 and values[0] == 0:
        values.pop(0)
    return values
