/* test_poly.c: term sets, scaled and Legendre conversions, and the evaluator
 * (scalar, batched, float32) against independent references. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rtf.h"
#include "tcheck.h"

static long binom(int n, int k) {
  long r = 1;
  for (int i = 1; i <= k; i++) r = r * (n - k + i) / i;
  return r;
}

START_TEST(full_counts_and_order) {
  for (int d = 0; d <= RTF_POLY_MAX_DEGREE; d++) {
    rtf_terms t;
    ck_assert_int_eq(rtf_terms_full(d, &t, NULL), RTF_OK);
    ck_assert_uint_eq(t.n, (size_t)binom(d + 3, 3));
    ck_assert_int_eq(rtf_terms_degree(&t), d);
    /* Graded: total degree ascending, then a descending, then b descending. */
    for (size_t i = 1; i < t.n; i++) {
      int d0 = t.a[i - 1] + t.b[i - 1] + t.c[i - 1], d1 = t.a[i] + t.b[i] + t.c[i];
      ck_assert(d0 < d1 || (d0 == d1 && (t.a[i - 1] > t.a[i] ||
                                         (t.a[i - 1] == t.a[i] && t.b[i - 1] > t.b[i]))));
    }
    rtf_terms_free(&t);
  }
  rtf_terms t;
  rtf_terms_full(16, &t, NULL);
  ck_assert_uint_eq(t.n, 969);
  ck_assert_int_eq(rtf_terms_find(&t, 0, 0, 0), 0);
  ck_assert_int_eq(rtf_terms_find(&t, 1, 0, 0), 1); /* y, dx, dy come first */
  ck_assert_int_eq(rtf_terms_find(&t, 0, 0, 1), 3);
  ck_assert_int_eq(rtf_terms_find(&t, 17, 0, 0), -1);
  rtf_terms_free(&t);
}
END_TEST

START_TEST(parity_counts) {
  rtf_terms t;
  /* The counts an independent check found at degree 7: 30 terms for out x,
   * 40 for out y. */
  ck_assert_int_eq(rtf_terms_parity(7, RTF_OUT_X, &t, NULL), RTF_OK);
  ck_assert_uint_eq(t.n, 30);
  rtf_terms_free(&t);
  rtf_terms_parity(7, RTF_OUT_Y, &t, NULL);
  ck_assert_uint_eq(t.n, 40);
  rtf_terms_free(&t);
  /* Degree 9: 55 / 70 (same check). */
  rtf_terms_parity(9, RTF_OUT_DX, &t, NULL);
  ck_assert_uint_eq(t.n, 55);
  rtf_terms_free(&t);
  rtf_terms_parity(9, RTF_OUT_DY, &t, NULL);
  ck_assert_uint_eq(t.n, 70);
  rtf_terms_free(&t);
  for (int d = 0; d <= 16; d++) {
    /* The three parity classes plus the one no output uses (even total, odd
     * in dx) partition the full set; each term obeys its rule. */
    size_t sum = 0;
    for (int k = 0; k < RTF_OUT_COUNT; k++) {
      rtf_terms_parity(d, k, &t, NULL);
      for (size_t i = 0; i < t.n; i++) {
        int tot = t.a[i] + t.b[i] + t.c[i];
        int odd = k != RTF_OUT_Z && k != RTF_OUT_DZ;
        ck_assert_int_eq(tot % 2, odd);
        ck_assert_int_eq(t.b[i] % 2, k == RTF_OUT_X || k == RTF_OUT_DX);
      }
      if (k == RTF_OUT_X || k == RTF_OUT_Y || k == RTF_OUT_Z) sum += t.n;
      rtf_terms_free(&t);
    }
    size_t other = 0; /* even total, odd in dx: counted by brute force */
    for (int a = 0; a <= d; a++)
      for (int b = 0; a + b <= d; b++)
        for (int c = 0; a + b + c <= d; c++)
          if ((a + b + c) % 2 == 0 && b % 2 == 1) other++;
    ck_assert_uint_eq(sum + other, (size_t)binom(d + 3, 3));
  }
}
END_TEST

