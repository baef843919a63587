"""Compiled closed-loop simulation kernel for Monte Carlo sweeps.

One closed-loop sample is a single CasADi SX function composed from the
derived pieces (no formula is written here): the controller step of
:func:`flatdesign.control.controller.controller_step_function` on the
*measured* state ``x + noise``, then one sample of the actuated plant
(:func:`flatdesign.simulation.simulator.plant_step_function`: its exact
held-input flow, or RK4 substeps)
with the actuators held (zero-order hold) and the *plant's* parameters as an
input, so the plant may differ from the controller's model.

CasADi writes that function as C; two small hand-written C loops run it:

* ``fd_run`` -- one simulation over given inputs (:class:`FastKernel`);
* ``fd_batch`` -- a batch of sweep runs (:class:`BatchJob`), entirely in C:
  each run's random draws, with numpy's own algorithms (SeedSequence and
  PCG64 re-implemented bit for bit, numpy's distributions linked from its
  ``libnpyrandom.a``), so they are exactly those of
  :func:`flatdesign.simulation.monte_carlo.sample_run`,
  :meth:`~flatdesign.simulation.noise.MeasurementNoise.samples` and
  :meth:`~flatdesign.simulation.noise.Disturbance.samples`; the closed loop;
  and the metrics, streamed with the definitions of
  :func:`flatdesign.simulation.metrics.tracking_metrics`. Python does no
  work per run.

The library is compiled with the C runtime's flags
(:data:`flatdesign.compile_cache.MATCHING_CFLAGS`: ``-O2 -ffp-contract=off``, the same
roundings as CasADi's virtual machine) plus two that change no result
(:data:`KERNEL_CFLAGS`), through the package's compile cache
(:mod:`flatdesign.compile_cache`: keyed by content, ``$FLATDESIGN_CACHE_DIR``,
safe under concurrent builds), and called via ctypes, which releases the
GIL: threads run simulations on all cores in parallel.

Examples
--------
>>> import numpy as np
>>> from flatdesign.simulation.design import load_design
>>> config = load_design("default").controller_config()
>>> kernel = FastKernel(config)
>>> ref = np.zeros((100, 6)); ref[:, 2] = 0.1; ref[:, 0] = 0.1 * 0.01 * np.arange(100)
>>> out = kernel.run(ref, [0.0, 0.0, 0.0], config.params, initial_prolongation=[0.1])
>>> out.states.shape, bool(abs(out.states[-1, 0] - 0.1) < 1e-9)
((101, 3), True)
"""

from __future__ import annotations

import ctypes
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from flatdesign.compile_cache import MATCHING_CFLAGS, build_shared_from_source
from flatdesign.errors import CompilerError, ParameterError
from flatdesign.validation import check_int, check_substeps

if TYPE_CHECKING:  # CasADi loads lazily, when a kernel is built
    import casadi as ca

__all__ = ["FastKernel", "KernelOutput", "closed_loop_step_function", "kernel_source", "compile_library",
           "BatchJob", "BatchOutput", "batch_fields", "numpy_random_library", "KERNEL_CFLAGS"]

#: The kernel's flags: the C runtime's :data:`~flatdesign.compile_cache.MATCHING_CFLAGS`
#: (``-ffp-contract=off``: the same roundings as CasADi, hence as the simulator) plus two that
#: change no arithmetic. ``-fno-math-errno``: libm need not set ``errno`` (the same values);
#: ``-fno-thread-jumps``: GCC's jump threading duplicates the step's branches and so keeps
#: ``sin(a)`` and ``cos(a)`` apart; without it every pair becomes one ``sincos`` call (glibc's
#: ``sincos`` returns exactly ``sin`` and ``cos``), a fifth of the kernel's time.
KERNEL_CFLAGS = MATCHING_CFLAGS + ("-fno-math-errno", "-fno-thread-jumps")
_FUNC = "fd_closed_loop_step"
_LOCK = threading.Lock()
_LIBS: dict = {}
_DP = ctypes.POINTER(ctypes.c_double)


def closed_loop_step_function(config, substeps: int | None = None) -> ca.Function:
    """One sample of the closed loop as a CasADi function.

    ``fd_closed_loop_step(state, x, ref, noise, disturbance, plant) ->
    (state_next, x_next, actuators, flags)`` where ``x`` is the true plant
    state at ``t_k``, ``noise`` (``n_x``) is added to it before the controller
    sees it, ``disturbance`` (``m``) is the command disturbance of Fig. 12 and
    ``plant`` the plant's true parameters (``FlatPlant.parameters``).

    Parameters
    ----------
    config : flatdesign.control.controller.ControllerConfig
    substeps : int or None
        How the plant is stepped (:func:`~flatdesign.simulation.simulator.plant_step_function`):
        None (the accurate simulator's default) for the plant's exact
        held-input flow when it has one, else 4 RK4 steps; an integer for
        that many RK4 steps of length ``Ts / substeps``.

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> f = closed_loop_step_function(load_design("default").controller_config())
    >>> f.name_out()
    ['state_next', 'x_next', 'actuators', 'flags']
    """
    import casadi as ca

    from flatdesign.simulation.simulator import plant_step_function
    substeps = check_substeps(substeps)
    loop = config.inner
    step = config.step_function
    # The accurate simulator's own plant step: the same arithmetic, not a copy.
    plant_step = plant_step_function(config.model, config.sample_time, substeps)
    state = ca.SX.sym("state", config.state_size)
    x = ca.SX.sym("x", len(loop.plant_states))
    ref = ca.SX.sym("ref", loop.reference_size)
    noise = ca.SX.sym("noise", len(loop.plant_states))
    dist = ca.SX.sym("disturbance", loop.flat_dimension)
    plant = ca.SX.sym("plant", len(loop.parameters))
    # An invalid step already gives state_next = state (but for the plausibility counter) and zero
    # actuators/flags: the plant coasts one sample with stopped actuators, as with the C controller.
    state_next, act, flags, _, _ = step(state, x + noise, ref, dist)
    x_next = plant_step(x, act, plant)
    # Common-subexpression elimination only shares identical nodes: same
    # operations, same rounding, fewer sin/cos calls in the generated C.
    outs = ca.cse([state_next, x_next, act, flags[0:2]])
    return ca.Function(_FUNC, [state, x, ref, noise, dist, plant], outs,
                       ["state", "x", "ref", "noise", "disturbance", "plant"],
                       ["state_next", "x_next", "actuators", "flags"])


