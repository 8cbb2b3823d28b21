/* bench/trace.c: exact-trace throughput for each paper lens, scalar and
 * batched, one thread and all threads, measured side by side in one process.
 * Rays start on the film at the paraxial focus for infinity, at heights up to
 * 40 % of the sensor-side semi-aperture, aimed at uniform points on that
 * semi-aperture disc: a realistic mix of passing and vignetted rays. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#include "rtf.h"

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

enum { N = 1 << 16, BLOCK = 256 };

int main(int argc, char **argv) {
  const char *lenses[] = {"dgauss28deg", "inversetelephoto", "petzval",
                          "cooke40deg",  "tessar",           "wideangle200deg"};
  int reps = argc > 1 ? atoi(argv[1]) : 20;
  if (reps < 1) reps = 1;
  int nthreads = 1;
#ifdef _OPENMP
  nthreads = omp_get_max_threads();
#endif
  printf("# raytransfer bench/trace: exact sequential trace, Mrays/s (%d rays x %d reps)\n", N,
         reps);
  printf("%-18s %6s %10s %10s %10s %10s %8s\n", "lens", "pass%", "scalar_1t", "batch_1t",
         "scalar_all", "batch_all", "threads");
  double *buf = malloc(12 * (size_t)N * sizeof *buf);
  uint8_t *st = malloc(N);
  if (!buf || !st) return 1;
  for (size_t li = 0; li < sizeof lenses / sizeof *lenses; li++) {
    rtf_lens *L;
    rtf_tracer *tr;
    rtf_error e;
    rtf_paraxial p;
    if (rtf_lens_load(lenses[li], &L, &e) || rtf_lens_paraxial(L, 550, &p, &e) ||
        rtf_tracer_new(L, 550, NULL, &tr, &e)) {
      fprintf(stderr, "bench/trace: %s\n", e.msg);
      return 1;
    }
    double sa = L->surf[L->nsurf - 1].semi_aperture, film = fabs(p.bfl_mm);
    double *in[6], *out[6];
    for (int k = 0; k < 6; k++) {
      in[k] = buf + (size_t)k * N;
      out[k] = buf + (size_t)(6 + k) * N;
    }
    rtf_rng g;
    rtf_rng_seed(&g, 1, li);
    for (int i = 0; i < N; i++) {
      double h = 0.4 * sa * rtf_rng_uniform(&g);
      double r = sa * sqrt(rtf_rng_uniform(&g)), a = 2 * M_PI * rtf_rng_uniform(&g);
      double d[3] = {r * cos(a), r * sin(a) - h, film}, n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
      in[0][i] = 0;
      in[1][i] = h;
      in[2][i] = -film;
      in[3][i] = d[0] / n;
      in[4][i] = d[1] / n;
      in[5][i] = d[2] / n;
    }
    rtf_raybatch bi = {N, in[0], in[1], in[2], in[3], in[4], in[5]};
    rtf_raybatch bo = {N, out[0], out[1], out[2], out[3], out[4], out[5]};
    double t_scalar[2], t_batch[2];
    size_t pass = 0;
    for (int threads = 0; threads < 2; threads++) {
      int nt = threads ? nthreads : 1;
      double t0 = now();
      for (int rep = 0; rep < reps; rep++) {
        size_t np = 0;
#ifdef _OPENMP
#pragma omp parallel for num_threads(nt) reduction(+ : np) schedule(static)
#endif
        for (int i = 0; i < N; i++) {
          rtf_ray r = {{in[0][i], in[1][i], in[2][i]}, {in[3][i], in[4][i], in[5][i]}}, o;
          np += rtf_tracer_trace(tr, &r, &o, NULL) == RTF_RAY_PASS;
        }
        pass = np;
      }
      t_scalar[threads] = now() - t0;
      t0 = now();
      for (int rep = 0; rep < reps; rep++) {
#ifdef _OPENMP
#pragma omp parallel for num_threads(nt) schedule(static)
#endif
        for (int b = 0; b < N / BLOCK; b++) {
          size_t o = (size_t)b * BLOCK;
          rtf_raybatch i2 = {BLOCK, bi.ox + o, bi.oy + o, bi.oz + o, bi.dx + o, bi.dy + o, bi.dz + o};
          rtf_raybatch o2 = {BLOCK, bo.ox + o, bo.oy + o, bo.oz + o, bo.dx + o, bo.dy + o, bo.dz + o};
          rtf_tracer_trace_batch(tr, &i2, &o2, st + o, NULL);
        }
      }
      t_batch[threads] = now() - t0;
    }
    double m = (double)N * reps / 1e6;
    printf("%-18s %6.1f %10.2f %10.2f %10.2f %10.2f %8d\n", lenses[li], 100.0 * pass / N,
           m / t_scalar[0], m / t_batch[0], m / t_scalar[1], m / t_batch[1], nthreads);
    rtf_tracer_free(tr);
    rtf_lens_free(L);
  }
  free(buf);
  free(st);
  return 0;
}
