"""Piecewise polynomials for the reference types: one Horner expression per piece, splines, time scalings.

:class:`Piecewise` writes its jet once, :func:`horner_jet` on the numbers of the piece that holds
the time (its start and coefficients), as a named CasADi function; its NumPy evaluation and its
CasADi expression both run that function (:class:`~flatdesign.simulation.references.evaluation.Pieces`),
so they agree to the bit, at the breaks too (both take the piece that starts there).
:func:`interpolating_spline` builds one from data (SciPy's B-spline interpolation, then
converted); :func:`ramp_timing` is a time scaling from rest to a cruise and back;
:func:`compose_jets` is Faa di Bruno's formula for ``gamma(s(t))`` on jets, in NumPy or CasADi.
:class:`PiecewiseReference` is the base of the types made of them.

Examples
--------
>>> pp = Piecewise([0.0, 1.0, 3.0], [[[0.0], [1.0]], [[1.0], [0.5]]], "hold")   # y = t, then 1 + (t - 1) / 2
>>> pp.jet(np.array([0.5, 2.0, 5.0]), 1)[:, :, 0].tolist()
[[0.5, 1.0], [1.5, 0.5], [2.0, 0.0]]
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np
from numpy.polynomial import Polynomial as Poly

from flatdesign.errors import ParameterError
from flatdesign.simulation.references.base import Reference
from flatdesign.simulation.references.evaluation import Pieces, periodic_clock

__all__ = ["Piecewise", "PiecewiseReference", "PiecewisePath", "horner_jet", "interpolating_spline", "smoothstep",
           "compose_jets", "ramp_timing"]


def _factorials(k):
    return [float(math.factorial(j)) for j in range(k + 1)]


def horner_jet(tau, c, order, scale):
    """``[y^(j)(tau) for j = 0..order]`` of ``y = sum_p c[p] tau^p`` (``c[p]`` a list over the components), by Horner.

    ``scale[j][q] = (q + j)! / q!``, the coefficient of ``tau^q`` in the ``j``-th derivative;
    each derivative a CasADi column.
    """
    degree, dim = len(c) - 1, len(c[0])
    out = []
    for j in range(order + 1):
        if j > degree:
            out.append(ca.DM.zeros(dim, 1))
            continue
        comp = []
        for dd in range(dim):
            dcoef = [c[q + j][dd] * scale[j][q] for q in range(degree + 1 - j)]
            acc = dcoef[-1]
            for q in range(len(dcoef) - 2, -1, -1):
                acc = acc * tau + dcoef[q]
            comp.append(acc)
        out.append(ca.vertcat(*comp))
    return out


class Piecewise:
    """A piecewise polynomial ``y(t)``: on ``[b_i, b_{i+1})``, ``sum_p c[i, p] (t - b_i)^p``.

    ``outside``: ``"hold"`` (before ``b_0`` and from ``b_n`` on, the end value
    with zero derivatives), ``"extend"`` (the end polynomials go on) or
    ``"periodic"`` (period ``b_n - b_0``). ``name`` names its CasADi functions.
    :meth:`jet` (NumPy) and :meth:`source` (its CasADi form) run one expression.
    """

    def __init__(self, breaks, coefs, outside, name="piecewise"):
        self.breaks = np.asarray(breaks, dtype=float)
        self.coefs = np.asarray(coefs, dtype=float)  # (n, k + 1, dim), ascending powers
        self.outside = outside
        self.name = name
        self.pieces, k1, self.dim = self.coefs.shape
        self.degree = k1 - 1
        # derivative j: coefficient q is c[q + j] (q + j)! / q!
        fact = _factorials(self.degree)
        self._scale = [np.array([fact[q + j] / fact[q] for q in range(k1 - j)]) for j in range(k1)]
        # each piece's numbers: its start, then its coefficients power-major
        self._rows = np.hstack([self.breaks[:-1, None], self.coefs.reshape(self.pieces, -1)])
        self._sources = {}
        #: The value before the first break (the first piece's constant term).
        self.start_value = self.coefs[0, 0].copy()

    @functools.cached_property
    def end_value(self) -> np.ndarray:
        """The value at the last break: the last piece's polynomial there, by the one expression."""
        return self._build(0, hold=False).numpy(self.breaks[-1:])[0]

    def __getstate__(self):  # the built sources are a cache: rebuilt where the piecewise is unpickled
        return dict(self.__dict__, _sources={})

    def _build(self, order, hold):
        b, dim = self.breaks, self.dim

        def jet(t, row):
            c = [[row[1 + p * dim + d] for d in range(dim)] for p in range(self.degree + 1)]
            out = horner_jet(t - row[0], c, order, self._scale)
            if hold:
                before, after = t < b[0], t >= b[-1]
                out = ([ca.if_else(before, ca.DM(self.start_value), ca.if_else(after, ca.DM(self.end_value), out[0]))]
                       + [ca.if_else(ca.logic_or(before, after), ca.DM.zeros(dim, 1), o) for o in out[1:]])
            return ca.vertcat(*out)
        clock = periodic_clock(b[0], b[-1] - b[0]) if self.outside == "periodic" else None
        return Pieces(self.name, b[:-1], self._rows, jet, clock)

    def source(self, order):
        """The jet up to ``order`` as one source: ``numpy(t) -> (N, (order + 1) dim)`` and ``casadi(t)``."""
        if order not in self._sources:
            self._sources[order] = self._build(order, hold=self.outside == "hold")
        return self._sources[order]

    def jet(self, t, order):
        """``y^(j)(t_i)``, ``j = 0..order``: ``(N, order + 1, dim)``."""
        t = np.asarray(t, dtype=float).reshape(-1)
        return self.source(order).numpy(t).reshape(t.size, order + 1, self.dim)


class PiecewiseReference(Reference):
    """Shared evaluation of the piecewise types: their ``_piecewise`` is a :class:`Piecewise`."""

    def _pieces(self) -> Piecewise:
        return self.__dict__["_piecewise"]

    @property
    def dimension(self):
        return self._pieces().dim

    def jet_source(self, order):
        return self._pieces().source(order)


class PiecewisePath(PiecewiseReference):
    """A :class:`Piecewise` as a reference (the geometric paths that planning retimes)."""

    def __init__(self, pieces):
        self.__dict__["_piecewise"] = pieces

    @property
    def smoothness(self):
        return self._pieces().degree - 1


def interpolating_spline(times, points, degree, ends, name="spline") -> Piecewise:
    """Interpolating spline of odd ``degree`` through ``points`` at ``times``, as a :class:`Piecewise`.

    ``ends``: ``"rest"`` (derivatives ``1 .. degree - 1`` zero at both ends;
    knots averaged from the data sites, de Boor's choice, so the collocation
    matrix is regular), ``"periodic"`` (``points[0] == points[-1]``, the
    spline closes with every derivative) or ``"natural"`` (derivatives ``2 ..
    (degree + 1) / 2`` zero at the ends: straight, unhurried ends; a regular
    path for planning, extended by its end polynomials).
    """
    from scipy.interpolate import make_interp_spline  # SciPy: only when a spline is fitted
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
    return Piecewise(breaks, coefs, {"rest": "hold", "periodic": "periodic", "natural": "extend"}[ends], name)


def smoothstep(q):
    """``sigma(x)`` of degree ``2 q + 1``: ``0 -> 1`` on ``[0, 1]`` with derivatives ``1..q`` zero at both ends."""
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


def ramp_timing(length, first, last, q, name="timing") -> Piecewise:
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
    return Piecewise(breaks, np.array(coefs)[:, :, None], "hold", name)
