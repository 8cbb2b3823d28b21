/* test_batched.c: the measures that map many rays (rtf_esf_compute,
 * rtf_esf_disc, rtf_esf_aim, rtf_metrics_esf, rtf_relillum_mapper,
 * rtf_eval_lens, rtf_eval_rays) give, mapping in blocks through a mapper's
 * batched form, what they give ray by ray: against the same mapper without
 * its batched form (the exact lens and a fitted model) and against
 * rtf_eval_options.ray_by_ray; and, through a batched ideal thin lens that
 * counts its calls, the closed forms (blur-disc ESF, cos^4 illumination). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mapper_impl.h"
#include "rtf.h"
#include "tcheck.h"

/* The ideal thin lens of tcheck.h with a batched form that maps each ray
 * through tcheck_thin_map and counts how it was called. */
typedef struct counted {
  tcheck_thin t;
  size_t one, blocks;
} counted;

static int counted_map(const void *ctx, const rtf_ray *in, rtf_ray *out) {
  counted *c = (counted *)ctx;
#ifdef _OPENMP
#pragma omp atomic
#endif
  c->one++;
  return tcheck_thin_map(&c->t, in, out);
}

static void counted_batch(const void *ctx, const rtf_raybatch *in, rtf_raybatch *out, uint8_t *pass,
                          double *ws) {
  counted *c = (counted *)ctx;
  (void)ws;
#ifdef _OPENMP
#pragma omp atomic
#endif
  c->blocks++;
  for (size_t i = 0; i < in->n; i++) {
    rtf_ray r = {{in->ox[i], in->oy[i], in->oz[i]}, {in->dx[i], in->dy[i], in->dz[i]}}, o;
    pass[i] = (uint8_t)tcheck_thin_map(&c->t, &r, &o);
    out->ox[i] = o.o[0], out->oy[i] = o.o[1], out->oz[i] = o.o[2];
    out->dx[i] = o.d[0], out->dy[i] = o.d[1], out->dz[i] = o.d[2];
  }
}

static rtf_mapper counted_mapper(counted *c) {
  rtf_mapper m = {.map = counted_map, .ctx = c, .aperture_radius = c->t.A};
  m.batch = (rtf_mapper_batch){counted_batch, c, 0};
  return m;
}

static rtf_mapper without_batch(const rtf_mapper *m) {
  rtf_mapper o = *m;
  o.batch = (rtf_mapper_batch){0};
  return o;
}

START_TEST(batch_is_used_only_for_its_ctx) {
  counted c = {{50, 5}, 0, 0};
  rtf_mapper m = counted_mapper(&c);
  ck_assert(rtf_mapper_has_batch(&m));
  /* a copy given another ctx (a wrapper) must not reach the old batch */
  counted other = c;
  rtf_mapper w = m;
  w.ctx = &other;
  ck_assert(!rtf_mapper_has_batch(&w));
  rtf_mapper h = {.map = counted_map, .ctx = &c, .aperture_radius = 5}; /* by hand, batch not named */
  ck_assert(!rtf_mapper_has_batch(&h));
  /* the block maps in queue order either way */
  rtf_mapblock b;
  rtf_error e;
  ck_assert_int_eq(rtf_mapblock_init(&b, &m, &e), RTF_OK);
  for (int i = 0; i < 10; i++) {
    double o[3] = {0, 0, -52}, d[3] = {0.01 * i, 0, 1};
    double l = sqrt(d[0] * d[0] + 1);
    d[0] /= l, d[2] /= l;
    rtf_mapblock_push(&b, o, d);
  }
  rtf_mapblock_run(&b);
  ck_assert_uint_eq(c.blocks, 1);
  ck_assert_uint_eq(c.one, 0);
  for (int i = 0; i < 10; i++) {
    /* ray i crosses z = 0 at x = 52 tan(atan(0.01 i)) = 0.52 i mm: inside
     * the 5 mm aperture up to i = 9 */
    ck_assert_int_eq(b.pass[i], 0.52 * i < 5);
    ck_assert_double_eq_tol(b.out.ox[i], 0.52 * i, 1e-12); /* one rounding of 52 * 0.01 i */
  }
  rtf_mapblock_free(&b);
  rtf_mapper one = without_batch(&m);
  ck_assert_int_eq(rtf_mapblock_init(&b, &one, &e), RTF_OK);
  double o[3] = {0, 0, -52}, d[3] = {0, 0, 1};
  rtf_mapblock_push(&b, o, d);
  rtf_mapblock_run(&b);
  ck_assert_uint_eq(c.one, 1);
  ck_assert_uint_eq(c.blocks, 1);
  ck_assert(b.pass[0]);
  rtf_mapblock_free(&b);
}
END_TEST

