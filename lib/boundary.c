/* boundary.c: sampling the pass/fail boundary of a lens's pupil per field
 * height, by bisection through the exact lens or by estimation from a data
 * set's samples. Invariant: begin[] is non-decreasing, begin[nheights] == n,
 * and every point has tx >= 0 (the meridional half). */
#include "boundary.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "fileio.h"
#include "rng.h"

void rtf_boundary_options_default(rtf_boundary_options *o) {
  o->angles = 65;
  o->tolerance = 1e-5;
  o->test_rays = 400;
  o->seed = 1;
  o->refine_depth = 4;
  o->refine_tolerance = 1e-3;
}

void rtf_boundary_free(rtf_boundary *b) {
  if (!b) return;
  rtf_free(b->heights);
  rtf_free(b->centre_ty);
  rtf_free(b->begin);
  rtf_free(b->tx);
  rtf_free(b->ty);
  rtf_free(b->test_r);
  rtf_free(b->test_pass);
  rtf_free(b);
}

/* Room for nt test rays (one allocation for the three coordinates). */
static int alloc_tests(rtf_boundary *b, size_t nt) {
  b->test_r = rtf_malloc_array(3 * (nt ? nt : 1), sizeof(double));
  b->test_pass = rtf_malloc(nt ? nt : 1);
  if (!b->test_r || !b->test_pass) return RTF_ENOMEM;
  b->test_tx = b->test_r + nt;
  b->test_ty = b->test_r + 2 * nt;
  return RTF_OK;
}

static rtf_boundary *alloc_boundary(size_t nh, size_t cap) {
  rtf_boundary *b = rtf_calloc(1, sizeof *b);
  if (!b) return NULL;
  b->nheights = nh;
  b->heights = rtf_malloc_array(nh ? nh : 1, sizeof(double));
  b->centre_ty = rtf_malloc_array(nh ? nh : 1, sizeof(double));
  b->begin = rtf_calloc(nh + 1, sizeof(size_t));
  b->tx = rtf_malloc_array(cap ? cap : 1, sizeof(double));
  b->ty = rtf_malloc_array(cap ? cap : 1, sizeof(double));
  if (!b->heights || !b->centre_ty || !b->begin || !b->tx || !b->ty) {
    rtf_boundary_free(b);
    return NULL;
  }
  return b;
}

/* Direction j of m over the half plane px >= 0, by pseudo-angle: a from -1
 * (straight down, -y) to 1 (+y), the unit vector along (1 - |a|, a). The
 * radial ray-pass function indexes its radii the same way. */
static void direction(size_t j, size_t m, double u[2]) {
  double a = m > 1 ? -1 + 2 * (double)j / (double)(m - 1) : 0;
  double x = 1 - fabs(a), y = a, l = hypot(x, y);
  u[0] = x / l;
  u[1] = y / l;
}

/* Tangents of ray i in the frame rotated so its origin lies on +y. */
static void rotated_tangent(const rtf_raydata *rd, size_t i, double *r, double *tx, double *ty) {
  double x = rd->in.ox[i], y = rd->in.oy[i], h = hypot(x, y), c = 1, s = 0;
  if (h > 0) {
    c = y / h;
    s = x / h;
  }
  double dx = c * rd->in.dx[i] - s * rd->in.dy[i];
  double dy = s * rd->in.dx[i] + c * rd->in.dy[i];
  *r = h;
  *tx = dx / rd->in.dz[i];
  *ty = dy / rd->in.dz[i];
}

/* Centre (0, cy) and radius R (farthest passing ray from it) of height k's
 * passing rays in tangent space; heights[k] set. Returns the count passing. */
