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

from flatdesign.report.figures import legend_outside, new_figure, save, set_title
from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M
from flatdesign.simulation.robustness import EnvelopeData, SensitivityData

__all__ = ["sensitivity_plot", "error_envelope_plot"]

#: Bottom of the log scale (m) when the median |e| is exactly zero throughout.
LOG_FLOOR_M = 1e-16


def sensitivity_plot(data: SensitivityData, *, design=None):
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
            legend_outside(ax, side="below")  # the colorbar holds the right side
        ax.set_xlabel(f"{data.parameters[1]} error (%)")
        ax.set_ylabel(f"{data.parameters[0]} error (%)")
        ax.set_title(title)
    return set_title(fig, "sensitivity to plant-parameter mismatch", design)


def error_envelope_plot(data: EnvelopeData, t_max: float | None = None, *, design=None, path=None):
    """|e(t)| band over the runs (median, 95 %, max; log scale, the settling band marked) and the region
    of the plane the runs cover."""
    fig, axes = new_figure(1, 2, figsize=(12, 4.4))
    ax = axes[0]
    keep = data.t <= (t_max if t_max is not None else data.t[-1])
    median = data.median[keep]
    positive = median[median > 0]
    floor = 0.5 * float(positive.min()) if positive.size else LOG_FLOOR_M  # zeros have no logarithm
    floor = min(floor, 0.5 * SETTLING_TOLERANCE_M)  # the settling line always shows
    t = data.t[keep]
    ax.fill_between(t, floor, np.maximum(data.max[keep], floor), color="C0", alpha=0.15, label="max over runs")
    ax.fill_between(t, floor, np.maximum(data.p95[keep], floor), color="C0", alpha=0.35, label="95th percentile")
    ax.plot(t, np.maximum(data.median[keep], floor), color="C0", label="median")
    ax.axhline(SETTLING_TOLERANCE_M, color="C2", lw=1, ls="--", label=f"{SETTLING_TOLERANCE_M:g} m (settled)")
    ax.set_yscale("log")
    ax.set_ylim(bottom=floor)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|e| (m, log scale)")
    ax.set_title(f"envelope of |e| over {data.runs} runs")
    legend_outside(ax)
    ax = axes[1]
    for run_path in data.paths:
        ax.plot(run_path[keep, 0], run_path[keep, 1], color="C1", lw=0.4, alpha=0.3)
    ax.plot([], [], color="C1", lw=1, label="runs")
    ax.plot(data.reference[keep, 0], data.reference[keep, 1], "k--", lw=1, label="reference")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("region covered by the runs")
    legend_outside(ax)
    return save(set_title(fig, f"Monte Carlo sweep, {data.runs} runs", design), path)
