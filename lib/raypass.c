/* raypass.c: the method-independent half of ray-pass functions: validating
 * training samples, dispatching to a method table, rotating and projecting
 * rays, and the JSON envelope ("method", "intersectPlaneDistance"). Invariant:
 * an rtf_raypass always holds a complete, valid method state. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "raypass_impl.h"
#include "registry.h"

void rtf_raypass_options_default(rtf_raypass_options *opt) {
  opt->ellipse_tolerance = 0.01;
  opt->circles_max = 8;
  opt->circles_min_gain = 0.002;
  opt->circles_s_min = -4.0;
  opt->circles_s_max = 4.0;
  opt->circles_polish = 1;
  opt->circles_polish_iterations = 100;
  opt->mask_refuse = 3.0;
  opt->mask_one_class = 1.5;
  opt->radial_angles = 65;
  opt->boundary_straddle = 0.002;
}

int rp_wrap(const rtf_raypass_method *m, void *state, double plane_distance, rtf_raypass **rp,
            rtf_error *err) {
  rtf_raypass *p = rtf_malloc(sizeof *p);
  if (!p) {
    m->free(state);
    return rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  }
  p->method = m;
  p->state = state;
  p->plane_distance = plane_distance;
  *rp = p;
  return RTF_OK;
}

static int check_samples(const rtf_raypass_samples *s, rtf_error *err) {
  if (!s || !s->r || !s->px || !s->py || !s->pass || !s->height_index || !s->heights)
    return rtf_error_set(err, RTF_EINVAL, "raypass: samples need r, px, py, pass, "
                                          "height_index and heights");
  if (s->n == 0 || s->nheights == 0)
    return rtf_error_set(err, RTF_EINVAL, "raypass: no samples (%zu rays, %zu heights)", s->n,
                         s->nheights);
  if (!(s->plane_distance > 0) || !isfinite(s->plane_distance))
    return rtf_error_set(err, RTF_EINVAL, "raypass: ray-pass plane distance %g must be positive",
                         s->plane_distance);
  for (size_t k = 0; k < s->nheights; k++) {
    if (!isfinite(s->heights[k]) || s->heights[k] < 0 || (k > 0 && s->heights[k] <= s->heights[k - 1]))
      return rtf_error_set(err, RTF_EINVAL,
                           "raypass: heights must be finite, >= 0 and increasing (height %zu = %g)",
                           k, s->heights[k]);
  }
  for (size_t i = 0; i < s->n; i++) {
    size_t k = s->height_index[i];
    if (k >= s->nheights)
      return rtf_error_set(err, RTF_EINVAL, "raypass: sample %zu: height index %zu of %zu", i, k,
                           s->nheights);
    if (s->r[i] != s->heights[k])
      return rtf_error_set(err, RTF_EINVAL,
                           "raypass: sample %zu: r = %.17g differs from its height %zu = %.17g", i,
                           s->r[i], k, s->heights[k]);
    int needs_pos = s->pass[i] || !s->fail_has_no_position;
    if (needs_pos && (!isfinite(s->px[i]) || !isfinite(s->py[i])))
      return rtf_error_set(err, RTF_EINVAL, "raypass: sample %zu: position (%g, %g) not finite", i,
                           s->px[i], s->py[i]);
  }
  if (s->nboundary && (!s->bpx || !s->bpy || !s->bheight_index))
    return rtf_error_set(err, RTF_EINVAL, "raypass: %zu boundary points without positions or heights",
                         s->nboundary);
  size_t nbh = s->nbheights ? s->nbheights : s->nheights;
  if (s->nbheights) {
    if (!s->bheights) return rtf_error_set(err, RTF_EINVAL, "raypass: %zu boundary heights without values", nbh);
    size_t q = 0;
    for (size_t k = 0; k < nbh; k++) {
      if (!isfinite(s->bheights[k]) || s->bheights[k] < 0 || (k > 0 && s->bheights[k] <= s->bheights[k - 1]))
        return rtf_error_set(err, RTF_EINVAL,
                             "raypass: boundary heights must be finite, >= 0 and increasing (height %zu = %g)", k,
                             s->bheights[k]);
      if (q < s->nheights && s->bheights[k] == s->heights[q]) q++;
    }
    if (q != s->nheights)
      return rtf_error_set(err, RTF_EINVAL, "raypass: height %zu (%g) is not among the boundary's heights", q,
                           s->heights[q]);
  }
  for (size_t i = 0; i < s->nboundary; i++) {
    if (s->bheight_index[i] >= nbh)
      return rtf_error_set(err, RTF_EINVAL, "raypass: boundary point %zu: height index %zu of %zu", i,
                           s->bheight_index[i], nbh);
    if (!isfinite(s->bpx[i]) || !isfinite(s->bpy[i]))
      return rtf_error_set(err, RTF_EINVAL, "raypass: boundary point %zu: position (%g, %g) not finite", i,
                           s->bpx[i], s->bpy[i]);
  }
  return RTF_OK;
}

/* s plus four samples per boundary point: at (1 -+ eps) of its distance from
 * its height's centre, passing inside and failing outside, at +px and -px.
 * The new samples follow s's (the methods group samples by height index,
 * not by order). *mem holds the new arrays. */
