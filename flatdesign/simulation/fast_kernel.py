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
  work per run. The batch runs :func:`~flatdesign.simulation.lane_codegen.host_lanes`
  runs side by side, one per lane of a vector type: the step from
  :func:`~flatdesign.simulation.lane_codegen.lane_step_source` (CasADi's
  scalar C lane by lane for a step without a lane form), the metrics as
  vector operations, every lane's PCG64 in vector integer arithmetic and the
  ziggurat's first step inline (numpy's own function for the rest); every
  lane rounds as the scalar code, so the records do not depend on the lanes.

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

from flatdesign.compile_cache import MATCHING_CFLAGS, build_shared_from_source, compiler_is_gcc
from flatdesign.errors import CompilerError, ParameterError
from flatdesign.simulation.lane_codegen import host_lanes, lane_cflags, lane_prelude, lane_step_source
from flatdesign.validation import check_int, check_substeps

if TYPE_CHECKING:  # CasADi loads lazily, when a kernel is built
    import casadi as ca

__all__ = ["FastKernel", "KernelOutput", "kernel_revision", "vm_fmin_fmax", "closed_loop_step_function", "kernel_source",
           "compile_library", "BatchJob", "BatchOutput", "batch_fields", "numpy_random_library", "KERNEL_CFLAGS"]

#: The kernel's flags: the C runtime's :data:`~flatdesign.compile_cache.MATCHING_CFLAGS`
#: (``-ffp-contract=off``: the same roundings as CasADi, hence as the simulator) plus two that
#: change no arithmetic. ``-fno-math-errno``: libm need not set ``errno`` (the same values);
#: ``-fno-thread-jumps``: GCC's jump threading duplicates the step's branches and so keeps
#: ``sin(a)`` and ``cos(a)`` apart; without it every pair becomes one ``sincos`` call (glibc's
#: ``sincos`` returns exactly ``sin`` and ``cos``), a fifth of the kernel's time. (A GCC flag: other
#: compilers, such as Clang, get the others only.)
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

