"""Linear outer loop of the flatness-based tracking controller (article sec. 2.4).

Per axis the outer loop computes ``a = p_d'' + G(s)[p - p_d]`` (eq. 38), so
the position error ``e = p - p_d`` obeys ``e'' = G e`` (eq. 40). ``G`` is a
continuous-time SISO :class:`control.TransferFunction` that may be improper
by one degree: its ``k_velocity * s`` part is realized from the velocity error
``e'``, which the state provides. A PD loop is ``G = -(kp + kd s)``.

This module builds and validates ``G``, splits it into a proper part plus a
velocity gain, discretizes it for a sampled controller and checks the
stability of the sampled error dynamics.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import control
import numpy as np

from flatdesign.errors import ParameterError, ParameterTypeError, TransferFunctionError, describe

__all__ = [
    "DiscreteOuterLoop",
    "SampledStability",
    "as_outer_loop",
    "discretize",
    "error_system",
    "make_outer_loop",
    "outer_loop_polynomials",
    "pd_from_natural_frequency",
    "pd_loop",
    "pid_from_natural_frequency",
    "pid_loop",
    "sampled_error_matrix",
    "sampled_error_stability",
    "split_improper",
]

DISCRETIZATION_METHODS = ("zoh", "tustin")


def real_scalar(name, value, *, positive=False):
    """Return ``value`` as a finite float or raise a flatdesign error naming ``name``.

    Examples
    --------
    >>> real_scalar("kp", 2)
    2.0
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ParameterTypeError(f"{name} must be a real number, got {describe(value)}")
    out = float(value)
    if not math.isfinite(out):
        raise ParameterError(f"{name} must be finite, got {describe(value)}")
    if positive and not out > 0.0:
        raise ParameterError(f"{name} must be > 0, got {describe(value)}")
    return out


def _coefficients(name, coeffs):
    """Validate a highest-power-first coefficient sequence; strip leading zeros."""
    if isinstance(coeffs, (str, bytes)) or not hasattr(coeffs, "__len__"):
        raise ParameterTypeError(
            f"{name} must be a sequence of real coefficients, got {describe(coeffs)}"
        )
    if isinstance(coeffs, np.ndarray) and coeffs.ndim != 1:
        raise TransferFunctionError(f"{name} must be one-dimensional, got shape {coeffs.shape}")
    values = coeffs.tolist() if isinstance(coeffs, np.ndarray) else list(coeffs)
    if not values:
        raise TransferFunctionError(f"{name} must have at least one coefficient, got none")
    out = np.array([real_scalar(f"{name}[{i}]", c) for i, c in enumerate(values)], dtype=float)
    nonzero = np.flatnonzero(out)
    return out[nonzero[0]:] if nonzero.size else np.zeros(1)


# Normalized coefficients beyond this overflow when squared in Criterion 2's polynomial.
MAX_NORMALIZED_COEFFICIENT = 1e150


def _check_degrees(num, den):
    if not np.any(den):
        raise TransferFunctionError("G denominator must not be the zero polynomial")
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        scaled = np.concatenate([num, den]) / den[0]
    if not np.all(np.isfinite(scaled)) or np.max(np.abs(scaled)) > MAX_NORMALIZED_COEFFICIENT:
        raise TransferFunctionError(
            f"G coefficients divided by the leading denominator coefficient must stay within "
            f"+-{MAX_NORMALIZED_COEFFICIENT:g}, got a largest ratio of {np.max(np.abs(scaled)):.3g}")
    if np.any(num) and len(num) - 1 > len(den):
        raise TransferFunctionError(
            f"G may be improper by at most one degree (its s-term uses the velocity error), "
            f"got numerator degree {len(num) - 1} and denominator degree {len(den) - 1}: "
            "this would need the second derivative of the position error"
        )


def make_outer_loop(num, den, order=2):
    """Build and validate ``G = num/den``, coefficients highest power first.

    Parameters
    ----------
    num, den : sequence of float
        Numerator and denominator coefficients; ``deg num <= deg den + 1``.

    Returns
    -------
    control.TransferFunction

    Examples
    --------
    >>> G = make_outer_loop([-2.0, -2.0], [1.0])   # -(2 + 2 s)
    >>> outer_loop_polynomials(G)[0].tolist()
    [-2.0, -2.0]
    """
    num = _coefficients("num", num)
    den = _coefficients("den", den)
    _check_degrees(num, den)
    return control.tf(num, den)