/* The closed forms of test_metrics and test_relillum, now through the
 * batched form: ESF of a defocused thin lens is the blur disc's, and a small
 * aperture's illumination falls as cos^4. */
START_TEST(batched_thin_lens_closed_forms) {
  counted c = {{50, 5}, 0, 0};
  rtf_mapper m = counted_mapper(&c);
  rtf_esf_opts o;
  rtf_esf_opts_default(&o);
  o.film_distance_mm = 52;
  o.object_z_mm = 2000;
  o.pixel_mm = 0.0001;
  o.rays_per_pixel = 20000;
  /* object at 2000 mm images at v = 51.282 mm; the film at 52 mm sees a blur
   * disc of radius R = A (52 - v) / v = 0.0700 mm */
  double v = 1 / (1 / 50.0 - 1 / 2000.0), R = 5 * (52 - v) / v;
  double pos[41], e[41], e2[41];
  for (int i = 0; i < 41; i++) pos[i] = -0.1 + 0.005 * i;
  rtf_error err;
  ck_assert_int_eq(rtf_metrics_esf(&m, &o, 0, 6, pos, 41, e, &err), RTF_OK);
  /* as test_metrics: cos^4 weights make the blur 1 % non-uniform at f/5 and
   * 20,000 stratified rays leave noise near 0.003: 0.01 */
  for (int i = 0; i < 41; i++) ck_assert_double_eq_tol(e[i], tcheck_disc_esf(pos[i], R), 0.01);
  ck_assert_uint_eq(c.one, 0);
  ck_assert_uint_gt(c.blocks, 41 * 20000 / RTF_MAPPER_BATCH - 1);
  /* ray by ray the same rays in the same order: the same sums, bit for bit */
  rtf_mapper one = without_batch(&m);
  ck_assert_int_eq(rtf_metrics_esf(&one, &o, 0, 6, pos, 41, e2, &err), RTF_OK);
  ck_assert_mem_eq(e, e2, sizeof e);
  ck_assert_int_eq(rtf_esf_compute(&m, &o, pos, 41, e, &err), RTF_OK);
  for (int i = 0; i < 41; i++) ck_assert_double_eq_tol(e[i], tcheck_disc_esf(pos[i], R), 0.01);
  ck_assert_int_eq(rtf_esf_compute(&one, &o, pos, 41, e2, &err), RTF_OK);
  ck_assert_mem_eq(e, e2, sizeof e);
  /* a small aperture follows cos^4 of the chief-ray angle (corrections of
   * order (a / D)^2 = 1e-4; the grid's rim cells a few 1e-4 more) */
  c.t.A = 0.5;
  m.aperture_radius = one.aperture_radius = 0.5;
  double h[11], ri[11], ri2[11];
  for (int i = 0; i < 11; i++) h[i] = 4.0 * i;
  ck_assert_int_eq(rtf_relillum_mapper(&m, 50, 11, h, NULL, ri, &err), RTF_OK);
  for (int i = 0; i < 11; i++) {
    double cs = 50 / hypot(50, h[i]);
    ck_assert_double_eq_tol(ri[i], cs * cs * cs * cs, 2e-3);
  }
  ck_assert_int_eq(rtf_relillum_mapper(&one, 50, 11, h, NULL, ri2, &err), RTF_OK);
  ck_assert_mem_eq(ri, ri2, sizeof ri);
}
END_TEST

/* The exact Double Gauss and a dense model of it, each batched and ray by ray. */
typedef struct fixture {
  rtf_lens *L;
  rtf_tracer *tr;
  rtf_model *model;
  rtf_raydata *rd;
  rtf_model_mapper_ctx mc;
  rtf_mapper lens, model_m;
  double film;
} fixture;

