/* trace_batch.c: the batched exact trace in portable C, one block of rays at a
 * time, one kernel per surface kind (trace_impl.h). Rays that stop at a
 * surface are written out at once and compacted out of the block, so later
 * surfaces only see rays still travelling. The results are those of the scalar
 * trace (trace.c) to rounding: the kernels skip what the scalar step spends on
 * generality. The normal of a sphere, n = c (x, y, z) - (0, 0, 1), is already
 * of unit length on the sphere (|n|^2 - 1 = c (c r^2 - 2 z) = 0 there), so
 * a sphere costs two square roots and one division, a plane one of each and
 * the stop one division. A refracted unit vector stays unit to rounding
 * (eta^2 |d_t|^2 + k = 1), so directions are not renormalised: test_trace
 * bounds the drift of |d| by 1e-15 per surface.
 *
 * A stopped ray is left as the scalar trace leaves it: missed, at the previous
 * surface; clipped or totally reflected, at the surface with its incoming
 * direction. */
#include "trace_impl.h"
#include "asphere.h"

#include <math.h>
#include <string.h>

/* Sphere: the vertex-cap root (see vertex_root in trace.c), clip, and with
 * `refract` Snell's law with the unit normal. */
static inline int step_sphere(const tsurf *s, int refract, double p[3], double d[3]) {
  const double c = s->c;
  double px = p[0], py = p[1], pz = p[2] - s->z;
  double B = c * (px * d[0] + py * d[1] + pz * d[2]) - d[2];
  double Cq = c * (px * px + py * py + pz * pz) - 2 * pz;
  double disc = B * B - c * Cq;
  if (disc < 0) return RTF_RAY_MISSED;
  double sq = sqrt(disc);
  double sB = d[2] < 0 ? -B : B, ssq = d[2] < 0 ? -sq : sq;
  double t = sB <= 0 ? Cq / (ssq - B) : -(B + ssq) / c;
  double x = px + t * d[0], y = py + t * d[1], z = pz + t * d[2];
  if (!isfinite(t) || !(c * z < 1)) return RTF_RAY_MISSED;
  p[0] = x;
  p[1] = y;
  p[2] = z + s->z;
  if (x * x + y * y > s->sa2) return RTF_RAY_CLIPPED;
  if (!refract) return RTF_RAY_PASS;
  /* cos i = n.d with the unit normal n = c (x, y, z) - (0, 0, 1) at the
   * point met. */
  double eta = s->eta, ci = c * (x * d[0] + y * d[1] + z * d[2]) - d[2];
  double k = 1 - eta * eta * (1 - ci * ci);
  if (k < 0) return RTF_RAY_TIR;
  /* The normal turned so that cos i > 0: sign(ci) n. */
  double a = copysign(sqrt(k), ci) - eta * ci;
  d[0] = eta * d[0] + a * c * x;
  d[1] = eta * d[1] + a * c * y;
  d[2] = eta * d[2] + a * (c * z - 1);
  return RTF_RAY_PASS;
}

/* Plane z = s->z. With the normal along the axis Snell's law leaves the
 * transverse components scaled by eta and dz' = sign(dz) sqrt(k). */
static inline int step_flat(const tsurf *s, int refract, double p[3], double d[3]) {
  if (d[2] == 0) return RTF_RAY_MISSED;
  double pz = p[2] - s->z, t = -pz / d[2];
  double x = p[0] + t * d[0], y = p[1] + t * d[1];
  p[0] = x;
  p[1] = y;
  p[2] = pz + t * d[2] + s->z;
  if (x * x + y * y > s->sa2) return RTF_RAY_CLIPPED;
  if (!refract) return RTF_RAY_PASS;
  double eta = s->eta;
  double k = 1 - eta * eta * (1 - d[2] * d[2]);
  if (k < 0) return RTF_RAY_TIR;
  d[0] *= eta;
  d[1] *= eta;
  d[2] = copysign(sqrt(k), d[2]);
  return RTF_RAY_PASS;
}

static inline __attribute__((always_inline)) int step_kind(const tsurf *s, tsurf_kind kind,
                                                           double p[3], double d[3]) {
  switch (kind) {
  case TSURF_SPHERE: return step_sphere(s, 1, p, d);
  case TSURF_SPHERE_PASS: return step_sphere(s, 0, p, d);
  case TSURF_FLAT: return step_flat(s, 1, p, d);
  case TSURF_FLAT_PASS: return step_flat(s, 0, p, d);
  default: return trace_surface_step(s, p, d);
  }
}

/* One surface over the block's live rays; `kind` is a constant at each call
 * site, so every kind gets a loop of its own. */
