/* zmx.c: the Zemax .zmx reader (zmx.h). Lines are read one keyword at a
 * time into per-surface records; only when the whole file has been read are
 * the lens surfaces (SURF 1 .. the one before the image) turned into an
 * rtf_lens, so a refused file never yields a partial lens. */
#include "zmx.h"
#include "alloc.h"
#include "glass.h"
#include "lens.h"
#include "lens_impl.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

/* Append code point cp to b as UTF-8 (b has room for 4 bytes). */
static size_t put_utf8(char *b, uint32_t cp) {
  if (cp < 0x80) {
    b[0] = (char)cp;
    return 1;
  }
  if (cp < 0x800) {
    b[0] = (char)(0xC0 | (cp >> 6));
    b[1] = (char)(0x80 | (cp & 0x3F));
    return 2;
  }
  if (cp < 0x10000) {
    b[0] = (char)(0xE0 | (cp >> 12));
    b[1] = (char)(0x80 | ((cp >> 6) & 0x3F));
    b[2] = (char)(0x80 | (cp & 0x3F));
    return 3;
  }
  b[0] = (char)(0xF0 | (cp >> 18));
  b[1] = (char)(0x80 | ((cp >> 12) & 0x3F));
  b[2] = (char)(0x80 | ((cp >> 6) & 0x3F));
  b[3] = (char)(0x80 | (cp & 0x3F));
  return 4;
}

int rtf_zmx_decode(const char *text, size_t len, const char *src, char **out, size_t *outlen,
                   rtf_error *err) {
  const unsigned char *u = (const unsigned char *)text;
  *out = NULL;
  int le = len >= 2 && u[0] == 0xFF && u[1] == 0xFE, be = len >= 2 && u[0] == 0xFE && u[1] == 0xFF;
  if (!le && !be) {
    size_t skip = len >= 3 && u[0] == 0xEF && u[1] == 0xBB && u[2] == 0xBF ? 3 : 0;
    char *b = rtf_malloc(len - skip + 1);
    if (!b) return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
    memcpy(b, text + skip, len - skip);
    b[len - skip] = 0;
    *out = b;
    *outlen = len - skip;
    return RTF_OK;
  }
  if (len % 2)
    return rtf_error_set(err, RTF_EPARSE, "%s: UTF-16 text with an odd number of bytes (truncated?)",
                         src);
  size_t nunits = len / 2 - 1;
  /* At most 3 UTF-8 bytes per UTF-16 unit (a surrogate pair: 4 bytes for 2). */
  char *b = rtf_malloc(3 * nunits + 1);
  if (!b) return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
  size_t k = 0, line = 1;
  for (size_t i = 0; i < nunits; i++) {
    const unsigned char *q = u + 2 + 2 * i;
    uint32_t w = le ? (uint32_t)(q[0] | q[1] << 8) : (uint32_t)(q[0] << 8 | q[1]);
    if (w >= 0xD800 && w < 0xDC00) {
      uint32_t w2 = 0;
      if (i + 1 < nunits) {
        const unsigned char *r = q + 2;
        w2 = le ? (uint32_t)(r[0] | r[1] << 8) : (uint32_t)(r[0] << 8 | r[1]);
      }
      if (!(w2 >= 0xDC00 && w2 < 0xE000)) {
        rtf_free(b);
        return rtf_error_set(err, RTF_EPARSE, "%s:%zu: unpaired UTF-16 surrogate 0x%04X", src, line,
                             (unsigned)w);
      }
      w = 0x10000 + ((w - 0xD800) << 10) + (w2 - 0xDC00);
      i++;
    } else if (w >= 0xDC00 && w < 0xE000) {
      rtf_free(b);
      return rtf_error_set(err, RTF_EPARSE, "%s:%zu: unpaired UTF-16 surrogate 0x%04X", src, line,
                           (unsigned)w);
    }
    if (w == '\n') line++;
    k += put_utf8(b + k, w);
  }
  b[k] = 0;
  *out = b;
  *outlen = k;
  return RTF_OK;
}

/* Keywords a .zmx file opens with. */
static int opening_keyword(const char *w) {
  static const char *kw[] = {"VERS", "MODE", "NAME", "NOTE", "UNIT", "SURF", "PFIL", "LANG"};
  for (size_t i = 0; i < sizeof kw / sizeof kw[0]; i++)
    if (!strcmp(w, kw[i])) return 1;
  return 0;
}

