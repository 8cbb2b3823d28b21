/* trace_avx2.c: the batched exact trace with AVX2 and FMA, four rays per
 * vector, one masked kernel per surface kind with the arithmetic of the
 * portable kernels (trace_batch.c): the root's two forms are blended into one
 * division, failures become lane masks, and the only branches are on whether
 * any ray of a vector stopped. Live rays are compacted in place after every
 * surface (a permutation per vector of four); stopped ones are collected and
 * written to the caller's arrays once per block. Compiled for AVX2 + FMA
 * through function attributes only; trace.c calls it only where the CPU
 * reports both. */
#include "trace_impl.h"
#include "asphere.h"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))

#include <immintrin.h>
#include <math.h>

#define AVX2_FN __attribute__((target("avx2,fma")))
#define AVX2_INLINE static inline __attribute__((always_inline, target("avx2,fma")))

/* Lane gather for compaction: for a 4-bit mask of the lanes kept, the 32-bit
 * indices that move those lanes (as 64-bit pairs) to the front, in order. */
static const int32_t compact_perm[16][8] __attribute__((aligned(32))) = {
    {0, 1, 0, 1, 0, 1, 0, 1}, {0, 1, 0, 1, 0, 1, 0, 1}, {2, 3, 0, 1, 0, 1, 0, 1},
    {0, 1, 2, 3, 0, 1, 0, 1}, {4, 5, 0, 1, 0, 1, 0, 1}, {0, 1, 4, 5, 0, 1, 0, 1},
    {2, 3, 4, 5, 0, 1, 0, 1}, {0, 1, 2, 3, 4, 5, 0, 1}, {6, 7, 0, 1, 0, 1, 0, 1},
    {0, 1, 6, 7, 0, 1, 0, 1}, {2, 3, 6, 7, 0, 1, 0, 1}, {0, 1, 2, 3, 6, 7, 0, 1},
    {4, 5, 6, 7, 0, 1, 0, 1}, {0, 1, 4, 5, 6, 7, 0, 1}, {2, 3, 4, 5, 6, 7, 0, 1},
    {0, 1, 2, 3, 4, 5, 6, 7}};

typedef struct lanes {
  __m256d x, y, z, dx, dy, dz;
} lanes;

/* Per-vector outcome: met the surface (else missed), inside the
 * semi-aperture (else clipped), no total internal reflection; 4-bit masks. */
typedef struct outcome {
  int met, inside, refracted;
} outcome;

AVX2_INLINE __m256d vabs(__m256d v) { return _mm256_andnot_pd(_mm256_set1_pd(-0.0), v); }

/* A sphere runs in passes over the block: the root t (a square root, then a
 * division), for a refracting sphere the coefficient a of Snell's law (a
 * square root), then the move, refraction and compaction. The first passes
 * are short and their vectors independent, so the out-of-order core keeps
 * several of those long-latency chains in flight (in one loop, one vector's
 * chain filled the core's window: splitting off the root made the Double
 * Gauss bench rays 1.2x faster, splitting off Snell's law another 1.1x).
 * A plane's chains are short: one pass. Flags per vector: bits 0-3 the
 * surface is met, bits 4-7 no total reflection. */

/* Sphere, first pass: the vertex-cap root t. */
AVX2_INLINE int roots_sphere(const tsurf *s, int refract, const lanes *r, __m256d *t, __m256d *a) {
  const __m256d c = _mm256_set1_pd(s->c), zs = _mm256_set1_pd(s->z);
  const __m256d zero = _mm256_setzero_pd(), sign = _mm256_set1_pd(-0.0);
  __m256d px = r->x, py = r->y, pz = _mm256_sub_pd(r->z, zs);
  __m256d pd = _mm256_fmadd_pd(px, r->dx, _mm256_fmadd_pd(py, r->dy, _mm256_mul_pd(pz, r->dz)));
  __m256d pp = _mm256_fmadd_pd(px, px, _mm256_fmadd_pd(py, py, _mm256_mul_pd(pz, pz)));
  __m256d B = _mm256_fmsub_pd(c, pd, r->dz);
  __m256d Cq = _mm256_fmsub_pd(c, pp, _mm256_add_pd(pz, pz));
  __m256d disc = _mm256_fmsub_pd(B, B, _mm256_mul_pd(c, Cq));
  __m256d sq = _mm256_sqrt_pd(_mm256_max_pd(disc, zero));
  /* s = sign(dz) (dz = 0 counts as +): the root is Cq / (s sq - B) when
   * s B <= 0, else -(B + s sq) / c; one division of the blended forms. */
  __m256d sgn = _mm256_and_pd(_mm256_cmp_pd(r->dz, zero, _CMP_LT_OQ), sign);
  __m256d sB = _mm256_xor_pd(B, sgn), ssq = _mm256_xor_pd(sq, sgn);
  __m256d near = _mm256_cmp_pd(sB, zero, _CMP_LE_OQ);
  __m256d num = _mm256_blendv_pd(_mm256_xor_pd(_mm256_add_pd(B, ssq), sign), Cq, near);
  __m256d den = _mm256_blendv_pd(c, _mm256_sub_pd(ssq, B), near);
  *t = _mm256_div_pd(num, den);
  int flags = _mm256_movemask_pd(_mm256_cmp_pd(disc, zero, _CMP_NLT_UQ));
  (void)a;
  return refract ? flags : flags | 0xf0;
}

/* Refracting sphere, a pass of its own between the root and the move (each
 * pass then waits on one long operation): from t, the a of eta d + a n and
 * the no-reflection flags (bits 4-7). */
