/* test_recipe.c: the registries of ray-pass methods and selectors, and the
 * recipe's text form. Every registered ray-pass method is fitted to a pass
 * region known in closed form and must classify clear cases right and survive
 * its JSON round trip, so a method added to the registry is tested here
 * without a line of this file changing. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rtf.h"
#include "tcheck.h"

START_TEST(raypass_registry_names) {
  ck_assert_ptr_eq(rtf_raypass_method_find("minimalellipse"), &rtf_raypass_ellipse);
  ck_assert_ptr_eq(rtf_raypass_method_find("ellipse"), &rtf_raypass_ellipse); /* the alias */
  ck_assert_ptr_eq(rtf_raypass_method_find("circles"), &rtf_raypass_circles);
  ck_assert_ptr_eq(rtf_raypass_method_find("nnmask"), &rtf_raypass_nnmask);
  ck_assert_ptr_null(rtf_raypass_method_find("none"));
  ck_assert_ptr_null(rtf_raypass_method_find("square"));
  ck_assert_ptr_null(rtf_raypass_method_find(""));
  ck_assert_ptr_null(rtf_raypass_method_find(NULL));
  ck_assert_uint_ge(rtf_raypass_method_count(), 3);
  ck_assert_ptr_null(rtf_raypass_method_at(rtf_raypass_method_count()));
  for (size_t i = 0; i < rtf_raypass_method_count(); i++) {
    const rtf_raypass_method *m = rtf_raypass_method_at(i);
    ck_assert_ptr_nonnull(m);
    ck_assert_ptr_eq(rtf_raypass_method_find(rtf_raypass_method_id(m)), m);
    ck_assert_ptr_nonnull(rtf_raypass_method_summary(m));
    for (size_t j = 0; j < i; j++) /* no name registered twice */
      ck_assert_str_ne(rtf_raypass_method_id(m), rtf_raypass_method_id(rtf_raypass_method_at(j)));
  }
  ck_assert_str_eq(rtf_raypass_method_id(NULL), "none");
  char names[256];
  rtf_raypass_method_names(names, sizeof names, NULL);
  ck_assert_str_eq(names, "minimalellipse, circles, nnmask or radial");
  /* Truncation keeps the buffer terminated. */
  rtf_raypass_method_names(names, 8, NULL);
  ck_assert_uint_eq(strlen(names), 7);
}
END_TEST

START_TEST(select_registry_names) {
  ck_assert_ptr_eq(rtf_select_method_find("ols"), &rtf_select_ols);
  ck_assert_ptr_eq(rtf_select_method_find("omp"), &rtf_select_omp);
  ck_assert_ptr_null(rtf_select_method_find("lars"));
  ck_assert_ptr_null(rtf_select_method_find("OLS"));
  ck_assert_uint_eq(rtf_select_method_count(), 2);
  char names[64];
  rtf_select_method_names(names, sizeof names, NULL);
  ck_assert_str_eq(names, "ols or omp");
  for (size_t i = 0; i < rtf_select_method_count(); i++)
    ck_assert_ptr_nonnull(rtf_select_method_summary(rtf_select_method_at(i)));
}
END_TEST

/* Samples of a known pass region: at height r the ray passes when its
 * crossing (px, py) lies within 2 mm of (0, 0.5 r). A polar grid of
 * crossings out to 3.5 mm from that centre, three heights. */
#define NH 3
#define NRING 14
#define NANG 48
#define NS (NH * NRING * NANG)

static void region_samples(double *r, double *px, double *py, uint8_t *pass, size_t *hi,
                           double *heights, rtf_raypass_samples *s) {
  size_t n = 0;
  for (size_t k = 0; k < NH; k++) {
    heights[k] = (double)k;
    for (int a = 0; a < NRING; a++)
      for (int b = 0; b < NANG; b++) {
        double rad = 3.5 * (a + 0.5) / NRING, t = 2 * M_PI * (b + 0.5 * (a % 2)) / NANG;
        r[n] = heights[k];
        px[n] = rad * cos(t);
        py[n] = 0.5 * heights[k] + rad * sin(t);
        pass[n] = rad < 2;
        hi[n] = k;
        n++;
      }
  }
  *s = (rtf_raypass_samples){.n = n, .r = r, .px = px, .py = py, .pass = pass, .height_index = hi,
                             .nheights = NH, .heights = heights, .plane_distance = 17};
}

