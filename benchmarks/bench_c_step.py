"""ns per exported step (CasADi-generated step + wrapper) vs a hand-written C step of the same law.

Designs, in the same run: the DDWMR with an explicit PD outer loop (kp=9, kd=6;
``FD_OUTER_ORDER`` 0) and the built-in ``default`` PID (``FD_OUTER_ORDER`` 1), then each other
plant's built-in design (the kinematic car ``car``, the dynamic DDWMR ``dynamic``) where the
package has it. For each, the export and the hand-written step are compiled at -O2, each in its
own translation unit (no cross-file inlining for either), and timed interleaved on the same 1024
inputs and states, taken around the design's own closed loop (some saturating, some inside the
singularity guard, some outliers); the figures are medians over repetitions.

The hand-written steps are BENCHMARK-ONLY BASELINES: they live in this file, are never shipped,
and are checked to give the same actuators, next state and return code as the export on all
1024 points (and to reject the same wild inputs) before they are timed. Each implements the
whole law of :func:`flatdesign.control.controller.controller_step_function` as a C programmer
would write it for that plant: the angle reduced to [-pi, pi), the outer loop (PD, or PID with
one state per channel, conditional integration and the integral limit), the singularity guard,
the plant's linearizing feedback, its actuator map and saturation rule (one factor for both
wheels or torques; each clipped for the car), the anti-windup of the prolongation state, the
plausibility check of the measurement (an outlier: bad input, only the counter moves) and the
overflow check (every input and intermediate below 1e30, else bad input, actuators 0, state
unchanged). The export also does what a shipped controller must (NULL and NaN/Inf checks of
every input, the state copied in and out, return codes); the hand code need not, so the ratio is
an upper bound on the generated code's overhead. Target: ratio <= 1.2 for the DDWMR's PD and PID.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _harness import report  # noqa: E402

from flatdesign.control.controller import AGE_NEVER, OVERFLOW_LIMIT, derivative_gains  # noqa: E402
from flatdesign.export.c_export import export_c  # noqa: E402
from flatdesign.simulation.design import BUILTIN_DESIGNS, load_design  # noqa: E402
from flatdesign.simulation.simulator import simulate  # noqa: E402

BUILD = HERE / "_build" / "c_step"
CFLAGS = ["-std=c99", "-O2"]
TARGET_RATIO = 1.2
N_POINTS = 1024

# --- hand-written BASELINES, benchmark only (never shipped) ---------------------
# Shared by all three: the outer loop of one channel and the common checks.
HAND_COMMON = r"""
#include <math.h>
#include "hand.h"
#ifdef HAND_INLINE_MINMAX
/* The second baseline: the same code with the export's inline min/max (libm's results, no call). */
static double hand_fmax(double x, double y) { return (x > y || y != y) ? x : y; }
static double hand_fmin(double x, double y) { return (x < y || y != y) ? x : y; }
#define fmax hand_fmax
#define fmin hand_fmin
#define hand_step hand_step_inline
#endif
#define HAND_PI 3.141592653589793
#define HAND_TWO_PI 6.283185307179586
static double wrap(double a) { return a - HAND_TWO_PI * floor((a + HAND_PI) / HAND_TWO_PI); }
static double clamp(double v, double lo, double hi) { return fmin(fmax(v, lo), hi); }
static int small(double v) { return fabs(v) < HAND_BIG; } /* NaN: false */
static double guard(double q) { return q > 0 ? fmax(q, HAND_FLOOR) : (q < 0 ? fmin(q, -HAND_FLOOR) : HAND_DIR * HAND_FLOOR); }
/* Plausibility: the flat output moved no more than the plant can since the last accepted sample. */
static int plausible(const hand_state *s, double y0, double y1)
{
    const double dx = y0 - s->y_last[0], dy = y1 - s->y_last[1];
    return sqrt(dx * dx + dy * dy) <= HAND_SPEED * HAND_TS * (s->age + 1.0) + HAND_MARGIN;
}
static int bad(hand_state *s, double *act, int n, int implausible)
{
    int i;
    if (implausible) s->age = fmin(s->age + 1.0, HAND_AGE_NEVER);
    for (i = 0; i < n; ++i) act[i] = 0.0;
    return -1;
}
static void integrate(hand_state *s, double ex, double ey)
{
#if HAND_N
    s->xi[0] = clamp(HAND_AD * s->xi[0] + HAND_BD * ex, -HAND_XI_MAX, HAND_XI_MAX);
    s->xi[1] = clamp(HAND_AD * s->xi[1] + HAND_BD * ey, -HAND_XI_MAX, HAND_XI_MAX);
#else
    (void)s; (void)ex; (void)ey;
#endif
}
"""

HAND_DDWMR = r"""
/* Kinematic DDWMR: x = (p_x, p_y, theta), u' = a_t, wheels (w_R, w_L), one factor for both. */
int hand_step(hand_state *s, const double x[3], const double ref[6], double act[2])
{
    const double th = wrap(x[2]), c = cos(th), sn = sin(th), u = s->u;
    const double ex = x[0] - ref[0], ey = x[1] - ref[1];
    double ax = ref[4] + HAND_DD * ex + HAND_K1 * (u * c - ref[2]);
    double ay = ref[5] + HAND_DD * ey + HAND_K1 * (u * sn - ref[3]);
    double a_t, omega, wr, wl, peak, k;
    int sat, i;
#if HAND_N
    ax += HAND_CD * s->xi[0];
    ay += HAND_CD * s->xi[1];
#endif
    a_t = ax * c + ay * sn;
    omega = (ay * c - ax * sn) / guard(u);
    wr = (u + 0.5 * HAND_P1 * omega) / HAND_P0;
    wl = (u - 0.5 * HAND_P1 * omega) / HAND_P0;
    for (i = 0; i < 3; ++i) if (!small(x[i])) return bad(s, act, 2, 0);
    for (i = 0; i < 6; ++i) if (!small(ref[i])) return bad(s, act, 2, 0);
    if (!(small(ax) && small(ay) && small(a_t) && small(omega) && small(wr) && small(wl))) return bad(s, act, 2, 0);
    if (!plausible(s, x[0], x[1])) return bad(s, act, 2, 1);
    peak = fmax(fabs(wr), fabs(wl));
    sat = peak > HAND_LIM;
    k = sat ? HAND_LIM / peak : 1.0;
    act[0] = clamp(k * wr, -HAND_LIM, HAND_LIM); /* exact: k * w can round one ulp above */
    act[1] = clamp(k * wl, -HAND_LIM, HAND_LIM);
    {
        const int singular = fabs(u) < HAND_FLOOR;
        s->u = clamp(HAND_P0 * (act[0] + act[1]) / 2.0 + HAND_TS * a_t, -HAND_ZMAX, HAND_ZMAX);
        if (!sat) integrate(s, ex, ey);
        s->y_last[0] = x[0]; s->y_last[1] = x[1]; s->age = 0.0;
        return sat | (singular << 1);
    }
}
"""

HAND_CAR = r"""
/* Kinematic car: x = (p_x, p_y, theta), u' = a_t, kappa = a_n / u^2, actuators (v_cmd, delta),
 * each clipped on its own. */
