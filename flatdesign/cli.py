"""Command-line interface: ``flatdesign <command> ...``.

Each sub-command lives in its own module under :mod:`flatdesign.commands` and
exposes ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
Commands are discovered automatically, so adding one never touches this file.
A command that sets ``PLANT_FILE = True`` (``derive`` and every command that
takes ``--design``) gets ``--plant-file PATH``: the plant file is loaded
(:func:`flatdesign.registry.load_file`) before the command runs, its model
in ``args.plant_model`` and available by its name to the design.

The contract every command shares:

* **Bad input** (any :class:`flatdesign.errors.FlatdesignError`, an argparse
  error, a nesting too deep to parse, a numerical failure such as a singular
  matrix or an overflow caused by extreme values, an input that exhausts
  memory) prints **one line** on stderr and exits with status 2, without a
  traceback. Control characters in the message are escaped, so a file name
  with a newline cannot break the line.
* **Numbers** given as ``type=int`` / ``type=float`` options are parsed with
  :func:`ascii_int` / :func:`ascii_float`: ASCII digits only (``--runs ٣`` is
  refused, unlike Python's ``int``), finite, and a bounded number of digits.
  Negative numbers are option *values* in every float syntax
  (``--num -1e-05 -2``, ``--pd 1e-3 -2e-1``), not option names.
* **Third-party diagnostics** are captured, never printed raw: Python warnings
  and whatever C code (CasADi, IPOPT, NumPy, SciPy) writes to file descriptor
  2 while the command runs. Our own messages and progress bars still reach the
  terminal (``sys.stderr`` is moved to a duplicate of the original
  descriptor). On bad input the captured text is dropped; otherwise one
  ``note:`` line says how much was suppressed and quotes the first warning.
  ``FLATDESIGN_DEBUG=1`` turns the capture off and shows tracebacks of the
  numerical failures above. An unexpected exception (a bug) is printed with
  its traceback, after the captured text.
* **Closed or full stdout**: if the reader of stdout goes away
  (``flatdesign derive | head -1``), the rest of the output is discarded and
  the command ends quietly with its own exit status (0, or 1 for a failed
  verdict), as if the output had been read. If stdout cannot be written
  (``flatdesign check --pd 2 2 > /dev/full``: no space left), one line says so
  on stderr and the exit status is 2, because the output was lost.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import re
import sys
import warnings

from flatdesign import __version__
from flatdesign import commands as _commands
from flatdesign.errors import FlatdesignError

__all__ = ["EXIT_BAD_INPUT", "INT_MAX_DIGITS", "FLOAT_MAX_CHARS", "ascii_int", "ascii_float", "build_parser",
           "main"]

EXIT_BAD_INPUT = 2
#: Longest integer an option accepts (every count and seed of the CLI has fewer than 20 digits).
INT_MAX_DIGITS = 40
#: Longest float text an option accepts.
FLOAT_MAX_CHARS = 100
#: Longest error line printed (longer messages end with "...").
MESSAGE_MAX_CHARS = 4000
DEBUG_ENV = "FLATDESIGN_DEBUG"

_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
# argparse's default only knows -1 and -1.5: -1e-05, -.5 and -2e-1 would be read as option names.
_NEGATIVE_NUMBER = re.compile(r"^-(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?$")
# Everything str.splitlines() splits on, plus the other C0 controls and DEL.
_CONTROL = re.compile("[\x00-\x1f\x7f\x85\u2028\u2029]")


def _shown(text: str, limit: int = 40) -> str:
    return repr(text if len(text) <= limit else text[:limit] + "...") + (
        f" ({len(text)} characters)" if len(text) > limit else "")


def ascii_int(text: str) -> int:
    """``int(text)`` for ASCII decimal digits only (optional sign), at most :data:`INT_MAX_DIGITS` digits.

    Examples
    --------
    >>> ascii_int("-12")
    -12
    >>> ascii_int("٣")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: expected an integer in ASCII digits, got '٣'
    """
    if not isinstance(text, str) or not _INT.fullmatch(text):
        raise argparse.ArgumentTypeError(f"expected an integer in ASCII digits, got {_shown(str(text))}")
    if len(text.lstrip("+-")) > INT_MAX_DIGITS:
        raise argparse.ArgumentTypeError(f"expected an integer of at most {INT_MAX_DIGITS} digits, "
                                         f"got {_shown(text)}")
    return int(text)


def ascii_float(text: str) -> float:
    """``float(text)`` for a finite decimal number in ASCII (``1``, ``-2.5``, ``.5``, ``1e-3``).

    ``inf``, ``nan``, underscores, spaces and non-ASCII digits are refused.

    Examples
    --------
    >>> ascii_float("-1e-05")
    -1e-05
    >>> ascii_float("1e400")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: expected a finite number, got '1e400' (beyond the range of a float)
    """
    if not isinstance(text, str) or len(text) > FLOAT_MAX_CHARS or not _FLOAT.fullmatch(text):
        raise argparse.ArgumentTypeError(f"expected a decimal number in ASCII (e.g. 2.5 or -1e-3), "
                                         f"got {_shown(str(text))}")
    value = float(text)
    if value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r} (beyond the range of a float)")
    return value


def _one_line(message: str) -> str:
    """``message`` with line breaks and control characters escaped, and bounded in length."""
    text = _CONTROL.sub(lambda m: repr(m.group())[1:-1], str(message))
    return text if len(text) <= MESSAGE_MAX_CHARS else text[:MESSAGE_MAX_CHARS - 3] + "..."


class _OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors, ASCII number types and negative numbers in any float syntax."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER
        # argparse looks ``type=`` up in this registry first: every int/float option gets the ASCII parser.
        self.register("type", int, ascii_int)
        self.register("type", float, ascii_float)

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {_one_line(message)}\n")


def _command_modules():
    # a listing of the folder, not pkgutil: --help pays for every module it imports
    names = sorted(entry[:-3] for folder in _commands.__path__ for entry in os.listdir(folder)
                   if entry.endswith(".py") and not entry.startswith("_"))
    for name in names:
        yield importlib.import_module(f"{_commands.__name__}.{name}")


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(prog="flatdesign", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"flatdesign {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    for module in _command_modules():
        cmd = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(cmd)
        if getattr(module, "PLANT_FILE", False):
            cmd.add_argument("--plant-file", metavar="PATH", default=None,
                             help="a plant file defining MODEL = PlantModel(...); its code runs as you "
                                  "(README: a plant of your own)")
        cmd.set_defaults(_run=module.run, plant_model=None)
    return parser


# --------------------------------------------------------------------------- streams


class _OutputLost(Exception):
    """stdout could not be written (e.g. no space left); not an OSError, so no command swallows it."""

    def __init__(self, exc: OSError):
        super().__init__(exc.strerror or str(exc))


def _silence_fd(fd: int) -> None:
    """Point ``fd`` at /dev/null so Python's final flush at exit cannot fail again."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, fd)
        os.close(null)
    except OSError:
        pass