AVX2_INLINE int snell_sphere(const tsurf *s, const lanes *r, __m256d t, __m256d *a) {
  const __m256d c = _mm256_set1_pd(s->c), zs = _mm256_set1_pd(s->z);
  const __m256d zero = _mm256_setzero_pd(), one = _mm256_set1_pd(1.0), sign = _mm256_set1_pd(-0.0);
  /* cos i = n.d with the unit normal n = c (x, y, z) - (0, 0, 1) at the
   * point met (c t + B is the same number, but loses digits that matter for
   * rays near the critical angle, where k is small). */
  const __m256d eta = _mm256_set1_pd(s->eta), eta2 = _mm256_set1_pd(s->eta * s->eta);
  __m256d pz = _mm256_sub_pd(r->z, zs);
  __m256d x = _mm256_fmadd_pd(t, r->dx, r->x), y = _mm256_fmadd_pd(t, r->dy, r->y);
  __m256d z = _mm256_fmadd_pd(t, r->dz, pz);
  __m256d xd = _mm256_fmadd_pd(x, r->dx, _mm256_fmadd_pd(y, r->dy, _mm256_mul_pd(z, r->dz)));
  __m256d ci = _mm256_fmsub_pd(c, xd, r->dz);
  __m256d k = _mm256_fmadd_pd(eta2, _mm256_fmsub_pd(ci, ci, one), one);
  int flags = _mm256_movemask_pd(_mm256_cmp_pd(k, zero, _CMP_NLT_UQ)) << 4;
  /* Snell's law with the normal turned so that cos i > 0:
   * d' = eta d + (sqrt(k) - eta |ci|) sign(ci) n. */
  __m256d rk = _mm256_or_pd(_mm256_sqrt_pd(_mm256_max_pd(k, zero)), _mm256_and_pd(ci, sign));
  *a = _mm256_fnmadd_pd(eta, ci, rk);
  return flags;
}

/* Sphere, second pass: o gets the point on the vertex cap (absolute z) and,
 * with `refract`, the refracted direction. */
AVX2_INLINE outcome move_sphere(const tsurf *s, int refract, const lanes *r, __m256d t,
                                __m256d a, int flags, lanes *o) {
  const __m256d c = _mm256_set1_pd(s->c), zs = _mm256_set1_pd(s->z);
  const __m256d one = _mm256_set1_pd(1.0), inf = _mm256_set1_pd(INFINITY);
  __m256d pz = _mm256_sub_pd(r->z, zs);
  __m256d x = _mm256_fmadd_pd(t, r->dx, r->x), y = _mm256_fmadd_pd(t, r->dy, r->y);
  __m256d z = _mm256_fmadd_pd(t, r->dz, pz);
  __m256d met = _mm256_and_pd(_mm256_cmp_pd(vabs(t), inf, _CMP_LT_OQ),
                              _mm256_cmp_pd(_mm256_mul_pd(c, z), one, _CMP_LT_OQ));
  __m256d rho2 = _mm256_fmadd_pd(x, x, _mm256_mul_pd(y, y));
  __m256d inside = _mm256_cmp_pd(rho2, _mm256_set1_pd(s->sa2), _CMP_NGT_UQ);
  o->x = x;
  o->y = y;
  o->z = _mm256_add_pd(z, zs);
  outcome out = {_mm256_movemask_pd(met) & flags, _mm256_movemask_pd(inside), flags >> 4};
  if (!refract) {
    o->dx = r->dx;
    o->dy = r->dy;
    o->dz = r->dz;
    return out;
  }
  const __m256d eta = _mm256_set1_pd(s->eta);
  __m256d ac = _mm256_mul_pd(a, c);
  o->dx = _mm256_fmadd_pd(ac, x, _mm256_mul_pd(eta, r->dx));
  o->dy = _mm256_fmadd_pd(ac, y, _mm256_mul_pd(eta, r->dy));
  o->dz = _mm256_fmadd_pd(ac, z, _mm256_fmsub_pd(eta, r->dz, a));
  return out;
}

/* Plane, first pass: t = -pz / dz; with `refract`, a = sign(dz) sqrt(k), the
 * new dz (dx, dy scale by eta). */
AVX2_INLINE int roots_flat(const tsurf *s, int refract, const lanes *r, __m256d *t, __m256d *a) {
  const __m256d zero = _mm256_setzero_pd(), one = _mm256_set1_pd(1.0), sign = _mm256_set1_pd(-0.0);
  __m256d pz = _mm256_sub_pd(r->z, _mm256_set1_pd(s->z));
  *t = _mm256_div_pd(_mm256_xor_pd(pz, sign), r->dz);
  int flags = _mm256_movemask_pd(_mm256_cmp_pd(r->dz, zero, _CMP_NEQ_UQ));
  if (!refract) return flags | 0xf0;
  const __m256d eta2 = _mm256_set1_pd(s->eta * s->eta);
  __m256d k = _mm256_fmadd_pd(eta2, _mm256_fmsub_pd(r->dz, r->dz, one), one);
  flags |= _mm256_movemask_pd(_mm256_cmp_pd(k, zero, _CMP_NLT_UQ)) << 4;
  *a = _mm256_or_pd(_mm256_sqrt_pd(_mm256_max_pd(k, zero)), _mm256_and_pd(r->dz, sign));
  return flags;
}

AVX2_INLINE outcome move_flat(const tsurf *s, int refract, const lanes *r, __m256d t, __m256d a,
                              int flags, lanes *o) {
  const __m256d zs = _mm256_set1_pd(s->z);
  __m256d pz = _mm256_sub_pd(r->z, zs);
  __m256d x = _mm256_fmadd_pd(t, r->dx, r->x), y = _mm256_fmadd_pd(t, r->dy, r->y);
  o->x = x;
  o->y = y;
  o->z = _mm256_add_pd(_mm256_fmadd_pd(t, r->dz, pz), zs);
  __m256d rho2 = _mm256_fmadd_pd(x, x, _mm256_mul_pd(y, y));
  outcome out = {flags & 15,
                 _mm256_movemask_pd(_mm256_cmp_pd(rho2, _mm256_set1_pd(s->sa2), _CMP_NGT_UQ)),
                 flags >> 4};
  if (!refract) {
    o->dx = r->dx;
    o->dy = r->dy;
    o->dz = r->dz;
    return out;
  }
  const __m256d eta = _mm256_set1_pd(s->eta);
  o->dx = _mm256_mul_pd(eta, r->dx);
  o->dy = _mm256_mul_pd(eta, r->dy);
  o->dz = a;
  return out;
}

