/* test_radial.c: the radial ray-pass function's batched queries: against
 * its closed form (a disc about a linear centre, radius linear in height
 * between positions) and the one-ray query bit for bit over the batched
 * query's ways to an interval (and the ellipses', which share them: the
 * same discs as ellipses), allocation failures, and its float query's
 * rounding rule (raypass.h). */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "model.h"
#include "raypass_impl.h"
#include "rng.h"
#include "tcheck.h"

/* The paper's dgauss28deg file (minimal ellipses) with a radial ray-pass
 * function of 17 pseudo-angles enclosing the same region in their place. */
static const char *const dgauss_ref = "rtf-json/dgauss28deg-zemax-poly5-raytransfer.json";

static rtf_model *load_ref(const char *name) {
  rtf_model *m = NULL;
  rtf_error e;
  ck_assert_msg(rtf_model_load(tcheck_reference(name), &m, &e) == RTF_OK, "%s", e.msg);
  return m;
}

static rtf_model *load_radial_model(void) {
  rtf_model *m = load_ref(dgauss_ref);
  rtf_raypass *rp = tcheck_radial_from_ellipses(m->wl[0].raypass, 17);
  rtf_raypass_free(m->wl[0].raypass);
  m->wl[0].raypass = rp;
  return m;
}

START_TEST(radial_query_closed_form) {
  /* A radial function whose radius is rho0 at every height and direction,
   * centre (0, s r) linear in height: pass exactly when the point lies in
   * the disc of radius rho0 about (0, s r), for r up to the last height.
   * Tolerance: the query's interpolation rounds the centre and radius to a
   * few units in the last place, so points within 1e-12 mm of the circle are
   * not judged. Batched and one at a time. */
  const double rho0 = 2.5, sl = 0.4;
  const char *js = "{\"method\":\"radial\",\"intersectPlaneDistance\":17,\"angles\":5,"
                   "\"positions\":[0,1.5,4,4.25,9],\"centersY\":[0,0.6,1.6,1.7,3.6],"
                   "\"radii\":[2.5,2.5,2.5,2.5,2.5, 2.5,2.5,2.5,2.5,2.5, 2.5,2.5,2.5,2.5,2.5,"
                   "2.5,2.5,2.5,2.5,2.5, 2.5,2.5,2.5,2.5,2.5]}";
  json_error_t je;
  json_t *o = json_loads(js, 0, &je);
  ck_assert(o);
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_msg(rtf_raypass_from_json(o, &rp, &e) == RTF_OK, "%s", e.msg);
  json_decref(o);
  enum { N = 2001 };
  static double r[N], px[N], py[N];
  uint8_t out[N];
  rtf_rng g;
  rtf_rng_seed(&g, 5, 0);
  for (int i = 0; i < N; i++) {
    r[i] = 10 * rtf_rng_uniform(&g);
    px[i] = 6 * (rtf_rng_uniform(&g) - 0.5);
    py[i] = sl * r[i] + 6 * (rtf_rng_uniform(&g) - 0.5);
  }
  rtf_raypass_classify_batch(rp, N, r, px, py, out);
  int npass = 0, nfail = 0;
  for (int i = 0; i < N; i++) {
    const double d = hypot(px[i], py[i] - sl * r[i]) - rho0;
    const int want = r[i] > 9 ? RTF_RAYPASS_REFUSED : d < 0 ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
    if (fabs(d) < 1e-12) continue;
    ck_assert_msg(out[i] == want, "query %d (r %g, %g, %g): %d, want %d", i, r[i], px[i], py[i], out[i], want);
    ck_assert_int_eq(rtf_raypass_classify(rp, r[i], px[i], py[i]), want);
    npass += want == RTF_RAYPASS_PASS, nfail += want == RTF_RAYPASS_FAIL;
  }
  ck_assert_int_gt(npass, 100);
  ck_assert_int_gt(nfail, 100);
  rtf_raypass_free(rp);
}
END_TEST

/* Radial layout i of radial_interval_layouts: positions, their count and
 * the compare count the batched query is expected to run with (0: the
 * method's own one-position buckets; more: the positions' index). */
