/* Closed-loop example for the flatdesign C export: a differential-drive robot
 * (unicycle kinematics, model B) tracks a circle. The plant is simulated in
 * double with RK4 between samples; the controller runs in fd_real.
 *
 * Build: make example (in the export directory), or
 *   cc -std=c99 -O2 -I.. main.c ../flatdesign_controller.c ../fd_controller_gen.c -lm
 * Usage: ./fd_example [duration_s]    (default FD_EXAMPLE_DURATION)
 * make pil runs this program on an emulated Cortex-M4F (see ../pil/Makefile).
 *
 * Output protocol "fd-example 1" (parsed by flatdesign.export.pil), on stdout:
 *   - comment lines start with '#'; the first line is "# fd-example 1", and
 *     "# columns: NAME[UNIT] ..." names the data columns before the first data line;
 *   - data lines: one whitespace-separated number per column, at samples
 *     k = 0, N, 2N, ... (N = FD_EXAMPLE_PRINT_EVERY, 0: none): k, t = k Ts, the
 *     plant state at t, the actuator commands computed from it, then err, the
 *     position error norm at t. double values are printed with %.17g and fd_real
 *     values with FD_REAL_FMT (%.17g, or %.9g with --float): both round-trip;
 *   - the last line of a complete run is the summary: "summary" then NAME=VALUE
 *     fields (samples, final_error and max_error in m, saturated and singular
 *     sample counts).
 * Exit status 0, or 1 on a bad input to fd_step (no summary then) or a
 * non-finite error.
 * Compile-time settings: -DFD_EXAMPLE_DURATION=60 (simulated s),
 * -DFD_EXAMPLE_PRINT_EVERY=10 (samples between data lines). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "flatdesign_controller.h"

#define RADIUS 1.0      /* m, circle radius */
#define SUBSTEPS 10     /* RK4 steps per controller sample */

#ifndef FD_EXAMPLE_DURATION
#define FD_EXAMPLE_DURATION 200.0 /* s, simulated time */
#endif
#ifndef FD_EXAMPLE_PRINT_EVERY
#define FD_EXAMPLE_PRINT_EVERY 0 /* samples between data lines; 0: summary only */
#endif
#if FD_REAL_IS_FLOAT
#define FD_REAL_FMT "%.9g"
#else
#define FD_REAL_FMT "%.17g"
#endif

static void pose_rate(const double q[3], double v, double omega, double dq[3])
{
    dq[0] = v * cos(q[2]);
    dq[1] = v * sin(q[2]);
    dq[2] = omega;
}

/* Holds the wheel speeds over one sample (zero-order hold) and integrates. */
static void plant_step(double q[3], const fd_real wheel[2], double dt)
{
    const double r = (double)FD_WHEEL_RADIUS, d = (double)FD_TRACK_WIDTH;
    const double v = r * ((double)wheel[0] + (double)wheel[1]) / 2.0;
    const double omega = r * ((double)wheel[0] - (double)wheel[1]) / d;
    double k1[3], k2[3], k3[3], k4[3], t[3];
    int i, j;
    for (j = 0; j < SUBSTEPS; ++j) {
        const double h = dt / SUBSTEPS;
        pose_rate(q, v, omega, k1);
        for (i = 0; i < 3; ++i) t[i] = q[i] + 0.5 * h * k1[i];
        pose_rate(t, v, omega, k2);
        for (i = 0; i < 3; ++i) t[i] = q[i] + 0.5 * h * k2[i];
        pose_rate(t, v, omega, k3);
        for (i = 0; i < 3; ++i) t[i] = q[i] + h * k3[i];
        pose_rate(t, v, omega, k4);
        for (i = 0; i < 3; ++i) q[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

int main(int argc, char **argv)
{
    const double ts = (double)FD_SAMPLE_TIME;
    /* A quarter of the wheel-speed limit keeps the example unsaturated. */
    const double speed = 0.25 * (double)FD_WHEEL_SPEED_MAX * (double)FD_WHEEL_RADIUS;
    const double rate = speed / RADIUS;
    const double duration = argc > 1 ? atof(argv[1]) : (double)FD_EXAMPLE_DURATION;
    const long steps = (long)(duration / ts);
    double q[3] = {RADIUS + 0.2, -0.1, 1.3}; /* start off the circle */
    double err = 0.0, err_max = 0.0;
    fd_state state;
    fd_real pose[3], ref[6], wheel[2];
    long k, saturated = 0, singular = 0;

    printf("# fd-example 1\n# circle R=%.2f m, v=%.3f m/s, %s precision, Ts=%g s\n",
           RADIUS, speed, FD_REAL_IS_FLOAT ? "float" : "double", ts);
    printf("# columns: k t[s] x[m] y[m] theta[rad] w_R[rad/s] w_L[rad/s] err[m]\n");
    fd_init(&state, (fd_real)speed);
    for (k = 0; k < steps; ++k) {
        const double t = (double)k * ts, c = cos(rate * t), s = sin(rate * t);
        const double pd[6] = {RADIUS * c, RADIUS * s, -speed * s, speed * c,
                              -speed * rate * c, -speed * rate * s};
        int i, code;
        for (i = 0; i < 3; ++i) pose[i] = (fd_real)q[i];
        for (i = 0; i < 6; ++i) ref[i] = (fd_real)pd[i];
        err = hypot(q[0] - pd[0], q[1] - pd[1]);
        if (err > err_max) err_max = err;
        code = fd_step(&state, pose, ref, wheel);
        if (code == FD_BAD_INPUT) {
            fprintf(stderr, "fd_step: bad input at sample %ld\n", k);
            return 1;
        }
#if FD_EXAMPLE_PRINT_EVERY > 0
        if (k % FD_EXAMPLE_PRINT_EVERY == 0) {
            printf("%ld %.17g %.17g %.17g %.17g " FD_REAL_FMT " " FD_REAL_FMT " %.17g\n", k, t,
                   q[0], q[1], q[2], (double)wheel[0], (double)wheel[1], err);
        }
#endif
        saturated += (code & FD_SATURATED) != 0;
        singular += (code & FD_SINGULAR) != 0;
        plant_step(q, wheel, ts);
    }
    printf("# circle R=%.2f m, v=%.3f m/s, %.1f s: final error %.3e m, max error %.3e m, "
           "saturated %ld, singular %ld samples\n",
           RADIUS, speed, duration, err, err_max, saturated, singular);
    printf("summary samples=%ld final_error=%.17g max_error=%.17g saturated=%ld singular=%ld\n",
           steps, err, err_max, saturated, singular);
    return isfinite(err) ? 0 : 1;
}