START_TEST(every_registered_method_fits_a_known_region) {
  static double r[NS], px[NS], py[NS], heights[NH];
  static uint8_t pass[NS];
  static size_t hi[NS];
  rtf_raypass_samples s;
  region_samples(r, px, py, pass, hi, heights, &s);
  for (size_t i = 0; i < rtf_raypass_method_count(); i++) {
    const rtf_raypass_method *m = rtf_raypass_method_at(i);
    rtf_raypass *rp = NULL, *back = NULL;
    rtf_error err;
    ck_assert_msg(rtf_raypass_fit(m, &s, NULL, &rp, &err) == RTF_OK, "%s: %s",
                  rtf_raypass_method_id(m), err.msg);
    ck_assert_str_eq(rtf_raypass_method_name(rp), rtf_raypass_method_id(m));
    /* Clear cases: the region's centre at each height, and points 0.6 mm
     * (more than two ring gaps of the sample grid, 0.25 mm) outside its edge
     * but inside the sampled disc. */
    for (size_t k = 0; k < NH; k++) {
      double c = 0.5 * heights[k];
      ck_assert_msg(rtf_raypass_pass(rp, heights[k], 0, c), "%s: centre at height %zu fails",
                    rtf_raypass_method_id(m), k);
      ck_assert_msg(rtf_raypass_pass(rp, heights[k], 0.7, c - 0.7), "%s: inner point at height %zu fails",
                    rtf_raypass_method_id(m), k);
      ck_assert_msg(!rtf_raypass_pass(rp, heights[k], 0, c + 2.6), "%s: point beyond the edge at "
                    "height %zu passes", rtf_raypass_method_id(m), k);
      ck_assert_msg(!rtf_raypass_pass(rp, heights[k], -1.9, c - 1.9), "%s: corner at height %zu "
                    "passes", rtf_raypass_method_id(m), k);
    }
    json_t *j = NULL;
    ck_assert_int_eq(rtf_raypass_to_json(rp, &j, &err), RTF_OK);
    ck_assert_str_eq(json_string_value(json_object_get(j, "method")), rtf_raypass_method_id(m));
    /* Every key the method writes is one the registry lists for it, so a
     * model reader never warns about a file raytransfer wrote. */
    const char *keys = rtf_raypass_method_json_keys(m);
    ck_assert_ptr_nonnull(keys);
    const char *key;
    json_t *val;
    json_object_foreach(j, key, val) {
      (void)val;
      if (!strcmp(key, "method") || !strcmp(key, "intersectPlaneDistance")) continue;
      size_t lk = strlen(key);
      const char *at = keys;
      while ((at = strstr(at, key)) && !((at == keys || at[-1] == ' ') && (at[lk] == ' ' || !at[lk]))) at++;
      ck_assert_msg(at != NULL, "%s writes \"%s\", which its registry line does not list (%s)",
                    rtf_raypass_method_id(m), key, keys);
    }
    ck_assert_int_eq(rtf_raypass_from_json(j, &back, &err), RTF_OK);
    json_decref(j);
    /* The file form is exact (17 digits): the same answers everywhere. */
    for (size_t q = 0; q < NS; q += 7)
      ck_assert_int_eq(rtf_raypass_classify(back, r[q], px[q], py[q]),
                       rtf_raypass_classify(rp, r[q], px[q], py[q]));
    rtf_raypass_free(back);
    rtf_raypass_free(rp);
  }
}
END_TEST

START_TEST(json_reader_takes_canonical_names_only) {
  rtf_error err;
  rtf_raypass *rp = NULL;
  json_t *j = json_pack("{s:s, s:f, s:[f], s:[f]}", "method", "ellipse", "intersectPlaneDistance", 17.0,
                        "radii", 1.0, "sensitivities", 0.0);
  ck_assert_int_eq(rtf_raypass_from_json(j, &rp, &err), RTF_EUNSUPPORTED);
  ck_assert_ptr_nonnull(strstr(err.msg, "minimalellipse, circles, nnmask or radial"));
  json_decref(j);
}
END_TEST

static void assert_same(const rtf_recipe *a, const rtf_recipe *b) {
  ck_assert_int_eq(a->sparse, b->sparse);
  if (!a->sparse) ck_assert_int_eq(a->degree, b->degree);
  else {
    ck_assert_int_eq(a->dictionary_degree, b->dictionary_degree);
    ck_assert_uint_eq(a->terms, b->terms);
    ck_assert_ptr_eq(a->selector, b->selector);
    ck_assert_double_eq(a->tol_position_um, b->tol_position_um);
    ck_assert_double_eq(a->tol_direction_mrad, b->tol_direction_mrad);
    ck_assert_double_eq(a->prune, b->prune);
    ck_assert_int_eq(a->joint, b->joint);
    ck_assert_uint_eq(a->holdout_every, b->holdout_every);
  }
  ck_assert_int_eq(a->parity, b->parity);
  ck_assert_int_eq(a->basis, b->basis);
  ck_assert_ptr_eq(a->raypass, b->raypass);
  if (a->raypass) ck_assert_double_eq(a->raypass_distance_mm, b->raypass_distance_mm);
  ck_assert_int_eq(a->output, b->output);
  if (a->output == RTF_RAYDATA_SPHERE) {
    ck_assert_double_eq(a->sphere_radius_mm, b->sphere_radius_mm);
    ck_assert_double_eq(a->sphere_centre_mm, b->sphere_centre_mm);
  }
}

