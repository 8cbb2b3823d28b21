/* bench/eval.c: evaluation cost against accuracy on one lens, side by side in
 * one process: the batched exact trace, dense fits (full monomial sets as the
 * paper's files use, and parity sets) of degree 4..16, and sparse OLS / OMP
 * models of 10..200 terms per output from a degree-15 parity dictionary.
 * Each model is timed applying the whole model (rotation, ray-pass,
 * polynomials) in batches, one thread, on the same rays as the exact trace;
 * its accuracy is rtf_eval_lens on 20,000 fresh random rays. Timings are
 * ratios within this run; absolute ns depend on the machine.
 *
 * Last, the polynomials alone of dense degree 8 and of the fastest sparse
 * model at least as accurate, timed with the built-in evaluator and as
 * generated C (rtf model codegen), side by side.
 *
 *   bench/eval [LENS] [--quick] [--front]   (default dgauss28deg; --front ends
 *   the rays on the scene-side lens surface, fitting out z and dz too: the
 *   paper's choice for its wide-angle lens) */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "build.h"
#include "codegen.h"
#include "limits.h"
#include "evaluate.h"
#include "rtf.h"
#include "clock.h"

enum { BLOCK = 256 };

static bench_limits LIM;
/* What a model's ray costs at this machine's limits: its polynomial
 * operations as fused multiply-adds, and the two divisions and two square
 * roots per ray of the rest. */
static double floor_ns(size_t ops) {
  return 0.5 * (double)ops * LIM.fma_ns + 2 * LIM.div_ns + 2 * LIM.sqrt_ns;
}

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
    double t0 = bench_now();
    for (size_t o = 0; o < r->n; o += BLOCK) {
      size_t n = r->n - o < BLOCK ? r->n - o : BLOCK;
      rtf_raybatch in = {n, r->a[0] + o, r->a[1] + o, r->a[2] + o, r->a[3] + o, r->a[4] + o, r->a[5] + o};
      rtf_raybatch out = {n, r->b[0] + o, r->b[1] + o, r->b[2] + o, r->b[3] + o, r->b[4] + o, r->b[5] + o};
      rtf_model_apply_batch(m, 0, &in, &out, r->st + o, r->ws);
    }
    best = fmin(best, (bench_now() - t0) / (double)r->n * 1e9);
  }
  return best;
}

static double time_exact(const rtf_tracer *tr, rayset *r, int reps) {
  double best = INFINITY;
  for (int k = 0; k < reps; k++) {
    double t0 = bench_now();
    for (size_t o = 0; o < r->n; o += BLOCK) {
      size_t n = r->n - o < BLOCK ? r->n - o : BLOCK;
      rtf_raybatch in = {n, r->a[0] + o, r->a[1] + o, r->a[2] + o, r->a[3] + o, r->a[4] + o, r->a[5] + o};
      rtf_raybatch out = {n, r->b[0] + o, r->b[1] + o, r->b[2] + o, r->b[3] + o, r->b[4] + o, r->b[5] + o};
      rtf_tracer_trace_batch(tr, &in, &out, r->st + o, NULL);
    }
    best = fmin(best, (bench_now() - t0) / (double)r->n * 1e9);
  }
  return best;
}

typedef struct pathctx {
  const rtf_lens *L;
  rayset *r;
  int reps;
  double exact_ns;
  const char *name;
  int degree;
  double dense8_err, dense8_ns, dense8_dir;
  double *best_ratio;
  rtf_polyeval **best_ev; /* polynomials of the model of best_ratio */
  char *best_name;        /* its row, 64 bytes */
} pathctx;

/* A copy of the evaluator of m's first wavelength (m may be freed after). */
static rtf_polyeval *copy_ev(const rtf_model *m) {
  const rtf_poly *pp[RTF_OUT_COUNT];
  size_t n = 0;
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if (m->wl[0].present[k]) pp[n++] = &m->wl[0].poly[k];
  rtf_polyeval *ev = NULL;
  rtf_error e;
  if (rtf_polyeval_new(pp, n, &ev, &e)) fprintf(stderr, "bench/eval: %s\n", e.msg);
  return ev;
}

