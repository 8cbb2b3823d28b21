/* eval_poly.c: benchmark of polynomial evaluation (ns per ray, single thread,
 * batched, double and float, dense full vs parity term sets for degrees
 * 4..16, sparse sets of 10..200 terms per output and the term sets of a real
 * selection, side by side in one process); with --model FILE.json, of that
 * model's polynomials against a dense full degree-8 set, alternating the two
 * and keeping each one's best, and with DENSE.json LENS after it, of both
 * whole models (rtf_model_apply_batch) against the lens's batched exact
 * trace; with --fit, of fit times on a paper-sized synthetic data set
 * (860,000 mirrored rows): dense degree 16 (full and parity) and greedy OLS
 * from a degree-15 parity dictionary; with --codegen FILE.json DENSE.json, of
 * both models' polynomials as generated C (rtf_polyeval_write_c, compiled
 * here by the configured compiler at -O3, and with AVX2 and FMA where the
 * processor has them), alternating, next to the built-in evaluator, and the
 * built-in evaluator against its own interpreted loops (RTF_POLY_JIT=0).
 * Not a test: it prints numbers, it decides nothing. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>
#include <dlfcn.h>

#include "clock.h"
#include "codegen.h"
#include "limits.h"
#include "rtf.h"
#include <jansson.h>

static const double S[3] = {12, 0.45, 0.45};

/* This machine's throughput, measured once at the start of the run: each
 * polynomial row shows the time its operations would take at the FMA
 * throughput (ops / 2 fused multiply-adds per ray, lane by lane). */
static bench_limits LIM;
static double fma_floor(size_t ops) { return 0.5 * (double)ops * LIM.fma_ns; }
static double fma_floor_f(size_t ops) { return 0.5 * (double)ops * LIM.fma_ns_f; }

static void die(const rtf_error *e) {
  fprintf(stderr, "eval_poly: %s\n", e->msg);
  exit(1);
}

/* A plain polynomial on t with scaled coefficients in [-1, 1]. */
static void random_poly(const rtf_terms *t, rtf_rng *g, rtf_poly *p) {
  double *c = rtf_malloc_array(t->n + 1, sizeof(double));
  for (size_t i = 0; i < t->n; i++) c[i] = 2 * rtf_rng_uniform(g) - 1;
  rtf_error e;
  if (rtf_poly_from_scaled(t, c, S, p, &e)) die(&e);
  rtf_free(c);
}

/* ns per ray of the best of `reps` batched passes over n rays. */
static void bench_eval(int degree, int parity, size_t n, const double *y, const double *dx,
                       const double *dy, const float *yf, const float *dxf, const float *dyf,
                       double **out, float **outf, rtf_rng *g) {
  static const int outs[4] = {RTF_OUT_X, RTF_OUT_Y, RTF_OUT_DX, RTF_OUT_DY};
  rtf_poly P[4];
  const rtf_poly *pp[4];
  size_t terms = 0;
  rtf_error e;
  for (int k = 0; k < 4; k++) {
    rtf_terms t;
    int st = parity ? rtf_terms_parity(degree, outs[k], &t, &e) : rtf_terms_full(degree, &t, &e);
    if (st) die(&e);
    random_poly(&t, g, &P[k]);
    terms += t.n;
    pp[k] = &P[k];
    rtf_terms_free(&t);
  }
  rtf_polyeval *ev;
  if (rtf_polyeval_new(pp, 4, &ev, &e)) die(&e);
  double best = INFINITY, bestf = INFINITY;
  for (int r = 0; r < 15; r++) {
    double t0 = bench_now();
    rtf_polyeval_batch(ev, n, y, dx, dy, out);
    double t1 = bench_now();
    rtf_polyeval_batch_f(ev, n, yf, dxf, dyf, outf);
    double t2 = bench_now();
    if (t1 - t0 < best) best = t1 - t0;
    if (t2 - t1 < bestf) bestf = t2 - t1;
  }
  /* Worst float32 deviation, as a sanity figure (units of the outputs). */
  double fdev = 0;
  for (size_t i = 0; i < n; i += 97)
    for (int k = 0; k < 4; k++) fdev = fmax(fdev, fabs(out[k][i] - outf[k][i]));
  printf("%-6d %-6s %8zu %10zu %12zu %10.1f %10.1f %12.3g %9.2f %9.2f\n", degree,
         parity ? "parity" : "full", terms / 4, rtf_polyeval_nmonomials(ev), rtf_polyeval_ops(ev),
         1e9 * best / (double)n, 1e9 * bestf / (double)n, fdev, fma_floor(rtf_polyeval_ops(ev)),
         fma_floor_f(rtf_polyeval_ops(ev)));
  rtf_polyeval_free(ev);
  for (int k = 0; k < 4; k++) rtf_poly_free(&P[k]);
}

/* Sparse models: k terms per output drawn (deterministically) from the
 * degree-15 parity dictionaries, as a greedy selection would leave them. */
static void bench_sparse(size_t kterms, size_t n, const double *y, const double *dx,
                         const double *dy, const float *yf, const float *dxf, const float *dyf,
                         double **out, float **outf, rtf_rng *g) {
  static const int outs[4] = {RTF_OUT_X, RTF_OUT_Y, RTF_OUT_DX, RTF_OUT_DY};
  rtf_poly P[4];
  const rtf_poly *pp[4];
  rtf_error e;
  for (int k = 0; k < 4; k++) {
    rtf_terms d, t;
    if (rtf_terms_parity(15, outs[k], &d, &e)) die(&e);
    size_t m = kterms < d.n ? kterms : d.n;
    int *a = malloc(3 * m * sizeof(int));
    /* Selection sampling: each term kept with the probability that leaves
     * exactly m in dictionary order. */
    size_t j = 0;
    for (size_t i = 0; i < d.n && j < m; i++)
      if ((double)(d.n - i) * rtf_rng_uniform(g) < (double)(m - j)) {
        a[j] = d.a[i], a[m + j] = d.b[i], a[2 * m + j] = d.c[i];
        j++;
      }
    if (rtf_terms_list(m, a, a + m, a + 2 * m, &t, &e)) die(&e);
    random_poly(&t, g, &P[k]);
    pp[k] = &P[k];
    free(a);
    rtf_terms_free(&d);
    rtf_terms_free(&t);
  }
  rtf_polyeval *ev;
  if (rtf_polyeval_new(pp, 4, &ev, &e)) die(&e);
  double best = INFINITY, bestf = INFINITY;
  for (int r = 0; r < 15; r++) {
    double t0 = bench_now();
    rtf_polyeval_batch(ev, n, y, dx, dy, out);
    double t1 = bench_now();
    rtf_polyeval_batch_f(ev, n, yf, dxf, dyf, outf);
    double t2 = bench_now();
    if (t1 - t0 < best) best = t1 - t0;
    if (t2 - t1 < bestf) bestf = t2 - t1;
  }
  printf("%-6s %-6s %8zu %10zu %12zu %10.1f %10.1f %12s %9.2f %9.2f\n", "<=15", "sparse", kterms,
         rtf_polyeval_nmonomials(ev), rtf_polyeval_ops(ev), 1e9 * best / (double)n,
         1e9 * bestf / (double)n, "-", fma_floor(rtf_polyeval_ops(ev)),
         fma_floor_f(rtf_polyeval_ops(ev)));
  rtf_polyeval_free(ev);
  for (int k = 0; k < 4; k++) rtf_poly_free(&P[k]);
}