# The time loop is deliberately tiny: everything model-specific is in the
# generated function, so this C never needs to change with the derivation.
_LOOP_C = r"""
#include <string.h>
#include <math.h>

/* Runs K samples. ref: K x NR, noise: K x NX or NULL, dist: K x NM or NULL,
   plant: NP, state: NS (in: initial, out: final), states: (K+1) x NX with
   row 0 set by the caller, act: K x NA or NULL, flags: K x 2 or NULL.
   Returns 0, or k+1 when the plant state became non-finite at sample k (the
   run stops there; later rows are left untouched). */
int fd_run(long K, const double* ref, const double* noise, const double* dist,
           const double* plant, double* state, double* states, double* act, double* flags) {
  const casadi_real* arg[FD_SZ_ARG + 1];
  casadi_real* res[FD_SZ_RES + 1];
  casadi_int iw[FD_SZ_IW + 1];
  casadi_real w[FD_SZ_W + 1];
  double state_next[FD_NS + 1], atmp[FD_NA + 1], ftmp[2];
  static const double zeros[FD_NX + FD_NM] = {0.0};
  long k;
  int i;
  for (k = 0; k < K; ++k) {
    double* x1 = states + FD_NX * (k + 1);
    arg[0] = state; arg[1] = states + FD_NX * k; arg[2] = ref + FD_NR * k;
    arg[3] = noise ? noise + FD_NX * k : zeros; arg[4] = dist ? dist + FD_NM * k : zeros; arg[5] = plant;
    res[0] = state_next; res[1] = x1;
    res[2] = act ? act + FD_NA * k : atmp; res[3] = flags ? flags + 2 * k : ftmp;
    if (FD_FUNC(arg, res, iw, w, 0)) return (int)(k + 1);
    memcpy(state, state_next, sizeof(double) * FD_NS);
    for (i = 0; i < FD_NX; ++i) if (!isfinite(x1[i])) return (int)(k + 1);
  }
  return 0;
}
"""

