/* model.c: RTF models: pbrt-v4 raytransfer JSON in and out, and the one
 * function that applies a model to a ray. Invariant: every wavelength's
 * evaluator `ev` covers exactly the outputs marked present, in slot order. */
#include "model.h"
#include "alloc.h"
#include "fileio.h"
#include "pbrtview.h"
#include "registry.h"
#include "warn_impl.h"

#include <dlfcn.h>
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

static const char *out_keys[RTF_OUT_COUNT] = {"outx", "outy", "outz", "outdx", "outdy", "outdz"};

const char *rtf_model_output_key(int k) {
  return k >= 0 && k < RTF_OUT_COUNT ? out_keys[k] : "?";
}

static char *dupstr(const char *s) {
  if (!s) s = "";
  size_t n = strlen(s) + 1;
  char *d = rtf_malloc(n);
  if (d) memcpy(d, s, n);
  return d;
}

static void wl_free(rtf_model_wl *w) {
  for (int k = 0; k < RTF_OUT_COUNT; k++) rtf_poly_free(&w->poly[k]);
  rtf_raypass_free(w->raypass);
  rtf_raypass_free(w->pbrt_raypass);
  rtf_polyeval_free(w->ev);
  if (w->polylib) dlclose(w->polylib); /* rtf_model_compile's object */
  memset(w, 0, sizeof *w);
}

void rtf_model_free(rtf_model *m) {
  if (!m) return;
  for (size_t i = 0; i < m->nwl; i++) wl_free(&m->wl[i]);
  rtf_free(m->wl);
  rtf_free(m->name);
  rtf_free(m->description);
  json_decref(m->extension);
  rtf_dirmodel_free(m->dir);
  rtf_free(m->read_warnings);
  rtf_free(m);
}

size_t rtf_model_warnings(const rtf_model *m, char (*msgs)[RTF_ERROR_MSG_MAX], size_t max) {
  size_t k = 0;
  for (; k < m->nread_warnings && k < max; k++) memcpy(msgs[k], m->read_warnings[k], RTF_ERROR_MSG_MAX);
  return k;
}

/* The keys the reader knows at each level of the pbrt-v4 file (DESIGN.md §4). */
static const char *const top_keys[] = {"name", "description", "thickness", "planeoffsetinput",
                                       "planeoffsetoutput", "useDZpolynomial", "polynomials",
                                       "raytransfer"};
static const char *const wl_keys[] = {"wavelength_nm", "raypass", "passnopass", "poly"};
static const char *const poly_keys[] = {"outputname", "coeff", "termr", "termdx", "termdy"};

/* The keys of a ray-pass object: "method", "intersectPlaneDistance" and the
 * keys its method's reader takes (the registry's list, registry.h). A method
 * the registry does not know was refused before this is called, except "none"
 * in the extension, which has "method" alone. */
static int warn_raypass_keys(warn_list *w, const json_t *obj, const char *path, rtf_error *err) {
  const char *keys = rtf_raypass_method_json_keys(rtf_raypass_method_find(json_string_value(json_object_get(obj, "method"))));
  char buf[512];
  const char *known[34] = {"method", "intersectPlaneDistance"};
  size_t n = 2;
  snprintf(buf, sizeof buf, "%s", keys ? keys : "");
  for (char *save = NULL, *t = strtok_r(buf, " ", &save); t && n < sizeof known / sizeof *known;
       t = strtok_r(NULL, " ", &save))
    known[n++] = t;
  return warn_unknown_keys(w, obj, known, n, path, err);
}

int rtf_model_new(const char *name, double thickness, double in_off, double out_off, int use_dz,
                  rtf_model **mp, rtf_error *err) {
  *mp = NULL;
  if (!isfinite(thickness) || !(thickness > 0))
    return rtf_error_set(err, RTF_EINVAL, "model: thickness %g mm must be positive", thickness);
  if (!isfinite(in_off) || !isfinite(out_off))
    return rtf_error_set(err, RTF_EINVAL, "model: plane offsets (%g, %g) must be finite", in_off,
                         out_off);
  rtf_model *m = rtf_calloc(1, sizeof *m);
  if (!m) return rtf_error_set(err, RTF_ENOMEM, "model: out of memory");
  m->name = dupstr(name ? name : "raytransfer");
  m->description = dupstr("");
  if (!m->name || !m->description) {
    rtf_model_free(m);
    return rtf_error_set(err, RTF_ENOMEM, "model: out of memory");
  }
  m->thickness = thickness;
  m->planeoffsetinput = in_off;
  m->planeoffsetoutput = out_off;
  m->use_dz_polynomial = use_dz != 0;
  m->domain.max_height = m->domain.dx[0] = m->domain.dx[1] = m->domain.dy[0] = m->domain.dy[1] = NAN;
  *mp = m;
  return RTF_OK;
}

/* Build the evaluator of a wavelength over its present outputs. */
static int wl_build(rtf_model_wl *w, rtf_error *err) {
  const rtf_poly *polys[RTF_OUT_COUNT];
  size_t n = 0;
  for (int k = 0; k < RTF_OUT_COUNT; k++) {
    w->slot[k] = -1;
    if (w->present[k]) {
      w->slot[k] = (int)n;
      polys[n++] = &w->poly[k];
    }
  }
  if (n == 0) return rtf_error_set(err, RTF_EINVAL, "no polynomial");
  return rtf_polyeval_new(polys, n, &w->ev, err);
}

