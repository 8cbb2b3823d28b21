/* trace.c: exact sequential ray trace. The reversal between file order (scene
 * -> sensor) and trace order happens once, in rtf_tracer_new, which lays the
 * surfaces out in the order a sensor-to-scene ray meets them with the indices
 * on both sides already evaluated at the tracer's wavelength.
 *
 * Intersection with a spherical surface uses the vertex-relative form
 *   c (x^2 + y^2 + z^2) - 2 z = 0   (z from the vertex, toward the scene; c the
 * curvature in lens coordinates), whose root continuous with the flat-surface
 * solution is the point on the vertex cap; the ray parameter may be negative
 * (sequential semantics: a surface behind the ray is still met).
 *
 * This file is the reference, one ray at a time. Batches are traced by the
 * kernels of trace_batch.c (portable) and trace_avx2.c, which must agree with
 * it (test_trace), and which call surface_step for any surface they have no
 * kernel for. */
#include "trace.h"
#include "alloc.h"
#include "asphere.h"
#include "mapper.h"
#include "trace_impl.h"

#include <math.h>
#include <string.h>

/* The batched kernel for a surface. Only the plain sphere and plane have
 * kernels of their own; a surface with anything more to it (an asphere, or
 * any surface type added later) is TSURF_GENERIC, which the batched trace
 * sends through surface_step ray by ray. */
static tsurf_kind surface_kind(const rtf_surface *s, int refracts) {
  if (rtf_surface_is_aspheric(s)) return TSURF_GENERIC;
  if (s->curvature == 0) return refracts ? TSURF_FLAT : TSURF_FLAT_PASS;
  return refracts ? TSURF_SPHERE : TSURF_SPHERE_PASS;
}

int rtf_tracer_new(const rtf_lens *lens, double wl, const rtf_output *out, rtf_tracer **trp,
                   rtf_error *err) {
  *trp = NULL;
  if (!lens || lens->nsurf == 0) return rtf_error_set(err, RTF_EINVAL, "tracer: no lens");
  if (!(wl > 0) || !isfinite(wl))
    return rtf_error_set(err, RTF_EINVAL, "tracer: wavelength %g nm must be positive", wl);
  rtf_output o = {RTF_OUTPUT_PLANE, lens->thickness, 0};
  if (out) o = *out;
  if (!isfinite(o.z_mm) || (o.kind == RTF_OUTPUT_SPHERE && !(o.radius_mm > 0 && isfinite(o.radius_mm))))
    return rtf_error_set(err, RTF_EINVAL, "tracer: output surface (z %g, radius %g) is invalid",
                         o.z_mm, o.radius_mm);
  if (o.kind != RTF_OUTPUT_PLANE && o.kind != RTF_OUTPUT_SPHERE && o.kind != RTF_OUTPUT_FRONT)
    return rtf_error_set(err, RTF_EINVAL, "tracer: unknown output kind %d", (int)o.kind);
  rtf_tracer *tr = rtf_calloc(1, sizeof *tr);
  if (!tr) return rtf_error_set(err, RTF_ENOMEM, "tracer: out of memory");
  size_t n = lens->nsurf;
  tr->fwd = rtf_malloc_array(n, sizeof *tr->fwd);
  tr->bwd = rtf_malloc_array(n, sizeof *tr->bwd);
  tr->asph = rtf_malloc_array(n, sizeof *tr->asph);
  if (!tr->fwd || !tr->bwd || !tr->asph) {
    rtf_tracer_free(tr);
    return rtf_error_set(err, RTF_ENOMEM, "tracer: out of memory");
  }
  tr->lens = lens;
  tr->wl = wl;
  tr->out = o;
  tr->n = n;
  for (size_t i = 0; i < n; i++) {
    const rtf_surface *s = &lens->surf[i];
    /* File radius R > 0: centre toward the sensor, i.e. at z - R in lens
     * coordinates; in the vertex-relative form that is curvature -1/R. */
    tsurf t = {s->z, -s->curvature, s->semi_aperture * s->semi_aperture, 0, 0, 1, (int)i,
               TSURF_GENERIC, NULL};
    double nb = rtf_lens_ior_before(lens, i, wl), na = rtf_lens_ior(lens, i, wl);
    if (rtf_surface_is_aspheric(s)) {
      /* Lens coordinates run toward the scene, the file's sag toward the
       * sensor: curvature and terms change sign, the conic does not. */
      rtf_surface_asphere(s, &tr->asph[i]);
      tr->asph[i].c = -tr->asph[i].c;
      for (int j = 0; j < RTF_ASPHERE_MAX_TERMS; j++) tr->asph[i].a[j] = -tr->asph[i].a[j];
      t.asph = &tr->asph[i];
    }
    tsurf f = t, b = t;
    f.n_in = na;
    f.n_out = nb;
    f.eta = na / nb;
    f.kind = surface_kind(s, na != nb);
    b.n_in = nb;
    b.n_out = na;
    b.eta = nb / na;
    b.kind = f.kind;
    tr->fwd[n - 1 - i] = f;
    tr->bwd[i] = b;
  }
  *trp = tr;
  return RTF_OK;
}