static int with_boundary_pairs(const rtf_raypass_samples *s, double eps, rtf_raypass_samples *a, void **mem,
                               rtf_error *err) {
  size_t extra = 4 * s->nboundary, n = s->n + extra;
  size_t bytes = n * (3 * sizeof(double) + sizeof(size_t) + 1);
  unsigned char *m = rtf_malloc(bytes ? bytes : 1);
  if (!m) return rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory (%zu boundary samples)", extra);
  double *r = (double *)(void *)m, *px = r + n, *py = px + n;
  size_t *hi = (size_t *)(void *)(py + n);
  uint8_t *pass = (uint8_t *)(hi + n);
  memcpy(r, s->r, s->n * sizeof *r);
  memcpy(px, s->px, s->n * sizeof *px);
  memcpy(py, s->py, s->n * sizeof *py);
  memcpy(hi, s->height_index, s->n * sizeof *hi);
  memcpy(pass, s->pass, s->n);
  size_t j = s->n;
  for (size_t i = 0; i < s->nboundary; i++) {
    size_t k = s->bheight_index[i];
    double cy = s->bcentre_y[k], dx = s->bpx[i], dy = s->bpy[i] - cy;
    if (!isfinite(cy)) cy = s->bpy[i], dx = dy = 0;
    for (int side = 0; side < 2; side++)
      for (int mirror = 0; mirror < 2; mirror++) {
        double f = side ? 1 + eps : 1 - eps;
        r[j] = s->heights[k];
        px[j] = (mirror ? -1 : 1) * f * dx;
        py[j] = cy + f * dy;
        hi[j] = k;
        pass[j] = (uint8_t)!side;
        j++;
      }
  }
  *a = *s;
  a->n = n, a->r = r, a->px = px, a->py = py, a->height_index = hi, a->pass = pass;
  /* A set whose failures carry no positions keeps saying so (the methods
   * then read no failure's position, the straddling ones included). */
  a->nboundary = 0;
  *mem = m;
  return RTF_OK;
}

/* s with the boundary of a refined set (nbheights > 0) cut to the points at
 * heights[], renumbered to index heights[]: how every method but radial
 * sees it. *mem holds the new arrays. */
static int boundary_at_data_heights(const rtf_raypass_samples *s, rtf_raypass_samples *a, void **mem,
                                    rtf_error *err) {
  size_t nbh = s->nbheights;
  size_t *map = rtf_malloc_array(nbh + s->nboundary + 1, sizeof *map);
  double *d = rtf_malloc_array(2 * s->nboundary + s->nheights + 1, sizeof *d);
  if (!map || !d) {
    rtf_free(map), rtf_free(d);
    return rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory (%zu boundary points)", s->nboundary);
  }
  size_t q = 0;
  for (size_t k = 0; k < nbh; k++) {
    map[k] = SIZE_MAX;
    if (q < s->nheights && s->bheights[k] == s->heights[q]) {
      d[2 * s->nboundary + q] = s->bcentre_y ? s->bcentre_y[k] : NAN;
      map[k] = q++;
    }
  }
  size_t *bhi = map + nbh, nb = 0;
  double *bpx = d, *bpy = d + s->nboundary;
  for (size_t i = 0; i < s->nboundary; i++) {
    size_t k = map[s->bheight_index[i]];
    if (k == SIZE_MAX) continue;
    bpx[nb] = s->bpx[i], bpy[nb] = s->bpy[i], bhi[nb] = k;
    nb++;
  }
  *a = *s;
  a->nbheights = 0, a->bheights = NULL;
  a->nboundary = nb, a->bpx = bpx, a->bpy = bpy, a->bheight_index = bhi;
  a->bcentre_y = s->bcentre_y ? d + 2 * s->nboundary : NULL;
  mem[0] = map; /* bhi lies inside it */
  mem[1] = d;
  return RTF_OK;
}