int hand_step(hand_state *s, const double x[3], const double ref[6], double act[2])
{
    const double th = wrap(x[2]), c = cos(th), sn = sin(th), u = s->u;
    const double ex = x[0] - ref[0], ey = x[1] - ref[1];
    double ax = ref[4] + HAND_DD * ex + HAND_K1 * (u * c - ref[2]);
    double ay = ref[5] + HAND_DD * ey + HAND_K1 * (u * sn - ref[3]);
    double a_t, kappa, delta, ug;
    int sat, i;
#if HAND_N
    ax += HAND_CD * s->xi[0];
    ay += HAND_CD * s->xi[1];
#endif
    ug = guard(u);
    a_t = ax * c + ay * sn;
    kappa = (ay * c - ax * sn) / (ug * ug);
    delta = atan(HAND_P0 * kappa);
    for (i = 0; i < 3; ++i) if (!small(x[i])) return bad(s, act, 2, 0);
    for (i = 0; i < 6; ++i) if (!small(ref[i])) return bad(s, act, 2, 0);
    if (!(small(ax) && small(ay) && small(a_t) && small(kappa) && small(u) && small(delta))) return bad(s, act, 2, 0);
    if (!plausible(s, x[0], x[1])) return bad(s, act, 2, 1);
    sat = fabs(u) > HAND_P2 || fabs(delta) > HAND_P1;
    act[0] = clamp(u, -HAND_P2, HAND_P2);
    act[1] = clamp(delta, -HAND_P1, HAND_P1);
    {
        const int singular = fabs(u) < HAND_FLOOR;
        s->u = clamp(act[0] + HAND_TS * a_t, -HAND_ZMAX, HAND_ZMAX);
        if (!sat) integrate(s, ex, ey);
        s->y_last[0] = x[0]; s->y_last[1] = x[1]; s->age = 0.0;
        return sat | (singular << 1);
    }
}
"""

HAND_DYNAMIC = r"""
/* Dynamic DDWMR: x = (p_x, p_y, theta, v, omega), f' = f_dot, p''' = j; wheel torques, one factor. */
int hand_step(hand_state *s, const double x[5], const double ref[8], double act[2])
{
    const double th = wrap(x[2]), c = cos(th), sn = sin(th), v = x[3], om = x[4], f = s->u;
    const double ex = x[0] - ref[0], ey = x[1] - ref[1];
    const double a = f / HAND_P2;   /* along-track acceleration f / m */
    double jx = ref[6] + HAND_DD * ex + HAND_K1 * (v * c - ref[2]) + HAND_K2 * (a * c - v * om * sn - ref[4]);
    double jy = ref[7] + HAND_DD * ey + HAND_K1 * (v * sn - ref[3]) + HAND_K2 * (a * sn + v * om * c - ref[5]);
    double vg, f_dot, tau, tr, tl, peak, k;
    int sat, i;
#if HAND_N
    jx += HAND_CD * s->xi[0];
    jy += HAND_CD * s->xi[1];
#endif
    vg = guard(v);
    f_dot = HAND_P2 * (jx * c + jy * sn + vg * om * om);
    tau = HAND_P3 * (jy * c - jx * sn - 2.0 * a * om) / vg;
    tr = HAND_P0 * (0.5 * f + tau / HAND_P1);
    tl = HAND_P0 * (0.5 * f - tau / HAND_P1);
    for (i = 0; i < 5; ++i) if (!small(x[i])) return bad(s, act, 2, 0);
    for (i = 0; i < 8; ++i) if (!small(ref[i])) return bad(s, act, 2, 0);
    if (!(small(jx) && small(jy) && small(f_dot) && small(tau) && small(tr) && small(tl))) return bad(s, act, 2, 0);
    if (!plausible(s, x[0], x[1])) return bad(s, act, 2, 1);
    peak = fmax(fabs(tr), fabs(tl));
    sat = peak > HAND_LIM;
    k = sat ? HAND_LIM / peak : 1.0;
    act[0] = clamp(k * tr, -HAND_LIM, HAND_LIM);
    act[1] = clamp(k * tl, -HAND_LIM, HAND_LIM);
    {
        const int singular = fabs(v) < HAND_FLOOR;
        s->u = clamp((act[0] + act[1]) / HAND_P0 + HAND_TS * f_dot, -HAND_ZMAX, HAND_ZMAX);
        if (!sat) integrate(s, ex, ey);
        s->y_last[0] = x[0]; s->y_last[1] = x[1]; s->age = 0.0;
        return sat | (singular << 1);
    }
}
"""

HAND = {"ddwmr": HAND_DDWMR, "car": HAND_CAR, "ddwmr_dynamic": HAND_DYNAMIC}

HAND_H = r"""
/* One prolongation state (u, or the dynamic DDWMR's force f), the outer-loop state per channel,
 * the last accepted flat output and the samples since. */
