/* pbrtview.c: a raytransfer file evaluated as pbrt-v4's raytransfer camera
 * evaluates it (see pbrtview.h for the rules and their source), and the
 * choice of the ray-pass function written under the key that camera reads.
 * All arithmetic of the view is in float, operation for operation as the
 * camera's code does it (no fused multiply-adds: this file is built without
 * contraction, as C11 mode asks). */
#include "pbrtview.h"

#include <jansson.h>

#include "alloc.h"
#include "fileio.h"
#include "metrics.h"
#include "rng.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

enum { PV_ELLIPSE, PV_CIRCLES };

typedef struct pv_poly {
  size_t n;
  float *coeff, *tr, *tu, *tv;
} pv_poly;

typedef struct pv_wl {
  float wavelength_nm;
  int npoly; /* 5, or 6 with useDZpolynomial */
  pv_poly poly[6];
  int method;
  size_t nrp;
  /* ellipse: pos, rx, ry, cx, cy; circles: a = radii, b = sensitivities */
  float *pos, *rx, *ry, *cx, *cy;
  float plane; /* intersectPlaneDistance, m */
} pv_wl;

struct rtf_pbrtview {
  float thickness, planeoffsetinput, planeoffsetoutput; /* m */
  int use_dz;
  size_t nwl;
  pv_wl *wl;
};

static void poly_free(pv_poly *p) {
  rtf_free(p->coeff);
  rtf_free(p->tr);
  rtf_free(p->tu);
  rtf_free(p->tv);
  memset(p, 0, sizeof *p);
}

void rtf_pbrtview_free(rtf_pbrtview *v) {
  if (!v) return;
  for (size_t i = 0; i < v->nwl; i++) {
    pv_wl *w = &v->wl[i];
    for (int k = 0; k < 6; k++) poly_free(&w->poly[k]);
    rtf_free(w->pos);
    rtf_free(w->rx);
    rtf_free(w->ry);
    rtf_free(w->cx);
    rtf_free(w->cy);
  }
  rtf_free(v->wl);
  rtf_free(v);
}

/* pbrt-v4's array reader: a missing key (JSON null) is an empty list; an
 * array must hold numbers only; anything else makes its JSON library throw
 * (the camera cannot be created). */
static int pv_terms(const json_t *o, const char *key, const char *path, float **out, size_t *n,
                    rtf_error *err) {
  *out = NULL;
  *n = 0;
  const json_t *a = json_object_get(o, key);
  if (!a || json_is_null(a)) return RTF_OK;
  if (!json_is_array(a))
    return rtf_error_set(err, RTF_EPARSE, "%s.%s: not an array (pbrt-v4 indexes it as one and "
                         "stops)", path, key);
  size_t len = json_array_size(a);
  *out = rtf_malloc_array(len ? len : 1, sizeof **out);
  if (!*out) return rtf_error_set(err, RTF_ENOMEM, "out of memory");
  for (size_t i = 0; i < len; i++) {
    const json_t *x = json_array_get(a, i);
    if (!json_is_number(x)) {
      rtf_free(*out);
      *out = NULL;
      return rtf_error_set(err, RTF_EPARSE, "%s.%s[%zu]: not a number (pbrt-v4 stops)", path, key, i);
    }
    (*out)[i] = (float)json_number_value(x);
  }
  *n = len;
  return RTF_OK;
}

static int pv_number(const json_t *o, const char *key, const char *path, float *v, rtf_error *err) {
  const json_t *x = json_object_get(o, key);
  if (!json_is_number(x))
    return rtf_error_set(err, RTF_EPARSE, "%s.%s: missing or not a number (pbrt-v4 stops)", path, key);
  *v = (float)json_number_value(x);
  return RTF_OK;
}

