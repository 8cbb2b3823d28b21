/* test_fit.c: blocked QR least squares against NIST StRD certified values;
 * mirroring; dense fits (exact recovery, Legendre = monomial, parity, blocks);
 * greedy OLS / OMP (exact recovery of planted sparse polynomials, OLS over all
 * terms = dense solve, monotone residuals, held-out stopping, determinism);
 * every failure path. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rtf.h"
#include "tcheck.h"

/* ------------------------------------------------------------ NIST */

typedef struct nist {
  int ncert;
  double cert[16], rsd;
  int ncols; /* y then the x columns */
  int n;
  double data[100][8];
} nist;

static void nist_load(const char *name, nist *d) {
  memset(d, 0, sizeof *d);
  const char *path = tcheck_reference(name);
  FILE *f = fopen(path, "r");
  ck_assert_msg(f != NULL, "cannot open %s", path);
  char line[1024];
  int data = 0;
  while (fgets(line, sizeof line, f)) {
    if (strncmp(line, "# data:", 7) == 0) {
      data = 1;
      for (char *p = line + 7; *p; p++)
        if (*p != ' ' && *p != '\n' && (p[-1] == ' ')) d->ncols++;
      continue;
    }
    if (line[0] == '#') continue;
    if (!data) {
      if (line[0] == 'B') d->cert[d->ncert++] = strtod(strchr(line, ' '), NULL);
      if (strncmp(line, "RSD", 3) == 0) d->rsd = strtod(line + 3, NULL);
      continue;
    }
    char *p = line;
    for (int j = 0; j < d->ncols; j++) d->data[d->n][j] = strtod(p, &p);
    d->n++;
  }
  fclose(f);
  ck_assert_int_gt(d->n, 0);
}

/* Least squares of y on columns given by `design(row, j)`, via rtf_lsq. */
typedef double (*design_fn)(const nist *d, int i, int j, const double *shift);

static double poly_col(const nist *d, int i, int j, const double *sh) {
  return pow((d->data[i][1] - sh[0]) / sh[1], j);
}
static double linear_col(const nist *d, int i, int j, const double *sh) {
  (void)sh;
  return j == 0 ? 1 : d->data[i][j];
}

static void nist_solve(const nist *d, design_fn col, const double *sh, int p, double *x,
                       double *rss, double *cond) {
  rtf_lsq *q;
  ck_assert_int_eq(rtf_lsq_new((size_t)p, 1, &q, NULL), RTF_OK);
  /* Two blocks, so the test also covers folding a block into a non-empty R. */
  int half = d->n / 2;
  for (int b = 0; b < 2; b++) {
    int i0 = b ? half : 0, m = b ? d->n - half : half;
    double *W = rtf_malloc_array((size_t)m * (p + 1), sizeof(double));
    for (int i = 0; i < m; i++) {
      for (int j = 0; j < p; j++) W[j * m + i] = col(d, i0 + i, j, sh);
      W[p * m + i] = d->data[i0 + i][0];
    }
    ck_assert_int_eq(rtf_lsq_add(q, (size_t)m, W, (size_t)m, NULL), RTF_OK);
    rtf_free(W);
  }
  ck_assert_uint_eq(rtf_lsq_rows(q), (size_t)d->n);
  rtf_lsq_result res;
  rtf_error e;
  int st = rtf_lsq_solve(q, 1e-300, x, rss, &res, &e);
  ck_assert_msg(st == RTF_OK, "%s", e.msg);
  *cond = res.cond;
  rtf_lsq_free(q);
}

/* Coefficients of sum g_j ((x - c)/h)^j as a polynomial in x, in long double. */
static void uncentre(const double *g, int p, double c, double h, double *b) {
  long double acc[16] = {0};
  for (int j = 0; j < p; j++) {
    long double bin = 1;
    for (int k = 0; k <= j; k++) {
      if (k > 0) bin = bin * (j - k + 1) / k;
      acc[k] += (long double)g[j] * bin * powl(-c, j - k) / powl(h, j);
    }
  }
  for (int k = 0; k < p; k++) b[k] = (double)acc[k];
}

static void check_certified(const nist *d, const double *x, double tol, const char *what) {
  for (int k = 0; k < d->ncert; k++) {
    double rel = fabs(x[k] - d->cert[k]) / fabs(d->cert[k]);
    ck_assert_msg(rel <= tol, "%s: B%d = %.15g, certified %.15g, relative error %.3g > %.3g", what,
                  k, x[k], d->cert[k], rel, tol);
  }
}

START_TEST(nist_filip) {
  nist d;
  nist_load("nist/Filip.dat", &d);
  ck_assert_int_eq(d.ncert, 11);
  ck_assert_int_eq(d.n, 82);
  double lo = INFINITY, hi = -INFINITY;
  for (int i = 0; i < d.n; i++) {
    lo = fmin(lo, d.data[i][1]);
    hi = fmax(hi, d.data[i][1]);
  }
  double x[11], b[11], rss, cond;
  /* Centred and scaled to [-1, 1]: condition ~3e3, so the solve is good to
   * ~1e-13; converting back to raw monomials cancels (terms ~1e3 times the
   * coefficients), which long double absorbs. Observed ~1e-14; 1e-10 still
   * means 10 of the certified 15 digits, the requirement being 7. */
  const double sh[2] = {(lo + hi) / 2, (hi - lo) / 2};
  nist_solve(&d, poly_col, sh, 11, x, &rss, &cond);
  ck_assert_double_lt(cond, 1e4);
  uncentre(x, 11, sh[0], sh[1], b);
  check_certified(&d, b, 1e-10, "Filip centred");
  /* Certified residual standard deviation, 82 - 11 degrees of freedom. */
  ck_assert_double_eq_tol(sqrt(rss / (d.n - 11)), d.rsd, 1e-10 * d.rsd);
  /* Raw monomials, only the column normalisation that QR gets for free: the
   * condition of what is solved is ~8e9 (NIST quotes ~1.8e15 before
   * normalising), so cond * eps ~ 1e-6 bounds the relative error; observed
   * 1e-8 to 2e-8 (depends on blocking), i.e. 7.7 to 8 digits. */
  const double raw[2] = {0, 1};
  nist_solve(&d, poly_col, raw, 11, x, &rss, &cond);
  ck_assert_double_gt(cond, 1e9);
  ck_assert_double_lt(cond, 1e11);
  check_certified(&d, x, 1e-6, "Filip raw");
}
END_TEST

START_TEST(nist_longley) {
  nist d;
  nist_load("nist/Longley.dat", &d);
  ck_assert_int_eq(d.ncert, 7);
  ck_assert_int_eq(d.ncols, 7);
  double x[7], rss, cond;
  nist_solve(&d, linear_col, NULL, 7, x, &rss, &cond);
  /* Normalised condition ~3e4 (the raw design's ~1e9 is mostly units):
   * 3e4 * eps ~ 4e-12 relative, observed ~1e-11 (the small B2, B5 carry the
   * cancellation); 1e-9 leaves room for another BLAS's order of operations. */
  check_certified(&d, x, 1e-9, "Longley");
  ck_assert_double_eq_tol(sqrt(rss / (d.n - 7)), d.rsd, 1e-9 * d.rsd);
}
END_TEST

START_TEST(nist_norris) {
  nist d;
  nist_load("nist/Norris.dat", &d);
  double x[2], rss, cond;
  nist_solve(&d, linear_col, NULL, 2, x, &rss, &cond);
  /* A straight line, condition ~4; but B0 = -0.26 against y up to ~800, so
   * its relative error can reach cond * eps * max|y| / |B0| ~ 1.5e-12
   * (observed 8e-13). 1e-10 is still 10 digits. */
  check_certified(&d, x, 1e-10, "Norris");
  ck_assert_double_eq_tol(sqrt(rss / (d.n - 2)), d.rsd, 1e-10 * d.rsd);
}
END_TEST

