/* raypass_ellipse.c: the "minimalellipse" ray-pass function: per sampled
 * height, an axis-aligned ellipse enclosing the passing points on the ray-pass
 * plane; between heights centres and radii are interpolated linearly, beyond
 * the last height nothing passes. Queries follow pbrt-v4's raytransfer camera
 * exactly (first position >= r; below the first position the first ellipse;
 * inside when ((px-cx)/rx)^2 + ((py-cy)/ry)^2 <= 1), so an exported file
 * behaves the same there. Invariant: positions strictly increase, radii >= 0.
 *
 * Fitting: the passing points and their mirror images (px -> -px) are reduced
 * to their convex hull and given to Khachiyan's algorithm for the minimum-area
 * enclosing ellipse; the mirror makes that ellipse symmetric about px = 0, so
 * it is axis-aligned with centre x = 0, the only ellipses the file can hold.
 * Khachiyan stops when no point lies beyond (1 + tolerance) of the current
 * ellipse (in the quadratic form); the ellipse is then scaled so the farthest
 * training point lies on it: every training point is inside, and the area is
 * within about a factor (1 + tolerance) of the minimum.
 *
 * Fallbacks (recorded per height as "fitStatus" in the JSON):
 *  - "empty": no passing point. Radii 0 (nothing passes: pbrt's test divides
 *    by zero and fails), centre copied from the nearest height below.
 *  - "degenerate": one distinct point, or all mirrored points on one line. The
 *    ellipse through the extreme points along that line, its other radius
 *    RP_MIN_RADIUS: it passes (almost) only the training points themselves. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raypass_impl.h"

/* Radius given to the flat direction of a degenerate passing set (mm). */
#define RP_MIN_RADIUS 1e-6
/* Khachiyan iterations before giving up on the tolerance (the scaling step
 * still makes the ellipse enclosing). */
#define RP_KHACHIYAN_MAX_ITER 20000

enum { ST_GIVEN = 0, ST_KHACHIYAN, ST_EMPTY, ST_DEGENERATE };
static const char *const status_names[] = {"given", "khachiyan", "empty", "degenerate"};

typedef struct ellipse {
  size_t n;
  double *pos, *rx, *ry, *cx, *cy;
  unsigned char *status;
  /* Bucket index for batched queries: nbucket = 2 n even buckets over
   * [pos[0], pos[n - 1]], bucket[j] the first position at or above the
   * bucket's start, so that a query finds its interval in a step or two
   * instead of a bisection's unpredictable branches. nbucket = 0: not built
   * (positions not increasing), queries bisect. */
  size_t nbucket, *bucket;
  double inv_width;
} ellipse;

static void ellipse_free(void *p) {
  ellipse *e = p;
  if (!e) return;
  rtf_free(e->pos);
  rtf_free(e->status);
  rtf_free(e->bucket);
  rtf_free(e);
}

/* One allocation for the five arrays keeps freeing simple. */
static ellipse *ellipse_alloc(size_t n) {
  ellipse *e = rtf_calloc(1, sizeof *e);
  if (!e) return NULL;
  e->n = n;
  e->pos = rtf_malloc_array(5 * n, sizeof(double));
  e->status = rtf_calloc(n, 1);
  e->bucket = rtf_malloc_array(2 * n + 1, sizeof(size_t));
  if (!e->pos || !e->status || !e->bucket) {
    ellipse_free(e);
    return NULL;
  }
  e->rx = e->pos + n;
  e->ry = e->pos + 2 * n;
  e->cx = e->pos + 3 * n;
  e->cy = e->pos + 4 * n;
  return e;
}

/* The ellipse a of the way from position k - 1 to k. Single and batched
 * queries both use this and inside(), so they give the same bits. */
static inline void interpolate(const ellipse *e, size_t k, double a, double *rx, double *ry,
                               double *cx, double *cy) {
  *rx = e->rx[k - 1] + a * (e->rx[k] - e->rx[k - 1]);
  *ry = e->ry[k - 1] + a * (e->ry[k] - e->ry[k - 1]);
  *cx = e->cx[k - 1] + a * (e->cx[k] - e->cx[k - 1]);
  *cy = e->cy[k - 1] + a * (e->cy[k] - e->cy[k - 1]);
}

