/* raypass_nnmask.c: the "nnmask" ray-pass function: a signed-distance grid
 * over (field height, |px|, py) on the ray-pass plane, built with FLANN from
 * the nearest labelled samples and boundary points, queried by trilinear
 * interpolation without FLANN. Invariant: a mask holds, per sampled height
 * (a slice), a centre cy and nu x nv quantised signed distances on a cell
 * common to all slices; a query passes where the interpolated distance is
 * >= 0. Non-convex and multi-part pass regions stay possible.
 *
 * Slice k's nodes lie at (i su, cy_k + (j - (nv - 1) / 2) sv), i < nu,
 * j < nv, px >= 0 only (pass regions are symmetric about the meridional
 * plane; queries read |px|); the cell (su, sv) is the same for all slices,
 * so that a query reads the same node coordinates in both of its slices.
 * The frame holds every slice's passing region (about its own centre) with
 * two cells to spare on each side (none at px = 0), so every node on the
 * rim lies outside; beyond the frame a slice reads the rim less the
 * distance to it. A node's value is the distance to the nearest boundary
 * point, signed (pass +, fail -), in units of q = min(su, sv) / RP_Q,
 * clamped to int16.
 *  - with boundary points (boundary.h; bisected through the lens): they are
 *    joined in their direction order into a closed curve (mirrored to
 *    px < 0), the radius about their centre linear in the angle between two
 *    of them, densified to an eighth of a cell. Within 3.5 sample spacings of
 *    the curve a node's sign is the curve's side; farther out it is the
 *    label of its nearest sample, and samples that change label there (a
 *    region not star-shaped about the centre) add the midpoints to their
 *    nearest sample of the other label as boundary points.
 *  - without them (two-class samples): the midpoints between each sample
 *    and its nearest sample of the other label, where they are neighbours
 *    (within 3.5 spacings), are the boundary points; the sign is the
 *    nearest sample's label.
 *  - one-class (failed samples without positions, as in Zemax dumps):
 *    phi = one_class x spacing - distance to the nearest passing sample.
 *
 * Grid size, chosen by the data: a cell of half the data's resolution at
 * the finest slice (the spacing of the boundary points along the boundary,
 * else the samples' median nearest-neighbour distance), nu : nv as the
 * largest region's half width to its height, then scaled down to fit
 * RTF_NNMASK_BYTES both in memory and as JSON (the JSON bound, 8/3 bytes a
 * node, is the tighter).
 *
 * Query at height r between slices a = k and b = k + 1 (weight t toward b):
 * the centre c = cy_a + t (cy_b - cy_a); each slice is read at (|px|,
 * py - c) about its own centre (regions slide with r as the ellipses'
 * centres do), bilinearly; phi = (1 - t) phi_a + t phi_b. Next to a
 * degenerate slice (RP_DEGENERATE: a region shrunk to a point at the
 * field's edge, or none) the other slice's region is scaled toward it
 * instead. Refused: r outside the sampled heights, and (two-class) a point
 * farther from the centre than the samples reached plus refuse x spacing,
 * at each slice with weight.
 *
 * JSON (an extension; pbrt-v4 knows no such method; DESIGN.md section 4):
 * "positions", "centersY" (per slice), "refuseRadius" (per slice,
 * two-class only), "cellX", "cellY" (mm), "nx", "ny", "sdf" (base64 of the
 * int16 values, little-endian, slice by slice, row j by row, i fastest),
 * "oneClass", "refuse", "oneClassRadius". The earlier form ("counts", "px",
 * "py", "labels": the samples themselves) still loads: its samples are
 * rebuilt into a grid (that needs FLANN; the grid form does not).
 * Threads: a mask is read-only after building; queries share nothing. */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raypass_nnmask_impl.h"

void nnmask_free(void *p) {
  mask *m = p;
  if (!m) return;
  rtf_free(m->h), rtf_free(m->cy), rtf_free(m->rr);
  rtf_free(m->pbox), rtf_free(m->g), rtf_free(m->row), rtf_free(m->lo), rtf_free(m->tf);
  rtf_free(m);
}

mask *nnmask_alloc(size_t nh, int nu, int nv) {
  mask *m = rtf_calloc(1, sizeof *m);
  if (!m) return NULL;
  m->nh = nh;
  m->ns = nh > 1 ? nh : 2;
  m->ni = nh > 1 ? nh - 1 : 1;
  m->nu = nu, m->nv = nv;
  m->nb = 4 * nh;
  m->h = rtf_malloc_array(nh + 1, sizeof(double));
  m->cy = rtf_malloc_array(nh, sizeof(double));
  m->rr = rtf_malloc_array(nh, sizeof(double));
  m->pbox = rtf_malloc_array(3 * nh, sizeof(double));
  m->g = rtf_malloc_array(m->ns * (size_t)nu * (size_t)nv, sizeof(int16_t));
  m->row = rtf_malloc_array(m->ni * ROW, sizeof(double));
  m->lo = rtf_malloc_array(m->nb, sizeof(int32_t));
  m->tf = rtf_malloc_array(m->ni + 1, sizeof(float));
  if (!m->h || !m->cy || !m->rr || !m->pbox || !m->g || !m->row || !m->lo || !m->tf) {
    nnmask_free(m);
    return NULL;
  }
  return m;
}

static void float_heights(mask *m);

void nnmask_finish(mask *m) {
  size_t nh = m->nh, S = slice_size(m);
  m->h[nh] = INFINITY;
  if (m->nh == 1) memcpy(m->g + S, m->g, S * sizeof *m->g);
  /* passing boxes, a cell wider than the passing nodes */
  for (size_t k = 0; k < nh; k++) {
    const int16_t *s = m->g + k * S;
    int imax = -1, jmin = m->nv, jmax = -1;
    for (int j = 0; j < m->nv; j++)
      for (int i = 0; i < m->nu; i++)
        if (s[(size_t)j * (size_t)m->nu + (size_t)i] >= 0) {
          imax = i > imax ? i : imax;
          jmin = j < jmin ? j : jmin;
          jmax = j > jmax ? j : jmax;
        }
    double *b = m->pbox + 3 * k, half = 0.5 * (m->nv - 1);
    if (imax < 0) {
      b[0] = b[1] = b[2] = NAN;
      continue;
    }
    b[0] = (imax + 1) * m->su;
    b[1] = m->cy[k] + (jmin - 1 - half) * m->sv;
    b[2] = m->cy[k] + (jmax + 1 - half) * m->sv;
  }
  for (size_t k = 0; k < m->ni; k++) {
    size_t a = k, b = k + 1 < nh ? k + 1 : k;
    double *w = m->row + ROW * k;
    const double *pa = m->pbox + 3 * a, *pb = m->pbox + 3 * b;
    const double ea = isnan(pa[0]) ? 0 : fmax(pa[0], 0.5 * (pa[2] - pa[1]));
    const double eb = isnan(pb[0]) ? 0 : fmax(pb[0], 0.5 * (pb[2] - pb[1]));
    w[0] = m->h[a];
    w[1] = b > a ? 1 / (m->h[b] - m->h[a]) : 0;
    w[2] = m->cy[a];
    w[3] = m->cy[b] - m->cy[a];
    w[4] = m->rr[a] * m->rr[a];
    w[5] = m->rr[b] * m->rr[b];
    w[6] = b > a && eb < RP_DEGENERATE * ea;
    w[7] = b > a && ea < RP_DEGENERATE * eb;
  }
  m->q = fmin(m->su, m->sv) / RP_Q;
  m->iu = 1 / m->su, m->iv = 1 / m->sv;
  m->qf = (float)m->q, m->iuf = (float)m->iu, m->ivf = (float)m->iv, m->suf = (float)m->su;
  m->svf = (float)m->sv, m->halff = (float)(0.5 * (m->nv - 1));
  m->umaxf = (float)(m->nu - 1), m->vmaxf = (float)(m->nv - 1);
  {
    int gmax = 0, du = 0, dv = 0;
    for (size_t k = 0; k < m->ns; k++)
      for (int j = 0; j < m->nv; j++)
        for (int i = 0; i < m->nu; i++) {
          const int16_t *p = m->g + k * S + (size_t)j * (size_t)m->nu + (size_t)i;
          gmax = abs(p[0]) > gmax ? abs(p[0]) : gmax;
          if (i + 1 < m->nu) du = abs(p[1] - p[0]) > du ? abs(p[1] - p[0]) : du;
          if (j + 1 < m->nv) dv = abs(p[m->nu] - p[0]) > dv ? abs(p[m->nu] - p[0]) : dv;
        }
    m->amax = gmax * m->q;
    m->lip = m->q * fmax(du / m->su, dv / m->sv);
    m->frame = fmax((m->nu - 1) * m->su, (m->nv - 1) * m->sv);
  }
  /* buckets: lo[j] is an interval at or below every height in bucket j,
   * cmax the compares that reach the right one from it */
  double h0 = m->h[0], span = m->h[nh - 1] - h0;
  m->iw = span > 0 ? (double)m->nb / span : 0;
  int cmax = 0;
  for (size_t j = 0; j < m->nb; j++) {
    double s0 = h0 + (double)j / (m->iw > 0 ? m->iw : 1), s1 = h0 + (double)(j + 1) / (m->iw > 0 ? m->iw : 1);
    long lo = 0, hi = 0;
    for (size_t k = 0; k < nh; k++) {
      /* a rounding's width on either side of the bucket's ends */
      if (m->h[k] < s0 - 1e-9 * (1 + fabs(s0))) lo = (long)k;
      if (m->h[k] <= s1 + 1e-9 * (1 + fabs(s1))) hi = (long)k;
    }
    m->lo[j] = (int32_t)lo;
    if (hi - lo + 1 > cmax) cmax = (int)(hi - lo + 1);
  }
  m->cmax = nh > 1 ? cmax : 0;
  /* evenly spaced heights (data sets are sampled so): the interval is
   * floor((rc - h0) idh), clamped; rounding can leave t a hair outside
   * [0, 1], which changes nothing */
  m->uniform = nh > 1;
  for (size_t k = 1; k < nh && m->uniform; k++) {
    double want = h0 + span * (double)k / (double)(nh - 1);
    m->uniform = fabs(m->h[k] - want) <= 1e-12 * (fabs(span) + fabs(h0));
  }
  m->idh = nh > 1 && span > 0 ? (double)(nh - 1) / span : 0;
  float_heights(m);
}

