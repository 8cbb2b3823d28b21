/* test_probe.c: the beam search and the per-thread block loop (probe_impl.h).
 * The beam is checked against a closed form: an ideal thin lens of aperture
 * radius A at z = 0 passes a ray from the film point f exactly when it crosses
 * z = 0 inside the aperture, so on a plane a distance s in front of the film
 * (film distance D) the beam is the disc of radius A s / D about
 * f (1 - s / D): as narrow as one likes close to the film. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "camera.h"
#include "probe_impl.h"
#include "rtf.h"
#include "tcheck.h"

enum { D = 50 };
static const tcheck_thin lens = {50, 5};

static rtf_mapper thin_mapper(void) {
  rtf_mapper m = {.map = tcheck_thin_map, .ctx = &lens, .aperture_radius = 5};
  return m;
}

/* The beam's disc on the plane z from the film point f (closed form). */
static void beam_disc(const double f[3], double z, double *cx, double *cy, double *rho) {
  double s = z - f[2], D0 = -f[2];
  *cx = f[0] * (1 - s / D0);
  *cy = f[1] * (1 - s / D0);
  *rho = lens.A * s / D0;
}

/* Lattice centres of the k-cell lattice over [-R, R]^2 inside the disc,
 * counted directly. */
static size_t centres_in_disc(double R, size_t k, double cx, double cy, double rho) {
  size_t n = 0;
  for (size_t a = 0; a < k; a++)
    for (size_t c = 0; c < k; c++) {
      double x = -R + 2 * R / (double)k * ((double)a + 0.5), y = -R + 2 * R / (double)k * ((double)c + 0.5);
      n += hypot(x - cx, y - cy) < rho;
    }
  return n;
}

static void search(const rtf_mapper *m, const double f[3], double z, double R, rtf_beam_opts o, rtf_beam *b) {
  rtf_mapblock bl;
  rtf_error err;
  ck_assert_int_eq(rtf_mapblock_init(&bl, m, &err), RTF_OK);
  ck_assert_msg(rtf_beam_search(&bl, f, z, R, &o, b, &err) == RTF_OK, "%s", err.msg);
  ck_assert_uint_eq(bl.n, 0);
  rtf_mapblock_free(&bl);
}

/* A beam 0.1 mm across, off the axis, where the 64-cell lattice's cell is
 * 0.19 mm: the coarse grid sees at most a cell of it, the search goes on to
 * the whole square eight times finer, and finds the disc there. */
START_TEST(narrow_beam_found_on_the_finer_lattice) {
  rtf_mapper m = thin_mapper();
  const double f[3] = {1.3, -0.7, -D}, z = -D + 0.5, R = 6;
  double cx, cy, rho;
  beam_disc(f, z, &cx, &cy, &rho);
  ck_assert(fabs(rho - 0.05) < 1e-12);
  rtf_beam b;
  search(&m, f, z, R, (rtf_beam_opts){64, 4, 1, 1, 0, NULL}, &b);
  ck_assert_int_eq(b.level, 1);
  const double cell = 2 * R / 512;
  ck_assert_double_eq_tol(b.cell, cell, 1e-15);
  /* Every fine lattice centre in the disc, counted directly (one either way
   * for a centre within rounding of the rim). */
  size_t want = centres_in_disc(R, 512, cx, cy, rho);
  ck_assert_msg(want >= 10 && labs((long)b.hits - (long)want) <= 1, "hits %zu, disc holds %zu", b.hits, want);
  /* The box of the centres lies inside the disc's and within a cell and a
   * little of its edges (a column a cell from the rim may hold no centre; the
   * next one does: cell^2 / (8 rho) beyond that). */
  const double slack = cell + cell * cell / (8 * rho) + 1e-12;
  ck_assert(b.box[0] >= cx - rho && b.box[0] <= cx - rho + slack);
  ck_assert(b.box[1] <= cx + rho && b.box[1] >= cx + rho - slack);
  ck_assert(b.box[2] >= cy - rho && b.box[2] <= cy - rho + slack);
  ck_assert(b.box[3] <= cy + rho && b.box[3] >= cy + rho - slack);
  ck_assert(b.rmax <= hypot(cx, cy) + rho && b.rmax >= hypot(cx, cy) + rho - slack);
  ck_assert_uint_eq(b.rays, 64 * 64 + 512 * 512);
}
END_TEST

/* A beam the coarse lattice sees in a few cells: the next level probes only
 * those cells and two around them, and finds exactly the cells the whole
 * finer lattice finds, at a fraction of its rays. */
