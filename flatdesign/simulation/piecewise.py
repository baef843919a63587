"""Piecewise polynomials for the reference types: evaluation in NumPy and CasADi, splines, time scalings.

:class:`Piecewise` is one definition with two evaluators: :meth:`Piecewise.jet`
(NumPy, vectorized) and :meth:`Piecewise.casadi` (a CasADi expression, the
source of the C export's reference generator). Both select the same piece's
coefficients (the CasADi path by 0/1 masks, :func:`masks`, so without
rounding) and run the same Horner scheme, so they agree to rounding, at the
breaks too. :func:`interpolating_spline` builds one from data (SciPy's
B-spline interpolation, then converted); :func:`ramp_timing` is a time
scaling from rest to a cruise and back; :func:`compose_jets` is Faa di
Bruno's formula for ``gamma(s(t))`` on jets, in NumPy or CasADi.

Examples
--------
>>> pp = Piecewise([0.0, 1.0, 3.0], [[[0.0], [1.0]], [[1.0], [0.5]]], "hold")   # y = t, then 1 + (t - 1) / 2
>>> pp.jet(np.array([0.5, 2.0, 5.0]), 1)[:, :, 0].tolist()
[[0.5, 1.0], [1.5, 0.5], [2.0, 0.0]]
"""

from __future__ import annotations

import math

import numpy as np

from flatdesign.errors import ParameterError

__all__ = ["Piecewise", "masks", "interpolating_spline", "smoothstep", "compose_jets", "ramp_timing"]


def _factorials(k):
    return [float(math.factorial(j)) for j in range(k + 1)]


class Piecewise:
    """A piecewise polynomial ``y(t)``: on ``[b_i, b_{i+1})``, ``sum_p c[i, p] (t - b_i)^p``.

    ``outside``: ``"hold"`` (before ``b_0`` and from ``b_n`` on, the end value
    with zero derivatives), ``"extend"`` (the end polynomials go on) or
    ``"periodic"`` (period ``b_n - b_0``). :meth:`jet` (NumPy) and
    :meth:`casadi` evaluate the same selected coefficients by the same Horner
    scheme, so they agree to rounding, at the breaks too (both take the
    piece that starts there).
    """

    def __init__(self, breaks, coefs, outside):
        self.breaks = np.asarray(breaks, dtype=float)
        self.coefs = np.asarray(coefs, dtype=float)  # (n, k + 1, dim), ascending powers
        self.outside = outside
        self.pieces, k1, self.dim = self.coefs.shape
        self.degree = k1 - 1
        # derivative j: coefficient q is c[q + j] (q + j)! / q!
        fact = _factorials(self.degree)
        self._scale = [np.array([fact[q + j] / fact[q] for q in range(k1 - j)]) for j in range(k1)]
        self.start_value = self.coefs[0, 0].copy()
        self.end_value = self._horner_np(self.coefs[-1:, :, :], np.array([self.breaks[-1] - self.breaks[-2]]), 0)[0]

    def _local_np(self, t):
        b = self.breaks
        if self.outside == "periodic":
            u = t - b[0]
            P = b[-1] - b[0]
            t = b[0] + (u - P * np.floor(u / P))
        idx = np.clip(np.searchsorted(b, t, side="right") - 1, 0, self.pieces - 1)
        return t, idx, t - b[idx]

    def _horner_np(self, c, tau, j):
        """``j``-th derivative from coefficients ``c (N, k + 1, dim)`` at local times ``tau (N,)``."""
        if j > self.degree:
            return np.zeros((tau.size, self.dim))
        d = c[:, j:, :] * self._scale[j][None, :, None]
        out = d[:, -1, :].copy()
        for q in range(d.shape[1] - 2, -1, -1):
            out = out * tau[:, None] + d[:, q, :]
        return out

    def jet(self, t, order):
        t = np.asarray(t, dtype=float)
        tt, idx, tau = self._local_np(t)
        c = self.coefs[idx]
        out = np.empty((t.size, order + 1, self.dim))
        for j in range(order + 1):
            out[:, j, :] = self._horner_np(c, tau, j)
        if self.outside == "hold":
            before, after = t < self.breaks[0], t >= self.breaks[-1]
            out[before, 0, :], out[after, 0, :] = self.start_value, self.end_value
            out[before | after, 1:, :] = 0.0
        return out

    def casadi(self, t, order):
        """The jet at a CasADi scalar ``t`` as a list of ``order + 1`` column vectors (``dim``)."""
        import casadi as ca
        b = self.breaks
        tt = t
        if self.outside == "periodic":
            u = t - b[0]
            P = b[-1] - b[0]
            tt = b[0] + (u - P * ca.floor(u / P))
        which = masks(tt, b[:-1])
        base = sum(m * b[i] for i, m in enumerate(which))
        tau = tt - base
        c = [[sum(m * self.coefs[i, p, d] for i, m in enumerate(which)) for d in range(self.dim)]
             for p in range(self.degree + 1)]
        out = []
        for j in range(order + 1):
            if j > self.degree:
                out.append(ca.DM.zeros(self.dim, 1))
                continue
            comp = []
            for dd in range(self.dim):
                dcoef = [c[q + j][dd] * self._scale[j][q] for q in range(self.degree + 1 - j)]
                acc = dcoef[-1]
                for q in range(len(dcoef) - 2, -1, -1):
                    acc = acc * tau + dcoef[q]
                comp.append(acc)
            out.append(ca.vertcat(*comp))
        if self.outside == "hold":
            before, after = t < b[0], t >= b[-1]
            out = ([ca.if_else(before, ca.DM(self.start_value), ca.if_else(after, ca.DM(self.end_value), out[0]))]
                   + [ca.if_else(ca.logic_or(before, after), ca.DM.zeros(self.dim, 1), o) for o in out[1:]])
        return out


