/* Every symbol of the DDWMR's C API as exports had it before the generic API: a program
 * written against it must still compile (-Werror) and behave the same (tests/test_c_export.py
 * compares what it prints with the CasADi step). Prints one "NAME VALUE..." line per check. */
#include <math.h>
#include <stddef.h>
#include <stdio.h>

#include "flatdesign_controller.h"

static void show(const char *name, const fd_real *v, int n)
{
    int i;
    printf("%s", name);
    for (i = 0; i < n; ++i) printf(" %.17g", (double)v[i]);
    printf("\n");
}

int main(void)
{
    const double constants[] = {(double)FD_SAMPLE_TIME, (double)FD_WHEEL_RADIUS, (double)FD_TRACK_WIDTH,
                                (double)FD_WHEEL_SPEED_MAX, (double)FD_U_MIN, (double)FD_U_MAX, FD_DIRECTION,
                                FD_OUTER_ORDER, FD_STATE_SIZE};
    const int codes[] = {FD_OK, FD_SATURATED, FD_SINGULAR, FD_BAD_INPUT, FD_REAL_IS_FLOAT};
    fd_state s;
    fd_real pose[3] = {FD_REAL_C(1.7), FD_REAL_C(-0.2), FD_REAL_C(1.5)};
    fd_real ref[6] = {FD_REAL_C(1.5), FD_REAL_C(0.0), FD_REAL_C(0.0), FD_REAL_C(0.15), FD_REAL_C(-0.015),
                      FD_REAL_C(0.0)};
    fd_real dist[2] = {FD_REAL_C(0.01), FD_REAL_C(-0.02)};
    fd_real wheel[2], u[1];
    int code, i;
    printf("constants");
    for (i = 0; i < (int)(sizeof constants / sizeof constants[0]); ++i) printf(" %.17g", constants[i]);
    printf("\ncodes");
    for (i = 0; i < (int)(sizeof codes / sizeof codes[0]); ++i) printf(" %d", codes[i]);
    printf("\nsizes %d %d %d\n", (int)sizeof(fd_real), (int)sizeof(fd_state), (int)offsetof(fd_state, u));
    fd_init(&s, FD_REAL_C(0.1));
    u[0] = s.u;
    show("init", u, 1);
#if FD_OUTER_ORDER > 0
    printf("xi_offset %d\n", (int)offsetof(fd_state, xi));
    s.xi[0][0] = FD_REAL_C(0.01);
    s.xi[1][0] = FD_REAL_C(-0.01);
#endif
    code = fd_step(&s, pose, ref, wheel);
    printf("step %d\n", code);
    show("wheel", wheel, 2);
    u[0] = s.u;
    show("u", u, 1);
    code = fd_step_disturbed(&s, pose, ref, dist, wheel);
    printf("step_disturbed %d\n", code);
    show("wheel_disturbed", wheel, 2);
    pose[0] = (fd_real)NAN;
    code = fd_step(&s, pose, ref, wheel);
    printf("bad %d\n", code);
    show("wheel_bad", wheel, 2);
    fd_init(&s, (fd_real)1e29);
    u[0] = s.u;
    show("init_clamped", u, 1);
    return 0;
}
