/* refine.c: image-space refinement. Parameters are the coefficients of out x,
 * y, dx, dy in scaled monomials (each input over its half-range), so that
 * they are of comparable size for the solver; the Jacobian is analytic:
 * a landing point X = x + t dx/dz, Y = y + t dy/dz (t the distance from the
 * output plane, dz = sqrt(1 - dx^2 - dy^2)) is linear in the coefficients of
 * x and y and smooth in those of dx and dy. */
#include "refine.h"
#include "alloc.h"
#include "nlls.h"

#include <math.h>
#include <string.h>

static const int outs[4] = {RTF_OUT_X, RTF_OUT_Y, RTF_OUT_DX, RTF_OUT_DY};

typedef struct problem {
  const rtf_poly *poly[4]; /* term sets of x, y, dx, dy */
  size_t off[5];           /* parameter offset of each output */
  size_t nrays;
  const double *mono;      /* nrays x off[4] scaled monomials, row major per ray and output */
  const double *truth;     /* nrays x ndist x 2 true landing points */
  const double *dist;      /* distances from the output plane */
  size_t ndist;
} problem;

/* Scaled monomial values of output k's terms at one sample. */
static void monomials(const rtf_poly *p, const double u[3], double *m) {
  for (size_t i = 0; i < p->terms.n; i++)
    m[i] = pow(u[0], p->terms.a[i]) * pow(u[1], p->terms.b[i]) * pow(u[2], p->terms.c[i]);
}

static int residuals(const double *x, double *r, double *jac, void *ctx) {
  const problem *pb = ctx;
  const size_t p = pb->off[4];
  if (jac) memset(jac, 0, pb->nrays * pb->ndist * 2 * p * sizeof *jac);
  for (size_t i = 0; i < pb->nrays; i++) {
    const double *m = pb->mono + i * p;
    double v[4];
    for (int k = 0; k < 4; k++) {
      double s = 0;
      for (size_t j = pb->off[k]; j < pb->off[k + 1]; j++) s += x[j] * m[j];
      v[k] = s;
    }
    double q = 1 - v[2] * v[2] - v[3] * v[3];
    if (!(q > 0)) return 1; /* no unit direction here: the solver shortens its step */
    double dz = sqrt(q), dz3 = q * dz;
    for (size_t d = 0; d < pb->ndist; d++) {
      double t = pb->dist[d];
      size_t row = (i * pb->ndist + d) * 2;
      r[row] = v[0] + t * v[2] / dz - pb->truth[row];
      r[row + 1] = v[1] + t * v[3] / dz - pb->truth[row + 1];
      if (!jac) continue;
      double *jx = jac + row * p, *jy = jx + p;
      double axx = t * (1 - v[3] * v[3]) / dz3, axy = t * v[2] * v[3] / dz3;
      double ayy = t * (1 - v[2] * v[2]) / dz3;
      for (size_t j = pb->off[0]; j < pb->off[1]; j++) jx[j] = m[j];
      for (size_t j = pb->off[1]; j < pb->off[2]; j++) jy[j] = m[j];
      for (size_t j = pb->off[2]; j < pb->off[3]; j++) {
        jx[j] = axx * m[j];
        jy[j] = axy * m[j];
      }
      for (size_t j = pb->off[3]; j < pb->off[4]; j++) {
        jx[j] = axy * m[j];
        jy[j] = ayy * m[j];
      }
    }
  }
  return 0;
}

/* RMS landing error (um) of coefficients x on n samples. */
static double landing_rms(const problem *pb, const double *x, double *r) {
  if (residuals(x, r, NULL, (void *)pb)) return INFINITY;
  double s = 0;
  size_t m = pb->nrays * pb->ndist * 2;
  for (size_t i = 0; i < m; i++) s += r[i] * r[i];
  return 1e3 * sqrt(s / (double)(m / 2));
}

/* Fill monomials and true landing points for every `step`-th sample. */
static int setup(problem *pb, const rtf_samples *s, size_t step, const double scale[3],
                 double **mono, double **truth, rtf_error *err) {
  size_t n = (s->n + step - 1) / step, p = pb->off[4];
  *mono = rtf_malloc_array(n * p, sizeof **mono);
  *truth = rtf_malloc_array(n * pb->ndist * 2, sizeof **truth);
  if (!*mono || !*truth) return rtf_error_set(err, RTF_ENOMEM, "refine: out of memory");
  for (size_t i = 0, k = 0; i < s->n; i += step, k++) {
    double u[3] = {s->y[i] / scale[0], s->dx[i] / scale[1], s->dy[i] / scale[2]};
    for (int o = 0; o < 4; o++) monomials(pb->poly[o], u, *mono + k * p + pb->off[o]);
    double dx = s->out[RTF_OUT_DX][i], dy = s->out[RTF_OUT_DY][i], dz = sqrt(1 - dx * dx - dy * dy);
    for (size_t d = 0; d < pb->ndist; d++) {
      (*truth)[(k * pb->ndist + d) * 2] = s->out[RTF_OUT_X][i] + pb->dist[d] * dx / dz;
      (*truth)[(k * pb->ndist + d) * 2 + 1] = s->out[RTF_OUT_Y][i] + pb->dist[d] * dy / dz;
    }
  }
  pb->nrays = n;
  return RTF_OK;
}

