/* raypass_ellipse.c: the "minimalellipse" ray-pass function: per sampled
 * height, an axis-aligned ellipse enclosing the passing points on the ray-pass
 * plane; between heights centres and radii are interpolated linearly, beyond
 * the last height nothing passes. Queries follow pbrt-v4's raytransfer camera
 * (first position >= r; below the first position the first ellipse; inside
 * when ((px-cx)/rx)^2 + ((py-cy)/ry)^2 <= 1), so an exported file behaves
 * the same there, up to rounding: the test is evaluated multiplied out, with
 * no division (see ellipse_index), which moves the boundary by a few units
 * in the last place. Invariant: positions strictly increase, radii >= 0.
 *
 * Fitting: the passing points and their mirror images (px -> -px) are reduced
 * to their convex hull and given to Khachiyan's algorithm for the minimum-area
 * enclosing ellipse; the mirror makes that ellipse symmetric about px = 0, so
 * it is axis-aligned with centre x = 0, the only ellipses the file can hold.
 * Khachiyan stops when no point lies beyond (1 + tolerance) of the current
 * ellipse (in the quadratic form); the ellipse is then scaled so the farthest
 * training point lies on it: every training point is inside, and the area is
 * within about a factor (1 + tolerance) of the minimum.
 *
 * Fallbacks (recorded per height as "fitStatus" in the JSON):
 *  - "empty": no passing point. Radii 0 (nothing passes: pbrt's test divides
 *    by zero and fails), centre copied from the nearest height below.
 *  - "degenerate": one distinct point, or all mirrored points on one line. The
 *    ellipse through the extreme points along that line, its other radius
 *    RP_MIN_RADIUS: it passes (almost) only the training points themselves. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raypass_impl.h"

/* Radius given to the flat direction of a degenerate passing set (mm). */
#define RP_MIN_RADIUS 1e-6
/* Khachiyan iterations before giving up on the tolerance (the scaling step
 * still makes the ellipse enclosing). */
#define RP_KHACHIYAN_MAX_ITER 20000

enum { ST_GIVEN = 0, ST_KHACHIYAN, ST_EMPTY, ST_DEGENERATE };
static const char *const status_names[] = {"given", "khachiyan", "empty", "degenerate"};

typedef struct ellipse {
  size_t n;
  double *pos, *rx, *ry, *cx, *cy;
  unsigned char *status;
  /* Query tables, built by ellipse_index from the parameters above and held
   * in memory only (files keep the five arrays). A query clamps r to
   * [pos[0], pos[n - 1]] and finds k, the first position >= r, through the
   * interval index ix (raypass_impl.h: a bucket and one or two compares, no
   * bisection). Row k then holds the ellipse as (rx, ry, cx, cy) at pos[k]
   * and their slopes in r, so that the interpolation is four multiply-adds
   * from the row's own position (exact at every position) and the inside
   * test, multiplied out by rx^2 ry^2, has no division: a few multiply-adds
   * and a compare per query. */
  rp_index ix;
  double *row;      /* 8 per position: rx, ry, cx, cy, then their slopes */
  /* For queries in float: each row's line through the position rounded to
   * float, posf[k] = (float)pos[k], its value there (moved along the line
   * by the rounding, in double) and the slopes rounded to float, so that a
   * float query needs no double: value + (rc - posf[k]) slope, the
   * difference of two floats near each other (exact in most of an
   * interval). Only the rounding of value and slope to float is lost: a few
   * units of 2^-24 of the ellipse's size, as any float query has. */
  float *rowf;      /* RF per position: rx, ry, cx, cy at posf[k], their slopes, posf[k] four times */
  float *posf;      /* n */
} ellipse;
/* Floats per float row: the vector query loads each of its first three
 * quarters as one 4-vector (the row's position too, so that rc - posf[k] is
 * one vector subtraction), and 16, a power of two, makes a row's offset one
 * shift of its index. */
enum { RF = 16 };

static void ellipse_free(void *p) {
  ellipse *e = p;
  if (!e) return;
  rtf_free(e->pos);
  rtf_free(e->status);
  rp_index_free(&e->ix);
  rtf_free(e->row);
  rtf_free(e->rowf);
  rtf_free(e->posf);
  rtf_free(e);
}

/* One allocation for the five arrays keeps freeing simple. */
static ellipse *ellipse_alloc(size_t n) {
  ellipse *e = rtf_calloc(1, sizeof *e);
  if (!e) return NULL;
  e->n = n;
  e->pos = rtf_malloc_array(5 * n, sizeof(double));
  e->status = rtf_calloc(n, 1);
  /* Query tables at their largest (ellipse_index never allocates). */
  e->row = rtf_malloc_array(8 * n, sizeof(double));
  e->rowf = rtf_malloc_array(RF * n, sizeof(float));
  e->posf = rtf_malloc_array(n, sizeof(float));
  if (!e->pos || !e->status || !e->row || !e->rowf || !e->posf || rp_index_alloc(&e->ix, n)) {
    ellipse_free(e);
    return NULL;
  }
  e->rx = e->pos + n;
  e->ry = e->pos + 2 * n;
  e->cx = e->pos + 3 * n;
  e->cy = e->pos + 4 * n;
  return e;
}

