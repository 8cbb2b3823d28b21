/* poly.h: polynomials of the ray transfer function in (y, dx, dy): term sets,
 * plain-monomial polynomials as pbrt-v4's raytransfer camera stores them, the
 * scaled-monomial and Legendre bases fits work in, and evaluators for one ray
 * or a batch. A term set and a polynomial are plain data; an evaluator is
 * immutable once built and safe to share between threads.
 *
 * Inputs: y is the signed field height (mm) on the input plane after rotating
 * the ray into the y-z plane, dx and dy the direction components. Outputs are
 * indexed RTF_OUT_X .. RTF_OUT_DZ (x, y, z, dx, dy, dz). */
#ifndef RTF_POLY_H
#define RTF_POLY_H

#include <stddef.h>
#include <stdio.h>

#include "error.h"

/* Largest total degree a term set may have: beyond it monomials in doubles are
 * meaningless on any sensible domain, and exponents fit in a byte. */
#define RTF_POLY_MAX_DEGREE 30
/* Largest degree of the Legendre basis: up to it every coefficient of P_n is a
 * dyadic rational with fewer than 53 significant bits, so the conversion to
 * monomials is exact in double. */
#define RTF_LEGENDRE_MAX_DEGREE 20

enum rtf_outidx {
  RTF_OUT_X = 0,
  RTF_OUT_Y,
  RTF_OUT_Z,
  RTF_OUT_DX,
  RTF_OUT_DY,
  RTF_OUT_DZ,
  RTF_OUT_COUNT
};

/* "x", "y", "z", "dx", "dy", "dz"; "?" outside the range. */
const char *rtf_output_name(int output);

/* A set of monomials y^a dx^b dy^c: n terms, exponents in a[], b[], c[]
 * (owned; free with rtf_terms_free). */
typedef struct rtf_terms {
  size_t n;
  unsigned char *a, *b, *c;
} rtf_terms;

/* All monomials of total degree <= degree: C(degree+3, 3) terms, in graded
 * order (total degree ascending, then a descending, then b descending).
 * Errors: RTF_EINVAL for a degree outside 0..RTF_POLY_MAX_DEGREE, RTF_ENOMEM. */
int rtf_terms_full(int degree, rtf_terms *t, rtf_error *err);

/* The monomials of total degree <= degree that the symmetries of a rotationally
 * symmetric lens allow in `output` (DESIGN.md §1): odd total degree for x, y,
 * dx, dy and even for z, dz; odd in dx for x and dx, even in dx for the rest.
 * Graded order. Errors as rtf_terms_full, and RTF_EINVAL for a bad output. */
int rtf_terms_parity(int degree, int output, rtf_terms *t, rtf_error *err);

/* An explicit list of n terms (n may be 0), kept in the order given.
 * Errors: RTF_EINVAL for a negative exponent, a total degree above
 * RTF_POLY_MAX_DEGREE or a repeated term (naming its index), RTF_ENOMEM. */
int rtf_terms_list(size_t n, const int *a, const int *b, const int *c, rtf_terms *t,
                   rtf_error *err);

/* Deep copy of src into dst. Errors: RTF_ENOMEM. */
int rtf_terms_copy(const rtf_terms *src, rtf_terms *dst, rtf_error *err);

/* Free the arrays and reset t to the empty set; NULL and empty sets are fine. */
void rtf_terms_free(rtf_terms *t);

/* Largest total degree in t (0 for an empty set). */
int rtf_terms_degree(const rtf_terms *t);

/* Index of y^a dx^b dy^c in t, or -1. */
long rtf_terms_find(const rtf_terms *t, int a, int b, int c);

/* A polynomial in PLAIN monomials of physical inputs: sum coeff[i] * y^a dx^b
 * dy^c, as pbrt-v4's JSON holds it: coeff[i], termr = a[i], termdx = b[i],
 * termdy = c[i] (pbrt's r is our signed y after the rotation to +y). Owned. */
typedef struct rtf_poly {
  rtf_terms terms;
  double *coeff;
} rtf_poly;

/* p = copy of terms with a copy of coeff (NULL coeff: all zero).
 * Errors: RTF_ENOMEM, RTF_EINVAL for a non-finite coefficient or a degree
 * above RTF_POLY_MAX_DEGREE (possible only in a hand-made rtf_terms). */
int rtf_poly_init(rtf_poly *p, const rtf_terms *terms, const double *coeff, rtf_error *err);
void rtf_poly_free(rtf_poly *p);

/* Value of p at one point; a simple reference evaluation (power tables on the
 * stack), slower than an evaluator. p must come from rtf_poly_init (degree at
 * most RTF_POLY_MAX_DEGREE). */
double rtf_poly_eval(const rtf_poly *p, double y, double dx, double dy);

/* Bases fits work in: monomials of the inputs divided by their half-ranges
 * s = (s_y, s_dx, s_dy), u = y/s_y etc., or products of Legendre polynomials
 * P_a(u) P_b(v) P_c(w) of the same scaled inputs. */
enum rtf_basis { RTF_BASIS_MONOMIAL = 0, RTF_BASIS_LEGENDRE = 1 };

/* Plain polynomial of coefficients in scaled monomials: term for term
 * c / (s_y^a s_dx^b s_dy^c), so the term set (and its sparsity) is kept.
 * Errors: RTF_EINVAL for a non-positive or non-finite scale, RTF_ENOMEM. */
