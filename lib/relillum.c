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
  opt->grid = RTF_RELILLUM_GRID;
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

/* The weight integrated along the passing part of the row at p->y across
 * nx cells of width cell from x0: probes at the cell centres, and where two
 * neighbours disagree the edge between them bisected to 2^-EDGE_BISECTIONS
 * of a cell; between neighbouring probes all of the gap when both pass, the
 * passing side of the edge when they differ; each end probe's outer half
 * cell as it says. */
static double row_sum(probe *p, double x0, size_t nx, double cell) {
  double sum = 0, x = x0 + 0.5 * cell;
  int pa = probe_pass(p, x);
  if (pa) sum += piece(p, x - 0.5 * cell, x);
  for (size_t ix = 0; ix + 1 < nx; ix++, x += cell) {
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

/* One film point at height h: the weighted area of what passes, in two
 * steps. First the grid's cell centres inside the sampling disc are probed
 * for the box that holds every passing probe (widened by two cells each
 * way: what passes beyond the outermost passing probe lies within a cell of
 * it, and the finer grid's outer probes must fall outside).
 * Then that box is integrated on a grid of as many cells across its longer
 * side as the disc had, row by row (constant y through the centres of a row
 * of cells, row_sum): a small pass region (the field's edge, a wide-angle
 * lens's pupil seen from far off axis) gets the grid's resolution rather
 * than a few of the disc's cells. Counting whole cells would make every edge
 * a row crosses cost up to half a cell of area at random; located edges
 * leave the weight's curvature across a cell and the rows' own midpoint rule
 * in y, which is poor only where rows graze the region (its top and bottom,
 * where the chord grows as a square root). There, a row that passes next to
 * one that does not (and that one) is integrated again over its band on
 * TIP_ROWS sub-rows. The estimate then converges about as the cell's square
 * (measured in tests/test_relillum.c) instead of linearly. Deterministic:
 * the same probes for every thread count. When no probe of the first step
 * passes, it is repeated with cells a quarter the size; a region that falls
 * between those too is missed. */
static double integrate(pass_fn pass, const void *ctx, double h, double film_z, double plane_z,
                        double cx, double cy, double radius, size_t grid) {
  double D = plane_z - film_z, cell = 2 * radius / (double)grid;
  probe p = {pass, ctx, h, film_z, D, 0};
  double bx0 = INFINITY, bx1 = -INFINITY, by0 = INFINITY, by1 = -INFINITY;
  /* Nothing found: once more with cells a quarter the size, for a pupil
   * smaller than a cell (the last heights of a wide field). */
  for (int pass_no = 0; pass_no < 2 && !(bx0 <= bx1); pass_no++) {
    size_t g1 = pass_no ? 4 * grid : grid;
    double c1 = 2 * radius / (double)g1;
    for (size_t iy = 0; iy < g1; iy++) {
      double y = cy - radius + ((double)iy + 0.5) * c1, dy = y - cy;
      if (dy * dy >= radius * radius) continue;
      double half = sqrt(radius * radius - dy * dy);
      p.y = y;
      for (size_t ix = 0; ix < g1; ix++) {
        double x = cx - radius + ((double)ix + 0.5) * c1;
        if ((x - cx) * (x - cx) > half * half) continue;
        if (!probe_pass(&p, x)) continue;
        bx0 = fmin(bx0, x), bx1 = fmax(bx1, x), by0 = fmin(by0, y), by1 = fmax(by1, y);
      }
    }
    cell = c1;
  }
  if (!(bx0 <= bx1)) return 0;
  /* two cells: what passes reaches at most a cell beyond the outermost
   * passing probe, and the box's first and last probes (half a cell of the
   * finer grid in) must lie outside it */
  bx0 -= 2 * cell, bx1 += 2 * cell, by0 -= 2 * cell, by1 += 2 * cell;
  double c2 = fmax(bx1 - bx0, by1 - by0) / (double)grid;
  size_t nx = (size_t)ceil((bx1 - bx0) / c2 - 1e-9), ny = (size_t)ceil((by1 - by0) / c2 - 1e-9);
  if (nx < 1) nx = 1;
  if (ny < 1) ny = 1;
  double total = 0;
  /* Rolling over rows: sums of rows iy - 1 (prev), iy (cur) and iy + 1. */
  double prev = 0, cur = 0;
  for (size_t iy = 0; iy <= ny; iy++) {
    double next = 0;
    if (iy < ny) {
      p.y = by0 + ((double)iy + 0.5) * c2;
      next = row_sum(&p, bx0, nx, c2);
    }
    if (iy > 0) {
      /* finish row iy - 1 */
      size_t r = iy - 1;
      int tip = (cur > 0) != (next > 0) || (cur > 0) != (prev > 0);
      if (tip) {
        double band = 0, y0 = by0 + (double)r * c2;
        for (int k = 0; k < TIP_ROWS; k++) {
          p.y = y0 + ((double)k + 0.5) * c2 / TIP_ROWS;
          band += row_sum(&p, bx0, nx, c2);
        }
        total += band / TIP_ROWS;
      } else
        total += cur;
      prev = cur;
    }
    cur = next;
  }
  return total * c2 / (D * D);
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