static int pv_raypass(const json_t *rp, const char *path, pv_wl *w, rtf_error *err) {
  const float mm = 0.001f;
  const json_t *method = json_object_get(rp, "method");
  if (!json_is_object(rp) || !json_is_string(method))
    return rtf_error_set(err, RTF_EPARSE, "%s: no ray-pass \"method\" string (pbrt-v4 stops)", path);
  const char *m = json_string_value(method);
  int st;
  size_t n[5];
  if (!strcmp(m, "minimalellipse")) {
    w->method = PV_ELLIPSE;
    static const char *keys[5] = {"positions", "radiiX", "radiiY", "centersX", "centersY"};
    float **dst[5] = {&w->pos, &w->rx, &w->ry, &w->cx, &w->cy};
    for (int k = 0; k < 5; k++)
      if ((st = pv_terms(rp, keys[k], path, dst[k], &n[k], err))) return st;
    for (int k = 1; k < 5; k++)
      if (n[k] < n[0])
        return rtf_error_set(err, RTF_EPARSE, "%s: %s has %zu entries for %zu positions (pbrt-v4 "
                             "reads past its end)", path, keys[k], n[k], n[0]);
    w->nrp = n[0];
    if ((st = pv_number(rp, "intersectPlaneDistance", path, &w->plane, err))) return st;
    w->plane = mm * w->plane;
    for (size_t i = 0; i < w->nrp; i++) {
      w->pos[i] = mm * w->pos[i];
      w->rx[i] = mm * w->rx[i];
      w->ry[i] = mm * w->ry[i];
      w->cx[i] = mm * w->cx[i];
      w->cy[i] = mm * w->cy[i];
    }
  } else if (!strcmp(m, "circles")) {
    w->method = PV_CIRCLES;
    if ((st = pv_terms(rp, "radii", path, &w->pos, &n[0], err)) ||
        (st = pv_terms(rp, "sensitivities", path, &w->rx, &n[1], err)))
      return st;
    if (n[1] < n[0])
      return rtf_error_set(err, RTF_EPARSE, "%s: %zu sensitivities for %zu radii (pbrt-v4 reads "
                           "past the end)", path, n[1], n[0]);
    w->nrp = n[0];
    if ((st = pv_number(rp, "intersectPlaneDistance", path, &w->plane, err))) return st;
    w->plane = mm * w->plane;
    for (size_t i = 0; i < w->nrp; i++) {
      w->pos[i] = mm * w->pos[i];
      w->rx[i] = 1.0f * w->rx[i];
    }
  } else {
    return rtf_error_set(err, RTF_EPARSE, "%s.method: \"%s\" is not a ray-pass method pbrt-v4 "
                         "knows (minimalellipse, circles): it cannot load the file", path, m);
  }
  return RTF_OK;
}

static int pv_poly_read(const json_t *jp, const char *path, pv_poly *p, rtf_error *err) {
  static const char *keys[4] = {"termr", "termdx", "termdy", "coeff"};
  float **dst[4] = {&p->tr, &p->tu, &p->tv, &p->coeff};
  size_t n[4];
  poly_free(p);
  for (int k = 0; k < 4; k++) {
    int st = pv_terms(jp, keys[k], path, dst[k], &n[k], err);
    if (st) return st;
  }
  for (int k = 1; k < 4; k++)
    if (n[k] < n[0])
      return rtf_error_set(err, RTF_EPARSE, "%s: %s has %zu entries for %zu in termr (pbrt-v4 "
                           "reads past its end)", path, keys[k], n[k], n[0]);
  p->n = n[0];
  return RTF_OK;
}

