/* test_metrics.c: the measures rtf eval, sweep and choose share, against
 * closed forms: the common-random-number ESF of an ideal thin lens (a blur
 * disc), its repeatability, level crossings and RMSE of analytic curves,
 * landing distances and angles of known rays, pass/fail counts, and the
 * illumination of a mapper that passes nothing. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rtf.h"
#include "tcheck.h"

static void thin_setup(tcheck_thin *t, rtf_mapper *m, rtf_esf_opts *o) {
  t->F = 50;
  t->A = 5;
  *m = (rtf_mapper){.map = tcheck_thin_map, .ctx = t, .aperture_radius = 5};
  rtf_esf_opts_default(o);
  o->film_distance_mm = 52;
  o->object_z_mm = 2000;
  o->pixel_mm = 0.0001;
  o->rays_per_pixel = 20000;
}

START_TEST(thin_lens_defocus) {
  /* As in test_esf: object at 2000 mm images at v = 51.282 mm; a film at
   * 52 mm sees a blur disc of radius R = A (52 - v) / v = 0.0700 mm. The film
   * sees the dark side at negative x (the image is inverted): ESF(x) is the
   * part of the disc whose rays land on the bright side, tcheck_disc_esf(x, R). */
  tcheck_thin t;
  rtf_mapper m;
  rtf_esf_opts o;
  thin_setup(&t, &m, &o);
  double v = 1 / (1 / 50.0 - 1 / 2000.0), R = 5 * (52 - v) / v;
  double pos[41], e[41], e2[41];
  for (int i = 0; i < 41; i++) pos[i] = -0.1 + 0.005 * i;
  rtf_error err;
  /* The disc (radius 6) is wider than the aperture: rays beyond it fail. */
  ck_assert_int_eq(rtf_metrics_esf(&m, &o, 0, 6, pos, 41, e, &err), RTF_OK);
  /* cos^4 weights make the blur 1 % non-uniform at f/5; stratified sampling
   * at 20,000 rays per pixel leaves noise near 0.003: allow 0.01. */
  for (int i = 0; i < 41; i++)
    ck_assert_msg(fabs(e[i] - tcheck_disc_esf(pos[i], R)) < 0.01, "x=%g: %g vs %g", pos[i], e[i], tcheck_disc_esf(pos[i], R));
  /* Common random numbers: the same options give the same curve bit for bit. */
  ck_assert_int_eq(rtf_metrics_esf(&m, &o, 0, 6, pos, 41, e2, &err), RTF_OK);
  ck_assert_mem_eq(e, e2, sizeof e);
  /* and the library's own ESF agrees within both tolerances. */
  ck_assert_int_eq(rtf_esf_compute(&m, &o, pos, 41, e2, &err), RTF_OK);
  ck_assert_double_lt(rtf_metrics_rmse(41, e, e2), 0.01);
}
END_TEST

START_TEST(esf_refuses_bad_options) {
  tcheck_thin t;
  rtf_mapper m;
  rtf_esf_opts o;
  thin_setup(&t, &m, &o);
  double pos[1] = {0}, e[1];
  rtf_error err;
  ck_assert_int_eq(rtf_metrics_esf(&m, &o, 0, 0, pos, 1, e, &err), RTF_EINVAL);      /* no disc */
  ck_assert_int_eq(rtf_metrics_esf(&m, &o, -60, 6, pos, 1, e, &err), RTF_EINVAL);    /* disc behind the film */
  o.object_z_mm = -1;
  ck_assert_int_eq(rtf_metrics_esf(&m, &o, 0, 6, pos, 1, e, &err), RTF_EINVAL);      /* object behind the lens */
  /* A disc that misses the aperture entirely: no ray passes. */
  thin_setup(&t, &m, &o);
  t.A = 0.0;
  ck_assert_int_eq(rtf_metrics_esf(&m, &o, 0, 6, pos, 1, e, &err), RTF_EINVAL);
  ck_assert(strstr(err.msg, "no ray passes") != NULL);
}
END_TEST

