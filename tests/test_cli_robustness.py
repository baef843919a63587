"""The CLI contract for hostile input: one line on stderr and exit 2, never a traceback, never a hang.

In-process cases (fast) cover the breadth; subprocess cases check what only a real process shows:
tracebacks, file descriptor 2, closed and full stdout, FIFOs that would block.
"""

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from flatdesign import cli
from flatdesign.commands import derive as derive_command
from flatdesign.errors import ParameterError

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TOML = (ROOT / "flatdesign" / "designs" / "default.toml").read_text()
TIMEOUT_S = 120  # a FIFO read would hang until this kills it


def _flatdesign(*argv, stdout=subprocess.PIPE, env=None):
    return subprocess.run([sys.executable, "-m", "flatdesign", *argv], stdout=stdout, stderr=subprocess.PIPE,
                          text=True, cwd=ROOT, timeout=TIMEOUT_S, env=env)


def _one_line(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _main_exit(argv, capsys):
    try:
        code = cli.main(argv)
    except SystemExit as exc:  # argparse errors exit from the parser
        code = exc.code
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _design(tmp_path, old=None, new=None, name="d.toml", prefix=b""):
    text = DEFAULT_TOML if old is None else DEFAULT_TOML.replace(old, new, 1)
    assert old is None or old in DEFAULT_TOML
    p = tmp_path / name
    p.write_bytes(prefix + text.encode())
    return str(p)


def _bad_inputs(tmp_path):
    """(argv, needle) for every kind of bad input the issue lists, built in ``tmp_path``."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    deep_toml = tmp_path / "deep.toml"
    deep_toml.write_text("x = " + "[" * 3000 + "]" * 3000)
    dotted = tmp_path / "dotted.toml"
    dotted.write_text(".".join(["a"] * 100_000) + " = 1\n")
    deep_json = tmp_path / "deep.json"
    deep_json.write_text("[" * 100_000 + "]" * 100_000)
    huge_runs = tmp_path / "huge.json"
    huge_runs.write_text(json.dumps({"fingerprint": "0" * 16, "seed": 0, "runs_total": 10**9, "records": []}))
    long_name = "a" * 300
    return [
        (["simulate", "--design", str(tmp_path / long_name)], "File name too long"),
        (["sweep", "--output", str(tmp_path / long_name), "--runs", "1"], "File name too long"),
        (["sweep", "--merge", str(tmp_path / long_name)], "File name too long"),
        (["simulate", "--plot", str(tmp_path / long_name / "x")], "File name too long"),
        (["sweep", "--runs", "99999999999999999999"], "runs: expected an integer in [1, 10000000]"),
        (["sweep", "--runs", "1000000000"], "runs: expected an integer in [1, 10000000], got 1000000000"),
        (["sweep", "--runs", "1" * 5001], "at most 40 digits"),
        (["sweep", "--runs", "\u0663"], "expected an integer in ASCII digits, got '\u0663'"),
        (["sweep", "--seed", "\uff11"], "ASCII"),  # fullwidth digit one
        (["sweep", "--duration", "\u0661.5"], "decimal number in ASCII"),
        (["sweep", "--duration", "1_0"], "decimal number in ASCII"),
        (["sweep", "--duration", "1e400"], "finite"),
        (["sweep", "--workers", "100000"], "workers"),
        (["sweep", "--seed", str(2**64)], "seed"),
        (["simulate", "--design", str(deep_toml)], "nested at most 32 deep"),
        (["simulate", "--design", str(dotted)], "dotted keys of at most 32 parts"),
        (["simulate", "--design", _design(tmp_path, "duration = 300.0", "duration = " + "1" * 5001,
                                          "digits.toml")], "4300 digits"),
        (["simulate", "--design", _design(tmp_path, "sample_time = 0.01", "sample_time = 1e300", "ts.toml")],
         "sample"),
        (["sweep", "--merge", str(deep_json)], "nested at most 32 deep"),
        (["sweep", "--merge", str(huge_runs)], "runs_total: expected an integer in 1..10000000"),
        (["sweep", "--chunk", ""], "chunk: expected i/n"),
        (["sweep", "--chunk", "\u0661/\u0662"], "chunk: expected i/n"),
        (["sweep", "--output", "", "--runs", "1"], "output: expected a file path, got an empty string"),
        (["simulate", "--plot", ""], "plot: expected a directory path, got an empty string"),
        (["simulate", "--design", ""], "got an empty string"),
        (["sweep", "--merge", ""], "merge: expected a file path, got an empty string"),
        (["simulate", "--design", str(fifo)], "expected a regular file, got a FIFO (named pipe)"),
        (["simulate", "--design", "/dev/zero"], "expected a regular file, got a character device"),
        (["simulate", "--design", str(tmp_path)], "expected a regular file, got a directory"),
        (["sweep", "--merge", "/dev/zero"], "got a character device"),
        (["sweep", "--merge", str(fifo)], "got a FIFO"),
        (["sweep", "--verify", "3"], "verify: expected --merge"),
        (["sweep", "--merge", str(huge_runs), "--verify", "0"], "verify"),
        (["check", "--pd", "1", "-1e400"], "finite"),
        (["sweep", "--merge", str(tmp_path / "a\nb.json")], "a\\nb.json"),  # the newline is escaped
    ]


def test_every_bad_input_is_one_line_exit_2_in_process(tmp_path, capsys):
    for argv, needle in _bad_inputs(tmp_path):
        code, out, err = _main_exit(argv, capsys)
        assert code == 2, (argv, err)
        line = _one_line(err)
        assert needle in line, (argv, line)
        assert line.startswith("flatdesign"), line


def test_bad_inputs_in_real_processes(tmp_path):
    """A sample in subprocesses: no traceback reaches stderr, no FIFO or device blocks the process."""
    cases = dict((argv[0] + " " + needle, (argv, needle)) for argv, needle in _bad_inputs(tmp_path))
    picked = ["simulate File name too long",  # a traceback before
              "sweep runs: expected an integer in [1, 10000000], got 1000000000",  # a MemoryError before
              "sweep got a FIFO"]  # a hang before
    for key in picked:
        argv, needle = cases[key]
        proc = _flatdesign(*argv)
        assert proc.returncode == 2 and needle in _one_line(proc.stderr), (argv, proc.stderr)


def test_utf8_bom_design_is_accepted(tmp_path, capsys):
    path = _design(tmp_path, "duration = 300.0", "duration = 2.0", prefix=b"\xef\xbb\xbf")
    code, out, err = _main_exit(["simulate", "--design", path, "--json"], capsys)
    assert code == 0 and err == "" and json.loads(out)["design"] == "default"


@pytest.mark.parametrize("argv, expect", [
    (["--num", "-1e-05", "-2", "--den", "1"], [-1e-05, -2.0]),
    (["--pd", "1e-3", "-2e-1"], [0.2, -0.001]),          # G = -(kp + kd s): num = [-kd, -kp]
    (["--pd", "-.5", "-1E+1"], [10.0, 0.5]),
    (["--pid", "1", "-0.5e0", "-2."], [2.0, -1.0, 0.5]),  # num = [-kd, -kp, -ki] over s
])
def test_negative_numbers_in_any_float_syntax_are_values(argv, expect, capsys):
    code, out, err = _main_exit(["check", "--json", *argv], capsys)
    assert code in (0, 1) and err == "", err
    cert = json.loads(out)
    assert cert["num"] == expect


def test_negative_number_matcher_and_ascii_parsers():
    parser = cli.build_parser()
    args = parser.parse_args(["sweep", "--duration", "-1e-3", "--seed", "-2"])
    assert args.duration == -1e-3 and args.seed == -2  # parsed as values; range checks come later
    for text in ("\u0663", "1_000", " 3", "3 ", "0x10", "", "+"):
        with pytest.raises(cli.argparse.ArgumentTypeError):
            cli.ascii_int(text)
    for text in ("inf", "nan", "-inf", "1e999", "\u0661.0", "1,5", "1_0.0", "."):
        with pytest.raises(cli.argparse.ArgumentTypeError):
            cli.ascii_float(text)
    assert cli.ascii_float("-.5e-3") == -0.0005 and cli.ascii_int("+7") == 7


def test_closed_stdout_ends_quietly_with_the_commands_status():
    """``flatdesign derive | head -1`` gave a BrokenPipeError traceback."""
    for argv, status in ((["check", "--pd", "2", "2"], 0), (["check", "--pd", "0.05", "1"], 1),
                         (["derive"], 0)):
        read, write = os.pipe()
        os.close(read)  # the reader is gone before the first write
        try:
            proc = _flatdesign(*argv, stdout=write)
        finally:
            os.close(write)
        assert proc.returncode == status and proc.stderr == "", (argv, proc.stderr)


def test_full_stdout_is_one_line_exit_2():
    with open("/dev/full", "w") as full:
        proc = _flatdesign("check", "--pd", "2", "2", stdout=full)
    assert proc.returncode == 2
    assert "cannot write to stdout (No space left on device)" in _one_line(proc.stderr)


def _noisy(fail):
    def run(args):
        warnings.warn("an ill-conditioned matrix", RuntimeWarning, stacklevel=1)
        os.write(2, b"EXIT: Restoration Failed!\n" * 25)  # what IPOPT and CasADi print from C
        print("progress stays visible", file=sys.stderr)
        if fail:
            raise ParameterError("x: expected a positive number, got -1")
        print("result")
        return 0
    return run


def test_third_party_output_is_captured_on_bad_input(monkeypatch, capfd):
    monkeypatch.setattr(derive_command, "run", _noisy(True))
    assert cli.main(["derive"]) == 2
    cap = capfd.readouterr()
    assert cap.err.splitlines() == ["progress stays visible",
                                    "flatdesign derive: error: x: expected a positive number, got -1"]
    assert "Restoration" not in cap.err and "ill-conditioned" not in cap.err


def test_third_party_output_is_summarized_on_success(monkeypatch, capfd):
    monkeypatch.setattr(derive_command, "run", _noisy(False))
    assert cli.main(["derive"]) == 0
    cap = capfd.readouterr()
    assert cap.out == "result\n"
    lines = cap.err.splitlines()
    assert lines[0] == "progress stays visible" and len(lines) == 2
    assert lines[1].startswith("flatdesign derive: note: suppressed 1 Python warning (first: RuntimeWarning: "
                               "an ill-conditioned matrix) and 25 lines of third-party output")
    assert cli.DEBUG_ENV in lines[1]


def test_debug_env_shows_third_party_output(monkeypatch, capfd):
    monkeypatch.setattr(derive_command, "run", _noisy(False))
    monkeypatch.setenv(cli.DEBUG_ENV, "1")
    assert cli.main(["derive"]) == 0
    assert capfd.readouterr().err.count("Restoration Failed") == 25


def test_fd2_capture_in_a_real_process(tmp_path):
    """C code writing to fd 2 inside a real process: captured, and the error is still one line."""
    code = ("import os, sys; from flatdesign import cli; from flatdesign.commands import derive; "
            "from flatdesign.errors import ParameterError\n"
            "def run(args):\n"
            "    os.write(2, b'casadi: warning\\n' * 25)\n"
            "    raise ParameterError('x: expected 1, got 2')\n"
            "derive.run = run\nsys.exit(cli.main(['derive']))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 2 and _one_line(proc.stderr) == "flatdesign derive: error: x: expected 1, got 2"


def test_a_bug_still_shows_its_traceback(monkeypatch, capfd):
    def run(args):
        os.write(2, b"library said this\n")
        raise KeyError("a bug")
    monkeypatch.setattr(derive_command, "run", run)
    with pytest.raises(KeyError):
        cli.main(["derive"])
    assert "library said this" in capfd.readouterr().err  # the context of the bug is not lost


def test_a_real_numpy_warning_never_reaches_stderr_raw(tmp_path):
    """A design whose disturbance filter underflows made NumPy print a two-line RuntimeWarning."""
    path = _design(tmp_path, 'type = "none"', 'type = "gaussian"\nstd = [1.0, 1.0]\nseed = 1\nbandwidth_hz = 1e-300')
    path = Path(path)
    path.write_text(path.read_text().replace("duration = 300.0", "duration = 2.0"))
    proc = _flatdesign("simulate", "--design", str(path), "--json")
    assert proc.returncode in (0, 2)  # 2 once a plausibility range refuses the bandwidth
    line = _one_line(proc.stderr)
    if proc.returncode == 0:
        assert line.startswith("flatdesign simulate: note: suppressed 1 Python warning (first: RuntimeWarning:")
