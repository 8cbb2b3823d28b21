/* asphere.c: even and odd aspheres (asphere.h). The intersection is Newton's method on
 * the height along the ray minus the sag, g(t) = z(t) - sag(r(t)^2), whose
 * start is the exact root on the conic alone; every iterate stays inside the
 * valid aperture 1 - (1 + k) c^2 r^2 >= 0, where the sag is defined. */
#include "asphere.h"
#include "trace.h"

#include <math.h>
#include <string.h>

void rtf_asphere_init(rtf_asphere *s, double c, double k, const double *a, int n) {
  memset(s, 0, sizeof *s);
  s->c = c;
  s->k = k;
  if (n > RTF_ASPHERE_MAX_TERMS) n = RTF_ASPHERE_MAX_TERMS;
  s->nterms = 0;
  for (int i = 0; i < n; i++) {
    s->a[i] = a[i];
    if (a[i] != 0) s->nterms = i + 1;
  }
  s->tol_mm = RTF_ASPHERE_TOL_MM;
  s->max_iter = RTF_ASPHERE_MAX_ITER;
}

void rtf_asphere_set_odd(rtf_asphere *s, const double *b, int n) {
  if (n > RTF_ASPHERE_MAX_ODD) n = RTF_ASPHERE_MAX_ODD;
  memset(s->b, 0, sizeof s->b);
  s->nodd = 0;
  for (int j = 0; j < n; j++) {
    s->b[j] = b[j];
    if (b[j] != 0) s->nodd = j + 1;
  }
}

int rtf_asphere_sag(const rtf_asphere *s, double r2, double *z, double *dz) {
  const double c = s->c;
  double q = 1 - (1 + s->k) * c * c * r2;
  if (!(q >= 0)) return RTF_ASPHERE_OUTSIDE;
  double sq = sqrt(q);
  /* d/du of c u / (1 + sqrt(1 - (1+k) c^2 u)) is c / (2 sqrt(...)), also at k = -1. */
  double zc = c * r2 / (1 + sq), dzc = c == 0 ? 0 : c / (2 * sq);
  /* Horner in u = r^2 for Q(u) = sum a_i u^i and Q'(u); the sag adds u Q(u). */
  double P = 0, dP = 0;
  for (int i = s->nterms - 1; i >= 0; i--) {
    dP = dP * r2 + P;
    P = P * r2 + s->a[i];
  }
  *z = zc + r2 * P;
  if (dz) *dz = dzc + P + r2 * dP;
  if (s->nodd) {
    /* The odd form in r: O(r) = sum b_j r^(j+1) by Horner, and
     * dO/d(r^2) = O'(r) / (2 r) = b[0] / (2 r) + (1/2) sum_(j>=1) (j+1) b_j r^(j-1),
     * the sum kept apart so that it stays finite at the vertex. */
    double r = sqrt(r2), O = 0, E = 0;
    for (int j = s->nodd - 1; j >= 0; j--) O = O * r + s->b[j];
    for (int j = s->nodd - 1; j >= 1; j--) E = E * r + (j + 1) * s->b[j];
    *z += O * r;
    if (dz) *dz += 0.5 * E + (s->b[0] != 0 ? s->b[0] / (2 * r) : 0);
  }
  return RTF_ASPHERE_HIT;
}

double rtf_asphere_paraxial_curvature(const rtf_asphere *s) {
  return s->c + 2 * s->a[0] + 2 * s->b[1];
}

int rtf_asphere_conic_root(const rtf_asphere *s, const double p[3], const double d[3],
                           double *t) {
  const double c = s->c, e = 1 + s->k;
  if (c == 0) {
    if (d[2] == 0) return RTF_ASPHERE_MISSED;
    *t = -p[2] / d[2];
    return RTF_ASPHERE_HIT;
  }
  /* The conic c (x^2 + y^2 + e z^2) - 2 z = 0 along the ray: a t^2 + 2 B t + Cq = 0.
   * As for spheres (trace.c, vertex_root), the root where the quadric's value
   * falls along +z travel (rises along -z) is the vertex-branch crossing; the
   * form without cancellation is used, and the linear one when a = 0 (a
   * paraboloid met parallel to its axis). */
  double a = c * (d[0] * d[0] + d[1] * d[1] + e * d[2] * d[2]);
  double B = c * (p[0] * d[0] + p[1] * d[1] + e * p[2] * d[2]) - d[2];
  double Cq = c * (p[0] * p[0] + p[1] * p[1] + e * p[2] * p[2]) - 2 * p[2];
  double disc = B * B - a * Cq;
  if (!(disc >= 0)) return RTF_ASPHERE_MISSED;
  double sq = sqrt(disc), sg = d[2] < 0 ? -1.0 : 1.0, tt;
  if (sg * B <= 0) tt = Cq / (sg * sq - B);
  else if (a != 0) tt = (-B - sg * sq) / a;
  else tt = -Cq / (2 * B);
  /* The vertex branch: (1 + k) c z < 1 (the sag formula's branch). */
  if (!isfinite(tt) || !(e * c * (p[2] + tt * d[2]) < 1)) return RTF_ASPHERE_MISSED;
  *t = tt;
  return RTF_ASPHERE_HIT;
}