START_TEST(crossings_and_rmse) {
  /* v = x on [0, 1]: the crossing of level L is L exactly (linear pieces). */
  double x[11], v[11], w[11];
  for (int i = 0; i < 11; i++) x[i] = 0.1 * i, v[i] = x[i] * x[i], w[i] = v[i] + 0.5;
  ck_assert_double_eq_tol(rtf_metrics_crossing(11, x, x, 0.25), 0.25, 1e-15);
  /* On x^2 the chord from (0.7, 0.49) to (0.8, 0.64) crosses 0.5 at 0.7 + 0.1 x 0.01 / 0.15. */
  ck_assert_double_eq_tol(rtf_metrics_crossing(11, x, v, 0.5), 0.7 + 0.1 * 0.01 / 0.15, 1e-12);
  ck_assert(isnan(rtf_metrics_crossing(11, x, v, 2)));
  ck_assert_double_eq(rtf_metrics_crossing(11, x, w, 0.1), 0); /* already above at the start */
  /* RMSE of a constant offset is the offset; NaN pairs are skipped. */
  ck_assert_double_eq_tol(rtf_metrics_rmse(11, v, w), 0.5, 1e-15);
  w[3] = NAN;
  ck_assert_double_eq_tol(rtf_metrics_rmse(11, v, w), 0.5, 1e-15);
  double a[1] = {NAN}, b[1] = {1};
  ck_assert(isnan(rtf_metrics_rmse(1, a, b)));
}
END_TEST

START_TEST(landing_angle_confusion) {
  /* Origins 3 and 4 mm apart across: 5 mm = 5000 um. */
  rtf_ray a = {{1, 2, 7}, {0, 0, 1}}, b = {{4, 6, 7}, {0, 0, 1}};
  ck_assert_double_eq_tol(rtf_metrics_landing_um(&a, &b), 5000, 1e-9);
  ck_assert_double_eq(rtf_metrics_landing_um(&a, &a), 0);
  /* A tilt of 1e-7 rad: acos(cos t) would lose it to rounding (cos t = 1 -
   * 5e-15), atan2 keeps it to a relative 1e-9. */
  double t = 1e-7, d[3] = {sin(t), 0, cos(t)}, z[3] = {0, 0, 1};
  ck_assert_double_eq_tol(rtf_metrics_angle_mrad(d, z), 1e-4, 1e-13);
  /* A right angle and an opposite direction. */
  double x[3] = {1, 0, 0}, mz[3] = {0, 0, -1};
  ck_assert_double_eq_tol(rtf_metrics_angle_mrad(x, z), 1e3 * M_PI / 2, 1e-12);
  ck_assert_double_eq_tol(rtf_metrics_angle_mrad(mz, z), 1e3 * M_PI, 1e-12);
  rtf_metrics_confusion c = {0};
  ck_assert(isnan(rtf_metrics_confusion_error(&c)));
  int model[] = {1, 1, 0, 0, 1}, lens[] = {1, 0, 1, 0, 1};
  for (int i = 0; i < 5; i++) rtf_metrics_confusion_add(&c, model[i], lens[i]);
  ck_assert_uint_eq(c.tp, 2);
  ck_assert_uint_eq(c.fp, 1);
  ck_assert_uint_eq(c.fn, 1);
  ck_assert_uint_eq(c.tn, 1);
  ck_assert_double_eq_tol(rtf_metrics_confusion_error(&c), 0.4, 1e-15);
}
END_TEST

static int dark(const void *ctx, const rtf_ray *in, rtf_ray *out) {
  (void)ctx, (void)in, (void)out;
  return 0;
}

START_TEST(relillum_of_nothing_is_dark) {
  rtf_mapper m = {.map = dark, .ctx = NULL, .aperture_radius = 5};
  double h[3] = {0, 1, 2}, ri[3] = {7, 7, 7};
  rtf_error err;
  ck_assert_int_eq(rtf_metrics_relillum(&m, 50, 3, h, 16, 1, ri, &err), RTF_OK);
  for (int i = 0; i < 3; i++) ck_assert_double_eq(ri[i], 0);
  /* The thin lens of aperture 5 mm at f = 50 mm, film at 52 mm: cos^4 falloff
   * on the axis side is 1 at h = 0 (normalised there). */
  tcheck_thin tl = {50, 5};
  rtf_mapper tm = {.map = tcheck_thin_map, .ctx = &tl, .aperture_radius = 5};
  ck_assert_int_eq(rtf_metrics_relillum(&tm, 52, 3, h, 32, 1, ri, &err), RTF_OK);
  ck_assert_double_eq_tol(ri[0], 1, 1e-12);
  /* Off axis the light falls (cos^4 and the oblique pupil): below 1. */
  ck_assert_double_lt(ri[2], 1);
  ck_assert_double_gt(ri[2], 0.9); /* 2 mm on a 52 mm film: cos^4 of 2.2 deg ~ 0.994 */
}
END_TEST

int main(void) {
  Suite *s = suite_create("metrics");
  TCase *tc = tcase_create("metrics");
  tcase_set_timeout(tc, 60);
  tcase_add_test(tc, thin_lens_defocus);
  tcase_add_test(tc, esf_refuses_bad_options);
  tcase_add_test(tc, crossings_and_rmse);
  tcase_add_test(tc, landing_angle_confusion);
  tcase_add_test(tc, relillum_of_nothing_is_dark);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
