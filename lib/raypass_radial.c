/* raypass_radial.c: the "radial" ray-pass function: per sampled height a
 * centre (0, cy) on the ray-pass plane and the boundary radius rho(a) about
 * it at m directions, evenly spaced in the pseudo-angle a = dy / (|dx| + |dy|)
 * of the half plane px >= 0 (the lens is symmetric about the meridional
 * plane, so px enters as |px|). Between directions rho is linear in a,
 * between heights centre and radii are linear in r; beyond the last height it
 * refuses, below the first it answers as the first. Any pass region that is
 * star-shaped about its centre is held to the interpolation error, whatever
 * its shape: the circle intersections of pupil aberration at wide field, the
 * cat's eyes of vignetting, a fisheye's pupil. Invariant: positions strictly
 * increase, m >= 2, radii >= 0 and finite.
 *
 * Fitting: to boundary points when the samples carry them (bisected through
 * the lens, boundary.h), else to a boundary estimated per direction halfway
 * between the farthest passing sample and the nearest failing one beyond it.
 * Not a pbrt-v4 method: a file keeps a pbrt-readable function under
 * "raypass" and this one under the "raytransfer" key. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raypass_impl.h"

typedef struct radial {
  size_t n, m;
  double *pos, *cy, *rho; /* rho[k * m + j] */
} radial;

static void radial_free(void *p) {
  radial *g = p;
  if (!g) return;
  rtf_free(g->pos);
  rtf_free(g->rho);
  rtf_free(g);
}

static radial *radial_alloc(size_t n, size_t m) {
  radial *g = rtf_calloc(1, sizeof *g);
  if (!g) return NULL;
  g->n = n;
  g->m = m;
  g->pos = rtf_malloc_array(2 * n, sizeof(double));
  g->rho = n <= SIZE_MAX / m ? rtf_malloc_array(n * m, sizeof(double)) : NULL;
  if (!g->pos || !g->rho) {
    radial_free(g);
    return NULL;
  }
  g->cy = g->pos + n;
  return g;
}

static inline double pseudo_angle(double dx, double dy) {
  double s = dx + fabs(dy); /* dx >= 0 */
  return s > 0 ? dy / s : 0;
}

/* rho of height k at pseudo-angle a. */
static inline double rho_at(const radial *g, size_t k, double a) {
  double t = (a + 1) * 0.5 * (double)(g->m - 1);
  size_t j = t <= 0 ? 0 : (size_t)t;
  if (j > g->m - 2) j = g->m - 2;
  double f = t - (double)j;
  const double *r = g->rho + k * g->m;
  return r[j] + f * (r[j + 1] - r[j]);
}

/* The query; kept apart from fitting so a faster version can replace it
 * with the same answers. */
static int radial_classify(const void *p, double r, double px, double py) {
  const radial *g = p;
  size_t n = g->n;
  if (r > g->pos[n - 1]) return RTF_RAYPASS_REFUSED;
  size_t k = 0;
  double w = 0;
  if (n > 1 && r > g->pos[0]) {
    size_t lo = 0, hi = n - 1; /* pos[lo] < r <= pos[hi] */
    while (hi - lo > 1) {
      size_t mid = (lo + hi) / 2;
      if (g->pos[mid] < r) lo = mid;
      else hi = mid;
    }
    k = lo;
    w = (r - g->pos[lo]) / (g->pos[hi] - g->pos[lo]);
  }
  double c = g->cy[k], dx = fabs(px), dy;
  if (w > 0) c += w * (g->cy[k + 1] - c);
  dy = py - c;
  double a = pseudo_angle(dx, dy);
  double rho = rho_at(g, k, a);
  if (w > 0) rho += w * (rho_at(g, k + 1, a) - rho);
  return dx * dx + dy * dy <= rho * rho ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
}

