"""``flatdesign export-c``: write the sampled controller as dependency-free C99."""

NAME = "export-c"
HELP = "Export the design's sampled controller to C (header, sources, Makefile, example)."


def add_arguments(parser):
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory (new, empty, or a previous export)")
    parser.add_argument("--design", default="default", metavar="FILE|NAME",
                        help="design TOML file or built-in name (default: %(default)s)")
    parser.add_argument("--float", action="store_true", dest="use_float",
                        help="single precision: fd_real = float, float literals and math calls")


def run(args) -> int:
    # Imported here so `flatdesign --help` does not load CasADi and SymPy.
    from flatdesign.export.c_export import export_c
    from flatdesign.simulation.design import load_design

    design = load_design(args.design)
    paths = export_c(design, args.out, use_float=args.use_float, design_name=design.name)
    print(f"wrote {len(paths)} files to {args.out} (design {design.name!r}, "
          f"{'float' if args.use_float else 'double'}); build: make -C {args.out}")
    return 0