static int fit_checked(const rtf_raypass_method *method, const rtf_raypass_samples *s,
                       const rtf_raypass_options *opt, rtf_raypass **rp, rtf_error *err);

int rtf_raypass_fit(const rtf_raypass_method *method, const rtf_raypass_samples *s,
                    const rtf_raypass_options *opt, rtf_raypass **rp, rtf_error *err) {
  if (method && method != &rtf_raypass_auto && method != &rtf_raypass_radial && rp && s && s->nbheights &&
      s->nboundary) {
    int st = check_samples(s, err);
    if (st) return st;
    rtf_raypass_samples a;
    void *mem[2] = {NULL, NULL};
    if ((st = boundary_at_data_heights(s, &a, mem, err))) return st;
    st = fit_checked(method, &a, opt, rp, err);
    rtf_free(mem[0]), rtf_free(mem[1]);
    return st;
  }
  return fit_checked(method, s, opt, rp, err);
}

static int fit_checked(const rtf_raypass_method *method, const rtf_raypass_samples *s,
                       const rtf_raypass_options *opt, rtf_raypass **rp, rtf_error *err) {
  rtf_raypass_options def;
  if (!opt) {
    rtf_raypass_options_default(&def);
    opt = &def;
  }
  if (!method || !rp) return rtf_error_set(err, RTF_EINVAL, "raypass: method and result required");
  if (method == &rtf_raypass_auto)
    return rtf_raypass_fit_auto(rtf_raypass_auto_methods, rtf_raypass_auto_count, s, opt, rp, NULL, NULL, err);
  *rp = NULL;
  int st = check_samples(s, err);
  if (st) return st;
  void *state = NULL;
  if (s->nboundary && s->bcentre_y && method != &rtf_raypass_ellipse && method != &rtf_raypass_radial &&
      method != &rtf_raypass_nnmask) {
    /* Functions that learn from labelled samples (circles) meet the
     * boundary as pairs of samples straddling it: passing just inside each
     * boundary point, failing just outside (and their mirror images). The
     * mask reads the boundary points itself (raypass_nnmask.c). */
    rtf_raypass_samples a;
    void *mem = NULL;
    st = with_boundary_pairs(s, opt->boundary_straddle, &a, &mem, err);
    if (st) return st;
    st = method->fit(&a, opt, &state, err);
    rtf_free(mem);
  } else
    st = method->fit(s, opt, &state, err);
  if (st) return st;
  return rp_wrap(method, state, s->plane_distance, rp, err);
}

const rtf_raypass_method *const rtf_raypass_auto_methods[] = {&rtf_raypass_ellipse, &rtf_raypass_circles,
                                                            &rtf_raypass_radial};
const size_t rtf_raypass_auto_count = 3;

static int auto_fit_unused(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state,
                           rtf_error *err) {
  (void)s, (void)o, (void)state;
  return rtf_error_set(err, RTF_EINVAL, "raypass: auto is a choice among functions, not one");
}
const rtf_raypass_method rtf_raypass_auto = {.name = "auto", .fit = auto_fit_unused};

/* The samples of a subset of heights (keep[k]), renumbered; arrays in *buf. */
typedef struct subset {
  rtf_raypass_samples s;
  double *d;
  size_t *z;
  uint8_t *pass;
} subset;

