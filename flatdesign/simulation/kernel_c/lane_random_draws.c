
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