START_TEST(nist_wampler) {
  /* y is an exact degree-5 polynomial of x = 0..20 (Wampler1 with unit
   * coefficients, Wampler2 with powers of 0.1). Raw monomials up to 3.2e6,
   * normalised condition ~3.4e3. The low coefficients are tiny against y
   * (Wampler1: B0 = 1, y up to 3.4e6), so their relative error can reach
   * cond * eps * max|y| / |B0| ~ 1e-6; observed 1.5e-10 and 1e-13. 1e-8 is
   * two orders above what is seen and still 8 digits. Certified residual: 0. */
  const char *names[2] = {"nist/Wampler1.dat", "nist/Wampler2.dat"};
  for (int w = 0; w < 2; w++) {
    nist d;
    nist_load(names[w], &d);
    ck_assert_int_eq(d.ncert, 6);
    double x[6], rss, cond;
    const double raw[2] = {0, 1};
    nist_solve(&d, poly_col, raw, 6, x, &rss, &cond);
    ck_assert_double_lt(cond, 1e5);
    check_certified(&d, x, 1e-8, names[w]);
    /* rss relative to sum y^2 ~ (eps * cond)^2 at worst. */
    double yy = 0;
    for (int i = 0; i < d.n; i++) yy += d.data[i][0] * d.data[i][0];
    ck_assert_double_le(rss, 1e-18 * yy);
  }
}
END_TEST

START_TEST(lsq_errors) {
  rtf_lsq *q;
  rtf_error e;
  ck_assert_int_eq(rtf_lsq_new(0, 1, &q, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_lsq_new(3, 1, &q, &e), RTF_OK);
  double W[2 * 4] = {1, 1, 2, 2, 3, NAN, 1, 1};
  double x[3];
  ck_assert_int_eq(rtf_lsq_add(q, 2, W, 2, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "row 1, column 2"));
  ck_assert_uint_eq(rtf_lsq_rows(q), 0);
  double W2[2 * 4] = {1, 1, 2, 2, 3, 4, 1, 1};
  ck_assert_int_eq(rtf_lsq_add(q, 2, W2, 2, &e), RTF_OK);
  ck_assert_int_eq(rtf_lsq_solve(q, 0, x, NULL, NULL, &e), RTF_EINVAL); /* 2 rows, 3 unknowns */
  /* Column 1 = 2 * column 0: dependent, named. */
  double W3[3 * 4] = {1, 2, 3, 2, 4, 6, 0, 1, 5, 1, 1, 1};
  ck_assert_int_eq(rtf_lsq_add(q, 3, W3, 3, &e), RTF_OK);
  rtf_lsq_result res;
  ck_assert_int_eq(rtf_lsq_solve(q, 0, x, NULL, &res, &e), RTF_ERANK);
  ck_assert_uint_eq(res.weak_col, 1);
  ck_assert_ptr_nonnull(strstr(e.msg, "column 1"));
  rtf_lsq_free(q);
}
END_TEST

/* ------------------------------------------------------------ samples */

static double urand(rtf_rng *g, double lo, double hi) {
  return lo + (hi - lo) * rtf_rng_uniform(g);
}

/* Half-ranges of an RTF-like domain: field height 10 mm, directions 0.4. */
static const double S[3] = {10, 0.4, 0.35};

/* n random inputs in the box, outputs from the given polynomials (NULL: output
 * absent), plus noise of standard deviation `noise`. */
static void make_samples(size_t n, rtf_rng *g, const rtf_poly *const *polys, double noise,
                         rtf_samples *s) {
  unsigned mask = 0;
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if (polys[k]) mask |= RTF_OUTMASK(k);
  ck_assert_int_eq(rtf_samples_alloc(s, n, mask, NULL), RTF_OK);
  for (size_t i = 0; i < n; i++) {
    s->y[i] = urand(g, -S[0], S[0]);
    s->dx[i] = urand(g, -S[1], S[1]);
    s->dy[i] = urand(g, -S[2], S[2]);
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if (polys[k])
        s->out[k][i] = rtf_poly_eval(polys[k], s->y[i], s->dx[i], s->dy[i]) +
                       (noise > 0 ? noise * rtf_rng_normal(g) : 0);
  }
}

/* A polynomial on `terms` with scaled coefficients in [-1, 1]. */
static void random_poly(const rtf_terms *t, rtf_rng *g, rtf_poly *p) {
  double *c = rtf_malloc_array(t->n + 1, sizeof(double));
  for (size_t i = 0; i < t->n; i++) c[i] = urand(g, -1, 1);
  ck_assert_int_eq(rtf_poly_from_scaled(t, c, S, p, NULL), RTF_OK);
  rtf_free(c);
}

/* Largest |a - b| / max|b| over matching terms (same term sets). */
static double coeff_diff(const rtf_poly *a, const rtf_poly *b) {
  ck_assert_uint_eq(a->terms.n, b->terms.n);
  double m = 0, d = 0;
  for (size_t i = 0; i < b->terms.n; i++) {
    long j = rtf_terms_find(&a->terms, b->terms.a[i], b->terms.b[i], b->terms.c[i]);
    ck_assert_int_ge(j, 0);
    /* Compare in scaled units so that every term weighs alike. */
    double sc = pow(S[0], b->terms.a[i]) * pow(S[1], b->terms.b[i]) * pow(S[2], b->terms.c[i]);
    m = fmax(m, fabs(b->coeff[i]) * sc);
    d = fmax(d, fabs(a->coeff[j] - b->coeff[i]) * sc);
  }
  return d / m;
}

START_TEST(mirror_and_halfrange) {
  rtf_samples s, m;
  ck_assert_int_eq(rtf_samples_alloc(&s, 2, RTF_OUTMASK_ALL, NULL), RTF_OK);
  for (int i = 0; i < 2; i++) {
    s.y[i] = 1 + i;
    s.dx[i] = 0.1 * (i + 1);
    s.dy[i] = -0.2;
    for (int k = 0; k < RTF_OUT_COUNT; k++) s.out[k][i] = 10 * k + i + 1;
  }
  ck_assert_int_eq(rtf_samples_mirror(&s, &m, NULL), RTF_OK);
  ck_assert_uint_eq(m.n, 4);
  for (int i = 0; i < 2; i++) {
    ck_assert_double_eq(m.y[2 + i], -s.y[i]);
    ck_assert_double_eq(m.dx[2 + i], -s.dx[i]);
    ck_assert_double_eq(m.dy[2 + i], -s.dy[i]);
    for (int k = 0; k < RTF_OUT_COUNT; k++) {
      double sign = (k == RTF_OUT_Z || k == RTF_OUT_DZ) ? 1 : -1;
      ck_assert_double_eq(m.out[k][i], s.out[k][i]);
      ck_assert_double_eq(m.out[k][2 + i], sign * s.out[k][i]);
    }
  }
  double h[3];
  rtf_samples_halfrange(&m, h);
  ck_assert_double_eq(h[0], 2);
  ck_assert_double_eq(h[1], 0.2);
  ck_assert_double_eq(h[2], 0.2);
  /* Absent outputs stay absent. */
  rtf_samples s2 = {0}, m2;
  double y[1] = {1}, dx[1] = {0}, dy[1] = {0}, ox[1] = {3};
  s2.n = 1, s2.y = y, s2.dx = dx, s2.dy = dy, s2.out[RTF_OUT_X] = ox;
  ck_assert_int_eq(rtf_samples_mirror(&s2, &m2, NULL), RTF_OK);
  ck_assert_ptr_null(m2.out[RTF_OUT_Y]);
  ck_assert_double_eq(m2.out[RTF_OUT_X][1], -3);
  rtf_samples_halfrange(&s2, h);
  ck_assert_double_eq(h[1], 1); /* all-zero input: 1, the fit reports the zero column */
  rtf_samples_free(&m2);
  /* Subsets: complementary, in order, outputs kept. */
  unsigned char keep[4] = {1, 0, 0, 1};
  rtf_samples a, b;
  ck_assert_int_eq(rtf_samples_subset(&m, keep, 1, &a, NULL), RTF_OK);
  ck_assert_int_eq(rtf_samples_subset(&m, keep, 0, &b, NULL), RTF_OK);
  ck_assert_uint_eq(a.n, 2);
  ck_assert_uint_eq(b.n, 2);
  ck_assert_double_eq(a.y[1], m.y[3]);
  ck_assert_double_eq(b.out[RTF_OUT_DZ][0], m.out[RTF_OUT_DZ][1]);
  ck_assert_double_eq(b.dx[1], m.dx[2]);
  rtf_samples_free(&a);
  rtf_samples_free(&b);
  rtf_samples_free(&s);
  rtf_samples_free(&m);
}
END_TEST

START_TEST(dense_exact_recovery) {
  /* Noise-free samples of known polynomials are recovered: coefficients to
   * 1e-10 of the largest (condition of the scaled degree-8 design ~1e4, times
   * eps and the data's own rounding), in both bases, with small blocks so the
   * accumulation runs over many of them. */
  rtf_rng g;
  rtf_rng_seed(&g, 1, 0);
  rtf_terms t;
  rtf_terms_full(8, &t, NULL);
  rtf_poly truth[RTF_OUT_COUNT];
  const rtf_poly *tp[RTF_OUT_COUNT] = {0};
  random_poly(&t, &g, &truth[RTF_OUT_X]);
  random_poly(&t, &g, &truth[RTF_OUT_DY]);
  tp[RTF_OUT_X] = &truth[RTF_OUT_X];
  tp[RTF_OUT_DY] = &truth[RTF_OUT_DY];
  rtf_samples s;
  make_samples(3000, &g, tp, 0, &s);
  for (int basis = 0; basis < 2; basis++) {
    rtf_fit_options o = {.basis = basis, .block_rows = 700};
    rtf_poly fit[RTF_OUT_COUNT];
    rtf_fit_report rep;
    rtf_error e;
    unsigned mask = RTF_OUTMASK(RTF_OUT_X) | RTF_OUTMASK(RTF_OUT_DY);
    int st = rtf_fit_dense(&s, &t, mask, &o, fit, &rep, &e);
    ck_assert_msg(st == RTF_OK, "%s", e.msg);
    ck_assert_uint_eq(rep.rows, 3000);
    ck_assert_uint_eq(rep.nterms[RTF_OUT_X], t.n);
    ck_assert_uint_eq(rep.nterms[RTF_OUT_Y], 0);
    ck_assert_double_gt(rep.cond[RTF_OUT_X], 1);
    /* Legendre products are better conditioned than monomials. */
    if (basis == RTF_BASIS_LEGENDRE) ck_assert_double_lt(rep.cond[RTF_OUT_X], 1e3);
    for (int k = 0; k < RTF_OUT_COUNT; k++) {
      if (!tp[k]) continue;
      ck_assert_double_le(coeff_diff(&fit[k], &truth[k]), 1e-10);
      ck_assert_double_le(rep.rms[k], 1e-10);
      rtf_poly_free(&fit[k]);
    }
  }
  rtf_samples_free(&s);
  rtf_poly_free(&truth[RTF_OUT_X]);
  rtf_poly_free(&truth[RTF_OUT_DY]);
  rtf_terms_free(&t);
}
END_TEST

START_TEST(dense_parity_on_mirrored_data) {
  /* Outputs that obey the symmetries, mirrored: the parity fit has the parity
   * set's terms, and the full fit puts ~0 on the forbidden terms and
   * agrees with the parity fit on the rest. Noise makes the fits differ from
   * the truth, not from each other. */
  rtf_rng g;
  rtf_rng_seed(&g, 2, 0);
  rtf_poly truth[RTF_OUT_COUNT];
  const rtf_poly *tp[RTF_OUT_COUNT] = {0};
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    rtf_terms t;
    rtf_terms_parity(5, k, &t, NULL);
    random_poly(&t, &g, &truth[k]);
    tp[k] = &truth[k];
    rtf_terms_free(&t);
  }
  rtf_samples half, raw, s;
  make_samples(1000, &g, tp, 1e-3, &half);
  /* A pupil grid symmetric about the y-z plane: each sample also with dx
   * negated (x, dx negated, the rest kept), as the lens's mirror symmetry
   * makes the outputs. Noise included, so only the symmetry of the data set,
   * not the truth, makes the forbidden terms vanish. Then the rotation
   * mirror of DESIGN.md §1. */
  ck_assert_int_eq(rtf_samples_alloc(&raw, 2000, RTF_OUTMASK_ALL, NULL), RTF_OK);
  for (size_t i = 0; i < 1000; i++)
    for (int f = 0; f < 2; f++) {
      size_t r = 2 * i + (size_t)f;
      raw.y[r] = half.y[i];
      raw.dx[r] = f ? -half.dx[i] : half.dx[i];
      raw.dy[r] = half.dy[i];
      for (int k = 0; k < RTF_OUT_COUNT; k++)
        raw.out[k][r] =
            (f && (k == RTF_OUT_X || k == RTF_OUT_DX)) ? -half.out[k][i] : half.out[k][i];
    }
  rtf_samples_free(&half);
  ck_assert_int_eq(rtf_samples_mirror(&raw, &s, NULL), RTF_OK);
  rtf_poly par[RTF_OUT_COUNT], full[RTF_OUT_COUNT];
  rtf_fit_report rp, rf;
  rtf_error e;
  ck_assert_int_eq(rtf_fit_dense_degree(&s, 5, 1, RTF_OUTMASK_ALL, NULL, par, &rp, &e), RTF_OK);
  ck_assert_int_eq(rtf_fit_dense_degree(&s, 5, 0, RTF_OUTMASK_ALL, NULL, full, &rf, &e), RTF_OK);
  /* Legendre products on the parity sets (closed under lowering exponents
   * by 2) give the same polynomials: same least-squares problem, another
   * basis; both conditioned ~1e2-1e3, so 1e-10 in scaled units. */
  rtf_poly leg[RTF_OUT_COUNT];
  rtf_fit_options lo = {.basis = RTF_BASIS_LEGENDRE};
  ck_assert_int_eq(rtf_fit_dense_degree(&s, 5, 1, RTF_OUTMASK_ALL, &lo, leg, NULL, &e), RTF_OK);
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    ck_assert_double_le(coeff_diff(&leg[k], &par[k]), 1e-10);
    rtf_poly_free(&leg[k]);
  }
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    rtf_terms t;
    rtf_terms_parity(5, k, &t, NULL);
    ck_assert_uint_eq(par[k].terms.n, t.n);
    ck_assert_uint_eq(rp.nterms[k], t.n);
    ck_assert_uint_eq(rf.nterms[k], 56);
    for (size_t i = 0; i < full[k].terms.n; i++) {
      int a = full[k].terms.a[i], b = full[k].terms.b[i], c = full[k].terms.c[i];
      double sc = pow(S[0], a) * pow(S[1], b) * pow(S[2], c);
      long j = rtf_terms_find(&t, a, b, c);
      /* Exactly orthogonal on mirrored data in exact arithmetic; in doubles
       * the forbidden terms get ~eps * cond, and the allowed ones agree. */
      double want = j < 0 ? 0 : par[k].coeff[j];
      ck_assert_double_le(fabs(full[k].coeff[i] - want) * sc, 1e-9);
    }
    ck_assert_double_eq_tol(rp.rms[k], rf.rms[k], 1e-3 * rf.rms[k] + 1e-12);
    rtf_terms_free(&t);
    rtf_poly_free(&par[k]);
    rtf_poly_free(&full[k]);
  }
  for (int k = 0; k < RTF_OUT_COUNT; k++) rtf_poly_free(&truth[k]);
  rtf_samples_free(&raw);
  rtf_samples_free(&s);
}
END_TEST