static int make_subset(const rtf_raypass_samples *s, const uint8_t *keep, subset *u) {
  memset(u, 0, sizeof *u);
  size_t n = 0, nb = 0, nh = 0;
  for (size_t i = 0; i < s->n; i++) n += keep[s->height_index[i]];
  for (size_t i = 0; i < s->nboundary; i++) nb += keep[s->bheight_index[i]];
  for (size_t k = 0; k < s->nheights; k++) nh += keep[k];
  u->d = rtf_malloc_array(3 * n + 2 * nb + 2 * nh + 1, sizeof(double));
  u->z = rtf_malloc_array(n + nb + s->nheights + 1, sizeof(size_t));
  u->pass = rtf_malloc(n + 1);
  if (!u->d || !u->z || !u->pass) return RTF_ENOMEM;
  double *r = u->d, *px = r + n, *py = px + n, *bpx = py + n, *bpy = bpx + nb, *hs = bpy + nb, *bc = hs + nh;
  size_t *hi = u->z, *bhi = hi + n, *map = bhi + nb;
  size_t j = 0;
  for (size_t k = 0; k < s->nheights; k++) {
    map[k] = j;
    if (keep[k]) {
      hs[j] = s->heights[k];
      bc[j] = s->bcentre_y ? s->bcentre_y[k] : NAN;
      j++;
    }
  }
  size_t q = 0;
  for (size_t i = 0; i < s->n; i++) {
    if (!keep[s->height_index[i]]) continue;
    r[q] = s->r[i], px[q] = s->px[i], py[q] = s->py[i], u->pass[q] = s->pass[i];
    hi[q] = map[s->height_index[i]];
    q++;
  }
  q = 0;
  for (size_t i = 0; i < s->nboundary; i++) {
    if (!keep[s->bheight_index[i]]) continue;
    bpx[q] = s->bpx[i], bpy[q] = s->bpy[i], bhi[q] = map[s->bheight_index[i]];
    q++;
  }
  u->s = *s;
  u->s.n = n, u->s.r = r, u->s.px = px, u->s.py = py, u->s.pass = u->pass, u->s.height_index = hi;
  u->s.nheights = nh, u->s.heights = hs;
  u->s.nboundary = nb, u->s.bpx = bpx, u->s.bpy = bpy, u->s.bheight_index = bhi;
  u->s.bcentre_y = s->bcentre_y ? bc : NULL;
  return RTF_OK;
}

static void free_subset(subset *u) {
  rtf_free(u->d);
  rtf_free(u->z);
  rtf_free(u->pass);
}

static int auto_held_out(const rtf_raypass_method *const *methods, size_t nm, const rtf_raypass_samples *v,
                         const rtf_raypass_samples *s, const rtf_raypass_options *opt, rtf_raypass **rp,
                         rtf_raypass_score *score, size_t *chosen, rtf_error *err);

int rtf_raypass_fit_auto(const rtf_raypass_method *const *methods, size_t nm, const rtf_raypass_samples *s,
                         const rtf_raypass_options *opt, rtf_raypass **rp, rtf_raypass_score *score,
                         size_t *chosen, rtf_error *err) {
  if (!rp || !methods || nm == 0) return rtf_error_set(err, RTF_EINVAL, "raypass: auto needs methods and a result");
  *rp = NULL;
  int st = check_samples(s, err);
  if (st) return st;
  if (s->ntest) {
    if (!s->test_r || !s->test_px || !s->test_py || !s->test_pass)
      return rtf_error_set(err, RTF_EINVAL, "raypass: %zu test rays without positions", s->ntest);
    size_t best = nm;
    double bestv = INFINITY;
    rtf_raypass *keepf = NULL;
    for (size_t q = 0; q < nm; q++) {
      rtf_raypass *f = NULL;
      rtf_error e2;
      double v = NAN;
      if (rtf_raypass_fit(methods[q], s, opt, &f, &e2) == RTF_OK) {
        size_t wrong = 0;
        for (size_t i = 0; i < s->ntest; i++)
          wrong += rtf_raypass_pass(f, s->test_r[i], s->test_px[i], s->test_py[i]) != (s->test_pass[i] != 0);
        v = (double)wrong / (double)s->ntest;
      }
      if (score) score[q] = (rtf_raypass_score){methods[q], v, s->ntest};
      if (v < bestv) {
        bestv = v, best = q;
        rtf_raypass_free(keepf);
        keepf = f;
      } else
        rtf_raypass_free(f);
    }
    if (best == nm) return rtf_error_set(err, RTF_EUNSUPPORTED, "raypass: auto: no ray-pass function could be fitted");
    if (chosen) *chosen = best;
    *rp = keepf;
    return RTF_OK;
  }
  /* Held-out heights: every function sees the boundary at the data set's
   * heights only (a refined boundary would hold the heights left out). */
  rtf_raypass_samples view = *s;
  void *vmem[2] = {NULL, NULL};
  if (s->nbheights && s->nboundary && (st = boundary_at_data_heights(s, &view, vmem, err))) return st;
  st = auto_held_out(methods, nm, &view, s, opt, rp, score, chosen, err);
  rtf_free(vmem[0]), rtf_free(vmem[1]);
  return st;
}