/* The row of height r (clamped to the positions; NAN goes to the first):
 * pbrt's interval, the first position >= r, through the bucket index. The
 * scalar and the AVX2 query both call this, so they agree bit for bit. */
static inline size_t row_of(const ellipse *e, double r, double *rc) {
  const double p0 = e->pos[0], last = e->pos[e->n - 1];
  double c = r > p0 ? r : p0;
  c = c < last ? c : last;
  *rc = c;
  return rp_index_find(&e->ix, c);
}

/* The ellipse of row k at clamped height rc: value at the row's position
 * plus slope times the distance to it. */
static inline void row_eval(const ellipse *e, size_t k, double rc, double v[4]) {
  const double *w = e->row + 8 * k, d = rc - e->ix.pad[k];
  for (int i = 0; i < 4; i++) v[i] = w[i] + d * w[4 + i];
}

/* pbrt's test ((px - cx) / rx)^2 + ((py - cy) / ry)^2 <= 1 multiplied out
 * by rx^2 ry^2 (no division; the same up to rounding of the last bits), with
 * rx, ry > 0: a zero radius passes nothing, as pbrt's division by zero
 * fails every ray there. */
static inline int inside(double px, double py, const double v[4]) {
  const double ex = px - v[2], ey = py - v[3], rx2 = v[0] * v[0], ry2 = v[1] * v[1];
  return (ex * ex * ry2 + ey * ey * rx2 <= rx2 * ry2) & (v[0] > 0) & (v[1] > 0);
}

/* The ellipse at height r with pbrt's rule; 0 beyond the last position. */
static int ellipse_at(const ellipse *e, double r, double v[4]) {
  if (!(r <= e->pos[e->n - 1])) return 0;
  double rc;
  size_t k = row_of(e, r, &rc);
  row_eval(e, k, rc, v);
  return 1;
}

static int ellipse_classify(const void *p, double r, double px, double py) {
  double v[4];
  if (!ellipse_at(p, r, v)) return RTF_RAYPASS_REFUSED;
  return inside(px, py, v) ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
}

static void ellipse_index(ellipse *e) {
  const size_t n = e->n;
  rp_index_build(&e->ix, e->pos);
  /* Rows: at position k the values there, slopes of the interval from k - 1
   * (row 0, below the first position, is constant). */
  for (size_t k = 0; k < n; k++) {
    const double *src[4] = {e->rx, e->ry, e->cx, e->cy};
    double *w = e->row + 8 * k;
    for (int i = 0; i < 4; i++) {
      w[i] = src[i][k];
      w[4 + i] = k == 0 ? 0 : (src[i][k] - src[i][k - 1]) / (e->pos[k] - e->pos[k - 1]);
    }
    const float pf = (float)e->pos[k];
    e->posf[k] = pf;
    float *wf = e->rowf + RF * k;
    for (int i = 0; i < 4; i++) {
      wf[i] = (float)(w[i] + ((double)pf - e->pos[k]) * w[4 + i]);
      wf[4 + i] = (float)w[4 + i];
      wf[8 + i] = pf;
      wf[12 + i] = 0;
    }
  }
}

