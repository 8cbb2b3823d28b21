/* test_model.c: pbrt-v4 raytransfer JSON round trips, the paper's own files
 * judged against the exact lens, models fitted from data sets, and the
 * symmetries a model must keep. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <dirent.h>
#include <unistd.h>

#include "alloc.h"
#include "build.h"
#include "evaluate.h"
#include "model.h"
#include "raypass_impl.h"
#include "rtf.h"
#include "tcheck.h"

static rtf_model *load_ref(const char *name) {
  rtf_model *m = NULL;
  rtf_error e;
  int st = rtf_model_load(tcheck_reference(name), &m, &e);
  ck_assert_msg(st == RTF_OK, "%s", e.msg);
  return m;
}

static rtf_lens *lens(const char *name) {
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_load(name, &L, &e) == RTF_OK, "%s", e.msg);
  return L;
}

static const char *refs[] = {"rtf-json/dgauss28deg-zemax-poly5-raytransfer.json",
                             "rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json"};

/* A nearest-neighbour mask fitted to what the ellipses of rp pass: at
 * every other position, a polar grid of 16 rings (18 k points on ring k)
 * out to 1.4 times the larger radius about the ellipse's centre, labelled
 * by the ellipses' own answer (two-class samples, no boundary points). */
static rtf_raypass *mask_from_ellipses(const rtf_raypass *rp) {
  json_t *o;
  rtf_error e;
  ck_assert_msg(rtf_raypass_to_json(rp, &o, &e) == RTF_OK, "%s", e.msg);
  json_t *pos = json_object_get(o, "positions"), *rx = json_object_get(o, "radiiX"),
         *ry = json_object_get(o, "radiiY"), *cy = json_object_get(o, "centersY");
  ck_assert(pos && rx && ry && cy);
  enum { RINGS = 16 };
  size_t per = 1;
  for (size_t k = 1; k <= RINGS; k++) per += 18 * k;
  const size_t np = json_array_size(pos), nh = (np + 1) / 2;
  double *r = malloc(nh * per * sizeof *r), *px = malloc(nh * per * sizeof *px),
         *py = malloc(nh * per * sizeof *py), *h = malloc(nh * sizeof *h);
  uint8_t *pass = malloc(nh * per);
  size_t *hi = malloc(nh * per * sizeof *hi), n = 0;
  for (size_t q = 0; q < nh; q++) {
    const size_t k = 2 * q < np ? 2 * q : np - 1;
    const double rk = json_number_value(json_array_get(pos, k)), c = json_number_value(json_array_get(cy, k));
    const double rad = 1.4 * fmax(json_number_value(json_array_get(rx, k)), json_number_value(json_array_get(ry, k)));
    h[q] = rk;
    for (size_t ring = 0; ring <= RINGS; ring++)
      for (size_t a = 0, na = ring ? 18 * ring : 1; a < na; a++) {
        const double rho = rad * (double)ring / RINGS, phi = 2 * M_PI * (double)a / (double)na;
        r[n] = rk, px[n] = rho * cos(phi), py[n] = c + rho * sin(phi), hi[n] = q;
        pass[n] = rtf_raypass_classify(rp, rk, px[n], py[n]) == RTF_RAYPASS_PASS;
        n++;
      }
  }
  json_decref(o);
  const rtf_raypass_samples s = {.n = n, .r = r, .px = px, .py = py, .pass = pass, .height_index = hi,
                                 .nheights = nh, .heights = h, .plane_distance = rtf_raypass_plane_distance(rp)};
  rtf_raypass *out;
  ck_assert_msg(rtf_raypass_fit(&rtf_raypass_nnmask, &s, NULL, &out, &e) == RTF_OK, "%s", e.msg);
  free(r), free(px), free(py), free(h), free(pass), free(hi);
  return out;
}

/* Model i of the batch tests: the two reference files (ellipses, circles),
 * then the first with a radial ray-pass function in place of its ellipses,
 * then with a mask fitted to them, then with none (every ray in the domain
 * goes on: the batch's pass without a query). */
enum { NMODELS = 5 };
static rtf_model *load_model(int i) {
  rtf_model *m = load_ref(refs[i == 1 || i == 4]);
  if (i == 2 || i == 3) {
    rtf_raypass *rp = i == 2 ? tcheck_radial_from_ellipses(m->wl[0].raypass, 17) : mask_from_ellipses(m->wl[0].raypass);
    rtf_raypass_free(m->wl[0].raypass);
    m->wl[0].raypass = rp;
  }
  if (i == 4) {
    rtf_raypass_free(m->wl[0].raypass);
    m->wl[0].raypass = NULL;
  }
  return m;
}

START_TEST(reference_files_round_trip) {
  rtf_model *m = load_ref(refs[_i]);
  ck_assert_uint_eq(m->nwl, 1);
  ck_assert_ptr_nonnull(m->wl[0].raypass);
  char path[] = "/tmp/rtf-model-XXXXXX";
  int fd = mkstemp(path);
  ck_assert_int_ge(fd, 0);
  rtf_error e;
  ck_assert_int_eq(rtf_model_save(m, path, &e), RTF_OK);
  rtf_model *b;
  ck_assert_int_eq(rtf_model_load(path, &b, &e), RTF_OK);
  /* Bit for bit: every coefficient, exponent, plane and ray-pass parameter. */
  ck_assert(m->thickness == b->thickness && m->planeoffsetinput == b->planeoffsetinput &&
            m->planeoffsetoutput == b->planeoffsetoutput);
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    ck_assert_int_eq(m->wl[0].present[k], b->wl[0].present[k]);
    const rtf_poly *p = &m->wl[0].poly[k], *q = &b->wl[0].poly[k];
    ck_assert_uint_eq(p->terms.n, q->terms.n);
    for (size_t i = 0; i < p->terms.n; i++) {
      ck_assert(memcmp(&p->coeff[i], &q->coeff[i], sizeof(double)) == 0);
      ck_assert(p->terms.a[i] == q->terms.a[i] && p->terms.b[i] == q->terms.b[i] &&
                p->terms.c[i] == q->terms.c[i]);
    }
  }
  json_t *ja, *jb;
  ck_assert_int_eq(rtf_model_to_json(m, &ja, &e), RTF_OK);
  ck_assert_int_eq(rtf_model_to_json(b, &jb, &e), RTF_OK);
  ck_assert(json_equal(ja, jb));
  json_decref(ja);
  json_decref(jb);
  unlink(path);
  close(fd);
  rtf_model_free(m);
  rtf_model_free(b);
}
END_TEST

START_TEST(reference_files_against_exact_lens) {
  /* Independent computations give an RMS position error of about 5 um for the
   * Double Gauss degree-5 file and 0.6 um for the Petzval degree-8 file (the
   * files were fitted to Zemax rays), with about 1 % pass/fail disagreement.
   * Bounds at 1.5x those: a wrong convention (planes, offsets, rotation,
   * units, sequential semantics) gives errors of millimetres. */
  const char *lensname[] = {"dgauss28deg", "petzval"};
  const double bound_um[] = {7.5, 0.9};
  rtf_model *m = load_ref(refs[_i]);
  rtf_lens *L = lens(lensname[_i]);
  rtf_eval_options o;
  rtf_eval_options_default(&o);
  rtf_eval_result r;
  rtf_error e;
  ck_assert_int_eq(rtf_eval_lens(m, L, &o, &r, &e), RTF_OK);
  ck_assert_uint_gt(r.both_pass, 500);
  ck_assert_msg(r.position_um.rms < bound_um[_i], "rms %g um", r.position_um.rms);
  ck_assert_msg(r.position_um.rms > 0.1 * bound_um[_i], "rms %g um: too good to be a fit", r.position_um.rms);
  double disagree = (double)(r.fp + r.fn) / (double)(r.tp + r.fn);
  ck_assert_msg(disagree < 0.05, "pass/fail disagreement %g of passing rays", disagree);
  rtf_lens_free(L);
  rtf_model_free(m);
}
END_TEST