/* Best ns per ray of one batched pass (double, and float into *nsf). */
static double time_pass(const rtf_polyeval *ev, size_t n, const double *y, const double *dx,
                        const double *dy, const float *yf, const float *dxf, const float *dyf,
                        double **out, float **outf, double *nsf) {
  double t0 = bench_now();
  rtf_polyeval_batch(ev, n, y, dx, dy, out);
  double t1 = bench_now();
  rtf_polyeval_batch_f(ev, n, yf, dxf, dyf, outf);
  double t2 = bench_now();
  *nsf = 1e9 * (t2 - t1) / (double)n;
  return 1e9 * (t1 - t0) / (double)n;
}

/* A fitted model's x, y, dx, dy polynomials (first wavelength) against a
 * dense full degree-8 set with random coefficients, timed alternately 40
 * times each so that the machine's load hits both alike. */
static void bench_model(const char *path, size_t n, const double *y, const double *dx,
                        const double *dy, const float *yf, const float *dxf, const float *dyf,
                        double **out, float **outf, rtf_rng *g) {
  static const int outs[4] = {RTF_OUT_X, RTF_OUT_Y, RTF_OUT_DX, RTF_OUT_DY};
  rtf_model *m;
  rtf_error e;
  if (rtf_model_load(path, &m, &e)) die(&e);
  rtf_poly D[4];
  const rtf_poly *pd[4], *pm[4];
  size_t nm = 0;
  for (int k = 0; k < 4; k++) {
    rtf_terms t;
    if (rtf_terms_full(8, &t, &e)) die(&e);
    random_poly(&t, g, &D[k]);
    pd[k] = &D[k];
    rtf_terms_free(&t);
    if (m->wl[0].present[outs[k]]) pm[nm++] = &m->wl[0].poly[outs[k]];
  }
  if (nm != 4) fprintf(stderr, "eval_poly: %s holds %zu of x, y, dx, dy\n", path, nm);
  rtf_polyeval *evd, *evm;
  if (rtf_polyeval_new(pd, 4, &evd, &e) || rtf_polyeval_new(pm, nm, &evm, &e)) die(&e);
  double bd = INFINITY, bdf = INFINITY, bm = INFINITY, bmf = INFINITY, f;
  for (int r = 0; r < 40; r++) {
    bd = fmin(bd, time_pass(evd, n, y, dx, dy, yf, dxf, dyf, out, outf, &f));
    bdf = fmin(bdf, f);
    bm = fmin(bm, time_pass(evm, n, y, dx, dy, yf, dxf, dyf, out, outf, &f));
    bmf = fmin(bmf, f);
  }
  printf("%s against dense full degree 8, %zu rays, best of 40 alternating passes\n", path, n);
  printf("%-22s %10s %12s %10s %10s %10s %10s\n", "set", "monomials", "ops/ray", "ns/ray",
         "ns/ray f32", "fma_floor", "floor f32");
  printf("%-22s %10zu %12zu %10.1f %10.1f %10.2f %10.2f\n", "dense full degree 8",
         rtf_polyeval_nmonomials(evd), rtf_polyeval_ops(evd), bd, bdf,
         fma_floor(rtf_polyeval_ops(evd)), fma_floor_f(rtf_polyeval_ops(evd)));
  char label[64];
  snprintf(label, sizeof label, "model %zu+%zu+%zu+%zu", m->wl[0].poly[RTF_OUT_X].terms.n,
           m->wl[0].poly[RTF_OUT_Y].terms.n, m->wl[0].poly[RTF_OUT_DX].terms.n,
           m->wl[0].poly[RTF_OUT_DY].terms.n);
  printf("%-22s %10zu %12zu %10.1f %10.1f %10.2f %10.2f\n", label, rtf_polyeval_nmonomials(evm),
         rtf_polyeval_ops(evm), bm, bmf, fma_floor(rtf_polyeval_ops(evm)),
         fma_floor_f(rtf_polyeval_ops(evm)));
  printf("dense / model: ops %.2f, time %.2f (double), %.2f (float)\n",
         (double)rtf_polyeval_ops(evd) / (double)rtf_polyeval_ops(evm), bd / bm, bdf / bmf);
  rtf_polyeval_free(evd);
  rtf_polyeval_free(evm);
  for (int k = 0; k < 4; k++) rtf_poly_free(&D[k]);
  rtf_model_free(m);
}

/* Term sets of a real selection: greedy OLS on dgauss28deg (rtf trace
 * defaults, --sparse ols --max-degree 11, per-output tolerances at the
 * training RMS of dense degree 8), x, y, dx, dy, each ended by {255}. */
static const unsigned char real_sets[][3] = {
    /* x, 26 terms */
    {0,1,0}, {2,1,0}, {1,1,1}, {0,3,0}, {0,1,2}, {4,1,0}, {3,1,1}, {2,3,0}, {2,1,2}, {0,5,0},
    {0,3,2}, {0,1,4}, {3,3,1}, {1,5,1}, {1,3,3}, {0,7,0}, {0,1,6}, {5,1,3}, {3,3,3}, {1,7,1},
    {1,1,7}, {0,5,4}, {0,3,6}, {4,3,4}, {1,1,9}, {0,5,6}, {255},
    /* y, 39 terms */
    {1,0,0}, {0,0,1}, {3,0,0}, {2,0,1}, {1,2,0}, {1,0,2}, {0,2,1}, {0,0,3}, {5,0,0}, {3,2,0},
    {3,0,2}, {2,0,3}, {1,2,2}, {1,0,4}, {0,4,1}, {0,2,3}, {0,0,5}, {7,0,0}, {6,0,1}, {5,2,0},
    {5,0,2}, {4,2,1}, {4,0,3}, {2,4,1}, {2,2,3}, {1,2,4}, {0,4,3}, {0,2,5}, {0,0,7}, {9,0,0},
    {8,0,1}, {6,0,3}, {4,4,1}, {2,2,5}, {1,0,8}, {0,8,1}, {6,4,1}, {2,0,9}, {1,0,10}, {255},
    /* dx, 32 terms */
    {0,1,0}, {2,1,0}, {1,1,1}, {0,3,0}, {0,1,2}, {4,1,0}, {3,1,1}, {2,3,0}, {1,3,1}, {0,5,0},
    {0,3,2}, {0,1,4}, {6,1,0}, {5,1,1}, {4,3,0}, {4,1,2}, {3,1,3}, {2,1,4}, {1,1,5}, {0,3,4},
    {0,1,6}, {6,3,0}, {5,3,1}, {4,3,2}, {3,5,1}, {2,7,0}, {1,7,1}, {0,9,0}, {0,7,2}, {5,1,5},
    {2,1,8}, {1,1,9}, {255},
    /* dy, 38 terms */
    {1,0,0}, {0,0,1}, {3,0,0}, {2,0,1}, {1,2,0}, {1,0,2}, {0,2,1}, {0,0,3}, {5,0,0}, {4,0,1},
    {3,2,0}, {3,0,2}, {2,2,1}, {2,0,3}, {1,4,0}, {1,2,2}, {1,0,4}, {0,4,1}, {0,2,3}, {0,0,5},
    {7,0,0}, {6,0,1}, {5,0,2}, {4,0,3}, {3,2,2}, {1,6,0}, {0,0,7}, {8,0,1}, {5,0,4}, {2,4,3},
    {1,4,4}, {0,8,1}, {0,4,5}, {0,2,7}, {3,6,2}, {3,4,4}, {0,10,1}, {0,0,11}, {255},
};

/* The real selection above, with random coefficients, against dense full
 * degree 8, alternating as bench_model does. */
