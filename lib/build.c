/* build.c: ray data sets to RTF models. Invariant: nothing here sees a lens;
 * the domain recorded in the model is the box the passing samples span. */
#include "build.h"
#include "alloc.h"
#include "dirparam.h"
#include "recipe.h"
#include "refine.h"

#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

void rtf_build_options_default(rtf_build_options *o) {
  memset(o, 0, sizeof *o);
  o->method = RTF_BUILD_DENSE;
  o->degree = 8;
  o->max_degree = 15;
  o->terms = 60;
  o->parity = 1;
  o->basis = RTF_BASIS_MONOMIAL;
  o->holdout_every = 5;
  o->raypass = &rtf_raypass_ellipse;
  rtf_raypass_options_default(&o->raypass_opt);
  o->raypass_distance = 17;
  o->fit_z = -1;
  o->output_auto = 1;
  o->check_fit = 1;
  o->direction_report = 1;
}

/* The selector of a sparse fit: the options' own, else the enum's. */
static const rtf_select_method *build_selector(const rtf_build_options *o) {
  if (o->selector) return o->selector;
  return o->method == RTF_BUILD_SPARSE_OMP ? &rtf_select_omp : &rtf_select_ols;
}

/* Rotation taking (x, y) to (0, r): new axes (uy, -ux) and (ux, uy). */
static void rot(double ux, double uy, double vx, double vy, double *rx, double *ry) {
  *rx = vx * uy - vy * ux;
  *ry = vx * ux + vy * uy;
}

int rtf_build_samples(const rtf_raydata *rd, int with_z, rtf_samples *s, size_t **hp,
                      rtf_error *err) {
  size_t np = rtf_raydata_count_pass(rd);
  if (hp) *hp = NULL;
  if (np == 0) return rtf_error_set(err, RTF_EINVAL, "data set has no passing ray to fit");
  unsigned mask = RTF_OUTMASK_PLANE | (with_z ? RTF_OUTMASK(RTF_OUT_Z) | RTF_OUTMASK(RTF_OUT_DZ) : 0);
  int st = rtf_samples_alloc(s, np, mask, err);
  if (st) return st;
  size_t *h = NULL;
  if (hp && !(h = rtf_malloc_array(np, sizeof *h))) {
    rtf_samples_free(s);
    return rtf_error_set(err, RTF_ENOMEM, "out of memory");
  }
  size_t j = 0;
  for (size_t i = 0; i < rd->n; i++) {
    if (!rd->pass[i]) continue;
    double x = rd->in.ox[i], y = rd->in.oy[i], r = hypot(x, y), ux = 0, uy = 1;
    if (r > 0) {
      ux = x / r;
      uy = y / r;
    }
    s->y[j] = r;
    rot(ux, uy, rd->in.dx[i], rd->in.dy[i], &s->dx[j], &s->dy[j]);
    rot(ux, uy, rd->out.ox[i], rd->out.oy[i], &s->out[RTF_OUT_X][j], &s->out[RTF_OUT_Y][j]);
    rot(ux, uy, rd->out.dx[i], rd->out.dy[i], &s->out[RTF_OUT_DX][j], &s->out[RTF_OUT_DY][j]);
    if (with_z) {
      s->out[RTF_OUT_Z][j] = rd->out.oz[i];
      s->out[RTF_OUT_DZ][j] = rd->out.dz[i];
    }
    if (h) h[j] = rd->height[i];
    j++;
  }
  if (hp) *hp = h;
  return RTF_OK;
}

/* Ray-pass training samples from a data set: the crossing of each rotated
 * input ray with the ray-pass plane. */
static int raypass_fit(const rtf_raydata *rd, const rtf_build_options *o, const rtf_boundary *bd,
                       rtf_raypass **rp, json_t **auto_json, rtf_error *err) {
  size_t n = rd->n, nh = rd->nheights;
  if (bd) {
    int st = rtf_boundary_check(bd, rd, err);
    if (st) return rtf_error_prefix(err, st, "ray-pass");
  }
  int noinput = !rd->failed_have_input;
  double *buf = rtf_malloc_array(4 * n + nh + 1, sizeof *buf);
  uint8_t *pass = rtf_malloc(n ? n : 1);
  size_t *hi = rtf_malloc_array(n ? n : 1, sizeof *hi);
  if (!buf || !pass || !hi) {
    rtf_free(buf);
    rtf_free(pass);
    rtf_free(hi);
    return rtf_error_set(err, RTF_ENOMEM, "ray-pass: out of memory");
  }
  double *r = buf, *px = buf + n, *py = buf + 2 * n, *heights = buf + 4 * n;
  for (size_t k = 0; k < nh; k++) heights[k] = NAN;
  for (size_t i = 0; i < n; i++) {
    double x = rd->in.ox[i], y = rd->in.oy[i], rr = hypot(x, y), ux = 0, uy = 1;
    if (rr > 0) {
      ux = x / rr;
      uy = y / rr;
    }
    r[i] = rr;
    pass[i] = rd->pass[i];
    hi[i] = rd->height[i];
    if (isnan(heights[hi[i]])) heights[hi[i]] = rr;
    double dx, dy, dz = rd->in.dz[i];
    rot(ux, uy, rd->in.dx[i], rd->in.dy[i], &dx, &dy);
    if (pass[i] || !noinput) {
      double a = o->raypass_distance / dz;
      px[i] = a * dx;
      py[i] = rr + a * dy;
    } else {
      px[i] = py[i] = NAN;
    }
  }
  rtf_raypass_samples s = {.n = n, .r = r, .px = px, .py = py, .pass = pass,
                           .height_index = hi, .nheights = nh, .heights = heights,
                           .plane_distance = o->raypass_distance,
                           .fail_has_no_position = noinput};
  /* Boundary tangents onto this plane: (D tx, r + D ty). */
  double *bbuf = NULL;
  size_t *bhi = NULL;
  double *tbuf = NULL;
  if (bd && bd->ntest) {
    if (!(tbuf = rtf_malloc_array(3 * bd->ntest, sizeof *tbuf))) {
      rtf_free(buf), rtf_free(pass), rtf_free(hi);
      return rtf_error_set(err, RTF_ENOMEM, "ray-pass: out of memory");
    }
    double D = o->raypass_distance;
    for (size_t i = 0; i < bd->ntest; i++) {
      tbuf[i] = bd->test_r[i];
      tbuf[bd->ntest + i] = D * bd->test_tx[i];
      tbuf[2 * bd->ntest + i] = bd->test_r[i] + D * bd->test_ty[i];
    }
    s.ntest = bd->ntest;
    s.test_r = tbuf;
    s.test_px = tbuf + bd->ntest;
    s.test_py = tbuf + 2 * bd->ntest;
    s.test_pass = bd->test_pass;
  }
  if (bd && bd->n) {
    /* A refined boundary has heights of its own (the data set's among
     * them): the samples then carry them as bheights. */
    size_t nbh = bd->nheights;
    bbuf = rtf_malloc_array(2 * bd->n + nbh, sizeof *bbuf);
    bhi = rtf_malloc_array(bd->n, sizeof *bhi);
    if (!bbuf || !bhi) {
      rtf_free(buf), rtf_free(pass), rtf_free(hi), rtf_free(bbuf), rtf_free(bhi), rtf_free(tbuf);
      return rtf_error_set(err, RTF_ENOMEM, "ray-pass: out of memory");
    }
    double D = o->raypass_distance;
    for (size_t k = 0; k < nbh; k++) {
      bbuf[2 * bd->n + k] = bd->heights[k] + D * bd->centre_ty[k];
      for (size_t i = bd->begin[k]; i < bd->begin[k + 1]; i++) {
        bbuf[i] = D * bd->tx[i];
        bbuf[bd->n + i] = bd->heights[k] + D * bd->ty[i];
        bhi[i] = k;
      }
    }
    s.nboundary = bd->n;
    s.bpx = bbuf;
    s.bpy = bbuf + bd->n;
    s.bheight_index = bhi;
    s.bcentre_y = bbuf + 2 * bd->n;
    if (nbh != nh) {
      s.nbheights = nbh;
      s.bheights = bd->heights;
    }
  }
  int st;
  if (o->raypass == &rtf_raypass_auto) {
    /* Every candidate, scored on held-out heights; the choice and the
     * runners-up go into the provenance. */
    rtf_raypass_score sc[RTF_RAYPASS_AUTO_MAX];
    size_t chosen = 0, nm = rtf_raypass_auto_count;
    st = rtf_raypass_fit_auto(rtf_raypass_auto_methods, nm, &s, &o->raypass_opt, rp, sc, &chosen, err);
    if (!st && auto_json) {
      json_t *aj = json_object(), *cj = json_array();
      int bad = !aj || !cj;
      for (size_t q = 0; q < nm && !bad; q++) {
        json_t *e = json_object();
        bad = !e || json_object_set_new(e, "method", json_string(rtf_raypass_method_label(sc[q].method))) ||
              json_object_set_new(e, "heldout_misclassified", isnan(sc[q].misclassified) ? json_null()
                                                                  : json_real(sc[q].misclassified)) ||
              json_object_set_new(e, "held_out", json_integer((json_int_t)sc[q].held_out)) ||
              json_array_append_new(cj, e);
      }
      if (!bad) bad = json_object_set_new(aj, "chosen", json_string(rtf_raypass_method_label(sc[chosen].method))) ||
                      json_object_set_new(aj, "candidates", cj);
      else json_decref(cj);
      if (bad) {
        json_decref(aj);
        rtf_raypass_free(*rp);
        *rp = NULL;
        st = rtf_error_set(err, RTF_ENOMEM, "ray-pass: out of memory");
      } else *auto_json = aj;
    }
  } else
    st = rtf_raypass_fit(o->raypass, &s, &o->raypass_opt, rp, err);
  rtf_free(bbuf);
  rtf_free(bhi);
  rtf_free(tbuf);
  rtf_free(buf);
  rtf_free(pass);
  rtf_free(hi);
  return st;
}

