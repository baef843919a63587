"""A planar VTOL through every stage: a thrust prolonged twice, a push-only range, a monitored pitch.

The built-in ``planar_vtol`` (``flatdesign/plants/planar_vtol.py``): relative degree 4 on both channels (the thrust prolonged
twice), the rotors' thrust within ``[0, T_max]`` (an asymmetric range on a carried input), the
torque within ``+-tau_max`` and the pitch monitored within ``+-theta_max``. Started 0.2 m off a
vertical circle (this module's design), the vehicle must settle within every limit, and every
stage must agree. The built-in design ``vtol`` flies waypoints from hover to hover; its C, SIL and
PIL are checked with every built-in's (``test_c_export``, ``test_c_sil``, ``test_pil``).
"""

import shutil

import numpy as np
import pytest
from plants import cli_json

from flatdesign.export.c_export import export_c
from flatdesign.export.c_runtime import CController
from flatdesign.simulation import sweeps as mc
from flatdesign.simulation.design import load_design
from flatdesign.simulation.metrics import simulation_metrics
from flatdesign.simulation.simulator import simulate
from flatdesign.simulation.sweeps import sampling
from flatdesign.symbolic.derivation import derive_model
from flatdesign.symbolic.proofs import verified

DESIGN = '''name = "vtol"
description = "a planar VTOL onto a vertical 1 m circle"
duration = 15.0
[plant]
model = "planar_vtol"
mass = 1.0
inertia = 0.01
gravity = 9.81
thrust_max = 20.0
torque_max = 0.5
pitch_max = 0.5
[reference]
type = "circle"
radius = 1.0
speed = 0.5
[controller]
type = "poles"
pole = 2.0
integral = true
sample_time = 0.01
[initial]
position = [1.2, 0.0]
thrust = 9.81
'''
SIL_TOLERANCE = 1e-9  # m, as tests/test_c_sil.py
SUM_RTOL = 1e-12  # the kernel's compensated sums against numpy's pairwise ones, as tests/test_sweep_stream.py


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    robots = tmp_path_factory.mktemp("robots")
    (robots / "vtol.toml").write_text(DESIGN)
    return robots


@pytest.fixture(scope="module")
def design(folder):
    return load_design(folder / "vtol.toml")


@pytest.fixture(scope="module")
def run(design):
    return simulate(design)


def test_the_vtol_has_relative_degree_4_and_every_proof_holds(design):
    D = derive_model(design.model)
    assert D.relative_degrees == (4, 4)
    assert all(p.holds for p in verified(D).values())


def test_the_vtol_settles_within_its_thrust_torque_and_pitch(run, design):
    m = simulation_metrics(run)
    assert m["settled"] and m["limits_respected"]
    assert m["actuator_limits"] == [[0.0, 20.0], 0.5]
    thrust = run.actuators[:, 0]
    assert thrust.min() >= 0.0 and abs(thrust[-1] - 9.81) < 1.0  # hovering about m g on the circle
    pitch = m["monitored_limits"][0]
    assert pitch["name"] == "theta" and pitch["respected"] and 0.0 < pitch["max"] < 0.5


def test_the_kernel_runs_the_vtol_as_the_python_runner(design):
    spec = mc.SweepSpec(duration=5.0)
    res = mc.sweep(design, runs=3, seed=2, spec=spec, progress=False)
    runner = sampling._Runner(design, spec, None)
    for rec in res.records:
        want, _ = runner.run(2, rec["index"])
        for key in ("max_error_m", "settling_time_s", "max_actuator_fraction", "peak_actuators"):
            assert rec[key] == want[key], key
        assert rec["iae_m_s"] == pytest.approx(want["iae_m_s"], rel=SUM_RTOL)
        assert rec["monitored_limits"] == want["monitored_limits"]


def test_bound_solves_for_the_vtol(folder, capsys):
    bound = cli_json(capsys, "bound", "--design", str(folder / "vtol.toml"), "--intervals", "16")
    assert bound["converged"] and 0.0 < bound["min_time_s"] < bound["settling_time_s"]


@pytest.mark.skipif(not shutil.which("cc"), reason="no C compiler")
def test_the_exported_c_flies_the_vtol_as_the_simulator(design, run, tmp_path):
    c = simulate(design, controller=CController(design))
    assert np.max(np.abs(c.state - run.state)) <= SIL_TOLERANCE
    assert np.array_equal(c.flags, run.flags)
    export_c(design, tmp_path / "c")
    header = (tmp_path / "c" / "flatdesign_controller.h").read_text()
    assert "#define FD_ACTUATOR_LOW {0.0, -0.5}" in header and "#define FD_MONITORED_LIMITS 1" in header


def test_plan_gives_the_vtol_a_degree_7_spline_within_its_limits(folder, capsys):
    """Relative degree 4: the printed spline is of degree 7, its feedforward within 0.8 of every limit."""
    plan = cli_json(capsys, "plan", "--design", str(folder / "vtol.toml"))
    assert plan["reference"]["degree"] == 7 and plan["solver_status"] == "Solve_Succeeded"
    assert plan["peak_fraction"] <= 0.8 and plan["faster_than_design"]


def test_the_builtin_vtol_flies_its_waypoints_from_hover_to_hover_within_every_limit():
    """Unlike a wheeled robot, the VTOL's singularity is at zero thrust, not at rest: waypoints start and end there."""
    d = load_design("vtol")
    assert d.model.name == "planar_vtol"
    run = simulate(d)
    m = simulation_metrics(run)
    assert m["settled"] and m["limits_respected"] and m["settling_time_s"] > 0.0  # it starts 0.28 m off
    np.testing.assert_allclose(run.state[-1, :2], d.reference.points[-1], atol=0.01)
    assert abs(run.actuators[-1, 0] - d.plant.mass * d.plant.gravity) < 0.01  # hovering again


def test_the_vtol_flies_a_figure_eight_within_every_limit(tmp_path):
    text = DESIGN.replace('type = "circle"\nradius = 1.0\nspeed = 0.5', 'type = "lemniscate"\nsize = 2.0\nperiod = 20.0')
    assert 'type = "lemniscate"' in text
    (tmp_path / "eight.toml").write_text(text.replace("duration = 15.0", "duration = 20.0").replace(
        "position = [1.2, 0.0]", "position = [0.1, -0.1]"))
    m = simulation_metrics(simulate(load_design(tmp_path / "eight.toml")))
    assert m["settled"] and m["limits_respected"]  # from hover, while the eight already moves at 0.9 m/s
    pitch = m["monitored_limits"][0]
    assert pitch["min"] < 0.0 < pitch["max"]  # it leans both ways round the eight
