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
  size_t nh = rd->nheights, m = opt->angles;
  if (nh > SIZE_MAX / m) return rtf_error_set(err, RTF_ENOMEM, "boundary: too many points");
  rtf_boundary *b = alloc_boundary(nh, nh * m);
  size_t *begin = rtf_malloc_array(nh + 1, sizeof *begin);
  double *radius = rtf_malloc_array(nh, sizeof *radius);
  uint8_t *ok = rtf_calloc(nh * m, 1);
  size_t *nonstar = rtf_calloc(nh, sizeof *nonstar);
  if (!b || !begin || !radius || !ok || !nonstar) {
    rtf_boundary_free(b);
    rtf_free(begin), rtf_free(radius), rtf_free(ok), rtf_free(nonstar);
    return rtf_error_set(err, RTF_ENOMEM, "boundary: out of memory (%zu heights)", nh);
  }
  for (size_t k = 0; k < nh; k++) {
    size_t lo, hi;
    rtf_raydata_height_range(rd, k, &lo, &hi, NULL);
    double cy = NAN, R = 0;
    size_t np = height_stats(rd, lo, hi, &b->heights[k], &cy, &R);
    b->centre_ty[k] = np ? cy : NAN;
    radius[k] = R;
    /* The centroid of a pass region need not pass (a crescent); start from
     * the passing ray nearest to it instead. */
    if (np) {
      tracectx t = {tr, b->heights[k], -rd->planeoffsetinput_mm};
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
        b->centre_ty[k] = isfinite(best) ? bt : NAN;
      }
      if (!(R > 0)) radius[k] = 1e-6; /* one passing ray: search a small disc */
    }
  }
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 1)
#endif
  for (size_t q = 0; q < nh * m; q++) {
    size_t k = q / m, j = q % m;
    double cy = b->centre_ty[k], R = radius[k];
    if (!isfinite(cy)) continue;
    tracectx t = {tr, b->heights[k], -rd->planeoffsetinput_mm};
    double u[2];
    direction(j, m, u);
    double step = R / MARCH_STEPS, lo = 0, hi = NAN;
    for (int i = 1; i <= MARCH_STEPS * MARCH_REACH; i++) {
      double s = step * i;
      if (!passes(&t, s * u[0], cy + s * u[1])) {
        hi = s;
        break;
      }
      lo = s;
    }
    if (isnan(hi)) continue; /* passes as far as looked: no boundary in reach */
    double h0 = hi;
    while (hi - lo > opt->tolerance * R) {
      double mid = 0.5 * (lo + hi);
      if (passes(&t, mid * u[0], cy + mid * u[1])) lo = mid;
      else hi = mid;
    }
    double s = 0.5 * (lo + hi);
    b->tx[q] = s * u[0];
    b->ty[q] = cy + s * u[1];
    ok[q] = 1;
    /* Beyond the boundary: does anything pass again? */
    for (int i = (int)(h0 / step) + 1; i <= MARCH_STEPS * MARCH_REACH; i++) {
      double s2 = step * i;
      if (passes(&t, s2 * u[0], cy + s2 * u[1])) {
        ok[q] = 2;
        break;
      }
    }
  }
  /* Compact the points per height in direction order. */
  size_t n = 0;
  for (size_t k = 0; k < nh; k++) {
    b->begin[k] = n;
    for (size_t j = 0; j < m; j++) {
      size_t q = k * m + j;
      if (!ok[q]) continue;
      if (ok[q] == 2) b->nonstar++;
      b->tx[n] = b->tx[q];
      b->ty[n] = b->ty[q];
      n++;
    }
  }
  b->begin[nh] = n;
  b->n = n;
  b->traced = 1;
  b->tolerance = opt->tolerance;
  /* Test rays halfway between heights, where both have passing rays. */
  size_t per = opt->test_rays, nt = 0;
  if (nh > 1 && per && alloc_tests(b, (nh - 1) * per)) {
    rtf_boundary_free(b);
    rtf_free(begin), rtf_free(radius), rtf_free(ok), rtf_free(nonstar);
    return rtf_error_set(err, RTF_ENOMEM, "boundary: out of memory (test rays)");
  }
  for (size_t k = 0; per && k + 1 < nh; k++) {
    if (!isfinite(b->centre_ty[k]) || !isfinite(b->centre_ty[k + 1])) continue;
    double r = 0.5 * (b->heights[k] + b->heights[k + 1]), cy = 0.5 * (b->centre_ty[k] + b->centre_ty[k + 1]);
    double R = 1.25 * fmax(radius[k], radius[k + 1]);
    rtf_rng g;
    rtf_rng_seed(&g, opt->seed, k);
    for (size_t i = 0; i < per; i++, nt++) {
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
    tracectx t = {tr, b->test_r[i], -rd->planeoffsetinput_mm};
    b->test_pass[i] = (unsigned char)passes(&t, b->test_tx[i], b->test_ty[i]);
  }
  b->ntest = nt;
  rtf_free(begin), rtf_free(radius), rtf_free(ok), rtf_free(nonstar);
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
  if (b->nheights != rd->nheights)
    return rtf_error_set(err, RTF_EINVAL, "boundary: %zu heights, the data set %zu", b->nheights,
                         rd->nheights);
  for (size_t k = 0; k < rd->nheights; k++) {
    size_t lo, hi;
    rtf_raydata_height_range(rd, k, &lo, &hi, NULL);
    double h = hypot(rd->in.ox[lo], rd->in.oy[lo]);
    if (h != b->heights[k])
      return rtf_error_set(err, RTF_EINVAL, "boundary: height %zu is %.17g mm, the data set's %.17g mm", k,
                           b->heights[k], h);
  }
  return RTF_OK;
}

int rtf_boundary_save(const rtf_boundary *b, const char *path, rtf_error *err) {
  if (!b || !path) return rtf_error_set(err, RTF_EINVAL, "boundary: nothing to write");
  rtf_outfile f;
  int st = rtf_outfile_open(&f, path, err);
  if (st) return st;
  fprintf(f.fp, "# raytransfer boundary 1\n# traced: %d\n# tolerance: %.17g\n# nonstar: %zu\n", b->traced,
          b->tolerance, b->nonstar);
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
      if (!strcmp(line, "# raytransfer boundary 1")) magic = 1;
      else if (!strncmp(line, "# traced: ", 10)) b->traced = atoi(line + 10) != 0;
      else if (!strncmp(line, "# tolerance: ", 13)) b->tolerance = strtod(line + 13, NULL);
      else if (!strncmp(line, "# nonstar: ", 11)) b->nonstar = strtoul(line + 11, NULL, 10);
      continue;
    }
    if (!l) continue;
    if (!magic) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%zu: not a raytransfer boundary file (no '# raytransfer "
                         "boundary 1' line first)", path, ln);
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
