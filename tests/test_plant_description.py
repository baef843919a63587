"""Malformed plant descriptions get a clear flatdesign error naming what is wrong."""

import dataclasses

import pytest
import sympy as sp

from flatdesign.errors import PlantDescriptionError, PlantTypeError
from flatdesign.plants import ddwmr
from flatdesign.symbolic.derivation import derive
from flatdesign.symbolic.plant import (
    Actuators,
    FlatChart,
    FlatPlant,
    HeldInputFlow,
    InitialValue,
    PlantModel,
    PlantParameter,
    Prolongation,
    SingularityGuard,
)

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


def test_a_decoupling_matrix_of_deficient_rank_asks_for_an_input_transformation():
    """Both outputs move with the same input: the degrees add up, but M has rank 1 everywhere."""
    p_x, p_y, u1, u2 = sp.symbols("p_x p_y u1 u2", real=True)
    plant = FlatPlant(name="twins", state=(p_x, p_y), inputs=(u1, u2), dynamics=(u1, u1 + 0 * u2),
                      flat_output=(p_x, p_y), parameters=(),
                      charts=(FlatChart("all", signs={}, state={}),))
    with pytest.raises(PlantDescriptionError, match=r"^decoupling matrix: expected full rank 2, got rank 1 "
                                                    r"everywhere .*depend on the inputs u1 only through 1 "
                                                    r"combination\(s\)\): an input transformation \(Actuators\) "
                                                    r"or another prolongation is needed$"):
        derive(plant)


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


# ----------------------------------------------------------------- limits, saturation, guard, intervals

w1, w2 = sp.symbols("w_1 w_2", real=True)
rad, lim = sp.symbols("rad lim", positive=True)
k_real = sp.Symbol("k", real=True)
ACTUATORS = Actuators(inputs=(w1, w2), plant_inputs={v: rad * (w1 + w2), om: rad * (w1 - w2)})


def actuated(**overrides):
    fields = dict(parameters=(rad, lim, k_real), actuators=ACTUATORS)
    fields.update(overrides)
    return unicycle(**fields)


@pytest.mark.parametrize("overrides, error, match", [
    (dict(actuator_limits=[lim]), PlantTypeError, "actuator_limits: expected a mapping"),
    (dict(actuator_limits={v: lim, om: lim}), PlantDescriptionError, "v is not an actuator input"),
    (dict(actuator_limits={w1: lim}), PlantDescriptionError, "a limit for every actuator input"),
    (dict(actuator_limits={w1: lim, w2: x}), PlantDescriptionError, "not parameters"),
    (dict(actuator_limits={w1: lim, w2: -lim}), PlantDescriptionError, "positive expression"),
    (dict(actuator_limits={w1: lim, w2: k_real}), PlantDescriptionError, "positive expression"),
    (dict(actuator_limits={w1: lim, w2: "lim"}), PlantTypeError, "the string"),
    (dict(saturation="squash"), PlantDescriptionError, "saturation: expected one of"),
    (dict(guard=u), PlantTypeError, "expected a SingularityGuard"),
    (dict(guard=SingularityGuard(w1, 0.1)), PlantDescriptionError, "not a state of the prolonged system"),
    (dict(charts=(FlatChart("c", signs={u: 1}, state={}, intervals={sp.Symbol("q"): (0, 1)}),)),
     PlantDescriptionError, "neither states of the prolonged system nor actuator inputs"),
])
def test_malformed_limits_guards_and_intervals(overrides, error, match):
    with pytest.raises(error, match=match):
        actuated(**overrides)


def test_limits_apply_to_plant_inputs_without_an_actuator_model():
    plant = unicycle(parameters=(lim,), actuator_limits={v: lim, om: 2 * lim})
    assert plant.actuator_inputs == (v, om) and plant.actuator_limits[om] == 2 * lim
    with pytest.raises(PlantDescriptionError, match="not an actuator input"):
        unicycle(parameters=(lim,), actuator_limits={u: lim, om: lim})


@pytest.mark.parametrize("bounds, match", [
    ((1, 0), "lo < hi"),
    ((0, 0), "lo < hi"),
    ((0, x), "lo < hi"),
    ((sp.nan, 1), "lo < hi"),
    ((0, sp.I), "lo < hi"),
    ((0,), "expected \\(lo, hi\\)"),
    (3, "expected \\(lo, hi\\)"),
])
def test_malformed_intervals(bounds, match):
    with pytest.raises(PlantDescriptionError, match=match):
        FlatChart("c", signs={}, state={}, intervals={th: bounds})


