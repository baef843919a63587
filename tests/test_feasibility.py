"""Feasibility from the flat maps: the feedforward peak against the limits, singular points, the CLI's exit 2.

The too-fast lemniscate of issue 15 (a period that needs three times the
wheel-speed limit) is rejected by ``simulate`` and ``sweep`` with exit 2,
naming the time and the factor; ``--allow-infeasible`` runs it with a note.
"""

import dataclasses
import json
import math

import numpy as np
import pytest

from flatdesign.cli import main
from flatdesign.errors import ParameterError
from flatdesign.simulation.design import builtin_design_text, load_design
from flatdesign.simulation.feasibility import LIMIT_RTOL, feasibility_data, reference_feasibility, require_feasible
from flatdesign.simulation.references import Circle, Lemniscate, RestToRest

#: The flat maps in floating point against the closed form (relative).
EXACT_RTOL = 1e-12
#: A sampled peak moves with the sample grid when the period changes: the scaled period hits the factor to this.
SAMPLING_RTOL = 1e-5
TOO_FAST = 3.0


def test_circle_peak_is_the_closed_form_wheel_speed():
    d = load_design("default")
    r, b, w_max = d.plant.wheel_radius, d.plant.track_width, d.plant.wheel_speed_max
    report = feasibility_data(d)
    v, R = d.reference.speed, d.reference.radius
    outer = v * (1 + b / (2 * R)) / r  # the outer (right, ccw) wheel
    assert report.peak_actuator == "w_R"
    assert report.peak_ratio == pytest.approx(outer / w_max, rel=EXACT_RTOL)
    assert report.per_actuator()[1]["peak"] == pytest.approx(v * (1 - b / (2 * R)) / r, rel=EXACT_RTOL)
    assert report.feasible and report.singular_intervals == [] and report.t.size == d.n_samples


def _lemniscate_period(design, factor):
    """The period at which the lemniscate's feedforward needs ``factor`` times the wheel-speed limit.

    The wheel speeds of a kinematic robot are linear in the pace (the curvature is geometric), so the
    peak ratio is inversely proportional to the period."""
    probe = dataclasses.replace(design, reference=Lemniscate(size=1.0, period=60.0))
    return 60.0 * feasibility_data(probe).peak_ratio / factor


def _too_fast_file(tmp_path, factor=TOO_FAST, duration=20.0):
    d = load_design("default")
    period = _lemniscate_period(d, factor)
    text = builtin_design_text("default").replace(
        'type = "circle"\nradius = 1.5                # m\ncenter = [0.0, 0.0]         # m\nspeed = 0.15 '
        '               # m/s\ndirection = "ccw"\nphase = 0.0                 # rad: the reference starts at (1.5, 0)',
        f'type = "lemniscate"\nsize = 1.0\nperiod = {period!r}').replace("duration = 300.0", f"duration = {duration}")
    assert "lemniscate" in text
    path = tmp_path / "too_fast.toml"
    path.write_text(text)
    return str(path), period


def test_the_period_scaling_is_exact():
    d = load_design("default")
    period = _lemniscate_period(d, TOO_FAST)
    report = feasibility_data(dataclasses.replace(d, reference=Lemniscate(size=1.0, period=period)))
    assert report.peak_ratio == pytest.approx(TOO_FAST, rel=SAMPLING_RTOL)
    assert not report.feasible


@pytest.mark.parametrize("command", [["simulate"], ["sweep", "--runs", "2", "--workers", "1"]])
def test_too_fast_lemniscate_exits_2_naming_time_and_factor(tmp_path, capsys, command):
    path, period = _too_fast_file(tmp_path)
    assert main(command + ["--design", path]) == 2
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err.count("\n") == 1 and "Traceback" not in cap.err
    assert "reference: infeasible for the actuators" in cap.err and "3 times its limit 6.67 rad/s" in cap.err
    report = feasibility_data(load_design(path))
    assert f"at t = {report.peak_time:.4g} s" in cap.err and "--allow-infeasible" in cap.err


