/* model_batch.c: rtf_model_apply_batch, the whole model for a batch of rays
 * at the cost of its polynomials plus a few passes over a block that stays
 * in the first-level cache. Invariant: a ray's status and outputs are those
 * of rtf_model_apply operation for operation outside the polynomials (no
 * contraction into fused multiply-adds, the same divisions and square roots
 * in the same order), so that near the pupil edge or the domain boundary
 * the batched and the single-ray status never differ; the polynomials
 * themselves are the batched evaluator's (or the function set with
 * rtf_model_set_poly_fn) and differ from rtf_polyeval_one by rounding.
 *
 * Per block of BLK rays:
 *  A. loops over the block in cache, four rays at a time: to the input
 *     plane, rotation to +y, domain and direction tests as vector masks and
 *     the crossing of the ray-pass plane (the divisions and square root);
 *     then the ray-pass query itself (ellipses, circles, radial and the
 *     mask: the method's four-lane query of raypass_impl.h, the very code
 *     its own batched query runs; the lookups of ellipses and radial and
 *     the mask's node coordinates in a loop of their own before the test),
 *     the final status of every ray that does
 *     not pass written once, a 4-bit mask of the passing lanes kept, and
 *     the passing rays' polynomial inputs left-packed (through a
 *     permutation table), so the polynomials see only them. The loops are
 *     separate so that no step waits on a ray's whole chain of divisions,
 *     square root and table lookups. A method without a four-lane query
 *     (or a state that has none): the first loop, the method's batched
 *     query, then a loop for status and packing;
 *  B. the polynomials over the compacted rays;
 *  C. one pass expanding their values back to their places through the
 *     kept masks, completing the unit direction and rotating back (NAN
 *     where a ray did not come through), and the status of passing rays
 *     whose direction is refused.
 * The AVX2 passes are chosen at run time; elsewhere the same passes run in
 * scalar code with the same arithmetic. */
#include "model.h"
#include "raypass_impl.h"

#include <math.h>
#include <stdint.h>
#include <string.h>

/* Rays per block, a multiple of the evaluator's 32-ray blocks: at most BLK,
 * 18 arrays of BLK + SLACK doubles (38 KB, of which a pass touches a few);
 * BLK_BUF where the fused query keeps buffers of its own per ray (radial
 * about 50 bytes, the mask about 80), so that the block and they stay in a
 * 32 KB first-level data cache. Measured side by side on the bench rays:
 * blocks of 256 against 128 run ellipses and circles 1.02-1.07x faster (the
 * per-block start-up of the passes and the polynomials' call spread over
 * twice the rays), the mask 0.94-1.00x and radial 0.9-1.1x. */
enum { BLK = 256, BLK_BUF = 128, SLACK = 8, NARR = 18 };

/* The block's arrays in the workspace, each WS_STRIDE doubles after the
 * last whatever the rays per call, so that a vector pass reaches all of
 * them from one pointer at constant offsets (with a pointer per array the
 * passes ran out of registers and reloaded pointers from the stack every
 * step): the per-ray values; W_PRE, the domain's status bytes of the
 * unfused passes and, past them, the kept masks; W_CODE, the domain's codes
 * as 64-bit lanes in pass A, else the ray-pass answers as bytes; the
 * compacted inputs; the polynomial outputs by output (W_V + RTF_OUT_X, ...). */
enum { WS_STRIDE = BLK + SLACK };
enum { W_R, W_DXR, W_DYR, W_UX, W_UY, W_PX, W_PY, W_PRE, W_CODE, W_CR, W_CDX, W_CDY, W_V };
_Static_assert(W_V + RTF_OUT_COUNT == NARR, "workspace arrays");
#define WA(W, k) ((W) + (size_t)(k) * WS_STRIDE)

size_t rtf_model_workspace_size(size_t n) {
  (void)n;
  return NARR * WS_STRIDE;
}

typedef struct consts {
  double zin, hmax, dx0, dx1, dy0, dy1, pd, thick, zoff;
  int has_rp, use_dz, has_z;
} consts;

typedef struct block {
  size_t n;
  double *ws; /* the arrays below, at WA's places (the vector passes address them from it) */
  const double *ox, *oy, *oz, *dx, *dy, *dz;
  double *Ox, *Oy, *Oz, *Dx, *Dy, *Dz;
  uint8_t *st;
  double *r, *dxr, *dyr, *ux, *uy, *px, *py;
  uint8_t *pre, *cls;
  uint8_t *keep;             /* per group of four rays: the passing lanes (bit l: ray 4 g + l) */
  double *cr, *cdx, *cdy;    /* compacted polynomial inputs */
  double *v[RTF_OUT_COUNT]; /* compacted polynomial outputs by slot */
  size_t nc;                 /* compacted rays */
} block;

/* ---- scalar passes (tails, and processors without AVX2) ---- */

static void pass1_scalar(const consts *c, block *b, size_t i0) {
  for (size_t i = i0; i < b->n; i++) {
    const double d2 = b->dz[i], idz = 1 / d2, t = (c->zin - b->oz[i]) * idz;
    const double x = b->ox[i] + t * b->dx[i], y = b->oy[i] + t * b->dy[i];
    const double rr = sqrt(x * x + y * y), ir = 1 / rr;
    double a = x * ir, bb = y * ir;
    const int on = rr > 0;
    a = on ? a : 1; /* on the axis: pbrt-v4's 90 degree turn, as rtf_model_input */
    bb = on ? bb : 0;
    const double dxr = b->dx[i] * bb - b->dy[i] * a, dyr = b->dx[i] * a + b->dy[i] * bb;
    const int outside = (rr > c->hmax) | (dxr < c->dx0) | (dxr > c->dx1) | (dyr < c->dy0) |
                        (dyr > c->dy1);
    const int back = !(d2 > 0);
    b->pre[i] = (uint8_t)(back ? RTF_MODEL_BACKWARD : outside ? RTF_MODEL_REFUSED : RTF_MODEL_PASS);
    b->r[i] = rr, b->dxr[i] = dxr, b->dyr[i] = dyr, b->ux[i] = a, b->uy[i] = bb;
    const double aa = c->pd * idz;
    b->px[i] = aa * dxr;
    b->py[i] = rr + aa * dyr;
  }
}

