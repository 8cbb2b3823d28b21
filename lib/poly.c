/* poly.c: term sets, plain-monomial polynomials, basis conversions and the
 * evaluator. Invariant of an evaluator: every monomial it lists is used by at
 * least one output, appears once, and is computed from power tables that hold
 * x^0..x^e for the largest exponent e of each input over all outputs. */
#include "poly.h"

#include <math.h>
#include <string.h>

#include "alloc.h"

const char *rtf_output_name(int output) {
  static const char *const names[RTF_OUT_COUNT] = {"x", "y", "z", "dx", "dy", "dz"};
  return output >= 0 && output < RTF_OUT_COUNT ? names[output] : "?";
}

/* ---------------------------------------------------------------- terms */

static int terms_alloc(rtf_terms *t, size_t n, rtf_error *err) {
  t->n = n;
  /* One block for the three arrays; +1 so that an empty set still owns memory
   * and the pointers are distinct. */
  unsigned char *m = rtf_malloc(3 * n + 1);
  if (!m) {
    t->n = 0;
    t->a = t->b = t->c = NULL;
    return rtf_error_set(err, RTF_ENOMEM, "term set of %zu terms: out of memory", n);
  }
  t->a = m;
  t->b = m + n;
  t->c = m + 2 * n;
  return RTF_OK;
}

void rtf_terms_free(rtf_terms *t) {
  if (!t) return;
  rtf_free(t->a); /* owns the whole block */
  t->n = 0;
  t->a = t->b = t->c = NULL;
}

/* Does the parity rule of `output` allow y^a dx^b dy^c? output < 0: all. */
static int parity_allows(int output, int a, int b, int c) {
  if (output < 0) return 1;
  int odd_total = (output != RTF_OUT_Z && output != RTF_OUT_DZ);
  int odd_dx = (output == RTF_OUT_X || output == RTF_OUT_DX);
  return ((a + b + c) % 2 == odd_total) && (b % 2 == odd_dx);
}

static int terms_graded(int degree, int output, rtf_terms *t, rtf_error *err) {
  t->n = 0;
  t->a = t->b = t->c = NULL;
  if (degree < 0 || degree > RTF_POLY_MAX_DEGREE)
    return rtf_error_set(err, RTF_EINVAL, "polynomial degree %d outside 0..%d", degree,
                         RTF_POLY_MAX_DEGREE);
  if (output >= RTF_OUT_COUNT)
    return rtf_error_set(err, RTF_EINVAL, "output index %d outside 0..%d", output,
                         RTF_OUT_COUNT - 1);
  size_t n = 0;
  for (int pass = 0; pass < 2; pass++) {
    size_t k = 0;
    for (int d = 0; d <= degree; d++)
      for (int a = d; a >= 0; a--)
        for (int b = d - a; b >= 0; b--) {
          int c = d - a - b;
          if (!parity_allows(output, a, b, c)) continue;
          if (pass == 1) {
            t->a[k] = (unsigned char)a;
            t->b[k] = (unsigned char)b;
            t->c[k] = (unsigned char)c;
          }
          k++;
        }
    if (pass == 0) {
      n = k;
      int st = terms_alloc(t, n, err);
      if (st) return st;
    }
  }
  return RTF_OK;
}

int rtf_terms_full(int degree, rtf_terms *t, rtf_error *err) {
  return terms_graded(degree, -1, t, err);
}

int rtf_terms_parity(int degree, int output, rtf_terms *t, rtf_error *err) {
  if (output < 0 || output >= RTF_OUT_COUNT) {
    t->n = 0;
    t->a = t->b = t->c = NULL;
    return rtf_error_set(err, RTF_EINVAL, "output index %d outside 0..%d", output,
                         RTF_OUT_COUNT - 1);
  }
  return terms_graded(degree, output, t, err);
}