AVX2_INLINE int roots(const tsurf *s, tsurf_kind kind, const lanes *r, __m256d *t, __m256d *a) {
  switch (kind) {
  case TSURF_SPHERE: return roots_sphere(s, 1, r, t, a);
  case TSURF_SPHERE_PASS: return roots_sphere(s, 0, r, t, a);
  case TSURF_FLAT: return roots_flat(s, 1, r, t, a);
  default: return roots_flat(s, 0, r, t, a);
  }
}

AVX2_INLINE outcome move(const tsurf *s, tsurf_kind kind, const lanes *r, __m256d t, __m256d a,
                         int flags, lanes *o) {
  switch (kind) {
  case TSURF_SPHERE: return move_sphere(s, 1, r, t, a, flags, o);
  case TSURF_SPHERE_PASS: return move_sphere(s, 0, r, t, a, flags, o);
  case TSURF_FLAT: return move_flat(s, 1, r, t, a, flags, o);
  default: return move_flat(s, 0, r, t, a, flags, o);
  }
}

AVX2_INLINE lanes load_lanes(const trace_block *b, size_t i) {
  return (lanes){_mm256_load_pd(b->x + i),  _mm256_load_pd(b->y + i),  _mm256_load_pd(b->z + i),
                 _mm256_load_pd(b->dx + i), _mm256_load_pd(b->dy + i), _mm256_load_pd(b->dz + i)};
}

AVX2_INLINE void compact_store(double *dst, __m256d v, __m256i perm) {
  _mm256_storeu_pd(dst, _mm256_castsi256_pd(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(v), perm)));
}

/* Whether the four indices at id are i0, i0 + 1, i0 + 2, i0 + 3: then four
 * rays go out with vector stores. */
AVX2_INLINE int contiguous(const int64_t *id) {
  __m256i want = _mm256_add_epi64(_mm256_set1_epi64x(id[0]), _mm256_setr_epi64x(0, 1, 2, 3));
  __m256i got = _mm256_loadu_si256((const __m256i *)id);
  return _mm256_movemask_pd(_mm256_castsi256_pd(_mm256_cmpeq_epi64(want, got))) == 15;
}

AVX2_INLINE void put4(const trace_sink *k, int64_t i0, __m256d x, __m256d y, __m256d z, __m256d dx,
                      __m256d dy, __m256d dz, const int st[4], const int sf[4]) {
  _mm256_storeu_pd(k->out->ox + i0, x);
  _mm256_storeu_pd(k->out->oy + i0, y);
  _mm256_storeu_pd(k->out->oz + i0, z);
  _mm256_storeu_pd(k->out->dx + i0, dx);
  _mm256_storeu_pd(k->out->dy + i0, dy);
  _mm256_storeu_pd(k->out->dz + i0, dz);
  for (int l = 0; l < 4; l++) k->status[i0 + l] = (uint8_t)st[l];
  if (k->surface)
    for (int l = 0; l < 4; l++) k->surface[i0 + l] = (int16_t)sf[l];
}

/* Rays that stopped in this block, in the order they stopped: where the
 * scalar trace leaves them, their status and failing surface. Written without
 * branches (a permuted store per vector, like the live rays), sent to the
 * caller once the block is done. */
typedef struct stopped {
  double x[TRACE_BLOCK + 4] __attribute__((aligned(32)));
  double y[TRACE_BLOCK + 4] __attribute__((aligned(32)));
  double z[TRACE_BLOCK + 4] __attribute__((aligned(32)));
  double dx[TRACE_BLOCK + 4] __attribute__((aligned(32)));
  double dy[TRACE_BLOCK + 4] __attribute__((aligned(32)));
  double dz[TRACE_BLOCK + 4] __attribute__((aligned(32)));
  int64_t idx[TRACE_BLOCK + 4] __attribute__((aligned(32)));
  int64_t code[TRACE_BLOCK + 4] __attribute__((aligned(32))); /* status | surface << 8 */
  size_t m;
} stopped;

/* One surface over the block: kernel, then the live lanes compacted in place
 * (the store for vector i lands at w <= i, on lanes already read) and the
 * stopped ones appended to `dead`. */
