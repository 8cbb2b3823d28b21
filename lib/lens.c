/* lens.c: loading, validating and paraxially analysing lens prescriptions.
 * Invariant: a rtf_lens that a constructor returned has exactly one stop,
 * positive semi-apertures, finite numbers, indices > 0 (the stop's 0 already
 * resolved to the medium before it) and vertex positions z consistent with the
 * thicknesses. */
#include "lens.h"
#include "alloc.h"
#include "fileio.h"
#include "lens_impl.h"
#include "zmx.h"
#include "warn_impl.h"

#include <ctype.h>
#include <errno.h>
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

static char *dupstr(const char *s) {
  if (!s) return NULL;
  size_t n = strlen(s) + 1;
  char *d = rtf_malloc(n);
  if (d) memcpy(d, s, n);
  return d;
}

void rtf_lens_free(rtf_lens *lens) {
  if (!lens) return;
  rtf_free(lens->name);
  rtf_free(lens->description);
  rtf_free(lens->path);
  rtf_free(lens->surf);
  rtf_free(lens->read_warnings);
  rtf_free(lens);
}

int rtf_surface_is_aspheric(const rtf_surface *s) {
  if (s->conic != 0) return 1;
  for (int i = 0; i < RTF_ASPHERE_MAX_TERMS; i++)
    if (s->asph[i] != 0) return 1;
  for (int i = 0; i < RTF_ASPHERE_MAX_ODD; i++)
    if (s->odd[i] != 0) return 1;
  return 0;
}

static double base_curvature(const rtf_surface *s) {
  return (s->radius == 0 || fabs(s->radius) >= RTF_LENS_FLAT_RADIUS) ? 0 : 1 / s->radius;
}

double rtf_surface_paraxial_curvature(const rtf_surface *s) {
  return base_curvature(s) + 2 * s->asph[0] + 2 * s->odd[1];
}

void rtf_surface_asphere(const rtf_surface *s, rtf_asphere *a) {
  rtf_asphere_init(a, base_curvature(s), s->conic, s->asph, RTF_ASPHERE_MAX_TERMS);
  rtf_asphere_set_odd(a, s->odd, RTF_ASPHERE_MAX_ODD);
}

/* The name a lens keeps: blanks (space, tab, CR, LF) trimmed at both ends,
 * control characters inside written as escapes (\t, \r, \n, \xHH), so it
 * fits on one line of a data set or a message and reads back the same; an
 * empty result is "lens". NULL if out of memory. */
static char *clean_name(const char *s) {
  if (!s) s = "";
  size_t b = 0, e = strlen(s);
  while (b < e && (s[b] == ' ' || s[b] == '\t' || s[b] == '\r' || s[b] == '\n')) b++;
  while (e > b && (s[e - 1] == ' ' || s[e - 1] == '\t' || s[e - 1] == '\r' || s[e - 1] == '\n')) e--;
  if (b == e) return dupstr("lens");
  char *d = rtf_malloc(4 * (e - b) + 1);
  if (!d) return NULL;
  size_t k = 0;
  for (size_t i = b; i < e; i++) {
    unsigned char c = (unsigned char)s[i];
    if (c == '\t') d[k++] = '\\', d[k++] = 't';
    else if (c == '\r') d[k++] = '\\', d[k++] = 'r';
    else if (c == '\n') d[k++] = '\\', d[k++] = 'n';
    else if (c < 0x20 || c == 0x7f) k += (size_t)snprintf(d + k, 5, "\\x%02X", c);
    else d[k++] = (char)c;
  }
  d[k] = '\0';
  return d;
}

/* Validate one surface in file order; `where` names it for messages. The stop
 * is a surface with radius 0; its ior may be 0 ("the medium before"). */
