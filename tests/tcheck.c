/* tcheck.c: Check runner that speaks TAP for automake's tap-driver. */
#include "tcheck.h"

#include <jansson.h>

#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "poly.h"
#include "raypass.h"
#include "trace.h"

#ifndef RTF_CC
#define RTF_CC "cc"
#endif

int tcheck_run(Suite *s) {
  SRunner *sr = srunner_create(s);
  srunner_set_tap(sr, "-");
  srunner_run_all(sr, CK_SILENT);
  int failed = srunner_ntests_failed(sr);
  srunner_free(sr);
  return failed ? EXIT_FAILURE : EXIT_SUCCESS;
}

static const char *join(const char *env, const char *fallback, const char *rel) {
  static _Thread_local char buf[4096];
  const char *base = getenv(env);
  snprintf(buf, sizeof buf, "%s/%s", base && *base ? base : fallback, rel);
  return buf;
}

const char *tcheck_reference(const char *rel) {
  return join("RTF_REFERENCE", "tests/reference", rel);
}

const char *tcheck_srcpath(const char *rel) { return join("top_srcdir", ".", rel); }

int tcheck_thin_map(const void *ctx, const rtf_ray *in, rtf_ray *out) {
  const tcheck_thin *t = ctx;
  if (!(in->d[2] > 0)) return 0;
  double s = -in->o[2] / in->d[2];
  double x = in->o[0] + s * in->d[0], y = in->o[1] + s * in->d[1];
  if (x * x + y * y > t->A * t->A) return 0;
  double ux = in->d[0] / in->d[2] - x / t->F, uy = in->d[1] / in->d[2] - y / t->F;
  double l = sqrt(ux * ux + uy * uy + 1);
  out->o[0] = x, out->o[1] = y, out->o[2] = 0;
  out->d[0] = ux / l, out->d[1] = uy / l, out->d[2] = 1 / l;
  return 1;
}

double tcheck_disc_esf(double x, double R) {
  if (x <= -R) return 0;
  if (x >= R) return 1;
  return (R * R * acos(-x / R) + x * sqrt(R * R - x * x)) / (M_PI * R * R);
}

/* The folder and files live only until the object is loaded: a loaded
 * object needs no file. */
void *tcheck_generated(const struct rtf_polyeval *ev, const char *name, int single,
                       const char *flags, void **handle) {
  char dir[] = "/tmp/rtf-test-codegen-XXXXXX", src[128], so[128], cmd[1024];
  ck_assert_ptr_nonnull(mkdtemp(dir));
  snprintf(src, sizeof src, "%s/%s.c", dir, name);
  snprintf(so, sizeof so, "%s/%s.so", dir, name);
  FILE *f = fopen(src, "w");
  ck_assert_ptr_nonnull(f);
  rtf_error e;
  int st = single ? rtf_polyeval_write_c_float(ev, name, NULL, f, &e)
                  : rtf_polyeval_write_c(ev, name, NULL, f, &e);
  ck_assert_msg(st == RTF_OK, "%s", e.msg);
  ck_assert_int_eq(fclose(f), 0);
  snprintf(cmd, sizeof cmd, "%s %s -shared -fPIC -o %s %s", RTF_CC, flags, so, src);
  ck_assert_msg(system(cmd) == 0, "'%s' failed", cmd);
  *handle = dlopen(so, RTLD_NOW | RTLD_LOCAL);
  ck_assert_msg(*handle != NULL, "%s", dlerror());
  void *sym = dlsym(*handle, name);
  ck_assert_ptr_nonnull(sym);
  ck_assert_int_eq(unlink(so), 0);
  ck_assert_int_eq(unlink(src), 0);
  ck_assert_int_eq(rmdir(dir), 0);
  return sym;
}

void tcheck_generated_close(void *handle) { dlclose(handle); }

/* The rule's quantities (raypass.h) for the double query at (r, x, y):
 * the smallest |phi_i| over the circles and M. */
double tcheck_circles_min_phi(const rtf_raypass *rp, double r, double x, double y, double *M) {
  const size_t n = rtf_raypass_circles_count(rp);
  double m = fmax(fabs(r), fmax(fabs(x), fabs(y))), p = INFINITY;
  for (size_t i = 0; i < n; i++) {
    double R, s;
    rtf_raypass_circles_get(rp, i, &R, &s);
    const double dy = y - r * s;
    m = fmax(m, fmax(R, fabs(r * s)));
    p = fmin(p, fabs(x * x + dy * dy - R * R));
  }
  *M = m;
  return p;
}

/* Whether the float answer s of query (r, x, y) keeps the circles'
 * rounding rule: it is the double query's answer on the widened values, or
 * neither refuses and some |phi_i| lies within the band. phi_i is computed
 * here in double (its own error a few 2^-53 M^2: nothing against the band
 * of RTF_RAYPASS_CIRCLES_FLOAT_ULPS 2^-24 M^2). */