static const double radial_layout_pos[5][12] = {
    {0.5, 1.25, 2, 2.75, 3.5, 4.25, 5, 5.75, 6.5, 7.25, 8, 8.75}, /* even, from above 0 */
    {0, 0.8, 1.6, 1.8, 2, 2.05, 2.1, 2.15, 2.4, 3.2, 6.4, 9.6},  /* refined: gaps 0.05 .. 3.2 */
    {0, 1e-4, 2, 3, 4, 5, 6, 7, 8, 9},                           /* two closer than 1 / 64 of the rest */
    {0, 1e-5, 2e-5, 4, 8, 9},                                    /* three */
    /* three about 1e-4 apart far from 0: radii changing by up to 1 mm over
     * 1e-4 mm, lines whose values at r = 0 are some 1e5 mm (a float query
     * that evaluated them from there would lose some 4e-3 mm) */
    {20, 20.000137, 20.000291, 20.5, 21, 25, 30}};
static const size_t radial_layout_n[5] = {12, 12, 10, 6, 7};
static const int radial_layout_cmax[5] = {0, 0, 2, 3, 3};

/* The radius of layout height k: 1.5 to 2.5 mm, up and down. */
static double radial_layout_rho(size_t k) { return 1.5 + (double)((k * 7) % 5) / 4; }

/* The closed form of a radial function over layout i: the radius linear in
 * height between positions (the first below the first), found by a scan. */
static double radial_layout_radius(int i, double r) {
  const double *pos = radial_layout_pos[i];
  const size_t n = radial_layout_n[i];
  if (r <= pos[0]) return radial_layout_rho(0);
  size_t k = 0;
  while (k + 2 < n && r > pos[k + 1]) k++;
  const double w = (r - pos[k]) / (pos[k + 1] - pos[k]);
  return radial_layout_rho(k) + w * (radial_layout_rho(k + 1) - radial_layout_rho(k));
}

/* A radial function over layout i: at height k the radius
 * radial_layout_rho(k) in every direction (9 of them), centre (0, sl r). */
static rtf_raypass *radial_layout(int i, double sl) {
  json_t *o = json_object(), *P = json_array(), *C = json_array(), *R = json_array();
  for (size_t k = 0; k < radial_layout_n[i]; k++) {
    json_array_append_new(P, json_real(radial_layout_pos[i][k]));
    json_array_append_new(C, json_real(sl * radial_layout_pos[i][k]));
    for (int j = 0; j < 9; j++) json_array_append_new(R, json_real(radial_layout_rho(k)));
  }
  json_object_set_new(o, "method", json_string("radial"));
  json_object_set_new(o, "intersectPlaneDistance", json_real(17));
  json_object_set_new(o, "angles", json_integer(9));
  json_object_set_new(o, "positions", P);
  json_object_set_new(o, "centersY", C);
  json_object_set_new(o, "radii", R);
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_msg(rtf_raypass_from_json(o, &rp, &e) == RTF_OK, "%s", e.msg);
  json_decref(o);
  return rp;
}

/* The same discs as minimal ellipses (rx = ry = radial_layout_rho(k), centre
 * (0, sl pos[k])): pbrt's interpolation of them is the closed form too. */
static rtf_raypass *ellipse_layout(int i, double sl) {
  const size_t n = radial_layout_n[i];
  double rr[12], cx[12], cy[12];
  for (size_t k = 0; k < n; k++) rr[k] = radial_layout_rho(k), cx[k] = 0, cy[k] = sl * radial_layout_pos[i][k];
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_msg(rtf_raypass_ellipse_new(n, radial_layout_pos[i], rr, rr, cx, cy, 17, &rp, &e) == RTF_OK, "%s",
                e.msg);
  return rp;
}

