/* test_nnmask.c: the signed-distance grid of the nearest-neighbour mask
 * against analytic regions (a crescent sliding with field height, a disc
 * shrinking with it), its size bound in memory and as JSON, a file of the
 * earlier sample form against the exact lens, the batched query against the
 * single one, and the pbrt-v4 stand-in. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "lens.h"
#include "model.h"
#include "pbrtview.h"
#include "raypass.h"
#include "raypass_impl.h"
#include "rng.h"
#include "tcheck.h"
#include "trace.h"

/* ---- analytic regions ---- */

/* Signed distance of a region (inside > 0, |value| <= the distance to the
 * edge, exact inside), at height r. */
typedef double (*sdf_fn)(double r, double px, double py);

/* A disc of radius 6 about (0, 0.5 r) less a disc of radius 3 about its top
 * edge: a crescent (not convex, star-shaped about the big disc's centre). */
static double crescent(double r, double px, double py) {
  double cy = 0.5 * r, a = 6 - hypot(px, py - cy), b = hypot(px, py - cy - 6) - 3;
  return fmin(a, b);
}
/* A disc about (0, 2 r) whose radius shrinks from 5 to 2 over r = 0..3. */
static double shrinking(double r, double px, double py) { return 5 - r - hypot(px, py - 2 * r); }
/* A disc about (0, 0.5 r) whose radius shrinks from 8.5 to nothing by
 * r = 3 (8.5 - 2.9 r): the last slice passes nothing, so its interval is
 * a degenerate one (the other slice's region scaled toward it). */
static double closing(double r, double px, double py) { return 8.5 - 2.9 * r - hypot(px, py - 0.5 * r); }
/* A disc about (0, 0.5 r) whose radius 4 + 2 sin(2 r) is not linear in r
 * (interpolating between two heights is not extrapolating from two others:
 * an answer tells which interval a height was read in). */
static double bulging(double r, double px, double py) { return 4 + 2 * sin(2 * r) - hypot(px, py - 0.5 * r); }

typedef struct set {
  rtf_raypass_samples s;
  double *r, *px, *py, *heights, *bx, *by, *bcy;
  uint8_t *pass;
  size_t *hi, *bk;
} set;

/* Polar grid of `rings` rings (18 k points on ring k, the paper's plan) of
 * radius rad about (0, cy(r)) at each height, labelled by f; with nb
 * boundary directions, the boundary bisected along each of them from the
 * centre to 1e-9 mm, as rtf trace does through a lens. */
static void make_set(set *d, size_t nh, const double *heights, size_t rings, double rad, double cy1,
                     sdf_fn f, size_t nb) {
  size_t per = 1;
  for (size_t k = 1; k <= rings; k++) per += 18 * k;
  size_t n = per * nh;
  memset(d, 0, sizeof *d);
  d->r = malloc(n * sizeof(double));
  d->px = malloc(n * sizeof(double));
  d->py = malloc(n * sizeof(double));
  d->pass = malloc(n);
  d->hi = malloc(n * sizeof(size_t));
  d->heights = malloc(nh * sizeof(double));
  d->bx = malloc((nb * nh + 1) * sizeof(double));
  d->by = malloc((nb * nh + 1) * sizeof(double));
  d->bk = malloc((nb * nh + 1) * sizeof(size_t));
  d->bcy = malloc(nh * sizeof(double));
  memcpy(d->heights, heights, nh * sizeof(double));
  size_t i = 0, j = 0;
  for (size_t h = 0; h < nh; h++) {
    double r = heights[h], cy = cy1 * r;
    d->bcy[h] = cy;
    for (size_t k = 0; k <= rings; k++) {
      size_t na = k == 0 ? 1 : 18 * k;
      for (size_t a = 0; a < na; a++) {
        double rho = rad * (double)k / (double)rings, phi = 2 * M_PI * (double)a / (double)na;
        d->r[i] = r;
        d->px[i] = rho * cos(phi);
        d->py[i] = cy + rho * sin(phi);
        d->pass[i] = f(r, d->px[i], d->py[i]) >= 0;
        d->hi[i] = h;
        i++;
      }
    }
    for (size_t q = 0; q < nb; q++) {
      double a = -1 + 2.0 * (double)q / (double)(nb - 1), ux = 1 - fabs(a), uy = a, l = hypot(ux, uy);
      ux /= l, uy /= l;
      double lo = 0, hi = 2 * rad;
      while (hi - lo > 1e-9) {
        double mid = 0.5 * (lo + hi);
        if (f(r, mid * ux, cy + mid * uy) >= 0) lo = mid;
        else hi = mid;
      }
      d->bx[j] = lo * ux, d->by[j] = cy + lo * uy, d->bk[j] = h;
      j++;
    }
  }
  d->s = (rtf_raypass_samples){.n = n, .r = d->r, .px = d->px, .py = d->py, .pass = d->pass,
                               .height_index = d->hi, .nheights = nh, .heights = d->heights,
                               .plane_distance = 17, .nboundary = j, .bpx = d->bx, .bpy = d->by,
                               .bheight_index = d->bk, .bcentre_y = d->bcy};
}

