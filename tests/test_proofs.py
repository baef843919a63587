"""The three symbolic proofs hold for the DDWMR, fail when the derivation is wrong."""

import dataclasses

import pytest
import sympy as sp

from flatdesign.plants import ddwmr
from flatdesign.plants import ddwmr_article as article
from flatdesign.symbolic import proofs

PROOFS = ("condition1", "condition2", "flat_output_roundtrip")


@pytest.mark.parametrize("name", PROOFS)
def test_proofs_hold_for_ddwmr(ddwmr_derivation, name):
    result = proofs.verify(ddwmr_derivation)[name]
    assert result.holds, result.details
    for key, value in result.details.items():
        if key.startswith("chart_"):
            assert value is True or all(value.values())


@pytest.mark.parametrize("name", PROOFS)
def test_proofs_hold_for_dynamic_model(dynamic_derivation, name):
    assert proofs.verify(dynamic_derivation)[name].holds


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


def test_condition1_fails_for_a_non_invertible_feedback(ddwmr_derivation):
    D = ddwmr_derivation
    ax, _ = D.command
    broken = dataclasses.replace(D, feedback={ddwmr.a_t: ax, ddwmr.omega: ax / ddwmr.u})
    assert not proofs.condition1(broken).holds


def test_roundtrip_fails_for_a_wrong_chart(ddwmr_derivation):
    D = ddwmr_derivation
    wrong = []
    for chart in D.charts:
        state = dict(chart.state)
        state[ddwmr.theta] = state[ddwmr.theta] + sp.pi / 2
        wrong.append(dataclasses.replace(chart, state=state))
    assert not proofs.flat_output_roundtrip(dataclasses.replace(D, charts=tuple(wrong))).holds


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
