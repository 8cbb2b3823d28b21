/* test_raypass.c: the three ray-pass methods against planted shapes (an
 * ellipse, circles of the paper's Petzval values, a non-convex region), pbrt's
 * query semantics, degenerate training sets, the paper's two RTF files, JSON
 * round trips, allocation failures, and the division-free queries against
 * pbrt's own formulas. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <unistd.h>

#include "alloc.h"
#include "boundary.h"
#include "build.h"
#include "raydata.h"
#include "raypass.h"
#include "rng.h"
#include "lens.h"
#include "trace.h"
#include "tcheck.h"

/* ---- synthetic samples ---- */

typedef int (*region_fn)(double r, double px, double py, const void *ctx);

typedef struct samples {
  rtf_raypass_samples s;
  double *r, *px, *py, *heights;
  uint8_t *pass;
  size_t *hi;
} samples;

/* Polar grid of `rings` rings (18 k points on ring k, as the paper samples the
 * pupil) of radius `rad` around (0, cy0 + cy1 r) at each height. */
static void make_samples(samples *d, size_t nh, const double *heights, size_t rings, double rad,
                         double cy0, double cy1, region_fn f, const void *ctx) {
  size_t per = 1;
  for (size_t k = 1; k <= rings; k++) per += 18 * k;
  size_t n = per * nh;
  d->r = malloc(n * sizeof(double));
  d->px = malloc(n * sizeof(double));
  d->py = malloc(n * sizeof(double));
  d->pass = malloc(n);
  d->hi = malloc(n * sizeof(size_t));
  d->heights = malloc(nh * sizeof(double));
  memcpy(d->heights, heights, nh * sizeof(double));
  size_t i = 0;
  for (size_t h = 0; h < nh; h++) {
    double r = heights[h], cy = cy0 + cy1 * r;
    for (size_t k = 0; k <= rings; k++) {
      size_t na = k == 0 ? 1 : 18 * k;
      for (size_t a = 0; a < na; a++) {
        double rho = rad * (double)k / (double)rings, phi = 2 * M_PI * (double)a / (double)na;
        d->r[i] = r;
        d->px[i] = rho * cos(phi);
        d->py[i] = cy + rho * sin(phi);
        d->pass[i] = (uint8_t)f(r, d->px[i], d->py[i], ctx);
        d->hi[i] = h;
        i++;
      }
    }
  }
  d->s = (rtf_raypass_samples){.n = n, .r = d->r, .px = d->px, .py = d->py, .pass = d->pass,
                               .height_index = d->hi, .nheights = nh, .heights = d->heights,
                               .plane_distance = 17};
}

static void free_samples(samples *d) {
  free(d->r), free(d->px), free(d->py), free(d->pass), free(d->hi), free(d->heights);
}

typedef struct circ3 {
  size_t n;
  double R[4], s[4];
} circ3;

static int in_circles(double r, double px, double py, const void *ctx) {
  const circ3 *c = ctx;
  for (size_t i = 0; i < c->n; i++) {
    double dy = py - c->s[i] * r;
    if (!(sqrt(px * px + dy * dy) < c->R[i])) return 0;
  }
  return 1;
}

/* The paper's Petzval circles (Appendix A; the reference file's values). */
static const circ3 petzval = {3, {5.74, 42.67, 9.65}, {0.7154, -1.6999, 0.3048}};

typedef struct ell {
  double rx, ry, cy0, cy1;
} ell;

/* ---- ellipses ---- */

START_TEST(ellipse_recovers_boundary_points) {
  /* 72 points on the boundary of a known ellipse per height: its own minimum
   * enclosing ellipse. */
  const ell e = {3.0, 2.0, 1.0, 0.5};
  double heights[3] = {0, 1, 2};
  size_t n = 3 * 72;
  double r[216], px[216], py[216];
  uint8_t pass[216];
  size_t hi[216];
  for (size_t i = 0; i < n; i++) {
    size_t k = i / 72;
    double phi = 2 * M_PI * (double)(i % 72) / 72;
    r[i] = heights[k], hi[i] = k, pass[i] = 1;
    px[i] = e.rx * cos(phi);
    py[i] = e.cy0 + e.cy1 * r[i] + e.ry * sin(phi);
  }
  rtf_raypass_samples s = {.n = n, .r = r, .px = px, .py = py, .pass = pass, .height_index = hi,
                           .nheights = 3, .heights = heights, .plane_distance = 17};
  rtf_raypass_options o;
  rtf_raypass_options_default(&o);
  o.ellipse_tolerance = 1e-9;
  rtf_raypass *rp;
  rtf_error err;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_ellipse, &s, &o, &rp, &err), RTF_OK);
  json_t *j;
  ck_assert_int_eq(rtf_raypass_to_json(rp, &j, &err), RTF_OK);
  for (size_t k = 0; k < 3; k++) {
    /* Tolerance 1e-9 in the quadratic form: radii to ~1e-9 relative; 1e-6
     * leaves room for the final scaling by the farthest point. */
    ck_assert_double_eq_tol(json_real_value(json_array_get(json_object_get(j, "radiiX"), k)), 3.0, 1e-6);
    ck_assert_double_eq_tol(json_real_value(json_array_get(json_object_get(j, "radiiY"), k)), 2.0, 1e-6);
    ck_assert_double_eq_tol(json_real_value(json_array_get(json_object_get(j, "centersY"), k)),
                            1.0 + 0.5 * heights[k], 1e-6);
    ck_assert(json_real_value(json_array_get(json_object_get(j, "centersX"), k)) == 0.0);
    ck_assert_str_eq(rtf_raypass_height_status(rp, k), "khachiyan");
  }
  json_decref(j);
  rtf_raypass_free(rp);

  /* The default tolerance 0.01: the area is within about 1 % of the minimum. */
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_ellipse, &s, NULL, &rp, &err), RTF_OK);
  ck_assert_int_eq(rtf_raypass_to_json(rp, &j, &err), RTF_OK);
  double ax = json_real_value(json_array_get(json_object_get(j, "radiiX"), 1));
  double ay = json_real_value(json_array_get(json_object_get(j, "radiiY"), 1));
  ck_assert(ax * ay >= 6.0 * (1 - 1e-12));
  ck_assert(ax * ay <= 6.0 * 1.02);
  json_decref(j);
  rtf_raypass_free(rp);
}
END_TEST

START_TEST(ellipse_contains_every_training_point) {
  /* Passing region: a circle intersection (not an ellipse), polar samples. */
  double heights[5] = {0, 2, 4, 6, 8};
  samples d;
  make_samples(&d, 5, heights, 20, 8, 0, 0.6, in_circles, &petzval);
  rtf_raypass *rp;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_ellipse, &d.s, NULL, &rp, NULL), RTF_OK);
  size_t inside = 0, npass = 0;
  for (size_t i = 0; i < d.s.n; i++)
    if (d.pass[i]) {
      npass++;
      inside += rtf_raypass_pass(rp, d.r[i], d.px[i], d.py[i]);
    }
  ck_assert_uint_eq(inside, npass);
  ck_assert_uint_eq(rtf_raypass_fallbacks(rp), 0);
  ck_assert_uint_eq(rtf_raypass_nparams(rp), 25);
  ck_assert_uint_eq(rtf_raypass_size_bytes(rp), 25 * sizeof(double));
  ck_assert_str_eq(rtf_raypass_method_name(rp), "minimalellipse");
  ck_assert(rtf_raypass_max_height(rp) == 8);
  rtf_raypass_free(rp);
  free_samples(&d);
}
END_TEST

START_TEST(ellipse_pbrt_semantics) {
  /* positions 1, 2: below 1 the first ellipse, between them linear, beyond
   * 2 nothing (pbrt returns false; classify says refused). */
  double pos[2] = {1, 2}, rx[2] = {2, 4}, ry[2] = {1, 3}, cx[2] = {0, 0}, cy[2] = {0, 2};
  rtf_raypass *rp;
  ck_assert_int_eq(rtf_raypass_ellipse_new(2, pos, rx, ry, cx, cy, 17, &rp, NULL), RTF_OK);
  ck_assert_int_eq(rtf_raypass_classify(rp, 0.0, 1.99, 0), RTF_RAYPASS_PASS);
  ck_assert_int_eq(rtf_raypass_classify(rp, 0.0, 2.01, 0), RTF_RAYPASS_FAIL);
  /* at 1.5: rx 3, ry 2, cy 1; the boundary itself passes (<= 1) */
  ck_assert_int_eq(rtf_raypass_classify(rp, 1.5, 3.0, 1.0), RTF_RAYPASS_PASS);
  ck_assert_int_eq(rtf_raypass_classify(rp, 1.5, 3.01, 1.0), RTF_RAYPASS_FAIL);
  ck_assert_int_eq(rtf_raypass_classify(rp, 1.5, 0, 2.99), RTF_RAYPASS_PASS);
  ck_assert_int_eq(rtf_raypass_classify(rp, 2.0, 0, 4.99), RTF_RAYPASS_PASS);
  ck_assert_int_eq(rtf_raypass_classify(rp, 2.0001, 0, 2), RTF_RAYPASS_REFUSED);
  ck_assert_int_eq(rtf_raypass_pass(rp, 2.0001, 0, 2), 0);
  ck_assert_int_eq(rtf_raypass_classify(rp, -1, 0, 0), RTF_RAYPASS_REFUSED);
  double box[4];
  ck_assert_int_eq(rtf_raypass_bounds(rp, 1.5, box), 1);
  ck_assert(box[0] == -3 && box[1] == 3 && box[2] == -1 && box[3] == 3);
  ck_assert_int_eq(rtf_raypass_bounds(rp, 3, box), 0);
  /* batch agrees with single queries */
  double qr[3] = {0, 1.5, 5}, qx[3] = {1.99, 3.01, 0}, qy[3] = {0, 1, 0};
  uint8_t out[3];
  rtf_raypass_classify_batch(rp, 3, qr, qx, qy, out);
  ck_assert(out[0] == RTF_RAYPASS_PASS && out[1] == RTF_RAYPASS_FAIL && out[2] == RTF_RAYPASS_REFUSED);
  rtf_raypass_free(rp);
  rtf_error e;
  pos[1] = 0.5;
  ck_assert_int_eq(rtf_raypass_ellipse_new(2, pos, rx, ry, cx, cy, 17, &rp, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "increase"));
}
END_TEST