int rtf_terms_list(size_t n, const int *a, const int *b, const int *c, rtf_terms *t,
                   rtf_error *err) {
  t->n = 0;
  t->a = t->b = t->c = NULL;
  for (size_t i = 0; i < n; i++) {
    if (a[i] < 0 || b[i] < 0 || c[i] < 0)
      return rtf_error_set(err, RTF_EINVAL, "term %zu: negative exponent (%d, %d, %d)", i, a[i],
                           b[i], c[i]);
    if (a[i] + b[i] + c[i] > RTF_POLY_MAX_DEGREE)
      return rtf_error_set(err, RTF_EINVAL, "term %zu: total degree %d above %d", i,
                           a[i] + b[i] + c[i], RTF_POLY_MAX_DEGREE);
  }
  /* Repeated terms: quadratic check is fine for the few hundred terms a file
   * holds, and needs no scratch memory. */
  for (size_t i = 0; i < n; i++)
    for (size_t j = 0; j < i; j++)
      if (a[i] == a[j] && b[i] == b[j] && c[i] == c[j])
        return rtf_error_set(err, RTF_EINVAL, "term %zu (%d, %d, %d) repeats term %zu", i, a[i],
                             b[i], c[i], j);
  int st = terms_alloc(t, n, err);
  if (st) return st;
  for (size_t i = 0; i < n; i++) {
    t->a[i] = (unsigned char)a[i];
    t->b[i] = (unsigned char)b[i];
    t->c[i] = (unsigned char)c[i];
  }
  return RTF_OK;
}

int rtf_terms_copy(const rtf_terms *src, rtf_terms *dst, rtf_error *err) {
  int st = terms_alloc(dst, src->n, err);
  if (st) return st;
  memcpy(dst->a, src->a, src->n);
  memcpy(dst->b, src->b, src->n);
  memcpy(dst->c, src->c, src->n);
  return RTF_OK;
}

int rtf_terms_degree(const rtf_terms *t) {
  int d = 0;
  for (size_t i = 0; i < t->n; i++) {
    int s = t->a[i] + t->b[i] + t->c[i];
    if (s > d) d = s;
  }
  return d;
}

long rtf_terms_find(const rtf_terms *t, int a, int b, int c) {
  for (size_t i = 0; i < t->n; i++)
    if (t->a[i] == a && t->b[i] == b && t->c[i] == c) return (long)i;
  return -1;
}

/* ---------------------------------------------------------------- polys */

int rtf_poly_init(rtf_poly *p, const rtf_terms *terms, const double *coeff, rtf_error *err) {
  p->coeff = NULL;
  p->terms.n = 0;
  p->terms.a = p->terms.b = p->terms.c = NULL;
  if (coeff)
    for (size_t i = 0; i < terms->n; i++)
      if (!isfinite(coeff[i]))
        return rtf_error_set(err, RTF_EINVAL, "coefficient %zu (y^%d dx^%d dy^%d) is %g", i,
                             terms->a[i], terms->b[i], terms->c[i], coeff[i]);
  int st = rtf_terms_copy(terms, &p->terms, err);
  if (st) return st;
  p->coeff = rtf_calloc(terms->n + 1, sizeof(double));
  if (!p->coeff) {
    rtf_terms_free(&p->terms);
    return rtf_error_set(err, RTF_ENOMEM, "polynomial of %zu terms: out of memory", terms->n);
  }
  if (coeff) memcpy(p->coeff, coeff, terms->n * sizeof(double));
  return RTF_OK;
}

void rtf_poly_free(rtf_poly *p) {
  if (!p) return;
  rtf_terms_free(&p->terms);
  rtf_free(p->coeff);
  p->coeff = NULL;
}

static void power_table(double x, int e, double *p) {
  p[0] = 1;
  for (int k = 1; k <= e; k++) p[k] = p[k - 1] * x;
}

double rtf_poly_eval(const rtf_poly *p, double y, double dx, double dy) {
  double py[RTF_POLY_MAX_DEGREE + 1], px[RTF_POLY_MAX_DEGREE + 1], pz[RTF_POLY_MAX_DEGREE + 1];
  int d = rtf_terms_degree(&p->terms);
  power_table(y, d, py);
  power_table(dx, d, px);
  power_table(dy, d, pz);
  double s = 0;
  for (size_t i = 0; i < p->terms.n; i++)
    s += p->coeff[i] * (py[p->terms.a[i]] * px[p->terms.b[i]] * pz[p->terms.c[i]]);
  return s;
}