/* Check that a model can be applied: x, y, dx, dy always; dz if use_dz. */
static int wl_check(const rtf_model *m, const rtf_model_wl *w, const char *where, rtf_error *err) {
  static const int need[] = {RTF_OUT_X, RTF_OUT_Y, RTF_OUT_DX, RTF_OUT_DY};
  for (size_t i = 0; i < 4; i++)
    if (!w->present[need[i]])
      return rtf_error_set(err, RTF_EINVAL, "%s: no \"%s\" polynomial", where, out_keys[need[i]]);
  if (m->use_dz_polynomial && !w->present[RTF_OUT_DZ])
    return rtf_error_set(err, RTF_EINVAL, "%s: useDZpolynomial is true but there is no \"outdz\"",
                         where);
  if (!(w->wavelength_nm > 0) || !isfinite(w->wavelength_nm))
    return rtf_error_set(err, RTF_EINVAL, "%s: wavelength_nm %g must be positive", where,
                         w->wavelength_nm);
  return RTF_OK;
}

int rtf_model_set_poly(rtf_model *m, size_t wi, int k, const rtf_poly *poly, rtf_error *err) {
  rtf_model_wl *w = &m->wl[wi];
  rtf_poly copy;
  int st = rtf_poly_init(&copy, &poly->terms, poly->coeff, err);
  if (st) return st;
  rtf_poly old = w->poly[k];
  rtf_polyeval *oldev = w->ev;
  w->poly[k] = copy;
  w->ev = NULL;
  w->polyfn = NULL; /* it was written for the old polynomials */
  int was = w->present[k];
  w->present[k] = 1;
  if ((st = wl_build(w, err))) {
    /* Put the old polynomial and evaluator back; the slots follow from
     * `present`, which is restored too. */
    rtf_poly_free(&w->poly[k]);
    w->poly[k] = old;
    w->present[k] = was;
    w->ev = oldev;
    for (int j = 0, n = 0; j < RTF_OUT_COUNT; j++) w->slot[j] = w->present[j] ? n++ : -1;
    return st;
  }
  rtf_poly_free(&old);
  rtf_polyeval_free(oldev);
  return RTF_OK;
}

/* add_wavelength with the file's own pbrt stand-in (taken over; NULL: fit
 * one when raypass needs it). */
static int add_wavelength(rtf_model *m, double nm, const int *present, const rtf_poly *polys,
                          rtf_raypass *rp, rtf_raypass *standin, rtf_error *err) {
  rtf_model_wl w;
  memset(&w, 0, sizeof w);
  w.wavelength_nm = nm;
  w.raypass = rp;
  w.pbrt_raypass = standin;
  int st = RTF_OK;
  for (int k = 0; k < RTF_OUT_COUNT && !st; k++) {
    w.present[k] = present[k] != 0;
    if (w.present[k]) st = rtf_poly_init(&w.poly[k], &polys[k].terms, polys[k].coeff, err);
  }
  char where[64];
  snprintf(where, sizeof where, "model: wavelength %g nm", nm);
  if (!st) st = wl_check(m, &w, where, err);
  if (!st) st = wl_build(&w, err);
  if (!st && !w.pbrt_raypass && !(rp && rtf_raypass_pbrt_knows(rp)))
    st = rtf_raypass_pbrt_standin(rp, m->domain.max_height, &w.pbrt_raypass, err);
  if (!st && w.pbrt_raypass && rp && rtf_raypass_pbrt_knows(rp)) {
    rtf_raypass_free(w.pbrt_raypass); /* pbrt-v4 reads rp itself */
    w.pbrt_raypass = NULL;
  }
  rtf_model_wl *nw = st ? NULL : rtf_realloc(m->wl, (m->nwl + 1) * sizeof *nw);
  if (!st && !nw) st = rtf_error_set(err, RTF_ENOMEM, "model: out of memory");
  if (st) {
    wl_free(&w);
    return st;
  }
  m->wl = nw;
  m->wl[m->nwl++] = w;
  return RTF_OK;
}

int rtf_model_add_wavelength(rtf_model *m, double nm, const int *present, const rtf_poly *polys,
                             rtf_raypass *rp, rtf_error *err) {
  return add_wavelength(m, nm, present, polys, rp, NULL, err);
}

size_t rtf_model_wavelength_index(const rtf_model *m, double nm) {
  size_t best = 0;
  for (size_t i = 1; i < m->nwl; i++)
    if (fabs(m->wl[i].wavelength_nm - nm) < fabs(m->wl[best].wavelength_nm - nm)) best = i;
  return best;
}

/* ---- reading ---- */

/* A number, or an array of numbers (a scalar counts as a one-element array). */
static int get_numbers(json_t *v, const char *path, double **out, size_t *n, rtf_error *err) {
  *out = NULL;
  *n = 0;
  if (json_is_number(v)) {
    *out = rtf_malloc(sizeof **out);
    if (!*out) return rtf_error_set(err, RTF_ENOMEM, "out of memory");
    **out = json_number_value(v);
    *n = 1;
    return RTF_OK;
  }
  if (!json_is_array(v)) return rtf_error_set(err, RTF_EPARSE, "%s: not a number or an array", path);
  size_t len = json_array_size(v);
  *out = rtf_malloc_array(len ? len : 1, sizeof **out);
  if (!*out) return rtf_error_set(err, RTF_ENOMEM, "out of memory");
  for (size_t i = 0; i < len; i++) {
    json_t *x = json_array_get(v, i);
    if (!json_is_number(x)) {
      rtf_free(*out);
      *out = NULL;
      return rtf_error_set(err, RTF_EPARSE, "%s[%zu]: not a number", path, i);
    }
    (*out)[i] = json_number_value(x);
  }
  *n = len;
  return RTF_OK;
}

