"""Baselines share the simulator and saturation; plant linearization vs feedforward far away."""

import math

import numpy as np
import pytest

from flatdesign.baselines import BASELINES, baseline_comparison_data, make_baseline
from flatdesign.simulation_figures import baseline_comparison_plot
from flatdesign.design import load_design
from flatdesign.errors import ParameterError
from flatdesign.simulator import simulate


@pytest.fixture(scope="module")
def default():
    return load_design("default")


@pytest.mark.parametrize("name", BASELINES)
def test_baseline_tracks_near_reference(default, name):
    import dataclasses
    d = dataclasses.replace(default, duration=30.0)
    res = simulate(d, make_baseline(name, d))
    assert res.error_norm[-1] < 1e-3
    assert np.max(np.abs(res.wheels)) <= d.robot.wheel_speed_max * (1 + 1e-12)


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
