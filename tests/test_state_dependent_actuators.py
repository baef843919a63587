"""State-dependent actuator maps through every stage: a car towing a trailer, driven by the car.

The built-in ``car_trailer`` (``flatdesign/plants/car_trailer.py``): the plant inputs are the
trailer's speed and the hitch rate, the
actuators the car's speed and steering angle, ``v1 = v cos(psi)``, ``w = v tan(phi) / L - v sin(psi) /
d``, with the hitch angle ``psi`` a state; the trailer's speed is prolonged twice (relative degree
3). Every stage must evaluate the actuator model at the state: the flat maps with the chart's
``psi`` put in, the controller step and the C at the measured state, the simulator and the kernel at
the true one. One derivation serves the module (about a minute of CPU, then the cache). The
built-in design ``trailer`` runs a figure eight; this module's own design, a 2 m circle, checks the
closed forms. The C, SIL and PIL of the built-in design are in the modules that check every
built-in's (``test_c_export``, ``test_c_sil``, ``test_pil``).
"""

import dataclasses
import shutil

import numpy as np
import pytest
import sympy as sp
from plants import cli_json

from flatdesign import registry
from flatdesign.cli import main
from flatdesign.control.inner_loop import inner_loop
from flatdesign.errors import PlantDescriptionError
from flatdesign.export.c_runtime import CController
from flatdesign.plants import car_trailer as ct
from flatdesign.simulation import sweeps as mc
from flatdesign.simulation.design import builtin_design_text, load_design
from flatdesign.simulation.feasibility import feasibility_data
from flatdesign.simulation.metrics import simulation_metrics
from flatdesign.simulation.min_time import minimum_time
from flatdesign.simulation.simulator import simulate
from flatdesign.simulation.sweeps import sampling
from flatdesign.symbolic.derivation import derive_model
from flatdesign.symbolic.proofs import verified

DESIGN = '''name = "trailer"
description = "a car towing a trailer onto a 2 m circle"
duration = 15.0
[plant]
model = "car_trailer"
wheelbase = 0.3
hitch_length = 0.5
steering_max = 0.6
speed_max = 1.0
[reference]
type = "circle"
radius = 2.0
speed = 0.5
[controller]
type = "poles"
pole = 1.5
sample_time = 0.01
[initial]
pose = [2.2, 0.0, 1.5708]
speed = 0.3
'''
SIL_TOLERANCE = 1e-9  # m, as tests/test_c_sil.py
SUM_RTOL = 1e-12  # the kernel's compensated sums against numpy's pairwise ones, as tests/test_sweep_stream.py


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    robots = tmp_path_factory.mktemp("robots")
    (robots / "trailer.toml").write_text(DESIGN)
    return robots


@pytest.fixture(scope="module")
def design(folder):
    return load_design(folder / "trailer.toml")


@pytest.fixture(scope="module")
def run(design):
    return simulate(design)


# ---------------------------------------------------------------- derivation and proofs

def test_the_actuators_flat_maps_hold_no_state_and_every_proof_holds(design):
    D = derive_model(design.model)
    plant = D.plant
    states = set(plant.state) | {pro.state for pro in plant.prolongations}
    assert D.actuator_inverse[plant.actuators.inputs[0]].free_symbols & states  # v = v1 / cos(psi)
    for chart in D.charts:
        for a, expr in chart.actuators.items():
            assert not expr.free_symbols & states, (a, expr)
    proofs = verified(D)
    assert all(p.holds for p in proofs.values()), {k: p.status for k, p in proofs.items()}


def test_the_flat_maps_give_the_car_its_steady_steering_on_a_circle(design):
    """On a circle of radius R the trailer's curvature is 1/R: psi = atan(d/R), and the car's rear axle runs a
    circle of radius sqrt(R^2 + d^2), so tan(phi) = L / sqrt(R^2 + d^2), v = v1 sqrt(R^2 + d^2) / R."""
    loop = inner_loop(design.model)
    R, speed, L, d = 2.0, 0.5, 0.3, 0.5
    t = np.linspace(0.0, 3.0, 7)
    ff = loop.feedforward(design.reference_vector(t), design.plant.vector, "forward")
    np.testing.assert_allclose(ff["act"][:, 0], speed * np.hypot(R, d) / R, rtol=1e-12)
    np.testing.assert_allclose(ff["act"][:, 1], np.arctan(L / np.hypot(R, d)), rtol=1e-12)
    np.testing.assert_allclose(ff["x"][:, 3], np.arctan(d / R), rtol=1e-12)


def test_an_actuator_map_that_reads_a_prolongation_state_is_refused_when_described():
    with pytest.raises(PlantDescriptionError, match=r"^FlatPlant.actuators.plant_inputs\[v1\] = s\*v uses \['s'\]"):
        dataclasses.replace(ct.plant(), actuators=dataclasses.replace(
            ct.plant().actuators, plant_inputs={ct.v1: ct.v * ct.s, ct.w: ct.v * sp.tan(ct.phi) / ct.L}))