static void free_set(set *d) {
  free(d->r), free(d->px), free(d->py), free(d->pass), free(d->hi), free(d->heights);
  free(d->bx), free(d->by), free(d->bk), free(d->bcy);
}

/* The grid's stated resolution: its larger cell side. */
static double resolution(const rtf_raypass *rp) {
  json_t *j;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_to_json(rp, &j, &e), RTF_OK);
  ck_assert(json_is_number(json_object_get(j, "cellX")) && json_is_number(json_object_get(j, "cellY")));
  double c = fmax(json_number_value(json_object_get(j, "cellX")), json_number_value(json_object_get(j, "cellY")));
  json_decref(j);
  return c;
}

/* Queries on a fine lattice at heights between and at the sampled ones:
 * every point farther than `margin` from the edge is classified right; the
 * points within it are counted (so the check is not empty). */
/* Case i of the batch and float tests, fitted: evenly spaced heights
 * (0), uneven ones (1), and a region closing to nothing at the last
 * height (2: an interval next to a degenerate slice); cases 0 and 1 are
 * the region f. */
static const double case_heights[3][4] = {{0, 1, 2, 3}, {0, 0.7, 2.2, 3}, {0, 1, 2, 3}};
static rtf_raypass *fit_case(int i, sdf_fn f, set *d) {
  make_set(d, 4, case_heights[i], 12, i == 2 ? 9 : 8, 0.5, i == 2 ? closing : f, 65);
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_nnmask, &d->s, NULL, &rp, &e) == RTF_OK, "%s", e.msg);
  return rp;
}

static void check_region(const rtf_raypass *rp, sdf_fn f, double hmax, double cy1, double rad, double margin,
                         size_t *near, size_t *far) {
  *near = *far = 0;
  for (double r = 0.1; r < hmax; r += 0.37)
    for (double x = -rad; x <= rad; x += 0.05)
      for (double y = -rad; y <= rad; y += 0.05) {
        double py = cy1 * r + y, d = f(r, x, py);
        if (fabs(d) < margin) {
          (*near)++;
          continue;
        }
        (*far)++;
        int c = rtf_raypass_classify(rp, r, x, py);
        /* outside: failed, or refused beyond the samples */
        ck_assert_msg(d > 0 ? c == RTF_RAYPASS_PASS : c != RTF_RAYPASS_PASS,
                      "r %g (%g, %g): %d from the edge by %g (resolution margin %g)", r, x, py, c, d, margin);
      }
}

START_TEST(crescent_beyond_resolution) {
  /* heights 1 mm apart; the crescent slides 0.5 mm a height */
  double heights[4] = {0, 1, 2, 3};
  set d;
  make_set(&d, 4, heights, 16, 8, 0.5, crescent, 65);
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_nnmask, &d.s, NULL, &rp, &e) == RTF_OK, "%s", e.msg);
  double c = resolution(rp);
  /* The boundary is known to 1e-9 mm and the shape slides rigidly (the
   * grid's frames follow it): what is left is the bilinear interpolation
   * of the distance near the crescent's two corners, within a cell, and the
   * chords between boundary directions (65 over a half plane: 0.3 mm on
   * the 6 mm disc, a sagitta of 2 um). Beyond 1.5 cells every point is
   * right. */
  size_t near, far;
  check_region(rp, crescent, 3, 0.5, 7.5, 1.5 * c, &near, &far);
  ck_assert(c < 0.5);
  ck_assert_uint_gt(near, 1000);
  ck_assert_uint_gt(far, 100000);
  /* the ellipse covers the bite: the mask's check is not one it would pass */
  rtf_raypass *el;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_ellipse, &d.s, NULL, &el, &e), RTF_OK);
  ck_assert_int_eq(rtf_raypass_pass(el, 1.5, 0, 0.75 + 4.5), 1);
  ck_assert_int_eq(rtf_raypass_pass(rp, 1.5, 0, 0.75 + 4.5), 0);
  rtf_raypass_free(el);
  /* far from every sample: refused; outside the heights: refused */
  ck_assert_int_eq(rtf_raypass_classify(rp, 1.5, 30, 0), RTF_RAYPASS_REFUSED);
  ck_assert_int_eq(rtf_raypass_classify(rp, 3.01, 0, 1.5), RTF_RAYPASS_REFUSED);
  ck_assert(rtf_raypass_max_height(rp) == 3);
  rtf_raypass_free(rp);
  /* without the boundary points: the edge is known only between samples, a
   * ring gap (0.5 mm) apart; beyond a ring gap and 1.5 cells, right */
  d.s.nboundary = 0;
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_nnmask, &d.s, NULL, &rp, &e) == RTF_OK, "%s", e.msg);
  check_region(rp, crescent, 3, 0.5, 7.5, 0.5 + 1.5 * resolution(rp), &near, &far);
  ck_assert_uint_gt(far, 100000);
  rtf_raypass_free(rp);
  free_set(&d);
}
END_TEST