int rtf_pbrtview_from_json(const json_t *root, const char *src, rtf_pbrtview **vp, rtf_error *err) {
  *vp = NULL;
  if (!src) src = "model";
  if (!json_is_object(root))
    return rtf_error_set(err, RTF_EPARSE, "%s: top level is not a JSON object", src);
  rtf_pbrtview *v = rtf_calloc(1, sizeof *v);
  if (!v) return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
  const float mm = 0.001f;
  static const char *lk[3] = {"thickness", "planeoffsetinput", "planeoffsetoutput"};
  float *ld[3] = {&v->thickness, &v->planeoffsetinput, &v->planeoffsetoutput};
  for (int k = 0; k < 3; k++) {
    const json_t *x = json_object_get(root, lk[k]);
    *ld[k] = json_is_number(x) ? (float)json_number_value(x) * mm : 0;
  }
  /* Only a JSON boolean counts; pbrt-v4 swallows the conversion error. */
  v->use_dz = json_is_true(json_object_get(root, "useDZpolynomial"));
  const json_t *pl = json_object_get(root, "polynomials");
  int st = RTF_OK;
  char path[160];
  if (!json_is_array(pl) || json_array_size(pl) == 0) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: \"polynomials\" missing, empty or not an array "
                       "(pbrt-v4 stops)", src);
    goto fail;
  }
  v->nwl = json_array_size(pl);
  if (!(v->wl = rtf_calloc(v->nwl, sizeof *v->wl))) {
    st = rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
    goto fail;
  }
  for (size_t i = 0; i < v->nwl; i++) {
    const json_t *sp = json_array_get(pl, i);
    pv_wl *w = &v->wl[i];
    w->npoly = v->use_dz ? 6 : 5;
    snprintf(path, sizeof path, "%s: polynomials[%zu]", src, i);
    if (!json_is_object(sp)) {
      st = rtf_error_set(err, RTF_EPARSE, "%s: not an object (pbrt-v4 stops)", path);
      goto fail;
    }
    if ((st = pv_number(sp, "wavelength_nm", path, &w->wavelength_nm, err))) goto fail;
    const json_t *rp = json_object_get(sp, "raypass");
    const char *rkey = "raypass";
    if (!rp || json_is_null(rp)) {
      rp = json_object_get(sp, "passnopass");
      rkey = "passnopass";
    }
    char rpath[200];
    snprintf(rpath, sizeof rpath, "%s.%s", path, rkey);
    if (!rp || json_is_null(rp)) {
      st = rtf_error_set(err, RTF_EPARSE, "%s: no \"raypass\" (nor \"passnopass\"): pbrt-v4 "
                         "cannot load the file", path);
      goto fail;
    }
    if ((st = pv_raypass(rp, rpath, w, err))) goto fail;
    const json_t *jpoly = json_object_get(sp, "poly");
    if (!json_is_array(jpoly) || json_array_size(jpoly) == 0) {
      st = rtf_error_set(err, RTF_EPARSE, "%s.poly: missing, empty or not an array (pbrt-v4 stops)",
                         path);
      goto fail;
    }
    for (size_t j = 0; j < json_array_size(jpoly); j++) {
      const json_t *jp = json_array_get(jpoly, j);
      char pp[220];
      snprintf(pp, sizeof pp, "%s.poly[%zu]", path, j);
      const json_t *name = json_object_get(jp, "outputname");
      if (!json_is_string(name)) {
        st = rtf_error_set(err, RTF_EPARSE, "%s.outputname: missing or not a string (pbrt-v4 "
                           "stops)", pp);
        goto fail;
      }
      const char *s = json_string_value(name);
      int k = -1;
      if (!strcmp(s, "outx")) k = 0;
      else if (!strcmp(s, "outy")) k = 1;
      else if (!strcmp(s, "outz")) k = 2;
      else if (!strcmp(s, "outdx") || !strcmp(s, "outu")) k = 3;
      else if (!strcmp(s, "outdy") || !strcmp(s, "outv")) k = 4;
      else if (!strcmp(s, "outdz") || !strcmp(s, "outw")) {
        if (!v->use_dz) continue; /* skipped unless useDZpolynomial */
        k = 5;
      }
      if (k < 0) {
        st = rtf_error_set(err, RTF_EPARSE, "%s.outputname: \"%s\" is not an output pbrt-v4 knows",
                           pp, s);
        goto fail;
      }
      if ((st = pv_poly_read(jp, pp, &w->poly[k], err))) goto fail;
    }
  }
  *vp = v;
  return RTF_OK;
fail:
  rtf_pbrtview_free(v);
  return st;
}

int rtf_pbrtview_parse(const char *text, size_t len, const char *src, rtf_pbrtview **vp,
                       rtf_error *err) {
  *vp = NULL;
  if (!src) src = "model";
  json_error_t je;
  json_t *root = json_loadb(text, len, 0, &je);
  if (!root) return rtf_error_set(err, RTF_EPARSE, "%s:%d:%d: %s", src, je.line, je.column, je.text);
  int st = rtf_pbrtview_from_json(root, src, vp, err);
  json_decref(root);
  return st;
}