static int parse_poly(json_t *p, const char *path, int *which, rtf_poly *poly, rtf_error *err) {
  char sub[256];
  if (!json_is_object(p)) return rtf_error_set(err, RTF_EPARSE, "%s: not an object", path);
  json_t *name = json_object_get(p, "outputname");
  if (!json_is_string(name))
    return rtf_error_set(err, RTF_EPARSE, "%s.outputname: missing or not a string", path);
  *which = -1;
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    if (!strcmp(json_string_value(name), out_keys[k])) *which = k;
  if (*which < 0)
    return rtf_error_set(err, RTF_EPARSE, "%s.outputname: \"%s\" is not one of outx, outy, outz, "
                         "outdx, outdy, outdz", path, json_string_value(name));
  static const char *keys[4] = {"coeff", "termr", "termdx", "termdy"};
  double *v[4] = {0};
  size_t n[4];
  int st = RTF_OK;
  for (int i = 0; i < 4 && !st; i++) {
    json_t *x = json_object_get(p, keys[i]);
    snprintf(sub, sizeof sub, "%s.%s", path, keys[i]);
    if (!x) st = rtf_error_set(err, RTF_EPARSE, "%s: missing", sub);
    else st = get_numbers(x, sub, &v[i], &n[i], err);
  }
  int *e[3] = {0};
  /* pbrt-v4 needs at least one term; an empty polynomial is a damaged file
   * (a zero output is written as one zero coefficient). */
  if (!st && n[0] == 0)
    st = rtf_error_set(err, RTF_EPARSE, "%s.coeff: empty (a polynomial needs at least one term)", path);
  if (!st) {
    for (int i = 1; i < 4 && !st; i++)
      if (n[i] != n[0])
        st = rtf_error_set(err, RTF_EPARSE, "%s: %s has %zu entries but coeff has %zu", path,
                           keys[i], n[i], n[0]);
  }
  for (size_t j = 0; !st && j < n[0]; j++)
    if (!isfinite(v[0][j]))
      st = rtf_error_set(err, RTF_EPARSE, "%s.coeff[%zu]: %g is not finite", path, j, v[0][j]);
  for (int i = 0; i < 3 && !st; i++) {
    e[i] = rtf_malloc_array(n[0] ? n[0] : 1, sizeof *e[i]);
    if (!e[i]) {
      st = rtf_error_set(err, RTF_ENOMEM, "out of memory");
      break;
    }
    for (size_t j = 0; j < n[0] && !st; j++) {
      double x = v[i + 1][j];
      if (!(x >= 0) || x != floor(x) || x > RTF_POLY_MAX_DEGREE)
        st = rtf_error_set(err, RTF_EPARSE, "%s.%s[%zu]: %g is not an exponent (a whole number "
                           "0..%d)", path, keys[i + 1], j, x, RTF_POLY_MAX_DEGREE);
      else e[i][j] = (int)x;
    }
  }
  rtf_terms t = {0};
  if (!st) st = rtf_terms_list(n[0], e[0], e[1], e[2], &t, err);
  if (st && err && !strstr(err->msg, path)) rtf_error_prefix(err, st, "%s", path);
  if (!st) st = rtf_poly_init(poly, &t, v[0], err);
  rtf_terms_free(&t);
  for (int i = 0; i < 4; i++) rtf_free(v[i]);
  for (int i = 0; i < 3; i++) rtf_free(e[i]);
  return st;
}

static int get_real(json_t *root, const char *key, int required, double dflt, double *v,
                    const char *src, rtf_error *err) {
  json_t *x = json_object_get(root, key);
  if (!x) {
    if (required) return rtf_error_set(err, RTF_EPARSE, "%s: missing \"%s\"", src, key);
    *v = dflt;
    return RTF_OK;
  }
  if (!json_is_number(x)) return rtf_error_set(err, RTF_EPARSE, "%s: \"%s\" is not a number", src, key);
  *v = json_number_value(x);
  if (!isfinite(*v)) return rtf_error_set(err, RTF_EPARSE, "%s: \"%s\" is not finite", src, key);
  return RTF_OK;
}

static void read_domain(rtf_model *m) {
  json_t *d = json_object_get(m->extension, "domain");
  if (!json_is_object(d)) return;
  json_t *h = json_object_get(d, "max_height_mm");
  if (json_is_number(h)) m->domain.max_height = json_number_value(h);
  const char *k[2] = {"dx", "dy"};
  double *dst[2] = {m->domain.dx, m->domain.dy};
  for (int i = 0; i < 2; i++) {
    json_t *a = json_object_get(d, k[i]);
    if (json_is_array(a) && json_array_size(a) == 2 && json_is_number(json_array_get(a, 0)) &&
        json_is_number(json_array_get(a, 1))) {
      dst[i][0] = json_number_value(json_array_get(a, 0));
      dst[i][1] = json_number_value(json_array_get(a, 1));
    }
  }
}

