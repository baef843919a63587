"""Symbolic proofs of the article's equivalence conditions for a derivation.

Every check here is an identity proved by SymPy, not a numeric sample:

* **Condition 1** (article eq. 4): for every fixed state on a chart, the
  feedback ``a -> rho(x, a)`` is a diffeomorphism of the input space. We prove
  that ``rho`` is affine in ``a`` (its second derivatives vanish identically),
  that its Jacobian determinant is ``1 / det M(x)``, which is nonzero on the
  chart, and that ``w -> M(x) w + b(x)`` is its two-sided inverse.
* **Condition 2** (article eq. 5): closing the prolonged system with ``rho``
  gives the trivial linear system, ``d/dt Phi(x) = (y', ..., a)`` identically.
* **Flat-output round trip**: on every chart the flat maps invert the flat
  coordinates from both sides, and the state, inputs and actuator inputs
  rebuilt from the flat output of an arbitrary trajectory of the plant (model A)
  reproduce that trajectory, and drive the actuated plant (model B) along it.

Each proof runs once per chart, with the chart's sign assumptions built into
the symbols (``u = +s`` or ``u = -s`` with ``s > 0``), so together they cover
the whole domain ``u != 0``. A proof reports ``holds=False`` when SymPy cannot
reduce the identity to zero; that is "not proved", never silently "true".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from flatdesign.symbolic.derivation import Derivation
from flatdesign.errors import PlantTypeError
from flatdesign.symbolic.plant import jet_symbol


@dataclass(frozen=True)
class Proof:
    """Outcome of one symbolic check."""

    name: str
    holds: bool
    statement: str
    details: dict = field(default_factory=dict)

    def to_dict(self):
        return {"name": self.name, "holds": self.holds, "statement": self.statement,
                "details": {k: str(v) for k, v in self.details.items()}}


def is_identically_zero(expr) -> bool:
    """True when SymPy reduces ``expr`` to exactly zero."""
    if isinstance(expr, str):
        # Never sympify text: that would execute it.
        raise PlantTypeError(f"expr: expected a SymPy expression or a number, got the string {expr!r}")
    expr = sp.sympify(expr)
    if expr == 0:
        return True
    for step in (sp.cancel, sp.simplify, lambda e: sp.simplify(sp.trigsimp(sp.expand_trig(e)))):
        expr = step(expr)
        if expr == 0:
            return True
    return False


def _positive(name):
    return sp.Symbol(f"{name}_abs", positive=True)


def chart_substitution(chart) -> dict:
    """Replace each signed state by ``sign * s`` with ``s > 0``: the chart's domain."""
    return {sym: sign * _positive(sym.name) for sym, sign in chart.signs.items()}


def _angle_difference_vanishes(lhs, rhs) -> bool:
    # Angles live on S^1: compare through cos and sin, never the raw values.
    return (is_identically_zero(sp.cos(lhs) - sp.cos(rhs))
            and is_identically_zero(sp.sin(lhs) - sp.sin(rhs)))


def _same(sym, lhs, rhs, angles) -> bool:
    if sym in angles:
        return _angle_difference_vanishes(lhs, rhs)
    return is_identically_zero(lhs - rhs)


def condition1(D: Derivation) -> Proof:
    x = D.prolonged.state
    w = sp.Matrix(D.prolonged.inputs)
    a = sp.Matrix(D.command)
    rho = sp.Matrix([D.feedback[s] for s in D.prolonged.inputs])
    M, b = D.decoupling_matrix, D.drift
    jac = rho.jacobian(a)
    jac_det = sp.simplify(jac.det())
    inverse = M * w + b
    ok = True
    per_chart = {}
    charts = D.charts or ()
    subs_list = [(c.name, chart_substitution(c)) for c in charts] or [("all", {})]
    for name, subs in subs_list:
        affine = all(is_identically_zero(sp.diff(e, ai, aj).subs(subs)) for e in rho for ai in a for aj in a)
        det_identity = is_identically_zero((jac_det * D.determinant - 1).subs(subs))
        det_nonzero = sp.simplify(D.determinant.subs(subs)).is_zero is False
        left = all(is_identically_zero(e) for e in (rho.subs(dict(zip(a, inverse))) - w).subs(subs))
        right = all(is_identically_zero(e) for e in (M * rho + b - a).subs(subs))
        chart_ok = affine and det_identity and det_nonzero and left and right
        per_chart[name] = chart_ok
        ok &= chart_ok
    zero_set = ", ".join(f"{f} = 0" for f in D.singular_set) or "nowhere"
    return Proof(
        "condition1", bool(ok),
        f"for each fixed state with det M(x) = {D.determinant} != 0, a -> rho(x, a) is an affine "
        f"bijection with smooth inverse w -> M(x) w + b(x); det(d rho / d a) = {jac_det} = 1/det M, "
        f"finite and nonzero there; rho is singular only where {zero_set}",
        {"jacobian_determinant": jac_det, "det_M": D.determinant, "vanishes_where": zero_set,
         **{f"chart_{k}": v for k, v in per_chart.items()}, "states": x})