/* ---- queries ---- */

/* Interval of rc (clamped into the heights). */
static inline size_t interval_of(const mask *m, double rc) {
  if (m->uniform) {
    size_t k = (size_t)((rc - m->h[0]) * m->idh);
    return k < m->ni - 1 ? k : m->ni - 1;
  }
  double f = (rc - m->h[0]) * m->iw;
  size_t j = (size_t)f;
  j = j < m->nb ? j : m->nb - 1;
  size_t k = (size_t)m->lo[j];
  for (int q = 0; q < m->cmax; q++) k += m->h[k + 1] <= rc;
  return k < m->ni - 1 ? k : m->ni - 1;
}

/* Floats in their order as unsigned integers (-0 just below +0), and back. */
static uint32_t float_order(float f) {
  uint32_t b;
  memcpy(&b, &f, sizeof b);
  return b & 0x80000000u ? ~b : b | 0x80000000u;
}
static float float_of_order(uint32_t o) {
  const uint32_t b = o & 0x80000000u ? o & 0x7fffffffu : ~o;
  float f;
  memcpy(&f, &b, sizeof f);
  return f;
}

/* The mask's h0f, hlf and tf (raypass_nnmask_impl.h): each threshold by
 * bisection over the floats of [h0f, hlf] on interval_of itself, which is
 * monotone in rc (the product with idh, or the buckets and compares, of a
 * rounded difference). */
static void float_heights(mask *m) {
  const double h0 = m->h[0], hl = m->h[m->nh - 1];
  float a = (float)h0, b = (float)hl;
  if ((double)a < h0) a = nextafterf(a, INFINITY);
  if ((double)b > hl) b = nextafterf(b, -INFINITY);
  m->h0f = a, m->hlf = b;
  m->tf[0] = -INFINITY;
  m->tf[m->ni] = INFINITY;
  for (size_t k = 1; k < m->ni; k++) {
    if (!(a <= b) || interval_of(m, b) < k) {
      m->tf[k] = INFINITY;
      continue;
    }
    /* the smallest float of [a, b] whose interval is >= k: at lo < hi */
    uint32_t lo = float_order(a), hi = float_order(b);
    if (interval_of(m, a) >= k) hi = lo;
    while (lo < hi) {
      const uint32_t mid = lo + (hi - lo) / 2;
      if (interval_of(m, float_of_order(mid)) >= k)
        hi = mid;
      else
        lo = mid + 1;
    }
    m->tf[k] = float_of_order(hi);
  }
}

/* Signed distance (mm) of one slice at continuous node coordinates (u, v):
 * bilinear in the frame (q mm a unit), and beyond it the rim's value less
 * the distance to the rim (in the L1 norm, mm), so that a region scaled
 * about its centre (below) still says how far outside a point lies. */
static inline double slice_at(const mask *m, const int16_t *s, double u, double v) {
  const double umax = m->nu - 1, vmax = m->nv - 1;
  const double uc = fmin(fmax(u, 0), umax), vc = fmin(fmax(v, 0), vmax);
  const double ext = fabs(u - uc) * m->su + fabs(v - vc) * m->sv;
  u = uc, v = vc;
  int iu = (int)u, iv = (int)v;
  iu = iu < m->nu - 2 ? iu : m->nu - 2;
  iv = iv < m->nv - 2 ? iv : m->nv - 2;
  const double fu = u - iu, fv = v - iv;
  const int16_t *p = s + (size_t)iv * (size_t)m->nu + (size_t)iu;
  const double g00 = p[0], g01 = p[1], g10 = p[m->nu], g11 = p[m->nu + 1];
  const double lo = g00 + fu * (g01 - g00), hi = g10 + fu * (g11 - g10);
  return (lo + fv * (hi - lo)) * m->q - ext;
}

/* One query, every input allowed (non-finite ones refused); *phi gets the
 * interpolated value whose sign decides (mm) and *mag the magnitude M of
 * the float query's rounding rule for this query (raypass.h). */
static inline uint8_t query_full(const mask *m, double r, double px, double py, double *phio, double *mag) {
  const double h0 = m->h[0], hl = m->h[m->nh - 1];
  const int ok = (r >= h0) & (r <= hl) & (fabs(px) < INFINITY) & (fabs(py) < INFINITY);
  const double rc = fmin(fmax(r, h0), hl);
  const size_t k = interval_of(m, rc);
  const double *w = m->row + ROW * k;
  const double t = (rc - w[0]) * w[1], c = w[2] + t * w[3];
  const double x = ok ? fabs(px) : 0, y = ok ? py - c : 0, half = 0.5 * (m->nv - 1);
  const size_t S = slice_size(m);
  /* weights and scales: (1 - t, 1) and (t, 1) between regular slices; the
   * region of a shrunk by 1 - t toward a degenerate b (ga), or of b by t
   * toward a degenerate a (gb); distances scale with the region */
  const double ga = w[6], gb = w[7], ma = fmax(1 - t, 1e-6), mb = fmax(t, 1e-6);
  const double da = 1 + ga * (ma - 1), db = 1 + gb * (mb - 1), inv = 1 / (da * db);
  const double sa = inv * db, sb = inv * da;
  const double wa = (1 - gb) * ((1 - t) + ga * (ma - (1 - t))), wb = (1 - ga) * (t + gb * (mb - t));
  const double pa = slice_at(m, m->g + k * S, x * sa * m->iu, y * sa * m->iv + half);
  const double pb = slice_at(m, m->g + (k + 1) * S, x * sb * m->iu, y * sb * m->iv + half);
  const double phi = wa * pa + wb * pb, d2 = x * x + y * y;
  const int refused = ((t < 1) ? d2 > w[4] : 1) & ((t > 0) ? d2 > w[5] : 1);
  const double P = x + fabs(y);
  *phio = phi;
  *mag = fmax(1, m->lip) * fmax(fmax(m->amax, m->frame), fmax(P * sa, P * sb));
  return (uint8_t)(!ok || refused ? RTF_RAYPASS_REFUSED : phi >= 0 ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL);
}

static inline uint8_t query(const mask *m, double r, double px, double py) {
  double phi, mag;
  return query_full(m, r, px, py, &phi, &mag);
}

int rtf_nnmask_phi(const rtf_raypass *rp, double r, double px, double py, double *phi, double *mag) {
  if (rp->method != &rtf_raypass_nnmask) return -1;
  return query_full(rp->state, r, px, py, phi, mag);
}

