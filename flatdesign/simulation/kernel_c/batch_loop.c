
/* fd_job, the job of a batch, is declared before this file by flatdesign.simulation.sweeps.spec.job_declaration
   (generated from the spreads' table, as its ctypes side). */

#define FD_SEED_MAX 9223372036854775807ULL

/* ---------------------------------------------------------------- FD_LANES runs side by side
   Each lane is one run. The closed-loop step (fd_lane_step, or CasADi's scalar C lane by lane) and the
   metrics are vector operations that round exactly as the scalar C they replace; the random draws come
   from each lane's own generators, in their own order (fd_vnormal: every lane at once). */

#define FD_BLOCK 64  /* samples of noise and white disturbance drawn at a time */

/* One run's generators and draws. */
typedef struct {
  long index;
  uint64_t seeds[2];
  fd_pcg64 gn, gd;                       /* noise, disturbance */
  double *scratch;                       /* K x FD_NM: the filtered disturbance of this run */
} fd_lane;

/* The streamed metrics of FD_LANES runs (tracking_metrics' definitions), one run per lane. */
typedef struct {
  fd_v maxe, prev, nrm, pc[FD_NM + 1], peak[FD_NA + 1];
  fd_v hi[FD_NA + 1], lo[FD_NA + 1];          /* largest and least command (-inf, +inf before the first) */
  fd_v mhi[FD_NMON + 1], mlo[FD_NMON + 1];    /* each monitored quantity's largest and least (NaN skipped) */
  fd_v mfirst[FD_NMON + 1];                   /* its first sample outside its range, -1 while within */
  fd_v ss_s, ss_c, iae_s, iae_c, en_s, en_c;   /* Neumaier sums: steady-state error, IAE, energy */
  fd_v last_above, ss_count, nsat;             /* counts as doubles (exact below 2^53) */
  fd_m live, diverged;
} fd_metrics;

FD_INLINE fd_v fd_splat(double x) {
  fd_v v;
  int l;
  for (l = 0; l < FD_LANES; ++l) v[l] = x;
  return v;
}
/* Neumaier's compensated sum (s + c), so the metrics' sums agree with numpy's pairwise ones to ~1e-16
   relative: one step in every lane where m, both branches computed and the right one chosen. */
FD_INLINE void fd_vadd(fd_m m, fd_v *s, fd_v *c, fd_v x) {
  const fd_v t = *s + x;
  const fd_v big = (*s - t) + x, small = (x - t) + *s;
  *c = fd_select(m, *c + fd_select(fd_fabs(*s) >= fd_fabs(x), big, small), *c);
  *s = fd_select(m, t, *s);
}

/* A run's draws (sample_run), its initial state x and plant parameters, its generators and filtered
   disturbance; o: its output row. */
