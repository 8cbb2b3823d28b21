/* test_asphere.c: even aspheres and the exact tracer on them, against
 * independent references: the conics that image without aberration (an
 * ellipsoid of eccentricity 1/n, a hyperboloid of eccentricity n), a
 * bisection root of a separately written sag on random rays, finite-difference
 * normals, the thick-lens formula with the r^2 term in the curvature, a
 * near-axis real ray for the focal length, and the scalar trace for the batch. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "rtf.h"
#include "tcheck.h"

static void unit(double d[3]) {
  double n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  for (int i = 0; i < 3; i++) d[i] /= n;
}

/* Distance from point f to the line o + t d (d unit). */
static double line_distance(const double o[3], const double d[3], const double f[3]) {
  double w[3] = {f[0] - o[0], f[1] - o[1], f[2] - o[2]};
  double c[3] = {w[1] * d[2] - w[2] * d[1], w[2] * d[0] - w[0] * d[2], w[0] * d[1] - w[1] * d[0]};
  return sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
}

static rtf_tracer *tracer(const rtf_lens *L) {
  rtf_tracer *t;
  rtf_error e;
  ck_assert_msg(rtf_tracer_new(L, 550, NULL, &t, &e) == RTF_OK, "%s", e.msg);
  return t;
}

/* Collimated light in air onto the ellipsoid k = -1/n^2 (vertex radius R,
 * convex toward the scene) refracts into glass of index n through the far
 * focus, at n R / (n - 1) behind the vertex, exactly (Descartes' ovoid for an
 * object at infinity). With k = 0 (a sphere) the same rays miss the focus by
 * the spherical aberration, so the test can fail. */
static double ellipsoid_worst(double k) {
  const double n = 1.5, R = 20, T = 70;
  rtf_surface s[2] = {
      {.radius = R, .thickness = T, .ior = n, .semi_aperture = 15, .conic = k},
      {.radius = 0, .thickness = 10, .ior = 0, .semi_aperture = 30},
  };
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_new(s, 2, "ellipsoid", &L, &e) == RTF_OK, "%s", e.msg);
  rtf_tracer *t = tracer(L);
  const double F[3] = {0, 0, T - n * R / (n - 1)};
  rtf_rng g;
  rtf_rng_seed(&g, 11, 0);
  double worst = 0;
  for (int i = 0; i < 2000; i++) {
    double h = 14.9 * sqrt(rtf_rng_uniform(&g)), ph = 2 * M_PI * rtf_rng_uniform(&g);
    rtf_ray in = {{h * cos(ph), h * sin(ph), T + 5}, {0, 0, -1}}, out;
    ck_assert_int_eq(rtf_tracer_trace_back(t, &in, -1, &out, NULL), RTF_RAY_PASS);
    worst = fmax(worst, line_distance(out.o, out.d, F));
  }
  rtf_tracer_free(t);
  rtf_lens_free(L);
  return worst;
}

START_TEST(ellipsoid_focuses_collimated_light) {
  /* 1e-9 mm: the closed form is exact; rounding over a 75 mm path is ~1e-13. */
  ck_assert_double_le(ellipsoid_worst(-1 / (1.5 * 1.5)), 1e-9);
  /* The sphere at 0.75 of its aperture has millimetres of aberration here. */
  ck_assert_double_ge(ellipsoid_worst(0), 1e-2);
}
END_TEST

/* The plano-hyperbolic lens: a hyperboloid of eccentricity n (k = -n^2),
 * convex toward the sensor, in glass of index n behind a flat stop face.
 * Light from its outer focus at |R| / (n - 1) in front of the vertex (on the
 * sensor side) leaves the hyperboloid parallel to the axis and crosses the
 * flat face undeviated. Checked against the hit point solved here in long
 * double from the conic's implicit equation. */
START_TEST(plano_hyperbolic_collimates) {
  const double n = 1.5, R = -20, T = 5;
  rtf_surface s[2] = {
      {.radius = 0, .thickness = T, .ior = n, .semi_aperture = 12},
      {.radius = R, .thickness = 50, .ior = 1, .semi_aperture = 12, .conic = -n * n},
  };
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_new(s, 2, "planohyperbolic", &L, &e) == RTF_OK, "%s", e.msg);
  rtf_tracer *t = tracer(L);
  const double f = fabs(R) / (n - 1);
  rtf_rng g;
  rtf_rng_seed(&g, 12, 0);
  double worst_pos = 0, worst_dir = 0;
  for (int i = 0; i < 2000; i++) {
    /* Directions filling the aperture: up to 14 degrees off the axis. */
    double th = 0.24 * sqrt(rtf_rng_uniform(&g)), ph = 2 * M_PI * rtf_rng_uniform(&g);
    rtf_ray in = {{0, 0, -f}, {sin(th) * cos(ph), sin(th) * sin(ph), cos(th)}}, out;
    int st = rtf_tracer_trace(t, &in, &out, NULL);
    /* Hit point on c (x^2 + y^2 + (1+k) z^2) - 2 z = 0, lens frame (z toward the
     * scene, c = -1/R there), vertex at 0: the ray from (0,0,-f) with unit u
     * has rho = t sin(th), z = -f + t cos(th). */
    long double c = -1.0L / R, e1 = 1 - (long double)n * n, st_ = sinl(th), ct = cosl(th);
    long double A = c * (st_ * st_ + e1 * ct * ct), B = c * (e1 * -f * ct) - ct;
    long double C = c * e1 * f * f + 2 * f;
    /* Of the two roots the one on the vertex sheet, (1 + k) c z < 1: the focus
     * lies beyond the other sheet (vertex at z = 2 / ((1 + k) c) = -32 mm). */
    long double r1 = (-B - sqrtl(B * B - A * C)) / A, r2 = (-B + sqrtl(B * B - A * C)) / A;
    long double tt = e1 * c * (-f + r1 * ct) < 1 ? r1 : r2;
    ck_assert(e1 * c * (-f + tt * ct) < 1);
    double hx = (double)(tt * st_) * cos(ph), hy = (double)(tt * st_) * sin(ph);
    if (hx * hx + hy * hy > 12 * 12) {
      ck_assert_int_ne(st, RTF_RAY_PASS);
      continue;
    }
    ck_assert_int_eq(st, RTF_RAY_PASS);
    worst_pos = fmax(worst_pos, hypot(out.o[0] - hx, out.o[1] - hy));
    worst_dir = fmax(worst_dir, hypot(out.d[0], out.d[1]));
  }
  /* 1e-9 mm and 1e-12 rad: exact optics, double rounding on a 60 mm path. */
  ck_assert_double_le(worst_pos, 1e-9);
  ck_assert_double_le(worst_dir, 1e-12);
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

