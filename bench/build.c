/* bench/build.c: what the training-ray direction report costs a fit, side by
 * side in one process: rtf_build_model on one data set with the report
 * (direction_report 1, the default) and without (0, as sweeps and choose
 * fit), alternating, for a few dense degrees and a sparse OLS fit. Prints the
 * fastest and the median seconds of each and their ratios (on a shared,
 * loaded machine the fastest run is the steadier figure).
 *
 * usage: bench/build [LENS [REPS]]   (default dgauss28deg, 5; the paper's
 * data-set plan, 51 heights x 30 rings) */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "clock.h"
#include "rtf.h"

int main(int argc, char **argv) {
  const char *lensname = argc > 1 ? argv[1] : "dgauss28deg";
  int reps = argc > 2 ? atoi(argv[2]) : 5;
  if (reps < 1 || reps > 100) reps = 5;
  rtf_error err;
  rtf_lens *lens = NULL;
  rtf_tracer *tr = NULL;
  rtf_raydata *rd = NULL;
  rtf_raydata_plan plan;
  rtf_raydata_plan_default(&plan);
  if (rtf_lens_load(lensname, &lens, &err) || rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, NULL, &tr, &err) ||
      rtf_raydata_generate(tr, &plan, &rd, &err)) {
    fprintf(stderr, "bench/build: %s\n", err.msg);
    return 1;
  }
  printf("bench/build: %s, %zu rays; rtf_build_model with and without the direction report, "
         "%d runs each, alternating\n", lensname, rd->n, reps);
  printf("%-14s %10s %10s %7s %10s %10s %7s\n", "fit", "with_min", "w/o_min", "ratio", "with_med", "w/o_med",
         "ratio");
  struct {
    const char *label;
    rtf_build_method method;
    int degree;
    size_t terms;
  } fits[] = {{"dense 3", RTF_BUILD_DENSE, 3, 0},
              {"dense 5", RTF_BUILD_DENSE, 5, 0},
              {"dense 9", RTF_BUILD_DENSE, 9, 0},
              {"ols 10 (d 9)", RTF_BUILD_SPARSE_OLS, 9, 10}};
  int rc = 0;
  const rtf_raydata *sets[1] = {rd};
  for (size_t f = 0; f < sizeof fits / sizeof *fits && !rc; f++) {
    double t[2][100];
    for (int r = 0; r < reps && !rc; r++)
      for (int with = 1; with >= 0 && !rc; with--) {
        rtf_build_options o;
        rtf_build_options_default(&o);
        o.method = fits[f].method;
        if (o.method == RTF_BUILD_DENSE) o.degree = fits[f].degree;
        else {
          o.max_degree = fits[f].degree;
          o.terms = fits[f].terms;
        }
        o.raypass = NULL; /* the polynomials and the report only */
        o.direction_report = with;
        rtf_model *m = NULL;
        rtf_build_report rep;
        double t0 = bench_now();
        if (rtf_build_model(sets, 1, &o, &m, &rep, &err)) {
          fprintf(stderr, "bench/build: %s: %s\n", fits[f].label, err.msg);
          rc = 1;
        }
        t[with][r] = bench_now() - t0;
        /* The report is there exactly when asked for. */
        if (!rc && (with != !isnan(rep.dir_mrad_rms))) {
          fprintf(stderr, "bench/build: %s: direction report %s\n", fits[f].label, with ? "missing" : "not skipped");
          rc = 1;
        }
        rtf_model_free(m);
      }
    if (rc) break;
    double a = bench_median(t[1], (size_t)reps), b = bench_median(t[0], (size_t)reps); /* sorts: [0] is the least */
    printf("%-14s %10.4f %10.4f %7.3f %10.4f %10.4f %7.3f\n", fits[f].label, t[1][0], t[0][0], t[1][0] / t[0][0], a,
           b, a / b);
  }
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(lens);
  return rc;
}
