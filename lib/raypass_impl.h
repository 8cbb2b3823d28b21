/* raypass_impl.h: what the ray-pass methods share privately: the method
 * table behind rtf_raypass_method, small JSON helpers, and the four-lane
 * queries (AVX2) that a method's batched query and the whole-model batch
 * (model_batch.c, which fuses them into its first pass over a block) both
 * run, so that the two answer alike by construction. Each method keeps its
 * own state; the rtf_raypass wrapper owns it and looks inside only through
 * the method's fused hook (rp_fused). */
#ifndef RTF_RAYPASS_IMPL_H
#define RTF_RAYPASS_IMPL_H

#include <jansson.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "raypass.h"

typedef struct rp_fused rp_fused;

struct rtf_raypass_method {
  const char *name; /* JSON "method" */
  int (*fit)(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state,
             rtf_error *err);
  /* obj is the raypass object; the wrapper has read intersectPlaneDistance. */
  int (*from_json)(const json_t *obj, void **state, rtf_error *err);
  /* Add the method's keys (not "method", not "intersectPlaneDistance"). */
  int (*to_json)(const void *state, json_t *obj, rtf_error *err);
  int (*classify)(const void *state, double r, double px, double py);
  /* Optional (NULL: a loop over classify): n queries at once, inputs
   * already checked finite with r >= 0 where out[i] is not preset. */
  void (*classify_batch)(const void *state, size_t n, const double *r, const double *px,
                         const double *py, uint8_t *out);
  /* Optional (NULL): the tables of the method's four-lane query below, for
   * the whole-model batch to run inside its own pass; 1 when filled, 0 when
   * this state has none (the batch then calls classify_batch). */
  int (*fused)(const void *state, rp_fused *f);
  /* Optional (NULL: through classify_batch in double): the same in float. */
  void (*classify_batch_f)(const void *state, size_t n, const float *r, const float *px,
                           const float *py, uint8_t *out);
  int (*bounds)(const void *state, double r, double box[4]);
  size_t (*nparams)(const void *state);
  size_t (*size_bytes)(const void *state);
  double (*max_height)(const void *state);
  /* Optional (NULL): per-height fit status. */
  const char *(*height_status)(const void *state, size_t k);
  void (*free)(void *state);
};

struct rtf_raypass {
  const rtf_raypass_method *method;
  void *state;
  double plane_distance;
};

/* Wrap a method state (taken over, freed on failure). */
int rp_wrap(const rtf_raypass_method *m, void *state, double plane_distance, rtf_raypass **rp,
            rtf_error *err);

/* Read obj[key] as an array of numbers (integers accepted) into a new array
 * (rtf_free); *n gets its length. RTF_EPARSE naming the key otherwise. */
int rp_json_doubles(const json_t *obj, const char *key, double **out, size_t *n, rtf_error *err);
/* Append obj[key] = array of n reals. */
int rp_json_set_doubles(json_t *obj, const char *key, const double *v, size_t n, rtf_error *err);

typedef struct rp_pt {
  double x, y;
} rp_pt;

/* Convex hull of p (n points, reordered) into h (room for 2 n), by the
 * monotone chain; returns the vertex count, collinear points dropped. */
size_t rp_hull(rp_pt *p, size_t n, rp_pt *h);

/* Interval index over strictly increasing positions pos[0 .. n - 1], for
 * queries without a bisection: for c clamped to [pos[0], pos[n - 1]],
 * rp_index_find gives the first k with pos[k] >= c. Bucket j = (c - pos[0])
 * * inv_width (truncated; monotone in c) starts at lo[j], the count of
 * positions in buckets below j, and at most cmax positions share a bucket,
 * so k is lo[j] plus cmax comparisons with the positions (padded with
 * +inf): no branch on the data. Ellipses and radial share it. */
#define RP_INDEX_MAX_BUCKETS_PER_POSITION 64
typedef struct rp_index {
  size_t n, nbucket;
  int cmax;
  double inv_width;
  int32_t *lo; /* nbucket entries */
  double *pad; /* pos[0 .. n - 1], then +inf to 2 n + 2 entries; pad[-1] = -inf */
  /* One-position buckets, for vector queries (onb = 0: none): the
   * coarsest grid of per n buckets (per = 1, 2, 4, ...
   * RP_INDEX_MAX_BUCKETS_PER_POSITION) over the positions at which no
   * bucket holds two. Bucket j = (c - pos[0]) oiw, truncated, at most onb
   * - 1, as rp_index_bucket1 finds it; the first position >= c is then
   * ok[j] + (ot[j] < c) in one compare, two loads of one index (none
   * waits on another): ok[j] the positions in buckets below j, ot[j] the
   * next position (+inf past the last). */
  size_t onb;
  double oiw;
  int32_t *ok;
  double *ot;
} rp_index;

/* Room for n positions (rtf_malloc); 0 or RTF_ENOMEM. */
int rp_index_alloc(rp_index *x, size_t n);
void rp_index_free(rp_index *x);
/* Fill the index for pos (the n of rp_index_alloc, n >= 1). The
 * one-position buckets are allocated here, as their count depends on the
 * positions: where that fails there are none (onb = 0), and the queries
 * take the same intervals through lo and the compares. */
void rp_index_build(rp_index *x, const double *pos);

/* The one-position bucket of clamped height c (rp_index_build's own
 * arithmetic, so that positions and queries agree). */
static inline int32_t rp_index_bucket1(double c, double p0, double oiw, size_t onb) {
  const long j = (long)((c - p0) * oiw);
  return (int32_t)(j > (long)onb - 1 ? (long)onb - 1 : j);
}
/* The first position >= c from its one-position bucket j. */
static inline int32_t rp_index_end1(const int32_t *ok, const double *ot, int32_t j, double c) {
  return ok[j] + (ot[j] < c);
}

/* The first position >= c from bucket j's first candidate and cmax
 * compares (written out where cmax is a constant 1 or 2: evenly spaced
 * heights; a vector query calls this once per lane). */
static inline size_t rp_bucket_end(const int32_t *lo, const double *pad, int32_t j, double c, const int cmax) {
  size_t k = (size_t)lo[j];
  if (cmax == 1) {
    k += pad[k] < c;
  } else if (cmax == 2) {
    k += pad[k] < c;
    k += pad[k] < c;
  } else {
    for (int q = 0; q < cmax; q++) k += pad[k] < c;
  }
  return k;
}

/* cmax is x->cmax, passed so that a caller can hand it as a constant. */
static inline size_t rp_index_find_c(const rp_index *x, double c, int cmax) {
  long j = (long)((c - x->pad[0]) * x->inv_width);
  if (j > (long)x->nbucket - 1) j = (long)x->nbucket - 1;
  return rp_bucket_end(x->lo, x->pad, (int32_t)j, c, cmax);
}
static inline size_t rp_index_find(const rp_index *x, double c) {
  return rp_index_find_c(x, c, x->cmax);
}

/* n float queries answered as the double query on the widened values
 * (float to double is exact), for methods whose float query is their
 * double one: wide (the method's AVX2 kernel on float inputs, NULL where
 * it has none) where the processor has AVX2, else range (the method's
 * one-ray queries over [a, n) of double arrays, refusals included) on each
 * widened query. */
typedef void (*rp_batch_f_fn)(const void *state, size_t n, const float *r, const float *px,
                              const float *py, uint8_t *out);
typedef void (*rp_range_fn)(const void *state, size_t a, size_t n, const double *r, const double *px,
                            const double *py, uint8_t *out);
static inline void rp_batch_f_widened(const void *state, size_t n, const float *r, const float *px,
                                      const float *py, uint8_t *out, rp_batch_f_fn wide, rp_range_fn range) {
#if defined(__x86_64__) && defined(__GNUC__)
  if (wide && __builtin_cpu_supports("avx2")) {
    wide(state, n, r, px, py, out);
    return;
  }
#endif
  for (size_t i = 0; i < n; i++) {
    const double ri = r[i], xi = px[i], yi = py[i];
    range(state, 0, 1, &ri, &xi, &yi, out + i);
  }
}