static int radial_bounds(const void *p, double r, double box[4]) {
  const radial *g = p;
  if (r > g->pos[g->n - 1]) return 0;
  double xmax = 0, ymin = INFINITY, ymax = -INFINITY;
  int any = 0;
  for (size_t k = 0; k < g->n; k++) {
    /* the heights either side of r (or the first) */
    int use = (k + 1 < g->n && g->pos[k] <= r && r <= g->pos[k + 1]) || (k > 0 && g->pos[k - 1] <= r && r <= g->pos[k]) ||
              (k == 0 && r <= g->pos[0]);
    if (!use) continue;
    for (size_t j = 0; j < g->m; j++) {
      double rho = g->rho[k * g->m + j];
      if (rho > 0) any = 1;
      double a = -1 + 2 * (double)j / (double)(g->m - 1), ux = 1 - fabs(a), uy = a, l = hypot(ux, uy);
      /* between two directions the boundary can bulge past both by at most
       * the chord's sagitta, a few per cent at m >= 9: widen by the spacing */
      double rr = rho * (1 + 4.0 / (double)(g->m - 1));
      xmax = fmax(xmax, rr * ux / l + rr * 2.0 / (double)(g->m - 1));
      ymin = fmin(ymin, g->cy[k] + rr * uy / l - rr * 2.0 / (double)(g->m - 1));
      ymax = fmax(ymax, g->cy[k] + rr * uy / l + rr * 2.0 / (double)(g->m - 1));
    }
  }
  if (!any) return 0;
  box[0] = -xmax;
  box[1] = xmax;
  box[2] = ymin;
  box[3] = ymax;
  return 1;
}

static size_t radial_nparams(const void *p) {
  const radial *g = p;
  return g->n * (2 + g->m);
}
static size_t radial_size(const void *p) { return radial_nparams(p) * sizeof(double); }
static double radial_max_height(const void *p) {
  const radial *g = p;
  return g->pos[g->n - 1];
}

/* ---- fitting ---- */

typedef struct apt {
  double a, rho;
} apt;

static int apt_cmp(const void *x, const void *y) {
  const apt *p = x, *q = y;
  return (p->a > q->a) - (p->a < q->a);
}

/* rho at the m grid directions from points (a, rho) sorted by a: linear
 * between points, constant beyond the first and last. */
static void resample(const apt *p, size_t np, size_t m, double *rho) {
  size_t i = 0;
  for (size_t j = 0; j < m; j++) {
    double a = -1 + 2 * (double)j / (double)(m - 1);
    while (i + 1 < np && p[i + 1].a < a) i++;
    double v;
    if (a <= p[0].a) v = p[0].rho;
    else if (i + 1 >= np) v = p[np - 1].rho;
    else {
      double d = p[i + 1].a - p[i].a;
      v = d > 0 ? p[i].rho + (a - p[i].a) / d * (p[i + 1].rho - p[i].rho) : p[i + 1].rho;
    }
    rho[j] = fmax(v, 0);
  }
}

