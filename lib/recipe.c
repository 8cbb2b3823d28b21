/* recipe.c: the "which model" value: its text form (parse, format) and its
 * translation to build options. Invariant: rtf_recipe_parse of
 * rtf_recipe_format(r) gives back r for every recipe rtf_recipe_check
 * accepts, so a recipe written into a file or a folder is the recipe run. */
#include "recipe.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "registry.h"

/* The defaults are the build options' (build.c): one place says them. */
void rtf_recipe_default(rtf_recipe *r) {
  rtf_build_options o;
  rtf_build_options_default(&o);
  rtf_recipe_from_build_options(&o, r);
}

/* A whole finite number in [lo, hi]. */
static int num(const char *key, const char *v, double lo, double hi, double *out, rtf_error *err) {
  char *end;
  errno = 0;
  double x = strtod(v, &end);
  if (end == v || *end || errno == ERANGE || !isfinite(x))
    return rtf_error_set(err, RTF_EINVAL, "%s: '%s' is not a finite number", key, v);
  if (x < lo || x > hi)
    return rtf_error_set(err, RTF_EINVAL, "%s: %g is outside [%g, %g]", key, x, lo, hi);
  *out = x;
  return RTF_OK;
}

/* A whole number in [lo, hi]. */
static int whole(const char *key, const char *v, unsigned long lo, unsigned long hi,
                 unsigned long *out, rtf_error *err) {
  char *end;
  errno = 0;
  if (*v == '-' || *v == '+' || !*v)
    return rtf_error_set(err, RTF_EINVAL, "%s: '%s' is not a whole number", key, v);
  unsigned long x = strtoul(v, &end, 10);
  if (*end || errno == ERANGE)
    return rtf_error_set(err, RTF_EINVAL, "%s: '%s' is not a whole number", key, v);
  if (x < lo || x > hi)
    return rtf_error_set(err, RTF_EINVAL, "%s: %lu is outside [%lu, %lu]", key, x, lo, hi);
  *out = x;
  return RTF_OK;
}

static int onoff(const char *key, const char *v, int *out, rtf_error *err) {
  if (!strcmp(v, "on") || !strcmp(v, "1") || !strcmp(v, "yes")) *out = 1;
  else if (!strcmp(v, "off") || !strcmp(v, "0") || !strcmp(v, "no")) *out = 0;
  else return rtf_error_set(err, RTF_EINVAL, "%s: '%s' is not on or off", key, v);
  return RTF_OK;
}

/* plane | front | sphere:R[,C] */
static int surface(const char *key, const char *v, rtf_recipe *r, rtf_error *err) {
  if (!strcmp(v, "plane")) {
    r->output = RTF_RAYDATA_PLANE;
    r->sphere_radius_mm = r->sphere_centre_mm = NAN;
    return RTF_OK;
  }
  if (!strcmp(v, "front")) {
    r->output = RTF_RAYDATA_FRONT;
    r->sphere_radius_mm = r->sphere_centre_mm = NAN;
    return RTF_OK;
  }
  if (!strncmp(v, "sphere:", 7)) {
    char *end;
    errno = 0;
    double R = strtod(v + 7, &end), C = 0;
    int ok = end != v + 7 && errno != ERANGE && isfinite(R) && R > 0;
    if (ok && *end == ',') {
      const char *c = end + 1;
      C = strtod(c, &end);
      ok = end != c && errno != ERANGE && isfinite(C);
    }
    if (ok && !*end) {
      r->output = RTF_RAYDATA_SPHERE;
      r->sphere_radius_mm = R;
      r->sphere_centre_mm = C;
      return RTF_OK;
    }
  }
  return rtf_error_set(err, RTF_EINVAL,
                       "%s: '%s' is not plane, front or sphere:R[,C] (radius R > 0 mm, centre C mm "
                       "beyond the scene-side vertex)", key, v);
}

static const char *const keys[] = {
    "dense",         "sparse",         "max-degree",        "terms",  "tol-position",
    "tol-direction", "prune",     "joint",             "holdout-every", "parity",
    "basis",         "raypass",        "raypass-distance", "output-surface"};

int rtf_recipe_has_key(const char *key) {
  for (size_t i = 0; key && i < sizeof keys / sizeof *keys; i++)
    if (!strcmp(keys[i], key)) return 1;
  return 0;
}