static void fd_lane_start(const fd_job *job, fd_lane *ln, long index, double *o, double *x, double *plant,
                          double *scratch) {
  const long K = job->samples;
  double u[FD_NU], rho, phi, zi[2][FD_NM + 1];
  uint32_t entropy[8];
  fd_pcg64 g;
  fd_bitgen b;
  long k;
  int i, j, n;
  memset(ln, 0, sizeof *ln);
  ln->index = index;
  ln->scratch = scratch;
  /* run_seed_sequence(seed, index): entropy padded to the pool size, then the spawn key (index,) */
  n = fd_words(job->seed, entropy);
  while (n < 4) entropy[n++] = 0u;
  n += fd_words((uint64_t)index, entropy + n);
  fd_pcg64_seed(&g, entropy, n);
  fd_bitgen_of(&b, &g);
  /* sample_run: u = rng.random(2 + angles + physical); seeds = rng.integers(0, SEED_MAX, size=2) */
  random_standard_uniform_fill(&b, FD_NU, u);
  random_bounded_uint64_fill(&b, 0, FD_SEED_MAX - 1, 2, false, ln->seeds);
  for (i = 0; i < FD_NX; ++i) x[i] = job->x0[i];
  rho = job->position_offset * sqrt(u[0]);
  phi = 2.0 * 3.141592653589793 * u[1];
  x[job->flat[0]] += rho * cos(phi);
  if (FD_NM > 1) x[job->flat[FD_NM > 1 ? 1 : 0]] += rho * sin(phi);
  for (j = 0; j < FD_NANG; ++j) x[job->angles[j]] += job->heading_offset * (2 * u[2 + j] - 1);
  for (i = 0; i < FD_NP; ++i) plant[i] = job->plant0[i];
  for (j = 0; j < FD_NPHYS; ++j) {
    long p = job->physical[j];
    plant[p] = job->plant0[p] * (1 + job->mismatch * (2 * u[2 + FD_NANG + j] - 1));
  }
  for (i = 0; i < FD_NX; ++i) o[FD_O_INITIAL_STATE + i] = x[i];
  for (j = 0; j < FD_NPHYS; ++j) o[FD_O_PLANT + j] = plant[job->physical[j]];
  fd_rng_from_int(&ln->gn, ln->seeds[0]);
  fd_rng_from_int(&ln->gd, ln->seeds[1]);
  if (job->dist_mode == 2) {
    /* Disturbance.samples: every white sample first, then the filter's initial state, then lfilter. */
    double g2[2][FD_NM + 1];
    fd_normal_fill(&ln->gd, K * FD_NM, scratch);
    for (i = 0; i < 2; ++i)
      for (j = 0; j < FD_NM; ++j) g2[i][j] = fd_normal(&ln->gd);
    for (i = 0; i < 2; ++i)
      for (j = 0; j < FD_NM; ++j) zi[i][j] = 0.0 + job->fl[2 * i] * g2[0][j] + job->fl[2 * i + 1] * g2[1][j];
    for (j = 0; j < FD_NM; ++j) {
      double z0 = zi[0][j], z1 = zi[1][j];
      for (k = 0; k < K; ++k) {
        double xk = scratch[k * FD_NM + j], yk = z0 + job->fb[0] * xk;
        z0 = z1 + xk * job->fb[1] - yk * job->fa[1];
        z1 = xk * job->fb[2] - yk * job->fa[2];
        scratch[k * FD_NM + j] = yk / job->fsd * job->dist_std[j];
      }
    }
  }
}

/* Row k of the lanes' measurement noise NZ and command disturbance DV (MeasurementNoise.samples and
   Disturbance.samples: one generator each per run, row by row). Noise and white disturbance are drawn
   FD_BLOCK rows at a time into NOISE and WHITE. */
FD_INLINE void fd_signals(const fd_job *job, const fd_lane *lanes, fd_vpcg *gn, fd_vpcg *gd, long k, fd_v *NOISE,
                          fd_v *WHITE, fd_v *NZ, fd_v *DV) {
  const int row = (int)(k % FD_BLOCK);
  int i, j, l;
  if (job->noise_on) {
    if (row == 0) for (i = 0; i < FD_BLOCK * FD_NX; ++i) NOISE[i] = fd_vnormal(gn);
    for (i = 0; i < FD_NX; ++i) NZ[i] = NOISE[row * FD_NX + i] * fd_splat(job->noise_std[i]);
  }
  if (job->dist_mode == 1) {
    if (row == 0) for (i = 0; i < FD_BLOCK * FD_NM; ++i) WHITE[i] = fd_vnormal(gd);
    for (j = 0; j < FD_NM; ++j) DV[j] = WHITE[row * FD_NM + j] * fd_splat(job->dist_std[j]);
  } else if (job->dist_mode == 2) {
    for (j = 0; j < FD_NM; ++j) for (l = 0; l < FD_LANES; ++l) DV[j][l] = lanes[l].scratch[k * FD_NM + j];
  } else if (job->dist_table) {
    for (j = 0; j < FD_NM; ++j) DV[j] = fd_splat(job->dist_table[k * FD_NM + j]);
  }
}