/* The mask's double query (raypass_nnmask.c) for one ray, with what its
 * float query's rounding rule (raypass.h) is stated in: *phi the
 * interpolated value whose sign decides (mm), *mag the rule's magnitude M
 * for this query. Returns the double query's answer, or -1 where rp is not
 * a mask. Internal (for tests), not part of the API. */
int rtf_nnmask_phi(const rtf_raypass *rp, double r, double px, double py, double *phi, double *mag);
/* How the mask's float query (raypass_nnmask.c) reads a float height r:
 * *okf whether it answers r by its float bounds and *kf the interval its
 * thresholds give the clamped height; *okd, *kd the same of the double
 * query on the widened height (r in [h0, hl], interval_of). Returns -1
 * where rp is not a mask, else 0. Internal (for tests). */
int rtf_nnmask_float_interval(const rtf_raypass *rp, float r, int *okf, size_t *kf, int *okd, size_t *kd);

/* A query that the whole-model batch can run inside its own pass: the
 * method's tables, read only (the state outlives the batch). */
enum { RP_FUSED_ELLIPSE = 1, RP_FUSED_CIRCLES, RP_FUSED_RADIAL, RP_FUSED_MASK };
#define RP_FUSED_MAX_CIRCLES 64
/* The nearest-neighbour mask's tables (raypass_nnmask.c): slices g (int16,
 * S a slice, nu x nv), heights h (nh + 1, the last +inf), interval rows
 * (8 doubles each: h_a, 1 / gap, cy_a, dcy, refusal radii squared of a
 * and b, ga, gb) and the interval by one product (uniform) or by buckets
 * lo and cmax compares. */
typedef struct rp_mask_q {
  const double *h, *row;
  const int16_t *g;
  const int32_t *lo;
  double h0, hl, su, sv, iu, iv, q, iw, idh;
  int nu, nv, S, cmax, uniform, nb1, ni1;
} rp_mask_q;
struct rp_fused {
  int kind;                 /* RP_FUSED_* */
  int cmax;                 /* ellipse, radial: the index's compare count, 0 where its one-position buckets serve */
  double p0, last;          /* ellipse, radial: first and last position */
  const rp_index *ix;       /* ellipse, radial */
  const double *row;        /* ellipse: 8 per position (values, slopes) */
  size_t nc;                /* circles: count (<= RP_FUSED_MAX_CIRCLES) */
  const double *hrow, *rho4; /* radial: height rows, radii by cell (radial_index) */
  size_t m;                 /* radial: directions */
  double hm;                /* radial: (m - 1) / 2 */
  rp_mask_q mq;             /* mask */
  /* last: rp_fused_clear leaves them (only the first nc are read) */
  double cs[RP_FUSED_MAX_CIRCLES], cr2[RP_FUSED_MAX_CIRCLES]; /* circles: sensitivities, R^2 */
};

/* Every field zero but the circles' tables (1 KB, read only up to nc):
 * what a caller sets before asking a method, once per batch. */
static inline void rp_fused_clear(rp_fused *f) { memset(f, 0, offsetof(rp_fused, cs)); }

/* The fused tables of rp, or 0 when its method has none. */
static inline int rp_fused_get(const rtf_raypass *rp, rp_fused *f) {
  rp_fused_clear(f);
  return rp->method->fused && rp->method->fused(rp->state, f);
}

/* The scalars and tables of a fused query as one small value, for a
 * caller to keep in a local: then no store of the caller's loop can alias
 * them, and they stay in registers. */
typedef struct rp_q {
  int cmax, nbm1;            /* compares; the index's last bucket */
  double p0, last, iw, hm;   /* first, last position; the index's 1 / bucket width; radial hm */
  const int32_t *lo;         /* the index's buckets */
  const double *pad, *row;   /* its positions (padded); ellipse rows */
  size_t nc, m;              /* circles; radial directions */
  const double *cs, *cr2, *hrow, *rho4;
  const double *rbnd;        /* the intervals' bounds, pad - 1 (rp_interval_q4) */
  const double *ot;          /* the index's one-position buckets (rp_index) */
  const int32_t *ok;
  double oiw;
  int onbm1;
} rp_q;

