/* relillum.c: relative illumination by a deterministic grid: for each film
 * point, rays toward the rows of a square grid over a sampling disc on a
 * plane parallel to the film, the passing part of each row integrated with
 * its edges located by bisection (integrate, below); the weight is
 * cos⁴θ / D² per unit area. The grid is the same for every height, so
 * curves are repeatable to the bit and independent of thread count. */
#include <math.h>
#include <string.h>

#include "relillum.h"

void rtf_relillum_options_default(rtf_relillum_options *opt) {
  opt->grid = 256;
  opt->margin = 1.15;
  opt->normalise = 1;
}

/* One film point: which sampling rays pass is decided by `pass`. */
typedef int (*pass_fn)(const void *ctx, const rtf_ray *ray);

/* Halvings of a cell to which an edge between two disagreeing probes is
 * located: 1/1024 of a cell, far below what the rows themselves resolve. */
#define EDGE_BISECTIONS 10

typedef struct probe {
  pass_fn pass;
  const void *ctx;
  double h, film_z, D, y;
} probe;

/* Does the ray from the film point toward (x, y) on the sampling plane pass? */
static int probe_pass(const probe *p, double x) {
  double v[3] = {x, p->y - p->h, p->D}, len = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  rtf_ray ray = {{0, p->h, p->film_z}, {v[0] / len, v[1] / len, v[2] / len}};
  return p->pass(p->ctx, &ray);
}

/* The weight cos^4 of the ray toward (x, y), per unit area of the plane
 * (times D^2, applied once at the end). */
static inline double weight(const probe *p, double x) {
  double dy = p->y - p->h, l2 = x * x + dy * dy + p->D * p->D, c2 = p->D * p->D / l2;
  return c2 * c2;
}

/* Integral of the weight over [a, b] within one cell: its midpoint rule. */
static inline double piece(const probe *p, double a, double b) {
  return b > a ? (b - a) * weight(p, 0.5 * (a + b)) : 0;
}

/* The weight integrated along the passing part of the row at p->y, over
 * the cells [i0, i1] (centres x0 + i cell) that lie in the sampling disc:
 * probes at the cell centres, and where two neighbours disagree the edge
 * between them bisected to 2^-EDGE_BISECTIONS of a cell; between
 * neighbouring probes all of the gap when both pass, the passing side of the
 * edge when they differ; each end probe's outer half cell as it says. */
static double row_sum(probe *p, double cx, double cy, double radius, double cell, size_t grid) {
  double dy = p->y - cy;
  if (dy * dy >= radius * radius) return 0;
  double half = sqrt(radius * radius - dy * dy);
  double f0 = ceil((cx - half - (cx - radius)) / cell - 0.5);
  double f1 = floor((cx + half - (cx - radius)) / cell - 0.5);
  if (f0 < 0) f0 = 0;
  if (f1 > (double)grid - 1) f1 = (double)grid - 1;
  if (f1 < f0) return 0;
  size_t i0 = (size_t)f0, i1 = (size_t)f1;
  double sum = 0, x = cx - radius + ((double)i0 + 0.5) * cell;
  int pa = probe_pass(p, x);
  if (pa) sum += piece(p, x - 0.5 * cell, x);
  for (size_t ix = i0; ix < i1; ix++, x += cell) {
    int pb = probe_pass(p, x + cell);
    if (pa && pb) sum += piece(p, x, x + cell);
    else if (pa != pb) {
      double lo = x, hi = x + cell; /* pa's status at lo, pb's at hi */
      for (int it = 0; it < EDGE_BISECTIONS; it++) {
        double mid = 0.5 * (lo + hi);
        if (probe_pass(p, mid) == pa) lo = mid;
        else hi = mid;
      }
      double e = 0.5 * (lo + hi);
      sum += pa ? piece(p, x, e) : piece(p, e, x + cell);
    }
    pa = pb;
  }
  if (pa) sum += piece(p, x, x + 0.5 * cell);
  return sum;
}

/* Sub-rows across the band of a row next to a region's top or bottom. */
#define TIP_ROWS 8