int rtf_poly_from_scaled(const rtf_terms *terms, const double *scaled_coeff,
                         const double scale[3], rtf_poly *p, rtf_error *err) {
  p->coeff = NULL;
  p->terms.n = 0;
  p->terms.a = p->terms.b = p->terms.c = NULL;
  for (int k = 0; k < 3; k++)
    if (!(scale[k] > 0) || !isfinite(scale[k]))
      return rtf_error_set(err, RTF_EINVAL, "half-range of input %d is %g: must be positive", k,
                           scale[k]);
  int st = rtf_poly_init(p, terms, scaled_coeff, err);
  if (st) return st;
  for (size_t i = 0; i < terms->n; i++) {
    double den = pow(scale[0], terms->a[i]) * pow(scale[1], terms->b[i]) *
                 pow(scale[2], terms->c[i]);
    p->coeff[i] /= den;
    if (!isfinite(p->coeff[i])) {
      rtf_poly_free(p);
      return rtf_error_set(err, RTF_ERANGE,
                           "term %zu (y^%d dx^%d dy^%d): plain coefficient overflows", i,
                           terms->a[i], terms->b[i], terms->c[i]);
    }
  }
  return RTF_OK;
}

/* ---------------------------------------------------------------- Legendre */

int rtf_legendre_coeffs(int n, double *coef, rtf_error *err) {
  if (n < 0 || n > RTF_LEGENDRE_MAX_DEGREE)
    return rtf_error_set(err, RTF_EINVAL, "Legendre degree %d outside 0..%d", n,
                         RTF_LEGENDRE_MAX_DEGREE);
  /* (k+1) P_{k+1} = (2k+1) u P_k - k P_{k-1}. Every intermediate value is a
   * dyadic rational well inside 53 bits for k <= 20, and the exact quotient
   * is representable, so IEEE division returns it exactly. */
  double prev[RTF_LEGENDRE_MAX_DEGREE + 2] = {0}, cur[RTF_LEGENDRE_MAX_DEGREE + 2] = {0};
  cur[0] = 1;
  for (int k = 0; k < n; k++) {
    double next[RTF_LEGENDRE_MAX_DEGREE + 2] = {0};
    for (int j = 0; j <= k + 1; j++) {
      double t = (j > 0 ? (2.0 * k + 1) * cur[j - 1] : 0) - (double)k * prev[j];
      next[j] = t / (k + 1);
    }
    memcpy(prev, cur, sizeof cur);
    memcpy(cur, next, sizeof cur);
  }
  memcpy(coef, cur, (size_t)(n + 1) * sizeof(double));
  return RTF_OK;
}

