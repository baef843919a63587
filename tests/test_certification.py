"""Exact certification of outer loops: Criterion 1 (stability), Criterion 2 (|G + w^2| > 1)."""

import json
import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from flatdesign.control.certification import Certificate, certify, criterion2_polynomials, is_hurwitz
from flatdesign.errors import FlatdesignError, ParameterError, ParameterTypeError, TransferFunctionError
from flatdesign.control.outer_loop import (make_outer_loop, pd_from_natural_frequency, pd_loop,
                                   pid_from_natural_frequency)

MIN_RTOL = 1e-6  # promised accuracy of criterion2_min
POLE_RTOL = 1e-9  # simple, well separated closed-loop poles
GRID_RTOL = 1e-6  # dense local grid around the reported minimum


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