int rtf_model_parse(const char *text, size_t len, const char *src, rtf_model **mp, rtf_error *err) {
  *mp = NULL;
  if (!src) src = "model";
  const unsigned char *u = (const unsigned char *)text;
  if (len >= 2 && ((u[0] == 0xFF && u[1] == 0xFE) || (u[0] == 0xFE && u[1] == 0xFF)))
    return rtf_error_set(err, RTF_EPARSE, "%s: UTF-16 text is not supported; save it as UTF-8", src);
  for (size_t i = 0; i < len; i++)
    if (text[i] == 0)
      return rtf_error_set(err, RTF_EPARSE, "%s: NUL byte at offset %zu: not a UTF-8 JSON file",
                           src, i);
  json_error_t je;
  unsigned long failed0 = rtf_alloc_failures();
  json_t *root = json_loadb(text, len, JSON_REJECT_DUPLICATES, &je);
  if (!root) {
    /* jansson's lexer reports a failed allocation as a syntax error, and a
     * failed json_object() with no message at all: count failures instead. */
    if (rtf_alloc_failures() != failed0 || json_error_code(&je) == json_error_out_of_memory)
      return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory while parsing JSON", src);
    size_t k = 0;
    while (k < len && (text[k] == ' ' || text[k] == '\n' || text[k] == '\r' || text[k] == '\t')) k++;
    if (k == len) return rtf_error_set(err, RTF_EPARSE, "%s: empty file", src);
    return rtf_error_set(err, RTF_EPARSE, "%s:%d:%d: %s", src, je.line, je.column, je.text);
  }
  rtf_model *m = NULL;
  int st = RTF_OK;
  double th, in_off, out_off;
  warn_list warns = {0};
  if (!json_is_object(root)) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: top level is not a JSON object", src);
    goto done;
  }
  if ((st = get_real(root, "thickness", 1, 0, &th, src, err)) ||
      (st = get_real(root, "planeoffsetinput", 0, 0, &in_off, src, err)) ||
      (st = get_real(root, "planeoffsetoutput", 0, 0, &out_off, src, err)))
    goto done;
  json_t *udz = json_object_get(root, "useDZpolynomial");
  if (udz && !json_is_boolean(udz) && !json_is_integer(udz)) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: \"useDZpolynomial\" is not a boolean", src);
    goto done;
  }
  int use_dz = json_is_true(udz) || (json_is_integer(udz) && json_integer_value(udz) != 0);
  json_t *nm = json_object_get(root, "name");
  if ((st = rtf_model_new(json_is_string(nm) ? json_string_value(nm) : "raytransfer", th, in_off,
                          out_off, use_dz, &m, err))) {
    rtf_error_prefix(err, st, "%s", src);
    goto done;
  }
  json_t *ds = json_object_get(root, "description");
  if (json_is_string(ds)) {
    rtf_free(m->description);
    if (!(m->description = dupstr(json_string_value(ds)))) {
      st = rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
      goto done;
    }
  }
  json_t *ext = json_object_get(root, "raytransfer");
  if (ext) {
    if (!json_is_object(ext)) {
      st = rtf_error_set(err, RTF_EPARSE, "%s: \"raytransfer\" is not an object", src);
      goto done;
    }
    m->extension = json_incref(ext);
    read_domain(m);
  }
  json_t *pl = json_object_get(root, "polynomials");
  if (!json_is_array(pl) || json_array_size(pl) == 0) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: \"polynomials\" missing, empty or not an array", src);
    goto done;
  }
  for (size_t i = 0; i < json_array_size(pl); i++) {
    char path[128];
    json_t *w = json_array_get(pl, i);
    snprintf(path, sizeof path, "%s: polynomials[%zu]", src, i);
    if (!json_is_object(w)) {
      st = rtf_error_set(err, RTF_EPARSE, "%s: not an object", path);
      goto done;
    }
    if ((st = warn_unknown_keys(&warns, w, wl_keys, 4, path, err))) goto done;
    double nmv;
    json_t *wn = json_object_get(w, "wavelength_nm");
    if (!json_is_number(wn)) {
      st = rtf_error_set(err, RTF_EPARSE, "%s.wavelength_nm: missing or not a number", path);
      goto done;
    }
    nmv = json_number_value(wn);
    json_t *rpj = json_object_get(w, "raypass");
    const char *rkey = "raypass";
    if (!rpj) {
      rpj = json_object_get(w, "passnopass");
      rkey = "passnopass";
    }
    /* The richer ray-pass function, when the writer had to put a
     * pbrt-readable stand-in under "raypass", is kept under the extension:
     * raytransfer.raypass[i] (method "none": the model has none). */
    json_t *rich = json_array_get(json_object_get(m->extension, "raypass"), i);
    char rpath[160];
    snprintf(rpath, sizeof rpath, "%s.%s", path, rkey);
    /* The file's pbrt stand-in, kept so that writing it back refits nothing. */
    json_t *standj = json_is_object(rich) ? rpj : NULL;
    if (json_is_object(rich)) {
      json_t *mn = json_object_get(rich, "method");
      rpj = json_is_string(mn) && !strcmp(json_string_value(mn), "none") ? NULL : rich;
      snprintf(rpath, sizeof rpath, "%s: raytransfer.raypass[%zu]", src, i);
    }
    rtf_raypass *rp = NULL;
    if (rpj && (st = rtf_raypass_from_json(rpj, &rp, err))) {
      rtf_error_prefix(err, st, "%s", rpath);
      goto done;
    }
    rtf_raypass *standin = NULL;
    if (standj && (st = rtf_raypass_from_json(standj, &standin, err))) {
      st = rtf_error_prefix(err, st, "%s.%s", path, rkey);
      rtf_raypass_free(rp);
      goto done;
    }
    /* Typos inside the ray-pass objects read: the one used and the pbrt
     * stand-in beside it (a "none" record in the extension has "method"). */
    {
      char spath[160];
      snprintf(spath, sizeof spath, "%s.%s", path, rkey);
      if (json_is_object(rich)) st = warn_raypass_keys(&warns, rich, rpath, err);
      else if (rpj) st = warn_raypass_keys(&warns, rpj, rpath, err);
      if (!st && standj) st = warn_raypass_keys(&warns, standj, spath, err);
      if (st) {
        rtf_raypass_free(rp);
        rtf_raypass_free(standin);
        goto done;
      }
    }
    json_t *polys = json_object_get(w, "poly");
    if (!json_is_array(polys)) {
      rtf_raypass_free(rp);
      rtf_raypass_free(standin);
      st = rtf_error_set(err, RTF_EPARSE, "%s.poly: missing or not an array", path);
      goto done;
    }
    int present[RTF_OUT_COUNT] = {0};
    rtf_poly p[RTF_OUT_COUNT];
    memset(p, 0, sizeof p);
    for (size_t j = 0; j < json_array_size(polys) && !st; j++) {
      char pp[160];
      snprintf(pp, sizeof pp, "%s.poly[%zu]", path, j);
      int which = 0;
      rtf_poly tmp = {0};
      st = parse_poly(json_array_get(polys, j), pp, &which, &tmp, err);
      if (!st) st = warn_unknown_keys(&warns, json_array_get(polys, j), poly_keys, 5, pp, err);
      if (!st && present[which]) {
        st = rtf_error_set(err, RTF_EPARSE, "%s: a second \"%s\"", pp, out_keys[which]);
        rtf_poly_free(&tmp);
      } else if (!st) {
        present[which] = 1;
        p[which] = tmp;
      }
    }
    if (!st) {
      st = add_wavelength(m, nmv, present, p, rp, standin, err);
      if (st) rtf_error_prefix(err, st, "%s", path);
    } else {
      rtf_raypass_free(rp);
      rtf_raypass_free(standin);
    }
    for (int k = 0; k < RTF_OUT_COUNT; k++) rtf_poly_free(&p[k]);
    if (st) goto done;
  }
  st = warn_unknown_keys(&warns, root, top_keys, 8, src, err);
  if (!st && (st = rtf_model_attach_direction(m, err))) rtf_error_prefix(err, st, "%s", src);
