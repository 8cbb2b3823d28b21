/* select.c: greedy forward selection (OLS, OMP) on a compressed data set.
 * Invariants between steps: the ns columns of Q are orthonormal and span the
 * chosen unit columns, with unit column of chosen[i] = Q T[:, i]; r is the
 * training residual b - Q Q^T b; for every candidate j, w_j is its unit
 * column minus its projection onto span(Q). Everything lives in the (p+1)-
 * dimensional space of the triangle R, where norms and inner products equal
 * those over all training rows. */
#include <cblas.h>
#include <lapacke.h>
#include <math.h>
#include <string.h>

#include "alloc.h"
#include "fit.h"
#include "fit_impl.h"
#include "lsq.h"

static double score_ols(double wr, double wnorm) { return fabs(wr) / wnorm; }
static double score_omp(double wr, double wnorm) {
  (void)wnorm;
  return fabs(wr);
}

const rtf_select_method rtf_select_ols = {"ols", score_ols};
const rtf_select_method rtf_select_omp = {"omp", score_omp};

struct rtf_selector {
  const rtf_select_method *method;
  const rtf_samples *train;
  const rtf_terms *dict;
  int output;
  rtf_select_options opt; /* defaults resolved */
  size_t p, M, budget, ns;
  rtf_lsq *qt, *qh; /* training and held-out triangles */
  const double *Rt, *Rh;
  size_t ldt, ldh;
  double *norm; /* column norms of the dictionary over all rows */
  double *Wc;   /* M x p candidate residual directions */
  double *Q;    /* M x budget */
  double *T;    /* budget x budget upper triangle */
  double *z;    /* Q^T b */
  double *r;    /* residual, M */
  double *xs;   /* scratch: coefficients on unit columns */
  size_t *sel;  /* chosen dictionary indices in entry order */
  unsigned char *chosen;
  double ntrain, nheld;
  double train_rms, held_rms, best_held;
  size_t best_n, since_best;
  int pruned; /* rtf_select_prune ran: sel[0..ns) is final, xs its coefficients */
  int ended;  /* rtf_select_truncate ran: no more forward steps */
};

static double dot(const double *a, const double *b, size_t n) {
  double s = 0;
  for (size_t i = 0; i < n; i++) s += a[i] * b[i];
  return s;
}

void rtf_select_free(rtf_selector *s) {
  if (!s) return;
  rtf_lsq_free(s->qt);
  rtf_lsq_free(s->qh);
  rtf_free(s->norm);
  rtf_free(s->Wc);
  rtf_free(s->Q);
  rtf_free(s->T);
  rtf_free(s->z);
  rtf_free(s->r);
  rtf_free(s->xs);
  rtf_free(s->sel);
  rtf_free(s->chosen);
  rtf_free(s);
}

/* Coefficients of the current selection on the scaled monomials, into xs
 * (entry order). T x = z, back substitution; then undo the normalisation. */
static void current_coeffs(const rtf_selector *s, double *x) {
  const size_t B = s->budget;
  if (s->pruned) {
    memcpy(x, s->xs, s->ns * sizeof(double));
    return;
  }
  for (size_t ii = s->ns; ii-- > 0;) {
    double v = s->z[ii];
    for (size_t k = ii + 1; k < s->ns; k++) v -= s->T[k * B + ii] * x[k];
    x[ii] = v / s->T[ii * B + ii];
  }
  for (size_t i = 0; i < s->ns; i++) x[i] /= s->norm[s->sel[i]];
}

/* RMS of the chosen terms with coefficients coef on a compressed triangle R
 * (leading dimension ld) of n rows: ||R [coef; -1]|| / sqrt(n); column j of R
 * is nonzero in rows 0..j only. */
static double triangle_rms(const rtf_selector *s, const double *R, size_t ld, double n,
                           const double *coef) {
  const size_t p = s->p;
  double ss = 0;
  for (size_t i = 0; i <= p; i++) {
    double v = -R[p * ld + i];
    for (size_t k = 0; k < s->ns; k++) {
      size_t j = s->sel[k];
      if (i <= j) v += coef[k] * R[j * ld + i];
    }
    ss += v * v;
  }
  return sqrt(ss / n);
}