static int check_surface(const rtf_surface *s, const char *where, rtf_error *err) {
  const double v[] = {s->radius, s->thickness, s->ior, s->semi_aperture, s->abbe, s->conic};
  const char *names[] = {"radius", "thickness", "ior", "semi_aperture", "abbe", "conic"};
  for (int i = 0; i < 6; i++)
    if (!isfinite(v[i]))
      return rtf_error_set(err, RTF_EINVAL, "%s: %s %g is not a finite number", where, names[i],
                           v[i]);
  for (int i = 0; i < RTF_ASPHERE_MAX_TERMS; i++)
    if (!isfinite(s->asph[i]))
      return rtf_error_set(err, RTF_EINVAL, "%s: aspheric[%d] %g is not a finite number", where, i,
                           s->asph[i]);
  for (int i = 0; i < RTF_ASPHERE_MAX_ODD; i++)
    if (!isfinite(s->odd[i]))
      return rtf_error_set(err, RTF_EINVAL, "%s: odd_aspheric[%d] %g is not a finite number", where,
                           i, s->odd[i]);
  /* beta_1 r makes the vertex a cone: no normal there and no paraxial
   * figures, so it is refused rather than traced. */
  if (s->odd[0] != 0)
    return rtf_error_set(err, RTF_EINVAL,
                         "%s: odd_aspheric[0] (the r^1 term) %g is not supported: it makes the "
                         "vertex a cone with no normal and no paraxial curvature",
                         where, s->odd[0]);
  if (s->radius == 0 && rtf_surface_is_aspheric(s))
    return rtf_error_set(err, RTF_EINVAL,
                         "%s: the stop (radius 0) cannot have a conic or aspheric terms", where);
  if (!(s->semi_aperture > 0))
    return rtf_error_set(err, RTF_EINVAL, "%s: semi_aperture %g must be positive", where,
                         s->semi_aperture);
  if (s->radius == 0) {
    if (s->ior < 0)
      return rtf_error_set(err, RTF_EINVAL, "%s: ior %g of the stop must be 0 or positive",
                           where, s->ior);
  } else if (!(s->ior > 0)) {
    return rtf_error_set(err, RTF_EINVAL,
                         "%s: ior %g must be positive (0 is allowed on the stop row only)", where,
                         s->ior);
  }
  if (s->abbe < 0)
    return rtf_error_set(err, RTF_EINVAL, "%s: abbe %g must not be negative", where, s->abbe);
  if (s->radius != 0 && fabs(s->radius) < RTF_LENS_FLAT_RADIUS && s->conic == 0 &&
      s->semi_aperture > fabs(s->radius))
    return rtf_error_set(err, RTF_EINVAL,
                         "%s: semi_aperture %g exceeds |radius| %g: no such spherical cap", where,
                         s->semi_aperture, fabs(s->radius));
  /* A conic exists out to (1 + k) c^2 r^2 = 1; its terms must give a finite
   * sag up to the semi-aperture. */
  if (rtf_surface_is_aspheric(s)) {
    rtf_asphere a;
    rtf_surface_asphere(s, &a);
    double c = a.c, e = (1 + s->conic) * c * c;
    if (e > 0 && s->semi_aperture > 1 / sqrt(e))
      return rtf_error_set(err, RTF_EINVAL,
                           "%s: semi_aperture %g exceeds the conic's aperture %g (radius %g, conic "
                           "%g)",
                           where, s->semi_aperture, 1 / sqrt(e), s->radius, s->conic);
    double z;
    if (rtf_asphere_sag(&a, s->semi_aperture * s->semi_aperture, &z, NULL) || !isfinite(z))
      return rtf_error_set(err, RTF_EINVAL, "%s: sag at semi_aperture %g is not finite", where,
                           s->semi_aperture);
  }
  return RTF_OK;
}

/* Finish a lens from raw surfaces: stop, media, curvatures, positions. `src`
 * names the file for messages; `row` gives each surface's line (or NULL). */
static int finish(rtf_surface *surf, size_t n, const char *src, const int *row, const char *name,
                  rtf_lens **out, rtf_error *err) {
  char where[256];
  *out = NULL;
  if (n < 1)
    return rtf_error_set(err, RTF_EPARSE, "%s: no surfaces", src);
  size_t stop = n, nstop = 0;
  for (size_t i = 0; i < n; i++) {
    if (row) snprintf(where, sizeof where, "%s:%d: surface %zu", src, row[i], i);
    else snprintf(where, sizeof where, "%s: surfaces[%zu]", src, i);
    int st = check_surface(&surf[i], where, err);
    if (st) return st;
    if (surf[i].radius == 0) {
      nstop++;
      if (stop == n) stop = i;
    }
  }
  if (nstop == 0)
    return rtf_error_set(err, RTF_EINVAL,
                         "%s: no aperture stop (a surface with radius 0) among %zu surfaces", src,
                         n);
  if (nstop > 1)
    return rtf_error_set(err, RTF_EINVAL, "%s: %zu surfaces have radius 0; exactly one stop allowed",
                         src, nstop);
  /* A thickness may be negative: the sequential trace meets every surface in
   * file order, also one whose vertex lies behind the previous one (Zemax
   * files use that for virtual surfaces, a stop inside the first element's
   * sag, an image plane in front of the last vertex). What the model needs is
   * its two reference planes in order: the scene-side vertex (the output
   * plane) must not lie behind the sensor-side one (the input plane). */
  double track = 0;
  size_t worst = 0;
  for (size_t i = 0; i + 1 < n; i++) {
    track += surf[i].thickness;
    if (surf[i].thickness < surf[worst].thickness) worst = i;
  }
  if (track < 0) {
    if (row) snprintf(where, sizeof where, "%s:%d: surface %zu", src, row[worst], worst);
    else snprintf(where, sizeof where, "%s: surfaces[%zu]", src, worst);
    return rtf_error_set(err, RTF_EINVAL,
                         "%s: thickness %g puts the scene-side vertex %g mm behind the "
                         "sensor-side one (the thicknesses up to the last surface must not sum "
                         "to less than 0)",
                         where, surf[worst].thickness, -track);
  }
  rtf_lens *L = rtf_calloc(1, sizeof *L);
  if (!L) return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
  L->surf = rtf_malloc_array(n, sizeof *surf);
  L->name = clean_name(name);
  if (!L->surf || !L->name) {
    rtf_lens_free(L);
    return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
  }
  memcpy(L->surf, surf, n * sizeof *surf);
  L->nsurf = n;
  L->stop = stop;
  for (size_t i = 0; i < n; i++) {
    rtf_surface *s = &L->surf[i];
    s->is_stop = i == stop;
    if (s->is_stop && s->ior == 0) {
      s->ior = i ? L->surf[i - 1].ior : 1.0;
      s->abbe = i ? L->surf[i - 1].abbe : 0.0;
    }
    s->curvature = base_curvature(s);
  }
  L->image_distance = L->surf[n - 1].thickness;
  double z = 0;
  L->surf[n - 1].z = 0;
  for (size_t i = n - 1; i-- > 0;) {
    z += L->surf[i].thickness;
    L->surf[i].z = z;
  }
  L->thickness = z;
  *out = L;
  return RTF_OK;
}

