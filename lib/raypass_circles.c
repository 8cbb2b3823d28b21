/* raypass_circles.c: the "circles" ray-pass function of the paper's Appendix
 * A: each aperture of the lens, seen from the input plane, projects onto the
 * ray-pass plane as a circle of radius R_i centred at (0, s_i r); a ray passes
 * when it lies strictly inside every circle (pbrt-v4's test: distance < R_i).
 * Invariant: at least one circle, every R_i > 0.
 *
 * Fitting, from samples with positions for passing and failing rays:
 *  1. greedy choice: for a trial sensitivity s the tightest circle holding
 *     every passing point has R(s) = max |p - (0, s r)| (the maximum runs over
 *     each height's convex hull only: the farthest point of a set from any
 *     centre is a hull vertex). Scan s over [s_min, s_max]; keep the s whose
 *     circle excludes the most failing samples not yet excluded (the middle of
 *     the best plateau). Stop when the next circle would exclude fewer than
 *     min_gain of all failing samples: that is how the count is estimated.
 *  2. polish (Ceres, nlls.h): the edge of each circle belongs between its
 *     last passing samples and its first failing ones. A soft count of
 *     misclassified samples (polish_fn) over the passing samples circle i
 *     binds and the failing samples only circle i excludes, within a band
 *     of a few sample spacings, is minimised over all R_i, s_i; re-select
 *     and solve three times. If Ceres fails, or the polished circles
 *     misclassify more training samples than the greedy ones, the greedy
 *     circles are kept and "polish" in the JSON says "failed".
 * Circles then scale with the stop (rtf_raypass_circles_scale_stop).
 * Queries: in double, and in float from float copies of s_i and R_i^2
 * within the rounding rule RTF_RAYPASS_CIRCLES_FLOAT_ULPS of raypass.h. */
#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "nlls.h"
#include "raypass_impl.h"

/* Steps of the sensitivity scan over [s_min, s_max]. */
#define RP_S_STEPS 1600
/* Polish rounds (re-select boundary samples, solve). */
#define RP_POLISH_ROUNDS 3
/* Half-width of the boundary band, in sample spacings. */
#define RP_BAND_SPACINGS 3.0

enum { POLISH_NONE = 0, POLISH_CONVERGED, POLISH_UNCONVERGED, POLISH_FAILED };
static const char *const polish_names[] = {"none", "converged", "unconverged", "failed"};

typedef struct circles {
  size_t n;
  double *R, *s;
  double max_height; /* INFINITY unless fitted */
  int polish;
  /* The float query's table (classify_f_avx2), remade whenever R or s
   * change (circles_float_tables): per circle s_i rounded to float, then
   * R_i^2 (in double) rounded to float; float_ok where the rule's bound
   * holds for them (see there), else the float query is the widened double
   * one. */
  float *tf; /* 2 n */
  int float_ok;
} circles;

static void circles_free(void *p) {
  circles *c = p;
  if (!c) return;
  rtf_free(c->R);
  rtf_free(c);
}

static circles *circles_alloc(size_t n) {
  circles *c = rtf_calloc(1, sizeof *c);
  if (!c) return NULL;
  c->n = n;
  /* one block: R and s (2 n doubles), then tf (2 n floats, the room of n
   * doubles) */
  c->R = rtf_malloc_array(3 * (n ? n : 1), sizeof(double));
  if (!c->R) {
    rtf_free(c);
    return NULL;
  }
  c->s = c->R + n;
  c->tf = (float *)(void *)(c->R + 2 * n);
  c->max_height = INFINITY;
  return c;
}

/* Limits within which the float query keeps its rounding rule (see
 * classify_f8x): every R_i and |s_i| at most RP_F_BIG (so s_i and R_i^2 are
 * finite floats, and a query whose double answer is a pass by more than
 * the band has M <= 2^34: no float step of it overflows), and the largest
 * R_i at least RP_F_SMALL (so M^2 >= 2^-80 and the band, at least
 * 32 2^-24 2^-80 = 2^-99, dwarfs the absolute error of an underflow,
 * 2^-150, or 2^-126 flushed to zero). */
#define RP_F_BIG 16777216.0 /* 2^24 */
#define RP_F_SMALL 0x1p-40

/* The float tables of c, from its current R and s. */
static void circles_float_tables(circles *c) {
  double rmax = 0;
  int ok = 1;
  for (size_t i = 0; i < c->n; i++) {
    c->tf[2 * i] = (float)c->s[i];
    c->tf[2 * i + 1] = (float)(c->R[i] * c->R[i]);
    rmax = fmax(rmax, c->R[i]);
    ok &= c->R[i] <= RP_F_BIG && fabs(c->s[i]) <= RP_F_BIG;
  }
  c->float_ok = ok && rmax >= RP_F_SMALL;
}

