/* bench/codegen.c: see codegen.h. */
#include "codegen.h"

#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "error.h"
#include "limits.h"
#include "clock.h"

#ifndef RTF_CC
#define RTF_CC "cc"
#endif

/* Both evaluators as generated C in a fresh folder, built with flags into one
 * shared object and loaded; the folder goes once the object is loaded. */
int bench_generated(const rtf_polyeval *const ev[2], const char *flags, rtf_poly_batch_fn fn[2],
                    void **handle) {
  static const char *const names[2] = {"rtf_gen_model", "rtf_gen_ref"};
  char dir[] = "/tmp/rtf-codegen-XXXXXX", src[2][512], so[512], cmd[2048];
  rtf_error e;
  int rc = 1;
  *handle = NULL;
  if (!mkdtemp(dir)) {
    perror("bench: mkdtemp");
    return 1;
  }
  for (int w = 0; w < 2; w++) {
    snprintf(src[w], sizeof src[w], "%s/%s.c", dir, names[w]);
    FILE *f = fopen(src[w], "w");
    int bad = !f || rtf_polyeval_write_c(ev[w], names[w], NULL, f, &e);
    if ((f && fclose(f)) || bad) {
      fprintf(stderr, "bench: cannot write %s\n", src[w]);
      goto out;
    }
  }
  snprintf(so, sizeof so, "%s/gen.so", dir);
  snprintf(cmd, sizeof cmd, "%s -std=gnu99 %s -shared -fPIC -o %s %s %s", RTF_CC, flags, so,
           src[0], src[1]);
  if (system(cmd) != 0) {
    fprintf(stderr, "bench: '%s' failed\n", cmd);
    goto out;
  }
  if (!(*handle = dlopen(so, RTLD_NOW | RTLD_LOCAL))) {
    fprintf(stderr, "bench: %s\n", dlerror());
    goto out;
  }
  rc = 0;
  for (int w = 0; w < 2 && !rc; w++) {
    void *sym = dlsym(*handle, names[w]);
    if (!sym) {
      fprintf(stderr, "bench: %s\n", dlerror());
      dlclose(*handle);
      *handle = NULL;
      rc = 1;
    } else {
      memcpy(&fn[w], &sym, sizeof sym);
    }
  }
out:
  snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
  if (system(cmd) != 0) fprintf(stderr, "bench: could not remove %s\n", dir);
  return rc;
}

const char *bench_generated_best_flags(void) {
#if defined(__x86_64__) && defined(__GNUC__)
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return "-O3 -mavx2 -mfma";
#endif
  return "-O3";
}

/* Largest |a - b| over each output, relative to that output's largest |b|. */
static double deviation(size_t nout, size_t n, double *const *a, double *const *b) {
  double dev = 0;
  for (size_t k = 0; k < nout; k++) {
    double big = 0, d = 0;
    for (size_t i = 0; i < n; i++) big = fmax(big, fabs(b[k][i])), d = fmax(d, fabs(a[k][i] - b[k][i]));
    if (big > 0) dev = fmax(dev, d / big);
  }
  return dev;
}