def outer_loop_polynomials(G, order=2):
    """Validated ``(num, den)`` float arrays of ``G`` (highest power first).

    Raises :class:`~flatdesign.errors.TransferFunctionError` when ``G`` is
    not a continuous-time SISO transfer function with finite coefficients,
    a nonzero denominator and at most one degree of improperness.

    Examples
    --------
    >>> num, den = outer_loop_polynomials(pd_loop(1.0, 2.0))
    >>> num.tolist(), den.tolist()
    ([-2.0, -1.0], [1.0])
    """
    if not isinstance(G, control.TransferFunction):
        raise ParameterTypeError(f"G must be a control.TransferFunction, got {describe(G)}")
    if G.ninputs != 1 or G.noutputs != 1:
        raise TransferFunctionError(
            f"G must be SISO, got {G.noutputs} outputs and {G.ninputs} inputs"
        )
    if G.dt not in (0, None):
        raise TransferFunctionError(f"G must be continuous-time, got dt={G.dt!r}")
    num = _coefficients("G numerator", np.asarray(G.num[0][0], dtype=float))
    den = _coefficients("G denominator", np.asarray(G.den[0][0], dtype=float))
    _check_degrees(num, den)
    return num, den


def as_outer_loop(G):
    """Return ``G`` after validation (see :func:`outer_loop_polynomials`).

    Examples
    --------
    >>> as_outer_loop(pd_loop(1.0, 1.0)).ninputs
    1
    """
    outer_loop_polynomials(G)
    return G


def pd_loop(kp, kd):
    """PD outer loop ``G = -(kp + kd s)``.

    Examples
    --------
    >>> print(pd_loop(4.0, 2.0).num[0][0])
    [-2. -4.]
    """
    kp, kd = real_scalar("kp", kp), real_scalar("kd", kd)
    return control.tf([-kd, -kp], [1.0])


def pid_loop(kp, ki, kd):
    """PID outer loop ``G = -(kp + ki/s + kd s) = -(kd s^2 + kp s + ki)/s``.

    Examples
    --------
    >>> print(pid_loop(3.0, 1.0, 3.0).den[0][0])
    [1. 0.]
    """
    kp, ki, kd = real_scalar("kp", kp), real_scalar("ki", ki), real_scalar("kd", kd)
    return control.tf([-kd, -kp, -ki], [1.0, 0.0])


def pd_from_natural_frequency(wn, zeta):
    """PD loop whose error dynamics are ``s^2 + 2 zeta wn s + wn^2``.

    ``s^2 - G = s^2 + kd s + kp``, hence ``kp = wn^2`` and ``kd = 2 zeta wn``.

    Examples
    --------
    >>> print(pd_from_natural_frequency(2.0, 1.0).num[0][0])
    [-4. -4.]
    """
    wn = real_scalar("wn", wn, positive=True)
    zeta = real_scalar("zeta", zeta, positive=True)
    return pd_loop(wn * wn, 2.0 * zeta * wn)


def pid_from_natural_frequency(wn, zeta, alpha=1.0):
    """PID loop with error poles at ``(s^2 + 2 zeta wn s + wn^2)(s + alpha wn)``.

    ``s^2 - G = (s^3 + kd s^2 + kp s + ki)/s``; matching coefficients gives
    ``kd = (2 zeta + alpha) wn``, ``kp = (1 + 2 zeta alpha) wn^2`` and
    ``ki = alpha wn^3``. The closed-loop decay rate is ``wn * min(zeta, alpha)``
    for ``zeta <= 1``.

    Examples
    --------
    >>> print(pid_from_natural_frequency(1.0, 1.0, alpha=1.0).num[0][0])
    [-3. -3. -1.]
    """
    wn = real_scalar("wn", wn, positive=True)
    zeta = real_scalar("zeta", zeta, positive=True)
    alpha = real_scalar("alpha", alpha, positive=True)
    return pid_loop((1.0 + 2.0 * zeta * alpha) * wn**2, alpha * wn**3, (2.0 * zeta + alpha) * wn)