int lens_new_rows(const rtf_surface *surf, size_t n, const char *src, const int *rows,
                  const char *name, rtf_lens **lens, rtf_error *err) {
  rtf_surface *copy = rtf_malloc_array(n ? n : 1, sizeof *copy);
  if (!copy) return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
  if (n) memcpy(copy, surf, n * sizeof *copy);
  int st = finish(copy, n, src, rows, name, lens, err);
  rtf_free(copy);
  return st;
}

int rtf_lens_new(const rtf_surface *surf, size_t n, const char *name, rtf_lens **lens,
                 rtf_error *err) {
  rtf_surface *copy = rtf_malloc_array(n ? n : 1, sizeof *copy);
  if (!copy) return rtf_error_set(err, RTF_ENOMEM, "out of memory");
  if (n) memcpy(copy, surf, n * sizeof *copy);
  int st = finish(copy, n, name ? name : "lens", NULL, name, lens, err);
  rtf_free(copy);
  return st;
}

/* Reject text that is not plain UTF-8/ASCII: NUL bytes, UTF-16/32 byte order
 * marks. Returns RTF_OK or RTF_EPARSE. */
static int check_encoding(const char *text, size_t len, const char *src, rtf_error *err) {
  const unsigned char *u = (const unsigned char *)text;
  if (len >= 2 && ((u[0] == 0xFF && u[1] == 0xFE) || (u[0] == 0xFE && u[1] == 0xFF)))
    return rtf_error_set(err, RTF_EPARSE, "%s: UTF-16 text is not supported; save it as UTF-8",
                         src);
  size_t line = 1;
  for (size_t i = 0; i < len; i++) {
    if (u[i] == '\n') line++;
    if (u[i] == 0)
      return rtf_error_set(err, RTF_EPARSE,
                           "%s:%zu: NUL byte: not a text file (UTF-16 or binary?)", src, line);
    /* Other control bytes: binary data, whose bytes would otherwise end up
     * quoted raw in a "not a number" message. */
    if (u[i] < 0x20 && u[i] != '\n' && u[i] != '\r' && u[i] != '\t' && u[i] != '\f' && u[i] != '\v')
      return rtf_error_set(err, RTF_EPARSE, "%s:%zu: control byte 0x%02X: not a text file (binary?)",
                           src, line, u[i]);
  }
  return RTF_OK;
}

/* Bytes of leading white space in text[0..len) (the text need not end in NUL). */
static size_t blank_prefix(const char *text, size_t len) {
  size_t k = 0;
  while (k < len && (text[k] == ' ' || text[k] == '\t' || text[k] == '\r' || text[k] == '\n')) k++;
  return k;
}

static int json_num(json_t *obj, const char *key, int required, double dflt, double *v,
                    const char *src, size_t i, rtf_error *err) {
  json_t *x = json_object_get(obj, key);
  if (!x) {
    if (!required) {
      *v = dflt;
      return RTF_OK;
    }
    return rtf_error_set(err, RTF_EPARSE, "%s: surfaces[%zu]: missing \"%s\"", src, i, key);
  }
  if (!json_is_number(x))
    return rtf_error_set(err, RTF_EPARSE, "%s: surfaces[%zu].%s: not a number", src, i, key);
  *v = json_number_value(x);
  return RTF_OK;
}

/* The asphere keys of a surface: "aspheric", an array of at most
 * RTF_ASPHERE_MAX_TERMS numbers (coefficients of r^2, r^4, ...). Keys that
 * look like asphere data under another name are refused rather than ignored,
 * so that no aspheric file is ever traced as a sphere. */
static int json_coefs(json_t *obj, const char *name, int max, int pow0, int dpow, double *a,
                      const char *src, size_t i, rtf_error *err);

static int json_aspheric(json_t *obj, double *a, double *odd, const char *src, size_t i,
                         rtf_error *err) {
  const char *key;
  json_t *v;
  json_object_foreach(obj, key, v) {
    if (!strcmp(key, "conic") || !strcmp(key, "aspheric") || !strcmp(key, "odd_aspheric"))
      continue;
    char low[64];
    size_t k = 0;
    for (; key[k] && k < sizeof low - 1; k++) low[k] = (char)tolower((unsigned char)key[k]);
    low[k] = 0;
    if (strstr(low, "conic") || strstr(low, "asph") || strstr(low, "coef") || !strcmp(low, "k"))
      return rtf_error_set(err, RTF_EPARSE,
                           "%s: surfaces[%zu]: unknown key \"%s\" (aspheres take \"conic\", "
                           "\"aspheric\" and \"odd_aspheric\", lenses/README.md)",
                           src, i, key);
  }
  int st = json_coefs(obj, "aspheric", RTF_ASPHERE_MAX_TERMS, 2, 2, a, src, i, err);
  if (st) return st;
  return json_coefs(obj, "odd_aspheric", RTF_ASPHERE_MAX_ODD, 1, 1, odd, src, i, err);
}

/* The array `name` of at most `max` numbers, the coefficients of r^pow0,
 * r^(pow0 + dpow), ...; absent means all zero. */
