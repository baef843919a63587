r"""Runs and tables shared by ``python -m flatdesign.report`` and the notebooks 03-05.

Everything a notebook needs beyond calling a ``*_data`` / ``*_plot`` pair
lives here, so the notebooks hold no algorithm and the report and the
notebooks show the same numbers:

* :func:`run_builtin_designs` -- certify and simulate each built-in design
  (:class:`DesignRun`: design, simulation result, metrics, certificate);
* :func:`metrics_markdown` -- the tracking metrics of several runs side by
  side, next to the values the article reports (:data:`ARTICLE_REPORTED`);
* :func:`criteria_markdown` -- the Criterion 1/2 verdicts and their reasons;
* :func:`baseline_markdown`, :func:`sensitivity_markdown`,
  :func:`monte_carlo_markdown`, :func:`min_time_markdown` -- summaries of the
  robustness studies of notebook 04.

JSON goes through :mod:`flatdesign.jsonio`.

Examples
--------
>>> runs = run_builtin_designs(("default",), duration=2.0)
>>> runs["default"].certificate.ok
True
>>> "| max \\|e\\| |" in metrics_markdown(runs)
True
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from flatdesign.control.certification import certify_sampled, threshold_text
from flatdesign.control.polynomials import polynomial_text, roots_text
from flatdesign.jsonio import json_ready
from flatdesign.simulation.design import BUILTIN_DESIGNS, load_design
from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M, simulation_metrics
from flatdesign.simulation.simulator import simulate
from flatdesign.simulation.sweeps import SweepSpec, sweep

__all__ = ["ARTICLE_REPORTED", "DesignRun", "loop_description", "run_design", "run_builtin_designs",
           "SWEEP_RUNS", "SWEEP_MIN_DURATION_S", "SWEEP_SETTLING_FACTOR", "SWEEP_TRACE_POINTS", "sweep_duration",
           "design_sweep", "time_series_markdown",
           "metrics_markdown", "criteria_markdown", "baseline_markdown", "sensitivity_markdown",
           "monte_carlo_markdown", "min_time_markdown"]

#: What the article reports for its circle experiment (Sec. 3, Figs. 15-17).
ARTICLE_REPORTED = {
    "max_error_m": "0.28",
    "max_error_per_channel_m": "~0.22, ~0.25",
    "settling_time_s": "~120",
    "steady_state_mean_error_m": "< 0.01",
}


@dataclass(frozen=True, eq=False)
class DesignRun:
    """One certified and simulated design."""

    name: str
    design: object
    result: object
    metrics: dict
    certificate: object

    @cached_property
    def sampled_certificate(self):
        """Both criteria for the loop as it runs, sampled (:func:`flatdesign.control.certification.certify_sampled`)."""
        c = self.design.controller
        return certify_sampled(c.transfer_function, c.sample_time, c.discretization, order=c.order)

    def summary(self) -> dict:
        """JSON-ready ``{"description", "plant", "loop", "certificate", "sampled_certificate", "metrics"}``."""
        return json_ready({"description": self.design.description,
                           "plant": self.design.model.name,
                           "loop": loop_description(self.design),
                           "certificate": self.certificate.to_dict(),
                           "sampled_certificate": self.sampled_certificate.to_dict(),
                           "metrics": dict(self.metrics)})


def run_design(design, name: str | None = None, duration: float | None = None) -> DesignRun:
    """Certify ``design``'s outer loop and simulate it (accurate simulator, no mismatch).

    Parameters
    ----------
    design : flatdesign.simulation.design.Design, str or pathlib.Path
        A design, a built-in design name or a TOML path.
    name : str, optional
        The run's label in tables and figures (default: the design's name).
    duration : float, optional
        Simulated time (s) instead of the design's.

    Returns
    -------
    DesignRun
        ``name``, the design, its :class:`~flatdesign.simulation.simulator.SimulationResult`,
        its :func:`~flatdesign.simulation.metrics.simulation_metrics` and the
        exact :class:`~flatdesign.control.certification.Certificate` of its ``G``.

    Examples
    --------
    >>> run = run_design("default", duration=2.0)
    >>> run.name, run.certificate.ok, float(run.result.t[-1])
    ('default', True, 2.0)
    """


    design = load_design(design)
    if duration is not None:
        design = dataclasses.replace(design, duration=float(duration))
    result = simulate(design)
    return DesignRun(name or design.name, design, result, simulation_metrics(result),
                     design.controller.certificate)


def run_builtin_designs(names=None, duration: float | None = None) -> dict:
    """``{name: DesignRun}`` for the built-in designs (default: all of them, ``default`` first)."""
    return {n: run_design(n, n, duration) for n in (names or BUILTIN_DESIGNS)}


#: Runs of the report's sweep per design: the report shows a sweep of at least 200 runs.
SWEEP_RUNS = 200
#: The report's sweep runs ``SWEEP_SETTLING_FACTOR`` times the nominal settling time, at least
#: ``SWEEP_MIN_DURATION_S`` and at most the design's duration: long enough for the perturbed runs
#: (larger offsets, mismatch) to settle where the nominal one does, and no longer, so that the
#: report stays fast.
SWEEP_SETTLING_FACTOR = 5.0
SWEEP_MIN_DURATION_S = 30.0
#: About this many samples of each run's |e| are kept for the envelope.
SWEEP_TRACE_POINTS = 600


def sweep_duration(design, settling_time_s: float) -> float:
    """The report's sweep duration for ``design`` whose nominal run settles in ``settling_time_s``.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> sweep_duration(load_design("default"), 4.6), sweep_duration(load_design("paper"), 119.89)
    (30.0, 300.0)
    """
    return float(min(design.duration, max(SWEEP_MIN_DURATION_S, SWEEP_SETTLING_FACTOR * settling_time_s)))


def design_sweep(run: DesignRun, runs: int = SWEEP_RUNS, seed: int = 0, duration: float | None = None):
    """The Monte Carlo sweep of ``run``'s design (:func:`flatdesign.simulation.sweeps.sweep`, default spec).

    ``duration`` defaults to :func:`sweep_duration` of the nominal run;
    ``|e|`` is kept at about :data:`SWEEP_TRACE_POINTS` samples per run.
    Returns the :class:`~flatdesign.simulation.sweeps.SweepResult`.
    """

    if duration is None:
        duration = sweep_duration(run.design, run.metrics["settling_time_s"])
    samples = int(round(duration / run.design.controller.sample_time))
    stride = max(1, samples // SWEEP_TRACE_POINTS)
    return sweep(run.design, runs=runs, seed=seed, spec=SweepSpec(duration=duration), keep_stride=stride,
                 progress=False)




def loop_description(design) -> str:
    """One line: the outer loop's type, ``G(s) = num / den`` and the closed-loop error poles
    (with their exact multiplicities).

    Examples
    --------
    >>> import dataclasses
    >>> from flatdesign.simulation.design import load_design
    >>> d = load_design("paper")
    >>> loop_description(dataclasses.replace(d, controller=dataclasses.replace(d.controller, kp=4.0, kd=4.0)))
    'pd: G(s) = (-4 s - 4) / (1); error poles -2 (multiplicity 2)'
    """
    c = design.controller.certificate
    return (f"{design.controller.type}: G(s) = ({polynomial_text(c.num, 4)}) / ({polynomial_text(c.den, 4)}); "
            f"error poles {roots_text(c.pole_multiplicities, 4)}")


def _num(value, fmt="{:.3g}"):
    if isinstance(value, (list, tuple)):
        # an entry that is itself a list is a range [low, high] (ActuatorRanges.as_json)
        return ", ".join(f"[{_num(v, fmt)}]" if isinstance(v, (list, tuple)) else _num(v, fmt) for v in value)
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    return fmt.format(value)


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


_METRIC_ROWS = (
    ("max \\|e\\|", "m", "max_error_m", "{:.3f}"),
    ("max per channel", "m", "max_error_per_channel_m", "{:.3f}"),
    ("settling time (\\|e\\| <= 0.01 m)", "s", "settling_time_s", "{:.2f}"),
    ("settled at the end", "", "settled", None),
    ("steady-state mean \\|e\\|", "m", "steady_state_mean_error_m", "{:.2e}"),
    ("peak actuator commands", "", "peak_actuators", "{:.3g}"),
    ("actuator limits", "", "actuator_limits", "{:.3g}"),
    ("peak actuator / limit", "", "max_actuator_fraction", "{:.3f}"),
    ("saturated samples", "%", "saturated_fraction", None),
    ("IAE = integral \\|e\\| dt", "m s", "iae_m_s", "{:.3f}"),
)


def metrics_markdown(runs: dict, article: bool = True) -> str:
    """Markdown table: one row per metric, one column per run, plus the article's reported values."""
    header = ["metric", "unit"] + (["article (reported)"] if article else []) + [f"`{n}`" for n in runs]
    rows = []
    for label, unit, key, fmt in _METRIC_ROWS:
        cells = [label, unit] + ([ARTICLE_REPORTED.get(key, "")] if article else [])
        for run in runs.values():
            value = run.metrics[key]
            if key == "saturated_fraction":
                cells.append(_num(100 * value, "{:.2f}"))
            else:
                cells.append(_num(value, fmt or "{}"))
        rows.append(cells)
    for label, key in (("Criterion 1 (stable error dynamics)", "criterion1"),
                       ("Criterion 2 (min \\|(iw)^r - G(iw)\\| > 1)", "criterion2")):
        cells = [label, ""] + (["(not checked)"] if article else [])
        for run in runs.values():
            c = run.certificate
            cells.append(("**holds**" if getattr(c, key) else "**fails**")
                         + (f" (min {threshold_text(c.criterion2_min, c.criterion2_margin, 4)})" if key == "criterion2" else ""))
        rows.append(cells)
    return _table(header, rows)