static inline rp_q rp_q_of(const rp_fused *f) {
  rp_q q = {.cmax = f->cmax, .p0 = f->p0, .last = f->last, .hm = f->hm, .row = f->row,
            .nc = f->nc, .m = f->m, .cs = f->cs, .cr2 = f->cr2, .hrow = f->hrow, .rho4 = f->rho4,
            };
  if (f->ix) {
    q.nbm1 = (int)f->ix->nbucket - 1;
    q.iw = f->ix->inv_width;
    q.lo = f->ix->lo;
    q.pad = f->ix->pad;
    q.ot = f->ix->ot, q.ok = f->ix->ok, q.oiw = f->ix->oiw, q.onbm1 = (int)f->ix->onb - 1;
    q.rbnd = f->ix->pad - 1; /* interval k is (pad[k - 1], pad[k]] */
  }
  return q;
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
/* ---- four-lane queries: lanes of r (>= 0 or NAN), px, py; `in` (inside)
 * as the result, `ok` (answerable: RTF_RAYPASS_REFUSED where not) through
 * *ok. Multiplies and adds stay separate (no contraction), so each lane's
 * answer is the one-ray query's. ---- */

/* The transpose of eight rows of four floats: o_c holds element c of
 * rows 0..7 (eight float queries' fields as vectors). */
__attribute__((target("avx2"), always_inline)) static inline void rp_transpose8x4f(
    const __m128 v[8], __m256 *o0, __m256 *o1, __m256 *o2, __m256 *o3) {
  const __m256 A0 = _mm256_set_m128(v[4], v[0]), A1 = _mm256_set_m128(v[5], v[1]),
               A2 = _mm256_set_m128(v[6], v[2]), A3 = _mm256_set_m128(v[7], v[3]);
  const __m256 t0 = _mm256_unpacklo_ps(A0, A1), t1 = _mm256_unpackhi_ps(A0, A1),
               t2 = _mm256_unpacklo_ps(A2, A3), t3 = _mm256_unpackhi_ps(A2, A3);
  *o0 = _mm256_shuffle_ps(t0, t2, 0x44), *o1 = _mm256_shuffle_ps(t0, t2, 0xEE);
  *o2 = _mm256_shuffle_ps(t1, t3, 0x44), *o3 = _mm256_shuffle_ps(t1, t3, 0xEE);
}

/* The last k < 8 float queries of a batch padded to eight with refused ones
 * (height -1), so that a kernel of eight lanes answers them through the same
 * code as the others (an answer must not depend on a query's place in the
 * batch). */
static inline void rp_pad8f(size_t k, const float *r, const float *px, const float *py, float tr[8], float tx[8],
                            float ty[8]) {
  for (int l = 0; l < 8; l++) tr[l] = -1, tx[l] = 0, ty[l] = 0;
  memcpy(tr, r, k * sizeof(float));
  memcpy(tx, px, k * sizeof(float));
  memcpy(ty, py, k * sizeof(float));
}

/* Eight float queries' answerable lanes: a height in [0, rmax] and a
 * finite point (x, y). */
__attribute__((target("avx2"), always_inline)) static inline __m256 rp_answerable8f(__m256 R, __m256 X, __m256 Y,
                                                                                   __m256 rmax) {
  const __m256 zero = _mm256_setzero_ps(), inf = _mm256_set1_ps(INFINITY);
  const __m256 absmask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  __m256 ok = _mm256_and_ps(_mm256_cmp_ps(R, zero, _CMP_GE_OQ), _mm256_cmp_ps(R, rmax, _CMP_LE_OQ));
  ok = _mm256_and_ps(ok, _mm256_cmp_ps(_mm256_and_ps(X, absmask), inf, _CMP_LT_OQ));
  return _mm256_and_ps(ok, _mm256_cmp_ps(_mm256_and_ps(Y, absmask), inf, _CMP_LT_OQ));
}

/* The answers of eight float queries (32-bit lane masks `in`: inside; `ok`:
 * answerable) as eight bytes at out: refused unless ok, then pass or fail. */
__attribute__((target("avx2"), always_inline)) static inline void rp_store8f(uint8_t *out, __m256i in, __m256i ok) {
  const __m256i code = _mm256_blendv_epi8(_mm256_set1_epi32(RTF_RAYPASS_REFUSED),
                                          _mm256_and_si256(in, _mm256_set1_epi32(RTF_RAYPASS_PASS)), ok);
  const __m128i p16 = _mm_packs_epi32(_mm256_castsi256_si128(code), _mm256_extracti128_si256(code, 1));
  _mm_storel_epi64((__m128i *)(void *)out, _mm_packus_epi16(p16, p16));
}

/* The 4 x 4 transpose of four rows of doubles: o_c holds element c of rows
 * a, b, c, d (the lanes of four queries to the vectors of their fields). */
__attribute__((target("avx2"), always_inline)) static inline void rp_transpose4(
    __m256d a, __m256d b, __m256d c, __m256d d, __m256d *o0, __m256d *o1, __m256d *o2, __m256d *o3) {
  const __m256d t0 = _mm256_unpacklo_pd(a, b), t1 = _mm256_unpackhi_pd(a, b),
                t2 = _mm256_unpacklo_pd(c, d), t3 = _mm256_unpackhi_pd(c, d);
  *o0 = _mm256_permute2f128_pd(t0, t2, 0x20), *o1 = _mm256_permute2f128_pd(t1, t3, 0x20);
  *o2 = _mm256_permute2f128_pd(t0, t2, 0x31), *o3 = _mm256_permute2f128_pd(t1, t3, 0x31);
}

/* The last interval that four (or eight) queries shared, as its bounds
 * (lo, hi] and k: the next four, in a chunk of rays of one film point or
 * of neighbouring pixels, mostly lie in it too. None at first. Ellipses
 * and radial. */
typedef struct rp_run {
  __m256d lo, hi;
  __m128i kv; /* 4 k in every lane */
  int32_t k;
} rp_run;

__attribute__((target("avx2"), always_inline)) static inline rp_run rp_run0(void) {
  const rp_run r = {_mm256_set1_pd(INFINITY), _mm256_set1_pd(-INFINITY), _mm_setzero_si128(), 0};
  return r;
}

/* The height interval of each of four lanes, for the height-indexed
 * queries (ellipses, radial), in a loop over a chunk of queries before the
 * rest of the query (so that its arithmetic never waits on a lookup).
 * Interval k is the first position >= rc, rc the height clamped to [p0,
 * last], and holds the heights in (pad[k - 1], pad[k]] (rbnd = pad - 1,
 * pad[-1] = -inf); both methods' rows are indexed by it. cmax 0: from the index's
 * one-position buckets (rp_index_end1: ok[j] + (ot[j] < rc), two loads of
 * one index, none waiting on another); else from its buckets and cmax
 * compares (unrolled where cmax is a constant 1 or 2). Both give
 * rp_index_find's k. Compares are per lane (gathers are slower on this
 * class of processor). The four intervals to K[0..3], and *one nonzero
 * where the four share one: where they lie in run's interval, without a
 * lookup, or where the four lookups agree (that interval then becomes
 * run's). */
typedef struct rp_ivt {
  const int32_t *ok, *lo;
  const double *ot, *pad;
} rp_ivt;
static inline int32_t rp_interval_lane(rp_ivt t, int32_t j, double rc, const int cmax) {
  return cmax == 0 ? rp_index_end1(t.ok, t.ot, j, rc) : (int32_t)rp_bucket_end(t.lo, t.pad, j, rc, cmax);
}

/* cmax 0, four lanes at once: each lane's ok[j] and ot[j] loaded into a
 * vector lane, then one compare and one subtraction for the four
 * (rp_index_end1's answer; a compare per lane, with its flag moved to an
 * integer and the four joined, was 1.5x the time on this class of
 * processor). */
__attribute__((target("avx2"), always_inline)) static inline __m128i rp_index_end1_q4(const int32_t *ok,
                                                                                     const double *ot,
                                                                                     const int32_t *jl, __m256d rc) {
  const __m128d t01 = _mm_loadh_pd(_mm_load_sd(ot + jl[0]), ot + jl[1]),
                t23 = _mm_loadh_pd(_mm_load_sd(ot + jl[2]), ot + jl[3]);
  const __m256d t = _mm256_insertf128_pd(_mm256_castpd128_pd256(t01), t23, 1);
  const __m128i o = _mm_insert_epi32(
      _mm_insert_epi32(_mm_insert_epi32(_mm_cvtsi32_si128(ok[jl[0]]), ok[jl[1]], 1), ok[jl[2]], 2), ok[jl[3]], 3);
  /* the four 64-bit compares as four 32-bit masks (-1 where ot[j] < rc) */
  const __m256 lt = _mm256_castpd_ps(_mm256_cmp_pd(t, rc, _CMP_LT_OQ));
  const __m128i m =
      _mm_castps_si128(_mm_shuffle_ps(_mm256_castps256_ps128(lt), _mm256_extractf128_ps(lt, 1), 0x88));
  return _mm_sub_epi32(o, m);
}

__attribute__((target("avx2"), always_inline)) static inline void rp_interval_q4(const rp_q *f, __m256d R,
                                                                                const int cmax, int32_t *K,
                                                                                uint8_t *one, rp_run *run) {
  const __m256d p0 = _mm256_set1_pd(f->p0), last = _mm256_set1_pd(f->last);
  const __m256d rc = _mm256_min_pd(_mm256_max_pd(R, p0), last);
  const __m256d inrun = _mm256_and_pd(_mm256_cmp_pd(rc, run->lo, _CMP_GT_OQ), _mm256_cmp_pd(rc, run->hi, _CMP_LE_OQ));
  if (_mm256_movemask_pd(inrun) == 15) {
    _mm_storeu_si128((__m128i *)K, run->kv);
    *one = 1;
    return;
  }
  /* the bucket of each lane as a vector (the arithmetic the tables were
   * built with, so the same buckets) */
  const __m128i jv =
      cmax == 0 ? _mm_min_epi32(_mm256_cvttpd_epi32(_mm256_mul_pd(_mm256_sub_pd(rc, p0), _mm256_set1_pd(f->oiw))),
                                _mm_set1_epi32(f->onbm1))
                : _mm_min_epi32(_mm256_cvttpd_epi32(_mm256_mul_pd(_mm256_sub_pd(rc, p0), _mm256_set1_pd(f->iw))),
                                _mm_set1_epi32(f->nbm1));
  int32_t jl[4];
  _mm_storeu_si128((__m128i *)jl, jv);
  __m128i kv;
  if (cmax == 0) {
    kv = rp_index_end1_q4(f->ok, f->ot, jl, rc);
  } else {
    double rcl[4];
    _mm256_storeu_pd(rcl, rc);
    const rp_ivt T = {f->ok, f->lo, f->ot, f->pad};
    /* written out lane by lane: as a loop the compiler keeps it one */
    kv = _mm_setr_epi32(rp_interval_lane(T, jl[0], rcl[0], cmax), rp_interval_lane(T, jl[1], rcl[1], cmax),
                        rp_interval_lane(T, jl[2], rcl[2], cmax), rp_interval_lane(T, jl[3], rcl[3], cmax));
  }
  _mm_storeu_si128((__m128i *)K, kv);
  const int32_t k0 = _mm_cvtsi128_si32(kv);
  const int same = _mm_movemask_epi8(_mm_cmpeq_epi32(kv, _mm_shuffle_epi32(kv, 0))) == 0xffff;
  *one = (uint8_t)same;
  if (same)
    run->lo = _mm256_set1_pd(f->rbnd[k0]), run->hi = _mm256_set1_pd(f->rbnd[k0 + 1]), run->kv = kv, run->k = k0;
}

/* rp_interval_q4 for eight float heights, on the widened heights (float
 * to double is exact), so the same intervals as the double query's; *one
 * is 1 where the eight share one (run's without a lookup, or the same from
 * eight lookups, which then becomes run's). */
__attribute__((target("avx2"), always_inline)) static inline void rp_interval_q8f(const rp_q *f, __m256 R,
                                                                                 const int cmax, int32_t *K,
                                                                                 uint8_t *one, rp_run *run) {
  const __m256d p0 = _mm256_set1_pd(f->p0), last = _mm256_set1_pd(f->last);
  const __m256d rc0 = _mm256_min_pd(_mm256_max_pd(_mm256_cvtps_pd(_mm256_castps256_ps128(R)), p0), last),
                rc1 = _mm256_min_pd(_mm256_max_pd(_mm256_cvtps_pd(_mm256_extractf128_ps(R, 1)), p0), last);
  if (_mm256_movemask_pd(_mm256_and_pd(
          _mm256_and_pd(_mm256_cmp_pd(rc0, run->lo, _CMP_GT_OQ), _mm256_cmp_pd(rc0, run->hi, _CMP_LE_OQ)),
          _mm256_and_pd(_mm256_cmp_pd(rc1, run->lo, _CMP_GT_OQ), _mm256_cmp_pd(rc1, run->hi, _CMP_LE_OQ)))) == 15) {
    _mm256_storeu_si256((__m256i *)K, _mm256_set1_epi32(run->k));
    *one = 1;
    return;
  }
  const __m256d iw = _mm256_set1_pd(cmax == 0 ? f->oiw : f->iw);
  const __m128i jmax = _mm_set1_epi32(cmax == 0 ? f->onbm1 : f->nbm1);
  int32_t jl[8];
  _mm_storeu_si128((__m128i *)jl, _mm_min_epi32(_mm256_cvttpd_epi32(_mm256_mul_pd(_mm256_sub_pd(rc0, p0), iw)), jmax));
  _mm_storeu_si128((__m128i *)(jl + 4),
                   _mm_min_epi32(_mm256_cvttpd_epi32(_mm256_mul_pd(_mm256_sub_pd(rc1, p0), iw)), jmax));
  __m256i kv;
  if (cmax == 0) {
    kv = _mm256_set_m128i(rp_index_end1_q4(f->ok, f->ot, jl + 4, rc1), rp_index_end1_q4(f->ok, f->ot, jl, rc0));
    _mm256_storeu_si256((__m256i *)K, kv);
  } else {
    double rcl[8];
    _mm256_storeu_pd(rcl, rc0);
    _mm256_storeu_pd(rcl + 4, rc1);
    const rp_ivt T = {f->ok, f->lo, f->ot, f->pad};
    /* written out lane by lane: as a loop GCC kept it one */
    K[0] = rp_interval_lane(T, jl[0], rcl[0], cmax);
    K[1] = rp_interval_lane(T, jl[1], rcl[1], cmax);
    K[2] = rp_interval_lane(T, jl[2], rcl[2], cmax);
    K[3] = rp_interval_lane(T, jl[3], rcl[3], cmax);
    K[4] = rp_interval_lane(T, jl[4], rcl[4], cmax);
    K[5] = rp_interval_lane(T, jl[5], rcl[5], cmax);
    K[6] = rp_interval_lane(T, jl[6], rcl[6], cmax);
    K[7] = rp_interval_lane(T, jl[7], rcl[7], cmax);
    kv = _mm256_loadu_si256((const __m256i *)K);
  }
  const int32_t k0 = _mm256_cvtsi256_si32(kv);
  const int same = _mm256_movemask_epi8(_mm256_cmpeq_epi32(kv, _mm256_set1_epi32(k0))) == -1;
  *one = (uint8_t)same;
  if (same)
    run->lo = _mm256_set1_pd(f->rbnd[k0]), run->hi = _mm256_set1_pd(f->rbnd[k0 + 1]), run->kv = _mm_set1_epi32(k0),
    run->k = k0;
}

/* Ellipses (raypass_ellipse.c), in three parts like the radial query, each
 * over a chunk before the next: rp_interval_q4, each lane's row
 * k; rp_ellipse_q4a, each lane's row evaluated at its clamped height as one
 * vector (rx, ry, cx, cy), the four transposed (one row broadcast where the
 * four share it); rp_ellipse_q4b, pbrt's test multiplied out by rx^2 ry^2
 * (no division). */
/* Row k evaluated at clamped height rc: w + (rc - pad[k]) w'. */
__attribute__((target("avx2"), always_inline)) static inline __m256d rp_ellipse_lane(const double *pad,
                                                                                   const double *row, int32_t k,
                                                                                   double rc) {
  const double *w = row + 8 * (size_t)k;
  return _mm256_add_pd(_mm256_loadu_pd(w), _mm256_mul_pd(_mm256_set1_pd(rc - pad[k]), _mm256_loadu_pd(w + 4)));
}

/* The rows K of rp_interval_q4 (one: the four share K[0]) at the lanes'
 * clamped heights, as the vectors of rx, ry, cx, cy (to E[0..15], four
 * each): the same operations as rp_ellipse_lane where one row serves. */
__attribute__((target("avx2"), always_inline)) static inline void rp_ellipse_q4a(const rp_q *f, __m256d R,
                                                                                const int32_t *K, int one,
                                                                                double *E) {
  const __m256d rc = _mm256_min_pd(_mm256_max_pd(R, _mm256_set1_pd(f->p0)), _mm256_set1_pd(f->last));
  const double *const pad = f->pad, *const row = f->row;
  if (one) {
    const double *w = row + 8 * (size_t)K[0];
    const __m256d sv = _mm256_sub_pd(rc, _mm256_set1_pd(pad[K[0]]));
    /* written out (as a loop GCC kept it one, three more instructions per
     * column) */
    _mm256_storeu_pd(E, _mm256_add_pd(_mm256_set1_pd(w[0]), _mm256_mul_pd(sv, _mm256_set1_pd(w[4]))));
    _mm256_storeu_pd(E + 4, _mm256_add_pd(_mm256_set1_pd(w[1]), _mm256_mul_pd(sv, _mm256_set1_pd(w[5]))));
    _mm256_storeu_pd(E + 8, _mm256_add_pd(_mm256_set1_pd(w[2]), _mm256_mul_pd(sv, _mm256_set1_pd(w[6]))));
    _mm256_storeu_pd(E + 12, _mm256_add_pd(_mm256_set1_pd(w[3]), _mm256_mul_pd(sv, _mm256_set1_pd(w[7]))));
    return;
  }
  double rcl[4];
  _mm256_storeu_pd(rcl, rc);
  /* written out lane by lane: as a loop the compiler keeps it one */
  const __m256d v0 = rp_ellipse_lane(pad, row, K[0], rcl[0]), v1 = rp_ellipse_lane(pad, row, K[1], rcl[1]),
                v2 = rp_ellipse_lane(pad, row, K[2], rcl[2]), v3 = rp_ellipse_lane(pad, row, K[3], rcl[3]);
  /* lanes (rx, ry, cx, cy) of rays 0..3 -> rx, ry, cx, cy of 4 rays */
  __m256d rx, ry, cx, cy;
  rp_transpose4(v0, v1, v2, v3, &rx, &ry, &cx, &cy);
  _mm256_storeu_pd(E, rx);
  _mm256_storeu_pd(E + 4, ry);
  _mm256_storeu_pd(E + 8, cx);
  _mm256_storeu_pd(E + 12, cy);
}

/* The lanes a height-indexed query answers (the others are refused): a
 * height in [0, last] and a finite point (x, y). */
__attribute__((target("avx2"), always_inline)) static inline __m256d rp_answerable4(
    __m256d R, __m256d X, __m256d Y, __m256d last) {
  const __m256d zero = _mm256_setzero_pd(), inf = _mm256_set1_pd(INFINITY);
  const __m256d absmask = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fffffffffffffffLL));
  __m256d ok = _mm256_and_pd(_mm256_cmp_pd(R, zero, _CMP_GE_OQ), _mm256_cmp_pd(R, last, _CMP_LE_OQ));
  ok = _mm256_and_pd(ok, _mm256_cmp_pd(_mm256_and_pd(X, absmask), inf, _CMP_LT_OQ));
  return _mm256_and_pd(ok, _mm256_cmp_pd(_mm256_and_pd(Y, absmask), inf, _CMP_LT_OQ));
}

