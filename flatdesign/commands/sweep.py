"""``flatdesign sweep``: Monte Carlo robustness of a design (fast compiled kernel).

Examples
--------
``flatdesign sweep --runs 1000 --json`` (one machine);
``flatdesign sweep --runs 1000 --chunk 3/8 --output part3.json`` then
``flatdesign sweep --merge part*.json --json`` (a cluster; a scheduler may
start more chunks than runs: the extra chunks write valid, empty chunk files);
``flatdesign sweep --replay 17 --json`` (run 17 again, accurate simulator).

Flag combinations: ``--merge`` takes design, seed and runs from the chunk
files, so it rejects ``--design``, ``--seed``, ``--runs``, ``--duration``,
``--workers``, ``--chunk`` and ``--replay``; ``--replay`` rejects ``--chunk``
and ``--workers`` and needs ``K < --runs``. ``--output`` is checked for
writability before anything runs.
"""

from __future__ import annotations

import json
from pathlib import Path

from flatdesign.errors import ParameterError
from flatdesign.validation import check_int

NAME = "sweep"
HELP = ("Monte Carlo sweep: random initial pose, plant r/d mismatch, noise and disturbance; "
        "median and 95th percentile of the tracking metrics.")

_DEFAULTS = {"design": "default", "runs": 1000, "seed": 0}


def add_arguments(parser):
    # Defaults are None so that a flag given explicitly can be told from one left out.
    parser.add_argument("--design", default=None, help="design file or built-in name (default: default)")
    parser.add_argument("--runs", type=int, default=None, help="runs in the full sweep (default 1000)")
    parser.add_argument("--seed", type=int, default=None, help="master seed (default 0)")
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds per run (default: design's)")
    parser.add_argument("--chunk", default=None, metavar="i/n",
                        help="run only slice i of n (1-based); prints/writes per-run records for --merge")
    parser.add_argument("--merge", nargs="+", default=None, metavar="FILE",
                        help="merge chunk result files (design, seed and runs come from the files)")
    parser.add_argument("--replay", type=int, default=None, metavar="K",
                        help="re-run run K (0 <= K < runs) with the accurate simulator and print its metrics")
    parser.add_argument("--workers", type=int, default=None, help="threads (default: all CPUs)")
    parser.add_argument("--output", default=None, metavar="FILE", help="also write the JSON result to FILE")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--allow-infeasible", action="store_true",
                        help="sweep a reference whose feedforward needs more than the actuator limits (a note)")


def _load_chunk(path):
    """JSON of one chunk file; its structure is checked by :func:`flatdesign.simulation.monte_carlo.merge_chunks`."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ParameterError(f"merge: {path}: cannot read the chunk file ({exc.strerror})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ParameterError(f"merge: {path}: expected a JSON chunk file from 'sweep --chunk', got invalid JSON "
                             f"({exc})") from None


def _check_output(path):
    """Fail before a long sweep, not after it, if ``--output`` cannot be written."""
    p = Path(path)
    if p.is_dir():
        raise ParameterError(f"output: expected a file path, got the directory {path}")
    existed = p.exists()
    try:
        with open(p, "a", encoding="utf-8"):
            pass
    except OSError as exc:
        raise ParameterError(f"output: cannot write {path} ({exc.strerror})") from None
    if not existed:
        p.unlink()


_WHY = {"merge": "design, seed, runs and duration come from the chunk files",
        "replay": "a replay is one run of the accurate simulator"}


def _reject(args, flags, context):
    given = [name for name in flags if getattr(args, name) is not None]
    if given:
        raise ParameterError(f"{context}: expected no {'/'.join('--' + g for g in given)} with --{context} "
                             f"({_WHY[context]}), got "
                             + " ".join(f"--{g} {getattr(args, g)}" for g in given))


def _text(summary):
    lines = [f"sweep of {summary.get('design')}: {summary['runs']} runs, seed {summary.get('seed')}, "
             f"wall time {summary.get('wall_time_s') or 0.0:.2f} s",
             f"  failed to settle: {summary['failed_to_settle']}   diverged: {summary['diverged']}   "
             f"actuator-limit violations: {summary['actuator_limit_violations']}",
             f"  {'metric':<28}{'median':>14}{'p95':>14}"]
    for name, st in summary["metrics"].items():
        fmt = (lambda v: "-" if v is None else f"{v:.6g}")
        lines.append(f"  {name:<28}{fmt(st['median']):>14}{fmt(st['p95']):>14}")
    return "\n".join(lines)


def _emit(args, payload, text):
    from flatdesign.report.tables import json_ready
    payload = json_ready(payload)
    if args.output:
        try:
            Path(args.output).write_text(json.dumps(payload, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        except OSError as exc:
            raise ParameterError(f"output: cannot write {args.output} ({exc.strerror})") from None
    print(json.dumps(payload, indent=2, allow_nan=False) if args.json or text is None else text)


def run(args) -> int:
    from flatdesign.simulation import monte_carlo as mc
    if args.merge:
        _reject(args, ("design", "seed", "runs", "duration", "workers", "chunk", "replay"), "merge")
        if args.output:
            _check_output(args.output)
        summary = mc.merge_chunks([_load_chunk(p) for p in args.merge], names=args.merge)
        _emit(args, summary, _text(summary))
        return 0
    if args.replay is not None:
        _reject(args, ("chunk", "workers"), "replay")
    design_name, runs, seed = (_DEFAULTS[k] if getattr(args, k) is None else getattr(args, k)
                               for k in ("design", "runs", "seed"))
    runs = check_int("runs", runs)
    seed = check_int("seed", seed, 0)
    chunk = mc.parse_chunk(args.chunk) if args.chunk else None
    if args.replay is not None and not 0 <= args.replay < runs:
        raise ParameterError(f"replay: expected a run index in 0..{runs - 1} (the sweep has --runs {runs}), "
                             f"got {args.replay}")
    if args.output:
        _check_output(args.output)
    from flatdesign.simulation.design import load_design
    design = load_design(design_name)
    spec = mc.SweepSpec(duration=args.duration)
    from flatdesign.simulation.feasibility import require_feasible
    feasibility = require_feasible(design, allow=args.allow_infeasible, duration=args.duration)
    checks = {"feasibility": feasibility.summary(), "notes": design.notes() + feasibility.notes()}
    if args.replay is not None:
        from flatdesign.simulation.metrics import simulation_metrics
        sample, result = mc.replay(design, seed, args.replay, spec)
        payload = {"index": sample.index, "seed": seed, "initial_state": list(sample.initial_state),
                   "plant": dict(sample.plant), "noise_seed": sample.noise_seed,
                   "disturbance_seed": sample.disturbance_seed, "metrics": simulation_metrics(result), **checks}
        _emit(args, payload, None)
        return 0
    result = mc.sweep(design, runs=runs, seed=seed, spec=spec, chunk=chunk, workers=args.workers)
    if chunk:
        _emit(args, result.to_dict(include_records=True), None)
    else:
        summary = {**result.summary(), **checks}
        _emit(args, summary, "\n".join([_text(summary), "  " + feasibility.text()]
                                       + [f"  note: {n}" for n in checks["notes"]]))
    return 0
