"""``flatdesign simulate``: closed-loop simulation of a design, metrics and figures."""

import json
import math

NAME = "simulate"
HELP = "Simulate a design (file or built-in name) in closed loop and print its tracking metrics."


def add_arguments(parser):
    parser.add_argument("--design", default="default", help="TOML file path or built-in name (default, paper)")
    parser.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    parser.add_argument("--plot", metavar="DIR", help="write Figs. 15-17 as PNG files into DIR")


def _clean(value):
    return None if isinstance(value, float) and not math.isfinite(value) else value


def _notes(cert):
    """One line per certification criterion the outer loop fails."""
    notes = []
    if not cert.criterion1:
        notes.append(f"this outer loop does NOT meet Criterion 1 ({cert.criterion1_reason})")
    if not cert.criterion2:
        notes.append(f"this outer loop does NOT meet Criterion 2 ({cert.criterion2_reason})")
    return notes


def run(args) -> int:
    from flatdesign.simulation.design import load_design
    from flatdesign.simulation.metrics import simulation_metrics
    from flatdesign.simulation.simulator import simulate

    design = load_design(args.design)
    plot_dir = None
    if args.plot is not None:  # fail on a bad directory before the (long) simulation; "" is not "no value"
        from flatdesign.errors import OutputPathError
        from flatdesign.files import check_path
        from flatdesign.report.simulation_figures import prepare_output_directory
        plot_dir = prepare_output_directory(check_path("plot", args.plot, OutputPathError, "directory path"))
    result = simulate(design)
    metrics = simulation_metrics(result)
    cert = design.controller.certificate
    notes = _notes(cert)
    out = {"design": design.name, **{k: _clean(v) for k, v in metrics.items()},
           "criterion1": cert.criterion1, "criterion2": cert.criterion2,
           "criterion2_min": _clean(cert.criterion2_min),
           "sampled_spectral_radius": _clean(design.controller.sampled_stability.spectral_radius)}
    if plot_dir is not None:
        from flatdesign.report.simulation_figures import write_figures
        out["figures"] = [str(p) for p in write_figures(result, design, plot_dir)]
    if args.json:
        print(json.dumps({**out, "notes": notes}))
    else:
        width = max(len(k) for k in out)
        for key, value in out.items():
            print(f"{key:<{width}}  {value}")
        for note in notes:
            print(f"note: {note}")
    return 0