START_TEST(text_form_round_trips) {
  static const char *const texts[] = {
      "",
      "dense=3 basis=legendre parity=off",
      "sparse=omp terms=40 raypass=circles",
      "sparse=ols max-degree=11 terms=200 tol-position=0.8 tol-direction=0.002 prune=0.5 joint=on",
      "dense=5 raypass=none output-surface=front",
      "sparse=ols output-surface=sphere:41.5,-3.25 raypass-distance=0.1 holdout-every=0",
      "raypass=ellipse output-surface=sphere:12",
  };
  for (size_t i = 0; i < sizeof texts / sizeof *texts; i++) {
    rtf_recipe a, b;
    rtf_error err;
    rtf_recipe_default(&a);
    ck_assert_msg(rtf_recipe_parse(texts[i], &a, &err) == RTF_OK, "%s: %s", texts[i], err.msg);
    ck_assert_msg(rtf_recipe_check(&a, &err) == RTF_OK, "%s: %s", texts[i], err.msg);
    char buf[512];
    size_t n = rtf_recipe_format(&a, buf, sizeof buf);
    ck_assert_uint_eq(n, strlen(buf));
    rtf_recipe_default(&b);
    ck_assert_int_eq(rtf_recipe_parse(buf, &b, &err), RTF_OK);
    assert_same(&a, &b);
    /* format is canonical: formatting the parsed text again changes nothing */
    char buf2[512];
    rtf_recipe_format(&b, buf2, sizeof buf2);
    ck_assert_str_eq(buf, buf2);
    /* A short buffer: terminated, and the full length still reported. */
    char small[16];
    ck_assert_uint_eq(rtf_recipe_format(&a, small, sizeof small), n);
    ck_assert_uint_eq(strlen(small), sizeof small - 1);
  }
  rtf_recipe d;
  rtf_recipe_default(&d);
  char buf[512];
  rtf_recipe_format(&d, buf, sizeof buf);
  ck_assert_str_eq(buf, "dense=8 basis=monomial parity=on raypass=minimalellipse raypass-distance=17 "
                        "output-surface=plane");
  /* Labels of tables and CSV files. */
  rtf_error err;
  ck_assert_int_eq(rtf_recipe_parse("sparse=omp terms=5 raypass=nnmask", &d, &err), RTF_OK);
  rtf_recipe_label(&d, buf, sizeof buf);
  ck_assert_str_eq(buf, "omp,15,5,nnmask");
  ck_assert_str_eq(rtf_recipe_method(&d), "omp");
}
END_TEST

START_TEST(bad_words_are_refused_by_name) {
  static const struct {
    const char *text, *says;
  } bad[] = {
      {"dense=0", "dense: 0 is outside"},
      {"dense=31", "dense: 31 is outside"},
      {"dense=8.5", "dense: '8.5' is not a whole number"},
      {"sparse=lars", "sparse: 'lars' is not ols or omp"},
      {"raypass=square", "raypass: 'square' is not minimalellipse, circles, nnmask, radial or none"},
      {"prune=1", "prune: 1 must lie in (0, 1)"},
      {"prune=-0.1", "prune: -0.1 is outside"},
      {"terms=0", "terms: 0 is outside"},
      {"tol-position=nan", "tol-position: 'nan' is not a finite number"},
      {"holdout-every=1", "holdout-every: 1 would hold out"},
      {"output-surface=sphere:-2", "output-surface: 'sphere:-2' is not plane, front or sphere:R[,C]"},
      {"output-surface=sphere:2,", "output-surface: 'sphere:2,'"},
      {"output-surface=cone", "output-surface: 'cone'"},
      {"joint=maybe", "joint: 'maybe' is not on or off"},
      {"abbe=3", "recipe: unknown key 'abbe'"},
      {"dense", "recipe: 'dense' is not key=value"},
      {"=8", "recipe: '=8' is not key=value"},
  };
  for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
    rtf_recipe r, before;
    rtf_recipe_default(&r);
    before = r;
    rtf_error err;
    ck_assert_msg(rtf_recipe_parse(bad[i].text, &r, &err) == RTF_EINVAL, "%s accepted", bad[i].text);
    ck_assert_msg(strstr(err.msg, bad[i].says) != NULL, "%s: '%s'", bad[i].text, err.msg);
    assert_same(&r, &before); /* a refused word changes nothing */
    /* The same refusal without an error record. */
    ck_assert_int_eq(rtf_recipe_parse(bad[i].text, &r, NULL), RTF_EINVAL);
  }
  /* Combinations only rtf_recipe_check sees. */
  static const char *const inconsistent[] = {"sparse=ols joint=on", "dense=4 prune=0.5",
                                             "sparse=ols basis=legendre"};
  for (size_t i = 0; i < sizeof inconsistent / sizeof *inconsistent; i++) {
    rtf_recipe r;
    rtf_recipe_default(&r);
    rtf_error err;
    ck_assert_int_eq(rtf_recipe_parse(inconsistent[i], &r, &err), RTF_OK);
    ck_assert_msg(rtf_recipe_check(&r, &err) == RTF_EINVAL, "%s passes the check", inconsistent[i]);
    ck_assert_int_eq(rtf_recipe_check(&r, NULL), RTF_EINVAL);
  }
}
END_TEST