typedef struct { double u; double xi[2]; double y_last[2]; double age; } hand_state;
int hand_step(hand_state *s, const double *x, const double *ref, double *act);
int hand_step_inline(hand_state *s, const double *x, const double *ref, double *act);
void hand_set(hand_state *s, const double *v);
void hand_get(const hand_state *s, double *v);
"""

# State vector <-> hand_state, in the layout of fd_state_get: [zeta, xi (n per channel), y_last, age].
HAND_IO = r"""
#include "hand.h"
void hand_set(hand_state *s, const double *v)
{
    s->u = v[0];
#if HAND_N
    s->xi[0] = v[1]; s->xi[1] = v[2];
#else
    s->xi[0] = 0.0; s->xi[1] = 0.0;
#endif
    s->y_last[0] = v[1 + 2 * HAND_N]; s->y_last[1] = v[2 + 2 * HAND_N]; s->age = v[3 + 2 * HAND_N];
}
void hand_get(const hand_state *s, double *v)
{
    v[0] = s->u;
#if HAND_N
    v[1] = s->xi[0]; v[2] = s->xi[1];
#endif
    v[1 + 2 * HAND_N] = s->y_last[0]; v[2 + 2 * HAND_N] = s->y_last[1]; v[3 + 2 * HAND_N] = s->age;
}
"""

MAIN_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "flatdesign_controller.h"
#include "hand.h"
#include "points.h"
#define NX FD_PLANT_STATE_SIZE
#define NR FD_REF_SIZE
#define NA FD_ACTUATORS
#define NS FD_STATE_SIZE
static double now_ns(void) {
    struct timespec t; clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return 1e9 * (double)t.tv_sec + (double)t.tv_nsec;
}
static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b; return (x > y) - (x < y);
}
int main(void) {
    static fd_state s0[N_POINTS];
    static hand_state h0[N_POINTS];
    double t_fd[REPS], t_hand[REPS], t_inl[REPS], ratio[REPS], ratio_inl[REPS], diff = 0.0, sink = 0.0;
    int i, j, r, k, n_sat = 0, n_guard = 0, n_out = 0, mismatch = 0, n_bad = 0, n_wild = 0;
    for (i = 0; i < N_POINTS; ++i) { fd_state_set(&s0[i], V0[i]); hand_set(&h0[i], V0[i]); }
    for (i = 0; i < N_POINTS; ++i) { /* same law: same actuators, next state and code */
        fd_state s = s0[i]; hand_state h = h0[i]; double a1[NA], a2[NA], v1[NS], v2[NS];
        hand_state h2 = h0[i]; double a3[NA], v3[NS];
        int c1 = fd_step_plant(&s, X[i], REF[i], a1), c2 = hand_step(&h, X[i], REF[i], a2);
        int c3 = hand_step_inline(&h2, X[i], REF[i], a3);
        fd_state_get(&s, v1); hand_get(&h, v2); hand_get(&h2, v3);
        for (j = 0; j < NA; ++j) diff = fmax(diff, fmax(fabs(a1[j] - a2[j]), fabs(a1[j] - a3[j])));
        for (j = 0; j < NS; ++j) diff = fmax(diff, fmax(fabs(v1[j] - v2[j]), fabs(v1[j] - v3[j])) / fmax(1.0, fabs(v1[j])));
        mismatch += c1 != c2 || c1 != c3;
        n_sat += c1 > 0 && (c1 & FD_SATURATED); n_guard += c1 > 0 && (c1 & FD_SINGULAR); n_out += c1 == FD_BAD_INPUT;
    }
    for (i = 0; i < N_POINTS; i += 32) { /* wild inputs (not timed): both reject them, state unchanged */
        fd_state s = s0[i]; hand_state h = h0[i]; double a1[NA], a2[NA], x[NX], q[NR], v1[NS], v2[NS], v0[NS];
        int c1, c2;
        for (j = 0; j < NX; ++j) x[j] = X[i][j];
        for (j = 0; j < NR; ++j) q[j] = REF[i][j];
        if (i % 64 == 0) x[0] = 1e308; else q[NR - 1 - (i / 64) % 2] = (i % 256 < 128) ? 1e308 : -1e308;
        c1 = fd_step_plant(&s, x, q, a1); c2 = hand_step(&h, x, q, a2);
        { hand_state h2 = h0[i]; double a3[NA]; mismatch += hand_step_inline(&h2, x, q, a3) != -1; }
        fd_state_get(&s, v1); hand_get(&h, v2); fd_state_get(&s0[i], v0);
        for (j = 0; j < NS; ++j) mismatch += v1[j] != v0[j] || v2[j] != v0[j];
        for (j = 0; j < NA; ++j) mismatch += a1[j] != 0.0 || a2[j] != 0.0;
        mismatch += c1 != FD_BAD_INPUT || c2 != -1;
        n_bad += c1 == FD_BAD_INPUT; n_wild += 1;
    }
    for (r = 0; r < REPS; ++r) {
        double t0, a[NA];
        fd_state s; hand_state h;
        t0 = now_ns();
        for (k = 0; k < LOOPS; ++k) for (i = 0; i < N_POINTS; ++i) {
            s = s0[i]; fd_step_plant(&s, X[i], REF[i], a); sink += a[0];
        }
        t_fd[r] = (now_ns() - t0) / ((double)LOOPS * N_POINTS);
        t0 = now_ns();
        for (k = 0; k < LOOPS; ++k) for (i = 0; i < N_POINTS; ++i) {
            h = h0[i]; hand_step(&h, X[i], REF[i], a); sink += a[0];
        }
        t_hand[r] = (now_ns() - t0) / ((double)LOOPS * N_POINTS);
        t0 = now_ns();
        for (k = 0; k < LOOPS; ++k) for (i = 0; i < N_POINTS; ++i) {
            h = h0[i]; hand_step_inline(&h, X[i], REF[i], a); sink += a[0];
        }
        t_inl[r] = (now_ns() - t0) / ((double)LOOPS * N_POINTS);
        /* the timings of one repetition share the machine's state */
        ratio[r] = t_fd[r] / t_hand[r];
        ratio_inl[r] = t_fd[r] / t_inl[r];
    }
    qsort(t_fd, REPS, sizeof t_fd[0], cmp); qsort(t_hand, REPS, sizeof t_hand[0], cmp);
    qsort(t_inl, REPS, sizeof t_inl[0], cmp);
    qsort(ratio, REPS, sizeof ratio[0], cmp); qsort(ratio_inl, REPS, sizeof ratio_inl[0], cmp);
    printf("%.3f %.3f %.3g %d %d %d %d %d %d %.4f %.3f %.4f %g\n", t_fd[REPS / 2], t_hand[REPS / 2], diff,
           mismatch, n_sat, n_guard, n_out, n_bad, n_wild, ratio[REPS / 2], t_inl[REPS / 2], ratio_inl[REPS / 2], sink);
    return 0;
}
"""


