
#include <string.h>
#include <math.h>

/* Runs K samples. ref: K x NR, noise: K x NX or NULL, dist: K x NM or NULL,
   plant: NP, state: NS (in: initial, out: final), states: (K+1) x NX with
   row 0 set by the caller, act: K x NA or NULL, flags: K x FD_NFL or NULL (saturated, singular, then
   each monitored quantity).
   Returns 0, or k+1 when the plant state became non-finite at sample k (the
   run stops there; later rows are left untouched). */
int fd_run(long K, const double* ref, const double* noise, const double* dist,
           const double* plant, double* state, double* states, double* act, double* flags) {
  const casadi_real* arg[FD_SZ_ARG + 1];
  casadi_real* res[FD_SZ_RES + 1];
  casadi_int iw[FD_SZ_IW + 1];
  casadi_real w[FD_SZ_W + 1];
  double state_next[FD_NS + 1], atmp[FD_NA + 1], ftmp[FD_NFL];
  static const double zeros[FD_NX + FD_NM] = {0.0};
  long k;
  int i;
  for (k = 0; k < K; ++k) {
    double* x1 = states + FD_NX * (k + 1);
    arg[0] = state; arg[1] = states + FD_NX * k; arg[2] = ref + FD_NR * k;
    arg[3] = noise ? noise + FD_NX * k : zeros; arg[4] = dist ? dist + FD_NM * k : zeros; arg[5] = plant;
    res[0] = state_next; res[1] = x1;
    res[2] = act ? act + FD_NA * k : atmp; res[3] = flags ? flags + FD_NFL * k : ftmp;
    if (FD_FUNC(arg, res, iw, w, 0)) return (int)(k + 1);
    memcpy(state, state_next, sizeof(double) * FD_NS);
    for (i = 0; i < FD_NX; ++i) if (!isfinite(x1[i])) return (int)(k + 1);
  }
  return 0;
}