AVX2_INLINE void surface_loop(const tsurf *s, tsurf_kind kind, trace_block *b, stopped *dead,
                              const trace_sink *k) {
  const size_t m = b->m;
  const __m256i sf = _mm256_set1_epi64x((int64_t)s->file_index << 8);
  const __m256i c_missed = _mm256_or_si256(sf, _mm256_set1_epi64x(RTF_RAY_MISSED));
  const __m256i c_clipped = _mm256_or_si256(sf, _mm256_set1_epi64x(RTF_RAY_CLIPPED));
  const __m256i c_tir = _mm256_or_si256(sf, _mm256_set1_epi64x(RTF_RAY_TIR));
  size_t w = 0, dw = dead->m;
  const int split = kind == TSURF_SPHERE || kind == TSURF_SPHERE_PASS;
  if (split)
    for (size_t i = 0; i < m; i += 4) {
      lanes r = load_lanes(b, i);
      __m256d t, a = _mm256_setzero_pd();
      b->flags[i / 4] = (uint8_t)roots(s, kind, &r, &t, &a);
      _mm256_store_pd(b->t + i, t);
      _mm256_store_pd(b->a + i, a);
    }
  if (kind == TSURF_SPHERE)
    for (size_t i = 0; i < m; i += 4) {
      lanes r = load_lanes(b, i);
      __m256d a;
      b->flags[i / 4] |= (uint8_t)snell_sphere(s, &r, _mm256_load_pd(b->t + i), &a);
      _mm256_store_pd(b->a + i, a);
    }
  for (size_t i = 0; i < m; i += 4) {
    lanes r = load_lanes(b, i), o;
    __m256d t, a = _mm256_setzero_pd();
    int flags;
    if (split) {
      t = _mm256_load_pd(b->t + i);
      a = _mm256_load_pd(b->a + i);
      flags = b->flags[i / 4];
    } else {
      flags = roots(s, kind, &r, &t, &a);
    }
    outcome oc = move(s, kind, &r, t, a, flags, &o);
    int valid = m - i >= 4 ? 15 : (1 << (m - i)) - 1;
    int alive = valid & oc.met & oc.inside & oc.refracted, gone = valid & ~alive;
    __m256i id = _mm256_load_si256((const __m256i *)(b->idx + i));
    /* Stopped lanes: missed ones where they were, the others on the surface;
     * all with their incoming direction. */
    if (!gone) {
      /* Every valid lane goes on (a prefix of the vector): no permutation. */
      _mm256_storeu_pd(b->x + w, o.x);
      _mm256_storeu_pd(b->y + w, o.y);
      _mm256_storeu_pd(b->z + w, o.z);
      _mm256_storeu_pd(b->dx + w, o.dx);
      _mm256_storeu_pd(b->dy + w, o.dy);
      _mm256_storeu_pd(b->dz + w, o.dz);
      _mm256_storeu_si256((__m256i *)(b->idx + w), id);
      w += (size_t)__builtin_popcount((unsigned)alive);
      continue;
    }
    if (gone == 15 && contiguous(b->idx + i)) {
      /* Four neighbours stop together (common where an aperture clips a
       * whole bundle): straight out, not through the stopped list. */
      int st[4], sf[4] = {s->file_index, s->file_index, s->file_index, s->file_index};
      for (int l = 0; l < 4; l++)
        st[l] = !(oc.met >> l & 1) ? RTF_RAY_MISSED
                : !(oc.inside >> l & 1) ? RTF_RAY_CLIPPED : RTF_RAY_TIR;
      __m256d met = oc.met == 15 ? _mm256_castsi256_pd(_mm256_set1_epi64x(-1)) :
                    _mm256_castsi256_pd(_mm256_cmpgt_epi64(
                        _mm256_and_si256(_mm256_set1_epi64x(oc.met), _mm256_setr_epi64x(1, 2, 4, 8)),
                        _mm256_setzero_si256()));
      put4(k, b->idx[i], _mm256_blendv_pd(r.x, o.x, met), _mm256_blendv_pd(r.y, o.y, met),
           _mm256_blendv_pd(r.z, o.z, met), r.dx, r.dy, r.dz, st, sf);
      continue;
    }
    __m256i perm = _mm256_load_si256((const __m256i *)compact_perm[gone]);
    __m256d met = _mm256_castsi256_pd(_mm256_cmpgt_epi64(
        _mm256_and_si256(_mm256_set1_epi64x(oc.met), _mm256_setr_epi64x(1, 2, 4, 8)),
        _mm256_setzero_si256()));
    __m256d ins = _mm256_castsi256_pd(_mm256_cmpgt_epi64(
        _mm256_and_si256(_mm256_set1_epi64x(oc.inside), _mm256_setr_epi64x(1, 2, 4, 8)),
        _mm256_setzero_si256()));
    __m256i code = _mm256_castpd_si256(_mm256_blendv_pd(
        _mm256_castsi256_pd(c_missed),
        _mm256_blendv_pd(_mm256_castsi256_pd(c_clipped), _mm256_castsi256_pd(c_tir), ins), met));
    compact_store(dead->x + dw, _mm256_blendv_pd(r.x, o.x, met), perm);
    compact_store(dead->y + dw, _mm256_blendv_pd(r.y, o.y, met), perm);
    compact_store(dead->z + dw, _mm256_blendv_pd(r.z, o.z, met), perm);
    compact_store(dead->dx + dw, r.dx, perm);
    compact_store(dead->dy + dw, r.dy, perm);
    compact_store(dead->dz + dw, r.dz, perm);
    _mm256_storeu_si256((__m256i *)(dead->idx + dw), _mm256_permutevar8x32_epi32(id, perm));
    _mm256_storeu_si256((__m256i *)(dead->code + dw), _mm256_permutevar8x32_epi32(code, perm));
    dw += (size_t)__builtin_popcount((unsigned)gone);
    if (!alive) continue;
    perm = _mm256_load_si256((const __m256i *)compact_perm[alive]);
    compact_store(b->x + w, o.x, perm);
    compact_store(b->y + w, o.y, perm);
    compact_store(b->z + w, o.z, perm);
    compact_store(b->dx + w, o.dx, perm);
    compact_store(b->dy + w, o.dy, perm);
    compact_store(b->dz + w, o.dz, perm);
    _mm256_storeu_si256((__m256i *)(b->idx + w), _mm256_permutevar8x32_epi32(id, perm));
    w += (size_t)__builtin_popcount((unsigned)alive);
  }
  b->m = w;
  dead->m = dw;
}

/* ------------------------------------------------------------------------ */
/* Even aspheres: the passes of trace_impl.h (TRACE_ASPH_FAST_ITER), four rays
 * to a vector. The arithmetic is rearranged so that a Newton step costs one
 * square root and one division: with s = sqrt(1 - (1 + k) c^2 r^2),
 *   g  = z - c r^2 / (1 + s) - r^2 P        = N1 / (1 + s),
 *   g' = dz - 2 (c / (2 s) + P + r^2 P') x.d = N2 / s,
 * so the step g / g' is N1 s / ((1 + s) N2); and the normal, along
 * (2 S' x, 2 S' y, -1) with S' = dsag/d(r^2), is along (2 S' s x, 2 S' s y, -s),
 * where S' s = c / 2 + (P + r^2 P') s needs no division. A lane leaves the
 * fast path where the one-ray step would leave its plain iteration: s = 0 or
 * beyond the valid aperture (there the one-ray g' is not finite), g' = 0,
 * anything not finite. The results differ from the one-ray step's by
 * rounding only (test_trace, test_asphere: 1e-12 mm). */

typedef struct asph_consts {
  __m256d c, hc, ec2, tol, zs;
  const double *a;
  int nterms;
} asph_consts;

/* The polynomial part at r^2 for four rays: P(u) = sum a_i u^i and P'(u). */
AVX2_INLINE void asph_poly4(const asph_consts *K, __m256d r2, __m256d *P, __m256d *dP) {
  __m256d p = _mm256_setzero_pd(), d = _mm256_setzero_pd();
  for (int i = K->nterms - 1; i >= 0; i--) {
    d = _mm256_fmadd_pd(d, r2, p);
    p = _mm256_fmadd_pd(p, r2, _mm256_set1_pd(K->a[i]));
  }
  *P = p;
  *dP = d;
}