void rtf_tracer_free(rtf_tracer *tr) {
  if (!tr) return;
  rtf_free(tr->fwd);
  rtf_free(tr->bwd);
  rtf_free(tr->asph);
  rtf_free(tr);
}

const rtf_lens *rtf_tracer_lens(const rtf_tracer *tr) { return tr->lens; }
double rtf_tracer_wavelength(const rtf_tracer *tr) { return tr->wl; }

const char *rtf_ray_status_name(int s) {
  switch (s) {
  case RTF_RAY_PASS: return "pass";
  case RTF_RAY_CLIPPED: return "clipped";
  case RTF_RAY_MISSED: return "missed";
  case RTF_RAY_TIR: return "total internal reflection";
  case RTF_RAY_MISSED_OUTPUT: return "missed output";
  case RTF_RAY_NOCONV: return "asphere intersection did not converge";
  case RTF_RAY_OUTSIDE: return "beyond the asphere's valid aperture";
  default: return "unknown";
  }
}

/* The root of c t^2 + 2 B t + Cq = 0 (the ray p + t d on the sphere
 * c (x^2 + y^2 + z^2) - 2 z = 0, z from the vertex; sq = sqrt(B^2 - c Cq)) that
 * lies on the vertex cap, the hemisphere c z < 1 holding the vertex. Along the
 * ray f(t) = c t^2 + 2 B t + Cq has slope f'(t) = +-2 sq at the two roots, and
 * the vertex cap is the root where f falls in the direction of +z travel when
 * dz > 0 and rises when dz < 0: t = (-B - s sq) / c with s = sign(dz). Whenever
 * either root is on the vertex cap this one is (the other lies further along
 * the axis from the vertex). Of the two algebraically equal forms the one
 * without cancellation is used; Cq / (s sq - B) also holds as c -> 0, where it
 * becomes the flat-surface solution -pz / dz. Choosing by the sign of B alone
 * (as if every ray came from the vertex side of the centre) takes the far cap
 * for rays that start beyond the centre of curvature. */
static inline double vertex_root(double c, double B, double Cq, double sq, double dz) {
  double s = dz < 0 ? -1.0 : 1.0;
  return s * B <= 0 ? Cq / (s * sq - B) : (-B - s * sq) / c;
}

