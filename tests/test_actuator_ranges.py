"""Asymmetric actuator ranges, ``actuator_limits={F_y: (0, F_lift)}``, through every stage.

``tests/plants/hover_mass.py`` is a point mass held up by a rotor that can only push
(``0 <= F_y <= F_lift``) and moved sideways by a thruster that pushes both ways
(``|F_x| <= F_side``). Started 4 m above its path, the controller asks for a descent faster
than free fall: a negative lift, which the rotor cannot give. The stages must clip it at 0, not
at ``-F_lift``, and say so; a symmetric plant's numbers are those of before ranges existed.
"""

import dataclasses
import json
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from export_helpers import pil_against_host
from plants import cli_json, hover_design, user_folder

from flatdesign.cli import main
from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.control.controller import saturate
from flatdesign.errors import ParameterError, PlantDescriptionError, PlantTypeError
from flatdesign.export import pil
from flatdesign.export.c_export import export_c
from flatdesign.export.c_runtime import CController
from flatdesign.simulation import sweeps as mc
from flatdesign.simulation.design import load_design
from flatdesign.simulation.metrics import simulation_metrics, tracking_metrics
from flatdesign.simulation.simulator import simulate
from flatdesign.simulation.sweeps import parts, sampling

PLANT = Path(__file__).resolve().parent / "plants" / "hover_mass.py"
SIL_TOLERANCE = 1e-9  # m, as tests/test_c_sil.py
LIFT_MAX = 8.0        # N
DESIGN = hover_design(f"a push-only rotor: the lift stays within [0, {LIFT_MAX}] N", lift_max=LIFT_MAX)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    yield from user_folder(tmp_path_factory, "hover_mass.py", "hover.toml", DESIGN)


@pytest.fixture(scope="module")
def design(folder):
    return load_design(folder / "hover.toml")


@pytest.fixture(scope="module")
def run(design):
    return simulate(design)


# ---------------------------------------------------------------- the numbers of a range

def test_a_symmetric_range_answers_as_the_limit_did_to_the_bit():
    rng = np.random.default_rng(3)
    limits = np.array([6.67, 0.6])
    act = rng.uniform(-8.0, 8.0, (500, 2))
    ranges = ActuatorRanges.symmetric(limits)
    assert np.array_equal(ranges.fraction(act), np.abs(act) / limits)
    assert np.array_equal(ranges.within(act), np.abs(act) <= limits)
    assert ranges.as_json() == [6.67, 0.6] and ranges.shrunk(0.8).high == tuple(0.8 * limits)


def test_a_range_is_measured_from_its_middle():
    ranges = ActuatorRanges(low=(0.0,), high=(LIFT_MAX,))
    act = np.array([[0.0], [2.0], [4.0], [LIFT_MAX], [-1.0]])
    assert ranges.fraction(act).ravel().tolist() == [1.0, 0.5, 0.0, 1.0, 1.25]  # both ends are bounds
    assert ranges.signed_fraction(act).ravel().tolist() == [-1.0, -0.5, 0.0, 1.0, -1.25]
    assert ranges.within(act).ravel().tolist() == [True, True, True, True, False]
    assert ranges.shrunk(0.5).low == (2.0,) and ranges.shrunk(0.5).high == (6.0,)
    assert ranges.as_json() == [[0.0, LIFT_MAX]] and ranges.text(0, "N") == "[0, 8] N"


@pytest.mark.parametrize("low, high", [((1.0,), (1.0,)), ((2.0,), (1.0,)), ((0.0,), (np.inf,)),
                                       ((np.nan,), (1.0,)), ((0.0, 1.0), (2.0,))])
def test_a_range_without_room_is_refused(low, high):
    with pytest.raises(ParameterError, match=r"^ActuatorRanges: expected"):
        ActuatorRanges(low, high)


