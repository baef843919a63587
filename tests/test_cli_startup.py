"""`flatdesign --help` stays light: building the parser loads none of the heavy libraries.

The CPU cost itself is measured by benchmarks/bench_cli_startup.py (not a timed test); this checks
the reason it is small, which a stray top-level import in a command module would break.
"""

import subprocess
import sys

HEAVY = ("sympy", "casadi", "control", "matplotlib", "scipy")


def test_building_the_parser_imports_no_heavy_library():
    code = ("import sys\nfrom flatdesign.cli import build_parser\nbuild_parser()\n"
            f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_help_lists_every_command():
    out = subprocess.run([sys.executable, "-m", "flatdesign", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for name in ("derive", "check", "simulate", "sweep", "bound", "export-c"):
        assert name in out.stdout


def test_light_copies_of_constants_match_their_homes():
    from flatdesign.commands import bound, check
    from flatdesign.control.outer_loop import MAX_ORDER
    from flatdesign.simulation.min_time import MAX_INTERVALS
    assert check.MAX_ORDER == MAX_ORDER and bound.MAX_INTERVALS == MAX_INTERVALS