def split_improper(G, order=None):
    """Split ``G = G_p(s) + k_velocity * s`` with ``G_p`` proper.

    Returns
    -------
    G_p : control.TransferFunction
        Proper part, same denominator as ``G``.
    k_velocity : float
        Coefficient of the improper ``s`` term (0 when ``G`` is proper).

    Examples
    --------
    >>> G_p, kv = split_improper(pid_loop(3.0, 1.0, 2.0))
    >>> kv, G_p.num[0][0].tolist()
    (-2.0, [-3.0, -1.0])
    """
    num, den = outer_loop_polynomials(G)
    if len(num) - 1 <= len(den) - 1 or not np.any(num):
        return control.tf(num, den), (0.0 if order is None else (0.0,) * (order - 1))
    k_velocity = num[0] / den[0]
    # num - k s den: the leading term cancels by construction, so drop it
    # rather than keep a rounding residue that would make G_p improper.
    num_p = (num - k_velocity * np.append(den, 0.0))[1:]
    return control.tf(num_p, den), (float(k_velocity) if order is None else (float(k_velocity),))


@dataclass(frozen=True, eq=False)
class DiscreteOuterLoop:
    """Sampled outer loop for one axis (same loop on both axes).

    The controller computes ``a = p_d'' + Cd xi + Dd e + k_velocity * e_dot``
    and updates ``xi_next = Ad xi + Bd e``, where ``(Ad, Bd, Cd, Dd)`` is the
    discretized minimal realization of the proper part ``G_p`` and
    ``G = G_p + k_velocity * s``.

    Examples
    --------
    >>> loop = discretize(pd_loop(4.0, 2.0), 0.01)
    >>> loop.Ad.shape, float(loop.Dd[0, 0]), loop.k_velocity
    ((0, 0), -4.0, -2.0)
    """

    Ad: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray
    Dd: np.ndarray
    k_velocity: float
    Ts: float
    method: str

    def __post_init__(self):
        mats = {}
        for name in ("Ad", "Bd", "Cd", "Dd"):
            try:
                arr = np.array(getattr(self, name), dtype=float)
            except (TypeError, ValueError) as exc:
                raise ParameterTypeError(
                    f"{name} must be a real matrix, got {describe(getattr(self, name))}"
                ) from exc
            if arr.ndim != 2 or not np.all(np.isfinite(arr)):
                raise ParameterError(f"{name} must be a finite 2-D matrix, got shape {arr.shape}")
            arr.flags.writeable = False
            mats[name] = arr
        n = mats["Ad"].shape[0]
        expected = {"Ad": (n, n), "Bd": (n, 1), "Cd": (1, n), "Dd": (1, 1)}
        for name, shape in expected.items():
            if mats[name].shape != shape:
                raise ParameterError(f"{name} must have shape {shape}, got {mats[name].shape}")
            object.__setattr__(self, name, mats[name])
        object.__setattr__(self, "k_velocity", real_scalar("k_velocity", self.k_velocity))
        object.__setattr__(self, "Ts", real_scalar("Ts", self.Ts, positive=True))
        if self.method not in DISCRETIZATION_METHODS:
            raise ParameterError(
                f"method must be one of {DISCRETIZATION_METHODS}, got {describe(self.method)}"
            )

    @property
    def n_states(self):
        """Number of controller states per axis."""
        return self.Ad.shape[0]

    def step(self, xi, e, e_dot):
        """One sample: return ``(correction, xi_next)``; ``a = p_d'' + correction``."""
        xi = np.asarray(xi, dtype=float).reshape(self.n_states)
        correction = float((self.Cd @ xi)[0] + self.Dd[0, 0] * e) + self.k_velocity * e_dot
        return correction, self.Ad @ xi + self.Bd[:, 0] * e


def _check_sampling(Ts, method):
    Ts = real_scalar("Ts", Ts, positive=True)
    if method not in DISCRETIZATION_METHODS:
        raise ParameterError(f"method must be one of {DISCRETIZATION_METHODS}, got {describe(method)}")
    return Ts


def discretize(G, Ts, method="zoh", order=2):
    """Discretize the proper part of ``G`` at sample time ``Ts``.

    Parameters
    ----------
    G : control.TransferFunction
        Outer loop, improper by at most one degree.
    Ts : float
        Sample time in seconds, > 0.
    method : {'zoh', 'tustin'}
        Passed to :func:`control.sample_system`.

    Returns
    -------
    DiscreteOuterLoop

    Examples
    --------
    >>> loop = discretize(pid_loop(3.0, 1.0, 3.0), 0.1)
    >>> loop.n_states, loop.k_velocity
    (1, -3.0)
    """
    Ts = _check_sampling(Ts, method)
    G_p, k_velocity = split_improper(G)
    realization = control.ss(G_p)  # slycot td04ad: minimal realization
    if realization.nstates == 0:
        D = np.asarray(realization.D, dtype=float).reshape(1, 1)
        return DiscreteOuterLoop(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), D,
                                 k_velocity, Ts, method)
    try:
        sampled = control.sample_system(realization, Ts, method=method)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise TransferFunctionError(f"cannot discretize G with {method} at Ts={Ts}: {exc}") from exc
    return DiscreteOuterLoop(sampled.A, sampled.B, sampled.C, sampled.D, k_velocity, Ts, method)