int rtf_nnmask_float_interval(const rtf_raypass *rp, float r, int *okf, size_t *kf, int *okd, size_t *kd) {
  if (rp->method != &rtf_raypass_nnmask) return -1;
  const mask *m = rp->state;
  const double h0 = m->h[0], hl = m->h[m->nh - 1];
  *okf = r >= m->h0f && r <= m->hlf;
  *okd = (double)r >= h0 && (double)r <= hl;
  /* the float query's clamp (a NAN height becomes h0f) and thresholds */
  const float rc = fminf(r >= m->h0f ? r : m->h0f, m->hlf);
  size_t k = 0;
  while (k + 1 < m->ni && m->tf[k + 1] <= rc) k++;
  *kf = k;
  *kd = interval_of(m, fmin(fmax((double)r, h0), hl));
  return 0;
}

static int mask_classify(const void *p, double r, double px, double py) { return query(p, r, px, py); }

static void classify_range(const void *p, size_t a, size_t n, const double *r, const double *px,
                           const double *py, uint8_t *out) {
  const mask *m = p;
  for (size_t i = a; i < n; i++) out[i] = query(m, r[i], px[i], py[i]);
}

/* The fused tables (raypass_impl.h's rp_mask_q): the whole-model batch
 * runs the same four-lane query inside its own pass. */
static void fused_tables(const mask *m, rp_mask_q *q) {
  *q = (rp_mask_q){.h = m->h, .row = m->row, .g = m->g, .lo = m->lo, .h0 = m->h[0],
                   .hl = m->h[m->nh - 1], .su = m->su, .sv = m->sv, .iu = m->iu, .iv = m->iv,
                   .q = m->q, .iw = m->iw, .idh = m->idh, .nu = m->nu, .nv = m->nv,
                   .S = (int)slice_size(m), .cmax = m->cmax, .uniform = m->uniform,
                   .nb1 = (int)m->nb - 1, .ni1 = (int)m->ni - 1};
}

static int mask_fused(const void *p, rp_fused *f) {
  f->kind = RP_FUSED_MASK;
  fused_tables(p, &f->mq);
  return 1;
}

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define HAVE_AVX2_QUERY 1
/* Four queries per step (raypass_impl.h's rp_mask_q4a and rp_mask_q4b, the
 * scalar query's arithmetic operation for operation), the first half over
 * a chunk before the second. */
/* The query on double inputs (r, px, py) or, where isf, on float inputs
 * (rf, xf, yf) widened to double (exact): then every answer is the double
 * query's on the widened values. */
__attribute__((target("avx2"), always_inline)) static inline __m256d load4(const double *d, const float *f,
                                                                           size_t i, const int isf) {
  return isf ? _mm256_cvtps_pd(_mm_loadu_ps(f + i)) : _mm256_loadu_pd(d + i);
}

__attribute__((target("avx2"), always_inline)) static inline void classify_avx2_k(
    const mask *m, size_t n, const double *r, const double *px, const double *py, const float *rf,
    const float *xf, const float *yf, uint8_t *out, const int isf) {
  rp_mask_q mq;
  fused_tables(m, &mq);
  const rp_mask_v mv = rp_mask_v_of(&mq);
  /* per chunk of CH queries: the first half's results, by quad */
  enum { CH = 64 };
  double Bfu[2 * CH], Bfv[2 * CH], Bext[2 * CH], Bwa[CH], Bwb[CH], Bgood[CH];
  int32_t Boff[2 * CH];
  const rp_mask_buf B = {Bfu, Bfv, Bext, Bwa, Bwb, Bgood, Boff};
  size_t i0 = 0;
  for (; i0 + 4 <= n; i0 += CH) {
    const size_t nq = (n - i0 < CH ? n - i0 : CH) & ~(size_t)3;
    for (size_t b = 0; b < nq; b += 4)
      rp_mask_q4a(&mv, load4(r, rf, i0 + b, isf), load4(px, xf, i0 + b, isf), load4(py, yf, i0 + b, isf), &B, b);
    for (size_t b = 0; b < nq; b += 4) {
      __m256d ok;
      const __m256d in = rp_mask_q4b(&mv, &B, b, &ok);
      rp_store4(out + i0 + b, in, ok);
    }
    if (nq < CH) {
      i0 += nq;
      break;
    }
  }
  for (; i0 < n; i0++) {
    const double ri = isf ? rf[i0] : r[i0], xi = isf ? xf[i0] : px[i0], yi = isf ? yf[i0] : py[i0];
    out[i0] = query(m, ri, xi, yi);
  }
}

__attribute__((target("avx2"))) static void classify_avx2(const mask *m, size_t n, const double *r,
                                                           const double *px, const double *py,
                                                           uint8_t *out) {
  classify_avx2_k(m, n, r, px, py, NULL, NULL, NULL, out, 0);
}

__attribute__((target("avx2"))) static void classify_f_avx2(const void *p, size_t n, const float *r,
                                                             const float *px, const float *py,
                                                             uint8_t *out) {
  classify_avx2_k(p, n, NULL, NULL, NULL, r, px, py, out, 1);
}

/* The float query, eight lanes of float (AVX2 and FMA), in two halves over
 * a chunk of eight groups of eight queries (query_f8: interval, refusals
 * and node coordinates; query_f8b: corner pairs and values), so that no
 * step waits on the whole chain of a group. Its intervals, weights t, points about the centre and
 * refusals are the double query's on the widened inputs, bit for bit, so
 * that every refusal is the double query's exactly:
 *  - the height is refused and clamped in float: a float r lies in [h0, hl]
 *    exactly where it lies in [h0f, hlf];
 *  - its interval: for evenly spaced heights the double query's product on
 *    the widened clamped height, eight lanes as two vectors; for uneven ones
 *    the first lane's interval_of, and where all eight clamped heights lie
 *    between the thresholds tf[k] and tf[k + 1] of that interval k, k is
 *    every lane's (raypass_nnmask_impl.h);
 *  - where the eight share an interval (rays of one film point or of
 *    neighbouring pixels) its row serves all eight, else each lane's row
 *    (evenly spaced heights) transposed; then t, the centre, the point and
 *    the refusal radii are rp_mask_q4i's operations in double on the
 *    widened values, kept apart from fused multiply-adds (nofuse);
 *  - uneven heights in several intervals: rp_mask_q4i itself on the
 *    widened inputs, four lanes at a time (lanes8_double).
 * Then t, the point and the degeneracy flags are rounded to float, and in
 * eight lanes of float from the float constants: node coordinates,
 * distance beyond the frame, the int16 corner pairs of both slices (exact
 * in float, their differences exact as 32-bit integers), the bilinear
 * values by fused multiply-adds and their weighted sum phi; inside where
 * phi >= 0.
 *
 * The rule's band (raypass.h): u = 2^-24, each float rounding at most u
 * relative. With P = |x| + |y| (mm, scaled by the slice's scale s), L =
 * lip, A = amax, F = frame and E <= P + F / 2 the distance beyond the
 * frame:
 *  - the point: y rounded (u |y|), 1 / su, 1 / sv, the products and the
 *    fused add of (nv - 1) / 2 (2 u |x|, 3 u |y| + u F / 2 in mm): the
 *    node coordinates move by at most u (3 P + F / 2) mm, the value by L
 *    times that; the cell and fraction are exact (uc - trunc(uc));
 *  - E: the differences, su, sv and the products (4 u E) plus the move:
 *    u (7 P + 2.5 F);
 *  - the bilinear value: the corner differences exact, three fused
 *    multiply-adds and a difference on values of at most A / q (4 u A),
 *    the product by q and the fused subtraction of E (2 u A + u E): 6 u A
 *    + u (P + F / 2);
 *  - the weights (t rounded, 1 - t: 2 u each, on values of at most A + E)
 *    and the sum: 4 u (A + E) = 4 u A + u (4 P + 2 F).
 * So |phi_float - phi_double| <= u (L (3 P + F / 2) + 12 P + 5 F + 10 A)
 * <= 31 u M for M = max(1, L) max(A, F, P). Next to a degenerate slice the
 * scales s (four roundings and a division: 6 u) move the point by 6 u L P
 * more and the weights carry five more roundings (10 u M): 47 u M. The
 * double query's own rounding (2^-53) is negligible; RTF_RAYPASS_MASK_FLOAT_ULPS
 * = 64 bounds it with room. */

/* What the float half reads of eight queries, rounded to float: the point
 * (x, y) about the centre (0 where refused), t, the degeneracy flags, the
 * interval's slice offset k S and the answerable lanes (-1 or 0). */
typedef struct f8 {
  float x[8], y[8], t[8], ga[8], gb[8];
  int32_t k[8], good[8];
} f8;

/* rp_mask_q4i for eight float queries widened (heights in different
 * intervals). Not inlined into the FMA kernel: its double arithmetic stays
 * separate multiplies and adds. */