static double heldout_rms(const rtf_selector *s, const double *coef) {
  return triangle_rms(s, s->Rh, s->ldh, s->nheld, coef);
}

int rtf_select_init(const rtf_select_method *method, const rtf_samples *train,
                    const rtf_samples *heldout, const rtf_terms *dict, int output,
                    const rtf_select_options *opt, rtf_selector **out, rtf_error *err) {
  *out = NULL;
  if (!method || !method->score)
    return rtf_error_set(err, RTF_EINVAL, "selection without a method");
  if (output < 0 || output >= RTF_OUT_COUNT)
    return rtf_error_set(err, RTF_EINVAL, "output index %d outside 0..%d", output,
                         RTF_OUT_COUNT - 1);
  rtf_select_options o;
  if (opt)
    o = *opt;
  else
    memset(&o, 0, sizeof o);
  if (o.fit.basis != RTF_BASIS_MONOMIAL)
    return rtf_error_set(err, RTF_EINVAL,
                         "sparse selection needs the scaled monomial basis: a sparse Legendre "
                         "set is dense as monomials");
  if (!(o.tol >= 0) || !(o.dep_tol >= 0))
    return rtf_error_set(err, RTF_EINVAL, "selection tolerances must be >= 0 (tol %g, dep_tol %g)",
                         o.tol, o.dep_tol);
  const unsigned mask = RTF_OUTMASK(output);
  int st = rtf_fitimpl_check(train, dict, mask, RTF_BASIS_MONOMIAL, "selection training set", err);
  if (st) return st;
  if (heldout) {
    if (heldout->n == 0) return rtf_error_set(err, RTF_EINVAL, "held-out set is empty");
    st = rtf_samples_check(heldout, mask, err);
    if (st) return rtf_error_prefix(err, st, "held-out set");
  }
  rtf_fitimpl_options(&o.fit, train, &o.fit);
  if (o.patience == 0) o.patience = RTF_SELECT_PATIENCE;
  if (o.dep_tol == 0) o.dep_tol = RTF_SELECT_DEP_TOL;
  const size_t p = dict->n;
  size_t budget = o.max_terms && o.max_terms < p ? o.max_terms : p;
  o.max_terms = budget;

  rtf_selector *s = rtf_calloc(1, sizeof *s);
  if (!s) return rtf_error_set(err, RTF_ENOMEM, "selector: out of memory");
  s->method = method;
  s->train = train;
  s->dict = dict;
  s->output = output;
  s->opt = o;
  s->p = p;
  s->M = p + 1;
  s->budget = budget;
  s->ntrain = (double)train->n;
  st = rtf_fitimpl_compress(train, dict, mask, &o.fit, &s->qt, err);
  if (st) goto fail;
  s->Rt = rtf_lsq_triangle(s->qt, &s->ldt);
  if (heldout) {
    st = rtf_fitimpl_compress(heldout, dict, mask, &o.fit, &s->qh, err);
    if (st) {
      rtf_error_prefix(err, st, "held-out set");
      goto fail;
    }
    s->Rh = rtf_lsq_triangle(s->qh, &s->ldh);
    s->nheld = (double)heldout->n;
  }
  const size_t M = s->M;
  s->norm = rtf_malloc_array(p, sizeof(double));
  s->Wc = rtf_malloc_array(M * p, sizeof(double));
  s->Q = rtf_malloc_array(M * budget, sizeof(double));
  s->T = rtf_calloc(budget * budget, sizeof(double));
  s->z = rtf_malloc_array(budget, sizeof(double));
  s->r = rtf_malloc_array(M, sizeof(double));
  s->xs = rtf_malloc_array(budget, sizeof(double));
  s->sel = rtf_malloc_array(budget, sizeof(size_t));
  s->chosen = rtf_calloc(p, 1);
  if (!s->norm || !s->Wc || !s->Q || !s->T || !s->z || !s->r || !s->xs || !s->sel || !s->chosen) {
    st = rtf_error_set(err, RTF_ENOMEM, "selector over %zu terms: out of memory", p);
    goto fail;
  }
  /* Normalise the columns before selecting: scores compare directions, not
   * the columns' magnitudes. A zero column gets w = 0 and is never chosen. */
  for (size_t j = 0; j < p; j++) {
    const double *c = s->Rt + j * s->ldt;
    double nn = sqrt(dot(c, c, j + 1));
    s->norm[j] = nn;
    for (size_t i = 0; i < M; i++) s->Wc[j * M + i] = (i <= j && nn > 0) ? c[i] / nn : 0;
  }
  memcpy(s->r, s->Rt + p * s->ldt, M * sizeof(double));
  s->train_rms = sqrt(dot(s->r, s->r, M) / s->ntrain);
  s->held_rms = s->best_held = NAN;
  if (heldout) {
    s->held_rms = heldout_rms(s, s->xs);
    s->best_held = INFINITY; /* the first term always counts as progress */
  }
  *out = s;
  return RTF_OK;
fail:
  rtf_select_free(s);
  return st;
}

