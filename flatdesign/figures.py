"""One way to make a figure, shared by every ``*_plot`` function.

Figures are bare :class:`matplotlib.figure.Figure` objects with an Agg canvas,
never pyplot: plotting works headless, never switches the user's backend (the
notebooks keep their inline backend) and leaves no global state behind.
Notebooks show them with ``display(fig)``.
"""

from __future__ import annotations


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize=(6.4, 4.2), **subplot_kw):
    """Return ``(fig, axes)`` like ``pyplot.subplots`` but without pyplot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, **subplot_kw)
    return fig, axes


def save(fig, path, dpi: int = 120):
    """Write ``fig`` to ``path`` if given; return ``fig``."""
    if path is not None:
        fig.savefig(path, dpi=dpi)
    return fig