/* The second half: pbrt's test multiplied out by rx^2 ry^2 (no division)
 * and the refusals, through *okp; okp NULL (a caller that reads only
 * inside and answerable together, on a height that is a square root, so
 * >= 0 or NaN): the refusals folded into the answer. Then a height beyond
 * the last (or NaN) fails the answer, and a point that is not finite fails
 * it by itself: the rows at a clamped height are finite, so its (x - cx)^2
 * ry^2 or (y - cy)^2 rx^2 is +inf or NaN and the test false. */
__attribute__((target("avx2"), always_inline)) static inline __m256d rp_ellipse_q4b(
    const rp_q *f, const double *E, __m256d R, __m256d X, __m256d Y, __m256d *okp) {
  const __m256d zero = _mm256_setzero_pd(), last = _mm256_set1_pd(f->last);
  const __m256d RX = _mm256_loadu_pd(E), RY = _mm256_loadu_pd(E + 4), CX = _mm256_loadu_pd(E + 8),
                CY = _mm256_loadu_pd(E + 12);
  const __m256d ex = _mm256_sub_pd(X, CX), ey = _mm256_sub_pd(Y, CY);
  const __m256d rx2 = _mm256_mul_pd(RX, RX), ry2 = _mm256_mul_pd(RY, RY);
  const __m256d lhs = _mm256_add_pd(_mm256_mul_pd(_mm256_mul_pd(ex, ex), ry2),
                                    _mm256_mul_pd(_mm256_mul_pd(ey, ey), rx2));
  __m256d in = _mm256_cmp_pd(lhs, _mm256_mul_pd(rx2, ry2), _CMP_LE_OQ);
  in = _mm256_and_pd(in, _mm256_cmp_pd(RX, zero, _CMP_GT_OQ));
  in = _mm256_and_pd(in, _mm256_cmp_pd(RY, zero, _CMP_GT_OQ));
  if (!okp) return _mm256_and_pd(in, _mm256_cmp_pd(R, last, _CMP_LE_OQ));
  *okp = rp_answerable4(R, X, Y, last);
  return in;
}


