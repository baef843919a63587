"""Symbolic proofs of the article's equivalence conditions for a derivation.

Every check here is an identity decided by SymPy, not a numeric sample:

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
  With an actuator model, also the other way round: from an arbitrary
  trajectory of model B (actuator inputs anywhere in the chart's intervals),
  the chart's actuator formulas give back those actuator inputs, which proves
  that the actuator inverse is the unique one on the chart (for a steering angle,
  ``atan(L tan(delta) / L) = delta`` needs ``|delta| < pi/2``).
* **Held-input flow** (plants that declare one): the closed form the
  simulator steps the plant with is the solution of the dynamics with the
  inputs held, so a zero-order hold is simulated exactly.

**Domains.** Each proof runs once per chart, under the chart's domain built
into the symbols: a bijection from the reals (or positive reals) onto each
interval is substituted, so that SymPy's simplification can use it. A sign
``u > 0`` becomes ``u = s`` with ``s > 0``; ``u < 0`` becomes ``u = -s``;
``delta in (-pi/2, pi/2)`` becomes ``delta = atan(t)`` with ``t`` real (so
``tan(delta) = t``); a general ``(lo, hi)`` becomes
``(lo + hi)/2 + (hi - lo)/pi * atan(t)``. Together the charts cover the
whole domain they declare.

**Three outcomes.** Each identity is *proved* when SymPy reduces it to zero;
*refuted* when it fails clearly at a random point of the chart's domain
(evaluated with :data:`REFUTE_DIGITS` digits, at two precisions, with a
relative gap of at least :data:`REFUTE_RTOL`, far above rounding); and *not
proved* otherwise (true as far as the samples show, but SymPy cannot reduce
it). A proof's status is the worst of its identities' (refuted before not
proved); ``holds`` is True only when it is proved, never "true" by default.
Once a proof is refuted its remaining identities are not decided (their
``details`` entries read False).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from flatdesign.memo import Memo
from flatdesign.symbolic.derivation import Derivation, cached_symbolic
from flatdesign.symbolic.identities import (  # noqa: F401 - the deciding of one identity, re-exported
    IDENTITY_TEXT_CHARS,
    NOT_PROVED,
    POSITIVE_MIN,
    PROOF_STRATEGIES,
    PROVED,
    REFUTE_DIGITS,
    REFUTE_RTOL,
    REFUTE_SAMPLES,
    REFUTED,
    SAMPLE_SEED,
    SAMPLE_SPAN,
    STATUSES,
    Verdict,
    _text,
    decide,
    find_counterexample,
    is_identically_zero,
    proving_strategy,
)
from flatdesign.symbolic.plant import jet_symbol
from flatdesign.symbolic.progress import stage


@dataclass(frozen=True)
class Proof:
    """Outcome of one symbolic check.

    ``status`` is one of :data:`STATUSES`; ``holds`` is True exactly when it
    is ``"proved"``. ``counterexample`` (refuted only) names the check, the
    point of the chart's domain and the two sides' values there.
    ``unproved`` (not proved only) names the first identity no strategy of
    :func:`decide` reduced and no sample refuted: its check (chart, identity
    and component) and both sides.
    """

    name: str
    holds: bool
    statement: str
    details: dict = field(default_factory=dict)
    status: str = ""
    counterexample: dict | None = None
    unproved: dict | None = None

    def __post_init__(self):
        if not self.status:
            object.__setattr__(self, "status", PROVED if self.holds else NOT_PROVED)
        if self.status not in STATUSES:
            raise ValueError(f"Proof.status: expected one of {STATUSES}, got {self.status!r}")
        if self.holds != (self.status == PROVED):
            raise ValueError(f"Proof {self.name}: holds={self.holds} contradicts status {self.status!r}")

    def to_dict(self):
        return {"name": self.name, "holds": self.holds, "status": self.status, "statement": self.statement,
                "counterexample": self.counterexample, "unproved": self.unproved,
                "details": {k: str(v) for k, v in self.details.items()}}


class _Tally:
    """Collects the verdicts of one proof's identities: the worst status and the first counterexample."""

    def __init__(self):
        self.status = PROVED
        self.counterexample = None
        self.unproved = None

    def check(self, label, lhs, rhs, domain=None) -> bool:
        if self.status == REFUTED:
            # Refuted stays refuted: the remaining identities are not decided (reported False), which
            # keeps a wrong chart as cheap to reject as a right one is to prove.
            return False
        verdict = decide(lhs, rhs, domain)
        self.record(label, verdict)
        return verdict.status == PROVED

    def record(self, label, verdict: Verdict):
        if verdict.status == REFUTED and self.status != REFUTED:
            self.status = REFUTED
            self.counterexample = {"check": label, **(verdict.counterexample or {})}
        elif verdict.status == NOT_PROVED and self.status == PROVED:
            self.status = NOT_PROVED
        if verdict.status == NOT_PROVED and self.unproved is None:
            self.unproved = {"check": label, **(verdict.identity or {})}

    def all(self, checks) -> bool:
        """Run every ``(label, lhs, rhs, domain)`` check (no short cut at "not proved": a later one may refute)."""
        results = [self.check(*c) for c in checks]
        return all(results)


