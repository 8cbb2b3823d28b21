/* camera.c: pinhole and lens cameras. The lens camera never reads a lens
 * prescription: it sees only an rtf_mapper, whose passing rays it bounds per
 * film radius by probing (rtf_pupil), so the exact lens and any RTF model are
 * sampled by the same code and their images are directly comparable. */
#include "camera.h"
#include "mapper_impl.h"

#include <float.h>
#include <math.h>
#include <string.h>

#include "alloc.h"
#include "probe_impl.h"

/* ---- pupil bounds ---- */

struct rtf_pupil {
  const rtf_mapper *m;
  double fd;          /* film distance */
  double rmax;        /* largest film radius covered */
  size_t n, grid;
  double (*box)[4];   /* per interval: x0, x1, y0, y1 in the frame where the film point is on +x */
};

void rtf_pupil_free(rtf_pupil *p) {
  if (!p) return;
  rtf_free(p->box);
  rtf_free(p);
}

/* The pupil's probes. Neighbouring intervals share their end radii, so
 * each distinct probe radius j is searched once: interval i's probes are
 * radii i (np - 1) .. (i + 1) (np - 1) (np > 1), or radius i alone. */
typedef struct pupil_ctx {
  rtf_pupil *p;
  size_t probes;
  double za, R0;       /* the aperture plane; the square probed on it */
  double (*raw)[5];    /* per radius: its beam's box (x0 > x1: dark) and the cell that found it */
  const size_t *redo;  /* the second pass: dark radii near lit ones */
  double (*again)[5];  /* and what it finds for them */
} pupil_ctx;

static int lit(const double r[5]) { return r[0] <= r[1]; }

static size_t probe_radii(size_t n, size_t np) { return np > 1 ? n * (np - 1) + 1 : n; }

static double probe_radius(const rtf_pupil *p, size_t np, size_t j) {
  if (np == 1) return p->rmax * ((double)j + 0.5) / (double)p->n;
  const size_t i = j / (np - 1), k = j % (np - 1);
  return p->rmax * ((double)i + (double)k / (double)(np - 1)) / (double)p->n;
}

/* The beam of film radius r into out (box, cell). */
static void probe_beam(const pupil_ctx *c, rtf_mapblock *bl, double r, const rtf_beam_opts *o, double out[5]) {
  const double film[3] = {r, 0, -c->p->fd};
  rtf_beam beam;
  if (rtf_beam_search(bl, film, c->za, c->R0, o, &beam, NULL)) beam.box[0] = 1, beam.box[1] = 0;
  memcpy(out, beam.box, sizeof beam.box);
  out[4] = beam.cell;
}

/* First pass: the grid, and where it sees nothing the squares 8 and 64
 * times smaller about the axis. */
static void pupil_probe(void *ctx, rtf_mapblock *bl, size_t j) {
  const pupil_ctx *c = ctx;
  const rtf_beam_opts o = {c->p->grid, 1, 2, 0, 0, NULL};
  probe_beam(c, bl, probe_radius(c->p, c->probes, j), &o, c->raw[j]);
}

/* Second pass, for dark radius j next to or between lit ones: the beam
 * moves with the film point, so it is sought on the finer grid over the
 * nearest lit radii's boxes (one of them, widened radially by the radius
 * step, at the edge of the light); into out. */
static void reprobe(const pupil_ctx *c, rtf_mapblock *bl, size_t j, double out[5]) {
  const size_t nr = probe_radii(c->p->n, c->probes);
  size_t lo = j, hi = j;
  while (lo > 0 && !lit(c->raw[--lo])) {}
  while (hi + 1 < nr && !lit(c->raw[++hi])) {}
  const int below = lit(c->raw[lo]), above = lit(c->raw[hi]);
  const double r = probe_radius(c->p, c->probes, j);
  double hint[4] = {INFINITY, -INFINITY, INFINITY, -INFINITY};
  for (int side = 0; side < 2; side++) {
    const size_t m = side ? hi : lo;
    if (!(side ? above : below)) continue;
    const double *b = c->raw[m], step = below && above ? 0 : fabs(r - probe_radius(c->p, c->probes, m));
    hint[0] = fmin(hint[0], b[0] - step);
    hint[1] = fmax(hint[1], b[1] + step);
    hint[2] = fmin(hint[2], b[2]);
    hint[3] = fmax(hint[3], b[3]);
  }
  const rtf_beam_opts o = {c->p->grid, 1, 1, 0, 0, hint};
  probe_beam(c, bl, r, &o, out);
}

