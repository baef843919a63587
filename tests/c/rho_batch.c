/* Batch driver for the generated rho (fdtest_rho, from inner_loop.feedback_function):
 * one ctypes call evaluates many points, so the test compares >= 1e4 points fast. */
#include "fd_test_gen.h"

void fdtest_rho_many(int n, const double *theta, const double *u, const double *a,
                     double *a_t, double *omega);

void fdtest_rho_many(int n, const double *theta, const double *u, const double *a,
                     double *a_t, double *omega)
{
    int k;
    for (k = 0; k < n; ++k) {
        const double *arg[fdtest_rho_SZ_ARG + 1] = {0};
        double *res[fdtest_rho_SZ_RES + 1] = {0};
        casadi_int iw[fdtest_rho_SZ_IW + 1];
        double w[fdtest_rho_SZ_W + 1];
        arg[0] = theta + k;
        arg[1] = u + k;
        arg[2] = a + 2 * k;
        res[0] = a_t + k;
        res[1] = omega + k;
        fdtest_rho(arg, res, iw, w, 0);
    }
}