START_TEST(height_interval_layouts) {
  /* Radial (_i < 5) and ellipses (_i >= 5, the same discs), on layout _i %
   * 5. The batched queries find a height's interval in one of three ways
   * (one-position buckets; the positions' index with two compares, or
   * with a compare count known only at run time), and by a shortcut where
   * four queries share one: each against the closed form (a disc about
   * (0, sl r) whose radius is linear in height between positions, the
   * same at every direction, which the query interpolates exactly up to
   * rounding, hence points within 1e-12 mm of the circle are not judged;
   * a wrong interval gives another radius) and against the one-ray query, bit for
   * bit, on heights in runs that sit on positions, an ulp either side,
   * between them, below the first and beyond the last; then the same
   * function in a model, the whole-model batch against rtf_model_apply
   * ray by ray (status exactly), on rays starting at those heights. */
  const int ell = _i >= 5, lay = _i % 5;
  /* the centre's slope: 1 on layout 4, so that its model's rays (from
   * heights 20 to 30) cross near the discs there too */
  const double sl = lay == 4 ? 1 : 0.4;
  rtf_raypass *rp = ell ? ellipse_layout(lay, sl) : radial_layout(lay, sl);
  {
    rp_fused f;
    ck_assert_msg(rp_fused_get(rp, &f), "case %d: no fused query", _i);
    ck_assert_msg(f.cmax == radial_layout_cmax[lay], "case %d: compare count %d, want %d", _i, f.cmax,
                  radial_layout_cmax[lay]);
  }
  const double *pos = radial_layout_pos[lay];
  const size_t np = radial_layout_n[lay];
  const double p0 = pos[0], last = pos[np - 1];
  enum { N = 4003 };
  static double r[N], px[N], py[N];
  static uint8_t out[N];
  rtf_rng g;
  rtf_rng_seed(&g, 41 + (uint64_t)_i, 0);
  for (int i = 0; i < N; i++) {
    /* runs of 5 against groups of 4: some groups share an interval, some
     * straddle a position */
    const int run = i / 5, kind = run % 4;
    const double p = pos[(size_t)run % np];
    r[i] = kind == 0   ? p
           : kind == 1 ? (i % 2 ? nextafter(p, -INFINITY) : nextafter(p, INFINITY))
           : kind == 2 ? (1.05 * last + 0.1) * rtf_rng_uniform(&g)
                       : p + 0.001 * (double)(i % 5);
    const double ang = 2 * M_PI * rtf_rng_uniform(&g), d = 5 * sqrt(rtf_rng_uniform(&g));
    px[i] = d * cos(ang);
    py[i] = sl * fmax(r[i], p0) + d * sin(ang);
    if (i % 97 == 5) r[i] = NAN;
    if (i % 89 == 6) r[i] = -1e-3;
  }
  rtf_raypass_classify_batch(rp, N, r, px, py, out);
  int seen[3] = {0};
  for (int i = 0; i < N; i++) {
    const int one = rtf_raypass_classify(rp, r[i], px[i], py[i]);
    ck_assert_msg(out[i] == one, "case %d, query %d (r %.17g, %.17g, %.17g): batch %d, one %d", _i, i, r[i],
                  px[i], py[i], out[i], one);
    seen[one]++;
    if (!(r[i] >= 0 && r[i] <= last)) {
      ck_assert_msg(one == RTF_RAYPASS_REFUSED, "case %d, query %d (r %g): %d, want refused", _i, i, r[i], one);
      continue;
    }
    const double dd = hypot(px[i], py[i] - sl * fmax(r[i], p0)) - radial_layout_radius(lay, r[i]);
    if (fabs(dd) < 1e-12) continue;
    ck_assert_msg(one == (dd < 0 ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL), "case %d, query %d (r %.17g, %g, %g): %d",
                  _i, i, r[i], px[i], py[i], one);
  }
  for (int s = 0; s < 3; s++) ck_assert_msg(seen[s] > 50, "case %d: answer %d seen %d times", _i, s, seen[s]);
  /* the float query on the same heights (which finds its intervals as the
   * double query does for the widened heights): within the rounding rule
   * of raypass.h, and the batch's answer that of each query asked alone */
  {
    static float fr[N], fx[N], fy[N];
    static uint8_t fo[N];
    for (int i = 0; i < N; i++) fr[i] = (float)r[i], fx[i] = (float)px[i], fy[i] = (float)py[i];
    rtf_raypass_classify_batch_f(rp, N, fr, fx, fy, fo);
    const double tmax = ell ? 0 : tcheck_radial_table_max(rp);
    for (int i = 0; i < N; i++) {
      uint8_t one;
      rtf_raypass_classify_batch_f(rp, 1, fr + i, fx + i, fy + i, &one);
      ck_assert_msg(fo[i] == one, "case %d, float query %d (r %.9g): batch %d, alone %d", _i, i, (double)fr[i],
                    fo[i], one);
      if (ell) {
        /* the ellipses' float query has no rule of its own in raypass.h:
         * against the closed form beyond a band of 64 float roundings of
         * the point's size M (its rows rounded to float and the test's
         * products each move the boundary by a few units of 2^-24 M), and
         * its refusals (a height beyond the last by more than the float
         * rounding of 1e-6) exact */
        const double fri = fr[i], M = fmax(fmax(fabs(fx[i]), fabs(fy[i])), fmax(fri, 5));
        if (!(fri >= 0 && fri <= last * (1 + 1e-6))) {
          ck_assert_msg(fo[i] == RTF_RAYPASS_REFUSED, "case %d, float query %d (r %.9g): %d, want refused", _i, i,
                        fri, fo[i]);
          continue;
        }
        if (fri > last) continue; /* within float rounding of the last position: either */
        const double dd = hypot(fx[i], fy[i] - sl * fmax(fri, p0)) - radial_layout_radius(lay, fri);
        if (fabs(dd) < 64 * 0x1p-24 * M) continue;
        ck_assert_msg(fo[i] == (dd < 0 ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL),
                      "case %d, float query %d (r %.9g, %.9g, %.9g): %d", _i, i, fri, (double)fx[i], (double)fy[i],
                      fo[i]);
        continue;
      }
      ck_assert_msg(tcheck_radial_float_within_rule(rp, tmax, fr[i], fx[i], fy[i], fo[i]),
                    "case %d, float query %d (r %.9g, %.9g, %.9g): float %d, double %d", _i, i, (double)fr[i],
                    (double)fx[i], (double)fy[i], fo[i], rtf_raypass_classify(rp, fr[i], fx[i], fy[i]));
    }
    /* the ellipses' float query near the boundary: points 3 bands inside
     * and outside the disc, at the heights above (on positions, an ulp
     * either side, between), so that a float row evaluated with an error
     * of more than the band, as a line taken from r = 0 would be on layout
     * 4, fails */
    for (int i = 0; ell && i < N; i++) {
      const float h = fr[i];
      if (!(h >= 0 && h <= last)) continue;
      const double ang = 2 * M_PI * rtf_rng_uniform(&g), c = sl * fmax(h, p0), R = radial_layout_radius(lay, h);
      const double M = fmax(R + fabs(c), fmax(h, 5)), band = 64 * 0x1p-24 * M;
      const double rr = R + (i % 2 ? 3 : -3) * band;
      const float qx = (float)(rr * cos(ang)), qy = (float)(c + rr * sin(ang));
      const double dd = hypot(qx, qy - c) - R;
      if (fabs(dd) < band) continue;
      uint8_t one;
      rtf_raypass_classify_batch_f(rp, 1, &h, &qx, &qy, &one);
      ck_assert_msg(one == (dd < 0 ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL),
                    "case %d, float query %d near the boundary (r %.9g, %.9g, %.9g, %.3g bands): %d", _i, i, (double)h,
                    (double)qx, (double)qy, dd / band, one);
    }
  }
  /* in a model: rays from (0, r) at the input plane, so that r is the
   * query's height to the bit */
  rtf_model *m = load_ref(dgauss_ref);
  rtf_raypass_free(m->wl[0].raypass);
  m->wl[0].raypass = rp;
  m->domain.max_height = 1.1 * last + 1;
  m->domain.dx[0] = m->domain.dy[0] = -0.5, m->domain.dx[1] = m->domain.dy[1] = 0.5;
  static double a[6][N], b[6][N];
  double *ws = malloc(rtf_model_workspace_size(N) * sizeof *ws);
  ck_assert(ws);
  for (int i = 0; i < N; i++) {
    a[0][i] = 0;
    a[1][i] = fabs(r[i]);
    a[2][i] = -m->planeoffsetinput;
    a[3][i] = 0.3 * (rtf_rng_uniform(&g) - 0.5);
    a[4][i] = 0.3 * (rtf_rng_uniform(&g) - 0.5);
    a[5][i] = sqrt(1 - a[3][i] * a[3][i] - a[4][i] * a[4][i]);
  }
  static uint8_t st[N];
  rtf_raybatch in = {N, a[0], a[1], a[2], a[3], a[4], a[5]}, ob = {N, b[0], b[1], b[2], b[3], b[4], b[5]};
  rtf_model_apply_batch(m, 0, &in, &ob, st, ws);
  int seenm[4] = {0};
  for (int i = 0; i < N; i++) {
    rtf_ray ray = {{a[0][i], a[1][i], a[2][i]}, {a[3][i], a[4][i], a[5][i]}}, o;
    const int s = rtf_model_apply(m, 0, &ray, &o);
    ck_assert_msg(st[i] == s, "case %d, ray %d (r %.17g): batch %d, single %d", _i, i, a[1][i], st[i], s);
    seenm[s]++;
  }
  ck_assert_msg(seenm[RTF_MODEL_PASS] > 50 && seenm[RTF_MODEL_VIGNETTED] > 50,
                "case %d: %d pass, %d vignetted", _i, seenm[RTF_MODEL_PASS], seenm[RTF_MODEL_VIGNETTED]);
  free(ws);
  rtf_model_free(m); /* frees rp */
}
END_TEST

