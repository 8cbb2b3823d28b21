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
#include <flann/flann.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raypass_impl.h"

/* Quantum: a node's value counts 1/RP_Q of the smaller cell side, so the
 * int16 range holds +-32 cells. */
#define RP_Q 1024.0
/* Interval rows: h_a, 1/(h_b - h_a), cy_a, cy_b - cy_a, the refusal radii
 * squared of a and b, ga, gb (below). */
enum { ROW = 8 };
/* A slice whose passing region spans less than this fraction of its
 * neighbour's (the field's edge, where a region shrinks to a point, or
 * nothing passes) is degenerate: between the two, the neighbour's region
 * shrinks about the moving centre in proportion (ga: b is degenerate, gb: a
 * is), as a boundary radius interpolated linearly would, instead of
 * interpolating the two distances (which would shrink an elongated region
 * by its narrow width). */
#define RP_DEGENERATE 0.2

/* The whole mask, memory and JSON alike, stays within this (64 KB); the
 * grid gets what the per-slice numbers leave. */
#define RTF_NNMASK_BYTES 65536

typedef struct mask {
  size_t nh;     /* slices (sampled heights) */
  size_t ns;     /* slices in g: nh, or 2 (a copy) when nh == 1 */
  int nu, nv;
  double *h;     /* nh + 1 heights, the last +inf */
  double *cy, *rr; /* per slice; rr: refusal radius (INFINITY: none) */
  double su, sv, q;  /* cell (mm) and value unit (mm) */
  double iu, iv;     /* 1 / su, 1 / sv */
  double *pbox;  /* 3 per slice: |px| max, py min, py max of passing nodes (NAN: none) */
  int16_t *g;    /* ns * nv * nu */
  double *row;   /* ni * ROW */
  size_t ni;     /* intervals: nh - 1, or 1 */
  int32_t *lo;   /* nb: first candidate interval of each height bucket */
  size_t nb;
  double iw;     /* buckets per mm */
  int cmax;      /* compares after the bucket */
  int uniform;   /* heights evenly spaced (to 1e-12): the interval by one product */
  double idh;    /* (nh - 1) / (last height - first), uniform only */
  int one_class;
  double refuse, one_class_radius;
  /* The float query's constants (classify_f_avx2): q, 1 / su, 1 / sv, su,
   * sv, (nv - 1) / 2, nu - 1, nv - 1 rounded to float (the int16 nodes
   * are exact in float and are read as they are); and the magnitudes of
   * its rounding rule (raypass.h): amax, the largest |node value| q (mm);
   * lip, the largest slope of the bilinear field (q times the largest
   * difference of neighbouring nodes over the cell side, mm per mm);
   * frame, the larger side of the frame (mm). */
  float qf, iuf, ivf, suf, svf, halff, umaxf, vmaxf;
  double amax, lip, frame;
} mask;

static void mask_free(void *p) {
  mask *m = p;
  if (!m) return;
  rtf_free(m->h), rtf_free(m->cy), rtf_free(m->rr);
  rtf_free(m->pbox), rtf_free(m->g), rtf_free(m->row), rtf_free(m->lo);
  rtf_free(m);
}

static mask *mask_alloc(size_t nh, int nu, int nv) {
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
  if (!m->h || !m->cy || !m->rr || !m->pbox || !m->g || !m->row || !m->lo) {
    mask_free(m);
    return NULL;
  }
  return m;
}

static size_t slice_size(const mask *m) { return (size_t)m->nu * (size_t)m->nv; }

