/* fit.c: samples, mirroring and dense least-squares fits. Invariant: a fit
 * validates everything (sizes, finiteness, rank) before it fills any output
 * polynomial, so a caller never receives a partly written or NaN model. */
#include "fit.h"

#include <math.h>
#include <string.h>

#include "alloc.h"
#include "fit_impl.h"
#include "lsq.h"

static const char *const input_name[3] = {"y", "dx", "dy"};

/* ---------------------------------------------------------------- samples */

int rtf_samples_alloc(rtf_samples *s, size_t n, unsigned outmask, rtf_error *err) {
  memset(s, 0, sizeof *s);
  size_t cols = 3;
  for (int k = 0; k < RTF_OUT_COUNT; k++) cols += (outmask >> k) & 1;
  double *m = rtf_malloc_array(n * cols + 1, sizeof(double));
  if (!m) return rtf_error_set(err, RTF_ENOMEM, "%zu samples: out of memory", n);
  s->block = m;
  s->n = n;
  s->y = m;
  s->dx = m + n;
  s->dy = m + 2 * n;
  size_t c = 3;
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if ((outmask >> k) & 1) s->out[k] = m + n * c++;
  return RTF_OK;
}

void rtf_samples_free(rtf_samples *s) {
  if (!s) return;
  rtf_free(s->block);
  memset(s, 0, sizeof *s);
}

int rtf_samples_mirror(const rtf_samples *in, rtf_samples *out, rtf_error *err) {
  unsigned mask = 0;
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if (in->out[k]) mask |= RTF_OUTMASK(k);
  size_t n = in->n;
  int st = rtf_samples_alloc(out, 2 * n, mask, err);
  if (st) return st;
  const double *src[3] = {in->y, in->dx, in->dy};
  double *dst[3] = {out->y, out->dx, out->dy};
  for (int v = 0; v < 3; v++)
    for (size_t i = 0; i < n; i++) {
      dst[v][i] = src[v][i];
      dst[v][n + i] = -src[v][i];
    }
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    if (!in->out[k]) continue;
    /* Rotation by pi about z flips the transverse components, keeps z, dz. */
    double sign = (k == RTF_OUT_Z || k == RTF_OUT_DZ) ? 1 : -1;
    for (size_t i = 0; i < n; i++) {
      out->out[k][i] = in->out[k][i];
      out->out[k][n + i] = sign * in->out[k][i];
    }
  }
  return RTF_OK;
}

int rtf_samples_subset(const rtf_samples *s, const unsigned char *keep, int want, rtf_samples *out,
                       rtf_error *err) {
  unsigned mask = 0;
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if (s->out[k]) mask |= RTF_OUTMASK(k);
  size_t n = 0;
  want = want != 0;
  for (size_t i = 0; i < s->n; i++) n += (keep[i] != 0) == want;
  int st = rtf_samples_alloc(out, n, mask, err);
  if (st) return st;
  size_t j = 0;
  for (size_t i = 0; i < s->n; i++) {
    if ((keep[i] != 0) != want) continue;
    out->y[j] = s->y[i];
    out->dx[j] = s->dx[i];
    out->dy[j] = s->dy[i];
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if (s->out[k]) out->out[k][j] = s->out[k][i];
    j++;
  }
  return RTF_OK;
}

int rtf_samples_check(const rtf_samples *s, unsigned outmask, rtf_error *err) {
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if (((outmask >> k) & 1) && !s->out[k])
      return rtf_error_set(err, RTF_EINVAL, "samples have no output %s", rtf_output_name(k));
  const double *in[3] = {s->y, s->dx, s->dy};
  for (size_t i = 0; i < s->n; i++) {
    for (int v = 0; v < 3; v++)
      if (!isfinite(in[v][i]))
        return rtf_error_set(err, RTF_EINVAL, "sample row %zu: input %s is %g", i, input_name[v],
                             in[v][i]);
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if (((outmask >> k) & 1) && !isfinite(s->out[k][i]))
        return rtf_error_set(err, RTF_EINVAL, "sample row %zu: output %s is %g", i,
                             rtf_output_name(k), s->out[k][i]);
  }
  return RTF_OK;
}

