/* test_hostile.c: numerically hostile inputs through the library. Each case
 * must give a right answer (checked against an independent one) or a clear
 * error naming the problem, and never a silent NaN: NaN / Inf inside ray data
 * sets, duplicated rays, every ray vignetted, a single field height, extreme
 * radii in lenses, dense degree 0 and 30, sparse budgets of 0 and 1 terms,
 * zero samples per pixel, 1x1 and 16k-wide films. Every refusal is also
 * asked for with a NULL rtf_error: the status must be the same, never RTF_OK. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "rtf.h"
#include "tcheck.h"

static rtf_lens *lens_ok(const char *name) {
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_load(name, &L, &e) == RTF_OK, "%s", e.msg);
  return L;
}

static rtf_raydata *gen(const char *lens, size_t heights, size_t rings, double max_height) {
  rtf_lens *L = lens_ok(lens);
  rtf_tracer *tr;
  rtf_error e;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, &e), RTF_OK);
  rtf_raydata_plan p;
  rtf_raydata_plan_default(&p);
  p.heights = heights;
  p.rings = rings;
  p.max_height_mm = max_height;
  rtf_raydata *rd;
  ck_assert_msg(rtf_raydata_generate(tr, &p, &rd, &e) == RTF_OK, "%s", e.msg);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  return rd;
}

/* Every output of every coefficient of every wavelength is finite. */
static void assert_model_finite(const rtf_model *m) {
  for (size_t w = 0; w < m->nwl; w++)
    for (int k = 0; k < RTF_OUT_COUNT; k++) {
      if (!m->wl[w].present[k]) continue;
      const rtf_poly *p = &m->wl[w].poly[k];
      for (size_t i = 0; i < p->terms.n; i++)
        ck_assert_msg(isfinite(p->coeff[i]), "output %d coefficient %zu is %g", k, i, p->coeff[i]);
    }
}

/* Apply the model to the passing rays of `rd` (at their input, which is on
 * the input plane) and return the number that pass; every output finite. */
static size_t apply_all(const rtf_model *m, const rtf_raydata *rd) {
  size_t npass = 0;
  for (size_t i = 0; i < rd->n; i++) {
    if (!rd->pass[i]) continue;
    rtf_ray in = {{rd->in.ox[i], rd->in.oy[i], rd->in.oz[i]}, {rd->in.dx[i], rd->in.dy[i], rd->in.dz[i]}};
    rtf_ray out;
    if (rtf_model_apply(m, 0, &in, &out) != RTF_MODEL_PASS) continue;
    npass++;
    for (int k = 0; k < 3; k++)
      ck_assert_msg(isfinite(out.o[k]) && isfinite(out.d[k]), "ray %zu: non-finite output", i);
  }
  return npass;
}

/* ---- ray data sets ---- */

/* The text form of a data set, through a temporary file (rtf_free it). */
static char *print_text(const rtf_raydata *rd, size_t *len) {
  char path[] = "/tmp/rtf-hostile-XXXXXX";
  int fd = mkstemp(path);
  ck_assert_int_ge(fd, 0);
  close(fd);
  ck_assert_int_eq(rtf_raydata_write_text(rd, path, NULL), RTF_OK);
  char *text;
  ck_assert_int_eq(rtf_read_file(path, &text, len, NULL), RTF_OK);
  unlink(path);
  return text;
}

/* Replace the n-th field (1-based) of the first data row after the header
 * with `word`; returns the 1-based line number of that row. */
static int poison_text(char **text, size_t *len, int field, const char *word) {
  const char *t = *text;
  size_t n = *len, i = 0;
  int line = 1;
  /* the line after the "Count ..." header */
  while (i < n && !(t[i] == 'C' && (i == 0 || t[i - 1] == '\n'))) line += t[i++] == '\n';
  while (i < n && t[i] != '\n') i++;
  i++, line++;
  for (int k = 1; k < field; k++) {
    while (i < n && t[i] != ' ') i++;
    i++;
  }
  size_t fe = i;
  while (fe < n && t[fe] != ' ' && t[fe] != '\n') fe++;
  size_t wl = strlen(word);
  char *out = rtf_malloc(n - (fe - i) + wl + 1);
  ck_assert_ptr_nonnull(out);
  memcpy(out, t, i);
  memcpy(out + i, word, wl);
  memcpy(out + i + wl, t + fe, n - fe + 1);
  rtf_free(*text);
  *text = out;
  *len = n - (fe - i) + wl;
  return line;
}

