"""``flatdesign sweep``: Monte Carlo robustness of a design (fast compiled kernel).

Examples
--------
``flatdesign sweep --runs 1000 --json`` (one machine);
``flatdesign sweep --runs 1000 --chunk 3/8 --output part3.json`` then
``flatdesign sweep --merge part*.json --json`` (a cluster);
``flatdesign sweep --replay 17 --json`` (run 17 again, accurate simulator).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from flatdesign.errors import ParameterError

NAME = "sweep"
HELP = ("Monte Carlo sweep: random initial pose, plant r/d mismatch, noise and disturbance; "
        "median and 95th percentile of the tracking metrics.")


def add_arguments(parser):
    parser.add_argument("--design", default="default", help="design file or built-in name (default: default)")
    parser.add_argument("--runs", type=int, default=1000, help="runs in the full sweep (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds per run (default: design's)")
    parser.add_argument("--chunk", default=None, metavar="i/n",
                        help="run only slice i of n (1-based); prints/writes per-run records for --merge")
    parser.add_argument("--merge", nargs="+", default=None, metavar="FILE", help="merge chunk result files")
    parser.add_argument("--replay", type=int, default=None, metavar="K",
                        help="re-run run K with the accurate simulator and print its metrics")
    parser.add_argument("--workers", type=int, default=None, help="threads (default: all CPUs)")
    parser.add_argument("--output", default=None, metavar="FILE", help="also write the JSON result to FILE")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _clean(obj):
    """JSON has no NaN: non-finite floats become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def _load_chunk(path):
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ParameterError(f"merge: cannot read chunk file {str(path)!r}: {exc.strerror}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ParameterError(f"merge: expected a JSON chunk file from 'sweep --chunk', got {str(path)!r} ({exc})") \
            from None


def _text(summary):
    lines = [f"sweep of {summary.get('design')}: {summary['runs']} runs, seed {summary.get('seed')}, "
             f"wall time {summary.get('wall_time_s', 0.0):.2f} s",
             f"  failed to settle: {summary['failed_to_settle']}   diverged: {summary['diverged']}   "
             f"wheel-limit violations: {summary['wheel_limit_violations']}",
             f"  {'metric':<28}{'median':>14}{'p95':>14}"]
    for name, st in summary["metrics"].items():
        fmt = (lambda v: "-" if v is None else f"{v:.6g}")
        lines.append(f"  {name:<28}{fmt(st['median']):>14}{fmt(st['p95']):>14}")
    return "\n".join(lines)


def _emit(args, payload, text):
    payload = _clean(payload)
    if args.output:
        try:
            Path(args.output).write_text(json.dumps(payload, indent=1) + "\n", encoding="utf-8")
        except OSError as exc:
            raise ParameterError(f"output: cannot write {args.output!r}: {exc.strerror}") from None
    print(json.dumps(payload, indent=2) if args.json or text is None else text)


def run(args) -> int:
    from flatdesign import monte_carlo as mc
    if args.merge:
        if args.chunk or args.replay is not None:
            raise ParameterError("merge: expected no --chunk or --replay with --merge, got both")
        summary = mc.merge_chunks([_load_chunk(p) for p in args.merge])
        _emit(args, summary, _text(summary))
        return 0
    from flatdesign.design import load_design
    design = load_design(args.design)
    spec = mc.SweepSpec(duration=args.duration)
    if args.replay is not None:
        from flatdesign.metrics import simulation_metrics
        if not 0 <= args.replay:
            raise ParameterError(f"replay: expected a run index >= 0, got {args.replay}")
        sample, result = mc.replay(design, args.seed, args.replay, spec)
        payload = {"index": sample.index, "seed": args.seed, "pose0": list(sample.pose0),
                   "plant": {"r": sample.plant[0], "d": sample.plant[1]}, "noise_seed": sample.noise_seed,
                   "disturbance_seed": sample.disturbance_seed, "metrics": simulation_metrics(result)}
        _emit(args, payload, None)
        return 0
    chunk = mc.parse_chunk(args.chunk) if args.chunk else None
    result = mc.sweep(design, runs=args.runs, seed=args.seed, spec=spec, chunk=chunk, workers=args.workers)
    if chunk:
        _emit(args, result.to_dict(include_records=True), None)
    else:
        summary = result.summary()
        _emit(args, summary, _text(summary))
    return 0
