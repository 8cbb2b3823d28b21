/* test_evaluate.c: held-out sets (evaluate.h, rtf_eval_heldout): judging
 * models on rays traced once gives, in every field and to the bit, what
 * rtf_eval_lens gives for each model on its own and what a set that traces
 * at every judge (over its memory bound) gives; a model or options the set
 * was not drawn for are detected, never judged on the wrong rays; the memory
 * kept is the bound the header states. */
#include <math.h>
#include <stdint.h>
#include <string.h>

#include "build.h"
#include "evaluate.h"
#include "lens.h"
#include "pbrtview.h"
#include "raydata.h"
#include "registry.h"
#include "tcheck.h"
#include "trace.h"

/* Bitwise: a NaN (no rays both pass) must be the same NaN's bits too. */
static void same_bits(double a, double b, const char *what) {
  ck_assert_msg(memcmp(&a, &b, sizeof a) == 0, "%s: %a against %a", what, a, b);
}

static void same_result(const rtf_eval_result *a, const rtf_eval_result *b, const char *what) {
  const size_t na[] = {a->rays, a->both_pass, a->tp, a->fp, a->fn, a->tn, a->refused, a->outside,
                       a->outside_lens_pass, a->outside_model_pass, a->outside_both_pass, a->problematic};
  const size_t nb[] = {b->rays, b->both_pass, b->tp, b->fp, b->fn, b->tn, b->refused, b->outside,
                       b->outside_lens_pass, b->outside_model_pass, b->outside_both_pass, b->problematic};
  for (size_t i = 0; i < sizeof na / sizeof *na; i++)
    ck_assert_msg(na[i] == nb[i], "%s: count %zu: %zu against %zu", what, i, na[i], nb[i]);
  const rtf_eval_stat *sa[] = {&a->position_um, &a->direction_mrad, &a->outputs[0], &a->outputs[1],
                               &a->outputs[2], &a->outputs[3], &a->outputs[4], &a->outputs[5],
                               &a->float32_position_um, &a->outside_position_um};
  const rtf_eval_stat *sb[] = {&b->position_um, &b->direction_mrad, &b->outputs[0], &b->outputs[1],
                               &b->outputs[2], &b->outputs[3], &b->outputs[4], &b->outputs[5],
                               &b->float32_position_um, &b->outside_position_um};
  for (size_t i = 0; i < sizeof sa / sizeof *sa; i++) {
    same_bits(sa[i]->rms, sb[i]->rms, what);
    same_bits(sa[i]->max, sb[i]->max, what);
  }
  /* and nothing else in the struct either */
  ck_assert_msg(memcmp(a, b, sizeof *a) == 0, "%s: the results differ in their bytes", what);
}

typedef struct fixture {
  rtf_lens *L;
  rtf_raydata *rd;
  rtf_model *m[3]; /* dense 3 ellipses, dense 7 circles, sparse OLS 20 radial */
  double film;
} fixture;

static void fixture_open(fixture *f) {
  rtf_error e;
  ck_assert_int_eq(rtf_lens_load("dgauss28deg", &f->L, &e), RTF_OK);
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_tracer_new(f->L, 550, NULL, &tr, &e), RTF_OK);
  rtf_raydata_plan p;
  rtf_raydata_plan_default(&p);
  p.heights = 11;
  p.rings = 10;
  ck_assert_msg(rtf_raydata_generate(tr, &p, &f->rd, &e) == RTF_OK, "%s", e.msg);
  rtf_tracer_free(tr);
  const char *rp[3] = {"minimalellipse", "circles", "radial"};
  for (int k = 0; k < 3; k++) {
    rtf_build_options o;
    rtf_build_options_default(&o);
    o.degree = k == 0 ? 3 : 7;
    if (k == 2) {
      o.method = RTF_BUILD_SPARSE_OLS;
      o.terms = 20;
    }
    o.raypass = rtf_raypass_method_find(rp[k]);
    ck_assert_ptr_nonnull(o.raypass);
    const rtf_raydata *sets[1] = {f->rd};
    rtf_build_report rep;
    ck_assert_msg(rtf_build_model(sets, 1, &o, &f->m[k], &rep, &e) == RTF_OK, "%s", e.msg);
  }
  ck_assert_int_eq(rtf_lens_focus(f->L, 550, 1000, &f->film, &e), RTF_OK);
}

static void fixture_close(fixture *f) {
  for (int k = 0; k < 3; k++) rtf_model_free(f->m[k]);
  rtf_raydata_free(f->rd);
  rtf_lens_free(f->L);
}

/* Options: 0 the direction box, 1 the box widened 1.3x, 2 a 36 x 24 mm film
 * clipped to its half-diagonal (as rtf choose judges). Ray counts not a
 * multiple of a block: the last block is short. */
