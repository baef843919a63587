"""Command-line interface: ``flatdesign <command> ...``.

Each sub-command lives in its own module under :mod:`flatdesign.commands` and
exposes ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
Commands are discovered automatically, so adding one never touches this file.

Bad input (any :class:`flatdesign.errors.FlatdesignError`) prints one line on
stderr and exits with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from flatdesign import __version__
from flatdesign import commands as _commands
from flatdesign.errors import FlatdesignError

EXIT_BAD_INPUT = 2


class _OneLineParser(argparse.ArgumentParser):
    """argparse prints usage plus a message on error; keep it to one line."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _command_modules():
    for info in sorted(pkgutil.iter_modules(_commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        yield importlib.import_module(f"{_commands.__name__}.{info.name}")


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(prog="flatdesign", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"flatdesign {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    for module in _command_modules():
        cmd = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        names = ", ".join(m.NAME for m in _command_modules())
        print(f"flatdesign: error: a command is required, one of: {names} (see flatdesign --help)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return int(args._run(args))
    except FlatdesignError as exc:
        print(f"flatdesign {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
