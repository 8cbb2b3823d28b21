/* raydata.c: the in-memory ray data set and its two file formats. Every way in
 * (append, the text reader, the binary reader) enforces the invariants listed
 * in raydata.h, so code that receives an rtf_raydata never re-checks them, and
 * a set that passes rtf_raydata_check writes and reads back bit for bit. */
#include "raydata.h"

#include <errno.h>
#include <float.h>
#include <stdarg.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "fileio.h"

/* Column names as in the Zemax header, used in messages. */
static const char *const field_name[14] = {"Count", "x",   "y",   "z",   "dx",  "dy",  "dz",
                                           "x'",    "y'",  "z'",  "dx'", "dy'", "dz'", "err"};

/* The twelve double columns in file order: in x..dz, out x..dz. */
static void columns(const rtf_raydata *rd, double *c[12]) {
  const rtf_raybatch *b[2] = {&rd->in, &rd->out};
  for (int k = 0; k < 2; k++) {
    c[6 * k + 0] = b[k]->ox;
    c[6 * k + 1] = b[k]->oy;
    c[6 * k + 2] = b[k]->oz;
    c[6 * k + 3] = b[k]->dx;
    c[6 * k + 4] = b[k]->dy;
    c[6 * k + 5] = b[k]->dz;
  }
}

static double **column_slot(rtf_raydata *rd, int j) {
  rtf_raybatch *b = j < 6 ? &rd->in : &rd->out;
  switch (j % 6) {
  case 0: return &b->ox;
  case 1: return &b->oy;
  case 2: return &b->oz;
  case 3: return &b->dx;
  case 4: return &b->dy;
  default: return &b->dz;
  }
}

void rtf_raydata_plan_default(rtf_raydata_plan *plan) {
  memset(plan, 0, sizeof *plan);
  plan->heights = 51;
  plan->rings = 30;
  plan->angle_factor = 18;
  plan->max_height_mm = 0;
  plan->margin = 0.05;
  plan->input_offset_mm = 0;
  plan->output = RTF_RAYDATA_PLANE;
  plan->output_offset_mm = 0;
  plan->sphere_radius_mm = NAN;
  plan->sphere_centre_mm = NAN;
}

size_t rtf_raydata_plan_rays_per_height(const rtf_raydata_plan *plan) {
  /* 1 + f * R (R + 1) / 2, with every step checked against overflow. */
  size_t r = plan->rings, f = plan->angle_factor;
  if (r == SIZE_MAX) return 0;
  size_t a = r, b = r + 1;
  if (a % 2 == 0) a /= 2; else b /= 2;
  if (a && b > SIZE_MAX / a) return 0;
  size_t t = a * b;
  if (f && t > SIZE_MAX / f) return 0;
  t *= f;
  if (t == SIZE_MAX) return 0;
  return t + 1;
}

int rtf_raydata_new(size_t cap, rtf_raydata **out, rtf_error *err) {
  *out = NULL;
  rtf_raydata *rd = rtf_calloc(1, sizeof *rd);
  if (!rd) return rtf_error_set(err, RTF_ENOMEM, "ray data set: out of memory");
  rd->failed_have_input = 1;
  rd->thickness_mm = NAN;
  rd->planeoffsetinput_mm = NAN;
  rd->planeoffsetoutput_mm = NAN;
  rd->output = RTF_RAYDATA_PLANE;
  rd->sphere_radius_mm = NAN;
  rd->sphere_centre_mm = NAN;
  rd->wavelength_nm = NAN;
  rd->plan.max_height_mm = NAN;
  rd->plan.margin = NAN;
  rd->plan.input_offset_mm = NAN;
  rd->plan.output_offset_mm = NAN;
  rd->plan.sphere_radius_mm = NAN;
  rd->plan.sphere_centre_mm = NAN;
  int st = rtf_raydata_reserve(rd, cap ? cap : 16, err);
  if (st != RTF_OK) {
    rtf_raydata_free(rd);
    return st;
  }
  *out = rd;
  return RTF_OK;
}

void rtf_raydata_free(rtf_raydata *rd) {
  if (!rd) return;
  for (int j = 0; j < 12; j++) rtf_free(*column_slot(rd, j));
  rtf_free(rd->pass);
  rtf_free(rd->height);
  rtf_free(rd->name);
  rtf_free(rd);
}

int rtf_raydata_reserve(rtf_raydata *rd, size_t cap, rtf_error *err) {
  if (cap <= rd->cap && rd->pass) return RTF_OK;
  if (cap > SIZE_MAX / sizeof(double))
    return rtf_error_set(err, RTF_ENOMEM, "ray data set: %zu rays do not fit in memory", cap);
  /* Each realloc either moves its column intact or leaves it alone, so a
   * failure part-way leaves every column valid and at least rd->cap long. */
  for (int j = 0; j < 12; j++) {
    double **slot = column_slot(rd, j);
    double *p = rtf_realloc(*slot, cap * sizeof(double));
    if (!p) return rtf_error_set(err, RTF_ENOMEM, "ray data set: out of memory for %zu rays", cap);
    *slot = p;
  }
  uint8_t *pass = rtf_realloc(rd->pass, cap);
  if (!pass) return rtf_error_set(err, RTF_ENOMEM, "ray data set: out of memory for %zu rays", cap);
  rd->pass = pass;
  uint32_t *h = rtf_realloc(rd->height, cap * sizeof *h);
  if (!h) return rtf_error_set(err, RTF_ENOMEM, "ray data set: out of memory for %zu rays", cap);
  rd->height = h;
  rd->cap = cap;
  return RTF_OK;
}

/* Length of a valid UTF-8 sequence at p (of at most n bytes), 0 if invalid. */
static size_t utf8_len(const unsigned char *p, size_t n) {
  unsigned char c = p[0];
  size_t len;
  unsigned cp;
  if (c < 0x80) return 1;
  if (c >= 0xc2 && c <= 0xdf) { len = 2; cp = c & 0x1f; }
  else if (c >= 0xe0 && c <= 0xef) { len = 3; cp = c & 0x0f; }
  else if (c >= 0xf0 && c <= 0xf4) { len = 4; cp = c & 0x07; }
  else return 0;
  if (len > n) return 0;
  for (size_t i = 1; i < len; i++) {
    if ((p[i] & 0xc0) != 0x80) return 0;
    cp = (cp << 6) | (p[i] & 0x3f);
  }
  if ((len == 3 && cp < 0x800) || (len == 4 && (cp < 0x10000 || cp > 0x10ffff)) ||
      (cp >= 0xd800 && cp <= 0xdfff))
    return 0; /* overlong, out of range or a surrogate */
  return len;
}

/* A name goes on one "# lens:" line and must read back the same: valid
 * UTF-8, no control characters, not empty, no blanks at either end. */
static int name_ok(const char *s) {
  size_t n = strlen(s);
  if (n == 0 || s[0] == ' ' || s[n - 1] == ' ') return 0;
  for (size_t i = 0; i < n;) {
    const unsigned char *p = (const unsigned char *)s + i;
    if (*p < 0x20 || *p == 0x7f) return 0;
    size_t k = utf8_len(p, n - i);
    if (k == 0) return 0;
    i += k;
  }
  return 1;
}

int rtf_raydata_set_name(rtf_raydata *rd, const char *name, rtf_error *err) {
  if (name && !name_ok(name))
    return rtf_error_set(err, RTF_EINVAL, "lens name is empty, has blanks at an end, a control character or invalid UTF-8");
  char *copy = NULL;
  if (name) {
    size_t n = strlen(name) + 1;
    copy = rtf_malloc(n);
    if (!copy) return rtf_error_set(err, RTF_ENOMEM, "lens name: out of memory");
    memcpy(copy, name, n);
  }
  rtf_free(rd->name);
  rd->name = copy;
  return RTF_OK;
}

/* The per-ray invariants of raydata.h for ray values v[12] (in, out) given
 * the previous ray (prev_h, prev_y; i == 0 means none). Returns NULL or a
 * static description of what is wrong. */
static const char *ray_problem(const double v[12], int pass, size_t h, int failed_have_input,
                               size_t i, size_t prev_h, double prev_y) {
  if (i == 0 ? h != 0 : (h != prev_h && h != prev_h + 1))
    return "height index must start at 0 and grow by 0 or 1 from ray to ray";
  if (i > 0 && h == prev_h && v[1] != prev_y)
    return "input y differs from the previous ray of the same height";
  if (i > 0 && h != prev_h && v[1] == prev_y)
    return "a new height must have a different input y from the previous one";
  if (pass) {
    for (int j = 0; j < 12; j++)
      if (!isfinite(v[j])) return "a passing ray needs twelve finite numbers";
    return NULL;
  }
  for (int j = 0; j < 3; j++)
    if (!isfinite(v[j])) return "a failed ray needs a finite input position";
  for (int j = 3; j < 6; j++) {
    if (failed_have_input && !isfinite(v[j]))
      return "a failed ray needs a finite input direction (failed_have_input is set)";
    if (!failed_have_input && !isnan(v[j]))
      return "a failed ray's input direction must be NaN (failed_have_input is not set)";
  }
  for (int j = 6; j < 12; j++)
    if (!isnan(v[j])) return "a failed ray's outputs must be NaN";
  return NULL;
}