START_TEST(apply_is_rotation_invariant) {
  /* Rotating the input ray about the axis rotates the output ray (the model
   * is evaluated in the rotated frame): to rounding. */
  rtf_model *m = load_ref(refs[0]);
  rtf_ray in = {{1.0, 2.0, 0}, {0.02, -0.05, 0}}, out, o2;
  in.d[2] = sqrt(1 - in.d[0] * in.d[0] - in.d[1] * in.d[1]);
  ck_assert_int_eq(rtf_model_apply(m, 0, &in, &out), RTF_MODEL_PASS);
  for (double phi = 0.3; phi < 6.3; phi += 1.1) {
    double c = cos(phi), s = sin(phi);
    rtf_ray r = {{c * in.o[0] - s * in.o[1], s * in.o[0] + c * in.o[1], in.o[2]},
                 {c * in.d[0] - s * in.d[1], s * in.d[0] + c * in.d[1], in.d[2]}};
    ck_assert_int_eq(rtf_model_apply(m, 0, &r, &o2), RTF_MODEL_PASS);
    ck_assert_double_eq_tol(o2.o[0], c * out.o[0] - s * out.o[1], 1e-10);
    ck_assert_double_eq_tol(o2.o[1], s * out.o[0] + c * out.o[1], 1e-10);
    ck_assert_double_eq_tol(o2.d[2], out.d[2], 1e-13);
  }
  /* A ray heading away from the lens is refused, not extrapolated. */
  rtf_ray back = {{0, 1, 0}, {0, 0, -1}};
  ck_assert_int_eq(rtf_model_apply(m, 0, &back, &out), RTF_MODEL_BACKWARD);
  rtf_model_free(m);
}
END_TEST

START_TEST(paraxial_focus_from_the_model_alone) {
  /* The Double Gauss file's linear terms against the prescription: the paper
   * puts the film 67.768 mm behind the lens for an object at 1 m. The file
   * was fitted over the whole field, so its linear terms are not exactly the
   * paraxial ones: 0.05 mm (0.07 %) is what such a fit can hold. */
  rtf_model *m = load_ref(refs[0]);
  double film;
  rtf_error e;
  ck_assert_int_eq(rtf_model_focus(m, 0, 1000, &film, &e), RTF_OK);
  ck_assert_double_eq_tol(film, 67.768, 0.05);
  ck_assert_int_eq(rtf_model_focus(m, 0, INFINITY, &film, &e), RTF_OK);
  ck_assert_double_eq_tol(film, 57.523, 0.05);
  rtf_model_free(m);
}
END_TEST

START_TEST(batch_equals_scalar) {
  rtf_model *m = load_model(_i);
  enum { N = 300 };
  static double a[6][N], b[6][N], ws[20 * N];
  uint8_t st[N];
  rtf_rng g;
  rtf_rng_seed(&g, 3, 0);
  for (int i = 0; i < N; i++) {
    a[0][i] = 0;
    a[1][i] = 15 * rtf_rng_uniform(&g);
    a[2][i] = -m->planeoffsetinput;
    a[3][i] = 0.3 * (rtf_rng_uniform(&g) - 0.5);
    a[4][i] = 0.3 * (rtf_rng_uniform(&g) - 0.5);
    a[5][i] = sqrt(1 - a[3][i] * a[3][i] - a[4][i] * a[4][i]);
  }
  ck_assert_uint_le(rtf_model_workspace_size(N), 20 * N);
  rtf_raybatch in = {N, a[0], a[1], a[2], a[3], a[4], a[5]}, out = {N, b[0], b[1], b[2], b[3], b[4], b[5]};
  rtf_model_apply_batch(m, 0, &in, &out, st, ws);
  int npass = 0;
  for (int i = 0; i < N; i++) {
    rtf_ray r = {{a[0][i], a[1][i], a[2][i]}, {a[3][i], a[4][i], a[5][i]}}, o;
    int s = rtf_model_apply(m, 0, &r, &o);
    ck_assert_int_eq(st[i], s);
    if (s) continue;
    npass++;
    /* Same arithmetic, grouped for vectorisation: 1e-9 mm. */
    ck_assert_double_eq_tol(b[0][i], o.o[0], 1e-9);
    ck_assert_double_eq_tol(b[1][i], o.o[1], 1e-9);
    ck_assert_double_eq_tol(b[4][i], o.d[1], 1e-12);
  }
  ck_assert_int_gt(npass, 10);
  /* In place (in and out one batch, as the header allows): the same bits. */
  static double c[6][N];
  uint8_t st2[N];
  memcpy(c, a, sizeof c);
  rtf_raybatch io = {N, c[0], c[1], c[2], c[3], c[4], c[5]};
  rtf_model_apply_batch(m, 0, &io, &io, st2, ws);
  for (int i = 0; i < N; i++) {
    ck_assert_int_eq(st2[i], st[i]);
    if (st[i]) continue;
    for (int k = 0; k < 6; k++) ck_assert_double_eq(c[k][i], b[k][i]);
  }
  rtf_model_free(m);
}
END_TEST

START_TEST(batch_status_and_outputs_per_ray) {
  /* Every status at once, over several blocks and a tail that is no multiple
   * of the vector width (1001 rays), and a batch of 3 (scalar code only):
   * heights beyond the fitted domain, directions outside it, rays heading
   * away, NAN. Batched and single-ray status must agree exactly (the
   * arithmetic outside the polynomials is the same, operation for
   * operation), outputs of passing rays to the rounding of the polynomials
   * (1e-9 mm, 1e-12 in direction, as batch_equals_scalar), and every output
   * of a ray that does not pass is NAN. */
  rtf_model *m = load_model(_i);
  m->domain.max_height = 12;
  m->domain.dx[0] = -0.2, m->domain.dx[1] = 0.2;
  m->domain.dy[0] = -0.25, m->domain.dy[1] = 0.2;
  enum { N = 1001 };
  static double a[6][N], b[6][N];
  double *ws = malloc(rtf_model_workspace_size(N) * sizeof *ws);
  uint8_t st[N];
  rtf_rng g;
  rtf_rng_seed(&g, 31, 0);
  for (int i = 0; i < N; i++) {
    double ang = 2 * M_PI * rtf_rng_uniform(&g), h = 14 * rtf_rng_uniform(&g);
    a[0][i] = h * cos(ang);
    a[1][i] = h * sin(ang);
    a[2][i] = -m->planeoffsetinput - 3 * rtf_rng_uniform(&g);
    a[3][i] = 0.5 * (rtf_rng_uniform(&g) - 0.5);
    a[4][i] = 0.5 * (rtf_rng_uniform(&g) - 0.5);
    a[5][i] = sqrt(1 - a[3][i] * a[3][i] - a[4][i] * a[4][i]);
    if (i % 17 == 3) a[5][i] = -a[5][i]; /* backward */
    if (i % 53 == 7) a[0][i] = NAN;
  }
  int seen[4] = {0};
  for (int pass = 0; pass < 2; pass++) {
    const size_t n = pass ? 3 : N;
    rtf_raybatch in = {n, a[0], a[1], a[2], a[3], a[4], a[5]};
    rtf_raybatch out = {n, b[0], b[1], b[2], b[3], b[4], b[5]};
    rtf_model_apply_batch(m, 0, &in, &out, st, ws);
    for (size_t i = 0; i < n; i++) {
      rtf_ray r = {{a[0][i], a[1][i], a[2][i]}, {a[3][i], a[4][i], a[5][i]}}, o;
      int s = rtf_model_apply(m, 0, &r, &o);
      ck_assert_msg(st[i] == s, "ray %zu: batch %d, single %d", i, st[i], s);
      seen[s]++;
      if (s != RTF_MODEL_PASS) {
        for (int k = 0; k < 6; k++)
          ck_assert_msg(isnan(b[k][i]), "ray %zu of %zu, status %d: output %d is %g", i, n, s, k, b[k][i]);
        continue;
      }
      for (int k = 0; k < 3; k++) ck_assert_double_eq_tol(b[k][i], o.o[k], 1e-9);
      for (int k = 0; k < 3; k++) ck_assert_double_eq_tol(b[3 + k][i], o.d[k], 1e-12);
    }
  }
  /* each status occurs (vignetted only where there is a ray-pass
   * function), or the test proves little */
  for (int s = 0; s < 4; s++)
    if (s != RTF_MODEL_VIGNETTED || m->wl[0].raypass)
      ck_assert_msg(seen[s] > 10, "status %d seen %d times", s, seen[s]);
  free(ws);
  rtf_model_free(m);
}
END_TEST