def test_an_actuator_map_without_its_actuators_is_refused_when_described():
    with pytest.raises(PlantDescriptionError, match=r"plant_inputs\[v1\] = cos\(psi\): expected an expression of"):
        dataclasses.replace(ct.plant(), actuators=dataclasses.replace(
            ct.plant().actuators, plant_inputs={ct.v1: sp.cos(ct.psi), ct.w: ct.v * sp.tan(ct.phi) / ct.L}))


# ---------------------------------------------------------------- the closed loop

def test_the_trailer_settles_within_its_actuator_and_hitch_limits(run):
    m = simulation_metrics(run)
    assert m["settled"] and m["limits_respected"] and m["settling_time_s"] < 10.0
    assert m["max_actuator_fraction"] == 1.0  # the steering saturates on the way in: clipped, not exceeded
    hitch = m["monitored_limits"][0]
    assert hitch["name"] == "psi" and 0.0 < hitch["max"] < np.pi / 2
    # on the circle the hitch angle is the flat map's atan(d / R)
    assert abs(run.state[-1, 3] - np.arctan(0.5 / 2.0)) < 1e-3


def test_the_carried_speed_is_clamped_to_what_the_car_delivers_at_the_hitch_angle(folder):
    """Anti-windup on the real actuators: the trailer's speed state stays within v_max cos(psi) of the state the
    controller measured, not within v_max (what the car delivers with the hitch straight)."""
    slow = DESIGN.replace("speed_max = 1.0", "speed_max = 0.55")
    (folder / "slow.toml").write_text(slow)
    run = simulate(load_design(folder / "slow.toml"))
    reach = 0.55 * np.cos(run.state[:-1, 3])
    speed = run.prolongation[1:, 0]
    assert np.all(speed <= reach * (1 + 1e-12))
    assert np.count_nonzero(speed >= reach * (1 - 1e-12)) > 10  # the clamp acts: the car is at its limit


def test_the_applied_actuators_drive_the_car_as_its_own_model(run, design):
    """The trailer's speed is the car's speed through the hitch, v1 = v cos(psi), at the true state."""
    loop = inner_loop(design.model)
    u = np.array(loop.actuator_map.map(run.t.size)(run.state.T, run.actuators.T,
                                                   np.tile(design.plant.vector[:, None], run.t.size))).T
    np.testing.assert_allclose(u[:, 0], run.actuators[:, 0] * np.cos(run.state[:, 3]), rtol=1e-13, atol=1e-15)


def test_the_kernel_runs_the_trailer_as_the_python_runner(design):
    spec = mc.SweepSpec(duration=6.0)
    res = mc.sweep(design, runs=3, seed=4, spec=spec, progress=False)
    runner = sampling._Runner(design, spec, None)
    for rec in res.records:
        want, _ = runner.run(4, rec["index"])
        # the trajectory is bit-identical: maxima and times agree exactly, sums to their rounding
        for key in ("max_error_m", "settling_time_s", "max_actuator_fraction", "peak_actuators"):
            assert rec[key] == want[key], key
        assert rec["iae_m_s"] == pytest.approx(want["iae_m_s"], rel=SUM_RTOL)
        assert rec["monitored_limits"] == want["monitored_limits"]