/* A sag written independently of lib/asphere.c (direct powers). */
typedef struct {
  double c, k, a[6];
  double b[10]; /* odd form: b[j] r^(j+1) */
} tsag;
static double sag_ref(const tsag *s, double r2) {
  double q = 1 - (1 + s->k) * s->c * s->c * r2;
  double z = s->c * r2 / (1 + sqrt(q));
  for (int i = 0; i < 6; i++) z += s->a[i] * pow(r2, i + 1);
  for (int j = 0; j < 10; j++) z += s->b[j] * pow(sqrt(r2), j + 1);
  return z;
}

static const tsag surfs[] = {
    /* A strong phone-lens-like front surface: R 1.8 mm, conic, six terms. */
    {1 / 1.8, -1.2, {0, 2e-2, -1.5e-2, 8e-3, -2e-3, 2e-4}, {0}},
    /* A weak, oblate, flattening-at-the-rim surface with an r^2 term. */
    {-1 / 25.0, 0.8, {1e-3, -3e-5, 4e-7, 0, 0, 0}, {0}},
    /* A plano base carried entirely by its terms. */
    {0, 0, {-5e-3, 1e-4, 0, 0, 0, 0}, {0}},
    /* Odd aspheres (ODDASPH): the first surface of the US 7,535,658 phone
     * lens, r^3 .. r^10 (lenses/us7535658.json); */
    {1 / 1.962, 1.153, {0},
     {0, 0, -1.895e-2, 2.426e-2, -5.123e-2, 8.371e-4, 7.850e-3, 4.091e-3, -7.732e-3, -4.265e-3}},
    /* a weak base with an r^2, an r^3 and an r^5 term and no conic. */
    {-1 / 12.0, 0, {0}, {0, 4e-3, -6e-4, 0, 2e-6, 0, 0, 0, 0, 0}},
};
static const double surf_sa[] = {1.2, 8, 6, 0.9, 5};

START_TEST(newton_matches_bisection) {
  const tsag *S = &surfs[_i];
  const double sa = surf_sa[_i];
  rtf_asphere A;
  rtf_asphere_init(&A, S->c, S->k, S->a, 6);
  rtf_asphere_set_odd(&A, S->b, 10);
  rtf_rng g;
  rtf_rng_seed(&g, 100 + (uint64_t)_i, 0);
  int compared = 0;
  double worst = 0, worst_n = 0;
  for (int i = 0; i < 3000; i++) {
    /* A ray through a random point of the aperture disc, from either side. */
    double h = 0.98 * sa * sqrt(rtf_rng_uniform(&g)), ph = 2 * M_PI * rtf_rng_uniform(&g);
    double tx = h * cos(ph), ty = h * sin(ph), tz = sag_ref(S, h * h);
    double d[3] = {0.4 * (rtf_rng_uniform(&g) - 0.5), 0.4 * (rtf_rng_uniform(&g) - 0.5), 1};
    if (i % 2) d[2] = -1;
    unit(d);
    double back = 3 + 2 * rtf_rng_uniform(&g);
    double p[3] = {tx - back * d[0], ty - back * d[1], tz - back * d[2]};
    /* Reference: scan g(t) on [0, 2 back] for sign changes inside the aperture,
     * then bisect the one there is to the last bit. */
    const int M = 4000;
    double lo = NAN, hi = NAN, prev = NAN, tprev = 0;
    int changes = 0;
    for (int j = 0; j <= M; j++) {
      double t = 2 * back * j / M;
      double x = p[0] + t * d[0], y = p[1] + t * d[1], z = p[2] + t * d[2];
      double r2 = x * x + y * y;
      double q = 1 - (1 + S->k) * S->c * S->c * r2;
      if (r2 > sa * sa || q < 0) {
        prev = NAN;
        continue;
      }
      double gv = z - sag_ref(S, r2);
      if (!isnan(prev) && (prev <= 0) != (gv <= 0)) {
        changes++;
        lo = tprev;
        hi = t;
      }
      prev = gv;
      tprev = t;
    }
    if (changes != 1) continue;
    for (int j = 0; j < 200; j++) {
      double m = 0.5 * (lo + hi);
      double gl = p[2] + lo * d[2] -
                  sag_ref(S, pow(p[0] + lo * d[0], 2) + pow(p[1] + lo * d[1], 2));
      double gm = p[2] + m * d[2] - sag_ref(S, pow(p[0] + m * d[0], 2) + pow(p[1] + m * d[1], 2));
      if ((gl <= 0) == (gm <= 0)) lo = m;
      else hi = m;
    }
    double tref = 0.5 * (lo + hi), t;
    int iters;
    ck_assert_int_eq(rtf_asphere_intersect(&A, p, d, &t, &iters), RTF_ASPHERE_HIT);
    ck_assert_int_le(iters, 12);
    worst = fmax(worst, fabs(t - tref));
    /* The normal against central differences of the reference sag: with a
     * step of 1e-5 mm the truncation error is ~1e-10 relative. */
    double x = p[0] + t * d[0], y = p[1] + t * d[1], nv[3], e = 1e-5;
    rtf_asphere_normal(&A, x, y, nv);
    double zx = (sag_ref(S, pow(x + e, 2) + y * y) - sag_ref(S, pow(x - e, 2) + y * y)) / (2 * e);
    double zy = (sag_ref(S, x * x + pow(y + e, 2)) - sag_ref(S, x * x + pow(y - e, 2))) / (2 * e);
    double m[3] = {zx, zy, -1};
    unit(m);
    for (int k = 0; k < 3; k++) worst_n = fmax(worst_n, fabs(nv[k] - m[k]));
    compared++;
  }
  /* Nearly every ray has one crossing in the aperture. */
  ck_assert_int_ge(compared, 2500);
  /* 1e-9 mm: the bound; Newton's tolerance is 1e-12 mm. */
  ck_assert_double_le(worst, 1e-9);
  /* 1e-7: central-difference truncation and cancellation at e = 1e-5 mm. */
  ck_assert_double_le(worst_n, 1e-7);
}
END_TEST

