"""A fourth plant is one file: tests/plants/point_mass.py derives, proves and goes through `derive`."""

import dataclasses
import json
import re
import shutil
import subprocess

import numpy as np
import pytest
import sympy as sp
from plants import point_mass
from plants.point_mass import MODEL

from flatdesign import registry
from flatdesign.cli import main
from flatdesign.errors import PlantDescriptionError, PlantTypeError
from flatdesign.symbolic import proofs
from flatdesign.symbolic.derivation import derive_model
from flatdesign.symbolic.proofs import is_identically_zero


@pytest.fixture
def registered():
    registry.register(MODEL)
    yield MODEL
    registry.unregister(MODEL.name)


def test_point_mass_derives_without_prolongation():
    D = derive_model(MODEL)
    assert D.relative_degrees == (2, 2)
    assert D.prolonged.state == MODEL.plant.state  # no prolongation needed
    assert D.singular_set == () and MODEL.plant.guard is None
    ax, ay = D.command
    pm = point_mass
    assert is_identically_zero(D.feedback[pm.F_x] - (pm.m * ax + pm.c * pm.v_x))
    assert is_identically_zero(D.feedback[pm.F_y] - (pm.m * ay + pm.c * pm.v_y))
    assert is_identically_zero(D.determinant - 1 / pm.m**2)
    assert D.actuator_inverse == {}  # the forces are the actuators


def test_point_mass_proofs_hold():
    for name, proof in proofs.verify(derive_model(MODEL)).items():
        assert proof.status == proofs.PROVED, (name, proof.counterexample)


def test_point_mass_wrong_chart_is_refuted():
    D = derive_model(MODEL)
    chart = D.charts[0]
    wrong = dataclasses.replace(chart, state={**chart.state, point_mass.v_x: -chart.state[point_mass.v_x]})
    result = proofs.flat_output_roundtrip(dataclasses.replace(D, charts=(wrong,)))
    assert result.status == proofs.REFUTED and "chart everywhere" in result.counterexample["check"]


