"""``flatdesign plan``: the fastest timing within the limits less a margin, tracked by the simulator within the limits.

The optimum is checked against a closed form (a circle: constant pace, the
outer wheel at its capped limit), the planned table is simulated in closed
loop, and the bad inputs of issue 15 (margin outside (0, 1), a path that
IPOPT cannot time) give one line and exit 2.
"""

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

import flatdesign
from flatdesign.cli import main
from flatdesign.errors import FlatdesignError, OptimizationError
from flatdesign.export.c_api import check_reference_size
from flatdesign.simulation.design import builtin_design_text, design_from_dict, load_design
from flatdesign.simulation.design_file import dump_design
from flatdesign.simulation.feasibility import reference_feasibility
from flatdesign.simulation.planning import PEAK_RTOL, check_margin, plan, reference_toml
from flatdesign.simulation.references import Spline, reference_from_table

MARGIN = 0.2
#: The timing spline's optimum against the closed form of a constant-pace circle (the optimum is in the family).
CIRCLE_RTOL = 1e-6
#: What the closed loop may add to the feedforward when it tracks from the reference's start (fraction of a limit).
FEEDBACK_SHARE = MARGIN
#: Tracking error of the planned reference from its start at rest (m).
TRACKING_M = 0.01


def _start_on(design, summary):
    """The design with the planned reference and the plant at rest at its start, facing along the path."""
    ref = reference_from_table(summary["reference"])
    (x, y), (dx, dy) = summary["start_point"], summary["start_direction"]
    values = {item.key: [0.0] * len(item.symbols) for item in design.model.initial}
    values["pose"] = [x, y, math.atan2(dy, dx)]
    return dataclasses.replace(design, reference=ref, initial=design.initial.replace(**values),
                               duration=summary["total_time_s"] + 5.0)


