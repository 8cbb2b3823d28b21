/* test_relillum.c: relative illumination against the analytic thin aperture
 * (the exact disc configuration factor and, for a small aperture, the cos^4
 * law) and against Zemax's curves for the exact Double Gauss and Petzval
 * lenses; a ray-pass function alone (the paper's Double Gauss ellipses). */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "relillum.h"
#include "tcheck.h"

/* An ideal thin aperture: a ray passes if it crosses z = 0 within radius a. */
typedef struct thin {
  double a;
} thin;

static int thin_map(const void *ctx, const rtf_ray *in, rtf_ray *out) {
  const thin *t = ctx;
  double s = -in->o[2] / in->d[2];
  double x = in->o[0] + s * in->d[0], y = in->o[1] + s * in->d[1];
  *out = *in;
  return x * x + y * y < t->a * t->a;
}

/* pi times the configuration factor from a point to a parallel coaxial-offset
 * disc of radius a at distance D, offset h: the exact integral of
 * cos^4 / D^2 over the disc. */
static double disc_exact(double a, double D, double h) {
  double s = D * D + h * h + a * a;
  return M_PI / 2 * (1 - (D * D + h * h - a * a) / sqrt(s * s - 4 * a * a * h * h));
}

START_TEST(thin_aperture_is_analytic) {
  thin t = {5.0};
  rtf_mapper m = {.map = thin_map, .ctx = &t, .input_z = 0, .aperture_z = 0, .aperture_radius = 5};
  double h[11], ri[11];
  for (int i = 0; i < 11; i++) h[i] = 4.0 * i;
  rtf_relillum_options o;
  rtf_relillum_options_default(&o);
  rtf_error e;
  ck_assert_int_eq(rtf_relillum_mapper(&m, 50, 11, h, &o, ri, &e), RTF_OK);
  for (int i = 0; i < 11; i++) {
    /* 256 rows across the disc: the rim's rows err alike at every height,
     * and normalising cancels most of it (1e-6 remains); 2e-3 is loose. */
    ck_assert_double_eq_tol(ri[i], disc_exact(5, 50, h[i]) / disc_exact(5, 50, 0), 2e-3);
  }
  ck_assert(ri[0] == 1.0);
  /* A small aperture follows cos^4 of the chief-ray angle (corrections are
   * of order (a / D)^2 = 1e-4). */
  t.a = 0.5;
  m.aperture_radius = 0.5;
  ck_assert_int_eq(rtf_relillum_mapper(&m, 50, 11, h, &o, ri, &e), RTF_OK);
  for (int i = 0; i < 11; i++) {
    double c = 50 / hypot(50, h[i]);
    ck_assert_double_eq_tol(ri[i], c * c * c * c, 2e-3);
  }
  /* bad input */
  ck_assert_int_eq(rtf_relillum_mapper(&m, -1, 11, h, &o, ri, &e), RTF_EINVAL);
  o.grid = 1;
  ck_assert_int_eq(rtf_relillum_mapper(&m, 50, 11, h, &o, ri, &e), RTF_EINVAL);
  rtf_relillum_options_default(&o);
  t.a = 0;
  ck_assert_int_eq(rtf_relillum_mapper(&m, 50, 11, h, &o, ri, &e), RTF_ERANGE);
}
END_TEST

/* Two thin apertures meeting on one plane: a ray passes if it crosses z = 0
 * within radius a of the axis and within radius b of (0, s h), where h is
 * the height of the film point it left (a second stop whose image moves
 * with the field). The pass region is a lens-shaped intersection of two
 * discs, the cat's eye of vignetting, with corners on every row. */
typedef struct cats_eye {
  double a, b, s;
} cats_eye;

static int cats_eye_map(const void *ctx, const rtf_ray *in, rtf_ray *out) {
  const cats_eye *c = ctx;
  double t = -in->o[2] / in->d[2];
  double x = in->o[0] + t * in->d[0], y = in->o[1] + t * in->d[1], cy = c->s * in->o[1];
  *out = *in;
  return x * x + y * y < c->a * c->a && x * x + (y - cy) * (y - cy) < c->b * c->b;
}

/* Area of the intersection of discs of radii a and b, centres d apart. */
static double lens_area(double a, double b, double d) {
  if (d >= a + b) return 0;
  if (d <= fabs(a - b)) return M_PI * fmin(a, b) * fmin(a, b);
  double d1 = (d * d + a * a - b * b) / (2 * d), d2 = d - d1;
  return a * a * acos(d1 / a) - d1 * sqrt(a * a - d1 * d1) + b * b * acos(d2 / b) - d2 * sqrt(b * b - d2 * d2);
}

START_TEST(cats_eye_is_analytic) {
  /* Film 10 m away: over a region 10 mm across cos^4 departs from its value
   * on the axis by 2 (5 / 10^4)^2 = 5e-7 at most, so E D^2 is the area. */
  cats_eye c = {5.0, 4.0, -0.5};
  const double D = 1e4;
  rtf_mapper m = {.map = cats_eye_map, .ctx = &c, .input_z = 0, .aperture_z = 0, .aperture_radius = 5};
  double h[9], e[9];
  for (int i = 0; i < 9; i++) h[i] = 2.0 * i; /* centres 0 .. 8 mm apart: full overlap to a sliver */
  rtf_relillum_options o;
  rtf_relillum_options_default(&o);
  o.normalise = 0;
  rtf_error err;
  for (size_t grid = 64; grid <= 128; grid *= 2) {
    o.grid = grid;
    ck_assert_int_eq(rtf_relillum_mapper(&m, D, 9, h, &o, e, &err), RTF_OK);
    for (int i = 0; i < 9; i++) {
      double exact = lens_area(c.a, c.b, fabs(c.s) * h[i]);
      /* Relative to the full disc of radius b: the rows' midpoint rule in
       * y, worst next to the region's tips and corners; measured at most
       * 3.3e-4 (grid 64) and 8.5e-5 (grid 128), about quadratic in the
       * cell. Counting whole cells of the sampling disc, as the estimator
       * did before, misses by 2e-3 at grid 64, twice this bound. */
      double tol = grid == 64 ? 1e-3 : 3e-4;
      ck_assert_msg(fabs(e[i] * D * D - exact) <= tol * M_PI * c.b * c.b, "grid %zu, h %g: %.6g against %.6g",
                    grid, h[i], e[i] * D * D, exact);
    }
  }
}
END_TEST

