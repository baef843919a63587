"""Outer-loop construction, splitting, discretization and sampled error dynamics, for orders r = 1..4."""

import dataclasses
import math
from fractions import Fraction

import control
import numpy as np
import pytest
import scipy.linalg
from numpy.testing import assert_allclose

from flatdesign.control.certification import certify
from flatdesign.control.outer_loop import (
    MAX_DEGREE,
    DiscreteOuterLoop,
    chain_loop,
    chain_zoh,
    discretize,
    error_system,
    exact_polynomials,
    make_outer_loop,
    pd_from_natural_frequency,
    pd_loop,
    pid_from_natural_frequency,
    pid_loop,
    pole_placement_loop,
    sampled_error_matrix,
    sampled_error_stability,
    split_improper,
)
from flatdesign.errors import ParameterError, ParameterTypeError, TransferFunctionError
from flatdesign.limits import MAX_ORDER

COEF_RTOL = 1e-12  # coefficients from a few float operations
EIG_RTOL = 1e-9  # eigenvalues of small, well-conditioned matrices
ZOH_RTOL = 1e-10  # two independent ZOH computations (scipy expm vs python-control)
SMALL_TS_RTOL = 1e-5  # rho(M) vs exp(-decay Ts) at Ts = 1e-3: the next term is O((decay Ts)^2)

ORDERS = (1, 2, 3, 4)
POINTS = np.array([0.3j, 1.0 + 2.0j, 7.0j, -0.5 + 0.1j])


def lead(order=2):
    """Lead loop -(1 + s)(4 + 3 s)/(s + 5) plus a chain that makes it stable for ``order``."""
    return {
        1: make_outer_loop([-3.0, -20.0], [1.0, 5.0], order=1),   # proper: -(3 s + 20)/(s + 5)
        2: make_outer_loop(np.polymul([-4.0, -3.0], [1.0, 1.0]), [1.0, 5.0]),
        3: make_outer_loop(np.polymul([-6.0, -12.0, -8.0], [1.0, 10.0]), [1.0, 20.0], order=3),
        4: make_outer_loop(np.polymul([-4.0, -6.0, -4.0, -1.0], [1.0, 10.0]), [1.0, 20.0], order=4),
    }[order]


def filtered_pid(order=2):
    """PID with a first-order filter on the derivative: -(kp + ki/s + kd s/(tau s + 1)), proper."""
    kp, ki, kd, tau = 3.0, 1.0, 3.0, 0.05
    num = -np.polyadd(np.polymul([kp, ki], [tau, 1.0]), [kd, 0.0, 0.0])
    return make_outer_loop(num, np.polymul([1.0, 0.0], [tau, 1.0]), order=order)


def loop_shapes(order):
    """(name, G) pairs valid for ``order``: PD/PID-like chains, lead, filtered PID, strictly proper."""
    shapes = [("chain", pole_placement_loop(order, 1.5)),
              ("chain-integral", pole_placement_loop(order, 1.2, integral=True)),
              ("lead", lead(order)),
              ("strictly-proper", make_outer_loop([-1.0], [1.0, 2.0, 1.0], order=order)),
              ("filtered-pid", filtered_pid(order))]
    if order == 2:
        shapes += [("pd", pd_loop(2.0, 3.0)), ("pid", pid_loop(3.0, 1.0, 2.5))]
    return shapes


SHAPES = [(order, name, G) for order in ORDERS for name, G in loop_shapes(order)]
SHAPE_IDS = [f"r{order}-{name}" for order, name, _ in SHAPES]


# --- construction and validation ------------------------------------------------------------


@pytest.mark.parametrize("wn, zeta", [(0.5, 0.3), (1.0, 1.0), (4.0, 0.7)])
def test_pd_from_natural_frequency_places_poles(wn, zeta):
    cert = certify(pd_from_natural_frequency(wn, zeta))
    expected = np.roots([1.0, 2 * zeta * wn, wn**2])
    assert_allclose(sorted(np.real(cert.closed_loop_poles)), sorted(expected.real), rtol=1e-7)
    assert_allclose(sorted(np.abs(cert.closed_loop_poles)), [wn, wn], rtol=1e-7)


