"""Monte Carlo sweep at the cost limit: the whole CLI process against a plain SciPy loop, and the kernel
against the cost of its own arithmetic.

Part 1, CPU per run, side by side in one run of this script (CPU seconds: the machine is shared):

* candidate: the whole ``flatdesign sweep --runs N --duration 200 --json`` process (start-up, derivation,
  kernel from the compile cache, N runs on every core, statistics), CPU of the child
  (``resource.getrusage(RUSAGE_CHILDREN)``), divided by N;
* baseline: what a user writes for the same closed loop: ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-6,
  max_step 0.1) over 200 s of the continuous loop (the design's PID outer loop, rho, wheel saturation by
  common scaling, the plant with the run's mismatched r and d, from the run's initial pose), written out in
  plain Python (the cheapest form of that loop). Two ways to handle saturation are timed: the speed
  state's rate scaled by the saturation factor (cheapest; the headline baseline) and the speed state
  following the saturated wheels with the sample time as time constant (stiffer, more steps).

Part 2, the kernel against its own arithmetic: the floating-point operations and sin/cos calls of one
sample are counted (the CasADi instructions of the compiled step, plus the batch loop's noise draws and
metrics), the same numbers of the same operations, in the kernel's own form (vector operations on its
lanes, its fmin/fmax and normal variates, libm's sin/cos lane by lane), are generated as straight-line C
over 8 independent chains, compiled with the kernel's flags, and timed alone over the same number of
samples. Ratio = kernel time per run-sample / that time per run-sample.

The candidate is also timed at 10^3 runs (start-up weighs ten times more) and, once, at
``BENCH_SWEEP_LARGE_RUNS`` (10^5) runs.
"""

from __future__ import annotations

import collections
import math
import os
import random
import resource
import statistics
import subprocess
import sys
import time

import numpy as np
from _harness import report
from scipy.integrate import solve_ivp

from flatdesign.simulation import fast_kernel as fk
from flatdesign.simulation import sweeps as mc
from flatdesign.simulation.design import load_design
from flatdesign.simulation.lane_codegen import operations
from flatdesign.simulation.sweeps import sampling

DURATION = 200.0
RUNS = int(os.environ.get("BENCH_SWEEP_RUNS", "10000"))
#: A larger sweep, once: its start-up (imports, design, kernel from the cache) weighs ten times less.
LARGE_RUNS = int(os.environ.get("BENCH_SWEEP_LARGE_RUNS", "100000"))
BASELINE_RUNS = 4
REPEAT = 2


# --------------------------------------------------------------------------- part 1: the SciPy loop

def scipy_loop(design, sample, duration=DURATION, saturation="scaled", signals=None):
    """The closed loop as a user writes it for solve_ivp: state (x, y, theta, u, integral of e_x, e_y).

    ``signals = (noise, disturbance)``, arrays per sample, adds the run's measurement noise to the pose the
    controller sees and its disturbance to the command, each held over its sample as in the sweep.
    """
    c, ref, plant = design.controller, design.reference, design.plant
    kp, ki, kd = c.kp, c.ki, c.kd
    r_m, d_m, wmax = plant.wheel_radius, plant.track_width, plant.wheel_speed_max
    r_p, d_p = sample.plant["wheel_radius"], sample.plant["track_width"]
    R, V, (cx, cy) = ref.radius, ref.speed, ref.center
    W, u_min, Ts = V / R, c.guard_floor, c.sample_time

    noise, dist = signals if signals is not None else (None, None)

    def rhs(t, z):
        px, py, th, u, ix, iy = z
        qx, qy, qt = px, py, th  # what the controller measures
        nx = ny = 0.0
        if noise is not None:
            k = min(int(t / Ts), len(noise) - 1)
            qx, qy, qt = px + noise[k][0], py + noise[k][1], th + noise[k][2]
            nx, ny = dist[k][0], dist[k][1]
        cw, sw = math.cos(W * t), math.sin(W * t)
        ex, ey = qx - (cx + R * cw), qy - (cy + R * sw)
        ct, st = math.cos(qt), math.sin(qt)
        vx = -V * W * cw - kp * ex - kd * (u * ct + V * sw) - ki * ix + nx
        vy = -V * W * sw - kp * ey - kd * (u * st - V * cw) - ki * iy + ny
        ug = u if abs(u) >= u_min else math.copysign(u_min, u if u else 1.0)
        at, om = vx * ct + vy * st, (vy * ct - vx * st) / ug
        wr, wl = (u + om * d_m / 2) / r_m, (u - om * d_m / 2) / r_m
        peak = max(abs(wr), abs(wl))
        dix, diy = ex, ey
        if peak > wmax:  # common scaling keeps the curvature; the integrators stop
            wr, wl = wr * wmax / peak, wl * wmax / peak
            dix = diy = 0.0
            at = at * wmax / peak if saturation == "scaled" else (r_m * (wr + wl) / 2 - u) / Ts
        v, w = r_p * (wr + wl) / 2, r_p * (wr - wl) / d_p
        if noise is not None:  # the plant moves along its true heading
            ct, st = math.cos(th), math.sin(th)
        return [v * ct, v * st, w, at, dix, diy]
    z0 = [*sample.initial_state, design.initial.speed, 0.0, 0.0]
    return solve_ivp(rhs, (0.0, duration), z0, method="RK45", rtol=1e-6, max_step=0.1)


