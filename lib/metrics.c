/* metrics.c: the measures every command shares (metrics.h). Invariant: a
 * measure depends only on its arguments and seeds, never on the thread count
 * or on what was measured before, so sweep rows and choices repeat. */
#include "metrics.h"

#include <math.h>

#include "esf_impl.h"
#include "relillum.h"
#include "rng.h"

double rtf_metrics_landing_um(const rtf_ray *m, const rtf_ray *t) {
  double d[3] = {m->o[0] - t->o[0], m->o[1] - t->o[1], m->o[2] - t->o[2]};
  return 1e3 * sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
}

double rtf_metrics_angle_mrad(const double a[3], const double b[3]) {
  double c = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  double x[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
  return 1e3 * atan2(sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]), c);
}

void rtf_metrics_confusion_add(rtf_metrics_confusion *c, int model_pass, int lens_pass) {
  if (model_pass && lens_pass) c->tp++;
  else if (model_pass) c->fp++;
  else if (lens_pass) c->fn++;
  else c->tn++;
}

double rtf_metrics_confusion_error(const rtf_metrics_confusion *c) {
  size_t n = c->tp + c->fp + c->fn + c->tn;
  return n ? (double)(c->fp + c->fn) / (double)n : NAN;
}

typedef struct crn_ctx {
  const rtf_esf_opts *o;
  double disc_z, R;
  const double *pos;
  size_t k;
} crn_ctx;

/* rtf_metrics_esf at position i: film points jittered in the pixel toward a
 * stratified polar grid over the disc, mapped in blocks, summed in order. */
static void crn_pixel(const void *ctx, rtf_mapblock *bl, size_t i, double *wa_out, double *wb_out) {
  const crn_ctx *c = ctx;
  const rtf_esf_opts *o = c->o;
  const size_t k = c->k;
  const double R = c->R, fz = -o->film_distance_mm;
  rtf_rng g;
  rtf_rng_seed(&g, o->seed ? o->seed : 1, i);
  double wa = 0, wb = 0;
  for (size_t a = 0; a < k; a++)
    for (size_t b = 0; b < k; b++) {
      double fx = c->pos[i] + o->pixel_mm * (rtf_rng_uniform(&g) - 0.5);
      double fy = o->field_height_mm + o->pixel_mm * (rtf_rng_uniform(&g) - 0.5);
      double r = R * sqrt((a + rtf_rng_uniform(&g)) / (double)k);
      double t = 2 * M_PI * (b + rtf_rng_uniform(&g)) / (double)k;
      double org[3] = {fx, fy, fz}, d[3] = {r * cos(t) - fx, r * sin(t) - fy, c->disc_z + o->film_distance_mm};
      double l = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
      for (int j = 0; j < 3; j++) d[j] /= l;
      rtf_mapblock_push(bl, org, d);
      if (bl->n < RTF_MAPPER_BATCH && !(a == k - 1 && b == k - 1)) continue;
      rtf_mapblock_run(bl);
      const rtf_raybatch *out = &bl->out;
      for (size_t j = 0; j < bl->n; j++) {
        if (!bl->pass[j] || !(out->dz[j] > 0)) continue;
        double s = (o->object_z_mm - out->oz[j]) / out->dz[j];
        double c2 = bl->in.dz[j] * bl->in.dz[j], w = c2 * c2;
        wa += w;
        if (out->ox[j] + s * out->dx[j] < 0) wb += w;
      }
      bl->n = 0;
    }
  *wa_out = wa;
  *wb_out = wb;
}

int rtf_metrics_esf(const rtf_mapper *m, const rtf_esf_opts *o, double disc_z, double R, const double *pos,
                    size_t n, double *esf, rtf_error *err) {
  if (!m || !m->map || !o)
    return rtf_error_set(err, RTF_EINVAL, "ESF: no mapper or no options");
  if (!(o->film_distance_mm > 0) || !(o->pixel_mm > 0) || !(R > 0) || o->rays_per_pixel < 1 ||
      !(o->object_z_mm > disc_z) || !(disc_z > -o->film_distance_mm))
    return rtf_error_set(err, RTF_EINVAL, "ESF options (film %g mm, pixel %g mm, disc %g mm at z %g, "
                         "object z %g mm)", o->film_distance_mm, o->pixel_mm, R, disc_z, o->object_z_mm);
  crn_ctx c = {o, disc_z, R, pos, (size_t)ceil(sqrt((double)o->rays_per_pixel))};
  return rtf_esf_over_positions(m, n, pos, o->field_height_mm, crn_pixel, &c, esf, err);
}

double rtf_metrics_crossing(size_t n, const double *pos, const double *v, double level) {
  for (size_t i = 0; i < n; i++) {
    if (!(v[i] >= level)) continue;
    if (i == 0) return pos[0];
    double a = v[i - 1], b = v[i];
    return b > a ? pos[i - 1] + (level - a) / (b - a) * (pos[i] - pos[i - 1]) : pos[i];
  }
  return NAN;
}

double rtf_metrics_rmse(size_t n, const double *a, const double *b) {
  double s = 0;
  size_t k = 0;
  for (size_t i = 0; i < n; i++)
    if (!isnan(a[i]) && !isnan(b[i])) {
      s += (a[i] - b[i]) * (a[i] - b[i]);
      k++;
    }
  return k ? sqrt(s / (double)k) : NAN;
}

int rtf_metrics_relillum(const rtf_mapper *m, double film, size_t n, const double *h, size_t grid,
                         int normalise, double *ri, rtf_error *err) {
  rtf_relillum_options ro;
  rtf_relillum_options_default(&ro);
  ro.grid = grid;
  ro.normalise = normalise;
  int st = rtf_relillum_mapper(m, film, n, h, &ro, ri, err);
  if (st == RTF_ERANGE) {
    for (size_t i = 0; i < n; i++) ri[i] = 0; /* nothing passes anywhere */
    return RTF_OK;
  }
  return st;
}
