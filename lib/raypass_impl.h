/* raypass_impl.h: what the three ray-pass methods share privately: the method
 * table behind rtf_raypass_method and small JSON helpers. Each method keeps its
 * own state; the rtf_raypass wrapper owns it and never looks inside. */
#ifndef RTF_RAYPASS_IMPL_H
#define RTF_RAYPASS_IMPL_H

#include <jansson.h>
#include <stdint.h>
#include <string.h>

#include "raypass.h"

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
  double *pad; /* pos[0 .. n - 1], then +inf to 2 n + 2 entries */
} rp_index;

/* Room for n positions (rtf_malloc); 0 or RTF_ENOMEM. rp_index_build
 * never allocates. */
int rp_index_alloc(rp_index *x, size_t n);
void rp_index_free(rp_index *x);
/* Fill the index for pos (the n of rp_index_alloc, n >= 1). */
void rp_index_build(rp_index *x, const double *pos);

/* cmax is x->cmax, passed so that a caller can hand it as a constant. */
static inline size_t rp_index_find_c(const rp_index *x, double c, int cmax) {
  long j = (long)((c - x->pad[0]) * x->inv_width);
  if (j > (long)x->nbucket - 1) j = (long)x->nbucket - 1;
  size_t k = (size_t)x->lo[j];
  for (int q = 0; q < cmax; q++) k += x->pad[k] < c;
  return k;
}
static inline size_t rp_index_find(const rp_index *x, double c) {
  return rp_index_find_c(x, c, x->cmax);
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
/* rp_index_find for four queries at once (AVX2): rc clamped as for
 * rp_index_find, the answers as four 32-bit lanes; the same buckets and
 * compares, so the same k. */
__attribute__((target("avx2"))) static inline __m128i rp_index_find4(const rp_index *x, __m256d rc,
                                                                     int cmax) {
  const __m128i j = _mm_min_epi32(
      _mm256_cvttpd_epi32(_mm256_mul_pd(_mm256_sub_pd(rc, _mm256_set1_pd(x->pad[0])),
                                        _mm256_set1_pd(x->inv_width))),
      _mm_set1_epi32((int)x->nbucket - 1));
  __m128i k = _mm_i32gather_epi32(x->lo, j, 4);
  const __m256i lo32 = _mm256_setr_epi32(0, 2, 4, 6, 0, 0, 0, 0);
  for (int q = 0; q < cmax; q++) {
    const __m256d below = _mm256_cmp_pd(_mm256_i32gather_pd(x->pad, k, 8), rc, _CMP_LT_OQ);
    /* the 64-bit masks (-1 where pad[k] < rc) as 32-bit lanes, subtracted */
    k = _mm_sub_epi32(k, _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(below), lo32)));
  }
  return k;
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