def masks(t, starts):
    """CasADi 0/1 indicators of the piece ``i`` with ``starts[i] <= t < starts[i+1]`` (first/last piece beyond).

    Exactly one is 1, so ``sum(mask_i * number_i)`` selects one piece's number
    without rounding: the same number NumPy's ``searchsorted`` picks.
    """
    n = len(starts)
    if n == 1:
        return [1]
    steps = [t >= starts[i] for i in range(1, n)]
    return [1 - steps[0]] + [steps[i - 1] - steps[i] for i in range(1, n - 1)] + [steps[-1]]


def interpolating_spline(times, points, degree, ends) -> Piecewise:
    """Interpolating spline of odd ``degree`` through ``points`` at ``times``, as a :class:`Piecewise`.

    ``ends``: ``"rest"`` (derivatives ``1 .. degree - 1`` zero at both ends;
    knots averaged from the data sites, de Boor's choice, so the collocation
    matrix is regular), ``"periodic"`` (``points[0] == points[-1]``, the
    spline closes with every derivative) or ``"natural"`` (derivatives ``2 ..
    (degree + 1) / 2`` zero at the ends: straight, unhurried ends; a regular
    path for planning, extended by its end polynomials).
    """
    from scipy.interpolate import make_interp_spline
    x, y, k = np.asarray(times, float), np.asarray(points, float), int(degree)
    zeros = np.zeros(y.shape[1])
    try:
        if ends == "periodic":
            spl = make_interp_spline(x, y, k=k, bc_type="periodic")
        elif ends == "rest":
            sites = np.r_[[x[0]] * k, x[1:-1], [x[-1]] * k]
            n_coef = sites.size
            inner = [float(np.mean(sites[j:j + k])) for j in range(1, n_coef - k)]
            knots = np.r_[[x[0]] * (k + 1), inner, [x[-1]] * (k + 1)]
            bc = [(j, zeros) for j in range(1, k)]
            spl = make_interp_spline(x, y, k=k, t=knots, bc_type=(bc, bc))
        else:
            bc = [(j, zeros) for j in range(2, (k + 1) // 2 + 1)]
            spl = make_interp_spline(x, y, k=k, bc_type=(bc, bc))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ParameterError(f"reference.points: cannot interpolate these points with a spline of degree {k} "
                             f"({exc})") from None
    breaks = np.unique(spl.t[(spl.t >= x[0]) & (spl.t <= x[-1])])
    fact = _factorials(k)
    coefs = np.stack([spl(breaks[:-1], nu=p) / fact[p] for p in range(k + 1)], axis=1)
    if not np.all(np.isfinite(coefs)):
        raise ParameterError(f"reference.points: the spline of degree {k} through these points is not finite")
    return Piecewise(breaks, coefs, {"rest": "hold", "periodic": "periodic", "natural": "extend"}[ends])


def smoothstep(q):
    """``sigma(x)`` of degree ``2 q + 1``: ``0 -> 1`` on ``[0, 1]`` with derivatives ``1..q`` zero at both ends."""
    from numpy.polynomial import Polynomial as Poly
    one_minus = Poly([1.0, -1.0])
    sigma = sum(math.comb(q + j, j) * one_minus**j for j in range(q + 1)) * Poly([0.0, 1.0]) ** (q + 1)
    return sigma


def compose_jets(gamma, s):
    """Jet of ``y(t) = gamma(s(t))`` (Faa di Bruno, by truncated Taylor series).

    ``gamma[m]``: ``gamma^(m)`` at ``s(t)``, ``s[j]``: ``s^(j)(t)``, ``j, m = 0..n``;
    works on NumPy arrays (``gamma[m]`` ``(N, dim)``, ``s[j]`` ``(N, 1)``) and on CasADi expressions.
    """
    n = len(s) - 1
    a = [0.0] + [s[j] / math.factorial(j) for j in range(1, n + 1)]  # Taylor coefficients of s(t + h) - s(t)
    y = [gamma[0]] + [0.0] * n
    power = [1.0] + [0.0] * n  # (s(t + h) - s(t))^m, truncated at h^n
    for m in range(1, n + 1):
        power = [0.0] * m + [sum(power[i] * a[j - i] for i in range(m - 1, j)) for j in range(m, n + 1)]
        for j in range(m, n + 1):
            y[j] = y[j] + gamma[m] * (power[j] / math.factorial(m))
    return [y[j] * math.factorial(j) for j in range(n + 1)]


def ramp_timing(length, first, last, q) -> Piecewise:
    """``s(t)``: from rest up to ``s' = 1`` over ``first`` s, cruise, down to rest over ``last`` s; ``s(end) = length``.

    The ramps are the integral of a smoothstep of ``q`` zero end derivatives
    (``s`` is ``C^(q+1)``); each covers half its segment: ``first / 2`` and ``last / 2``.
    """
    sigma = smoothstep(q)
    big = sigma.integ()  # int_0^x sigma, = 1/2 at x = 1
    deg = big.degree()
    up = np.zeros(deg + 1)
    up[:deg + 1] = [big.coef[p] * first ** (1 - p) for p in range(deg + 1)]
    cruise = length - 0.5 * (first + last)
    down = np.zeros(deg + 1)
    # s = length - last/2 + tau - last * big(tau / last), tau = t - t_down (sigma(1 - x) = 1 - sigma(x))
    down[:deg + 1] = [-big.coef[p] * last ** (1 - p) for p in range(deg + 1)]
    down[0] += length - 0.5 * last
    down[1] += 1.0
    breaks, coefs = [0.0, first], [up]
    if cruise > 1e-12 * length:
        line = np.zeros(deg + 1)
        line[0], line[1] = 0.5 * first, 1.0
        breaks.append(first + cruise)
        coefs.append(line)
    breaks.append(breaks[-1] + last)
    coefs.append(down)
    return Piecewise(breaks, np.array(coefs)[:, :, None], "hold")