def test_metrics_take_the_range():
    t = np.arange(4.0)
    e = np.zeros((4, 2))
    act = np.array([[0.5, 0.0], [-0.5, 4.0], [0.2, LIFT_MAX], [0.0, 6.0]])
    ranges = ActuatorRanges(low=(-1.0, 0.0), high=(1.0, LIFT_MAX))
    m = tracking_metrics(t, e, act, np.zeros(4, dtype=bool), ranges)
    assert m["actuator_limits"] == [1.0, [0.0, LIFT_MAX]]
    assert m["max_actuator_fraction"] == 1.0 and m["actuator_limit_respected"]
    act[1, 1] = -1e-9  # a lift the rotor cannot give, however small
    m = tracking_metrics(t, e, act, np.zeros(4, dtype=bool), ranges)
    assert not m["actuator_limit_respected"] and m["max_actuator_fraction"] > 1.0


# ---------------------------------------------------------------- the plant description

def _hover(**changes):
    from plants import hover_mass as hm
    return dataclasses.replace(hm.plant(), **changes), hm


def test_the_description_keeps_each_limit_and_gives_every_range():
    plant, hm = _hover()
    assert plant.actuator_limits == {hm.F_x: hm.F_side, hm.F_y: (0, hm.F_lift)}
    assert plant.actuator_ranges == {hm.F_x: (-hm.F_side, hm.F_side), hm.F_y: (0, hm.F_lift)}
    assert not plant.symmetric_limits


@pytest.mark.parametrize("limit, error, message", [
    (lambda hm: (hm.F_lift, 0), PlantDescriptionError, r"expected \(low, high\) with low < high"),
    (lambda hm: (hm.F_lift, hm.F_lift), PlantDescriptionError, r"expected \(low, high\) with low < high"),
    (lambda hm: (0, sp.oo), PlantDescriptionError, r"expected finite bounds, got oo"),
    (lambda hm: (0, hm.v_y), PlantDescriptionError, r"uses \['v_y'\], which are not parameters"),
    (lambda hm: (0, 1, 2), PlantDescriptionError, r"expected a limit or a pair \(low, high\), got 3 values"),
    (lambda hm: (0, "F_lift"), PlantTypeError, r"the string 'F_lift'"),
])
def test_a_range_that_cannot_hold_is_refused_when_described(limit, error, message):
    plant, hm = _hover()
    with pytest.raises(error, match=r"^FlatPlant.actuator_limits\[F_y\]" + ".*" + message):
        dataclasses.replace(plant, actuator_limits={hm.F_x: hm.F_side, hm.F_y: limit(hm)})


def test_the_scale_rule_needs_ranges_that_hold_zero():
    plant, hm = _hover()
    assert dataclasses.replace(plant, saturation="scale").actuator_ranges[hm.F_y] == (0, hm.F_lift)
    with pytest.raises(PlantDescriptionError, match=r"the saturation rule 'scale' .* use saturation='clip'"):
        dataclasses.replace(plant, saturation="scale",
                            actuator_limits={hm.F_x: hm.F_side, hm.F_y: (hm.F_lift / 4, hm.F_lift)})