_BATCH_C = r"""
/* ---------------------------------------------------------------- batch of sweep runs
   fd_batch runs the sweep's runs start .. start + count - 1 entirely in C: each run's random draws
   (numpy's SeedSequence and PCG64, re-implemented bit for bit below, and numpy's own distributions from
   libnpyrandom: uniform, bounded integers, ziggurat normals), its measurement noise and command
   disturbance, the closed loop, and its metrics, streamed sample by sample with the definitions of
   flatdesign.simulation.metrics.tracking_metrics. Nothing is allocated: the caller gives every buffer. */
#include <stdint.h>
#include <stdbool.h>

/* numpy/random/bitgen.h ("must match the declaration"): the interface of numpy's distributions. */
typedef struct fd_bitgen {
  void *state;
  uint64_t (*next_uint64)(void *st);
  uint32_t (*next_uint32)(void *st);
  double (*next_double)(void *st);
  uint64_t (*next_raw)(void *st);
} fd_bitgen;
extern double random_standard_normal(fd_bitgen *bitgen_state);
extern void random_standard_uniform_fill(fd_bitgen *bitgen_state, intptr_t cnt, double *out);
extern void random_bounded_uint64_fill(fd_bitgen *bitgen_state, uint64_t off, uint64_t rng, intptr_t cnt,
                                       bool use_masked, uint64_t *out);

/* numpy's PCG64 (XSL-RR 128/64, pcg64.h): state advanced, then output. */
typedef unsigned __int128 fd_u128;
typedef struct { fd_u128 state, inc; int has_uint32; uint32_t uinteger; } fd_pcg64;
#define FD_PCG_MULT ((((fd_u128)2549297995355413924ULL) << 64) + 4865540595714422341ULL)

static inline uint64_t fd_pcg64_next64(fd_pcg64 *g) {
  uint64_t x;
  unsigned rot;
  g->state = g->state * FD_PCG_MULT + g->inc;
  x = ((uint64_t)(g->state >> 64)) ^ (uint64_t)g->state;
  rot = (unsigned)(g->state >> 122);
  return (x >> rot) | (x << ((-rot) & 63u));
}
static uint64_t fd_next_uint64(void *st) { return fd_pcg64_next64((fd_pcg64 *)st); }
static uint32_t fd_next_uint32(void *st) {
  fd_pcg64 *g = (fd_pcg64 *)st;
  uint64_t next;
  if (g->has_uint32) { g->has_uint32 = 0; return g->uinteger; }
  next = fd_pcg64_next64(g);
  g->has_uint32 = 1;
  g->uinteger = (uint32_t)(next >> 32);
  return (uint32_t)(next & 0xffffffffULL);
}
static double fd_next_double(void *st) {
  return (double)(fd_pcg64_next64((fd_pcg64 *)st) >> 11) * (1.0 / 9007199254740992.0);
}

/* numpy's SeedSequence (bit_generator.pyx): entropy words -> pool of 4 -> generate_state(4, uint64). */
static uint32_t fd_hashmix(uint32_t value, uint32_t *hash_const) {
  value ^= *hash_const;
  *hash_const *= 0x931e8875u;
  value *= *hash_const;
  value ^= value >> 16;
  return value;
}
static uint32_t fd_mix(uint32_t x, uint32_t y) {
  uint32_t result = 0xca01f9ddu * x - 0x4973f715u * y;
  result ^= result >> 16;
  return result;
}
/* numpy's _int_to_uint32_array: 0 -> [0], else 32-bit words, least significant first. */
static int fd_words(uint64_t value, uint32_t *out) {
  int n = 0;
  if (value == 0) out[n++] = 0u;
  while (value) { out[n++] = (uint32_t)(value & 0xffffffffULL); value >>= 32; }
  return n;
}
static void fd_pcg64_seed(fd_pcg64 *g, const uint32_t *entropy, int n) {
  uint32_t pool[4], hash_const = 0x43b0d7e5u, hb = 0x8b51f9ddu, words[8];
  uint64_t v[4];
  fd_u128 initstate, initseq;
  int i, j;
  for (i = 0; i < 4; ++i) pool[i] = fd_hashmix(i < n ? entropy[i] : 0u, &hash_const);
  for (i = 0; i < 4; ++i)
    for (j = 0; j < 4; ++j)
      if (i != j) pool[j] = fd_mix(pool[j], fd_hashmix(pool[i], &hash_const));
  for (i = 4; i < n; ++i)
    for (j = 0; j < 4; ++j) pool[j] = fd_mix(pool[j], fd_hashmix(entropy[i], &hash_const));
  for (i = 0; i < 8; ++i) {
    uint32_t d = pool[i % 4];
    d ^= hb;
    hb *= 0x58f38dedu;
    d *= hb;
    d ^= d >> 16;
    words[i] = d;
  }
  for (i = 0; i < 4; ++i) v[i] = (uint64_t)words[2 * i] | ((uint64_t)words[2 * i + 1] << 32);
  /* pcg64_set_seed: seed = (v0 << 64) + v1, inc = (v2 << 64) + v3; pcg_setseq_128_srandom_r */
  initstate = (((fd_u128)v[0]) << 64) + v[1];
  initseq = (((fd_u128)v[2]) << 64) + v[3];
  g->state = 0;
  g->inc = (initseq << 1) | 1u;
  g->state = g->state * FD_PCG_MULT + g->inc;
  g->state += initstate;
  g->state = g->state * FD_PCG_MULT + g->inc;
  g->has_uint32 = 0;
  g->uinteger = 0;
}
/* default_rng(seed) for an integer seed */
static void fd_rng_from_int(fd_pcg64 *g, uint64_t seed) {
  uint32_t w[2];
  int n = fd_words(seed, w);
  fd_pcg64_seed(g, w, n);
}
static void fd_bitgen_of(fd_bitgen *b, fd_pcg64 *g) {
  b->state = g;
  b->next_uint64 = fd_next_uint64;
  b->next_uint32 = fd_next_uint32;
  b->next_double = fd_next_double;
  b->next_raw = fd_next_uint64;
}

/* Neumaier's compensated sum: the metrics' sums agree with numpy's pairwise ones to ~1e-16 relative. */
typedef struct { double s, c; } fd_sum;
static void fd_add(fd_sum *a, double x) {
  double t = a->s + x;
  if (fabs(a->s) >= fabs(x)) a->c += (a->s - t) + x; else a->c += (x - t) + a->s;
  a->s = t;
}
static double fd_total(const fd_sum *a) { return a->s + a->c; }

/* Keep in step with BatchJob._Job (ctypes) in fast_kernel.py. */
typedef struct {
  long samples;                 /* K */
  double sample_time, tolerance;
  uint64_t seed;
  double position_offset, heading_offset, mismatch;
  const double *x0;             /* FD_NX nominal plant state */
  const double *state0;         /* FD_NS initial controller state */
  const double *plant0;         /* FD_NP nominal plant parameters */
  const long *flat;             /* FD_NM indices of the flat output in x */
  const long *angles;           /* FD_NANG indices of the angles in x */
  const long *physical;         /* FD_NPHYS indices of the physical parameters in the plant vector */
  int noise_on;
  const double *noise_std;      /* FD_NX */
  int dist_mode;                /* 0: dist_table (K x FD_NM), 1: white Gaussian, 2: filtered Gaussian */
  const double *dist_std;       /* FD_NM */
  const double *dist_table;
  double fb[3], fa[3], fl[4], fsd;  /* Butterworth b, a; Cholesky factor of its stationary state; sqrt(variance) */
  const double *limits;         /* FD_NA */
  const double *ref;            /* K x FD_NR */
} fd_job;

#define FD_SEED_MAX 9223372036854775807ULL

/* Returns 0, or 1 + the position of a run whose step function failed. out: count x FD_NOUT,
   iout: count x 4 (index, noise seed, disturbance seed, bits: 1 diverged, 2 settled, 4 limit respected),
   scratch: K x FD_NM (the filtered disturbance of one run), trace: count x ceil(K/stride) x (1 + FD_NPC)
   floats or NULL. */
int fd_batch(const fd_job *job, long start, long count, double *out, int64_t *iout, double *scratch,
             float *trace, long stride) {
  const casadi_real *arg[FD_SZ_ARG + 1];
  casadi_real *res[FD_SZ_RES + 1];
  casadi_int iw[FD_SZ_IW + 1];
  casadi_real w[FD_SZ_W + 1];
  const long K = job->samples;
  const double Ts = job->sample_time, tol = job->tolerance;
  const long ntrace = stride > 0 ? (K + stride - 1) / stride : 0;
  long r;
  for (r = 0; r < count; ++r) {
    const long index = start + r;
    double *o = out + FD_NOUT * r;
    double x[FD_NX], xn[FD_NX], st[FD_NS], stn[FD_NS], act[FD_NA + 1], fl2[2], nz[FD_NX], dv[FD_NM + 1];
    double plant[FD_NP], u[FD_NU], maxe = 0.0, pc[FD_NM + 1], peak[FD_NA + 1], prev = 0.0, nrm = 0.0;
    double rho, phi, zi[2][FD_NM + 1];
    uint32_t entropy[8];
    uint64_t seeds[2];
    fd_pcg64 g, gn, gd;
    fd_bitgen b, bn, bd;
    fd_sum ss = {0.0, 0.0}, iae = {0.0, 0.0}, energy = {0.0, 0.0};
    long k, last_above = -1, ss_count = 0, nsat = 0, processed = 0;
    int i, j, n, diverged = 0, respected = 1;
    /* run_seed_sequence(seed, index): entropy padded to the pool size, then the spawn key (index,) */
    n = fd_words(job->seed, entropy);
    while (n < 4) entropy[n++] = 0u;
    n += fd_words((uint64_t)index, entropy + n);
    fd_pcg64_seed(&g, entropy, n);
    fd_bitgen_of(&b, &g);
    /* sample_run: u = rng.random(2 + angles + physical); seeds = rng.integers(0, SEED_MAX, size=2) */
    random_standard_uniform_fill(&b, FD_NU, u);
    random_bounded_uint64_fill(&b, 0, FD_SEED_MAX - 1, 2, false, seeds);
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
    fd_rng_from_int(&gn, seeds[0]);
    fd_bitgen_of(&bn, &gn);
    fd_rng_from_int(&gd, seeds[1]);
    fd_bitgen_of(&bd, &gd);
    if (job->dist_mode == 2) {
      /* Disturbance.samples: every white sample first, then the filter's initial state, then lfilter. */
      double g2[2][FD_NM + 1];
      for (k = 0; k < K * FD_NM; ++k) scratch[k] = random_standard_normal(&bd);
      for (i = 0; i < 2; ++i)
        for (j = 0; j < FD_NM; ++j) g2[i][j] = random_standard_normal(&bd);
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
    for (i = 0; i < FD_NS; ++i) st[i] = job->state0[i];
    for (j = 0; j < FD_NM; ++j) pc[j] = 0.0;
    for (i = 0; i < FD_NA; ++i) peak[i] = 0.0;
    for (i = 0; i < FD_NX; ++i) nz[i] = 0.0;
    for (j = 0; j < FD_NM; ++j) dv[j] = 0.0;
    for (k = 0; k < K; ++k) {
      const double *rk = job->ref + FD_NR * k;
      const double tk = (double)k * Ts;
      double e[FD_NM + 1];
      /* metrics of the state at t_k (tracking_metrics' definitions) */
      for (j = 0; j < FD_NM; ++j) e[j] = x[job->flat[j]] - rk[j];
      if (FD_NM == 2) {
        nrm = hypot(e[0], e[FD_NM - 1]);
      } else {
        double s2 = e[0] * e[0];
        for (j = 1; j < FD_NM; ++j) s2 += e[j] * e[j];
        nrm = sqrt(s2);
      }
      if (nrm > maxe) maxe = nrm;
      for (j = 0; j < FD_NM; ++j) if (fabs(e[j]) > pc[j]) pc[j] = fabs(e[j]);
      if (nrm > tol) { last_above = k; ss.s = 0.0; ss.c = 0.0; ss_count = 0; }
      else { fd_add(&ss, nrm); ++ss_count; }
      if (k > 0) fd_add(&iae, (tk - (double)(k - 1) * Ts) * (nrm + prev) / 2.0);
      prev = nrm;
      if (trace && k % stride == 0) {
        float *tr = trace + (r * ntrace + k / stride) * (1 + FD_NPC);
        tr[0] = (float)nrm;
        for (j = 0; j < FD_NPC; ++j) tr[1 + j] = (float)x[job->flat[j]];
      }
      /* MeasurementNoise.samples and Disturbance.samples, row k */
      if (job->noise_on)
        for (i = 0; i < FD_NX; ++i) nz[i] = random_standard_normal(&bn) * job->noise_std[i];
      if (job->dist_mode == 1)
        for (j = 0; j < FD_NM; ++j) dv[j] = random_standard_normal(&bd) * job->dist_std[j];
      else if (job->dist_mode == 2)
        for (j = 0; j < FD_NM; ++j) dv[j] = scratch[k * FD_NM + j];
      else if (job->dist_table)
        for (j = 0; j < FD_NM; ++j) dv[j] = job->dist_table[k * FD_NM + j];
      arg[0] = st; arg[1] = x; arg[2] = rk; arg[3] = nz; arg[4] = dv; arg[5] = plant;
      res[0] = stn; res[1] = xn; res[2] = act; res[3] = fl2;
      if (FD_FUNC(arg, res, iw, w, 0)) return (int)(r + 1);
      for (i = 0; i < FD_NA; ++i) if (fabs(act[i]) > peak[i]) peak[i] = fabs(act[i]);
      if (k < K - 1) {
        double a2 = act[0] * act[0];
        for (i = 1; i < FD_NA; ++i) a2 += act[i] * act[i];
        fd_add(&energy, a2 * ((double)(k + 1) * Ts - tk));
      }
      if (fl2[0] > 0.5) ++nsat;
      ++processed;
      for (i = 0; i < FD_NX; ++i) if (!isfinite(xn[i])) diverged = 1;
      if (diverged) break;
      memcpy(st, stn, sizeof st);
      memcpy(x, xn, sizeof x);
    }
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
      respected = 0;
    } else {
      double frac = peak[0] / job->limits[0];
      for (i = 1; i < FD_NA; ++i) if (peak[i] / job->limits[i] > frac) frac = peak[i] / job->limits[i];
      for (i = 0; i < FD_NA; ++i) if (!(peak[i] <= job->limits[i])) respected = 0;
      o[FD_O_MAX_ERROR_M] = maxe;
      for (j = 0; j < FD_NM; ++j) o[FD_O_MAX_ERROR_PER_CHANNEL_M + j] = pc[j];
      o[FD_O_SETTLING_TIME_S] = last_above >= 0 ? (double)last_above * Ts : 0.0;
      o[FD_O_STEADY_STATE_MEAN_ERROR_M] = ss_count ? fd_total(&ss) / (double)ss_count : NAN;
      for (i = 0; i < FD_NA; ++i) o[FD_O_PEAK_ACTUATORS + i] = peak[i];
      o[FD_O_MAX_ACTUATOR_FRACTION] = frac;
      o[FD_O_IAE_M_S] = K > 1 ? fd_total(&iae) : 0.0;
      o[FD_O_ACTUATOR_ENERGY] = fd_total(&energy);
    }
    o[FD_O_SATURATED_FRACTION] = (double)nsat / (double)K;
    (void)processed;
    iout[4 * r] = index;
    iout[4 * r + 1] = (int64_t)seeds[0];
    iout[4 * r + 2] = (int64_t)seeds[1];
    iout[4 * r + 3] = (diverged ? 1 : 0) | (!diverged && nrm <= tol ? 2 : 0) | (respected ? 4 : 0);
  }
  return 0;
}
"""