done:
  json_decref(root);
  if (st) {
    warn_free(&warns);
    rtf_model_free(m);
    return st;
  }
  m->nread_warnings = warns.n;
  m->read_warnings = warns.msg; /* taken over */
  *mp = m;
  return RTF_OK;
}

int rtf_model_load(const char *path, rtf_model **mp, rtf_error *err) {
  char *text;
  size_t len;
  *mp = NULL;
  int st = rtf_read_file(path, &text, &len, err);
  if (st) return st;
  st = rtf_model_parse(text, len, path, mp, err);
  rtf_free(text);
  return st;
}

/* ---- writing ---- */

static json_t *num_array(const double *v, size_t n) {
  json_t *a = json_array();
  for (size_t i = 0; a && i < n; i++)
    if (json_array_append_new(a, json_real(v[i]))) {
      json_decref(a);
      return NULL;
    }
  return a;
}

static json_t *exp_array(const unsigned char *v, size_t n) {
  json_t *a = json_array();
  for (size_t i = 0; a && i < n; i++)
    if (json_array_append_new(a, json_integer(v[i]))) {
      json_decref(a);
      return NULL;
    }
  return a;
}

/* json_object_set_new that reports failure (NULL value or allocation). */
static int put(json_t *o, const char *k, json_t *v) { return !v || json_object_set_new(o, k, v); }

/* A one-term polynomial: the constant c. */
static json_t *const_poly(const char *name, double c) {
  json_t *q = json_object();
  int bad = !q;
  bad = bad || put(q, "outputname", json_string(name));
  bad = bad || put(q, "coeff", json_pack("[f]", c));
  bad = bad || put(q, "termr", json_pack("[i]", 0));
  bad = bad || put(q, "termdx", json_pack("[i]", 0));
  bad = bad || put(q, "termdy", json_pack("[i]", 0));
  if (bad) {
    json_decref(q);
    return NULL;
  }
  return q;
}

