/* raypass_nnmask.c: the "nnmask" ray-pass function: the training samples'
 * points on the ray-pass plane with their pass/fail labels, in exact FLANN
 * kd-trees (FLANN_INDEX_KDTREE_SINGLE, unlimited checks), one per sampled
 * height. Non-convex and multi-part pass regions come for free. Invariant:
 * the mask owns the point arrays its trees point into (per height, passing
 * points first), and frees the trees first.
 *
 * Every sample carries a depth, worked out when the mask is built: half the
 * distance to the nearest sample of the other label (the edge lies about
 * midway), positive for passing samples, negative for failing ones. A height
 * j judges a point by phi_j = the depth of its nearest sample: the label's
 * sign, and how far inside or outside the edge it lies. A height without any
 * passing sample gives its failing samples the depth -c, c half the largest
 * depth of the nearest height that has some, so that a region vanishing
 * between two heights shrinks roughly linearly as the ellipses' radii do. A query at height r between sampled heights k and k+1 (weight t
 * toward k+1) shifts py at each of the two by how far the passing region's
 * centroid moves between r and that height (regions slide with r, as the
 * ellipses' centres do) and passes when (1 - t) phi_k + t phi_{k+1} > 0:
 * interpolating these signed distances morphs the edge between heights
 * instead of snapping it to the nearer one.
 *  - two-class: a height whose nearest sample is farther than refuse x its
 *    spacing (median nearest-neighbour distance of its samples) abstains; when
 *    both abstain, or r lies outside the sampled heights, the query is refused.
 *  - one-class (failed samples without positions, as in Zemax dumps): only
 *    passing samples are stored and phi_j = one_class x spacing - d_pass.
 *    Only r outside the sampled heights is refused.
 * JSON (an extension; pbrt-v4 knows no such method): "positions" (heights),
 * "counts" (samples per height), "px", "py", "labels" (two-class only),
 * "oneClass", "refuse", "oneClassRadius". Trees are rebuilt on load, never read
 * from index files.
 * Threads: FLANN's C API writes its (global) log level on every call, always
 * the same value here; otherwise queries share nothing. */
#include <flann/flann.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raypass_impl.h"

/* Neighbours asked per height and query (the depth makes one enough). */
#define RP_MASK_K 1

typedef struct mask {
  size_t nh, n;
  double *heights;
  size_t *start;     /* nh + 1 offsets into the points */
  double *xy;        /* 2 per point, grouped by height */
  uint8_t *label;
  double *cy;        /* mean py of the passing points per height (NAN: none) */
  double *spacing;   /* per height */
  double *depth;     /* per point, signed (see above); rebuilt, never stored */
  double *box;       /* 4 per height: bounding box of the passing points */
  int one_class;
  double refuse, one_class_radius;
  size_t *npass;        /* passing points per height (they come first) */
  flann_index_t *index; /* per height; NULL when the height holds no point */
  struct FLANNParameters fp;
} mask;

static void mask_free(void *p) {
  mask *m = p;
  if (!m) return;
  for (size_t k = 0; m->index && k < m->nh; k++)
    if (m->index[k]) flann_free_index_double(m->index[k], &m->fp);
  rtf_free(m->npass);
  rtf_free(m->index);
  rtf_free(m->heights);
  rtf_free(m->start);
  rtf_free(m->xy);
  rtf_free(m->label);
  rtf_free(m->cy);
  rtf_free(m->spacing);
  rtf_free(m->depth);
  rtf_free(m->box);
  rtf_free(m);
}