START_TEST(ellipse_batch_equals_single) {
  /* The batched query finds its interval through a bucket index, the single
   * one by bisection: on uneven and even positions, at the positions
   * themselves, between them, below the first, beyond the last, at the
   * boundary and with NAN, both answer the same for every query (bit-exact
   * arithmetic, so no tolerance). */
  enum { NP = 7, NQ = 4000 };
  /* uneven and even positions, and a pair 1e-5 apart (several positions in
   * one bucket) */
  double pos[3][NP] = {{0.5, 0.6, 1.7, 1.71, 3.0, 5.5, 5.6}, {0, 1, 2, 3, 4, 5, 6},
                       {0, 1e-5, 2, 3, 4, 5, 6}};
  double rx[NP], ry[NP], cx[NP], cy[NP];
  rtf_rng g;
  rtf_rng_seed(&g, 11, 0);
  for (int k = 0; k < NP; k++) {
    rx[k] = 0.5 + rtf_rng_uniform(&g);
    ry[k] = k == 3 ? 0 : 0.5 + rtf_rng_uniform(&g); /* one empty height */
    cx[k] = 0;
    cy[k] = 2 * rtf_rng_uniform(&g);
  }
  static double qr[NQ], qx[NQ], qy[NQ];
  uint8_t out[NQ];
  for (int v = 0; v < 3; v++) {
    rtf_raypass *rp;
    ck_assert_int_eq(rtf_raypass_ellipse_new(NP, pos[v], rx, ry, cx, cy, 17, &rp, NULL), RTF_OK);
    int npass = 0, nfail = 0, nref = 0;
    for (int i = 0; i < NQ; i++) {
      /* at the positions, one ulp either side of them, then anywhere */
      const double p = pos[v][i % NP];
      qr[i] = i < 2 * NP   ? p
              : i < 4 * NP ? nextafter(p, i < 3 * NP ? -INFINITY : INFINITY)
                           : 6.5 * rtf_rng_uniform(&g);
      qx[i] = 2 * (rtf_rng_uniform(&g) - 0.5);
      qy[i] = 3 * rtf_rng_uniform(&g) - 0.5;
    }
    qx[NQ - 1] = NAN;
    rtf_raypass_classify_batch(rp, NQ, qr, qx, qy, out);
    for (int i = 0; i < NQ; i++) {
      int one = rtf_raypass_classify(rp, qr[i], qx[i], qy[i]);
      ck_assert_msg(out[i] == one, "query %d (r %g): batch %d, single %d", i, qr[i], out[i], one);
      npass += one == RTF_RAYPASS_PASS, nfail += one == RTF_RAYPASS_FAIL,
          nref += one == RTF_RAYPASS_REFUSED;
    }
    /* every kind of answer occurs, or the test proves little */
    ck_assert(npass > 100 && nfail > 100 && nref > 100);
    rtf_raypass_free(rp);
  }
}
END_TEST

START_TEST(ellipse_degenerate_heights) {
  /* height 0: one passing point; height 1: collinear passing points; height
   * 2: none pass. */
  double heights[3] = {0, 1, 2};
  double r[9] = {0, 0, 0, 1, 1, 1, 2, 2, 2};
  double px[9] = {0, 5, -5, -1, 0, 1, 0, 1, 2};
  double py[9] = {0.5, 5, 5, 3, 3, 3, 0, 0, 0};
  uint8_t pass[9] = {1, 0, 0, 1, 1, 1, 0, 0, 0};
  size_t hi[9] = {0, 0, 0, 1, 1, 1, 2, 2, 2};
  rtf_raypass_samples s = {.n = 9, .r = r, .px = px, .py = py, .pass = pass, .height_index = hi,
                           .nheights = 3, .heights = heights, .plane_distance = 17};
  rtf_raypass *rp;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_ellipse, &s, NULL, &rp, NULL), RTF_OK);
  ck_assert_str_eq(rtf_raypass_height_status(rp, 0), "degenerate");
  ck_assert_str_eq(rtf_raypass_height_status(rp, 1), "degenerate");
  ck_assert_str_eq(rtf_raypass_height_status(rp, 2), "empty");
  ck_assert_ptr_null(rtf_raypass_height_status(rp, 3));
  ck_assert_uint_eq(rtf_raypass_fallbacks(rp), 3);
  /* the single point passes, 1 um away does not */
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 0, 0.5), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 0, 0.501), 0);
  /* the segment passes along its length, not off it */
  ck_assert_int_eq(rtf_raypass_pass(rp, 1, 0.7, 3), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 1, 1.0, 3), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 1, 0.5, 3.01), 0);
  /* nothing at the empty height */
  ck_assert_int_eq(rtf_raypass_pass(rp, 2, 0, 0), 0);
  ck_assert_int_eq(rtf_raypass_pass(rp, 2, 0, 3), 0);
  /* the fallback is recorded in the JSON */
  json_t *j;
  ck_assert_int_eq(rtf_raypass_to_json(rp, &j, NULL), RTF_OK);
  ck_assert_str_eq(json_string_value(json_array_get(json_object_get(j, "fitStatus"), 2)), "empty");
  rtf_raypass *back;
  ck_assert_int_eq(rtf_raypass_from_json(j, &back, NULL), RTF_OK);
  ck_assert_uint_eq(rtf_raypass_fallbacks(back), 3);
  json_decref(j);
  rtf_raypass_free(back);
  rtf_raypass_free(rp);
}
END_TEST

/* ---- circles ---- */

START_TEST(circles_recover_planted) {
  double heights[21];
  for (int k = 0; k <= 20; k++) heights[k] = k;
  samples d;
  /* 40 rings over a radius of 16 mm: 0.4 mm between rings */
  make_samples(&d, 21, heights, 40, 16, 0, 0.5, in_circles, &petzval);
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_circles, &d.s, NULL, &rp, &e), RTF_OK);
  ck_assert_uint_eq(rtf_raypass_circles_count(rp), 3);
  ck_assert_str_eq(rtf_raypass_circles_polish(rp), "converged");
  for (size_t i = 0; i < 3; i++) {
    double R, s;
    ck_assert_int_eq(rtf_raypass_circles_get(rp, i, &R, &s), RTF_OK);
    size_t j = 0;
    while (j < 3 && fabs(petzval.R[j] - R) > 0.5) j++;
    ck_assert_uint_lt(j, 3);
    /* An edge is known only between the last passing and the first failing
     * sample, 0.4 mm apart across rings: the stop, which binds everywhere,
     * to 0.05 mm in R and 0.005 in s (0.1 mm over r = 20 mm); the 9.65 mm
     * circle binds a shorter arc: 0.15 and 0.015. The 42.67 mm circle
     * shows only as the top edge R + s r at r >= 13 mm, which fixes that
     * sum, not R and s apart (they trade as dR = -r ds): 0.8 and 0.05. */
    double tr = j == 0 ? 0.05 : j == 2 ? 0.15 : 0.8, ts = j == 0 ? 0.005 : j == 2 ? 0.015 : 0.05;
    ck_assert_double_eq_tol(R, petzval.R[j], tr);
    ck_assert_double_eq_tol(s, petzval.s[j], ts);
  }
  size_t wrong = 0;
  for (size_t i = 0; i < d.s.n; i++)
    wrong += (size_t)rtf_raypass_pass(rp, d.r[i], d.px[i], d.py[i]) != d.pass[i];
  /* only samples within a fraction of the spacing of an edge can be wrong */
  ck_assert(wrong < d.s.n / 200);
  /* the top edge at r = 20 from the big circle, where it binds */
  double R1, s1;
  for (size_t i = 0; i < 3; i++) {
    rtf_raypass_circles_get(rp, i, &R1, &s1);
    if (R1 > 30) ck_assert_double_eq_tol(R1 + 20 * s1, 42.67 - 20 * 1.6999, 0.1);
  }
  /* the stop is the circle that bounds the on-axis beam: 5.74 mm */
  double Rs;
  rtf_raypass_circles_get(rp, rtf_raypass_circles_stop_index(rp), &Rs, NULL);
  ck_assert_double_eq_tol(Rs, 5.74, 0.05);
  rtf_raypass_free(rp);
  free_samples(&d);
}
END_TEST

START_TEST(circles_beyond_the_default_sensitivities) {
  /* The Petzval circles with the heights shrunk 100 times and the
   * sensitivities grown as much: the same regions on the ray-pass plane at
   * heights 0..0.2 mm, as an input plane close to the film (the inverse
   * telephoto) gives them, with s up to -170, far outside the default
   * search range [-4, 4]. The fit must find the same circles. */
  circ3 c = petzval;
  for (size_t i = 0; i < c.n; i++) c.s[i] *= 100;
  double heights[21];
  for (int k = 0; k <= 20; k++) heights[k] = 0.01 * k;
  samples d;
  make_samples(&d, 21, heights, 40, 16, 0, 50, in_circles, &c);
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_circles, &d.s, NULL, &rp, &e), RTF_OK);
  ck_assert_uint_eq(rtf_raypass_circles_count(rp), 3);
  for (size_t i = 0; i < 3; i++) {
    double R, sv;
    ck_assert_int_eq(rtf_raypass_circles_get(rp, i, &R, &sv), RTF_OK);
    size_t j = 0;
    while (j < 3 && fabs(petzval.R[j] - R) > 0.5) j++;
    ck_assert_uint_lt(j, 3);
    /* the tolerances of circles_recover_planted, s scaled by 100 */
    double tr = j == 0 ? 0.05 : j == 2 ? 0.15 : 0.8, ts = j == 0 ? 0.5 : j == 2 ? 1.5 : 5;
    ck_assert_double_eq_tol(R, petzval.R[j], tr);
    ck_assert_double_eq_tol(sv, c.s[j], ts);
  }
  size_t wrong = 0;
  for (size_t i = 0; i < d.s.n; i++)
    wrong += (size_t)rtf_raypass_pass(rp, d.r[i], d.px[i], d.py[i]) != d.pass[i];
  /* only samples within a fraction of the spacing of an edge can be wrong */
  ck_assert(wrong < d.s.n / 200);
  rtf_raypass_free(rp);
  free_samples(&d);
}
END_TEST

