/* test_circles_float.c: the circles' float query (eight lanes in float)
 * against their rounding rule of raypass.h, near the boundary and where two
 * circles cross; its refusals, tails and limits against the double query. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "raypass.h"
#include "rng.h"
#include "tcheck.h"

/* The paper's Petzval circles (Appendix A; the reference file's values). */
static const struct {
  size_t n;
  double R[3], s[3];
} petzval = {3, {5.74, 42.67, 9.65}, {0.7154, -1.6999, 0.3048}};

/* ---- the circles' float query ---- */

/* Circles with a far centre and a large radius beside small ones: those of
 * an OLS 40 model of dgauss28deg fitted with --raypass circles (rtf fit,
 * ray-pass plane at 17 mm), where the large circle's centre lies 86 mm
 * off at the top height and its squared distances reach 1e4 mm^2. */
static const double dgauss_R[8] = {6.236421608887776, 7.008289983993058, 8.063950334450908, 6.660781689105397,
                                   6.141358142765667, 102.71436181660698, 7.360795934260558, 7.27110911356641};
static const double dgauss_s[8] = {0.6904916544467223, 1.029885857479857, 1.0884020993821215, 0.9947761123384984,
                                   0.7314530237783075, -3.7450394817449366, 1.0532923542407628, 0.6319754125444579};

/* The circles of set k (0: the paper's Petzval circles, 1: dgauss28deg's)
 * and the largest height asked. */
static rtf_raypass *float_circles(int k, double *rmax) {
  rtf_raypass *rp;
  if (k == 0)
    ck_assert_int_eq(rtf_raypass_circles_new(petzval.n, petzval.R, petzval.s, 17, &rp, NULL), RTF_OK);
  else
    ck_assert_int_eq(rtf_raypass_circles_new(8, dgauss_R, dgauss_s, 17, &rp, NULL), RTF_OK);
  *rmax = k == 0 ? 20 : 23;
  return rp;
}

