"""One way to make, title, annotate and save a figure, shared by every ``*_plot`` function.

Figures are :class:`DisplayFigure` objects with an Agg canvas, never pyplot:
plotting works headless, never switches the user's backend and leaves no
global state behind. IPython shows a ``DisplayFigure`` as a PNG through its
``_repr_png_``, so ``display(fig)`` works in every notebook, inline backend or not.

Every figure of the reports carries a title naming its design
(:func:`set_title`), keeps its legends off the data (:func:`legend_outside`)
and is written atomically in PNG, SVG or PDF (:func:`save`).
"""

from __future__ import annotations

import io
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flatdesign.errors import OutputPathError, ParameterError
from flatdesign.files import write_bytes_atomic

__all__ = ["FIGURE_FORMATS", "DisplayFigure", "new_figure", "set_title", "legend_outside", "save"]

#: File formats a figure may be written in (``flatdesign simulate --format``).
FIGURE_FORMATS = ("png", "svg", "pdf")


class DisplayFigure(Figure):
    """A matplotlib Figure that IPython renders as PNG without pyplot."""

    def _repr_png_(self):
        buf = io.BytesIO()
        self.savefig(buf, format="png", dpi=100, bbox_inches="tight")
        return buf.getvalue()


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize=(6.4, 4.2), **subplot_kw):
    """Return ``(fig, axes)`` like ``pyplot.subplots`` but without pyplot.

    Examples
    --------
    >>> fig, ax = new_figure()
    >>> _ = ax.plot([0, 1], [0, 1])
    >>> fig._repr_png_()[:4] == b"\\x89PNG"
    True
    """
    fig = DisplayFigure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, **subplot_kw)
    return fig, axes


def set_title(fig, what: str, design: str | None = None):
    """Title ``fig`` with ``what``, prefixed by the design's name when given; return ``fig``.

    Examples
    --------
    >>> fig, _ = new_figure()
    >>> set_title(fig, "actuator commands", "default").get_suptitle()
    'default: actuator commands'
    """
    fig.suptitle(f"{design}: {what}" if design else what)
    return fig


def legend_outside(ax, side: str = "right", **kwargs):
    """A legend outside ``ax`` (to its ``"right"`` or ``"below"`` it), so it never covers the data; return it.

    The figure's constrained layout makes room for it.

    Examples
    --------
    >>> fig, ax = new_figure()
    >>> _ = ax.plot([0, 1], label="a")
    >>> legend_outside(ax).get_texts()[0].get_text()
    'a'
    """
    kwargs.setdefault("fontsize", 8)
    if side == "below":
        kwargs.setdefault("ncols", 3)
        return ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.18), borderaxespad=0.0, **kwargs)
    if side != "right":
        raise ParameterError(f"side: expected 'right' or 'below', got {side!r}")
    return ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, **kwargs)


def save(fig, path, dpi: int = 120):
    """Write ``fig`` to ``path`` if given (format from its suffix: png, svg or pdf), atomically; return ``fig``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> fig, ax = new_figure()
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "f.svg"
    >>> _ = save(fig, p)
    >>> p.read_bytes()[:5]
    b'<?xml'
    """
    if path is not None:
        fmt = Path(path).suffix.lower().lstrip(".")
        if fmt not in FIGURE_FORMATS:
            raise OutputPathError(f"figure: {path}: expected a file name ending in "
                                  f"{', '.join('.' + f for f in FIGURE_FORMATS)}, got {Path(path).suffix or 'none'!r}")
        buf = io.BytesIO()
        # fixed metadata: the same figure gives the same bytes (no creation date in SVG/PDF)
        metadata = {"Date": None} if fmt in ("svg", "pdf") else None
        fig.savefig(buf, format=fmt, dpi=dpi, metadata=metadata)
        write_bytes_atomic(path, buf.getvalue(), "figure", OutputPathError)
    return fig
