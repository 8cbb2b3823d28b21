/* test_pbrt.c: files as pbrt-v4's raytransfer camera reads them. The pbrt view
 * (pbrtview.h) against closed forms worked out by hand from the camera's
 * rules, and against rtf's own view of every kind of model rtf writes and of
 * the paper's two files: the two must agree within float rounding on rays
 * inside the fitted domain. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "build.h"
#include "evaluate.h"
#include "model.h"
#include "pbrtview.h"
#include "rtf.h"
#include "tcheck.h"

/* Float rounding bounds for the agreement of the two views. Positions: the
 * outputs are sums of up to ~100 single-precision terms of size up to the
 * ~100 mm coordinates, each off by ~6e-8 of itself: measured at most 0.07 um
 * (0.23 um on the extrapolated heights of the paper's Petzval file); 1 um is
 * far below any fit error (microns) and far above rounding. Directions:
 * measured at most 2.8 urad (wide-angle lens, dz from the square root near
 * grazing rays, where float rounding of dx, dy is amplified); 20 urad. */
#define POS_UM 1.0
#define DIR_URAD 20.0

static rtf_lens *lens(const char *name) {
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_load(name, &L, &e) == RTF_OK, "%s", e.msg);
  return L;
}

static void check_agree(const rtf_model *m, const rtf_pbrtview *v, double hmax, int same_raypass,
                        const char *what) {
  for (size_t i = 0; i < m->nwl; i++) {
    rtf_pbrt_compare c;
    rtf_error e;
    ck_assert_msg(rtf_pbrtview_compare(m, v, i, 20000, 7, hmax, &c, &e) == RTF_OK, "%s", e.msg);
    /* Enough rays pass both to mean something. */
    ck_assert_msg(c.both_pass > c.rays / 10, "%s: %zu of %zu pass both", what, c.both_pass, c.rays);
    ck_assert_msg(c.position_um_max < POS_UM, "%s, wl %zu: position differs by %g um", what, i,
                  c.position_um_max);
    ck_assert_msg(c.direction_urad_max < DIR_URAD, "%s, wl %zu: direction differs by %g urad",
                  what, i, c.direction_urad_max);
    /* The same ray-pass function in both: only rays within rounding of its
     * boundary may flip (a few per 10,000). */
    if (same_raypass)
      ck_assert_msg(c.pass_differ <= c.rays / 2000, "%s, wl %zu: pass/fail differs on %zu of %zu",
                    what, i, c.pass_differ, c.rays);
  }
}

/* ---- the paper's files ---- */

static const char *refs[] = {"rtf-json/dgauss28deg-zemax-poly5-raytransfer.json",
                             "rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json"};
/* Heights to compare on: the ellipses' own last height (0: from the file);
 * the Petzval circles extrapolate, so its traced field, 19.26 mm on the
 * input plane 5 mm behind the lens (rtf trace petzval --input-offset 5). */
static const double ref_hmax[] = {0, 19};