__attribute__((target("avx2"), noinline)) static void lanes8_double(const rp_mask_v *v, int S, const float *r,
                                                                      const float *px, const float *py, f8 *B) {
  const __m256i lo32 = _mm256_setr_epi32(0, 2, 4, 6, 0, 0, 0, 0);
  for (int b = 0; b < 8; b += 4) {
    const rp_mask_i4 I = rp_mask_q4i(v, _mm256_cvtps_pd(_mm_loadu_ps(r + b)), _mm256_cvtps_pd(_mm_loadu_ps(px + b)),
                                     _mm256_cvtps_pd(_mm_loadu_ps(py + b)));
    _mm_storeu_ps(B->x + b, _mm256_cvtpd_ps(I.x));
    _mm_storeu_ps(B->y + b, _mm256_cvtpd_ps(I.y));
    _mm_storeu_ps(B->t + b, _mm256_cvtpd_ps(I.t));
    _mm_storeu_ps(B->ga + b, _mm256_cvtpd_ps(I.ga));
    _mm_storeu_ps(B->gb + b, _mm256_cvtpd_ps(I.gb));
    _mm_storeu_si128((__m128i *)(B->k + b), _mm_mullo_epi32(I.kv, _mm_set1_epi32(S)));
    _mm_storeu_si128((__m128i *)(B->good + b),
                     _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(I.good), lo32)));
  }
}

/* A double product that the compiler may not contract with the sum it
 * feeds into a fused multiply-add (the FMA kernel below is compiled with
 * them allowed): an empty asm it cannot see through. */
__attribute__((target("avx2"), always_inline)) static inline __m256d nofuse(__m256d v) {
  __asm__("" : "+x"(v));
  return v;
}

/* Four lanes of the interval part in double, rp_mask_q4i's operations on
 * the widened (r, px, py) and the lanes' interval rows (c0 .. c5: start, 1
 * / width, centre, its slope, both slices' squared refusal radii): the
 * weight t, the point's y about the centre and the lanes beyond both
 * slices' refusals (out). */
__attribute__((target("avx2"), always_inline)) static inline void mask_i4d(
    __m256d R, __m256d X, __m256d Y, __m256d c0, __m256d c1, __m256d c2, __m256d c3, __m256d c4, __m256d c5,
    __m256d *t, __m256d *y, __m256d *out) {
  const __m256d zd = _mm256_setzero_pd(), oned = _mm256_set1_pd(1);
  *t = _mm256_mul_pd(_mm256_sub_pd(R, c0), c1);
  *y = _mm256_sub_pd(Y, _mm256_add_pd(c2, nofuse(_mm256_mul_pd(*t, c3))));
  const __m256d e = _mm256_add_pd(nofuse(_mm256_mul_pd(X, X)), nofuse(_mm256_mul_pd(*y, *y)));
  *out = _mm256_and_pd(_mm256_or_pd(_mm256_cmp_pd(*t, oned, _CMP_GE_OQ), _mm256_cmp_pd(e, c4, _CMP_GT_OQ)),
                       _mm256_or_pd(_mm256_cmp_pd(*t, zd, _CMP_LE_OQ), _mm256_cmp_pd(e, c5, _CMP_GT_OQ)));
}

/* Two vectors of four doubles as eight floats, and two of four 64-bit
 * masks as eight 32-bit ones. */
__attribute__((target("avx2"), always_inline)) static inline __m256 f8_of(__m256d lo, __m256d hi) {
  return _mm256_set_m128(_mm256_cvtpd_ps(hi), _mm256_cvtpd_ps(lo));
}
__attribute__((target("avx2"), always_inline)) static inline __m256i m8_of(__m256d lo, __m256d hi) {
  const __m256 s = _mm256_shuffle_ps(_mm256_castpd_ps(lo), _mm256_castpd_ps(hi), 0xDD);
  return _mm256_castpd_si256(_mm256_permute4x64_pd(_mm256_castps_pd(s), 0xD8));
}

/* The float kernel's constants, in a local of its own (no store of the
 * loop can alias them). */
typedef struct fk {
  const rp_mask_v *mv; /* uneven heights only: the double query's tables */
  const char *g0, *g1, *gS0, *gS1; /* the grid, one row on, one slice on, both */
  const float *tf;
  const double *row, *hh;
  const int32_t *lo;
  double h0, idh, iw;
  size_t ni1, nb1;
  float h0f, hlf, iuf, ivf, halff, umaxf, vmaxf, suf, svf, qf;
  int nu, nv, S, uniform, cmax;
} fk;

/* interval_of (the same operations) for a height rc >= h0: the first
 * lane's interval, which the thresholds then confirm for all eight. */
static inline size_t interval_fk(const fk *c, double rc) {
  if (c->uniform) {
    /* (rc - h0) idh >= 0 and below the interval count: the signed
     * conversion is the unsigned one */
    const size_t k = (size_t)(long)((rc - c->h0) * c->idh);
    return k < c->ni1 ? k : c->ni1;
  }
  size_t j = (size_t)(long)((rc - c->h0) * c->iw);
  j = j < c->nb1 ? j : c->nb1;
  size_t k = (size_t)c->lo[j];
  for (int q = 0; q < c->cmax; q++) k += c->hh[k + 1] <= rc;
  return k < c->ni1 ? k : c->ni1;
}

/* Node coordinates of eight points (x, y) in one slice: fractions, the
 * distance beyond the frame and the offsets within a slice. */
__attribute__((target("avx2,fma"), always_inline)) static inline void coords_f8(const fk *c, __m256 x, __m256 y,
                                                                                __m256 *fu, __m256 *fv,
                                                                                __m256 *ex, __m256i *off) {
  const __m256 zero = _mm256_setzero_ps(), absmask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  const __m256 u = _mm256_mul_ps(x, _mm256_set1_ps(c->iuf));
  const __m256 v = _mm256_fmadd_ps(y, _mm256_set1_ps(c->ivf), _mm256_set1_ps(c->halff));
  /* NAN cannot reach here: refused lanes have (0, 0) */
  const __m256 uc = _mm256_min_ps(_mm256_max_ps(u, zero), _mm256_set1_ps(c->umaxf));
  const __m256 vc = _mm256_min_ps(_mm256_max_ps(v, zero), _mm256_set1_ps(c->vmaxf));
  *ex = _mm256_fmadd_ps(_mm256_and_ps(_mm256_sub_ps(u, uc), absmask), _mm256_set1_ps(c->suf),
                        _mm256_mul_ps(_mm256_and_ps(_mm256_sub_ps(v, vc), absmask), _mm256_set1_ps(c->svf)));
  const __m256i iu = _mm256_min_epi32(_mm256_cvttps_epi32(uc), _mm256_set1_epi32(c->nu - 2));
  const __m256i iv = _mm256_min_epi32(_mm256_cvttps_epi32(vc), _mm256_set1_epi32(c->nv - 2));
  *fu = _mm256_sub_ps(uc, _mm256_cvtepi32_ps(iu));
  *fv = _mm256_sub_ps(vc, _mm256_cvtepi32_ps(iv));
  *off = _mm256_add_epi32(_mm256_mullo_epi32(iv, _mm256_set1_epi32(c->nu)), iu);
}

/* Eight int16 pairs (i, i + 1) at offsets o[l] from base (bytes; the
 * offsets in int16 units), as 32-bit lanes: scalar loads put together,
 * which on this class of processor run faster than vpgatherdd. */
__attribute__((target("avx2"), always_inline)) static inline __m256i pairs8(const char *base, const int32_t *o) {
  /* written out lane by lane: as a loop over a stack array the compiler
   * may keep it a loop */
  int32_t v0, v1, v2, v3, v4, v5, v6, v7;
  memcpy(&v0, base + 2 * (size_t)(uint32_t)o[0], 4);
  memcpy(&v1, base + 2 * (size_t)(uint32_t)o[1], 4);
  memcpy(&v2, base + 2 * (size_t)(uint32_t)o[2], 4);
  memcpy(&v3, base + 2 * (size_t)(uint32_t)o[3], 4);
  memcpy(&v4, base + 2 * (size_t)(uint32_t)o[4], 4);
  memcpy(&v5, base + 2 * (size_t)(uint32_t)o[5], 4);
  memcpy(&v6, base + 2 * (size_t)(uint32_t)o[6], 4);
  memcpy(&v7, base + 2 * (size_t)(uint32_t)o[7], 4);
  return _mm256_setr_epi32(v0, v1, v2, v3, v4, v5, v6, v7);
}