static mask *mask_alloc(size_t nh, size_t n) {
  mask *m = rtf_calloc(1, sizeof *m);
  if (!m) return NULL;
  m->nh = nh;
  m->n = n;
  m->heights = rtf_malloc_array(nh, sizeof(double));
  m->start = rtf_calloc(nh + 1, sizeof(size_t));
  m->xy = rtf_malloc_array(2 * (n ? n : 1), sizeof(double));
  m->label = rtf_malloc_array(n ? n : 1, 1);
  m->cy = rtf_malloc_array(nh, sizeof(double));
  m->spacing = rtf_calloc(nh, sizeof(double));
  m->depth = rtf_calloc(n ? n : 1, sizeof(double));
  m->box = rtf_malloc_array(4 * nh, sizeof(double));
  m->index = rtf_calloc(nh, sizeof(flann_index_t));
  m->npass = rtf_calloc(nh, sizeof(size_t));
  if (!m->heights || !m->start || !m->xy || !m->label || !m->cy || !m->spacing || !m->depth || !m->box ||
      !m->index || !m->npass) {
    mask_free(m);
    return NULL;
  }
  m->fp = DEFAULT_FLANN_PARAMETERS;
  m->fp.algorithm = FLANN_INDEX_KDTREE_SINGLE;
  m->fp.checks = FLANN_CHECKS_UNLIMITED; /* exact, deterministic */
  m->fp.cores = 1;
  m->fp.log_level = FLANN_LOG_NONE;
  m->fp.random_seed = 1;
  return m;
}

/* phi of height k from its nearest samples (kn of them, idx into the
 * height's points, squared distances d2, increasing); 0 when it abstains. */
static int height_phi(const mask *m, size_t k, size_t kn, const int *idx, const double *d2,
                      double *phi) {
  double sp = m->spacing[k];
  if (kn == 0) {
    /* no point at this height: an empty one-class height says "fail" */
    if (!m->one_class) return 0;
    *phi = -m->refuse * sp;
    return 1;
  }
  double d1 = sqrt(d2[0]);
  if (m->one_class) {
    *phi = fmax(m->one_class_radius * sp - d1, -m->refuse * sp);
    return 1;
  }
  if (d1 > m->refuse * sp) return 0;
  (void)kn;
  *phi = m->depth[m->start[k] + (size_t)idx[0]];
  return 1;
}

static size_t kn_of(const mask *m, size_t k) {
  size_t n = m->start[k + 1] - m->start[k];
  if (m->one_class) return n ? 1 : 0;
  return n < RP_MASK_K ? n : RP_MASK_K;
}

static int height_query(const mask *m, size_t k, double x, double y, double *phi) {
  size_t kn = kn_of(m, k);
  int idx[RP_MASK_K];
  double d2[RP_MASK_K], q[2] = {x, y};
  if (kn > 0) {
    struct FLANNParameters fp = m->fp;
    if (flann_find_nearest_neighbors_index_double(m->index[k], q, 1, idx, d2, (int)kn, &fp) != 0)
      return 0;
  }
  return height_phi(m, k, kn, idx, d2, phi);
}

static int bracket(const mask *m, double r, size_t *k, double *t) {
  if (r < m->heights[0] || r > m->heights[m->nh - 1]) return 0;
  size_t lo = 0, hi = m->nh - 1;
  while (hi - lo > 1) {
    size_t mid = (lo + hi) / 2;
    if (m->heights[mid] <= r) lo = mid;
    else hi = mid;
  }
  *k = lo;
  *t = m->nh == 1 ? 0 : (r - m->heights[lo]) / (m->heights[hi] - m->heights[lo]);
  if (*t >= 1) *k = hi, *t = 0;
  return 1;
}

/* py offset of the passing region at r relative to height j. */
static double shift(const mask *m, size_t k, double t, size_t j) {
  double a = m->cy[k], b = k + 1 < m->nh ? m->cy[k + 1] : a;
  if (isnan(a) || isnan(b) || isnan(m->cy[j])) return 0;
  return a + t * (b - a) - m->cy[j];
}

static int mask_classify(const void *p, double r, double px, double py) {
  const mask *m = p;
  size_t k;
  double t;
  if (!bracket(m, r, &k, &t)) return RTF_RAYPASS_REFUSED;
  double w = 0, v = 0;
  for (size_t j = k; j <= k + 1 && j < m->nh; j++) {
    double wj = j == k ? 1 - t : t, phi;
    if (wj <= 0) continue;
    if (!height_query(m, j, px, py - shift(m, k, t, j), &phi)) continue;
    w += wj;
    v += wj * phi;
  }
  if (w == 0) return RTF_RAYPASS_REFUSED;
  return v > 0 ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
}