static size_t height_stats(const rtf_raydata *rd, size_t begin, size_t end, double *height, double *cy,
                           double *R) {
  size_t np = 0;
  double sy = 0, r = 0, tx, ty;
  *height = NAN;
  for (size_t i = begin; i < end; i++) {
    double rr;
    if (!isfinite(rd->in.dz[i])) {
      *height = hypot(rd->in.ox[i], rd->in.oy[i]);
      continue;
    }
    rotated_tangent(rd, i, &rr, &tx, &ty);
    *height = rr;
    if (!rd->pass[i]) continue;
    np++;
    sy += ty;
  }
  if (!np) return 0;
  *cy = sy / (double)np;
  for (size_t i = begin; i < end; i++) {
    if (!rd->pass[i]) continue;
    double rr;
    rotated_tangent(rd, i, &rr, &tx, &ty);
    r = fmax(r, hypot(tx, ty - *cy));
  }
  *R = r;
  return np;
}

static int check_inputs(const rtf_raydata *rd, const rtf_boundary_options *o, rtf_error *err) {
  if (!rd || rd->n == 0 || rd->nheights == 0)
    return rtf_error_set(err, RTF_EINVAL, "boundary: the data set holds no rays");
  if (o->angles < 3 || o->angles > 100000)
    return rtf_error_set(err, RTF_EINVAL, "boundary: %zu directions per height (3..100000)", o->angles);
  if (!(o->tolerance > 0) || !(o->tolerance < 0.1))
    return rtf_error_set(err, RTF_EINVAL, "boundary: tolerance %g must lie in (0, 0.1)", o->tolerance);
  return RTF_OK;
}

typedef struct tracectx {
  const rtf_tracer *tr;
  double r, z0;
} tracectx;

static int passes(const tracectx *t, double tx, double ty) {
  double l = sqrt(tx * tx + ty * ty + 1);
  rtf_ray in = {{0, t->r, t->z0}, {tx / l, ty / l, 1 / l}}, out;
  return rtf_tracer_trace(t->tr, &in, &out, NULL) == RTF_RAY_PASS;
}

/* Marching steps per pupil radius before bisecting, and how far out (in pupil
 * radii) a boundary is looked for and a second pass region checked. */
#define MARCH_STEPS 32
#define MARCH_REACH 3

/* Direction u from the centre (0, cy) at the height of t, pupil radius R:
 * march out to the first failing step, bisect to tol * R, and look on for a
 * second pass region. Returns 0 (passes as far as looked: no boundary in
 * reach), 1 (boundary at (*tx, *ty)) or 2 (boundary, and something passes
 * again beyond it). */
static int bisect_direction(const tracectx *t, double cy, double R, const double u[2], double tol, double *tx,
                            double *ty) {
  double step = R / MARCH_STEPS, lo = 0, hi = NAN;
  for (int i = 1; i <= MARCH_STEPS * MARCH_REACH; i++) {
    double s = step * i;
    if (!passes(t, s * u[0], cy + s * u[1])) {
      hi = s;
      break;
    }
    lo = s;
  }
  if (isnan(hi)) return 0;
  double h0 = hi;
  while (hi - lo > tol * R) {
    double mid = 0.5 * (lo + hi);
    if (passes(t, mid * u[0], cy + mid * u[1])) lo = mid;
    else hi = mid;
  }
  double s = 0.5 * (lo + hi);
  *tx = s * u[0];
  *ty = cy + s * u[1];
  for (int i = (int)(h0 / step) + 1; i <= MARCH_STEPS * MARCH_REACH; i++) {
    double s2 = step * i;
    if (passes(t, s2 * u[0], cy + s2 * u[1])) return 2;
  }
  return 1;
}

/* Heights being traced: the data set's, then those the refinement adds
 * between them (appended, sorted at the end). Height q's m directions are
 * tx[q m + j], ty[q m + j], found where ok[q m + j] != 0. */
typedef struct hset {
  size_t n, cap, m;
  double *r, *cy, *R;
  double *tx, *ty;
  uint8_t *ok, *keep;
} hset;

static void hset_free(hset *h) {
  rtf_free(h->r), rtf_free(h->cy), rtf_free(h->R);
  rtf_free(h->tx), rtf_free(h->ty), rtf_free(h->ok), rtf_free(h->keep);
}