/* One film point at height h: the weighted area of the passing part of the
 * sampling disc, row by row (constant y through the centres of a row of
 * grid cells, row_sum). Counting whole cells makes every edge a row crosses
 * cost up to half a cell of area at random; located edges leave the weight's
 * curvature across a cell and the rows' own midpoint rule in y, which is
 * poor only where rows graze the region (its top and bottom, where the
 * chord grows as a square root). There, a row that passes next to one that
 * does not (and that one) is integrated again over its band on TIP_ROWS
 * sub-rows. The estimate then converges as the cell's square where the
 * region's edges cross the rows (measured in tests/test_relillum.c) instead
 * of linearly. Deterministic: the same probes for every height and thread
 * count; a region that falls between all rows is missed, as before. */
static double integrate(pass_fn pass, const void *ctx, double h, double film_z, double plane_z,
                        double cx, double cy, double radius, size_t grid) {
  double D = plane_z - film_z, cell = 2 * radius / (double)grid;
  double total = 0;
  probe p = {pass, ctx, h, film_z, D, 0};
  /* Rolling over rows: sums of rows iy - 1 (prev), iy (cur) and iy + 1. */
  double prev = 0, cur = 0;
  int have_prev = 0;
  for (size_t iy = 0; iy <= grid; iy++) {
    double next = 0;
    if (iy < grid) {
      p.y = cy - radius + ((double)iy + 0.5) * cell;
      next = row_sum(&p, cx, cy, radius, cell, grid);
    }
    if (iy > 0) {
      /* finish row iy - 1 */
      size_t r = iy - 1;
      int tip = (cur > 0) != (next > 0 && iy < grid) || (have_prev && (cur > 0) != (prev > 0));
      if (tip) {
        double band = 0, y0 = cy - radius + (double)r * cell;
        for (int k = 0; k < TIP_ROWS; k++) {
          p.y = y0 + ((double)k + 0.5) * cell / TIP_ROWS;
          band += row_sum(&p, cx, cy, radius, cell, grid);
        }
        total += band / TIP_ROWS;
      } else
        total += cur;
      prev = cur;
      have_prev = 1;
    }
    cur = next;
  }
  return total * cell / (D * D);
}

static int normalise(size_t n, double *ri, int on, rtf_error *err) {
  double mx = 0;
  for (size_t i = 0; i < n; i++)
    if (ri[i] > mx) mx = ri[i];
  if (!(mx > 0)) return rtf_error_set(err, RTF_ERANGE, "relillum: no ray passes at any height");
  if (on)
    for (size_t i = 0; i < n; i++) ri[i] /= mx;
  return RTF_OK;
}

static int check(size_t n, const double *heights, const rtf_relillum_options *o, rtf_error *err) {
  if (n == 0 || !heights) return rtf_error_set(err, RTF_EINVAL, "relillum: no heights");
  if (o->grid < 2 || o->grid > 100000 || !(o->margin >= 1))
    return rtf_error_set(err, RTF_EINVAL, "relillum: grid %zu (2 .. 100000), margin %g (>= 1)",
                         o->grid, o->margin);
  for (size_t i = 0; i < n; i++)
    if (!isfinite(heights[i]))
      return rtf_error_set(err, RTF_EINVAL, "relillum: height %zu is not finite", i);
  return RTF_OK;
}

typedef struct mapper_ctx {
  const rtf_mapper *m;
} mapper_ctx;

static int mapper_pass(const void *ctx, const rtf_ray *ray) {
  const rtf_mapper *m = ((const mapper_ctx *)ctx)->m;
  rtf_ray out;
  return m->map(m->ctx, ray, &out);
}