@pytest.mark.parametrize("wn, zeta, alpha", [(1.0, 0.7, 1.0), (2.5, 0.4, 0.5), (0.3, 1.2, 3.0)])
def test_pid_from_natural_frequency_characteristic_polynomial(wn, zeta, alpha):
    G = pid_from_natural_frequency(wn, zeta, alpha)
    num, den = G.num[0][0], G.den[0][0]
    char = np.polysub(np.polymul([1.0, 0.0, 0.0], den), num)
    target = np.polymul([1.0, 2 * zeta * wn, wn**2], [1.0, alpha * wn])
    assert_allclose(char, target, rtol=COEF_RTOL, atol=1e-14)
    pair_decay = zeta if zeta <= 1 else zeta - math.sqrt(zeta**2 - 1)  # slowest root of the pair
    assert_allclose(certify(G).decay_rate, wn * min(pair_decay, alpha), rtol=1e-6)


def test_pd_and_pid_loops_keep_their_coefficients():
    assert pd_loop(4.0, 2.0).num[0][0].tolist() == [-2.0, -4.0]
    G = pid_loop(3.0, 1.0, 3.0)
    assert G.num[0][0].tolist() == [-3.0, -3.0, -1.0] and G.den[0][0].tolist() == [1.0, 0.0]


@pytest.mark.parametrize("bad, error", [
    ((0.0, 0.7), ParameterError), ((1.0, -0.1), ParameterError), ((float("inf"), 1.0), ParameterError),
    (("1", 0.7), ParameterTypeError), ((True, 0.7), ParameterTypeError),
])
def test_natural_frequency_helpers_validate(bad, error):
    with pytest.raises(error, match="wn|zeta"):
        pd_from_natural_frequency(*bad)


@pytest.mark.parametrize("order", ORDERS)
def test_improper_by_order_minus_one_is_accepted_and_one_more_rejected(order):
    make_outer_loop([1.0] + [0.0] * (order - 1), [1.0], order=order)  # s^(r-1): allowed
    with pytest.raises(TransferFunctionError, match=f"at most order - 1 = {order - 1} degree.*order {order}"):
        make_outer_loop([1.0] + [0.0] * order, [1.0], order=order)


def test_make_outer_loop_rejects_second_derivative():
    with pytest.raises(TransferFunctionError, match="second derivative"):
        make_outer_loop([1.0, 0.0, 0.0], [1.0])


@pytest.mark.parametrize("num, den, match", [
    ([], [1.0], "at least one"), ([1.0], [0.0, 0.0], "zero polynomial"),
    ([1.0], [float("nan")], r"^den\[0\]: expected a finite number, got nan$"), ("12", [1.0], "sequence"),
    ([1.0] * (MAX_DEGREE + 2), [1.0] * (MAX_DEGREE + 2), "MAX_DEGREE = 20"),
    ([1.0], [1.0] * 801, "at most 21 coefficients"),
    ([Fraction(1, 10**400)], [1.0], (r"^num\[0\]: expected a number representable as a float, got a rational of "
                                     r"about 1e-400 \(it would underflow to 0\)$")),
    ([Fraction(10**400)], [1.0], (r"^num\[0\]: expected a finite number \(within the float range\), got a rational "
                                  r"of about 1e400$")),
    ([Fraction(1, 3**3000)], [1.0], r"^num\[0\]: expected a number of at most 4096 bits .* too finely specified"),
])
def test_make_outer_loop_rejects_bad_coefficients(num, den, match):
    with pytest.raises((TransferFunctionError, ParameterError, ParameterTypeError), match=match):
        make_outer_loop(num, den)


@pytest.mark.parametrize("order", [0, 9, 2.0, True, "2"])
def test_order_is_validated(order):
    with pytest.raises((ParameterError, ParameterTypeError), match="order"):
        make_outer_loop([1.0], [1.0], order=order)


