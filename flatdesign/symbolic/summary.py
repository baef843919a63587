"""A serializable summary of a derivation, its proofs and the article checks.

Used by ``flatdesign derive`` and by the reports; numbers-free, all strings
and booleans, so it is stable to print and to diff.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from flatdesign.control import inner_loop
from flatdesign.plants import ddwmr
from flatdesign.plants import ddwmr_article as article
from flatdesign.symbolic import proofs
from flatdesign.symbolic.derivation import Derivation


def _s(expr) -> str:
    return sp.sstr(expr)


def casadi_consistency(samples: int = 64, seed: int = 0) -> bool:
    """Numeric sanity check (not a proof): CasADi rho equals SymPy-lambdified rho."""
    D = ddwmr.derivation()
    args = (ddwmr.theta, ddwmr.u, *D.command)
    ref = sp.lambdify(args, [D.feedback[ddwmr.a_t], D.feedback[ddwmr.omega]], "math")
    rho = inner_loop.inner_loop(ddwmr.MODEL).feedback
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        th = rng.uniform(-np.pi, np.pi)
        u = rng.choice([-1, 1]) * rng.uniform(0.01, 3.0)
        a = rng.uniform(-5, 5, 2)
        got = np.array(rho([0.0, 0.0, th], [u], a, [0.033, 0.16, 6.67])).ravel().tolist()
        want = ref(th, u, *a)
        if not np.allclose(got, want, rtol=1e-12, atol=1e-14):
            return False
    return True


def derivation_summary(D: Derivation | None = None) -> dict:
    """Everything ``flatdesign derive --json`` prints."""
    D = D or ddwmr.derivation()
    results = proofs.verify(D)
    checks = article.checks(D)
    system = D.prolonged
    summary = {
        "plant": D.plant.name,
        "prolonged_system": {
            "state": [_s(s) for s in system.state],
            "inputs": [_s(w) for w in system.inputs],
            "dynamics": {f"{_s(s)}'": _s(f) for s, f in zip(system.state, system.dynamics)},
        },
        "actuated_dynamics": {f"{_s(s)}'": _s(f) for s, f in zip(D.plant.state, D.actuated_dynamics)},
        "relative_degrees": list(D.relative_degrees),
        "decoupling_matrix": _s(D.decoupling_matrix.tolist()),
        "decoupling_determinant": _s(D.determinant),
        "singular_where": [f"{_s(f)} = 0" for f in D.singular_set],
        "feedback_rho": {_s(k): _s(v) for k, v in D.feedback.items()},
        "wheel_speeds": {_s(k): _s(v) for k, v in D.actuator_inverse.items()},
        "flat_maps": {
            c.name: {
                "domain": ", ".join(f"{_s(s)} {'>' if sign > 0 else '<'} 0" for s, sign in c.signs.items()),
                **{_s(k): _s(v) for k, v in c.state.items() if k not in D.plant.flat_output},
                **{_s(k): _s(v) for k, v in c.inputs.items()},
                **{_s(k): _s(v) for k, v in c.actuators.items()},
            } for c in D.charts
        },
        "zero_speed_convention": (
            "the flat maps are singular where the flat velocity vanishes; there flatdesign follows "
            "the article's T(0, a) = 0 and Omega(0, a) = 0 (eqs. 30, 34): a_t = omega = 0 and the "
            "wheels stop (inner_loop.flat_map_function). The controller instead guards rho by "
            "|u| >= u_min (controller.py)."),
        "jacobians": {k: _s(v.tolist()) for k, v in D.jacobians.items()},
        "proofs": {k: p.to_dict() for k, p in results.items()},
        "article_checks": [c.to_dict() for c in checks],
    }
    verified = {k: p.holds for k, p in results.items()}
    verified["casadi_matches_sympy"] = casadi_consistency()
    summary["verified"] = verified
    return summary


def derivation_text(summary: dict) -> str:
    """Human-readable rendering of :func:`derivation_summary`."""
    lines = [f"plant: {summary['plant']}"]
    ps = summary["prolonged_system"]
    lines.append(f"prolonged system Q: state {tuple(ps['state'])}, input {tuple(ps['inputs'])}")
    lines += [f"  {k} = {v}" for k, v in ps["dynamics"].items()]
    lines.append("model B (wheel speeds):")
    lines += [f"  {k} = {v}" for k, v in summary["actuated_dynamics"].items()]
    lines.append(f"relative degrees {tuple(summary['relative_degrees'])}; det M = "
                 f"{summary['decoupling_determinant']}, singular where {', '.join(summary['singular_where'])}")
    lines.append("linearizing feedback rho (p'' = a):")
    lines += [f"  {k} = {v}" for k, v in summary["feedback_rho"].items()]
    lines.append("wheel speeds:")
    lines += [f"  {k} = {v}" for k, v in summary["wheel_speeds"].items()]
    for chart, maps in summary["flat_maps"].items():
        lines.append(f"flat maps, {chart} chart ({maps['domain']}):")
        lines += [f"  {k} = {v}" for k, v in maps.items() if k != "domain"]
    lines.append(f"zero speed: {summary['zero_speed_convention']}")
    lines.append("proofs:")
    for name, proof in summary["proofs"].items():
        lines.append(f"  [{'PROVED' if proof['holds'] else 'NOT PROVED'}] {name}: {proof['statement']}")
    lines.append("article checks (the proof wins where they disagree):")
    for c in summary["article_checks"]:
        where = f"holds on {', '.join(c['holds_on']) or 'none'}"
        if c["fails_on"]:
            where += f", fails on {', '.join(c['fails_on'])}"
        lines.append(f"  {c['equation']}: {where}. {c['note']}")
    lines.append("verified: " + ", ".join(f"{k}={'yes' if v else 'NO'}" for k, v in summary["verified"].items()))
    return "\n".join(lines)


def latex_equations(D: Derivation | None = None) -> list[tuple[str, str]]:
    """``(label, LaTeX)`` pairs of the models, the feedback and the flat maps, for notebooks."""
    D = D or ddwmr.derivation()
    names = {s: sp.latex(s) for s in D.prolonged.state + D.prolonged.inputs}
    accents = {1: r"\dot", 2: r"\ddot", 3: r"\dddot"}
    jet_names = {}
    for chart in D.charts:
        for sym in chart.jet:
            base, _, order = sym.name.rpartition("_d")
            if base and order.isdigit() and int(order) in accents:
                head, _, sub = base.partition("_")
                jet_names[sym] = accents[int(order)] + "{" + head + "}" + (f"_{{{sub}}}" if sub else "")

    def tex(expr):
        return sp.latex(expr, symbol_names=jet_names)

    def eqs(pairs):
        return r"\begin{aligned}" + r"\\ ".join(
            f"{tex(lhs)} &= {tex(rhs)}" for lhs, rhs in pairs) + r"\end{aligned}"

    dot = {s: sp.Symbol(r"\dot{" + names.get(s, sp.latex(s)) + "}") for s in D.prolonged.state}
    out = [
        ("Model A (unicycle)", eqs((dot[s], f) for s, f in zip(D.plant.state, D.plant.dynamics))),
        ("Model B (wheel speeds, right-handed)",
         eqs((dot[s], f) for s, f in zip(D.plant.state, D.actuated_dynamics))),
        ("System Q (Class I prolongation of the speed)",
         eqs((dot[s], f) for s, f in zip(D.prolonged.state, D.prolonged.dynamics))),
        ("Decoupling matrix M(x), with p'' = M(x) w + b(x)",
         rf"M = {sp.latex(D.decoupling_matrix)},\quad \det M = {sp.latex(D.determinant)}"),
        ("Linearizing feedback rho (p'' = a)", eqs(D.feedback.items())),
        ("Wheel speeds", eqs(D.actuator_inverse.items())),
    ]
    for chart in D.charts:
        pairs = [(k, v) for k, v in chart.state.items() if k not in D.plant.flat_output]
        pairs += list(chart.inputs.items()) + list(chart.actuators.items())
        domain = ", ".join(f"{sp.latex(s)} {'>' if sign > 0 else '<'} 0" for s, sign in chart.signs.items())
        out.append((f"Flat maps, {chart.name} chart (${domain}$)", eqs(pairs)))
    return out


def article_checks_markdown(summary: dict) -> str:
    """The article checks of :func:`derivation_summary` as a Markdown table."""
    rows = ["| equation | holds on | fails on | note |", "|---|---|---|---|"]
    for c in summary["article_checks"]:
        rows.append(f"| {c['equation']} | {', '.join(c['holds_on']) or '-'} | "
                    f"{', '.join(c['fails_on']) or '-'} | {c['note']} |")
    return "\n".join(rows)