/* Status so far, and the compacted inputs of the rays still passing. */
static void pass3_scalar(block *b, size_t i0, size_t j) {
  for (size_t i = i0; i < b->n; i++) {
    const int vig = b->cls[i] != RTF_RAYPASS_PASS, pre = b->pre[i];
    const int pass = (pre == 0) & !vig;
    b->st[i] = (uint8_t)(pre ? pre : vig * RTF_MODEL_VIGNETTED);
    b->cr[j] = b->r[i], b->cdx[j] = b->dxr[i], b->cdy[j] = b->dyr[i];
    j += (size_t)pass;
    if (i % 4 == 0) b->keep[i / 4] = 0;
    b->keep[i / 4] |= (uint8_t)(pass << (i % 4));
  }
  b->nc = j;
}

/* The direction and rotation back of compacted ray j, into ray i's place
 * (rtf_model_apply's arithmetic), or NAN where ray i did not pass. */
static void pass6_scalar(const consts *c, const int *slot, block *b, size_t i0, size_t j) {
  const double *vx = b->v[slot[RTF_OUT_X]], *vy = b->v[slot[RTF_OUT_Y]],
               *vdx = b->v[slot[RTF_OUT_DX]], *vdy = b->v[slot[RTF_OUT_DY]];
  const double *vz = c->has_z ? b->v[slot[RTF_OUT_Z]] : NULL;
  const double *vdz = c->use_dz ? b->v[slot[RTF_OUT_DZ]] : NULL;
  for (size_t i = i0; i < b->n; i++) {
    const int pass = (b->keep[i / 4] >> (i % 4)) & 1;
    if (!pass) {
      b->Ox[i] = b->Oy[i] = b->Oz[i] = b->Dx[i] = b->Dy[i] = b->Dz[i] = NAN;
      continue;
    }
    /* pbrt-v4's rule, as rtf_model_apply: dz from the unit length, with the
     * sign of the dz polynomial where there is one */
    const double odx = vdx[j], ody = vdy[j], q = 1 - odx * odx - ody * ody;
    const int ok = q >= 0; /* no unit direction: never invent one */
    double odz = sqrt(fabs(q));
    if (vdz && vdz[j] < 0) odz = -odz;
    const double ux = b->ux[i], uy = b->uy[i], ox = vx[j], oy = vy[j];
    if (!ok) {
      b->st[i] = RTF_MODEL_REFUSED;
      b->Ox[i] = b->Oy[i] = b->Oz[i] = b->Dx[i] = b->Dy[i] = b->Dz[i] = NAN;
      j++;
      continue;
    }
    b->Dz[i] = odz;
    rtf_model_rotate_back(ux, uy, odx, ody, &b->Dx[i], &b->Dy[i]);
    b->Oz[i] = c->thick + (vz ? vz[j] : c->zoff);
    rtf_model_rotate_back(ux, uy, ox, oy, &b->Ox[i], &b->Oy[i]);
    j++;
  }
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define HAVE_AVX2 1

/* Left-pack: the lanes of a 4-bit mask to the front (as pairs of 32-bit
 * lanes, for vpermps); expand: back to their places. */
static const int32_t pack_lut[16][8] = {
    {0, 1, 0, 1, 0, 1, 0, 1}, {0, 1, 0, 1, 0, 1, 0, 1}, {2, 3, 0, 1, 0, 1, 0, 1},
    {0, 1, 2, 3, 0, 1, 0, 1}, {4, 5, 0, 1, 0, 1, 0, 1}, {0, 1, 4, 5, 0, 1, 0, 1},
    {2, 3, 4, 5, 0, 1, 0, 1}, {0, 1, 2, 3, 4, 5, 0, 1}, {6, 7, 0, 1, 0, 1, 0, 1},
    {0, 1, 6, 7, 0, 1, 0, 1}, {2, 3, 6, 7, 0, 1, 0, 1}, {0, 1, 2, 3, 6, 7, 0, 1},
    {4, 5, 6, 7, 0, 1, 0, 1}, {0, 1, 4, 5, 6, 7, 0, 1}, {2, 3, 4, 5, 6, 7, 0, 1},
    {0, 1, 2, 3, 4, 5, 6, 7}};
static const int32_t expand_lut[16][8] = {
    {0, 1, 0, 1, 0, 1, 0, 1}, {0, 1, 0, 1, 0, 1, 0, 1}, {0, 1, 0, 1, 0, 1, 0, 1},
    {0, 1, 2, 3, 0, 1, 0, 1}, {0, 1, 0, 1, 0, 1, 0, 1}, {0, 1, 0, 1, 2, 3, 0, 1},
    {0, 1, 0, 1, 2, 3, 0, 1}, {0, 1, 2, 3, 4, 5, 0, 1}, {0, 1, 0, 1, 0, 1, 0, 1},
    {0, 1, 0, 1, 0, 1, 2, 3}, {0, 1, 0, 1, 0, 1, 2, 3}, {0, 1, 2, 3, 0, 1, 4, 5},
    {0, 1, 0, 1, 0, 1, 2, 3}, {0, 1, 0, 1, 2, 3, 4, 5}, {0, 1, 0, 1, 2, 3, 4, 5},
    {0, 1, 2, 3, 4, 5, 6, 7}};

/* Per 4-bit lane mask: the four 64-bit lane masks, and the four status
 * bytes with RTF_MODEL_REFUSED in its lanes. */
#define LM(b) ((b) ? -1LL : 0LL)
#define LANES(m) {LM((m) & 1), LM((m) & 2), LM((m) & 4), LM((m) & 8)}
static const int64_t lane_masks[16][4] = {LANES(0),  LANES(1),  LANES(2),  LANES(3),
                                          LANES(4),  LANES(5),  LANES(6),  LANES(7),
                                          LANES(8),  LANES(9),  LANES(10), LANES(11),
                                          LANES(12), LANES(13), LANES(14), LANES(15)};
#undef LANES
#undef LM
#define RB(m)                                                                                  \
  ((((m) & 1) ? (uint32_t)RTF_MODEL_REFUSED : 0) | (((m) & 2) ? (uint32_t)RTF_MODEL_REFUSED << 8 : 0) | \
   (((m) & 4) ? (uint32_t)RTF_MODEL_REFUSED << 16 : 0) | (((m) & 8) ? (uint32_t)RTF_MODEL_REFUSED << 24 : 0))
static const uint32_t refused_bytes[16] = {RB(0),  RB(1),  RB(2),  RB(3), RB(4),  RB(5),
                                           RB(6),  RB(7),  RB(8),  RB(9), RB(10), RB(11),
                                           RB(12), RB(13), RB(14), RB(15)};
#undef RB

#define AVX2 __attribute__((target("avx2")))

AVX2 static inline __m256d perm(__m256d v, const int32_t *lut) {
  const __m256i idx = _mm256_loadu_si256((const __m256i *)lut);
  return _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(v), idx));
}

