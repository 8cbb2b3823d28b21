/* raypass_nnmask.c: the "nnmask" ray-pass function: the training samples'
 * points on the ray-pass plane with their pass/fail labels, one exact FLANN
 * kd-tree per sampled height (FLANN_INDEX_KDTREE_SINGLE, unlimited checks).
 * Non-convex and multi-part pass regions come for free. Invariant: the mask
 * owns the point arrays its trees point into, and frees the trees first.
 *
 * A query at height r between sampled heights k and k+1 (weight t toward
 * k+1) asks both trees, each after shifting py by how far the passing region's
 * centroid moves between r and that height (the region slides with r, as the
 * ellipses' centres do); the nearest sample answers for its height and the
 * heights vote with weights 1 - t and t (the nearer height wins a split).
 *  - two-class: a height whose nearest sample is farther than refuse x its
 *    spacing (median nearest-neighbour distance of its samples) abstains; when
 *    both abstain, or r lies outside the sampled heights, the query is refused.
 *  - one-class (failed samples without positions, as in Zemax dumps): only
 *    passing samples are stored; a height says "pass" when one lies within
 *    one_class x its spacing. Only r outside the sampled heights is refused.
 * JSON (an extension; pbrt-v4 knows no such method): "positions" (heights),
 * "counts" (samples per height), "px", "py", "labels" (two-class only),
 * "oneClass", "refuse", "oneClassRadius". Trees are rebuilt on load, never read
 * from index files.
 * Threads: FLANN's C API writes its (global) log level on every call, always
 * the same value here; otherwise queries share nothing. */
#include <flann/flann.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raypass_impl.h"

typedef struct mask {
  size_t nh, n;
  double *heights;
  size_t *start;     /* nh + 1 offsets into the points */
  double *xy;        /* 2 per point, grouped by height */
  uint8_t *label;
  double *cy;        /* mean py of the passing points per height (NAN: none) */
  double *spacing;   /* per height */
  double *box;       /* 4 per height: bounding box of the passing points */
  int one_class;
  double refuse, one_class_radius;
  flann_index_t *index; /* per height; NULL where the height holds no point */
  struct FLANNParameters fp;
} mask;

static void mask_free(void *p) {
  mask *m = p;
  if (!m) return;
  for (size_t k = 0; m->index && k < m->nh; k++)
    if (m->index[k]) flann_free_index_double(m->index[k], &m->fp);
  rtf_free(m->index);
  rtf_free(m->heights);
  rtf_free(m->start);
  rtf_free(m->xy);
  rtf_free(m->label);
  rtf_free(m->cy);
  rtf_free(m->spacing);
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
  m->box = rtf_malloc_array(4 * nh, sizeof(double));
  m->index = rtf_calloc(nh, sizeof(flann_index_t));
  if (!m->heights || !m->start || !m->xy || !m->label || !m->cy || !m->spacing || !m->box ||
      !m->index) {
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

static int nearest(const mask *m, size_t k, double x, double y, size_t *i, double *d) {
  if (!m->index[k]) return 0;
  double q[2] = {x, y}, dist;
  int idx;
  struct FLANNParameters fp = m->fp;
  if (flann_find_nearest_neighbors_index_double(m->index[k], q, 1, &idx, &dist, 1, &fp) != 0)
    return 0;
  *i = m->start[k] + (size_t)idx;
  *d = sqrt(dist);
  return 1;
}

/* The vote of height k for the point (px, py) already shifted: 1 pass, 0 fail,
 * -1 abstain. */
static int height_vote(const mask *m, size_t k, double px, double py) {
  size_t i;
  double d;
  if (!nearest(m, k, px, py, &i, &d)) return m->one_class ? 0 : -1;
  if (m->one_class) return d <= m->one_class_radius * m->spacing[k];
  if (d > m->refuse * m->spacing[k]) return -1;
  return m->label[i];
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
    double wj = j == k ? 1 - t : t;
    if (wj <= 0) continue;
    int vote = height_vote(m, j, px, py - shift(m, k, t, j));
    if (vote < 0) continue;
    w += wj;
    v += wj * vote;
  }
  if (w == 0) return RTF_RAYPASS_REFUSED;
  return v > 0.5 * w ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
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

/* Trees, centroids, boxes and spacings from the points already in place. */
static int mask_build(mask *m, rtf_error *err) {
  size_t maxn = 0;
  for (size_t k = 0; k < m->nh; k++)
    if (m->start[k + 1] - m->start[k] > maxn) maxn = m->start[k + 1] - m->start[k];
  double *nn = rtf_malloc_array(maxn ? maxn : 1, sizeof *nn);
  if (!nn) return rtf_error_set(err, RTF_ENOMEM, "nnmask: out of memory");
  size_t npass = 0;
  for (size_t k = 0; k < m->nh; k++) {
    size_t a = m->start[k], n = m->start[k + 1] - a;
    double sy = 0, *b = m->box + 4 * k;
    size_t np = 0;
    b[0] = b[2] = INFINITY;
    b[1] = b[3] = -INFINITY;
    for (size_t i = a; i < a + n; i++) {
      if (!m->label[i]) continue;
      double x = m->xy[2 * i], y = m->xy[2 * i + 1];
      sy += y, np++;
      b[0] = fmin(b[0], x), b[1] = fmax(b[1], x), b[2] = fmin(b[2], y), b[3] = fmax(b[3], y);
    }
    npass += np;
    m->cy[k] = np ? sy / (double)np : NAN;
    if (n == 0) continue;
    float speedup;
    m->index[k] = flann_build_index_double(m->xy + 2 * a, (int)n, 2, &speedup, &m->fp);
    if (!m->index[k]) {
      rtf_free(nn);
      return rtf_error_set(err, RTF_ENOMEM, "nnmask: FLANN could not build the tree of height %zu",
                           k);
    }
    /* spacing: median distance from each sample to its nearest other sample */
    size_t cnt = 0;
    for (size_t i = 0; i < n && n > 1; i++) {
      int idx[2];
      double d2[2];
      if (flann_find_nearest_neighbors_index_double(m->index[k], m->xy + 2 * (a + i), 1, idx, d2,
                                                    2, &m->fp) == 0)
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
    .bounds = mask_bounds,
    .nparams = mask_nparams,
    .size_bytes = mask_size,
    .max_height = mask_max_height,
    .height_status = NULL,
    .free = mask_free,
};
