/* bench/heldout.c: what tracing the held-out rays once saves a judge of many
 * models, side by side in one process: K models judged against the exact
 * lens on rays from a sensor (as rtf choose judges its candidates), (a) by
 * rtf_eval_lens for each, tracing the rays every time, and (b) by one held-out
 * set (rtf_eval_heldout_new) and a judge on it for each; alternating rounds.
 * Prints the fastest and median seconds of each, their ratio, the set's size,
 * and whether every result agreed to the bit (it must).
 *
 * usage: bench/heldout [LENS [W,H [RAYS [REPS]]]]   (default dgauss28deg,
 * 36,24 mm, 20000 held-out rays, 3 rounds; the models: dense degrees 3, 5 and
 * 7 fitted to an 11 x 10 data set over the lens's field; the film focused at
 * 1 m, clipped to the sensor's half-diagonal) */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "clock.h"
#include "rtf.h"

#define K 3
#define MAXREPS 20

int main(int argc, char **argv) {
  const char *lensname = argc > 1 ? argv[1] : "dgauss28deg";
  double w = 36, h = 24;
  if (argc > 2 && sscanf(argv[2], "%lf,%lf", &w, &h) != 2) {
    fprintf(stderr, "bench/heldout: sensor '%s' is not W,H in mm\n", argv[2]);
    return 2;
  }
  size_t rays = argc > 3 ? strtoul(argv[3], NULL, 10) : 20000;
  int reps = argc > 4 ? atoi(argv[4]) : 3;
  if (reps < 1 || reps > MAXREPS) reps = 3;
  if (rays < 1) rays = 20000;
  rtf_error err;
  rtf_lens *lens = NULL;
  rtf_tracer *tr = NULL;
  rtf_raydata *rd = NULL;
  rtf_model *m[K] = {NULL};
  rtf_raydata_plan plan;
  rtf_raydata_plan_default(&plan);
  plan.heights = 11;
  plan.rings = 10;
  double film;
  if (rtf_lens_load(lensname, &lens, &err) || rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, NULL, &tr, &err) ||
      rtf_raydata_generate(tr, &plan, &rd, &err) ||
      rtf_lens_focus(lens, RTF_LENS_REF_WAVELENGTH_NM, 1000, &film, &err)) {
    fprintf(stderr, "bench/heldout: %s\n", err.msg);
    return 1;
  }
  for (int k = 0; k < K; k++) {
    rtf_build_options bo;
    rtf_build_options_default(&bo);
    bo.degree = 3 + 2 * k;
    bo.check_fit = 0;
    bo.raypass = rtf_raypass_method_find("minimalellipse");
    const rtf_raydata *sets[1] = {rd};
    rtf_build_report rep;
    if (rtf_build_model(sets, 1, &bo, &m[k], &rep, &err)) {
      fprintf(stderr, "bench/heldout: dense %d: %s\n", bo.degree, err.msg);
      return 1;
    }
  }
  rtf_eval_options eo;
  rtf_eval_options_default(&eo);
  eo.rays = rays;
  eo.film_distance_mm = film;
  eo.film_w_mm = w;
  eo.film_h_mm = h;
  eo.film_clip_mm = 0.5 * hypot(w, h);
  printf("bench/heldout: %s, %g x %g mm sensor (film %.6g mm), %zu held-out rays, %d models (dense 3, 5, 7), "
         "%d rounds alternating\n", lensname, w, h, film, rays, K, reps);
  double ta[MAXREPS], tb[MAXREPS];
  int same = 1;
  rtf_eval_heldout_stats hs = {0};
  for (int r = 0; r < reps; r++) {
    rtf_eval_result ra[K], rb[K];
    double t0 = bench_now();
    for (int k = 0; k < K; k++)
      if (rtf_eval_lens(m[k], lens, &eo, &ra[k], &err)) {
        fprintf(stderr, "bench/heldout: %s\n", err.msg);
        return 1;
      }
    double t1 = bench_now();
    rtf_eval_heldout *set;
    if (rtf_eval_heldout_new(m[0], lens, &eo, 0, &set, &err)) {
      fprintf(stderr, "bench/heldout: %s\n", err.msg);
      return 1;
    }
    for (int k = 0; k < K; k++)
      if (rtf_eval_heldout_judge(set, m[k], &eo, &rb[k], &err)) {
        fprintf(stderr, "bench/heldout: %s\n", err.msg);
        return 1;
      }
    double t2 = bench_now();
    rtf_eval_heldout_info(set, &hs);
    rtf_eval_heldout_free(set);
    ta[r] = t1 - t0;
    tb[r] = t2 - t1;
    for (int k = 0; k < K; k++) same &= memcmp(&ra[k], &rb[k], sizeof ra[k]) == 0;
  }
  printf("held-out set: %zu drawn, %zu pass the lens, %.2f MB kept, traced in %.3f s (last round)\n", hs.drawn,
         hs.passing, hs.bytes / 1048576.0, hs.seconds);
  double amin = ta[0], bmin = tb[0];
  for (int r = 1; r < reps; r++) amin = fmin(amin, ta[r]), bmin = fmin(bmin, tb[r]);
  double amed = bench_median(ta, (size_t)reps), bmed = bench_median(tb, (size_t)reps);
  printf("%-34s %10s %10s\n", "judging the 3 models", "min_s", "median_s");
  printf("%-34s %10.3f %10.3f\n", "rtf_eval_lens each (traces 3x)", amin, amed);
  printf("%-34s %10.3f %10.3f\n", "one held-out set, judged 3x", bmin, bmed);
  printf("%-34s %10.2f %10.2f\n", "ratio", amin / bmin, amed / bmed);
  printf("results identical to the bit: %s\n", same ? "yes" : "NO");
  for (int k = 0; k < K; k++) rtf_model_free(m[k]);
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(lens);
  return same ? 0 : 1;
}
