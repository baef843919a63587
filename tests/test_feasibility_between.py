"""Feasibility over the whole run: between the samples, below the guard floor, and its factors in print.

* A rest-to-rest move of 0.01 s at 100 Hz falls between two samples: the finer grid sees its 489 m/s
  peak, and a motion shorter than five samples is refused by ``simulate`` and ``export-c`` (exit 2).
* A circle of 2 mm at 0.015 m/s (below the 0.02 m/s guard floor everywhere) needs more than the
  wheels give: refused with actuator, time and factor, the flat maps' need (larger than the
  controller's at the floor). The car's steering on a circle tighter than it turns does not shrink
  with the pace: below the floor it is read as the flat maps give it (1.53 times the limit), not as
  the controller computes it at the floor (0.73). Where the reference comes to rest only the
  controller's is read (the flat maps' grows without bound there): the rounding of the flat maps at
  the start of a move is not taken for a need, nor the car's steering as it stops on a curve, also
  where the stop falls between two samples.
* A peak between two samples is found by the zoom to rounding (against SciPy's bounded Brent search).
* A factor above 1 never prints as 1, nor a value above its limit as the limit.
"""

import dataclasses
import json
import math
import re

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from flatdesign.cli import main
from flatdesign.errors import ParameterError
from flatdesign.simulation.design import BUILTIN_DESIGNS, builtin_design_text, load_design
from flatdesign.simulation.feasibility import (
    MIN_MOVE_SAMPLES,
    POINTS_PER_SCALE,
    between_times,
    feasibility_data,
    reference_feasibility,
    require_feasible,
)
from flatdesign.simulation.references import Circle, Composite, FunctionReference, Lemniscate

#: The flat maps in floating point against a closed form (relative).
EXACT_RTOL = 1e-9
#: The zoom's peak against Brent's maximum of the same feedforward (relative).
ZOOM_RTOL = 1e-10
#: sigma'(1/2) of the rest-to-rest polynomial with 3 zero end derivatives (the kinematic robot's r + 1).
SIGMA_PEAK = 2.1875


def _short_move_text(move_time, goal="[2.0, 1.0]"):
    text = builtin_design_text("rest_to_rest")
    assert "move_time = 30.0 " in text and "goal = [2.0, 1.0] " in text
    return text.replace("move_time = 30.0 ", f"move_time = {move_time!r} ").replace("goal = [2.0, 1.0] ",
                                                                                   f"goal = {goal} ")


