/* lsq.c: blocked Householder QR least squares. Invariant: after any sequence
 * of rtf_lsq_add calls, R (upper triangular, n = ncols + nrhs square) is the R
 * factor of all rows added so far, stacked: [A B] = Q R. Each block is folded
 * in by LAPACK's triangular-pentagonal QR (dtpqrt), which factorises [R; W]
 * without copying R and exploits its triangle. */
#include "lsq.h"

#include <lapacke.h>
#include <math.h>
#include <string.h>

#include "alloc.h"

/* Inner block size of dtpqrt: 32 measured fastest here (its panels are
 * level-2 work on all rows of a block, so wider panels cost more). */
#define TPQRT_NB 32

struct rtf_lsq {
  size_t p, k, n; /* unknowns, right-hand sides, n = p + k */
  size_t rows;
  double *R;    /* n x n, column-major, ld n */
  double *T;    /* nb x n block reflector factors */
  double *work; /* nb x n */
  size_t nb;
};

int rtf_lsq_new(size_t ncols, size_t nrhs, rtf_lsq **out, rtf_error *err) {
  *out = NULL;
  if (ncols < 1) return rtf_error_set(err, RTF_EINVAL, "least squares with no unknowns");
  rtf_lsq *q = rtf_calloc(1, sizeof *q);
  if (!q) return rtf_error_set(err, RTF_ENOMEM, "least-squares accumulator: out of memory");
  q->p = ncols;
  q->k = nrhs;
  q->n = ncols + nrhs;
  q->nb = q->n < TPQRT_NB ? q->n : TPQRT_NB;
  q->R = rtf_calloc(q->n * q->n, sizeof(double));
  q->T = rtf_malloc_array(q->nb * q->n, sizeof(double));
  q->work = rtf_malloc_array(q->nb * q->n, sizeof(double));
  if (!q->R || !q->T || !q->work) {
    rtf_lsq_free(q);
    return rtf_error_set(err, RTF_ENOMEM, "least-squares accumulator of %zu columns: out of memory",
                         ncols + nrhs);
  }
  *out = q;
  return RTF_OK;
}

void rtf_lsq_free(rtf_lsq *q) {
  if (!q) return;
  rtf_free(q->R);
  rtf_free(q->T);
  rtf_free(q->work);
  rtf_free(q);
}

size_t rtf_lsq_rows(const rtf_lsq *q) { return q->rows; }

const double *rtf_lsq_triangle(const rtf_lsq *q, size_t *ld) {
  if (ld) *ld = q->n;
  return q->R;
}

int rtf_lsq_add(rtf_lsq *q, size_t nrows, double *W, size_t ldw, rtf_error *err) {
  if (nrows == 0) return RTF_OK;
  if (ldw < nrows)
    return rtf_error_set(err, RTF_EINVAL, "leading dimension %zu below %zu rows", ldw, nrows);
  for (size_t j = 0; j < q->n; j++)
    for (size_t i = 0; i < nrows; i++)
      if (!isfinite(W[j * ldw + i]))
        return rtf_error_set(err, RTF_EINVAL, "row %zu, column %zu of the block is %g", i, j,
                             W[j * ldw + i]);
  lapack_int info = LAPACKE_dtpqrt_work(LAPACK_COL_MAJOR, (lapack_int)nrows, (lapack_int)q->n, 0,
                                        (lapack_int)q->nb, q->R, (lapack_int)q->n, W,
                                        (lapack_int)ldw, q->T, (lapack_int)q->nb, q->work);
  if (info != 0) /* only argument errors are possible: a programming error */
    return rtf_error_set(err, RTF_EINVAL, "dtpqrt refused argument %d", (int)-info);
  q->rows += nrows;
  return RTF_OK;
}

