"""Baselines share the simulator and saturation; plant linearization vs feedforward far away."""

import math

import numpy as np
import pytest

from flatdesign.errors import ParameterError
from flatdesign.plants.ddwmr.baselines import BASELINES, baseline_comparison_data, make_baseline
from flatdesign.report.simulation_figures import baseline_comparison_plot
from flatdesign.simulation.design import load_design
from flatdesign.simulation.simulator import simulate


@pytest.fixture(scope="module")
def default():
    return load_design("default")


@pytest.mark.parametrize("name", BASELINES)
def test_baseline_tracks_near_reference(default, name):
    import dataclasses
    d = dataclasses.replace(default, duration=30.0)
    res = simulate(d, make_baseline(name, d))
    assert res.error_norm[-1] < 1e-3
    assert np.max(np.abs(res.actuators)) <= d.robot.wheel_speed_max * (1 + 1e-12)


@pytest.fixture(scope="module")
def rows(default):
    return baseline_comparison_data(default, offsets=(1.0,), bearings=(0.0,), headings=(0.0, math.pi),
                                    duration=30.0)


def test_plant_linearization_converges_far_away(rows):
    pl = [r for r in rows if r["method"] == "plant_linearization"]
    assert pl and all(r["settled"] for r in pl)


def test_feedforward_degrades_far_away(rows):
    ff = [r for r in rows if r["method"] == "feedforward"]
    pl = {(r["heading_error_rad"]): r for r in rows if r["method"] == "plant_linearization"}
    assert any((not r["settled"]) or r["iae_m_s"] > 2 * pl[r["heading_error_rad"]]["iae_m_s"] for r in ff)


def test_comparison_plot(rows, tmp_path):
    fig = baseline_comparison_plot(rows, tmp_path / "cmp.png")
    assert (tmp_path / "cmp.png").stat().st_size > 1000 and fig.axes


def test_unknown_baseline(default):
    with pytest.raises(ParameterError, match="name"):
        make_baseline("lqr", default)


def test_feedforward_command_is_the_controllers(default):
    # Same outer loop, same flat velocity p' = u n(theta) (inner_loop.flat_velocity_function): the
    # feedforward baseline commands the same a as plant linearization; only rho's arguments differ.
    ff = make_baseline("feedforward", default)
    config = default.controller_config()
    ours = config.step_function
    rng = np.random.default_rng(1)
    for _ in range(20):
        state = [rng.uniform(0.05, 0.2), *rng.uniform(-0.1, 0.1, ff.state_size - 1)]
        pose = [*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]
        ref = [*rng.uniform(-2, 2, 2), *rng.uniform(0.1, 0.2, 2), *rng.uniform(-0.1, 0.1, 2)]
        dist = rng.uniform(-0.1, 0.1, 2)
        our_state = config.initial_state(state[0])
        our_state[config.state_layout["xi"]] = state[1:]  # [u, xi_x, xi_y] in both, plus our plausibility check
        a_ff = np.array(ff.step_function(state, pose, ref, dist)[3]).ravel()
        a_ours = np.array(ours(our_state, pose, ref, dist)[3]).ravel()
        np.testing.assert_allclose(a_ff, a_ours, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize("name", BASELINES)
def test_baselines_follow_the_step_interface_and_bad_input_rule(default, name):
    """Same five outputs as the controller's step; an overflowing sample stops the wheels
    and keeps the state (fast mapaccum path and per-sample loop alike)."""
    import dataclasses

    from flatdesign.control.controller import STEP_OUTPUTS
    ctrl = make_baseline(name, default)
    assert ctrl.step_function.name_out() == list(STEP_OUTPUTS)
    ctrl.reset(0.15)
    before = ctrl.state.copy()
    wheels, flags = ctrl.step([1e308, 1e308, 1.5], [1.5, 0, 0, 0.15, -0.015, 0], [0, 0])
    assert not ctrl.last_valid and np.array_equal(wheels, [0.0, 0.0]) and not flags.any()
    assert np.array_equal(ctrl.state, before)
    d = dataclasses.replace(default, duration=5.0)
    dist = d.disturbance.samples(d.sample_times(), d.controller.sample_time).copy()
    dist[100, 1] = 1e308  # only the feedforward baseline reads the disturbance
    fast = simulate(d, ctrl, disturbance=dist)
    slow = simulate(d, ctrl, disturbance=dist, fast=False)
    assert np.array_equal(fast.actuators, slow.actuators) and np.array_equal(fast.state, slow.state)
    if name == "feedforward":
        assert np.array_equal(fast.actuators[100], [0.0, 0.0])