def _positive(name):
    return sp.Symbol(f"{name}_abs", positive=True)


def interval_substitution(sym, bounds) -> sp.Expr:
    """A bijection from free symbols onto the open interval ``bounds = (lo, hi)``, as an expression for ``sym``.

    ``(0, oo)`` gives ``s`` with ``s > 0`` (named ``<sym>_abs``), ``(-oo, 0)``
    gives ``-s``, ``(lo, oo)`` ``lo + s``, ``(-oo, hi)`` ``hi - s``, a bounded
    interval ``(lo + hi)/2 + (hi - lo)/pi * atan(t)`` with ``t`` real (named
    ``<sym>_t``), so ``(-pi/2, pi/2)`` gives ``atan(t)``; ``(-oo, oo)`` gives
    ``sym`` itself.

    Examples
    --------
    >>> import sympy as sp
    >>> delta = sp.Symbol("delta", real=True)
    >>> interval_substitution(delta, (-sp.pi / 2, sp.pi / 2))
    atan(delta_t)
    >>> interval_substitution(delta, (0, sp.oo))
    delta_abs
    """
    lo, hi = (sp.sympify(b) for b in bounds)
    if lo == -sp.oo and hi == sp.oo:
        return sym
    if hi == sp.oo:
        return _positive(sym.name) if lo == 0 else lo + sp.Symbol(f"{sym.name}_gap", positive=True)
    if lo == -sp.oo:
        return -_positive(sym.name) if hi == 0 else hi - sp.Symbol(f"{sym.name}_gap", positive=True)
    t = sp.Symbol(f"{sym.name}_t", real=True)
    return (lo + hi) / 2 + (hi - lo) / sp.pi * sp.atan(t)


def _domain_of(chart) -> dict:
    if hasattr(chart, "domain"):
        return chart.domain
    return {s: ((0, sp.oo) if sign > 0 else (-sp.oo, 0)) for s, sign in chart.signs.items()}


def chart_substitution(chart) -> dict:
    """The chart's domain as a substitution: each signed or interval symbol -> a bijection onto its interval."""
    return {sym: interval_substitution(sym, bounds) for sym, bounds in _domain_of(chart).items()}


def _angle_checks(label, lhs, rhs, domain):
    # Angles live on S^1: compare through cos and sin, never the raw values.
    return [(f"{label} (cos)", sp.cos(lhs), sp.cos(rhs), domain), (f"{label} (sin)", sp.sin(lhs), sp.sin(rhs), domain)]


def _same_checks(label, sym, lhs, rhs, angles, domain):
    if sym in angles:
        return _angle_checks(label, lhs, rhs, domain)
    return [(label, lhs, rhs, domain)]


def _chart_list(D):
    return [(c.name, chart_substitution(c)) for c in D.charts] or [("all", {})]


def _determinant_nonzero(tally, label, det, subs) -> bool:
    value = sp.simplify(det.subs(subs))
    if value.is_zero is False:
        return True
    if value == 0:
        tally.record(label, Verdict(REFUTED, {"point": {}, "lhs": "0", "rhs": "nonzero", "relative_gap": "1"}))
    else:
        tally.record(label, Verdict(NOT_PROVED, identity={"lhs": _text(value), "rhs": "nonzero (not decided)"}))
    return False


