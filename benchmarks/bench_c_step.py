"""ns per ``fd_step`` (exported, CasADi-generated) vs a hand-written C step.

Two designs in the same run: an explicit PD outer loop (kp=9, kd=6;
``FD_OUTER_ORDER`` 0) and the built-in ``default``, a PID (kp=27, ki=27,
kd=9; ``FD_OUTER_ORDER`` 1). For each, the export and the hand-written step
are compiled at -O2, each in its own translation unit (no cross-file inlining
for either), and timed interleaved on the same 1024 inputs and states; the
figures are medians over repetitions.

The hand-written step is a BENCHMARK-ONLY BASELINE: it lives in this file, is
never shipped, and is checked to give the same wheel speeds as ``fd_step``
before it is timed. It implements the same law as
``flatdesign.control.controller.controller_step_function``: outer loop (PD, or PID
with one integrator state per axis and conditional integration), zero-speed
guard, rho, wheel speeds, common scaling to the limit with the exact clamp,
the speed state clamped to +-r w_max, and the overflow check (``|a_x|, |a_y|,
|a_t|, |omega|``, both wheel commands < ``OVERFLOW_LIMIT`` = 1e30, else wheels
0, state unchanged, bad input). Both are also checked to reject the same
wild inputs (p_d'' = 1e308, pose = 1e308; not timed). ``fd_step`` also does
what a shipped controller must (NaN/Inf checks, state copy, return codes),
the baseline does not, so the ratio is an upper bound on the generated-code
overhead. Target: ratio <= 1.5 for both designs. Code size from ``size``.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _harness import report  # noqa: E402

from flatdesign.export.c_export import export_c  # noqa: E402
from flatdesign.control.controller import OVERFLOW_LIMIT  # noqa: E402
from flatdesign.simulation.design import load_design  # noqa: E402

BUILD = HERE / "_build" / "c_step"
CFLAGS = ["-std=c99", "-O2"]
TARGET_RATIO = 1.5

# --- hand-written BASELINE, benchmark only (never shipped) ---------------------
HAND_C = r"""
#include <math.h>
#include "hand.h"
/* Hand-written baseline of the same control law, for benchmarking only.
 * HAND_N = 0: PD outer loop; HAND_N = 1: PID, one integrator state per axis
 * (xi+ = HAND_AD xi + HAND_BD e, a += HAND_CD xi), frozen while saturated. */
