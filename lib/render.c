/* render.c: the path tracer. Emission is counted where the camera ray first
 * lands and otherwise only through light sampling (next-event estimation),
 * never both, so no path is counted twice; the infinite light is uniform and
 * cosine-sampled bounces already sample it in proportion to its contribution. */
#include "render.h"

#include <math.h>
#include <string.h>

#include "alloc.h"
#include "rng.h"

#ifdef _OPENMP
#include <omp.h>
#endif

void rtf_render_opts_default(rtf_render_opts *o) {
  memset(o, 0, sizeof *o);
  o->maxdepth = -1;
  o->seed = 1;
}

static double dot3(const double a[3], const double b[3]) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* A surface point offset along the normal, away from self-intersection;
 * relative to the coordinates' size so it works in metres or millimetres. */
static void offset_point(const double p[3], const double n[3], double side, double out[3]) {
  double m = fmax(fabs(p[0]), fmax(fabs(p[1]), fabs(p[2])));
  double eps = 1e-7 * (1 + m);
  for (int i = 0; i < 3; i++) out[i] = p[i] + side * eps * n[i];
}

static void basis(const double n[3], double t[3], double b[3]) {
  /* Duff et al.'s branchless orthonormal basis */
  double sign = copysign(1.0, n[2]);
  double a = -1 / (sign + n[2]), bb = n[0] * n[1] * a;
  t[0] = 1 + sign * n[0] * n[0] * a, t[1] = sign * bb, t[2] = -sign * n[0];
  b[0] = bb, b[1] = sign + n[1] * n[1] * a, b[2] = -n[1];
}

/* Uniform point on an emissive primitive; returns its world area, fills the
 * point and the emitter's oriented unit normal. */
static double sample_prim(const rtf_scene *s, size_t pi, double u1, double u2, double y[3],
                          double ny[3]) {
  const rtf_scene_prim *pr = &s->prims[pi];
  if (pr->kind == RTF_PRIM_TRIANGLE) {
    const rtf_scene_triangle *t = &s->tris[pr->index];
    double su = sqrt(u1), b0 = 1 - su, b1 = u2 * su, b2 = 1 - b0 - b1;
    for (int i = 0; i < 3; i++) y[i] = b0 * t->p[0][i] + b1 * t->p[1][i] + b2 * t->p[2][i];
    memcpy(ny, t->ng, 3 * sizeof *ny);
    return t->area;
  }
  const rtf_scene_quadric *q = &s->quads[pr->index];
  double po[3], no[3], area;
  double phi = 2 * M_PI * u2;
  if (pr->kind == RTF_PRIM_SPHERE) {
    double z = 1 - 2 * u1, r = sqrt(fmax(0, 1 - z * z));
    no[0] = r * cos(phi), no[1] = r * sin(phi), no[2] = z;
    for (int i = 0; i < 3; i++) po[i] = q->radius * no[i];
    area = 4 * M_PI * q->radius * q->radius;
  } else {
    double r = q->radius * sqrt(u1);
    po[0] = r * cos(phi), po[1] = r * sin(phi), po[2] = q->height;
    no[0] = no[1] = 0, no[2] = 1;
    area = M_PI * q->radius * q->radius;
  }
  const double *m = q->world_from_object, *mi = q->object_from_world;
  for (int i = 0; i < 3; i++) {
    y[i] = m[4 * i] * po[0] + m[4 * i + 1] * po[1] + m[4 * i + 2] * po[2] + m[4 * i + 3];
    ny[i] = mi[i] * no[0] + mi[4 + i] * no[1] + mi[8 + i] * no[2];
  }
  double l = sqrt(dot3(ny, ny));
  for (int i = 0; i < 3; i++) ny[i] /= l;
  return area * q->area_scale;
}

/* Index of the first CDF entry above u (binary search). */
static size_t cdf_pick(const double *cdf, size_t n, double u) {
  size_t lo = 0, hi = n - 1;
  while (lo < hi) {
    size_t mid = (lo + hi) / 2;
    if (cdf[mid] > u)
      hi = mid;
    else
      lo = mid + 1;
  }
  return lo;
}

