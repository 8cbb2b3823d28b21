/* poly.c: term sets, plain-monomial polynomials, basis conversions and the
 * evaluator. Invariant of an evaluator: every non-zero term of every output
 * is one step of exactly one Horner chain of that output, and the power
 * tables hold x^1..x^e for the largest power e of each input any chain uses. */
#include "poly.h"

#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "alloc.h"

/* Machine code for the chains (see "machine code" below). */
#if defined(__x86_64__) && defined(__GNUC__) && defined(__linux__)
#define HAVE_JIT 1
#include <stdlib.h>
#include <sys/mman.h>
#endif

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
  if (rtf_terms_degree(terms) > RTF_POLY_MAX_DEGREE)
    return rtf_error_set(err, RTF_EINVAL, "polynomial of degree %d: at most %d",
                         rtf_terms_degree(terms), RTF_POLY_MAX_DEGREE);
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

int rtf_poly_from_scaled(const rtf_terms *terms, const double *scaled_coeff, const double scale[3],
                         rtf_poly *p, rtf_error *err) {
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
    double den =
        pow(scale[0], terms->a[i]) * pow(scale[1], terms->b[i]) * pow(scale[2], terms->c[i]);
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

/* Each output is a nested Horner scheme in an order (v0, v1, v2) of the
 * inputs chosen for it at build time:
 *   p = sum_i v0^i sum_j v1^j sum_k c_ijk v2^k,
 * each sum in Horner form over the exponents present, from the highest down;
 * a gap of g between consecutive exponents is one multiply by the power-table
 * row x^g, and a lowest exponent e > 0 one final multiply by x^e. An inner
 * chain is the run of terms sharing (i, j): it starts from its highest
 * coefficient and takes one multiply-add per further term. Its value is folded
 * into the middle accumulator with one multiply-add, and a finished middle
 * sum into the outer one likewise. An output of N terms thus costs 2 (N - 1)
 * operations plus one multiply per chain (inner, middle or outer) whose lowest
 * exponent is not 0; no monomial is ever formed or stored, so a sparse set
 * costs what its terms cost, the accumulators stay in registers and nothing
 * is gathered. Plain sums of coefficient times monomial (shared between
 * outputs) cost more: every monomial needs its own multiplies on top of the
 * 2 N, and storing and reloading them made sparse sets run at about two
 * thirds of the operations per second of dense ones (bench/eval_poly). The
 * order chosen is the one of fewest operations counting the output's power-
 * table rows, then of fewest chains (each has a fixed overhead). */
#define NOROW 0xffffu
#define ROWS (3 * (RTF_POLY_MAX_DEGREE + 1))

/* Flags of a chain: it starts / ends its middle sum, and (when it ends the
 * middle sum) that middle sum starts / ends the outer one. */
enum { BEGIN1 = 1, END1 = 2, BEGIN0 = 4, END0 = 8 };

typedef struct hchain {
  unsigned s0, s1; /* its terms: steps s0 .. s1 - 1, the first only a coefficient */
  /* Power-table rows (v * (RTF_POLY_MAX_DEGREE + 1) + e; NOROW for none):
   * fin ends the chain, g1 / g0 are the gaps of the middle / outer multiply-
   * add, f1 / f0 end the middle / outer sum. */
  unsigned short fin, g1, f1, g0, f0;
  unsigned char flags;
} hchain;

struct rtf_polyeval {
  size_t nout, nmono, nchain, nstep;
  int emax[3];      /* highest power-table row of y, dx, dy in use */
  size_t *cr;       /* chains of output k: cr[k] .. cr[k + 1] - 1 */
  hchain *ch;       /* chains of all outputs, in evaluation order */
  unsigned short *srow; /* power-table row of a step (unused for a chain's first) */
  double *sc;       /* coefficient of a step */
  float *scf;       /* the same rounded to float */
  size_t ops;
  /* machine code of the chains (NULL: none), its length, its two functions
   * (double, float) and their coefficients in the order they take them,
   * each broadcast to a vector (in the same mapping) */
  void *jit;
  size_t jitlen;
  void (*jd)(void *scratch, const void *coef, const void *const *ends, long negbytes);
  void (*jf)(void *scratch, const void *coef, const void *const *ends, long negbytes);
  const double *jc;
  const float *jcf;
};

void rtf_polyeval_free(rtf_polyeval *ev) {
  if (!ev) return;
  rtf_free(ev->cr);
  rtf_free(ev->ch);
  rtf_free(ev->srow);
  rtf_free(ev->sc);
  rtf_free(ev->scf);
#ifdef HAVE_JIT
  if (ev->jit) munmap(ev->jit, ev->jitlen); /* the code and its coefficients */
#endif
  rtf_free(ev);
}

/* Power-table row of x_v^e, raising rowmax[v] to e. */
static unsigned short use_row(int v, int e, int rowmax[3]) {
  if (e > rowmax[v]) rowmax[v] = e;
  return (unsigned short)(v * (RTF_POLY_MAX_DEGREE + 1) + e);
}

/* Chains of one output from its n terms in nested order (exponents ex[j] of
 * v0, v1, v2 = perm[0..2], descending lexicographically; coefficients cf[j]).
 * Writes chains and steps from ch / srow / sc unless ch is NULL (a dry run to
 * cost an order). Returns the operations, power tables aside; raises
 * rowmax[v] to the highest power of input v used, adds the chains to *nch. */
static size_t plan_chains(size_t n, const unsigned char (*ex)[3], const double *cf,
                          const int perm[3], hchain *ch, unsigned short *srow, double *sc,
                          size_t step0, size_t *nch, int rowmax[3]) {
  size_t ops = 0, c = 0;
  int prev0 = -1; /* v0 exponent of the previous middle sum */
  for (size_t j0 = 0; j0 < n;) {
    size_t j1 = j0 + 1;
    while (j1 < n && ex[j1][0] == ex[j0][0] && ex[j1][1] == ex[j0][1]) j1++;
    hchain h = {(unsigned)(step0 + j0), (unsigned)(step0 + j1), NOROW, NOROW, NOROW, NOROW,
                NOROW, 0};
    for (size_t j = j0; j < j1; j++) {
      unsigned short r = NOROW;
      if (j > j0) r = use_row(perm[2], ex[j - 1][2] - ex[j][2], rowmax), ops += 2;
      if (ch) srow[step0 + j] = r, sc[step0 + j] = cf[j];
    }
    if (ex[j1 - 1][2] > 0) h.fin = use_row(perm[2], ex[j1 - 1][2], rowmax), ops++;
    if (j0 == 0 || ex[j0 - 1][0] != ex[j0][0])
      h.flags |= BEGIN1;
    else
      h.g1 = use_row(perm[1], ex[j0 - 1][1] - ex[j0][1], rowmax), ops += 2;
    if (j1 == n || ex[j1][0] != ex[j0][0]) {
      h.flags |= END1;
      if (ex[j0][1] > 0) h.f1 = use_row(perm[1], ex[j0][1], rowmax), ops++;
      if (prev0 < 0)
        h.flags |= BEGIN0;
      else
        h.g0 = use_row(perm[0], prev0 - ex[j0][0], rowmax), ops += 2;
      prev0 = ex[j0][0];
      if (j1 == n) {
        h.flags |= END0;
        if (ex[j0][0] > 0) h.f0 = use_row(perm[0], ex[j0][0], rowmax), ops++;
      }
    }
    if (ch) ch[c] = h;
    c++;
    j0 = j1;
  }
  *nch += c;
  return ops;
}

/* The non-zero coefficients of cube (index (a * D + b) * D + c) in nested
 * order for perm, into ex / cf; returns their number. */
static size_t nested_terms(const double *cube, int dmax, const int perm[3], unsigned char (*ex)[3],
                           double *cf) {
  const int D = dmax + 1;
  size_t n = 0;
  for (int i0 = dmax; i0 >= 0; i0--)
    for (int i1 = dmax - i0; i1 >= 0; i1--)
      for (int i2 = dmax - i0 - i1; i2 >= 0; i2--) {
        int e[3];
        e[perm[0]] = i0, e[perm[1]] = i1, e[perm[2]] = i2;
        double c = cube[((long)e[0] * D + e[1]) * D + e[2]];
        if (c == 0) continue;
        ex[n][0] = (unsigned char)i0, ex[n][1] = (unsigned char)i1, ex[n][2] = (unsigned char)i2;
        cf[n++] = c;
      }
  return n;
}

#ifdef HAVE_JIT
/* The chains of all outputs as one flat program, from which the machine code
 * below is written: a chain's first and last operations fused with their
 * neighbours, so that a chain of one term (most of a sparse set) is one
 * operation. The operations and their roundings are those of
 * rtf_polyeval_one, every x * r + c one fused multiply-add, as the AVX2
 * loops of DEFINE_BATCH contract them. Kinds (s, a1,
 * a0: the chain, middle and outer sums; c the coefficient; R1, R2 the power-
 * table rows r1, r2):
 *   S0    s = c
 *   STEP  s = s R1 + c          FIN    s = s R1
 *   A1C   a1 = c                A1CF   a1 = c R1
 *   A1FC  a1 = a1 R2 + c        A1FCF  a1 = a1 R2 + c R1
 *   STEPC1 a1 = s R1 + c        STEPF1 a1 = a1 R2 + (s R1 + c)
 *   FINC1 a1 = s R1             FINF1  a1 = a1 R2 + s R1
 *   C0    a0 = a1               F0     a0 = a0 R1 + a1
 *   M1C0  a0 = a1 R1            M1F0   a0 = a0 R2 + a1 R1
 *   M0    a0 = a0 R1            OUT    output r1 = a0, a0 = 0
 *   END   the end of the program. */
typedef struct xop {
  double c;               /* coefficient, for the kinds that take one */
  float cf;               /* the same rounded to float */
  unsigned char k, r1, r2; /* kind; power-table rows (or OUT's output) */
} xop;
enum {
  X_S0, X_STEP, X_FIN, X_A1C, X_A1CF, X_A1FC, X_A1FCF, X_STEPC1, X_STEPF1, X_FINC1,
  X_FINF1, X_C0, X_F0, X_M1C0, X_M1F0, X_M0, X_OUT, X_END, X_KINDS
};

static xop xo(int k, unsigned r1, unsigned r2, double c) {
  xop o = {c, (float)c, (unsigned char)k, (unsigned char)r1, (unsigned char)r2};
  return o;
}

/* The program of ev's chains (rtf_free it), or NULL out of memory. */
static xop *build_program(const rtf_polyeval *ev) {
  xop *o = rtf_malloc_array(ev->nstep + 4 * ev->nchain + ev->nout + 1, sizeof(xop));
  if (!o) return NULL;
  size_t m = 0;
  for (size_t k = 0; k < ev->nout; k++) {
    for (size_t ci = ev->cr[k]; ci < ev->cr[k + 1]; ci++) {
      const hchain *h = &ev->ch[ci];
      const int begin1 = h->flags & BEGIN1;
      const unsigned g1 = begin1 ? 0 : h->g1;
      const double c0 = ev->sc[h->s0];
      if (h->s1 - h->s0 == 1) {
        if (h->fin == NOROW)
          o[m++] = xo(begin1 ? X_A1C : X_A1FC, 0, g1, c0);
        else
          o[m++] = xo(begin1 ? X_A1CF : X_A1FCF, h->fin, g1, c0);
      } else {
        o[m++] = xo(X_S0, 0, 0, c0);
        for (size_t j = h->s0 + 1; j + 1 < h->s1; j++) o[m++] = xo(X_STEP, ev->srow[j], 0, ev->sc[j]);
        const size_t j = h->s1 - 1;
        if (h->fin == NOROW) {
          o[m++] = xo(begin1 ? X_STEPC1 : X_STEPF1, ev->srow[j], g1, ev->sc[j]);
        } else {
          o[m++] = xo(X_STEP, ev->srow[j], 0, ev->sc[j]);
          o[m++] = xo(begin1 ? X_FINC1 : X_FINF1, h->fin, g1, 0);
        }
      }
      if (!(h->flags & END1)) continue;
      const int begin0 = h->flags & BEGIN0;
      if (h->f1 == NOROW)
        o[m++] = begin0 ? xo(X_C0, 0, 0, 0) : xo(X_F0, h->g0, 0, 0);
      else
        o[m++] = xo(begin0 ? X_M1C0 : X_M1F0, h->f1, begin0 ? 0 : h->g0, 0);
      if ((h->flags & END0) && h->f0 != NOROW) o[m++] = xo(X_M0, h->f0, 0, 0);
    }
    o[m++] = xo(X_OUT, (unsigned)k, 0, 0);
  }
  o[m++] = xo(X_END, 0, 0, 0);
  return o;
}

/* ------------------------------------------------ machine code (x86-64) */

/* On x86-64 with AVX2 and FMA the batched loops run the chains as machine
 * code written for this evaluator when it is built: the program above as
 * straight-line AVX2 instructions, one vector of rays per pass of a loop,
 * the power-table rows and the sums in registers, the coefficients as
 * memory operands: what a compiler makes of generated C, with no
 * interpretation left per block. The interpreted loops below spend more
 * than two thirds of their instructions reading chains and branching on
 * their shapes (243 instructions per ray against 68 for generated C, OLS 40
 * on dgauss28deg, cachegrind), and a table of operations dispatched by
 * computed jumps ran slower still (its jumps mispredict). The roundings are
 * those of the interpreted AVX2 loops (the same power tables, each
 * x * r + c one fused multiply-add, the same order), so both give the same
 * bits. The code is written into an anonymous mapping that is then made
 * read-only and executable; where the system refuses that (or RTF_POLY_JIT
 * is 0 in the environment when the evaluator is built) the interpreted
 * loops run. */

enum { R_AX = 0, R_DX = 2, R_SI = 6, R_DI = 7 };

typedef struct jbuf {
  unsigned char *b;
  size_t n, cap;
} jbuf;

static void jb(jbuf *j, unsigned x) {
  if (j->n < j->cap) j->b[j->n] = (unsigned char)x;
  j->n++; /* past cap: counted, not written (the caller sized it) */
}
static void j32(jbuf *j, long v) {
  for (int i = 0; i < 4; i++) jb(j, (unsigned)((unsigned long)v >> (8 * i)) & 0xff);
}
/* Three-byte VEX prefix of a 256-bit instruction: map 1 = 0F, 2 = 0F38;
 * reg, vvvv and the base / rm register (bit 3 only matters). */
static void vex(jbuf *j, int map, int w, int pp, int reg, int vvvv, int rm) {
  jb(j, 0xc4);
  jb(j, (unsigned)((((~reg >> 3) & 1) << 7) | (1 << 6) | (((~rm >> 3) & 1) << 5) | map));
  jb(j, (unsigned)((w << 7) | ((~vvvv & 15) << 3) | (1 << 2) | pp));
}
/* opc reg, vvvv, [base + disp32] (base one of rax, rdx, rsi, rdi: no SIB) */
static void vmem(jbuf *j, int map, int w, int pp, int opc, int reg, int vvvv, int base,
                 long disp) {
  vex(j, map, w, pp, reg, vvvv, base);
  jb(j, (unsigned)opc);
  jb(j, (unsigned)(0x80 | ((reg & 7) << 3) | base));
  j32(j, disp);
}
/* opc reg, vvvv, rm (registers) */
static void vreg(jbuf *j, int map, int w, int pp, int opc, int reg, int vvvv, int rm) {
  vex(j, map, w, pp, reg, vvvv, rm);
  jb(j, (unsigned)opc);
  jb(j, (unsigned)(0xc0 | ((reg & 7) << 3) | (rm & 7)));
}

/* The instructions, double (dbl = 1: ...pd) or float (...ps). The code
 * runs one vector of rays per pass of its loop, at byte offset rcx (from
 * -n 32 up to 0) from the ends of the input and output arrays, whose
 * pointers are at rdx + 8 i (y, dx, dy, then the outputs). It forms the
 * power-table rows itself, x^e = x^(e-1) x as the interpreted loops do:
 * the twelve the program uses most in ymm4..15, the others at rdi + 32 r
 * (scratch). Coefficient i, broadcast to a whole vector, is at rsi + 32 i;
 * ymm0..2 hold the chain, middle and outer sums, ymm3 a scratch value. */
enum { J_S = 0, J_A1 = 1, J_A0 = 2, J_T = 3, J_RREG0 = 4, J_NRREG = 12 };
typedef struct jit_isa {
  jbuf *j;
  int dbl;
  signed char rreg[ROWS]; /* register of a row, or -1 */
} jit_isa;
/* An operand: a register (reg >= 0) or memory at [base + disp]. */
typedef struct jopd {
  int reg, base;
  long disp;
} jopd;
static long rowdisp(unsigned r) { return (long)r * 32; }
static jopd o_reg(int r) {
  jopd o = {r, 0, 0};
  return o;
}
static jopd o_row(const jit_isa *x, unsigned r) {
  jopd o = {x->rreg[r], R_DI, rowdisp(r)};
  return o;
}
static jopd o_coef(size_t i) {
  jopd o = {-1, R_SI, 32L * (long)i};
  return o;
}
/* d = [m] */
static void j_load(jit_isa *x, int d, jopd m) { vmem(x->j, 1, 0, x->dbl, 0x10, d, 0, m.base, m.disp); }
/* d = a */
static void j_mov(jit_isa *x, int d, jopd a) {
  if (a.reg >= 0)
    vreg(x->j, 1, 0, x->dbl, 0x28, d, 0, a.reg);
  else
    j_load(x, d, a);
}
/* d = d r + a (one rounding; r a row) */
static void j_fma(jit_isa *x, int d, jopd r, jopd a) {
  if (r.reg >= 0 && a.reg >= 0)
    vreg(x->j, 2, x->dbl, 1, 0xa8, d, r.reg, a.reg); /* vfmadd213: d = r d + a */
  else if (r.reg >= 0)
    vmem(x->j, 2, x->dbl, 1, 0xa8, d, r.reg, a.base, a.disp);
  else if (a.reg >= 0)
    vmem(x->j, 2, x->dbl, 1, 0x98, d, a.reg, r.base, r.disp); /* vfmadd132: d = d [r] + a */
  else
    j_load(x, J_T, r), vmem(x->j, 2, x->dbl, 1, 0xa8, d, J_T, a.base, a.disp);
}
/* d = a b */
static void j_mul(jit_isa *x, int d, jopd a, jopd b) {
  if (a.reg < 0 && b.reg >= 0) {
    jopd t = a;
    a = b, b = t;
  }
  if (a.reg < 0) j_load(x, J_T, a), a = o_reg(J_T);
  if (b.reg >= 0)
    vreg(x->j, 1, 0, x->dbl, 0x59, d, a.reg, b.reg);
  else
    vmem(x->j, 1, 0, x->dbl, 0x59, d, a.reg, b.base, b.disp);
}
static void j_zero(jit_isa *x, int d) { vreg(x->j, 1, 0, x->dbl, 0x57, d, d, d); }
/* mov rax, [rdx + 8 i]: the end of array i */
static void j_array(jit_isa *x, size_t i) {
  jb(x->j, 0x48), jb(x->j, 0x8b), jb(x->j, 0x82), j32(x->j, (long)(8 * i));
}
/* vmovupd reg <-> [rax + rcx] (opc 0x10 load, 0x11 store) */
static void j_at_rcx(jit_isa *x, int opc, int reg) {
  vex(x->j, 1, 0, x->dbl, reg, 0, R_AX);
  jb(x->j, (unsigned)opc);
  jb(x->j, (unsigned)(0x04 | ((reg & 7) << 3))); /* mod 00, rm: SIB */
  jb(x->j, 0x08);                                /* base rax, index rcx, scale 1 */
}
/* row r = d (a register): kept there when r has one, else stored */
static void j_row_set(jit_isa *x, unsigned r, int d) {
  if (x->rreg[r] < 0) vmem(x->j, 1, 0, x->dbl, 0x11, d, 0, R_DI, rowdisp(r));
}

static int takes_coef(int k) {
  return k == X_S0 || k == X_STEP || k == X_A1C || k == X_A1CF || k == X_A1FC || k == X_A1FCF ||
         k == X_STEPC1 || k == X_STEPF1;
}
static int uses_r1(int k) {
  return k == X_STEP || k == X_FIN || k == X_A1CF || k == X_A1FCF || k == X_STEPC1 ||
         k == X_STEPF1 || k == X_FINC1 || k == X_FINF1 || k == X_F0 || k == X_M1C0 ||
         k == X_M1F0 || k == X_M0;
}
static int uses_r2(int k) {
  return k == X_A1FC || k == X_A1FCF || k == X_STEPF1 || k == X_FINF1 || k == X_M1F0;
}

/* The twelve most used rows into registers (rreg). */
static void jit_rows(const rtf_polyeval *ev, const xop *o, signed char rreg[ROWS]) {
  size_t use[ROWS] = {0};
  for (int v = 0; v < 3; v++)
    for (int e = 2; e <= ev->emax[v]; e++)
      use[v * (RTF_POLY_MAX_DEGREE + 1) + 1]++, use[v * (RTF_POLY_MAX_DEGREE + 1) + e - 1]++;
  for (; o->k != X_END; o++) {
    if (uses_r1(o->k)) use[o->r1]++;
    if (uses_r2(o->k)) use[o->r2]++;
  }
  memset(rreg, -1, ROWS);
  for (int g = 0; g < J_NRREG; g++) {
    int best = -1;
    for (int r = 0; r < ROWS; r++)
      if (use[r] && rreg[r] < 0 && (best < 0 || use[r] > use[best])) best = r;
    if (best < 0) break;
    rreg[best] = (signed char)(J_RREG0 + g);
  }
}

/* The program as code: void f(void *scratch, const void *coef, const void
 * *const *ends, long negbytes), one vector per pass of its loop. */
static void jit_emit(const rtf_polyeval *ev, const xop *prog, int dbl, jbuf *j) {
  jit_isa x;
  x.j = j, x.dbl = dbl;
  jit_rows(ev, prog, x.rreg);
  const size_t top = j->n;
  for (int v = 0; v < 3; v++) {
    if (ev->emax[v] < 1) continue;
    const unsigned r1 = (unsigned)(v * (RTF_POLY_MAX_DEGREE + 1) + 1);
    int d = x.rreg[r1] >= 0 ? x.rreg[r1] : J_T;
    j_array(&x, (size_t)v);
    j_at_rcx(&x, 0x10, d);
    j_row_set(&x, r1, d);
    for (int e = 2; e <= ev->emax[v]; e++) {
      const unsigned r = r1 + (unsigned)e - 1;
      /* x^(e-1) from its register, or from the scratch register it was
       * formed in (not reloaded from its row: a store-to-load wait) */
      const jopd prev = d == J_T ? o_reg(J_T) : o_row(&x, r - 1);
      d = x.rreg[r] >= 0 ? x.rreg[r] : J_T;
      j_mul(&x, d, prev, o_row(&x, r1));
      j_row_set(&x, r, d);
    }
  }
  size_t ci = 0;
  int chains = 0; /* chains of the current output so far */
  const jopd S = o_reg(J_S), A1 = o_reg(J_A1);
  for (const xop *o = prog; o->k != X_END; o++) {
    const int k = o->k;
    const jopd c = takes_coef(k) ? o_coef(ci++) : o_reg(-1);
    const jopd r1 = o_row(&x, o->r1), r2 = o_row(&x, o->r2);
    switch (k) {
      case X_S0: j_mov(&x, J_S, c); break;
      case X_STEP: j_fma(&x, J_S, r1, c); break;
      case X_FIN: j_mul(&x, J_S, S, r1); break;
      case X_A1C: j_mov(&x, J_A1, c); break;
      case X_A1CF: j_mul(&x, J_A1, c, r1); break;
      case X_A1FC: j_fma(&x, J_A1, r2, c); break;
      case X_A1FCF: j_mul(&x, J_S, c, r1), j_fma(&x, J_A1, r2, S); break;
      case X_STEPC1: j_mov(&x, J_A1, S), j_fma(&x, J_A1, r1, c); break;
      case X_STEPF1: j_fma(&x, J_S, r1, c), j_fma(&x, J_A1, r2, S); break;
      case X_FINC1: j_mul(&x, J_A1, S, r1); break;
      case X_FINF1: j_mul(&x, J_S, S, r1), j_fma(&x, J_A1, r2, S); break;
      case X_C0: j_mov(&x, J_A0, A1); break;
      case X_F0: j_fma(&x, J_A0, r1, A1); break;
      case X_M1C0: j_mul(&x, J_A0, A1, r1); break;
      case X_M1F0: j_mul(&x, J_A1, A1, r1), j_fma(&x, J_A0, r2, A1); break;
      case X_M0: j_mul(&x, J_A0, o_reg(J_A0), r1); break;
      case X_OUT:
        if (!chains) j_zero(&x, J_A0);
        j_array(&x, 3 + (size_t)o->r1);
        j_at_rcx(&x, 0x11, J_A0);
        break;
      default: break;
    }
    chains = k == X_OUT ? 0 : 1;
  }
  jb(j, 0x48), jb(j, 0x83), jb(j, 0xc1), jb(j, 32);               /* add rcx, 32 */
  jb(j, 0x0f), jb(j, 0x85), j32(j, (long)top - (long)(j->n + 4)); /* jnz top */
  jb(j, 0xc5), jb(j, 0xf8), jb(j, 0x77);                       /* vzeroupper */
  jb(j, 0xc3);                                                 /* ret */
}

/* Both functions of ev into one mapping, their coefficient pools after them
 * (64-byte aligned, so that no coefficient load splits a cache line); 0, or
 * -1 (the loops then interpret). */
static int jit_build(rtf_polyeval *ev, const xop *prog) {
  const char *e = getenv("RTF_POLY_JIT");
  if (e && !strcmp(e, "0")) return -1;
  if (!(__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"))) return -1;
  size_t nc = 0;
  for (const xop *o = prog; o->k != X_END; o++) nc += (size_t)takes_coef(o->k);
  jbuf d = {NULL, 0, 0}, f = {NULL, 0, 0};
  jit_emit(ev, prog, 1, &d); /* sizes only */
  jit_emit(ev, prog, 0, &f);
  const size_t page = 4096, foff = (d.n + 63) / 64 * 64, coff = foff + (f.n + 63) / 64 * 64,
               cfoff = coff + 32 * nc, len = (cfoff + 32 * nc + page - 1) / page * page;
  void *m = mmap(NULL, len, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (m == MAP_FAILED) return -1;
  unsigned char *base = m;
  jbuf d2 = {base, 0, d.n}, f2 = {base + foff, 0, f.n};
  jit_emit(ev, prog, 1, &d2);
  jit_emit(ev, prog, 0, &f2);
  double *jc = (double *)(void *)(base + coff);
  float *jcf = (float *)(void *)(base + cfoff);
  size_t i = 0;
  for (const xop *o = prog; o->k != X_END; o++)
    if (takes_coef(o->k)) {
      for (int l = 0; l < 4; l++) jc[4 * i + l] = o->c;
      for (int l = 0; l < 8; l++) jcf[8 * i + l] = o->cf;
      i++;
    }
  if (d2.n != d.n || f2.n != f.n || mprotect(m, len, PROT_READ | PROT_EXEC) != 0) {
    munmap(m, len);
    return -1;
  }
  ev->jit = m;
  ev->jitlen = len;
  ev->jc = jc;
  ev->jcf = jcf;
  memcpy(&ev->jd, &d2.b, sizeof(void *));
  memcpy(&ev->jf, &f2.b, sizeof(void *));
  return 0;
}
#endif

int rtf_polyeval_new(const rtf_poly *const *polys, size_t npoly, rtf_polyeval **out,
                     rtf_error *err) {
  static const int perms[6][3] = {{0, 1, 2}, {1, 0, 2}, {0, 2, 1}, {2, 0, 1}, {1, 2, 0}, {2, 1, 0}};
  *out = NULL;
  if (npoly < 1 || npoly > RTF_OUT_COUNT)
    return rtf_error_set(err, RTF_EINVAL, "evaluator of %zu polynomials: need 1..%d", npoly,
                         RTF_OUT_COUNT);
  int dmax = 0;
  size_t total = 0, most = 0;
  for (size_t k = 0; k < npoly; k++) {
    if (!polys[k]) return rtf_error_set(err, RTF_EINVAL, "evaluator: polynomial %zu is NULL", k);
    int d = rtf_terms_degree(&polys[k]->terms);
    if (d > RTF_POLY_MAX_DEGREE)
      return rtf_error_set(err, RTF_EINVAL, "evaluator: polynomial %zu has degree %d above %d", k,
                           d, RTF_POLY_MAX_DEGREE);
    if (d > dmax) dmax = d;
    total += polys[k]->terms.n;
    if (polys[k]->terms.n > most) most = polys[k]->terms.n;
  }
  const int D = dmax + 1;
  const size_t cells = (size_t)D * D * D;
  rtf_polyeval *ev = rtf_calloc(1, sizeof *ev);
  /* Scratch: one output's coefficients on the exponent cube (repeated terms,
   * which a hand-made rtf_terms could hold, add up there), the union of
   * monomials, and one output's terms in nested order. */
  double *cube = rtf_malloc_array(cells, sizeof(double));
  unsigned char *seen = rtf_calloc(cells, 1);
  unsigned char(*ex)[3] = rtf_malloc_array(most + 1, sizeof *ex);
  double *cf = rtf_malloc_array(most + 1, sizeof(double));
  if (!ev || !cube || !seen || !ex || !cf) goto nomem;
  ev->nout = npoly;
  ev->cr = rtf_calloc(npoly + 1, sizeof(size_t));
  ev->ch = rtf_malloc_array(total + 1, sizeof(hchain));
  ev->srow = rtf_malloc_array(total + 1, sizeof(unsigned short));
  ev->sc = rtf_malloc_array(total + 1, sizeof(double));
  ev->scf = rtf_malloc_array(total + 1, sizeof(float));
  if (!ev->cr || !ev->ch || !ev->srow || !ev->sc || !ev->scf) goto nomem;
  int rowmax[3] = {0, 0, 0};
  for (size_t k = 0; k < npoly; k++) {
    const rtf_terms *t = &polys[k]->terms;
    memset(cube, 0, cells * sizeof(double));
    for (size_t i = 0; i < t->n; i++) {
      long id = ((long)t->a[i] * D + t->b[i]) * D + t->c[i];
      cube[id] += polys[k]->coeff[i];
      if (polys[k]->coeff[i] != 0 && id > 0) seen[id] = 1;
    }
    /* The order of least cost, counting this output's power-table rows; the
     * first in perms[] among equals, then the one with fewer chains (each has
     * a fixed overhead beyond its operations). */
    int best = 0;
    size_t best_cost = (size_t)-1, best_nch = 0;
    for (int q = 0; q < 6; q++) {
      int rm[3] = {0, 0, 0};
      size_t nch = 0;
      size_t n = nested_terms(cube, dmax, perms[q], ex, cf);
      size_t cost = plan_chains(n, (const unsigned char(*)[3])ex, cf, perms[q], NULL, NULL, NULL,
                                0, &nch, rm);
      for (int v = 0; v < 3; v++) cost += rm[v] > 1 ? (size_t)(rm[v] - 1) : 0;
      if (cost < best_cost || (cost == best_cost && nch < best_nch))
        best = q, best_cost = cost, best_nch = nch;
    }
    size_t n = nested_terms(cube, dmax, perms[best], ex, cf);
    ev->ops += plan_chains(n, (const unsigned char(*)[3])ex, cf, perms[best], ev->ch + ev->nchain,
                           ev->srow, ev->sc, ev->nstep, &ev->nchain, rowmax);
    ev->nstep += n;
    ev->cr[k + 1] = ev->nchain;
  }
  for (size_t s = 0; s < ev->nstep; s++) ev->scf[s] = (float)ev->sc[s];
  for (size_t i = 0; i < cells; i++) ev->nmono += seen[i];
  for (int v = 0; v < 3; v++) {
    ev->emax[v] = rowmax[v];
    if (rowmax[v] > 1) ev->ops += (size_t)(rowmax[v] - 1);
  }
#ifdef HAVE_JIT
  {
    /* out of memory or refused: the interpreted loops serve */
    xop *prog = build_program(ev);
    if (prog) jit_build(ev, prog);
    rtf_free(prog);
  }
#endif
  rtf_free(cube);
  rtf_free(seen);
  rtf_free(ex);
  rtf_free(cf);
  *out = ev;
  return RTF_OK;
nomem:
  rtf_free(cube);
  rtf_free(seen);
  rtf_free(ex);
  rtf_free(cf);
  rtf_polyeval_free(ev);
  return rtf_error_set(err, RTF_ENOMEM, "evaluator of %zu terms: out of memory", total);
}

size_t rtf_polyeval_noutputs(const rtf_polyeval *ev) { return ev->nout; }
size_t rtf_polyeval_nmonomials(const rtf_polyeval *ev) { return ev->nmono; }
size_t rtf_polyeval_ops(const rtf_polyeval *ev) { return ev->ops; }

void rtf_polyeval_one(const rtf_polyeval *ev, double y, double dx, double dy, double *out) {
  double p[ROWS];
  const double in[3] = {y, dx, dy};
  for (int v = 0; v < 3; v++) {
    double *row = p + v * (RTF_POLY_MAX_DEGREE + 1);
    row[1] = in[v];
    for (int e = 2; e <= ev->emax[v]; e++) row[e] = row[e - 1] * in[v];
  }
  for (size_t k = 0; k < ev->nout; k++) {
    double a0 = 0, a1 = 0;
    for (size_t c = ev->cr[k]; c < ev->cr[k + 1]; c++) {
      const hchain *h = &ev->ch[c];
      double s = ev->sc[h->s0];
      for (size_t j = h->s0 + 1; j < h->s1; j++) s = s * p[ev->srow[j]] + ev->sc[j];
      if (h->fin != NOROW) s *= p[h->fin];
      a1 = (h->flags & BEGIN1) ? s : a1 * p[h->g1] + s;
      if (!(h->flags & END1)) continue;
      if (h->f1 != NOROW) a1 *= p[h->f1];
      a0 = (h->flags & BEGIN0) ? a1 : a0 * p[h->g0] + a1;
      if ((h->flags & END0) && h->f0 != NOROW) a0 *= p[h->f0];
    }
    out[k] = a0;
  }
}

/* ---------------------------------------------------------------- C source */

static int c_identifier(const char *s) {
  if (!s || !(isalpha((unsigned char)*s) || *s == '_')) return 0;
  for (; *s; s++)
    if (!(isalnum((unsigned char)*s) || *s == '_')) return 0;
  return 1;
}

/* Name of power-table row r in generated code: y3, dx1, ... */
static void row_name(unsigned short r, char buf[16]) {
  static const char *const v[3] = {"y", "dx", "dy"};
  snprintf(buf, 16, "%s%d", v[r / (RTF_POLY_MAX_DEGREE + 1)], r % (RTF_POLY_MAX_DEGREE + 1));
}

/* Step j's coefficient as a C literal that reads back as the same value:
 * the double with 17 digits, or the float the float evaluator uses
 * (rtf_polyeval_batch_f) with 9 and an f suffix (the exponent form keeps
 * "2" from becoming the invalid "2f"). */
static void coef_literal(const rtf_polyeval *ev, size_t j, int single, char buf[40]) {
  if (single)
    snprintf(buf, 40, "%.8ef", (double)ev->scf[j]);
  else
    snprintf(buf, 40, "%.17g", ev->sc[j]);
}

/* The statements of one ray (or one vector of rays: T is the type) in the
 * order of rtf_polyeval_one, from the inputs' power rows to the stores. */
static void write_body(const rtf_polyeval *ev, const char *const *labels, int vec, int single,
                       FILE *fp) {
  static const char *const in[3] = {"y", "dx", "dy"};
  char a[16], b[16], c0[40];
  for (int v = 0; v < 3; v++) {
    if (ev->emax[v] < 1) continue;
    if (vec)
      fprintf(fp, "      T %s1;\n      memcpy(&%s1, %s + i, sizeof %s1);\n", in[v], in[v], in[v],
              in[v]);
    else
      fprintf(fp, "      const T %s1 = %s[i];\n", in[v], in[v]);
    for (int e = 2; e <= ev->emax[v]; e++)
      fprintf(fp, "      const T %s%d = %s%d * %s1;\n", in[v], e, in[v], e - 1, in[v]);
  }
  fprintf(fp, "      const T zero = {0};\n      T s, a0, a1;\n");
  for (size_t k = 0; k < ev->nout; k++) {
    fprintf(fp, "      /* %s */\n      a0 = zero;\n", labels && labels[k] ? labels[k] : "output");
    for (size_t c = ev->cr[k]; c < ev->cr[k + 1]; c++) {
      const hchain *h = &ev->ch[c];
      coef_literal(ev, h->s0, single, c0);
      fprintf(fp, "      s = zero + %s;", c0);
      for (size_t j = h->s0 + 1; j < h->s1; j++)
        row_name(ev->srow[j], a), coef_literal(ev, j, single, c0),
            fprintf(fp, " s = s * %s + %s;", a, c0);
      if (h->fin != NOROW) row_name(h->fin, a), fprintf(fp, " s *= %s;", a);
      if (h->flags & BEGIN1)
        fprintf(fp, " a1 = s;");
      else
        row_name(h->g1, a), fprintf(fp, " a1 = a1 * %s + s;", a);
      if (h->flags & END1) {
        if (h->f1 != NOROW) row_name(h->f1, a), fprintf(fp, " a1 *= %s;", a);
        if (h->flags & BEGIN0)
          fprintf(fp, " a0 = a1;");
        else
          row_name(h->g0, b), fprintf(fp, " a0 = a0 * %s + a1;", b);
        if ((h->flags & END0) && h->f0 != NOROW) row_name(h->f0, a), fprintf(fp, " a0 *= %s;", a);
      }
      fputc('\n', fp);
    }
    if (vec)
      fprintf(fp, "      memcpy(o%zu + i, &a0, sizeof a0);\n", k);
    else
      fprintf(fp, "      o%zu[i] = a0;\n", k);
  }
  fprintf(fp, "      (void)s, (void)a1;\n");
}

/* The statements of rtf_polyeval_one, unrolled for this evaluator: the same
 * operations in the same order, with the coefficients as literals and the
 * power-table rows as named locals, in double or (single) float. With GNU
 * C, whole vectors of rays go through vector types (compilers decline to
 * auto-vectorise loop bodies this long: GCC 12 gives up on the six outputs
 * of a degree-8 model), the rest one ray at a time. "zero + c" is c
 * (coefficients are never -0, zero ones being dropped). */
static int write_c(const rtf_polyeval *ev, const char *name, const char *const *labels, int single,
                   FILE *fp, rtf_error *err) {
  if (!c_identifier(name))
    return rtf_error_set(err, RTF_EINVAL, "C function name '%s' is not a C identifier",
                         name ? name : "(null)");
  const char *T = single ? "float" : "double";
  fprintf(fp,
          "/* %s: %zu polynomial%s of (y, dx, dy) for n rays in %s, written by\n"
          " * raytransfer. out[k][i] is output k at (y[i], dx[i], dy[i]); %zu\n"
          " * operations per ray. Outputs:",
          name, ev->nout, ev->nout == 1 ? "" : "s", T, ev->ops);
  for (size_t k = 0; k < ev->nout; k++) {
    if (labels && labels[k])
      fprintf(fp, " %zu %s%s", k, labels[k], k + 1 < ev->nout ? "," : ".");
    else
      fprintf(fp, " %zu%s", k, k + 1 < ev->nout ? "," : ".");
  }
  if (single)
    fprintf(fp,
            "\n * The operations and their order are those of rtf_polyeval_one, in float\n"
            " * with the coefficients rounded to float once, as pbrt-v4 evaluates a\n"
            " * model (it forms each term with pow(): the same values to rounding).");
  else
    fprintf(fp,
            "\n * The operations and their order are those of rtf_polyeval_one, so with\n"
            " * -ffp-contract=off the results are the same bits.");
  fprintf(fp,
          " C99; with GNU C\n"
          " * (GCC, Clang) %d rays at a time (%d with AVX) go through vector types:\n"
          " * compile with -O2 or -O3, and -mavx2 -mfma on x86-64 for wider vectors\n"
          " * with fused multiply-adds (results then differ by rounding). */\n"
          "#include <stddef.h>\n#include <string.h>\n\n"
          "void %s(size_t n, const %s *restrict y, const %s *restrict dx,\n"
          "    const %s *restrict dy, %s *const *out);\n\n"
          "void %s(size_t n, const %s *restrict y, const %s *restrict dx,\n"
          "    const %s *restrict dy, %s *const *out) {\n",
          single ? 4 : 2, single ? 8 : 4, name, T, T, T, T, name, T, T, T, T);
  for (size_t k = 0; k < ev->nout; k++)
    fprintf(fp, "  %s *restrict o%zu = out[%zu];\n", T, k, k);
  /* An input no term uses would be an unused parameter to -Wextra. */
  fprintf(fp, "  (void)y, (void)dx, (void)dy;\n");
  fprintf(fp,
          "  size_t i = 0;\n#if defined(__GNUC__)\n  {\n"
          "#if defined(__AVX__)\n    enum { W = %d };\n#else\n    enum { W = %d };\n#endif\n"
          "    typedef %s T __attribute__((vector_size(W * sizeof(%s))));\n"
          "    for (; i + W <= n; i += W) {\n",
          single ? 8 : 4, single ? 4 : 2, T, T);
  write_body(ev, labels, 1, single, fp);
  fprintf(fp, "    }\n  }\n#endif\n  {\n    typedef %s T;\n    for (; i < n; i++) {\n", T);
  write_body(ev, labels, 0, single, fp);
  fprintf(fp, "    }\n  }\n}\n");
  if (ferror(fp)) return rtf_error_set(err, RTF_EIO, "writing C function %s failed", name);
  return RTF_OK;
}

int rtf_polyeval_write_c(const rtf_polyeval *ev, const char *name, const char *const *labels,
                         FILE *fp, rtf_error *err) {
  return write_c(ev, name, labels, 0, fp, err);
}

int rtf_polyeval_write_c_float(const rtf_polyeval *ev, const char *name,
                               const char *const *labels, FILE *fp, rtf_error *err) {
  return write_c(ev, name, labels, 1, fp, err);
}

/* The batched loop, written once for double and float and for two vector
 * widths, on GCC/Clang vector types: 16 bytes (the SIMD width every x86-64
 * and AArch64 has) and 32 (AVX2). A block is NV vectors of rays. The chain
 * and the middle and outer sums are NV named variables each, so that they
 * live in registers (the outer sum, touched once per middle sum, may spill).
 * The operations and their order are those of rtf_polyeval_one, so both give
 * the same bits on 16-byte vectors; the AVX2 loops fuse every multiply-add
 * (MADD below). Power-table rows are filled only up to the largest power in
 * use. */
typedef double vdouble __attribute__((vector_size(16)));
typedef float vfloat __attribute__((vector_size(16)));
/* Statement M(q) for each of the NV vectors of a block (8, or 1 for short
 * batches and tails), with q a literal so that accumulators can be named
 * variables (arrays indexed in loops were kept in memory, and cost a store
 * and a reload per chain). */
#define Q8(M) M(0) M(1) M(2) M(3) M(4) M(5) M(6) M(7)
#define Q1(M) M(0)
#define ZERO_(q) vec_t a0_##q = zero, a1_##q = zero;
#define START_(q) vec_t s##q = sinit;
#define STEP_(q) s##q = MADD(s##q, r[q], c1);
#define MUL_(q) s##q *= r[q];
#define COPY1_(q) a1_##q = s##q;
#define FOLD1_(q) a1_##q = MADD(a1_##q, r[q], s##q);
#define MUL1_(q) a1_##q *= r[q];
#define COPY0_(q) a0_##q = a1_##q;
#define FOLD0_(q) a0_##q = MADD(a0_##q, r[q], a1_##q);
#define MUL0_(q) a0_##q *= r[q];
#define STORE_(q) res[q] = a0_##q;

#define DEFINE_BATCH(NAME, ATTR, T, V, COEF, NV, QN)                                \
  ATTR void NAME(const rtf_polyeval *ev, size_t n, const T *y, const T *dx,         \
                 const T *dy, T *const *out) {                                      \
    typedef V vec_t;                                                                \
    enum { RB = NV * (int)(sizeof(V) / sizeof(T)) }; /* rays per block */           \
    V p[ROWS][NV];                                                                  \
    const T *in[3] = {y, dx, dy};                                                   \
    const T *cf = ev->COEF;                                                         \
    const V zero = {0};                                                             \
    for (size_t i0 = 0; i0 < n; i0 += RB) {                                         \
      const size_t nb = n - i0 < RB ? n - i0 : RB;                                  \
      for (int v = 0; v < 3; v++) {                                                 \
        V(*row)[NV] = &p[v * (RTF_POLY_MAX_DEGREE + 1)];                            \
        if (nb == RB) {                                                             \
          memcpy(row[1], in[v] + i0, sizeof(V) * NV);                               \
        } else {                                                                    \
          T lane[RB] = {0};                                                         \
          memcpy(lane, in[v] + i0, nb * sizeof(T));                                 \
          memcpy(row[1], lane, sizeof lane);                                        \
        }                                                                           \
        for (int e = 2; e <= ev->emax[v]; e++)                                      \
          for (int q = 0; q < NV; q++) row[e][q] = row[e - 1][q] * row[1][q];       \
      }                                                                             \
      for (size_t k = 0; k < ev->nout; k++) {                                       \
        QN(ZERO_)                                                                   \
        for (size_t c = ev->cr[k]; c < ev->cr[k + 1]; c++) {                        \
          const hchain *h = &ev->ch[c];                                             \
          const V sinit = zero + cf[h->s0];                                         \
          const V *r;                                                               \
          QN(START_)                                                                \
          for (size_t j = h->s0 + 1; j < h->s1; j++) {                              \
            const V c1 = zero + cf[j];                                              \
            r = p[ev->srow[j]];                                                     \
            QN(STEP_)                                                               \
          }                                                                         \
          if (h->fin != NOROW) {                                                    \
            r = p[h->fin];                                                          \
            QN(MUL_)                                                                \
          }                                                                         \
          if (h->flags & BEGIN1) {                                                  \
            QN(COPY1_)                                                              \
          } else {                                                                  \
            r = p[h->g1];                                                           \
            QN(FOLD1_)                                                              \
          }                                                                         \
          if (!(h->flags & END1)) continue;                                         \
          if (h->f1 != NOROW) {                                                     \
            r = p[h->f1];                                                           \
            QN(MUL1_)                                                               \
          }                                                                         \
          if (h->flags & BEGIN0) {                                                  \
            QN(COPY0_)                                                              \
          } else {                                                                  \
            r = p[h->g0];                                                           \
            QN(FOLD0_)                                                              \
          }                                                                         \
          if ((h->flags & END0) && h->f0 != NOROW) {                                \
            r = p[h->f0];                                                           \
            QN(MUL0_)                                                               \
          }                                                                         \
        }                                                                           \
        V res[NV];                                                                  \
        QN(STORE_)                                                                  \
        memcpy(out[k] + i0, res, nb == RB ? sizeof res : nb * sizeof(T));           \
      }                                                                             \
    }                                                                               \
  }

/* MADD(a, b, c): a * b + c as the loops below spell it; on 16-byte vectors
 * (no fused multiply-add in the baseline instruction set) a multiply and an
 * add. */
#define MADD(a, b, c) ((a) * (b) + (c))
DEFINE_BATCH(batch_vec16, static, double, vdouble, sc, 8, Q8)
DEFINE_BATCH(batch_vec16_1, static, double, vdouble, sc, 1, Q1)
DEFINE_BATCH(batch_f_vec16, static, float, vfloat, scf, 8, Q8)
DEFINE_BATCH(batch_f_vec16_1, static, float, vfloat, scf, 1, Q1)

#if defined(__x86_64__) && defined(__GNUC__)
/* The same on 32-byte AVX2 vectors with fused multiply-adds, chosen at run
 * time where the processor has them. */
#include <immintrin.h>
#define HAVE_AVX2 1
typedef double vdouble32 __attribute__((vector_size(32)));
typedef float vfloat32 __attribute__((vector_size(32)));
#define AVX2 static __attribute__((target("avx2,fma")))
/* Every multiply-add of the AVX2 loops is one fused multiply-add, written
 * out, so that their bits (and the machine code's, which does the same) do
 * not depend on whether the compiler contracts at its optimisation level. */
#undef MADD
#define MADD(a, b, c) ((vdouble32)_mm256_fmadd_pd((__m256d)(a), (__m256d)(b), (__m256d)(c)))
DEFINE_BATCH(batch_avx2, AVX2, double, vdouble32, sc, 8, Q8)
DEFINE_BATCH(batch_avx2_1, AVX2, double, vdouble32, sc, 1, Q1)
#undef MADD
#define MADD(a, b, c) ((vfloat32)_mm256_fmadd_ps((__m256)(a), (__m256)(b), (__m256)(c)))
DEFINE_BATCH(batch_f_avx2, AVX2, float, vfloat32, scf, 8, Q8)
DEFINE_BATCH(batch_f_avx2_1, AVX2, float, vfloat32, scf, 1, Q1)
#undef MADD
static int have_avx2(void) {
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
}
#endif

#ifdef HAVE_JIT
/* n rays through the evaluator's machine code, one vector at a time, the
 * last short vector through lane buffers (so every ray, alone or in a
 * batch, goes through the same instructions). */
#define DEFINE_JIT_BATCH(NAME, T, FN, COEF)                                           \
  static void NAME(const rtf_polyeval *ev, size_t n, const T *y, const T *dx,         \
                   const T *dy, T *const *out) {                                      \
    enum { W = 32 / (int)sizeof(T) };                                                 \
    double scratch[4 * ROWS] __attribute__((aligned(32)));                            \
    const void *ends[3 + RTF_OUT_COUNT];                                              \
    const size_t nw = n - n % W;                                                      \
    if (nw) {                                                                         \
      ends[0] = y + nw, ends[1] = dx + nw, ends[2] = dy + nw;                         \
      for (size_t k = 0; k < ev->nout; k++) ends[3 + k] = out[k] + nw;                \
      ev->FN(scratch, ev->COEF, ends, -(long)(nw * sizeof(T)));                       \
    }                                                                                 \
    if (nw == n) return;                                                              \
    T lane[3][W], lo[RTF_OUT_COUNT][W];                                               \
    const T *in[3] = {y, dx, dy};                                                     \
    for (int v = 0; v < 3; v++) {                                                     \
      memset(lane[v], 0, sizeof lane[v]);                                             \
      memcpy(lane[v], in[v] + nw, (n - nw) * sizeof(T));                              \
      ends[v] = lane[v] + W;                                                          \
    }                                                                                 \
    for (size_t k = 0; k < ev->nout; k++) ends[3 + k] = lo[k] + W;                    \
    ev->FN(scratch, ev->COEF, ends, -(long)sizeof lane[0]);                           \
    for (size_t k = 0; k < ev->nout; k++) memcpy(out[k] + nw, lo[k], (n - nw) * sizeof(T)); \
  }
DEFINE_JIT_BATCH(jit_batch, double, jd, jc)
DEFINE_JIT_BATCH(jit_batch_f, float, jf, jcf)
#endif

/* Whole blocks of 8 vectors through the wide loop, the rest (and short
 * batches, as one-ray calls are) one vector at a time: the two loops do the
 * same operations per ray, so a ray's result does not depend on its batch. */
#define RUN_BATCH(WIDE, NARROW, T, V)                                        \
  do {                                                                       \
    const size_t nw = n - n % (8 * (sizeof(V) / sizeof(T)));                 \
    T *rest[RTF_OUT_COUNT];                                                  \
    if (nw) WIDE(ev, nw, y, dx, dy, out);                                    \
    if (nw == n) break;                                                      \
    for (size_t k = 0; k < ev->nout; k++) rest[k] = out[k] + nw;             \
    NARROW(ev, n - nw, y + nw, dx + nw, dy + nw, rest);                      \
  } while (0)

void rtf_polyeval_batch(const rtf_polyeval *ev, size_t n, const double *y, const double *dx,
                        const double *dy, double *const *out) {
#ifdef HAVE_JIT
  if (ev->jd) {
    jit_batch(ev, n, y, dx, dy, out);
    return;
  }
#endif
#ifdef HAVE_AVX2
  if (have_avx2()) {
    RUN_BATCH(batch_avx2, batch_avx2_1, double, vdouble32);
    return;
  }
#endif
  RUN_BATCH(batch_vec16, batch_vec16_1, double, vdouble);
}

void rtf_polyeval_batch_f(const rtf_polyeval *ev, size_t n, const float *y, const float *dx,
                          const float *dy, float *const *out) {
#ifdef HAVE_JIT
  if (ev->jf) {
    jit_batch_f(ev, n, y, dx, dy, out);
    return;
  }
#endif
#ifdef HAVE_AVX2
  if (have_avx2()) {
    RUN_BATCH(batch_f_avx2, batch_f_avx2_1, float, vfloat32);
    return;
  }
#endif
  RUN_BATCH(batch_f_vec16, batch_f_vec16_1, float, vfloat);
}