static void options(const fixture *f, int kind, rtf_eval_options *o) {
  rtf_eval_options_default(o);
  o->rays = 3001;
  if (kind == 1) o->domain_scale = 1.3;
  if (kind == 2) {
    o->rays = 2001;
    o->film_distance_mm = f->film;
    o->film_w_mm = 36;
    o->film_h_mm = 24;
    o->film_clip_mm = 0.5 * hypot(36, 24);
  }
}

/* One set, built from the first model, judges all three (and each with the
 * domain check off, and as pbrt-v4 reads its file) exactly as rtf_eval_lens
 * judges each alone, and as a set over its memory bound (tracing at every
 * judge) does. */
START_TEST(set_judges_as_eval_lens) {
  fixture f;
  fixture_open(&f);
  rtf_error e;
  rtf_eval_options o;
  options(&f, _i, &o);
  rtf_eval_heldout *h, *t;
  ck_assert_msg(rtf_eval_heldout_new(f.m[0], f.L, &o, 0, &h, &e) == RTF_OK, "%s", e.msg);
  ck_assert_int_eq(rtf_eval_heldout_new(f.m[0], f.L, &o, 1, &t, &e), RTF_OK); /* 1 byte: over any bound */
  rtf_eval_heldout_stats hs, ts;
  rtf_eval_heldout_info(h, &hs);
  rtf_eval_heldout_info(t, &ts);
  ck_assert_int_eq(hs.stored, 1);
  ck_assert_int_eq(ts.stored, 0);
  ck_assert_uint_eq(ts.bytes, 0);
  for (int k = 0; k < 3; k++)
    for (int v = 0; v < 3; v++) {
      rtf_eval_options ov = o;
      rtf_pbrtview *pv = NULL;
      if (v == 1) ov.raypass_only = 1;
      if (v == 2) {
        ck_assert_int_eq(rtf_pbrtview_from_model(f.m[k], &pv, &e), RTF_OK);
        ov.pbrt = pv;
      }
      ck_assert_int_eq(rtf_eval_heldout_matches(h, f.m[k], f.L, &ov), 1);
      rtf_eval_result a, b, c;
      ck_assert_msg(rtf_eval_lens(f.m[k], f.L, &ov, &a, &e) == RTF_OK, "%s", e.msg);
      ck_assert_msg(rtf_eval_heldout_judge(h, f.m[k], &ov, &b, &e) == RTF_OK, "%s", e.msg);
      ck_assert_msg(rtf_eval_heldout_judge(t, f.m[k], &ov, &c, &e) == RTF_OK, "%s", e.msg);
      char what[64];
      snprintf(what, sizeof what, "options %d, model %d, variant %d", _i, k, v);
      same_result(&a, &b, what);
      same_result(&a, &c, what);
      /* what was compared: passing and vignetted rays, model errors */
      ck_assert_uint_gt(a.both_pass, 500);
      ck_assert_uint_gt(a.tn, 100);
      ck_assert(a.position_um.rms > 0);
      /* From a film `rays` counts the rays the lens passes; else all rays. */
      if (_i == 2) ck_assert_uint_eq(a.tp + a.fn, o.rays);
      else ck_assert_uint_eq(a.rays, o.rays);
      if (_i == 1) ck_assert_uint_gt(a.outside, 0);
      rtf_pbrtview_free(pv);
    }
  /* The memory the header states: a bit per drawn ray, six doubles per
   * passing one; the drawn rays cover the judged ones (a film draws whole
   * blocks, at most 1000 times `rays`). */
  ck_assert_uint_eq(hs.bytes, (hs.drawn + 7) / 8 + 6 * sizeof(double) * hs.passing);
  rtf_eval_result a;
  ck_assert_int_eq(rtf_eval_heldout_judge(h, f.m[0], &o, &a, &e), RTF_OK);
  ck_assert_uint_ge(hs.drawn, a.rays);
  ck_assert_uint_ge(hs.passing, a.tp + a.fn);
  ck_assert_uint_le(hs.drawn, (_i == 2 ? 1000 : 1) * o.rays + 64); /* a block: RTF_MAPPER_BATCH */
  ck_assert_uint_le(hs.bytes, 48 * o.rays + (_i == 2 ? 125 * o.rays : o.rays / 8) + 48 * 64 + 64);
  rtf_eval_heldout_free(h);
  rtf_eval_heldout_free(t);
  fixture_close(&f);
}
END_TEST

/* What the rays depend on is detected: a model whose input plane or fitted
 * height (from a film: the input disc; else the sampled box) differs, other
 * seeds or counts, another lens, are refused by judge with a message naming
 * it (also without an error record), and matches says 0. What acts on the
 * model's side alone (its thickness, and from a film its direction box,
 * which only sorts rays into outside or not) shares the set and is judged
 * exactly as rtf_eval_lens judges it. */
