"""Robustness numbers: model-mismatch sensitivity and the error envelope of a sweep.

The figures are in :mod:`flatdesign.report.robustness_figures`; these are the
``*_data`` halves, computed with the compiled kernel of
:mod:`flatdesign.simulation.fast_kernel` and scored by
:func:`flatdesign.simulation.metrics.tracking_metrics`.

* :func:`sensitivity_data` -- steady-state mean error and settling time on a
  grid of mismatches of the plant's first two physical parameters (nominal initial state, no noise).
* :func:`error_envelope_data` -- over a Monte Carlo sweep: median, 95th
  percentile and maximum of ``|e(t)|`` over runs, and the paths of the runs.

Examples
--------
>>> from flatdesign.simulation.design import load_design
>>> data = sensitivity_data(load_design("default"), n=3, duration=20.0)
>>> data.steady_state_error_m.shape, data.parameters
((3, 3), ('wheel_radius', 'track_width'))
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from flatdesign.errors import ParameterError
from flatdesign.simulation.fast_kernel import FastKernel
from flatdesign.simulation.metrics import tracking_metrics
from flatdesign.simulation.sweeps import sweep
from flatdesign.validation import check_int, check_real

__all__ = ["SensitivityData", "EnvelopeData", "sensitivity_data", "error_envelope_data"]


@dataclass(frozen=True, eq=False)
class SensitivityData:
    """Metrics on a mismatch grid: arrays ``[i, j]`` for ``factor_a[i]``, ``factor_b[j]``.

    ``parameters`` names the two mismatched parameters (TOML keys);
    ``settled`` is False where the error is still above tolerance at the end
    (the settling time there equals the duration).
    """

    parameters: tuple
    factor_a: np.ndarray
    factor_b: np.ndarray
    steady_state_error_m: np.ndarray
    settling_time_s: np.ndarray
    max_error_m: np.ndarray
    settled: np.ndarray
    duration_s: float


def sensitivity_data(design, mismatch: float = 0.1, n: int = 11, duration: float | None = None,
                     substeps: int | None = None, parameters=None) -> SensitivityData:
    """Steady-state error and settling time vs the relative error of two plant parameters.

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
    mismatch : float
        Grid half-width: plant value ``(1 + f)`` times the controller's, ``f`` in ``[-mismatch, mismatch]``.
    n : int
        Grid points per axis.
    duration : float, optional
        Seconds per run (default: the design's).
    substeps : int or None
        None (default): the plant's exact held-input flow when it declares one, else
        4 RK4 steps per sample; an integer: that many RK4 steps per sample.
    parameters : (str, str), optional
        The two TOML keys to mismatch (default: the first two physical parameters).

    Returns
    -------
    SensitivityData
    """
    n = check_int("n", n)
    mismatch = check_real("mismatch", mismatch, within=(0.0, 0.99), reason="a fraction below 1")
    keys = tuple(parameters) if parameters is not None else design.plant.physical_keys[:2]
    if len(keys) != 2 or any(k not in design.plant.physical_keys for k in keys):
        raise ParameterError(f"parameters: expected two physical parameters of {', '.join(design.plant.physical_keys)}, "
                             f"got {keys}")
    if duration is not None:
        design = dataclasses.replace(design, duration=duration)
    t = design.sample_times()
    ref = design.reference_vector(t)
    loop = design.inner
    flat = [loop.plant_states.index(c) for c in loop.flat_output]
    kernel = FastKernel(design.controller_config(), substeps)
    limits = loop.ranges(design.plant.vector)
    factors = np.linspace(-mismatch, mismatch, n) if n > 1 else np.zeros(1)
    shape = (factors.size, factors.size)
    sse, settle, emax = np.empty(shape), np.empty(shape), np.empty(shape)
    settled = np.zeros(shape, dtype=bool)
    a0, b0 = (design.plant.values[k] for k in keys)
    x0, zeta0 = design.initial.plant_state(), design.initial.prolongation()
    for i, fa in enumerate(factors):
        for j, fb in enumerate(factors):
            plant = design.plant.replace(**{keys[0]: a0 * (1 + fa), keys[1]: b0 * (1 + fb)}).vector
            out = kernel.run(ref, x0, plant, zeta0)
            m = tracking_metrics(t, out.states[:t.size][:, flat] - ref[:, :len(flat)], out.actuators,
                                 out.flags[:, 0] > 0.5, limits)
            sse[i, j], settle[i, j], emax[i, j] = m["steady_state_mean_error_m"], m["settling_time_s"], m["max_error_m"]
            settled[i, j] = m["settled"]
    return SensitivityData(keys, 1 + factors, 1 + factors, sse, settle, emax, settled, float(t[-1]))


@dataclass(frozen=True, eq=False)
class EnvelopeData:
    """Error-bound regions over a sweep.

    ``t`` (M,); ``median``, ``p95``, ``max`` of ``|e|`` over runs (M,);
    ``paths`` (runs, M, 2) of the first two flat-output components;
    ``reference`` (M, 2).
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

    Parameters
    ----------
    design : flatdesign.simulation.design.Design
        The swept design (its reference is sampled at the trace times).
    runs : int
        Runs of a new sweep.
    seed : int
        Master seed of a new sweep.
    spec : flatdesign.simulation.sweeps.SweepSpec, optional
        Spreads of a new sweep (default: the design's).
    stride : int
        A new sweep keeps ``|e|`` and the path every ``stride`` samples.
    result : flatdesign.simulation.sweeps.SweepResult, optional
        A finished sweep run with ``keep_stride``; then ``runs``, ``seed``,
        ``spec`` and ``stride`` are not used.

    Returns
    -------
    EnvelopeData
        Median, 95th percentile and maximum of ``|e|`` (m) over the runs at
        each trace time (s), every run's path of the first two flat-output
        components and the reference's.

    Raises
    ------
    flatdesign.errors.ParameterError
        ``result`` holds no traces.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> from flatdesign.simulation.sweeps import SweepSpec
    >>> env = error_envelope_data(load_design("default"), runs=4, spec=SweepSpec(duration=10.0))
    >>> env.paths.shape[0], env.median.shape == env.t.shape
    (4, True)
    """
    if result is None:
        result = sweep(design, runs=runs, seed=seed, spec=spec, keep_stride=stride, progress=False)
    if not result.traces:
        raise ParameterError("result: expected a sweep run with keep_stride (traces), got none")
    norms = np.vstack([tr[0] for tr in result.traces]).astype(float)
    paths = np.stack([tr[1] for tr in result.traces]).astype(float)
    t = np.asarray(result.trace_t, dtype=float)
    ref = design.reference_vector(t)[:, :2]
    return EnvelopeData(t, np.median(norms, axis=0), np.percentile(norms, 95, axis=0), norms.max(axis=0),
                        paths, ref, norms.shape[0])