START_TEST(circles_reference_file_and_stop) {
  json_error_t je;
  json_t *root = json_load_file(
      tcheck_reference("rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json"), 0, &je);
  ck_assert_ptr_nonnull(root);
  json_t *obj = json_object_get(json_array_get(json_object_get(root, "polynomials"), 0), "passnopass");
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_from_json(obj, &rp, &e), RTF_OK);
  ck_assert_str_eq(rtf_raypass_method_name(rp), "circles");
  ck_assert_uint_eq(rtf_raypass_circles_count(rp), 3);
  ck_assert(rtf_raypass_plane_distance(rp) == 17);
  double R, s;
  rtf_raypass_circles_get(rp, 1, &R, &s);
  ck_assert(R == 42.67 && s == -1.6999);
  /* on axis only the 5.74 mm circle matters */
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 0, 5.7), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 0, 5.75), 0);
  /* at r = 20 the big circle's top edge is -34.0 + 42.67 = 8.672 */
  ck_assert_int_eq(rtf_raypass_pass(rp, 20, 0, 8.6), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 20, 0, 8.7), 0);
  ck_assert(isinf(rtf_raypass_max_height(rp)));
  double box[4];
  ck_assert_int_eq(rtf_raypass_bounds(rp, 20, box), 1);
  ck_assert_double_eq_tol(box[3], -20 * 1.6999 + 42.67, 1e-12);
  ck_assert_double_eq_tol(box[2], 20 * 0.7154 - 5.74, 1e-12);
  /* the stop is the 5.74 mm circle; halving it halves only that radius */
  ck_assert_uint_eq(rtf_raypass_circles_stop_index(rp), 0);
  ck_assert_int_eq(rtf_raypass_circles_scale_stop(rp, 0.5, &e), RTF_OK);
  rtf_raypass_circles_get(rp, 0, &R, &s);
  ck_assert(R == 2.87 && s == 0.7154);
  rtf_raypass_circles_get(rp, 2, &R, NULL);
  ck_assert(R == 9.65);
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 0, 2.8), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 0, 2.9), 0);
  ck_assert_int_eq(rtf_raypass_circles_scale_stop(rp, -1, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_raypass_circles_scale(rp, 3, 2, &e), RTF_EINVAL);
  rtf_raypass_free(rp);
  json_decref(root);
}
END_TEST

START_TEST(circles_refuse_and_fall_back) {
  double heights[3] = {0, 5, 10};
  samples d;
  make_samples(&d, 3, heights, 12, 12, 0, 0.5, in_circles, &petzval);
  rtf_raypass *rp;
  rtf_error e;
  /* a Zemax dump has no positions for failed rays */
  d.s.fail_has_no_position = 1;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_circles, &d.s, NULL, &rp, &e), RTF_EUNSUPPORTED);
  ck_assert_ptr_nonnull(strstr(e.msg, "no position"));
  d.s.fail_has_no_position = 0;
  /* Ceres allowed no iteration: the polish cannot converge; the model is
   * still valid, and says so */
  rtf_raypass_options o;
  rtf_raypass_options_default(&o);
  o.circles_polish_iterations = 0;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_circles, &d.s, &o, &rp, &e), RTF_OK);
  const char *pol = rtf_raypass_circles_polish(rp);
  ck_assert(strcmp(pol, "unconverged") == 0 || strcmp(pol, "failed") == 0);
  json_t *j;
  ck_assert_int_eq(rtf_raypass_to_json(rp, &j, &e), RTF_OK);
  ck_assert_str_eq(json_string_value(json_object_get(j, "polish")), pol);
  json_decref(j);
  rtf_raypass_free(rp);
  /* all samples pass: one circle, the smallest enclosing one */
  for (size_t i = 0; i < d.s.n; i++) d.pass[i] = 1;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_circles, &d.s, NULL, &rp, &e), RTF_OK);
  ck_assert_uint_eq(rtf_raypass_circles_count(rp), 1);
  for (size_t i = 0; i < d.s.n; i++) ck_assert(rtf_raypass_pass(rp, d.r[i], d.px[i], d.py[i]));
  rtf_raypass_free(rp);
  /* none pass */
  for (size_t i = 0; i < d.s.n; i++) d.pass[i] = 0;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_circles, &d.s, NULL, &rp, &e), RTF_EINVAL);
  free_samples(&d);
  double R0 = 0, s0 = 0;
  ck_assert_int_eq(rtf_raypass_circles_new(1, &R0, &s0, 17, &rp, &e), RTF_EINVAL);
}
END_TEST


/* ---- nearest-neighbour mask ---- */

/* Non-convex: a disc of radius 6 minus a disc of radius 3 centred at the top
 * edge, both moving with r: a crescent that ellipses cannot follow. */
static int crescent(double r, double px, double py, const void *ctx) {
  (void)ctx;
  double cy = 0.5 * r;
  double a = px * px + (py - cy) * (py - cy), b = px * px + (py - cy - 6) * (py - cy - 6);
  return a < 36 && b > 9;
}

START_TEST(mask_exact_on_training_points_and_refuses) {
  double heights[4] = {0, 1, 2, 3};
  samples d;
  make_samples(&d, 4, heights, 20, 8, 0, 0.5, crescent, NULL);
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_nnmask, &d.s, NULL, &rp, &e), RTF_OK);
  /* the training points a ring gap (0.4 mm) from either edge: right (the
   * edge itself is known only between samples) */
  for (size_t i = 0; i < d.s.n; i++) {
    double a = hypot(d.px[i], d.py[i] - 0.5 * d.r[i]), b = hypot(d.px[i], d.py[i] - 0.5 * d.r[i] - 6);
    if (fabs(a - 6) < 0.4 || fabs(b - 3) < 0.4) continue;
    ck_assert_int_eq(rtf_raypass_classify(rp, d.r[i], d.px[i], d.py[i]), d.pass[i]);
  }
  /* outside the sampled heights and far from every sample: refused */
  ck_assert_int_eq(rtf_raypass_classify(rp, 3.01, 0, 1.5), RTF_RAYPASS_REFUSED);
  ck_assert_int_eq(rtf_raypass_classify(rp, 1.5, 30, 0), RTF_RAYPASS_REFUSED);
  ck_assert_int_eq(rtf_raypass_pass(rp, 1.5, 30, 0), 0);
  ck_assert(rtf_raypass_max_height(rp) == 3);
  /* the mask follows the crescent between heights; the ellipse cannot */
  rtf_raypass *el;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_ellipse, &d.s, NULL, &el, &e), RTF_OK);
  size_t wm = 0, we = 0, nq = 0;
  for (double r = 0.5; r < 3; r += 1)
    for (double x = -5.8; x <= 5.8; x += 0.3)
      for (double y = -6; y <= 7.5; y += 0.3) {
        /* away from the edges (0.5 mm, more than a ring gap of 0.4 mm) */
        double a = hypot(x, y - 0.5 * r), b = hypot(x, y - 0.5 * r - 6);
        if (fabs(a - 6) < 0.5 || fabs(b - 3) < 0.5) continue;
        int truth = crescent(r, x, y, NULL);
        wm += rtf_raypass_pass(rp, r, x, y) != truth;
        we += rtf_raypass_pass(el, r, x, y) != truth;
        nq++;
      }
  /* Midway between heights, away from edges, the mask is exact; the
   * ellipse covers the bite (about 12 of the 157 mm^2 queried). */
  ck_assert_uint_eq(wm, 0);
  ck_assert(we * 20 > nq);
  /* the batched search answers as single queries do, refusals included */
  {
    enum { NQ = 600 };
    double qr[NQ], qx[NQ], qy[NQ];
    uint8_t out[NQ];
    for (int i = 0; i < NQ; i++) {
      qr[i] = -0.2 + 3.5 * i / NQ; /* below, inside and beyond the heights */
      qx[i] = -9 + 18.0 * ((i * 37) % NQ) / NQ;
      qy[i] = -8 + 17.0 * ((i * 91) % NQ) / NQ;
    }
    qy[5] = NAN;
    rtf_raypass_classify_batch(rp, NQ, qr, qx, qy, out);
    for (int i = 0; i < NQ; i++) ck_assert_int_eq(out[i], rtf_raypass_classify(rp, qr[i], qx[i], qy[i]));
  }
  rtf_raypass_free(el);
  /* size: a grid within 64 KB (tests/test_nnmask.c) */
  ck_assert_uint_le(rtf_raypass_size_bytes(rp), 65536);
  rtf_raypass_free(rp);
  free_samples(&d);
}
END_TEST