/* pbrt's test: ((px - cx) / rx)^2 + ((py - cy) / ry)^2 <= 1. */
static inline int inside(double px, double py, double rx, double ry, double cx, double cy) {
  return (px - cx) * (px - cx) / (rx * rx) + (py - cy) * (py - cy) / (ry * ry) <= 1;
}

/* The ellipse at height r with pbrt's rule; 0 beyond the last position. */
static int ellipse_at(const ellipse *e, double r, double *rx, double *ry, double *cx, double *cy) {
  /* first index with pos >= r, by bisection (pbrt scans linearly: same index) */
  size_t lo = 0, hi = e->n;
  while (lo < hi) {
    size_t mid = lo + (hi - lo) / 2;
    if (e->pos[mid] >= r) hi = mid;
    else lo = mid + 1;
  }
  if (lo == e->n) return 0;
  if (lo == 0) {
    *rx = e->rx[0], *ry = e->ry[0], *cx = e->cx[0], *cy = e->cy[0];
    return 1;
  }
  size_t k = lo;
  interpolate(e, k, (r - e->pos[k - 1]) / (e->pos[k] - e->pos[k - 1]), rx, ry, cx, cy);
  return 1;
}

static int ellipse_classify(const void *p, double r, double px, double py) {
  double rx, ry, cx, cy;
  if (!ellipse_at(p, r, &rx, &ry, &cx, &cy)) return RTF_RAYPASS_REFUSED;
  return inside(px, py, rx, ry, cx, cy) ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
}

/* Build the bucket index once the positions are final. */
static void ellipse_index(ellipse *e) {
  e->nbucket = 0;
  if (e->n < 2) return;
  for (size_t k = 1; k < e->n; k++)
    if (!(e->pos[k] > e->pos[k - 1])) return;
  const size_t nb = 2 * e->n;
  const double p0 = e->pos[0], w = (e->pos[e->n - 1] - p0) / (double)nb;
  if (!(w > 0) || !isfinite(w)) return;
  size_t k = 0;
  for (size_t j = 0; j < nb; j++) {
    double start = p0 + (double)j * w;
    while (k < e->n - 1 && e->pos[k] < start) k++;
    e->bucket[j] = k;
  }
  e->nbucket = nb;
  e->inv_width = 1 / w;
}

/* The same answers as ellipse_classify, query for query (the same index by
 * pbrt's rule, the same interpolation arithmetic), found through the bucket
 * index. Below the first position the first ellipse is the interpolation at
 * a = 0 of the first interval, the same bits. */
static void ellipse_classify_batch(const void *p, size_t n, const double *r, const double *px,
                                   const double *py, uint8_t *out) {
  const ellipse *e = p;
  if (!e->nbucket) {
    for (size_t i = 0; i < n; i++) out[i] = (uint8_t)ellipse_classify(p, r[i], px[i], py[i]);
    return;
  }
  const double p0 = e->pos[0], last = e->pos[e->n - 1], iw = e->inv_width;
  const size_t nb = e->nbucket;
  for (size_t i = 0; i < n; i++) {
    double ri = r[i];
    /* beyond the last height, negative (as rtf_raypass_classify), NAN */
    if (!(ri <= last) || !(ri >= 0) || !isfinite(px[i]) || !isfinite(py[i])) {
      out[i] = RTF_RAYPASS_REFUSED;
      continue;
    }
    size_t k = 1;
    double a = 0;
    if (ri > p0) {
      size_t j = (size_t)((ri - p0) * iw);
      k = e->bucket[j < nb ? j : nb - 1];
      while (k > 1 && e->pos[k - 1] >= ri) k--; /* rounding of the bucket start */
      while (e->pos[k] < ri) k++;               /* stops: pos[n - 1] >= ri */
      if (k == 0) k = 1;
      a = (ri - e->pos[k - 1]) / (e->pos[k] - e->pos[k - 1]);
    }
    double rx, ry, cx, cy;
    interpolate(e, k, a, &rx, &ry, &cx, &cy);
    out[i] = inside(px[i], py[i], rx, ry, cx, cy) ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
  }
}