/* Batched queries: FLANN's C API costs microseconds per call, so the
 * queries are grouped by the height they ask and each tree searched once. */
static void mask_classify_batch(const void *p, size_t n, const double *r, const double *px,
                                const double *py, uint8_t *out) {
  const mask *m = p;
  size_t *cnt = rtf_calloc(m->nh + 1, sizeof *cnt);
  size_t *slot = rtf_malloc_array(2 * (n ? n : 1), sizeof *slot);
  double *q = rtf_malloc_array(4 * (n ? n : 1), sizeof *q), *dist = rtf_malloc_array(2 * (n ? n : 1), sizeof *dist);
  double *wv = rtf_calloc(2 * (n ? n : 1), sizeof *wv);
  double *dq = rtf_malloc_array(2 * RP_MASK_K * (n ? n : 1), sizeof *dq);
  int *idx = rtf_malloc_array(2 * RP_MASK_K * (n ? n : 1), sizeof *idx);
  size_t *fill = rtf_malloc_array(m->nh + 1, sizeof *fill);
  if (!cnt || !slot || !q || !dist || !wv || !dq || !idx || !fill) {
    for (size_t i = 0; i < n; i++) {
      int ok = r[i] >= 0 && isfinite(r[i]) && isfinite(px[i]) && isfinite(py[i]);
      out[i] = (uint8_t)(ok ? mask_classify(p, r[i], px[i], py[i]) : RTF_RAYPASS_REFUSED);
    }
    goto done;
  }
  /* pass 1: count the queries per height (slot 2i: height k, 2i+1: k+1) */
  for (size_t i = 0; i < n; i++) {
    size_t k;
    double t;
    slot[2 * i] = slot[2 * i + 1] = SIZE_MAX;
    int ok = r[i] >= 0 && isfinite(r[i]) && isfinite(px[i]) && isfinite(py[i]);
    if (!ok || !bracket(m, r[i], &k, &t)) {
      out[i] = RTF_RAYPASS_REFUSED;
      continue;
    }
    out[i] = 255;
    for (size_t j = k; j <= k + 1 && j < m->nh; j++) {
      double w = j == k ? 1 - t : t;
      if (w <= 0) continue;
      slot[2 * i + (j - k)] = j;
      wv[2 * i + (j - k)] = w;
      cnt[j + 1]++;
    }
  }
  for (size_t j = 0; j < m->nh; j++) cnt[j + 1] += cnt[j];
  memcpy(fill, cnt, (m->nh + 1) * sizeof *fill);
  /* pass 2: shifted query points, packed by height */
  for (size_t i = 0; i < n; i++) {
    if (out[i] != 255) continue;
    size_t k;
    double t;
    bracket(m, r[i], &k, &t);
    for (int e = 0; e < 2; e++) {
      size_t j = slot[2 * i + e];
      if (j == SIZE_MAX) continue;
      size_t at = fill[j]++;
      q[2 * at] = px[i];
      q[2 * at + 1] = py[i] - shift(m, k, t, j);
      slot[2 * i + e] = at; /* now: where its answer lands */
    }
  }
  struct FLANNParameters fp = m->fp;
  for (size_t j = 0; j < m->nh; j++) {
    size_t a = cnt[j], c = cnt[j + 1] - a, kn = kn_of(m, j);
    if (c == 0) continue;
    int ok = kn == 0 || flann_find_nearest_neighbors_index_double(m->index[j], q + 2 * a, (int)c,
                                                                  idx + a * RP_MASK_K, dq + a * RP_MASK_K,
                                                                  (int)kn, &fp) == 0;
    /* FLANN packs kn results per query; phi into dist */
    for (size_t u = a; u < a + c; u++) {
      double phi;
      const int *iu = idx + a * RP_MASK_K + (u - a) * kn;
      const double *du = dq + a * RP_MASK_K + (u - a) * kn;
      dist[u] = ok && height_phi(m, j, kn, iu, du, &phi) ? phi : NAN;
    }
  }
  for (size_t i = 0; i < n; i++) {
    if (out[i] != 255) continue;
    double w = 0, v = 0;
    for (int e = 0; e < 2; e++) {
      if (wv[2 * i + e] <= 0) continue;
      double phi = dist[slot[2 * i + e]];
      if (isnan(phi)) continue;
      w += wv[2 * i + e];
      v += wv[2 * i + e] * phi;
    }
    out[i] = (uint8_t)(w == 0 ? RTF_RAYPASS_REFUSED : v > 0 ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL);
  }
done:
  rtf_free(cnt), rtf_free(slot), rtf_free(q), rtf_free(dist), rtf_free(wv), rtf_free(dq), rtf_free(idx), rtf_free(fill);
}

