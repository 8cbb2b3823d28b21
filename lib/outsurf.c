/* outsurf.c: choosing the output surface (outsurf.h). Invariant: the data
 * path reads rays only; a ray moved to the sphere stays on its own line. */
#include "outsurf.h"
#include "trace.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

const char *rtf_outsurf_name(rtf_raydata_surface kind) {
  return kind == RTF_RAYDATA_SPHERE ? "sphere" : kind == RTF_RAYDATA_FRONT ? "front" : "plane";
}

static double angle_deg(double dx, double dy, double dz) {
  return atan2(hypot(dx, dy), dz) * (180 / M_PI);
}

/* Chief rays (the first ray of each height, the pupil centre in the
 * generator's and the Zemax macro's order) that leave at more than 5 degrees
 * cross the axis near the entrance pupil; the mean of those crossings, in the
 * output frame. The ray is meridional, so its crossing is where its distance
 * from the axis is least. */
static double pupil_estimate(const rtf_raydata *rd) {
  double sum = 0;
  size_t n = 0;
  for (size_t h = 0; h < rd->nheights; h++) {
    size_t b, e;
    if (rtf_raydata_height_range(rd, h, &b, &e, NULL) || b == e || !rd->pass[b]) continue;
    double px = rd->out.ox[b], py = rd->out.oy[b], pz = rd->out.oz[b];
    double dx = rd->out.dx[b], dy = rd->out.dy[b], dz = rd->out.dz[b];
    double s2 = dx * dx + dy * dy;
    if (angle_deg(dx, dy, dz) < 5 || !(s2 > 0)) continue;
    double t = -(px * dx + py * dy) / s2; /* nearest approach to the axis */
    sum += pz + t * dz;
    n++;
  }
  return n ? sum / (double)n : NAN;
}

int rtf_outsurf_for_data(const rtf_raydata *rd, rtf_outsurf_choice *c, rtf_error *err) {
  memset(c, 0, sizeof *c);
  c->kind = rd->output;
  c->sphere_radius_mm = rd->output == RTF_RAYDATA_SPHERE ? rd->sphere_radius_mm : NAN;
  c->sphere_centre_mm = rd->output == RTF_RAYDATA_SPHERE ? rd->sphere_centre_mm : NAN;
  c->pupil_mm = NAN;
  double amax = -1;
  for (size_t i = 0; i < rd->n; i++)
    if (rd->pass[i]) amax = fmax(amax, angle_deg(rd->out.dx[i], rd->out.dy[i], rd->out.dz[i]));
  if (amax < 0) return rtf_error_set(err, RTF_EINVAL, "output surface: the data set has no passing ray");
  c->max_angle_deg = amax;
  c->pupil_mm = pupil_estimate(rd);
  const char *name = rtf_outsurf_name(rd->output);
  if (amax <= RTF_OUTSURF_WIDE_DEG || rd->output != RTF_RAYDATA_PLANE) {
    snprintf(c->reason, sizeof c->reason, "%s (the data's own; widest ray %.1f deg from the axis%s)",
             name, amax, amax > RTF_OUTSURF_WIDE_DEG ? "" : ", a plane is well conditioned there");
    return RTF_OK;
  }
  /* Wide data on a plane: a sphere about the pupil. Without an inclined
   * chief ray (a one-height set) the vertex stands in for the pupil. */
  double cz = isfinite(c->pupil_mm) ? c->pupil_mm : 0, bmax = 0;
  for (size_t i = 0; i < rd->n; i++) {
    if (!rd->pass[i]) continue;
    double qx = rd->out.ox[i], qy = rd->out.oy[i], qz = rd->out.oz[i] - cz;
    double t = qx * rd->out.dx[i] + qy * rd->out.dy[i] + qz * rd->out.dz[i];
    double bx = qx - t * rd->out.dx[i], by = qy - t * rd->out.dy[i], bz = qz - t * rd->out.dz[i];
    bmax = fmax(bmax, sqrt(bx * bx + by * by + bz * bz));
  }
  double R = 2 * fmax(fabs(cz), bmax);
  if (!(R > 0)) R = 1; /* every line through the centre, which is the vertex */
  c->kind = RTF_RAYDATA_SPHERE;
  c->sphere_centre_mm = cz;
  c->sphere_radius_mm = R;
  c->changed = 1;
  snprintf(c->reason, sizeof c->reason,
           "sphere of radius %.4g mm about the entrance pupil at %.4g mm (widest ray %.1f deg from "
           "the axis: a plane is ill-conditioned beyond %g deg)",
           R, cz, amax, RTF_OUTSURF_WIDE_DEG);
  return RTF_OK;
}

/* A deep copy of rd (columns, flags, heights, metadata). */
static int copy_set(const rtf_raydata *rd, rtf_raydata **out, rtf_error *err) {
  rtf_raydata *d;
  int st = rtf_raydata_new(rd->n, &d, err);
  if (st) return st;
  const double *src[12] = {rd->in.ox, rd->in.oy, rd->in.oz, rd->in.dx, rd->in.dy, rd->in.dz,
                           rd->out.ox, rd->out.oy, rd->out.oz, rd->out.dx, rd->out.dy, rd->out.dz};
  double *dst[12] = {d->in.ox, d->in.oy, d->in.oz, d->in.dx, d->in.dy, d->in.dz,
                     d->out.ox, d->out.oy, d->out.oz, d->out.dx, d->out.dy, d->out.dz};
  for (int j = 0; j < 12; j++)
    if (rd->n) memcpy(dst[j], src[j], rd->n * sizeof(double));
  if (rd->n) {
    memcpy(d->pass, rd->pass, rd->n);
    memcpy(d->height, rd->height, rd->n * sizeof *rd->height);
  }
  d->n = d->in.n = d->out.n = rd->n;
  d->nheights = rd->nheights;
  d->failed_have_input = rd->failed_have_input;
  d->thickness_mm = rd->thickness_mm;
  d->planeoffsetinput_mm = rd->planeoffsetinput_mm;
  d->planeoffsetoutput_mm = rd->planeoffsetoutput_mm;
  d->output = rd->output;
  d->sphere_radius_mm = rd->sphere_radius_mm;
  d->sphere_centre_mm = rd->sphere_centre_mm;
  d->wavelength_nm = rd->wavelength_nm;
  d->plan = rd->plan;
  if (rd->name && (st = rtf_raydata_set_name(d, rd->name, err))) {
    rtf_raydata_free(d);
    return st;
  }
  *out = d;
  return RTF_OK;
}

