/* esf.c: edge-spread function by ray casting. Each position draws from its own
 * random stream (seed, position index), and pupil samples are stratified on a
 * k x k grid, so curves are repeatable and smooth at modest ray counts. Rays
 * are drawn in the one-ray order, mapped in blocks (mapper_impl.h) and summed in
 * that same order, so blocks change the cost, not the curve. */
#include "esf.h"

#include <math.h>
#include <string.h>

#include "alloc.h"
#include "camera.h"
#include "esf_impl.h"
#include "probe_impl.h"
#include "rng.h"

void rtf_esf_opts_default(rtf_esf_opts *o) {
  memset(o, 0, sizeof *o);
  o->orientation = 'x';
  o->pixel_mm = 0.001;
  o->rays_per_pixel = RTF_ESF_RAYS_PER_PIXEL;
  o->seed = 1;
}

static int check(const rtf_mapper *m, const rtf_esf_opts *o, rtf_error *err) {
  if (!m || !m->map) return rtf_error_set(err, RTF_EINVAL, "esf: no mapper");
  if (!(o->film_distance_mm > 0) || !isfinite(o->film_distance_mm))
    return rtf_error_set(err, RTF_EINVAL, "esf: film distance %g mm must be positive",
                         o->film_distance_mm);
  if (!(o->object_z_mm > m->aperture_z) || !isfinite(o->object_z_mm))
    return rtf_error_set(err, RTF_EINVAL, "esf: object plane z = %g mm must lie in front of the lens",
                         o->object_z_mm);
  if (o->orientation != 'x' && o->orientation != 'y')
    return rtf_error_set(err, RTF_EINVAL, "esf: orientation '%c' must be x or y", o->orientation);
  if (!(o->pixel_mm > 0) || !isfinite(o->pixel_mm))
    return rtf_error_set(err, RTF_EINVAL, "esf: pixel size %g mm must be positive", o->pixel_mm);
  if (o->rays_per_pixel == 0 || o->rays_per_pixel > 100000000)
    return rtf_error_set(err, RTF_EINVAL, "esf: %zu rays per pixel is out of range", o->rays_per_pixel);
  if (!isfinite(o->field_height_mm))
    return rtf_error_set(err, RTF_EINVAL, "esf: field height must be finite");
  return RTF_OK;
}

/* Queue the ray from film point f toward pupil sample (u, v), its pupil
 * area in aux; 0 (nothing queued) where the pupil has no room. */
static int push_cast(rtf_mapblock *bl, const rtf_pupil *pu, const rtf_esf_opts *o, const double f[2],
                     double u, double v) {
  double q[3];
  double area = rtf_pupil_sample(pu, f[0], f[1], u, v, q);
  if (!(area > 0)) return 0;
  const double org[3] = {f[0], f[1], -o->film_distance_mm};
  bl->aux[rtf_mapblock_push_toward(bl, org, q)] = area;
  return 1;
}

/* Queued ray j after the block ran: its weight (0 when it does not pass) and,
 * when it passes, its object-plane hit (x, y). */
static double cast_result(const rtf_mapblock *bl, size_t j, const rtf_esf_opts *o, double hit[2]) {
  const rtf_raybatch *r = &bl->out;
  if (!bl->pass[j] || !(r->dz[j] > 0)) return 0;
  double t = (o->object_z_mm - r->oz[j]) / r->dz[j];
  hit[0] = r->ox[j] + t * r->dx[j];
  hit[1] = r->oy[j] + t * r->dy[j];
  double c = bl->in.dz[j];
  return c * c * c * c * bl->aux[j];
}

/* Object-plane coordinate of the edge: on the profile axis, the weighted
 * centroid of where rays from the field point land (0 by symmetry for a
 * profile across the field direction). */
