/* rtf_cond.c: `rtf cond`: how well conditioned the dense least-squares
 * problems of a ray data set are, degree by degree, for a choice of input
 * scaling, domain (mirrored or not) and basis. Thin over fit.h: every number
 * is what rtf_fit_dense reports, and a refusal is the library's own. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "build.h"
#include "cli.h"
#include "rtf.h"

static const char *usage =
    "usage: rtf cond RAYS [--degrees LIST] [--scale halfrange|raw] [--no-mirror]\n"
    "                [--basis monomial|legendre] [--no-parity]\n\n"
    "For each dense degree, fit the passing rays of a data set as `rtf fit --dense`\n"
    "does and print, as CSV on stdout, the condition estimates of the solved\n"
    "problems (1-norm, LAPACK dtrcon of the QR triangle): with the columns\n"
    "normalised, which is what the solver checks against its limit (1e14) and\n"
    "what bounds the accuracy of the coefficients, and without normalisation,\n"
    "the design in the units of the inputs (what normal equations would square).\n"
    "A fit the solver refuses is marked `refused` with the library's message;\n"
    "the condition columns then hold the estimate of the same solve without the\n"
    "limit.\n\n"
    "  --degrees LIST   dense degrees, e.g. 1-16 (default 1-16)\n"
    "  --scale KIND     halfrange (default): each input divided by its half-range;\n"
    "                   raw: the inputs as they are (mm and direction components)\n"
    "  --no-mirror      fit the rays as they are (heights y >= 0), not mirrored to\n"
    "                   the symmetric domain (y, dx, dy) -> (-y, -dx, -dy)\n"
    "  --basis B        monomial (default) or legendre (products of Legendre\n"
    "                   polynomials of the scaled inputs)\n"
    "  --no-parity      every monomial up to the degree, one problem for all\n"
    "                   outputs, not the symmetry-allowed sets of out x and out y\n"
    "  --progress       the degree being fitted on stderr (default: when stderr is\n"
    "                   a terminal); the CSV goes to stdout either way\n\n"
    "Columns: degree,problem,terms,rows,cond,cond_unscaled,train_rms_um,status,message\n"
    "(problem: x for out x and dx, y for out y and dy, all without parity;\n"
    "train_rms_um: training RMS of out x or out y).\n";

/* One problem: fit, and on a refusal by the condition limit the same solve
 * without the limit, for the estimate. */
static void one(FILE *fp, const rtf_samples *s, int degree, const char *name, int parity,
                int output, unsigned mask, const rtf_fit_options *fo) {
  rtf_terms t;
  rtf_error err;
  rtf_poly polys[RTF_OUT_COUNT];
  rtf_fit_report rep;
  memset(polys, 0, sizeof polys);
  int st = parity ? rtf_terms_parity(degree, output, &t, &err) : rtf_terms_full(degree, &t, &err);
  if (st) {
    fprintf(fp, "%d,%s,,,,,,error,%s\n", degree, name, err.msg);
    return;
  }
  st = rtf_fit_dense(s, &t, mask, fo, polys, &rep, &err);
  const char *status = "ok";
  char msg[sizeof err.msg] = "";
  if (st == RTF_ERANK) {
    status = "refused";
    snprintf(msg, sizeof msg, "%s", err.msg);
    rtf_fit_options un = *fo;
    un.rcond_min = 1e-300; /* what the estimate is, not whether it is accepted */
    st = rtf_fit_dense(s, &t, mask, &un, polys, &rep, &err);
    if (st) memset(&rep, 0, sizeof rep);
  } else if (st) {
    status = "error";
    snprintf(msg, sizeof msg, "%s", err.msg);
    memset(&rep, 0, sizeof rep);
  }
  for (char *c = msg; *c; c++)
    if (*c == ',' || *c == '\n') *c = ';'; /* one CSV field */
  int k = output == RTF_OUT_Y ? RTF_OUT_Y : RTF_OUT_X;
  if (rep.nterms[k])
    fprintf(fp, "%d,%s,%zu,%zu,%.4g,%.4g,%.6g,%s,%s\n", degree, name, t.n, s->n, rep.cond[k],
            rep.cond_unscaled[k], 1e3 * rep.rms[k], status, msg);
  else
    fprintf(fp, "%d,%s,%zu,%zu,,,,%s,%s\n", degree, name, t.n, s->n, status, msg);
  for (int j = 0; j < RTF_OUT_COUNT; j++) rtf_poly_free(&polys[j]);
  rtf_terms_free(&t);
}

