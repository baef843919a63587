"""Accuracy of what a certificate reports (its verdicts are tested in test_certification.py): the
closed-loop poles and decay rate, the Criterion-2 minimum down to tiny values, its printed form near the
threshold, and the sampled Criterion 2 over the whole band up to Nyquist. References are mpmath at
80 digits, independent of the exact code under test."""

import json
import math
from fractions import Fraction

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flatdesign.control.certification import certify, certify_sampled
from flatdesign.control.outer_loop import MAX_DEGREE, chain_loop, exact_polynomials, make_outer_loop
from flatdesign.control.polynomials import POLE_RTOL

REF_DPS = 80
# Each part of each pole: the proved POLE_RTOL plus the rounding of the reference and of the float.
POLE_PART_RTOL = float(POLE_RTOL) + 4 * 2.0**-53


def reference_poles(N, D, order):
    """Roots of ``s^r D - N`` by mpmath's polyroots at 80 digits (with its own error estimate)."""
    C = list(D) + [Fraction(0)] * order
    for i, v in enumerate(N):
        C[len(C) - len(N) + i] -= v
    while C[0] == 0:
        C.pop(0)
    with mpmath.workdps(REF_DPS):
        roots, err = mpmath.polyroots([mpmath.mpf(c.numerator) / c.denominator for c in C],
                                      maxsteps=2000, extraprec=4 * REF_DPS, error=True)
        assert err < mpmath.mpf(10) ** (-40)
        return [complex(z) for z in roots], [mpmath.mpc(z) for z in roots]


def assert_poles_match(cert, order, G):
    N, D = exact_polynomials(G, order)
    ref, _ = reference_poles(N, D, order)
    got = list(cert.closed_loop_poles)
    assert len(got) == len(ref)
    for z in ref:  # nearest reported pole, each used once
        k = min(range(len(got)), key=lambda i: abs(got[i] - z))
        p = got.pop(k)
        assert abs(p.real - z.real) <= POLE_PART_RTOL * abs(z.real) + 1e-300, (p, z)
        assert abs(p.imag - z.imag) <= POLE_PART_RTOL * abs(z.imag) + 1e-300, (p, z)
    slowest = max(z.real for z in ref)
    assert abs(-cert.decay_rate - slowest) <= POLE_PART_RTOL * abs(slowest)


# --- closed-loop poles and decay rate ---------------------------------------------------------------


def test_chain_whose_real_pole_numpy_places_outside_its_interval():
    # numpy's root of s^3 + 13.09 s^2 + 140.2 s + 128.1 lands just outside its exact isolating
    # interval; the interval's midpoint (-1.5) was reported, and decay_rate 1.5 with it.
    # (the gains as `flatdesign check --chain` reads them: exact decimals)
    G = chain_loop([Fraction(g) for g in ("128.10462697300466", "140.19539005013777", "13.090763077133115")])
    cert = certify(G, 3)
    assert_poles_match(cert, 3, G)
    assert cert.decay_rate == pytest.approx(1.0, rel=1e-9)
    assert not any(abs(p.real + 1.5) < 0.1 for p in cert.closed_loop_poles)


@pytest.mark.parametrize("scale", [Fraction(-3.7), Fraction(1) - Fraction(10) ** -11, Fraction(1) + Fraction(10) ** -13])
@pytest.mark.parametrize("order", [2, 3, 4])
def test_scaled_default_pid_poles(scale, order):
    # The default PID -(27 + 27/s + 9 s) puts a triple pole at -3 for order 2; a small relative change
    # splits it into a cluster numpy resolves to ~1e-5 only.
    G = make_outer_loop([-9 * scale, -27 * scale, -27 * scale], [1, 0], order=order)
    assert_poles_match(certify(G, order), order, G)


def test_ill_conditioned_degree_24_poles():
    # Twenty random real poles and zeros: numpy.roots misses four of the ten real closed-loop poles
    # (it returns complex pairs ~1 away); the exact count and Aberth iterations with exact
    # evaluation find them all.
    rng = np.random.default_rng(0)
    G = make_outer_loop(-3.0 * np.poly(-rng.uniform(0.1, 10.0, MAX_DEGREE)),
                        np.poly(-rng.uniform(0.1, 10.0, MAX_DEGREE)), order=4)
    cert = certify(G, 4)
    assert sum(1 for p in cert.closed_loop_poles if p.imag == 0) == 10
    assert_poles_match(cert, 4, G)