START_TEST(shrinking_disc_between_heights) {
  /* The radius falls 1 mm and the centre climbs 2 mm between heights: the
   * distances of concentric discs interpolate linearly into the disc
   * between, so only the grid's resolution is left (1.5 cells). */
  double heights[4] = {0, 1, 2, 3};
  set d;
  make_set(&d, 4, heights, 16, 7, 2, shrinking, 65);
  rtf_raypass *rp;
  rtf_error e;
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_nnmask, &d.s, NULL, &rp, &e) == RTF_OK, "%s", e.msg);
  size_t near, far;
  check_region(rp, shrinking, 3, 2, 6.5, 1.5 * resolution(rp), &near, &far);
  ck_assert_uint_gt(near, 1000);
  /* bounds hold everything that passes: the disc at r = 1.5 (radius 3.5
   * about y = 3) */
  double box[4];
  ck_assert(rtf_raypass_bounds(rp, 1.5, box));
  ck_assert(box[0] <= -3.5 && box[1] >= 3.5 && box[2] <= 3 - 3.5 && box[3] >= 3 + 3.5);
  /* ... and not much more: the larger neighbour's disc (radius 4, at r = 1)
   * and a cell */
  ck_assert(box[1] < 4 + 2 * resolution(rp));
  rtf_raypass_free(rp);
  free_set(&d);
}
END_TEST

/* ---- size ---- */

static size_t json_bytes(const rtf_raypass *rp, size_t flags) {
  json_t *j;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_to_json(rp, &j, &e), RTF_OK);
  char *t = json_dumps(j, flags | JSON_REAL_PRECISION(17));
  size_t n = strlen(t);
  free(t);
  json_decref(j);
  return n;
}

START_TEST(size_bound) {
  /* experiments/raypass's plan (25 heights x 16 rings), the paper's (51 x
   * 30: 1,000 x more samples than the grid has room for) and 101 heights */
  size_t nhs[3] = {25, 51, 101};
  for (int q = 0; q < 3; q++) {
    size_t nh = nhs[q];
    double *h = malloc(nh * sizeof *h);
    for (size_t k = 0; k < nh; k++) h[k] = 3.0 * (double)k / (double)(nh - 1);
    set d;
    make_set(&d, nh, h, q == 2 ? 6 : q ? 30 : 16, 8, 0.5, crescent, 65);
    rtf_raypass *rp;
    rtf_error e;
    ck_assert_msg(rtf_raypass_fit(&rtf_raypass_nnmask, &d.s, NULL, &rp, &e) == RTF_OK, "%s", e.msg);
    /* 64 KB in memory, and as JSON both compact and as a model file
     * writes it (indented) */
    ck_assert_uint_le(rtf_raypass_size_bytes(rp), 65536);
    ck_assert_uint_le(json_bytes(rp, JSON_COMPACT), 65536);
    ck_assert_uint_le(json_bytes(rp, JSON_INDENT(1)), 65536);
    /* the budget is used, not wasted: at least half of it */
    ck_assert_uint_ge(rtf_raypass_size_bytes(rp), 32768);
    fprintf(stderr, "# %zu heights: %zu bytes in memory, %zu as JSON, resolution %.3g mm\n", nh,
            rtf_raypass_size_bytes(rp), json_bytes(rp, JSON_COMPACT), resolution(rp));
    rtf_raypass_free(rp);
    free_set(&d);
    free(h);
  }
  /* 400 heights: their own numbers leave no room; said so, not exceeded */
  double h[400];
  for (size_t k = 0; k < 400; k++) h[k] = 3.0 * (double)k / 399;
  set d;
  make_set(&d, 400, h, 3, 8, 0.5, crescent, 9);
  rtf_raypass *rp = NULL;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_fit(&rtf_raypass_nnmask, &d.s, NULL, &rp, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "400 heights leave no room"));
  free_set(&d);
}
END_TEST

/* ---- batched queries, JSON ---- */