static int edge_position(const rtf_mapper *m, const rtf_pupil *pu, const rtf_esf_opts *o,
                         double *edge, rtf_error *err) {
  if (o->orientation == 'x' || o->field_height_mm == 0) {
    *edge = 0;
    return RTF_OK;
  }
  const int k = 64;
  double sw = 0, sy = 0, f[2] = {0, o->field_height_mm}, hit[2];
  rtf_mapblock bl;
  int st = rtf_mapblock_init(&bl, m, err);
  if (st) return st;
  for (int a = 0; a < k; a++)
    for (int b = 0; b < k; b++) {
      push_cast(&bl, pu, o, f, (a + 0.5) / k, (b + 0.5) / k);
      if (bl.n < RTF_MAPPER_BATCH && !(a == k - 1 && b == k - 1)) continue;
      rtf_mapblock_run(&bl);
      for (size_t j = 0; j < bl.n; j++) {
        double w = cast_result(&bl, j, o, hit);
        if (!(w > 0)) continue; /* hit is unset for a vignetted ray */
        sw += w;
        sy += w * hit[1];
      }
      bl.n = 0;
    }
  rtf_mapblock_free(&bl);
  if (!(sw > 0))
    return rtf_error_set(err, RTF_EINVAL, "esf: no ray passes from the field point at %g mm",
                         o->field_height_mm);
  *edge = sy / sw;
  return RTF_OK;
}

typedef struct compute_ctx {
  const rtf_pupil *pu;
  const rtf_esf_opts *o;
  const double *pos;
  double edge;
  int ax;
  double base;
  size_t k;
  uint64_t seed;
} compute_ctx;

/* rtf_esf_compute at position i: film points jittered in the pixel, each
 * toward a stratified pupil sample, the bright side decided at the edge. */
static void compute_pixel(const void *ctx, rtf_mapblock *bl, size_t i, double *wa_out, double *wb_out) {
  const compute_ctx *c = ctx;
  const rtf_esf_opts *o = c->o;
  const int ax = c->ax;
  const size_t k = c->k;
  rtf_rng g;
  rtf_rng_seed(&g, c->seed, i);
  double wb = 0, wa = 0;
  for (size_t a = 0; a < k; a++)
    for (size_t b = 0; b < k; b++) {
      double f[2];
      f[ax] = c->base + c->pos[i] + o->pixel_mm * (rtf_rng_uniform(&g) - 0.5);
      f[1 - ax] = (ax == 0 ? o->field_height_mm : 0) + o->pixel_mm * (rtf_rng_uniform(&g) - 0.5);
      double u = (a + rtf_rng_uniform(&g)) / (double)k, v = (b + rtf_rng_uniform(&g)) / (double)k;
      push_cast(bl, c->pu, o, f, u, v);
      if (bl->n < RTF_MAPPER_BATCH && !(a == k - 1 && b == k - 1)) continue;
      rtf_mapblock_run(bl);
      for (size_t j = 0; j < bl->n; j++) {
        double hit[2];
        double w = cast_result(bl, j, o, hit);
        if (!(w > 0)) continue;
        wa += w;
        if (hit[ax] < c->edge) wb += w;
      }
      bl->n = 0;
    }
  *wa_out = wa;
  *wb_out = wb;
}

typedef struct positions_ctx {
  rtf_esf_pixel_fn f;
  const void *ctx;
  double *esf;
  size_t none; /* the first position through which no ray passes */
} positions_ctx;

static void position_item(void *ctx, rtf_mapblock *bl, size_t i) {
  positions_ctx *c = ctx;
  double wa = 0, wb = 0;
  c->f(c->ctx, bl, i, &wa, &wb);
  if (wa > 0) c->esf[i] = wb / wa;
  else {
#ifdef _OPENMP
#pragma omp critical(rtf_esf_none)
#endif
    if (i < c->none) c->none = i;
  }
}

int rtf_esf_over_positions(const rtf_mapper *m, size_t n, const double *pos, double field_mm,
                           rtf_esf_pixel_fn f, const void *ctx, double *esf, rtf_error *err) {
  for (size_t i = 0; i < n; i++) esf[i] = NAN;
  positions_ctx c = {f, ctx, esf, n};
  if (rtf_mapblock_for(m, n, position_item, &c, NULL))
    return rtf_error_set(err, RTF_ENOMEM, "esf: out of memory for a block of rays");
  if (c.none < n)
    return rtf_error_set(err, RTF_EINVAL, "esf: no ray passes from some film positions, the first at "
                         "%g mm (field height %g mm)", pos[c.none], field_mm);
  return RTF_OK;
}

