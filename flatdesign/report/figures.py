"""One way to make a figure, shared by every ``*_plot`` function.

Figures are :class:`DisplayFigure` objects with an Agg canvas, never pyplot:
plotting works headless, never switches the user's backend and leaves no
global state behind. IPython shows a ``DisplayFigure`` as a PNG through its
``_repr_png_``, so ``display(fig)`` works in every notebook, inline backend or not.
"""

from __future__ import annotations

import io

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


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


def save(fig, path, dpi: int = 120):
    """Write ``fig`` to ``path`` if given; return ``fig``."""
    if path is not None:
        fig.savefig(path, dpi=dpi)
    return fig
