"""Exact certification of outer loops of order r: Criterion 1 (stability), Criterion 2 (|(iw)^r - G| > 1),
continuous and sampled."""

import json
import math
from fractions import Fraction

import control
import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from flatdesign.control.certification import (
    Certificate,
    SampledCertificate,
    certify,
    certify_sampled,
    criterion2_polynomials,
    is_hurwitz,
    is_schur,
)
from flatdesign.control.outer_loop import (
    MAX_DEGREE,
    chain_loop,
    discretize,
    make_outer_loop,
    pd_from_natural_frequency,
    pd_loop,
    pid_from_natural_frequency,
    pole_placement_loop,
    sampled_error_matrix,
)
from flatdesign.control.polynomials import fractions_of, polynomial_roots, qq_poly, roots_text
from flatdesign.errors import FlatdesignError, ParameterError, ParameterTypeError, TransferFunctionError

MIN_RTOL = 1e-6  # promised accuracy of criterion2_min
POLE_RTOL = 1e-9  # simple, well separated closed-loop poles
GRID_RTOL = 1e-6  # dense local grid around the reported minimum
REF_RTOL = 1e-11  # against 50-digit references: root-relative refinement to 2^-40 (~9e-13)
HINF_RTOL = 1e-6  # python-control's H-infinity norm, tol 1e-10
ORDERS = (1, 2, 3, 4)
mpmath.mp.dps = 50


def local_grid_min(G, w_center, half_width, n=200_001):
    """Minimum of |G(iw) + w^2| on a dense grid (python-control frequency response)."""
    w = np.linspace(max(w_center - half_width, 0.0), w_center + half_width, n)
    resp = control.frequency_response(G, w)
    return float(np.min(np.abs(resp.complex + w**2)))


@pytest.fixture
def notch_loop():
    """G whose |G(iw) + w^2| dips below 1 only in a ~0.009 rad/s band at 100 rad/s.

    Built from its error dynamics C = s^2 D - N: a lightly damped pair at
    w0 = 100 (zeta 2e-5) makes |C/D| ~ 0.4 at w0 and > 1 outside the band.
    """
    w0, zeta_c = 100.0, 2e-5
    C = np.polymul([1.0, 2 * zeta_c * w0, w0**2], [1.0, 2.0, 4.0])
    D = np.array([1.0, 2.0, 1.0])
    N = np.polysub(np.polymul([1.0, 0.0, 0.0], D), C)
    return make_outer_loop(N, D), D, C


@pytest.mark.parametrize("wn", [0.3, 1.0, 2.0, 7.5])
@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7, 1.0, 1.5])
def test_pd_minimum_matches_closed_form(wn, zeta):
    # |(w^2 - wn^2) - 2i zeta wn w| is smallest at w = wn sqrt(1 - 2 zeta^2)
    # (value 2 zeta sqrt(1 - zeta^2) wn^2), or at w = 0 (value wn^2).
    cert = certify(pd_from_natural_frequency(wn, zeta))
    if zeta < 1 / math.sqrt(2):
        expected, w_expected = 2 * zeta * math.sqrt(1 - zeta**2) * wn**2, wn * math.sqrt(1 - 2 * zeta**2)
    else:
        expected, w_expected = wn**2, 0.0
    assert_allclose(cert.criterion2_min, expected, rtol=MIN_RTOL)
    assert_allclose(cert.criterion2_omega, w_expected, rtol=1e-4, atol=1e-9)
    assert cert.criterion2 == (expected > 1.0)
    assert cert.criterion1


def test_touching_one_at_interior_frequency_fails():
    # kp = 1.25, kd = 1: F(x) = (x - 3/4)^2 exactly, so |G + w^2| = 1 at w = sqrt(3)/2.
    cert = certify(pd_loop(1.25, 1.0))
    assert cert.criterion1 and not cert.criterion2
    assert_allclose(cert.criterion2_min, 1.0, rtol=MIN_RTOL)
    assert_allclose(cert.criterion2_omega, math.sqrt(0.75), rtol=1e-9)
    assert len(cert.criterion2_violations) == 1
    lo, hi = cert.criterion2_violations[0]
    assert_allclose([lo, hi], [math.sqrt(0.75)] * 2, rtol=1e-9)
    R, S = criterion2_polynomials(pd_loop(1.25, 1.0))
    assert [str(c) for c in (R - S).all_coeffs()] == ["1", "-3/2", "9/16"]


