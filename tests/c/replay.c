/* Replay harness for the sanitizer build of an exported controller (double).
 *
 * stdin:  "n initial_speed" then n lines "pose[3] ref[6] dist[2]" (%.17g), the
 *         inputs the controller saw in a Python closed-loop simulation.
 * stdout: n lines "w_R w_L code".
 * It also checks, in C, the bad-input contract (every NaN/Inf position in
 * pose, ref and disturbance, and +-1e308 at every position but the heading,
 * which overflows the command) and reentrancy (two interleaved states), and
 * exits non-zero on any violation. Built with
 *   -fsanitize=address,undefined,float-divide-by-zero -fno-sanitize-recover=all
 * so any undefined behaviour or division by zero aborts the run. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "flatdesign_controller.h"

static int check_bad_inputs(const fd_state *s0, const double *pose, const double *ref)
{
    /* +-1e308 is finite but overflows the command; a heading of 1e308 is a
     * legal angle (finite sin/cos), so slot 2 only gets NaN and Inf. */
    const double bad[5] = {NAN, INFINITY, -INFINITY, 1e308, -1e308};
    int slot, b, i;
    for (slot = 0; slot < 11; ++slot) {
        for (b = 0; b < (slot == 2 ? 3 : 5); ++b) {
            fd_state s = *s0;
            fd_real p[3], r[6], d[2] = {0.0, 0.0}, w[2] = {1.0, 1.0};
            int code;
            for (i = 0; i < 3; ++i) p[i] = pose[i];
            for (i = 0; i < 6; ++i) r[i] = ref[i];
            if (slot < 3) p[slot] = bad[b];
            else if (slot < 9) r[slot - 3] = bad[b];
            else d[slot - 9] = bad[b];
            code = fd_step_disturbed(&s, p, r, d, w);
            if (code != FD_BAD_INPUT || w[0] != 0.0 || w[1] != 0.0
                || memcmp(&s, s0, sizeof s) != 0) {
                fprintf(stderr, "bad-input contract violated at slot %d kind %d\n", slot, b);
                return 1;
            }
        }
    }
    return 0;
}

int main(void)
{
    long n, k;
    double speed;
    fd_state s, twin, other;
    if (scanf("%ld %lf", &n, &speed) != 2 || n < 1) {
        fprintf(stderr, "bad header\n");
        return 2;
    }
    fd_init(&s, speed);
    fd_init(&twin, speed);
    fd_init(&other, -speed);
    for (k = 0; k < n; ++k) {
        double v[11];
        fd_real pose[3], ref[6], dist[2], w[2], w_twin[2], w_other[2];
        int i, code, code_twin;
        for (i = 0; i < 11; ++i) {
            if (scanf("%lf", &v[i]) != 1) {
                fprintf(stderr, "short input at line %ld\n", k);
                return 2;
            }
        }
        for (i = 0; i < 3; ++i) pose[i] = v[i];
        for (i = 0; i < 6; ++i) ref[i] = v[3 + i];
        dist[0] = v[9];
        dist[1] = v[10];
        if (k % 97 == 0 && check_bad_inputs(&s, v, v + 3)) {
            return 3;
        }
        code = fd_step_disturbed(&s, pose, ref, dist, w);
        /* An unrelated controller stepped in between must not interfere. */
        (void)fd_step(&other, pose, ref, w_other);
        code_twin = fd_step_disturbed(&twin, pose, ref, dist, w_twin);
        if (code_twin != code || memcmp(w, w_twin, sizeof w) != 0) {
            fprintf(stderr, "reentrancy violated at line %ld\n", k);
            return 4;
        }
        printf("%.17g %.17g %d\n", w[0], w[1], code);
    }
    return 0;
}