def test_allow_infeasible_runs_with_a_note(tmp_path, capsys):
    path, _ = _too_fast_file(tmp_path)
    assert main(["simulate", "--design", path, "--json", "--allow-infeasible"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["feasibility"]["feasible"] is False
    assert out["feasibility"]["peak_fraction"] == pytest.approx(TOO_FAST, rel=SAMPLING_RTOL)
    notes = [n for n in out["notes"] if "3 times its limit" in n]
    assert len(notes) == 1 and "will saturate (--allow-infeasible)" in notes[0]
    assert out["saturated_fraction"] > 0.5  # what the note warns of
    assert main(["simulate", "--design", path, "--allow-infeasible"]) == 0
    text = capsys.readouterr().out
    assert "feasibility: INFEASIBLE" in text and "note: reference: the feedforward needs |w_" in text
    assert main(["sweep", "--design", path, "--runs", "2", "--workers", "1", "--json", "--allow-infeasible"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert not out["feasibility"]["feasible"] and any("3 times its limit" in n for n in out["notes"])


def test_just_within_the_limit_passes_and_just_above_fails():
    d = load_design("default")
    for factor, ok in ((1.0 - 10 * SAMPLING_RTOL, True), (1.0 + 10 * SAMPLING_RTOL, False)):
        ref = Lemniscate(size=1.0, period=_lemniscate_period(d, factor))
        report = feasibility_data(dataclasses.replace(d, reference=ref))
        assert report.feasible is ok
    assert LIMIT_RTOL < SAMPLING_RTOL
    with pytest.raises(ParameterError, match="1 times its limit"):
        require_feasible(dataclasses.replace(d, reference=ref))
    assert not require_feasible(dataclasses.replace(d, reference=ref), allow=True).feasible


def test_rest_is_reported_singular_and_checked_at_the_floor():
    d = load_design("rest_to_rest")
    report = feasibility_data(d)
    (a0, a1), (b0, b1) = report.singular_intervals
    assert a0 == 0.0 and 5.0 < a1 < 10.0 and 30.0 < b0 < 35.0 and b1 == d.duration
    # at rest (until 5 s, from 35 s) the flat maps are not finite: nothing checked; on the slow ends of the
    # move, below the guard floor, the controller's feedforward (at the floor) is checked
    at_rest = (report.t <= 5.0) | (report.t >= 35.0)
    assert np.all(np.isnan(report.ratios[at_rest]))
    slow = report.singular & ~at_rest
    assert np.any(slow) and np.all(np.isfinite(report.ratios[slow]))
    assert report.peak_time == pytest.approx(20.0)  # mid-move: the peak speed of the symmetric polynomial
    # the peak: 2.1875 |goal - start| / move_time at the midpoint, straight ahead (both wheels alike)
    v = 2.1875 * math.hypot(2.0, 1.0) / 30.0
    assert report.peak_ratio == pytest.approx(v / d.plant.wheel_radius / d.plant.wheel_speed_max, rel=1e-9)
    notes = report.notes()
    assert len(notes) == 1 and "singular on 2 interval(s)" in notes[0] and "0.02 m/s" in notes[0]
    summary = report.summary()
    assert summary["singular_interval_count"] == 2 and summary["guard"] == "u" and summary["feasible"]


def test_every_sample_at_rest():
    d = load_design("rest_to_rest")
    report = reference_feasibility(RestToRest(start=[0, 0], goal=[1, 0], start_time=100.0), d.model, d.plant.vector,
                                   np.linspace(0, 10, 11))
    assert report.feasible and math.isnan(report.peak_ratio) and report.peak_actuator is None
    assert "every sample is singular" in report.text()


def test_reverse_driving_uses_the_reverse_chart():
    d = load_design("default")
    forward = feasibility_data(d)
    reverse = reference_feasibility(Circle(radius=1.5, speed=0.15), d.model, d.plant.vector, forward.t, direction=-1)
    # backwards the wheels swap roles and signs: same magnitudes, the peak on the other wheel
    assert reverse.peak_ratio == pytest.approx(forward.peak_ratio, rel=EXACT_RTOL)
    assert reverse.peak_actuator == "w_L"