def test_nudging_above_touching_point_passes():
    cert = certify(pd_loop(1.25 + 2.0**-30, 1.0))
    assert cert.criterion2
    assert 1.0 < cert.criterion2_min < 1.0 + 1e-4


@pytest.mark.parametrize("kp, ok", [(1.0, False), (1.0 + 2.0**-40, True)])
def test_equality_at_zero_frequency_fails(kp, ok):
    # kd^2 >= 2 kp puts the minimum at w = 0 where |G| = kp.
    cert = certify(pd_loop(kp, 2.0))
    assert cert.criterion2 is ok
    assert cert.criterion2_omega == 0.0
    assert_allclose(cert.criterion2_min, kp, rtol=1e-15)


def test_narrow_high_frequency_violation_found_that_grid_misses(notch_loop):
    G, D, C = notch_loop
    cert = certify(G)
    assert cert.criterion1
    assert not cert.criterion2
    # A 10^4-point log grid from 0.01 to 1000 rad/s sees no violation...
    w = np.geomspace(0.01, 1000.0, 10_000)
    grid = np.abs(control.frequency_response(G, w).complex + w**2)
    assert grid.min() > 1.0
    # ...but the exact test finds the ~0.009 rad/s band at 100 rad/s.
    (lo, hi), = cert.criterion2_violations
    assert 99.99 < lo < 100.0 < hi < 100.01
    assert_allclose(hi - lo, 0.00917, rtol=1e-2)
    assert_allclose(cert.criterion2_omega, 100.0, rtol=1e-6)
    dense = local_grid_min(G, cert.criterion2_omega, 0.01)
    assert_allclose(cert.criterion2_min, dense, rtol=GRID_RTOL)
    assert cert.criterion2_min <= dense  # exact minimum is below every sample
    # H-infinity cross-check: for stable W_f = 1/(s^2 - G) = D/C, ||W_f|| = 1/min.
    hinf = control.system_norm(control.tf(D, C), p="inf", tol=1e-10)
    assert_allclose(1.0 / hinf, cert.criterion2_min, rtol=MIN_RTOL)


@pytest.mark.parametrize("design", [
    pd_from_natural_frequency(0.8, 0.4),
    pd_from_natural_frequency(3.0, 0.9),
    pid_from_natural_frequency(0.9, 0.5, 1.0),
    pid_from_natural_frequency(2.0, 0.7, 0.5),
    pid_from_natural_frequency(1.1, 0.3, 2.0),
    make_outer_loop(np.polymul([-4.0, -3.0], [1.0, 1.0]), [1.0, 5.0]),
], ids=["pd-slow", "pd-fast", "pid-slow", "pid-fast", "pid-light", "lead"])
def test_matches_hinf_norm_and_dense_grid(design):
    cert = certify(design)
    assert cert.criterion1
    num, den = cert.num, cert.den
    C = np.polysub(np.polymul([1.0, 0.0, 0.0], den), num)
    hinf = control.system_norm(control.tf(den, C), p="inf", tol=1e-10)
    assert (hinf < 1.0) == cert.criterion2
    assert_allclose(1.0 / hinf, cert.criterion2_min, rtol=MIN_RTOL)
    w0 = cert.criterion2_omega
    dense = local_grid_min(design, w0, 0.05 * max(w0, 1.0), n=20_001)
    assert_allclose(cert.criterion2_min, dense, rtol=GRID_RTOL)


def test_imaginary_axis_pole_of_g_is_handled():
    # G = -(6 + 3 s) - 1/(s^2 + 4): |G| is infinite at w = 2, which the squared
    # form must treat as satisfying the bound rather than as a root.
    N = np.polyadd(np.polymul([-3.0, -6.0], [1.0, 0.0, 4.0]), [-1.0])
    G = make_outer_loop(N, [1.0, 0.0, 4.0])
    cert = certify(G)
    R, S = criterion2_polynomials(G)
    assert S.eval(4) == 0 and R.eval(4) > 0
    w = np.concatenate([np.linspace(0.0, 1.99, 20_000), np.linspace(2.01, 30.0, 20_000)])
    dense = np.abs(np.polyval(N, 1j * w) / np.polyval([1.0, 0.0, 4.0], 1j * w) + w**2)
    assert_allclose(cert.criterion2_min, dense.min(), rtol=1e-5)
    assert cert.criterion2 == (dense.min() > 1.0)
    assert abs(cert.criterion2_omega - 2.0) > 0.05