_RANDOM_C = r"""
/* ---------------------------------------------------------------- random draws of sweep runs
   fd_batch runs the sweep's runs start .. start + count - 1 entirely in C: each run's random draws
   (numpy's SeedSequence and PCG64, re-implemented bit for bit below, and numpy's own distributions from
   libnpyrandom: uniform, bounded integers, ziggurat normals, whose first step is inline below), its
   measurement noise and command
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

/* ---------------------------------------------------------------- numpy's normal variates, inline
   random_standard_normal (numpy's ziggurat) returns rabs * w[idx] (sign applied) when rabs < k[idx] for
   the first draw r = (rabs << 9 | sign << 8 | idx), 99 % of the time, else goes on drawing. fd_normal takes
   that first step inline, with w and k read off numpy's own function once (fd_init: by feeding it chosen
   draws), and hands every other case to numpy's function with the draw r given back first, so every
   variate is numpy's. */
typedef struct { double w[256]; uint64_t k[256]; int ready; } fd_zig;
static fd_zig fd_ziggurat;  /* written once by fd_init, before any fd_batch; read-only after */

typedef struct { uint64_t first, rest; int calls, doubles; } fd_probe;
static uint64_t fd_probe_u64(void *st) {
  fd_probe *p = (fd_probe *)st;
  return p->calls++ == 0 ? p->first : p->rest;
}
static uint32_t fd_probe_u32(void *st) { return (uint32_t)fd_probe_u64(st); }
static double fd_probe_double(void *st) { ((fd_probe *)st)->doubles++; return 0.5; }
/* numpy's variate for a first draw r, and whether it was taken from r alone */
static double fd_probe_normal(uint64_t r, int *alone) {
  fd_probe p = {r, 1u << 9, 0, 0};  /* later draws: rabs 1, idx 0: a short way out of any loop */
  fd_bitgen b = {&p, fd_probe_u64, fd_probe_u32, fd_probe_double, fd_probe_u64};
  const double x = random_standard_normal(&b);
  *alone = p.calls == 1 && p.doubles == 0;
  return x;
}

int fd_init(void) {
  const uint64_t top = 1ULL << 52;
  int idx, alone;
  if (fd_ziggurat.ready) return 0;
  for (idx = 0; idx < 256; ++idx) {
    uint64_t lo = 1, hi = top;  /* k[idx] = the least rabs not taken alone: in (lo, hi] */
    const double w = fd_probe_normal((1ULL << 9) | (uint64_t)idx, &alone);
    if (!alone) { fd_ziggurat.w[idx] = 0.0; fd_ziggurat.k[idx] = 0; continue; }  /* always numpy's way */
    fd_probe_normal(((top - 1) << 9) | (uint64_t)idx, &alone);
    if (alone) { fd_ziggurat.w[idx] = w; fd_ziggurat.k[idx] = top; continue; }
    while (hi - lo > 1) {
      const uint64_t mid = lo + (hi - lo) / 2;
      fd_probe_normal((mid << 9) | (uint64_t)idx, &alone);
      if (alone) lo = mid; else hi = mid;
    }
    fd_ziggurat.w[idx] = w;
    fd_ziggurat.k[idx] = hi;
  }
  /* check: the inline step reproduces numpy's variate for many first draws */
  {
    fd_pcg64 g;
    int i;
    fd_rng_from_int(&g, 12345u);
    for (i = 0; i < 4096; ++i) {
      const uint64_t r = fd_pcg64_next64(&g), rabs = (r >> 9) & 0x000fffffffffffffULL;
      const int id = (int)(r & 0xff);
      const double x = fd_probe_normal(r, &alone);
      if (alone != (rabs < fd_ziggurat.k[id])) return 1;
      if (alone && x != ((r >> 8) & 1 ? -(double)rabs * fd_ziggurat.w[id] : (double)rabs * fd_ziggurat.w[id]))
        return 2;
    }
  }
  fd_ziggurat.ready = 1;
  return 0;
}

/* numpy's generator for random_standard_normal, with a first draw given back */
typedef struct { fd_pcg64 *g; uint64_t first; int given; } fd_replay;
static uint64_t fd_replay_u64(void *st) {
  fd_replay *p = (fd_replay *)st;
  if (!p->given) { p->given = 1; return p->first; }
  return fd_pcg64_next64(p->g);
}
static uint32_t fd_replay_u32(void *st) { (void)st; return 0u; }  /* not used by the normal variates */
static double fd_replay_double(void *st) {
  return (double)(fd_replay_u64(st) >> 11) * (1.0 / 9007199254740992.0);
}

/* numpy's random_standard_normal from generator g (numpy's Generator.standard_normal, bit for bit) */
static inline double fd_normal(fd_pcg64 *g) {
  const uint64_t r = fd_pcg64_next64(g), rabs = (r >> 9) & 0x000fffffffffffffULL;
  const int idx = (int)(r & 0xff);
  if (rabs < fd_ziggurat.k[idx]) {
    const double x = (double)rabs * fd_ziggurat.w[idx];
    return (r >> 8) & 1 ? -x : x;
  } else {
    fd_replay p = {g, r, 0};
    fd_bitgen b = {&p, fd_replay_u64, fd_replay_u32, fd_replay_double, fd_replay_u64};
    return random_standard_normal(&b);
  }
}
static void fd_normal_fill(fd_pcg64 *g, long n, double *out) {
  long i;
  for (i = 0; i < n; ++i) out[i] = fd_normal(g);
}

"""