static void bench_real(size_t n, const double *y, const double *dx, const double *dy,
                       const float *yf, const float *dxf, const float *dyf, double **out,
                       float **outf, rtf_rng *g) {
  rtf_poly P[4], D[4];
  const rtf_poly *pp[4], *pd[4];
  rtf_error e;
  size_t i = 0, nt[4];
  for (int k = 0; k < 4; k++) {
    int a[64], b[64], c[64];
    size_t m = 0;
    for (; real_sets[i][0] != 255; i++, m++)
      a[m] = real_sets[i][0], b[m] = real_sets[i][1], c[m] = real_sets[i][2];
    i++;
    rtf_terms t;
    if (rtf_terms_list(m, a, b, c, &t, &e)) die(&e);
    random_poly(&t, g, &P[k]);
    rtf_terms_free(&t);
    if (rtf_terms_full(8, &t, &e)) die(&e);
    random_poly(&t, g, &D[k]);
    rtf_terms_free(&t);
    pp[k] = &P[k], pd[k] = &D[k], nt[k] = m;
  }
  rtf_polyeval *ev, *evd;
  if (rtf_polyeval_new(pp, 4, &ev, &e) || rtf_polyeval_new(pd, 4, &evd, &e)) die(&e);
  double bs = INFINITY, bsf = INFINITY, bd = INFINITY, bdf = INFINITY, f;
  for (int r = 0; r < 30; r++) {
    bd = fmin(bd, time_pass(evd, n, y, dx, dy, yf, dxf, dyf, out, outf, &f));
    bdf = fmin(bdf, f);
    bs = fmin(bs, time_pass(ev, n, y, dx, dy, yf, dxf, dyf, out, outf, &f));
    bsf = fmin(bsf, f);
  }
  printf("%-6s %-6s %8s %10zu %12zu %10.1f %10.1f %12s %9.2f %9.2f   x %zu y %zu dx %zu dy %zu\n",
         "<=11", "real", "-", rtf_polyeval_nmonomials(ev), rtf_polyeval_ops(ev), bs, bsf, "-",
         fma_floor(rtf_polyeval_ops(ev)), fma_floor_f(rtf_polyeval_ops(ev)), nt[0], nt[1], nt[2],
         nt[3]);
  printf("%-6s %-6s %8s %10zu %12zu %10.1f %10.1f %12s %9.2f %9.2f   (alternating with the row above)\n",
         "8", "full", "165", rtf_polyeval_nmonomials(evd), rtf_polyeval_ops(evd), bd, bdf, "-",
         fma_floor(rtf_polyeval_ops(evd)), fma_floor_f(rtf_polyeval_ops(evd)));
  printf("dense full 8 / real selection: ops %.2f, time %.2f (double), %.2f (float)\n",
         (double)rtf_polyeval_ops(evd) / (double)rtf_polyeval_ops(ev), bd / bs, bdf / bsf);
  rtf_polyeval_free(ev);
  rtf_polyeval_free(evd);
  for (int k = 0; k < 4; k++) rtf_poly_free(&P[k]), rtf_poly_free(&D[k]);
}

/* ---- the floor of a model outside its polynomials ---- */

/* A minimal-ellipse ray-pass function as plain arrays (read back through
 * its JSON), with pbrt's rule of the first position >= r found from evenly
 * spaced positions by one multiply (what a data set's heights are). */
typedef struct ref_ellipse {
  size_t n;
  double p0, h, ih, *pos, *rx, *ry, *cx, *cy;
} ref_ellipse;

static int ref_ellipse_get(const rtf_raypass *rp, ref_ellipse *e) {
  memset(e, 0, sizeof *e);
  if (!rp || strcmp(rtf_raypass_method_name(rp), "minimalellipse") != 0) return 0;
  json_t *o;
  rtf_error err;
  if (rtf_raypass_to_json(rp, &o, &err)) return 0;
  static const char *const keys[5] = {"positions", "radiiX", "radiiY", "centersX", "centersY"};
  double **dst[5] = {&e->pos, &e->rx, &e->ry, &e->cx, &e->cy};
  json_t *a = json_object_get(o, keys[0]);
  e->n = json_array_size(a);
  for (int k = 0; k < 5; k++) {
    json_t *v = json_object_get(o, keys[k]);
    *dst[k] = malloc((e->n + 1) * sizeof(double));
    for (size_t i = 0; i < e->n; i++) (*dst[k])[i] = json_number_value(json_array_get(v, i));
  }
  json_decref(o);
  if (e->n < 2) return 0;
  e->p0 = e->pos[0];
  e->h = (e->pos[e->n - 1] - e->p0) / (double)(e->n - 1);
  e->ih = 1 / e->h;
  for (size_t i = 0; i < e->n; i++)
    if (fabs(e->pos[i] - (e->p0 + e->h * (double)i)) > 1e-9 * e->h) return 0; /* not even */
  return 1;
}

static void ref_ellipse_free(ref_ellipse *e) {
  free(e->pos), free(e->rx), free(e->ry), free(e->cx), free(e->cy);
}

/* Everything rtf_model_apply_batch does but the polynomials, in one fused
 * loop the compiler vectorises (AVX2 and FMA where the processor has them):
 * to the input plane, rotation to +y, domain, the ellipse test (pbrt's, with
 * divisions), the unit direction and rotation back, from polynomial values
 * computed beforehand (poly[k][i], every ray). No compaction: the floor of
 * the same work written as one loop. */
#if defined(__x86_64__) && defined(__GNUC__)
__attribute__((target_clones("avx2,fma", "default")))
#endif
static void ref_fused(const rtf_model *m, const ref_ellipse *e, size_t n, const rtf_raybatch *in,
                      double *const *poly, rtf_raybatch *out, uint8_t *st) {
  const double zin = -m->planeoffsetinput, pd = rtf_raypass_plane_distance(m->wl[0].raypass), hmax = m->domain.max_height * (1 + 1e-9),
               dx0 = m->domain.dx[0], dx1 = m->domain.dx[1], dy0 = m->domain.dy[0],
               dy1 = m->domain.dy[1], thick = m->thickness + m->planeoffsetoutput;
  const double p0 = e->p0, ih = e->ih, *rxv = e->rx, *ryv = e->ry, *cxv = e->cx, *cyv = e->cy;
  const double last = e->pos[e->n - 1];
  const int nm = (int)e->n - 1;
  const double h = e->h;
  const double *restrict ox = in->ox, *restrict oy = in->oy, *restrict oz = in->oz,
                        *restrict dx = in->dx, *restrict dy = in->dy, *restrict dz = in->dz;
  const double *restrict px_ = poly[0], *restrict py_ = poly[1], *restrict pdx = poly[2],
                        *restrict pdy = poly[3];
  double *restrict Ox = out->ox, *restrict Oy = out->oy, *restrict Oz = out->oz,
                  *restrict Dx = out->dx, *restrict Dy = out->dy, *restrict Dz = out->dz;
#pragma omp simd
  for (size_t i = 0; i < n; i++) {
    double idz = 1 / dz[i], t = (zin - oz[i]) * idz;
    double x = ox[i] + t * dx[i], y = oy[i] + t * dy[i];
    double rr = sqrt(x * x + y * y), ir = 1 / rr;
    double a = rr > 0 ? x * ir : 1, b = rr > 0 ? y * ir : 0; /* pbrt-v4 on the axis */
    double dxr = dx[i] * b - dy[i] * a, dyr = dx[i] * a + dy[i] * b;
    int ok = (dz[i] > 0) & !(rr > hmax) & !(dxr < dx0) & !(dxr > dx1) & !(dyr < dy0) & !(dyr > dy1);
    double qa = pd * idz, qx = qa * dxr, qy = rr + qa * dyr;
    /* 32-bit indices: AVX2 converts and gathers with them */
    double kc = ceil((rr - p0) * ih);
    kc = kc < 1 ? 1 : kc > nm ? nm : kc;
    int k = (int)kc;
    double f = rr > p0 ? (rr - (p0 + (kc - 1) * h)) * ih : 0;
    double erx = rxv[k - 1] + f * (rxv[k] - rxv[k - 1]), ery = ryv[k - 1] + f * (ryv[k] - ryv[k - 1]);
    double ecx = cxv[k - 1] + f * (cxv[k] - cxv[k - 1]), ecy = cyv[k - 1] + f * (cyv[k] - cyv[k - 1]);
    double ex = (qx - ecx) / erx, ey = (qy - ecy) / ery;
    ok &= (ex * ex + ey * ey <= 1) & (rr <= last);
    double odx = pdx[i], ody = pdy[i], q = 1 - odx * odx - ody * ody;
    ok &= q >= 0;
    st[i] = (uint8_t)!ok;
    Dz[i] = ok ? sqrt(fabs(q)) : NAN;
    Dx[i] = ok ? odx * b + ody * a : NAN;
    Dy[i] = ok ? -odx * a + ody * b : NAN;
    Ox[i] = ok ? px_[i] * b + py_[i] * a : NAN;
    Oy[i] = ok ? -px_[i] * a + py_[i] * b : NAN;
    Oz[i] = ok ? thick : NAN;
  }
}