def condition1(D: Derivation) -> Proof:
    """Prove Condition 1 (article eq. 4): for each fixed state, ``a -> rho(x, a)`` is a diffeomorphism.

    On every chart, under its signs and intervals, SymPy decides that
    ``rho`` is affine in the command ``a`` (its second derivatives vanish),
    that ``det(d rho / d a) det M = 1``, that ``det M`` is nonzero on the
    chart, and that ``w -> M(x) w + b(x)`` is the two-sided inverse of
    ``rho``. A plant without charts is checked once, without assumptions.

    Parameters
    ----------
    D : Derivation
        The output of :func:`flatdesign.symbolic.derivation.derive`.

    Returns
    -------
    Proof
        ``name == "condition1"``; ``status`` is ``"proved"``, ``"refuted"``
        (with a counterexample) or ``"not proved"``; ``details`` holds
        ``det M``, the Jacobian determinant, where ``rho`` is singular and
        the verdict per chart.

    Examples
    --------
    >>> import sympy as sp
    >>> from flatdesign.symbolic.derivation import derive
    >>> from flatdesign.symbolic.plant import FlatChart, FlatPlant, jet_symbol
    >>> p, v, F, m = *sp.symbols("p v F", real=True), sp.Symbol("m", positive=True)
    >>> D = derive(FlatPlant(name="mass", state=(p, v), inputs=(F,), dynamics=(v, F / m), flat_output=(p,),
    ...     parameters=(m,), charts=(FlatChart("all", signs={}, state={v: jet_symbol(p, 1)}),)))
    >>> proof = condition1(D)
    >>> proof.status, proof.details["jacobian_determinant"], proof.details["vanishes_where"]
    ('proved', m, 'nowhere')
    """
    x = D.prolonged.state
    w = sp.Matrix(D.prolonged.inputs)
    a = sp.Matrix(D.command)
    rho = sp.Matrix([D.feedback[s] for s in D.prolonged.inputs])
    M, b = D.decoupling_matrix, D.drift
    jac = rho.jacobian(a)
    jac_det = sp.simplify(jac.det())
    inverse = M * w + b
    tally, per_chart = _Tally(), {}
    for name, subs in _chart_list(D):
        where = f"chart {name}"
        affine = tally.all((f"{where}: d2 rho / d{ai} d{aj} = 0", sp.diff(e, ai, aj).subs(subs), 0, subs)
                           for e in rho for ai in a for aj in a)
        det_identity = tally.check(f"{where}: det(d rho / d a) det M = 1", (jac_det * D.determinant).subs(subs), 1,
                                   subs)
        det_nonzero = _determinant_nonzero(tally, f"{where}: det M != 0", D.determinant, subs)
        left = tally.all((f"{where}: rho(x, M w + b) = w", e.subs(subs), wi.subs(subs), subs)
                         for e, wi in zip(rho.subs(dict(zip(a, inverse))), w))
        right = tally.all((f"{where}: M rho + b = a", e.subs(subs), ai, subs) for e, ai in zip(M * rho + b, a))
        per_chart[name] = affine and det_identity and det_nonzero and left and right
    zero_set = ", ".join(f"{f} = 0" for f in D.singular_set)
    singular_text = f"only where {zero_set}" if zero_set else "nowhere"
    return Proof(
        "condition1", tally.status == PROVED,
        f"for each fixed state with det M(x) = {D.determinant} != 0, a -> rho(x, a) is an affine "
        f"bijection with smooth inverse w -> M(x) w + b(x); det(d rho / d a) = {jac_det} = 1/det M, "
        f"finite and nonzero there; rho is singular {singular_text}",
        {"jacobian_determinant": jac_det, "det_M": D.determinant, "vanishes_where": zero_set or "nowhere",
         **{f"chart_{k}": v for k, v in per_chart.items()}, "states": x},
        status=tally.status, counterexample=tally.counterexample,
        unproved=tally.unproved if tally.status == NOT_PROVED else None)