START_TEST(mask_one_class_and_empty) {
  double heights[3] = {0, 1, 2};
  samples d;
  make_samples(&d, 3, heights, 20, 8, 0, 0.5, crescent, NULL);
  for (size_t i = 0; i < d.s.n; i++)
    if (!d.pass[i]) d.px[i] = d.py[i] = NAN;
  d.s.fail_has_no_position = 1;
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_nnmask, &d.s, NULL, &rp, &e), RTF_OK);
  /* passing samples a ring gap (0.4 mm) from either edge pass */
  for (size_t i = 0; i < d.s.n; i++) {
    double a = hypot(d.px[i], d.py[i] - 0.5 * d.r[i]), b = hypot(d.px[i], d.py[i] - 0.5 * d.r[i] - 6);
    if (d.pass[i] && fabs(a - 6) >= 0.4 && fabs(b - 3) >= 0.4)
      ck_assert_int_eq(rtf_raypass_classify(rp, d.r[i], d.px[i], d.py[i]), 1);
  }
  /* far from all passing samples: fails (one-class never refuses a point) */
  ck_assert_int_eq(rtf_raypass_classify(rp, 1, 30, 0), RTF_RAYPASS_FAIL);
  ck_assert_int_eq(rtf_raypass_classify(rp, 1, 0, 0.5 + 5), RTF_RAYPASS_FAIL); /* in the bite */
  ck_assert_int_eq(rtf_raypass_classify(rp, 1, 0, 0.5 - 4), RTF_RAYPASS_PASS);
  ck_assert_int_eq(rtf_raypass_classify(rp, 2.5, 0, 0), RTF_RAYPASS_REFUSED);
  json_t *j;
  ck_assert_int_eq(rtf_raypass_to_json(rp, &j, &e), RTF_OK);
  ck_assert(json_is_true(json_object_get(j, "oneClass")));
  ck_assert_ptr_null(json_object_get(j, "labels"));
  json_decref(j);
  rtf_raypass_free(rp);
  /* an empty mask: nothing passes anywhere */
  for (size_t i = 0; i < d.s.n; i++) d.pass[i] = 0;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_nnmask, &d.s, NULL, &rp, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "empty mask"));
  free_samples(&d);
}
END_TEST

/* ---- against the exact lens ---- */

/* Rays from (0, r, -5) (input plane 5 mm behind the lens, as in the paper's
 * Petzval file) toward a polar grid on the ray-pass plane 17 mm further,
 * over a disc 1.6 times the size of the passing region found by a coarse
 * trace: labels from the exact tracer. */
static void exact_samples(const rtf_tracer *tr, double a_last, size_t nh, const double *heights,
                          samples *d) {
  const size_t rings = 16;
  size_t per = 1;
  for (size_t k = 1; k <= rings; k++) per += 18 * k;
  size_t n = per * nh;
  d->r = malloc(n * sizeof(double));
  d->px = malloc(n * sizeof(double));
  d->py = malloc(n * sizeof(double));
  d->pass = malloc(n);
  d->hi = malloc(n * sizeof(size_t));
  d->heights = malloc(nh * sizeof(double));
  memcpy(d->heights, heights, nh * sizeof(double));
  size_t i = 0;
  for (size_t h = 0; h < nh; h++) {
    double r = heights[h], x1 = 0, y0 = INFINITY, y1 = -INFINITY, disc = 1.15 * a_last;
    for (int a = 0; a < 80; a++)
      for (int b = 0; b < 80; b++) {
        double x = disc * (2 * (a + 0.5) / 80 - 1), y = disc * (2 * (b + 0.5) / 80 - 1);
        double v[3] = {x, y - r, 5}, len = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        rtf_ray in = {{0, r, -5}, {v[0] / len, v[1] / len, v[2] / len}}, out;
        if (rtf_tracer_trace(tr, &in, &out, NULL) != RTF_RAY_PASS) continue;
        double rr, px, py;
        rtf_raypass_project(17, &in, &rr, &px, &py);
        x1 = fmax(x1, fabs(px)), y0 = fmin(y0, py), y1 = fmax(y1, py);
      }
    ck_assert(y1 > y0);
    double cy = 0.5 * (y0 + y1), rad = 1.6 * fmax(x1, 0.5 * (y1 - y0));
    for (size_t k = 0; k <= rings; k++) {
      size_t na = k ? 18 * k : 1;
      for (size_t a = 0; a < na; a++) {
        double rho = rad * (double)k / (double)rings, phi = 2 * M_PI * (double)a / (double)na;
        double v[3] = {rho * cos(phi), cy + rho * sin(phi) - r, 17};
        double len = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
        rtf_ray in = {{0, r, -5}, {v[0] / len, v[1] / len, v[2] / len}}, out;
        double rr;
        rtf_raypass_project(17, &in, &rr, &d->px[i], &d->py[i]);
        d->r[i] = r;
        d->pass[i] = rtf_tracer_trace(tr, &in, &out, NULL) == RTF_RAY_PASS;
        d->hi[i] = h;
        i++;
      }
    }
  }
  d->s = (rtf_raypass_samples){.n = n, .r = d->r, .px = d->px, .py = d->py, .pass = d->pass,
                               .height_index = d->hi, .nheights = nh, .heights = d->heights,
                               .plane_distance = 17};
}

START_TEST(petzval_held_out_heights) {
  rtf_lens *lens;
  rtf_tracer *tr;
  rtf_error e;
  ck_assert_msg(rtf_lens_load("petzval", &lens, &e) == RTF_OK, "%s", e.msg);
  rtf_output front = {.kind = RTF_OUTPUT_FRONT};
  ck_assert_int_eq(rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, &front, &tr, &e), RTF_OK);
  double a_last = lens->surf[lens->nsurf - 1].semi_aperture;
  double ht[9], hv[8];
  for (int k = 0; k < 9; k++) ht[k] = 2.0 * k;
  for (int k = 0; k < 8; k++) hv[k] = 2.0 * k + 1;
  samples train, test;
  exact_samples(tr, a_last, 9, ht, &train);
  exact_samples(tr, a_last, 8, hv, &test);
  const rtf_raypass_method *m[3] = {&rtf_raypass_ellipse, &rtf_raypass_circles, &rtf_raypass_nnmask};
  double rate[3];
  for (int k = 0; k < 3; k++) {
    rtf_raypass *rp;
    ck_assert_msg(rtf_raypass_fit(m[k], &train.s, NULL, &rp, &e) == RTF_OK, "%s", e.msg);
    size_t wrong = 0;
    for (size_t i = 0; i < test.s.n; i++)
      wrong += (size_t)rtf_raypass_pass(rp, test.r[i], test.px[i], test.py[i]) != test.pass[i];
    rate[k] = (double)wrong / (double)test.s.n;
    fprintf(stderr, "# petzval held-out misclassification %s %.4f\n", rtf_raypass_method_name(rp),
            rate[k]);
    rtf_raypass_free(rp);
  }
  /* Errors sit along the edges, within a ring gap (1/16 of the disc) of an
   * edge that moves between heights 2 mm apart. Measured here: 1.1 %,
   * 0.18 % and 0.51 %; the bounds are about twice that, so a regression
   * of any method shows. The paper's Fig. 14 claim, circles beat ellipses on
   * the Petzval lens, is asserted as measured. */
  ck_assert(rate[0] < 0.025);
  ck_assert(rate[1] < 0.004);
  ck_assert(rate[2] < 0.012);
  ck_assert(rate[1] < rate[0]);
  free_samples(&train);
  free_samples(&test);
  rtf_tracer_free(tr);
  rtf_lens_free(lens);
}
END_TEST

/* ---- JSON, geometry, input checks ---- */

static void roundtrip(const rtf_raypass *rp, const double *qr, const double *qx, const double *qy,
                      size_t nq) {
  json_t *j;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_to_json(rp, &j, &e), RTF_OK);
  char *text = json_dumps(j, JSON_REAL_PRECISION(17) | JSON_COMPACT);
  json_t *k = json_loads(text, 0, NULL);
  ck_assert_ptr_nonnull(k);
  rtf_raypass *back;
  ck_assert_int_eq(rtf_raypass_from_json(k, &back, &e), RTF_OK);
  ck_assert_str_eq(rtf_raypass_method_name(back), rtf_raypass_method_name(rp));
  /* bit-identical parameters: the re-serialised text is the same */
  json_t *j2;
  ck_assert_int_eq(rtf_raypass_to_json(back, &j2, &e), RTF_OK);
  char *text2 = json_dumps(j2, JSON_REAL_PRECISION(17) | JSON_COMPACT);
  ck_assert_str_eq(text, text2);
  ck_assert(json_equal(j, j2));
  for (size_t i = 0; i < nq; i++)
    ck_assert_int_eq(rtf_raypass_classify(rp, qr[i], qx[i], qy[i]),
                     rtf_raypass_classify(back, qr[i], qx[i], qy[i]));
  free(text), free(text2);
  json_decref(j), json_decref(j2), json_decref(k);
  rtf_raypass_free(back);
}

START_TEST(json_round_trips) {
  double heights[3] = {0, 1.5, 3};
  samples d;
  make_samples(&d, 3, heights, 10, 8, 0, 0.5, in_circles, &petzval);
  const rtf_raypass_method *m[3] = {&rtf_raypass_ellipse, &rtf_raypass_circles, &rtf_raypass_nnmask};
  for (int i = 0; i < 3; i++) {
    rtf_raypass *rp;
    ck_assert_int_eq(rtf_raypass_fit(m[i], &d.s, NULL, &rp, NULL), RTF_OK);
    roundtrip(rp, d.r, d.px, d.py, d.s.n);
    rtf_raypass_free(rp);
  }
  free_samples(&d);
}
END_TEST