int rtf_poly_from_scaled(const rtf_terms *terms, const double *scaled_coeff, const double scale[3],
                         rtf_poly *p, rtf_error *err);

/* Coefficients of P_n(u) = sum_k coef[k] u^k, k = 0..n, into coef[0..n] (exact
 * in double for n <= RTF_LEGENDRE_MAX_DEGREE). Errors: RTF_EINVAL for n out of
 * 0..RTF_LEGENDRE_MAX_DEGREE. */
int rtf_legendre_coeffs(int n, double *coef, rtf_error *err);

/* Convert coefficients of Legendre products on `terms` to scaled-monomial
 * coefficients on the same terms (mono[i] for terms[i]). The set must be closed
 * under lowering any exponent by 2 (full and parity sets are), since P_a has
 * the powers a, a-2, ...; degree at most RTF_LEGENDRE_MAX_DEGREE. The sum for
 * each monomial is accumulated in long double: the only rounding is one per
 * contribution. Errors: RTF_EINVAL (set not closed, naming the missing term;
 * degree too high), RTF_ENOMEM. */
int rtf_legendre_to_scaled(const rtf_terms *terms, const double *legendre, double *mono,
                           rtf_error *err);

/* An evaluator for up to RTF_OUT_COUNT polynomials sharing the inputs: each
 * output is a nested Horner scheme over the exponents it has (in the order of
 * the inputs that costs it least), so a sparse set costs about two operations
 * per term and no monomial is formed; power tables of the inputs are built
 * once per ray for all outputs. Opaque, immutable, thread safe; no
 * allocation when evaluating. */
typedef struct rtf_polyeval rtf_polyeval;

/* Build from polys[0..npoly-1] (npoly 1..RTF_OUT_COUNT); the polynomials are
 * copied, so they may be freed afterwards. Output k of an evaluation is
 * polys[k]. Zero coefficients are dropped (they cost nothing). Errors:
 * RTF_EINVAL (npoly out of range, NULL entry, degree above
 * RTF_POLY_MAX_DEGREE), RTF_ENOMEM. */
int rtf_polyeval_new(const rtf_poly *const *polys, size_t npoly, rtf_polyeval **ev, rtf_error *err);
void rtf_polyeval_free(rtf_polyeval *ev);

/* Number of outputs, and of distinct monomials over all outputs. */
size_t rtf_polyeval_noutputs(const rtf_polyeval *ev);
size_t rtf_polyeval_nmonomials(const rtf_polyeval *ev);

/* Deterministic cost of one ray: floating-point multiplies plus adds that the
 * evaluation performs (power tables, then per output 2 (terms - 1) plus one
 * multiply per Horner sum whose lowest exponent is not 0), the same for every
 * path; a fused multiply-add counts as two. For model selection by cost. */
size_t rtf_polyeval_ops(const rtf_polyeval *ev);

/* One ray: out[k] = polys[k](y, dx, dy). */
void rtf_polyeval_one(const rtf_polyeval *ev, double y, double dx, double dy, double *out);

/* Write a self-contained C99 function `void name(size_t n, const double *y,
 * const double *dx, const double *dy, double *const *out)` that does what
 * rtf_polyeval_batch does for this evaluator, with the Horner chains unrolled
 * into straight-line code and the coefficients as literals: no interpretation
 * of chains per ray, so a compiler schedules and vectorises it freely
 * (bench/eval_poly --codegen measures it). labels[k] (optional, may be NULL)
 * names output k in comments. Errors: RTF_EINVAL for a name that is not a C
 * identifier, RTF_EIO when fp reports a write error. */
int rtf_polyeval_write_c(const rtf_polyeval *ev, const char *name, const char *const *labels,
                         FILE *fp, rtf_error *err);
/* The same in single precision, `void name(size_t n, const float *y, ...,
 * float *const *out)`: the operations of rtf_polyeval_batch_f on its float
 * coefficients, for renderers that evaluate in float as pbrt-v4 does. */
int rtf_polyeval_write_c_float(const rtf_polyeval *ev, const char *name,
                               const char *const *labels, FILE *fp, rtf_error *err);

/* n rays in structure-of-arrays form: out[k][i] = polys[k](y[i], dx[i], dy[i]).
 * Arrays must not overlap the outputs. Processes fixed blocks of rays with
 * inner loops over the rays of a block, on AVX2 with fused multiply-adds where
 * the processor has them (then results differ from rtf_polyeval_one by
 * rounding: a few units in the last place of the largest term). On x86-64
 * Linux with AVX2 and FMA the evaluator's chains are written as machine code
 * when it is built (no compiler needed; the same bits as the interpreted AVX2
 * loops, at about the speed of generated C); RTF_POLY_JIT=0 in the
 * environment at rtf_polyeval_new keeps the interpreted loops. */
void rtf_polyeval_batch(const rtf_polyeval *ev, size_t n, const double *y, const double *dx,
                        const double *dy, double *const *out);

/* The same in single precision, as pbrt-v4 evaluates by default: coefficients
 * rounded to float once at build time, every product and sum in float. pbrt
 * forms each term with pow() rather than power tables, so the two float
 * results differ by rounding, not in size: both err by ~(degree + terms) *
 * 2^-24 * sum |c m| at worst (tests/test_poly.c checks that bound). */
void rtf_polyeval_batch_f(const rtf_polyeval *ev, size_t n, const float *y, const float *dx,
                          const float *dy, float *const *out);

#endif