int tcheck_circles_float_within_rule(const rtf_raypass *rp, float r, float x, float y, int s) {
  const int d = rtf_raypass_classify(rp, r, x, y);
  if (s == d) return 1;
  if (s == RTF_RAYPASS_REFUSED || d == RTF_RAYPASS_REFUSED) return 0;
  double M;
  const double p = tcheck_circles_min_phi(rp, r, x, y, &M);
  return p < RTF_RAYPASS_CIRCLES_FLOAT_ULPS * ldexp(M * M, -24);
}

/* A radial ray-pass function (JSON) enclosing the same region as the
 * ellipses of rp: per kept height the ellipse's centre and its distance
 * from the centre at m pseudo-angles a = uy / (|ux| + |uy|), i.e. along the
 * unit vector proportional to (1 - |a|, a). Every third height is dropped,
 * so the positions are unevenly spaced. */
rtf_raypass *tcheck_radial_from_ellipses(const rtf_raypass *rp, size_t m) {
  json_t *o;
  rtf_error e;
  ck_assert_msg(rtf_raypass_to_json(rp, &o, &e) == RTF_OK, "%s", e.msg);
  json_t *pos = json_object_get(o, "positions"), *rx = json_object_get(o, "radiiX"),
         *ry = json_object_get(o, "radiiY"), *cy = json_object_get(o, "centersY");
  ck_assert(pos && rx && ry && cy);
  json_t *r = json_object(), *P = json_array(), *C = json_array(), *R = json_array();
  for (size_t k = 0; k < json_array_size(pos); k++) {
    if (k % 3 == 1) continue;
    const double a = json_number_value(json_array_get(rx, k)), b = json_number_value(json_array_get(ry, k));
    json_array_append_new(P, json_real(json_number_value(json_array_get(pos, k))));
    json_array_append_new(C, json_real(json_number_value(json_array_get(cy, k))));
    for (size_t j = 0; j < m; j++) {
      const double t = -1 + 2 * (double)j / (double)(m - 1), ux = 1 - fabs(t), uy = t,
                   l = hypot(ux, uy), q = hypot(ux / l / a, uy / l / b);
      json_array_append_new(R, json_real(a > 0 && b > 0 ? 1 / q : 0));
    }
  }
  json_object_set_new(r, "method", json_string("radial"));
  json_object_set_new(r, "intersectPlaneDistance", json_real(rtf_raypass_plane_distance(rp)));
  json_object_set_new(r, "angles", json_integer((json_int_t)m));
  json_object_set_new(r, "positions", P);
  json_object_set_new(r, "centersY", C);
  json_object_set_new(r, "radii", R);
  rtf_raypass *out;
  ck_assert_msg(rtf_raypass_from_json(r, &out, &e) == RTF_OK, "%s", e.msg);
  json_decref(r);
  json_decref(o);
  return out;
}

/* Radial's float rounding rule (raypass.h): the largest |position|,
 * |centre| and radius of the table. */
double tcheck_radial_table_max(const rtf_raypass *rp) {
  json_t *o;
  rtf_error e;
  ck_assert_msg(rtf_raypass_to_json(rp, &o, &e) == RTF_OK, "%s", e.msg);
  double t = 0;
  const char *keys[3] = {"positions", "centersY", "radii"};
  for (int k = 0; k < 3; k++) {
    json_t *a = json_object_get(o, keys[k]);
    for (size_t i = 0; i < json_array_size(a); i++) t = fmax(t, fabs(json_number_value(json_array_get(a, i))));
  }
  json_decref(o);
  return t;
}

/* Whether the float answer s of query (r, x, y) keeps the rule: it is the
 * double query's answer on the widened values, or the double query's
 * answer is not constant over the box of half-width RTF_RAYPASS_RADIAL_FLOAT_ULPS
 * float ulps of M about the query (r in it too), M the largest of |r|, |x|,
 * |y| and the table's magnitudes: judged at the box's eight corners (the
 * boundary is piecewise smooth: a box it crosses has corners either side).
 * Refusals are exact: never in a band. */
int tcheck_radial_float_within_rule(const rtf_raypass *rp, double tmax, float r, float x, float y, int s) {
  const int d = rtf_raypass_classify(rp, r, x, y);
  if (s == d) return 1;
  if (s == RTF_RAYPASS_REFUSED || d == RTF_RAYPASS_REFUSED) return 0;
  const double M = fmax(fmax(fabs((double)r), tmax), fmax(fabs((double)x), fabs((double)y)));
  const double h = RTF_RAYPASS_RADIAL_FLOAT_ULPS * ldexp(M, -24);
  for (int c = 0; c < 8; c++)
    if (rtf_raypass_classify(rp, fmin(fmax(0, r + (c & 1 ? h : -h)), rtf_raypass_max_height(rp)),
                             x + (c & 2 ? h : -h), y + (c & 4 ? h : -h)) != d)
      return 1;
  return 0;
}
