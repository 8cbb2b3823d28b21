/* dirparam.c: direction parametrisations (dirparam.h). Invariant: unproject
 * of project is the identity on unit vectors (to rounding), and every
 * direction handed back is a unit vector. */
#include "dirparam.h"
#include "alloc.h"

#include <jansson.h>

#include <math.h>
#include <stdio.h>
#include <string.h>

static const char *names[] = {"cartesian", "stereographic", "equal-area"};

const char *rtf_dirparam_name(int p) {
  return p >= 0 && p < (int)(sizeof names / sizeof *names) ? names[p] : NULL;
}

int rtf_dirparam_parse(const char *s, int *p, rtf_error *err) {
  for (int k = 0; k < (int)(sizeof names / sizeof *names); k++)
    if (s && !strcmp(s, names[k])) {
      *p = k;
      return RTF_OK;
    }
  return rtf_error_set(err, RTF_EINVAL, "direction parametrisation '%s' is not cartesian, "
                       "stereographic or equal-area", s ? s : "(null)");
}

void rtf_dirparam_project(int p, double dx, double dy, double dz, double *u, double *v) {
  double k = 1;
  if (p == RTF_DIRPARAM_STEREO) k = 1 / (1 + dz);
  else if (p == RTF_DIRPARAM_EQUALAREA) k = sqrt(2 / (1 + dz));
  *u = k * dx;
  *v = k * dy;
}

int rtf_dirparam_unproject(int p, double u, double v, double d[3]) {
  double s = u * u + v * v;
  if (p == RTF_DIRPARAM_STEREO) {
    double k = 1 / (1 + s);
    d[0] = 2 * u * k;
    d[1] = 2 * v * k;
    d[2] = (1 - s) * k;
    return isfinite(s);
  }
  if (p == RTF_DIRPARAM_EQUALAREA) {
    double q = 1 - 0.25 * s, f = sqrt(fabs(q));
    d[0] = f * u;
    d[1] = f * v;
    d[2] = 1 - 0.5 * s;
    return q >= 0;
  }
  d[0] = u;
  d[1] = v;
  d[2] = sqrt(fabs(1 - s));
  return s <= 1;
}

struct rtf_dirmodel {
  int param;
  size_t nwl;
  rtf_poly *poly;      /* 2 per wavelength */
  rtf_polyeval **ev;   /* one per wavelength, outputs u, v */
};

void rtf_dirmodel_free(rtf_dirmodel *dm) {
  if (!dm) return;
  for (size_t i = 0; i < dm->nwl; i++) {
    if (dm->ev) rtf_polyeval_free(dm->ev[i]);
    if (dm->poly) {
      rtf_poly_free(&dm->poly[2 * i]);
      rtf_poly_free(&dm->poly[2 * i + 1]);
    }
  }
  rtf_free(dm->ev);
  rtf_free(dm->poly);
  rtf_free(dm);
}

int rtf_dirmodel_new(int param, size_t nwl, const rtf_poly *polys, rtf_dirmodel **out,
                     rtf_error *err) {
  *out = NULL;
  if (param != RTF_DIRPARAM_STEREO && param != RTF_DIRPARAM_EQUALAREA)
    return rtf_error_set(err, RTF_EINVAL, "direction model: parametrisation %d is not stereographic "
                         "or equal-area", param);
  if (nwl == 0) return rtf_error_set(err, RTF_EINVAL, "direction model: no wavelength");
  rtf_dirmodel *dm = rtf_calloc(1, sizeof *dm);
  if (!dm) return rtf_error_set(err, RTF_ENOMEM, "direction model: out of memory");
  dm->param = param;
  dm->nwl = nwl;
  dm->poly = rtf_calloc(2 * nwl, sizeof *dm->poly);
  dm->ev = rtf_calloc(nwl, sizeof *dm->ev);
  int st = dm->poly && dm->ev ? RTF_OK : rtf_error_set(err, RTF_ENOMEM, "direction model: out of memory");
  for (size_t i = 0; i < nwl && !st; i++) {
    for (int k = 0; k < 2 && !st; k++)
      st = rtf_poly_init(&dm->poly[2 * i + k], &polys[2 * i + k].terms, polys[2 * i + k].coeff, err);
    const rtf_poly *pp[2] = {&dm->poly[2 * i], &dm->poly[2 * i + 1]};
    if (!st) st = rtf_polyeval_new(pp, 2, &dm->ev[i], err);
  }
  if (st) {
    rtf_dirmodel_free(dm);
    return st;
  }
  *out = dm;
  return RTF_OK;
}