static int on_budget(void *user, size_t budget, const rtf_model *m, const rtf_build_report *rep) {
  pathctx *pc = user;
  rtf_eval_result er;
  rtf_error e;
  if (rtf_eval_lens(m, pc->L, NULL, &er, &e)) {
    fprintf(stderr, "bench/eval: %s\n", e.msg);
    return 1;
  }
  double ns = time_model(m, pc->r, pc->reps);
  double dis = 100.0 * (double)(er.fp + er.fn) / (double)er.rays;
  printf("%-10s %6d %6zu %8zu %9.4f %9.5f %10.2f %9.1f %9.2f %8.1f %9.2f\n", pc->name, pc->degree,
         budget, rtf_model_ops_per_ray(m, 0), er.position_um.rms, er.direction_mrad.rms, dis, ns,
         pc->exact_ns / ns, rep->seconds, floor_ns(rtf_model_ops_per_ray(m, 0)));
  fflush(stdout);
  if (er.position_um.rms <= pc->dense8_err && er.direction_mrad.rms <= pc->dense8_dir &&
      !(pc->dense8_ns / ns <= *pc->best_ratio)) {
    *pc->best_ratio = pc->dense8_ns / ns;
    rtf_polyeval_free(*pc->best_ev);
    *pc->best_ev = copy_ev(m);
    snprintf(pc->best_name, 64, "%s %zu", pc->name, budget);
  }
  return 0;
}