/* Four doubles from src, left-packed by lut, to dst. */
AVX2 static inline void pack_store(double *dst, const double *src, const int32_t *lut) {
  _mm256_storeu_pd(dst, perm(_mm256_loadu_pd(src), lut));
}

/* v where keep, else NAN, to dst. */
AVX2 static inline void store_kept(double *dst, __m256d v, __m256d keep) {
  _mm256_storeu_pd(dst, _mm256_blendv_pd(_mm256_set1_pd(NAN), v, keep));
}

/* rtf_model_rotate_back of (a, b) by (ux, uy) where keep, else NAN, to
 * (*X, *Y); -a * ux + b * uy is b * uy - a * ux to the bit. */
AVX2 static inline void store_rotated(double *X, double *Y, __m256d a, __m256d b, __m256d ux,
                                      __m256d uy, __m256d keep) {
  store_kept(X, _mm256_add_pd(_mm256_mul_pd(a, uy), _mm256_mul_pd(b, ux)), keep);
  store_kept(Y, _mm256_sub_pd(_mm256_mul_pd(b, uy), _mm256_mul_pd(a, ux)), keep);
}

/* The low bytes of four 64-bit lanes, as four status bytes. */
AVX2 static inline uint32_t pack4(__m256i v) {
  const __m128i d = _mm256_castsi256_si128(
      _mm256_permutevar8x32_epi32(v, _mm256_setr_epi32(0, 2, 4, 6, 0, 0, 0, 0)));
  const __m128i by = _mm_shuffle_epi8(
      d, _mm_setr_epi8(0, 4, 8, 12, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1));
  return (uint32_t)_mm_cvtsi128_si32(by);
}

/* The domain's constants as vectors, made once before a loop (consts read
 * through a pointer would be reloaded after every byte store). */
typedef struct dvec {
  __m256d one, zero, zin, hmax, dx0, dx1, dy0, dy1, pd;
} dvec;

AVX2 static inline dvec dvec_of(const consts *c) {
  const dvec v = {_mm256_set1_pd(1),      _mm256_setzero_pd(),    _mm256_set1_pd(c->zin),
                  _mm256_set1_pd(c->hmax), _mm256_set1_pd(c->dx0), _mm256_set1_pd(c->dx1),
                  _mm256_set1_pd(c->dy0),  _mm256_set1_pd(c->dy1), _mm256_set1_pd(c->pd)};
  return v;
}

/* A block's arrays as locals of the caller (byte stores could alias the
 * block, and would make the compiler reload every pointer per step). */
typedef struct dom_io {
  const double *ox, *oy, *oz, *dx, *dy, *dz;
  double *r, *dxr, *dyr, *ux, *uy, *px, *py;
} dom_io;

static inline dom_io dom_io_of(const block *b) {
  double *const W = b->ws;
  const dom_io io = {b->ox,          b->oy,          b->oz,         b->dx,        b->dy,
                     b->dz,          WA(W, W_R),     WA(W, W_DXR),  WA(W, W_DYR), WA(W, W_UX),
                     WA(W, W_UY),    WA(W, W_PX),    WA(W, W_PY)};
  return io;
}

/* Rays i .. i + 3 to the input plane, rotated to the y axis and tested
 * against the domain (pass1_scalar's arithmetic), in two stages so that the
 * divider's chain of one quad overlaps the rest of an earlier one (a quad's
 * own work all waits on its divisions and square root, and fills the
 * floating-point scheduler while they run). First stage: the divisions and
 * the square root, r stored and the point, 1 / r and 1 / dz kept in the
 * slots ux, uy, px, py until the second stage of the same quad overwrites
 * them. */
__attribute__((target("avx2"), always_inline)) static inline void domain4a(const dvec *v,
                                                                          const dom_io *io, size_t i) {
  const __m256d Dx = _mm256_loadu_pd(io->dx + i), Dy = _mm256_loadu_pd(io->dy + i),
                Dz = _mm256_loadu_pd(io->dz + i);
  const __m256d idz = _mm256_div_pd(v->one, Dz);
  const __m256d t = _mm256_mul_pd(_mm256_sub_pd(v->zin, _mm256_loadu_pd(io->oz + i)), idz);
  const __m256d x = _mm256_add_pd(_mm256_loadu_pd(io->ox + i), _mm256_mul_pd(t, Dx));
  const __m256d y = _mm256_add_pd(_mm256_loadu_pd(io->oy + i), _mm256_mul_pd(t, Dy));
  const __m256d rr = _mm256_sqrt_pd(_mm256_add_pd(_mm256_mul_pd(x, x), _mm256_mul_pd(y, y)));
  _mm256_storeu_pd(io->r + i, rr);
  _mm256_storeu_pd(io->ux + i, x);
  _mm256_storeu_pd(io->uy + i, y);
  _mm256_storeu_pd(io->px + i, _mm256_div_pd(v->one, rr));
  _mm256_storeu_pd(io->py + i, idz);
}