def test_interval_and_sign_on_one_symbol_is_refused():
    with pytest.raises(PlantDescriptionError, match="both a sign and an interval"):
        FlatChart("c", signs={u: 1}, state={}, intervals={u: (0, 1)})
    with pytest.raises(PlantTypeError, match="intervals: expected a mapping"):
        FlatChart("c", signs={}, state={}, intervals=[(0, 1)])
    with pytest.raises(PlantDescriptionError, match="expected symbols as keys"):
        FlatChart("c", signs={}, state={}, intervals={"u": (0, 1)})


def test_chart_domain_joins_signs_and_intervals():
    chart = FlatChart("c", signs={u: -1}, state={}, intervals={th: (-sp.pi / 2, sp.pi / 2), v: (1, 2.5)})
    assert chart.domain == {u: (-sp.oo, 0), th: (-sp.pi / 2, sp.pi / 2), v: (1, sp.Float(2.5))}


@pytest.mark.parametrize("floor", [0.0, -1.0, float("nan"), float("inf"), True, "0.1"])
def test_guard_floor_must_be_positive_and_finite(floor):
    with pytest.raises(PlantDescriptionError, match="floor: expected a positive finite number"):
        SingularityGuard(u, floor)


def test_guard_must_sit_on_the_singular_set():
    # det M = u for the prolonged unicycle: guarding theta says nothing about where rho is singular.
    charts = (FlatChart("f", signs={u: 1}, state={u: sp.Symbol("s"), th: sp.Symbol("h")}),)
    with pytest.raises(PlantDescriptionError, match="guard.quantity: det M = u vanishes where u = 0"):
        derive(unicycle(guard=SingularityGuard(th, 0.1), charts=()))
    derive(unicycle(guard=SingularityGuard(u, 0.1), charts=charts))


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(key="wheel radius"), PlantTypeError, "expected an identifier"),
    (dict(symbol="r"), PlantTypeError, "expected a SymPy symbol"),
    (dict(plausible=(0.0, 1.0)), PlantDescriptionError, "0 < lo < hi"),
    (dict(plausible=(2.0, 1.0)), PlantDescriptionError, "0 < lo < hi"),
    (dict(plausible=(1.0, float("inf"))), PlantDescriptionError, "0 < lo < hi"),
    (dict(kind="guess"), PlantDescriptionError, "kind: expected one of"),
])
def test_malformed_plant_parameters(kwargs, error, match):
    fields = dict(key="wheel_radius", symbol=rad, unit="m", plausible=(0.01, 1.0), reason="r")
    fields.update(kwargs)
    with pytest.raises(error, match=match):
        PlantParameter(**fields)


def test_malformed_initial_values_and_models():
    with pytest.raises(PlantTypeError, match="expected an identifier"):
        InitialValue("initial pose", (x, y), "m")
    with pytest.raises(PlantDescriptionError, match="SymPy symbols only"):
        InitialValue("pose", (x, "y"), "m")
    param = PlantParameter("limit", lim, "1", (0.1, 1.0), "r", kind="limit")
    good = dict(name="uni", description="d", flat_plant=lambda: unicycle(parameters=(lim,)), parameters=(param,),
                initial=(InitialValue("pose", (x, y, th), "m, m, rad", required=True),))
    assert PlantModel(**good).parameter_keys == ("limit",)
    with pytest.raises(PlantTypeError, match="expected a callable"):
        PlantModel(**{**good, "flat_plant": unicycle()})
    with pytest.raises(PlantTypeError, match="expected PlantParameter items"):
        PlantModel(**{**good, "parameters": (lim,)})
    with pytest.raises(PlantDescriptionError, match="one PlantParameter per FlatPlant parameter"):
        _ = PlantModel(**{**good, "parameters": ()}).plant
    with pytest.raises(PlantDescriptionError, match="are not states of the prolonged system"):
        _ = PlantModel(**{**good, "initial": (InitialValue("speed", (v,), "m/s"),)}).plant
    with pytest.raises(PlantDescriptionError, match="no parameter 'mass'"):
        PlantModel(**good).parameter("mass")


#: What the numeric stages read from each built-in plant (the lead's controller and simulator rely on these).
BUILTIN_INTERFACE = {
    "ddwmr": (("wheel_radius", "track_width", "wheel_speed_max"), ("pose", "speed"), "scale", "u", 0.02),
    "ddwmr_dynamic": (("wheel_radius", "track_width", "mass", "yaw_inertia", "torque_max"),
                      ("pose", "speed", "yaw_rate", "force"), "scale", "v", 0.02),
    "car": (("wheelbase", "steering_max", "speed_max"), ("pose", "speed"), "clip", "u", 0.05),
}