int rtf_select_step(rtf_selector *s, rtf_select_info *info, rtf_error *err) {
  (void)err;
  const size_t M = s->M, p = s->p, B = s->budget;
  memset(info, 0, sizeof *info);
  info->nterms = s->ns;
  info->train_rms = s->train_rms;
  info->heldout_rms = s->held_rms;
  if (s->pruned || s->ended) return info->stop = RTF_SELECT_EXHAUSTED, RTF_OK;
  if (s->ns >= B) return info->stop = RTF_SELECT_BUDGET, RTF_OK;
  if (s->opt.tol > 0 && s->train_rms <= s->opt.tol) return info->stop = RTF_SELECT_TOL, RTF_OK;
  if (s->qh && s->since_best >= s->opt.patience) return info->stop = RTF_SELECT_HELDOUT, RTF_OK;
  /* Strictly larger score wins, scanning in dictionary order: ties go to the
   * earlier term, so the selection is deterministic. */
  size_t best = p;
  double bs = -1, bn = 0;
  for (size_t j = 0; j < p; j++) {
    if (s->chosen[j]) continue;
    const double *w = s->Wc + j * M;
    double wn = sqrt(dot(w, w, M));
    if (!(wn >= s->opt.dep_tol)) continue;
    double sc = s->method->score(dot(w, s->r, M), wn);
    if (sc > bs) bs = sc, best = j, bn = wn;
  }
  if (best == p) return info->stop = RTF_SELECT_EXHAUSTED, RTF_OK;
  const size_t k = s->ns;
  double *q = s->Q + k * M;
  const double *w = s->Wc + best * M;
  for (size_t i = 0; i < M; i++) q[i] = w[i] / bn;
  /* One more Gram-Schmidt pass: w_j was updated over many steps and has lost
   * orthogonality in proportion to how much it shrank ("twice is enough"). */
  for (size_t i = 0; i < k; i++) {
    const double *qi = s->Q + i * M;
    double h = dot(qi, q, M);
    for (size_t l = 0; l < M; l++) q[l] -= h * qi[l];
  }
  double qn = sqrt(dot(q, q, M));
  for (size_t l = 0; l < M; l++) q[l] /= qn;
  /* Gram-Schmidt coefficients of the new unit column, from the column itself. */
  const double *col = s->Rt + best * s->ldt;
  for (size_t i = 0; i <= k; i++)
    s->T[k * B + i] = dot(s->Q + i * M, col, best + 1) / s->norm[best];
  s->z[k] = dot(q, s->r, M);
  for (size_t l = 0; l < M; l++) s->r[l] -= s->z[k] * q[l];
  for (size_t j = 0; j < p; j++) {
    if (s->chosen[j] || j == best) continue;
    double *wj = s->Wc + j * M;
    double h = dot(q, wj, M);
    for (size_t l = 0; l < M; l++) wj[l] -= h * q[l];
  }
  s->chosen[best] = 1;
  s->sel[k] = best;
  s->ns = k + 1;
  s->train_rms = sqrt(dot(s->r, s->r, M) / s->ntrain);
  if (s->qh) {
    current_coeffs(s, s->xs);
    s->held_rms = heldout_rms(s, s->xs);
    if (s->held_rms < s->best_held) {
      s->best_held = s->held_rms;
      s->best_n = s->ns;
      s->since_best = 0;
    } else {
      s->since_best++;
    }
  }
  info->stop = RTF_SELECT_CONTINUE;
  info->nterms = s->ns;
  info->term = best;
  info->a = s->dict->a[best];
  info->b = s->dict->b[best];
  info->c = s->dict->c[best];
  info->train_rms = s->train_rms;
  info->heldout_rms = s->held_rms;
  return RTF_OK;
}