START_TEST(dgauss_reference_ellipses) {
  json_t *root = json_load_file(tcheck_reference("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"),
                                0, NULL);
  ck_assert_ptr_nonnull(root);
  json_t *obj = json_object_get(json_array_get(json_object_get(root, "polynomials"), 0), "raypass");
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_from_json(obj, &rp, &e), RTF_OK);
  ck_assert_uint_eq(rtf_raypass_nparams(rp), 5 * 51);
  ck_assert(rtf_raypass_max_height(rp) == 22);
  /* on axis: radius 6.017 x 6.008 around (0.0087, 0.0050) */
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 0, 0), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 0, 6.0), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 0, 6.02), 0);
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 6.02, 0), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 0, 6.03, 0), 0);
  /* at the last height the ellipse sits at y = 18.27, ry = 2.33 */
  ck_assert_int_eq(rtf_raypass_pass(rp, 22, 0, 18.27), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 22, 0, 15.9), 0);
  ck_assert_int_eq(rtf_raypass_classify(rp, 22.01, 0, 18.27), RTF_RAYPASS_REFUSED);
  /* the paper's file round-trips exactly too */
  double qr[4] = {0, 3.3, 10.01, 21.9}, qx[4] = {1, -2, 3, 0.5}, qy[4] = {0, 2, 7, 18};
  roundtrip(rp, qr, qx, qy, 4);
  json_t *back;
  ck_assert_int_eq(rtf_raypass_to_json(rp, &back, &e), RTF_OK);
  const char *keys[5] = {"positions", "radiiX", "radiiY", "centersX", "centersY"};
  for (int k = 0; k < 5; k++)
    for (size_t i = 0; i < 51; i++)
      ck_assert(json_number_value(json_array_get(json_object_get(back, keys[k]), i)) ==
                json_number_value(json_array_get(json_object_get(obj, keys[k]), i)));
  ck_assert_ptr_null(json_object_get(back, "fitStatus"));
  json_decref(back);
  rtf_raypass_free(rp);
  json_decref(root);
}
END_TEST

START_TEST(bad_json_is_rejected) {
  const char *bad[] = {
      "{\"method\":\"minimalellipse\",\"positions\":[0,1],\"radiiX\":[1],\"radiiY\":[1,1],"
      "\"centersX\":[0,0],\"centersY\":[0,0],\"intersectPlaneDistance\":17}",
      "{\"method\":\"circles\",\"radii\":[1,\"x\"],\"sensitivities\":[0,0],\"intersectPlaneDistance\":17}",
      "{\"method\":\"circles\",\"radii\":[1],\"sensitivities\":[0]}",
      "{\"method\":\"circles\",\"radii\":[-1],\"sensitivities\":[0],\"intersectPlaneDistance\":17}",
      "{\"method\":\"nnmask\",\"positions\":[0],\"counts\":[2],\"px\":[0],\"py\":[0],\"labels\":[1],"
      "\"intersectPlaneDistance\":17}",
      "{\"radii\":[1],\"sensitivities\":[0],\"intersectPlaneDistance\":17}",
  };
  int want[] = {RTF_EPARSE, RTF_EPARSE, RTF_EPARSE, RTF_EPARSE, RTF_EPARSE, RTF_EPARSE};
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    json_t *j = json_loads(bad[i], 0, NULL);
    ck_assert_ptr_nonnull(j);
    rtf_raypass *rp = NULL;
    rtf_error e;
    ck_assert_int_eq(rtf_raypass_from_json(j, &rp, &e), want[i]);
    ck_assert(strlen(e.msg) > 0);
    json_decref(j);
  }
  json_t *j = json_loads("{\"method\":\"spline\",\"intersectPlaneDistance\":17}", 0, NULL);
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_from_json(j, &rp, &e), RTF_EUNSUPPORTED);
  ck_assert_ptr_nonnull(strstr(e.msg, "spline"));
  json_decref(j);
}
END_TEST

START_TEST(project_rotates_to_plus_y) {
  /* origin (3, 4) -> r = 5; a ray heading straight along z stays at px = 0,
   * py = 5; a ray tilted toward +x in the original frame turns with it. */
  rtf_ray ray = {{3, 4, -2}, {0, 0, 1}};
  double r, px, py;
  ck_assert(rtf_raypass_project(17, &ray, &r, &px, &py));
  ck_assert_double_eq_tol(r, 5, 1e-15);
  ck_assert_double_eq_tol(px, 0, 1e-15);
  ck_assert_double_eq_tol(py, 5, 1e-15);
  /* direction along the origin's radius: moves outward in py only */
  double c = 0.6, s = 0.8, t = 0.1;
  ray.d[0] = t * c, ray.d[1] = t * s, ray.d[2] = sqrt(1 - t * t);
  ck_assert(rtf_raypass_project(17, &ray, &r, &px, &py));
  ck_assert_double_eq_tol(px, 0, 1e-14);
  ck_assert_double_eq_tol(py, 5 + 17 * t / sqrt(1 - t * t), 1e-13);
  /* direction perpendicular (counter-clockwise): -x after the rotation */
  ray.d[0] = -t * s, ray.d[1] = t * c;
  ck_assert(rtf_raypass_project(17, &ray, &r, &px, &py));
  ck_assert_double_eq_tol(py, 5, 1e-14);
  ck_assert_double_eq_tol(px, -17 * t / sqrt(1 - t * t), 1e-13);
  ray.d[2] = -0.1;
  ck_assert(!rtf_raypass_project(17, &ray, &r, &px, &py));
}
END_TEST

START_TEST(bad_samples_are_rejected) {
  double heights[2] = {1, 0};
  double r[2] = {1, 0}, px[2] = {0, 0}, py[2] = {0, 0};
  uint8_t pass[2] = {1, 1};
  size_t hi[2] = {0, 1};
  rtf_raypass_samples s = {.n = 2, .r = r, .px = px, .py = py, .pass = pass, .height_index = hi,
                           .nheights = 2, .heights = heights, .plane_distance = 17};
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_ellipse, &s, NULL, &rp, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "increasing"));
  heights[0] = 0, heights[1] = 1;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_ellipse, &s, NULL, &rp, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "differs"));
  r[0] = 0, r[1] = 1;
  px[1] = NAN;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_nnmask, &s, NULL, &rp, &e), RTF_EINVAL);
  px[1] = 0;
  s.plane_distance = 0;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_circles, &s, NULL, &rp, &e), RTF_EINVAL);
  s.plane_distance = 17;
  s.n = 0;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_ellipse, &s, NULL, &rp, &e), RTF_EINVAL);
}
END_TEST

START_TEST(allocation_failures_are_clean) {
  double heights[2] = {0, 2};
  samples d;
  make_samples(&d, 2, heights, 4, 8, 0, 0.5, in_circles, &petzval);
  const rtf_raypass_method *m[3] = {&rtf_raypass_ellipse, &rtf_raypass_circles, &rtf_raypass_nnmask};
  for (int k = 0; k < 3; k++) {
    int ok = 0;
    for (long n = 0; n < 4000 && !ok; n++) {
      rtf_raypass *rp = NULL;
      rtf_error e;
      rtf_alloc_fail_after(n);
      int st = rtf_raypass_fit(m[k], &d.s, NULL, &rp, &e);
      json_t *j = NULL;
      if (st == RTF_OK) st = rtf_raypass_to_json(rp, &j, &e);
      rtf_alloc_fail_after(-1);
      if (st == RTF_OK) ok = 1;
      else if (st != RTF_ENOMEM) ck_abort_msg("method %d n %ld: %s", k, n, e.msg);
      json_decref(j);
      rtf_raypass_free(rp);
    }
    ck_assert_msg(ok, "method %d never succeeded", k);
  }
  free_samples(&d);
}
END_TEST

/* ---- radial, boundary points, auto ---- */

/* Boundary of the Petzval circles' intersection at height r about the
 * midpoint of its chord on px = 0, along m pseudo-angle directions (the
 * radial function's own grid), in closed form: the nearest exit of the ray
 * from the centre through each circle. Returns the centre. */
static double circles_boundary(const circ3 *c, double r, size_t m, double *bx, double *by) {
  double lo = -INFINITY, hi = INFINITY;
  for (size_t i = 0; i < c->n; i++) {
    lo = fmax(lo, c->s[i] * r - c->R[i]);
    hi = fmin(hi, c->s[i] * r + c->R[i]);
  }
  double cy = 0.5 * (lo + hi);
  for (size_t j = 0; j < m; j++) {
    double a = -1 + 2 * (double)j / (double)(m - 1), ux = 1 - fabs(a), uy = a, l = hypot(ux, uy);
    ux /= l, uy /= l;
    double t = INFINITY;
    for (size_t i = 0; i < c->n; i++) {
      double dy = cy - c->s[i] * r, b = uy * dy, q = dy * dy - c->R[i] * c->R[i];
      t = fmin(t, -b + sqrt(b * b - q));
    }
    bx[j] = t * ux;
    by[j] = cy + t * uy;
  }
  return cy;
}

/* Misclassified fraction of nq random queries over heights [0, rmax] in a
 * disc of radius 12 about (0, 0.5 r), against in_circles. */
static double circles_misclassified(const rtf_raypass *rp, const circ3 *c, double rmax, size_t nq) {
  rtf_rng g;
  rtf_rng_seed(&g, 7, 0);
  size_t wrong = 0;
  for (size_t i = 0; i < nq; i++) {
    double r = rmax * rtf_rng_uniform(&g), rho = 12 * sqrt(rtf_rng_uniform(&g)), t = 2 * M_PI * rtf_rng_uniform(&g);
    double px = rho * cos(t), py = 0.5 * r + rho * sin(t);
    wrong += rtf_raypass_pass(rp, r, px, py) != in_circles(r, px, py, c);
  }
  return (double)wrong / (double)nq;
}