static void fixture_open(fixture *f) {
  rtf_error e;
  ck_assert_int_eq(rtf_lens_load("dgauss28deg", &f->L, &e), RTF_OK);
  ck_assert_int_eq(rtf_tracer_new(f->L, 550, NULL, &f->tr, &e), RTF_OK);
  rtf_raydata_plan p;
  rtf_raydata_plan_default(&p);
  p.heights = 11;
  p.rings = 10;
  ck_assert_msg(rtf_raydata_generate(f->tr, &p, &f->rd, &e) == RTF_OK, "%s", e.msg);
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.degree = 5;
  o.raypass = rtf_raypass_method_find("minimalellipse");
  ck_assert_ptr_nonnull(o.raypass);
  const rtf_raydata *sets[1] = {f->rd};
  rtf_build_report rep;
  ck_assert_msg(rtf_build_model(sets, 1, &o, &f->model, &rep, &e) == RTF_OK, "%s", e.msg);
  rtf_tracer_mapper(f->tr, &f->lens);
  f->mc = (rtf_model_mapper_ctx){f->model, 0};
  rtf_model_mapper(&f->mc, &f->model_m);
  ck_assert(rtf_mapper_has_batch(&f->lens));
  ck_assert(rtf_mapper_has_batch(&f->model_m));
  ck_assert_int_eq(rtf_lens_focus(f->L, 550, 1000, &f->film, &e), RTF_OK);
}

static void fixture_close(fixture *f) {
  rtf_model_free(f->model);
  rtf_raydata_free(f->rd);
  rtf_tracer_free(f->tr);
  rtf_lens_free(f->L);
}

/* Batched and one-ray curves of the same rays: the batched trace agrees
 * with the one-ray trace to 1e-12 mm on passing rays and the batched model
 * with rtf_model_apply to rounding, and the sums run in the same order, so
 * the curves agree to rounding (a ray that changed side at the edge by
 * 1e-12 mm would move an ESF by 1 / rays, 1e-4, and fail this). */
static void same_curve(size_t n, const double *a, const double *b, const char *what) {
  size_t finite = 0;
  for (size_t i = 0; i < n; i++) {
    ck_assert_msg(fabs(a[i] - b[i]) <= 1e-12, "%s[%zu]: %.17g batched, %.17g ray by ray", what, i, a[i], b[i]);
    finite += isfinite(a[i]);
  }
  ck_assert_uint_eq(finite, n);
}

START_TEST(esf_and_relillum_batched_as_ray_by_ray) {
  fixture f;
  fixture_open(&f);
  rtf_error e;
  const rtf_mapper *ms[2] = {&f.lens, &f.model_m};
  const char *names[2] = {"exact lens", "model"};
  for (int k = 0; k < 2; k++) {
    rtf_mapper one = without_batch(ms[k]);
    rtf_esf_opts o;
    rtf_esf_opts_default(&o);
    o.film_distance_mm = f.film;
    o.object_z_mm = f.L->thickness + 1000;
    o.rays_per_pixel = 1000;
    o.field_height_mm = k ? 5 : 0; /* off axis too (within the model's fitted field) */
    double pos[15], a[15], b[15];
    for (int i = 0; i < 15; i++) pos[i] = -0.035 + 0.005 * i;
    ck_assert_msg(rtf_esf_compute(ms[k], &o, pos, 15, a, &e) == RTF_OK, "%s: %s", names[k], e.msg);
    ck_assert_int_eq(rtf_esf_compute(&one, &o, pos, 15, b, &e), RTF_OK);
    same_curve(15, a, b, names[k]);
    /* the edge is inside the profile: the curve rises through it */
    ck_assert_double_lt(a[0], 0.2);
    ck_assert_double_gt(a[14], 0.8);
    ck_assert_int_eq(rtf_metrics_esf(ms[k], &o, 0, 12, pos, 15, a, &e), RTF_OK);
    ck_assert_int_eq(rtf_metrics_esf(&one, &o, 0, 12, pos, 15, b, &e), RTF_OK);
    same_curve(15, a, b, names[k]);
    double c1[2], c2[2], r1, r2;
    ck_assert_int_eq(rtf_esf_aim(&f.lens, &o, 0, 12, 0.035, c1, &r1, &e), RTF_OK);
    rtf_mapper lens_one = without_batch(&f.lens);
    ck_assert_int_eq(rtf_esf_aim(&lens_one, &o, 0, 12, 0.035, c2, &r2, &e), RTF_OK);
    /* the centroid and reach of the same passing grid cells */
    ck_assert_double_eq_tol(c1[0], c2[0], 1e-12);
    ck_assert_double_eq_tol(c1[1], c2[1], 1e-12);
    ck_assert_double_eq_tol(r1, r2, 1e-12);
    ck_assert_int_eq(rtf_esf_disc(ms[k], &o, 0, c1, r1, pos, 15, a, &e), RTF_OK);
    ck_assert_int_eq(rtf_esf_disc(&one, &o, 0, c1, r1, pos, 15, b, &e), RTF_OK);
    same_curve(15, a, b, names[k]);
    double h[9], ri[9], ri2[9];
    for (int i = 0; i < 9; i++) h[i] = 2.0 * i;
    rtf_relillum_options ro;
    rtf_relillum_options_default(&ro);
    ro.grid = 96;
    ck_assert_int_eq(rtf_relillum_mapper(ms[k], f.film, 9, h, &ro, ri, &e), RTF_OK);
    ck_assert_int_eq(rtf_relillum_mapper(&one, f.film, 9, h, &ro, ri2, &e), RTF_OK);
    same_curve(9, ri, ri2, names[k]);
    ck_assert_double_eq(ri[0] > 0.5, 1); /* light reaches the axis */
  }
  fixture_close(&f);
}
END_TEST

