/* cli.c: shared command-line helpers; every number is parsed with strtod or
 * strtol and checked whole. */
#include <jansson.h>
#include "cli.h"
#include "model.h"
#include "recipe.h"
#include "registry.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "config.h"

int cli_usage_error(const char *cmd, const char *fmt, ...) {
  va_list ap;
  fprintf(stderr, "rtf %s: ", cmd);
  va_start(ap, fmt);
  vfprintf(stderr, fmt, ap);
  va_end(ap);
  fputc('\n', stderr);
  return RTF_EXIT_USAGE;
}

int cli_fail(const char *cmd, const rtf_error *err) {
  const char *msg = err && err->msg[0] ? err->msg : "failed";
  /* Library messages often open with the module's name, which is the
   * command's: "rtf choose: choose: ..." says it twice. */
  size_t n = strlen(cmd);
  if (!strncmp(msg, cmd, n) && msg[n] == ':' && msg[n + 1] == ' ') msg += n + 2;
  fprintf(stderr, "rtf %s: %s\n", cmd, msg);
  return RTF_EXIT_FAIL;
}

int cli_double(const char *cmd, const char *opt, const char *s, double lo, double hi, double *v) {
  char *end;
  errno = 0;
  double x = strtod(s, &end);
  if (end == s || *end != '\0' || errno == ERANGE || !isfinite(x)) {
    cli_usage_error(cmd, "%s: '%s' is not a finite number", opt, s);
    return -1;
  }
  if (x < lo || x > hi) {
    cli_usage_error(cmd, "%s: %g is outside [%g, %g]", opt, x, lo, hi);
    return -1;
  }
  *v = x;
  return 0;
}

int cli_ulong(const char *cmd, const char *opt, const char *s, unsigned long lo,
              unsigned long hi, unsigned long *v) {
  char *end;
  errno = 0;
  if (*s == '-' || *s == '+') {
    cli_usage_error(cmd, "%s: '%s' is not a whole number >= %lu", opt, s, lo);
    return -1;
  }
  unsigned long x = strtoul(s, &end, 10);
  if (end == s || *end != '\0' || errno == ERANGE) {
    cli_usage_error(cmd, "%s: '%s' is not a whole number", opt, s);
    return -1;
  }
  if (x < lo || x > hi) {
    cli_usage_error(cmd, "%s: %lu is outside [%lu, %lu]", opt, x, lo, hi);
    return -1;
  }
  *v = x;
  return 0;
}

int cli_doubles(const char *cmd, const char *opt, const char *s, double *v, size_t max,
                size_t *n) {
  *n = 0;
  const char *p = s;
  for (;;) {
    const char *c = strchr(p, ',');
    size_t len = c ? (size_t)(c - p) : strlen(p);
    char buf[64];
    if (len == 0 || len >= sizeof buf) {
      cli_usage_error(cmd, "%s: '%s' is not a comma-separated list of numbers", opt, s);
      return -1;
    }
    if (*n >= max) {
      cli_usage_error(cmd, "%s: at most %zu values", opt, max);
      return -1;
    }
    memcpy(buf, p, len);
    buf[len] = '\0';
    if (cli_double(cmd, opt, buf, -HUGE_VAL, HUGE_VAL, &v[*n]) != 0) return -1;
    (*n)++;
    if (!c) break;
    p = c + 1;
  }
  return 0;
}

static int parse_long(const char *s, const char **end, long *v) {
  char *e;
  errno = 0;
  long x = strtol(s, &e, 10);
  if (e == s || errno == ERANGE) return -1;
  *end = e;
  *v = x;
  return 0;
}