START_TEST(term_errors) {
  rtf_terms t;
  rtf_error e;
  ck_assert_int_eq(rtf_terms_full(-1, &t, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_terms_full(31, &t, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "31"));
  ck_assert_int_eq(rtf_terms_parity(5, 6, &t, &e), RTF_EINVAL);
  int a[] = {1, 0, 1}, b[] = {0, 2, 0}, c[] = {0, 1, 0};
  ck_assert_int_eq(rtf_terms_list(3, a, b, c, &t, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "term 2"));
  int neg[] = {-1};
  ck_assert_int_eq(rtf_terms_list(1, neg, b, c, &t, &e), RTF_EINVAL);
  int big[] = {31};
  ck_assert_int_eq(rtf_terms_list(1, big, b, c, &t, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_terms_list(2, a, b, c, &t, &e), RTF_OK);
  ck_assert_uint_eq(t.n, 2);
  ck_assert_int_eq(t.b[1], 2); /* order kept */
  rtf_terms_free(&t);
  rtf_terms_free(&t); /* twice is harmless */
  ck_assert_int_eq(rtf_terms_list(0, a, b, c, &t, &e), RTF_OK);
  ck_assert_uint_eq(t.n, 0);
  rtf_terms_free(&t);
}
END_TEST

/* Random coefficients of a realistic size, random points in the box. */
static double urand(rtf_rng *g, double lo, double hi) {
  return lo + (hi - lo) * rtf_rng_uniform(g);
}

START_TEST(scaled_to_plain_preserves_values) {
  rtf_terms t;
  rtf_terms_full(12, &t, NULL);
  rtf_rng g;
  rtf_rng_seed(&g, 11, 0);
  double *sc = rtf_malloc_array(t.n, sizeof(double));
  for (size_t i = 0; i < t.n; i++) sc[i] = urand(&g, -1, 1);
  const double s[3] = {12.5, 0.41, 0.37};
  rtf_poly p;
  ck_assert_int_eq(rtf_poly_from_scaled(&t, sc, s, &p, NULL), RTF_OK);
  ck_assert_uint_eq(p.terms.n, t.n); /* same terms, same sparsity */
  for (int k = 0; k < 200; k++) {
    double y = urand(&g, -s[0], s[0]), dx = urand(&g, -s[1], s[1]), dy = urand(&g, -s[2], s[2]);
    double ref = 0, mag = 0;
    for (size_t i = 0; i < t.n; i++) {
      double v = sc[i] * pow(y / s[0], t.a[i]) * pow(dx / s[1], t.b[i]) * pow(dy / s[2], t.c[i]);
      ref += v;
      mag += fabs(v);
    }
    /* 1e-12 relative to the sum of magnitudes: each plain term differs from the
     * scaled one by a few roundings (pow, division), ~1e-15 each. */
    ck_assert_double_le(fabs(rtf_poly_eval(&p, y, dx, dy) - ref), 1e-12 * mag);
  }
  rtf_poly_free(&p);
  rtf_error e;
  const double bad[3] = {1, 0, 1};
  rtf_poly_free(&p); /* p is an output: the call below overwrites it */
  ck_assert_int_eq(rtf_poly_from_scaled(&t, sc, bad, &p, &e), RTF_EINVAL);
  ck_assert_ptr_null(p.coeff); /* nothing half built */
  rtf_free(sc);
  rtf_terms_free(&t);
}
END_TEST

START_TEST(legendre_coefficients_exact) {
  /* Closed form, in integers: P_n has coefficient (-1)^j C(n,j) C(2n-2j,n)/2^n
   * at u^(n-2j). Every value is below 2^53, so equality must be exact. */
  for (int n = 0; n <= RTF_LEGENDRE_MAX_DEGREE; n++) {
    double c[RTF_LEGENDRE_MAX_DEGREE + 1];
    ck_assert_int_eq(rtf_legendre_coeffs(n, c, NULL), RTF_OK);
    for (int k = 0; k <= n; k++) {
      double ref = 0;
      if ((n - k) % 2 == 0) {
        int j = (n - k) / 2;
        int64_t num = binom(n, j) * binom(2 * n - 2 * j, n);
        ck_assert(num < (INT64_C(1) << 53));
        ref = ldexp((double)num, -n) * (j % 2 ? -1 : 1);
      }
      ck_assert_msg(c[k] == ref, "P_%d coefficient %d: %.17g vs %.17g", n, k, c[k], ref);
    }
  }
  double c[3];
  ck_assert_int_eq(rtf_legendre_coeffs(21, c, NULL), RTF_EINVAL);
}
END_TEST

static double legendre_value(int n, double u) {
  double p0 = 1, p1 = u;
  if (n == 0) return 1;
  for (int k = 1; k < n; k++) {
    double p2 = ((2 * k + 1) * u * p1 - k * p0) / (k + 1);
    p0 = p1;
    p1 = p2;
  }
  return p1;
}

START_TEST(legendre_to_monomials) {
  /* One product, by hand: P2(u) P2(v) = (3u^2-1)(3v^2-1)/4. */
  rtf_terms t;
  rtf_terms_full(4, &t, NULL);
  double *L = rtf_calloc(t.n, sizeof(double)), *m = rtf_calloc(t.n, sizeof(double));
  L[rtf_terms_find(&t, 2, 2, 0)] = 1;
  ck_assert_int_eq(rtf_legendre_to_scaled(&t, L, m, NULL), RTF_OK);
  for (size_t i = 0; i < t.n; i++) {
    double want = 0;
    if (t.a[i] == 2 && t.b[i] == 2 && t.c[i] == 0) want = 9.0 / 4;
    if (t.a[i] == 2 && t.b[i] == 0 && t.c[i] == 0) want = -3.0 / 4;
    if (t.a[i] == 0 && t.b[i] == 2 && t.c[i] == 0) want = -3.0 / 4;
    if (t.a[i] == 0 && t.b[i] == 0 && t.c[i] == 0) want = 1.0 / 4;
    ck_assert(m[i] == want);
  }
  rtf_free(L);
  rtf_free(m);
  rtf_terms_free(&t);
  /* A whole parity set with random coefficients: same values everywhere. */
  rtf_terms_parity(14, RTF_OUT_Y, &t, NULL);
  L = rtf_malloc_array(t.n, sizeof(double));
  m = rtf_malloc_array(t.n, sizeof(double));
  rtf_rng g;
  rtf_rng_seed(&g, 5, 0);
  for (size_t i = 0; i < t.n; i++) L[i] = urand(&g, -1, 1);
  ck_assert_int_eq(rtf_legendre_to_scaled(&t, L, m, NULL), RTF_OK);
  for (int k = 0; k < 100; k++) {
    double u = urand(&g, -1, 1), v = urand(&g, -1, 1), w = urand(&g, -1, 1);
    double ref = 0, got = 0, mag = 0;
    for (size_t i = 0; i < t.n; i++) {
      ref +=
          L[i] * legendre_value(t.a[i], u) * legendre_value(t.b[i], v) * legendre_value(t.c[i], w);
      double mv = m[i] * pow(u, t.a[i]) * pow(v, t.b[i]) * pow(w, t.c[i]);
      got += mv;
      mag += fabs(mv);
    }
    /* The monomial form cancels: its terms reach `mag`, far above the value;
     * 1e-14 of that is a few roundings per term. */
    ck_assert_double_le(fabs(got - ref), 1e-14 * mag);
  }
  rtf_free(L);
  rtf_free(m);
  rtf_terms_free(&t);
  /* A set not closed under lowering exponents by 2 is refused. */
  int a[] = {2, 0}, b[] = {0, 0}, c[] = {0, 1};
  rtf_terms_list(2, a, b, c, &t, NULL);
  double l2[2] = {1, 1}, m2[2];
  rtf_error e;
  ck_assert_int_eq(rtf_legendre_to_scaled(&t, l2, m2, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "(0, 0, 0)"));
  rtf_terms_free(&t);
}
END_TEST

/* Plain polynomial with coefficients of a realistic RTF size: scaled
 * coefficients in [-1, 1] over half-ranges s. */
static void random_poly(rtf_terms *t, const double s[3], rtf_rng *g, rtf_poly *p) {
  double *sc = rtf_malloc_array(t->n + 1, sizeof(double));
  for (size_t i = 0; i < t->n; i++) sc[i] = urand(g, -1, 1);
  ck_assert_int_eq(rtf_poly_from_scaled(t, sc, s, p, NULL), RTF_OK);
  rtf_free(sc);
}

START_TEST(evaluator_matches_reference) {
  const double s[3] = {10, 0.4, 0.4};
  rtf_rng g;
  rtf_rng_seed(&g, 3, 0);
  rtf_terms tx, ty, tz, tf;
  rtf_terms_parity(9, RTF_OUT_X, &tx, NULL);
  rtf_terms_parity(9, RTF_OUT_Y, &ty, NULL);
  rtf_terms_parity(8, RTF_OUT_Z, &tz, NULL);
  rtf_terms_full(6, &tf, NULL);
  rtf_poly P[4];
  random_poly(&tx, s, &g, &P[0]);
  random_poly(&ty, s, &g, &P[1]);
  random_poly(&tz, s, &g, &P[2]);
  random_poly(&tf, s, &g, &P[3]); /* overlaps all the others */
  const rtf_poly *pp[4] = {&P[0], &P[1], &P[2], &P[3]};
  rtf_polyeval *ev;
  ck_assert_int_eq(rtf_polyeval_new(pp, 4, &ev, NULL), RTF_OK);
  ck_assert_uint_eq(rtf_polyeval_noutputs(ev), 4);
  /* Union: full degree 9 minus (even total & odd dx) of degree 7..9 and the
   * constant. Computed independently by marking. */
  size_t want = 0;
  for (int a = 0; a <= 9; a++)
    for (int b = 0; a + b <= 9; b++)
      for (int c = 0; a + b + c <= 9; c++) {
        int tot = a + b + c;
        if (tot == 0) continue;
        if (tot <= 6 || tot % 2 == 1 || (tot == 8 && b % 2 == 0)) want++;
      }
  ck_assert_uint_eq(rtf_polyeval_nmonomials(ev), want);
  enum { N = 1000 + 33 };
  static double y[N], dx[N], dy[N], o[4][N];
  double *out[4] = {o[0], o[1], o[2], o[3]};
  for (int i = 0; i < N; i++) {
    y[i] = urand(&g, -s[0], s[0]);
    dx[i] = urand(&g, -s[1], s[1]);
    dy[i] = urand(&g, -s[2], s[2]);
  }
  rtf_polyeval_batch(ev, N, y, dx, dy, out);
  for (int i = 0; i < N; i++) {
    double one[4];
    rtf_polyeval_one(ev, y[i], dx[i], dy[i], one);
    for (int k = 0; k < 4; k++) {
      double ref = rtf_poly_eval(&P[k], y[i], dx[i], dy[i]);
      double mag = 0;
      for (size_t j = 0; j < P[k].terms.n; j++)
        mag += fabs(P[k].coeff[j] * pow(y[i], P[k].terms.a[j]) * pow(dx[i], P[k].terms.b[j]) *
                    pow(dy[i], P[k].terms.c[j]));
      /* Same products in the same order up to the summation order: agreement
       * to a few roundings of the largest term. */
      ck_assert_double_le(fabs(one[k] - ref), 1e-14 * mag);
      ck_assert_double_le(fabs(o[k][i] - one[k]), 1e-14 * mag);
    }
  }
  /* Short batches (tails shorter than a block). */
  double t1[4];
  double *o1[4] = {&t1[0], &t1[1], &t1[2], &t1[3]};
  rtf_polyeval_batch(ev, 1, y + 7, dx + 7, dy + 7, o1);
  for (int k = 0; k < 4; k++) ck_assert_double_le(fabs(t1[k] - o[k][7]), 1e-14 * (1 + fabs(t1[k])));
  rtf_polyeval_free(ev);
  for (int k = 0; k < 4; k++) rtf_poly_free(&P[k]);
  rtf_terms_free(&tx);
  rtf_terms_free(&ty);
  rtf_terms_free(&tz);
  rtf_terms_free(&tf);
}
END_TEST

START_TEST(evaluator_ops_count) {
  /* p0 = 1 + 2y + 3y^2 dx, p1 = y^2 dx + dy^3; monomials y, y^2 dx, dy^3.
   * Horner: p0 = ((3 dx) y + 2) y + 1 (1 multiply, 2 multiply-adds: 5),
   * p1 = (1 dx) y^2 + (1 dy^3) (2 multiplies, 1 multiply-add: 4). Power
   * tables: y^2 (1 multiply), dy^2, dy^3 (2). Total 12. */
  int a0[] = {0, 1, 2}, b0[] = {0, 0, 1}, c0[] = {0, 0, 0};
  int a1[] = {2, 0}, b1[] = {1, 0}, c1[] = {0, 3};
  rtf_terms t0, t1;
  rtf_terms_list(3, a0, b0, c0, &t0, NULL);
  rtf_terms_list(2, a1, b1, c1, &t1, NULL);
  double k0[] = {1, 2, 3}, k1[] = {1, 1};
  rtf_poly p0, p1;
  rtf_poly_init(&p0, &t0, k0, NULL);
  rtf_poly_init(&p1, &t1, k1, NULL);
  const rtf_poly *pp[2] = {&p0, &p1};
  rtf_polyeval *ev;
  ck_assert_int_eq(rtf_polyeval_new(pp, 2, &ev, NULL), RTF_OK);
  ck_assert_uint_eq(rtf_polyeval_nmonomials(ev), 3);
  ck_assert_uint_eq(rtf_polyeval_ops(ev), 12);
  double out[2];
  rtf_polyeval_one(ev, 2, 3, 0.5, out);
  ck_assert_double_eq(out[0], 1 + 4 + 3 * 4 * 3);
  ck_assert_double_eq(out[1], 12 + 0.125);
  rtf_polyeval_free(ev);
  rtf_error e;
  ck_assert_int_eq(rtf_polyeval_new(pp, 0, &ev, &e), RTF_EINVAL);
  ck_assert_int_eq(rtf_polyeval_new(pp, 7, &ev, &e), RTF_EINVAL);
  /* A hand-made term set beyond the degree limit is refused, not overrun. */
  unsigned char big[1] = {31}, zero[1] = {0};
  rtf_terms hand = {1, big, zero, zero};
  rtf_poly ph;
  ck_assert_int_eq(rtf_poly_init(&ph, &hand, NULL, &e), RTF_EINVAL);
  double one1 = 1;
  rtf_poly fake = {hand, &one1};
  const rtf_poly *pf[1] = {&fake};
  ck_assert_int_eq(rtf_polyeval_new(pf, 1, &ev, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "degree 31"));
  const rtf_poly *pn[2] = {&p0, NULL};
  ck_assert_int_eq(rtf_polyeval_new(pn, 2, &ev, &e), RTF_EINVAL);
  ck_assert_ptr_null(ev);
  double nan = NAN;
  rtf_poly bad;
  ck_assert_int_eq(rtf_poly_init(&bad, &t1, (double[]){1, nan}, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "coefficient 1"));
  rtf_poly_free(&p0);
  rtf_poly_free(&p1);
  rtf_terms_free(&t0);
  rtf_terms_free(&t1);
}
END_TEST

START_TEST(float32_within_bound) {
  /* Bound for one output at one ray, first order in the unit roundoff
   * u = 2^-24: rounding the inputs (relative u each, raised to total degree
   * <= d: d u), building the powers and the monomial (<= d u), rounding the
   * coefficient and multiplying (2 u), and summing N terms (N u), each times
   * that term's magnitude: |f - d| <= (2d + 2 + N) u sum|c m|. 1.1 covers the
   * second-order terms. */
  const double s[3] = {10, 0.4, 0.4};
  rtf_rng g;
  rtf_rng_seed(&g, 9, 0);
  const int deg = 10;
  rtf_terms t;
  rtf_terms_full(deg, &t, NULL);
  rtf_poly p;
  random_poly(&t, s, &g, &p);
  const rtf_poly *pp[1] = {&p};
  rtf_polyeval *ev;
  ck_assert_int_eq(rtf_polyeval_new(pp, 1, &ev, NULL), RTF_OK);
  enum { N = 500 };
  static double y[N], dx[N], dy[N], od[N];
  static float yf[N], dxf[N], dyf[N], of[N];
  for (int i = 0; i < N; i++) {
    y[i] = urand(&g, -s[0], s[0]);
    dx[i] = urand(&g, -s[1], s[1]);
    dy[i] = urand(&g, -s[2], s[2]);
    yf[i] = (float)y[i];
    dxf[i] = (float)dx[i];
    dyf[i] = (float)dy[i];
  }
  double *o1[1] = {od};
  float *o2[1] = {of};
  rtf_polyeval_batch(ev, N, y, dx, dy, o1);
  rtf_polyeval_batch_f(ev, N, yf, dxf, dyf, o2);
  const double u = ldexp(1, -24);
  double worst = 0;
  for (int i = 0; i < N; i++) {
    double mag = 0;
    for (size_t j = 0; j < t.n; j++)
      mag += fabs(p.coeff[j] * pow(y[i], t.a[j]) * pow(dx[i], t.b[j]) * pow(dy[i], t.c[j]));
    double bound = 1.1 * (2 * deg + 2 + (double)t.n) * u * mag;
    double d = fabs((double)of[i] - od[i]);
    ck_assert_double_le(d, bound);
    if (d / mag > worst) worst = d / mag;
  }
  /* And the float path really is single precision: errors of order u appear. */
  ck_assert_double_gt(worst, 0.01 * u);
  rtf_polyeval_free(ev);
  rtf_poly_free(&p);
  rtf_terms_free(&t);
}
END_TEST

/* Sum |c m| of p at one point: the scale of its rounding errors. */
static double poly_mag(const rtf_poly *p, double y, double dx, double dy) {
  double mag = 0;
  for (size_t j = 0; j < p->terms.n; j++)
    mag += fabs(p->coeff[j] * pow(y, p->terms.a[j]) * pow(dx, p->terms.b[j]) *
                pow(dy, p->terms.c[j]));
  return mag;
}

/* Sparse sets as greedy selections leave them: random subsets of the
 * degree-15 parity dictionaries, plus one set in y and dy only and one in dx
 * only, so that different outputs take different orders of the inputs and
 * chains of every length occur. */
static void sparse_sets(int round, const double s[3], rtf_rng *g, rtf_poly P[6]) {
  static const int outs[4] = {RTF_OUT_X, RTF_OUT_Y, RTF_OUT_DX, RTF_OUT_DY};
  for (int k = 0; k < 4; k++) {
    rtf_terms d, t;
    rtf_terms_parity(15, outs[k], &d, NULL);
    int a[128], b[128], c[128]; /* want is at most 10 + 7 * 10 = 80 */
    size_t m = 0, want = 10 + 7 * (size_t)(round + k);
    for (size_t i = 0; i < d.n && m < want; i++)
      if ((double)(d.n - i) * rtf_rng_uniform(g) < (double)(want - m))
        a[m] = d.a[i], b[m] = d.b[i], c[m] = d.c[i], m++;
    ck_assert_int_eq(rtf_terms_list(m, a, b, c, &t, NULL), RTF_OK);
    random_poly(&t, s, g, &P[k]);
    rtf_terms_free(&d);
    rtf_terms_free(&t);
  }
  int a4[] = {9, 7, 7, 3, 1, 0, 0}, c4[] = {0, 2, 4, 4, 0, 3, 1}, z[7] = {0};
  int b5[] = {11, 8, 5, 4, 1};
  rtf_terms t4, t5;
  rtf_terms_list(7, a4, z, c4, &t4, NULL);
  rtf_terms_list(5, z, b5, z, &t5, NULL);
  random_poly(&t4, s, g, &P[4]);
  random_poly(&t5, s, g, &P[5]);
  rtf_terms_free(&t4);
  rtf_terms_free(&t5);
}

START_TEST(evaluator_sparse_sets) {
  const double s[3] = {10, 0.4, 0.4};
  rtf_rng g;
  rtf_rng_seed(&g, 17, 0);
  for (int round = 0; round < 8; round++) {
    rtf_poly P[6];
    const rtf_poly *pp[6];
    sparse_sets(round, s, &g, P);
    for (int k = 0; k < 6; k++) pp[k] = &P[k];
    rtf_polyeval *ev;
    ck_assert_int_eq(rtf_polyeval_new(pp, 6, &ev, NULL), RTF_OK);
    enum { N = 64 + 5 };
    double y[N], dx[N], dy[N], o[6][N];
    float yf[N], dxf[N], dyf[N], of[6][N];
    double *out[6] = {o[0], o[1], o[2], o[3], o[4], o[5]};
    float *outf[6] = {of[0], of[1], of[2], of[3], of[4], of[5]};
    for (int i = 0; i < N; i++) {
      y[i] = urand(&g, -s[0], s[0]);
      dx[i] = urand(&g, -s[1], s[1]);
      dy[i] = urand(&g, -s[2], s[2]);
      yf[i] = (float)y[i], dxf[i] = (float)dx[i], dyf[i] = (float)dy[i];
    }
    rtf_polyeval_batch(ev, N, y, dx, dy, out);
    rtf_polyeval_batch_f(ev, N, yf, dxf, dyf, outf);
    for (int i = 0; i < N; i++) {
      double one[6];
      rtf_polyeval_one(ev, y[i], dx[i], dy[i], one);
      for (int k = 0; k < 6; k++) {
        /* Each coefficient passes through at most two roundings per later
         * step of its Horner sums (at most n of them) and its power-table
         * entries carry at most one per degree: (2 n + 15) u sum |c m|, with
         * u = 2^-53, or 2^-24 plus 15 u for the rounded inputs in float. A
         * wrong table row or chain would be off by the size of a term. */
        double mag = poly_mag(&P[k], y[i], dx[i], dy[i]), n = (double)P[k].terms.n;
        double ref = rtf_poly_eval(&P[k], y[i], dx[i], dy[i]);
        double bd = 1.1 * (2 * n + 15) * ldexp(1, -53) * mag;
        double bf = 1.1 * (2 * n + 30 + 2) * ldexp(1, -24) * mag;
        ck_assert_double_le(fabs(one[k] - ref), bd);
        ck_assert_double_le(fabs(o[k][i] - ref), bd);
        ck_assert_double_le(fabs((double)of[k][i] - ref), bf);
      }
      /* A ray alone gives the bits it gives within a batch (the wide and the
       * one-vector loops do the same operations per ray). */
      double o1[6], *p1[6] = {&o1[0], &o1[1], &o1[2], &o1[3], &o1[4], &o1[5]};
      float f1[6], *q1[6] = {&f1[0], &f1[1], &f1[2], &f1[3], &f1[4], &f1[5]};
      rtf_polyeval_batch(ev, 1, y + i, dx + i, dy + i, p1);
      rtf_polyeval_batch_f(ev, 1, yf + i, dxf + i, dyf + i, q1);
      for (int k = 0; k < 6; k++) {
        ck_assert_double_eq(o1[k], o[k][i]);
        ck_assert_float_eq(f1[k], of[k][i]);
      }
    }
    rtf_polyeval_free(ev);
    for (int k = 0; k < 6; k++) rtf_poly_free(&P[k]);
  }
}
END_TEST

/* The machine code written for an evaluator (x86-64 with AVX2 and FMA)
 * gives the bits of the interpreted AVX2 loops (RTF_POLY_JIT=0): the same
 * operations in the same order, each a * b + c one fused multiply-add. On
 * sparse sets (chains of every length and shape), a dense degree-12 set (36
 * power-table rows, more than the code keeps in registers), an output with
 * no terms and one with only a constant, in double and float, for batch
 * lengths around the vector widths. A wrong instruction, operand or row
 * would be off by the size of a term. */
static void evals_bitwise_equal(const rtf_poly *const *pp, size_t np, const double s[3],
                                rtf_rng *g) {
  rtf_polyeval *a, *b;
  ck_assert_int_eq(setenv("RTF_POLY_JIT", "0", 1), 0);
  ck_assert_int_eq(rtf_polyeval_new(pp, np, &b, NULL), RTF_OK);
  ck_assert_int_eq(unsetenv("RTF_POLY_JIT"), 0);
  ck_assert_int_eq(rtf_polyeval_new(pp, np, &a, NULL), RTF_OK);
  enum { N = 1003 };
  static double y[N], dx[N], dy[N], oa[6][N], ob[6][N];
  static float yf[N], dxf[N], dyf[N], fa[6][N], fb[6][N];
  for (int i = 0; i < N; i++) {
    y[i] = urand(g, -s[0], s[0]), dx[i] = urand(g, -s[1], s[1]), dy[i] = urand(g, -s[2], s[2]);
    yf[i] = (float)y[i], dxf[i] = (float)dx[i], dyf[i] = (float)dy[i];
  }
  static const size_t lens[] = {1, 3, 4, 5, 7, 8, 9, 13, 16, 33, N};
  for (size_t l = 0; l < sizeof lens / sizeof lens[0]; l++) {
    const size_t n = lens[l];
    double *pa[6], *pb[6];
    float *qa[6], *qb[6];
    for (int k = 0; k < 6; k++) pa[k] = oa[k], pb[k] = ob[k], qa[k] = fa[k], qb[k] = fb[k];
    rtf_polyeval_batch(a, n, y, dx, dy, pa);
    rtf_polyeval_batch(b, n, y, dx, dy, pb);
    rtf_polyeval_batch_f(a, n, yf, dxf, dyf, qa);
    rtf_polyeval_batch_f(b, n, yf, dxf, dyf, qb);
    for (size_t k = 0; k < np; k++) {
      ck_assert_mem_eq(oa[k], ob[k], n * sizeof(double));
      ck_assert_mem_eq(fa[k], fb[k], n * sizeof(float));
    }
  }
  rtf_polyeval_free(a);
  rtf_polyeval_free(b);
}

START_TEST(machine_code_matches_interpreter) {
  const double s[3] = {10, 0.4, 0.4};
  rtf_rng g;
  rtf_rng_seed(&g, 41, 0);
  for (int round = 0; round < 6; round++) {
    rtf_poly P[6];
    const rtf_poly *pp[6];
    sparse_sets(round, s, &g, P);
    for (int k = 0; k < 6; k++) pp[k] = &P[k];
    evals_bitwise_equal(pp, 6, s, &g);
    for (int k = 0; k < 6; k++) rtf_poly_free(&P[k]);
  }
  rtf_terms full, one;
  rtf_terms_full(12, &full, NULL);
  int z[1] = {0};
  rtf_terms_list(1, z, z, z, &one, NULL);
  rtf_poly P[4];
  random_poly(&full, s, &g, &P[0]);
  rtf_poly_init(&P[1], &one, NULL, NULL); /* all zero: no term at all */
  double c = 0.625;
  rtf_poly_init(&P[2], &one, &c, NULL); /* a constant alone */
  random_poly(&full, s, &g, &P[3]);
  const rtf_poly *pp[4] = {&P[0], &P[1], &P[2], &P[3]};
  evals_bitwise_equal(pp, 4, s, &g);
  for (int k = 0; k < 4; k++) rtf_poly_free(&P[k]);
  rtf_terms_free(&full);
  rtf_terms_free(&one);
  /* The largest set a model may hold: dense at RTF_POLY_MAX_DEGREE, whose
   * program is long enough for every jump and pool offset to need its wide
   * encoding, beside a sparse output of the same degree. */
  rtf_terms top;
  ck_assert_int_eq(rtf_terms_full(RTF_POLY_MAX_DEGREE, &top, NULL), RTF_OK);
  rtf_poly Q[2];
  random_poly(&top, s, &g, &Q[0]);
  for (size_t i = 0; i < top.n; i++)
    if (i % 7) Q[0].coeff[i] = 0; /* every seventh term kept: a sparse set */
  random_poly(&top, s, &g, &Q[1]);
  const rtf_poly *qq[2] = {&Q[0], &Q[1]};
  evals_bitwise_equal(qq, 2, s, &g);
  rtf_poly_free(&Q[0]);
  rtf_poly_free(&Q[1]);
  rtf_terms_free(&top);
}
END_TEST

/* rtf_polyeval_write_c: the generated function, compiled here without
 * contraction of multiply-adds, gives the bits of rtf_polyeval_one (it is
 * meant to do the same operations in the same order), and agrees with the
 * plain monomial sums of rtf_poly_eval to the rounding bound of the test
 * above; a name that is not a C identifier and a stream that cannot be
 * written are refused. */
START_TEST(generated_c_matches) {
  const double s[3] = {10, 0.4, 0.4};
  rtf_rng g;
  rtf_rng_seed(&g, 29, 0);
  static const char *const labels[6] = {"x", "y", "dx", "dy", "a", "b"};
  for (int round = 0; round < 4; round++) {
    rtf_poly P[6];
    const rtf_poly *pp[6];
    sparse_sets(2 * round, s, &g, P);
    for (int k = 0; k < 6; k++) pp[k] = &P[k];
    rtf_polyeval *ev;
    ck_assert_int_eq(rtf_polyeval_new(pp, 6, &ev, NULL), RTF_OK);
    /* -Wall -Wextra -Werror: the generated code must compile cleanly in a
     * user's strict build too; labels only change comments. */
    void *h;
    void *sym = tcheck_generated(ev, "gen_fn", 0, "-std=c99 -O2 -ffp-contract=off -Wall -Wextra -Werror", &h);
    void (*fn)(size_t, const double *, const double *, const double *, double *const *);
    memcpy(&fn, &sym, sizeof sym);
    enum { N = 203 }; /* odd: the vector loop and the one-ray tail both run */
    double y[N], dx[N], dy[N], o[6][N];
    double *out[6] = {o[0], o[1], o[2], o[3], o[4], o[5]};
    for (int i = 0; i < N; i++) {
      y[i] = urand(&g, -s[0], s[0]);
      dx[i] = urand(&g, -s[1], s[1]);
      dy[i] = urand(&g, -s[2], s[2]);
    }
    fn(N, y, dx, dy, out);
    for (int i = 0; i < N; i++) {
      double one[6];
      rtf_polyeval_one(ev, y[i], dx[i], dy[i], one);
      for (int k = 0; k < 6; k++) {
        ck_assert_msg(memcmp(&one[k], &o[k][i], sizeof(double)) == 0,
                      "round %d output %d ray %d: generated %.17g, evaluator %.17g", round, k, i,
                      o[k][i], one[k]);
        double mag = poly_mag(&P[k], y[i], dx[i], dy[i]), n = (double)P[k].terms.n;
        double ref = rtf_poly_eval(&P[k], y[i], dx[i], dy[i]);
        ck_assert_double_le(fabs(o[k][i] - ref), (2 * n + 15) * 0x1p-53 * mag);
      }
    }
    tcheck_generated_close(h);
    /* The float version on the inputs rounded to float: within the float
     * bound of evaluator_sparse_sets (coefficients and inputs rounded once,
     * then float arithmetic), and of the built-in float evaluator too. */
    sym = tcheck_generated(ev, "gen_fn_f", 1, "-std=c99 -O2 -ffp-contract=off -Wall -Wextra -Werror", &h);
    void (*ff)(size_t, const float *, const float *, const float *, float *const *);
    memcpy(&ff, &sym, sizeof sym);
    float yf[N], dxf[N], dyf[N], of[6][N], bf_[6][N];
    float *outf[6] = {of[0], of[1], of[2], of[3], of[4], of[5]};
    float *refb[6] = {bf_[0], bf_[1], bf_[2], bf_[3], bf_[4], bf_[5]};
    for (int i = 0; i < N; i++) yf[i] = (float)y[i], dxf[i] = (float)dx[i], dyf[i] = (float)dy[i];
    ff(N, yf, dxf, dyf, outf);
    rtf_polyeval_batch_f(ev, N, yf, dxf, dyf, refb);
    for (int i = 0; i < N; i++)
      for (int k = 0; k < 6; k++) {
        double mag = poly_mag(&P[k], y[i], dx[i], dy[i]), n = (double)P[k].terms.n;
        double ref = rtf_poly_eval(&P[k], y[i], dx[i], dy[i]);
        double bf = 1.1 * (2 * n + 30 + 2) * ldexp(1, -24) * mag;
        ck_assert_double_le(fabs((double)of[k][i] - ref), bf);
        ck_assert_double_le(fabs((double)of[k][i] - (double)bf_[k][i]), 2 * bf);
      }
    tcheck_generated_close(h);
    rtf_error e;
    if (round == 0) {
      FILE *f = fopen("/dev/null", "r");
      ck_assert_ptr_nonnull(f);
      ck_assert_int_eq(rtf_polyeval_write_c(ev, "gen_fn", labels, f, &e), RTF_EIO);
      fclose(f);
      ck_assert_int_eq(rtf_polyeval_write_c(ev, "2fast", NULL, stdout, &e), RTF_EINVAL);
      ck_assert_ptr_nonnull(strstr(e.msg, "'2fast'"));
      ck_assert_int_eq(rtf_polyeval_write_c(ev, "a-b", NULL, stdout, &e), RTF_EINVAL);
    }
    rtf_polyeval_free(ev);
    for (int k = 0; k < 6; k++) rtf_poly_free(&P[k]);
  }
  /* Polynomials that leave inputs unused (a constant, one in dy alone) still
   * compile cleanly, and agree with the evaluator to the bit. */
  int z[2] = {0, 0}, c2[2] = {0, 3};
  rtf_terms t;
  ck_assert_int_eq(rtf_terms_list(2, z, z, c2, &t, NULL), RTF_OK);
  rtf_poly q;
  const double qc[2] = {0.25, -1.5};
  ck_assert_int_eq(rtf_poly_init(&q, &t, qc, NULL), RTF_OK);
  const rtf_poly *qp[1] = {&q};
  rtf_polyeval *ev;
  ck_assert_int_eq(rtf_polyeval_new(qp, 1, &ev, NULL), RTF_OK);
  void *h;
  void *sym = tcheck_generated(ev, "gen_dy", 0, "-std=c99 -O2 -ffp-contract=off -Wall -Wextra -Werror", &h);
  void (*fn)(size_t, const double *, const double *, const double *, double *const *);
  memcpy(&fn, &sym, sizeof sym);
  double y[5] = {1, 2, 3, 4, 5}, dy[5] = {0.1, -0.2, 0.3, 0.4, -0.5}, o[5];
  double *out[1] = {o};
  fn(5, y, y, dy, out);
  for (int i = 0; i < 5; i++) {
    double one;
    rtf_polyeval_one(ev, y[i], y[i], dy[i], &one);
    ck_assert(memcmp(&one, &o[i], sizeof one) == 0);
  }
  tcheck_generated_close(h);
  rtf_polyeval_free(ev);
  rtf_poly_free(&q);
  rtf_terms_free(&t);
}
END_TEST

START_TEST(evaluator_horner_ops) {
  /* p0 = 2 y dx^3 + 3 y dx = y dx (2 dx^2 + 3): one chain in dx with one
   * multiply-add (2), the final dx (1), the final y (1); the table needs dx^2
   * (1): 5 operations. p1 has only zero coefficients: it costs nothing and
   * gives 0. */
  int a0[] = {1, 1}, b0[] = {3, 1}, c0[] = {0, 0};
  rtf_terms t0;
  rtf_terms_list(2, a0, b0, c0, &t0, NULL);
  rtf_poly p0, p1;
  rtf_poly_init(&p0, &t0, (double[]){2, 3}, NULL);
  rtf_poly_init(&p1, &t0, NULL, NULL);
  const rtf_poly *pp[2] = {&p0, &p1};
  rtf_polyeval *ev;
  ck_assert_int_eq(rtf_polyeval_new(pp, 2, &ev, NULL), RTF_OK);
  ck_assert_uint_eq(rtf_polyeval_ops(ev), 5);
  ck_assert_uint_eq(rtf_polyeval_nmonomials(ev), 2);
  double out[2];
  rtf_polyeval_one(ev, 3, 0.5, 7, out);
  ck_assert_double_eq(out[0], 2 * 3 * 0.125 + 3 * 3 * 0.5);
  ck_assert_double_eq(out[1], 0);
  double y = 3, dx = 0.5, dy = 7, o0, o1;
  double *o[2] = {&o0, &o1};
  rtf_polyeval_batch(ev, 1, &y, &dx, &dy, o);
  ck_assert_double_eq(o0, out[0]); /* exact in binary: no rounding to differ */
  ck_assert_double_eq(o1, 0);
  rtf_polyeval_free(ev);
  rtf_poly_free(&p0);
  rtf_poly_free(&p1);
  rtf_terms_free(&t0);
}
END_TEST

START_TEST(allocation_failures) {
  /* Make allocation k fail for k = 0, 1, ...: each call reports ENOMEM and
   * leaves nothing behind, until one succeeds. */
  rtf_terms t;
  rtf_terms_full(5, &t, NULL);
  rtf_poly p;
  rtf_poly_init(&p, &t, NULL, NULL);
  const rtf_poly *pp[1] = {&p};
  int ok = 0;
  for (long k = 0; k < 50 && !ok; k++) {
    rtf_alloc_fail_after(k);
    rtf_polyeval *ev = NULL;
    rtf_error e;
    int st = rtf_polyeval_new(pp, 1, &ev, &e);
    rtf_alloc_fail_after(-1);
    if (st == RTF_OK) {
      ok = 1;
      rtf_polyeval_free(ev);
    } else {
      ck_assert_int_eq(st, RTF_ENOMEM);
      ck_assert_ptr_null(ev);
    }
  }
  ck_assert(ok);
  ok = 0;
  for (long k = 0; k < 50 && !ok; k++) {
    rtf_alloc_fail_after(k);
    double L[56] = {0}, m[56];
    int st = rtf_legendre_to_scaled(&t, L, m, NULL);
    rtf_alloc_fail_after(-1);
    if (st == RTF_OK)
      ok = 1;
    else
      ck_assert_int_eq(st, RTF_ENOMEM);
  }
  ck_assert(ok);
  rtf_poly_free(&p);
  rtf_terms_free(&t);
}
END_TEST

int main(void) {
  Suite *s = suite_create("poly");
  TCase *tc = tcase_create("poly");
  tcase_add_test(tc, full_counts_and_order);
  tcase_add_test(tc, parity_counts);
  tcase_add_test(tc, term_errors);
  tcase_add_test(tc, scaled_to_plain_preserves_values);
  tcase_add_test(tc, legendre_coefficients_exact);
  tcase_add_test(tc, legendre_to_monomials);
  tcase_add_test(tc, evaluator_matches_reference);
  tcase_add_test(tc, evaluator_ops_count);
  tcase_add_test(tc, float32_within_bound);
  tcase_add_test(tc, evaluator_sparse_sets);
  tcase_add_test(tc, evaluator_horner_ops);
  tcase_add_test(tc, generated_c_matches);
  tcase_add_test(tc, machine_code_matches_interpreter);
  tcase_add_test(tc, allocation_failures);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