/* The Newton step g / g' at t for four rays (frame of the surface: pz from
 * its vertex); returns the lanes where it is a plain step (inside the valid
 * aperture, s > 0, g' != 0, all finite). */
AVX2_INLINE int asph_step4(const asph_consts *K, const lanes *r, __m256d pz, __m256d t,
                           __m256d *step) {
  const __m256d one = _mm256_set1_pd(1.0), zero = _mm256_setzero_pd();
  const __m256d inf = _mm256_set1_pd(INFINITY);
  __m256d x = _mm256_fmadd_pd(t, r->dx, r->x), y = _mm256_fmadd_pd(t, r->dy, r->y);
  __m256d z = _mm256_fmadd_pd(t, r->dz, pz);
  __m256d r2 = _mm256_fmadd_pd(x, x, _mm256_mul_pd(y, y));
  __m256d q = _mm256_fnmadd_pd(K->ec2, r2, one);
  __m256d sq = _mm256_sqrt_pd(_mm256_max_pd(q, zero)), s1 = _mm256_add_pd(one, sq);
  __m256d P, dP;
  asph_poly4(K, r2, &P, &dP);
  __m256d xd = _mm256_fmadd_pd(x, r->dx, _mm256_mul_pd(y, r->dy));
  /* N1 = (z - r^2 P)(1 + s) - c r^2; N2 = (dz - 2 (P + r^2 P') x.d) s - c x.d. */
  __m256d n1 = _mm256_fmsub_pd(_mm256_fnmadd_pd(r2, P, z), s1, _mm256_mul_pd(K->c, r2));
  __m256d pd = _mm256_fmadd_pd(r2, dP, P);
  __m256d n2 = _mm256_fmsub_pd(_mm256_fnmadd_pd(_mm256_add_pd(pd, pd), xd, r->dz), sq,
                               _mm256_mul_pd(K->c, xd));
  *step = _mm256_div_pd(_mm256_mul_pd(n1, sq), _mm256_mul_pd(s1, n2));
  __m256d ok = _mm256_and_pd(_mm256_cmp_pd(q, zero, _CMP_GT_OQ), _mm256_cmp_pd(n2, zero, _CMP_NEQ_OQ));
  ok = _mm256_and_pd(ok, _mm256_cmp_pd(vabs(*step), inf, _CMP_LT_OQ));
  return _mm256_movemask_pd(ok);
}

/* The start of four rays: the conic's root on its vertex branch (the blended
 * forms of rtf_asphere_conic_root in one division), else the vertex plane;
 * *ok gets the lanes with a start. */
AVX2_INLINE __m256d asph_start4(const rtf_asphere *A, const lanes *r, __m256d pz, int *ok) {
  const __m256d zero = _mm256_setzero_pd(), one = _mm256_set1_pd(1.0);
  const __m256d sign = _mm256_set1_pd(-0.0), inf = _mm256_set1_pd(INFINITY);
  const double ev = 1 + A->k;
  const __m256d c = _mm256_set1_pd(A->c), e = _mm256_set1_pd(ev), ec = _mm256_set1_pd(ev * A->c);
  const __m256d px = r->x, py = r->y, dx = r->dx, dy = r->dy, dz = r->dz;
  __m256d ezd = _mm256_mul_pd(e, dz);
  __m256d a = _mm256_mul_pd(c, _mm256_fmadd_pd(dx, dx, _mm256_fmadd_pd(dy, dy, _mm256_mul_pd(ezd, dz))));
  __m256d B = _mm256_fmsub_pd(c, _mm256_fmadd_pd(px, dx, _mm256_fmadd_pd(py, dy, _mm256_mul_pd(ezd, pz))), dz);
  __m256d Cq = _mm256_fmsub_pd(
      c, _mm256_fmadd_pd(px, px, _mm256_fmadd_pd(py, py, _mm256_mul_pd(e, _mm256_mul_pd(pz, pz)))),
      _mm256_add_pd(pz, pz));
  __m256d disc = _mm256_fmsub_pd(B, B, _mm256_mul_pd(a, Cq));
  __m256d sq = _mm256_sqrt_pd(_mm256_max_pd(disc, zero));
  __m256d sgn = _mm256_and_pd(_mm256_cmp_pd(dz, zero, _CMP_LT_OQ), sign);
  __m256d ssq = _mm256_xor_pd(sq, sgn);
  __m256d near = _mm256_cmp_pd(_mm256_xor_pd(B, sgn), zero, _CMP_LE_OQ);
  __m256d lin = _mm256_cmp_pd(a, zero, _CMP_EQ_OQ);
  /* near: Cq / (s sq - B); far: (-B - s sq) / a, or -Cq / (2 B) when a = 0. */
  __m256d num = _mm256_blendv_pd(_mm256_xor_pd(_mm256_add_pd(B, ssq), sign), _mm256_xor_pd(Cq, sign), lin);
  __m256d den = _mm256_blendv_pd(a, _mm256_add_pd(B, B), lin);
  num = _mm256_blendv_pd(num, Cq, near);
  den = _mm256_blendv_pd(den, _mm256_sub_pd(ssq, B), near);
  __m256d t = _mm256_div_pd(num, den);
  __m256d good = _mm256_and_pd(_mm256_cmp_pd(disc, zero, _CMP_GE_OQ),
                               _mm256_cmp_pd(vabs(t), inf, _CMP_LT_OQ));
  good = _mm256_and_pd(good, _mm256_cmp_pd(_mm256_mul_pd(ec, _mm256_fmadd_pd(t, dz, pz)), one, _CMP_LT_OQ));
  __m256d dz0 = _mm256_cmp_pd(dz, zero, _CMP_EQ_OQ);
  *ok = 15 & ~_mm256_movemask_pd(_mm256_andnot_pd(good, dz0));
  if (_mm256_movemask_pd(good) != 15) {
    __m256d tp = _mm256_div_pd(_mm256_xor_pd(pz, sign), dz);
    t = _mm256_blendv_pd(tp, t, good);
  }
  return t;
}