/* One slice's value (mm) from its corner pairs p0 (row j) and p1 (row
 * j + 1): g(i) and g(i + 1) - g(i) of each pair by one multiply-add of
 * int16s each (exact), converted (exact), then bilinear. */
__attribute__((target("avx2,fma"), always_inline)) static inline __m256 slice_f8(__m256i p0, __m256i p1, __m256 fu,
                                                                                 __m256 fv, __m256 ex, __m256 q) {
  const __m256i first = _mm256_set1_epi32(1), diff = _mm256_set1_epi32(0x1ffff); /* (1, 0), (-1, 1) */
  const __m256 g00 = _mm256_cvtepi32_ps(_mm256_madd_epi16(p0, first));
  const __m256 d0 = _mm256_cvtepi32_ps(_mm256_madd_epi16(p0, diff));
  const __m256 g10 = _mm256_cvtepi32_ps(_mm256_madd_epi16(p1, first));
  const __m256 d1 = _mm256_cvtepi32_ps(_mm256_madd_epi16(p1, diff));
  const __m256 l0 = _mm256_fmadd_ps(fu, d0, g00);
  const __m256 l1 = _mm256_fmadd_ps(fu, d1, g10);
  const __m256 l = _mm256_fmadd_ps(fv, _mm256_sub_ps(l1, l0), l0);
  return _mm256_fmsub_ps(l, q, ex);
}

/* Eight queries at r, px, py into out. */
/* What the first half leaves the second for eight queries: node
 * coordinates (fractions, distance beyond the frame) of slice a and, next
 * to a degenerate slice, of slice b; offsets; weights; answerable lanes. */
typedef struct f8p {
  float fu[2][8], fv[2][8], ex[2][8], wa[8], wb[8];
  int32_t oa[8], ob[8], good[8];
  int deg;
} f8p;

/* The first half for eight queries at r, px, py. */
__attribute__((target("avx2,fma"), always_inline)) static inline void query_f8(const fk *c, const float *r,
                                                                               const float *px, const float *py,
                                                                               f8p *P) {
  const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1), tiny = _mm256_set1_ps(1e-6f);
  const __m256 absmask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff)), inf = _mm256_set1_ps(INFINITY);
  const __m256 R = _mm256_loadu_ps(r), X = _mm256_loadu_ps(px), Y = _mm256_loadu_ps(py);
  const __m256 ax = _mm256_and_ps(X, absmask);
  const __m256 h0f = _mm256_set1_ps(c->h0f), hlf = _mm256_set1_ps(c->hlf);
  const __m256 ok = _mm256_and_ps(
      _mm256_and_ps(_mm256_cmp_ps(R, h0f, _CMP_GE_OQ), _mm256_cmp_ps(R, hlf, _CMP_LE_OQ)),
      _mm256_and_ps(_mm256_cmp_ps(ax, inf, _CMP_LT_OQ), _mm256_cmp_ps(_mm256_and_ps(Y, absmask), inf, _CMP_LT_OQ)));
  /* max first: a NAN height becomes h0f */
  const __m256 rc = _mm256_min_ps(_mm256_max_ps(R, h0f), hlf);
  __m256 x, y, t, ga, gb;
  __m256i kS, good;
  int deg, shared;
  size_t k0;
  /* evenly spaced heights: each lane's interval by the double query's
   * product on the widened clamped height (rp_mask_q4i's operations: for
   * an answerable lane its interval_of), shared where all eight agree;
   * uneven ones: the first lane's interval_of, shared where the float
   * thresholds put all eight in it */
  __m256d R0 = _mm256_setzero_pd(), R1 = R0;
  __m128i kv0 = _mm_setzero_si128(), kv1 = kv0;
  if (c->uniform) {
    const __m256d h0 = _mm256_set1_pd(c->h0), idh = _mm256_set1_pd(c->idh);
    const __m128i ni1 = _mm_set1_epi32((int)c->ni1);
    R0 = _mm256_cvtps_pd(_mm256_castps256_ps128(rc)), R1 = _mm256_cvtps_pd(_mm256_extractf128_ps(rc, 1));
    kv0 = _mm_min_epi32(_mm256_cvttpd_epi32(_mm256_mul_pd(_mm256_sub_pd(R0, h0), idh)), ni1);
    kv1 = _mm_min_epi32(_mm256_cvttpd_epi32(_mm256_mul_pd(_mm256_sub_pd(R1, h0), idh)), ni1);
    const __m128i kb = _mm_shuffle_epi32(kv0, 0);
    k0 = (size_t)_mm_cvtsi128_si32(kv0);
    shared = _mm_movemask_epi8(_mm_and_si128(_mm_cmpeq_epi32(kv0, kb), _mm_cmpeq_epi32(kv1, kb))) == 0xffff;
  } else {
    k0 = interval_fk(c, (double)_mm256_cvtss_f32(rc));
    shared = _mm256_movemask_ps(_mm256_and_ps(_mm256_cmp_ps(rc, _mm256_set1_ps(c->tf[k0]), _CMP_GE_OQ),
                                              _mm256_cmp_ps(rc, _mm256_set1_ps(c->tf[k0 + 1]), _CMP_LT_OQ))) == 0xff;
  }
  if (shared) {
    /* one interval: rp_mask_q4i's operations on its row, in double */
    const double *w = c->row + ROW * k0;
    const __m256d c0 = _mm256_set1_pd(w[0]), c1 = _mm256_set1_pd(w[1]), c2 = _mm256_set1_pd(w[2]),
                  c3 = _mm256_set1_pd(w[3]), c4 = _mm256_set1_pd(w[4]), c5 = _mm256_set1_pd(w[5]);
    /* written out half by half (as a loop the compiler keeps it one), the
     * inputs widened as they are: where a lane is answerable its height is
     * its clamped one, and px^2 is |px|^2; the other lanes' values are
     * never used */
    const __m256d R0 = _mm256_cvtps_pd(_mm_loadu_ps(r)), R1 = _mm256_cvtps_pd(_mm_loadu_ps(r + 4));
    const __m256d X0 = _mm256_cvtps_pd(_mm_loadu_ps(px)), X1 = _mm256_cvtps_pd(_mm_loadu_ps(px + 4));
    const __m256d Y0 = _mm256_cvtps_pd(_mm_loadu_ps(py)), Y1 = _mm256_cvtps_pd(_mm_loadu_ps(py + 4));
    __m256d t0, t1, y0, y1, f0, f1;
    mask_i4d(R0, X0, Y0, c0, c1, c2, c3, c4, c5, &t0, &y0, &f0);
    mask_i4d(R1, X1, Y1, c0, c1, c2, c3, c4, c5, &t1, &y1, &f1);
    x = _mm256_and_ps(ok, ax);
    y = _mm256_and_ps(ok, f8_of(y0, y1));
    t = f8_of(t0, t1);
    good = _mm256_andnot_si256(m8_of(f0, f1), _mm256_castps_si256(ok));
    kS = _mm256_set1_epi32((int)k0 * c->S);
    /* ga, gb are 0 or 1: degenerate where either's bits are not +0's */
    uint64_t b6, b7;
    memcpy(&b6, w + 6, sizeof b6);
    memcpy(&b7, w + 7, sizeof b7);
    deg = (b6 | b7) != 0;
    ga = _mm256_set1_ps((float)w[6]), gb = _mm256_set1_ps((float)w[7]);
  } else if (c->uniform) {
    /* evenly spaced heights, several intervals among the eight: each
     * lane's row, transposed (rp_mask_q4i's operations) */
    const __m128i k0 = kv0, k1 = kv1;
    /* the rows' byte offsets (ROW doubles, 64 bytes a row) as unsigned
     * lanes: no sign extension per lane */
    const char *const rw = (const char *)(const void *)c->row;
    const __m128i ob0 = _mm_slli_epi32(k0, 6), ob1 = _mm_slli_epi32(k1, 6);
    const double *p0 = (const double *)(const void *)(rw + (uint32_t)_mm_cvtsi128_si32(ob0)),
                 *p1 = (const double *)(const void *)(rw + (uint32_t)_mm_extract_epi32(ob0, 1)),
                 *p2 = (const double *)(const void *)(rw + (uint32_t)_mm_extract_epi32(ob0, 2)),
                 *p3 = (const double *)(const void *)(rw + (uint32_t)_mm_extract_epi32(ob0, 3)),
                 *p4 = (const double *)(const void *)(rw + (uint32_t)_mm_cvtsi128_si32(ob1)),
                 *p5 = (const double *)(const void *)(rw + (uint32_t)_mm_extract_epi32(ob1, 1)),
                 *p6 = (const double *)(const void *)(rw + (uint32_t)_mm_extract_epi32(ob1, 2)),
                 *p7 = (const double *)(const void *)(rw + (uint32_t)_mm_extract_epi32(ob1, 3));
    __m256d a0, a1, a2, a3, a4, a5, a6, a7, b0, b1, b2, b3, b4, b5, b6, b7;
    rp_transpose4(_mm256_loadu_pd(p0), _mm256_loadu_pd(p1), _mm256_loadu_pd(p2), _mm256_loadu_pd(p3), &a0, &a1,
                  &a2, &a3);
    rp_transpose4(_mm256_loadu_pd(p0 + 4), _mm256_loadu_pd(p1 + 4), _mm256_loadu_pd(p2 + 4), _mm256_loadu_pd(p3 + 4),
                  &a4, &a5, &a6, &a7);
    rp_transpose4(_mm256_loadu_pd(p4), _mm256_loadu_pd(p5), _mm256_loadu_pd(p6), _mm256_loadu_pd(p7), &b0, &b1,
                  &b2, &b3);
    rp_transpose4(_mm256_loadu_pd(p4 + 4), _mm256_loadu_pd(p5 + 4), _mm256_loadu_pd(p6 + 4), _mm256_loadu_pd(p7 + 4),
                  &b4, &b5, &b6, &b7);
    const __m256d X0 = _mm256_cvtps_pd(_mm_loadu_ps(px)), X1 = _mm256_cvtps_pd(_mm_loadu_ps(px + 4));
    const __m256d Y0 = _mm256_cvtps_pd(_mm_loadu_ps(py)), Y1 = _mm256_cvtps_pd(_mm_loadu_ps(py + 4));
    __m256d t0, t1, y0, y1, f0, f1;
    mask_i4d(R0, X0, Y0, a0, a1, a2, a3, a4, a5, &t0, &y0, &f0);
    mask_i4d(R1, X1, Y1, b0, b1, b2, b3, b4, b5, &t1, &y1, &f1);
    x = _mm256_and_ps(ok, ax);
    y = _mm256_and_ps(ok, f8_of(y0, y1));
    t = f8_of(t0, t1);
    good = _mm256_andnot_si256(m8_of(f0, f1), _mm256_castps_si256(ok));
    kS = _mm256_mullo_epi32(_mm256_set_m128i(k1, k0), _mm256_set1_epi32(c->S));
    ga = f8_of(a6, b6), gb = f8_of(a7, b7);
    deg = _mm256_movemask_ps(_mm256_cmp_ps(_mm256_or_ps(ga, gb), zero, _CMP_NEQ_UQ)) != 0;
  } else {
    f8 B;
    lanes8_double(c->mv, c->S, r, px, py, &B);
    x = _mm256_loadu_ps(B.x), y = _mm256_loadu_ps(B.y), t = _mm256_loadu_ps(B.t);
    ga = _mm256_loadu_ps(B.ga), gb = _mm256_loadu_ps(B.gb);
    kS = _mm256_loadu_si256((const __m256i *)B.k), good = _mm256_loadu_si256((const __m256i *)B.good);
    deg = _mm256_movemask_ps(_mm256_cmp_ps(_mm256_or_ps(ga, gb), zero, _CMP_NEQ_UQ)) != 0;
  }
  const __m256 omt = _mm256_sub_ps(one, t);
  _mm256_storeu_si256((__m256i *)P->good, good);
  P->deg = deg;
  if (!deg) {
    /* no degenerate slice (nearly every block): scales 1, weights
     * (1 - t, t), both slices at the same node coordinates */
    __m256 fu, fv, ex;
    __m256i o;
    coords_f8(c, x, y, &fu, &fv, &ex, &o);
    _mm256_storeu_si256((__m256i *)P->oa, _mm256_add_epi32(o, kS));
    _mm256_storeu_ps(P->fu[0], fu), _mm256_storeu_ps(P->fv[0], fv), _mm256_storeu_ps(P->ex[0], ex);
    _mm256_storeu_ps(P->wa, omt), _mm256_storeu_ps(P->wb, t);
  } else {
    /* the double query's general arithmetic, in float */
    const __m256 ma = _mm256_max_ps(omt, tiny), mb = _mm256_max_ps(t, tiny);
    const __m256 da = _mm256_fmadd_ps(ga, _mm256_sub_ps(ma, one), one);
    const __m256 db = _mm256_fmadd_ps(gb, _mm256_sub_ps(mb, one), one);
    const __m256 inv = _mm256_div_ps(one, _mm256_mul_ps(da, db));
    const __m256 sa = _mm256_mul_ps(inv, db), sb = _mm256_mul_ps(inv, da);
    _mm256_storeu_ps(P->wa, _mm256_mul_ps(_mm256_sub_ps(one, gb), _mm256_fmadd_ps(ga, _mm256_sub_ps(ma, omt), omt)));
    _mm256_storeu_ps(P->wb, _mm256_mul_ps(_mm256_sub_ps(one, ga), _mm256_fmadd_ps(gb, _mm256_sub_ps(mb, t), t)));
    __m256 fua, fva, exa, fub, fvb, exb;
    __m256i o0, o1;
    coords_f8(c, _mm256_mul_ps(x, sa), _mm256_mul_ps(y, sa), &fua, &fva, &exa, &o0);
    coords_f8(c, _mm256_mul_ps(x, sb), _mm256_mul_ps(y, sb), &fub, &fvb, &exb, &o1);
    _mm256_storeu_si256((__m256i *)P->oa, _mm256_add_epi32(o0, kS));
    _mm256_storeu_si256((__m256i *)P->ob, _mm256_add_epi32(o1, kS));
    _mm256_storeu_ps(P->fu[0], fua), _mm256_storeu_ps(P->fv[0], fva), _mm256_storeu_ps(P->ex[0], exa);
    _mm256_storeu_ps(P->fu[1], fub), _mm256_storeu_ps(P->fv[1], fvb), _mm256_storeu_ps(P->ex[1], exb);
  }
}

