"""Monte Carlo kernel: compiled closed loop vs a plain SciPy ``solve_ivp`` loop.

Both simulate the same closed loop for 200 s at 100 Hz (default design, a
mismatched plant, noise and disturbance from the sweep's run 0): the CasADi
controller step between samples, model B integrated over each sample with
the wheels held. The baseline calls ``solve_ivp`` (RK45, rtol 1e-8) once per
sample interval; the candidate is one call of the compiled kernel (RK4, 4
substeps). Per-run times are medians, interleaved in the same process; the
baseline runs on a few runs only. Then a full 1000-run sweep is timed on all
cores.
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from _harness import compare, report
from flatdesign.control import inner_loop
from flatdesign.simulation import monte_carlo as mc
from flatdesign.simulation.design import load_design

DURATION = 200.0
RUNS = 1000


def baseline_run(design, sample, spec):
    """SciPy loop: controller step (CasADi) then solve_ivp on model B over [t_k, t_k+1]."""
    d = mc.run_design(design, sample, spec)
    config = d.controller_config()
    step = config.step_function
    f = inner_loop.model_b_function()
    t = d.sample_times()
    ref = d.reference.evaluate(t)
    noise = d.noise.samples(t.size)
    dist = d.disturbance.samples(t, config.sample_time)
    plant = np.array(sample.plant)
    state = config.initial_state(d.initial.speed)
    x = np.array(sample.pose0, dtype=float)
    poses = np.empty((t.size, 3))
    Ts = config.sample_time
    for k in range(t.size):
        poses[k] = x
        state_next, wheels, _, _, _ = step(state, x + noise[k], ref[k], dist[k])
        state = np.array(state_next).reshape(-1)
        w = np.array(wheels).reshape(-1)
        sol = solve_ivp(lambda _t, y: np.array(f(y, w, plant)).reshape(-1), (0.0, Ts), x,
                        rtol=1e-8, atol=1e-10)
        x = sol.y[:, -1]
    return poses


def main():
    design = dataclasses.replace(load_design("default"), duration=DURATION)
    spec = mc.SweepSpec()
    runner = mc._Runner(design, spec, 4)
    sample = mc.sample_run(design, 0, 0, spec)
    d = mc.run_design(design, sample, spec)
    noise, dist = d.noise.samples(runner.t.size), d.disturbance.samples(runner.t, 0.01)

    def candidate():
        runner.kernel.run(runner.ref, sample.pose0, sample.plant, d.initial.speed, noise, dist)

    kernel_only = statistics.median(
        [_timed(candidate) for _ in range(21)])
    full_run = statistics.median([_timed(lambda: runner.run(0, 0)) for _ in range(21)])
    cand, base = compare(lambda: runner.run(0, 0), lambda: baseline_run(design, sample, spec), repeat=3)
    poses_fast = runner.kernel.run(runner.ref, sample.pose0, sample.plant, d.initial.speed, noise, dist).poses
    poses_base = baseline_run(design, sample, spec)
    walls = []
    for _ in range(2):
        res = mc.sweep(design, runs=RUNS, seed=0, spec=spec, progress=False)
        walls.append(res.wall_time_s)
    report("bench_sweep", {
        "duration_s_per_run": DURATION,
        "samples_per_run": int(runner.t.size),
        "kernel_call_ms_per_run": round(kernel_only * 1e3, 3),
        "kernel_run_with_noise_and_metrics_ms": round(full_run * 1e3, 3),
        "baseline_solve_ivp_s_per_run": round(base, 3),
        "speedup_per_run_kernel_plus_metrics_vs_solve_ivp": round(base / cand, 1),
        "speedup_per_run_kernel_call_vs_solve_ivp": round(base / kernel_only, 1),
        "baseline_vs_kernel_max_pose_diff_m": float(np.max(np.abs(poses_fast[:-1] - poses_base))),
        "sweep_1000_runs_wall_s": [round(w, 2) for w in walls],
        "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    })


def _timed(func):
    start = time.perf_counter()
    func()
    return time.perf_counter() - start


if __name__ == "__main__":
    main()