/* Arithmetic per ray of each stage outside the polynomials, counted from
 * lib/model_batch.c and the ray-pass queries (adds, multiplies, compares and
 * blends as one operation each at the FMA throughput; divisions and square
 * roots at the divider's): what the stage would cost at this machine's
 * limit with no memory traffic and no shuffles. */
typedef struct stage_ops {
  double ops, div, sqrt;
} stage_ops;
/* Vector operations per four rays (so per ray at the lane throughput),
 * counted from lib/model_batch.c as it stands: pass A's first loop, to the
 * input plane, rotation, domain masks and codes, ray-pass plane (36, two
 * divisions, one square root); its status and packing loop (5: the
 * domain's code, vignetted, kept lanes; permutations not counted); pass C,
 * the unit direction, rotation back, NAN blends and the refused-direction
 * status (26, one square root). */
static const stage_ops PASSES_OPS = {36 + 5 + 26, 2, 2};
/* The queries, counted from lib/raypass_impl.h the same way (shuffles and
 * table loads not counted); the mask's for its shortcut over regular
 * intervals, which nearly every group of four takes: the interval, its
 * weight and centre, refusals, node coordinates and offsets (78), the
 * corner values widened, both slices' bilinear values and their weighted
 * sum (40). */
static stage_ops query_ops(const rtf_raypass *rp, size_t ncircles) {
  const char *m = rp ? rtf_raypass_method_name(rp) : "";
  if (!strcmp(m, "nnmask")) return (stage_ops){78 + 40, 0, 0};
  if (!strcmp(m, "minimalellipse")) return (stage_ops){24 + 7, 0, 0};
  if (!strcmp(m, "radial")) return (stage_ops){25 + 7, 1, 0};
  if (!strcmp(m, "circles")) return (stage_ops){5 * (double)ncircles + 5, 0, 0};
  return (stage_ops){0, 0, 0};
}
static double at_limit(stage_ops o, const bench_limits *lim) {
  return o.ops * lim->fma_ns + o.div * lim->div_ns + o.sqrt * lim->sqrt_ns;
}

/* The non-polynomial cost of model ms (an output-plane model), stage by
 * stage, side by side in one process, its polynomials as generated C (fn):
 *  - the whole model, and its polynomials alone on the same passing rays in
 *    the same calls (the passing rays of each of apply_batch's blocks,
 *    rtf_model_batch_block): their difference is the cost outside them;
 *  - the same with the ray-pass function taken away (every ray in the
 *    domain goes on to the polynomials): the passes of lib/model_batch.c
 *    (its pass A then has no query; with one, the query runs inside it);
 *  - the ray-pass query alone on the rays' own (r, px, py), in apply_batch's
 *    blocks;
 *  - a copy of the six input arrays to the six outputs: the memory traffic
 *    any batched model pays;
 *  - for evenly spaced ellipses, a fused one-loop reference of the same work;
 * next to each stage its arithmetic at the machine's FMA, divide and square
 * root throughput measured in this run (stage_ops). */
