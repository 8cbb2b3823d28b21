/* test_esf.c: the edge-spread function against an ideal thin lens (whose
 * defocused blur is a uniform disc with a closed-form ESF) and the exact lens
 * against Zemax's geometric ESFs of the paper's lenses. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "render.h"
#include "rtf.h"
#include "tcheck.h"


START_TEST(thin_lens_defocus_is_a_uniform_disc) {
  /* F = 50, A = 5 (f/5); object at 2000 mm images at v = 1/(1/50 - 1/2000) =
   * 51.282 mm; a film at 52 mm is 0.718 mm behind, so the blur disc has radius
   * R = A (52 - v) / v = 0.0700 mm. */
  tcheck_thin t = {50, 5};
  rtf_mapper m = {.map = tcheck_thin_map, .ctx = &t, .aperture_radius = 5};
  double v = 1 / (1 / 50.0 - 1 / 2000.0), R = 5 * (52 - v) / v;
  rtf_esf_opts o;
  rtf_esf_opts_default(&o);
  o.film_distance_mm = 52;
  o.object_z_mm = 2000;
  o.pixel_mm = 0.0001; /* a 0.1 um pixel smooths the curve by far less than the tolerance */
  o.rays_per_pixel = 20000;
  double pos[41], e[41];
  for (int i = 0; i < 41; i++) pos[i] = -0.1 + 0.005 * i;
  rtf_error err;
  ck_assert_int_eq(rtf_esf_compute(&m, &o, pos, 41, e, &err), RTF_OK);
  /* The film-side rays are weighted by cos^4 and the blur disc is not quite
   * uniform off the chief ray at f/5 (1 % at the rim); stratified sampling
   * with 20,000 rays leaves noise near 0.003: allow 0.01. */
  for (int i = 0; i < 41; i++)
    ck_assert_msg(fabs(e[i] - tcheck_disc_esf(pos[i], R)) < 0.01, "x=%g: %g vs %g", pos[i], e[i],
                  tcheck_disc_esf(pos[i], R));
  /* Orientation y and an off-axis field give the same curve for this
   * rotationally symmetric, distortion-free lens, within the same tolerance. */
  o.orientation = 'y';
  o.field_height_mm = 1.0;
  double e2[41];
  ck_assert_int_eq(rtf_esf_compute(&m, &o, pos, 41, e2, &err), RTF_OK);
  for (int i = 0; i < 41; i++) ck_assert_double_eq_tol(e2[i], tcheck_disc_esf(pos[i], R), 0.015);
  double hw;
  o.rays_per_pixel = 4096;
  ck_assert_int_eq(rtf_esf_half_width(&m, &o, &hw, &err), RTF_OK);
  ck_assert(hw >= R && hw <= 2.5 * 1.25 * R);
}
END_TEST

START_TEST(bad_options) {
  tcheck_thin t = {50, 5};
  rtf_mapper m = {.map = tcheck_thin_map, .ctx = &t, .aperture_radius = 5};
  rtf_esf_opts o;
  rtf_esf_opts_default(&o);
  double p = 0, e;
  rtf_error err;
  ck_assert_int_eq(rtf_esf_compute(&m, &o, &p, 1, &e, &err), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(err.msg, "film distance"));
  o.film_distance_mm = 52;
  o.object_z_mm = 100;
  o.orientation = 'z';
  ck_assert_int_eq(rtf_esf_compute(&m, &o, &p, 1, &e, &err), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(err.msg, "orientation"));
  /* a field point beyond the aperture disc's reach passes nothing */
  o.orientation = 'x';
  t.A = 1e-9;
  ck_assert_int_ne(rtf_esf_compute(&m, &o, &p, 1, &e, &err), RTF_OK);
}
END_TEST

typedef struct zcase {
  const char *lens, *file;
  double object_mm, film_mm, rmse_max;
} zcase;

/* The paper's set-ups (tests/reference/README.md). The RMSE bounds are those
 * an independent computation reaches (0.008/0.005, 0.002/0.002, 0.004/0.002),
 * plus 0.003 for our Monte Carlo noise and pixel averaging. */
static const zcase zcases[] = {
    {"dgauss28deg", "zemax-esf/esf-dgauss28deg-c1.csv", 1000, 67.768, 0.011},
    {"dgauss28deg", "zemax-esf/esf-dgauss28deg-c2.csv", 1200, 67.768, 0.008},
    {"petzval", "zemax-esf/esf-petzval-c1.csv", 3000, 18.667, 0.005},
    {"petzval", "zemax-esf/esf-petzval-c2.csv", 3500, 18.667, 0.005},
    {"cooke40deg", "zemax-esf/esf-cooke40deg-c1.csv", 300, 51.915, 0.007},
    {"cooke40deg", "zemax-esf/esf-cooke40deg-c2.csv", 500, 51.915, 0.005},
};