/* g(t) and g'(t) for the ray p + t d; nonzero outside the valid aperture or
 * where the slope is not finite (the aperture's rim for c != 0). */
static int eval_g(const rtf_asphere *s, const double p[3], const double d[3], double t, double *g,
                  double *gp) {
  double x = p[0] + t * d[0], y = p[1] + t * d[1], z = p[2] + t * d[2];
  double S, Su;
  if (rtf_asphere_sag(s, x * x + y * y, &S, &Su)) return 1;
  *g = z - S;
  *gp = d[2] - 2 * Su * (x * d[0] + y * d[1]);
  return !(isfinite(*g) && isfinite(*gp));
}

int rtf_asphere_intersect(const rtf_asphere *s, const double p[3], const double d[3], double *t,
                          int *iters) {
  const double tol = s->tol_mm > 0 ? s->tol_mm : RTF_ASPHERE_TOL_MM;
  const int cap = s->max_iter > 0 ? s->max_iter : RTF_ASPHERE_MAX_ITER;
  double tt;
  if (iters) *iters = 0;
  if (rtf_asphere_conic_root(s, p, d, &tt)) {
    /* Missing the conic does not mean missing the asphere (the terms can
     * flatten it): start on the vertex plane instead. */
    if (d[2] == 0) return RTF_ASPHERE_MISSED;
    tt = -p[2] / d[2];
  }
  double g, gp;
  if (eval_g(s, p, d, tt, &g, &gp)) return RTF_ASPHERE_OUTSIDE;
  for (int it = 1; it <= cap; it++) {
    if (gp == 0) return RTF_ASPHERE_NOCONV;
    double step = g / gp, tn = tt - step, gn, gpn;
    int halved = 0;
    /* A step out of the valid aperture is halved back toward the last
     * iterate; 60 halvings take any step below the tolerance. */
    while (eval_g(s, p, d, tn, &gn, &gpn)) {
      if (++halved > 60) return RTF_ASPHERE_OUTSIDE;
      step *= 0.5;
      tn = tt - step;
    }
    tt = tn;
    g = gn;
    gp = gpn;
    if (iters) *iters = it;
    if (fabs(step) <= tol) {
      /* Steps shrunk only by the rim mean the root lies beyond the aperture. */
      if (halved) return RTF_ASPHERE_OUTSIDE;
      *t = tt;
      return RTF_ASPHERE_HIT;
    }
  }
  return RTF_ASPHERE_NOCONV;
}

void rtf_asphere_normal(const rtf_asphere *s, double x, double y, double n[3]) {
  double S, Su = 0;
  rtf_asphere_sag(s, x * x + y * y, &S, &Su);
  double nx = 2 * Su * x, ny = 2 * Su * y, nz = -1;
  double inv = 1 / sqrt(nx * nx + ny * ny + 1);
  n[0] = nx * inv;
  n[1] = ny * inv;
  n[2] = nz * inv;
}

int rtf_asphere_step(const rtf_asphere *s, double z0, double sa2, double n_in, double n_out,
                     double p[3], double d[3]) {
  double q[3] = {p[0], p[1], p[2] - z0}, t;
  int st = rtf_asphere_intersect(s, q, d, &t, NULL);
  if (st == RTF_ASPHERE_NOCONV) return RTF_RAY_NOCONV;
  if (st == RTF_ASPHERE_OUTSIDE) return RTF_RAY_OUTSIDE;
  if (st != RTF_ASPHERE_HIT) return RTF_RAY_MISSED;
  double x = q[0] + t * d[0], y = q[1] + t * d[1], z = q[2] + t * d[2];
  p[0] = x;
  p[1] = y;
  p[2] = z + z0;
  if (x * x + y * y > sa2) return RTF_RAY_CLIPPED;
  if (n_in == n_out) return RTF_RAY_PASS;
  double nv[3];
  rtf_asphere_normal(s, x, y, nv);
  double ci = nv[0] * d[0] + nv[1] * d[1] + nv[2] * d[2];
  if (ci < 0) {
    for (int i = 0; i < 3; i++) nv[i] = -nv[i];
    ci = -ci;
  }
  /* Snell's law in vector form, as for spheres (trace.c). */
  double eta = n_in / n_out;
  double k = 1 - eta * eta * (1 - ci * ci);
  if (k < 0) return RTF_RAY_TIR;
  double a = sqrt(k) - eta * ci;
  for (int i = 0; i < 3; i++) d[i] = eta * d[i] + a * nv[i];
  double dn = 1 / sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  for (int i = 0; i < 3; i++) d[i] *= dn;
  return RTF_RAY_PASS;
}