# Needs lane_codegen.lane_prelude() before it (the vector types).
_LANE_RANDOM_C = r"""
/* FD_LANES PCG64 generators side by side (one per lane, each numpy's PCG64 exactly: 128-bit state in two
   64-bit halves, the 128-bit multiply from 32-bit partial products) and numpy's normal variates from them
   (the ziggurat's first step in every lane, numpy's own function for the lanes it does not decide). */
typedef unsigned long long fd_u __attribute__((vector_size(8 * FD_LANES)));
typedef struct { fd_u hi, lo, inc_hi, inc_lo; } fd_vpcg;

FD_INLINE fd_u fd_usplat(unsigned long long x) {
  fd_u v;
  int l;
  for (l = 0; l < FD_LANES; ++l) v[l] = x;
  return v;
}
static void fd_vpcg_load(fd_vpcg *v, int l, const fd_pcg64 *g) {
  v->hi[l] = (unsigned long long)(g->state >> 64);
  v->lo[l] = (unsigned long long)g->state;
  v->inc_hi[l] = (unsigned long long)(g->inc >> 64);
  v->inc_lo[l] = (unsigned long long)g->inc;
}
static void fd_vpcg_store(const fd_vpcg *v, int l, fd_pcg64 *g) {
  g->state = ((fd_u128)v->hi[l] << 64) | v->lo[l];
  g->inc = ((fd_u128)v->inc_hi[l] << 64) | v->inc_lo[l];
}
/* (a mod 2^32) (b mod 2^32) in every lane: one unsigned 32x32 -> 64 multiply where the compiler would
   otherwise take a full 64-bit one (GCC does) */
#if FD_LANES == 8 && defined(__AVX512F__)
#include <immintrin.h>
#define FD_MUL32(a, b) ((fd_u)_mm512_mul_epu32((__m512i)(a), (__m512i)(b)))
#elif FD_LANES == 4 && defined(__AVX2__)
#include <immintrin.h>
#define FD_MUL32(a, b) ((fd_u)_mm256_mul_epu32((__m256i)(a), (__m256i)(b)))
#elif FD_LANES == 2 && defined(__SSE2__)
#include <emmintrin.h>
#define FD_MUL32(a, b) ((fd_u)_mm_mul_epu32((__m128i)(a), (__m128i)(b)))
#else
#define FD_MUL32(a, b) (((a) & fd_usplat(0xffffffffULL)) * ((b) & fd_usplat(0xffffffffULL)))
#endif
/* every lane's next 64-bit output (fd_pcg64_next64: state advanced, then output) */
FD_INLINE fd_u fd_vpcg_next(fd_vpcg *v) {
  const unsigned long long mult_hi = 2549297995355413924ULL, mult_lo = 4865540595714422341ULL;
  const fd_u m32 = fd_usplat(0xffffffffULL), b0 = fd_usplat(mult_lo & 0xffffffffULL), b1 = fd_usplat(mult_lo >> 32);
  const fd_u a0 = v->lo & m32, a1 = v->lo >> 32;
  const fd_u p00 = FD_MUL32(a0, b0), p01 = FD_MUL32(a0, b1), p10 = FD_MUL32(a1, b0), p11 = FD_MUL32(a1, b1);
  const fd_u mid = (p00 >> 32) + (p01 & m32) + (p10 & m32);
  const fd_u lo = (mid << 32) | (p00 & m32);
  fd_u hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
  fd_u lo2, x, rot;
  hi += v->hi * fd_usplat(mult_lo) + v->lo * fd_usplat(mult_hi);
  lo2 = lo + v->inc_lo;
  hi = hi + v->inc_hi - (fd_u)(lo2 < lo);  /* the carry: the mask is -1 */
  v->hi = hi;
  v->lo = lo2;
  x = hi ^ lo2;
  rot = hi >> 58;
  return (x >> rot) | (x << ((fd_usplat(0) - rot) & fd_usplat(63)));
}
/* every lane's next standard normal variate (fd_normal, lane by lane) */
FD_INLINE fd_v fd_vnormal(fd_vpcg *v) {
  const fd_u r = fd_vpcg_next(v);
  const fd_u idx = r & fd_usplat(0xff), rabs = (r >> 9) & fd_usplat(0x000fffffffffffffULL);
  fd_v w, x;
  fd_u k;
  int l;
  for (l = 0; l < FD_LANES; ++l) { w[l] = fd_ziggurat.w[idx[l]]; k[l] = fd_ziggurat.k[idx[l]]; }
  x = __builtin_convertvector(rabs, fd_v) * w;  /* rabs < 2^52: converted exactly */
  x = (fd_v)((fd_u)x ^ (((r >> 8) & fd_usplat(1)) << 63));  /* the sign bit: numpy's -x */
  {
    const fd_m slow = (fd_m)(rabs >= k);
    if (fd_any(slow))
      for (l = 0; l < FD_LANES; ++l)
        if (slow[l]) {
          fd_pcg64 g = {0, 0, 0, 0};
          fd_replay p;
          fd_bitgen b = {&p, fd_replay_u64, fd_replay_u32, fd_replay_double, fd_replay_u64};
          fd_vpcg_store(v, l, &g);
          p.g = &g;
          p.first = r[l];
          p.given = 0;
          x[l] = random_standard_normal(&b);
          fd_vpcg_load(v, l, &g);
        }
  }
  return x;
}

"""