START_TEST(refraction_obeys_snell_on_asphere) {
  /* One asphere between air and glass: at the traced point the ray obeys
   * n1 (d x m) = n2 (d' x m) with m the finite-difference normal. */
  const tsag *S = &surfs[0];
  rtf_surface s[2] = {
      {.radius = 1 / S->c, .thickness = 1, .ior = 1.54, .semi_aperture = 1.2, .conic = S->k},
      {.radius = 0, .thickness = 1, .ior = 0, .semi_aperture = 3},
  };
  for (int i = 0; i < 6; i++) s[0].asph[i] = S->a[i];
  rtf_lens *L;
  ck_assert_int_eq(rtf_lens_new(s, 2, "one", &L, NULL), RTF_OK);
  rtf_output front = {RTF_OUTPUT_FRONT, 0, 0};
  rtf_tracer *t;
  ck_assert_int_eq(rtf_tracer_new(L, 550, &front, &t, NULL), RTF_OK);
  rtf_rng g;
  rtf_rng_seed(&g, 5, 0);
  for (int i = 0; i < 200; i++) {
    rtf_ray in = {{0.6 * (rtf_rng_uniform(&g) - 0.5), 0.6 * (rtf_rng_uniform(&g) - 0.5), -0.5},
                  {0.3 * (rtf_rng_uniform(&g) - 0.5), 0.3 * (rtf_rng_uniform(&g) - 0.5), 1}},
            out;
    unit(in.d);
    ck_assert_int_eq(rtf_tracer_trace(t, &in, &out, NULL), RTF_RAY_PASS);
    /* Lens frame: vertex at z = 1, sag toward the sensor (-z). */
    double x = out.o[0], y = out.o[1], r2 = x * x + y * y, e = 1e-5;
    ck_assert_double_eq_tol(out.o[2], 1 - sag_ref(S, r2), 1e-12);
    double zx = (sag_ref(S, pow(x + e, 2) + y * y) - sag_ref(S, pow(x - e, 2) + y * y)) / (2 * e);
    double zy = (sag_ref(S, x * x + pow(y + e, 2)) - sag_ref(S, x * x + pow(y - e, 2))) / (2 * e);
    double m[3] = {-zx, -zy, -1};
    unit(m);
    double a[3] = {in.d[1] * m[2] - in.d[2] * m[1], in.d[2] * m[0] - in.d[0] * m[2],
                   in.d[0] * m[1] - in.d[1] * m[0]};
    double b[3] = {out.d[1] * m[2] - out.d[2] * m[1], out.d[2] * m[0] - out.d[0] * m[2],
                   out.d[0] * m[1] - out.d[1] * m[0]};
    /* 1e-8: the finite-difference normal's error (see newton_matches_bisection). */
    for (int k = 0; k < 3; k++) ck_assert_double_eq_tol(1.54 * a[k], 1.0 * b[k], 1e-8);
  }
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

/* An aspheric singlet: conic front with r^2 and r^4 terms, r^2 term at the back. */
static rtf_lens *asph_singlet(void) {
  rtf_surface s[3] = {
      {.radius = 0, .thickness = 1, .ior = 0, .semi_aperture = 3},
      {.radius = 30, .thickness = 5, .ior = 1.6, .semi_aperture = 6, .conic = -0.5,
       .asph = {2e-3, 1e-5}},
      {.radius = -50, .thickness = 40, .ior = 1, .semi_aperture = 6, .asph = {-1e-3, 0, 2e-7}},
  };
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_new(s, 3, "asph", &L, &e) == RTF_OK, "%s", e.msg);
  return L;
}