static int mask_bounds(const void *p, double r, double box[4]) {
  const mask *m = p;
  size_t k;
  double t;
  if (!bracket(m, r, &k, &t)) return 0;
  int any = 0;
  double b[4] = {INFINITY, -INFINITY, INFINITY, -INFINITY};
  for (size_t j = k; j <= k + 1 && j < m->nh; j++) {
    if ((j == k ? 1 - t : t) <= 0 || isnan(m->cy[j])) continue;
    double s = shift(m, k, t, j), g = m->spacing[j] * (m->one_class ? m->one_class_radius : 1);
    b[0] = fmin(b[0], m->box[4 * j] - g);
    b[1] = fmax(b[1], m->box[4 * j + 1] + g);
    b[2] = fmin(b[2], m->box[4 * j + 2] + s - g);
    b[3] = fmax(b[3], m->box[4 * j + 3] + s + g);
    any = 1;
  }
  if (any) memcpy(box, b, sizeof b);
  return any;
}

static size_t mask_nparams(const void *p) {
  const mask *m = p;
  return m->nh + 2 * m->n + (m->one_class ? 0 : m->n);
}
static size_t mask_size(const void *p) {
  const mask *m = p;
  return m->nh * sizeof(double) + m->n * 2 * sizeof(double) + (m->one_class ? 0 : m->n);
}
static double mask_max_height(const void *p) {
  const mask *m = p;
  return m->heights[m->nh - 1];
}

static int dcmp(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return x < y ? -1 : x > y;
}

/* Put each height's passing points first (stable, so a mask written by
 * to_json reloads in the same order). */
static int order_pass_first(mask *m, rtf_error *err) {
  double *xy = rtf_malloc_array(2 * (m->n ? m->n : 1), sizeof *xy);
  uint8_t *lab = rtf_malloc_array(m->n ? m->n : 1, 1);
  if (!xy || !lab) {
    rtf_free(xy), rtf_free(lab);
    return rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  }
  for (size_t k = 0; k < m->nh; k++) {
    size_t o = m->start[k];
    for (int want = 1; want >= 0; want--)
      for (size_t i = m->start[k]; i < m->start[k + 1]; i++)
        if (m->label[i] == want) {
          xy[2 * o] = m->xy[2 * i], xy[2 * o + 1] = m->xy[2 * i + 1], lab[o++] = (uint8_t)want;
        }
  }
  rtf_free(m->xy), rtf_free(m->label);
  m->xy = xy, m->label = lab;
  return RTF_OK;
}

/* Depths of all samples (two-class): per height, trees of each label alone
 * (only while building) and, for every sample, its nearest one of the other
 * label. */