START_TEST(dense_failures) {
  rtf_rng g;
  rtf_rng_seed(&g, 4, 0);
  rtf_terms t;
  rtf_terms_full(3, &t, NULL); /* 20 terms */
  rtf_poly truth;
  random_poly(&t, &g, &truth);
  const rtf_poly *tp[RTF_OUT_COUNT] = {&truth};
  rtf_samples s;
  make_samples(100, &g, tp, 0, &s);
  rtf_poly out[RTF_OUT_COUNT];
  memset(out, 0x5a, sizeof out); /* sentinel: must stay untouched on error */
  rtf_poly sentinel = out[0];
  rtf_error e;
  const unsigned X = RTF_OUTMASK(RTF_OUT_X);
  /* Empty data set. */
  rtf_samples empty = s;
  empty.n = 0;
  ck_assert_int_eq(rtf_fit_dense(&empty, &t, X, NULL, out, NULL, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "empty"));
  /* Fewer rows than terms. */
  rtf_samples tiny = s;
  tiny.n = 19;
  ck_assert_int_eq(rtf_fit_dense(&tiny, &t, X, NULL, out, NULL, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "larger than the data"));
  /* A missing output. */
  ck_assert_int_eq(rtf_fit_dense(&s, &t, RTF_OUTMASK(RTF_OUT_Y), NULL, out, NULL, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "no output y"));
  ck_assert_int_eq(rtf_fit_dense(&s, &t, 0, NULL, out, NULL, &e), RTF_EINVAL);
  /* NaN and Inf rows, named. */
  double keep = s.dx[37];
  s.dx[37] = NAN;
  ck_assert_int_eq(rtf_fit_dense(&s, &t, X, NULL, out, NULL, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "row 37: input dx"));
  s.dx[37] = keep;
  keep = s.out[RTF_OUT_X][99];
  s.out[RTF_OUT_X][99] = INFINITY;
  ck_assert_int_eq(rtf_fit_dense(&s, &t, X, NULL, out, NULL, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "row 99: output x"));
  s.out[RTF_OUT_X][99] = keep;
  /* Rank deficiency: dy is 0 everywhere, so every dy term is a zero column. */
  rtf_samples z;
  ck_assert_int_eq(rtf_samples_alloc(&z, 100, X, NULL), RTF_OK);
  memcpy(z.y, s.y, 100 * sizeof(double));
  memcpy(z.dx, s.dx, 100 * sizeof(double));
  memset(z.dy, 0, 100 * sizeof(double));
  memcpy(z.out[RTF_OUT_X], s.out[RTF_OUT_X], 100 * sizeof(double));
  ck_assert_int_eq(rtf_fit_dense(&z, &t, X, NULL, out, NULL, &e), RTF_ERANK);
  ck_assert_ptr_nonnull(strstr(e.msg, "dy^1"));
  /* Only three distinct heights: y^3 depends on 1, y, y^2. */
  for (size_t i = 0; i < 100; i++) z.y[i] = (double)(i % 3) - 1, z.dy[i] = s.dy[i];
  ck_assert_int_eq(rtf_fit_dense(&z, &t, X, NULL, out, NULL, &e), RTF_ERANK);
  ck_assert_ptr_nonnull(strstr(e.msg, "(y^3 dx^0 dy^0)"));
  /* Degree limits, Legendre limits and Legendre on a set it cannot convert. */
  ck_assert_int_eq(rtf_fit_dense_degree(&s, 31, 0, X, NULL, out, NULL, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_fit_dense_degree(&s, -1, 1, X, NULL, out, NULL, &e), RTF_EINVAL);
  rtf_fit_options leg = {.basis = RTF_BASIS_LEGENDRE};
  int a[] = {2, 0}, b[] = {0, 1}, c[] = {0, 0};
  rtf_terms odd;
  rtf_terms_list(2, a, b, c, &odd, NULL);
  ck_assert_int_eq(rtf_fit_dense(&s, &odd, X, &leg, out, NULL, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "lacks"));
  rtf_terms_free(&odd);
  rtf_terms t21;
  rtf_terms_full(21, &t21, NULL);
  ck_assert_int_eq(rtf_fit_dense(&s, &t21, X, &leg, out, NULL, &e), RTF_EINVAL);
  rtf_terms_free(&t21);
  rtf_fit_options badscale = {.scale = {1, -1, 1}};
  ck_assert_int_eq(rtf_fit_dense(&s, &t, X, &badscale, out, NULL, &e), RTF_EINVAL);
  rtf_terms none = {0};
  ck_assert_int_eq(rtf_fit_dense(&s, &none, X, NULL, out, NULL, &e), RTF_EINVAL);
  ck_assert_mem_eq(&out[0], &sentinel, sizeof sentinel);
  /* Allocation failures: ENOMEM, never a crash, until it succeeds. */
  int ok = 0;
  for (long k = 0; k < 60 && !ok; k++) {
    rtf_alloc_fail_after(k);
    int st = rtf_fit_dense(&s, &t, X, NULL, out, NULL, &e);
    rtf_alloc_fail_after(-1);
    if (st == RTF_OK)
      ok = 1;
    else
      ck_assert_int_eq(st, RTF_ENOMEM);
  }
  ck_assert(ok);
  rtf_poly_free(&out[RTF_OUT_X]);
  rtf_samples_free(&z);
  rtf_samples_free(&s);
  rtf_poly_free(&truth);
  rtf_terms_free(&t);
}
END_TEST

/* ------------------------------------------------------------ selection */

/* A polynomial with the given terms (exponent triples) and scaled
 * coefficients. */
static void planted(int n, const int (*e)[3], const double *c, rtf_poly *p) {
  int a[32], b[32], cc[32];
  for (int i = 0; i < n; i++) a[i] = e[i][0], b[i] = e[i][1], cc[i] = e[i][2];
  rtf_terms t;
  ck_assert_int_eq(rtf_terms_list((size_t)n, a, b, cc, &t, NULL), RTF_OK);
  ck_assert_int_eq(rtf_poly_from_scaled(&t, c, S, p, NULL), RTF_OK);
  rtf_terms_free(&t);
}

START_TEST(ols_recovers_planted) {
  /* Ten terms of degrees 0..10 in the 286-term degree-10 dictionary, generic
   * random inputs, no noise: OLS finds exactly those ten, then the residual is
   * rounding (tolerance stop), and the refit has them to 1e-10. */
  static const int e[10][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 1}, {2, 1, 0}, {3, 0, 2},
                               {1, 4, 0}, {0, 2, 4}, {5, 1, 1}, {2, 2, 4}, {7, 0, 3}};
  static const double c[10] = {0.8, -1.2, 0.9, 0.7, -0.6, 1.1, -0.5, 0.75, 0.65, -0.55};
  rtf_poly truth;
  planted(10, e, c, &truth);
  rtf_rng g;
  rtf_rng_seed(&g, 7, 0);
  const rtf_poly *tp[RTF_OUT_COUNT] = {[RTF_OUT_Y] = &truth};
  rtf_samples s;
  make_samples(4000, &g, tp, 0, &s);
  rtf_terms dict;
  rtf_terms_full(10, &dict, NULL);
  rtf_select_options o = {.tol = 1e-10, .fit = {.scale = {S[0], S[1], S[2]}}};
  rtf_selector *sel;
  rtf_error e2;
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &s, NULL, &dict, RTF_OUT_Y, &o, &sel, &e2),
                   RTF_OK);
  rtf_select_info info;
  int steps = 0;
  for (;;) {
    ck_assert_int_eq(rtf_select_step(sel, &info, &e2), RTF_OK);
    if (info.stop) break;
    steps++;
    ck_assert_msg(rtf_terms_find(&truth.terms, info.a, info.b, info.c) >= 0,
                  "step %d chose y^%d dx^%d dy^%d, not a planted term", steps, info.a, info.b,
                  info.c);
  }
  ck_assert_int_eq(info.stop, RTF_SELECT_TOL);
  ck_assert_int_eq(steps, 10);
  rtf_poly fit;
  rtf_fit_report rep;
  ck_assert_int_eq(rtf_select_done(sel, &fit, &rep, &e2), RTF_OK);
  ck_assert_uint_eq(fit.terms.n, 10); /* a k-term model has exactly k terms */
  ck_assert_double_le(coeff_diff(&fit, &truth), 1e-10);
  rtf_poly_free(&fit);
  rtf_select_free(sel);
  rtf_samples_free(&s);
  rtf_terms_free(&dict);
  rtf_poly_free(&truth);
}
END_TEST

