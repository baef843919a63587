"""A serializable summary of a plant's derivation, its proofs and its plant-specific checks.

Used by ``flatdesign derive`` and by the reports; numbers-free, all strings
and booleans, so it is stable to print and to diff. Generic over plants: the
plant is a :class:`~flatdesign.symbolic.plant.PlantModel` (or its name in
:mod:`flatdesign.registry`); plant-specific extras such as a comparison with a
paper's formulas come only through ``model.extras.article_checks``
(:class:`~flatdesign.symbolic.extras.PlantExtras`).
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp

from flatdesign import registry
from flatdesign.errors import FlatdesignError
from flatdesign.symbolic import proofs
from flatdesign.symbolic.casadi_bridge import make_function
from flatdesign.symbolic.derivation import Derivation, derive_model

#: CasADi and SymPy evaluate the same expression in different orders: they agree to rounding,
#: amplified by the conditioning of rho near its singular set (e.g. 1/u^2).
CASADI_RTOL = 1e-10
#: Samples of each chart's domain: magnitudes of signed states in (DOMAIN_MIN, DOMAIN_SPAN),
#: other states and commands in (-DOMAIN_SPAN, DOMAIN_SPAN), angles in (-pi, pi).
DOMAIN_MIN = 0.1
DOMAIN_SPAN = 3.0
COMMAND_SPAN = 5.0


def _s(expr) -> str:
    return sp.sstr(expr)


def resolve(plant=None):
    """``(model, derivation)`` for a :class:`PlantModel`, a plant name, a :class:`Derivation` or None.

    None means the first built-in plant. A :class:`Derivation` is looked up by
    its plant's name (it may belong to no registered model: then ``model`` is None).
    """
    if plant is None:
        plant = registry.BUILTIN_PLANTS[0]
    if isinstance(plant, Derivation):
        try:
            model = registry.get(plant.plant.name)
        except FlatdesignError:  # a derivation of an unregistered plant: no model, no extras
            model = None
        return model, plant
    model = registry.get(plant)
    return model, derive_model(model)


def _domain_sample(bounds, rng):
    lo, hi = (float(b) for b in bounds)
    if math.isinf(lo) and math.isinf(hi):
        return rng.uniform(-DOMAIN_SPAN, DOMAIN_SPAN)
    if math.isinf(hi):
        return lo + rng.uniform(DOMAIN_MIN, DOMAIN_SPAN)
    if math.isinf(lo):
        return hi - rng.uniform(DOMAIN_MIN, DOMAIN_SPAN)
    return lo + (hi - lo) * rng.uniform(0.05, 0.95)


def _parameter_sample(D: Derivation, model, rng) -> list:
    ranges = {p.symbol: p.plausible for p in model.parameters} if model is not None else {}
    out = []
    for sym in D.parameters:
        lo, hi = ranges.get(sym, (0.5, 2.0))
        out.append(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return out


def casadi_consistency(plant=None, samples: int = 64, seed: int = 0) -> bool:
    """Numeric sanity check (not a proof): CasADi's rho and actuator feedback equal SymPy's, lambdified.

    Both are built from the same derivation (CasADi through
    :func:`~flatdesign.symbolic.casadi_bridge.make_function`) and compared at
    ``samples`` random points of each chart's domain (its signs and
    intervals respected, parameters within their plausible ranges).

    Examples
    --------
    >>> from flatdesign import registry
    >>> casadi_consistency(registry.BUILTIN_PLANTS[0], samples=4)
    True
    """
    model, D = resolve(plant)
    system = D.prolonged
    exprs = [D.feedback[w] for w in system.inputs]
    outputs = [("rho", exprs)]
    if D.actuator_feedback:
        act = [D.actuator_feedback[a] for a in D.plant.actuator_inputs]
        outputs.append(("actuators", act))
        exprs = exprs + act
    inputs = [("x", list(system.state)), ("a", list(D.command)), ("params", list(D.parameters))]
    fn = make_function("fd_consistency_check", inputs, outputs)
    args = [*system.state, *D.command, *D.parameters]
    ref = sp.lambdify(args, exprs, "math")
    rng = np.random.default_rng(seed)
    angles = set(D.plant.angles)
    charts = D.charts or ()
    per_chart = max(1, samples // max(1, len(charts)))
    for chart in charts or (None,):
        domain = chart.domain if chart is not None else {}
        for _ in range(per_chart):
            x = []
            for s in system.state:
                if s in domain:
                    x.append(_domain_sample(domain[s], rng))
                elif s in angles:
                    x.append(rng.uniform(-math.pi, math.pi))
                else:
                    x.append(rng.uniform(-DOMAIN_SPAN, DOMAIN_SPAN))
            a = list(rng.uniform(-COMMAND_SPAN, COMMAND_SPAN, len(D.command)))
            params = _parameter_sample(D, model, rng)
            got = np.concatenate([np.asarray(out, dtype=float).ravel() for out in fn.call([x, a, params])])
            want = np.asarray(ref(*x, *a, *params), dtype=float)
            if not np.allclose(got, want, rtol=CASADI_RTOL, atol=CASADI_RTOL * max(1.0, float(np.max(np.abs(want))))):
                return False
    return True


def verified_proofs(D: Derivation) -> dict:
    """:func:`flatdesign.symbolic.proofs.verified` of ``D``: the CLI, the export and the report share one run."""
    return proofs.verified(D)


def _domain_text(chart) -> str:
    parts = [f"{_s(s)} {'>' if sign > 0 else '<'} 0" for s, sign in chart.signs.items()]
    parts += [f"{_s(s)} in ({_s(lo)}, {_s(hi)})" for s, (lo, hi) in chart.intervals.items()]
    return ", ".join(parts) or "everywhere"


def _guard_text(D: Derivation) -> str:
    zero = ", ".join(f"{_s(f)} = 0" for f in D.singular_set) or "nowhere"
    guard = D.plant.guard
    if guard is None:
        return f"det M = {_s(D.determinant)} vanishes {zero if zero == 'nowhere' else 'where ' + zero}; no guard"
    unit = f" {guard.unit}" if guard.unit else ""
    return (f"det M = {_s(D.determinant)} vanishes where {zero}, and so do the flat maps' denominators; the "
            f"controller evaluates rho at sign({_s(guard.quantity)}) max(|{_s(guard.quantity)}|, floor), "
            f"floor {guard.floor:g}{unit} by default")


def derivation_summary(plant=None) -> dict:
    """Everything ``flatdesign derive --json`` prints: the derivation, its proofs and their verdicts.

    Parameters
    ----------
    plant : PlantModel, str, Derivation or None
        The plant (see :func:`resolve`); None is the first built-in plant.

    Returns
    -------
    dict
        JSON-ready (every expression as text): the plant's name, description
        and parameters, the model and the prolonged system, the actuator
        model and limits, the relative degrees, ``M`` and ``det M``, where the
        feedback is singular, ``rho`` (``feedback_rho``), the actuator
        inverse, the flat maps per chart, the singularity guard, the
        Jacobians, each proof (:meth:`~flatdesign.symbolic.proofs.Proof.to_dict`),
        the plant's article checks if it has any, and ``verified``:
        ``{proof name: holds, "casadi_matches_sympy": bool}``.

    Examples
    --------
    >>> import sympy as sp
    >>> from flatdesign.symbolic.derivation import derive
    >>> from flatdesign.symbolic.plant import FlatChart, FlatPlant, jet_symbol
    >>> p, v, F, m = *sp.symbols("p v F", real=True), sp.Symbol("m", positive=True)
    >>> D = derive(FlatPlant(name="mass", state=(p, v), inputs=(F,), dynamics=(v, F / m), flat_output=(p,),
    ...     parameters=(m,), charts=(FlatChart("all", signs={}, state={v: jet_symbol(p, 1)}),)))
    >>> summary = derivation_summary(D)
    >>> summary["relative_degrees"], summary["feedback_rho"]
    ([2], {'F': 'm*nu_p'})
    >>> all(summary["verified"].values())
    True
    """
    model, D = resolve(plant)
    results = verified_proofs(D)
    article_checks = model.extras.article_checks if model is not None else None
    checks = article_checks(D) if article_checks is not None else ()
    plant_desc, system = D.plant, D.prolonged
    summary = {
        "plant": model.name if model is not None else plant_desc.name,  # the name the user gave it
        "description": model.description if model is not None else "",
        "parameters": {p.key: {"symbol": _s(p.symbol), "unit": p.unit, "kind": p.kind}
                       for p in (model.parameters if model is not None else ())},
        "model": {
            "state": [_s(s) for s in plant_desc.state],
            "inputs": [_s(w) for w in plant_desc.inputs],
            "dynamics": {f"{_s(s)}'": _s(f) for s, f in zip(plant_desc.state, plant_desc.dynamics)},
        },
        "prolonged_system": {
            "state": [_s(s) for s in system.state],
            "inputs": [_s(w) for w in system.inputs],
            "dynamics": {f"{_s(s)}'": _s(f) for s, f in zip(system.state, system.dynamics)},
        },
        "actuator_inputs": [_s(a) for a in plant_desc.actuator_inputs],
        "actuated_dynamics": {f"{_s(s)}'": _s(f) for s, f in zip(plant_desc.state, D.actuated_dynamics)},
        "held_input_flow": ({f"{_s(x)}({_s(plant_desc.held_flow.step)})": _s(e)
                             for x, e in zip(plant_desc.state, plant_desc.held_flow.state)}
                            if plant_desc.held_flow is not None else None),
        # a limit L (|a| <= L) as its expression, a range as [low, high]
        "actuator_limits": {_s(k): [_s(v[0]), _s(v[1])] if isinstance(v, tuple) else _s(v)
                            for k, v in plant_desc.actuator_limits.items()},
        "saturation": plant_desc.saturation,
        "relative_degrees": list(D.relative_degrees),
        "decoupling_matrix": _s(D.decoupling_matrix.tolist()),
        "decoupling_determinant": _s(D.determinant),
        "singular_where": [f"{_s(f)} = 0" for f in D.singular_set],
        "feedback_rho": {_s(k): _s(v) for k, v in D.feedback.items()},
        "actuator_inverse": {_s(k): _s(v) for k, v in D.actuator_inverse.items()},
        "flat_maps": {
            c.name: {
                "domain": _domain_text(c),
                **{_s(k): _s(v) for k, v in c.state.items() if k not in plant_desc.flat_output},
                **{_s(k): _s(v) for k, v in c.inputs.items()},
                **{_s(k): _s(v) for k, v in c.actuators.items()},
            } for c in D.charts
        },
        "singularity_guard": _guard_text(D),
        "jacobians": {k: _s(v.tolist()) for k, v in D.jacobians.items()},
        "proofs": {k: p.to_dict() for k, p in results.items()},
        "article_checks": [c.to_dict() for c in checks],
    }
    verified = {k: p.holds for k, p in results.items()}
    verified["casadi_matches_sympy"] = casadi_consistency(D)
    summary["verified"] = verified
    return summary


_VERDICT = {proofs.PROVED: "PROVED", proofs.REFUTED: "REFUTED", proofs.NOT_PROVED: "NOT PROVED"}


def derivation_text(summary: dict) -> str:
    """Human-readable rendering of :func:`derivation_summary`."""
    head = f"plant: {summary['plant']}"
    if summary.get("description"):
        head += f" ({summary['description']})"
    lines = [head]
    model = summary["model"]
    lines.append(f"model: state {tuple(model['state'])}, input {tuple(model['inputs'])}")
    lines += [f"  {k} = {v}" for k, v in model["dynamics"].items()]
    ps = summary["prolonged_system"]
    if ps["state"] != model["state"]:  # there are prolongations
        lines.append(f"prolonged system: state {tuple(ps['state'])}, input {tuple(ps['inputs'])}")
        lines += [f"  {k} = {v}" for k, v in ps["dynamics"].items()]
    if summary["actuator_inverse"]:
        lines.append(f"actuated model (actuator inputs {tuple(summary['actuator_inputs'])}):")
        lines += [f"  {k} = {v}" for k, v in summary["actuated_dynamics"].items()]
    if summary.get("held_input_flow"):
        lines.append("held-input flow (the simulator's exact step, inputs held):")
        lines += [f"  {k} = {v}" for k, v in summary["held_input_flow"].items()]
    if summary["actuator_limits"]:
        limits = ", ".join(f"{v[0]} <= {k} <= {v[1]}" if isinstance(v, list) else f"|{k}| <= {v}"
                           for k, v in summary["actuator_limits"].items())
        lines.append(f"actuator limits: {limits} (saturation: {summary['saturation']})")
    singular = ("singular where " + ", ".join(summary["singular_where"])) if summary["singular_where"] \
        else "singular nowhere"
    lines.append(f"relative degrees {tuple(summary['relative_degrees'])}; det M = "
                 f"{summary['decoupling_determinant']}, {singular}")
    lines.append("linearizing feedback rho (highest flat-output derivatives = command):")
    lines += [f"  {k} = {v}" for k, v in summary["feedback_rho"].items()]
    if summary["actuator_inverse"]:
        lines.append("actuator inverse:")
        lines += [f"  {k} = {v}" for k, v in summary["actuator_inverse"].items()]
    for chart, maps in summary["flat_maps"].items():
        lines.append(f"flat maps, {chart} chart ({maps['domain']}):")
        lines += [f"  {k} = {v}" for k, v in maps.items() if k != "domain"]
    lines.append(f"singularity: {summary['singularity_guard']}")
    lines.append("proofs:")
    for name, proof in summary["proofs"].items():
        status = proof.get("status") or (proofs.PROVED if proof["holds"] else proofs.NOT_PROVED)
        lines.append(f"  [{_VERDICT[status]}] {name}: {proof['statement']}")
        example = proof.get("counterexample")
        if example:
            point = ", ".join(f"{k} = {v}" for k, v in {**example.get("point", {}),
                                                          **example.get("domain_point", {})}.items())
            lines.append(f"    counterexample ({example['check']}): at {point}: {example['lhs']} != {example['rhs']}")
        unproved = proof.get("unproved")
        if unproved:
            lines.append(f"    not proved ({unproved['check']}): {unproved.get('lhs', '?')} = {unproved.get('rhs', '?')}; "
                         f"no strategy reduced it and no sample refuted it (rewrite the chart more simply)")
    if summary["article_checks"]:
        lines.append("article checks (the proof wins where they disagree):")
        for c in summary["article_checks"]:
            where = f"holds on {', '.join(c['holds_on']) or 'none'}"
            if c["fails_on"]:
                where += f", fails on {', '.join(c['fails_on'])}"
            lines.append(f"  {c['equation']}: {where}. {c['note']}")
    lines.append("verified: " + ", ".join(f"{k}={'yes' if v else 'NO'}" for k, v in summary["verified"].items()))
    return "\n".join(lines)


_ACCENTS = {1: r"\dot", 2: r"\ddot", 3: r"\dddot", 4: r"\ddddot"}


def latex_equations(plant=None) -> list[tuple[str, str]]:
    """``(label, LaTeX)`` pairs of the models, the feedback and the flat maps, for notebooks.

    Parameters
    ----------
    plant : PlantModel, str, Derivation or None
        As for :func:`derivation_summary`.

    Returns
    -------
    list of (str, str)
        A label (Markdown, with inline ``$...$``) and an ``aligned`` LaTeX
        block each: the plant model, the actuated model and the prolonged
        system where the plant has them, the decoupling matrix, the feedback
        ``rho``, the actuator inverse, and the flat maps of each chart.

    Examples
    --------
    >>> import sympy as sp
    >>> from flatdesign.symbolic.derivation import derive
    >>> from flatdesign.symbolic.plant import FlatChart, FlatPlant, jet_symbol
    >>> p, v, F, m = *sp.symbols("p v F", real=True), sp.Symbol("m", positive=True)
    >>> D = derive(FlatPlant(name="mass", state=(p, v), inputs=(F,), dynamics=(v, F / m), flat_output=(p,),
    ...     parameters=(m,), charts=(FlatChart("all", signs={}, state={v: jet_symbol(p, 1)}),)))
    >>> equations = latex_equations(D)
    >>> [label for label, _ in equations][::3]
    ['Plant model (mass): inputs $F$', 'Flat maps, all chart']
    >>> "F &= m" in equations[-1][1]                       # F = m p''  on the chart
    True
    """
    _, D = resolve(plant)
    fp = D.plant
    names = {s: sp.latex(s) for s in D.prolonged.state + D.prolonged.inputs}
    jet_names = {}
    for chart in D.charts:
        for sym in chart.jet:
            base, _, order = sym.name.rpartition("_d")
            if base and order.isdigit() and int(order) in _ACCENTS:
                head, _, sub = base.partition("_")
                jet_names[sym] = _ACCENTS[int(order)] + "{" + head + "}" + (f"_{{{sub}}}" if sub else "")

    def tex(expr):
        return sp.latex(expr, symbol_names=jet_names)

    def eqs(pairs):
        return r"\begin{aligned}" + r"\\ ".join(
            f"{tex(lhs)} &= {tex(rhs)}" for lhs, rhs in pairs) + r"\end{aligned}"

    def symbols(items):
        return ", ".join(sp.latex(s) for s in items)

    dot = {s: sp.Symbol(r"\dot{" + names.get(s, sp.latex(s)) + "}") for s in D.prolonged.state}
    out = [(f"Plant model ({fp.name}): inputs ${symbols(fp.inputs)}$",
            eqs((dot[s], f) for s, f in zip(fp.state, fp.dynamics)))]
    if fp.actuators is not None:
        out.append((f"Actuated model: actuator inputs ${symbols(fp.actuators.inputs)}$",
                    eqs((dot[s], f) for s, f in zip(fp.state, D.actuated_dynamics))))
    if fp.held_flow is not None:
        h = fp.held_flow.step
        flow_names = {x: sp.Symbol(names.get(x, sp.latex(x)) + f"({sp.latex(h)})") for x in fp.state}
        out.append((f"Held-input flow (the simulator's exact step over ${sp.latex(h)}$, inputs held; proved)",
                    eqs((flow_names[x], e) for x, e in zip(fp.state, fp.held_flow.state))))
    if fp.prolongations:
        out.append((f"Prolonged system (Class I prolongation of ${symbols(p.input for p in fp.prolongations)}$)",
                    eqs((dot[s], f) for s, f in zip(D.prolonged.state, D.prolonged.dynamics))))
    highest = ", ".join(f"{c}^{{({r})}}" for c, r in zip((sp.latex(c) for c in fp.flat_output), D.relative_degrees))
    out.append((f"Decoupling matrix M(x), with $({highest}) = M(x) w + b(x)$",
                rf"M = {sp.latex(D.decoupling_matrix)},\quad \det M = {sp.latex(D.determinant)}"))
    out.append((f"Linearizing feedback rho, $({highest}) = ({symbols(D.command)})$", eqs(D.feedback.items())))
    if D.actuator_inverse:
        out.append(("Actuator inverse", eqs(D.actuator_inverse.items())))
    for chart in D.charts:
        pairs = [(k, v) for k, v in chart.state.items() if k not in fp.flat_output]
        pairs += list(chart.inputs.items()) + list(chart.actuators.items())
        parts = [f"{sp.latex(s)} {'>' if sign > 0 else '<'} 0" for s, sign in chart.signs.items()]
        parts += [rf"{sp.latex(s)} \in ({sp.latex(lo)}, {sp.latex(hi)})" for s, (lo, hi) in chart.intervals.items()]
        domain = ", ".join(parts)
        out.append((f"Flat maps, {chart.name} chart" + (f" (${domain}$)" if domain else ""), eqs(pairs)))
    return out


def article_checks_markdown(summary: dict) -> str:
    """The article checks of :func:`derivation_summary` as a Markdown table."""
    rows = ["| equation | holds on | fails on | note |", "|---|---|---|---|"]
    for c in summary["article_checks"]:
        rows.append(f"| {c['equation']} | {', '.join(c['holds_on']) or '-'} | "
                    f"{', '.join(c['fails_on']) or '-'} | {c['note']} |")
    return "\n".join(rows)