def test_exact_coefficients_are_kept_and_stale_ones_ignored():
    G = make_outer_loop([Fraction(-1, 5), Fraction(-2501, 100)], [1])
    assert exact_polynomials(G)[0] == [Fraction(-1, 5), Fraction(-2501, 100)]
    assert G.num[0][0].tolist() == [-0.2, -25.01]
    G.num[0][0][1] = -25.0  # edited in place: the exact record no longer describes G
    assert exact_polynomials(G)[0] == [Fraction(-0.2), Fraction(-25)]
    plain = control.tf([-0.2, -25.01], [1.0])  # no record: the exact values of the floats
    assert exact_polynomials(plain)[0] == [Fraction(-0.2), Fraction(-25.01)]


# --- chain helpers ------------------------------------------------------------------------------


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("lam", [0.5, 2, Fraction(1, 10)])
@pytest.mark.parametrize("integral", [False, True])
def test_pole_placement_puts_every_error_pole_at_minus_lambda(order, lam, integral):
    G = pole_placement_loop(order, lam, integral=integral)
    num, den = exact_polynomials(G, order)
    # s^r D - N must be (s + lam)^r, or (s + lam)^(r+1) with the integral term, exactly.
    char = np.polysub(np.polymul([Fraction(1)] + [Fraction(0)] * order, den), num).tolist()
    target = [math.comb(order + integral, j) * Fraction(lam) ** j for j in range(order + integral + 1)]
    assert char == target
    cert = certify(G, order)
    assert [(z, m) for z, m in cert.pole_multiplicities] == [(complex(-float(Fraction(lam))), order + integral)]


@pytest.mark.parametrize("gains, ki, num, den", [
    ([2.0], 0.0, [-2.0], [1.0]),
    ([8, 12, 6], 0, [-6.0, -12.0, -8.0], [1.0]),
    ([3.0, 2.0], 1.0, [-2.0, -3.0, -1.0], [1.0, 0.0]),
    ([1, 4, 6, 4], 0.5, [-4.0, -6.0, -4.0, -1.0, -0.5], [1.0, 0.0]),
])
def test_chain_loop_coefficients(gains, ki, num, den):
    G = chain_loop(gains, ki=ki)
    assert G.num[0][0].tolist() == num and G.den[0][0].tolist() == den
    order = len(gains)
    C = np.polysub(np.polymul([1.0] + [0.0] * order, den), num)
    expected = [1.0] + list(reversed(gains)) if not ki else [1.0] + list(reversed(gains)) + [ki]
    assert_allclose(C, expected, rtol=COEF_RTOL)


@pytest.mark.parametrize("call, match", [
    (lambda: chain_loop([]), f"1 to {MAX_ORDER} gains"), (lambda: chain_loop([1.0] * (MAX_ORDER + 1)), f"1 to {MAX_ORDER} gains"),
    (lambda: chain_loop(3.0), "sequence"), (lambda: chain_loop([1.0, "x"]), r"gains\[1\]"),
    (lambda: chain_loop([1.0], ki=float("nan")), "ki"),
    (lambda: pole_placement_loop(3, 0.0), r"^lam: expected a positive number, got 0.0$"),
    (lambda: pole_placement_loop(0, 1.0), "order"),
    (lambda: pole_placement_loop(2, 1.0, integral=1), "integral: expected a bool"),
])
def test_chain_helpers_validate(call, match):
    with pytest.raises((ParameterError, ParameterTypeError), match=match):
        call()


# --- split_improper -------------------------------------------------------------------------------


@pytest.mark.parametrize("order, name, G", SHAPES, ids=SHAPE_IDS)
def test_split_improper_reconstructs_g(order, name, G):
    G_p, k = split_improper(G, order)
    assert isinstance(k, tuple) and len(k) == order - 1
    deriv = sum(kj * POINTS ** (j + 1) for j, kj in enumerate(k))
    assert_allclose(G_p(POINTS) + deriv, G(POINTS), rtol=COEF_RTOL)
    assert len(G_p.num[0][0]) <= len(G_p.den[0][0])  # proper
    assert G_p.den[0][0].tolist() == G.den[0][0].tolist()  # same denominator


