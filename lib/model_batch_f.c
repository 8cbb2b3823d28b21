/* model_batch_f.c: rtf_model_apply_batch_f, the whole model in single
 * precision as pbrt-v4 evaluates it by default (Float = float): input plane,
 * rotation, domain, ray-pass, polynomials (rtf_polyeval_batch_f, float
 * coefficients) and direction, every operation in float, eight rays to an
 * AVX2 vector. Invariant: the same steps and statuses as
 * rtf_model_apply_batch, with float rounding (a ray near an edge may get the
 * other status); rtf_eval reports what that costs against the exact lens.
 *
 * Per block of BLK rays: one loop for the inputs and the domain, the ray-pass
 * query in float, a compaction of the passing rays, the polynomials on them,
 * one loop expanding back (gathering each ray's values through its compact
 * index) with the direction and rotation, and one for the status bytes
 * (on AVX2 the expanding loop writes them itself). The loops have no calls
 * and no branches on values, so the compiler vectorises them (an AVX2 clone
 * is chosen at load time where the processor has it). */
#include "model.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

enum { BLK = 256, SLACK = 8, NARR = 18 };

/* The block's arrays in the workspace, each WS_STRIDE floats after the
 * last whatever the rays per call, so that the passes reach all of them
 * from one pointer at constant offsets (as model_batch.c): the per-ray
 * values, the domain's codes, compact indices and statuses (int32), the
 * ray-pass answers (bytes), the compacted inputs and four polynomial
 * outputs; the other two outputs take px and py, free by then. */
enum { WS_STRIDE = BLK + SLACK };
enum { F_R, F_DXR, F_DYR, F_UX, F_UY, F_PX, F_PY, F_PRE, F_MAP, F_CODE, F_CLS, F_CR, F_CDX, F_CDY, F_V };
_Static_assert(F_V + 4 == NARR, "workspace arrays");
#define FA(W, k) ((W) + (size_t)(k) * WS_STRIDE)
/* The array of polynomial output o (RTF_OUT_*). */
static inline size_t out_array(int o) { return o < 4 ? (size_t)(F_V + o) : o == 4 ? F_PX : F_PY; }

size_t rtf_model_workspace_size_f(size_t n) {
  (void)n;
  return NARR * WS_STRIDE;
}

/* GCC's cost model at -O2 declines these loops; omp simd (OpenMP is on in
 * this build) vouches for them. */
#ifdef _OPENMP
#define SIMD _Pragma("omp simd")
#else
#define SIMD
#endif

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define WIDE_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define WIDE_CLONES
#endif

typedef struct fconsts {
  float zin, hmax, dx0, dx1, dy0, dy1, pd, thick, zc;
} fconsts;

/* Inputs, rotation, domain and backward flags (pre: 0, 2 refused, 3
 * backward), and the crossing of the ray-pass plane. */
WIDE_CLONES
static void pass_in(const fconsts *c, size_t n, const float *restrict ox, const float *restrict oy,
                    const float *restrict oz, const float *restrict dx, const float *restrict dy,
                    const float *restrict dz, float *restrict W) {
  const float zin = c->zin, hmax = c->hmax, dx0 = c->dx0, dx1 = c->dx1, dy0 = c->dy0,
              dy1 = c->dy1, pd = c->pd;
  float *const r = FA(W, F_R), *const dxr = FA(W, F_DXR), *const dyr = FA(W, F_DYR), *const ux = FA(W, F_UX),
              *const uy = FA(W, F_UY), *const px = FA(W, F_PX), *const py = FA(W, F_PY);
  int32_t *const pre = (int32_t *)FA(W, F_PRE);
  SIMD
  for (size_t i = 0; i < n; i++) {
    const float idz = 1.0f / dz[i], t = (zin - oz[i]) * idz;
    const float x = ox[i] + t * dx[i], y = oy[i] + t * dy[i];
    const float rr = sqrtf(x * x + y * y), ir = 1.0f / rr;
    const int on = rr > 0;
    const float a = on ? x * ir : 1.0f, b = on ? y * ir : 0.0f; /* pbrt-v4's turn on the axis */
    const float xr = dx[i] * b - dy[i] * a, yr = dx[i] * a + dy[i] * b;
    const int outside = (rr > hmax) | (xr < dx0) | (xr > dx1) | (yr < dy0) | (yr > dy1);
    pre[i] = !(dz[i] > 0) ? RTF_MODEL_BACKWARD : outside ? RTF_MODEL_REFUSED : RTF_MODEL_PASS;
    r[i] = rr, dxr[i] = xr, dyr[i] = yr, ux[i] = a, uy[i] = b;
    const float q = pd * idz;
    px[i] = q * xr;
    py[i] = rr + q * yr;
  }
}

/* The directions and rotation back, through each ray's compact index (a
 * NAN slot for rays that do not pass), and the status. */