void rtf_samples_halfrange(const rtf_samples *s, double scale[3]) {
  const double *in[3] = {s->y, s->dx, s->dy};
  for (int v = 0; v < 3; v++) {
    double m = 0;
    for (size_t i = 0; i < s->n; i++)
      if (fabs(in[v][i]) > m) m = fabs(in[v][i]);
    scale[v] = m > 0 && isfinite(m) ? m : 1;
  }
}

/* ---------------------------------------------------------------- shared */

void rtf_fitimpl_options(const rtf_fit_options *opt, const rtf_samples *s, rtf_fit_options *o) {
  if (opt)
    *o = *opt;
  else
    memset(o, 0, sizeof *o);
  if (o->block_rows == 0) o->block_rows = RTF_FIT_BLOCK_ROWS;
  if (o->rcond_min <= 0) o->rcond_min = RTF_LSQ_RCOND_MIN;
  if (o->scale[0] == 0 && o->scale[1] == 0 && o->scale[2] == 0) rtf_samples_halfrange(s, o->scale);
}

int rtf_fitimpl_check(const rtf_samples *s, const rtf_terms *terms, unsigned outmask, int basis,
                      const char *what, rtf_error *err) {
  if (terms->n == 0) return rtf_error_set(err, RTF_EINVAL, "fit with an empty term set");
  if (outmask == 0 || (outmask & ~RTF_OUTMASK_ALL))
    return rtf_error_set(err, RTF_EINVAL, "output mask 0x%x selects no valid output", outmask);
  if (basis != RTF_BASIS_MONOMIAL && basis != RTF_BASIS_LEGENDRE)
    return rtf_error_set(err, RTF_EINVAL, "unknown basis %d", basis);
  int d = rtf_terms_degree(terms);
  if (d > RTF_POLY_MAX_DEGREE)
    return rtf_error_set(err, RTF_EINVAL, "term set of degree %d: at most %d", d,
                         RTF_POLY_MAX_DEGREE);
  if (basis == RTF_BASIS_LEGENDRE && d > RTF_LEGENDRE_MAX_DEGREE)
    return rtf_error_set(err, RTF_EINVAL, "Legendre basis of degree %d: at most %d", d,
                         RTF_LEGENDRE_MAX_DEGREE);
  if (s->n == 0) return rtf_error_set(err, RTF_EINVAL, "%s: empty data set", what);
  if (s->n < terms->n)
    return rtf_error_set(err, RTF_EINVAL,
                         "%s: %zu terms but only %zu samples: the dictionary is larger than "
                         "the data",
                         what, terms->n, s->n);
  int st = rtf_samples_check(s, outmask, err);
  if (st) return rtf_error_prefix(err, st, "%s", what);
  return RTF_OK;
}

/* Per-row tables of the scaled inputs' powers or Legendre values up to
 * degree d: tab[(v * (d + 1) + e) * m + i]. */
static void basis_tables(const rtf_samples *s, size_t i0, size_t m, int d, int basis,
                         const double scale[3], double *tab) {
  const double *in[3] = {s->y, s->dx, s->dy};
  const size_t D = (size_t)d + 1;
  for (int v = 0; v < 3; v++) {
    double *t0 = tab + (size_t)v * D * m, inv = 1 / scale[v];
    for (size_t i = 0; i < m; i++) t0[i] = 1;
    if (d == 0) continue;
    double *t1 = t0 + m;
    for (size_t i = 0; i < m; i++) t1[i] = in[v][i0 + i] * inv;
    for (int e = 2; e <= d; e++) {
      double *te = t0 + (size_t)e * m, *tp = te - m, *tq = te - 2 * m;
      if (basis == RTF_BASIS_LEGENDRE) {
        /* e P_e = (2e-1) u P_{e-1} - (e-1) P_{e-2} */
        double a = (2.0 * e - 1) / e, b = (e - 1.0) / e;
        for (size_t i = 0; i < m; i++) te[i] = a * t1[i] * tp[i] - b * tq[i];
      } else {
        for (size_t i = 0; i < m; i++) te[i] = tp[i] * t1[i];
      }
    }
  }
}