/* Queries a, a + 1, ... in scalar code (tails, and processors without AVX2). */
static void classify_range(const ellipse *e, size_t a, size_t n, const double *r, const double *px,
                           const double *py, uint8_t *out) {
  for (size_t i = a; i < n; i++) {
    double v[4];
    int ok = (r[i] >= 0) & isfinite(px[i]) & isfinite(py[i]) && ellipse_at(e, r[i], v);
    out[i] = ok ? (uint8_t)(inside(px[i], py[i], v) ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL)
                : (uint8_t)RTF_RAYPASS_REFUSED;
  }
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define HAVE_AVX2_QUERY 1
/* Four queries per step through rp_interval_q4, rp_ellipse_q4a and q4b
 * (raypass_impl.h), which model_batch.c runs inside its own pass too, each
 * over a chunk before the next: row_of's row per lane, each lane's row
 * evaluated as one vector, the test of inside() and the refusals as masks.
 * Multiplies and adds stay separate (no contraction), so every answer is
 * the scalar query's. cmax 0: the index's one-position buckets. */
static void fused_tables(const ellipse *e, rp_fused *f) {
  f->kind = RP_FUSED_ELLIPSE;
  f->cmax = e->ix.onb ? 0 : e->ix.cmax;
  f->p0 = e->pos[0];
  f->last = e->pos[e->n - 1];
  f->ix = &e->ix;
  f->row = e->row;
}

/* The query's tables as one small value (rp_q), for a batch's locals;
 * inlined, so that the local's address never leaves its function (were it
 * passed here, a store through any pointer could alias it, and the loops
 * would reload its fields after every store). */
__attribute__((always_inline)) static inline rp_q ellipse_q(const ellipse *e) {
  rp_fused f;
  rp_fused_clear(&f);
  fused_tables(e, &f);
  return rp_q_of(&f);
}

__attribute__((target("avx2"), always_inline)) static inline void classify_avx2_c(
    const ellipse *e, size_t n, const double *r, const double *px, const double *py, uint8_t *out,
    const int cmax) {
  enum { CH = 64 };
  const rp_q Q = ellipse_q(e);
  double E[4 * CH];
  int32_t K[CH];
  uint8_t one[CH]; /* per four queries, at the first's index */
  rp_run run = rp_run0();
  size_t i0 = 0;
  for (; i0 + 4 <= n; i0 += CH) {
    const size_t nc = (n - i0 < CH ? n - i0 : CH) & ~(size_t)3;
    const double *const rr = r + i0, *const xx = px + i0, *const yy = py + i0;
    for (size_t i = 0; i < nc; i += 4) rp_interval_q4(&Q, _mm256_loadu_pd(rr + i), cmax, K + i, one + i, &run);
    for (size_t i = 0; i < nc; i += 4) rp_ellipse_q4a(&Q, _mm256_loadu_pd(rr + i), K + i, one[i], E + 4 * i);
    for (size_t i = 0; i < nc; i += 4) {
      __m256d ok;
      const __m256d in = rp_ellipse_q4b(&Q, E + 4 * i, _mm256_loadu_pd(rr + i), _mm256_loadu_pd(xx + i),
                                        _mm256_loadu_pd(yy + i), &ok);
      rp_store4(out + i0 + i, in, ok);
    }
    if (nc < CH) {
      i0 += nc;
      break;
    }
  }
  classify_range(e, i0, n, r, px, py, out);
}
/* The compare count as a constant: 0 (one-position buckets), or one or
 * two (the lane loop then holds no test of it). */
__attribute__((target("avx2"))) static void classify_avx2(const ellipse *e, size_t n,
                                                           const double *r, const double *px,
                                                           const double *py, uint8_t *out) {
  if (e->ix.onb)
    classify_avx2_c(e, n, r, px, py, out, 0);
  else if (e->ix.cmax == 1)
    classify_avx2_c(e, n, r, px, py, out, 1);
  else if (e->ix.cmax == 2)
    classify_avx2_c(e, n, r, px, py, out, 2);
  else
    classify_avx2_c(e, n, r, px, py, out, e->ix.cmax);
}
static int have_avx2(void) { return __builtin_cpu_supports("avx2"); }
#endif

/* Float queries: the row and refusals found in double from the same values
 * (row_of), the ellipse and its test in float, in blocks: a scalar loop
 * fetching each query's row, then a loop over the block that vectorises. */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("avx2", "default")))
#endif
static void ellipse_classify_batch_f_scalar(const void *p, size_t n, const float *r,
                                            const float *px, const float *py, uint8_t *out) {
  const ellipse *e = p;
  enum { B = 64 };
  float rx[B], ry[B], cx[B], cy[B];
  int ok[B];
  /* a height on the last position rounds to float either side of it: the
   * refusal beyond it is widened by float rounding (1e-6 relative) */
  const double last = e->pos[e->n - 1] * (1 + 1e-6);
  for (size_t i0 = 0; i0 < n; i0 += B) {
    const size_t m = n - i0 < B ? n - i0 : B;
    for (size_t i = 0; i < m; i++) {
      const double ri = r[i0 + i];
      double rc;
      const size_t k = row_of(e, ri, &rc);
      const float d = (float)rc - e->posf[k], *w = e->rowf + RF * k;
      rx[i] = fmaf(d, w[4], w[0]), ry[i] = fmaf(d, w[5], w[1]);
      cx[i] = fmaf(d, w[6], w[2]), cy[i] = fmaf(d, w[7], w[3]);
      ok[i] = (ri >= 0) & (ri <= last) & (fabsf(px[i0 + i]) < INFINITY) & (fabsf(py[i0 + i]) < INFINITY);
    }
    for (size_t i = 0; i < m; i++) {
      const float ex = px[i0 + i] - cx[i], ey = py[i0 + i] - cy[i], rx2 = rx[i] * rx[i],
                  ry2 = ry[i] * ry[i];
      const int in = (ex * ex * ry2 + ey * ey * rx2 <= rx2 * ry2) & (rx[i] > 0) & (ry[i] > 0);
      out[i0 + i] = (uint8_t)(ok[i] ? in : RTF_RAYPASS_REFUSED);
    }
  }
}

