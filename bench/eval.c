/* bench/eval.c: evaluation cost against accuracy on one lens, side by side in
 * one process: the batched exact trace, dense fits (full monomial sets as the
 * paper's files use, and parity sets) of degree 4..16, and sparse OLS / OMP
 * models of 10..200 terms per output from a degree-15 parity dictionary.
 * Each model is timed applying the whole model (rotation, ray-pass,
 * polynomials) in batches, one thread, on the same rays as the exact trace;
 * its accuracy is rtf_eval_lens on 20,000 fresh random rays. Timings are
 * ratios within this run; absolute ns depend on the machine.
 *
 *   bench/eval [LENS] [--quick]        (default dgauss28deg) */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "build.h"
#include "evaluate.h"
#include "rtf.h"

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

enum { BLOCK = 256 };

typedef struct rayset {
  size_t n;
  double *a[6], *b[6];
  uint8_t *st;
  double *ws;
} rayset;

/* Best of `reps` timings of the whole set, in ns per ray. */
static double time_model(const rtf_model *m, rayset *r, int reps) {
  double best = INFINITY;
  for (int k = 0; k < reps; k++) {
    double t0 = now();
    for (size_t o = 0; o < r->n; o += BLOCK) {
      size_t n = r->n - o < BLOCK ? r->n - o : BLOCK;
      rtf_raybatch in = {n, r->a[0] + o, r->a[1] + o, r->a[2] + o, r->a[3] + o, r->a[4] + o, r->a[5] + o};
      rtf_raybatch out = {n, r->b[0] + o, r->b[1] + o, r->b[2] + o, r->b[3] + o, r->b[4] + o, r->b[5] + o};
      rtf_model_apply_batch(m, 0, &in, &out, r->st + o, r->ws);
    }
    best = fmin(best, (now() - t0) / (double)r->n * 1e9);
  }
  return best;
}

static double time_exact(const rtf_tracer *tr, rayset *r, int reps) {
  double best = INFINITY;
  for (int k = 0; k < reps; k++) {
    double t0 = now();
    for (size_t o = 0; o < r->n; o += BLOCK) {
      size_t n = r->n - o < BLOCK ? r->n - o : BLOCK;
      rtf_raybatch in = {n, r->a[0] + o, r->a[1] + o, r->a[2] + o, r->a[3] + o, r->a[4] + o, r->a[5] + o};
      rtf_raybatch out = {n, r->b[0] + o, r->b[1] + o, r->b[2] + o, r->b[3] + o, r->b[4] + o, r->b[5] + o};
      rtf_tracer_trace_batch(tr, &in, &out, r->st + o, NULL);
    }
    best = fmin(best, (now() - t0) / (double)r->n * 1e9);
  }
  return best;
}