def error_system(G):
    """Continuous error dynamics ``e'' = G e`` as a state-space system.

    States are ``[e, e_dot, xi]`` (``xi``: states of the proper part of ``G``,
    starting at zero); outputs are ``[e, e_dot, e_ddot]``. The ``s`` term of
    ``G`` acts on the measured ``e_dot``, as in the sampled controller.

    Examples
    --------
    >>> sys = error_system(pd_loop(1.0, 2.0))
    >>> np.sort(np.linalg.eigvals(sys.A).real).tolist()
    [-1.0, -1.0]
    """
    G_p, kv = split_improper(G)
    real = control.ss(G_p)
    n = real.nstates
    Ap, Bp = np.asarray(real.A).reshape(n, n), np.asarray(real.B).reshape(n, 1)
    Cp, Dp = np.asarray(real.C).reshape(1, n), float(np.asarray(real.D).reshape(()))
    accel = np.hstack([[[Dp, kv]], Cp])  # e_ddot as a row over the state
    A = np.zeros((n + 2, n + 2))
    A[0, 1] = 1.0
    A[1, :] = accel
    A[2:, 0:1] = Bp
    A[2:, 2:] = Ap
    C = np.vstack([np.eye(2, n + 2), accel])
    return control.ss(A, np.zeros((n + 2, 1)), C, np.zeros((3, 1)))


def sampled_error_matrix(G, Ts, method="zoh"):
    """Closed-loop transition matrix of the sampled error dynamics.

    The double integrator ``e'' = u`` is discretized with ZOH (states ``e``,
    ``e_dot``; the correction ``u`` is held over a sample) and closed with the
    :class:`DiscreteOuterLoop` of ``G``; the state is ``[e, e_dot, xi]``.

    Examples
    --------
    >>> sampled_error_matrix(pd_loop(1.0, 2.0), 0.1).shape
    (2, 2)
    """
    loop = discretize(G, Ts, method)
    T = loop.Ts
    n = loop.n_states
    phi = np.array([[1.0, T], [0.0, 1.0]])
    gamma = np.array([[0.5 * T * T], [T]])
    feedback = np.array([[loop.Dd[0, 0], loop.k_velocity]])
    M = np.zeros((n + 2, n + 2))
    M[:2, :2] = phi + gamma @ feedback
    M[:2, 2:] = gamma @ loop.Cd
    M[2:, 0:1] = loop.Bd
    M[2:, 2:] = loop.Ad
    return M


class SampledStability(NamedTuple):
    """Result of :func:`sampled_error_stability`."""

    spectral_radius: float
    stable: bool


def sampled_error_stability(G, Ts, method="zoh", order=2):
    """Check that the sampled error dynamics are stable at ``Ts``.

    Returns
    -------
    SampledStability
        ``(spectral_radius, stable)``; stable when every closed-loop
        eigenvalue lies strictly inside the unit circle.

    Examples
    --------
    >>> rho, ok = sampled_error_stability(pd_loop(1.0, 2.0), 0.1)
    >>> ok, round(rho, 6)
    (True, 0.92)
    """
    rho = float(np.max(np.abs(np.linalg.eigvals(sampled_error_matrix(G, Ts, method)))))
    return SampledStability(rho, bool(rho < 1.0))


def chain_loop(gains, ki=0.0):
    """Temporary (order 2 only): ``G = -(k_0 + k_1 s) - ki/s``."""
    k0, k1 = gains
    return pid_loop(k0, ki, k1) if ki else pd_loop(k0, k1)


def pole_placement_loop(order, lam, integral=False):
    """Temporary (order 2 only): error poles all at ``-lam``."""
    if integral:
        return pid_from_natural_frequency(lam, 1.0, 1.0)
    return pd_from_natural_frequency(lam, 1.0)
