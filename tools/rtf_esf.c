/* rtf_esf.c: `rtf esf`: the geometric edge-spread function of an exact lens
 * (or, through the model hook, of an RTF) by direct ray casting (lib/esf.h).
 * Everything below the source opening works on an rtf_mapper only. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "cli_out.h"
#include "cli_warn.h"
#include "rtf.h"
#include "render.h"

static const char *usage =
    "usage: rtf esf (--lens LENS | --model MODEL.json) --distances MM\n"
    "               [--film-distance MM] [--field-height MM] [--orientation x|y]\n"
    "               [--pixel-um P] [--half-width-mm W | --positions-from FILE]\n"
    "               [--rays-per-pixel N] [--seed N] [--wavelength NM] [--compile]\n"
    "               [-o esf.csv]\n\n"
    "Geometric edge-spread function of a step edge (no diffraction), by casting rays\n"
    "from film pixels through the lens to the object plane. CSV position_mm,esf with\n"
    "positions on the film relative to the image of the edge. As Zemax: the edge's\n"
    "bright side is at negative object x (y), imaged to positive film x (y).\n\n"
    "  --lens LENS          exact lens (path or short name, e.g. dgauss28deg)\n"
    "  --model MODEL.json   an RTF model\n"
    "  --distances MM       edge plane, from the scene-side vertex toward the scene\n"
    "                       (one distance; --object-distance MM: the old spelling)\n"
    "  --film-distance MM   film to the sensor-side vertex (default: focus on the edge:\n"
    "                       a lens by its paraxial optics, a model by its own rays)\n"
    "  --field-height MM    film height (y) of the edge's image (default 0)\n"
    "  --orientation x|y    profile direction on the film (default x)\n"
    "  --pixel-um P         pixel side in um (default: the position step, at most 1)\n"
    "  --half-width-mm W    positions -W..W (default: found from the blur, 201 points)\n"
    "  --positions-from F   positions from the first column of a CSV (e.g. a Zemax file)\n"
    "  --rays-per-pixel N   default %zu\n"
    "  --seed N             default 1\n"
    "  --wavelength NM      default 550\n"
    "  -o FILE              output (default stdout)\n" CLI_COMPILE_HELP;

/* Where the rays come from: a mapper plus the facts the ESF needs that only
 * the source knows (its thickness, to place the object plane; its focus). */
typedef struct esf_source {
  rtf_mapper m;
  double thickness_mm;   /* scene-side vertex to sensor-side vertex */
  double focus_film_mm;  /* film distance that focuses the object, NAN if unknown */
  rtf_lens *lens;
  rtf_tracer *tr;
  rtf_model *model;
  rtf_model_mapper_ctx mctx; /* the model mapper's context: lives as long as m */
} esf_source;

static int open_lens(const char *name, double wl, double object_mm, esf_source *s, rtf_error *err) {
  int st = rtf_lens_load(name, &s->lens, err);
  if (!st) cli_lens_warnings("esf", s->lens);
  if (!st) st = rtf_tracer_new(s->lens, wl, NULL, &s->tr, err);
  if (!st) st = rtf_lens_focus(s->lens, wl, object_mm, &s->focus_film_mm, err);
  if (st) return st;
  rtf_tracer_mapper(s->tr, &s->m);
  s->thickness_mm = s->lens->thickness;
  return RTF_OK;
}

/* An RTF model: its mapper at the wavelength nearest `wl`, its thickness
 * (the object plane is measured from its scene-side vertex) and its own focus,
 * found through the mapper alone (the black-box rule: no prescription). */
static int open_model(const char *path, int compile, double wl, double object_mm,
                      esf_source *s, rtf_error *err) {
  int st = cli_model_load("esf", path, compile, &s->model, err);
  if (st) return st;
  cli_model_warnings("esf", s->model);
  if (s->model->nwl == 0) return rtf_error_set(err, RTF_EINVAL, "%s: the model has no wavelengths", path);
  s->mctx.model = s->model;
  s->mctx.wl = rtf_model_wavelength_index(s->model, wl);
  rtf_model_mapper(&s->mctx, &s->m);
  s->thickness_mm = s->model->thickness;
  if (rtf_esf_focus(&s->m, s->model->thickness + object_mm, &s->focus_film_mm, NULL))
    s->focus_film_mm = NAN;
  return RTF_OK;
}

static void close_source(esf_source *s) {
  rtf_model_free(s->model);
  rtf_tracer_free(s->tr);
  rtf_lens_free(s->lens);
}

