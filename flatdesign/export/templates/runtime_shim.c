/* runtime_shim.c - helpers for flatdesign.export.c_runtime (Python ctypes access).
 * Not part of the export: compiled only into the host shared library used for
 * software-in-the-loop tests, so the embedded API stays as exported. */
#include <stddef.h>

#include "flatdesign_controller.h"

size_t fdrt_state_size(void);
int fdrt_real_size(void);
int fdrt_dimensions(int out[8]);
void fdrt_step_many(int n, const fd_real *v, const fd_real *x, const fd_real *ref,
                    const fd_real *disturbance, fd_real *v_next, fd_real *act, int *code);

size_t fdrt_state_size(void) { return sizeof(fd_state); }

int fdrt_real_size(void) { return (int)sizeof(fd_real); }

/* The header's sizes, for the Python side to check against the design. */
int fdrt_dimensions(int out[8])
{
    out[0] = FD_PLANT_STATE_SIZE;
    out[1] = FD_FLAT_OUTPUTS;
    out[2] = FD_ORDER;
    out[3] = FD_REF_SIZE;
    out[4] = FD_ACTUATORS;
    out[5] = FD_PROLONGATION_STATES;
    out[6] = FD_OUTER_ORDER;
    out[7] = FD_STATE_SIZE;
    return 8;
}

/* n independent steps from given states (row-major arrays): one ctypes call
 * checks thousands of points against the CasADi reference. */
void fdrt_step_many(int n, const fd_real *v, const fd_real *x, const fd_real *ref,
                    const fd_real *disturbance, fd_real *v_next, fd_real *act, int *code)
{
    int k;
    fd_state s;
    for (k = 0; k < n; ++k) {
        if (fd_state_set(&s, v + (size_t)k * FD_STATE_SIZE) != FD_OK) { /* as the step: kept, act 0 */
            int i;
            for (i = 0; i < FD_STATE_SIZE; ++i) {
                v_next[(size_t)k * FD_STATE_SIZE + (size_t)i] = v[(size_t)k * FD_STATE_SIZE + (size_t)i];
            }
            for (i = 0; i < FD_ACTUATORS; ++i) {
                act[(size_t)k * FD_ACTUATORS + (size_t)i] = FD_REAL_C(0.0);
            }
            code[k] = FD_BAD_INPUT;
            continue;
        }
        code[k] = fd_step_plant_disturbed(&s, x + (size_t)k * FD_PLANT_STATE_SIZE, ref + (size_t)k * FD_REF_SIZE,
                                          disturbance + (size_t)k * FD_FLAT_OUTPUTS,
                                          act + (size_t)k * FD_ACTUATORS);
        fd_state_get(&s, v_next + (size_t)k * FD_STATE_SIZE);
    }
}