START_TEST(omp_recovers_planted) {
  /* OMP picks by correlation, so correlated monomials (y and y^3: 0.92 on a
   * uniform interval) can fool it. With one planted term in each of the 8
   * sign classes (a, b, c mod 2) and samples symmetric under each sign flip,
   * columns of different classes are exactly orthogonal and each planted
   * term is the one most correlated with its own class's residual: exact
   * recovery is then guaranteed, and the test checks it is achieved. */
  static const int e[8][3] = {{0, 0, 0}, {1, 0, 0}, {0, 3, 0}, {0, 0, 1},
                              {1, 1, 0}, {3, 0, 1}, {0, 1, 1}, {1, 1, 1}};
  static const double c[8] = {0.5, 1.0, -0.8, 0.9, 0.7, -0.6, 1.1, 0.4};
  rtf_poly truth;
  planted(8, e, c, &truth);
  rtf_rng g;
  rtf_rng_seed(&g, 8, 0);
  rtf_samples s;
  ck_assert_int_eq(rtf_samples_alloc(&s, 8 * 500, RTF_OUTMASK(RTF_OUT_X), NULL), RTF_OK);
  for (size_t i = 0; i < 500; i++) {
    double y = urand(&g, 0, S[0]), dx = urand(&g, 0, S[1]), dy = urand(&g, 0, S[2]);
    for (int f = 0; f < 8; f++) {
      size_t r = 8 * i + (size_t)f;
      s.y[r] = f & 1 ? -y : y;
      s.dx[r] = f & 2 ? -dx : dx;
      s.dy[r] = f & 4 ? -dy : dy;
      s.out[RTF_OUT_X][r] = rtf_poly_eval(&truth, s.y[r], s.dx[r], s.dy[r]);
    }
  }
  rtf_terms dict;
  rtf_terms_full(10, &dict, NULL);
  rtf_select_options o = {.tol = 1e-10, .fit = {.scale = {S[0], S[1], S[2]}}};
  rtf_poly fit;
  rtf_error err;
  int st = rtf_fit_sparse(&rtf_select_omp, &s, NULL, &dict, RTF_OUT_X, &o, &fit, NULL, &err);
  ck_assert_msg(st == RTF_OK, "%s", err.msg);
  ck_assert_uint_eq(fit.terms.n, 8);
  ck_assert_double_le(coeff_diff(&fit, &truth), 1e-10);
  rtf_poly_free(&fit);
  rtf_samples_free(&s);
  rtf_terms_free(&dict);
  rtf_poly_free(&truth);
}
END_TEST