def batch_fields(config) -> tuple:
    """``(name, width)`` of the per-run numbers ``fd_batch`` writes, in order (one source for C and Python).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> dict(batch_fields(load_design("default").controller_config()))["plant"]
    2
    """
    loop = config.inner
    physical = [p for p in config.model.parameters if p.kind == "physical"]
    return (("initial_state", len(loop.plant_states)), ("plant", len(physical)), ("max_error_m", 1),
            ("max_error_per_channel_m", loop.flat_dimension), ("settling_time_s", 1),
            ("steady_state_mean_error_m", 1), ("peak_actuators", len(loop.actuators)),
            ("max_actuator_fraction", 1), ("saturated_fraction", 1), ("iae_m_s", 1), ("actuator_energy", 1))


def _structure(config) -> dict:
    """Index lists of the plant the batch draws depend on: flat output, angles, physical parameters."""
    plant = config.model.plant
    keys = list(config.model.parameter_keys)
    return {"flat": [plant.state.index(c) for c in plant.flat_output],
            "angles": [i for i, s in enumerate(plant.state) if s in set(plant.angles)],
            "physical": [keys.index(p.key) for p in config.model.parameters if p.kind == "physical"]}


def kernel_source(config, substeps: int | None = None) -> str:
    """C source of the closed-loop kernel (generated step + the two loops).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> "fd_run" in kernel_source(load_design("default").controller_config())
    True
    """
    import casadi as ca
    f = closed_loop_step_function(config, substeps)
    # static_aux: CasADi's scalar helpers (fabs, fmin, ...) get internal linkage, so they inline.
    gen = ca.CodeGenerator("fd_kernel.c", {"with_header": False, "casadi_real": "double",
                                           "casadi_int": "long long int", "static_aux": True})
    gen.add(f)
    body = gen.dump()
    structure = _structure(config)
    fields, offset = [], 0
    for name, width in batch_fields(config):
        fields.append(f"#define FD_O_{name.upper()} {offset}\n")
        offset += width
    m = config.inner.flat_dimension
    defines = (f"#define FD_SZ_ARG {f.sz_arg()}\n#define FD_SZ_RES {f.sz_res()}\n"
               f"#define FD_SZ_IW {f.sz_iw()}\n#define FD_SZ_W {f.sz_w()}\n"
               f"#define FD_NS {config.state_size}\n#define FD_FUNC {_FUNC}\n"
               f"#define FD_NX {len(config.inner.plant_states)}\n#define FD_NA {len(config.inner.actuators)}\n"
               f"#define FD_NM {m}\n#define FD_NR {config.inner.reference_size}\n"
               f"#define FD_NP {len(config.inner.parameters)}\n#define FD_NPC {min(m, 2)}\n"
               f"#define FD_NANG {len(structure['angles'])}\n#define FD_NPHYS {len(structure['physical'])}\n"
               f"#define FD_NU (2 + FD_NANG + FD_NPHYS)\n" + "".join(fields) + f"#define FD_NOUT {offset}\n")
    return body + "\n" + defines + _LOOP_C + _BATCH_C