static size_t read_zemax(const char *path, double *pos, double *ex, double *ey, size_t max) {
  FILE *f = fopen(path, "r");
  ck_assert_msg(f != NULL, "cannot open %s", path);
  char line[512];
  size_t n = 0;
  ck_assert_ptr_nonnull(fgets(line, sizeof line, f)); /* header */
  while (n < max && fgets(line, sizeof line, f)) {
    double p, lx, x, ly, y;
    if (sscanf(line, "%lf,%lf,%lf,%lf,%lf", &p, &lx, &x, &ly, &y) == 5)
      pos[n] = p, ex[n] = x, ey[n] = y, n++;
  }
  fclose(f);
  return n;
}

START_TEST(exact_lens_matches_zemax) {
  const zcase *c = &zcases[_i];
  rtf_lens *lens;
  rtf_tracer *tr;
  rtf_error err;
  ck_assert_msg(rtf_lens_load(c->lens, &lens, &err) == RTF_OK, "%s", err.msg);
  ck_assert_int_eq(rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, NULL, &tr, &err), RTF_OK);
  rtf_mapper m;
  rtf_tracer_mapper(tr, &m);
  double pos[200], ex[200], ey[200], e[200];
  size_t n = read_zemax(tcheck_reference(c->file), pos, ex, ey, 200);
  ck_assert_uint_gt(n, 50);
  rtf_esf_opts o;
  rtf_esf_opts_default(&o);
  o.film_distance_mm = c->film_mm;
  o.object_z_mm = lens->thickness + c->object_mm;
  o.rays_per_pixel = 4000;
  ck_assert_msg(rtf_esf_compute(&m, &o, pos, n, e, &err) == RTF_OK, "%s", err.msg);
  double s = 0, sy = 0;
  for (size_t i = 0; i < n; i++) s += (e[i] - ex[i]) * (e[i] - ex[i]);
  /* on axis the y profile is the same curve: check orientation y too, for
   * the first set-up (the others would only repeat it) */
  if (_i == 0) {
    o.orientation = 'y';
    ck_assert_int_eq(rtf_esf_compute(&m, &o, pos, n, e, &err), RTF_OK);
  }
  for (size_t i = 0; i < n; i++) sy += (e[i] - ey[i]) * (e[i] - ey[i]);
  double rmse = sqrt(s / n), rmsey = sqrt(sy / n);
  printf("# %s object %g mm film %g mm: ESF RMSE vs Zemax x %.4f", c->lens, c->object_mm,
         c->film_mm, rmse);
  if (_i == 0) printf(", orientation y %.4f", rmsey);
  printf("\n");
  ck_assert_msg(rmse < c->rmse_max, "%s at %g mm: RMSE %g", c->lens, c->object_mm, rmse);
  ck_assert_msg(rmsey < c->rmse_max, "%s at %g mm: RMSE y %g", c->lens, c->object_mm, rmsey);
  rtf_tracer_free(tr);
  rtf_lens_free(lens);
}
END_TEST

/* The paper's own Double Gauss RTF (fitted to Zemax ray data; tests/reference/
 * rtf-json) through the same ESF code: it must match Zemax about as well as
 * the exact lens does, and focusing it through its rays alone must land near
 * the film distance the paper used for 1 m (67.768 mm). */
START_TEST(paper_rtf_matches_zemax) {
  rtf_model *md;
  rtf_error err;
  ck_assert_msg(rtf_model_load(tcheck_reference("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"),
                               &md, &err) == RTF_OK, "%s", err.msg);
  rtf_model_mapper_ctx ctx = {md, rtf_model_wavelength_index(md, 550)};
  rtf_mapper m;
  rtf_model_mapper(&ctx, &m);
  double fd;
  ck_assert_int_eq(rtf_esf_focus(&m, md->thickness + 1000, &fd, &err), RTF_OK);
  /* a degree-5 fit moves the paraxial focus by tens of microns: 0.1 mm */
  ck_assert_msg(fabs(fd - 67.768) < 0.1, "model focus %g", fd);
  double pos[200], ex[200], ey[200], e[200];
  size_t n = read_zemax(tcheck_reference("zemax-esf/esf-dgauss28deg-c1.csv"), pos, ex, ey, 200);
  rtf_esf_opts o;
  rtf_esf_opts_default(&o);
  o.film_distance_mm = 67.768;
  o.object_z_mm = md->thickness + 1000;
  o.rays_per_pixel = 4000;
  ck_assert_msg(rtf_esf_compute(&m, &o, pos, n, e, &err) == RTF_OK, "%s", err.msg);
  double s = 0;
  for (size_t i = 0; i < n; i++) s += (e[i] - ex[i]) * (e[i] - ex[i]);
  printf("# paper RTF dgauss28deg 1000 mm: focus %.4f mm, ESF RMSE vs Zemax %.4f\n", fd, sqrt(s / n));
  /* the same bound as the exact lens at this set-up */
  ck_assert(sqrt(s / n) < 0.011);
  rtf_model_free(md);
}
END_TEST

