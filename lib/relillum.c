/* relillum.c: relative illumination by a deterministic grid: for each film
 * point, rays toward the rows of a square grid over a sampling disc on a
 * plane parallel to the film, the passing part of each row integrated with
 * its edges located by bisection (integrate, below); the weight is
 * cos⁴θ / D² per unit area. The grid is the same for every height, so
 * curves are repeatable to the bit and independent of thread count. Rays go
 * to the lens a row at a time (mapper_impl.h), batched where the mapper has
 * a batched form. */
#include <math.h>
#include <string.h>

#include "relillum.h"

#include <stdint.h>

#include "alloc.h"
#include "mapper_impl.h"
#include "probe_impl.h"

void rtf_relillum_options_default(rtf_relillum_options *opt) {
  opt->grid = RTF_RELILLUM_GRID;
  opt->margin = 1.15;
  opt->normalise = 1;
}

/* Which of n rays from the film point (0, h, film_z) toward (x[i], y, film_z +
 * D) pass: ok[i] = 1 or 0. Rays of one call share y, and a prober answers
 * each ray as it would alone, so asking for a whole row at once (below) gives
 * the answers of asking ray by ray. */
typedef struct prober prober;
struct prober {
  void (*pass)(prober *pr, size_t n, const double *x, uint8_t *ok);
  double h, film_z, D, y;
  const void *ctx;   /* the raypass function's context (raypass_ctx) */
  rtf_mapblock *blk; /* or the block of rays mapped through a mapper */
};

/* The unit direction from the film point toward (x, p->y) on the plane. */
static inline void probe_dir(const prober *p, double x, double d[3]) {
  double v[3] = {x, p->y - p->h, p->D}, len = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  d[0] = v[0] / len, d[1] = v[1] / len, d[2] = v[2] / len;
}

/* Halvings of a cell to which an edge between two disagreeing probes is
 * located: 1/1024 of a cell, far below what the rows themselves resolve. */
#define EDGE_BISECTIONS 10

/* The weight cos^4 of the ray toward (x, y), per unit area of the plane
 * (times D^2, applied once at the end). */
static inline double weight(const prober *p, double x) {
  double dy = p->y - p->h, l2 = x * x + dy * dy + p->D * p->D, c2 = p->D * p->D / l2;
  return c2 * c2;
}

/* Integral of the weight over [a, b] within one cell: its midpoint rule. */
static inline double piece(const prober *p, double a, double b) {
  return b > a ? (b - a) * weight(p, 0.5 * (a + b)) : 0;
}

/* Room for one row's probes and edges (cap: the most probes a row asks). */
typedef struct row_scratch {
  size_t cap;
  double *x, *lo, *hi, *mid;
  uint8_t *ok, *okm;
  size_t *at; /* the cell gap each edge lies in */
} row_scratch;

static int scratch_init(row_scratch *s, size_t cap) {
  memset(s, 0, sizeof *s);
  s->cap = cap;
  s->x = rtf_malloc_array(4 * cap, sizeof(double));
  s->ok = rtf_malloc_array(2 * cap, 1);
  s->at = rtf_malloc_array(cap, sizeof(size_t));
  if (!s->x || !s->ok || !s->at) return RTF_ENOMEM;
  s->lo = s->x + cap, s->hi = s->lo + cap, s->mid = s->hi + cap, s->okm = s->ok + cap;
  return RTF_OK;
}

static void scratch_free(row_scratch *s) {
  rtf_free(s->x), rtf_free(s->ok), rtf_free(s->at);
}

/* The weight integrated along the passing part of the row at p->y across
 * nx cells of width cell from x0: probes at the cell centres, and where two
 * neighbours disagree the edge between them bisected to 2^-EDGE_BISECTIONS
 * of a cell; between neighbouring probes all of the gap when both pass, the
 * passing side of the edge when they differ; each end probe's outer half
 * cell as it says. The centres are asked as one row, then every edge's
 * bisection step as one row, so a batched mapper sees a few long calls; the
 * probes and the order of the sum are those of going along the row. */
