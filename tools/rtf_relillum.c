/* rtf_relillum.c: `rtf relillum`: relative illumination of a lens or a model. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "cli_out.h"
#include "cli_warn.h"
#include "rtf.h"

static const char *usage =
    "usage: rtf relillum (--lens LENS | --model MODEL.json) [--film-distance MM]\n"
    "                    [--points N] [--max-height MM] [--ri-grid N]\n"
    "                    [--reference CSV] [--wavelength NM] [--compile] -o ri.csv\n\n"
    "Relative illumination against image height for a uniformly radiant Lambertian\n"
    "scene: the projected solid angle of the directions that pass, seen from each\n"
    "film point (E = integral of cos^4 / D^2 over a plane parallel to the film), on a\n"
    "deterministic grid, normalised to the curve's maximum (as Zemax does). A model is\n"
    "judged through its own ray-pass function and polynomials only.\n\n"
    "  --film-distance MM  film to the sensor-side vertex (default: focus for an object\n"
    "                      at infinity: from the prescription for a lens, from the\n"
    "                      model's own linear terms for a model)\n"
    "  --points N          image heights, evenly from 0 to --max-height (default 101)\n"
    "  --max-height MM     largest image height (default: just beyond the last height\n"
    "                      where any ray passes, found by a coarse scan)\n"
    "  --ri-grid N         grid points across the sampling disc (default %zu; --grid N:\n"
    "                      the old spelling)\n"
    "  --reference CSV     'image_height_mm,relative_illumination' rows (e.g. Zemax's):\n"
    "                      print the RMSE against it at its heights to stderr\n"
    CLI_COMPILE_HELP
    "CSV columns: image_height_mm,relative_illumination\n";

static int read_ref(const char *path, double **h, double **v, size_t *n, rtf_error *err) {
  FILE *fp = fopen(path, "r");
  if (!fp) return rtf_error_set(err, RTF_EIO, "%s: cannot open", path);
  size_t cap = 64;
  *n = 0;
  *h = malloc(cap * sizeof **h);
  *v = malloc(cap * sizeof **v);
  char line[256];
  int ln = 0, st = RTF_OK;
  while (fgets(line, sizeof line, fp)) {
    ln++;
    if (line[0] == '#' || line[strspn(line, " \t\r\n")] == '\0') continue;
    char *e1, *e2;
    double a = strtod(line, &e1);
    if (e1 == line || *e1 != ',') {
      if (*n == 0) continue; /* a header row */
      st = rtf_error_set(err, RTF_EPARSE, "%s:%d: expected 'height,value'", path, ln);
      break;
    }
    double b = strtod(e1 + 1, &e2);
    if (e2 == e1 + 1 || !isfinite(a) || !isfinite(b)) {
      st = rtf_error_set(err, RTF_EPARSE, "%s:%d: expected two finite numbers", path, ln);
      break;
    }
    if (*n == cap) {
      cap *= 2;
      *h = realloc(*h, cap * sizeof **h);
      *v = realloc(*v, cap * sizeof **v);
    }
    (*h)[*n] = a;
    (*v)[(*n)++] = b;
  }
  fclose(fp);
  if (!st && *n == 0) st = rtf_error_set(err, RTF_EPARSE, "%s: no data rows", path);
  return st;
}

int rtf_cmd_relillum(int argc, char **argv) {
  const char *cmd = "relillum", *lensname = NULL, *modelpath = NULL, *out = "-", *ref = NULL, *v;
  double film = NAN, hmax = NAN, wl = NAN;
  rtf_relillum_options defaults;
  rtf_relillum_options_default(&defaults);
  unsigned long npts = 101, grid = defaults.grid;
  int bad = 0, compile = 0;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
#define VAL(flag) ((v = cli_value(cmd, argc, argv, &i, flag, &bad)) != NULL)
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      printf(usage, defaults.grid);
      return RTF_EXIT_OK;
    } else if (cli_is(a, "--lens")) {
      if (!VAL("--lens")) return 2;
      lensname = v;
    } else if (cli_is(a, "--model")) {
      if (!VAL("--model")) return 2;
      modelpath = v;
    } else if (cli_is(a, "--film-distance")) {
      if (!VAL("--film-distance") || cli_double(cmd, "--film-distance", v, 1e-9, 1e9, &film)) return 2;
    } else if (cli_is(a, "--max-height")) {
      if (!VAL("--max-height") || cli_double(cmd, "--max-height", v, 1e-9, 1e9, &hmax)) return 2;
    } else if (cli_is(a, "--points")) {
      if (!VAL("--points") || cli_ulong(cmd, "--points", v, 2, 100000, &npts)) return 2;
    } else if (cli_is(a, "--ri-grid") || cli_is(a, "--grid")) {
      const char *f = cli_is(a, "--grid") ? "--grid" : "--ri-grid";
      if (f[2] == 'g') cli_alias_note(cmd, "--grid", "--ri-grid");
      if (!VAL(f) || cli_ulong(cmd, f, v, 8, 8192, &grid)) return 2;
    } else if (cli_is(a, "--wavelength")) {
      if (!VAL("--wavelength") || cli_double(cmd, "--wavelength", v, 100, 10000, &wl)) return 2;
    } else if (cli_is(a, "--reference")) {
      if (!VAL("--reference")) return 2;
      ref = v;
    } else if (!strcmp(a, "--compile")) {
      compile = 1;
    } else if (!strcmp(a, "-o")) {
      if (!VAL("-o")) return 2;
      out = v;
    } else {
      return cli_usage_error(cmd, "unexpected argument '%s' (see 'rtf relillum --help')", a);
    }