/* Circles (raypass_circles.c): every circle as a vector test and a mask, no
 * early exit. */
__attribute__((target("avx2"), always_inline)) static inline __m256d rp_circles_q4(
    const rp_q *f, __m256d R, __m256d X, __m256d Y, __m256d *okp) {
  const __m256d zero = _mm256_setzero_pd(), inf = _mm256_set1_pd(INFINITY);
  const __m256d absmask = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fffffffffffffffLL));
  const __m256d x2 = _mm256_mul_pd(X, X);
  __m256d in = _mm256_castsi256_pd(_mm256_set1_epi64x(-1));
  for (size_t k = 0; k < f->nc; k++) {
    const __m256d dy = _mm256_sub_pd(Y, _mm256_mul_pd(R, _mm256_set1_pd(f->cs[k])));
    in = _mm256_and_pd(in, _mm256_cmp_pd(_mm256_add_pd(x2, _mm256_mul_pd(dy, dy)),
                                         _mm256_set1_pd(f->cr2[k]), _CMP_LT_OQ));
  }
  __m256d ok = _mm256_cmp_pd(R, zero, _CMP_GE_OQ);
  ok = _mm256_and_pd(ok, _mm256_cmp_pd(_mm256_and_pd(R, absmask), inf, _CMP_LT_OQ));
  ok = _mm256_and_pd(ok, _mm256_cmp_pd(_mm256_and_pd(X, absmask), inf, _CMP_LT_OQ));
  ok = _mm256_and_pd(ok, _mm256_cmp_pd(_mm256_and_pd(Y, absmask), inf, _CMP_LT_OQ));
  *okp = ok;
  return in;
}

/* Radial (raypass_radial.c), in two halves, the first in three parts, each
 * run over a chunk of queries before the next (so that no step waits on
 * the whole chain of a query): rp_interval_q4, the height interval per lane;
 * rp_radial_q4a, its row, then as vectors the weight W, the centre, the
 * squared distance L from it and the pseudo-angle's operands; rp_radial_q4c,
 * the pseudo-angle (the one division), the direction cell and its fraction
 * F, and each lane's cell (32-bit lanes: the method's hook checks that the
 * cells fit). Second, rp_radial_q4b: each lane's cell (rho[k][j],
 * rho[k][j + 1] - rho[k][j], and the same at height k + 1: one aligned
 * four-double load from rho4) transposed, the radius bilinear in (W, F)
 * and the test squared. Row and cell come from rp_interval_q4's interval
 * (the row of interval k holds heights k - 1 to k); four queries that
 * share one take a broadcast row instead of four transposed. */
/* The rest of the first half, from the intervals K and the flag one of
 * rp_interval_q4. fold: the caller reads only inside and answerable
 * together and passes heights r >= 0 or NAN (the whole-model batch, whose
 * r is a square root): L is then made NAN where r is not answerable (NAN,
 * or beyond the last position), so that the second half's test fails
 * there and needs no mask of its own; a point that is not finite fails
 * the test by itself (L or the radius is then inf or NAN). */
__attribute__((target("avx2"), always_inline)) static inline void rp_radial_q4a(
    const rp_q *f, __m256d R, __m256d X, __m256d Y, const int32_t *K, int one, const int fold, double *Wb,
    double *Db, double *Sb, double *Lb, int32_t *off) {
  const __m256d zero = _mm256_setzero_pd(), onev = _mm256_set1_pd(1), p0 = _mm256_set1_pd(f->p0),
                last = _mm256_set1_pd(f->last), hm = _mm256_set1_pd(f->hm);
  const __m256d absmask = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fffffffffffffffLL));
  const double *const hrow = f->hrow;
  const __m256d rc = _mm256_min_pd(_mm256_max_pd(R, p0), last);
  const __m128i kv = _mm_loadu_si128((const __m128i *)K);
  __m256d P, IG, CY, DCY;
  if (one) {
    const double *const h = hrow + 4 * (size_t)K[0];
    P = _mm256_set1_pd(h[0]), IG = _mm256_set1_pd(h[1]), CY = _mm256_set1_pd(h[2]), DCY = _mm256_set1_pd(h[3]);
  } else {
    const __m256d h0 = _mm256_loadu_pd(hrow + 4 * (size_t)K[0]), h1 = _mm256_loadu_pd(hrow + 4 * (size_t)K[1]),
                  h2 = _mm256_loadu_pd(hrow + 4 * (size_t)K[2]), h3 = _mm256_loadu_pd(hrow + 4 * (size_t)K[3]);
    /* (pos, 1 / gap, cy, dcy) of rays 0..3 -> four vectors */
    rp_transpose4(h0, h1, h2, h3, &P, &IG, &CY, &DCY);
  }
  const __m256d W = _mm256_mul_pd(_mm256_sub_pd(rc, P), IG);
  const __m256d C = _mm256_add_pd(CY, _mm256_mul_pd(W, DCY));
  const __m256d dx = _mm256_and_pd(X, absmask), dy = _mm256_sub_pd(Y, C);
  const __m256d s = _mm256_add_pd(dx, _mm256_and_pd(dy, absmask));
  _mm256_storeu_pd(Db, dy);
  _mm256_storeu_pd(Sb, s);
  _mm256_storeu_pd(Wb, W);
  __m256d L = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy));
  if (fold) L = _mm256_or_pd(L, _mm256_cmp_pd(R, last, _CMP_NLE_UQ));
  _mm256_storeu_pd(Lb, L);
  /* the first double of the cells of interval k: 4 k (m - 1) */
  _mm_storeu_si128((__m128i *)off, _mm_slli_epi32(_mm_mullo_epi32(kv, _mm_set1_epi32((int)f->m - 1)), 2));
  (void)zero, (void)onev, (void)hm;
}

