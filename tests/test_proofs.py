"""The three symbolic proofs: proved for every built-in plant, refuted for wrong ones, never "true" by default."""

import dataclasses

import pytest
import sympy as sp

from flatdesign import registry
from flatdesign.plants import car, ddwmr, ddwmr_dynamic
from flatdesign.plants.ddwmr import article
from flatdesign.report.derivation import verified_proofs
from flatdesign.symbolic import identities, proofs
from flatdesign.symbolic.derivation import derive_model
from flatdesign.symbolic.plant import jet_symbol

PROOFS = ("condition1", "condition2", "flat_output_roundtrip")
#: A refuting point is far from rounding: its relative gap is many orders above proofs.REFUTE_RTOL.
CLEAR_GAP = 1e-3


def verified(name):
    """verify() of a built-in plant, once per process and shared with `derive` (the proofs take seconds)."""
    return verified_proofs(derive_model(registry.get(name)))


def _replace_charts(D, change):
    return dataclasses.replace(D, charts=tuple(change(c) for c in D.charts))


def _assert_refuted(proof, check_contains):
    assert proof.status == proofs.REFUTED and not proof.holds, proof
    example = proof.counterexample
    assert check_contains in example["check"], example
    assert float(example["relative_gap"]) > CLEAR_GAP
    assert "point" in example  # a concrete point of the chart's domain (empty when the gap is constant)
    assert proof.to_dict()["counterexample"] == example


@pytest.mark.parametrize("plant", registry.BUILTIN_PLANTS)
def test_proofs_hold_for_every_builtin_plant(plant):
    results = verified(plant)
    declared = registry.get(plant).plant.held_flow is not None
    assert tuple(results) == PROOFS + (("held_input_flow",) if declared else ())
    for name, result in results.items():
        assert result.holds and result.status == proofs.PROVED, (name, result.counterexample, result.details)
        assert result.counterexample is None
        if name not in PROOFS:
            continue
        charts = [v for k, v in result.details.items() if k.startswith("chart_")]
        assert len(charts) == len(registry.get(plant).plant.charts)
        for value in charts:
            assert value is True or all(value.values())


@pytest.mark.parametrize("plant", ["ddwmr", "car"])
def test_roundtrip_checks_the_actuators_both_ways(plant):
    details = verified(plant)["flat_output_roundtrip"].details
    for chart in ("forward", "reverse"):
        assert details[f"chart_{chart}"]["model_b"] is True
        assert details[f"chart_{chart}"]["actuator_roundtrip"] is True


def test_condition1_reports_determinant_and_singular_set(ddwmr_derivation):
    p = proofs.condition1(ddwmr_derivation)
    assert str(p.details["jacobian_determinant"]) == "1/u"
    assert p.details["vanishes_where"] == "u = 0"


def test_condition2_fails_for_article_tangential_acceleration_in_reverse(ddwmr_derivation):
    """Plugging the article's a_t = T(pi(theta,u), a) (eq. 29) in breaks p'' = a for u < 0."""
    D = ddwmr_derivation
    ax, ay = D.command
    th, u = ddwmr.theta, ddwmr.u
    article_at = (u * sp.cos(th) * ax + u * sp.sin(th) * ay) / sp.Abs(u)
    bad = proofs.condition2(
        dataclasses.replace(D, feedback={ddwmr.a_t: article_at, ddwmr.omega: D.feedback[ddwmr.omega]}))
    assert not bad.holds
    assert bad.details["chart_forward"] is True
    assert bad.details["chart_reverse"] is False
    _assert_refuted(bad, "chart reverse")


def test_condition1_fails_for_a_non_invertible_feedback(ddwmr_derivation):
    D = ddwmr_derivation
    ax, _ = D.command
    broken = dataclasses.replace(D, feedback={ddwmr.a_t: ax, ddwmr.omega: ax / ddwmr.u})
    result = proofs.condition1(broken)
    assert not result.holds
    _assert_refuted(result, "chart forward")


def test_roundtrip_fails_for_a_wrong_chart(ddwmr_derivation):
    def turn(chart):
        return dataclasses.replace(chart, state={**chart.state, ddwmr.theta: chart.state[ddwmr.theta] + sp.pi / 2})
    result = proofs.flat_output_roundtrip(_replace_charts(ddwmr_derivation, turn))
    assert not result.holds
    _assert_refuted(result, "chart forward")


# ----------------------------------------------------------------- the car: intervals and refutations

def test_car_roundtrip_needs_the_steering_interval():
    """Without |delta| < pi/2, atan(L tan(delta) / L) = delta is false: refuted, with a delta beyond pi/2."""
    D = car.derivation()
    result = proofs.flat_output_roundtrip(_replace_charts(D, lambda c: dataclasses.replace(c, intervals={})))
    _assert_refuted(result, "actuator inputs from the flat output of a model B trajectory, delta")
    assert abs(float(result.counterexample["point"]["delta"])) > float(sp.pi / 2)