START_TEST(paper_files_agree) {
  rtf_model *m;
  rtf_pbrtview *v;
  rtf_error e;
  const char *p = tcheck_reference(refs[_i]);
  ck_assert_msg(rtf_model_load(p, &m, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_pbrtview_load(p, &v, &e) == RTF_OK, "%s", e.msg);
  check_agree(m, v, ref_hmax[_i], 1, refs[_i]);
  rtf_pbrtview_free(v);
  rtf_model_free(m);
}
END_TEST

/* ---- every kind of model rtf writes ---- */

typedef struct kind {
  const char *name, *lens;
  int output;                 /* RTF_RAYDATA_ */
  const char *raypass;        /* NULL: none */
  double in_off, out_off;
  int legendre, sparse, nwl;
  double stop_scale;          /* circles: set-stop factor, 0: none */
} kind;

static const kind kinds[] = {
    {"plane, ellipses, offsets 3 / 7 mm", "dgauss28deg", RTF_RAYDATA_PLANE, "minimalellipse", 3, 7, 0, 0, 1, 0},
    {"plane, circles", "dgauss28deg", RTF_RAYDATA_PLANE, "circles", 0, 0, 0, 0, 1, 0},
    {"plane, nearest-neighbour mask", "dgauss28deg", RTF_RAYDATA_PLANE, "nnmask", 0, 2, 0, 0, 1, 0},
    {"plane, no ray-pass", "dgauss28deg", RTF_RAYDATA_PLANE, NULL, 1, 5, 0, 0, 1, 0},
    {"front surface (wide angle)", "wideangle200deg", RTF_RAYDATA_FRONT, "minimalellipse", 0, 0, 0, 0, 1, 0},
    {"sphere output", "petzval", RTF_RAYDATA_SPHERE, "minimalellipse", 0, 0, 0, 0, 1, 0},
    {"three wavelengths", "dgauss28deg", RTF_RAYDATA_PLANE, "minimalellipse", 0, 4, 0, 0, 3, 0},
    {"Legendre basis", "dgauss28deg", RTF_RAYDATA_PLANE, "minimalellipse", 0, 0, 1, 0, 1, 0},
    {"sparse OLS", "cooke40deg", RTF_RAYDATA_PLANE, "minimalellipse", 0, 0, 0, 1, 1, 0},
    {"circles after set-stop 0.7", "dgauss28deg", RTF_RAYDATA_PLANE, "circles", 0, 0, 0, 0, 1, 0.7},
};

static const rtf_raypass_method *method_named(const char *s) {
  if (!s) return NULL;
  if (!strcmp(s, "circles")) return &rtf_raypass_circles;
  if (!strcmp(s, "nnmask")) return &rtf_raypass_nnmask;
  return &rtf_raypass_ellipse;
}

static rtf_model *fit_kind(const kind *k) {
  rtf_lens *L = lens(k->lens);
  rtf_error e;
  rtf_raydata *sets[3];
  static const double nm[3] = {486, 550, 656};
  for (int w = 0; w < k->nwl; w++) {
    rtf_tracer *tr;
    ck_assert_int_eq(rtf_tracer_new(L, k->nwl > 1 ? nm[w] : 550, NULL, &tr, &e), RTF_OK);
    rtf_raydata_plan p;
    rtf_raydata_plan_default(&p);
    p.heights = 9;
    p.rings = 8;
    p.angle_factor = 10;
    p.input_offset_mm = k->in_off;
    p.output_offset_mm = k->out_off;
    p.output = k->output;
    if (k->output == RTF_RAYDATA_SPHERE) {
      p.sphere_radius_mm = 30;
      p.sphere_centre_mm = 0;
    }
    ck_assert_msg(rtf_raydata_generate(tr, &p, &sets[w], &e) == RTF_OK, "%s", e.msg);
    rtf_tracer_free(tr);
  }
  rtf_lens_free(L);
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.degree = 5;
  o.basis = k->legendre ? RTF_BASIS_LEGENDRE : RTF_BASIS_MONOMIAL;
  if (k->sparse) {
    o.method = RTF_BUILD_SPARSE_OLS;
    o.terms = 20;
    o.max_degree = 9;
  }
  o.raypass = method_named(k->raypass);
  rtf_model *m;
  rtf_build_report rep;
  const rtf_raydata *cs[3] = {sets[0], sets[1], sets[2]};
  ck_assert_msg(rtf_build_model(cs, (size_t)k->nwl, &o, &m, &rep, &e) == RTF_OK, "%s: %s",
                k->name, e.msg);
  for (int w = 0; w < k->nwl; w++) rtf_raydata_free(sets[w]);
  if (k->stop_scale > 0)
    ck_assert_int_eq(rtf_raypass_circles_scale_stop(m->wl[0].raypass, k->stop_scale, &e), RTF_OK);
  return m;
}

START_TEST(written_models_agree) {
  const kind *k = &kinds[_i];
  rtf_model *fitted = fit_kind(k), *m;
  rtf_pbrtview *v;
  rtf_error e;
  char path[] = "/tmp/rtf-pbrt-XXXXXX";
  int fd = mkstemp(path);
  ck_assert_int_ge(fd, 0);
  ck_assert_msg(rtf_model_save(fitted, path, &e) == RTF_OK, "%s", e.msg);
  /* pbrt-v4 loads every file rtf writes. */
  ck_assert_msg(rtf_pbrtview_load(path, &v, &e) == RTF_OK, "%s: %s", k->name, e.msg);
  ck_assert_msg(rtf_model_load(path, &m, &e) == RTF_OK, "%s", e.msg);
  ck_assert_uint_eq(rtf_pbrtview_nwavelengths(v), m->nwl);
  /* rtf reads back its own ray-pass function, whatever pbrt-v4 gets. */
  for (size_t i = 0; i < m->nwl; i++) {
    const rtf_raypass *a = fitted->wl[i].raypass, *b = m->wl[i].raypass;
    ck_assert_int_eq(!a, !b);
    if (a) ck_assert_str_eq(rtf_raypass_method_name(a), rtf_raypass_method_name(b));
  }
  int same = !k->raypass || strcmp(k->raypass, "nnmask");
  check_agree(m, v, 0, same, k->name);
  if (!same) {
    /* The mask's stand-in: minimal ellipses around what it passes. They
     * pass nearly all the mask passes (grid sampling of its edge loses
     * under 1 %) and more where the mask's region is not convex. */
    rtf_pbrt_compare c;
    ck_assert_int_eq(rtf_pbrtview_compare(m, v, 0, 20000, 7, 0, &c, &e), RTF_OK);
    ck_assert_msg(c.rtf_only < c.both_pass / 100, "mask passes %zu the ellipses do not (%zu both)",
                  c.rtf_only, c.both_pass);
  }
  unlink(path);
  close(fd);
  rtf_pbrtview_free(v);
  rtf_model_free(m);
  rtf_model_free(fitted);
}
END_TEST

/* ---- the camera's rules, by hand ---- */

static rtf_pbrtview *view_of(const char *json) {
  rtf_pbrtview *v;
  rtf_error e;
  ck_assert_msg(rtf_pbrtview_parse(json, strlen(json), "test", &v, &e) == RTF_OK, "%s", e.msg);
  return v;
}

static rtf_model *model_of(const char *json) {
  rtf_model *m;
  rtf_error e;
  ck_assert_msg(rtf_model_parse(json, strlen(json), "test", &m, &e) == RTF_OK, "%s", e.msg);
  return m;
}

#define PASSALL "\"raypass\": {\"method\": \"circles\", \"radii\": [1e6], \"sensitivities\": [0], " \
                "\"intersectPlaneDistance\": 10}"
#define P(name, c, r, dx, dy) \
  "{\"outputname\": \"" name "\", \"coeff\": [" c "], \"termr\": [" r "], \"termdx\": [" dx \
  "], \"termdy\": [" dy "]}"

START_TEST(output_offset_needs_outz) {
  /* Identity-like map: out y = r, out dx = dx, out dy = dy; thickness 50,
   * output offset 7, no outz: pbrt-v4 puts the output at z = 50 (it never
   * reads planeoffsetoutput), rtf at 57. */
  const char *f = "{\"thickness\": 50, \"planeoffsetinput\": 0, \"planeoffsetoutput\": 7, "
                  "\"polynomials\": [{\"wavelength_nm\": 550, " PASSALL ", \"poly\": ["
                  P("outx", "0", "0", "0", "0") "," P("outy", "1", "1", "0", "0") ","
                  P("outdx", "1", "0", "1", "0") "," P("outdy", "1", "0", "0", "1") "]}]}";
  rtf_pbrtview *v = view_of(f);
  rtf_model *m = model_of(f);
  rtf_ray in = {{0, 2, 0}, {0, 0.1, sqrt(0.99)}}, a, b;
  ck_assert_int_eq(rtf_pbrtview_apply(v, 0, &in, &b, NULL), RTF_MODEL_PASS);
  ck_assert_int_eq(rtf_model_apply(m, 0, &in, &a), RTF_MODEL_PASS);
  /* Float rounding of 50 mm as metres (4e-6 mm), and pbrt's Transform
   * moving the origin along the ray by its rounding bound (gamma(3) x 0.05 m,
   * 2e-5 mm): 5e-5 mm. */
  ck_assert_msg(fabs(b.o[2] - 50) < 5e-5, "pbrt z %.9g", b.o[2]);
  ck_assert_msg(fabs(a.o[2] - 57) < 1e-12, "rtf z %.17g", a.o[2]);
  /* pbrt's Transform moves the output origin along the ray by the rounding
   * bound of its 50 mm z (about 2e-6 mm); 1e-5 mm */
  ck_assert_msg(fabs(b.o[1] - 2) < 1e-5 && fabs(a.o[1] - 2) < 1e-12, "y %.9g %.17g", b.o[1], a.o[1]);
  /* Written by rtf, the offset becomes a constant outz: both land at 57. */
  rtf_pbrtview *w;
  rtf_error e;
  ck_assert_int_eq(rtf_pbrtview_from_model(m, &w, &e), RTF_OK);
  ck_assert_int_eq(rtf_pbrtview_apply(w, 0, &in, &b, NULL), RTF_MODEL_PASS);
  ck_assert_msg(fabs(b.o[2] - 57) < 5e-5, "written: pbrt z %.9g", b.o[2]); /* as above */
  rtf_pbrtview_free(w);
  rtf_pbrtview_free(v);
  rtf_model_free(m);
}
END_TEST

START_TEST(on_axis_turn) {
  /* out x = dy (rotated frame): not rotationally symmetric at r = 0, so the
   * turn shows. pbrt-v4 turns an on-axis ray by 90 degrees (atan2(0, 0) =
   * 0): rotated (dx', dy') = (-dy, dx), out x' = dx, out y' = 0, turned
   * back by -90 degrees: (X, Y) = (y', -x') = (0, -dx). */
  const char *f = "{\"thickness\": 10, \"polynomials\": [{\"wavelength_nm\": 550, " PASSALL
                  ", \"poly\": [" P("outx", "1", "0", "0", "1") "," P("outy", "0", "0", "0", "0")
                  "," P("outdx", "1", "0", "1", "0") "," P("outdy", "1", "0", "0", "1") "]}]}";
  rtf_pbrtview *v = view_of(f);
  rtf_model *m = model_of(f);
  rtf_ray in = {{0, 0, 0}, {0.3, 0.1, sqrt(0.9)}}, a, b;
  ck_assert_int_eq(rtf_pbrtview_apply(v, 0, &in, &b, NULL), RTF_MODEL_PASS);
  ck_assert_int_eq(rtf_model_apply(m, 0, &in, &a), RTF_MODEL_PASS);
  /* float rounding of sin/cos of 90 degrees: ~1e-7 of the 0.3 mm */
  ck_assert_msg(fabs(b.o[0]) < 1e-6 && fabs(b.o[1] + 0.3) < 1e-6, "pbrt (%g, %g)", b.o[0], b.o[1]);
  ck_assert_msg(fabs(a.o[0]) < 1e-15 && fabs(a.o[1] + 0.3) < 1e-15, "rtf (%g, %g)", a.o[0], a.o[1]);
  /* The direction is the input's in both (identity dx, dy). */
  ck_assert_msg(fabs(a.d[0] - 0.3) < 1e-12 && fabs(b.d[0] - 0.3) < 1e-6, "dx %g %g", a.d[0], b.d[0]);
  rtf_pbrtview_free(v);
  rtf_model_free(m);
}
END_TEST

START_TEST(dz_sign_rule) {
  /* out dx = 0.6, dy = 0, dz polynomial -5: pbrt-v4 keeps dx, dy and takes
   * dz = sign(-5) sqrt(1 - 0.36) = -0.8, not (0.6, 0, -5) / |.|. The origin
   * on +y needs no turn. */
  const char *f = "{\"thickness\": 10, \"useDZpolynomial\": %s, \"polynomials\": [{\"wavelength_nm\": "
                  "550, " PASSALL ", \"poly\": [" P("outx", "0", "0", "0", "0") ","
                  P("outy", "1", "1", "0", "0") "," P("outz", "0", "0", "0", "0") ","
                  P("outdx", "0.6", "0", "0", "0") "," P("outdy", "0", "0", "0", "0") ","
                  P("outdz", "-5", "0", "0", "0") "]}]}";
  char buf[2048];
  snprintf(buf, sizeof buf, f, "true");
  rtf_pbrtview *v = view_of(buf);
  rtf_model *m = model_of(buf);
  rtf_ray in = {{0, 1, 0}, {0, 0, 1}}, a, b;
  ck_assert_int_eq(rtf_pbrtview_apply(v, 0, &in, &b, NULL), RTF_MODEL_PASS);
  ck_assert_int_eq(rtf_model_apply(m, 0, &in, &a), RTF_MODEL_PASS);
  ck_assert_msg(fabs(b.d[0] - 0.6) < 1e-6 && fabs(b.d[2] + 0.8) < 1e-6, "pbrt (%g, %g)", b.d[0], b.d[2]);
  ck_assert_msg(fabs(a.d[0] - 0.6) < 1e-15 && fabs(a.d[2] + 0.8) < 1e-15, "rtf (%g, %g)", a.d[0], a.d[2]);
  rtf_pbrtview_free(v);
  rtf_model_free(m);
  /* pbrt-v4 takes only a JSON boolean: 1 counts as false there, so dz is
   * the positive root (rtf's reader accepts 1; rtf writes booleans). */
  snprintf(buf, sizeof buf, f, "1");
  v = view_of(buf);
  ck_assert_int_eq(rtf_pbrtview_apply(v, 0, &in, &b, NULL), RTF_MODEL_PASS);
  ck_assert_msg(fabs(b.d[2] - 0.8) < 1e-6, "pbrt dz %g", b.d[2]);
  rtf_pbrtview_free(v);
}
END_TEST

START_TEST(files_pbrt_cannot_load) {
  static const char *bad[][2] = {
      /* no ray-pass key at all */
      {"{\"thickness\": 1, \"polynomials\": [{\"wavelength_nm\": 550, \"poly\": ["
       P("outx", "0", "0", "0", "0") "]}]}", "no \"raypass\""},
      /* a method pbrt-v4 does not know */
      {"{\"thickness\": 1, \"polynomials\": [{\"wavelength_nm\": 550, \"raypass\": {\"method\": "
       "\"nnmask\", \"intersectPlaneDistance\": 17}, \"poly\": [" P("outx", "0", "0", "0", "0") "]}]}",
       "\"nnmask\""},
      /* a scalar where pbrt-v4 indexes an array */
      {"{\"thickness\": 1, \"polynomials\": [{\"wavelength_nm\": 550, " PASSALL ", \"poly\": "
       "[{\"outputname\": \"outx\", \"coeff\": 1, \"termr\": [0], \"termdx\": [0], \"termdy\": [0]}]}]}",
       "coeff"},
      {"{\"thickness\": 1, \"polynomials\": []}", "polynomials"},
  };
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    rtf_pbrtview *v = (rtf_pbrtview *)1;
    rtf_error e;
    ck_assert_int_eq(rtf_pbrtview_parse(bad[i][0], strlen(bad[i][0]), "f", &v, &e), RTF_EPARSE);
    ck_assert_ptr_null(v);
    ck_assert_msg(strstr(e.msg, bad[i][1]), "%zu: %s", i, e.msg);
    /* NULL error: still the status */
    ck_assert_int_eq(rtf_pbrtview_parse(bad[i][0], strlen(bad[i][0]), "f", &v, NULL), RTF_EPARSE);
  }
}
END_TEST