/* The second half for eight queries: both slices' corner pairs, values and
 * their weighted sum phi; the answers into out. */
__attribute__((target("avx2,fma"), always_inline)) static inline void query_f8b(const fk *c, const f8p *P,
                                                                                uint8_t *out) {
  const __m256 q = _mm256_set1_ps(c->qf);
  const __m256 fu = _mm256_loadu_ps(P->fu[0]), fv = _mm256_loadu_ps(P->fv[0]), ex = _mm256_loadu_ps(P->ex[0]);
  const __m256 pa = slice_f8(pairs8(c->g0, P->oa), pairs8(c->g1, P->oa), fu, fv, ex, q);
  __m256 pb;
  if (!P->deg)
    pb = slice_f8(pairs8(c->gS0, P->oa), pairs8(c->gS1, P->oa), fu, fv, ex, q);
  else
    pb = slice_f8(pairs8(c->gS0, P->ob), pairs8(c->gS1, P->ob), _mm256_loadu_ps(P->fu[1]),
                  _mm256_loadu_ps(P->fv[1]), _mm256_loadu_ps(P->ex[1]), q);
  const __m256 phi = _mm256_fmadd_ps(_mm256_loadu_ps(P->wb), pb, _mm256_mul_ps(_mm256_loadu_ps(P->wa), pa));
  const __m256i in = _mm256_castps_si256(_mm256_cmp_ps(phi, _mm256_setzero_ps(), _CMP_GE_OQ));
  rp_store8f(out, in, _mm256_loadu_si256((const __m256i *)P->good));
}

