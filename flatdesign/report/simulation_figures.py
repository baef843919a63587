"""The article's simulation figures, for any planar plant: numbers (``*_data``) apart from drawing (``*_plot``).

``trajectory_data`` / ``trajectory_plot``: reference and path of the first
two flat-output components (Fig. 15); ``rates_data`` / ``rates_plot``: each
angle of the plant state (the heading ``theta(t)``) and its rate
(``Omega(t)``) from the actuated dynamics (Fig. 16); ``errors_data`` /
``errors_plot``: the flat-output errors and ``|e|`` (Fig. 17). Figures are
drawn without pyplot (:mod:`flatdesign.report.figures`), so importing this
module never needs a display.

Examples
--------
>>> import dataclasses
>>> from flatdesign.simulation.design import load_design
>>> from flatdesign.simulation.simulator import simulate
>>> res = simulate(dataclasses.replace(load_design("default"), duration=1.0))
>>> sorted(errors_data(res))
['abs', 't', 'x', 'y']
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from flatdesign.errors import OutputPathError, ParameterError
from flatdesign.report.figures import new_figure, save

__all__ = ["trajectory_data", "rates_data", "errors_data", "trajectory_plot", "rates_plot", "errors_plot",
           "write_figures", "prepare_output_directory"]


def trajectory_data(result) -> dict:
    """Reference ``(x_d, y_d)`` and plant ``(x, y)`` paths (m): the first two flat-output components."""
    y = result.error + result.ref[:, :result.error.shape[1]]
    return {"x_ref": result.ref[:, 0], "y_ref": result.ref[:, 1], "x": y[:, 0], "y": y[:, 1]}


def rates_data(result, design) -> dict:
    """The plant's first angle state ``theta(t)`` (rad, unwrapped) and its rate ``Omega(t)`` (rad/s).

    The rate comes from the actuated dynamics at the applied actuators (the
    DDWMR's model B), not from differentiating the samples.
    """
    loop = design.inner
    angles = [loop.plant_states.index(s) for s in loop.plant.angles]
    if not angles:
        raise ParameterError(f"design: plant {design.model.name!r} has no angle state to plot")
    k = angles[0]
    n = result.t.size
    f = loop.actuated_dynamics.map(n)
    x_dot = np.array(f(result.state.T, result.actuators.T, np.tile(design.plant.vector[:, None], (1, n))))
    return {"t": result.t, "omega": x_dot[k], "theta": np.unwrap(result.state[:, k]),
            "name": loop.plant_states[k].name}


def errors_data(result) -> dict:
    """Flat-output errors ``e_x, e_y`` and ``|e|`` (m) over time."""
    return {"t": result.t, "x": result.error[:, 0], "y": result.error[:, 1], "abs": result.error_norm}


def trajectory_plot(data, path=None):
    """Fig. 15: desired and actual trajectory."""
    fig, ax = new_figure(figsize=(5, 5))
    ax.plot(data["x"], data["y"], color="C1", linewidth=1.5, label="robot $z$")
    # drawn last and dashed so the reference stays visible where the robot tracks it
    ax.plot(data["x_ref"], data["y_ref"], "--", color="C0", linewidth=1.2, label="reference $z_d$", zorder=3)
    ax.plot(data["x"][0], data["y"][0], "o", label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend()
    return _finish(fig, path)


def rates_plot(data, path=None):
    """Fig. 16: angular velocity and heading."""
    fig, (a1, a2) = new_figure(2, 1, sharex=True, figsize=(6, 5))
    a1.plot(data["t"], data["omega"])
    a1.set_ylabel(r"$\Omega$ (rad/s)")
    a2.plot(data["t"], data["theta"])
    a2.set_ylabel(r"$\theta$ (rad)")
    a2.set_xlabel("t (s)")
    return _finish(fig, path)


def errors_plot(data, path=None):
    """Fig. 17: position errors."""
    fig, ax = new_figure(figsize=(6, 4))
    ax.plot(data["t"], data["x"], label="$e_x$")
    ax.plot(data["t"], data["y"], label="$e_y$")
    ax.plot(data["t"], data["abs"], label="$|e|$")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("error (m)")
    ax.legend()
    return _finish(fig, path)


def _finish(fig, path):
    return save(fig, path)


def prepare_output_directory(directory) -> Path:
    """Create ``directory`` (with parents) and check it is writable; return it as a Path.

    Call it before a long computation so a bad path fails at once. An
    :class:`OSError` becomes :class:`~flatdesign.errors.OutputPathError`.

    Examples
    --------
    >>> prepare_output_directory("/etc/passwd/x")  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    flatdesign.errors.OutputPathError: plot directory '/etc/passwd/x': cannot create it: ...
    """
    out = Path(directory)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(f"plot directory {str(out)!r}: cannot create it: {exc.strerror or exc}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise OutputPathError(f"plot directory {str(out)!r}: not writable")
    return out


def write_figures(result, design, directory) -> list:
    """Write Figs. 15-17 as PNG files into ``directory``; return their paths.

    A directory that cannot be created or written raises
    :class:`~flatdesign.errors.OutputPathError`.
    """
    out = prepare_output_directory(directory)
    paths = [out / "fig15_trajectory.png", out / "fig16_rates.png", out / "fig17_errors.png"]
    try:
        trajectory_plot(trajectory_data(result), paths[0])
        rates_plot(rates_data(result, design), paths[1])
        errors_plot(errors_data(result), paths[2])
    except OSError as exc:
        raise OutputPathError(f"plot directory {str(out)!r}: cannot write a figure: {exc.strerror or exc}") from None
    return paths


def baseline_comparison_plot(rows, path=None):
    """Bar chart of settling time per method and start (matplotlib, Agg); saves to ``path`` if given.

    Returns the :class:`matplotlib.figure.Figure`.
    """
    methods = list(dict.fromkeys(r["method"] for r in rows))
    starts = list(dict.fromkeys((r["offset_m"], r["bearing_rad"], r["heading_error_rad"]) for r in rows))
    fig, ax = new_figure(figsize=(max(6, 0.5 * len(starts) + 3), 4))
    width = 0.8 / len(methods)
    for i, method in enumerate(methods):
        vals = {(r["offset_m"], r["bearing_rad"], r["heading_error_rad"]):
                (r["settling_time_s"] if r["settled"] else np.nan) for r in rows if r["method"] == method}
        ax.bar(np.arange(len(starts)) + i * width, [vals.get(s, np.nan) for s in starts], width, label=method)
    ax.set_xticks(np.arange(len(starts)) + 0.4 - width / 2)
    ax.set_xticklabels([f"{o:g} m\n{b:.2f}\n{h:.2f}" for o, b, h in starts], fontsize=7)
    ax.set_ylabel("settling time to 0.01 m (s); missing = not settled")
    ax.set_xlabel("initial offset / bearing (rad) / heading error (rad)")
    ax.legend(fontsize=8)
    return save(fig, path)
