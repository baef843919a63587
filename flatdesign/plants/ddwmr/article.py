"""The article's own formulas, checked against the derivation.

Where the article (``shared/seed-article.txt``) and a proof disagree, the proof
wins. Each :class:`ArticleCheck` says on which charts (forward ``u > 0``,
reverse ``u < 0``) one of the article's formulas agrees with the derivation,
and what the difference is where it does not. The toolkit itself always uses
the derived formulas, which hold on the whole domain.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from flatdesign.plants.ddwmr import description as ddwmr
from flatdesign.symbolic.derivation import Derivation
from flatdesign.symbolic.plant import jet_symbol
from flatdesign.symbolic.proofs import chart_substitution, is_identically_zero


@dataclass(frozen=True)
class ArticleCheck:
    name: str
    equation: str
    holds_on: tuple
    fails_on: tuple
    note: str

    def to_dict(self):
        return {"name": self.name, "equation": self.equation, "holds_on": list(self.holds_on),
                "fails_on": list(self.fails_on), "note": self.note}


def _T(vx, vy, ax, ay):
    """Article eq. (30): projection of a on v, with T = 0 at v = 0."""
    norm = sp.sqrt(vx**2 + vy**2)
    return sp.Piecewise(((vx * ax + vy * ay) / norm, norm > 0), (0, True))


def _Omega(vx, vy, ax, ay):
    """Article eq. (34): angular rate of v, with Omega = 0 at v = 0."""
    norm2 = vx**2 + vy**2
    return sp.Piecewise(((vx * ay - vy * ax) / norm2, norm2 > 0), (0, True))


def _compare(D: Derivation, name, equation, article_expr, derived_expr, note_fail, note_ok):
    holds, fails, diffs = [], [], []
    for chart in D.charts:
        subs = chart_substitution(chart)
        diff = sp.simplify((article_expr - derived_expr).subs(subs))
        if is_identically_zero(diff):
            holds.append(chart.name)
        else:
            fails.append(chart.name)
            diffs.append(f"{chart.name}: article - derived = {diff}")
    note = note_ok if not fails else note_fail + " (" + "; ".join(diffs) + ")"
    return ArticleCheck(name, equation, tuple(holds), tuple(fails), note)


def checks(D: Derivation) -> tuple[ArticleCheck, ...]:
    """Compare the article's formulas with the DDWMR derivation ``D``, chart by chart."""
    th, u = ddwmr.theta, ddwmr.u
    ax, ay = D.command
    vx, vy = u * sp.cos(th), u * sp.sin(th)  # pi(theta, u), article eq. (23)
    out = [
        _compare(D, "tangential_acceleration", "eqs. (29)-(30): a_t = T(pi(theta, u), a)",
                 _T(vx, vy, ax, ay), D.feedback[ddwmr.a_t],
                 "holds only for forward driving: T projects a on the velocity, whose direction is "
                 "-n(theta) when u < 0; flatdesign uses a_t = n(theta) . a, valid for every u",
                 "holds on every chart"),
        _compare(D, "angular_velocity", "eqs. (33)-(34): omega = Omega(pi(theta, u), a)",
                 _Omega(vx, vy, ax, ay), D.feedback[ddwmr.omega],
                 "fails on some charts", "holds on every chart (u != 0)"),
    ]
    # Eq. (16) with the article's labels, compared with our right-handed wheels.
    v, om, r, dd = ddwmr.v, ddwmr.omega, ddwmr.r, ddwmr.d
    article_phi_L = (v + dd * om / 2) / r
    same_as_right = is_identically_zero(article_phi_L - D.actuator_inverse[ddwmr.w_R])
    same_as_left = is_identically_zero(article_phi_L - D.actuator_inverse[ddwmr.w_L])
    out.append(ArticleCheck(
        "wheel_labels", "eqs. (12), (15), (16): theta' = r (phi_L' - phi_R') / d",
        ("all",) if same_as_right else (), () if same_as_right else ("all",),
        "the article's 'left' wheel is flatdesign's right wheel w_R (and vice versa): flatdesign uses "
        "the right-handed theta' = r (w_R - w_L) / d" if same_as_right and not same_as_left
        else "unexpected: wheel relation does not match either label"))
    # Eqs. (21)-(22): the two charts of the flat inverse.
    pxd, pyd = jet_symbol(ddwmr.p_x, 1), jet_symbol(ddwmr.p_y, 1)
    fwd = {c.name: c for c in D.charts}
    eq21 = is_identically_zero(sp.cos(fwd["forward"].state[th]) - sp.cos(sp.atan2(pyd, pxd)))
    eq22 = (is_identically_zero(sp.cos(fwd["reverse"].state[th]) - sp.cos(sp.atan2(pyd, pxd) + sp.pi))
            and is_identically_zero(sp.sin(fwd["reverse"].state[th]) - sp.sin(sp.atan2(pyd, pxd) + sp.pi)))
    out.append(ArticleCheck(
        "flat_inverse_charts", "eqs. (21)-(22): mu+ and mu-",
        tuple(n for n, ok in (("forward", eq21), ("reverse", eq22)) if ok),
        tuple(n for n, ok in (("forward", eq21), ("reverse", eq22)) if not ok),
        "mu- gives theta = atan2(v_y, v_x) + pi, outside (-pi, pi]; flatdesign uses the equal angle "
        "atan2(-v_y, -v_x) in (-pi, pi]"))
    # Eq. (37): open-loop point mass p'' = p_d''. The solution is
    # p = p_d + (p0 - p_d(0)) + (v0 - p_d'(0)) t; the article prints the offsets with flipped signs.
    t, p0, v0 = sp.symbols("t p0 v0", real=True)
    pd = sp.Function("p_d")
    article = pd(t) + (pd(0) - p0) + (sp.diff(pd(t), t).subs(t, 0) - v0) * t
    initial_ok = is_identically_zero(article.subs(t, 0) - p0)
    out.append(ArticleCheck(
        "open_loop_solution", "eq. (37)",
        ("all",) if initial_ok else (), () if initial_ok else ("all",),
        "the printed solution does not satisfy p(0) = p0 unless p0 = p_d(0): the offsets must read "
        "(p0 - p_d(0)) + (v0 - p_d'(0)) t" if not initial_ok else "holds"))
    return tuple(out)