def _size(obj: Path) -> int:
    out = subprocess.run(["size", str(obj)], capture_output=True, text=True, check=True).stdout
    text, data, bss = out.splitlines()[1].split()[:3]
    return int(text) + int(data) + int(bss)


def _designs() -> dict:
    """The DDWMR's PD and PID designs, then the other plants' built-in designs where they exist."""
    base = load_design("default")
    pd = dataclasses.replace(base.controller, type="pd", kp=9.0, kd=6.0, ki=0.0)
    out = {"pd": dataclasses.replace(base, controller=pd, name="pd"), "pid": base}
    for name in BUILTIN_DESIGNS:
        design = load_design(name)
        if design.model.name != "ddwmr" and design.model.name in HAND:
            out[name] = design
    return out


def _points(design, rng) -> tuple:
    """1024 (state vector, x, ref) around the design's closed loop (see the module docstring)."""
    cfg = design.controller_config()
    loop = cfg.inner
    layout = cfg.state_layout
    run = simulate(design)
    k = rng.integers(0, run.t.size, N_POINTS)
    x = run.state[k].copy()
    x[:, :2] += rng.normal(0, 0.005, (N_POINTS, 2))    # tracking, with measurement noise
    x[::8, :2] += (0.5, -0.3)                          # far off the path: saturates
    ref = run.ref[k]
    v = np.zeros((N_POINTS, cfg.state_size))
    v[:, 0] = run.prolongation[k, 0] * (1 + rng.normal(0, 0.02, N_POINTS))
    # a state the controller can hold: fd_state_set clamps a carried input to what the actuators
    # deliver (as fd_init_state does), so the points do too, and both steps start from the same state
    bounds = design.controller_bounds()
    for i, s in enumerate(loop.prolongation_states):
        if s in bounds:
            v[:, i] = np.clip(v[:, i], -bounds[s], bounds[s])
    guard = loop.plant.guard
    if guard is not None and guard.quantity in loop.prolongation_states:
        v[1::16, 0] = 0.0                              # inside the singularity guard
    elif guard is not None:
        x[1::16, loop.plant_states.index(guard.quantity)] = 0.0
    if cfg.outer_order:
        v[:, layout["xi"]] = rng.normal(0, 1e-4, (N_POINTS, layout["xi"].stop - layout["xi"].start))
    y = x[:, [loop.plant_states.index(c) for c in loop.flat_output]]
    v[:, layout["y_last"]] = y + rng.normal(0, 0.001, y.shape)
    v[:, layout["age"]] = 0.0
    v[2::32, layout["y_last"]] += 3.0                  # outliers: a measurement that jumped 3 m
    v[5::64, layout["age"]] = AGE_NEVER                # no measurement yet
    return v, x, ref