int rtf_esf_compute(const rtf_mapper *m, const rtf_esf_opts *o, const double *pos, size_t n,
                    double *esf, rtf_error *err) {
  int st = check(m, o, err);
  if (st) return st;
  double rmax = fabs(o->field_height_mm);
  double pmax = 0;
  for (size_t i = 0; i < n; i++) {
    if (!isfinite(pos[i])) return rtf_error_set(err, RTF_EINVAL, "esf: position %zu is not finite", i);
    if (fabs(pos[i]) > pmax) pmax = fabs(pos[i]);
  }
  rmax = sqrt((rmax + pmax + o->pixel_mm) * (rmax + pmax + o->pixel_mm) + o->pixel_mm * o->pixel_mm);
  rtf_pupil *pu;
  rtf_pupil_opts po = {16, 64, 3};
  st = rtf_pupil_new(m, o->film_distance_mm, rmax, &po, &pu, err);
  if (st) return rtf_error_prefix(err, st, "esf");
  double edge;
  st = edge_position(m, pu, o, &edge, err);
  if (st) {
    rtf_pupil_free(pu);
    return st;
  }
  const int ax = o->orientation == 'x' ? 0 : 1;
  compute_ctx c = {pu, o, pos, edge, ax, ax == 0 ? 0 : o->field_height_mm,
                   (size_t)ceil(sqrt((double)o->rays_per_pixel)), o->seed ? o->seed : 1};
  st = rtf_esf_over_positions(m, n, pos, o->field_height_mm, compute_pixel, &c, esf, err);
  rtf_pupil_free(pu);
  return st;
}

int rtf_esf_half_width(const rtf_mapper *m, const rtf_esf_opts *o, double *hw, rtf_error *err) {
  int st = check(m, o, err);
  if (st) return st;
  rtf_esf_opts q = *o;
  q.rays_per_pixel = 4096;
  for (double W = 0.002; W <= 50; W *= 2) {
    double pos[2] = {-W, W}, e[2];
    q.pixel_mm = fmin(o->pixel_mm, W / 20);
    st = rtf_esf_compute(m, &q, pos, 2, e, err);
    if (st) return st;
    if (e[0] < 1e-3 && e[1] > 1 - 1e-3) {
      *hw = 1.25 * W;
      return RTF_OK;
    }
  }
  return rtf_error_set(err, RTF_ENOCONV, "esf: the edge blur is wider than 50 mm");
}

/* Axial miss of the near-axis ray from the film at distance fd: where it
 * crosses the axis minus the object plane (NAN if it does not pass or runs
 * parallel). Positive: focused beyond the object. */
static double focus_miss(const rtf_mapper *m, double zo, double fd) {
  double h = 0.02 * m->aperture_radius, D = m->aperture_z + fd;
  if (!(D > 0)) return NAN;
  double l = sqrt(h * h + D * D);
  rtf_ray in = {{0, 0, -fd}, {0, h / l, D / l}}, out;
  if (!m->map(m->ctx, &in, &out) || out.d[1] == 0) return NAN;
  double t = -out.o[1] / out.d[1];
  double z = out.o[2] + t * out.d[2];
  /* a diverging ray crosses behind the lens: an image beyond infinity */
  if (t < 0) return -INFINITY;
  return z - zo;
}

int rtf_esf_focus(const rtf_mapper *m, double zo, double *film, rtf_error *err) {
  if (!m || !m->map || !(m->aperture_radius > 0) || !isfinite(m->aperture_radius))
    return rtf_error_set(err, RTF_EINVAL, "focus: the mapper gives no aperture bound");
  double lo = fmax(1e-3, -m->input_z + 1e-6);
  const double hi = 1e4;
  const int steps = 2000;
  /* From far to near: the miss grows as the film approaches the lens, until
   * the image runs off to infinity (a jump to -inf) at the focal point. */
  double fprev = NAN, gprev = NAN;
  for (int k = 0; k <= steps; k++) {
    double fd = hi * pow(lo / hi, (double)k / steps);
    double g = focus_miss(m, zo, fd);
    if (isfinite(g) && isfinite(gprev) && gprev < 0 && g >= 0) {
      double a = fd, b = fprev; /* g(a) >= 0, g(b) < 0 */
      for (int it = 0; it < 200 && fabs(b - a) > 1e-12 * b; it++) {
        double c = 0.5 * (a + b), gc = focus_miss(m, zo, c);
        if (!isfinite(gc)) break;
        if (gc >= 0) a = c;
        else b = c;
      }
      *film = 0.5 * (a + b);
      return RTF_OK;
    }
    fprev = fd;
    gprev = g;
  }
  return rtf_error_set(err, RTF_ENOCONV, "focus: no film distance between %g and %g mm focuses "
                       "the plane z = %g mm", lo, hi, zo);
}