static int hset_alloc(hset *h, size_t cap, size_t m) {
  memset(h, 0, sizeof *h);
  h->cap = cap, h->m = m;
  h->r = rtf_malloc_array(cap, sizeof(double));
  h->cy = rtf_malloc_array(cap, sizeof(double));
  h->R = rtf_malloc_array(cap, sizeof(double));
  h->tx = rtf_malloc_array(cap * m, sizeof(double));
  h->ty = rtf_malloc_array(cap * m, sizeof(double));
  h->ok = rtf_calloc(cap * m, 1);
  h->keep = rtf_calloc(cap, 1);
  return h->r && h->cy && h->R && h->tx && h->ty && h->ok && h->keep ? RTF_OK : RTF_ENOMEM;
}

/* Trace the directions of heights [q0, q1) of h, in parallel. */
static void trace_heights(const rtf_tracer *tr, double z0, hset *h, size_t q0, size_t q1, double tol) {
  size_t m = h->m, total = (q1 - q0) * m;
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 1)
#endif
  for (size_t w = 0; w < total; w++) {
    size_t q = q0 + w / m, j = w % m;
    h->ok[q * m + j] = 0;
    if (!isfinite(h->cy[q])) continue;
    tracectx t = {tr, h->r[q], z0};
    double u[2];
    direction(j, m, u);
    h->ok[q * m + j] =
        (uint8_t)bisect_direction(&t, h->cy[q], h->R[q], u, tol, &h->tx[q * m + j], &h->ty[q * m + j]);
  }
}

/* How far the boundary traced at height c departs from what the radial
 * ray-pass function would interpolate there from heights a and b (centre
 * and radius per direction linear in height; c halfway), as the largest
 * difference in radius over the directions all three found, relative to c's
 * largest radius. A direction found at c but not at both neighbours (or the
 * reverse) counts as a departure of 1. */
static double departure(const hset *h, size_t a, size_t b, size_t c) {
  size_t m = h->m;
  double worst = 0, rmax = 0;
  for (size_t j = 0; j < m; j++) {
    size_t ic = c * m + j;
    if (!h->ok[ic]) continue;
    rmax = fmax(rmax, hypot(h->tx[ic], h->ty[ic] - h->cy[c]));
  }
  if (!(rmax > 0)) return 0;
  for (size_t j = 0; j < m; j++) {
    size_t ia = a * m + j, ib = b * m + j, ic = c * m + j;
    int na = h->ok[ia] != 0, nb = h->ok[ib] != 0, nc = h->ok[ic] != 0;
    if (nc != (na && nb)) {
      if (nc || na || nb) return 1;
      continue;
    }
    if (!nc) continue;
    double ra = hypot(h->tx[ia], h->ty[ia] - h->cy[a]), rb = hypot(h->tx[ib], h->ty[ib] - h->cy[b]);
    double rc = hypot(h->tx[ic], h->ty[ic] - h->cy[c]);
    worst = fmax(worst, fabs(rc - 0.5 * (ra + rb)) / rmax);
  }
  return worst;
}

typedef struct gap {
  size_t a, b; /* indices into the hset, a below b */
} gap;

static int cmp_height(const void *x, const void *y, const hset *h) {
  double p = h->r[*(const size_t *)x], q = h->r[*(const size_t *)y];
  return (p > q) - (p < q);
}

/* Insertion sort of the kept height indices by height (a few hundred). */
static void sort_by_height(size_t *idx, size_t n, const hset *h) {
  for (size_t i = 1; i < n; i++) {
    size_t v = idx[i], j = i;
    while (j > 0 && cmp_height(&idx[j - 1], &v, h) > 0) {
      idx[j] = idx[j - 1];
      j--;
    }
    idx[j] = v;
  }
}