int cli_range(const char *cmd, const char *opt, const char *s, long lo, long hi, long **v,
              size_t *n) {
  const size_t cap_max = 100000;
  size_t cap = 16;
  long *out = malloc(cap * sizeof *out);
  if (!out) return cli_usage_error(cmd, "out of memory"), -1;
  *n = 0;
  const char *p = s;
  while (*p) {
    long a, b, step = 1;
    const char *e;
    if (parse_long(p, &e, &a) != 0) goto bad;
    b = a;
    if (*e == '-') {
      if (parse_long(e + 1, &e, &b) != 0) goto bad;
      if (*e == ':' && (parse_long(e + 1, &e, &step) != 0 || step <= 0)) goto bad;
    }
    if (*e != ',' && *e != '\0') goto bad;
    if (a > b || a < lo || b > hi) {
      cli_usage_error(cmd, "%s: '%s': values must lie in [%ld, %ld], increasing", opt, s, lo, hi);
      free(out);
      return -1;
    }
    for (long x = a; x <= b; x += step) {
      if (*n >= cap_max) {
        cli_usage_error(cmd, "%s: more than %zu values", opt, cap_max);
        free(out);
        return -1;
      }
      if (*n == cap) {
        long *nb = realloc(out, 2 * cap * sizeof *out);
        if (!nb) { free(out); return cli_usage_error(cmd, "out of memory"), -1; }
        out = nb;
        cap *= 2;
      }
      out[(*n)++] = x;
    }
    p = *e ? e + 1 : e;
    if (*e == ',' && !*p) goto bad;
  }
  if (*n == 0) goto bad;
  *v = out;
  return 0;
bad:
  cli_usage_error(cmd, "%s: '%s' is not a range (4-16, 5-200:5, 1,2,3)", opt, s);
  free(out);
  return -1;
}

int cli_is(const char *arg, const char *name) {
  size_t n = strlen(name);
  return strncmp(arg, name, n) == 0 && (arg[n] == '\0' || arg[n] == '=');
}

const char *cli_value(const char *cmd, int argc, char **argv, int *i, const char *name,
                      int *bad) {
  const char *a = argv[*i];
  size_t n = strlen(name);
  if (a[n] == '=') return a + n + 1;
  if (*i + 1 >= argc) {
    cli_usage_error(cmd, "%s needs a value", name);
    *bad = 1;
    return NULL;
  }
  return argv[++*i];
}

void cli_csv_header(FILE *fp, int argc, char **argv) {
  fprintf(fp, "# raytransfer %s\n# command: rtf", PACKAGE_VERSION);
  for (int i = 0; i < argc; i++) fprintf(fp, " %s", argv[i]);
  fputc('\n', fp);
}

int cli_progress_wanted(int forced) { return forced || isatty(2); }

int cli_raypass_list(const char *cmd, const char *s, const rtf_raypass_method **v, size_t max,
                     size_t *n) {
  *n = 0;
  char buf[256];
  if (strlen(s) >= sizeof buf) return cli_usage_error(cmd, "--raypass: list too long");
  strcpy(buf, s);
  for (char *tok = strtok(buf, ","); tok; tok = strtok(NULL, ",")) {
    /* auto is a choice among the functions, not one of the registry's */
    const rtf_raypass_method *m = !strcmp(tok, "auto") ? &rtf_raypass_auto : rtf_raypass_method_find(tok);
    if (!m) {
      char names[256];
      rtf_raypass_method_names(names, sizeof names, NULL);
      return cli_usage_error(cmd, "--raypass: '%s' is not %s", tok, names);
    }
    for (size_t i = 0; i < *n; i++)
      if (v[i] == m) return cli_usage_error(cmd, "--raypass: '%s' given twice", tok);
    if (*n == max) return cli_usage_error(cmd, "--raypass: at most %zu functions", max);
    v[(*n)++] = m;
  }
  if (!*n) return cli_usage_error(cmd, "--raypass: empty list");
  return 0;
}

void cli_print_raypass_auto(FILE *fp, const char *cmd, const rtf_model *m) {
  json_t *aj = json_object_get(json_object_get(m->extension, "fit"), "raypass_auto");
  json_t *cands = json_object_get(aj, "candidates");
  if (!json_is_array(cands)) return;
  fprintf(fp, "rtf %s: ray-pass auto chose %s; misclassified (held out):", cmd,
          json_string_value(json_object_get(aj, "chosen")));
  for (size_t q = 0; q < json_array_size(cands); q++) {
    json_t *c = json_array_get(cands, q), *v = json_object_get(c, "heldout_misclassified");
    if (json_is_number(v))
      fprintf(fp, " %s %.3g %%", json_string_value(json_object_get(c, "method")), 100 * json_number_value(v));
    else
      fprintf(fp, " %s (not fitted)", json_string_value(json_object_get(c, "method")));
  }
  fputc('\n', fp);
}