@pytest.mark.parametrize("name", sorted(BUILTIN_INTERFACE))
def test_builtin_models_are_complete(name):
    from flatdesign import registry
    keys, initial, saturation, guarded, floor = BUILTIN_INTERFACE[name]
    model = registry.get(name)
    plant = model.plant
    assert model.name == plant.name == name
    assert model.parameter_keys == keys
    assert tuple(i.key for i in model.initial) == initial
    assert [i.key for i in model.initial if i.required] == ["pose"]
    assert set(plant.actuator_limits) == set(plant.actuator_inputs)
    limit_symbols = set().union(*(e.free_symbols for e in plant.actuator_limits.values()))
    assert {p.symbol for p in model.parameters if p.kind == "limit"} == limit_symbols
    assert plant.saturation == saturation
    assert plant.guard.quantity.name == guarded and plant.guard.floor == floor and plant.guard.unit == "m/s"
    for p in model.parameters:
        assert p.reason and p.unit


def test_car_steering_limit_stays_below_a_right_angle():
    from flatdesign import registry
    model = registry.get("car")
    assert model.parameter("steering_max").plausible[1] < float(sp.pi / 2)
    assert all(c.intervals[sp.Symbol("delta", real=True)] == (-sp.pi / 2, sp.pi / 2) for c in model.plant.charts)


h = sp.Symbol("h", positive=True)
ARC = (x + v * h * sp.cos(th), y + v * h * sp.sin(th), th + om * h)  # shape only; proofs judge the values


@pytest.mark.parametrize("flow, error, match", [
    ("x + v*h", PlantTypeError, "expected a HeldInputFlow"),
    (HeldInputFlow(v, ARC), PlantDescriptionError, "held_flow.step: v is already"),
    # a prolongation symbol as the step: not the plant's input, yet the controller's state
    (HeldInputFlow(u, tuple(e.subs(h, u) for e in ARC)), PlantDescriptionError, "held_flow.step: u is already"),
    (HeldInputFlow(h, ARC[:2]), PlantDescriptionError, r"held_flow.state: expected 3 expressions .*got 2"),
    (HeldInputFlow(h, (ARC[0], ARC[1], th + a * h)), PlantDescriptionError, r"held_flow.state\[2\] uses \['a'\]"),
])
def test_malformed_held_flows(flow, error, match):
    with pytest.raises(error, match=match):
        unicycle(held_flow=flow)


def test_held_flow_fields_are_checked():
    with pytest.raises(PlantTypeError, match="HeldInputFlow.step: expected a SymPy symbol, got"):
        HeldInputFlow("h", ARC)
    with pytest.raises(PlantTypeError, match="HeldInputFlow.state"):
        HeldInputFlow(h, ("x + v*h", y, th))


def test_held_flow_step_is_not_an_actuator_input():
    # The simulator writes v and omega through the wheel speeds into the flow: a step named w_R would be
    # replaced by the wheel speed itself (a wrong step accepted and simulated before).
    m = ddwmr
    flow = tuple(e.subs(m.h, m.w_R) for e in m.plant().held_flow.state)
    with pytest.raises(PlantDescriptionError, match="held_flow.step: w_R is already a state, input, actuator input"):
        dataclasses.replace(m.plant(), held_flow=HeldInputFlow(m.w_R, flow))


@pytest.mark.parametrize("constant", [float("nan"), float("inf"), sp.zoo, -sp.oo])
def test_held_flow_constants_are_finite(constant):
    with pytest.raises(PlantDescriptionError, match=r"HeldInputFlow.state\[1\]: expected a finite expression, got"):
        HeldInputFlow(h, (ARC[0], ARC[1] + constant, ARC[2]))


@pytest.mark.parametrize("field, value", [("state", {x: 1, y: 2, th: 3}), ("state", {x, y, th}),
                                          ("dynamics", {v * sp.cos(th), v * sp.sin(th), om}),
                                          ("inputs", frozenset({v, om}))])
def test_unordered_collections_are_refused(field, value):
    # a dict would give its keys and a set an arbitrary order, silently; order is the meaning here
    with pytest.raises(PlantTypeError, match=rf"FlatPlant.{field}: expected an ordered sequence"):
        unicycle(**{field: value})