def _children_cpu():
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def cli_cpu_per_run(runs):
    cmd = [sys.executable, "-m", "flatdesign", "sweep", "--runs", str(runs), "--duration", str(DURATION), "--json"]
    before, start = _children_cpu(), time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return (_children_cpu() - before) / runs, time.perf_counter() - start


def baseline_cpu_per_run(design, spec, saturation, with_signals=False, runs=BASELINE_RUNS):
    out = []
    for k in range(runs):
        sample = mc.sample_run(design, 0, k, spec)
        signals = None
        if with_signals:  # the run's own noise and disturbance, as the sweep draws them
            d = mc.run_design(design, sample, spec)
            t = d.sample_times()
            signals = (d.noise.samples(t.size).tolist(), d.disturbance.samples(t, d.controller.sample_time).tolist())
        start = time.process_time()
        sol = scipy_loop(design, sample, saturation=saturation, signals=signals)
        out.append((time.process_time() - start, sol))
    return statistics.median(c for c, _ in out), out


def agreement(design, spec, solutions):
    """max |e| of the SciPy loop against the sweep's record of the same run (the same closed loop?)."""
    res = mc.sweep(design, runs=BASELINE_RUNS, seed=0, spec=spec, progress=False)
    worst = 0.0
    for (_, sol), rec in zip(solutions, res.records):
        jet = design.reference.jet(sol.t, 0)[:, 0, :]
        e = np.hypot(sol.y[0] - jet[:, 0], sol.y[1] - jet[:, 1])
        worst = max(worst, abs(e.max() - rec["max_error_m"]) / rec["max_error_m"])
    return worst


# --------------------------------------------------------------------------- part 2: arithmetic alone

_ARITH_OPS = {"OP_ADD": "add", "OP_SUB": "add", "OP_TWICE": "add", "OP_NEG": "add", "OP_MUL": "mul", "OP_SQ": "mul",
              "OP_DIV": "div"}


def count_operations(config, design) -> dict:
    """Floating-point operations and libm calls of one kernel sample (step + batch loop)."""
    f = fk.closed_loop_step_function(config)  # the sweep's own: the plant's exact flow
    counts = collections.Counter(operations(f))
    ops = collections.Counter()
    for op, n in counts.items():
        if op in _ARITH_OPS:
            ops[_ARITH_OPS[op]] += n
        elif op in ("OP_LT", "OP_LE", "OP_EQ", "OP_NE", "OP_NOT", "OP_AND", "OP_OR", "OP_IF_ELSE_ZERO", "OP_FABS"):
            ops["compare/select"] += n
        elif op in ("OP_SIN", "OP_COS"):
            pass  # paired below
        elif op in ("OP_FMIN", "OP_FMAX"):
            ops["fmin/fmax"] += n
        elif op == "OP_SQRT":
            ops["sqrt"] += n
        elif op == "OP_FLOOR":
            ops["floor"] += n
        elif op not in ("OP_INPUT", "OP_OUTPUT", "OP_CONST", "OP_PARAMETER"):
            ops["other libm (" + op + ")"] += n
    # sin and cos of one argument fuse into one sincos (KERNEL_CFLAGS); a lone sin (the flow's sinc) stays sin
    n_sin, n_cos = counts.get("OP_SIN", 0), counts.get("OP_COS", 0)
    ops["sincos"] += min(n_sin, n_cos)
    if n_sin > n_cos:
        ops["sin"] += n_sin - n_cos
    if n_cos > n_sin:
        ops["cos"] += n_cos - n_sin
    loop = config.inner
    nx, m, na, ns = len(loop.plant_states), loop.flat_dimension, len(loop.actuators), config.state_size
    # fd_batch per sample, in vector operations on the lanes (fast_kernel._BATCH_C): noise and disturbance
    # (nx + m draws, nx + m scalings), error (m sub), |e| (m mul, m - 1 add, 1 sqrt; the hypot-needed test:
    # 4 mul, 6 compare/select), maxima (3 + 3 m + 3 na compare/select), steady/IAE/energy Neumaier sums (3 x
    # 4 add, 3 x 4 compare/select), the settling bookkeeping (8 compare/select, 1 add), IAE and energy terms
    # (3 add, 2 mul + 1 div; na mul, na - 1 add), saturation count (3), finiteness (nx sub, 2 nx compare),
    # the next state (nx + ns selects).
    ops["normal draws"] += nx + m
    ops["mul"] += nx + m + m + 4 + 2 + na
    ops["add"] += m + (m - 1) + 12 + 1 + 3 + (na - 1) + 1 + nx
    ops["div"] += 1
    ops["sqrt"] += 1
    ops["compare/select"] += 6 + 3 + 3 * m + 3 * na + 12 + 8 + 3 + 2 * nx + nx + ns
    return dict(ops), dict(counts)


