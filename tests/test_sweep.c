/* test_sweep.c: the pieces of sweeps that the CLI tests cannot pin down: the
 * job list's order, and opening and merging under allocation failures (the
 * measures themselves are tested in test_metrics). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "rtf.h"
#include "tcheck.h"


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

START_TEST(jobs_share_the_base) {
  rtf_sweep_options o;
  rtf_sweep_options_default(&o);
  rtf_error err;
  /* The defaults: 16 dense degrees, OLS and OMP over 40 budgets, the ray-pass
   * function auto (as rtf fit and rtf choose). */
  rtf_recipe *j;
  size_t n;
  ck_assert_int_eq(rtf_sweep_jobs(&o, &j, &n, &err), RTF_OK);
  ck_assert_uint_eq(n, 16 + 2 * 40);
  char lab[128];
  rtf_recipe_label(&j[n - 1], lab, sizeof lab);
  ck_assert_str_eq(lab, "omp,15,200,auto");
  rtf_free(j);
  /* Shared keys reach every job; those only a sparse fit reads stay off the
   * dense ones. */
  ck_assert_int_eq(rtf_recipe_parse("max-degree=9 tol-position=2 prune=0.5 parity=off "
                                    "raypass-distance=11 output-surface=front", &o.base, &err), RTF_OK);
  ck_assert_int_eq(rtf_sweep_jobs(&o, &j, &n, &err), RTF_OK);
  ck_assert_int_eq(j[0].sparse, 0);
  ck_assert_double_eq(j[0].prune, 0);
  ck_assert_double_eq(j[0].tol_position_um, 0);
  ck_assert_int_eq(j[0].parity, 0);
  ck_assert_double_eq(j[0].raypass_distance_mm, 11);
  ck_assert_int_eq(j[0].output, RTF_RAYDATA_FRONT);
  ck_assert_int_eq(j[16].sparse, 1);
  ck_assert_int_eq(j[16].dictionary_degree, 9);
  ck_assert_double_eq(j[16].prune, 0.5);
  ck_assert_double_eq(j[16].tol_position_um, 2);
  ck_assert_int_eq(j[16].output, RTF_RAYDATA_FRONT);
  rtf_free(j);
  /* A base no sparse job can take is refused, naming the first such job. */
  ck_assert_int_eq(rtf_recipe_parse("basis=legendre", &o.base, &err), RTF_OK);
  ck_assert_int_eq(rtf_sweep_jobs(&o, &j, &n, &err), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(err.msg, "job 16"));
  ck_assert_ptr_nonnull(strstr(err.msg, "Legendre"));
  ck_assert_int_eq(rtf_sweep_jobs(&o, &j, &n, NULL), RTF_EINVAL);
}
END_TEST

static void tiny_options(rtf_sweep_options *o, int *deg) {
  rtf_sweep_options_default(o);
  deg[0] = 2;
  o->degrees = deg;
  o->ndegrees = 1;
  o->nselectors = 0; /* dense only */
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
  tcase_add_test(tc, job_order);
  tcase_add_test(tc, jobs_share_the_base);
  tcase_add_test(tc, open_and_merge_survive_allocation_failures);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