int rtf_boundary_trace(const rtf_tracer *tr, const rtf_raydata *rd, const rtf_boundary_options *opt,
                       rtf_boundary **out, rtf_error *err) {
  rtf_boundary_options def;
  if (!opt) {
    rtf_boundary_options_default(&def);
    opt = &def;
  }
  if (!out) return rtf_error_set(err, RTF_EINVAL, "boundary: no result pointer");
  *out = NULL;
  if (!tr) return rtf_error_set(err, RTF_EINVAL, "boundary: no tracer");
  int st = check_inputs(rd, opt, err);
  if (st) return st;
  if (opt->refine_depth > 8 || (opt->refine_depth && !(opt->refine_tolerance > 0)))
    return rtf_error_set(err, RTF_EINVAL, "boundary: refinement depth %zu (0..8) with tolerance %g (> 0)",
                         opt->refine_depth, opt->refine_tolerance);
  size_t nh = rd->nheights, m = opt->angles;
  size_t per_gap = ((size_t)1 << opt->refine_depth) - 1;
  size_t cap = nh + (nh - 1) * per_gap;
  if (cap > SIZE_MAX / m / sizeof(double))
    return rtf_error_set(err, RTF_ENOMEM, "boundary: too many points");
  double z0 = -rd->planeoffsetinput_mm;
  hset h;
  gap *gaps = rtf_malloc_array(2 * cap + 2, sizeof *gaps), *next = rtf_malloc_array(2 * cap + 2, sizeof *next);
  size_t *idx = rtf_malloc_array(cap, sizeof *idx);
  if (hset_alloc(&h, cap, m) || !gaps || !next || !idx) {
    hset_free(&h);
    rtf_free(gaps), rtf_free(next), rtf_free(idx);
    return rtf_error_set(err, RTF_ENOMEM, "boundary: out of memory (%zu heights)", nh);
  }
  for (size_t k = 0; k < nh; k++) {
    size_t lo, hi;
    rtf_raydata_height_range(rd, k, &lo, &hi, NULL);
    double cy = NAN, R = 0;
    size_t np = height_stats(rd, lo, hi, &h.r[k], &cy, &R);
    h.cy[k] = np ? cy : NAN;
    h.R[k] = R;
    h.keep[k] = 1;
    /* The centroid of a pass region need not pass (a crescent); start from
     * the passing ray nearest to it instead. */
    if (np) {
      tracectx t = {tr, h.r[k], z0};
      if (!passes(&t, 0, cy)) {
        double best = INFINITY, bt = cy;
        for (size_t i = lo; i < hi; i++) {
          if (!rd->pass[i]) continue;
          double rr, tx, ty;
          rotated_tangent(rd, i, &rr, &tx, &ty);
          if (fabs(tx) < 1e-12 * (R + 1) && fabs(ty - cy) < best && passes(&t, 0, ty)) {
            best = fabs(ty - cy);
            bt = ty;
          }
        }
        h.cy[k] = isfinite(best) ? bt : NAN;
      }
      if (!(R > 0)) h.R[k] = 1e-6; /* one passing ray: search a small disc */
    }
  }
  h.n = nh;
  trace_heights(tr, z0, &h, 0, nh, opt->tolerance);
  /* Refinement: between neighbouring heights that both pass, trace the
   * height halfway and keep it where the boundary there departs from the
   * linear interpolation of its neighbours by more than refine_tolerance;
   * then look again in both halves, down to refine_depth halvings. The
   * departure is measured on heights traced for it, so the heights kept are
   * chosen by held-out error. */
  size_t ng = 0, added = 0;
  for (size_t k = 0; opt->refine_depth && k + 1 < nh; k++)
    if (isfinite(h.cy[k]) && isfinite(h.cy[k + 1])) gaps[ng++] = (gap){k, k + 1};
  for (size_t level = 0; level < opt->refine_depth && ng; level++) {
    size_t q0 = h.n;
    for (size_t g = 0; g < ng; g++) {
      size_t q = h.n++, a = gaps[g].a, b = gaps[g].b;
      h.r[q] = 0.5 * (h.r[a] + h.r[b]);
      h.cy[q] = 0.5 * (h.cy[a] + h.cy[b]);
      h.R[q] = fmax(h.R[a], h.R[b]);
      tracectx t = {tr, h.r[q], z0};
      /* radial's centre there is its neighbours' mean: it must pass */
      if (!passes(&t, 0, h.cy[q])) h.cy[q] = NAN;
    }
    trace_heights(tr, z0, &h, q0, h.n, opt->tolerance);
    size_t nn = 0;
    for (size_t g = 0; g < ng; g++) {
      size_t q = q0 + g, a = gaps[g].a, b = gaps[g].b;
      if (!isfinite(h.cy[q]) || !(h.r[q] > h.r[a]) || !(h.r[q] < h.r[b])) continue;
      if (departure(&h, a, b, q) <= opt->refine_tolerance) continue;
      h.keep[q] = 1;
      added++;
      next[nn++] = (gap){a, q};
      next[nn++] = (gap){q, b};
    }
    gap *tmp = gaps;
    gaps = next, next = tmp;
    ng = nn;
  }
  size_t nk = 0;
  for (size_t q = 0; q < h.n; q++)
    if (h.keep[q]) idx[nk++] = q;
  sort_by_height(idx, nk, &h);
  rtf_boundary *b = alloc_boundary(nk, nk * m);
  if (!b) {
    hset_free(&h);
    rtf_free(gaps), rtf_free(next), rtf_free(idx);
    return rtf_error_set(err, RTF_ENOMEM, "boundary: out of memory (%zu heights)", nk);
  }
  /* Compact the points per height in direction order. */
  size_t n = 0;
  for (size_t k = 0; k < nk; k++) {
    size_t q = idx[k];
    b->heights[k] = h.r[q];
    b->centre_ty[k] = h.cy[q];
    b->begin[k] = n;
    for (size_t j = 0; j < m; j++) {
      size_t w = q * m + j;
      if (!h.ok[w]) continue;
      if (h.ok[w] == 2) b->nonstar++;
      b->tx[n] = h.tx[w];
      b->ty[n] = h.ty[w];
      n++;
    }
  }
  b->begin[nk] = n;
  b->n = n;
  b->traced = 1;
  b->tolerance = opt->tolerance;
  b->refined = added;
  /* Test rays between the data set's heights, where both have passing rays:
   * each at a height drawn uniformly in the gap (not only halfway, where the
   * refinement may have traced the boundary itself), uniform over a disc of
   * 1.25 pupil radii about the interpolated centre. */
  size_t per = opt->test_rays, nt = 0;
  if (nh > 1 && per && alloc_tests(b, (nh - 1) * per)) {
    rtf_boundary_free(b);
    hset_free(&h);
    rtf_free(gaps), rtf_free(next), rtf_free(idx);
    return rtf_error_set(err, RTF_ENOMEM, "boundary: out of memory (test rays)");
  }
  for (size_t k = 0; per && k + 1 < nh; k++) {
    if (!isfinite(h.cy[k]) || !isfinite(h.cy[k + 1])) continue;
    double R = 1.25 * fmax(h.R[k], h.R[k + 1]);
    rtf_rng g;
    rtf_rng_seed(&g, opt->seed, k);
    for (size_t i = 0; i < per; i++, nt++) {
      double f = rtf_rng_uniform(&g), r = h.r[k] + f * (h.r[k + 1] - h.r[k]);
      double cy = h.cy[k] + f * (h.cy[k + 1] - h.cy[k]);
      double rho = R * sqrt(rtf_rng_uniform(&g)), th = 2 * M_PI * rtf_rng_uniform(&g);
      b->test_r[nt] = r;
      b->test_tx[nt] = rho * cos(th);
      b->test_ty[nt] = cy + rho * sin(th);
    }
  }
#ifdef _OPENMP
#pragma omp parallel for schedule(static)
#endif
  for (size_t i = 0; i < nt; i++) {
    tracectx t = {tr, b->test_r[i], z0};
    b->test_pass[i] = (unsigned char)passes(&t, b->test_tx[i], b->test_ty[i]);
  }
  b->ntest = nt;
  hset_free(&h);
  rtf_free(gaps), rtf_free(next), rtf_free(idx);
  *out = b;
  return RTF_OK;
}

