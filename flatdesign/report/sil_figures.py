"""Software in the loop figures: the exported C controller against the Python one.

* :func:`sil_data` / :func:`sil_plot` -- the two closed loops of one design on
  the same plant (:func:`flatdesign.export.sil.sil_comparison`: the Python/CasADi
  controller, then the compiled C controller in its place) and the figure of
  their trajectories, actuator commands and differences.

Building an export with the strict flags is :func:`flatdesign.export.sil.build_export`.

Examples
--------
>>> import dataclasses
>>> from flatdesign.simulation.design import load_design
>>> data = sil_data(dataclasses.replace(load_design("default"), duration=1.0))  # doctest: +SKIP
>>> data.max_position_difference_m < 1e-9  # doctest: +SKIP
True
"""

from __future__ import annotations

import dataclasses

import numpy as np

from flatdesign.export.sil import SilData, sil_comparison
from flatdesign.report.figures import new_figure
from flatdesign.report.units import actuator_units

__all__ = ["SilData", "sil_data", "sil_plot"]


def sil_data(design, c_controller=None, python_result=None) -> SilData:
    """The numbers of :func:`sil_plot`: :func:`flatdesign.export.sil.sil_comparison` of ``design``, with units."""
    data = sil_comparison(design, c_controller, python_result)
    return dataclasses.replace(data, actuator_units=actuator_units(design.model))


def sil_plot(data: SilData, t_max: float | None = None):
    """Three panels: both trajectories, ``|p_C - p_Py|`` and ``max |act_C - act_Py|`` over time."""
    fig, axes = new_figure(1, 3, figsize=(14, 4.2))
    units = set(data.actuator_units)
    unit = units.pop() if len(units) == 1 else ""  # one unit for all actuators, or none shown
    keep = data.t <= (t_max if t_max is not None else data.t[-1])
    ax = axes[0]
    ax.plot(data.reference[keep, 0], data.reference[keep, 1], "k:", label="reference")
    ax.plot(data.python_states[keep, 0], data.python_states[keep, 1], lw=3, alpha=0.5, label="Python controller")
    ax.plot(data.c_states[keep, 0], data.c_states[keep, 1], "--", label="C controller")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    for ax, values, label, title in (
            (axes[1], data.position_difference_m, "|p_C - p_Py| (m)",
             f"position difference, max {data.max_position_difference_m:.2e} m"),
            (axes[2], data.actuator_difference, "max |act_C - act_Py|" + (f" ({unit})" if unit else ""),
             f"actuator difference, max {data.max_actuator_difference:.2e}" + (f" {unit}" if unit else ""))):
        ax.plot(data.t[keep], values[keep])
        ax.set_xlabel("t (s)")
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=10)
        if not np.any(values[keep]):
            ax.text(0.5, 0.5, "identical at every sample", transform=ax.transAxes, ha="center")
    return fig
