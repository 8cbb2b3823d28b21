/* lsq.h: linear least squares min ||A x - B|| by Householder QR accumulated
 * block by block (TSQR): memory is one triangle of (p + k)^2 doubles however
 * many rows are added, and the rows are never formed into normal equations.
 * An accumulator belongs to one thread at a time.
 *
 * The right-hand sides ride along as extra columns of the factorised matrix,
 * so after all rows are in, R = [R11 R12; 0 R22] satisfies ||[A B] v|| =
 * ||R v|| for every v: R11 x = R12 gives the solution and the columns of R22
 * the residual norms, with no second pass over the rows.
 *
 * Cost: ~2 m n^2 flops for m rows and n = p + k columns (degree 16, 973
 * columns, 860,000 rows: 1.6e12). Results are repeatable bit for bit for a
 * given build, BLAS and BLAS thread count; OpenBLAS's own threads gain little
 * on these shapes (on a loaded 2-core machine OPENBLAS_NUM_THREADS=1 was
 * faster). */
#ifndef RTF_LSQ_H
#define RTF_LSQ_H

#include <stddef.h>

#include "error.h"

typedef struct rtf_lsq rtf_lsq;

/* An accumulator for `ncols` unknowns and `nrhs` right-hand sides
 * (ncols >= 1, nrhs >= 0). Errors: RTF_EINVAL, RTF_ENOMEM. */
int rtf_lsq_new(size_t ncols, size_t nrhs, rtf_lsq **q, rtf_error *err);
void rtf_lsq_free(rtf_lsq *q);

/* Add `nrows` rows given as the column-major matrix W = [A | B] with
 * ncols + nrhs columns and leading dimension ldw >= nrows. W is overwritten
 * (it is the workspace of the update). The caller checks for NaN first: a
 * non-finite entry is refused with RTF_EINVAL naming its row and column, and
 * the accumulator is unchanged. Errors: RTF_EINVAL, RTF_ENOMEM. */
int rtf_lsq_add(rtf_lsq *q, size_t nrows, double *W, size_t ldw, rtf_error *err);

/* Rows added so far. */
size_t rtf_lsq_rows(const rtf_lsq *q);

/* The accumulated triangle R ((ncols + nrhs) square, column-major, leading
 * dimension *ld): valid until the next rtf_lsq_add or rtf_lsq_free. */
const double *rtf_lsq_triangle(const rtf_lsq *q, size_t *ld);

typedef struct rtf_lsq_result {
  double cond;      /* 1-norm condition estimate (LAPACK dtrcon) of R11 with its
                       columns scaled to unit norm: the conditioning of the
                       column-normalised design */
  double cond_unscaled; /* the same estimate of R11 as it stands: the
                           conditioning of the design in the units it was given
                           (what normal equations would square), for studies
                           of input scaling; the solver never looks at it */
  size_t weak_col;  /* column with the smallest normalised |R_jj| ... */
  double weak_diag; /* ... and that value: the distance of the unit column from
                       the span of the earlier ones */
} rtf_lsq_result;

/* Default smallest reciprocal condition number accepted by rtf_lsq_solve:
 * beyond 1e14 a double solution has no significant digit left. */
#define RTF_LSQ_RCOND_MIN 1e-14

/* Solve. x: ncols x nrhs column-major (ld ncols); rss: nrhs residual sums of
 * squares (may be NULL); res: conditioning (may be NULL). rcond_min <= 0
 * selects RTF_LSQ_RCOND_MIN. Errors: RTF_EINVAL (fewer rows than columns),
 * RTF_ERANK (a zero column, a column dependent on earlier ones, or a
 * condition estimate above 1/rcond_min: the message names the column and
 * res->weak_col holds it), RTF_ENOMEM. x is untouched on error. */
int rtf_lsq_solve(const rtf_lsq *q, double rcond_min, double *x, double *rss, rtf_lsq_result *res,
                  rtf_error *err);

#endif