def test_split_improper_values():
    G_p, k = split_improper(pid_loop(3.0, 1.0, 2.0))
    assert k == (-2.0,)
    assert G_p.num[0][0].tolist() == [-3.0, -1.0] and G_p.den[0][0].tolist() == [1.0, 0.0]
    G_p, k = split_improper(pole_placement_loop(4, 1), order=4)  # -(1 + 4 s + 6 s^2 + 4 s^3)
    assert k == (-4.0, -6.0, -4.0) and G_p.num[0][0].tolist() == [-1.0]
    assert split_improper(make_outer_loop([-3.0], [1.0, 1.0], order=3), order=3)[1] == (0.0, 0.0)
    assert split_improper(chain_loop([2.0]), order=1)[1] == ()


def test_split_improper_is_exact_for_non_monic_denominators():
    # (-s^2 - 4 s - 2)/(3 s + 1): quotient -s/3 - 11/9 exactly, remainder -7/9.
    G_p, (kv,) = split_improper(make_outer_loop([-1, -4, -2], [3, 1]))
    assert kv == float(Fraction(-1, 3))
    num_p, den_p = exact_polynomials(G_p)
    assert num_p == [Fraction(-11, 3), Fraction(-11, 9) - Fraction(7, 9)] and den_p == [3, 1]


# --- DiscreteOuterLoop ----------------------------------------------------------------------------


def continuous_matrices(G, order):
    G_p, k = split_improper(G, order)
    real = control.ss(G_p)
    n = real.nstates
    return (np.asarray(real.A).reshape(n, n), np.asarray(real.B).reshape(n, 1),
            np.asarray(real.C).reshape(1, n), np.asarray(real.D).reshape(1, 1), k)


@pytest.mark.parametrize("method", ["zoh", "tustin"])
@pytest.mark.parametrize("order, name, G", SHAPES, ids=SHAPE_IDS)
def test_discretize_matches_sample_system(order, name, G, method):
    Ts = 0.05
    loop = discretize(G, Ts, method, order)
    assert loop.order == order and loop.method == method and loop.Ts == Ts
    G_p, k = split_improper(G, order)
    assert loop.k_derivatives == k
    ref = control.sample_system(control.ss(G_p), Ts, method=method)
    z = np.exp(1j * np.array([0.01, 0.1, 0.7, 2.0, 3.1]))
    ours = control.ss(loop.Ad, loop.Bd, loop.Cd, loop.Dd, Ts)
    assert_allclose(ours(z), ref(z), rtol=COEF_RTOL)


@pytest.mark.parametrize("Ts", [0.01, 0.1])
@pytest.mark.parametrize("order, name, G", [s for s in SHAPES if s[1] in ("lead", "filtered-pid", "strictly-proper")],
                         ids=[i for s, i in zip(SHAPES, SHAPE_IDS) if s[1] in ("lead", "filtered-pid",
                                                                               "strictly-proper")])
def test_zoh_is_step_invariant(order, name, G, Ts):
    # Independent of python-control's sampling: with u held over a sample, the state at the samples is
    # exactly expm of the augmented matrix [[A, B], [0, 0]] Ts (forward Euler would give I + A Ts).
    A, B, C, D, _ = continuous_matrices(G, order)
    n = A.shape[0]
    aug = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * Ts)
    loop = discretize(G, Ts, "zoh", order)
    ref = control.ss(aug[:n, :n], aug[:n, n:], C, D, Ts)
    ours = control.ss(loop.Ad, loop.Bd, loop.Cd, loop.Dd, Ts)
    z = np.exp(1j * np.array([0.05, 0.5, 2.5]))
    assert_allclose(ours(z), ref(z), rtol=ZOH_RTOL)
    assert_allclose(np.sort_complex(np.linalg.eigvals(loop.Ad)),
                    np.sort_complex(np.exp(np.linalg.eigvals(A) * Ts)), rtol=EIG_RTOL)