def criteria_markdown(runs: dict) -> str:
    """One bullet per run: both verdicts with the certifier's reasons."""
    lines = []
    for name, run in runs.items():
        c = run.certificate
        verdict = "meets both criteria" if c.ok else (
            "meets Criterion 1 but **not Criterion 2**" if c.criterion1 else "fails Criterion 1")
        lines.append(f"* `{name}` {verdict}.\n  Criterion 1: {c.criterion1_reason}\n"
                     f"  Criterion 2: {c.criterion2_reason}")
    return "\n".join(lines)


def _start_label(row) -> str:
    return (f"{row['offset_m']:g} m at {math.degrees(row['bearing_rad']):.0f} deg, "
            f"heading {math.degrees(row['heading_error_rad']):+.0f} deg")


def baseline_markdown(rows) -> str:
    """Two tables from the rows of a plant's baseline comparison (its ``baseline_comparison_data``).

    First the per-method summary (starts settled, median and worst settling
    time, worst max error and final error), then the settling time of every
    start (``not settled`` when the last sample is above the tolerance).
    """
    methods = list(dict.fromkeys(r["method"] for r in rows))
    summary = []
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        settled = [r["settling_time_s"] for r in mine if r["settled"]]
        summary.append([f"`{m}`", f"{len(settled)} / {len(mine)}",
                        _num(float(np.median(settled)) if settled else None, "{:.2f}"),
                        _num(max(settled) if settled else None, "{:.2f}"),
                        _num(max(r["max_error_m"] for r in mine), "{:.3f}"),
                        _num(max(r["final_error_m"] for r in mine), "{:.2e}")])
    first = _table(["method", "settled", "median settling (s)", "worst settling (s)", "worst max \\|e\\| (m)",
                    "worst final \\|e\\| (m)"], summary)
    starts = list(dict.fromkeys(_start_label(r) for r in rows))
    cell = {(r["method"], _start_label(r)): (f"{r['settling_time_s']:.2f}" if r["settled"] else "not settled")
            for r in rows}
    second = _table(["start"] + [f"`{m}`" for m in methods],
                    [[s] + [cell.get((m, s), "") for m in methods] for s in starts])
    return first + "\n\nSettling time (s) per start:\n\n" + second


