/* scene.c: the pbrt-v4 subset parser (scene.h lists what it accepts). The
 * parser keeps pbrt's graphics state (current transform, material, area light)
 * on a stack; every parameter a directive is given must be consumed by it, so
 * an unknown or misspelt parameter is an error rather than silently ignored. */
#include "scene.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "alloc.h"
#include "bvh.h"
#include "fileio.h"

#define MAX_INCLUDE_DEPTH 32
#define MAX_ATTRIBUTE_DEPTH 1024

/* ---- matrices: row-major 4x4 ---- */

static void mat_identity(double m[16]) {
  memset(m, 0, 16 * sizeof *m);
  m[0] = m[5] = m[10] = m[15] = 1;
}

static void mat_mul(const double a[16], const double b[16], double r[16]) {
  double t[16];
  for (int i = 0; i < 4; i++)
    for (int j = 0; j < 4; j++) {
      double s = 0;
      for (int k = 0; k < 4; k++) s += a[4 * i + k] * b[4 * k + j];
      t[4 * i + j] = s;
    }
  memcpy(r, t, sizeof t);
}

/* Gauss-Jordan with partial pivoting; returns -1 for a singular matrix. */
static int mat_inverse(const double m[16], double inv[16]) {
  double a[4][8];
  for (int i = 0; i < 4; i++)
    for (int j = 0; j < 4; j++) {
      a[i][j] = m[4 * i + j];
      a[i][4 + j] = i == j;
    }
  for (int c = 0; c < 4; c++) {
    int piv = c;
    for (int r = c + 1; r < 4; r++)
      if (fabs(a[r][c]) > fabs(a[piv][c])) piv = r;
    if (fabs(a[piv][c]) < 1e-300) return -1;
    if (piv != c)
      for (int j = 0; j < 8; j++) {
        double t = a[c][j];
        a[c][j] = a[piv][j];
        a[piv][j] = t;
      }
    double d = a[c][c];
    for (int j = 0; j < 8; j++) a[c][j] /= d;
    for (int r = 0; r < 4; r++)
      if (r != c) {
        double f = a[r][c];
        if (f != 0)
          for (int j = 0; j < 8; j++) a[r][j] -= f * a[c][j];
      }
  }
  for (int i = 0; i < 4; i++)
    for (int j = 0; j < 4; j++) inv[4 * i + j] = a[i][4 + j];
  return 0;
}

static void xform_point(const double m[16], const double p[3], double r[3]) {
  double q[3];
  for (int i = 0; i < 3; i++)
    q[i] = m[4 * i] * p[0] + m[4 * i + 1] * p[1] + m[4 * i + 2] * p[2] + m[4 * i + 3];
  double w = m[12] * p[0] + m[13] * p[1] + m[14] * p[2] + m[15];
  for (int i = 0; i < 3; i++) r[i] = w != 1 && w != 0 ? q[i] / w : q[i];
}

static void xform_vector(const double m[16], const double v[3], double r[3]) {
  double q[3];
  for (int i = 0; i < 3; i++) q[i] = m[4 * i] * v[0] + m[4 * i + 1] * v[1] + m[4 * i + 2] * v[2];
  memcpy(r, q, sizeof q);
}

/* Normals transform by the inverse transpose. */
static void xform_normal(const double inv[16], const double n[3], double r[3]) {
  double q[3];
  for (int i = 0; i < 3; i++) q[i] = inv[i] * n[0] + inv[4 + i] * n[1] + inv[8 + i] * n[2];
  memcpy(r, q, sizeof q);
}

static double det3(const double m[16]) {
  return m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
         m[2] * (m[4] * m[9] - m[5] * m[8]);
}

static void normalize3(double v[3]) {
  double l = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  if (l > 0) v[0] /= l, v[1] /= l, v[2] /= l;
}