START_TEST(radial_allocation_failures_are_clean) {
  /* A radial function (_i 0) and ellipses (_i 1) read from JSON with the
   * N-th allocation failing, for every N until it succeeds: RTF_ENOMEM and
   * nothing left behind (the sanitizer build checks for leaks), or a
   * function whose batched query answers as the one-ray query. Layout 1's
   * index has one-position buckets, the last tables read from JSON
   * allocates (rp_index_build): the first success is the one where they
   * failed, so its batched query must take the index's compares instead. */
  rtf_raypass *ref = _i ? ellipse_layout(1, 0.4) : radial_layout(1, 0.4);
  json_t *o;
  rtf_error e;
  ck_assert_msg(rtf_raypass_to_json(ref, &o, &e) == RTF_OK, "%s", e.msg);
  int ok = 0, nomem = 0;
  for (long n = 0; n < 1000 && !ok; n++) {
    rtf_raypass *rp = NULL;
    rtf_alloc_fail_after(n);
    const int st = rtf_raypass_from_json(o, &rp, &e);
    rtf_alloc_fail_after(-1);
    if (st != RTF_OK) {
      ck_assert_msg(st == RTF_ENOMEM && !rp, "allocation %ld: status %d (%s)", n, st, e.msg);
      nomem++;
      continue;
    }
    ok = 1;
    rp_fused f;
    ck_assert(rp_fused_get(rp, &f));
    ck_assert_msg(f.cmax > 0, "allocation %ld: one-position buckets after their allocation failed", n);
    enum { N = 37 };
    double r[N], px[N], py[N];
    uint8_t out[N];
    for (int i = 0; i < N; i++) r[i] = 0.27 * i, px[i] = 0.1 * (i % 7), py[i] = 0.4 * r[i] + 0.2 * (i % 5) - 0.4;
    rtf_raypass_classify_batch(rp, N, r, px, py, out);
    for (int i = 0; i < N; i++) ck_assert_int_eq(out[i], rtf_raypass_classify(ref, r[i], px[i], py[i]));
    rtf_raypass_free(rp);
  }
  ck_assert_msg(ok && nomem > 5, "never read (%d failures)", nomem);
  json_decref(o);
  rtf_raypass_free(ref);
}
END_TEST