START_TEST(circles_float_rounding_rule) {
  /* Queries drawn near the circles' boundary, at heights over the whole
   * range: per query a passing point (inside the box of rtf_raypass_bounds)
   * and a failing one (in a box three times as large) of the double query,
   * the boundary between them bisected through the double query, and a
   * point off it along the segment by a signed distance log-uniform from
   * 1e-3 to 1e5 float ulps of M; a quarter of them about a corner where two
   * circles cross on the boundary instead (the closed-form crossing, in a
   * random direction). Every float answer must keep the rule (refusals
   * exact), some must differ from the double answer (or the test could not
   * fail: a float radius 1e-4 too large makes it fail), and the queries
   * must reach well inside and well beyond the band. */
  double rmax;
  rtf_raypass *rp = float_circles(_i, &rmax);
  const size_t nc = rtf_raypass_circles_count(rp);
  enum { N = 40000 };
  float *fr = malloc(N * sizeof *fr), *fx = malloc(N * sizeof *fx), *fy = malloc(N * sizeof *fy);
  double *off = malloc(N * sizeof *off);
  uint8_t *fo = malloc(N);
  rtf_rng g;
  rtf_rng_seed(&g, 2031, (uint64_t)_i);
  int n = 0, ncorner = 0;
  while (n < N) {
    const double r = rmax * rtf_rng_uniform(&g);
    double box[4];
    if (!rtf_raypass_bounds(rp, r, box)) continue;
    const double w = box[1] - box[0], h = box[3] - box[2];
    const double d = (rtf_rng_uniform(&g) < 0.5 ? -1 : 1) * pow(10, -3 + 8 * rtf_rng_uniform(&g));
    if (n % 4 == 3) {
      /* a crossing of circles i and j at r: subtracting their equations
       * gives y, then x; on the boundary where every other circle holds it */
      const size_t i = (size_t)(nc * rtf_rng_uniform(&g)) % nc, j = (size_t)(nc * rtf_rng_uniform(&g)) % nc;
      double Ri, si, Rj, sj;
      rtf_raypass_circles_get(rp, i, &Ri, &si);
      rtf_raypass_circles_get(rp, j, &Rj, &sj);
      const double a = r * si, b = r * sj;
      if (i == j || fabs(b - a) < 1e-6) continue;
      const double y = 0.5 * (a + b) + (Ri * Ri - Rj * Rj) / (2 * (b - a)), x2 = Ri * Ri - (y - a) * (y - a);
      if (!(x2 > 0)) continue;
      const double x = (rtf_rng_uniform(&g) < 0.5 ? -1 : 1) * sqrt(x2);
      int inside = 1;
      for (size_t k = 0; k < nc; k++) {
        double Rk, sk;
        rtf_raypass_circles_get(rp, k, &Rk, &sk);
        if (k != i && k != j) inside &= hypot(x, y - r * sk) < Rk * (1 - 1e-6);
      }
      if (!inside) continue;
      double M;
      tcheck_circles_min_phi(rp, r, x, y, &M);
      const double th = 2 * M_PI * rtf_rng_uniform(&g), t = fabs(d) * ldexp(M, -24);
      fr[n] = (float)r, fx[n] = (float)(x + t * cos(th)), fy[n] = (float)(y + t * sin(th));
      ncorner++;
    } else {
      const double ax = box[0] + w * rtf_rng_uniform(&g), ay = box[2] + h * rtf_rng_uniform(&g);
      const double bx = box[0] - w + 3 * w * rtf_rng_uniform(&g), by = box[2] - h + 3 * h * rtf_rng_uniform(&g);
      if (rtf_raypass_classify(rp, r, ax, ay) != RTF_RAYPASS_PASS ||
          rtf_raypass_classify(rp, r, bx, by) != RTF_RAYPASS_FAIL)
        continue;
      const double len = hypot(bx - ax, by - ay), ux = (bx - ax) / len, uy = (by - ay) / len;
      double a = 0, b = len;
      for (int it = 0; it < 200 && b - a > 1e-15 * len; it++) {
        const double t = 0.5 * (a + b);
        *(rtf_raypass_classify(rp, r, ax + t * ux, ay + t * uy) == RTF_RAYPASS_PASS ? &a : &b) = t;
      }
      double M;
      tcheck_circles_min_phi(rp, r, ax + a * ux, ay + a * uy, &M);
      const double t = a + d * ldexp(M, -24);
      fr[n] = (float)r, fx[n] = (float)(ax + t * ux), fy[n] = (float)(ay + t * uy);
    }
    off[n] = fabs(d);
    n++;
  }
  rtf_raypass_classify_batch_f(rp, N, fr, fx, fy, fo);
  int differ = 0, near = 0, far = 0, cdiffer = 0;
  for (int i = 0; i < N; i++) {
    const int d = rtf_raypass_classify(rp, fr[i], fx[i], fy[i]);
    ck_assert_msg(tcheck_circles_float_within_rule(rp, fr[i], fx[i], fy[i], fo[i]),
                  "query %d (r %.9g, %.9g, %.9g, %.3g ulps off the boundary): float %d, double %d outside the band",
                  i, (double)fr[i], (double)fx[i], (double)fy[i], off[i], fo[i], d);
    differ += fo[i] != d;
    cdiffer += i % 4 == 3 && fo[i] != d;
    near += off[i] < 1, far += off[i] > 1e3;
  }
  fprintf(stderr, "# circles float query near the boundary (set %d): %d of %d answers differ from the double "
          "query's (%d of %d about corners), all within the band of %d float ulps\n", _i, differ, N, cdiffer,
          ncorner, RTF_RAYPASS_CIRCLES_FLOAT_ULPS);
  /* within an ulp of the boundary float rounding decides about as often
   * as not: hundreds of the ~15000 such queries differ */
  ck_assert_int_gt(differ, N / 400);
  ck_assert_int_gt(cdiffer, 0);
  /* log-uniform over 8 decades: 3/8 of the offsets below 1 ulp, 2/8 above
   * 1e3 */
  ck_assert_int_gt(near, N / 4);
  ck_assert_int_gt(far, N / 5);
  free(fr), free(fx), free(fy), free(off), free(fo);
  rtf_raypass_free(rp);
}
END_TEST