static double elapsed(const struct timespec *t0) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)(t.tv_sec - t0->tv_sec) + 1e-9 * (double)(t.tv_nsec - t0->tv_nsec);
}

static int cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

/* Split samples by field height: every k-th height (from the second) held out. */
static int split(const rtf_samples *s, const size_t *h, size_t every, unsigned mask,
                 rtf_samples *train, rtf_samples *held, rtf_error *err) {
  size_t nh = 0;
  for (size_t i = 0; i < s->n; i++) nh += every && h[i] % every == 1;
  int st = rtf_samples_alloc(train, s->n - nh, mask, err);
  if (st) return st;
  if ((st = rtf_samples_alloc(held, nh ? nh : 1, mask, err))) {
    rtf_samples_free(train);
    return st;
  }
  held->n = nh;
  size_t a = 0, b = 0;
  for (size_t i = 0; i < s->n; i++) {
    rtf_samples *d = (every && h[i] % every == 1) ? held : train;
    size_t j = d == held ? b++ : a++;
    d->y[j] = s->y[i];
    d->dx[j] = s->dx[i];
    d->dy[j] = s->dy[i];
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if (d->out[k]) d->out[k][j] = s->out[k][i];
  }
  return RTF_OK;
}

/* A sparse dictionary of degree D holds y^a dx^b dy^c up to a = D. On m
 * distinct training field heights y takes at most 2 m values once mirrored,
 * and on them y^a for a >= 2 m is a combination of lower powers: such terms
 * only interpolate between the heights, and greedy selection (which skips
 * exactly dependent columns but not nearly dependent ones) would return a
 * model that oscillates between them. Refuse, saying what would do. */
static int check_heights(const rtf_samples *train, int max_degree, rtf_error *err) {
  double *y = rtf_malloc_array(train->n + 1, sizeof(double));
  if (!y) return rtf_error_set(err, RTF_ENOMEM, "fit: out of memory");
  for (size_t i = 0; i < train->n; i++) y[i] = fabs(train->y[i]);
  qsort(y, train->n, sizeof(double), cmp_double);
  size_t distinct = 0;
  int zero = 0;
  for (size_t i = 0; i < train->n; i++) {
    if (i == 0 || y[i] != y[i - 1]) distinct++;
    if (y[i] == 0) zero = 1;
  }
  rtf_free(y);
  size_t values = 2 * distinct - (size_t)zero; /* mirrored: +y and -y */
  if ((size_t)max_degree < values) return RTF_OK;
  return rtf_error_set(err, RTF_EINVAL,
                       "fit: %zu training field heights (%zu values of y once mirrored) cannot "
                       "determine powers of y up to the dictionary degree %d: lower --max-degree "
                       "to %zu or less, or trace more field heights",
                       distinct, values, max_degree, values ? values - 1 : 0);
}

/* The dictionary a sparse selection of `output` draws from. */
static int sparse_dictionary(const rtf_build_options *o, int output, rtf_terms *dict,
                             rtf_error *err) {
  return o->parity ? rtf_terms_parity(o->max_degree, output, dict, err)
                   : rtf_terms_full(o->max_degree, dict, err);
}

/* Output k's terms, training RMS and condition number into the report. */
static void report_output(rtf_build_report *rep, int k, const rtf_fit_report *fr) {
  rep->nterms[k] = fr->nterms[k];
  rep->train_rms[k] = fr->rms[k];
  if (fr->cond[k] > rep->cond_max) rep->cond_max = fr->cond[k];
}

/* Fewest terms of the last output meeting the remaining budget rem (sum of
 * squares): the first j with path[j]^2 <= rem, by bisection on the non-
 * increasing path; len + 1 when none. */
static size_t first_within(const double *path, size_t len, double rem) {
  size_t lo = 0, hi = len;
  while (lo < hi) {
    size_t mid = lo + (hi - lo) / 2;
    if (path[mid] * path[mid] <= rem)
      hi = mid;
    else
      lo = mid + 1;
  }
  return lo + 1;
}