_BATCH_C = r"""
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

/* ---------------------------------------------------------------- FD_LANES runs side by side
   Each lane is one run. The closed-loop step (fd_lane_step, or CasADi's scalar C lane by lane) and the
   metrics are vector operations that round exactly as the scalar C they replace; the random draws are
   scalar, each lane from its own generators, in its own order. */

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
       (1e-16), not for the maximum, the
       settling test and the final value, which must be hypot's own. So hypot is called where the cheap
       value could decide one of those (rarely: the error is near its maximum or the tolerance), or where a
       square under- or overflows. */
    const fd_v hi = FD_SPLAT_V(0x1.0000000000020p+0), lo = FD_SPLAT_V(0x1.fffffffffffc0p-1);  /* 1 +- 2^-47 */
    const fd_v tol = fd_splat(job->tolerance);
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
  above = live & (nrm > fd_splat(job->tolerance));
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
  }
  if (k < K - 1) {
    fd_v a2 = ACT[0] * ACT[0];
    for (i = 1; i < FD_NA; ++i) a2 = a2 + ACT[i] * ACT[i];
    fd_vadd(live, &mt->en_s, &mt->en_c, a2 * fd_splat((double)(k + 1) * Ts - tk));
  }
  mt->nsat = fd_select(live & (FL[0] > FD_SPLAT_V(0.5)), mt->nsat + FD_ONE, mt->nsat);
  for (i = 0; i < FD_NX; ++i) finite &= (XN[i] - XN[i]) == FD_ZERO;  /* false for inf and NaN */
  mt->diverged |= live & ~finite;
  mt->live &= finite;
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
    respected = 0;
  } else {
    double frac = mt->peak[0][l] / job->limits[0];
    for (i = 1; i < FD_NA; ++i)
      if (mt->peak[i][l] / job->limits[i] > frac) frac = mt->peak[i][l] / job->limits[i];
    for (i = 0; i < FD_NA; ++i) if (!(mt->peak[i][l] <= job->limits[i])) respected = 0;
    o[FD_O_MAX_ERROR_M] = mt->maxe[l];
    for (j = 0; j < FD_NM; ++j) o[FD_O_MAX_ERROR_PER_CHANNEL_M + j] = mt->pc[j][l];
    o[FD_O_SETTLING_TIME_S] = mt->last_above[l] >= 0 ? mt->last_above[l] * Ts : 0.0;
    o[FD_O_STEADY_STATE_MEAN_ERROR_M] = mt->ss_count[l] > 0 ? (mt->ss_s[l] + mt->ss_c[l]) / mt->ss_count[l] : NAN;
    for (i = 0; i < FD_NA; ++i) o[FD_O_PEAK_ACTUATORS + i] = mt->peak[i][l];
    o[FD_O_MAX_ACTUATOR_FRACTION] = frac;
    o[FD_O_IAE_M_S] = K > 1 ? mt->iae_s[l] + mt->iae_c[l] : 0.0;
    o[FD_O_ACTUATOR_ENERGY] = mt->en_s[l] + mt->en_c[l];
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
  static const int nin[6] = {FD_NS, FD_NX, FD_NR, FD_NX, FD_NM, FD_NP}, nout[4] = {FD_NS, FD_NX, FD_NA, 2};
  const casadi_real *sarg[FD_SZ_ARG + 1];
  casadi_real *sres[FD_SZ_RES + 1];
  casadi_int iw[FD_SZ_IW + 1];
  casadi_real w[FD_SZ_W + 1];
  double in[6][FD_NR + FD_NS + FD_NX + FD_NM + FD_NP + 1], out[4][FD_NS + FD_NX + FD_NA + 3];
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
   1 diverged, 2 settled, 4 limit respected), scratch: FD_LANES x K x FD_NM (the filtered disturbances),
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
    fd_v ACT[FD_NA + 1], FL[2], NOISE[FD_BLOCK * FD_NX], WHITE[FD_BLOCK * FD_NM];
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
"""