int rtf_recipe_set(rtf_recipe *r, const char *key, const char *v, rtf_error *err) {
  if (!r || !key || !v) return rtf_error_set(err, RTF_EINVAL, "recipe: no recipe, key or value");
  rtf_recipe t = *r;
  double x;
  unsigned long u;
  int st = RTF_OK;
  if (!strcmp(key, "dense")) {
    if (!(st = whole(key, v, 1, RTF_POLY_MAX_DEGREE, &u, err))) t.sparse = 0, t.degree = (int)u;
  } else if (!strcmp(key, "sparse")) {
    const rtf_select_method *m = rtf_select_method_find(v);
    if (!m) {
      char names[128];
      rtf_select_method_names(names, sizeof names, NULL);
      st = rtf_error_set(err, RTF_EINVAL, "%s: '%s' is not %s", key, v, names);
    } else {
      t.sparse = 1;
      t.selector = m;
    }
  } else if (!strcmp(key, "max-degree")) {
    if (!(st = whole(key, v, 1, RTF_POLY_MAX_DEGREE, &u, err))) t.dictionary_degree = (int)u;
  } else if (!strcmp(key, "terms")) {
    if (!(st = whole(key, v, 1, 100000, &u, err))) t.terms = u;
  } else if (!strcmp(key, "tol-position")) {
    st = num(key, v, 0, 1e9, &t.tol_position_um, err);
  } else if (!strcmp(key, "tol-direction")) {
    st = num(key, v, 0, 1e9, &t.tol_direction_mrad, err);
  } else if (!strcmp(key, "prune")) {
    if (!(st = num(key, v, 0, 1, &x, err))) {
      if (x >= 1) st = rtf_error_set(err, RTF_EINVAL, "%s: %g must lie in (0, 1) (0: off)", key, x);
      else t.prune = x;
    }
  } else if (!strcmp(key, "joint")) {
    st = onoff(key, v, &t.joint, err);
  } else if (!strcmp(key, "holdout-every")) {
    if (!(st = whole(key, v, 0, 1000000, &u, err))) {
      if (u == 1) st = rtf_error_set(err, RTF_EINVAL, "%s: 1 would hold out every height (0: none)", key);
      else t.holdout_every = u;
    }
  } else if (!strcmp(key, "parity")) {
    st = onoff(key, v, &t.parity, err);
  } else if (!strcmp(key, "basis")) {
    if (!strcmp(v, "monomial")) t.basis = RTF_BASIS_MONOMIAL;
    else if (!strcmp(v, "legendre")) t.basis = RTF_BASIS_LEGENDRE;
    else st = rtf_error_set(err, RTF_EINVAL, "%s: '%s' is not monomial or legendre", key, v);
  } else if (!strcmp(key, "raypass")) {
    /* auto: a choice among the functions when the model is built */
    const rtf_raypass_method *m = !strcmp(v, "auto") ? &rtf_raypass_auto : rtf_raypass_method_find(v);
    if (m || !strcmp(v, "none")) t.raypass = m;
    else {
      char names[256];
      rtf_raypass_method_names(names, sizeof names, ", ");
      st = rtf_error_set(err, RTF_EINVAL, "%s: '%s' is not %s or none", key, v, names);
    }
  } else if (!strcmp(key, "raypass-distance")) {
    if (!(st = num(key, v, 0, 1e6, &x, err))) {
      if (!(x > 0)) st = rtf_error_set(err, RTF_EINVAL, "%s: %g must be positive", key, x);
      else t.raypass_distance_mm = x;
    }
  } else if (!strcmp(key, "output-surface")) {
    st = surface(key, v, &t, err);
  } else {
    st = rtf_error_set(err, RTF_EINVAL, "recipe: unknown key '%s'", key);
  }
  if (!st) *r = t;
  return st;
}

int rtf_recipe_parse(const char *text, rtf_recipe *r, rtf_error *err) {
  if (!text || !r) return rtf_error_set(err, RTF_EINVAL, "recipe: no text or recipe");
  const char *p = text;
  for (;;) {
    while (*p == ' ' || *p == '\t' || *p == '\n') p++;
    if (!*p) break;
    size_t n = strcspn(p, " \t\n");
    char word[256];
    if (n >= sizeof word) return rtf_error_set(err, RTF_EINVAL, "recipe: word '%.32s...' too long", p);
    memcpy(word, p, n);
    word[n] = '\0';
    char *eq = strchr(word, '=');
    if (!eq || eq == word)
      return rtf_error_set(err, RTF_EINVAL, "recipe: '%s' is not key=value", word);
    *eq = '\0';
    int st = rtf_recipe_set(r, word, eq + 1, err);
    if (st) return st;
    p += n;
  }
  return RTF_OK;
}