typedef struct polar {
  double a, rho;
  int pass;
} polar;

static double pseudo_angle(double dx, double dy) {
  double s = fabs(dx) + fabs(dy);
  return s > 0 ? dy / s : 0;
}

int rtf_boundary_estimate(const rtf_raydata *rd, const rtf_boundary_options *opt, rtf_boundary **out,
                          rtf_error *err) {
  rtf_boundary_options def;
  if (!opt) {
    rtf_boundary_options_default(&def);
    opt = &def;
  }
  if (!out) return rtf_error_set(err, RTF_EINVAL, "boundary: no result pointer");
  *out = NULL;
  int st = check_inputs(rd, opt, err);
  if (st) return st;
  size_t nh = rd->nheights, m = opt->angles;
  if (nh > SIZE_MAX / m) return rtf_error_set(err, RTF_ENOMEM, "boundary: too many points");
  rtf_boundary *b = alloc_boundary(nh, nh * m);
  polar *p = rtf_malloc_array(rd->n, sizeof *p);
  if (!b || !p) {
    rtf_boundary_free(b);
    rtf_free(p);
    return rtf_error_set(err, RTF_ENOMEM, "boundary: out of memory (%zu rays)", rd->n);
  }
  /* Bin half-width in pseudo-angle: a direction sees the samples within
   * about one spacing of the direction grid either side. */
  const double win = 1.5 * 2.0 / (double)(m - 1);
  size_t n = 0;
  double worst_gap = 0;
  for (size_t k = 0; k < nh; k++) {
    size_t lo, hi;
    rtf_raydata_height_range(rd, k, &lo, &hi, NULL);
    double cy = NAN, R = 0;
    size_t np = height_stats(rd, lo, hi, &b->heights[k], &cy, &R);
    b->begin[k] = n;
    b->centre_ty[k] = np ? cy : NAN;
    if (!np) continue;
    size_t q = 0;
    for (size_t i = lo; i < hi; i++) {
      if (!isfinite(rd->in.dz[i])) continue;
      double rr, tx, ty;
      rotated_tangent(rd, i, &rr, &tx, &ty);
      p[q++] = (polar){pseudo_angle(fabs(tx), ty - cy), hypot(tx, ty - cy), rd->pass[i]};
    }
    /* Radial spacing of the passing rays: the median gap between a passing
     * ray and the next passing one farther out in its bin, for data sets whose
     * failed rays say nothing. */
    for (size_t j = 0; j < m; j++) {
      double u[2];
      direction(j, m, u);
      double aj = pseudo_angle(u[0], u[1]);
      double pmax = -1, fmin = INFINITY, pnext = INFINITY;
      for (size_t i = 0; i < q; i++)
        if (fabs(p[i].a - aj) <= win && p[i].pass && p[i].rho > pmax) pmax = p[i].rho;
      /* No passing ray in this direction's bin (a pass region only a few
       * samples wide): the centre, which passes, stands for it. */
      if (pmax < 0) pmax = 0;
      for (size_t i = 0; i < q; i++) {
        if (fabs(p[i].a - aj) > win) continue;
        if (!p[i].pass && p[i].rho > pmax && p[i].rho < fmin) fmin = p[i].rho;
        if (p[i].pass && p[i].rho < pmax && pmax - p[i].rho < pnext) pnext = pmax - p[i].rho;
      }
      double s;
      if (isfinite(fmin)) s = 0.5 * (pmax + fmin), worst_gap = fmax(worst_gap, 0.5 * (fmin - pmax) / fmax(R, 1e-300));
      else if (isfinite(pnext)) s = pmax + 0.5 * pnext;
      else s = pmax;
      b->tx[n] = s * u[0];
      b->ty[n] = cy + s * u[1];
      n++;
    }
  }
  b->begin[nh] = n;
  b->n = n;
  b->traced = 0;
  b->tolerance = worst_gap;
  rtf_free(p);
  *out = b;
  return RTF_OK;
}

