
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

