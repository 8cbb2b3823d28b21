/* raypass_radial.c: the "radial" ray-pass function: per sampled height a
 * centre (0, cy) on the ray-pass plane and the boundary radius rho(a) about
 * it at m directions, evenly spaced in the pseudo-angle a = dy / (|dx| + |dy|)
 * of the half plane px >= 0 (the lens is symmetric about the meridional
 * plane, so px enters as |px|). Between directions rho is linear in a,
 * between heights centre and radii are linear in r; beyond the last height it
 * refuses, below the first it answers as the first. Any pass region that is
 * star-shaped about its centre is held to the interpolation error, whatever
 * its shape: the circle intersections of pupil aberration at wide field, the
 * cat's eyes of vignetting, a fisheye's pupil. Invariant: positions strictly
 * increase, m >= 2, radii >= 0 and finite.
 *
 * Fitting: to boundary points when the samples carry them (bisected through
 * the lens, boundary.h), else to a boundary estimated per direction halfway
 * between the farthest passing sample and the nearest failing one beyond it.
 * Not a pbrt-v4 method: a file keeps a pbrt-readable function under
 * "raypass" and this one under the "raytransfer" key. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raypass_impl.h"

typedef struct radial {
  size_t n, m;
  double *pos, *cy, *rho; /* rho[k * m + j] */
  /* Query tables, built by radial_index from the parameters above and held
   * in memory only. A query finds e, the first position >= its clamped
   * height, through ix (no bisection), as the ellipses do; the height lies
   * in [pos[i], pos[i + 1]] for i = e - 1 (i = 0 where e = 0). Row e of hrow
   * holds (pos[i], 1 / (pos[i + 1] - pos[i]), cy[i], cy[i + 1] - cy[i]),
   * for its weight w (no division) and the centre (one four-double load),
   * and cell e (m - 1) + j of rho4 the four radii about direction cell j,
   * rho[i][j], rho[i][j + 1] - rho[i][j] and the same at height i + 1 (the
   * last height repeated past the last, weight 0 there), one aligned
   * four-double load. Rows 0 and 1 are the same interval. */
  rp_index ix;
  double *hrow;  /* 4 n */
  double *rho4;  /* 4 n (m - 1), 32-byte aligned within rho4m */
  double *rho4m; /* the allocation */
  double hm;     /* (m - 1) / 2: pseudo-angle a to direction t = (a + 1) hm */
  /* The float query's tables (classify_f_avx2): hrow and the radii rounded
   * to float, the radii by cell as rho4 (cell e (m - 1) + j: rho[i][j],
   * rho[i][j + 1], rho[i + 1][j], rho[i + 1][j + 1] for row e's interval
   * i; one aligned 16-byte load), and lastf, the
   * largest float at or below the last position (so that r <= lastf in
   * float refuses exactly the floats that r <= last refuses in double). */
  float *hrowf; /* 4 n */
  float *rho4f; /* 4 n (m - 1), 16-byte aligned within rho4fm */
  float *rho4fm;
  float lastf;
} radial;

static void radial_free(void *p) {
  radial *g = p;
  if (!g) return;
  rtf_free(g->pos);
  rtf_free(g->rho);
  rtf_free(g->hrow);
  rtf_free(g->rho4m);
  rtf_free(g->hrowf);
  rtf_free(g->rho4fm);
  rp_index_free(&g->ix);
  rtf_free(g);
}

static radial *radial_alloc(size_t n, size_t m) {
  radial *g = rtf_calloc(1, sizeof *g);
  if (!g) return NULL;
  g->n = n;
  g->m = m;
  g->pos = rtf_malloc_array(2 * n, sizeof(double));
  g->rho = n <= SIZE_MAX / m ? rtf_malloc_array(n * m, sizeof(double)) : NULL;
  /* query tables at their size (radial_index allocates only the buckets,
   * whose count depends on the positions) */
  g->hrow = rtf_malloc_array(4 * n, sizeof(double));
  /* cells with room to align them to 32 bytes */
  g->rho4m = n <= (SIZE_MAX / 4 - 4) / m ? rtf_malloc_array(4 * n * (m - 1) + 4, sizeof(double)) : NULL;
  g->hrowf = rtf_malloc_array(4 * n, sizeof(float));
  g->rho4fm = g->rho4m ? rtf_malloc_array(4 * n * (m - 1) + 4, sizeof(float)) : NULL;
  if (!g->pos || !g->rho || !g->hrow || !g->rho4m || !g->hrowf || !g->rho4fm ||
      rp_index_alloc(&g->ix, n)) {
    radial_free(g);
    return NULL;
  }
  g->cy = g->pos + n;
  g->rho4 = (double *)(void *)(((uintptr_t)g->rho4m + 31) & ~(uintptr_t)31);
  g->rho4f = (float *)(void *)(((uintptr_t)g->rho4fm + 15) & ~(uintptr_t)15);
  return g;
}

