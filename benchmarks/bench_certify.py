"""Exact certification of one outer loop vs a dense frequency-grid check.

Target: certifying one G of order <= 6 takes < 100 ms (CPU time, medians of
interleaved runs: the machine is shared). The baseline is what a
grid check costs: a 10^5-point ``control.frequency_response`` plus pole
roots. The grid check can miss narrow violations (see the notch case, whose
violation band is ~0.009 rad/s wide at 100 rad/s); the exact check cannot.

Cases cover relative degrees r = 2, 3 and 4 (Criterion 2 is
``|(iw)^r - G(iw)| > 1``), the degree cap (``MAX_DEGREE`` = 20, reported,
not part of the target) and the sampled certificate at Ts = 0.01 s
(``certify_sampled``, whose baseline is a 10^4-point grid on the unit circle
plus the eigenvalues of the sampled loop).
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path

import control
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import report  # noqa: E402

from flatdesign.control.certification import certify, certify_sampled  # noqa: E402
from flatdesign.control.outer_loop import (  # noqa: E402
    MAX_DEGREE,
    make_outer_loop,
    pd_from_natural_frequency,
    pid_from_natural_frequency,
    pole_placement_loop,
    sampled_error_matrix,
)

TARGET_S = 0.100
GRID = np.geomspace(1e-3, 1e4, 100_000)
TS = 0.01
CIRCLE = np.exp(1j * np.linspace(0.0, math.pi, 10_000))


def cases():
    """``name -> (G, order)``; every case of order <= 6 counts for the target."""
    w0, zc = 100.0, 2e-5
    D = np.array([1.0, 2.0, 1.0])
    C = np.polymul([1.0, 2 * zc * w0, w0**2], [1.0, 2.0, 4.0])
    notch = make_outer_loop(np.polysub(np.polymul([1.0, 0.0, 0.0], D), C), D)
    den6 = np.poly([-0.5, -1.5, -2.5, -3.5, -4.5, -5.5])
    order6 = make_outer_loop(-30.0 * np.poly([-1, -2, -3, -4, -5, -6, -7]), den6)
    lead3 = make_outer_loop(np.polymul(pole_placement_loop(3, 2.0).num[0][0], [1.0, 10.0]), [1.0, 15.0],
                            order=3)
    rng = np.random.default_rng(0)
    deg20 = make_outer_loop(-3.0 * np.poly(-rng.uniform(0.1, 10.0, MAX_DEGREE)),
                            np.poly(-rng.uniform(0.1, 10.0, MAX_DEGREE)), order=4)
    return {
        "pd": (pd_from_natural_frequency(2.0, 0.7), 2),
        "pid": (pid_from_natural_frequency(2.0, 0.7), 2),
        "notch": (notch, 2),
        "order6": (order6, 2),
        "r3_poles": (pole_placement_loop(3, 2.0), 3),
        "r3_lead": (lead3, 3),
        "r4_poles_integral": (pole_placement_loop(4, 1.5, integral=True), 4),
        "degree20_r4": (deg20, 4),
    }


def grid_check(G, order):
    resp = control.frequency_response(G, GRID)
    margin = np.abs((1j * GRID) ** order - resp.complex)
    num, den = G.num[0][0], G.den[0][0]
    poles = np.roots(np.polysub(np.polymul(np.append(1.0, np.zeros(order)), den), num))
    return bool(np.all(poles.real < 0)), bool(margin.min() > 1.0), float(margin.min())


def sampled_grid_check(G, order):
    M = sampled_error_matrix(G, TS, "zoh", order)
    n = M.shape[0]
    B = np.zeros((n, 1))
    B[:order, 0] = [TS ** (order - i) / math.factorial(order - i) for i in range(order)]
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    W = control.ss(M, B, C, np.zeros((1, 1)), TS)
    inverse = np.abs(1.0 / W(CIRCLE).ravel())
    return bool(max(abs(np.linalg.eigvals(M))) < 1), bool(inverse.min() > 1.0), float(inverse.min())


def compare(candidate, baseline, repeat=9):
    """Interleaved medians of CPU seconds per call (the machine is shared and busy, so CPU time, not wall)."""
    cand, base = [], []
    for _ in range(repeat):
        for func, sink in ((candidate, cand), (baseline, base)):
            start = time.process_time()
            func()
            sink.append(time.process_time() - start)
    return statistics.median(cand), statistics.median(base)


def main():
    figures = {}
    worst = 0.0
    for name, (G, order) in cases().items():
        cand, base = compare(lambda G=G, order=order: certify(G, order), lambda G=G, order=order: grid_check(G, order))
        cert, grid = certify(G, order), grid_check(G, order)
        degree = max(len(G.num[0][0]), len(G.den[0][0])) - 1
        if degree <= 6:
            worst = max(worst, cand)
        figures[f"{name}_exact_ms"] = round(cand * 1e3, 3)
        figures[f"{name}_grid1e5_ms"] = round(base * 1e3, 3)
        figures[f"{name}_ratio_exact_over_grid"] = round(cand / base, 3)
        figures[f"{name}_verdict_exact_vs_grid"] = (
            f"r={order} c2 exact={cert.criterion2} (min {cert.criterion2_min:.6g}) "
            f"grid={grid[1]} (min {grid[2]:.6g})")
    for name in ("pid", "r3_poles", "r4_poles_integral", "degree20_r4"):
        G, order = cases()[name]
        cand, base = compare(lambda G=G, order=order: certify_sampled(G, TS, "zoh", order),
                             lambda G=G, order=order: sampled_grid_check(G, order), repeat=5)
        cert, grid = certify_sampled(G, TS, "zoh", order), sampled_grid_check(G, order)
        figures[f"sampled_{name}_exact_ms"] = round(cand * 1e3, 3)
        figures[f"sampled_{name}_grid1e4_ms"] = round(base * 1e3, 3)
        figures[f"sampled_{name}_verdict_exact_vs_grid"] = (
            f"c2 exact={cert.criterion2} (min {cert.criterion2_min:.6g}) grid={grid[1]} (min {grid[2]:.6g})")
    figures["worst_exact_ms_degree_le_6"] = round(worst * 1e3, 3)
    figures["target_ms"] = TARGET_S * 1e3
    figures["meets_target"] = worst < TARGET_S
    report("certify", figures)
    return 0 if worst < TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
