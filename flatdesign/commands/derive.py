"""``flatdesign derive``: the symbolic derivation of a plant and its proofs.

Prints :func:`flatdesign.report.derivation.derivation_summary` of the plant
(``--json``: as one JSON object). Exit 0 when every proof is proved and the
plant's CasADi functions agree with SymPy, 1 otherwise, 2 for an unknown plant.
"""

import json

from flatdesign import registry

NAME = "derive"
PLANT_FILE = True
HELP = ("Derive a plant's linearizing feedback and flat maps, and prove the equivalence conditions "
        "(exit 0 only when every proof is proved and CasADi agrees with SymPy).")


def add_arguments(parser):
    parser.add_argument("--plant", default=None, metavar="NAME",
                        help=f"the plant, one of {', '.join(registry.names())} (default {registry.BUILTIN_PLANTS[0]})")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    from flatdesign.report.derivation import derivation_summary, derivation_text  # SymPy: not for --help
    model = args.plant_model
    if model is None:
        model = registry.get(args.plant or registry.BUILTIN_PLANTS[0])  # unknown: one line naming the choices
    elif args.plant is not None and args.plant != model.name:
        from flatdesign.errors import ParameterError
        raise ParameterError(f"--plant: expected the plant of --plant-file ({model.name!r}) or no --plant, "
                             f"got {args.plant[:60]!r}")
    summary = derivation_summary(model)
    print(json.dumps(summary, indent=2) if args.json else derivation_text(summary))
    return 0 if all(summary["verified"].values()) else 1