int rtf_fitimpl_compress(const rtf_samples *s, const rtf_terms *terms, unsigned outmask,
                         const rtf_fit_options *o, rtf_lsq **qout, rtf_error *err) {
  *qout = NULL;
  int outs[RTF_OUT_COUNT], nout = 0;
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if ((outmask >> k) & 1) outs[nout++] = k;
  const size_t p = terms->n, ncol = p + (size_t)nout;
  const int d = rtf_terms_degree(terms);
  const size_t D = (size_t)d + 1;
  size_t mb = o->block_rows < s->n ? o->block_rows : s->n;
  rtf_lsq *q = NULL;
  int st = rtf_lsq_new(p, (size_t)nout, &q, err);
  if (st) return st;
  double *W = rtf_malloc_array(mb * ncol, sizeof(double));
  double *tab = rtf_malloc_array(3 * D * mb, sizeof(double));
  if (!W || !tab) {
    st = rtf_error_set(err, RTF_ENOMEM, "QR block of %zu x %zu: out of memory", mb, ncol);
    goto out;
  }
  for (size_t i0 = 0; i0 < s->n; i0 += mb) {
    size_t m = s->n - i0 < mb ? s->n - i0 : mb;
    basis_tables(s, i0, m, d, o->basis, o->scale, tab);
    for (size_t j = 0; j < p; j++) {
      const double *ta = tab + (0 * D + terms->a[j]) * m;
      const double *tb = tab + (1 * D + terms->b[j]) * m;
      const double *tc = tab + (2 * D + terms->c[j]) * m;
      double *w = W + j * m;
      for (size_t i = 0; i < m; i++) w[i] = ta[i] * tb[i] * tc[i];
    }
    for (int r = 0; r < nout; r++)
      memcpy(W + (p + (size_t)r) * m, s->out[outs[r]] + i0, m * sizeof(double));
    st = rtf_lsq_add(q, m, W, m, err);
    if (st) {
      /* Finite inputs whose powers overflow: say which rows. */
      rtf_error_prefix(err, st, "rows %zu..%zu", i0, i0 + m - 1);
      goto out;
    }
  }
out:
  rtf_free(W);
  rtf_free(tab);
  if (st)
    rtf_lsq_free(q);
  else
    *qout = q;
  return st;
}

int rtf_fitimpl_rank_error(const rtf_terms *terms, size_t j, const rtf_error *lsq_err,
                           rtf_error *err) {
  if (j < terms->n)
    return rtf_error_set(err, RTF_ERANK, "term %zu (y^%d dx^%d dy^%d): %s", j, terms->a[j],
                         terms->b[j], terms->c[j], lsq_err->msg);
  return rtf_error_set(err, RTF_ERANK, "%s", lsq_err->msg);
}

/* ---------------------------------------------------------------- dense */