/* rtf_raypass_fit_auto without test rays: score on held-out heights of v
 * (the samples, boundary at their heights), refit the winner on s. */
static int auto_held_out(const rtf_raypass_method *const *methods, size_t nm, const rtf_raypass_samples *v,
                         const rtf_raypass_samples *s, const rtf_raypass_options *opt, rtf_raypass **rp,
                         rtf_raypass_score *score, size_t *chosen, rtf_error *err) {
  const rtf_raypass_samples *all = s;
  s = v;
  uint8_t *keep = rtf_malloc(s->nheights);
  if (!keep) return rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  int holdout = s->nheights >= 3;
  for (size_t k = 0; k < s->nheights; k++) keep[k] = !holdout || k % 2 == 0 || k + 1 == s->nheights;
  subset u;
  if (make_subset(s, keep, &u)) {
    free_subset(&u);
    rtf_free(keep);
    return rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  }
  size_t best = nm;
  double bestv = INFINITY;
  for (size_t q = 0; q < nm; q++) {
    rtf_raypass *f = NULL;
    rtf_error e2;
    double v = NAN;
    size_t held = 0, wrong = 0;
    if (rtf_raypass_fit(methods[q], &u.s, opt, &f, &e2) == RTF_OK) {
      for (size_t i = 0; i < s->n; i++) {
        if (holdout && keep[s->height_index[i]]) continue;
        int has = s->pass[i] || !s->fail_has_no_position;
        if (!has) continue;
        held++;
        wrong += rtf_raypass_pass(f, s->r[i], s->px[i], s->py[i]) != (s->pass[i] != 0);
      }
      v = held ? (double)wrong / (double)held : NAN;
      rtf_raypass_free(f);
    }
    if (score) score[q] = (rtf_raypass_score){methods[q], v, held};
    if (v < bestv) bestv = v, best = q;
  }
  free_subset(&u);
  rtf_free(keep);
  if (best == nm) return rtf_error_set(err, RTF_EUNSUPPORTED, "raypass: auto: no ray-pass function could be fitted");
  if (chosen) *chosen = best;
  return rtf_raypass_fit(methods[best], all, opt, rp, err);
}

void rtf_raypass_free(rtf_raypass *rp) {
  if (!rp) return;
  rp->method->free(rp->state);
  rtf_free(rp);
}

int rtf_raypass_classify(const rtf_raypass *rp, double r, double px, double py) {
  if (!(r >= 0) || !isfinite(r) || !isfinite(px) || !isfinite(py)) return RTF_RAYPASS_REFUSED;
  return rp->method->classify(rp->state, r, px, py);
}

int rtf_raypass_pass(const rtf_raypass *rp, double r, double px, double py) {
  return rtf_raypass_classify(rp, r, px, py) == RTF_RAYPASS_PASS;
}

void rtf_raypass_classify_batch(const rtf_raypass *rp, size_t n, const double *r,
                                const double *px, const double *py, uint8_t *out) {
  if (!rp->method->classify_batch) {
    for (size_t i = 0; i < n; i++) out[i] = (uint8_t)rtf_raypass_classify(rp, r[i], px[i], py[i]);
    return;
  }
  rp->method->classify_batch(rp->state, n, r, px, py, out);
}