int cli_selector_list(const char *cmd, const char *s, const rtf_select_method **v, size_t max,
                      size_t *n) {
  *n = 0;
  char buf[256];
  if (strlen(s) >= sizeof buf) return cli_usage_error(cmd, "--sparse: '%s' is too long", s);
  strcpy(buf, s);
  for (char *tok = strtok(buf, ","); tok; tok = strtok(NULL, ",")) {
    const rtf_select_method *m = rtf_select_method_find(tok);
    if (!m) {
      char names[128];
      rtf_select_method_names(names, sizeof names, NULL);
      return cli_usage_error(cmd, "--sparse: '%s' is not %s", tok, names);
    }
    for (size_t i = 0; i < *n; i++)
      if (v[i] == m) return cli_usage_error(cmd, "--sparse: '%s' given twice", tok);
    if (*n == max) return cli_usage_error(cmd, "--sparse: at most %zu selectors", max);
    v[(*n)++] = m;
  }
  if (!*n) return cli_usage_error(cmd, "--sparse: empty list");
  return 0;
}

void cli_alias_note(const char *cmd, const char *old, const char *now) {
  fprintf(stderr, "rtf %s: note: %s is an old spelling of %s\n", cmd, old, now);
}

/* Flags that set one recipe key; `fixed` is the value of a flag without one. */
static const struct {
  const char *flag, *key, *fixed;
} recipe_flags[] = {
    {"--dense", "dense", NULL},
    {"--sparse", "sparse", NULL},
    {"--max-degree", "max-degree", NULL},
    {"--terms", "terms", NULL},
    {"--tol-position", "tol-position", NULL},
    {"--tol-direction", "tol-direction", NULL},
    {"--prune", "prune", NULL},
    {"--joint", "joint", "on"},
    {"--holdout-every", "holdout-every", NULL},
    {"--no-parity", "parity", "off"},
    {"--basis", "basis", NULL},
    {"--raypass", "raypass", NULL},
    {"--raypass-distance", "raypass-distance", NULL},
    {"--output-surface", "output-surface", NULL},
};

static int recipe_set(const char *cmd, const char *flag, rtf_recipe *r, const char *key, const char *v) {
  rtf_error err;
  if (rtf_recipe_set(r, key, v, &err) == RTF_OK) return 1;
  /* The library names the key; the user typed the flag. */
  const char *msg = err.msg;
  size_t n = strlen(key);
  if (!strncmp(msg, key, n) && msg[n] == ':') msg += n + 1;
  cli_usage_error(cmd, "%s:%s", flag, msg);
  return -1;
}

int cli_recipe_flag(const char *cmd, int argc, char **argv, int *i, rtf_recipe *r,
                    const char *const *skip) {
  const char *a = argv[*i];
  for (size_t k = 0; skip && skip[k]; k++)
    if (cli_is(a, skip[k])) return 0;
  int bad = 0;
  for (size_t k = 0; k < sizeof recipe_flags / sizeof *recipe_flags; k++) {
    if (!cli_is(a, recipe_flags[k].flag)) continue;
    if (recipe_flags[k].fixed) {
      if (strcmp(a, recipe_flags[k].flag)) return 0; /* "--joint=x" is not this flag */
      return recipe_set(cmd, a, r, recipe_flags[k].key, recipe_flags[k].fixed);
    }
    const char *v = cli_value(cmd, argc, argv, i, recipe_flags[k].flag, &bad);
    if (!v) return -1;
    /* --output-surface auto: the plane in the recipe; the command chooses for
     * the lens before tracing (cli_surface_auto, cli_output_surface_resolve). */
    if (!strcmp(recipe_flags[k].key, "output-surface") && !strcmp(v, "auto")) v = "plane";
    return recipe_set(cmd, recipe_flags[k].flag, r, recipe_flags[k].key, v);
  }
  /* Old spellings. */
  if (cli_is(a, "--output-sphere")) {
    const char *v = cli_value(cmd, argc, argv, i, "--output-sphere", &bad);
    if (!v) return -1;
    char buf[128];
    if (strlen(v) > 100) return cli_usage_error(cmd, "--output-sphere: '%s' is too long", v), -1;
    snprintf(buf, sizeof buf, "sphere:%s", v);
    cli_alias_note(cmd, "--output-sphere R[,C]", "--output-surface sphere:R[,C]");
    return recipe_set(cmd, "--output-sphere", r, "output-surface", buf);
  }
  if (cli_is(a, "--tol")) {
    /* One tolerance in output units (mm for positions, direction cosines
     * for directions) is the two tolerances at 1000 times it. */
    const char *v = cli_value(cmd, argc, argv, i, "--tol", &bad);
    double e;
    if (!v || cli_double(cmd, "--tol", v, 0, 1e6, &e)) return -1;
    char buf[64];
    snprintf(buf, sizeof buf, "%.17g", 1e3 * e);
    cli_alias_note(cmd, "--tol E", "--tol-position 1000E --tol-direction 1000E (um, mrad)");
    if (recipe_set(cmd, "--tol", r, "tol-position", buf) < 0) return -1;
    return recipe_set(cmd, "--tol", r, "tol-direction", buf);
  }
  return 0;
}

