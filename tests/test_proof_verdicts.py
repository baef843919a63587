"""The prover names what it could not prove, tries more than one strategy, and the export acts on it.

Three variants of the point mass of tests/plants/ differ only in how a chart writes ``v_x`` from
the flat output's derivative ``d = p_x'``:

* ``radicand``: ``sqrt(d**4 + 2 d**2 + 1) - d**2 - 1 + d``, right (the root is ``d**2 + 1``) but out
  of reach of simplifying the difference alone: proved by factoring the radicand;
* ``half_angle``: ``2 tan(u) / (1 - tan(u)**2)`` with ``u = atan(d) / 2``, right (``tan(2u)``) and
  beyond every strategy: not proved, the identity named;
* ``wrong``: ``2 d``: refuted, the identity named.
"""

import dataclasses
import json

import pytest
import sympy as sp
from plants import point_mass as pm

from flatdesign import registry
from flatdesign.cli import main
from flatdesign.errors import ExportError
from flatdesign.export.c_export import export_c
from flatdesign.symbolic import proofs
from flatdesign.symbolic.derivation import derive, derive_model
from flatdesign.symbolic.plant import PlantModel

D1 = pm.jet_symbol(pm.p_x, 1)
U = sp.atan(D1) / 2
CHARTS = {"radicand": sp.sqrt(D1**4 + 2 * D1**2 + 1) - D1**2 - 1 + D1,
          "half_angle": 2 * sp.tan(U) / (1 - sp.tan(U) ** 2),
          "wrong": 2 * D1}


def _plant(kind):
    base = pm.plant()
    chart = base.charts[0]
    return dataclasses.replace(base, name=f"puck_{kind}",
                               charts=(dataclasses.replace(chart, state={**chart.state, pm.v_x: CHARTS[kind]}),))


@pytest.fixture(scope="module")
def roundtrip():
    return {kind: proofs.flat_output_roundtrip(derive(_plant(kind))) for kind in CHARTS}


def test_a_right_chart_that_needs_its_radicand_factored_is_proved(roundtrip):
    assert roundtrip["radicand"].status == proofs.PROVED and roundtrip["radicand"].unproved is None
    lhs = D1 * sp.sqrt(D1**4 + 2 * D1**2 + 1)
    assert proofs.proving_strategy(lhs, D1**3 + D1) == "radicands factored"


def test_an_injective_function_is_stripped_from_both_sides():
    x = sp.Symbol("x", real=True)
    # atan(a) = atan(b) exactly where a = b: -atan((1 - x^2) / (x - 1)) = atan(x + 1)
    assert proofs.proving_strategy(-sp.atan((1 - x**2) / (x - 1)), sp.atan(x + 1)) == "injective function stripped"
    assert proofs.proving_strategy(sp.asinh(x * (x + 1)), sp.asinh(x**2 + x)) in ("as written", "normal form",
                                                                                 "injective function stripped")
    # not a proof of a false identity: the arguments differ
    assert proofs.proving_strategy(sp.atan(x + 1), sp.atan(x)) is None
    assert proofs.decide(sp.atan(x + 1), sp.atan(x)).status == proofs.REFUTED


def test_a_root_of_sines_and_cosines_is_proved_trigonometry_first():
    """A trailer's flat map: (v^2 sin^2 + v^2 cos^2)^(3/2) is v^3 once the trigonometry is simplified first."""
    v, t = sp.Symbol("v", positive=True), sp.Symbol("t", real=True)
    lhs = v**3 / (v**2 * sp.sin(t) ** 2 + v**2 * sp.cos(t) ** 2) ** sp.Rational(3, 2)
    assert proofs.proving_strategy(lhs, 1) is not None
    from flatdesign.symbolic.identities import _trigonometry_first
    assert _trigonometry_first(lhs, 1) and not _trigonometry_first(lhs, 2)


def test_an_unproved_identity_is_named_with_its_chart_check_and_component(roundtrip):
    proof = roundtrip["half_angle"]
    assert proof.status == proofs.NOT_PROVED and proof.counterexample is None
    assert proof.unproved["check"].startswith("chart everywhere: ")
    assert "tan(atan(" in proof.unproved["lhs"] and proof.unproved["rhs"]
    assert proof.to_dict()["unproved"] == proof.unproved


def test_a_wrong_chart_is_refuted_naming_the_failing_identity(roundtrip):
    proof = roundtrip["wrong"]
    assert proof.status == proofs.REFUTED and proof.unproved is None
    assert proof.counterexample["check"] == "chart everywhere: Phi(X(xi)) = xi, component p_x_d1"


@pytest.fixture(scope="module")
def unproved_model():
    model = registry.register(dataclasses.replace(pm.MODEL, name="puck_half_angle",
                                                  flat_plant=lambda: _plant("half_angle")))
    yield model
    registry.unregister(model.name)


def test_derive_prints_and_json_names_the_unproved_identity(unproved_model, capsys):
    assert isinstance(unproved_model, PlantModel)
    assert main(["derive", "--plant", unproved_model.name]) == 1  # a proof that does not hold fails the command
    text = capsys.readouterr().out
    assert "[NOT PROVED] flat_output_roundtrip" in text
    assert "    not proved (chart everywhere: " in text
    assert main(["derive", "--plant", unproved_model.name, "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["proofs"]["flat_output_roundtrip"]["unproved"]["check"].startswith("chart everywhere: ")


def test_an_unproved_plant_is_exported_only_when_allowed_and_says_so(unproved_model, tmp_path):
    from flatdesign.simulation.design import design_from_dict
    design = design_from_dict({"name": "half", "duration": 20.0,
                               "plant": {"model": unproved_model.name, "mass": 0.5, "drag": 0.1, "force_max": 0.5},
                               "reference": {"type": "circle", "radius": 1.0, "speed": 0.3},
                               "controller": {"type": "poles", "pole": 2.0, "sample_time": 0.01},
                               "initial": {"position": [1.3, -0.2]}})
    assert not proofs.verified(derive_model(unproved_model))["flat_output_roundtrip"].holds
    with pytest.raises(ExportError, match=r"^design 'half': the plant's proof flat_output_roundtrip not proved "
                                          r"\(chart everywhere: .*\(export it anyway with --allow-unproved\)$"):
        export_c(design, tmp_path / "refused")
    assert not (tmp_path / "refused").exists()
    export_c(design, tmp_path / "c", allow_unproved=True)
    header = (tmp_path / "c" / "flatdesign_controller.h").read_text()
    assert "UNCERTIFIED" in header and " *   flat_output_roundtrip: not proved (chart everywhere: " in header
    assert " *   condition1: proved\n" in header
    manifest = json.loads((tmp_path / "c" / "flatdesign_export.json").read_text())
    assert manifest["certified"] is False and manifest["allow_unproved"] is True
    assert manifest["proofs"]["flat_output_roundtrip"]["failing_identity"]["check"].startswith("chart everywhere")
    assert manifest["proofs"]["condition1"] == {**manifest["proofs"]["condition1"], "status": "proved",
                                                "failing_identity": None}
