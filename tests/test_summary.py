"""The derivation summary is generic: any plant, its own extras, CasADi checked against SymPy on its domain."""

import ast
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import flatdesign
from flatdesign import registry
from flatdesign.report import derivation as summary
from flatdesign.symbolic.casadi_bridge import make_function
from flatdesign.symbolic.derivation import derive_model

PACKAGE = Path(flatdesign.__file__).parent
GENERIC = [PACKAGE / "symbolic" / name for name in ("proofs.py", "derivation.py", "plant.py", "casadi_bridge.py")] + [
    PACKAGE / "report" / "derivation.py", PACKAGE / "commands" / "derive.py"]


@pytest.mark.parametrize("path", GENERIC, ids=lambda p: p.name)
def test_generic_modules_import_and_name_no_plant(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            names = [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                assert node.value not in registry.BUILTIN_PLANTS, f"{path.name} names the plant {node.value!r}"
            continue
        for name in names:
            assert not name.startswith("flatdesign.plants."), f"{path.name} imports {name}"
            assert not name.startswith("flatdesign.control"), f"{path.name} imports {name}"


@pytest.mark.parametrize("name", registry.BUILTIN_PLANTS)
def test_casadi_matches_sympy_for_every_plant(name):
    assert summary.casadi_consistency(name, samples=16)


def test_casadi_check_sees_a_wrong_translation(monkeypatch):
    """Mutation: CasADi built from a perturbed rho must be caught."""
    def perturbed(fn_name, inputs, outputs, sx=True):
        (out_name, exprs), *rest = outputs
        return make_function(fn_name, inputs, [(out_name, [exprs[0] * (1 + sp.Rational(1, 10**6)), *exprs[1:]]),
                                               *rest], sx)
    monkeypatch.setattr(summary, "make_function", perturbed)
    assert not summary.casadi_consistency("car", samples=8)


def test_casadi_check_samples_each_chart_domain(monkeypatch):
    """The samples respect the charts: signed states on their side, interval states inside."""
    seen = []
    real = summary.make_function

    def spy(fn_name, inputs, outputs, sx=True):
        fn = real(fn_name, inputs, outputs, sx)

        class Wrapped:
            def call(self, args):
                seen.append(np.asarray(args[0], float).ravel())
                return fn.call(args)
        return Wrapped()
    monkeypatch.setattr(summary, "make_function", spy)
    assert summary.casadi_consistency("car", samples=20)
    u = np.array([x[3] for x in seen])  # (p_x, p_y, theta, u)
    assert (u[:10] >= summary.DOMAIN_MIN).all() and (u[10:] <= -summary.DOMAIN_MIN).all()


def test_article_checks_only_through_the_extras(replace_extras):
    model = registry.get("ddwmr")
    replace_extras(model, article_checks=lambda D: ())
    assert summary.derivation_summary(model)["article_checks"] == []


@pytest.mark.parametrize("name", registry.BUILTIN_PLANTS)
def test_latex_equations_cover_the_pipeline(name):
    model = registry.get(name)
    labels = [label for label, _ in summary.latex_equations(model)]
    assert labels[0].startswith(f"Plant model ({name})")
    actuated = model.plant.actuators is not None  # else the plant inputs are the actuators
    assert any(label.startswith("Actuated model") for label in labels) is actuated
    assert any(label.startswith("Prolonged system") for label in labels)
    assert any(label.startswith("Decoupling matrix") for label in labels)
    assert ("Actuator inverse" in labels) is actuated
    assert sum(label.startswith("Flat maps") for label in labels) == len(model.plant.charts)
    for _, tex in summary.latex_equations(model):
        assert tex.count("{") == tex.count("}")


def test_summary_accepts_a_derivation_and_a_name():
    D = derive_model(registry.get("ddwmr"))
    assert summary.resolve(D)[0] is registry.get("ddwmr")
    assert summary.resolve("car")[1] is derive_model(registry.get("car"))
    assert summary.resolve(None)[0].name == registry.BUILTIN_PLANTS[0]
