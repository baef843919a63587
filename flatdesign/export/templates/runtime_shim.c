/* runtime_shim.c - helpers for flatdesign.export.c_runtime (Python ctypes access).
 * Not part of the export: compiled only into the host shared library used for
 * software-in-the-loop tests, so the embedded API stays fd_init/fd_step. */
#include <stddef.h>
#include <string.h>

#include "flatdesign_controller.h"

size_t fdrt_state_size(void);
int fdrt_real_size(void);
int fdrt_state_len(void);
void fdrt_state_get(const fd_state *s, fd_real x[FD_STATE_SIZE]);
void fdrt_state_set(fd_state *s, const fd_real x[FD_STATE_SIZE]);
void fdrt_step_many(int n, const fd_real *x, const fd_real *pose, const fd_real *ref,
                    const fd_real *disturbance, fd_real *x_next, fd_real *wheel, int *code);

size_t fdrt_state_size(void) { return sizeof(fd_state); }

int fdrt_real_size(void) { return (int)sizeof(fd_real); }

int fdrt_state_len(void) { return FD_STATE_SIZE; }

/* Flat view [u, xi_x, xi_y, y_last, age], the layout of the generated step. */
void fdrt_state_get(const fd_state *s, fd_real x[FD_STATE_SIZE])
{
    x[0] = s->u;
#if FD_OUTER_ORDER > 0
    memcpy(x + 1, s->xi[0], sizeof s->xi[0]);
    memcpy(x + 1 + FD_OUTER_ORDER, s->xi[1], sizeof s->xi[1]);
#endif
    x[1 + 2 * FD_OUTER_ORDER] = s->y_last[0];
    x[2 + 2 * FD_OUTER_ORDER] = s->y_last[1];
    x[3 + 2 * FD_OUTER_ORDER] = s->age;
}

void fdrt_state_set(fd_state *s, const fd_real x[FD_STATE_SIZE])
{
    s->u = x[0];
#if FD_OUTER_ORDER > 0
    memcpy(s->xi[0], x + 1, sizeof s->xi[0]);
    memcpy(s->xi[1], x + 1 + FD_OUTER_ORDER, sizeof s->xi[1]);
#endif
    s->y_last[0] = x[1 + 2 * FD_OUTER_ORDER];
    s->y_last[1] = x[2 + 2 * FD_OUTER_ORDER];
    s->age = x[3 + 2 * FD_OUTER_ORDER];
}

/* n independent steps from given states (row-major arrays): one ctypes call
 * checks thousands of points against the CasADi reference. */
void fdrt_step_many(int n, const fd_real *x, const fd_real *pose, const fd_real *ref,
                    const fd_real *disturbance, fd_real *x_next, fd_real *wheel, int *code)
{
    int k;
    fd_state s;
    for (k = 0; k < n; ++k) {
        fdrt_state_set(&s, x + (size_t)k * FD_STATE_SIZE);
        code[k] = fd_step_disturbed(&s, pose + 3 * (size_t)k, ref + 6 * (size_t)k,
                                    disturbance + 2 * (size_t)k, wheel + 2 * (size_t)k);
        fdrt_state_get(&s, x_next + (size_t)k * FD_STATE_SIZE);
    }
}