int rtf_raydata_append(rtf_raydata *rd, const double in[6], const double *out, size_t height,
                       rtf_error *err) {
  double v[12];
  for (int j = 0; j < 6; j++) v[j] = in[j];
  for (int j = 0; j < 6; j++) v[6 + j] = out ? out[j] : NAN;
  size_t i = rd->n;
  const char *why = ray_problem(v, out != NULL, height, rd->failed_have_input, i,
                                i ? rd->height[i - 1] : 0, i ? rd->in.oy[i - 1] : 0);
  if (why) return rtf_error_set(err, RTF_EINVAL, "ray %zu: %s", i, why);
  if (height > UINT32_MAX)
    return rtf_error_set(err, RTF_EINVAL, "ray %zu: height index %zu too large", i, height);
  if (i == rd->cap) {
    size_t cap = rd->cap < 16 ? 16 : rd->cap + rd->cap / 2;
    int st = rtf_raydata_reserve(rd, cap, err);
    if (st != RTF_OK) return st;
  }
  double *c[12];
  columns(rd, c);
  for (int j = 0; j < 12; j++) c[j][i] = v[j];
  rd->pass[i] = out != NULL;
  rd->height[i] = (uint32_t)height;
  rd->n = i + 1;
  rd->nheights = height + 1;
  rd->in.n = rd->out.n = rd->n;
  return RTF_OK;
}

/* Metadata: numbers unknown (NaN) or in their domain. */
static const char *meta_problem(const rtf_raydata *rd) {
  if (!isnan(rd->thickness_mm) && !(isfinite(rd->thickness_mm) && rd->thickness_mm >= 0))
    return "thickness_mm must be a finite number >= 0 (or NaN, unknown)";
  if (isinf(rd->planeoffsetinput_mm) || isinf(rd->planeoffsetoutput_mm))
    return "plane offsets must be finite (or NaN, unknown)";
  if (!isnan(rd->wavelength_nm) && !(isfinite(rd->wavelength_nm) && rd->wavelength_nm > 0))
    return "wavelength_nm must be a finite number > 0 (or NaN, unknown)";
  if (rd->output != RTF_RAYDATA_PLANE && rd->output != RTF_RAYDATA_SPHERE &&
      rd->output != RTF_RAYDATA_FRONT)
    return "output surface kind is not plane, sphere or front";
  if (rd->output == RTF_RAYDATA_SPHERE &&
      !(isfinite(rd->sphere_radius_mm) && rd->sphere_radius_mm > 0 &&
        isfinite(rd->sphere_centre_mm)))
    return "an output sphere needs a finite radius > 0 and a finite centre";
  if (isinf(rd->plan.max_height_mm) || rd->plan.max_height_mm < 0)
    return "plan max_height_mm must be finite and >= 0 (or NaN, unknown)";
  if (isinf(rd->plan.margin) || rd->plan.margin < 0)
    return "plan margin must be finite and >= 0 (or NaN, unknown)";
  if (rd->name && !name_ok(rd->name))
    return "lens name is empty, has blanks at an end, a control character or invalid UTF-8";
  return NULL;
}

int rtf_raydata_check(const rtf_raydata *rd, rtf_error *err) {
  if (!rd) return rtf_error_set(err, RTF_EINVAL, "ray data set is NULL");
  const char *why = meta_problem(rd);
  if (why) return rtf_error_set(err, RTF_EINVAL, "ray data set: %s", why);
  if (rd->in.n != rd->n || rd->out.n != rd->n)
    return rtf_error_set(err, RTF_EINVAL, "ray data set: in.n %zu and out.n %zu differ from n %zu",
                         rd->in.n, rd->out.n, rd->n);
  if (rd->n > rd->cap || (rd->n && !rd->pass))
    return rtf_error_set(err, RTF_EINVAL, "ray data set: %zu rays but room for %zu", rd->n,
                         rd->cap);
  double *c[12];
  columns(rd, c);
  for (size_t i = 0; i < rd->n; i++) {
    double v[12];
    for (int j = 0; j < 12; j++) v[j] = c[j][i];
    if (rd->pass[i] > 1)
      return rtf_error_set(err, RTF_EINVAL, "ray %zu: pass flag %u is not 0 or 1", i,
                           (unsigned)rd->pass[i]);
    why = ray_problem(v, rd->pass[i], rd->height[i], rd->failed_have_input, i,
                      i ? rd->height[i - 1] : 0, i ? c[1][i - 1] : 0);
    if (why) return rtf_error_set(err, RTF_EINVAL, "ray %zu: %s", i, why);
  }
  size_t nh = rd->n ? (size_t)rd->height[rd->n - 1] + 1 : 0;
  if (rd->nheights != nh)
    return rtf_error_set(err, RTF_EINVAL, "ray data set: nheights %zu but the rays have %zu",
                         rd->nheights, nh);
  return RTF_OK;
}

int rtf_raydata_height_range(const rtf_raydata *rd, size_t h, size_t *begin, size_t *end,
                             rtf_error *err) {
  if (h >= rd->nheights)
    return rtf_error_set(err, RTF_ERANGE, "height index %zu: the data set has %zu heights", h,
                         rd->nheights);
  /* First ray with height >= key, for key = h and h + 1. */
  size_t lo = 0, hi = rd->n;
  while (lo < hi) {
    size_t mid = lo + (hi - lo) / 2;
    if (rd->height[mid] < h) lo = mid + 1; else hi = mid;
  }
  *begin = lo;
  hi = rd->n;
  while (lo < hi) {
    size_t mid = lo + (hi - lo) / 2;
    if (rd->height[mid] <= h) lo = mid + 1; else hi = mid;
  }
  *end = lo;
  return RTF_OK;
}

size_t rtf_raydata_count_pass(const rtf_raydata *rd) {
  size_t k = 0;
  for (size_t i = 0; i < rd->n; i++) k += rd->pass[i];
  return k;
}

/* ------------------------------------------------------------------------ */
/* Text format                                                               */

/* What a reader is looking at: the text, the line being parsed, messages. */
typedef struct text_cursor {
  const char *source;
  size_t line;
  rtf_error *err;
} text_cursor;

