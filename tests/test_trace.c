/* test_trace.c: the exact tracer against independent references: Snell's law
 * on one sphere, the closed-form vertex-cap hit for rays from beyond the centre
 * of curvature, the ABCD matrix near the axis, the published cross-check
 * values, reversibility and rotational symmetry, on the shipped lenses and on
 * an invented lens with an air gap longer than |R| (tests/data/longgap.json). */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "rtf.h"
#include "tcheck.h"

static rtf_lens *load(const char *name) {
  rtf_lens *L = NULL;
  rtf_error e;
  ck_assert_msg(rtf_lens_load(name, &L, &e) == RTF_OK, "%s", e.msg);
  return L;
}

static rtf_tracer *tracer(const rtf_lens *L, const rtf_output *o) {
  rtf_tracer *t;
  rtf_error e;
  ck_assert_msg(rtf_tracer_new(L, 550, o, &t, &e) == RTF_OK, "%s", e.msg);
  return t;
}

static void unit(double d[3]) {
  double n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  for (int i = 0; i < 3; i++) d[i] /= n;
}

static double dot(const double a[3], const double b[3]) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void cross(const double a[3], const double b[3], double c[3]) {
  c[0] = a[1] * b[2] - a[2] * b[1];
  c[1] = a[2] * b[0] - a[0] * b[2];
  c[2] = a[0] * b[1] - a[1] * b[0];
}