/* Build the query tables once the parameters are final (positions strictly
 * increasing, m >= 2). */
static void radial_index(radial *g) {
  const size_t n = g->n, m = g->m;
  rp_index_build(&g->ix, g->pos);
  g->hm = 0.5 * (double)(m - 1);
  for (size_t e = 0; e < n; e++) {
    /* row e: the interval from height k = e - 1 (0 for e = 0) to k1 */
    const size_t k = e ? e - 1 : 0, k1 = k + 1 < n ? k + 1 : k;
    double *h = g->hrow + 4 * e;
    h[0] = g->pos[k];
    h[1] = k1 > k ? 1 / (g->pos[k1] - g->pos[k]) : 0;
    h[2] = g->cy[k];
    h[3] = g->cy[k1] - g->cy[k];
    const double *a = g->rho + k * m, *b = g->rho + k1 * m;
    for (size_t j = 0; j + 1 < m; j++) {
      double *q = g->rho4 + 4 * (e * (m - 1) + j);
      q[0] = a[j], q[1] = a[j + 1] - a[j], q[2] = b[j], q[3] = b[j + 1] - b[j];
      float *qf = g->rho4f + 4 * (e * (m - 1) + j);
      qf[0] = (float)a[j], qf[1] = (float)a[j + 1], qf[2] = (float)b[j], qf[3] = (float)b[j + 1];
    }
  }
  for (size_t i = 0; i < 4 * n; i++) g->hrowf[i] = (float)g->hrow[i];
  const double last = g->pos[n - 1];
  float lf = (float)last;
  if ((double)lf > last) lf = nextafterf(lf, -INFINITY);
  g->lastf = lf;
}

static inline double pseudo_angle(double dx, double dy) {
  double s = dx + fabs(dy); /* dx >= 0 */
  return s > 0 ? dy / s : 0;
}

/* The direction cell of pseudo-angle a: t = (a + 1) hm, j = floor(t) in
 * [0, m - 2], f = t - j. */
static inline size_t cell_of(const radial *g, double a, double *f) {
  const double t = (a + 1) * g->hm;
  size_t j = t <= 0 ? 0 : (size_t)t;
  if (j > g->m - 2) j = g->m - 2;
  *f = t - (double)j;
  return j;
}

/* The query (finite inputs, r >= 0), through the tables of radial_index:
 * height interval k and weight w, centre, pseudo-angle (the one division),
 * radius bilinear in (w, f), and the test squared. The batched query does
 * the same operations in the same order, so both agree bit for bit. */
static int radial_classify(const void *p, double r, double px, double py) {
  const radial *g = p;
  const double p0 = g->pos[0], last = g->pos[g->n - 1];
  if (r > last) return RTF_RAYPASS_REFUSED;
  const double rc = r > p0 ? r : p0;
  const size_t k = rp_index_find(&g->ix, rc);
  const double *h = g->hrow + 4 * k;
  const double w = (rc - h[0]) * h[1], c = h[2] + w * h[3];
  const double dx = fabs(px), dy = py - c;
  const double a = pseudo_angle(dx, dy);
  double f;
  const size_t j = cell_of(g, a, &f);
  const double *q = g->rho4 + 4 * (k * (g->m - 1) + j);
  const double r0 = q[0] + f * q[1], r1 = q[2] + f * q[3];
  const double rho = r0 + w * (r1 - r0);
  return dx * dx + dy * dy <= rho * rho ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
}

/* Queries a, a + 1, ... one at a time, refusing as rtf_raypass_classify does
 * (tails, and processors without AVX2). */