int main(int argc, char **argv) {
  const char *lensname = "dgauss28deg";
  int quick = 0;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--quick")) quick = 1;
    else lensname = argv[i];
  }
  rtf_error e;
  rtf_lens *L;
  rtf_tracer *tr;
  if (rtf_lens_load(lensname, &L, &e) || rtf_tracer_new(L, 550, NULL, &tr, &e)) {
    fprintf(stderr, "bench/eval: %s\n", e.msg);
    return 1;
  }
  rtf_raydata_plan plan;
  rtf_raydata_plan_default(&plan);
  if (quick) {
    plan.heights = 21;
    plan.rings = 16;
  }
  rtf_raydata *rd;
  double t0 = now();
  if (rtf_raydata_generate(tr, &plan, &rd, &e)) {
    fprintf(stderr, "bench/eval: %s\n", e.msg);
    return 1;
  }
  printf("# raytransfer bench/eval: %s, %zu rays in the data set (%.1f s to trace)\n", lensname,
         rd->n, now() - t0);
  /* Timing rays: the data set's own inputs, every ray (passing and not), as a
   * renderer would send them. */
  rayset r = {.n = rd->n};
  for (int k = 0; k < 6; k++) {
    r.a[k] = malloc(r.n * sizeof(double));
    r.b[k] = malloc(r.n * sizeof(double));
  }
  r.st = malloc(r.n);
  r.ws = malloc(rtf_model_workspace_size(BLOCK) * sizeof(double));
  for (size_t i = 0; i < r.n; i++) {
    r.a[0][i] = rd->in.ox[i];
    r.a[1][i] = rd->in.oy[i];
    r.a[2][i] = rd->in.oz[i];
    r.a[3][i] = rd->in.dx[i];
    r.a[4][i] = rd->in.dy[i];
    r.a[5][i] = rd->in.dz[i];
  }
  const int reps = quick ? 2 : 4;
  double exact_ns = time_exact(tr, &r, reps);
  printf("%-10s %6s %6s %8s %9s %9s %10s %9s %9s %8s\n", "method", "degree", "terms", "ops/ray",
         "pos_um", "dir_mrad", "disagree%", "ns/ray", "x_exact", "fit_s");
  printf("%-10s %6s %6s %8s %9s %9s %10s %9.1f %9.2f %8s\n", "exact", "-", "-", "-", "0", "0", "0",
         exact_ns, 1.0, "-");
  struct {
    rtf_build_method m;
    int parity, deg;
    size_t terms;
  } jobs[64];
  size_t nj = 0;
  int dmax = quick ? 10 : 16;
  for (int d = 4; d <= dmax; d += quick ? 3 : 2) jobs[nj++] = (typeof(jobs[0])){RTF_BUILD_DENSE, 0, d, 0};
  for (int d = 4; d <= dmax; d += quick ? 3 : 2) jobs[nj++] = (typeof(jobs[0])){RTF_BUILD_DENSE, 1, d, 0};
  static const size_t budgets[] = {10, 20, 30, 45, 60, 90, 130, 200};
  for (int meth = 0; meth < 2; meth++)
    for (size_t b = 0; b < sizeof budgets / sizeof *budgets; b++)
      if (!quick || budgets[b] <= 60)
        jobs[nj++] = (typeof(jobs[0])){meth ? RTF_BUILD_SPARSE_OMP : RTF_BUILD_SPARSE_OLS, 1,
                                       quick ? 11 : 15, budgets[b]};
  double dense8_ns = NAN, dense8_err = NAN, best_ratio = NAN;
  const rtf_raydata *sets[1] = {rd};
  for (size_t j = 0; j < nj; j++) {
    rtf_build_options o;
    rtf_build_options_default(&o);
    o.method = jobs[j].m;
    o.parity = jobs[j].parity;
    o.degree = jobs[j].deg;
    o.max_degree = jobs[j].deg;
    o.terms = jobs[j].terms;
    o.holdout_every = 0; /* exactly the budget, for a clean cost axis */
    rtf_model *m;
    rtf_build_report rep;
    if (rtf_build_model(sets, 1, &o, &m, &rep, &e)) {
      fprintf(stderr, "bench/eval: job %zu: %s\n", j, e.msg);
      continue;
    }
    rtf_eval_result er;
    if (rtf_eval_lens(m, L, NULL, &er, &e)) {
      fprintf(stderr, "bench/eval: %s\n", e.msg);
      return 1;
    }
    double ns = time_model(m, &r, reps);
    const char *name = jobs[j].m == RTF_BUILD_DENSE ? (jobs[j].parity ? "dense-par" : "dense")
                       : jobs[j].m == RTF_BUILD_SPARSE_OLS ? "ols" : "omp";
    size_t terms = m->wl[0].poly[RTF_OUT_Y].terms.n;
    double dis = 100.0 * (double)(er.fp + er.fn) / (double)er.rays;
    printf("%-10s %6d %6zu %8zu %9.4f %9.5f %10.2f %9.1f %9.2f %8.1f\n", name, jobs[j].deg, terms,
           rtf_model_ops_per_ray(m, 0), er.position_um.rms, er.direction_mrad.rms, dis, ns,
           exact_ns / ns, rep.seconds);
    fflush(stdout);
    if (jobs[j].m == RTF_BUILD_DENSE && !jobs[j].parity && jobs[j].deg == 8) {
      dense8_ns = ns;
      dense8_err = er.position_um.rms;
    }
    if (jobs[j].m != RTF_BUILD_DENSE && er.position_um.rms <= dense8_err &&
        !(dense8_ns / ns <= best_ratio))
      best_ratio = dense8_ns / ns;
    rtf_model_free(m);
  }
  printf("# dense degree 8 (full, 165 terms per output): %.4f um at %.1f ns/ray\n", dense8_err,
         dense8_ns);
  printf("# fastest sparse model at least as accurate: %.2fx faster than dense degree 8\n",
         best_ratio);
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  return 0;
}