START_TEST(radial_follows_planted_boundary) {
  /* The Petzval circles over heights 0..20 (beyond 9.5 the region turns
   * from a disc into a lens-shaped intersection), 16 rings of samples and 65
   * boundary points per height computed in closed form. */
  enum { NH = 17, M = 65 };
  double heights[NH], bx[NH * M], by[NH * M], bc[NH];
  size_t bh[NH * M];
  for (int k = 0; k < NH; k++) {
    heights[k] = 1.25 * k;
    bc[k] = circles_boundary(&petzval, heights[k], M, bx + k * M, by + k * M);
    for (int j = 0; j < M; j++) bh[k * M + j] = (size_t)k;
  }
  samples d;
  make_samples(&d, NH, heights, 16, 12, 0, 0.5, in_circles, &petzval);
  rtf_raypass_samples sb = d.s;
  sb.nboundary = NH * M, sb.bpx = bx, sb.bpy = by, sb.bheight_index = bh, sb.bcentre_y = bc;
  rtf_raypass *rad, *rad_est, *ell, *ell_b;
  rtf_error e;
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_radial, &sb, NULL, &rad, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_radial, &d.s, NULL, &rad_est, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_ellipse, &d.s, NULL, &ell, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_ellipse, &sb, NULL, &ell_b, &e) == RTF_OK, "%s", e.msg);
  ck_assert_str_eq(rtf_raypass_method_name(rad), "radial");
  /* On its own grid at a fitted height the boundary is the planted one:
   * points 1e-9 inside pass, 1e-9 outside fail (the resampling reproduces
   * the nodes to rounding). */
  for (int k = 0; k < NH; k++)
    for (int j = 0; j < M; j++) {
      double dx = bx[k * M + j], dy = by[k * M + j] - bc[k];
      ck_assert(rtf_raypass_pass(rad, heights[k], dx * (1 - 1e-9), bc[k] + dy * (1 - 1e-9)));
      ck_assert(!rtf_raypass_pass(rad, heights[k], dx * (1 + 1e-9), bc[k] + dy * (1 + 1e-9)));
    }
  double mr = circles_misclassified(rad, &petzval, 20, 200000);
  double me = circles_misclassified(rad_est, &petzval, 20, 200000);
  double ml = circles_misclassified(ell, &petzval, 20, 200000);
  double mb = circles_misclassified(ell_b, &petzval, 20, 200000);
  fprintf(stderr, "# petzval circles misclassified: radial %.5f, radial estimated %.5f, ellipse %.5f, "
          "ellipse on boundary %.5f\n", mr, me, ml, mb);
  /* Between fitted heights 1.25 apart and 65 directions, the chord and
   * height interpolation errors lie within a thin band along the edges
   * (measured 0.32 % at heights 2.5 apart, 0.081 % here:
   * the error is quadratic in the spacing); the bound 0.2 % is the target
   * for real lenses. Estimated from samples
   * (a ring gap of 0.75 either side) it must still beat the ellipses, and
   * the boundary must make the ellipse better, not worse. */
  ck_assert(mr < 0.002);
  ck_assert(me < ml);
  ck_assert(mr < me);
  ck_assert(mb < ml);
  /* Beyond the last height it refuses, as the ellipses do. */
  ck_assert_int_eq(rtf_raypass_classify(rad, 20.0001, 0, 10), RTF_RAYPASS_REFUSED);
  double box[4];
  ck_assert(rtf_raypass_bounds(rad, 3.5, box));
  /* every passing query lies in the box */
  for (int i = 0; i < 2000; i++) {
    double px = -12 + 24 * (i % 50) / 49.0, py = 1.75 - 12 + 24 * (i / 50) / 39.0;
    if (rtf_raypass_pass(rad, 3.5, px, py)) ck_assert(px >= box[0] && px <= box[1] && py >= box[2] && py <= box[3]);
  }
  ck_assert_uint_eq(rtf_raypass_nparams(rad), NH * (M + 2));
  rtf_raypass_free(rad), rtf_raypass_free(rad_est), rtf_raypass_free(ell), rtf_raypass_free(ell_b);
  free_samples(&d);
}
END_TEST

START_TEST(radial_takes_refined_boundary_heights) {
  /* Samples at 5 heights (0, 5, .., 20), the planted Petzval boundary at 17
   * (every 1.25 mm, the 5 among them) given as the boundary's own heights:
   * radial must do as well as with samples at all 17 (the test above), the
   * others must see the boundary at the 5 alone. */
  enum { NH = 5, NB = 17, M = 65 };
  double heights[NH], bheights[NB], bx[NB * M], by[NB * M], bc[NB];
  size_t bh[NB * M];
  for (int k = 0; k < NH; k++) heights[k] = 5.0 * k;
  for (int k = 0; k < NB; k++) {
    bheights[k] = 1.25 * k;
    bc[k] = circles_boundary(&petzval, bheights[k], M, bx + k * M, by + k * M);
    for (int j = 0; j < M; j++) bh[k * M + j] = (size_t)k;
  }
  samples d;
  make_samples(&d, NH, heights, 16, 12, 0, 0.5, in_circles, &petzval);
  rtf_raypass_samples fine = d.s, coarse = d.s;
  fine.nboundary = NB * M, fine.bpx = bx, fine.bpy = by, fine.bheight_index = bh, fine.bcentre_y = bc;
  fine.nbheights = NB, fine.bheights = bheights;
  /* the same boundary at the 5 heights only, indexed by them */
  double cx5[NH * M], cy5[NH * M], bc5[NH];
  size_t bh5[NH * M];
  for (int k = 0; k < NH; k++) {
    bc5[k] = bc[4 * k];
    for (int j = 0; j < M; j++) {
      cx5[k * M + j] = bx[4 * k * M + j], cy5[k * M + j] = by[4 * k * M + j];
      bh5[k * M + j] = (size_t)k;
    }
  }
  coarse.nboundary = NH * M, coarse.bpx = cx5, coarse.bpy = cy5, coarse.bheight_index = bh5, coarse.bcentre_y = bc5;
  rtf_raypass *rf, *rc, *ef, *ec;
  rtf_error e;
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_radial, &fine, NULL, &rf, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_radial, &coarse, NULL, &rc, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_ellipse, &fine, NULL, &ef, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_ellipse, &coarse, NULL, &ec, &e) == RTF_OK, "%s", e.msg);
  ck_assert_uint_eq(rtf_raypass_nparams(rf), NB * (M + 2));
  ck_assert_uint_eq(rtf_raypass_nparams(rc), NH * (M + 2));
  double mf = circles_misclassified(rf, &petzval, 20, 200000), mc = circles_misclassified(rc, &petzval, 20, 200000);
  fprintf(stderr, "# petzval circles, radial misclassified: boundary at 17 heights %.5f, at the 5 of the samples %.5f\n",
          mf, mc);
  /* as with 17 sampled heights (0.081 %, the test above): 0.2 % */
  ck_assert(mf < 0.002);
  ck_assert(mf < mc);
  /* the ellipses answer as if given the 5 heights' boundary */
  rtf_rng g;
  rtf_rng_seed(&g, 3, 0);
  for (int i = 0; i < 20000; i++) {
    double r = 20 * rtf_rng_uniform(&g), px = -12 + 24 * rtf_rng_uniform(&g), py = -12 + 24 * rtf_rng_uniform(&g) + 0.5 * r;
    ck_assert_int_eq(rtf_raypass_classify(ef, r, px, py), rtf_raypass_classify(ec, r, px, py));
  }
  /* boundary heights that leave out one of the samples' */
  bheights[4] += 1e-9;
  rtf_raypass *bad = NULL;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_radial, &fine, NULL, &bad, &e), RTF_EINVAL);
  ck_assert(strstr(e.msg, "not among the boundary's heights") != NULL);
  ck_assert_ptr_null(bad);
  rtf_raypass_free(rf), rtf_raypass_free(rc), rtf_raypass_free(ef), rtf_raypass_free(ec);
  free_samples(&d);
}
END_TEST

static int in_ellipse(double r, double px, double py, const void *ctx) {
  const ell *e = ctx;
  double x = px / e->rx, y = (py - e->cy0 - e->cy1 * r) / e->ry;
  return x * x + y * y <= 1;
}

START_TEST(auto_picks_the_function_that_fits) {
  double heights[9];
  for (int k = 0; k < 9; k++) heights[k] = k;
  rtf_raypass_score sc[RTF_RAYPASS_AUTO_MAX];
  size_t chosen = 99;
  rtf_error e;
  rtf_raypass *rp;
  /* A planted ellipse: the ellipses interpolate it exactly between heights,
   * so nothing beats them, and a tie goes to the cheapest. */
  const ell el = {3.0, 2.0, 1.0, 0.5};
  samples d;
  make_samples(&d, 9, heights, 16, 4, 1.0, 0.5, in_ellipse, &el);
  ck_assert_msg(rtf_raypass_fit_auto(rtf_raypass_auto_methods, rtf_raypass_auto_count, &d.s, NULL, &rp, sc, &chosen,
                                     &e) == RTF_OK, "%s", e.msg);
  ck_assert_str_eq(rtf_raypass_method_name(rp), "minimalellipse");
  ck_assert_uint_eq(chosen, 0);
  for (size_t q = 0; q < rtf_raypass_auto_count; q++) ck_assert(sc[q].held_out > 0);
  rtf_raypass_free(rp);
  free_samples(&d);
  /* The Petzval circles: the ellipses misclassify most (its region is no
   * ellipse); whichever wins, it is the one with the fewest held-out errors. */
  make_samples(&d, 9, heights, 16, 12, 0, 0.5, in_circles, &petzval);
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_auto, &d.s, NULL, &rp, &e), RTF_OK);
  ck_assert_str_ne(rtf_raypass_method_name(rp), "minimalellipse");
  rtf_raypass_free(rp);
  ck_assert_int_eq(rtf_raypass_fit_auto(rtf_raypass_auto_methods, rtf_raypass_auto_count, &d.s, NULL, &rp, sc,
                                        &chosen, &e), RTF_OK);
  for (size_t q = 0; q < rtf_raypass_auto_count; q++) ck_assert(sc[chosen].misclassified <= sc[q].misclassified);
  ck_assert(sc[0].misclassified > sc[chosen].misclassified);
  rtf_raypass_free(rp);
  /* Without failed positions the circles cannot be fitted: skipped, not fatal. */
  d.s.fail_has_no_position = 1;
  ck_assert_int_eq(rtf_raypass_fit_auto(rtf_raypass_auto_methods, rtf_raypass_auto_count, &d.s, NULL, &rp, sc,
                                        &chosen, &e), RTF_OK);
  ck_assert(isnan(sc[1].misclassified));
  rtf_raypass_free(rp);
  free_samples(&d);
}
END_TEST