static void bench_floor(rtf_model *ms, rtf_poly_batch_fn fn, const rtf_raydata *rd, const char *order,
                        bench_limits *lim) {
  enum { BLOCK = 256, NV = 7 };
  if (ms->use_dz_polynomial || ms->dir) {
    printf("(no stage table: the model needs an output plane and cartesian directions)\n");
    return;
  }
  ref_ellipse e;
  const int fused = ref_ellipse_get(ms->wl[0].raypass, &e);
  rtf_error err;
  const size_t n = rd->n;
  const rtf_raybatch *in = &rd->in;
  rtf_raypass *const rp = ms->wl[0].raypass;
  double *b[6], *pv[6], *cin[3], *cin0[3], *ws = malloc(rtf_model_workspace_size(BLOCK) * sizeof(double));
  double *qr = malloc(n * sizeof(double)), *qx = malloc(n * sizeof(double)), *qy = malloc(n * sizeof(double));
  uint8_t *st = malloc(n), *st2 = malloc(n), *qc = malloc(n);
  for (int k = 0; k < 6; k++) b[k] = malloc(n * sizeof(double)), pv[k] = malloc(n * sizeof(double));
  for (int k = 0; k < 3; k++) cin[k] = malloc(n * sizeof(double)), cin0[k] = malloc(n * sizeof(double));
  if (rtf_model_set_poly_fn(ms, 0, fn, &err)) die(&err);
  rtf_raybatch bo = {n, b[0], b[1], b[2], b[3], b[4], b[5]};
  ms->wl[0].raypass = NULL;
  rtf_model_apply_batch(ms, 0, in, &bo, st2, ws);
  ms->wl[0].raypass = rp;
  rtf_model_apply_batch(ms, 0, in, &bo, st, ws);
  /* the polynomial inputs of the passing rays (with and without the
   * ray-pass function), every ray's query, and every ray's polynomial
   * values for the reference (its outputs x, y, dx, dy by slot) */
  size_t np = 0, np0 = 0;
  double *all_in[3] = {pv[4], pv[5], b[0]};
  const double pd = rp ? rtf_raypass_plane_distance(rp) : 0;
  for (size_t i = 0; i < n; i++) {
    rtf_ray r = {{in->ox[i], in->oy[i], in->oz[i]}, {in->dx[i], in->dy[i], in->dz[i]}};
    double ux, uy;
    rtf_model_input(ms, &r, &all_in[0][i], &all_in[1][i], &all_in[2][i], &ux, &uy);
    const double aa = pd / in->dz[i];
    qr[i] = all_in[0][i], qx[i] = aa * all_in[1][i], qy[i] = all_in[0][i] + aa * all_in[2][i];
    if (st[i] == RTF_MODEL_PASS)
      cin[0][np] = all_in[0][i], cin[1][np] = all_in[1][i], cin[2][np] = all_in[2][i], np++;
    if (st2[i] == RTF_MODEL_PASS)
      cin0[0][np0] = all_in[0][i], cin0[1][np0] = all_in[1][i], cin0[2][np0] = all_in[2][i], np0++;
  }
  {
    double *o[6] = {b[1], b[2], b[3], b[4], b[5], pv[0]};
    double *vals[6];
    const rtf_model_wl *w = &ms->wl[0];
    size_t ns = rtf_polyeval_noutputs(w->ev);
    for (size_t k = 0; k < ns; k++) vals[k] = o[k];
    fn(n, all_in[0], all_in[1], all_in[2], vals);
    int src[4] = {w->slot[RTF_OUT_X], w->slot[RTF_OUT_Y], w->slot[RTF_OUT_DX], w->slot[RTF_OUT_DY]};
    double tmp[4];
    for (size_t i = 0; i < n; i++) {
      for (int q = 0; q < 4; q++) tmp[q] = vals[src[q]][i];
      for (int q = 0; q < 4; q++) pv[q][i] = tmp[q];
    }
  }
  /* the polynomials' calls inside apply_batch: per block of blk rays (within
   * each BLOCK-ray call) its passing rays, with and without the ray-pass */
  const size_t blk1 = rtf_model_batch_block(ms, 0);
  ms->wl[0].raypass = NULL;
  const size_t blk0 = rtf_model_batch_block(ms, 0);
  ms->wl[0].raypass = rp;
  size_t *calls[2], ncalls[2] = {0, 0};
  for (int v = 0; v < 2; v++) {
    const size_t bk = v ? blk0 : blk1;
    const uint8_t *sv = v ? st2 : st;
    calls[v] = malloc((n / bk + n / BLOCK + 2) * sizeof(size_t));
    for (size_t o = 0; o < n; o += BLOCK)
      for (size_t s0 = o; s0 < o + BLOCK && s0 < n; s0 += bk) {
        size_t c = 0;
        for (size_t i = s0; i < s0 + bk && i < o + BLOCK && i < n; i++) c += sv[i] == RTF_MODEL_PASS;
        if (c) calls[v][ncalls[v]++] = c;
      }
  }
  double *vout[6];
  for (int k = 0; k < 6; k++) vout[k] = b[k];
  double best[NV];
  for (int w = 0; w < NV; w++) best[w] = INFINITY;
  for (int r = 0; r < 30; r++) {
    bench_limits_update(lim);
    for (int w = 0; w < NV; w++) {
      if (w == 6 && !fused) continue;
      ms->wl[0].raypass = w == 2 ? NULL : rp;
      double t0 = bench_now();
      if (w == 0 || w == 2) {
        for (size_t o = 0; o < n; o += BLOCK) {
          size_t mm = n - o < BLOCK ? n - o : BLOCK;
          rtf_raybatch bi = {mm, in->ox + o, in->oy + o, in->oz + o, in->dx + o, in->dy + o, in->dz + o};
          rtf_raybatch bb = {mm, b[0] + o, b[1] + o, b[2] + o, b[3] + o, b[4] + o, b[5] + o};
          rtf_model_apply_batch(ms, 0, &bi, &bb, st + o, ws);
        }
      } else if (w == 1 || w == 3) {
        /* the passing rays in the calls apply_batch makes */
        double *const *ci = w == 1 ? cin : cin0;
        const int v = w == 3;
        for (size_t k = 0, o = 0; k < ncalls[v]; o += calls[v][k++]) {
          double *vv[6];
          for (int q = 0; q < 6; q++) vv[q] = vout[q] + o;
          fn(calls[v][k], ci[0] + o, ci[1] + o, ci[2] + o, vv);
        }
      } else if (w == 4) {
        if (rp)
          for (size_t o = 0; o < n; o += blk1)
            rtf_raypass_classify_batch(rp, n - o < blk1 ? n - o : blk1, qr + o, qx + o, qy + o, qc + o);
      } else if (w == 5) {
        const double *src[6] = {in->ox, in->oy, in->oz, in->dx, in->dy, in->dz};
        for (size_t o = 0; o < n; o += BLOCK) {
          size_t mm = n - o < BLOCK ? n - o : BLOCK;
          for (int k = 0; k < 6; k++) memcpy(b[k] + o, src[k] + o, mm * sizeof(double));
          memset(st + o, 0, mm);
        }
      } else {
        for (size_t o = 0; o < n; o += BLOCK) {
          size_t mm = n - o < BLOCK ? n - o : BLOCK;
          rtf_raybatch bi = {mm, in->ox + o, in->oy + o, in->oz + o, in->dx + o, in->dy + o, in->dz + o};
          rtf_raybatch bb = {mm, b[0] + o, b[1] + o, b[2] + o, b[3] + o, b[4] + o, b[5] + o};
          double *pp[4] = {pv[0] + o, pv[1] + o, pv[2] + o, pv[3] + o};
          ref_fused(ms, &e, mm, &bi, pp, &bb, st2 + o);
        }
      }
      best[w] = fmin(best[w], 1e9 * (bench_now() - t0) / (double)n);
    }
  }
  ms->wl[0].raypass = rp;
  rtf_model_apply_batch(ms, 0, in, &bo, st, ws);
  size_t ncirc = 0;
  if (rp && !strcmp(rtf_raypass_method_name(rp), "circles")) {
    json_t *o;
    if (!rtf_raypass_to_json(rp, &o, &err)) {
      ncirc = json_array_size(json_object_get(o, "radii"));
      json_decref(o);
    }
  }
  const stage_ops qo = query_ops(rp, ncirc);
  const double lim_passes = at_limit(PASSES_OPS, lim), lim_query = at_limit(qo, lim);
  printf("\noutside the polynomials (%s, ray-pass %s, its polynomials as generated C), ns per ray\n"
         "of all %zu rays %s (%zu pass), best of 30 alternating passes; limit: the stage's\n"
         "arithmetic at this run's %.4f ns per FMA lane, %.3f per division, %.3f per square root (%s)\n",
         "first model", rp ? rtf_raypass_method_name(rp) : "none", n, order, np, lim->fma_ns, lim->div_ns,
         lim->sqrt_ns, lim->isa);
  printf("%-56s %8s %8s\n", "stage", "ns/ray", "limit");
  printf("%-56s %8.2f\n", "whole model (rtf_model_apply_batch)", best[0]);
  printf("%-56s %8.2f\n", "its polynomials alone, on the passing rays", best[1]);
  printf("%-56s %8.2f %8.2f\n", "whole minus polynomials", best[0] - best[1], lim_passes + lim_query);
  printf("%-56s %8.2f %8.2f\n", "  without the ray-pass: passes of model_batch.c",
         best[2] - best[3], lim_passes);
  printf("%-56s %8.2f %8.2f\n", "  so the ray-pass and its compaction",
         (best[0] - best[1]) - (best[2] - best[3]), lim_query);
  printf("%-56s %8.2f %8.2f\n", "  the ray-pass query alone (rtf_raypass_classify_batch)", best[4],
         lim_query);
  printf("%-56s %8.2f\n", "copy of 6 input arrays to 6 outputs (memory traffic)", best[5]);
  if (fused) {
    size_t agree = 0;
    for (size_t i = 0; i < n; i++) agree += (st[i] == 0) == (st2[i] == 0);
    printf("%-56s %8.2f   (pass/fail agree on %.4f%% of rays)\n",
           "fused reference (one loop, no compaction)", best[6], 100.0 * (double)agree / (double)n);
    printf("non-polynomial cost / fused reference: %.2f\n", (best[0] - best[1]) / best[6]);
  }
  printf("non-polynomial cost / its arithmetic at the limit: %.2f\n",
         (best[0] - best[1]) / (lim_passes + lim_query));
  if (rtf_model_set_poly_fn(ms, 0, NULL, &err)) die(&err);
  if (fused) ref_ellipse_free(&e);
  for (int k = 0; k < 6; k++) free(b[k]), free(pv[k]);
  for (int k = 0; k < 3; k++) free(cin[k]), free(cin0[k]);
  free(calls[0]), free(calls[1]);
  free(ws), free(st), free(st2), free(qc), free(qr), free(qx), free(qy);
}

/* rtf_model_compile against the same polynomials as bench-built generated C
 * and the built-in evaluator, whole model, alternating: the compiled path
 * should run at the generated code's speed. */