START_TEST(none_written_as_pass_everything) {
  /* A model without a ray-pass function: pbrt-v4 gets circles that pass
   * everything, rtf reads back "none". */
  rtf_model *m;
  rtf_error e;
  ck_assert_int_eq(rtf_model_new("t", 10, 0, 0, 0, &m, &e), RTF_OK);
  int present[RTF_OUT_COUNT] = {1, 1, 0, 1, 1, 0};
  rtf_poly p[RTF_OUT_COUNT];
  memset(p, 0, sizeof p);
  int a0[1] = {0}, a1[1] = {1};
  double one = 1;
  rtf_terms t0, tr, tx, ty;
  ck_assert_int_eq(rtf_terms_list(1, a0, a0, a0, &t0, &e), RTF_OK);
  ck_assert_int_eq(rtf_terms_list(1, a1, a0, a0, &tr, &e), RTF_OK);
  ck_assert_int_eq(rtf_terms_list(1, a0, a1, a0, &tx, &e), RTF_OK);
  ck_assert_int_eq(rtf_terms_list(1, a0, a0, a1, &ty, &e), RTF_OK);
  double zero = 0;
  ck_assert_int_eq(rtf_poly_init(&p[RTF_OUT_X], &t0, &zero, &e), RTF_OK);
  ck_assert_int_eq(rtf_poly_init(&p[RTF_OUT_Y], &tr, &one, &e), RTF_OK);
  ck_assert_int_eq(rtf_poly_init(&p[RTF_OUT_DX], &tx, &one, &e), RTF_OK);
  ck_assert_int_eq(rtf_poly_init(&p[RTF_OUT_DY], &ty, &one, &e), RTF_OK);
  ck_assert_int_eq(rtf_model_add_wavelength(m, 550, present, p, NULL, &e), RTF_OK);
  json_t *root;
  ck_assert_int_eq(rtf_model_to_json(m, &root, &e), RTF_OK);
  json_t *rp = json_object_get(json_array_get(json_object_get(root, "polynomials"), 0), "raypass");
  ck_assert_str_eq(json_string_value(json_object_get(rp, "method")), "circles");
  json_t *rich = json_array_get(json_object_get(json_object_get(root, "raytransfer"), "raypass"), 0);
  ck_assert_str_eq(json_string_value(json_object_get(rich, "method")), "none");
  char *s = json_dumps(root, JSON_REAL_PRECISION(17));
  rtf_model *back;
  ck_assert_int_eq(rtf_model_parse(s, strlen(s), "back", &back, &e), RTF_OK);
  ck_assert_ptr_null(back->wl[0].raypass);
  /* Far off the axis and steep, pbrt-v4's view still passes the ray. */
  rtf_pbrtview *v;
  ck_assert_int_eq(rtf_pbrtview_parse(s, strlen(s), "back", &v, &e), RTF_OK);
  rtf_ray in = {{300, -400, 0}, {0.6, 0.5, sqrt(0.39)}}, o;
  ck_assert_int_eq(rtf_pbrtview_apply(v, 0, &in, &o, NULL), RTF_MODEL_PASS);
  free(s);
  json_decref(root);
  rtf_pbrtview_free(v);
  rtf_model_free(back);
  rtf_model_free(m);
  rtf_terms_free(&t0);
  rtf_terms_free(&tr);
  rtf_terms_free(&tx);
  rtf_terms_free(&ty);
  for (int k = 0; k < RTF_OUT_COUNT; k++) rtf_poly_free(&p[k]);
}
END_TEST