def numpy_random_library() -> Path:
    """numpy's static library of its random distributions (``numpy/random/lib/libnpyrandom.a``).

    The kernel links it, so its normal variates and bounded integers come
    from numpy's own code; the archive's content is part of the cache key.
    """
    path = Path(np.__file__).resolve().parent / "random" / "lib" / "libnpyrandom.a"
    if not path.is_file():
        raise CompilerError(f"numpy: expected its C library of distributions at {path} (numpy >= 1.19 "
                            f"ships it), got no such file: reinstall numpy {np.__version__}")
    return path


def compile_library(source: str, compiler: str | None = None, numpy_random: bool = False) -> Path:
    """Compile ``source`` into a shared library through the package's compile cache.

    ``numpy_random`` links numpy's distributions (:func:`numpy_random_library`)
    and compiles with :data:`KERNEL_CFLAGS` (the kernel); otherwise with
    :data:`~flatdesign.compile_cache.MATCHING_CFLAGS`, the C runtime's flags.

    Examples
    --------
    >>> p = compile_library("int fd_answer(void) { return 42; }")
    >>> import ctypes; ctypes.CDLL(str(p)).fd_answer()
    42
    """
    if not numpy_random:
        return build_shared_from_source(source, "fd_kernel", cflags=MATCHING_CFLAGS, cc=compiler)
    return build_shared_from_source(source, "fd_kernel", cflags=KERNEL_CFLAGS, cc=compiler,
                                    libraries=(numpy_random_library(),))


