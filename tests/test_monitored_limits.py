"""Monitored limits, ``FlatPlant(limits={expr: (low, high)})``, through every stage.

``tests/plants/hover_mass.py`` monitors its vertical speed, ``-v_down <= v_y <= v_up``, and
the total force its frame carries, ``|F_x^2 + F_y^2| <= F_frame^2``. Started 4 m above its
path, the mass falls freely at first (the rotor can only push) and reaches about 4.55 m/s
downwards: within a descent limit of 5 m/s, outside one of 1.5 m/s. A monitored limit is
checked and reported, never acted on, so the commands are the same either way.
"""

import dataclasses
import json
import shutil

import numpy as np
import pytest
import sympy as sp
from plants import FOLDER, cli_json, hover_design, user_folder

from flatdesign.cli import main
from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.control.controller import limit_check_function
from flatdesign.errors import ParameterError, PlantDescriptionError, PlantTypeError
from flatdesign.export.c_export import export_c
from flatdesign.export.c_runtime import FD_LIMIT_EXCEEDED, CController
from flatdesign.report.timeseries import read_time_series
from flatdesign.simulation import sweeps as mc
from flatdesign.simulation.design import load_design
from flatdesign.simulation.fast_kernel import batch_fields
from flatdesign.simulation.metrics import monitored_limit_metrics, simulation_metrics
from flatdesign.simulation.min_time import minimum_time
from flatdesign.simulation.simulator import simulate
from flatdesign.simulation.sweeps import parts, sampling

PLANT = FOLDER / "hover_mass.py"
DESCENT_WITHIN, DESCENT_TIGHT = 5.0, 1.5  # m/s: the free fall reaches about 4.55 m/s
FRAME = 9.0  # N, hover_design's: the rotors give at most sqrt(1 + 64) = 8.06 N together
DESIGN = hover_design("a push-only rotor; the vertical speed and the frame's force monitored", DESCENT_WITHIN)
EXACT = 1e-12  # the monitored quantities are the state and the actuators themselves, or their squares


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    yield from user_folder(tmp_path_factory, "hover_mass.py", "hover.toml", DESIGN)


def _design(folder, descent, name):
    path = folder / f"{name}.toml"
    path.write_text(DESIGN.replace(f"descent_max = {DESCENT_WITHIN}", f"descent_max = {descent}"))
    return path


@pytest.fixture(scope="module")
def design(folder):
    return load_design(folder / "hover.toml")


@pytest.fixture(scope="module")
def tight(folder):
    return load_design(_design(folder, DESCENT_TIGHT, "tight"))


@pytest.fixture(scope="module")
def run(design):
    return simulate(design)


@pytest.fixture(scope="module")
def tight_run(tight):
    return simulate(tight)


def _hover():
    from plants import hover_mass
    return hover_mass.plant()


# ---------------------------------------------------------------- the description

def test_the_description_keeps_each_monitored_limit_with_its_name_and_bounds():
    plant = _hover()
    (v_y, force) = plant.monitored_limits
    assert (v_y.name, str(v_y.low), str(v_y.high)) == ("v_y", "-v_down", "v_up")
    assert (force.name, str(force.low), str(force.high)) == ("F_x**2 + F_y**2", "-F_frame**2", "F_frame**2")


@pytest.mark.parametrize("limits, error, message", [
    ({"v_y": (0, 1)}, PlantTypeError, r": expected SymPy expressions, got the string 'v_y'"),
    ({sp.Symbol("psi"): (0, 1)}, PlantDescriptionError, r"\[psi\] uses \['psi'\], which are neither"),
    ("v_y", PlantTypeError, r": expected a mapping expression -> limit or \(low, high\)"),
])
def test_a_monitored_limit_on_an_unknown_quantity_is_refused(limits, error, message):
    with pytest.raises(error, match=r"^FlatPlant\.limits" + message):
        dataclasses.replace(_hover(), limits=limits)