int rtf_fit_dense(const rtf_samples *s, const rtf_terms *terms, unsigned outmask,
                  const rtf_fit_options *opt, rtf_poly *polys, rtf_fit_report *rep,
                  rtf_error *err) {
  rtf_fit_options o;
  int basis = opt ? opt->basis : RTF_BASIS_MONOMIAL;
  int st = rtf_fitimpl_check(s, terms, outmask, basis, "dense fit", err);
  if (st) return st;
  rtf_fitimpl_options(opt, s, &o);
  for (int v = 0; v < 3; v++)
    if (!(o.scale[v] > 0) || !isfinite(o.scale[v]))
      return rtf_error_set(err, RTF_EINVAL, "half-range of %s is %g: must be positive",
                           input_name[v], o.scale[v]);
  if (o.basis == RTF_BASIS_LEGENDRE) {
    /* Check convertibility before the expensive part. */
    double *tmp = rtf_calloc(2 * terms->n, sizeof(double));
    if (!tmp) return rtf_error_set(err, RTF_ENOMEM, "out of memory");
    st = rtf_legendre_to_scaled(terms, tmp, tmp + terms->n, err);
    rtf_free(tmp);
    if (st) return st;
  }
  int outs[RTF_OUT_COUNT], nout = 0;
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if ((outmask >> k) & 1) outs[nout++] = k;
  const size_t p = terms->n;
  rtf_lsq *q = NULL;
  double *x = NULL, *mono = NULL;
  rtf_poly tmp[RTF_OUT_COUNT];
  int made = 0;
  st = rtf_fitimpl_compress(s, terms, outmask, &o, &q, err);
  if (st) goto out;
  x = rtf_malloc_array(p * (size_t)nout, sizeof(double));
  mono = rtf_malloc_array(p, sizeof(double));
  if (!x || !mono) {
    st = rtf_error_set(err, RTF_ENOMEM, "dense fit of %zu terms: out of memory", p);
    goto out;
  }
  double rss[RTF_OUT_COUNT];
  rtf_lsq_result res;
  rtf_error lerr;
  st = rtf_lsq_solve(q, o.rcond_min, x, rss, &res, &lerr);
  if (st == RTF_ERANK) {
    st = rtf_fitimpl_rank_error(terms, res.weak_col, &lerr, err);
    goto out;
  } else if (st) {
    st = rtf_error_set(err, st, "%s", lerr.msg);
    goto out;
  }
  for (made = 0; made < nout; made++) {
    double *c = x + (size_t)made * p;
    if (o.basis == RTF_BASIS_LEGENDRE) {
      st = rtf_legendre_to_scaled(terms, c, mono, err);
      if (st) goto out;
      c = mono;
    }
    st = rtf_poly_from_scaled(terms, c, o.scale, &tmp[made], err);
    if (st) goto out;
  }
  for (int r = 0; r < nout; r++) polys[outs[r]] = tmp[r];
  if (rep) {
    memset(rep, 0, sizeof *rep);
    rep->rows = s->n;
    memcpy(rep->scale, o.scale, sizeof o.scale);
    for (int r = 0; r < nout; r++) {
      rep->nterms[outs[r]] = p;
      rep->cond[outs[r]] = res.cond;
      rep->cond_unscaled[outs[r]] = res.cond_unscaled;
      rep->rms[outs[r]] = sqrt(rss[r] / (double)s->n);
    }
  }
out:
  if (st)
    for (int r = 0; r < made; r++) rtf_poly_free(&tmp[r]);
  rtf_lsq_free(q);
  rtf_free(x);
  rtf_free(mono);
  return st;
}

int rtf_fit_dense_degree(const rtf_samples *s, int degree, int parity, unsigned outmask,
                         const rtf_fit_options *opt, rtf_poly *polys, rtf_fit_report *rep,
                         rtf_error *err) {
  if (degree < 0 || degree > RTF_POLY_MAX_DEGREE)
    return rtf_error_set(err, RTF_EINVAL, "polynomial degree %d outside 0..%d", degree,
                         RTF_POLY_MAX_DEGREE);
  /* Outputs sharing a parity set share one factorisation. */
  static const unsigned groups[3] = {RTF_OUTMASK(RTF_OUT_X) | RTF_OUTMASK(RTF_OUT_DX),
                                     RTF_OUTMASK(RTF_OUT_Y) | RTF_OUTMASK(RTF_OUT_DY),
                                     RTF_OUTMASK(RTF_OUT_Z) | RTF_OUTMASK(RTF_OUT_DZ)};
  static const int rep_out[3] = {RTF_OUT_X, RTF_OUT_Y, RTF_OUT_Z};
  unsigned done = 0;
  rtf_fit_report total, one;
  memset(&total, 0, sizeof total);
  int st = RTF_OK;
  for (int g = 0; g < (parity ? 3 : 1); g++) {
    unsigned mask = parity ? (outmask & groups[g]) : outmask;
    if (!mask) continue;
    rtf_terms t;
    st = parity ? rtf_terms_parity(degree, rep_out[g], &t, err) : rtf_terms_full(degree, &t, err);
    if (st) break;
    st = rtf_fit_dense(s, &t, mask, opt, polys, &one, err);
    rtf_terms_free(&t);
    if (st) break;
    done |= mask;
    total.rows = one.rows;
    memcpy(total.scale, one.scale, sizeof one.scale);
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if ((mask >> k) & 1) {
        total.nterms[k] = one.nterms[k];
        total.cond[k] = one.cond[k];
        total.cond_unscaled[k] = one.cond_unscaled[k];
        total.rms[k] = one.rms[k];
      }
  }
  if (st) {
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if ((done >> k) & 1) rtf_poly_free(&polys[k]);
    return st;
  }
  if (rep) *rep = total;
  return RTF_OK;
}
