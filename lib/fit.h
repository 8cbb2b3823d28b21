/* fit.h: fitting ray-transfer polynomials to samples (y, dx, dy) -> outputs:
 * the sample arrays and their mirroring, dense least squares on a term set,
 * and sparse greedy selection (orthogonal least squares or orthogonal
 * matching pursuit) from a dictionary. Nothing here reads a lens: fits see
 * only arrays of samples. All fits work in scaled monomials (inputs divided by
 * their half-ranges) or, for dense fits, Legendre products, and return plain
 * monomials (poly.h). Fits are reentrant; a selector belongs to one thread.
 *
 * Typical use (dense, parity-aware, every output of a mirrored data set):
 *
 *   rtf_samples m;  rtf_samples_mirror(&raw, &m, &err);
 *   rtf_poly polys[RTF_OUT_COUNT];  rtf_fit_report rep;
 *   rtf_fit_dense_degree(&m, 8, 1, RTF_OUTMASK_PLANE, NULL, polys, &rep, &err);
 *
 * and sparse, one output at a time:
 *
 *   rtf_terms dict;  rtf_terms_parity(15, RTF_OUT_X, &dict, &err);
 *   rtf_select_options so = {.max_terms = 60};
 *   rtf_fit_sparse(&rtf_select_ols, &train, &held, &dict, RTF_OUT_X, &so,
 *                  &polys[RTF_OUT_X], &rep, &err);
 */
#ifndef RTF_FIT_H
#define RTF_FIT_H

#include <stddef.h>

#include "error.h"
#include "lsq.h"
#include "poly.h"

/* Output masks: bit k stands for output k (enum rtf_outidx). */
#define RTF_OUTMASK(k) (1u << (k))
#define RTF_OUTMASK_PLANE                                                      \
  (RTF_OUTMASK(RTF_OUT_X) | RTF_OUTMASK(RTF_OUT_Y) | RTF_OUTMASK(RTF_OUT_DX) | \
   RTF_OUTMASK(RTF_OUT_DY))
#define RTF_OUTMASK_ALL ((1u << RTF_OUT_COUNT) - 1)

/* Samples in structure-of-arrays form: inputs y, dx, dy and outputs out[k]
 * (NULL for an output the data set lacks). The arrays are the caller's,
 * unless the struct was filled by rtf_samples_alloc / _mirror, in which case
 * `block` owns them and rtf_samples_free releases it. */
typedef struct rtf_samples {
  size_t n;
  double *y, *dx, *dy;
  double *out[RTF_OUT_COUNT];
  void *block; /* owned storage, or NULL for caller's arrays */
} rtf_samples;

/* Allocate n rows with the outputs in outmask (the other out[k] NULL).
 * Errors: RTF_ENOMEM. */
int rtf_samples_alloc(rtf_samples *s, size_t n, unsigned outmask, rtf_error *err);
void rtf_samples_free(rtf_samples *s);

/* out = the n rows of in followed by their mirror images under the rotation by
 * pi about the axis, (y, dx, dy) -> (-y, -dx, -dy), with out x, y, dx, dy
 * negated and z, dz kept (DESIGN.md §1): row n + i mirrors row i. The domain
 * becomes symmetric about 0. Errors: RTF_ENOMEM. */
int rtf_samples_mirror(const rtf_samples *in, rtf_samples *out, rtf_error *err);

/* out = the rows i of s with (keep[i] != 0) == (want != 0), in order, with
 * the outputs s has: e.g. keep[i] = "row i lies on a held-out field height",
 * want = 1 for the held-out set and 0 for the training set. Errors:
 * RTF_ENOMEM. */
int rtf_samples_subset(const rtf_samples *s, const unsigned char *keep, int want, rtf_samples *out,
                       rtf_error *err);

/* RTF_OK if every input and every output in outmask is finite and present;
 * otherwise RTF_EINVAL naming the first bad row and column, or the missing
 * output. */
int rtf_samples_check(const rtf_samples *s, unsigned outmask, rtf_error *err);

/* Half-ranges max |y|, max |dx|, max |dy| (the scale of each input on a
 * symmetric domain); an input that is 0 on every row gets 1, so that the
 * fit, not a division, reports the zero column. */
void rtf_samples_halfrange(const rtf_samples *s, double scale[3]);

/* Options shared by all fits; a zeroed struct (or NULL) selects the defaults. */
typedef struct rtf_fit_options {
  int basis;         /* enum rtf_basis; default monomial (scaled) */
  size_t block_rows; /* rows per QR block; default RTF_FIT_BLOCK_ROWS */
  double rcond_min;  /* smallest reciprocal condition accepted; default
                        RTF_LSQ_RCOND_MIN (1e-14) */
  double scale[3];   /* half-ranges of y, dx, dy; all 0: from the data */
} rtf_fit_options;