START_TEST(batch_status_of_far_and_nonfinite_queries) {
  /* With the domain's bounds unknown (NAN bounds never refuse), rays whose
   * ray-pass query is far or not finite reach the query itself: heights
   * far beyond its last one, crossings at +-inf or NAN (a direction nearly
   * in the input plane, or one with an infinite or NAN component), an
   * origin at +-inf or NAN. The batched status must be rtf_model_apply's
   * for every one (the batch folds some refusals into the query's test),
   * over all four lanes' places in a vector and a scalar tail. */
  rtf_model *m = load_model(_i);
  const rtf_model_domain d = m->domain;
  m->domain.max_height = NAN;
  m->domain.dx[0] = m->domain.dx[1] = m->domain.dy[0] = m->domain.dy[1] = NAN;
  const double zin = -m->planeoffsetinput;
  const double odd[][6] = {
      {0, 1, zin, 0.1, 0.2, 1e-300},     {0, 1, zin, 0.1, -0.2, 5e-324},     {0, 1e200, zin, 0, 0.1, 0.99},
      {1e9, 0, zin, 0, 0, 1},            {0, INFINITY, zin, 0, 0.1, 0.99},   {NAN, 1, zin, 0, 0.1, 0.99},
      {0, 1, zin, INFINITY, 0.1, 0.5},   {0, 1, zin, 0.1, -INFINITY, 0.5},   {0, 1, zin, NAN, 0.1, 0.9},
      {0, 1, zin, 0.1, 0.1, INFINITY},   {0, 1, zin, 1e300, 0, 1e-10},       {0, 0, zin, 0.05, 0.05, 0.99},
      {0, 0.5, zin, 0.02, 0.03, 0.999},  {0, 1, zin - 1, 0.01, 0.2, 0.97},   {-0.3, 0.4, zin, 0.01, -0.02, 0.999}};
  /* then rays up to twice the fitted height in directions up to twice the
   * fitted box: heights beyond the ray-pass function's last one whose
   * crossing may still lie inside its last shape */
  enum { NODD = sizeof odd / sizeof odd[0], NFAR = 2000, N = 4 * NODD + NFAR + 3 };
  static double a[6][N], b[6][N];
  double *ws = malloc(rtf_model_workspace_size(N) * sizeof *ws);
  uint8_t st[N];
  /* each odd ray at every lane of a vector: ray i is odd[(i / 4 + i) % NODD] */
  for (int i = 0; i < 4 * NODD; i++)
    for (int k = 0; k < 6; k++) a[k][i] = odd[(i / 4 + i) % NODD][k];
  rtf_rng g;
  rtf_rng_seed(&g, 47, 0);
  /* (the paper's files state no domain: 20 mm and directions to 0.4) */
  const double hm = isfinite(d.max_height) ? d.max_height : 20;
  const double bx0 = isfinite(d.dx[0]) ? d.dx[0] : -0.4, bx1 = isfinite(d.dx[1]) ? d.dx[1] : 0.4;
  const double by0 = isfinite(d.dy[0]) ? d.dy[0] : -0.4, by1 = isfinite(d.dy[1]) ? d.dy[1] : 0.4;
  for (int i = 4 * NODD; i < N; i++) {
    const double dx = 2 * (bx0 + (bx1 - bx0) * rtf_rng_uniform(&g));
    const double dy = 2 * (by0 + (by1 - by0) * rtf_rng_uniform(&g));
    a[0][i] = 0, a[1][i] = 2 * hm * rtf_rng_uniform(&g), a[2][i] = zin;
    a[3][i] = dx, a[4][i] = dy, a[5][i] = sqrt(fmax(0, 1 - dx * dx - dy * dy));
  }
  rtf_raybatch in = {N, a[0], a[1], a[2], a[3], a[4], a[5]};
  rtf_raybatch out = {N, b[0], b[1], b[2], b[3], b[4], b[5]};
  rtf_model_apply_batch(m, 0, &in, &out, st, ws);
  int passed = 0;
  for (int i = 0; i < N; i++) {
    rtf_ray r = {{a[0][i], a[1][i], a[2][i]}, {a[3][i], a[4][i], a[5][i]}}, o;
    const int s = rtf_model_apply(m, 0, &r, &o);
    ck_assert_msg(st[i] == s, "ray %d: batch %d, single %d", i, st[i], s);
    passed += s == RTF_MODEL_PASS;
  }
  /* some pass, so the statuses compared are not all one refusal */
  ck_assert_int_gt(passed, 10);
  free(ws);
  rtf_model_free(m);
}
END_TEST

START_TEST(generated_polynomials_in_the_model) {
  /* The Petzval file's own polynomials as generated C, compiled here and set
   * on the model: apply_batch gives what the built-in evaluator gives (to
   * rounding: the built-in may contract multiply-adds, this build does not),
   * with the same statuses. The Double Gauss file's code is refused on the
   * Petzval model, which keeps the function it had; set_poly and NULL go
   * back to the built-in evaluator. */
  rtf_model *pz = load_ref(refs[1]), *dg = load_ref(refs[0]);
  void *hp, *hd;
  void *sp = tcheck_generated(pz->wl[0].ev, "petzval_fn", 0, "-std=c99 -O2", &hp);
  void *sd = tcheck_generated(dg->wl[0].ev, "dgauss_fn", 0, "-std=c99 -O2", &hd);
  rtf_poly_batch_fn fp, fd;
  memcpy(&fp, &sp, sizeof sp);
  memcpy(&fd, &sd, sizeof sd);
  rtf_error e;
  ck_assert_msg(rtf_model_set_poly_fn(pz, 0, fp, &e) == RTF_OK, "%s", e.msg);
  ck_assert_int_eq(rtf_model_set_poly_fn(pz, 0, fd, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "written for another model"));
  ck_assert_int_eq(rtf_model_set_poly_fn(pz, 1, fp, &e), RTF_EINVAL);
  ck_assert(pz->wl[0].polyfn == fp);
  enum { N = 301 };
  static double a[6][N], b[6][N], c[6][N], ws[20 * N];
  uint8_t st[N], st2[N];
  rtf_rng g;
  rtf_rng_seed(&g, 8, 0);
  for (int i = 0; i < N; i++) {
    a[0][i] = 2 * (rtf_rng_uniform(&g) - 0.5);
    a[1][i] = 5 * rtf_rng_uniform(&g);
    a[2][i] = -pz->planeoffsetinput;
    a[3][i] = 0.3 * (rtf_rng_uniform(&g) - 0.5);
    a[4][i] = 0.3 * (rtf_rng_uniform(&g) - 0.5);
    a[5][i] = sqrt(1 - a[3][i] * a[3][i] - a[4][i] * a[4][i]);
  }
  rtf_raybatch in = {N, a[0], a[1], a[2], a[3], a[4], a[5]};
  rtf_raybatch ob = {N, b[0], b[1], b[2], b[3], b[4], b[5]}, oc = {N, c[0], c[1], c[2], c[3], c[4], c[5]};
  rtf_model_apply_batch(pz, 0, &in, &ob, st, ws);
  ck_assert_int_eq(rtf_model_set_poly_fn(pz, 0, NULL, &e), RTF_OK);
  rtf_model_apply_batch(pz, 0, &in, &oc, st2, ws);
  int npass = 0;
  for (int i = 0; i < N; i++) {
    ck_assert_int_eq(st[i], st2[i]);
    if (st[i]) continue;
    npass++;
    /* rounding of a degree-8 sum of mm-sized terms: far below 1e-9 mm */
    for (int k = 0; k < 3; k++) ck_assert_double_eq_tol(b[k][i], c[k][i], 1e-9);
    for (int k = 3; k < 6; k++) ck_assert_double_eq_tol(b[k][i], c[k][i], 1e-12);
  }
  ck_assert_int_gt(npass, 50);
  ck_assert_int_eq(rtf_model_set_poly_fn(pz, 0, fp, &e), RTF_OK);
  ck_assert_int_eq(rtf_model_set_poly(pz, 0, RTF_OUT_X, &pz->wl[0].poly[RTF_OUT_X], &e), RTF_OK);
  ck_assert(pz->wl[0].polyfn == NULL);
  tcheck_generated_close(hp);
  tcheck_generated_close(hd);
  rtf_model_free(pz);
  rtf_model_free(dg);
}
END_TEST