static void classify_range(const void *p, size_t a, size_t n, const double *r, const double *px,
                           const double *py, uint8_t *out) {
  const radial *g = p;
  for (size_t i = a; i < n; i++) {
    const int ok = (r[i] >= 0) & (fabs(r[i]) < INFINITY) & (fabs(px[i]) < INFINITY) &
                   (fabs(py[i]) < INFINITY);
    out[i] = ok ? (uint8_t)radial_classify(g, r[i], px[i], py[i]) : (uint8_t)RTF_RAYPASS_REFUSED;
  }
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define HAVE_AVX2_QUERY 1
/* Chunks of up to 64 queries in four loops, four lanes a step, through the
 * parts of the radial query (raypass_impl.h; model_batch.c runs them inside its
 * own passes too), so that no step waits on the whole chain of the query:
 * the interval per lane (the first position at or above the height, as the
 * one-ray query's rp_index_find), its row, weight, centre and distance,
 * the pseudo-angle and direction cell, then each lane's four radii, the
 * radius and the test as vectors, refusals as masks. Multiplies and adds
 * stay separate (no contraction): every answer is radial_classify's. */
static void fused_fill(const radial *g, rp_fused *f) {
  f->kind = RP_FUSED_RADIAL;
  /* compare count 0: the method's own buckets; else the index's */
  f->cmax = g->ix.onb ? 0 : g->ix.cmax;
  f->p0 = g->pos[0];
  f->last = g->pos[g->n - 1];
  f->ix = &g->ix;
  f->hrow = g->hrow;
  f->rho4 = g->rho4;
  f->m = g->m;
  f->hm = g->hm;
}
static int fused_tables(const radial *g, rp_fused *f) {
  if (g->n * (g->m - 1) > INT32_MAX / 4) return 0; /* the cells' doubles are 32-bit lanes */
  fused_fill(g, f);
  return 1;
}

__attribute__((target("avx2"), always_inline)) static inline void classify_avx2_c(
    const radial *g, const rp_q *qp, size_t n, const double *r, const double *px, const double *py, uint8_t *out,
    const int cmax) {
  enum { CH = 64 };
  const rp_q Q = *qp;
  double Wb[CH], Fb[CH], Lb[CH], Db[CH], Sb[CH];
  int32_t off[CH], K[CH];
  uint8_t one[CH]; /* per four queries, at the first's index */
  size_t i0 = 0;
  for (; i0 + 4 <= n; i0 += CH) {
    const size_t nc = (n - i0 < CH ? n - i0 : CH) & ~(size_t)3;
    const double *const rr = r + i0, *const xx = px + i0, *const yy = py + i0;
    rp_run run = rp_run0();
    for (size_t i = 0; i < nc; i += 4) rp_interval_q4(&Q, _mm256_loadu_pd(rr + i), cmax, K + i, one + i, &run);
    for (size_t i = 0; i < nc; i += 4)
      rp_radial_q4a(&Q, _mm256_loadu_pd(rr + i), _mm256_loadu_pd(xx + i), _mm256_loadu_pd(yy + i), K + i,
                    one[i], 0, Wb + i, Db + i, Sb + i, Lb + i, off + i);
    for (size_t i = 0; i < nc; i += 4) rp_radial_q4c(&Q, Db + i, Sb + i, Fb + i, off + i);
    for (size_t i = 0; i < nc; i += 4) {
      __m256d ok;
      const __m256d in = rp_radial_q4b(&Q, Wb + i, Fb + i, Lb + i, off + i, _mm256_loadu_pd(rr + i),
                                       _mm256_loadu_pd(xx + i), _mm256_loadu_pd(yy + i), &ok);
      rp_store4(out + i0 + i, in, ok);
    }
    if (nc < CH) {
      i0 += nc;
      break;
    }
  }
  classify_range(g, i0, n, r, px, py, out);
}

/* The loop with the compare count 0 (the method's own buckets) as a
 * constant. */
__attribute__((target("avx2"))) static void classify_avx2(const radial *g, size_t n, const double *r,
                                                           const double *px, const double *py, uint8_t *out) {
  rp_fused f;
  rp_fused_clear(&f);
  if (!fused_tables(g, &f)) {
    classify_range(g, 0, n, r, px, py, out);
    return;
  }
  const rp_q Q = rp_q_of(&f);
  if (Q.cmax == 0)
    classify_avx2_c(g, &Q, n, r, px, py, out, 0);
  else
    classify_avx2_c(g, &Q, n, r, px, py, out, Q.cmax);
}

/* The float query, eight lanes of float (AVX2 and FMA). The height
 * interval is the double query's on the widened heights (rp_interval_q8f:
 * the same buckets and compares, so the same row), the rest in float from
 * the float tables: weight W = (r - pos) / gap, centre, pseudo-angle (one
 * float division for eight lanes), direction cell and fraction, the four
 * radii of each lane (two 8-byte loads) transposed, the radius bilinear in
 * (W, F) and the test squared. Refusals (r < 0, r beyond the last position,
 * a non-finite point) are exact: r <= lastf in float is r <= last in
 * double. So the answer differs from the double query's only by the
 * rounding of the pass test, within the rule of raypass.h.
 *
 * The rule's band, RTF_RAYPASS_RADIAL_FLOAT_ULPS = 64 units u = 2^-24 of
 * M, each float rounding (table entries included) read as a move of the
 * query (the inputs are floats, so exact; the double query's own rounding,
 * 2^-53, is negligible); every quantity below is at most M in size
 * (centres, radii, positions, |px|, |py|) but dcy and dy (2 M) and
 * s = |dx| + |dy| (3 M):
 *  - weight: pos and 1 / gap rounded, r - pos and the product: W off by
 *    4 u (W in [0, 1]), a move of r by 4 u gap, and pos itself u M: 5 u M;
 *  - centre: cy and dcy rounded (u M + 2 u M), the fused multiply-add
 *    (u M): 4 u M, and dy = py - c, u 2 M: py moves 6 u M;
 *  - pseudo-angle: s and the quotient (2 u), a + 1 and the product by hm
 *    (u each on a value of at most 2, read back as 2 u on a): a off by
 *    6 u; the pseudo-angle's slope against the angle is at least 1/2, so
 *    the point turns about the centre by at most 12 u rad, a move of
 *    12 u s <= 36 u M (F = t - j is exact);
 *  - radius: the radii rounded (u M) and three fused multiply-adds on
 *    differences (2 u M each): 7 u M radially;
 *  - test: dx^2 + dy^2 and rho^2 rounded, 2 u of a squared distance, a
 *    radial move of u s and u rho: 4 u M.
 * The point moves by at most 6 + 36 + 7 + 4 = 53 u M in each coordinate
 * and r by 5 u M; 64 bounds both with room. */
/* In two halves over a chunk, as the double query (no step then waits on
 * the whole chain of a query): first the interval, weight, centre,
 * pseudo-angle and cell (to Wb, Fb, Lb, off), then the radii and the test. */
/* The two halves' tables and constants, read from the state once per batch
 * (read through it, they were reloaded for every eight queries, as the
 * stores could alias them). */
typedef struct radial_f8 {
  const float *hrowf, *rho4f;
  __m256 hm, p0f, lastf;
  int m;
} radial_f8;

/* The rest of the first half from the intervals K and the flag one of
 * rp_interval_q8f. */
__attribute__((target("avx2,fma"), always_inline)) static inline void classify_f8a(
    const radial_f8 *g, const float *r, const float *px, const float *py, const int32_t *K, int one, float *Wb,
    float *Fb, float *Lb, int32_t *off) {
  const __m256 zero = _mm256_setzero_ps(), onev = _mm256_set1_ps(1), hm = g->hm, p0f = g->p0f;
  const __m256 absmask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  const float *const hrowf = g->hrowf;
  const int m = g->m;
  const __m256 R = _mm256_loadu_ps(r), X = _mm256_loadu_ps(px), Y = _mm256_loadu_ps(py);
  const __m256i kv = _mm256_loadu_si256((const __m256i *)K);
  __m256 P, IG, CY, DCY;
  if (one) {
    /* the eight share one interval: its row broadcast */
    const float *const h = hrowf + 4 * K[0];
    P = _mm256_set1_ps(h[0]), IG = _mm256_set1_ps(h[1]), CY = _mm256_set1_ps(h[2]), DCY = _mm256_set1_ps(h[3]);
  } else {
    /* written out lane by lane: as a loop GCC kept it one, through memory */
    __m128 v[8] = {_mm_loadu_ps(hrowf + 4 * K[0]), _mm_loadu_ps(hrowf + 4 * K[1]), _mm_loadu_ps(hrowf + 4 * K[2]),
                   _mm_loadu_ps(hrowf + 4 * K[3]), _mm_loadu_ps(hrowf + 4 * K[4]), _mm_loadu_ps(hrowf + 4 * K[5]),
                   _mm_loadu_ps(hrowf + 4 * K[6]), _mm_loadu_ps(hrowf + 4 * K[7])};
    /* transpose: (pos, 1 / gap, cy, dcy) of eight lanes -> four vectors */
    rp_transpose8x4f(v, &P, &IG, &CY, &DCY);
  }
  /* below the first position the query answers as at the first (W = 0:
   * P is the first position's float there) */
  const __m256 W = _mm256_mul_ps(_mm256_sub_ps(_mm256_max_ps(R, p0f), P), IG);
  const __m256 C = _mm256_fmadd_ps(W, DCY, CY);
  const __m256 dx = _mm256_and_ps(X, absmask), dy = _mm256_sub_ps(Y, C);
  const __m256 s = _mm256_add_ps(dx, _mm256_and_ps(dy, absmask));
  const __m256 a = _mm256_and_ps(_mm256_cmp_ps(s, zero, _CMP_GT_OQ), _mm256_div_ps(dy, s));
  const __m256 t = _mm256_mul_ps(_mm256_add_ps(a, onev), hm);
  /* NAN (a refused lane) to cell 0, as the double query */
  const __m256 tc = _mm256_and_ps(_mm256_cmp_ps(t, zero, _CMP_GT_OQ), t);
  const __m256i jv = _mm256_min_epi32(_mm256_cvttps_epi32(tc), _mm256_set1_epi32(m - 2));
  const __m256 F = _mm256_sub_ps(t, _mm256_cvtepi32_ps(jv));
  /* the cell's first float in rho4f: 4 (k (m - 1) + j) */
  _mm256_storeu_si256((__m256i *)off,
                      _mm256_slli_epi32(_mm256_add_epi32(_mm256_mullo_epi32(kv, _mm256_set1_epi32(m - 1)), jv), 2));
  _mm256_storeu_ps(Wb, W);
  _mm256_storeu_ps(Fb, F);
  _mm256_storeu_ps(Lb, _mm256_fmadd_ps(dx, dx, _mm256_mul_ps(dy, dy)));
}

__attribute__((target("avx2,fma"), always_inline)) static inline void classify_f8b(
    const radial_f8 *g, const float *Wb, const float *Fb, const float *Lb, const int32_t *off, const float *r,
    const float *px, const float *py, uint8_t *out) {
  const __m256 lastf = g->lastf;
  const float *const rho4f = g->rho4f;
  const __m256 R = _mm256_loadu_ps(r), X = _mm256_loadu_ps(px), Y = _mm256_loadu_ps(py);
  const __m256 W = _mm256_loadu_ps(Wb), F = _mm256_loadu_ps(Fb);
  /* each lane's (rho[k][j], rho[k][j + 1], rho[k + 1][j], rho[k + 1][j + 1]) */
  /* written out lane by lane: as a loop GCC kept it one */
#define RADII(l) _mm_load_ps(rho4f + off[l])
  const __m128 q[8] = {RADII(0), RADII(1), RADII(2), RADII(3), RADII(4), RADII(5), RADII(6), RADII(7)};
#undef RADII
  const __m256 A0 = _mm256_set_m128(q[4], q[0]), A1 = _mm256_set_m128(q[5], q[1]),
               A2 = _mm256_set_m128(q[6], q[2]), A3 = _mm256_set_m128(q[7], q[3]);
  const __m256 t0 = _mm256_unpacklo_ps(A0, A1), t1 = _mm256_unpackhi_ps(A0, A1),
               t2 = _mm256_unpacklo_ps(A2, A3), t3 = _mm256_unpackhi_ps(A2, A3);
  const __m256 RA0 = _mm256_shuffle_ps(t0, t2, 0x44), RB0 = _mm256_shuffle_ps(t0, t2, 0xEE),
               RA1 = _mm256_shuffle_ps(t1, t3, 0x44), RB1 = _mm256_shuffle_ps(t1, t3, 0xEE);
  const __m256 r0 = _mm256_fmadd_ps(F, _mm256_sub_ps(RB0, RA0), RA0),
               r1 = _mm256_fmadd_ps(F, _mm256_sub_ps(RB1, RA1), RA1);
  const __m256 rho = _mm256_fmadd_ps(W, _mm256_sub_ps(r1, r0), r0);
  const __m256 in = _mm256_cmp_ps(_mm256_loadu_ps(Lb), _mm256_mul_ps(rho, rho), _CMP_LE_OQ);
  rp_store8f(out, _mm256_castps_si256(in), _mm256_castps_si256(rp_answerable8f(R, X, Y, lastf)));
}

__attribute__((target("avx2,fma"), always_inline)) static inline void classify_f_avx2_c(
    const radial *g, size_t n, const float *r, const float *px, const float *py, uint8_t *out, const int cmax) {
  enum { CH = 64 };
  float Wb[CH], Fb[CH], Lb[CH];
  int32_t off[CH], K[CH];
  uint8_t one[CH]; /* per eight queries, at the first's index */
  rp_fused f;
  rp_fused_clear(&f);
  fused_fill(g, &f); /* the tables, whether or not the double query fuses */
  const rp_q Q = rp_q_of(&f);
  const radial_f8 G = {g->hrowf, g->rho4f, _mm256_set1_ps((float)g->hm), _mm256_set1_ps(g->hrowf[0]),
                       _mm256_set1_ps(g->lastf), (int)g->m};
  rp_run run = rp_run0();
  size_t i0 = 0;
  for (; i0 + 8 <= n; i0 += CH) {
    const size_t nc = (n - i0 < CH ? n - i0 : CH) & ~(size_t)7;
    const float *const rr = r + i0, *const xx = px + i0, *const yy = py + i0;
    for (size_t i = 0; i < nc; i += 8) rp_interval_q8f(&Q, _mm256_loadu_ps(rr + i), cmax, K + i, one + i, &run);
    for (size_t i = 0; i < nc; i += 8)
      classify_f8a(&G, rr + i, xx + i, yy + i, K + i, one[i], Wb + i, Fb + i, Lb + i, off + i);
    for (size_t i = 0; i < nc; i += 8)
      classify_f8b(&G, Wb + i, Fb + i, Lb + i, off + i, rr + i, xx + i, yy + i, out + i0 + i);
    if (nc < CH) {
      i0 += nc;
      break;
    }
  }
  if (i0 < n) {
    /* the tail through the same code (an answer must not depend on a
     * query's place in the batch), padded with refused queries */
    float tr[8], tx[8], ty[8];
    uint8_t to[8];
    rp_pad8f(n - i0, r + i0, px + i0, py + i0, tr, tx, ty);
    rp_interval_q8f(&Q, _mm256_loadu_ps(tr), cmax, K, one, &run);
    classify_f8a(&G, tr, tx, ty, K, one[0], Wb, Fb, Lb, off);
    classify_f8b(&G, Wb, Fb, Lb, off, tr, tx, ty, to);
    memcpy(out + i0, to, n - i0);
  }
}

/* The method's own buckets where it has them, else the index's compares
 * unrolled where their count is one or two (evenly spaced heights). */
__attribute__((target("avx2,fma"))) static void classify_f_avx2(const void *p, size_t n, const float *r,
                                                                const float *px, const float *py,
                                                                uint8_t *out) {
  const radial *g = p;
  if (g->ix.onb)
    classify_f_avx2_c(g, n, r, px, py, out, 0);
  else if (g->ix.cmax == 1)
    classify_f_avx2_c(g, n, r, px, py, out, 1);
  else if (g->ix.cmax == 2)
    classify_f_avx2_c(g, n, r, px, py, out, 2);
  else
    classify_f_avx2_c(g, n, r, px, py, out, g->ix.cmax);
}
#endif

static int radial_fused(const void *p, rp_fused *f) {
#ifdef HAVE_AVX2_QUERY
  return fused_tables(p, f);
#else
  (void)p, (void)f;
  return 0;
#endif
}

static void radial_classify_batch(const void *p, size_t n, const double *r, const double *px,
                                  const double *py, uint8_t *out) {
#ifdef HAVE_AVX2_QUERY
  if (__builtin_cpu_supports("avx2")) {
    classify_avx2(p, n, r, px, py, out);
    return;
  }
#endif
  classify_range(p, 0, n, r, px, py, out);
}

/* n float queries: in float where the processor has AVX2 and FMA (and the
 * offsets fit 32-bit lanes), else the double query on the widened values
 * (within the rule trivially). */
static void radial_classify_batch_f(const void *p, size_t n, const float *r, const float *px,
                                   const float *py, uint8_t *out) {
#ifdef HAVE_AVX2_QUERY
  const radial *g = p;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && g->n * (g->m - 1) <= INT32_MAX / 4) {
    classify_f_avx2(p, n, r, px, py, out);
    return;
  }
  rp_batch_f_widened(p, n, r, px, py, out, NULL, classify_range);
#else
  rp_batch_f_widened(p, n, r, px, py, out, NULL, classify_range);
#endif
}