/* Meet surface s and refract. p, d updated in place. Returns a status. */
static inline int surface_step(const tsurf *s, double p[3], double d[3]) {
  if (s->asph) return rtf_asphere_step(s->asph, s->z, s->sa2, s->n_in, s->n_out, p, d);
  double px = p[0], py = p[1], pz = p[2] - s->z;
  double c = s->c, t;
  if (c == 0) {
    if (d[2] == 0) return RTF_RAY_MISSED;
    t = -pz / d[2];
  } else {
    double B = c * (px * d[0] + py * d[1] + pz * d[2]) - d[2];
    double Cq = c * (px * px + py * py + pz * pz) - 2 * pz;
    double disc = B * B - c * Cq;
    if (disc < 0) return RTF_RAY_MISSED;
    t = vertex_root(c, B, Cq, sqrt(disc), d[2]);
    if (!isfinite(t) || !(c * (pz + t * d[2]) < 1)) return RTF_RAY_MISSED; /* far cap only */
  }
  double x = px + t * d[0], y = py + t * d[1], z = pz + t * d[2];
  p[0] = x;
  p[1] = y;
  p[2] = z + s->z;
  if (x * x + y * y > s->sa2) return RTF_RAY_CLIPPED;
  if (s->n_in == s->n_out) return RTF_RAY_PASS;
  /* Normal of c(x^2+y^2+z^2) - 2z = 0: gradient (c x, c y, c z - 1). */
  double nx = c * x, ny = c * y, nz = c * z - 1;
  double inv = 1 / sqrt(nx * nx + ny * ny + nz * nz);
  nx *= inv;
  ny *= inv;
  nz *= inv;
  double ci = nx * d[0] + ny * d[1] + nz * d[2];
  if (ci < 0) {
    nx = -nx;
    ny = -ny;
    nz = -nz;
    ci = -ci;
  }
  double eta = s->n_in / s->n_out;
  double k = 1 - eta * eta * (1 - ci * ci);
  if (k < 0) return RTF_RAY_TIR;
  double a = sqrt(k) - eta * ci;
  d[0] = eta * d[0] + a * nx;
  d[1] = eta * d[1] + a * ny;
  d[2] = eta * d[2] + a * nz;
  /* Renormalise: keeps |d| = 1 to rounding over many surfaces. */
  double dn = 1 / sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  d[0] *= dn;
  d[1] *= dn;
  d[2] *= dn;
  return RTF_RAY_PASS;
}

static inline int output_step(const rtf_output *o, double p[3], const double d[3]) {
  if (o->kind == RTF_OUTPUT_FRONT) return RTF_RAY_PASS;
  if (o->kind == RTF_OUTPUT_PLANE) {
    if (!(d[2] > 0)) return RTF_RAY_MISSED_OUTPUT;
    double t = (o->z_mm - p[2]) / d[2];
    p[0] += t * d[0];
    p[1] += t * d[1];
    p[2] = o->z_mm;
    return RTF_RAY_PASS;
  }
  /* Sphere: the first intersection ahead of the ray (the exit point when the
   * ray starts inside it). */
  double qx = p[0], qy = p[1], qz = p[2] - o->z_mm;
  double b = qx * d[0] + qy * d[1] + qz * d[2];
  double cc = qx * qx + qy * qy + qz * qz - o->radius_mm * o->radius_mm;
  double disc = b * b - cc;
  if (disc < 0) return RTF_RAY_MISSED_OUTPUT;
  double sq = sqrt(disc), t = -b - sq;
  if (t <= 0) t = -b + sq;
  if (t <= 0) return RTF_RAY_MISSED_OUTPUT;
  p[0] += t * d[0];
  p[1] += t * d[1];
  p[2] += t * d[2];
  return RTF_RAY_PASS;
}

int rtf_tracer_trace(const rtf_tracer *tr, const rtf_ray *in, rtf_ray *out, int *surface) {
  double p[3] = {in->o[0], in->o[1], in->o[2]}, d[3] = {in->d[0], in->d[1], in->d[2]};
  int st = RTF_RAY_PASS, where = -1;
  for (size_t i = 0; i < tr->n; i++) {
    st = surface_step(&tr->fwd[i], p, d);
    if (st != RTF_RAY_PASS) {
      where = tr->fwd[i].file_index;
      break;
    }
  }
  if (st == RTF_RAY_PASS) st = output_step(&tr->out, p, d);
  memcpy(out->o, p, sizeof p);
  memcpy(out->d, d, sizeof d);
  if (surface) *surface = where;
  return st;
}