#ifdef HAVE_AVX2_QUERY
/* Float queries on AVX2, eight at a time: the interval as row_of finds it for
 * the same values (in double, four lanes twice), each lane's float row
 * (values and slopes, one 8-float load) evaluated in float as one 4-vector,
 * the eight transposed, the test and refusals as masks. */
__attribute__((target("avx2,fma"))) static void classify_f_avx2(const ellipse *e, size_t n,
                                                                const float *r, const float *px,
                                                                const float *py, uint8_t *out);
/* The float row at w (rowf + RF k) at clamped height *rc: (rx, ry, cx,
 * cy), value + (rc - posf[k]) slope as one fused operation, with rc -
 * posf[k] in all four lanes from the row's own copies of posf[k]. */
__attribute__((target("avx2,fma"), always_inline)) static inline __m128 lane_f(const float *w, const float *rc) {
  const __m128 d = _mm_sub_ps(_mm_broadcast_ss(rc), _mm_loadu_ps(w + 8));
  return _mm_fmadd_ps(d, _mm_loadu_ps(w + 4), _mm_loadu_ps(w));
}

/* Eight queries from their rows K (one: the eight share K[0]), as found
 * by rp_interval_q8f: each lane's float row at its height clamped in float
 * to the first and last positions rounded to float (the float of the
 * double clamp, as the scalar query takes it), as lane_f (as vectors where
 * one row serves), the test and the refusals as masks. */
/* classify_f8's tables and constants, read from the state once per batch
 * (read through it, they were reloaded and recomputed for every eight
 * queries, as the byte stores could alias them). */
typedef struct ellipse_f8 {
  const float *rowf, *posf;
  __m256 lastf, p0, pn;
} ellipse_f8;

__attribute__((target("avx2,fma"), always_inline)) static inline void classify_f8(const ellipse_f8 *e, const float *r,
                                                                                 const float *px, const float *py,
                                                                                 const int32_t *K, int one,
                                                                                 uint8_t *out) {
  const __m256 zero = _mm256_setzero_ps(), lastf = e->lastf;
  const float *const rowf = e->rowf, *const posf = e->posf;
  const __m256 R = _mm256_loadu_ps(r), X = _mm256_loadu_ps(px), Y = _mm256_loadu_ps(py);
  const __m256 Rc = _mm256_min_ps(_mm256_max_ps(R, e->p0), e->pn);
  __m256 RX, RY, CX, CY;
  if (one) {
    const float *w = rowf + RF * (size_t)K[0];
    const __m256 D = _mm256_sub_ps(Rc, _mm256_set1_ps(posf[K[0]]));
    RX = _mm256_fmadd_ps(D, _mm256_set1_ps(w[4]), _mm256_set1_ps(w[0]));
    RY = _mm256_fmadd_ps(D, _mm256_set1_ps(w[5]), _mm256_set1_ps(w[1]));
    CX = _mm256_fmadd_ps(D, _mm256_set1_ps(w[6]), _mm256_set1_ps(w[2]));
    CY = _mm256_fmadd_ps(D, _mm256_set1_ps(w[7]), _mm256_set1_ps(w[3]));
  } else {
    float rcl[8];
    _mm256_storeu_ps(rcl, Rc);
    /* the rows' offsets RF k in floats, so that each row's address is one
     * scaled index */
    int32_t o[8];
    _mm256_storeu_si256((__m256i *)o, _mm256_slli_epi32(_mm256_loadu_si256((const __m256i *)K), 4));
    _Static_assert(RF == 1 << 4, "the shift is RF");
    /* written out lane by lane (as a loop the compiler keeps it one) */
    __m128 v[8];
    v[0] = lane_f(rowf + o[0], rcl + 0);
    v[1] = lane_f(rowf + o[1], rcl + 1);
    v[2] = lane_f(rowf + o[2], rcl + 2);
    v[3] = lane_f(rowf + o[3], rcl + 3);
    v[4] = lane_f(rowf + o[4], rcl + 4);
    v[5] = lane_f(rowf + o[5], rcl + 5);
    v[6] = lane_f(rowf + o[6], rcl + 6);
    v[7] = lane_f(rowf + o[7], rcl + 7);
    rp_transpose8x4f(v, &RX, &RY, &CX, &CY);
  }
  const __m256 ex = _mm256_sub_ps(X, CX), ey = _mm256_sub_ps(Y, CY);
  const __m256 rx2 = _mm256_mul_ps(RX, RX), ry2 = _mm256_mul_ps(RY, RY);
  const __m256 lhs = _mm256_fmadd_ps(_mm256_mul_ps(ex, ex), ry2, _mm256_mul_ps(_mm256_mul_ps(ey, ey), rx2));
  __m256 in = _mm256_cmp_ps(lhs, _mm256_mul_ps(rx2, ry2), _CMP_LE_OQ);
  in = _mm256_and_ps(in, _mm256_cmp_ps(RX, zero, _CMP_GT_OQ));
  in = _mm256_and_ps(in, _mm256_cmp_ps(RY, zero, _CMP_GT_OQ));
  rp_store8f(out, _mm256_castps_si256(in), _mm256_castps_si256(rp_answerable8f(R, X, Y, lastf)));
}

