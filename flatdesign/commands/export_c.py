"""``flatdesign export-c``: write the design's sampled controller as dependency-free C99 (any plant).

The design is certified first (both criteria, the sampled error dynamics and its own
scenario, simulated); an uncertified one is refused with one line and exit 2 unless
``--allow-uncertified``, and one whose reference the actuators cannot follow unless
``--allow-infeasible`` (:mod:`flatdesign.simulation.feasibility`). A re-export never destroys work: a file edited since the
previous export stops it (exit 2, naming the file) unless ``--force``; see
:mod:`flatdesign.export.out_dir`.
"""

NAME = "export-c"
PLANT_FILE = True
HELP = "Export the design's sampled controller to C (header, sources, Makefile, example, PIL)."


def add_arguments(parser):
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory (new, empty, or a previous export)")
    parser.add_argument("--design", default="default", metavar="FILE|NAME",
                        help="design TOML file or built-in name (default: %(default)s)")
    parser.add_argument("--float", action="store_true", dest="use_float",
                        help="single precision: fd_real = float, float literals and math calls")
    parser.add_argument("--allow-uncertified", action="store_true",
                        help="export a design that fails a criterion, whose sampled loop is unstable or whose "
                             "own scenario does not settle (the header says so)")
    parser.add_argument("--allow-infeasible", action="store_true",
                        help="export a design whose reference needs more than an actuator's limit, or whose "
                             "motion spans fewer than 5 samples (the header says so)")
    parser.add_argument("--allow-unproved", action="store_true",
                        help="export a design whose plant's proofs do not all hold, refuted or not proved "
                             "(the header names each one)")
    parser.add_argument("--force", action="store_true",
                        help="overwrite files of a previous export that were edited since")


def run(args) -> int:
    # Imported here: the export pulls in CasADi and SymPy, which `flatdesign --help` does not need.
    from flatdesign.export.c_export import export_c

    paths = export_c(args.design, args.out, use_float=args.use_float, allow_uncertified=args.allow_uncertified,
                     allow_infeasible=args.allow_infeasible, allow_unproved=args.allow_unproved, force=args.force)
    from flatdesign.export.out_dir import read_manifest
    manifest = read_manifest(args.out) or {}
    status = "certified" if manifest.get("certified") else "UNCERTIFIED (--allow-uncertified)"
    print(f"wrote {len(paths)} files to {args.out} (design {manifest.get('design_name')!r}, plant "
          f"{manifest.get('plant', {}).get('model')}, {'float' if args.use_float else 'double'}, {status}); "
          f"build: make -C {args.out}")
    return 0