static int perr(const text_cursor *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static int perr(const text_cursor *c, const char *fmt, ...) {
  char msg[RTF_ERROR_MSG_MAX];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(msg, sizeof msg, fmt, ap);
  va_end(ap);
  return rtf_error_set(c->err, RTF_EPARSE, "%s:%zu: %s", c->source, c->line, msg);
}

/* Copy a token for messages: at most 40 bytes, non-printables as '?'. */
static void quote_token(const char *t, size_t n, char out[48]) {
  size_t k = n < 40 ? n : 40;
  for (size_t i = 0; i < k; i++) {
    unsigned char ch = (unsigned char)t[i];
    out[i] = (ch < 0x20 || ch >= 0x7f) ? '?' : (char)ch;
  }
  if (n > 40) {
    memcpy(out + 40, "...", 3);
    k = 43;
  }
  out[k] = '\0';
}

/* Parse one number token with strtod. Denormals (ERANGE with a tiny result)
 * are kept: %.17g writes them and they must read back. Returns 0 or -1. */
static int parse_number(const char *t, size_t n, double *v) {
  char buf[128];
  if (n == 0 || n >= sizeof buf) return -1;
  memcpy(buf, t, n);
  buf[n] = '\0';
  char *end;
  errno = 0;
  double x = strtod(buf, &end);
  if (end != buf + n) return -1;
  if (errno == ERANGE && !(fabs(x) <= DBL_MIN)) return -1; /* overflow */
  *v = x;
  return 0;
}

/* Encoding check of one line (without its '\n'): no NUL, no stray CR, valid
 * UTF-8. */
static int check_line_bytes(const text_cursor *c, const char *s, size_t n) {
  for (size_t i = 0; i < n;) {
    unsigned char ch = (unsigned char)s[i];
    if (ch >= 0x20 && ch < 0x80) { /* printable ASCII: nearly every byte */
      i++;
      continue;
    }
    if (ch == 0)
      return perr(c, "NUL byte at column %zu: binary data or UTF-16 text, not a ray data text "
                     "file", i + 1);
    if (ch == '\r')
      return perr(c, "carriage return at column %zu inside a line (only LF or CRLF line ends "
                     "are accepted)", i + 1);
    size_t k = utf8_len((const unsigned char *)s + i, n - i);
    if (k == 0)
      return perr(c, "byte 0x%02x at column %zu is not valid UTF-8 (binary data or another "
                     "encoding)", ch, i + 1);
    i += k;
  }
  return 0;
}

/* Split a line into blank/tab separated tokens; returns the count (up to max;
 * max + 1 means "more"). */
static int split(const char *s, size_t n, const char *tok[], size_t len[], int max) {
  int k = 0;
  size_t i = 0;
  while (i < n) {
    while (i < n && (s[i] == ' ' || s[i] == '\t')) i++;
    if (i == n) break;
    size_t b = i;
    while (i < n && s[i] != ' ' && s[i] != '\t') i++;
    if (k == max) return max + 1;
    tok[k] = s + b;
    len[k] = i - b;
    k++;
  }
  return k;
}

static int is_blank(const char *s, size_t n) {
  for (size_t i = 0; i < n; i++)
    if (s[i] != ' ' && s[i] != '\t') return 0;
  return 1;
}

/* Which "# key:" lines were seen, to refuse duplicates. */
enum {
  META_LENS, META_THICKNESS, META_OFFIN, META_OFFOUT, META_OUTPUT, META_WAVELENGTH,
  META_PLAN, META_FAILED, META_COUNT
};
static const char *const meta_key[META_COUNT] = {
    "lens", "thickness_mm", "planeoffsetinput_mm", "planeoffsetoutput_mm", "output",
    "wavelength_nm", "plan", "failed_rays"};

static int meta_number(const text_cursor *c, const char *key, const char *tok[], size_t len[],
                       int k, double *v) {
  char q[48];
  if (k != 1) return perr(c, "# %s: needs exactly one number, found %d fields", key, k);
  if (parse_number(tok[0], len[0], v) != 0 || !isfinite(*v)) {
    quote_token(tok[0], len[0], q);
    return perr(c, "# %s: '%s' is not a finite number", key, q);
  }
  return 0;
}

/* An unsigned count written by the plan line. */
static int meta_count(const text_cursor *c, const char *what, const char *t, size_t n,
                      size_t *v) {
  char q[48];
  double x;
  if (parse_number(t, n, &x) != 0 || !(x >= 0 && x <= 4294967295.0) || x != floor(x)) {
    quote_token(t, n, q);
    return perr(c, "# plan: %s '%s' is not a whole number in [0, 4294967295]", what, q);
  }
  *v = (size_t)x;
  return 0;
}

/* One "# ..." line above the header; s points after '#'. Lines that are not
 * "key: value" with a known key are comments. */
static int parse_meta(const text_cursor *c, const char *s, size_t n, rtf_raydata *rd,
                      int seen[META_COUNT], int *failed_flag, rtf_error *err) {
  size_t i = 0;
  while (i < n && (s[i] == ' ' || s[i] == '\t')) i++;
  int key = -1;
  for (int k = 0; k < META_COUNT; k++) {
    size_t kl = strlen(meta_key[k]);
    if (n - i > kl && !memcmp(s + i, meta_key[k], kl) && s[i + kl] == ':') {
      key = k;
      i += kl + 1;
      break;
    }
  }
  if (key < 0) return 0;
  if (seen[key]) return perr(c, "# %s: given twice", meta_key[key]);
  seen[key] = 1;
  const char *tok[16];
  size_t len[16];
  int k = split(s + i, n - i, tok, len, 15);
  char q[48];
  switch (key) {
  case META_LENS: {
    while (i < n && (s[i] == ' ' || s[i] == '\t')) i++;
    size_t e = n;
    while (e > i && (s[e - 1] == ' ' || s[e - 1] == '\t')) e--;
    if (e == i) return perr(c, "# lens: empty name");
    char *name = rtf_malloc(e - i + 1);
    if (!name) return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", c->source);
    memcpy(name, s + i, e - i);
    name[e - i] = '\0';
    if (!name_ok(name)) {
      rtf_free(name);
      return perr(c, "# lens: name contains a control character");
    }
    rtf_free(rd->name);
    rd->name = name;
    return 0;
  }
  case META_THICKNESS:
    if (meta_number(c, meta_key[key], tok, len, k, &rd->thickness_mm)) return RTF_EPARSE;
    if (rd->thickness_mm < 0) return perr(c, "# thickness_mm: %.17g is negative", rd->thickness_mm);
    return 0;
  case META_OFFIN: return meta_number(c, meta_key[key], tok, len, k, &rd->planeoffsetinput_mm);
  case META_OFFOUT: return meta_number(c, meta_key[key], tok, len, k, &rd->planeoffsetoutput_mm);
  case META_WAVELENGTH:
    if (meta_number(c, meta_key[key], tok, len, k, &rd->wavelength_nm)) return RTF_EPARSE;
    if (rd->wavelength_nm <= 0)
      return perr(c, "# wavelength_nm: %.17g must be positive", rd->wavelength_nm);
    return 0;
  case META_OUTPUT:
    if (k == 1 && len[0] == 5 && !memcmp(tok[0], "plane", 5)) {
      rd->output = RTF_RAYDATA_PLANE;
      return 0;
    }
    if (k == 1 && len[0] == 5 && !memcmp(tok[0], "front", 5)) {
      rd->output = RTF_RAYDATA_FRONT;
      return 0;
    }
    if (k == 3 && len[0] == 6 && !memcmp(tok[0], "sphere", 6)) {
      double r, ctr;
      if (parse_number(tok[1], len[1], &r) != 0 || !isfinite(r) || r <= 0) {
        quote_token(tok[1], len[1], q);
        return perr(c, "# output: sphere radius '%s' is not a finite number > 0", q);
      }
      if (parse_number(tok[2], len[2], &ctr) != 0 || !isfinite(ctr)) {
        quote_token(tok[2], len[2], q);
        return perr(c, "# output: sphere centre '%s' is not a finite number", q);
      }
      rd->output = RTF_RAYDATA_SPHERE;
      rd->sphere_radius_mm = r;
      rd->sphere_centre_mm = ctr;
      return 0;
    }
    return perr(c, "# output: expected 'plane', 'front' or 'sphere RADIUS_MM CENTRE_MM'");
  case META_FAILED:
    if (k == 1 && len[0] == 10 && !memcmp(tok[0], "with_input", 10)) *failed_flag = 1;
    else if (k == 1 && len[0] == 13 && !memcmp(tok[0], "position_only", 13)) *failed_flag = 0;
    else return perr(c, "# failed_rays: expected 'with_input' or 'position_only'");
    return 0;
  default: { /* META_PLAN: pairs "word value" */
    if (k % 2 != 0 || k > 15) return perr(c, "# plan: expected pairs 'name value'");
    int have[5] = {0};
    static const char *const pk[5] = {"heights", "rings", "angle_factor", "max_height_mm",
                                      "margin"};
    for (int t = 0; t < k; t += 2) {
      int w = -1;
      for (int u = 0; u < 5; u++)
        if (len[t] == strlen(pk[u]) && !memcmp(tok[t], pk[u], len[t])) w = u;
      if (w < 0) {
        quote_token(tok[t], len[t], q);
        return perr(c, "# plan: unknown item '%s' (heights, rings, angle_factor, "
                       "max_height_mm, margin)", q);
      }
      if (have[w]) return perr(c, "# plan: %s given twice", pk[w]);
      have[w] = 1;
      if (w == 0 && meta_count(c, pk[w], tok[t + 1], len[t + 1], &rd->plan.heights)) return RTF_EPARSE;
      if (w == 1 && meta_count(c, pk[w], tok[t + 1], len[t + 1], &rd->plan.rings)) return RTF_EPARSE;
      if (w == 2 && meta_count(c, pk[w], tok[t + 1], len[t + 1], &rd->plan.angle_factor))
        return RTF_EPARSE;
      if (w >= 3) {
        double x;
        if (parse_number(tok[t + 1], len[t + 1], &x) != 0 || !isfinite(x) || x < 0) {
          quote_token(tok[t + 1], len[t + 1], q);
          return perr(c, "# plan: %s '%s' is not a finite number >= 0", pk[w], q);
        }
        if (w == 3) rd->plan.max_height_mm = x; else rd->plan.margin = x;
      }
    }
    if (!have[0] || !have[1] || !have[2])
      return perr(c, "# plan: needs heights, rings and angle_factor");
    return 0;
  }
  }
}

static int header_ok(const char *s, size_t n) {
  const char *tok[16];
  size_t len[16];
  if (split(s, n, tok, len, 14) != 14) return 0;
  for (int k = 0; k < 14; k++)
    if (len[k] != strlen(field_name[k]) || memcmp(tok[k], field_name[k], len[k])) return 0;
  return 1;
}

/* One data row. *failed_flag: -1 until the first failed row decides it. */
static int parse_row(const text_cursor *c, const char *s, size_t n, int last_no_newline,
                     rtf_raydata *rd, int *failed_flag, rtf_error *err) {
  const char *tok[15];
  size_t len[15];
  int k = split(s, n, tok, len, 14);
  char q[48];
  if (k != 14 && k != 13) {
    if (last_no_newline && k < 13)
      return perr(c, "truncated last row: %d fields and no line end (a row has 14 fields, or "
                     "13 for a vignetted ray)", k);
    if (k > 14)
      return perr(c, "more than 14 fields (a row has 14 fields, or 13 for a vignetted ray)");
    return perr(c, "%d fields (a row has 14 fields, or 13 for a vignetted ray)", k);
  }
  double v[14];
  for (int j = 0; j < k; j++) {
    if (parse_number(tok[j], len[j], &v[j]) != 0) {
      quote_token(tok[j], len[j], q);
      return perr(c, "field %d (%s): '%s' is not a number", j + 1, field_name[j], q);
    }
  }
  int pass = k == 14;
  if (!isfinite(v[0])) return perr(c, "field 1 (Count): %g is not a finite number", v[0]);
  if (pass) {
    for (int j = 1; j < 13; j++)
      if (!isfinite(v[j]))
        return perr(c, "field %d (%s): %g in a 14-field row (passing ray); every value but err "
                       "must be a finite number", j + 1, field_name[j], v[j]);
    if (isinf(v[13])) return perr(c, "field 14 (err): %g is infinite", v[13]);
  } else {
    for (int j = 1; j < 4; j++)
      if (!isfinite(v[j]))
        return perr(c, "field %d (%s): %g; a vignetted ray needs a finite input position",
                    j + 1, field_name[j], v[j]);
    int nan_dir = isnan(v[4]) + isnan(v[5]) + isnan(v[6]);
    for (int j = 4; j < 7; j++)
      if (isinf(v[j])) return perr(c, "field %d (%s): %g is infinite", j + 1, field_name[j], v[j]);
    if (nan_dir != 0 && nan_dir != 3)
      return perr(c, "fields 5-7 (dx dy dz) of a vignetted ray must be all numbers or all NaN");
    for (int j = 7; j < 13; j++)
      if (!isnan(v[j]))
        return perr(c, "field %d (%s): %g; a 13-field row is a vignetted ray and its outputs "
                       "must be NaN", j + 1, field_name[j], v[j]);
    int with_input = nan_dir == 0;
    if (*failed_flag < 0) {
      *failed_flag = with_input;
      rd->failed_have_input = with_input;
    } else if (*failed_flag != with_input) {
      return perr(c, with_input ? "vignetted ray with an input direction, but failed rays of "
                                  "this file have none (NaN)"
                                : "vignetted ray without an input direction (NaN), but failed "
                                  "rays of this file have one");
    }
  }
  size_t i = rd->n;
  size_t h = 0;
  if (i > 0) h = rd->in.oy[i - 1] == v[2] ? rd->height[i - 1] : (size_t)rd->height[i - 1] + 1;
  if (h > UINT32_MAX) return perr(c, "more than 2^32 field heights");
  double in[6] = {v[1], v[2], v[3], v[4], v[5], v[6]};
  int st = rtf_raydata_append(rd, in, pass ? v + 7 : NULL, h, err);
  if (st == RTF_EINVAL) return perr(c, "%s", err ? err->msg : "invalid ray");
  if (st != RTF_OK) return rtf_error_prefix(err, "%s:%zu", c->source, c->line);
  return 0;
}

int rtf_raydata_parse_text(const char *text, size_t len, const char *source,
                           rtf_raydata **out, rtf_error *err) {
  *out = NULL;
  if (!source) source = "(memory)";
  text_cursor c = {source, 1, err};
  if (!text || len == 0) return rtf_error_set(err, RTF_EPARSE, "%s: empty file", source);
  const unsigned char *u = (const unsigned char *)text;
  if (len >= 2 && ((u[0] == 0xff && u[1] == 0xfe) || (u[0] == 0xfe && u[1] == 0xff)))
    return rtf_error_set(err, RTF_EPARSE,
                         "%s:1: UTF-16 text (byte-order mark %02X %02X); save it as ASCII or "
                         "UTF-8", source, u[0], u[1]);
  size_t p = 0;
  if (len >= 3 && u[0] == 0xef && u[1] == 0xbb && u[2] == 0xbf) p = 3;

  /* Reserve for the number of line ends: no reallocation while parsing. */
  size_t lines = 1;
  for (const char *q = text + p; (q = memchr(q, '\n', len - (size_t)(q - text))); q++) lines++;
  rtf_raydata *rd;
  int st = rtf_raydata_new(lines, &rd, err);
  if (st != RTF_OK) return st;

  int seen[META_COUNT] = {0};
  int meta_failed = -1, failed_flag = -1, have_header = 0;
  while (p < len) {
    const char *nl = memchr(text + p, '\n', len - p);
    size_t e = nl ? (size_t)(nl - text) : len;
    const char *s = text + p;
    size_t n = e - p;
    if (n && s[n - 1] == '\r') n--;
    st = check_line_bytes(&c, s, n);
    if (st) goto fail;
    if (is_blank(s, n)) {
      /* blank lines carry nothing */
    } else if (s[0] == '#') {
      if (have_header) {
        st = perr(&c, "'#' line below the header (metadata and comments go above it)");
        goto fail;
      }
      st = parse_meta(&c, s + 1, n - 1, rd, seen, &meta_failed, err);
      if (st) goto fail;
    } else if (!have_header) {
      if (!header_ok(s, n)) {
        st = perr(&c, "expected the header 'Count x y z dx dy dz x' y' z' dx' dy' dz' err'");
        goto fail;
      }
      have_header = 1;
      if (meta_failed >= 0) {
        failed_flag = meta_failed;
        rd->failed_have_input = meta_failed;
      }
    } else {
      st = parse_row(&c, s, n, nl == NULL, rd, &failed_flag, err);
      if (st) goto fail;
    }
    p = nl ? e + 1 : len;
    c.line++;
  }
  if (!have_header) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: no header line 'Count x y z ...' (empty file?)",
                       source);
    goto fail;
  }
  *out = rd;
  return RTF_OK;