static inline __attribute__((always_inline)) void surface_loop(const tsurf *s, tsurf_kind kind,
                                                               trace_block *b,
                                                               const trace_sink *k) {
  size_t w = 0;
  for (size_t i = 0; i < b->m; i++) {
    double p[3] = {b->x[i], b->y[i], b->z[i]}, d[3] = {b->dx[i], b->dy[i], b->dz[i]};
    int st = step_kind(s, kind, p, d);
    if (st != RTF_RAY_PASS) {
      trace_sink_put(k, b->idx[i], p[0], p[1], p[2], d[0], d[1], d[2], st, s->file_index);
      continue;
    }
    b->x[w] = p[0];
    b->y[w] = p[1];
    b->z[w] = p[2];
    b->dx[w] = d[0];
    b->dy[w] = d[1];
    b->dz[w] = d[2];
    b->idx[w] = b->idx[i];
    w++;
  }
  b->m = w;
}

/* The asphere kernel's arithmetic (as the AVX2 kernel's, trace_avx2.c): with
 * s = sqrt(1 - (1 + k) c^2 r^2), g = N1 / (1 + s) and g' = N2 / s, so a Newton
 * step g / g' = N1 s / ((1 + s) N2) costs one square root and one division;
 * the normal is along (2 S' s x, 2 S' s y, -s) with S' s = c / 2 + (P + r^2 P') s.
 * The step at t for the ray (px, py, pz) + t d in the surface's frame;
 * nonzero where the one-ray step would leave its plain iteration (s = 0 or
 * beyond the valid aperture, g' = 0, anything not finite). */
static inline int asph_step(const rtf_asphere *A, double ec2, double px, double py, double pz,
                            double dx, double dy, double dz, double t, double *step) {
  const double c = A->c;
  double x = px + t * dx, y = py + t * dy, z = pz + t * dz, r2 = x * x + y * y;
  double q = 1 - ec2 * r2;
  if (!(q > 0)) return 1;
  double sq = sqrt(q), s1 = 1 + sq, P = 0, dP = 0;
  for (int i = A->nterms - 1; i >= 0; i--) {
    dP = dP * r2 + P;
    P = P * r2 + A->a[i];
  }
  double xd = x * dx + y * dy;
  double n1 = (z - r2 * P) * s1 - c * r2;
  double n2 = (dz - 2 * (P + r2 * dP) * xd) * sq - c * xd;
  if (n2 == 0) return 1;
  *step = n1 * sq / (s1 * n2);
  return !isfinite(*step);
}