int rtf_build_allocate(size_t g, const double *const *path, const size_t *len, double limit,
                       size_t *k) {
  const double L = limit * limit;
  size_t best = (size_t)-1, kk[3] = {0, 0, 0};
  if (g < 1 || g > 3) return 0;
  for (size_t i = 0; i < g; i++) k[i] = len[i];
  for (size_t i = 0; i < g; i++)
    if (len[i] == 0) return 0;
  /* Enumerate all but the last output's counts; the last one's follows. */
  size_t n0 = g > 1 ? len[0] : 1, n1 = g > 2 ? len[1] : 1;
  for (size_t a = 0; a < n0; a++)
    for (size_t b = 0; b < n1; b++) {
      double used = 0;
      size_t c[3];
      if (g > 1) used += path[0][a] * path[0][a], c[0] = a + 1;
      if (g > 2) used += path[1][b] * path[1][b], c[1] = b + 1;
      if (used > L) continue;
      size_t last = first_within(path[g - 1], len[g - 1], L - used);
      if (last > len[g - 1]) continue;
      c[g - 1] = last;
      size_t total = 0;
      for (size_t i = 0; i < g; i++) total += c[i];
      if (total < best) {
        best = total;
        for (size_t i = 0; i < g; i++) kk[i] = c[i];
      }
    }
  if (best == (size_t)-1) return 0;
  for (size_t i = 0; i < g; i++) k[i] = kk[i];
  return 1;
}

/* The outputs of a joint group (0 position, 1 direction) that the fit has. */
static size_t joint_group(int group, const int *present, int *outs) {
  static const int grp[2][3] = {{RTF_OUT_X, RTF_OUT_Y, RTF_OUT_Z},
                                {RTF_OUT_DX, RTF_OUT_DY, RTF_OUT_DZ}};
  size_t g = 0;
  for (int i = 0; i < 3; i++)
    if (present[grp[group][i]]) outs[g++] = grp[group][i];
  return g;
}

/* One joint group: select each output forward until its own training RMS is
 * a fifth of the group's forward target (prune * tol, or tol), far past any
 * share it could sensibly get; allocate the terms on those paths
 * (rtf_build_allocate); truncate each output to its count and, with
 * pruning, prune it to its share of tol (shares in proportion to the RMS
 * allocated, their squares summing to tol^2). */
static int select_joint(const rtf_select_method *sm, const rtf_samples *mt, const rtf_samples *mh,
                        const rtf_build_options *o, size_t wi, size_t g, const int *outs,
                        double tol, rtf_poly *polys, rtf_build_report *rep, rtf_error *err) {
  rtf_selector *sel[3] = {NULL, NULL, NULL};
  rtf_terms dict[3] = {{0}, {0}, {0}};
  double *path[3] = {NULL, NULL, NULL};
  size_t len[3] = {0, 0, 0}, k[3];
  const double target = (o->prune > 0 ? o->prune : 1) * tol;
  int st = RTF_OK;
  for (size_t i = 0; i < g && !st; i++) {
    const int out = outs[i];
    st = sparse_dictionary(o, out, &dict[i], err);
    if (st) break;
    rtf_select_options so = {.max_terms = o->terms, .tol = 0.2 * target};
    st = rtf_select_init(sm, mt, mh, &dict[i], out, &so, &sel[i], err);
    size_t cap = so.max_terms ? so.max_terms : dict[i].n;
    if (!st && !(path[i] = rtf_malloc_array(cap + 1, sizeof(double))))
      st = rtf_error_set(err, RTF_ENOMEM, "joint selection: out of memory");
    while (!st) {
      rtf_select_info info;
      if ((st = rtf_select_step(sel[i], &info, err))) break;
      if (o->on_step) o->on_step(o->user, wi, out, &info);
      if (info.stop != RTF_SELECT_CONTINUE) break;
      if (len[i] <= cap) path[i][len[i]++] = info.train_rms;
    }
    if (!st && len[i] == 0)
      st = rtf_error_set(err, RTF_EINVAL, "selection chose no term");
    if (st) rtf_error_prefix(err, st, "output %s", rtf_output_name(out));
  }
  if (!st) {
    const double *cp[3] = {path[0], path[1], path[2]};
    rtf_build_allocate(g, cp, len, target, k);
    double ss = 0;
    for (size_t i = 0; i < g; i++) ss += path[i][k[i] - 1] * path[i][k[i] - 1];
    for (size_t i = 0; i < g && !st; i++) {
      const int out = outs[i];
      rtf_fit_report fr;
      st = rtf_select_truncate(sel[i], k[i], err);
      /* Share of tol: the allocated RMS scaled so the squares sum to tol^2
       * (when every path reached 0, an even split). */
      double share = ss > 0 ? path[i][k[i] - 1] * tol / sqrt(ss) : tol / sqrt((double)g);
      if (!st && o->prune > 0) st = rtf_select_prune(sel[i], share, err);
      if (!st) st = rtf_select_done(sel[i], &polys[out], &fr, err);
      if (!st && wi == 0 && rep) report_output(rep, out, &fr);
      if (st) rtf_error_prefix(err, st, "output %s", rtf_output_name(out));
    }
  }
  for (size_t i = 0; i < g; i++) {
    rtf_select_free(sel[i]);
    rtf_terms_free(&dict[i]);
    rtf_free(path[i]);
  }
  return st;
}

/* Out dx, dy of samples replaced by the (u, v) of parametrisation p (dz from
 * the samples when they have it, else the unit length). */
static void samples_dirparam(rtf_samples *s, int p) {
  for (size_t i = 0; i < s->n; i++) {
    double dx = s->out[RTF_OUT_DX][i], dy = s->out[RTF_OUT_DY][i];
    double dz = s->out[RTF_OUT_DZ] ? s->out[RTF_OUT_DZ][i] : sqrt(fmax(0, 1 - dx * dx - dy * dy));
    rtf_dirparam_project(p, dx, dy, dz, &s->out[RTF_OUT_DX][i], &s->out[RTF_OUT_DY][i]);
  }
}

/* With dirp (a parametrisation other than cartesian), only out dx and dy are
 * fitted, as that parametrisation's u and v. */