fail:
  rtf_raydata_free(rd);
  return st;
}

/* Longest text row: Count (20 digits) and 13 numbers of at most 24 characters
 * ("-2.2250738585072014e-308"), blanks and the line end. */
#define TEXT_ROW_MAX 384

/* %.17g of v for 1e-6 <= |v| < 1e15, the range of nearly every number in a
 * ray data set, without printf's multi-precision arithmetic (most of the time
 * of writing a text set otherwise). Exact: v = m 2^e with m < 2^53 and
 * -73 <= e < 0 there, and for the 17 significant digits v 10^k is needed with
 * 2 <= k <= 22, so m 10^k < 2^127 fits an unsigned 128-bit integer and the
 * rounding (to nearest, ties to even, as printf in the default mode) is done
 * on the exact remainder. Returns the length, or 0 outside that range (the
 * caller then uses snprintf). test_raydata compares it with snprintf. */
static size_t fmt_g17_fast(char *o, double v) {
#ifdef __SIZEOF_INT128__
  typedef unsigned __int128 u128;
  double a = fabs(v);
  if (!(a >= 1e-6 && a < 1e15)) return 0;
  int ex;
  double f = frexp(a, &ex);                       /* a = f 2^ex, 0.5 <= f < 1 */
  uint64_t m = (uint64_t)ldexp(f, 53);            /* exact: 53-bit integer */
  int sh = 53 - ex;                               /* a = m / 2^sh, 3 <= sh <= 73 */
  int x10 = (int)floor(log10(a));                 /* decimal exponent, maybe off by 1 */
  static const uint64_t p10[20] = {1ULL, 10ULL, 100ULL, 1000ULL, 10000ULL, 100000ULL,
      1000000ULL, 10000000ULL, 100000000ULL, 1000000000ULL, 10000000000ULL,
      100000000000ULL, 1000000000000ULL, 10000000000000ULL, 100000000000000ULL,
      1000000000000000ULL, 10000000000000000ULL, 100000000000000000ULL,
      1000000000000000000ULL, 10000000000000000000ULL};
  uint64_t q = 0;
  for (int tries = 0; tries < 3; tries++) {
    int k = 16 - x10;
    if (k < 0 || k > 22) return 0;
    u128 num = (u128)m * (k > 19 ? p10[19] : p10[k]);
    if (k > 19) num *= p10[k - 19];
    u128 rem = num & (((u128)1 << sh) - 1), half = (u128)1 << (sh - 1);
    u128 qq = num >> sh;
    /* The exponent is right when the truncated value has 17 digits. */
    if (qq >= (u128)p10[17]) { x10++; continue; }
    if (qq < (u128)p10[16]) { x10--; continue; }
    if (rem > half || (rem == half && (qq & 1))) qq++;
    if (qq == (u128)p10[17]) { /* 99...9.5 rounds up to the next power of ten */
      qq = p10[16];
      x10++;
    }
    q = (uint64_t)qq;
    break;
  }
  if (q == 0) return 0;
  char d[17];
  for (int i = 16; i >= 0; i--, q /= 10) d[i] = (char)('0' + q % 10);
  int nd = 17;
  while (nd > 1 && d[nd - 1] == '0') nd--; /* %g drops trailing zeros */
  size_t l = 0;
  if (v < 0) o[l++] = '-';
  if (x10 < -4) { /* %g uses the exponent form below 1e-4 (and at 1e17 and up) */
    o[l++] = d[0];
    if (nd > 1) {
      o[l++] = '.';
      memcpy(o + l, d + 1, (size_t)nd - 1);
      l += (size_t)nd - 1;
    }
    int e10 = -x10;
    o[l++] = 'e';
    o[l++] = '-';
    o[l++] = (char)('0' + e10 / 10);
    o[l++] = (char)('0' + e10 % 10);
    return l;
  }
  if (x10 >= 0) {
    memcpy(o + l, d, (size_t)x10 + 1);
    l += (size_t)x10 + 1;
    if (nd > x10 + 1) {
      o[l++] = '.';
      memcpy(o + l, d + x10 + 1, (size_t)(nd - x10 - 1));
      l += (size_t)(nd - x10 - 1);
    }
    return l;
  }
  o[l++] = '0';
  o[l++] = '.';
  for (int i = 0; i < -x10 - 1; i++) o[l++] = '0';
  memcpy(o + l, d, (size_t)nd);
  return l + (size_t)nd;
#else
  (void)o;
  (void)v;
  return 0;
#endif
}

/* Format %.17g (NaN as "NaN") after a blank; returns the length. */
static size_t fmt_num(char *o, double v) {
  if (isnan(v)) {
    memcpy(o, " NaN", 4);
    return 4;
  }
  o[0] = ' ';
  size_t l = fmt_g17_fast(o + 1, v);
  return l ? l + 1 : (size_t)snprintf(o, 32, " %.17g", v);
}

/* Row i into o (at least TEXT_ROW_MAX bytes); `chief` is the first ray of its
 * height, whose dz' the err column is relative to. Returns the length. */
static size_t format_row(const rtf_raydata *rd, size_t i, size_t chief, char *o) {
  const rtf_raybatch *a = &rd->in, *b = &rd->out;
  size_t l = (size_t)snprintf(o, 24, "%zu", i + 1);
  const double in[6] = {a->ox[i], a->oy[i], a->oz[i], a->dx[i], a->dy[i], a->dz[i]};
  for (int j = 0; j < 6; j++) l += fmt_num(o + l, in[j]);
  if (rd->pass[i]) {
    const double out[6] = {b->ox[i], b->oy[i], b->oz[i], b->dx[i], b->dy[i], b->dz[i]};
    for (int j = 0; j < 6; j++) l += fmt_num(o + l, out[j]);
    double c = rd->pass[chief] && b->dz[chief] != 0 ? b->dz[chief] : NAN;
    double e = (b->dz[i] - c) / c;
    l += fmt_num(o + l, isfinite(e) ? e : NAN); /* NaN: chief failed, or overflow */
  } else {
    memcpy(o + l, " NaN NaN NaN NaN NaN NaN", 24);
    l += 24;
  }
  o[l++] = '\n';
  return l;
}