/* The metrics of the states X at t_k, in every live lane. */
FD_INLINE void fd_metrics_before(const fd_job *job, fd_metrics *mt, long k, const fd_v *X) {
  const double *rk = job->ref + FD_NR * k;
  const double Ts = job->sample_time, tk = (double)k * Ts;
  const fd_m live = mt->live;
  const fd_v tol = fd_splat(job->tolerance);
  fd_v e[FD_NM + 1], nrm, s2;
  fd_m above;
  int j;
  for (j = 0; j < FD_NM; ++j) e[j] = X[job->flat[j]] - fd_splat(rk[j]);
  s2 = e[0] * e[0];
  for (j = 1; j < FD_NM; ++j) s2 = s2 + e[j] * e[j];
  {
    int l;
    for (l = 0; l < FD_LANES; ++l) nrm[l] = sqrt(s2[l]);
  }
  if (FD_NM == 2) {
    /* tracking_metrics takes np.hypot. The square root of the sum of squares is within 2^-50 of it
       (relative; 2^-47 is allowed for) where neither square under- or overflows: good for the sums
       (1e-16), not for the maximum, the settling test and the final value, which must be hypot's own. So
       hypot is called where the cheap value could decide one of those (rarely: the error is near its
       maximum or the tolerance), or where a square under- or overflows. */
    const fd_v hi = FD_SPLAT_V(0x1.0000000000020p+0), lo = FD_SPLAT_V(0x1.fffffffffffc0p-1);  /* 1 +- 2^-47 */
    const fd_m exact = ~((s2 >= FD_SPLAT_V(0x1p-1000)) & (s2 <= FD_SPLAT_V(0x1p1000))) | (nrm * hi >= mt->maxe)
                       | ((nrm * hi >= tol) & (nrm * lo <= tol)) | ((fd_m)FD_ZERO - (k == job->samples - 1));
    if (fd_any(live & exact)) {
      int l;
      for (l = 0; l < FD_LANES; ++l) if (exact[l]) nrm[l] = hypot(e[0][l], e[FD_NM - 1][l]);
    }
  }
  mt->nrm = fd_select(live, nrm, mt->nrm);
  mt->maxe = fd_select(live & (nrm > mt->maxe), nrm, mt->maxe);
  for (j = 0; j < FD_NM; ++j) {
    const fd_v a = fd_fabs(e[j]);
    mt->pc[j] = fd_select(live & (a > mt->pc[j]), a, mt->pc[j]);
  }
  above = live & (nrm > tol);
  mt->last_above = fd_select(above, fd_splat((double)k), mt->last_above);
  mt->ss_s = fd_select(above, FD_ZERO, mt->ss_s);
  mt->ss_c = fd_select(above, FD_ZERO, mt->ss_c);
  mt->ss_count = fd_select(above, FD_ZERO, mt->ss_count);
  fd_vadd(live & ~above, &mt->ss_s, &mt->ss_c, nrm);
  mt->ss_count = fd_select(live & ~above, mt->ss_count + FD_ONE, mt->ss_count);
  if (k > 0) fd_vadd(live, &mt->iae_s, &mt->iae_c, fd_splat(tk - (double)(k - 1) * Ts) * (nrm + mt->prev) / FD_TWO);
  mt->prev = fd_select(live, nrm, mt->prev);
}

/* After the step of sample k: actuator peaks and energy, saturation count; a lane whose next state XN is
   not finite has diverged and stops. */