AVX2_INLINE __m256d lane_mask(int m) {
  return _mm256_castsi256_pd(_mm256_cmpgt_epi64(
      _mm256_and_si256(_mm256_set1_epi64x(m), _mm256_setr_epi64x(1, 2, 4, 8)), _mm256_setzero_si256()));
}

/* The aspheric surface over the block: start, Newton passes (a lane whose
 * step is within the tolerance is done, at the iterate after that step),
 * then on the converged lanes the last evaluation, move, clip and refraction;
 * lanes that left the fast path go through rtf_asphere_step. The live rays
 * are compacted and the stopped ones appended to `dead`. */
AVX2_INLINE void asphere_loop(const tsurf *s, trace_block *b, stopped *dead) {
  const rtf_asphere *A = s->asph;
  const size_t m = b->m;
  const int cap = A->max_iter > 0 ? A->max_iter : RTF_ASPHERE_MAX_ITER;
  const int fast = cap < TRACE_ASPH_FAST_ITER ? cap : TRACE_ASPH_FAST_ITER;
  const asph_consts K = {_mm256_set1_pd(A->c), _mm256_set1_pd(0.5 * A->c),
                         _mm256_set1_pd((1 + A->k) * A->c * A->c),
                         _mm256_set1_pd(A->tol_mm > 0 ? A->tol_mm : RTF_ASPHERE_TOL_MM),
                         _mm256_set1_pd(s->z), A->a, A->nterms};
  const __m256d zero = _mm256_setzero_pd(), one = _mm256_set1_pd(1.0), sign = _mm256_set1_pd(-0.0);
  trace_asph_scratch w;
  uint8_t act[TRACE_BLOCK / 4], done[TRACE_BLOCK / 4];
  size_t nl = 0;
  for (size_t i = 0; i < m; i += 4) {
    lanes r = load_lanes(b, i);
    __m256d pz = _mm256_sub_pd(r.z, K.zs);
    int valid = m - i >= 4 ? 15 : (1 << (m - i)) - 1, ok;
    _mm256_store_pd(w.t + i, asph_start4(A, &r, pz, &ok));
    act[i / 4] = (uint8_t)(ok & valid);
    done[i / 4] = 0;
    if (act[i / 4]) w.live[nl++] = (uint16_t)(i / 4);
  }
  /* Pass it evaluates the it-th iterate: up to `fast` steps, then the check
   * of the last iterate in the finish below. */
  for (int it = 1; it <= fast && nl; it++) {
    size_t nn = 0;
    for (size_t j = 0; j < nl; j++) {
      size_t v = w.live[j], i = 4 * v;
      lanes r = load_lanes(b, i);
      __m256d t0 = _mm256_load_pd(w.t + i), step;
      int on = act[v] & asph_step4(&K, &r, _mm256_sub_pd(r.z, K.zs), t0, &step);
      _mm256_store_pd(w.t + i, _mm256_blendv_pd(t0, _mm256_sub_pd(t0, step), lane_mask(on)));
      int conv = on & _mm256_movemask_pd(_mm256_cmp_pd(vabs(step), K.tol, _CMP_LE_OQ));
      done[v] |= (uint8_t)conv;
      act[v] = (uint8_t)(on & ~conv);
      if (act[v]) w.live[nn++] = (uint16_t)v;
    }
    nl = nn;
  }
  /* Move, clip, refract the converged lanes; the rest by the one-ray step. */
  const __m256d sa2 = _mm256_set1_pd(s->sa2), inf = _mm256_set1_pd(INFINITY);
  const __m256d eta = _mm256_set1_pd(s->eta), eta2 = _mm256_set1_pd(s->eta * s->eta);
  const int refract = s->n_in != s->n_out;
  size_t wr = 0, dw = dead->m;
  for (size_t i = 0; i < m; i += 4) {
    lanes r = load_lanes(b, i);
    __m256d t = _mm256_load_pd(w.t + i), pz = _mm256_sub_pd(r.z, K.zs);
    __m256d x = _mm256_fmadd_pd(t, r.dx, r.x), y = _mm256_fmadd_pd(t, r.dy, r.y);
    __m256d zl = _mm256_fmadd_pd(t, r.dz, pz), z = _mm256_add_pd(zl, K.zs);
    __m256d r2 = _mm256_fmadd_pd(x, x, _mm256_mul_pd(y, y));
    /* The last iterate must be where the one-ray step's would be: inside the
     * valid aperture with finite g and g' (else that step halves). */
    __m256d q = _mm256_fnmadd_pd(K.ec2, r2, one);
    __m256d sq = _mm256_sqrt_pd(_mm256_max_pd(q, zero));
    __m256d P, dP;
    asph_poly4(&K, r2, &P, &dP);
    /* S' s = c / 2 + (P + r^2 P') s; g (1 + s) as N1 above. */
    __m256d sus = _mm256_fmadd_pd(_mm256_fmadd_pd(r2, dP, P), sq, K.hc);
    __m256d n1 = _mm256_fmsub_pd(_mm256_fnmadd_pd(r2, P, zl), _mm256_add_pd(one, sq),
                                 _mm256_mul_pd(K.c, r2));
    __m256d fine = _mm256_and_pd(_mm256_cmp_pd(q, zero, _CMP_GT_OQ),
                                 _mm256_cmp_pd(vabs(_mm256_add_pd(n1, sus)), inf, _CMP_LT_OQ));
    int keep = done[i / 4] & _mm256_movemask_pd(fine);
    int inside = _mm256_movemask_pd(_mm256_cmp_pd(r2, sa2, _CMP_NGT_UQ)), nottir = 15;
    __m256d odx = r.dx, ody = r.dy, odz = r.dz;
    if (refract && (keep & inside)) {
      __m256d su2 = _mm256_add_pd(sus, sus);
      __m256d nx = _mm256_mul_pd(su2, x), ny = _mm256_mul_pd(su2, y);
      __m256d inv = _mm256_div_pd(one, _mm256_sqrt_pd(_mm256_fmadd_pd(nx, nx, _mm256_fmadd_pd(ny, ny, q))));
      nx = _mm256_mul_pd(nx, inv);
      ny = _mm256_mul_pd(ny, inv);
      __m256d nz = _mm256_xor_pd(_mm256_mul_pd(sq, inv), sign);
      __m256d ci = _mm256_fmadd_pd(nx, r.dx, _mm256_fmadd_pd(ny, r.dy, _mm256_mul_pd(nz, r.dz)));
      /* Snell's law with the normal turned so that cos i > 0:
       * d' = eta d + (sqrt(k) - eta |ci|) sign(ci) n; the unit normal keeps
       * d' unit to rounding, so it is not renormalised (as for spheres). */
      __m256d k = _mm256_fmadd_pd(eta2, _mm256_fmsub_pd(ci, ci, one), one);
      nottir = _mm256_movemask_pd(_mm256_cmp_pd(k, zero, _CMP_NLT_UQ));
      __m256d rk = _mm256_or_pd(_mm256_sqrt_pd(_mm256_max_pd(k, zero)), _mm256_and_pd(ci, sign));
      __m256d a = _mm256_fnmadd_pd(eta, ci, rk);
      odx = _mm256_fmadd_pd(a, nx, _mm256_mul_pd(eta, r.dx));
      ody = _mm256_fmadd_pd(a, ny, _mm256_mul_pd(eta, r.dy));
      odz = _mm256_fmadd_pd(a, nz, _mm256_mul_pd(eta, r.dz));
    }
    int alive = keep & inside & nottir;
    size_t nlane = m - i >= 4 ? 4 : m - i;
    __m256i id = _mm256_load_si256((const __m256i *)(b->idx + i));
    if (alive == (1 << nlane) - 1) {
      /* Every lane goes on: no per-lane work (wr <= i: lanes already read). */
      _mm256_storeu_pd(b->x + wr, x);
      _mm256_storeu_pd(b->y + wr, y);
      _mm256_storeu_pd(b->z + wr, z);
      _mm256_storeu_pd(b->dx + wr, odx);
      _mm256_storeu_pd(b->dy + wr, ody);
      _mm256_storeu_pd(b->dz + wr, odz);
      _mm256_storeu_si256((__m256i *)(b->idx + wr), id);
      wr += nlane;
      continue;
    }
    double ox[4], oy[4], oz[4], ex[4], ey[4], ez[4];
    _mm256_storeu_pd(ox, x);
    _mm256_storeu_pd(oy, y);
    _mm256_storeu_pd(oz, z);
    _mm256_storeu_pd(ex, odx);
    _mm256_storeu_pd(ey, ody);
    _mm256_storeu_pd(ez, odz);
    for (size_t l = 0; l < nlane; l++) {
      size_t qi = i + l;
      double p[3] = {b->x[qi], b->y[qi], b->z[qi]}, d[3] = {b->dx[qi], b->dy[qi], b->dz[qi]};
      int st;
      if (!(keep >> l & 1)) {
        st = rtf_asphere_step(A, s->z, s->sa2, s->n_in, s->n_out, p, d);
      } else {
        p[0] = ox[l], p[1] = oy[l], p[2] = oz[l];
        st = !(inside >> l & 1) ? RTF_RAY_CLIPPED : !(nottir >> l & 1) ? RTF_RAY_TIR : RTF_RAY_PASS;
        if (st == RTF_RAY_PASS) d[0] = ex[l], d[1] = ey[l], d[2] = ez[l];
      }
      int64_t idl = b->idx[qi];
      if (st != RTF_RAY_PASS) {
        dead->x[dw] = p[0];
        dead->y[dw] = p[1];
        dead->z[dw] = p[2];
        dead->dx[dw] = d[0];
        dead->dy[dw] = d[1];
        dead->dz[dw] = d[2];
        dead->idx[dw] = idl;
        dead->code[dw] = st | (int64_t)s->file_index << 8;
        dw++;
        continue;
      }
      b->x[wr] = p[0];
      b->y[wr] = p[1];
      b->z[wr] = p[2];
      b->dx[wr] = d[0];
      b->dy[wr] = d[1];
      b->dz[wr] = d[2];
      b->idx[wr] = idl;
      wr++;
    }
  }
  b->m = wr;
  dead->m = dw;
}

