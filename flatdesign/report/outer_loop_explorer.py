"""Interactive outer-loop design for JupyterLab (notebook ``02_outer_loop_design``).

An :class:`OuterLoopExplorer` holds ipywidgets sliders for the loop type and
gains. Every change re-certifies ``G`` exactly (:func:`flatdesign.control.certification.certify`)
and redraws the Criterion 2 plot, the pole map and the error response. The
logic lives here, not in the notebook, so tests can drive the callback headless.

``display(explorer)`` shows one output with two representations: the live
widget (``application/vnd.jupyter.widget-view+json``) and a static one
(``text/html``: the verdicts and the three figures as embedded PNGs). A front
end that runs widgets, JupyterLab, shows the widget; anything else shows the
static view: the HTML report, nbconvert, a notebook viewer, a front end whose
widget manager is gone. Which one applies is the front end's choice, so no
guess about whether a front end is attached is needed (nbclient, too, opens
widget comms). Inside a kernel the callback always redraws the widget's own
figures; the static view shows the gains at display time.

The figures are ``Image`` widgets, not an ``Output`` area: nbclient answers
every output captured by an ``Output`` widget with a message back to the
kernel while it waits for the cell's reply, and that send can swallow the
reply's wake-up (see :mod:`flatdesign.report.notebook_kernel`); ``Image``
widgets are only state, which nbclient stores without answering.

Examples
--------
>>> ex = OuterLoopExplorer(kind="pd", kp=0.5, kd=1.0)
>>> ex.certificate.criterion2   # kp < 1: |G(0)| < 1
False
>>> ex.sliders["kp"].value = 4.0
>>> ex.certificate.criterion2
True
>>> bundle = ex._repr_mimebundle_()
>>> bundle["text/html"].count("data:image/png;base64,"), "Criterion 2</b> &#10004; holds" in bundle["text/html"]
(3, True)
"""

from __future__ import annotations

import html

from flatdesign.control.certification import certify, threshold_text
from flatdesign.control.outer_loop import pd_loop, pid_loop
from flatdesign.report.notebook_display import figure_png, png_row_html
from flatdesign.report.outer_loop_figures import (
    criterion2_data,
    criterion2_plot,
    error_response_data,
    error_response_plot,
    pole_map_data,
    pole_map_plot,
)

__all__ = ["OuterLoopExplorer", "in_kernel"]

FIGURE_TITLES = ("Criterion 2: |G(iw) + w²| against 1", "poles", "error response from e(0) = 0.2 m")
STATIC_CLASS = "flatdesign-explorer-static"


def in_kernel() -> bool:
    """True inside an IPython kernel, where a front end may show the widget's figures."""
    try:
        from IPython import get_ipython  # optional: IPython, the notebooks extra
    except ImportError:  # pragma: no cover - IPython comes with the notebooks extra
        return False
    shell = get_ipython()
    return shell is not None and hasattr(shell, "kernel")