int rtf_model_to_json(const rtf_model *m, json_t **rootp, rtf_error *err) {
  *rootp = NULL;
  json_t *root = json_object(), *pl = json_array(), *rich = json_array();
  int bad = !root || !pl || !rich, nrich = 0;
  bad = bad || put(root, "description", json_string(m->description ? m->description : ""));
  bad = bad || put(root, "name", json_string(m->name ? m->name : ""));
  bad = bad || put(root, "thickness", json_real(m->thickness));
  bad = bad || put(root, "planeoffsetoutput", json_real(m->planeoffsetoutput));
  bad = bad || put(root, "planeoffsetinput", json_real(m->planeoffsetinput));
  bad = bad || put(root, "useDZpolynomial", json_boolean(m->use_dz_polynomial));
  for (size_t i = 0; !bad && i < m->nwl; i++) {
    const rtf_model_wl *w = &m->wl[i];
    json_t *o = json_object(), *polys = NULL;
    bad = !o || json_array_append_new(pl, o); /* pl owns o from here, or o is gone */
    if (!bad) bad = !(polys = json_array());
    bad = bad || put(o, "wavelength_nm", json_real(w->wavelength_nm));
    /* pbrt-v4 reads "raypass" and knows two methods: put the best one it
     * can read there (rtf_model_pbrt_raypass decides), and the model's own
     * under the extension when that is another. */
    const rtf_raypass *pb = rtf_model_pbrt_raypass(m, i);
    json_t *rj = NULL, *own = NULL;
    int st = RTF_OK;
    if (!bad) st = rtf_raypass_to_json(pb, &rj, err);
    if (!bad && !st && pb != w->raypass) {
      if (w->raypass) st = rtf_raypass_to_json(w->raypass, &own, err);
      else if (!(own = json_pack("{ss}", "method", "none"))) bad = 1;
    }
    if (st) {
      json_decref(rj);
      json_decref(own);
      json_decref(polys);
      json_decref(pl);
      json_decref(rich);
      json_decref(root);
      return st;
    }
    if (bad) {
      json_decref(rj);
      json_decref(own);
    } else {
      bad = put(o, "raypass", rj);
      nrich += own != NULL;
      /* json_array_append_new takes own even when it fails; when it is not
       * called, own is still this function's to free. */
      if (bad) json_decref(own);
      else bad = json_array_append_new(rich, own ? own : json_null());
    }
    /* put() takes polys only when it runs: free it here when it does not. */
    if (!bad) bad = put(o, "poly", polys);
    else json_decref(polys);
    for (int k = 0; !bad && k < RTF_OUT_COUNT; k++) {
      if (!w->present[k]) {
        /* pbrt-v4 places the output at thickness + outz and never reads
         * planeoffsetoutput: a plane output carries its offset as a
         * constant outz (as the paper's Petzval file does). */
        if (k == RTF_OUT_Z && m->planeoffsetoutput != 0)
          bad = json_array_append_new(polys, const_poly(out_keys[k], m->planeoffsetoutput));
        continue;
      }
      const rtf_poly *p = &w->poly[k];
      json_t *q = json_object();
      bad = !q || json_array_append_new(polys, q);
      bad = bad || put(q, "outputname", json_string(out_keys[k]));
      bad = bad || put(q, "coeff", num_array(p->coeff, p->terms.n));
      bad = bad || put(q, "termr", exp_array(p->terms.a, p->terms.n));
      bad = bad || put(q, "termdx", exp_array(p->terms.b, p->terms.n));
      bad = bad || put(q, "termdy", exp_array(p->terms.c, p->terms.n));
    }
  }
  if (!bad) bad = put(root, "polynomials", pl);
  else json_decref(pl);
  pl = NULL;
  /* The extension, with this model's rich ray-pass functions (a stale list
   * from the file it was read from never survives). */
  json_t *ext = m->extension ? json_deep_copy(m->extension) : nrich ? json_object() : NULL;
  if ((m->extension || nrich) && !ext) bad = 1;
  if (ext) json_object_del(ext, "raypass");
  if (!bad && ext && nrich) {
    bad = put(ext, "raypass", rich);
    rich = NULL;
  }
  json_decref(rich);
  if (!bad && ext) bad = put(root, "raytransfer", ext);
  else json_decref(ext);
  if (bad) {
    json_decref(pl);
    json_decref(root);
    return rtf_error_set(err, RTF_ENOMEM, "model: out of memory building JSON");
  }
  *rootp = root;
  return RTF_OK;
}

int rtf_model_save(const rtf_model *m, const char *path, rtf_error *err) {
  json_t *root;
  int st = rtf_model_to_json(m, &root, err);
  if (st) return st;
  rtf_outfile out;
  if ((st = rtf_outfile_open(&out, path, err))) {
    json_decref(root);
    return st;
  }
  unsigned long failed0 = rtf_alloc_failures();
  if (json_dumpf(root, out.fp, JSON_INDENT(1) | JSON_PRESERVE_ORDER | JSON_REAL_PRECISION(17)) ||
      fputc('\n', out.fp) == EOF) {
    rtf_outfile_abort(&out);
    json_decref(root);
    /* jansson's dump allocates (key order, number text): a failure there is
     * out of memory, not a failed write. */
    if (rtf_alloc_failures() != failed0) return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", path);
    return rtf_error_set(err, RTF_EIO, "%s: write failed", path);
  }
  json_decref(root);
  return rtf_outfile_commit(&out, err);
}

/* ---- applying ---- */

/* Is the rotated input inside the fitted domain (NAN bounds: unknown, allowed)? */
static inline int in_domain(const rtf_model_domain *d, double r, double dx, double dy) {
  /* 1e-9 relative slack: samples on the boundary of the fitted box must pass. */
  if (r > d->max_height * (1 + 1e-9) + 1e-12) return 0;
  if (dx < d->dx[0] - 1e-12 || dx > d->dx[1] + 1e-12) return 0;
  if (dy < d->dy[0] - 1e-12 || dy > d->dy[1] + 1e-12) return 0;
  return 1; /* comparisons with NAN are false: unknown bounds never refuse */
}

void rtf_model_input(const rtf_model *m, const rtf_ray *in, double *r, double *dx, double *dy,
                     double *ux, double *uy) {
  /* Move to the input plane (linear; the film side is air). */
  /* Reciprocals once, then products: the batched form (rtf_model_apply_batch)
   * does the same operations, so both give the same bits. */
  double zin = -m->planeoffsetinput, t = (zin - in->o[2]) * (1 / in->d[2]);
  double x = in->o[0] + t * in->d[0], y = in->o[1] + t * in->d[1];
  /* On the axis pbrt-v4's atan2(0, 0) = 0 turns the ray by 90 degrees:
   * the same here (origin taken along +x). */
  double rr = sqrt(x * x + y * y), a = 1, b = 0;
  if (rr > 0) {
    double ir = 1 / rr;
    a = x * ir;
    b = y * ir;
  }
  /* Rotate so the origin lies on +y: new x axis (b, -a), new y axis (a, b). */
  *r = rr;
  *ux = a;
  *uy = b;
  *dx = in->d[0] * b - in->d[1] * a;
  *dy = in->d[0] * a + in->d[1] * b;
}