int rtf_boundary_check(const rtf_boundary *b, const rtf_raydata *rd, rtf_error *err) {
  if (!b || !rd) return rtf_error_set(err, RTF_EINVAL, "boundary: none given");
  if (b->nheights < rd->nheights)
    return rtf_error_set(err, RTF_EINVAL, "boundary: %zu heights, the data set %zu", b->nheights,
                         rd->nheights);
  /* Every height of the data set, in order, among the boundary's (which may
   * hold refined heights between them). */
  size_t q = 0;
  for (size_t k = 0; k < rd->nheights; k++) {
    size_t lo, hi;
    rtf_raydata_height_range(rd, k, &lo, &hi, NULL);
    double h = hypot(rd->in.ox[lo], rd->in.oy[lo]);
    while (q < b->nheights && b->heights[q] < h) q++;
    if (q == b->nheights || h != b->heights[q])
      return rtf_error_set(err, RTF_EINVAL, "boundary: the data set's height %zu (%.17g mm) is not among its heights",
                           k, h);
    q++;
  }
  if (b->nheights - rd->nheights != b->refined)
    return rtf_error_set(err, RTF_EINVAL, "boundary: %zu heights beyond the data set's %zu, the file says %zu",
                         b->nheights - rd->nheights, rd->nheights, b->refined);
  return RTF_OK;
}