/* Over chunks: the rows of a chunk (rp_interval_q8f, the double query's
 * intervals for the widened heights) before its tests; the compare count
 * as a constant (0: one-position buckets; 1, 2: evenly spaced heights). */
__attribute__((target("avx2,fma"), always_inline)) static inline void classify_f_avx2_c(
    const ellipse *e, size_t n, const float *r, const float *px, const float *py, uint8_t *out,
    const int cmax) {
  enum { CH = 64 };
  const rp_q Q = ellipse_q(e);
  const ellipse_f8 E8 = {e->rowf, e->posf, _mm256_set1_ps((float)(e->pos[e->n - 1] * (1 + 1e-6))),
                         _mm256_set1_ps(e->posf[0]), _mm256_set1_ps(e->posf[e->n - 1])};
  int32_t K[CH];
  uint8_t one[CH]; /* per eight queries, at the first's index */
  rp_run run = rp_run0();
  size_t i0 = 0;
  for (; i0 + 8 <= n; i0 += CH) {
    const size_t nc = (n - i0 < CH ? n - i0 : CH) & ~(size_t)7;
    const float *const rr = r + i0, *const xx = px + i0, *const yy = py + i0;
    for (size_t i = 0; i < nc; i += 8) rp_interval_q8f(&Q, _mm256_loadu_ps(rr + i), cmax, K + i, one + i, &run);
    for (size_t i = 0; i < nc; i += 8) classify_f8(&E8, rr + i, xx + i, yy + i, K + i, one[i], out + i0 + i);
    if (nc < CH) {
      i0 += nc;
      break;
    }
  }
  if (i0 < n) {
    /* the tail through the same vector code (so an answer does not depend
     * on a query's place in the batch), padded with refused queries */
    float tr[8], tx[8], ty[8];
    uint8_t to[8];
    rp_pad8f(n - i0, r + i0, px + i0, py + i0, tr, tx, ty);
    rp_interval_q8f(&Q, _mm256_loadu_ps(tr), cmax, K, one, &run);
    classify_f8(&E8, tr, tx, ty, K, one[0], to);
    memcpy(out + i0, to, n - i0);
  }
}
__attribute__((target("avx2,fma"))) static void classify_f_avx2(const ellipse *e, size_t n,
                                                                const float *r, const float *px,
                                                                const float *py, uint8_t *out) {
  if (e->ix.onb)
    classify_f_avx2_c(e, n, r, px, py, out, 0);
  else if (e->ix.cmax == 1)
    classify_f_avx2_c(e, n, r, px, py, out, 1);
  else if (e->ix.cmax == 2)
    classify_f_avx2_c(e, n, r, px, py, out, 2);
  else
    classify_f_avx2_c(e, n, r, px, py, out, e->ix.cmax);
}
#endif

static void ellipse_classify_batch_f(const void *p, size_t n, const float *r, const float *px,
                                     const float *py, uint8_t *out) {
#ifdef HAVE_AVX2_QUERY
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
    classify_f_avx2(p, n, r, px, py, out);
    return;
  }
#endif
  ellipse_classify_batch_f_scalar(p, n, r, px, py, out);
}

static int ellipse_fused(const void *p, rp_fused *f) {
#ifdef HAVE_AVX2_QUERY
  fused_tables(p, f);
  return 1;
#else
  (void)p, (void)f;
  return 0;
#endif
}

static void ellipse_classify_batch(const void *p, size_t n, const double *r, const double *px,
                                   const double *py, uint8_t *out) {
  const ellipse *e = p;
#ifdef HAVE_AVX2_QUERY
  if (have_avx2()) {
    classify_avx2(e, n, r, px, py, out);
    return;
  }
#endif
  classify_range(e, 0, n, r, px, py, out);
}

static int ellipse_bounds(const void *p, double r, double box[4]) {
  double v[4];
  if (!ellipse_at(p, r, v) || !(v[0] > 0) || !(v[1] > 0)) return 0;
  box[0] = v[2] - v[0], box[1] = v[2] + v[0], box[2] = v[3] - v[1], box[3] = v[3] + v[1];
  return 1;
}

static size_t ellipse_nparams(const void *p) { return 5 * ((const ellipse *)p)->n; }
static size_t ellipse_size(const void *p) { return 5 * ((const ellipse *)p)->n * sizeof(double); }
static double ellipse_max_height(const void *p) {
  const ellipse *e = p;
  return e->pos[e->n - 1];
}
static const char *ellipse_height_status(const void *p, size_t k) {
  const ellipse *e = p;
  return k < e->n ? status_names[e->status[k]] : NULL;
}

/* ---- fitting ---- */

