"""Figures for an outer loop ``G`` of order ``r``: Criterion 2 margin, pole map, error response.

``*_data`` functions compute numbers only (dataclasses of numpy arrays);
``*_plot`` functions draw them and return a :class:`matplotlib.figure.Figure`.
Plots build a bare ``Figure`` with an Agg canvas instead of using pyplot, so
they work headless, never switch the user's backend and leak no global state;
matplotlib is imported only when a plot is requested.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from flatdesign.control.certification import certify
from flatdesign.control.outer_loop import check_order, error_system, outer_loop_polynomials
from flatdesign.errors import ParameterError
from flatdesign.report.figures import legend_outside, new_figure, save, set_title
from flatdesign.validation import check_int, check_real

__all__ = [
    "Criterion2Data", "ErrorResponseData", "PoleMapData",
    "criterion2_data", "criterion2_plot", "error_response_data", "error_response_plot",
    "pole_map_data", "pole_map_plot",
]


@dataclass(frozen=True, eq=False)
class Criterion2Data:
    """``|(iw)^r - G(iw)|`` (``|G(iw) + w^2|`` for ``r = 2``) sampled on ``omega`` plus the exact worst point."""

    omega: np.ndarray
    magnitude: np.ndarray
    worst_omega: float
    worst_value: float
    criterion2: bool
    order: int = 2


@dataclass(frozen=True, eq=False)
class PoleMapData:
    """Closed-loop poles of ``s^r - G`` and the poles and zeros of ``G``."""

    closed_loop_poles: np.ndarray
    g_poles: np.ndarray
    g_zeros: np.ndarray
    decay_rate: float


@dataclass(frozen=True, eq=False)
class ErrorResponseData:
    """Error response of ``e^(r) = G e`` to an initial offset."""

    t: np.ndarray
    e: np.ndarray
    e_dot: np.ndarray


def _frequency_scale(num, den, poles):
    mags = [abs(z) for z in np.concatenate([np.roots(num) if len(num) > 1 else [],
                                           np.roots(den) if len(den) > 1 else [], poles])]
    mags = [m for m in mags if m > 0 and math.isfinite(m)]
    return (min(mags), max(mags)) if mags else (1.0, 1.0)


def criterion2_data(G, n=2000, order=2):
    """Sample ``|(iw)^r - G(iw)|`` on a log grid that contains the exact worst point.

    Parameters
    ----------
    G : control.TransferFunction
        Outer loop of order ``r``.
    n : int
        Number of grid points.
    order : int
        Relative degree ``r``.

    Returns
    -------
    Criterion2Data

    Examples
    --------
    >>> from flatdesign.control.outer_loop import pd_loop, pole_placement_loop
    >>> data = criterion2_data(pd_loop(1.25, 1.0), n=200)
    >>> round(data.worst_value, 6), bool(data.magnitude.min() >= 1.0 - 1e-12)
    (1.0, True)
    >>> criterion2_data(pole_placement_loop(3, 2), n=50, order=3).worst_value
    8.0
    """
    order = check_order(order)
    n = check_int("n", n, minimum=2)
    num, den = outer_loop_polynomials(G, order)
    cert = certify(G, order)
    lo, hi = _frequency_scale(num, den, np.array(cert.closed_loop_poles))
    w0 = cert.criterion2_omega
    grid = np.geomspace(lo / 100.0, hi * 100.0, n)
    extra = [w0] if w0 > 0 else []
    if w0 > 0:  # a narrow dip needs its own fine samples to show
        extra += list(w0 * (1.0 + np.linspace(-1e-3, 1e-3, 41)))
    omega = np.unique(np.concatenate([grid, extra]))
    s = 1j * omega
    with np.errstate(divide="ignore", invalid="ignore"):
        mag = np.abs(s**order - np.polyval(num, s) / np.polyval(den, s))
    return Criterion2Data(omega, mag, w0, cert.criterion2_min, cert.criterion2, order)


def criterion2_plot(data, path=None, *, design=None):
    """Log-log plot of ``|(iw)^r - G(iw)|`` with the unit line and the worst point (the certificate).

    Parameters
    ----------
    data : Criterion2Data
        From :func:`criterion2_data`.
    path : path-like, optional
        Also write the figure there (``.png``, ``.svg`` or ``.pdf``), atomically.
    design : str, optional
        Design name that prefixes the title.

    Returns
    -------
    matplotlib.figure.Figure
        Titled "Criterion 2 holds" or "Criterion 2 fails".

    Examples
    --------
    >>> from flatdesign.control.outer_loop import pd_loop
    >>> fig = criterion2_plot(criterion2_data(pd_loop(2.0, 2.0), n=50), design="example")
    >>> fig.get_suptitle()
    'example: Criterion 2 holds'
    """
    fig, ax = _figure()
    label = (r"$|G(i\omega) + \omega^2|$" if data.order == 2
             else rf"$|(i\omega)^{{{data.order}}} - G(i\omega)|$")
    ax.loglog(data.omega, data.magnitude, label=label)
    ax.axhline(1.0, color="k", linestyle="--", linewidth=1, label="Criterion 2 bound (1)")
    if data.worst_omega > 0 and math.isfinite(data.worst_value):
        ax.plot([data.worst_omega], [data.worst_value], "o", color="C3",
                label=f"worst {data.worst_value:.4g} at {data.worst_omega:.4g} rad/s")
    elif math.isfinite(data.worst_value):  # w = 0 has no place on a log axis: marked at its left edge
        ax.plot([data.omega[0]], [data.worst_value], "<", color="C3",
                label=f"worst {data.worst_value:.4g} at w = 0 (left edge)")
    ax.set_xlabel(r"$\omega$ (rad/s)")
    ax.set_ylabel("magnitude")
    ax.grid(True, which="both", alpha=0.3)
    legend_outside(ax)
    set_title(fig, "Criterion 2 " + ("holds" if data.criterion2 else "fails"), design)
    return save(fig, path)


def pole_map_data(G, order=2):
    """Closed-loop poles (roots of ``s^r D - N``) and the poles/zeros of ``G``.

    Examples
    --------
    >>> from flatdesign.control.outer_loop import pd_loop
    >>> pole_map_data(pd_loop(1.0, 2.0)).decay_rate
    1.0
    """
    order = check_order(order)
    num, den = outer_loop_polynomials(G, order)
    cert = certify(G, order)
    zeros = np.roots(num) if len(num) > 1 else np.zeros(0, dtype=complex)
    poles = np.roots(den) if len(den) > 1 else np.zeros(0, dtype=complex)
    return PoleMapData(np.array(cert.closed_loop_poles), poles, zeros, cert.decay_rate)


def pole_map_plot(data, path=None, *, design=None):
    """Pole map: closed-loop poles (x), poles (+) and zeros (o) of ``G``."""
    fig, ax = _figure()
    cl = data.closed_loop_poles
    ax.plot(cl.real, cl.imag, "x", color="C0", markersize=9, label="closed-loop poles")
    if data.g_poles.size:
        ax.plot(data.g_poles.real, data.g_poles.imag, "+", color="C1", markersize=9, label="poles of G")
    if data.g_zeros.size:
        ax.plot(data.g_zeros.real, data.g_zeros.imag, "o", mfc="none", color="C2", label="zeros of G")
    ax.axvline(0.0, color="k", linewidth=1)
    ax.axvspan(0.0, max(1.0, float(np.max(np.abs(cl.real), initial=1.0))), color="C3", alpha=0.08)
    ax.set_xlabel("Re(s)")
    ax.set_ylabel("Im(s)")
    ax.grid(True, alpha=0.3)
    legend_outside(ax)
    set_title(fig, f"Error dynamics poles (decay rate {data.decay_rate:.4g} 1/s)", design)
    return save(fig, path)


def error_response_data(G, e0=1.0, e_dot0=0.0, t_final=None, n=500, order=2):
    """Error ``e(t)`` of ``e^(r) = G e`` from ``e(0) = e0``, ``e'(0) = e_dot0`` (higher derivatives 0).

    ``t_final`` defaults to eight time constants ``8 / decay_rate`` (10 s if
    the loop is not stable). For order 1, ``e'`` is not a state and
    ``e_dot0`` must be 0.

    Examples
    --------
    >>> from flatdesign.control.outer_loop import pd_loop
    >>> data = error_response_data(pd_loop(1.0, 2.0), e0=1.0, n=101)
    >>> float(data.e[0]), float(data.t[-1])
    (1.0, 8.0)
    """
    order = check_order(order)
    e0, e_dot0 = check_real("e0", e0), check_real("e_dot0", e_dot0)
    if order == 1 and e_dot0 != 0.0:
        raise ParameterError(f"e_dot0: expected 0 for order 1 (e' is not a state), got {e_dot0!r}")
    if t_final is None:
        decay = certify(G, order).decay_rate
        t_final = 8.0 / decay if decay > 0 and math.isfinite(decay) else 10.0
    t_final = check_real("t_final", t_final, "s", positive=True)
    n = check_int("n", n, minimum=2)
    sys = error_system(G, order)
    x0 = np.zeros(sys.nstates)
    x0[0] = e0
    if order >= 2:
        x0[1] = e_dot0
    t = np.linspace(0.0, t_final, n)
    resp = control.initial_response(sys, t, initial_state=x0)
    return ErrorResponseData(t, np.asarray(resp.outputs[0]), np.asarray(resp.outputs[1]))


def error_response_plot(data, path=None, *, design=None):
    """Plot ``e(t)`` and ``e'(t)``."""
    fig, ax = _figure()
    ax.plot(data.t, data.e, label="e (m)")
    ax.plot(data.t, data.e_dot, label="de/dt (m/s)", linestyle="--")
    ax.axhline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel("t (s)")
    ax.grid(True, alpha=0.3)
    legend_outside(ax)
    set_title(fig, "Error response to an initial offset", design)
    return save(fig, path)


def _figure():
    fig, ax = new_figure(figsize=(6.4, 4.2))
    return fig, ax