/* The first half's last part, over a chunk: the pseudo-angle dy / s (the
 * one division), the direction cell j and its fraction F (to Fb), and the
 * cell's first double 4 (k (m - 1) + j) (off, which holds 4 k (m - 1)). */
__attribute__((target("avx2"), always_inline)) static inline void rp_radial_q4c(const rp_q *f, const double *Db,
                                                                               const double *Sb, double *Fb,
                                                                               int32_t *off) {
  const __m256d zero = _mm256_setzero_pd(), onev = _mm256_set1_pd(1), hm = _mm256_set1_pd(f->hm);
  const __m256d dy = _mm256_loadu_pd(Db), s = _mm256_loadu_pd(Sb);
  const __m256d a = _mm256_and_pd(_mm256_cmp_pd(s, zero, _CMP_GT_OQ), _mm256_div_pd(dy, s));
  const __m256d t = _mm256_mul_pd(_mm256_add_pd(a, onev), hm);
  const __m256d tc = _mm256_and_pd(_mm256_cmp_pd(t, zero, _CMP_GT_OQ), t);
  /* the cell j = min(trunc(tc), m - 2) as a double (tc is 0 or in [0, m -
   * 1], so this is the integer's value exactly), F = t - j from it without
   * waiting for the conversions to integer and back */
  const __m256d jd = _mm256_min_pd(_mm256_round_pd(tc, _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC),
                                   _mm256_set1_pd((double)(f->m - 2)));
  _mm256_storeu_pd(Fb, _mm256_sub_pd(t, jd));
  _mm_storeu_si128((__m128i *)off,
                   _mm_add_epi32(_mm_loadu_si128((const __m128i *)off), _mm_slli_epi32(_mm256_cvttpd_epi32(jd), 2)));
}

/* okp NULL: the first half folded the refusals into L (fold), and the
 * caller asks for no mask. */
__attribute__((target("avx2"), always_inline)) static inline __m256d rp_radial_q4b(
    const rp_q *f, const double *Wb, const double *Fb, const double *Lb, const int32_t *off,
    __m256d R, __m256d X, __m256d Y, __m256d *okp) {
  const double *const rho4 = f->rho4;
  const __m256d v0 = _mm256_load_pd(rho4 + off[0]), v1 = _mm256_load_pd(rho4 + off[1]),
                v2 = _mm256_load_pd(rho4 + off[2]), v3 = _mm256_load_pd(rho4 + off[3]);
  /* (rho[k][j], its step to rho[k][j + 1], rho[k + 1][j], its step) of rays 0..3 */
  __m256d A0, D0, A1, D1;
  rp_transpose4(v0, v1, v2, v3, &A0, &D0, &A1, &D1);
  const __m256d F = _mm256_loadu_pd(Fb);
  const __m256d r0 = _mm256_add_pd(A0, _mm256_mul_pd(F, D0)), r1 = _mm256_add_pd(A1, _mm256_mul_pd(F, D1));
  const __m256d rho = _mm256_add_pd(r0, _mm256_mul_pd(_mm256_loadu_pd(Wb), _mm256_sub_pd(r1, r0)));
  const __m256d in = _mm256_cmp_pd(_mm256_loadu_pd(Lb), _mm256_mul_pd(rho, rho), _CMP_LE_OQ);
  if (okp) *okp = rp_answerable4(R, X, Y, _mm256_set1_pd(f->last));
  return in;
}

/* The mask (raypass_nnmask.c), in two halves over a chunk of queries like
 * the radial one, the one-ray query's arithmetic operation for operation
 * (no contraction into fused multiply-adds, so the answers are the same):
 * first the interval per lane (one product for evenly spaced heights, else
 * bucket and compares), each lane's interval row as two vectors
 * transposed, the node coordinates of both slices as vectors (stored per
 * quad: fractions, distance beyond the frame, offsets, weights and the
 * answerable lanes); then the four corner pairs of both slices of four
 * queries by two eight-lane loads of int16 pairs (i, i + 1), the bilinear
 * values and their weighted sum. The constants as vectors, made once
 * before a loop. */
typedef struct rp_mask_v {
  __m256d h0, hl, umax, vmax, half, iwv, iu, iv, su, sv, q, idh;
  __m128i iumax, ivmax, nuv, Sv, ni1v;
  const double *hh, *rows;
  const int32_t *lo;
  const int *g;
  int nu, cmax, uniform, nb1, ni1;
} rp_mask_v;

__attribute__((target("avx2"), always_inline)) static inline rp_mask_v rp_mask_v_of(const rp_mask_q *m) {
  const rp_mask_v v = {.h0 = _mm256_set1_pd(m->h0), .hl = _mm256_set1_pd(m->hl),
                       .umax = _mm256_set1_pd(m->nu - 1), .vmax = _mm256_set1_pd(m->nv - 1),
                       .half = _mm256_set1_pd(0.5 * (m->nv - 1)), .iwv = _mm256_set1_pd(m->iw),
                       .iu = _mm256_set1_pd(m->iu), .iv = _mm256_set1_pd(m->iv),
                       .su = _mm256_set1_pd(m->su), .sv = _mm256_set1_pd(m->sv),
                       .q = _mm256_set1_pd(m->q), .idh = _mm256_set1_pd(m->idh),
                       .iumax = _mm_set1_epi32(m->nu - 2), .ivmax = _mm_set1_epi32(m->nv - 2),
                       .nuv = _mm_set1_epi32(m->nu), .Sv = _mm_set1_epi32(m->S),
                       .ni1v = _mm_set1_epi32(m->ni1), .hh = m->h, .rows = m->row, .lo = m->lo,
                       .g = (const int *)(const void *)m->g, .nu = m->nu, .cmax = m->cmax,
                       .uniform = m->uniform, .nb1 = m->nb1, .ni1 = m->ni1};
  return v;
}

/* Per chunk: the first half's results of quad b (b a multiple of 4) at
 * fu, fv, ext, off + 2 b (both slices), wa, wb, good + b. */
typedef struct rp_mask_buf {
  double *fu, *fv, *ext, *wa, *wb, *good;
  int32_t *off;
} rp_mask_buf;

/* The interval part of the first half, shared with the float query
 * (raypass_nnmask.c), which takes its intervals, weights, centres and
 * refusals from here so that they are the double query's: per lane the
 * interval kv, the weight t, the point (x, y) about the centre (0 where
 * refused), the degeneracy flags ga, gb and the answerable lanes good
 * (the height, a finite point and the refusal radii). */
typedef struct rp_mask_i4 {
  __m128i kv;
  __m256d t, x, y, ga, gb, good;
} rp_mask_i4;

