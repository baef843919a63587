"""Outer-loop construction, splitting, discretization, sampled stability and loop search."""

import dataclasses
import math
import sys
import types

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

from flatdesign.control.certification import certify
from flatdesign.errors import ParameterError, ParameterTypeError, TransferFunctionError
from flatdesign.control.loop_search import fastest_loop, predict_tracking
from flatdesign.control.outer_loop import (DiscreteOuterLoop, discretize, error_system, make_outer_loop,
                                   pd_from_natural_frequency, pd_loop, pid_from_natural_frequency,
                                   pid_loop, sampled_error_matrix, sampled_error_stability,
                                   split_improper)

COEF_RTOL = 1e-12  # coefficients from a few float operations
EIG_RTOL = 1e-9
SIM_ATOL = 1e-6  # python-control's ODE integration of a 2-state system


def standin_wheel_speeds(p_dot, p_ddot, r, d, direction=1):
    """Differential-drive flat map: u = |p'|, omega = (p' x p'') / |p'|^2."""
    u = direction * np.hypot(p_dot[:, 0], p_dot[:, 1])
    omega = (p_dot[:, 0] * p_ddot[:, 1] - p_dot[:, 1] * p_ddot[:, 0]) / (p_dot[:, 0]**2 + p_dot[:, 1]**2)
    return np.column_stack([(u + omega * d / 2) / r, (u - omega * d / 2) / r])


def circle(t, radius=1.5, speed=0.3):
    """Vectorized circle reference: t -> (p, p', p''), each (N, 2) or (2,)."""
    t = np.asarray(t, dtype=float)
    a = speed / radius * t
    c, s = np.cos(a), np.sin(a)
    k = speed / radius
    return (np.stack([radius * c, radius * s], -1), np.stack([-speed * s, speed * c], -1),
            np.stack([-speed * k * c, -speed * k * s], -1))


def circle_scalar_only(t):
    if np.ndim(t):
        raise TypeError("scalar t only")
    return circle(float(t))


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


@pytest.mark.parametrize("bad, error", [
    ((0.0, 0.7), ParameterError), ((1.0, -0.1), ParameterError), ((float("inf"), 1.0), ParameterError),
    (("1", 0.7), ParameterTypeError), ((True, 0.7), ParameterTypeError),
])
def test_natural_frequency_helpers_validate(bad, error):
    with pytest.raises(error, match="wn|zeta"):
        pd_from_natural_frequency(*bad)


@pytest.mark.parametrize("G", [
    pd_loop(2.0, 3.0), pid_loop(3.0, 1.0, 2.5),
    make_outer_loop([-1.0, -4.0, -2.0], [2.0, 1.0]),  # improper, non-monic
    make_outer_loop([-3.0, -1.0], [1.0, 2.0]),  # proper
    make_outer_loop([-1.0], [1.0, 2.0, 1.0]),  # strictly proper
], ids=["pd", "pid", "improper", "proper", "strict"])
def test_split_improper_reconstructs_g(G):
    G_p, kv = split_improper(G)
    s = np.array([0.3j, 1.0 + 2.0j, 7.0j, -0.5 + 0.1j])
    assert_allclose(G_p(s) + kv * s, G(s), rtol=COEF_RTOL)
    num_p, den_p = G_p.num[0][0], G_p.den[0][0]
    assert len(num_p) <= len(den_p)


def test_split_improper_values():
    G_p, kv = split_improper(pid_loop(3.0, 1.0, 2.0))
    assert kv == -2.0
    assert G_p.num[0][0].tolist() == [-3.0, -1.0] and G_p.den[0][0].tolist() == [1.0, 0.0]


def test_make_outer_loop_rejects_second_derivative():
    with pytest.raises(TransferFunctionError, match="second derivative"):
        make_outer_loop([1.0, 0.0, 0.0], [1.0])


@pytest.mark.parametrize("num, den, match", [
    ([], [1.0], "at least one"), ([1.0], [0.0, 0.0], "zero polynomial"),
    ([1.0], [float("nan")], "finite"), ("12", [1.0], "sequence"),
])
def test_make_outer_loop_rejects_bad_coefficients(num, den, match):
    with pytest.raises((TransferFunctionError, ParameterError, ParameterTypeError), match=match):
        make_outer_loop(num, den)


def test_discretize_pd_has_zero_states():
    loop = discretize(pd_loop(4.0, 2.0), 0.01, "zoh")
    assert loop.Ad.shape == (0, 0) and loop.Bd.shape == (0, 1) and loop.Cd.shape == (1, 0)
    assert loop.Dd.shape == (1, 1) and loop.Dd[0, 0] == -4.0 and loop.k_velocity == -2.0