int rtf_boundary_save(const rtf_boundary *b, const char *path, rtf_error *err) {
  if (!b || !path) return rtf_error_set(err, RTF_EINVAL, "boundary: nothing to write");
  rtf_outfile f;
  int st = rtf_outfile_open(&f, path, err);
  if (st) return st;
  /* Version 2 when heights beyond the data set's were traced (version 1
   * readers would take them for the data set's own). */
  fprintf(f.fp, "# raytransfer boundary %d\n# traced: %d\n# tolerance: %.17g\n# nonstar: %zu\n",
          b->refined ? 2 : 1, b->traced, b->tolerance, b->nonstar);
  if (b->refined) fprintf(f.fp, "# refined: %zu\n", b->refined);
  fprintf(f.fp, "height_index height_mm centre_ty tx ty\n");
  for (size_t k = 0; k < b->nheights; k++) {
    if (b->begin[k] == b->begin[k + 1])
      fprintf(f.fp, "%zu %.17g %.17g nan nan\n", k, b->heights[k], b->centre_ty[k]);
    for (size_t i = b->begin[k]; i < b->begin[k + 1]; i++)
      fprintf(f.fp, "%zu %.17g %.17g %.17g %.17g\n", k, b->heights[k], b->centre_ty[k], b->tx[i], b->ty[i]);
  }
  if (b->ntest) {
    fprintf(f.fp, "test_height_mm tx ty pass\n");
    for (size_t i = 0; i < b->ntest; i++)
      fprintf(f.fp, "%.17g %.17g %.17g %d\n", b->test_r[i], b->test_tx[i], b->test_ty[i], b->test_pass[i] ? 1 : 0);
  }
  return rtf_outfile_commit(&f, err);
}