def condition2(D: Derivation) -> Proof:
    """Prove Condition 2 (article eq. 5): the prolonged plant closed with ``rho`` is the chain of integrators.

    On every chart SymPy decides ``d/dt Phi(x) = (y', ..., y^(r))`` along
    the closed loop identically: each flat coordinate's derivative is the
    next one, and the last of each chain is the command ``a``.

    Parameters
    ----------
    D : Derivation
        The output of :func:`flatdesign.symbolic.derivation.derive`.

    Returns
    -------
    Proof
        ``name == "condition2"``, with the verdict per chart in ``details``.

    Examples
    --------
    >>> import sympy as sp
    >>> from flatdesign.symbolic.derivation import derive
    >>> from flatdesign.symbolic.plant import FlatChart, FlatPlant, jet_symbol
    >>> p, v, F, m = *sp.symbols("p v F", real=True), sp.Symbol("m", positive=True)
    >>> D = derive(FlatPlant(name="mass", state=(p, v), inputs=(F,), dynamics=(v, F / m), flat_output=(p,),
    ...     parameters=(m,), charts=(FlatChart("all", signs={}, state={v: jet_symbol(p, 1)}),)))
    >>> condition2(D).status
    'proved'
    """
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
    tally, per_chart = _Tally(), {}
    for name, subs in _chart_list(D):
        per_chart[name] = tally.all(
            (f"chart {name}: d/dt {c} = {rhs}", lhs.subs(subs), rhs.subs(subs), subs)
            for c, lhs, rhs in zip(D.coordinate_jet, dphi, expected))
    return Proof(
        "condition2", tally.status == PROVED,
        "closing the prolonged system with rho gives d/dt Phi(x) = (y', ..., a): the flat output's "
        f"highest derivatives {tuple(str(c) for c in D.command)} equal the command identically "
        "(article eq. 5)",
        {f"chart_{k}": v for k, v in per_chart.items()},
        status=tally.status, counterexample=tally.counterexample,
        unproved=tally.unproved if tally.status == NOT_PROVED else None)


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


def _model_b_point(D: Derivation, chart, values):
    """An arbitrary instant of model B on ``chart``: actuator inputs and plant quantities, domain respected.

    Actuator inputs with an interval get its bijection; a sign or interval on
    a prolonged state that carries a plant input (``u`` carries ``v``) is met
    by solving the actuator relation for one free actuator input (for the
    differential-drive robot, ``w_R = 2 s / r - w_L`` with ``s > 0``). Returns
    ``(actuator values, other substitutions)``, or None when no such solve exists.
    """
    plant, act = D.plant, D.plant.actuators
    act_values = {a: interval_substitution(a, chart.intervals[a]) if a in chart.intervals else a
                  for a in act.inputs}
    fixed = {a for a in act.inputs if a in chart.intervals}
    others = {}
    for s, bounds in chart.domain.items():
        if s in act.inputs:
            continue
        carried = values.get(s, s)
        target = interval_substitution(carried, bounds)
        if carried not in plant.inputs:
            others[carried] = target  # a plant state, or a derivative of an input: free in model B too
            continue
        relation = act.plant_inputs[carried].subs(act_values)
        for a in act.inputs:
            if a in fixed or not relation.has(a):
                continue
            solutions = sp.solve(sp.Eq(relation, target), a)
            if len(solutions) == 1:
                act_values = {k: sp.sympify(v).subs(a, solutions[0]) for k, v in act_values.items()}
                fixed.add(a)
                break
        else:
            return None
    # a state-dependent actuator model (v1 = v cos(psi)) reads the state at the same point of the chart
    act_values = {k: sp.sympify(v).subs(others) for k, v in act_values.items()}
    return act_values, others


