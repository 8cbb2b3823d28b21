/* test_wide.c: wide fields: the direction parametrisations against their
 * closed forms, the output-surface choice on synthetic ray bundles whose
 * pupil is known, on the shipped lenses, and models of the fisheye and the
 * 200-degree lens judged against the exact tracer. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "rtf.h"
#include "tcheck.h"

static rtf_lens *lens(const char *name) {
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_load(name, &L, &e) == RTF_OK, "%s", e.msg);
  return L;
}

/* A small data set of lens `name` on `output`: 11 heights x 8 rings. */
static rtf_raydata *trace(const char *name, rtf_raydata_surface output) {
  rtf_lens *L = lens(name);
  rtf_tracer *tr;
  rtf_error e;
  ck_assert_msg(rtf_tracer_new(L, 550, NULL, &tr, &e) == RTF_OK, "%s", e.msg);
  rtf_raydata_plan p;
  rtf_raydata_plan_default(&p);
  p.heights = 11;
  p.rings = 8;
  p.output = output;
  rtf_raydata *rd;
  ck_assert_msg(rtf_raydata_generate(tr, &p, &rd, &e) == RTF_OK, "%s", e.msg);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  return rd;
}

/* Closed forms: a direction at angle t from the axis has stereographic
 * radius tan(t / 2) and equal-area radius 2 sin(t / 2); unproject inverts
 * project on the whole sphere (stereographic: but -z) and gives unit vectors. */
START_TEST(parametrisations_closed_form) {
  const int ps[] = {RTF_DIRPARAM_STEREO, RTF_DIRPARAM_EQUALAREA};
  for (int q = 0; q < 2; q++)
    for (int k = 0; k <= 170; k += 5) {
      double t = k * M_PI / 180, phi = 0.3 * k;
      double d[3] = {sin(t) * cos(phi), sin(t) * sin(phi), cos(t)}, u, v, back[3];
      rtf_dirparam_project(ps[q], d[0], d[1], d[2], &u, &v);
      double rho = hypot(u, v), want = q == 0 ? tan(t / 2) : 2 * sin(t / 2);
      /* 1e-14 relative: a few roundings of a sine or a tangent */
      ck_assert_msg(fabs(rho - want) <= 1e-14 * (1 + want), "%s at %d deg: %.17g, want %.17g",
                    rtf_dirparam_name(ps[q]), k, rho, want);
      ck_assert(rtf_dirparam_unproject(ps[q], u, v, back));
      double n = sqrt(back[0] * back[0] + back[1] * back[1] + back[2] * back[2]);
      /* unit to rounding; the round trip to ~1e-15 per component (at 170
       * degrees the stereographic radius is 11, its square 130: 1e-13) */
      ck_assert(fabs(n - 1) < 1e-14);
      for (int j = 0; j < 3; j++) ck_assert_msg(fabs(back[j] - d[j]) < 1e-13, "%d deg comp %d", k, j);
    }
  /* equal-area beyond the antipode names no direction */
  double d[3];
  ck_assert(!rtf_dirparam_unproject(RTF_DIRPARAM_EQUALAREA, 2.1, 0, d));
  int p;
  rtf_error e;
  ck_assert_int_eq(rtf_dirparam_parse("polar", &p, &e), RTF_EINVAL);
  ck_assert(strstr(e.msg, "'polar'"));
  ck_assert_int_eq(rtf_dirparam_parse("equal-area", &p, NULL), RTF_OK);
  ck_assert_int_eq(p, RTF_DIRPARAM_EQUALAREA);
}
END_TEST

/* A bundle of chief rays through an axis point c (output frame) at angles up
 * to amax, ending on the plane z = 0: the pupil estimate must be c, and the
 * rays moved to the sphere stay on their lines at distance R from it. */