int bench_codegen(const rtf_polyeval *const ev[2], const char *const label[2], size_t n,
                  const double *y, const double *dx, const double *dy, double *best) {
  double *out[2][RTF_OUT_COUNT], *ref[2][RTF_OUT_COUNT];
  for (int w = 0; w < 2; w++)
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      out[w][k] = malloc(n * sizeof(double)), ref[w][k] = malloc(n * sizeof(double));
  int rc = 0;
  const char *flags[2] = {"-O3", "-O3 -mavx2 -mfma"};
  const int nflags = strcmp(bench_generated_best_flags(), "-O3") ? 2 : 1;
  printf("\n# polynomials only, %zu rays, best of 40 alternating passes: %s (%zu ops/ray) "
         "against %s (%zu ops/ray); generated C compiled by %s\n",
         n, label[0], rtf_polyeval_ops(ev[0]), label[1], rtf_polyeval_ops(ev[1]), RTF_CC);
  printf("%-30s %12s %12s %10s %10s\n", "evaluator", "model ns/ray", "ref ns/ray", "ref/model",
         "max dev");
  /* The built-in evaluator is timed in the same alternating rounds as each
   * generated build (built-in, generated, per set), so that the load of a
   * shared machine falls on both alike; its best over all rounds is shown,
   * and each generated row also gives built-in / generated of that round
   * set. */
  double bb[2] = {INFINITY, INFINITY};
  rtf_poly_batch_fn fn[2][2];
  void *h[2] = {NULL, NULL};
  double b[2][2] = {{INFINITY, INFINITY}, {INFINITY, INFINITY}};
  double bq[2][2] = {{INFINITY, INFINITY}, {INFINITY, INFINITY}};
  double devq[2] = {0, 0};
  for (int q = 0; q < nflags && !rc; q++) {
    if ((rc = bench_generated(ev, flags[q], fn[q], &h[q]))) break;
    for (int w = 0; w < 2; w++) {
      rtf_polyeval_batch(ev[w], n, y, dx, dy, ref[w]);
      fn[q][w](n, y, dx, dy, out[w]);
      devq[q] = fmax(devq[q], deviation(rtf_polyeval_noutputs(ev[w]), n, out[w], ref[w]));
    }
    for (int r = 0; r < 40; r++)
      for (int w = 0; w < 2; w++) {
        double t0 = bench_now();
        rtf_polyeval_batch(ev[w], n, y, dx, dy, ref[w]);
        double t1 = bench_now();
        fn[q][w](n, y, dx, dy, out[w]);
        double t2 = bench_now();
        bq[q][w] = fmin(bq[q][w], 1e9 * (t1 - t0) / (double)n);
        b[q][w] = fmin(b[q][w], 1e9 * (t2 - t1) / (double)n);
      }
    for (int w = 0; w < 2; w++) bb[w] = fmin(bb[w], bq[q][w]);
  }
  printf("%-30s %12.1f %12.1f %10.2f %10s\n", "built-in (rtf_polyeval_batch)", bb[0], bb[1],
         bb[1] / bb[0], "-");
  double fastest[2] = {INFINITY, INFINITY};
  for (int q = 0; q < nflags && h[q]; q++) {
    char name[64];
    snprintf(name, sizeof name, "generated C %s", flags[q]);
    printf("%-30s %12.1f %12.1f %10.2f %10.1e\n", name, b[q][0], b[q][1], b[q][1] / b[q][0],
           devq[q]);
    for (int w = 0; w < 2; w++) fastest[w] = fmin(fastest[w], b[q][w]);
  }
  for (int q = 0; q < nflags && h[q]; q++)
    printf("%-30s %12.2f %12.2f %10s %10s\n",
           q == 0 ? "ratio built-in/generated -O3" : "ratio built-in/generated avx2", bq[q][0] / b[q][0],
           bq[q][1] / b[q][1], "-", "-");
  for (int q = 0; q < nflags; q++)
    if (h[q]) dlclose(h[q]);
  /* the same operation counts at this machine's FMA throughput, measured
   * now: how far each evaluator is from the limit */
  bench_limits lim;
  bench_limits_measure(&lim);
  double fl[2] = {0.5 * (double)rtf_polyeval_ops(ev[0]) * lim.fma_ns,
                  0.5 * (double)rtf_polyeval_ops(ev[1]) * lim.fma_ns};
  printf("%-30s %12.2f %12.2f %10.2f %10s\n", "FMA floor (ops / 2 FMA lanes)", fl[0], fl[1],
         fl[1] / fl[0], lim.isa);
  if (best) *best = rc ? NAN : fastest[1] / fastest[0];
  for (int w = 0; w < 2; w++)
    for (int k = 0; k < RTF_OUT_COUNT; k++) free(out[w][k]), free(ref[w][k]);
  fflush(stdout);
  return rc;
}