int rtf_raydata_write_text(const rtf_raydata *rd, const char *path, rtf_error *err) {
  int st = rtf_raydata_check(rd, err);
  if (st != RTF_OK) return rtf_error_prefix(err, "%s", path);
  rtf_outfile of;
  st = rtf_outfile_open(&of, path, err);
  if (st != RTF_OK) return st;
  if ((st = rtf_raydata_print_text(rd, of.fp, err)) != RTF_OK) {
    rtf_outfile_abort(&of);
    return rtf_error_prefix(err, "%s", path);
  }
  return rtf_outfile_commit(&of, err);
}

int rtf_raydata_print_text(const rtf_raydata *rd, FILE *fp, rtf_error *err) {
  int st = rtf_raydata_check(rd, err);
  if (st != RTF_OK) return st;
  fprintf(fp, "# raytransfer ray data set (Zemax-macro text; rows: 14 fields pass, 13 vignetted)\n");
  if (rd->name) fprintf(fp, "# lens: %s\n", rd->name);
  if (!isnan(rd->thickness_mm)) fprintf(fp, "# thickness_mm: %.17g\n", rd->thickness_mm);
  if (!isnan(rd->planeoffsetinput_mm))
    fprintf(fp, "# planeoffsetinput_mm: %.17g\n", rd->planeoffsetinput_mm);
  if (!isnan(rd->planeoffsetoutput_mm))
    fprintf(fp, "# planeoffsetoutput_mm: %.17g\n", rd->planeoffsetoutput_mm);
  if (rd->output == RTF_RAYDATA_SPHERE)
    fprintf(fp, "# output: sphere %.17g %.17g\n", rd->sphere_radius_mm, rd->sphere_centre_mm);
  else
    fprintf(fp, "# output: %s\n", rd->output == RTF_RAYDATA_FRONT ? "front" : "plane");
  if (!isnan(rd->wavelength_nm)) fprintf(fp, "# wavelength_nm: %.17g\n", rd->wavelength_nm);
  if (rd->plan.heights) {
    fprintf(fp, "# plan: heights %zu rings %zu angle_factor %zu", rd->plan.heights,
            rd->plan.rings, rd->plan.angle_factor);
    if (!isnan(rd->plan.max_height_mm)) fprintf(fp, " max_height_mm %.17g", rd->plan.max_height_mm);
    if (!isnan(rd->plan.margin)) fprintf(fp, " margin %.17g", rd->plan.margin);
    fputc('\n', fp);
  }
  fprintf(fp, "# failed_rays: %s\n", rd->failed_have_input ? "with_input" : "position_only");
  fputs("Count x y z dx dy dz x' y' z' dx' dy' dz' err\n", fp);
  /* Rows are formatted in blocks, in parallel, into buffers allocated once,
   * and written in order: printf of 14 doubles is most of the cost. */
  enum { ROWS = 2048, NBLK = 16 };
  char *buf = rtf_malloc_array((size_t)NBLK * ROWS, TEXT_ROW_MAX);
  size_t len[NBLK];
  if (!buf) return rtf_error_set(err, RTF_ENOMEM, "out of memory for the text writer");
  for (size_t base = 0; base < rd->n; base += (size_t)NBLK * ROWS) {
    size_t nblk = (rd->n - base + ROWS - 1) / ROWS;
    if (nblk > NBLK) nblk = NBLK;
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 1)
#endif
    for (size_t k = 0; k < nblk; k++) {
      size_t i0 = base + k * ROWS, i1 = i0 + ROWS < rd->n ? i0 + ROWS : rd->n;
      char *o = buf + k * ROWS * TEXT_ROW_MAX;
      size_t hb, he;
      rtf_raydata_height_range(rd, rd->height[i0], &hb, &he, NULL);
      size_t l = 0;
      for (size_t i = i0; i < i1; i++) {
        if (rd->height[i] != rd->height[hb]) hb = i; /* first ray of a new height */
        l += format_row(rd, i, hb, o + l);
      }
      len[k] = l;
    }
    for (size_t k = 0; k < nblk; k++) fwrite(buf + k * ROWS * TEXT_ROW_MAX, 1, len[k], fp);
  }
  rtf_free(buf);
  return ferror(fp) ? rtf_error_set(err, RTF_EIO, "write failed") : RTF_OK;
}

/* ------------------------------------------------------------------------ */
/* Binary format                                                             */

static const unsigned char bin_magic[8] = {'R', 'T', 'F', 'R', 'A', 'Y', 'S', 0};
#define BIN_VERSION 1u
#define BIN_BOM 0x01020304u
/* Byte offsets of the fixed header (all little-endian). */
enum {
  OFF_MAGIC = 0,        /* 8 bytes */
  OFF_VERSION = 8,      /* u32 */
  OFF_BOM = 12,         /* u32 0x01020304 */
  OFF_NRAYS = 16,       /* u64 */
  OFF_NHEIGHTS = 24,    /* u64 height groups */
  OFF_THICKNESS = 32,   /* f64 */
  OFF_OFFIN = 40,       /* f64 */
  OFF_OFFOUT = 48,      /* f64 */
  OFF_OUTPUT = 56,      /* u32 rtf_raydata_surface */
  OFF_FAILED = 60,      /* u32 failed_have_input */
  OFF_SPHR = 64,        /* f64 */
  OFF_SPHC = 72,        /* f64 */
  OFF_WAVE = 80,        /* f64 */
  OFF_PLAN_H = 88,      /* u64 */
  OFF_PLAN_R = 96,      /* u64 */
  OFF_PLAN_F = 104,     /* u64 */
  OFF_PLAN_MAXH = 112,  /* f64 */
  OFF_PLAN_MARGIN = 120,/* f64 */
  OFF_NAMELEN = 128,    /* u32 */
  OFF_RESERVED = 132,   /* u32, 0 */
  BIN_HEADER = 136      /* then the name, then the columns */
};
#define BIN_BYTES_PER_RAY (12 * 8 + 1 + 4)

static void put_u32(unsigned char *p, uint32_t v) {
  for (int i = 0; i < 4; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static void put_u64(unsigned char *p, uint64_t v) {
  for (int i = 0; i < 8; i++) p[i] = (unsigned char)(v >> (8 * i));
}
static void put_f64(unsigned char *p, double d) {
  uint64_t v;
  memcpy(&v, &d, 8);
  put_u64(p, v);
}
static uint32_t get_u32(const unsigned char *p) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; i--) v = (v << 8) | p[i];
  return v;
}
static uint64_t get_u64(const unsigned char *p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; i--) v = (v << 8) | p[i];
  return v;
}
static double get_f64(const unsigned char *p) {
  uint64_t v = get_u64(p);
  double d;
  memcpy(&d, &v, 8);
  return d;
}

int rtf_raydata_write_bin(const rtf_raydata *rd, const char *path, rtf_error *err) {
  int st = rtf_raydata_check(rd, err);
  if (st != RTF_OK) return rtf_error_prefix(err, "%s", path);
  rtf_outfile of;
  st = rtf_outfile_open(&of, path, err);
  if (st != RTF_OK) return st;
  if ((st = rtf_raydata_print_bin(rd, of.fp, err)) != RTF_OK) {
    rtf_outfile_abort(&of);
    return rtf_error_prefix(err, "%s", path);
  }
  return rtf_outfile_commit(&of, err);
}

int rtf_raydata_print_bin(const rtf_raydata *rd, FILE *fp, rtf_error *err) {
  int st = rtf_raydata_check(rd, err);
  if (st != RTF_OK) return st;
  size_t namelen = rd->name ? strlen(rd->name) : 0;
  if (namelen > UINT32_MAX) return rtf_error_set(err, RTF_EINVAL, "lens name too long");
  unsigned char h[BIN_HEADER];
  memset(h, 0, sizeof h);
  memcpy(h + OFF_MAGIC, bin_magic, 8);
  put_u32(h + OFF_VERSION, BIN_VERSION);
  put_u32(h + OFF_BOM, BIN_BOM);
  put_u64(h + OFF_NRAYS, rd->n);
  put_u64(h + OFF_NHEIGHTS, rd->nheights);
  put_f64(h + OFF_THICKNESS, rd->thickness_mm);
  put_f64(h + OFF_OFFIN, rd->planeoffsetinput_mm);
  put_f64(h + OFF_OFFOUT, rd->planeoffsetoutput_mm);
  put_u32(h + OFF_OUTPUT, (uint32_t)rd->output);
  put_u32(h + OFF_FAILED, (uint32_t)(rd->failed_have_input != 0));
  put_f64(h + OFF_SPHR, rd->sphere_radius_mm);
  put_f64(h + OFF_SPHC, rd->sphere_centre_mm);
  put_f64(h + OFF_WAVE, rd->wavelength_nm);
  put_u64(h + OFF_PLAN_H, rd->plan.heights);
  put_u64(h + OFF_PLAN_R, rd->plan.rings);
  put_u64(h + OFF_PLAN_F, rd->plan.angle_factor);
  put_f64(h + OFF_PLAN_MAXH, rd->plan.max_height_mm);
  put_f64(h + OFF_PLAN_MARGIN, rd->plan.margin);
  put_u32(h + OFF_NAMELEN, (uint32_t)namelen);
  fwrite(h, 1, sizeof h, fp);
  if (namelen) fwrite(rd->name, 1, namelen, fp);
  /* Columns through a fixed buffer: the byte order is explicit, the memory
   * use bounded. */
  unsigned char buf[8 * 1024];
  double *c[12];
  columns(rd, c);
  for (int j = 0; j < 12; j++) {
    for (size_t i = 0; i < rd->n;) {
      size_t k = 0;
      for (; i < rd->n && k + 8 <= sizeof buf; i++, k += 8) put_f64(buf + k, c[j][i]);
      fwrite(buf, 1, k, fp);
    }
  }
  fwrite(rd->pass, 1, rd->n, fp);
  for (size_t i = 0; i < rd->n;) {
    size_t k = 0;
    for (; i < rd->n && k + 4 <= sizeof buf; i++, k += 4) put_u32(buf + k, rd->height[i]);
    fwrite(buf, 1, k, fp);
  }
  return ferror(fp) ? rtf_error_set(err, RTF_EIO, "write failed") : RTF_OK;
}