static rtf_raydata *bundle(double c, double amax_deg) {
  rtf_raydata *rd;
  rtf_error e;
  ck_assert(rtf_raydata_new(64, &rd, &e) == RTF_OK);
  rd->thickness_mm = 10;
  rd->planeoffsetinput_mm = 0;
  rd->planeoffsetoutput_mm = 0;
  rd->wavelength_nm = 550;
  for (int h = 0; h < 9; h++) {
    double t = amax_deg * M_PI / 180 * h / 8;
    /* two rays a height: the chief ray first, then one beside it */
    for (int j = 0; j < 2; j++) {
      double tt = t + 0.01 * j, d[3] = {0, sin(tt), cos(tt)};
      double in[6] = {0, 0.1 * h, 0, 0, 0, 1};
      double s = -c / d[2]; /* from (0, 0, c) to z = 0 */
      double out[6] = {0, s * d[1], 0, d[0], d[1], d[2]};
      if (j) out[0] = 0.05; /* off the meridian: a line that misses the centre */
      ck_assert_msg(rtf_raydata_append(rd, in, out, (size_t)h, &e) == RTF_OK, "%s", e.msg);
    }
  }
  return rd;
}

START_TEST(sphere_about_the_pupil_from_data) {
  const double c = -7.5;
  rtf_raydata *rd = bundle(c, 80);
  rtf_outsurf_choice ch;
  rtf_error e;
  ck_assert(rtf_outsurf_for_data(rd, &ch, &e) == RTF_OK);
  ck_assert_int_eq(ch.kind, RTF_RAYDATA_SPHERE);
  ck_assert(ch.changed);
  /* the chief rays pass exactly through c: rounding only */
  ck_assert_msg(fabs(ch.pupil_mm - c) < 1e-12, "pupil %.17g", ch.pupil_mm);
  ck_assert(fabs(ch.max_angle_deg - 80.573) < 0.01); /* 80 deg + 0.01 rad */
  ck_assert(ch.sphere_radius_mm >= 2 * fabs(c));
  rtf_raydata *moved;
  ck_assert(rtf_outsurf_apply(rd, &ch, &moved, &e) == RTF_OK);
  ck_assert_int_eq(moved->output, RTF_RAYDATA_SPHERE);
  for (size_t i = 0; i < rd->n; i++) {
    double q[3] = {moved->out.ox[i], moved->out.oy[i], moved->out.oz[i] - c};
    double r = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
    ck_assert(fabs(r - ch.sphere_radius_mm) < 1e-12 * ch.sphere_radius_mm);
    /* on the same line: the shift is parallel to the direction */
    double s[3] = {moved->out.ox[i] - rd->out.ox[i], moved->out.oy[i] - rd->out.oy[i],
                   moved->out.oz[i] - rd->out.oz[i]};
    double cx = s[1] * rd->out.dz[i] - s[2] * rd->out.dy[i], cy = s[2] * rd->out.dx[i] - s[0] * rd->out.dz[i];
    ck_assert(fabs(cx) < 1e-12 && fabs(cy) < 1e-12);
    /* and outward from the centre: the far crossing */
    ck_assert(q[0] * rd->out.dx[i] + q[1] * rd->out.dy[i] + q[2] * rd->out.dz[i] > 0);
    ck_assert(moved->out.dz[i] == rd->out.dz[i]);
  }
  ck_assert_int_eq(rtf_raydata_check(moved, &e), RTF_OK);
  rtf_raydata_free(moved);
  /* front from plane data needs the lens */
  rtf_outsurf_choice f = ch;
  f.kind = RTF_RAYDATA_FRONT;
  ck_assert_int_eq(rtf_outsurf_apply(rd, &f, &moved, &e), RTF_EINVAL);
  ck_assert_ptr_null(moved);
  ck_assert(strstr(e.msg, "--output-surface front"));
  rtf_raydata_free(rd);
  /* a bundle of 40 degrees keeps its plane */
  rd = bundle(c, 40);
  ck_assert(rtf_outsurf_for_data(rd, &ch, &e) == RTF_OK);
  ck_assert_int_eq(ch.kind, RTF_RAYDATA_PLANE);
  ck_assert(!ch.changed);
  rtf_raydata_free(rd);
}
END_TEST