def test_a_reference_beyond_the_steering_limit_is_refused_with_its_actuator_time_and_factor(folder, capsys):
    """A 0.5 m circle with a 1 m wheelbase needs atan(1 / sqrt(0.5)) = 0.955 rad of steering."""
    tight = DESIGN.replace("wheelbase = 0.3", "wheelbase = 1.0").replace("radius = 2.0", "radius = 0.5")
    (folder / "tight.toml").write_text(tight)
    assert main(["simulate", "--design", str(folder / "tight.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs |phi| = 0.9553 rad at t = " in err[0]
    assert "1.59 times its limit 0.6 rad" in err[0]


def test_bound_and_plan_solve_for_the_trailer(folder, capsys):
    bound = cli_json(capsys, "bound", "--design", str(folder / "trailer.toml"), "--intervals", "16")
    assert bound["converged"] and 0.0 < bound["min_time_s"] < bound["settling_time_s"]
    res = minimum_time(load_design(folder / "trailer.toml"), intervals=16)
    assert np.all(np.abs(res.actuators) <= np.array([1.0, 0.6]) * (1 + 1e-9))
    plan = cli_json(capsys, "plan", "--design", str(folder / "trailer.toml"))
    assert plan["solver_status"] == "Solve_Succeeded" and plan["peak_fraction"] <= 0.8 * (1 + 1e-6)


# ---------------------------------------------------------------- C

@pytest.mark.skipif(not shutil.which("cc"), reason="no C compiler")
def test_the_exported_c_steers_the_trailer_as_the_simulator(design, run, tmp_path):
    """At the measured hitch angle (the step reads the state): the circle's run as the simulator's, bit for bit."""
    c = simulate(design, controller=CController(design))
    assert np.max(np.abs(c.state - run.state)) <= SIL_TOLERANCE
    assert np.array_equal(c.flags, run.flags)


# ---------------------------------------------------------------- the built-in design, and a user's file

def test_the_builtin_trailer_follows_its_figure_eight_within_every_limit():
    """A 3 m lemniscate in 60 s: the steering the flat maps ask for is 0.77 of 0.6 rad, the hitch swings both ways."""
    d = load_design("trailer")
    assert d.model.name == "car_trailer"
    m = simulation_metrics(simulate(d))
    assert m["settled"] and m["limits_respected"]
    hitch = m["monitored_limits"][0]
    assert hitch["min"] < -0.5 and hitch["max"] > 0.5  # it turns both ways round the eight


def test_the_trailer_tours_waypoints_within_every_limit(tmp_path):
    """A loop of waypoints (periodic: the trailer never stops, where its flat maps are singular)."""
    text = builtin_design_text("trailer").replace(
        'type = "lemniscate"         # x = a sin(phase), y = a sin(phase) cos(phase), phase = 2 pi t / period\n'
        'size = 3.0                  # m: a\nperiod = 60.0               # s',
        'type = "waypoints"\npoints = [[0.0, 0.0], [3.0, 0.0], [4.0, 2.5], [1.0, 3.5], [-1.0, 2.0]]\n'
        'speed = 0.3\nperiodic = true')
    assert 'type = "waypoints"' in text
    (tmp_path / "tour.toml").write_text(text.replace("pose = [0.2, -0.2, 0.785]", "pose = [0.2, -0.2, 0.0]"))
    d = load_design(tmp_path / "tour.toml")
    run = simulate(d)
    m = simulation_metrics(run)
    assert m["settled"] and m["limits_respected"] and m["max_error_m"] < 0.3
    for point in d.reference.points:  # it passes each waypoint
        assert np.min(np.hypot(*(run.state[:, :2] - point).T)) < 0.02


def test_the_trailer_drives_waypoints_from_rest_to_rest_within_every_limit(tmp_path):
    """At rest the steering divides by the trailer's speed (phi = atan(L w cos(psi) / v1 + ...)): below the guard
    floor it is commanded at the floor's speed, the one the feedback was evaluated at, so the car sets off
    steering what the path needs instead of pi/2, and the move is feasible, settles, and stops at the last point."""
    loop = inner_loop(load_design("trailer").model)
    assert loop.guarded_actuators == (False, True)  # the steering divides by v1, the speed does not
    text = builtin_design_text("trailer").replace(
        'type = "lemniscate"         # x = a sin(phase), y = a sin(phase) cos(phase), phase = 2 pi t / period\n'
        'size = 3.0                  # m: a\nperiod = 60.0               # s',
        'type = "waypoints"\npoints = [[0.0, 0.0], [3.0, 0.0], [4.0, 2.5], [1.0, 3.5]]\nspeed = 0.3')
    text = text.replace("pose = [0.2, -0.2, 0.785]", "pose = [0.0, 0.0, 0.0]").replace(
        "speed = 0.3                 # m/s: the trailer's", "speed = 0.0                 # m/s: the trailer's")
    (tmp_path / "rest.toml").write_text(text.replace("duration = 60.0", "duration = 45.0"))
    d = load_design(tmp_path / "rest.toml")
    report = feasibility_data(d)
    assert report.feasible and report.singular_intervals  # at rest at both ends
    run = simulate(d)
    m = simulation_metrics(run)
    assert m["settled"] and m["limits_respected"]
    np.testing.assert_allclose(run.state[-1, :2], d.reference.points[-1], atol=0.01)


def test_a_users_trailer_file_beside_the_design_needs_no_launcher(tmp_path, capsys):
    """``[plant] file = "my_trailer.py"`` in a user's folder: simulate, check and derive through the CLI."""
    (tmp_path / "my_trailer.py").write_text(
        "import dataclasses\n"
        "from flatdesign.plants import car_trailer\n\n"
        "# the built-in trailer under the user's own name (its derivation is the same, so cached)\n"
        "MODEL = dataclasses.replace(car_trailer.MODEL, name='my_trailer')\n")
    (tmp_path / "trailer.toml").write_text(DESIGN.replace('model = "car_trailer"', 'file = "my_trailer.py"'))
    try:
        out = cli_json(capsys, "simulate", "--design", str(tmp_path / "trailer.toml"))
        assert out["plant"] == "my_trailer" and out["settled"] and out["limits_respected"]
        assert main(["check", "--design", str(tmp_path / "trailer.toml")]) == 0
        capsys.readouterr()
        assert main(["derive", "--plant-file", str(tmp_path / "my_trailer.py")]) == 0
        assert "my_trailer" in capsys.readouterr().out
    finally:
        if "my_trailer" in registry.names():
            registry.unregister("my_trailer")