/* Second stage: the rotation, the domain's tests and the query point
 * (px, py); *out is the lanes outside the domain, *back those not
 * travelling forward. */
__attribute__((target("avx2"), always_inline)) static inline void domain4b(
    const dvec *v, const dom_io *io, size_t i, __m256d *out, __m256d *back) {
  const __m256d Dx = _mm256_loadu_pd(io->dx + i), Dy = _mm256_loadu_pd(io->dy + i),
                Dz = _mm256_loadu_pd(io->dz + i);
  const __m256d rr = _mm256_loadu_pd(io->r + i), x = _mm256_loadu_pd(io->ux + i),
                y = _mm256_loadu_pd(io->uy + i), ir = _mm256_loadu_pd(io->px + i),
                idz = _mm256_loadu_pd(io->py + i);
  const __m256d on = _mm256_cmp_pd(rr, v->zero, _CMP_GT_OQ);
  /* on the axis (1, 0): pbrt-v4's 90 degree turn, as rtf_model_input */
  const __m256d a = _mm256_blendv_pd(v->one, _mm256_mul_pd(x, ir), on);
  const __m256d bb = _mm256_and_pd(on, _mm256_mul_pd(y, ir));
  const __m256d dxr = _mm256_sub_pd(_mm256_mul_pd(Dx, bb), _mm256_mul_pd(Dy, a));
  const __m256d dyr = _mm256_add_pd(_mm256_mul_pd(Dx, a), _mm256_mul_pd(Dy, bb));
  __m256d o = _mm256_cmp_pd(rr, v->hmax, _CMP_GT_OQ);
  o = _mm256_or_pd(o, _mm256_cmp_pd(dxr, v->dx0, _CMP_LT_OQ));
  o = _mm256_or_pd(o, _mm256_cmp_pd(dxr, v->dx1, _CMP_GT_OQ));
  o = _mm256_or_pd(o, _mm256_cmp_pd(dyr, v->dy0, _CMP_LT_OQ));
  o = _mm256_or_pd(o, _mm256_cmp_pd(dyr, v->dy1, _CMP_GT_OQ));
  *out = o;
  *back = _mm256_cmp_pd(Dz, v->zero, _CMP_NGT_UQ);
  const __m256d aa = _mm256_mul_pd(v->pd, idz);
  _mm256_storeu_pd(io->dxr + i, dxr);
  _mm256_storeu_pd(io->dyr + i, dyr);
  _mm256_storeu_pd(io->ux + i, a);
  _mm256_storeu_pd(io->uy + i, bb);
  _mm256_storeu_pd(io->px + i, _mm256_mul_pd(aa, dxr));
  _mm256_storeu_pd(io->py + i, _mm256_add_pd(rr, _mm256_mul_pd(aa, dyr)));
}

/* The second stage runs this many rays behind the first: about the
 * latency of a quad's chain of divisions and square root (some 70 cycles)
 * over the divider's time per quad (some 18). */
enum { DOM_LAG = 16 };

/* The domain over the first n4 rays (a multiple of 4) of a block: the
 * domain's status of each quad as pass1_avx2 stores it (bytes at pre) or
 * as pass A keeps it (64-bit lanes at code: backward wins over refused; 0
 * where the domain lets the ray on). */
/* domain4b on rays k .. k + 3 and their status, as domain_block keeps it. */
__attribute__((target("avx2"), always_inline)) static inline void domain4b_status(const dvec *v,
                                                                                 const dom_io *io, size_t k,
                                                                                 uint8_t *pre, double *code) {
  const __m256d refc = _mm256_castsi256_pd(_mm256_set1_epi64x(RTF_MODEL_REFUSED)),
                backc = _mm256_castsi256_pd(_mm256_set1_epi64x(RTF_MODEL_BACKWARD));
  __m256d out, back;
  domain4b(v, io, k, &out, &back);
  const __m256d c = _mm256_blendv_pd(_mm256_and_pd(out, refc), backc, back);
  if (code) {
    _mm256_storeu_pd(code + k, c);
  } else {
    const uint32_t w = pack4(_mm256_castpd_si256(c));
    memcpy(pre + k, &w, 4);
  }
}

__attribute__((target("avx2"), always_inline)) static inline void domain_block(
    const dvec *v, const dom_io *io, size_t n4, uint8_t *pre, double *code) {
  /* the first stage alone for the first DOM_LAG rays, then both, then the
   * second alone for the last DOM_LAG (one loop with tests for the three
   * was eight more instructions per quad) */
  size_t i = 0;
  for (; i < n4 && i < DOM_LAG; i += 4) domain4a(v, io, i);
  for (; i < n4; i += 4) {
    domain4a(v, io, i);
    domain4b_status(v, io, i - DOM_LAG, pre, code);
  }
  for (size_t k = n4 > DOM_LAG ? n4 - DOM_LAG : 0; k < n4; k += 4) domain4b_status(v, io, k, pre, code);
}

AVX2 static void pass1_avx2(const consts *c, block *b) {
  const dom_io io = dom_io_of(b);
  const dvec dv = dvec_of(c);
  const size_t n4 = b->n & ~(size_t)3;
  domain_block(&dv, &io, n4, b->pre, NULL);
  pass1_scalar(c, b, n4);
}