def flat_output_roundtrip(D: Derivation) -> Proof:
    """Prove that the flat maps invert the flat coordinates and rebuild any trajectory from its flat output.

    On every chart SymPy decides ``Phi(X(xi)) = xi`` and ``X(Phi(x)) = x``
    (angles compared through their cosine and sine), that the state, the
    prolonged inputs and the plant inputs rebuilt from the flat output of an
    arbitrary trajectory of model A are that trajectory's, and, with an
    actuator model, that the rebuilt actuator inputs drive model B along it
    and are the only ones on the chart. A plant without charts is never
    proved.

    Parameters
    ----------
    D : Derivation
        The output of :func:`flatdesign.symbolic.derivation.derive`.

    Returns
    -------
    Proof
        ``name == "flat_output_roundtrip"``, with the verdict of each check
        per chart in ``details``.

    Examples
    --------
    >>> import sympy as sp
    >>> from flatdesign.symbolic.derivation import derive
    >>> from flatdesign.symbolic.plant import FlatChart, FlatPlant, jet_symbol
    >>> p, v, F, m = *sp.symbols("p v F", real=True), sp.Symbol("m", positive=True)
    >>> D = derive(FlatPlant(name="mass", state=(p, v), inputs=(F,), dynamics=(v, F / m), flat_output=(p,),
    ...     parameters=(m,), charts=(FlatChart("all", signs={}, state={v: jet_symbol(p, 1)}),)))
    >>> flat_output_roundtrip(D).holds
    True
    """
    plant, system = D.plant, D.prolonged
    angles = set(plant.angles)
    phi = dict(zip(D.coordinate_jet, D.flat_coordinates))
    values, derivs = _trajectory_symbols(D)
    jet_values = _flat_jet_along_plant(D, derivs)
    tally, per_chart = _Tally(), {}
    for chart in D.charts:
        where = f"chart {chart.name}"
        stage(f"plant {plant.name}: proof flat_output_roundtrip, {where}")
        subs = chart_substitution(chart)
        # the chart's domain on a prolonged state is the domain of the plant quantity it carries
        plant_subs = {}
        for s, bounds in chart.domain.items():
            if s in system.state:
                carried = values.get(s, s)
                plant_subs[carried] = interval_substitution(carried, bounds)
        # (a) right inverse: Phi(X(xi)) = xi for every jet point of the chart
        right = tally.all((f"{where}: Phi(X(xi)) = xi, component {sym}", expr.subs(chart.state), sym, {})
                          for sym, expr in phi.items())
        # (b) left inverse: X(Phi(x)) = x on the chart's domain
        left = tally.all(c for s in system.state for c in _same_checks(
            f"{where}: X(Phi(x)) = x, component {s}", s, chart.state[s].subs(phi).subs(subs), s.subs(subs),
            angles, subs))
        # (c) an arbitrary trajectory of the plant (model A), seen through its flat output
        traj = {k: v.subs(plant_subs) for k, v in jet_values.items()}

        def actual(sym, plant_subs=plant_subs):
            return sp.sympify(values.get(sym, sym)).subs(plant_subs)

        state_ok = tally.all(c for s in system.state for c in _same_checks(
            f"{where}: model A state {s} from the flat output", s, chart.state[s].subs(traj), actual(s),
            angles, plant_subs))
        inputs_ok = tally.all((f"{where}: prolonged input {w} from the flat output", chart.inputs[w].subs(traj),
                               actual(w), plant_subs) for w in system.inputs)
        plant_inputs_ok = tally.all((f"{where}: model A input {u0} from the flat output",
                                     chart.plant_inputs[u0].subs(traj), actual(u0), plant_subs)
                                    for u0 in plant.inputs)
        checks = {"right_inverse": right, "left_inverse": left, "model_a_state": state_ok,
                  "prolonged_inputs": inputs_ok, "model_a_inputs": plant_inputs_ok}
        if D.actuator_inverse:
            actuator_values = {k: chart.actuators[k].subs(traj) for k in plant.actuators.inputs}
            checks["model_b"] = tally.all(
                (f"{where}: model B driven by the rebuilt actuator inputs, {s}'", f_b.subs(actuator_values).subs(plant_subs),
                 f_a.subs(plant_subs), plant_subs)
                for s, f_b, f_a in zip(plant.state, D.actuated_dynamics, plant.dynamics))
            checks["actuator_roundtrip"] = _actuator_roundtrip(D, chart, values, jet_values, tally, where)
        per_chart[chart.name] = checks
    holds = tally.status == PROVED and bool(D.charts)
    status = tally.status if D.charts else NOT_PROVED
    return Proof(
        "flat_output_roundtrip", holds,
        "on every chart the flat maps invert the flat coordinates from both sides, and rebuild the "
        "state, inputs and actuator inputs of any trajectory of model A from its flat output; the "
        "rebuilt actuator inputs drive model B along the same trajectory"
        + ("; from any trajectory of model B (actuator inputs within the chart's intervals) they give "
           "back its actuator inputs, so the actuator inverse is unique on each chart" if D.actuator_inverse else ""),
        {f"chart_{k}": v for k, v in per_chart.items()},
        status=status, counterexample=tally.counterexample,
        unproved=tally.unproved if status == NOT_PROVED else None)


