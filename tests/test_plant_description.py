"""Malformed plant descriptions get a clear flatdesign error naming what is wrong."""

import pytest
import sympy as sp

from flatdesign.plants import ddwmr
from flatdesign.symbolic.derivation import derive
from flatdesign.errors import PlantDescriptionError, PlantTypeError
from flatdesign.symbolic.plant import FlatChart, FlatPlant, Prolongation

x, y, th = sp.symbols("x y theta", real=True)
v, om, u, a = sp.symbols("v omega u a", real=True)


def unicycle(**overrides):
    fields = dict(name="uni", state=(x, y, th), inputs=(v, om),
                  dynamics=(v * sp.cos(th), v * sp.sin(th), om), flat_output=(x, y),
                  prolongations=(Prolongation(v, u, a),))
    fields.update(overrides)
    return FlatPlant(**fields)


@pytest.mark.parametrize("overrides, error, match", [
    (dict(dynamics=(v * sp.cos(th), om)), PlantDescriptionError, "expected 3 expressions"),
    (dict(state=(x, y, "theta")), PlantDescriptionError, "expected SymPy symbols only"),
    (dict(state=(x, y, th + 1)), PlantDescriptionError, "expected SymPy symbols only"),
    (dict(state=42), PlantTypeError, "expected a sequence"),
    (dict(flat_output=(x, v)), PlantDescriptionError, "depends on inputs"),
    (dict(flat_output=(x, sp.Integer(3))), PlantDescriptionError, "not a function of the state"),
    (dict(flat_output=(x,)), PlantDescriptionError, "as many components as inputs"),
    (dict(dynamics=("v*cos(theta)", v, om)), PlantTypeError, "the string"),
    (dict(dynamics=(v * sp.cos(th) * sp.Symbol("k"), v, om)), PlantDescriptionError, "neither states"),
    (dict(inputs=(v, x)), PlantDescriptionError, "share symbols"),
    (dict(state=(x, x, th)), PlantDescriptionError, "distinct"),
    (dict(prolongations=(Prolongation(th, u, a),)), PlantDescriptionError, "not an input"),
    (dict(prolongations=("v",)), PlantTypeError, "expected a Prolongation"),
    (dict(angles=(v,)), PlantDescriptionError, "not a state"),
    (dict(charts=(FlatChart("c", signs={sp.Symbol("q"): 1}, state={}),)), PlantDescriptionError, "not states"),
])
def test_malformed_descriptions(overrides, error, match):
    with pytest.raises(error, match=match):
        unicycle(**overrides)


def test_errors_are_value_or_type_errors():
    assert issubclass(PlantDescriptionError, ValueError)
    assert issubclass(PlantTypeError, TypeError)


def test_unprolonged_unicycle_is_rejected_by_the_pipeline():
    # Without the prolongation the speed enters p' directly: M is singular everywhere.
    with pytest.raises(PlantDescriptionError, match="singular everywhere|relative degrees"):
        derive(unicycle(prolongations=()))


def test_chart_must_cover_every_state():
    plant = unicycle(charts=(FlatChart("partial", signs={u: 1}, state={u: sp.Symbol("p")}),))
    with pytest.raises(PlantDescriptionError, match="no expression for state theta"):
        derive(plant)


def test_bad_prolongation_fields():
    with pytest.raises(PlantDescriptionError, match="distinct"):
        Prolongation(v, v, a)
    with pytest.raises(PlantTypeError, match="SymPy symbol"):
        Prolongation("v", u, a)


def test_ddwmr_description_is_valid():
    plant = ddwmr.plant()
    assert plant.flat_output == (ddwmr.p_x, ddwmr.p_y)
    assert [c.name for c in plant.charts] == ["forward", "reverse"]


def test_chart_strings_are_never_sympified():
    # A string would be parsed (and run) by SymPy's .subs; it must be refused up front.
    with pytest.raises(PlantTypeError, match="the string"):
        FlatChart("c", signs={u: 1}, state={u: "__import__('os').system('echo PWNED')"})
    with pytest.raises(PlantTypeError, match="expected a mapping"):
        FlatChart("c", signs=[1], state={})


def test_bridge_refuses_strings():
    from flatdesign.symbolic.casadi_bridge import sympy_to_casadi
    with pytest.raises(PlantTypeError, match="string"):
        sympy_to_casadi("x + 1", {})