static int fit_polys(const rtf_raydata *rd, size_t wi, const rtf_build_options *o, int with_z,
                     int dirp, rtf_poly *polys, int *present, rtf_build_report *rep, double box[5],
                     rtf_error *err) {
  rtf_samples raw, m, train = {0}, held = {0}, mt = {0}, mh = {0};
  size_t *h = NULL;
  int st = rtf_build_samples(rd, with_z, &raw, &h, err);
  if (st) return st;
  unsigned mask = RTF_OUTMASK_PLANE | (with_z ? RTF_OUTMASK(RTF_OUT_Z) | RTF_OUTMASK(RTF_OUT_DZ) : 0);
  if (dirp) {
    samples_dirparam(&raw, dirp);
    mask = RTF_OUTMASK(RTF_OUT_DX) | RTF_OUTMASK(RTF_OUT_DY);
  }
  box[0] = 0;
  box[1] = box[3] = INFINITY;
  box[2] = box[4] = -INFINITY;
  for (size_t i = 0; i < raw.n; i++) {
    box[0] = fmax(box[0], raw.y[i]);
    box[1] = fmin(box[1], raw.dx[i]);
    box[2] = fmax(box[2], raw.dx[i]);
    box[3] = fmin(box[3], raw.dy[i]);
    box[4] = fmax(box[4], raw.dy[i]);
  }
  /* Rays at one field height only leave every power of y undetermined; the
   * solver would report a zero column, which does not say why. */
  double ymin = INFINITY;
  for (size_t i = 0; i < raw.n; i++) ymin = fmin(ymin, raw.y[i]);
  if (raw.n && ymin == box[0]) {
    rtf_samples_free(&raw);
    rtf_free(h);
    return rtf_error_set(err, RTF_EINVAL,
                         "fit: every passing ray is at field height %g mm; a fit needs passing rays "
                         "at two field heights or more",
                         ymin);
  }
  memset(present, 0, RTF_OUT_COUNT * sizeof *present);
  for (int k = 0; k < RTF_OUT_COUNT; k++) present[k] = (mask >> k) & 1;
  rtf_fit_options fo = {.basis = o->basis};
  rtf_fit_report fr;
  if (o->method == RTF_BUILD_DENSE) {
    if (!(st = rtf_samples_mirror(&raw, &m, err))) {
      st = rtf_fit_dense_degree(&m, o->degree, o->parity, mask, &fo, polys, &fr, err);
      rtf_samples_free(&m);
    }
    if (!st && wi == 0 && rep)
      for (int k = 0; k < RTF_OUT_COUNT; k++) report_output(rep, k, &fr);
  } else {
    const rtf_select_method *sm = build_selector(o);
    st = split(&raw, h, o->holdout_every, mask, &train, &held, err);
    if (!st) st = check_heights(&train, o->max_degree, err);
    if (!st) st = rtf_samples_mirror(&train, &mt, err);
    if (!st && held.n) st = rtf_samples_mirror(&held, &mh, err);
    int done[RTF_OUT_COUNT] = {0};
    for (int grp = 0; grp < 2 && o->joint && !st; grp++) {
      int outs[3];
      size_t g = joint_group(grp, present, outs);
      const double tol = g ? o->tol_out[outs[0]] : 0;
      if (!(tol > 0)) continue;
      st = select_joint(sm, &mt, held.n ? &mh : NULL, o, wi, g, outs, tol, polys, rep, err);
      for (size_t i = 0; i < g; i++) done[outs[i]] = 1;
    }
    for (int k = 0; k < RTF_OUT_COUNT && !st; k++) {
      if (!present[k] || done[k]) continue;
      rtf_terms dict = {0};
      st = sparse_dictionary(o, k, &dict, err);
      if (st) break;
      const double tol_k = o->tol_out[k] > 0 ? o->tol_out[k] : o->tol;
      const int prune = o->prune > 0 && tol_k > 0;
      rtf_select_options so = {.max_terms = o->terms, .tol = prune ? o->prune * tol_k : tol_k};
      rtf_selector *sel = NULL;
      st = rtf_select_init(sm, &mt, held.n ? &mh : NULL, &dict, k, &so, &sel, err);
      while (!st) {
        rtf_select_info info;
        if ((st = rtf_select_step(sel, &info, err))) break;
        if (o->on_step) o->on_step(o->user, wi, k, &info);
        if (info.stop != RTF_SELECT_CONTINUE) break;
      }
      if (!st && prune) st = rtf_select_prune(sel, tol_k, err);
      if (!st) st = rtf_select_done(sel, &polys[k], &fr, err);
      if (!st && wi == 0 && rep) report_output(rep, k, &fr);
      if (st) rtf_error_prefix(err, st, "output %s", rtf_output_name(k));
      rtf_select_free(sel);
      rtf_terms_free(&dict);
    }
    rtf_samples_free(&train);
    rtf_samples_free(&held);
    rtf_samples_free(&mt);
    rtf_samples_free(&mh);
  }
  if (rep) rep->rays_used += raw.n;
  rtf_samples_free(&raw);
  rtf_free(h);
  return st;
}

/* Image-space refinement of wavelength wi on the data set's rays; held-out
 * field heights (every holdout_every-th, or every 5th) judge it. */
static int refine(rtf_model *m, size_t wi, const rtf_raydata *rd, const rtf_build_options *o,
                  rtf_build_report *rep, rtf_error *err) {
  rtf_samples all, train = {0}, held = {0};
  size_t *h;
  int st = rtf_build_samples(rd, 0, &all, &h, err);
  if (st) return st;
  st = split(&all, h, o->holdout_every ? o->holdout_every : 5, RTF_OUTMASK_PLANE, &train, &held, err);
  rtf_refine_report rr;
  rtf_refine_options ro = {.distances = o->refine_distances, .ndistances = o->nrefine};
  if (!st) st = rtf_refine_model(m, wi, &train, held.n ? &held : NULL, &ro, &rr, err);
  if (!st && wi == 0 && rep) {
    rep->refine_before_um = rr.before_um;
    rep->refine_after_um = rr.after_um;
    rep->refine_heldout_before_um = rr.heldout_before_um;
    rep->refine_heldout_after_um = rr.heldout_after_um;
  }
  rtf_samples_free(&all);
  rtf_samples_free(&train);
  rtf_samples_free(&held);
  rtf_free(h);
  return st;
}

/* Where the data set's rays end, for judging the model against a lens later. */
static json_t *output_json(const rtf_raydata *d) {
  static const char *okind[] = {"plane", "sphere", "front"};
  json_t *out = json_object();
  int bad = !out || json_object_set_new(out, "kind", json_string(okind[d->output]));
  if (!bad && d->output == RTF_RAYDATA_SPHERE)
    bad = json_object_set_new(out, "radius_mm", json_real(d->sphere_radius_mm)) ||
          json_object_set_new(out, "centre_mm", json_real(d->sphere_centre_mm));
  if (bad) {
    json_decref(out); /* NULL when out of memory: the caller's jset sees it */
    return NULL;
  }
  return out;
}

/* How the model was made, in the two spellings a model file carries: the
 * "method" word older readers know ("dense", "sparse-ols") and the whole
 * recipe in its text form (recipe.h), with the data set's output surface. */
static void provenance_recipe(int *bad, json_t *fj, const rtf_build_options *o, const rtf_raydata *d,
                              size_t budget) {
  rtf_recipe r;
  rtf_recipe_from_build_options(o, &r);
  if (r.sparse && budget) r.terms = budget;
  r.output = d->output;
  r.sphere_radius_mm = d->sphere_radius_mm;
  r.sphere_centre_mm = d->sphere_centre_mm;
  char method[64], text[1024];
  snprintf(method, sizeof method, "%s%s", r.sparse ? "sparse-" : "", rtf_recipe_method(&r));
  rtf_recipe_format(&r, text, sizeof text);
  if (json_object_set_new(fj, "method", json_string(method)) ||
      json_object_set_new(fj, "recipe", json_string(text)))
    *bad = 1;
}

static json_t *jnum_array(const double *v, size_t n) {
  json_t *a = json_array();
  for (size_t i = 0; i < n; i++)
    if (json_array_append_new(a, json_real(v[i]))) {
      json_decref(a); /* NULL when out of memory, never a short array */
      return NULL;
    }
  return a;
}

/* json_object_set_new that remembers a failure (out of memory): jansson
 * frees `v` either way, and a NULL object or value fails too, so one flag
 * checked at the end covers a whole tree built without checks. */
static void jset(int *bad, json_t *o, const char *k, json_t *v) {
  if (json_object_set_new(o, k, v)) *bad = 1;
}