START_TEST(few_hits_refine_about_them) {
  rtf_mapper m = thin_mapper();
  const double f[3] = {-2.5, 1.1, -D}, z = -D + 3, R = 6;
  double cx, cy, rho;
  beam_disc(f, z, &cx, &cy, &rho); /* radius 0.3 mm: about 8 cells of 0.19 mm */
  rtf_beam coarse, zoom, whole;
  search(&m, f, z, R, (rtf_beam_opts){64, 1, 0, 0, 0, NULL}, &coarse);
  ck_assert(coarse.hits > 0 && coarse.hits < 16);
  search(&m, f, z, R, (rtf_beam_opts){64, 16, 1, 1, 0, NULL}, &zoom);
  search(&m, f, z, R, (rtf_beam_opts){512, 1, 0, 0, 0, NULL}, &whole);
  ck_assert_int_eq(zoom.level, 1);
  ck_assert_uint_eq(zoom.hits, whole.hits);
  ck_assert(zoom.hits > 100); /* pi (0.3 / 0.0234)^2 = 516 */
  /* the fine level's box is the whole fine lattice's (the coarse centres
   * lie inside it or beyond it by about a fine cell at most) */
  for (int q = 0; q < 4; q++) ck_assert(fabs(zoom.box[q] - whole.box[q]) < 2 * whole.cell);
  ck_assert(zoom.rays < 64 * 64 + 512 * 512 / 20);
}
END_TEST

/* Beyond whole_levels a dark level searches only a window about the axis:
 * an on-axis beam narrower than the 8x cell is found there at level 2, an
 * off-axis one is not (the cost of the window). */
START_TEST(dark_levels_beyond_whole_search_about_the_axis) {
  rtf_mapper m = thin_mapper();
  const double R = 6, z = -D + 0.05; /* beam radius 0.005 mm: under the 8x cell of 0.023 mm */
  const double on[3] = {0, 0, -D}, off[3] = {1.2, 0, -D};
  rtf_beam b;
  search(&m, on, z, R, (rtf_beam_opts){64, 1, 2, 0, 0, NULL}, &b);
  ck_assert_int_eq(b.level, 2);
  ck_assert(b.hits > 0);
  ck_assert(b.rmax < 0.005);
  ck_assert_uint_eq(b.rays, 3 * 64 * 64); /* three g x g lattices */
  search(&m, off, z, R, (rtf_beam_opts){64, 1, 2, 0, 0, NULL}, &b);
  ck_assert_uint_eq(b.hits, 0);
  ck_assert(b.box[0] > b.box[1] && b.rmax == 0);
}
END_TEST

/* A hint (where a neighbouring film point's beam was) leads the first dark
 * level to a finer lattice over it, where the window about the axis sees
 * nothing; a hint away from the beam finds nothing. */
START_TEST(hint_leads_to_an_off_axis_beam) {
  rtf_mapper m = thin_mapper();
  const double R = 6, z = -D + 0.5, f[3] = {1.3, -0.7, -D};
  double cx, cy, rho;
  beam_disc(f, z, &cx, &cy, &rho);
  /* the beam of a film point 0.1 mm nearer the axis, as a hint */
  const double near[4] = {cx - 0.1 - rho, cx - 0.1 + rho, cy - rho, cy + rho};
  rtf_beam b;
  search(&m, f, z, R, (rtf_beam_opts){64, 1, 1, 0, 0, NULL}, &b);
  ck_assert_uint_eq(b.hits, 0);
  search(&m, f, z, R, (rtf_beam_opts){64, 1, 1, 0, 0, near}, &b);
  ck_assert_int_eq(b.level, 1);
  ck_assert_uint_eq(b.hits, centres_in_disc(R, 512, cx, cy, rho));
  ck_assert(b.rays < 64 * 64 + 64 * 64); /* the hint and 16 fine cells around it */
  const double away[4] = {-3, -2.5, 2, 2.5};
  search(&m, f, z, R, (rtf_beam_opts){64, 1, 1, 0, 0, away}, &b);
  ck_assert_uint_eq(b.hits, 0);
  const double outside[4] = {7, 8, 0, 1}; /* beyond the square: nothing probed there */
  search(&m, f, z, R, (rtf_beam_opts){64, 1, 1, 0, 0, outside}, &b);
  ck_assert_uint_eq(b.rays, 64 * 64);
}
END_TEST

/* A yes/no question stops at the first block with a passing ray; a beam
 * outside the square is dark at every level. */