@pytest.mark.parametrize("order, name, G", [s for s in SHAPES if s[1] in ("lead", "filtered-pid")],
                         ids=[i for s, i in zip(SHAPES, SHAPE_IDS) if s[1] in ("lead", "filtered-pid")])
def test_tustin_maps_poles_bilinearly(order, name, G):
    Ts = 0.1
    A = continuous_matrices(G, order)[0]
    p = np.linalg.eigvals(A)
    loop = discretize(G, Ts, "tustin", order)
    assert_allclose(np.sort_complex(np.linalg.eigvals(loop.Ad)),
                    np.sort_complex((1 + p * Ts / 2) / (1 - p * Ts / 2)), rtol=EIG_RTOL, atol=EIG_RTOL)


def test_discretize_pd_has_zero_states():
    loop = discretize(pd_loop(4.0, 2.0), 0.01, "zoh")
    assert loop.Ad.shape == (0, 0) and loop.Bd.shape == (0, 1) and loop.Cd.shape == (1, 0)
    assert loop.Dd.shape == (1, 1) and loop.Dd[0, 0] == -4.0 and loop.k_velocity == -2.0


@pytest.mark.parametrize("order", ORDERS)
def test_discrete_loop_step_matches_matrices(order):
    loop = discretize(pole_placement_loop(order, 1.3, integral=True), 0.05, order=order)
    rng = np.random.default_rng(order)
    xi, jet = rng.normal(size=loop.n_states), rng.normal(size=order)
    corr, nxt = loop.step(xi, jet)
    expected = (loop.Cd @ xi)[0] + loop.Dd[0, 0] * jet[0] + sum(
        k * d for k, d in zip(loop.k_derivatives, jet[1:]))
    assert_allclose(corr, expected, rtol=COEF_RTOL)
    assert_allclose(nxt, loop.Ad @ xi + loop.Bd[:, 0] * jet[0], rtol=COEF_RTOL)
    with pytest.raises(ParameterError, match=f"e_jet: expected {order} values"):
        loop.step(xi, np.zeros(order + 1))


def test_discrete_loop_derivative_gains_act_on_their_derivatives():
    loop = discretize(chain_loop([8.0, 12.0, 6.0]), 0.01, order=3)  # no state
    assert loop.k_derivatives == (-12.0, -6.0) and loop.k_velocity == -12.0
    assert loop.step([], (0.0, 0.0, 1.0))[0] == -6.0
    assert loop.step([], (0.0, 1.0, 0.0))[0] == -12.0
    assert loop.step([], (1.0, 0.0, 0.0))[0] == -8.0


def test_discrete_outer_loop_is_validated_and_frozen():
    loop = discretize(pid_loop(3.0, 1.5, 2.0), 0.05)
    with pytest.raises(dataclasses.FrozenInstanceError):
        loop.Ts = 1.0
    with pytest.raises(ValueError):
        loop.Ad[0, 0] = 2.0  # read-only array
    eye, zero = np.eye(1), np.zeros((1, 1))
    with pytest.raises(ParameterError, match="Bd: expected shape"):
        DiscreteOuterLoop(eye, np.zeros((2, 1)), zero, zero, (0.0,), 0.1, "zoh")
    with pytest.raises(ParameterError, match="method"):
        DiscreteOuterLoop(eye, zero, zero, zero, (0.0,), 0.1, "euler")
    with pytest.raises(ParameterTypeError, match="k_derivatives: expected a sequence"):
        DiscreteOuterLoop(eye, zero, zero, zero, 0.5, 0.1, "zoh")
    with pytest.raises(ParameterError, match=r"^k_derivatives\[1\]: expected a finite number, got inf$"):
        DiscreteOuterLoop(eye, zero, zero, zero, (0.5, float("inf")), 0.1, "zoh")
    first = DiscreteOuterLoop(eye, zero, zero, zero, (), 0.1, "zoh")
    assert first.order == 1
    with pytest.raises(AttributeError, match="order >= 2"):
        first.k_velocity  # noqa: B018
    assert not hasattr(first, "k_velocity")