void rtf_raypass_classify_batch_f(const rtf_raypass *rp, size_t n, const float *r,
                                  const float *px, const float *py, uint8_t *out) {
  if (rp->method->classify_batch_f) {
    rp->method->classify_batch_f(rp->state, n, r, px, py, out);
    return;
  }
  enum { B = 64 };
  double dr[B], dx[B], dy[B];
  for (size_t i0 = 0; i0 < n; i0 += B) {
    const size_t m = n - i0 < B ? n - i0 : B;
    for (size_t i = 0; i < m; i++) dr[i] = r[i0 + i], dx[i] = px[i0 + i], dy[i] = py[i0 + i];
    rtf_raypass_classify_batch(rp, m, dr, dx, dy, out + i0);
  }
}

int rtf_raypass_project(double plane_distance, const rtf_ray *ray, double *r, double *px,
                        double *py) {
  double x = ray->o[0], y = ray->o[1];
  double h = hypot(x, y);
  /* Rotation taking (x, y) to (0, h): the direction turns with it. On the
   * axis any rotation will do; take none. */
  double c = 1, s = 0;
  if (h > 0) {
    c = y / h;
    s = x / h;
  }
  double dx = c * ray->d[0] - s * ray->d[1];
  double dy = s * ray->d[0] + c * ray->d[1];
  double dz = ray->d[2];
  if (!(dz > 0)) return 0;
  double t = plane_distance / dz;
  *r = h;
  *px = t * dx;
  *py = h + t * dy;
  return 1;
}

int rtf_raypass_pass_ray(const rtf_raypass *rp, const rtf_ray *ray) {
  double r, px, py;
  if (!rtf_raypass_project(rp->plane_distance, ray, &r, &px, &py)) return 0;
  return rtf_raypass_pass(rp, r, px, py);
}

int rtf_raypass_bounds(const rtf_raypass *rp, double r, double box[4]) {
  if (!(r >= 0) || !isfinite(r)) return 0;
  return rp->method->bounds(rp->state, r, box);
}

const char *rtf_raypass_method_name(const rtf_raypass *rp) { return rp->method->name; }
const char *rtf_raypass_method_label(const rtf_raypass_method *m) { return m ? m->name : "none"; }
const rtf_raypass_method *rtf_raypass_method_of(const rtf_raypass *rp) { return rp->method; }
size_t rtf_raypass_size_bytes(const rtf_raypass *rp) { return rp->method->size_bytes(rp->state); }
size_t rtf_raypass_nparams(const rtf_raypass *rp) { return rp->method->nparams(rp->state); }
double rtf_raypass_max_height(const rtf_raypass *rp) { return rp->method->max_height(rp->state); }
double rtf_raypass_plane_distance(const rtf_raypass *rp) { return rp->plane_distance; }

const char *rtf_raypass_height_status(const rtf_raypass *rp, size_t k) {
  return rp->method->height_status ? rp->method->height_status(rp->state, k) : NULL;
}

size_t rtf_raypass_fallbacks(const rtf_raypass *rp) {
  size_t n = 0;
  const char *st;
  for (size_t k = 0; (st = rtf_raypass_height_status(rp, k)) != NULL; k++)
    if (strcmp(st, "empty") == 0 || strcmp(st, "degenerate") == 0) n++;
  return n;
}

static int pt_cmp(const void *a, const void *b) {
  const rp_pt *p = a, *q = b;
  if (p->x != q->x) return p->x < q->x ? -1 : 1;
  if (p->y != q->y) return p->y < q->y ? -1 : 1;
  return 0;
}

static double cross(rp_pt o, rp_pt a, rp_pt b) { return (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x); }

/* ---- convex hull (monotone chain), shared by ellipses and circles ---- */

size_t rp_hull(rp_pt *p, size_t n, rp_pt *h) {
  if (n == 0) return 0;
  qsort(p, n, sizeof *p, pt_cmp);
  size_t k = 0;
  for (size_t i = 0; i < n; i++) {
    while (k >= 2 && cross(h[k - 2], h[k - 1], p[i]) <= 0) k--;
    h[k++] = p[i];
  }
  for (size_t i = n - 1, t = k + 1; i-- > 0;) {
    while (k >= t && cross(h[k - 2], h[k - 1], p[i]) <= 0) k--;
    h[k++] = p[i];
  }
  return k > 1 ? k - 1 : k;
}

/* ---- interval index, shared by ellipses and radial ---- */

