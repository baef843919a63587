"""Linear outer loop of the flatness-based tracking controller, for any relative degree ``r``.

Per flat-output channel the plant is linearized into ``y^(r) = v`` and the
outer loop computes ``v = y_d^(r) + G(s)[y - y_d]``, so the tracking error
``e = y - y_d`` obeys ``e^(r) = G e`` (article eqs. 38-40 for its kinematic
robot, where ``r = 2``). ``G`` is a continuous-time SISO
:class:`control.TransferFunction`.

``G`` may be improper by up to ``r - 1`` degrees: write
``G = G_p(s) + k_1 s + ... + k_{r-1} s^{r-1}`` with ``G_p`` proper; the term
``k_j s^j`` is realized as ``k_j e^(j)`` from the *measured* error
derivatives ``e', ..., e^(r-1)``, which come from the flat map of the
measured state and the prolongation states (the article's robot gets
``y' = u n(theta)``). Only ``G_p`` has a state. A PD loop for ``r = 2`` is
``G = -(kp + kd s)``; a chain loop for order ``r`` is
``G = -(k_0 + k_1 s + ... + k_{r-1} s^{r-1}) - k_i/s``.

This module builds and validates ``G`` (keeping the exact rational values
of its coefficients when they are given, see :func:`exact_polynomials`),
splits it into a proper part plus derivative gains, discretizes it for a
sampled controller and builds the continuous and sampled error dynamics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from typing import NamedTuple

import control
import numpy as np

from flatdesign.control.polynomials import fraction, poly_divmod
from flatdesign.errors import ParameterError, ParameterTypeError, TransferFunctionError, describe
from flatdesign.limits import MAX_ORDER
from flatdesign.validation import check_int, check_real, describe_number

__all__ = [
    "DISCRETIZATION_METHODS", "MAX_COEFFICIENT_BITS", "MAX_DEGREE", "MAX_ORDER",
    "DiscreteOuterLoop", "ExactCoefficients", "SampledStability",
    "chain_loop", "chain_zoh", "check_order", "derivative_names", "discretize", "error_system", "exact_polynomials",
    "make_outer_loop", "outer_loop_polynomials", "pd_from_natural_frequency", "pd_loop",
    "pid_from_natural_frequency", "pid_loop", "pole_placement_loop", "sampled_error_matrix",
    "sampled_error_stability", "split_improper",
]

DISCRETIZATION_METHODS = ("zoh", "tustin")
#: Largest degree of the numerator or denominator of ``G``. Exact certification
#: costs grow fast with the degree (degree 800 took 181 s); at 20 it stays well under a second.
MAX_DEGREE = 20
#: Largest bit length of the numerator or denominator of an exact rational coefficient.
MAX_COEFFICIENT_BITS = 4096
# Normalized coefficients beyond this overflow when squared in Criterion 2's polynomial.
MAX_NORMALIZED_COEFFICIENT = 1e150
# A coefficient list longer than this is rejected before each entry is checked
# (leading zeros are allowed, but the work stays bounded).
_MAX_RAW_COEFFICIENTS = 10 * (MAX_DEGREE + 1)
# Name of the attribute that carries the exact coefficients on a TransferFunction.
_EXACT_ATTRIBUTE = "exact_coefficients"

_ORDINALS = ("zeroth", "first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth",
             "ninth", "tenth")


class ExactCoefficients(NamedTuple):
    """Exact rational coefficients of ``G = num/den`` (tuples of Fractions, highest power first)."""

    num: tuple
    den: tuple


def _exact_scalar(name, value, *, positive=False):
    """``(float, Fraction)`` of a finite real number, or an error naming ``name``.

    On top of :func:`~flatdesign.validation.check_real`: the exact value must
    fit in :data:`MAX_COEFFICIENT_BITS` bits and must not underflow to 0 as a float.
    """
    out = check_real(name, value)
    exact = fraction(value)
    if max(exact.numerator.bit_length(), exact.denominator.bit_length()) > MAX_COEFFICIENT_BITS:
        raise ParameterError(f"{name}: expected a number of at most {MAX_COEFFICIENT_BITS} bits in numerator and "
                             f"denominator (this one is too large or too finely specified), "
                             f"got {describe_number(value)}")
    if exact != 0 and out == 0.0:
        raise ParameterError(f"{name}: expected a number representable as a float, got {describe_number(value)} "
                             "(it would underflow to 0)")
    if positive:
        check_real(name, value, positive=True)
    return out, exact


def check_order(order):
    """``order`` (the relative degree ``r``) as an int in ``[1, MAX_ORDER]``.

    Examples
    --------
    >>> check_order(3)
    3
    """
    return check_int("order", order, minimum=1, maximum=MAX_ORDER)


def _coefficients(name, coeffs):
    """Validate a highest-power-first coefficient sequence; strip leading zeros.

    Returns ``(floats, fractions)``: a float array and the exact values.
    """
    if isinstance(coeffs, (str, bytes)) or not hasattr(coeffs, "__len__"):
        raise ParameterTypeError(
            f"{name}: expected a sequence of real coefficients, got {describe(coeffs)}"
        )
    if isinstance(coeffs, np.ndarray) and coeffs.ndim != 1:
        raise TransferFunctionError(f"{name}: expected a one-dimensional sequence of coefficients, got shape {coeffs.shape}")
    if len(coeffs) > _MAX_RAW_COEFFICIENTS:
        raise TransferFunctionError(
            f"{name}: expected at most {MAX_DEGREE + 1} coefficients (degree <= MAX_DEGREE = {MAX_DEGREE}), "
            f"got {len(coeffs)}")
    values = coeffs.tolist() if isinstance(coeffs, np.ndarray) else list(coeffs)
    if not values:
        raise TransferFunctionError(f"{name}: expected at least one coefficient, got none")
    pairs = [_exact_scalar(f"{name}[{i}]", c) for i, c in enumerate(values)]
    first = next((i for i, (_, q) in enumerate(pairs) if q != 0), len(pairs) - 1)
    pairs = pairs[first:]
    floats = np.array([f for f, _ in pairs], dtype=float)
    exact = [q for _, q in pairs]
    if exact == [0]:
        floats = np.zeros(1)
    if len(exact) - 1 > MAX_DEGREE:
        raise TransferFunctionError(
            f"{name}: expected a degree of at most MAX_DEGREE = {MAX_DEGREE}, got {len(exact) - 1}")
    return floats, exact


def _ordinal(n):
    return _ORDINALS[n] if n < len(_ORDINALS) else f"{n}th"


def _check_degrees(num, den, order):
    if not np.any(den):
        raise TransferFunctionError("G denominator must not be the zero polynomial")
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        scaled = np.concatenate([num, den]) / den[0]
    if not np.all(np.isfinite(scaled)) or np.max(np.abs(scaled)) > MAX_NORMALIZED_COEFFICIENT:
        raise TransferFunctionError(
            f"G coefficients divided by the leading denominator coefficient must stay within "
            f"+-{MAX_NORMALIZED_COEFFICIENT:g}, got a largest ratio of {np.max(np.abs(scaled)):.3g}")
    excess = len(num) - len(den)
    if np.any(num) and excess > order - 1:
        why = ("for order 1 G must be proper: no derivative of the error is measured" if order == 1 else
               f"its s^j terms act on the measured {derivative_names(order)}")
        raise TransferFunctionError(
            f"G may be improper by at most order - 1 = {order - 1} degree(s) for order {order} ({why}), "
            f"got numerator degree {len(num) - 1} and denominator degree {len(den) - 1}: this would need "
            f"the {_ordinal(excess)} derivative of the error"
        )


def derivative_names(order):
    """The measured error derivatives of an order-``r`` channel as text (``e', e''`` for order 3).

    Examples
    --------
    >>> derivative_names(2), derivative_names(4)
    ("e'", "e', e'', e^(3)")
    """
    order = check_order(order)
    names = ["e'", "e''"] + [f"e^({j})" for j in range(3, order)]
    return ", ".join(names[: order - 1]) or "none"


def _attach_exact(G, num, den):
    setattr(G, _EXACT_ATTRIBUTE, ExactCoefficients(tuple(num), tuple(den)))
    return G


def make_outer_loop(num, den, order=2):
    """Build and validate ``G = num/den``, coefficients highest power first.

    Coefficients may be ints, floats or :class:`fractions.Fraction`; their
    exact rational values are kept on ``G`` (see :func:`exact_polynomials`)
    so that :func:`~flatdesign.control.certification.certify` decides on the
    numbers given, not on their float roundings.

    Parameters
    ----------
    num, den : sequence of real
        Numerator and denominator coefficients; degrees at most
        :data:`MAX_DEGREE` and ``deg num <= deg den + order - 1``.
    order : int
        Relative degree ``r`` of the channel, 1 to :data:`MAX_ORDER`.

    Returns
    -------
    control.TransferFunction

    Raises
    ------
    TransferFunctionError
        Improper by more than ``order - 1`` degrees, degree above
        :data:`MAX_DEGREE`, zero denominator, coefficients out of range.

    Examples
    --------
    >>> G = make_outer_loop([-2.0, -2.0], [1.0])   # -(2 + 2 s)
    >>> outer_loop_polynomials(G)[0].tolist()
    [-2.0, -2.0]
    >>> G3 = make_outer_loop([-6, -12, -8], [1], order=3)   # -(8 + 12 s + 6 s^2)
    >>> exact_polynomials(G3, order=3)[0]
    [Fraction(-6, 1), Fraction(-12, 1), Fraction(-8, 1)]
    """
    order = check_order(order)
    num_f, num_q = _coefficients("num", num)
    den_f, den_q = _coefficients("den", den)
    _check_degrees(num_f, den_f, order)
    return _attach_exact(control.tf(num_f, den_f), num_q, den_q)


def _validated(G, order):
    order = check_order(order)
    if not isinstance(G, control.TransferFunction):
        raise ParameterTypeError(f"G: expected a control.TransferFunction, got {describe(G)}")
    if G.ninputs != 1 or G.noutputs != 1:
        raise TransferFunctionError(
            f"G: expected a SISO transfer function, got {G.noutputs} outputs and {G.ninputs} inputs"
        )
    if G.dt not in (0, None):
        raise TransferFunctionError(f"G: expected a continuous-time transfer function, got dt={G.dt!r}")
    num_f, num_q = _coefficients("G numerator", np.asarray(G.num[0][0], dtype=float))
    den_f, den_q = _coefficients("G denominator", np.asarray(G.den[0][0], dtype=float))
    _check_degrees(num_f, den_f, order)
    return num_f, den_f, num_q, den_q


def outer_loop_polynomials(G, order=2):
    """Validated ``(num, den)`` float arrays of ``G`` (highest power first).

    Raises :class:`~flatdesign.errors.TransferFunctionError` when ``G`` is
    not a continuous-time SISO transfer function with finite coefficients,
    a nonzero denominator, degrees at most :data:`MAX_DEGREE` and at most
    ``order - 1`` degrees of improperness.

    Examples
    --------
    >>> num, den = outer_loop_polynomials(pd_loop(1.0, 2.0))
    >>> num.tolist(), den.tolist()
    ([-2.0, -1.0], [1.0])
    """
    num_f, den_f, _, _ = _validated(G, order)
    return num_f, den_f


def exact_polynomials(G, order=2):
    """Exact ``(num, den)`` of ``G`` as lists of Fractions, highest power first.

    When ``G`` was built by :func:`make_outer_loop` (or the helpers and the
    ``--tf`` parser that use it) from exact numbers, those are returned, so
    ``-(2501/100 + s/5)`` is certified with the coefficient 2501/100 itself
    rather than the float nearest to it. The record is used only while the
    float coefficients of ``G`` still are its roundings; otherwise, and for
    any other ``G``, the exact values of the float coefficients are returned.

    Examples
    --------
    >>> from fractions import Fraction
    >>> exact_polynomials(make_outer_loop([Fraction(-1, 10)], [1]))[0]
    [Fraction(-1, 10)]
    >>> exact_polynomials(control.tf([-0.1], [1]))[0][0] == Fraction(0.1) * -1
    True
    """
    num_f, den_f, num_q, den_q = _validated(G, order)
    record = getattr(G, _EXACT_ATTRIBUTE, None)
    if isinstance(record, ExactCoefficients):
        rec_num, rec_den = _strip(record.num), _strip(record.den)
        if ([float(q) for q in rec_num] == num_f.tolist() and [float(q) for q in rec_den] == den_f.tolist()
                and all(isinstance(q, Fraction) for q in rec_num + rec_den)):
            return rec_num, rec_den
    return num_q, den_q


def _strip(values):
    values = list(values)
    while len(values) > 1 and values[0] == 0:
        values.pop(0)
    return values


def pd_loop(kp, kd):
    """PD outer loop ``G = -(kp + kd s)`` (order 2).

    The error dynamics are ``e'' + kd e' + kp e = 0``: Criterion 1 holds for
    ``kp, kd > 0``. Exact inputs (ints, Fractions) stay exact for the certifier.

    Parameters
    ----------
    kp : real
        Gain on the error ``e`` (1/s^2).
    kd : real
        Gain on the error rate ``e'`` (1/s), realized from the measured ``e'``.

    Returns
    -------
    control.TransferFunction
        ``G``, with its exact coefficients recorded (see :func:`exact_polynomials`).

    Raises
    ------
    flatdesign.errors.ParameterTypeError
        A gain that is not a real number.
    flatdesign.errors.ParameterError
        A gain that is not finite, or beyond :data:`MAX_COEFFICIENT_BITS`.

    Examples
    --------
    >>> print(pd_loop(4.0, 2.0).num[0][0])
    [-2. -4.]
    """
    _, kp = _exact_scalar("kp", kp)
    _, kd = _exact_scalar("kd", kd)
    return make_outer_loop([-kd, -kp], [1])


def pid_loop(kp, ki, kd):
    """PID outer loop ``G = -(kp + ki/s + kd s) = -(kd s^2 + kp s + ki)/s`` (order 2).

    The error dynamics are ``s^3 + kd s^2 + kp s + ki`` (times ``1/s``).
    Exact inputs (ints, Fractions) stay exact for the certifier.

    Parameters
    ----------
    kp : real
        Gain on the error ``e`` (1/s^2).
    ki : real
        Gain on the integral of the error (1/s^3).
    kd : real
        Gain on the error rate ``e'`` (1/s), realized from the measured ``e'``.

    Returns
    -------
    control.TransferFunction
        ``G``, with its exact coefficients recorded (see :func:`exact_polynomials`).

    Raises
    ------
    flatdesign.errors.ParameterTypeError
        A gain that is not a real number.
    flatdesign.errors.ParameterError
        A gain that is not finite, or beyond :data:`MAX_COEFFICIENT_BITS`.

    Examples
    --------
    >>> print(pid_loop(3.0, 1.0, 3.0).den[0][0])
    [1. 0.]
    """
    _, kp = _exact_scalar("kp", kp)
    _, ki = _exact_scalar("ki", ki)
    _, kd = _exact_scalar("kd", kd)
    return make_outer_loop([-kd, -kp, -ki], [1, 0])


def pd_from_natural_frequency(wn, zeta):
    """PD loop whose error dynamics are ``s^2 + 2 zeta wn s + wn^2``.

    ``s^2 - G = s^2 + kd s + kp``, hence ``kp = wn^2`` and ``kd = 2 zeta wn``.

    Examples
    --------
    >>> print(pd_from_natural_frequency(2.0, 1.0).num[0][0])
    [-4. -4.]
    """
    wn = check_real("wn", wn, "rad/s", positive=True)
    zeta = check_real("zeta", zeta, positive=True)
    return pd_loop(wn * wn, 2.0 * zeta * wn)


def pid_from_natural_frequency(wn, zeta, alpha=1.0):
    """PID loop with error poles at ``(s^2 + 2 zeta wn s + wn^2)(s + alpha wn)``.

    ``s^2 - G = (s^3 + kd s^2 + kp s + ki)/s``; matching coefficients gives
    ``kd = (2 zeta + alpha) wn``, ``kp = (1 + 2 zeta alpha) wn^2`` and
    ``ki = alpha wn^3``. The closed-loop decay rate is ``wn * min(zeta, alpha)``
    for ``zeta <= 1``.

    Parameters
    ----------
    wn : float
        Natural frequency of the quadratic factor (rad/s), > 0.
    zeta : float
        Its damping ratio, > 0.
    alpha : float
        The real pole at ``-alpha wn``, relative to ``wn``; > 0.

    Returns
    -------
    control.TransferFunction
        The PID loop of :func:`pid_loop` with those gains (floats).

    Raises
    ------
    flatdesign.errors.ParameterError
        ``wn``, ``zeta`` or ``alpha`` not finite and > 0.

    Examples
    --------
    >>> print(pid_from_natural_frequency(1.0, 1.0, alpha=1.0).num[0][0])
    [-3. -3. -1.]
    """
    wn = check_real("wn", wn, "rad/s", positive=True)
    zeta = check_real("zeta", zeta, positive=True)
    alpha = check_real("alpha", alpha, positive=True)
    return pid_loop((1.0 + 2.0 * zeta * alpha) * wn**2, alpha * wn**3, (2.0 * zeta + alpha) * wn)


def chain_loop(gains, ki=0.0):
    """Chain loop ``G = -(k_0 + k_1 s + ... + k_{r-1} s^{r-1}) - ki/s`` for order ``r = len(gains)``.

    The error dynamics are ``s^r + k_{r-1} s^{r-1} + ... + k_0`` (times
    ``s``, plus ``ki``, with the integral term). Exact inputs (ints,
    Fractions) stay exact for the certifier.

    Parameters
    ----------
    gains : sequence of real
        ``(k_0, ..., k_{r-1})``: gains on ``e, e', ..., e^(r-1)``; 1 to
        :data:`MAX_ORDER` of them.
    ki : real
        Integral gain; 0 gives a polynomial ``G`` (no integrator state).

    Returns
    -------
    control.TransferFunction

    Examples
    --------
    >>> G = chain_loop([8, 12, 6])          # error poles (s + 2)^3
    >>> G.num[0][0].tolist(), G.den[0][0].tolist()
    ([-6.0, -12.0, -8.0], [1.0])
    >>> chain_loop([3, 3], ki=1).den[0][0].tolist()
    [1.0, 0.0]
    """
    if isinstance(gains, (str, bytes)) or not hasattr(gains, "__len__"):
        raise ParameterTypeError(f"gains: expected a sequence of real numbers, got {describe(gains)}")
    gains = list(gains)
    if not 1 <= len(gains) <= MAX_ORDER:
        raise ParameterError(f"gains: expected 1 to {MAX_ORDER} gains (k_0 ... k_(r-1)), got {len(gains)}")
    exact = [_exact_scalar(f"gains[{i}]", k)[1] for i, k in enumerate(gains)]
    _, ki = _exact_scalar("ki", ki)
    num = [-k for k in reversed(exact)]
    if ki == 0:
        return make_outer_loop(num, [1], order=len(exact))
    return make_outer_loop(num + [-ki], [1, 0], order=len(exact))


def pole_placement_loop(order, lam, integral=False):
    """Chain loop with every error pole at ``-lam``.

    Without the integral term the error polynomial ``s^r - G`` is
    ``(s + lam)^r``, so ``k_j = C(r, j) lam^(r-j)``. With it, ``s^r - G`` is
    ``(s + lam)^(r+1) / s``: ``ki = lam^(r+1)`` and
    ``k_j = C(r+1, j+1) lam^(r-j)``. The gains are computed exactly from the
    value of ``lam``, so the pole has exactly multiplicity ``r`` (or ``r+1``).

    Parameters
    ----------
    order : int
        Relative degree ``r``, 1 to :data:`MAX_ORDER`.
    lam : real
        Pole magnitude, > 0 (1/s).
    integral : bool
        Add the integral term ``-ki/s``.

    Returns
    -------
    control.TransferFunction

    Examples
    --------
    >>> pole_placement_loop(3, 2).num[0][0].tolist()      # -(8 + 12 s + 6 s^2)
    [-6.0, -12.0, -8.0]
    >>> G = pole_placement_loop(2, 3, integral=True)      # -(27 + 27/s + 9 s)
    >>> G.num[0][0].tolist()
    [-9.0, -27.0, -27.0]
    """
    order = check_order(order)
    _, lam = _exact_scalar("lam", lam, positive=True)
    if not isinstance(integral, (bool, np.bool_)):
        raise ParameterTypeError(f"integral: expected a bool, got {describe(integral)}")
    if integral:
        gains = [math.comb(order + 1, j + 1) * lam ** (order - j) for j in range(order)]
        return chain_loop(gains, ki=lam ** (order + 1))
    return chain_loop([math.comb(order, j) * lam ** (order - j) for j in range(order)])


def split_improper(G, order=2):
    """Split ``G = G_p(s) + k_1 s + ... + k_{order-1} s^(order-1)`` with ``G_p`` proper.

    The division is exact over the rationals (on the exact coefficients of
    ``G``), then rounded.

    Parameters
    ----------
    G : control.TransferFunction
        Outer loop, improper by at most ``order - 1`` degrees.
    order : int
        Relative degree ``r``.

    Returns
    -------
    G_p : control.TransferFunction
        Proper part, same denominator as ``G``.
    k : tuple of float
        ``(k_1, ..., k_{order-1})``: gains on ``e', ..., e^(order-1)``
        (zeros where ``G`` has no such term; empty for order 1).

    Examples
    --------
    >>> G_p, k = split_improper(pid_loop(3.0, 1.0, 2.0))
    >>> k, G_p.num[0][0].tolist()
    ((-2.0,), [-3.0, -1.0])
    >>> split_improper(chain_loop([8, 12, 6]), order=3)[1]
    (-12.0, -6.0)
    """
    order = check_order(order)
    num, den = exact_polynomials(G, order)
    quotient, remainder = poly_divmod(num, den)
    low = list(reversed(quotient))  # low[j] multiplies s^j
    k = tuple(float(low[j]) if j < len(low) else 0.0 for j in range(1, order))
    # G_p = q_0 + remainder/den = (q_0 den + remainder)/den, exact.
    q0 = low[0] if low else Fraction(0)
    width = len(den)
    padded = [Fraction(0)] * (width - len(remainder)) + list(remainder)
    num_p = _strip([q0 * d + r for d, r in zip(den, padded)])
    G_p = control.tf([float(c) for c in num_p], [float(c) for c in den])
    return _attach_exact(G_p, num_p, den), k


@dataclass(frozen=True, eq=False)
class DiscreteOuterLoop:
    """Sampled outer loop for one flat-output channel of order ``r``.

    The controller computes ``v = y_d^(r) + Cd xi + Dd e + sum_j k_j e^(j)``
    (``j = 1 .. r-1``, ``k_derivatives = (k_1, ..., k_{r-1})``) and updates
    ``xi_next = Ad xi + Bd e``, where ``(Ad, Bd, Cd, Dd)`` is the discretized
    minimal realization of the proper part ``G_p`` and
    ``G = G_p + k_1 s + ... + k_{r-1} s^(r-1)``.

    Examples
    --------
    >>> loop = discretize(pd_loop(4.0, 2.0), 0.01)
    >>> loop.Ad.shape, float(loop.Dd[0, 0]), loop.k_derivatives, loop.k_velocity, loop.order
    ((0, 0), -4.0, (-2.0,), -2.0, 2)
    >>> loop.step([], (0.1, -0.5))[0]
    0.6
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    Dd: np.ndarray
    k_derivatives: tuple
    Ts: float
    method: str

    def __post_init__(self):
        mats = {}
        for name in ("Ad", "Bd", "Cd", "Dd"):
            try:
                arr = np.array(getattr(self, name), dtype=float)
            except (TypeError, ValueError) as exc:
                raise ParameterTypeError(
                    f"{name}: expected a real matrix, got {describe(getattr(self, name))}"
                ) from exc
            if arr.ndim != 2 or not np.all(np.isfinite(arr)):
                raise ParameterError(f"{name}: expected a finite 2-D matrix, got shape {arr.shape}")
            arr.flags.writeable = False
            mats[name] = arr
        n = mats["Ad"].shape[0]
        expected = {"Ad": (n, n), "Bd": (n, 1), "Cd": (1, n), "Dd": (1, 1)}
        for name, shape in expected.items():
            if mats[name].shape != shape:
                raise ParameterError(f"{name}: expected shape {shape}, got {mats[name].shape}")
            object.__setattr__(self, name, mats[name])
        k = self.k_derivatives
        if isinstance(k, (str, bytes)) or not hasattr(k, "__len__") or np.ndim(k) != 1:
            raise ParameterTypeError(
                f"k_derivatives: expected a sequence (k_1, ..., k_(r-1)) of gains, got {describe(k)}")
        if len(k) > MAX_ORDER - 1:
            raise ParameterError(f"k_derivatives: expected at most {MAX_ORDER - 1} gains, got {len(k)}")
        object.__setattr__(self, "k_derivatives",
                           tuple(check_real(f"k_derivatives[{i}]", v) for i, v in enumerate(k)))
        object.__setattr__(self, "Ts", check_real("Ts", self.Ts, "s", positive=True))
        if self.method not in DISCRETIZATION_METHODS:
            raise ParameterError(
                f"method: expected one of {DISCRETIZATION_METHODS}, got {describe(self.method)}"
            )

    @property
    def order(self):
        """Relative degree ``r`` of the channel (``len(k_derivatives) + 1``)."""
        return len(self.k_derivatives) + 1

    @property
    def n_states(self):
        """Number of controller states per channel."""
        return self.Ad.shape[0]

    @property
    def k_velocity(self):
        """Gain on ``e'`` (``k_derivatives[0]``); defined for order >= 2."""
        if not self.k_derivatives:
            raise AttributeError("k_velocity is defined for order >= 2; this loop has order 1")
        return self.k_derivatives[0]

    def step(self, xi, e_jet):
        """One sample: ``(correction, xi_next)``; ``v = y_d^(r) + correction``.

        Parameters
        ----------
        xi : array_like, shape (n_states,)
            Controller state.
        e_jet : sequence of float, length ``order``
            ``(e, e', ..., e^(r-1))`` at this sample.

        Returns
        -------
        correction : float
        xi_next : numpy.ndarray
        """
        xi = np.asarray(xi, dtype=float).reshape(self.n_states)
        jet = np.asarray(e_jet, dtype=float).reshape(-1)
        if jet.size != self.order:
            raise ParameterError(f"e_jet: expected {self.order} values (e, ..., e^({self.order - 1})), "
                                 f"got {jet.size}")
        correction = (self.Cd @ xi)[0] + self.Dd[0, 0] * jet[0]
        correction += sum(k * d for k, d in zip(self.k_derivatives, jet[1:]))
        return float(correction), self.Ad @ xi + self.Bd[:, 0] * jet[0]


def _check_sampling(Ts, method):
    Ts = check_real("Ts", Ts, "s", positive=True)
    if method not in DISCRETIZATION_METHODS:
        raise ParameterError(f"method: expected one of {DISCRETIZATION_METHODS}, got {describe(method)}")
    return Ts


def discretize(G, Ts, method="zoh", order=2):
    """Discretize the proper part of ``G`` at sample time ``Ts``.

    Parameters
    ----------
    G : control.TransferFunction
        Outer loop, improper by at most ``order - 1`` degrees.
    Ts : float
        Sample time in seconds, > 0.
    method : {'zoh', 'tustin'}
        Passed to :func:`control.sample_system` (on the minimal realization of ``G_p``).
    order : int
        Relative degree ``r``.

    Returns
    -------
    DiscreteOuterLoop

    Examples
    --------
    >>> loop = discretize(pid_loop(3.0, 1.0, 3.0), 0.1)
    >>> loop.n_states, loop.k_velocity
    (1, -3.0)
    """
    Ts = _check_sampling(Ts, method)
    G_p, k = split_improper(G, order)
    realization = control.ss(G_p)  # slycot td04ad: minimal realization
    if realization.nstates == 0:
        D = np.asarray(realization.D, dtype=float).reshape(1, 1)
        return DiscreteOuterLoop(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), D, k, Ts, method)
    try:
        sampled = control.sample_system(realization, Ts, method=method)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise TransferFunctionError(f"cannot discretize G with {method} at Ts={Ts}: {exc}") from exc
    return DiscreteOuterLoop(sampled.A, sampled.B, sampled.C, sampled.D, k, Ts, method)