int cli_parity_same_as_below(int degree, int parity, int with_z) {
  if (!parity || degree < 2) return 0;
  int same = 1;
  for (int k = 0; k < RTF_OUT_COUNT && same; k++) {
    if (!with_z && (k == RTF_OUT_Z || k == RTF_OUT_DZ)) continue;
    rtf_terms a = {0}, b = {0};
    if (rtf_terms_parity(degree, k, &a, NULL) || rtf_terms_parity(degree - 1, k, &b, NULL)) same = 0;
    else same = a.n == b.n;
    rtf_terms_free(&a);
    rtf_terms_free(&b);
  }
  return same;
}

void cli_trim_dir(char *p) {
  size_t n = strlen(p);
  while (n > 1 && p[n - 1] == '/') p[--n] = '\0';
}

/* ---- output surface (wide fields, outsurf.h) ---- */

int cli_surface_auto(int argc, char **argv) {
  int is_auto = 1;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    if (cli_is(a, "--output-sphere")) is_auto = 0;
    if (!cli_is(a, "--output-surface")) continue;
    const char *v = strchr(a, '=') ? strchr(a, '=') + 1 : i + 1 < argc ? argv[i + 1] : "";
    is_auto = !strcmp(v, "auto");
  }
  return is_auto;
}

int cli_output_surface_resolve(const char *cmd, const rtf_lens *lens, double wavelength_nm,
                               int is_auto, rtf_raydata_plan *plan) {
  if (!is_auto) return 0;
  rtf_outsurf_choice c;
  rtf_error err;
  if (rtf_outsurf_for_lens(lens, wavelength_nm, plan, &c, &err)) return cli_fail(cmd, &err);
  if (c.changed)
    fprintf(stderr, "rtf %s: output surface: %s, chosen automatically (--output-surface plane keeps "
            "the plane)\n", cmd, c.reason);
  return 0;
}

int cli_output_surface_resolve_base(const char *cmd, const rtf_lens *lens, double wavelength_nm,
                                    int is_auto, rtf_recipe *base, const rtf_raydata_plan *plan) {
  if (!is_auto) return 0;
  rtf_raydata_plan p = *plan;
  rtf_recipe_plan(base, &p);
  int rc = cli_output_surface_resolve(cmd, lens, wavelength_nm, 1, &p);
  if (!rc && p.output != base->output) base->output = p.output;
  return rc;
}

int cli_compile_wanted(int flag) {
  const char *e = getenv("RTF_COMPILE");
  return flag || (e && *e && strcmp(e, "0") != 0);
}

int cli_model_load(const char *cmd, const char *path, int compile, rtf_model **m,
                   rtf_error *err) {
  int st = rtf_model_load(path, m, err);
  if (st || !compile) return st;
  rtf_error ce = {0};
  size_t nc = 0;
  char dir[1024];
  if (rtf_model_compile(*m, NULL, &nc, &ce)) {
    /* the library's reason, without its own closing remark on the fallback */
    static const char stays[] = ": the built-in evaluator stays";
    size_t len = strlen(ce.msg), k = sizeof stays - 1;
    if (len >= k && !strcmp(ce.msg + len - k, stays)) ce.msg[len - k] = 0;
    fprintf(stderr, "rtf %s: --compile: %s; the built-in evaluator is used\n", cmd,
            ce.msg[0] ? ce.msg : "compiling failed");
  } else {
    if (rtf_model_cache_dir(NULL, dir, sizeof dir, NULL)) snprintf(dir, sizeof dir, "?");
    fprintf(stderr, "rtf %s: %s: polynomials compiled (%zu wavelength%s), cached in %s\n", cmd,
            path, nc, nc == 1 ? "" : "s", dir);
  }
  return RTF_OK;
}