static void pupil_reprobe(void *ctx, rtf_mapblock *bl, size_t q) {
  const pupil_ctx *c = ctx;
  reprobe(c, bl, c->redo[q], c->again[q]);
}

int rtf_pupil_new(const rtf_mapper *m, double fd, double rmax, const rtf_pupil_opts *o,
                  rtf_pupil **out, rtf_error *err) {
  *out = NULL;
  if (!m || !m->map) return rtf_error_set(err, RTF_EINVAL, "pupil: no mapper");
  if (!(fd > 0) || !isfinite(fd))
    return rtf_error_set(err, RTF_EINVAL, "pupil: film distance %g mm must be positive", fd);
  if (!(rmax >= 0) || !isfinite(rmax))
    return rtf_error_set(err, RTF_EINVAL, "pupil: film radius %g mm is invalid", rmax);
  if (!(m->aperture_radius > 0) || !isfinite(m->aperture_radius))
    return rtf_error_set(err, RTF_EINVAL, "pupil: mapper aperture radius %g mm must be positive and finite",
                         m->aperture_radius);
  if (!(m->aperture_z + fd > 0))
    return rtf_error_set(err, RTF_EINVAL, "pupil: the aperture plane z = %g mm lies behind the "
                         "film at z = %g mm", m->aperture_z, -fd);
  size_t n = o && o->nradii ? o->nradii : 64, g = o && o->grid ? o->grid : 64;
  size_t np = o && o->probes ? o->probes : 3;
  if (n > 100000 || g > 4096 || np > 64)
    return rtf_error_set(err, RTF_EINVAL, "pupil: %zu radii, %zu grid, %zu probes is too many", n, g, np);
  rtf_pupil *p = rtf_calloc(1, sizeof *p);
  if (!p || !(p->box = rtf_malloc_array(n, sizeof *p->box))) {
    rtf_pupil_free(p);
    return rtf_error_set(err, RTF_ENOMEM, "pupil: out of memory");
  }
  p->m = m;
  p->fd = fd;
  p->rmax = rmax > 0 ? rmax : 1e-9;
  p->n = n;
  p->grid = g;
  /* The aperture disc bounds passing rays only approximately for a curved
   * rear surface: probe a square half again as wide. Where no probe of its
   * grid passes, the beam may be narrower than a cell where it crosses the
   * aperture plane (a film close behind a wide rear element: a phone lens's
   * beam is ~0.1 mm wide there, the cell 0.16 mm). */
  const size_t nr = probe_radii(n, np);
  pupil_ctx c = {p, np, m->aperture_z, 1.5 * m->aperture_radius, rtf_malloc_array(nr, sizeof *c.raw), NULL, NULL};
  size_t *redo = rtf_malloc_array(nr, sizeof *redo), nredo = 0;
  int st = !c.raw || !redo || rtf_mapblock_for(m, nr, pupil_probe, &c, NULL);
  if (!st) {
    /* dark radii between lit ones, or beside one */
    size_t first = nr, last = nr;
    for (size_t j = 0; j < nr; j++)
      if (lit(c.raw[j])) last = j, first = first < nr ? first : j;
    for (size_t j = 0; first < nr && j < nr; j++)
      if (!lit(c.raw[j]) && j + 1 >= first && j <= last + 1) redo[nredo++] = j;
    c.redo = redo;
    if (nredo && !(c.again = rtf_malloc_array(nredo, sizeof *c.again))) st = 1;
    if (!st && nredo) st = rtf_mapblock_for(m, nredo, pupil_reprobe, &c, NULL);
    for (size_t q = 0; !st && q < nredo; q++) memcpy(c.raw[redo[q]], c.again[q], sizeof *c.again);
    /* and on from the edges of the light, a radius at a time, while the
     * beam is found beside the last one found */
    rtf_mapblock bl;
    if (!st && nredo && rtf_mapblock_init(&bl, m, NULL)) st = 1;
    else if (!st && nredo) {
      for (size_t j = last + 2; j < nr && lit(c.raw[j - 1]); j++) reprobe(&c, &bl, j, c.raw[j]);
      for (size_t j = first >= 2 ? first - 2 : nr; j < nr && lit(c.raw[j + 1]); j = j ? j - 1 : nr)
        reprobe(&c, &bl, j, c.raw[j]);
      rtf_mapblock_free(&bl);
    }
  }
  /* Interval i: the union of its probes' boxes, each grown by a cell and a
   * half of the grid that found it (the grid sees a cell's centre only);
   * all zero when no probe sees light. */
  for (size_t i = 0; !st && i < n; i++) {
    double b[4] = {DBL_MAX, -DBL_MAX, DBL_MAX, -DBL_MAX};
    const size_t j0 = np > 1 ? i * (np - 1) : i, j1 = np > 1 ? j0 + np - 1 : i;
    for (size_t j = j0; j <= j1; j++) {
      const double *r = c.raw[j];
      if (!lit(r)) continue;
      b[0] = fmin(b[0], r[0] - 1.5 * r[4]);
      b[1] = fmax(b[1], r[1] + 1.5 * r[4]);
      b[2] = fmin(b[2], r[2] - 1.5 * r[4]);
      b[3] = fmax(b[3], r[3] + 1.5 * r[4]);
    }
    if (b[0] > b[1]) memset(p->box[i], 0, sizeof p->box[i]);
    else memcpy(p->box[i], b, sizeof b);
  }
  rtf_free(c.raw);
  rtf_free(c.again);
  rtf_free(redo);
  if (st) {
    rtf_pupil_free(p);
    return rtf_error_set(err, RTF_ENOMEM, "pupil: out of memory");
  }
  *out = p;
  return RTF_OK;
}