__attribute__((target("avx2,fma"))) static void classify_f_avx2_true(const void *p, size_t n, const float *r,
                                                                     const float *px, const float *py,
                                                                     uint8_t *out) {
  const mask *m = p;
  const char *g = (const char *)(const void *)m->g;
  const size_t S = slice_size(m), nu = (size_t)m->nu;
  /* uneven heights: the tables of lanes8_double */
  rp_mask_v mv;
  if (!m->uniform) {
    rp_mask_q mq;
    fused_tables(m, &mq);
    mv = rp_mask_v_of(&mq);
  }
  const fk c = {.mv = &mv, .g0 = g, .g1 = g + 2 * nu, .gS0 = g + 2 * S, .gS1 = g + 2 * (S + nu), .tf = m->tf,
                .row = m->row, .hh = m->h, .lo = m->lo, .h0 = m->h[0], .idh = m->idh, .iw = m->iw,
                .ni1 = m->ni - 1, .nb1 = m->nb - 1, .h0f = m->h0f, .hlf = m->hlf, .iuf = m->iuf,
                .ivf = m->ivf, .halff = m->halff, .umaxf = m->umaxf, .vmaxf = m->vmaxf, .suf = m->suf,
                .svf = m->svf, .qf = m->qf, .nu = m->nu, .nv = m->nv, .S = (int)S, .uniform = m->uniform,
                .cmax = m->cmax};
  /* the first half over a chunk of eight groups before the second, so that
   * no step waits on the whole chain of a group */
  enum { FG = 8 };
  f8p P[FG];
  size_t i = 0;
  while (i + 8 <= n) {
    const size_t ng = (n - i) / 8 < FG ? (n - i) / 8 : FG;
    for (size_t q = 0; q < ng; q++) query_f8(&c, r + i + 8 * q, px + i + 8 * q, py + i + 8 * q, P + q);
    for (size_t q = 0; q < ng; q++) query_f8b(&c, P + q, out + i + 8 * q);
    i += 8 * ng;
  }
  if (i < n) {
    /* the tail through the same code (an answer must not depend on a
     * query's place in the batch), padded with refused queries */
    float tr[8], tx[8], ty[8];
    uint8_t to[8];
    rp_pad8f(n - i, r + i, px + i, py + i, tr, tx, ty);
    query_f8(&c, tr, tx, ty, P);
    query_f8b(&c, P, to);
    memcpy(out + i, to, n - i);
  }
}
#endif

static void mask_classify_batch(const void *p, size_t n, const double *r, const double *px,
                                const double *py, uint8_t *out) {
  const mask *m = p;
#ifdef HAVE_AVX2_QUERY
  if (__builtin_cpu_supports("avx2")) {
    classify_avx2(m, n, r, px, py, out);
    return;
  }
#endif
  classify_range(m, 0, n, r, px, py, out);
}

/* n float queries: in float where the processor has AVX2 and FMA (and
 * the offsets fit 32-bit lanes), by the rounding rule of raypass.h; else
 * the double query on the widened values (within the rule trivially). */
static void mask_classify_batch_f(const void *p, size_t n, const float *r, const float *px,
                                  const float *py, uint8_t *out) {
#ifdef HAVE_AVX2_QUERY
  const mask *m = p;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && m->ns * slice_size(m) <= INT32_MAX / 2) {
    classify_f_avx2_true(p, n, r, px, py, out);
    return;
  }
  rp_batch_f_widened(p, n, r, px, py, out, classify_f_avx2, classify_range);
#else
  rp_batch_f_widened(p, n, r, px, py, out, NULL, classify_range);
#endif
}

static int mask_bounds(const void *p, double r, double box[4]) {
  const mask *m = p;
  if (!(r >= m->h[0]) || !(r <= m->h[m->nh - 1])) return 0;
  size_t k = interval_of(m, r);
  const double *w = m->row + ROW * k;
  double t = (r - w[0]) * w[1], c = w[2] + t * w[3];
  int any = 0;
  double b[4] = {INFINITY, -INFINITY, INFINITY, -INFINITY};
  for (size_t e = 0; e < 2; e++) {
    size_t j = k + e < m->nh ? k + e : m->nh - 1;
    const double *pb = m->pbox + 3 * j;
    if ((e == 0 ? 1 - t : t) <= 0 || isnan(pb[0])) continue;
    b[0] = fmin(b[0], -pb[0]);
    b[1] = fmax(b[1], pb[0]);
    b[2] = fmin(b[2], pb[1] - m->cy[j] + c);
    b[3] = fmax(b[3], pb[2] - m->cy[j] + c);
    any = 1;
  }
  if (any) memcpy(box, b, sizeof b);
  return any;
}

static size_t mask_nparams(const void *p) {
  const mask *m = p;
  return m->nh * slice_size(m) + m->nh * (m->one_class ? 2 : 3) + 2;
}

static size_t mask_size(const void *p) {
  const mask *m = p;
  /* h, cy, rr, pbox */
  return sizeof *m + (m->nh + 1) * sizeof(double) + 2 * m->nh * sizeof(double) + 3 * m->nh * sizeof(double) +
         m->ns * slice_size(m) * sizeof(int16_t) + m->ni * ROW * sizeof(double) + m->nb * sizeof(int32_t) +
         (m->ni + 1) * sizeof(float);
}

static double mask_max_height(const void *p) {
  const mask *m = p;
  return m->h[m->nh - 1];
}

/* ---- JSON ---- */