/* OLS over out x of s with dictionary dict, stepped until it stops; info gets
 * the last step's report. */
static rtf_selector *select_to_end(const rtf_samples *s, const rtf_terms *dict,
                                   const rtf_select_options *o, rtf_select_info *info) {
  rtf_selector *sel;
  rtf_error e;
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, s, NULL, dict, RTF_OUT_X, o, &sel, &e), RTF_OK);
  do ck_assert_int_eq(rtf_select_step(sel, info, &e), RTF_OK);
  while (!info->stop);
  return sel;
}

START_TEST(truncate_equals_shorter_selection) {
  /* A selection run to 14 terms and truncated to 6 is the selection that
   * stopped at 6: greedy steps never look ahead, so the first 6 entries are
   * the same and the refit of the prefix is the 6-term fit. Its training RMS
   * is the path's at step 6. Truncation ends forward selection; pruning may
   * follow (and then nothing more); bad counts are refused. */
  rtf_rng g;
  rtf_rng_seed(&g, 33, 0);
  rtf_terms dict;
  rtf_terms_full(4, &dict, NULL);
  rtf_poly truth;
  random_poly(&dict, &g, &truth);
  const rtf_poly *tp[RTF_OUT_COUNT] = {[RTF_OUT_X] = &truth};
  rtf_samples s;
  make_samples(2000, &g, tp, 0.01, &s);
  rtf_fit_options fo = {.scale = {S[0], S[1], S[2]}};
  rtf_select_options o6 = {.max_terms = 6, .fit = fo}, o14 = {.max_terms = 14, .fit = fo};
  rtf_select_info info;
  rtf_error e;
  rtf_selector *short_sel = select_to_end(&s, &dict, &o6, &info);
  const double rms6 = info.train_rms;
  rtf_selector *long_sel = select_to_end(&s, &dict, &o14, &info);
  ck_assert_uint_eq(rtf_select_nterms(long_sel), 14);
  ck_assert_int_eq(rtf_select_truncate(long_sel, 0, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_select_truncate(long_sel, 15, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_select_truncate(long_sel, 6, &e), RTF_OK);
  ck_assert_uint_eq(rtf_select_nterms(long_sel), 6);
  /* Rounding of a 6-column Gram-Schmidt against its triangle recomputation. */
  ck_assert_double_le(fabs(rtf_select_train_rms(long_sel) - rms6), 1e-10 * rms6);
  ck_assert_int_eq(rtf_select_step(long_sel, &info, &e), RTF_OK);
  ck_assert_int_eq(info.stop, RTF_SELECT_EXHAUSTED);
  rtf_poly a, b;
  ck_assert_int_eq(rtf_select_done(short_sel, &a, NULL, &e), RTF_OK);
  ck_assert_int_eq(rtf_select_done(long_sel, &b, NULL, &e), RTF_OK);
  ck_assert_uint_eq(a.terms.n, 6);
  ck_assert_uint_eq(b.terms.n, 6);
  for (size_t i = 0; i < 6; i++) {
    ck_assert_int_eq(a.terms.a[i], b.terms.a[i]);
    ck_assert_int_eq(a.terms.b[i], b.terms.b[i]);
    ck_assert_int_eq(a.terms.c[i], b.terms.c[i]);
    ck_assert(a.coeff[i] == b.coeff[i]); /* the same refit of the same terms */
  }
  rtf_poly_free(&a);
  rtf_poly_free(&b);
  rtf_select_free(short_sel);
  rtf_select_free(long_sel);
  /* Prune after truncating: the prefix, to its own RMS, loses nothing it needs. */
  long_sel = select_to_end(&s, &dict, &o14, &info);
  ck_assert_int_eq(rtf_select_truncate(long_sel, 10, &e), RTF_OK);
  const double rms10 = rtf_select_train_rms(long_sel);
  ck_assert_int_eq(rtf_select_prune(long_sel, 1.05 * rms10, &e), RTF_OK);
  ck_assert_uint_le(rtf_select_nterms(long_sel), 10);
  ck_assert_double_le(rtf_select_train_rms(long_sel), 1.05 * rms10 * (1 + 1e-9));
  ck_assert_int_eq(rtf_select_truncate(long_sel, 3, &e), RTF_EINVAL); /* pruned: final */
  rtf_select_free(long_sel);
  rtf_poly_free(&truth);
  rtf_terms_free(&dict);
  rtf_samples_free(&s);
}
END_TEST

START_TEST(prune_matches_brute_force) {
  /* Backward elimination against an independent computation: noisy data from
   * a random degree-3 polynomial, all 20 terms chosen, then pruned with the
   * tolerance set to the smallest RMS any one-term-smaller set reaches (found
   * by refitting each of the 20 subsets by QR). Removing more terms never
   * lowers the residual and with noise every removal raises it, so exactly
   * that subset's term must go, and the refit is that subset's fit. Then,
   * with a tolerance above the full set's RMS by a margin, pruning removes
   * terms but never breaks it. */
  rtf_rng g;
  rtf_rng_seed(&g, 21, 0);
  rtf_terms dict;
  rtf_terms_full(3, &dict, NULL);
  rtf_poly truth;
  random_poly(&dict, &g, &truth);
  /* three nearly idle terms, one much idler: a clear least useful one */
  truth.coeff[7] *= 1e-4;
  truth.coeff[12] *= 1e-2;
  truth.coeff[15] *= 1e-2;
  const rtf_poly *tp[RTF_OUT_COUNT] = {[RTF_OUT_X] = &truth};
  rtf_samples s;
  make_samples(3000, &g, tp, 0.01, &s);
  rtf_fit_options fo = {.scale = {S[0], S[1], S[2]}};
  double best = INFINITY, second = INFINITY;
  size_t drop = dict.n;
  for (size_t j = 0; j < dict.n; j++) {
    int a[20], b[20], c[20], m = 0;
    for (size_t i = 0; i < dict.n; i++)
      if (i != j) a[m] = dict.a[i], b[m] = dict.b[i], c[m] = dict.c[i], m++;
    rtf_terms t;
    ck_assert_int_eq(rtf_terms_list((size_t)m, a, b, c, &t, NULL), RTF_OK);
    rtf_poly out[RTF_OUT_COUNT];
    rtf_fit_report rep;
    ck_assert_int_eq(rtf_fit_dense(&s, &t, RTF_OUTMASK(RTF_OUT_X), &fo, out, &rep, NULL), RTF_OK);
    if (rep.rms[RTF_OUT_X] < best) second = best, best = rep.rms[RTF_OUT_X], drop = j;
    else if (rep.rms[RTF_OUT_X] < second) second = rep.rms[RTF_OUT_X];
    rtf_poly_free(&out[RTF_OUT_X]);
    rtf_terms_free(&t);
  }
  ck_assert_uint_lt(drop, dict.n);
  ck_assert_double_lt(best * (1 + 1e-9), second); /* a unique least useful term */
  rtf_select_options o = {.fit = fo};
  rtf_selector *sel;
  rtf_error e;
  rtf_select_info info;
  sel = select_to_end(&s, &dict, &o, &info);
  ck_assert_uint_eq(rtf_select_nterms(sel), 20);
  /* 1e-9 relative: the compressed problem's residuals equal the refits' to
   * rounding of a 20-column QR, far below that. */
  ck_assert_int_eq(rtf_select_prune(sel, best * (1 + 1e-9), &e), RTF_OK);
  ck_assert_uint_eq(rtf_select_nterms(sel), 19);
  ck_assert_int_eq(rtf_select_step(sel, &info, &e), RTF_OK);
  ck_assert_int_eq(info.stop, RTF_SELECT_EXHAUSTED); /* pruning ends the selection */
  rtf_poly fit;
  rtf_fit_report rep;
  ck_assert_int_eq(rtf_select_done(sel, &fit, &rep, &e), RTF_OK);
  ck_assert_uint_eq(fit.terms.n, 19);
  ck_assert_int_lt(rtf_terms_find(&fit.terms, dict.a[drop], dict.b[drop], dict.c[drop]), 0);
  ck_assert_double_eq_tol(rep.rms[RTF_OUT_X], best, 1e-9 * best);
  rtf_poly_free(&fit);
  rtf_select_free(sel);
  /* Looser: the full set's RMS plus 2 %: the idle terms go, the tolerance holds. */
  sel = select_to_end(&s, &dict, &o, &info);
  double tol = 1.02 * info.train_rms;
  ck_assert_int_eq(rtf_select_prune(sel, tol, &e), RTF_OK);
  size_t k = rtf_select_nterms(sel);
  ck_assert_uint_le(k, 17);
  ck_assert_int_eq(rtf_select_done(sel, &fit, &rep, &e), RTF_OK);
  ck_assert_uint_eq(fit.terms.n, k);
  ck_assert_double_le(rep.rms[RTF_OUT_X], tol * (1 + 1e-9));
  rtf_poly_free(&fit);
  /* Pruning twice is pruning once; a bad tolerance is refused. */
  ck_assert_int_eq(rtf_select_prune(sel, tol, &e), RTF_OK);
  ck_assert_uint_eq(rtf_select_nterms(sel), k);
  rtf_select_free(sel);
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &s, NULL, &dict, RTF_OUT_X, &o, &sel, &e), RTF_OK);
  ck_assert_int_eq(rtf_select_prune(sel, 1, &e), RTF_EINVAL); /* nothing chosen yet */
  ck_assert_int_eq(rtf_select_step(sel, &info, &e), RTF_OK);
  ck_assert_int_eq(rtf_select_prune(sel, NAN, &e), RTF_EINVAL);
  rtf_select_free(sel);
  rtf_samples_free(&s);
  rtf_poly_free(&truth);
  rtf_terms_free(&dict);
}
END_TEST

