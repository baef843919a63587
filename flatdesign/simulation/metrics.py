"""Tracking metrics of one simulation -- the single definition used everywhere.

With ``e(t) = y(t) - y_d(t)`` the flat-output error sampled at
``t_0 = 0 < t_1 < ... < t_{N-1}`` and ``|e|`` its Euclidean norm (in the flat
output's unit: m for the planar robots):

``max_error_m``
    ``max_k |e(t_k)|``; ``max_error_per_channel_m``: ``max_k |e_i|`` per
    component (the article's ``e_x^max``, ``e_y^max``, ``|e|^max``).
``settling_time_s``
    The last sample time with ``|e| > tol`` (``tol = 0.01`` m); 0 if
    ``|e| <= tol`` at every sample. If the error never settles it equals the
    last sample time (read with ``settled``).
``settled``
    True when the last sample is within ``tol``.
``steady_state_mean_error_m``
    Mean of ``|e(t_k)|`` over the samples strictly after the settling time
    (all samples if never above ``tol``); NaN if there are none.
``peak_actuators``, ``actuator_limits``, ``max_actuator_fraction``
    ``max_k |act_i|`` per actuator, the limits (per actuator ``L`` for
    ``|act_i| <= L``, ``[low, high]`` for an asymmetric range), and the
    largest fraction of its range an actuator used (``max_k max_i |act_i| /
    L_i`` for symmetric limits; see
    :mod:`flatdesign.control.actuator_ranges`).
``monitored_limits``
    Per monitored limit (``FlatPlant.limits``: a state or any expression
    that is checked, not saturated) a dict: its ``name``, ``range``
    ``[low, high]``, the least and largest value (``min``, ``max``; NaN
    samples are skipped, NaN if every one is), the largest ``fraction`` of
    its range used (as for the actuators: from ``min`` and ``max``),
    ``respected`` (within at every sample; NaN is not within) and
    ``first_violation_s``, the first sample time outside the range (None
    when respected). An empty list for a plant without monitored limits.
``limits_respected``
    Every actuator within ``low_i <= act_i <= high_i`` at every sample,
    exactly (the controller clamps after scaling, so rounding never exceeds
    a limit), and every monitored limit respected. ``actuator_limit_respected``
    is the same value under its name before monitored limits existed, kept
    for one release.
``saturated_fraction``
    Fraction of samples at which the controller reported saturation.
``iae_m_s``
    ``integral |e| dt`` by the trapezoidal rule; ``actuator_energy``:
    ``integral sum_i act_i^2 dt`` by the exact rectangle rule (the
    actuators are held over each sample).

Examples
--------
>>> import numpy as np
>>> t = np.arange(5.0)
>>> e = np.array([[0.3, 0.4], [0.0, 0.02], [0.0, 0.005], [0.0, 0.0], [0.0, 0.0]])
>>> m = tracking_metrics(t, e)
>>> m["max_error_m"], m["settling_time_s"], m["steady_state_mean_error_m"]
(0.5, 1.0, 0.0016666666666666668)
"""

from __future__ import annotations

import numpy as np

from flatdesign.control.actuator_ranges import ActuatorRanges
from flatdesign.errors import ParameterError

__all__ = ["LIMIT_METRICS", "METRIC_NAMES", "SCALAR_METRICS", "SETTLING_TOLERANCE_M", "tracking_metrics",
           "simulation_metrics", "monitored_limit_metrics"]

SETTLING_TOLERANCE_M = 0.01
METRIC_NAMES = ("max_error_m", "max_error_per_channel_m", "settling_time_s", "settled", "steady_state_mean_error_m",
                "peak_actuators", "actuator_limits", "max_actuator_fraction", "actuator_limit_respected",
                "saturated_fraction", "iae_m_s", "actuator_energy")
#: The metrics of the monitored limits, beside :data:`METRIC_NAMES` (``actuator_limit_respected`` is their alias).
LIMIT_METRICS = ("limits_respected", "monitored_limits")
#: The metrics that are one number per run (what sweep statistics summarize).
SCALAR_METRICS = ("max_error_m", "settling_time_s", "steady_state_mean_error_m", "max_actuator_fraction",
                  "saturated_fraction", "iae_m_s", "actuator_energy")