int rtf_pbrtview_load(const char *path, rtf_pbrtview **vp, rtf_error *err) {
  char *text;
  size_t len;
  *vp = NULL;
  int st = rtf_read_file(path, &text, &len, err);
  if (st) return st;
  st = rtf_pbrtview_parse(text, len, path, vp, err);
  rtf_free(text);
  return st;
}

int rtf_pbrtview_from_model(const rtf_model *m, rtf_pbrtview **vp, rtf_error *err) {
  json_t *root;
  *vp = NULL;
  int st = rtf_model_to_json(m, &root, err);
  if (st) return st;
  st = rtf_pbrtview_from_json(root, m->name, vp, err);
  json_decref(root);
  return st;
}

size_t rtf_pbrtview_nwavelengths(const rtf_pbrtview *v) { return v->nwl; }
double rtf_pbrtview_wavelength(const rtf_pbrtview *v, size_t i) { return v->wl[i].wavelength_nm; }

size_t rtf_pbrtview_wavelength_index(const rtf_pbrtview *v, double nm) {
  size_t best = 0;
  float fnm = (float)nm, minerr = INFINITY;
  for (size_t i = 0; i < v->nwl; i++) {
    float e = fabsf(v->wl[i].wavelength_nm - fnm);
    if (e < minerr) {
      minerr = e;
      best = i;
    }
  }
  return best;
}

const char *rtf_pbrtview_raypass_method(const rtf_pbrtview *v, size_t i) {
  return v->wl[i].method == PV_ELLIPSE ? "minimalellipse" : "circles";
}

/* ---- the camera's arithmetic ---- */

typedef struct f3 {
  float x, y, z;
} f3;

static const float PV_PI = 3.14159265358979323846f;

/* pbrt's gamma(n) for float: n eps / (1 - n eps), eps half the float epsilon. */
static float pv_gamma(int n) {
  const float e = FLT_EPSILON * 0.5f;
  return (n * e) / (1 - n * e);
}

/* A rotation by `deg` degrees about +z applied to a ray as pbrt's Transform
 * does: the origin with its rounding bound, then moved along the direction
 * to the edge of that bound. */
static void pv_rotate(float deg, f3 *o, f3 *d) {
  float th = (PV_PI / 180) * deg;
  float s = sinf(th), c = cosf(th);
  /* Rotate(sin, cos, (0, 0, 1)): rows (c, -s, 0), (s, c, 0), (0, 0, 1). */
  float m00 = c, m01 = 0 - s, m10 = s, m11 = c;
  f3 p = {m00 * o->x + m01 * o->y + 0.0f * o->z + 0.0f, m10 * o->x + m11 * o->y + 0.0f * o->z + 0.0f,
          0.0f * o->x + 0.0f * o->y + 1.0f * o->z + 0.0f};
  f3 e = {pv_gamma(3) * (fabsf(m00 * o->x) + fabsf(m01 * o->y) + fabsf(0.0f * o->z) + 0.0f),
          pv_gamma(3) * (fabsf(m10 * o->x) + fabsf(m11 * o->y) + fabsf(0.0f * o->z) + 0.0f),
          pv_gamma(3) * (fabsf(0.0f * o->x) + fabsf(0.0f * o->y) + fabsf(1.0f * o->z) + 0.0f)};
  f3 q = {m00 * d->x + m01 * d->y + 0.0f * d->z, m10 * d->x + m11 * d->y + 0.0f * d->z,
          0.0f * d->x + 0.0f * d->y + 1.0f * d->z};
  float l2 = q.x * q.x + q.y * q.y + q.z * q.z;
  if (l2 > 0) {
    float dt = (fabsf(q.x) * e.x + fabsf(q.y) * e.y + fabsf(q.z) * e.z) / l2;
    p.x = p.x + q.x * dt;
    p.y = p.y + q.y * dt;
    p.z = p.z + q.z * dt;
  }
  *o = p;
  *d = q;
}

static float pv_power(float x, float p) {
  float t = 1;
  for (int i = 0; i < p; i++) t = t * x;
  return t;
}