static int build_model_on(const rtf_raydata *const *sets, size_t nsets, const rtf_build_options *opt,
                          rtf_model **mp, rtf_build_report *rep, rtf_error *err) {
  *mp = NULL;
  rtf_build_options def;
  if (!opt) {
    rtf_build_options_default(&def);
    opt = &def;
  }
  if (rep) memset(rep, 0, sizeof *rep);
  if (nsets == 0) return rtf_error_set(err, RTF_EINVAL, "fit: no data set");
  const rtf_raydata *d0 = sets[0];
  for (size_t i = 0; i < nsets; i++) {
    const rtf_raydata *d = sets[i];
    if (isnan(d->thickness_mm))
      return rtf_error_set(err, RTF_EINVAL, "fit: data set %zu: lens thickness unknown (give --thickness MM)", i);
    if (isnan(d->planeoffsetinput_mm))
      return rtf_error_set(err, RTF_EINVAL, "fit: data set %zu: input plane offset unknown (give --input-offset MM)", i);
    if (isnan(d->planeoffsetoutput_mm))
      return rtf_error_set(err, RTF_EINVAL, "fit: data set %zu: output plane offset unknown (give --output-offset MM)", i);
    if (isnan(d->wavelength_nm))
      return rtf_error_set(err, RTF_EINVAL, "fit: data set %zu: wavelength unknown (give --wavelength NM)", i);
    if (d->thickness_mm != d0->thickness_mm || d->planeoffsetinput_mm != d0->planeoffsetinput_mm ||
        d->planeoffsetoutput_mm != d0->planeoffsetoutput_mm)
      return rtf_error_set(err, RTF_EINVAL, "fit: data set %zu: thickness or plane offsets differ from data set 0", i);
    for (size_t j = 0; j < i; j++)
      if (sets[j]->wavelength_nm == d->wavelength_nm)
        return rtf_error_set(err, RTF_EINVAL, "fit: data sets %zu and %zu have the same wavelength %g nm", j, i, d->wavelength_nm);
  }
  if (opt->method == RTF_BUILD_DENSE && (opt->degree < 1 || opt->degree > RTF_POLY_MAX_DEGREE))
    return rtf_error_set(err, RTF_EINVAL, "fit: dense degree %d outside 1..%d", opt->degree, RTF_POLY_MAX_DEGREE);
  if (opt->method != RTF_BUILD_DENSE && (opt->max_degree < 1 || opt->max_degree > RTF_POLY_MAX_DEGREE))
    return rtf_error_set(err, RTF_EINVAL, "fit: dictionary degree %d outside 1..%d", opt->max_degree, RTF_POLY_MAX_DEGREE);
  if (opt->method != RTF_BUILD_DENSE && opt->terms < 1)
    return rtf_error_set(err, RTF_EINVAL, "fit: a sparse fit needs a budget of at least 1 term");
  if (!(opt->raypass_distance > 0) || !isfinite(opt->raypass_distance))
    return rtf_error_set(err, RTF_EINVAL, "fit: ray-pass plane distance %g mm must be positive", opt->raypass_distance);
  if (!rtf_dirparam_name(opt->dirparam))
    return rtf_error_set(err, RTF_EINVAL, "fit: direction parametrisation %d unknown", opt->dirparam);
  if (opt->dirparam && opt->nrefine)
    return rtf_error_set(err, RTF_EINVAL, "fit: refinement polishes the polynomials pbrt-v4 reads; "
                         "it does not combine with the %s direction", rtf_dirparam_name(opt->dirparam));
  int with_z = opt->fit_z >= 0 ? opt->fit_z : d0->output != RTF_RAYDATA_PLANE;
  /* The parametrised direction: the same fit of (u, v), its tolerances
   * scaled from angle to u, v (stereographic: u ~ angle / 2 near the axis),
   * without logging its steps as those of dx, dy. */
  rtf_build_options dopt = *opt;
  dopt.on_step = NULL;
  dopt.nrefine = 0;
  if (opt->dirparam == RTF_DIRPARAM_STEREO)
    for (int k = RTF_OUT_DX; k <= RTF_OUT_DY; k++) dopt.tol_out[k] *= 0.5;
  if (opt->dirparam == RTF_DIRPARAM_STEREO) dopt.tol *= 0.5;
  rtf_poly *dpolys = NULL;
  if (opt->dirparam && !(dpolys = rtf_calloc(2 * nsets, sizeof *dpolys)))
    return rtf_error_set(err, RTF_ENOMEM, "fit: out of memory");
  struct timespec t0;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  rtf_model *m;
  json_t *auto_json = NULL; /* the automatic ray-pass choice, for the provenance */
  int st = rtf_model_new(d0->name ? d0->name : "raytransfer", d0->thickness_mm,
                         d0->planeoffsetinput_mm, d0->planeoffsetoutput_mm, with_z, &m, err);
  if (st) {
    rtf_free(dpolys);
    return st;
  }
  double box[5] = {0}, dom[5] = {0, INFINITY, -INFINITY, INFINITY, -INFINITY};
  for (size_t i = 0; i < nsets && !st; i++) {
    rtf_poly polys[RTF_OUT_COUNT];
    memset(polys, 0, sizeof polys);
    int present[RTF_OUT_COUNT];
    rtf_raypass *rp = NULL;
    st = fit_polys(sets[i], i, opt, with_z, 0, polys, present, rep, box, err);
    if (!st && dpolys) {
      int dpres[RTF_OUT_COUNT];
      rtf_poly dp[RTF_OUT_COUNT];
      memset(dp, 0, sizeof dp);
      st = fit_polys(sets[i], i, &dopt, with_z, opt->dirparam, dp, dpres, NULL, box, err);
      dpolys[2 * i] = dp[RTF_OUT_DX];
      dpolys[2 * i + 1] = dp[RTF_OUT_DY];
      if (st) rtf_error_prefix(err, st, "fit of the %s direction", rtf_dirparam_name(opt->dirparam));
    }
    if (!st && opt->raypass) st = raypass_fit(sets[i], opt, i == 0 ? opt->boundary : NULL, &rp, i == 0 ? &auto_json : NULL, err);
    if (!st) st = rtf_model_add_wavelength(m, sets[i]->wavelength_nm, present, polys, rp, err);
    else rtf_raypass_free(rp);
    if (!st && opt->nrefine) st = refine(m, i, sets[i], opt, rep, err);
    for (int k = 0; k < RTF_OUT_COUNT; k++) rtf_poly_free(&polys[k]);
    if (!st) {
      dom[0] = fmax(dom[0], box[0]);
      dom[1] = fmin(dom[1], box[1]);
      dom[2] = fmax(dom[2], box[2]);
      dom[3] = fmin(dom[3], box[3]);
      dom[4] = fmax(dom[4], box[4]);
    }
  }
  rtf_dirmodel *dm = NULL;
  if (!st && dpolys) st = rtf_dirmodel_new(opt->dirparam, nsets, dpolys, &dm, err);
  if (dpolys)
    for (size_t i = 0; i < 2 * nsets; i++) rtf_poly_free(&dpolys[i]);
  rtf_free(dpolys);
  if (st) {
    json_decref(auto_json);
    rtf_model_free(m);
    return st;
  }
  m->dir = dm; /* the model's from now on: freed with it */
  m->domain.max_height = dom[0];
  m->domain.dx[0] = dom[1];
  m->domain.dx[1] = dom[2];
  m->domain.dy[0] = dom[3];
  m->domain.dy[1] = dom[4];
  double secs = elapsed(&t0);
  /* Provenance under the extension key (DESIGN.md §4: new keys only). */
  int bad = 0;
  json_t *ext = json_object(), *dj = json_object(), *fj = json_object();
  provenance_recipe(&bad, fj, opt, d0, 0);
  if (opt->method == RTF_BUILD_DENSE) jset(&bad, fj, "degree", json_integer(opt->degree));
  else {
    jset(&bad, fj, "dictionary_degree", json_integer(opt->max_degree));
    jset(&bad, fj, "term_budget", json_integer((json_int_t)opt->terms));
    jset(&bad, fj, "holdout_every", json_integer((json_int_t)opt->holdout_every));
  }
  jset(&bad, fj, "parity", json_boolean(opt->parity));
  jset(&bad, fj, "basis", json_string(opt->basis == RTF_BASIS_LEGENDRE ? "legendre" : "monomial"));
  jset(&bad, fj, "raypass", json_string(opt->raypass ? rtf_raypass_method_name(m->wl[0].raypass) : "none"));
  if (opt->raypass) {
    /* What the ray-pass function was fitted to: the boundary bisected through
     * the lens, one estimated from neighbouring samples, or the samples. */
    const char *src = opt->boundary ? (opt->boundary->traced ? "traced" : "estimated")
                      : rtf_raypass_method_of(m->wl[0].raypass) == &rtf_raypass_radial ? "estimated" : "samples";
    jset(&bad, fj, "raypass_boundary", json_string(src));
    if (opt->boundary && opt->boundary->traced) jset(&bad, fj, "raypass_boundary_tolerance", json_real(opt->boundary->tolerance));
    if (auto_json) {
      jset(&bad, fj, "raypass_auto", auto_json);
      auto_json = NULL;
    }
  }
  jset(&bad, fj, "rays", json_integer(rep ? (json_int_t)rep->rays_used : 0));
  jset(&bad, fj, "seconds", json_real(secs));
  if (rep) {
    json_t *tr = json_object(), *nt = json_object();
    for (int k = 0; k < RTF_OUT_COUNT; k++) {
      if (!m->wl[0].present[k]) continue;
      jset(&bad, tr, rtf_output_name(k), json_real(rep->train_rms[k]));
      jset(&bad, nt, rtf_output_name(k), json_integer((json_int_t)rep->nterms[k]));
    }
    jset(&bad, fj, "terms", nt);
    jset(&bad, fj, "train_rms", tr);
    jset(&bad, fj, "cond_max", json_real(rep->cond_max));
    if (opt->nrefine) {
      json_t *rj = json_object();
      jset(&bad, rj, "distances_mm", jnum_array(opt->refine_distances, opt->nrefine));
      jset(&bad, rj, "landing_rms_um_before", json_real(rep->refine_before_um));
      jset(&bad, rj, "landing_rms_um_after", json_real(rep->refine_after_um));
      jset(&bad, rj, "heldout_landing_rms_um_before", json_real(rep->refine_heldout_before_um));
      jset(&bad, rj, "heldout_landing_rms_um_after", json_real(rep->refine_heldout_after_um));
      jset(&bad, fj, "refine", rj);
    }
  }
  jset(&bad, dj, "max_height_mm", json_real(dom[0]));
  jset(&bad, dj, "dx", jnum_array(dom + 1, 2));
  jset(&bad, dj, "dy", jnum_array(dom + 3, 2));
  jset(&bad, ext, "version", json_integer(1));
  jset(&bad, ext, "fit", fj);
  jset(&bad, ext, "domain", dj);
  jset(&bad, ext, "output_surface", output_json(d0));
  if (dm) {
    double *wl = rtf_malloc_array(nsets, sizeof *wl);
    json_t *dj2 = NULL;
    if (wl) {
      for (size_t i = 0; i < nsets; i++) wl[i] = m->wl[i].wavelength_nm;
      dj2 = rtf_dirmodel_to_json(dm, wl);
    }
    rtf_free(wl);
    jset(&bad, ext, "direction", dj2);
  }
  if (bad) {
    json_decref(ext);
    json_decref(auto_json);
    rtf_model_free(m);
    return rtf_error_set(err, RTF_ENOMEM, "fit: out of memory recording how the model was made");
  }
  m->extension = ext;
  if (rep) rep->seconds = secs;
  *mp = m;
  return RTF_OK;
}

