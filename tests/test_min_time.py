"""Minimum-time bound: a case with a known answer, the default design, the CLI."""

import dataclasses
import json
import math

import numpy as np
import pytest

from flatdesign.cli import main
from flatdesign.errors import OptimizationError, ParameterError
from flatdesign.simulation import min_time
from flatdesign.simulation.design import load_design
from flatdesign.simulation.references import Line


@pytest.fixture(scope="module")
def design():
    return load_design("default")


def _line_design(design, gap, v_ref, heading=0.3):
    """Robot on the line, facing along it, ``gap`` m behind a reference moving at ``v_ref``."""
    start = (gap * math.cos(heading), gap * math.sin(heading))
    return dataclasses.replace(design, reference=Line(start=start, heading=heading, speed=v_ref),
                               initial=design.initial.replace(pose=(0.0, 0.0, heading)))


ANALYTIC_TOL_S = 1e-4  # the issue's requirement: T* matches the analytic minimum to 1e-4 s


@pytest.mark.parametrize("gap, v_ref", [(0.5, 0.1), (0.3, 0.05)])
def test_straight_line_catch_up_has_the_analytic_time(design, gap, v_ref):
    """Full speed until caught up: ``T* = gap / (v_max - v_ref)``, ``v_max = r w_max``."""
    v_max = design.plant.wheel_radius * design.plant.wheel_speed_max
    res = min_time.minimum_time(_line_design(design, gap, v_ref), intervals=20)
    assert res.solver_status == "Solve_Succeeded"
    assert res.min_time_s == pytest.approx(gap / (v_max - v_ref), rel=1e-6)
    assert res.terminal_residual < 1e-8
    assert np.all(np.abs(res.actuators) <= design.plant.wheel_speed_max * (1 + 1e-8))


def test_default_design_bound_matches_the_analytic_minimum(design):
    summary = min_time.bound_summary(design, intervals=40)
    assert summary["solver_status"] == "Solve_Succeeded" and summary["converged"] is True
    analytic = summary["analytic"]
    assert analytic["exact"] and analytic["matches"]
    assert summary["min_time_s"] == pytest.approx(analytic["min_time_s"], abs=ANALYTIC_TOL_S)
    assert analytic["min_time_s"] == pytest.approx(3.9657, abs=5e-5)  # the issue's value
    assert 0 < summary["min_time_s"] < summary["settling_time_s"]  # the controller is slower than the optimum
    assert 0 <= summary["hold_time_s"] <= design.controller.sample_time
    assert summary["settling_ratio"] == pytest.approx(summary["settling_time_s"] / summary["min_time_s"])
    assert summary["terminal_residual"] < 1e-6


def test_bound_does_not_depend_on_the_gains():
    """The issue's repro: the slow `paper` loop seeded IPOPT into a local minimum (21.46 s). T* is a
    property of the robot, its limits, its start and the reference: the same as `default`'s."""
    paper = min_time.bound_summary(load_design("paper"), intervals=40)
    assert paper["converged"] and paper["analytic"]["matches"]
    assert paper["min_time_s"] == pytest.approx(3.9657, abs=ANALYTIC_TOL_S)


def test_every_start_is_gain_independent_but_the_first(design, replace_extras):
    """Without the analytic path, the pole-placement starts (independent of the gains) still reach T*."""
    from flatdesign.plants import ddwmr
    replace_extras(ddwmr.MODEL, analytic_min_time=None)
    res = min_time.minimum_time(load_design("paper"), intervals=40)
    names = [name for name, _, _ in res.starts]
    assert names[0] == "design's closed loop" and any("pole placement" in n for n in names)
    assert res.converged and res.min_time_s == pytest.approx(3.9657, abs=1e-3)


def test_min_time_data_and_plot(design):
    data = min_time.min_time_data(design, intervals=20)
    summary = data.summary
    assert data.optimal_states.shape == (22, 3) and data.optimal_actuators.shape == (21, 2)
    assert np.allclose(data.optimal_states[0], design.initial.pose)
    from flatdesign.report.min_time_figures import min_time_plot
    min_time_plot(data)
    # one settling definition (metrics.tracking_metrics) and one ratio (bound_summary's)
    from flatdesign.report.tables import min_time_markdown
    table = min_time_markdown(data)
    assert f"{summary['settling_ratio']:.2f}" in table and "20 piecewise-constant intervals" in table
    assert "analytic minimum" in table


def test_bound_reaches_the_issue_goal(design):
    """The issue's goal: with the CLI's default grid, the default design settles within 1.5 T*."""
    summary = min_time.bound_summary(design)  # 60 intervals, as `flatdesign bound`
    assert summary["converged"] and summary["intervals"] == 60
    assert summary["settling_ratio"] <= 1.5


