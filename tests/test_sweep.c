/* test_sweep.c: the pieces of sweeps and model choice that the CLI tests
 * cannot pin down: the common-random-number ESF against an ideal thin lens's
 * closed form, its repeatability, level crossings and RMSE on analytic curves,
 * and the job list's order. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "rtf.h"
#include "tcheck.h"


static void thin_setup(tcheck_thin *t, rtf_mapper *m, rtf_esf_opts *o) {
  t->F = 50;
  t->A = 5;
  *m = (rtf_mapper){tcheck_thin_map, t, 0, 0, 5};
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
  ck_assert_int_eq(rtf_sweep_esf(&m, &o, 0, 6, pos, 41, e, &err), RTF_OK);
  /* cos^4 weights make the blur 1 % non-uniform at f/5; stratified sampling
   * at 20,000 rays per pixel leaves noise near 0.003: allow 0.01. */
  for (int i = 0; i < 41; i++)
    ck_assert_msg(fabs(e[i] - tcheck_disc_esf(pos[i], R)) < 0.01, "x=%g: %g vs %g", pos[i], e[i], tcheck_disc_esf(pos[i], R));
  /* Common random numbers: the same options give the same curve bit for bit. */
  ck_assert_int_eq(rtf_sweep_esf(&m, &o, 0, 6, pos, 41, e2, &err), RTF_OK);
  ck_assert_mem_eq(e, e2, sizeof e);
  /* and the library's own ESF agrees within both tolerances. */
  ck_assert_int_eq(rtf_esf_compute(&m, &o, pos, 41, e2, &err), RTF_OK);
  ck_assert_double_lt(rtf_sweep_rmse(41, e, e2), 0.01);
}
END_TEST

START_TEST(esf_refuses_bad_options) {
  tcheck_thin t;
  rtf_mapper m;
  rtf_esf_opts o;
  thin_setup(&t, &m, &o);
  double pos[1] = {0}, e[1];
  rtf_error err;
  ck_assert_int_eq(rtf_sweep_esf(&m, &o, 0, 0, pos, 1, e, &err), RTF_EINVAL);      /* no disc */
  ck_assert_int_eq(rtf_sweep_esf(&m, &o, -60, 6, pos, 1, e, &err), RTF_EINVAL);    /* disc behind the film */
  o.object_z_mm = -1;
  ck_assert_int_eq(rtf_sweep_esf(&m, &o, 0, 6, pos, 1, e, &err), RTF_EINVAL);      /* object behind the lens */
  /* A disc that misses the aperture entirely: no ray passes. */
  thin_setup(&t, &m, &o);
  t.A = 0.0;
  ck_assert_int_eq(rtf_sweep_esf(&m, &o, 0, 6, pos, 1, e, &err), RTF_EINVAL);
  ck_assert(strstr(err.msg, "no ray passes") != NULL);
}
END_TEST

START_TEST(crossings_and_rmse) {
  /* v = x on [0, 1]: the crossing of level L is L exactly (linear pieces). */
  double x[11], v[11], w[11];
  for (int i = 0; i < 11; i++) x[i] = 0.1 * i, v[i] = x[i] * x[i], w[i] = v[i] + 0.5;
  ck_assert_double_eq_tol(rtf_choose_crossing(11, x, x, 0.25), 0.25, 1e-15);
  /* On x^2 the chord from (0.7, 0.49) to (0.8, 0.64) crosses 0.5 at 0.7 + 0.1 x 0.01 / 0.15. */
  ck_assert_double_eq_tol(rtf_choose_crossing(11, x, v, 0.5), 0.7 + 0.1 * 0.01 / 0.15, 1e-12);
  ck_assert(isnan(rtf_choose_crossing(11, x, v, 2)));
  ck_assert_double_eq(rtf_choose_crossing(11, x, w, 0.1), 0); /* already above at the start */
  /* RMSE of a constant offset is the offset; NaN pairs are skipped. */
  ck_assert_double_eq_tol(rtf_sweep_rmse(11, v, w), 0.5, 1e-15);
  w[3] = NAN;
  ck_assert_double_eq_tol(rtf_sweep_rmse(11, v, w), 0.5, 1e-15);
  double a[1] = {NAN}, b[1] = {1};
  ck_assert(isnan(rtf_sweep_rmse(1, a, b)));
}
END_TEST