@pytest.mark.parametrize("method", ["zoh", "tustin"])
def test_discretize_pid_matches_sample_system(method):
    G = pid_loop(3.0, 1.5, 2.0)
    Ts = 0.05
    loop = discretize(G, Ts, method)
    assert loop.n_states == 1 and loop.method == method and loop.Ts == Ts
    G_p, _ = split_improper(G)
    ref = control.sample_system(control.ss(G_p), Ts, method=method)
    z = np.exp(1j * np.array([0.1, 0.7, 2.0]))
    ours = control.ss(loop.Ad, loop.Bd, loop.Cd, loop.Dd, Ts)
    assert_allclose(ours(z), ref(z), rtol=COEF_RTOL)
    # the integrator maps to a pole at z = 1 for both methods
    assert_allclose(loop.Ad, [[1.0]], rtol=COEF_RTOL)


def test_discrete_loop_step_matches_matrices():
    loop = discretize(pid_loop(3.0, 1.5, 2.0), 0.05)
    xi = np.array([0.2])
    corr, nxt = loop.step(xi, 0.1, -0.3)
    assert_allclose(corr, (loop.Cd @ xi)[0] + loop.Dd[0, 0] * 0.1 + loop.k_velocity * -0.3, rtol=COEF_RTOL)
    assert_allclose(nxt, loop.Ad @ xi + loop.Bd[:, 0] * 0.1, rtol=COEF_RTOL)


def test_discrete_outer_loop_is_validated_and_frozen():
    loop = discretize(pid_loop(3.0, 1.5, 2.0), 0.05)
    with pytest.raises(dataclasses.FrozenInstanceError):
        loop.Ts = 1.0
    with pytest.raises(ValueError):
        loop.Ad[0, 0] = 2.0  # read-only array
    with pytest.raises(ParameterError, match="Bd must have shape"):
        DiscreteOuterLoop(np.eye(1), np.zeros((2, 1)), np.zeros((1, 1)), np.zeros((1, 1)), 0.0, 0.1, "zoh")
    with pytest.raises(ParameterError, match="method"):
        DiscreteOuterLoop(np.eye(1), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), 0.0, 0.1, "euler")


@pytest.mark.parametrize("Ts, method", [(0.0, "zoh"), (-1.0, "zoh"), (float("nan"), "zoh"), (0.1, "foh")])
def test_discretize_rejects_bad_sampling(Ts, method):
    with pytest.raises(ParameterError):
        discretize(pd_loop(1.0, 1.0), Ts, method)


@pytest.mark.parametrize("kp, kd, Ts", [(1.0, 2.0, 0.1), (4.0, 1.0, 0.3), (25.0, 6.0, 0.02)])
def test_sampled_pd_matrix_matches_closed_form(kp, kd, Ts):
    # ZOH double integrator closed with a = -kp e - kd e': trace 2 - kd T - kp T^2/2,
    # determinant 1 - kd T + kp T^2/2.
    M = sampled_error_matrix(pd_loop(kp, kd), Ts)
    assert_allclose(np.trace(M), 2 - kd * Ts - kp * Ts**2 / 2, rtol=COEF_RTOL)
    assert_allclose(np.linalg.det(M), 1 - kd * Ts + kp * Ts**2 / 2, rtol=1e-10)


@pytest.mark.parametrize("kp, kd", [(1.0, 2.0), (4.0, 1.0), (9.0, 0.6)])
def test_sampled_pd_stability_boundary(kp, kd):
    # Jury: stable iff Ts < min(2/kd, 2 kd/kp).
    T_max = min(2 / kd, 2 * kd / kp)
    assert sampled_error_stability(pd_loop(kp, kd), 0.99 * T_max).stable
    rho, ok = sampled_error_stability(pd_loop(kp, kd), 1.01 * T_max)
    assert not ok and rho > 1.0


@pytest.mark.parametrize("method", ["zoh", "tustin"])
def test_sampled_stability_small_ts_matches_continuous(method):
    G = pid_from_natural_frequency(2.0, 0.7, 1.0)
    Ts = 1e-3
    rho, ok = sampled_error_stability(G, Ts, method)
    assert ok
    assert_allclose(rho, math.exp(-certify(G).decay_rate * Ts), rtol=1e-5)
    assert not sampled_error_stability(G, 2.0, method).stable


def test_error_system_eigenvalues_are_closed_loop_poles():
    G = pid_from_natural_frequency(1.5, 0.6, 0.8)
    eig = np.linalg.eigvals(error_system(G).A)
    assert_allclose(np.sort_complex(eig), np.sort_complex(np.array(certify(G).closed_loop_poles)),
                    rtol=EIG_RTOL)