/* 20,000 rows per block: at degree 16 (969 columns) a block is 155 MB and
 * the QR runs at BLAS-3 speed; the triangle adds 7.5 MB. */
#define RTF_FIT_BLOCK_ROWS 20000

typedef struct rtf_fit_report {
  size_t rows;                  /* samples used */
  double scale[3];              /* half-ranges the fit used */
  size_t nterms[RTF_OUT_COUNT]; /* terms per fitted output (0: not fitted) */
  double cond[RTF_OUT_COUNT];   /* condition estimate of what was solved for
                                   that output (column-normalised, 1-norm) */
  double cond_unscaled[RTF_OUT_COUNT]; /* the same without normalising the
                                   columns: the design in the units of the
                                   (scaled) inputs (lsq.h) */
  double rms[RTF_OUT_COUNT];    /* training residual RMS, output units */
} rtf_fit_report;

/* Least squares of the outputs in outmask on one term set, one QR for all of
 * them. polys[k] (array indexed by output) receives plain-monomial polynomials
 * for k in outmask; the other entries are left alone. rep may be NULL.
 * Errors: RTF_EINVAL (empty term set or data, fewer rows than terms, missing
 * output, NaN/Inf row named, Legendre on a set it cannot convert), RTF_ERANK
 * (naming the dependent term), RTF_ENOMEM. On error no poly is filled. */
int rtf_fit_dense(const rtf_samples *s, const rtf_terms *terms, unsigned outmask,
                  const rtf_fit_options *opt, rtf_poly *polys, rtf_fit_report *rep, rtf_error *err);

/* Dense fit of total degree <= degree for every output in outmask: with
 * parity != 0 each output gets its parity set (x with dx, y with dy, z with dz
 * share one factorisation); otherwise all share the full set. Errors as
 * rtf_fit_dense, plus RTF_EINVAL for a degree outside 0..RTF_POLY_MAX_DEGREE. */
int rtf_fit_dense_degree(const rtf_samples *s, int degree, int parity, unsigned outmask,
                         const rtf_fit_options *opt, rtf_poly *polys, rtf_fit_report *rep,
                         rtf_error *err);

/* ------------------------------------------------------------ selection
 *
 * Greedy forward selection for one output. The selector first compresses the
 * training rows: a blocked QR of [dictionary | output] over all rows gives a
 * (p+1)-square triangle R with ||[A b] v|| = ||R v|| for every v, so residual
 * norms and correlations of any term subset are those of the full data set,
 * exactly, at p^2 memory (no row subsampling; the held-out rows are
 * compressed the same way). Selection then runs on R's normalised columns with
 * modified Gram-Schmidt, reorthogonalised once, updating every candidate's
 * residual direction as a term enters: no refactorisation per step.
 * Time is dominated by the compression, one QR over all rows (~2 n p^2
 * flops); each step costs ~3 p^2. Deterministic: ties go to the earlier
 * dictionary term. */

typedef struct rtf_select_method {
  const char *name; /* "ols", "omp" */
  /* Score of a candidate from w.r (w = its unit column minus its projection
   * on the chosen terms, r the residual) and |w|: the largest score enters. */
  double (*score)(double wr, double wnorm);
} rtf_select_method;

/* Orthogonal least squares: the term whose entry reduces the residual most,
 * |w.r| / |w|. */
extern const rtf_select_method rtf_select_ols;
/* Orthogonal matching pursuit: the term whose unit column is most correlated
 * with the residual, |w.r| (= |a.r| since r is orthogonal to the chosen). */
extern const rtf_select_method rtf_select_omp;

typedef struct rtf_select_options {
  size_t max_terms;    /* term budget; 0: the whole dictionary */
  double tol;          /* stop once training RMS <= tol (output units); 0: off */
  size_t patience;     /* with held-out rows: stop after this many steps without a
                          new best held-out RMS; 0: RTF_SELECT_PATIENCE */
  double dep_tol;      /* a candidate whose unit column lies within dep_tol of the
                          chosen span is skipped; 0: RTF_SELECT_DEP_TOL */
  rtf_fit_options fit; /* scale, block rows, rcond of the compression and refit;
                          basis must be monomial (a sparse Legendre set would not
                          stay sparse as monomials) */
} rtf_select_options;

#define RTF_SELECT_PATIENCE 5
/* 1e-7: a unit column closer than that to the chosen span would enter with a
 * coefficient amplified 1e7 times, about where doubles stop resolving it. */