def _file(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _one_line(capsys):
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "Traceback" not in cap.err
    return cap.err


def test_a_move_between_two_samples_is_seen_and_refused(tmp_path, capsys):
    d = load_design("rest_to_rest")
    move = 0.01  # one sample at 100 Hz: the samples at 5.00 and 5.01 s both see the robot at rest
    short = dataclasses.replace(d, reference=dataclasses.replace(d.reference, move_time=move))
    samples = reference_feasibility(short.reference, d.model, d.plant.vector, short.sample_times())
    assert math.isnan(samples.peak_ratio)  # what the samples alone see: nothing
    report = feasibility_data(short)
    v = SIGMA_PEAK * math.hypot(2.0, 1.0) / move  # 489 m/s at mid-move, straight ahead
    assert report.peak_ratio == pytest.approx(v / d.plant.wheel_radius / d.plant.wheel_speed_max, rel=EXACT_RTOL)
    assert report.peak_time == pytest.approx(5.0 + move / 2, abs=1e-9)
    assert report.too_short and not report.feasible
    path = _file(tmp_path, "short.toml", _short_move_text(move))
    assert main(["simulate", "--design", path]) == 2
    err = _one_line(capsys)
    assert f"its motion takes 0.01 s, fewer than {MIN_MOVE_SAMPLES} samples of 0.01 s" in err
    assert "at t = 5.005 s, 2.22e+03 times its limit 6.67 rad/s" in err and "--allow-infeasible" in err
    out = tmp_path / "ctrl"
    assert main(["export-c", "--out", str(out), "--design", path, "--allow-uncertified"]) == 2
    assert "infeasible for the actuators: its motion takes 0.01 s" in _one_line(capsys) and not out.exists()


def test_a_move_shorter_than_a_few_samples_is_refused_within_the_limits(tmp_path, capsys):
    d = load_design("rest_to_rest")
    Ts = d.controller.sample_time
    for samples, ok in ((MIN_MOVE_SAMPLES - 1, False), (MIN_MOVE_SAMPLES, True)):
        ref = dataclasses.replace(d.reference, goal=(1e-4, 0.0), move_time=samples * Ts)  # 0.1 mm: no actuator near
        report = feasibility_data(dataclasses.replace(d, reference=ref))
        assert report.within_limits and report.peak_ratio < 0.1
        assert report.feasible is ok and report.too_short is not ok and report.summary()["too_short"] is not ok
    # a composite path goes on straight after its segments: a short first segment is no short motion
    line = Composite(speed=0.15, segments=({"type": "line", "length": 1e-3},))
    assert feasibility_data(dataclasses.replace(d, reference=line)).feasible
    loop = Composite(speed=0.15, periodic=True, segments=({"type": "arc", "radius": 1e-3, "angle": 2 * math.pi},))
    assert feasibility_data(dataclasses.replace(d, reference=loop)).too_short  # 0.04 s per lap
    path = _file(tmp_path, "tiny_move.toml", _short_move_text((MIN_MOVE_SAMPLES - 1) * Ts, "[0.0001, 0.0]"))
    assert main(["simulate", "--design", path]) == 2
    err = _one_line(capsys)
    assert "fewer than 5 samples" in err and "the feedforward needs" not in err
    assert main(["simulate", "--design", path, "--json", "--allow-infeasible"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["feasibility"]["feasible"] is False and out["feasibility"]["move_time_s"] == pytest.approx(0.04)
    assert any("fewer than 5 samples" in n and "the tracking will fail (--allow-infeasible)" in n for n in out["notes"])


def _tiny_circle(design):
    return dataclasses.replace(design, reference=Circle(radius=0.002, speed=0.015), duration=20.0)


def test_a_slow_tight_circle_below_the_guard_floor_is_refused(tmp_path, capsys):
    d = _tiny_circle(load_design("default"))
    v, R, floor = d.reference.speed, d.reference.radius, d.controller.guard_floor
    assert v < floor  # every sample is below the floor: the flat maps are singular all along
    r, b, w_max = d.plant.wheel_radius, d.plant.track_width, d.plant.wheel_speed_max
    report = feasibility_data(d)
    assert np.all(report.singular)
    # following the circle: omega = v / R, the outer wheel v + b/2 omega; the controller at zero error
    # commands less (rho at the floor: omega = (v^2 / R) / floor)
    exact, commanded = (v + 0.5 * b * v / R) / r, (v + 0.5 * b * v * v / (R * floor)) / r
    assert commanded < exact
    assert report.peak_actuator == "w_R" and report.peak_ratio == pytest.approx(exact / w_max, rel=EXACT_RTOL)
    assert not report.feasible and not report.too_short
    with pytest.raises(ParameterError, match=r"\(the flat maps', with \|u\| below its floor 0.02 m/s\) needs \|w_R\| = "
                                             r"18.64 rad/s at t = [0-9.]+ s, 2.79 times its limit 6.67 rad/s"):
        require_feasible(d)
    text = builtin_design_text("default").replace("radius = 1.5 ", "radius = 0.002 ").replace(
        "speed = 0.15 ", "speed = 0.015 ").replace("duration = 300.0", "duration = 20.0")
    assert main(["simulate", "--design", _file(tmp_path, "tiny_circle.toml", text)]) == 2
    assert "2.79 times its limit" in _one_line(capsys)


def test_the_cars_steering_on_a_slow_tight_circle_is_read_as_the_flat_maps_give_it(capsys):
    d = load_design("car")
    R, v = 0.2, 0.03  # tighter than the car turns (wheelbase 0.26 m, 0.6 rad: R >= 0.38 m), below the floor
    floor = d.controller.guard_floor if d.controller.guard_floor is not None else d.model.plant.guard.floor
    assert v < floor
    slow = dataclasses.replace(d, reference=Circle(radius=R, speed=v), duration=20.0)
    report = feasibility_data(slow)
    steering = math.atan(d.plant.wheelbase / R)  # whatever the pace
    assert np.all(report.singular) and report.peak_actuator == "delta"
    assert report.peak_ratio == pytest.approx(steering / d.plant.steering_max, rel=EXACT_RTOL)
    assert report.peak_ratio > 1.5 and not report.feasible
    # what the controller commands at the floor reads under the limit: the flat maps' need is the larger
    i = report.names.index("delta")
    assert np.all(report.controllers[:, i] == False)  # noqa: E712 (element-wise)
    with pytest.raises(ParameterError, match=r"the feedforward \(the flat maps', with \|u\| below its floor "
                                             r"0.05 m/s\) needs \|delta\| = 0.9151 rad at t = [0-9.]+ s, 1.53 times"):
        require_feasible(slow)


#: The cusp's second component, ``b tau^4``: the car turns it within its steering above the guard floor.
CUSP_B = 0.05


def _cusp(t0):
    """``y = (tau^3, b tau^4)``, ``tau = t - t0``: at rest at ``t0`` on a path whose curvature grows as ``1 / tau^2``."""
    def jet(t):
        tau = t - t0
        return (tau**3, CUSP_B * tau**4), (3 * tau**2, 4 * CUSP_B * tau**3), (6 * tau, 12 * CUSP_B * tau**2)
    return FunctionReference(jet)


@pytest.mark.parametrize(("t0", "duration"), [(0.0, 0.35), (0.355, 0.7)],
                         ids=["from rest", "through rest between two samples"])
def test_the_cars_steering_as_it_comes_to_rest_on_a_curve_is_not_a_need(t0, duration):
    """Near rest on a curve the steering the path needs tends to pi/2 (over a vanishing distance); the samples
    below the floor there are read as the controller commands them, and the move is feasible."""
    d = load_design("car")
    design = dataclasses.replace(d, reference=_cusp(t0), duration=duration)
    report = feasibility_data(design)
    low = report.singular & np.all(np.isfinite(report.actuators), axis=1)
    assert np.any(low) and np.all(report.controllers[low].any(axis=1))
    i = report.names.index("delta")
    k = int(np.argmin(np.abs(report.t - t0 - 0.01)))  # 10 ms from rest: the path's steering is near pi/2
    tau = report.t[k] - t0
    curvature = 12 * CUSP_B * tau**4 / (9 * tau**4 + 16 * CUSP_B**2 * tau**6) ** 1.5
    assert math.atan(d.plant.wheelbase * curvature) > 2 * d.plant.steering_max
    assert abs(report.actuators[k, i]) < d.plant.steering_max
    assert report.feasible


def test_the_rounding_at_the_start_of_a_move_is_not_a_need():
    """A sample 1.1e-16 s into a move (57 * 0.01 = 0.57 + 1.1e-16): speed 1e-50 m/s, the flat maps' yaw rate a
    ratio of roundings (1.58 rad/s, 0.57 of the wheel limit); the controller's at the floor is 0."""
    d = load_design("rest_to_rest")
    ref = dataclasses.replace(d.reference, start_time=0.57, goal=(1.3, 2.9), move_time=60.0)
    report = feasibility_data(dataclasses.replace(d, reference=ref, duration=70.0))
    v = SIGMA_PEAK * math.hypot(1.3, 2.9) / 60.0  # mid-move, straight ahead
    assert report.peak_time == pytest.approx(30.57)
    assert report.peak_ratio == pytest.approx(v / d.plant.wheel_radius / d.plant.wheel_speed_max, rel=EXACT_RTOL)


def test_the_zoom_finds_the_peak_between_the_samples():
    d = load_design("default")
    ref = Lemniscate(size=1.0, period=60.0)
    design = dataclasses.replace(d, reference=ref, duration=60.0)
    grid = reference_feasibility(ref, d.model, d.plant.vector, design.sample_times())
    i, k = grid.names.index(grid.peak_actuator), int(np.argmin(np.abs(grid.t - grid.peak_time)))

    def ratio(t):
        return reference_feasibility(ref, d.model, d.plant.vector, [t]).ratios[0, i]

    best = minimize_scalar(lambda t: -ratio(t), bounds=(grid.t[k - 1], grid.t[k + 1]), method="bounded",
                           options={"xatol": 1e-12})
    truth = -best.fun
    assert grid.peak_ratio < truth * (1.0 - 1e3 * ZOOM_RTOL)  # the samples under-read it
    report = feasibility_data(design)
    assert report.peak_ratio == pytest.approx(truth, rel=ZOOM_RTOL)


def _lemniscate_at(design, factor):
    """The design on a lemniscate whose feedforward needs ``factor`` times the wheel limit (linear in the pace)."""
    probe = feasibility_data(dataclasses.replace(design, reference=Lemniscate(size=1.0, period=60.0),
                                                 duration=60.0)).peak_ratio
    return dataclasses.replace(design, reference=Lemniscate(size=1.0, period=60.0 * probe / factor), duration=60.0)


def test_a_factor_above_one_never_prints_as_one():
    d = load_design("default")
    above = _lemniscate_at(d, 1.0 + 1e-6)
    with pytest.raises(ParameterError) as err:
        require_feasible(above)
    message = str(err.value)
    assert "1.000001 times its limit 6.67 rad/s" in message
    value = float(re.search(r"= ([0-9.]+) rad/s", message).group(1))
    assert value > 6.67  # not "6.67", the limit
    below = feasibility_data(_lemniscate_at(d, 1.0 - 1e-6))
    assert below.feasible and "0.999999 of its limit" in below.text()
    assert "0.718 of its limit" in feasibility_data(d).text()  # three digits where they tell


def test_between_times_resolve_each_pieces_time_scale():
    d = load_design("rest_to_rest")
    ref = dataclasses.replace(d.reference, move_time=0.01)
    t = between_times(ref, 0.0, 10.0, 0.01)
    degree = 2 * ref.continuity + 1
    assert t[0] == 5.0 and t[-1] == 5.01
    assert np.max(np.diff(t)) == pytest.approx(0.01 / (POINTS_PER_SCALE * degree), rel=EXACT_RTOL)
    assert between_times(d.reference, 0.0, 45.0, 0.01).size == 2  # 30 s: the samples resolve it; the breaks
    assert between_times(Circle(radius=1.5, speed=0.15), 0.0, 300.0, 0.01).size == 0


@pytest.mark.parametrize("name", BUILTIN_DESIGNS)
def test_every_builtin_design_is_feasible(name):
    report = feasibility_data(load_design(name))
    assert report.feasible and not report.too_short