def test_car_roundtrip_refutes_a_too_wide_steering_interval():
    D = car.derivation()
    wide = _replace_charts(D, lambda c: dataclasses.replace(c, intervals={car.delta: (-sp.pi, sp.pi)}))
    result = proofs.flat_output_roundtrip(wide)
    _assert_refuted(result, ", delta")
    assert abs(float(result.counterexample["domain_point"]["delta"])) > float(sp.pi / 2)


def test_car_roundtrip_refutes_a_wrong_steering_inverse():
    """delta = atan(2 L kappa) steers twice too hard: model B leaves the trajectory."""
    D = car.derivation()

    def doubled(chart):
        kappa = chart.plant_inputs[car.kappa]
        return dataclasses.replace(chart, actuators={**chart.actuators, car.delta: sp.atan(2 * car.L * kappa)})
    result = proofs.flat_output_roundtrip(_replace_charts(D, doubled))
    _assert_refuted(result, "model B driven by the rebuilt actuator inputs, theta'")


def test_car_roundtrip_refutes_a_wrong_heading_branch():
    D = car.derivation()

    def flipped(chart):
        pxd, pyd = jet_symbol(car.p_x, 1), jet_symbol(car.p_y, 1)
        heading = sp.atan2(-pyd, -pxd) if chart.name == "forward" else sp.atan2(pyd, pxd)
        return dataclasses.replace(chart, state={**chart.state, car.theta: heading})
    result = proofs.flat_output_roundtrip(_replace_charts(D, flipped))
    _assert_refuted(result, "chart forward: Phi(X(xi)) = xi")


def test_car_wrong_chart_sign_is_refuted():
    D = car.derivation()
    result = proofs.flat_output_roundtrip(
        _replace_charts(D, lambda c: dataclasses.replace(c, signs={car.u: -c.signs[car.u]})))
    _assert_refuted(result, "X(Phi(x)) = x")


def test_a_true_identity_sympy_cannot_reduce_is_not_proved():
    """delta in (0, pi/2) is a correct, narrower chart: atan(tan(pi/4 + atan(t)/2)) = pi/4 + atan(t)/2 holds,
    but SymPy cannot reduce it. That is "not proved", with no counterexample, never "refuted"."""
    D = car.derivation()
    narrow = _replace_charts(D, lambda c: dataclasses.replace(c, intervals={car.delta: (0, sp.pi / 2)}))
    result = proofs.flat_output_roundtrip(narrow)
    assert result.status == proofs.NOT_PROVED and not result.holds
    assert result.counterexample is None


def test_a_simplifier_that_gives_up_leaves_everything_not_proved(monkeypatch):
    """Every identity of the car's Condition 2 is true: a simplifier that gives up must not make one "refuted"."""
    monkeypatch.setattr(identities, "proving_strategy",
                        lambda lhs, rhs: "as written" if sp.sympify(lhs) - sp.sympify(rhs) == 0 else None)
    result = proofs.condition2(car.derivation())
    assert result.status == proofs.NOT_PROVED and not result.holds and result.counterexample is None
    assert not any(result.details.values())


# ----------------------------------------------------------------- the dynamic DDWMR and the DDWMR's wheels

@pytest.mark.parametrize("module, right, left", [(ddwmr, ddwmr.w_R, ddwmr.w_L),
                                                 (ddwmr_dynamic, ddwmr_dynamic.tau_R, ddwmr_dynamic.tau_L)])
def test_swapped_wheels_are_refuted(module, right, left):
    D = module.derivation()

    def swap(chart):
        return dataclasses.replace(chart, actuators={right: chart.actuators[left], left: chart.actuators[right]})
    result = proofs.flat_output_roundtrip(_replace_charts(D, swap))
    _assert_refuted(result, "model B")


def test_dynamic_model_wrong_force_map_is_refuted():
    D = ddwmr_dynamic.derivation()
    f = ddwmr_dynamic.f
    result = proofs.flat_output_roundtrip(
        _replace_charts(D, lambda c: dataclasses.replace(c, state={**c.state, f: 2 * c.state[f]})))
    _assert_refuted(result, "chart forward")


# ----------------------------------------------------------------- the decision procedure itself

def test_decide_three_outcomes():
    x = sp.Symbol("x", real=True)
    t = sp.Symbol("t", real=True)
    assert proofs.decide(sp.sin(x) ** 2 + sp.cos(x) ** 2, 1).status == proofs.PROVED
    refuted = proofs.decide(sp.sin(x) ** 2, 1)
    assert refuted.status == proofs.REFUTED and "x" in refuted.counterexample["point"]
    # true for every real t, beyond SymPy's simplification
    half = sp.pi / 4 + sp.atan(t) / 2
    assert proofs.decide(sp.atan(sp.tan(half)), half).status == proofs.NOT_PROVED