START_TEST(focus_by_rays_matches_paraxial) {
  /* rtf_esf_focus sees only the mapper; rtf_lens_focus uses ABCD matrices.
   * The probe ray at 2 % of the aperture sees spherical aberration of order
   * (0.02)^2 of the marginal focus shift: well under 0.05 mm for these lenses. */
  const char *names[] = {"dgauss28deg", "petzval", "cooke40deg"};
  const double dist[] = {1000, 3000, 300};
  for (int k = 0; k < 3; k++) {
    rtf_lens *L;
    rtf_tracer *tr;
    rtf_error err;
    ck_assert_int_eq(rtf_lens_load(names[k], &L, &err), RTF_OK);
    ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, &err), RTF_OK);
    rtf_mapper m;
    rtf_tracer_mapper(tr, &m);
    double a, b;
    ck_assert_int_eq(rtf_lens_focus(L, 550, dist[k], &a, &err), RTF_OK);
    ck_assert_int_eq(rtf_esf_focus(&m, L->thickness + dist[k], &b, &err), RTF_OK);
    ck_assert_msg(fabs(a - b) < 0.05, "%s: paraxial %g, by rays %g", names[k], a, b);
    rtf_tracer_free(tr);
    rtf_lens_free(L);
  }
}
END_TEST

START_TEST(disc_estimator_integrates_the_pixel) {
  /* In focus an ideal thin lens images every film point to one object point
   * (x_o = -x u / v), so the pixel alone shapes the ESF: a ramp across the
   * pixel, ESF(x) = 1/2 + x / p clamped to [0, 1]. The estimator integrates
   * the pixel in closed form for each ray pair, so the ramp comes out to
   * rounding whatever the ray count (1e-12: a few thousand rounded sums). */
  tcheck_thin t = {50, 5};
  rtf_mapper m = {.map = tcheck_thin_map, .ctx = &t, .aperture_radius = 5};
  double v = 1 / (1 / 50.0 - 1 / 2000.0);
  rtf_esf_opts o;
  rtf_esf_opts_default(&o);
  o.film_distance_mm = v;
  o.object_z_mm = 2000;
  o.pixel_mm = 0.004;
  o.rays_per_pixel = 200;
  double pos[21], e[21], c[2] = {0, 0};
  for (int i = 0; i < 21; i++) pos[i] = -0.005 + 0.0005 * i;
  rtf_error err;
  ck_assert_int_eq(rtf_esf_disc(&m, &o, 0, c, 5, pos, 21, e, &err), RTF_OK);
  for (int i = 0; i < 21; i++) {
    double ramp = fmin(1, fmax(0, 0.5 + pos[i] / o.pixel_mm));
    ck_assert_msg(fabs(e[i] - ramp) < 1e-12, "x=%g: %.15g vs %.15g", pos[i], e[i], ramp);
  }
}
END_TEST

