/* bench/limits.c: see limits.h. Each loop keeps enough independent chains
 * in flight to hide the latency of its operation, so it runs at the
 * operation's throughput: 12 chains of multiply-adds (Zen 2: 2 per cycle,
 * latency 5), 8 of square roots and divisions (latency ~13-20). Only x86-64
 * with AVX2 and FMA is measured; elsewhere the figures are NAN. */
#include "clock.h"
#include "limits.h"

#include <math.h>
#include <stddef.h>
#include <time.h>

enum { ITER = 200000 };

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define WIDE __attribute__((target("avx2,fma")))
/* Twelve accumulators in named registers (an array may be kept in memory). */
#define FMA_LOOP(V, SET1, FMADD, ADD, W)                                             \
  V a0 = SET1(seed), a1 = SET1(seed + 1), a2 = SET1(seed + 2), a3 = SET1(seed + 3), \
    a4 = SET1(seed + 4), a5 = SET1(seed + 5), a6 = SET1(seed + 6), a7 = SET1(seed + 7), \
    a8 = SET1(seed + 8), a9 = SET1(seed + 9), a10 = SET1(seed + 10), a11 = SET1(seed + 11); \
  const V m = SET1(0.999999), c = SET1(1e-7);                                        \
  double t0 = bench_now();                                                                 \
  for (long i = 0; i < ITER; i++) {                                                  \
    a0 = FMADD(a0, m, c), a1 = FMADD(a1, m, c), a2 = FMADD(a2, m, c);                \
    a3 = FMADD(a3, m, c), a4 = FMADD(a4, m, c), a5 = FMADD(a5, m, c);                \
    a6 = FMADD(a6, m, c), a7 = FMADD(a7, m, c), a8 = FMADD(a8, m, c);                \
    a9 = FMADD(a9, m, c), a10 = FMADD(a10, m, c), a11 = FMADD(a11, m, c);            \
    __asm__ volatile("" : "+x"(a0), "+x"(a1), "+x"(a2), "+x"(a3), "+x"(a4), "+x"(a5)); \
  }                                                                                  \
  double t = bench_now() - t0;                                                             \
  V s = ADD(ADD(ADD(a0, a1), ADD(a2, a3)), ADD(ADD(a4, a5), ADD(a6, a7)));           \
  s = ADD(s, ADD(ADD(a8, a9), ADD(a10, a11)));                                       \
  volatile double sink = (double)s[0];                                               \
  (void)sink;                                                                        \
  return t * 1e9 / ((double)ITER * 12 * W);

/* Eight independent chains of op(x) = OP(x + 1): the divider's throughput. */
#define UNIT_LOOP(V, SET1, OPX, ADD, W)                                              \
  V a0 = SET1(seed), a1 = SET1(seed + 1), a2 = SET1(seed + 2), a3 = SET1(seed + 3), \
    a4 = SET1(seed + 4), a5 = SET1(seed + 5), a6 = SET1(seed + 6), a7 = SET1(seed + 7); \
  const V one = SET1(1);                                                             \
  double t0 = bench_now();                                                                 \
  for (long i = 0; i < ITER / 4; i++) {                                              \
    a0 = OPX(ADD(a0, one)), a1 = OPX(ADD(a1, one)), a2 = OPX(ADD(a2, one));          \
    a3 = OPX(ADD(a3, one)), a4 = OPX(ADD(a4, one)), a5 = OPX(ADD(a5, one));          \
    a6 = OPX(ADD(a6, one)), a7 = OPX(ADD(a7, one));                                  \
  }                                                                                  \
  double t = bench_now() - t0;                                                             \
  V s = ADD(ADD(ADD(a0, a1), ADD(a2, a3)), ADD(ADD(a4, a5), ADD(a6, a7)));           \
  volatile double sink = (double)s[0];                                               \
  (void)sink;                                                                        \
  return t * 1e9 / ((double)(ITER / 4) * 8 * W);

#define RECIP_D(x) _mm256_div_pd(one, x)
#define RECIP_F(x) _mm256_div_ps(one, x)
WIDE static double fma_d(double seed) { FMA_LOOP(__m256d, _mm256_set1_pd, _mm256_fmadd_pd, _mm256_add_pd, 4) }
WIDE static double fma_f(float seed) { FMA_LOOP(__m256, _mm256_set1_ps, _mm256_fmadd_ps, _mm256_add_ps, 8) }
WIDE static double sqrt_d(double seed) { UNIT_LOOP(__m256d, _mm256_set1_pd, _mm256_sqrt_pd, _mm256_add_pd, 4) }
WIDE static double sqrt_f(float seed) { UNIT_LOOP(__m256, _mm256_set1_ps, _mm256_sqrt_ps, _mm256_add_ps, 8) }
WIDE static double div_d(double seed) { UNIT_LOOP(__m256d, _mm256_set1_pd, RECIP_D, _mm256_add_pd, 4) }
WIDE static double div_f(float seed) { UNIT_LOOP(__m256, _mm256_set1_ps, RECIP_F, _mm256_add_ps, 8) }
#endif

void bench_limits_update(bench_limits *l) {
#if defined(__x86_64__) && defined(__GNUC__)
  if (!(__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"))) return;
  l->fma_ns = fmin(l->fma_ns, fma_d(1.0));
  l->sqrt_ns = fmin(l->sqrt_ns, sqrt_d(2.0));
  l->div_ns = fmin(l->div_ns, div_d(2.0));
  l->fma_ns_f = fmin(l->fma_ns_f, fma_f(1.0f));
  l->sqrt_ns_f = fmin(l->sqrt_ns_f, sqrt_f(2.0f));
  l->div_ns_f = fmin(l->div_ns_f, div_f(2.0f));
#else
  (void)l;
#endif
}

void bench_limits_measure(bench_limits *l) {
  l->isa = "none";
  l->fma_ns = l->sqrt_ns = l->div_ns = l->fma_ns_f = l->sqrt_ns_f = l->div_ns_f = NAN;
#if defined(__x86_64__) && defined(__GNUC__)
  /* the loops need AVX2 and FMA; without them report nothing rather than
   * run an instruction the processor lacks */
  if (!(__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"))) return;
  l->isa = "avx2+fma";
  l->fma_ns = l->sqrt_ns = l->div_ns = l->fma_ns_f = l->sqrt_ns_f = l->div_ns_f = INFINITY;
  for (int r = 0; r < 3; r++) {
    l->fma_ns = fmin(l->fma_ns, fma_d(1.0 + r));
    l->sqrt_ns = fmin(l->sqrt_ns, sqrt_d(2.0 + r));
    l->div_ns = fmin(l->div_ns, div_d(2.0 + r));
    l->fma_ns_f = fmin(l->fma_ns_f, fma_f(1.0f + (float)r));
    l->sqrt_ns_f = fmin(l->sqrt_ns_f, sqrt_f(2.0f + (float)r));
    l->div_ns_f = fmin(l->div_ns_f, div_f(2.0f + (float)r));
  }
#endif
}