static void cross3(const double a[3], const double b[3], double r[3]) {
  double t[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
  memcpy(r, t, sizeof t);
}

/* ---- lexer ---- */

enum tok_kind { T_EOF = 0, T_WORD, T_STRING, T_NUM, T_LBRACK, T_RBRACK };

typedef struct token {
  int kind;
  const char *s; /* into the text; strings without their quotes */
  size_t len;
  double num;
  int line;
} token;

typedef struct lexer {
  const char *file;
  const char *text;
  size_t len, pos;
  int line;
  token peeked;
  int has_peek;
} lexer;

typedef struct param {
  char type[16];
  char name[64];
  int line;
  int used;
  size_t n;
  double *num;     /* numeric and bool values */
  char **str;      /* string and texture values */
  int is_string;
} param;

typedef struct gstate {
  double ctm[16];
  int material;
  int emitter;
} gstate;

typedef struct named_tex {
  char *name;
  int index;
  int is_float;
} named_tex;

typedef struct parser {
  rtf_scene *s;
  rtf_error *err;
  char *basedir;       /* folder of the first file, for Include and lensfile */
  gstate g;
  gstate *stack;
  size_t depth;
  int in_world;
  int depth_include;
  named_tex *tex;
  size_t ntex;
  size_t cap_stack, cap_tris, cap_quads, cap_prims, cap_mats, cap_texs, cap_emit, cap_dist;
  param *params;
  size_t nparams, cap_params;
  /* where the directive being handled was read, for messages */
  const char *file;
  int line;
  char directive[32];
} parser;

static int perr(parser *p, int status, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int perr(parser *p, int status, const char *fmt, ...) {
  char msg[RTF_ERROR_MSG_MAX];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(msg, sizeof msg, fmt, ap);
  va_end(ap);
  if (p->directive[0])
    return rtf_error_set(p->err, status, "%s:%d: %s: %s", p->file, p->line, p->directive, msg);
  return rtf_error_set(p->err, status, "%s:%d: %s", p->file, p->line, msg);
}

static int lex_next(parser *p, lexer *lx, token *t) {
  if (lx->has_peek) {
    *t = lx->peeked;
    lx->has_peek = 0;
    return RTF_OK;
  }
  const char *s = lx->text;
  for (;;) {
    while (lx->pos < lx->len && isspace((unsigned char)s[lx->pos])) {
      if (s[lx->pos] == '\n') lx->line++;
      lx->pos++;
    }
    if (lx->pos < lx->len && s[lx->pos] == '#') {
      while (lx->pos < lx->len && s[lx->pos] != '\n') lx->pos++;
      continue;
    }
    break;
  }
  memset(t, 0, sizeof *t);
  t->line = lx->line;
  if (lx->pos >= lx->len) return t->kind = T_EOF, RTF_OK;
  char c = s[lx->pos];
  if (c == '[' || c == ']') {
    t->kind = c == '[' ? T_LBRACK : T_RBRACK;
    t->s = s + lx->pos++;
    t->len = 1;
    return RTF_OK;
  }
  if (c == '"') {
    size_t b = ++lx->pos;
    while (lx->pos < lx->len && s[lx->pos] != '"' && s[lx->pos] != '\n') lx->pos++;
    if (lx->pos >= lx->len || s[lx->pos] != '"') {
      p->file = lx->file, p->line = t->line, p->directive[0] = '\0';
      return perr(p, RTF_EPARSE, "unterminated string");
    }
    t->kind = T_STRING;
    t->s = s + b;
    t->len = lx->pos - b;
    lx->pos++;
    return RTF_OK;
  }
  size_t b = lx->pos;
  while (lx->pos < lx->len && !isspace((unsigned char)s[lx->pos]) && s[lx->pos] != '[' &&
         s[lx->pos] != ']' && s[lx->pos] != '"' && s[lx->pos] != '#')
    lx->pos++;
  t->s = s + b;
  t->len = lx->pos - b;
  if (isdigit((unsigned char)c) || c == '-' || c == '+' || c == '.') {
    char buf[64];
    if (t->len >= sizeof buf) goto badnum;
    memcpy(buf, t->s, t->len);
    buf[t->len] = '\0';
    char *end;
    errno = 0;
    t->num = strtod(buf, &end);
    if (*end) goto badnum;
    if (errno == ERANGE || !isfinite(t->num)) goto nonfinite;
    t->kind = T_NUM;
    return RTF_OK;
  badnum:
    p->file = lx->file, p->line = t->line, p->directive[0] = '\0';
    return perr(p, RTF_EPARSE, "'%.*s' is not a number", (int)(t->len > 40 ? 40 : t->len), t->s);
  }
  /* nan and inf are words to the lexer; refused here by name, or they would
   * surface as "needs 3 numbers, found 0". */
  if ((t->len == 3 && (!strncasecmp(t->s, "nan", 3) || !strncasecmp(t->s, "inf", 3))) ||
      (t->len == 8 && !strncasecmp(t->s, "infinity", 8)))
    goto nonfinite;
  t->kind = T_WORD;
  return RTF_OK;
nonfinite:
  p->file = lx->file, p->line = t->line, p->directive[0] = '\0';
  return perr(p, RTF_EPARSE, "'%.*s' is not a finite number", (int)(t->len > 40 ? 40 : t->len), t->s);
}

static int lex_peek(parser *p, lexer *lx, token *t) {
  if (!lx->has_peek) {
    int st = lex_next(p, lx, &lx->peeked);
    if (st) return st;
    lx->has_peek = 1;
  }
  *t = lx->peeked;
  return RTF_OK;
}

static int tok_is(const token *t, const char *w) {
  return t->len == strlen(w) && !memcmp(t->s, w, t->len);
}

/* Copy a token's text into a NUL-terminated buffer. */
static void tok_copy(const token *t, char *buf, size_t n) {
  size_t k = t->len < n - 1 ? t->len : n - 1;
  memcpy(buf, t->s, k);
  buf[k] = '\0';
}

/* ---- growable arrays ---- */

static int grow(parser *p, void **arr, size_t *cap, size_t need, size_t elem) {
  if (need <= *cap) return RTF_OK;
  size_t nc = *cap ? *cap : 16;
  while (nc < need) nc *= 2;
  void *n = rtf_realloc(*arr, nc * elem);
  if (!n) return rtf_error_set(p->err, RTF_ENOMEM, "%s:%d: out of memory", p->file, p->line);
  *arr = n;
  *cap = nc;
  return RTF_OK;
}

static char *dupstr(const char *s, size_t n) {
  char *d = rtf_malloc(n + 1);
  if (d) {
    memcpy(d, s, n);
    d[n] = '\0';
  }
  return d;
}

/* ---- parameters ---- */

static void params_clear(parser *p) {
  for (size_t i = 0; i < p->nparams; i++) {
    rtf_free(p->params[i].num);
    if (p->params[i].str)
      for (size_t k = 0; k < p->params[i].n; k++) rtf_free(p->params[i].str[k]);
    rtf_free(p->params[i].str);
  }
  p->nparams = 0;
}

static const char *const known_types[] = {"float",   "integer", "string",  "bool",
                                          "rgb",     "point2",  "point3",  "point",
                                          "vector3", "vector",  "normal",  "normal3",
                                          "texture", "spectrum", "blackbody", "vector2"};

/* Read the parameter list that follows a directive's fixed arguments. */
static int read_params(parser *p, lexer *lx) {
  params_clear(p);
  for (;;) {
    token t;
    int st = lex_peek(p, lx, &t);
    if (st) return st;
    if (t.kind != T_STRING) return RTF_OK;
    lex_next(p, lx, &t);
    char decl[96];
    tok_copy(&t, decl, sizeof decl);
    char type[16], name[64];
    if (sscanf(decl, "%15s %63s", type, name) != 2)
      return perr(p, RTF_EPARSE, "parameter \"%s\" is not \"type name\"", decl);
    int ok = 0;
    for (size_t i = 0; i < sizeof known_types / sizeof *known_types; i++)
      if (!strcmp(type, known_types[i])) ok = 1;
    if (!ok) return perr(p, RTF_EPARSE, "parameter \"%s\": unknown type '%s'", decl, type);
    if (!strcmp(type, "spectrum") || !strcmp(type, "blackbody"))
      return perr(p, RTF_EUNSUPPORTED, "parameter \"%s\": %s values are outside the subset (use rgb)",
                  decl, type);
    st = grow(p, (void **)&p->params, &p->cap_params, p->nparams + 1, sizeof *p->params);
    if (st) return st;
    param *pa = &p->params[p->nparams++];
    memset(pa, 0, sizeof *pa);
    snprintf(pa->type, sizeof pa->type, "%s", type);
    snprintf(pa->name, sizeof pa->name, "%s", name);
    pa->line = t.line;
    pa->is_string = !strcmp(type, "string") || !strcmp(type, "texture");
    int isbool = !strcmp(type, "bool");
    int bracket = 0;
    st = lex_peek(p, lx, &t);
    if (st) return st;
    if (t.kind == T_LBRACK) {
      lex_next(p, lx, &t);
      bracket = 1;
    }
    size_t cap = 0;
    for (;;) {
      st = lex_peek(p, lx, &t);
      if (st) return st;
      if (bracket && t.kind == T_RBRACK) {
        lex_next(p, lx, &t);
        break;
      }
      if (t.kind == T_EOF) {
        if (bracket) return perr(p, RTF_EPARSE, "parameter \"%s\": missing ']'", decl);
        break;
      }
      if (!bracket && pa->n == 1) break;
      lex_next(p, lx, &t);
      if (pa->is_string) {
        if (t.kind != T_STRING)
          return perr(p, RTF_EPARSE, "parameter \"%s\": expected a quoted string", decl);
        if ((st = grow(p, (void **)&pa->str, &cap, pa->n + 1, sizeof *pa->str))) return st;
        pa->str[pa->n] = dupstr(t.s, t.len);
        if (!pa->str[pa->n]) return rtf_error_set(p->err, RTF_ENOMEM, "out of memory");
        pa->n++;
      } else {
        double v;
        if (isbool && (t.kind == T_WORD || t.kind == T_STRING) && (tok_is(&t, "true") || tok_is(&t, "false")))
          v = tok_is(&t, "true");
        else if (!isbool && t.kind == T_NUM)
          v = t.num;
        else
          return perr(p, RTF_EPARSE, "parameter \"%s\": expected %s", decl,
                      isbool ? "true or false" : "a number");
        if ((st = grow(p, (void **)&pa->num, &cap, pa->n + 1, sizeof *pa->num))) return st;
        pa->num[pa->n++] = v;
      }
    }
    if (pa->n == 0) return perr(p, RTF_EPARSE, "parameter \"%s\" has no value", decl);
    if (!strcmp(type, "integer"))
      for (size_t k = 0; k < pa->n; k++)
        if (pa->num[k] != floor(pa->num[k]))
          return perr(p, RTF_EPARSE, "parameter \"%s\": %g is not an integer", decl, pa->num[k]);
  }
}

/* Types that may stand for one another: pbrt-v4 spells some two ways. */
static int type_matches(const char *want, const char *have) {
  if (!strcmp(want, have)) return 1;
  if (!strcmp(want, "point3")) return !strcmp(have, "point");
  if (!strcmp(want, "normal")) return !strcmp(have, "normal3");
  if (!strcmp(want, "vector3")) return !strcmp(have, "vector");
  return 0;
}

static param *find_param(parser *p, const char *type, const char *name) {
  for (size_t i = 0; i < p->nparams; i++)
    if (!strcmp(p->params[i].name, name) && (!type || type_matches(type, p->params[i].type))) {
      p->params[i].used = 1;
      return &p->params[i];
    }
  return NULL;
}

/* Fetch one number; `count` values expected exactly when count > 0. */
static int get_nums(parser *p, const char *type, const char *name, size_t count, double *out,
                    int *found) {
  param *pa = find_param(p, type, name);
  if (found) *found = pa != NULL;
  if (!pa) return RTF_OK;
  if (pa->n != count)
    return perr(p, RTF_EPARSE, "\"%s %s\" needs %zu value%s, has %zu", type, name, count,
                count > 1 ? "s" : "", pa->n);
  memcpy(out, pa->num, count * sizeof *out);
  return RTF_OK;
}

static int get_float(parser *p, const char *name, double *v) {
  return get_nums(p, "float", name, 1, v, NULL);
}

static int get_int(parser *p, const char *name, double *v) {
  return get_nums(p, "integer", name, 1, v, NULL);
}

static const char *get_string(parser *p, const char *type, const char *name) {
  param *pa = find_param(p, type, name);
  return pa ? pa->str[0] : NULL;
}

/* A parameter with the right name but the wrong type is reported as such. */
static int check_params_used(parser *p) {
  for (size_t i = 0; i < p->nparams; i++)
    if (!p->params[i].used) {
      p->line = p->params[i].line;
      return perr(p, RTF_EUNSUPPORTED, "parameter \"%s %s\" is not in the supported subset",
                  p->params[i].type, p->params[i].name);
    }
  return RTF_OK;
}

static int get_rgb(parser *p, const char *name, float rgb[3], int *found) {
  double v[3];
  int f;
  int st = get_nums(p, "rgb", name, 3, v, &f);
  if (st) return st;
  if (found) *found = f;
  if (f) {
    for (int i = 0; i < 3; i++) {
      if (v[i] < 0) return perr(p, RTF_EPARSE, "\"rgb %s\": negative value %g", name, v[i]);
      rgb[i] = (float)v[i];
    }
  }
  return RTF_OK;
}

/* ---- paths ---- */

static char *join_path(const char *dir, const char *rel) {
  if (rel[0] == '/' || !dir || !dir[0]) return dupstr(rel, strlen(rel));
  size_t a = strlen(dir), b = strlen(rel);
  char *r = rtf_malloc(a + b + 2);
  if (r) {
    memcpy(r, dir, a);
    r[a] = '/';
    memcpy(r + a + 1, rel, b + 1);
  }
  return r;
}

static char *dirname_of(const char *path) {
  const char *s = strrchr(path, '/');
  if (!s) return dupstr("", 0);
  return dupstr(path, (size_t)(s - path));
}

/* ---- scene additions ---- */

static int add_prim(parser *p, int kind, size_t index) {
  int st = grow(p, (void **)&p->s->prims, &p->cap_prims, p->s->nprims + 1, sizeof *p->s->prims);
  if (st) return st;
  rtf_scene_prim *pr = &p->s->prims[p->s->nprims++];
  pr->kind = kind;
  pr->index = (uint32_t)index;
  pr->material = p->g.material;
  pr->emitter = p->g.emitter;
  return RTF_OK;
}

static int add_triangle(parser *p, const double P[3][3], const double N[3][3], int has_n,
                        const double uv[3][2], int mirrored) {
  rtf_scene *s = p->s;
  int st = grow(p, (void **)&s->tris, &p->cap_tris, s->ntris + 1, sizeof *s->tris);
  if (st) return st;
  rtf_scene_triangle *t = &s->tris[s->ntris];
  memcpy(t->p, P, sizeof t->p);
  memcpy(t->uv, uv, sizeof t->uv);
  t->has_n = has_n;
  if (has_n) memcpy(t->n, N, sizeof t->n);
  double e1[3], e2[3];
  for (int i = 0; i < 3; i++) e1[i] = P[1][i] - P[0][i], e2[i] = P[2][i] - P[0][i];
  cross3(e1, e2, t->ng);
  double l = sqrt(t->ng[0] * t->ng[0] + t->ng[1] * t->ng[1] + t->ng[2] * t->ng[2]);
  if (!(l > 0)) return RTF_OK; /* degenerate: pbrt-v4 skips them too */
  t->area = 0.5 * l;
  normalize3(t->ng);
  /* pbrt-v4: the geometric normal follows the shading normals if given, else
   * it is flipped when the object-to-world transform mirrors. */
  if (has_n) {
    double ns[3] = {N[0][0] + N[1][0] + N[2][0], N[0][1] + N[1][1] + N[2][1],
                    N[0][2] + N[1][2] + N[2][2]};
    if (ns[0] * t->ng[0] + ns[1] * t->ng[1] + ns[2] * t->ng[2] < 0)
      for (int i = 0; i < 3; i++) t->ng[i] = -t->ng[i];
  } else if (mirrored) {
    for (int i = 0; i < 3; i++) t->ng[i] = -t->ng[i];
  }
  s->ntris++;
  return add_prim(p, RTF_PRIM_TRIANGLE, s->ntris - 1);
}

/* Uniform scale factor of the 3x3 part, or 0 if it is not a similarity. */
static double uniform_scale(const double m[16]) {
  double c[3];
  for (int j = 0; j < 3; j++)
    c[j] = sqrt(m[j] * m[j] + m[4 + j] * m[4 + j] + m[8 + j] * m[8 + j]);
  for (int a = 0; a < 3; a++)
    for (int b = a + 1; b < 3; b++) {
      double d = m[a] * m[b] + m[4 + a] * m[4 + b] + m[8 + a] * m[8 + b];
      if (fabs(d) > 1e-9 * c[a] * c[b]) return 0;
    }
  if (fabs(c[0] - c[1]) > 1e-9 * c[0] || fabs(c[0] - c[2]) > 1e-9 * c[0]) return 0;
  return c[0];
}

static int add_quadric(parser *p, int kind, double radius, double height) {
  rtf_scene *s = p->s;
  double inv[16];
  if (mat_inverse(p->g.ctm, inv) != 0) return perr(p, RTF_EINVAL, "the current transform is singular");
  double sc = uniform_scale(p->g.ctm);
  if (p->g.emitter >= 0 && sc == 0)
    return perr(p, RTF_EUNSUPPORTED,
                "an area light on a non-uniformly scaled %s is outside the subset",
                kind == RTF_PRIM_SPHERE ? "sphere" : "disk");
  int st = grow(p, (void **)&s->quads, &p->cap_quads, s->nquads + 1, sizeof *s->quads);
  if (st) return st;
  rtf_scene_quadric *q = &s->quads[s->nquads++];
  memcpy(q->world_from_object, p->g.ctm, 12 * sizeof(double));
  memcpy(q->object_from_world, inv, 12 * sizeof(double));
  q->radius = radius;
  q->height = height;
  q->area_scale = sc * sc;
  return add_prim(p, kind, s->nquads - 1);
}

/* ---- directives ---- */

static int need_nums(parser *p, lexer *lx, double *v, size_t n) {
  token t;
  int st = lex_peek(p, lx, &t);
  if (st) return st;
  int bracket = t.kind == T_LBRACK;
  if (bracket) lex_next(p, lx, &t);
  for (size_t i = 0; i < n; i++) {
    if ((st = lex_next(p, lx, &t))) return st;
    if (t.kind != T_NUM) return perr(p, RTF_EPARSE, "needs %zu numbers, found %zu", n, i);
    v[i] = t.num;
  }
  if (bracket) {
    if ((st = lex_next(p, lx, &t))) return st;
    if (t.kind != T_RBRACK) return perr(p, RTF_EPARSE, "needs exactly %zu numbers in [ ]", n);
  }
  return RTF_OK;
}

static int need_string(parser *p, lexer *lx, char *buf, size_t n, const char *what) {
  token t;
  int st = lex_next(p, lx, &t);
  if (st) return st;
  if (t.kind != T_STRING) return perr(p, RTF_EPARSE, "needs a quoted %s", what);
  if (t.len >= n) return perr(p, RTF_EPARSE, "%s is too long", what);
  tok_copy(&t, buf, n);
  return RTF_OK;
}

static void apply(parser *p, const double m[16]) { mat_mul(p->g.ctm, m, p->g.ctm); }

static int do_lookat(parser *p, lexer *lx) {
  double v[9];
  int st = need_nums(p, lx, v, 9);
  if (st) return st;
  double dir[3] = {v[3] - v[0], v[4] - v[1], v[5] - v[2]}, up[3] = {v[6], v[7], v[8]};
  normalize3(dir);
  normalize3(up);
  double right[3], nup[3];
  cross3(up, dir, right);
  double rl = sqrt(right[0] * right[0] + right[1] * right[1] + right[2] * right[2]);
  if (!(rl > 1e-12)) return perr(p, RTF_EINVAL, "the up vector is parallel to the view direction");
  normalize3(right);
  cross3(dir, right, nup);
  /* world-from-camera has columns right, up, dir, eye; LookAt multiplies by its inverse */
  double wfc[16] = {right[0], nup[0], dir[0], v[0], right[1], nup[1], dir[1], v[1],
                    right[2], nup[2], dir[2], v[2], 0, 0, 0, 1};
  double cfw[16];
  if (mat_inverse(wfc, cfw)) return perr(p, RTF_EINVAL, "degenerate LookAt");
  apply(p, cfw);
  return RTF_OK;
}

static int do_transform(parser *p, lexer *lx, int concat) {
  double v[16], m[16];
  int st = need_nums(p, lx, v, 16);
  if (st) return st;
  /* pbrt writes the matrix column by column */
  for (int i = 0; i < 4; i++)
    for (int j = 0; j < 4; j++) m[4 * i + j] = v[4 * j + i];
  if (concat)
    apply(p, m);
  else
    memcpy(p->g.ctm, m, sizeof m);
  return RTF_OK;
}

static int do_rotate(parser *p, lexer *lx) {
  double v[4];
  int st = need_nums(p, lx, v, 4);
  if (st) return st;
  double a[3] = {v[1], v[2], v[3]};
  double l = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
  if (!(l > 0)) return perr(p, RTF_EINVAL, "rotation axis is zero");
  for (int i = 0; i < 3; i++) a[i] /= l;
  double th = v[0] * M_PI / 180, s = sin(th), c = cos(th);
  double m[16] = {a[0] * a[0] + (1 - a[0] * a[0]) * c, a[0] * a[1] * (1 - c) - a[2] * s,
                  a[0] * a[2] * (1 - c) + a[1] * s, 0,
                  a[0] * a[1] * (1 - c) + a[2] * s, a[1] * a[1] + (1 - a[1] * a[1]) * c,
                  a[1] * a[2] * (1 - c) - a[0] * s, 0,
                  a[0] * a[2] * (1 - c) - a[1] * s, a[1] * a[2] * (1 - c) + a[0] * s,
                  a[2] * a[2] + (1 - a[2] * a[2]) * c, 0,
                  0, 0, 0, 1};
  apply(p, m);
  return RTF_OK;
}

static int do_camera(parser *p, lexer *lx) {
  char name[64];
  int st = need_string(p, lx, name, sizeof name, "camera type");
  if (st || (st = read_params(p, lx))) return st;
  if (p->in_world) return perr(p, RTF_EPARSE, "must come before WorldBegin");
  rtf_scene_camera *c = &p->s->camera;
  double inv[16];
  if (mat_inverse(p->g.ctm, inv)) return perr(p, RTF_EINVAL, "the current transform is singular");
  memcpy(c->world_from_camera, inv, sizeof inv);
  c->declared = 1;
  rtf_free(c->lensfile);
  c->lensfile = NULL;
  if (!strcmp(name, "perspective")) {
    c->kind = RTF_SCENE_CAMERA_PERSPECTIVE;
    c->fov_deg = 90;
    double lr = 0, fd;
    if ((st = get_float(p, "fov", &c->fov_deg)) || (st = get_float(p, "lensradius", &lr)) ||
        (st = get_float(p, "focaldistance", &fd)))
      return st;
    if (!(c->fov_deg > 0 && c->fov_deg < 180))
      return perr(p, RTF_EINVAL, "fov %g must lie in (0, 180) degrees", c->fov_deg);
    if (lr != 0)
      return perr(p, RTF_EUNSUPPORTED, "lensradius %g: the thin-lens model is outside the subset "
                  "(use the realistic camera)", lr);
  } else if (!strcmp(name, "realistic") || !strcmp(name, "raytransfer")) {
    int real = name[0] == 'r' && name[1] == 'e';
    c->kind = real ? RTF_SCENE_CAMERA_REALISTIC : RTF_SCENE_CAMERA_RAYTRANSFER;
    const char *lf = get_string(p, "string", "lensfile");
    if (!lf) return perr(p, RTF_EPARSE, "needs \"string lensfile\"");
    c->lensfile = join_path(p->basedir, lf);
    if (!c->lensfile) return rtf_error_set(p->err, RTF_ENOMEM, "out of memory");
    if (real) {
      c->aperture_diameter_mm = 1.0;
      c->focus_distance_m = 10.0;
      if ((st = get_float(p, "aperturediameter", &c->aperture_diameter_mm)) ||
          (st = get_float(p, "focusdistance", &c->focus_distance_m)))
        return st;
      if (!(c->aperture_diameter_mm > 0))
        return perr(p, RTF_EINVAL, "aperturediameter %g must be positive", c->aperture_diameter_mm);
      if (!(c->focus_distance_m > 0))
        return perr(p, RTF_EINVAL, "focusdistance %g must be positive", c->focus_distance_m);
    } else {
      c->film_distance_m = 0;
      if ((st = get_float(p, "filmdistance", &c->film_distance_m))) return st;
      if (c->film_distance_m < 0)
        return perr(p, RTF_EINVAL, "filmdistance %g must be positive", c->film_distance_m);
    }
  } else {
    return perr(p, RTF_EUNSUPPORTED, "camera \"%s\" is outside the subset (perspective, "
                "realistic, raytransfer)", name);
  }
  return check_params_used(p);
}

static int do_film(parser *p, lexer *lx) {
  char name[64];
  int st = need_string(p, lx, name, sizeof name, "film type");
  if (st || (st = read_params(p, lx))) return st;
  if (p->in_world) return perr(p, RTF_EPARSE, "must come before WorldBegin");
  if (strcmp(name, "rgb"))
    return perr(p, RTF_EUNSUPPORTED, "film \"%s\" is outside the subset (rgb)", name);
  rtf_scene_film *f = &p->s->film;
  double xr = 1280, yr = 720, crop[4] = {0, 1, 0, 1};
  f->diagonal_mm = 35;
  if ((st = get_int(p, "xresolution", &xr)) || (st = get_int(p, "yresolution", &yr)) ||
      (st = get_float(p, "diagonal", &f->diagonal_mm)) ||
      (st = get_nums(p, "float", "cropwindow", 4, crop, NULL)))
    return st;
  if (xr < 1 || yr < 1 || xr > 65536 || yr > 65536)
    return perr(p, RTF_EINVAL, "resolution %gx%g must be within 1..65536", xr, yr);
  if (!(f->diagonal_mm > 0)) return perr(p, RTF_EINVAL, "diagonal %g must be positive", f->diagonal_mm);
  for (int i = 0; i < 4; i++)
    if (!(crop[i] >= 0 && crop[i] <= 1))
      return perr(p, RTF_EINVAL, "cropwindow values must lie in [0, 1]");
  f->xres = (size_t)xr;
  f->yres = (size_t)yr;
  /* pbrt: pixel bounds are ceil(res * crop) on both ends */
  f->x0 = (size_t)ceil(xr * fmin(crop[0], crop[1]));
  f->x1 = (size_t)ceil(xr * fmax(crop[0], crop[1]));
  f->y0 = (size_t)ceil(yr * fmin(crop[2], crop[3]));
  f->y1 = (size_t)ceil(yr * fmax(crop[2], crop[3]));
  if (f->x1 <= f->x0 || f->y1 <= f->y0) return perr(p, RTF_EINVAL, "cropwindow is empty");
  const char *fn = get_string(p, "string", "filename");
  if (fn) {
    rtf_free(f->filename);
    if (!(f->filename = dupstr(fn, strlen(fn)))) return rtf_error_set(p->err, RTF_ENOMEM, "out of memory");
  }
  return check_params_used(p);
}

static int do_sampler(parser *p, lexer *lx) {
  char name[64];
  int st = need_string(p, lx, name, sizeof name, "sampler type");
  if (st || (st = read_params(p, lx))) return st;
  if (p->in_world) return perr(p, RTF_EPARSE, "must come before WorldBegin");
  static const char *const names[] = {"halton", "independent", "paddedsobol", "pmj02bn",
                                      "sobol", "stratified", "zsobol"};
  int ok = 0;
  for (size_t i = 0; i < sizeof names / sizeof *names; i++) ok |= !strcmp(name, names[i]);
  if (!ok) return perr(p, RTF_EUNSUPPORTED, "sampler \"%s\" is not a pbrt-v4 sampler", name);
  double spp = 16, seed;
  if (!strcmp(name, "stratified")) {
    double xs = 4, ys = 4, jitter;
    if ((st = get_int(p, "xsamples", &xs)) || (st = get_int(p, "ysamples", &ys))) return st;
    get_nums(p, "bool", "jitter", 1, &jitter, NULL);
    spp = xs * ys;
  } else if ((st = get_int(p, "pixelsamples", &spp))) {
    return st;
  }
  if ((st = get_int(p, "seed", &seed))) return st;
  if (spp < 1 || spp > 1e7) return perr(p, RTF_EINVAL, "%g pixel samples is out of range", spp);
  p->s->spp = (size_t)spp;
  return check_params_used(p);
}

static int do_integrator(parser *p, lexer *lx) {
  char name[64];
  int st = need_string(p, lx, name, sizeof name, "integrator type");
  if (st || (st = read_params(p, lx))) return st;
  if (p->in_world) return perr(p, RTF_EPARSE, "must come before WorldBegin");
  if (strcmp(name, "path"))
    return perr(p, RTF_EUNSUPPORTED, "integrator \"%s\" is outside the subset (path)", name);
  double md = 5;
  if ((st = get_int(p, "maxdepth", &md))) return st;
  if (md < 0 || md > 1000) return perr(p, RTF_EINVAL, "maxdepth %g is out of range", md);
  p->s->maxdepth = (int)md;
  return check_params_used(p);
}

static int find_texture(parser *p, const char *name, int want_float, int *index) {
  for (size_t i = p->ntex; i-- > 0;)
    if (!strcmp(p->tex[i].name, name)) {
      if (p->tex[i].is_float != want_float)
        return perr(p, RTF_EPARSE, "texture \"%s\" is a %s texture, a %s one is needed", name,
                    p->tex[i].is_float ? "float" : "spectrum", want_float ? "float" : "spectrum");
      *index = p->tex[i].index;
      return RTF_OK;
    }
  return perr(p, RTF_EPARSE, "no texture named \"%s\"", name);
}

/* A texture-valued parameter: either a value (rgb for spectrum textures,
 * float for float ones) or a named texture. */
static int tex_value(parser *p, const char *name, int is_float, float rgb[3], int *ref) {
  *ref = -1;
  const char *tn = get_string(p, "texture", name);
  if (tn) return find_texture(p, tn, is_float, ref);
  if (is_float) {
    double v;
    int f, st = get_nums(p, "float", name, 1, &v, &f);
    if (st) return st;
    if (f) rgb[0] = rgb[1] = rgb[2] = (float)v;
    return RTF_OK;
  }
  return get_rgb(p, name, rgb, NULL);
}

static int do_texture(parser *p, lexer *lx) {
  char name[128], type[32], cls[64];
  int st;
  if ((st = need_string(p, lx, name, sizeof name, "texture name")) ||
      (st = need_string(p, lx, type, sizeof type, "texture type")) ||
      (st = need_string(p, lx, cls, sizeof cls, "texture class")) || (st = read_params(p, lx)))
    return st;
  if (!p->in_world) return perr(p, RTF_EPARSE, "must come after WorldBegin");
  int is_float = !strcmp(type, "float");
  if (!is_float && strcmp(type, "spectrum"))
    return perr(p, RTF_EPARSE, "texture type \"%s\" must be \"spectrum\" or \"float\"", type);
  rtf_scene_texture t;
  memset(&t, 0, sizeof t);
  t.ref[0] = t.ref[1] = -1;
  if (!strcmp(cls, "constant")) {
    t.kind = 0;
    t.value[0] = t.value[1] = t.value[2] = 1;
    int ref;
    if ((st = tex_value(p, "value", is_float, t.value, &ref))) return st;
    if (ref >= 0) t = p->s->texs[ref];
  } else if (!strcmp(cls, "checkerboard")) {
    t.kind = 1;
    t.uscale = t.vscale = 1;
    for (int i = 0; i < 3; i++) t.tex[0][i] = 1, t.tex[1][i] = 0;
    double dim = 2;
    const char *mapping = get_string(p, "string", "mapping");
    if (mapping && strcmp(mapping, "uv"))
      return perr(p, RTF_EUNSUPPORTED, "mapping \"%s\" is outside the subset (uv)", mapping);
    if ((st = get_int(p, "dimension", &dim)) || (st = get_float(p, "uscale", &t.uscale)) ||
        (st = get_float(p, "vscale", &t.vscale)) || (st = get_float(p, "udelta", &t.udelta)) ||
        (st = get_float(p, "vdelta", &t.vdelta)) ||
        (st = tex_value(p, "tex1", is_float, t.tex[0], &t.ref[0])) ||
        (st = tex_value(p, "tex2", is_float, t.tex[1], &t.ref[1])))
      return st;
    if (dim != 2) return perr(p, RTF_EUNSUPPORTED, "dimension %g: only 2-D checkerboards", dim);
  } else {
    return perr(p, RTF_EUNSUPPORTED, "texture class \"%s\" is outside the subset "
                "(constant, checkerboard)", cls);
  }
  if ((st = check_params_used(p))) return st;
  rtf_scene *s = p->s;
  if ((st = grow(p, (void **)&s->texs, &p->cap_texs, s->ntexs + 1, sizeof *s->texs))) return st;
  s->texs[s->ntexs++] = t;
  size_t cap = p->ntex;
  named_tex *nt = rtf_realloc(p->tex, (cap + 1) * sizeof *nt);
  if (!nt) return rtf_error_set(p->err, RTF_ENOMEM, "out of memory");
  p->tex = nt;
  nt[p->ntex].name = dupstr(name, strlen(name));
  if (!nt[p->ntex].name) return rtf_error_set(p->err, RTF_ENOMEM, "out of memory");
  nt[p->ntex].index = (int)s->ntexs - 1;
  nt[p->ntex].is_float = is_float;
  p->ntex++;
  return RTF_OK;
}

static int do_material(parser *p, lexer *lx) {
  char name[64];
  int st = need_string(p, lx, name, sizeof name, "material type");
  if (st || (st = read_params(p, lx))) return st;
  if (!p->in_world) return perr(p, RTF_EPARSE, "must come after WorldBegin");
  if (strcmp(name, "diffuse"))
    return perr(p, RTF_EUNSUPPORTED, "material \"%s\" is outside the subset (diffuse)", name);
  rtf_scene_material m = {{0.5f, 0.5f, 0.5f}, -1};
  if ((st = tex_value(p, "reflectance", 0, m.reflectance, &m.texture))) return st;
  for (int i = 0; i < 3; i++)
    if (m.reflectance[i] > 1) return perr(p, RTF_EINVAL, "reflectance %g exceeds 1", m.reflectance[i]);
  if ((st = check_params_used(p))) return st;
  rtf_scene *s = p->s;
  if ((st = grow(p, (void **)&s->mats, &p->cap_mats, s->nmats + 1, sizeof *s->mats))) return st;
  s->mats[s->nmats++] = m;
  p->g.material = (int)s->nmats - 1;
  return RTF_OK;
}

static int do_light(parser *p, lexer *lx) {
  char name[64];
  int st = need_string(p, lx, name, sizeof name, "light type");
  if (st || (st = read_params(p, lx))) return st;
  if (!p->in_world) return perr(p, RTF_EPARSE, "must come after WorldBegin");
  float L[3] = {1, 1, 1};
  double scale = 1;
  if ((st = get_rgb(p, "L", L, NULL)) || (st = get_float(p, "scale", &scale))) return st;
  rtf_scene *s = p->s;
  if (!strcmp(name, "infinite")) {
    if ((st = check_params_used(p))) return st;
    for (int i = 0; i < 3; i++) s->infinite_L[i] += (float)(L[i] * scale);
    s->has_infinite = 1;
    return RTF_OK;
  }
  if (!strcmp(name, "distant")) {
    double from[3] = {0, 0, 0}, to[3] = {0, 0, 1};
    if ((st = get_nums(p, "point3", "from", 3, from, NULL)) ||
        (st = get_nums(p, "point3", "to", 3, to, NULL)) || (st = check_params_used(p)))
      return st;
    double w[3] = {from[0] - to[0], from[1] - to[1], from[2] - to[2]};
    xform_vector(p->g.ctm, w, w);
    double l = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    if (!(l > 0)) return perr(p, RTF_EINVAL, "from and to coincide");
    if ((st = grow(p, (void **)&s->distant, &p->cap_dist, s->ndistant + 1, sizeof *s->distant)))
      return st;
    rtf_scene_distant *d = &s->distant[s->ndistant++];
    for (int i = 0; i < 3; i++) d->w[i] = w[i] / l, d->L[i] = (float)(L[i] * scale);
    return RTF_OK;
  }
  return perr(p, RTF_EUNSUPPORTED, "light \"%s\" is outside the subset (infinite, distant)", name);
}

static int do_area_light(parser *p, lexer *lx) {
  char name[64];
  int st = need_string(p, lx, name, sizeof name, "area light type");
  if (st || (st = read_params(p, lx))) return st;
  if (!p->in_world) return perr(p, RTF_EPARSE, "must come after WorldBegin");
  if (strcmp(name, "diffuse"))
    return perr(p, RTF_EUNSUPPORTED, "area light \"%s\" is outside the subset (diffuse)", name);
  rtf_scene_emitter e = {{1, 1, 1}, 0};
  double scale = 1, two = 0;
  if ((st = get_rgb(p, "L", e.L, NULL)) || (st = get_float(p, "scale", &scale)) ||
      (st = get_nums(p, "bool", "twosided", 1, &two, NULL)) || (st = check_params_used(p)))
    return st;
  for (int i = 0; i < 3; i++) e.L[i] = (float)(e.L[i] * scale);
  e.twosided = two != 0;
  rtf_scene *s = p->s;
  if ((st = grow(p, (void **)&s->emitters, &p->cap_emit, s->nemitters + 1, sizeof *s->emitters)))
    return st;
  s->emitters[s->nemitters++] = e;
  p->g.emitter = (int)s->nemitters - 1;
  return RTF_OK;
}

/* Mesh data shared by trianglemesh and bilinearmesh: transformed to world. */
static int mesh_arrays(parser *p, size_t per, const char *shape, double **P, size_t *np,
                       double **N, double **uv, long **idx, size_t *nidx) {
  param *pp = find_param(p, "point3", "P");
  if (!pp) return perr(p, RTF_EPARSE, "%s needs \"point3 P\"", shape);
  if (pp->n % 3) return perr(p, RTF_EPARSE, "\"point3 P\" has %zu values, not a multiple of 3", pp->n);
  *np = pp->n / 3;
  param *pn = find_param(p, "normal", "N"), *pu = find_param(p, "point2", "uv");
  param *pi = find_param(p, "integer", "indices");
  if (pn && pn->n != pp->n)
    return perr(p, RTF_EPARSE, "\"normal N\" has %zu values, P has %zu", pn->n, pp->n);
  if (pu && pu->n != 2 * *np)
    return perr(p, RTF_EPARSE, "\"point2 uv\" has %zu values, needs %zu", pu->n, 2 * *np);
  if (!pi && *np != per)
    return perr(p, RTF_EPARSE, "%s needs \"integer indices\" unless it has exactly %zu vertices",
                shape, per);
  size_t ni = pi ? pi->n : per;
  if (ni % per || ni == 0)
    return perr(p, RTF_EPARSE, "\"integer indices\" has %zu values, not a multiple of %zu", ni, per);
  *P = rtf_malloc_array(pp->n, sizeof **P);
  *N = pn ? rtf_malloc_array(pp->n, sizeof **N) : NULL;
  *uv = pu ? rtf_malloc_array(pu->n, sizeof **uv) : NULL;
  *idx = rtf_malloc_array(ni, sizeof **idx);
  if (!*P || (pn && !*N) || (pu && !*uv) || !*idx)
    return rtf_error_set(p->err, RTF_ENOMEM, "%s:%d: out of memory", p->file, p->line);
  double inv[16];
  if (mat_inverse(p->g.ctm, inv)) return perr(p, RTF_EINVAL, "the current transform is singular");
  for (size_t i = 0; i < *np; i++) {
    xform_point(p->g.ctm, pp->num + 3 * i, *P + 3 * i);
    if (pn) {
      xform_normal(inv, pn->num + 3 * i, *N + 3 * i);
      normalize3(*N + 3 * i);
    }
  }
  if (pu) memcpy(*uv, pu->num, pu->n * sizeof **uv);
  for (size_t i = 0; i < ni; i++) {
    double v = pi ? pi->num[i] : (double)i;
    if (v < 0 || v >= (double)*np)
      return perr(p, RTF_EPARSE, "index %g is outside the %zu vertices", v, *np);
    (*idx)[i] = (long)v;
  }
  *nidx = ni;
  return RTF_OK;
}

static int do_shape(parser *p, lexer *lx) {
  char name[64];
  int st = need_string(p, lx, name, sizeof name, "shape type");
  if (st || (st = read_params(p, lx))) return st;
  if (!p->in_world) return perr(p, RTF_EPARSE, "must come after WorldBegin");
  int mirrored = det3(p->g.ctm) < 0;
  if (!strcmp(name, "sphere")) {
    double r = 1, zmin, zmax, phimax = 360;
    int fzmin, fzmax;
    if ((st = get_float(p, "radius", &r)) || (st = get_nums(p, "float", "zmin", 1, &zmin, &fzmin)) ||
        (st = get_nums(p, "float", "zmax", 1, &zmax, &fzmax)) || (st = get_float(p, "phimax", &phimax)) ||
        (st = check_params_used(p)))
      return st;
    if (!(r > 0)) return perr(p, RTF_EINVAL, "radius %g must be positive", r);
    if ((fzmin && zmin > -r) || (fzmax && zmax < r) || phimax < 360)
      return perr(p, RTF_EUNSUPPORTED, "partial spheres (zmin, zmax, phimax) are outside the subset");
    /* pbrt-v4 keeps a quadric's normal the transformed object normal even
     * under a mirroring transform (it flips back what the mirror flips). */
    return add_quadric(p, RTF_PRIM_SPHERE, r, 0);
  }
  if (!strcmp(name, "disk")) {
    double r = 1, h = 0, ir = 0, phimax = 360;
    if ((st = get_float(p, "radius", &r)) || (st = get_float(p, "height", &h)) ||
        (st = get_float(p, "innerradius", &ir)) || (st = get_float(p, "phimax", &phimax)) ||
        (st = check_params_used(p)))
      return st;
    if (!(r > 0)) return perr(p, RTF_EINVAL, "radius %g must be positive", r);
    if (ir != 0 || phimax < 360)
      return perr(p, RTF_EUNSUPPORTED, "partial disks (innerradius, phimax) are outside the subset");
    return add_quadric(p, RTF_PRIM_DISK, r, h);
  }
  int tri = !strcmp(name, "trianglemesh"), bil = !strcmp(name, "bilinearmesh");
  if (!tri && !bil)
    return perr(p, RTF_EUNSUPPORTED, "shape \"%s\" is outside the subset (sphere, disk, "
                "trianglemesh, bilinearmesh)", name);
  double *P = NULL, *N = NULL, *uv = NULL;
  long *idx = NULL;
  size_t np = 0, ni = 0;
  st = mesh_arrays(p, tri ? 3 : 4, name, &P, &np, &N, &uv, &idx, &ni);
  if (!st) st = check_params_used(p);
  size_t per = tri ? 3 : 4;
  for (size_t f = 0; !st && f < ni / per; f++) {
    const long *v = idx + per * f;
    /* pbrt's default uv: (0,0) (1,0) (1,1) for a triangle; (0,0) (1,0) (0,1)
     * (1,1) for the p00 p10 p01 p11 corners of a bilinear patch. */
    static const double tri_uv[3][2] = {{0, 0}, {1, 0}, {1, 1}};
    static const double bil_uv[4][2] = {{0, 0}, {1, 0}, {0, 1}, {1, 1}};
    double cp[4][3], cn[4][3], cuv[4][2];
    for (size_t k = 0; k < per; k++) {
      memcpy(cp[k], P + 3 * v[k], sizeof cp[k]);
      if (N) memcpy(cn[k], N + 3 * v[k], sizeof cn[k]);
      if (uv)
        memcpy(cuv[k], uv + 2 * v[k], sizeof cuv[k]);
      else
        memcpy(cuv[k], tri ? tri_uv[k] : bil_uv[k], sizeof cuv[k]);
    }
    if (tri) {
      st = add_triangle(p, (const double(*)[3])cp, (const double(*)[3])cn, N != NULL,
                        (const double(*)[2])cuv, mirrored);
      continue;
    }
    /* A bilinear patch is drawn as triangles (p00 p10 p11) and (p00 p11 p01),
     * exact only when it is planar: other patches are refused. Its normal,
     * as pbrt-v4's, is along dp/du x dp/dv = (p10 - p00) x (p01 - p00). */
    double du[3], dv[3], dw[3], n[3];
    for (int i = 0; i < 3; i++)
      du[i] = cp[1][i] - cp[0][i], dv[i] = cp[2][i] - cp[0][i], dw[i] = cp[3][i] - cp[0][i];
    cross3(du, dv, n);
    double nl = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    double wl = sqrt(dw[0] * dw[0] + dw[1] * dw[1] + dw[2] * dw[2]);
    if (nl > 0 && fabs(n[0] * dw[0] + n[1] * dw[1] + n[2] * dw[2]) > 1e-6 * nl * wl)
      st = perr(p, RTF_EUNSUPPORTED, "patch %zu is not planar: curved bilinear patches are "
                "outside the subset", f);
    int order[2][3] = {{0, 1, 3}, {0, 3, 2}};
    for (int h = 0; !st && h < 2; h++) {
      double tp[3][3], tn[3][3], tuv[3][2];
      for (int k = 0; k < 3; k++) {
        memcpy(tp[k], cp[order[h][k]], sizeof tp[k]);
        memcpy(tn[k], cn[order[h][k]], sizeof tn[k]);
        memcpy(tuv[k], cuv[order[h][k]], sizeof tuv[k]);
      }
      /* (p00, p10, p11) winds like (p10 - p00) x (p01 - p00) only if p11 lies
       * on p01's side; orient each triangle's normal to the patch normal. */
      size_t before = p->s->ntris;
      st = add_triangle(p, (const double(*)[3])tp, (const double(*)[3])tn, N != NULL,
                        (const double(*)[2])tuv, mirrored);
      if (!st && p->s->ntris > before && !N) {
        rtf_scene_triangle *t = &p->s->tris[p->s->ntris - 1];
        double sgn = (t->ng[0] * n[0] + t->ng[1] * n[1] + t->ng[2] * n[2]) < 0 ? -1 : 1;
        if (mirrored) sgn = -sgn;
        for (int i = 0; i < 3; i++) t->ng[i] *= sgn;
      }
    }
  }
  rtf_free(P);
  rtf_free(N);
  rtf_free(uv);
  rtf_free(idx);
  return st;
}

static int parse_text(parser *p, const char *text, size_t len, const char *file);

static int do_include(parser *p, lexer *lx) {
  char name[1024];
  int st = need_string(p, lx, name, sizeof name, "file name");
  if (st) return st;
  if (p->depth_include >= MAX_INCLUDE_DEPTH)
    return perr(p, RTF_EPARSE, "more than %d nested includes", MAX_INCLUDE_DEPTH);
  char *path = join_path(p->basedir, name);
  if (!path) return rtf_error_set(p->err, RTF_ENOMEM, "out of memory");
  char *text;
  size_t n;
  rtf_error sub;
  st = rtf_read_file(path, &text, &n, &sub);
  if (st) {
    st = perr(p, st, "%s", sub.msg);
    rtf_free(path);
    return st;
  }
  p->depth_include++;
  st = parse_text(p, text, n, path);
  p->depth_include--;
  rtf_free(text);
  rtf_free(path);
  return st;
}

static int parse_text(parser *p, const char *text, size_t len, const char *file) {
  lexer lx = {file, text, len, 0, 1, {0}, 0};
  for (;;) {
    token t;
    p->directive[0] = '\0';
    int st = lex_next(p, &lx, &t);
    if (st) return st;
    if (t.kind == T_EOF) return RTF_OK;
    p->file = file;
    p->line = t.line;
    if (t.kind != T_WORD) {
      char b[41];
      tok_copy(&t, b, sizeof b);
      return perr(p, RTF_EPARSE, "expected a directive, found '%s'", b);
    }
    tok_copy(&t, p->directive, sizeof p->directive);
    const char *d = p->directive;
    double v[4], m[16];
    if (!strcmp(d, "LookAt")) st = do_lookat(p, &lx);
    else if (!strcmp(d, "Translate") || !strcmp(d, "Scale")) {
      if (!(st = need_nums(p, &lx, v, 3))) {
        mat_identity(m);
        if (d[0] == 'T')
          m[3] = v[0], m[7] = v[1], m[11] = v[2];
        else
          m[0] = v[0], m[5] = v[1], m[10] = v[2];
        apply(p, m);
      }
    } else if (!strcmp(d, "Rotate")) st = do_rotate(p, &lx);
    else if (!strcmp(d, "Transform")) st = do_transform(p, &lx, 0);
    else if (!strcmp(d, "ConcatTransform")) st = do_transform(p, &lx, 1);
    else if (!strcmp(d, "Identity")) mat_identity(p->g.ctm);
    else if (!strcmp(d, "AttributeBegin")) {
      if (p->depth >= MAX_ATTRIBUTE_DEPTH)
        st = perr(p, RTF_EPARSE, "more than %d nested attribute blocks", MAX_ATTRIBUTE_DEPTH);
      else if (!(st = grow(p, (void **)&p->stack, &p->cap_stack, p->depth + 1, sizeof *p->stack)))
        p->stack[p->depth++] = p->g;
    } else if (!strcmp(d, "AttributeEnd")) {
      if (p->depth == 0)
        st = perr(p, RTF_EPARSE, "without a matching AttributeBegin");
      else
        p->g = p->stack[--p->depth];
    } else if (!strcmp(d, "WorldBegin")) {
      if (p->in_world) st = perr(p, RTF_EPARSE, "appears twice");
      p->in_world = 1;
      mat_identity(p->g.ctm);
    } else if (!strcmp(d, "Include")) st = do_include(p, &lx);
    else if (!strcmp(d, "Camera")) st = do_camera(p, &lx);
    else if (!strcmp(d, "Film")) st = do_film(p, &lx);
    else if (!strcmp(d, "Sampler")) st = do_sampler(p, &lx);
    else if (!strcmp(d, "Integrator")) st = do_integrator(p, &lx);
    else if (!strcmp(d, "Texture")) st = do_texture(p, &lx);
    else if (!strcmp(d, "Material")) st = do_material(p, &lx);
    else if (!strcmp(d, "LightSource")) st = do_light(p, &lx);
    else if (!strcmp(d, "AreaLightSource")) st = do_area_light(p, &lx);
    else if (!strcmp(d, "Shape")) st = do_shape(p, &lx);
    else
      st = perr(p, RTF_EUNSUPPORTED, "directive is outside the supported subset");
    if (st) return st;
  }
}

void rtf_scene_free(rtf_scene *s) {
  if (!s) return;
  rtf_free(s->camera.lensfile);
  rtf_free(s->film.filename);
  rtf_free(s->path);
  rtf_free(s->tris);
  rtf_free(s->quads);
  rtf_free(s->prims);
  rtf_free(s->mats);
  rtf_free(s->texs);
  rtf_free(s->emitters);
  rtf_free(s->distant);
  rtf_free(s->emissive);
  rtf_free(s->emissive_cdf);
  rtf_bvh_free(s->bvh);
  rtf_free(s);
}

static double prim_area(const rtf_scene *s, const rtf_scene_prim *pr) {
  if (pr->kind == RTF_PRIM_TRIANGLE) return s->tris[pr->index].area;
  const rtf_scene_quadric *q = &s->quads[pr->index];
  double a = pr->kind == RTF_PRIM_SPHERE ? 4 * M_PI * q->radius * q->radius : M_PI * q->radius * q->radius;
  return a * q->area_scale;
}

/* Emissive primitives with a CDF proportional to area times mean radiance:
 * light sampling picks bright, large emitters more often. */
static int build_lights(rtf_scene *s, rtf_error *err) {
  size_t n = 0;
  for (size_t i = 0; i < s->nprims; i++) n += s->prims[i].emitter >= 0;
  if (!n) return RTF_OK;
  s->emissive = rtf_malloc_array(n, sizeof *s->emissive);
  s->emissive_cdf = rtf_malloc_array(n, sizeof *s->emissive_cdf);
  if (!s->emissive || !s->emissive_cdf) return rtf_error_set(err, RTF_ENOMEM, "out of memory");
  double total = 0;
  for (size_t i = 0, k = 0; i < s->nprims; i++) {
    const rtf_scene_prim *pr = &s->prims[i];
    if (pr->emitter < 0) continue;
    const float *L = s->emitters[pr->emitter].L;
    total += prim_area(s, pr) * (L[0] + L[1] + L[2]) / 3;
    s->emissive[k] = i;
    s->emissive_cdf[k++] = total;
  }
  if (!(total > 0)) {
    s->nemissive = 0;
    return RTF_OK;
  }
  for (size_t k = 0; k < n; k++) s->emissive_cdf[k] /= total;
  s->emissive_cdf[n - 1] = 1;
  s->nemissive = n;
  return RTF_OK;
}

int rtf_scene_parse(const char *text, size_t len, const char *source, rtf_scene **scene,
                    rtf_error *err) {
  *scene = NULL;
  if (!source) source = "<memory>";
  /* Only ASCII / UTF-8 text: UTF-16 and binary data are refused up front,
   * before their bytes could turn up quoted in a message about a directive. */
  const unsigned char *u = (const unsigned char *)text;
  if (len >= 2 && ((u[0] == 0xFF && u[1] == 0xFE) || (u[0] == 0xFE && u[1] == 0xFF)))
    return rtf_error_set(err, RTF_EPARSE, "%s: UTF-16 text is not supported; save it as UTF-8", source);
  for (size_t i = 0, line = 1; i < len; i++) {
    if (u[i] == '\n') line++;
    if (u[i] == 0)
      return rtf_error_set(err, RTF_EPARSE, "%s:%zu: NUL byte: not a text file (UTF-16 or binary?)",
                           source, line);
  }
  rtf_scene *s = rtf_calloc(1, sizeof *s);
  if (!s) return rtf_error_set(err, RTF_ENOMEM, "%s: out of memory", source);
  s->camera.kind = RTF_SCENE_CAMERA_PERSPECTIVE;
  s->camera.fov_deg = 90;
  mat_identity(s->camera.world_from_camera);
  s->film.xres = 1280;
  s->film.yres = 720;
  s->film.diagonal_mm = 35;
  s->film.x1 = 1280;
  s->film.y1 = 720;
  s->spp = 16;
  s->maxdepth = 5;
  parser p;
  memset(&p, 0, sizeof p);
  p.s = s;
  p.err = err;
  p.file = source;
  p.line = 1;
  mat_identity(p.g.ctm);
  p.g.emitter = -1;
  int st = RTF_OK;
  s->path = dupstr(source, strlen(source));
  p.basedir = dirname_of(source);
  if (!s->path || !p.basedir) st = rtf_error_set(err, RTF_ENOMEM, "out of memory");
  /* The default material, pbrt-v4's: diffuse with reflectance 0.5. */
  if (!st && !(st = grow(&p, (void **)&s->mats, &p.cap_mats, 1, sizeof *s->mats))) {
    s->mats[0] = (rtf_scene_material){{0.5f, 0.5f, 0.5f}, -1};
    s->nmats = 1;
  }
  if (!st) st = parse_text(&p, text, len, source);
  if (!st && p.depth) {
    p.directive[0] = '\0';
    st = perr(&p, RTF_EPARSE, "end of file inside an AttributeBegin block");
  }
  if (!st && !p.in_world) {
    p.directive[0] = '\0';
    st = perr(&p, RTF_EPARSE, "no WorldBegin");
  }
  params_clear(&p);
  rtf_free(p.params);
  rtf_free(p.stack);
  for (size_t i = 0; i < p.ntex; i++) rtf_free(p.tex[i].name);
  rtf_free(p.tex);
  rtf_free(p.basedir);
  if (!st) st = build_lights(s, err);
  if (!st) st = rtf_bvh_build(s, &s->bvh, err);
  if (st) {
    rtf_scene_free(s);
    return st;
  }
  *scene = s;
  return RTF_OK;
}

int rtf_scene_load(const char *path, rtf_scene **scene, rtf_error *err) {
  *scene = NULL;
  char *text;
  size_t len;
  int st = rtf_read_file(path, &text, &len, err);
  if (st) return st;
  st = rtf_scene_parse(text, len, path, scene, err);
  rtf_free(text);
  return st;
}

void rtf_scene_reflectance(const rtf_scene *s, int material, const double uv[2], float rgb[3]) {
  const rtf_scene_material *m = &s->mats[material];
  if (m->texture < 0) {
    memcpy(rgb, m->reflectance, 3 * sizeof *rgb);
    return;
  }
  /* Texture references only point to earlier textures, so this terminates. */
  int ti = m->texture;
  for (;;) {
    const rtf_scene_texture *t = &s->texs[ti];
    if (t->kind == 0) {
      memcpy(rgb, t->value, 3 * sizeof *rgb);
      return;
    }
    double u = t->uscale * uv[0] + t->udelta, v = t->vscale * uv[1] + t->vdelta;
    int which = ((long long)floor(u) + (long long)floor(v)) & 1;
    if (t->ref[which] < 0) {
      memcpy(rgb, t->tex[which], 3 * sizeof *rgb);
      return;
    }
    ti = t->ref[which];
  }
}