typedef rp_pt pt;
#define hull rp_hull

/* Inverse of a symmetric 3x3 matrix (row major); 0 if singular. */
static int inv3(const double a[9], double o[9]) {
  double c0 = a[4] * a[8] - a[5] * a[7], c1 = a[5] * a[6] - a[3] * a[8], c2 = a[3] * a[7] - a[4] * a[6];
  double det = a[0] * c0 + a[1] * c1 + a[2] * c2;
  if (!(fabs(det) > 0)) return 0;
  double id = 1 / det;
  o[0] = c0 * id;
  o[1] = (a[2] * a[7] - a[1] * a[8]) * id;
  o[2] = (a[1] * a[5] - a[2] * a[4]) * id;
  o[3] = c1 * id;
  o[4] = (a[0] * a[8] - a[2] * a[6]) * id;
  o[5] = (a[2] * a[3] - a[0] * a[5]) * id;
  o[6] = c2 * id;
  o[7] = (a[1] * a[6] - a[0] * a[7]) * id;
  o[8] = (a[0] * a[4] - a[1] * a[3]) * id;
  return 1;
}

/* Khachiyan's algorithm on m hull points (m >= 3, not collinear); u is
 * workspace of m. Writes the axis-aligned part of the ellipse. */
static void khachiyan(const pt *h, size_t m, double tol, double *u, double *rx, double *ry,
                      double *cx, double *cy) {
  for (size_t i = 0; i < m; i++) u[i] = 1.0 / (double)m;
  const double d = 2;
  for (int it = 0; it < RP_KHACHIYAN_MAX_ITER; it++) {
    double X[9] = {0}, Xi[9];
    for (size_t i = 0; i < m; i++) {
      double q[3] = {h[i].x, h[i].y, 1};
      for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) X[3 * a + b] += u[i] * q[a] * q[b];
    }
    if (!inv3(X, Xi)) break;
    size_t j = 0;
    double mj = -1;
    for (size_t i = 0; i < m; i++) {
      double q[3] = {h[i].x, h[i].y, 1}, v = 0;
      for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) v += q[a] * Xi[3 * a + b] * q[b];
      if (v > mj) mj = v, j = i;
    }
    /* mj / (d + 1) is the largest point's quadratic form in the current
     * ellipse; 1 + tol means the tolerance is met. */
    if (mj <= (d + 1) * (1 + tol)) break;
    double step = (mj - d - 1) / ((d + 1) * (mj - 1));
    for (size_t i = 0; i < m; i++) u[i] *= 1 - step;
    u[j] += step;
  }
  double c[2] = {0, 0}, S[3] = {0, 0, 0};
  for (size_t i = 0; i < m; i++) c[0] += u[i] * h[i].x, c[1] += u[i] * h[i].y;
  for (size_t i = 0; i < m; i++) {
    double x = h[i].x - c[0], y = h[i].y - c[1];
    S[0] += u[i] * x * x, S[1] += u[i] * x * y, S[2] += u[i] * y * y;
  }
  /* A = S^-1 / d; keep its diagonal (the off-diagonal vanishes for the
   * mirrored set at convergence) and centre x = 0 by symmetry. */
  double det = S[0] * S[2] - S[1] * S[1];
  double a11 = S[2] / (d * det), a22 = S[0] / (d * det);
  *rx = 1 / sqrt(a11);
  *ry = 1 / sqrt(a22);
  *cx = 0;
  *cy = c[1];
}

/* Scale radii so the farthest point of p lies on the ellipse. */
static void enclose(const pt *p, size_t n, double *rx, double *ry, double cx, double cy) {
  double mx = 0;
  for (size_t i = 0; i < n; i++) {
    double u = (p[i].x - cx) / *rx, v = (p[i].y - cy) / *ry;
    double q = u * u + v * v;
    if (q > mx) mx = q;
  }
  if (mx > 1) {
    /* sqrt then a nudge: the product rounds, and a training point exactly on
     * the boundary must test inside. */
    double s = sqrt(mx) * (1 + 4 * 2.220446049250313e-16);
    *rx *= s;
    *ry *= s;
  }
}