START_TEST(build_options_carry_units_over) {
  rtf_recipe r;
  rtf_recipe_default(&r);
  rtf_error err;
  ck_assert_int_eq(rtf_recipe_parse("sparse=omp max-degree=9 terms=77 tol-position=0.8 "
                                    "tol-direction=2 prune=0.25 joint=on parity=off raypass=circles "
                                    "raypass-distance=12", &r, &err), RTF_OK);
  rtf_build_options o;
  rtf_recipe_build_options(&r, &o);
  ck_assert_int_eq(o.method, RTF_BUILD_SPARSE_OMP);
  ck_assert_ptr_eq(o.selector, &rtf_select_omp);
  ck_assert_int_eq(o.max_degree, 9);
  ck_assert_uint_eq(o.terms, 77);
  /* 0.8 um is 8e-4 mm and 2 mrad 2e-3 of a direction cosine: one rounding
   * of a product, so within an ulp or two. */
  ck_assert_double_eq_tol(o.tol_out[RTF_OUT_X], 8e-4, 1e-18);
  ck_assert_double_eq_tol(o.tol_out[RTF_OUT_Y], 8e-4, 1e-18);
  ck_assert_double_eq_tol(o.tol_out[RTF_OUT_Z], 8e-4, 1e-18);
  ck_assert_double_eq_tol(o.tol_out[RTF_OUT_DX], 2e-3, 1e-18);
  ck_assert_double_eq_tol(o.tol_out[RTF_OUT_DZ], 2e-3, 1e-18);
  ck_assert_double_eq(o.tol, 0);
  ck_assert_double_eq(o.prune, 0.25);
  ck_assert_int_eq(o.joint, 1);
  ck_assert_int_eq(o.parity, 0);
  ck_assert_ptr_eq(o.raypass, &rtf_raypass_circles);
  ck_assert_double_eq(o.raypass_distance, 12);
  /* And back: the same recipe (the output surface is the data's). */
  rtf_recipe b;
  rtf_recipe_from_build_options(&o, &b);
  ck_assert_double_eq_tol(b.tol_position_um, 0.8, 1e-15);
  ck_assert_double_eq_tol(b.tol_direction_mrad, 2, 1e-15);
  b.tol_position_um = r.tol_position_um;
  b.tol_direction_mrad = r.tol_direction_mrad;
  assert_same(&r, &b);
  /* A dense recipe makes a dense fit of its degree, whatever sparse keys say. */
  ck_assert_int_eq(rtf_recipe_parse("dense=6 terms=9", &r, &err), RTF_OK);
  rtf_recipe_build_options(&r, &o);
  ck_assert_int_eq(o.method, RTF_BUILD_DENSE);
  ck_assert_int_eq(o.degree, 6);
  rtf_raydata_plan plan;
  rtf_raydata_plan_default(&plan);
  ck_assert_int_eq(rtf_recipe_parse("output-surface=sphere:30,-2", &r, &err), RTF_OK);
  rtf_recipe_plan(&r, &plan);
  ck_assert_int_eq(plan.output, RTF_RAYDATA_SPHERE);
  ck_assert_double_eq(plan.sphere_radius_mm, 30);
  ck_assert_double_eq(plan.sphere_centre_mm, -2);
}
END_TEST

int main(void) {
  Suite *s = suite_create("recipe");
  TCase *tc = tcase_create("recipe");
  tcase_set_timeout(tc, 120);
  tcase_add_test(tc, raypass_registry_names);
  tcase_add_test(tc, select_registry_names);
  tcase_add_test(tc, every_registered_method_fits_a_known_region);
  tcase_add_test(tc, json_reader_takes_canonical_names_only);
  tcase_add_test(tc, text_form_round_trips);
  tcase_add_test(tc, bad_words_are_refused_by_name);
  tcase_add_test(tc, build_options_carry_units_over);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