def test_predict_tracking_matches_critically_damped_solution():
    wn, e0, ed0 = 1.3, 0.2, -0.1
    t = np.linspace(0.0, 6.0, 301)
    ref = circle(0.0)
    pred = predict_tracking(pd_from_natural_frequency(wn, 1.0), circle, ref[0] + [e0, 0.0],
                            ref[1] + [ed0, 0.0], t, 0.05, 0.3, wheel_speed_fn=standin_wheel_speeds)
    expected = (e0 + (e0 * wn + ed0) * t) * np.exp(-wn * t)
    assert_allclose(pred.error[:, 0], expected, atol=SIM_ATOL)
    assert_allclose(pred.error[:, 1], 0.0, atol=SIM_ATOL)


def test_predict_tracking_on_reference_gives_reference_wheel_speeds():
    t = np.linspace(0.0, 5.0, 51)
    p, v, _ = circle(0.0)
    pred = predict_tracking(pid_from_natural_frequency(1.0, 0.7), circle_scalar_only, p, v, t,
                            0.05, 0.3, wheel_speed_fn=standin_wheel_speeds)
    # circle: u = 0.3 m/s, omega = 0.2 rad/s
    assert_allclose(pred.wheel_speeds, np.tile([(0.3 + 0.03) / 0.05, (0.3 - 0.03) / 0.05], (51, 1)),
                    rtol=1e-9)


def test_default_wheel_speed_fn_is_imported_lazily(monkeypatch):
    fake = types.ModuleType("flatdesign.control.inner_loop")
    calls = []

    def fn(p_dot, p_ddot, r, d, direction=1):
        calls.append(direction)
        return standin_wheel_speeds(p_dot, p_ddot, r, d, direction)

    fake.wheel_speeds_from_flat_output = fn
    monkeypatch.setitem(sys.modules, "flatdesign.control.inner_loop", fake)
    p, v, _ = circle(0.0)
    predict_tracking(pd_loop(1.0, 2.0), circle, p, v, np.linspace(0, 1, 11), 0.05, 0.3, direction=-1)
    assert calls == [-1]


@pytest.fixture(scope="module")
def pd_design():
    p, v, _ = circle(0.0)
    return fastest_loop("pd", 12.0, circle, 0.05, 0.3, 1.2, p0=p + [0.0, -0.25], v0=v,
                        t_final=15.0, n_samples=601, wheel_speed_fn=standin_wheel_speeds)


def test_fastest_loop_meets_constraints(pd_design):
    assert pd_design.certificate.ok and pd_design.certificate.criterion2_min >= 1.2
    assert pd_design.peak_wheel_speed <= 12.0
    assert_allclose(pd_design.decay_rate, pd_design.wn * min(pd_design.zeta, 1.0), rtol=1e-6)


def test_fastest_loop_is_locally_fastest(pd_design):
    # 1 % faster at the same zeta breaks the wheel-speed limit (search rtol 1e-3).
    p, v, _ = circle(0.0)
    faster = pd_from_natural_frequency(pd_design.wn * 1.01, pd_design.zeta)
    pred = predict_tracking(faster, circle, p + [0.0, -0.25], v, np.linspace(0, 15, 601),
                            0.05, 0.3, wheel_speed_fn=standin_wheel_speeds)
    assert pred.peak_wheel_speed > 12.0


def test_fastest_pid_loop_and_infeasible_limit():
    p, v, _ = circle(0.0)
    kw = dict(p0=p + [0.1, 0.0], v0=v, t_final=10.0, n_samples=201, n_grid=15,
              wheel_speed_fn=standin_wheel_speeds)
    best = fastest_loop("pid", 15.0, circle, 0.05, 0.3, **kw)
    assert best.kind == "pid" and best.alpha == 1.0 and best.peak_wheel_speed <= 15.0
    with pytest.raises(ParameterError, match="reference alone needs 6.6"):
        fastest_loop("pd", 5.0, circle, 0.05, 0.3, **kw)


@pytest.mark.parametrize("kwargs, match", [
    (dict(kind="p"), "kind"), (dict(margin=0.9), "margin"), (dict(wheel_speed_limit=-1.0), "wheel_speed_limit"),
    (dict(r=0.0), "r must"), (dict(p0=[0.0]), "p0"), (dict(reference=3), "reference"),
])
def test_fastest_loop_validates(kwargs, match):
    args = dict(kind="pd", wheel_speed_limit=10.0, reference=circle, r=0.05, d=0.3, margin=1.2,
                p0=[1.5, 0.0], v0=[0.0, 0.3], t_final=5.0, wheel_speed_fn=standin_wheel_speeds)
    args.update(kwargs)
    with pytest.raises((ParameterError, ParameterTypeError), match=match):
        fastest_loop(**args)


def test_figure_data_and_plots():
    from matplotlib.figure import Figure

    from flatdesign.report.outer_loop_figures import (criterion2_data, criterion2_plot, error_response_data,
                                               error_response_plot, pole_map_data, pole_map_plot)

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