def arithmetic_source(ops: dict, chains: int = 8, seed: int = 1) -> str:
    """Straight-line C doing ``ops`` per sample on ``chains`` independent chains of the kernel's lanes.

    The operations are the kernel's own: vector arithmetic and selects, its ``fd_fmin``/``fd_fmax``, libm's
    ``sincos``/``sin``/``sqrt``/``floor`` lane by lane, its normal variates (``fd_vnormal``), so one
    iteration is one sample of ``FD_LANES`` runs.
    """
    from flatdesign.simulation.lane_codegen import lane_prelude
    rng = random.Random(seed)
    body = []
    items = []
    for kind, n in ops.items():
        items += [kind] * int(round(n))
    rng.shuffle(items)
    for i, kind in enumerate(items):
        v = f"v[{i % chains}]"
        if kind in ("add", "mul", "div"):
            op, const = {"add": ("+", "1e-9"), "mul": ("*", "1.0000000001"), "div": ("/", "1.0000000001")}[kind]
            body.append(f"{v} = {v} {op} FD_SPLAT_V({const});")
        elif kind == "compare/select":
            body.append(f"{v} = fd_select({v} < FD_SPLAT_V(1e30), {v}, FD_ZERO);")
        elif kind == "fmin/fmax":
            body.append(f"{v} = fd_fmax({v}, FD_SPLAT_V(-1e30));")
        elif kind == "sincos":
            body.append(f"for (l = 0; l < FD_LANES; ++l) {{ double s = sin({v}[l]), c = cos({v}[l]); {v}[l] = s + c; }}")
        elif kind in ("sin", "cos", "floor", "hypot"):
            call = {"sin": "sin(x)", "cos": "cos(x)", "floor": "x - floor(x * 1e-3)", "hypot": "hypot(x, 1e-3)"}[kind]
            body.append(f"for (l = 0; l < FD_LANES; ++l) {{ const double x = {v}[l]; {v}[l] = {call} + 0.5; }}")
        elif kind == "sqrt":
            body.append(f"for (l = 0; l < FD_LANES; ++l) {v}[l] = sqrt(fabs({v}[l]) + 1.0);")
        elif kind == "normal draws":
            body.append(f"{v} = {v} + FD_SPLAT_V(1e-9) * fd_vnormal(&g);")
        else:
            body.append(f"for (l = 0; l < FD_LANES; ++l) {v}[l] = tan({v}[l] * 1e-3);")
    lines = "\n      ".join(body)
    return ("#include <math.h>\n#include <string.h>\n" + lane_prelude() + fk._RANDOM_C + fk._LANE_RANDOM_C + r"""
int fd_arith_lanes(void) { return FD_LANES; }
double fd_arith(long K) {
  fd_vpcg g;
  fd_pcg64 one;
  fd_v v[CHAINS];
  double out = 0.0;
  long k;
  int i, l;
  if (fd_init()) return NAN;
  for (l = 0; l < FD_LANES; ++l) { fd_rng_from_int(&one, 1000u + (unsigned)l); fd_vpcg_load(&g, l, &one); }
  for (i = 0; i < CHAINS; ++i) for (l = 0; l < FD_LANES; ++l) v[i][l] = 0.1 * (i + 1) + 0.01 * l;
  for (k = 0; k < K; ++k) {
      LINES
  }
  for (i = 0; i < CHAINS; ++i) for (l = 0; l < FD_LANES; ++l) out += v[i][l];
  return out;
}
""".replace("CHAINS", str(chains)).replace("LINES", lines))