@pytest.mark.parametrize("Ts, method", [(0.0, "zoh"), (-1.0, "zoh"), (float("nan"), "zoh"), (0.1, "foh")])
def test_discretize_rejects_bad_sampling(Ts, method):
    with pytest.raises(ParameterError):
        discretize(pd_loop(1.0, 1.0), Ts, method)


# --- continuous and sampled error dynamics ----------------------------------------------------------


@pytest.mark.parametrize("order, name, G", SHAPES, ids=SHAPE_IDS)
def test_error_system_eigenvalues_are_closed_loop_poles(order, name, G):
    sys = error_system(G, order)
    n = split_improper(G, order)[0].den[0][0].size - 1
    assert sys.nstates == order + n and sys.noutputs == order + 1
    # The characteristic polynomial of A is s^r D - N (monic D from the realization; repeated roots make
    # eigenvalues ill-conditioned, the polynomial is not).
    num, den = (np.asarray(c, dtype=float) for c in exact_polynomials(G, order))
    char = np.polysub(np.polymul(np.append([1.0], np.zeros(order)), den), num) / den[0]
    if len(certify(G, order).cancellations) == 0:
        assert_allclose(np.poly(sys.A), char, rtol=EIG_RTOL, atol=EIG_RTOL * np.max(np.abs(char)))
    # Outputs are e, e', ..., e^(r): each is the derivative of the one before.
    C, A = sys.C, sys.A
    for j in range(order):
        assert_allclose(C[j + 1], C[j] @ A, rtol=COEF_RTOL, atol=1e-15)


@pytest.mark.parametrize("kp, kd, Ts", [(1.0, 2.0, 0.1), (4.0, 1.0, 0.3), (25.0, 6.0, 0.02)])
def test_sampled_pd_matrix_matches_closed_form(kp, kd, Ts):
    # ZOH double integrator closed with a = -kp e - kd e': trace 2 - kd T - kp T^2/2,
    # determinant 1 - kd T + kp T^2/2.
    M = sampled_error_matrix(pd_loop(kp, kd), Ts)
    assert_allclose(np.trace(M), 2 - kd * Ts - kp * Ts**2 / 2, rtol=COEF_RTOL)
    assert_allclose(np.linalg.det(M), 1 - kd * Ts + kp * Ts**2 / 2, rtol=1e-10)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("Ts", [0.01, 0.2])
def test_chain_zoh_is_the_exponential_of_the_integrator_chain(order, Ts):
    # [[Phi, Gamma], [0, 1]] = expm([[shift, e_r], [0, 0]] Ts): an independent ZOH of r integrators.
    A = np.diag(np.ones(order), 1)
    aug = scipy.linalg.expm(A * Ts)
    phi, gamma = chain_zoh(order, Ts)
    assert_allclose(phi, aug[:order, :order], rtol=ZOH_RTOL, atol=1e-15)
    assert_allclose(gamma, aug[:order, order], rtol=ZOH_RTOL)
    exact_phi, exact_gamma = chain_zoh(order, Fraction(1, 4))
    assert exact_gamma[-1] == Fraction(1, 4) and exact_phi[0][-1] == Fraction(1, 4) ** (order - 1) / math.factorial(
        order - 1)