__attribute__((target("avx2"), always_inline)) static inline rp_mask_i4 rp_mask_q4i(
    const rp_mask_v *m, __m256d R, __m256d X, __m256d Y) {
  const __m256d zero = _mm256_setzero_pd(), one = _mm256_set1_pd(1), inf = _mm256_set1_pd(INFINITY);
  const __m256d absmask = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fffffffffffffffLL));
  const __m256d h0 = m->h0, hl = m->hl;
  __m256d ok = _mm256_and_pd(_mm256_cmp_pd(R, h0, _CMP_GE_OQ), _mm256_cmp_pd(R, hl, _CMP_LE_OQ));
  ok = _mm256_and_pd(ok, _mm256_cmp_pd(_mm256_and_pd(X, absmask), inf, _CMP_LT_OQ));
  ok = _mm256_and_pd(ok, _mm256_cmp_pd(_mm256_and_pd(Y, absmask), inf, _CMP_LT_OQ));
  /* fmin(fmax(r, h0), hl) as the scalar query: a NaN r becomes h0 */
  const __m256d rc = _mm256_min_pd(_mm256_max_pd(R, h0), hl);
  size_t kl[4];
  __m128i kv;
  if (m->uniform) {
    /* (size_t)((rc - h0) idh), clamped, as interval_of: the products are
     * below 2^31, so the 32-bit truncation is the same */
    kv = _mm_min_epi32(_mm256_cvttpd_epi32(_mm256_mul_pd(_mm256_sub_pd(rc, h0), m->idh)), m->ni1v);
    kl[0] = (size_t)_mm_cvtsi128_si32(kv), kl[1] = (size_t)_mm_extract_epi32(kv, 1);
    kl[2] = (size_t)_mm_extract_epi32(kv, 2), kl[3] = (size_t)_mm_extract_epi32(kv, 3);
  } else {
    const __m256d fv4 = _mm256_mul_pd(_mm256_sub_pd(rc, h0), m->iwv);
    const __m128d rlo = _mm256_castpd256_pd128(rc), rhi = _mm256_extractf128_pd(rc, 1);
    const __m128d flo = _mm256_castpd256_pd128(fv4), fhi = _mm256_extractf128_pd(fv4, 1);
    const double rcl[4] = {_mm_cvtsd_f64(rlo), _mm_cvtsd_f64(_mm_unpackhi_pd(rlo, rlo)), _mm_cvtsd_f64(rhi),
                           _mm_cvtsd_f64(_mm_unpackhi_pd(rhi, rhi))};
    const double fl[4] = {_mm_cvtsd_f64(flo), _mm_cvtsd_f64(_mm_unpackhi_pd(flo, flo)), _mm_cvtsd_f64(fhi),
                          _mm_cvtsd_f64(_mm_unpackhi_pd(fhi, fhi))};
    const size_t nb1 = (size_t)m->nb1, ni1 = (size_t)m->ni1;
    for (int l = 0; l < 4; l++) {
      size_t j = (size_t)fl[l];
      j = j < nb1 ? j : nb1;
      size_t k = (size_t)m->lo[j];
      for (int c = 0; c < m->cmax; c++) k += m->hh[k + 1] <= rcl[l];
      kl[l] = k < ni1 ? k : ni1;
    }
    kv = _mm_setr_epi32((int)kl[0], (int)kl[1], (int)kl[2], (int)kl[3]);
  }
  enum { ROW = 8 };
  const double *p0 = m->rows + ROW * kl[0], *p1 = m->rows + ROW * kl[1], *p2 = m->rows + ROW * kl[2],
               *p3 = m->rows + ROW * kl[3];
  /* the interval rows: broadcast where the four share one (rays of one
   * film point or of neighbouring pixels), else four transposed */
  __m256d c0, c1, c2, c3, c4, c5, c6, c7;
  if (_mm_movemask_epi8(_mm_cmpeq_epi32(kv, _mm_set1_epi32((int)kl[0]))) == 0xffff) {
    c0 = _mm256_set1_pd(p0[0]), c1 = _mm256_set1_pd(p0[1]), c2 = _mm256_set1_pd(p0[2]);
    c3 = _mm256_set1_pd(p0[3]), c4 = _mm256_set1_pd(p0[4]), c5 = _mm256_set1_pd(p0[5]);
    c6 = _mm256_set1_pd(p0[6]), c7 = _mm256_set1_pd(p0[7]);
  } else {
    const __m256d w0 = _mm256_loadu_pd(p0), w1 = _mm256_loadu_pd(p1), w2 = _mm256_loadu_pd(p2),
                  w3 = _mm256_loadu_pd(p3);
    rp_transpose4(w0, w1, w2, w3, &c0, &c1, &c2, &c3);
    const __m256d x0 = _mm256_loadu_pd(p0 + 4), x1 = _mm256_loadu_pd(p1 + 4), x2 = _mm256_loadu_pd(p2 + 4),
                  x3 = _mm256_loadu_pd(p3 + 4);
    rp_transpose4(x0, x1, x2, x3, &c4, &c5, &c6, &c7);
  }
  const __m256d t = _mm256_mul_pd(_mm256_sub_pd(rc, c0), c1);
  const __m256d cc = _mm256_add_pd(c2, _mm256_mul_pd(t, c3));
  const __m256d x = _mm256_and_pd(ok, _mm256_and_pd(X, absmask));
  const __m256d y = _mm256_and_pd(ok, _mm256_sub_pd(Y, cc));
  const __m256d d2 = _mm256_add_pd(_mm256_mul_pd(x, x), _mm256_mul_pd(y, y));
  const __m256d outa = _mm256_or_pd(_mm256_cmp_pd(t, one, _CMP_GE_OQ), _mm256_cmp_pd(d2, c4, _CMP_GT_OQ));
  const __m256d outb = _mm256_or_pd(_mm256_cmp_pd(t, zero, _CMP_LE_OQ), _mm256_cmp_pd(d2, c5, _CMP_GT_OQ));
  const rp_mask_i4 o = {.kv = kv, .t = t, .x = x, .y = y, .ga = c6, .gb = c7,
                        .good = _mm256_andnot_pd(_mm256_and_pd(outa, outb), ok)};
  return o;
}

__attribute__((target("avx2"), always_inline)) static inline void rp_mask_q4a(
    const rp_mask_v *m, __m256d R, __m256d X, __m256d Y, const rp_mask_buf *B, size_t b) {
  const __m256d zero = _mm256_setzero_pd(), one = _mm256_set1_pd(1), tiny = _mm256_set1_pd(1e-6);
  const __m256d absmask = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fffffffffffffffLL));
  const rp_mask_i4 I = rp_mask_q4i(m, R, X, Y);
  const __m128i kv = I.kv;
  const __m256d t = I.t, x = I.x, y = I.y, ga = I.ga, gb = I.gb, omt = _mm256_sub_pd(one, t);
  _mm256_storeu_pd(B->good + b, I.good);
  if (!_mm256_movemask_pd(_mm256_cmp_pd(_mm256_or_pd(ga, gb), zero, _CMP_NEQ_UQ))) {
    /* no degenerate slice in the four intervals (ga = gb = 0, nearly every
     * quad): the general arithmetic below gives scales 1 and weights
     * (1 - t, t) to the bit (1 + 0 (ma - 1) = 1, 1 / 1 = 1, (1 - t) + 0 (ma
     * - (1 - t)) = 1 - t with ma >= 1 - t), so both slices are read at the
     * same node coordinates: computed once, the second slice's offset one
     * slice on */
    const __m256d u = _mm256_mul_pd(x, m->iu);
    const __m256d v = _mm256_add_pd(_mm256_mul_pd(y, m->iv), m->half);
    const __m256d uc = _mm256_min_pd(_mm256_max_pd(u, zero), m->umax);
    const __m256d vc = _mm256_min_pd(_mm256_max_pd(v, zero), m->vmax);
    const __m256d ex = _mm256_add_pd(_mm256_mul_pd(_mm256_and_pd(_mm256_sub_pd(u, uc), absmask), m->su),
                                     _mm256_mul_pd(_mm256_and_pd(_mm256_sub_pd(v, vc), absmask), m->sv));
    const __m128i iu4 = _mm_min_epi32(_mm256_cvttpd_epi32(uc), m->iumax);
    const __m128i iv4 = _mm_min_epi32(_mm256_cvttpd_epi32(vc), m->ivmax);
    const __m256d fue = _mm256_sub_pd(uc, _mm256_cvtepi32_pd(iu4));
    const __m256d fve = _mm256_sub_pd(vc, _mm256_cvtepi32_pd(iv4));
    const __m128i o0 = _mm_add_epi32(_mm_add_epi32(_mm_mullo_epi32(kv, m->Sv), _mm_mullo_epi32(iv4, m->nuv)), iu4);
    _mm256_storeu_pd(B->wa + b, omt);
    _mm256_storeu_pd(B->wb + b, t);
    for (int e = 0; e < 2; e++) {
      _mm256_storeu_pd(B->fu + 2 * b + 4 * e, fue);
      _mm256_storeu_pd(B->fv + 2 * b + 4 * e, fve);
      _mm256_storeu_pd(B->ext + 2 * b + 4 * e, ex);
    }
    _mm_storeu_si128((__m128i *)(B->off + 2 * b), o0);
    _mm_storeu_si128((__m128i *)(B->off + 2 * b + 4), _mm_add_epi32(o0, m->Sv));
    return;
  }
  const __m256d ma = _mm256_max_pd(omt, tiny), mb = _mm256_max_pd(t, tiny);
  const __m256d da = _mm256_add_pd(one, _mm256_mul_pd(ga, _mm256_sub_pd(ma, one)));
  const __m256d db = _mm256_add_pd(one, _mm256_mul_pd(gb, _mm256_sub_pd(mb, one)));
  const __m256d inv = _mm256_div_pd(one, _mm256_mul_pd(da, db));
  const __m256d sc[2] = {_mm256_mul_pd(inv, db), _mm256_mul_pd(inv, da)};
  const __m256d wa = _mm256_mul_pd(_mm256_sub_pd(one, gb), _mm256_add_pd(omt, _mm256_mul_pd(ga, _mm256_sub_pd(ma, omt))));
  const __m256d wb = _mm256_mul_pd(_mm256_sub_pd(one, ga), _mm256_add_pd(t, _mm256_mul_pd(gb, _mm256_sub_pd(mb, t))));
  _mm256_storeu_pd(B->wa + b, wa);
  _mm256_storeu_pd(B->wb + b, wb);
  for (int e = 0; e < 2; e++) {
    const __m256d u = _mm256_mul_pd(_mm256_mul_pd(x, sc[e]), m->iu);
    const __m256d v = _mm256_add_pd(_mm256_mul_pd(_mm256_mul_pd(y, sc[e]), m->iv), m->half);
    /* fmin(fmax(u, 0), umax): u, v are finite here */
    const __m256d uc = _mm256_min_pd(_mm256_max_pd(u, zero), m->umax);
    const __m256d vc = _mm256_min_pd(_mm256_max_pd(v, zero), m->vmax);
    const __m256d ext = _mm256_add_pd(_mm256_mul_pd(_mm256_and_pd(_mm256_sub_pd(u, uc), absmask), m->su),
                                      _mm256_mul_pd(_mm256_and_pd(_mm256_sub_pd(v, vc), absmask), m->sv));
    const __m128i iu4 = _mm_min_epi32(_mm256_cvttpd_epi32(uc), m->iumax);
    const __m128i iv4 = _mm_min_epi32(_mm256_cvttpd_epi32(vc), m->ivmax);
    const __m128i sl = _mm_add_epi32(kv, _mm_set1_epi32(e));
    _mm256_storeu_pd(B->fu + 2 * b + 4 * e, _mm256_sub_pd(uc, _mm256_cvtepi32_pd(iu4)));
    _mm256_storeu_pd(B->fv + 2 * b + 4 * e, _mm256_sub_pd(vc, _mm256_cvtepi32_pd(iv4)));
    _mm256_storeu_pd(B->ext + 2 * b + 4 * e, ext);
    _mm_storeu_si128((__m128i *)(B->off + 2 * b + 4 * e),
                     _mm_add_epi32(_mm_add_epi32(_mm_mullo_epi32(sl, m->Sv), _mm_mullo_epi32(iv4, m->nuv)), iu4));
  }
}