static double row_sum(prober *p, row_scratch *s, double x0, size_t nx, double cell) {
  double x = x0 + 0.5 * cell;
  for (size_t ix = 0; ix < nx; ix++, x += cell) s->x[ix] = x;
  p->pass(p, nx, s->x, s->ok);
  size_t ne = 0;
  for (size_t ix = 0; ix + 1 < nx; ix++)
    if (s->ok[ix] != s->ok[ix + 1]) {
      s->at[ne] = ix, s->lo[ne] = s->x[ix], s->hi[ne] = s->x[ix] + cell;
      ne++;
    }
  for (int it = 0; it < EDGE_BISECTIONS && ne; it++) {
    for (size_t e = 0; e < ne; e++) s->mid[e] = 0.5 * (s->lo[e] + s->hi[e]);
    p->pass(p, ne, s->mid, s->okm);
    for (size_t e = 0; e < ne; e++) { /* lo keeps the left probe's status */
      if (s->okm[e] == s->ok[s->at[e]]) s->lo[e] = s->mid[e];
      else s->hi[e] = s->mid[e];
    }
  }
  double sum = 0;
  x = s->x[0];
  if (s->ok[0]) sum += piece(p, x - 0.5 * cell, x);
  for (size_t ix = 0, e = 0; ix + 1 < nx; ix++) {
    x = s->x[ix];
    int pa = s->ok[ix], pb = s->ok[ix + 1];
    if (pa && pb) sum += piece(p, x, x + cell);
    else if (pa != pb) {
      double edge = 0.5 * (s->lo[e] + s->hi[e]);
      e++;
      sum += pa ? piece(p, x, edge) : piece(p, edge, x + cell);
    }
  }
  if (s->ok[nx - 1]) sum += piece(p, s->x[nx - 1], s->x[nx - 1] + 0.5 * cell);
  return sum;
}

/* Sub-rows across the band of a row next to a region's top or bottom. */
#define TIP_ROWS 8

/* One film point at p->h: *out, the weighted area of what passes, in two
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
 * between those too is missed. Errors: RTF_ENOMEM. */