/* Whether the float answer s of query (r, x, y) keeps the mask's rounding
 * rule (raypass.h): it is the double query's answer on the widened values,
 * or neither refuses and the double query's phi lies within the band of
 * RTF_RAYPASS_MASK_FLOAT_ULPS float ulps of the query's M. */
static int mask_float_within_rule(const rtf_raypass *rp, float r, float x, float y, int s) {
  double phi, M;
  const int d = rtf_nnmask_phi(rp, r, x, y, &phi, &M);
  ck_assert_int_eq(d, rtf_raypass_classify(rp, r, x, y));
  if (s == d) return 1;
  if (s == RTF_RAYPASS_REFUSED || d == RTF_RAYPASS_REFUSED) return 0;
  return fabs(phi) < RTF_RAYPASS_MASK_FLOAT_ULPS * ldexp(M, -24);
}

START_TEST(float_rounding_rule_near_the_boundary) {
  /* Queries drawn near the mask's boundary: per query a height (any, or a
   * sampled one), a passing and a failing point of the double query drawn
   * in the frame, the boundary between them bisected through the double
   * query, and a point off it along the segment by a signed distance
   * log-uniform from 1e-3 to 1e5 float ulps of the query's M. Every float
   * answer must keep the rule (refusals exact): where the float and double
   * answers differ, |phi| of the double query is within the band; and the
   * queries reach well inside and well beyond the band, so that the rule
   * is tried (the float query with its 1 / su 1e-3 too large fails it).
   * Evenly spaced heights, uneven ones, and an interval next to a
   * degenerate slice (the general arithmetic). */
  set d;
  rtf_raypass *rp = fit_case(_i, crescent, &d);
  enum { N = 30000 };
  float *fr = malloc(N * sizeof *fr), *fx = malloc(N * sizeof *fx), *fy = malloc(N * sizeof *fy);
  double *off = malloc(N * sizeof *off);
  uint8_t *fo = malloc(N);
  rtf_rng g;
  rtf_rng_seed(&g, 2027, (uint64_t)_i);
  int n = 0;
  while (n < N) {
    const double r = rtf_rng_uniform(&g) < 0.2 ? case_heights[_i][(int)(4 * rtf_rng_uniform(&g)) & 3]
                                                : 3 * rtf_rng_uniform(&g);
    double ax = 10 * rtf_rng_uniform(&g) - 5, ay = 0.5 * r + 10 * rtf_rng_uniform(&g) - 5;
    double bx = 20 * rtf_rng_uniform(&g) - 10, by = 0.5 * r + 20 * rtf_rng_uniform(&g) - 10;
    if (rtf_raypass_classify(rp, r, ax, ay) != RTF_RAYPASS_PASS || rtf_raypass_classify(rp, r, bx, by) != RTF_RAYPASS_FAIL)
      continue;
    const double len = hypot(bx - ax, by - ay), ux = (bx - ax) / len, uy = (by - ay) / len;
    double a = 0, b = len;
    for (int it = 0; it < 200 && b - a > 1e-15 * len; it++) {
      const double t = 0.5 * (a + b);
      *(rtf_raypass_classify(rp, r, ax + t * ux, ay + t * uy) == RTF_RAYPASS_PASS ? &a : &b) = t;
    }
    double phi, M;
    rtf_nnmask_phi(rp, r, ax + a * ux, ay + a * uy, &phi, &M);
    const double s = (rtf_rng_uniform(&g) < 0.5 ? -1 : 1) * pow(10, -3 + 8 * rtf_rng_uniform(&g));
    const double t = a + s * ldexp(M, -24);
    fr[n] = (float)r, fx[n] = (float)(ax + t * ux), fy[n] = (float)(ay + t * uy);
    off[n] = fabs(s);
    n++;
  }
  rtf_raypass_classify_batch_f(rp, N, fr, fx, fy, fo);
  int differ = 0, near = 0, far = 0;
  for (int i = 0; i < N; i++) {
    ck_assert_msg(mask_float_within_rule(rp, fr[i], fx[i], fy[i], fo[i]),
                  "query %d (r %.9g, %.9g, %.9g, %.3g ulps off the boundary): float %d, double %d outside the band",
                  i, (double)fr[i], (double)fx[i], (double)fy[i], off[i], fo[i],
                  rtf_raypass_classify(rp, fr[i], fx[i], fy[i]));
    differ += fo[i] != rtf_raypass_classify(rp, fr[i], fx[i], fy[i]);
    near += off[i] < 1, far += off[i] > 1e3;
  }
  fprintf(stderr, "# mask float query near the boundary (set %d): %d of %d answers differ from the double query's, "
          "all within the band of %d float ulps\n", _i, differ, N, RTF_RAYPASS_MASK_FLOAT_ULPS);
  /* log-uniform over 8 decades: 3/8 of the offsets below 1 ulp, 2/8 above
   * 1e3 */
  ck_assert_int_gt(near, N / 4);
  ck_assert_int_gt(far, N / 5);
  free(fr), free(fx), free(fy), free(off), free(fo);
  rtf_raypass_free(rp);
  free_set(&d);
}
END_TEST