def condition2(D: Derivation) -> Proof:
    system = D.prolonged
    closed = [f.subs(D.feedback) for f in system.dynamics]
    phi = sp.Matrix(D.flat_coordinates)
    dphi = phi.jacobian(sp.Matrix(system.state)) * sp.Matrix(closed)
    # The trivial linear system: each coordinate's derivative is the next one,
    # the last of each chain is the command.
    expected, k = [], 0
    for r, a in zip(D.relative_degrees, D.command):
        chain = list(D.flat_coordinates[k:k + r])
        expected.extend(chain[1:] + [a])
        k += r
    ok = True
    per_chart = {}
    subs_list = [(c.name, chart_substitution(c)) for c in D.charts] or [("all", {})]
    for name, subs in subs_list:
        chart_ok = all(is_identically_zero((lhs - rhs).subs(subs)) for lhs, rhs in zip(dphi, expected))
        per_chart[name] = chart_ok
        ok &= chart_ok
    return Proof(
        "condition2", bool(ok),
        "closing the prolonged system with rho gives d/dt Phi(x) = (y', ..., a): the flat output's "
        f"highest derivatives {tuple(str(c) for c in D.command)} equal the command identically "
        "(article eq. 5)",
        {f"chart_{k}": v for k, v in per_chart.items()})


def _trajectory_symbols(D: Derivation):
    """Jet of an arbitrary trajectory of the original plant at one instant.

    Returns ``values`` (each prolonged state and input -> the plant quantity it
    stands for: ``u -> v``, ``a_t -> v'``, ...) and ``derivs`` (original input
    -> its derivative symbols, as many as its chain of prolongations needs).
    """
    plant = D.plant
    values, derivs = {}, {}
    for u0 in plant.inputs:
        current, order, ders = u0, 0, []
        for pro in plant.prolongations:
            if pro.input == current:
                values[pro.state] = u0 if order == 0 else ders[order - 1]
                ders.append(sp.Symbol(f"{u0.name}_dot{order + 1}", real=True))
                current, order = pro.derivative, order + 1
        values[current] = u0 if order == 0 else ders[order - 1]
        derivs[u0] = ders
    return values, derivs


def _flat_jet_along_plant(D: Derivation, derivs):
    """The flat output's derivatives along the plant, as functions of its jet."""
    plant = D.plant

    def total(expr):
        out = sum(sp.diff(expr, s) * f for s, f in zip(plant.state, plant.dynamics))
        for u0, ders in derivs.items():
            chain = [u0] + ders
            for lo, hi in zip(chain, chain[1:]):
                out += sp.diff(expr, lo) * hi
        return sp.expand(out)

    jet_values = {}
    for c, r in zip(plant.flat_output, D.relative_degrees):
        expr = c
        for k in range(r + 1):
            jet_values[jet_symbol(c, k)] = expr
            expr = total(expr)
    return jet_values


def flat_output_roundtrip(D: Derivation) -> Proof:
    plant, system = D.plant, D.prolonged
    angles = set(plant.angles)
    phi = dict(zip(D.coordinate_jet, D.flat_coordinates))
    values, derivs = _trajectory_symbols(D)
    jet_values = _flat_jet_along_plant(D, derivs)
    per_chart, ok = {}, True
    for chart in D.charts:
        subs = chart_substitution(chart)
        # the chart's sign on a prolonged state is the sign of the plant quantity it carries
        plant_subs = {}
        for s, sign in chart.signs.items():
            carried = values.get(s, s)
            plant_subs[carried] = sign * _positive(carried.name)
        # (a) right inverse: Phi(X(xi)) = xi for every jet point of the chart
        right = all(is_identically_zero(expr.subs(chart.state) - sym) for sym, expr in phi.items())
        # (b) left inverse: X(Phi(x)) = x on the chart's domain
        left = all(_same(s, chart.state[s].subs(phi).subs(subs), s.subs(subs), angles) for s in system.state)
        # (c) an arbitrary trajectory of the plant (model A), seen through its flat output
        traj = {k: v.subs(plant_subs) for k, v in jet_values.items()}

        def actual(sym):
            return sp.sympify(values.get(sym, sym)).subs(plant_subs)

        state_ok = all(_same(s, chart.state[s].subs(traj), actual(s), angles) for s in system.state)
        inputs_ok = all(is_identically_zero(chart.inputs[w].subs(traj) - actual(w)) for w in system.inputs)
        plant_inputs_ok = all(is_identically_zero(chart.plant_inputs[u0].subs(traj) - actual(u0))
                              for u0 in plant.inputs)
        model_b_ok = True
        if D.actuator_inverse:
            wheel_values = {k: chart.actuators[k].subs(traj) for k in plant.actuators.inputs}
            for f_b, f_a in zip(D.actuated_dynamics, plant.dynamics):
                model_b_ok &= is_identically_zero(f_b.subs(wheel_values).subs(plant_subs) - f_a.subs(plant_subs))
        chart_ok = right and left and state_ok and inputs_ok and plant_inputs_ok and model_b_ok
        per_chart[chart.name] = {"right_inverse": right, "left_inverse": left, "model_a_state": state_ok,
                                 "prolonged_inputs": inputs_ok, "model_a_inputs": plant_inputs_ok,
                                 "model_b": model_b_ok}
        ok &= chart_ok
    return Proof(
        "flat_output_roundtrip", bool(ok and D.charts),
        "on every chart the flat maps invert the flat coordinates from both sides, and rebuild the "
        "state, inputs and actuator inputs of any trajectory of model A from its flat output; the "
        "rebuilt actuator inputs drive model B along the same trajectory",
        {f"chart_{k}": v for k, v in per_chart.items()})


def verify(D: Derivation) -> dict:
    """Run every proof; returns ``{name: Proof}``."""
    proofs = (condition1(D), condition2(D), flat_output_roundtrip(D))
    return {p.name: p for p in proofs}