/* Queue the ray from film (fx, fy) toward (qx, qy, disc_z). */
static size_t push_disc(rtf_mapblock *bl, const rtf_esf_opts *o, double disc_z, double fx, double fy,
                        double qx, double qy) {
  const double org[3] = {fx, fy, -o->film_distance_mm}, q[3] = {qx, qy, disc_z};
  return rtf_mapblock_push_toward(bl, org, q);
}

/* Queued ray j after the block ran: its weight (0 when vignetted) and, when
 * it passes, its object-plane x. */
static double disc_result(const rtf_mapblock *bl, size_t j, const rtf_esf_opts *o, double *hx) {
  const rtf_raybatch *r = &bl->out;
  if (!bl->pass[j] || !(r->dz[j] > 0)) return 0;
  double s = (o->object_z_mm - r->oz[j]) / r->dz[j];
  *hx = r->ox[j] + s * r->dx[j];
  double c2 = bl->in.dz[j] * bl->in.dz[j];
  return c2 * c2;
}

int rtf_esf_aim(const rtf_mapper *m, const rtf_esf_opts *o, double disc_z, double R, double hw,
                double centre[2], double *radius, rtf_error *err) {
  if (!m || !m->map || !o || !(R > 0) || !isfinite(R) || !(hw >= 0) || !(o->film_distance_mm > 0) ||
      !(disc_z > -o->film_distance_mm))
    return rtf_error_set(err, RTF_EINVAL, "esf: aim: disc %g mm at z %g, half-width %g mm", R, disc_z, hw);
  enum { G = 160 };
  const double fxs[3] = {-hw, 0, hw};
  double sx = 0, sy = 0, cnt = 0, hx;
  rtf_mapblock bl;
  int st = rtf_mapblock_init(&bl, m, err);
  if (st) return st;
  /* two passes: centroid, then the farthest passing point from it (the
   * grid cell of each queued ray in aux) */
  for (int pass = 0; pass < 2; pass++) {
    double far = 0;
    for (int f = 0; f < 3; f++)
      for (int a = 0; a < G; a++)
        for (int b = 0; b < G; b++) {
          double qx = R * (2.0 * (a + 0.5) / G - 1), qy = R * (2.0 * (b + 0.5) / G - 1);
          if (qx * qx + qy * qy <= R * R)
            bl.aux[push_disc(&bl, o, disc_z, fxs[f], o->field_height_mm, qx, qy)] = (double)(a * G + b);
          if (bl.n < RTF_MAPPER_BATCH && !(f == 2 && a == G - 1 && b == G - 1)) continue;
          rtf_mapblock_run(&bl);
          for (size_t j = 0; j < bl.n; j++) {
            if (!(disc_result(&bl, j, o, &hx) > 0)) continue;
            int ja = (int)bl.aux[j] / G, jb = (int)bl.aux[j] % G;
            double px = R * (2.0 * (ja + 0.5) / G - 1), py = R * (2.0 * (jb + 0.5) / G - 1);
            if (pass == 0) sx += px, sy += py, cnt++;
            else far = fmax(far, hypot(px - centre[0], py - centre[1]));
          }
          bl.n = 0;
        }
    if (pass == 0) {
      if (!(cnt > 0)) {
        rtf_mapblock_free(&bl);
        return rtf_error_set(err, RTF_EINVAL, "esf: no ray passes from film height %g mm", o->field_height_mm);
      }
      centre[0] = sx / cnt;
      centre[1] = sy / cnt;
    } else
      *radius = 1.1 * far + 2 * (2 * R / G);
  }
  rtf_mapblock_free(&bl);
  return RTF_OK;
}

