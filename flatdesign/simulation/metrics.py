"""Tracking metrics of one simulation -- the single definition used everywhere.

With ``e(t) = p(t) - p_d(t)`` sampled at ``t_0 = 0 < t_1 < ... < t_{N-1}``
and ``|e|`` the Euclidean norm:

``max_error_m``
    ``max_k |e(t_k)|``; ``max_error_x_m`` / ``max_error_y_m``: ``max_k |e_x|``,
    ``max_k |e_y|`` (the article's ``e_x^max``, ``e_y^max``, ``|e|^max``).
``settling_time_s``
    The last sample time with ``|e| > tol`` (``tol = 0.01`` m); 0 if
    ``|e| <= tol`` at every sample. If the error never settles it equals the
    last sample time (read with ``settled``).
``settled``
    True when the last sample is within ``tol``.
``steady_state_mean_error_m``
    Mean of ``|e(t_k)|`` over the samples strictly after the settling time
    (all samples if never above ``tol``); NaN if there are none.
``max_wheel_speed_rad_s``
    ``max_k max(|w_R|, |w_L|)``; ``wheel_speed_limit_rad_s`` the limit.
    ``wheel_limit_respected`` is ``max_wheel_speed_rad_s <= limit``, exactly
    (the controller clamps after scaling, so rounding never exceeds the limit).
``saturated_fraction``
    Fraction of samples at which the controller reported saturation.
``iae_m_s``
    ``integral |e| dt`` and ``wheel_energy_rad2_s``: ``integral (w_R^2 + w_L^2) dt``,
    both by the trapezoidal rule on the samples for ``|e|`` and by the exact
    rectangle rule for the wheel speeds (they are held over each sample).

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

from flatdesign.errors import ParameterError

__all__ = ["METRIC_NAMES", "SETTLING_TOLERANCE_M", "tracking_metrics", "simulation_metrics"]

SETTLING_TOLERANCE_M = 0.01
METRIC_NAMES = ("max_error_m", "max_error_x_m", "max_error_y_m", "settling_time_s", "settled",
                "steady_state_mean_error_m", "max_wheel_speed_rad_s", "wheel_speed_limit_rad_s",
                "wheel_limit_respected", "saturated_fraction", "iae_m_s", "wheel_energy_rad2_s")


def tracking_metrics(t, error, wheels=None, saturated=None, wheel_speed_limit=np.inf,
                     tol=SETTLING_TOLERANCE_M) -> dict:
    """Metrics (see the module docstring) from sampled arrays.

    Parameters
    ----------
    t : (N,) increasing sample times (s)
    error : (N, 2) position error ``p - p_d`` (m)
    wheels : (N, 2), optional, wheel speeds held on ``[t_k, t_{k+1})`` (rad/s)
    saturated : (N,) bool, optional
    wheel_speed_limit : float
    tol : float, settling tolerance (m)

    Returns
    -------
    dict with the keys :data:`METRIC_NAMES` (floats and bools)
    """
    t = np.asarray(t, dtype=float)
    e = np.asarray(error, dtype=float)
    if t.ndim != 1 or t.size < 1 or e.shape != (t.size, 2):
        raise ParameterError(f"error: expected shape ({t.size}, 2) matching t, got {e.shape}")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        raise ParameterError("t: expected strictly increasing sample times")
    norm = np.hypot(e[:, 0], e[:, 1])
    above = np.flatnonzero(norm > tol)
    settle_idx = above[-1] if above.size else -1
    after = norm[settle_idx + 1:]
    out = {
        "max_error_m": float(norm.max()),
        "max_error_x_m": float(np.abs(e[:, 0]).max()),
        "max_error_y_m": float(np.abs(e[:, 1]).max()),
        "settling_time_s": float(t[settle_idx]) if above.size else 0.0,
        "settled": bool(norm[-1] <= tol),
        "steady_state_mean_error_m": float(after.mean()) if after.size else float("nan"),
        "iae_m_s": float(np.trapezoid(norm, t)) if t.size > 1 else 0.0,
    }
    dt = np.diff(t)
    if wheels is not None:
        w = np.asarray(wheels, dtype=float)
        if w.shape != (t.size, 2):
            raise ParameterError(f"wheels: expected shape ({t.size}, 2), got {w.shape}")
        peak = float(np.abs(w).max())
        out["max_wheel_speed_rad_s"] = peak
        out["wheel_energy_rad2_s"] = float(np.sum((w[:-1] ** 2).sum(axis=1) * dt))
    else:
        peak = float("nan")
        out["max_wheel_speed_rad_s"] = peak
        out["wheel_energy_rad2_s"] = float("nan")
    limit = float(wheel_speed_limit)
    out["wheel_speed_limit_rad_s"] = limit
    out["wheel_limit_respected"] = bool(peak <= limit) if wheels is not None else True
    if saturated is not None:
        s = np.asarray(saturated, dtype=bool).reshape(-1)
        if s.size != t.size:
            raise ParameterError(f"saturated: expected {t.size} samples, got {s.size}")
        out["saturated_fraction"] = float(s.mean())
    else:
        out["saturated_fraction"] = float("nan")
    return {k: out[k] for k in METRIC_NAMES}


def simulation_metrics(result, tol=SETTLING_TOLERANCE_M) -> dict:
    """:func:`tracking_metrics` of a :class:`~flatdesign.simulation.simulator.SimulationResult`.

    Examples
    --------
    >>> import dataclasses
    >>> from flatdesign.simulation.design import load_design
    >>> from flatdesign.simulation.simulator import simulate
    >>> m = simulation_metrics(simulate(dataclasses.replace(load_design("default"), duration=1.0)))
    >>> m["wheel_limit_respected"]
    True
    """
    return tracking_metrics(result.t, result.error, result.wheels, result.flags[:, 0],
                            result.wheel_speed_limit, tol)