static int radial_fit(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state,
                      rtf_error *err) {
  size_t m = o->radial_angles;
  if (m < 3 || m > 100000)
    return rtf_error_set(err, RTF_EINVAL, "radial: %zu directions per height (3..100000)", m);
  /* Positions: the boundary's own heights when it has more than the
   * samples (refined in height), else the samples'. dk[k]: the samples'
   * height index at position k, SIZE_MAX where the samples have none. */
  size_t nh = s->nbheights ? s->nbheights : s->nheights;
  const double *P = s->nbheights ? s->bheights : s->heights;
  radial *g = radial_alloc(nh, m);
  size_t cap = s->n + s->nboundary + 1;
  apt *p = rtf_malloc_array(cap, sizeof *p);
  apt *f = rtf_malloc_array(cap, sizeof *f);
  apt *e = rtf_malloc_array(m, sizeof *e);
  size_t *dk = rtf_malloc_array(nh, sizeof *dk);
  if (!g || !p || !f || !e || !dk) {
    radial_free(g);
    rtf_free(p), rtf_free(f), rtf_free(e), rtf_free(dk);
    return rtf_error_set(err, RTF_ENOMEM, "radial: out of memory (%zu heights)", nh);
  }
  for (size_t k = 0, q = 0; k < nh; k++) {
    dk[k] = SIZE_MAX;
    if (!s->nbheights) dk[k] = k;
    else if (q < s->nheights && P[k] == s->heights[q]) dk[k] = q++;
  }
  const double win = 1.5 * 2.0 / (double)(m - 1);
  for (size_t k = 0; k < nh; k++) {
    g->pos[k] = P[k];
    double *rho = g->rho + k * m;
    /* Centre: the boundary's own, else the centroid of the passing samples. */
    double cy = s->bcentre_y ? s->bcentre_y[k] : NAN, sy = 0;
    size_t npass = 0, nb = 0, d = dk[k];
    for (size_t i = 0; d != SIZE_MAX && i < s->n; i++)
      if (s->height_index[i] == d && s->pass[i]) sy += s->py[i], npass++;
    for (size_t i = 0; i < s->nboundary; i++) nb += s->bheight_index[i] == k;
    if (!isfinite(cy) && nb) {
      double lo = INFINITY, hi = -INFINITY;
      for (size_t i = 0; i < s->nboundary; i++)
        if (s->bheight_index[i] == k) lo = fmin(lo, s->bpy[i]), hi = fmax(hi, s->bpy[i]);
      cy = 0.5 * (lo + hi);
    }
    if (!isfinite(cy) && npass) cy = sy / (double)npass;
    if (!isfinite(cy) || (!nb && !npass)) {
      /* nothing passes here: radius 0 (a centre only, so nothing passes) */
      g->cy[k] = k > 0 ? g->cy[k - 1] : P[k];
      for (size_t j = 0; j < m; j++) rho[j] = 0;
      continue;
    }
    g->cy[k] = cy;
    size_t np = 0;
    if (nb) {
      for (size_t i = 0; i < s->nboundary; i++)
        if (s->bheight_index[i] == k) {
          double dx = fabs(s->bpx[i]), dy = s->bpy[i] - cy;
          p[np++] = (apt){pseudo_angle(dx, dy), hypot(dx, dy)};
        }
    } else {
      /* Estimate: per direction, halfway from the farthest passing sample to
       * the nearest failing one beyond it (failed samples without positions:
       * the passing one itself). */
      size_t nf = 0, q = 0;
      for (size_t i = 0; i < s->n; i++) {
        if (s->height_index[i] != d) continue;
        int has = s->pass[i] || !s->fail_has_no_position;
        if (!has) continue;
        double dx = fabs(s->px[i]), dy = s->py[i] - cy;
        apt t = {pseudo_angle(dx, dy), hypot(dx, dy)};
        if (s->pass[i]) p[q++] = t;
        else f[nf++] = t;
      }
      size_t out = 0;
      for (size_t j = 0; j < m; j++) {
        double a = -1 + 2 * (double)j / (double)(m - 1), pmax = -1, fmin = INFINITY;
        for (size_t i = 0; i < q; i++)
          if (fabs(p[i].a - a) <= win && p[i].rho > pmax) pmax = p[i].rho;
        if (pmax < 0) pmax = 0; /* no passing sample in the bin: the centre stands for it */
        for (size_t i = 0; i < nf; i++)
          if (fabs(f[i].a - a) <= win && f[i].rho > pmax && f[i].rho < fmin) fmin = f[i].rho;
        e[out++] = (apt){a, isfinite(fmin) ? 0.5 * (pmax + fmin) : pmax};
      }
      memcpy(p, e, out * sizeof *e);
      np = out;
    }
    if (!np) {
      for (size_t j = 0; j < m; j++) rho[j] = 0;
      continue;
    }
    qsort(p, np, sizeof *p, apt_cmp);
    resample(p, np, m, rho);
  }
  rtf_free(p), rtf_free(f), rtf_free(e), rtf_free(dk);
  *state = g;
  return RTF_OK;
}