class OuterLoopExplorer:
    """Sliders for a PD or PID outer loop ``G`` with live verdicts and plots.

    Parameters
    ----------
    kind : {"pd", "pid"}
    kp, ki, kd : float
        Initial gains of ``G = -(kp + ki/s + kd s)`` (``ki`` unused for PD).

    Attributes
    ----------
    certificate : Certificate
        The exact verdicts at the current gains.
    pngs : tuple of bytes
        The figures at the current gains as PNG, rendered on demand.
    """

    def __init__(self, kind="pd", kp=4.0, ki=1.0, kd=3.0):
        import ipywidgets as w  # optional: ipywidgets, the notebooks extra

        self.kind = w.ToggleButtons(options=["pd", "pid"], value=kind, description="loop")
        self.sliders = {
            "kp": w.FloatLogSlider(value=kp, base=10, min=-2, max=3, step=0.01, description="kp (1/s²)"),
            "ki": w.FloatLogSlider(value=ki, base=10, min=-3, max=3, step=0.01, description="ki (1/s³)"),
            "kd": w.FloatLogSlider(value=kd, base=10, min=-2, max=2, step=0.01, description="kd (1/s)"),
        }
        self.verdict = w.HTML()
        self.images = [w.Image(format="png") for _ in FIGURE_TITLES]
        self.plots = w.HBox(self.images)
        self._box = w.VBox([self.kind, *self.sliders.values(), self.verdict, self.plots])
        self.kind.observe(self._on_change, names="value")
        for slider in self.sliders.values():
            slider.observe(self._on_change, names="value")
        self.certificate = None
        self._pngs = None
        self.update()

    def transfer_function(self):
        g = {k: s.value for k, s in self.sliders.items()}
        if self.kind.value == "pd":
            return pd_loop(g["kp"], g["kd"])
        return pid_loop(g["kp"], g["ki"], g["kd"])

    def _on_change(self, _change):
        self.update()

    def update(self):
        """Re-certify and refresh verdict and plots (the widget callback)."""
        G = self.transfer_function()
        self.certificate = certify(G)
        c = self.certificate
        self.sliders["ki"].disabled = self.kind.value == "pd"
        mark = {True: "&#10004; holds", False: "&#10008; fails"}
        self.verdict.value = (
            f"<b>Criterion 1</b> {mark[c.criterion1]}: {html.escape(c.criterion1_reason)}<br>"
            f"<b>Criterion 2</b> {mark[c.criterion2]}: {html.escape(c.criterion2_reason)} "
            f"(min |G(iw)+w²| = {threshold_text(c.criterion2_min, c.criterion2_margin, 4)} "
            f"at w = {c.criterion2_omega:.4g} rad/s)")
        self._pngs = None
        if in_kernel():
            pngs = self.pngs
            for image, png in zip(self.images, pngs + (b"",) * (len(self.images) - len(pngs))):
                image.value = png
                image.layout.display = None if png else "none"  # no error response for an unstable loop
        return c

    def figures(self):
        """The figures at the current gains: Criterion 2 and poles, plus the error response if stable."""
        G = self.transfer_function()
        figs = [criterion2_plot(criterion2_data(G)), pole_map_plot(pole_map_data(G))]
        if self.certificate.criterion1:
            figs.append(error_response_plot(error_response_data(G, e0=0.2, e_dot0=0.0)))
        return figs

    @property
    def pngs(self) -> tuple:
        if self._pngs is None:
            self._pngs = tuple(figure_png(fig) for fig in self.figures())
        return self._pngs

    def gains_text(self) -> str:
        """The loop and its gains, e.g. ``PD, kp = 4, kd = 3``."""
        names = ("kp", "kd") if self.kind.value == "pd" else ("kp", "ki", "kd")
        return ", ".join([self.kind.value.upper()] + [f"{n} = {self.sliders[n].value:.4g}" for n in names])

    def static_html(self) -> str:
        """The verdicts and figures at the current gains as one HTML block, PNGs embedded."""
        return (f'<div class="{STATIC_CLASS}"><p><i>Static view at {html.escape(self.gains_text())}: '
                "open the notebook in JupyterLab to move the sliders.</i></p>"
                f"<p>{self.verdict.value}</p>{png_row_html(self.pngs, FIGURE_TITLES)}</div>")

    def _repr_mimebundle_(self, include=None, exclude=None):
        bundle = self._box._repr_mimebundle_(include=include, exclude=exclude)
        c = self.certificate
        bundle["text/plain"] = (f"OuterLoopExplorer({self.gains_text()}): criterion 1 "
                                f"{'holds' if c.criterion1 else 'fails'}, criterion 2 "
                                f"{'holds' if c.criterion2 else 'fails'}")
        bundle["text/html"] = self.static_html()
        return bundle

    def widget(self):
        """The live widget alone (no static fallback)."""
        return self._box