int rtf_recipe_check(const rtf_recipe *r, rtf_error *err) {
  if (!r) return rtf_error_set(err, RTF_EINVAL, "recipe: none");
  if (!r->sparse && (r->degree < 1 || r->degree > RTF_POLY_MAX_DEGREE))
    return rtf_error_set(err, RTF_EINVAL, "recipe: dense degree %d outside 1..%d", r->degree, RTF_POLY_MAX_DEGREE);
  if (r->sparse) {
    if (r->dictionary_degree < 1 || r->dictionary_degree > RTF_POLY_MAX_DEGREE)
      return rtf_error_set(err, RTF_EINVAL, "recipe: dictionary degree %d outside 1..%d",
                           r->dictionary_degree, RTF_POLY_MAX_DEGREE);
    if (r->terms < 1) return rtf_error_set(err, RTF_EINVAL, "recipe: a sparse model needs a budget of at least 1 term");
    if (!r->selector) return rtf_error_set(err, RTF_EINVAL, "recipe: a sparse model needs a selector");
    if (r->basis != RTF_BASIS_MONOMIAL)
      return rtf_error_set(err, RTF_EINVAL, "recipe: only dense models may use the Legendre basis");
  }
  int tol = r->tol_position_um > 0 || r->tol_direction_mrad > 0;
  if ((r->joint || r->prune > 0) && !(r->sparse && tol))
    return rtf_error_set(err, RTF_EINVAL, "recipe: %s needs a sparse model and tol-position or "
                         "tol-direction", r->joint ? "joint" : "prune");
  if (!(r->prune >= 0 && r->prune < 1))
    return rtf_error_set(err, RTF_EINVAL, "recipe: prune %g must lie in (0, 1) (0: off)", r->prune);
  if (!(r->raypass_distance_mm > 0) || !isfinite(r->raypass_distance_mm))
    return rtf_error_set(err, RTF_EINVAL, "recipe: ray-pass distance %g mm must be positive", r->raypass_distance_mm);
  if (r->output == RTF_RAYDATA_SPHERE &&
      (!(r->sphere_radius_mm > 0) || !isfinite(r->sphere_radius_mm) || !isfinite(r->sphere_centre_mm)))
    return rtf_error_set(err, RTF_EINVAL, "recipe: output sphere radius %g mm, centre %g mm",
                         r->sphere_radius_mm, r->sphere_centre_mm);
  return RTF_OK;
}

/* Append to buf at *at, keeping the count of what would be needed. */
static void put(char *buf, size_t size, size_t *at, const char *fmt, ...) __attribute__((format(printf, 4, 5)));
static void put(char *buf, size_t size, size_t *at, const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  int k = vsnprintf(*at < size ? buf + *at : NULL, *at < size ? size - *at : 0, fmt, ap);
  va_end(ap);
  if (k > 0) *at += (size_t)k;
}

size_t rtf_recipe_format(const rtf_recipe *r, char *buf, size_t size) {
  size_t at = 0;
  if (size) buf[0] = '\0';
  if (!r->sparse) {
    put(buf, size, &at, "dense=%d basis=%s", r->degree,
        r->basis == RTF_BASIS_LEGENDRE ? "legendre" : "monomial");
  } else {
    put(buf, size, &at, "sparse=%s max-degree=%d terms=%zu", r->selector ? r->selector->name : "?",
        r->dictionary_degree, r->terms);
    if (r->tol_position_um > 0) put(buf, size, &at, " tol-position=%.17g", r->tol_position_um);
    if (r->tol_direction_mrad > 0) put(buf, size, &at, " tol-direction=%.17g", r->tol_direction_mrad);
    if (r->prune > 0) put(buf, size, &at, " prune=%.17g", r->prune);
    if (r->joint) put(buf, size, &at, " joint=on");
    put(buf, size, &at, " holdout-every=%zu", r->holdout_every);
  }
  put(buf, size, &at, " parity=%s raypass=%s", r->parity ? "on" : "off", rtf_raypass_method_id(r->raypass));
  if (r->raypass) put(buf, size, &at, " raypass-distance=%.17g", r->raypass_distance_mm);
  if (r->output == RTF_RAYDATA_FRONT) put(buf, size, &at, " output-surface=front");
  else if (r->output == RTF_RAYDATA_SPHERE)
    put(buf, size, &at, " output-surface=sphere:%.17g,%.17g", r->sphere_radius_mm, r->sphere_centre_mm);
  else put(buf, size, &at, " output-surface=plane");
  return at;
}