class _GuardedStdout:
    """Proxy of ``sys.stdout``: a closed pipe discards the rest; any other write error is :class:`_OutputLost`."""

    def __init__(self, stream):
        self._stream = stream
        self.broken = False
        try:
            self._real_fd = stream.fileno() if stream is sys.__stdout__ else None
        except (OSError, ValueError, AttributeError):
            self._real_fd = None

    def _call(self, method, *args):
        if self.broken:
            return len(args[0]) if args else None
        try:
            return getattr(self._stream, method)(*args)
        except BrokenPipeError:
            self.broken = True
            if self._real_fd is not None:
                _silence_fd(self._real_fd)
            return len(args[0]) if args else None
        except OSError as exc:
            if self._real_fd is not None:
                _silence_fd(self._real_fd)
            self.broken = True  # nothing more will be written
            raise _OutputLost(exc) from None

    def write(self, text):
        return self._call("write", text)

    def flush(self):
        return self._call("flush")

    def __getattr__(self, name):
        return getattr(self._stream, name)


class _CapturedStderr:
    """Redirect file descriptor 2 into a temporary file; keep ``sys.stderr`` on a duplicate of the original."""

    def __init__(self):
        self.active = False
        self.text = ""

    def __enter__(self):
        if os.environ.get(DEBUG_ENV):
            return self
        try:
            sys.stderr.flush()
        except (AttributeError, OSError, ValueError):
            pass
        try:
            self._saved = os.dup(2)
        except OSError:  # no fd 2 at all: nothing to capture
            return self
        try:
            import tempfile  # only when a command runs, not for --help

            self._file = tempfile.TemporaryFile()
        except OSError:  # no usable temporary directory: run uncaptured rather than not at all
            os.close(self._saved)
            return self
        self._old_stderr = sys.stderr
        self._own_stderr = None
        try:
            real = sys.stderr is sys.__stderr__ and sys.stderr.fileno() == 2
        except (AttributeError, OSError, ValueError):
            real = False
        if real:
            self._own_stderr = open(self._saved, "w", buffering=1, encoding=sys.stderr.encoding or "utf-8",
                                    errors="backslashreplace", closefd=False)
            sys.stderr = self._own_stderr
        os.dup2(self._file.fileno(), 2)
        self.active = True
        return self

    def __exit__(self, *exc_info):
        if not self.active:
            return False
        try:
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
        os.dup2(self._saved, 2)
        if self._own_stderr is not None:
            sys.stderr = self._old_stderr
            self._own_stderr.close()
        os.close(self._saved)
        self._file.seek(0)
        self.text = self._file.read(1 << 20).decode("utf-8", "replace")
        self._file.close()
        self.active = False
        return False