int rp_index_alloc(rp_index *x, size_t n) {
  memset(x, 0, sizeof *x);
  x->n = n;
  double *pad = rtf_malloc_array(2 * n + 3, sizeof(double));
  x->pad = pad ? pad + 1 : NULL; /* room for pad[-1] */
  x->lo = rtf_malloc_array(RP_INDEX_MAX_BUCKETS_PER_POSITION * n + 1, sizeof(int32_t));
  if (!x->pad || !x->lo) {
    rp_index_free(x);
    return RTF_ENOMEM;
  }
  return RTF_OK;
}

static void index_free1(rp_index *x) {
  rtf_free(x->ok);
  rtf_free(x->ot);
  x->ok = NULL, x->ot = NULL, x->onb = 0, x->oiw = 0;
}

void rp_index_free(rp_index *x) {
  if (x->pad) rtf_free(x->pad - 1);
  rtf_free(x->lo);
  index_free1(x);
  x->pad = NULL, x->lo = NULL;
}

/* The bucket of c: the same arithmetic for positions (here) and queries
 * (rp_index_find), so both agree. */
static long index_bucket(double c, double p0, double iw, size_t nb) {
  long j = (long)((c - p0) * iw);
  return j > (long)nb - 1 ? (long)nb - 1 : j;
}

/* The one-position buckets (rp_index): the coarsest grid at which no two
 * positions share a bucket, or none. A single position is one bucket. */
static void index_build1(rp_index *x, const double *pos) {
  const size_t n = x->n;
  const double p0 = pos[0], span = pos[n - 1] - p0;
  size_t nb = 0;
  double iw = 0;
  if (n == 1) nb = 1;
  for (size_t per = 1; !nb && span > 0 && per <= RP_INDEX_MAX_BUCKETS_PER_POSITION; per *= 2) {
    const size_t tnb = per * n;
    const double tiw = (double)tnb / span;
    if (!isfinite(tiw) || tnb > INT32_MAX) break;
    int two = 0;
    for (size_t k = 1; k < n && !two; k++)
      two = rp_index_bucket1(pos[k], p0, tiw, tnb) == rp_index_bucket1(pos[k - 1], p0, tiw, tnb);
    if (!two) nb = tnb, iw = tiw;
  }
  index_free1(x);
  if (!nb) return;
  x->ok = rtf_malloc_array(nb, sizeof(int32_t));
  x->ot = rtf_malloc_array(nb, sizeof(double));
  if (!x->ok || !x->ot) {
    index_free1(x);
    return;
  }
  for (size_t j = 0, k = 0; j < nb; j++) {
    while (k < n && rp_index_bucket1(pos[k], p0, iw, nb) < (int32_t)j) k++;
    x->ok[j] = (int32_t)k;
    x->ot[j] = k < n ? pos[k] : INFINITY;
  }
  x->onb = nb;
  x->oiw = iw;
}

void rp_index_build(rp_index *x, const double *pos) {
  const size_t n = x->n;
  const double p0 = pos[0], span = pos[n - 1] - p0;
  x->pad[-1] = -INFINITY;
  for (size_t k = 0; k < n; k++) x->pad[k] = pos[k];
  for (size_t k = n; k < 2 * n + 2; k++) x->pad[k] = INFINITY;
  /* the coarsest bucket width at which at most two positions share a
   * bucket, up to RP_INDEX_MAX_BUCKETS_PER_POSITION buckets per position */
  size_t nb = 1;
  double iw = 0;
  int cmax = (int)n;
  for (size_t per = 2; n > 1 && span > 0 && per <= RP_INDEX_MAX_BUCKETS_PER_POSITION; per *= 2) {
    size_t tnb = per * n;
    double tiw = (double)tnb / span;
    if (!isfinite(tiw)) break;
    /* positions per bucket; they are sorted, so a run */
    int most = 0, run = 0;
    long prev = -1;
    for (size_t k = 0; k < n; k++) {
      long j = index_bucket(pos[k], p0, tiw, tnb);
      run = j == prev ? run + 1 : 1;
      prev = j;
      if (run > most) most = run;
    }
    nb = tnb, iw = tiw, cmax = most;
    if (most <= 2) break;
  }
  /* lo[j]: positions in buckets below j */
  size_t k = 0;
  for (size_t j = 0; j < nb; j++) {
    while (k < n && index_bucket(pos[k], p0, iw, nb) < (long)j) k++;
    x->lo[j] = (int32_t)k;
  }
  x->nbucket = nb;
  x->inv_width = iw;
  x->cmax = cmax;
  index_build1(x, pos);
}