/* ---- backward elimination ----
 * On the compressed problem the chosen columns (normalised) and the right-hand
 * side form an M x (k+1) matrix with the training residual norms of every
 * subset; its QR triangle R (k+1 square) holds them as well, so each step works
 * on R alone. With beta = R11^-1 r12 the coefficients and G = R11^-1, deleting
 * term j raises the residual sum of squares by beta_j^2 / |row j of G|^2 (the
 * classical t-statistic identity); the term of least increase goes, and the
 * triangle is refactored without its column. O(k^3) per step, no data pass.
 * Exchanges (swap_pass) then look, for each chosen term, for the dictionary
 * term that would serve better in its place; each one made lowers the
 * residual, which can make room for another elimination. */

/* QR of the m x n column-major matrix A in place (lda m), R in its upper
 * triangle; tau and work as LAPACK wants them. */
/* Most rounds of elimination and exchanges (each lowers the residual or ends). */
#define RTF_PRUNE_ROUNDS 12

static int qr_inplace(double *A, size_t m, size_t n, double *tau, double *work, size_t lwork) {
  return LAPACKE_dgeqrf_work(LAPACK_COL_MAJOR, (lapack_int)m, (lapack_int)n, A, (lapack_int)m,
                             tau, work, (lapack_int)lwork) != 0;
}

/* Rk (leading dimension n1): the (k+1)-square QR triangle of [unit columns of
 * set (from D, the unit dictionary columns) | right-hand side], from scratch
 * (A: M x n1 scratch). */
static int factor_set(const rtf_selector *s, const double *D, const size_t *set, size_t k,
                      size_t n1, double *A, double *Rk, double *tau, double *work, size_t lwork) {
  const size_t M = s->M;
  for (size_t i = 0; i < k; i++) memcpy(A + i * M, D + set[i] * M, M * sizeof(double));
  memcpy(A + k * M, s->Rt + s->p * s->ldt, M * sizeof(double));
  if (qr_inplace(A, M, k + 1, tau, work, lwork)) return 1;
  memset(Rk, 0, n1 * n1 * sizeof(double));
  for (size_t j = 0; j <= k; j++)
    for (size_t i = 0; i <= j; i++) Rk[j * n1 + i] = A[j * M + i];
  return 0;
}

/* Backward elimination on Rk and set (k terms) while the residual sum of
 * squares stays <= limit. */
static void eliminate(size_t *set, size_t *kp, size_t n1, double *Rk, double *G, double *tau,
                      double *work, size_t lwork, double limit) {
  size_t k = *kp;
  for (;;) {
    double rss = Rk[k * n1 + k] * Rk[k * n1 + k];
    if (k <= 1) break;
    /* G = R11^-1 (upper), beta = G r12. */
    for (size_t j = 0; j < k; j++)
      for (size_t i = 0; i < k; i++) G[j * k + i] = i <= j ? Rk[j * n1 + i] : 0;
    if (LAPACKE_dtrtri_work(LAPACK_COL_MAJOR, 'U', 'N', (lapack_int)k, G, (lapack_int)k) != 0)
      break; /* singular: keep what there is */
    size_t drop = k;
    double least = INFINITY;
    for (size_t j = 0; j < k; j++) {
      double beta = 0, g2 = 0;
      for (size_t l = j; l < k; l++) {
        beta += G[l * k + j] * Rk[k * n1 + l];
        g2 += G[l * k + j] * G[l * k + j];
      }
      double inc = beta * beta / g2;
      if (inc < least) least = inc, drop = j;
    }
    if (drop == k || !(rss + least <= limit)) break;
    /* Delete column drop (and its set entry), shift the rest left, refactor
     * the (k+1) x k Hessenberg remainder. The increases depend on squares
     * only, so the signs LAPACK leaves on the diagonal do not matter. */
    for (size_t j = drop; j < k; j++) {
      memcpy(Rk + j * n1, Rk + (j + 1) * n1, n1 * sizeof(double));
      if (j + 1 < k) set[j] = set[j + 1];
    }
    k--;
    if (qr_inplace(Rk, n1, k + 1, tau, work, lwork)) break;
    for (size_t j = 0; j <= k; j++)
      for (size_t i = j + 1; i < n1; i++) Rk[j * n1 + i] = 0;
  }
  *kp = k;
}