FD_INLINE void fd_metrics_after(const fd_job *job, fd_metrics *mt, long k, const fd_v *ACT, const fd_v *FL,
                                const fd_v *XN) {
  const long K = job->samples;
  const double Ts = job->sample_time, tk = (double)k * Ts;
  const fd_m live = mt->live;
  fd_m finite = ~(fd_m)FD_ZERO;
  int i;
  for (i = 0; i < FD_NA; ++i) {
    const fd_v a = fd_fabs(ACT[i]);
    mt->peak[i] = fd_select(live & (a > mt->peak[i]), a, mt->peak[i]);
    mt->hi[i] = fd_select(live & (ACT[i] > mt->hi[i]), ACT[i], mt->hi[i]);
    mt->lo[i] = fd_select(live & (ACT[i] < mt->lo[i]), ACT[i], mt->lo[i]);
  }
  if (k < K - 1) {
    fd_v a2 = ACT[0] * ACT[0];
    for (i = 1; i < FD_NA; ++i) a2 = a2 + ACT[i] * ACT[i];
    fd_vadd(live, &mt->en_s, &mt->en_c, a2 * fd_splat((double)(k + 1) * Ts - tk));
  }
  mt->nsat = fd_select(live & (FL[0] > FD_SPLAT_V(0.5)), mt->nsat + FD_ONE, mt->nsat);
#if FD_NMON > 0
  {
    int j;
    for (j = 0; j < FD_NMON; ++j) {
      const fd_v q = FL[2 + j];
      const fd_m inside = (q >= fd_splat(fd_mon_low[j])) & (q <= fd_splat(fd_mon_high[j]));  /* NaN: outside */
      mt->mhi[j] = fd_select(live & (q > mt->mhi[j]), q, mt->mhi[j]);
      mt->mlo[j] = fd_select(live & (q < mt->mlo[j]), q, mt->mlo[j]);
      mt->mfirst[j] = fd_select(live & ~inside & (mt->mfirst[j] < FD_ZERO), fd_splat((double)k), mt->mfirst[j]);
    }
  }
#endif
  for (i = 0; i < FD_NX; ++i) finite &= (XN[i] - XN[i]) == FD_ZERO;  /* false for inf and NaN */
  mt->diverged |= live & ~finite;
  mt->live &= finite;
}

/* The largest fraction of its range [low, high] an actuator used, from its largest and least command:
   max |a - c| / h with c = (low + high) / 2, h = (high - low) / 2 (ActuatorRanges.fraction). For |a| <= L
   (c = 0, h = L exactly) it is max(hi, -lo) / L, the peak over the limit, to the bit. */
static double fd_range_fraction(double hi, double lo, double low, double high) {
  const double c = 0.5 * (low + high), h = 0.5 * (high - low);
  const double up = (hi - c) / h, down = (c - lo) / h;
  return up > down ? up : down;
}

/* Lane l's metrics into its output row o and bits io. */
static void fd_lane_finish(const fd_job *job, const fd_lane *ln, const fd_metrics *mt, int l, double *o,
                           int64_t *io) {
  const long K = job->samples;
  const double Ts = job->sample_time;
  const int diverged = mt->diverged[l] != 0;
  int i, j, respected = 1;
  if (diverged) {
    /* a diverged run's metrics are undefined (null in the records), but for the saturation count */
    const double nan = NAN;
    o[FD_O_MAX_ERROR_M] = nan;
    for (j = 0; j < FD_NM; ++j) o[FD_O_MAX_ERROR_PER_CHANNEL_M + j] = nan;
    o[FD_O_SETTLING_TIME_S] = nan;
    o[FD_O_STEADY_STATE_MEAN_ERROR_M] = nan;
    for (i = 0; i < FD_NA; ++i) o[FD_O_PEAK_ACTUATORS + i] = nan;
    o[FD_O_MAX_ACTUATOR_FRACTION] = nan;
    o[FD_O_IAE_M_S] = nan;
    o[FD_O_ACTUATOR_ENERGY] = nan;
#if FD_NMON > 0
    for (j = 0; j < FD_NMON; ++j)
      o[FD_O_MONITORED_MIN + j] = o[FD_O_MONITORED_MAX + j] = o[FD_O_MONITORED_FIRST_VIOLATION_S + j] = nan;
#endif
    respected = 0;
  } else {
    double frac = fd_range_fraction(mt->hi[0][l], mt->lo[0][l], job->limit_low[0], job->limit_high[0]);
    for (i = 1; i < FD_NA; ++i) {
      const double f = fd_range_fraction(mt->hi[i][l], mt->lo[i][l], job->limit_low[i], job->limit_high[i]);
      if (f > frac) frac = f;
    }
    for (i = 0; i < FD_NA; ++i)
      if (!(mt->hi[i][l] <= job->limit_high[i] && mt->lo[i][l] >= job->limit_low[i])) respected = 0;
    o[FD_O_MAX_ERROR_M] = mt->maxe[l];
    for (j = 0; j < FD_NM; ++j) o[FD_O_MAX_ERROR_PER_CHANNEL_M + j] = mt->pc[j][l];
    o[FD_O_SETTLING_TIME_S] = mt->last_above[l] >= 0 ? mt->last_above[l] * Ts : 0.0;
    o[FD_O_STEADY_STATE_MEAN_ERROR_M] = mt->ss_count[l] > 0 ? (mt->ss_s[l] + mt->ss_c[l]) / mt->ss_count[l] : NAN;
    for (i = 0; i < FD_NA; ++i) o[FD_O_PEAK_ACTUATORS + i] = mt->peak[i][l];
    o[FD_O_MAX_ACTUATOR_FRACTION] = frac;
    o[FD_O_IAE_M_S] = K > 1 ? mt->iae_s[l] + mt->iae_c[l] : 0.0;
    o[FD_O_ACTUATOR_ENERGY] = mt->en_s[l] + mt->en_c[l];
#if FD_NMON > 0
    for (j = 0; j < FD_NMON; ++j) {
      const int seen = mt->mlo[j][l] <= mt->mhi[j][l];  /* some value was not NaN */
      o[FD_O_MONITORED_MIN + j] = seen ? mt->mlo[j][l] : NAN;
      o[FD_O_MONITORED_MAX + j] = seen ? mt->mhi[j][l] : NAN;
      o[FD_O_MONITORED_FIRST_VIOLATION_S + j] = mt->mfirst[j][l] >= 0 ? mt->mfirst[j][l] * Ts : NAN;
      if (mt->mfirst[j][l] >= 0) respected = 0;  /* bit 4: every limit, actuators and monitored */
    }
#endif
  }
  o[FD_O_SATURATED_FRACTION] = mt->nsat[l] / (double)K;
  io[0] = ln->index;
  io[1] = (int64_t)ln->seeds[0];
  io[2] = (int64_t)ln->seeds[1];
  io[3] = (diverged ? 1 : 0) | (!diverged && mt->nrm[l] <= job->tolerance ? 2 : 0) | (respected ? 4 : 0);
}