/* RMS distance of the passing rays' output points from the axis: the spread
 * of out x, y about their mean once the rays are mirrored (mean 0). */
static double position_spread(const rtf_raydata *rd) {
  double s = 0;
  size_t n = 0;
  for (size_t i = 0; i < rd->n; i++)
    if (rd->pass[i]) {
      s += rd->out.ox[i] * rd->out.ox[i] + rd->out.oy[i] * rd->out.oy[i];
      n++;
    }
  return n ? sqrt(s / (double)n) : 0;
}

static double angle_between(const double a[3], const double b[3]) {
  double cx = a[1] * b[2] - a[2] * b[1], cy = a[2] * b[0] - a[0] * b[2], cz = a[0] * b[1] - a[1] * b[0];
  return atan2(sqrt(cx * cx + cy * cy + cz * cz), a[0] * b[0] + a[1] * b[1] + a[2] * b[2]);
}

/* Training-ray direction errors of wavelength 0 (mrad): of the direction
 * raytransfer evaluates (m->dir when set) and of pbrt-v4's reading of the
 * file's polynomials. */
static int direction_errors(const rtf_raydata *rd, const rtf_model *m, rtf_build_report *rep,
                            rtf_error *err) {
  rtf_samples s;
  int st = rtf_build_samples(rd, 1, &s, NULL, err);
  if (st) return st;
  const rtf_model_wl *w = &m->wl[0];
  double sd = 0, sp = 0, md = 0, mp = 0;
  for (size_t i = 0; i < s.n; i++) {
    double v[RTF_OUT_COUNT], t[3] = {s.out[RTF_OUT_DX][i], s.out[RTF_OUT_DY][i], s.out[RTF_OUT_DZ][i]};
    rtf_polyeval_one(w->ev, s.y[i], s.dx[i], s.dy[i], v);
    double dx = v[w->slot[RTF_OUT_DX]], dy = v[w->slot[RTF_OUT_DY]];
    double q = sqrt(fabs(1 - dx * dx - dy * dy));
    double p[3] = {dx, dy, m->use_dz_polynomial && v[w->slot[RTF_OUT_DZ]] < 0 ? -q : q}, d[3];
    double ep = angle_between(p, t), ed = ep;
    if (m->dir) ed = rtf_dirmodel_eval(m->dir, 0, s.y[i], s.dx[i], s.dy[i], d) ? angle_between(d, t) : M_PI;
    sd += ed * ed;
    sp += ep * ep;
    md = fmax(md, ed);
    mp = fmax(mp, ep);
  }
  double n = s.n ? (double)s.n : 1;
  rep->dir_mrad_rms = 1e3 * sqrt(sd / n);
  rep->dir_mrad_max = 1e3 * md;
  rep->pbrt_mrad_rms = 1e3 * sqrt(sp / n);
  rep->pbrt_mrad_max = 1e3 * mp;
  rtf_samples_free(&s);
  return RTF_OK;
}