static int radial_bounds(const void *p, double r, double box[4]) {
  const radial *g = p;
  if (r > g->pos[g->n - 1]) return 0;
  double xmax = 0, ymin = INFINITY, ymax = -INFINITY;
  int any = 0;
  for (size_t k = 0; k < g->n; k++) {
    /* the heights either side of r (or the first) */
    int use = (k + 1 < g->n && g->pos[k] <= r && r <= g->pos[k + 1]) || (k > 0 && g->pos[k - 1] <= r && r <= g->pos[k]) ||
              (k == 0 && r <= g->pos[0]);
    if (!use) continue;
    for (size_t j = 0; j < g->m; j++) {
      double rho = g->rho[k * g->m + j];
      if (rho > 0) any = 1;
      double a = -1 + 2 * (double)j / (double)(g->m - 1), ux = 1 - fabs(a), uy = a, l = hypot(ux, uy);
      /* between two directions the boundary can bulge past both by at most
       * the chord's sagitta, a few per cent at m >= 9: widen by the spacing */
      double rr = rho * (1 + 4.0 / (double)(g->m - 1));
      xmax = fmax(xmax, rr * ux / l + rr * 2.0 / (double)(g->m - 1));
      ymin = fmin(ymin, g->cy[k] + rr * uy / l - rr * 2.0 / (double)(g->m - 1));
      ymax = fmax(ymax, g->cy[k] + rr * uy / l + rr * 2.0 / (double)(g->m - 1));
    }
  }
  if (!any) return 0;
  box[0] = -xmax;
  box[1] = xmax;
  box[2] = ymin;
  box[3] = ymax;
  return 1;
}