int rtf_raydata_parse_bin(const void *data, size_t len, const char *source, rtf_raydata **out,
                          rtf_error *err) {
  *out = NULL;
  if (!source) source = "(memory)";
  const unsigned char *p = data;
  if (!p || len == 0) return rtf_error_set(err, RTF_EPARSE, "%s: empty file", source);
  if (len < 8 || memcmp(p, bin_magic, 8) != 0)
    return rtf_error_set(err, RTF_EPARSE, "%s: not a raytransfer binary ray file (bad magic)",
                         source);
  if (len < BIN_HEADER)
    return rtf_error_set(err, RTF_EPARSE, "%s: truncated header: %zu bytes of %d", source, len,
                         BIN_HEADER);
  uint32_t version = get_u32(p + OFF_VERSION);
  if (version != BIN_VERSION)
    return rtf_error_set(err, RTF_EPARSE, "%s: byte %d: format version %u, this build reads %u",
                         source, OFF_VERSION, version, BIN_VERSION);
  uint32_t bom = get_u32(p + OFF_BOM);
  if (bom != BIN_BOM)
    return rtf_error_set(err, RTF_EPARSE,
                         "%s: byte %d: byte-order check 0x%08x, expected 0x%08x (written "
                         "big-endian or corrupt)", source, OFF_BOM, bom, BIN_BOM);
  uint64_t n = get_u64(p + OFF_NRAYS), nh = get_u64(p + OFF_NHEIGHTS);
  uint32_t namelen = get_u32(p + OFF_NAMELEN);
  if (get_u32(p + OFF_RESERVED) != 0)
    return rtf_error_set(err, RTF_EPARSE, "%s: byte %d: reserved field is not 0", source,
                         OFF_RESERVED);
  size_t body = len - BIN_HEADER;
  if (namelen > body)
    return rtf_error_set(err, RTF_EPARSE, "%s: truncated: name of %u bytes but %zu bytes follow "
                         "the header", source, namelen, body);
  body -= namelen;
  if (n > body / BIN_BYTES_PER_RAY || n * BIN_BYTES_PER_RAY != body)
    return rtf_error_set(err, RTF_EPARSE,
                         "%s: %zu bytes of ray data, but %llu rays need %llu bytes (truncated or "
                         "wrong count)", source, body, (unsigned long long)n,
                         (unsigned long long)n * BIN_BYTES_PER_RAY);
  if (nh > n)
    return rtf_error_set(err, RTF_EPARSE, "%s: %llu height groups for %llu rays", source,
                         (unsigned long long)nh, (unsigned long long)n);
  uint32_t kind = get_u32(p + OFF_OUTPUT), failed = get_u32(p + OFF_FAILED);
  if (kind > RTF_RAYDATA_FRONT)
    return rtf_error_set(err, RTF_EPARSE, "%s: byte %d: output surface kind %u is not 0-2",
                         source, OFF_OUTPUT, kind);
  if (failed > 1)
    return rtf_error_set(err, RTF_EPARSE, "%s: byte %d: failed-rays flag %u is not 0 or 1",
                         source, OFF_FAILED, failed);
  uint64_t ph = get_u64(p + OFF_PLAN_H), pr = get_u64(p + OFF_PLAN_R),
           pf = get_u64(p + OFF_PLAN_F);
  if (ph > SIZE_MAX || pr > SIZE_MAX || pf > SIZE_MAX)
    return rtf_error_set(err, RTF_EPARSE, "%s: plan counts too large", source);

  rtf_raydata *rd;
  int st = rtf_raydata_new((size_t)n, &rd, err);
  if (st != RTF_OK) return st;
  rd->thickness_mm = get_f64(p + OFF_THICKNESS);
  rd->planeoffsetinput_mm = get_f64(p + OFF_OFFIN);
  rd->planeoffsetoutput_mm = get_f64(p + OFF_OFFOUT);
  rd->output = (rtf_raydata_surface)kind;
  rd->failed_have_input = (int)failed;
  rd->sphere_radius_mm = get_f64(p + OFF_SPHR);
  rd->sphere_centre_mm = get_f64(p + OFF_SPHC);
  rd->wavelength_nm = get_f64(p + OFF_WAVE);
  rd->plan.heights = (size_t)ph;
  rd->plan.rings = (size_t)pr;
  rd->plan.angle_factor = (size_t)pf;
  rd->plan.max_height_mm = get_f64(p + OFF_PLAN_MAXH);
  rd->plan.margin = get_f64(p + OFF_PLAN_MARGIN);
  if (namelen) {
    rd->name = rtf_malloc((size_t)namelen + 1);
    if (!rd->name) {
      rtf_raydata_free(rd);
      return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", source);
    }
    memcpy(rd->name, p + BIN_HEADER, namelen);
    rd->name[namelen] = '\0';
    if (memchr(rd->name, 0, namelen)) {
      rtf_raydata_free(rd);
      return rtf_error_set(err, RTF_EPARSE, "%s: byte %d: lens name contains a NUL byte", source,
                           BIN_HEADER);
    }
  }
  const unsigned char *q = p + BIN_HEADER + namelen;
  double *c[12];
  columns(rd, c);
  for (int j = 0; j < 12; j++)
    for (size_t i = 0; i < n; i++, q += 8) c[j][i] = get_f64(q);
  memcpy(rd->pass, q, (size_t)n);
  q += n;
  for (size_t i = 0; i < n; i++, q += 4) rd->height[i] = get_u32(q);
  rd->n = rd->in.n = rd->out.n = (size_t)n;
  rd->nheights = (size_t)nh;
  st = rtf_raydata_check(rd, err);
  if (st != RTF_OK) {
    rtf_raydata_free(rd);
    rtf_error_prefix(err, "%s", source);
    if (err) err->status = RTF_EPARSE;
    return RTF_EPARSE;
  }
  *out = rd;
  return RTF_OK;
}

int rtf_raydata_load(const char *path, rtf_raydata **rd, rtf_error *err) {
  *rd = NULL;
  char *data;
  size_t len;
  int st = rtf_read_file(path, &data, &len, err);
  if (st != RTF_OK) return st;
  if (len >= 8 && memcmp(data, bin_magic, 8) == 0)
    st = rtf_raydata_parse_bin(data, len, path, rd, err);
  else
    st = rtf_raydata_parse_text(data, len, path, rd, err);
  rtf_free(data);
  return st;
}

/* ------------------------------------------------------------------------ */
/* Generation from the exact tracer                                          */
/*
 * The pupil of a field height is sampled in tangent space (dx/dz, dy/dz): the
 * aim point of a ray is input + (tx, ty, 1), i.e. a plane 1 mm in front of the
 * input point. Any plane parallel to the input plane gives the same grid up to
 * scale, and this one exists for every input offset, including 0 where the
 * input plane is the sensor-side vertex plane itself.
 *
 * Per height: find a passing seed (near where rays passed at the previous
 * height, else the axial or paraxial chief direction, else a coarse global
 * scan), then the boundary of the passing region along many directions from
 * the seed (march outward, then bisect), mirror it (the set is symmetric in
 * tx), and take the axis-aligned ellipse centred on x = 0 that holds every
 * boundary point, widened by the plan's margin. The polar grid lies on that
 * ellipse, so the outermost ring is beyond every passing ray found.
 */

#define GEN_BOUNDARY_ANGLES 128 /* directions in which the pass boundary is found */
#define GEN_LOCAL_GRID 21       /* samples per side of the search near the last region */
#define GEN_GLOBAL_GRID 81      /* samples per side of the coarse global scan */
#define GEN_GLOBAL_T 2.0        /* half-width of that scan in tangent (63 degrees) */
#define GEN_MAX_T 20.0          /* no ray steeper than this tangent (87 degrees) */

typedef struct gen_geom {
  const rtf_tracer *tr;
  double z0; /* input plane, lens coordinates */
} gen_geom;

/* Where passing rays were seen at some height: a passing tangent (cx, cy) and
 * half-sizes of a box around the passing samples. */
typedef struct gen_hint {
  int have;
  double cx, cy, hx, hy;
} gen_hint;

/* The sampling ellipse of one height in tangent space: centre (0, cy). */
typedef struct gen_pupil {
  double cy, a, b;
  int found; /* 0: nothing passes here; the ellipse is a neighbour's */
} gen_pupil;

static void tangent_ray(double y, double z0, double tx, double ty, rtf_ray *r) {
  double s = 1 / sqrt(tx * tx + ty * ty + 1);
  r->o[0] = 0;
  r->o[1] = y;
  r->o[2] = z0;
  r->d[0] = tx * s;
  r->d[1] = ty * s;
  r->d[2] = s;
}

static int gen_passes(const gen_geom *g, double y, double tx, double ty) {
  rtf_ray in, out;
  tangent_ray(y, g->z0, tx, ty, &in);
  return rtf_tracer_trace(g->tr, &in, &out, NULL) == RTF_RAY_PASS;
}

/* Scan an m x m grid over [cx -+ hx] x [cy -+ hy]. On finding passing samples,
 * *h gets a seed near their centroid and a box one cell wider than theirs. */