static int ellipse_bounds(const void *p, double r, double box[4]) {
  double rx, ry, cx, cy;
  if (!ellipse_at(p, r, &rx, &ry, &cx, &cy) || !(rx > 0) || !(ry > 0)) return 0;
  box[0] = cx - rx, box[1] = cx + rx, box[2] = cy - ry, box[3] = cy + ry;
  return 1;
}

static size_t ellipse_nparams(const void *p) { return 5 * ((const ellipse *)p)->n; }
static size_t ellipse_size(const void *p) { return 5 * ((const ellipse *)p)->n * sizeof(double); }
static double ellipse_max_height(const void *p) {
  const ellipse *e = p;
  return e->pos[e->n - 1];
}
static const char *ellipse_height_status(const void *p, size_t k) {
  const ellipse *e = p;
  return k < e->n ? status_names[e->status[k]] : NULL;
}

/* ---- fitting ---- */

typedef rp_pt pt;
#define hull rp_hull

/* Inverse of a symmetric 3x3 matrix (row major); 0 if singular. */
static int inv3(const double a[9], double o[9]) {
  double c0 = a[4] * a[8] - a[5] * a[7], c1 = a[5] * a[6] - a[3] * a[8], c2 = a[3] * a[7] - a[4] * a[6];
  double det = a[0] * c0 + a[1] * c1 + a[2] * c2;
  if (!(fabs(det) > 0)) return 0;
  double id = 1 / det;
  o[0] = c0 * id;
  o[1] = (a[2] * a[7] - a[1] * a[8]) * id;
  o[2] = (a[1] * a[5] - a[2] * a[4]) * id;
  o[3] = c1 * id;
  o[4] = (a[0] * a[8] - a[2] * a[6]) * id;
  o[5] = (a[2] * a[3] - a[0] * a[5]) * id;
  o[6] = c2 * id;
  o[7] = (a[1] * a[6] - a[0] * a[7]) * id;
  o[8] = (a[0] * a[4] - a[1] * a[3]) * id;
  return 1;
}

/* Khachiyan's algorithm on m hull points (m >= 3, not collinear); u is
 * workspace of m. Writes the axis-aligned part of the ellipse. */
static void khachiyan(const pt *h, size_t m, double tol, double *u, double *rx, double *ry,
                      double *cx, double *cy) {
  for (size_t i = 0; i < m; i++) u[i] = 1.0 / (double)m;
  const double d = 2;
  for (int it = 0; it < RP_KHACHIYAN_MAX_ITER; it++) {
    double X[9] = {0}, Xi[9];
    for (size_t i = 0; i < m; i++) {
      double q[3] = {h[i].x, h[i].y, 1};
      for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) X[3 * a + b] += u[i] * q[a] * q[b];
    }
    if (!inv3(X, Xi)) break;
    size_t j = 0;
    double mj = -1;
    for (size_t i = 0; i < m; i++) {
      double q[3] = {h[i].x, h[i].y, 1}, v = 0;
      for (int a = 0; a < 3; a++)
        for (int b = 0; b < 3; b++) v += q[a] * Xi[3 * a + b] * q[b];
      if (v > mj) mj = v, j = i;
    }
    /* mj / (d + 1) is the largest point's quadratic form in the current
     * ellipse; 1 + tol means the tolerance is met. */
    if (mj <= (d + 1) * (1 + tol)) break;
    double step = (mj - d - 1) / ((d + 1) * (mj - 1));
    for (size_t i = 0; i < m; i++) u[i] *= 1 - step;
    u[j] += step;
  }
  double c[2] = {0, 0}, S[3] = {0, 0, 0};
  for (size_t i = 0; i < m; i++) c[0] += u[i] * h[i].x, c[1] += u[i] * h[i].y;
  for (size_t i = 0; i < m; i++) {
    double x = h[i].x - c[0], y = h[i].y - c[1];
    S[0] += u[i] * x * x, S[1] += u[i] * x * y, S[2] += u[i] * y * y;
  }
  /* A = S^-1 / d; keep its diagonal (the off-diagonal vanishes for the
   * mirrored set at convergence) and centre x = 0 by symmetry. */
  double det = S[0] * S[2] - S[1] * S[1];
  double a11 = S[2] / (d * det), a22 = S[0] / (d * det);
  *rx = 1 / sqrt(a11);
  *ry = 1 / sqrt(a22);
  *cx = 0;
  *cy = c[1];
}