static float pv_eval(const pv_poly *p, float rho, float dx, float dy) {
  float res = 0;
  for (size_t i = 0; i < p->n; i++)
    res += (pv_power(rho * 1000, p->tr[i]) * pv_power(dx, p->tu[i]) * pv_power(dy, p->tv[i])) *
           p->coeff[i];
  return res;
}

static int pv_pass(const pv_wl *w, const f3 *o, const f3 *d) {
  float off = o->y, alpha = w->plane / d->z;
  float px = o->x + alpha * d->x, py = o->y + alpha * d->y;
  if (w->method == PV_CIRCLES) {
    float x2 = px * px;
    for (size_t i = 0; i < w->nrp; i++) {
      float dy = py - off * w->rx[i];
      if (sqrtf(x2 + dy * dy) >= w->pos[i]) return 0;
    }
    return 1;
  }
  /* first position >= the height; none: vignetted */
  size_t k = 0;
  while (k < w->nrp && !(w->pos[k] >= off)) k++;
  if (k == w->nrp) return 0;
  float rx, ry, cx, cy;
  if (k == 0) {
    rx = w->rx[0];
    ry = w->ry[0];
    cx = w->cx[0];
    cy = w->cy[0];
  } else {
    float t = (off - w->pos[k - 1]) / (w->pos[k] - w->pos[k - 1]);
    rx = (1 - t) * w->rx[k - 1] + t * w->rx[k];
    ry = (1 - t) * w->ry[k - 1] + t * w->ry[k];
    cx = (1 - t) * w->cx[k - 1] + t * w->cx[k];
    cy = (1 - t) * w->cy[k - 1] + t * w->cy[k];
  }
  float ex = (px - cx) * (px - cx), ey = (py - cy) * (py - cy);
  return ex / (rx * rx) + ey / (ry * ry) <= 1;
}

int rtf_pbrtview_apply(const rtf_pbrtview *v, size_t wi, const rtf_ray *in, rtf_ray *out,
                       int *problematic) {
  const pv_wl *w = &v->wl[wi];
  if (problematic) *problematic = 0;
  if (!(in->d[2] > 0)) return RTF_MODEL_BACKWARD;
  /* The ray on the input plane (double), then in pbrt's units. */
  double zin = -(double)v->planeoffsetinput * 1000, t = (zin - in->o[2]) / in->d[2];
  f3 o = {(float)((in->o[0] + t * in->d[0]) * 1e-3), (float)((in->o[1] + t * in->d[1]) * 1e-3),
          (float)(zin * 1e-3)};
  f3 d = {(float)in->d[0], (float)in->d[1], (float)in->d[2]};
  float rho = sqrtf(o.x * o.x + o.y * o.y);
  float deg = (180 / PV_PI) * atan2f(o.y, o.x);
  pv_rotate(90 - deg, &o, &d);
  if (!pv_pass(w, &o, &d)) return RTF_MODEL_VIGNETTED;
  float len = sqrtf(d.x * d.x + d.y * d.y + d.z * d.z);
  f3 u = {d.x / len, d.y / len, d.z / len};
  float x = pv_eval(&w->poly[0], rho, u.x, u.y) * 0.001f;
  float y = pv_eval(&w->poly[1], rho, u.x, u.y) * 0.001f;
  float z = pv_eval(&w->poly[2], rho, u.x, u.y) * 0.001f;
  float odx = pv_eval(&w->poly[3], rho, u.x, u.y);
  float ody = pv_eval(&w->poly[4], rho, u.x, u.y);
  float odz;
  if (w->npoly == 6) {
    odz = pv_eval(&w->poly[5], rho, u.x, u.y);
    float sign = 1;
    if (odz < 0) sign = -1;
    odz = sign * sqrtf(fabsf(1 - odx * odx - ody * ody));
  } else {
    odz = sqrtf(fabsf(1 - odx * odx - ody * ody));
  }
  if (problematic && 1 - odx * odx - ody * ody < 0) *problematic = 1;
  f3 po = {x, y, v->thickness + z}, pd = {odx, ody, odz};
  pv_rotate(deg - 90, &po, &pd);
  /* The camera normalises the direction before handing the ray on. */
  float l = sqrtf(pd.x * pd.x + pd.y * pd.y + pd.z * pd.z);
  out->o[0] = 1000.0 * po.x;
  out->o[1] = 1000.0 * po.y;
  out->o[2] = 1000.0 * po.z;
  out->d[0] = pd.x / l;
  out->d[1] = pd.y / l;
  out->d[2] = pd.z / l;
  return RTF_MODEL_PASS;
}

