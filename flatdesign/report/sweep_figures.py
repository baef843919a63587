"""Summary figures of a Monte Carlo sweep: the histogram of settling times (numbers apart from drawing).

The envelope of ``|e|`` over the runs is
:func:`flatdesign.simulation.robustness.error_envelope_data` drawn by
:func:`flatdesign.report.robustness_figures.error_envelope_plot`; this module
adds the distribution of the settling times of
:func:`flatdesign.simulation.metrics.tracking_metrics` over the runs, with
the runs that did not settle counted apart (a settling time equal to the
duration is not a settling time).

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> from flatdesign.simulation.sweeps import SweepSpec, sweep
>>> res = sweep(load_design("default"), runs=8, seed=0, spec=SweepSpec(duration=20.0), progress=False)
>>> data = settling_histogram_data(res, bins=4)
>>> int(data.counts.sum()) + data.not_settled == data.runs == 8
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatdesign.errors import ParameterError
from flatdesign.report.figures import legend_outside, new_figure, save, set_title
from flatdesign.simulation.metrics import SETTLING_TOLERANCE_M
from flatdesign.validation import check_int

__all__ = ["SettlingHistogramData", "settling_histogram_data", "settling_histogram_plot", "DEFAULT_BINS"]

DEFAULT_BINS = 20


@dataclass(frozen=True, eq=False)
class SettlingHistogramData:
    """Settling times of the runs that settled, binned on ``[0, max]``.

    ``edges`` (bins + 1,) s and ``counts`` (bins,); ``settling_times_s`` the
    settled runs' values; ``not_settled`` the runs whose last sample is
    outside the tolerance (diverged runs included); ``median_s`` and
    ``p95_s`` over the settled runs (NaN if none); ``duration_s`` the
    sweep's run length.
    """

    edges: np.ndarray
    counts: np.ndarray
    settling_times_s: np.ndarray
    not_settled: int
    runs: int
    median_s: float
    p95_s: float
    duration_s: float
    tolerance_m: float = SETTLING_TOLERANCE_M


def settling_histogram_data(result, bins: int = DEFAULT_BINS) -> SettlingHistogramData:
    """Histogram of the settling times of a sweep's runs (a :class:`~flatdesign.simulation.sweeps.SweepResult`).

    Parameters
    ----------
    result : SweepResult
        Its ``records`` are read (one per run).
    bins : int
        Number of equal bins on ``[0, largest settling time]``.

    Returns
    -------
    SettlingHistogramData
    """
    records = getattr(result, "records", None)
    if not records:
        raise ParameterError("result: expected a sweep result with at least one run record, got none")
    bins = check_int("bins", bins, 1, 10_000)
    times = np.array([float(r["settling_time_s"]) for r in records
                      if r["settled"] and r["settling_time_s"] is not None
                      and math.isfinite(r["settling_time_s"])], dtype=float)
    top = float(times.max()) if times.size else 1.0
    counts, edges = np.histogram(times, bins=bins, range=(0.0, top if top > 0 else 1.0))
    t = getattr(result, "trace_t", None)
    duration = float(t[-1]) if t is not None and len(t) else float("nan")
    if times.size:
        median, p95 = float(np.median(times)), float(np.percentile(times, 95))
    else:
        median = p95 = float("nan")
    return SettlingHistogramData(edges, counts, times, len(records) - times.size, len(records), median, p95,
                                 duration)


def settling_histogram_plot(data: SettlingHistogramData, path=None, *, design=None):
    """Bars of the settled runs' settling times, their median and 95th percentile; the unsettled runs in the title."""
    fig, ax = new_figure(figsize=(7.2, 4))
    widths = np.diff(data.edges)
    ax.bar(data.edges[:-1], data.counts, width=widths, align="edge", color="C0", edgecolor="white",
           label=f"settled runs ({int(data.counts.sum())})")
    if math.isfinite(data.median_s):
        ax.axvline(data.median_s, color="C3", linestyle="-", linewidth=1.2, label=f"median {data.median_s:.3g} s")
        ax.axvline(data.p95_s, color="C3", linestyle="--", linewidth=1.2, label=f"95th percentile {data.p95_s:.3g} s")
    if data.not_settled:
        ax.plot([], [], " ", label=f"not settled: {data.not_settled}")
    ax.set_xlabel(f"settling time to |e| <= {data.tolerance_m:g} m (s)")
    ax.set_ylabel("runs")
    legend_outside(ax)
    set_title(fig, f"settling times over {data.runs} runs ({data.not_settled} not settled)", design)
    return save(fig, path)