static int json_coefs(json_t *obj, const char *name, int max, int pow0, int dpow, double *a,
                      const char *src, size_t i, rtf_error *err) {
  json_t *x = json_object_get(obj, name);
  if (!x) return RTF_OK;
  if (!json_is_array(x))
    return rtf_error_set(err, RTF_EPARSE, "%s: surfaces[%zu].%s: not an array", src, i, name);
  size_t n = json_array_size(x);
  if (n > (size_t)max)
    return rtf_error_set(err, RTF_EPARSE,
                         "%s: surfaces[%zu].%s: %zu coefficients, at most %d (r^%d .. r^%d)", src,
                         i, name, n, max, pow0, pow0 + dpow * (max - 1));
  for (size_t j = 0; j < n; j++) {
    json_t *c = json_array_get(x, j);
    if (!json_is_number(c))
      return rtf_error_set(err, RTF_EPARSE, "%s: surfaces[%zu].%s[%zu]: not a number", src, i,
                           name, j);
    a[j] = json_number_value(c);
  }
  return RTF_OK;
}

int rtf_lens_parse_json(const char *text, size_t len, const char *src, rtf_lens **lens,
                        rtf_error *err) {
  *lens = NULL;
  if (!src) src = "lens";
  int st = check_encoding(text, len, src, err);
  if (st) return st;
  json_error_t je;
  unsigned long failed0 = rtf_alloc_failures();
  json_t *root = json_loadb(text, len, JSON_REJECT_DUPLICATES | JSON_DECODE_ANY, &je);
  if (!root) {
    /* jansson's lexer reports a failed allocation as a syntax error, and a
     * failed json_object() with no message at all: count failures instead. */
    if (rtf_alloc_failures() != failed0 || json_error_code(&je) == json_error_out_of_memory)
      return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory while parsing JSON", src);
    if (blank_prefix(text, len) == len)
      return rtf_error_set(err, RTF_EPARSE, "%s: empty file", src);
    return rtf_error_set(err, RTF_EPARSE, "%s:%d:%d: %s", src, je.line, je.column, je.text);
  }
  rtf_surface *surf = NULL;
  warn_list warns = {0};
  /* The keys this reader knows; "metadata" is in the shipped files and the
   * source files they come from, and deliberately not read (lenses/README.md). */
  static const char *const top_keys[] = {"surfaces", "name", "description", "metadata"};
  static const char *const surf_keys[] = {"radius", "thickness", "ior", "semi_aperture", "abbe",
                                          "conic", "aspheric", "odd_aspheric"};
  if (!json_is_object(root)) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: top level is not a JSON object", src);
    goto done;
  }
  json_t *arr = json_object_get(root, "surfaces");
  if (!json_is_array(arr)) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: missing array \"surfaces\"", src);
    goto done;
  }
  size_t n = json_array_size(arr);
  if (n == 0) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: \"surfaces\" is empty", src);
    goto done;
  }
  surf = rtf_calloc(n, sizeof *surf);
  if (!surf) {
    st = rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
    goto done;
  }
  for (size_t i = 0; i < n; i++) {
    json_t *s = json_array_get(arr, i);
    if (!json_is_object(s)) {
      st = rtf_error_set(err, RTF_EPARSE, "%s: surfaces[%zu]: not an object", src, i);
      goto done;
    }
    if ((st = json_num(s, "radius", 1, 0, &surf[i].radius, src, i, err)) ||
        (st = json_num(s, "thickness", 1, 0, &surf[i].thickness, src, i, err)) ||
        (st = json_num(s, "ior", 1, 0, &surf[i].ior, src, i, err)) ||
        (st = json_num(s, "semi_aperture", 1, 0, &surf[i].semi_aperture, src, i, err)) ||
        (st = json_num(s, "abbe", 0, 0, &surf[i].abbe, src, i, err)) ||
        (st = json_num(s, "conic", 0, 0, &surf[i].conic, src, i, err)) ||
        (st = json_aspheric(s, surf[i].asph, surf[i].odd, src, i, err)))
      goto done;
    char where[300];
    snprintf(where, sizeof where, "%s: surfaces[%zu]", src, i);
    if ((st = warn_unknown_keys(&warns, s, surf_keys, sizeof surf_keys / sizeof *surf_keys, where,
                                err)))
      goto done;
  }
  if ((st = warn_unknown_keys(&warns, root, top_keys, 4, src, err))) goto done;
  json_t *jn = json_object_get(root, "name");
  const char *name = json_is_string(jn) ? json_string_value(jn) : src;
  st = finish(surf, n, src, NULL, name, lens, err);
  if (!st) {
    json_t *jd = json_object_get(root, "description");
    if (json_is_string(jd) && !((*lens)->description = dupstr(json_string_value(jd)))) {
      rtf_lens_free(*lens);
      *lens = NULL;
      st = rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
    }
  }
  if (!st) {
    (*lens)->nread_warnings = warns.n;
    (*lens)->read_warnings = warns.msg; /* taken over */
    warns.msg = NULL;
  }
done:
  warn_free(&warns);
  rtf_free(surf);
  json_decref(root);
  return st;
}

/* pbrt "realistic" .dat: '#' comments, rows "radius thickness ior aperture-diameter",
 * scene -> film; an optional fifth column is an Abbe number. */