def test_refutation_needs_a_clear_gap():
    """A difference at the 1e-30 level is beyond doubles but not a clear failure: not refuted."""
    x = sp.Symbol("x", positive=True)
    tiny = sp.Rational(1, 10**30)
    assert proofs.find_counterexample(sp.log(sp.exp(x) * (1 + tiny)), x) is None
    assert proofs.find_counterexample(sp.log(sp.exp(x) * (1 + sp.Rational(1, 1000))), x) is not None


def test_counterexamples_respect_assumptions():
    """sqrt(x^2 + 2x + 1) = x + 1 holds for x > -1 only: positive symbols are sampled positive."""
    pos = sp.Symbol("x", positive=True)
    real = sp.Symbol("y", real=True)
    assert proofs.find_counterexample(sp.sqrt(pos**2 + 2 * pos + 1), pos + 1) is None
    assert proofs.find_counterexample(sp.sqrt(real**2 + 2 * real + 1), real + 1) is not None


@pytest.mark.parametrize("bounds, inside", [
    ((0, sp.oo), lambda v: v > 0),
    ((-sp.oo, 0), lambda v: v < 0),
    ((2, sp.oo), lambda v: v > 2),
    ((-sp.oo, -1), lambda v: v < -1),
    ((-sp.pi / 2, sp.pi / 2), lambda v: abs(v) < float(sp.pi / 2)),
    ((1, 3), lambda v: 1 < v < 3),
])
def test_interval_substitution_maps_onto_the_interval(bounds, inside):
    s = sp.Symbol("s", real=True)
    expr = proofs.interval_substitution(s, bounds)
    (free,) = expr.free_symbols
    values = (0.001, 0.7, 50.0) if free.is_positive else (-1e3, -0.5, 0.0, 0.5, 1e3)
    for value in values:
        assert inside(float(expr.subs(free, value)))


def test_steering_interval_becomes_atan():
    delta = car.delta
    t = proofs.interval_substitution(delta, car.STEERING)
    assert t == sp.atan(sp.Symbol("delta_t", real=True))
    assert sp.tan(t) == sp.Symbol("delta_t", real=True)  # what lets SymPy prove the car's round trip


def test_proof_status_is_consistent():
    with pytest.raises(ValueError, match="contradicts"):
        proofs.Proof("p", True, "s", status=proofs.REFUTED)
    with pytest.raises(ValueError, match="status"):
        proofs.Proof("p", False, "s", status="maybe")
    assert proofs.Proof("p", False, "s").status == proofs.NOT_PROVED
    d = proofs.Proof("p", True, "s").to_dict()
    assert d["status"] == "proved" and d["counterexample"] is None and d["holds"] is True


def test_is_identically_zero_is_not_fooled():
    x = sp.Symbol("x", real=True)
    assert proofs.is_identically_zero(sp.sin(x) ** 2 + sp.cos(x) ** 2 - 1)
    assert not proofs.is_identically_zero(sp.sin(x) ** 2 - 1)


def test_article_checks_name_the_slips(ddwmr_derivation):
    checks = {c.name: c for c in article.checks(ddwmr_derivation)}
    at = checks["tangential_acceleration"]
    assert at.holds_on == ("forward",) and at.fails_on == ("reverse",)
    assert checks["angular_velocity"].fails_on == ()
    assert "right wheel" in checks["wheel_labels"].note
    assert checks["open_loop_solution"].fails_on == ("all",)


def test_is_identically_zero_refuses_text():
    from flatdesign.errors import PlantTypeError
    with pytest.raises(PlantTypeError, match="string"):
        proofs.is_identically_zero("__import__('os')")


# --------------------------------------------------------------------------- held-input flow

def _with_flow(module, flow):
    from flatdesign.symbolic.derivation import derive
    from flatdesign.symbolic.plant import HeldInputFlow
    return derive(dataclasses.replace(module.plant(), held_flow=HeldInputFlow(module.h, flow)), module.COMMAND_NAMES)


@pytest.mark.parametrize("plant", ["ddwmr", "car"])
def test_held_input_flow_is_proved_for_the_arc_plants(plant):
    result = proofs.held_input_flow(derive_model(registry.get(plant)))
    assert result.holds, (result.details, result.counterexample)
    assert all(result.details.values())


def test_held_input_flow_without_a_declared_flow_is_not_proved():
    result = proofs.held_input_flow(derive_model(registry.get("ddwmr_dynamic")))
    assert result.status == proofs.NOT_PROVED and not result.holds and result.details == {"declared": False}


