"""Interactive outer-loop design for JupyterLab (notebook ``02_outer_loop_design``).

An :class:`OuterLoopExplorer` holds ipywidgets sliders for the loop type and
gains. Every change re-certifies ``G`` exactly (:func:`flatdesign.control.certification.certify`)
and redraws the Criterion 2 plot, the pole map and the error response. The
logic lives here, not in the notebook, so tests can drive the callback headless.

Examples
--------
>>> ex = OuterLoopExplorer(kind="pd", kp=0.5, kd=1.0)
>>> ex.certificate.criterion2   # kp < 1: |G(0)| < 1
False
>>> ex.sliders["kp"].value = 4.0
>>> ex.certificate.criterion2
True
"""

from __future__ import annotations

import os

from flatdesign.control.certification import certify
from flatdesign.control.outer_loop import pd_loop, pid_loop
from flatdesign.report.outer_loop_figures import (
    criterion2_data, criterion2_plot, error_response_data, error_response_plot, pole_map_data, pole_map_plot)

HEADLESS_ENV = "FLATDESIGN_HEADLESS"


def is_headless() -> bool:
    """True without a live front end: ``make report``, ``make test``, or outside a kernel."""
    if os.environ.get(HEADLESS_ENV, "") not in ("", "0"):
        return True
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover - IPython comes with the notebooks extra
        return True
    shell = get_ipython()
    return shell is None or not hasattr(shell, "kernel")


class OuterLoopExplorer:
    """Sliders for a PD or PID outer loop ``G`` with live verdicts and plots.

    Parameters
    ----------
    kind : {"pd", "pid"}
    kp, ki, kd : float
        Initial gains of ``G = -(kp + ki/s + kd s)`` (``ki`` unused for PD).
    """

    def __init__(self, kind="pd", kp=4.0, ki=1.0, kd=3.0):
        import ipywidgets as w

        self.kind = w.ToggleButtons(options=["pd", "pid"], value=kind, description="loop")
        self.sliders = {
            "kp": w.FloatLogSlider(value=kp, base=10, min=-2, max=3, step=0.01, description="kp (1/s²)"),
            "ki": w.FloatLogSlider(value=ki, base=10, min=-3, max=3, step=0.01, description="ki (1/s³)"),
            "kd": w.FloatLogSlider(value=kd, base=10, min=-2, max=2, step=0.01, description="kd (1/s)"),
        }
        self.verdict = w.HTML()
        self.plots = w.Output()
        self.kind.observe(self._on_change, names="value")
        for slider in self.sliders.values():
            slider.observe(self._on_change, names="value")
        self.certificate = None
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
            f"<b>Criterion 1</b> {mark[c.criterion1]}: {c.criterion1_reason}<br>"
            f"<b>Criterion 2</b> {mark[c.criterion2]}: {c.criterion2_reason} "
            f"(min |G(iw)+w²| = {c.criterion2_min:.4g} at w = {c.criterion2_omega:.4g} rad/s)")
        if not is_headless():
            from IPython.display import clear_output, display

            with self.plots:
                clear_output(wait=True)
                for fig in self.figures():
                    display(fig)
        return c

    def figures(self):
        """The three figures at the current gains (static fallback when headless)."""
        G = self.transfer_function()
        figs = [criterion2_plot(criterion2_data(G)), pole_map_plot(pole_map_data(G))]
        if self.certificate.criterion1:
            figs.append(error_response_plot(error_response_data(G, e0=0.2, e_dot0=0.0)))
        return figs

    def widget(self):
        import ipywidgets as w

        return w.VBox([self.kind, *self.sliders.values(), self.verdict, self.plots])