@st.composite
def random_loops(draw):
    """A random G = N/D of order r (N of degree <= deg D + r - 1) with float coefficients."""
    order = draw(st.integers(1, 4))
    n_den = draw(st.integers(0, 4))
    n_num = draw(st.integers(0, n_den + order - 1))
    coeff = st.floats(-50, 50, allow_nan=False).filter(lambda v: abs(v) > 1e-3)
    den = [1.0] + [draw(coeff) for _ in range(n_den)]
    num = [draw(coeff) for _ in range(n_num + 1)]
    scale = draw(st.sampled_from([1.0, 1e-3, 1e3]))
    return make_outer_loop([scale * v for v in num], den, order=order), order


@settings(max_examples=80, deadline=None)
@given(random_loops())
def test_poles_and_decay_rate_match_an_80_digit_reference(case):
    G, order = case
    cert = certify(G, order)
    if any(m > 1 for _, m in cert.pole_multiplicities) or cert.cancellations:
        return  # polyroots converges poorly on repeated roots (they are tested exactly elsewhere)
    assert_poles_match(cert, order, G)


# --- sampled Criterion 2 over the whole band --------------------------------------------------------------


def test_sampled_criterion2_is_decided_up_to_nyquist():
    # e' = -2 e + d sampled at Ts = 0.9: e+ = (1 - 2 Ts) e + Ts d, so W_f(z) = Ts / (z - 1 + 2 Ts): gain
    # 0.5 at w = 0 and below 1 up to past half the Nyquist frequency, 4.5 at Nyquist (z = -1).
    Ts = 0.9
    cert = certify_sampled(make_outer_loop([-2], [1], order=1), Ts, order=1)
    T = Fraction(Ts)
    inverse_gain_at_nyquist = abs(-1 - 1 + 2 * T) / T  # |1/W_f(-1)|, exactly for the float Ts
    assert cert.criterion1 and not cert.criterion2
    assert cert.criterion2_min == pytest.approx(float(inverse_gain_at_nyquist), rel=1e-12)
    assert cert.criterion2_omega == pytest.approx(math.pi / Ts, rel=1e-12)
    (low, high), = cert.criterion2_violations
    # |1/W_f| = |e^(i th) - a| / Ts with a = 1 - 2 Ts is 1 where 1 + a^2 - 2 a cos(th) = Ts^2
    a = 1 - 2 * Ts
    theta = math.acos((1 + a * a - Ts * Ts) / (2 * a))
    assert low == pytest.approx(theta / Ts, rel=1e-9) and high == pytest.approx(math.pi / Ts, rel=1e-12)
    assert low > math.pi / (2 * Ts)  # the whole violation lies above half the Nyquist frequency


# --- the Criterion-2 minimum, however small, and its distance from 1 -----------------------------------

# The stated accuracy of criterion2_min and criterion2_margin (MIN_RTOL on the squared minimum).
STATED_RTOL = 1e-9


def pd_minimum_reference(kp, kd):
    """``min_w |w^2 - kp - i kd w|`` for ``kd^2 < 2 kp`` and its distance from 1, at 80 digits.

    ``(x - kp)^2 + kd^2 x`` is least at ``x = kp - kd^2/2``: ``kd^2 kp - kd^4 / 4``.
    """
    with mpmath.workdps(REF_DPS):
        kp, kd = (mpmath.mpf(v.numerator) / v.denominator for v in (kp, kd))
        h = mpmath.sqrt(kd**2 * kp - kd**4 / 4)
        return h, h - 1


@pytest.mark.parametrize("kp, kd", [
    ("1", "2e-14"),          # `check --pd 1 0.00000000000002`: 2.28e-13 was reported for 2.0e-14
    ("1", "1e-30"),
    ("1/3", "1e-80"),         # the 256-bit roundings place the critical point 1e-77 off: the proof refines it
    ("5/4", "1"),             # exactly 1 (touches): fails
])
def test_small_minimum_to_its_stated_accuracy(kp, kd):
    kp, kd = Fraction(kp), Fraction(kd)
    cert = certify(make_outer_loop([-kd, -kp], [1]))
    h, margin = pd_minimum_reference(kp, kd)
    assert abs(cert.criterion2_min - h) <= STATED_RTOL * h
    assert abs(cert.criterion2_margin - margin) <= STATED_RTOL * abs(margin)
    assert not cert.criterion2