void rtf_recipe_dense(const rtf_recipe *r, int degree, rtf_recipe *out) {
  *out = *r;
  out->sparse = 0;
  out->degree = degree;
  out->terms = 0;
  out->tol_position_um = out->tol_direction_mrad = out->prune = 0;
  out->joint = 0;
}

void rtf_recipe_sparse(const rtf_recipe *r, const rtf_select_method *selector, size_t terms,
                       rtf_recipe *out) {
  *out = *r;
  out->sparse = 1;
  out->selector = selector;
  out->terms = terms;
}

const char *rtf_recipe_method(const rtf_recipe *r) {
  return !r->sparse ? "dense" : r->selector ? r->selector->name : "sparse";
}

void rtf_recipe_label(const rtf_recipe *r, char *buf, size_t size) {
  snprintf(buf, size, "%s,%d,%zu,%s", rtf_recipe_method(r), r->sparse ? r->dictionary_degree : r->degree,
           r->terms, rtf_raypass_method_id(r->raypass));
}

void rtf_recipe_build_options(const rtf_recipe *r, rtf_build_options *o) {
  rtf_build_options_default(o);
  if (!r->sparse) {
    o->method = RTF_BUILD_DENSE;
    o->degree = r->degree;
  } else {
    o->method = r->selector == &rtf_select_omp ? RTF_BUILD_SPARSE_OMP : RTF_BUILD_SPARSE_OLS;
    o->selector = r->selector;
    o->max_degree = r->dictionary_degree;
    o->terms = r->terms;
    o->holdout_every = r->holdout_every;
    o->prune = r->prune;
    o->joint = r->joint;
    for (int k = 0; k < 3; k++) {
      static const int pos[3] = {RTF_OUT_X, RTF_OUT_Y, RTF_OUT_Z};
      static const int dir[3] = {RTF_OUT_DX, RTF_OUT_DY, RTF_OUT_DZ};
      o->tol_out[pos[k]] = 1e-3 * r->tol_position_um;   /* um -> mm */
      o->tol_out[dir[k]] = 1e-3 * r->tol_direction_mrad; /* mrad -> direction cosine */
    }
  }
  o->parity = r->parity;
  o->basis = r->basis;
  o->raypass = r->raypass;
  o->raypass_distance = r->raypass_distance_mm;
}

void rtf_recipe_from_build_options(const rtf_build_options *o, rtf_recipe *r) {
  memset(r, 0, sizeof *r);
  r->sparse = o->method != RTF_BUILD_DENSE;
  /* Both kinds' numbers are kept, so a dense recipe switched to sparse has
   * the sparse defaults. */
  r->degree = o->degree;
  r->selector = o->selector ? o->selector : o->method == RTF_BUILD_SPARSE_OMP ? &rtf_select_omp : &rtf_select_ols;
  r->dictionary_degree = o->max_degree;
  r->terms = o->terms;
  r->holdout_every = o->holdout_every;
  r->output = RTF_RAYDATA_PLANE;
  r->sphere_radius_mm = r->sphere_centre_mm = NAN;
  if (r->sparse) {
    r->prune = o->prune;
    r->joint = o->joint;
    /* One tolerance per kind of output: x's and dx's, falling back to the
     * common tol (output units: mm and direction cosines). */
    double tp = o->tol_out[RTF_OUT_X] > 0 ? o->tol_out[RTF_OUT_X] : o->tol;
    double td = o->tol_out[RTF_OUT_DX] > 0 ? o->tol_out[RTF_OUT_DX] : o->tol;
    r->tol_position_um = 1e3 * tp;
    r->tol_direction_mrad = 1e3 * td;
  }
  r->parity = o->parity;
  r->basis = o->basis;
  r->raypass = o->raypass;
  r->raypass_distance_mm = o->raypass_distance;
}

void rtf_recipe_plan(const rtf_recipe *r, rtf_raydata_plan *plan) {
  plan->output = r->output;
  if (r->output == RTF_RAYDATA_SPHERE) {
    plan->sphere_radius_mm = r->sphere_radius_mm;
    plan->sphere_centre_mm = r->sphere_centre_mm;
  }
}