int rtf_zmx_sniff(const char *text, size_t len) {
  const unsigned char *u = (const unsigned char *)text;
  size_t step = 1, off = 0;
  int hi = 0; /* which byte of a UTF-16 unit carries the ASCII */
  if (len >= 2 && u[0] == 0xFF && u[1] == 0xFE) step = 2, off = 2, hi = 0;
  else if (len >= 2 && u[0] == 0xFE && u[1] == 0xFF) step = 2, off = 2, hi = 1;
  else if (len >= 3 && u[0] == 0xEF && u[1] == 0xBB && u[2] == 0xBF) off = 3;
  char w[5];
  size_t n = 0;
  for (size_t i = off; i + step <= len && n < 5; i += step) {
    unsigned char c = u[i + (step == 2 ? (size_t)hi : 0)];
    if (step == 2 && u[i + (size_t)!hi] != 0) return 0;
    if (n == 0 && (c == ' ' || c == '\t' || c == '\r' || c == '\n')) continue;
    if (n == 4) {
      if (!(c == ' ' || c == '\t' || c == '\r' || c == '\n')) return 0;
      break;
    }
    if (!(c >= 'A' && c <= 'Z')) return 0;
    w[n++] = (char)c;
  }
  if (n != 4) return 0;
  w[4] = 0;
  return opening_keyword(w);
}

/* ODDASPH (the Zemax "Odd Asphere"): PARM n is beta_n, the coefficient of
 * r^n, n = 1..8 (the Zemax OpticStudio manual's surface-type table); EVENASPH:
 * PARM n is alpha_n, the coefficient of r^(2n). */
enum { ZT_STANDARD, ZT_EVENASPH, ZT_ODDASPH };

typedef struct zsurf {
  int line;          /* the SURF line */
  int type, type_line;
  double curv, disz, diam, coni, clap;
  double parm[RTF_ASPHERE_MAX_TERMS];
  int has_disz, has_diam, is_stop, has_glass, disz_line;
  double nd, vd;     /* the glass after this surface, when has_glass */
} zsurf;

/* Keywords outside the surfaces that do not change the geometric trace:
 * file identity, notes, fields, wavelengths, apertures the stop's DIAM
 * already carries, ray aiming, tolerances, optimisation (merit operands),
 * display. */
static const char *skip_system[] = {
    "VERS", "NOTE", "PFIL", "LANG", "ENPD", "ENVD", "GFAC", "GCAT", "SDMA", "FTYP", "ROPD",
    "PICB", "XFLN", "YFLN", "FWGN", "VDXN", "VDYN", "VCXN", "VCYN", "VANN", "XFLD", "YFLD",
    "FWGT", "WAVM", "WAVL", "WAVN", "WWGT", "WWGN", "PWAV", "POLS", "GLRS", "GSTD", "NSCD",
    "COFN", "MNUM", "MOFF", "DMFS", "FLOA", "RAIM", "PUSH", "TOL",  "BLNK", "FNUM", "OBNA",
    "ZVAN", "ZVCX", "ZVCY", "ZVDX", "ZVDY", "OPER"};
/* Surface keywords without geometric effect: display, coatings, physical
 * optics, mechanical semi-diameter, comments, optimisation flags (a
 * variable curvature, thickness, conic or parameter: the values are in the
 * surface's own lines). */
static const char *skip_surface[] = {"HIDE", "MIRR", "SLAB", "POPS", "FLAP", "COMM", "MEMA",
                                     "COAT", "BLNK", "VPAR", "VCUR", "VDSZ", "VCON", "TCE"};

static int in_list(const char *w, const char **l, size_t n) {
  for (size_t i = 0; i < n; i++)
    if (!strcmp(w, l[i])) return 1;
  return 0;
}

/* Next white-space separated token of *p into tok (at most cap-1 bytes); 0 at end. */
static int token(const char **p, char *tok, size_t cap) {
  const char *q = *p;
  while (*q == ' ' || *q == '\t' || *q == '\r') q++;
  if (!*q) return 0;
  size_t n = 0;
  while (*q && *q != ' ' && *q != '\t' && *q != '\r') {
    if (n + 1 < cap) tok[n++] = *q;
    q++;
  }
  tok[n] = 0;
  *p = q;
  return 1;
}

