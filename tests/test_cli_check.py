"""``flatdesign check``: verdicts, JSON output and exit codes."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from numpy.testing import assert_allclose

from flatdesign.cli import main
from flatdesign.limits import MAX_ORDER

ROOT = Path(__file__).resolve().parents[1]


def run_json(capsys, *args):
    code = main(["check", "--json", *args])
    out = capsys.readouterr().out
    return code, json.loads(out)


@pytest.mark.parametrize("args, code, c1, c2", [
    (["--pd", "2", "2"], 0, True, True),
    (["--pd", "1", "0.5"], 1, True, False),
    (["--pd", "1.25", "1"], 1, True, False),  # touches 1 exactly: fails
    (["--pid", "3", "1", "3"], 0, True, True),
    (["--num", "-1", "-2", "--den", "1", "-1"], 1, False, True),
    (["--tf", "-(2 + 2*s)"], 0, True, True),
    (["--tf=-(1 + 0.5*s)"], 1, True, False),
    (["--num", "2", "0", "-2", "--den", "1", "-1"], 1, False, True),  # hidden pole at s = 1
    (["--tf=-(2501/100 + s/5)"], 1, True, False),  # minimum exactly 1: equality fails
    (["--pd", "25.01", "0.2"], 1, True, False),  # the same G, typed as decimals: read exactly
    (["--order", "3", "--poles", "2"], 0, True, True),
    (["--order", "3", "--chain", "8", "12", "6"], 0, True, True),
    (["--order", "3", "--chain", "1", "1", "1"], 1, False, False),  # s^3 + s^2 + s + 1: poles on the axis
    (["--order", "4", "--poles", "1.5", "--integral"], 0, True, True),
    (["--order", "1", "--chain", "1"], 1, True, False),  # |iw + 1| >= 1, equal at w = 0
    (["--order", "2", "--chain", "2", "2", "--ki", "1"], 0, True, True),
    (["--order", "3", "--tf=-(8 + 12*s + 6*s**2)"], 0, True, True),
])
def test_json_verdicts_and_exit_codes(capsys, args, code, c1, c2):
    got, data = run_json(capsys, *args)
    assert got == code
    assert data["criterion1"] is c1 and data["criterion2"] is c2
    assert isinstance(data["criterion2_min"], float) and isinstance(data["criterion2_omega"], float)
    assert all(len(p) == 2 for p in data["closed_loop_poles"])


def test_json_numbers_for_pd(capsys):
    _, data = run_json(capsys, "--pd", "2", "2")
    assert data["order"] == 2
    assert data["criterion2_min"] == pytest.approx(2.0, rel=1e-12)
    assert_allclose(sorted(data["closed_loop_poles"]), [[-1.0, -1.0], [-1.0, 1.0]], rtol=1e-12)
    assert data["num"] == [-2.0, -2.0] and data["den"] == [1.0]
    assert "linear" in data["saturation_note"] and "e'" in data["derivative_note"]


def test_order_three_poles_example(capsys):
    # G = -(8 + 12 s + 6 s^2): all three error poles at -2, minimum 8 at w = 0.
    code, data = run_json(capsys, "--order", "3", "--poles", "2")
    assert code == 0 and data["order"] == 3
    assert data["num"] == [-6.0, -12.0, -8.0] and data["den"] == [1.0]
    assert data["criterion2_min"] == 8.0 and data["criterion2_omega"] == 0.0
    assert data["pole_multiplicities"] == [[-2.0, 0.0, 3]]
    assert "improper by up to 2 degree" in data["derivative_note"]


def test_poles_with_integral_and_chain_with_ki_agree(capsys):
    _, a = run_json(capsys, "--order", "2", "--poles", "3", "--integral")
    _, b = run_json(capsys, "--pid", "27", "27", "9")
    _, c = run_json(capsys, "--chain", "27", "9", "--ki", "27")
    assert a["num"] == b["num"] == c["num"] and a["den"] == b["den"] == c["den"]
    assert a["pole_multiplicities"] == [[-3.0, 0.0, 3]]


def test_minimum_does_not_underflow(capsys):
    _, data = run_json(capsys, "--pd", "1e-170", "1")
    assert data["criterion2_min"] == 1e-170 and data["criterion2"] is False


def test_text_prints_multiplicities_and_sensible_numbers(capsys):
    assert main(["check", "--order", "3", "--poles", "2"]) == 0
    out = capsys.readouterr().out
    assert "closed-loop poles: -2 (multiplicity 3) (rad/s)" in out
    assert "G(s) = (-6 s^2 - 12 s - 8) / (1), order 3" in out
    assert "Criterion 2 (|(iw)^3 - G(iw)| > 1): PASS" in out and "minimum 8 at w = 0 rad/s" in out
    assert "Note: both criteria are linear" in out and "improper by up to 2 degree" in out
    assert main(["check", "--pd", "3.26", "0.1"]) == 1
    out = capsys.readouterr().out
    assert "(-0.1 s - 3.26)" in out and "3.2600000000000002" not in out
    assert "closed-loop poles: -0.05 +/- 1.80485j" in out


def test_text_verdict_explains_each_criterion(capsys):
    assert main(["check", "--pd", "1", "0.5"]) == 1
    out = capsys.readouterr().out
    assert "Criterion 1 (stable error dynamics): PASS" in out
    assert "Criterion 2 (|G(iw) + w^2| > 1): FAIL" in out
    assert "minimum 0.484123" in out and "NOT certified" in out
    assert "closed-loop poles: -0.25 +/- 0.968246j" in out


def test_text_verdict_reports_cancellation(capsys):
    assert main(["check", "--num", "2", "0", "-2", "--den", "1", "-1"]) == 1
    assert "cancellation" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--pd", "1", "nan"], "--pd expects finite numbers, got 'nan'"),
    (["--pd", "1", "abc"], "--pd expects numbers, got 'abc'"),
    (["--pid", "1", "inf", "1"], "--pid expects finite"),
    (["--num", "1", "--den", "x"], "--den expects numbers"),
    (["--num", "1", "0", "0", "--den", "1"], "second derivative"),
    (["--num", "1", "--den", "0"], "zero polynomial"),
    (["--num", "1e308", "1e308", "--den", "1e-308"], "leading denominator coefficient"),
    (["--num", "1"], "--num needs --den"),
    (["--pd", "1", "1", "--den", "1"], "--den is only valid together with --num"),
    (["--tf", "__import__('os').system('true')"], "function calls are not allowed"),
    (["--tf", "s**2"], "second derivative"),
    (["--order", "3", "--tf", "s**3"], "at most order - 1 = 2 degree(s) for order 3"),
    (["--order", "1", "--pd", "1", "1"], "for order 1 G must be proper"),
    (["--order", "0", "--pd", "1", "1"], f"--order expects an integer from 1 to {MAX_ORDER}, got '0'"),
    (["--order", str(MAX_ORDER + 1), "--pd", "1", "1"], f"from 1 to {MAX_ORDER}, got '{MAX_ORDER + 1}'"),
    (["--order", "x", "--pd", "1", "1"], "--order expects an integer"),
    (["--order", "\u0663", "--pd", "1", "1"], "--order expects an integer"),
    (["--pd", "\u0663", "1"], "--pd expects numbers (ASCII"),
    (["--pd", "1" * 300, "1"], "at most 200 characters"),
    (["--pd", "1e-99999", "1"], "too large or too finely specified"),
    (["--pd", "1e-400", "1"], "underflow"),
    (["--order", "3", "--chain", "1", "2"], "--chain expects R = 3 gains (K0 ... K2) for --order 3, got 2"),
    (["--chain", "1", "2", "--ki", "nan"], "--ki expects finite"),
    (["--pd", "1", "1", "--ki", "1"], "--ki is only valid together with --chain"),
    (["--pd", "1", "1", "--integral"], "--integral is only valid together with --poles"),
    (["--poles", "0"], "--poles expects LAMBDA > 0"),
    (["--num"] + ["1"] * 800 + ["--den", "1"], "at most 21 coefficients"),
    (["--num"] + ["1"] * 22 + ["--den", "1"], "num: expected a degree of at most MAX_DEGREE = 20, got 21"),
])
def test_bad_input_exits_2_with_one_line(capsys, args, message):
    assert main(["check", *args]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and lines[0].startswith("flatdesign check: error:")


@pytest.mark.parametrize("args", [[], ["--pd", "1"], ["--pd", "1", "2", "--pid", "1", "2", "3"]])
def test_argparse_errors_exit_2(capsys, args):
    with pytest.raises(SystemExit) as info:
        main(["check", *args])
    assert info.value.code == 2


def test_subprocess_bad_input_has_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "flatdesign", "check", "--tf", "s.__class__"],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "attribute access is not allowed" in proc.stderr


def test_subprocess_pass_exit_0():
    proc = subprocess.run([sys.executable, "-m", "flatdesign", "check", "--json", "--pd", "2", "2"],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0 and json.loads(proc.stdout)["criterion2"] is True


# --------------------------------------------------------------------------- --design: the design's own loop, sampled too

def test_check_design_certifies_continuous_and_sampled(capsys):
    from flatdesign.cli import main
    assert main(["check", "--design", "default", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["plant"] == "ddwmr" and out["order"] == 2 and out["sample_time"] == 0.01
    assert out["continuous"]["criterion2_min"] == pytest.approx(23.38, abs=0.01)
    sampled = out["sampled"]
    assert sampled["criterion1"] and sampled["criterion2"]
    # sampled at 100 Hz the minimum sits slightly below the continuous one, near the same frequency
    assert 0.9 * out["continuous"]["criterion2_min"] < sampled["criterion2_min"] < out["continuous"]["criterion2_min"]
    assert sampled["criterion2_omega"] == pytest.approx(out["continuous"]["criterion2_omega"], rel=0.05)


def test_check_design_at_the_plants_order(capsys):
    from flatdesign.cli import main
    assert main(["check", "--design", "dynamic", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["order"] == 3


def test_check_design_fails_when_only_the_sampled_loop_fails(tmp_path, capsys):
    """A loop certified in continuous time but sampled too slowly fails --design (exit 1), naming it."""
    from importlib import resources

    from flatdesign.cli import main
    text = (resources.files("flatdesign") / "designs" / "paper.toml").read_text()
    text = text.replace("kp = 0.0523", "kp = 1.2").replace("kd = 1.859", "kd = 1.2").replace(
        "sample_time = 0.01", "sample_time = 0.5")
    path = tmp_path / "slow.toml"
    path.write_text(text)
    assert main(["check", "--design", str(path)]) == 1
    out = capsys.readouterr().out
    assert "Criterion 2 (|G(iw) + w^2| > 1): PASS" in out and "Sampled Criterion 2" in out and "FAIL" in out


def test_check_region_needs_a_design(capsys):
    from flatdesign.cli import main
    assert main(["check", "--pd", "2", "2", "--region"]) == 2
    assert "--region needs --design" in capsys.readouterr().err
    assert main(["check", "--design", "default", "--order", "3"]) == 2
    capsys.readouterr()


def test_region_of_attraction_finds_the_saturation_limit():
    """The certified but saturating (s + 3)^4 loop diverges from the default start: the region ends below it."""
    import dataclasses

    from flatdesign.simulation.design import load_design
    from flatdesign.simulation.region import region_of_attraction
    design = load_design("default")
    fast = dataclasses.replace(design, controller=dataclasses.replace(
        design.controller, type="polynomial", num=(-108.0, -81.0), den=(1.0, 12.0, 54.0)))
    assert fast.controller.certificate.ok
    region = region_of_attraction(fast, position_max=0.4, heading_max=0.0, levels=4, bearings=4, duration=30.0)
    assert region.first_failure is not None and region.position_offset_m < 0.4
    good = region_of_attraction(design, position_max=0.4, heading_max=0.5, levels=2, bearings=4, duration=30.0)
    assert good.first_failure is None and good.position_offset_m == 0.4 and good.runs == 2 * 4 * 3