WIDE_CLONES
static void pass_out(const fconsts *c, size_t n, const int32_t *restrict map,
                     const float *restrict vx, const float *restrict vy,
                     const float *restrict vz, const float *restrict vdx,
                     const float *restrict vdy, const float *restrict vdz, int use_dz,
                     const float *restrict ux, const float *restrict uy,
                     const int32_t *restrict pre, const uint8_t *restrict cls,
                     float *restrict Ox, float *restrict Oy, float *restrict Oz,
                     float *restrict Dx, float *restrict Dy, float *restrict Dz,
                     int32_t *restrict code) {
  const float thick = c->thick, zc = c->zc;
#define OUT_BODY(...)                                                                     \
  for (size_t i = 0; i < n; i++) {                                                        \
    const int32_t j = map[i];                                                             \
    const int pass = j >= 0;                                                              \
    const int32_t jj = pass ? j : 0;                                                      \
    float odx = vdx[jj], ody = vdy[jj], odz;                                              \
    int ok;                                                                               \
    __VA_ARGS__                                                                           \
    const float a = ux[i], b = uy[i], x = vx[jj], y = vy[jj];                            \
    const int put = pass & ok; /* a refused direction gets NAN too */                     \
    Ox[i] = put ? x * b + y * a : NAN;                                                    \
    Oy[i] = put ? -x * a + y * b : NAN;                                                   \
    Dx[i] = put ? odx * b + ody * a : NAN;                                                \
    Dy[i] = put ? -odx * a + ody * b : NAN;                                               \
    Dz[i] = put ? odz : NAN;                                                              \
    const int32_t p = pre[i];                                                             \
    code[i] = p ? p                                                                       \
            : cls[i] != RTF_RAYPASS_PASS ? RTF_MODEL_VIGNETTED                            \
            : ok ? RTF_MODEL_PASS : RTF_MODEL_REFUSED;                                    \
  }
  if (use_dz) {
    SIMD
    OUT_BODY({
      const float q = 1.0f - odx * odx - ody * ody;
      ok = q >= 0;
      odz = sqrtf(fabsf(q));
      odz = vdz[jj] < 0 ? -odz : odz; /* pbrt-v4: the sign of the dz polynomial */
    })
  } else {
    SIMD
    OUT_BODY({
      const float q = 1.0f - odx * odx - ody * ody;
      ok = q >= 0; /* no unit direction: never invent one */
      odz = sqrtf(fabsf(q));
    })
  }
#undef OUT_BODY
  if (vz) {
    SIMD
    for (size_t i = 0; i < n; i++)
      Oz[i] = code[i] == RTF_MODEL_PASS ? thick + vz[map[i] >= 0 ? map[i] : 0] : NAN;
  } else {
    SIMD
    for (size_t i = 0; i < n; i++) Oz[i] = code[i] == RTF_MODEL_PASS ? zc : NAN;
  }
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define HAVE_AVX2_F 1
/* Expansion of eight lanes: lane l of mask m takes compact element
 * popcount(m & ((1 << l) - 1)). */
static const uint8_t expand8[256][8] = {
    {0,0,0,0,0,0,0,0}, {0,0,0,0,0,0,0,0}, {0,0,0,0,0,0,0,0}, {0,1,0,0,0,0,0,0}, {0,0,0,0,0,0,0,0}, {0,0,1,0,0,0,0,0}, {0,0,1,0,0,0,0,0}, {0,1,2,0,0,0,0,0},
    {0,0,0,0,0,0,0,0}, {0,0,0,1,0,0,0,0}, {0,0,0,1,0,0,0,0}, {0,1,0,2,0,0,0,0}, {0,0,0,1,0,0,0,0}, {0,0,1,2,0,0,0,0}, {0,0,1,2,0,0,0,0}, {0,1,2,3,0,0,0,0},
    {0,0,0,0,0,0,0,0}, {0,0,0,0,1,0,0,0}, {0,0,0,0,1,0,0,0}, {0,1,0,0,2,0,0,0}, {0,0,0,0,1,0,0,0}, {0,0,1,0,2,0,0,0}, {0,0,1,0,2,0,0,0}, {0,1,2,0,3,0,0,0},
    {0,0,0,0,1,0,0,0}, {0,0,0,1,2,0,0,0}, {0,0,0,1,2,0,0,0}, {0,1,0,2,3,0,0,0}, {0,0,0,1,2,0,0,0}, {0,0,1,2,3,0,0,0}, {0,0,1,2,3,0,0,0}, {0,1,2,3,4,0,0,0},
    {0,0,0,0,0,0,0,0}, {0,0,0,0,0,1,0,0}, {0,0,0,0,0,1,0,0}, {0,1,0,0,0,2,0,0}, {0,0,0,0,0,1,0,0}, {0,0,1,0,0,2,0,0}, {0,0,1,0,0,2,0,0}, {0,1,2,0,0,3,0,0},
    {0,0,0,0,0,1,0,0}, {0,0,0,1,0,2,0,0}, {0,0,0,1,0,2,0,0}, {0,1,0,2,0,3,0,0}, {0,0,0,1,0,2,0,0}, {0,0,1,2,0,3,0,0}, {0,0,1,2,0,3,0,0}, {0,1,2,3,0,4,0,0},
    {0,0,0,0,0,1,0,0}, {0,0,0,0,1,2,0,0}, {0,0,0,0,1,2,0,0}, {0,1,0,0,2,3,0,0}, {0,0,0,0,1,2,0,0}, {0,0,1,0,2,3,0,0}, {0,0,1,0,2,3,0,0}, {0,1,2,0,3,4,0,0},
    {0,0,0,0,1,2,0,0}, {0,0,0,1,2,3,0,0}, {0,0,0,1,2,3,0,0}, {0,1,0,2,3,4,0,0}, {0,0,0,1,2,3,0,0}, {0,0,1,2,3,4,0,0}, {0,0,1,2,3,4,0,0}, {0,1,2,3,4,5,0,0},
    {0,0,0,0,0,0,0,0}, {0,0,0,0,0,0,1,0}, {0,0,0,0,0,0,1,0}, {0,1,0,0,0,0,2,0}, {0,0,0,0,0,0,1,0}, {0,0,1,0,0,0,2,0}, {0,0,1,0,0,0,2,0}, {0,1,2,0,0,0,3,0},
    {0,0,0,0,0,0,1,0}, {0,0,0,1,0,0,2,0}, {0,0,0,1,0,0,2,0}, {0,1,0,2,0,0,3,0}, {0,0,0,1,0,0,2,0}, {0,0,1,2,0,0,3,0}, {0,0,1,2,0,0,3,0}, {0,1,2,3,0,0,4,0},
    {0,0,0,0,0,0,1,0}, {0,0,0,0,1,0,2,0}, {0,0,0,0,1,0,2,0}, {0,1,0,0,2,0,3,0}, {0,0,0,0,1,0,2,0}, {0,0,1,0,2,0,3,0}, {0,0,1,0,2,0,3,0}, {0,1,2,0,3,0,4,0},
    {0,0,0,0,1,0,2,0}, {0,0,0,1,2,0,3,0}, {0,0,0,1,2,0,3,0}, {0,1,0,2,3,0,4,0}, {0,0,0,1,2,0,3,0}, {0,0,1,2,3,0,4,0}, {0,0,1,2,3,0,4,0}, {0,1,2,3,4,0,5,0},
    {0,0,0,0,0,0,1,0}, {0,0,0,0,0,1,2,0}, {0,0,0,0,0,1,2,0}, {0,1,0,0,0,2,3,0}, {0,0,0,0,0,1,2,0}, {0,0,1,0,0,2,3,0}, {0,0,1,0,0,2,3,0}, {0,1,2,0,0,3,4,0},
    {0,0,0,0,0,1,2,0}, {0,0,0,1,0,2,3,0}, {0,0,0,1,0,2,3,0}, {0,1,0,2,0,3,4,0}, {0,0,0,1,0,2,3,0}, {0,0,1,2,0,3,4,0}, {0,0,1,2,0,3,4,0}, {0,1,2,3,0,4,5,0},
    {0,0,0,0,0,1,2,0}, {0,0,0,0,1,2,3,0}, {0,0,0,0,1,2,3,0}, {0,1,0,0,2,3,4,0}, {0,0,0,0,1,2,3,0}, {0,0,1,0,2,3,4,0}, {0,0,1,0,2,3,4,0}, {0,1,2,0,3,4,5,0},
    {0,0,0,0,1,2,3,0}, {0,0,0,1,2,3,4,0}, {0,0,0,1,2,3,4,0}, {0,1,0,2,3,4,5,0}, {0,0,0,1,2,3,4,0}, {0,0,1,2,3,4,5,0}, {0,0,1,2,3,4,5,0}, {0,1,2,3,4,5,6,0},
    {0,0,0,0,0,0,0,0}, {0,0,0,0,0,0,0,1}, {0,0,0,0,0,0,0,1}, {0,1,0,0,0,0,0,2}, {0,0,0,0,0,0,0,1}, {0,0,1,0,0,0,0,2}, {0,0,1,0,0,0,0,2}, {0,1,2,0,0,0,0,3},
    {0,0,0,0,0,0,0,1}, {0,0,0,1,0,0,0,2}, {0,0,0,1,0,0,0,2}, {0,1,0,2,0,0,0,3}, {0,0,0,1,0,0,0,2}, {0,0,1,2,0,0,0,3}, {0,0,1,2,0,0,0,3}, {0,1,2,3,0,0,0,4},
    {0,0,0,0,0,0,0,1}, {0,0,0,0,1,0,0,2}, {0,0,0,0,1,0,0,2}, {0,1,0,0,2,0,0,3}, {0,0,0,0,1,0,0,2}, {0,0,1,0,2,0,0,3}, {0,0,1,0,2,0,0,3}, {0,1,2,0,3,0,0,4},
    {0,0,0,0,1,0,0,2}, {0,0,0,1,2,0,0,3}, {0,0,0,1,2,0,0,3}, {0,1,0,2,3,0,0,4}, {0,0,0,1,2,0,0,3}, {0,0,1,2,3,0,0,4}, {0,0,1,2,3,0,0,4}, {0,1,2,3,4,0,0,5},
    {0,0,0,0,0,0,0,1}, {0,0,0,0,0,1,0,2}, {0,0,0,0,0,1,0,2}, {0,1,0,0,0,2,0,3}, {0,0,0,0,0,1,0,2}, {0,0,1,0,0,2,0,3}, {0,0,1,0,0,2,0,3}, {0,1,2,0,0,3,0,4},
    {0,0,0,0,0,1,0,2}, {0,0,0,1,0,2,0,3}, {0,0,0,1,0,2,0,3}, {0,1,0,2,0,3,0,4}, {0,0,0,1,0,2,0,3}, {0,0,1,2,0,3,0,4}, {0,0,1,2,0,3,0,4}, {0,1,2,3,0,4,0,5},
    {0,0,0,0,0,1,0,2}, {0,0,0,0,1,2,0,3}, {0,0,0,0,1,2,0,3}, {0,1,0,0,2,3,0,4}, {0,0,0,0,1,2,0,3}, {0,0,1,0,2,3,0,4}, {0,0,1,0,2,3,0,4}, {0,1,2,0,3,4,0,5},
    {0,0,0,0,1,2,0,3}, {0,0,0,1,2,3,0,4}, {0,0,0,1,2,3,0,4}, {0,1,0,2,3,4,0,5}, {0,0,0,1,2,3,0,4}, {0,0,1,2,3,4,0,5}, {0,0,1,2,3,4,0,5}, {0,1,2,3,4,5,0,6},
    {0,0,0,0,0,0,0,1}, {0,0,0,0,0,0,1,2}, {0,0,0,0,0,0,1,2}, {0,1,0,0,0,0,2,3}, {0,0,0,0,0,0,1,2}, {0,0,1,0,0,0,2,3}, {0,0,1,0,0,0,2,3}, {0,1,2,0,0,0,3,4},
    {0,0,0,0,0,0,1,2}, {0,0,0,1,0,0,2,3}, {0,0,0,1,0,0,2,3}, {0,1,0,2,0,0,3,4}, {0,0,0,1,0,0,2,3}, {0,0,1,2,0,0,3,4}, {0,0,1,2,0,0,3,4}, {0,1,2,3,0,0,4,5},
    {0,0,0,0,0,0,1,2}, {0,0,0,0,1,0,2,3}, {0,0,0,0,1,0,2,3}, {0,1,0,0,2,0,3,4}, {0,0,0,0,1,0,2,3}, {0,0,1,0,2,0,3,4}, {0,0,1,0,2,0,3,4}, {0,1,2,0,3,0,4,5},
    {0,0,0,0,1,0,2,3}, {0,0,0,1,2,0,3,4}, {0,0,0,1,2,0,3,4}, {0,1,0,2,3,0,4,5}, {0,0,0,1,2,0,3,4}, {0,0,1,2,3,0,4,5}, {0,0,1,2,3,0,4,5}, {0,1,2,3,4,0,5,6},
    {0,0,0,0,0,0,1,2}, {0,0,0,0,0,1,2,3}, {0,0,0,0,0,1,2,3}, {0,1,0,0,0,2,3,4}, {0,0,0,0,0,1,2,3}, {0,0,1,0,0,2,3,4}, {0,0,1,0,0,2,3,4}, {0,1,2,0,0,3,4,5},
    {0,0,0,0,0,1,2,3}, {0,0,0,1,0,2,3,4}, {0,0,0,1,0,2,3,4}, {0,1,0,2,0,3,4,5}, {0,0,0,1,0,2,3,4}, {0,0,1,2,0,3,4,5}, {0,0,1,2,0,3,4,5}, {0,1,2,3,0,4,5,6},
    {0,0,0,0,0,1,2,3}, {0,0,0,0,1,2,3,4}, {0,0,0,0,1,2,3,4}, {0,1,0,0,2,3,4,5}, {0,0,0,0,1,2,3,4}, {0,0,1,0,2,3,4,5}, {0,0,1,0,2,3,4,5}, {0,1,2,0,3,4,5,6},
    {0,0,0,0,1,2,3,4}, {0,0,0,1,2,3,4,5}, {0,0,0,1,2,3,4,5}, {0,1,0,2,3,4,5,6}, {0,0,0,1,2,3,4,5}, {0,0,1,2,3,4,5,6}, {0,0,1,2,3,4,5,6}, {0,1,2,3,4,5,6,7},
};

/* pass_out on AVX2, eight rays at a time: the compacted values permuted back
 * to their lanes (vpermps through expand8), the same float arithmetic, and
 * the status bytes. One group of eight at i, its compact values from j;
 * returns the next j. The
 * tail (last) goes through the same code (an answer must not depend on a
 * ray's place in the batch): its lanes past n read the workspace's slack
 * (map marked -1 there) and write to local arrays. */
__attribute__((target("avx2,fma"), always_inline)) static inline size_t pass_out8(
    const fconsts *c, size_t n, size_t i, size_t j, const int32_t *map, const float *vx, const float *vy,
    const float *vz, const float *vdx, const float *vdy, const float *vdz, int use_dz,
    const float *ux, const float *uy, const int32_t *pre, const uint8_t *cls, float *Ox,
    float *Oy, float *Oz, float *Dx, float *Dy, float *Dz, uint8_t *status, const int last) {
  const __m256 nan = _mm256_set1_ps(NAN), one = _mm256_set1_ps(1), zero = _mm256_setzero_ps(),
               thick = _mm256_set1_ps(c->thick),
               zc = _mm256_set1_ps(c->zc);
  const __m256 absmask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  float tail[6][8];
  uint8_t tcode[8];
  float *ox = last ? tail[0] : Ox + i, *oy = last ? tail[1] : Oy + i, *oz = last ? tail[2] : Oz + i;
  float *ex = last ? tail[3] : Dx + i, *ey = last ? tail[4] : Dy + i, *ez = last ? tail[5] : Dz + i;
  uint8_t *cd = last ? tcode : status + i;
  __m256i mp = _mm256_loadu_si256((const __m256i *)(map + i));
  if (last) {
    const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    const __m256i inside = _mm256_cmpgt_epi32(_mm256_set1_epi32((int)(n - i)), lane);
    mp = _mm256_blendv_epi8(_mm256_set1_epi32(-1), mp, inside);
  }
  const __m256 keep = _mm256_castsi256_ps(_mm256_cmpgt_epi32(mp, _mm256_set1_epi32(-1)));
  const int m = _mm256_movemask_ps(keep);
  const __m256i L = _mm256_cvtepu8_epi32(_mm_loadl_epi64((const __m128i *)expand8[m]));
#define EXPAND(p) _mm256_permutevar8x32_ps(_mm256_loadu_ps((p) + j), L)
  /* pbrt-v4's rule: dz from the unit length, the sign of the dz
   * polynomial where there is one */
  const __m256 odx = EXPAND(vdx), ody = EXPAND(vdy);
  const __m256 q = _mm256_fnmadd_ps(ody, ody, _mm256_fnmadd_ps(odx, odx, one));
  const __m256 ok = _mm256_cmp_ps(q, zero, _CMP_GE_OQ);
  __m256 odz = _mm256_sqrt_ps(_mm256_and_ps(q, absmask));
  if (use_dz) {
    const __m256 neg = _mm256_cmp_ps(EXPAND(vdz), zero, _CMP_LT_OQ);
    odz = _mm256_blendv_ps(odz, _mm256_sub_ps(zero, odz), neg);
  }
  const __m256 a = _mm256_loadu_ps(ux + i), b = _mm256_loadu_ps(uy + i);
  const __m256 x = EXPAND(vx), y = EXPAND(vy);
  const __m256 z = vz ? _mm256_add_ps(thick, EXPAND(vz)) : zc;
#undef EXPAND
  /* a passing ray whose direction is refused gets NAN too */
  const __m256 put = _mm256_and_ps(keep, ok);
  _mm256_storeu_ps(ox, _mm256_blendv_ps(nan, _mm256_fmadd_ps(x, b, _mm256_mul_ps(y, a)), put));
  _mm256_storeu_ps(oy, _mm256_blendv_ps(nan, _mm256_fmsub_ps(y, b, _mm256_mul_ps(x, a)), put));
  _mm256_storeu_ps(oz, _mm256_blendv_ps(nan, z, put));
  _mm256_storeu_ps(ex, _mm256_blendv_ps(nan, _mm256_fmadd_ps(odx, b, _mm256_mul_ps(ody, a)), put));
  _mm256_storeu_ps(ey, _mm256_blendv_ps(nan, _mm256_fmsub_ps(ody, b, _mm256_mul_ps(odx, a)), put));
  _mm256_storeu_ps(ez, _mm256_blendv_ps(nan, odz, put));
  /* status: pre where set, else vignetted, else refused where the
   * direction was, else pass */
  const __m256i P = _mm256_loadu_si256((const __m256i *)(pre + i));
  const __m256i C = _mm256_cvtepu8_epi32(_mm_loadl_epi64((const __m128i *)(cls + i)));
  const __m256i vig = _mm256_andnot_si256(_mm256_cmpeq_epi32(C, _mm256_set1_epi32(RTF_RAYPASS_PASS)),
                                          _mm256_set1_epi32(RTF_MODEL_VIGNETTED));
  const __m256i ref = _mm256_andnot_si256(_mm256_castps_si256(ok), _mm256_set1_epi32(RTF_MODEL_REFUSED));
  const __m256i after = _mm256_blendv_epi8(ref, vig, _mm256_cmpgt_epi32(vig, _mm256_setzero_si256()));
  const __m256i st = _mm256_blendv_epi8(after, P, _mm256_cmpgt_epi32(P, _mm256_setzero_si256()));
  /* as eight bytes (every code fits one) */
  const __m128i p16 = _mm_packs_epi32(_mm256_castsi256_si128(st), _mm256_extracti128_si256(st, 1));
  _mm_storel_epi64((__m128i *)(void *)cd, _mm_packus_epi16(p16, p16));
  if (last) {
    const size_t t = n - i;
    memcpy(Ox + i, tail[0], t * sizeof(float)), memcpy(Oy + i, tail[1], t * sizeof(float));
    memcpy(Oz + i, tail[2], t * sizeof(float)), memcpy(Dx + i, tail[3], t * sizeof(float));
    memcpy(Dy + i, tail[4], t * sizeof(float)), memcpy(Dz + i, tail[5], t * sizeof(float));
    memcpy(status + i, tcode, t);
  }
  return j + (size_t)__builtin_popcount((unsigned)m);
}

/* The whole groups of eight, then the tail, so that no step of the loop
 * tests for it. */
__attribute__((target("avx2,fma"))) static void pass_out_avx2(const fconsts *c, size_t n, const float *W,
                                                              int has_z, int use_dz, float *Ox, float *Oy,
                                                              float *Oz, float *Dx, float *Dy, float *Dz,
                                                              uint8_t *status) {
  const int32_t *const map = (const int32_t *)FA(W, F_MAP), *const pre = (const int32_t *)FA(W, F_PRE);
  const uint8_t *const cls = (const uint8_t *)FA(W, F_CLS);
  const float *const ux = FA(W, F_UX), *const uy = FA(W, F_UY);
  const float *const vx = FA(W, out_array(RTF_OUT_X)), *const vy = FA(W, out_array(RTF_OUT_Y)),
              *const vdx = FA(W, out_array(RTF_OUT_DX)), *const vdy = FA(W, out_array(RTF_OUT_DY));
  const float *const vz = has_z ? FA(W, out_array(RTF_OUT_Z)) : NULL;
  const float *const vdz = use_dz ? FA(W, out_array(RTF_OUT_DZ)) : NULL;
  size_t i = 0, j = 0;
  for (; i + 8 <= n; i += 8)
    j = pass_out8(c, n, i, j, map, vx, vy, vz, vdx, vdy, vdz, use_dz, ux, uy, pre, cls, Ox, Oy, Oz, Dx, Dy, Dz,
                  status, 0);
  if (i < n)
    pass_out8(c, n, i, j, map, vx, vy, vz, vdx, vdy, vdz, use_dz, ux, uy, pre, cls, Ox, Oy, Oz, Dx, Dy, Dz,
              status, 1);
}
/* The compaction of the rays that pass so far, eight at a time: the
 * passing lanes left-packed by vpermps through pack8 (lane i of mask m's
 * row: the i-th set bit of m) and their compact indices j + the rank of
 * each lane among the passing ones (expand8's row of the same mask), -1
 * elsewhere. Only data move: the same values as the scalar loop. Returns
 * the passing count. */
static const uint8_t pack8[256][8] = {
    {0,0,0,0,0,0,0,0}, {0,0,0,0,0,0,0,0}, {1,0,0,0,0,0,0,0}, {0,1,0,0,0,0,0,0}, {2,0,0,0,0,0,0,0}, {0,2,0,0,0,0,0,0}, {1,2,0,0,0,0,0,0}, {0,1,2,0,0,0,0,0},
    {3,0,0,0,0,0,0,0}, {0,3,0,0,0,0,0,0}, {1,3,0,0,0,0,0,0}, {0,1,3,0,0,0,0,0}, {2,3,0,0,0,0,0,0}, {0,2,3,0,0,0,0,0}, {1,2,3,0,0,0,0,0}, {0,1,2,3,0,0,0,0},
    {4,0,0,0,0,0,0,0}, {0,4,0,0,0,0,0,0}, {1,4,0,0,0,0,0,0}, {0,1,4,0,0,0,0,0}, {2,4,0,0,0,0,0,0}, {0,2,4,0,0,0,0,0}, {1,2,4,0,0,0,0,0}, {0,1,2,4,0,0,0,0},
    {3,4,0,0,0,0,0,0}, {0,3,4,0,0,0,0,0}, {1,3,4,0,0,0,0,0}, {0,1,3,4,0,0,0,0}, {2,3,4,0,0,0,0,0}, {0,2,3,4,0,0,0,0}, {1,2,3,4,0,0,0,0}, {0,1,2,3,4,0,0,0},
    {5,0,0,0,0,0,0,0}, {0,5,0,0,0,0,0,0}, {1,5,0,0,0,0,0,0}, {0,1,5,0,0,0,0,0}, {2,5,0,0,0,0,0,0}, {0,2,5,0,0,0,0,0}, {1,2,5,0,0,0,0,0}, {0,1,2,5,0,0,0,0},
    {3,5,0,0,0,0,0,0}, {0,3,5,0,0,0,0,0}, {1,3,5,0,0,0,0,0}, {0,1,3,5,0,0,0,0}, {2,3,5,0,0,0,0,0}, {0,2,3,5,0,0,0,0}, {1,2,3,5,0,0,0,0}, {0,1,2,3,5,0,0,0},
    {4,5,0,0,0,0,0,0}, {0,4,5,0,0,0,0,0}, {1,4,5,0,0,0,0,0}, {0,1,4,5,0,0,0,0}, {2,4,5,0,0,0,0,0}, {0,2,4,5,0,0,0,0}, {1,2,4,5,0,0,0,0}, {0,1,2,4,5,0,0,0},
    {3,4,5,0,0,0,0,0}, {0,3,4,5,0,0,0,0}, {1,3,4,5,0,0,0,0}, {0,1,3,4,5,0,0,0}, {2,3,4,5,0,0,0,0}, {0,2,3,4,5,0,0,0}, {1,2,3,4,5,0,0,0}, {0,1,2,3,4,5,0,0},
    {6,0,0,0,0,0,0,0}, {0,6,0,0,0,0,0,0}, {1,6,0,0,0,0,0,0}, {0,1,6,0,0,0,0,0}, {2,6,0,0,0,0,0,0}, {0,2,6,0,0,0,0,0}, {1,2,6,0,0,0,0,0}, {0,1,2,6,0,0,0,0},
    {3,6,0,0,0,0,0,0}, {0,3,6,0,0,0,0,0}, {1,3,6,0,0,0,0,0}, {0,1,3,6,0,0,0,0}, {2,3,6,0,0,0,0,0}, {0,2,3,6,0,0,0,0}, {1,2,3,6,0,0,0,0}, {0,1,2,3,6,0,0,0},
    {4,6,0,0,0,0,0,0}, {0,4,6,0,0,0,0,0}, {1,4,6,0,0,0,0,0}, {0,1,4,6,0,0,0,0}, {2,4,6,0,0,0,0,0}, {0,2,4,6,0,0,0,0}, {1,2,4,6,0,0,0,0}, {0,1,2,4,6,0,0,0},
    {3,4,6,0,0,0,0,0}, {0,3,4,6,0,0,0,0}, {1,3,4,6,0,0,0,0}, {0,1,3,4,6,0,0,0}, {2,3,4,6,0,0,0,0}, {0,2,3,4,6,0,0,0}, {1,2,3,4,6,0,0,0}, {0,1,2,3,4,6,0,0},
    {5,6,0,0,0,0,0,0}, {0,5,6,0,0,0,0,0}, {1,5,6,0,0,0,0,0}, {0,1,5,6,0,0,0,0}, {2,5,6,0,0,0,0,0}, {0,2,5,6,0,0,0,0}, {1,2,5,6,0,0,0,0}, {0,1,2,5,6,0,0,0},
    {3,5,6,0,0,0,0,0}, {0,3,5,6,0,0,0,0}, {1,3,5,6,0,0,0,0}, {0,1,3,5,6,0,0,0}, {2,3,5,6,0,0,0,0}, {0,2,3,5,6,0,0,0}, {1,2,3,5,6,0,0,0}, {0,1,2,3,5,6,0,0},
    {4,5,6,0,0,0,0,0}, {0,4,5,6,0,0,0,0}, {1,4,5,6,0,0,0,0}, {0,1,4,5,6,0,0,0}, {2,4,5,6,0,0,0,0}, {0,2,4,5,6,0,0,0}, {1,2,4,5,6,0,0,0}, {0,1,2,4,5,6,0,0},
    {3,4,5,6,0,0,0,0}, {0,3,4,5,6,0,0,0}, {1,3,4,5,6,0,0,0}, {0,1,3,4,5,6,0,0}, {2,3,4,5,6,0,0,0}, {0,2,3,4,5,6,0,0}, {1,2,3,4,5,6,0,0}, {0,1,2,3,4,5,6,0},
    {7,0,0,0,0,0,0,0}, {0,7,0,0,0,0,0,0}, {1,7,0,0,0,0,0,0}, {0,1,7,0,0,0,0,0}, {2,7,0,0,0,0,0,0}, {0,2,7,0,0,0,0,0}, {1,2,7,0,0,0,0,0}, {0,1,2,7,0,0,0,0},
    {3,7,0,0,0,0,0,0}, {0,3,7,0,0,0,0,0}, {1,3,7,0,0,0,0,0}, {0,1,3,7,0,0,0,0}, {2,3,7,0,0,0,0,0}, {0,2,3,7,0,0,0,0}, {1,2,3,7,0,0,0,0}, {0,1,2,3,7,0,0,0},
    {4,7,0,0,0,0,0,0}, {0,4,7,0,0,0,0,0}, {1,4,7,0,0,0,0,0}, {0,1,4,7,0,0,0,0}, {2,4,7,0,0,0,0,0}, {0,2,4,7,0,0,0,0}, {1,2,4,7,0,0,0,0}, {0,1,2,4,7,0,0,0},
    {3,4,7,0,0,0,0,0}, {0,3,4,7,0,0,0,0}, {1,3,4,7,0,0,0,0}, {0,1,3,4,7,0,0,0}, {2,3,4,7,0,0,0,0}, {0,2,3,4,7,0,0,0}, {1,2,3,4,7,0,0,0}, {0,1,2,3,4,7,0,0},
    {5,7,0,0,0,0,0,0}, {0,5,7,0,0,0,0,0}, {1,5,7,0,0,0,0,0}, {0,1,5,7,0,0,0,0}, {2,5,7,0,0,0,0,0}, {0,2,5,7,0,0,0,0}, {1,2,5,7,0,0,0,0}, {0,1,2,5,7,0,0,0},
    {3,5,7,0,0,0,0,0}, {0,3,5,7,0,0,0,0}, {1,3,5,7,0,0,0,0}, {0,1,3,5,7,0,0,0}, {2,3,5,7,0,0,0,0}, {0,2,3,5,7,0,0,0}, {1,2,3,5,7,0,0,0}, {0,1,2,3,5,7,0,0},
    {4,5,7,0,0,0,0,0}, {0,4,5,7,0,0,0,0}, {1,4,5,7,0,0,0,0}, {0,1,4,5,7,0,0,0}, {2,4,5,7,0,0,0,0}, {0,2,4,5,7,0,0,0}, {1,2,4,5,7,0,0,0}, {0,1,2,4,5,7,0,0},
    {3,4,5,7,0,0,0,0}, {0,3,4,5,7,0,0,0}, {1,3,4,5,7,0,0,0}, {0,1,3,4,5,7,0,0}, {2,3,4,5,7,0,0,0}, {0,2,3,4,5,7,0,0}, {1,2,3,4,5,7,0,0}, {0,1,2,3,4,5,7,0},
    {6,7,0,0,0,0,0,0}, {0,6,7,0,0,0,0,0}, {1,6,7,0,0,0,0,0}, {0,1,6,7,0,0,0,0}, {2,6,7,0,0,0,0,0}, {0,2,6,7,0,0,0,0}, {1,2,6,7,0,0,0,0}, {0,1,2,6,7,0,0,0},
    {3,6,7,0,0,0,0,0}, {0,3,6,7,0,0,0,0}, {1,3,6,7,0,0,0,0}, {0,1,3,6,7,0,0,0}, {2,3,6,7,0,0,0,0}, {0,2,3,6,7,0,0,0}, {1,2,3,6,7,0,0,0}, {0,1,2,3,6,7,0,0},
    {4,6,7,0,0,0,0,0}, {0,4,6,7,0,0,0,0}, {1,4,6,7,0,0,0,0}, {0,1,4,6,7,0,0,0}, {2,4,6,7,0,0,0,0}, {0,2,4,6,7,0,0,0}, {1,2,4,6,7,0,0,0}, {0,1,2,4,6,7,0,0},
    {3,4,6,7,0,0,0,0}, {0,3,4,6,7,0,0,0}, {1,3,4,6,7,0,0,0}, {0,1,3,4,6,7,0,0}, {2,3,4,6,7,0,0,0}, {0,2,3,4,6,7,0,0}, {1,2,3,4,6,7,0,0}, {0,1,2,3,4,6,7,0},
    {5,6,7,0,0,0,0,0}, {0,5,6,7,0,0,0,0}, {1,5,6,7,0,0,0,0}, {0,1,5,6,7,0,0,0}, {2,5,6,7,0,0,0,0}, {0,2,5,6,7,0,0,0}, {1,2,5,6,7,0,0,0}, {0,1,2,5,6,7,0,0},
    {3,5,6,7,0,0,0,0}, {0,3,5,6,7,0,0,0}, {1,3,5,6,7,0,0,0}, {0,1,3,5,6,7,0,0}, {2,3,5,6,7,0,0,0}, {0,2,3,5,6,7,0,0}, {1,2,3,5,6,7,0,0}, {0,1,2,3,5,6,7,0},
    {4,5,6,7,0,0,0,0}, {0,4,5,6,7,0,0,0}, {1,4,5,6,7,0,0,0}, {0,1,4,5,6,7,0,0}, {2,4,5,6,7,0,0,0}, {0,2,4,5,6,7,0,0}, {1,2,4,5,6,7,0,0}, {0,1,2,4,5,6,7,0},
    {3,4,5,6,7,0,0,0}, {0,3,4,5,6,7,0,0}, {1,3,4,5,6,7,0,0}, {0,1,3,4,5,6,7,0}, {2,3,4,5,6,7,0,0}, {0,2,3,4,5,6,7,0}, {1,2,3,4,5,6,7,0}, {0,1,2,3,4,5,6,7},
};

__attribute__((target("avx2"))) static size_t compact_avx2(size_t n, const int32_t *pre,
                                                            const uint8_t *cls, const float *r,
                                                            const float *dxr, const float *dyr,
                                                            float *cr, float *cdx, float *cdy,
                                                            int32_t *map) {
  size_t i = 0, j = 0;
  for (; i + 8 <= n; i += 8) {
    const __m256i P = _mm256_loadu_si256((const __m256i *)(pre + i));
    const __m256i C = _mm256_cvtepu8_epi32(_mm_loadl_epi64((const __m128i *)(cls + i)));
    const __m256i pass = _mm256_and_si256(_mm256_cmpeq_epi32(P, _mm256_setzero_si256()),
                                          _mm256_cmpeq_epi32(C, _mm256_set1_epi32(RTF_RAYPASS_PASS)));
    const int m = _mm256_movemask_ps(_mm256_castsi256_ps(pass));
    const __m256i L = _mm256_cvtepu8_epi32(_mm_loadl_epi64((const __m128i *)pack8[m]));
    _mm256_storeu_ps(cr + j, _mm256_permutevar8x32_ps(_mm256_loadu_ps(r + i), L));
    _mm256_storeu_ps(cdx + j, _mm256_permutevar8x32_ps(_mm256_loadu_ps(dxr + i), L));
    _mm256_storeu_ps(cdy + j, _mm256_permutevar8x32_ps(_mm256_loadu_ps(dyr + i), L));
    const __m256i rank = _mm256_cvtepu8_epi32(_mm_loadl_epi64((const __m128i *)expand8[m]));
    _mm256_storeu_si256((__m256i *)(map + i),
                        _mm256_blendv_epi8(_mm256_set1_epi32(-1), _mm256_add_epi32(_mm256_set1_epi32((int32_t)j), rank), pass));
    j += (size_t)__builtin_popcount((unsigned)m);
  }
  for (; i < n; i++) {
    const int pass = (pre[i] == 0) & (cls[i] == RTF_RAYPASS_PASS);
    cr[j] = r[i], cdx[j] = dxr[i], cdy[j] = dyr[i];
    map[i] = pass ? (int32_t)j : -1;
    j += (size_t)pass;
  }
  return j;
}

static int have_avx2_fma(void) {
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
}
#endif

WIDE_CLONES
static void pass_status(size_t n, const int32_t *restrict code, uint8_t *restrict st) {
  SIMD
  for (size_t i = 0; i < n; i++) st[i] = (uint8_t)code[i];
}

void rtf_model_apply_batch_f(const rtf_model *m, size_t wi, const rtf_raybatch_f *in,
                             rtf_raybatch_f *out, uint8_t *status, float *ws) {
  const rtf_model_wl *w = &m->wl[wi];
  const rtf_model_domain *dm = &m->domain;
  /* rtf_model_apply's bounds widened by float rounding (about 8 units in the
   * last place), so a ray on the fitted box is not refused for a rounding;
   * NAN bounds stay NAN and never refuse. */
  const double fs = 1e-6;
  fconsts c = {.zin = (float)-m->planeoffsetinput,
               .hmax = (float)(dm->max_height * (1 + fs) + 1e-12),
               .dx0 = (float)(dm->dx[0] - fs * fabs(dm->dx[0]) - 1e-12),
               .dx1 = (float)(dm->dx[1] + fs * fabs(dm->dx[1]) + 1e-12),
               .dy0 = (float)(dm->dy[0] - fs * fabs(dm->dy[0]) - 1e-12),
               .dy1 = (float)(dm->dy[1] + fs * fabs(dm->dy[1]) + 1e-12),
               .pd = w->raypass ? (float)rtf_raypass_plane_distance(w->raypass) : 0.0f,
               .thick = (float)m->thickness,
               .zc = (float)(m->thickness + m->planeoffsetoutput)};
  const size_t n = in->n;
  float *const W = ws;
  float *r = FA(W, F_R), *dxr = FA(W, F_DXR), *dyr = FA(W, F_DYR), *ux = FA(W, F_UX), *uy = FA(W, F_UY),
        *px = FA(W, F_PX), *py = FA(W, F_PY);
  int32_t *pre = (int32_t *)FA(W, F_PRE), *map = (int32_t *)FA(W, F_MAP), *code = (int32_t *)FA(W, F_CODE);
  uint8_t *cls = (uint8_t *)FA(W, F_CLS);
  float *cr = FA(W, F_CR), *cdx = FA(W, F_CDX), *cdy = FA(W, F_CDY);
  /* compacted polynomial outputs: the evaluator's output k into the array
   * of the output it is (out_array), so that the last pass finds each at a
   * constant place */
  float *v[RTF_OUT_COUNT];
  for (int k = 0; k < RTF_OUT_COUNT; k++) v[k] = FA(W, out_array(k));
  for (int o = 0; o < RTF_OUT_COUNT; o++)
    if (w->slot[o] >= 0) v[w->slot[o]] = FA(W, out_array(o));
  const int sx = w->slot[RTF_OUT_X], sy = w->slot[RTF_OUT_Y], sz = w->slot[RTF_OUT_Z],
            sdx = w->slot[RTF_OUT_DX], sdy = w->slot[RTF_OUT_DY], sdz = w->slot[RTF_OUT_DZ];
  const int use_dz = m->use_dz_polynomial;
#ifdef HAVE_AVX2_F
  const int wide = have_avx2_fma();
#endif
  for (size_t o = 0; o < n; o += BLK) {
    const size_t nb = n - o < BLK ? n - o : BLK;
    pass_in(&c, nb, in->ox + o, in->oy + o, in->oz + o, in->dx + o, in->dy + o, in->dz + o, W);
    if (w->raypass)
      rtf_raypass_classify_batch_f(w->raypass, nb, r, px, py, cls);
    else
      memset(cls, RTF_RAYPASS_PASS, nb);
    size_t j = 0;
#ifdef HAVE_AVX2_F
    if (wide)
      j = compact_avx2(nb, pre, cls, r, dxr, dyr, cr, cdx, cdy, map);
    else
#endif
      for (size_t i = 0; i < nb; i++) {
        const int pass = (pre[i] == 0) & (cls[i] == RTF_RAYPASS_PASS);
        cr[j] = r[i], cdx[j] = dxr[i], cdy[j] = dyr[i];
        map[i] = pass ? (int32_t)j : -1;
        j += (size_t)pass;
      }
    if (j) rtf_polyeval_batch_f(w->ev, j, cr, cdx, cdy, v);
#ifdef HAVE_AVX2_F
    if (wide) {
      pass_out_avx2(&c, nb, W, sz >= 0, use_dz, out->ox + o, out->oy + o, out->oz + o, out->dx + o,
                    out->dy + o, out->dz + o, status + o);
      continue;
    }
#endif
    pass_out(&c, nb, map, v[sx], v[sy], sz >= 0 ? v[sz] : NULL, v[sdx], v[sdy],
             use_dz ? v[sdz] : NULL, use_dz, ux, uy, pre, cls, out->ox + o, out->oy + o,
             out->oz + o, out->dx + o, out->dy + o, out->dz + o, code);
    pass_status(nb, code, status + o);
  }
}