START_TEST(float_model_against_double) {
  /* rtf_model_apply_batch_f against the double batch on the same rays
   * (rounded to float): statuses agree except for rays whose float inputs
   * land on the other side of an edge (under 1 % of random rays: the
   * pupil edge is a line, float rounding moves it by ~1e-6 mm); positions of
   * rays both pass agree to float rounding of the polynomials (about 30
   * mm-sized terms x 2^-24, some 2e-5 mm: 1e-4 mm), directions to 1e-5;
   * outputs of rays that do not pass are NAN (a passing ray whose
   * direction is refused too: the model without a ray-pass function meets
   * some); batches of 1001 (several blocks, a tail) and 3 give the same
   * answers ray for ray. Models 0, 1 and 4 of load_model. */
  rtf_model *m = load_model(_i == 2 ? 4 : _i);
  enum { N = 1001 };
  static double a[6][N], b[6][N];
  static float fa[6][N], fb[6][N], fc[6][N];
  double *ws = malloc(rtf_model_workspace_size(N) * sizeof *ws);
  float *wsf = malloc(rtf_model_workspace_size_f(N) * sizeof *wsf);
  uint8_t st[N], sf[N], s3[3];
  rtf_rng g;
  rtf_rng_seed(&g, 41, 0);
  for (int i = 0; i < N; i++) {
    double ang = 2 * M_PI * rtf_rng_uniform(&g), h = 8 * rtf_rng_uniform(&g);
    fa[0][i] = (float)(h * cos(ang));
    fa[1][i] = (float)(h * sin(ang));
    fa[2][i] = (float)-m->planeoffsetinput;
    fa[3][i] = (float)(0.4 * (rtf_rng_uniform(&g) - 0.5));
    fa[4][i] = (float)(0.4 * (rtf_rng_uniform(&g) - 0.5));
    fa[5][i] = sqrtf(1 - fa[3][i] * fa[3][i] - fa[4][i] * fa[4][i]);
    if (i % 23 == 11) { /* steep (|d| 0.99): the polynomials give no unit direction */
      fa[3][i] = 0.7f, fa[4][i] = -0.7f;
      fa[5][i] = sqrtf(1 - fa[3][i] * fa[3][i] - fa[4][i] * fa[4][i]);
    }
    if (i % 29 == 5) fa[5][i] = -fa[5][i]; /* backward */
    for (int k = 0; k < 6; k++) a[k][i] = fa[k][i];
  }
  rtf_raybatch in = {N, a[0], a[1], a[2], a[3], a[4], a[5]}, out = {N, b[0], b[1], b[2], b[3], b[4], b[5]};
  rtf_raybatch_f fi = {N, fa[0], fa[1], fa[2], fa[3], fa[4], fa[5]};
  rtf_raybatch_f fo = {N, fb[0], fb[1], fb[2], fb[3], fb[4], fb[5]};
  rtf_model_apply_batch(m, 0, &in, &out, st, ws);
  rtf_model_apply_batch_f(m, 0, &fi, &fo, sf, wsf);
  int differ = 0, both = 0, back = 0, refused = 0;
  for (int i = 0; i < N; i++) {
    refused += st[i] == RTF_MODEL_REFUSED;
    if (st[i] == RTF_MODEL_BACKWARD) {
      back++;
      ck_assert_int_eq(sf[i], RTF_MODEL_BACKWARD);
    }
    if (sf[i] != st[i]) {
      differ++;
      continue;
    }
    if (sf[i] != RTF_MODEL_PASS) {
      for (int k = 0; k < 6; k++) ck_assert(isnan(fb[k][i]));
      continue;
    }
    both++;
    for (int k = 0; k < 3; k++) ck_assert_double_eq_tol(fb[k][i], b[k][i], 1e-4);
    for (int k = 3; k < 6; k++) ck_assert_double_eq_tol(fb[k][i], b[k][i], 1e-5);
  }
  ck_assert_int_le(differ, N / 100);
  ck_assert_int_gt(both, 200);
  ck_assert_int_gt(back, 20);
  /* the file has no fitted domain: without a ray-pass function, every
   * refusal is a direction the polynomials give no unit vector for */
  if (!m->wl[0].raypass) ck_assert_int_gt(refused, 5);
  /* a batch of 3 (only a tail) answers as the long batch */
  rtf_raybatch_f f3 = {3, fa[0], fa[1], fa[2], fa[3], fa[4], fa[5]};
  rtf_raybatch_f o3 = {3, fc[0], fc[1], fc[2], fc[3], fc[4], fc[5]};
  rtf_model_apply_batch_f(m, 0, &f3, &o3, s3, wsf);
  for (int i = 0; i < 3; i++) {
    ck_assert_int_eq(s3[i], sf[i]);
    for (int k = 0; k < 6; k++)
      ck_assert(fc[k][i] == fb[k][i] || (isnan(fc[k][i]) && isnan(fb[k][i])));
  }
  free(ws), free(wsf);
  rtf_model_free(m);
}
END_TEST

/* Files in folder dir whose name ends in suffix. */
static int count_files(const char *dir, const char *suffix) {
  DIR *d = opendir(dir);
  ck_assert_ptr_nonnull(d);
  int n = 0;
  struct dirent *e;
  while ((e = readdir(d))) {
    size_t l = strlen(e->d_name), k = strlen(suffix);
    n += l >= k && strcmp(e->d_name + l - k, suffix) == 0;
  }
  closedir(d);
  return n;
}

