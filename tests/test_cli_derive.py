"""``flatdesign derive``: JSON keys, verdicts and exit code, for every built-in plant."""

import dataclasses
import json
import subprocess
import sys

import pytest
import sympy as sp

from flatdesign import registry
from flatdesign.cli import main
from flatdesign.plants import car

PROOFS = ("condition1", "condition2", "flat_output_roundtrip")


def test_derive_json(capsys):
    code = main(["derive", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["plant"] == "ddwmr"  # the default plant
    for key in PROOFS:
        assert out["verified"][key] is True
    assert out["feedback_rho"]["a_t"] == "a_x*cos(theta) + a_y*sin(theta)"
    assert set(out["flat_maps"]) == {"forward", "reverse"}
    assert any(c["name"] == "tangential_acceleration" and c["fails_on"] == ["reverse"]
               for c in out["article_checks"])


@pytest.mark.parametrize("name", ["ddwmr_dynamic", "car"])
def test_derive_json_for_each_plant(capsys, name):
    code = main(["derive", "--plant", name, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["plant"] == name
    model = registry.get(name)
    assert list(out["parameters"]) == [p.key for p in model.parameters]
    expected = PROOFS + (("held_input_flow",) if model.plant.held_flow is not None else ())
    assert out["verified"] == {**{k: True for k in expected}, "casadi_matches_sympy": True}
    for key in expected:
        assert out["proofs"][key]["status"] == "proved" and out["proofs"][key]["counterexample"] is None
    assert (out["held_input_flow"] is None) == (model.plant.held_flow is None)
    assert out["article_checks"] == []  # only the DDWMR has a paper to compare with
    assert out["actuator_inputs"] == [str(a) for a in model.plant.actuator_inputs]
    assert set(out["actuator_limits"]) == set(out["actuator_inputs"])
    if name == "car":
        _car_specifics(out)


def _car_specifics(out):
    assert out["actuator_inverse"]["delta"] == "atan(L*kappa)"
    assert out["flat_maps"]["forward"]["domain"] == "u > 0, delta in (-pi/2, pi/2)"
    assert out["flat_maps"]["reverse"]["domain"] == "u < 0, delta in (-pi/2, pi/2)"
    assert out["saturation"] == "clip" and "floor 0.05 m/s" in out["singularity_guard"]


def test_derive_text(capsys):
    assert main(["derive"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("plant: ddwmr")
    assert "[PROVED] condition1" in text and "NOT PROVED" not in text and "REFUTED" not in text


def test_a_wrong_plant_is_refuted_and_exits_1(capsys):
    """A car whose forward chart points the heading backwards: REFUTED with its counterexample, exit 1."""
    good = car.plant()
    wrong_forward = dataclasses.replace(good.charts[0], state={**good.charts[0].state,
                                                               car.theta: good.charts[1].state[car.theta]})
    wrong = dataclasses.replace(good, name="wrong_car", charts=(wrong_forward, good.charts[1]))
    model = dataclasses.replace(car.MODEL, name="wrong_car", flat_plant=lambda: wrong)
    registry.register(model)
    try:
        assert main(["derive", "--plant", "wrong_car"]) == 1
    finally:
        registry.unregister("wrong_car")
    text = capsys.readouterr().out
    assert "[REFUTED] flat_output_roundtrip" in text
    assert "counterexample (chart forward:" in text
    assert "[PROVED] condition1" in text  # rho does not depend on the charts' heading


@pytest.mark.parametrize("argv, hint", [
    (["derive", "--plant", "kar"], "did you mean 'car'?"),
    (["derive", "--plant", "ddwmr_dynamc", "--json"], "did you mean 'ddwmr_dynamic'?"),
    (["derive", "--plant", "x" * 500], f"expected one of {', '.join(registry.BUILTIN_PLANTS)}, got"),
])
def test_unknown_plant_is_one_line_exit_2(capsys, argv, hint):
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert captured.out == ""
    assert len(err) == 1 and hint in err[0] and "plant" in err[0]
    assert len(err[0]) < 300  # the user's text is cut, not echoed whole


def test_unknown_plant_subprocess_has_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "flatdesign", "derive", "--plant", "kar"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.strip() == (f"flatdesign derive: error: plant: expected one of "
                                   f"{', '.join(registry.BUILTIN_PLANTS)}, got 'kar' (did you mean 'car'?)")


def test_unknown_option_exits_2_without_traceback():
    proc = subprocess.run([sys.executable, "-m", "flatdesign", "derive", "--bogus"],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_no_command_is_one_line_exit_2(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a command is required" in err[0] and "derive" in err[0]


def test_help_lists_the_plants(capsys):
    with pytest.raises(SystemExit):
        main(["derive", "--help"])
    assert "ddwmr, ddwmr_dynamic, car" in capsys.readouterr().out


def test_sympy_is_not_fed_user_text(monkeypatch, capsys):
    """The plant name is looked up in the registry, never parsed."""
    def refuse(*args, **kwargs):
        raise AssertionError("sympify called on user text")
    monkeypatch.setattr(sp, "sympify", refuse)
    monkeypatch.setattr(sp, "parse_expr", refuse, raising=False)
    assert main(["derive", "--plant", "__import__('os')"]) == 2