static const char b64[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

static char *b64_encode(const uint8_t *p, size_t n) {
  char *o = rtf_malloc(4 * ((n + 2) / 3) + 1);
  if (!o) return NULL;
  size_t j = 0;
  for (size_t i = 0; i < n; i += 3) {
    uint32_t v = (uint32_t)p[i] << 16 | (i + 1 < n ? (uint32_t)p[i + 1] << 8 : 0) | (i + 2 < n ? p[i + 2] : 0);
    o[j++] = b64[v >> 18 & 63];
    o[j++] = b64[v >> 12 & 63];
    o[j++] = i + 1 < n ? b64[v >> 6 & 63] : '=';
    o[j++] = i + 2 < n ? b64[v & 63] : '=';
  }
  o[j] = 0;
  return o;
}

/* Decode exactly n bytes; 0 on any other length or character. */
static int b64_decode(const char *s, uint8_t *p, size_t n) {
  size_t len = strlen(s);
  if (len != 4 * ((n + 2) / 3)) return 0;
  size_t j = 0;
  for (size_t i = 0; i < len; i += 4) {
    uint32_t v = 0;
    int pad = 0;
    for (int c = 0; c < 4; c++) {
      char ch = s[i + c];
      const char *f = ch && ch != '=' ? strchr(b64, ch) : NULL;
      if (ch == '=' && i + 4 == len && c >= 2) {
        pad++;
        v <<= 6;
        continue;
      }
      if (!f || pad) return 0;
      v = v << 6 | (uint32_t)(f - b64);
    }
    for (int c = 0; c < 3 - pad; c++) {
      if (j >= n) return 0;
      p[j++] = (uint8_t)(v >> (16 - 8 * c));
    }
  }
  return j == n;
}

static int mask_to_json(const void *p, json_t *obj, rtf_error *err) {
  const mask *m = p;
  const size_t S = slice_size(m), nv = m->nh * S;
  int st = rp_json_set_doubles(obj, "positions", m->h, m->nh, err);
  if (!st) st = rp_json_set_doubles(obj, "centersY", m->cy, m->nh, err);
  if (!st && (json_object_set_new(obj, "cellX", json_real(m->su)) != 0 ||
              json_object_set_new(obj, "cellY", json_real(m->sv)) != 0))
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  if (!st && !m->one_class) st = rp_json_set_doubles(obj, "refuseRadius", m->rr, m->nh, err);
  if (st) return st;
  uint8_t *bytes = rtf_malloc(2 * nv);
  char *text = NULL;
  if (bytes) {
    for (size_t i = 0; i < nv; i++) {
      uint16_t v = (uint16_t)m->g[i];
      bytes[2 * i] = (uint8_t)(v & 0xff), bytes[2 * i + 1] = (uint8_t)(v >> 8);
    }
    text = b64_encode(bytes, 2 * nv);
  }
  rtf_free(bytes);
  if (!text || json_object_set_new(obj, "nx", json_integer(m->nu)) != 0 ||
      json_object_set_new(obj, "ny", json_integer(m->nv)) != 0 ||
      json_object_set_new(obj, "sdf", json_string(text)) != 0 ||
      json_object_set_new(obj, "oneClass", json_boolean(m->one_class)) != 0 ||
      json_object_set_new(obj, "refuse", json_real(m->refuse)) != 0 ||
      json_object_set_new(obj, "oneClassRadius", json_real(m->one_class_radius)) != 0)
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  rtf_free(text);
  return st;
}

static int grid_from_json(const json_t *obj, void **state, rtf_error *err) {
  double *a[3] = {NULL, NULL, NULL};
  size_t n[3] = {0, 0, 0};
  static const char *keys[3] = {"positions", "centersY", "refuseRadius"};
  int one = json_is_true(json_object_get(obj, "oneClass"));
  int st = RTF_OK;
  mask *m = NULL;
  uint8_t *bytes = NULL;
  for (int q = 0; q < (one ? 2 : 3) && !st; q++) st = rp_json_doubles(obj, keys[q], &a[q], &n[q], err);
  size_t nh = n[0];
  json_t *jcx = json_object_get(obj, "cellX"), *jcy = json_object_get(obj, "cellY");
  double cx = json_is_number(jcx) ? json_number_value(jcx) : NAN, cyv = json_is_number(jcy) ? json_number_value(jcy) : NAN;
  if (!st && (!(cx > 0) || !isfinite(cx) || !(cyv > 0) || !isfinite(cyv)))
    st = rtf_error_set(err, RTF_EPARSE, "raypass.cellX, cellY: %g, %g must be positive numbers", cx, cyv);
  for (int q = 1; q < (one ? 2 : 3) && !st; q++)
    if (n[q] != nh)
      st = rtf_error_set(err, RTF_EPARSE, "raypass.%s: %zu values for %zu positions", keys[q], n[q], nh);
  if (!st && nh == 0) st = rtf_error_set(err, RTF_EPARSE, "raypass.positions: empty");
  for (size_t k = 0; !st && k < nh; k++) {
    if (!isfinite(a[0][k]) || a[0][k] < 0 || (k > 0 && !(a[0][k] > a[0][k - 1])))
      st = rtf_error_set(err, RTF_EPARSE, "raypass.positions[%zu]: %g is not >= 0 and increasing", k, a[0][k]);
    else if (!isfinite(a[1][k]))
      st = rtf_error_set(err, RTF_EPARSE, "raypass.centersY[%zu]: not finite", k);
    else if (!one && (!(a[2][k] > 0) || !isfinite(a[2][k])))
      st = rtf_error_set(err, RTF_EPARSE, "raypass.refuseRadius[%zu]: %g must be positive", k, a[2][k]);
  }
  json_t *jx = json_object_get(obj, "nx"), *jy = json_object_get(obj, "ny");
  json_int_t nx = json_is_integer(jx) ? json_integer_value(jx) : -1, ny = json_is_integer(jy) ? json_integer_value(jy) : -1;
  if (!st && (nx < 3 || ny < 3 || nx > 65536 || ny > 65536))
    st = rtf_error_set(err, RTF_EPARSE, "raypass.nx, ny: %lld x %lld is not a grid (3 to 65536 nodes a side)",
                       (long long)nx, (long long)ny);
  const char *text = json_string_value(json_object_get(obj, "sdf"));
  if (!st && !text) st = rtf_error_set(err, RTF_EPARSE, "raypass.sdf: missing or not a string");
  double refuse = 3, ocr = 1.5;
  json_t *v;
  if ((v = json_object_get(obj, "refuse")) && json_is_number(v)) refuse = json_number_value(v);
  if ((v = json_object_get(obj, "oneClassRadius")) && json_is_number(v)) ocr = json_number_value(v);
  if (!st && (!(nh * (size_t)nx * (size_t)ny < ((size_t)1 << 30))))
    st = rtf_error_set(err, RTF_EPARSE, "raypass: %zu x %lld x %lld grid too large", nh, (long long)nx, (long long)ny);
  if (!st && !(m = nnmask_alloc(nh, (int)nx, (int)ny))) st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  if (!st) {
    size_t cnt = nh * slice_size(m);
    bytes = rtf_malloc(2 * cnt);
    if (!bytes) st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
    else if (!b64_decode(text, bytes, 2 * cnt))
      st = rtf_error_set(err, RTF_EPARSE, "raypass.sdf: not base64 of %zu int16 values (%zu characters)", cnt,
                         strlen(text));
    for (size_t i = 0; !st && i < cnt; i++)
      m->g[i] = (int16_t)(uint16_t)(bytes[2 * i] | (uint16_t)bytes[2 * i + 1] << 8);
  }
  if (!st) {
    m->one_class = one, m->refuse = refuse, m->one_class_radius = ocr;
    memcpy(m->h, a[0], nh * sizeof(double));
    memcpy(m->cy, a[1], nh * sizeof(double));
    m->su = cx, m->sv = cyv;
    for (size_t k = 0; k < nh; k++) m->rr[k] = one ? INFINITY : a[2][k];
    nnmask_finish(m);
  }
  rtf_free(bytes);
  for (int q = 0; q < 3; q++) rtf_free(a[q]);
  if (st) {
    nnmask_free(m);
    return st;
  }
  *state = m;
  return RTF_OK;
}

/* The earlier form: the samples themselves, rebuilt into a grid. */
static int samples_from_json(const json_t *obj, void **state, rtf_error *err) {
  double *pos = NULL, *cnt = NULL, *px = NULL, *py = NULL, *lab = NULL;
  size_t nh = 0, nc = 0, nx = 0, ny = 0, nl = 0;
  size_t *hk = NULL;
  uint8_t *lb = NULL;
  int one = json_is_true(json_object_get(obj, "oneClass"));
  int st = rp_json_doubles(obj, "positions", &pos, &nh, err);
  if (!st) st = rp_json_doubles(obj, "counts", &cnt, &nc, err);
  if (!st) st = rp_json_doubles(obj, "px", &px, &nx, err);
  if (!st) st = rp_json_doubles(obj, "py", &py, &ny, err);
  if (!st && !one) st = rp_json_doubles(obj, "labels", &lab, &nl, err);
  size_t total = 0;
  for (size_t k = 0; !st && k < nc; k++) {
    if (!(cnt[k] >= 0) || cnt[k] != floor(cnt[k]) || cnt[k] > 1e12)
      st = rtf_error_set(err, RTF_EPARSE, "raypass.counts[%zu]: %g is not a count", k, cnt[k]);
    else total += (size_t)cnt[k];
  }
  if (!st && (nh == 0 || nc != nh || nx != total || ny != total || (!one && nl != total)))
    st = rtf_error_set(err, RTF_EPARSE,
                       "raypass: nnmask sizes disagree (%zu positions, %zu counts summing to %zu, "
                       "%zu px, %zu py, %zu labels)",
                       nh, nc, total, nx, ny, nl);
  for (size_t k = 0; !st && k < nh; k++)
    if (!isfinite(pos[k]) || pos[k] < 0 || (k > 0 && !(pos[k] > pos[k - 1])))
      st = rtf_error_set(err, RTF_EPARSE, "raypass.positions[%zu]: %g does not increase", k, pos[k]);
  double refuse = 3, ocr = 1.5;
  json_t *v;
  if ((v = json_object_get(obj, "refuse")) && json_is_number(v)) refuse = json_number_value(v);
  if ((v = json_object_get(obj, "oneClassRadius")) && json_is_number(v)) ocr = json_number_value(v);
  if (!st && (!(refuse > 0) || !(ocr > 0)))
    st = rtf_error_set(err, RTF_EPARSE, "raypass: refuse %g, oneClassRadius %g must be > 0", refuse, ocr);
  if (!st && (!(hk = rtf_malloc_array(total ? total : 1, sizeof *hk)) || !(lb = rtf_malloc(total ? total : 1))))
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  for (size_t k = 0, i = 0; !st && k < nh; k++)
    for (size_t c = 0; c < (size_t)cnt[k]; c++, i++) {
      hk[i] = k;
      lb[i] = one ? 1 : lab[i] != 0;
      if (!isfinite(px[i]) || !isfinite(py[i])) {
        st = rtf_error_set(err, RTF_EPARSE, "raypass.px/py[%zu]: not finite", i);
        break;
      }
    }
  mask *m = NULL;
  if (!st) {
    src b = {.nh = nh, .heights = pos, .n = total, .px = px, .py = py, .lab = lb, .hk = hk, .one_class = one,
             .refuse = refuse, .ocr = ocr, .straddle = 0.002};
    st = nnmask_build(&b, &m, err);
    if (st) st = rtf_error_prefix(err, st, "raypass (nnmask samples)");
  }
  rtf_free(pos), rtf_free(cnt), rtf_free(px), rtf_free(py), rtf_free(lab), rtf_free(hk), rtf_free(lb);
  if (st) return st;
  *state = m;
  return RTF_OK;
}

static int mask_from_json(const json_t *obj, void **state, rtf_error *err) {
  if (json_object_get(obj, "sdf")) return grid_from_json(obj, state, err);
  return samples_from_json(obj, state, err);
}

const rtf_raypass_method rtf_raypass_nnmask = {
    .name = "nnmask",
    .fit = nnmask_fit,
    .from_json = mask_from_json,
    .to_json = mask_to_json,
    .classify = mask_classify,
    .classify_batch = mask_classify_batch,
    .fused = mask_fused,
    .classify_batch_f = mask_classify_batch_f,
    .bounds = mask_bounds,
    .nparams = mask_nparams,
    .size_bytes = mask_size,
    .max_height = mask_max_height,
    .height_status = NULL,
    .free = nnmask_free,
};