START_TEST(prune_leaves_no_better_exchange) {
  /* After pruning, no exchange of a chosen term for an unchosen one lowers
   * the training residual (the exchange passes ran to the end), checked by
   * refitting every such exchange by QR: an independent computation of each
   * residual. Data: a random degree-3 polynomial with half its terms made
   * small, noise 0.01; tolerance 1.3 times the full set's RMS, so that
   * several terms go and the choice among the rest matters. With this seed
   * elimination alone leaves an exchange that helps (checked: the test fails
   * with the exchange passes switched off), so the passes are what it tests. */
  rtf_rng g;
  rtf_rng_seed(&g, 31, 0);
  rtf_terms dict;
  rtf_terms_full(3, &dict, NULL);
  rtf_poly truth;
  random_poly(&dict, &g, &truth);
  for (size_t i = 0; i < dict.n; i += 2) truth.coeff[i] *= 0.03;
  const rtf_poly *tp[RTF_OUT_COUNT] = {[RTF_OUT_X] = &truth};
  rtf_samples s;
  make_samples(2000, &g, tp, 0.01, &s);
  rtf_fit_options fo = {.scale = {S[0], S[1], S[2]}};
  rtf_select_options o = {.fit = fo};
  rtf_selector *sel;
  rtf_error e;
  rtf_select_info info;
  sel = select_to_end(&s, &dict, &o, &info);
  const double tol = 1.3 * info.train_rms;
  ck_assert_int_eq(rtf_select_prune(sel, tol, &e), RTF_OK);
  rtf_poly fit;
  rtf_fit_report rep;
  ck_assert_int_eq(rtf_select_done(sel, &fit, &rep, &e), RTF_OK);
  const size_t k = fit.terms.n;
  ck_assert_uint_lt(k, dict.n);
  ck_assert_uint_gt(k, 1);
  ck_assert_double_le(rep.rms[RTF_OUT_X], tol * (1 + 1e-9));
  const double mine = rep.rms[RTF_OUT_X];
  int a[20], b[20], c[20];
  size_t tried = 0;
  for (size_t j = 0; j < k; j++)
    for (size_t d = 0; d < dict.n; d++) {
      if (rtf_terms_find(&fit.terms, dict.a[d], dict.b[d], dict.c[d]) >= 0) continue;
      for (size_t i = 0; i < k; i++) {
        int sw = i == j;
        a[i] = sw ? dict.a[d] : fit.terms.a[i];
        b[i] = sw ? dict.b[d] : fit.terms.b[i];
        c[i] = sw ? dict.c[d] : fit.terms.c[i];
      }
      rtf_terms t;
      ck_assert_int_eq(rtf_terms_list(k, a, b, c, &t, NULL), RTF_OK);
      rtf_poly out[RTF_OUT_COUNT];
      rtf_fit_report r2;
      ck_assert_int_eq(rtf_fit_dense(&s, &t, RTF_OUTMASK(RTF_OUT_X), &fo, out, &r2, NULL), RTF_OK);
      /* 1e-9 relative: both residuals come from QR on the same rows. */
      ck_assert_msg(r2.rms[RTF_OUT_X] >= mine * (1 - 1e-9),
                    "exchanging term %zu for y^%d dx^%d dy^%d lowers the RMS %.12g -> %.12g", j,
                    dict.a[d], dict.b[d], dict.c[d], mine, r2.rms[RTF_OUT_X]);
      rtf_poly_free(&out[RTF_OUT_X]);
      rtf_terms_free(&t);
      tried++;
    }
  ck_assert_uint_eq(tried, k * (dict.n - k));
  rtf_poly_free(&fit);
  rtf_select_free(sel);
  rtf_samples_free(&s);
  rtf_poly_free(&truth);
  rtf_terms_free(&dict);
}
END_TEST

START_TEST(ols_all_terms_equals_dense) {
  /* Noisy data, degree-5 dictionary, budget = all 56 terms: the selector's own
   * solution (from the compressed problem, before any refit) is the dense
   * least-squares solution, and its training RMS the dense residual. Both are
   * backward stable QR solves of a ~1e3-conditioned problem: 1e-9. */
  rtf_rng g;
  rtf_rng_seed(&g, 10, 0);
  rtf_terms dict;
  rtf_terms_full(5, &dict, NULL);
  rtf_terms t7;
  rtf_terms_full(7, &t7, NULL);
  rtf_poly truth;
  random_poly(&t7, &g, &truth);
  const rtf_poly *tp[RTF_OUT_COUNT] = {[RTF_OUT_DX] = &truth};
  rtf_samples s;
  make_samples(5000, &g, tp, 1e-3, &s);
  rtf_fit_options fo = {.scale = {S[0], S[1], S[2]}, .block_rows = 1234};
  rtf_poly dense[RTF_OUT_COUNT];
  rtf_fit_report rep;
  ck_assert_int_eq(rtf_fit_dense(&s, &dict, RTF_OUTMASK(RTF_OUT_DX), &fo, dense, &rep, NULL),
                   RTF_OK);
  const rtf_select_method *methods[2] = {&rtf_select_ols, &rtf_select_omp};
  for (int m = 0; m < 2; m++) {
    rtf_select_options o = {.fit = fo};
    rtf_selector *sel;
    ck_assert_int_eq(rtf_select_init(methods[m], &s, NULL, &dict, RTF_OUT_DX, &o, &sel, NULL),
                     RTF_OK);
    rtf_select_info info;
    double prev = INFINITY;
    for (;;) {
      ck_assert_int_eq(rtf_select_step(sel, &info, NULL), RTF_OK);
      if (info.stop) break;
      /* A greedy step never increases the residual (projection onto a larger
       * span); 1e-13 relative allows for rounding in the update. */
      ck_assert_double_le(info.train_rms, prev * (1 + 1e-13));
      prev = info.train_rms;
      if (info.nterms == 12) {
        /* Partway: the selector's solution on its 12 terms is the dense
         * least-squares solution on exactly those terms, over all rows. */
        size_t id[12];
        double c12[12];
        int ea[12], eb[12], ec[12];
        rtf_select_current(sel, id, c12);
        for (int i = 0; i < 12; i++)
          ea[i] = dict.a[id[i]], eb[i] = dict.b[id[i]], ec[i] = dict.c[id[i]];
        rtf_terms t12;
        ck_assert_int_eq(rtf_terms_list(12, ea, eb, ec, &t12, NULL), RTF_OK);
        rtf_poly d12[RTF_OUT_COUNT], m12;
        rtf_fit_report r12;
        ck_assert_int_eq(rtf_fit_dense(&s, &t12, RTF_OUTMASK(RTF_OUT_DX), &fo, d12, &r12, NULL),
                         RTF_OK);
        ck_assert_int_eq(rtf_poly_from_scaled(&t12, c12, S, &m12, NULL), RTF_OK);
        ck_assert_double_le(coeff_diff(&m12, &d12[RTF_OUT_DX]), 1e-9);
        ck_assert_double_eq_tol(info.train_rms, r12.rms[RTF_OUT_DX], 1e-9 * r12.rms[RTF_OUT_DX]);
        rtf_poly_free(&m12);
        rtf_poly_free(&d12[RTF_OUT_DX]);
        rtf_terms_free(&t12);
      }
    }
    ck_assert_int_eq(info.stop, RTF_SELECT_BUDGET);
    ck_assert_uint_eq(rtf_select_nterms(sel), dict.n);
    ck_assert_double_eq_tol(info.train_rms, rep.rms[RTF_OUT_DX], 1e-9 * rep.rms[RTF_OUT_DX]);
    size_t idx[56];
    double sc[56], plain[56];
    rtf_select_current(sel, idx, sc);
    /* Back to plain monomials in dictionary order, to compare. */
    for (size_t i = 0; i < dict.n; i++) {
      size_t j = idx[i];
      plain[j] = sc[i] / (pow(S[0], dict.a[j]) * pow(S[1], dict.b[j]) * pow(S[2], dict.c[j]));
    }
    rtf_poly mine;
    rtf_poly_init(&mine, &dict, plain, NULL);
    ck_assert_double_le(coeff_diff(&mine, &dense[RTF_OUT_DX]), 1e-9);
    rtf_poly_free(&mine);
    rtf_select_free(sel);
  }
  rtf_poly_free(&dense[RTF_OUT_DX]);
  rtf_samples_free(&s);
  rtf_poly_free(&truth);
  rtf_terms_free(&dict);
  rtf_terms_free(&t7);
}
END_TEST