def _c_array(name: str, rows) -> str:
    body = ",\n".join("{" + ", ".join(repr(float(x)) for x in row) + "}" for row in rows)
    return f"const double {name}[N_POINTS][{len(rows[0])}] = {{\n{body}}};\n"


def _constants(design) -> dict:
    cfg = design.controller_config()
    outer = cfg.outer
    n = cfg.outer_order
    if n not in (0, 1) or len(cfg.params) > 6:
        raise SystemExit("the baselines implement PD (order 0) and PID (order 1) outer loops")
    gains = derivative_gains(outer)
    c_d = float(np.asarray(outer.Cd).reshape(-1)[0]) if n else 0.0
    limit = cfg.integral_limit
    consts = {"HAND_N": n, "HAND_DD": float(np.asarray(outer.Dd).reshape(-1)[0]),
              "HAND_K1": gains[0], "HAND_K2": gains[1] if len(gains) > 1 else 0.0,
              "HAND_FLOOR": cfg.guard_floor, "HAND_DIR": float(cfg.direction), "HAND_BIG": OVERFLOW_LIMIT,
              "HAND_TS": cfg.sample_time, "HAND_SPEED": cfg.flat_speed_bound, "HAND_MARGIN": cfg.jump_margin,
              "HAND_AGE_NEVER": AGE_NEVER, "HAND_LIM": float(cfg.ranges.high[0]),
              "HAND_ZMAX": float(next(iter(cfg.carried_bounds.values()))),
              "HAND_AD": float(np.asarray(outer.Ad).reshape(-1)[0]) if n else 0.0,
              "HAND_BD": float(np.asarray(outer.Bd).reshape(-1)[0]) if n else 0.0, "HAND_CD": c_d,
              "HAND_XI_MAX": (limit / abs(c_d) if n and c_d and limit is not None else math.inf)}
    consts.update({f"HAND_P{i}": v for i, v in enumerate(cfg.params)})
    return consts