int main(int argc, char **argv) {
  const char *lensname = "dgauss28deg";
  int quick = 0, front = 0;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--quick")) quick = 1;
    else if (!strcmp(argv[i], "--front")) front = 1;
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
  if (front) plan.output = RTF_RAYDATA_FRONT;
  rtf_raydata *rd;
  double t0 = bench_now();
  if (rtf_raydata_generate(tr, &plan, &rd, &e)) {
    fprintf(stderr, "bench/eval: %s\n", e.msg);
    return 1;
  }
  printf("# raytransfer bench/eval: %s, %zu rays in the data set (%.1f s to trace)\n", lensname,
         rd->n, bench_now() - t0);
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
  bench_limits_measure(&LIM);
  printf("# floor_ns: a model's polynomial operations at this machine's FMA throughput plus its\n"
         "# 2 divisions and 2 square roots per ray at the divider's, measured in this run (%.4f ns\n"
         "# per FMA lane, %.3f per division, %.3f per square root, %s)\n",
         LIM.fma_ns, LIM.div_ns, LIM.sqrt_ns, LIM.isa);
  printf("%-10s %6s %6s %8s %9s %9s %10s %9s %9s %8s %9s\n", "method", "degree", "terms", "ops/ray",
         "pos_um", "dir_mrad", "disagree%", "ns/ray", "x_exact", "fit_s", "floor_ns");
  printf("%-10s %6s %6s %8s %9s %9s %10s %9.1f %9.2f %8s %9s\n", "exact", "-", "-", "-", "0", "0", "0",
         exact_ns, 1.0, "-", "-");
  struct {
    rtf_build_method m;
    int parity, deg;
    size_t terms;
  } jobs[64];
  size_t nj = 0;
  int dmax = quick ? 8 : 16;
  for (int d = 4; d <= dmax; d += quick ? 4 : 2) jobs[nj++] = (typeof(jobs[0])){RTF_BUILD_DENSE, 0, d, 0};
  for (int d = 4; d <= dmax; d += quick ? 4 : 2) jobs[nj++] = (typeof(jobs[0])){RTF_BUILD_DENSE, 1, d, 0};
  double dense8_ns = NAN, dense8_err = NAN, dense8_dir = NAN, best_ratio = NAN,
         dense8_rms[RTF_OUT_COUNT] = {0};
  rtf_polyeval *dense8_ev = NULL, *best_ev = NULL;
  char best_name[64] = "";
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
    printf("%-10s %6d %6zu %8zu %9.4f %9.5f %10.2f %9.1f %9.2f %8.1f %9.2f\n", name, jobs[j].deg,
           terms, rtf_model_ops_per_ray(m, 0), er.position_um.rms, er.direction_mrad.rms, dis, ns,
           exact_ns / ns, rep.seconds, floor_ns(rtf_model_ops_per_ray(m, 0)));
    fflush(stdout);
    if (jobs[j].m == RTF_BUILD_DENSE && !jobs[j].parity && jobs[j].deg == 8) {
      dense8_ns = ns;
      dense8_err = er.position_um.rms;
      dense8_dir = er.direction_mrad.rms;
      memcpy(dense8_rms, rep.train_rms, sizeof dense8_rms);
      dense8_ev = copy_ev(m);
    }
    rtf_model_free(m);
  }
  /* Sparse: one greedy path per method gives every budget. */
  static const size_t budgets[] = {10, 15, 20, 25, 30, 35, 40, 45, 50, 60, 75, 90, 110, 130, 160, 200};
  size_t nbud = quick ? 9 : sizeof budgets / sizeof *budgets;
  for (int meth = 0; meth < 2; meth++) {
    rtf_build_options o;
    rtf_build_options_default(&o);
    o.method = meth ? RTF_BUILD_SPARSE_OMP : RTF_BUILD_SPARSE_OLS;
    o.max_degree = quick ? 11 : 15;
    pathctx pc = {L, &r, reps, exact_ns, meth ? "omp" : "ols", o.max_degree, dense8_err, dense8_ns,
                  dense8_dir, &best_ratio, &best_ev, best_name};
    if (rtf_build_sparse_path(rd, &o, budgets, nbud, on_budget, &pc, &e))
      fprintf(stderr, "bench/eval: %s: %s\n", pc.name, e.msg);
  }
  /* Matched accuracy: each output gets the terms it needs to reach the
   * training RMS dense degree 8 reaches on it, no more; the third, OLS
   * selected to half that and pruned back to it (rtf_select_prune); the
   * fourth the same with x, y and dx, dy each held jointly to the combined
   * RMS dense degree 8 reaches on them (rtf_build_options.joint). */
  static const char *const match_names[4] = {"ols-match", "omp-match", "ols-prune", "ols-joint"};
  for (int meth = 0; meth < 4 && !isnan(dense8_err); meth++) {
    rtf_build_options o;
    rtf_build_options_default(&o);
    o.method = meth == 1 ? RTF_BUILD_SPARSE_OMP : RTF_BUILD_SPARSE_OLS;
    o.prune = meth >= 2 ? 0.5 : 0;
    o.max_degree = quick ? 11 : 15;
    o.terms = 200;
    o.holdout_every = 0;
    memcpy(o.tol_out, dense8_rms, sizeof o.tol_out);
    if (meth == 3) {
      o.joint = 1;
      for (int g = 0; g < 2; g++) {
        const int *k = g ? (const int[3]){RTF_OUT_DX, RTF_OUT_DY, RTF_OUT_DZ}
                         : (const int[3]){RTF_OUT_X, RTF_OUT_Y, RTF_OUT_Z};
        double ss = 0;
        for (int i = 0; i < 3; i++) ss += dense8_rms[k[i]] * dense8_rms[k[i]];
        for (int i = 0; i < 3; i++) o.tol_out[k[i]] = sqrt(ss);
      }
    }
    rtf_model *m;
    rtf_build_report rep;
    if (rtf_build_model(sets, 1, &o, &m, &rep, &e)) {
      fprintf(stderr, "bench/eval: %s\n", e.msg);
      continue;
    }
    pathctx pc = {L, &r, reps, exact_ns, match_names[meth], o.max_degree, dense8_err,
                  dense8_ns, dense8_dir, &best_ratio, &best_ev, best_name};
    on_budget(&pc, m->wl[0].poly[RTF_OUT_Y].terms.n, m, &rep);
    printf("#   %s terms: x %zu y %zu dx %zu dy %zu\n", pc.name, rep.nterms[RTF_OUT_X],
           rep.nterms[RTF_OUT_Y], rep.nterms[RTF_OUT_DX], rep.nterms[RTF_OUT_DY]);
    rtf_model_free(m);
  }
  printf("# dense degree 8 (full, 165 terms per output): %.4f um, %.5f mrad at %.1f ns/ray\n",
         dense8_err, dense8_dir, dense8_ns);
  printf("# fastest sparse model at least as accurate in position and direction: %.2fx faster "
         "than dense degree 8 (whole model)\n",
         best_ratio);
  if (dense8_ev && best_ev) {
    /* Polynomial inputs spread over the dense model's box of the data set:
     * the cost has no branches on values, so any spread does. */
    enum { NP = 20000 };
    double *py = malloc(NP * sizeof(double)), *pdx = malloc(NP * sizeof(double)),
           *pdy = malloc(NP * sizeof(double));
    rtf_rng g;
    rtf_rng_seed(&g, 5, 0);
    double ymax = 0, dmax = 0;
    for (size_t i = 0; i < rd->n; i++) {
      ymax = fmax(ymax, hypot(rd->in.ox[i], rd->in.oy[i]));
      dmax = fmax(dmax, hypot(rd->in.dx[i], rd->in.dy[i]));
    }
    for (size_t i = 0; i < NP; i++) {
      py[i] = ymax * rtf_rng_uniform(&g);
      pdx[i] = dmax * (2 * rtf_rng_uniform(&g) - 1);
      pdy[i] = dmax * (2 * rtf_rng_uniform(&g) - 1);
    }
    const rtf_polyeval *ev[2] = {best_ev, dense8_ev};
    const char *label[2] = {best_name, "dense 8"};
    double gen_ratio;
    if (!bench_codegen(ev, label, NP, py, pdx, pdy, &gen_ratio))
      printf("# the same two polynomial sets as generated C, each at its fastest build: "
             "sparse %.2fx faster than dense degree 8\n",
             gen_ratio);
    free(py), free(pdx), free(pdy);
  }
  rtf_polyeval_free(dense8_ev);
  rtf_polyeval_free(best_ev);
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  return 0;
}