/* Per-slice numbers of a mask's JSON form (key: "centersY", "refuseRadius"). */
static void mask_numbers(const rtf_raypass *rp, const char *key, double *v, size_t n) {
  json_t *j;
  rtf_error e;
  ck_assert_int_eq(rtf_raypass_to_json(rp, &j, &e), RTF_OK);
  const json_t *a = json_object_get(j, key);
  ck_assert_uint_eq(json_array_size(a), n);
  for (size_t k = 0; k < n; k++) v[k] = json_number_value(json_array_get(a, k));
  json_decref(j);
}

/* f stepped by j floats (toward +inf for j > 0). */
static float float_step(float f, int j) {
  for (; j > 0; j--) f = nextafterf(f, INFINITY);
  for (; j < 0; j++) f = nextafterf(f, -INFINITY);
  return f;
}

START_TEST(float_heights_at_interval_ends) {
  /* The float query refuses heights and finds their intervals by float
   * compares (thresholds made from the double query), and where eight
   * queries share an interval it answers them from one row. Its refusals
   * must stay the double query's on the widened values exactly (raypass.h):
   * heights at and up to three floats about every sampled height (where t
   * reaches 0 or 1 and the centre and refusal radius change hands; below the
   * first and beyond the last, refused), -0 and NAN; points anywhere in and
   * beyond the frame, and the float points about the pass boundary and
   * about the refusal boundary at that height (each bisected through the
   * double query along a direction, then the nine floats about it: the
   * boundary between refused and answered floats is tried to the float).
   * A region whose radius is not linear in the height, so that an interval
   * taken wrongly shows (and one closing to nothing: its degenerate
   * interval's arithmetic). Eight queries of one height at a time
   * (one row for all), then the same queries with the heights of a group
   * straddling the end (each lane its own interval): every answer keeps the
   * rule, refusals exact, and is the same in both layouts and asked
   * alone. */
  set d;
  rtf_raypass *rp = fit_case(_i, bulging, &d);
  double cy[4];
  mask_numbers(rp, "centersY", cy, 4);
  /* the float bounds and thresholds against the double query's own: every
   * float from 64 below each sampled height to 64 above, and 20000 drawn
   * over the heights; answered alike, and where answered in the same
   * interval */
  {
    rtf_rng gi;
    rtf_rng_seed(&gi, 2033, (uint64_t)_i);
    int tried = 0, outside = 0;
    for (int q = 0; q < 4 * 129 + 20000; q++) {
      const float h = q < 4 * 129 ? float_step((float)case_heights[_i][q / 129], q % 129 - 64)
                                  : (float)(3 * rtf_rng_uniform(&gi));
      int okf, okd;
      size_t kf, kd;
      ck_assert_int_eq(rtf_nnmask_float_interval(rp, h, &okf, &kf, &okd, &kd), 0);
      ck_assert_msg(okf == okd, "height %.9g: answered %d in float, %d in double", (double)h, okf, okd);
      if (okd) ck_assert_msg(kf == kd, "height %.9g: interval %zu in float, %zu in double", (double)h, kf, kd);
      tried += okd, outside += !okd;
    }
    ck_assert_int_gt(outside, 100); /* below the first height and beyond the last */
    ck_assert_int_gt(tried, 20000);
  }
  enum { NJ = 9, NR = 64, ND = 48, PER = NR + 2 * 9 * ND, N = 4 * NJ * PER };
  float *fr = malloc(N * sizeof *fr), *fx = malloc(N * sizeof *fx), *fy = malloc(N * sizeof *fy);
  float *sr = malloc(N * sizeof *sr);
  uint8_t *fa = malloc(N), *fb = malloc(N), *bnd = calloc(N, 1);
  rtf_rng g;
  rtf_rng_seed(&g, 2031, (uint64_t)_i);
  int n = 0, about = 0;
  for (int k = 0; k < 4; k++)
    for (int j = 0; j < NJ; j++) {
      /* j = 0 .. 6: three floats below the height to three above; 7: -0
       * (answered as 0); 8: NAN (refused) */
      const float h = j < 7 ? float_step((float)case_heights[_i][k], j - 3) : j == 7 ? -0.0f : NAN;
      const double c = isnan(h) ? 0 : 0.5 * h;
      const int m0 = n;
      for (int q = 0; q < NR; q++, n++)
        fx[n] = (float)(30 * rtf_rng_uniform(&g) - 15), fy[n] = (float)(c + 30 * rtf_rng_uniform(&g) - 15);
      for (int q = 0; q < 2 * ND; q++) {
        /* from the slice's centre (passing there, where the region is not
         * closed) outward to 20 mm (refused), where the height is answered
         * at all: the last point that passes, or the last not refused */
        const int want = q < ND ? RTF_RAYPASS_PASS : RTF_RAYPASS_FAIL;
        const double a = 2 * M_PI * rtf_rng_uniform(&g), ux = cos(a), uy = sin(a), c0 = cy[k];
        const int at0 = rtf_raypass_classify(rp, h, 0, c0);
        if (at0 == RTF_RAYPASS_REFUSED || (want == RTF_RAYPASS_PASS && at0 != RTF_RAYPASS_PASS) ||
            rtf_raypass_classify(rp, h, 20 * ux, c0 + 20 * uy) != RTF_RAYPASS_REFUSED) {
          for (int p = 0; p < 9; p++, n++) fx[n] = 0, fy[n] = (float)c0;
          continue;
        }
        double lo = 0, hi = 20;
        for (int it = 0; it < 80; it++) {
          const double mid = 0.5 * (lo + hi);
          const int ans = rtf_raypass_classify(rp, h, mid * ux, c0 + mid * uy);
          *(want == RTF_RAYPASS_PASS ? (ans == RTF_RAYPASS_PASS ? &lo : &hi)
                                     : (ans == RTF_RAYPASS_REFUSED ? &hi : &lo)) = mid;
        }
        for (int p = 0; p < 9; p++, n++) {
          fx[n] = float_step((float)(lo * ux), p % 3 - 1), fy[n] = float_step((float)(c0 + lo * uy), p / 3 - 1);
          bnd[n] = (uint8_t)(want == RTF_RAYPASS_FAIL);
        }
        about += want == RTF_RAYPASS_FAIL ? 9 : 0;
      }
      for (int q = m0; q < n; q++) {
        fr[q] = h;
        /* the straddling layout: lanes 1 .. 7 of a group one float either
         * side of lane 0's height */
        const int l = (q - m0) % 8;
        sr[q] = j < 7 && l ? float_step(h, l % 2 ? 1 : -1) : h;
      }
    }
  ck_assert_int_eq(n, N);
  rtf_raypass_classify_batch_f(rp, N, fr, fx, fy, fa);
  rtf_raypass_classify_batch_f(rp, N, sr, fx, fy, fb);
  int refused = 0, answered = 0, refused_about = 0, answered_about = 0;
  for (int i = 0; i < N; i++) {
    ck_assert_msg(mask_float_within_rule(rp, fr[i], fx[i], fy[i], fa[i]),
                  "query %d (r %.9g, %.9g, %.9g): float %d, double %d", i, (double)fr[i], (double)fx[i],
                  (double)fy[i], fa[i], rtf_raypass_classify(rp, fr[i], fx[i], fy[i]));
    ck_assert_msg(mask_float_within_rule(rp, sr[i], fx[i], fy[i], fb[i]),
                  "straddling query %d (r %.9g, %.9g, %.9g): float %d, double %d", i, (double)sr[i],
                  (double)fx[i], (double)fy[i], fb[i], rtf_raypass_classify(rp, sr[i], fx[i], fy[i]));
    if (sr[i] == fr[i] || (isnan(sr[i]) && isnan(fr[i]))) ck_assert_int_eq(fa[i], fb[i]);
    uint8_t one;
    rtf_raypass_classify_batch_f(rp, 1, fr + i, fx + i, fy + i, &one);
    ck_assert_int_eq(one, fa[i]);
    rtf_raypass_classify_batch_f(rp, 1, sr + i, fx + i, fy + i, &one);
    ck_assert_int_eq(one, fb[i]);
    const int on = bnd[i];
    refused += fa[i] == RTF_RAYPASS_REFUSED, answered += fa[i] != RTF_RAYPASS_REFUSED;
    refused_about += on && fa[i] == RTF_RAYPASS_REFUSED, answered_about += on && fa[i] != RTF_RAYPASS_REFUSED;
  }
  fprintf(stderr, "# mask float heights at interval ends (set %d): %d refused, %d answered; about the refusal "
          "boundary %d refused, %d answered (%d points)\n", _i, refused, answered, refused_about, answered_about,
          about);
  /* both sides of the refusal boundary are tried: of the nine floats about
   * a boundary point, three to six lie on either side */
  ck_assert_int_gt(refused_about, about / 4);
  ck_assert_int_gt(answered_about, about / 4);
  free(fr), free(fx), free(fy), free(sr), free(fa), free(fb), free(bnd);
  rtf_raypass_free(rp);
  free_set(&d);
}
END_TEST