double rtf_pupil_sample(const rtf_pupil *p, double fx, double fy, double u, double v, double q[3]) {
  double r = sqrt(fx * fx + fy * fy);
  if (r > p->rmax) return 0;
  size_t i = (size_t)(r / p->rmax * (double)p->n);
  if (i >= p->n) i = p->n - 1;
  const double *b = p->box[i];
  double area = (b[1] - b[0]) * (b[3] - b[2]);
  if (!(area > 0)) return 0;
  double x = b[0] + u * (b[1] - b[0]), y = b[2] + v * (b[3] - b[2]);
  /* rotate from the frame where the film point lies on +x */
  double c = r > 0 ? fx / r : 1, s = r > 0 ? fy / r : 0;
  q[0] = c * x - s * y;
  q[1] = s * x + c * y;
  q[2] = p->m->aperture_z;
  return area;
}

/* ---- cameras ---- */

enum { CAM_PERSPECTIVE, CAM_LENS };

struct rtf_camera {
  int kind;
  double wfc[16];
  rtf_camera_film film;
  double film_w, film_h;  /* physical film size, mm */
  /* perspective */
  double sx0, sx1, sy0, sy1, tanhalf;
  /* lens */
  const rtf_mapper *m;
  rtf_pupil *pupil;
  double fd, units;
  int has_batch;
  rtf_mapper_batch batch;
};

static int check_film(const rtf_camera_film *f, rtf_error *err) {
  if (!f || f->xres == 0 || f->yres == 0)
    return rtf_error_set(err, RTF_EINVAL, "camera: film resolution must be positive");
  if (!(f->diagonal_mm > 0))
    return rtf_error_set(err, RTF_EINVAL, "camera: film diagonal %g mm must be positive",
                         f ? f->diagonal_mm : 0);
  return RTF_OK;
}

static rtf_camera *camera_alloc(const double wfc[16], const rtf_camera_film *f) {
  rtf_camera *c = rtf_calloc(1, sizeof *c);
  if (!c) return NULL;
  memcpy(c->wfc, wfc, sizeof c->wfc);
  c->film = *f;
  /* pbrt-v4: x = sqrt(diag^2 / (1 + aspect^2)), aspect = yres / xres */
  double aspect = (double)f->yres / (double)f->xres;
  c->film_w = sqrt(f->diagonal_mm * f->diagonal_mm / (1 + aspect * aspect));
  c->film_h = aspect * c->film_w;
  return c;
}

int rtf_camera_new_perspective(const double wfc[16], double fov, const rtf_camera_film *f,
                               rtf_camera **cam, rtf_error *err) {
  *cam = NULL;
  int st = check_film(f, err);
  if (st) return st;
  if (!(fov > 0 && fov < 180))
    return rtf_error_set(err, RTF_EINVAL, "camera: fov %g must lie in (0, 180) degrees", fov);
  rtf_camera *c = camera_alloc(wfc, f);
  if (!c) return rtf_error_set(err, RTF_ENOMEM, "camera: out of memory");
  c->kind = CAM_PERSPECTIVE;
  double a = (double)f->xres / (double)f->yres;
  if (a > 1)
    c->sx0 = -a, c->sx1 = a, c->sy0 = -1, c->sy1 = 1;
  else
    c->sx0 = -1, c->sx1 = 1, c->sy0 = -1 / a, c->sy1 = 1 / a;
  c->tanhalf = tan(fov * M_PI / 360);
  *cam = c;
  return RTF_OK;
}