/* Scale radii so the farthest point of p lies on the ellipse. */
static void enclose(const pt *p, size_t n, double *rx, double *ry, double cx, double cy) {
  double mx = 0;
  for (size_t i = 0; i < n; i++) {
    double u = (p[i].x - cx) / *rx, v = (p[i].y - cy) / *ry;
    double q = u * u + v * v;
    if (q > mx) mx = q;
  }
  if (mx > 1) {
    /* sqrt then a nudge: the product rounds, and a training point exactly on
     * the boundary must test inside. */
    double s = sqrt(mx) * (1 + 4 * 2.220446049250313e-16);
    *rx *= s;
    *ry *= s;
  }
}

static int ellipse_fit(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state,
                       rtf_error *err) {
  if (!(o->ellipse_tolerance > 0))
    return rtf_error_set(err, RTF_EINVAL, "minimalellipse: tolerance %g must be positive",
                         o->ellipse_tolerance);
  size_t nh = s->nheights;
  ellipse *e = ellipse_alloc(nh);
  size_t *count = rtf_calloc(nh, sizeof *count);
  size_t maxc = 0;
  if (!e || !count) goto nomem;
  /* With boundary points, a height that has them is fitted to them alone
   * (mirrored): the ellipse then encloses the boundary, not just the hull of
   * the passing samples inside it, which lies inward by up to a sample gap. */
  size_t *bcount = rtf_calloc(nh, sizeof *bcount);
  if (!bcount) goto nomem;
  for (size_t i = 0; i < s->nboundary; i++) bcount[s->bheight_index[i]]++;
  for (size_t i = 0; i < s->n; i++)
    if (s->pass[i]) count[s->height_index[i]]++;
  for (size_t k = 0; k < nh; k++)
    if (bcount[k] > count[k]) count[k] = bcount[k];
  for (size_t k = 0; k < nh; k++)
    if (count[k] > maxc) maxc = count[k];
  /* Workspaces for the largest height: mirrored points, hull, weights. */
  pt *p = rtf_malloc_array(2 * maxc + 1, sizeof *p);
  pt *h = rtf_malloc_array(4 * maxc + 2, sizeof *h);
  double *u = rtf_malloc_array(2 * maxc + 2, sizeof *u);
  if (!p || !h || !u) {
    rtf_free(p), rtf_free(h), rtf_free(u), rtf_free(bcount);
    goto nomem;
  }
  for (size_t k = 0; k < nh; k++) {
    e->pos[k] = s->heights[k];
    size_t n = 0;
    if (bcount[k]) {
      for (size_t i = 0; i < s->nboundary; i++) {
        if (s->bheight_index[i] != k) continue;
        p[n++] = (pt){s->bpx[i], s->bpy[i]};
        p[n++] = (pt){-s->bpx[i], s->bpy[i]};
      }
    } else
      for (size_t i = 0; i < s->n; i++) {
        if (!s->pass[i] || s->height_index[i] != k) continue;
        p[n++] = (pt){s->px[i], s->py[i]};
        p[n++] = (pt){-s->px[i], s->py[i]};
      }
    if (n == 0) {
      e->status[k] = ST_EMPTY;
      e->rx[k] = e->ry[k] = 0;
      e->cx[k] = k > 0 ? e->cx[k - 1] : 0;
      e->cy[k] = k > 0 ? e->cy[k - 1] : s->heights[k];
      continue;
    }
    size_t m = hull(p, n, h);
    if (m >= 3) {
      e->status[k] = ST_KHACHIYAN;
      khachiyan(h, m, o->ellipse_tolerance, u, &e->rx[k], &e->ry[k], &e->cx[k], &e->cy[k]);
      if (!isfinite(e->rx[k]) || !isfinite(e->ry[k])) m = 2;
    }
    if (m < 3) {
      /* Degenerate: bounding extents, the flat direction at RP_MIN_RADIUS. */
      double xmax = 0, ymin = INFINITY, ymax = -INFINITY;
      for (size_t i = 0; i < n; i++) {
        if (fabs(p[i].x) > xmax) xmax = fabs(p[i].x);
        if (p[i].y < ymin) ymin = p[i].y;
        if (p[i].y > ymax) ymax = p[i].y;
      }
      e->status[k] = ST_DEGENERATE;
      e->cx[k] = 0;
      e->cy[k] = 0.5 * (ymin + ymax);
      e->rx[k] = fmax(xmax, RP_MIN_RADIUS);
      e->ry[k] = fmax(0.5 * (ymax - ymin), RP_MIN_RADIUS);
    }
    enclose(p, n, &e->rx[k], &e->ry[k], e->cx[k], e->cy[k]);
  }
  rtf_free(p), rtf_free(h), rtf_free(u), rtf_free(count), rtf_free(bcount);
  ellipse_index(e);
  *state = e;
  return RTF_OK;
nomem:
  rtf_free(count);
  ellipse_free(e);
  return rtf_error_set(err, RTF_ENOMEM, "minimalellipse: out of memory (%zu heights)", nh);
}