AVX2 static void pass3_avx2(block *b) {
  /* locals: byte stores could alias the block, and would make the
   * compiler reload every pointer per step */
  size_t const Ln = b->n;
  uint8_t * const Lpre = b->pre;
  uint8_t * const Lcls = b->cls;
  uint8_t * const Lst = b->st;
  const double *const Lr = b->r, *const Ldxr = b->dxr, *const Ldyr = b->dyr;
  double *const Lcr = b->cr, *const Lcdx = b->cdx, *const Lcdy = b->cdy;
  uint8_t *const Lkeep = b->keep;
  size_t i = 0, j = 0;
  for (; i + 4 <= Ln; i += 4) {
    uint32_t pre, cls;
    memcpy(&pre, Lpre + i, 4);
    memcpy(&cls, Lcls + i, 4);
    /* status bytes: pre where set, else vignetted where the ray-pass failed */
    const __m128i P = _mm_cvtsi32_si128((int)pre), C = _mm_cvtsi32_si128((int)cls);
    const __m128i z = _mm_setzero_si128(), pass1 = _mm_set1_epi8(RTF_RAYPASS_PASS);
    const __m128i vig = _mm_andnot_si128(_mm_cmpeq_epi8(C, pass1), _mm_set1_epi8(RTF_MODEL_VIGNETTED));
    const __m128i pz = _mm_cmpeq_epi8(P, z);
    const __m128i st = _mm_or_si128(P, _mm_and_si128(pz, vig));
    const uint32_t sw = (uint32_t)_mm_cvtsi128_si32(st);
    memcpy(Lst + i, &sw, 4);
    const int m = _mm_movemask_epi8(_mm_andnot_si128(_mm_cmpeq_epi8(st, z), _mm_set1_epi8(-1))) & 15;
    const int keep = ~m & 15;
    const int32_t *L = pack_lut[keep];
    pack_store(Lcr + j, Lr + i, L);
    pack_store(Lcdx + j, Ldxr + i, L);
    pack_store(Lcdy + j, Ldyr + i, L);
    Lkeep[i / 4] = (uint8_t)keep;
    j += (size_t)__builtin_popcount((unsigned)keep);
  }
  pass3_scalar(b, i, j);
}

/* Pass A with the ray-pass query fused in (kind RP_FUSED_*, or 0: no
 * ray-pass function, every ray in the domain goes on): pass1_avx2's
 * arithmetic; the query on its (r, px, py) from the block in cache; the
 * status of every lane written once (backward, else refused, else
 * vignetted where the query does not say pass, else 0), the passing
 * lanes' mask kept and their polynomial inputs left-packed. The last n % 4
 * rays go through the scalar passes and the method's batched query, with
 * the same arithmetic. */