int rtf_lens_parse_dat(const char *text, size_t len, const char *src, rtf_lens **lens,
                       rtf_error *err) {
  *lens = NULL;
  if (!src) src = "lens";
  int st = check_encoding(text, len, src, err);
  if (st) return st;
  size_t cap = 16, n = 0;
  rtf_surface *surf = rtf_calloc(cap, sizeof *surf);
  int *rows = rtf_malloc_array(cap, sizeof *rows);
  if (!surf || !rows) {
    st = rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
    goto done;
  }
  const char *p = text, *end = text + len;
  int line = 0;
  while (p < end) {
    const char *eol = memchr(p, '\n', (size_t)(end - p));
    if (!eol) eol = end;
    line++;
    char buf[1024];
    size_t l = (size_t)(eol - p);
    if (l >= sizeof buf) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%d: line longer than %zu bytes", src, line,
                         sizeof buf - 1);
      goto done;
    }
    memcpy(buf, p, l);
    buf[l] = '\0';
    p = eol < end ? eol + 1 : end;
    char *hash = strchr(buf, '#');
    if (hash) *hash = '\0';
    char *q = buf;
    double v[6];
    int k = 0;
    for (;;) {
      while (isspace((unsigned char)*q)) q++;
      if (!*q) break;
      char *e;
      errno = 0;
      double x = strtod(q, &e);
      if (e == q || (*e && !isspace((unsigned char)*e))) {
        char tok[32];
        size_t tl = strcspn(q, " \t\r\n");
        snprintf(tok, sizeof tok, "%.*s", (int)(tl < 31 ? tl : 31), q);
        st = rtf_error_set(err, RTF_EPARSE, "%s:%d: field %d: '%s' is not a number", src, line,
                           k + 1, tok);
        goto done;
      }
      if (!isfinite(x) || errno == ERANGE) {
        st = rtf_error_set(err, RTF_EPARSE, "%s:%d: field %d: %g is not a finite number", src,
                           line, k + 1, x);
        goto done;
      }
      if (k == 6) break;
      v[k++] = x;
      q = e;
    }
    if (k == 0) continue;
    if (k != 4 && k != 5) {
      st = rtf_error_set(err, RTF_EPARSE,
                         "%s:%d: %d fields; a row needs 4 (radius thickness ior aperture) or 5 "
                         "(... abbe)",
                         src, line, k > 5 ? 6 : k);
      goto done;
    }
    if (n == cap) {
      rtf_surface *ns = rtf_realloc(surf, 2 * cap * sizeof *surf);
      if (ns) surf = ns;
      int *nr = ns ? rtf_realloc(rows, 2 * cap * sizeof *rows) : NULL;
      if (!ns || !nr) {
        st = rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
        goto done;
      }
      rows = nr;
      cap *= 2;
    }
    memset(&surf[n], 0, sizeof surf[n]);
    surf[n].radius = v[0];
    surf[n].thickness = v[1];
    surf[n].ior = v[2];
    surf[n].semi_aperture = v[3] / 2;
    surf[n].abbe = k == 5 ? v[4] : 0;
    rows[n] = line;
    n++;
  }
  if (n == 0) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: no surface rows (empty or only comments)", src);
    goto done;
  }
  st = finish(surf, n, src, rows, src, lens, err);
done:
  rtf_free(surf);
  rtf_free(rows);
  return st;
}

static int is_file(const char *p) {
  struct stat sb;
  return stat(p, &sb) == 0 && S_ISREG(sb.st_mode);
}

/* Try dir/name, dir/name.json, dir/name.dat: 1 and *path set when found, 0
 * when not, -1 when out of memory (never mistaken for "not found"). */
static int try_dir(const char *dir, size_t dlen, const char *name, char **path) {
  static const char *ext[] = {"", ".json", ".dat", ".zmx"};
  size_t nl = strlen(name);
  char *buf = rtf_malloc(dlen + nl + 8);
  if (!buf) return -1;
  for (int i = 0; i < 4; i++) {
    if (dlen) {
      memcpy(buf, dir, dlen);
      buf[dlen] = '/';
      memcpy(buf + dlen + 1, name, nl);
      strcpy(buf + dlen + 1 + nl, ext[i]);
    } else {
      memcpy(buf, name, nl);
      strcpy(buf + nl, ext[i]);
    }
    if (is_file(buf)) {
      *path = buf;
      return 1;
    }
  }
  rtf_free(buf);
  return 0;
}

#ifndef RTF_DATADIR
#define RTF_DATADIR "/usr/local/share/raytransfer"
#endif

int rtf_lens_resolve(const char *name, char **path, rtf_error *err) {
  *path = NULL;
  if (!name || !*name) return rtf_error_set(err, RTF_EINVAL, "empty lens name");
  char *p = NULL;
  int r;
#define TRY(dir, dlen)                  \
  if ((r = try_dir(dir, dlen, name, &p))) \
    goto found
  TRY("", 0);
  if (!strchr(name, '/')) {
    TRY("lenses", 6);
    const char *env = getenv("RTF_LENS_PATH");
    while (env && *env) {
      size_t l = strcspn(env, ":");
      if (l) TRY(env, l);
      env += l;
      if (*env == ':') env++;
    }
    const char *dd = RTF_DATADIR "/lenses";
    TRY(dd, strlen(dd));
#ifdef RTF_SRC_LENSES
    /* An uninstalled build also finds the lenses of its own source tree. */
    TRY(RTF_SRC_LENSES, strlen(RTF_SRC_LENSES));
#endif
  }
#undef TRY
  return rtf_error_set(err, RTF_EIO,
                       "lens '%s' not found (looked in ., ./lenses, $RTF_LENS_PATH and %s/lenses)",
                       name, RTF_DATADIR);
found:
  if (r < 0) return rtf_error_set(err, RTF_ENOMEM, "lens '%s': out of memory", name);
  *path = p;
  return RTF_OK;
}

