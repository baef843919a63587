"""``flatdesign plan``: the fastest timing along a design's path within the actuator limits, as a spline table.

The path is the geometry of the design's reference (any type; a line needs
``--span``); the plant and its limits are the design's. The output is a
``[reference]`` table of type ``spline`` that a design file can use as it
is (text: TOML with the figures as comments, so ``flatdesign plan > ref.toml``
works; ``--json``: one object with the same table under ``reference``).
See :mod:`flatdesign.simulation.planning` for the method.

Exit status: 0 on success; 2 on bad input (a margin outside (0, 1), a path
and ``--intervals`` beyond the size plan solves, refused before any solve
with the cap, ...) or when IPOPT finds no timing (one line with the solver's
status).
"""

from __future__ import annotations

from flatdesign.limits import PLAN_DEFAULT_INTERVALS, PLAN_DEFAULT_MARGIN, PLAN_MARGIN_RANGE, PLAN_MAX_INTERVALS

NAME = "plan"
PLANT_FILE = True
HELP = ("Fastest timing along the design's reference path that keeps the feedforward within the actuator and "
        "monitored limits less a margin (CasADi Opti + IPOPT); prints a design-ready spline reference table.")


def add_arguments(parser):
    parser.add_argument("--design", default="default", help="design file or built-in name (default: default)")
    parser.add_argument("--margin", type=float, default=PLAN_DEFAULT_MARGIN,
                        help=f"fraction of each actuator and monitored limit kept for the feedback, in "
                             f"({PLAN_MARGIN_RANGE[0]:g}, {PLAN_MARGIN_RANGE[1]:g}) (default {PLAN_DEFAULT_MARGIN})")
    parser.add_argument("--intervals", type=int, default=PLAN_DEFAULT_INTERVALS,
                        help=f"knot intervals of the timing spline, 4..{PLAN_MAX_INTERVALS} "
                             f"(default {PLAN_DEFAULT_INTERVALS})")
    parser.add_argument("--span", type=float, default=None,
                        help="where an endless path (a line) ends, in s of the reference's own time")
    parser.add_argument("--points", type=int, default=None,
                        help="points of the output spline (default: refined until it follows the plan to 1e-4)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    from flatdesign.jsonio import dumps, json_ready
    from flatdesign.simulation.design import load_design
    from flatdesign.simulation.planning import check_margin, plan, reference_toml
    margin = check_margin(args.margin)  # before loading anything
    design = load_design(args.design)
    result = plan(design, margin=margin, intervals=args.intervals, span=args.span, points=args.points)
    # the design's own timing of the planned stretch of its path (the span is in the reference's time)
    own = float(result.path_end - result.path_start)
    faster = result.total_time_s < own
    summary = {"design": design.name, "plant": design.model.name, **result.summary(), "design_time_s": own,
               "faster_than_design": faster}
    if args.json:
        print(dumps(json_ready(summary), indent=2))
        return 0
    travel = ""  # the path's direction at its start, not a plant's heading (a VTOL or a point mass has none)
    if len(result.start_direction) == 2:
        import math
        travel = f" (direction of travel {math.atan2(result.start_direction[1], result.start_direction[0]):.6g} rad)"
    # One peak, the one of the table printed below (what the user takes away); coordinates to the
    # precision the table carries, so a start on an axis reads 0 and not -2.9e-38.
    scale = max([1.0, *(abs(float(v)) for v in result.start_point)])
    start = ", ".join(f"{(0.0 if abs(v) < 1e-12 * scale else float(v)):.6g}" for v in result.start_point)
    print(f"# flatdesign plan --design {design.name} --margin {margin:g}: total time {result.total_time_s:.6g} s "
          f"(the design's own: {own:.6g} s)\n"
          f"# peak feedforward {result.output_peak_fraction:.4g} of its limit ({result.peak_actuator}), "
          f"the spline below following the plan to {result.max_deviation:.2g} m\n"
          f"# IPOPT: {result.solver_status}, {result.iterations} iterations, {result.solve_time_s:.3g} s CPU\n"
          f"# start at rest at [{start}] m{travel}" + (f"\n# note: {result.note}" if result.note else "")
          + ("" if faster else f"\n# note: not faster than the design's own timing of this path ({own:.6g} s): "
                               f"the design's pace needs more than the limits less the margin allow"))
    print(reference_toml(result.table), end="")
    return 0