START_TEST(nan_and_inf_in_text_rejected_with_line) {
  rtf_raydata *rd = gen("petzval", 2, 1, 0);
  const char *words[] = {"NaN", "nan", "inf", "-Inf", "1e999"};
  const int fields[] = {9, 5, 2, 13, 8};
  for (size_t w = 0; w < 5; w++) {
    size_t len;
    char *t = print_text(rd, &len);
    int line = poison_text(&t, &len, fields[w], words[w]);
    rtf_raydata *back = NULL;
    rtf_error e;
    ck_assert_int_eq(rtf_raydata_parse_text(t, len, "set.txt", &back, &e), RTF_EPARSE);
    ck_assert_ptr_null(back);
    char want[32];
    snprintf(want, sizeof want, "set.txt:%d:", line);
    ck_assert_msg(strstr(e.msg, want), "%s: message '%s' lacks '%s'", words[w], e.msg, want);
    ck_assert_int_eq(rtf_raydata_parse_text(t, len, "set.txt", &back, NULL), RTF_EPARSE);
    ck_assert_ptr_null(back);
    rtf_free(t);
  }
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(nan_in_binary_rejected) {
  rtf_raydata *rd = gen("petzval", 2, 1, 0);
  char *buf = NULL;
  size_t len;
  FILE *fp = open_memstream(&buf, &len);
  ck_assert_int_eq(rtf_raydata_print_bin(rd, fp, NULL), RTF_OK);
  fclose(fp);
  /* The first ray (the axial one) passes; its out-x column starts 6 columns
   * of n doubles after the in-x column, which ends the file's prefix. The
   * columns are the last 12 * 8n + 5n bytes. */
  size_t n = rd->n, cols = len - (12 * 8 + 5) * n;
  ck_assert(rd->pass[0]);
  double nan = NAN;
  memcpy(buf + cols + 6 * 8 * n, &nan, 8);
  rtf_raydata *back = NULL;
  rtf_error e;
  int st = rtf_raydata_parse_bin(buf, len, "set.bin", &back, &e);
  ck_assert_msg(st == RTF_EPARSE, "status %d: a NaN in a passing ray was accepted", st);
  ck_assert_msg(strstr(e.msg, "set.bin"), "%s", e.msg);
  ck_assert_msg(strstr(e.msg, "ray 0") || strstr(e.msg, "ray 1"), "message does not name the ray: %s", e.msg);
  ck_assert_int_eq(rtf_raydata_parse_bin(buf, len, "set.bin", &back, NULL), RTF_EPARSE);
  ck_assert_ptr_null(back);
  free(buf);
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(append_refuses_non_finite) {
  rtf_raydata *rd;
  ck_assert_int_eq(rtf_raydata_new(4, &rd, NULL), RTF_OK);
  const double in[6] = {0, 0, 0, 0, 0, 1};
  double out[6] = {0, 0, 0, 0, 0, 1};
  out[3] = NAN;
  rtf_error e;
  ck_assert_int_eq(rtf_raydata_append(rd, in, out, 0, &e), RTF_EINVAL);
  out[3] = INFINITY;
  ck_assert_int_eq(rtf_raydata_append(rd, in, out, 0, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_raydata_append(rd, in, out, 0, NULL), RTF_EINVAL);
  ck_assert_uint_eq(rd->n, 0);
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(invalid_set_never_written) {
  /* A passing ray with a NaN output breaks the invariants of raydata.h: both
   * writers refuse it with the status rtf_raydata_check gives, create no
   * file, and do so with a NULL rtf_error as well. */
  rtf_raydata *rd = gen("petzval", 2, 1, 0);
  ck_assert(rd->pass[0]);
  rd->out.ox[0] = NAN;
  rtf_error e;
  int want = rtf_raydata_check(rd, &e);
  ck_assert_int_ne(want, RTF_OK);
  char dir[] = "/tmp/rtf-hostile-XXXXXX";
  ck_assert_ptr_nonnull(mkdtemp(dir));
  char path[64];
  snprintf(path, sizeof path, "%s/set", dir);
  for (int with_err = 0; with_err < 2; with_err++) {
    rtf_error *ep = with_err ? &e : NULL;
    ck_assert_int_eq(rtf_raydata_write_bin(rd, path, ep), want);
    ck_assert_msg(access(path, F_OK) != 0, "write_bin left %s behind", path);
    ck_assert_int_eq(rtf_raydata_write_text(rd, path, ep), want);
    ck_assert_msg(access(path, F_OK) != 0, "write_text left %s behind", path);
    if (with_err) ck_assert_msg(strstr(e.msg, path), "message does not name the file: %s", e.msg);
    FILE *fp = tmpfile();
    ck_assert_ptr_nonnull(fp);
    ck_assert_int_eq(rtf_raydata_print_bin(rd, fp, ep), want);
    ck_assert_int_eq(rtf_raydata_print_text(rd, fp, ep), want);
    ck_assert_int_eq(ftell(fp), 0);
    fclose(fp);
  }
  rmdir(dir);
  rtf_raydata_free(rd);
}
END_TEST

/* ---- fits on hostile data ---- */

static rtf_model *fit(const rtf_raydata *rd, const rtf_build_options *o, int *st, rtf_error *e) {
  const rtf_raydata *sets[1] = {rd};
  rtf_model *m = NULL;
  *st = rtf_build_model(sets, 1, o, &m, NULL, e);
  return m;
}

START_TEST(duplicated_rays_same_fit) {
  /* Each ray twice: the least-squares solution is the same (the normal
   * equations double on both sides), so the coefficients agree to rounding:
   * 1e-9 relative to the largest coefficient covers QR on twice the rows. */
  rtf_raydata *rd = gen("dgauss28deg", 5, 4, 0), *dup;
  ck_assert_int_eq(rtf_raydata_new(2 * rd->n, &dup, NULL), RTF_OK);
  dup->thickness_mm = rd->thickness_mm;
  dup->planeoffsetinput_mm = rd->planeoffsetinput_mm;
  dup->planeoffsetoutput_mm = rd->planeoffsetoutput_mm;
  dup->wavelength_nm = rd->wavelength_nm;
  dup->output = rd->output;
  dup->failed_have_input = rd->failed_have_input;
  for (size_t i = 0; i < rd->n; i++) {
    double in[6] = {rd->in.ox[i], rd->in.oy[i], rd->in.oz[i], rd->in.dx[i], rd->in.dy[i], rd->in.dz[i]};
    double out[6] = {rd->out.ox[i], rd->out.oy[i], rd->out.oz[i], rd->out.dx[i], rd->out.dy[i], rd->out.dz[i]};
    for (int r = 0; r < 2; r++) {
      rtf_error e;
      ck_assert_msg(rtf_raydata_append(dup, in, rd->pass[i] ? out : NULL, rd->height[i], &e) == RTF_OK,
                    "%s", e.msg);
    }
  }
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.degree = 4;
  o.raypass = NULL;
  int st;
  rtf_error e;
  rtf_model *a = fit(rd, &o, &st, &e);
  ck_assert_msg(st == RTF_OK, "%s", e.msg);
  rtf_model *b = fit(dup, &o, &st, &e);
  ck_assert_msg(st == RTF_OK, "%s", e.msg);
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    if (!a->wl[0].present[k]) continue;
    const rtf_poly *pa = &a->wl[0].poly[k], *pb = &b->wl[0].poly[k];
    ck_assert_uint_eq(pa->terms.n, pb->terms.n);
    double big = 0;
    for (size_t i = 0; i < pa->terms.n; i++) big = fmax(big, fabs(pa->coeff[i]));
    for (size_t i = 0; i < pa->terms.n; i++)
      ck_assert_msg(fabs(pa->coeff[i] - pb->coeff[i]) <= 1e-9 * big, "output %d term %zu: %g vs %g", k,
                    i, pa->coeff[i], pb->coeff[i]);
  }
  rtf_model_free(a);
  rtf_model_free(b);
  rtf_raydata_free(dup);
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(all_vignetted_is_an_error) {
  rtf_raydata *rd = gen("petzval", 3, 2, 0);
  for (size_t i = 0; i < rd->n; i++) {
    rd->pass[i] = 0;
    rd->out.ox[i] = rd->out.oy[i] = rd->out.oz[i] = NAN;
    rd->out.dx[i] = rd->out.dy[i] = rd->out.dz[i] = NAN;
  }
  rtf_error e;
  ck_assert_int_eq(rtf_raydata_check(rd, &e), RTF_OK);
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.degree = 3;
  int st;
  rtf_model *m = fit(rd, &o, &st, &e);
  ck_assert_msg(st != RTF_OK, "a fit of no passing ray succeeded");
  ck_assert_ptr_null(m);
  ck_assert_msg(strstr(e.msg, "pass"), "message does not say why: %s", e.msg);
  int st_e = st;
  m = fit(rd, &o, &st, NULL);
  ck_assert_msg(st == st_e && !m, "with a NULL rtf_error: status %s, wanted %s", rtf_strerror(st),
                rtf_strerror(st_e));
  o.method = RTF_BUILD_SPARSE_OMP;
  o.terms = 3;
  m = fit(rd, &o, &st, &e);
  ck_assert_msg(st != RTF_OK && !m, "a sparse fit of no passing ray succeeded");
  m = fit(rd, &o, &st, NULL);
  ck_assert_msg(st != RTF_OK && !m, "a sparse fit of no passing ray succeeded with a NULL rtf_error");
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(single_field_height) {
  /* One height (the axis): every input y is 0 and no power of y can be
   * determined. The fit must say that it is the field height, for dense and
   * sparse fits alike. */
  rtf_raydata *rd = gen("dgauss28deg", 1, 6, 0);
  ck_assert_uint_eq(rd->nheights, 1);
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.degree = 3;
  o.raypass = NULL;
  for (int method = 0; method < 2; method++) {
    o.method = method ? RTF_BUILD_SPARSE_OLS : RTF_BUILD_DENSE;
    o.terms = 4;
    int st;
    rtf_error e;
    rtf_model *m = fit(rd, &o, &st, &e);
    ck_assert_msg(st == RTF_EINVAL && !m, "status %s: %s", rtf_strerror(st), e.msg);
    ck_assert_msg(strstr(e.msg, "field height"), "message does not say why: %s", e.msg);
    m = fit(rd, &o, &st, NULL);
    ck_assert_msg(st == RTF_EINVAL && !m, "with a NULL rtf_error: status %s", rtf_strerror(st));
  }
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(dense_degree_0_and_30) {
  rtf_raydata *rd = gen("dgauss28deg", 5, 4, 0);
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.raypass = NULL;
  o.degree = 0;
  int st;
  rtf_error e;
  rtf_model *m = fit(rd, &o, &st, &e);
  /* Degree 0 (a constant) is below the documented 1..30: refused by name. */
  ck_assert_msg(st == RTF_EINVAL && !m, "degree 0: status %d", st);
  ck_assert_msg(strstr(e.msg, "degree"), "%s", e.msg);
  m = fit(rd, &o, &st, NULL);
  ck_assert_msg(st == RTF_EINVAL && !m, "degree 0, NULL rtf_error: status %d", st);
  /* Degree 30 on a few hundred rays: thousands of terms per output; too few
   * rows to determine them, which must be said (RTF_ERANK / RTF_EINVAL),
   * never a model of NaNs. */
  o.degree = 30;
  m = fit(rd, &o, &st, &e);
  ck_assert_msg((st == RTF_ERANK || st == RTF_EINVAL) && !m, "degree 30: status %s: %s", rtf_strerror(st),
                e.msg);
  ck_assert_msg(strstr(e.msg, "terms"), "message does not say why: %s", e.msg);
  int st30 = st;
  m = fit(rd, &o, &st, NULL);
  ck_assert_msg(st == st30 && !m, "degree 30, NULL rtf_error: status %s", rtf_strerror(st));
  o.degree = 31;
  m = fit(rd, &o, &st, &e);
  ck_assert_msg(st == RTF_EINVAL && !m, "degree 31: status %d", st);
  m = fit(rd, &o, &st, NULL);
  ck_assert_msg(st == RTF_EINVAL && !m, "degree 31, NULL rtf_error: status %d", st);
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(sparse_0_and_1_terms) {
  rtf_raydata *rd = gen("dgauss28deg", 5, 4, 0);
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.raypass = NULL;
  o.method = RTF_BUILD_SPARSE_OLS;
  o.max_degree = 5;
  o.holdout_every = 0;
  o.terms = 0;
  int st;
  rtf_error e;
  rtf_model *m = fit(rd, &o, &st, &e);
  ck_assert_msg(st == RTF_EINVAL && !m, "0 terms: status %d", st);
  ck_assert_msg(strlen(e.msg) > 0, "no message");
  m = fit(rd, &o, &st, NULL);
  ck_assert_msg(st == RTF_EINVAL && !m, "0 terms, NULL rtf_error: status %d", st);
  o.terms = 1;
  for (int method = 0; method < 2; method++) {
    o.method = method ? RTF_BUILD_SPARSE_OMP : RTF_BUILD_SPARSE_OLS;
    m = fit(rd, &o, &st, &e);
    ck_assert_msg(st == RTF_OK, "1 term: %s", e.msg);
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if (m->wl[0].present[k]) ck_assert_uint_eq(m->wl[0].poly[k].terms.n, 1);
    assert_model_finite(m);
    ck_assert_uint_gt(apply_all(m, rd), 0);
    rtf_model_free(m);
  }
  rtf_raydata_free(rd);
}
END_TEST

/* ---- lenses with extreme radii ---- */

/* A singlet: front radius r1, flat back, stop in front. */
static int singlet(double r1, double semi, rtf_lens **L, rtf_error *e) {
  rtf_surface s[3];
  memset(s, 0, sizeof s);
  s[0] = (rtf_surface){.radius = 0, .thickness = 1, .ior = 1, .semi_aperture = semi};
  s[1] = (rtf_surface){.radius = r1, .thickness = 2, .ior = 1.5, .semi_aperture = semi};
  s[2] = (rtf_surface){.radius = 1e6, .thickness = 50, .ior = 1, .semi_aperture = semi};
  return rtf_lens_new(s, 3, "singlet", L, e);
}

START_TEST(extreme_radii) {
  rtf_lens *L;
  rtf_error e;
  /* 1e-6 mm with a 6 mm aperture: no such cap; refused by name. */
  ck_assert_int_eq(singlet(1e-6, 6, &L, &e), RTF_EINVAL);
  ck_assert_msg(strstr(e.msg, "1e-06"), "%s", e.msg);
  ck_assert_int_eq(singlet(1e-6, 6, &L, NULL), RTF_EINVAL);
  /* 1e-6 mm with an aperture that fits (5e-7): a legal microscopic ball
   * lens; tracing through it gives a ray or a failure status, never NaN. */
  if (singlet(1e-6, 5e-7, &L, &e) == RTF_OK) {
    rtf_tracer *tr;
    ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, &e), RTF_OK);
    for (int i = 0; i < 5; i++) {
      rtf_ray in = {{0, 1e-7 * i, 0}, {0, 0, 1}}, out;
      if (rtf_tracer_trace(tr, &in, &out, NULL) == RTF_RAY_PASS)
        for (int k = 0; k < 3; k++) ck_assert(isfinite(out.o[k]) && isfinite(out.d[k]));
    }
    rtf_tracer_free(tr);
    rtf_lens_free(L);
  }
  /* 1e9 mm is flat (>= 1e5): the same rays as a flat surface exactly; a
   * refraction by a sphere of radius 1e9 would differ by ~y / 1e9 rad. */
  rtf_lens *flat;
  ck_assert_int_eq(singlet(1e9, 6, &L, &e), RTF_OK);
  ck_assert_int_eq(singlet(1e6, 6, &flat, &e), RTF_OK);
  rtf_tracer *ta, *tb;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &ta, &e), RTF_OK);
  ck_assert_int_eq(rtf_tracer_new(flat, 550, NULL, &tb, &e), RTF_OK);
  for (int i = 0; i < 5; i++) {
    double s = sqrt(1 + 0.01 * i * i);
    rtf_ray in = {{0, 1.0 * i, 0}, {0, 0.1 * i / s, 1 / s}}, oa, ob;
    int sa = rtf_tracer_trace(ta, &in, &oa, NULL), sb = rtf_tracer_trace(tb, &in, &ob, NULL);
    ck_assert_int_eq(sa, sb);
    if (sa != RTF_RAY_PASS) continue;
    for (int k = 0; k < 3; k++) {
      ck_assert(isfinite(oa.o[k]) && isfinite(oa.d[k]));
      ck_assert_double_eq_tol(oa.o[k], ob.o[k], 1e-12);
      ck_assert_double_eq_tol(oa.d[k], ob.d[k], 1e-12);
    }
  }
  rtf_tracer_free(ta);
  rtf_tracer_free(tb);
  rtf_lens_free(L);
  rtf_lens_free(flat);
}
END_TEST

/* ---- rendering ---- */

static rtf_scene *scene_with_film(size_t xres, size_t yres, size_t spp, double radius, int *st,
                                  rtf_error *e) {
  char text[1024];
  snprintf(text, sizeof text,
           "LookAt 0 0 -5  0 0 0  0 1 0\nCamera \"perspective\" \"float fov\" 30\n"
           "Film \"rgb\" \"integer xresolution\" %zu \"integer yresolution\" %zu\n"
           "Sampler \"independent\" \"integer pixelsamples\" %zu\n"
           "Integrator \"path\" \"integer maxdepth\" 1\nWorldBegin\n"
           "LightSource \"infinite\" \"rgb L\" [0.5 0.5 0.5]\n"
           "Material \"diffuse\" \"rgb reflectance\" [0.5 0.5 0.5]\n"
           "Shape \"sphere\" \"float radius\" %g\n",
           xres, yres, spp, radius);
  rtf_scene *s = NULL;
  *st = rtf_scene_parse(text, strlen(text), "film.pbrt", &s, e);
  return s;
}

static rtf_image *render(const rtf_scene *s, size_t spp) {
  rtf_camera *cam;
  rtf_error e;
  rtf_camera_film f = {s->film.xres, s->film.yres, s->film.diagonal_mm};
  ck_assert_int_eq(rtf_camera_new_perspective(s->camera.world_from_camera, s->camera.fov_deg, &f, &cam, &e),
                   RTF_OK);
  rtf_render_opts o;
  rtf_render_opts_default(&o);
  o.spp = spp;
  rtf_image *img;
  ck_assert_msg(rtf_render(s, cam, &o, &img, &e) == RTF_OK, "%s", e.msg);
  rtf_camera_free(cam);
  for (size_t i = 0; i < 3 * img->width * img->height; i++)
    ck_assert_msg(isfinite(img->px[i]) && img->px[i] >= 0, "pixel value %zu is %g", i, img->px[i]);
  return img;
}

START_TEST(zero_spp_refused) {
  int st;
  rtf_error e;
  rtf_scene *s = scene_with_film(4, 4, 0, 1, &st, &e);
  ck_assert_msg(st == RTF_EINVAL || st == RTF_EPARSE, "status %d", st);
  ck_assert_ptr_null(s);
  ck_assert_msg(strstr(e.msg, "film.pbrt:4:"), "%s", e.msg);
  int st_e = st;
  s = scene_with_film(4, 4, 0, 1, &st, NULL);
  ck_assert_msg(st == st_e && !s, "with a NULL rtf_error: status %d", st);
}
END_TEST

/* The scenes below: a diffuse sphere (reflectance 0.5) under a uniform sky
 * of 0.5, one bounce. A camera ray that meets the sphere sees exactly 0.5 *
 * 0.5 = 0.25 (a cosine-sampled bounce off a convex body always escapes to
 * the sky, and the estimator is then reflectance times sky); a miss sees 0.5. */

START_TEST(one_by_one_film) {
  /* One pixel spanning the whole 30 degree view of a unit sphere 5 away: its
   * disc covers pi tan^2(asin 0.2) / (2 tan 15 deg)^2 = 0.456 of the film, so
   * the pixel is 0.5 - 0.25 * 0.456. Over 256 samples the covered fraction
   * has a standard error of sqrt(0.456 * 0.544 / 256) = 0.031, i.e. 0.008 in
   * the pixel: 0.03 is four of them. */
  int st;
  rtf_error e;
  rtf_scene *s = scene_with_film(1, 1, 1, 1, &st, &e);
  ck_assert_msg(st == RTF_OK, "%s", e.msg);
  rtf_image *img = render(s, 256);
  ck_assert_uint_eq(img->width, 1);
  ck_assert_uint_eq(img->height, 1);
  double t = tan(asin(0.2)), frac = M_PI * t * t / (4 * tan(M_PI / 12) * tan(M_PI / 12));
  ck_assert_msg(fabs(img->px[0] - (0.5 - 0.25 * frac)) < 0.03, "%g vs %g", img->px[0], 0.5 - 0.25 * frac);
  rtf_image_free(img);
  rtf_scene_free(s);
}
END_TEST

START_TEST(wide_film_16k) {
  /* 16384 x 1 pixels: the 30 degree field of view spans the single row's
   * height, so each pixel is 2 tan 15 deg = 0.54 wide in tangent units and the
   * row spans almost 180 degrees. A sphere of radius 3 at 5 subtends a
   * tangent radius 0.75 > |corner of the middle pixel| = 0.6: the middle
   * pixels are exactly 0.25, the outer ones (looking sideways) exactly 0.5. */
  int st;
  rtf_error e;
  rtf_scene *s = scene_with_film(16384, 1, 1, 3, &st, &e);
  ck_assert_msg(st == RTF_OK, "%s", e.msg);
  rtf_image *img = render(s, 1);
  ck_assert_uint_eq(img->width, 16384);
  /* float pixels: 1e-6 is rounding */
  ck_assert_double_eq_tol(img->px[0], 0.5, 1e-6);
  ck_assert_double_eq_tol(img->px[3 * 16383], 0.5, 1e-6);
  ck_assert_double_eq_tol(img->px[3 * 8191], 0.25, 1e-6);
  ck_assert_double_eq_tol(img->px[3 * 8192], 0.25, 1e-6);
  rtf_image_free(img);
  rtf_scene_free(s);
}
END_TEST

int main(void) {
  Suite *s = suite_create("hostile");
  TCase *tc = tcase_create("hostile");
  tcase_add_test(tc, nan_and_inf_in_text_rejected_with_line);
  tcase_add_test(tc, nan_in_binary_rejected);
  tcase_add_test(tc, append_refuses_non_finite);
  tcase_add_test(tc, invalid_set_never_written);
  tcase_add_test(tc, duplicated_rays_same_fit);
  tcase_add_test(tc, all_vignetted_is_an_error);
  tcase_add_test(tc, single_field_height);
  tcase_add_test(tc, dense_degree_0_and_30);
  tcase_add_test(tc, sparse_0_and_1_terms);
  tcase_add_test(tc, extreme_radii);
  tcase_add_test(tc, zero_spp_refused);
  tcase_add_test(tc, one_by_one_film);
  tcase_add_test(tc, wide_film_16k);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