#define RTF_SELECT_DEP_TOL 1e-7

enum rtf_select_stop {
  RTF_SELECT_CONTINUE = 0, /* a term was added */
  RTF_SELECT_BUDGET,       /* max_terms reached */
  RTF_SELECT_TOL,          /* training RMS <= tol */
  RTF_SELECT_HELDOUT,      /* held-out RMS stopped improving */
  RTF_SELECT_EXHAUSTED     /* every remaining candidate is dependent */
};

typedef struct rtf_select_info {
  int stop;           /* enum rtf_select_stop; the fields below describe the
                         term added when stop == RTF_SELECT_CONTINUE */
  size_t nterms;      /* terms chosen so far */
  size_t term;        /* dictionary index of the term added */
  int a, b, c;        /* its exponents */
  double train_rms;   /* training RMS with the chosen terms */
  double heldout_rms; /* held-out RMS (NaN without held-out rows) */
} rtf_select_info;

typedef struct rtf_selector rtf_selector;

/* Start a selection of `output` over `dict` on `train` (mirror it first), with
 * optional held-out rows (NULL: none). The selector keeps pointers to train and
 * dict: they must outlive it. Errors: as rtf_fit_dense; RTF_EINVAL for a
 * Legendre basis. */
int rtf_select_init(const rtf_select_method *method, const rtf_samples *train,
                    const rtf_samples *heldout, const rtf_terms *dict, int output,
                    const rtf_select_options *opt, rtf_selector **sel, rtf_error *err);

/* Add one term, or say why not (info->stop). Returns RTF_OK in both cases;
 * an error status only for a failure (RTF_ENOMEM cannot happen here: all
 * memory is taken by init). */
int rtf_select_step(rtf_selector *sel, rtf_select_info *info, rtf_error *err);

/* The current solution from the compressed problem: the chosen terms in the
 * order they entered and their scaled-monomial coefficients (arrays of at least
 * rtf_select_nterms entries). */
size_t rtf_select_nterms(const rtf_selector *sel);
/* Backward elimination of the chosen terms: drop, one at a time, the term
 * whose removal raises the training RMS least, while it stays <= tol (output
 * units); then exchange chosen terms for unchosen ones wherever that lowers
 * the residual, and eliminate again, until neither changes the set (at most
 * 12 rounds). Forward selection is myopic (early terms are chosen before the
 * ones that make them redundant); run it past the tolerance, then prune back
 * to it. The result is a local optimum: no single exchange improves it.
 * Ends the selection: further steps report RTF_SELECT_EXHAUSTED, and
 * rtf_select_done refits the pruned set (not a held-out prefix). Works on the
 * compressed problem only: O(k^3) per dropped term, O(k p M) per exchange
 * pass over k terms and p dictionary terms. Errors: RTF_EINVAL (no term
 * chosen, bad tol), RTF_ENOMEM, RTF_ERANK. */
int rtf_select_prune(rtf_selector *sel, double tol, rtf_error *err);
/* Keep the first k terms in entry order (1 <= k <= chosen): the state the
 * selection had after step k. Ends forward selection; rtf_select_prune may
 * follow (it then prunes the prefix) and rtf_select_done refits the prefix.
 * For choosing how many terms each output gets after looking at all their
 * paths (joint tolerances). Errors: RTF_EINVAL (k out of range, already
 * pruned). */
int rtf_select_truncate(rtf_selector *sel, size_t k, rtf_error *err);
/* Training RMS of the current selection. */
double rtf_select_train_rms(const rtf_selector *sel);
void rtf_select_current(const rtf_selector *sel, size_t *terms, double *scaled_coeff);
/* Half-ranges the selector scales by. */
void rtf_select_scale(const rtf_selector *sel, double scale[3]);

/* Finish: the chosen terms (with held-out rows, the prefix with the best
 * held-out RMS), in dictionary order, refitted by QR on all training rows;
 * poly receives plain monomials, rep (may be NULL) the refit's report.
 * Errors: RTF_EINVAL (no term chosen), those of rtf_fit_dense. */
int rtf_select_done(rtf_selector *sel, rtf_poly *poly, rtf_fit_report *rep, rtf_error *err);
void rtf_select_free(rtf_selector *sel);

/* The driver: init, step until a stop, done. */
int rtf_fit_sparse(const rtf_select_method *method, const rtf_samples *train,
                   const rtf_samples *heldout, const rtf_terms *dict, int output,
                   const rtf_select_options *opt, rtf_poly *poly, rtf_fit_report *rep,
                   rtf_error *err);

#endif