#ifndef FD_LANE_STEP
/* No lane form of the step (an operation outside lane_codegen.LANE_OPS): CasADi's scalar C, lane by lane. */
static int fd_lanes_of_scalar(const fd_v *const *arg, fd_v *const *res) {
  static const int nin[6] = {FD_NS, FD_NX, FD_NR, FD_NX, FD_NM, FD_NP}, nout[4] = {FD_NS, FD_NX, FD_NA, FD_NFL};
  const casadi_real *sarg[FD_SZ_ARG + 1];
  casadi_real *sres[FD_SZ_RES + 1];
  casadi_int iw[FD_SZ_IW + 1];
  casadi_real w[FD_SZ_W + 1];
  double in[6][FD_NR + FD_NS + FD_NX + FD_NM + FD_NP + 1], out[4][FD_NS + FD_NX + FD_NA + FD_NFL + 1];
  int l, i, j;
  for (l = 0; l < FD_LANES; ++l) {
    for (i = 0; i < 6; ++i) { for (j = 0; j < nin[i]; ++j) in[i][j] = arg[i][j][l]; sarg[i] = in[i]; }
    for (i = 0; i < 4; ++i) sres[i] = out[i];
    if (FD_FUNC(sarg, sres, iw, w, 0)) return 1;
    for (i = 0; i < 4; ++i) for (j = 0; j < nout[i]; ++j) res[i][j][l] = out[i][j];
  }
  return 0;
}
#endif

/* Runs start .. start + count - 1, FD_LANES at a time. Returns 0, or 1 + the position of a run whose step
   function failed. out: count x FD_NOUT, iout: count x 4 (index, noise seed, disturbance seed, bits:
   1 diverged, 2 settled, 4 every actuator and monitored limit respected), scratch: FD_LANES x K x FD_NM (the filtered disturbances),
   trace: count x ceil(K/stride) x (1 + FD_NPC) floats or NULL. */