def _numerical_failure(exc: BaseException) -> bool:
    """Errors that extreme input values cause inside numerical libraries (not bugs of flatdesign)."""
    if isinstance(exc, ArithmeticError):  # OverflowError, ZeroDivisionError, FloatingPointError
        return True
    linalg = sys.modules.get("numpy.linalg")
    return linalg is not None and isinstance(exc, linalg.LinAlgError)


def _innermost_frame(exc: BaseException) -> str:
    import traceback  # only on a failure

    package = os.path.dirname(os.path.abspath(__file__))
    name = ""
    for frame in traceback.extract_tb(exc.__traceback__):
        if os.path.abspath(frame.filename).startswith(package + os.sep):
            name = frame.name
    return f" in {name}" if name else ""


def _summary_note(captured: str, caught) -> str | None:
    lines = [ln for ln in captured.splitlines() if ln.strip()]
    if not lines and not caught:
        return None
    parts = []
    if caught:
        first = caught[0]
        parts.append(f"{len(caught)} Python warning{'s' if len(caught) > 1 else ''} (first: "
                     f"{first.category.__name__}: {str(first.message)[:160]})")
    if lines:
        parts.append(f"{len(lines)} line{'s' if len(lines) > 1 else ''} of third-party output on stderr "
                     f"(first: {lines[0].strip()[:160]})")
    return f"suppressed {' and '.join(parts)}; set {DEBUG_ENV}=1 to see them"


def _derivation_progress():
    """On a terminal, the stages of a derivation that takes long (:mod:`flatdesign.symbolic.progress`)."""
    try:
        terminal = sys.stderr.isatty()
    except (AttributeError, OSError, ValueError):
        terminal = False
    if not terminal:
        return contextlib.nullcontext()
    from flatdesign.symbolic.progress import TerminalProgress, reporting  # no SymPy: a small module
    return reporting(TerminalProgress(sys.stderr))


def _run_command(args) -> tuple:
    """``(exit status, error message or None)``; the message is printed once fd 2 is restored."""
    try:
        if getattr(args, "plant_file", None) is not None:
            from flatdesign import registry
            args.plant_model = registry.load_file(args.plant_file, "--plant-file")
        with _derivation_progress():
            return int(args._run(args)), None
    except FlatdesignError as exc:
        return EXIT_BAD_INPUT, str(exc)
    except RecursionError:
        return EXIT_BAD_INPUT, "the input is nested too deeply to process"
    except MemoryError:
        return EXIT_BAD_INPUT, ("the input needs more memory than is available; reduce its size "
                                "(runs, duration, file size)")
    except Exception as exc:
        if not _numerical_failure(exc) or os.environ.get(DEBUG_ENV):
            raise
        return EXIT_BAD_INPUT, (f"the input led to a numerical failure{_innermost_frame(exc)} "
                                f"({type(exc).__name__}: {_one_line(exc)[:300]}); check that its values "
                                "are physically plausible")


def _parse_and_run(argv) -> tuple:
    """``(prefix, exit status, error message or None)`` of one CLI call."""
    parser = build_parser()  # inside the capture: a library that warns on import is captured too
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        names = ", ".join(m.NAME for m in _command_modules())
        return "flatdesign", EXIT_BAD_INPUT, f"a command is required, one of: {names} (see flatdesign --help)"
    return (f"flatdesign {args.command}", *_run_command(args))


def main(argv=None) -> int:
    """Run ``flatdesign`` with ``argv`` (default ``sys.argv[1:]``); return the exit status (see the module).

    argparse's own exits (``--help``, ``--version``, a malformed command line) raise ``SystemExit``.
    """
    old_stdout = sys.stdout
    guard = _GuardedStdout(old_stdout) if old_stdout is not None else None
    capture = _CapturedStderr()
    prefix, error = "flatdesign", None
    with contextlib.ExitStack() as stack:
        caught = stack.enter_context(warnings.catch_warnings(record=True))
        warnings.simplefilter("default")
        stack.enter_context(capture)
        if guard is not None:
            sys.stdout = guard
            stack.callback(setattr, sys, "stdout", old_stdout)
        try:
            prefix, code, error = _parse_and_run(argv)
            if guard is not None:
                guard.flush()
        except _OutputLost as exc:
            code, error = EXIT_BAD_INPUT, f"cannot write to stdout ({exc}); the output is lost"
        except KeyboardInterrupt:
            code, error = 130, "interrupted"
        except SystemExit:  # argparse printed its message (or the help) already
            if guard is not None:
                with contextlib.suppress(_OutputLost):
                    guard.flush()
            raise
        except BaseException:
            # A bug, not bad input: show what the libraries said, then the traceback.
            stack.close()
            if capture.text:
                sys.stderr.write(capture.text)
            raise
    if error is not None:
        print(f"{prefix}: {'interrupted' if code == 130 else 'error: ' + _one_line(error)}", file=sys.stderr)
    elif code != EXIT_BAD_INPUT:
        note = _summary_note(capture.text, caught)
        if note:
            print(f"{prefix}: note: {_one_line(note)}", file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