static int pv_map(const void *ctx, const rtf_ray *in, rtf_ray *out) {
  const rtf_pbrtview_mapper_ctx *c = ctx;
  return rtf_pbrtview_apply(c->view, c->wl, in, out, NULL) == RTF_MODEL_PASS;
}

void rtf_pbrtview_mapper(rtf_pbrtview_mapper_ctx *ctx, rtf_mapper *m) {
  ctx->planeoffsetinput = 1000.0 * ctx->view->planeoffsetinput;
  m->map = pv_map;
  m->ctx = ctx;
  m->batch = (rtf_mapper_batch){0}; /* ray by ray */
  m->input_z = -ctx->planeoffsetinput;
  m->aperture_z = -ctx->planeoffsetinput;
  m->aperture_radius = INFINITY;
}

/* ---- rtf's view against pbrt's ---- */

int rtf_pbrtview_compare(const rtf_model *m, const rtf_pbrtview *v, size_t wi, size_t n,
                         uint64_t seed, double hmax_opt, rtf_pbrt_compare *res, rtf_error *err) {
  memset(res, 0, sizeof *res);
  if (wi >= m->nwl || wi >= v->nwl)
    return rtf_error_set(err, RTF_EINVAL, "compare: wavelength index %zu of %zu", wi, m->nwl);
  const rtf_model_domain *dm = &m->domain;
  const rtf_raypass *rp = m->wl[wi].raypass;
  int have_domain = isfinite(dm->max_height) && isfinite(dm->dx[0]) && isfinite(dm->dx[1]) &&
                    isfinite(dm->dy[0]) && isfinite(dm->dy[1]);
  double H = dm->max_height;
  if (!have_domain) {
    H = hmax_opt > 0 ? hmax_opt : rp ? rtf_raypass_max_height(rp) : NAN;
    if (rp && !isfinite(H)) {
      /* Circles extrapolate: up to where nothing passes any more (0.1 mm
       * steps, at most 1 m). */
      double box[4];
      for (double h = 0; h <= 1000 && rtf_raypass_bounds(rp, h, box); h += 0.1) H = h;
    }
    if (!isfinite(H) || !rp)
      return rtf_error_set(err, RTF_EINVAL, "compare: model %s records no fitted domain and its "
                           "ray-pass function no last height: give the largest height", m->name);
  }
  rtf_rng g;
  rtf_rng_seed(&g, seed, 0);
  double p2 = 0, a2 = 0;
  const double zin = -m->planeoffsetinput;
  size_t tries = 0;
  for (size_t i = 0; i < n; i++) {
    if (++tries > 100 * n + 1000) break; /* nothing passes anywhere: stop drawing */
    double h = H * rtf_rng_uniform(&g), dx, dy, dz;
    if (have_domain) {
      dx = dm->dx[0] + (dm->dx[1] - dm->dx[0]) * rtf_rng_uniform(&g);
      dy = dm->dy[0] + (dm->dy[1] - dm->dy[0]) * rtf_rng_uniform(&g);
      double q = 1 - dx * dx - dy * dy;
      if (!(q > 0)) {
        i--;
        continue;
      }
      dz = sqrt(q);
    } else {
      double box[4];
      if (!rtf_raypass_bounds(rp, h, box)) {
        i--;
        continue;
      }
      double pd = rtf_raypass_plane_distance(rp), wx = box[1] - box[0], wy = box[3] - box[2];
      double px = box[0] - 0.05 * wx + 1.1 * wx * rtf_rng_uniform(&g);
      double py = box[2] - 0.05 * wy + 1.1 * wy * rtf_rng_uniform(&g);
      double l = sqrt(px * px + (py - h) * (py - h) + pd * pd);
      dx = px / l;
      dy = (py - h) / l;
      dz = pd / l;
    }
    /* A random azimuth: the two views rotate differently. */
    double phi = 2 * M_PI * rtf_rng_uniform(&g), c = cos(phi), s = sin(phi);
    rtf_ray in = {{-s * h, c * h, zin}, {c * dx - s * dy, s * dx + c * dy, dz}}, a, b;
    res->rays++;
    int sa = rtf_model_apply(m, wi, &in, &a);
    int prob = 0;
    int sb = rtf_pbrtview_apply(v, wi, &in, &b, &prob);
    res->problematic += prob;
    if (sa == RTF_MODEL_REFUSED) {
      res->refused++;
      continue;
    }
    int pa = sa == RTF_MODEL_PASS, pb = sb == RTF_MODEL_PASS;
    if (pa != pb) res->pass_differ++;
    res->rtf_only += pa && !pb;
    res->pbrt_only += pb && !pa;
    if (!(pa && pb)) continue;
    res->both_pass++;
    double p = rtf_metrics_landing_um(&a, &b);
    double ang = 1e3 * rtf_metrics_angle_mrad(a.d, b.d); /* urad */
    p2 += p * p;
    a2 += ang * ang;
    res->position_um_max = fmax(res->position_um_max, p);
    res->direction_urad_max = fmax(res->direction_urad_max, ang);
  }
  double nb = res->both_pass ? (double)res->both_pass : NAN;
  res->position_um_rms = sqrt(p2 / nb);
  res->direction_urad_rms = sqrt(a2 / nb);
  return RTF_OK;
}

