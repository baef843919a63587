/* Replay harness for the sanitizer build of an exported controller (double), any plant.
 *
 * stdin:  "n" then FD_PROLONGATION_STATES start values zeta0, then n lines
 *         "x[FD_PLANT_STATE_SIZE] ref[FD_REF_SIZE] dist[FD_FLAT_OUTPUTS]" (%.17g), the
 *         inputs the controller saw in a Python closed-loop simulation.
 * stdout: n lines "act[FD_ACTUATORS] code".
 * It also checks, in C, the bad-input contract (NaN, +-Inf and +-1e308 at every position of
 * x, ref and the disturbance: 1e308 is finite but overflows, or is an absurd measurement)
 * and reentrancy (two interleaved states), and exits non-zero on any violation. Built with
 *   -fsanitize=address,undefined,float-divide-by-zero -fno-sanitize-recover=all
 * so any undefined behaviour or division by zero aborts the run. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "flatdesign_controller.h"

#define N_IN (FD_PLANT_STATE_SIZE + FD_REF_SIZE + FD_FLAT_OUTPUTS)

static int check_bad_inputs(const fd_state *s0, const double *in)
{
    const double bad[5] = {NAN, INFINITY, -INFINITY, 1e308, -1e308};
    int slot, b, i;
    for (slot = 0; slot < N_IN; ++slot) {
        for (b = 0; b < 5; ++b) {
            fd_state s = *s0;
            fd_real v[N_IN], act[FD_ACTUATORS];
            int code;
            for (i = 0; i < N_IN; ++i) v[i] = in[i];
            for (i = 0; i < FD_ACTUATORS; ++i) act[i] = 1.0;
            v[slot] = bad[b];
            code = fd_step_plant_disturbed(&s, v, v + FD_PLANT_STATE_SIZE, v + FD_PLANT_STATE_SIZE + FD_REF_SIZE,
                                           act);
            for (i = 0; i < FD_ACTUATORS; ++i) {
                if (act[i] != 0.0) code = 99;
            }
            if (code != FD_BAD_INPUT || memcmp(&s, s0, sizeof s) != 0) {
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
    double z[FD_PROLONGATION_STATES + 1];
    fd_real zeta0[FD_PROLONGATION_STATES + 1], zeta_other[FD_PROLONGATION_STATES + 1];
    fd_state s, twin, other;
    int i;
    if (scanf("%ld", &n) != 1 || n < 1) {
        fprintf(stderr, "bad header\n");
        return 2;
    }
    for (i = 0; i < FD_PROLONGATION_STATES; ++i) {
        if (scanf("%lf", &z[i]) != 1) {
            fprintf(stderr, "bad header\n");
            return 2;
        }
        zeta0[i] = z[i];
        zeta_other[i] = -z[i];
    }
    fd_init_state(&s, zeta0);
    fd_init_state(&twin, zeta0);
    fd_init_state(&other, zeta_other);
    for (k = 0; k < n; ++k) {
        double v[N_IN];
        fd_real in[N_IN], act[FD_ACTUATORS], act_twin[FD_ACTUATORS], act_other[FD_ACTUATORS];
        int code, code_twin;
        for (i = 0; i < N_IN; ++i) {
            if (scanf("%lf", &v[i]) != 1) {
                fprintf(stderr, "short input at line %ld\n", k);
                return 2;
            }
            in[i] = v[i];
        }
        if (k % 97 == 0 && check_bad_inputs(&s, v)) {
            return 3;
        }
        code = fd_step_plant_disturbed(&s, in, in + FD_PLANT_STATE_SIZE, in + FD_PLANT_STATE_SIZE + FD_REF_SIZE, act);
        /* An unrelated controller stepped in between must not interfere. */
        (void)fd_step_plant(&other, in, in + FD_PLANT_STATE_SIZE, act_other);
        code_twin = fd_step_plant_disturbed(&twin, in, in + FD_PLANT_STATE_SIZE,
                                            in + FD_PLANT_STATE_SIZE + FD_REF_SIZE, act_twin);
        if (code_twin != code || memcmp(act, act_twin, sizeof act) != 0) {
            fprintf(stderr, "reentrancy violated at line %ld\n", k);
            return 4;
        }
        for (i = 0; i < FD_ACTUATORS; ++i) printf("%.17g ", (double)act[i]);
        printf("%d\n", code);
    }
    return 0;
}