START_TEST(radial_float_rounding_rule) {
  /* Queries drawn near radial's boundary: per query a height, a direction
   * about the centre, the boundary point along it bisected through the
   * double query, and a point off it by a signed distance log-uniform from
   * 1e-3 to 1e5 float ulps of M (the rule's band is
   * RTF_RAYPASS_RADIAL_FLOAT_ULPS of them). Every float answer must keep the
   * rule; away from the band (the double answer constant over the box) none
   * may differ; and the queries must reach well inside and well beyond the
   * band (so the rule is tried: a float query whose radii are 1e-4 too
   * large fails it; 1e-5, about 25 ulps of M here, lies within the band). */
  rtf_model *m = load_radial_model();
  const rtf_raypass *rp = m->wl[0].raypass;
  ck_assert_str_eq(rtf_raypass_method_name(rp), "radial");
  json_t *o;
  rtf_error e;
  ck_assert_msg(rtf_raypass_to_json(rp, &o, &e) == RTF_OK, "%s", e.msg);
  json_t *jp = json_object_get(o, "positions"), *jc = json_object_get(o, "centersY");
  const size_t np = json_array_size(jp);
  const double tmax = tcheck_radial_table_max(rp), last = rtf_raypass_max_height(rp);
  enum { N = 40000 };
  static float fr[N], fx[N], fy[N];
  static double off[N];
  static uint8_t out[N];
  rtf_rng g;
  rtf_rng_seed(&g, 2024, 0);
  int n = 0;
  while (n < N) {
    const double r = last * rtf_rng_uniform(&g), th = M_PI * (rtf_rng_uniform(&g) - 0.5);
    /* the centre at r, interpolated as the function does (any point
     * inside serves: the bisection is on the double query itself) */
    size_t k = 0;
    while (k + 2 < np && json_number_value(json_array_get(jp, k + 1)) < r) k++;
    const double p0 = json_number_value(json_array_get(jp, k)), p1 = json_number_value(json_array_get(jp, k + 1));
    const double c0 = json_number_value(json_array_get(jc, k)), c1 = json_number_value(json_array_get(jc, k + 1));
    const double cy = c0 + (r - p0) / (p1 - p0) * (c1 - c0), ux = cos(th), uy = sin(th);
    if (rtf_raypass_classify(rp, r, 0, cy) != RTF_RAYPASS_PASS) continue;
    double a = 0, b = 4 * tmax;
    if (rtf_raypass_classify(rp, r, b * ux, cy + b * uy) != RTF_RAYPASS_FAIL) continue;
    for (int it = 0; it < 200 && b - a > 1e-15 * tmax; it++) {
      const double t = 0.5 * (a + b);
      *(rtf_raypass_classify(rp, r, t * ux, cy + t * uy) == RTF_RAYPASS_PASS ? &a : &b) = t;
    }
    const double M = fmax(tmax, fmax(fabs(r), fabs(cy) + b));
    const double d = (rtf_rng_uniform(&g) < 0.5 ? -1 : 1) * pow(10, -3 + 8 * rtf_rng_uniform(&g));
    const double t = a + d * ldexp(M, -24);
    fr[n] = (float)r, fx[n] = (float)(t * ux), fy[n] = (float)(cy + t * uy);
    off[n] = fabs(d);
    n++;
  }
  json_decref(o);
  rtf_raypass_classify_batch_f(rp, N, fr, fx, fy, out);
  int differ = 0, near = 0, far = 0;
  for (int i = 0; i < N; i++) {
    ck_assert_msg(tcheck_radial_float_within_rule(rp, tmax, fr[i], fx[i], fy[i], out[i]),
                  "query %d (r %.9g, %.9g, %.9g, %.3g ulps off the boundary): float %d, double %d outside the band",
                  i, (double)fr[i], (double)fx[i], (double)fy[i], off[i], out[i],
                  rtf_raypass_classify(rp, fr[i], fx[i], fy[i]));
    differ += out[i] != rtf_raypass_classify(rp, fr[i], fx[i], fy[i]);
    near += off[i] < 1, far += off[i] > 1e3;
  }
  fprintf(stderr, "# radial float query near the boundary: %d of %d answers differ from the double query's, all "
          "within the band of %d float ulps\n", differ, N, RTF_RAYPASS_RADIAL_FLOAT_ULPS);
  ck_assert_int_gt(near, N / 20);
  ck_assert_int_gt(far, N / 4);
  rtf_model_free(m);
}
END_TEST

int main(void) {
  Suite *s = suite_create("radial");
  TCase *tc = tcase_create("radial");
  tcase_set_timeout(tc, 120);
  tcase_add_test(tc, radial_query_closed_form);
  tcase_add_loop_test(tc, height_interval_layouts, 0, 10);
  tcase_add_loop_test(tc, radial_allocation_failures_are_clean, 0, 2);
  tcase_add_test(tc, radial_float_rounding_rule);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