static json_t *rms_max(double rms, double max) {
  json_t *o = json_object();
  if (o && (json_object_set_new(o, "rms", json_real(rms)) || json_object_set_new(o, "max", json_real(max)))) {
    json_decref(o);
    return NULL;
  }
  return o;
}

/* The output-surface choice and the sanity check of the training error
 * around the fit itself (build_model_on). */
int rtf_build_model(const rtf_raydata *const *sets, size_t nsets, const rtf_build_options *opt,
                    rtf_model **mp, rtf_build_report *rep, rtf_error *err) {
  *mp = NULL;
  rtf_build_options def;
  if (!opt) {
    rtf_build_options_default(&def);
    opt = &def;
  }
  if (nsets == 0 || !sets[0]) return rtf_error_set(err, RTF_EINVAL, "fit: no data set");
  rtf_outsurf_choice sc;
  int st = RTF_OK;
  if (rtf_outsurf_for_data(sets[0], &sc, NULL)) {
    /* No passing ray: nothing to choose; the fit below says what is wrong. */
    memset(&sc, 0, sizeof sc);
    sc.kind = sets[0]->output;
    sc.pupil_mm = sc.sphere_radius_mm = sc.sphere_centre_mm = NAN;
  }
  rtf_raydata **moved = NULL;
  const rtf_raydata *const *use = sets;
  if (opt->output_auto && sc.changed) {
    if (!(moved = rtf_calloc(nsets, sizeof *moved)))
      return rtf_error_set(err, RTF_ENOMEM, "fit: out of memory");
    for (size_t i = 0; i < nsets && !st; i++) {
      st = rtf_outsurf_apply(sets[i], &sc, &moved[i], err);
      if (st) rtf_error_prefix(err, st, "fit: data set %zu", i);
    }
    use = (const rtf_raydata *const *)moved;
  } else if (sc.changed) {
    /* Kept where it is: say so, and what would have been chosen. */
    sc.changed = 0;
    sc.kind = sets[0]->output;
    snprintf(sc.reason, sizeof sc.reason, "%s (the data's own, kept as asked; widest ray %.1f deg "
             "from the axis)", rtf_outsurf_name(sc.kind), sc.max_angle_deg);
  }
  rtf_build_report local;
  if (!rep) rep = &local;
  if (!st) st = build_model_on(use, nsets, opt, mp, rep, err);
  if (!st && !opt->direction_report && !opt->dirparam)
    rep->dir_mrad_rms = rep->dir_mrad_max = rep->pbrt_mrad_rms = rep->pbrt_mrad_max = NAN;
  else if (!st && !(st = direction_errors(use[0], *mp, rep, err))) {
    json_t *dj = (*mp)->extension ? json_object_get((*mp)->extension, "direction") : NULL;
    if (dj) {
      json_t *pe = json_object();
      int bad = !pe || json_object_set_new(dj, "train_direction_mrad", rms_max(rep->dir_mrad_rms, rep->dir_mrad_max)) ||
                json_object_set_new(pe, "train_direction_mrad", rms_max(rep->pbrt_mrad_rms, rep->pbrt_mrad_max)) ||
                json_object_set_new(pe, "what", json_string("the file's outdx, outdy (outdz): the direction "
                                                            "fitted directly, as pbrt-v4 reads it")) ||
                json_object_set(dj, "pbrt_export", pe);
      json_decref(pe);
      if (bad) st = rtf_error_set(err, RTF_ENOMEM, "fit: out of memory");
    }
  }
  if (st && *mp) {
    rtf_model_free(*mp);
    *mp = NULL;
  }
  if (!st) {
    rep->surface = sc;
    json_t *os = (*mp)->extension ? json_object_get((*mp)->extension, "output_surface") : NULL;
    if (os && json_object_set_new(os, "chosen", json_string(sc.reason))) {
      rtf_model_free(*mp);
      *mp = NULL;
      st = rtf_error_set(err, RTF_ENOMEM, "fit: out of memory");
    }
  }
  if (!st) {
    double spread = position_spread(use[0]);
    double e = hypot(rep->train_rms[RTF_OUT_X], rep->train_rms[RTF_OUT_Y]);
    rep->position_ratio = spread > 0 ? e / spread : 0;
    double field = 0;
    for (size_t i = 0; i < use[0]->n; i++)
      if (use[0]->pass[i]) field = fmax(field, hypot(use[0]->in.ox[i], use[0]->in.oy[i]));
    rep->field_ratio = field > 0 ? e / field : 0;
    if (opt->check_fit && (rep->position_ratio > RTF_BUILD_ABSURD || rep->field_ratio > RTF_BUILD_ABSURD_FIELD)) {
      const char *way = sc.max_angle_deg > RTF_OUTSURF_WIDE_DEG && use[0]->output == RTF_RAYDATA_PLANE
                            ? "rays this wide need another output surface: fit with the automatic one "
                              "(drop --output-surface data) or trace the lens with --output-surface front"
                        : sc.max_angle_deg > RTF_OUTSURF_WIDE_DEG
                            ? "raise the degree or the term budget, or trace the lens with --output-surface front"
                            : "raise the degree or the term budget";
      st = rtf_error_set(err, RTF_ENOCONV,
                         "fit: training error of out x, y %.4g mm RMS is %.0f%% of the spread of the landing "
                         "positions (%.4g mm) and %.0f%% of the largest field height (%.4g mm): this is no "
                         "model of the lens (rays on a %s, up to %.1f deg from the axis); %s; --no-check "
                         "keeps it anyway",
                         e, 100 * rep->position_ratio, spread, 100 * rep->field_ratio, field,
                         rtf_outsurf_name(use[0]->output),
                         sc.max_angle_deg, way);
      rtf_model_free(*mp);
      *mp = NULL;
    }
  }
  if (moved)
    for (size_t i = 0; i < nsets; i++) rtf_raydata_free(moved[i]);
  rtf_free(moved);
  return st;
}

/* A copy of a ray-pass function, through its JSON form (exact: 17 digits). */
static int raypass_copy(const rtf_raypass *rp, rtf_raypass **out, rtf_error *err) {
  json_t *j;
  *out = NULL;
  if (!rp) return RTF_OK;
  int st = rtf_raypass_to_json(rp, &j, err);
  if (st) return st;
  st = rtf_raypass_from_json(j, out, err);
  json_decref(j);
  return st;
}