@pytest.mark.parametrize("order, name, G", SHAPES, ids=SHAPE_IDS)
def test_sampled_error_matrix_is_zoh_of_the_closed_loop(order, name, G):
    # Simulate the sampled loop step by step: the chain integrated exactly over each sample (expm of the
    # augmented chain with the held command), the controller stepped by DiscreteOuterLoop.step.
    Ts = 0.05
    loop = discretize(G, Ts, "zoh", order)
    M = sampled_error_matrix(G, Ts, "zoh", order)
    A = np.diag(np.ones(order), 1)
    aug = scipy.linalg.expm(A * Ts)
    rng = np.random.default_rng(7)
    x = rng.normal(size=order + loop.n_states)
    chain, xi = x[:order], x[order:]
    u, xi_next = loop.step(xi, chain)
    nxt = np.concatenate([aug[:order, :order] @ chain + aug[:order, order] * u, xi_next])
    assert_allclose(M @ x, nxt, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("kp, kd", [(1.0, 2.0), (4.0, 1.0), (9.0, 0.6)])
def test_sampled_pd_stability_boundary(kp, kd):
    # Jury: stable iff Ts < min(2/kd, 2 kd/kp).
    T_max = min(2 / kd, 2 * kd / kp)
    assert sampled_error_stability(pd_loop(kp, kd), 0.99 * T_max).stable
    rho, ok = sampled_error_stability(pd_loop(kp, kd), 1.01 * T_max)
    assert not ok and rho > 1.0


@pytest.mark.parametrize("method", ["zoh", "tustin"])
@pytest.mark.parametrize("order", ORDERS)
def test_sampled_stability_small_ts_matches_continuous(order, method):
    G = pole_placement_loop(order, 2.0, integral=True) if order > 1 else chain_loop([2.0])
    Ts = 1e-3
    rho, ok = sampled_error_stability(G, Ts, method, order)
    assert ok
    # A repeated pole splits under sampling (by ~Ts^(1/m)), so compare with the simple-pole case only.
    if certify(G, order).pole_multiplicities[-1][1] == 1:
        assert_allclose(rho, math.exp(-certify(G, order).decay_rate * Ts), rtol=SMALL_TS_RTOL)
    assert not sampled_error_stability(G, 2.0, method, order).stable


def test_sampled_stability_small_ts_pid_matches_continuous():
    G = pid_from_natural_frequency(2.0, 0.7, 1.0)
    rho, ok = sampled_error_stability(G, 1e-3)
    assert ok
    assert_allclose(rho, math.exp(-certify(G).decay_rate * 1e-3), rtol=SMALL_TS_RTOL)


def test_figure_data_and_plots():
    from matplotlib.figure import Figure

    from flatdesign.report.outer_loop_figures import (
        criterion2_data,
        criterion2_plot,
        error_response_data,
        error_response_plot,
        pole_map_data,
        pole_map_plot,
    )

    G = pid_from_natural_frequency(2.0, 0.7)
    c2 = criterion2_data(G, n=300)
    cert = certify(G)
    assert c2.worst_omega == cert.criterion2_omega and c2.worst_value == cert.criterion2_min
    assert c2.magnitude.min() >= cert.criterion2_min * (1 - 1e-12)  # samples never beat the exact min
    pm = pole_map_data(G)
    assert_allclose(pm.g_poles, [0.0], atol=1e-15) and pm.closed_loop_poles.size == 3
    er = error_response_data(G, e0=0.3, e_dot0=0.0, n=200)
    assert er.e[0] == 0.3 and abs(er.e[-1]) < 1e-3
    for fig in (criterion2_plot(c2), pole_map_plot(pm), error_response_plot(er)):
        assert isinstance(fig, Figure) and len(fig.axes) == 1
    assert criterion2_plot(c2).axes[0].get_xscale() == "log"


@pytest.mark.parametrize("order", ORDERS)
def test_figure_data_for_any_order(order):
    from flatdesign.report.outer_loop_figures import criterion2_data, criterion2_plot, error_response_data

    G = pole_placement_loop(order, 2.0, integral=True)
    data = criterion2_data(G, n=400, order=order)
    cert = certify(G, order)
    s = 1j * data.omega
    assert_allclose(data.magnitude, np.abs(s**order - G(s)), rtol=COEF_RTOL)
    assert data.order == order and data.worst_value == cert.criterion2_min
    assert data.magnitude.min() >= cert.criterion2_min * (1 - 1e-12)
    label = criterion2_plot(data).axes[0].get_lines()[0].get_label()
    assert (f"^{{{order}}}" in label) is (order != 2)
    er = error_response_data(G, e0=0.3, n=100, t_final=20.0, order=order)
    assert er.e[0] == 0.3 and abs(er.e[-1]) < 1e-6
    if order == 1:
        with pytest.raises(ParameterError, match=r"^e_dot0: expected 0 for order 1 \(e' is not a state\), got 1.0$"):
            error_response_data(G, e_dot0=1.0, order=1)