def load_kernel(source: str) -> ctypes.CDLL:
    """The kernel library of ``source``: compiled once (cache), loaded once per process, thread-safe."""
    import hashlib

    from flatdesign.compile_cache import cache_dir
    # Keyed by the cache and the compiler too: a process that switches either builds (or finds) its own.
    key = (hashlib.sha256(source.encode()).hexdigest(), str(cache_dir()), os.environ.get("CC", ""))
    with _LOCK:
        lib = _LIBS.get(key)
        if lib is None:
            lib = ctypes.CDLL(str(compile_library(source, numpy_random=True)))
            lib.fd_run.restype = ctypes.c_int
            lib.fd_run.argtypes = [ctypes.c_long] + [_DP] * 8
            lib.fd_batch.restype = ctypes.c_int
            lib.fd_batch.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long, _DP,
                                     ctypes.POINTER(ctypes.c_int64), _DP, ctypes.POINTER(ctypes.c_float),
                                     ctypes.c_long]
            _LIBS[key] = lib
    return lib


@dataclass(frozen=True, eq=False)
class KernelOutput:
    """One kernel run: ``states`` (K+1, n_x) at ``t_k``, ``actuators`` (K, n_act) and ``flags`` (K, 2).

    ``failed_at`` is the sample index where the plant state became non-finite
    (rows after it are NaN), or ``None``.
    """

    states: np.ndarray
    actuators: np.ndarray
    flags: np.ndarray
    final_state: np.ndarray
    failed_at: int | None

    @property
    def poses(self) -> np.ndarray:
        """Older name of :attr:`states` (poses of a wheeled robot)."""
        return self.states

    @property
    def wheels(self) -> np.ndarray:
        """Older name of :attr:`actuators` (wheel speeds)."""
        return self.actuators


def _rows(name, value, width, K, optional=False):
    if value is None and optional:
        return None
    arr = np.ascontiguousarray(value, dtype=float)
    if arr.shape != (K, width):
        raise ParameterError(f"{name}: expected shape ({K}, {width}), got {arr.shape}")
    return arr



def _ptr(arr):
    return None if arr is None else arr.ctypes.data_as(_DP)