def test_held_input_flow_refutes_a_chord_along_the_old_heading():
    m = ddwmr
    chord = m.v * m.h * sp.sinc(m.omega * m.h / 2)
    wrong = (m.p_x + chord * sp.cos(m.theta), m.p_y + chord * sp.sin(m.theta + m.omega * m.h / 2), m.theta + m.omega * m.h)
    _assert_refuted(proofs.held_input_flow(_with_flow(m, wrong)), "d/dh flow of p_x")


def test_held_input_flow_refutes_a_flow_that_does_not_start_at_the_state():
    m = ddwmr
    flow = list(ddwmr.plant().held_flow.state)
    flow[2] = flow[2] + m.h**2 + 1e-2
    _assert_refuted(proofs.held_input_flow(_with_flow(m, flow)), "flow of theta at h = 0")


def test_held_input_flow_refutes_a_quotient_undefined_at_zero_turn_rate():
    # sin(a) / a solves the dynamics wherever a != 0, but the simulator would evaluate 0 / 0 driving straight.
    m = ddwmr
    quotient = (m.p_x + m.v * (sp.sin(m.theta + m.omega * m.h) - sp.sin(m.theta)) / m.omega,
                m.p_y - m.v * (sp.cos(m.theta + m.omega * m.h) - sp.cos(m.theta)) / m.omega, m.theta + m.omega * m.h)
    result = proofs.held_input_flow(_with_flow(m, quotient))
    assert result.status == proofs.REFUTED and result.details["solves_dynamics"] is True
    assert result.counterexample["check"] == "flow of p_x at omega = 0"


def test_held_input_flow_refutes_a_quotient_guarded_by_a_piecewise():
    # Finite at omega = 0 as written, but next to it (w_R = w_L (1 + 1e-12)) the quotient cancels to
    # 3e-6 m per 10 ms sample, where the sinc arc is exact: it was proved and simulated before.
    m = ddwmr
    line = (m.p_x + m.v * m.h * sp.cos(m.theta), m.p_y + m.v * m.h * sp.sin(m.theta), m.theta)
    quotient = (m.p_x + m.v * (sp.sin(m.theta + m.omega * m.h) - sp.sin(m.theta)) / m.omega,
                m.p_y - m.v * (sp.cos(m.theta + m.omega * m.h) - sp.cos(m.theta)) / m.omega, m.theta + m.omega * m.h)
    guarded = [sp.Piecewise((s, sp.Eq(m.omega, 0)), (q, True)) for s, q in zip(line, quotient)]
    result = proofs.held_input_flow(_with_flow(m, guarded))
    assert result.status == proofs.REFUTED and result.details["zero_inputs"] is False
    assert result.counterexample["check"] == "flow of p_x at omega = 0"
    assert result.counterexample["lhs"] == "a quotient by omega"


def _dragged_mass(flow):
    """A mass whose actuator model reads the state: the force is the thrust less a drag, F = T - c v."""
    from flatdesign.symbolic.derivation import derive
    from flatdesign.symbolic.plant import Actuators, FlatChart, FlatPlant, HeldInputFlow
    p, v, F, T = sp.symbols("p v F T", real=True)
    m, c, h = sp.symbols("m c h", positive=True)
    flow = flow(p, v, F, m, c, h)
    return derive(FlatPlant(name="dragged", state=(p, v), inputs=(F,), dynamics=(v, F / m), flat_output=(p,),
                            parameters=(m, c), charts=(FlatChart("all", signs={}, state={v: jet_symbol(p, 1)}),),
                            actuators=Actuators(inputs=(T,), plant_inputs={F: T - c * v}),
                            held_flow=HeldInputFlow(h, flow)))


def test_held_input_flow_holds_the_actuators_where_the_actuator_model_reads_the_state():
    # The flow with F held solves x' = f(x, F), but the simulator holds T, and F = T - c v does not stay put:
    # that flow was proved and simulated before (v(1) = 2.0 for 1.63 at p = 0, v = 1, T = 2, m = c = 1).
    held_force = _dragged_mass(lambda p, v, F, m, c, h: (p + v * h + F * h**2 / (2 * m), v + F * h / m))
    result = proofs.held_input_flow(held_force)
    assert result.status == proofs.REFUTED and result.counterexample["check"] == "d/dh flow of v = v' (actuators held)"
    # the flow with the thrust held (F its value at the start) is proved
    def held_thrust(p, v, F, m, c, h):
        decay = 1 - sp.exp(-c * h / m)
        return p + v * h + F / c * (h - m / c * decay), v + F / c * decay

    assert proofs.held_input_flow(_dragged_mass(held_thrust)).status == proofs.PROVED