START_TEST(batch_answers_as_single_queries) {
  /* evenly spaced heights (the interval by one product) and uneven ones
   * (by buckets and compares); then a region closing to nothing at the
   * last height, whose degenerate interval the batch answers by the
   * general arithmetic and the others by its shortcut for regular ones
   * (four queries in a vector mix both) */
  set d;
  rtf_raypass *rp = fit_case(_i, crescent, &d);
  rtf_error e;
  enum { NQ = 4003 }; /* not a multiple of the vector width */
  double *qr = malloc(NQ * sizeof *qr), *qx = malloc(NQ * sizeof *qx), *qy = malloc(NQ * sizeof *qy);
  uint8_t *out = malloc(NQ);
  for (int i = 0; i < NQ; i++) {
    qr[i] = -0.2 + 3.5 * i / NQ; /* below, inside and beyond the heights */
    qx[i] = -12 + 24.0 * ((i * 37) % NQ) / NQ;
    qy[i] = -10 + 22.0 * ((i * 91) % NQ) / NQ;
  }
  qr[3] = 3, qr[4] = 0, qr[7] = 1; /* on sampled heights, the last included */
  qy[5] = NAN, qx[6] = INFINITY, qr[8] = NAN;
  rtf_raypass_classify_batch(rp, NQ, qr, qx, qy, out);
  size_t seen[3] = {0, 0, 0};
  for (int i = 0; i < NQ; i++) {
    ck_assert_int_eq(out[i], rtf_raypass_classify(rp, qr[i], qx[i], qy[i]));
    seen[out[i]]++;
  }
  ck_assert(seen[0] > 100 && seen[1] > 100 && seen[2] > 100);
  /* the float batch keeps the rounding rule of raypass.h against the
   * one-ray query on the float-rounded values (refusals exact), its odd
   * tail and the non-finite inputs included, and an answer does not depend
   * on the queries beside it (the batch against each query asked alone) */
  {
    float *fr = malloc(NQ * sizeof *fr), *fx = malloc(NQ * sizeof *fx), *fy = malloc(NQ * sizeof *fy);
    uint8_t *fo = malloc(NQ);
    for (int i = 0; i < NQ; i++) fr[i] = (float)qr[i], fx[i] = (float)qx[i], fy[i] = (float)qy[i];
    rtf_raypass_classify_batch_f(rp, NQ - 3, fr, fx, fy, fo);
    for (int i = 0; i < NQ - 3; i++) {
      ck_assert_msg(mask_float_within_rule(rp, fr[i], fx[i], fy[i], fo[i]),
                    "query %d (r %.9g, %.9g, %.9g): float %d, double %d", i, (double)fr[i], (double)fx[i],
                    (double)fy[i], fo[i], rtf_raypass_classify(rp, fr[i], fx[i], fy[i]));
      uint8_t one;
      rtf_raypass_classify_batch_f(rp, 1, fr + i, fx + i, fy + i, &one);
      ck_assert_int_eq(one, fo[i]);
    }
    free(fr), free(fx), free(fy), free(fo);
  }
  /* the JSON round trip answers the same, and writes the same text */
  json_t *j;
  ck_assert_int_eq(rtf_raypass_to_json(rp, &j, &e), RTF_OK);
  char *text = json_dumps(j, JSON_COMPACT | JSON_REAL_PRECISION(17));
  rtf_raypass *back;
  ck_assert_int_eq(rtf_raypass_from_json(j, &back, &e), RTF_OK);
  json_t *j2;
  ck_assert_int_eq(rtf_raypass_to_json(back, &j2, &e), RTF_OK);
  char *text2 = json_dumps(j2, JSON_COMPACT | JSON_REAL_PRECISION(17));
  ck_assert_str_eq(text, text2);
  uint8_t *out2 = malloc(NQ);
  rtf_raypass_classify_batch(back, NQ, qr, qx, qy, out2);
  ck_assert_mem_eq(out, out2, NQ);
  /* a damaged grid is refused, naming the key */
  json_object_set_new(j2, "sdf", json_string("AAAA"));
  rtf_raypass *bad = NULL;
  ck_assert_int_eq(rtf_raypass_from_json(j2, &bad, &e), RTF_EPARSE);
  ck_assert_ptr_nonnull(strstr(e.msg, "raypass.sdf"));
  json_object_set_new(j2, "nx", json_integer(2));
  ck_assert_int_eq(rtf_raypass_from_json(j2, &bad, &e), RTF_EPARSE);
  ck_assert_ptr_nonnull(strstr(e.msg, "nx"));
  free(text), free(text2), free(out2);
  json_decref(j), json_decref(j2);
  rtf_raypass_free(back);
  /* the pbrt-v4 stand-in: minimal ellipses fitted to what the mask passes */
  rtf_raypass *pb;
  ck_assert_int_eq(rtf_raypass_pbrt_standin(rp, 3, &pb, &e), RTF_OK);
  ck_assert_ptr_nonnull(pb);
  ck_assert_str_eq(rtf_raypass_method_name(pb), "minimalellipse");
  ck_assert_int_eq(rtf_raypass_pass(pb, 1.5, 0, 0.75 - 3), 1);  /* deep inside */
  ck_assert_int_eq(rtf_raypass_pass(pb, 1.5, 0, 0.75 - 6.5), 0); /* beyond the disc */
  rtf_raypass_free(pb);
  free(qr), free(qx), free(qy), free(out);
  rtf_raypass_free(rp);
  free_set(&d);
}
END_TEST

