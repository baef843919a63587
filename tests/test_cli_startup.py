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


def _command_table():
    """``{name: help}`` from the CLI's own table: the command modules :mod:`flatdesign.cli` discovers."""
    from flatdesign.cli import _command_modules
    return {m.NAME: m.HELP for m in _command_modules()}


def test_every_command_module_is_in_the_table_and_the_parser():
    # independent of the discovery: one command per public module of flatdesign/commands
    import argparse
    import pathlib

    import flatdesign.commands
    from flatdesign.cli import build_parser
    folder = pathlib.Path(flatdesign.commands.__file__).parent
    modules = sorted(p.stem.replace("_", "-") for p in folder.glob("*.py") if not p.stem.startswith("_"))
    (action,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    assert sorted(_command_table()) == modules == sorted(action.choices)


def test_help_lists_every_command():
    out = subprocess.run([sys.executable, "-m", "flatdesign", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    listed = " ".join(out.stdout.split())  # argparse wraps long help lines
    table = _command_table()
    assert len(table) >= 7
    for name, text in table.items():
        assert f" {name} {' '.join(text.split())}" in listed, name


def test_light_copies_of_constants_match_their_homes():
    from flatdesign.commands import bound, check
    from flatdesign.control.outer_loop import MAX_ORDER
    from flatdesign.simulation.min_time import MAX_INTERVALS
    assert check.MAX_ORDER == MAX_ORDER and bound.MAX_INTERVALS == MAX_INTERVALS
