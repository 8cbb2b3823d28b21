/* relillum.c: relative illumination by a deterministic grid: for each film
 * point, rays toward the centres of a square grid's cells inside a sampling
 * disc on a plane parallel to the film; passing rays add cos⁴θ dA / D². The
 * grid is the same for every height, so curves are repeatable to the bit and
 * independent of thread count. */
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

static double integrate(pass_fn pass, const void *ctx, double h, double film_z, double plane_z,
                        double cx, double cy, double radius, size_t grid) {
  double D = plane_z - film_z, cell = 2 * radius / (double)grid;
  double sum = 0;
  for (size_t iy = 0; iy < grid; iy++) {
    double y = cy - radius + (iy + 0.5) * cell;
    for (size_t ix = 0; ix < grid; ix++) {
      double x = cx - radius + (ix + 0.5) * cell;
      if ((x - cx) * (x - cx) + (y - cy) * (y - cy) > radius * radius) continue;
      double v[3] = {x, y - h, D}, len = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
      rtf_ray ray = {{0, h, film_z}, {v[0] / len, v[1] / len, v[2] / len}};
      if (!pass(ctx, &ray)) continue;
      double c = D / len;
      sum += c * c * c * c;
    }
  }
  return sum * cell * cell / (D * D);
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