static size_t radial_nparams(const void *p) {
  const radial *g = p;
  return g->n * (2 + g->m);
}
static size_t radial_size(const void *p) { return radial_nparams(p) * sizeof(double); }
static double radial_max_height(const void *p) {
  const radial *g = p;
  return g->pos[g->n - 1];
}

/* ---- fitting ---- */

typedef struct apt {
  double a, rho;
} apt;

static int apt_cmp(const void *x, const void *y) {
  const apt *p = x, *q = y;
  return (p->a > q->a) - (p->a < q->a);
}

/* rho at the m grid directions from points (a, rho) sorted by a: linear
 * between points, constant beyond the first and last. */
static void resample(const apt *p, size_t np, size_t m, double *rho) {
  size_t i = 0;
  for (size_t j = 0; j < m; j++) {
    double a = -1 + 2 * (double)j / (double)(m - 1);
    while (i + 1 < np && p[i + 1].a < a) i++;
    double v;
    if (a <= p[0].a) v = p[0].rho;
    else if (i + 1 >= np) v = p[np - 1].rho;
    else {
      double d = p[i + 1].a - p[i].a;
      v = d > 0 ? p[i].rho + (a - p[i].a) / d * (p[i + 1].rho - p[i].rho) : p[i + 1].rho;
    }
    rho[j] = fmax(v, 0);
  }
}