static int depths(mask *m, rtf_error *err) {
  for (size_t k = 0; k < m->nh; k++) {
    size_t a = m->start[k], n = m->start[k + 1] - a, np = m->npass[k];
    if (np == 0 || np == n) continue;
    flann_index_t t[2];
    float speedup;
    t[0] = flann_build_index_double(m->xy + 2 * a, (int)np, 2, &speedup, &m->fp);
    t[1] = flann_build_index_double(m->xy + 2 * (a + np), (int)(n - np), 2, &speedup, &m->fp);
    if (!t[0] || !t[1]) {
      if (t[0]) flann_free_index_double(t[0], &m->fp);
      if (t[1]) flann_free_index_double(t[1], &m->fp);
      return rtf_error_set(err, RTF_ENOMEM, "nnmask: FLANN could not build the trees of height %zu", k);
    }
    /* passing samples ask the failing tree and the other way round */
    for (int lab = 0; lab < 2; lab++) {
      size_t from = lab == 0 ? a : a + np, cnt = lab == 0 ? np : n - np;
      for (size_t i = from; i < from + cnt; i++) {
        int idx;
        double d2 = INFINITY;
        flann_find_nearest_neighbors_index_double(t[1 - lab], m->xy + 2 * i, 1, &idx, &d2, 1, &m->fp);
        m->depth[i] = (lab == 0 ? 0.5 : -0.5) * sqrt(d2);
      }
    }
    flann_free_index_double(t[0], &m->fp);
    flann_free_index_double(t[1], &m->fp);
  }
  /* heights where every sample passes keep the depth of their deepest
   * neighbour's scale; heights where none passes get -c (file comment) */
  for (size_t k = 0; k < m->nh; k++) {
    size_t a = m->start[k], n = m->start[k + 1] - a, np = m->npass[k];
    if (np != 0 && np != n) continue;
    double c = 0;
    for (size_t off = 1; off < m->nh && c == 0; off++)
      for (int side = -1; side <= 1; side += 2) {
        long j = (long)k + side * (long)off;
        if (j < 0 || j >= (long)m->nh || m->npass[j] == 0 ||
            m->npass[j] == m->start[j + 1] - m->start[j])
          continue;
        for (size_t i = m->start[j]; i < m->start[j + 1]; i++) c = fmax(c, fabs(m->depth[i]));
      }
    if (c == 0) c = m->spacing[k];
    for (size_t i = a; i < a + n; i++) m->depth[i] = np ? 0.5 * c : -0.5 * c;
  }
  return RTF_OK;
}

/* Trees, centroids, boxes and spacings from the points already in place. */
static int mask_build(mask *m, rtf_error *err) {
  int st = order_pass_first(m, err);
  if (st) return st;
  size_t maxn = 0;
  for (size_t k = 0; k < m->nh; k++)
    if (m->start[k + 1] - m->start[k] > maxn) maxn = m->start[k + 1] - m->start[k];
  double *nn = rtf_malloc_array(maxn > m->nh ? maxn : m->nh + 1, sizeof *nn);
  if (!nn) return rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  size_t npass = 0;
  for (size_t k = 0; k < m->nh; k++) {
    size_t a = m->start[k], n = m->start[k + 1] - a;
    double sy = 0, *b = m->box + 4 * k;
    size_t np = 0;
    b[0] = b[2] = INFINITY;
    b[1] = b[3] = -INFINITY;
    for (size_t i = a; i < a + n && m->label[i]; i++) {
      double x = m->xy[2 * i], y = m->xy[2 * i + 1];
      sy += y, np++;
      b[0] = fmin(b[0], x), b[1] = fmax(b[1], x), b[2] = fmin(b[2], y), b[3] = fmax(b[3], y);
    }
    m->npass[k] = np;
    npass += np;
    m->cy[k] = np ? sy / (double)np : NAN;
    if (n == 0) continue;
    float speedup;
    m->index[k] = flann_build_index_double(m->xy + 2 * a, (int)n, 2, &speedup, &m->fp);
    if (!m->index[k]) {
      rtf_free(nn);
      return rtf_error_set(err, RTF_ENOMEM, "nnmask: FLANN could not build the tree of height %zu", k);
    }
    /* spacing: median distance from each sample to its nearest other one */
    size_t cnt = 0;
    for (size_t i = a; i < a + n && n > 1; i++) {
      int idx[2];
      double d2[2];
      if (flann_find_nearest_neighbors_index_double(m->index[k], m->xy + 2 * i, 1, idx, d2, 2,
                                                    &m->fp) == 0)
        nn[cnt++] = sqrt(d2[1]);
    }
    if (cnt) {
      qsort(nn, cnt, sizeof *nn, dcmp);
      m->spacing[k] = nn[cnt / 2];
    }
  }
  /* A height with one sample (or coincident ones) borrows the median spacing
   * of the others, so that it can still answer near itself. */
  double fallback = 0;
  size_t c = 0;
  for (size_t k = 0; k < m->nh; k++)
    if (m->spacing[k] > 0) nn[c++] = m->spacing[k];
  if (c) {
    qsort(nn, c, sizeof *nn, dcmp);
    fallback = nn[c / 2];
  }
  for (size_t k = 0; k < m->nh; k++)
    if (!(m->spacing[k] > 0)) m->spacing[k] = fallback;
  rtf_free(nn);
  if (!m->one_class) {
    st = depths(m, err);
    if (st) return st;
  }
  if (npass == 0) return rtf_error_set(err, RTF_EINVAL, "nnmask: no passing sample: an empty mask");
  if (!(fallback > 0))
    return rtf_error_set(err, RTF_EINVAL, "nnmask: every height holds a single point; no spacing");
  return RTF_OK;
}

