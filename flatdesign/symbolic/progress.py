"""Progress of the long symbolic stages, a derivation and its proofs, for a terminal.

A stage says what it starts with :func:`stage`; nothing is printed unless a
caller listens (:func:`reporting`), so a library call stays silent. The CLI
listens with a :class:`TerminalProgress` when its stderr is a terminal: a
derivation that takes longer than :data:`QUIET_S` (a towed trailer's takes about
a minute) then shows each stage it reaches, and a short one shows
nothing. A derivation or proof that comes from the cache reports no stage.

Examples
--------
>>> seen = []
>>> with reporting(seen.append):
...     stage("rho")
>>> stage("after")            # nobody listens: nothing happens
>>> seen
['rho']
"""

from __future__ import annotations

import contextlib
import contextvars
import time

__all__ = ["QUIET_S", "TerminalProgress", "reporting", "stage"]

#: Seconds of a derivation before its stages are shown.
QUIET_S = 5.0

_LISTENER = contextvars.ContextVar("flatdesign_symbolic_progress", default=None)


def stage(text: str) -> None:
    """Report that a stage starts (``"proof flat_output_roundtrip, chart forward"``) to the listener, if any."""
    listener = _LISTENER.get()
    if listener is not None:
        listener(text)


@contextlib.contextmanager
def reporting(listener):
    """Within the block, every :func:`stage` calls ``listener(text)`` (a context variable: per thread)."""
    token = _LISTENER.set(listener)
    try:
        yield listener
    finally:
        _LISTENER.reset(token)


class TerminalProgress:
    """Writes ``derive: <stage> (<t> s)`` lines to ``stream`` once ``quiet_s`` have passed since it was made.

    Examples
    --------
    >>> import io
    >>> clock = iter([0.0, 1.0, 7.5]).__next__
    >>> out = io.StringIO()
    >>> progress = TerminalProgress(out, clock=clock)
    >>> progress("prolongations"); progress("proofs")
    >>> out.getvalue()
    'derive: proofs (7.5 s)\\n'
    """

    def __init__(self, stream, quiet_s: float = QUIET_S, clock=time.monotonic):
        self.stream, self.quiet_s, self.clock = stream, quiet_s, clock
        self.start = clock()

    def __call__(self, text: str) -> None:
        elapsed = self.clock() - self.start
        if elapsed >= self.quiet_s:
            print(f"derive: {text} ({elapsed:.1f} s)", file=self.stream, flush=True)