int rtf_refine_model(rtf_model *m, size_t wi, const rtf_samples *train, const rtf_samples *held,
                     const rtf_refine_options *opt, rtf_refine_report *rep, rtf_error *err) {
  rtf_refine_report dummy;
  if (!rep) rep = &dummy;
  memset(rep, 0, sizeof *rep);
  rep->heldout_before_um = rep->heldout_after_um = NAN;
  if (!opt || opt->ndistances < 1 || opt->ndistances > 8)
    return rtf_error_set(err, RTF_EINVAL, "refine: give 1 to 8 object distances");
  rtf_model_wl *w = &m->wl[wi];
  if (w->present[RTF_OUT_Z])
    return rtf_error_set(err, RTF_EINVAL, "refine: the model has a curved output surface (outz); "
                         "image-space refinement needs an output plane");
  for (int k = 0; k < 4; k++)
    if (!w->present[outs[k]] || !train->out[outs[k]])
      return rtf_error_set(err, RTF_EINVAL, "refine: output %s missing", rtf_output_name(outs[k]));
  problem pb = {.ndist = opt->ndistances};
  double dist[8];
  for (size_t d = 0; d < pb.ndist; d++) {
    if (!(opt->distances[d] > 0) || !isfinite(opt->distances[d]))
      return rtf_error_set(err, RTF_EINVAL, "refine: distance %g mm must be positive", opt->distances[d]);
    dist[d] = opt->distances[d] - m->planeoffsetoutput;
  }
  pb.dist = dist;
  pb.off[0] = 0;
  for (int k = 0; k < 4; k++) {
    pb.poly[k] = &w->poly[outs[k]];
    pb.off[k + 1] = pb.off[k] + pb.poly[k]->terms.n;
  }
  const size_t p = pb.off[4];
  double scale[3];
  rtf_samples_halfrange(train, scale);
  size_t max_rays = opt->max_rays ? opt->max_rays : 4000;
  size_t step = train->n > max_rays ? (train->n + max_rays - 1) / max_rays : 1;
  double *mono = NULL, *truth = NULL, *hmono = NULL, *htruth = NULL;
  double *x = rtf_malloc_array(2 * p, sizeof *x), *r = NULL, *hr = NULL;
  int st = x ? setup(&pb, train, step, scale, &mono, &truth, err)
             : rtf_error_set(err, RTF_ENOMEM, "refine: out of memory");
  problem hp = pb;
  if (!st && held && held->n) {
    size_t hstep = held->n > max_rays ? (held->n + max_rays - 1) / max_rays : 1;
    st = setup(&hp, held, hstep, scale, &hmono, &htruth, err);
    hp.mono = hmono;
    hp.truth = htruth;
  }
  pb.mono = mono;
  pb.truth = truth;
  size_t nres = pb.nrays * pb.ndist * 2;
  if (!st && !(r = rtf_malloc_array(nres, sizeof *r))) st = rtf_error_set(err, RTF_ENOMEM, "refine: out of memory");
  if (!st && held && held->n && !(hr = rtf_malloc_array(hp.nrays * hp.ndist * 2, sizeof *hr)))
    st = rtf_error_set(err, RTF_ENOMEM, "refine: out of memory");
  if (st) goto done;
  /* Start from the fitted coefficients, in scaled monomials. */
  for (int k = 0; k < 4; k++) {
    const rtf_poly *q = pb.poly[k];
    for (size_t i = 0; i < q->terms.n; i++)
      x[pb.off[k] + i] = q->coeff[i] * pow(scale[0], q->terms.a[i]) * pow(scale[1], q->terms.b[i]) *
                         pow(scale[2], q->terms.c[i]);
  }
  memcpy(x + p, x, p * sizeof *x);
  rep->before_um = landing_rms(&pb, x, r);
  if (hr) rep->heldout_before_um = landing_rms(&hp, x, hr);
  rep->parameters = p;
  rep->residuals = nres;
  rtf_nlls_problem np = {.m = nres, .p = p, .fn = residuals, .ctx = &pb, .has_jacobian = 1};
  rtf_nlls_options no;
  rtf_nlls_options_default(&no);
  no.max_iterations = opt->max_iterations > 0 ? opt->max_iterations : 50;
  rtf_nlls_summary sum;
  st = rtf_nlls_solve(&np, &no, x, &sum, err);
  if (st == RTF_ENOCONV && sum.usable) st = RTF_OK; /* iteration limit: keep the better point */
  rep->iterations = sum.iterations;
  rep->converged = sum.termination == RTF_NLLS_CONVERGED;
  if (st) goto done;
  rep->after_um = landing_rms(&pb, x, r);
  if (hr) rep->heldout_after_um = landing_rms(&hp, x, hr);
  if (!(rep->after_um < rep->before_um)) {
    rep->after_um = rep->before_um; /* no gain: the model stays as fitted */
    rep->heldout_after_um = rep->heldout_before_um;
    goto done;
  }
  /* Back to plain monomials, term for term. */
  for (int k = 0; k < 4 && !st; k++) {
    rtf_poly np2;
    st = rtf_poly_from_scaled(&pb.poly[k]->terms, x + pb.off[k], scale, &np2, err);
    if (!st) st = rtf_model_set_poly(m, wi, outs[k], &np2, err);
    rtf_poly_free(&np2);
  }
done:
  rtf_free(x);
  rtf_free(r);
  rtf_free(hr);
  rtf_free(mono);
  rtf_free(truth);
  rtf_free(hmono);
  rtf_free(htruth);
  return st;
}