def _actuator_roundtrip(D, chart, values, jet_values, tally, where) -> bool:
    plant = D.plant
    point = _model_b_point(D, chart, values)
    label = f"{where}: actuator inputs from the flat output of a model B trajectory"
    if point is None:
        # No way to place model B inside the chart's domain by a solve: say so, claim nothing.
        tally.record(label, Verdict(NOT_PROVED, identity={"lhs": "no model B point placed in the chart's domain",
                                                          "rhs": "(the check was not run)"}))
        return False
    act_values, others = point
    plant_inputs = {u0: plant.actuators.plant_inputs[u0].subs(act_values).subs(others) for u0 in plant.inputs}
    traj = {k: v.subs({**others, **plant_inputs}) for k, v in jet_values.items()}
    domain = {**{a: v for a, v in act_values.items() if v != a}, **others}
    return tally.all((f"{label}, {a}", chart.actuators[a].subs(traj), act_values[a], domain)
                     for a in plant.actuators.inputs)


def _denominators(expr) -> set:
    """The bases of the negative powers in ``expr`` (as written: inside a Piecewise too)."""
    return {p.base for p in sp.sympify(expr).atoms(sp.Pow) if p.exp.is_negative}


def held_input_flow(D: Derivation) -> Proof:
    """Prove that the plant's declared held-input flow solves its dynamics.

    For ``x(h) = flow(x, u, h)`` with the inputs ``u`` held: ``flow(x, u, 0) = x``
    and ``d/dh flow = f(flow, u)`` identically. ``sinc(a)`` is written
    ``sin(a) / a`` for the derivative, which proves the identity wherever
    ``a != 0``; both sides are analytic in ``h`` (``sinc`` is entire), so it
    holds at ``a = 0`` too. It is also checked as written with each input
    zero and with all of them zero: the flow must be finite there (a
    quotient such as ``sin(a) / a`` written without ``sinc`` is ``0 / 0``,
    refuted), divide by nothing that vanishes there (not even inside a
    ``Piecewise``: next to the zero such a quotient cancels to a few
    digits) and solve the dynamics. Where the actuator model reads the
    state, holding the actuators does not hold the plant inputs: the flow
    written through the actuators is then proved against the actuated
    dynamics instead. ``NOT_PROVED`` without a declared flow.

    Parameters
    ----------
    D : Derivation

    Returns
    -------
    Proof
        Named ``"held_input_flow"``.

    Examples
    --------
    >>> import sympy as sp
    >>> from flatdesign.symbolic.derivation import derive
    >>> from flatdesign.symbolic.plant import FlatChart, FlatPlant, HeldInputFlow, jet_symbol
    >>> p, v, F, m, h = *sp.symbols("p v F", real=True), *sp.symbols("m h", positive=True)
    >>> flow = HeldInputFlow(h, (p + v * h + F * h**2 / (2 * m), v + F * h / m))
    >>> D = derive(FlatPlant(name="mass", state=(p, v), inputs=(F,), dynamics=(v, F / m), flat_output=(p,),
    ...     parameters=(m,), charts=(FlatChart("all", signs={}, state={v: jet_symbol(p, 1)}),), held_flow=flow))
    >>> held_input_flow(D).status
    'proved'
    """
    plant = D.plant
    statement = ("the declared held-input flow starts at the state and solves the dynamics with the inputs "
                 "held, so the simulator's zero-order hold is exact")
    if plant.held_flow is None:
        return Proof("held_input_flow", False, statement, {"declared": False}, status=NOT_PROVED)
    h, flow = plant.held_flow.step, plant.held_flow.state
    # The simulator holds the actuators: where an actuator model reads the state, the plant inputs are not
    # held, so the flow to prove is the actuated one against the actuated dynamics.
    actuated = plant.actuators is not None and any(e.free_symbols & set(plant.state)
                                                   for e in plant.actuators.plant_inputs.values())
    held, dynamics = (D.actuated_flow, D.actuated_dynamics) if actuated else (flow, plant.dynamics)
    quotient = [sp.sympify(e).replace(sp.sinc, lambda a: sp.sin(a) / a) for e in held]
    tally = _Tally()
    start = tally.all((f"flow of {x} at h = 0", e.subs(h, 0), x, None) for x, e in zip(plant.state, flow))
    along = dict(zip(plant.state, quotient))
    solves = tally.all((f"d/dh flow of {x} = {x}'" + (" (actuators held)" if actuated else ""), sp.diff(q, h),
                        f.subs(along, simultaneous=True), None)
                       for x, q, f in zip(plant.state, quotient, dynamics))
    # Where an input vanishes (zero speed, zero turn rate) the flow must still be defined as written:
    # sinc(0) = 1, but a quotient sin(a) / a is 0 / 0 there, as in the simulator.
    resting = True
    for zero in [{u0: 0} for u0 in plant.inputs] + ([{u0: 0 for u0 in plant.inputs}] if len(plant.inputs) > 1 else []):
        where = ", ".join(f"{u0} = 0" for u0 in zero)
        point = {str(u0): "0" for u0 in zero}
        at = [sp.sympify(e).subs(zero) for e in flow]
        for x, e, written in zip(plant.state, at, flow):
            # A quotient guarded by a Piecewise is finite at the input's zero, yet next to it (driving almost
            # straight) it cancels to a few digits: a denominator that vanishes there is refused as well.
            vanishing = [b for b in _denominators(written) if sp.simplify(b.subs(zero)) == 0]
            if e.has(sp.nan, sp.zoo, sp.oo, -sp.oo) or vanishing:
                lhs = str(e) if not vanishing else f"a quotient by {vanishing[0]}"
                tally.record(f"flow of {x} at {where}", Verdict(REFUTED, {"point": point, "lhs": lhs,
                                                                        "rhs": "a finite value"}))
                resting = False
        if not actuated:  # (an input held at zero; with the actuators held, it does not stay zero)
            resting &= tally.all((f"d/dh flow of {x} = {x}' at {where}", sp.diff(e, h),
                                  f.subs(zero).subs(dict(zip(plant.state, at)), simultaneous=True), None)
                                 for x, e, f in zip(plant.state, at, plant.dynamics))
    return Proof("held_input_flow", tally.status == PROVED, statement,
                 {"declared": True, "starts_at_state": start, "solves_dynamics": solves, "zero_inputs": resting},
                 status=tally.status, counterexample=tally.counterexample,
                 unproved=tally.unproved if tally.status == NOT_PROVED else None)