static int cmp_size(const void *a, const void *b) {
  size_t x = *(const size_t *)a, y = *(const size_t *)b;
  return (x > y) - (x < y);
}

/* One pass of exchanges: for each chosen term in turn, the dictionary term
 * (not chosen, or itself) that lowers the residual most in its place, from an
 * orthonormal basis Q of the others: with W = Q^T D (D the unit dictionary
 * columns) and q = Q^T b, candidate c leaves rss_without - (d_c.b - w_c.q)^2 /
 * (1 - |w_c|^2). An exchange is made when it lowers the residual; *rss follows.
 * Returns the number of exchanges. */
static size_t swap_pass(const rtf_selector *s, size_t *set, size_t k, double *rss, const double *D,
                        const double *Db, double bb, double *Q, double *W, double *q, double *tau,
                        double *work, size_t lwork, unsigned char *in) {
  const size_t M = s->M, p = s->p;
  const double dep2 = s->opt.dep_tol * s->opt.dep_tol;
  size_t swaps = 0;
  if (k < 2) return 0;
  for (size_t j = 0; j < k; j++) {
    size_t m = 0;
    for (size_t i = 0; i < k; i++)
      if (i != j) memcpy(Q + m++ * M, D + set[i] * M, M * sizeof(double));
    if (LAPACKE_dgeqrf_work(LAPACK_COL_MAJOR, (lapack_int)M, (lapack_int)m, Q, (lapack_int)M, tau,
                            work, (lapack_int)lwork) != 0 ||
        LAPACKE_dorgqr_work(LAPACK_COL_MAJOR, (lapack_int)M, (lapack_int)m, (lapack_int)m, Q,
                            (lapack_int)M, tau, work, (lapack_int)lwork) != 0)
      return swaps;
    const double *b = s->Rt + p * s->ldt;
    double qq = 0;
    for (size_t i = 0; i < m; i++) {
      q[i] = dot(Q + i * M, b, M);
      qq += q[i] * q[i];
    }
    cblas_dgemm(CblasColMajor, CblasTrans, CblasNoTrans, (int)m, (int)p, (int)M, 1.0, Q, (int)M, D,
                (int)M, 0.0, W, (int)m);
    const double without = bb - qq;
    size_t best = set[j];
    double best_rss = *rss;
    for (size_t c = 0; c < p; c++) {
      if (in[c] || !(s->norm[c] > 0)) continue; /* chosen (incl. set[j]: its rss is *rss) */
      const double *w = W + c * m;
      double ww = 0, wq = 0;
      for (size_t i = 0; i < m; i++) ww += w[i] * w[i], wq += w[i] * q[i];
      double den = 1 - ww;
      if (!(den > dep2)) continue;
      double num = Db[c] - wq, r = without - num * num / den;
      if (r < best_rss * (1 - 1e-12)) best_rss = r, best = c;
    }
    if (best != set[j]) {
      in[set[j]] = 0;
      in[best] = 1;
      set[j] = best;
      *rss = best_rss;
      swaps++;
    }
  }
  return swaps;
}