int rtf_lens_load(const char *name, rtf_lens **lens, rtf_error *err) {
  *lens = NULL;
  char *path, *text;
  size_t len;
  int st = rtf_lens_resolve(name, &path, err);
  if (st) return st;
  if ((st = rtf_read_file(path, &text, &len, err))) {
    rtf_free(path);
    return st;
  }
  size_t k = blank_prefix(text, len), pl = strlen(path);
  int zmx_ext = pl >= 4 && !strcasecmp(path + pl - 4, ".zmx");
  if (zmx_ext || rtf_zmx_sniff(text, len)) st = rtf_lens_parse_zmx(text, len, path, lens, err);
  else if (k < len && text[k] == '{') st = rtf_lens_parse_json(text, len, path, lens, err);
  else st = rtf_lens_parse_dat(text, len, path, lens, err);
  rtf_free(text);
  if (st) {
    rtf_free(path);
    return st;
  }
  (*lens)->path = path;
  return RTF_OK;
}

double rtf_lens_ior(const rtf_lens *lens, size_t i, double wl) {
  const rtf_surface *s = &lens->surf[i];
  if (s->abbe <= 0 || !(wl > 0) || wl == RTF_LENS_REF_WAVELENGTH_NM) return s->ior;
  /* Cauchy n = A + B/l^2 through n(550) with n_F - n_C = (n - 1)/V, F = 486.1 nm,
   * C = 656.3 nm (the Fraunhofer lines of the Abbe number's definition). */
  const double lf = 486.1e-3, lc = 656.3e-3, l0 = RTF_LENS_REF_WAVELENGTH_NM * 1e-3;
  double B = (s->ior - 1) / s->abbe / (1 / (lf * lf) - 1 / (lc * lc));
  double A = s->ior - B / (l0 * l0), l = wl * 1e-3;
  return A + B / (l * l);
}

double rtf_lens_ior_before(const rtf_lens *lens, size_t i, double wl) {
  return i == 0 ? 1.0 : rtf_lens_ior(lens, i - 1, wl);
}

/* 2x2 matrices on (height, n*angle), row major. */
static void mat_mul(const double a[4], const double b[4], double r[4]) {
  double t[4] = {a[0] * b[0] + a[1] * b[2], a[0] * b[1] + a[1] * b[3],
                 a[2] * b[0] + a[3] * b[2], a[2] * b[1] + a[3] * b[3]};
  memcpy(r, t, sizeof t);
}

/* System matrix from vertex `from` to vertex `to` (file order, from <= to), scene
 * -> sensor, including refraction at `from` if `with_first`, and at `to`. */
static void abcd_range(const rtf_lens *L, double wl, size_t from, size_t to, int with_first,
                       double m[4]) {
  double M[4] = {1, 0, 0, 1};
  for (size_t i = from; i <= to; i++) {
    if (i > from) {
      double t[4] = {1, L->surf[i - 1].thickness / rtf_lens_ior(L, i - 1, wl), 0, 1};
      mat_mul(t, M, M);
    }
    if (i > from || with_first) {
      double n1 = rtf_lens_ior_before(L, i, wl), n2 = rtf_lens_ior(L, i, wl);
      /* An asphere's r^2 term adds 2 a1 to the paraxial curvature. */
      double r[4] = {1, 0, -(n2 - n1) * rtf_surface_paraxial_curvature(&L->surf[i]), 1};
      mat_mul(r, M, M);
    }
  }
  memcpy(m, M, 4 * sizeof *m);
}

int rtf_lens_paraxial(const rtf_lens *L, double wl, rtf_paraxial *p, rtf_error *err) {
  memset(p, 0, sizeof *p);
  double M[4];
  abcd_range(L, wl, 0, L->nsurf - 1, 1, M);
  memcpy(p->abcd, M, sizeof M);
  double A = M[0], B = M[1], C = M[2], D = M[3];
  /* Image space is air after the sensor-side vertex only if its medium is air;
   * the reduced-angle matrix handles any medium, n' scales the distances. */
  double n_img = rtf_lens_ior(L, L->nsurf - 1, wl);
  if (fabs(C) < 1e-12)
    return rtf_error_set(err, RTF_EINVAL, "%s: afocal lens (power %g): no focal length",
                         L->name, C);
  (void)B;
  p->efl_mm = -1 / C;
  p->bfl_mm = -A / C * n_img;
  p->ffl_mm = -D / C;
  p->total_track_mm = L->thickness;
  p->stop_surface = L->stop;
  const double S = L->surf[L->stop].semi_aperture;
  /* Entrance pupil: chief ray through the stop centre, seen from the scene. */
  double a[4];
  abcd_range(L, wl, 0, L->stop, 1, a);
  if (fabs(a[0]) < 1e-15)
    return rtf_error_set(err, RTF_EINVAL, "%s: entrance pupil at infinity", L->name);
  p->entrance_pupil_z_mm = L->thickness - a[1] / a[0];
  p->entrance_pupil_diameter_mm = 2 * S / fabs(a[0]);
  /* Exit pupil: from the stop to the sensor-side vertex, seen from the sensor. */
  double b[4];
  abcd_range(L, wl, L->stop, L->nsurf - 1, 0, b);
  if (fabs(b[3]) < 1e-15)
    return rtf_error_set(err, RTF_EINVAL, "%s: exit pupil at infinity", L->name);
  p->exit_pupil_z_mm = b[1] / b[3] * n_img;
  p->exit_pupil_diameter_mm = 2 * S / fabs(b[3]);
  p->fnumber = p->efl_mm / p->entrance_pupil_diameter_mm;
  return RTF_OK;
}