def verify(D: Derivation) -> dict:
    """Run every proof on a derivation: Conditions 1 and 2 and the flat-output round trip.

    Parameters
    ----------
    D : Derivation
        The output of :func:`flatdesign.symbolic.derivation.derive`.

    Returns
    -------
    dict of str to Proof
        ``{"condition1": ..., "condition2": ..., "flat_output_roundtrip": ...}``
        (:func:`condition1`, :func:`condition2`, :func:`flat_output_roundtrip`),
        plus ``"held_input_flow"`` (:func:`held_input_flow`) for a plant that declares one.

    Examples
    --------
    >>> import sympy as sp
    >>> from flatdesign.symbolic.derivation import derive
    >>> from flatdesign.symbolic.plant import FlatChart, FlatPlant, jet_symbol
    >>> p, v, F, m = *sp.symbols("p v F", real=True), sp.Symbol("m", positive=True)
    >>> D = derive(FlatPlant(name="mass", state=(p, v), inputs=(F,), dynamics=(v, F / m), flat_output=(p,),
    ...     parameters=(m,), charts=(FlatChart("all", signs={}, state={v: jet_symbol(p, 1)}),)))
    >>> {name: proof.status for name, proof in verify(D).items()}
    {'condition1': 'proved', 'condition2': 'proved', 'flat_output_roundtrip': 'proved'}
    """
    proofs = []
    for prove in (condition1, condition2, flat_output_roundtrip) + ((held_input_flow,) if D.plant.held_flow else ()):
        stage(f"plant {D.plant.name}: proof {prove.__name__}")
        proofs.append(prove(D))
    return {p.name: p for p in proofs}


def verified(D: Derivation) -> dict:
    """:func:`verify` of ``D``, kept in the package's cache of results (the proofs are deterministic).

    What the export gate, ``derive`` and the report read: one run of the proofs per live
    derivation in a process (:mod:`flatdesign.memo`), and per derivation and code on disk.
    """
    return _VERIFIED.get(D, lambda: _proofs_of(D))


def _proofs_of(D: Derivation) -> dict:
    result = cached_symbolic("proofs", D, lambda: verify(D), dict)
    if not all(isinstance(p, Proof) for p in result.values()):  # a cached value of another shape is no verdict
        return verify(D)
    return result


_VERIFIED = Memo("proofs")


def unproved_text(results: dict) -> list:
    """One line per proof of ``results`` (:func:`verify`) that does not hold: its verdict and identity."""
    out = []
    for name, proof in results.items():
        if proof.holds:
            continue
        where = proof.counterexample or proof.unproved or {}
        out.append(f"{name} {proof.status}" + (f" ({where['check']})" if where.get("check") else ""))
    return out