@pytest.mark.parametrize("kp, kd, stable", [
    (2.0, 2.0, True), (1.0, 0.0, False), (-1.0, 3.0, False), (1.0, -0.5, False), (0.0, 1.0, False),
])
def test_criterion1_pd(kp, kd, stable):
    cert = certify(pd_loop(kp, kd))
    assert cert.criterion1 is stable
    assert_allclose(sorted(np.roots([1.0, kd, kp]).real), sorted(p.real for p in cert.closed_loop_poles),
                    rtol=POLE_RTOL, atol=1e-12)
    assert ("Re(s) < 0" in cert.criterion1_reason) is stable


def test_unstable_cancellation_fails_criterion1_with_reason():
    # (s - 1)(-2 s - 2)/(s - 1): looks like a PD loop but hides a pole at s = 1.
    G = make_outer_loop(np.polymul([1.0, -1.0], [-2.0, -2.0]), [1.0, -1.0])
    cert = certify(G)
    assert not cert.criterion1
    assert "cancellation" in cert.criterion1_reason
    assert_allclose([z.real for z in cert.cancellations], [1.0], rtol=1e-12)
    # Criterion 2 uses the reduced G = -(2 + 2 s): minimum 2 at w = 0.
    assert cert.criterion2 and math.isclose(cert.criterion2_min, 2.0, rel_tol=MIN_RTOL)


def test_imaginary_axis_cancellation_fails_criterion1():
    G = make_outer_loop(np.polymul([1.0, 0.0, 1.0], [-2.0, -2.0]), [1.0, 0.0, 1.0])
    cert = certify(G)
    assert not cert.criterion1
    assert_allclose(sorted(abs(z.imag) for z in cert.cancellations), [1.0, 1.0], rtol=1e-12)
    assert_allclose(cert.criterion2_min, 2.0, rtol=MIN_RTOL)


def test_stable_cancellation_is_reported_but_passes():
    G = make_outer_loop(np.polymul([1.0, 3.0], [-2.0, -2.0]), [1.0, 3.0])
    cert = certify(G)
    assert cert.criterion1 and cert.criterion2
    assert "stable pole/zero cancellation" in cert.criterion1_reason


@st.composite
def real_polynomials(draw):
    """Polynomials with known roots, kept away from the imaginary axis."""
    n_real = draw(st.integers(0, 3))
    n_pairs = draw(st.integers(0 if n_real else 1, 2))
    re = st.floats(0.05, 5.0) | st.floats(-5.0, -0.05)
    roots = [draw(re) for _ in range(n_real)]
    for _ in range(n_pairs):
        a, b = draw(re), draw(st.floats(0.1, 5.0))
        roots += [complex(a, b), complex(a, -b)]
    return np.real(np.poly(roots)), roots


@settings(max_examples=60, deadline=None)
@given(real_polynomials())
def test_is_hurwitz_agrees_with_roots(case):
    coeffs, roots = case
    assert is_hurwitz(coeffs) == all(np.real(r) < 0 for r in roots)


@pytest.mark.parametrize("coeffs, expected", [
    ([1, 0, 1], False), ([1, 1, 0], False), ([2, 3, 1], True), ([-1, -3, -2], True),
    ([1, 1, 1, 1], False), ([1, 2, 2, 1], True), ([5], True),
])
def test_is_hurwitz_boundary_cases(coeffs, expected):
    assert is_hurwitz(coeffs) is expected


def test_certificate_to_dict_is_json(notch_loop):
    data = certify(notch_loop[0]).to_dict()
    text = json.dumps(data, allow_nan=False)
    back = json.loads(text)
    assert back["criterion1"] is True and back["criterion2"] is False
    assert len(back["closed_loop_poles"]) == 4 and all(len(p) == 2 for p in back["closed_loop_poles"])
    assert back["criterion2_omega"] == pytest.approx(100.0, rel=1e-6)