static int ellipse_fit(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state,
                       rtf_error *err) {
  if (!(o->ellipse_tolerance > 0))
    return rtf_error_set(err, RTF_EINVAL, "minimalellipse: tolerance %g must be positive",
                         o->ellipse_tolerance);
  size_t nh = s->nheights;
  ellipse *e = ellipse_alloc(nh);
  size_t *count = rtf_calloc(nh, sizeof *count);
  size_t maxc = 0;
  if (!e || !count) goto nomem;
  /* With boundary points, a height that has them is fitted to them alone
   * (mirrored): the ellipse then encloses the boundary, not just the hull of
   * the passing samples inside it, which lies inward by up to a sample gap. */
  size_t *bcount = rtf_calloc(nh, sizeof *bcount);
  if (!bcount) goto nomem;
  for (size_t i = 0; i < s->nboundary; i++) bcount[s->bheight_index[i]]++;
  for (size_t i = 0; i < s->n; i++)
    if (s->pass[i]) count[s->height_index[i]]++;
  for (size_t k = 0; k < nh; k++)
    if (bcount[k] > count[k]) count[k] = bcount[k];
  for (size_t k = 0; k < nh; k++)
    if (count[k] > maxc) maxc = count[k];
  /* Workspaces for the largest height: mirrored points, hull, weights. */
  pt *p = rtf_malloc_array(2 * maxc + 1, sizeof *p);
  pt *h = rtf_malloc_array(4 * maxc + 2, sizeof *h);
  double *u = rtf_malloc_array(2 * maxc + 2, sizeof *u);
  if (!p || !h || !u) {
    rtf_free(p), rtf_free(h), rtf_free(u), rtf_free(bcount);
    goto nomem;
  }
  for (size_t k = 0; k < nh; k++) {
    e->pos[k] = s->heights[k];
    size_t n = 0;
    if (bcount[k]) {
      for (size_t i = 0; i < s->nboundary; i++) {
        if (s->bheight_index[i] != k) continue;
        p[n++] = (pt){s->bpx[i], s->bpy[i]};
        p[n++] = (pt){-s->bpx[i], s->bpy[i]};
      }
    } else
      for (size_t i = 0; i < s->n; i++) {
        if (!s->pass[i] || s->height_index[i] != k) continue;
        p[n++] = (pt){s->px[i], s->py[i]};
        p[n++] = (pt){-s->px[i], s->py[i]};
      }
    if (n == 0) {
      e->status[k] = ST_EMPTY;
      e->rx[k] = e->ry[k] = 0;
      e->cx[k] = k > 0 ? e->cx[k - 1] : 0;
      e->cy[k] = k > 0 ? e->cy[k - 1] : s->heights[k];
      continue;
    }
    size_t m = hull(p, n, h);
    if (m >= 3) {
      e->status[k] = ST_KHACHIYAN;
      khachiyan(h, m, o->ellipse_tolerance, u, &e->rx[k], &e->ry[k], &e->cx[k], &e->cy[k]);
      if (!isfinite(e->rx[k]) || !isfinite(e->ry[k])) m = 2;
    }
    if (m < 3) {
      /* Degenerate: bounding extents, the flat direction at RP_MIN_RADIUS. */
      double xmax = 0, ymin = INFINITY, ymax = -INFINITY;
      for (size_t i = 0; i < n; i++) {
        if (fabs(p[i].x) > xmax) xmax = fabs(p[i].x);
        if (p[i].y < ymin) ymin = p[i].y;
        if (p[i].y > ymax) ymax = p[i].y;
      }
      e->status[k] = ST_DEGENERATE;
      e->cx[k] = 0;
      e->cy[k] = 0.5 * (ymin + ymax);
      e->rx[k] = fmax(xmax, RP_MIN_RADIUS);
      e->ry[k] = fmax(0.5 * (ymax - ymin), RP_MIN_RADIUS);
    }
    enclose(p, n, &e->rx[k], &e->ry[k], e->cx[k], e->cy[k]);
  }
  rtf_free(p), rtf_free(h), rtf_free(u), rtf_free(count), rtf_free(bcount);
  ellipse_index(e);
  *state = e;
  return RTF_OK;
nomem:
  rtf_free(count);
  ellipse_free(e);
  return rtf_error_set(err, RTF_ENOMEM, "minimalellipse: out of memory (%zu heights)", nh);
}

/* ---- construction from parameters and JSON ---- */

static int ellipse_check(const ellipse *e, rtf_error *err) {
  if (e->n == 0) return rtf_error_set(err, RTF_EINVAL, "minimalellipse: no positions");
  for (size_t k = 0; k < e->n; k++) {
    if (!isfinite(e->pos[k]) || (k > 0 && !(e->pos[k] > e->pos[k - 1])))
      return rtf_error_set(err, RTF_EINVAL,
                           "minimalellipse: positions must increase (positions[%zu] = %g)", k,
                           e->pos[k]);
    if (!(e->rx[k] >= 0) || !(e->ry[k] >= 0) || !isfinite(e->rx[k]) || !isfinite(e->ry[k]))
      return rtf_error_set(err, RTF_EINVAL, "minimalellipse: radii[%zu] = (%g, %g) must be >= 0",
                           k, e->rx[k], e->ry[k]);
    if (!isfinite(e->cx[k]) || !isfinite(e->cy[k]))
      return rtf_error_set(err, RTF_EINVAL, "minimalellipse: centers[%zu] not finite", k);
  }
  return RTF_OK;
}