int rtf_model_apply(const rtf_model *m, size_t wi, const rtf_ray *in, rtf_ray *out) {
  const rtf_model_wl *w = &m->wl[wi];
  if (!(in->d[2] > 0)) return RTF_MODEL_BACKWARD;
  double r, dx, dy, ux, uy;
  rtf_model_input(m, in, &r, &dx, &dy, &ux, &uy);
  if (!in_domain(&m->domain, r, dx, dy)) return RTF_MODEL_REFUSED;
  if (w->raypass) {
    double pd = rtf_raypass_plane_distance(w->raypass), a = pd * (1 / in->d[2]);
    if (!rtf_raypass_pass(w->raypass, r, a * dx, r + a * dy)) return RTF_MODEL_VIGNETTED;
  }
  double v[RTF_OUT_COUNT];
  rtf_polyeval_one(w->ev, r, dx, dy, v);
  double ox = v[w->slot[RTF_OUT_X]], oy = v[w->slot[RTF_OUT_Y]];
  double odx = v[w->slot[RTF_OUT_DX]], ody = v[w->slot[RTF_OUT_DY]], odz;
  double oz = w->slot[RTF_OUT_Z] >= 0 ? v[w->slot[RTF_OUT_Z]] : m->planeoffsetoutput;
  if (m->dir) { /* parametrised direction (dirparam.h): a unit vector by construction */
    double d[3];
    if (!rtf_dirmodel_eval(m->dir, wi, r, dx, dy, d)) return RTF_MODEL_REFUSED;
    odx = d[0];
    ody = d[1];
    odz = d[2];
  } else {
    /* pbrt-v4's direction rule: dx, dy as the polynomials give them, dz
     * from the unit length, with the sign of the dz polynomial where there is
     * one (curved output surfaces). */
    double q = 1 - odx * odx - ody * ody;
    if (!(q >= 0)) return RTF_MODEL_REFUSED; /* no unit direction: never invent one */
    odz = sqrt(q);
    if (m->use_dz_polynomial && v[w->slot[RTF_OUT_DZ]] < 0) odz = -odz;
  }
  rtf_model_rotate_back(ux, uy, ox, oy, &out->o[0], &out->o[1]);
  out->o[2] = m->thickness + oz;
  rtf_model_rotate_back(ux, uy, odx, ody, &out->d[0], &out->d[1]);
  out->d[2] = odz;
  return RTF_MODEL_PASS;
}

/* rtf_model_workspace_size and rtf_model_apply_batch: model_batch.c. */

static int model_map(const void *ctx, const rtf_ray *in, rtf_ray *out) {
  const rtf_model_mapper_ctx *c = ctx;
  return rtf_model_apply(c->model, c->wl, in, out) == RTF_MODEL_PASS;
}

void rtf_model_mapper(const rtf_model_mapper_ctx *ctx, rtf_mapper *mp) {
  const rtf_model *m = ctx->model;
  const rtf_model_wl *w = &m->wl[ctx->wl];
  mp->map = model_map;
  mp->ctx = ctx;
  rtf_model_mapper_batch(ctx, &mp->batch);
  mp->input_z = -m->planeoffsetinput;
  mp->aperture_z = -m->planeoffsetinput;
  mp->aperture_radius = INFINITY;
  if (w->raypass) {
    /* The union of the pass regions' boxes over the fitted heights bounds
     * every passing ray on the ray-pass plane. */
    double pd = rtf_raypass_plane_distance(w->raypass), hmax = rtf_raypass_max_height(w->raypass);
    if (!isfinite(hmax)) hmax = m->domain.max_height;
    if (isfinite(hmax)) {
      double R = 0, box[4];
      for (int k = 0; k <= 64; k++)
        if (rtf_raypass_bounds(w->raypass, hmax * k / 64, box))
          for (int j = 0; j < 4; j++) R = fmax(R, fabs(box[j]));
      if (R > 0) {
        mp->aperture_z = -m->planeoffsetinput + pd;
        mp->aperture_radius = R * 1.05;
      }
    }
  }
}

size_t rtf_model_size_bytes(const rtf_model *m) {
  size_t b = 0;
  for (size_t i = 0; i < m->nwl; i++) {
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if (m->wl[i].present[k]) b += m->wl[i].poly[k].terms.n * (sizeof(double) + 3);
    if (m->wl[i].raypass) b += rtf_raypass_size_bytes(m->wl[i].raypass);
  }
  return b;
}

