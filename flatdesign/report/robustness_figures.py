"""Robustness figures: model-mismatch sensitivity and error-bound regions.

``*_data`` functions return the numbers (dataclasses of arrays) and
``*_plot`` functions draw them, so notebooks and tests use the same data.

* :func:`sensitivity_data` -- steady-state mean error and settling time on a
  grid of plant ``r`` and ``d`` mismatches (nominal initial state, no noise),
  simulated with the compiled kernel of :mod:`flatdesign.simulation.fast_kernel`.
* :func:`error_envelope_data` -- over a Monte Carlo sweep: median, 95th
  percentile and maximum of ``|e(t)|`` over runs, and the band of the plane
  the runs sweep (per-time extreme positions, plus all paths).

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> data = sensitivity_data(load_design("default"), n=3, duration=20.0)
>>> data.steady_state_error_m.shape
(3, 3)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flatdesign.errors import ParameterError
from flatdesign.simulation.metrics import tracking_metrics
from flatdesign.report.figures import new_figure
from flatdesign.validation import check_int

__all__ = ["SensitivityData", "EnvelopeData", "sensitivity_data", "sensitivity_plot", "error_envelope_data",
           "error_envelope_plot"]


@dataclass(frozen=True, eq=False)
class SensitivityData:
    """Metrics on a mismatch grid: arrays ``[i, j]`` for ``r_factor[i]``, ``d_factor[j]``.

    ``settled`` is False where the error is still above tolerance at the end
    (the settling time there equals the duration).
    """

    r_factor: np.ndarray
    d_factor: np.ndarray
    steady_state_error_m: np.ndarray
    settling_time_s: np.ndarray
    max_error_m: np.ndarray
    settled: np.ndarray
    duration_s: float


def sensitivity_data(design, mismatch: float = 0.1, n: int = 11, duration: float | None = None,
                     substeps: int = 4) -> SensitivityData:
    """Steady-state error and settling time vs the plant's relative ``r`` and ``d`` error.

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
    mismatch : float
        Grid half-width: plant ``r = (1 + f) r_controller`` for ``f`` in ``[-mismatch, mismatch]``.
    n : int
        Grid points per axis.
    duration : float, optional
        Seconds per run (default: the design's).
    substeps : int
        RK4 steps per sample.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> d = sensitivity_data(load_design("default"), n=3, duration=30.0)
    >>> bool(d.settled[1, 1])
    True
    """
    import dataclasses

    from flatdesign.simulation.fast_kernel import FastKernel
    n = check_int("n", n)
    if not (np.isfinite(mismatch) and 0 <= mismatch < 1):
        raise ParameterError(f"mismatch: expected a fraction in [0, 1), got {mismatch!r}")
    if duration is not None:
        design = dataclasses.replace(design, duration=duration)
    t = design.sample_times()
    ref = design.reference.evaluate(t)
    kernel = FastKernel(design.controller_config(), substeps)
    factors = np.linspace(-mismatch, mismatch, n) if n > 1 else np.zeros(1)
    shape = (factors.size, factors.size)
    sse, settle, emax = np.empty(shape), np.empty(shape), np.empty(shape)
    settled = np.zeros(shape, dtype=bool)
    r0, d0 = design.robot.wheel_radius, design.robot.track_width
    for i, fr in enumerate(factors):
        for j, fd in enumerate(factors):
            out = kernel.run(ref, design.initial.pose, (r0 * (1 + fr), d0 * (1 + fd)), design.initial.speed)
            m = tracking_metrics(t, out.poses[:t.size, :2] - ref[:, :2], out.wheels, out.flags[:, 0] > 0.5,
                                 design.robot.wheel_speed_max)
            sse[i, j], settle[i, j], emax[i, j] = m["steady_state_mean_error_m"], m["settling_time_s"], m["max_error_m"]
            settled[i, j] = m["settled"]
    return SensitivityData(1 + factors, 1 + factors, sse, settle, emax, settled, float(t[-1]))


def sensitivity_plot(data: SensitivityData):
    """Two maps over (r, d) mismatch: steady-state error and settling time; unsettled cells hatched."""
    fig, axes = new_figure(1, 2, figsize=(11, 4.2))
    extent = [(data.d_factor[0] - 1) * 100, (data.d_factor[-1] - 1) * 100,
              (data.r_factor[0] - 1) * 100, (data.r_factor[-1] - 1) * 100]
    for ax, values, title, unit in ((axes[0], data.steady_state_error_m * 1e3, "steady-state mean |e|", "mm"),
                                    (axes[1], data.settling_time_s, "settling time (|e| <= 0.01 m)", "s")):
        shown = np.where(data.settled, values, np.nan)
        im = ax.imshow(shown, origin="lower", extent=extent, aspect="auto", cmap="viridis")
        fig.colorbar(im, ax=ax, label=unit)
        bad = np.argwhere(~data.settled)
        if bad.size:
            ax.scatter((data.d_factor[bad[:, 1]] - 1) * 100, (data.r_factor[bad[:, 0]] - 1) * 100,
                       marker="x", color="red", label="not settled")
            ax.legend(fontsize=8, loc="upper right")
        ax.set_xlabel("track width d error (%)")
        ax.set_ylabel("wheel radius r error (%)")
        ax.set_title(title)
    return fig


@dataclass(frozen=True, eq=False)
class EnvelopeData:
    """Error-bound regions over a sweep.

    ``t`` (M,); ``median``, ``p95``, ``max`` of ``|e|`` over runs (M,);
    ``paths`` (runs, M, 2); ``reference`` (M, 2).
    """

    t: np.ndarray
    median: np.ndarray
    p95: np.ndarray
    max: np.ndarray
    paths: np.ndarray
    reference: np.ndarray
    runs: int


def error_envelope_data(design, runs: int = 200, seed: int = 0, spec=None, stride: int = 10,
                        result=None) -> EnvelopeData:
    """Percentile band of ``|e(t)|`` and the paths of a sweep (``result`` or a new one).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> from flatdesign.simulation.monte_carlo import SweepSpec
    >>> env = error_envelope_data(load_design("default"), runs=4, spec=SweepSpec(duration=10.0))
    >>> env.paths.shape[0], bool((env.p95 <= env.max + 1e-12).all())
    (4, True)
    """
    from flatdesign.simulation.monte_carlo import sweep
    if result is None:
        result = sweep(design, runs=runs, seed=seed, spec=spec, keep_stride=stride, progress=False)
    if not result.traces:
        raise ParameterError("result: expected a sweep run with keep_stride (traces), got none")
    norms = np.vstack([tr[0] for tr in result.traces]).astype(float)
    paths = np.stack([tr[1] for tr in result.traces]).astype(float)
    t = np.asarray(result.trace_t, dtype=float)
    ref = design.reference.evaluate(t)[:, :2]
    return EnvelopeData(t, np.median(norms, axis=0), np.percentile(norms, 95, axis=0), norms.max(axis=0),
                        paths, ref, norms.shape[0])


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