int fd_batch(const fd_job *job, long start, long count, double *out, int64_t *iout, double *scratch,
             float *trace, long stride) {
  const long K = job->samples;
  const long ntrace = stride > 0 ? (K + stride - 1) / stride : 0;
  long first;
  for (first = 0; first < count; first += FD_LANES) {
    fd_lane lanes[FD_LANES];
    fd_metrics mt;
    fd_v X[FD_NX], XN[FD_NX], ST[FD_NS], STN[FD_NS], REF[FD_NR], NZ[FD_NX], DV[FD_NM + 1], PL[FD_NP];
    fd_v ACT[FD_NA + 1], FL[FD_NFL], NOISE[FD_BLOCK * FD_NX], WHITE[FD_BLOCK * FD_NM];
    fd_vpcg gn, gd;  /* every lane's noise and disturbance generators */
    const fd_v *arg[6] = {ST, X, REF, NZ, DV, PL};
    fd_v *const res[4] = {STN, XN, ACT, FL};
    long k;
    int l, i, j;
    /* every lane defined, also those past the batch's end (a copy of its first run, not reported) */
    memset(&mt, 0, sizeof mt);
    memset(XN, 0, sizeof XN); memset(STN, 0, sizeof STN); memset(ACT, 0, sizeof ACT); memset(FL, 0, sizeof FL);
    memset(NZ, 0, sizeof NZ); memset(DV, 0, sizeof DV); memset(&gn, 0, sizeof gn); memset(&gd, 0, sizeof gd);
    mt.last_above = fd_splat(-1.0);
    for (i = 0; i < FD_NA; ++i) {
      mt.hi[i] = fd_splat(-INFINITY);
      mt.lo[i] = fd_splat(INFINITY);
    }
    for (i = 0; i < FD_NMON; ++i) {
      mt.mhi[i] = fd_splat(-INFINITY);
      mt.mlo[i] = fd_splat(INFINITY);
      mt.mfirst[i] = fd_splat(-1.0);
    }
    for (l = 0; l < FD_LANES; ++l) {
      double x[FD_NX], plant[FD_NP], scrap[FD_NOUT];
      const long r = first + l;
      fd_lane_start(job, lanes + l, start + (r < count ? r : first), r < count ? out + FD_NOUT * r : scrap,
                    x, plant, scratch ? scratch + (long)l * K * FD_NM : NULL);
      mt.live[l] = r < count ? -1 : 0;
      for (i = 0; i < FD_NX; ++i) X[i][l] = x[i];
      for (i = 0; i < FD_NP; ++i) PL[i][l] = plant[i];
      for (i = 0; i < FD_NS; ++i) ST[i][l] = job->state0[i];
      fd_vpcg_load(&gn, l, &lanes[l].gn);
      fd_vpcg_load(&gd, l, &lanes[l].gd);
    }
    for (k = 0; k < K; ++k) {
      const double *rk = job->ref + FD_NR * k;
      fd_metrics_before(job, &mt, k, X);
      if (trace && k % stride == 0)
        for (l = 0; l < FD_LANES; ++l) {
          float *tr = trace + ((first + l) * ntrace + k / stride) * (1 + FD_NPC);
          if (!mt.live[l]) continue;
          tr[0] = (float)mt.nrm[l];
          for (j = 0; j < FD_NPC; ++j) tr[1 + j] = (float)X[job->flat[j]][l];
        }
      fd_signals(job, lanes, &gn, &gd, k, NOISE, WHITE, NZ, DV);
      for (j = 0; j < FD_NR; ++j) REF[j] = fd_splat(rk[j]);
#ifdef FD_LANE_STEP
      FD_LANE_STEP(arg, res);
#else
      if (fd_lanes_of_scalar(arg, res)) return (int)(first + 1);
#endif
      fd_metrics_after(job, &mt, k, ACT, FL, XN);
      if (!fd_any(mt.live)) break;
      /* a stopped lane steps on from a finite state, so no NaN slows the others down */
      for (i = 0; i < FD_NX; ++i) X[i] = fd_select(mt.live, XN[i], X[i]);
      for (i = 0; i < FD_NS; ++i) ST[i] = fd_select(mt.live, STN[i], ST[i]);
    }
    for (l = 0; l < FD_LANES && first + l < count; ++l)
      fd_lane_finish(job, lanes + l, &mt, l, out + FD_NOUT * (first + l), iout + 4 * (first + l));
  }
  return 0;
}

int fd_lanes(void) { return FD_LANES; }
