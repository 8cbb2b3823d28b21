/* bench/limits.h: this machine's own throughput of the operations the hot
 * loops are made of, measured in the same run as the loops they are set
 * next to: fused multiply-adds (the polynomials) and square roots and
 * divisions (the rest of a model, and the exact trace), on the widest
 * vectors (AVX2 with FMA; NAN elsewhere), one thread.
 * Not part of the library. */
#ifndef RTF_BENCH_LIMITS_H
#define RTF_BENCH_LIMITS_H

typedef struct bench_limits {
  const char *isa;     /* "avx2+fma", or "none" (figures NAN) */
  double fma_ns;       /* ns per double-precision fused multiply-add (per lane) */
  double sqrt_ns;      /* ns per double square root (per lane) */
  double div_ns;       /* ns per double division (per lane) */
  double fma_ns_f;     /* the same in single precision */
  double sqrt_ns_f, div_ns_f;
} bench_limits;

/* Best of a few short runs of each loop (about 30 ms in all). */
void bench_limits_measure(bench_limits *l);
/* One more short run of each loop, keeping the best figures in l (already
 * measured): called between the timings of a table, so the limits see the
 * same load as the loops they stand next to (about 10 ms). */
void bench_limits_update(bench_limits *l);

#endif
