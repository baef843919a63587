"""``flatdesign bound``: least time in which the robot can catch the reference, vs the design's settling time.

``T*`` is computed with actuator commands piecewise constant on ``--intervals``
intervals, the plant stepped by its exact held-input flow where it has one:
an upper bound on the continuous-time minimum that tends to it as
the grid is refined (see :mod:`flatdesign.simulation.min_time`).

Exit status: 0 when the optimizer converged, 1 when it returned an
unconverged estimate (the summary is still printed, with ``converged``
false), 2 on bad input or an infeasible problem (one line on stderr).
"""

from __future__ import annotations

from flatdesign.limits import BOUND_DEFAULT_INTERVALS, BOUND_MAX_INTERVALS

NAME = "bound"
PLANT_FILE = True
HELP = ("Minimum-time benchmark (CasADi Opti + IPOPT on the actuated plant, actuators and monitored limits within "
        "their ranges) to "
        "reach the moving reference, compared with the design's settling time.")


def add_arguments(parser):
    parser.add_argument("--design", default="default", help="design file or built-in name (default: default)")
    parser.add_argument("--intervals", type=int, default=BOUND_DEFAULT_INTERVALS,
                        help=f"piecewise-constant control intervals, 2..{BOUND_MAX_INTERVALS} "
                             f"(default {BOUND_DEFAULT_INTERVALS})")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    from flatdesign.jsonio import dumps, json_ready
    from flatdesign.simulation.design import load_design
    from flatdesign.simulation.min_time import bound_summary
    summary = bound_summary(load_design(args.design), intervals=args.intervals)
    if args.json:
        print(dumps(json_ready(summary), indent=2))
    else:
        analytic = summary["analytic"]
        check = (f"analytic minimum {analytic['min_time_s']:.6f} s ({'matched' if analytic['matches'] else 'NOT matched'})"
                 if analytic and analytic["exact"] else summary["analytic_note"])
        starts = "; ".join(f"{s['start']}: {s['min_time_s']:.7f} s" if s["converged"] else
                           f"{s['start']}: not converged (last estimate {s['last_estimate_s']:.7f} s, no bound)"
                           for s in summary["starts"])
        print(f"minimum time T* = {summary['min_time_s']:.7f} s ({summary['design']}, "
              f"{summary['intervals']} intervals, {summary['integrator']}, best start: {summary['start']}, "
              f"solver: {summary['solver_status']}, converged: {'yes' if summary['converged'] else 'NO'})\n"
              f"                  {check}\n"
              f"starts          : {starts}\n"
              f"settling time   = {summary['settling_time_s']:.4f} s\n"
              f"settling ratio  = {summary['settling_ratio']:.3f}")
    return 0 if summary["converged"] else 1