int rtf_lens_focus(const rtf_lens *L, double wl, double o, double *film, rtf_error *err) {
  double M[4];
  abcd_range(L, wl, 0, L->nsurf - 1, 1, M);
  double n_img = rtf_lens_ior(L, L->nsurf - 1, wl);
  if (!(o > 0))
    return rtf_error_set(err, RTF_EINVAL, "object distance %g mm must be positive", o);
  double num, den;
  if (isinf(o)) {
    num = M[0];
    den = M[2];
  } else {
    num = M[0] * o + M[1];
    den = M[2] * o + M[3];
  }
  if (fabs(den) < 1e-15)
    return rtf_error_set(err, RTF_ERANGE, "%s: an object at %g mm images at infinity", L->name, o);
  double t = -num / den * n_img;
  if (!(t > 0))
    return rtf_error_set(err, RTF_ERANGE,
                         "%s: an object at %g mm has a virtual image (%g mm): no film distance",
                         L->name, o, t);
  *film = t;
  return RTF_OK;
}

/* Sag of surface s at height h, positive toward the sensor (file direction). */
static double sag(const rtf_surface *s, double h) {
  double c = s->curvature;
  if (rtf_surface_is_aspheric(s)) {
    rtf_asphere a;
    rtf_surface_asphere(s, &a);
    double z = 0;
    rtf_asphere_sag(&a, h * h, &z, NULL); /* validated finite up to the semi-aperture */
    return z;
  }
  if (c == 0) return 0;
  double q = 1 - c * c * h * h;
  if (q < 0) q = 0;
  return c * h * h / (1 + sqrt(q));
}

/* Heights at which two neighbouring surfaces are compared: the gap between
 * two spheres (or a sphere and a plane) is not monotonic in h in general, so
 * it is sampled; a crossing narrower than h_max / SAG_SAMPLES in height and
 * shallower than the tolerance below is not worth a warning. */
#define SAG_SAMPLES 512
/* Overlaps below this (mm) are rounding in the prescription, not a fault. */
#define SAG_TOL_MM 1e-6

/* Where surfaces i and i + 1 overlap: the largest depth (mm) by which surface
 * i lies behind surface i + 1 (toward the sensor), and its height h. Heights
 * run over [lo, hi]. Returns 0 if they never overlap there. */
static double overlap(const rtf_lens *L, size_t i, double lo, double hi, double *h_at) {
  const rtf_surface *a = &L->surf[i], *b = &L->surf[i + 1];
  double worst = 0;
  for (int k = 0; k <= SAG_SAMPLES; k++) {
    double h = lo + (hi - lo) * k / SAG_SAMPLES;
    double d = sag(a, h) - (a->thickness + sag(b, h));
    if (d > worst) worst = d, *h_at = h;
  }
  return worst > SAG_TOL_MM ? worst : 0;
}

static int virtual_surface(const rtf_lens *L, size_t i) {
  const rtf_surface *s = &L->surf[i];
  if (s->is_stop || s->curvature != 0 || rtf_surface_is_aspheric(s)) return 0;
  const rtf_surface *p = i ? &L->surf[i - 1] : NULL;
  double nb = p ? p->ior : 1.0, vb = p ? p->abbe : 0.0;
  return s->ior == nb && s->abbe == vb;
}

size_t rtf_lens_warnings(const rtf_lens *L, char (*msgs)[RTF_ERROR_MSG_MAX], size_t max) {
  /* A warning is for a prescription no lens can have: two neighbouring
   * surfaces that cross where both exist (up to the smaller semi-aperture).
   * A meniscus whose edge passes the next vertex plane while the next surface
   * curves away with it is a normal shape and gets none. The stop is a hole,
   * not a surface: a lens surface passing through its plane inside the
   * opening is fine; passing it beyond the opening, within the lens's own
   * aperture, would cut through the diaphragm. */
  size_t k = 0;
  for (; k < L->nread_warnings && k < max; k++) memcpy(msgs[k], L->read_warnings[k], RTF_ERROR_MSG_MAX);
  for (size_t i = 0; i + 1 < L->nsurf && k < max; i++) {
    const rtf_surface *a = &L->surf[i], *b = &L->surf[i + 1];
    /* A virtual surface (flat, the same medium on both sides, not the stop:
     * a reference plane of a Zemax file, often at a negative thickness) is
     * no material: nothing can cross it. */
    if (virtual_surface(L, i) || virtual_surface(L, i + 1)) continue;
    double lo = 0, hi = fmin(a->semi_aperture, b->semi_aperture), h = 0;
    if (a->is_stop || b->is_stop) {
      const rtf_surface *stop = a->is_stop ? a : b, *glass = a->is_stop ? b : a;
      if (glass->is_stop || glass->semi_aperture <= stop->semi_aperture) continue;
      lo = stop->semi_aperture;
      hi = glass->semi_aperture;
    }
    double d = overlap(L, i, lo, hi, &h);
    if (d > 0)
      snprintf(msgs[k++], RTF_ERROR_MSG_MAX,
               "%s: surfaces %zu and %zu cross: at height %.4g mm surface %zu lies %.4g mm behind "
               "surface %zu (vertices %.4g mm apart)%s",
               L->path ? L->path : L->name, i, i + 1, h, i, d, i + 1, a->thickness,
               a->is_stop || b->is_stop ? ", beyond the opening of the stop" : "");
  }
  return k;
}