/* ---- the raypass key ---- */

int rtf_raypass_pbrt_knows(const rtf_raypass *rp) {
  const rtf_raypass_method *m = rtf_raypass_method_of(rp);
  return m == &rtf_raypass_ellipse || m == &rtf_raypass_circles;
}

/* Minimal ellipses of what `rp` passes, asked on a G x G grid over its pass
 * region's box at each height. */
static int ellipses_of(const rtf_raypass *rp, const double *heights, size_t nh, rtf_raypass **out,
                       rtf_error *err) {
  enum { G = 64 };
  size_t cap = nh * G * G;
  double *r = rtf_malloc_array(cap, sizeof *r), *px = rtf_malloc_array(cap, sizeof *px),
         *py = rtf_malloc_array(cap, sizeof *py);
  uint8_t *pass = rtf_malloc_array(cap, 1), *cls = rtf_malloc_array(G * G, 1);
  size_t *hi = rtf_malloc_array(cap, sizeof *hi);
  double *qr = rtf_malloc_array(G * G, sizeof *qr), *qx = rtf_malloc_array(G * G, sizeof *qx),
         *qy = rtf_malloc_array(G * G, sizeof *qy);
  int st = RTF_OK;
  if (!r || !px || !py || !pass || !hi || !cls || !qr || !qx || !qy) {
    st = rtf_error_set(err, RTF_ENOMEM, "raypass for pbrt: out of memory");
    goto done;
  }
  size_t n = 0;
  for (size_t k = 0; k < nh; k++) {
    double box[4];
    if (!rtf_raypass_bounds(rp, heights[k], box)) continue;
    double wx = box[1] - box[0], wy = box[3] - box[2];
    /* a little beyond the box: its edges are where passing points end */
    double x0 = box[0] - 0.02 * wx, y0 = box[2] - 0.02 * wy, sx = 1.04 * wx / (G - 1),
           sy = 1.04 * wy / (G - 1);
    for (int i = 0; i < G; i++)
      for (int j = 0; j < G; j++) {
        qr[i * G + j] = heights[k];
        qx[i * G + j] = x0 + sx * i;
        qy[i * G + j] = y0 + sy * j;
      }
    rtf_raypass_classify_batch(rp, G * G, qr, qx, qy, cls);
    for (int q = 0; q < G * G; q++) {
      r[n] = heights[k];
      px[n] = qx[q];
      py[n] = qy[q];
      pass[n] = cls[q] == RTF_RAYPASS_PASS;
      hi[n] = k;
      n++;
    }
  }
  size_t npass = 0;
  for (size_t i = 0; i < n; i++) npass += pass[i];
  if (npass == 0) {
    /* Nothing passes anywhere: one ellipse below every height (pbrt-v4
     * finds no position >= r and vignettes every ray). */
    double pos = -1, zero = 0;
    st = rtf_raypass_ellipse_new(1, &pos, &zero, &zero, &zero, &zero,
                                 rtf_raypass_plane_distance(rp), out, err);
    goto done;
  }
  rtf_raypass_samples s = {.n = n, .r = r, .px = px, .py = py, .pass = pass, .height_index = hi,
                           .nheights = nh, .heights = heights,
                           .plane_distance = rtf_raypass_plane_distance(rp)};
  st = rtf_raypass_fit(&rtf_raypass_ellipse, &s, NULL, out, err);
  if (st) st = rtf_error_prefix(err, st, "raypass for pbrt");
done:
  rtf_free(r);
  rtf_free(px);
  rtf_free(py);
  rtf_free(pass);
  rtf_free(hi);
  rtf_free(cls);
  rtf_free(qr);
  rtf_free(qx);
  rtf_free(qy);
  return st;
}