void rtf_render_radiance(const rtf_scene *s, const double o0[3], const double d0[3], int maxdepth,
                         rtf_rng *g, float rgb[3]) {
  double L[3] = {0, 0, 0}, beta[3] = {1, 1, 1};
  double o[3], d[3];
  memcpy(o, o0, sizeof o);
  memcpy(d, d0, sizeof d);
  for (int depth = 0;; depth++) {
    rtf_hit h;
    if (!rtf_scene_intersect(s, o, d, 0, INFINITY, &h)) {
      if (s->has_infinite)
        for (int c = 0; c < 3; c++) L[c] += beta[c] * s->infinite_L[c];
      break;
    }
    const rtf_scene_prim *pr = &s->prims[h.prim];
    double wo[3] = {-d[0], -d[1], -d[2]};
    double cng = dot3(h.ng, wo);
    if (depth == 0 && pr->emitter >= 0) {
      const rtf_scene_emitter *e = &s->emitters[pr->emitter];
      if (e->twosided || cng > 0)
        for (int c = 0; c < 3; c++) L[c] += beta[c] * e->L[c];
    }
    if (depth >= maxdepth) break;
    /* shade on the side the ray arrives from */
    double side = cng >= 0 ? 1 : -1, n[3], ng[3];
    for (int i = 0; i < 3; i++) ng[i] = side * h.ng[i], n[i] = side * h.ns[i];
    if (dot3(n, wo) <= 0) memcpy(n, ng, sizeof n);
    float R[3];
    rtf_scene_reflectance(s, pr->material, h.uv, R);
    double p[3];
    offset_point(h.p, ng, 1, p);
    /* distant lights */
    for (size_t k = 0; k < s->ndistant; k++) {
      const rtf_scene_distant *dl = &s->distant[k];
      double c = dot3(n, dl->w);
      if (c <= 0 || dot3(ng, dl->w) <= 0 || rtf_scene_occluded(s, p, dl->w, 0, INFINITY)) continue;
      for (int i = 0; i < 3; i++) L[i] += beta[i] * R[i] / M_PI * dl->L[i] * c;
    }
    /* one area light, picked by power */
    if (s->nemissive) {
      double u0 = rtf_rng_uniform(g), u1 = rtf_rng_uniform(g), u2 = rtf_rng_uniform(g);
      size_t k = cdf_pick(s->emissive_cdf, s->nemissive, u0);
      double pk = s->emissive_cdf[k] - (k ? s->emissive_cdf[k - 1] : 0);
      size_t pi = s->emissive[k];
      double y[3], ny[3];
      double area = sample_prim(s, pi, u1, u2, y, ny);
      double wi[3] = {y[0] - p[0], y[1] - p[1], y[2] - p[2]};
      double d2 = dot3(wi, wi), dist = sqrt(d2);
      if (dist > 0 && pi != h.prim) {
        for (int i = 0; i < 3; i++) wi[i] /= dist;
        const rtf_scene_emitter *e = &s->emitters[s->prims[pi].emitter];
        double cs = dot3(n, wi), cl = -dot3(ny, wi);
        if (e->twosided) cl = fabs(cl);
        if (cs > 0 && cl > 0 && dot3(ng, wi) > 0 &&
            !rtf_scene_occluded(s, p, wi, 0, dist * (1 - 1e-6))) {
          double gterm = cs * cl / d2 * area / pk;
          for (int i = 0; i < 3; i++) L[i] += beta[i] * R[i] / M_PI * e->L[i] * gterm;
        }
      }
    }
    /* cosine-sampled bounce: the throughput picks up the reflectance */
    double r1 = rtf_rng_uniform(g), r2 = rtf_rng_uniform(g);
    double rr = sqrt(r1), ph = 2 * M_PI * r2;
    double lx = rr * cos(ph), ly = rr * sin(ph), lz = sqrt(fmax(0, 1 - r1));
    double t[3], b[3];
    basis(n, t, b);
    for (int i = 0; i < 3; i++) d[i] = lx * t[i] + ly * b[i] + lz * n[i];
    if (dot3(d, ng) <= 0) break; /* below the true surface: shading normal artefact */
    for (int i = 0; i < 3; i++) beta[i] *= R[i];
    memcpy(o, p, sizeof o);
    /* Russian roulette after two bounces, as pbrt-v4 */
    double bmax = fmax(beta[0], fmax(beta[1], beta[2]));
    if (!(bmax > 0)) break;
    if (depth > 1 && bmax < 1) {
      double q = fmax(0, 1 - bmax);
      if (rtf_rng_uniform(g) < q) break;
      for (int i = 0; i < 3; i++) beta[i] /= 1 - q;
    }
  }
  for (int c = 0; c < 3; c++) rgb[c] = (float)L[c];
}