/* Parse the next token of *p as a number (finite unless allow_inf). */
static int number(const char **p, const char *src, int line, const char *kw, int allow_inf,
                  double *v, rtf_error *err) {
  char tok[64];
  if (!token(p, tok, sizeof tok))
    return rtf_error_set(err, RTF_EPARSE, "%s:%d: %s: a number is missing", src, line, kw);
  /* A Fortran-style exponent (2D-3) reads as 2E-3. */
  char num[64];
  memcpy(num, tok, sizeof num);
  char *dexp = strpbrk(num, "Dd");
  if (dexp && dexp > num && isdigit((unsigned char)dexp[-1]) &&
      (isdigit((unsigned char)dexp[1]) || dexp[1] == '-' || dexp[1] == '+'))
    *dexp = 'E';
  char *e;
  errno = 0;
  double x = strtod(num, &e);
  if (e == num || *e)
    return rtf_error_set(err, RTF_EPARSE, "%s:%d: %s: '%s' is not a number", src, line, kw, tok);
  if (isnan(x) || (!allow_inf && (isinf(x) || errno == ERANGE)))
    return rtf_error_set(err, RTF_EPARSE, "%s:%d: %s: %s is not a finite number", src, line, kw,
                         tok);
  *v = x;
  return RTF_OK;
}

/* GLAS NAME f1 f2 nd vd ...: ___BLANK is a model glass (nd, Vd); else the
 * name in the built-in table. */
static int glass(const char *rest, const char *src, int line, zsurf *s, rtf_error *err) {
  char name[64];
  const char *p = rest;
  if (!token(&p, name, sizeof name))
    return rtf_error_set(err, RTF_EPARSE, "%s:%d: GLAS: no glass name", src, line);
  if (!strcasecmp(name, "MIRROR"))
    return rtf_error_set(err, RTF_EPARSE, "%s:%d: GLAS MIRROR: mirrors are not supported", src,
                         line);
  if (!strcmp(name, "___BLANK")) {
    double f1, f2, nd, vd;
    int st;
    if ((st = number(&p, src, line, "GLAS", 0, &f1, err)) ||
        (st = number(&p, src, line, "GLAS", 0, &f2, err)) ||
        (st = number(&p, src, line, "GLAS", 0, &nd, err)) ||
        (st = number(&p, src, line, "GLAS", 0, &vd, err)))
      return st;
    if (!(nd >= 1 && nd < 5))
      return rtf_error_set(err, RTF_EPARSE, "%s:%d: GLAS ___BLANK: nd %g is not an optical index",
                           src, line, nd);
    if (!(vd >= 0 && vd < 200))
      return rtf_error_set(err, RTF_EPARSE, "%s:%d: GLAS ___BLANK: Vd %g is out of range", src,
                           line, vd);
    s->nd = nd;
    s->vd = vd;
  } else {
    const rtf_glass *g = rtf_glass_find(name);
    if (g) {
      s->nd = g->nd;
      s->vd = g->vd;
    } else {
      /* Zemax writes a catalogue glass's nd and Vd after its name (fields 3
       * and 4): a glass outside the table is taken from them when they are
       * there, else refused. */
      char tok[64];
      double f[4] = {0, 0, 0, 0};
      int k = 0;
      for (; k < 4 && token(&p, tok, sizeof tok); k++) {
        char *e;
        f[k] = strtod(tok, &e);
        if (e == tok || *e || !isfinite(f[k])) break;
      }
      if (k < 4 || !(f[2] > 1 && f[2] < 5) || !(f[3] > 0 && f[3] < 200))
        return rtf_error_set(err, RTF_EPARSE,
                             "%s:%d: GLAS: glass '%s' is neither in the built-in table "
                             "(lenses/README.md) nor given with its nd and Vd",
                             src, line, name);
      s->nd = f[2];
      s->vd = f[3];
    }
  }
  s->has_glass = 1;
  return RTF_OK;
}