/* The output plane or sphere over the live rays, each written out. */
AVX2_INLINE void output_loop(const rtf_output *op, trace_block *b, const trace_sink *k) {
  const size_t m = b->m;
  const __m256d zero = _mm256_setzero_pd(), zo = _mm256_set1_pd(op->z_mm);
  for (size_t i = 0; i < m; i += 4) {
    __m256d x = _mm256_load_pd(b->x + i), y = _mm256_load_pd(b->y + i), z = _mm256_load_pd(b->z + i);
    __m256d dx = _mm256_load_pd(b->dx + i), dy = _mm256_load_pd(b->dy + i);
    __m256d dz = _mm256_load_pd(b->dz + i), t, ok;
    if (op->kind == RTF_OUTPUT_PLANE) {
      ok = _mm256_cmp_pd(dz, zero, _CMP_GT_OQ);
      t = _mm256_div_pd(_mm256_sub_pd(zo, z), dz);
    } else {
      /* First intersection ahead of the ray: -b - sq, else -b + sq. */
      __m256d qz = _mm256_sub_pd(z, zo);
      __m256d bb = _mm256_fmadd_pd(x, dx, _mm256_fmadd_pd(y, dy, _mm256_mul_pd(qz, dz)));
      __m256d qq = _mm256_fmadd_pd(x, x, _mm256_fmadd_pd(y, y, _mm256_mul_pd(qz, qz)));
      __m256d cc = _mm256_sub_pd(qq, _mm256_set1_pd(op->radius_mm * op->radius_mm));
      __m256d disc = _mm256_fmsub_pd(bb, bb, cc);
      __m256d sq = _mm256_sqrt_pd(_mm256_max_pd(disc, zero));
      __m256d nb = _mm256_sub_pd(zero, bb), t1 = _mm256_sub_pd(nb, sq), t2 = _mm256_add_pd(nb, sq);
      t = _mm256_blendv_pd(t1, t2, _mm256_cmp_pd(t1, zero, _CMP_LE_OQ));
      ok = _mm256_and_pd(_mm256_cmp_pd(disc, zero, _CMP_NLT_UQ), _mm256_cmp_pd(t, zero, _CMP_NLE_UQ));
    }
    __m256d nx = _mm256_blendv_pd(x, _mm256_fmadd_pd(t, dx, x), ok);
    __m256d ny = _mm256_blendv_pd(y, _mm256_fmadd_pd(t, dy, y), ok);
    __m256d nz = _mm256_blendv_pd(z, op->kind == RTF_OUTPUT_PLANE ? zo : _mm256_fmadd_pd(t, dz, z), ok);
    int okm = _mm256_movemask_pd(ok);
    size_t nl = m - i < 4 ? m - i : 4;
    if (nl == 4 && contiguous(b->idx + i)) {
      int st[4], sf[4] = {-1, -1, -1, -1};
      for (int l = 0; l < 4; l++) st[l] = okm >> l & 1 ? RTF_RAY_PASS : RTF_RAY_MISSED_OUTPUT;
      put4(k, b->idx[i], nx, ny, nz, dx, dy, dz, st, sf);
      continue;
    }
    double ox[4], oy[4], oz[4];
    _mm256_storeu_pd(ox, nx);
    _mm256_storeu_pd(oy, ny);
    _mm256_storeu_pd(oz, nz);
    for (size_t l = 0; l < nl; l++)
      trace_sink_put(k, b->idx[i + l], ox[l], oy[l], oz[l], b->dx[i + l], b->dy[i + l], b->dz[i + l],
                     okm >> l & 1 ? RTF_RAY_PASS : RTF_RAY_MISSED_OUTPUT, -1);
  }
}