static void bench_compiled(const char *path, rtf_poly_batch_fn gen, const rtf_raydata *rd) {
  enum { BLOCK = 256 };
  rtf_error e;
  rtf_model *m[3];
  for (int k = 0; k < 3; k++)
    if (rtf_model_load(path, &m[k], &e)) die(&e);
  char dir[] = "/tmp/rtf-bench-compile-XXXXXX";
  if (!mkdtemp(dir)) return;
  double t0 = bench_now();
  size_t nc;
  int st = rtf_model_compile(m[1], dir, &nc, &e);
  double tc = bench_now() - t0;
  if (st) {
    printf("rtf_model_compile: %s\n", e.msg);
  } else if (rtf_model_set_poly_fn(m[2], 0, gen, &e)) {
    die(&e);
  } else {
    const size_t n = rd->n;
    double *b[6], *ws = malloc(rtf_model_workspace_size(BLOCK) * sizeof(double));
    uint8_t *stt = malloc(n);
    for (int k = 0; k < 6; k++) b[k] = malloc(n * sizeof(double));
    double best[3] = {INFINITY, INFINITY, INFINITY};
    for (int r = 0; r < 30; r++)
      for (int w = 0; w < 3; w++) {
        double t1 = bench_now();
        for (size_t o = 0; o < n; o += BLOCK) {
          size_t mm = n - o < BLOCK ? n - o : BLOCK;
          const rtf_raybatch *in = &rd->in;
          rtf_raybatch bi = {mm, in->ox + o, in->oy + o, in->oz + o, in->dx + o, in->dy + o, in->dz + o};
          rtf_raybatch bo = {mm, b[0] + o, b[1] + o, b[2] + o, b[3] + o, b[4] + o, b[5] + o};
          rtf_model_apply_batch(m[w], 0, &bi, &bo, stt + o, ws);
        }
        best[w] = fmin(best[w], 1e9 * (bench_now() - t1) / (double)n);
      }
    printf("\n%s, whole model, best of 30 alternating passes (compiled in %.2f s)\n", path, tc);
    printf("%-52s %10.2f\n", "built-in evaluator", best[0]);
    printf("%-52s %10.2f\n", "rtf_model_compile (compiled when loaded)", best[1]);
    printf("%-52s %10.2f\n", "generated C built by the bench", best[2]);
    printf("built-in / compiled: %.2f; compiled / generated: %.2f\n", best[0] / best[1],
           best[1] / best[2]);
    for (int k = 0; k < 6; k++) free(b[k]);
    free(ws), free(stt);
  }
  for (int k = 0; k < 3; k++) rtf_model_free(m[k]);
  char cmd[128];
  snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
  if (system(cmd) != 0) fprintf(stderr, "eval_poly: could not remove %s\n", dir);
}

/* Whole models in double and in float (rtf_model_apply_batch_f), built-in
 * evaluator, alternating; the float results' distance from the double ones
 * as a sanity figure (rtf eval judges float against the exact lens). */
static void bench_float(rtf_model *const mm[2], const char *const names[2], const rtf_raydata *rd,
                        const char *order) {
  enum { BLOCK = 256 };
  const size_t n = rd->n;
  const rtf_raybatch *in = &rd->in;
  double *b[6], *ws = malloc(rtf_model_workspace_size(BLOCK) * sizeof(double));
  float *fa[6], *fb[6], *wsf = malloc(rtf_model_workspace_size_f(BLOCK) * sizeof(float));
  uint8_t *st = malloc(n), *stf = malloc(n);
  const double *src[6] = {in->ox, in->oy, in->oz, in->dx, in->dy, in->dz};
  for (int k = 0; k < 6; k++) {
    b[k] = malloc(n * sizeof(double));
    fa[k] = malloc(n * sizeof(float)), fb[k] = malloc(n * sizeof(float));
    for (size_t i = 0; i < n; i++) fa[k][i] = (float)src[k][i];
  }
  printf("\nwhole models in double and in float (rtf_model_apply_batch_f), built-in evaluator, "
         "rays %s,\nbest of 30 alternating passes\n", order);
  printf("%-40s %10s %10s %8s %10s %12s\n", "model", "double ns", "float ns", "speedup",
         "agree %", "max dpos mm");
  for (int w = 0; w < 2; w++) {
    double best[2] = {INFINITY, INFINITY};
    for (int r = 0; r < 30; r++)
      for (int f = 0; f < 2; f++) {
        double t0 = bench_now();
        for (size_t o = 0; o < n; o += BLOCK) {
          size_t m = n - o < BLOCK ? n - o : BLOCK;
          if (f) {
            rtf_raybatch_f bi = {m, fa[0] + o, fa[1] + o, fa[2] + o, fa[3] + o, fa[4] + o, fa[5] + o};
            rtf_raybatch_f bo = {m, fb[0] + o, fb[1] + o, fb[2] + o, fb[3] + o, fb[4] + o, fb[5] + o};
            rtf_model_apply_batch_f(mm[w], 0, &bi, &bo, stf + o, wsf);
          } else {
            rtf_raybatch bi = {m, in->ox + o, in->oy + o, in->oz + o, in->dx + o, in->dy + o, in->dz + o};
            rtf_raybatch bo = {m, b[0] + o, b[1] + o, b[2] + o, b[3] + o, b[4] + o, b[5] + o};
            rtf_model_apply_batch(mm[w], 0, &bi, &bo, st + o, ws);
          }
        }
        best[f] = fmin(best[f], 1e9 * (bench_now() - t0) / (double)n);
      }
    size_t agree = 0;
    double dev = 0;
    for (size_t i = 0; i < n; i++) {
      agree += st[i] == stf[i];
      if (st[i] == 0 && stf[i] == 0)
        for (int k = 0; k < 3; k++) dev = fmax(dev, fabs(b[k][i] - fb[k][i]));
    }
    printf("%-40s %10.2f %10.2f %8.2f %10.4f %12.3g\n", names[w], best[0], best[1],
           best[0] / best[1], 100.0 * (double)agree / (double)n, dev);
  }
  for (int k = 0; k < 6; k++) free(b[k]), free(fa[k]), free(fb[k]);
  free(ws), free(wsf), free(st), free(stf);
}

/* Whole models on a lens's own rays: rtf_model_apply_batch of the model at
 * `path` and of the one at `dense_path` (e.g. dense full degree 8), and the
 * batched exact trace, in blocks of 256 rays as a renderer would call them,
 * alternating 30 times and keeping each one's best. */