START_TEST(paraxial_efl_of_asphere) {
  rtf_lens *L = asph_singlet();
  rtf_paraxial p;
  ck_assert_int_eq(rtf_lens_paraxial(L, 550, &p, NULL), RTF_OK);
  /* Thick lens with the paraxial curvatures c + 2 a1. */
  const double n = 1.6, d = 5, c1 = 1 / 30.0 + 2 * 2e-3, c2 = -1 / 50.0 - 2 * 1e-3;
  double P = (n - 1) * (c1 - c2 + (n - 1) * d * c1 * c2 / n);
  /* 1e-12 relative: the same arithmetic in a different order. */
  ck_assert_double_eq_tol(p.efl_mm, 1 / P, 1e-12 / P);
  /* A near-axis real ray knows nothing of the paraxial rule: h = 1e-3 mm gives
   * aberrations of order h^2 / R^2 ~ 1e-9 relative; 1e-6 leaves margin. */
  rtf_tracer *t = tracer(L);
  double h = 1e-3;
  rtf_ray in = {{0, h, L->thickness + 1}, {0, 0, -1}}, out;
  ck_assert_int_eq(rtf_tracer_trace_back(t, &in, -1, &out, NULL), RTF_RAY_PASS);
  ck_assert_double_eq_tol(h / -out.d[1], p.efl_mm, 1e-6 * p.efl_mm);
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

static rtf_lens *load_shipped(const char *name) {
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_load(name, &L, &e) == RTF_OK, "%s", e.msg);
  return L;
}

/* A lens whose rays leave the batch kernels' fast path often: a strong
 * phone-lens-like front surface (surfs[0] above, at 1.5x its terms) where
 * rays far off the axis need many Newton steps, then a prolate ellipsoid
 * (k = 1, rim at r = 1/sqrt(2 c^2) = 1.414 mm) with its semi-aperture almost
 * at the rim, which wide rays from the sensor side meet beyond the valid
 * aperture or only after halved steps. */
static rtf_lens *asph_rim(void) {
  rtf_surface s[3] = {
      {.radius = 0, .thickness = 0.5, .ior = 0, .semi_aperture = 1.3},
      {.radius = 1.8, .thickness = 1.2, .ior = 1.55, .semi_aperture = 1.2, .conic = -1.2,
       .asph = {0, 3e-2, -2.25e-2, 1.2e-2, -3e-3, 3e-4}},
      {.radius = -2, .thickness = 3, .ior = 1, .semi_aperture = 1.41, .conic = 1},
  };
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_new(s, 3, "asph-rim", &L, &e) == RTF_OK, "%s", e.msg);
  return L;
}