int rtf_camera_new_lens(const double wfc[16], const rtf_mapper *m, const rtf_camera_film *f,
                        const rtf_lens_camera_opts *o, rtf_camera **cam, rtf_error *err) {
  *cam = NULL;
  int st = check_film(f, err);
  if (st) return st;
  if (!o || !(o->units_per_mm > 0))
    return rtf_error_set(err, RTF_EINVAL, "camera: scene units per mm must be positive");
  rtf_camera *c = camera_alloc(wfc, f);
  if (!c) return rtf_error_set(err, RTF_ENOMEM, "camera: out of memory");
  c->kind = CAM_LENS;
  c->m = m;
  c->fd = o->film_distance_mm;
  c->units = o->units_per_mm;

  double rmax = 0.5 * f->diagonal_mm * (1 + 1e-9);
  st = rtf_pupil_new(m, o->film_distance_mm, rmax, &o->pupil, &c->pupil, err);
  if (st) {
    rtf_camera_free(c);
    return rtf_error_prefix(err, st, "lens camera");
  }
  *cam = c;
  return RTF_OK;
}

int rtf_camera_set_batch(rtf_camera *c, const rtf_mapper_batch *b, rtf_error *err) {
  if (!c || c->kind != CAM_LENS)
    return rtf_error_set(err, RTF_EINVAL, "camera: only a lens camera takes a batch mapper");
  if (!b || !b->map) return rtf_error_set(err, RTF_EINVAL, "camera: batch mapper without a function");
  c->batch = *b;
  c->has_batch = 1;
  return RTF_OK;
}

void rtf_camera_free(rtf_camera *c) {
  if (!c) return;
  rtf_pupil_free(c->pupil);
  rtf_free(c);
}

static void to_world(const double m[16], const double pc[3], const double dc[3], double o[3],
                     double d[3]) {
  for (int i = 0; i < 3; i++) {
    o[i] = m[4 * i] * pc[0] + m[4 * i + 1] * pc[1] + m[4 * i + 2] * pc[2] + m[4 * i + 3];
    d[i] = m[4 * i] * dc[0] + m[4 * i + 1] * dc[1] + m[4 * i + 2] * dc[2];
  }
  double l = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  for (int i = 0; i < 3; i++) d[i] /= l;
}

/* The film-side ray of a lens camera for a raster point and lens sample:
 * returns the area sampled (0: none). */
static double lens_in(const rtf_camera *c, const double raster[2], const double u[2], rtf_ray *in) {
  double fx = raster[0] / (double)c->film.xres, fy = raster[1] / (double)c->film.yres;
  /* Film point, mirrored through the axis because the lens inverts: raster
   * left and top land on the film's +x and -y side. */
  double px = (fx - 0.5) * c->film_w, py = (0.5 - fy) * c->film_h;
  in->o[0] = -px;
  in->o[1] = -py;
  in->o[2] = -c->fd;
  double q[3];
  double area = rtf_pupil_sample(c->pupil, in->o[0], in->o[1], u[0], u[1], q);
  if (!(area > 0)) return 0;
  double l2 = 0;
  for (int i = 0; i < 3; i++) {
    in->d[i] = q[i] - in->o[i];
    l2 += in->d[i] * in->d[i];
  }
  double l = sqrt(l2);
  for (int i = 0; i < 3; i++) in->d[i] /= l;
  return area;
}

/* Weight and world ray of a mapped lens-camera ray. */
static double lens_out(const rtf_camera *c, const rtf_ray *in, double area, const rtf_ray *out,
                       double o[3], double d[3]) {
  double D = c->m->aperture_z + c->fd, ct = in->d[2];
  double w = ct * ct * ct * ct * area / (D * D);
  /* lens coordinates (z from the sensor-side vertex) to camera space (origin
   * at the film), in scene units */
  double pc[3] = {out->o[0] * c->units, out->o[1] * c->units, (out->o[2] + c->fd) * c->units};
  to_world(c->wfc, pc, out->d, o, d);
  return w;
}

