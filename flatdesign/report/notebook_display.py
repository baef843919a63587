"""Display helpers for the notebooks: figures side by side, figures shown once.

matplotlib's inline backend shows every figure still open at the end of a
cell, so a figure passed to ``display`` would appear twice; :func:`show`
displays and closes. :func:`side_by_side` renders figures as PNG and lays
them out in one row of HTML (the images are embedded as ``data:`` URIs, so
the row survives the HTML export of ``make report``).

Examples
--------
>>> from flatdesign.report.figures import new_figure
>>> html = side_by_side_html([new_figure()[0]], ["empty"])
>>> html.count("data:image/png;base64,")
1
"""

from __future__ import annotations

import base64
import html
import io
import sys

__all__ = ["figure_png", "png_row_html", "side_by_side_html", "side_by_side", "show"]


def _close(fig):
    """Forget ``fig`` if pyplot manages it (figures of :mod:`flatdesign.report.figures` are not pyplot's)."""
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close(fig)


def figure_png(fig, dpi: int = 100) -> bytes:
    """PNG bytes of a matplotlib figure."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    return buf.getvalue()


def png_row_html(pngs, titles=None) -> str:
    """One HTML row of PNG images (bytes, embedded as ``data:`` URIs), each with its title above."""
    pngs = list(pngs)
    titles = list(titles) if titles is not None else [""] * len(pngs)
    cells = []
    for png, title in zip(pngs, titles):
        data = base64.b64encode(png).decode("ascii")
        cells.append(f'<div style="flex:1;min-width:0;text-align:center"><b>{html.escape(str(title))}</b><br>'
                     f'<img style="max-width:100%" alt="{html.escape(str(title) or "figure")}" '
                     f'src="data:image/png;base64,{data}"></div>')
    return f'<div style="display:flex;gap:12px;align-items:flex-start">{"".join(cells)}</div>'


def side_by_side_html(figs, titles=None, dpi: int = 100) -> str:
    """One HTML row of the figures (PNG, embedded), each with its title above; closes them."""
    pngs = []
    for fig in figs:
        pngs.append(figure_png(fig, dpi))
        _close(fig)
    return png_row_html(pngs, titles)


def side_by_side(figs, titles=None, dpi: int = 100):
    """Display :func:`side_by_side_html` in the notebook."""
    from IPython.display import HTML, display  # optional: IPython, the notebooks extra
    display(HTML(side_by_side_html(figs, titles, dpi)))


def show(*figs, dpi: int = 100):
    """Display each figure once (as a PNG, whatever the current backend) and close it.

    Rendering the PNG here rather than relying on IPython's figure formatter
    matters: modules that call ``matplotlib.use("Agg")`` switch the inline
    backend off, after which ``display(fig)`` shows only the figure's repr.

    Parameters
    ----------
    *figs : matplotlib.figure.Figure
        The figures, shown in order.
    dpi : int
        Resolution of the PNGs.
    """
    from IPython.display import Image, display  # optional: IPython, the notebooks extra
    for fig in figs:
        display(Image(data=figure_png(fig, dpi), format="png"))
        _close(fig)