/* Turn the records into lens surfaces, scene -> sensor. */
static int build(const zsurf *z, size_t nz, const char *src, const char *name, rtf_lens **lens,
                 rtf_error *err) {
  if (nz < 3)
    return rtf_error_set(err, RTF_EPARSE,
                         "%s: %zu SURF records; a lens needs the object, a surface and the image",
                         src, nz);
  const zsurf *obj = &z[0], *img = &z[nz - 1];
  if (obj->has_glass && obj->nd != 1)
    return rtf_error_set(err, RTF_EPARSE, "%s:%d: object space in glass is not supported", src,
                         obj->line);
  if (obj->is_stop || img->is_stop)
    return rtf_error_set(err, RTF_EPARSE, "%s:%d: the stop on the %s surface is not supported",
                         src, obj->is_stop ? obj->line : img->line,
                         obj->is_stop ? "object" : "image");
  if (img->curv != 0)
    return rtf_error_set(err, RTF_EPARSE,
                         "%s:%d: curved image surface (CURV %g) is not supported", src, img->line,
                         img->curv);
  size_t nstop = 0;
  for (size_t i = 1; i + 1 < nz; i++) nstop += (size_t)z[i].is_stop;
  if (nstop != 1)
    return rtf_error_set(err, RTF_EPARSE, "%s: %zu surfaces marked STOP; exactly one is needed",
                         src, nstop);
  rtf_surface *out = rtf_calloc(nz, sizeof *out);
  int *rows = rtf_malloc_array(nz, sizeof *rows);
  if (!out || !rows) {
    rtf_free(out);
    rtf_free(rows);
    return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
  }
  size_t n = 0;
  double before = 1, vbefore = 0;
  int st = RTF_OK;
  for (size_t i = 1; i + 1 < nz && !st; i++) {
    const zsurf *s = &z[i];
    if (!s->has_disz) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%d: surface %zu has no DISZ", src, s->line, i);
      break;
    }
    if (isinf(s->disz)) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%d: DISZ INFINITY is allowed on the object only",
                         src, s->disz_line);
      break;
    }
    if (!s->has_diam) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%d: surface %zu has no DIAM (semi-diameter)", src,
                         s->line, i);
      break;
    }
    double ior = 1, abbe = 0;
    if (s->has_glass) rtf_glass_model(s->nd, s->vd, &ior, &abbe);
    double semi = s->clap > 0 ? s->clap : s->diam;
    rtf_surface r = {0};
    r.thickness = s->disz;
    r.ior = ior;
    r.abbe = abbe;
    r.semi_aperture = semi;
    r.conic = s->coni;
    if (s->type == ZT_EVENASPH) memcpy(r.asph, s->parm, sizeof r.asph);
    if (s->type == ZT_ODDASPH) memcpy(r.odd, s->parm, sizeof s->parm);
    /* |R| >= RTF_LENS_FLAT_RADIUS counts as flat in the lens model: such a
     * curvature joins the r^2 term (c r^2 / 2 to 1e-15 mm at 10 mm), so the
     * sag is kept. */
    if (s->curv == 0) {
      r.radius = 1e6;
    } else if (fabs(1 / s->curv) >= RTF_LENS_FLAT_RADIUS) {
      r.radius = 1e6;
      r.asph[0] += s->curv / 2;
    } else {
      r.radius = 1 / s->curv;
    }
    int plain = s->curv == 0 && !rtf_surface_is_aspheric(&r) && ior == before && abbe == vbefore;
    if (s->is_stop && plain) {
      r.radius = 0;
      r.ior = 0;
      r.abbe = 0;
    } else if (s->is_stop) {
      /* The stop at this surface's vertex, as a flat surface in front of it. */
      rtf_surface stop = {0};
      stop.radius = 0;
      stop.thickness = 0;
      stop.ior = 0;
      stop.semi_aperture = semi;
      rows[n] = s->line;
      out[n++] = stop;
    }
    rows[n] = s->line;
    out[n++] = r;
    before = ior;
    vbefore = abbe;
  }
  if (!st) st = lens_new_rows(out, n, src, rows, name, lens, err);
  rtf_free(out);
  rtf_free(rows);
  return st;
}