int rtf_legendre_to_scaled(const rtf_terms *terms, const double *legendre, double *mono,
                           rtf_error *err) {
  int d = rtf_terms_degree(terms);
  if (d > RTF_LEGENDRE_MAX_DEGREE)
    return rtf_error_set(err, RTF_EINVAL, "Legendre basis of degree %d: at most %d", d,
                         RTF_LEGENDRE_MAX_DEGREE);
  const int D = RTF_LEGENDRE_MAX_DEGREE + 1;
  long *index = rtf_malloc_array((size_t)D * D * D, sizeof(long));
  long double *acc = rtf_calloc(terms->n + 1, sizeof(long double));
  double(*P)[RTF_LEGENDRE_MAX_DEGREE + 1] =
      rtf_malloc_array(RTF_LEGENDRE_MAX_DEGREE + 1, sizeof *P);
  int st = RTF_OK;
  if (!index || !acc || !P) {
    st = rtf_error_set(err, RTF_ENOMEM, "Legendre conversion: out of memory");
    goto out;
  }
  for (long i = 0; i < (long)D * D * D; i++) index[i] = -1;
  for (size_t i = 0; i < terms->n; i++)
    index[((long)terms->a[i] * D + terms->b[i]) * D + terms->c[i]] = (long)i;
  for (int k = 0; k <= d; k++) rtf_legendre_coeffs(k, P[k], NULL);
  /* Closed under lowering an exponent by 2: checked before any arithmetic. */
  for (size_t i = 0; i < terms->n; i++)
    for (int j = terms->a[i]; j >= 0; j -= 2)
      for (int k = terms->b[i]; k >= 0; k -= 2)
        for (int l = terms->c[i]; l >= 0; l -= 2)
          if (index[((long)j * D + k) * D + l] < 0) {
            st = rtf_error_set(err, RTF_EINVAL,
                               "Legendre term %zu (%d, %d, %d) needs monomial (%d, %d, %d), "
                               "which the term set lacks",
                               i, terms->a[i], terms->b[i], terms->c[i], j, k, l);
            goto out;
          }
  for (size_t i = 0; i < terms->n; i++) {
    int a = terms->a[i], b = terms->b[i], c = terms->c[i];
    for (int j = a; j >= 0; j -= 2)
      for (int k = b; k >= 0; k -= 2)
        for (int l = c; l >= 0; l -= 2)
          acc[index[((long)j * D + k) * D + l]] +=
              (long double)legendre[i] * P[a][j] * P[b][k] * P[c][l];
  }
  for (size_t i = 0; i < terms->n; i++) mono[i] = (double)acc[i];
out:
  rtf_free(index);
  rtf_free(acc);
  rtf_free(P);
  return st;
}

/* ---------------------------------------------------------------- evaluator */

/* Rays per block of a batched evaluation: the power tables of a block stay in
 * L1 (3 * 31 * 32 doubles = 24 KB at most) and loops of this fixed count
 * vectorise without remainder handling inside. */
#define BLOCK 32

struct rtf_polyeval {
  size_t nout, nmono, nentry;
  int emax[3];                 /* largest exponent of y, dx, dy */
  unsigned char *ma, *mb, *mc; /* monomials (never the constant) */
  size_t *start;               /* entries of monomial j: start[j] .. start[j+1]-1 */
  unsigned char *ek;           /* output of an entry */
  double *ec;                  /* coefficient of an entry */
  float *ecf;                  /* the same rounded to float */
  double cst[RTF_OUT_COUNT];   /* constant term per output */
  float cstf[RTF_OUT_COUNT];
  size_t ops;
};

void rtf_polyeval_free(rtf_polyeval *ev) {
  if (!ev) return;
  rtf_free(ev->ma);
  rtf_free(ev->start);
  rtf_free(ev->ek);
  rtf_free(ev->ec);
  rtf_free(ev->ecf);
  rtf_free(ev);
}