/* ---- construction from parameters and JSON ---- */

static int ellipse_check(const ellipse *e, rtf_error *err) {
  if (e->n == 0) return rtf_error_set(err, RTF_EINVAL, "minimalellipse: no positions");
  for (size_t k = 0; k < e->n; k++) {
    if (!isfinite(e->pos[k]) || (k > 0 && !(e->pos[k] > e->pos[k - 1])))
      return rtf_error_set(err, RTF_EINVAL,
                           "minimalellipse: positions must increase (positions[%zu] = %g)", k,
                           e->pos[k]);
    if (!(e->rx[k] >= 0) || !(e->ry[k] >= 0) || !isfinite(e->rx[k]) || !isfinite(e->ry[k]))
      return rtf_error_set(err, RTF_EINVAL, "minimalellipse: radii[%zu] = (%g, %g) must be >= 0",
                           k, e->rx[k], e->ry[k]);
    if (!isfinite(e->cx[k]) || !isfinite(e->cy[k]))
      return rtf_error_set(err, RTF_EINVAL, "minimalellipse: centers[%zu] not finite", k);
  }
  return RTF_OK;
}

int rtf_raypass_ellipse_new(size_t n, const double *positions, const double *radii_x,
                            const double *radii_y, const double *centers_x,
                            const double *centers_y, double plane_distance, rtf_raypass **rp,
                            rtf_error *err) {
  if (!(plane_distance > 0) || !isfinite(plane_distance))
    return rtf_error_set(err, RTF_EINVAL, "minimalellipse: plane distance %g must be positive",
                         plane_distance);
  if (n == 0) return rtf_error_set(err, RTF_EINVAL, "minimalellipse: no positions");
  ellipse *e = ellipse_alloc(n);
  if (!e) return rtf_error_set(err, RTF_ENOMEM, "minimalellipse: out of memory");
  memcpy(e->pos, positions, n * sizeof(double));
  memcpy(e->rx, radii_x, n * sizeof(double));
  memcpy(e->ry, radii_y, n * sizeof(double));
  memcpy(e->cx, centers_x, n * sizeof(double));
  memcpy(e->cy, centers_y, n * sizeof(double));
  int st = ellipse_check(e, err);
  if (st) {
    ellipse_free(e);
    return st;
  }
  ellipse_index(e);
  return rp_wrap(&rtf_raypass_ellipse, e, plane_distance, rp, err);
}