int rtf_select_prune(rtf_selector *s, double tol, rtf_error *err) {
  if (s->pruned) return RTF_OK;
  const size_t M = s->M, p = s->p, k0 = s->ns;
  if (k0 == 0) return rtf_error_set(err, RTF_EINVAL, "pruning: no term chosen");
  if (!(tol >= 0)) return rtf_error_set(err, RTF_EINVAL, "pruning tolerance %g must be >= 0", tol);
  const size_t n1 = k0 + 1, lwork = 64 * (M > n1 ? M : n1);
  double *A = rtf_malloc_array(M * n1, sizeof(double));
  double *Rk = rtf_malloc_array(n1 * n1, sizeof(double));
  double *G = rtf_malloc_array(k0 * k0, sizeof(double));
  double *tau = rtf_malloc_array(M + n1, sizeof(double));
  double *work = rtf_malloc_array(lwork, sizeof(double));
  double *D = rtf_malloc_array(M * p, sizeof(double));
  double *Db = rtf_malloc_array(p, sizeof(double));
  double *W = rtf_malloc_array(k0 * p, sizeof(double));
  double *q = rtf_malloc_array(k0, sizeof(double));
  size_t *set = rtf_malloc_array(k0, sizeof(size_t));
  unsigned char *in = rtf_calloc(p, 1);
  int st = RTF_OK;
  if (!A || !Rk || !G || !tau || !work || !D || !Db || !W || !q || !set || !in) {
    st = rtf_error_set(err, RTF_ENOMEM, "pruning %zu terms: out of memory", k0);
    goto out;
  }
  /* Dictionary order, so that ties break the same way whatever the entry order. */
  size_t k = 0;
  for (size_t j = 0; j < p; j++)
    if (s->chosen[j]) set[k++] = j;
  const double *b = s->Rt + p * s->ldt;
  const double bb = dot(b, b, M);
  for (size_t c = 0; c < p; c++) {
    const double *col = s->Rt + c * s->ldt;
    for (size_t l = 0; l < M; l++) D[c * M + l] = (l <= c && s->norm[c] > 0) ? col[l] / s->norm[c] : 0;
    Db[c] = dot(D + c * M, b, M);
  }
  const double limit = tol * tol * s->ntrain;
  /* Eliminate, then exchange terms while that lowers the residual (which
   * makes room to eliminate again), until neither changes the set. The
   * residual falls at every exchange, so this ends; the rounds are capped. */
  for (int round = 0; round < RTF_PRUNE_ROUNDS; round++) {
    if (factor_set(s, D, set, k, n1, A, Rk, tau, work, lwork)) {
      st = rtf_error_set(err, RTF_ERANK, "pruning: QR of %zu terms failed", k);
      goto out;
    }
    eliminate(set, &k, n1, Rk, G, tau, work, lwork, limit);
    double rss = Rk[k * n1 + k] * Rk[k * n1 + k];
    memset(in, 0, p);
    for (size_t i = 0; i < k; i++) in[set[i]] = 1;
    size_t swaps = swap_pass(s, set, k, &rss, D, Db, bb, A, W, q, tau, work, lwork, in);
    qsort(set, k, sizeof *set, cmp_size);
    if (swaps == 0) break; /* elimination has nothing more to take either */
  }
  if (factor_set(s, D, set, k, n1, A, Rk, tau, work, lwork)) {
    st = rtf_error_set(err, RTF_ERANK, "pruning: QR of %zu terms failed", k);
    goto out;
  }
  /* Final coefficients on the scaled monomials: R11 x = r12, then undo the
   * normalisation. */
  for (size_t ii = k; ii-- > 0;) {
    double v = Rk[k * n1 + ii];
    for (size_t l = ii + 1; l < k; l++) v -= Rk[l * n1 + ii] * s->xs[l];
    s->xs[ii] = v / Rk[ii * n1 + ii];
  }
  for (size_t i = 0; i < k; i++) s->xs[i] /= s->norm[set[i]];
  memset(s->chosen, 0, p);
  for (size_t i = 0; i < k; i++) s->sel[i] = set[i], s->chosen[set[i]] = 1;
  s->ns = k;
  s->train_rms = fabs(Rk[k * n1 + k]) / sqrt(s->ntrain);
  s->best_n = 0; /* the pruned set is the answer, not a held-out prefix */
  if (s->qh) s->held_rms = heldout_rms(s, s->xs);
  s->pruned = 1;
out:
  rtf_free(A);
  rtf_free(Rk);
  rtf_free(G);
  rtf_free(tau);
  rtf_free(work);
  rtf_free(D);
  rtf_free(Db);
  rtf_free(W);
  rtf_free(q);
  rtf_free(set);
  rtf_free(in);
  return st;
}