static int mask_fit(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state,
                    rtf_error *err) {
  if (!(o->mask_refuse > 0) || !(o->mask_one_class > 0))
    return rtf_error_set(err, RTF_EINVAL, "nnmask: refuse %g and one-class radius %g must be > 0",
                         o->mask_refuse, o->mask_one_class);
  int one = s->fail_has_no_position != 0;
  size_t n = 0;
  for (size_t i = 0; i < s->n; i++) n += !one || s->pass[i];
  mask *m = mask_alloc(s->nheights, n);
  if (!m) return rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory (%zu samples)", n);
  m->one_class = one;
  m->refuse = o->mask_refuse;
  m->one_class_radius = o->mask_one_class;
  memcpy(m->heights, s->heights, s->nheights * sizeof(double));
  for (size_t i = 0; i < s->n; i++)
    if (!one || s->pass[i]) m->start[s->height_index[i] + 1]++;
  for (size_t k = 0; k < s->nheights; k++) m->start[k + 1] += m->start[k];
  size_t *fill = rtf_malloc_array(s->nheights, sizeof *fill);
  if (!fill) {
    mask_free(m);
    return rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  }
  memcpy(fill, m->start, s->nheights * sizeof *fill);
  for (size_t i = 0; i < s->n; i++) {
    if (one && !s->pass[i]) continue;
    size_t j = fill[s->height_index[i]]++;
    m->xy[2 * j] = s->px[i];
    m->xy[2 * j + 1] = s->py[i];
    m->label[j] = s->pass[i] ? 1 : 0;
  }
  rtf_free(fill);
  int st = mask_build(m, err);
  if (st) {
    mask_free(m);
    return st;
  }
  *state = m;
  return RTF_OK;
}