/* ---- JSON ---- */

int rp_json_doubles(const json_t *obj, const char *key, double **out, size_t *n, rtf_error *err) {
  json_t *a = json_object_get(obj, key);
  if (!a || !json_is_array(a))
    return rtf_error_set(err, RTF_EPARSE, "raypass.%s: missing or not an array", key);
  size_t len = json_array_size(a);
  double *v = rtf_malloc_array(len ? len : 1, sizeof *v);
  if (!v) return rtf_error_set(err, RTF_ENOMEM, "raypass.%s: out of memory", key);
  for (size_t i = 0; i < len; i++) {
    json_t *e = json_array_get(a, i);
    if (!json_is_number(e)) {
      rtf_free(v);
      return rtf_error_set(err, RTF_EPARSE, "raypass.%s[%zu]: not a number", key, i);
    }
    v[i] = json_number_value(e);
  }
  *out = v;
  *n = len;
  return RTF_OK;
}

int rp_json_set_doubles(json_t *obj, const char *key, const double *v, size_t n, rtf_error *err) {
  json_t *a = json_array();
  if (!a) return rtf_error_set(err, RTF_ENOMEM, "raypass.%s: out of memory", key);
  for (size_t i = 0; i < n; i++) {
    if (json_array_append_new(a, json_real(v[i])) != 0) {
      json_decref(a);
      return rtf_error_set(err, RTF_ENOMEM, "raypass.%s: out of memory", key);
    }
  }
  if (json_object_set_new(obj, key, a) != 0)
    return rtf_error_set(err, RTF_ENOMEM, "raypass.%s: out of memory", key);
  return RTF_OK;
}

int rtf_raypass_to_json(const rtf_raypass *rp, json_t **obj, rtf_error *err) {
  json_t *o = json_object();
  if (!o) return rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  int st = RTF_OK;
  if (json_object_set_new(o, "method", json_string(rp->method->name)) != 0)
    st = rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  if (!st) st = rp->method->to_json(rp->state, o, err);
  if (!st && json_object_set_new(o, "intersectPlaneDistance", json_real(rp->plane_distance)) != 0)
    st = rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  if (st) {
    json_decref(o);
    return st;
  }
  *obj = o;
  return RTF_OK;
}

int rtf_raypass_from_json(const json_t *obj, rtf_raypass **rp, rtf_error *err) {
  if (!obj || !json_is_object(obj)) return rtf_error_set(err, RTF_EPARSE, "raypass: not an object");
  const char *name = json_string_value(json_object_get(obj, "method"));
  if (!name) return rtf_error_set(err, RTF_EPARSE, "raypass.method: missing or not a string");
  json_t *d = json_object_get(obj, "intersectPlaneDistance");
  if (!d || !json_is_number(d))
    return rtf_error_set(err, RTF_EPARSE, "raypass.intersectPlaneDistance: missing or not a number");
  double dist = json_number_value(d);
  if (!(dist > 0) || !isfinite(dist))
    return rtf_error_set(err, RTF_EPARSE, "raypass.intersectPlaneDistance: %g must be positive",
                         dist);
  /* Files carry canonical names only: an alias is a command-line spelling. */
  const rtf_raypass_method *m = rtf_raypass_method_find(name);
  if (!m || strcmp(m->name, name) != 0) {
    char names[256];
    rtf_raypass_method_names(names, sizeof names, NULL);
    return rtf_error_set(err, RTF_EUNSUPPORTED, "raypass.method: \"%s\" is not %s", name, names);
  }
  /* the wrapper first, so that a method's optional tables (rp_index_build's
   * one-position buckets) are the last allocations of a read */
  rtf_raypass *p = rtf_malloc(sizeof *p);
  if (!p) return rtf_error_set(err, RTF_ENOMEM, "raypass: out of memory");
  void *state = NULL;
  int st = m->from_json(obj, &state, err);
  if (st) {
    rtf_free(p);
    return st;
  }
  p->method = m;
  p->state = state;
  p->plane_distance = dist;
  *rp = p;
  return RTF_OK;
}