int rtf_model_set_poly_fn(rtf_model *m, size_t wi, rtf_poly_batch_fn fn, rtf_error *err) {
  if (wi >= m->nwl)
    return rtf_error_set(err, RTF_EINVAL, "model %s: wavelength index %zu of %zu", m->name, wi,
                         m->nwl);
  rtf_model_wl *w = &m->wl[wi];
  if (!fn) {
    w->polyfn = NULL;
    return RTF_OK;
  }
  /* A 5 x 5 x 5 grid over the fitted box (or a unit one where the domain is
   * unknown), 125 rays: not a multiple of any vector width, so both a
   * generated function's vector loop and its tail run. */
  enum { G = 5, NQ = G * G * G };
  const rtf_model_domain *d = &m->domain;
  const double ymax = isfinite(d->max_height) ? d->max_height : 1;
  const double bx[2] = {isfinite(d->dx[0]) ? d->dx[0] : -0.5, isfinite(d->dx[1]) ? d->dx[1] : 0.5};
  const double by[2] = {isfinite(d->dy[0]) ? d->dy[0] : -0.5, isfinite(d->dy[1]) ? d->dy[1] : 0.5};
  double y[NQ], dx[NQ], dy[NQ], a[RTF_OUT_COUNT][NQ], b[RTF_OUT_COUNT][NQ];
  double *pa[RTF_OUT_COUNT], *pb[RTF_OUT_COUNT];
  for (int k = 0; k < RTF_OUT_COUNT; k++) pa[k] = a[k], pb[k] = b[k];
  for (int i = 0; i < G; i++)
    for (int j = 0; j < G; j++)
      for (int l = 0; l < G; l++) {
        int q = (i * G + j) * G + l;
        y[q] = ymax * i / (G - 1);
        dx[q] = bx[0] + (bx[1] - bx[0]) * j / (G - 1);
        dy[q] = by[0] + (by[1] - by[0]) * l / (G - 1);
      }
  rtf_polyeval_batch(w->ev, NQ, y, dx, dy, pb);
  /* NAN everywhere first: an output fn leaves alone cannot match, and one
   * it writes beyond the model's outputs (apply_batch has no room for it)
   * shows. */
  for (int k = 0; k < RTF_OUT_COUNT; k++)
    for (int q = 0; q < NQ; q++) a[k][q] = NAN;
  fn(NQ, y, dx, dy, pa);
  const size_t nslots = rtf_polyeval_noutputs(w->ev);
  for (size_t k = nslots; k < RTF_OUT_COUNT; k++)
    for (int q = 0; q < NQ; q++)
      if (!isnan(a[k][q]))
        return rtf_error_set(err, RTF_EINVAL,
                             "model %s, wavelength %g nm: the polynomial function writes more "
                             "than the model's %zu outputs: it was written for another model",
                             m->name, w->wavelength_nm, nslots);
  for (int o = 0; o < RTF_OUT_COUNT; o++) {
    if (w->slot[o] < 0) continue;
    const double *ra = a[w->slot[o]], *rb = b[w->slot[o]];
    double big = 0;
    for (int q = 0; q < NQ; q++) big = fmax(big, fabs(rb[q]));
    for (int q = 0; q < NQ; q++)
      if (!(fabs(ra[q] - rb[q]) <= 1e-7 * big + 1e-300))
        return rtf_error_set(err, RTF_EINVAL,
                             "model %s, wavelength %g nm: the polynomial function gives out %s = "
                             "%.9g at y %g, dx %g, dy %g where the model's polynomials give "
                             "%.9g: it was written for another model",
                             m->name, w->wavelength_nm, rtf_output_name(o), ra[q], y[q], dx[q],
                             dy[q], rb[q]);
  }
  w->polyfn = fn;
  return RTF_OK;
}

size_t rtf_model_ops_per_ray(const rtf_model *m, size_t wi) { return rtf_polyeval_ops(m->wl[wi].ev); }

/* Coefficient of y^a dx^b dy^c in p (0 if absent). */
static double coef(const rtf_poly *p, int a, int b, int c) {
  long i = rtf_terms_find(&p->terms, a, b, c);
  return i < 0 ? 0 : p->coeff[i];
}

int rtf_model_paraxial(const rtf_model *m, size_t wi, double abcd[4], rtf_error *err) {
  const rtf_model_wl *w = &m->wl[wi];
  const rtf_poly *py = &w->poly[RTF_OUT_Y], *pdy = &w->poly[RTF_OUT_DY];
  abcd[0] = coef(py, 1, 0, 0);
  abcd[1] = coef(py, 0, 0, 1);
  abcd[2] = coef(pdy, 1, 0, 0);
  abcd[3] = coef(pdy, 0, 0, 1);
  if (abcd[0] == 0 && abcd[1] == 0)
    return rtf_error_set(err, RTF_EINVAL, "model %s: out y has no linear term: no paraxial matrix",
                         m->name);
  if (abcd[2] == 0 && abcd[3] == 0)
    return rtf_error_set(err, RTF_EINVAL, "model %s: out dy has no linear term: no paraxial matrix",
                         m->name);
  return RTF_OK;
}

int rtf_model_focus(const rtf_model *m, size_t wi, double o, double *film, rtf_error *err) {
  double M[4];
  int st = rtf_model_paraxial(m, wi, M, err);
  if (st) return st;
  if (!(o > 0)) return rtf_error_set(err, RTF_EINVAL, "object distance %g mm must be positive", o);
  /* An axial film point at distance L behind the input plane sends (L u, u)
   * there; the object point s in front of the output plane is reached when
   * y + s u' = 0 on the output side: L = -(B + D s) / (A + C s). */
  double num, den;
  if (isinf(o)) {
    num = M[3];
    den = M[2];
  } else {
    double s = o - m->planeoffsetoutput;
    num = M[1] + M[3] * s;
    den = M[0] + M[2] * s;
  }
  if (den == 0)
    return rtf_error_set(err, RTF_ERANGE, "model %s: an object at %g mm images at infinity",
                         m->name, o);
  double f = -num / den + m->planeoffsetinput;
  if (!(f > 0))
    return rtf_error_set(err, RTF_ERANGE, "model %s: an object at %g mm has a virtual image", m->name, o);
  *film = f;
  return RTF_OK;
}

/* ---- direction parametrisation (dirparam.h) ---- */

int rtf_model_attach_direction(rtf_model *m, rtf_error *err) {
  double *wl = rtf_malloc_array(m->nwl ? m->nwl : 1, sizeof *wl);
  if (!wl) return rtf_error_set(err, RTF_ENOMEM, "out of memory");
  for (size_t i = 0; i < m->nwl; i++) wl[i] = m->wl[i].wavelength_nm;
  rtf_dirmodel *dm;
  int st = rtf_dirmodel_from_json(m->extension, m->nwl, wl, &dm, err);
  rtf_free(wl);
  if (st) return st;
  rtf_dirmodel_free(m->dir);
  m->dir = dm;
  return RTF_OK;
}
