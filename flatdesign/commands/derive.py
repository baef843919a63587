"""``flatdesign derive``: the symbolic derivation and its proofs."""

import json

from flatdesign.symbolic.summary import derivation_summary, derivation_text

NAME = "derive"
HELP = "Derive the DDWMR flat maps and linearizing feedback, and prove the equivalence conditions."


def add_arguments(parser):
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    summary = derivation_summary()
    print(json.dumps(summary, indent=2) if args.json else derivation_text(summary))
    return 0 if all(summary["verified"].values()) else 1