double rtf_camera_ray(const rtf_camera *c, const double raster[2], const double u[2], double o[3],
                      double d[3]) {
  if (c->kind == CAM_PERSPECTIVE) {
    double fx = raster[0] / (double)c->film.xres, fy = raster[1] / (double)c->film.yres;
    /* screen y is up, raster y down (pbrt's raster-from-screen) */
    double sx = c->sx0 + fx * (c->sx1 - c->sx0), sy = c->sy1 - fy * (c->sy1 - c->sy0);
    double pc[3] = {0, 0, 0}, dc[3] = {sx * c->tanhalf, sy * c->tanhalf, 1};
    to_world(c->wfc, pc, dc, o, d);
    return 1;
  }
  rtf_ray in, out;
  double area = lens_in(c, raster, u, &in);
  if (!(area > 0)) return 0;
  if (!c->m->map(c->m->ctx, &in, &out)) return 0;
  return lens_out(c, &in, area, &out, o, d);
}

/* Workspace of rtf_camera_rays: film-side and scene-side rays (12 arrays),
 * the areas, the pass flags, and the batch mapper's own. */
size_t rtf_camera_workspace(const rtf_camera *c) {
  return c->kind == CAM_LENS && c->has_batch ? 14 * (size_t)RTF_MAPPER_BATCH + c->batch.workspace : 0;
}

void rtf_camera_rays(const rtf_camera *c, size_t n, const double *raster, const double *u,
                     double *o, double *d, double *w, double *ws) {
  if (c->kind != CAM_LENS || !c->has_batch) {
    for (size_t i = 0; i < n; i++) w[i] = rtf_camera_ray(c, raster + 2 * i, u + 2 * i, o + 3 * i, d + 3 * i);
    return;
  }
  enum { B = RTF_MAPPER_BATCH };
  double *a[12];
  for (int k = 0; k < 12; k++) a[k] = ws + (size_t)k * B;
  double *area = ws + 12 * (size_t)B;
  uint8_t *pass = (uint8_t *)(ws + 13 * (size_t)B);
  double *mws = ws + 14 * (size_t)B;
  for (size_t i0 = 0; i0 < n; i0 += B) {
    const size_t m = n - i0 < B ? n - i0 : B;
    for (size_t i = 0; i < m; i++) {
      rtf_ray in;
      area[i] = lens_in(c, raster + 2 * (i0 + i), u + 2 * (i0 + i), &in);
      if (!(area[i] > 0)) in = (rtf_ray){{0, 0, -c->fd}, {0, 0, 1}}; /* mapped, not used */
      for (int k = 0; k < 3; k++) a[k][i] = in.o[k], a[3 + k][i] = in.d[k];
    }
    rtf_raybatch bi = {m, a[0], a[1], a[2], a[3], a[4], a[5]};
    rtf_raybatch bo = {m, a[6], a[7], a[8], a[9], a[10], a[11]};
    c->batch.map(c->batch.ctx, &bi, &bo, pass, mws);
    for (size_t i = 0; i < m; i++) {
      const size_t q = i0 + i;
      if (!(area[i] > 0) || !pass[i]) {
        w[q] = 0;
        continue;
      }
      rtf_ray in = {{a[0][i], a[1][i], a[2][i]}, {a[3][i], a[4][i], a[5][i]}};
      rtf_ray out = {{a[6][i], a[7][i], a[8][i]}, {a[9][i], a[10][i], a[11][i]}};
      w[q] = lens_out(c, &in, area[i], &out, o + 3 * q, d + 3 * q);
    }
  }
}

int rtf_camera_focus_lens(const rtf_lens *L, double wl, double focus_mm, double *film,
                          rtf_error *err) {
  double fd = L->image_distance > 0 ? L->image_distance : 50;
  for (int k = 0; k < 100; k++) {
    double obj = focus_mm - fd - L->thickness;
    if (!(obj > 0))
      return rtf_error_set(err, RTF_EINVAL, "focus distance %g mm from the film lies inside the lens",
                           focus_mm);
    double nfd;
    int st = rtf_lens_focus(L, wl, obj, &nfd, err);
    if (st) return st;
    int done = fabs(nfd - fd) < 1e-12 * (1 + fd);
    fd = nfd;
    if (done) break;
  }
  *film = fd;
  return RTF_OK;
}