START_TEST(eval_as_pbrt) {
  /* rtf eval --as pbrt on a file whose views agree: the same error against
   * the exact lens within rounding (float landing points: 0.1 um). */
  rtf_model *m;
  rtf_pbrtview *v;
  rtf_error e;
  const char *p = tcheck_reference(refs[0]);
  ck_assert_int_eq(rtf_model_load(p, &m, &e), RTF_OK);
  ck_assert_int_eq(rtf_pbrtview_load(p, &v, &e), RTF_OK);
  rtf_lens *L = lens("dgauss28deg");
  rtf_eval_options o;
  rtf_eval_options_default(&o);
  o.rays = 5000;
  rtf_eval_result a, b;
  ck_assert_int_eq(rtf_eval_lens(m, L, &o, &a, &e), RTF_OK);
  o.pbrt = v;
  ck_assert_int_eq(rtf_eval_lens(m, L, &o, &b, &e), RTF_OK);
  ck_assert_uint_eq(a.rays, b.rays);
  ck_assert_msg(labs((long)a.both_pass - (long)b.both_pass) <= 2, "%zu %zu", a.both_pass, b.both_pass);
  ck_assert_msg(fabs(a.position_um.rms - b.position_um.rms) < 0.1, "%g %g", a.position_um.rms,
                b.position_um.rms);
  ck_assert_msg(fabs(a.direction_mrad.rms - b.direction_mrad.rms) < 1e-3, "%g %g",
                a.direction_mrad.rms, b.direction_mrad.rms);
  rtf_lens_free(L);
  rtf_pbrtview_free(v);
  rtf_model_free(m);
}
END_TEST

int main(void) {
  Suite *s = suite_create("pbrt");
  TCase *tc = tcase_create("pbrt");
  tcase_set_timeout(tc, 300);
  tcase_add_loop_test(tc, paper_files_agree, 0, 2);
  tcase_add_loop_test(tc, written_models_agree, 0, (int)(sizeof kinds / sizeof kinds[0]));
  tcase_add_test(tc, output_offset_needs_outz);
  tcase_add_test(tc, on_axis_turn);
  tcase_add_test(tc, dz_sign_rule);
  tcase_add_test(tc, files_pbrt_cannot_load);
  tcase_add_test(tc, none_written_as_pass_everything);
  tcase_add_test(tc, eval_as_pbrt);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