def test_no_start_beats_the_proved_lower_bound(design, replace_extras):
    """Every converged start is feasible, so none may end below the effort bound of the DDWMR;
    with the analytic path as a start, every grid reaches that global minimum (N -> 2N nests)."""
    from flatdesign.plants import ddwmr
    lower = ddwmr.analytic_min_time(design)["lower_bound_s"]
    on_grid = [min_time.minimum_time(design, intervals=n).min_time_s for n in (10, 20)]
    assert on_grid[1] <= on_grid[0] + 1e-9 and on_grid[0] == pytest.approx(lower, abs=1e-8)
    replace_extras(ddwmr.MODEL, analytic_min_time=None)
    res = min_time.minimum_time(design, intervals=10)
    for name, T, converged in res.starts:
        if converged:
            assert T >= lower - 1e-8, name


def test_shooting_reuses_the_simulator_rk4(design):
    from flatdesign.simulation.simulator import plant_step_function
    problem = min_time._Problem(design, 4)
    shoot = problem.shoot
    assert shoot.name() == "fd_shoot" and shoot.name_in() == ["x", "act", "h"]
    assert shoot.name_out() == ["x_next"]
    fixed = plant_step_function(design.model, 0.01, 4)
    args = ([0.1, -0.2, 0.3], [5.0, 6.0])
    assert np.array_equal(np.array(shoot(*args, 0.01)), np.array(fixed(*args, design.plant.vector)))  # bit for bit


def test_unfinished_taylor_loop_is_flagged(design, monkeypatch, capsys, replace_extras):
    from flatdesign.plants import ddwmr
    replace_extras(ddwmr.MODEL, analytic_min_time=None)  # its start sits at T* already
    res = min_time.minimum_time(design, intervals=20, max_iter=1)  # curved reference: one expansion is not exact
    assert res.converged is False and res.iterations == 1 and res.terminal_residual > 1e-8
    real = min_time.minimum_time
    monkeypatch.setattr(min_time, "minimum_time", lambda *a, **k: real(*a, **dict(k, max_iter=1)))
    assert main(["bound", "--intervals", "20", "--json"]) == 1  # printed, but not a success
    out = json.loads(capsys.readouterr().out)
    assert out["converged"] is False


def _failing_solve(monkeypatch, fail_on):
    """Make IPOPT stop after one iteration on the solves numbered in ``fail_on`` (a genuine solver failure)."""
    import casadi as ca
    real = ca.Opti.solve
    calls = []

    def solve(self):
        calls.append(1)
        if len(calls) in fail_on:
            self.solver("ipopt", {"ipopt.max_iter": 1, "ipopt.print_level": 0, "print_time": False,
                                  "ipopt.sb": "yes"})
        return real(self)
    monkeypatch.setattr(ca.Opti, "solve", solve)