int rtf_render(const rtf_scene *s, const rtf_camera *cam, const rtf_render_opts *o,
               rtf_image **img, rtf_error *err) {
  *img = NULL;
  rtf_render_opts def;
  if (!o) {
    rtf_render_opts_default(&def);
    o = &def;
  }
  const rtf_scene_film *f = &s->film;
  size_t spp = o->spp ? o->spp : s->spp;
  int maxdepth = o->maxdepth >= 0 ? o->maxdepth : s->maxdepth;
  size_t tile = o->tile ? o->tile : 16;
  size_t w = f->x1 - f->x0, h = f->y1 - f->y0;
  int st = rtf_image_new(w, h, img, err);
  if (st) return st;
  size_t tx = (w + tile - 1) / tile, ty = (h + tile - 1) / tile, ntiles = tx * ty;
  size_t done = 0;
  int cancel = 0, nomem = 0;
  rtf_image *im = *img;
  /* Camera rays go out a tile's pixels at a time (rtf_camera_rays: one batch
   * through the lens model), then each pixel's path is traced. Every pixel
   * has two streams of its own: one for the camera's samples (raster jitter,
   * lens point), one for its paths, so neither depends on the batching or
   * the thread count. */
  const size_t B = RTF_MAPPER_BATCH, cws = rtf_camera_workspace(cam);
#ifdef _OPENMP
  int nthreads = o->threads > 0 ? o->threads : omp_get_max_threads();
#pragma omp parallel num_threads(nthreads)
#endif
  {
    /* per thread: B pixels' streams, samples, rays and sums */
    double *buf = rtf_malloc_array(16 * B + cws + 1, sizeof(double));
    rtf_rng *gp = rtf_malloc_array(2 * B, sizeof(rtf_rng));
    if (!buf || !gp) {
#ifdef _OPENMP
#pragma omp atomic write
#endif
      nomem = 1;
    }
#ifdef _OPENMP
#pragma omp for schedule(dynamic, 1)
#endif
    for (size_t ti = 0; ti < ntiles; ti++) {
      int stop;
#ifdef _OPENMP
#pragma omp atomic read
#endif
      stop = cancel;
      if (stop || !buf || !gp) continue;
      size_t x0 = (ti % tx) * tile, y0 = (ti / tx) * tile;
      size_t x1 = x0 + tile < w ? x0 + tile : w, y1 = y0 + tile < h ? y0 + tile : h;
      size_t tw = x1 - x0, np = tw * (y1 - y0);
      for (size_t p0 = 0; p0 < np; p0 += B) {
        const size_t nb = np - p0 < B ? np - p0 : B;
        double *ras = buf, *uu = buf + 2 * B, *ro = buf + 4 * B, *rdir = buf + 7 * B,
               *wgt = buf + 10 * B, *acc = buf + 11 * B, *cw = buf + 16 * B;
        rtf_rng *gc = gp, *gl = gp + B;
        for (size_t q = 0; q < nb; q++) {
          size_t X = x0 + (p0 + q) % tw + f->x0, Y = y0 + (p0 + q) / tw + f->y0;
          uint64_t pix = (uint64_t)Y * f->xres + X;
          rtf_rng_seed(&gl[q], o->seed, pix);
          rtf_rng_seed(&gc[q], o->seed, pix | (UINT64_C(1) << 63));
          acc[3 * q] = acc[3 * q + 1] = acc[3 * q + 2] = 0;
        }
        for (size_t k = 0; k < spp; k++) {
          for (size_t q = 0; q < nb; q++) {
            size_t X = x0 + (p0 + q) % tw + f->x0, Y = y0 + (p0 + q) / tw + f->y0;
            ras[2 * q] = X + rtf_rng_uniform(&gc[q]);
            ras[2 * q + 1] = Y + rtf_rng_uniform(&gc[q]);
            uu[2 * q] = rtf_rng_uniform(&gc[q]);
            uu[2 * q + 1] = rtf_rng_uniform(&gc[q]);
          }
          rtf_camera_rays(cam, nb, ras, uu, ro, rdir, wgt, cw);
          for (size_t q = 0; q < nb; q++) {
            if (!(wgt[q] > 0)) continue;
            float L[3];
            rtf_render_radiance(s, ro + 3 * q, rdir + 3 * q, maxdepth, &gl[q], L);
            for (int c = 0; c < 3; c++) acc[3 * q + c] += wgt[q] * L[c];
          }
        }
        for (size_t q = 0; q < nb; q++) {
          size_t x = x0 + (p0 + q) % tw, y = y0 + (p0 + q) / tw;
          float *px = im->px + 3 * (y * w + x);
          for (int c = 0; c < 3; c++) px[c] = (float)(acc[3 * q + c] / (double)spp);
        }
      }
      if (o->progress) {
#ifdef _OPENMP
#pragma omp critical(rtf_render_progress)
#endif
        {
          done += (x1 - x0) * (y1 - y0);
          if (o->progress(o->progress_user, done, w * h)) {
#ifdef _OPENMP
#pragma omp atomic write
#endif
            cancel = 1;
          }
        }
      }
    }
    rtf_free(buf);
    rtf_free(gp);
  }
  if (nomem) {
    rtf_image_free(*img);
    *img = NULL;
    return rtf_error_set(err, RTF_ENOMEM, "render: out of memory for the camera batches");
  }
  if (cancel) {
    rtf_image_free(*img);
    *img = NULL;
    return rtf_error_set(err, RTF_EINVAL, "render cancelled by the progress callback");
  }
  return RTF_OK;
}