def test_certificate_is_frozen():
    cert = certify(pd_loop(2.0, 2.0))
    assert isinstance(cert, Certificate) and cert.ok
    with pytest.raises(AttributeError):
        cert.criterion1 = False


@pytest.mark.parametrize("bad, error", [
    ("1/(s+1)", ParameterTypeError),
    (control.tf([1.0] * (MAX_DEGREE + 2), [1.0] * (MAX_DEGREE + 2)), TransferFunctionError),
    (control.tf([1.0, 0.0, 0.0], [1.0]), TransferFunctionError),
    (control.tf([1.0], [1.0, 1.0], 0.1), TransferFunctionError),
    (control.tf([[[1.0]], [[1.0]]], [[[1.0, 1.0]], [[1.0, 2.0]]]), TransferFunctionError),
    (control.tf([float("nan"), 1.0], [1.0]), ParameterError),
])
def test_rejects_bad_g(bad, error):
    with pytest.raises(error) as info:
        certify(bad)
    assert isinstance(info.value, FlatdesignError)
    assert "G" in str(info.value)


def test_imaginary_axis_error_pole_gives_exact_zero_minimum():
    # G = -4: e'' = -4 e oscillates at 2 rad/s, where |G + w^2| = 0 exactly.
    cert = certify(pd_loop(4.0, 0.0))
    assert not cert.criterion1 and not cert.criterion2
    assert cert.criterion2_min == 0.0
    assert_allclose(cert.criterion2_omega, 2.0, rtol=1e-12)
    assert_allclose(sorted(p.imag for p in cert.closed_loop_poles), [-2.0, 2.0], rtol=1e-12)



# --- any order r ------------------------------------------------------------------------------------


def order_loops(order):
    """Stable loops of several shapes for ``order``: chain, chain + integral, lead, filtered PID."""
    loops = [("chain", pole_placement_loop(order, 1.5)),
             ("chain-integral", pole_placement_loop(order, 1.2, integral=True)),
             # distinct real error poles -1, -2, ..., -r: a well-conditioned chain
             ("distinct", chain_loop(list(reversed(np.poly(-np.arange(1.0, order + 1))[1:])))),
             # the chain times a lead: G = K(s) (s + 10)/(s + 15) with K(s) the (s + 2)^r chain
             ("lead", make_outer_loop(np.polymul(pole_placement_loop(order, 2.0).num[0][0], [1.0, 10.0]),
                                      [1.0, 15.0], order=order))]
    if order >= 2:  # a derivative filtered at 1/tau, on top of the chain (proper part strictly proper)
        tau = 0.01
        G = pole_placement_loop(order, 1.0, integral=True)
        num, den = G.num[0][0], G.den[0][0]
        loops.append(("filtered", make_outer_loop(np.polymul(num, [1.0]), np.polymul(den, [tau, 1.0]),
                                                  order=order)))
    return loops


ORDER_CASES = [(r, name, G) for r in ORDERS for name, G in order_loops(r)]
ORDER_IDS = [f"r{r}-{name}" for r, name, _ in ORDER_CASES]


def wf_continuous(G, order):
    """Disturbance filter 1/(s^r - G) = D/(s^r D - N) as a TransferFunction."""
    num, den = G.num[0][0], G.den[0][0]
    return control.tf(den, np.polysub(np.polymul(np.append(1.0, np.zeros(order)), den), num))


@pytest.mark.parametrize("order, name, G", ORDER_CASES, ids=ORDER_IDS)
def test_any_order_matches_hinf_norm_and_dense_grid(order, name, G):
    cert = certify(G, order)
    assert cert.order == order
    W = wf_continuous(G, order)
    hinf = control.system_norm(W, p="inf", tol=1e-10)
    assert cert.criterion1 is bool(np.all(np.real(W.poles()) < 0))
    assert (hinf < 1.0) == cert.criterion2
    assert_allclose(1.0 / hinf, cert.criterion2_min, rtol=HINF_RTOL)
    w0 = cert.criterion2_omega
    w = np.linspace(max(w0 - 0.05 * max(w0, 1.0), 0.0), w0 + 0.05 * max(w0, 1.0), 20_001)
    dense = np.abs((1j * w) ** order - control.frequency_response(G, w).complex).min()
    assert_allclose(cert.criterion2_min, dense, rtol=GRID_RTOL)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("lam", [0.5, 2.0])