START_TEST(first_hit_and_dark) {
  rtf_mapper m = thin_mapper();
  const double f[3] = {0, 0, -D};
  rtf_beam b;
  search(&m, f, 0, 6, (rtf_beam_opts){64, 1, 1, 1, 1, NULL}, &b);
  ck_assert(b.hits >= 1 && b.rays <= RTF_MAPPER_BATCH * ((64 * 64 / 2) / RTF_MAPPER_BATCH + 1));
  const double far[3] = {40, 0, -D}; /* its beam at z = -D + 1 is about x = 39.2 */
  search(&m, far, -D + 1, 6, (rtf_beam_opts){16, 1, 1, 1, 0, NULL}, &b);
  ck_assert_uint_eq(b.hits, 0);
  ck_assert_uint_eq(b.rays, 16 * 16 + 128 * 128);
  ck_assert(b.box[0] > b.box[1] && b.rmax == 0);
}
END_TEST

START_TEST(bad_options) {
  rtf_mapper m = thin_mapper();
  rtf_mapblock bl;
  rtf_error err;
  ck_assert_int_eq(rtf_mapblock_init(&bl, &m, &err), RTF_OK);
  const double f[3] = {0, 0, -D};
  rtf_beam b;
  const rtf_beam_opts bad[] = {{0, 1, 0, 0, 0, NULL}, {5000, 1, 0, 0, 0, NULL}, {8, 1, 4, 0, 0, NULL}, {8, 1, 1, 2, 0, NULL}, {8, 1, -1, 0, 0, NULL}};
  for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
    ck_assert_int_eq(rtf_beam_search(&bl, f, 0, 6, &bad[i], &b, &err), RTF_EINVAL);
    ck_assert(strstr(err.msg, "beam: grid") != NULL);
    ck_assert_int_eq(rtf_beam_search(&bl, f, 0, 6, &bad[i], &b, NULL), RTF_EINVAL);
  }
  const rtf_beam_opts ok = {8, 1, 0, 0, 0, NULL};
  ck_assert_int_eq(rtf_beam_search(&bl, f, 0, 6, NULL, &b, NULL), RTF_EINVAL);
  ck_assert_int_eq(rtf_beam_search(&bl, f, -D, 6, &ok, &b, &err), RTF_EINVAL); /* plane at the film */
  ck_assert(strstr(err.msg, "from the film point") != NULL);
  ck_assert_int_eq(rtf_beam_search(&bl, f, 0, 0, &ok, &b, &err), RTF_EINVAL);
  ck_assert_int_eq(rtf_beam_search(&bl, f, 0, NAN, &ok, &b, &err), RTF_EINVAL);
  ck_assert(b.hits == 0 && b.box[0] > b.box[1]);
  rtf_mapblock_free(&bl);
}
END_TEST

/* rtf_mapblock_for runs every item once, each with an empty block of the
 * mapper; when the blocks cannot be allocated it says so once and runs
 * nothing. */
typedef struct items {
  int *seen;
  const rtf_mapper *m;
  int bad;
} items;

static void item(void *ctx, rtf_mapblock *b, size_t i) {
  items *c = ctx;
  if (b->n != 0 || b->m != c->m) c->bad = 1;
  const double o[3] = {0, 0, -D}, d[3] = {0, 0, 1};
  rtf_mapblock_push(b, o, d);
  rtf_mapblock_run(b);
  c->seen[i] += b->pass[0];
  b->n = 0;
}

START_TEST(mapblock_for_items_and_out_of_memory) {
  rtf_mapper m = thin_mapper();
  enum { N = 1000 };
  int seen[N] = {0};
  items c = {seen, &m, 0};
  rtf_error err;
  ck_assert_int_eq(rtf_mapblock_for(&m, N, item, &c, &err), RTF_OK);
  for (int i = 0; i < N; i++) ck_assert_int_eq(seen[i], 1);
  ck_assert_int_eq(c.bad, 0);
  memset(seen, 0, sizeof seen);
  rtf_alloc_fail_after(0);
  int st = rtf_mapblock_for(&m, N, item, &c, &err);
  rtf_alloc_fail_after(-1);
  ck_assert_int_eq(st, RTF_ENOMEM);
  ck_assert(strstr(err.msg, "out of memory") != NULL);
  for (int i = 0; i < N; i++) ck_assert_int_eq(seen[i], 0);
  rtf_alloc_fail_after(0);
  st = rtf_mapblock_for(&m, N, item, &c, NULL);
  rtf_alloc_fail_after(-1);
  ck_assert_int_eq(st, RTF_ENOMEM);
  /* and through the pupil bounds that use it, with dark radii to search
   * again (the aperture plane close to the film, as below): every failed
   * allocation is RTF_ENOMEM with nothing built, until none fails */
  m.aperture_z = -D + 0.5;
  const rtf_pupil_opts po = {16, 64, 3};
  long k = 0;
  for (;; k++) {
    ck_assert(k < 200);
    rtf_pupil *p = (rtf_pupil *)&st;
    rtf_alloc_fail_after(k);
    st = rtf_pupil_new(&m, D, 3, &po, &p, &err);
    rtf_alloc_fail_after(-1);
    if (st == RTF_OK) {
      rtf_pupil_free(p);
      break;
    }
    ck_assert_int_eq(st, RTF_ENOMEM);
    ck_assert_ptr_null(p);
    ck_assert(strstr(err.msg, "pupil: out of memory") != NULL);
  }
  ck_assert(k >= 6); /* the pupil, its boxes, two work arrays, a block, the second pass's */
}
END_TEST