/* First column of a CSV, skipping '#' lines and a header. */
static int read_positions(const char *path, double **pos, size_t *n, rtf_error *err) {
  char *text;
  int st = rtf_read_file(path, &text, NULL, err);
  if (st) return st;
  size_t cap = 256, k = 0, line = 0;
  double *p = malloc(cap * sizeof *p);
  if (!p) {
    rtf_free(text);
    return rtf_error_set(err, RTF_ENOMEM, "out of memory");
  }
  for (char *s = text, *e; *s; s = e) {
    e = s + strcspn(s, "\n");
    if (*e) *e++ = '\0';
    line++;
    if (*s == '#' || strspn(s, " \t\r") == strlen(s)) continue;
    char *end;
    double v = strtod(s, &end);
    if (end == s || (*end && *end != ',' && *end != '\r' && *end != ' ')) {
      if (k == 0) continue; /* the header */
      free(p);
      rtf_free(text);
      return rtf_error_set(err, RTF_EPARSE, "%s:%zu: not a number in the first column", path, line);
    }
    if (k == cap) {
      double *q = realloc(p, 2 * cap * sizeof *p);
      if (!q) {
        free(p);
        rtf_free(text);
        return rtf_error_set(err, RTF_ENOMEM, "out of memory");
      }
      p = q, cap *= 2;
    }
    p[k++] = v;
  }
  rtf_free(text);
  if (!k) {
    free(p);
    return rtf_error_set(err, RTF_EPARSE, "%s: no positions", path);
  }
  *pos = p;
  *n = k;
  return RTF_OK;
}

int rtf_cmd_esf(int argc, char **argv) {
  const char *cmd = "esf";
  const char *lens = NULL, *model = NULL, *posfile = NULL, *outpath = "-";
  double object = NAN, film = NAN, field = 0, pixel_um = NAN, hw = NAN, wl = RTF_LENS_REF_WAVELENGTH_NM;
  rtf_esf_opts defaults;
  rtf_esf_opts_default(&defaults);
  unsigned long rays = defaults.rays_per_pixel, seed = 1;
  char orient = 'x';
  int bad = 0, compile = 0;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v = NULL;
#define VAL(name) (cli_is(a, name) && (v = cli_value(cmd, argc, argv, &i, name, &bad)) != NULL)
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      printf(usage, defaults.rays_per_pixel);
      return RTF_EXIT_OK;
    } else if (VAL("--lens")) lens = v;
    else if (VAL("--model")) model = v;
    else if (VAL("--distances") || VAL("--object-distance")) {
      if (cli_is(a, "--object-distance")) cli_alias_note(cmd, "--object-distance", "--distances");
      if (cli_double(cmd, a, v, 1e-6, 1e12, &object)) return RTF_EXIT_USAGE;
    } else if (VAL("--film-distance")) {
      if (cli_double(cmd, a, v, 1e-6, 1e9, &film)) return RTF_EXIT_USAGE;
    } else if (VAL("--field-height")) {
      if (cli_double(cmd, a, v, -1e6, 1e6, &field)) return RTF_EXIT_USAGE;
    } else if (VAL("--orientation")) {
      if (strcmp(v, "x") && strcmp(v, "y"))
        return cli_usage_error(cmd, "--orientation: '%s' must be x or y", v);
      orient = v[0];
    } else if (VAL("--pixel-um")) {
      if (cli_double(cmd, a, v, 1e-6, 1e6, &pixel_um)) return RTF_EXIT_USAGE;
    } else if (VAL("--half-width-mm")) {
      if (cli_double(cmd, a, v, 1e-9, 1e6, &hw)) return RTF_EXIT_USAGE;
    } else if (VAL("--positions-from")) posfile = v;
    else if (VAL("--rays-per-pixel")) {
      if (cli_ulong(cmd, a, v, 1, 100000000, &rays)) return RTF_EXIT_USAGE;
    } else if (VAL("--seed")) {
      if (cli_ulong(cmd, a, v, 0, (unsigned long)-1, &seed)) return RTF_EXIT_USAGE;
    } else if (VAL("--wavelength")) {
      if (cli_double(cmd, a, v, 100, 10000, &wl)) return RTF_EXIT_USAGE;
    } else if (VAL("-o")) outpath = v;
    else if (!strcmp(a, "--compile")) compile = 1;
    else if (bad) return RTF_EXIT_USAGE;
    else return cli_usage_error(cmd, "unknown argument '%s' (see 'rtf esf --help')", a);