/* Eight 32-bit loads at int16 offsets o[l] + d from g, as one vector:
 * scalar loads put together, which on this class of processor run faster
 * than vpgatherdd. */
__attribute__((target("avx2"), always_inline)) static inline __m256i rp_gather8(const int *g, const int32_t *o,
                                                                                int32_t d) {
  const char *const base = (const char *)(const void *)g;
  /* written out lane by lane: as a loop over a stack array the compiler
   * may keep it a loop */
  int32_t v0, v1, v2, v3, v4, v5, v6, v7;
  memcpy(&v0, base + 2 * ((ptrdiff_t)o[0] + d), 4);
  memcpy(&v1, base + 2 * ((ptrdiff_t)o[1] + d), 4);
  memcpy(&v2, base + 2 * ((ptrdiff_t)o[2] + d), 4);
  memcpy(&v3, base + 2 * ((ptrdiff_t)o[3] + d), 4);
  memcpy(&v4, base + 2 * ((ptrdiff_t)o[4] + d), 4);
  memcpy(&v5, base + 2 * ((ptrdiff_t)o[5] + d), 4);
  memcpy(&v6, base + 2 * ((ptrdiff_t)o[6] + d), 4);
  memcpy(&v7, base + 2 * ((ptrdiff_t)o[7] + d), 4);
  return _mm256_setr_epi32(v0, v1, v2, v3, v4, v5, v6, v7);
}

/* The second half for quad b: inside (phi >= 0); the answerable lanes
 * through *okp. */
__attribute__((target("avx2"), always_inline)) static inline __m256d rp_mask_q4b(
    const rp_mask_v *m, const rp_mask_buf *B, size_t b, __m256d *okp) {
  /* int16 pairs (i, i + 1) at rows j and j + 1, as 32-bit loads */
  const __m256i lo2 = rp_gather8(m->g, B->off + 2 * b, 0);
  const __m256i hi2 = rp_gather8(m->g, B->off + 2 * b, m->nu);
  const __m256i a00 = _mm256_srai_epi32(_mm256_slli_epi32(lo2, 16), 16), a01 = _mm256_srai_epi32(lo2, 16);
  const __m256i a10 = _mm256_srai_epi32(_mm256_slli_epi32(hi2, 16), 16), a11 = _mm256_srai_epi32(hi2, 16);
  __m256d ph[2];
  for (int e = 0; e < 2; e++) {
    const __m256d g00 = _mm256_cvtepi32_pd(e ? _mm256_extracti128_si256(a00, 1) : _mm256_castsi256_si128(a00));
    const __m256d g01 = _mm256_cvtepi32_pd(e ? _mm256_extracti128_si256(a01, 1) : _mm256_castsi256_si128(a01));
    const __m256d g10 = _mm256_cvtepi32_pd(e ? _mm256_extracti128_si256(a10, 1) : _mm256_castsi256_si128(a10));
    const __m256d g11 = _mm256_cvtepi32_pd(e ? _mm256_extracti128_si256(a11, 1) : _mm256_castsi256_si128(a11));
    const __m256d fue = _mm256_loadu_pd(B->fu + 2 * b + 4 * e), fve = _mm256_loadu_pd(B->fv + 2 * b + 4 * e);
    const __m256d l0 = _mm256_add_pd(g00, _mm256_mul_pd(fue, _mm256_sub_pd(g01, g00)));
    const __m256d l1 = _mm256_add_pd(g10, _mm256_mul_pd(fue, _mm256_sub_pd(g11, g10)));
    ph[e] = _mm256_sub_pd(_mm256_mul_pd(_mm256_add_pd(l0, _mm256_mul_pd(fve, _mm256_sub_pd(l1, l0))), m->q),
                          _mm256_loadu_pd(B->ext + 2 * b + 4 * e));
  }
  const __m256d phi = _mm256_add_pd(_mm256_mul_pd(_mm256_loadu_pd(B->wa + b), ph[0]),
                                    _mm256_mul_pd(_mm256_loadu_pd(B->wb + b), ph[1]));
  *okp = _mm256_loadu_pd(B->good + b);
  return _mm256_cmp_pd(phi, _mm256_setzero_pd(), _CMP_GE_OQ);
}

/* The answers of four queries (mask lanes `in`: inside; `ok`: answerable)
 * as four bytes at out: refused (RTF_RAYPASS_REFUSED) unless ok, then pass
 * or fail. */
__attribute__((target("avx2"), always_inline)) static inline void rp_store4(uint8_t *out, __m256d in,
                                                                          __m256d ok) {
  const __m256i code = _mm256_blendv_epi8(
      _mm256_set1_epi64x(RTF_RAYPASS_REFUSED),
      _mm256_and_si256(_mm256_castpd_si256(in), _mm256_set1_epi64x(RTF_RAYPASS_PASS)),
      _mm256_castpd_si256(ok));
  const __m128i d = _mm256_castsi256_si128(
      _mm256_permutevar8x32_epi32(code, _mm256_setr_epi32(0, 2, 4, 6, 0, 0, 0, 0)));
  const uint32_t wv = (uint32_t)_mm_cvtsi128_si32(_mm_shuffle_epi8(
      d, _mm_setr_epi8(0, 4, 8, 12, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1)));
  memcpy(out, &wv, 4);
}
#endif

#endif