/* The shipped lenses: the five of ordinary field keep the plane, the
 * fisheye and the 200-degree lens get the front surface. */
START_TEST(surface_for_shipped_lenses) {
  static const char *names[] = {"dgauss28deg", "inversetelephoto", "petzval", "cooke40deg",
                                "tessar", "wideangle200deg", "fisheye10mm"};
  rtf_lens *L = lens(names[_i]);
  rtf_raydata_plan p;
  rtf_raydata_plan_default(&p);
  rtf_outsurf_choice c;
  rtf_error e;
  ck_assert_msg(rtf_outsurf_for_lens(L, 550, &p, &c, &e) == RTF_OK, "%s", e.msg);
  int wide = _i >= 5;
  ck_assert_msg(p.output == (wide ? RTF_RAYDATA_FRONT : RTF_RAYDATA_PLANE), "%s: %s", names[_i], c.reason);
  ck_assert_int_eq(c.changed, wide);
  rtf_lens_free(L);
}
END_TEST

/* Fisheye data on the default plane: the default fit moves them to a sphere
 * and lands on the exact lens traced to that sphere within microns, where
 * the plane fit is hundreds of microns off; keeping the plane for a linear
 * fit is stopped with a message naming the way out. */
START_TEST(fisheye_plane_data_fit) {
  rtf_raydata *rd = trace("fisheye10mm", RTF_RAYDATA_PLANE);
  rtf_lens *L = lens("fisheye10mm");
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.degree = 7;
  rtf_model *m;
  rtf_build_report rep;
  rtf_error e;
  const rtf_raydata *sets[1] = {rd};
  ck_assert_msg(rtf_build_model(sets, 1, &o, &m, &rep, &e) == RTF_OK, "%s", e.msg);
  ck_assert_int_eq(rep.surface.kind, RTF_RAYDATA_SPHERE);
  ck_assert(m->wl[0].present[RTF_OUT_Z]);
  rtf_eval_options eo;
  rtf_eval_options_default(&eo);
  eo.rays = 4000;
  rtf_eval_result r;
  ck_assert_msg(rtf_eval_lens(m, L, &eo, &r, &e) == RTF_OK, "%s", e.msg);
  /* 10 um: dense 7 on 11 heights (measured 1.6 um RMS); the same fit on the
   * plane is ~300 um off */
  ck_assert_msg(r.position_um.rms < 10, "position %g um", r.position_um.rms);
  rtf_model_free(m);
  o.output_auto = 0;
  ck_assert_msg(rtf_build_model(sets, 1, &o, &m, &rep, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_eval_lens(m, L, &eo, &r, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(r.position_um.rms > 50, "plane position %g um", r.position_um.rms);
  rtf_model_free(m);
  o.degree = 1;
  ck_assert_int_eq(rtf_build_model(sets, 1, &o, &m, &rep, &e), RTF_ENOCONV);
  ck_assert_ptr_null(m);
  ck_assert_msg(strstr(e.msg, "--output-surface front") && strstr(e.msg, "no model"), "%s", e.msg);
  o.check_fit = 0;
  ck_assert_msg(rtf_build_model(sets, 1, &o, &m, &rep, &e) == RTF_OK, "%s", e.msg);
  ck_assert(rep.field_ratio > RTF_BUILD_ABSURD_FIELD);
  rtf_model_free(m);
  rtf_lens_free(L);
  rtf_raydata_free(rd);
}
END_TEST

/* The 200-degree lens on its front surface with the equal-area direction:
 * the file keeps both forms, reads back to the same model, evaluates the
 * parametrised one (unit vectors), and its pbrt-v4 polynomials are the
 * direct fit of dx, dy, dz. */
START_TEST(direction_parametrisation_round_trip) {
  rtf_raydata *rd = trace("wideangle200deg", RTF_RAYDATA_FRONT);
  rtf_lens *L = lens("wideangle200deg");
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.degree = 7;
  o.dirparam = RTF_DIRPARAM_EQUALAREA;
  rtf_model *m, *c, *back;
  rtf_build_report rep, rc;
  rtf_error e;
  const rtf_raydata *sets[1] = {rd};
  ck_assert_msg(rtf_build_model(sets, 1, &o, &m, &rep, &e) == RTF_OK, "%s", e.msg);
  ck_assert_ptr_nonnull(m->dir);
  ck_assert_int_eq(rtf_dirmodel_param(m->dir), RTF_DIRPARAM_EQUALAREA);
  o.dirparam = RTF_DIRPARAM_CARTESIAN;
  ck_assert_msg(rtf_build_model(sets, 1, &o, &c, &rc, &e) == RTF_OK, "%s", e.msg);
  ck_assert_ptr_null(c->dir);
  /* the pbrt-v4 polynomials are the cartesian fit's, coefficient for coefficient */
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    ck_assert_int_eq(m->wl[0].present[k], c->wl[0].present[k]);
    if (!m->wl[0].present[k]) continue;
    ck_assert_uint_eq(m->wl[0].poly[k].terms.n, c->wl[0].poly[k].terms.n);
    for (size_t i = 0; i < m->wl[0].poly[k].terms.n; i++)
      ck_assert(m->wl[0].poly[k].coeff[i] == c->wl[0].poly[k].coeff[i]);
  }
  ck_assert(rep.pbrt_mrad_rms == rc.pbrt_mrad_rms);
  char path[] = "/tmp/rtf-wide-XXXXXX";
  int fd = mkstemp(path);
  ck_assert_int_ge(fd, 0);
  close(fd);
  ck_assert_msg(rtf_model_save(m, path, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_model_load(path, &back, &e) == RTF_OK, "%s", e.msg);
  unlink(path);
  ck_assert_ptr_nonnull(back->dir);
  /* same rays out, bit for bit, one at a time and batched */
  rtf_eval_options eo;
  rtf_eval_options_default(&eo);
  eo.rays = 3000;
  rtf_eval_result ra, rb;
  ck_assert(rtf_eval_lens(m, L, &eo, &ra, &e) == RTF_OK);
  ck_assert(rtf_eval_lens(back, L, &eo, &rb, &e) == RTF_OK);
  ck_assert(ra.direction_mrad.rms == rb.direction_mrad.rms && ra.both_pass == rb.both_pass);
  size_t n = 0;
  for (size_t i = 0; i < rd->n && n < 500; i += 7) {
    if (!rd->pass[i]) continue;
    rtf_ray in = {{rd->in.ox[i], rd->in.oy[i], rd->in.oz[i]}, {rd->in.dx[i], rd->in.dy[i], rd->in.dz[i]}}, a, b;
    int sa = rtf_model_apply(m, 0, &in, &a), sb = rtf_model_apply(back, 0, &in, &b);
    ck_assert_int_eq(sa, sb);
    if (sa != RTF_MODEL_PASS) continue;
    n++;
    for (int j = 0; j < 3; j++) ck_assert(a.d[j] == b.d[j] && a.o[j] == b.o[j]);
    double len = sqrt(a.d[0] * a.d[0] + a.d[1] * a.d[1] + a.d[2] * a.d[2]);
    ck_assert(fabs(len - 1) < 1e-15 * 4); /* a unit vector by construction */
    /* the parametrised direction within 20 mrad of the lens's (dense 7) */
    double t[3] = {rd->out.dx[i], rd->out.dy[i], rd->out.dz[i]};
    ck_assert(a.d[0] * t[0] + a.d[1] * t[1] + a.d[2] * t[2] > cos(0.02));
  }
  ck_assert_uint_gt(n, 100);
  /* batched equals one at a time, to rounding of the batched evaluator */
  rtf_raybatch bi, bo;
  size_t N = 64;
  double *buf = calloc(12 * N, sizeof(double)), *ws = calloc(rtf_model_workspace_size(N), sizeof(double));
  uint8_t *st = calloc(N, 1);
  bi = (rtf_raybatch){N, buf, buf + N, buf + 2 * N, buf + 3 * N, buf + 4 * N, buf + 5 * N};
  bo = (rtf_raybatch){N, buf + 6 * N, buf + 7 * N, buf + 8 * N, buf + 9 * N, buf + 10 * N, buf + 11 * N};
  size_t j = 0;
  for (size_t i = 0; i < rd->n && j < N; i += 13)
    if (rd->pass[i]) {
      bi.ox[j] = rd->in.ox[i]; bi.oy[j] = rd->in.oy[i]; bi.oz[j] = rd->in.oz[i];
      bi.dx[j] = rd->in.dx[i]; bi.dy[j] = rd->in.dy[i]; bi.dz[j] = rd->in.dz[i];
      j++;
    }
  ck_assert_uint_eq(j, N);
  rtf_model_apply_batch(back, 0, &bi, &bo, st, ws);
  for (size_t i = 0; i < N; i++) {
    rtf_ray in = {{bi.ox[i], bi.oy[i], bi.oz[i]}, {bi.dx[i], bi.dy[i], bi.dz[i]}}, a;
    int s1 = rtf_model_apply(back, 0, &in, &a);
    ck_assert_int_eq(s1, st[i]);
    if (s1) continue;
    /* 1e-12: the batched evaluator may fuse multiply-adds */
    ck_assert(fabs(a.d[0] - bo.dx[i]) < 1e-12 && fabs(a.d[1] - bo.dy[i]) < 1e-12 &&
              fabs(a.d[2] - bo.dz[i]) < 1e-12);
  }
  free(buf);
  free(ws);
  free(st);
  rtf_model_free(back);
  rtf_model_free(c);
  rtf_model_free(m);
  rtf_lens_free(L);
  rtf_raydata_free(rd);
}
END_TEST

static const struct {
  const char *ext, *msg;
} bad_dir[] = {
    {"{\"direction\": {\"parametrisation\": \"polar\"}}", "raytransfer.direction.parametrisation"},
    {"{\"direction\": {\"parametrisation\": \"stereographic\"}}", "raytransfer.direction.polynomials"},
    {"{\"direction\": {\"parametrisation\": \"stereographic\", \"polynomials\": [{\"wavelength_nm\": 550, "
     "\"poly\": [{\"outputname\": \"outu\", \"coeff\": [1], \"termr\": [1], \"termdx\": [0], \"termdy\": [-1]},"
     "{\"outputname\": \"outv\", \"coeff\": [1], \"termr\": [1], \"termdx\": [0], \"termdy\": [0]}]}]}}",
     "raytransfer.direction.polynomials[0].poly[0].termdy[0]"},
    {"{\"direction\": {\"parametrisation\": \"stereographic\", \"polynomials\": [{\"wavelength_nm\": 600, "
     "\"poly\": []}]}}", "wavelength_nm"},
};

START_TEST(bad_direction_key_named) {
  json_t *ext = json_loads(bad_dir[_i].ext, 0, NULL);
  ck_assert_ptr_nonnull(ext);
  double wl = 550;
  rtf_dirmodel *dm = (rtf_dirmodel *)1;
  rtf_error e;
  ck_assert_int_eq(rtf_dirmodel_from_json(ext, 1, &wl, &dm, &e), RTF_EPARSE);
  ck_assert_ptr_null(dm);
  ck_assert_msg(strstr(e.msg, bad_dir[_i].msg), "'%s' lacks '%s'", e.msg, bad_dir[_i].msg);
  json_decref(ext);
}
END_TEST

int main(void) {
  Suite *s = suite_create("wide");
  TCase *tc = tcase_create("wide");
  tcase_set_timeout(tc, 300);
  tcase_add_test(tc, parametrisations_closed_form);
  tcase_add_test(tc, sphere_about_the_pupil_from_data);
  tcase_add_loop_test(tc, surface_for_shipped_lenses, 0, 7);
  tcase_add_test(tc, fisheye_plane_data_fit);
  tcase_add_test(tc, direction_parametrisation_round_trip);
  tcase_add_loop_test(tc, bad_direction_key_named, 0, (int)(sizeof bad_dir / sizeof bad_dir[0]));
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
