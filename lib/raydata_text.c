/* raydata_text.c: the text format of a ray data set, the paper's Zemax-macro
 * dump ("Count x y z dx dy dz x' y' z' dx' dy' dz' err") with "# key: value"
 * lines for what Zemax does not write. The reader refuses anything that breaks
 * the invariants of raydata.h, naming file, line and field; the writer prints
 * every number with 17 significant digits so a set reads back bit for bit. */
#include "raydata.h"

#include <errno.h>
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "alloc.h"
#include "fileio.h"
#include "raydata_impl.h"

/* Column names as in the Zemax header, used in messages. */
static const char *const field_name[14] = {"Count", "x",   "y",   "z",   "dx",  "dy",  "dz",
                                           "x'",    "y'",  "z'",  "dx'", "dy'", "dz'", "err"};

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
    size_t k = rd_utf8_len((const unsigned char *)s + i, n - i);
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
    if (!rd_name_ok(name)) {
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
    int have[7] = {0};
    static const char *const pk[7] = {"heights", "rings", "angle_factor", "max_height_mm",
                                      "margin", "film_distance_mm", "film_radius_mm"};
    for (int t = 0; t < k; t += 2) {
      int w = -1;
      for (int u = 0; u < 7; u++)
        if (len[t] == strlen(pk[u]) && !memcmp(tok[t], pk[u], len[t])) w = u;
      if (w < 0) {
        quote_token(tok[t], len[t], q);
        return perr(c, "# plan: unknown item '%s' (heights, rings, angle_factor, "
                       "max_height_mm, margin, film_distance_mm, film_radius_mm)", q);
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
        if (w == 3) rd->plan.max_height_mm = x;
        else if (w == 4) rd->plan.margin = x;
        else if (w == 5) rd->plan.film_distance_mm = x;
        else rd->plan.film_radius_mm = x;
      }
    }
    if (!have[0] || !have[1] || !have[2])
      return perr(c, "# plan: needs heights, rings and angle_factor");
    if (have[5] != have[6] || (have[6] && !(rd->plan.film_radius_mm > 0)))
      return perr(c, "# plan: film_distance_mm and film_radius_mm come together, the radius above 0");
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
  if (st != RTF_OK) return rtf_error_prefix(err, st, "%s:%zu", c->source, c->line);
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
  /* A file cut at a line end parses row by row like a whole one; the "# plan:"
   * line (written with every generated set, which holds every ray of every
   * height) says how long it must be. Zemax dumps have no plan: nothing to
   * compare. */
  if (rd->plan.heights) {
    size_t per = rtf_raydata_plan_rays_per_height(&rd->plan);
    size_t want = per && rd->plan.heights <= SIZE_MAX / per ? per * rd->plan.heights : 0;
    if (rd->nheights != rd->plan.heights || rd->n != want) {
      st = rtf_error_set(err, RTF_EPARSE,
                         "%s: %zu rays in %zu field heights, but its '# plan:' line says %zu heights "
                         "of %zu rays (%zu rays): the file is cut short or rows are missing",
                         source, rd->n, rd->nheights, rd->plan.heights, per, want);
      goto fail;
    }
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
  if (st != RTF_OK) return rtf_error_prefix(err, st, "%s", path);
  rtf_outfile of;
  st = rtf_outfile_open(&of, path, err);
  if (st != RTF_OK) return st;
  if ((st = rtf_raydata_print_text(rd, of.fp, err)) != RTF_OK) {
    rtf_outfile_abort(&of);
    return rtf_error_prefix(err, st, "%s", path);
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
    if (rd->plan.film_radius_mm > 0)
      fprintf(fp, " film_distance_mm %.17g film_radius_mm %.17g", rd->plan.film_distance_mm,
              rd->plan.film_radius_mm);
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