START_TEST(batch_equals_scalar_on_asphere) {
  /* The batched kernels (portable and, where the CPU has it, AVX2) against the
   * scalar trace ray by ray on three aspheric lenses: the same status and
   * failing surface for every ray, and every ray (passing: on the output
   * plane; stopped: where the scalar trace leaves it) within 1e-12 mm and
   * 1e-12 in the direction cosines. Both kernels rearrange the one-ray
   * step's arithmetic (one division per Newton step, no renormalisation; the
   * AVX2 one with fused multiply-adds) for a few ulps per surface over paths
   * of at most ~50 mm, near 1e-14 mm. Rays that leave the fast
   * path (beyond the rim, halved steps, slow convergence) are retraced by the
   * one-ray step: the rim lens makes sure there are such rays. */
  rtf_lens *L = _i == 0 ? asph_singlet() : _i == 1 ? load_shipped("phone-asph-test") : asph_rim();
  rtf_tracer *t = tracer(L);
  enum { N = 1031 }; /* neither a multiple of the block (256) nor of the vector width */
  static double buf[12][N];
  rtf_raybatch in = {N, buf[0], buf[1], buf[2], buf[3], buf[4], buf[5]};
  rtf_raybatch out = {N, buf[6], buf[7], buf[8], buf[9], buf[10], buf[11]};
  static uint8_t st[N];
  static int16_t sf[N];
  double sa = L->surf[L->nsurf - 1].semi_aperture;
  rtf_rng g;
  rtf_rng_seed(&g, 9 + (uint64_t)_i, 0);
  for (int i = 0; i < N; i++) {
    double w = i % 2 ? 1.2 : 0.6; /* a wide half, many stopped; a narrower one */
    double d[3] = {w * (rtf_rng_uniform(&g) - 0.5), w * (rtf_rng_uniform(&g) - 0.5), 1};
    if (i % 53 == 7) d[2] = -1; /* travelling away from the lens */
    if (i % 53 == 30) d[2] = 0; /* across the axis */
    unit(d);
    in.ox[i] = 2.4 * w * sa * (rtf_rng_uniform(&g) - 0.5);
    in.oy[i] = 2.4 * w * sa * (rtf_rng_uniform(&g) - 0.5);
    in.oz[i] = -0.3 * sa;
    in.dx[i] = d[0];
    in.dy[i] = d[1];
    in.dz[i] = d[2];
  }
  rtf_trace_isa isas[2] = {RTF_TRACE_ISA_PORTABLE, RTF_TRACE_ISA_AVX2};
  int nisa = rtf_trace_isa_best() == RTF_TRACE_ISA_AVX2 ? 2 : 1;
  for (int k = 0; k < nisa; k++) {
    const char *isa = rtf_trace_isa_name(isas[k]);
    rtf_error e;
    ck_assert_msg(rtf_tracer_trace_batch_isa(t, isas[k], &in, &out, st, sf, &e) == RTF_OK, "%s",
                  e.msg);
    int count[8] = {0};
    for (int i = 0; i < N; i++) {
      rtf_ray r = {{in.ox[i], in.oy[i], in.oz[i]}, {in.dx[i], in.dy[i], in.dz[i]}}, o;
      int s;
      int s0 = rtf_tracer_trace(t, &r, &o, &s);
      ck_assert_msg(st[i] == s0, "%s, %s ray %d: status %d, scalar %d", L->name, isa, i, st[i], s0);
      ck_assert_int_eq(s, sf[i]);
      count[s0]++;
      double bp[3] = {out.ox[i], out.oy[i], out.oz[i]}, bd[3] = {out.dx[i], out.dy[i], out.dz[i]};
      for (int j = 0; j < 3; j++) {
        ck_assert_msg(fabs(bp[j] - o.o[j]) <= 1e-12, "%s, %s ray %d (%s): position %.3g mm off",
                      L->name, isa, i, rtf_ray_status_name(s0), fabs(bp[j] - o.o[j]));
        ck_assert_msg(fabs(bd[j] - o.d[j]) <= 1e-12, "%s, %s ray %d (%s): direction %.3g off",
                      L->name, isa, i, rtf_ray_status_name(s0), fabs(bd[j] - o.d[j]));
      }
    }
    ck_assert_int_gt(count[RTF_RAY_PASS], N / 10);
    ck_assert_int_gt(count[RTF_RAY_CLIPPED] + count[RTF_RAY_MISSED], 20);
    if (_i == 2) ck_assert_int_gt(count[RTF_RAY_OUTSIDE], 5);
  }
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

START_TEST(failure_reasons_on_asphere) {
  /* A prolate ellipsoid's valid aperture ends at 1/sqrt((1+k) c^2): a ray
   * aimed past it is missed, not traced on an invented surface. */
  rtf_asphere A;
  rtf_asphere_init(&A, 0.5, 1.0, NULL, 0); /* rim at r = 1/sqrt(2 * 0.25) = 1.414 */
  double p[3] = {3, 0, -1}, d[3] = {0, 0, 1}, t;
  ck_assert_int_ne(rtf_asphere_intersect(&A, p, d, &t, NULL), RTF_ASPHERE_HIT);
  double z;
  ck_assert_int_eq(rtf_asphere_sag(&A, 3 * 3, &z, NULL), RTF_ASPHERE_OUTSIDE);
  /* An iteration cap of 1 cannot converge from the conic start on a surface
   * with large terms: RTF_ASPHERE_NOCONV, and the tracer's status for it. */
  double a[2] = {0, 0.3};
  rtf_asphere_init(&A, 0.5, 0, a, 2);
  A.max_iter = 1;
  double p2[3] = {0.8, 0.3, -1};
  ck_assert_int_eq(rtf_asphere_intersect(&A, p2, d, &t, NULL), RTF_ASPHERE_NOCONV);
  double q[3] = {0.8, 0.3, -1}, dd[3] = {0, 0, 1};
  ck_assert_int_eq(rtf_asphere_step(&A, 0, 4, 1, 1.5, q, dd), RTF_RAY_NOCONV);
  ck_assert_str_eq(rtf_ray_status_name(RTF_RAY_NOCONV), "asphere intersection did not converge");
  /* A ray at r = 3 on the prolate ellipsoid above (rim 1.414) through the
   * tracer's step: beyond the valid aperture, by name. */
  rtf_asphere P;
  rtf_asphere_init(&P, 0.5, 1.0, NULL, 0);
  double q3[3] = {3, 0, -1}, d3[3] = {0, 0, 1};
  ck_assert_int_eq(rtf_asphere_step(&P, 0, 100, 1, 1.5, q3, d3), RTF_RAY_OUTSIDE);
  ck_assert_str_eq(rtf_ray_status_name(RTF_RAY_OUTSIDE), "beyond the asphere's valid aperture");
  /* The lens refuses a semi-aperture beyond the conic's rim, naming both. */
  rtf_surface s[2] = {
      {.radius = 2, .thickness = 1, .ior = 1.5, .semi_aperture = 1.5, .conic = 1},
      {.radius = 0, .thickness = 1, .ior = 0, .semi_aperture = 1},
  };
  rtf_lens *L;
  rtf_error e;
  ck_assert_int_eq(rtf_lens_new(s, 2, "rim", &L, &e), RTF_EINVAL);
  ck_assert_msg(strstr(e.msg, "semi_aperture 1.5 exceeds the conic's aperture 1.41421"), "%s",
                e.msg);
  /* The stop cannot be aspheric. */
  s[0].conic = 0;
  s[1].asph[1] = 1e-3;
  ck_assert_int_eq(rtf_lens_new(s, 2, "stop", &L, &e), RTF_EINVAL);
  ck_assert_msg(strstr(e.msg, "the stop (radius 0) cannot have a conic or aspheric terms"), "%s",
                e.msg);
}
END_TEST

START_TEST(json_keys_round_trip) {
  rtf_lens *L = asph_singlet();
  char path[] = "/tmp/rtf-asph-XXXXXX";
  int fd = mkstemp(path);
  ck_assert_int_ge(fd, 0);
  close(fd);
  rtf_error e;
  ck_assert_msg(rtf_lens_write_json(L, path, &e) == RTF_OK, "%s", e.msg);
  rtf_lens *M;
  ck_assert_msg(rtf_lens_load(path, &M, &e) == RTF_OK, "%s", e.msg);
  ck_assert_uint_eq(M->nsurf, L->nsurf);
  for (size_t i = 0; i < L->nsurf; i++) {
    /* Written with 17 digits: read back bit for bit. */
    ck_assert(M->surf[i].radius == L->surf[i].radius);
    ck_assert(M->surf[i].conic == L->surf[i].conic);
    ck_assert(memcmp(M->surf[i].asph, L->surf[i].asph, sizeof L->surf[i].asph) == 0);
    ck_assert(M->surf[i].ior == L->surf[i].ior);
  }
  rtf_lens_free(M);
  rtf_lens_free(L);
  remove(path);
  /* Keys an aspheric file might use under another name are refused, not
   * ignored; bad values are refused with the surface named. */
  static const struct {
    const char *json, *msg;
  } bad[] = {
      {"{\"surfaces\":[{\"radius\":10,\"thickness\":1,\"ior\":1.5,\"semi_aperture\":2,"
       "\"conicConstant\":-1},{\"radius\":0,\"thickness\":1,\"ior\":0,\"semi_aperture\":1}]}",
       "t.json: surfaces[0]: unknown key \"conicConstant\" (aspheres take \"conic\", "
       "\"aspheric\" and \"odd_aspheric\", lenses/README.md)"},
      {"{\"surfaces\":[{\"radius\":10,\"thickness\":1,\"ior\":1.5,\"semi_aperture\":2,"
       "\"odd_aspheric\":[1,2,3,4,5,6,7,8,9,10,11]},{\"radius\":0,\"thickness\":1,\"ior\":0,"
       "\"semi_aperture\":1}]}",
       "t.json: surfaces[0].odd_aspheric: 11 coefficients, at most 10 (r^1 .. r^10)"},
      {"{\"surfaces\":[{\"radius\":10,\"thickness\":1,\"ior\":1.5,\"semi_aperture\":2,"
       "\"aspheric\":[0,\"x\"]},{\"radius\":0,\"thickness\":1,\"ior\":0,\"semi_aperture\":1}]}",
       "t.json: surfaces[0].aspheric[1]: not a number"},
      {"{\"surfaces\":[{\"radius\":10,\"thickness\":1,\"ior\":1.5,\"semi_aperture\":2,"
       "\"aspheric\":0.1},{\"radius\":0,\"thickness\":1,\"ior\":0,\"semi_aperture\":1}]}",
       "t.json: surfaces[0].aspheric: not an array"},
      {"{\"surfaces\":[{\"radius\":10,\"thickness\":1,\"ior\":1.5,\"semi_aperture\":2,"
       "\"aspheric\":[1,2,3,4,5,6,7,8,9]},{\"radius\":0,\"thickness\":1,\"ior\":0,"
       "\"semi_aperture\":1}]}",
       "t.json: surfaces[0].aspheric: 9 coefficients, at most 8 (r^2 .. r^16)"},
      {"{\"surfaces\":[{\"radius\":10,\"thickness\":1,\"ior\":1.5,\"semi_aperture\":2,"
       "\"conic\":\"a\"},{\"radius\":0,\"thickness\":1,\"ior\":0,\"semi_aperture\":1}]}",
       "t.json: surfaces[0].conic: not a number"},
  };
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    rtf_lens *X = NULL;
    ck_assert_int_eq(rtf_lens_parse_json(bad[i].json, strlen(bad[i].json), "t.json", &X, &e),
                     RTF_EPARSE);
    ck_assert_ptr_null(X);
    ck_assert_str_eq(e.msg, bad[i].msg);
  }
}
END_TEST

