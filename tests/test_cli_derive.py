"""``flatdesign derive``: JSON keys, verdicts and exit code."""

import json
import subprocess
import sys

from flatdesign.cli import main


def test_derive_json(capsys):
    code = main(["derive", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in ("condition1", "condition2", "flat_output_roundtrip"):
        assert out["verified"][key] is True
    assert out["feedback_rho"]["a_t"] == "a_x*cos(theta) + a_y*sin(theta)"
    assert set(out["flat_maps"]) == {"forward", "reverse"}
    assert any(c["name"] == "tangential_acceleration" and c["fails_on"] == ["reverse"]
               for c in out["article_checks"])


def test_derive_text(capsys):
    assert main(["derive"]) == 0
    text = capsys.readouterr().out
    assert "[PROVED] condition1" in text and "NOT PROVED" not in text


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
