/* rtf_lens.c: `rtf lens info`: a prescription's paraxial facts, as text or JSON;
 * `rtf lens convert`: any prescription the library reads (ISET JSON, pbrt .dat,
 * Zemax .zmx) written as ISET JSON. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "cli.h"
#include "cli_warn.h"
#include "rtf.h"

static const char *usage =
    "usage: rtf lens info LENS [--json] [--wavelength NM] [--focus-distance MM]\n"
    "       rtf lens convert LENS -o OUT.json\n\n"
    "Print a lens prescription's paraxial analysis (ABCD matrices): effective focal\n"
    "length, back and front focal distances, pupils, f-number, total track, the stop,\n"
    "and with --focus-distance the film distance that focuses an object there.\n\n"
    "LENS is a path (ISET lens JSON, pbrt .dat or Zemax .zmx) or a short name\n"
    "(dgauss28deg) looked up in ./lenses, $RTF_LENS_PATH and the installed lenses.\n"
    "Paraxial figures of an asphere (even or odd) use its base curvature plus twice\n"
    "its r^2 coefficient.\n\n"
    "  --json              machine-readable output; positions (z_mm) are measured from\n"
    "                      the sensor-side vertex, positive toward the scene; bfl_mm from\n"
    "                      the sensor-side vertex to the rear focal point (positive\n"
    "                      behind the lens), ffl_mm from the scene-side vertex to the\n"
    "                      front focal point (positive in front); stop_surface 0-based\n"
    "  --wavelength NM     wavelength (default 550; indices change only for surfaces\n"
    "                      with an Abbe number)\n"
    "  --focus-distance MM object distance from the scene-side vertex ('inf' allowed)\n\n"
    "convert writes LENS as ISET lens JSON, atomically, with the asphere keys\n"
    "\"conic\" and \"aspheric\" where surfaces have them (lenses/README.md); numbers\n"
    "round-trip exactly. A Zemax file's glasses become the index at 550 nm and an\n"
    "Abbe number (glass.h); a stop on a curved or refracting Zemax surface becomes a\n"
    "flat stop row at its vertex, in front of it.\n"
    "  -o FILE             output file (required; '-' for standard output)\n";

static int convert(int argc, char **argv) {
  const char *cmd = "lens convert", *in = NULL, *out = NULL;
  int bad = 0;
  for (int i = 2; i < argc; i++) {
    const char *a = argv[i], *v;
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      fputs(usage, stdout);
      return RTF_EXIT_OK;
    } else if (cli_is(a, "-o")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "-o", &bad))) return RTF_EXIT_USAGE;
      out = v;
    } else if (a[0] == '-' && a[1]) {
      return cli_usage_error(cmd, "unknown option '%s'", a);
    } else if (in) {
      return cli_usage_error(cmd, "one lens only ('%s' and '%s')", in, a);
    } else {
      in = a;
    }
  }
  if (!in) return cli_usage_error(cmd, "no lens given");
  if (!out) return cli_usage_error(cmd, "no output file (-o OUT.json)");
  rtf_error err;
  rtf_lens *L;
  if (rtf_lens_load(in, &L, &err)) return cli_fail(cmd, &err);
  int st = rtf_lens_write_json(L, out, &err);
  rtf_lens_free(L);
  if (st) return cli_fail(cmd, &err);
  return RTF_EXIT_OK;
}

int rtf_cmd_lens(int argc, char **argv) {
  const char *cmd = "lens";
  if (argc >= 2 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"))) {
    fputs(usage, stdout);
    return RTF_EXIT_OK;
  }
  if (argc >= 2 && !strcmp(argv[1], "convert")) return convert(argc, argv);
  if (argc < 2 || strcmp(argv[1], "info"))
    return cli_usage_error(cmd, "expected 'info' or 'convert' (see 'rtf lens --help')");
  const char *lensname = NULL;
  int json = 0, bad = 0;
  double wl = RTF_LENS_REF_WAVELENGTH_NM, focus = NAN;
  for (int i = 2; i < argc; i++) {
    const char *a = argv[i], *v;
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      fputs(usage, stdout);
      return RTF_EXIT_OK;
    } else if (!strcmp(a, "--json")) {
      json = 1;
    } else if (cli_is(a, "--wavelength")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--wavelength", &bad))) return RTF_EXIT_USAGE;
      if (cli_double(cmd, "--wavelength", v, 100, 10000, &wl)) return RTF_EXIT_USAGE;
    } else if (cli_is(a, "--focus-distance")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--focus-distance", &bad))) return RTF_EXIT_USAGE;
      if (!strcmp(v, "inf")) focus = INFINITY;
      else if (cli_double(cmd, "--focus-distance", v, 1e-9, 1e12, &focus)) return RTF_EXIT_USAGE;
    } else if (a[0] == '-' && a[1]) {
      return cli_usage_error(cmd, "unknown option '%s'", a);
    } else if (lensname) {
      return cli_usage_error(cmd, "one lens only ('%s' and '%s')", lensname, a);
    } else {
      lensname = a;
    }
  }
  if (!lensname) return cli_usage_error(cmd, "no lens given");
  rtf_error err;
  rtf_lens *L;
  if (rtf_lens_load(lensname, &L, &err)) return cli_fail(cmd, &err);
  rtf_paraxial p;
  double film = NAN;
  if (rtf_lens_paraxial(L, wl, &p, &err) ||
      (!isnan(focus) && rtf_lens_focus(L, wl, focus, &film, &err))) {
    rtf_lens_free(L);
    return cli_fail(cmd, &err);
  }
  cli_lens_warnings(cmd, L);
  size_t nasph = 0;
  for (size_t i = 0; i < L->nsurf; i++) nasph += (size_t)rtf_surface_is_aspheric(&L->surf[i]);
  if (json) {
    json_t *o = json_object(), *ep = json_object(), *xp = json_object();
    json_object_set_new(o, "name", json_string(L->name));
    json_object_set_new(o, "path", json_string(L->path));
    json_object_set_new(o, "wavelength_nm", json_real(wl));
    json_object_set_new(o, "surfaces", json_integer((json_int_t)L->nsurf));
    json_object_set_new(o, "aspheric_surfaces", json_integer((json_int_t)nasph));
    json_object_set_new(o, "efl_mm", json_real(p.efl_mm));
    json_object_set_new(o, "bfl_mm", json_real(p.bfl_mm));
    json_object_set_new(o, "ffl_mm", json_real(p.ffl_mm));
    json_object_set_new(o, "fnumber", json_real(p.fnumber));
    json_object_set_new(ep, "z_mm", json_real(p.entrance_pupil_z_mm));
    json_object_set_new(ep, "diameter_mm", json_real(p.entrance_pupil_diameter_mm));
    json_object_set_new(xp, "z_mm", json_real(p.exit_pupil_z_mm));
    json_object_set_new(xp, "diameter_mm", json_real(p.exit_pupil_diameter_mm));
    json_object_set_new(o, "entrance_pupil", ep);
    json_object_set_new(o, "exit_pupil", xp);
    json_object_set_new(o, "total_track_mm", json_real(p.total_track_mm));
    json_object_set_new(o, "stop_surface", json_integer((json_int_t)p.stop_surface));
    json_object_set_new(o, "image_distance_in_file_mm", json_real(L->image_distance));
    if (!isnan(focus)) {
      json_object_set_new(o, "focus_distance_mm", isinf(focus) ? json_string("inf") : json_real(focus));
      json_object_set_new(o, "film_distance_mm", json_real(film));
    }
    json_dumpf(o, stdout, JSON_INDENT(2) | JSON_PRESERVE_ORDER | JSON_REAL_PRECISION(10));
    fputc('\n', stdout);
    json_decref(o);
  } else {
    printf("lens            %s (%s)\n", L->name, L->path);
    printf("surfaces        %zu, stop is surface %zu (0-based, scene side first)\n", L->nsurf,
           L->stop);
    if (nasph) printf("aspheres        %zu surfaces (paraxial curvature c + 2 x r^2 term)\n", nasph);
    printf("wavelength      %g nm\n", wl);
    printf("focal length    %.6g mm\n", p.efl_mm);
    printf("back focal      %.6g mm (sensor-side vertex to rear focal point)\n", p.bfl_mm);
    printf("front focal     %.6g mm (scene-side vertex to front focal point)\n", p.ffl_mm);
    printf("f-number        %.4g (object at infinity)\n", p.fnumber);
    printf("entrance pupil  z %.6g mm, diameter %.6g mm\n", p.entrance_pupil_z_mm,
           p.entrance_pupil_diameter_mm);
    printf("exit pupil      z %.6g mm, diameter %.6g mm\n", p.exit_pupil_z_mm,
           p.exit_pupil_diameter_mm);
    printf("total track     %.6g mm (z from the sensor-side vertex, toward the scene)\n",
           p.total_track_mm);
    printf("image distance  %.6g mm in the file\n", L->image_distance);
    if (!isnan(focus))
      printf("film distance   %.6g mm focuses an object at %g mm\n", film, focus);
  }
  int fail = fflush(stdout) != 0 || ferror(stdout);
  rtf_lens_free(L);
  if (fail) {
    fprintf(stderr, "rtf lens: write to standard output failed\n");
    return RTF_EXIT_FAIL;
  }
  return RTF_EXIT_OK;
}
