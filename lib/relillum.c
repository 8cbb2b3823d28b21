/* relillum.c: relative illumination by a deterministic grid: for each film
 * point, rays toward the centres of a square grid's cells inside a sampling
 * disc on a plane parallel to the film; passing rays add cos⁴θ dA / D². The
 * grid is the same for every height, so curves are repeatable to the bit and
 * independent of thread count. Rays go to the lens in blocks (mapper_impl.h),
 * batched where the mapper has a batched form, and are summed in grid order. */
#include <math.h>
#include <string.h>

#include "mapper_impl.h"
#include "relillum.h"

void rtf_relillum_options_default(rtf_relillum_options *opt) {
  opt->grid = RTF_RELILLUM_GRID;
  opt->margin = 1.15;
  opt->normalise = 1;
}

/* One film point: which of the queued sampling rays pass is decided by
 * `pass`, a block at a time (b->pass), rays summed in grid order. */
typedef void (*pass_fn)(const void *ctx, rtf_mapblock *b);

static double integrate(pass_fn pass, const void *ctx, rtf_mapblock *b, double h, double film_z,
                        double plane_z, double cx, double cy, double radius, size_t grid) {
  double D = plane_z - film_z, cell = 2 * radius / (double)grid;
  double sum = 0;
  b->n = 0;
  for (size_t iy = 0; iy < grid; iy++) {
    double y = cy - radius + (iy + 0.5) * cell;
    for (size_t ix = 0; ix < grid; ix++) {
      double x = cx - radius + (ix + 0.5) * cell;
      if ((x - cx) * (x - cx) + (y - cy) * (y - cy) <= radius * radius) {
        double v[3] = {x, y - h, D}, len = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        double o[3] = {0, h, film_z}, d[3] = {v[0] / len, v[1] / len, v[2] / len};
        b->aux[rtf_mapblock_push(b, o, d)] = D / len;
      }
      if (b->n < RTF_MAPPER_BATCH && !(iy == grid - 1 && ix == grid - 1)) continue;
      pass(ctx, b);
      for (size_t j = 0; j < b->n; j++) {
        if (!b->pass[j]) continue;
        double c = b->aux[j];
        sum += c * c * c * c;
      }
      b->n = 0;
    }
  }
  return sum * cell * cell / (D * D);
}

/* ri[i] = integrate(...) at heights[i], OpenMP across heights, a block per
 * thread. Errors: RTF_ENOMEM. */
static int integrate_heights(const rtf_mapper *m, pass_fn pass, const void *ctx, size_t n,
                             const double *heights, double film_z, double plane_z, double radius,
                             size_t grid, double *ri, rtf_error *err) {
  int nomem = 0;
#ifdef _OPENMP
#pragma omp parallel
#endif
  {
    rtf_mapblock b;
    int ok = rtf_mapblock_init(&b, m, NULL) == RTF_OK;
    if (!ok) {
#ifdef _OPENMP
#pragma omp atomic write
#endif
      nomem = 1;
    }
#ifdef _OPENMP
#pragma omp for schedule(dynamic)
#endif
    for (size_t i = 0; i < n; i++)
      ri[i] = ok ? integrate(pass, ctx, &b, heights[i], film_z, plane_z, 0, 0, radius, grid) : NAN;
    rtf_mapblock_free(&b);
  }
  return nomem ? rtf_error_set(err, RTF_ENOMEM, "relillum: out of memory for a block of rays") : RTF_OK;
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

static void mapper_pass(const void *ctx, rtf_mapblock *b) {
  (void)ctx;
  rtf_mapblock_run(b); /* b's own mapper, batched where it can be */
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
  double radius = m->aperture_radius * opt->margin;
  st = integrate_heights(m, mapper_pass, NULL, n, heights, film_z, m->aperture_z, radius, opt->grid, ri, err);
  return st ? st : normalise(n, ri, opt->normalise, err);
}

typedef struct raypass_ctx {
  const rtf_raypass *rp;
  double input_z;
} raypass_ctx;

static void raypass_pass(const void *ctx, rtf_mapblock *b) {
  const raypass_ctx *c = ctx;
  const rtf_raybatch *r = &b->in;
  for (size_t j = 0; j < b->n; j++) {
    double t = (c->input_z - r->oz[j]) / r->dz[j];
    rtf_ray at = {{r->ox[j] + t * r->dx[j], r->oy[j] + t * r->dy[j], c->input_z}, {r->dx[j], r->dy[j], r->dz[j]}};
    b->pass[j] = rtf_raypass_pass_ray(c->rp, &at) != 0;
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
  st = integrate_heights(NULL, raypass_pass, &c, n, heights, film_z, plane_z, radius, opt->grid, ri, err);
  return st ? st : normalise(n, ri, opt->normalise, err);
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