def error_system(G, order=2):
    """Continuous error dynamics ``e^(r) = G e`` as a state-space system.

    States are ``[e, e', ..., e^(r-1), xi]`` (``xi``: states of the proper
    part of ``G``, starting at zero); outputs are ``[e, e', ..., e^(r)]``.
    The ``s^j`` terms of ``G`` act on the measured ``e^(j)``, as in the
    sampled controller.

    Examples
    --------
    >>> sys = error_system(pd_loop(1.0, 2.0))
    >>> np.sort(np.linalg.eigvals(sys.A).real).tolist()
    [-1.0, -1.0]
    >>> error_system(chain_loop([8, 12, 6]), order=3).noutputs
    4
    """
    order = check_order(order)
    G_p, k = split_improper(G, order)
    real = control.ss(G_p)
    n = real.nstates
    Ap, Bp = np.asarray(real.A).reshape(n, n), np.asarray(real.B).reshape(n, 1)
    Cp, Dp = np.asarray(real.C).reshape(1, n), float(np.asarray(real.D).reshape(()))
    r = order
    top = np.hstack([[[Dp, *k]], Cp])  # e^(r) as a row over the state
    A = np.zeros((r + n, r + n))
    A[: r - 1, 1:r] = np.eye(r - 1)
    A[r - 1, :] = top
    A[r:, 0:1] = Bp
    A[r:, r:] = Ap
    C = np.vstack([np.eye(r, r + n), top])
    return control.ss(A, np.zeros((r + n, 1)), C, np.zeros((r + 1, 1)))