int rtf_lsq_solve(const rtf_lsq *q, double rcond_min, double *x, double *rss, rtf_lsq_result *res,
                  rtf_error *err) {
  const size_t p = q->p, n = q->n;
  if (rcond_min <= 0) rcond_min = RTF_LSQ_RCOND_MIN;
  if (q->rows < p)
    return rtf_error_set(err, RTF_EINVAL, "%zu unknowns but only %zu rows", p, q->rows);
  double *Rn = rtf_malloc_array(p * p, sizeof(double));
  double *norm = rtf_malloc_array(p, sizeof(double));
  double *work = rtf_malloc_array(3 * p, sizeof(double));
  lapack_int *iwork = rtf_malloc_array(p, sizeof(lapack_int));
  double *sol = rtf_malloc_array(p * (q->k ? q->k : 1), sizeof(double));
  int st = RTF_OK;
  if (!Rn || !norm || !work || !iwork || !sol) {
    st = rtf_error_set(err, RTF_ENOMEM, "least-squares solve of %zu columns: out of memory", p);
    goto out;
  }
  /* Column j of R has the norm of column j of A (Q is orthogonal): the
   * normalisation costs nothing and makes the condition estimate and the
   * dependence test independent of the columns' units. */
  size_t weak = 0;
  double weakd = INFINITY;
  for (size_t j = 0; j < p; j++) {
    double s = 0;
    for (size_t i = 0; i <= j; i++) s += q->R[j * n + i] * q->R[j * n + i];
    norm[j] = sqrt(s);
    if (norm[j] == 0) {
      if (res) res->weak_col = j, res->weak_diag = 0, res->cond = res->cond_unscaled = INFINITY;
      st = rtf_error_set(err, RTF_ERANK, "column %zu is zero on every row", j);
      goto out;
    }
    for (size_t i = 0; i < p; i++) Rn[j * p + i] = i <= j ? q->R[j * n + i] / norm[j] : 0;
    double d = fabs(Rn[j * p + j]);
    if (d < weakd) weakd = d, weak = j;
  }
  double rcond = 0;
  if (res) {
    /* The unnormalised estimate (Rn is overwritten below). */
    for (size_t j = 0; j < p; j++)
      for (size_t i = 0; i < p; i++) Rn[j * p + i] = i <= j ? q->R[j * n + i] : 0;
    LAPACKE_dtrcon_work(LAPACK_COL_MAJOR, '1', 'U', 'N', (lapack_int)p, Rn, (lapack_int)p, &rcond,
                        work, iwork);
    res->cond_unscaled = rcond > 0 ? 1 / rcond : INFINITY;
    for (size_t j = 0; j < p; j++)
      for (size_t i = 0; i < p; i++) Rn[j * p + i] = i <= j ? q->R[j * n + i] / norm[j] : 0;
  }
  LAPACKE_dtrcon_work(LAPACK_COL_MAJOR, '1', 'U', 'N', (lapack_int)p, Rn, (lapack_int)p, &rcond,
                      work, iwork);
  if (res) {
    res->cond = rcond > 0 ? 1 / rcond : INFINITY;
    res->weak_col = weak;
    res->weak_diag = weakd;
  }
  if (!(rcond >= rcond_min)) {
    st = rtf_error_set(err, RTF_ERANK,
                       "rank deficient: condition estimate %.3g above %.3g; column %zu is the "
                       "most dependent on earlier ones (normalised |R_jj| = %.3g)",
                       rcond > 0 ? 1 / rcond : INFINITY, 1 / rcond_min, weak, weakd);
    goto out;
  }
  for (size_t r = 0; r < q->k; r++) memcpy(sol + r * p, q->R + (p + r) * n, p * sizeof(double));
  if (q->k) {
    lapack_int info = LAPACKE_dtrtrs_work(LAPACK_COL_MAJOR, 'U', 'N', 'N', (lapack_int)p,
                                          (lapack_int)q->k, Rn, (lapack_int)p, sol, (lapack_int)p);
    if (info != 0) {
      st = rtf_error_set(err, RTF_ERANK, "column %d is exactly dependent on earlier ones",
                         (int)info - 1);
      goto out;
    }
  }
  for (size_t r = 0; r < q->k; r++) {
    for (size_t j = 0; j < p; j++) x[r * p + j] = sol[r * p + j] / norm[j];
    if (rss) {
      double s = 0;
      for (size_t i = p; i <= p + r; i++) s += q->R[(p + r) * n + i] * q->R[(p + r) * n + i];
      rss[r] = s;
    }
  }
out:
  rtf_free(Rn);
  rtf_free(norm);
  rtf_free(work);
  rtf_free(iwork);
  rtf_free(sol);
  return st;
}