def sensitivity_markdown(data) -> str:
    """Summary of :class:`flatdesign.report.robustness_figures.SensitivityData`: worst cells over the grid."""
    sse = np.where(data.settled, data.steady_state_error_m, np.nan)
    a, b = data.parameters
    lines = [f"Grid: {data.factor_a.size} x {data.factor_b.size} plant ({a}, {b}) values, "
             f"both within {100 * (data.factor_a[0] - 1):+.0f} % .. {100 * (data.factor_a[-1] - 1):+.0f} % "
             f"of the controller's; {data.duration_s:g} s per run.", ""]
    n_settled = int(data.settled.sum())
    lines.append(f"* settled at the end: {n_settled} of {data.settled.size} runs")
    if np.isfinite(sse).any():
        i, j = np.unravel_index(np.nanargmax(sse), sse.shape)
        lines.append(f"* worst steady-state mean |e|: {sse[i, j] * 1e3:.2f} mm at {a} {100 * (data.factor_a[i] - 1):+.0f} %,"
                     f" {b} {100 * (data.factor_b[j] - 1):+.0f} %")
        c = tuple(s // 2 for s in sse.shape)
        lines.append(f"* nominal plant (centre cell): {sse[c] * 1e3:.3f} mm, settling {data.settling_time_s[c]:.2f} s")
    settle = np.where(data.settled, data.settling_time_s, np.nan)
    if np.isfinite(settle).any():
        lines.append(f"* settling time over the grid: {np.nanmin(settle):.2f} .. {np.nanmax(settle):.2f} s")
    lines.append(f"* max |e| over the grid: {np.max(data.max_error_m):.3f} m")
    return "\n".join(lines)


_MC_ROWS = (("max \\|e\\|", "m", "max_error_m", "{:.3f}"),
            ("settling time", "s", "settling_time_s", "{:.2f}"),
            ("steady-state mean \\|e\\|", "m", "steady_state_mean_error_m", "{:.2e}"),
            ("peak actuator / limit", "", "max_actuator_fraction", "{:.3f}"),
            ("saturated fraction", "", "saturated_fraction", "{:.3f}"),
            ("IAE", "m s", "iae_m_s", "{:.3f}"))


def monte_carlo_markdown(summary: dict) -> str:
    """Table of a :meth:`flatdesign.simulation.sweeps.SweepResult.summary`: median and 95th percentile."""
    rows = [[label, unit, _num(summary["metrics"][k]["median"], fmt), _num(summary["metrics"][k]["p95"], fmt)]
            for label, unit, k, fmt in _MC_ROWS]
    head = (f"{summary['runs']} runs (seed {summary['seed']}), {summary['wall_time_s']:.2f} s wall: "
            f"{summary['failed_to_settle']} not settled at the end, {summary['diverged']} diverged, "
            f"{summary['actuator_limit_violations']} actuator-limit violations.\n\n")
    return head + _table(["metric", "unit", "median", "95th percentile"], rows)


def min_time_markdown(data) -> str:
    """The minimum-time benchmark against the controller.

    ``data`` is a :class:`flatdesign.simulation.min_time.MinTimeData` or a
    :func:`flatdesign.simulation.min_time.bound_summary` dict; the ratio is the
    summary's own ``settling_ratio`` (computed in one place).
    """
    summary = data if isinstance(data, dict) else data.summary
    rows = [
        [f"time-optimal catch-up T* ({summary['intervals']} piecewise-constant intervals, actuator limits respected)",
         f"{summary['min_time_s']:.3f} s"],
        [f"this controller's settling time (\\|e\\| <= {SETTLING_TOLERANCE_M:g} m)",
         f"{summary['settling_time_s']:.3f} s"],
        ["ratio settling / T*", _num(summary["settling_ratio"], "{:.2f}")],
    ]
    if not summary.get("converged", True):
        rows.append(["optimizer converged", f"**no** ({summary.get('solver_status')})"])
    analytic = summary.get("analytic")
    if analytic:
        rows.append(["analytic minimum (spin-straight-spin, exact)" if analytic["exact"]
                     else "analytic bounds (lower, achievable)",
                     f"{analytic['min_time_s']:.6f} s" if analytic["exact"]
                     else f"{analytic['lower_bound_s']:.4f} .. {analytic['min_time_s']:.4f} s"])
    elif summary.get("analytic_note"):
        rows.append(["analytic minimum", summary["analytic_note"]])
    return _table(["quantity", "value"], rows)


def time_series_markdown(ts) -> str:
    """The columns of a :class:`flatdesign.report.timeseries.TimeSeries` (``simulate --save``): group, name, unit.

    Examples
    --------
    >>> import dataclasses
    >>> from flatdesign.report.timeseries import time_series
    >>> from flatdesign.simulation.design import load_design
    >>> from flatdesign.simulation.simulator import simulate
    >>> d = dataclasses.replace(load_design("default"), duration=0.1)
    >>> print(time_series_markdown(time_series(simulate(d), d)).splitlines()[2])
    | time | `t` | s |
    """
    labels = {"state": "plant state", "ref": "reference (derivative-major)", "actuators": "actuator commands",
              "flags": "flags (0 or 1)"}
    rows = [["time", "`t`", ts.units[0]]]
    for group, sl in ts.groups.items():
        rows += [[labels.get(group, group), f"`{c}`", u or "-"] for c, u in zip(ts.columns[sl], ts.units[sl])]
    return _table(["group", "column", "unit"], rows)