def test_chain_minimum_in_closed_form(order, lam):
    # |(iw + lam)^r| is smallest at w = 0: lam^r.
    cert = certify(pole_placement_loop(order, lam), order)
    assert cert.criterion2_min == lam**order and cert.criterion2_omega == 0.0
    assert cert.criterion2 is (lam**order > 1) and cert.criterion1
    assert cert.poles_text == f"{-lam:g}" + (f" (multiplicity {order})" if order > 1 else "")


@pytest.mark.parametrize("order", ORDERS)
def test_chain_with_integral_minimum_in_closed_form(order):
    # |(iw + lam)^(r+1) / (iw)| = (w^2 + lam^2)^((r+1)/2) / w is smallest at w = lam / sqrt(r).
    lam = 1.5
    w_star = mpmath.mpf(lam) / mpmath.sqrt(order)
    expected = (w_star**2 + lam**2) ** (mpmath.mpf(order + 1) / 2) / w_star
    cert = certify(pole_placement_loop(order, lam, integral=True), order)
    assert_allclose(cert.criterion2_min, float(expected), rtol=REF_RTOL)
    assert_allclose(cert.criterion2_omega, float(w_star), rtol=REF_RTOL)


def test_order_three_chain_example_from_the_issue():
    # Every error pole at -2: G = -(8 + 12 s + 6 s^2); min |(iw)^3 - G| = 8 at w = 0.
    cert = certify(chain_loop([8, 12, 6]), order=3)
    assert cert.ok and cert.criterion2_min == 8.0 and cert.criterion2_omega == 0.0
    assert cert.pole_multiplicities == ((-2 + 0j, 3),) and cert.closed_loop_poles == (-2 + 0j,) * 3
    assert cert.poles_text == "-2 (multiplicity 3)"
    assert "s^3 - G" in cert.criterion1_reason and "|(iw)^3 - G(iw)|" in cert.criterion2_reason


@pytest.mark.parametrize("k, ok", [(1.0, False), (1.0 + 2.0**-40, True), (0.5, False)])
def test_order_one(k, ok):
    # e' = -k e: |iw + k| is smallest at w = 0, where it is k; equality fails.
    cert = certify(chain_loop([k]), order=1)
    assert cert.criterion1 and cert.criterion2 is ok
    assert cert.criterion2_min == k and cert.criterion2_omega == 0.0
    assert "|iw - G(iw)|" in cert.criterion2_reason


@pytest.mark.parametrize("order", ORDERS)
def test_criterion1_unstable_chain_fails(order):
    # s^r + ... with a negative coefficient, or too few terms (r >= 3 with a plain PD chain)
    gains = [1.0] * order
    gains[0] = -1.0
    cert = certify(chain_loop(gains), order)
    assert not cert.criterion1 and "Re(s) >= 0" in cert.criterion1_reason


def test_order_rejects_improper_g():
    with pytest.raises(TransferFunctionError, match="order 3"):
        certify(control.tf([1.0, 0.0, 0.0, 0.0], [1.0]), order=3)


def test_certificate_states_order_and_scope():
    cert = certify(pole_placement_loop(3, 2), order=3)
    data = json.loads(json.dumps(cert.to_dict(), allow_nan=False))
    assert data["order"] == 3
    assert "improper by up to 2 degree" in data["derivative_note"]
    assert "e', e''" in data["derivative_note"] and "flat map" in data["derivative_note"]
    assert "linear" in data["saturation_note"] and "actuator limits" in data["saturation_note"]
    assert cert.notes == (data["derivative_note"], data["saturation_note"])
    assert data["pole_multiplicities"] == [[-2.0, 0.0, 3]]
    assert "G must be proper" in certify(chain_loop([2.0]), order=1).derivative_note


# --- exactness at the edges (80-digit references) -------------------------------------------------------


def pd_reference(kp, kd):
    """Exact min over w of |kp - w^2 + i kd w| and its frequency, in mpmath (kp, kd exact rationals)."""
    kp, kd = mpmath.mpf(Fraction(kp).numerator) / Fraction(kp).denominator, \
        mpmath.mpf(Fraction(kd).numerator) / Fraction(kd).denominator
    x = kp - kd**2 / 2  # stationary point of |C(iw)|^2 in x = w^2
    if x <= 0:
        return kp, mpmath.mpf(0)
    return mpmath.sqrt(kd**2 * (kp - kd**2 / 4)), mpmath.sqrt(x)