class FastKernel:
    """Compiled closed loop for one controller configuration.

    Parameters
    ----------
    config : flatdesign.control.controller.ControllerConfig
        Controller (its gains are compiled in as constants).
    substeps : int or None
        How model B is stepped per sample, as for :func:`closed_loop_step_function`
        (None, the simulator's default: the exact flow when the plant has one).

    Examples
    --------
    >>> from flatdesign.simulation.design import load_design
    >>> FastKernel(load_design("default").controller_config(), substeps=2).substeps
    2
    """

    def __init__(self, config, substeps: int | None = None):
        self.config = config
        self.substeps = check_substeps(substeps)
        self.source = kernel_source(config, self.substeps)
        lib = load_kernel(self.source)
        self.library_path = Path(lib._name)
        self._run = lib.fd_run

    @property
    def sample_time(self) -> float:
        return self.config.sample_time

    def run(self, ref, x0, plant, initial_prolongation=None, noise=None, disturbance=None,
            initial_state=None, record_inputs=True) -> KernelOutput:
        """Simulate ``K = len(ref)`` samples; thread-safe, releases the GIL.

        Parameters
        ----------
        ref : array (K, (r + 1) m)
            The reference jet at ``t_k = k Ts`` (the controller's ``ref`` layout).
        x0 : array (n_x,)
            True initial plant state.
        plant : array
            The plant's true parameters (``FlatPlant.parameters``).
        initial_prolongation : array or float, optional
            Initial prolongation states (e.g. a speed).
        noise, disturbance : arrays (K, n_x), (K, m) or None
            Measurement noise on the state and command disturbance, per sample.
        initial_state : array or None
            Full controller state; overrides ``initial_prolongation``.
        record_inputs : bool
            Return actuators and flags (else they are not stored).
        """
        loop = self.config.inner
        n_x, n_a, m = len(loop.plant_states), len(loop.actuators), loop.flat_dimension
        ref = np.ascontiguousarray(ref, dtype=float)
        if ref.ndim != 2 or ref.shape[1] != loop.reference_size:
            raise ParameterError(f"ref: expected shape (K, {loop.reference_size}), got {ref.shape}")
        K = ref.shape[0]
        noise = _rows("noise", noise, n_x, K, optional=True)
        disturbance = _rows("disturbance", disturbance, m, K, optional=True)
        plant = np.ascontiguousarray(plant, dtype=float).reshape(-1)
        if plant.shape != (len(loop.parameters),) or not np.all(np.isfinite(plant)) or np.any(plant <= 0):
            raise ParameterError(f"plant: expected {len(loop.parameters)} positive finite parameters "
                                 f"({', '.join(self.config.model.parameter_keys)}), got {plant!r}")
        state = (self.config.initial_state(initial_prolongation) if initial_state is None
                 else np.array(initial_state, dtype=float).reshape(-1))
        if state.shape != (self.config.state_size,):
            raise ParameterError(f"initial_state: expected {self.config.state_size} values, got {state.shape}")
        state = np.ascontiguousarray(state)
        states = np.full((K + 1, n_x), np.nan)
        states[0] = np.asarray(x0, dtype=float).reshape(n_x)
        act = np.full((K, n_a), np.nan) if record_inputs else None
        flags = np.zeros((K, 2)) if record_inputs else None
        code = self._run(K, _ptr(ref), _ptr(noise), _ptr(disturbance), _ptr(plant), _ptr(state),
                         _ptr(states), _ptr(act), _ptr(flags))
        failed_at = int(code) - 1 if code else None
        return KernelOutput(states, act, flags, state, failed_at)


# --------------------------------------------------------------------------- batches of sweep runs

_LP = ctypes.POINTER(ctypes.c_long)


class _Job(ctypes.Structure):
    """Mirror of ``fd_job`` in the C source (same order, same types)."""

    _fields_ = [("samples", ctypes.c_long), ("sample_time", ctypes.c_double), ("tolerance", ctypes.c_double),
                ("seed", ctypes.c_uint64), ("position_offset", ctypes.c_double),
                ("heading_offset", ctypes.c_double), ("mismatch", ctypes.c_double),
                ("x0", _DP), ("state0", _DP), ("plant0", _DP), ("flat", _LP), ("angles", _LP), ("physical", _LP),
                ("noise_on", ctypes.c_int), ("noise_std", _DP), ("dist_mode", ctypes.c_int), ("dist_std", _DP),
                ("dist_table", _DP), ("fb", ctypes.c_double * 3), ("fa", ctypes.c_double * 3),
                ("fl", ctypes.c_double * 4), ("fsd", ctypes.c_double), ("limits", _DP), ("ref", _DP)]


#: ``dist_mode`` of :class:`BatchJob`: a fixed table (constant, step, none), white or filtered Gaussian.
DIST_TABLE, DIST_WHITE, DIST_FILTERED = 0, 1, 2


@dataclass(frozen=True, eq=False)
class BatchOutput:
    """What :meth:`BatchJob.run` returns for ``count`` runs.

    ``values`` (count, n) float: the :func:`batch_fields` side by side;
    ``ints`` (count, 4) int64: run index, noise seed, disturbance seed, bits
    (1 diverged, 2 settled, 4 actuator limit respected); ``traces`` (count,
    ceil(K / stride), 1 + min(m, 2)) float32: ``|e|`` and the first two flat
    outputs every ``stride`` samples, or ``None``.
    """

    values: np.ndarray
    ints: np.ndarray
    traces: np.ndarray | None