def test_a_plant_file_with_a_bad_range_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad_hover.py"
    bad.write_text(PLANT.read_text().replace('"hover_mass"', '"bad_hover"')
                   .replace("F_y: (0, F_lift)", "F_y: (F_lift, 0)"))
    assert main(["derive", "--plant-file", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "actuator_limits[F_y]" in err[0] and "low < high" in err[0]
    assert "Traceback" not in err[0]


# ---------------------------------------------------------------- saturation

def _saturated(commands, ranges, rule):
    c = ca.SX.sym("c", len(commands))
    act, scale, flag = saturate(c, ranges, rule)
    f = ca.Function("saturated", [c], [act, scale, flag], ["commands"], ["act", "scale", "saturated"])
    act, scale, flag = f(np.asarray(commands, dtype=float))
    return np.array(act).ravel().tolist(), float(scale), float(flag)


LIFT = ActuatorRanges(low=(-1.0, 0.0), high=(1.0, LIFT_MAX))


@pytest.mark.parametrize("commands, expected, flag", [
    ((0.5, 4.0), [0.5, 4.0], 0.0),
    ((-3.0, -2.0), [-1.0, 0.0], 1.0),          # a negative lift is none, not -F_lift
    ((0.5, 9.0), [0.5, LIFT_MAX], 1.0),
    ((0.0, -1e-12), [0.0, 0.0], 1.0),
])
def test_clip_keeps_each_actuator_within_its_own_range(commands, expected, flag):
    act, scale, saturated = _saturated(commands, LIFT, "clip")
    assert act == expected and scale == 1.0 and saturated == flag


@pytest.mark.parametrize("commands, expected, scale", [
    ((0.5, 4.0), [0.5, 4.0], 1.0),
    ((2.0, 4.0), [1.0, 2.0], 0.5),              # the direction kept
    ((0.5, 16.0), [0.25, LIFT_MAX], 0.5),
    ((0.5, -1.0), [0.0, 0.0], 0.0),             # a bound of 0 on the command's side: nothing but zero is within
])
def test_scale_keeps_the_direction_within_the_ranges(commands, expected, scale):
    act, got_scale, saturated = _saturated(commands, LIFT, "scale")
    assert act == pytest.approx(expected, abs=1e-15) and got_scale == scale and saturated == float(scale < 1)


def test_scale_refuses_a_range_without_zero():
    with pytest.raises(ParameterError, match=r"^ranges: the rule 'scale'"):
        _saturated((0.5, 4.0), ActuatorRanges(low=(-1.0, 1.0), high=(1.0, LIFT_MAX)), "scale")


# ---------------------------------------------------------------- through every stage

def test_the_rotor_is_clipped_at_zero_lift_and_the_mass_settles(run):
    lift = run.actuators[:, 1]
    assert lift.min() == 0.0 and lift.max() <= LIFT_MAX
    falling = lift == 0.0
    assert falling[0] and np.count_nonzero(falling) >= 5  # the start asks for a negative lift
    assert np.array_equal(run.flags[falling, 0], np.ones(np.count_nonzero(falling), dtype=bool))
    assert np.all(run.command[falling, 1] < -9.81)  # the command wanted a descent faster than free fall
    m = simulation_metrics(run)
    assert m["settled"] and m["actuator_limit_respected"] and m["max_actuator_fraction"] == 1.0
    assert m["actuator_limits"] == [1.0, [0.0, LIFT_MAX]]


def test_simulate_prints_the_range_with_its_unit(folder, capsys):
    assert main(["simulate", "--design", str(folder / "hover.toml")]) == 0
    lines = {line.split(None, 1)[0]: line.split(None, 1)[1] for line in capsys.readouterr().out.splitlines()
             if line and not line.startswith(("feasibility", "note"))}
    assert lines["actuator_limits"] == "1 N, [0, 8] N"


def test_a_reference_that_needs_a_negative_lift_is_refused_with_its_actuator_and_time(folder, capsys):
    """A vertical drop of 3 m in 0.6 s, rest to rest: the first half needs more than free fall."""
    drop = DESIGN.replace('type = "circle"\nradius = 1.0\nspeed = 0.5',
                          'type = "rest_to_rest"\nstart = [1.0, 3.0]\ngoal = [1.0, 0.0]\nmove_time = 0.6')
    drop = drop.replace("position = [1.0, 4.0]", "position = [1.0, 3.0]").replace(
        f"lift_max = {LIFT_MAX}", "lift_max = 100.0")  # the braking at the end within the rotor's thrust
    (folder / "drop.toml").write_text(drop)
    assert main(["simulate", "--design", str(folder / "drop.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "needs F_y = -" in err[0] and "below its lower limit 0 N" in err[0] and "range [0, 100] N" in err[0]
    assert " at t = 0." in err[0]


def test_the_sweep_kernel_scores_the_range_as_tracking_metrics(design):
    spec = mc.SweepSpec(duration=6.0)
    job = mc.batch_job(design, 5, spec)
    out = job.run(0, 3)
    names = [name for name, _ in job.fields]
    runner = sampling._Runner(design, spec, None)
    for i in range(3):
        record, _ = runner.run(5, i)
        pos = sum(w for name, w in job.fields[:names.index("max_actuator_fraction")])
        assert out.values[i, pos] == record["max_actuator_fraction"] == 1.0
        assert bool(out.ints[i, 3] & 4) == record["actuator_limit_respected"] is True


def test_the_sweep_records_carry_the_range_and_the_part_file_check_takes_it(folder, design, capsys):
    out = cli_json(capsys, "sweep", "--design", str(folder / "hover.toml"), "--runs", "6", "--workers", "1",
                    "--duration", "6")
    assert out["runs"] == 6 and out["diverged"] == 0 and out["actuator_limit_violations"] == 0
    res = mc.sweep(design, runs=3, seed=2, spec=mc.SweepSpec(duration=6.0), progress=False)
    assert all(r["actuator_limits"] == [1.0, [0.0, LIFT_MAX]] for r in res.records)
    part = json.loads(json.dumps(res.to_dict()))
    assert len(parts._check_chunk(part, "hover.json")) == 3  # the trust boundary reads a range back
    part["records"][0]["actuator_limits"] = [1.0, [LIFT_MAX, 0.0]]
    with pytest.raises(ParameterError, match=r"actuator_limits: expected a list of limits"):
        parts._check_chunk(part, "hover.json")


def test_bound_and_plan_keep_the_lift_within_its_range(folder, design, capsys):
    bound = cli_json(capsys, "bound", "--design", str(folder / "hover.toml"), "--intervals", "16")
    assert bound["converged"]
    from flatdesign.simulation.min_time import minimum_time
    res = minimum_time(design, intervals=16)
    assert res.actuators[:, 1].min() >= -1e-9 and res.actuators[:, 1].max() <= LIFT_MAX * (1 + 1e-9)
    assert res.actuators[:, 1].min() <= 1e-6  # the fastest catch-up falls freely at first
    plan = cli_json(capsys, "plan", "--design", str(folder / "hover.toml"))
    assert plan["peak_fraction"] <= 0.8 * (1 + 1e-6)


@pytest.mark.skipif(not shutil.which("cc"), reason="no C compiler")
def test_the_exported_c_clips_at_zero_lift_as_the_simulator(design, run, tmp_path):
    c = simulate(design, controller=CController(design))
    assert np.max(np.abs(c.state - run.state)) <= SIL_TOLERANCE
    assert np.array_equal(c.flags, run.flags) and c.actuators[:, 1].min() == 0.0
    export_c(design, tmp_path / "c")
    header = (tmp_path / "c" / "flatdesign_controller.h").read_text()
    assert "#define FD_ACTUATOR_LOW {-1.0, 0.0}" in header and "#define FD_ACTUATOR_HIGH {1.0, 8.0}" in header
    assert "FD_ACTUATOR_LIMITS" not in header  # |act| <= L would be false for the lift
    assert "act[1] F_y (N), range [0.0, 8.0]" in header


def test_a_symmetric_plant_keeps_its_limits_macro(tmp_path):
    export_c(load_design("car"), tmp_path / "c")
    header = (tmp_path / "c" / "flatdesign_controller.h").read_text()
    # the car's parameter order: steering_max, then speed_max, as the actuators (v_cmd, delta) take them
    assert "#define FD_ACTUATOR_LIMITS {0.6, 0.6}" in header
    assert "#define FD_ACTUATOR_LOW {-0.6, -0.6}" in header and "#define FD_ACTUATOR_HIGH {0.6, 0.6}" in header


PIL_REASON = pil.missing_tools()


@pytest.mark.skipif(PIL_REASON is not None, reason=f"PIL tools missing: {PIL_REASON}")
def test_the_arm_build_in_qemu_matches_the_host(design, tmp_path):
    result = pil_against_host(design, tmp_path / "c", duration_s=6)
    assert result.comparison.within_tolerance and result.pil.summary["samples"] == 601


def test_the_actuator_figure_draws_each_range(design, run):
    from flatdesign.report import simulation_figures as sf
    data = sf.actuator_data(run, design)
    assert data.low.tolist() == [-1.0, 0.0] and data.high.tolist() == [1.0, LIFT_MAX]
    assert data.peak_fraction[1] == 1.0  # the lift sat on its bound 0
    axes = sf.actuator_plot(data, design="hover").axes
    bounds = [sorted(line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == "--") for ax in axes]
    assert bounds == [[-1.0, 1.0], [0.0, LIFT_MAX]]
    assert axes[1].get_ylim()[0] < 0.0 < LIFT_MAX < axes[1].get_ylim()[1]  # both bounds in view
    norm = sf.actuator_data(run, design, normalized=True)
    assert norm.commands[:, 1].min() == -1.0 and norm.commands[0, 1] == -1.0  # zero lift: the lower bound