int hand_step(hand_state *s, const double pose[3], const double ref[6], double wheel[2])
{
    const double c = cos(pose[2]), sn = sin(pose[2]), u = s->u;
    const double ex = pose[0] - ref[0], ey = pose[1] - ref[1];
    double ax = ref[4] + HAND_DD * ex + HAND_KV * (u * c - ref[2]);
    double ay = ref[5] + HAND_DD * ey + HAND_KV * (u * sn - ref[3]);
#if HAND_N
    ax += HAND_CD * s->xi[0];
    ay += HAND_CD * s->xi[1];
#endif
    {
        const double ug = u > 0 ? fmax(u, HAND_UMIN) : (u < 0 ? fmin(u, -HAND_UMIN) : HAND_DIR * HAND_UMIN);
        const double a_t = ax * c + ay * sn, omega = (ay * c - ax * sn) / ug;
        const double wr = (u + 0.5 * HAND_D * omega) / HAND_R, wl = (u - 0.5 * HAND_D * omega) / HAND_R;
        const double peak = fmax(fabs(wr), fabs(wl));
        /* overflow (or NaN) is bad input: wheels 0, state unchanged */
        if (!(fabs(ax) < HAND_BIG && fabs(ay) < HAND_BIG && fabs(a_t) < HAND_BIG
              && fabs(omega) < HAND_BIG && fabs(wr) < HAND_BIG && fabs(wl) < HAND_BIG)) {
            wheel[0] = 0.0;
            wheel[1] = 0.0;
            return -1;
        }
        const int sat = peak > HAND_WMAX;
        const double k = sat ? HAND_WMAX / peak : 1.0;
        const double un = k * u + HAND_TS * a_t;
        /* exact clamp: k * w can round one ulp above the limit */
        wheel[0] = fmin(fmax(k * wr, -HAND_WMAX), HAND_WMAX);
        wheel[1] = fmin(fmax(k * wl, -HAND_WMAX), HAND_WMAX);
        s->u = fmin(fmax(un, -HAND_VMAX), HAND_VMAX);
#if HAND_N
        if (!sat) { /* conditional integration (anti-windup) */
            s->xi[0] = HAND_AD * s->xi[0] + HAND_BD * ex;
            s->xi[1] = HAND_AD * s->xi[1] + HAND_BD * ey;
        }
#endif
        return sat | ((fabs(u) < HAND_UMIN) << 1);
    }
}
"""

HAND_H = r"""
typedef struct { double u; double xi[2]; } hand_state;
int hand_step(hand_state *s, const double pose[3], const double ref[6], double wheel[2]);
"""

MAIN_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "flatdesign_controller.h"
#include "hand.h"
#define N 1024
static double now_ns(void) {
    struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t);
    return 1e9 * (double)t.tv_sec + (double)t.tv_nsec;
}
static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b; return (x > y) - (x < y);
}
static double urand(void) { return (double)rand() / RAND_MAX; }
int main(void) {
    static double pose[N][3], ref[N][6];
    static fd_state s0[N];
    static hand_state h0[N];
    double t_fd[REPS], t_hand[REPS], diff = 0.0, sink = 0.0;
    int i, r, k, n_sat = 0, n_guard = 0, code_mismatch = 0, n_bad = 0;
    srand(5);
    for (i = 0; i < N; ++i) {
        double ph = 6.283185307179586 * i / N, speed;
        pose[i][0] = 1.5 * cos(ph) + 0.02 * urand(); pose[i][1] = 1.5 * sin(ph) - 0.02 * urand();
        pose[i][2] = ph + 1.5 + 0.2 * urand();
        ref[i][0] = 1.5 * cos(ph); ref[i][1] = 1.5 * sin(ph); ref[i][2] = -0.15 * sin(ph);
        ref[i][3] = 0.15 * cos(ph); ref[i][4] = -0.015 * cos(ph); ref[i][5] = -0.015 * sin(ph);
        if (i % 8 == 0) { /* far off the path: saturates */
            pose[i][0] += 0.5; pose[i][1] -= 0.3;
        }
        speed = (i % 16 == 1) ? 0.0 : 0.05 + 0.15 * urand();
        fd_init(&s0[i], speed);
        h0[i].u = speed; h0[i].xi[0] = 0.0; h0[i].xi[1] = 0.0;
#if FD_OUTER_ORDER > 0
        s0[i].xi[0][0] = h0[i].xi[0] = 0.01 * (urand() - 0.5);
        s0[i].xi[1][0] = h0[i].xi[1] = 0.01 * (urand() - 0.5);
#endif
    }
    for (i = 0; i < N; ++i) { /* same law: same wheel speeds, next state and code */
        fd_state s = s0[i]; hand_state h = h0[i]; double w1[2], w2[2];
        int c1 = fd_step(&s, pose[i], ref[i], w1), c2 = hand_step(&h, pose[i], ref[i], w2);
        diff = fmax(diff, fmax(fabs(w1[0] - w2[0]), fabs(w1[1] - w2[1])));
        diff = fmax(diff, fabs(s.u - h.u));
#if FD_OUTER_ORDER > 0
        diff = fmax(diff, fmax(fabs(s.xi[0][0] - h.xi[0]), fabs(s.xi[1][0] - h.xi[1])));
#endif
        code_mismatch += c1 != c2;
        n_sat += c1 & FD_SATURATED; n_guard += (c1 & FD_SINGULAR) != 0;
    }
    for (i = 0; i < N; i += 32) { /* wild inputs (not timed): both reject them, state unchanged */
        fd_state s = s0[i]; hand_state h = h0[i]; double w1[2] = {1, 1}, w2[2] = {1, 1}, p[3], q[6];
        int c1, c2, j;
        for (j = 0; j < 3; ++j) p[j] = (i % 64 == 0) ? 1e308 : pose[i][j];
        for (j = 0; j < 6; ++j) q[j] = ref[i][j];
        if (i % 64 != 0) q[4 + (i / 64) % 2] = (i % 256 < 128) ? 1e308 : -1e308;
        c1 = fd_step(&s, p, q, w1); c2 = hand_step(&h, p, q, w2);
        code_mismatch += c1 != FD_BAD_INPUT || c2 != -1 || w1[0] != 0.0 || w1[1] != 0.0
                         || w2[0] != 0.0 || w2[1] != 0.0 || s.u != s0[i].u || h.u != h0[i].u;
#if FD_OUTER_ORDER > 0
        code_mismatch += s.xi[0][0] != s0[i].xi[0][0] || s.xi[1][0] != s0[i].xi[1][0]
                         || h.xi[0] != h0[i].xi[0] || h.xi[1] != h0[i].xi[1];
#endif
        n_bad += c1 == FD_BAD_INPUT;
    }
    for (r = 0; r < REPS; ++r) {
        double t0;
        fd_state s; hand_state h; double w[2];
        t0 = now_ns();
        for (k = 0; k < LOOPS; ++k) for (i = 0; i < N; ++i) {
            s = s0[i]; fd_step(&s, pose[i], ref[i], w); sink += w[0];
        }
        t_fd[r] = (now_ns() - t0) / ((double)LOOPS * N);
        t0 = now_ns();
        for (k = 0; k < LOOPS; ++k) for (i = 0; i < N; ++i) {
            h = h0[i]; hand_step(&h, pose[i], ref[i], w); sink += w[0];
        }
        t_hand[r] = (now_ns() - t0) / ((double)LOOPS * N);
    }
    qsort(t_fd, REPS, sizeof t_fd[0], cmp); qsort(t_hand, REPS, sizeof t_hand[0], cmp);
    printf("%.3f %.3f %.3g %d %d %d %d %g\n", t_fd[REPS / 2], t_hand[REPS / 2], diff, code_mismatch,
           n_sat, n_guard, n_bad, sink);
    return 0;
}
"""