int rtf_relillum_mapper(const rtf_mapper *m, double film_distance, size_t n,
                        const double *heights, const rtf_relillum_options *opt, double *ri,
                        rtf_error *err) {
  rtf_relillum_options def;
  if (!opt) {
    rtf_relillum_options_default(&def);
    opt = &def;
  }
  int st = check(n, heights, opt, err);
  if (st) return st;
  double film_z = -film_distance;
  if (!isfinite(film_distance) || !(film_z < m->input_z) || !(m->aperture_z > film_z) ||
      !(m->aperture_radius > 0))
    return rtf_error_set(err, RTF_EINVAL,
                         "relillum: film at z = %g must lie behind the input (z = %g) and the "
                         "aperture disc (z = %g, radius %g)",
                         film_z, m->input_z, m->aperture_z, m->aperture_radius);
  mapper_ctx c = {m};
  double radius = m->aperture_radius * opt->margin;
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic)
#endif
  for (size_t i = 0; i < n; i++)
    ri[i] = integrate(mapper_pass, &c, heights[i], film_z, m->aperture_z, 0, 0, radius, opt->grid);
  return normalise(n, ri, opt->normalise, err);
}

typedef struct raypass_ctx {
  const rtf_raypass *rp;
  double input_z;
} raypass_ctx;

static int raypass_pass(const void *ctx, const rtf_ray *ray) {
  const raypass_ctx *c = ctx;
  double t = (c->input_z - ray->o[2]) / ray->d[2];
  rtf_ray at = {{ray->o[0] + t * ray->d[0], ray->o[1] + t * ray->d[1], c->input_z},
                {ray->d[0], ray->d[1], ray->d[2]}};
  return rtf_raypass_pass_ray(c->rp, &at);
}

int rtf_relillum_raypass(const rtf_raypass *rp, const rtf_relillum_geometry *g, size_t n,
                         const double *heights, const rtf_relillum_options *opt, double *ri,
                         rtf_error *err) {
  rtf_relillum_options def;
  if (!opt) {
    rtf_relillum_options_default(&def);
    opt = &def;
  }
  int st = check(n, heights, opt, err);
  if (st) return st;
  double film_z = -g->film_distance;
  if (!isfinite(film_z) || !(film_z < g->input_z))
    return rtf_error_set(err, RTF_EINVAL, "relillum: film at z = %g must lie behind the input "
                                          "plane at z = %g", film_z, g->input_z);
  double rmax = g->max_input_height > 0 ? g->max_input_height : rtf_raypass_max_height(rp);
  if (!isfinite(rmax) || !(rmax >= 0))
    return rtf_error_set(err, RTF_EINVAL,
                         "relillum: the ray-pass function has no bounded domain: give "
                         "max_input_height");
  /* The sampling disc: around the origin, through the farthest corner of any
   * pass region's box over the fitted heights (regions move with r: scan). */
  double radius = 0;
  for (int j = 0; j <= 256; j++) {
    double box[4];
    if (!rtf_raypass_bounds(rp, rmax * j / 256.0, box)) continue;
    for (int a = 0; a < 2; a++)
      for (int b = 2; b < 4; b++) radius = fmax(radius, hypot(box[a], box[b]));
  }
  if (!(radius > 0)) return rtf_error_set(err, RTF_ERANGE, "relillum: nothing passes anywhere");
  radius *= opt->margin;
  raypass_ctx c = {rp, g->input_z};
  double plane_z = g->input_z + rtf_raypass_plane_distance(rp);
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic)
#endif
  for (size_t i = 0; i < n; i++)
    ri[i] = integrate(raypass_pass, &c, heights[i], film_z, plane_z, 0, 0, radius, opt->grid);
  return normalise(n, ri, opt->normalise, err);
}

double rtf_relillum_rmse(size_t n, const double *h, const double *v, size_t nr,
                         const double *rh, const double *rv) {
  double s = 0;
  for (size_t j = 0; j < nr; j++) {
    double x = rh[j], y;
    if (x <= h[0]) y = v[0];
    else if (x > h[n - 1]) y = 0;
    else {
      size_t k = 1;
      while (k < n - 1 && h[k] < x) k++;
      double t = (x - h[k - 1]) / (h[k] - h[k - 1]);
      y = v[k - 1] + t * (v[k] - v[k - 1]);
    }
    s += (y - rv[j]) * (y - rv[j]);
  }
  return sqrt(s / (double)nr);
}