@pytest.mark.parametrize("wn", [1e-3, 1e-7, 1e-9, 1e-12])
@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.6])
def test_low_frequency_minimum_is_accurate(wn, zeta):
    # The refinement follows the root: at 1e-9 rad/s the minimum and its frequency are as accurate as at 1.
    G = pd_from_natural_frequency(wn, zeta)
    cert = certify(G)
    ref_min, ref_w = pd_reference(-G.num[0][0][1], -G.num[0][0][0])
    assert_allclose(cert.criterion2_min, float(ref_min), rtol=REF_RTOL)
    assert_allclose(cert.criterion2_omega, float(ref_w), rtol=REF_RTOL)


@pytest.mark.parametrize("kp", [1e-170, 1e-300, 3e-160])
def test_minimum_does_not_underflow(kp):
    cert = certify(pd_loop(kp, 1.0))  # min at w = 0: |G(0)| = kp, whose square underflows
    assert cert.criterion2_min == kp and not cert.criterion2


def test_exact_rational_touching_one_fails():
    # G = -(2501/100 + s/5): |C(iw)|^2 - 1 = (x - 2499/100)^2 exactly, so the minimum is exactly 1 at
    # w = sqrt(24.99). The float nearest 25.01 would decide on a different G.
    G = make_outer_loop([Fraction(-1, 5), Fraction(-2501, 100)], [1])
    cert = certify(G)
    assert not cert.criterion2 and cert.criterion2_min == 1.0
    assert_allclose(cert.criterion2_omega, float(mpmath.sqrt(mpmath.mpf(2499) / 100)), rtol=REF_RTOL)
    assert cert.criterion2_violations == ((cert.criterion2_omega,) * 2,)
    R, S = criterion2_polynomials(G)
    assert [str(c) for c in (R - S).all_coeffs()] == ["1", "-2499/50", "6245001/10000"]


def test_float_coefficients_are_certified_as_the_floats():
    # Built from floats, the same G is decided on the exact value of the floats -0.2 and -25.01.
    cert = certify(control.tf([-0.2, -25.01], [1.0]))
    kp, kd = Fraction(25.01), Fraction(0.2)
    ref = mpmath.sqrt(mpmath.mpf(kd.numerator) ** 2 / kd.denominator**2
                      * (mpmath.mpf(kp.numerator) / kp.denominator - mpmath.mpf(kd.numerator) ** 2
                         / kd.denominator**2 / 4))
    assert cert.criterion2 is (ref > 1)
    assert_allclose(cert.criterion2_min, float(ref), rtol=REF_RTOL)


# --- poles with exact multiplicities ------------------------------------------------------------------------


def exact_polynomial(factors):
    """Exact coefficients of prod (s - r) for real r and (s^2 - 2 a s + a^2 + b^2) for pairs a +- bj."""
    out = qq_poly([1])
    for z in factors:
        if isinstance(z, tuple):
            a, b = (Fraction(v) for v in z)
            out *= qq_poly([1, -2 * a, a * a + b * b])
        else:
            out *= qq_poly([1, -Fraction(z)])
    return fractions_of(out)


@pytest.mark.parametrize("factors, text", [
    (["-2"] * 3, "-2 (multiplicity 3)"),
    [[("-1", "1"), ("-1", "1"), "-3"], "-3, -1 +/- 1j (multiplicity 2)"],
    ([("0", "2"), "-1/2"], "-0.5, 0 +/- 2j"),
    (["-1", "-2", "-3", "-4", "-5"], "-5, -4, -3, -2, -1"),
    (["-1/10", "-1/10"] + [("-7", "3")] * 3, "-7 +/- 3j (multiplicity 3), -0.1 (multiplicity 2)"),
    ([("-1/2", "3"), ("-1/2", "1/3"), "7"], "-0.5 +/- 0.333333j, -0.5 +/- 3j, 7"),
])
def test_poles_print_with_exact_multiplicities(factors, text):
    assert roots_text(polynomial_roots(exact_polynomial(factors))) == text