def test_ipopt_failure_is_one_line(monkeypatch, capsys):
    _failing_solve(monkeypatch, range(1, 1000))  # every start fails
    assert main(["bound", "--intervals", "20"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "IPOPT" in err[0] and "Traceback" not in err[0]
    _failing_solve(monkeypatch, range(1, 1000))
    with pytest.raises(OptimizationError, match="design"):
        min_time.minimum_time(load_design("default"), intervals=20)


def test_a_failing_start_is_flagged_and_another_wins(design, monkeypatch, replace_extras):
    from flatdesign.plants import ddwmr
    replace_extras(ddwmr.MODEL, analytic_min_time=None)
    _failing_solve(monkeypatch, (2,))  # the first start's second expansion fails
    res = min_time.minimum_time(design, intervals=20)
    assert res.starts[0][2] is False  # flagged
    assert res.converged and res.start != res.starts[0][0]


def test_unreachable_reference_is_rejected_up_front(design, capsys, tmp_path):
    v_max = design.plant.wheel_radius * design.plant.wheel_speed_max
    fast = _line_design(design, 0.5, 1.2 * v_max)
    with pytest.raises(ParameterError, match=r"^reference: expected \|u\| <= 0\.22011 .* got 0\.264"):
        min_time.minimum_time(fast)
    toml = tmp_path / "fast.toml"
    toml.write_text(_LINE_TOML.replace("speed = 0.1\n[controller]", "speed = 0.3\n[controller]"))
    assert main(["bound", "--design", str(toml), "--intervals", "20"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "reference" in err[0] and "0.3" in err[0]


def test_huge_intervals_are_rejected_at_once(capsys):
    import time
    start = time.perf_counter()
    assert main(["bound", "--intervals", "100000000"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "intervals" in err[0] and str(min_time.MAX_INTERVALS) in err[0]
    assert time.perf_counter() - start < 5


def test_bound_json_is_strict(monkeypatch, capsys):
    fake = {"design": "x", "min_time_s": 0.0, "settling_time_s": 1.0, "settling_ratio": math.inf,
            "max_error_m": float("nan"), "intervals": 2, "hold_time_s": 0.0, "terminal_residual": 0.0,
            "taylor_iterations": 1, "solver_status": "Solve_Succeeded", "converged": True}
    monkeypatch.setattr(min_time, "bound_summary", lambda *a, **k: dict(fake))
    assert main(["bound", "--json"]) == 0
    out = capsys.readouterr().out
    assert "Infinity" not in out and "NaN" not in out
    assert json.loads(out)["settling_ratio"] is None


_LINE_TOML = """duration = 30.0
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
"""


def test_bound_cli_json(tmp_path, capsys):
    toml = tmp_path / "line.toml"
    toml.write_text(_LINE_TOML)
    assert main(["bound", "--design", str(toml), "--intervals", "20", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["converged"] is True
    assert out["min_time_s"] == pytest.approx(0.4 / (0.033 * 6.67 - 0.1), rel=1e-6)
    assert {"min_time_s", "settling_time_s", "settling_ratio"} <= set(out)


def test_bad_arguments(design):
    with pytest.raises(ParameterError, match="intervals"):
        min_time.minimum_time(design, intervals=1)
    with pytest.raises(ParameterError, match="intervals"):
        min_time.minimum_time(design, intervals=min_time.MAX_INTERVALS + 1)
    with pytest.raises(ParameterError, match="max_iter"):
        min_time.minimum_time(design, max_iter=0)
    assert main(["bound", "--design", "/no/such/file.toml"]) == 2


#: The car design's continuous-time minimum catch-up time (s), computed independently of this optimizer
#: (Reeds-Shepp paths to the moving lemniscate and an optimizer stepping exact circular arcs): 1.5236800 s.
CAR_TRUE_MIN_S = 1.5236800
#: Its last digit: T* may not fall below CAR_TRUE_MIN_S by more than this (a lower T* would be a wrong bound).
CAR_TRUE_MIN_ABS_S = 5e-8
#: How close T* must come to it from above (relative): piecewise-constant commands reach it on a fine enough grid.
CAR_BOUND_RTOL = 1e-6


def _check_car_bound(res):
    assert res.converged and res.integrator == "exact flow"
    assert res.min_time_s >= CAR_TRUE_MIN_S - CAR_TRUE_MIN_ABS_S  # a bound, not below the true minimum
    assert res.min_time_s <= CAR_TRUE_MIN_S * (1 + CAR_BOUND_RTOL)


def test_car_bound_steps_the_exact_flow_and_is_not_below_the_true_minimum():
    """RK4 substeps put the car's T* at 1.5236779 s, below the true minimum; the exact arcs do not."""
    _check_car_bound(min_time.minimum_time(load_design("car"), intervals=20))


def test_every_start_is_solved_not_just_the_first_converged(monkeypatch):
    """On 60 intervals the pole-placement starts end in a local minimum (1.5493 s): put them first, and the
    design's own start, which reaches the true minimum, must still win."""
    real = min_time._starts

    def reordered(*args):
        starts = list(real(*args))
        return starts[1:] + starts[:1]

    monkeypatch.setattr(min_time, "_starts", reordered)
    res = min_time.minimum_time(load_design("car"), intervals=60)
    assert res.starts[0][0] != "design's closed loop" and res.starts[0][2]  # a converged start came first
    assert res.starts[0][1] > res.min_time_s * (1 + CAR_BOUND_RTOL)  # ... at a worse local minimum
    _check_car_bound(res)
    assert res.start == "design's closed loop"


def test_an_unconverged_start_is_no_bound_in_json_or_text(design, monkeypatch, capsys):
    t = np.array([0.0, 1.0, 2.0])
    fake = min_time.MinTimeResult(2.0, t, np.zeros((3, 3)), np.zeros((2, 2)), 0.0, 2, 0.0, "Solve_Succeeded", True,
                                  "b", (("a", 1.5, False), ("b", 2.0, True)), "exact flow")
    monkeypatch.setattr(min_time, "minimum_time", lambda *a, **k: fake)
    monkeypatch.setattr(min_time, "_design_metrics", lambda d: {"settling_time_s": 3.0, "max_error_m": 0.1})
    summary = min_time.bound_summary(design)
    assert summary["integrator"] == "exact flow"
    a, b = summary["starts"]
    assert a["converged"] is False and "min_time_s" not in a and a["last_estimate_s"] == 1.5
    assert "no bound" in a["note"]
    assert b == {"start": "b", "converged": True, "min_time_s": 2.0}
    assert main(["bound"]) == 0
    text = capsys.readouterr().out
    assert "a: not converged (last estimate 1.5000000 s, no bound)" in text and "b: 2.0000000 s" in text
    assert "exact flow" in text