static void same_stat(rtf_eval_stat a, rtf_eval_stat b, const char *what) {
  /* the batched model and trace differ from the one-ray ones by rounding:
   * 1e-9 relative is far above it and far below any real difference */
  double tol = 1e-9 * fmax(fabs(b.rms), 1e-3);
  ck_assert_msg(fabs(a.rms - b.rms) <= tol, "%s rms: %.17g batched, %.17g ray by ray", what, a.rms, b.rms);
  tol = 1e-9 * fmax(fabs(b.max), 1e-3);
  ck_assert_msg(fabs(a.max - b.max) <= tol, "%s max: %.17g batched, %.17g ray by ray", what, a.max, b.max);
}

static void same_eval(const rtf_eval_result *a, const rtf_eval_result *b) {
  ck_assert_uint_eq(a->rays, b->rays);
  ck_assert_uint_eq(a->both_pass, b->both_pass);
  ck_assert_uint_eq(a->tp, b->tp);
  ck_assert_uint_eq(a->fp, b->fp);
  ck_assert_uint_eq(a->fn, b->fn);
  ck_assert_uint_eq(a->tn, b->tn);
  ck_assert_uint_eq(a->refused, b->refused);
  ck_assert_uint_eq(a->outside, b->outside);
  ck_assert_uint_eq(a->outside_both_pass, b->outside_both_pass);
  same_stat(a->position_um, b->position_um, "position");
  same_stat(a->direction_mrad, b->direction_mrad, "direction");
  for (int k = 0; k < RTF_OUT_COUNT; k++) same_stat(a->outputs[k], b->outputs[k], "output");
  same_stat(a->float32_position_um, b->float32_position_um, "float32 position");
  if (a->outside_both_pass) same_stat(a->outside_position_um, b->outside_position_um, "outside");
}

START_TEST(eval_batched_as_ray_by_ray) {
  fixture f;
  fixture_open(&f);
  rtf_error e;
  rtf_eval_options o;
  rtf_eval_result a, b;
  for (int variant = 0; variant < 3; variant++) {
    rtf_eval_options_default(&o);
    o.rays = 3000; /* not a multiple of the block: the last block is short */
    if (variant == 1) o.domain_scale = 1.3;
    if (variant == 2) o.raypass_only = 1;
    ck_assert_msg(rtf_eval_lens(f.model, f.L, &o, &a, &e) == RTF_OK, "%s", e.msg);
    o.ray_by_ray = 1;
    ck_assert_int_eq(rtf_eval_lens(f.model, f.L, &o, &b, &e), RTF_OK);
    same_eval(&a, &b);
    ck_assert_uint_eq(a.rays, 3000);
    ck_assert_uint_gt(a.both_pass, 500); /* the comparison saw passing rays */
    ck_assert_uint_gt(a.tn, 0);          /* and vignetted ones */
    if (variant == 1) ck_assert_uint_gt(a.outside, 0);
  }
  rtf_eval_options_default(&o);
  ck_assert_int_eq(rtf_eval_rays(f.model, f.rd, &o, &a, &e), RTF_OK);
  o.ray_by_ray = 1;
  ck_assert_int_eq(rtf_eval_rays(f.model, f.rd, &o, &b, &e), RTF_OK);
  same_eval(&a, &b);
  ck_assert_uint_eq(a.rays, f.rd->n); /* a traced set: its failed rays have inputs */
  fixture_close(&f);
}
END_TEST

int main(void) {
  Suite *s = suite_create("batched");
  TCase *t = tcase_create("batched");
  tcase_set_timeout(t, 600);
  tcase_add_test(t, batch_is_used_only_for_its_ctx);
  tcase_add_test(t, batched_thin_lens_closed_forms);
  tcase_add_test(t, esf_and_relillum_batched_as_ray_by_ray);
  tcase_add_test(t, eval_batched_as_ray_by_ray);
  suite_add_tcase(s, t);
  return tcheck_run(s);
}