int rtf_lens_parse_zmx(const char *text, size_t len, const char *src, rtf_lens **lens,
                       rtf_error *err) {
  *lens = NULL;
  if (!src) src = "lens";
  char *buf;
  size_t blen;
  int st = rtf_zmx_decode(text, len, src, &buf, &blen, err);
  if (st) return st;
  size_t cap = 16, nz = 0;
  zsurf *z = rtf_calloc(cap, sizeof *z);
  char *name = NULL;
  if (!z) {
    st = rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
    goto done;
  }
  int line = 0, mode_seen = 0;
  const char *p = buf, *end = buf + blen;
  while (p < end) {
    const char *eol = memchr(p, '\n', (size_t)(end - p));
    if (!eol) eol = end;
    line++;
    char l[1024];
    size_t ll = (size_t)(eol - p);
    if (ll >= sizeof l) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%d: line longer than %zu bytes", src, line,
                         sizeof l - 1);
      goto done;
    }
    memcpy(l, p, ll);
    l[ll] = 0;
    p = eol < end ? eol + 1 : end;
    for (size_t i = 0; i < ll; i++) {
      unsigned char c = (unsigned char)l[i];
      if (c < 0x20 && c != '\t' && c != '\r') {
        st = rtf_error_set(err, RTF_EPARSE, "%s:%d: control byte 0x%02X: not a text file", src,
                           line, c);
        goto done;
      }
    }
    const char *q = l;
    char kw[16];
    if (!token(&q, kw, sizeof kw)) continue;
    zsurf *s = nz ? &z[nz - 1] : NULL;
    double v;
    if (!strcmp(kw, "SURF")) {
      if ((st = number(&q, src, line, kw, 0, &v, err))) goto done;
      if (v != (double)nz) {
        st = rtf_error_set(err, RTF_EPARSE, "%s:%d: SURF %g out of order (expected SURF %zu)", src,
                           line, v, nz);
        goto done;
      }
      if (nz == cap) {
        zsurf *nzp = rtf_realloc(z, 2 * cap * sizeof *z);
        if (!nzp) {
          st = rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
          goto done;
        }
        z = nzp;
        cap *= 2;
      }
      memset(&z[nz], 0, sizeof z[nz]);
      z[nz].line = line;
      z[nz].type = ZT_STANDARD;
      nz++;
    } else if (!strcmp(kw, "MODE")) {
      char m[16] = "";
      if (!token(&q, m, sizeof m) || strcmp(m, "SEQ")) {
        st = rtf_error_set(err, RTF_EPARSE, "%s:%d: MODE %s: only sequential (MODE SEQ) files", src,
                           line, m);
        goto done;
      }
      mode_seen = 1;
    } else if (!strcmp(kw, "UNIT")) {
      char u[16] = "";
      if (!token(&q, u, sizeof u) || strcmp(u, "MM")) {
        st = rtf_error_set(err, RTF_EPARSE, "%s:%d: UNIT %s: lens units must be mm (UNIT MM)", src,
                           line, u);
        goto done;
      }
    } else if (!strcmp(kw, "NAME") && !s) {
      while (*q == ' ' || *q == '\t') q++;
      size_t k = strlen(q);
      while (k && (q[k - 1] == '\r' || q[k - 1] == ' ' || q[k - 1] == '\t')) k--;
      if (k >= 2 && q[0] == '"' && q[k - 1] == '"') { /* NAME "quoted" */
        q++;
        k -= 2;
      }
      rtf_free(name);
      name = rtf_malloc(k + 1);
      if (!name) {
        st = rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", src);
        goto done;
      }
      memcpy(name, q, k);
      name[k] = 0;
    } else if (in_list(kw, skip_system, sizeof skip_system / sizeof *skip_system)) {
      /* Zemax writes tolerance and configuration lines after the surfaces. */
      continue;
    } else if (s && in_list(kw, skip_surface, sizeof skip_surface / sizeof *skip_surface)) {
      continue;
    } else if (s && !strcmp(kw, "TYPE")) {
      char t[32] = "";
      token(&q, t, sizeof t);
      if (!strcmp(t, "STANDARD")) s->type = ZT_STANDARD;
      else if (!strcmp(t, "EVENASPH")) s->type = ZT_EVENASPH;
      else if (!strcmp(t, "ODDASPH")) s->type = ZT_ODDASPH;
      else {
        st = rtf_error_set(err, RTF_EPARSE,
                           "%s:%d: TYPE %s: surface type not supported (STANDARD, EVENASPH and "
                           "ODDASPH are)",
                           src, line, t);
        goto done;
      }
      s->type_line = line;
    } else if (s && !strcmp(kw, "CURV")) {
      if ((st = number(&q, src, line, kw, 0, &s->curv, err))) goto done;
    } else if (s && !strcmp(kw, "DISZ")) {
      if ((st = number(&q, src, line, kw, 1, &s->disz, err))) goto done;
      s->has_disz = 1;
      s->disz_line = line;
    } else if (s && !strcmp(kw, "DIAM")) {
      if ((st = number(&q, src, line, kw, 0, &s->diam, err))) goto done;
      s->has_diam = 1;
    } else if (s && !strcmp(kw, "CONI")) {
      if ((st = number(&q, src, line, kw, 0, &s->coni, err))) goto done;
    } else if (s && !strcmp(kw, "CLAP")) {
      double rmin, rmax;
      if ((st = number(&q, src, line, kw, 0, &rmin, err)) ||
          (st = number(&q, src, line, kw, 0, &rmax, err)))
        goto done;
      if (rmin != 0 || !(rmax > 0)) {
        st = rtf_error_set(err, RTF_EPARSE,
                           "%s:%d: CLAP %g %g: only a full circular aperture (CLAP 0 R) is "
                           "supported",
                           src, line, rmin, rmax);
        goto done;
      }
      s->clap = rmax;
    } else if (s && !strcmp(kw, "PARM")) {
      double idx;
      if ((st = number(&q, src, line, kw, 0, &idx, err)) ||
          (st = number(&q, src, line, kw, 0, &v, err)))
        goto done;
      if (v == 0) continue; /* a zero parameter changes no surface type */
      if (s->type == ZT_STANDARD) {
        st = rtf_error_set(err, RTF_EPARSE,
                           "%s:%d: PARM %g %g on a STANDARD surface (which has no parameters)",
                           src, line, idx, v);
        goto done;
      }
      if (!(idx >= 1 && idx <= RTF_ASPHERE_MAX_TERMS && idx == floor(idx))) {
        if (s->type == ZT_ODDASPH)
          st = rtf_error_set(err, RTF_EPARSE,
                             "%s:%d: PARM %g: ODDASPH takes parameters 1..%d (r^1 .. r^%d)", src,
                             line, idx, RTF_ASPHERE_MAX_TERMS, RTF_ASPHERE_MAX_TERMS);
        else
          st = rtf_error_set(err, RTF_EPARSE,
                             "%s:%d: PARM %g: EVENASPH takes parameters 1..%d (r^2 .. r^%d)", src,
                             line, idx, RTF_ASPHERE_MAX_TERMS, 2 * RTF_ASPHERE_MAX_TERMS);
        goto done;
      }
      if (s->type == ZT_ODDASPH && idx == 1) {
        st = rtf_error_set(err, RTF_EPARSE,
                           "%s:%d: PARM 1 %g: the ODDASPH r^1 term makes the vertex a cone, "
                           "which is not supported",
                           src, line, v);
        goto done;
      }
      s->parm[(int)idx - 1] = v;
    } else if (s && !strcmp(kw, "STOP")) {
      s->is_stop = 1;
    } else if (s && !strcmp(kw, "GLAS")) {
      if ((st = glass(q, src, line, s, err))) goto done;
    } else {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%d: keyword '%s' is not supported%s", src, line, kw,
                         s ? " on a surface" : "");
      goto done;
    }
  }
  if (!nz) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: no SURF records: not a Zemax lens file", src);
    goto done;
  }
  if (!mode_seen) {
    st = rtf_error_set(err, RTF_EPARSE, "%s: no MODE line (a sequential file has MODE SEQ)", src);
    goto done;
  }
  /* A PARM read before its surface's TYPE EVENASPH/ODDASPH line was checked against
   * STANDARD; Zemax writes TYPE first, so no reordering is needed. */
  st = build(z, nz, src, name && *name ? name : src, lens, err);
done:
  rtf_free(z);
  rtf_free(name);
  rtf_free(buf);
  return st;
}