static int mask_from_json(const json_t *obj, void **state, rtf_error *err) {
  double *pos = NULL, *cnt = NULL, *px = NULL, *py = NULL, *lab = NULL;
  size_t nh = 0, nc = 0, nx = 0, ny = 0, nl = 0;
  mask *m = NULL;
  int one = json_is_true(json_object_get(obj, "oneClass"));
  int st = rp_json_doubles(obj, "positions", &pos, &nh, err);
  if (!st) st = rp_json_doubles(obj, "counts", &cnt, &nc, err);
  if (!st) st = rp_json_doubles(obj, "px", &px, &nx, err);
  if (!st) st = rp_json_doubles(obj, "py", &py, &ny, err);
  if (!st && !one) st = rp_json_doubles(obj, "labels", &lab, &nl, err);
  size_t total = 0;
  for (size_t k = 0; !st && k < nc; k++) {
    if (!(cnt[k] >= 0) || cnt[k] != floor(cnt[k]))
      st = rtf_error_set(err, RTF_EPARSE, "raypass.counts[%zu]: %g is not a count", k, cnt[k]);
    else total += (size_t)cnt[k];
  }
  if (!st && (nh == 0 || nc != nh || nx != total || ny != total || (!one && nl != total)))
    st = rtf_error_set(err, RTF_EPARSE,
                       "raypass: nnmask sizes disagree (%zu positions, %zu counts summing to %zu, "
                       "%zu px, %zu py, %zu labels)",
                       nh, nc, total, nx, ny, nl);
  for (size_t k = 0; !st && k < nh; k++)
    if (!isfinite(pos[k]) || (k > 0 && !(pos[k] > pos[k - 1])))
      st = rtf_error_set(err, RTF_EPARSE, "raypass.positions[%zu]: %g does not increase", k, pos[k]);
  double refuse = 3, ocr = 1.5;
  json_t *v;
  if ((v = json_object_get(obj, "refuse")) && json_is_number(v)) refuse = json_number_value(v);
  if ((v = json_object_get(obj, "oneClassRadius")) && json_is_number(v)) ocr = json_number_value(v);
  if (!st && (!(refuse > 0) || !(ocr > 0)))
    st = rtf_error_set(err, RTF_EPARSE, "raypass: refuse %g, oneClassRadius %g must be > 0", refuse,
                       ocr);
  if (!st && !(m = mask_alloc(nh, total))) st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  if (!st) {
    m->one_class = one;
    m->refuse = refuse;
    m->one_class_radius = ocr;
    memcpy(m->heights, pos, nh * sizeof *pos);
    for (size_t k = 0; k < nh; k++) m->start[k + 1] = m->start[k] + (size_t)cnt[k];
    for (size_t i = 0; i < total && !st; i++) {
      if (!isfinite(px[i]) || !isfinite(py[i]))
        st = rtf_error_set(err, RTF_EPARSE, "raypass.px/py[%zu]: not finite", i);
      m->xy[2 * i] = px[i];
      m->xy[2 * i + 1] = py[i];
      m->label[i] = one ? 1 : lab[i] != 0;
    }
    if (!st) st = mask_build(m, err);
  }
  rtf_free(pos), rtf_free(cnt), rtf_free(px), rtf_free(py), rtf_free(lab);
  if (st) {
    mask_free(m);
    return st;
  }
  *state = m;
  return RTF_OK;
}

static int mask_to_json(const void *p, json_t *obj, rtf_error *err) {
  const mask *m = p;
  double *tmp = rtf_malloc_array(m->n > m->nh ? m->n : m->nh, sizeof *tmp);
  if (!tmp) return rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  int st = rp_json_set_doubles(obj, "positions", m->heights, m->nh, err);
  for (size_t k = 0; k < m->nh; k++) tmp[k] = (double)(m->start[k + 1] - m->start[k]);
  if (!st) st = rp_json_set_doubles(obj, "counts", tmp, m->nh, err);
  for (size_t i = 0; i < m->n; i++) tmp[i] = m->xy[2 * i];
  if (!st) st = rp_json_set_doubles(obj, "px", tmp, m->n, err);
  for (size_t i = 0; i < m->n; i++) tmp[i] = m->xy[2 * i + 1];
  if (!st) st = rp_json_set_doubles(obj, "py", tmp, m->n, err);
  if (!st && !m->one_class) {
    json_t *a = json_array();
    for (size_t i = 0; a && i < m->n; i++)
      if (json_array_append_new(a, json_integer(m->label[i])) != 0) {
        json_decref(a);
        a = NULL;
      }
    if (!a || json_object_set_new(obj, "labels", a) != 0)
      st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  }
  rtf_free(tmp);
  if (!st && (json_object_set_new(obj, "oneClass", json_boolean(m->one_class)) != 0 ||
              json_object_set_new(obj, "refuse", json_real(m->refuse)) != 0 ||
              json_object_set_new(obj, "oneClassRadius", json_real(m->one_class_radius)) != 0))
    st = rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  return st;
}

const rtf_raypass_method rtf_raypass_nnmask = {
    .name = "nnmask",
    .fit = mask_fit,
    .from_json = mask_from_json,
    .to_json = mask_to_json,
    .classify = mask_classify,
    .classify_batch = mask_classify_batch,
    .bounds = mask_bounds,
    .nparams = mask_nparams,
    .size_bytes = mask_size,
    .max_height = mask_max_height,
    .height_status = NULL,
    .free = mask_free,
};