int rtf_dirmodel_param(const rtf_dirmodel *dm) { return dm ? dm->param : RTF_DIRPARAM_CARTESIAN; }

const rtf_poly *rtf_dirmodel_poly(const rtf_dirmodel *dm, size_t wl, int k) {
  return &dm->poly[2 * wl + (k ? 1 : 0)];
}

/* ---- JSON: polynomials in the form of pbrt-v4's "poly" entries ---- */

static json_t *poly_json(const rtf_poly *p, const char *name) {
  json_t *o = json_object(), *c = json_array(), *a = json_array(), *b = json_array(), *d = json_array();
  int bad = !o || !c || !a || !b || !d;
  for (size_t i = 0; i < p->terms.n && !bad; i++)
    bad = json_array_append_new(c, json_real(p->coeff[i])) ||
          json_array_append_new(a, json_integer(p->terms.a[i])) ||
          json_array_append_new(b, json_integer(p->terms.b[i])) ||
          json_array_append_new(d, json_integer(p->terms.c[i]));
  if (!bad)
    bad = json_object_set_new(o, "outputname", json_string(name)) || json_object_set(o, "coeff", c) ||
          json_object_set(o, "termr", a) || json_object_set(o, "termdx", b) ||
          json_object_set(o, "termdy", d);
  json_decref(c);
  json_decref(a);
  json_decref(b);
  json_decref(d);
  if (bad) {
    json_decref(o);
    return NULL;
  }
  return o;
}

json_t *rtf_dirmodel_to_json(const rtf_dirmodel *dm, const double *wl_nm) {
  json_t *o = json_object(), *arr = json_array();
  int bad = !o || !arr || json_object_set_new(o, "parametrisation", json_string(names[dm->param]));
  for (size_t i = 0; i < dm->nwl && !bad; i++) {
    json_t *w = json_object(), *ps = json_array();
    bad = !w || !ps || json_object_set_new(w, "wavelength_nm", json_real(wl_nm[i])) ||
          json_array_append_new(ps, poly_json(&dm->poly[2 * i], "outu")) ||
          json_array_append_new(ps, poly_json(&dm->poly[2 * i + 1], "outv")) ||
          json_object_set(w, "poly", ps) || json_array_append(arr, w);
    json_decref(ps);
    json_decref(w);
  }
  if (!bad) bad = json_object_set(o, "polynomials", arr);
  json_decref(arr);
  if (bad) {
    json_decref(o);
    return NULL;
  }
  return o;
}

static int parse_poly(const json_t *p, const char *path, const char *want, rtf_poly *poly,
                      rtf_error *err) {
  static const char *keys[4] = {"coeff", "termr", "termdx", "termdy"};
  const json_t *name = json_object_get(p, "outputname");
  if (!json_is_string(name) || strcmp(json_string_value(name), want))
    return rtf_error_set(err, RTF_EPARSE, "%s.outputname: expected \"%s\"", path, want);
  const json_t *arr[4];
  size_t n = 0;
  for (int k = 0; k < 4; k++) {
    arr[k] = json_object_get(p, keys[k]);
    if (!json_is_array(arr[k]))
      return rtf_error_set(err, RTF_EPARSE, "%s.%s: missing or not an array", path, keys[k]);
    if (k == 0) n = json_array_size(arr[0]);
    else if (json_array_size(arr[k]) != n)
      return rtf_error_set(err, RTF_EPARSE, "%s.%s: %zu entries, coeff has %zu", path, keys[k],
                           json_array_size(arr[k]), n);
  }
  int *e = rtf_malloc_array(3 * (n ? n : 1), sizeof *e);
  double *c = rtf_malloc_array(n ? n : 1, sizeof *c);
  int st = e && c ? RTF_OK : rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", path);
  for (size_t i = 0; i < n && !st; i++) {
    const json_t *v = json_array_get(arr[0], i);
    if (!json_is_number(v) || !isfinite(c[i] = json_number_value(v)))
      st = rtf_error_set(err, RTF_EPARSE, "%s.coeff[%zu]: not a finite number", path, i);
    for (int k = 1; k < 4 && !st; k++) {
      const json_t *x = json_array_get(arr[k], i);
      json_int_t xi = json_is_integer(x) ? json_integer_value(x) : -1;
      if (xi < 0 || xi > RTF_POLY_MAX_DEGREE)
        st = rtf_error_set(err, RTF_EPARSE, "%s.%s[%zu]: not an exponent 0..%d", path, keys[k], i,
                           RTF_POLY_MAX_DEGREE);
      else e[(k - 1) * n + i] = (int)xi;
    }
  }
  rtf_terms t = {0};
  if (!st) st = rtf_terms_list(n, e, e + n, e + 2 * n, &t, err);
  if (!st) st = rtf_poly_init(poly, &t, c, err);
  if (st && st != RTF_ENOMEM) {
    st = rtf_error_prefix(err, RTF_EPARSE, "%s", path);
  }
  rtf_terms_free(&t);
  rtf_free(e);
  rtf_free(c);
  return st;
}