#undef VAL
    if (bad) return RTF_EXIT_USAGE;
  }
  if (!lens == !model) return cli_usage_error(cmd, "give exactly one of --lens and --model");
  if (isnan(object)) return cli_usage_error(cmd, "--object-distance is required");
  if (posfile && !isnan(hw)) return cli_usage_error(cmd, "--half-width-mm and --positions-from exclude each other");

  rtf_error err;
  esf_source src;
  memset(&src, 0, sizeof src);
  src.focus_film_mm = NAN;
  if (cli_output_ok(cmd, "-o", outpath)) return RTF_EXIT_FAIL;
  int st = lens ? open_lens(lens, wl, object, &src, &err) : open_model(model, cli_compile_wanted(compile), wl, object, &src, &err);
  if (st) {
    close_source(&src);
    return cli_fail(cmd, &err);
  }
  if (isnan(film)) film = src.focus_film_mm;
  if (isnan(film)) {
    close_source(&src);
    return cli_usage_error(cmd, "the model cannot be focused on %g mm through its rays: give "
                           "--film-distance", object);
  }
  rtf_esf_opts o;
  rtf_esf_opts_default(&o);
  o.film_distance_mm = film;
  o.object_z_mm = src.thickness_mm + object;
  o.field_height_mm = field;
  o.orientation = orient;
  o.rays_per_pixel = rays;
  o.seed = seed;
  double *pos = NULL;
  size_t n = 0;
  if (posfile) {
    if ((st = read_positions(posfile, &pos, &n, &err))) {
      close_source(&src);
      return cli_fail(cmd, &err);
    }
    double step = INFINITY;
    for (size_t i = 1; i < n; i++)
      if (fabs(pos[i] - pos[i - 1]) > 0) step = fmin(step, fabs(pos[i] - pos[i - 1]));
    o.pixel_mm = isnan(pixel_um) ? fmin(0.001, step) : pixel_um * 1e-3;
  } else {
    if (isnan(hw)) {
      o.pixel_mm = isnan(pixel_um) ? 0.001 : pixel_um * 1e-3;
      if ((st = rtf_esf_half_width(&src.m, &o, &hw, &err))) {
        close_source(&src);
        return cli_fail(cmd, &err);
      }
    }
    double step = isnan(pixel_um) ? fmin(0.001, hw / 100) : pixel_um * 1e-3;
    o.pixel_mm = step;
    n = 2 * (size_t)ceil(hw / step - 1e-9) + 1;
    if (n > 1000001) {
      close_source(&src);
      return cli_usage_error(cmd, "%zu positions: choose a larger --pixel-um", n);
    }
    pos = malloc(n * sizeof *pos);
    if (!pos) {
      close_source(&src);
      return cli_usage_error(cmd, "out of memory");
    }
    for (size_t i = 0; i < n; i++) pos[i] = ((double)i - (double)(n / 2)) * step;
  }
  double *esf = malloc(n * sizeof *esf);
  if (!esf || (st = rtf_esf_compute(&src.m, &o, pos, n, esf, &err))) {
    if (!esf) rtf_error_set(&err, RTF_ENOMEM, "out of memory");
    free(pos);
    free(esf);
    close_source(&src);
    return cli_fail(cmd, &err);
  }
  rtf_outfile out;
  if ((st = rtf_outfile_open(&out, outpath, &err))) {
    free(pos);
    free(esf);
    close_source(&src);
    return cli_fail(cmd, &err);
  }
  cli_csv_header(out.fp, argc, argv);
  fprintf(out.fp, "# %s %s, object distance %g mm (scene-side vertex), film distance %.6g mm, "
          "field height %g mm, orientation %c\n# pixel %g um, %zu rays per pixel, seed %lu, %g nm\n",
          lens ? "lens" : "model", lens ? lens : model, object, film, field, orient,
          o.pixel_mm * 1e3, o.rays_per_pixel, seed, wl);
  fprintf(out.fp, "position_mm,esf\n");
  for (size_t i = 0; i < n; i++) fprintf(out.fp, "%.9g,%.6f\n", pos[i], esf[i]);
  free(pos);
  free(esf);
  close_source(&src);
  if ((st = rtf_outfile_commit(&out, &err))) return cli_fail(cmd, &err);
  return RTF_EXIT_OK;
}