static void bench_whole(const char *path, const char *dense_path, const char *lensname) {
  enum { BLOCK = 256 };
  rtf_error e;
  rtf_model *ms, *md;
  rtf_lens *L;
  rtf_tracer *tr;
  if (rtf_model_load(path, &ms, &e) || rtf_model_load(dense_path, &md, &e) ||
      rtf_lens_load(lensname, &L, &e) || rtf_tracer_new(L, 550, NULL, &tr, &e))
    die(&e);
  rtf_raydata_plan plan;
  rtf_raydata_plan_default(&plan);
  plan.heights = 21; /* as bench/eval --quick */
  plan.rings = 16;
  rtf_raydata *rd;
  if (rtf_raydata_generate(tr, &plan, &rd, &e)) die(&e);
  const size_t n = rd->n;
  double *b[6], *ws = malloc(rtf_model_workspace_size(BLOCK) * sizeof(double));
  uint8_t *st = malloc(n);
  for (int k = 0; k < 6; k++) b[k] = malloc(n * sizeof(double));
  const rtf_raybatch *in = &rd->in;
  rtf_model *mm[2] = {ms, md};
  /* Then both again with their polynomials as generated C
   * (rtf_model_set_poly_fn): slots 3 and 4. */
  const rtf_polyeval *ev[2] = {ms->wl[0].ev, md->wl[0].ev};
  rtf_poly_batch_fn fn[2];
  void *handle;
  const char *flags = bench_generated_best_flags();
  if (bench_generated(ev, flags, fn, &handle)) exit(1);
  double best[5] = {INFINITY, INFINITY, INFINITY, INFINITY, INFINITY};
  for (int r = 0; r < 30; r++)
    for (int w = 0; w < 5; w++) {
      if (w == 3 || w == 4) {
        if (rtf_model_set_poly_fn(mm[w - 3], 0, fn[w - 3], &e)) die(&e);
      } else if (w < 2) {
        if (rtf_model_set_poly_fn(mm[w], 0, NULL, &e)) die(&e);
      }
      double t0 = bench_now();
      for (size_t o = 0; o < n; o += BLOCK) {
        size_t m = n - o < BLOCK ? n - o : BLOCK;
        rtf_raybatch bi = {m,          in->ox + o, in->oy + o, in->oz + o,
                           in->dx + o, in->dy + o, in->dz + o};
        rtf_raybatch bo = {m, b[0] + o, b[1] + o, b[2] + o, b[3] + o, b[4] + o, b[5] + o};
        if (w == 2)
          rtf_tracer_trace_batch(tr, &bi, &bo, st + o, NULL);
        else
          rtf_model_apply_batch(mm[w < 2 ? w : w - 3], 0, &bi, &bo, st + o, ws);
      }
      best[w] = fmin(best[w], 1e9 * (bench_now() - t0) / (double)n);
    }
  printf("\nwhole models on %s's %zu rays, blocks of %d, best of 30 alternating passes\n",
         lensname, n, BLOCK);
  printf("# floor: the polynomials at the FMA throughput plus 2 divisions and 2 square roots per\n"
         "# ray at the divider's (%.4f ns per FMA lane, %.3f per division, %.3f per square root)\n",
         LIM.fma_ns, LIM.div_ns, LIM.sqrt_ns);
  printf("%-40s %12s %10s %10s %10s\n", "model", "ops/ray", "ns/ray", "x exact", "floor");
  const char *names[2] = {path, dense_path};
  for (int w = 0; w < 2; w++)
    printf("%-40s %12zu %10.1f %10.2f %10.2f\n", names[w], rtf_model_ops_per_ray(mm[w], 0),
           best[w], best[2] / best[w],
           fma_floor(rtf_model_ops_per_ray(mm[w], 0)) + 2 * LIM.div_ns + 2 * LIM.sqrt_ns);
  printf("%-40s %12s %10.1f %10.2f\n", "exact trace", "-", best[2], 1.0);
  printf("dense / model: time %.2f\n", best[1] / best[0]);
  printf("the same with their polynomials as generated C (%s):\n", flags);
  for (int w = 0; w < 2; w++)
    printf("%-40s %12zu %10.1f %10.2f\n", names[w], rtf_model_ops_per_ray(mm[w], 0), best[3 + w],
           best[2] / best[3 + w]);
  printf("dense / model: time %.2f\n", best[4] / best[3]);
  /* The plan's rays come a height at a time, so that four neighbours
   * nearly always share a height interval of the ray-pass function (its
   * shortcut); a renderer's come from pixels through points all over the
   * pupil. The tables again with the rays in a random order: the case
   * where no two neighbours share. */
  rtf_raydata shuffled = *rd;
  double *sh[6];
  const double *src[6] = {in->ox, in->oy, in->oz, in->dx, in->dy, in->dz};
  for (int k = 0; k < 6; k++) {
    sh[k] = malloc(n * sizeof(double));
    memcpy(sh[k], src[k], n * sizeof(double));
  }
  rtf_rng g;
  rtf_rng_seed(&g, 7, 0);
  for (size_t i = n; i > 1; i--) {
    size_t k = (size_t)(rtf_rng_uniform(&g) * (double)i);
    k = k < i ? k : i - 1;
    for (int a = 0; a < 6; a++) {
      double t = sh[a][i - 1];
      sh[a][i - 1] = sh[a][k], sh[a][k] = t;
    }
  }
  shuffled.in = (rtf_raybatch){n, sh[0], sh[1], sh[2], sh[3], sh[4], sh[5]};
  bench_floor(ms, fn[0], rd, "in the plan's order", &LIM);
  bench_floor(ms, fn[0], &shuffled, "in a random order", &LIM);
  bench_compiled(path, fn[0], rd);
  for (int w = 0; w < 2; w++)
    if (rtf_model_set_poly_fn(mm[w], 0, NULL, &e)) die(&e);
  bench_float(mm, names, rd, "in the plan's order");
  bench_float(mm, names, &shuffled, "in a random order");
  for (int k = 0; k < 6; k++) free(sh[k]);
  dlclose(handle);
  for (int k = 0; k < 6; k++) free(b[k]);
  free(ws);
  free(st);
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  rtf_model_free(ms);
  rtf_model_free(md);
}

static double peak_rss_mb(void) {
  struct rusage u;
  getrusage(RUSAGE_SELF, &u);
  return (double)u.ru_maxrss / 1024.0;
}

/* 430,000 synthetic rows on 51 heights (like the paper's data set), outputs
 * from smooth functions obeying the lens symmetries, mirrored to 860,000. */
static void synthetic(rtf_samples *m, rtf_rng *g) {
  const size_t heights = 51, per = 8432, n = heights * per;
  rtf_samples s;
  rtf_error e;
  if (rtf_samples_alloc(&s, n, RTF_OUTMASK_PLANE, &e)) die(&e);
  for (size_t h = 0; h < heights; h++)
    for (size_t j = 0; j < per; j++) {
      size_t i = h * per + j;
      double y = S[0] * (double)h / (double)(heights - 1);
      double rr = S[1] * sqrt(rtf_rng_uniform(g)), th = 2 * M_PI * rtf_rng_uniform(g);
      double dx = rr * cos(th), dy = rr * sin(th) * 0.9 - 0.02 * y / S[0];
      s.y[i] = y, s.dx[i] = dx, s.dy[i] = dy;
      /* A thick-lens-like map: smooth, with odd symmetry in the right places. */
      double q = 1 + 0.05 * (y * y / 144 + (dx * dx + dy * dy) * 4);
      s.out[RTF_OUT_X][i] = (3 * dx + 0.01 * y * y * dx) / q;
      s.out[RTF_OUT_Y][i] = (-0.8 * y + 3 * dy + 0.002 * y * y * y) / q;
      s.out[RTF_OUT_DX][i] = (0.9 * dx - 0.004 * y * dx * dy) * q;
      s.out[RTF_OUT_DY][i] = (0.9 * dy + 0.03 * y) * q + sin(0.1 * y) * 0.01;
    }
  if (rtf_samples_mirror(&s, m, &e)) die(&e);
  rtf_samples_free(&s);
}

