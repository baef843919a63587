"""ns per ``fd_step`` (exported, CasADi-generated) vs a hand-written C step.

Both are compiled at -O2 in the same run, each in its own translation unit
(no cross-file inlining for either), and timed interleaved on the same 1024
inputs; the figures are medians over repetitions. The hand-written step is a
BASELINE ONLY: it lives in this file, is never shipped, and is checked to give
the same wheel speeds as ``fd_step`` before it is timed. ``fd_step`` also does
what a shipped controller must (NaN/Inf checks, state copy, return codes),
the baseline does not, so the ratio is an upper bound on the generated-code
overhead. Target: ratio <= 1.5. Code size from ``size`` of the objects.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _harness import report  # noqa: E402

from flatdesign.c_export import export_c  # noqa: E402
from flatdesign.design import load_design  # noqa: E402

BUILD = HERE / "_build" / "c_step"
CFLAGS = ["-std=c99", "-O2"]

# --- hand-written BASELINE (PD outer loop + rho + wheel speeds + saturation) ---
HAND_C = r"""
#include <math.h>
#include "hand.h"
/* Hand-written baseline of the same control law, for benchmarking only. */
int hand_step(hand_state *s, const double pose[3], const double ref[6], double wheel[2])
{
    const double c = cos(pose[2]), sn = sin(pose[2]), u = s->u;
    const double ax = ref[4] + HAND_DD * (pose[0] - ref[0]) + HAND_KV * (u * c - ref[2]);
    const double ay = ref[5] + HAND_DD * (pose[1] - ref[1]) + HAND_KV * (u * sn - ref[3]);
    const double ug = u > 0 ? fmax(u, HAND_UMIN) : (u < 0 ? fmin(u, -HAND_UMIN) : HAND_DIR * HAND_UMIN);
    const double a_t = ax * c + ay * sn, omega = (ay * c - ax * sn) / ug;
    const double wr = (u + 0.5 * HAND_D * omega) / HAND_R, wl = (u - 0.5 * HAND_D * omega) / HAND_R;
    const double peak = fmax(fabs(wr), fabs(wl));
    const double k = peak > HAND_WMAX ? HAND_WMAX / peak : 1.0;
    wheel[0] = k * wr;
    wheel[1] = k * wl;
    s->u = k * u + HAND_TS * a_t;
    return (peak > HAND_WMAX) | ((fabs(u) < HAND_UMIN) << 1);
}
"""

HAND_H = r"""
typedef struct { double u; } hand_state;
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
int main(void) {
    static double pose[N][3], ref[N][6], speed[N];
    double t_fd[REPS], t_hand[REPS], diff = 0.0, sink = 0.0;
    int i, r, k;
    srand(5);
    for (i = 0; i < N; ++i) {
        double ph = 6.283185307179586 * i / N;
        pose[i][0] = 1.5 * cos(ph) + 0.2 * rand() / RAND_MAX; pose[i][1] = 1.5 * sin(ph);
        pose[i][2] = ph + 1.5 + 0.5 * rand() / RAND_MAX;
        ref[i][0] = 1.5 * cos(ph); ref[i][1] = 1.5 * sin(ph); ref[i][2] = -0.15 * sin(ph);
        ref[i][3] = 0.15 * cos(ph); ref[i][4] = -0.015 * cos(ph); ref[i][5] = -0.015 * sin(ph);
        speed[i] = (i % 16 == 0) ? 0.0 : 0.05 + 0.2 * rand() / RAND_MAX;
    }
    for (i = 0; i < N; ++i) { /* same law: same wheel speeds */
        fd_state s; hand_state h; double w1[2], w2[2];
        fd_init(&s, speed[i]); h.u = speed[i];
        fd_step(&s, pose[i], ref[i], w1); hand_step(&h, pose[i], ref[i], w2);
        diff = fmax(diff, fmax(fabs(w1[0] - w2[0]), fabs(w1[1] - w2[1])));
    }
    for (r = 0; r < REPS; ++r) {
        double t0;
        fd_state s; hand_state h; double w[2];
        t0 = now_ns();
        for (k = 0; k < LOOPS; ++k) for (i = 0; i < N; ++i) {
            fd_init(&s, speed[i]); fd_step(&s, pose[i], ref[i], w); sink += w[0];
        }
        t_fd[r] = (now_ns() - t0) / ((double)LOOPS * N);
        t0 = now_ns();
        for (k = 0; k < LOOPS; ++k) for (i = 0; i < N; ++i) {
            h.u = speed[i]; hand_step(&h, pose[i], ref[i], w); sink += w[0];
        }
        t_hand[r] = (now_ns() - t0) / ((double)LOOPS * N);
    }
    qsort(t_fd, REPS, sizeof t_fd[0], cmp); qsort(t_hand, REPS, sizeof t_hand[0], cmp);
    printf("%.3f %.3f %.3g %g\n", t_fd[REPS / 2], t_hand[REPS / 2], diff, sink);
    return 0;
}
"""


def _size(obj: Path) -> int:
    out = subprocess.run(["size", str(obj)], capture_output=True, text=True, check=True).stdout
    text, data, bss = out.splitlines()[1].split()[:3]
    return int(text) + int(data) + int(bss)


def main() -> int:
    design = load_design("default")  # PD outer loop: the law the baseline implements
    cfg = design.controller_config()
    if BUILD.exists():
        shutil.rmtree(BUILD)
    export_c(design, BUILD / "export")
    loop = cfg.outer
    consts = {"HAND_DD": float(loop.Dd[0, 0]), "HAND_KV": loop.k_velocity, "HAND_UMIN": cfg.u_min,
              "HAND_DIR": float(cfg.direction), "HAND_D": cfg.track_width, "HAND_R": cfg.wheel_radius,
              "HAND_WMAX": cfg.wheel_speed_max, "HAND_TS": cfg.sample_time}
    assert cfg.outer_order == 0, "the baseline implements a PD outer loop"
    (BUILD / "hand.h").write_text(HAND_H)
    (BUILD / "hand.c").write_text("".join(f"#define {k} ({v!r})\n" for k, v in consts.items()) + HAND_C)
    (BUILD / "main.c").write_text("#define REPS 15\n#define LOOPS 200\n" + MAIN_C)
    inc = ["-I", str(BUILD / "export"), "-I", str(BUILD)]
    objs = {}
    for src in [BUILD / "export" / "fd_controller_gen.c", BUILD / "export" / "flatdesign_controller.c",
                BUILD / "hand.c", BUILD / "main.c"]:
        objs[src.stem] = BUILD / f"{src.stem}.o"
        subprocess.run(["cc", *CFLAGS, *inc, "-c", str(src), "-o", str(objs[src.stem])], check=True)
    exe = BUILD / "bench"
    subprocess.run(["cc", *map(str, objs.values()), "-lm", "-o", str(exe)], check=True)
    ns_fd, ns_hand, diff, _ = (float(v) for v in subprocess.run(
        [str(exe)], capture_output=True, text=True, check=True).stdout.split())
    cc = subprocess.run(["cc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    figures = {
        "compiler": f"{cc} {' '.join(CFLAGS)}",
        "fd_step_ns": round(ns_fd, 2),
        "hand_written_ns": round(ns_hand, 2),
        "ratio": round(ns_fd / ns_hand, 3),
        "target_ratio": 1.5,
        "max_wheel_diff_rad_s": diff,
        "size_fd_controller_gen_o_bytes": _size(objs["fd_controller_gen"]),
        "size_flatdesign_controller_o_bytes": _size(objs["flatdesign_controller"]),
        "size_hand_written_o_bytes": _size(objs["hand"]),
    }
    report("c_step", figures)
    if not re.match(r"^\d", str(figures["ratio"])) or diff > 1e-12:
        return 1
    return 0 if figures["ratio"] <= 1.5 else 1


if __name__ == "__main__":
    sys.exit(main())