/* The pupil bounds hold the beam of every film radius they cover: an
 * aperture plane 0.5 mm in front of the film sees the thin lens's beam as a
 * disc 0.1 mm across about f (1 - 0.5 / 50), on the axis narrower than the
 * 64-cell grid's cell of 0.23 mm (found on the finer square about the
 * axis), and its box grown by a cell and a half of the grid that found it
 * holds the disc. */
START_TEST(pupil_holds_the_axial_beam) {
  rtf_mapper m = thin_mapper();
  m.aperture_z = -D + 0.5;
  rtf_pupil *p;
  rtf_error err;
  rtf_pupil_opts po = {16, 64, 3};
  ck_assert_int_eq(rtf_pupil_new(&m, D, 0.2, &po, &p, &err), RTF_OK);
  /* a few film points of the first interval: the whole disc inside the box
   * (u, v at 0 and 1 give its corners) */
  for (int k = 0; k < 3; k++) {
    double fx = 0.2 / 16 * k / 2, q0[3], q1[3];
    double area = rtf_pupil_sample(p, fx, 0, 0, 0, q0);
    ck_assert(area > 0);
    rtf_pupil_sample(p, fx, 0, 1, 1, q1);
    double cx = fx * (1 - 0.5 / D), rho = 0.05;
    ck_assert(q0[0] <= cx - rho && q1[0] >= cx + rho);
    ck_assert(q0[1] <= -rho && q1[1] >= rho);
    ck_assert_double_eq(q0[2], m.aperture_z);
    /* and the box is no wider than the disc and three of the fine cells
     * (2 x 7.5 / 8 / 64 mm = 0.029 mm) each way */
    ck_assert(q1[0] - q0[0] < 2 * rho + 2 * 3 * 0.0293 + 0.2 / 16);
  }
  rtf_pupil_free(p);
}
END_TEST

/* Off the axis the same beam is narrower than the coarse cell everywhere
 * (its grid's centres lie 0.117 mm from the axis line, the beam 0.05 mm
 * wide), and the squares about the axis do not reach it: the second pass
 * finds it beside the lit radii near the axis and walks out from there, so
 * every film radius up to 3 mm gets a box that holds its beam. */
START_TEST(pupil_follows_the_beam_off_axis) {
  rtf_mapper m = thin_mapper();
  m.aperture_z = -D + 0.5;
  rtf_pupil *p;
  rtf_error err;
  rtf_pupil_opts po = {16, 64, 3};
  const double rmax = 3;
  ck_assert_int_eq(rtf_pupil_new(&m, D, rmax, &po, &p, &err), RTF_OK);
  for (int i = 0; i < 16; i++)
    for (int k = 0; k < 3; k++) {
      double fx = rmax / 16 * (i + k / 2.0), q0[3], q1[3];
      if (k == 2) fx = nextafter(fx, 0); /* the interval's own end */
      ck_assert_msg(rtf_pupil_sample(p, fx, 0, 0, 0, q0) > 0, "film radius %g mm dark", fx);
      rtf_pupil_sample(p, fx, 0, 1, 1, q1);
      double cx = fx * (1 - 0.5 / D), rho = 0.05;
      ck_assert_msg(q0[0] <= cx - rho && q1[0] >= cx + rho && q0[1] <= -rho && q1[1] >= rho,
                    "film radius %g: box [%g, %g] x [%g, %g], beam %g +- %g", fx, q0[0], q1[0], q0[1], q1[1], cx, rho);
    }
  rtf_pupil_free(p);
}
END_TEST

int main(void) {
  Suite *s = suite_create("probe");
  TCase *t = tcase_create("probe");
  tcase_add_test(t, narrow_beam_found_on_the_finer_lattice);
  tcase_add_test(t, few_hits_refine_about_them);
  tcase_add_test(t, dark_levels_beyond_whole_search_about_the_axis);
  tcase_add_test(t, hint_leads_to_an_off_axis_beam);
  tcase_add_test(t, first_hit_and_dark);
  tcase_add_test(t, bad_options);
  tcase_add_test(t, mapblock_for_items_and_out_of_memory);
  tcase_add_test(t, pupil_holds_the_axial_beam);
  tcase_add_test(t, pupil_follows_the_beam_off_axis);
  suite_add_tcase(s, t);
  return tcheck_run(s);
}