void trace_asphere_portable(const tsurf *s, trace_block *b, const trace_sink *k) {
  const rtf_asphere *A = s->asph;
  const size_t m = b->m;
  const double ec2 = (1 + A->k) * A->c * A->c;
  const double tol = A->tol_mm > 0 ? A->tol_mm : RTF_ASPHERE_TOL_MM;
  const int cap = A->max_iter > 0 ? A->max_iter : RTF_ASPHERE_MAX_ITER;
  const int fast = cap < TRACE_ASPH_FAST_ITER ? cap : TRACE_ASPH_FAST_ITER;
  trace_asph_scratch w;
  size_t nl = 0;
  /* Start: the conic's root, else the vertex plane (rtf_asphere_intersect). */
  for (size_t i = 0; i < m; i++) {
    double p[3] = {b->x[i], b->y[i], b->z[i] - s->z}, d[3] = {b->dx[i], b->dy[i], b->dz[i]}, t;
    w.state[i] = TRACE_ASPH_SCALAR;
    if (rtf_asphere_conic_root(A, p, d, &t)) {
      if (d[2] == 0) continue;
      t = -p[2] / d[2];
    }
    w.t[i] = t;
    w.state[i] = TRACE_ASPH_ITER;
    w.live[nl++] = (uint16_t)i;
  }
  /* Newton, one step per pass for every ray still iterating; a ray whose
   * step is within the tolerance is done at the iterate after that step,
   * which the finish below checks as the one-ray step would. */
  for (int it = 1; it <= fast && nl; it++) {
    size_t nn = 0;
    for (size_t j = 0; j < nl; j++) {
      size_t i = w.live[j];
      double step;
      if (asph_step(A, ec2, b->x[i], b->y[i], b->z[i] - s->z, b->dx[i], b->dy[i], b->dz[i],
                    w.t[i], &step)) {
        w.state[i] = TRACE_ASPH_SCALAR;
        continue;
      }
      w.t[i] -= step;
      if (fabs(step) <= tol) w.state[i] = TRACE_ASPH_DONE;
      else w.live[nn++] = (uint16_t)i;
    }
    nl = nn;
  }
  for (size_t j = 0; j < nl; j++) w.state[w.live[j]] = TRACE_ASPH_SCALAR;
  /* Move, clip, refract (as rtf_asphere_step); compact. */
  size_t out = 0;
  for (size_t i = 0; i < m; i++) {
    double p[3] = {b->x[i], b->y[i], b->z[i]}, d[3] = {b->dx[i], b->dy[i], b->dz[i]};
    int st = RTF_RAY_PASS;
    double t = w.t[i], x = p[0] + t * d[0], y = p[1] + t * d[1], zl = (p[2] - s->z) + t * d[2];
    double r2 = x * x + y * y, q = 1 - ec2 * r2, sq = 0, sus = 0, n1 = 0;
    if (w.state[i] == TRACE_ASPH_DONE && q > 0) {
      double P = 0, dP = 0;
      for (int l = A->nterms - 1; l >= 0; l--) {
        dP = dP * r2 + P;
        P = P * r2 + A->a[l];
      }
      sq = sqrt(q);
      sus = 0.5 * A->c + (P + r2 * dP) * sq;
      n1 = (zl - r2 * P) * (1 + sq) - A->c * r2;
    }
    if (w.state[i] != TRACE_ASPH_DONE || !(q > 0) || !isfinite(n1 + sus)) {
      st = rtf_asphere_step(A, s->z, s->sa2, s->n_in, s->n_out, p, d);
    } else {
      p[0] = x;
      p[1] = y;
      p[2] = zl + s->z;
      if (r2 > s->sa2) st = RTF_RAY_CLIPPED;
      else if (s->n_in != s->n_out) {
        double nx = 2 * sus * x, ny = 2 * sus * y;
        double inv = 1 / sqrt(nx * nx + ny * ny + q), nv[3] = {nx * inv, ny * inv, -sq * inv};
        double ci = nv[0] * d[0] + nv[1] * d[1] + nv[2] * d[2];
        double eta = s->eta, kk = 1 - eta * eta * (1 - ci * ci);
        if (kk < 0) st = RTF_RAY_TIR;
        else {
          /* The normal turned so that cos i > 0; unit, so d stays unit to
           * rounding without renormalising (as for spheres). */
          double a = copysign(sqrt(kk), ci) - eta * ci;
          for (int l = 0; l < 3; l++) d[l] = eta * d[l] + a * nv[l];
        }
      }
    }
    if (st != RTF_RAY_PASS) {
      trace_sink_put(k, b->idx[i], p[0], p[1], p[2], d[0], d[1], d[2], st, s->file_index);
      continue;
    }
    b->x[out] = p[0];
    b->y[out] = p[1];
    b->z[out] = p[2];
    b->dx[out] = d[0];
    b->dy[out] = d[1];
    b->dz[out] = d[2];
    b->idx[out] = b->idx[i];
    out++;
  }
  b->m = out;
}

void trace_surface_portable(const tsurf *s, trace_block *b, const trace_sink *k) {
  switch (s->kind) {
  case TSURF_ASPHERE: trace_asphere_portable(s, b, k); break;
  case TSURF_SPHERE: surface_loop(s, TSURF_SPHERE, b, k); break;
  case TSURF_SPHERE_PASS: surface_loop(s, TSURF_SPHERE_PASS, b, k); break;
  case TSURF_FLAT: surface_loop(s, TSURF_FLAT, b, k); break;
  case TSURF_FLAT_PASS: surface_loop(s, TSURF_FLAT_PASS, b, k); break;
  default: surface_loop(s, TSURF_GENERIC, b, k); break;
  }
}

void trace_block_portable(const rtf_tracer *tr, const rtf_raybatch *in, size_t at, size_t n,
                          const trace_sink *k) {
  trace_block b;
  memcpy(b.x, in->ox + at, n * sizeof(double));
  memcpy(b.y, in->oy + at, n * sizeof(double));
  memcpy(b.z, in->oz + at, n * sizeof(double));
  memcpy(b.dx, in->dx + at, n * sizeof(double));
  memcpy(b.dy, in->dy + at, n * sizeof(double));
  memcpy(b.dz, in->dz + at, n * sizeof(double));
  for (size_t i = 0; i < n; i++) b.idx[i] = (int64_t)(at + i);
  b.m = n;
  for (size_t j = 0; j < tr->n && b.m; j++) trace_surface_portable(&tr->fwd[j], &b, k);
  for (size_t i = 0; i < b.m; i++) {
    double p[3] = {b.x[i], b.y[i], b.z[i]}, d[3] = {b.dx[i], b.dy[i], b.dz[i]};
    int st = trace_output_step(&tr->out, p, d);
    trace_sink_put(k, b.idx[i], p[0], p[1], p[2], d[0], d[1], d[2], st, -1);
  }
}