#undef VAL
    if (bad) return 2;
  }
  if (!lensname == !modelpath) return cli_usage_error(cmd, "give exactly one of --lens and --model");
  if (cli_output_ok(cmd, "-o", out)) return RTF_EXIT_FAIL;
  rtf_error err;
  rtf_lens *L = NULL;
  rtf_tracer *tr = NULL;
  rtf_model *M = NULL;
  rtf_model_mapper_ctx mc;
  rtf_mapper m;
  int rc = RTF_EXIT_OK;
  double h0;
  if (lensname) {
    if (isnan(wl)) wl = RTF_LENS_REF_WAVELENGTH_NM;
    if (rtf_lens_load(lensname, &L, &err) || rtf_tracer_new(L, wl, NULL, &tr, &err) ||
        (isnan(film) && rtf_lens_focus(L, wl, INFINITY, &film, &err))) {
      rc = cli_fail(cmd, &err);
      goto done;
    }
    cli_lens_warnings(cmd, L);
    rtf_tracer_mapper(tr, &m);
    h0 = 3 * L->surf[L->nsurf - 1].semi_aperture;
  } else {
    if (cli_model_load(cmd, modelpath, cli_compile_wanted(compile), &M, &err)) {
      rc = cli_fail(cmd, &err);
      goto done;
    }
    cli_model_warnings(cmd, M);
    mc.model = M;
    mc.wl = isnan(wl) ? 0 : rtf_model_wavelength_index(M, wl);
    if (isnan(film) && rtf_model_focus(M, mc.wl, INFINITY, &film, &err)) {
      rc = cli_fail(cmd, &err);
      goto done;
    }
    rtf_model_mapper(&mc, &m);
    h0 = 3 * (isnan(M->domain.max_height) ? 50 : M->domain.max_height);
  }
  rtf_relillum_options o;
  rtf_relillum_options_default(&o);
  o.grid = grid;
  double *h = malloc(npts * sizeof *h), *ri = malloc(npts * sizeof *ri);
  if (isnan(hmax)) {
    /* Coarse scan for the edge of the image circle. The first guess can fall
     * inside it (a Tessar still passes half its light at 3 x its rear
     * semi-aperture): while the last scanned height passes any, scan twice as
     * far, or a reference beyond the curve would be compared with zero. */
    enum { NC = 48, WIDEN = 6 };
    double ch[NC], cr[NC];
    rtf_relillum_options oc = o;
    oc.grid = 64;
    oc.normalise = 0;
    int last = 0;
    for (int w = 0; w <= WIDEN; w++, h0 *= 2) {
      for (int k = 0; k < NC; k++) ch[k] = h0 * k / (NC - 1);
      if (rtf_relillum_mapper(&m, film, NC, ch, &oc, cr, &err)) {
        rc = cli_fail(cmd, &err);
        goto done2;
      }
      last = 0;
      for (int k = 0; k < NC; k++)
        if (cr[k] > 0) last = k;
      if (last < NC - 1) break;
    }
    hmax = ch[last < NC - 1 ? last + 1 : last];
  }
  for (size_t k = 0; k < npts; k++) h[k] = hmax * (double)k / (double)(npts - 1);
  fprintf(stderr, "rtf relillum: film %.6g mm, heights 0..%.6g mm, %lu points\n", film, hmax, npts);
  if (rtf_relillum_mapper(&m, film, npts, h, &o, ri, &err)) {
    rc = cli_fail(cmd, &err);
    goto done2;
  }
  rtf_outfile of;
  if (rtf_outfile_open(&of, out, &err)) {
    rc = cli_fail(cmd, &err);
    goto done2;
  }
  cli_csv_header(of.fp, argc, argv);
  fprintf(of.fp, "# film_distance_mm: %.17g\nimage_height_mm,relative_illumination\n", film);
  for (size_t k = 0; k < npts; k++) fprintf(of.fp, "%.9g,%.9g\n", h[k], ri[k]);
  if (rtf_outfile_commit(&of, &err)) rc = cli_fail(cmd, &err);
  if (ref && rc == RTF_EXIT_OK) {
    double *rh = NULL, *rv = NULL;
    size_t nr = 0;
    if (read_ref(ref, &rh, &rv, &nr, &err)) rc = cli_fail(cmd, &err);
    else
      fprintf(stderr, "rtf relillum: RMSE against %s: %.4f (%zu heights)\n", ref,
              rtf_relillum_rmse(npts, h, ri, nr, rh, rv), nr);
    free(rh);
    free(rv);
  }
done2:
  free(h);
  free(ri);
done:
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  rtf_model_free(M);
  return rc;
}