START_TEST(heldout_stopping_and_determinism) {
  /* Noise 1e-2 on a degree-4 truth, degree-9 dictionary: held-out error
   * improves while real terms enter, then stalls while noise is fitted; the
   * selection stops after `patience` steps without a new best and keeps the
   * best prefix. Two runs agree exactly. */
  rtf_rng g;
  rtf_rng_seed(&g, 12, 0);
  rtf_terms t4, dict;
  rtf_terms_full(4, &t4, NULL);
  rtf_terms_full(9, &dict, NULL);
  rtf_poly truth;
  random_poly(&t4, &g, &truth);
  const rtf_poly *tp[RTF_OUT_COUNT] = {[RTF_OUT_Z] = &truth};
  rtf_samples tr, ho;
  make_samples(600, &g, tp, 1e-2, &tr);
  make_samples(600, &g, tp, 1e-2, &ho);
  rtf_select_options o = {.patience = 4};
  size_t best = 0, nsteps = 0;
  double besth = INFINITY;
  size_t first[300];
  for (int run = 0; run < 2; run++) {
    rtf_selector *sel;
    rtf_error e;
    ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &tr, &ho, &dict, RTF_OUT_Z, &o, &sel, &e),
                     RTF_OK);
    rtf_select_info info;
    size_t k = 0;
    for (;;) {
      rtf_select_step(sel, &info, &e);
      if (info.stop) break;
      ck_assert(isfinite(info.heldout_rms));
      if (run == 0) {
        first[k] = info.term;
        if (info.heldout_rms < besth) besth = info.heldout_rms, best = info.nterms;
      } else {
        ck_assert_uint_eq(info.term, first[k]);
      }
      k++;
    }
    ck_assert_int_eq(info.stop, RTF_SELECT_HELDOUT);
    if (run == 0) nsteps = k;
    ck_assert_uint_eq(k, nsteps);
    ck_assert_uint_eq(k, best + 4);
    rtf_poly fit;
    ck_assert_int_eq(rtf_select_done(sel, &fit, NULL, &e), RTF_OK);
    ck_assert_uint_eq(fit.terms.n, best);
    /* The best prefix holds most of the 35 true terms and not all 220. */
    ck_assert_uint_ge(best, 10);
    ck_assert_uint_le(best, 80);
    rtf_poly_free(&fit);
    rtf_select_free(sel);
  }
  rtf_samples_free(&tr);
  rtf_samples_free(&ho);
  rtf_poly_free(&truth);
  rtf_terms_free(&t4);
  rtf_terms_free(&dict);
}
END_TEST

START_TEST(selection_failures) {
  rtf_rng g;
  rtf_rng_seed(&g, 13, 0);
  rtf_terms dict;
  rtf_terms_full(4, &dict, NULL); /* 35 terms */
  rtf_poly truth;
  random_poly(&dict, &g, &truth);
  const rtf_poly *tp[RTF_OUT_COUNT] = {[RTF_OUT_X] = &truth};
  rtf_samples s;
  make_samples(200, &g, tp, 0, &s);
  rtf_selector *sel;
  rtf_error e;
  rtf_select_options leg = {.fit = {.basis = RTF_BASIS_LEGENDRE}};
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &s, NULL, &dict, RTF_OUT_X, &leg, &sel, &e),
                   RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "monomial"));
  rtf_samples tiny = s;
  tiny.n = 30;
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &tiny, NULL, &dict, RTF_OUT_X, NULL, &sel, &e),
                   RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "larger than the data"));
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &s, NULL, &dict, RTF_OUT_Y, NULL, &sel, &e),
                   RTF_EINVAL);
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &s, NULL, &dict, 9, NULL, &sel, &e),
                   RTF_EINVAL);
  rtf_samples ho = s;
  ho.n = 0;
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &s, &ho, &dict, RTF_OUT_X, NULL, &sel, &e),
                   RTF_EINVAL);
  ho.n = 10;
  double keep = s.y[3];
  s.y[3] = NAN;
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &s, NULL, &dict, RTF_OUT_X, NULL, &sel, &e),
                   RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "row 3"));
  s.y[3] = keep;
  /* No step taken: done refuses. */
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &s, NULL, &dict, RTF_OUT_X, NULL, &sel, &e),
                   RTF_OK);
  rtf_poly p;
  ck_assert_int_eq(rtf_select_done(sel, &p, NULL, &e), RTF_EINVAL);
  rtf_select_free(sel);
  /* Duplicate information: 3 distinct heights make y^3.. dependent; the
   * selector skips them (exhausted) instead of producing NaN. */
  for (size_t i = 0; i < s.n; i++) s.y[i] = (double)(i % 3) - 1;
  rtf_select_options o = {.fit = {.scale = {1, S[1], S[2]}}};
  ck_assert_int_eq(rtf_select_init(&rtf_select_omp, &s, NULL, &dict, RTF_OUT_X, &o, &sel, &e),
                   RTF_OK);
  rtf_select_info info;
  do rtf_select_step(sel, &info, &e);
  while (!info.stop);
  ck_assert_int_eq(info.stop, RTF_SELECT_EXHAUSTED);
  ck_assert_uint_lt(rtf_select_nterms(sel), dict.n);
  ck_assert_int_eq(rtf_select_done(sel, &p, NULL, &e), RTF_OK);
  /* On y in {-1, 0, 1}, y^a = y^(a-2) for a >= 3: no two chosen terms may be
   * such copies of each other (same dx, dy powers, both a >= 1 of one parity). */
  for (size_t i = 0; i < p.terms.n; i++) {
    ck_assert(isfinite(p.coeff[i]));
    for (size_t j = 0; j < i; j++)
      ck_assert(!(p.terms.b[i] == p.terms.b[j] && p.terms.c[i] == p.terms.c[j] &&
                  p.terms.a[i] >= 1 && p.terms.a[j] >= 1 && p.terms.a[i] % 2 == p.terms.a[j] % 2));
  }
  rtf_poly_free(&p);
  rtf_select_free(sel);
  /* Allocation failures in init. */
  int ok = 0;
  for (long k = 0; k < 80 && !ok; k++) {
    rtf_alloc_fail_after(k);
    int st = rtf_select_init(&rtf_select_ols, &s, NULL, &dict, RTF_OUT_X, NULL, &sel, &e);
    rtf_alloc_fail_after(-1);
    if (st == RTF_OK)
      ok = 1, rtf_select_free(sel);
    else
      ck_assert_int_eq(st, RTF_ENOMEM);
  }
  ck_assert(ok);
  rtf_samples_free(&s);
  rtf_poly_free(&truth);
  rtf_terms_free(&dict);
}
END_TEST