START_TEST(radial_json_and_bad_input) {
  double heights[3] = {0, 1, 2};
  samples d;
  make_samples(&d, 3, heights, 8, 12, 0, 0.5, in_circles, &petzval);
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_radial, &d.s, NULL, &rp, &e), RTF_OK);
  double qr[300], qx[300], qy[300];
  for (int i = 0; i < 300; i++) qr[i] = 2.0 * i / 299, qx[i] = -6 + 12 * ((i * 37) % 300) / 299.0, qy[i] = -6 + 12 * i / 299.0;
  roundtrip(rp, qr, qx, qy, 300);
  rtf_raypass_free(rp);
  static const char *bad[] = {
      "{\"method\":\"radial\",\"intersectPlaneDistance\":17,\"positions\":[0],\"centersY\":[0],\"radii\":[1,1]}",
      "{\"method\":\"radial\",\"intersectPlaneDistance\":17,\"angles\":2,\"positions\":[0],\"centersY\":[0],\"radii\":[1]}",
      "{\"method\":\"radial\",\"intersectPlaneDistance\":17,\"angles\":2,\"positions\":[0],\"centersY\":[0],\"radii\":[1,-1]}",
      "{\"method\":\"radial\",\"intersectPlaneDistance\":17,\"angles\":2,\"positions\":[1,0],\"centersY\":[0,0],\"radii\":[1,1,1,1]}",
  };
  for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
    json_t *j = json_loads(bad[i], 0, NULL);
    ck_assert_ptr_nonnull(j);
    ck_assert_int_eq(rtf_raypass_from_json(j, &rp, &e), RTF_EPARSE);
    ck_assert(strstr(e.msg, "raypass.") != NULL);
    json_decref(j);
  }
  /* a boundary point at a height that does not exist is refused */
  double bx = 1, by = 1;
  size_t bh = 7;
  rtf_raypass_samples sb = d.s;
  sb.nboundary = 1, sb.bpx = &bx, sb.bpy = &by, sb.bheight_index = &bh;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_radial, &sb, NULL, &rp, &e), RTF_EINVAL);
  ck_assert(strstr(e.msg, "boundary point 0") != NULL);
  free_samples(&d);
}
END_TEST

START_TEST(boundary_bisected_through_the_lens) {
  rtf_lens *lens;
  rtf_tracer *tr;
  rtf_error e;
  ck_assert_msg(rtf_lens_load("dgauss28deg", &lens, &e) == RTF_OK, "%s", e.msg);
  ck_assert_int_eq(rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, NULL, &tr, &e), RTF_OK);
  rtf_raydata_plan plan;
  rtf_raydata_plan_default(&plan);
  plan.heights = 5;
  plan.rings = 8;
  rtf_raydata *rd;
  ck_assert_msg(rtf_raydata_generate(tr, &plan, &rd, &e) == RTF_OK, "%s", e.msg);
  rtf_boundary *b, *est, *back;
  ck_assert_msg(rtf_boundary_trace(tr, rd, NULL, &b, &e) == RTF_OK, "%s", e.msg);
  ck_assert_int_eq(rtf_boundary_check(b, rd, &e), RTF_OK);
  ck_assert(b->traced);
  /* Five heights over the field leave gaps where vignetting sets in: the
   * refinement must have added heights there, and kept the data set's. */
  ck_assert_uint_gt(b->refined, 0);
  ck_assert_uint_eq(b->nheights, 5 + b->refined);
  ck_assert_uint_eq(b->nonstar, 0);
  size_t at[5]; /* the data set's heights among the boundary's */
  for (size_t k = 0, q = 0; k < b->nheights; k++) {
    size_t lo, hi;
    if (q == 5) break;
    rtf_raydata_height_range(rd, q, &lo, &hi, NULL);
    if (b->heights[k] == hypot(rd->in.ox[lo], rd->in.oy[lo])) at[q++] = k;
  }
  /* Each point against the exact lens: a tolerance of the pupil radius inside
   * passes, outside fails (bisection leaves it within half of that). */
  for (size_t k = 0; k < b->nheights; k++) {
    ck_assert_uint_eq(b->begin[k + 1] - b->begin[k], 65);
    if (k) ck_assert(b->heights[k] > b->heights[k - 1]);
    double cy = b->centre_ty[k], R = 0;
    for (size_t i = b->begin[k]; i < b->begin[k + 1]; i++) R = fmax(R, hypot(b->tx[i], b->ty[i] - cy));
    for (size_t i = b->begin[k]; i < b->begin[k + 1]; i++) {
      double dx = b->tx[i], dy = b->ty[i] - cy, s = hypot(dx, dy);
      for (int side = -1; side <= 1; side += 2) {
        double f = (s + side * b->tolerance * R) / s, tx = dx * f, ty = cy + dy * f, l = sqrt(tx * tx + ty * ty + 1);
        rtf_ray in = {{0, b->heights[k], -rd->planeoffsetinput_mm}, {tx / l, ty / l, 1 / l}}, out;
        ck_assert_int_eq(rtf_tracer_trace(tr, &in, &out, NULL) == RTF_RAY_PASS, side < 0);
      }
    }
  }
  /* Estimated from the samples: within a ring gap of the bisected one (the
   * midpoint between a passing and a failing ring). Not at the last height:
   * at the edge of the field the pass region is a few samples wide and the
   * estimate is only as good as the nearest failing ring. */
  ck_assert_int_eq(rtf_boundary_estimate(rd, NULL, &est, &e), RTF_OK);
  ck_assert(!est->traced);
  ck_assert_uint_eq(est->nheights, 5);
  ck_assert_uint_eq(est->refined, 0);
  for (size_t k = 0; k + 1 < est->nheights; k++) {
    size_t kb = at[k];
    ck_assert_uint_eq(est->begin[k + 1] - est->begin[k], b->begin[kb + 1] - b->begin[kb]);
    double cy = b->centre_ty[kb], R = 0;
    for (size_t i = b->begin[kb]; i < b->begin[kb + 1]; i++) R = fmax(R, hypot(b->tx[i], b->ty[i] - cy));
    for (size_t i = 0; i < b->begin[kb + 1] - b->begin[kb]; i++) {
      size_t p = b->begin[kb] + i, q = est->begin[k] + i;
      ck_assert_msg(hypot(b->tx[p] - est->tx[q], b->ty[p] - est->ty[q]) < 1.5 * R / (double)plan.rings,
                    "height %zu direction %zu", k, i);
    }
  }
  /* The side file reads back bit for bit. */
  char path[] = "/tmp/rtf-test-boundary-XXXXXX";
  int fd = mkstemp(path);
  ck_assert(fd >= 0);
  close(fd);
  ck_assert_int_eq(rtf_boundary_save(b, path, &e), RTF_OK);
  ck_assert_msg(rtf_boundary_load(path, &back, &e) == RTF_OK, "%s", e.msg);
  ck_assert_uint_eq(back->n, b->n);
  ck_assert_uint_eq(back->nheights, b->nheights);
  ck_assert_uint_eq(back->refined, b->refined);
  ck_assert_int_eq(rtf_boundary_check(back, rd, &e), RTF_OK);
  ck_assert_int_eq(back->traced, 1);
  ck_assert(back->tolerance == b->tolerance);
  for (size_t i = 0; i < b->n; i++) ck_assert(back->tx[i] == b->tx[i] && back->ty[i] == b->ty[i]);
  for (size_t k = 0; k <= b->nheights; k++) ck_assert_uint_eq(back->begin[k], b->begin[k]);
  rtf_boundary_free(back);
  FILE *f = fopen(path, "w");
  fputs("# raytransfer boundary 1\nheight_index height_mm centre_ty tx ty\n0 0 0 abc 1\n", f);
  fclose(f);
  ck_assert_int_eq(rtf_boundary_load(path, &back, &e), RTF_EPARSE);
  ck_assert(strstr(e.msg, ":3: field 4") != NULL);
  f = fopen(path, "w");
  fputs("Count x y z\n", f);
  fclose(f);
  ck_assert_int_eq(rtf_boundary_load(path, &back, &e), RTF_EPARSE);
  ck_assert(strstr(e.msg, "not a raytransfer boundary file") != NULL);
  remove(path);
  /* a boundary of other heights is refused by the check */
  /* Radial follows the refined heights between the data set's: on the
   * exact lens's test rays (random heights in every gap) it misclassifies
   * fewer than with the data set's heights alone. */
  {
    rtf_boundary *b0;
    rtf_boundary_options bo;
    rtf_boundary_options_default(&bo);
    bo.refine_depth = 0;
    ck_assert_int_eq(rtf_boundary_trace(tr, rd, &bo, &b0, &e), RTF_OK);
    ck_assert_uint_eq(b0->refined, 0);
    ck_assert_uint_eq(b0->nheights, 5);
    ck_assert_uint_eq(b0->ntest, b->ntest);
    double wrong[2];
    for (int v = 0; v < 2; v++) {
      rtf_build_options bopt;
      rtf_build_options_default(&bopt);
      bopt.degree = 1;
      bopt.raypass = &rtf_raypass_radial;
      bopt.boundary = v ? b : b0;
      bopt.check_fit = 0;
      rtf_model *m;
      const rtf_raydata *sets[1] = {rd};
      ck_assert_msg(rtf_build_model(sets, 1, &bopt, &m, NULL, &e) == RTF_OK, "%s", e.msg);
      const rtf_raypass *rp = m->wl[0].raypass;
      ck_assert_uint_eq(rtf_raypass_nparams(rp), (v ? b->nheights : 5) * 67);
      double D = rtf_raypass_plane_distance(rp);
      size_t w = 0;
      for (size_t i = 0; i < b->ntest; i++)
        w += rtf_raypass_pass(rp, b->test_r[i], D * b->test_tx[i], b->test_r[i] + D * b->test_ty[i]) !=
             (b->test_pass[i] != 0);
      wrong[v] = (double)w / (double)b->ntest;
      rtf_model_free(m);
    }
    fprintf(stderr, "# dgauss28deg, 5 heights: radial misclassifies %.4f of the test rays on the data set's "
            "heights, %.4f refined (%zu heights added)\n", wrong[0], wrong[1], b->refined);
    /* Measured 5.0 % and 0 of 1600: five heights leave the onset of
     * vignetting to a straight line, the refined ones follow it to 1e-3 of
     * the pupil radius, a band that holds well under 0.3 % of the rays. */
    ck_assert(wrong[0] > 0.01);
    ck_assert(wrong[1] <= 0.003);
    rtf_boundary_free(b0);
  }
  double keep2 = b->heights[at[2]];
  b->heights[at[2]] += 1e-9;
  ck_assert_int_eq(rtf_boundary_check(b, rd, &e), RTF_EINVAL);
  ck_assert(strstr(e.msg, "height 2") != NULL);
  b->heights[at[2]] = keep2;
  b->refined--; /* a count that does not match the heights */
  ck_assert_int_eq(rtf_boundary_check(b, rd, &e), RTF_EINVAL);
  b->refined++;
  ck_assert_int_eq(rtf_boundary_trace(tr, rd, &(rtf_boundary_options){.angles = 2, .tolerance = 1e-5}, &back, &e),
                   RTF_EINVAL);
  rtf_boundary_free(b);
  rtf_boundary_free(est);
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(lens);
}
END_TEST