/* The derived tables (rows, height buckets, passing boxes) from the slices. */
static void mask_finish(mask *m) {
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
 * a chunk. First (classify_f_a, four lanes of double on the widened
 * inputs, no fused multiply-adds) raypass_impl.h's rp_mask_q4i: the
 * interval, weight t, point about the centre and refusals, the double
 * query's own operations, so that every refusal is the double query's
 * exactly; t, the point and the degeneracy flags are then rounded to float.
 * Second (classify_f_b, eight lanes of float from the float constants):
 * node coordinates, distance beyond the frame, the int16 corner pairs of
 * both slices (exact in float), the bilinear values by fused multiply-adds
 * and their weighted sum phi; inside where phi >= 0.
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
enum { FCH = 128 };
typedef struct fbuf {
  float x[FCH], y[FCH], t[FCH], ga[FCH], gb[FCH];
  int32_t k[FCH], good[FCH];
} fbuf;

__attribute__((target("avx2"))) static void classify_f_a(const rp_mask_v *mv, int S, size_t nq, const float *r,
                                                          const float *px, const float *py, fbuf *B) {
  const __m256i lo32 = _mm256_setr_epi32(0, 2, 4, 6, 0, 0, 0, 0);
  /* a local copy: no store below can alias it */
  const rp_mask_v v = *mv;
  for (size_t b = 0; b < nq; b += 4) {
    const rp_mask_i4 I = rp_mask_q4i(&v, _mm256_cvtps_pd(_mm_loadu_ps(r + b)), _mm256_cvtps_pd(_mm_loadu_ps(px + b)),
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

/* Node coordinates of eight points (x, y) in one slice: fractions, the
 * distance beyond the frame and the offsets within a slice. */
__attribute__((target("avx2,fma"), always_inline)) static inline void coords_f8(const mask *m, __m256 x, __m256 y,
                                                                                __m256 *fu, __m256 *fv,
                                                                                __m256 *ex, __m256i *off) {
  const __m256 zero = _mm256_setzero_ps(), absmask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
  const __m256 u = _mm256_mul_ps(x, _mm256_set1_ps(m->iuf));
  const __m256 v = _mm256_fmadd_ps(y, _mm256_set1_ps(m->ivf), _mm256_set1_ps(m->halff));
  /* NAN cannot reach here: refused lanes have (0, 0) */
  const __m256 uc = _mm256_min_ps(_mm256_max_ps(u, zero), _mm256_set1_ps(m->umaxf));
  const __m256 vc = _mm256_min_ps(_mm256_max_ps(v, zero), _mm256_set1_ps(m->vmaxf));
  *ex = _mm256_fmadd_ps(_mm256_and_ps(_mm256_sub_ps(u, uc), absmask), _mm256_set1_ps(m->suf),
                        _mm256_mul_ps(_mm256_and_ps(_mm256_sub_ps(v, vc), absmask), _mm256_set1_ps(m->svf)));
  const __m256i iu = _mm256_min_epi32(_mm256_cvttps_epi32(uc), _mm256_set1_epi32(m->nu - 2));
  const __m256i iv = _mm256_min_epi32(_mm256_cvttps_epi32(vc), _mm256_set1_epi32(m->nv - 2));
  *fu = _mm256_sub_ps(uc, _mm256_cvtepi32_ps(iu));
  *fv = _mm256_sub_ps(vc, _mm256_cvtepi32_ps(iv));
  *off = _mm256_add_epi32(_mm256_mullo_epi32(iv, _mm256_set1_epi32(m->nu)), iu);
}

/* One slice's value (mm) at eight offsets o (slice included). */
__attribute__((target("avx2,fma"), always_inline)) static inline __m256 slice_f8(const mask *m, const int32_t *o,
                                                                                 __m256 fu, __m256 fv, __m256 ex) {
  const int *g = (const int *)(const void *)m->g;
  const __m256i lo2 = rp_gather8(g, o, 0), hi2 = rp_gather8(g, o, m->nu);
  const __m256 g00 = _mm256_cvtepi32_ps(_mm256_srai_epi32(_mm256_slli_epi32(lo2, 16), 16));
  const __m256 g01 = _mm256_cvtepi32_ps(_mm256_srai_epi32(lo2, 16));
  const __m256 g10 = _mm256_cvtepi32_ps(_mm256_srai_epi32(_mm256_slli_epi32(hi2, 16), 16));
  const __m256 g11 = _mm256_cvtepi32_ps(_mm256_srai_epi32(hi2, 16));
  const __m256 l0 = _mm256_fmadd_ps(fu, _mm256_sub_ps(g01, g00), g00);
  const __m256 l1 = _mm256_fmadd_ps(fu, _mm256_sub_ps(g11, g10), g10);
  const __m256 l = _mm256_fmadd_ps(fv, _mm256_sub_ps(l1, l0), l0);
  return _mm256_fmsub_ps(l, _mm256_set1_ps(m->qf), ex);
}

__attribute__((target("avx2,fma"))) static void classify_f_b(const mask *m, size_t nq, const fbuf *B, uint8_t *out) {
  const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1), tiny = _mm256_set1_ps(1e-6f);
  const __m256i S = _mm256_set1_epi32((int)slice_size(m));
  for (size_t b = 0; b < nq; b += 8) {
    const __m256 x = _mm256_loadu_ps(B->x + b), y = _mm256_loadu_ps(B->y + b), t = _mm256_loadu_ps(B->t + b);
    const __m256 ga = _mm256_loadu_ps(B->ga + b), gb = _mm256_loadu_ps(B->gb + b);
    const __m256i k = _mm256_loadu_si256((const __m256i *)(B->k + b));
    const __m256 omt = _mm256_sub_ps(one, t);
    int32_t oa[8], ob[8];
    __m256 phi;
    if (!_mm256_movemask_ps(_mm256_cmp_ps(_mm256_or_ps(ga, gb), zero, _CMP_NEQ_UQ))) {
      /* no degenerate slice (nearly every block): scales 1, weights
       * (1 - t, t), both slices at the same node coordinates */
      __m256 fu, fv, ex;
      __m256i o;
      coords_f8(m, x, y, &fu, &fv, &ex, &o);
      o = _mm256_add_epi32(o, k);
      _mm256_storeu_si256((__m256i *)oa, o);
      _mm256_storeu_si256((__m256i *)ob, _mm256_add_epi32(o, S));
      const __m256 pa = slice_f8(m, oa, fu, fv, ex), pb = slice_f8(m, ob, fu, fv, ex);
      phi = _mm256_fmadd_ps(t, pb, _mm256_mul_ps(omt, pa));
    } else {
      /* the double query's general arithmetic, in float */
      const __m256 ma = _mm256_max_ps(omt, tiny), mb = _mm256_max_ps(t, tiny);
      const __m256 da = _mm256_fmadd_ps(ga, _mm256_sub_ps(ma, one), one);
      const __m256 db = _mm256_fmadd_ps(gb, _mm256_sub_ps(mb, one), one);
      const __m256 inv = _mm256_div_ps(one, _mm256_mul_ps(da, db));
      const __m256 sa = _mm256_mul_ps(inv, db), sb = _mm256_mul_ps(inv, da);
      const __m256 wa = _mm256_mul_ps(_mm256_sub_ps(one, gb), _mm256_fmadd_ps(ga, _mm256_sub_ps(ma, omt), omt));
      const __m256 wb = _mm256_mul_ps(_mm256_sub_ps(one, ga), _mm256_fmadd_ps(gb, _mm256_sub_ps(mb, t), t));
      __m256 fua, fva, exa, fub, fvb, exb;
      __m256i o0, o1;
      coords_f8(m, _mm256_mul_ps(x, sa), _mm256_mul_ps(y, sa), &fua, &fva, &exa, &o0);
      coords_f8(m, _mm256_mul_ps(x, sb), _mm256_mul_ps(y, sb), &fub, &fvb, &exb, &o1);
      _mm256_storeu_si256((__m256i *)oa, _mm256_add_epi32(o0, k));
      _mm256_storeu_si256((__m256i *)ob, _mm256_add_epi32(_mm256_add_epi32(o1, k), S));
      const __m256 pa = slice_f8(m, oa, fua, fva, exa), pb = slice_f8(m, ob, fub, fvb, exb);
      phi = _mm256_fmadd_ps(wb, pb, _mm256_mul_ps(wa, pa));
    }
    const __m256i in = _mm256_castps_si256(_mm256_cmp_ps(phi, zero, _CMP_GE_OQ));
    const __m256i good = _mm256_loadu_si256((const __m256i *)(B->good + b));
    const __m256i code = _mm256_blendv_epi8(_mm256_set1_epi32(RTF_RAYPASS_REFUSED),
                                            _mm256_and_si256(in, _mm256_set1_epi32(RTF_RAYPASS_PASS)), good);
    const __m128i p16 = _mm_packs_epi32(_mm256_castsi256_si128(code), _mm256_extracti128_si256(code, 1));
    _mm_storel_epi64((__m128i *)(out + b), _mm_packus_epi16(p16, p16));
  }
}

__attribute__((target("avx2,fma"))) static void classify_f_avx2_true(const void *p, size_t n, const float *r,
                                                                     const float *px, const float *py,
                                                                     uint8_t *out) {
  const mask *m = p;
  rp_mask_q mq;
  fused_tables(m, &mq);
  const rp_mask_v mv = rp_mask_v_of(&mq);
  const int S = (int)slice_size(m);
  fbuf B;
  size_t i0 = 0;
  for (; i0 + 8 <= n; i0 += FCH) {
    const size_t nq = (n - i0 < FCH ? n - i0 : FCH) & ~(size_t)7;
    classify_f_a(&mv, S, nq, r + i0, px + i0, py + i0, &B);
    classify_f_b(m, nq, &B, out + i0);
    if (nq < FCH) {
      i0 += nq;
      break;
    }
  }
  if (i0 < n) {
    /* the tail through the same code (an answer must not depend on a
     * query's place in the batch), padded with refused queries */
    float tr[8], tx[8], ty[8];
    uint8_t to[8];
    rp_pad8f(n - i0, r + i0, px + i0, py + i0, tr, tx, ty);
    classify_f_a(&mv, S, 8, tr, tx, ty, &B);
    classify_f_b(m, 8, &B, to);
    memcpy(out + i0, to, n - i0);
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
         m->ns * slice_size(m) * sizeof(int16_t) + m->ni * ROW * sizeof(double) + m->nb * sizeof(int32_t);
}

static double mask_max_height(const void *p) {
  const mask *m = p;
  return m->h[m->nh - 1];
}

/* ---- building (FLANN) ---- */

/* What the builder reads: labelled points per height (two-class: passing
 * and failing; one-class: passing only) and optional boundary points, each
 * in direction order per height, px >= 0. */
typedef struct src {
  size_t nh;
  const double *heights;
  size_t n;
  const double *px, *py;
  const uint8_t *lab;
  const size_t *hk;
  int one_class;
  size_t nb;
  const double *bx, *by;
  const size_t *bk;
  const double *bcy; /* per height or NULL */
  double refuse, ocr, straddle;
} src;

static int dcmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return x < y ? -1 : x > y;
}

typedef struct tree {
  flann_index_t idx;
  struct FLANNParameters fp;
  size_t n;
} tree;

static void params(struct FLANNParameters *fp) {
  *fp = DEFAULT_FLANN_PARAMETERS;
  fp->algorithm = FLANN_INDEX_KDTREE_SINGLE;
  fp->checks = FLANN_CHECKS_UNLIMITED; /* exact, deterministic */
  fp->cores = 1;
  fp->log_level = FLANN_LOG_NONE;
  fp->random_seed = 1;
}

/* A tree over n points xy (borrowed; n may be 0: no tree). */
static int tree_build(tree *t, double *xy, size_t n) {
  params(&t->fp);
  t->n = n;
  t->idx = NULL;
  if (n == 0) return 1;
  float speedup;
  t->idx = flann_build_index_double(xy, (int)n, 2, &speedup, &t->fp);
  return t->idx != NULL;
}

static void tree_free(tree *t) {
  if (t->idx) flann_free_index_double(t->idx, &t->fp);
  t->idx = NULL;
}

/* Nearest kn points of each of nq queries: indices and squared distances. */
static int tree_query(tree *t, double *q, size_t nq, int kn, int *idx, double *d2) {
  if (nq == 0) return 1;
  return flann_find_nearest_neighbors_index_double(t->idx, q, (int)nq, idx, d2, kn, &t->fp) == 0;
}

/* Growable point list. */
typedef struct pts {
  double *xy;
  uint8_t *lab;
  size_t n, cap;
} pts;

static int pts_add(pts *p, double x, double y, int lab) {
  if (p->n == p->cap) {
    size_t c = p->cap ? 2 * p->cap : 256;
    double *xy = rtf_realloc(p->xy, 2 * c * sizeof *xy);
    if (!xy) return 0;
    p->xy = xy;
    uint8_t *l = rtf_realloc(p->lab, c);
    if (!l) return 0;
    p->lab = l;
    p->cap = c;
  }
  p->xy[2 * p->n] = x, p->xy[2 * p->n + 1] = y, p->lab[p->n] = (uint8_t)lab;
  p->n++;
  return 1;
}

static void pts_free(pts *p) {
  rtf_free(p->xy), rtf_free(p->lab);
  memset(p, 0, sizeof *p);
}

/* Per height: what the frame and the grid size are chosen from. */
typedef struct hinfo {
  size_t a, n;          /* samples [a, a + n) in the height-sorted order */
  size_t ba, bn;        /* boundary points [ba, ba + bn) */
  int have;             /* anything passes (a sample or a boundary point) */
  double sp;            /* samples' median nearest-neighbour distance */
  double res;           /* data resolution (see the file comment) */
  double xmax, y0, y1;  /* passing extent */
} hinfo;

/* Signed distances of slice k's nodes into vals (quantised). */
static int fill_slice(const src *s, const size_t *ord, const hinfo *hi, size_t k, mask *m, int16_t *vals,
                      double *q, double *node, int *idx, double *d2, rtf_error *err) {
  const hinfo *H = hi + k;
  const int nu = m->nu, nv = m->nv;
  const size_t S = slice_size(m);
  const double su = m->su, sv = m->sv, cy = m->cy[k], half = 0.5 * (nv - 1);
  const double qk = fmin(su, sv) / RP_Q;
  for (int j = 0; j < nv; j++)
    for (int i = 0; i < nu; i++) {
      size_t o = (size_t)j * (size_t)nu + (size_t)i;
      node[2 * o] = i * su;
      node[2 * o + 1] = cy + (j - half) * sv;
    }
  pts L = {0}, B = {0};
  int st = RTF_OK, ok = 1;
  /* labelled points: this height's samples */
  size_t npass = 0;
  for (size_t u = H->a; u < H->a + H->n && ok; u++) {
    size_t i = ord[u];
    ok = pts_add(&L, s->px[i], s->py[i], s->lab[i]);
    npass += s->lab[i] != 0;
  }
  /* boundary: the closed curve through the points and their mirror images,
   * densified; between two points the radius about the centre they were
   * bisected from goes linearly with the angle (a circle about it exactly,
   * where a chord would cut inside by its sagitta), or a chord without
   * that centre */
  const double step = 0.125 * fmin(su, sv);
  const int polar = s->bcy && isfinite(s->bcy[k]);
  const double bc = polar ? s->bcy[k] : 0;
  if (H->bn) {
    size_t m2 = 2 * H->bn;
    for (size_t e = 0; e < m2 && ok; e++) {
      /* e < bn: point e; then the mirror images in reverse order */
      size_t i0 = e < H->bn ? H->ba + e : H->ba + (m2 - 1 - e);
      size_t e1 = (e + 1) % m2;
      size_t i1 = e1 < H->bn ? H->ba + e1 : H->ba + (m2 - 1 - e1);
      double x0 = e < H->bn ? s->bx[i0] : -s->bx[i0], y0 = s->by[i0];
      double x1 = e1 < H->bn ? s->bx[i1] : -s->bx[i1], y1 = s->by[i1];
      double len = hypot(x1 - x0, y1 - y0);
      double r0 = hypot(x0, y0 - bc), r1 = hypot(x1, y1 - bc), a0 = atan2(y0 - bc, x0);
      double da = atan2(x0 * (y1 - bc) - (y0 - bc) * x1, x0 * x1 + (y0 - bc) * (y1 - bc));
      int arc = polar && r0 > 0 && r1 > 0 && fabs(da) < 0.5;
      if (arc) len = fmax(len, fmax(r0, r1) * fabs(da));
      size_t steps = (size_t)ceil(len / step);
      if (steps > 100000) steps = 100000;
      for (size_t q2 = 0; q2 < (steps ? steps : 1) && ok; q2++) {
        double f = steps ? (double)q2 / (double)steps : 0;
        if (arc) {
          double a = a0 + f * da, rho = r0 + f * (r1 - r0);
          ok = pts_add(&B, rho * cos(a), bc + rho * sin(a), 0);
        } else
          ok = pts_add(&B, x0 + f * (x1 - x0), y0 + f * (y1 - y0), 0);
      }
      npass++;
    }
  }
  if (!ok) {
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory (height %zu)", k);
    goto done;
  }
  size_t ntraced = B.n;
  int two = !s->one_class || H->bn;
  size_t spass = 0;
  for (size_t i = 0; i < H->n; i++) spass += L.lab[i] != 0;
  if (two && spass > 0 && spass < H->n) {
    /* labels changing between samples: the midpoint to the nearest sample of
     * the other label (with a traced curve: only far from it) */
    double *xy[2] = {NULL, NULL};
    size_t cnt[2] = {0, 0};
    /* the samples only: L's first H->n points */
    for (size_t i = 0; i < H->n; i++) cnt[L.lab[i] != 0]++;
    xy[0] = rtf_malloc_array(2 * cnt[0], sizeof(double));
    xy[1] = rtf_malloc_array(2 * cnt[1], sizeof(double));
    int *ix = rtf_malloc_array(L.n, sizeof *ix);
    double *dd = rtf_malloc_array(L.n, sizeof *dd);
    tree t[2] = {{0}, {0}}, tb = {0};
    pts M = {0};
    if (!xy[0] || !xy[1] || !ix || !dd) ok = 0;
    size_t c2[2] = {0, 0};
    for (size_t i = 0; ok && i < H->n; i++) {
      int l = L.lab[i] != 0;
      xy[l][2 * c2[l]] = L.xy[2 * i], xy[l][2 * c2[l] + 1] = L.xy[2 * i + 1];
      c2[l]++;
    }
    if (ok) ok = tree_build(&t[0], xy[0], cnt[0]) && tree_build(&t[1], xy[1], cnt[1]);
    if (ok && ntraced) ok = tree_build(&tb, B.xy, ntraced);
    for (int l = 0; ok && l < 2; l++) {
      /* samples only (the straddling pairs sit on the curve already) */
      double *qx = xy[l];
      ok = tree_query(&t[1 - l], qx, cnt[l], 1, ix, dd);
      for (size_t i = 0; ok && i < cnt[l]; i++) {
        /* neighbours only (a ring gap of a polar grid is about 2.9
         * spacings): a deep sample's nearest other label says nothing */
        if (!(dd[i] <= 3.5 * 3.5 * H->sp * H->sp)) continue;
        const double *o = xy[1 - l] + 2 * (size_t)ix[i];
        double mx = 0.5 * (qx[2 * i] + o[0]), my = 0.5 * (qx[2 * i + 1] + o[1]);
        if (ntraced) {
          double mq[2] = {mx, my}, db;
          int ib;
          if (!tree_query(&tb, mq, 1, 1, &ib, &db)) ok = 0;
          /* a pair straddling the curve (at most 3.5 spacings long) has
           * its midpoint within 1.75 spacings of it: twice that is clear */
          if (!(sqrt(db) > 3.5 * H->sp)) continue;
        }
        ok = ok && pts_add(&M, mx, my, 0) && pts_add(&M, -mx, my, 0);
      }
    }
    tree_free(&t[0]), tree_free(&t[1]), tree_free(&tb);
    /* only now: tb points into B */
    for (size_t i = 0; ok && i < M.n; i++) ok = pts_add(&B, M.xy[2 * i], M.xy[2 * i + 1], 0);
    pts_free(&M);
    rtf_free(xy[0]), rtf_free(xy[1]), rtf_free(ix), rtf_free(dd);
    if (!ok) {
      st = rtf_error_set(err, RTF_ENOMEM, "nnmask: FLANN could not search height %zu", k);
      goto done;
    }
  }
  /* phi at the nodes */
  double *phi = d2 + S; /* second half of the workspace */
  if (two && B.n && npass > 0) {
    tree tl, tb;
    ok = tree_build(&tl, L.xy, L.n);
    if (ok && !tree_build(&tb, B.xy, B.n)) ok = 0, tree_free(&tl);
    if (ok) {
      ok = tree_query(&tl, node, S, 1, idx, d2);
      for (size_t o = 0; ok && o < S; o++) phi[o] = L.lab[idx[o]] ? 1 : -1;
      if (ok && H->bn) {
        /* Near the traced curve its own side decides (crossings of the
         * closed polygon): a sample on the edge must not (the chords
         * between directions lie up to their sagitta inside it). Farther
         * than a straddling pair's midpoint can lie (3.5 spacings), the
         * nearest sample does, so parts beyond the curve stay. */
        tree tc;
        ok = tree_build(&tc, B.xy, ntraced) && tree_query(&tc, node, S, 1, idx, d2);
        tree_free(&tc);
        for (size_t o = 0; ok && o < S; o++) {
          /* (one-class: no failing sample to say anything, the curve always) */
          if (!s->one_class && !(d2[o] <= 12.25 * H->sp * H->sp)) continue;
          const double x = node[2 * o], y = node[2 * o + 1];
          int in = 0;
          for (size_t e = 0; e < 2 * H->bn; e++) {
            size_t e1 = (e + 1) % (2 * H->bn);
            size_t i0 = e < H->bn ? H->ba + e : H->ba + (2 * H->bn - 1 - e);
            size_t i1 = e1 < H->bn ? H->ba + e1 : H->ba + (2 * H->bn - 1 - e1);
            double xa = e < H->bn ? s->bx[i0] : -s->bx[i0], ya = s->by[i0];
            double xb = e1 < H->bn ? s->bx[i1] : -s->bx[i1], yb = s->by[i1];
            if ((ya > y) != (yb > y) && x < xa + (y - ya) * (xb - xa) / (yb - ya)) in = !in;
          }
          phi[o] = in ? 1 : -1;
        }
      }
      ok = ok && tree_query(&tb, node, S, 1, idx, d2);
      for (size_t o = 0; ok && o < S; o++) phi[o] *= sqrt(d2[o]);
      tree_free(&tl), tree_free(&tb);
    }
  } else if (npass > 0) {
    /* one-class (or nothing failing here): near a passing sample */
    pts P = {0};
    for (size_t i = 0; i < L.n && ok; i++)
      if (L.lab[i]) ok = pts_add(&P, L.xy[2 * i], L.xy[2 * i + 1], 1);
    tree tp;
    ok = ok && tree_build(&tp, P.xy, P.n);
    if (ok) {
      ok = tree_query(&tp, node, S, 1, idx, d2);
      for (size_t o = 0; ok && o < S; o++) phi[o] = s->ocr * H->sp - sqrt(d2[o]);
      tree_free(&tp);
    }
    pts_free(&P);
  } else {
    for (size_t o = 0; o < S; o++) phi[o] = -INFINITY; /* filled from a neighbour */
  }
  if (!ok) {
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: FLANN could not build or search height %zu", k);
    goto done;
  }
  for (size_t o = 0; o < S; o++) {
    double v = phi[o] / qk;
    v = v > 32767 ? 32767 : v < -32767 ? -32767 : v;
    vals[o] = (int16_t)lrint(v);
  }
  *q = qk;
done:
  pts_free(&L), pts_free(&B);
  return st;
}

/* The largest int16 count of nodes the budget leaves for nh slices. */
static size_t node_budget(size_t nh, int one_class) {
  size_t per = one_class ? 2 : 3;
  /* JSON: about 26 bytes a number (17 digits, sign, exponent, comma, an
   * indented line in a model file), 400 for the keys; then 8/3 bytes a node */
  double json = (double)RTF_NNMASK_BYTES - 1024 - 400 - 32.0 * per * (double)nh;
  double mem = (double)RTF_NNMASK_BYTES - sizeof(mask) - (double)nh * (8 * 8 + ROW * 8 + 16) - 64;
  double cells = fmin(json * 3 / 8, mem / 2);
  size_t ns = nh > 1 ? nh : 2;
  return cells > 0 ? (size_t)(cells / (double)ns) : 0;
}

static int build(const src *s, mask **out, rtf_error *err) {
  const size_t nh = s->nh;
  *out = NULL;
  if (!(s->refuse > 0) || !(s->ocr > 0))
    return rtf_error_set(err, RTF_EINVAL, "nnmask: refuse %g and one-class radius %g must be > 0", s->refuse,
                         s->ocr);
  hinfo *hi = rtf_calloc(nh, sizeof *hi);
  size_t *ord = rtf_malloc_array(s->n ? s->n : 1, sizeof *ord);
  double *nn = NULL;
  int *ix = NULL;
  double *d2 = NULL, *node = NULL;
  mask *m = NULL;
  int st = RTF_OK;
  if (!hi || !ord) {
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory (%zu samples)", s->n);
    goto done;
  }
  /* samples grouped by height (stable) */
  for (size_t i = 0; i < s->n; i++) hi[s->hk[i]].n++;
  for (size_t k = 1; k < nh; k++) hi[k].a = hi[k - 1].a + hi[k - 1].n;
  {
    size_t *fill = rtf_malloc_array(nh, sizeof *fill);
    if (!fill) {
      st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
      goto done;
    }
    for (size_t k = 0; k < nh; k++) fill[k] = hi[k].a;
    for (size_t i = 0; i < s->n; i++) ord[fill[s->hk[i]]++] = i;
    rtf_free(fill);
  }
  for (size_t i = 0; i < s->nb; i++) {
    size_t k = s->bk[i];
    if (hi[k].bn == 0) hi[k].ba = i;
    else if (hi[k].ba + hi[k].bn != i) {
      st = rtf_error_set(err, RTF_EINVAL, "nnmask: boundary point %zu of height %zu is not with the others", i, k);
      goto done;
    }
    hi[k].bn++;
  }
  size_t maxn = 0;
  for (size_t k = 0; k < nh; k++) {
    maxn = hi[k].n > maxn ? hi[k].n : maxn;
    maxn = hi[k].bn > maxn ? hi[k].bn : maxn;
  }
  nn = rtf_malloc_array(maxn + nh + 1, sizeof *nn);
  ix = rtf_malloc_array(2 * (maxn + 1), sizeof *ix);
  d2 = rtf_malloc_array(2 * (maxn + 1), sizeof *d2);
  if (!nn || !ix || !d2) {
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
    goto done;
  }
  /* spacing, passing extent and resolution per height */
  size_t any = 0;
  for (size_t k = 0; k < nh; k++) {
    hinfo *H = hi + k;
    H->xmax = 0, H->y0 = INFINITY, H->y1 = -INFINITY;
    double *xy = rtf_malloc_array(2 * (H->n ? H->n : 1), sizeof *xy);
    if (!xy) {
      st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
      goto done;
    }
    for (size_t u = 0; u < H->n; u++) {
      size_t i = ord[H->a + u];
      xy[2 * u] = s->px[i], xy[2 * u + 1] = s->py[i];
      if (s->lab[i]) {
        H->have = 1;
        H->xmax = fmax(H->xmax, fabs(s->px[i]));
        H->y0 = fmin(H->y0, s->py[i]), H->y1 = fmax(H->y1, s->py[i]);
      }
    }
    if (H->n > 1) {
      tree t;
      int ok = tree_build(&t, xy, H->n) && tree_query(&t, xy, H->n, 2, ix, d2);
      tree_free(&t);
      if (!ok) {
        rtf_free(xy);
        st = rtf_error_set(err, RTF_ENOMEM, "nnmask: FLANN could not build the tree of height %zu", k);
        goto done;
      }
      size_t c = 0;
      for (size_t u = 0; u < H->n; u++)
        if (d2[2 * u + 1] > 0) nn[c++] = sqrt(d2[2 * u + 1]);
      if (c) {
        qsort(nn, c, sizeof *nn, dcmp);
        H->sp = nn[c / 2];
      }
    }
    rtf_free(xy);
    double arc = 0;
    size_t na = 0;
    for (size_t u = 0; u < H->bn; u++) {
      size_t i = H->ba + u;
      H->have = 1;
      H->xmax = fmax(H->xmax, fabs(s->bx[i]));
      H->y0 = fmin(H->y0, s->by[i]), H->y1 = fmax(H->y1, s->by[i]);
      if (u > 0) {
        double d = hypot(s->bx[i] - s->bx[i - 1], s->by[i] - s->by[i - 1]);
        if (d > 0) nn[na++] = d;
      }
    }
    if (na) {
      qsort(nn, na, sizeof *nn, dcmp);
      arc = nn[na / 2];
    }
    H->res = arc > 0 ? arc : H->sp;
    any += H->have;
  }
  if (!any) {
    st = rtf_error_set(err, RTF_EINVAL, "nnmask: no passing sample: an empty mask");
    goto done;
  }
  /* heights with one sample (or coincident ones) borrow the median spacing */
  {
    size_t c = 0;
    for (size_t k = 0; k < nh; k++)
      if (hi[k].sp > 0) nn[c++] = hi[k].sp;
    if (!c) {
      st = rtf_error_set(err, RTF_EINVAL, "nnmask: every height holds a single point; no spacing");
      goto done;
    }
    qsort(nn, c, sizeof *nn, dcmp);
    double fb = nn[c / 2];
    for (size_t k = 0; k < nh; k++) {
      if (!(hi[k].sp > 0)) hi[k].sp = fb;
      if (!(hi[k].res > 0)) hi[k].res = hi[k].sp;
    }
  }
  /* frames: the passing extent widened (by a spacing where only samples
   * bound it: the edge lies up to a spacing beyond the last passing one) */
  /* one frame for all: the largest half width and height */
  double X = 0, Y = 0, res = INFINITY;
  for (size_t k = 0; k < nh; k++) {
    hinfo *H = hi + k;
    if (!H->have) continue;
    double e = H->bn ? 0.01 * fmax(H->xmax, 0.5 * (H->y1 - H->y0)) : H->sp;
    e = fmax(e, 1e-9 * (1 + fabs(H->y0)));
    H->xmax += e, H->y0 -= e, H->y1 += e;
    X = fmax(X, H->xmax), Y = fmax(Y, H->y1 - H->y0);
    res = fmin(res, H->res);
  }
  double need_v = Y / (0.5 * res);
  double aspect = fmin(fmax(X / Y, 0.1), 10);
  /* interior cells wanted (nv - 5 across the height, nu - 3 across the half
   * width), then cut to the budget keeping the aspect */
  double wv = fmin(fmax(need_v, 4), 4000), wu = fmax(wv * aspect, 3);
  size_t budget = node_budget(nh, s->one_class && !s->nb);
  int nu = (int)ceil(wu) + 3, nv = (int)ceil(wv) + 5;
  if ((size_t)nu * (size_t)nv > budget) {
    double f = sqrt((double)budget / ((wu + 3) * (wv + 5)));
    nu = (int)floor(wu * f) + 3, nv = (int)floor(wv * f) + 5;
    while (nu > 6 && nv > 8 && (size_t)nu * (size_t)nv > budget) {
      if ((double)(nu - 3) > aspect * (nv - 5)) nu--;
      else nv--;
    }
  }
  if (nu < 6 || nv < 8 || (size_t)nu * (size_t)nv > budget) {
    st = rtf_error_set(err, RTF_EINVAL,
                       "nnmask: %zu heights leave no room for a grid within %d bytes (at most %zu nodes a "
                       "height)", nh, RTF_NNMASK_BYTES, budget);
    goto done;
  }
  if (!(m = mask_alloc(nh, nu, nv))) {
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory (%d x %d grid)", nu, nv);
    goto done;
  }
  m->one_class = s->one_class;
  m->refuse = s->refuse;
  m->one_class_radius = s->ocr;
  memcpy(m->h, s->heights, nh * sizeof *m->h);
  const size_t S = slice_size(m);
  node = rtf_malloc_array(2 * S, sizeof *node);
  rtf_free(ix), rtf_free(d2);
  ix = rtf_malloc_array(S, sizeof *ix);
  d2 = rtf_malloc_array(2 * S, sizeof *d2);
  double *qk = rtf_malloc_array(nh, sizeof *qk);
  if (!node || !ix || !d2 || !qk) {
    rtf_free(qk);
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
    goto done;
  }
  m->su = X / (nu - 3);
  m->sv = Y / (nv - 5);
  for (size_t k = 0; k < nh && !st; k++) {
    hinfo *H = hi + k;
    if (!H->have) continue;
    m->cy[k] = 0.5 * (H->y0 + H->y1);
    st = fill_slice(s, ord, hi, k, m, m->g + k * S, &qk[k], node, ix, d2, err);
  }
  /* empty heights: the nearest non-empty one's frame, all outside */
  for (size_t k = 0; k < nh && !st; k++) {
    if (hi[k].have) continue;
    size_t j = SIZE_MAX;
    for (size_t off = 1; off < nh && j == SIZE_MAX; off++) {
      if (k >= off && hi[k - off].have) j = k - off;
      else if (k + off < nh && hi[k + off].have) j = k + off;
    }
    m->cy[k] = m->cy[j];
    int vmax = 1;
    for (size_t o = 0; o < S; o++) vmax = m->g[j * S + o] > vmax ? m->g[j * S + o] : vmax;
    for (size_t o = 0; o < S; o++) m->g[k * S + o] = (int16_t)-vmax;
  }
  rtf_free(qk);
  if (st) goto done;
  /* refusal radii: as far from the centre as the samples reach, and refuse
   * spacings more */
  for (size_t k = 0; k < nh; k++) {
    double far = 0;
    for (size_t u = 0; u < hi[k].n; u++) {
      size_t i = ord[hi[k].a + u];
      far = fmax(far, hypot(s->px[i], s->py[i] - m->cy[k]));
    }
    for (size_t u = 0; u < hi[k].bn; u++) {
      size_t i = hi[k].ba + u;
      far = fmax(far, hypot(s->bx[i], s->by[i] - m->cy[k]) * (1 + s->straddle));
    }
    m->rr[k] = s->one_class ? INFINITY : far + s->refuse * hi[k].sp;
  }
  mask_finish(m);
done:
  rtf_free(hi), rtf_free(ord), rtf_free(nn), rtf_free(ix), rtf_free(d2), rtf_free(node);
  if (st) {
    mask_free(m);
    return st;
  }
  *out = m;
  return RTF_OK;
}

static int mask_fit(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state,
                    rtf_error *err) {
  int one = s->fail_has_no_position != 0;
  size_t n = 0;
  for (size_t i = 0; i < s->n; i++) n += !one || s->pass[i];
  /* one-class data keep only the passing samples */
  double *xy = rtf_malloc_array(2 * (n ? n : 1), sizeof *xy);
  size_t *hk = rtf_malloc_array(n ? n : 1, sizeof *hk);
  uint8_t *lab = rtf_malloc(n ? n : 1);
  if (!xy || !hk || !lab) {
    rtf_free(xy), rtf_free(hk), rtf_free(lab);
    return rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory (%zu samples)", n);
  }
  size_t j = 0;
  for (size_t i = 0; i < s->n; i++) {
    if (one && !s->pass[i]) continue;
    xy[j] = s->px[i], xy[n + j] = s->py[i], hk[j] = s->height_index[i], lab[j] = s->pass[i] != 0;
    j++;
  }
  src b = {.nh = s->nheights, .heights = s->heights, .n = n, .px = xy, .py = xy + n, .lab = lab, .hk = hk,
           .one_class = one, .refuse = o->mask_refuse, .ocr = o->mask_one_class,
           .straddle = o->boundary_straddle > 0 && o->boundary_straddle < 0.5 ? o->boundary_straddle : 0.002};
  if (s->nboundary && s->bpx && s->bpy && s->bheight_index) {
    b.nb = s->nboundary, b.bx = s->bpx, b.by = s->bpy, b.bk = s->bheight_index, b.bcy = s->bcentre_y;
  }
  mask *m = NULL;
  int st = build(&b, &m, err);
  rtf_free(xy), rtf_free(hk), rtf_free(lab);
  if (st) return st;
  *state = m;
  return RTF_OK;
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
  if (!st && !(m = mask_alloc(nh, (int)nx, (int)ny))) st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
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
    mask_finish(m);
  }
  rtf_free(bytes);
  for (int q = 0; q < 3; q++) rtf_free(a[q]);
  if (st) {
    mask_free(m);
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
    st = build(&b, &m, err);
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
    .fit = mask_fit,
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
    .free = mask_free,
};