START_TEST(compiled_polynomials_cached_and_fallback) {
  /* rtf_model_compile: the Petzval file's polynomials built by the C
   * compiler at run time give what the built-in evaluator gives (rounding of
   * fused multiply-adds: 1e-9 mm, 1e-12 in direction, as
   * generated_polynomials_in_the_model) with the same statuses; a second
   * model finds the object in the cache (no new object); a damaged object is
   * rebuilt; without a compiler the model stays on the built-in evaluator
   * and says why; a cache folder that cannot exist is an I/O error. */
  char dir[] = "/tmp/rtf-test-compile-XXXXXX";
  ck_assert_ptr_nonnull(mkdtemp(dir));
  rtf_model *pz = load_ref(refs[1]), *p2 = load_ref(refs[1]);
  rtf_error e;
  size_t nc = 99;
  ck_assert_msg(rtf_model_compile(pz, dir, &nc, &e) == RTF_OK, "%s", e.msg);
  ck_assert_uint_eq(nc, 1);
  ck_assert_ptr_nonnull(pz->wl[0].polyfn);
  ck_assert_int_eq(count_files(dir, ".so"), 1);
  ck_assert_int_eq(count_files(dir, ".c"), 0); /* the source is not kept */
  enum { N = 301 };
  static double a[6][N], b[6][N], c[6][N], ws[20 * N];
  uint8_t st[N], st2[N];
  rtf_rng g;
  rtf_rng_seed(&g, 8, 0);
  for (int i = 0; i < N; i++) {
    a[0][i] = 2 * (rtf_rng_uniform(&g) - 0.5);
    a[1][i] = 5 * rtf_rng_uniform(&g);
    a[2][i] = -pz->planeoffsetinput;
    a[3][i] = 0.3 * (rtf_rng_uniform(&g) - 0.5);
    a[4][i] = 0.3 * (rtf_rng_uniform(&g) - 0.5);
    a[5][i] = sqrt(1 - a[3][i] * a[3][i] - a[4][i] * a[4][i]);
  }
  rtf_raybatch in = {N, a[0], a[1], a[2], a[3], a[4], a[5]};
  rtf_raybatch ob = {N, b[0], b[1], b[2], b[3], b[4], b[5]}, oc = {N, c[0], c[1], c[2], c[3], c[4], c[5]};
  rtf_model_apply_batch(pz, 0, &in, &ob, st, ws);
  rtf_model_apply_batch(p2, 0, &in, &oc, st2, ws); /* built-in */
  int npass = 0;
  for (int i = 0; i < N; i++) {
    ck_assert_int_eq(st[i], st2[i]);
    if (st[i]) continue;
    npass++;
    for (int k = 0; k < 3; k++) ck_assert_double_eq_tol(b[k][i], c[k][i], 1e-9);
    for (int k = 3; k < 6; k++) ck_assert_double_eq_tol(b[k][i], c[k][i], 1e-12);
  }
  ck_assert_int_gt(npass, 50);
  /* a cache hit: the same object, nothing new */
  ck_assert_msg(rtf_model_compile(p2, dir, &nc, &e) == RTF_OK, "%s", e.msg);
  ck_assert_ptr_nonnull(p2->wl[0].polyfn);
  ck_assert_int_eq(count_files(dir, ".so"), 1);
  /* a damaged object is rebuilt (after the models using it are gone) */
  rtf_model_free(pz);
  rtf_model_free(p2);
  DIR *d = opendir(dir);
  struct dirent *de;
  char so[512] = "";
  while ((de = readdir(d)))
    if (strstr(de->d_name, ".so")) snprintf(so, sizeof so, "%s/%s", dir, de->d_name);
  closedir(d);
  FILE *f = fopen(so, "w");
  ck_assert_ptr_nonnull(f);
  fputs("not an object", f);
  fclose(f);
  pz = load_ref(refs[1]);
  ck_assert_msg(rtf_model_compile(pz, dir, &nc, &e) == RTF_OK, "%s", e.msg);
  ck_assert_ptr_nonnull(pz->wl[0].polyfn);
  rtf_model_free(pz);
  /* no compiler: the built-in evaluator stays */
  const char *old = getenv("RTF_CC");
  char *keep = old ? strdup(old) : NULL;
  setenv("RTF_CC", "/nonexistent/raytransfer-cc", 1);
  rtf_model *dg = load_ref(refs[0]);
  ck_assert_int_eq(rtf_model_compile(dg, dir, &nc, &e), RTF_EUNSUPPORTED);
  ck_assert_uint_eq(nc, 0);
  ck_assert_ptr_nonnull(strstr(e.msg, "built-in evaluator"));
  ck_assert_ptr_null(dg->wl[0].polyfn);
  rtf_model_apply_batch(dg, 0, &in, &ob, st, ws); /* and still works */
  if (keep) setenv("RTF_CC", keep, 1), free(keep);
  else unsetenv("RTF_CC");
  /* a cache folder below a regular file cannot be made */
  char bad[600];
  snprintf(bad, sizeof bad, "%s/sub", so);
  ck_assert_int_eq(rtf_model_compile(dg, bad, &nc, &e), RTF_EIO);
  ck_assert_ptr_nonnull(strstr(e.msg, "cache folder"));
  rtf_model_free(dg);
  /* clean up */
  d = opendir(dir);
  while ((de = readdir(d)))
    if (de->d_name[0] != '.') {
      char p[600];
      snprintf(p, sizeof p, "%s/%s", dir, de->d_name);
      unlink(p);
    }
  closedir(d);
  ck_assert_int_eq(rmdir(dir), 0);
}
END_TEST

/* A small data set of the Double Gauss (the paper's plan, scaled down). */
static rtf_raydata *small_set(const char *name, size_t heights, size_t rings) {
  rtf_lens *L = lens(name);
  rtf_tracer *tr;
  rtf_error e;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, &e), RTF_OK);
  rtf_raydata_plan p;
  rtf_raydata_plan_default(&p);
  p.heights = heights;
  p.rings = rings;
  rtf_raydata *rd;
  ck_assert_msg(rtf_raydata_generate(tr, &p, &rd, &e) == RTF_OK, "%s", e.msg);
  rtf_tracer_free(tr);
  /* The data set refers to the lens only by name; the lens itself is gone. */
  rtf_lens_free(L);
  return rd;
}

START_TEST(fit_dense_and_sparse_from_data) {
  rtf_raydata *rd = small_set("dgauss28deg", 21, 12);
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.degree = 7;
  rtf_model *dense, *sparse;
  rtf_build_report rep;
  rtf_error e;
  const rtf_raydata *sets[1] = {rd};
  ck_assert_msg(rtf_build_model(sets, 1, &o, &dense, &rep, &e) == RTF_OK, "%s", e.msg);
  /* The parity set at degree 7: 30 terms for out x, 40 for out y. */
  ck_assert_uint_eq(dense->wl[0].poly[RTF_OUT_X].terms.n, 30);
  ck_assert_uint_eq(dense->wl[0].poly[RTF_OUT_Y].terms.n, 40);
  o.method = RTF_BUILD_SPARSE_OLS;
  o.terms = 25;
  o.max_degree = 11;
  o.holdout_every = 0;
  ck_assert_msg(rtf_build_model(sets, 1, &o, &sparse, &rep, &e) == RTF_OK, "%s", e.msg);
  /* A k-term budget without early stopping gives exactly k terms per output. */
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if (sparse->wl[0].present[k]) ck_assert_uint_eq(sparse->wl[0].poly[k].terms.n, 25);
  rtf_lens *L = lens("dgauss28deg");
  rtf_eval_result rdn, rsp;
  ck_assert_int_eq(rtf_eval_lens(dense, L, NULL, &rdn, &e), RTF_OK);
  ck_assert_int_eq(rtf_eval_lens(sparse, L, NULL, &rsp, &e), RTF_OK);
  /* Held-out rays (random, off the training grid): a degree-7 parity fit of
   * the Double Gauss lands within a micron or so (about 0.7 um on the paper's
   * data set); 5 um allows for the smaller grid here. */
  ck_assert_msg(rdn.position_um.rms < 5, "dense rms %g", rdn.position_um.rms);
  ck_assert_msg(rsp.position_um.rms < 10, "sparse rms %g", rsp.position_um.rms);
  /* Refusal outside the fitted domain: a height beyond it. */
  rtf_ray far = {{0, 2 * dense->domain.max_height, 0}, {0, 0, 1}}, out;
  ck_assert_int_eq(rtf_model_apply(dense, 0, &far, &out), RTF_MODEL_REFUSED);
  /* Saved and reloaded, the fitted model keeps its domain and provenance. */
  char path[] = "/tmp/rtf-fit-XXXXXX";
  int fd = mkstemp(path);
  ck_assert_int_eq(rtf_model_save(sparse, path, &e), RTF_OK);
  rtf_model *back;
  ck_assert_int_eq(rtf_model_load(path, &back, &e), RTF_OK);
  ck_assert(back->domain.max_height == sparse->domain.max_height);
  ck_assert_str_eq(json_string_value(json_object_get(json_object_get(back->extension, "fit"), "method")),
                   "sparse-ols");
  unlink(path);
  close(fd);
  rtf_model_free(back);
  rtf_lens_free(L);
  rtf_model_free(dense);
  rtf_model_free(sparse);
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(refine_lowers_landing_error) {
  /* A degree-5 fit leaves microns of landing error at 1 m; refining the same
   * terms against landing points there must lower it on field heights the
   * refinement did not see, and never raise the training objective. */
  rtf_raydata *rd = small_set("dgauss28deg", 21, 10);
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.degree = 5;
  o.refine_distances[0] = 1000;
  o.nrefine = 1;
  const rtf_raydata *sets[1] = {rd};
  rtf_model *m;
  rtf_build_report rep;
  rtf_error e;
  ck_assert_msg(rtf_build_model(sets, 1, &o, &m, &rep, &e) == RTF_OK, "%s", e.msg);
  ck_assert(rep.refine_after_um <= rep.refine_before_um);
  ck_assert_msg(rep.refine_heldout_after_um < rep.refine_heldout_before_um, "%g -> %g",
                rep.refine_heldout_before_um, rep.refine_heldout_after_um);
  ck_assert(rep.refine_before_um > 1); /* degree 5 really leaves something to gain */
  /* Only coefficients change: the term sets are the fit's. */
  ck_assert_uint_eq(m->wl[0].poly[RTF_OUT_X].terms.n, 14);
  rtf_model_free(m);
  rtf_raydata_free(rd);
}
END_TEST

typedef struct pathcheck {
  const rtf_model *single;
  size_t calls;
  double worst;
} pathcheck;

static int on_path(void *user, size_t budget, const rtf_model *m, const rtf_build_report *rep) {
  pathcheck *pc = user;
  (void)rep;
  pc->calls++;
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if (m->wl[0].present[k]) ck_assert_uint_eq(m->wl[0].poly[k].terms.n, budget);
  if (budget != 15) return 0;
  /* Same terms as the one-budget fit; the same least squares solution up to
   * rounding (compressed triangle vs a fresh QR: 1e-6 of the coefficient scale
   * is far above rounding and far below any real difference). */
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    if (!m->wl[0].present[k]) continue;
    const rtf_poly *p = &m->wl[0].poly[k], *q = &pc->single->wl[0].poly[k];
    ck_assert_uint_eq(p->terms.n, q->terms.n);
    for (size_t i = 0; i < p->terms.n; i++) {
      long j = rtf_terms_find(&q->terms, p->terms.a[i], p->terms.b[i], p->terms.c[i]);
      ck_assert_int_ge(j, 0);
      /* Compare values, not coefficients: at the data's half-ranges. */
      double v1 = rtf_poly_eval(p, 10, 0.1, 0.1), v2 = rtf_poly_eval(q, 10, 0.1, 0.1);
      pc->worst = fmax(pc->worst, fabs(v1 - v2) / (fabs(v2) + 1e-12));
    }
  }
  return 0;
}