static int ellipse_from_json(const json_t *obj, void **state, rtf_error *err) {
  static const char *const keys[5] = {"positions", "radiiX", "radiiY", "centersX", "centersY"};
  double *v[5] = {0};
  size_t n[5] = {0};
  int st = RTF_OK;
  for (int i = 0; i < 5 && !st; i++) st = rp_json_doubles(obj, keys[i], &v[i], &n[i], err);
  for (int i = 1; i < 5 && !st; i++)
    if (n[i] != n[0])
      st = rtf_error_set(err, RTF_EPARSE, "raypass.%s: %zu values, positions has %zu", keys[i],
                         n[i], n[0]);
  if (!st && n[0] == 0) st = rtf_error_set(err, RTF_EPARSE, "raypass.positions: empty");
  ellipse *e = NULL;
  if (!st && !(e = ellipse_alloc(n[0])))
    st = rtf_error_set(err, RTF_ENOMEM, "minimalellipse: out of memory");
  if (!st) {
    double *dst[5] = {e->pos, e->rx, e->ry, e->cx, e->cy};
    for (int i = 0; i < 5; i++) memcpy(dst[i], v[i], n[0] * sizeof(double));
    json_t *fs = json_object_get(obj, "fitStatus");
    for (size_t k = 0; fs && k < n[0] && k < json_array_size(fs); k++) {
      const char *name = json_string_value(json_array_get(fs, k));
      for (int j = 0; name && j < 4; j++)
        if (strcmp(name, status_names[j]) == 0) e->status[k] = (unsigned char)j;
    }
    st = ellipse_check(e, err);
    if (st) {
      rtf_error_prefix(err, "raypass");
      st = RTF_EPARSE;
      if (err) err->status = RTF_EPARSE;
    }
  }
  for (int i = 0; i < 5; i++) rtf_free(v[i]);
  if (st) {
    ellipse_free(e);
    return st;
  }
  ellipse_index(e);
  *state = e;
  return RTF_OK;
}

static int ellipse_to_json(const void *p, json_t *obj, rtf_error *err) {
  const ellipse *e = p;
  int st = rp_json_set_doubles(obj, "positions", e->pos, e->n, err);
  if (!st) st = rp_json_set_doubles(obj, "radiiX", e->rx, e->n, err);
  if (!st) st = rp_json_set_doubles(obj, "radiiY", e->ry, e->n, err);
  if (!st) st = rp_json_set_doubles(obj, "centersX", e->cx, e->n, err);
  if (!st) st = rp_json_set_doubles(obj, "centersY", e->cy, e->n, err);
  int fitted = 0;
  for (size_t k = 0; k < e->n; k++) fitted |= e->status[k] != ST_GIVEN;
  if (!st && fitted) {
    /* extension key: how each height was fitted (pbrt ignores it) */
    json_t *a = json_array();
    for (size_t k = 0; a && k < e->n; k++)
      if (json_array_append_new(a, json_string(status_names[e->status[k]])) != 0) {
        json_decref(a);
        a = NULL;
      }
    if (!a || json_object_set_new(obj, "fitStatus", a) != 0)
      st = rtf_error_set(err, RTF_ENOMEM, "minimalellipse: out of memory");
  }
  return st;
}

const rtf_raypass_method rtf_raypass_ellipse = {
    .name = "minimalellipse",
    .fit = ellipse_fit,
    .from_json = ellipse_from_json,
    .to_json = ellipse_to_json,
    .classify = ellipse_classify,
    .classify_batch = ellipse_classify_batch,
    .bounds = ellipse_bounds,
    .nparams = ellipse_nparams,
    .size_bytes = ellipse_size,
    .max_height = ellipse_max_height,
    .height_status = ellipse_height_status,
    .free = ellipse_free,
};