def tracking_metrics(t, error, actuators=None, saturated=None, actuator_limits=None,
                     tol=SETTLING_TOLERANCE_M, monitored=None, monitored_limits=None) -> dict:
    """Metrics (see the module docstring) from sampled arrays.

    Parameters
    ----------
    t : (N,) increasing sample times (s)
    error : (N, m) flat-output error ``y - y_d``
    actuators : (N, n_act), optional, actuator commands held on ``[t_k, t_{k+1})``
    saturated : (N,) bool, optional
    actuator_limits : (n_act,) or ActuatorRanges, optional
        ``|act_i| <= actuator_limits[i]``, or the actuators' ranges.
    tol : float, settling tolerance
    monitored : (N, k), optional, the monitored quantities at each sample
    monitored_limits : tuple, optional, ``(ranges, names)``: an ActuatorRanges of their ranges and their names

    Returns
    -------
    dict with the keys :data:`METRIC_NAMES` and :data:`LIMIT_METRICS` (floats, bools, lists and dicts)
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(error, dtype=float)
    if t.ndim != 1 or t.size < 1 or e.ndim != 2 or e.shape[0] != t.size:
        raise ParameterError(f"error: expected shape ({t.size}, m) matching t, got {e.shape}")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ParameterError("t: expected strictly increasing sample times")
    norm = np.sqrt(np.sum(e * e, axis=1)) if e.shape[1] != 2 else np.hypot(e[:, 0], e[:, 1])
    above = np.flatnonzero(norm > tol)
    settle_idx = above[-1] if above.size else -1
    after = norm[settle_idx + 1:]
    out = {
        "max_error_m": float(norm.max()),
        "max_error_per_channel_m": [float(v) for v in np.abs(e).max(axis=0)],
        "settling_time_s": float(t[settle_idx]) if above.size else 0.0,
        "settled": bool(norm[-1] <= tol),
        "steady_state_mean_error_m": float(after.mean()) if after.size else float("nan"),
        "iae_m_s": float(np.trapezoid(norm, t)) if t.size > 1 else 0.0,
    }
    dt = np.diff(t)
    if actuators is not None:
        a = np.asarray(actuators, dtype=float)
        if a.ndim != 2 or a.shape[0] != t.size:
            raise ParameterError(f"actuators: expected shape ({t.size}, n_act), got {a.shape}")
        peaks = np.abs(a).max(axis=0)
        out["peak_actuators"] = [float(v) for v in peaks]
        out["actuator_energy"] = float(np.sum((a[:-1] ** 2).sum(axis=1) * dt))
    else:
        peaks = None
        out["peak_actuators"] = None
        out["actuator_energy"] = float("nan")
    if actuator_limits is not None:
        ranges = (actuator_limits if isinstance(actuator_limits, ActuatorRanges)
                  else ActuatorRanges.symmetric(actuator_limits))
        out["actuator_limits"] = ranges.as_json()
        if peaks is not None:
            if ranges.size != peaks.size:
                raise ParameterError(f"actuator_limits: expected {peaks.size} limits, got {ranges.size}")
            out["max_actuator_fraction"] = float(np.max(ranges.fraction(a)))
            out["actuator_limit_respected"] = bool(np.all(ranges.within(a)))
        else:
            out["max_actuator_fraction"] = float("nan")
            out["actuator_limit_respected"] = True
    else:
        out["actuator_limits"] = None
        out["max_actuator_fraction"] = float("nan")
        out["actuator_limit_respected"] = True
    if saturated is not None:
        s = np.asarray(saturated, dtype=bool).reshape(-1)
        if s.size != t.size:
            raise ParameterError(f"saturated: expected {t.size} samples, got {s.size}")
        out["saturated_fraction"] = float(s.mean())
    else:
        out["saturated_fraction"] = float("nan")
    out["monitored_limits"] = monitored_limit_metrics(t, monitored, monitored_limits)
    out["limits_respected"] = out["actuator_limit_respected"] = bool(
        out["actuator_limit_respected"] and all(m["respected"] for m in out["monitored_limits"]))
    return {k: out[k] for k in METRIC_NAMES + LIMIT_METRICS}


def monitored_limit_metrics(t, values, limits) -> list:
    """The ``monitored_limits`` metric (module docstring) of sampled ``values (N, k)``.

    ``limits`` is ``(ranges, names)``: an :class:`ActuatorRanges` of the ``k`` ranges and their names;
    None (or ``values`` None) when there are no monitored limits.

    Examples
    --------
    >>> import numpy as np
    >>> out = monitored_limit_metrics([0.0, 0.1, 0.2], np.array([[0.2], [0.7], [0.4]]),
    ...                               (ActuatorRanges((-0.5,), (0.5,)), ("theta",)))
    >>> out[0]["max"], out[0]["respected"], out[0]["first_violation_s"]
    (0.7, False, 0.1)
    """
    if limits is None or values is None:
        return []
    ranges, names = limits
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    if v.ndim != 2 or v.shape != (t.size, ranges.size) or len(names) != ranges.size:
        raise ParameterError(f"monitored: expected shape ({t.size}, {ranges.size}) with {ranges.size} names, "
                             f"got {v.shape} and {len(names)} names")
    inside = ranges.within(v)
    # NaN skipped, as the sweep kernel's running extremes (np.fmin/np.fmax); NaN when every one is
    low, high = np.fmin.reduce(v, axis=0), np.fmax.reduce(v, axis=0)
    fraction = ranges.fraction_of_extremes(low, high)  # the kernel's rule (fd_range_fraction)
    out = []
    for j, name in enumerate(names):
        outside = np.flatnonzero(~inside[:, j])
        out.append({"name": name, "range": [ranges.low[j], ranges.high[j]],
                    "min": float(low[j]), "max": float(high[j]), "fraction": float(fraction[j]),
                    "respected": not outside.size,
                    "first_violation_s": float(t[outside[0]]) if outside.size else None})
    return out


def simulation_metrics(result, tol=SETTLING_TOLERANCE_M) -> dict:
    """:func:`tracking_metrics` of a :class:`~flatdesign.simulation.simulator.SimulationResult`.

    Parameters
    ----------
    result : flatdesign.simulation.simulator.SimulationResult
        A run: its times, flat-output error, actuator commands and limits,
        and saturation flags are used.
    tol : float
        Settling tolerance on ``|e|``, in the flat output's unit (m).

    Returns
    -------
    dict
        The keys :data:`METRIC_NAMES` and :data:`LIMIT_METRICS`, defined in
        the module docstring.

    Examples
    --------
    >>> import dataclasses
    >>> from flatdesign.simulation.design import load_design
    >>> from flatdesign.simulation.simulator import simulate
    >>> m = simulation_metrics(simulate(dataclasses.replace(load_design("default"), duration=1.0)))
    >>> m["actuator_limit_respected"]
    True
    """
    ranges = getattr(result, "monitored_ranges", None)
    return tracking_metrics(result.t, result.error, result.actuators, result.flags[:, 0],
                            result.actuator_ranges, tol, result.monitored if ranges is not None else None,
                            None if ranges is None else (ranges, result.names["monitored"]))