int rtf_outsurf_apply(const rtf_raydata *rd, const rtf_outsurf_choice *c, rtf_raydata **out,
                      rtf_error *err) {
  *out = NULL;
  if (c->kind == RTF_RAYDATA_FRONT && rd->output != RTF_RAYDATA_FRONT)
    return rtf_error_set(err, RTF_EINVAL, "output surface: rays on a %s cannot be moved to the front "
                         "lens surface without the lens; trace the lens with --output-surface front",
                         rtf_outsurf_name(rd->output));
  if (c->kind == RTF_RAYDATA_SPHERE && !(c->sphere_radius_mm > 0 && isfinite(c->sphere_centre_mm)))
    return rtf_error_set(err, RTF_EINVAL, "output surface: sphere radius %g mm, centre %g mm: need a "
                         "radius > 0 and a finite centre", c->sphere_radius_mm, c->sphere_centre_mm);
  rtf_raydata *d;
  int st = copy_set(rd, &d, err);
  if (st) return st;
  if (c->kind != RTF_RAYDATA_SPHERE || rd->output == RTF_RAYDATA_SPHERE) {
    *out = d;
    return RTF_OK;
  }
  const double R = c->sphere_radius_mm, cz = c->sphere_centre_mm;
  for (size_t i = 0; i < d->n; i++) {
    if (!d->pass[i]) continue;
    double ddx = d->out.dx[i], ddy = d->out.dy[i], ddz = d->out.dz[i];
    double qx = d->out.ox[i], qy = d->out.oy[i], qz = d->out.oz[i] - cz;
    double b = qx * ddx + qy * ddy + qz * ddz;
    double disc = b * b - (qx * qx + qy * qy + qz * qz - R * R);
    if (!(disc >= 0)) {
      rtf_raydata_free(d);
      return rtf_error_set(err, RTF_EINVAL, "output surface: ray %zu passes %.6g mm from the sphere's "
                           "centre, outside its radius %g mm", i,
                           sqrt(fmax(0, qx * qx + qy * qy + qz * qz - b * b)), R);
    }
    /* The crossing farther along the ray: where a ray leaving from inside
     * goes out. It may lie behind the plane point (t < 0): the line is the
     * ray's in air either way. */
    double t = -b + sqrt(disc);
    d->out.ox[i] += t * ddx;
    d->out.oy[i] += t * ddy;
    d->out.oz[i] += t * ddz;
  }
  d->output = RTF_RAYDATA_SPHERE;
  d->sphere_radius_mm = R;
  d->sphere_centre_mm = cz;
  *out = d;
  return RTF_OK;
}

int rtf_outsurf_for_lens(const rtf_lens *lens, double wavelength_nm, rtf_raydata_plan *plan,
                         rtf_outsurf_choice *c, rtf_error *err) {
  memset(c, 0, sizeof *c);
  rtf_tracer *tr;
  int st = rtf_tracer_new(lens, wavelength_nm, NULL, &tr, err);
  if (st) return st;
  rtf_raydata_plan p = *plan;
  p.heights = 11;
  p.rings = 6;
  p.angle_factor = 12;
  p.output = RTF_RAYDATA_FRONT;
  p.progress = NULL;
  rtf_raydata *rd = NULL;
  st = rtf_raydata_generate(tr, &p, &rd, err);
  rtf_tracer_free(tr);
  if (st) return rtf_error_prefix(err, st, "output surface: trial data set");
  st = rtf_outsurf_for_data(rd, c, err);
  rtf_raydata_free(rd);
  if (st) return st;
  if (c->max_angle_deg > RTF_OUTSURF_WIDE_DEG && plan->output == RTF_RAYDATA_PLANE) {
    plan->output = RTF_RAYDATA_FRONT;
    c->kind = RTF_RAYDATA_FRONT;
    c->changed = 1;
    snprintf(c->reason, sizeof c->reason,
             "front (the scene-side lens surface: widest ray %.1f deg from the axis, a plane is "
             "ill-conditioned beyond %g deg)", c->max_angle_deg, RTF_OUTSURF_WIDE_DEG);
  } else {
    c->kind = plan->output;
    c->changed = 0;
    snprintf(c->reason, sizeof c->reason, "%s (widest ray %.1f deg from the axis%s)",
             rtf_outsurf_name(plan->output), c->max_angle_deg,
             c->max_angle_deg > RTF_OUTSURF_WIDE_DEG ? "" : ", a plane is well conditioned there");
  }
  c->sphere_radius_mm = plan->output == RTF_RAYDATA_SPHERE ? plan->sphere_radius_mm : NAN;
  c->sphere_centre_mm = plan->output == RTF_RAYDATA_SPHERE ? plan->sphere_centre_mm : NAN;
  return RTF_OK;
}