/* A smooth, non-polynomial stand-in for a lens (symmetric like one): out x
 * odd in dx, out y even in dx, both odd under the rotation by pi. */
static void lenslike(double y, double dx, double dy, double *ox, double *oy) {
  double q = 1 + 0.05 * (y * y / 144 + 4 * (dx * dx + dy * dy));
  *ox = (3 * dx + 0.01 * y * y * dx) / q;
  *oy = (-0.8 * y + 3 * dy + 0.002 * y * y * y) / q;
}

START_TEST(workflow_heldout_heights) {
  /* The intended use, small: 11 field heights on +y, a pupil of directions
   * at each, heights 3 and 7 held out whole; both sets mirrored; a parity
   * dense fit and an OLS selection judged on the held-out heights. */
  rtf_rng g;
  rtf_rng_seed(&g, 14, 0);
  const size_t H = 11, P = 300;
  rtf_samples all;
  unsigned char *held = rtf_malloc(H * P);
  ck_assert_int_eq(
      rtf_samples_alloc(&all, H * P, RTF_OUTMASK(RTF_OUT_X) | RTF_OUTMASK(RTF_OUT_Y), NULL),
      RTF_OK);
  for (size_t h = 0; h < H; h++)
    for (size_t j = 0; j < P; j++) {
      size_t i = h * P + j;
      double r = 0.4 * sqrt(rtf_rng_uniform(&g)), th = 2 * M_PI * rtf_rng_uniform(&g);
      all.y[i] = 12.0 * (double)h / (double)(H - 1);
      all.dx[i] = r * cos(th);
      all.dy[i] = r * sin(th);
      lenslike(all.y[i], all.dx[i], all.dy[i], &all.out[RTF_OUT_X][i], &all.out[RTF_OUT_Y][i]);
      held[i] = (h == 3 || h == 7);
    }
  rtf_samples tr0, ho0, tr, ho;
  ck_assert_int_eq(rtf_samples_subset(&all, held, 0, &tr0, NULL), RTF_OK);
  ck_assert_int_eq(rtf_samples_subset(&all, held, 1, &ho0, NULL), RTF_OK);
  ck_assert_int_eq(rtf_samples_mirror(&tr0, &tr, NULL), RTF_OK);
  ck_assert_int_eq(rtf_samples_mirror(&ho0, &ho, NULL), RTF_OK);
  unsigned mask = RTF_OUTMASK(RTF_OUT_X) | RTF_OUTMASK(RTF_OUT_Y);
  rtf_poly dense[RTF_OUT_COUNT];
  rtf_fit_report rep;
  rtf_error e;
  ck_assert_int_eq(rtf_fit_dense_degree(&tr, 7, 1, mask, NULL, dense, &rep, &e), RTF_OK);
  ck_assert_uint_eq(rep.nterms[RTF_OUT_X], 30);
  ck_assert_uint_eq(rep.nterms[RTF_OUT_Y], 40);
  /* Held-out RMS through the evaluator, as the lead's eval will do it. */
  const rtf_poly *pp[2] = {&dense[RTF_OUT_X], &dense[RTF_OUT_Y]};
  rtf_polyeval *ev;
  ck_assert_int_eq(rtf_polyeval_new(pp, 2, &ev, NULL), RTF_OK);
  double *o[2] = {rtf_malloc_array(ho.n, sizeof(double)), rtf_malloc_array(ho.n, sizeof(double))};
  rtf_polyeval_batch(ev, ho.n, ho.y, ho.dx, ho.dy, o);
  double dense_rms[2] = {0, 0};
  for (size_t i = 0; i < ho.n; i++)
    for (int k = 0; k < 2; k++) {
      double d = o[k][i] - ho.out[k ? RTF_OUT_Y : RTF_OUT_X][i];
      dense_rms[k] += d * d;
    }
  for (int k = 0; k < 2; k++) dense_rms[k] = sqrt(dense_rms[k] / (double)ho.n);
  /* The map's series in (y/12)^2 and (2 dx)^2 shrinks by ~0.1 per two
   * degrees: degree 7 leaves at most ~1e-4 of its size 1.4 at the corners of
   * the domain, far less in RMS (observed ~4e-6); unseen interior heights
   * cost little for a smooth map. A wrong mirror, scale or parity gives
   * errors of order 0.1-1 mm. */
  ck_assert_double_lt(dense_rms[0], 1e-4);
  ck_assert_double_lt(dense_rms[1], 1e-4);
  /* OLS from a degree-11 parity dictionary, stopped by the held-out heights;
   * its held-out RMS is the selector's own, on the compressed held-out set:
   * check it against the evaluator. */
  rtf_terms dict;
  rtf_terms_parity(11, RTF_OUT_Y, &dict, NULL);
  rtf_select_options so = {.max_terms = 40};
  rtf_selector *sel;
  ck_assert_int_eq(rtf_select_init(&rtf_select_ols, &tr, &ho, &dict, RTF_OUT_Y, &so, &sel, &e),
                   RTF_OK);
  rtf_select_info info;
  double last = NAN;
  do {
    rtf_select_step(sel, &info, &e);
    if (!info.stop) last = info.heldout_rms;
  } while (!info.stop);
  size_t idx[101];
  double sc[101], scale[3];
  size_t ns = rtf_select_nterms(sel);
  rtf_select_current(sel, idx, sc);
  rtf_select_scale(sel, scale);
  double ss = 0;
  for (size_t i = 0; i < ho.n; i++) {
    double v = 0;
    for (size_t k = 0; k < ns; k++)
      v += sc[k] * pow(ho.y[i] / scale[0], dict.a[idx[k]]) *
           pow(ho.dx[i] / scale[1], dict.b[idx[k]]) * pow(ho.dy[i] / scale[2], dict.c[idx[k]]);
    ss += (v - ho.out[RTF_OUT_Y][i]) * (v - ho.out[RTF_OUT_Y][i]);
  }
  /* Same quantity two ways (compressed triangle vs rows): agreement to
   * rounding, relative 1e-6 of a residual ~1e-6 of the data. */
  ck_assert_double_eq_tol(sqrt(ss / (double)ho.n), last, 1e-6 * last + 1e-13);
  fprintf(stderr,
          "# workflow: dense degree 7 held-out rms x %.3g y %.3g mm; OLS y %zu terms %.3g mm\n",
          dense_rms[0], dense_rms[1], ns, last);
  /* Selection from a larger dictionary does no worse than the dense degree-7
   * set at the same number of terms, the point of selecting. */
  ck_assert_double_le(last, dense_rms[1]);
  rtf_select_free(sel);
  rtf_terms_free(&dict);
  rtf_free(o[0]);
  rtf_free(o[1]);
  rtf_polyeval_free(ev);
  rtf_poly_free(&dense[RTF_OUT_X]);
  rtf_poly_free(&dense[RTF_OUT_Y]);
  rtf_samples_free(&all);
  rtf_samples_free(&tr0);
  rtf_samples_free(&ho0);
  rtf_samples_free(&tr);
  rtf_samples_free(&ho);
  rtf_free(held);
}
END_TEST

int main(void) {
  Suite *s = suite_create("fit");
  TCase *n = tcase_create("nist");
  tcase_add_test(n, nist_filip);
  tcase_add_test(n, nist_longley);
  tcase_add_test(n, nist_norris);
  tcase_add_test(n, nist_wampler);
  tcase_add_test(n, lsq_errors);
  suite_add_tcase(s, n);
  TCase *d = tcase_create("dense");
  tcase_add_test(d, mirror_and_halfrange);
  tcase_add_test(d, dense_exact_recovery);
  tcase_add_test(d, dense_parity_on_mirrored_data);
  tcase_add_test(d, dense_failures);
  suite_add_tcase(s, d);
  TCase *g = tcase_create("select");
  tcase_set_timeout(g, 60);
  tcase_add_test(g, ols_recovers_planted);
  tcase_add_test(g, omp_recovers_planted);
  tcase_add_test(g, truncate_equals_shorter_selection);
  tcase_add_test(g, prune_matches_brute_force);
  tcase_add_test(g, prune_leaves_no_better_exchange);
  tcase_add_test(g, ols_all_terms_equals_dense);
  tcase_add_test(g, heldout_stopping_and_determinism);
  tcase_add_test(g, selection_failures);
  tcase_add_test(g, workflow_heldout_heights);
  suite_add_tcase(s, g);
  return tcheck_run(s);
}