static int gen_scan(const gen_geom *g, double y, double cx, double cy, double hx, double hy,
                    int m, gen_hint *h) {
  /* Pass flags in parallel, sums in a fixed order: the seed, and so the whole
   * data set, must not depend on the number of threads. */
  uint8_t ok[GEN_GLOBAL_GRID * GEN_GLOBAL_GRID];
  double cell_x = 2 * hx / (m - 1), cell_y = 2 * hy / (m - 1);
#ifdef _OPENMP
#pragma omp parallel for schedule(static) if (m > GEN_LOCAL_GRID)
#endif
  for (int i = 0; i < m * m; i++)
    ok[i] = (uint8_t)gen_passes(g, y, cx - hx + cell_x * (i % m), cy - hy + cell_y * (i / m));
  double sx = 0, sy = 0, x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
  long k = 0;
  for (int i = 0; i < m * m; i++) {
    if (!ok[i]) continue;
    double tx = cx - hx + cell_x * (i % m), ty = cy - hy + cell_y * (i / m);
    sx += tx;
    sy += ty;
    k++;
    x0 = fmin(x0, tx);
    x1 = fmax(x1, tx);
    y0 = fmin(y0, ty);
    y1 = fmax(y1, ty);
  }
  if (k == 0) return 0;
  double mx = sx / k, my = sy / k;
  if (!gen_passes(g, y, mx, my)) {
    /* Centroid outside a non-convex region: the passing sample nearest it. */
    double best = INFINITY;
    for (int i = 0; i < m * m; i++) {
      double tx = cx - hx + cell_x * (i % m), ty = cy - hy + cell_y * (i / m);
      double d2 = (tx - mx) * (tx - mx) + (ty - my) * (ty - my);
      if (ok[i] && d2 < best) {
        best = d2;
        h->cx = tx;
        h->cy = ty;
      }
    }
  } else {
    h->cx = mx;
    h->cy = my;
  }
  h->have = 1;
  h->hx = fmax(fmax(x1 - h->cx, h->cx - x0) + cell_x, 1e-9);
  h->hy = fmax(fmax(y1 - h->cy, h->cy - y0) + cell_y, 1e-9);
  return 1;
}

/* Find passing rays at height y: near `prev`, then at the extra seeds
 * (tangent pairs), then by the global scan. */
static int gen_find(const gen_geom *g, double y, const gen_hint *prev, const double *seeds,
                    int nseeds, gen_hint *out) {
  if (prev && prev->have &&
      gen_scan(g, y, prev->cx, prev->cy, 1.5 * prev->hx, 1.5 * prev->hy, GEN_LOCAL_GRID, out))
    return 1;
  for (int s = 0; s < nseeds; s++) {
    double tx = seeds[2 * s], ty = seeds[2 * s + 1];
    if (isfinite(tx) && isfinite(ty) && gen_passes(g, y, tx, ty)) {
      double w = prev && prev->have ? fmax(prev->hx, prev->hy) : 0.01;
      *out = (gen_hint){1, tx, ty, w, w};
      return 1;
    }
  }
  return gen_scan(g, y, 0, 0, GEN_GLOBAL_T, GEN_GLOBAL_T, GEN_GLOBAL_GRID, out);
}

/* Boundary of the passing region from the seed (sx0, sy0) along
 * GEN_BOUNDARY_ANGLES directions (ex cos phi, ey sin phi): march outward
 * geometrically to the first failing sample, then bisect between it and the
 * last passing one; the failing end is stored, so every passing point on the
 * line lies before it. */
static void gen_boundary(const gen_geom *g, double y, double sx0, double sy0, double ex,
                         double ey, int nang, double *bx, double *by) {
  /* Steps in units of (ex, ey), the extent expected: the boundary lies near
   * r = 1, a first step of 0.05 reaches it in about 14 steps and a region
   * smaller than expected is still found by the bisection from the start. */
  double smax = fmax(ex, ey), r0 = 0.05, rmax = GEN_MAX_T / smax;
  for (int j = 0; j < nang; j++) {
    double phi = 2 * M_PI * j / nang;
    double ux = ex * cos(phi), uy = ey * sin(phi);
    double lo = 0, hi = r0;
    while (hi < rmax && gen_passes(g, y, sx0 + hi * ux, sy0 + hi * uy)) {
      lo = hi;
      hi *= 1.25;
    }
    if (hi >= rmax) hi = lo = rmax;
    /* 1e-6 relative: far below the margin, which is what covers the rest. */
    while (hi - lo > 1e-6 * hi) {
      double mid = 0.5 * (lo + hi);
      if (gen_passes(g, y, sx0 + mid * ux, sy0 + mid * uy)) lo = mid; else hi = mid;
    }
    bx[j] = sx0 + hi * ux;
    by[j] = sy0 + hi * uy;
  }
}

/* The pupil ellipse of a height from a passing seed. The boundary is searched
 * along directions spread evenly in coordinates scaled by the extents found
 * so far, and again until the extents settle: a region that is a thin sliver
 * (near the largest height, two apertures barely overlap) is then sampled as
 * densely at its tips as a round one. */
static void gen_pupil_of(const gen_geom *g, double y, const gen_hint *h, double margin,
                         gen_pupil *p) {
  double bx[GEN_BOUNDARY_ANGLES], by[GEN_BOUNDARY_ANGLES];
  double ex = fmax(fmax(h->hx, h->hy), 1e-6), ey = ex, sx0 = h->cx, sy0 = h->cy;
  double hx = 0, hy = 0, cy = sy0;
  int nang = GEN_BOUNDARY_ANGLES / 4; /* the first pass only finds the scale */
  for (int it = 0; it < 6; it++) {
    gen_boundary(g, y, sx0, sy0, ex, ey, nang, bx, by);
    /* Mirror symmetry about the y-z plane: the region is symmetric in tx. */
    double nhx = 0, y0 = INFINITY, y1 = -INFINITY;
    for (int j = 0; j < nang; j++) {
      nhx = fmax(nhx, fabs(bx[j]));
      y0 = fmin(y0, by[j]);
      y1 = fmax(y1, by[j]);
    }
    double nhy = 0.5 * (y1 - y0), floor_h = 1e-12 + 1e-9 * fmax(nhx, nhy);
    nhx = fmax(nhx, floor_h);
    nhy = fmax(nhy, floor_h);
    cy = 0.5 * (y0 + y1);
    /* Settled to 1%: the directions are then as even as they will get. */
    int settled = nang == GEN_BOUNDARY_ANGLES && fabs(nhx - hx) <= 1e-2 * nhx &&
                  fabs(nhy - hy) <= 1e-2 * nhy;
    hx = nhx;
    hy = nhy;
    if (settled) break;
    nang = GEN_BOUNDARY_ANGLES;
    ex = hx;
    ey = hy;
    /* Search from the middle of the region when it passes there. */
    if (gen_passes(g, y, 0, cy)) {
      sx0 = 0;
      sy0 = cy;
    }
  }
  /* Scale the box-shaped ellipse until it holds every boundary point. */
  double s = 1;
  for (int j = 0; j < nang; j++) {
    double u = bx[j] / hx, v = (by[j] - cy) / hy;
    s = fmax(s, sqrt(u * u + v * v));
  }
  p->cy = cy;
  p->a = hx * s * (1 + margin);
  p->b = hy * s * (1 + margin);
  p->found = 1;
}

/* Field height k of nh evenly from 0 to ymax; the last is ymax itself, not a
 * rounding of ymax (nh - 1) / (nh - 1), which may lie above it (where nothing
 * passes, when ymax is the largest passing height). */
static double field_height(size_t k, size_t nh, double ymax) {
  if (nh < 2 || k == 0) return 0;
  return k == nh - 1 ? ymax : ymax * (double)k / (double)(nh - 1);
}

/* Paraxial chief direction at height y: toward the centre of the exit pupil. */
static double chief_tangent(double y, double z0, double exit_pupil_z) {
  double L = exit_pupil_z - z0;
  return fabs(L) > 1e-9 ? -y / L : NAN;
}

/* The largest height at which anything passes: bisection on "rays are found",
 * each trial searching near the last height that passed. */
static int gen_max_height(const gen_geom *g, double ep_z, const gen_hint *h0, double *ymax,
                          gen_hint *hint_at_max, rtf_error *err) {
  const rtf_lens *L = rtf_tracer_lens(g->tr);
  double amax = 0;
  for (size_t i = 0; i < L->nsurf; i++) amax = fmax(amax, L->surf[i].semi_aperture);
  gen_hint lo_hint = *h0, tmp;
  double lo = 0, hi = amax + GEN_MAX_T * fabs(g->z0) + 1;
  for (int k = 0;; k++) {
    double seeds[2] = {0, chief_tangent(hi, g->z0, ep_z)};
    if (!gen_find(g, hi, &lo_hint, seeds, 1, &tmp)) break;
    if (k == 8)
      return rtf_error_set(err, RTF_ENOCONV,
                           "ray data: rays still pass at field height %g mm; give --max-height",
                           hi);
    lo = hi;
    lo_hint = tmp;
    hi *= 2;
  }
  while (hi - lo > 1e-9 * hi) {
    double mid = 0.5 * (lo + hi);
    double seeds[2] = {0, chief_tangent(mid, g->z0, ep_z)};
    if (gen_find(g, mid, &lo_hint, seeds, 1, &tmp)) {
      lo = mid;
      lo_hint = tmp;
    } else {
      hi = mid;
    }
  }
  *ymax = lo;
  *hint_at_max = lo_hint;
  return RTF_OK;
}

