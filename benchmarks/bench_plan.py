"""``flatdesign plan`` vs python-control's ``flatsys.point_to_point`` on a rest-to-rest task with input constraints.

Task (both solvers): the kinematic DDWMR of the ``default`` design (r = 0.033 m,
d = 0.16 m, w_max = 6.67 rad/s) from rest at (0, 0) heading 0 to rest at (L, 0)
heading 0, L = 2 m, each wheel speed within 0.8 w_max (``plan``'s margin 0.2;
the same cap is ``point_to_point``'s input constraint). The least time.

* candidate: :func:`flatdesign.simulation.planning.plan` on a ``rest_to_rest``
  reference from (0, 0) to (L, 0), default settings (one IPOPT solve, re-solved
  while the fine grid finds an excess between collocation points);
* baseline, what a python-control user writes: the DDWMR as a
  ``control.flatsys.FlatSystem`` (flat output the axle midpoint, inputs the
  wheel speeds, the article's zero-speed convention in the reverse map),
  ``point_to_point`` with a ``PolyFamily(12, T)`` basis, 50 time points, the
  wheel limits as a ``LinearConstraint`` on the inputs (SciPy SLSQP, its
  default), and a bisection on the final time (``point_to_point`` fixes it)
  from ``[L / V, 3 L / V]`` (``V`` the capped rim speed) to 0.1 %: a time is
  feasible when SLSQP succeeds and the constraints hold at the time points.

Both check their constraints at points only; the peak wheel speed of each
result is then measured on a 2001-point grid. CPU seconds (the machine may
be busy), medians of interleaved repeats.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
import warnings

import numpy as np
from _harness import report

from flatdesign.simulation.design import load_design
from flatdesign.simulation.planning import plan
from flatdesign.simulation.references import RestToRest

L = 2.0
MARGIN = 0.2
TIMEPTS = 50
POLY_SIZE = 12
BISECTION_RTOL = 1e-3
REPEAT = 3


def candidate(design, intervals=None):
    start = time.process_time()
    res = plan(design, margin=MARGIN) if intervals is None else plan(design, margin=MARGIN, intervals=intervals)
    return res, time.process_time() - start


def ddwmr_flat_system(r, d):
    import control.flatsys as fs

    def forward(x, u, params=None):
        v, om = r * (u[0] + u[1]) / 2, r * (u[0] - u[1]) / d
        c, s = np.cos(x[2]), np.sin(x[2])
        return [np.array([x[0], v * c, -v * om * s]), np.array([x[1], v * s, v * om * c])]

    def reverse(z, params=None):
        th = np.arctan2(z[1][1], z[0][1])
        v = z[0][1] * np.cos(th) + z[1][1] * np.sin(th)
        v2 = z[0][1] ** 2 + z[1][1] ** 2
        om = (z[0][1] * z[1][2] - z[1][1] * z[0][2]) / v2 if v2 > 1e-24 else 0.0  # the article's T(0, a) = 0
        return np.array([z[0][0], z[1][0], th]), np.array([(v + d * om / 2) / r, (v - d * om / 2) / r])

    return fs.FlatSystem(forward, reverse, inputs=2, states=3)


def p2p_feasible(system, T, cap):
    import control.flatsys as fs
    from scipy.optimize import LinearConstraint
    timepts = np.linspace(0.0, T, TIMEPTS)
    A = np.array([[0, 0, 0, 1, 0], [0, 0, 0, 0, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # it warns when SLSQP fails: that is the answer we read
        traj = fs.point_to_point(system, timepts, np.zeros(3), np.zeros(2), np.array([L, 0.0, 0.0]), np.zeros(2),
                                 basis=fs.PolyFamily(POLY_SIZE, T),
                                 trajectory_constraints=[(LinearConstraint, A, [-cap, -cap], [cap, cap])])
    _, u = traj.eval(timepts)
    ok = bool(traj.success) and bool(np.all(np.abs(u[:, 1:-1]) <= cap * (1 + 1e-6)))
    return ok, traj


def baseline(r, d, w_max):
    cap = (1 - MARGIN) * w_max
    system = ddwmr_flat_system(r, d)
    start = time.process_time()
    lo, hi = L / (r * cap), 3 * L / (r * cap)
    solves = 1
    ok, traj = p2p_feasible(system, hi, cap)
    assert ok, "the bisection's upper end must be feasible"
    best = traj
    while hi - lo > BISECTION_RTOL * hi:
        mid = 0.5 * (lo + hi)
        ok, traj = p2p_feasible(system, mid, cap)
        solves += 1
        if ok:
            hi, best = mid, traj
        else:
            lo = mid
    cpu = time.process_time() - start
    _, u = best.eval(np.linspace(0.0, hi, 2001))
    return hi, cpu, solves, float(np.max(np.abs(u)) / w_max)


def main():
    base = load_design("rest_to_rest")
    design = dataclasses.replace(base, reference=RestToRest(start=(0.0, 0.0), goal=(L, 0.0), move_time=20.0),
                                 initial=base.initial.replace(pose=(0.0, 0.0, 0.0)))
    r, d, w_max = design.plant.wheel_radius, design.plant.track_width, design.plant.wheel_speed_max
    ours, theirs = [], []
    for _ in range(REPEAT):  # interleaved
        ours.append(candidate(design))
        theirs.append(baseline(r, d, w_max))
    res = ours[-1][0]
    T_p2p, _, solves, peak_p2p = theirs[-1]
    cpu_ours = statistics.median(c for _, c in ours)
    cpu_p2p = statistics.median(c for _, c, _, _ in theirs)
    infimum = L / (r * (1 - MARGIN) * w_max)
    finer = {n: candidate(design, n) for n in (48, 96)}
    report("plan", {
        "task": f"DDWMR rest to rest over {L} m, |w| <= {1 - MARGIN} w_max",
        "bang-bang infimum L / V (s)": round(infimum, 4),
        "plan: time (s)": round(res.total_time_s, 4),
        "plan: peak |w| / w_max on a fine grid": round(res.peak_fraction, 6),
        "plan: CPU s (whole call, median)": round(cpu_ours, 3),
        "plan: IPOPT CPU s": round(res.solve_time_s, 3),
        "plan: IPOPT iterations": res.iterations,
        "point_to_point: time (s)": round(T_p2p, 4),
        "point_to_point: peak |w| / w_max on a fine grid": round(peak_p2p, 6),
        "point_to_point: CPU s (bisection, median)": round(cpu_p2p, 2),
        "point_to_point: solves per bisection": solves,
        **{f"plan --intervals {n}: time (s), CPU s": (round(res_n.total_time_s, 4), round(cpu_n, 3))
           for n, (res_n, cpu_n) in finer.items()},
        "CPU ratio point_to_point / plan": round(cpu_p2p / cpu_ours, 1),
        "time ratio plan / point_to_point": round(res.total_time_s / T_p2p, 4),
    })


if __name__ == "__main__":
    main()