START_TEST(job_order) {
  rtf_sweep_options o;
  rtf_sweep_options_default(&o);
  int deg[] = {3, 5};
  size_t terms[] = {10, 20, 40};
  const rtf_raypass_method *rp[] = {&rtf_raypass_ellipse, &rtf_raypass_circles};
  o.degrees = deg;
  o.ndegrees = 2;
  o.terms = terms;
  o.nterms = 3;
  const rtf_select_method *sel[] = {&rtf_select_ols, &rtf_select_omp};
  o.selectors = sel;
  o.nselectors = 2;
  o.raypass = rp;
  o.nraypass = 2;
  rtf_recipe *j;
  size_t n;
  rtf_error err;
  ck_assert_int_eq(rtf_sweep_jobs(&o, &j, &n, &err), RTF_OK);
  /* Per ray-pass: 2 dense, 3 OLS, 3 OMP. */
  ck_assert_uint_eq(n, 16);
  char lab[128];
  rtf_recipe_label(&j[0], lab, sizeof lab);
  ck_assert_str_eq(lab, "dense,3,0,minimalellipse");
  rtf_recipe_label(&j[4], lab, sizeof lab);
  ck_assert_str_eq(lab, "ols,15,40,minimalellipse");
  rtf_recipe_label(&j[5], lab, sizeof lab);
  ck_assert_str_eq(lab, "omp,15,10,minimalellipse");
  rtf_recipe_label(&j[8], lab, sizeof lab);
  ck_assert_str_eq(lab, "dense,3,0,circles");
  rtf_free(j);
  o.ndegrees = 0;
  o.nselectors = 0;
  ck_assert_int_eq(rtf_sweep_jobs(&o, &j, &n, &err), RTF_EINVAL);
}
END_TEST

static void tiny_options(rtf_sweep_options *o, int *deg) {
  rtf_sweep_options_default(o);
  deg[0] = 2;
  o->degrees = deg;
  o->ndegrees = 1;
  o->plan.heights = 4;
  o->plan.rings = 3;
  o->rays_per_pixel = 16;
  o->esf_points = 5;
  o->ri_heights = 3;
  o->ri_grid = 8;
  o->eval_rays = 50;
  o->timing_rays = 64;
  o->timing_seconds = 0;
}

START_TEST(open_and_merge_survive_allocation_failures) {
  /* A finished one-job sweep, then opening and merging it again with the
   * N-th allocation failing, for every N until it succeeds: each attempt
   * must fail cleanly (a status, no crash) and leave the folder usable. */
  char dir[] = "/tmp/rtf-test-sweep-XXXXXX";
  ck_assert_ptr_nonnull(mkdtemp(dir));
  rtf_sweep_options o;
  int deg[1];
  tiny_options(&o, deg);
  rtf_sweep *sw;
  rtf_error err;
  ck_assert_msg(rtf_sweep_open(dir, "dgauss28deg", &o, NULL, NULL, &sw, &err) == RTF_OK, "%s", err.msg);
  ck_assert_msg(rtf_sweep_run_job(sw, 0, NULL, &err) == RTF_OK, "%s", err.msg);
  ck_assert_int_eq(rtf_sweep_merge(sw, NULL, &err), RTF_OK);
  rtf_sweep_free(sw);
  int ok = 0;
  long k;
  for (k = 0; k < 20000 && !ok; k++) {
    rtf_alloc_fail_after(k);
    int st = rtf_sweep_open(dir, "dgauss28deg", &o, NULL, NULL, &sw, &err);
    if (st == RTF_OK) {
      st = rtf_sweep_merge(sw, NULL, &err);
      rtf_sweep_free(sw);
    }
    rtf_alloc_fail_after(-1);
    if (st == RTF_OK) ok = 1;
    else ck_assert_msg(st != RTF_EINVAL, "k=%ld: %s", k, err.msg); /* never blamed on the options */
  }
  ck_assert_msg(ok, "no success after %ld allocations", k);
  ck_assert_msg(k > 10, "only %ld allocations: the hook did not bite", k);
  /* Clean up the folder the sweep made. */
  char cmd[128];
  snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
  ck_assert_int_eq(system(cmd), 0);
}
END_TEST

int main(void) {
  Suite *s = suite_create("sweep");
  TCase *tc = tcase_create("sweep");
  tcase_set_timeout(tc, 60);
  tcase_add_test(tc, thin_lens_defocus);
  tcase_add_test(tc, esf_refuses_bad_options);
  tcase_add_test(tc, crossings_and_rmse);
  tcase_add_test(tc, job_order);
  tcase_add_test(tc, open_and_merge_survive_allocation_failures);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