def arithmetic_ns_per_sample(ops, samples, repeat=7):
    """Time of ``ops`` alone per run-sample: one iteration of :func:`arithmetic_source` is FD_LANES of them."""
    import ctypes
    lib = ctypes.CDLL(str(fk.compile_library(arithmetic_source(ops), numpy_random=True)))
    lib.fd_arith.restype = ctypes.c_double
    lib.fd_arith.argtypes = [ctypes.c_long]
    lanes = lib.fd_arith_lanes()
    iterations = max(1, samples * 20 // lanes)
    times = []
    for _ in range(repeat):
        start = time.process_time()
        value = lib.fd_arith(iterations)
        times.append((time.process_time() - start) / (iterations * lanes))
    assert math.isfinite(value)
    return statistics.median(times) * 1e9


def kernel_ns_per_sample(job, runs=32, repeat=7):
    job.run(0, 1)
    times = []
    for i in range(repeat):
        start = time.process_time()
        job.run(i * runs, runs)
        times.append((time.process_time() - start) / (runs * job.samples))
    return statistics.median(times) * 1e9


def main():
    design = load_design("default")
    spec = mc.SweepSpec(duration=DURATION)
    # part 2 first (quiet process)
    config = sampling.base_design(design, spec).controller_config()
    job = mc.batch_job(design, 0, spec)
    ops, raw = count_operations(config, design)
    kernel_ns, arith_ns = [], []
    for _ in range(3):  # interleaved
        kernel_ns.append(kernel_ns_per_sample(job))
        arith_ns.append(arithmetic_ns_per_sample(ops, job.samples))
    sincos_only = arithmetic_ns_per_sample({"sincos": ops["sincos"]}, job.samples)
    kernel, arith = statistics.median(kernel_ns), statistics.median(arith_ns)
    # part 1
    cand, walls, base_scaled, base_stiff = [], [], [], []
    sols = {}
    for _ in range(REPEAT):
        cpu, sol = baseline_cpu_per_run(design, spec, "scaled")
        base_scaled.append(cpu)
        sols["scaled"] = sol
        c, w = cli_cpu_per_run(RUNS)
        cand.append(c)
        walls.append(w)
        cpu, sol = baseline_cpu_per_run(design, spec, "follow")
        base_stiff.append(cpu)
        sols["follow"] = sol
    c1000, w1000 = cli_cpu_per_run(1000)
    c_large, w_large = cli_cpu_per_run(LARGE_RUNS)
    # the same closed loop as the sweep's, with its noise and disturbance: what matching its statistics costs
    signals_cpu, sols["signals"] = baseline_cpu_per_run(design, spec, "scaled", with_signals=True, runs=2)
    cand_cpu, scaled, stiff = statistics.median(cand), statistics.median(base_scaled), statistics.median(base_stiff)
    report("bench_sweep", {
        "duration_s_per_run": DURATION,
        "samples_per_run": job.samples,
        "cli_runs": RUNS,
        "cli_cpu_ms_per_run": round(cand_cpu * 1e3, 3),
        "cli_wall_s": [round(w, 1) for w in walls],
        "cli_1000_runs_cpu_ms_per_run": round(c1000 * 1e3, 3),
        "cli_1000_runs_wall_s": round(w1000, 1),
        "scipy_loop_scaled_cpu_ms_per_run": round(scaled * 1e3, 1),
        "scipy_loop_follow_cpu_ms_per_run": round(stiff * 1e3, 1),
        "ratio_cpu_vs_scipy_scaled": round(scaled / cand_cpu, 1),
        "ratio_cpu_vs_scipy_follow": round(stiff / cand_cpu, 1),
        "ratio_1000_runs_vs_scipy_scaled": round(scaled / c1000, 1),
        "cli_large_runs": LARGE_RUNS,
        "cli_large_runs_cpu_ms_per_run": round(c_large * 1e3, 3),
        "cli_large_runs_wall_s": round(w_large, 1),
        "ratio_large_runs_vs_scipy_scaled": round(scaled / c_large, 1),
        "scipy_loop_scaled_with_noise_and_disturbance_cpu_ms_per_run": round(signals_cpu * 1e3, 1),
        "ratio_cpu_vs_scipy_with_noise_and_disturbance": round(signals_cpu / cand_cpu, 1),
        "scipy_scaled_max_error_rel_diff_vs_sweep": float(f"{agreement(design, spec, sols['scaled']):.3g}"),
        "scipy_follow_max_error_rel_diff_vs_sweep": float(f"{agreement(design, spec, sols['follow']):.3g}"),
        "scipy_signals_max_error_rel_diff_vs_sweep": float(f"{agreement(design, spec, sols['signals']):.3g}"),
        "ops_per_sample": {k: round(v, 1) for k, v in ops.items()},
        "casadi_instructions": raw,
        "kernel_ns_per_sample": round(kernel, 1),
        "arithmetic_alone_ns_per_sample": round(arith, 1),
        "sincos_alone_ns_per_sample": round(sincos_only, 1),
        "ratio_kernel_vs_arithmetic": round(kernel / arith, 2),
        "cpus": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
    })


if __name__ == "__main__":
    main()