int rtf_tracer_trace_back(const rtf_tracer *tr, const rtf_ray *in, double z_end, rtf_ray *out,
                          int *surface) {
  double p[3] = {in->o[0], in->o[1], in->o[2]}, d[3] = {in->d[0], in->d[1], in->d[2]};
  int st = RTF_RAY_PASS, where = -1;
  for (size_t i = 0; i < tr->n; i++) {
    st = surface_step(&tr->bwd[i], p, d);
    if (st != RTF_RAY_PASS) {
      where = tr->bwd[i].file_index;
      break;
    }
  }
  if (st == RTF_RAY_PASS) {
    if (!(d[2] < 0)) st = RTF_RAY_MISSED_OUTPUT;
    else {
      double t = (z_end - p[2]) / d[2];
      p[0] += t * d[0];
      p[1] += t * d[1];
      p[2] = z_end;
    }
  }
  memcpy(out->o, p, sizeof p);
  memcpy(out->d, d, sizeof d);
  if (surface) *surface = where;
  return st;
}

int trace_surface_step(const tsurf *s, double p[3], double d[3]) { return surface_step(s, p, d); }
int trace_output_step(const rtf_output *o, double p[3], const double d[3]) {
  return output_step(o, p, d);
}

/* Batched trace: blocks of TRACE_BLOCK rays, each run through every surface by
 * the kernels of trace_batch.c (portable) or trace_avx2.c (AVX2 + FMA, where
 * the CPU has both). */
rtf_trace_isa rtf_trace_isa_best(void) {
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return RTF_TRACE_ISA_AVX2;
#endif
  return RTF_TRACE_ISA_PORTABLE;
}

const char *rtf_trace_isa_name(rtf_trace_isa isa) {
  switch (isa) {
  case RTF_TRACE_ISA_AUTO: return "auto";
  case RTF_TRACE_ISA_PORTABLE: return "portable";
  case RTF_TRACE_ISA_AVX2: return "avx2+fma";
  default: return "unknown";
  }
}

int rtf_tracer_trace_batch_isa(const rtf_tracer *tr, rtf_trace_isa isa, const rtf_raybatch *in,
                               rtf_raybatch *out, uint8_t *status, int16_t *surface,
                               rtf_error *err) {
  if (!tr || !in || !out || !status)
    return rtf_error_set(err, RTF_EINVAL, "trace batch: tracer, batches and status are required");
  if (out->n < in->n)
    return rtf_error_set(err, RTF_EINVAL, "trace batch: output batch holds %zu rays, input %zu",
                         out->n, in->n);
  rtf_trace_isa best = rtf_trace_isa_best();
  if (isa == RTF_TRACE_ISA_AUTO) isa = best;
  if (isa != RTF_TRACE_ISA_PORTABLE && isa != RTF_TRACE_ISA_AVX2)
    return rtf_error_set(err, RTF_EINVAL, "trace batch: unknown instruction set %d", (int)isa);
  if (isa == RTF_TRACE_ISA_AVX2 && best != RTF_TRACE_ISA_AVX2)
    return rtf_error_set(err, RTF_EINVAL, "trace batch: this CPU lacks AVX2 or FMA");
  trace_sink k = {out, status, surface};
  for (size_t at = 0; at < in->n; at += TRACE_BLOCK) {
    size_t n = in->n - at < TRACE_BLOCK ? in->n - at : TRACE_BLOCK;
    if (isa == RTF_TRACE_ISA_AVX2) trace_block_avx2(tr, in, at, n, &k);
    else trace_block_portable(tr, in, at, n, &k);
  }
  return RTF_OK;
}

void rtf_tracer_trace_batch(const rtf_tracer *tr, const rtf_raybatch *in, rtf_raybatch *out,
                            uint8_t *status, int16_t *surface) {
  rtf_raybatch o = *out;
  o.n = in->n; /* the historical contract: out holds as many rays as in */
  rtf_tracer_trace_batch_isa(tr, RTF_TRACE_ISA_AUTO, in, &o, status, surface, NULL);
}

static int tracer_map(const void *ctx, const rtf_ray *in, rtf_ray *out) {
  return rtf_tracer_trace((const rtf_tracer *)ctx, in, out, NULL) == RTF_RAY_PASS;
}

void rtf_tracer_mapper(const rtf_tracer *tr, rtf_mapper *m) {
  const rtf_lens *L = tr->lens;
  m->map = tracer_map;
  m->ctx = tr;
  m->input_z = 0;
  m->aperture_z = 0;
  m->aperture_radius = L->surf[L->nsurf - 1].semi_aperture;
  rtf_tracer_mapper_batch(tr, &m->batch);
}