START_TEST(disc_estimator_is_quieter) {
  /* Defocused (the blur disc of thin_lens_defocus_is_a_uniform_disc, R =
   * 0.070 mm) with 4 um pixels: the closed form is the disc's ESF smoothed
   * by the pixel, which over 4 um moves it by less than 0.002. Both
   * estimators must follow it; and at the same rays per pixel the seed-to-
   * seed RMS of rtf_esf_disc (pixel integrated, pupil stratified over the
   * aimed disc) must be well below that of film points drawn at random
   * toward the whole disc (rtf_metrics_esf). */
  tcheck_thin t = {50, 5};
  rtf_mapper m = {.map = tcheck_thin_map, .ctx = &t, .aperture_radius = 5};
  double v = 1 / (1 / 50.0 - 1 / 2000.0), R = 5 * (52 - v) / v;
  rtf_esf_opts o;
  rtf_esf_opts_default(&o);
  o.film_distance_mm = 52;
  o.object_z_mm = 2000;
  o.pixel_mm = 0.004;
  o.rays_per_pixel = 2000;
  enum { N = 41 };
  double pos[N], a[N], b[N], p[N], q[N], c[2], rad;
  for (int i = 0; i < N; i++) pos[i] = -0.1 + 0.005 * i;
  rtf_error err;
  /* aimed at a disc twice the aperture: the aim finds the aperture again */
  ck_assert_int_eq(rtf_esf_aim(&m, &o, 0, 10, 0.1, c, &rad, &err), RTF_OK);
  ck_assert(hypot(c[0], c[1]) < 2 * 10.0 / 160); /* the centroid, to a grid cell */
  ck_assert(rad >= 5 && rad <= 1.1 * 5 + 4 * 20.0 / 160 + 1e-9);
  ck_assert_int_eq(rtf_esf_disc(&m, &o, 0, c, rad, pos, N, a, &err), RTF_OK);
  o.seed = 2;
  ck_assert_int_eq(rtf_esf_disc(&m, &o, 0, c, rad, pos, N, b, &err), RTF_OK);
  ck_assert_int_eq(rtf_metrics_esf(&m, &o, 0, 10, pos, N, q, &err), RTF_OK);
  o.seed = 1;
  ck_assert_int_eq(rtf_metrics_esf(&m, &o, 0, 10, pos, N, p, &err), RTF_OK);
  double dn = 0, dr = 0;
  for (int i = 0; i < N; i++) {
    /* cos^4 and the pixel: 0.01, as the test above allows */
    ck_assert_msg(fabs(a[i] - tcheck_disc_esf(pos[i], R)) < 0.01, "x=%g: %g vs %g", pos[i], a[i],
                  tcheck_disc_esf(pos[i], R));
    dn += (a[i] - b[i]) * (a[i] - b[i]);
    dr += (p[i] - q[i]) * (p[i] - q[i]);
  }
  dn = sqrt(dn / N), dr = sqrt(dr / N);
  fprintf(stderr, "# seed-to-seed ESF RMS at 2000 rays per pixel: disc %.2g, random film points %.2g\n", dn, dr);
  /* Measured 1.6x quieter here, where the blur (70 um) dwarfs the pixel and
   * the whole disc is only twice the aperture: the gain is the aim's (a
   * quarter of the rays wasted before). In rtf choose, with a disc 20 mm
   * wide and 4 um pixels, it is 3.6x. 1.25x leaves room and still says it. */
  ck_assert(dn < 0.8 * dr);
  /* bad options */
  ck_assert_int_eq(rtf_esf_disc(&m, &o, 0, c, 0, pos, N, a, &err), RTF_EINVAL);
  ck_assert(strstr(err.msg, "disc 0 mm") != NULL);
  ck_assert_int_eq(rtf_esf_disc(NULL, &o, 0, c, 5, pos, N, a, &err), RTF_EINVAL);
  double bad = NAN;
  ck_assert_int_eq(rtf_esf_disc(&m, &o, 0, c, 5, &bad, 1, a, &err), RTF_EINVAL);
  ck_assert(strstr(err.msg, "position 0") != NULL);
  /* an aperture far finer than the aim's grid: nothing found to pass */
  tcheck_thin pin = {50, 1e-4};
  rtf_mapper mp = {.map = tcheck_thin_map, .ctx = &pin, .aperture_radius = 1e-4};
  ck_assert_int_eq(rtf_esf_aim(&mp, &o, 0, 10, 0.1, c, &rad, &err), RTF_EINVAL);
  ck_assert(strstr(err.msg, "no ray passes") != NULL);
}
END_TEST

int main(void) {
  Suite *s = suite_create("esf");
  TCase *tc = tcase_create("esf");
  tcase_set_timeout(tc, 60);
  tcase_add_test(tc, thin_lens_defocus_is_a_uniform_disc);
  tcase_add_test(tc, bad_options);
  tcase_add_test(tc, disc_estimator_integrates_the_pixel);
  tcase_add_test(tc, disc_estimator_is_quieter);
  tcase_add_loop_test(tc, exact_lens_matches_zemax, 0, sizeof zcases / sizeof *zcases);
  tcase_add_test(tc, paper_rtf_matches_zemax);
  tcase_add_test(tc, focus_by_rays_matches_paraxial);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