static int plan_problem(const rtf_raydata_plan *p, rtf_error *err) {
  if (p->heights < 1 || p->heights > UINT32_MAX)
    return rtf_error_set(err, RTF_EINVAL, "plan: %zu field heights (need 1 to 2^32-1)",
                         p->heights);
  if (p->rings > 0 && p->angle_factor < 1)
    return rtf_error_set(err, RTF_EINVAL, "plan: angle factor must be >= 1 with %zu rings",
                         p->rings);
  if (!(isfinite(p->max_height_mm) && p->max_height_mm >= 0))
    return rtf_error_set(err, RTF_EINVAL, "plan: max height %g mm must be >= 0 (0 = find it)",
                         p->max_height_mm);
  if (!(isfinite(p->margin) && p->margin >= 0 && p->margin <= 10))
    return rtf_error_set(err, RTF_EINVAL, "plan: margin %g must lie in [0, 10]", p->margin);
  if (!(isfinite(p->input_offset_mm) && p->input_offset_mm >= 0))
    return rtf_error_set(err, RTF_EINVAL, "plan: input offset %g mm must be >= 0",
                         p->input_offset_mm);
  if (!isfinite(p->output_offset_mm))
    return rtf_error_set(err, RTF_EINVAL, "plan: output offset %g mm must be finite",
                         p->output_offset_mm);
  if (p->output != RTF_RAYDATA_PLANE && p->output != RTF_RAYDATA_SPHERE &&
      p->output != RTF_RAYDATA_FRONT)
    return rtf_error_set(err, RTF_EINVAL, "plan: unknown output surface kind %d", (int)p->output);
  if (p->output == RTF_RAYDATA_SPHERE &&
      !(isfinite(p->sphere_radius_mm) && p->sphere_radius_mm > 0 && isfinite(p->sphere_centre_mm)))
    return rtf_error_set(err, RTF_EINVAL, "plan: output sphere radius %g mm, centre %g mm: need "
                         "a finite radius > 0 and a finite centre", p->sphere_radius_mm,
                         p->sphere_centre_mm);
  return RTF_OK;
}

int rtf_raydata_generate(const rtf_tracer *tr0, const rtf_raydata_plan *plan, rtf_raydata **out,
                         rtf_error *err) {
  *out = NULL;
  if (!tr0 || !plan) return rtf_error_set(err, RTF_EINVAL, "ray data: no tracer or plan");
  int st = plan_problem(plan, err);
  if (st) return st;
  size_t per = rtf_raydata_plan_rays_per_height(plan);
  if (per == 0 || plan->heights > SIZE_MAX / per / sizeof(double))
    return rtf_error_set(err, RTF_EINVAL, "plan: %zu heights x %zu rings is too many rays",
                         plan->heights, plan->rings);
  const rtf_lens *L = rtf_tracer_lens(tr0);
  double wl = rtf_tracer_wavelength(tr0);
  /* A tracer of our own ending on the plan's output surface, so that the
   * metadata written describes exactly what was traced. */
  rtf_output o = {RTF_OUTPUT_PLANE, L->thickness + plan->output_offset_mm, 0};
  if (plan->output == RTF_RAYDATA_SPHERE)
    o = (rtf_output){RTF_OUTPUT_SPHERE, L->thickness + plan->sphere_centre_mm,
                     plan->sphere_radius_mm};
  else if (plan->output == RTF_RAYDATA_FRONT)
    o = (rtf_output){RTF_OUTPUT_FRONT, L->thickness, 0};
  rtf_tracer *tr;
  if ((st = rtf_tracer_new(L, wl, &o, &tr, err))) return st;
  gen_geom g = {tr, 0.0 - plan->input_offset_mm}; /* +0, not -0, at offset 0 */
  size_t nh = plan->heights, n = nh * per, steps = 2 * nh, done = 0;
  rtf_raydata *rd = NULL;
  gen_pupil *pupil = rtf_malloc_array(nh, sizeof *pupil);
  gen_hint *seed = rtf_malloc_array(nh, sizeof *seed);
  uint8_t *status = rtf_malloc(n);
  if (!pupil || !seed || !status) {
    st = rtf_error_set(err, RTF_ENOMEM, "ray data: out of memory for %zu rays", n);
    goto done;
  }
  rtf_paraxial px;
  double ep_z = rtf_lens_paraxial(L, wl, &px, NULL) == RTF_OK ? px.exit_pupil_z_mm : NAN;

  /* Height 0: the axial ray, else the scan. */
  gen_hint h0 = {0, 0, 0, 0, 0};
  double axial[2] = {0, 0};
  if (!gen_find(&g, 0, NULL, axial, 1, &h0)) {
    st = rtf_error_set(err, RTF_EINVAL, "ray data: %s: no ray from the axis passes the lens",
                       L->name ? L->name : "lens");
    goto done;
  }
  double ymax = plan->max_height_mm;
  gen_hint hint_max = h0;
  if (ymax == 0 && nh > 1 && (st = gen_max_height(&g, ep_z, &h0, &ymax, &hint_max, err)))
    goto done;

  /* Seeds, height by height: each search starts where the last one found
   * rays (sequential and cheap: a small grid per height). */
  gen_hint prev = h0;
  for (size_t k = 0; k < nh; k++) {
    double y = field_height(k, nh, ymax);
    double seeds[4] = {hint_max.cx, hint_max.cy, 0, chief_tangent(y, g.z0, ep_z)};
    /* The bisection's last passing seed first at the largest height. */
    int last = k == nh - 1 && plan->max_height_mm == 0;
    seed[k].have = gen_find(&g, y, &prev, last ? seeds : seeds + 2, last ? 2 : 1, &seed[k]);
    if (seed[k].have) prev = seed[k];
  }
  /* Pupils from the seeds, heights in parallel: the costly part. */
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 1)
#endif
  for (size_t k = 0; k < nh; k++) {
    if (seed[k].have) gen_pupil_of(&g, field_height(k, nh, ymax), &seed[k], plan->margin, &pupil[k]);
#ifdef _OPENMP
#pragma omp critical(rtf_raydata_progress)
#endif
    {
      done++;
      if (plan->progress) plan->progress(plan->progress_user, done, steps);
    }
  }
  /* Where nothing passes, the neighbour's pupil: its rays are recorded as
   * failing, which is what the data should say. */
  for (size_t k = 0; k < nh; k++) {
    if (seed[k].have) continue;
    pupil[k] = k > 0 ? pupil[k - 1] : (gen_pupil){0, 0.01, 0.01, 0};
    pupil[k].found = 0;
  }

  if ((st = rtf_raydata_new(n, &rd, err))) goto done;
  rd->n = rd->in.n = rd->out.n = n;
  rd->nheights = nh;
  rd->failed_have_input = 1;
  if (L->name && name_ok(L->name) && (st = rtf_raydata_set_name(rd, L->name, err))) goto done;
  rd->thickness_mm = L->thickness;
  rd->planeoffsetinput_mm = plan->input_offset_mm;
  rd->planeoffsetoutput_mm = plan->output_offset_mm;
  rd->output = plan->output;
  rd->sphere_radius_mm = plan->output == RTF_RAYDATA_SPHERE ? plan->sphere_radius_mm : NAN;
  rd->sphere_centre_mm = plan->output == RTF_RAYDATA_SPHERE ? plan->sphere_centre_mm : NAN;
  rd->wavelength_nm = wl;
  rd->plan = *plan;
  rd->plan.max_height_mm = ymax;
  rd->plan.progress = NULL;
  rd->plan.progress_user = NULL;

  /* Trace: heights in parallel, each into its own slice, so the order of the
   * output never depends on the threads. */
  const double thick = L->thickness;
#ifdef _OPENMP
#pragma omp parallel for schedule(dynamic, 1)
#endif
  for (size_t k = 0; k < nh; k++) {
    size_t b = k * per;
    double y = field_height(k, nh, ymax);
    const gen_pupil *p = &pupil[k];
    size_t i = b;
    for (size_t ring = 0; ring <= plan->rings; ring++) {
      size_t m = ring ? plan->angle_factor * ring : 1;
      double rho = plan->rings ? (double)ring / (double)plan->rings : 0;
      for (size_t j = 0; j < m; j++, i++) {
        double th = 2 * M_PI * (double)j / (double)m;
        rtf_ray r;
        tangent_ray(y, g.z0, p->a * rho * cos(th), p->cy + p->b * rho * sin(th), &r);
        rd->in.ox[i] = r.o[0];
        rd->in.oy[i] = r.o[1];
        rd->in.oz[i] = r.o[2];
        rd->in.dx[i] = r.d[0];
        rd->in.dy[i] = r.d[1];
        rd->in.dz[i] = r.d[2];
        rd->height[i] = (uint32_t)k;
      }
    }
    rtf_raybatch bin = {per, rd->in.ox + b, rd->in.oy + b, rd->in.oz + b,
                        rd->in.dx + b, rd->in.dy + b, rd->in.dz + b};
    rtf_raybatch bout = {per, rd->out.ox + b, rd->out.oy + b, rd->out.oz + b,
                         rd->out.dx + b, rd->out.dy + b, rd->out.dz + b};
    rtf_tracer_trace_batch(tr, &bin, &bout, status + b, NULL);
    for (size_t q = b; q < b + per; q++) {
      int pass = status[q] == RTF_RAY_PASS;
      rd->pass[q] = (uint8_t)pass;
      if (pass) {
        rd->out.oz[q] -= thick; /* output frame: from the scene-side vertex */
      } else {
        rd->out.ox[q] = rd->out.oy[q] = rd->out.oz[q] = NAN;
        rd->out.dx[q] = rd->out.dy[q] = rd->out.dz[q] = NAN;
      }
    }
#ifdef _OPENMP
#pragma omp critical(rtf_raydata_progress)
#endif
    {
      done++;
      if (plan->progress) plan->progress(plan->progress_user, done, steps);
    }
  }
  /* Heights must differ in y for the grouping invariant: a max height so small
   * that neighbouring heights round to the same y is refused. */
  if ((st = rtf_raydata_check(rd, err))) goto done;
  *out = rd;
  rd = NULL;
done:
  rtf_raydata_free(rd);
  rtf_free(pupil);
  rtf_free(seed);
  rtf_free(status);
  rtf_tracer_free(tr);
  return st;
}