__attribute__((target("avx2"), always_inline)) static inline void passA_avx2_k(
    const consts *c, const rp_fused *qf, const rtf_raypass *rp, block *b, const int kind,
    const int cmax) {
  const rp_q Q = rp_q_of(qf), *const q = &Q;
  size_t const Ln = b->n;
  double *const W = b->ws;
  uint8_t *const Lst = b->st, *const Lkeep = (uint8_t *)WA(W, W_PRE) + WS_STRIDE;
  double *const Lcr = WA(W, W_CR), *const Lcdx = WA(W, W_CDX), *const Lcdy = WA(W, W_CDY);
  const dom_io io = dom_io_of(b);
  const dvec dv = dvec_of(c);
  const __m256d vig = _mm256_castsi256_pd(_mm256_set1_epi64x(RTF_MODEL_VIGNETTED));
  double *const Lr = WA(W, W_R), *const Lpx = WA(W, W_PX), *const Lpy = WA(W, W_PY),
               *const Ldxr = WA(W, W_DXR), *const Ldyr = WA(W, W_DYR), *const Lcode = WA(W, W_CODE);
  const size_t n4 = Ln & ~(size_t)3;
  size_t i = 0, j = 0;
  /* the divisions and square root first; the query's lookups, its test
   * and the packing in loops of their own */
  domain_block(&dv, &io, n4, NULL, Lcode);
  /* the radial query's first half over the block before its second, as
   * its own batched query does */
  double Wb[BLK_BUF], Fb[BLK_BUF], Lb[BLK_BUF], Db[BLK_BUF], Sb[BLK_BUF]; /* radial: blocks of BLK_BUF */
  int32_t offb[BLK_BUF], Kb[BLK];
  uint8_t oneb[BLK]; /* per four rays, at the first's index */
  if (kind == RP_FUSED_RADIAL) {
    rp_run run = rp_run0();
    for (i = 0; i < n4; i += 4) rp_interval_q4(q, _mm256_loadu_pd(Lr + i), cmax, Kb + i, oneb + i, &run);
    for (i = 0; i < n4; i += 4)
      rp_radial_q4a(q, _mm256_loadu_pd(Lr + i), _mm256_loadu_pd(Lpx + i), _mm256_loadu_pd(Lpy + i), Kb + i,
                    oneb[i], 1, Wb + i, Db + i, Sb + i, Lb + i, offb + i);
    for (i = 0; i < n4; i += 4) rp_radial_q4c(q, Db + i, Sb + i, Fb + i, offb + i);
  }
  /* and the ellipses' rows at the rays' heights (rx, ry, cx, cy: 16
   * doubles per four rays) before their test */
  double Eb[4 * BLK];
  if (kind == RP_FUSED_ELLIPSE) {
    rp_run run = rp_run0();
    for (i = 0; i < n4; i += 4) rp_interval_q4(q, _mm256_loadu_pd(Lr + i), cmax, Kb + i, oneb + i, &run);
    for (i = 0; i < n4; i += 4) rp_ellipse_q4a(q, _mm256_loadu_pd(Lr + i), Kb + i, oneb[i], Eb + 4 * i);
  }
  /* and the mask's node coordinates and weights over the block before its
   * corner loads */
  rp_mask_v mv;
  double Mfu[2 * BLK_BUF], Mfv[2 * BLK_BUF], Mext[2 * BLK_BUF], Mwa[BLK_BUF], Mwb[BLK_BUF], Mgood[BLK_BUF];
  int32_t Moff[2 * BLK_BUF];
  const rp_mask_buf MB = {Mfu, Mfv, Mext, Mwa, Mwb, Mgood, Moff};
  if (kind == RP_FUSED_MASK) {
    mv = rp_mask_v_of(&qf->mq);
    for (i = 0; i < n4; i += 4)
      rp_mask_q4a(&mv, _mm256_loadu_pd(Lr + i), _mm256_loadu_pd(Lpx + i), _mm256_loadu_pd(Lpy + i), &MB, i);
  }
  for (i = 0; i < n4; i += 4) {
    const __m256d rr = _mm256_loadu_pd(Lr + i);
    /* the query: inside, and answerable (ok) */
    __m256d pass = _mm256_castsi256_pd(_mm256_set1_epi64x(-1)), ok = pass;
    if (kind == RP_FUSED_ELLIPSE)
      pass = rp_ellipse_q4b(q, Eb + 4 * i, rr, _mm256_loadu_pd(Lpx + i), _mm256_loadu_pd(Lpy + i),
                            NULL); /* refusals folded in (r: a square root) */
    else if (kind == RP_FUSED_CIRCLES)
      pass = rp_circles_q4(q, rr, _mm256_loadu_pd(Lpx + i), _mm256_loadu_pd(Lpy + i), &ok);
    else if (kind == RP_FUSED_RADIAL)
      pass = rp_radial_q4b(q, Wb + i, Fb + i, Lb + i, offb + i, rr, _mm256_loadu_pd(Lpx + i),
                           _mm256_loadu_pd(Lpy + i), NULL); /* refusals folded in (r: a square root) */
    else if (kind == RP_FUSED_MASK)
      pass = rp_mask_q4b(&mv, &MB, i, &ok);
    pass = _mm256_and_pd(pass, ok);
    /* the domain's code, else vignetted where the query does not pass */
    const __m256d pre = _mm256_loadu_pd(Lcode + i);
    const __m256d free = _mm256_castsi256_pd(_mm256_cmpeq_epi64(_mm256_castpd_si256(pre), _mm256_setzero_si256()));
    const __m256d code = _mm256_or_pd(pre, _mm256_andnot_pd(pass, _mm256_and_pd(free, vig)));
    const uint32_t w = pack4(_mm256_castpd_si256(code));
    memcpy(Lst + i, &w, 4);
    const int keep = _mm256_movemask_pd(_mm256_and_pd(free, pass));
    Lkeep[i / 4] = (uint8_t)keep;
    const int32_t *L = pack_lut[keep];
    pack_store(Lcr + j, Lr + i, L);
    pack_store(Lcdx + j, Ldxr + i, L);
    pack_store(Lcdy + j, Ldyr + i, L);
    j += (size_t)__builtin_popcount((unsigned)keep);
  }
  if (i < Ln) {
    pass1_scalar(c, b, i);
    if (rp)
      rtf_raypass_classify_batch(rp, Ln - i, b->r + i, b->px + i, b->py + i, b->cls + i);
    else
      memset(b->cls + i, RTF_RAYPASS_PASS, Ln - i);
    pass3_scalar(b, i, j);
  } else {
    b->nc = j;
  }
}

/* Expansion and the last arithmetic in one pass: four rays at a time, the
 * compacted polynomial values of the passing ones permuted back to their
 * lanes, the direction completed and both rotated back, NAN blended into the
 * lanes that did not pass. */
__attribute__((target("avx2"), always_inline)) static inline void pass6_avx2_k(
    const consts *c, const int *slot, block *b, const int has_z, const int use_dz) {
  /* locals: byte stores could alias the block, and would make the
   * compiler reload every pointer per step */
  const size_t n = b->n;
  const double *const W = b->ws;
  const uint8_t *const kp = (const uint8_t *)WA(W, W_PRE) + WS_STRIDE;
  uint8_t *const st = b->st;
  /* b->v[slot[o]] is output o's own array (rtf_model_apply_batch) */
  const double *const vx = WA(W, W_V + RTF_OUT_X), *const vy = WA(W, W_V + RTF_OUT_Y),
               *const vdx = WA(W, W_V + RTF_OUT_DX), *const vdy = WA(W, W_V + RTF_OUT_DY);
  const double *const vz = has_z ? WA(W, W_V + RTF_OUT_Z) : NULL;
  const double *const vdz = use_dz ? WA(W, W_V + RTF_OUT_DZ) : NULL;
  const double *const uxp = WA(W, W_UX), *const uyp = WA(W, W_UY);
  double *const Ox = b->Ox, *const Oy = b->Oy, *const Oz = b->Oz, *const Dxo = b->Dx,
               *const Dyo = b->Dy, *const Dzo = b->Dz;
  const __m256d one = _mm256_set1_pd(1), zero = _mm256_setzero_pd(),
                thick = _mm256_set1_pd(c->thick),
                zc = _mm256_set1_pd(c->thick + c->zoff);
  const __m256d absmask = _mm256_castsi256_pd(_mm256_set1_epi64x(0x7fffffffffffffffLL));
  size_t i = 0, j = 0;
  for (; i + 4 <= n; i += 4) {
    /* the passing lanes, as pass A or the status pass kept them */
    const int m = kp[i / 4];
    const int32_t *L = expand_lut[m];
    const __m256d keep = _mm256_castsi256_pd(_mm256_loadu_si256((const __m256i *)lane_masks[m]));
    /* pbrt-v4's rule: dz from the unit length, the sign of the dz
     * polynomial where there is one */
    const __m256d odx = perm(_mm256_loadu_pd(vdx + j), L), ody = perm(_mm256_loadu_pd(vdy + j), L);
    const __m256d q =
        _mm256_sub_pd(_mm256_sub_pd(one, _mm256_mul_pd(odx, odx)), _mm256_mul_pd(ody, ody));
    const __m256d ok = _mm256_cmp_pd(q, zero, _CMP_GE_OQ);
    __m256d odz = _mm256_sqrt_pd(_mm256_and_pd(q, absmask));
    if (use_dz) {
      const __m256d neg = _mm256_cmp_pd(perm(_mm256_loadu_pd(vdz + j), L), zero, _CMP_LT_OQ);
      odz = _mm256_blendv_pd(odz, _mm256_sub_pd(zero, odz), neg);
    }
    /* a passing ray whose direction is refused gets NAN too */
    const __m256d put = _mm256_and_pd(keep, ok);
    const __m256d ux = _mm256_loadu_pd(uxp + i), uy = _mm256_loadu_pd(uyp + i);
    const __m256d ox = perm(_mm256_loadu_pd(vx + j), L), oy = perm(_mm256_loadu_pd(vy + j), L);
    const __m256d oz = has_z ? _mm256_add_pd(thick, perm(_mm256_loadu_pd(vz + j), L)) : zc;
    store_kept(Dzo + i, odz, put);
    store_rotated(Dxo + i, Dyo + i, odx, ody, ux, uy, put);
    store_kept(Oz + i, oz, put);
    store_rotated(Ox + i, Oy + i, ox, oy, ux, uy, put);
    /* passing lanes (status 0 so far) whose direction was refused */
    uint32_t sw;
    memcpy(&sw, st + i, 4);
    sw |= refused_bytes[_mm256_movemask_pd(_mm256_andnot_pd(ok, keep))];
    memcpy(st + i, &sw, 4);
    j += (size_t)__builtin_popcount((unsigned)m);
  }
  pass6_scalar(c, slot, b, i, j);
}