def kernel_revision() -> str:
    """Short hash of the batch kernel's own C (its loops, draws and metrics; not the generated step).

    Part of a sweep's fingerprint: records computed by another revision of the
    kernel are not resumed or merged with this one's.

    Examples
    --------
    >>> len(kernel_revision())
    12
    """
    import hashlib

    from flatdesign.simulation.lane_codegen import lane_prelude, scalar_fmin_fmax
    text = "\0".join([_LOOP_C, lane_prelude(), *scalar_fmin_fmax(), _RANDOM_C, _LANE_RANDOM_C, _BATCH_C])
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def vm_fmin_fmax(body: str) -> str:
    """CasADi's C ``body`` with its ``fmin``/``fmax`` choosing between two zeros as its virtual machine does.

    CasADi's C returns the C library's ``fmin(x, y)`` (glibc: the second of two
    zeros, the VM: the first); the kernel's scalar step takes
    :func:`~flatdesign.simulation.lane_codegen.scalar_fmin_fmax` instead, as its lanes.
    """
    from flatdesign.simulation.lane_codegen import scalar_fmin_fmax
    fmin_body, fmax_body = scalar_fmin_fmax()
    return body.replace("return fmin(x, y);", fmin_body).replace("return fmax(x, y);", fmax_body)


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
    body = vm_fmin_fmax(gen.dump())  # fmin/fmax of two zeros as CasADi's VM and the lanes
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
    # fd_batch steps FD_LANES runs side by side (lane_codegen: bit for bit as CasADi's C above).
    lane_step = lane_step_source(f, "fd_lane_step")
    lanes = lane_prelude() + (lane_step + "#define FD_LANE_STEP fd_lane_step\n" if lane_step else "")
    return body + "\n" + defines + _LOOP_C + lanes + _RANDOM_C + _LANE_RANDOM_C + _BATCH_C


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


def compile_library(source: str, compiler: str | None = None, numpy_random: bool = False,
                    lanes: int | None = None) -> Path:
    """Compile ``source`` into a shared library through the package's compile cache.

    ``numpy_random`` links numpy's distributions (:func:`numpy_random_library`)
    and compiles with :data:`KERNEL_CFLAGS` (the kernel) and the flags of
    ``lanes`` runs side by side (:func:`~flatdesign.simulation.lane_codegen.lane_cflags`;
    None: :func:`~flatdesign.simulation.lane_codegen.host_lanes`); otherwise with
    :data:`~flatdesign.compile_cache.MATCHING_CFLAGS`, the C runtime's flags.

    Examples
    --------
    >>> p = compile_library("int fd_answer(void) { return 42; }")
    >>> import ctypes; ctypes.CDLL(str(p)).fd_answer()
    42
    """
    if not numpy_random:
        return build_shared_from_source(source, "fd_kernel", cflags=MATCHING_CFLAGS, cc=compiler)
    chosen = lanes is not None or bool(os.environ.get("FLATDESIGN_LANES"))
    lanes = host_lanes() if lanes is None else lanes
    flags = KERNEL_CFLAGS if compiler_is_gcc(compiler) else tuple(f for f in KERNEL_CFLAGS if f != "-fno-thread-jumps")
    try:
        return build_shared_from_source(source, "fd_kernel", cflags=flags + lane_cflags(lanes), cc=compiler,
                                        libraries=(numpy_random_library(),))
    except CompilerError:
        if chosen or lanes <= 2:
            raise
    # The machine has wide vectors but the compiler cannot target them (e.g. GCC < 11 has no x86-64-v4):
    # two lanes, which every compiler builds, give the same records.
    return build_shared_from_source(source, "fd_kernel", cflags=flags + lane_cflags(2), cc=compiler,
                                    libraries=(numpy_random_library(),))


def load_kernel(source: str) -> ctypes.CDLL:
    """The kernel library of ``source``: compiled once (cache), loaded once per process, thread-safe."""
    import hashlib

    from flatdesign.compile_cache import cache_dir
    # Keyed by the cache and the compiler too: a process that switches either builds (or finds) its own.
    key = (hashlib.sha256(source.encode()).hexdigest(), str(cache_dir()), os.environ.get("CC", ""), host_lanes())
    with _LOCK:
        lib = _LIBS.get(key)
        if lib is None:
            lib = ctypes.CDLL(str(compile_library(source, numpy_random=True)))
            lib.fd_run.restype = ctypes.c_int
            lib.fd_run.argtypes = [ctypes.c_long] + [_DP] * 8
            if lib.fd_init():
                raise CompilerError("kernel: expected numpy's normal variates to follow its ziggurat, got a "
                                    f"numpy {np.__version__} whose random_standard_normal does not")
            lib.fd_lanes.restype = ctypes.c_int
            lib.fd_lanes.argtypes = []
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
        scratch = (np.empty(lib.fd_lanes() * self.samples * len(self.dist_std))
                   if self.dist_mode == DIST_FILTERED else None)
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