/* ---- parameters and JSON ---- */

static int radial_check(const radial *g, rtf_error *err) {
  if (g->n == 0) return rtf_error_set(err, RTF_EPARSE, "raypass.positions: empty");
  if (g->m < 2) return rtf_error_set(err, RTF_EPARSE, "raypass.angles: %zu must be at least 2", g->m);
  for (size_t k = 0; k < g->n; k++) {
    if (!isfinite(g->pos[k]) || g->pos[k] < 0 || (k && !(g->pos[k] > g->pos[k - 1])))
      return rtf_error_set(err, RTF_EPARSE, "raypass.positions[%zu]: %g must be >= 0 and increasing", k, g->pos[k]);
    if (!isfinite(g->cy[k])) return rtf_error_set(err, RTF_EPARSE, "raypass.centersY[%zu]: not finite", k);
  }
  for (size_t i = 0; i < g->n * g->m; i++)
    if (!isfinite(g->rho[i]) || g->rho[i] < 0)
      return rtf_error_set(err, RTF_EPARSE, "raypass.radii[%zu]: %g must be finite and >= 0", i, g->rho[i]);
  return RTF_OK;
}

static int radial_from_json(const json_t *obj, void **state, rtf_error *err) {
  double *pos = NULL, *cy = NULL, *rho = NULL;
  size_t n = 0, nc = 0, nr = 0;
  json_t *ja = json_object_get(obj, "angles");
  if (!ja || !json_is_integer(ja) || json_integer_value(ja) < 2 || json_integer_value(ja) > 100000)
    return rtf_error_set(err, RTF_EPARSE, "raypass.angles: missing or not an integer in 2..100000");
  size_t m = (size_t)json_integer_value(ja);
  int st = rp_json_doubles(obj, "positions", &pos, &n, err);
  if (!st) st = rp_json_doubles(obj, "centersY", &cy, &nc, err);
  if (!st) st = rp_json_doubles(obj, "radii", &rho, &nr, err);
  radial *g = NULL;
  if (!st && (nc != n || n == 0 || nr / m != n || nr % m))
    st = rtf_error_set(err, RTF_EPARSE, "raypass.radii: %zu positions, %zu centersY and %zu radii (%zu per height)", n, nc,
                       nr, m);
  if (!st && !(g = radial_alloc(n, m))) st = rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  if (!st) {
    memcpy(g->pos, pos, n * sizeof *pos);
    memcpy(g->cy, cy, n * sizeof *cy);
    memcpy(g->rho, rho, n * m * sizeof *rho);
    st = radial_check(g, err);
  }
  rtf_free(pos), rtf_free(cy), rtf_free(rho);
  if (st) {
    radial_free(g);
    return st;
  }
  *state = g;
  return RTF_OK;
}

static int radial_to_json(const void *p, json_t *obj, rtf_error *err) {
  const radial *g = p;
  if (json_object_set_new(obj, "angles", json_integer((json_int_t)g->m)))
    return rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  int st = rp_json_set_doubles(obj, "positions", g->pos, g->n, err);
  if (!st) st = rp_json_set_doubles(obj, "centersY", g->cy, g->n, err);
  if (!st) st = rp_json_set_doubles(obj, "radii", g->rho, g->n * g->m, err);
  return st;
}

const rtf_raypass_method rtf_raypass_radial = {
    .name = "radial",
    .fit = radial_fit,
    .from_json = radial_from_json,
    .to_json = radial_to_json,
    .classify = radial_classify,
    .classify_batch = NULL,
    .bounds = radial_bounds,
    .nparams = radial_nparams,
    .size_bytes = radial_size,
    .max_height = radial_max_height,
    .height_status = NULL,
    .free = radial_free,
};