/* The loop in four versions, one per choice of outputs, so that none tests
 * it per step. */
AVX2 static void pass6_avx2(const consts *c, const int *slot, block *b) {
  if (c->has_z)
    c->use_dz ? pass6_avx2_k(c, slot, b, 1, 1) : pass6_avx2_k(c, slot, b, 1, 0);
  else
    c->use_dz ? pass6_avx2_k(c, slot, b, 0, 1) : pass6_avx2_k(c, slot, b, 0, 0);
}

/* Pass A in one version per query kind and constant compare count, so
 * that no step tests either. */
AVX2 static void passA_none(const consts *c, const rp_fused *q, const rtf_raypass *rp, block *b) {
  passA_avx2_k(c, q, rp, b, 0, 0);
}
/* The height-indexed kinds: compare counts 0 (one-position buckets), 1
 * and 2 (evenly spaced heights) as constants. */
AVX2 static inline __attribute__((always_inline)) void passA_by_cmax(const consts *c, const rp_fused *q,
                                                                   const rtf_raypass *rp, block *b, int kind) {
  if (q->cmax == 0) /* the method's one-position buckets */
    passA_avx2_k(c, q, rp, b, kind, 0);
  else if (q->cmax == 1)
    passA_avx2_k(c, q, rp, b, kind, 1);
  else if (q->cmax == 2)
    passA_avx2_k(c, q, rp, b, kind, 2);
  else
    passA_avx2_k(c, q, rp, b, kind, q->cmax);
}
AVX2 static void passA_ellipse(const consts *c, const rp_fused *q, const rtf_raypass *rp, block *b) {
  passA_by_cmax(c, q, rp, b, RP_FUSED_ELLIPSE);
}
AVX2 static void passA_circles(const consts *c, const rp_fused *q, const rtf_raypass *rp, block *b) {
  passA_avx2_k(c, q, rp, b, RP_FUSED_CIRCLES, 0);
}
AVX2 static void passA_radial(const consts *c, const rp_fused *q, const rtf_raypass *rp, block *b) {
  passA_by_cmax(c, q, rp, b, RP_FUSED_RADIAL);
}

AVX2 static void passA_mask(const consts *c, const rp_fused *q, const rtf_raypass *rp, block *b) {
  passA_avx2_k(c, q, rp, b, RP_FUSED_MASK, 0);
}

static int have_avx2(void) { return __builtin_cpu_supports("avx2"); }
#endif

/* The block size for a fused query of kind (RP_FUSED_*, 0: none fused):
 * BLK_BUF where the query keeps buffers per ray. */
static size_t block_rays(int kind) {
  return kind == RP_FUSED_RADIAL || kind == RP_FUSED_MASK ? BLK_BUF : BLK;
}

size_t rtf_model_batch_block(const rtf_model *m, size_t wl) {
  rp_fused q;
#ifdef HAVE_AVX2
  const rtf_raypass *rp = m->wl[wl].raypass;
  if (have_avx2() && rp && rp_fused_get(rp, &q)) return block_rays(q.kind);
#endif
  (void)m, (void)wl, (void)q;
  return block_rays(0);
}