int rtf_polyeval_new(const rtf_poly *const *polys, size_t npoly, rtf_polyeval **out,
                     rtf_error *err) {
  *out = NULL;
  if (npoly < 1 || npoly > RTF_OUT_COUNT)
    return rtf_error_set(err, RTF_EINVAL, "evaluator of %zu polynomials: need 1..%d", npoly,
                         RTF_OUT_COUNT);
  int dmax = 0;
  size_t total = 0;
  for (size_t k = 0; k < npoly; k++) {
    if (!polys[k]) return rtf_error_set(err, RTF_EINVAL, "evaluator: polynomial %zu is NULL", k);
    int d = rtf_terms_degree(&polys[k]->terms);
    if (d > dmax) dmax = d;
    total += polys[k]->terms.n;
  }
  rtf_polyeval *ev = rtf_calloc(1, sizeof *ev);
  const int D = dmax + 1;
  long *index = rtf_malloc_array((size_t)D * D * D, sizeof(long));
  size_t *count = NULL;
  if (!ev || !index) goto nomem;
  ev->nout = npoly;
  /* Distinct non-constant monomials in graded order (the graded walk makes the
   * order independent of how the polynomials list their terms). */
  for (long i = 0; i < (long)D * D * D; i++) index[i] = -1;
  for (size_t k = 0; k < npoly; k++) {
    const rtf_terms *t = &polys[k]->terms;
    for (size_t i = 0; i < t->n; i++)
      if (polys[k]->coeff[i] != 0 && t->a[i] + t->b[i] + t->c[i] > 0)
        index[((long)t->a[i] * D + t->b[i]) * D + t->c[i]] = 0;
  }
  size_t nm = 0;
  for (int d = 1; d <= dmax; d++)
    for (int a = d; a >= 0; a--)
      for (int b = d - a; b >= 0; b--)
        if (index[((long)a * D + b) * D + (d - a - b)] == 0) nm++;
  ev->nmono = nm;
  ev->ma = rtf_malloc(3 * nm + 1);
  ev->start = rtf_calloc(nm + 1, sizeof(size_t));
  count = rtf_calloc(nm + 1, sizeof(size_t));
  ev->ek = rtf_malloc(total + 1);
  ev->ec = rtf_malloc_array(total + 1, sizeof(double));
  ev->ecf = rtf_malloc_array(total + 1, sizeof(float));
  if (!ev->ma || !ev->start || !count || !ev->ek || !ev->ec || !ev->ecf) goto nomem;
  ev->mb = ev->ma + nm;
  ev->mc = ev->ma + 2 * nm;
  size_t j = 0;
  for (int d = 1; d <= dmax; d++)
    for (int a = d; a >= 0; a--)
      for (int b = d - a; b >= 0; b--) {
        long *slot = &index[((long)a * D + b) * D + (d - a - b)];
        if (*slot != 0) continue;
        *slot = (long)j;
        ev->ma[j] = (unsigned char)a;
        ev->mb[j] = (unsigned char)b;
        ev->mc[j] = (unsigned char)(d - a - b);
        j++;
      }
  /* Entries grouped by monomial (counting sort), outputs ascending within. */
  for (size_t k = 0; k < npoly; k++) {
    const rtf_terms *t = &polys[k]->terms;
    for (size_t i = 0; i < t->n; i++)
      if (polys[k]->coeff[i] != 0 && t->a[i] + t->b[i] + t->c[i] > 0)
        count[index[((long)t->a[i] * D + t->b[i]) * D + t->c[i]]]++;
  }
  for (size_t m = 0; m < nm; m++) ev->start[m + 1] = ev->start[m] + count[m];
  memset(count, 0, (nm + 1) * sizeof(size_t));
  for (size_t k = 0; k < npoly; k++) {
    const rtf_terms *t = &polys[k]->terms;
    for (size_t i = 0; i < t->n; i++) {
      double c = polys[k]->coeff[i];
      if (c == 0) continue;
      if (t->a[i] + t->b[i] + t->c[i] == 0) {
        ev->cst[k] += c;
        continue;
      }
      long m = index[((long)t->a[i] * D + t->b[i]) * D + t->c[i]];
      size_t e = ev->start[m] + count[m]++;
      ev->ek[e] = (unsigned char)k;
      ev->ec[e] = c;
      ev->ecf[e] = (float)c;
    }
    ev->cstf[k] = (float)ev->cst[k];
  }
  ev->nentry = ev->start[nm];
  /* Operation count, mirroring what the evaluation loops do. */
  for (size_t m = 0; m < nm; m++) {
    int e[3] = {ev->ma[m], ev->mb[m], ev->mc[m]};
    int f = 0;
    for (int v = 0; v < 3; v++) {
      if (e[v] > ev->emax[v]) ev->emax[v] = e[v];
      f += e[v] > 0;
    }
    ev->ops += (size_t)(f - 1);
  }
  for (int v = 0; v < 3; v++)
    if (ev->emax[v] > 1) ev->ops += (size_t)(ev->emax[v] - 1);
  ev->ops += 2 * ev->nentry;
  rtf_free(index);
  rtf_free(count);
  *out = ev;
  return RTF_OK;
nomem:
  rtf_free(index);
  rtf_free(count);
  rtf_polyeval_free(ev);
  return rtf_error_set(err, RTF_ENOMEM, "evaluator of %zu terms: out of memory", total);
}

