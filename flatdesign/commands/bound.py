"""``flatdesign bound``: minimum time in which any controller could catch the reference."""

from __future__ import annotations

import json

NAME = "bound"
HELP = ("Minimum-time bound (CasADi Opti + IPOPT on model B, wheel speeds bounded) to reach the moving "
        "reference, compared with the design's settling time.")


def add_arguments(parser):
    parser.add_argument("--design", default="default", help="design file or built-in name (default: default)")
    parser.add_argument("--intervals", type=int, default=60, help="piecewise-constant control intervals (default 60)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    from flatdesign.design import load_design
    from flatdesign.min_time import bound_summary
    summary = bound_summary(load_design(args.design), intervals=args.intervals)
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"minimum time T* = {summary['min_time_s']:.4f} s ({summary['design']}, "
              f"{summary['intervals']} intervals, solver: {summary['solver_status']})\n"
              f"settling time   = {summary['settling_time_s']:.4f} s\n"
              f"settling ratio  = {summary['settling_ratio']:.3f}")
    return 0 if summary["solver_status"] == "Solve_Succeeded" else 1
