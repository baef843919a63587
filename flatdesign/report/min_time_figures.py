"""The minimum-time benchmark drawn against the controller (numbers: :func:`flatdesign.simulation.min_time.min_time_data`).

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> from flatdesign.simulation.min_time import min_time_data
>>> fig = min_time_plot(min_time_data(load_design("default"), intervals=20))  # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np

from flatdesign.report.figures import legend_outside, new_figure, save, set_title
from flatdesign.simulation.min_time import MinTimeData

__all__ = ["min_time_plot"]


def min_time_plot(data: MinTimeData, path=None, *, design=None):
    """Figure: paths in the plane, distance to the reference and actuators, optimal vs controller."""
    fig, axes = new_figure(1, 3, figsize=(14, 4.6))
    a, b = data.flat_indices[:2]
    ax = axes[0]
    ax.plot(data.reference[:, 0], data.reference[:, 1], "k:", label="reference")
    ax.plot(data.closed_loop_states[:, a], data.closed_loop_states[:, b], label="controller")
    ax.plot(data.optimal_states[:, a], data.optimal_states[:, b], "o-", ms=2,
            label=f"time-optimal (T*={data.min_time_s:.2f} s)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    legend_outside(ax, side="below", ncols=1)
    ax = axes[1]
    flat = list(data.flat_indices)
    err = np.linalg.norm(data.closed_loop_states[:, flat] - data.reference, axis=1)
    ax.semilogy(data.closed_loop_t, np.maximum(err, 1e-6), label="controller |e|")
    ax.axvline(data.min_time_s, color="C1", label="T*")
    ax.axvline(data.settling_time_s, color="C0", ls="--", label=f"settling ({data.settling_tolerance_m:g} m)")
    ax.axhline(data.settling_tolerance_m, color="gray", lw=0.5)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|y - y_d| (m)")
    legend_outside(ax, side="below", ncols=1)
    ax = axes[2]
    # each actuator's place in its range: -1 on the lower bound, +1 on the upper
    optimal = data.actuator_ranges.signed_fraction(data.optimal_actuators)
    closed = data.actuator_ranges.signed_fraction(data.closed_loop_actuators)
    for i, name in enumerate(data.actuator_names):
        ax.step(data.optimal_t[:-1], optimal[:, i], where="post", label=f"{name} optimal")
        ax.plot(data.closed_loop_t, closed[:, i], lw=0.8, alpha=0.6, label=f"{name} controller")
    for sign in (1, -1):
        ax.axhline(sign, color="k", lw=0.5)
    ax.set_xlim(0, data.closed_loop_t[-1])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("actuator in its range (±1: a bound)")
    legend_outside(ax, side="below", ncols=2, fontsize=7)
    return save(set_title(fig, f"minimum-time catch-up (T* = {data.min_time_s:.3g} s) against the controller",
                          design), path)