int rtf_cmd_cond(int argc, char **argv) {
  const char *cmd = "cond", *path = NULL;
  long *deg = NULL;
  size_t ndeg = 0;
  int mirror = 1, parity = 1, raw = 0, basis = RTF_BASIS_MONOMIAL, bad = 0, progress = 0;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v;
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      fputs(usage, stdout);
      free(deg);
      return RTF_EXIT_OK;
    } else if (cli_is(a, "--degrees")) {
      free(deg);
      deg = NULL;
      if (!(v = cli_value(cmd, argc, argv, &i, "--degrees", &bad)) ||
          cli_range(cmd, "--degrees", v, 1, RTF_POLY_MAX_DEGREE, &deg, &ndeg))
        return RTF_EXIT_USAGE;
    } else if (cli_is(a, "--scale")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--scale", &bad))) goto usage;
      if (!strcmp(v, "raw")) raw = 1;
      else if (!strcmp(v, "halfrange")) raw = 0;
      else {
        cli_usage_error(cmd, "--scale: '%s' is not halfrange or raw", v);
        goto usage;
      }
    } else if (!strcmp(a, "--no-mirror")) {
      mirror = 0;
    } else if (!strcmp(a, "--no-parity")) {
      parity = 0;
    } else if (!strcmp(a, "--progress")) {
      progress = 1;
    } else if (cli_is(a, "--basis")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--basis", &bad))) goto usage;
      if (!strcmp(v, "monomial")) basis = RTF_BASIS_MONOMIAL;
      else if (!strcmp(v, "legendre")) basis = RTF_BASIS_LEGENDRE;
      else {
        cli_usage_error(cmd, "--basis: '%s' is not monomial or legendre", v);
        goto usage;
      }
    } else if (a[0] == '-' && a[1]) {
      cli_usage_error(cmd, "unknown option '%s' (see 'rtf cond --help')", a);
      goto usage;
    } else if (path) {
      cli_usage_error(cmd, "one data set only ('%s' and '%s')", path, a);
      goto usage;
    } else {
      path = a;
    }
  }
  if (!path) {
    cli_usage_error(cmd, "no ray data set given");
    goto usage;
  }
  if (raw && basis == RTF_BASIS_LEGENDRE) {
    /* Legendre polynomials are orthogonal on [-1, 1] only: of raw inputs they
     * would be a different, arbitrary basis. */
    cli_usage_error(cmd, "--basis legendre needs --scale halfrange");
    goto usage;
  }
  if (!deg && cli_range(cmd, "--degrees", "1-16", 1, RTF_POLY_MAX_DEGREE, &deg, &ndeg))
    return RTF_EXIT_USAGE;
  rtf_error err;
  rtf_raydata *rd;
  if (rtf_raydata_load(path, &rd, &err)) {
    free(deg);
    return cli_fail(cmd, &err);
  }
  rtf_samples s, m = {0};
  int st = rtf_build_samples(rd, 0, &s, NULL, &err);
  rtf_raydata_free(rd);
  if (!st && mirror) {
    st = rtf_samples_mirror(&s, &m, &err);
    rtf_samples_free(&s);
    s = m;
  }
  if (st) {
    free(deg);
    return cli_fail(cmd, &err);
  }
  rtf_fit_options fo = {.basis = basis};
  if (raw) fo.scale[0] = fo.scale[1] = fo.scale[2] = 1;
  cli_csv_header(stdout, argc, argv);
  printf("# scale %s, %s domain, basis %s, %s; condition limit %.3g\n", raw ? "raw" : "halfrange",
         mirror ? "mirrored" : "unmirrored", basis == RTF_BASIS_LEGENDRE ? "legendre" : "monomial",
         parity ? "parity-allowed terms" : "every term", 1 / RTF_LSQ_RCOND_MIN);
  printf("degree,problem,terms,rows,cond,cond_unscaled,train_rms_um,status,message\n");
  progress = cli_progress_wanted(progress);
  for (size_t i = 0; i < ndeg; i++) {
    int d = (int)deg[i];
    /* The high degrees take most of the time (terms grow as d^3, the work
     * as rows x terms^2): say which one runs, as the sweep counts its jobs. */
    if (progress) {
      fprintf(stderr, "\rrtf cond: degree %d (%zu of %zu)   ", d, i + 1, ndeg);
      fflush(stderr);
    }
    if (parity) {
      one(stdout, &s, d, "x", 1, RTF_OUT_X, RTF_OUTMASK(RTF_OUT_X) | RTF_OUTMASK(RTF_OUT_DX), &fo);
      one(stdout, &s, d, "y", 1, RTF_OUT_Y, RTF_OUTMASK(RTF_OUT_Y) | RTF_OUTMASK(RTF_OUT_DY), &fo);
    } else {
      one(stdout, &s, d, "all", 0, RTF_OUT_X, RTF_OUTMASK_PLANE, &fo);
    }
    fflush(stdout);
  }
  if (progress) fprintf(stderr, "\rrtf cond: %zu degrees done            \n", ndeg);
  rtf_samples_free(&s);
  free(deg);
  return RTF_EXIT_OK;
usage:
  free(deg);
  return RTF_EXIT_USAGE;
}
