"""Exact certification of one outer loop vs a dense frequency-grid check.

Target: certifying one G of order <= 6 takes < 100 ms. The baseline is what a
grid check costs: a 10^5-point ``control.frequency_response`` plus pole
roots. The grid check can miss narrow violations (see the notch case, whose
violation band is ~0.009 rad/s wide at 100 rad/s); the exact check cannot.
"""

from __future__ import annotations

import sys
from pathlib import Path

import control
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _harness import compare, report  # noqa: E402

from flatdesign.control.certification import certify  # noqa: E402
from flatdesign.control.outer_loop import (make_outer_loop, pd_from_natural_frequency,  # noqa: E402
                                   pid_from_natural_frequency)

TARGET_S = 0.100
GRID = np.geomspace(1e-3, 1e4, 100_000)


def cases():
    w0, zc = 100.0, 2e-5
    D = np.array([1.0, 2.0, 1.0])
    C = np.polymul([1.0, 2 * zc * w0, w0**2], [1.0, 2.0, 4.0])
    notch = make_outer_loop(np.polysub(np.polymul([1.0, 0.0, 0.0], D), C), D)
    den6 = np.poly([-0.5, -1.5, -2.5, -3.5, -4.5, -5.5])
    order6 = make_outer_loop(-30.0 * np.poly([-1, -2, -3, -4, -5, -6, -7]), den6)
    return {
        "pd": pd_from_natural_frequency(2.0, 0.7),
        "pid": pid_from_natural_frequency(2.0, 0.7),
        "notch": notch,
        "order6": order6,
    }


def grid_check(G):
    resp = control.frequency_response(G, GRID)
    margin = np.abs(resp.complex + GRID**2)
    num, den = G.num[0][0], G.den[0][0]
    poles = np.roots(np.polysub(np.polymul([1.0, 0.0, 0.0], den), num))
    return bool(np.all(poles.real < 0)), bool(margin.min() > 1.0), float(margin.min())


def main():
    figures = {}
    worst = 0.0
    for name, G in cases().items():
        cand, base = compare(lambda: certify(G), lambda: grid_check(G), repeat=9)
        cert, grid = certify(G), grid_check(G)
        worst = max(worst, cand)
        figures[f"{name}_exact_ms"] = round(cand * 1e3, 3)
        figures[f"{name}_grid1e5_ms"] = round(base * 1e3, 3)
        figures[f"{name}_ratio_exact_over_grid"] = round(cand / base, 3)
        figures[f"{name}_verdict_exact_vs_grid"] = (
            f"c2 exact={cert.criterion2} (min {cert.criterion2_min:.6g}) "
            f"grid={grid[1]} (min {grid[2]:.6g})")
    figures["worst_exact_ms"] = round(worst * 1e3, 3)
    figures["target_ms"] = TARGET_S * 1e3
    figures["meets_target"] = worst < TARGET_S
    report("certify", figures)
    return 0 if worst < TARGET_S else 1


if __name__ == "__main__":
    sys.exit(main())