class BatchJob:
    """Everything needed to run batches of one sweep: the kernel's C source and its numeric inputs.

    Picklable and small (the reference table is its largest part), so a
    cluster ships it to each worker once; a worker compiles the source once
    (:func:`load_kernel`, through its compile cache) and runs any batch of run
    indices. Built by :func:`flatdesign.simulation.monte_carlo.batch_job`;
    the parameters mirror the C struct ``fd_job``.

    Parameters
    ----------
    source : str
        :func:`kernel_source` of the design's controller.
    fields : tuple
        :func:`batch_fields` of that controller.
    seed : int
        The sweep's master seed.
    ref : array (K, (r + 1) m)
        The reference jet at every sample.
    sample_time, tolerance : float
        ``Ts`` and the settling tolerance (m).
    offsets : (position_offset_m, heading_offset_rad, parameter_mismatch)
    x0, state0, plant0, limits : arrays
        Nominal plant state, initial controller state, nominal plant
        parameters, actuator limits.
    structure : dict
        ``flat``, ``angles``, ``physical`` index lists (:func:`_structure`).
    noise_std : array or None
        Measurement noise per state (``None``: no noise drawn).
    dist_mode : int
        :data:`DIST_TABLE`, :data:`DIST_WHITE` or :data:`DIST_FILTERED`.
    dist_std : array
        Disturbance standard deviation per channel.
    dist_table : array (K, m) or None
        The deterministic disturbance of :data:`DIST_TABLE` (``None``: zeros).
    dist_filter : tuple or None
        ``(b, a, L, sqrt(variance))`` of :data:`DIST_FILTERED`.
    """

    def __init__(self, source, fields, seed, ref, sample_time, tolerance, offsets, x0, state0, plant0, limits,
                 structure, noise_std, dist_mode, dist_std, dist_table=None, dist_filter=None):
        self.source = source
        self.fields = tuple(fields)
        self.seed = check_int("seed", seed, 0, 2**63 - 1)
        self.ref = np.ascontiguousarray(ref, dtype=float)
        self.samples = int(self.ref.shape[0])
        self.sample_time, self.tolerance = float(sample_time), float(tolerance)
        self.offsets = tuple(float(v) for v in offsets)
        vec = lambda v: np.ascontiguousarray(np.asarray(v, dtype=float).reshape(-1))  # noqa: E731
        self.x0, self.state0, self.plant0, self.limits = vec(x0), vec(state0), vec(plant0), vec(limits)
        self.structure = {k: np.ascontiguousarray(v, dtype=ctypes.c_long) for k, v in structure.items()}
        self.noise_std = None if noise_std is None else vec(noise_std)
        self.dist_mode = int(dist_mode)
        self.dist_std = vec(dist_std)
        self.dist_table = None if dist_table is None else np.ascontiguousarray(dist_table, dtype=float)
        self.dist_filter = dist_filter
        #: Workers check it: numpy's distributions must be the ones the client's replays use.
        self.numpy_version = np.__version__
        self.width = sum(w for _, w in self.fields)
        self._c = None

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_c"] = None  # pointers into this process's memory
        return state

    def _struct(self):
        if self._c is not None:
            return self._c
        if self.numpy_version != np.__version__:
            raise CompilerError(f"numpy: expected version {self.numpy_version} (the sweep's client) on this "
                                f"worker, got {np.__version__}: the random draws must be numpy's own")
        job = _Job(samples=self.samples, sample_time=self.sample_time, tolerance=self.tolerance, seed=self.seed,
                   position_offset=self.offsets[0], heading_offset=self.offsets[1], mismatch=self.offsets[2],
                   x0=_ptr(self.x0), state0=_ptr(self.state0), plant0=_ptr(self.plant0),
                   flat=self.structure["flat"].ctypes.data_as(_LP),
                   angles=self.structure["angles"].ctypes.data_as(_LP),
                   physical=self.structure["physical"].ctypes.data_as(_LP),
                   noise_on=int(self.noise_std is not None),
                   noise_std=_ptr(self.noise_std) if self.noise_std is not None else None,
                   dist_mode=self.dist_mode, dist_std=_ptr(self.dist_std),
                   dist_table=_ptr(self.dist_table) if self.dist_table is not None else None,
                   limits=_ptr(self.limits), ref=_ptr(self.ref))
        if self.dist_filter is not None:
            b, a, L, sd = self.dist_filter
            job.fb[:] = [float(v) for v in b]
            job.fa[:] = [float(v) for v in a]
            job.fl[:] = [float(v) for v in np.asarray(L, dtype=float).reshape(-1)]
            job.fsd = float(sd)
        lib = load_kernel(self.source)
        object.__setattr__(self, "_c", (job, lib))
        return self._c

    def run(self, start: int, count: int, trace_stride: int | None = None) -> BatchOutput:
        """Runs ``start .. start + count - 1``; thread-safe, releases the GIL.

        Examples
        --------
        >>> from flatdesign.simulation.design import load_design
        >>> from flatdesign.simulation.monte_carlo import SweepSpec, batch_job
        >>> job = batch_job(load_design("default"), 0, SweepSpec(duration=1.0))
        >>> out = job.run(3, 2)
        >>> out.ints[:, 0].tolist(), out.values.shape == (2, job.width)
        ([3, 4], True)
        """
        start = check_int("start", start, 0)
        count = check_int("count", count, 0)
        job, lib = self._struct()
        values = np.empty((count, self.width))
        ints = np.zeros((count, 4), dtype=np.int64)
        scratch = np.empty(self.samples * len(self.dist_std)) if self.dist_mode == DIST_FILTERED else None
        traces = None
        stride = 0
        if trace_stride is not None:
            stride = check_int("trace_stride", trace_stride, 1)
            ntrace = -(-self.samples // stride)
            traces = np.zeros((count, ntrace, 1 + min(len(self.dist_std), 2)), dtype=np.float32)
        if count:
            code = lib.fd_batch(ctypes.byref(job), start, count, _ptr(values),
                                ints.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
                                _ptr(scratch) if scratch is not None else None,
                                traces.ctypes.data_as(ctypes.POINTER(ctypes.c_float)) if traces is not None
                                else None, stride)
            if code:
                raise ParameterError(f"kernel: the closed-loop step failed in run {start + code - 1}")
        return BatchOutput(values, ints, traces)
