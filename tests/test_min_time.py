"""Minimum-time bound: a case with a known answer, the default design, the CLI."""

import dataclasses
import json
import math

import numpy as np
import pytest

from flatdesign import min_time
from flatdesign.cli import main
from flatdesign.design import load_design
from flatdesign.errors import ParameterError
from flatdesign.references import Line


@pytest.fixture(scope="module")
def design():
    return load_design("default")


def _line_design(design, gap, v_ref, heading=0.3):
    """Robot on the line, facing along it, ``gap`` m behind a reference moving at ``v_ref``."""
    start = (gap * math.cos(heading), gap * math.sin(heading))
    return dataclasses.replace(design, reference=Line(start=start, heading=heading, speed=v_ref),
                               initial=dataclasses.replace(design.initial, pose=(0.0, 0.0, heading)))


@pytest.mark.parametrize("gap, v_ref", [(0.5, 0.1), (0.3, 0.05)])
def test_straight_line_catch_up_has_the_analytic_time(design, gap, v_ref):
    """Full speed until caught up: ``T* = gap / (v_max - v_ref)``, ``v_max = r w_max``."""
    v_max = design.robot.wheel_radius * design.robot.wheel_speed_max
    res = min_time.minimum_time(_line_design(design, gap, v_ref), intervals=20)
    assert res.solver_status == "Solve_Succeeded"
    assert res.min_time_s == pytest.approx(gap / (v_max - v_ref), rel=1e-6)
    assert res.terminal_residual < 1e-8
    assert np.all(np.abs(res.wheels) <= design.robot.wheel_speed_max * (1 + 1e-8))


def test_default_design_bound(design):
    summary = min_time.bound_summary(design, intervals=40)
    assert summary["solver_status"] == "Solve_Succeeded"
    assert 0 < summary["min_time_s"] < summary["settling_time_s"]  # a bound: no controller beats it
    assert summary["settling_ratio"] == pytest.approx(summary["settling_time_s"] / summary["min_time_s"])
    assert summary["terminal_residual"] < 1e-6
    data = min_time.min_time_data(design, intervals=20)
    assert data.optimal_poses.shape == (22, 3) and data.optimal_wheels.shape == (21, 2)
    assert np.allclose(data.optimal_poses[0], design.initial.pose)
    min_time.min_time_plot(data)


def test_bound_cli_json(tmp_path, capsys):
    toml = tmp_path / "line.toml"
    toml.write_text("""duration = 30.0
[robot]
wheel_radius = 0.033
track_width = 0.16
wheel_speed_max = 6.67
[reference]
type = "line"
start = [0.4, 0.0]
heading = 0.0
speed = 0.1
[controller]
type = "pd"
kp = 2.0
kd = 3.0
[initial]
pose = [0.0, 0.0, 0.0]
speed = 0.1
""")
    assert main(["bound", "--design", str(toml), "--intervals", "20", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["min_time_s"] == pytest.approx(0.4 / (0.033 * 6.67 - 0.1), rel=1e-6)
    assert {"min_time_s", "settling_time_s", "settling_ratio"} <= set(out)


def test_bad_arguments(design):
    with pytest.raises(ParameterError, match="intervals"):
        min_time.minimum_time(design, intervals=1)
    assert main(["bound", "--design", "/no/such/file.toml"]) == 2