START_TEST(sparse_path_equals_single_fits) {
  rtf_raydata *rd = small_set("dgauss28deg", 15, 8);
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.method = RTF_BUILD_SPARSE_OMP;
  o.max_degree = 9;
  o.terms = 15;
  o.holdout_every = 0;
  const rtf_raydata *sets[1] = {rd};
  rtf_model *single;
  rtf_error e;
  ck_assert_msg(rtf_build_model(sets, 1, &o, &single, NULL, &e) == RTF_OK, "%s", e.msg);
  pathcheck pc = {single, 0, 0};
  const size_t budgets[] = {5, 10, 15, 20};
  ck_assert_msg(rtf_build_sparse_path(rd, &o, budgets, 4, on_path, &pc, &e) == RTF_OK, "%s", e.msg);
  ck_assert_uint_eq(pc.calls, 4);
  ck_assert_msg(pc.worst < 1e-6, "worst relative difference %g", pc.worst);
  rtf_model_free(single);
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(allocate_matches_brute_force) {
  /* rtf_build_allocate against enumeration of every choice of counts, on
   * random non-increasing paths of 1..3 outputs: the same fewest total, and
   * the same verdict when nothing meets the limit. */
  rtf_rng g;
  rtf_rng_seed(&g, 41, 0);
  for (int round = 0; round < 300; round++) {
    size_t ng = 1 + (size_t)round % 3, len[3];
    double p[3][8];
    const double *pp[3] = {p[0], p[1], p[2]};
    for (size_t i = 0; i < ng; i++) {
      len[i] = 1 + (size_t)(rtf_rng_uniform(&g) * 8);
      double v = 1 + rtf_rng_uniform(&g);
      for (size_t j = 0; j < len[i]; j++) p[i][j] = v *= 0.3 + 0.7 * rtf_rng_uniform(&g);
    }
    const double limit = 0.2 + 1.2 * rtf_rng_uniform(&g);
    size_t best = (size_t)-1, c[3] = {1, 1, 1};
    for (c[0] = 1; c[0] <= len[0]; c[0]++)
      for (c[1] = 1; c[1] <= (ng > 1 ? len[1] : 1); c[1]++)
        for (c[2] = 1; c[2] <= (ng > 2 ? len[2] : 1); c[2]++) {
          double ss = 0;
          size_t total = 0;
          for (size_t i = 0; i < ng; i++) ss += p[i][c[i] - 1] * p[i][c[i] - 1], total += c[i];
          if (ss <= limit * limit && total < best) best = total;
        }
    size_t k[3];
    int ok = rtf_build_allocate(ng, pp, len, limit, k);
    ck_assert_int_eq(ok, best != (size_t)-1);
    size_t total = 0;
    double ss = 0;
    for (size_t i = 0; i < ng; i++) {
      ck_assert(k[i] >= 1 && k[i] <= len[i]);
      total += k[i], ss += p[i][k[i] - 1] * p[i][k[i] - 1];
    }
    if (ok) {
      ck_assert_uint_eq(total, best);
      ck_assert_double_le(ss, limit * limit);
    } else {
      for (size_t i = 0; i < ng; i++) ck_assert_uint_eq(k[i], len[i]);
    }
  }
}
END_TEST

START_TEST(joint_tolerance_holds) {
  /* With joint tolerances x and y together, and dx and dy, stay within them
   * as combined training RMS (each output's share pruned to, the shares'
   * squares summing to the tolerance's); the refit on the same rows gives
   * the compressed problem's residual to rounding. */
  rtf_raydata *rd = small_set("dgauss28deg", 15, 8);
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.method = RTF_BUILD_SPARSE_OLS;
  o.max_degree = 9;
  o.terms = 80;
  o.holdout_every = 0;
  o.prune = 0.5;
  o.joint = 1;
  const double tp = 2e-3, td = 1e-5; /* 2 um, 0.01 mrad */
  o.tol_out[RTF_OUT_X] = o.tol_out[RTF_OUT_Y] = tp;
  o.tol_out[RTF_OUT_DX] = o.tol_out[RTF_OUT_DY] = td;
  const rtf_raydata *sets[1] = {rd};
  rtf_model *m;
  rtf_build_report rep;
  rtf_error e;
  ck_assert_msg(rtf_build_model(sets, 1, &o, &m, &rep, &e) == RTF_OK, "%s", e.msg);
  ck_assert_double_le(hypot(rep.train_rms[RTF_OUT_X], rep.train_rms[RTF_OUT_Y]), tp * (1 + 1e-6));
  ck_assert_double_le(hypot(rep.train_rms[RTF_OUT_DX], rep.train_rms[RTF_OUT_DY]), td * (1 + 1e-6));
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if (m->wl[0].present[k]) ck_assert_uint_ge(m->wl[0].poly[k].terms.n, 1);
  rtf_model_free(m);
  rtf_raydata_free(rd);
}
END_TEST

START_TEST(missing_metadata_named) {
  rtf_raydata *rd = small_set("cooke40deg", 5, 4);
  rd->thickness_mm = NAN;
  const rtf_raydata *sets[1] = {rd};
  rtf_model *m;
  rtf_error e;
  ck_assert_int_eq(rtf_build_model(sets, 1, NULL, &m, NULL, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "--thickness"));
  rd->thickness_mm = 17.969;
  rd->wavelength_nm = NAN;
  ck_assert_int_eq(rtf_build_model(sets, 1, NULL, &m, NULL, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "--wavelength"));
  rtf_raydata_free(rd);
}
END_TEST

static const struct {
  const char *json, *msg;
} bad[] = {
    {"", "empty"},
    {"{\"thickness\": 10", "m.json:1:"},
    {"[]", "not a JSON object"},
    {"{\"polynomials\": []}", "missing \"thickness\""},
    {"{\"thickness\": 10, \"polynomials\": []}", "\"polynomials\" missing, empty"},
    {"{\"thickness\": 10, \"polynomials\": [{\"wavelength_nm\": 550, \"poly\": ["
     "{\"outputname\": \"outq\", \"coeff\": 1, \"termr\": 0, \"termdx\": 0, \"termdy\": 0}]}]}",
     "\"outq\" is not one of"},
    {"{\"thickness\": 10, \"polynomials\": [{\"wavelength_nm\": 550, \"poly\": ["
     "{\"outputname\": \"outx\", \"coeff\": [1, 2], \"termr\": [1], \"termdx\": [0], \"termdy\": [0]}]}]}",
     "termr has 1 entries but coeff has 2"},
    {"{\"thickness\": 10, \"polynomials\": [{\"wavelength_nm\": 550, \"poly\": ["
     "{\"outputname\": \"outx\", \"coeff\": [1], \"termr\": [-1], \"termdx\": [0], \"termdy\": [0]}]}]}",
     "poly[0].termr[0]: -1 is not an exponent"},
    {"{\"thickness\": 10, \"polynomials\": [{\"wavelength_nm\": 550, \"poly\": ["
     "{\"outputname\": \"outx\", \"coeff\": [1], \"termr\": [1], \"termdx\": [0], \"termdy\": [0]}]}]}",
     "no \"outy\" polynomial"},
    {"{\"thickness\": -3, \"polynomials\": [{\"wavelength_nm\": 550, \"poly\": []}]}",
     "thickness -3 mm must be positive"},
    /* An empty polynomial loaded as one of no terms before; pbrt-v4 needs one. */
    {"{\"thickness\": 10, \"polynomials\": [{\"wavelength_nm\": 550, \"poly\": ["
     "{\"outputname\": \"outx\", \"coeff\": [], \"termr\": [], \"termdx\": [], \"termdy\": []}]}]}",
     "poly[0].coeff: empty"},
};

/* The paper's Double Gauss file with `edit` applied: the first occurrence of
 * `from` replaced by `to`; parsed from memory. */
static rtf_model *edited_reference(const char *from, const char *to, rtf_error *e) {
  char *text;
  size_t len;
  ck_assert_int_eq(rtf_read_file(tcheck_reference("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"), &text, &len, NULL),
                   RTF_OK);
  char *at = strstr(text, from);
  ck_assert_ptr_nonnull(at);
  size_t lf = strlen(from), lt = strlen(to), pre = (size_t)(at - text);
  char *out = malloc(len - lf + lt + 1);
  ck_assert_ptr_nonnull(out);
  memcpy(out, text, pre);
  memcpy(out + pre, to, lt);
  memcpy(out + pre + lt, at + lf, len - pre - lf + 1);
  rtf_model *m = NULL;
  ck_assert_msg(rtf_model_parse(out, len - lf + lt, "m.json", &m, e) == RTF_OK, "%s", e->msg);
  free(out);
  rtf_free(text);
  return m;
}

START_TEST(unknown_keys_warn_with_the_nearest) {
  rtf_error e;
  char w[4][RTF_ERROR_MSG_MAX];
  /* The published file itself: every key known, no warning. */
  rtf_model *m = edited_reference("\"name\"", "\"name\"", &e);
  ck_assert_uint_eq(rtf_model_warnings(m, w, 4), 0);
  rtf_model_free(m);
  /* A misspelt optional key at each level: ignored (the default stays), named
   * with its path and the nearest known key. */
  m = edited_reference("\"useDZpolynomial\": false", "\"useDZpolynomal\": true", &e);
  ck_assert_int_eq(m->use_dz_polynomial, 0);
  ck_assert_uint_eq(rtf_model_warnings(m, w, 4), 1);
  ck_assert_str_eq(w[0], "m.json: unknown key \"useDZpolynomal\" ignored (nearest known key: \"useDZpolynomial\")");
  rtf_model_free(m);
  m = edited_reference("\"wavelength_nm\": 550", "\"wavelength_nm\": 550, \"wavelength\": 600", &e);
  ck_assert_uint_eq(rtf_model_warnings(m, w, 4), 1);
  ck_assert_str_eq(w[0], "m.json: polynomials[0]: unknown key \"wavelength\" ignored (nearest known key: "
                         "\"wavelength_nm\")");
  rtf_model_free(m);
  m = edited_reference("\"outputname\": \"outy\"", "\"outputname\": \"outy\", \"coef\": [1]", &e);
  ck_assert_uint_eq(rtf_model_warnings(m, w, 4), 1);
  ck_assert_str_eq(w[0], "m.json: polynomials[0].poly[1]: unknown key \"coef\" ignored (nearest known key: "
                         "\"coeff\")");
  rtf_model_free(m);
  /* ... and inside a ray-pass object, against its method's keys. */
  m = edited_reference("\"intersectPlaneDistance\": 17", "\"intersectPlaneDistance\": 17, \"centerX\": [0]", &e);
  ck_assert_uint_eq(rtf_model_warnings(m, w, 4), 1);
  ck_assert_str_eq(w[0], "m.json: polynomials[0].raypass: unknown key \"centerX\" ignored (nearest known key: "
                         "\"centersX\")");
  rtf_model_free(m);
}
END_TEST

START_TEST(another_lens_is_said) {
  /* The paper's Double Gauss file (75.67388 mm) against its own
   * prescription (75.674 mm, 1.2e-4 apart: rounding in the file) says
   * nothing; against the Petzval (143.88 mm) it says whose thickness is
   * which. */
  rtf_model *m;
  rtf_error e;
  ck_assert_int_eq(rtf_model_load(tcheck_reference("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"), &m, &e),
                   RTF_OK);
  rtf_lens *own, *other;
  ck_assert_int_eq(rtf_lens_load("dgauss28deg", &own, &e), RTF_OK);
  ck_assert_int_eq(rtf_lens_load("petzval", &other, &e), RTF_OK);
  char w[2][RTF_ERROR_MSG_MAX];
  ck_assert_uint_eq(rtf_eval_lens_warnings(m, own, w, 2), 0);
  ck_assert_uint_eq(rtf_eval_lens_warnings(m, other, w, 2), 1);
  ck_assert_msg(strstr(w[0], "thickness 75.6739 mm") && strstr(w[0], "143.884 mm thick"), "%s", w[0]);
  rtf_lens_free(own);
  rtf_lens_free(other);
  rtf_model_free(m);
}
END_TEST

START_TEST(bad_files_named) {
  rtf_model *m = (rtf_model *)1;
  rtf_error e;
  int st = rtf_model_parse(bad[_i].json, strlen(bad[_i].json), "m.json", &m, &e);
  ck_assert_int_ne(st, RTF_OK);
  ck_assert_ptr_null(m);
  ck_assert_msg(strstr(e.msg, bad[_i].msg), "case %d: '%s' lacks '%s'", _i, e.msg, bad[_i].msg);
}
END_TEST

START_TEST(raypass_batch_queries_equal_single) {
  /* The batched ray-pass queries (vector code, four or eight at a time, and
   * their scalar tails) answer as the one-ray query for every query, bit
   * for bit: the same operations in the same order. Queries sit where the
   * branches of the one-ray query turn: heights exactly on the positions,
   * below the first and beyond the last, points on the centre line (the
   * pseudo-angle's zero denominator) and on the axis, negative and
   * non-finite inputs. */
  rtf_model *m = load_model(_i);
  const rtf_raypass *rp = m->wl[0].raypass;
  enum { N = 4003 };
  static double r[N], px[N], py[N];
  uint8_t out[N];
  json_t *o;
  rtf_error e;
  ck_assert_msg(rtf_raypass_to_json(rp, &o, &e) == RTF_OK, "%s", e.msg);
  json_t *pos = json_object_get(o, "positions");
  const size_t np = json_array_size(pos);
  const double top = np ? json_number_value(json_array_get(pos, np - 1)) : 12;
  rtf_rng g;
  rtf_rng_seed(&g, 77, 0);
  for (int i = 0; i < N; i++) {
    r[i] = 1.1 * top * rtf_rng_uniform(&g);
    if (np && i % 5 == 1) r[i] = json_number_value(json_array_get(pos, (size_t)i % np));
    px[i] = 12 * (rtf_rng_uniform(&g) - 0.5);
    py[i] = r[i] * 0.6 + 12 * (rtf_rng_uniform(&g) - 0.5);
    if (i % 7 == 2) px[i] = 0;
    if (i % 11 == 3) px[i] = 0, py[i] = r[i] * 0.6;
    if (i % 13 == 4) r[i] = -r[i] - 1e-3;
    if (i % 97 == 5) r[i] = NAN;
    if (i % 89 == 6) px[i] = INFINITY;
    if (i % 83 == 7) py[i] = -INFINITY;
  }
  int seen[3] = {0};
  for (size_t n = 1; n <= N; n = n < 16 ? n + 1 : n * 4 + 3) {
    memset(out, 0xff, sizeof out);
    rtf_raypass_classify_batch(rp, n, r, px, py, out);
    for (size_t i = 0; i < n; i++) {
      const int s = rtf_raypass_classify(rp, r[i], px[i], py[i]);
      ck_assert_msg(out[i] == s, "%s, %zu queries, query %zu (r %.17g, %.17g, %.17g): batch %d, one %d",
                    rtf_raypass_method_name(rp), n, i, r[i], px[i], py[i], out[i], s);
      seen[s]++;
    }
  }
  for (int s = 0; s < 3; s++) ck_assert_msg(seen[s] > 10, "answer %d seen %d times", s, seen[s]);
  /* Heights in runs (rays of one film point, or of neighbouring pixels):
   * groups of four queries then mostly share an interval, which the
   * vector queries answer by a shortcut, and some groups straddle a
   * position (a run of six against groups of four) or sit exactly on one
   * (every third run) or on either side of one by an ulp. */
  {
    static double r2[N];
    for (int i = 0; i < N; i++) {
      const int run = i / 6;
      r2[i] = 1.05 * top * (double)run / (double)(N / 6);
      if (np && run % 3 == 1) {
        const double p = json_number_value(json_array_get(pos, (size_t)run % np));
        r2[i] = i % 6 < 2 ? p : i % 6 < 4 ? nextafter(p, -INFINITY) : nextafter(p, INFINITY);
      }
    }
    int seen2[3] = {0};
    memset(out, 0xff, sizeof out);
    rtf_raypass_classify_batch(rp, N, r2, px, py, out);
    for (size_t i = 0; i < N; i++) {
      const int s = rtf_raypass_classify(rp, r2[i], px[i], py[i]);
      ck_assert_msg(out[i] == s, "%s, heights in runs, query %zu (r %.17g, %.17g, %.17g): batch %d, one %d",
                    rtf_raypass_method_name(rp), i, r2[i], px[i], py[i], out[i], s);
      seen2[s]++;
    }
    for (int s = 0; s < 3; s++) ck_assert_msg(seen2[s] > 10, "heights in runs: answer %d seen %d times", s, seen2[s]);
    /* the float queries too: an answer does not depend on the queries
     * beside it (the batch against each query asked alone) */
    static float fr2[N], fx2[N], fy2[N];
    static uint8_t fo[N];
    for (int i = 0; i < N; i++) fr2[i] = (float)r2[i], fx2[i] = (float)px[i], fy2[i] = (float)py[i];
    rtf_raypass_classify_batch_f(rp, N, fr2, fx2, fy2, fo);
    for (size_t i = 0; i < N; i++) {
      uint8_t one;
      rtf_raypass_classify_batch_f(rp, 1, fr2 + i, fx2 + i, fy2 + i, &one);
      ck_assert_msg(fo[i] == one, "%s float, heights in runs, query %zu (r %.9g, %.9g, %.9g): batch %d, alone %d",
                    rtf_raypass_method_name(rp), i, (double)fr2[i], (double)fx2[i], (double)fy2[i], fo[i], one);
    }
  }
  json_decref(o);
  /* The float queries that compute in float (radial, circles) keep their
   * rounding rules on every query, tails and non-finite inputs included.
   * (The ellipses' float query computes in float, its own rounding; it is
   * checked through the float model against the double one.) */
  const char *mn = rtf_raypass_method_name(rp);
  if (strcmp(mn, "radial") == 0) {
    /* radial's float query computes in float: every answer within the
     * rounding rule of raypass.h (refusals exact), tails included */
    static float fr[N], fx[N], fy[N];
    for (int i = 0; i < N; i++) fr[i] = (float)r[i], fx[i] = (float)px[i], fy[i] = (float)py[i];
    const double tmax = tcheck_radial_table_max(rp);
    for (size_t n = 1; n <= N; n = n < 16 ? n + 1 : n * 4 + 3) {
      memset(out, 0xff, sizeof out);
      rtf_raypass_classify_batch_f(rp, n, fr, fx, fy, out);
      for (size_t i = 0; i < n; i++)
        ck_assert_msg(tcheck_radial_float_within_rule(rp, tmax, fr[i], fx[i], fy[i], out[i]),
                      "radial float, %zu queries, query %zu (r %.9g, %.9g, %.9g): float %d, double %d", n, i,
                      (double)fr[i], (double)fx[i], (double)fy[i], out[i],
                      rtf_raypass_classify(rp, fr[i], fx[i], fy[i]));
    }
  }
  if (strcmp(mn, "circles") == 0) {
    /* circles' float query computes in float: every answer within their
     * rounding rule of raypass.h (refusals exact), tails included */
    static float fr[N], fx[N], fy[N];
    for (int i = 0; i < N; i++) fr[i] = (float)r[i], fx[i] = (float)px[i], fy[i] = (float)py[i];
    int seenf[3] = {0};
    for (size_t n = 1; n <= N; n = n < 16 ? n + 1 : n * 4 + 3) {
      memset(out, 0xff, sizeof out);
      rtf_raypass_classify_batch_f(rp, n, fr, fx, fy, out);
      for (size_t i = 0; i < n; i++) {
        ck_assert_int_le(out[i], 2); /* every query answered */
        ck_assert_msg(tcheck_circles_float_within_rule(rp, fr[i], fx[i], fy[i], out[i]),
                      "%s float, %zu queries, query %zu (r %.9g, %.9g, %.9g): float %d, double %d", mn, n, i,
                      (double)fr[i], (double)fx[i], (double)fy[i], out[i],
                      rtf_raypass_classify(rp, fr[i], fx[i], fy[i]));
        seenf[out[i]]++;
      }
    }
    for (int s = 0; s < 3; s++) ck_assert_msg(seenf[s] > 10, "float answer %d seen %d times", s, seenf[s]);
  }
  rtf_model_free(m);
}
END_TEST

int main(void) {
  Suite *s = suite_create("model");
  TCase *tc = tcase_create("model");
  tcase_set_timeout(tc, 120);
  tcase_add_loop_test(tc, reference_files_round_trip, 0, 2);
  tcase_add_loop_test(tc, reference_files_against_exact_lens, 0, 2);
  tcase_add_test(tc, apply_is_rotation_invariant);
  tcase_add_test(tc, paraxial_focus_from_the_model_alone);
  tcase_add_loop_test(tc, batch_equals_scalar, 0, NMODELS);
  tcase_add_loop_test(tc, batch_status_and_outputs_per_ray, 0, NMODELS);
  tcase_add_loop_test(tc, batch_status_of_far_and_nonfinite_queries, 0, NMODELS);
  tcase_add_loop_test(tc, raypass_batch_queries_equal_single, 0, NMODELS - 1); /* with a ray-pass function */
  tcase_add_test(tc, compiled_polynomials_cached_and_fallback);
  tcase_add_loop_test(tc, float_model_against_double, 0, 3);
  tcase_add_test(tc, fit_dense_and_sparse_from_data);
  tcase_add_test(tc, refine_lowers_landing_error);
  tcase_add_test(tc, sparse_path_equals_single_fits);
  tcase_add_test(tc, generated_polynomials_in_the_model);
  tcase_add_test(tc, allocate_matches_brute_force);
  tcase_add_test(tc, joint_tolerance_holds);
  tcase_add_test(tc, missing_metadata_named);
  tcase_add_loop_test(tc, bad_files_named, 0, (int)(sizeof bad / sizeof bad[0]));
  tcase_add_test(tc, unknown_keys_warn_with_the_nearest);
  tcase_add_test(tc, another_lens_is_said);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
