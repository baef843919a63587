"""``flatdesign simulate``: closed-loop simulation of a design, metrics, notes and figures."""

NAME = "simulate"
PLANT_FILE = True
HELP = "Simulate a design (file or built-in name) in closed loop and print its tracking metrics."

#: A nominal run saturated more than this fraction of the time gets a note.
SATURATION_NOTE_FRACTION = 0.5


def add_arguments(parser):
    parser.add_argument("--design", default="default", help="TOML file path or built-in name (default, paper, ...)")
    parser.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    parser.add_argument("--plot", metavar="DIR", help="write the figures (path, angle, errors, actuators against "
                        "their limits, |e| on a log scale) into DIR, titled with the design's name")
    parser.add_argument("--format", choices=("png", "svg", "pdf"), help="file format of --plot (default png)")
    parser.add_argument("--save", metavar="FILE", help="write the time series (time, plant state, reference, "
                        "actuator commands, flags) to FILE: CSV or NPZ by its extension")
    parser.add_argument("--allow-infeasible", action="store_true",
                        help="run a reference whose feedforward needs more than the actuator limits, or whose "
                        "motion spans fewer than 5 samples (a note)")


def notes(design, metrics, cert) -> list:
    """One line per thing the user should know: failed criteria, saturation, not settled, unit slips."""
    out = []
    if not cert.criterion1:
        out.append(f"this outer loop does NOT meet Criterion 1 ({cert.criterion1_reason})")
    if not cert.criterion2:
        out.append(f"this outer loop does NOT meet Criterion 2 ({cert.criterion2_reason})")
    if not metrics["settled"]:
        out.append(f"the nominal run does NOT settle within {design.duration:g} s (final |e| above 0.01 m); "
                   "the criteria are linear and say nothing about the actuator limits")
    if metrics["saturated_fraction"] > SATURATION_NOTE_FRACTION:
        out.append(f"the actuators are saturated {100 * metrics['saturated_fraction']:.1f} % of the time: "
                   "the loop is mostly outside its linear design")
    for limit, unit in zip(metrics["monitored_limits"], design.model.monitored_units()):
        if not limit["respected"]:
            out.append(f"the monitored limit {limit['name']} leaves its range {_range_text(limit['range'], unit)} "
                       f"at t = {limit['first_violation_s']:.6g} s (it reaches {limit['min']:.4g} to "
                       f"{limit['max']:.4g}); it is checked, not saturated: change the reference or the loop")
    out.extend(design.notes())
    return out


def _range_text(bounds, unit) -> str:
    return f"[{bounds[0]:.4g}, {bounds[1]:.4g}]" + (f" {unit}" if unit else "")


def _monitored_lines(limits, units) -> list:
    """One text line per monitored limit: its range, its least and largest value, and the verdict."""
    return [f"{m['name']} within {_range_text(m['range'], unit)}: {m['min']:.6g} to {m['max']:.6g}"
            + (f" {unit}" if unit else "") + ("" if m["respected"] else
                                              f", OUTSIDE from t = {m['first_violation_s']:.6g} s")
            for m, unit in zip(limits, units)]


def run(args) -> int:
    from flatdesign.jsonio import dumps, json_ready
    from flatdesign.simulation.design import load_design
    from flatdesign.simulation.feasibility import require_feasible
    from flatdesign.simulation.metrics import simulation_metrics
    from flatdesign.simulation.simulator import simulate

    design = load_design(args.design)
    feasibility = require_feasible(design, allow=args.allow_infeasible)
    plot_dir = None
    if args.plot is not None:  # fail on a bad directory before the (long) simulation; "" is not "no value"
        from flatdesign.errors import OutputPathError
        from flatdesign.files import check_path
        from flatdesign.report.simulation_figures import prepare_output_directory
        plot_dir = prepare_output_directory(check_path("plot", args.plot, OutputPathError, "directory path"))
    elif args.format is not None:
        from flatdesign.errors import ParameterError
        raise ParameterError(f"format: --format {args.format} needs --plot DIR (the directory of the figures)")
    if args.save is not None:  # a bad file name or path fails before the simulation too
        from flatdesign.errors import OutputPathError
        from flatdesign.files import check_not_an_input, check_path, check_writable
        from flatdesign.report.timeseries import time_series_format
        check_path("save", args.save, OutputPathError)  # "" is no file name, not one without an extension
        time_series_format(args.save)
        check_writable(args.save, "save", OutputPathError)
        check_not_an_input("--save", args.save, [("--design", args.design)], OutputPathError)
    result = simulate(design)
    metrics = simulation_metrics(result)
    cert = design.controller.certificate
    from flatdesign.report.units import actuator_units, energy_unit
    units = list(actuator_units(design.model))
    monitored_units = design.model.monitored_units()
    for limit, unit in zip(metrics["monitored_limits"], monitored_units):
        limit["unit"] = unit
    out = {"design": design.name, "plant": design.model.name, **{k: json_ready(v) for k, v in metrics.items()},
           "actuator_names": list(result.names["actuators"]), "actuator_units": units,
           "criterion1": cert.criterion1, "criterion2": cert.criterion2,
           "criterion2_min": json_ready(cert.criterion2_min),
           "sampled_spectral_radius": json_ready(design.controller.sampled_stability.spectral_radius),
           "rejected_samples": int(result.rejected.sum())}
    if plot_dir is not None:
        from flatdesign.report.simulation_figures import write_figures
        out["figures"] = [str(p) for p in write_figures(result, design, plot_dir, args.format or "png")]
    if args.save is not None:
        from flatdesign.report.timeseries import time_series, write_time_series
        out["saved"] = str(write_time_series(args.save, time_series(result, design)))
    lines = notes(design, metrics, cert) + feasibility.notes()
    if args.json:
        print(dumps({**out, "feasibility": feasibility.summary(), "notes": lines}))
    else:
        width = max(len(k) for k in out)
        # each actuator's figures with its own unit (a motor speed in rad/s, a steering angle in rad)
        with_units = {"peak_actuators", "actuator_limits"}
        for key, value in out.items():
            if key in ("actuator_units", "actuator_limit_respected"):  # the alias only in --json
                continue
            if key == "monitored_limits":
                for i, line in enumerate(_monitored_lines(value, monitored_units) or ["none"]):
                    print(f"{key if i == 0 else '':<{width}}  {line}")
                continue
            if key == "actuator_energy" and isinstance(value, float):  # sum over the actuators of their integral of act^2
                value = f"{value:.6g} {energy_unit(units)}".rstrip()
            elif isinstance(value, float):
                value = f"{value:.6g}"
            elif isinstance(value, list):
                value = ", ".join((f"{v:.6g}" if isinstance(v, float)
                                   else f"[{v[0]:.6g}, {v[1]:.6g}]" if isinstance(v, list) else str(v))
                                  + (f" {units[i]}" if key in with_units and i < len(units) and units[i] else "")
                                  for i, v in enumerate(value))
            print(f"{key:<{width}}  {value}")
        print(feasibility.text())
        for note in lines:
            print(f"note: {note}")
    return 0