START_TEST(circles_float_refusals_tails_and_limits) {
  /* Refusals (r < 0, non-finite inputs) as the double query's on the
   * widened values, exactly; -0 is a height like 0; huge finite queries
   * (where float squares overflow) keep the rule; the answer of a query
   * does not depend on the queries beside it (odd tails, batch against
   * each query asked alone); the float tables follow a scaled stop; and
   * circles outside the float tables' limits (a radius above 2^24, every
   * radius below 2^-40) answer as the double query exactly. */
  double rmax;
  rtf_raypass *rp = float_circles(1, &rmax);
  enum { NQ = 1003 };
  static float fr[NQ], fx[NQ], fy[NQ];
  static uint8_t fo[NQ];
  rtf_rng g;
  rtf_rng_seed(&g, 41, 0);
  for (int i = 0; i < NQ; i++) {
    fr[i] = (float)(rmax * rtf_rng_uniform(&g));
    fx[i] = (float)(16 * rtf_rng_uniform(&g) - 8);
    fy[i] = (float)(0.8 * fr[i] + 16 * rtf_rng_uniform(&g) - 8);
  }
  const float special[] = {-1e-30f, -0.0f, 0.0f, NAN, INFINITY, -INFINITY, 3e7f, -3e7f, 16777216.0f, 2e38f, 1e-40f};
  const int ns = (int)(sizeof special / sizeof special[0]);
  for (int k = 0; k < 3 * ns; k++) {
    const int i = 5 + 7 * k;
    float *v = k < ns ? fr : k < 2 * ns ? fx : fy;
    v[i] = special[k % ns];
  }
  /* on the axis (passes), and huge heights with the point on the first
   * circle's centre (dy small against r, its square overflowing float) */
  fr[400] = 0, fx[400] = 0, fy[400] = 1;
  fr[401] = 3e7f, fx[401] = 0, fy[401] = (float)(3e7 * dgauss_s[0]);
  fr[402] = 3e38f, fx[402] = 0, fy[402] = (float)(3e38 * dgauss_s[0]);
  fr[403] = 1e20f, fx[403] = 1, fy[403] = (float)(1e20 * dgauss_s[0]);
  rtf_raypass_classify_batch_f(rp, NQ, fr, fx, fy, fo);
  int seen[3] = {0};
  for (int i = 0; i < NQ; i++) {
    const int d = rtf_raypass_classify(rp, fr[i], fx[i], fy[i]);
    ck_assert_msg(tcheck_circles_float_within_rule(rp, fr[i], fx[i], fy[i], fo[i]), "query %d (r %.9g, %.9g, %.9g): float %d, double %d",
                  i, (double)fr[i], (double)fx[i], (double)fy[i], fo[i], d);
    /* refusals exactly the double answer; huge queries too (every circle
     * fails by far) */
    const double M = fmax(fabs((double)fr[i]), fmax(fabs((double)fx[i]), fabs((double)fy[i])));
    if (d == RTF_RAYPASS_REFUSED || fo[i] == RTF_RAYPASS_REFUSED || !(M <= 1e6))
      ck_assert_msg(fo[i] == d, "query %d (r %.9g, %.9g, %.9g): float %d, double %d", i, (double)fr[i],
                    (double)fx[i], (double)fy[i], fo[i], d);
    seen[fo[i]]++;
  }
  ck_assert_int_eq(fo[400], RTF_RAYPASS_PASS);
  ck_assert_int_ne(fo[5 + 7 * 1], RTF_RAYPASS_REFUSED); /* r = -0 */
  /* 11 refusals planted (r: 5, px and py: 3 each) */
  ck_assert_int_eq(seen[RTF_RAYPASS_REFUSED], 11);
  ck_assert(seen[RTF_RAYPASS_PASS] > 20 && seen[RTF_RAYPASS_FAIL] > 20);
  for (int i = 0; i < NQ; i++) {
    uint8_t one;
    rtf_raypass_classify_batch_f(rp, 1, fr + i, fx + i, fy + i, &one);
    ck_assert_int_eq(one, fo[i]);
  }
  for (size_t n = 1; n <= 17; n++) {
    uint8_t o2[17];
    rtf_raypass_classify_batch_f(rp, n, fr + 100, fx + 100, fy + 100, o2);
    ck_assert_int_eq(memcmp(o2, fo + 100, n), 0);
  }
  /* halving the stop: the float query follows (on axis at r = 0 the stop,
   * 6.14 mm, binds; 3.5 mm now fails) */
  const float z = 0, y35 = 3.5f;
  uint8_t o1;
  rtf_raypass_classify_batch_f(rp, 1, &z, &z, &y35, &o1);
  ck_assert_int_eq(o1, RTF_RAYPASS_PASS);
  ck_assert_int_eq(rtf_raypass_circles_scale_stop(rp, 0.5, NULL), RTF_OK);
  rtf_raypass_classify_batch_f(rp, 1, &z, &z, &y35, &o1);
  ck_assert_int_eq(o1, RTF_RAYPASS_FAIL);
  rtf_raypass_classify_batch_f(rp, NQ, fr, fx, fy, fo);
  for (int i = 0; i < NQ; i++) ck_assert(tcheck_circles_float_within_rule(rp, fr[i], fx[i], fy[i], fo[i]));
  rtf_raypass_free(rp);
  /* outside the limits: the double query on the widened values, exactly */
  const double bigR[2] = {3e7, 5}, bigs[2] = {0, 0.5}, tinyR[2] = {3e-21, 4e-21}, tinys[2] = {0, 1e-21};
  for (int k = 0; k < 2; k++) {
    ck_assert_int_eq(rtf_raypass_circles_new(2, k ? tinyR : bigR, k ? tinys : bigs, 17, &rp, NULL), RTF_OK);
    /* points in a box about three times the smaller circle, every other
     * one off the binding circle by 1e-9 to 1e-3 of its radius (where
     * float arithmetic would decide otherwise: a subnormal R^2, or float
     * rounding within 1e-7) */
    const double sc = k ? 1e-21 : 1, Rb = k ? tinyR[0] : bigR[1], sb = k ? tinys[0] : bigs[1];
    for (int i = 0; i < NQ; i++) {
      fr[i] = (float)(sc * rmax * rtf_rng_uniform(&g)), fx[i] = (float)(sc * (12 * rtf_rng_uniform(&g) - 6)),
      fy[i] = (float)(sc * (12 * rtf_rng_uniform(&g) - 6));
      if (i % 2) {
        const double th = 2 * M_PI * rtf_rng_uniform(&g),
                     rho = Rb * (1 + (rtf_rng_uniform(&g) < 0.5 ? -1 : 1) * pow(10, -9 + 6 * rtf_rng_uniform(&g)));
        fx[i] = (float)(rho * cos(th)), fy[i] = (float)(fr[i] * sb + rho * sin(th));
      }
    }
    rtf_raypass_classify_batch_f(rp, NQ, fr, fx, fy, fo);
    int pass = 0;
    for (int i = 0; i < NQ; i++) {
      ck_assert_int_eq(fo[i], rtf_raypass_classify(rp, fr[i], fx[i], fy[i]));
      pass += fo[i] == RTF_RAYPASS_PASS;
    }
    ck_assert(pass > 10 && pass < NQ - 10);
    rtf_raypass_free(rp);
  }
}
END_TEST

int main(void) {
  Suite *s = suite_create("circles_float");
  TCase *t = tcase_create("circles_float");
  tcase_set_timeout(t, 300);
  tcase_add_loop_test(t, circles_float_rounding_rule, 0, 2);
  tcase_add_test(t, circles_float_refusals_tails_and_limits);
  suite_add_tcase(s, t);
  return tcheck_run(s);
}
