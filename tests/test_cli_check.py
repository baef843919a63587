"""``flatdesign check``: verdicts, JSON output and exit codes."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from numpy.testing import assert_allclose

from flatdesign.cli import main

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
])
def test_json_verdicts_and_exit_codes(capsys, args, code, c1, c2):
    got, data = run_json(capsys, *args)
    assert got == code
    assert data["criterion1"] is c1 and data["criterion2"] is c2
    assert isinstance(data["criterion2_min"], float) and isinstance(data["criterion2_omega"], float)
    assert all(len(p) == 2 for p in data["closed_loop_poles"])


def test_json_numbers_for_pd(capsys):
    _, data = run_json(capsys, "--pd", "2", "2")
    assert data["criterion2_min"] == pytest.approx(2.0, rel=1e-12)
    assert_allclose(sorted(data["closed_loop_poles"]), [[-1.0, -1.0], [-1.0, 1.0]], rtol=1e-12)
    assert data["num"] == [-2.0, -2.0] and data["den"] == [1.0]


def test_text_verdict_explains_each_criterion(capsys):
    assert main(["check", "--pd", "1", "0.5"]) == 1
    out = capsys.readouterr().out
    assert "Criterion 1 (stable error dynamics): PASS" in out
    assert "Criterion 2 (|G(iw) + w^2| > 1): FAIL" in out
    assert "minimum 0.484123" in out and "NOT certified" in out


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