int rtf_raypass_ellipse_new(size_t n, const double *positions, const double *radii_x,
                            const double *radii_y, const double *centers_x,
                            const double *centers_y, double plane_distance, rtf_raypass **rp,
                            rtf_error *err) {
  if (!(plane_distance > 0) || !isfinite(plane_distance))
    return rtf_error_set(err, RTF_EINVAL, "minimalellipse: plane distance %g must be positive",
                         plane_distance);
  if (n == 0) return rtf_error_set(err, RTF_EINVAL, "minimalellipse: no positions");
  ellipse *e = ellipse_alloc(n);
  if (!e) return rtf_error_set(err, RTF_ENOMEM, "minimalellipse: out of memory");
  memcpy(e->pos, positions, n * sizeof(double));
  memcpy(e->rx, radii_x, n * sizeof(double));
  memcpy(e->ry, radii_y, n * sizeof(double));
  memcpy(e->cx, centers_x, n * sizeof(double));
  memcpy(e->cy, centers_y, n * sizeof(double));
  int st = ellipse_check(e, err);
  if (st) {
    ellipse_free(e);
    return st;
  }
  ellipse_index(e);
  return rp_wrap(&rtf_raypass_ellipse, e, plane_distance, rp, err);
}

static int ellipse_from_json(const json_t *obj, void **state, rtf_error *err) {
  static const char *const keys[5] = {"positions", "radiiX", "radiiY", "centersX", "centersY"};
  double *v[5] = {0};
  size_t n[5] = {0};
  int st = RTF_OK;
  for (int i = 0; i < 5 && !st; i++) st = rp_json_doubles(obj, keys[i], &v[i], &n[i], err);
  for (int i = 1; i < 5 && !st; i++)
    if (n[i] != n[0])
      st = rtf_error_set(err, RTF_EPARSE, "raypass.%s: %zu values, positions has %zu", keys[i],
                         n[i], n[0]);
  if (!st && n[0] == 0) st = rtf_error_set(err, RTF_EPARSE, "raypass.positions: empty");
  ellipse *e = NULL;
  if (!st && !(e = ellipse_alloc(n[0])))
    st = rtf_error_set(err, RTF_ENOMEM, "minimalellipse: out of memory");
  if (!st) {
    double *dst[5] = {e->pos, e->rx, e->ry, e->cx, e->cy};
    for (int i = 0; i < 5; i++) memcpy(dst[i], v[i], n[0] * sizeof(double));
    json_t *fs = json_object_get(obj, "fitStatus");
    for (size_t k = 0; fs && k < n[0] && k < json_array_size(fs); k++) {
      const char *name = json_string_value(json_array_get(fs, k));
      for (int j = 0; name && j < 4; j++)
        if (strcmp(name, status_names[j]) == 0) e->status[k] = (unsigned char)j;
    }
    st = ellipse_check(e, err);
    if (st) {
      st = rtf_error_prefix(err, RTF_EPARSE, "raypass");
    }
  }
  for (int i = 0; i < 5; i++) rtf_free(v[i]);
  if (st) {
    ellipse_free(e);
    return st;
  }
  ellipse_index(e);
  *state = e;
  return RTF_OK;
}

static int ellipse_to_json(const void *p, json_t *obj, rtf_error *err) {
  const ellipse *e = p;
  int st = rp_json_set_doubles(obj, "positions", e->pos, e->n, err);
  if (!st) st = rp_json_set_doubles(obj, "radiiX", e->rx, e->n, err);
  if (!st) st = rp_json_set_doubles(obj, "radiiY", e->ry, e->n, err);
  if (!st) st = rp_json_set_doubles(obj, "centersX", e->cx, e->n, err);
  if (!st) st = rp_json_set_doubles(obj, "centersY", e->cy, e->n, err);
  int fitted = 0;
  for (size_t k = 0; k < e->n; k++) fitted |= e->status[k] != ST_GIVEN;
  if (!st && fitted) {
    /* extension key: how each height was fitted (pbrt ignores it) */
    json_t *a = json_array();
    for (size_t k = 0; a && k < e->n; k++)
      if (json_array_append_new(a, json_string(status_names[e->status[k]])) != 0) {
        json_decref(a);
        a = NULL;
      }
    if (!a || json_object_set_new(obj, "fitStatus", a) != 0)
      st = rtf_error_set(err, RTF_ENOMEM, "minimalellipse: out of memory");
  }
  return st;
}

const rtf_raypass_method rtf_raypass_ellipse = {
    .name = "minimalellipse",
    .fit = ellipse_fit,
    .from_json = ellipse_from_json,
    .to_json = ellipse_to_json,
    .classify = ellipse_classify,
    .classify_batch = ellipse_classify_batch,
    .fused = ellipse_fused,
    .classify_batch_f = ellipse_classify_batch_f,
    .bounds = ellipse_bounds,
    .nparams = ellipse_nparams,
    .size_bytes = ellipse_size,
    .max_height = ellipse_max_height,
    .height_status = ellipse_height_status,
    .free = ellipse_free,
};