/* pbrt's test, distance < R_i for every circle, as squared distance < R_i^2
 * (R_i > 0; no square root, the same up to rounding of the last bits), over
 * all circles without an early exit: no branch on the data. */
static int circles_classify(const void *p, double r, double px, double py) {
  const circles *c = p;
  double x2 = px * px;
  int in = 1;
  for (size_t i = 0; i < c->n; i++) {
    double dy = py - r * c->s[i];
    in &= x2 + dy * dy < c->R[i] * c->R[i];
  }
  return in ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
}

/* n queries one at a time, refusing as rtf_raypass_classify does (tails,
 * and processors without AVX2): circles_classify's arithmetic. */
static void classify_range(const void *p, size_t a, size_t n, const double *r, const double *px,
                           const double *py, uint8_t *out) {
  const circles *c = p;
  for (size_t i = a; i < n; i++) {
    const double ri = r[i], x = px[i], y = py[i];
    const int valid = (ri >= 0) & (fabs(ri) < INFINITY) & (fabs(x) < INFINITY) & (fabs(y) < INFINITY);
    out[i] = (uint8_t)(valid ? circles_classify(c, ri, x, y) : RTF_RAYPASS_REFUSED);
  }
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define HAVE_AVX2_QUERY 1
/* Four queries per step through rp_circles_q4 (raypass_impl.h), which
 * model_batch.c runs inside its own pass too: every circle as a vector test
 * and a mask (no early exit, no contraction into fused multiply-adds):
 * circles_classify's answer for every lane. */
static int fused_tables(const circles *c, rp_fused *f) {
  if (c->n > RP_FUSED_MAX_CIRCLES) return 0;
  f->kind = RP_FUSED_CIRCLES;
  f->nc = c->n;
  for (size_t k = 0; k < c->n; k++) f->cs[k] = c->s[k], f->cr2[k] = c->R[k] * c->R[k];
  return 1;
}

__attribute__((target("avx2"))) static void classify_avx2(const circles *c, size_t n,
                                                           const double *r, const double *px,
                                                           const double *py, uint8_t *out) {
  rp_fused f;
  if (!fused_tables(c, &f)) {
    classify_range(c, 0, n, r, px, py, out);
    return;
  }
  f.ix = NULL; /* no index: rp_q_of reads it */
  const rp_q Q = rp_q_of(&f);
  size_t i = 0;
  for (; i + 4 <= n; i += 4) {
    __m256d ok;
    const __m256d in = rp_circles_q4(&Q, _mm256_loadu_pd(r + i), _mm256_loadu_pd(px + i),
                                     _mm256_loadu_pd(py + i), &ok);
    rp_store4(out + i, in, ok);
  }
  classify_range(c, i, n, r, px, py, out);
}

/* The float queries where the processor has AVX2 but not FMA (or the
 * circles lie outside the float tables' limits): each four widened to
 * double (exact) and asked through rp_circles_q4 as above, so that every
 * answer is the one the double query gives on the widened values (within
 * the rounding rule trivially). */
__attribute__((target("avx2"))) static void classify_fw_avx2(const void *p, size_t n, const float *r,
                                                             const float *px, const float *py,
                                                             uint8_t *out) {
  const circles *c = p;
  rp_fused f;
  size_t i = 0;
  if (fused_tables(c, &f)) {
    f.ix = NULL; /* no index: rp_q_of reads it */
    const rp_q Q = rp_q_of(&f);
    for (; i + 4 <= n; i += 4) {
      __m256d ok;
      const __m256d in =
          rp_circles_q4(&Q, _mm256_cvtps_pd(_mm_loadu_ps(r + i)), _mm256_cvtps_pd(_mm_loadu_ps(px + i)),
                        _mm256_cvtps_pd(_mm_loadu_ps(py + i)), &ok);
      rp_store4(out + i, in, ok);
    }
  }
  for (; i < n; i++) {
    const double ri = r[i], xi = px[i], yi = py[i];
    classify_range(c, 0, 1, &ri, &xi, &yi, out + i);
  }
}
#endif

/* The float query, eight lanes of float (AVX2 and FMA), from the float
 * table (sf_i, r2f_i: s_i and R_i^2 as tf holds them): per circle dy = py -
 * r sf_i (one fused multiply-add), d = dy dy + px px (one more, px px
 * rounded once per query) and the test d < r2f_i, as masks over every
 * circle (no early exit). Refusals (r < 0, a non-finite r, px or py) are
 * decided on the floats, exactly as the double query decides them on the
 * widened values (widening keeps order, sign and infinities).
 *
 * The rule's band, RTF_RAYPASS_CIRCLES_FLOAT_ULPS = 32 units u = 2^-24 of
 * M^2, M the largest of |r|, |px|, |py|, the centres |r s_i| and the
 * radii R_i (so |px|, |r s_i| <= M and the exact dy = py - r s_i has
 * |dy| <= 2 M); each float rounding a relative error of at most u:
 *  - sf_i rounded: r sf_i off by u |r s_i| <= u M; the fused dy rounded
 *    once, u |py - r sf_i| <= 2 u M: the float dy off by 3 u M;
 *  - dy^2 then off by 3 u M (|dy_f| + |dy|) <= 12 u M^2;
 *  - px px rounded: u M^2; the fused d rounded, u (4 M^2 + M^2) = 5 u M^2;
 *  - r2f_i rounded: u R_i^2 <= u M^2.
 * So the float d - r2f_i is within 19 u M^2 (and terms in u^2) of
 * phi_i = px^2 + (py - r s_i)^2 - R_i^2, and where every |phi_i| is at
 * least 20 u M^2 the float test takes the sign of each phi_i; so does the
 * double query, whose own rounding (a few 2^-53 M^2) is negligible. 32
 * bounds that with room. Overflow (huge finite queries) only rounds up to
 * infinity: a float d = inf fails, which is right where some phi_i >= the
 * band; and where every phi_i <= -band the double pass has R_i^2 >= 32 u
 * M^2, so M <= 2^34 (R_i <= 2^24) and nothing overflows. Underflow is kept
 * far below the band by the limits of circles_float_tables. */
#if defined(HAVE_AVX2_QUERY)
/* The answers of eight queries, with their in-mask over the circles. */
__attribute__((target("avx2,fma"), always_inline)) static inline void store_f8(__m256 R, __m256 X, __m256 Y,
                                                                               __m256 in, uint8_t *out) {
  /* a finite height: r <= FLT_MAX is r < inf */
  rp_store8f(out, _mm256_castps_si256(in), _mm256_castps_si256(rp_answerable8f(R, X, Y, _mm256_set1_ps(FLT_MAX))));
}

/* Eight queries (two = 0) or sixteen (two = 1: two vectors per circle, so
 * that each circle's two broadcasts serve sixteen lanes); every lane by
 * the same operations either way. */
__attribute__((target("avx2,fma"), always_inline)) static inline void classify_f8x(
    const float *tf, const float *te, const float *r, const float *px, const float *py, uint8_t *out,
    const int two) {
  const __m256 R0 = _mm256_loadu_ps(r), X0 = _mm256_loadu_ps(px), Y0 = _mm256_loadu_ps(py);
  const __m256 R1 = two ? _mm256_loadu_ps(r + 8) : R0, X1 = two ? _mm256_loadu_ps(px + 8) : X0,
               Y1 = two ? _mm256_loadu_ps(py + 8) : Y0;
  const __m256 x20 = _mm256_mul_ps(X0, X0), x21 = _mm256_mul_ps(X1, X1);
  __m256 in0 = _mm256_castsi256_ps(_mm256_set1_epi32(-1)), in1 = in0;
  for (const float *t = tf; t < te; t += 2) {
    const __m256 s = _mm256_broadcast_ss(t), q = _mm256_broadcast_ss(t + 1);
    const __m256 dy0 = _mm256_fnmadd_ps(R0, s, Y0);
    in0 = _mm256_and_ps(in0, _mm256_cmp_ps(_mm256_fmadd_ps(dy0, dy0, x20), q, _CMP_LT_OQ));
    if (two) {
      const __m256 dy1 = _mm256_fnmadd_ps(R1, s, Y1);
      in1 = _mm256_and_ps(in1, _mm256_cmp_ps(_mm256_fmadd_ps(dy1, dy1, x21), q, _CMP_LT_OQ));
    }
  }
  store_f8(R0, X0, Y0, in0, out);
  if (two) store_f8(R1, X1, Y1, in1, out + 8);
}

__attribute__((target("avx2,fma"))) static void classify_f_avx2(const circles *c, size_t n, const float *r,
                                                                const float *px, const float *py,
                                                                uint8_t *out) {
  const float *const tf = c->tf, *const te = tf + 2 * c->n;
  size_t i = 0;
  for (; i + 16 <= n; i += 16) classify_f8x(tf, te, r + i, px + i, py + i, out + i, 1);
  if (i + 8 <= n) classify_f8x(tf, te, r + i, px + i, py + i, out + i, 0), i += 8;
  if (i < n) {
    /* the tail through the same code (an answer must not depend on a
     * query's place in the batch), padded with refused queries */
    float tr[8], tx[8], ty[8];
    uint8_t to[8];
    rp_pad8f(n - i, r + i, px + i, py + i, tr, tx, ty);
    classify_f8x(tf, te, tr, tx, ty, to, 0);
    memcpy(out + i, to, n - i);
  }
}
#endif

static int circles_fused(const void *p, rp_fused *f) {
#ifdef HAVE_AVX2_QUERY
  return fused_tables(p, f);
#else
  (void)p, (void)f;
  return 0;
#endif
}

/* n queries (checked here as rtf_raypass_classify does). */
static void circles_classify_batch(const void *p, size_t n, const double *r, const double *px,
                                   const double *py, uint8_t *out) {
#ifdef HAVE_AVX2_QUERY
  if (__builtin_cpu_supports("avx2")) {
    classify_avx2(p, n, r, px, py, out);
    return;
  }
#endif
  classify_range(p, 0, n, r, px, py, out);
}

/* n float queries: in float where the processor has AVX2 and FMA and the
 * circles lie within the float tables' limits, else the double query on
 * the widened values (within the rule trivially). */
static void circles_classify_batch_f(const void *p, size_t n, const float *r, const float *px,
                                    const float *py, uint8_t *out) {
#ifdef HAVE_AVX2_QUERY
  const circles *c = p;
  if (c->float_ok && __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
    classify_f_avx2(c, n, r, px, py, out);
    return;
  }
  rp_batch_f_widened(p, n, r, px, py, out, classify_fw_avx2, classify_range);
#else
  rp_batch_f_widened(p, n, r, px, py, out, NULL, classify_range);
#endif
}

static int circles_bounds(const void *p, double r, double box[4]) {
  const circles *c = p;
  double xr = INFINITY, ylo = -INFINITY, yhi = INFINITY;
  for (size_t i = 0; i < c->n; i++) {
    xr = fmin(xr, c->R[i]);
    ylo = fmax(ylo, r * c->s[i] - c->R[i]);
    yhi = fmin(yhi, r * c->s[i] + c->R[i]);
  }
  if (!(ylo < yhi)) return 0;
  box[0] = -xr, box[1] = xr, box[2] = ylo, box[3] = yhi;
  return 1;
}

static size_t circles_nparams(const void *p) { return 2 * ((const circles *)p)->n; }
static size_t circles_size(const void *p) { return 2 * ((const circles *)p)->n * sizeof(double); }
static double circles_max_height(const void *p) { return ((const circles *)p)->max_height; }

/* ---- fitting ---- */

typedef struct cfit {
  /* hull vertices of the passing points per height, with their height */
  size_t nh;
  double *hr, *hx, *hy;
  /* all samples with positions */
  size_t n;
  const double *r, *px, *py;
  const uint8_t *pass;
  uint8_t *excluded; /* failing samples already excluded by a chosen circle */
  size_t nfail;
} cfit;

static double tight_radius(const cfit *f, double s) {
  double m = 0;
  for (size_t i = 0; i < f->nh; i++) {
    double dy = f->hy[i] - s * f->hr[i];
    double d2 = f->hx[i] * f->hx[i] + dy * dy;
    if (d2 > m) m = d2;
  }
  /* pbrt's test is strict (d < R): lift R off the farthest passing point. */
  return sqrt(m) * (1 + 1e-12);
}

static size_t count_excluded(const cfit *f, double s, double R) {
  size_t c = 0;
  double R2 = R * R;
  for (size_t i = 0; i < f->n; i++) {
    if (f->pass[i] || f->excluded[i]) continue;
    double dy = f->py[i] - s * f->r[i];
    if (f->px[i] * f->px[i] + dy * dy >= R2) c++;
  }
  return c;
}

/* Polish problem: a soft misclassification count. Residual j belongs to
 * sample idx_j and circle c_j: sigma((d - R) / tau) - target, with target 0
 * for a passing sample (inside) and 1 for a failing one; sigma is the
 * logistic function and tau half a sample spacing, so only samples near the
 * edge pull, and the edge settles midway between passing and failing ones. */
typedef struct polish_ctx {
  const cfit *f;
  size_t m, nc;
  const size_t *idx, *circ;
  double tau;
} polish_ctx;

static int polish_fn(const double *x, double *res, double *jac, void *ctx) {
  const polish_ctx *p = ctx;
  size_t np = 2 * p->nc;
  for (size_t j = 0; j < p->m; j++) {
    size_t i = p->idx[j], c = p->circ[j];
    double R = x[2 * c], s = x[2 * c + 1];
    double dy = p->f->py[i] - s * p->f->r[i];
    double d = sqrt(p->f->px[i] * p->f->px[i] + dy * dy);
    double sg = 1 / (1 + exp(-(d - R) / p->tau));
    res[j] = sg - (p->f->pass[i] ? 0.0 : 1.0);
    if (jac) {
      double *row = jac + j * np, ds = sg * (1 - sg) / p->tau;
      memset(row, 0, np * sizeof *row);
      row[2 * c] = -ds;
      row[2 * c + 1] = d > 0 ? -ds * p->f->r[i] * dy / d : 0;
    }
  }
  return 0;
}

static size_t misclassified(const cfit *f, const double *R, const double *s, size_t nc) {
  circles c = {.n = nc, .R = (double *)R, .s = (double *)s};
  size_t e = 0;
  for (size_t i = 0; i < f->n; i++)
    e += (circles_classify(&c, f->r[i], f->px[i], f->py[i]) == RTF_RAYPASS_PASS) != f->pass[i];
  return e;
}

/* Select boundary samples for each circle; returns the count (idx, circ have room for f->n). */
static size_t select_boundary(const cfit *f, const double *x, size_t nc, double band, size_t *idx,
                              size_t *circ) {
  size_t m = 0;
  for (size_t i = 0; i < f->n; i++) {
    /* margin of sample i to each circle: d - R (negative inside) */
    size_t best = 0, nout = 0, out = 0;
    double bm = -INFINITY;
    for (size_t c = 0; c < nc; c++) {
      double dy = f->py[i] - x[2 * c + 1] * f->r[i];
      double g = sqrt(f->px[i] * f->px[i] + dy * dy) - x[2 * c];
      if (g > bm) bm = g, best = c;
      if (g >= 0) nout++, out = c;
    }
    if (f->pass[i]) {
      if (bm > -band) idx[m] = i, circ[m++] = best;
    } else if (nout == 1 && bm < band) {
      idx[m] = i, circ[m++] = out;
    }
  }
  return m;
}

static int circles_fit(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state,
                       rtf_error *err) {
  if (s->fail_has_no_position)
    return rtf_error_set(err, RTF_EUNSUPPORTED,
                         "circles: failed samples carry no position (a Zemax dump); circles need "
                         "them: use minimalellipse or nnmask");
  if (!(o->circles_s_max > o->circles_s_min) || o->circles_max == 0 ||
      !(o->circles_min_gain >= 0))
    return rtf_error_set(err, RTF_EINVAL, "circles: bad options (s in [%g, %g], max %zu, gain %g)",
                         o->circles_s_min, o->circles_s_max, o->circles_max, o->circles_min_gain);
  cfit f = {.n = s->n, .r = s->r, .px = s->px, .py = s->py, .pass = s->pass};
  size_t npass = 0;
  for (size_t i = 0; i < s->n; i++) npass += s->pass[i];
  f.nfail = s->n - npass;
  if (npass == 0) return rtf_error_set(err, RTF_EINVAL, "circles: no passing sample to enclose");

  int st = RTF_OK;
  rp_pt *pts = rtf_malloc_array(npass, sizeof *pts);
  rp_pt *hull = rtf_malloc_array(2 * npass + 2, sizeof *hull);
  f.hr = rtf_malloc_array(3 * (2 * npass + 2), sizeof(double));
  f.excluded = rtf_calloc(s->n, 1);
  size_t *count = rtf_malloc_array(RP_S_STEPS + 1, sizeof *count);
  size_t *idx = rtf_malloc_array(s->n, sizeof *idx), *circ = rtf_malloc_array(s->n, sizeof *circ);
  double *x = rtf_malloc_array(2 * o->circles_max, sizeof *x);
  double *xg = rtf_malloc_array(2 * o->circles_max, sizeof *xg);
  circles *c = NULL;
  if (!pts || !hull || !f.hr || !f.excluded || !count || !idx || !circ || !x || !xg) {
    st = rtf_error_set(err, RTF_ENOMEM, "circles: out of memory (%zu samples)", s->n);
    goto done;
  }
  f.hx = f.hr + 2 * npass + 2;
  f.hy = f.hx + 2 * npass + 2;

  /* Hull vertices per height, and the sample spacing (median over heights
   * of sqrt(bounding-box area / samples)). */
  double *spacing = rtf_malloc_array(s->nheights, sizeof *spacing);
  size_t nsp = 0;
  if (!spacing) {
    st = rtf_error_set(err, RTF_ENOMEM, "circles: out of memory");
    goto done;
  }
  for (size_t k = 0; k < s->nheights; k++) {
    size_t n = 0, nall = 0;
    double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
    for (size_t i = 0; i < s->n; i++) {
      if (s->height_index[i] != k) continue;
      nall++;
      x0 = fmin(x0, s->px[i]), x1 = fmax(x1, s->px[i]);
      y0 = fmin(y0, s->py[i]), y1 = fmax(y1, s->py[i]);
      if (s->pass[i]) pts[n++] = (rp_pt){s->px[i], s->py[i]};
    }
    size_t m = n <= 2 ? n : rp_hull(pts, n, hull);
    const rp_pt *src = n <= 2 ? pts : hull;
    for (size_t j = 0; j < m; j++) {
      f.hr[f.nh] = s->heights[k];
      f.hx[f.nh] = src[j].x;
      f.hy[f.nh++] = src[j].y;
    }
    if (nall > 1 && (x1 - x0) * (y1 - y0) > 0) spacing[nsp++] = sqrt((x1 - x0) * (y1 - y0) / nall);
  }
  double h = 0;
  if (nsp) {
    /* median by insertion sort: one value per height */
    for (size_t i = 1; i < nsp; i++)
      for (size_t j = i; j > 0 && spacing[j - 1] > spacing[j]; j--) {
        double t = spacing[j];
        spacing[j] = spacing[j - 1];
        spacing[j - 1] = t;
      }
    h = spacing[nsp / 2];
  }
  rtf_free(spacing);

  /* 1. greedy. The scan covers the options' range and at least the
   * sensitivities the pass region's own motion asks for: a circle that binds
   * the top (bottom) of the region at heights r has its centre at s r, so s
   * must reach the slope of the region's top and bottom against r. With the
   * input plane close to the film (the inverse telephoto: heights within
   * 0.24 mm, its pass region's top moving 95 mm per mm of height on the
   * ray-pass plane) that is far beyond the default range. */
  double s_lo = o->circles_s_min, s_hi = o->circles_s_max;
  {
    double slope = 0, pr = NAN, ptop = 0, pbot = 0;
    for (size_t i = 0; i < f.nh;) {
      size_t j = i;
      double top = -INFINITY, bot = INFINITY;
      while (j < f.nh && f.hr[j] == f.hr[i]) top = fmax(top, f.hy[j]), bot = fmin(bot, f.hy[j]), j++;
      if (!isnan(pr) && f.hr[i] > pr)
        slope = fmax(slope, fmax(fabs(top - ptop), fabs(bot - pbot)) / (f.hr[i] - pr));
      pr = f.hr[i], ptop = top, pbot = bot;
      i = j;
    }
    if (isfinite(slope)) s_lo = fmin(s_lo, -1.25 * slope), s_hi = fmax(s_hi, 1.25 * slope);
  }
  size_t nc = 0;
  size_t min_gain = (size_t)ceil(o->circles_min_gain * (double)f.nfail);
  if (min_gain < 1) min_gain = 1;
  double ds = (s_hi - s_lo) / RP_S_STEPS;
  while (nc < o->circles_max) {
    size_t best = 0, bi = 0;
    for (size_t j = 0; j <= RP_S_STEPS; j++) {
      double sj = s_lo + ds * (double)j;
      count[j] = count_excluded(&f, sj, tight_radius(&f, sj));
      if (count[j] > best) best = count[j], bi = j;
    }
    if (nc > 0 && best < min_gain) break;
    double sj;
    if (best == 0) {
      /* nothing to exclude (every sample passes): the smallest enclosing circle */
      double rb = INFINITY;
      for (size_t j = 0; j <= RP_S_STEPS; j++) {
        double R = tight_radius(&f, s_lo + ds * (double)j);
        if (R < rb) rb = R, bi = j;
      }
      sj = s_lo + ds * (double)bi;
    } else {
      /* the middle of the best plateau; when the range was widened, again
       * at the options' own resolution from the coarse step before the
       * plateau to the one after it */
      size_t e = bi;
      while (e + 1 <= RP_S_STEPS && count[e + 1] == best) e++;
      sj = s_lo + ds * (double)((bi + e) / 2);
      double ds0 = (o->circles_s_max - o->circles_s_min) / RP_S_STEPS;
      if (ds > 1.5 * ds0) {
        double c0 = s_lo + ds * ((double)bi - 1), span = ds * (double)(e - bi + 2);
        size_t nf = (size_t)ceil(span / ds0);
        if (nf > RP_S_STEPS) nf = RP_S_STEPS;
        double fine = span / (double)nf;
        size_t fb = 0, fi = 0;
        for (size_t j = 0; j <= nf; j++) {
          double sf = c0 + fine * (double)j;
          count[j] = count_excluded(&f, sf, tight_radius(&f, sf));
          if (count[j] > fb) fb = count[j], fi = j;
        }
        size_t fe = fi;
        while (fe + 1 <= nf && count[fe + 1] == fb) fe++;
        if (fb >= best) sj = c0 + fine * 0.5 * (double)(fi + fe);
      }
    }
    double R = tight_radius(&f, sj);
    x[2 * nc] = R;
    x[2 * nc + 1] = sj;
    nc++;
    double R2 = R * R;
    for (size_t i = 0; i < s->n; i++) {
      if (s->pass[i] || f.excluded[i]) continue;
      double dy = s->py[i] - sj * s->r[i];
      if (s->px[i] * s->px[i] + dy * dy >= R2) f.excluded[i] = 1;
    }
    if (best == 0) break;
  }
  memcpy(xg, x, 2 * nc * sizeof *x);

  /* 2. polish */
  int polish = POLISH_NONE;
  if (o->circles_polish && f.nfail > 0) {
    rtf_nlls_options no;
    rtf_nlls_options_default(&no);
    no.max_iterations = o->circles_polish_iterations;
    double band = RP_BAND_SPACINGS * (h > 0 ? h : 1e-3);
    double *lo = rtf_malloc_array(2 * nc, sizeof *lo);
    if (!lo) {
      st = rtf_error_set(err, RTF_ENOMEM, "circles: out of memory");
      goto done;
    }
    for (size_t j = 0; j < nc; j++) lo[2 * j] = 1e-9, lo[2 * j + 1] = -INFINITY;
    polish = POLISH_CONVERGED;
    for (int round = 0; round < RP_POLISH_ROUNDS; round++) {
      size_t m = select_boundary(&f, x, nc, band, idx, circ);
      if (m < 2 * nc) break;
      polish_ctx pc = {.f = &f, .m = m, .nc = nc, .idx = idx, .circ = circ, .tau = 0.5 * band / RP_BAND_SPACINGS};
      rtf_nlls_problem pb = {.m = m, .p = 2 * nc, .fn = polish_fn, .ctx = &pc, .has_jacobian = 1,
                             .lower = lo};
      rtf_nlls_summary sum;
      int ps = rtf_nlls_solve(&pb, &no, x, &sum, NULL);
      if (ps == RTF_ENOMEM) {
        rtf_free(lo);
        st = rtf_error_set(err, RTF_ENOMEM, "circles: out of memory in the polish");
        goto done;
      }
      if (ps != RTF_OK) {
        polish = sum.usable && ps == RTF_ENOCONV && sum.termination == RTF_NLLS_NO_CONVERGENCE
                     ? POLISH_UNCONVERGED
                     : POLISH_FAILED;
        if (polish == POLISH_FAILED) memcpy(x, xg, 2 * nc * sizeof *x);
        break;
      }
    }
    rtf_free(lo);
  }

  c = circles_alloc(nc);
  if (!c) {
    st = rtf_error_set(err, RTF_ENOMEM, "circles: out of memory");
    goto done;
  }
  for (size_t j = 0; j < nc; j++) c->R[j] = x[2 * j], c->s[j] = x[2 * j + 1];
  {
    double *gR = rtf_malloc_array(2 * nc, sizeof *gR);
    if (!gR) {
      st = rtf_error_set(err, RTF_ENOMEM, "circles: out of memory");
      goto done;
    }
    for (size_t j = 0; j < nc; j++) gR[j] = xg[2 * j], gR[nc + j] = xg[2 * j + 1];
    if (polish != POLISH_NONE && polish != POLISH_FAILED &&
        misclassified(&f, c->R, c->s, nc) > misclassified(&f, gR, gR + nc, nc)) {
      memcpy(c->R, gR, nc * sizeof *gR);
      memcpy(c->s, gR + nc, nc * sizeof *gR);
      polish = POLISH_FAILED;
    }
    rtf_free(gR);
  }
  /* Never worse than the greedy circles on the training samples (above). */
  circles_float_tables(c);
  c->polish = polish;
  c->max_height = s->heights[s->nheights - 1];
  *state = c;
  c = NULL;
done:
  circles_free(c);
  rtf_free(pts), rtf_free(hull), rtf_free(f.hr), rtf_free(f.excluded), rtf_free(count);
  rtf_free(idx), rtf_free(circ), rtf_free(x), rtf_free(xg);
  return st;
}

/* ---- parameters, stop, JSON ---- */

static int circles_check(const circles *c, rtf_error *err) {
  if (c->n == 0) return rtf_error_set(err, RTF_EINVAL, "circles: no circle");
  for (size_t i = 0; i < c->n; i++)
    if (!(c->R[i] > 0) || !isfinite(c->R[i]) || !isfinite(c->s[i]))
      return rtf_error_set(err, RTF_EINVAL,
                           "circles: circle %zu: radius %g must be positive, sensitivity %g finite",
                           i, c->R[i], c->s[i]);
  return RTF_OK;
}

int rtf_raypass_circles_new(size_t n, const double *radii, const double *sensitivities,
                            double plane_distance, rtf_raypass **rp, rtf_error *err) {
  if (!(plane_distance > 0) || !isfinite(plane_distance))
    return rtf_error_set(err, RTF_EINVAL, "circles: plane distance %g must be positive",
                         plane_distance);
  if (n == 0) return rtf_error_set(err, RTF_EINVAL, "circles: no circle");
  circles *c = circles_alloc(n);
  if (!c) return rtf_error_set(err, RTF_ENOMEM, "circles: out of memory");
  memcpy(c->R, radii, n * sizeof(double));
  memcpy(c->s, sensitivities, n * sizeof(double));
  int st = circles_check(c, err);
  if (st) {
    circles_free(c);
    return st;
  }
  circles_float_tables(c);
  return rp_wrap(&rtf_raypass_circles, c, plane_distance, rp, err);
}

size_t rtf_raypass_circles_count(const rtf_raypass *rp) {
  return rp->method == &rtf_raypass_circles ? ((const circles *)rp->state)->n : 0;
}

int rtf_raypass_circles_get(const rtf_raypass *rp, size_t i, double *radius, double *sensitivity) {
  if (i >= rtf_raypass_circles_count(rp)) return RTF_EINVAL;
  const circles *c = rp->state;
  if (radius) *radius = c->R[i];
  if (sensitivity) *sensitivity = c->s[i];
  return RTF_OK;
}

size_t rtf_raypass_circles_stop_index(const rtf_raypass *rp) {
  size_t n = rtf_raypass_circles_count(rp), b = 0;
  const circles *c = rp->state;
  for (size_t i = 1; i < n; i++)
    if (c->R[i] < c->R[b]) b = i;
  return b;
}

int rtf_raypass_circles_scale(rtf_raypass *rp, size_t i, double factor, rtf_error *err) {
  size_t n = rtf_raypass_circles_count(rp);
  if (n == 0) return rtf_error_set(err, RTF_EINVAL, "raypass: %s is not a circles model",
                                   rp->method->name);
  if (i >= n) return rtf_error_set(err, RTF_EINVAL, "circles: circle %zu of %zu", i, n);
  if (!(factor > 0) || !isfinite(factor))
    return rtf_error_set(err, RTF_EINVAL, "circles: scale factor %g must be positive", factor);
  circles *c = rp->state;
  c->R[i] *= factor;
  circles_float_tables(c);
  return RTF_OK;
}

int rtf_raypass_circles_scale_stop(rtf_raypass *rp, double factor, rtf_error *err) {
  if (rtf_raypass_circles_count(rp) == 0)
    return rtf_error_set(err, RTF_EINVAL, "raypass: %s is not a circles model", rp->method->name);
  return rtf_raypass_circles_scale(rp, rtf_raypass_circles_stop_index(rp), factor, err);
}

static int circles_from_json(const json_t *obj, void **state, rtf_error *err) {
  double *R = NULL, *s = NULL;
  size_t nr = 0, ns = 0;
  int st = rp_json_doubles(obj, "radii", &R, &nr, err);
  if (!st) st = rp_json_doubles(obj, "sensitivities", &s, &ns, err);
  if (!st && nr != ns)
    st = rtf_error_set(err, RTF_EPARSE, "raypass.sensitivities: %zu values, radii has %zu", ns, nr);
  if (!st && nr == 0) st = rtf_error_set(err, RTF_EPARSE, "raypass.radii: empty");
  circles *c = NULL;
  if (!st && !(c = circles_alloc(nr))) st = rtf_error_set(err, RTF_ENOMEM, "circles: out of memory");
  if (!st) {
    memcpy(c->R, R, nr * sizeof *R);
    memcpy(c->s, s, nr * sizeof *s);
    if (circles_check(c, err)) {
      st = RTF_EPARSE;
      rtf_error_prefix(err, st, "raypass");
    } else {
      circles_float_tables(c);
    }
    const char *pn = json_string_value(json_object_get(obj, "polish"));
    for (int j = 0; pn && j < 4; j++)
      if (strcmp(pn, polish_names[j]) == 0) c->polish = j;
  }
  rtf_free(R);
  rtf_free(s);
  if (st) {
    circles_free(c);
    return st;
  }
  *state = c;
  return RTF_OK;
}

static int circles_to_json(const void *p, json_t *obj, rtf_error *err) {
  const circles *c = p;
  int st = rp_json_set_doubles(obj, "radii", c->R, c->n, err);
  if (!st) st = rp_json_set_doubles(obj, "sensitivities", c->s, c->n, err);
  if (!st && c->polish != POLISH_NONE &&
      json_object_set_new(obj, "polish", json_string(polish_names[c->polish])) != 0)
    st = rtf_error_set(err, RTF_ENOMEM, "circles: out of memory");
  return st;
}

const char *rtf_raypass_circles_polish(const rtf_raypass *rp) {
  if (rtf_raypass_circles_count(rp) == 0) return NULL;
  return polish_names[((const circles *)rp->state)->polish];
}

static const char *circles_height_status(const void *p, size_t k) {
  (void)p, (void)k;
  return NULL;
}

const rtf_raypass_method rtf_raypass_circles = {
    .name = "circles",
    .fit = circles_fit,
    .from_json = circles_from_json,
    .to_json = circles_to_json,
    .classify = circles_classify,
    .classify_batch = circles_classify_batch,
    .fused = circles_fused,
    .classify_batch_f = circles_classify_batch_f,
    .bounds = circles_bounds,
    .nparams = circles_nparams,
    .size_bytes = circles_size,
    .max_height = circles_max_height,
    .height_status = circles_height_status,
    .free = circles_free,
};