static size_t read_curve(const char *rel, double *x, double *y, size_t max) {
  FILE *f = fopen(tcheck_reference(rel), "r");
  ck_assert_ptr_nonnull(f);
  size_t n = 0;
  while (n < max && fscanf(f, "%lf,%lf", &x[n], &y[n]) == 2) n++;
  fclose(f);
  return n;
}

static double lens_rmse(const char *lens_name, double film, const char *csv) {
  rtf_lens *lens;
  rtf_tracer *tr;
  rtf_error e;
  ck_assert_msg(rtf_lens_load(lens_name, &lens, &e) == RTF_OK, "%s", e.msg);
  ck_assert_int_eq(rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, NULL, &tr, &e), RTF_OK);
  if (film <= 0) ck_assert_int_eq(rtf_lens_focus(lens, RTF_LENS_REF_WAVELENGTH_NM, INFINITY, &film, &e), RTF_OK);
  rtf_mapper m;
  rtf_tracer_mapper(tr, &m);
  double zx[64], zy[64], ri[64];
  size_t n = read_curve(csv, zx, zy, 64);
  ck_assert_uint_gt(n, 10);
  rtf_relillum_options o;
  rtf_relillum_options_default(&o);
  o.grid = 192; /* 0.1 % quadrature error (above): far below the 0.02 asked */
  ck_assert_msg(rtf_relillum_mapper(&m, film, n, zx, &o, ri, &e) == RTF_OK, "%s", e.msg);
  double rmse = rtf_relillum_rmse(n, zx, ri, n, zx, zy);
  rtf_tracer_free(tr);
  rtf_lens_free(lens);
  return rmse;
}

START_TEST(dgauss_exact_matches_zemax) {
  /* The bound: an independent computation of the same definition
   * gets 0.018. */
  double r = lens_rmse("dgauss28deg", 57.315, "zemax-relative-illumination/dgauss28deg-relativeillum-zemax.csv");
  fprintf(stderr, "# dgauss28deg exact RI RMSE vs Zemax %.4f\n", r);
  ck_assert(r <= 0.02);
}
END_TEST

START_TEST(petzval_exact_matches_zemax) {
  /* paraxial focus; the independent computation gets 0.015 */
  double r = lens_rmse("petzval", 0, "zemax-relative-illumination/petzval-relativeillum-zemax.csv");
  fprintf(stderr, "# petzval exact RI RMSE vs Zemax %.4f\n", r);
  ck_assert(r <= 0.02);
}
END_TEST

START_TEST(dgauss_paper_ellipses_alone) {
  json_t *root = json_load_file(tcheck_reference("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"),
                                0, NULL);
  ck_assert_ptr_nonnull(root);
  json_t *obj = json_object_get(json_array_get(json_object_get(root, "polynomials"), 0), "raypass");
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_from_json(obj, &rp, &e), RTF_OK);
  double zx[64], zy[64], ri[64];
  size_t n = read_curve("zemax-relative-illumination/dgauss28deg-relativeillum-zemax.csv", zx, zy, 64);
  /* planeoffsetinput 0: the input plane is the sensor-side vertex */
  rtf_relillum_geometry g = {.film_distance = 57.315, .input_z = 0};
  rtf_relillum_options o;
  rtf_relillum_options_default(&o);
  o.grid = 192;
  ck_assert_int_eq(rtf_relillum_raypass(rp, &g, n, zx, &o, ri, &e), RTF_OK);
  double r = rtf_relillum_rmse(n, zx, ri, n, zx, zy);
  fprintf(stderr, "# dgauss28deg paper ellipses RI RMSE vs Zemax %.4f\n", r);
  /* the issue reports 0.021 for these ellipses; 0.03 allows our quadrature */
  ck_assert(r <= 0.03);
  rtf_raypass_free(rp);
  json_decref(root);
}
END_TEST

START_TEST(rmse_interpolates_with_zero_tail) {
  double h[3] = {0, 1, 2}, v[3] = {1, 0.5, 0.25};
  double rh[3] = {0.5, 2, 3}, rv[3] = {0.75, 0.25, 0};
  ck_assert_double_eq_tol(rtf_relillum_rmse(3, h, v, 3, rh, rv), 0, 1e-15);
  rv[2] = 0.3; /* beyond the curve it counts as 0 */
  ck_assert_double_eq_tol(rtf_relillum_rmse(3, h, v, 3, rh, rv), sqrt(0.09 / 3), 1e-15);
}
END_TEST

int main(void) {
  Suite *s = suite_create("relillum");
  TCase *t = tcase_create("relillum");
  tcase_set_timeout(t, 120);
  tcase_add_test(t, thin_aperture_is_analytic);
  tcase_add_test(t, rmse_interpolates_with_zero_tail);
  tcase_add_test(t, cats_eye_is_analytic);
  tcase_add_test(t, dgauss_exact_matches_zemax);
  tcase_add_test(t, petzval_exact_matches_zemax);
  tcase_add_test(t, dgauss_paper_ellipses_alone);
  suite_add_tcase(s, t);
  return tcheck_run(s);
}
