"""A fourth plant is one file: tests/plants/point_mass.py derives, proves and goes through `derive`."""

import dataclasses
import json

import pytest
import sympy as sp

from flatdesign import plants
from flatdesign.cli import main
from flatdesign.symbolic import proofs
from flatdesign.symbolic.proofs import is_identically_zero
from plants import point_mass
from plants.point_mass import MODEL


@pytest.fixture
def registered():
    plants.register(MODEL)
    yield MODEL
    plants._REGISTERED.pop(MODEL.name, None)


def test_point_mass_derives_without_prolongation():
    D = MODEL.derivation()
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
    for name, proof in proofs.verify(MODEL.derivation()).items():
        assert proof.status == proofs.PROVED, (name, proof.counterexample)


def test_point_mass_wrong_chart_is_refuted():
    D = MODEL.derivation()
    chart = D.charts[0]
    wrong = dataclasses.replace(chart, state={**chart.state, point_mass.v_x: -chart.state[point_mass.v_x]})
    result = proofs.flat_output_roundtrip(dataclasses.replace(D, charts=(wrong,)))
    assert result.status == proofs.REFUTED and "chart everywhere" in result.counterexample["check"]


def test_register_and_derive_from_the_cli(registered, capsys):
    assert plants.get("point_mass") is registered
    assert "point_mass" in plants.names()
    assert main(["derive", "--plant", "point_mass", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plant"] == "point_mass" and all(out["verified"].values())
    assert out["flat_maps"]["everywhere"]["domain"] == "everywhere"
    assert out["singular_where"] == [] and "no guard" in out["singularity_guard"]
    assert out["actuator_limits"] == {"F_x": "F_max", "F_y": "F_max"}


def test_a_builtin_name_cannot_be_taken():
    with pytest.raises(ValueError, match="built-in plant"):
        plants.register(dataclasses.replace(MODEL, name="car"))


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
        assert plants.get("point_mass") is model
        assert all(p.holds for p in proofs.verify(model.derivation()).values())
    finally:
        plants._REGISTERED.pop("point_mass", None)
