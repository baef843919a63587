"""Exception types raised by flatdesign for bad input.

Every error a user can trigger derives from :class:`FlatdesignError` and from
``ValueError`` or ``TypeError``, so callers may catch either the flatdesign
type or the standard one. Messages name the argument, what was expected and
what was received.
"""


class FlatdesignError(Exception):
    """Base of every flatdesign error caused by user input."""


class PlantDescriptionError(FlatdesignError, ValueError):
    """A plant description is malformed (dimensions, symbols, flat output)."""


class PlantTypeError(FlatdesignError, TypeError):
    """A plant description field has the wrong type."""


class PlantFileError(PlantDescriptionError):
    """A plant file (``--plant-file``, ``[plant] file``) cannot be loaded: missing, untrusted, raising, no ``MODEL``."""


class ParameterError(FlatdesignError, ValueError):
    """A numeric parameter is out of range, non-finite or inconsistent."""


class ParameterTypeError(FlatdesignError, TypeError):
    """A numeric parameter has the wrong type."""


class TransferFunctionError(FlatdesignError, ValueError):
    """An outer-loop transfer function is invalid (degree, zero denominator...)."""


class ExpressionParseError(FlatdesignError, ValueError):
    """A transfer-function expression typed by a user is rejected by the safe parser."""


class DesignFileError(FlatdesignError, ValueError):
    """A TOML design file has an unknown key, a wrong type or a non-physical value."""


class ExportError(FlatdesignError, ValueError):
    """C export failed because of an invalid option or output directory."""


def describe(value):
    """Return a short, safe description of ``value`` for error messages."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(value).__name__})"


class OutputPathError(FlatdesignError, ValueError):
    """An output path (e.g. a figure directory) cannot be created or written."""


class CompilerError(ExportError):
    """No usable C compiler, or it rejected generated code (message names ``CC``)."""


class OptimizationError(FlatdesignError, ValueError):
    """An optimal-control problem has no solution for this input (infeasible, or the solver failed)."""


class SweepInterrupted(FlatdesignError, RuntimeError):
    """A Monte Carlo sweep stopped by Ctrl-C; the runs already finished are kept (``done``, ``records``)."""

    def __init__(self, message, done=0, total=0, records=None):
        super().__init__(message)
        self.done, self.total, self.records = done, total, records


class NotebookStallError(FlatdesignError, RuntimeError):
    """A notebook cell waited on a kernel that neither computed nor answered (``report.notebook_kernel``)."""