static void bench_fit(rtf_rng *g) {
  rtf_samples m;
  synthetic(&m, g);
  printf("\nfit on %zu rows (mirrored), %d-row QR blocks\n", m.n, RTF_FIT_BLOCK_ROWS);
  rtf_poly P[RTF_OUT_COUNT];
  rtf_fit_report rep;
  rtf_error e;
  for (int parity = 1; parity >= 0; parity--) {
    double t0 = bench_now();
    if (rtf_fit_dense_degree(&m, 16, parity, RTF_OUTMASK_PLANE, NULL, P, &rep, &e)) die(&e);
    double t1 = bench_now();
    printf(
        "dense degree 16 %-6s: %6.1f s, terms x/y %zu/%zu, cond x %.3g, rms x %.3g mm, "
        "peak RSS %.0f MB\n",
        parity ? "parity" : "full", t1 - t0, rep.nterms[RTF_OUT_X], rep.nterms[RTF_OUT_Y],
        rep.cond[RTF_OUT_X], rep.rms[RTF_OUT_X], peak_rss_mb());
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if ((RTF_OUTMASK_PLANE >> k) & 1) rtf_poly_free(&P[k]);
  }
  rtf_terms dict;
  rtf_terms_parity(15, RTF_OUT_Y, &dict, NULL);
  rtf_select_options so = {.max_terms = 60};
  rtf_selector *sel;
  double t0 = bench_now();
  if (rtf_select_init(&rtf_select_ols, &m, NULL, &dict, RTF_OUT_Y, &so, &sel, &e)) die(&e);
  double t1 = bench_now();
  rtf_select_info info;
  do
    if (rtf_select_step(sel, &info, &e)) die(&e);
  while (!info.stop);
  double t2 = bench_now();
  rtf_poly p;
  if (rtf_select_done(sel, &p, &rep, &e)) die(&e);
  double t3 = bench_now();
  printf(
      "OLS out y, degree-15 parity dictionary (%zu terms) -> 60 terms: compress %.1f s, "
      "60 steps %.2f s, refit %.1f s, rms %.3g mm\n",
      dict.n, t1 - t0, t2 - t1, t3 - t2, rep.rms[RTF_OUT_Y]);
  rtf_poly_free(&p);
  rtf_select_free(sel);
  rtf_terms_free(&dict);
  rtf_samples_free(&m);
}

/* Both models' first-wavelength polynomials, generated C against built-in;
 * then the built-in evaluator (machine code where it writes it) against its
 * interpreted loops (an evaluator built under RTF_POLY_JIT=0), alternating. */
static void bench_models_codegen(const char *path, const char *dense_path, size_t n,
                                 const double *y, const double *dx, const double *dy) {
  rtf_model *m[2];
  rtf_error e;
  if (rtf_model_load(path, &m[0], &e) || rtf_model_load(dense_path, &m[1], &e)) die(&e);
  const rtf_polyeval *ev[2] = {m[0]->wl[0].ev, m[1]->wl[0].ev};
  const char *label[2] = {path, dense_path};
  int rc = bench_codegen(ev, label, n, y, dx, dy, NULL);
  rtf_polyeval *interp[2];
  setenv("RTF_POLY_JIT", "0", 1);
  for (int w = 0; w < 2; w++) {
    const rtf_poly *pp[RTF_OUT_COUNT];
    size_t np = 0;
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if (m[w]->wl[0].present[k]) pp[np++] = &m[w]->wl[0].poly[k];
    if (rtf_polyeval_new(pp, np, &interp[w], &e)) die(&e);
  }
  unsetenv("RTF_POLY_JIT");
  double *o[RTF_OUT_COUNT];
  for (int k = 0; k < RTF_OUT_COUNT; k++) o[k] = malloc(n * sizeof(double));
  double bj[2] = {INFINITY, INFINITY}, bi[2] = {INFINITY, INFINITY};
  for (int r = 0; r < 40; r++)
    for (int w = 0; w < 2; w++) {
      double t0 = bench_now();
      rtf_polyeval_batch(ev[w], n, y, dx, dy, o);
      double t1 = bench_now();
      rtf_polyeval_batch(interp[w], n, y, dx, dy, o);
      double t2 = bench_now();
      bj[w] = fmin(bj[w], 1e9 * (t1 - t0) / (double)n);
      bi[w] = fmin(bi[w], 1e9 * (t2 - t1) / (double)n);
    }
  printf("# the built-in evaluator against its interpreted loops (RTF_POLY_JIT=0), alternating\n");
  printf("%-30s %12.1f %12.1f\n", "interpreted loops", bi[0], bi[1]);
  printf("%-30s %12.1f %12.1f\n", "the same, machine code", bj[0], bj[1]);
  printf("%-30s %12.2f %12.2f\n", "ratio interpreted/machine code", bi[0] / bj[0], bi[1] / bj[1]);
  for (int k = 0; k < RTF_OUT_COUNT; k++) free(o[k]);
  for (int w = 0; w < 2; w++) rtf_polyeval_free(interp[w]), rtf_model_free(m[w]);
  if (rc) exit(1);
}

int main(int argc, char **argv) {
  int fit = argc == 2 && strcmp(argv[1], "--fit") == 0;
  const char *model =
      (argc == 3 || argc == 5) && strcmp(argv[1], "--model") == 0 ? argv[2] : NULL;
  int codegen = argc == 4 && strcmp(argv[1], "--codegen") == 0;
  if (argc > 1 && !fit && !model && !codegen) {
    fprintf(stderr, "usage: eval_poly [--fit | --model FILE.json [DENSE.json LENS] |\n"
                    "                  --codegen FILE.json DENSE.json]\n");
    return 2;
  }
  bench_limits_measure(&LIM);
  rtf_rng g;
  rtf_rng_seed(&g, 1, 0);
  size_t n = 20000;
  double *y = malloc(n * sizeof *y), *dx = malloc(n * sizeof *dx), *dy = malloc(n * sizeof *dy);
  float *yf = malloc(n * sizeof *yf), *dxf = malloc(n * sizeof *dxf),
        *dyf = malloc(n * sizeof *dyf);
  double *out[4];
  float *outf[4];
  for (int k = 0; k < 4; k++)
    out[k] = malloc(n * sizeof(double)), outf[k] = malloc(n * sizeof(float));
  for (size_t i = 0; i < n; i++) {
    y[i] = S[0] * (2 * rtf_rng_uniform(&g) - 1);
    dx[i] = S[1] * (2 * rtf_rng_uniform(&g) - 1);
    dy[i] = S[2] * (2 * rtf_rng_uniform(&g) - 1);
    yf[i] = (float)y[i], dxf[i] = (float)dx[i], dyf[i] = (float)dy[i];
  }
  if (model) {
    bench_model(model, n, y, dx, dy, yf, dxf, dyf, out, outf, &g);
    if (argc == 5) bench_whole(model, argv[3], argv[4]);
    n = 0; /* skip the table */
  }
  if (codegen) {
    bench_models_codegen(argv[2], argv[3], n, y, dx, dy);
    n = 0;
  }
  if (n)
    printf("batched evaluation of 4 outputs (x, y, dx, dy), %zu rays, best of 15, one thread\n",
           n);
  if (n) {
    printf("# fma_floor: the row's operations at this machine's FMA throughput (%.4f ns per\n"
           "# double FMA lane, %.4f per float lane, %s), measured in this run\n",
           LIM.fma_ns, LIM.fma_ns_f, LIM.isa);
    printf("%-6s %-6s %8s %10s %12s %10s %10s %12s %9s %9s\n", "degree", "set", "terms", "monomials",
           "ops/ray", "ns/ray", "ns/ray f32", "f32 dev mm", "fma_floor", "floor f32");
    for (int d = 4; d <= 16; d++)
      for (int parity = 0; parity < 2; parity++)
        bench_eval(d, parity, n, y, dx, dy, yf, dxf, dyf, out, outf, &g);
    static const size_t ks[] = {10, 20, 30, 60, 100, 200};
    for (size_t i = 0; i < sizeof ks / sizeof ks[0]; i++)
      bench_sparse(ks[i], n, y, dx, dy, yf, dxf, dyf, out, outf, &g);
    bench_real(n, y, dx, dy, yf, dxf, dyf, out, outf, &g);
  }
  if (fit) bench_fit(&g);
  for (int k = 0; k < 4; k++) free(out[k]), free(outf[k]);
  free(y), free(dx), free(dy), free(yf), free(dxf), free(dyf);
  return 0;
}