/* The odd form's sag against the direct-power reference (sag_ref) and its
 * slope dz/d(r^2) against central differences of that reference; and the
 * closed form of a pure odd term, b r^n, whose slope is n b r^(n-2) / 2. */
START_TEST(odd_sag_and_slope) {
  const tsag *S = &surfs[_i];
  const double sa = surf_sa[_i];
  rtf_asphere A;
  rtf_asphere_init(&A, S->c, S->k, S->a, 6);
  rtf_asphere_set_odd(&A, S->b, 10);
  double worst_z = 0, worst_d = 0;
  for (int i = 0; i <= 400; i++) {
    double r = sa * i / 400.0, z, dz, e = 1e-5 * sa;
    ck_assert_int_eq(rtf_asphere_sag(&A, r * r, &z, &dz), RTF_ASPHERE_HIT);
    worst_z = fmax(worst_z, fabs(z - sag_ref(S, r * r)));
    /* d/du by central differences in u = r^2 (one-sided at the vertex). */
    double u = r * r, h = 2 * r * e > 1e-10 ? 2 * r * e : 1e-10;
    double fd = u > h ? (sag_ref(S, u + h) - sag_ref(S, u - h)) / (2 * h)
                      : (sag_ref(S, u + h) - sag_ref(S, u)) / h;
    worst_d = fmax(worst_d, fabs(dz - fd));
  }
  /* 1e-13 mm: two summation orders of the same sag, sub-mm values. */
  ck_assert_double_le(worst_z, 1e-13);
  /* 1e-6 mm^-1: difference truncation (step 1e-5 of the aperture; one-sided
   * near the vertex, where the r^3 term's slope is not smooth in u). */
  ck_assert_double_le(worst_d, 1e-6);
  /* Closed form: z = b r^n alone, dz/du = n b r^(n-2) / 2. */
  for (int n = 2; n <= 10; n++) {
    double b[10] = {0}, z, dz, r = 0.7;
    b[n - 1] = 3e-3;
    rtf_asphere P;
    rtf_asphere_init(&P, 0, 0, NULL, 0);
    rtf_asphere_set_odd(&P, b, 10);
    ck_assert_int_eq(rtf_asphere_sag(&P, r * r, &z, &dz), RTF_ASPHERE_HIT);
    /* 1e-15: a few ulps of the products. */
    ck_assert_double_le(fabs(z - 3e-3 * pow(r, n)), 1e-15);
    ck_assert_double_le(fabs(dz - n * 3e-3 * pow(r, n - 2) / 2), 1e-15);
  }
}
END_TEST

