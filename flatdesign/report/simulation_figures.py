"""Figures of one closed-loop run, for any plant: numbers (``*_data``) apart from drawing (``*_plot``).

The article's figures, generic over the flat-output channels and angles:

* ``trajectory_data`` / ``trajectory_plot``: reference and path of the first
  two flat-output components, with the reference's waypoints marked (Fig. 15);
* ``rates_data`` / ``rates_plot``: every angle state of the plant (a heading,
  a hitch angle, a pitch) and its rate from the actuated dynamics (Fig. 16);
* ``errors_data`` / ``errors_plot``: the flat-output errors and ``|e|`` (Fig. 17);

and the ones an engineer looks for first:

* ``actuator_data`` / ``actuator_plot``: every actuator command against its
  limit (in its unit, or normalized by the limit), the samples the controller
  saturated shaded;
* ``error_norm_data`` / ``error_norm_plot``: ``|e|`` on a log scale with the
  settling band (:data:`~flatdesign.simulation.metrics.SETTLING_TOLERANCE_M`)
  and a marker at the settling time of :mod:`flatdesign.simulation.metrics`.

Every ``*_plot`` takes ``design=`` (its name goes into the title) and keeps
its legend outside the axes. :func:`write_figures` writes them all, in PNG,
SVG or PDF. Figures are drawn without pyplot (:mod:`flatdesign.report.figures`),
so importing this module never needs a display.

Examples
--------
>>> import dataclasses
>>> from flatdesign.simulation.design import load_design
>>> from flatdesign.simulation.simulator import simulate
>>> d = dataclasses.replace(load_design("default"), duration=1.0)
>>> res = simulate(d)
>>> sorted(errors_data(res))
['abs', 'e', 'names', 't']
>>> actuator_data(res, d).units
('rad/s', 'rad/s')
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flatdesign.errors import OutputPathError, ParameterError
from flatdesign.files import prepare_directory
from flatdesign.report.figures import FIGURE_FORMATS, legend_outside, new_figure, save, set_title
from flatdesign.report.units import actuator_units
from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M, tracking_metrics

__all__ = ["ActuatorData", "ErrorNormData", "trajectory_data", "rates_data", "errors_data", "actuator_data",
           "error_norm_data", "trajectory_plot", "rates_plot", "errors_plot", "actuator_plot", "error_norm_plot",
           "saturated_spans", "write_figures", "figure_names", "check_format", "prepare_output_directory",
           "FIGURE_FORMATS"]

#: Bottom of the log scale (m) when |e| is exactly zero throughout (else half its smallest positive value).
LOG_FLOOR_M = 1e-16


def trajectory_data(result, design=None) -> dict:
    """Reference ``(x_d, y_d)`` and plant ``(x, y)`` paths (m): the first two flat-output components.

    With ``design``, ``"waypoints"`` holds the points its reference passes through (a
    waypoint or spline reference's ``points``, ``(k, 2)``), else None.
    """
    if result.error.shape[1] < 2:
        raise ParameterError("result: expected at least two flat-output components for a path in the plane, "
                             f"got {result.error.shape[1]}")
    y = result.error + result.ref[:, :result.error.shape[1]]
    points = tuple(getattr(design.reference, "points", ()) or ()) if design is not None else ()
    waypoints = np.array([p[:2] for p in points], dtype=float).reshape(-1, 2) if points else None
    return {"x_ref": result.ref[:, 0], "y_ref": result.ref[:, 1], "x": y[:, 0], "y": y[:, 1],
            "names": tuple(result.names["flat_output"][:2]), "waypoints": waypoints}


def rates_data(result, design) -> dict:
    """Every angle state of the plant (rad, unwrapped), ``"theta"`` (N, k), and its rate ``"omega"`` (rad/s).

    ``"names"`` are the angles' names, in the plant's order. The rates come from the plant's
    actuated dynamics at the applied actuators, not from differentiating the samples.
    """
    loop = design.inner
    angles = [loop.plant_states.index(s) for s in loop.plant.angles]
    if not angles:
        raise ParameterError(f"design: plant {design.model.name!r} has no angle state to plot")
    n = result.t.size
    f = loop.actuated_dynamics.map(n)
    x_dot = np.array(f(result.state.T, result.actuators.T, np.tile(design.plant.vector[:, None], (1, n))))
    return {"t": result.t, "omega": x_dot[angles].T, "theta": np.unwrap(result.state[:, angles], axis=0),
            "names": tuple(loop.plant_states[k].name for k in angles)}


def errors_data(result) -> dict:
    """Flat-output errors ``e`` (N, m) with their channel ``names``, and ``|e|`` (m) over time."""
    return {"t": result.t, "e": result.error, "names": tuple(result.names["flat_output"]),
            "abs": result.error_norm}


@dataclass(frozen=True, eq=False)
class ActuatorData:
    """Actuator commands against their ranges.

    ``commands`` (N, n_act) are held on ``[t[k], t[k] + sample_time)``; with
    ``normalized`` each is its place in its range, -1 on the lower bound and
    +1 on the upper (``command / limit`` for a symmetric limit; then the
    limit lines are at +-1 and ``units`` are ``""``). ``low`` and ``high`` are each actuator's
    range. ``saturated`` marks the samples the controller reported
    saturation at; ``spans`` (n, 2) are those samples merged into intervals
    of time. ``peak_fraction`` is the largest fraction of its range each
    actuator used (``max |command| / limit`` for a symmetric limit).
    """

    t: np.ndarray
    commands: np.ndarray
    low: np.ndarray
    high: np.ndarray
    names: tuple
    units: tuple
    saturated: np.ndarray
    spans: np.ndarray
    sample_time: float
    normalized: bool
    peak_fraction: np.ndarray

    @property
    def limit_lines(self) -> tuple:
        """Where the limit lines are drawn, per actuator: ``(low, high)``, or ``(-1, 1)`` when normalized."""
        if self.normalized:
            return -np.ones_like(self.high), np.ones_like(self.high)
        return self.low, self.high


def saturated_spans(t, saturated, sample_time) -> np.ndarray:
    """Runs of consecutive saturated samples as ``[start, end)`` intervals of time, shape (n, 2).

    Sample ``k`` holds its command on ``[t[k], t[k] + sample_time)``.

    Examples
    --------
    >>> saturated_spans([0.0, 0.1, 0.2, 0.3], [True, True, False, True], 0.1).round(3).tolist()
    [[0.0, 0.2], [0.3, 0.4]]
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(saturated, dtype=bool).reshape(-1)
    if s.shape != t.shape:
        raise ParameterError(f"saturated: expected {t.size} samples, got {s.size}")
    edges = np.diff(np.concatenate([[False], s, [False]]).astype(np.int8))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return np.column_stack([t[starts], t[ends] + sample_time]) if starts.size else np.zeros((0, 2))


def actuator_data(result, design, normalized: bool = False) -> ActuatorData:
    """Each actuator's command and its limit (the plant's, at the design's parameters); see :class:`ActuatorData`."""

    ranges = result.actuator_ranges
    commands = np.asarray(result.actuators, dtype=float)
    Ts = float(design.controller.sample_time)
    saturated = np.asarray(result.flags[:, 0], dtype=bool)
    units = ("",) * ranges.size if normalized else actuator_units(design.model)
    fraction = ranges.fraction(commands)
    return ActuatorData(result.t, ranges.signed_fraction(commands) if normalized else commands, ranges.low_array,
                        ranges.high_array, tuple(result.names["actuators"]), units, saturated,
                        saturated_spans(result.t, saturated, Ts), Ts, bool(normalized), np.max(fraction, axis=0))


@dataclass(frozen=True, eq=False)
class ErrorNormData:
    """``|e(t)|`` with the settling band and the settling time of :func:`~flatdesign.simulation.metrics.tracking_metrics`.

    ``settling_time_s`` is the last sample with ``|e| > tolerance`` (0 if
    none); ``settled`` says whether the last sample is within the band;
    ``settling_index`` is the sample of ``settling_time_s``.
    """

    t: np.ndarray
    norm: np.ndarray
    tolerance: float
    settling_time_s: float
    settling_index: int
    settled: bool
    steady_state_mean_error_m: float


def error_norm_data(result, tol: float = SETTLING_TOLERANCE_M) -> ErrorNormData:
    """``|e|`` and the settling marker of ``result`` (the metrics' own definition; see :class:`ErrorNormData`)."""
    m = tracking_metrics(result.t, result.error, tol=tol)
    k = int(np.searchsorted(result.t, m["settling_time_s"]))
    return ErrorNormData(result.t, result.error_norm, float(tol), m["settling_time_s"], k, m["settled"],
                         m["steady_state_mean_error_m"])


# --------------------------------------------------------------------------- plots

def trajectory_plot(data, path=None, *, design=None):
    """Fig. 15: desired and actual path in the plane."""
    fig, ax = new_figure(figsize=(6.4, 5))
    ax.plot(data["x"], data["y"], color="C1", linewidth=1.5, label="plant")
    # drawn last and dashed so the reference stays visible where the plant tracks it
    ax.plot(data["x_ref"], data["y_ref"], "--", color="C0", linewidth=1.2, label="reference", zorder=3)
    ax.plot(data["x"][0], data["y"][0], "o", color="C1", label="start")
    if data.get("waypoints") is not None:
        w = data["waypoints"]
        ax.plot(w[:, 0], w[:, 1], "s", color="C2", markerfacecolor="none", label="waypoints", zorder=4)
    ax.set_aspect("equal", adjustable="datalim")
    names = data.get("names", ("x", "y"))
    ax.set_xlabel(f"{names[0]} (m)")
    ax.set_ylabel(f"{names[1]} (m)")
    legend_outside(ax)
    set_title(fig, "path and reference", design)
    return save(fig, path)


def rates_plot(data, path=None, *, design=None):
    """Fig. 16: every angle and its rate, one line per angle."""
    fig, (a1, a2) = new_figure(2, 1, sharex=True, figsize=(6.4, 5))
    names = data["names"]
    for i, name in enumerate(names):
        a1.plot(data["t"], data["omega"][:, i], color=f"C{i}", label=f"d{name}/dt")
        a2.plot(data["t"], data["theta"][:, i], color=f"C{i}", label=name)
    a1.set_ylabel("rate (rad/s)" if len(names) > 1 else f"d{names[0]}/dt (rad/s)")
    a2.set_ylabel("angle (rad)" if len(names) > 1 else f"{names[0]} (rad)")
    a2.set_xlabel("t (s)")
    if len(names) > 1:
        legend_outside(a2)
    set_title(fig, f"{', '.join(names)} and {'their rates' if len(names) > 1 else 'its rate'}", design)
    return save(fig, path)


def errors_plot(data, path=None, *, design=None):
    """Fig. 17: flat-output errors per channel and ``|e|``."""
    fig, ax = new_figure(figsize=(6.4, 4))
    for i, name in enumerate(data["names"]):
        ax.plot(data["t"], data["e"][:, i], label=f"e_{name}")
    ax.plot(data["t"], data["abs"], color="k", linewidth=1, label="|e|")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("error (m)")
    legend_outside(ax)
    set_title(fig, "tracking errors", design)
    return save(fig, path)


def actuator_plot(data: ActuatorData, path=None, *, design=None):
    """One panel per actuator: its command (held over each sample), +-limit lines, saturated spans shaded."""
    n = data.high.size
    fig, axes = new_figure(n, 1, sharex=True, figsize=(7.2, 1.2 + 1.8 * n), squeeze=False)
    lows, highs = data.limit_lines
    for i, ax in enumerate(axes[:, 0]):
        unit = data.units[i]
        low, high = float(lows[i]), float(highs[i])
        ax.plot(data.t, data.commands[:, i], drawstyle="steps-post", color="C0", linewidth=1, label="command")
        text = f"±{high:.4g}" if low == -high else f"[{low:.4g}, {high:.4g}]"
        for k, bound in enumerate((high, low)):
            ax.axhline(bound, color="C3", linestyle="--", linewidth=1,
                       label=f"limit {text}{' ' + unit if unit else ''}" if k == 0 else None)
        if len(data.spans):  # one artist for all spans, however many
            ax.broken_barh([(a, b - a) for a, b in data.spans], (0, 1), transform=ax.get_xaxis_transform(),
                           color="C1", alpha=0.25, linewidth=0, label="saturated")
        values = data.commands[:, i][np.isfinite(data.commands[:, i])]
        if low == -high:  # centred on zero, as the limit is
            top = max(1.15 * high, 1.05 * float(np.max(np.abs(values), initial=0.0)))
            ax.set_ylim(-top, top)
        else:  # the range and every command in view, with a margin of 15 % of the range's half-width
            margin = 0.15 * 0.5 * (high - low)
            ax.set_ylim(min(low - margin, float(np.min(values, initial=low))),
                        max(high + margin, float(np.max(values, initial=high))))
        what = f"{data.names[i]} / limit" if data.normalized else f"{data.names[i]}{f' ({unit})' if unit else ''}"
        ax.set_ylabel(what)
        legend_outside(ax)
    axes[-1, 0].set_xlabel("t (s)")
    saturated = 100.0 * float(np.mean(data.saturated)) if data.saturated.size else 0.0
    set_title(fig, f"actuator commands against their limits (saturated {saturated:.1f} % of samples)", design)
    return save(fig, path)


def error_norm_plot(data: ErrorNormData, path=None, *, design=None):
    """``|e|`` on a log scale, the settling band shaded and the settling time marked."""
    fig, ax = new_figure(figsize=(7.2, 4))
    positive = data.norm[data.norm > 0]
    low = 0.5 * float(np.min(positive)) if positive.size else LOG_FLOOR_M
    shown = np.maximum(data.norm, low)  # an exact zero is drawn at the bottom
    ax.semilogy(data.t, shown, color="C0", linewidth=1, label="|e|")
    ax.axhspan(low, data.tolerance, color="C2", alpha=0.15, linewidth=0,
               label=f"|e| <= {data.tolerance:g} m (settled)")
    ax.axhline(data.tolerance, color="C2", linewidth=1)
    if data.settled:
        label = f"settling time {data.settling_time_s:.4g} s"
    else:
        label = f"not settled within {data.t[-1]:.4g} s"
    ax.axvline(data.settling_time_s, color="C3", linestyle="--", linewidth=1, label=label)
    ax.plot([data.settling_time_s], [shown[data.settling_index]], "o", color="C3")
    ax.set_ylim(bottom=low)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|e| (m, log scale)")
    ax.grid(True, which="major", alpha=0.3)
    legend_outside(ax)
    set_title(fig, "tracking error |e| and settling", design)
    return save(fig, path)


# --------------------------------------------------------------------------- files

def prepare_output_directory(directory) -> Path:
    """Create ``directory`` (with parents) and check it is writable; return it as a Path.

    Call it before a long computation so a bad path fails at once. An
    :class:`OSError` becomes :class:`~flatdesign.errors.OutputPathError`.

    Examples
    --------
    >>> prepare_output_directory("/etc/passwd/x")  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    flatdesign.errors.OutputPathError: plot directory: /etc/passwd/x: cannot create it (Not a directory)
    """
    return prepare_directory(directory, "plot directory", OutputPathError)


def check_format(fmt) -> str:
    """``fmt`` if it is one of :data:`FIGURE_FORMATS`, else :class:`~flatdesign.errors.OutputPathError`."""
    if fmt not in FIGURE_FORMATS:
        raise OutputPathError(f"format: expected one of {', '.join(FIGURE_FORMATS)}, got {fmt!r}")
    return fmt


def figure_names(design, fmt: str = "png") -> list:
    """File names :func:`write_figures` writes for ``design`` (the angle figure only if its plant has an angle)."""
    check_format(fmt)
    loop = design.inner
    names = ["fig15_trajectory"] if loop.flat_dimension >= 2 else []
    names += ["fig16_rates"] if loop.plant.angles else []
    names += ["fig17_errors", "actuators", "error_log"]
    return [f"{n}.{fmt}" for n in names]


def write_figures(result, design, directory, fmt: str = "png") -> list:
    """Write the run's figures (:func:`figure_names`) into ``directory`` in ``fmt``; return their paths.

    Each figure is titled with the design's name.

    Parameters
    ----------
    result : flatdesign.simulation.simulator.SimulationResult
        A run of ``design``.
    design : flatdesign.simulation.design.Design
        The design it ran (names, units, limits).
    directory : path-like
        Created if missing.
    fmt : str
        One of :data:`FIGURE_FORMATS` (``"png"``, ``"svg"``, ``"pdf"``).

    Returns
    -------
    list of pathlib.Path
        The files written: the path (Fig. 15), the angles and their rates
        (Fig. 16, for a plant with an angle), the errors (Fig. 17), the
        actuator commands against their limits and ``|e|`` on a log scale.

    Raises
    ------
    flatdesign.errors.OutputPathError
        A directory that cannot be created or written, or an unknown format.

    Examples
    --------
    >>> import dataclasses, tempfile
    >>> from flatdesign.simulation.design import load_design
    >>> from flatdesign.simulation.simulator import simulate
    >>> design = dataclasses.replace(load_design("default"), duration=1.0)
    >>> figure_names(design, "svg")                     # what it writes; about 1 s of matplotlib:
    ['fig15_trajectory.svg', 'fig16_rates.svg', 'fig17_errors.svg', 'actuators.svg', 'error_log.svg']
    >>> paths = write_figures(simulate(design), design, tempfile.mkdtemp(), fmt="svg")  # doctest: +SKIP
    """
    out = prepare_output_directory(directory)
    paths = [out / n for n in figure_names(design, fmt)]
    makers = {"fig15_trajectory": lambda p: trajectory_plot(trajectory_data(result, design), p, design=design.name),
              "fig16_rates": lambda p: rates_plot(rates_data(result, design), p, design=design.name),
              "fig17_errors": lambda p: errors_plot(errors_data(result), p, design=design.name),
              "actuators": lambda p: actuator_plot(actuator_data(result, design), p, design=design.name),
              "error_log": lambda p: error_norm_plot(error_norm_data(result), p, design=design.name)}
    for p in paths:
        makers[p.stem](p)
    return paths


def baseline_comparison_plot(rows, path=None, *, design=None):
    """Bar chart of settling time per method and start; saves to ``path`` if given.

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
    ax.set_ylabel(f"settling time to {SETTLING_TOLERANCE_M:g} m (s); missing = not settled")
    ax.set_xlabel("initial offset / bearing (rad) / heading error (rad)")
    legend_outside(ax)
    set_title(fig, "plant linearization against the baselines", design)
    return save(fig, path)