int rtf_boundary_load(const char *path, rtf_boundary **out, rtf_error *err) {
  if (!out) return rtf_error_set(err, RTF_EINVAL, "boundary: no result pointer");
  *out = NULL;
  char *text;
  size_t len;
  int st = rtf_read_file(path, &text, &len, err);
  if (st) return st;
  size_t lines = 1;
  for (size_t i = 0; i < len; i++) lines += text[i] == '\n';
  rtf_boundary *b = alloc_boundary(lines, lines);
  if (!b) {
    rtf_free(text);
    return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", path);
  }
  b->nheights = 0;
  char *line = text, *next;
  int header = 0, magic = 0;
  size_t ln = 0, n = 0;
  for (; line && *line; line = next) {
    ln++;
    next = strchr(line, '\n');
    if (next) *next++ = '\0';
    size_t l = strlen(line);
    if (l && line[l - 1] == '\r') line[--l] = '\0';
    if (line[0] == '#') {
      if (!strcmp(line, "# raytransfer boundary 1") || !strcmp(line, "# raytransfer boundary 2")) magic = 1;
      else if (!strncmp(line, "# refined: ", 11)) b->refined = strtoul(line + 11, NULL, 10);
      else if (!strncmp(line, "# traced: ", 10)) b->traced = atoi(line + 10) != 0;
      else if (!strncmp(line, "# tolerance: ", 13)) b->tolerance = strtod(line + 13, NULL);
      else if (!strncmp(line, "# nonstar: ", 11)) b->nonstar = strtoul(line + 11, NULL, 10);
      continue;
    }
    if (!l) continue;
    if (!magic) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: not a raytransfer boundary file (no '# raytransfer "
                         "boundary 1' or '2' line first)", path, ln);
      goto fail;
    }
    if (header == 1 && !strcmp(line, "test_height_mm tx ty pass")) {
      header = 2;
      if (alloc_tests(b, lines)) {
        st = rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", path);
        goto fail;
      }
      continue;
    }
    if (header == 2) {
      double v[4];
      char *s = line, *e;
      for (int f = 0; f < 4; f++) {
        errno = 0;
        v[f] = strtod(s, &e);
        if (e == s || errno == ERANGE || !isfinite(v[f])) {
          st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: test ray field %d is not a finite number", path, ln, f + 1);
          goto fail;
        }
        s = e;
      }
      if (v[3] != 0 && v[3] != 1) {
        st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: test ray pass %g must be 0 or 1", path, ln, v[3]);
        goto fail;
      }
      b->test_r[b->ntest] = v[0], b->test_tx[b->ntest] = v[1], b->test_ty[b->ntest] = v[2];
      b->test_pass[b->ntest++] = (unsigned char)v[3];
      continue;
    }
    if (!header) {
      if (strcmp(line, "height_index height_mm centre_ty tx ty")) {
        st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: expected the header 'height_index height_mm centre_ty tx ty'",
                           path, ln);
        goto fail;
      }
      header = 1;
      continue;
    }
    double v[5];
    char *s = line, *e;
    for (int f = 0; f < 5; f++) {
      errno = 0;
      v[f] = strtod(s, &e);
      if (e == s || errno == ERANGE) {
        st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: field %d is not a number", path, ln, f + 1);
        goto fail;
      }
      s = e;
    }
    while (*s == ' ' || *s == '\t') s++;
    if (*s) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: more than 5 fields", path, ln);
      goto fail;
    }
    if (!(v[0] >= 0) || v[0] != floor(v[0]) || !isfinite(v[1]) || v[1] < 0) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: height index %g or height %g is not valid", path, ln, v[0], v[1]);
      goto fail;
    }
    size_t k = (size_t)v[0];
    if (k == b->nheights) {
      if (k > 0 && !(v[1] > b->heights[k - 1])) {
        st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: height %g mm does not increase", path, ln, v[1]);
        goto fail;
      }
      b->heights[k] = v[1];
      b->centre_ty[k] = v[2];
      b->begin[k] = n;
      b->nheights++;
    } else if (k + 1 != b->nheights || v[1] != b->heights[k]) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: height index %zu out of order", path, ln, k);
      goto fail;
    }
    if (isnan(v[3]) && isnan(v[4])) continue;
    if (!isfinite(v[3]) || !isfinite(v[4]) || v[3] < 0) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: boundary point (%g, %g) must be finite with tx >= 0", path, ln,
                         v[3], v[4]);
      goto fail;
    }
    b->tx[n] = v[3];
    b->ty[n] = v[4];
    n++;
  }
  if (!header) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: no header line", path);
    goto fail;
  }
  b->begin[b->nheights] = n;
  b->n = n;
  rtf_free(text);
  *out = b;
  return RTF_OK;
fail:
  rtf_free(text);
  rtf_boundary_free(b);
  return st;
}