static int radial_fit(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state,
                      rtf_error *err) {
  size_t m = o->radial_angles;
  if (m < 3 || m > 100000)
    return rtf_error_set(err, RTF_EINVAL, "radial: %zu directions per height (3..100000)", m);
  /* Positions: the boundary's own heights when it has more than the
   * samples (refined in height), else the samples'. dk[k]: the samples'
   * height index at position k, SIZE_MAX where the samples have none. */
  size_t nh = s->nbheights ? s->nbheights : s->nheights;
  const double *P = s->nbheights ? s->bheights : s->heights;
  radial *g = radial_alloc(nh, m);
  size_t cap = s->n + s->nboundary + 1;
  apt *p = rtf_malloc_array(cap, sizeof *p);
  apt *f = rtf_malloc_array(cap, sizeof *f);
  apt *e = rtf_malloc_array(m, sizeof *e);
  size_t *dk = rtf_malloc_array(nh, sizeof *dk);
  if (!g || !p || !f || !e || !dk) {
    radial_free(g);
    rtf_free(p), rtf_free(f), rtf_free(e), rtf_free(dk);
    return rtf_error_set(err, RTF_ENOMEM, "radial: out of memory (%zu heights)", nh);
  }
  for (size_t k = 0, q = 0; k < nh; k++) {
    dk[k] = SIZE_MAX;
    if (!s->nbheights) dk[k] = k;
    else if (q < s->nheights && P[k] == s->heights[q]) dk[k] = q++;
  }
  const double win = 1.5 * 2.0 / (double)(m - 1);
  for (size_t k = 0; k < nh; k++) {
    g->pos[k] = P[k];
    double *rho = g->rho + k * m;
    /* Centre: the boundary's own, else the centroid of the passing samples. */
    double cy = s->bcentre_y ? s->bcentre_y[k] : NAN, sy = 0;
    size_t npass = 0, nb = 0, d = dk[k];
    for (size_t i = 0; d != SIZE_MAX && i < s->n; i++)
      if (s->height_index[i] == d && s->pass[i]) sy += s->py[i], npass++;
    for (size_t i = 0; i < s->nboundary; i++) nb += s->bheight_index[i] == k;
    if (!isfinite(cy) && nb) {
      double lo = INFINITY, hi = -INFINITY;
      for (size_t i = 0; i < s->nboundary; i++)
        if (s->bheight_index[i] == k) lo = fmin(lo, s->bpy[i]), hi = fmax(hi, s->bpy[i]);
      cy = 0.5 * (lo + hi);
    }
    if (!isfinite(cy) && npass) cy = sy / (double)npass;
    if (!isfinite(cy) || (!nb && !npass)) {
      /* nothing passes here: radius 0 (a centre only, so nothing passes) */
      g->cy[k] = k > 0 ? g->cy[k - 1] : P[k];
      for (size_t j = 0; j < m; j++) rho[j] = 0;
      continue;
    }
    g->cy[k] = cy;
    size_t np = 0;
    if (nb) {
      for (size_t i = 0; i < s->nboundary; i++)
        if (s->bheight_index[i] == k) {
          double dx = fabs(s->bpx[i]), dy = s->bpy[i] - cy;
          p[np++] = (apt){pseudo_angle(dx, dy), hypot(dx, dy)};
        }
    } else {
      /* Estimate: per direction, halfway from the farthest passing sample to
       * the nearest failing one beyond it (failed samples without positions:
       * the passing one itself). */
      size_t nf = 0, q = 0;
      for (size_t i = 0; i < s->n; i++) {
        if (s->height_index[i] != d) continue;
        int has = s->pass[i] || !s->fail_has_no_position;
        if (!has) continue;
        double dx = fabs(s->px[i]), dy = s->py[i] - cy;
        apt t = {pseudo_angle(dx, dy), hypot(dx, dy)};
        if (s->pass[i]) p[q++] = t;
        else f[nf++] = t;
      }
      size_t out = 0;
      for (size_t j = 0; j < m; j++) {
        double a = -1 + 2 * (double)j / (double)(m - 1), pmax = -1, fmin = INFINITY;
        for (size_t i = 0; i < q; i++)
          if (fabs(p[i].a - a) <= win && p[i].rho > pmax) pmax = p[i].rho;
        if (pmax < 0) pmax = 0; /* no passing sample in the bin: the centre stands for it */
        for (size_t i = 0; i < nf; i++)
          if (fabs(f[i].a - a) <= win && f[i].rho > pmax && f[i].rho < fmin) fmin = f[i].rho;
        e[out++] = (apt){a, isfinite(fmin) ? 0.5 * (pmax + fmin) : pmax};
      }
      memcpy(p, e, out * sizeof *e);
      np = out;
    }
    if (!np) {
      for (size_t j = 0; j < m; j++) rho[j] = 0;
      continue;
    }
    qsort(p, np, sizeof *p, apt_cmp);
    resample(p, np, m, rho);
  }
  rtf_free(p), rtf_free(f), rtf_free(e), rtf_free(dk);
  radial_index(g);
  *state = g;
  return RTF_OK;
}