/* Odd terms in even powers are even terms: a lens whose surfaces carry
 * beta_2 r^2 + beta_4 r^4 (ODDASPH) traces as the same lens with
 * alpha_1 = beta_2, alpha_2 = beta_4 (EVENASPH), through the scalar step and
 * the batch; an odd lens with every beta zero is the sphere, read from JSON;
 * and the paraxial curvature takes the r^2 term. */
START_TEST(odd_terms_as_even_terms) {
  static const char *fmt =
      "{\"surfaces\":[{\"radius\":8,\"thickness\":2,\"ior\":1.53,\"semi_aperture\":2.5,"
      "\"conic\":-0.6,%s},"
      "{\"radius\":0,\"thickness\":1,\"ior\":0,\"semi_aperture\":1.5},"
      "{\"radius\":-6,\"thickness\":3,\"ior\":1,\"semi_aperture\":2.5%s}]}";
  char jo[1024], je[1024], js[1024], jz[1024];
  snprintf(jo, sizeof jo, fmt, "\"odd_aspheric\":[0,2e-3,0,-4e-4]",
           ",\"odd_aspheric\":[0,-1e-3,0,3e-4]");
  snprintf(je, sizeof je, fmt, "\"aspheric\":[2e-3,-4e-4]", ",\"aspheric\":[-1e-3,3e-4]");
  snprintf(js, sizeof js, fmt, "\"abbe\":0", "");
  snprintf(jz, sizeof jz, fmt, "\"odd_aspheric\":[0,0,0,0,0,0,0,0,0,0]",
           ",\"odd_aspheric\":[0,0,0]");
  rtf_lens *Lo, *Le, *Ls, *Lz;
  rtf_error e;
  ck_assert_msg(rtf_lens_parse_json(jo, strlen(jo), "o.json", &Lo, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_lens_parse_json(je, strlen(je), "e.json", &Le, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_lens_parse_json(js, strlen(js), "s.json", &Ls, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_lens_parse_json(jz, strlen(jz), "z.json", &Lz, &e) == RTF_OK, "%s", e.msg);
  ck_assert(rtf_surface_is_aspheric(&Lo->surf[0]));
  /* "odd_aspheric" is a key the reader knows: no unknown-key warning. */
  ck_assert_uint_eq(Lo->nread_warnings, 0);
  ck_assert(!rtf_surface_is_aspheric(&Lz->surf[2]));
  /* 1e-15 1/mm: c + 2 beta_2 against c + 2 alpha_1, the same sum. */
  ck_assert_double_le(fabs(rtf_surface_paraxial_curvature(&Lo->surf[0]) - (1 / 8.0 + 4e-3)), 1e-15);
  rtf_tracer *to = tracer(Lo), *te = tracer(Le), *ts = tracer(Ls), *tz = tracer(Lz);
  enum { N = 600 };
  static double buf[12][N];
  rtf_raybatch in = {N, buf[0], buf[1], buf[2], buf[3], buf[4], buf[5]};
  rtf_raybatch out = {N, buf[6], buf[7], buf[8], buf[9], buf[10], buf[11]};
  static uint8_t st[N];
  static int16_t sf[N];
  rtf_rng g;
  rtf_rng_seed(&g, 77, 0);
  for (int i = 0; i < N; i++) {
    double d[3] = {0.5 * (rtf_rng_uniform(&g) - 0.5), 0.5 * (rtf_rng_uniform(&g) - 0.5), 1};
    unit(d);
    in.ox[i] = 4 * (rtf_rng_uniform(&g) - 0.5);
    in.oy[i] = 4 * (rtf_rng_uniform(&g) - 0.5);
    in.oz[i] = -0.5;
    in.dx[i] = d[0];
    in.dy[i] = d[1];
    in.dz[i] = d[2];
  }
  rtf_tracer_trace_batch(to, &in, &out, st, sf);
  int pass = 0;
  for (int i = 0; i < N; i++) {
    rtf_ray r = {{in.ox[i], in.oy[i], in.oz[i]}, {in.dx[i], in.dy[i], in.dz[i]}}, oo, oe, os, oz;
    int so, se;
    int sto = rtf_tracer_trace(to, &r, &oo, &so), ste = rtf_tracer_trace(te, &r, &oe, &se);
    ck_assert_int_eq(sto, ste);
    ck_assert_int_eq(so, se);
    /* The batch sends odd surfaces through the same scalar step. */
    ck_assert_int_eq(st[i], sto);
    int a = rtf_tracer_trace(ts, &r, &os, NULL), b = rtf_tracer_trace(tz, &r, &oz, NULL);
    ck_assert_int_eq(a, b);
    for (int j = 0; j < 3; j++) {
      /* 1e-12 mm: the same sag summed in two orders, Newton to 1e-12 mm. */
      ck_assert_double_le(fabs(oo.o[j] - oe.o[j]), 1e-12);
      ck_assert_double_le(fabs(oo.d[j] - oe.d[j]), 1e-12);
      /* 1e-12: the batch's stop and output-plane kernels rearrange the
       * one-ray arithmetic by a few ulps (as batch_equals_scalar_on_asphere). */
      double bo[3] = {out.ox[i], out.oy[i], out.oz[i]}, bd[3] = {out.dx[i], out.dy[i], out.dz[i]};
      ck_assert_double_le(fabs(bo[j] - oo.o[j]), 1e-12);
      ck_assert_double_le(fabs(bd[j] - oo.d[j]), 1e-12);
      /* All-zero odd terms: the very same sphere, bit for bit. */
      ck_assert(os.o[j] == oz.o[j] && os.d[j] == oz.d[j]);
    }
    pass += sto == RTF_RAY_PASS;
  }
  ck_assert_int_gt(pass, N / 5);
  rtf_tracer_free(to);
  rtf_tracer_free(te);
  rtf_tracer_free(ts);
  rtf_tracer_free(tz);
  rtf_lens_free(Lo);
  rtf_lens_free(Le);
  rtf_lens_free(Ls);
  rtf_lens_free(Lz);
}
END_TEST

/* beta_1 r (a cone at the vertex) is refused with the surface named. */
START_TEST(odd_cone_refused) {
  static const char *j =
      "{\"surfaces\":[{\"radius\":10,\"thickness\":1,\"ior\":1.5,\"semi_aperture\":2,"
      "\"odd_aspheric\":[1e-3]},{\"radius\":0,\"thickness\":1,\"ior\":0,\"semi_aperture\":1}]}";
  rtf_lens *X = NULL;
  rtf_error e;
  ck_assert_int_eq(rtf_lens_parse_json(j, strlen(j), "t.json", &X, &e), RTF_EINVAL);
  ck_assert_ptr_null(X);
  ck_assert_msg(strstr(e.msg, "t.json: surfaces[0]: odd_aspheric[0] (the r^1 term) 0.001 is not "
                              "supported") != NULL,
                "%s", e.msg);
}
END_TEST

/* The shipped US 7,535,658 phone lens (odd aspheres) against the numbers its
 * transcription prints (mjhoptics/ray-optics, docs/source/examples/
 * Cell_Phone_lens/Cell_Phone_lens.rst, traced there at the d line with the
 * glasses' nd): first-order data, and the chief and upper rays of the 0.7071
 * field (direction (0, 0.406953, 0.913449) in object space, through the stop
 * centre and through y = 0.79358 on the stop) landing on the image plane at
 * y = 2.56912 and 2.61491 mm with direction cosines 0.436135 and 0.340775.
 * Those rays cross the rear surfaces at 1.5-2.2 mm, where the odd terms
 * move the sag by tenths of a millimetre, so a wrong power, sign or conic
 * convention misses by far more than the tolerances. */
START_TEST(published_phone_lens_matches_transcription) {
  rtf_lens *L = load_shipped("us7535658");
  const double wl = 587.56; /* the d line, where the model glasses give nd */
  rtf_paraxial p;
  ck_assert_int_eq(rtf_lens_paraxial(L, wl, &p, NULL), RTF_OK);
  /* Half a unit of the last printed digit (efl 5.555, bfl 0.5678, f/# 3.5). */
  ck_assert_double_le(fabs(p.efl_mm - 5.555), 5e-4);
  ck_assert_double_le(fabs(p.bfl_mm - 0.5678), 5e-5);
  ck_assert_double_le(fabs(p.fnumber - 3.5), 5e-2);
  rtf_tracer *t;
  rtf_error e;
  ck_assert_msg(rtf_tracer_new(L, wl, NULL, &t, &e) == RTF_OK, "%s", e.msg);
  const double y0[2] = {0, 0.79358}, yi[2] = {2.56912, 2.61491}, mi[2] = {0.436135, 0.340775};
  const double zs = L->surf[0].z; /* the stop plane */
  for (int k = 0; k < 2; k++) {
    const double dy = 0.406953, dz = -0.913449, s = 0.01;
    rtf_ray in = {{0, y0[k] - dy * s, zs - dz * s}, {0, dy, dz}}, out;
    ck_assert_int_eq(rtf_tracer_trace_back(t, &in, -L->image_distance, &out, NULL), RTF_RAY_PASS);
    /* 1e-5 mm and 2e-6: the transcription prints 5 and 6 decimals, and its
     * input direction is itself rounded to 6. */
    ck_assert_double_le(fabs(out.o[1] - yi[k]), 1e-5);
    ck_assert_double_le(fabs(out.o[0]), 1e-12);
    ck_assert_double_le(fabs(out.d[1] - mi[k]), 2e-6);
  }
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

int main(void) {
  Suite *s = suite_create("asphere");
  TCase *tc = tcase_create("asphere");
  tcase_set_timeout(tc, 120);
  tcase_add_test(tc, ellipsoid_focuses_collimated_light);
  tcase_add_test(tc, plano_hyperbolic_collimates);
  tcase_add_loop_test(tc, newton_matches_bisection, 0, 5);
  tcase_add_loop_test(tc, odd_sag_and_slope, 3, 5);
  tcase_add_test(tc, odd_terms_as_even_terms);
  tcase_add_test(tc, odd_cone_refused);
  tcase_add_test(tc, published_phone_lens_matches_transcription);
  tcase_add_test(tc, refraction_obeys_snell_on_asphere);
  tcase_add_test(tc, paraxial_efl_of_asphere);
  tcase_add_loop_test(tc, batch_equals_scalar_on_asphere, 0, 3);
  tcase_add_test(tc, failure_reasons_on_asphere);
  tcase_add_test(tc, json_keys_round_trip);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