AVX2_FN void trace_block_avx2(const rtf_tracer *tr, const rtf_raybatch *in, size_t at, size_t n,
                              const trace_sink *k) {
  trace_block b;
  size_t i = 0;
  for (; i + 4 <= n; i += 4) {
    _mm256_store_pd(b.x + i, _mm256_loadu_pd(in->ox + at + i));
    _mm256_store_pd(b.y + i, _mm256_loadu_pd(in->oy + at + i));
    _mm256_store_pd(b.z + i, _mm256_loadu_pd(in->oz + at + i));
    _mm256_store_pd(b.dx + i, _mm256_loadu_pd(in->dx + at + i));
    _mm256_store_pd(b.dy + i, _mm256_loadu_pd(in->dy + at + i));
    _mm256_store_pd(b.dz + i, _mm256_loadu_pd(in->dz + at + i));
  }
  for (; i < n; i++) {
    b.x[i] = in->ox[at + i];
    b.y[i] = in->oy[at + i];
    b.z[i] = in->oz[at + i];
    b.dx[i] = in->dx[at + i];
    b.dy[i] = in->dy[at + i];
    b.dz[i] = in->dz[at + i];
  }
  /* The lanes past n in the last vector are never valid; give them numbers
   * so that the kernels compute nothing undefined there. */
  for (; i % 4; i++) b.x[i] = b.y[i] = b.z[i] = b.dx[i] = b.dy[i] = 0, b.dz[i] = 1;
  __m256i id = _mm256_add_epi64(_mm256_set1_epi64x((int64_t)at), _mm256_setr_epi64x(0, 1, 2, 3));
  for (size_t j = 0; j < n; j += 4, id = _mm256_add_epi64(id, _mm256_set1_epi64x(4)))
    _mm256_store_si256((__m256i *)(b.idx + j), id);
  b.m = n;
  stopped dead;
  dead.m = 0;
  for (size_t j = 0; j < tr->n && b.m; j++) {
    const tsurf *s = &tr->fwd[j];
    switch (s->kind) {
    case TSURF_SPHERE: surface_loop(s, TSURF_SPHERE, &b, &dead, k); break;
    case TSURF_SPHERE_PASS: surface_loop(s, TSURF_SPHERE_PASS, &b, &dead, k); break;
    case TSURF_FLAT: surface_loop(s, TSURF_FLAT, &b, &dead, k); break;
    case TSURF_FLAT_PASS: surface_loop(s, TSURF_FLAT_PASS, &b, &dead, k); break;
    case TSURF_ASPHERE: asphere_loop(s, &b, &dead); break;
    default: trace_surface_portable(s, &b, k); break;
    }
  }
  size_t j = 0;
  for (; j + 4 <= dead.m; j += 4) {
    if (!contiguous(dead.idx + j)) {
      for (size_t l = j; l < j + 4; l++)
        trace_sink_put(k, dead.idx[l], dead.x[l], dead.y[l], dead.z[l], dead.dx[l], dead.dy[l],
                       dead.dz[l], (int)(dead.code[l] & 0xff), (int)(dead.code[l] >> 8));
      continue;
    }
    int st[4], sf[4];
    for (int l = 0; l < 4; l++) {
      st[l] = (int)(dead.code[j + l] & 0xff);
      sf[l] = (int)(dead.code[j + l] >> 8);
    }
    put4(k, dead.idx[j], _mm256_loadu_pd(dead.x + j), _mm256_loadu_pd(dead.y + j),
         _mm256_loadu_pd(dead.z + j), _mm256_loadu_pd(dead.dx + j), _mm256_loadu_pd(dead.dy + j),
         _mm256_loadu_pd(dead.dz + j), st, sf);
  }
  for (; j < dead.m; j++)
    trace_sink_put(k, dead.idx[j], dead.x[j], dead.y[j], dead.z[j], dead.dx[j], dead.dy[j],
                   dead.dz[j], (int)(dead.code[j] & 0xff), (int)(dead.code[j] >> 8));
  if (!b.m) return;
  if (tr->out.kind == RTF_OUTPUT_FRONT) {
    for (size_t j = 0; j < b.m; j++)
      trace_sink_put(k, b.idx[j], b.x[j], b.y[j], b.z[j], b.dx[j], b.dy[j], b.dz[j], RTF_RAY_PASS, -1);
    return;
  }
  output_loop(&tr->out, &b, k);
}

#else

/* Not an x86-64 GNU compiler: trace.c never selects this path. */
void trace_block_avx2(const rtf_tracer *tr, const rtf_raybatch *in, size_t at, size_t n,
                      const trace_sink *k) {
  trace_block_portable(tr, in, at, n, k);
}

#endif