START_TEST(queries_match_pbrt_formulas) {
  /* The queries evaluate pbrt-v4's tests without division or square root
   * (multiplied out, from precomputed rows); pbrt's own formulas, written
   * out here with a linear search and divisions, are the reference. They
   * may disagree only where pbrt's quantity lies within rounding of its
   * boundary: 1e-12 relative, some thousand units in the last place, far
   * above the few units the rewritten arithmetic moves it and far below any
   * geometric meaning (1e-12 of a mm-sized pupil). The batched answers must
   * equal the single ones exactly. */
  enum { NP = 9, NQ = 20000, NC = 3 };
  double pos[NP], rx[NP], ry[NP], cx[NP], cy[NP];
  rtf_rng g;
  rtf_rng_seed(&g, 23, 0);
  for (int k = 0; k < NP; k++) {
    pos[k] = k == 0 ? 0.3 : pos[k - 1] + 0.2 + 2 * rtf_rng_uniform(&g);
    /* eighths: the boundary points below are exact in double */
    rx[k] = 0.5 + floor(16 * rtf_rng_uniform(&g)) / 8;
    ry[k] = 0.5 + floor(16 * rtf_rng_uniform(&g)) / 8;
    cx[k] = 0.125 * (k % 3 - 1);
    cy[k] = floor(8 * (pos[k] * 0.8 + rtf_rng_uniform(&g))) / 8;
  }
  const double R[NC] = {2.5, 3.1, 4.0}, sv[NC] = {0.1, -0.4, 0.7};
  rtf_raypass *el, *ci;
  ck_assert_int_eq(rtf_raypass_ellipse_new(NP, pos, rx, ry, cx, cy, 17, &el, NULL), RTF_OK);
  ck_assert_int_eq(rtf_raypass_circles_new(NC, R, sv, 17, &ci, NULL), RTF_OK);
  static double qr[NQ], qx[NQ], qy[NQ];
  static uint8_t oe[NQ], oc[NQ];
  const double last = pos[NP - 1];
  for (int i = 0; i < NQ; i++) {
    qr[i] = i < NP ? pos[i] : (last + 0.5) * rtf_rng_uniform(&g);
    /* around the ellipse (or circle) boundary: most queries near it */
    qx[i] = 3.5 * (rtf_rng_uniform(&g) - 0.5);
    qy[i] = 0.8 * qr[i] + 5 * (rtf_rng_uniform(&g) - 0.4);
  }
  /* queries exactly on pbrt's ellipse boundary at the positions (pbrt's
   * quadratic form is exactly 1 there: the boundary passes) */
  for (int k = 0; k < NP; k++) qx[k] = cx[k] + rx[k], qy[k] = cy[k];
  rtf_raypass_classify_batch(el, NQ, qr, qx, qy, oe);
  rtf_raypass_classify_batch(ci, NQ, qr, qx, qy, oc);
  int near = 0, counts[2][3] = {{0}};
  for (int i = 0; i < NQ; i++) {
    ck_assert_int_eq(oe[i], rtf_raypass_classify(el, qr[i], qx[i], qy[i]));
    ck_assert_int_eq(oc[i], rtf_raypass_classify(ci, qr[i], qx[i], qy[i]));
    /* pbrt: first position >= r, linear interpolation, divisions */
    int want;
    double q = 0;
    if (qr[i] > last) {
      want = RTF_RAYPASS_REFUSED;
    } else {
      int k = 0;
      while (pos[k] < qr[i]) k++;
      double a = k == 0 ? 0 : (qr[i] - pos[k - 1]) / (pos[k] - pos[k - 1]);
      int k0 = k == 0 ? 0 : k - 1;
      double erx = rx[k0] + a * (rx[k] - rx[k0]), ery = ry[k0] + a * (ry[k] - ry[k0]);
      double ecx = cx[k0] + a * (cx[k] - cx[k0]), ecy = cy[k0] + a * (cy[k] - cy[k0]);
      q = (qx[i] - ecx) * (qx[i] - ecx) / (erx * erx) + (qy[i] - ecy) * (qy[i] - ecy) / (ery * ery);
      want = q <= 1 ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
    }
    if (oe[i] != want) {
      ck_assert_msg(want != RTF_RAYPASS_REFUSED && fabs(q - 1) < 1e-12,
                    "ellipse query %d (r %g, %g, %g): %d, pbrt %d (q - 1 = %g)", i, qr[i], qx[i],
                    qy[i], oe[i], want, q - 1);
      near++;
    }
    if (i < NP) ck_assert_int_eq(oe[i], RTF_RAYPASS_PASS); /* on the boundary at a position */
    int cwant = 1;
    double worst = INFINITY;
    for (int c = 0; c < NC; c++) {
      double dy = qy[i] - qr[i] * sv[c], d = sqrt(qx[i] * qx[i] + dy * dy);
      cwant &= d < R[c];
      worst = fmin(worst, fabs(d - R[c]) / R[c]);
    }
    if ((oc[i] == RTF_RAYPASS_PASS) != cwant) {
      ck_assert_msg(worst < 1e-12, "circles query %d: %d, pbrt %d", i, oc[i], cwant);
      near++;
    }
    counts[0][oe[i]]++;
    counts[1][oc[i] == RTF_RAYPASS_PASS]++;
  }
  ck_assert_int_le(near, 2); /* random queries hardly ever land within 1e-12 */
  /* every kind of answer occurs, or the test proves little */
  ck_assert(counts[0][0] > 1000 && counts[0][1] > 1000 && counts[0][2] > 100);
  ck_assert(counts[1][0] > 1000 && counts[1][1] > 1000);
  rtf_raypass_free(el);
  rtf_raypass_free(ci);
}
END_TEST

int main(void) {
  Suite *s = suite_create("raypass");
  TCase *t = tcase_create("ellipse");
  tcase_add_test(t, ellipse_recovers_boundary_points);
  tcase_add_test(t, ellipse_contains_every_training_point);
  tcase_add_test(t, ellipse_pbrt_semantics);
  tcase_add_test(t, ellipse_batch_equals_single);
  tcase_add_test(t, ellipse_degenerate_heights);
  tcase_add_test(t, dgauss_reference_ellipses);
  suite_add_tcase(s, t);
  t = tcase_create("circles");
  tcase_set_timeout(t, 60);
  tcase_add_test(t, circles_recover_planted);
  tcase_add_test(t, circles_beyond_the_default_sensitivities);
  tcase_add_test(t, circles_reference_file_and_stop);
  tcase_add_test(t, circles_refuse_and_fall_back);
  suite_add_tcase(s, t);
  t = tcase_create("nnmask");
  tcase_add_test(t, mask_exact_on_training_points_and_refuses);
  tcase_add_test(t, mask_one_class_and_empty);
  suite_add_tcase(s, t);
  t = tcase_create("exact");
  tcase_set_timeout(t, 60);
  tcase_add_test(t, petzval_held_out_heights);
  tcase_add_test(t, boundary_bisected_through_the_lens);
  suite_add_tcase(s, t);
  t = tcase_create("radial");
  tcase_set_timeout(t, 60);
  tcase_add_test(t, radial_follows_planted_boundary);
  tcase_add_test(t, radial_takes_refined_boundary_heights);
  tcase_add_test(t, auto_picks_the_function_that_fits);
  tcase_add_test(t, radial_json_and_bad_input);
  suite_add_tcase(s, t);
  t = tcase_create("common");
  tcase_set_timeout(t, 60);
  tcase_add_test(t, json_round_trips);
  tcase_add_test(t, bad_json_is_rejected);
  tcase_add_test(t, project_rotates_to_plus_y);
  tcase_add_test(t, bad_samples_are_rejected);
  tcase_add_test(t, allocation_failures_are_clean);
  tcase_add_test(t, queries_match_pbrt_formulas);
  suite_add_tcase(s, t);
  return tcheck_run(s);
}
