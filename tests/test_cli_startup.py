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


def test_limits_imports_nothing_heavy():
    code = ("import sys\nimport flatdesign.limits\n"
            f"print(','.join(m for m in {HEAVY + ('numpy',)!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


# Each bound and default patched in flatdesign.limits before anything else is imported: every place
# that checks or shows it must then see the patched value (a copy would keep the old one).
_SEES_LIMITS = r"""
import argparse, dataclasses, inspect, json, sys
import flatdesign.limits as L
S = dict(MAX_ORDER=5, MAX_REFERENCE_DERIVATIVE=9, SAMPLE_TIME_RANGE=((2e-5, 9.0), "patched"),
         BOUND_DEFAULT_INTERVALS=61, BOUND_MAX_INTERVALS=1999, PLAN_MARGIN_RANGE=(0.05, 0.95),
         PLAN_DEFAULT_MARGIN=0.25, PLAN_DEFAULT_INTERVALS=33, PLAN_MAX_INTERVALS=401, SWEEP_DEFAULT_RUNS=1001,
         SWEEP_DEFAULT_SEED=3, MAX_RUNS=999983, SEED_MAX=2**62 + 1, MAX_WORKERS=1023, MAX_BATCH_FLAG=4095,
         SWEEP_SPREADS=tuple(dataclasses.replace(row, default=default, **patch) for row, default, patch in zip(
             L.SWEEP_SPREADS, (0.31, 0.51, 0.11, (0.1,), 0.021, 7.0),
             ({}, {}, {}, {}, {}, dict(within=(2e-5, 1e6), reason="patched")))),
         DEFAULT_POSITION_NOISE_M=0.0021, DEFAULT_ANGLE_NOISE_RAD=0.0051)
assert set(S) == set(L.__all__) - {"Spread"}, sorted((set(L.__all__) - {"Spread"}) ^ set(S))
assert all(S[k] != getattr(L, k) for k in S)
for k, v in S.items():
    setattr(L, k, v)

from flatdesign.cli import build_parser
(sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
opt = {(c, a.dest): a for c, p in sub.choices.items() for a in p._actions}
seen = []
def see(label, got, want):
    seen.append((label, got == want, repr(got), repr(want)))
see("check --order help", f"1 to {S['MAX_ORDER']}," in opt["check", "order"].help, True)
see("bound --intervals", opt["bound", "intervals"].default, S["BOUND_DEFAULT_INTERVALS"])
see("bound --intervals help", f"2..{S['BOUND_MAX_INTERVALS']} (default {S['BOUND_DEFAULT_INTERVALS']})"
    in opt["bound", "intervals"].help, True)
see("plan --margin", opt["plan", "margin"].default, S["PLAN_DEFAULT_MARGIN"])
see("plan --margin help", "(0.05, 0.95) (default 0.25)" in opt["plan", "margin"].help, True)
see("plan --intervals", opt["plan", "intervals"].default, S["PLAN_DEFAULT_INTERVALS"])
see("plan --intervals help", "4..401 (default 33)" in opt["plan", "intervals"].help, True)
see("sweep --runs help", "(default 1001, at most 999,983)" in opt["sweep", "runs"].help, True)
see("sweep --seed help", "(default 3)" in opt["sweep", "seed"].help, True)
see("sweep --workers help", "at most 1023" in opt["sweep", "workers"].help, True)
see("sweep --batch help", "4095" in opt["sweep", "batch"].help, True)
from flatdesign.commands import check, sweep as sweep_command
see("check.MAX_ORDER", check.MAX_ORDER, S["MAX_ORDER"])
see("sweep command defaults", (sweep_command._DEFAULTS["runs"], sweep_command._DEFAULTS["seed"]),
    (S["SWEEP_DEFAULT_RUNS"], S["SWEEP_DEFAULT_SEED"]))
see("sweep command caps", (sweep_command.MAX_RUNS, sweep_command.SEED_MAX, sweep_command.MAX_WORKERS,
                           sweep_command.MAX_BATCH_FLAG),
    (S["MAX_RUNS"], S["SEED_MAX"], S["MAX_WORKERS"], S["MAX_BATCH_FLAG"]))

from flatdesign.control import outer_loop
from flatdesign.simulation import controller_types, design, min_time, planning, references
from flatdesign.simulation import sweeps as sweep_package
from flatdesign.simulation.sweeps import parts, run, sampling, spec
see("outer_loop.MAX_ORDER", outer_loop.MAX_ORDER, S["MAX_ORDER"])
see("controller_types.MAX_ORDER", controller_types.MAX_ORDER, S["MAX_ORDER"])
see("references.MAX_REFERENCE_DERIVATIVE", references.MAX_REFERENCE_DERIVATIVE, S["MAX_REFERENCE_DERIVATIVE"])
see("controller_types.SAMPLE_TIME_RANGE", controller_types.SAMPLE_TIME_RANGE, S["SAMPLE_TIME_RANGE"])
see("sweep --duration help", opt["sweep", "duration"].help, S["SWEEP_SPREADS"][-1].help)
see("min_time.MAX_INTERVALS", min_time.MAX_INTERVALS, S["BOUND_MAX_INTERVALS"])
for f in (min_time.minimum_time, min_time.bound_summary, min_time.min_time_data):
    see(f"{f.__name__} intervals", inspect.signature(f).parameters["intervals"].default, S["BOUND_DEFAULT_INTERVALS"])
see("planning", (planning.DEFAULT_MARGIN, planning.DEFAULT_INTERVALS, planning.MAX_INTERVALS),
    (S["PLAN_DEFAULT_MARGIN"], S["PLAN_DEFAULT_INTERVALS"], S["PLAN_MAX_INTERVALS"]))
see("planning.plan defaults", [inspect.signature(planning.plan).parameters[k].default for k in ("margin", "intervals")],
    [S["PLAN_DEFAULT_MARGIN"], S["PLAN_DEFAULT_INTERVALS"]])
try:
    planning.check_margin(0.97)
    see("check_margin(0.97)", "accepted", "refused")
except Exception as exc:
    see("check_margin(0.97)", "(0.05, 0.95)" in str(exc), True)
see("sweep caps", (run.MAX_RUNS, parts.MAX_RUNS, parts.SEED_MAX, sampling.SEED_MAX),
    (S["MAX_RUNS"], S["MAX_RUNS"], S["SEED_MAX"], S["SEED_MAX"]))
see("sweep noise", (sampling.DEFAULT_POSITION_NOISE_M, sampling.DEFAULT_ANGLE_NOISE_RAD),
    (S["DEFAULT_POSITION_NOISE_M"], S["DEFAULT_ANGLE_NOISE_RAD"]))
see("SweepSpec defaults", {f.name: f.default for f in dataclasses.fields(sweep_package.SweepSpec)},
    {row.key: row.default for row in S["SWEEP_SPREADS"]})
see("spec.SPREADS", tuple(spec.SPREADS.values()), S["SWEEP_SPREADS"])
see("sweep defaults", [inspect.signature(sweep_package.sweep).parameters[k].default for k in ("runs", "seed")],
    [S["SWEEP_DEFAULT_RUNS"], S["SWEEP_DEFAULT_SEED"]])
def refusal(call):
    try:
        call()
    except Exception as exc:
        return str(exc)
    return "accepted"
see("check --order 6", "from 1 to 5, got '6'" in refusal(lambda: check.parse_order("6")), True)
see("controller.order 6", "relative degree 1..5, got 6" in refusal(lambda: design.OuterLoopSpec(type="pd", order=6)),
    True)
see("controller.sample_time 9.5", "[2e-05, 9] s" in refusal(lambda: design.OuterLoopSpec(type="pd", sample_time=9.5)),
    True)
see("design.SweepSpreads duration range", "[2e-05, 1e+06] s (patched)" in refusal(
    lambda: design.SweepSpreads(duration=1.5e6)), True)
see("reference jet order 9", references.Circle().jet([0.0], 9).shape, (1, 10, 2))
print(json.dumps(seen))
"""


def test_every_bound_and_default_is_read_from_limits():
    import json
    out = subprocess.run([sys.executable, "-c", _SEES_LIMITS], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    seen = json.loads(out.stdout)
    assert len(seen) >= 30
    assert [(label, got, want) for label, ok, got, want in seen if not ok] == []