def chain_zoh(order, Ts):
    """Exact ZOH discretization of ``r`` integrators ``e^(r) = u``: ``(Phi, Gamma)`` as nested lists.

    ``Phi[i][j] = Ts^(j-i)/(j-i)!`` for ``j >= i`` and
    ``Gamma[i] = Ts^(r-i)/(r-i)!``; the arithmetic is that of ``Ts``
    (floats give floats, a :class:`fractions.Fraction` gives exact values).

    Examples
    --------
    >>> chain_zoh(2, 0.5)
    ([[1.0, 0.5], [0.0, 1.0]], [0.125, 0.5])
    """
    order = check_order(order)
    zero = Ts * 0
    phi = [[Ts ** (j - i) / math.factorial(j - i) if j >= i else zero for j in range(order)]
           for i in range(order)]
    gamma = [Ts ** (order - i) / math.factorial(order - i) for i in range(order)]
    return phi, gamma


def sampled_error_matrix(G, Ts, method="zoh", order=2):
    """Closed-loop transition matrix of the sampled error dynamics.

    The chain of ``r`` integrators ``e^(r) = u`` is discretized exactly with
    ZOH (states ``e, ..., e^(r-1)``; the correction ``u`` is held over a
    sample) and closed with the :class:`DiscreteOuterLoop` of ``G``; the
    state is ``[e, e', ..., e^(r-1), xi]``.

    Examples
    --------
    >>> sampled_error_matrix(pd_loop(1.0, 2.0), 0.1).shape
    (2, 2)
    >>> sampled_error_matrix(chain_loop([8, 12, 6]), 0.01, order=3).shape
    (3, 3)
    """
    loop = discretize(G, Ts, method, order)
    r, n = loop.order, loop.n_states
    phi, gamma = (np.array(a, dtype=float) for a in chain_zoh(r, loop.Ts))
    gamma = gamma.reshape(r, 1)
    feedback = np.array([[loop.Dd[0, 0], *loop.k_derivatives]])
    M = np.zeros((r + n, r + n))
    M[:r, :r] = phi + gamma @ feedback
    M[:r, r:] = gamma @ loop.Cd
    M[r:, 0:1] = loop.Bd
    M[r:, r:] = loop.Ad
    return M


class SampledStability(NamedTuple):
    """Result of :func:`sampled_error_stability`."""

    spectral_radius: float
    stable: bool


def sampled_error_stability(G, Ts, method="zoh", order=2):
    """Check that the sampled error dynamics are stable at ``Ts``.

    Returns
    -------
    SampledStability
        ``(spectral_radius, stable)``; stable when every closed-loop
        eigenvalue lies strictly inside the unit circle (floating point;
        :func:`flatdesign.control.certification.certify_sampled` decides it exactly).

    Examples
    --------
    >>> rho, ok = sampled_error_stability(pd_loop(1.0, 2.0), 0.1)
    >>> ok, round(rho, 6)
    (True, 0.92)
    """
    rho = float(np.max(np.abs(np.linalg.eigvals(sampled_error_matrix(G, Ts, method, order)))))
    return SampledStability(rho, bool(rho < 1.0))