static int integrate(prober *p, double cx, double cy, double radius, size_t grid, double *out) {
  double cell = 2 * radius / (double)grid;
  double bx0 = INFINITY, bx1 = -INFINITY, by0 = INFINITY, by1 = -INFINITY;
  row_scratch s;
  *out = 0;
  /* a row of the finer first-step grid, or of the box (at most grid + 1
   * cells across, by the rounding of its cell below) */
  if (scratch_init(&s, 4 * grid + 2)) {
    scratch_free(&s);
    return RTF_ENOMEM;
  }
  /* Nothing found: once more with cells a quarter the size, for a pupil
   * smaller than a cell (the last heights of a wide field). */
  for (int pass_no = 0; pass_no < 2 && !(bx0 <= bx1); pass_no++) {
    size_t g1 = pass_no ? 4 * grid : grid;
    double c1 = 2 * radius / (double)g1;
    for (size_t iy = 0; iy < g1; iy++) {
      double y = cy - radius + ((double)iy + 0.5) * c1, dy = y - cy;
      if (dy * dy >= radius * radius) continue;
      double half = sqrt(radius * radius - dy * dy);
      size_t k = 0;
      for (size_t ix = 0; ix < g1; ix++) {
        double x = cx - radius + ((double)ix + 0.5) * c1;
        if ((x - cx) * (x - cx) <= half * half) s.x[k++] = x;
      }
      if (!k) continue;
      p->y = y;
      p->pass(p, k, s.x, s.ok);
      for (size_t i = 0; i < k; i++)
        if (s.ok[i]) bx0 = fmin(bx0, s.x[i]), bx1 = fmax(bx1, s.x[i]), by0 = fmin(by0, y), by1 = fmax(by1, y);
    }
    cell = c1;
  }
  if (!(bx0 <= bx1)) {
    scratch_free(&s);
    return RTF_OK;
  }
  /* two cells: what passes reaches at most a cell beyond the outermost
   * passing probe, and the box's first and last probes (half a cell of the
   * finer grid in) must lie outside it */
  bx0 -= 2 * cell, bx1 += 2 * cell, by0 -= 2 * cell, by1 += 2 * cell;
  double c2 = fmax(bx1 - bx0, by1 - by0) / (double)grid;
  size_t nx = (size_t)ceil((bx1 - bx0) / c2 - 1e-9), ny = (size_t)ceil((by1 - by0) / c2 - 1e-9);
  if (nx < 1) nx = 1;
  if (ny < 1) ny = 1;
  if (nx > s.cap) nx = s.cap; /* never: nx <= grid + 1 */
  double total = 0;
  /* Rolling over rows: sums of rows iy - 1 (prev), iy (cur) and iy + 1. */
  double prev = 0, cur = 0;
  for (size_t iy = 0; iy <= ny; iy++) {
    double next = 0;
    if (iy < ny) {
      p->y = by0 + ((double)iy + 0.5) * c2;
      next = row_sum(p, &s, bx0, nx, c2);
    }
    if (iy > 0) {
      /* finish row iy - 1 */
      size_t r = iy - 1;
      int tip = (cur > 0) != (next > 0) || (cur > 0) != (prev > 0);
      if (tip) {
        double band = 0, y0 = by0 + (double)r * c2;
        for (int k = 0; k < TIP_ROWS; k++) {
          p->y = y0 + ((double)k + 0.5) * c2 / TIP_ROWS;
          band += row_sum(p, &s, bx0, nx, c2);
        }
        total += band / TIP_ROWS;
      } else
        total += cur;
      prev = cur;
    }
    cur = next;
  }
  scratch_free(&s);
  *out = total * c2 / (p->D * p->D);
  return RTF_OK;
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

/* A row through the mapper, RTF_MAPPER_BATCH rays at a time. */
static void mapper_pass(prober *p, size_t n, const double *x, uint8_t *ok) {
  rtf_mapblock *b = p->blk;
  double o[3] = {0, p->h, p->film_z}, d[3];
  for (size_t i0 = 0; i0 < n; i0 += RTF_MAPPER_BATCH) {
    size_t m = n - i0 < RTF_MAPPER_BATCH ? n - i0 : RTF_MAPPER_BATCH;
    b->n = 0;
    for (size_t i = 0; i < m; i++) {
      probe_dir(p, x[i0 + i], d);
      rtf_mapblock_push(b, o, d);
    }
    rtf_mapblock_run(b);
    for (size_t i = 0; i < m; i++) ok[i0 + i] = b->pass[i] != 0;
  }
}

/* One film height of rtf_relillum_mapper, through the calling thread's block
 * of rays (rtf_mapblock_for). */
typedef struct ri_job {
  const rtf_mapper *m;
  const double *heights;
  double film_z, radius;
  size_t grid;
  double *ri;
  int failed; /* an integration ran out of memory */
} ri_job;

static void ri_item(void *ctx, rtf_mapblock *b, size_t i) {
  ri_job *j = ctx;
  prober p = {mapper_pass, j->heights[i], j->film_z, j->m->aperture_z - j->film_z, 0, NULL, b};
  if (integrate(&p, 0, 0, j->radius, j->grid, &j->ri[i]) != RTF_OK) {
#ifdef _OPENMP
#pragma omp atomic write
#endif
    j->failed = 1;
  }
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
  ri_job job = {m, heights, film_z, m->aperture_radius * opt->margin, opt->grid, ri, 0};
  for (size_t i = 0; i < n; i++) ri[i] = 0;
  const int failed = rtf_mapblock_for(m, n, ri_item, &job, NULL) != RTF_OK || job.failed;
  if (failed) return rtf_error_set(err, RTF_ENOMEM, "relillum: out of memory");
  return normalise(n, ri, opt->normalise, err);
}

typedef struct raypass_ctx {
  const rtf_raypass *rp;
  double input_z;
} raypass_ctx;

/* A row through the ray-pass function alone, ray by ray (a query is cheap). */
static void raypass_pass(prober *p, size_t n, const double *x, uint8_t *ok) {
  const raypass_ctx *c = p->ctx;
  for (size_t i = 0; i < n; i++) {
    double d[3];
    probe_dir(p, x[i], d);
    double t = (c->input_z - p->film_z) / d[2];
    rtf_ray at = {{t * d[0], p->h + t * d[1], c->input_z}, {d[0], d[1], d[2]}};
    ok[i] = rtf_raypass_pass_ray(c->rp, &at) != 0;
  }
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
  int failed = 0;
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic) reduction(| : failed)
#endif
  for (size_t i = 0; i < n; i++) {
    prober p = {raypass_pass, heights[i], film_z, plane_z - film_z, 0, &c, NULL};
    failed |= integrate(&p, 0, 0, radius, opt->grid, &ri[i]) != RTF_OK;
  }
  if (failed) return rtf_error_set(err, RTF_ENOMEM, "relillum: out of memory");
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