size_t rtf_select_nterms(const rtf_selector *s) { return s->ns; }

void rtf_select_current(const rtf_selector *s, size_t *terms, double *scaled_coeff) {
  current_coeffs(s, scaled_coeff);
  for (size_t i = 0; i < s->ns; i++) terms[i] = s->sel[i];
}

void rtf_select_scale(const rtf_selector *s, double scale[3]) {
  memcpy(scale, s->opt.fit.scale, 3 * sizeof(double));
}

int rtf_select_truncate(rtf_selector *s, size_t k, rtf_error *err) {
  if (s->pruned) return rtf_error_set(err, RTF_EINVAL, "truncating a selection that was pruned");
  if (k == 0 || k > s->ns)
    return rtf_error_set(err, RTF_EINVAL, "truncating %zu chosen terms to %zu: need 1..%zu", s->ns,
                         k, s->ns);
  /* Gram-Schmidt leaves the first k entries as they were when the k-th
   * entered: the leading k x k block of T and z[0..k) solve the prefix. */
  for (size_t i = k; i < s->ns; i++) s->chosen[s->sel[i]] = 0;
  s->ns = k;
  current_coeffs(s, s->xs);
  s->train_rms = triangle_rms(s, s->Rt, s->ldt, s->ntrain, s->xs);
  if (s->qh) s->held_rms = heldout_rms(s, s->xs);
  s->best_n = 0; /* the prefix is the answer */
  s->ended = 1;
  return RTF_OK;
}

double rtf_select_train_rms(const rtf_selector *s) { return s->train_rms; }

int rtf_select_done(rtf_selector *s, rtf_poly *poly, rtf_fit_report *rep, rtf_error *err) {
  size_t n = s->qh && s->best_n > 0 ? s->best_n : s->ns;
  if (n == 0) return rtf_error_set(err, RTF_EINVAL, "selection chose no term");
  /* Dictionary order: mark, then walk. */
  unsigned char *keep = rtf_calloc(s->p, 1);
  int *e = rtf_malloc_array(3 * n, sizeof(int));
  int st = RTF_OK;
  if (!keep || !e) {
    st = rtf_error_set(err, RTF_ENOMEM, "selection refit: out of memory");
    goto out;
  }
  for (size_t i = 0; i < n; i++) keep[s->sel[i]] = 1;
  size_t m = 0;
  for (size_t j = 0; j < s->p; j++)
    if (keep[j]) {
      e[m] = s->dict->a[j];
      e[n + m] = s->dict->b[j];
      e[2 * n + m] = s->dict->c[j];
      m++;
    }
  rtf_terms t;
  st = rtf_terms_list(n, e, e + n, e + 2 * n, &t, err);
  if (st) goto out;
  rtf_poly polys[RTF_OUT_COUNT];
  st = rtf_fit_dense(s->train, &t, RTF_OUTMASK(s->output), &s->opt.fit, polys, rep, err);
  rtf_terms_free(&t);
  if (st) {
    rtf_error_prefix(err, st, "refit of %zu selected terms", n);
    goto out;
  }
  *poly = polys[s->output];
out:
  rtf_free(keep);
  rtf_free(e);
  return st;
}

int rtf_fit_sparse(const rtf_select_method *method, const rtf_samples *train,
                   const rtf_samples *heldout, const rtf_terms *dict, int output,
                   const rtf_select_options *opt, rtf_poly *poly, rtf_fit_report *rep,
                   rtf_error *err) {
  rtf_selector *s;
  int st = rtf_select_init(method, train, heldout, dict, output, opt, &s, err);
  if (st) return st;
  rtf_select_info info;
  do {
    st = rtf_select_step(s, &info, err);
  } while (!st && info.stop == RTF_SELECT_CONTINUE);
  if (!st) st = rtf_select_done(s, poly, rep, err);
  rtf_select_free(s);
  return st;
}