START_TEST(set_refuses_what_it_was_not_drawn_for) {
  fixture f;
  fixture_open(&f);
  rtf_error e;
  rtf_eval_options o;
  options(&f, _i ? 2 : 0, &o);
  rtf_eval_heldout *h;
  ck_assert_int_eq(rtf_eval_heldout_new(f.m[1], f.L, &o, 0, &h, &e), RTF_OK);
  rtf_eval_result r;
  rtf_model other = *f.m[1];
  other.planeoffsetinput += 0.1;
  ck_assert_int_eq(rtf_eval_heldout_matches(h, &other, f.L, &o), 0);
  ck_assert_int_eq(rtf_eval_heldout_judge(h, &other, &o, &r, &e), RTF_EINVAL);
  ck_assert_msg(strstr(e.msg, "input plane"), "%s", e.msg);
  ck_assert_int_eq(rtf_eval_heldout_judge(h, &other, &o, &r, NULL), RTF_EINVAL);
  ck_assert_uint_eq(r.rays, 0); /* nothing half-written */
  other = *f.m[1];
  other.domain.max_height *= 1.01;
  ck_assert_int_eq(rtf_eval_heldout_matches(h, &other, f.L, &o), 0);
  ck_assert_int_eq(rtf_eval_heldout_judge(h, &other, &o, &r, &e), RTF_EINVAL);
  ck_assert_msg(strstr(e.msg, _i ? "input disc" : "sampled domain"), "%s", e.msg);
  rtf_eval_options o2 = o;
  o2.seed = 2;
  ck_assert_int_eq(rtf_eval_heldout_matches(h, f.m[1], f.L, &o2), 0);
  ck_assert_int_eq(rtf_eval_heldout_judge(h, f.m[1], &o2, &r, &e), RTF_EINVAL);
  ck_assert_msg(strstr(e.msg, "seed"), "%s", e.msg);
  o2 = o;
  o2.rays++;
  ck_assert_int_eq(rtf_eval_heldout_matches(h, f.m[1], f.L, &o2), 0);
  o2 = o;
  o2.ray_by_ray = 1; /* the one-ray trace agrees to 1e-12 mm, not to the bit */
  ck_assert_int_eq(rtf_eval_heldout_matches(h, f.m[1], f.L, &o2), 0);
  rtf_lens *L2;
  ck_assert_int_eq(rtf_lens_load("dgauss28deg", &L2, &e), RTF_OK);
  ck_assert_int_eq(rtf_eval_heldout_matches(h, f.m[1], L2, &o), 0); /* only the lens it was traced through */
  rtf_lens_free(L2);
  ck_assert_int_eq(rtf_eval_heldout_judge(NULL, f.m[1], &o, &r, &e), RTF_EINVAL);
  ck_assert_msg(strstr(e.msg, "no held-out set"), "%s", e.msg);
  ck_assert_int_eq(rtf_eval_heldout_matches(NULL, f.m[1], f.L, &o), 0);
  /* Options rtf_eval_lens refuses are refused with its message. */
  o2 = o;
  o2.domain_scale = 0.5;
  ck_assert_int_eq(rtf_eval_heldout_matches(h, f.m[1], f.L, &o2), 0);
  ck_assert_int_eq(rtf_eval_heldout_judge(h, f.m[1], &o2, &r, &e), RTF_EINVAL);
  ck_assert_msg(strstr(e.msg, "domain scale"), "%s", e.msg);
  ck_assert_int_eq(rtf_eval_heldout_new(f.m[1], f.L, &o2, 0, &(rtf_eval_heldout *){NULL}, NULL), RTF_EINVAL);
  /* Shared: a thickness 0.5 mm off (the exact z is moved by it at
   * judging), and from a film a wider direction box. */
  other = *f.m[1];
  other.thickness += 0.5;
  if (_i) other.domain.dx[1] += 0.05;
  ck_assert_int_eq(rtf_eval_heldout_matches(h, &other, f.L, &o), 1);
  rtf_eval_result a, b;
  ck_assert_int_eq(rtf_eval_lens(&other, f.L, &o, &a, &e), RTF_OK);
  ck_assert_int_eq(rtf_eval_heldout_judge(h, &other, &o, &b, &e), RTF_OK);
  same_result(&a, &b, "shared");
  rtf_eval_heldout_free(h);
  fixture_close(&f);
}
END_TEST

int main(void) {
  Suite *s = suite_create("evaluate");
  TCase *t = tcase_create("evaluate");
  tcase_set_timeout(t, 600);
  tcase_add_loop_test(t, set_judges_as_eval_lens, 0, 3);
  tcase_add_loop_test(t, set_refuses_what_it_was_not_drawn_for, 0, 2);
  suite_add_tcase(s, t);
  return tcheck_run(s);
}