size_t rtf_polyeval_noutputs(const rtf_polyeval *ev) { return ev->nout; }
size_t rtf_polyeval_nmonomials(const rtf_polyeval *ev) { return ev->nmono; }
size_t rtf_polyeval_ops(const rtf_polyeval *ev) { return ev->ops; }

void rtf_polyeval_one(const rtf_polyeval *ev, double y, double dx, double dy, double *out) {
  double p[3][RTF_POLY_MAX_DEGREE + 1];
  power_table(y, ev->emax[0], p[0]);
  power_table(dx, ev->emax[1], p[1]);
  power_table(dy, ev->emax[2], p[2]);
  for (size_t k = 0; k < ev->nout; k++) out[k] = ev->cst[k];
  for (size_t m = 0; m < ev->nmono; m++) {
    double v = p[0][ev->ma[m]] * p[1][ev->mb[m]] * p[2][ev->mc[m]];
    for (size_t e = ev->start[m]; e < ev->start[m + 1]; e++) out[ev->ek[e]] += ev->ec[e] * v;
  }
}

/* The batched loop, written once for double and float. A monomial with one
 * factor is that power-table row itself; with two or three, one or two
 * multiplies per ray. Rows of the power tables are only filled up to the
 * largest exponent in use. */
#define DEFINE_BATCH(NAME, T, COEF, CST)                                                    \
  void NAME(const rtf_polyeval *ev, size_t n, const T *y, const T *dx, const T *dy,         \
            T *const *out) {                                                                \
    T p[3][RTF_POLY_MAX_DEGREE + 1][BLOCK];                                                 \
    T acc[RTF_OUT_COUNT][BLOCK];                                                            \
    T mv[BLOCK];                                                                            \
    const T *in[3] = {y, dx, dy};                                                           \
    for (size_t i0 = 0; i0 < n; i0 += BLOCK) {                                              \
      size_t nb = n - i0 < BLOCK ? n - i0 : BLOCK;                                          \
      for (int v = 0; v < 3; v++) {                                                         \
        for (size_t i = 0; i < BLOCK; i++) p[v][1][i] = i < nb ? in[v][i0 + i] : 0;         \
        for (int e = 2; e <= ev->emax[v]; e++)                                              \
          for (size_t i = 0; i < BLOCK; i++) p[v][e][i] = p[v][e - 1][i] * p[v][1][i];      \
      }                                                                                     \
      for (size_t k = 0; k < ev->nout; k++)                                                 \
        for (size_t i = 0; i < BLOCK; i++) acc[k][i] = ev->CST[k];                          \
      for (size_t m = 0; m < ev->nmono; m++) {                                              \
        const T *f[3];                                                                      \
        int nf = 0;                                                                         \
        if (ev->ma[m]) f[nf++] = p[0][ev->ma[m]];                                           \
        if (ev->mb[m]) f[nf++] = p[1][ev->mb[m]];                                           \
        if (ev->mc[m]) f[nf++] = p[2][ev->mc[m]];                                           \
        const T *val = f[0];                                                                \
        if (nf == 2) {                                                                      \
          for (size_t i = 0; i < BLOCK; i++) mv[i] = f[0][i] * f[1][i];                     \
          val = mv;                                                                         \
        } else if (nf == 3) {                                                               \
          for (size_t i = 0; i < BLOCK; i++) mv[i] = f[0][i] * f[1][i] * f[2][i];           \
          val = mv;                                                                         \
        }                                                                                   \
        for (size_t e = ev->start[m]; e < ev->start[m + 1]; e++) {                          \
          T c = ev->COEF[e];                                                                \
          T *a = acc[ev->ek[e]];                                                            \
          for (size_t i = 0; i < BLOCK; i++) a[i] += c * val[i];                            \
        }                                                                                   \
      }                                                                                     \
      for (size_t k = 0; k < ev->nout; k++) memcpy(out[k] + i0, acc[k], nb * sizeof(T));    \
    }                                                                                       \
  }

DEFINE_BATCH(rtf_polyeval_batch, double, ec, cst)
DEFINE_BATCH(rtf_polyeval_batch_f, float, ecf, cstf)