def test_repeated_pole_is_exact_not_a_cluster():
    # numpy splits a triple root into a cluster ~1e-5 wide; the square-free factorization does not.
    coeffs = [1, 6, 12, 8]
    assert np.ptp(np.roots(coeffs).imag) > 0
    assert polynomial_roots(coeffs) == [(-2 + 0j, 3)]


# --- sampled certification --------------------------------------------------------------------------------


def sampled_filter(G, Ts, method, order):
    """The sampled disturbance filter as a python-control system (float matrices)."""
    M = sampled_error_matrix(G, Ts, method, order)
    n = M.shape[0]
    B = np.zeros((n, 1))
    B[:order, 0] = [Ts ** (order - i) / math.factorial(order - i) for i in range(order)]
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    return control.ss(M, B, C, np.zeros((1, 1)), Ts)


@pytest.mark.parametrize("method", ["zoh", "tustin"])
@pytest.mark.parametrize("order, name, G", ORDER_CASES, ids=ORDER_IDS)
def test_sampled_matches_discrete_hinf_norm_and_grid(order, name, G, method):
    Ts = 0.02
    cert = certify_sampled(G, Ts, method, order)
    assert isinstance(cert, SampledCertificate) and cert.order == order and cert.method == method
    W = sampled_filter(G, Ts, method, order)
    rho = max(abs(np.linalg.eigvals(W.A)))
    assert cert.criterion1 is bool(rho < 1) and cert.spectral_radius == pytest.approx(rho, rel=1e-12)
    if cert.criterion1:
        hinf = control.system_norm(W, p="inf", tol=1e-10)
        assert_allclose(1.0 / hinf, cert.criterion2_min, rtol=HINF_RTOL)
        assert (hinf < 1.0) == cert.criterion2
    w0 = cert.criterion2_omega
    assert 0.0 <= w0 <= math.pi / Ts
    # 80-digit evaluation of |1/W_f| from the same float matrices: the reported minimum is its value at w0,
    # and no frequency of a grid goes below it.
    W_mp = sampled_filter_mp(G, Ts, method, order)
    assert_allclose(float(inverse_gain_mp(W_mp, w0 * Ts)), cert.criterion2_min, rtol=REF_RTOL)
    theta = np.linspace(0.0, math.pi, 41)
    grid = [inverse_gain_mp(W_mp, t) for t in theta]
    assert min(grid) >= mpmath.mpf(cert.criterion2_min) * (1 - REF_RTOL)


def sampled_filter_mp(G, Ts, method, order):
    """(M, B) of the sampled loop in 80-digit arithmetic: the chain's ZOH from Ts exactly, the controller
    matrices as the floats discretize() gives."""
    loop = discretize(G, Ts, method, order)
    T, r, n = mpmath.mpf(Ts), order, loop.n_states
    gamma = [T ** (r - i) / mpmath.factorial(r - i) for i in range(r)]
    feedback = [loop.Dd[0, 0], *loop.k_derivatives]
    M = mpmath.matrix(r + n, r + n)
    for i in range(r):
        for j in range(r):
            M[i, j] = (T ** (j - i) / mpmath.factorial(j - i) if j >= i else 0) + gamma[i] * feedback[j]
        for j in range(n):
            M[i, r + j] = gamma[i] * loop.Cd[0, j]
    for i in range(n):
        M[r + i, 0] = loop.Bd[i, 0]
        for j in range(n):
            M[r + i, r + j] = loop.Ad[i, j]
    return M, mpmath.matrix(gamma + [0] * n)


def inverse_gain_mp(W, theta):
    """|1/W_f(e^{i theta})| in 80-digit arithmetic; ``W`` = (M, B) from sampled_filter_mp, output e."""
    M, B = W
    n = M.rows
    z = mpmath.expj(mpmath.mpf(float(theta)))
    x = mpmath.lu_solve(z * mpmath.eye(n) - M, B)
    return 1 / abs(x[0]) if x[0] != 0 else mpmath.inf


@pytest.mark.parametrize("order", ORDERS)
def test_sampled_tends_to_continuous_as_ts_shrinks(order):
    G = pole_placement_loop(order, 1.2, integral=True)
    cont = certify(G, order)
    errors = []
    for Ts in (1e-2, 1e-3):
        samp = certify_sampled(G, Ts, "zoh", order)
        assert samp.ok == cont.ok
        errors.append(abs(samp.criterion2_min - cont.criterion2_min) / cont.criterion2_min)
    # First order in Ts: ten times smaller sample time, about ten times closer.
    assert errors[1] < 0.2 * errors[0] and errors[1] < 1e-2