const rtf_raypass *rtf_model_pbrt_raypass(const rtf_model *m, size_t wi) {
  const rtf_model_wl *w = &m->wl[wi];
  return w->pbrt_raypass ? w->pbrt_raypass : w->raypass;
}

int rtf_raypass_pbrt_standin(const rtf_raypass *rp, double max_height, rtf_raypass **out,
                             rtf_error *err) {
  *out = NULL;
  if (!rp) {
    /* Passes every ray pbrt-v4 can send: a circle of 1e9 mm about the axis. */
    double R = 1e9, s = 0;
    return rtf_raypass_circles_new(1, &R, &s, 1, out, err);
  }
  if (rtf_raypass_pbrt_knows(rp)) return RTF_OK;
  /* The representation's own heights when its JSON lists them. */
  json_t *j = NULL;
  int st = rtf_raypass_to_json(rp, &j, err);
  if (st) return st;
  json_t *pos = json_object_get(j, "positions");
  size_t nh = json_is_array(pos) ? json_array_size(pos) : 0;
  double *h = rtf_malloc_array(nh > 33 ? nh : 33, sizeof *h);
  if (!h) {
    json_decref(j);
    return rtf_error_set(err, RTF_ENOMEM, "raypass for pbrt: out of memory");
  }
  /* Its own heights, each gap split in SUB: the ellipses interpolate
   * linearly between their heights, the representation in its own way. */
  enum { SUB = 4 };
  double *h2 = nh ? rtf_malloc_array(SUB * nh, sizeof *h2) : NULL;
  int ok = nh > 0 && h2;
  for (size_t k = 0; k < nh && ok; k++) {
    json_t *x = json_array_get(pos, k);
    ok = json_is_number(x) && (k == 0 || json_number_value(x) > h[k - 1]);
    if (ok) h[k] = json_number_value(x);
  }
  json_decref(j);
  if (ok) {
    size_t n2 = 0;
    for (size_t k = 0; k < nh; k++) {
      if (k > 0)
        for (int q = 1; q < SUB; q++) h2[n2++] = h[k - 1] + (h[k] - h[k - 1]) * q / SUB;
      h2[n2++] = h[k];
    }
    rtf_free(h);
    h = h2;
    nh = n2;
  } else {
    rtf_free(h2);
  }
  if (!ok) {
    double H = rtf_raypass_max_height(rp);
    if (!isfinite(H)) H = max_height;
    if (!isfinite(H) || !(H > 0)) {
      rtf_free(h);
      return rtf_error_set(err, RTF_EINVAL, "raypass for pbrt: the %s function has no last height "
                           "and the model no fitted domain", rtf_raypass_method_name(rp));
    }
    nh = 33;
    for (size_t k = 0; k < nh; k++) h[k] = H * (double)k / (double)(nh - 1);
  }
  st = ellipses_of(rp, h, nh, out, err);
  rtf_free(h);
  return st;
}
