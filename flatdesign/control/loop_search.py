"""Search for the fastest certified PD/PID outer loop within a wheel-speed limit.

The tracking error of each axis follows the linear prediction ``e'' = G e``
(article eqs. 40-41) from the initial position and velocity mismatch; the
robot path is ``p = p_d + e`` and the wheel speeds follow from the flat maps
of the inner loop. :func:`fastest_loop` maximizes the closed-loop decay rate
subject to both certification criteria (with a margin) and the wheel-speed
limit along that prediction.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import control
import numpy as np

from flatdesign.control.certification import Certificate, certify
from flatdesign.errors import ParameterError, ParameterTypeError, describe
from flatdesign.control.outer_loop import (error_system, outer_loop_polynomials, pd_from_natural_frequency,
                                   pid_from_natural_frequency, real_scalar)

__all__ = ["LoopDesign", "TrackingPrediction", "fastest_loop", "predict_tracking"]

KINDS = ("pd", "pid")


@dataclass(frozen=True, eq=False)
class TrackingPrediction:
    """Linear prediction of the tracking transient (arrays of shape (N,) or (N, 2))."""

    t: np.ndarray
    p: np.ndarray
    p_dot: np.ndarray
    p_ddot: np.ndarray
    error: np.ndarray
    wheel_speeds: np.ndarray  # columns w_R, w_L in rad/s

    @property
    def peak_wheel_speed(self):
        """``max |w|`` over both wheels (inf if the prediction is singular)."""
        peak = float(np.max(np.abs(self.wheel_speeds)))
        return peak if math.isfinite(peak) else math.inf


@dataclass(frozen=True, eq=False)
class LoopDesign:
    """Result of :func:`fastest_loop`."""

    kind: str
    wn: float
    zeta: float
    alpha: float | None
    G: control.TransferFunction
    certificate: Certificate
    decay_rate: float
    prediction: TrackingPrediction

    @property
    def peak_wheel_speed(self):
        """Peak predicted wheel speed in rad/s."""
        return self.prediction.peak_wheel_speed


def _vector2(name, value):
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterTypeError(f"{name} must be 2 real numbers, got {describe(value)}") from None
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be 2 finite numbers, got {describe(value)}")
    return arr


def _evaluate_reference(reference, t):
    """``(p, p_dot, p_ddot)`` of shape (N, 2); tries a vectorized call first."""
    if not callable(reference):
        raise ParameterTypeError(f"reference must be callable t -> (p, p_dot, p_ddot), got {describe(reference)}")
    n = t.size
    try:
        out = reference(t)
        arrays = [np.asarray(a, dtype=float) for a in out]
        if len(arrays) == 3 and all(a.shape == (n, 2) for a in arrays):
            vectorized = arrays
        else:
            vectorized = None
    except Exception:  # noqa: BLE001 - a scalar-only callable may fail on arrays
        vectorized = None
    if vectorized is None:
        rows = []
        for ti in t:
            sample = [np.asarray(a, dtype=float) for a in reference(float(ti))]
            if len(sample) != 3 or any(a.shape != (2,) for a in sample):
                raise ParameterError(
                    "reference(t) must return (p, p_dot, p_ddot), each of shape (2,) "
                    f"or (N, 2), got shapes {[a.shape for a in sample]}")
            rows.append(sample)
        vectorized = [np.array([row[k] for row in rows]) for k in range(3)]
    if not all(np.all(np.isfinite(a)) for a in vectorized):
        raise ParameterError("reference(t) returned non-finite values")
    return vectorized


def _default_wheel_speed_fn():
    try:
        from flatdesign.control.inner_loop import wheel_speeds_from_flat_output
    except ImportError as exc:  # pragma: no cover - depends on the lead's module
        raise ImportError(
            "flatdesign.control.inner_loop.wheel_speeds_from_flat_output is not available; "
            "pass wheel_speed_fn=") from exc
    return wheel_speeds_from_flat_output


def predict_tracking(G, reference, p0, v0, t, r, d, direction=1, wheel_speed_fn=None):
    """Predict the tracking transient and wheel speeds for outer loop ``G``.

    Parameters
    ----------
    G : control.TransferFunction
        Outer loop (same on both axes).
    reference : callable
        ``t -> (p_d, p_d', p_d'')``, each of shape (2,) or, for an array
        ``t``, (N, 2).
    p0, v0 : array_like, shape (2,)
        Initial position and velocity of the robot's flat output.
    t : array_like
        Increasing sample times starting at the initial time.
    r, d : float
        Wheel radius and wheel separation (m).
    direction : {1, -1}
        Forward (+1) or reverse (-1) motion.
    wheel_speed_fn : callable, optional
        ``(p_dot, p_ddot, r, d, direction) -> (N, 2)`` array of ``w_R, w_L``;
        defaults to ``flatdesign.control.inner_loop.wheel_speeds_from_flat_output``.

    Returns
    -------
    TrackingPrediction

    Examples
    --------
    >>> import numpy as np
    >>> from flatdesign.control.outer_loop import pd_from_natural_frequency
    >>> def line(t):
    ...     t = np.asarray(t, dtype=float)[..., None]
    ...     return np.hstack([t, 0 * t]), np.hstack([1 + 0 * t, 0 * t]), np.zeros(t.shape[:-1] + (2,))
    >>> pred = predict_tracking(pd_from_natural_frequency(1.0, 1.0), line, [0, 0], [1, 0],
    ...                         np.linspace(0, 5, 51), 0.05, 0.3)
    >>> round(pred.peak_wheel_speed, 6)        # no initial error: 1 m/s / 0.05 m
    20.0
    """
    outer_loop_polynomials(G)
    t, r, d = _check_common(t, r, d, direction)
    fn = wheel_speed_fn if wheel_speed_fn is not None else _default_wheel_speed_fn()
    return _predict(G, _evaluate_reference(reference, t), _vector2("p0", p0), _vector2("v0", v0),
                    t, r, d, direction, fn)


def _check_common(t, r, d, direction):
    t = np.asarray(t, dtype=float).ravel()
    if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ParameterError("t must hold at least 2 finite, strictly increasing times")
    if isinstance(direction, bool) or direction not in (1, -1):
        raise ParameterError(f"direction must be 1 or -1, got {describe(direction)}")
    return t, real_scalar("r", r, positive=True), real_scalar("d", d, positive=True)


def _predict(G, ref, p0, v0, t, r, d, direction, fn):
    """Core of :func:`predict_tracking` on validated inputs and sampled reference."""
    pd, pd_dot, pd_ddot = ref
    sys = error_system(G)
    e, e_dot, e_ddot = (np.zeros((t.size, 2)) for _ in range(3))
    for axis in range(2):
        x0 = np.zeros(sys.nstates)
        x0[0], x0[1] = p0[axis] - pd[0, axis], v0[axis] - pd_dot[0, axis]
        resp = control.initial_response(sys, t - t[0], initial_state=x0)
        e[:, axis], e_dot[:, axis], e_ddot[:, axis] = resp.outputs
    p_dot, p_ddot = pd_dot + e_dot, pd_ddot + e_ddot
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        wheels = np.asarray(fn(p_dot, p_ddot, r, d, direction), dtype=float)
    if wheels.shape != (t.size, 2):
        raise ParameterError(f"wheel_speed_fn must return shape {(t.size, 2)}, got {wheels.shape}")
    wheels = np.where(np.isfinite(wheels), wheels, np.inf)  # singular heading: infeasible
    return TrackingPrediction(t, pd + e, p_dot, p_ddot, e, wheels)


def _design(kind, wn, zeta, alpha):
    if kind == "pd":
        return pd_from_natural_frequency(wn, zeta)
    return pid_from_natural_frequency(wn, zeta, alpha)


def fastest_loop(kind, wheel_speed_limit, reference, r, d, margin=1.2, *, p0, v0, t_final,
                 n_samples=1001, zetas=(0.7, 1.0), alpha=1.0, wn_bounds=(0.01, 100.0),
                 n_grid=41, rtol=1e-3, direction=1, wheel_speed_fn=None):
    """Fastest certified PD or PID loop whose predicted wheel speeds stay in limit.

    Objective: maximize the closed-loop decay rate ``-max Re(poles of
    s^2 - G)`` over the natural frequency ``wn`` (and over ``zetas``),
    subject to Criterion 1, Criterion 2 with ``criterion2_min >= margin`` and
    ``max |w_R|, |w_L| <= wheel_speed_limit`` along the linear error
    prediction of :func:`predict_tracking` on ``[0, t_final]``. PD loops use
    :func:`~flatdesign.control.outer_loop.pd_from_natural_frequency`, PID loops
    :func:`~flatdesign.control.outer_loop.pid_from_natural_frequency` with ``alpha``.
    For a fixed ``zeta`` the decay rate grows with ``wn``, so the search
    scans a log grid of ``n_grid`` values of ``wn`` in ``wn_bounds``, takes
    the largest feasible one and bisects (in log scale, to ``rtol``) up to
    the next infeasible grid point. Feasible islands narrower than the grid
    spacing can be missed.

    Parameters
    ----------
    kind : {'pd', 'pid'}
    wheel_speed_limit : float
        Largest allowed wheel angular speed (rad/s).
    reference : callable
        ``t -> (p_d, p_d', p_d'')``, see :func:`predict_tracking`.
    r, d : float
        Wheel radius and separation (m).
    margin : float
        Required ``criterion2_min``, >= 1.
    p0, v0 : array_like, shape (2,)
        Initial position and velocity of the robot.
    t_final : float
        Prediction horizon (s); samples ``n_samples`` points on ``[0, t_final]``.

    Returns
    -------
    LoopDesign

    Raises
    ------
    ParameterError
        Bad arguments, or no loop in the range meets the constraints.

    Examples
    --------
    >>> import numpy as np
    >>> def line(t):
    ...     t = np.asarray(t, dtype=float)[..., None]
    ...     return np.hstack([t, 0 * t]), np.hstack([1 + 0 * t, 0 * t]), np.zeros(t.shape[:-1] + (2,))
    >>> best = fastest_loop("pd", 30.0, line, 0.05, 0.3, p0=[0, 0.2], v0=[1, 0], t_final=10.0)
    >>> best.peak_wheel_speed <= 30.0, best.certificate.criterion2_min >= 1.2
    (True, True)
    """
    if kind not in KINDS:
        raise ParameterError(f"kind must be one of {KINDS}, got {describe(kind)}")
    limit = real_scalar("wheel_speed_limit", wheel_speed_limit, positive=True)
    margin = real_scalar("margin", margin)
    if margin < 1.0:
        raise ParameterError(f"margin must be >= 1 (Criterion 2 needs min > 1), got {describe(margin)}")
    t_final = real_scalar("t_final", t_final, positive=True)
    if isinstance(n_samples, bool) or not isinstance(n_samples, numbers.Integral) or n_samples < 10:
        raise ParameterError(f"n_samples must be an integer >= 10, got {describe(n_samples)}")
    if isinstance(n_grid, bool) or not isinstance(n_grid, numbers.Integral) or n_grid < 2:
        raise ParameterError(f"n_grid must be an integer >= 2, got {describe(n_grid)}")
    lo, hi = (real_scalar(f"wn_bounds[{i}]", v, positive=True) for i, v in enumerate(wn_bounds))
    if not lo < hi:
        raise ParameterError(f"wn_bounds must be increasing, got {describe(wn_bounds)}")
    rtol = real_scalar("rtol", rtol, positive=True)
    zetas = [real_scalar(f"zetas[{i}]", z, positive=True) for i, z in enumerate(zetas)]
    if not zetas:
        raise ParameterError("zetas must hold at least one damping ratio")
    alpha = real_scalar("alpha", alpha, positive=True) if kind == "pid" else None
    t, r, d = _check_common(np.linspace(0.0, t_final, int(n_samples)), r, d, direction)
    p0, v0 = _vector2("p0", p0), _vector2("v0", v0)
    fn = wheel_speed_fn if wheel_speed_fn is not None else _default_wheel_speed_fn()
    ref = _evaluate_reference(reference, t)

    def assess(wn, zeta):
        G = _design(kind, wn, zeta, alpha)
        cert = certify(G)
        if not (cert.ok and cert.criterion2_min >= margin):
            return None
        pred = _predict(G, ref, p0, v0, t, r, d, direction, fn)
        if not pred.peak_wheel_speed <= limit:
            return None
        return LoopDesign(kind, wn, zeta, alpha, G, cert, cert.decay_rate, pred)

    best = None
    for zeta in zetas:
        grid = np.geomspace(lo, hi, int(n_grid))
        found = [assess(wn, zeta) for wn in grid]
        feasible = [i for i, f in enumerate(found) if f is not None]
        if not feasible:
            continue
        i = feasible[-1]
        design = found[i]
        if i + 1 < len(grid):
            a, b = grid[i], grid[i + 1]
            while b / a > 1.0 + rtol:
                mid = math.sqrt(a * b)
                trial = assess(mid, zeta)
                if trial is None:
                    b = mid
                else:
                    a, design = mid, trial
        if best is None or design.decay_rate > best.decay_rate:
            best = design
    if best is None:
        # Starting on the reference, the error stays zero for any loop.
        ref_peak = _predict(_design(kind, hi, zetas[0], alpha), ref, ref[0][0], ref[1][0],
                            t, r, d, direction, fn).peak_wheel_speed
        raise ParameterError(
            f"no {kind.upper()} loop with wn in [{lo:g}, {hi:g}] and zeta in {zetas} meets "
            f"criterion2_min >= {margin:g} and wheel speeds <= {limit:g} rad/s "
            f"(the reference alone needs {ref_peak:.4g} rad/s)")
    return best