@pytest.mark.parametrize("wn", [1e-3, 1e-5])
def test_sampled_low_frequency_minimum_is_located(wn):
    # The minimum sits at w Ts ~ 1e-5 .. 1e-7 rad: the frequency must come from u = 1 - cos(w Ts) without
    # cancellation. Moving 1e-6 (relative) either way from the reported frequency raises |1/W_f|.
    G, Ts = pd_from_natural_frequency(wn, 0.3), 0.01
    cert = certify_sampled(G, Ts)
    W = sampled_filter_mp(G, Ts, "zoh", 2)
    h0 = inverse_gain_mp(W, cert.criterion2_omega * Ts)
    assert_allclose(float(h0), cert.criterion2_min, rtol=REF_RTOL)
    for step in (1 + 1e-6, 1 - 1e-6):
        assert inverse_gain_mp(W, cert.criterion2_omega * Ts * step) > h0
    assert_allclose(cert.criterion2_omega, certify(G).criterion2_omega, rtol=10 * wn * Ts)  # ~ continuous


@pytest.mark.parametrize("k, Ts", [(1.0, 0.1), (1.0, 0.37), (3.0, 0.1), (1.0 + 2.0**-40, 0.25)])
def test_sampled_order_one_is_exact(k, Ts):
    # e_{k+1} = (1 - k Ts) e_k + Ts d_k: W_f(z) = Ts / (z - 1 + k Ts), so |1/W_f| is smallest at z = 1,
    # where it equals k exactly: k = 1 touches the bound and must fail.
    cert = certify_sampled(chain_loop([k]), Ts, order=1)
    assert cert.criterion1
    assert cert.criterion2_min == k and cert.criterion2_omega == 0.0
    assert cert.criterion2 is (k > 1)


@pytest.mark.parametrize("kp, kd", [(1.0, 2.0), (4.0, 1.0), (9.0, 0.6)])
def test_sampled_criterion1_matches_jury_boundary(kp, kd):
    T_max = min(2 / kd, 2 * kd / kp)  # stable iff Ts < T_max (ZOH double integrator with PD)
    assert certify_sampled(pd_loop(kp, kd), 0.99 * T_max).criterion1
    bad = certify_sampled(pd_loop(kp, kd), 1.01 * T_max)
    assert not bad.criterion1 and bad.spectral_radius > 1 and "not stable" in bad.criterion1_reason


def test_sampling_can_break_criterion2():
    # PD kp = kd = 1.2: continuous minimum 1.0998, but sampled at 0.5 s the loop's minimum is 0.998.
    G, Ts = pd_loop(1.2, 1.2), 0.5
    assert certify(G).criterion2 and certify_sampled(G, 0.3).criterion2
    cert = certify_sampled(G, Ts)
    assert cert.criterion1 and not cert.criterion2 and cert.criterion2_min < 1
    (lo, hi), = cert.criterion2_violations
    assert 0 < lo < cert.criterion2_omega < hi < math.pi / Ts
    W = sampled_filter_mp(G, Ts, "zoh", 2)
    for w, inside in ((lo * (1 + 1e-6), True), (hi * (1 - 1e-6), True), (lo * (1 - 1e-6), False),
                      (hi * (1 + 1e-6), False)):
        assert (inverse_gain_mp(W, w * Ts) < 1) is inside
    data = json.loads(json.dumps(cert.to_dict(), allow_nan=False))
    assert data["order"] == 2 and data["sample_time"] == Ts and data["criterion2"] is False


@pytest.mark.parametrize("coeffs, expected", [
    ([1, -0.5], True), ([1, 1], False), ([1, -1], False), ([1, 0, 0.25], True), ([1, 0, 1], False),
    ([1, -2.5, 1], False), ([1, -1.2, 0.5], True), ([2, 0, 0, 0.9], True), ([1, 0, 0, 1.1], False),
])
def test_is_schur_boundary_cases(coeffs, expected):
    assert is_schur(coeffs) is expected
    assert is_schur(coeffs) is bool(np.all(np.abs(np.roots(coeffs)) < 1 - 1e-12))