/* ---- the earlier sample form ---- */

/* tests/data/nnmask-samples-petzval.json: written by the sample-form mask
 * (rtf trace petzval --heights 5 --rings 3 --no-boundary; rtf fit --dense 1
 * --raypass nnmask), its ray-pass plane 17 mm from the input plane at the
 * sensor-side vertex. Loaded, its mask is rebuilt into a grid; rays traced
 * through the lens agree with it wherever the edge is farther than the
 * samples resolve (ring gap: the pupil radius / 3, as 3 rings cover it). */
START_TEST(sample_form_still_loads) {
  rtf_model *m;
  rtf_error e;
  ck_assert_msg(rtf_model_load(tcheck_srcpath("tests/data/nnmask-samples-petzval.json"), &m, &e) == RTF_OK, "%s",
                e.msg);
  const rtf_raypass *rp = m->wl[0].raypass;
  ck_assert_ptr_nonnull(rp);
  ck_assert_str_eq(rtf_raypass_method_name(rp), "nnmask");
  ck_assert_uint_le(rtf_raypass_size_bytes(rp), 65536);
  rtf_lens *lens;
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_lens_load("petzval", &lens, &e), RTF_OK);
  rtf_output front = {.kind = RTF_OUTPUT_FRONT};
  ck_assert_int_eq(rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, &front, &tr, &e), RTF_OK);
  double D = rtf_raypass_plane_distance(rp), zin = -m->planeoffsetinput, H = rtf_raypass_max_height(rp);
  fprintf(stderr, "# sample form: plane %g mm, last height %g mm, %zu bytes\n", D, H, rtf_raypass_size_bytes(rp));
  ck_assert(D == 17 && H > 10);
  size_t agree = 0, checked = 0;
  for (double r = 0; r <= H * 0.76; r += H / 8) {
    double box[4];
    ck_assert(rtf_raypass_bounds(rp, r, box));
    double g = 0.4 * (box[1] - box[0]) / 3; /* most of a ring gap */
    for (double x = box[0] - 2; x <= box[1] + 2; x += 0.25)
      for (double y = box[2] - 2; y <= box[3] + 2; y += 0.25) {
        int lab[9], same = 1;
        for (int q = 0; q < 9; q++) {
          double qx = x + g * (q % 3 - 1), qy = y + g * (q / 3 - 1);
          double v[3] = {qx, qy - r, D}, len = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
          rtf_ray in = {{0, r, zin}, {v[0] / len, v[1] / len, v[2] / len}}, out;
          lab[q] = rtf_tracer_trace(tr, &in, &out, NULL) == RTF_RAY_PASS;
          same &= lab[q] == lab[0];
        }
        if (!same) continue; /* near the edge */
        int c = rtf_raypass_classify(rp, r, x, y);
        if (c == RTF_RAYPASS_REFUSED) continue; /* beyond the samples */
        checked++;
        agree += (c == RTF_RAYPASS_PASS) == lab[4];
      }
  }
  ck_assert_uint_gt(checked, 500);
  /* every point a ring gap from the edge agrees */
  ck_assert_uint_eq(agree, checked);
  rtf_tracer_free(tr);
  rtf_lens_free(lens);
  rtf_model_free(m);
}
END_TEST

int main(void) {
  Suite *s = suite_create("nnmask");
  TCase *t = tcase_create("grid");
  tcase_set_timeout(t, 300);
  tcase_add_test(t, crescent_beyond_resolution);
  tcase_add_test(t, shrinking_disc_between_heights);
  tcase_add_test(t, size_bound);
  tcase_add_loop_test(t, batch_answers_as_single_queries, 0, 3);
  tcase_add_loop_test(t, float_rounding_rule_near_the_boundary, 0, 3);
  tcase_add_loop_test(t, float_heights_at_interval_ends, 0, 3);
  tcase_add_test(t, sample_form_still_loads);
  suite_add_tcase(s, t);
  return tcheck_run(s);
}