int rtf_build_sparse_path(const rtf_raydata *rd, const rtf_build_options *opt,
                          const size_t *budgets, size_t nb, rtf_build_path_fn fn, void *user,
                          rtf_error *err) {
  if (!opt || opt->method == RTF_BUILD_DENSE)
    return rtf_error_set(err, RTF_EINVAL, "sparse path: the method must be ols or omp");
  if (nb == 0) return rtf_error_set(err, RTF_EINVAL, "sparse path: no budget");
  for (size_t i = 0; i < nb; i++)
    if (budgets[i] < 1 || (i && budgets[i] <= budgets[i - 1]))
      return rtf_error_set(err, RTF_EINVAL, "sparse path: budgets must increase from 1");
  if (isnan(rd->thickness_mm) || isnan(rd->planeoffsetinput_mm) || isnan(rd->planeoffsetoutput_mm) ||
      isnan(rd->wavelength_nm))
    return rtf_error_set(err, RTF_EINVAL, "sparse path: the data set lacks thickness, plane offsets or wavelength");
  struct timespec t0;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  const int with_z = opt->fit_z >= 0 ? opt->fit_z : rd->output != RTF_RAYDATA_PLANE;
  const rtf_select_method *sm = build_selector(opt);
  rtf_samples raw, m = {0};
  int st = rtf_build_samples(rd, with_z, &raw, NULL, err);
  if (st) return st;
  double dom[5] = {0, INFINITY, -INFINITY, INFINITY, -INFINITY};
  for (size_t i = 0; i < raw.n; i++) {
    dom[0] = fmax(dom[0], raw.y[i]);
    dom[1] = fmin(dom[1], raw.dx[i]);
    dom[2] = fmax(dom[2], raw.dx[i]);
    dom[3] = fmin(dom[3], raw.dy[i]);
    dom[4] = fmax(dom[4], raw.dy[i]);
  }
  st = rtf_samples_mirror(&raw, &m, err);
  size_t nrows = raw.n;
  rtf_samples_free(&raw);
  if (st) return st;
  int present[RTF_OUT_COUNT] = {0};
  rtf_terms dict[RTF_OUT_COUNT];
  rtf_selector *sel[RTF_OUT_COUNT] = {0};
  memset(dict, 0, sizeof dict);
  rtf_raypass *rp = NULL;
  size_t *idx = NULL;
  double *cf = NULL;
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    present[k] = k == RTF_OUT_X || k == RTF_OUT_Y || k == RTF_OUT_DX || k == RTF_OUT_DY ||
                 (with_z && (k == RTF_OUT_Z || k == RTF_OUT_DZ));
  rtf_select_options so = {.max_terms = budgets[nb - 1], .tol = 0};
  for (int k = 0; k < RTF_OUT_COUNT && !st; k++) {
    if (!present[k]) continue;
    st = opt->parity ? rtf_terms_parity(opt->max_degree, k, &dict[k], err)
                     : rtf_terms_full(opt->max_degree, &dict[k], err);
    if (!st) st = rtf_select_init(sm, &m, NULL, &dict[k], k, &so, &sel[k], err);
  }
  if (!st && opt->raypass) st = raypass_fit(rd, opt, opt->boundary, &rp, NULL, err);
  if (!st && (!(idx = rtf_malloc_array(budgets[nb - 1], sizeof *idx)) ||
              !(cf = rtf_malloc_array(budgets[nb - 1], sizeof *cf))))
    st = rtf_error_set(err, RTF_ENOMEM, "sparse path: out of memory");
  int alive[RTF_OUT_COUNT];
  for (int k = 0; k < RTF_OUT_COUNT; k++) alive[k] = present[k];
  size_t next = 0;
  for (size_t step = 1; !st && next < nb; step++) {
    for (int k = 0; k < RTF_OUT_COUNT && !st; k++) {
      if (!alive[k]) continue;
      rtf_select_info info;
      st = rtf_select_step(sel[k], &info, err);
      if (!st && opt->on_step) opt->on_step(opt->user, 0, k, &info);
      if (!st && info.stop != RTF_SELECT_CONTINUE) alive[k] = 0;
    }
    if (st || step != budgets[next]) {
      int any = 0;
      for (int k = 0; k < RTF_OUT_COUNT; k++) any |= alive[k];
      if (any || st) continue;
    }
    /* A budget is reached (or every dictionary ran out): make the model. */
    rtf_poly polys[RTF_OUT_COUNT];
    memset(polys, 0, sizeof polys);
    rtf_build_report rep = {.rays_used = nrows};
    for (int k = 0; k < RTF_OUT_COUNT && !st; k++) {
      if (!present[k]) continue;
      size_t n = rtf_select_nterms(sel[k]);
      double scale[3];
      rtf_select_scale(sel[k], scale);
      rtf_select_current(sel[k], idx, cf);
      int *a = rtf_malloc_array(3 * (n ? n : 1), sizeof *a);
      if (!a) {
        st = rtf_error_set(err, RTF_ENOMEM, "sparse path: out of memory");
        break;
      }
      for (size_t i = 0; i < n; i++) {
        a[i] = dict[k].a[idx[i]];
        a[n + i] = dict[k].b[idx[i]];
        a[2 * n + i] = dict[k].c[idx[i]];
      }
      rtf_terms t = {0};
      st = rtf_terms_list(n, a, a + n, a + 2 * n, &t, err);
      if (!st) st = rtf_poly_from_scaled(&t, cf, scale, &polys[k], err);
      rtf_terms_free(&t);
      rtf_free(a);
      rep.nterms[k] = n;
    }
    rtf_model *mod = NULL;
    rtf_raypass *rpc = NULL;
    if (!st) st = raypass_copy(rp, &rpc, err);
    if (!st) st = rtf_model_new(rd->name ? rd->name : "raytransfer", rd->thickness_mm,
                                rd->planeoffsetinput_mm, rd->planeoffsetoutput_mm, with_z, &mod, err);
    if (!st) st = rtf_model_add_wavelength(mod, rd->wavelength_nm, present, polys, rpc, err);
    else rtf_raypass_free(rpc);
    for (int k = 0; k < RTF_OUT_COUNT; k++) rtf_poly_free(&polys[k]);
    if (!st) {
      mod->domain.max_height = dom[0];
      mod->domain.dx[0] = dom[1];
      mod->domain.dx[1] = dom[2];
      mod->domain.dy[0] = dom[3];
      mod->domain.dy[1] = dom[4];
      json_t *ext = json_object(), *fj = json_object(), *dj = json_object();
      int bad = 0;
      provenance_recipe(&bad, fj, opt, rd, budgets[next]);
      json_object_set_new(fj, "dictionary_degree", json_integer(opt->max_degree));
      json_object_set_new(fj, "term_budget", json_integer((json_int_t)budgets[next]));
      json_object_set_new(fj, "parity", json_boolean(opt->parity));
      json_object_set_new(fj, "rays", json_integer((json_int_t)nrows));
      json_object_set_new(dj, "max_height_mm", json_real(dom[0]));
      json_object_set_new(dj, "dx", jnum_array(dom + 1, 2));
      json_object_set_new(dj, "dy", jnum_array(dom + 3, 2));
      json_object_set_new(ext, "version", json_integer(1));
      json_object_set_new(ext, "fit", fj);
      json_object_set_new(ext, "domain", dj);
      json_object_set_new(ext, "output_surface", output_json(rd));
      mod->extension = ext;
      rep.seconds = elapsed(&t0);
      if (bad) st = rtf_error_set(err, RTF_ENOMEM, "sparse path: out of memory");
      else if (fn(user, budgets[next], mod, &rep)) st = rtf_error_set(err, RTF_EINVAL, "sparse path: stopped by the caller");
    }
    rtf_model_free(mod);
    next++;
    int any = 0;
    for (int k = 0; k < RTF_OUT_COUNT; k++) any |= alive[k];
    if (!any) break;
  }
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    rtf_select_free(sel[k]);
    rtf_terms_free(&dict[k]);
  }
  rtf_raypass_free(rp);
  rtf_free(idx);
  rtf_free(cf);
  rtf_samples_free(&m);
  return st;
}