@pytest.mark.parametrize("bounds, message", [
    (lambda s: (s["v_up"], -s["v_down"]), r"low < high"),
    (lambda s: (-sp.oo, 1), r"finite bounds"),
    (lambda s: (0, s["v_y"]), r"which are not parameters"),
    (lambda s: -s["v_up"], r"a positive expression of the parameters"),
    (lambda s: (0, 1, 2), r"a limit or a pair \(low, high\), got 3 values"),
])
def test_a_monitored_range_that_cannot_hold_is_refused_when_described(bounds, message):
    plant = _hover()
    s = {x.name: x for x in (*plant.state, *plant.parameters)}
    with pytest.raises(PlantDescriptionError, match=r"^FlatPlant.limits\[v_y\].*" + message):
        dataclasses.replace(plant, limits={s["v_y"]: bounds(s)})


def test_a_monitored_limit_of_parameters_alone_is_refused():
    plant = _hover()
    m = plant.parameters[0]
    with pytest.raises(PlantDescriptionError, match=r"expected an expression of the states, inputs or actuator"):
        dataclasses.replace(plant, limits={2 * m: (0, 1)})


def test_a_plant_file_with_a_bad_monitored_limit_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad_monitor.py"
    bad.write_text(PLANT.read_text().replace('"hover_mass"', '"bad_monitor"')
                   .replace("limits={v_y:", "limits={sp.Symbol('hitch'): (0, 1), v_y:"))
    assert main(["derive", "--plant-file", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "FlatPlant.limits[hitch] uses ['hitch']" in err[0] and "Traceback" not in err[0]


# ---------------------------------------------------------------- metrics and simulate

def test_the_metric_gives_extremes_fraction_and_first_violation():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    values = np.array([[0.2, 1.0], [0.7, np.nan], [0.4, 2.0], [-0.6, 3.0]])
    out = monitored_limit_metrics(t, values, (ActuatorRanges((-0.5, 0.0), (0.5, 4.0)), ("theta", "f")))
    assert out[0] == {"name": "theta", "range": [-0.5, 0.5], "min": -0.6, "max": 0.7, "fraction": 1.4,
                      "respected": False, "first_violation_s": 0.1}
    # NaN is skipped in the extremes but is never within the range
    assert (out[1]["min"], out[1]["max"], out[1]["respected"], out[1]["first_violation_s"]) == (1.0, 3.0, False, 0.1)


def test_the_run_within_its_monitored_limits_respects_them(run):
    vy = run.state[:, 3]
    force = run.actuators[:, 0] ** 2 + run.actuators[:, 1] ** 2
    assert np.max(np.abs(run.monitored[:, 0] - vy)) == 0.0
    assert np.max(np.abs(run.monitored[:, 1] - force)) <= EXACT * np.max(force)
    m = simulation_metrics(run)
    assert m["limits_respected"] and m["actuator_limit_respected"]
    v = m["monitored_limits"][0]
    assert (v["min"], v["max"]) == (float(vy.min()), float(vy.max())) and -DESCENT_WITHIN < v["min"] < -4.0
    assert v["respected"] and v["first_violation_s"] is None


def test_a_run_that_leaves_a_monitored_limit_says_when_and_its_commands_do_not_change(run, tight_run):
    m = simulation_metrics(tight_run)
    first = float(tight_run.t[np.flatnonzero(tight_run.state[:, 3] < -DESCENT_TIGHT)[0]])
    assert not m["limits_respected"] and not m["actuator_limit_respected"]  # the old name covers them all
    assert m["monitored_limits"][0]["first_violation_s"] == first and not m["monitored_limits"][0]["respected"]
    assert m["monitored_limits"][1]["respected"]
    assert np.array_equal(tight_run.actuators, run.actuators)  # checked, never acted on


def test_simulate_prints_each_monitored_limit_and_a_note(folder, tight_run, capsys):
    assert main(["simulate", "--design", str(folder / "tight.toml")]) == 0
    out = capsys.readouterr().out.splitlines()
    lines = [line for line in out if "within [" in line]
    first = simulation_metrics(tight_run)["monitored_limits"][0]["first_violation_s"]
    assert lines[0].split()[:4] == ["monitored_limits", "v_y", "within", "[-1.5,"]
    assert lines[0].endswith(f"m/s, OUTSIDE from t = {first:.6g} s")
    assert lines[1].split()[0] == "F_x**2"
    assert any(line.startswith("note: the monitored limit v_y leaves its range [-1.5, 2] m/s at t = ")
               for line in out)
    assert not any(line.startswith("actuator_limit_respected") for line in out)  # the alias only in --json


def test_simulate_json_and_save_carry_the_monitored_limits(folder, tight_run, tmp_path, capsys):
    saved = tmp_path / "run.csv"
    out = cli_json(capsys, "simulate", "--design", str(folder / "tight.toml"), "--save", str(saved))
    assert out["limits_respected"] is False and out["actuator_limit_respected"] is False
    assert [m["name"] for m in out["monitored_limits"]] == ["v_y", "F_x**2 + F_y**2"]
    assert out["monitored_limits"][0]["unit"] == "m/s"
    ts = read_time_series(saved)
    assert ts.columns[ts.groups["monitored"]] == ("limit_v_y", "limit_F_x**2 + F_y**2")
    assert ts.units[ts.groups["monitored"]][0] == "m/s"
    assert np.array_equal(ts.group("monitored"), tight_run.monitored)  # %.17g: every bit back


# ---------------------------------------------------------------- feasibility

def test_a_reference_that_leaves_a_monitored_limit_is_refused(folder, capsys):
    """The circle at 0.5 m/s descends at 0.5 m/s: outside a descent limit of 0.3 m/s."""
    path = _design(folder, 0.3, "slow_descent")
    assert main(["simulate", "--design", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "infeasible for the plant's limits" in err[0]
    assert "the monitored limit v_y to -0.5 m/s" in err[0] and "below its lower bound -0.3 m/s" in err[0]
    assert main(["simulate", "--design", str(path), "--allow-infeasible"]) == 0
    out = capsys.readouterr().out
    assert "note: reference: the feedforward takes the monitored limit v_y to -0.5 m/s" in out
    assert "the plant will leave it (--allow-infeasible)" in out


def test_the_feasibility_summary_gives_each_monitored_feedforward(folder, capsys):
    out = cli_json(capsys, "simulate", "--design", str(folder / "hover.toml"))
    v_y, force = out["feasibility"]["monitored_limits"]
    assert v_y["min"] == pytest.approx(-0.5, abs=1e-6) and v_y["max"] == pytest.approx(0.5, abs=1e-6)
    assert force["max"] < FRAME**2 and out["feasibility"]["feasible"]


# ---------------------------------------------------------------- sweep

def test_the_kernel_tracks_each_monitored_limit_as_the_python_runner(tight):
    spec = mc.SweepSpec(duration=6.0)
    job = mc.batch_job(tight, 5, spec)
    res = mc.sweep(tight, runs=4, seed=5, spec=spec, progress=False)
    runner = sampling._Runner(tight, spec, None)
    assert dict(job.fields)["monitored_min"] == 2
    for rec in res.records:
        want, _ = runner.run(5, rec["index"])
        assert rec["monitored_limits"] == want["monitored_limits"]  # exactly: the same arithmetic
        assert rec["limits_respected"] == want["limits_respected"] is False


def test_a_plant_without_monitored_limits_keeps_its_kernel_fields():
    fields = [name for name, _ in batch_fields(load_design("car").controller_config())]
    assert not any(name.startswith("monitored") for name in fields)


def test_the_sweep_counts_the_runs_that_leave_each_limit(folder, tight, capsys):  # tight writes tight.toml
    out = cli_json(capsys, "sweep", "--design", str(folder / "tight.toml"), "--runs", "6", "--workers", "1",
                    "--duration", "6")
    assert out["monitored_limit_violations"] == {"v_y": 6, "F_x**2 + F_y**2": 0}
    assert out["limit_violations"] == out["actuator_limit_violations"] == 6
    within = cli_json(capsys, "sweep", "--design", str(folder / "hover.toml"), "--runs", "6", "--workers", "1",
                       "--duration", "6")
    assert within["monitored_limit_violations"] == {"v_y": 0, "F_x**2 + F_y**2": 0}
    assert within["limit_violations"] == 0
    assert main(["sweep", "--design", str(folder / "tight.toml"), "--runs", "6", "--workers", "1",
                 "--duration", "6"]) == 0
    assert "limit violations: 6 (runs that left a monitored limit: v_y 6, F_x**2 + F_y**2 0)" in \
        capsys.readouterr().out


def test_the_part_files_carry_the_monitored_limits_and_verify_them(tight):
    spec = mc.SweepSpec(duration=4.0)
    res = mc.sweep(tight, runs=4, seed=3, spec=spec, progress=False)
    part = json.loads(json.dumps(res.to_dict()))
    assert len(parts._check_chunk(part, "tight.json")) == 4
    record = part["records"][0]
    parts.verify_record(tight, spec, 3, record, "verify")  # the accurate simulator agrees
    forged = json.loads(json.dumps(record))
    forged["monitored_limits"][0]["min"] = -1.0
    with pytest.raises(ParameterError, match=r"monitored_limits\[v_y\]\.min: expected"):
        parts.verify_record(tight, spec, 3, forged, "verify")
    part["records"][0]["monitored_limits"][0]["first_violation_s"] = None
    with pytest.raises(ParameterError, match=r"first_violation_s null exactly where respected"):
        parts._check_chunk(part, "tight.json")


# ---------------------------------------------------------------- bound and plan

def test_bound_keeps_the_descent_within_its_limit(folder, design):
    fast = minimum_time(design, intervals=16)
    slow = minimum_time(load_design(_design(folder, 3.0, "descent3")), intervals=16)
    assert fast.converged and slow.converged
    assert fast.states[:, 3].min() < -3.0 <= slow.states[:, 3].min() + 1e-9
    assert slow.min_time_s > fast.min_time_s  # the limit costs time


def test_plan_keeps_each_monitored_limit_within_its_margin(folder, capsys):
    path = _design(folder, 0.6, "descent06")
    plan = cli_json(capsys, "plan", "--design", str(path))
    assert plan["peak_actuator"] == "v_y" and plan["peak_fraction"] <= 0.8 * (1 + 1e-6)
    from flatdesign.simulation.planning import plan as plan_of
    result = plan_of(load_design(path))
    # the planned path's vertical speed: within 0.8 of the half-width from the middle of [-0.6, 2]
    vy = result.reference.jet(result.t, 1)[:, 1, 1]
    assert vy.min() >= 0.7 - 0.8 * 1.3 - 1e-6


# ---------------------------------------------------------------- C

@pytest.mark.skipif(not shutil.which("cc"), reason="no C compiler")
def test_the_exported_c_sets_its_bit_where_a_monitored_limit_is_crossed(tight, tight_run, tmp_path):
    ctrl = CController(tight)
    ctrl.reset(tight.initial.prolongation())
    check = limit_check_function(tight.controller_config())
    codes, python = [], []
    for k in range(tight_run.t.size):
        before = ctrl.state
        act, _ = ctrl.step(tight_run.state[k], tight_run.ref[k])
        assert np.array_equal(act, tight_run.actuators[k])  # the bit changes no command
        codes.append(ctrl.status)
        python.append(bool(np.any(np.array(check(before, tight_run.state[k], act)) > 0.5)))
    crossed = np.array([c >= 0 and bool(c & FD_LIMIT_EXCEEDED) for c in codes])
    assert np.array_equal(crossed, python) and 0 < crossed.sum() < crossed.size
    outside = ~ActuatorRanges((-DESCENT_TIGHT,), (2.0,)).within(tight_run.state[:, 3:4])[:, 0]
    assert np.array_equal(crossed, outside)  # the vertical speed's, at the state it measured
    export_c(tight, tmp_path / "c")
    header = (tmp_path / "c" / "flatdesign_controller.h").read_text()
    assert "#define FD_MONITORED_LIMITS 2" in header and "#define FD_LIMIT_EXCEEDED 4" in header
    assert "#define FD_MONITORED_LOW {-1.5, -81.0}" in header
    assert " *         0: v_y within [-1.5, 2.0] m/s\n" in header


@pytest.mark.skipif(not shutil.which("cc"), reason="no C compiler")
def test_a_plant_without_monitored_limits_exports_no_check(tmp_path):
    export_c(load_design("car"), tmp_path / "c")
    header = (tmp_path / "c" / "flatdesign_controller.h").read_text()
    assert "#define FD_MONITORED_LIMITS 0" in header and "FD_MONITORED_LOW" not in header
    assert "fdgen_limits" not in (tmp_path / "c" / "flatdesign_controller.c").read_text()
