"""Disturbances on the command and noise on the measurement: the random inputs of a simulation.

* :class:`Disturbance` -- ``n(t)`` added to the outer loop's command (the
  article's Fig. 12), one value per flat-output channel, in the command's
  unit (m/s^2 for a kinematic robot of relative degree 2, m/s^3 for degree 3).
* :class:`MeasurementNoise` -- Gaussian noise added to the measured plant
  state, one standard deviation per state component.

Both draw from their own ``seed`` only, so a run is reproducible alone.

Examples
--------
>>> import numpy as np
>>> d = Disturbance(type="gaussian", std=(0.1, 0.1), seed=1, bandwidth_hz=0.01)
>>> x = d.samples(np.arange(200000) * 0.01, 0.01)
>>> bool(abs(x[:, 0].std() / 0.1 - 1) < 0.2)     # the stated standard deviation, also at 0.01 Hz
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flatdesign.errors import ParameterError
from flatdesign.validation import check_int, check_real, check_vector

__all__ = ["DISTURBANCE_TYPES", "Disturbance", "MeasurementNoise", "butterworth_stationary"]

DISTURBANCE_TYPES = ("none", "constant", "step", "gaussian")
#: Plausible magnitude of a disturbance value or standard deviation (command units).
MAX_DISTURBANCE = 1e3
#: Lowest filter bandwidth (Hz): a period of about 3 hours, beyond any scenario.
MIN_BANDWIDTH_HZ = 1e-4


def _broadcast(name, value, n, unit, **kwargs):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = (value,) * n
    return check_vector(name, value, n, unit, **kwargs)


def butterworth_stationary(bandwidth_hz: float, sample_time: float):
    """2nd-order Butterworth low-pass at ``bandwidth_hz``, sampled at ``sample_time``, and its stationary state.

    Returns ``(b, a, P, variance)``: the transfer-function coefficients, the
    stationary covariance ``P`` of the filter's state (transposed direct form
    II, the state :func:`scipy.signal.lfilter` keeps) under unit white noise,
    and the exact stationary output variance ``C P C^T + D^2`` (the filter's
    H2 norm squared, from the discrete Lyapunov equation; no truncated
    impulse response).
    """
    from scipy import linalg, signal  # SciPy (seconds): only a coloured disturbance
    b, a = signal.butter(2, bandwidth_hz, fs=1.0 / sample_time)
    b, a = b / a[0], a / a[0]
    n = len(a) - 1
    # Transposed direct form II: z[k] = A z[k-1] + B x[k], y[k] = C z[k-1] + D x[k].
    A = np.zeros((n, n))
    A[:, 0] = -a[1:]
    A[:-1, 1:] = np.eye(n - 1)
    B = (b[1:] - a[1:] * b[0]).reshape(n, 1)
    # The bilinear method stays accurate as the poles approach 1 (slow filters): 2e-9 relative at 0.005 Hz.
    P = linalg.solve_discrete_lyapunov(A, B @ B.T, method="bilinear")
    variance = float(P[0, 0] + b[0] ** 2)
    return b, a, P, variance


@dataclass(frozen=True)
class Disturbance:
    """Disturbance ``n(t)`` added to the command, per flat-output channel.

    ``none``; ``constant`` (``value``); ``step`` (``value`` from ``time`` on);
    ``gaussian``: independent samples with standard deviation ``std`` held
    over each sample period, optionally low-pass filtered (2nd-order
    Butterworth, ``bandwidth_hz``) and scaled by the filter's exact
    stationary standard deviation, starting in the stationary state, so the
    stated ``std`` holds from the first sample; ``seed``. ``channels`` is the
    number of flat-output components (2 for the planar robots).
    """

    type: str = "none"
    value: tuple = (0.0, 0.0)
    time: float = 0.0
    std: tuple = (0.0, 0.0)
    seed: int = 0
    bandwidth_hz: float | None = None
    channels: int = 2

    def __post_init__(self):
        if self.type not in DISTURBANCE_TYPES:
            raise ParameterError(f"disturbance.type: expected one of {DISTURBANCE_TYPES}, got {self.type!r}")
        n = check_int("disturbance.channels", self.channels, 1)
        within = (-MAX_DISTURBANCE, MAX_DISTURBANCE)
        reason = "a disturbance beyond 1000 command units is not physical"
        object.__setattr__(self, "value", _broadcast("disturbance.value", self.value, n, "", within=within,
                                                     reason=reason))
        object.__setattr__(self, "std", _broadcast("disturbance.std", self.std, n, "", nonnegative=True,
                                                   within=(0.0, MAX_DISTURBANCE), reason=reason))
        object.__setattr__(self, "time", check_real("disturbance.time", self.time, "s", nonnegative=True))
        object.__setattr__(self, "seed", check_int("disturbance.seed", self.seed, 0, 2**63 - 1))
        if self.bandwidth_hz is not None:
            object.__setattr__(self, "bandwidth_hz", check_real(
                "disturbance.bandwidth_hz", self.bandwidth_hz, "Hz", within=(MIN_BANDWIDTH_HZ, 1e6),
                reason="a filter slower than 1e-4 Hz (a 3 h period) is a constant"))

    def samples(self, t, sample_time):
        """Disturbance at sample times ``t`` (held over each period), shape ``(N, channels)``."""
        t = np.asarray(t, dtype=float)
        n = self.channels
        if self.type == "none":
            return np.zeros((t.size, n))
        if self.type == "constant":
            return np.tile(self.value, (t.size, 1))
        if self.type == "step":
            return np.outer(t >= self.time, self.value).astype(float)
        rng = np.random.default_rng(self.seed)
        white = rng.standard_normal((t.size, n))
        if self.bandwidth_hz is not None and self.bandwidth_hz < 0.5 / sample_time:
            from scipy import signal  # SciPy (seconds): only a coloured disturbance
            b, a, P, variance = butterworth_stationary(self.bandwidth_hz, sample_time)
            # Each channel starts in a draw of the stationary state (after the white samples, so the
            # white stream is the same with or without filtering).
            L = np.linalg.cholesky(P + 1e-300 * np.eye(len(P)))
            g = rng.standard_normal((len(P), n))
            # L @ g, one rounding per product and sum (not BLAS, which fuses multiply-adds on FMA
            # machines): the machine-independent arithmetic of the sweep kernel's C.
            zi = np.zeros((len(P), n))
            for c in range(len(P)):
                zi = zi + L[:, c:c + 1] * g[c]
            white = signal.lfilter(b, a, white, axis=0, zi=zi)[0] / math.sqrt(variance)
        return white * np.asarray(self.std)


@dataclass(frozen=True)
class MeasurementNoise:
    """Gaussian noise added to the measured plant state: ``std`` per state component, ``seed``.

    ``std`` defaults to zeros of the plant's state size (``states``).
    """

    std: tuple | None = None
    seed: int = 1
    states: int = 3

    def __post_init__(self):
        n = check_int("measurement_noise.states", self.states, 1)
        std = (0.0,) * n if self.std is None else self.std
        object.__setattr__(self, "std", check_vector("measurement_noise.std", std, n, "state units",
                                                     nonnegative=True, within=(0.0, 100.0),
                                                     reason="a measurement noise beyond 100 state units "
                                                            "(m, rad, m/s) is not a measurement"))
        object.__setattr__(self, "seed", check_int("measurement_noise.seed", self.seed, 0, 2**63 - 1))

    def samples(self, n):
        """``(n, states)`` noise samples."""
        if not any(self.std):
            return np.zeros((n, len(self.std)))
        return np.random.default_rng(self.seed).standard_normal((n, len(self.std))) * np.asarray(self.std)