/* ---- parameters and JSON ---- */

static int radial_check(const radial *g, rtf_error *err) {
  if (g->n == 0) return rtf_error_set(err, RTF_EPARSE, "raypass.positions: empty");
  if (g->m < 2) return rtf_error_set(err, RTF_EPARSE, "raypass.angles: %zu must be at least 2", g->m);
  for (size_t k = 0; k < g->n; k++) {
    if (!isfinite(g->pos[k]) || g->pos[k] < 0 || (k && !(g->pos[k] > g->pos[k - 1])))
      return rtf_error_set(err, RTF_EPARSE, "raypass.positions[%zu]: %g must be >= 0 and increasing", k, g->pos[k]);
    if (!isfinite(g->cy[k])) return rtf_error_set(err, RTF_EPARSE, "raypass.centersY[%zu]: not finite", k);
  }
  for (size_t i = 0; i < g->n * g->m; i++)
    if (!isfinite(g->rho[i]) || g->rho[i] < 0)
      return rtf_error_set(err, RTF_EPARSE, "raypass.radii[%zu]: %g must be finite and >= 0", i, g->rho[i]);
  return RTF_OK;
}

static int radial_from_json(const json_t *obj, void **state, rtf_error *err) {
  double *pos = NULL, *cy = NULL, *rho = NULL;
  size_t n = 0, nc = 0, nr = 0;
  json_t *ja = json_object_get(obj, "angles");
  if (!ja || !json_is_integer(ja) || json_integer_value(ja) < 2 || json_integer_value(ja) > 100000)
    return rtf_error_set(err, RTF_EPARSE, "raypass.angles: missing or not an integer in 2..100000");
  size_t m = (size_t)json_integer_value(ja);
  int st = rp_json_doubles(obj, "positions", &pos, &n, err);
  if (!st) st = rp_json_doubles(obj, "centersY", &cy, &nc, err);
  if (!st) st = rp_json_doubles(obj, "radii", &rho, &nr, err);
  radial *g = NULL;
  if (!st && (nc != n || n == 0 || nr / m != n || nr % m))
    st = rtf_error_set(err, RTF_EPARSE, "raypass.radii: %zu positions, %zu centersY and %zu radii (%zu per height)", n, nc,
                       nr, m);
  if (!st && !(g = radial_alloc(n, m))) st = rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  if (!st) {
    memcpy(g->pos, pos, n * sizeof *pos);
    memcpy(g->cy, cy, n * sizeof *cy);
    memcpy(g->rho, rho, n * m * sizeof *rho);
    st = radial_check(g, err);
  }
  rtf_free(pos), rtf_free(cy), rtf_free(rho);
  if (st) {
    radial_free(g);
    return st;
  }
  radial_index(g);
  *state = g;
  return RTF_OK;
}

static int radial_to_json(const void *p, json_t *obj, rtf_error *err) {
  const radial *g = p;
  if (json_object_set_new(obj, "angles", json_integer((json_int_t)g->m)))
    return rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  int st = rp_json_set_doubles(obj, "positions", g->pos, g->n, err);
  if (!st) st = rp_json_set_doubles(obj, "centersY", g->cy, g->n, err);
  if (!st) st = rp_json_set_doubles(obj, "radii", g->rho, g->n * g->m, err);
  return st;
}

const rtf_raypass_method rtf_raypass_radial = {
    .name = "radial",
    .fit = radial_fit,
    .from_json = radial_from_json,
    .to_json = radial_to_json,
    .classify = radial_classify,
    .classify_batch = radial_classify_batch,
    .fused = radial_fused,
    .classify_batch_f = radial_classify_batch_f,
    .bounds = radial_bounds,
    .nparams = radial_nparams,
    .size_bytes = radial_size,
    .max_height = radial_max_height,
    .height_status = NULL,
    .free = radial_free,
};
