"""Robustness figures: model-mismatch sensitivity maps and error-envelope regions.

Figures only; their numbers come from :mod:`flatdesign.simulation.robustness`
(:func:`~flatdesign.simulation.robustness.sensitivity_data`,
:func:`~flatdesign.simulation.robustness.error_envelope_data`).

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> from flatdesign.simulation.robustness import sensitivity_data
>>> fig = sensitivity_plot(sensitivity_data(load_design("default"), n=3, duration=20.0))
>>> len(fig.axes) >= 2
True
"""

from __future__ import annotations

import numpy as np

from flatdesign.report.figures import new_figure
from flatdesign.simulation.robustness import EnvelopeData, SensitivityData

__all__ = ["sensitivity_plot", "error_envelope_plot"]


def sensitivity_plot(data: SensitivityData):
    """Two maps over the mismatch grid: steady-state error and settling time; unsettled cells marked."""
    fig, axes = new_figure(1, 2, figsize=(11, 4.2))
    extent = [(data.factor_b[0] - 1) * 100, (data.factor_b[-1] - 1) * 100,
              (data.factor_a[0] - 1) * 100, (data.factor_a[-1] - 1) * 100]
    for ax, values, title, unit in ((axes[0], data.steady_state_error_m * 1e3, "steady-state mean |e|", "mm"),
                                    (axes[1], data.settling_time_s, "settling time (|e| <= 0.01 m)", "s")):
        shown = np.where(data.settled, values, np.nan)
        im = ax.imshow(shown, origin="lower", extent=extent, aspect="auto", cmap="viridis")
        fig.colorbar(im, ax=ax, label=unit)
        bad = np.argwhere(~data.settled)
        if bad.size:
            ax.scatter((data.factor_b[bad[:, 1]] - 1) * 100, (data.factor_a[bad[:, 0]] - 1) * 100,
                       marker="x", color="red", label="not settled")
            ax.legend(fontsize=8, loc="upper right")
        ax.set_xlabel(f"{data.parameters[1]} error (%)")
        ax.set_ylabel(f"{data.parameters[0]} error (%)")
        ax.set_title(title)
    return fig


def error_envelope_plot(data: EnvelopeData, t_max: float | None = None):
    """|e(t)| band (median, 95 %, max) and the region of the plane the runs cover."""
    fig, axes = new_figure(1, 2, figsize=(11, 4.2))
    ax = axes[0]
    keep = data.t <= (t_max if t_max is not None else data.t[-1])
    ax.fill_between(data.t[keep], 0, data.max[keep], color="C0", alpha=0.15, label="max")
    ax.fill_between(data.t[keep], 0, data.p95[keep], color="C0", alpha=0.35, label="95 %")
    ax.plot(data.t[keep], data.median[keep], color="C0", label="median")
    ax.axhline(0.01, color="gray", lw=0.6, ls="--", label="0.01 m")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|p - p_d| (m)")
    ax.set_title(f"error envelope over {data.runs} runs")
    ax.legend(fontsize=8)
    ax = axes[1]
    for path in data.paths:
        ax.plot(path[keep, 0], path[keep, 1], color="C1", lw=0.4, alpha=0.3)
    ax.plot(data.reference[:, 0], data.reference[:, 1], "k--", lw=1, label="reference")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("region covered by the runs")
    ax.legend(fontsize=8)
    return fig