void rtf_model_apply_batch(const rtf_model *m, size_t wi, const rtf_raybatch *in, rtf_raybatch *out,
                           uint8_t *status, double *ws) {
  const rtf_model_wl *w = &m->wl[wi];
  const rtf_model_domain *dm = &m->domain;
  /* rtf_model_apply's bounds, slack included; comparisons with NAN bounds
   * are false, so unknown bounds never refuse. */
  consts c = {.zin = -m->planeoffsetinput,
              .hmax = dm->max_height * (1 + 1e-9) + 1e-12,
              .dx0 = dm->dx[0] - 1e-12,
              .dx1 = dm->dx[1] + 1e-12,
              .dy0 = dm->dy[0] - 1e-12,
              .dy1 = dm->dy[1] + 1e-12,
              .pd = w->raypass ? rtf_raypass_plane_distance(w->raypass) : 0,
              .thick = m->thickness,
              .zoff = m->planeoffsetoutput,
              .has_rp = w->raypass != NULL,
              .use_dz = m->use_dz_polynomial,
              .has_z = w->slot[RTF_OUT_Z] >= 0};
  const size_t n = in->n;
  block b;
#ifdef HAVE_AVX2
  const int wide = have_avx2();
  /* the query fused into pass A where the method has one */
  rp_fused q; /* passA_none reads it too */
  rp_fused_clear(&q);
  void (*passA)(const consts *, const rp_fused *, const rtf_raypass *, block *) = NULL;
  if (wide) {
    if (!c.has_rp)
      passA = passA_none;
    else if (rp_fused_get(w->raypass, &q))
      passA = q.kind == RP_FUSED_ELLIPSE   ? passA_ellipse
              : q.kind == RP_FUSED_CIRCLES ? passA_circles
              : q.kind == RP_FUSED_RADIAL  ? passA_radial
              : q.kind == RP_FUSED_MASK    ? passA_mask
                                           : NULL;
  }
  /* the fused kind found above, so that the block size is
   * rtf_model_batch_block's without asking the method again */
  const size_t blk = block_rays(passA ? q.kind : 0);
#else
  const size_t blk = block_rays(0);
#endif
  /* the block's arrays at WA's places */
  b.ws = ws;
  b.r = WA(ws, W_R), b.dxr = WA(ws, W_DXR), b.dyr = WA(ws, W_DYR), b.ux = WA(ws, W_UX), b.uy = WA(ws, W_UY);
  b.px = WA(ws, W_PX), b.py = WA(ws, W_PY);
  b.pre = (uint8_t *)WA(ws, W_PRE), b.cls = (uint8_t *)WA(ws, W_CODE);
  b.keep = b.pre + WS_STRIDE; /* past the status bytes, within W_PRE's 8 WS_STRIDE bytes */
  b.cr = WA(ws, W_CR), b.cdx = WA(ws, W_CDX), b.cdy = WA(ws, W_CDY);
  /* the polynomials' output k into the array of the output it is, so that
   * the last pass finds each at a constant place */
  for (size_t k = 0; k < RTF_OUT_COUNT; k++) b.v[k] = WA(ws, W_V + k);
  for (int o = 0; o < RTF_OUT_COUNT; o++)
    if (w->slot[o] >= 0) b.v[w->slot[o]] = WA(ws, W_V + o);
  for (size_t o = 0; o < n; o += blk) {
    b.n = n - o < blk ? n - o : blk;
    b.ox = in->ox + o, b.oy = in->oy + o, b.oz = in->oz + o;
    b.dx = in->dx + o, b.dy = in->dy + o, b.dz = in->dz + o;
    b.Ox = out->ox + o, b.Oy = out->oy + o, b.Oz = out->oz + o;
    b.Dx = out->dx + o, b.Dy = out->dy + o, b.Dz = out->dz + o;
    b.st = status + o;
#ifdef HAVE_AVX2
    if (passA) {
      passA(&c, &q, w->raypass, &b);
    } else if (wide) {
      pass1_avx2(&c, &b);
      rtf_raypass_classify_batch(w->raypass, b.n, b.r, b.px, b.py, b.cls);
      pass3_avx2(&b);
    } else
#endif
    {
      pass1_scalar(&c, &b, 0);
      if (c.has_rp)
        rtf_raypass_classify_batch(w->raypass, b.n, b.r, b.px, b.py, b.cls);
      else
        memset(b.cls, RTF_RAYPASS_PASS, b.n);
      pass3_scalar(&b, 0, 0);
    }
    if (b.nc) {
      if (w->polyfn)
        w->polyfn(b.nc, b.cr, b.cdx, b.cdy, b.v);
      else
        rtf_polyeval_batch(w->ev, b.nc, b.cr, b.cdx, b.cdy, b.v);
    }
    if (b.nc && m->dir) {
      /* Parametrised direction (dirparam.h): its unit vector replaces the
       * dx, dy (and dz) values; pass 6 takes dz's sign from it, completes dz
       * from the unit length and rotates back. px, py are free by now (the
       * ray-pass has been asked). A (u, v) naming no direction gets dx = 2,
       * which pass 6 refuses. */
      double *ou = b.v[w->slot[RTF_OUT_DX]], *ov = b.v[w->slot[RTF_OUT_DY]];
      double *oz = c.use_dz ? b.v[w->slot[RTF_OUT_DZ]] : b.py, *ok = b.px;
      rtf_dirmodel_eval_batch(m->dir, wi, b.nc, b.cr, b.cdx, b.cdy, ou, ov, oz, ok);
      for (size_t j = 0; j < b.nc; j++)
        if (!(ok[j] != 0)) ou[j] = ov[j] = 2;
    }
#ifdef HAVE_AVX2
    if (wide) {
      pass6_avx2(&c, w->slot, &b);
      continue;
    }
#endif
    pass6_scalar(&c, w->slot, &b, 0, 0);
  }
}

static void model_batch_map(const void *ctx, const rtf_raybatch *in, rtf_raybatch *out,
                            uint8_t *pass, double *ws) {
  const rtf_model_mapper_ctx *c = ctx;
  rtf_model_apply_batch(c->model, c->wl, in, out, pass, ws);
  for (size_t i = 0; i < in->n; i++) pass[i] = pass[i] == RTF_MODEL_PASS;
}

void rtf_model_mapper_batch(const rtf_model_mapper_ctx *ctx, rtf_mapper_batch *b) {
  b->map = model_batch_map;
  b->ctx = ctx;
  b->workspace = rtf_model_workspace_size(RTF_MAPPER_BATCH);
}