/* The shortest %g form of v that reads back as v (at most 17 digits). */
static void shortest(double v, char buf[40]) {
  for (int prec = 1; prec <= 17; prec++) {
    snprintf(buf, 40, "%.*g", prec, v);
    if (strtod(buf, NULL) == v) return;
  }
}

/* A JSON string literal of s (quoted, escaped) written to fp; 0 on success. */
static int put_string(FILE *fp, const char *s) {
  json_t *j = json_string(s ? s : "");
  char *t = j ? json_dumps(j, JSON_ENCODE_ANY) : NULL;
  json_decref(j);
  if (!t) return -1;
  int r = fputs(t, fp) < 0 ? -1 : 0;
  free(t);
  return r;
}

static int put_surface(FILE *fp, const rtf_surface *s, int last) {
  char b[5][40];
  shortest(s->radius, b[0]);
  shortest(s->thickness, b[1]);
  shortest(s->is_stop ? 0 : s->ior, b[2]);
  shortest(s->semi_aperture, b[3]);
  if (fprintf(fp, "    {\"radius\": %s, \"thickness\": %s, \"ior\": %s, \"semi_aperture\": %s",
              b[0], b[1], b[2], b[3]) < 0)
    return -1;
  if (s->abbe > 0 && !s->is_stop) {
    shortest(s->abbe, b[4]);
    if (fprintf(fp, ", \"abbe\": %s", b[4]) < 0) return -1;
  }
  if (s->conic != 0) {
    shortest(s->conic, b[4]);
    if (fprintf(fp, ", \"conic\": %s", b[4]) < 0) return -1;
  }
  int n = 0;
  for (int i = 0; i < RTF_ASPHERE_MAX_TERMS; i++)
    if (s->asph[i] != 0) n = i + 1;
  if (n) {
    if (fputs(",\n     \"aspheric\": [", fp) < 0) return -1;
    for (int i = 0; i < n; i++) {
      shortest(s->asph[i], b[4]);
      if (fprintf(fp, "%s%s", i ? ", " : "", b[4]) < 0) return -1;
    }
    if (fputc(']', fp) < 0) return -1;
  }
  n = 0;
  for (int i = 0; i < RTF_ASPHERE_MAX_ODD; i++)
    if (s->odd[i] != 0) n = i + 1;
  if (n) {
    if (fputs(",\n     \"odd_aspheric\": [", fp) < 0) return -1;
    for (int i = 0; i < n; i++) {
      shortest(s->odd[i], b[4]);
      if (fprintf(fp, "%s%s", i ? ", " : "", b[4]) < 0) return -1;
    }
    if (fputc(']', fp) < 0) return -1;
  }
  return fputs(last ? "}\n" : "},\n", fp) < 0 ? -1 : 0;
}

int rtf_lens_write_json(const rtf_lens *L, const char *path, rtf_error *err) {
  if (!L || !path) return rtf_error_set(err, RTF_EINVAL, "write lens: no lens or no path");
  /* The stop is written with ior 0 ("the medium before"), which reading the
   * file back resolves to the same lens only if the stop does not change it. */
  for (size_t i = 0; i < L->nsurf; i++) {
    const rtf_surface *s = &L->surf[i];
    double before = i ? L->surf[i - 1].ior : 1.0, abefore = i ? L->surf[i - 1].abbe : 0.0;
    if (s->is_stop && (s->ior != before || s->abbe != abefore))
      return rtf_error_set(err, RTF_EUNSUPPORTED,
                           "%s: surface %zu: a stop that changes the medium (ior %g after, %g "
                           "before) has no ISET JSON form",
                           path, i, s->ior, before);
  }
  rtf_outfile out;
  int st = rtf_outfile_open(&out, path, err);
  if (st) return st;
  FILE *fp = out.fp;
  int bad = fputs("{\n  \"name\": ", fp) < 0 || put_string(fp, L->name ? L->name : "lens");
  if (!bad && L->description)
    bad = fputs(",\n  \"description\": ", fp) < 0 || put_string(fp, L->description);
  if (!bad) bad = fputs(",\n  \"surfaces\": [\n", fp) < 0;
  for (size_t i = 0; !bad && i < L->nsurf; i++)
    bad = put_surface(fp, &L->surf[i], i + 1 == L->nsurf);
  if (!bad) bad = fputs("  ]\n}\n", fp) < 0;
  if (bad) {
    rtf_outfile_abort(&out);
    return rtf_error_set(err, RTF_EIO, "%s: write failed", path);
  }
  return rtf_outfile_commit(&out, err);
}