START_TEST(snell_one_sphere) {
  /* Glass (n = 1.6) on the sensor side of one sphere R = 30 (file order: the
   * sphere, then the stop in glass). A ray from inside the glass refracts into
   * air: check the point is on the sphere, n1 sin i = n2 sin r, and the ray
   * stays in the plane of incidence. */
  const double n = 1.6, R = 30;
  rtf_surface s[2] = {
      {.radius = R, .thickness = 5, .ior = n, .semi_aperture = 10},
      {.radius = 0, .thickness = 10, .ior = 0, .semi_aperture = 10},
  };
  rtf_lens *L;
  ck_assert_int_eq(rtf_lens_new(s, 2, "sphere", &L, NULL), RTF_OK);
  rtf_output front = {RTF_OUTPUT_FRONT, 0, 0};
  rtf_tracer *t = tracer(L, &front);
  rtf_ray in = {{0.3, -1.0, -2.0}, {0.05, 0.2, 1}}, out;
  unit(in.d);
  int surf;
  ck_assert_int_eq(rtf_tracer_trace(t, &in, &out, &surf), RTF_RAY_PASS);
  /* Sphere: vertex at z = 5, centre at z = 5 - R (file R > 0: centre toward the sensor). */
  double c[3] = {0, 0, 5 - R};
  double r[3] = {out.o[0] - c[0], out.o[1] - c[1], out.o[2] - c[2]};
  ck_assert_double_eq_tol(sqrt(dot(r, r)), R, 1e-12);
  ck_assert(out.o[2] <= 5 + 1e-12); /* vertex cap, not the far side */
  double nrm[3] = {r[0] / R, r[1] / R, r[2] / R};
  double a[3], b[3];
  cross(in.d, nrm, a);
  cross(out.d, nrm, b);
  /* |d x n| = sin of the angle; Snell's law to rounding. */
  ck_assert_double_eq_tol(n * sqrt(dot(a, a)), 1.0 * sqrt(dot(b, b)), 1e-13);
  /* Coplanar: out.d lies in the plane spanned by in.d and the normal. */
  double pn[3];
  cross(in.d, nrm, pn);
  ck_assert_double_eq_tol(dot(pn, out.d), 0, 1e-13);
  ck_assert_double_eq_tol(dot(out.d, out.d), 1, 1e-14);
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

/* Apply the scene->sensor paraxial matrix in reverse: a sensor-side ray (y, u)
 * at the sensor-side vertex maps by the inverse of M (det 1, air both sides). */
static void abcd_inverse(const double M[4], double y, double u, double *y2, double *u2) {
  *y2 = M[3] * y - M[1] * u;
  *u2 = -M[2] * y + M[0] * u;
}

START_TEST(near_axis_rays_follow_abcd) {
  /* Near the axis the exact trace must agree with the ABCD matrix; with heights
   * ~1e-4 of the aperture the third-order terms are ~1e-8 relative, so 1e-6
   * relative is a safe bound. A thick singlet and the Double Gauss. */
  const char *names[] = {"singlet", "dgauss28deg"};
  for (int k = 0; k < 2; k++) {
    rtf_lens *L;
    if (k == 0) {
      rtf_surface s[3] = {
          {.radius = 0, .thickness = 1, .ior = 0, .semi_aperture = 4},
          {.radius = 60, .thickness = 6, .ior = 1.5, .semi_aperture = 5},
          {.radius = -40, .thickness = 50, .ior = 1, .semi_aperture = 5},
      };
      ck_assert_int_eq(rtf_lens_new(s, 3, names[k], &L, NULL), RTF_OK);
    } else {
      L = load(names[k]);
    }
    rtf_paraxial p;
    ck_assert_int_eq(rtf_lens_paraxial(L, 550, &p, NULL), RTF_OK);
    rtf_tracer *t = tracer(L, NULL);
    double h = 1e-4 * L->surf[L->nsurf - 1].semi_aperture, u = 1e-5;
    /* Start on the sensor-side vertex plane (z = 0) going toward the scene. */
    rtf_ray in = {{0, h, 0}, {0, u, 1}}, out;
    unit(in.d);
    ck_assert_int_eq(rtf_tracer_trace(t, &in, &out, NULL), RTF_RAY_PASS);
    /* Paraxial angles toward the scene: the matrix is scene->sensor with angles
     * measured toward the sensor, so reverse the sign of u on both sides. */
    double y2, u2;
    abcd_inverse(p.abcd, h, -u, &y2, &u2);
    u2 = -u2;
    ck_assert_double_eq_tol(out.o[1], y2, 1e-6 * fabs(y2) + 1e-12);
    ck_assert_double_eq_tol(out.d[1] / out.d[2], u2, 1e-6 * fabs(u2) + 1e-12);
    rtf_tracer_free(t);
    rtf_lens_free(L);
  }
}
END_TEST

static const char *six[] = {"dgauss28deg", "cooke40deg", "tessar", "petzval", "inversetelephoto",
                            "wideangle200deg"};

/* The test lens with an air gap longer than |R| (tests/data/longgap.json). */
static rtf_lens *load_longgap(void) { return load(tcheck_srcpath("tests/data/longgap.json")); }
/* The long-gap lens with two of its surfaces made aspheric (a conic on the
 * front, an r^4 term on the rear element): the batched trace must send those
 * through the scalar step and the rest through its kernels. */
static rtf_lens *load_longgap_aspheric(void) {
  rtf_lens *L = load_longgap(), *A;
  rtf_surface s[16];
  ck_assert_uint_le(L->nsurf, 16);
  memcpy(s, L->surf, L->nsurf * sizeof *s);
  s[0].conic = -0.6;
  s[8].asph[1] = 2e-6;
  ck_assert_int_eq(rtf_lens_new(s, L->nsurf, "longgap-aspheric", &A, NULL), RTF_OK);
  rtf_lens_free(L);
  return A;
}

/* The six shipped lenses, then (i = 6) the long-gap lens and (i = 7) its
 * aspheric variant. */
static rtf_lens *load_seven(int i) {
  return i < 6 ? load(six[i]) : i == 6 ? load_longgap() : load_longgap_aspheric();
}

START_TEST(real_ray_efl_equals_abcd) {
  /* Two independent routes to the focal length: a collimated ray at height h
   * from the scene, EFL = h / sin(u') (the ideal image-space angle), against
   * -1/C of the matrix. Spherical aberration grows as h^2; at h = 1e-3 of the
   * front semi-aperture the difference is < 1e-5 relative. */
  rtf_lens *L = load(six[_i]);
  rtf_paraxial p;
  ck_assert_int_eq(rtf_lens_paraxial(L, 550, &p, NULL), RTF_OK);
  rtf_tracer *t = tracer(L, NULL);
  double h = 1e-3 * L->surf[0].semi_aperture;
  rtf_ray in = {{0, h, L->thickness + 1}, {0, 0, -1}}, out;
  ck_assert_int_eq(rtf_tracer_trace_back(t, &in, -1, &out, NULL), RTF_RAY_PASS);
  double efl = h / -out.d[1];
  ck_assert_double_eq_tol(efl, p.efl_mm, 1e-5 * p.efl_mm);
  /* BFL from the same ray: where it crosses the axis behind the lens. */
  double tt = -out.o[1] / out.d[1], zc = out.o[2] + tt * out.d[2];
  ck_assert_double_eq_tol(-zc, p.bfl_mm, 1e-5 * fabs(p.bfl_mm) + 1e-6);
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

START_TEST(reversible) {
  /* Trace sensor -> scene, reverse the output ray, trace back: it must return to
   * its start with the opposite direction (exact optics is reversible; 1e-9 mm
   * allows for rounding over a dozen surfaces). */
  rtf_lens *L = load(six[_i]);
  rtf_tracer *t = tracer(L, NULL);
  double sa = L->surf[L->nsurf - 1].semi_aperture;
  int tested = 0;
  for (int k = 0; k < 50; k++) {
    double y0 = 0.3 * sa * sin(k * 1.3), x0 = 0.2 * sa * cos(k * 0.7);
    rtf_ray in = {{x0, y0, -0.5 * sa}, {0.02 * sin(k), 0.03 * cos(2 * k), 1}}, out, back;
    unit(in.d);
    if (rtf_tracer_trace(t, &in, &out, NULL) != RTF_RAY_PASS) continue;
    rtf_ray rev = {{out.o[0], out.o[1], out.o[2]}, {-out.d[0], -out.d[1], -out.d[2]}};
    ck_assert_int_eq(rtf_tracer_trace_back(t, &rev, in.o[2], &back, NULL), RTF_RAY_PASS);
    for (int j = 0; j < 3; j++) {
      ck_assert_double_eq_tol(back.o[j], in.o[j], 1e-9 * (1 + sa));
      ck_assert_double_eq_tol(back.d[j], -in.d[j], 1e-11);
    }
    tested++;
  }
  ck_assert_int_ge(tested, 10);
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

START_TEST(rotational_symmetry) {
  /* Rotating the input about the axis rotates the output by the same angle. */
  rtf_lens *L = load(six[_i]);
  rtf_tracer *t = tracer(L, NULL);
  double sa = L->surf[L->nsurf - 1].semi_aperture;
  rtf_ray in = {{0, 0.3 * sa, -0.2 * sa}, {0.01, -0.03, 1}}, out;
  unit(in.d);
  int st0 = rtf_tracer_trace(t, &in, &out, NULL);
  for (double phi = 0.4; phi < 6.3; phi += 0.9) {
    double c = cos(phi), s = sin(phi);
    rtf_ray r = {{c * in.o[0] - s * in.o[1], s * in.o[0] + c * in.o[1], in.o[2]},
                 {c * in.d[0] - s * in.d[1], s * in.d[0] + c * in.d[1], in.d[2]}},
            o2;
    ck_assert_int_eq(rtf_tracer_trace(t, &r, &o2, NULL), st0);
    if (st0 != RTF_RAY_PASS) continue;
    ck_assert_double_eq_tol(o2.o[0], c * out.o[0] - s * out.o[1], 1e-10 * (1 + sa));
    ck_assert_double_eq_tol(o2.o[1], s * out.o[0] + c * out.o[1], 1e-10 * (1 + sa));
    ck_assert_double_eq_tol(o2.d[2], out.d[2], 1e-12);
  }
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

/* Rays for the batch tests: a mix that passes, is clipped, misses, and is
 * totally reflected, from three kinds of source: near the axis, spread wide,
 * and from the film at the paraxial focus aimed over the sensor-side
 * semi-aperture (as bench/trace does); every 61st ray travels away from the
 * lens or perpendicular to the axis. */
static void batch_rays(const rtf_lens *L, size_t n, double *a[6], uint64_t seed) {
  double sa = L->surf[L->nsurf - 1].semi_aperture;
  rtf_paraxial p;
  ck_assert_int_eq(rtf_lens_paraxial(L, 550, &p, NULL), RTF_OK);
  double film = fabs(p.bfl_mm);
  rtf_rng g;
  rtf_rng_seed(&g, seed, 0);
  for (size_t i = 0; i < n; i++) {
    double o[3], d[3];
    if (i % 3 == 2) {
      double h = 0.6 * sa * rtf_rng_uniform(&g);
      double r = 1.2 * sa * sqrt(rtf_rng_uniform(&g)), t = 2 * M_PI * rtf_rng_uniform(&g);
      o[0] = 0, o[1] = h, o[2] = -film;
      d[0] = r * cos(t), d[1] = r * sin(t) - h, d[2] = film;
    } else {
      double w = i % 3 ? 1.0 : 0.02; /* wide (many fail) or near the axis (pass) */
      o[0] = 2 * w * sa * (rtf_rng_uniform(&g) - 0.5);
      o[1] = 2 * w * sa * (rtf_rng_uniform(&g) - 0.5);
      o[2] = -0.1 * sa;
      d[0] = 1.6 * w * (rtf_rng_uniform(&g) - 0.5);
      d[1] = 1.6 * w * (rtf_rng_uniform(&g) - 0.5);
      d[2] = 1;
    }
    if (i % 61 == 7) d[2] = -d[2];
    if (i % 61 == 30) d[2] = 0;
    unit(d);
    for (int j = 0; j < 3; j++) {
      a[j][i] = o[j];
      a[3 + j][i] = d[j];
    }
  }
}

/* How far the scalar trace of r moves (max over the output coordinates) when
 * its direction turns by eps about either transverse axis, either way: the
 * conditioning of that ray. */
static double scalar_sensitivity(const rtf_tracer *t, const rtf_ray *r, const rtf_ray *o,
                                 double eps) {
  double D = 0;
  for (int q = 0; q < 4; q++) {
    rtf_ray r2 = *r, o2;
    r2.d[q % 2] += q < 2 ? eps : -eps;
    unit(r2.d);
    rtf_tracer_trace(t, &r2, &o2, NULL);
    for (int j = 0; j < 3; j++) D = fmax(D, fabs(o2.o[j] - o->o[j]));
  }
  return D;
}

START_TEST(batch_equals_scalar) {
  /* The batched trace on each instruction set against the scalar trace ray by
   * ray: the same status and failing surface for every ray, and the same ray
   * (passing: on the output surface; stopped: where the scalar trace leaves
   * it) within 1e-12 mm and 1e-12 in the direction cosines. The kernels take
   * other routes to the same numbers (no renormalisation, fused multiply-adds,
   * other association): a few ulps per surface, which over ~100 mm of path
   * stay near 1e-13 mm on every passing ray. A stopped ray may have taken a
   * path where rounding is amplified ten-thousandfold (grazing a surface, or
   * refracted near the critical angle, then a long way almost across the
   * axis to the aperture that stops it): there the scalar trace is itself
   * uncertain by more than 1e-12 mm, and the batched one must stay within
   * what turning the input direction by 1e-14 (a few ulps) does to the scalar
   * trace, plus 1e-12 mm. (On 280,000 such rays the worst used a fifth of
   * that.) Directions get the bound of the unit-length drift too: |d| stays
   * within 1e-15 of 1 per surface, without renormalising. Eight lenses (the
   * six shipped ones, the long-gap lens and an aspheric variant of it) times
   * three output surfaces;
   * 1031 rays, neither a multiple of the block nor of the vector width. */
  rtf_lens *L = load_seven(_i % 8);
  rtf_output outs[3] = {{RTF_OUTPUT_PLANE, L->thickness, 0},
                        {RTF_OUTPUT_SPHERE, L->thickness - 5, 3 * L->surf[0].semi_aperture + 5},
                        {RTF_OUTPUT_FRONT, 0, 0}};
  rtf_tracer *t = tracer(L, &outs[_i / 8]);
  enum { N = 1031 };
  static double a[6][N], b[6][N];
  static uint8_t st[N];
  static int16_t sf[N];
  double *ap[6] = {a[0], a[1], a[2], a[3], a[4], a[5]};
  batch_rays(L, N, ap, 1 + (uint64_t)_i);
  rtf_raybatch in = {N, a[0], a[1], a[2], a[3], a[4], a[5]};
  rtf_raybatch out = {N, b[0], b[1], b[2], b[3], b[4], b[5]};
  rtf_trace_isa isas[2] = {RTF_TRACE_ISA_PORTABLE, RTF_TRACE_ISA_AVX2};
  int nisa = rtf_trace_isa_best() == RTF_TRACE_ISA_AVX2 ? 2 : 1;
  for (int k = 0; k < nisa; k++) {
    const char *isa = rtf_trace_isa_name(isas[k]);
    memset(b, 0, sizeof b);
    rtf_error e;
    ck_assert_msg(rtf_tracer_trace_batch_isa(t, isas[k], &in, &out, st, sf, &e) == RTF_OK, "%s",
                  e.msg);
    int count[8] = {0};
    for (int i = 0; i < N; i++) {
      rtf_ray r = {{a[0][i], a[1][i], a[2][i]}, {a[3][i], a[4][i], a[5][i]}}, o;
      int surf, s = rtf_tracer_trace(t, &r, &o, &surf);
      ck_assert_msg(st[i] == s, "%s ray %d: status %d, scalar %d", isa, i, st[i], s);
      ck_assert_int_eq(sf[i], surf);
      count[s]++;
      double dp = 0, dd = 0;
      for (int j = 0; j < 3; j++) {
        dp = fmax(dp, fabs(b[j][i] - o.o[j]));
        dd = fmax(dd, fabs(b[3 + j][i] - o.d[j]));
      }
      if (s == RTF_RAY_PASS || s == RTF_RAY_MISSED_OUTPUT) {
        ck_assert_msg(dp <= 1e-12, "%s ray %d: position %.3g mm from the scalar trace", isa, i, dp);
        ck_assert_msg(dd <= 1e-12, "%s ray %d: direction %.3g from the scalar trace", isa, i, dd);
        double n = sqrt(b[3][i] * b[3][i] + b[4][i] * b[4][i] + b[5][i] * b[5][i]);
        ck_assert_msg(fabs(n - 1) <= 1e-15 * (double)(L->nsurf + 1), "%s ray %d: |d| - 1 = %.3g",
                      isa, i, n - 1);
      } else if (dp > 1e-12 || dd > 1e-12) {
        double D = scalar_sensitivity(t, &r, &o, 1e-14);
        ck_assert_msg(dp <= 1e-12 + D, "%s ray %d (%s): position %.3g mm from the scalar trace, "
                      "which itself moves %.3g mm when turned by 1e-14", isa, i,
                      rtf_ray_status_name(s), dp, D);
        ck_assert_msg(dd <= 1e-12, "%s ray %d: direction %.3g from the scalar trace", isa, i, dd);
      }
    }
    /* The mix must exercise passing and stopped rays. */
    ck_assert_int_gt(count[RTF_RAY_PASS], 20);
    ck_assert_int_gt(count[RTF_RAY_CLIPPED] + count[RTF_RAY_MISSED], 20);
    /* In place: the same answers with in and out the same arrays. */
    static double c[6][N];
    static uint8_t st2[N];
    memcpy(c, a, sizeof c);
    rtf_raybatch io = {N, c[0], c[1], c[2], c[3], c[4], c[5]};
    ck_assert_int_eq(rtf_tracer_trace_batch_isa(t, isas[k], &io, &io, st2, NULL, NULL), RTF_OK);
    ck_assert_int_eq(memcmp(st, st2, sizeof st), 0);
    ck_assert_int_eq(memcmp(b, c, sizeof c), 0);
  }
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

START_TEST(batch_refuses_bad_arguments) {
  rtf_lens *L = load("dgauss28deg");
  rtf_tracer *t = tracer(L, NULL);
  double a[6][4] = {{0}}, b[6][3];
  uint8_t st[4];
  rtf_raybatch in = {4, a[0], a[1], a[2], a[3], a[4], a[5]};
  rtf_raybatch shrt = {3, b[0], b[1], b[2], b[3], b[4], b[5]};
  rtf_error e;
  ck_assert_int_eq(rtf_tracer_trace_batch_isa(t, RTF_TRACE_ISA_AUTO, &in, &shrt, st, NULL, &e),
                   RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "holds 3 rays"));
  ck_assert_int_eq(rtf_tracer_trace_batch_isa(t, (rtf_trace_isa)7, &in, &in, st, NULL, &e),
                   RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "instruction set 7"));
  ck_assert_int_eq(rtf_tracer_trace_batch_isa(NULL, RTF_TRACE_ISA_AUTO, &in, &in, st, NULL, NULL),
                   RTF_EINVAL);
  ck_assert_int_eq(rtf_tracer_trace_batch_isa(t, RTF_TRACE_ISA_AUTO, &in, &in, NULL, NULL, &e),
                   RTF_EINVAL);
  /* Refused, or run: AVX2 on a CPU without it is an error, not a crash. */
  int have = rtf_trace_isa_best() == RTF_TRACE_ISA_AVX2;
  ck_assert_int_eq(rtf_tracer_trace_batch_isa(t, RTF_TRACE_ISA_AVX2, &in, &in, st, NULL, &e),
                   have ? RTF_OK : RTF_EINVAL);
  /* An empty batch is fine. */
  rtf_raybatch none = {0, a[0], a[1], a[2], a[3], a[4], a[5]};
  ck_assert_int_eq(rtf_tracer_trace_batch_isa(t, RTF_TRACE_ISA_AUTO, &none, &none, st, NULL, &e),
                   RTF_OK);
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

/* Closed form for the sequential hit on a sphere of file radius R whose vertex
 * is at zv on the axis (centre zc = zv - R): the two points where the line
 * p + t d meets the sphere, t = -b +- sqrt(b^2 - |p - C|^2 + R^2) with
 * b = (p - C).d, and of these the one on the vertex hemisphere, i.e. on the
 * same side of the centre as the vertex: (z - zc) (zv - zc) > 0. Returns 1 and
 * the point in q when exactly one root lies there, 0 when none does (the ray
 * meets only the far cap or misses). The test rays are chosen so that two
 * vertex-cap roots never occur (the function fails the test if they do). */
static int sphere_vertex_hit(double R, double zv, const rtf_ray *r, double q[3]) {
  double zc = zv - R;
  double w[3] = {r->o[0], r->o[1], r->o[2] - zc};
  double b = dot(w, r->d), cc = dot(w, w) - R * R, disc = b * b - cc;
  if (disc < 0) return 0;
  int found = 0;
  for (int k = -1; k <= 1; k += 2) {
    double t = -b + k * sqrt(disc);
    double z = r->o[2] + t * r->d[2];
    if ((z - zc) * (zv - zc) <= 0) continue;
    ck_assert_msg(!found, "test ray meets the vertex cap twice");
    found = 1;
    for (int j = 0; j < 3; j++) q[j] = r->o[j] + t * r->d[j];
  }
  return found;
}

/* Whether light from index n1 meets the sphere (centre (0, 0, zc)) at q beyond
 * the critical angle: n1 sin i > n2. */
static int beyond_critical(const double q[3], double zc, const double d[3], double n1, double n2) {
  double m[3] = {q[0], q[1], q[2] - zc};
  unit(m);
  double ci = dot(d, m);
  return n1 * n1 * (1 - ci * ci) > n2 * n2;
}

/* Snell's law at a point q of the sphere with centre (0, 0, zc): n1 |d1 x m| =
 * n2 |d2 x m| with m the unit normal, and d2 in the plane of d1 and m. 1e-13
 * is a few hundred ulps of these unit-length products. */
static void check_snell(const double q[3], double zc, const double d1[3], double n1,
                        const double d2[3], double n2) {
  double m[3] = {q[0], q[1], q[2] - zc};
  unit(m);
  double a[3], b[3];
  cross(d1, m, a);
  cross(d2, m, b);
  ck_assert_double_eq_tol(n1 * sqrt(dot(a, a)), n2 * sqrt(dot(b, b)), 1e-13);
  ck_assert_double_eq_tol(dot(a, d2), 0, 1e-13);
  /* Refraction keeps the sign of the travel along the normal. */
  ck_assert(dot(d1, m) * dot(d2, m) > 0);
}

START_TEST(root_beyond_centre_of_curvature) {
  /* One sphere of radius +-16 and a stop 25 mm from it (longer than |R|). Rays start beyond the centre of curvature (seen from
   * the vertex) and on the vertex side, and must land on the vertex cap, traced
   * toward the scene (sphere first in the file, output on the sphere itself)
   * and toward the sensor (sphere last, glass behind it, in air in front of it;
   * output plane through the expected hit).
   * Positions: 1e-10 mm is ~1e5 ulps of the 25 mm coordinates, far below the
   * millimetres that separate the two caps. */
  const double n = 1.5, gap = 25, Rs[2] = {16, -16};
  int checked = 0, missed = 0;
  for (int ri = 0; ri < 2; ri++) {
    const double R = Rs[ri];
    /* Toward the scene: file [sphere, stop], glass n between them and behind
     * (the stop does not refract); the stop is the sensor-side vertex
     * (z = 0), the sphere vertex is at z = gap, its centre at gap - R. */
    rtf_surface f[2] = {
        {.radius = R, .thickness = gap, .ior = n, .semi_aperture = 15},
        {.radius = 0, .thickness = 10, .ior = 0, .semi_aperture = 100},
    };
    /* Toward the sensor: file [stop, sphere] in air, glass behind the sphere;
     * the sphere is at z = 0. */
    rtf_surface b[2] = {
        {.radius = 0, .thickness = gap, .ior = 0, .semi_aperture = 100},
        {.radius = R, .thickness = 10, .ior = n, .semi_aperture = 15},
    };
    rtf_lens *Lf, *Lb;
    ck_assert_int_eq(rtf_lens_new(f, 2, "sphere-fwd", &Lf, NULL), RTF_OK);
    ck_assert_int_eq(rtf_lens_new(b, 2, "sphere-back", &Lb, NULL), RTF_OK);
    rtf_output front = {RTF_OUTPUT_FRONT, 0, 0};
    rtf_tracer *tf = tracer(Lf, &front), *tb = tracer(Lb, NULL);
    for (int k = 0; k < 24; k++) {
      /* Start points from 40 mm before to 40 mm past the centre, both
       * directions along z, tilts up to ~0.2 rad. */
      double u = (k % 8) / 7.0;
      double sgn = k < 12 ? 1 : -1; /* direction of travel along z */
      double tilt[3] = {0.15 * sin(1.7 * k), 0.2 * cos(1.1 * k), sgn};
      unit(tilt);
      double zcf = gap - R;
      rtf_ray in = {{0.5 * cos(k), 1.5 * sin(0.6 * k), zcf - 40 + 80 * u},
                    {tilt[0], tilt[1], tilt[2]}}, out;
      double q[3];
      int surf;
      int hit = sphere_vertex_hit(R, gap, &in, q);
      int st = rtf_tracer_trace(tf, &in, &out, &surf);
      if (hit && hypot(q[0], q[1]) > 15) {
        ck_assert_int_eq(st, RTF_RAY_CLIPPED); /* beyond the semi-aperture */
      } else if (!hit) {
        ck_assert_int_eq(st, RTF_RAY_MISSED);
        ck_assert_int_eq(surf, 0);
        missed++;
      } else if (beyond_critical(q, zcf, in.d, n, 1.0)) {
        ck_assert_int_eq(st, RTF_RAY_TIR);
        for (int j = 0; j < 3; j++) ck_assert_double_eq_tol(out.o[j], q[j], 1e-10);
      } else {
        ck_assert_msg(st == RTF_RAY_PASS, "fwd R %g k %d: status %d", R, k, st);
        for (int j = 0; j < 3; j++) ck_assert_double_eq_tol(out.o[j], q[j], 1e-10);
        check_snell(q, zcf, in.d, n, out.d, 1.0);
        checked++;
      }
      /* Toward the sensor on the mirrored lens: vertex at 0, centre at -R. */
      rtf_ray bin = in;
      bin.o[2] = -R - 40 + 80 * u;
      bin.d[2] = -sgn * fabs(in.d[2]);
      if (!sphere_vertex_hit(R, 0, &bin, q) || hypot(q[0], q[1]) > 15) continue;
      /* The stop is flat and in air: the ray reaches the sphere unchanged. End
       * on the plane through the expected hit. */
      st = rtf_tracer_trace_back(tb, &bin, q[2], &out, &surf);
      if (st == RTF_RAY_MISSED_OUTPUT) continue; /* refracted toward +z: no end plane */
      ck_assert_msg(st == RTF_RAY_PASS, "back R %g k %d: status %d", R, k, st);
      ck_assert_double_eq_tol(out.o[0], q[0], 1e-10);
      ck_assert_double_eq_tol(out.o[1], q[1], 1e-10);
      check_snell(q, -R, bin.d, 1.0, out.d, n);
      checked++;
    }
    rtf_tracer_free(tf);
    rtf_tracer_free(tb);
    rtf_lens_free(Lf);
    rtf_lens_free(Lb);
  }
  ck_assert_int_ge(checked, 50);
  (void)missed;
}
END_TEST

START_TEST(root_far_cap_only_is_missed) {
  /* A steep ray that crosses only the far hemisphere of an R = 16 sphere (its
   * vertex at z = 25, centre at 9): it meets the sphere twice near z = 1 and
   * never the vertex cap, so the sequential trace must report it missed at
   * that surface, scalar and batched, in both directions. */
  rtf_surface f[2] = {
      {.radius = 16, .thickness = 25, .ior = 1.5, .semi_aperture = 15},
      {.radius = 0, .thickness = 10, .ior = 0, .semi_aperture = 100},
  };
  rtf_lens *L;
  ck_assert_int_eq(rtf_lens_new(f, 2, "far-cap", &L, NULL), RTF_OK);
  rtf_output front = {RTF_OUTPUT_FRONT, 0, 0};
  rtf_tracer *t = tracer(L, &front);
  rtf_ray in = {{0, -20, 1}, {0, 1, 0.02}}, out;
  unit(in.d);
  double q[3];
  ck_assert_int_eq(sphere_vertex_hit(16, 25, &in, q), 0);
  int surf;
  ck_assert_int_eq(rtf_tracer_trace(t, &in, &out, &surf), RTF_RAY_MISSED);
  ck_assert_int_eq(surf, 0);
  double a[6] = {in.o[0], in.o[1], in.o[2], in.d[0], in.d[1], in.d[2]}, b[6];
  rtf_raybatch bi = {1, a, a + 1, a + 2, a + 3, a + 4, a + 5};
  rtf_raybatch bo = {1, b, b + 1, b + 2, b + 3, b + 4, b + 5};
  uint8_t st;
  int16_t sf;
  rtf_tracer_trace_batch(t, &bi, &bo, &st, &sf);
  ck_assert_int_eq(st, RTF_RAY_MISSED);
  ck_assert_int_eq(sf, 0);
  /* The same line traced toward the sensor. */
  rtf_ray rev = {{in.o[0], in.o[1], in.o[2]}, {-in.d[0], -in.d[1], -in.d[2]}};
  ck_assert_int_eq(rtf_tracer_trace_back(t, &rev, -5, &out, &surf), RTF_RAY_MISSED);
  ck_assert_int_eq(surf, 0);
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

START_TEST(longgap_paraxial_and_reversible) {
  /* The long-air-gap lens: near-axis rays follow its ABCD matrix (bounds as in
   * near_axis_rays_follow_abcd), the focal length from a real collimated ray
   * matches -1/C (as in real_ray_efl_equals_abcd), and traces reverse (as in
   * reversible). A tracer taking the far-cap root at the R = 16 surface fails
   * all three. */
  rtf_lens *L = load_longgap();
  rtf_paraxial p;
  ck_assert_int_eq(rtf_lens_paraxial(L, 550, &p, NULL), RTF_OK);
  rtf_tracer *t = tracer(L, NULL);
  double sa = L->surf[L->nsurf - 1].semi_aperture;
  double h = 1e-4 * sa, u = 1e-5;
  rtf_ray in = {{0, h, 0}, {0, u, 1}}, out, back;
  unit(in.d);
  ck_assert_int_eq(rtf_tracer_trace(t, &in, &out, NULL), RTF_RAY_PASS);
  double y2, u2;
  abcd_inverse(p.abcd, h, -u, &y2, &u2);
  u2 = -u2;
  ck_assert_double_eq_tol(out.o[1], y2, 1e-6 * fabs(y2) + 1e-12);
  ck_assert_double_eq_tol(out.d[1] / out.d[2], u2, 1e-6 * fabs(u2) + 1e-12);

  double hf = 1e-3 * L->surf[0].semi_aperture;
  rtf_ray col = {{0, hf, L->thickness + 1}, {0, 0, -1}};
  ck_assert_int_eq(rtf_tracer_trace_back(t, &col, -1, &out, NULL), RTF_RAY_PASS);
  ck_assert_double_eq_tol(hf / -out.d[1], p.efl_mm, 1e-5 * p.efl_mm);
  double tt = -out.o[1] / out.d[1], zc = out.o[2] + tt * out.d[2];
  ck_assert_double_eq_tol(-zc, p.bfl_mm, 1e-5 * fabs(p.bfl_mm) + 1e-6);

  int tested = 0;
  for (int k = 0; k < 50; k++) {
    double y0 = 0.3 * sa * sin(k * 1.3), x0 = 0.2 * sa * cos(k * 0.7);
    rtf_ray r = {{x0, y0, -0.5 * sa}, {0.02 * sin(k), 0.03 * cos(2 * k), 1}};
    unit(r.d);
    if (rtf_tracer_trace(t, &r, &out, NULL) != RTF_RAY_PASS) continue;
    rtf_ray rev = {{out.o[0], out.o[1], out.o[2]}, {-out.d[0], -out.d[1], -out.d[2]}};
    ck_assert_int_eq(rtf_tracer_trace_back(t, &rev, r.o[2], &back, NULL), RTF_RAY_PASS);
    for (int j = 0; j < 3; j++) {
      ck_assert_double_eq_tol(back.o[j], r.o[j], 1e-9 * (1 + sa));
      ck_assert_double_eq_tol(back.d[j], -r.d[j], 1e-11);
    }
    tested++;
  }
  ck_assert_int_ge(tested, 10);
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

START_TEST(cooke_stop_at_curved_vertex) {
  /* Cooke's stop sits at the vertex of a curved surface with zero thickness
   * between them. A tracer that demands a positive distance to each surface
   * blocks every ray here; sequential semantics must let the axial bundle pass. */
  rtf_lens *L = load("cooke40deg");
  rtf_tracer *t = tracer(L, NULL);
  int pass = 0;
  for (int k = -4; k <= 4; k++) {
    rtf_ray in = {{0, 0, -42.4}, {0, k * 0.03, 1}}, out;
    unit(in.d);
    pass += rtf_tracer_trace(t, &in, &out, NULL) == RTF_RAY_PASS;
  }
  ck_assert_int_eq(pass, 9);
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

START_TEST(failure_reasons) {
  rtf_lens *L = load("dgauss28deg");
  rtf_tracer *t = tracer(L, NULL);
  rtf_ray in = {{0, 30, -1}, {0, 0, 1}}, out;
  int surf;
  /* 30 mm off axis: outside the 21.646 mm semi-aperture of the last surface. */
  ck_assert_int_eq(rtf_tracer_trace(t, &in, &out, &surf), RTF_RAY_CLIPPED);
  ck_assert_int_eq(surf, 10);
  rtf_tracer_free(t);
  rtf_lens_free(L);
  /* TIR: leaving glass n = 1.8 through a flat surface at 60 degrees. */
  rtf_surface s[2] = {
      {.radius = 1e6, .thickness = 5, .ior = 1.8, .semi_aperture = 100},
      {.radius = 0, .thickness = 10, .ior = 0, .semi_aperture = 100},
  };
  ck_assert_int_eq(rtf_lens_new(s, 2, "tir", &L, NULL), RTF_OK);
  t = tracer(L, NULL);
  rtf_ray r = {{0, 0, 0}, {0, sin(60 * M_PI / 180), cos(60 * M_PI / 180)}};
  ck_assert_int_eq(rtf_tracer_trace(t, &r, &out, &surf), RTF_RAY_TIR);
  ck_assert_int_eq(surf, 0);
  /* Missed: a small sphere that the ray passes beside. */
  rtf_tracer_free(t);
  rtf_lens_free(L);
  rtf_surface m[2] = {
      {.radius = 2, .thickness = 1, .ior = 1.5, .semi_aperture = 1.9},
      {.radius = 0, .thickness = 10, .ior = 0, .semi_aperture = 100},
  };
  ck_assert_int_eq(rtf_lens_new(m, 2, "miss", &L, NULL), RTF_OK);
  t = tracer(L, NULL);
  rtf_ray q = {{0, 5, 0}, {0, 0, 1}};
  ck_assert_int_eq(rtf_tracer_trace(t, &q, &out, &surf), RTF_RAY_MISSED);
  ck_assert_int_eq(surf, 0);
  rtf_tracer_free(t);
  rtf_lens_free(L);
}
END_TEST

START_TEST(output_sphere_and_front) {
  rtf_lens *L = load("wideangle200deg");
  rtf_paraxial p;
  rtf_lens_paraxial(L, 550, &p, NULL);
  rtf_output sph = {RTF_OUTPUT_SPHERE, L->thickness, 20};
  rtf_tracer *t = tracer(L, &sph);
  rtf_ray in = {{0, 0.5, -p.bfl_mm}, {0, 0.1, 1}}, out;
  unit(in.d);
  ck_assert_int_eq(rtf_tracer_trace(t, &in, &out, NULL), RTF_RAY_PASS);
  double r2 = out.o[0] * out.o[0] + out.o[1] * out.o[1] +
              (out.o[2] - L->thickness) * (out.o[2] - L->thickness);
  ck_assert_double_eq_tol(sqrt(r2), 20, 1e-10);
  rtf_tracer_free(t);
  rtf_error e;
  rtf_output badsph = {RTF_OUTPUT_SPHERE, 0, -1};
  ck_assert_int_eq(rtf_tracer_new(L, 550, &badsph, &t, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_tracer_new(L, -5, NULL, &t, &e), RTF_EINVAL);
  rtf_lens_free(L);
}
END_TEST

int main(void) {
  Suite *s = suite_create("trace");
  TCase *tc = tcase_create("trace");
  tcase_add_test(tc, snell_one_sphere);
  tcase_add_test(tc, near_axis_rays_follow_abcd);
  tcase_add_loop_test(tc, real_ray_efl_equals_abcd, 0, 6);
  tcase_add_loop_test(tc, reversible, 0, 6);
  tcase_add_loop_test(tc, rotational_symmetry, 0, 6);
  tcase_add_loop_test(tc, batch_equals_scalar, 0, 24);
  tcase_add_test(tc, batch_refuses_bad_arguments);
  tcase_add_test(tc, root_beyond_centre_of_curvature);
  tcase_add_test(tc, root_far_cap_only_is_missed);
  tcase_add_test(tc, longgap_paraxial_and_reversible);
  tcase_add_test(tc, cooke_stop_at_curved_vertex);
  tcase_add_test(tc, failure_reasons);
  tcase_add_test(tc, output_sphere_and_front);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