int rtf_dirmodel_from_json(const json_t *ext, size_t nwl, const double *wl_nm, rtf_dirmodel **out,
                           rtf_error *err) {
  *out = NULL;
  const json_t *d = ext ? json_object_get(ext, "direction") : NULL;
  if (!d) return RTF_OK;
  const char *P = "raytransfer.direction";
  const json_t *pn = json_object_get(d, "parametrisation");
  int param;
  if (!json_is_string(pn) || rtf_dirparam_parse(json_string_value(pn), &param, NULL))
    return rtf_error_set(err, RTF_EPARSE, "%s.parametrisation: expected \"cartesian\", "
                         "\"stereographic\" or \"equal-area\"", P);
  if (param == RTF_DIRPARAM_CARTESIAN) return RTF_OK;
  const json_t *ps = json_object_get(d, "polynomials");
  if (!json_is_array(ps) || json_array_size(ps) != nwl)
    return rtf_error_set(err, RTF_EPARSE, "%s.polynomials: expected an array of %zu wavelengths", P, nwl);
  rtf_poly *polys = rtf_calloc(2 * nwl, sizeof *polys);
  if (!polys) return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", P);
  int st = RTF_OK;
  for (size_t i = 0; i < nwl && !st; i++) {
    const json_t *w = json_array_get(ps, i), *wn = json_object_get(w, "wavelength_nm");
    const json_t *pl = json_object_get(w, "poly");
    char path[96];
    if (!json_is_number(wn) || json_number_value(wn) != wl_nm[i])
      st = rtf_error_set(err, RTF_EPARSE, "%s.polynomials[%zu].wavelength_nm: expected %.17g, the "
                         "file's polynomials[%zu]", P, i, wl_nm[i], i);
    else if (!json_is_array(pl) || json_array_size(pl) != 2)
      st = rtf_error_set(err, RTF_EPARSE, "%s.polynomials[%zu].poly: expected [outu, outv]", P, i);
    for (int k = 0; k < 2 && !st; k++) {
      snprintf(path, sizeof path, "%s.polynomials[%zu].poly[%d]", P, i, k);
      st = parse_poly(json_array_get(pl, (size_t)k), path, k ? "outv" : "outu", &polys[2 * i + k], err);
    }
  }
  if (!st) st = rtf_dirmodel_new(param, nwl, polys, out, err);
  for (size_t i = 0; i < 2 * nwl; i++) rtf_poly_free(&polys[i]);
  rtf_free(polys);
  return st;
}

int rtf_dirmodel_eval(const rtf_dirmodel *dm, size_t wl, double y, double dx, double dy, double d[3]) {
  double uv[2];
  rtf_polyeval_one(dm->ev[wl], y, dx, dy, uv);
  return rtf_dirparam_unproject(dm->param, uv[0], uv[1], d);
}

void rtf_dirmodel_eval_batch(const rtf_dirmodel *dm, size_t wl, size_t n, const double *y,
                             const double *dx, const double *dy, double *ou, double *ov, double *oz,
                             double *ok) {
  double *const outs[2] = {ou, ov};
  rtf_polyeval_batch(dm->ev[wl], n, y, dx, dy, outs);
  for (size_t i = 0; i < n; i++) {
    double d[3];
    ok[i] = rtf_dirparam_unproject(dm->param, ou[i], ov[i], d) ? 1.0 : 0.0;
    ou[i] = d[0];
    ov[i] = d[1];
    oz[i] = d[2];
  }
}