def _size(obj: Path) -> int:
    out = subprocess.run(["size", str(obj)], capture_output=True, text=True, check=True).stdout
    text, data, bss = out.splitlines()[1].split()[:3]
    return int(text) + int(data) + int(bss)


def _designs():
    base = load_design("default")
    pd = dataclasses.replace(base.controller, type="pd", kp=9.0, kd=6.0, ki=0.0)
    return {"pd": dataclasses.replace(base, controller=pd, name="pd"), "pid": base}


def _bench(name: str, design) -> dict:
    cfg = design.controller_config()
    build = BUILD / name
    export_c(design, build / "export")
    loop = cfg.outer
    n = cfg.outer_order
    assert n in (0, 1), "the baseline implements PD (order 0) and PID (order 1) outer loops"
    consts = {"HAND_N": n, "HAND_DD": float(np.asarray(loop.Dd).reshape(-1)[0]),
              "HAND_KV": float(loop.k_velocity), "HAND_UMIN": cfg.u_min,
              "HAND_DIR": float(cfg.direction), "HAND_D": cfg.track_width,
              "HAND_R": cfg.wheel_radius, "HAND_WMAX": cfg.wheel_speed_max, "HAND_BIG": OVERFLOW_LIMIT,
              "HAND_VMAX": cfg.wheel_radius * cfg.wheel_speed_max, "HAND_TS": cfg.sample_time,
              "HAND_AD": float(np.asarray(loop.Ad).reshape(-1)[0]) if n else 0.0,
              "HAND_BD": float(np.asarray(loop.Bd).reshape(-1)[0]) if n else 0.0,
              "HAND_CD": float(np.asarray(loop.Cd).reshape(-1)[0]) if n else 0.0}
    (build / "hand.h").write_text(HAND_H)
    (build / "hand.c").write_text("".join(f"#define {k} ({v!r})\n" for k, v in consts.items()) + HAND_C)
    (build / "main.c").write_text("#define REPS 15\n#define LOOPS 200\n" + MAIN_C)
    inc = ["-I", str(build / "export"), "-I", str(build)]
    objs = {}
    for src in [build / "export" / "fd_controller_gen.c", build / "export" / "flatdesign_controller.c",
                build / "hand.c", build / "main.c"]:
        objs[src.stem] = build / f"{src.stem}.o"
        subprocess.run(["cc", *CFLAGS, *inc, "-c", str(src), "-o", str(objs[src.stem])], check=True)
    exe = build / "bench"
    subprocess.run(["cc", *map(str, objs.values()), "-lm", "-o", str(exe)], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    ns_fd, ns_hand, diff = (float(v) for v in out[:3])
    mismatch, n_sat, n_guard, n_bad = (int(v) for v in out[3:7])
    return {
        "fd_step_ns": round(ns_fd, 2),
        "hand_written_ns": round(ns_hand, 2),
        "ratio": round(ns_fd / ns_hand, 3),
        "max_diff_wheels_and_state": diff,
        "code_mismatches": mismatch,
        "inputs_saturated_of_1024": n_sat,
        "inputs_in_guard_of_1024": n_guard,
        "wild_inputs_rejected_of_32": n_bad,
        "size_fd_controller_gen_o_bytes": _size(objs["fd_controller_gen"]),
        "size_flatdesign_controller_o_bytes": _size(objs["flatdesign_controller"]),
        "size_hand_written_o_bytes": _size(objs["hand"]),
    }


def main() -> int:
    if BUILD.exists():
        shutil.rmtree(BUILD)
    cc = subprocess.run(["cc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    figures = {"compiler": f"{cc} {' '.join(CFLAGS)}", "target_ratio": TARGET_RATIO}
    ok = True
    for name, design in _designs().items():
        res = _bench(name, design)
        figures.update({f"{name}_{k}": v for k, v in res.items()})
        ok &= res["max_diff_wheels_and_state"] <= 1e-12 and res["code_mismatches"] == 0
        ok &= res["wild_inputs_rejected_of_32"] == 32
        ok &= bool(re.match(r"^\d", str(res["ratio"]))) and res["ratio"] <= TARGET_RATIO
    report("c_step", figures)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