def _define(value) -> str:
    if isinstance(value, int):
        return str(value)
    return "HUGE_VAL" if value == math.inf else f"({float(value)!r})"


def _bench(name: str, design) -> dict:
    build = BUILD / name
    export_c(design, build / "export", allow_uncertified=True)
    build.mkdir(parents=True, exist_ok=True)
    v, x, ref = _points(design, np.random.default_rng(5))
    header = "".join(f"#define {k} {_define(val)}\n" for k, val in _constants(design).items())
    (build / "hand.h").write_text(HAND_H)
    (build / "hand.c").write_text(header + HAND_COMMON + HAND[design.model.name])
    (build / "hand_inline.c").write_text("#define HAND_INLINE_MINMAX 1\n" + header + HAND_COMMON
                                         + HAND[design.model.name])
    (build / "hand_io.c").write_text(header + HAND_IO)
    (build / "points.h").write_text(f"#define N_POINTS {N_POINTS}\nextern const double V0[N_POINTS][{v.shape[1]}];\n"
                                    f"extern const double X[N_POINTS][{x.shape[1]}];\n"
                                    f"extern const double REF[N_POINTS][{ref.shape[1]}];\n")
    (build / "points.c").write_text('#include "points.h"\n' + _c_array("V0", v) + _c_array("X", x)
                                    + _c_array("REF", ref))
    (build / "main.c").write_text("#define REPS 41\n#define LOOPS 100\n" + MAIN_C)
    inc = ["-I", str(build / "export"), "-I", str(build)]
    objs = {}
    for src in [build / "export" / "fd_controller_gen.c", build / "export" / "flatdesign_controller.c",
                build / "hand.c", build / "hand_inline.c", build / "hand_io.c", build / "points.c",
                build / "main.c"]:
        objs[src.stem] = build / f"{src.stem}.o"
        subprocess.run(["cc", *CFLAGS, *inc, "-c", str(src), "-o", str(objs[src.stem])], check=True)
    exe = build / "bench"
    subprocess.run(["cc", *map(str, objs.values()), "-lm", "-o", str(exe)], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    ns_fd, ns_hand, diff = (float(t) for t in out[:3])
    mismatch, n_sat, n_guard, n_out, n_bad, n_wild = (int(t) for t in out[3:9])
    ratio, ns_inline, ratio_inline = float(out[9]), float(out[10]), float(out[11])
    return {
        "plant": design.model.name,
        "fd_step_ns": round(ns_fd, 2),
        "hand_written_ns": round(ns_hand, 2),
        "ratio": round(ratio, 3),  # median over repetitions of the ratio within each
        "hand_written_inline_min_max_ns": round(ns_inline, 2),
        "ratio_to_inline_min_max": round(ratio_inline, 3),
        "max_diff_actuators_and_state": diff,
        "mismatches": mismatch,
        "points_saturated": n_sat, "points_in_guard": n_guard, "points_rejected": n_out,
        "wild_inputs_rejected": f"{n_bad}/{n_wild}",
        "size_fd_controller_gen_o_bytes": _size(objs["fd_controller_gen"]),
        "size_flatdesign_controller_o_bytes": _size(objs["flatdesign_controller"]),
        "size_hand_written_o_bytes": _size(objs["hand"]),
    }


def main() -> int:
    if BUILD.exists():
        shutil.rmtree(BUILD)
    cc = subprocess.run(["cc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    figures = {"compiler": f"{cc} {' '.join(CFLAGS)}", "target_ratio_ddwmr": TARGET_RATIO}
    ok = True
    for name, design in _designs().items():
        res = _bench(name, design)
        figures.update({f"{name}_{k}": val for k, val in res.items()})
        ok &= res["max_diff_actuators_and_state"] <= 1e-12 and res["mismatches"] == 0
        ok &= res["wild_inputs_rejected"].split("/")[0] == res["wild_inputs_rejected"].split("/")[1]
        if name in ("pd", "pid"):
            ok &= res["ratio"] <= TARGET_RATIO
    report("c_step", figures)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