def test_plan_json_is_tracked_within_the_limits(capsys):
    from flatdesign.simulation.metrics import simulation_metrics
    from flatdesign.simulation.simulator import simulate
    assert main(["plan", "--design", "rest_to_rest", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["solver_status"] == "Solve_Succeeded" and out["reference"]["type"] == "spline"
    assert out["peak_fraction"] <= (1 - MARGIN) * (1 + PEAK_RTOL)
    assert out["peak_fraction"] >= (1 - MARGIN) * (1 - PEAK_RTOL)  # the optimum uses what it may: it is tight
    original = load_design("rest_to_rest")
    assert out["total_time_s"] < original.reference.move_time  # faster than the hand-written 30 s move
    d = _start_on(original, out)
    m = simulation_metrics(simulate(d))
    assert m["actuator_limit_respected"] and m["saturated_fraction"] == 0.0
    assert m["max_actuator_fraction"] <= 1 - MARGIN + FEEDBACK_SHARE / 10  # the feedback needs little of its share
    assert m["max_error_m"] <= TRACKING_M and m["settled"]


def test_circle_optimum_is_the_constant_pace_at_the_capped_outer_wheel():
    d = load_design("default")
    res = plan(d, margin=MARGIN)
    r, b, w_max, R = d.plant.wheel_radius, d.plant.track_width, d.plant.wheel_speed_max, d.reference.radius
    v = (1 - MARGIN) * r * w_max / (1 + b / (2 * R))
    assert res.periodic and res.total_time_s == pytest.approx(2 * math.pi * R / v, rel=CIRCLE_RTOL)
    assert res.reference.periodic and res.output_peak_fraction == pytest.approx(1 - MARGIN, rel=CIRCLE_RTOL)


def test_text_output_is_a_design_ready_table(capsys):
    assert main(["plan", "--design", "waypoints"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("# flatdesign plan --design waypoints --margin 0.2: total time")
    assert text.count("peak feedforward") == 1 and "# start at rest at [0, 0] m (direction of travel " in text  # one peak, units
    table = tomllib.loads(text)["reference"]
    ref = reference_from_table(table)
    assert isinstance(ref, Spline) and not ref.periodic and ref.degree == 5
    d = dataclasses.replace(load_design("waypoints"), reference=ref)
    report = reference_feasibility(ref, d.model, d.plant.vector, np.linspace(0, ref.times[-1], 5001))
    assert report.peak_ratio <= (1 - MARGIN) * (1 + PEAK_RTOL)
    assert ref.times[-1] < load_design("waypoints").reference.total_duration  # retimed faster
    assert reference_toml(table) in text


def test_a_plan_slower_than_the_designs_own_timing_says_so(tmp_path, capsys):
    """The circle at 0.2 m/s needs more than 80 % of the wheel-speed limit: the plan is slower, and says it."""
    fast = tmp_path / "fast.toml"
    fast.write_text(dump_design(load_design("default")).replace("speed = 0.15", "speed = 0.2", 1))
    assert main(["plan", "--design", str(fast)]) == 0
    text = capsys.readouterr().out
    own = 2 * math.pi * 1.5 / 0.2
    assert f"(the design's own: {own:.6g} s)" in text
    assert f"# note: not faster than the design's own timing of this path ({own:.6g} s)" in text
    assert main(["plan", "--design", str(fast), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["faster_than_design"] is False and out["total_time_s"] > out["design_time_s"] == pytest.approx(own)
    assert main(["plan", "--design", "default", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["faster_than_design"] is True


@pytest.mark.parametrize("margin", ["0", "1", "-0.1", "1.5", "1e-400"])
def test_margin_outside_the_open_unit_interval_exits_2(capsys, margin):
    assert main(["plan", "--design", "rest_to_rest", "--margin", margin]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "margin: expected a fraction in (0, 1)" in cap.err


@pytest.mark.parametrize("margin", ["nan", "inf", "0,2"])
def test_margin_that_is_not_a_number_exits_2(capsys, margin):
    with pytest.raises(SystemExit) as stop:  # the CLI's number parser refuses it before plan runs
        main(["plan", "--design", "rest_to_rest", "--margin", margin])
    assert stop.value.code == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "argument --margin" in cap.err


def test_check_margin_refuses_non_numbers():
    for bad in (True, "0.2", None):
        with pytest.raises(FlatdesignError, match="margin"):
            check_margin(bad)
    assert check_margin(0.25) == 0.25


def _car_design(tmp_path, radius):
    data = tomllib.loads(builtin_design_text("composite"))
    data["plant"] = {"model": "car", "wheelbase": 0.2, "steering_max": 0.5, "speed_max": 0.5}
    data["reference"]["segments"] = [{"type": "line", "length": 1.0}, {"type": "arc", "radius": radius,
                                                                       "angle": math.pi / 2}]
    data["reference"]["periodic"] = False
    data["duration"] = 10.0
    path = tmp_path / "car.toml"
    path.write_text(reference_free_toml(data))
    return str(path)


def reference_free_toml(data):
    """Write the few tables of a design back as TOML (test helper: numbers and flat tables only)."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, dict):
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)
    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += [f"[{k}]"] + [f"{kk} = {value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def test_a_turn_tighter_than_the_steering_allows_is_one_line_with_the_solver_status(tmp_path, capsys):
    # the car turns at most on a radius wheelbase / tan(steering_max) = 0.366 m, whatever the speed
    assert main(["plan", "--design", _car_design(tmp_path, 0.2)]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "Traceback" not in cap.err
    assert "plan: IPOPT found no timing within 0.8 of the actuator limits (status " in cap.err
    assert "|delta|" in cap.err and "geometry alone" in cap.err
    assert main(["plan", "--design", _car_design(tmp_path, 0.6), "--json"]) == 0  # a turn it can take
    assert json.loads(capsys.readouterr().out)["peak_actuator"] in ("delta", "v_cmd")


PLANT_TABLES = {
    "ddwmr": {"model": "ddwmr", "wheel_radius": 0.033, "track_width": 0.16, "wheel_speed_max": 6.67},
    "ddwmr_dynamic": {"model": "ddwmr_dynamic", "wheel_radius": 0.033, "track_width": 0.16, "mass": 1.0,
                      "yaw_inertia": 0.01, "torque_max": 0.01},
    "car": {"model": "car", "wheelbase": 0.2, "steering_max": 0.5, "speed_max": 0.5},
}


@pytest.mark.parametrize("plant", list(PLANT_TABLES))
def test_plan_on_each_plant_is_within_the_limits_and_tight(plant):
    data = tomllib.loads(builtin_design_text("waypoints"))
    data["plant"] = PLANT_TABLES[plant]
    data["controller"] = {"type": "poles", "pole": 2.0}
    data["initial"] = {"pose": [0.0, 0.0, 0.3]}
    data.pop("measurement_noise")
    d = design_from_dict(data, "w.toml")
    res = plan(d, margin=MARGIN, intervals=16)
    assert res.peak_fraction == pytest.approx(1 - MARGIN, rel=PEAK_RTOL)
    assert res.output_peak_fraction <= (1 - MARGIN) * (1 + 10 * PEAK_RTOL)
    assert res.max_deviation <= 1e-3
    ratio = reference_feasibility(res.reference, d.model, d.plant.vector, res.t, 1).peak_ratio
    assert ratio == pytest.approx(res.output_peak_fraction, rel=1e-9)
    # the simulator tracks the planned reference from rest at its start, within the limits
    from flatdesign.simulation.metrics import simulation_metrics
    from flatdesign.simulation.simulator import simulate
    m = simulation_metrics(simulate(_start_on(d, res.summary())))
    assert m["actuator_limit_respected"] and m["saturated_fraction"] == 0.0
    assert m["max_error_m"] <= TRACKING_M


def test_ipopt_failure_is_an_optimization_error(monkeypatch):
    import casadi as ca

    def fail(self):
        raise RuntimeError("Infeasible_Problem_Detected")

    monkeypatch.setattr(ca.Opti, "solve", fail)
    with pytest.raises(OptimizationError, match=r"plan: IPOPT found no timing .* \(status "):
        plan(load_design("rest_to_rest"))


def test_the_command_s_parser_loads_no_casadi():
    import subprocess
    import sys

    code = ("import argparse, sys\nfrom flatdesign.commands import plan\nplan.add_arguments(argparse.ArgumentParser())\n"
            "print('casadi' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() \
        == "False"


def test_an_endless_line_needs_a_span(tmp_path, capsys):
    text = builtin_design_text("default").replace(
        'type = "circle"\nradius = 1.5                # m\ncenter = [0.0, 0.0]         # m\n', 'type = "line"\n').replace(
        'direction = "ccw"\nphase = 0.0                 # rad: the reference starts at (1.5, 0)\n', "")
    path = tmp_path / "line.toml"
    path.write_text(text)
    assert main(["plan", "--design", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "span: a Line reference has no end" in err
    assert main(["plan", "--design", str(path), "--span", "10", "--json"]) == 0  # 1.5 m of the line at 0.15 m/s
    out = json.loads(capsys.readouterr().out)
    assert out["path_span"] == [0.0, 10.0] and not out["periodic"]
    assert np.allclose(out["reference"]["points"][-1], [1.5, 0.0], atol=1e-12)


@pytest.mark.parametrize("span", ["5", "-1", "1e300"])
def test_a_span_for_a_path_with_an_end_is_refused_not_ignored(capsys, span):
    assert main(["plan", "--span", span]) == 2  # the default design's circle ends after one lap
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "span: expected no span for a Circle reference" in err, err


def _short_move():
    """rest_to_rest over 1.1 cm: even at a margin of 1 - 1e-6 its plan lasts less than a reference may."""
    data = tomllib.loads(builtin_design_text("rest_to_rest"))
    data["reference"]["goal"] = [0.01, 0.005]
    return design_from_dict(data, "short.toml")


@pytest.mark.parametrize("margin", [MARGIN, 0.999999])
def test_plan_accepts_its_own_output(margin):
    d = _short_move()
    first = plan(d, margin=margin, intervals=8)
    again = plan(dataclasses.replace(d, reference=reference_from_table(first.table)), margin=margin, intervals=8)
    for res in (first, again):
        assert res.solver_status == "Solve_Succeeded" and res.peak_fraction <= 1 - margin
        assert res.peak_fraction >= (1 - margin) * (1 - PEAK_RTOL)
    # the same path at the same limits: the same least time, up to the output spline's fit
    assert again.total_time_s == pytest.approx(first.total_time_s, rel=PEAK_RTOL)


def test_a_plan_longer_than_a_reference_may_last_is_one_line(capsys):
    from flatdesign.simulation.references import PERIOD_RANGE
    assert main(["plan", "--design", "rest_to_rest", "--margin", "0.999999", "--intervals", "8"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"margin: expected a margin whose plan lasts at most {PERIOD_RANGE[0][1]:g} s" in err and "0.999999" in err


BUILTIN_DESIGNS = sorted(p.stem for p in (Path(flatdesign.__file__).parent / "designs").glob("*.toml"))


#: Built-in designs whose plan fails today, and why (an open defect, kept red here by strict xfail).
PLAN_FAILS = {"vtol": "the VTOL's waypoints: the peak between the collocation points (the thrust, 0.82 of its "
                      "range) grows as the bound is tightened; no --intervals plans it (issue 24, not done)"}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.xfail(reason=PLAN_FAILS[n], strict=True))
                                  if n in PLAN_FAILS else n for n in BUILTIN_DESIGNS])
def test_plan_works_on_every_builtin_design(name):
    d = load_design(name)
    res = plan(d, margin=MARGIN, intervals=8)
    assert res.solver_status == "Solve_Succeeded"
    assert (1 - MARGIN) * (1 - PEAK_RTOL) <= res.peak_fraction <= 1 - MARGIN
    ref = reference_from_table(res.table)  # design-ready, and exportable
    assert ref.times[-1] == res.total_time_s
    check_reference_size(dataclasses.replace(d, reference=ref))
    periodic = d.reference.planning_path(None).periodic
    # the torque-driven robot's circle needs no effort at constant pace: one lap from rest to rest instead
    assert res.periodic == (periodic and name != "dynamic") and bool(res.note) == (name == "dynamic")


def _dense_peak(design, res, points):
    """The planned feedforward's peak fraction on ``points`` points of the timing, recomputed from its coefficients."""
    from flatdesign.simulation import planning
    loop = design.inner
    ref = design.reference.planning_path(None).reference
    f = planning._point_function(loop, ref, loop.chart_for_direction(design.direction))
    timing = planning._Timing(res.intervals, max(5, loop.order + 2))
    tau = np.linspace(0.0, 1.0, points)[1:-1]
    jets = planning._time_jets(timing.matrices(tau, loop.order), res.coefficients, res.total_time_s)
    ratio = planning._ratios(None, f.map(tau.size), jets, design.plant.vector, loop.ranges(design.plant.vector))
    return float(np.nanmax(ratio))


#: Points of the independent check: 100 times the planner's own grid.
DENSE_POINTS = 400_001


@pytest.mark.parametrize("name", ["rest_to_rest", "waypoints"])
def test_the_planned_peak_is_within_the_cap_between_the_check_points(name):
    d = load_design(name)
    res = plan(d, margin=MARGIN, intervals=8)
    dense = _dense_peak(d, res, DENSE_POINTS)
    assert dense <= 1 - MARGIN
    assert res.peak_fraction == pytest.approx(dense, rel=1e-9)  # the planner's check finds the true peak


def test_a_path_beyond_plan_s_cap_is_refused_before_any_solve(tmp_path, capsys, monkeypatch):
    import casadi as ca

    from flatdesign.simulation.planning import MAX_WORK

    def no_solve(self):
        raise AssertionError("plan solved a problem beyond its cap")

    monkeypatch.setattr(ca.Opti, "solve", no_solve)
    text = builtin_design_text("waypoints")
    points = ", ".join(f"[{0.5 * k}, {0.3 * (k % 2)}]" for k in range(1000))
    text = text.replace("points = [[0.0, 0.0], [1.5, 0.5], [2.5, 2.0], [1.0, 3.0], [-0.5, 2.0]]",
                        f"points = [{points}]").replace("duration = 90.0", "duration = 10000.0")
    path = tmp_path / "many.toml"
    path.write_text(text)
    assert main(["plan", "--design", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "intervals: expected at most " in err and f"within {MAX_WORK} operations" in err and "got 32" in err


def test_an_output_sampled_finely_where_the_timing_rests_is_still_a_valid_spline():
    from flatdesign.simulation.references import MAX_POINTS
    res = plan(_short_move(), margin=MARGIN, intervals=8, points=MAX_POINTS)  # samples 1e-17 m apart at the ends
    ref = reference_from_table(res.table)
    assert len(ref.points) < MAX_POINTS and ref.times[-1] == res.total_time_s
    assert res.max_deviation <= 1e-9  # what was left out is where the plan barely moves


SNAP_DESIGN = '''name = "snap"
description = "a snap-driven mass along waypoints"
duration = 20.0
[plant]
file = "snap_mass.py"
snap_max = 20.0
[reference]
type = "waypoints"
points = [[0.0, 0.0], [1.0, 0.5], [2.0, 0.0]]
total_time = 8.0
[controller]
type = "poles"
pole = 2.0
sample_time = 0.01
[initial]
position = [0.0, 0.0]
'''


@pytest.fixture(scope="module")
def snap_folder(tmp_path_factory):
    from plants import user_folder
    yield from user_folder(tmp_path_factory, "snap_mass.py", "snap.toml", SNAP_DESIGN)


def test_the_printed_spline_has_the_degree_a_relative_degree_4_plant_needs(snap_folder, capsys):
    """r = 4 needs C^5 of the reference: degree 7, above the default 5; simulate takes the table as printed."""
    assert main(["plan", "--design", str(snap_folder / "snap.toml")]) == 0
    printed = capsys.readouterr().out
    table = tomllib.loads(printed)["reference"]
    assert table["degree"] == 7
    design = SNAP_DESIGN[:SNAP_DESIGN.index("[reference]")] + "\n".join(
        line for line in printed.splitlines() if not line.startswith("#")) + "\n" + \
        SNAP_DESIGN[SNAP_DESIGN.index("[controller]"):]
    (snap_folder / "planned.toml").write_text(design)
    assert main(["simulate", "--design", str(snap_folder / "planned.toml"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["settled"] and out["limits_respected"]


@pytest.mark.parametrize(("name", "least"), [("rest_to_rest", 5), ("vtol", 6)])
def test_too_few_intervals_for_the_timing_splines_degree_are_refused_in_one_line(name, least, capsys):
    """Each end fixes ``degree`` coefficients of the timing: fewer intervals leave none free (a CasADi traceback once)."""
    assert main(["plan", "--design", name, "--intervals", str(least - 1)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"intervals: expected at least {least} for a path with two ends" in err and f"got {least - 1}" in err