def test_register_and_derive_from_the_cli(registered, capsys):
    assert registry.get("point_mass") is registered
    assert "point_mass" in registry.names()
    assert main(["derive", "--plant", "point_mass", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plant"] == "point_mass" and all(out["verified"].values())
    assert out["flat_maps"]["everywhere"]["domain"] == "everywhere"
    assert out["singular_where"] == [] and "no guard" in out["singularity_guard"]
    assert out["actuator_limits"] == {"F_x": "F_max", "F_y": "F_max"}


def test_a_builtin_name_cannot_be_taken():
    with pytest.raises(ValueError, match="built-in plant"):
        registry.register(dataclasses.replace(MODEL, name="car"))


def test_unregister_forgets_only_a_registered_plant():
    registry.register(MODEL)
    assert registry.unregister("point_mass") is MODEL
    assert "point_mass" not in registry.names()
    with pytest.raises(PlantDescriptionError, match=f"^plant: expected one of {', '.join(registry.BUILTIN_PLANTS)}, got"):
        registry.get("point_mass")
    with pytest.raises(PlantDescriptionError, match="^name: expected a registered plant .*got 'point_mass'"):
        registry.unregister("point_mass")
    with pytest.raises(PlantDescriptionError, match="^name: 'car' is a built-in plant"):
        registry.unregister("car")
    with pytest.raises(PlantTypeError, match="^name: expected"):
        registry.unregister(MODEL)
    assert registry.get("car").name == "car"


def test_parameters_and_initial_keys():
    assert MODEL.parameter_keys == ("mass", "drag", "force_max")
    assert MODEL.parameter("force_max").kind == "limit"
    assert [i.key for i in MODEL.initial] == ["position", "velocity"]
    assert MODEL.plant.actuator_limits == {point_mass.F_x: point_mass.F_max, point_mass.F_y: point_mass.F_max}
    assert isinstance(MODEL.plant.dynamics[2], sp.Expr)


def test_the_readme_skeleton_runs():
    """The README's "A new plant" example is a working plant (it registers itself)."""
    from pathlib import Path
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("### A new plant"):]
    code = section[section.index("```python") + len("```python"):section.index("```\n", section.index("```python"))]
    namespace = {}
    try:
        exec(compile(code, "README.md", "exec"), namespace)  # our own documentation, not user input
        model = namespace["MODEL"]
        assert registry.get("point_mass") is model
        assert all(p.holds for p in proofs.verify(derive_model(model)).values())
    finally:
        if "point_mass" in registry.names():
            registry.unregister("point_mass")


# --------------------------------------------------------------------------- the same file, through every stage

PUCK = {"name": "puck", "duration": 30.0,
        "plant": {"model": "point_mass", "mass": 0.5, "drag": 0.1, "force_max": 0.5},
        "reference": {"type": "circle", "radius": 1.0, "speed": 0.3},
        "controller": {"type": "poles", "pole": 2.0, "integral": True, "sample_time": 0.01},
        "initial": {"position": [1.3, -0.2]}}


@pytest.fixture
def puck(registered):
    from flatdesign.simulation.design import design_from_dict
    return design_from_dict(json.loads(json.dumps(PUCK)))


def test_point_mass_is_certified_at_its_order(puck):
    """Relative degree 2, no prolongation: the (s + 2)^3 loop with its integrator is certified, sampled too."""
    from flatdesign.control.certification import certify_sampled
    spec = puck.controller
    assert spec.order == 2 and spec.certificate.ok
    assert certify_sampled(spec.transfer_function, spec.sample_time, order=2).criterion2
    config = puck.controller_config()
    assert config.n_prolongation == 0 and config.state_size == 2 * 1 + 2 + 1  # xi, y_last, age


def test_point_mass_simulates_sweeps_and_bounds(puck):
    from flatdesign.simulation import min_time
    from flatdesign.simulation import sweeps as mc
    from flatdesign.simulation.metrics import simulation_metrics
    from flatdesign.simulation.simulator import simulate, simulate_continuous
    result = simulate(puck)
    metrics = simulation_metrics(result)
    assert metrics["settled"] and metrics["actuator_limit_respected"] and metrics["max_actuator_fraction"] == 1.0
    assert result.names["actuators"] == ("F_x", "F_y") and result.prolongation.shape == (result.t.size, 0)
    # the compiled kernel runs the same closed loop as the accurate simulator
    sweep = mc.sweep(puck, runs=6, seed=3, progress=False)
    sample, replayed = mc.replay(puck, 3, 2)
    assert sweep.records[2]["max_error_m"] == pytest.approx(simulation_metrics(replayed)["max_error_m"], rel=1e-12)
    assert sweep.summary()["failed_to_settle"] == 0 and set(sample.plant) == {"mass", "drag"}
    # the ideal continuous loop, and the minimum time within the force limit
    # (no limits there): its error is the linear prediction e'' = G e of every channel, eq. 43
    import control

    from flatdesign.control.outer_loop import error_system
    near = dataclasses.replace(puck, duration=3.0, initial=puck.initial.replace(position=(1.0, 0.01),
                                                                                 velocity=(0.0, 0.25)))
    ideal = simulate_continuous(near)
    system = error_system(near.controller.transfer_function, order=2)
    jet0 = near.reference_vector([0.0])[0]
    for axis, (e0, ed0) in enumerate(((1.0 - jet0[0], 0.0 - jet0[2]), (0.01 - jet0[1], 0.25 - jet0[3]))):
        x0 = np.zeros(system.nstates)
        x0[0], x0[1] = e0, ed0
        predicted = control.initial_response(system, T=ideal.t, X0=x0).outputs[0]
        assert np.max(np.abs(ideal.error[:, axis] - predicted)) < 1e-6
    bound = min_time.bound_summary(puck, intervals=20)
    assert bound["converged"] and 0 < bound["min_time_s"] < metrics["settling_time_s"]
    assert bound["analytic"] is None and "no analytic" in bound["analytic_note"]


def test_point_mass_from_the_cli(puck, tmp_path, capsys):
    """A design file naming the registered plant runs from the CLI entry point, like a built-in one."""
    import tomllib  # noqa: F401  (the design is written as TOML, not JSON)
    path = tmp_path / "puck.toml"
    path.write_text('name = "puck"\nduration = 20.0\n[plant]\nmodel = "point_mass"\nmass = 0.5\ndrag = 0.1\n'
                    'force_max = 0.5\n[reference]\ntype = "line"\nspeed = 0.2\n[controller]\ntype = "pd"\n'
                    'kp = 4.0\nkd = 4.0\n[initial]\nposition = [0.0, 0.3]\n')
    assert main(["simulate", "--design", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plant"] == "point_mass" and out["settled"] and out["actuator_names"] == ["F_x", "F_y"]
    assert main(["check", "--design", str(path)]) == 0
    capsys.readouterr()


# --------------------------------------------------------------------------- and out to C (issue 12, item 1)

#: The example in double prints what the simulator computes, as for the built-in designs (test_c_export.py).
EXAMPLE_TOLERANCE = 1e-9  # m
#: The C step against the CasADi step it is generated from, relative.
STEP_RTOL = 1e-12


@pytest.mark.skipif(not shutil.which("cc") or not shutil.which("make"), reason="no C compiler (cc) or make")
def test_point_mass_exports_to_c_and_runs_its_scenario(puck, tmp_path):
    """The generic export takes the fourth plant: strict C99 without a warning, its example prints the
    simulator's errors, and its step computes what the CasADi step computes, outliers and NaN included."""
    from export_helpers import build_example, compile_strict, relative_agreement, step_points, summary_of

    from flatdesign.export.c_export import export_c
    from flatdesign.export.c_runtime import FD_BAD_INPUT, FD_SATURATED, CController
    from flatdesign.simulation.simulator import simulate
    out = tmp_path / "ctrl"
    export_c(puck, out)  # certified and feasible: no override needed
    header = (out / "flatdesign_controller.h").read_text()
    assert 'plant "point_mass"' in header and "UNCERTIFIED" not in header
    assert re.search(r"#define FD_PROLONGATION_STATES 0\b", header) and re.search(r"#define FD_ACTUATORS +2\b", header)
    compile_strict("cc", out, tmp_path)
    py = simulate(puck)
    run = subprocess.run([str(build_example(out, tmp_path))], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    summary = summary_of(run.stdout)
    assert summary["samples"] == py.t.size == puck.n_samples
    assert abs(summary["final_error"] - py.error_norm[-1]) <= EXAMPLE_TOLERANCE
    assert abs(summary["max_error"] - py.error_norm.max()) <= EXAMPLE_TOLERANCE
    assert summary["saturated"] == py.flags[:, 0].sum() > 0 and summary["singular"] == 0
    # the C step from states around (and far off) the closed loop, against the CasADi step
    cfg = puck.controller_config()
    ctrl = CController(out)
    v, x, ref, dist = step_points(puck, py, np.random.default_rng(12), 400)
    x[:3, 2] = [np.nan, np.inf, -np.inf]  # a velocity that is not a number
    v_next, act, codes = ctrl.step_many(v, x, ref, dist)
    py_v, py_act, py_flags, _, py_valid = (np.array(r).T for r in cfg.step_function.map(v.shape[0])(
        v.T, x.T, ref.T, dist.T))
    valid = py_valid[:, 0] > 0.5
    assert relative_agreement(v_next, py_v) <= STEP_RTOL  # rejected rows too: an outlier moves the counter
    assert relative_agreement(act[valid], py_act[valid]) <= STEP_RTOL
    assert np.array_equal(codes, np.where(valid, py_flags[:, 0] * FD_SATURATED, FD_BAD_INPUT))
    assert {FD_BAD_INPUT, 0, FD_SATURATED} <= set(codes.tolist()) and np.all(act[~valid] == 0.0)
    assert np.any(py_flags[:, 2] > 0.5)  # outliers among the rejected rows
    assert np.array_equal(v_next[:3], v[:3])  # a rejected call keeps its state