typedef struct disc_ctx {
  const rtf_esf_opts *o;
  double disc_z, cx, cy, R;
  const double *pos;
  size_t k;
} disc_ctx;

/* rtf_esf_disc at position i: per pupil sample the rays from the pixel's two
 * edges, queued side by side (left at even, right at odd indices). */
static void disc_pixel(const void *ctx, rtf_mapblock *bl, size_t i, double *wa_out, double *wb_out) {
  const disc_ctx *c = ctx;
  const rtf_esf_opts *o = c->o;
  const size_t k = c->k;
  const double p = o->pixel_mm, R = c->R;
  rtf_rng g;
  rtf_rng_seed(&g, o->seed ? o->seed : 1, i);
  double wa = 0, wb = 0;
  for (size_t a = 0; a < k; a++)
    for (size_t b = 0; b < k; b++) {
      double fy = o->field_height_mm + p * (rtf_rng_uniform(&g) - 0.5);
      double r = R * sqrt((a + rtf_rng_uniform(&g)) / (double)k);
      double t = 2 * M_PI * (b + rtf_rng_uniform(&g)) / (double)k;
      double qx = c->cx + r * cos(t), qy = c->cy + r * sin(t);
      push_disc(bl, o, c->disc_z, c->pos[i] - 0.5 * p, fy, qx, qy);
      push_disc(bl, o, c->disc_z, c->pos[i] + 0.5 * p, fy, qx, qy);
      if (bl->n < RTF_MAPPER_BATCH && !(a == k - 1 && b == k - 1)) continue;
      rtf_mapblock_run(bl);
      for (size_t j = 0; j < bl->n; j += 2) {
        double hl = 0, hr = 0;
        double wl = disc_result(bl, j, o, &hl), wr = disc_result(bl, j + 1, o, &hr);
        if (wl > 0 && wr > 0) {
          double w = 0.5 * (wl + wr), f;
          /* bright fraction of u in [0, 1] where hl + u (hr - hl) < 0 */
          if (hl < 0 && hr < 0) f = 1;
          else if (hl >= 0 && hr >= 0) f = 0;
          else f = hl < 0 ? hl / (hl - hr) : hr / (hr - hl);
          wa += w;
          wb += w * f;
        } else if (wl > 0) {
          wa += 0.5 * wl;
          if (hl < 0) wb += 0.5 * wl;
        } else if (wr > 0) {
          wa += 0.5 * wr;
          if (hr < 0) wb += 0.5 * wr;
        }
      }
      bl->n = 0;
    }
  *wa_out = wa;
  *wb_out = wb;
}

int rtf_esf_disc(const rtf_mapper *m, const rtf_esf_opts *o, double disc_z, const double centre[2], double R,
                 const double *pos, size_t n, double *esf, rtf_error *err) {
  if (!m || !m->map) return rtf_error_set(err, RTF_EINVAL, "esf: no mapper");
  if (!o || !(o->film_distance_mm > 0) || !(o->pixel_mm > 0) || !(R > 0) || !isfinite(R) || o->rays_per_pixel < 1 ||
      o->rays_per_pixel > 100000000 || !(o->object_z_mm > disc_z) || !(disc_z > -o->film_distance_mm) ||
      !isfinite(o->field_height_mm))
    return rtf_error_set(err, RTF_EINVAL, "esf: options (film %g mm, pixel %g mm, disc %g mm at z %g, "
                         "object z %g mm, %zu rays per pixel)", o ? o->film_distance_mm : NAN, o ? o->pixel_mm : NAN, R,
                         disc_z, o ? o->object_z_mm : NAN, o ? o->rays_per_pixel : 0);
  for (size_t i = 0; i < n; i++)
    if (!isfinite(pos[i])) return rtf_error_set(err, RTF_EINVAL, "esf: position %zu is not finite", i);
  /* two rays per pupil sample (RTF_MAPPER_BATCH is even: pairs never straddle blocks) */
  size_t k = (size_t)ceil(sqrt(0.5 * (double)o->rays_per_pixel));
  if (k < 1) k = 1;
  disc_ctx c = {o, disc_z, centre[0], centre[1], R, pos, k};
  return rtf_esf_over_positions(m, n, pos, o->field_height_mm, disc_pixel, &c, esf, err);
}
