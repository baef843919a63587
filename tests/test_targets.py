"""The built-in designs meet their targets (brief) and reproduce the article (paper)."""

import pytest

from flatdesign.simulation.design import load_design
from flatdesign.simulation.metrics import simulation_metrics
from flatdesign.simulation.simulator import simulate

ARTICLE_MAX_ERROR_M = 0.28
ARTICLE_SETTLING_S = 120.0
PAPER_REL_TOL = 0.10


@pytest.fixture(scope="module")
def metrics():
    return {name: simulation_metrics(simulate(load_design(name))) for name in ("default", "paper")}


def test_default_targets(metrics):
    m = metrics["default"]
    assert m["max_error_m"] <= 0.31
    assert m["settling_time_s"] <= 10.0
    assert m["steady_state_mean_error_m"] <= 1e-4
    assert m["actuator_limit_respected"]


def test_paper_reproduces_article(metrics):
    m = metrics["paper"]
    assert m["max_error_m"] == pytest.approx(ARTICLE_MAX_ERROR_M, rel=PAPER_REL_TOL)
    assert m["settling_time_s"] == pytest.approx(ARTICLE_SETTLING_S, rel=PAPER_REL_TOL)
    assert m["steady_state_mean_error_m"] < 0.01


def test_certification_verdicts():
    assert load_design("default").controller.certificate.ok
    cert = load_design("paper").controller.certificate
    assert cert.criterion1 and not cert.criterion2