@pytest.mark.parametrize("kp, expected", [
    ("1.25000000000000100", "1 + 5e-16"),     # interior minimum sqrt(1 + 1e-15): passes
    ("1.24999999999999900", "1 - 5e-16"),     # sqrt(1 - 1e-15): fails
    # closer than a critical point located to float precision resolves ((1e-16)^2 >> 1e-9 * 2e-40)
    ("1.25" + "0" * 37 + "2", "1 + 1e-40"),
    ("1.24" + "9" * 37 + "8", "1 - 1e-40"),
])
def test_minimum_next_to_one_interior(kp, expected):
    kp, kd = Fraction(kp), Fraction(1)
    cert = certify(make_outer_loop([-kd, -kp], [1]))
    h, margin = pd_minimum_reference(kp, kd)
    assert cert.criterion2 is (margin > 0)
    assert abs(cert.criterion2_margin - margin) <= STATED_RTOL * abs(margin)
    assert f"minimum {expected} at w = " in cert.criterion2_reason


def run_check(*argv):
    import contextlib
    import io

    from flatdesign.cli import main
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["check", *argv])
    return code, out.getvalue()


def test_cli_tiny_minimum_and_a_pass_by_1e_16():
    code, text = run_check("--pd", "1", "0.00000000000002", "--json")
    data = json.loads(text)
    h, _ = pd_minimum_reference(Fraction(1), Fraction("2e-14"))
    assert code == 1 and abs(data["criterion2_min"] - h) <= STATED_RTOL * h
    # minimum at w = 0: exactly KP = 1 + 1e-16, a pass that must not read as "minimum 1"
    code, text = run_check("--pd", "1.0000000000000001", "2")
    assert code == 0
    line, = [t for t in text.splitlines() if t.startswith("Criterion 2")]
    assert "PASS" in line and "minimum 1 + 1e-16 at w = 0 rad/s" in line
    data = json.loads(run_check("--pd", "1.0000000000000001", "2", "--json")[1])
    assert data["criterion2"] and data["criterion2_min"] == 1.0
    assert data["criterion2_margin"] == pytest.approx(1e-16, rel=STATED_RTOL)


def test_sampled_minimum_next_to_one_prints_its_margin():
    # order 1, G = -k at Ts: |1/W_f| = |z - 1 + k Ts| / Ts is least at z = 1: k. The sampled loop runs
    # the float k = 1 + 5 * 2^-52 (1.11e-15 above 1), which passes by that much.
    k = 1.0 + 5 * 2.0**-52
    cert = certify_sampled(make_outer_loop([-k], [1], order=1), 0.1, order=1)
    assert cert.criterion2 and cert.criterion2_margin == pytest.approx(5 * 2.0**-52, rel=STATED_RTOL)
    assert "minimum 1 + 1.11e-15 at" in cert.criterion2_reason
    assert "peak disturbance gain 1 - 1.11e-15" in cert.criterion2_reason


def chain_minimum_reference(k0, k1, k2):
    """``min_x (k0 - k2 x)^2 + x (k1 - x)^2`` over ``x = w^2 >= 0`` (``|C(iw)|^2`` of the order-3 chain),
    its square root and that minus 1, at 80 digits: the critical points solve a quadratic."""
    with mpmath.workdps(REF_DPS):
        k0, k1, k2 = (mpmath.mpf(v.numerator) / v.denominator for v in (k0, k1, k2))
        R = lambda x: (k0 - k2 * x) ** 2 + x * (k1 - x) ** 2  # noqa: E731
        points = [mpmath.mpf(0)] + [mpmath.re(x) for x in mpmath.polyroots([3, 2 * k2**2 - 4 * k1, k1**2 - 2 * k0 * k2])
                                    if abs(mpmath.im(x)) < mpmath.mpf(10) ** -60 and mpmath.re(x) > 0]
        h = mpmath.sqrt(min(R(x) for x in points))
        return h, h - 1


@pytest.mark.parametrize("k0, expected", [
    # K0 tuned (at 90 digits) so that the minimum, at the irrational w^2 = 3.26..., is 1 +- 1e-40
    ("4.14296348246230371998767651286944773529637575", "1 + 1e-40"),
    ("4.14296348246230371998767651286944773529614915", "1 - 1e-40"),
])
def test_minimum_next_to_one_at_an_irrational_critical_point(k0, expected):
    gains = [Fraction(k0), Fraction(3), Fraction(1)]
    cert = certify(chain_loop(gains), 3)
    h, margin = chain_minimum_reference(*gains)
    assert cert.criterion2 is (margin > 0)
    assert abs(cert.criterion2_min - h) <= STATED_RTOL * h
    assert abs(cert.criterion2_margin - margin) <= STATED_RTOL * abs(margin)
    assert f"minimum {expected} at w = " in cert.criterion2_reason
