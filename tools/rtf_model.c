/* rtf_model.c: `rtf model info`, `rtf model set-stop` for circle models and
 * `rtf model codegen` (a model's polynomials as a C function). */
#include <jansson.h>
#include <math.h>
#include <stdlib.h>
#include <stdio.h>
#include <string.h>

#include "cli.h"
#include "cli_warn.h"
#include "fileio.h"
#include "model.h"
#include "pbrtview.h"
#include "rtf.h"

static const char *usage =
    "usage: rtf model info MODEL.json [--json]\n"
    "       rtf model set-stop MODEL.json --scale F -o OUT.json\n"
    "       rtf model codegen MODEL.json [--wavelength NM] [--name ID] [--float] -o FILE.c\n\n"
    "info: planes, fitted domain, wavelengths, terms per output, size, ray-pass\n"
    "method and provenance of an RTF model (any pbrt-v4 raytransfer JSON), and\n"
    "how pbrt-v4's camera sees the file: on 20,000 rays inside the fitted domain\n"
    "(seed 1) the largest distance between its view and rtf's, with a warning on\n"
    "stderr when they differ by more than the fit's own error or disagree on\n"
    "pass/fail for more than 0.1 %% of rays (or when pbrt-v4 cannot load it).\n"
    "set-stop: scale the aperture stop of a circle-intersection ray-pass function\n"
    "by F (the circle bounding the on-axis beam: the smallest one).\n"
    "codegen: write the polynomials of one wavelength (default: the first; NM\n"
    "picks the nearest) as a self-contained C99 function ID (default rtf_poly)\n"
    "evaluating n rays, straight-line code with the coefficients as literals.\n"
    "It maps (y, dx, dy) on the input plane, rotated to +y, to the model's\n"
    "outputs; the rotation, the ray-pass test and (without a dz polynomial)\n"
    "dz from the unit length stay with the caller (see rtf_model_apply).\n"
    "The comment at its top lists the outputs. --float: in single precision,\n"
    "as pbrt-v4 evaluates (the double version can be handed to the model:\n"
    "rtf_model_set_poly_fn).\n";

/* How far pbrt-v4's view of the file is from rtf's: per wavelength on 20,000
 * rays inside the fitted domain (seed 1), against the fit's own error (its
 * training RMS; without one, 1 um and 10 urad, far above float rounding).
 * Fills a JSON object when o is given, else prints; warnings go to stderr. */
static void pbrt_check(const char *path, const rtf_model *m, json_t *o) {
  rtf_error err;
  rtf_pbrtview *v;
  if (rtf_pbrtview_load(path, &v, &err)) {
    fprintf(stderr, "rtf model info: warning: pbrt-v4 cannot load %s: %s\n", path, err.msg);
    if (o) json_object_set_new(o, "pbrt", json_pack("{sbss}", "loads", 0, "error", err.msg));
    else printf("pbrt-v4 view    cannot load: %s\n", err.msg);
    return;
  }
  json_t *tr = json_object_get(json_object_get(m->extension, "fit"), "train_rms");
  double tol_um = 0, tol_urad = 0;
  static const char *pk[3] = {"x", "y", "z"}, *dk[3] = {"dx", "dy", "dz"};
  for (int k = 0; k < 3; k++) {
    tol_um = fmax(tol_um, 1e3 * json_number_value(json_object_get(tr, pk[k])));
    tol_urad = fmax(tol_urad, 1e6 * json_number_value(json_object_get(tr, dk[k])));
  }
  if (!(tol_um > 0)) tol_um = 1;
  if (!(tol_urad > 0)) tol_urad = 10;
  json_t *arr = o ? json_array() : NULL;
  for (size_t i = 0; i < m->nwl; i++) {
    rtf_pbrt_compare c;
    size_t pw = rtf_pbrtview_wavelength_index(v, m->wl[i].wavelength_nm);
    if (rtf_pbrtview_compare(m, v, pw == i ? i : pw, 20000, 1, 0, &c, &err)) {
      if (o) json_array_append_new(arr, json_pack("{sfss}", "wavelength_nm", m->wl[i].wavelength_nm,
                                                  "not_compared", err.msg));
      else printf("pbrt-v4 view    %g nm not compared: %s\n", m->wl[i].wavelength_nm, err.msg);
      continue;
    }
    double frac = c.rays ? (double)c.pass_differ / (double)c.rays : 0;
    int differs = c.position_um_max > tol_um || c.direction_urad_max > tol_urad || frac > 1e-3;
    if (o) {
      json_array_append_new(
          arr, json_pack("{sfsssIsIsIsIs{sfsf}s{sfsf}sb}", "wavelength_nm", m->wl[i].wavelength_nm,
                         "raypass", rtf_pbrtview_raypass_method(v, pw), "rays", (json_int_t)c.rays,
                         "both_pass", (json_int_t)c.both_pass, "pass_differ",
                         (json_int_t)c.pass_differ, "problematic", (json_int_t)c.problematic,
                         "position_um", "rms", c.position_um_rms, "max", c.position_um_max,
                         "direction_urad", "rms", c.direction_urad_rms, "max", c.direction_urad_max,
                         "differs", differs));
    } else {
      printf("pbrt-v4 view    %g nm (%s): position max %.3g um, direction max %.3g urad, "
             "pass/fail differs on %.2f %% of %zu rays\n", m->wl[i].wavelength_nm,
             rtf_pbrtview_raypass_method(v, pw), c.position_um_max, c.direction_urad_max,
             100 * frac, c.rays);
    }
    if (differs)
      fprintf(stderr, "rtf model info: warning: %s, %g nm: pbrt-v4 renders this file differently "
              "from what rtf measures (position up to %.3g um, direction up to %.3g urad, "
              "pass/fail on %.2f %% of rays; the fit's own error is %.3g um, %.3g urad): "
              "judge it with `rtf eval --as pbrt`\n", path, m->wl[i].wavelength_nm,
              c.position_um_max, c.direction_urad_max, 100 * frac, tol_um, tol_urad);
  }
  if (o) json_object_set_new(o, "pbrt", json_pack("{sbso}", "loads", 1, "wavelengths", arr));
  rtf_pbrtview_free(v);
}

static int info(const char *path, int json) {
  rtf_error err;
  rtf_model *m;
  if (rtf_model_load(path, &m, &err)) return cli_fail("model", &err);
  cli_model_warnings("model", m);
  static const char *names[RTF_OUT_COUNT] = {"x", "y", "z", "dx", "dy", "dz"};
  if (json) {
    json_t *o = json_object(), *wls = json_array();
    json_object_set_new(o, "name", json_string(m->name));
    json_object_set_new(o, "thickness_mm", json_real(m->thickness));
    json_object_set_new(o, "planeoffsetinput_mm", json_real(m->planeoffsetinput));
    json_object_set_new(o, "planeoffsetoutput_mm", json_real(m->planeoffsetoutput));
    json_object_set_new(o, "useDZpolynomial", json_boolean(m->use_dz_polynomial));
    json_object_set_new(o, "size_bytes", json_integer((json_int_t)rtf_model_size_bytes(m)));
    if (!isnan(m->domain.max_height)) {
      json_t *d = json_object();
      json_object_set_new(d, "max_height_mm", json_real(m->domain.max_height));
      json_object_set_new(d, "dx", json_pack("[ff]", m->domain.dx[0], m->domain.dx[1]));
      json_object_set_new(d, "dy", json_pack("[ff]", m->domain.dy[0], m->domain.dy[1]));
      json_object_set_new(o, "domain", d);
    }
    for (size_t i = 0; i < m->nwl; i++) {
      const rtf_model_wl *w = &m->wl[i];
      json_t *wj = json_object(), *t = json_object();
      json_object_set_new(wj, "wavelength_nm", json_real(w->wavelength_nm));
      for (int k = 0; k < RTF_OUT_COUNT; k++)
        if (w->present[k])
          json_object_set_new(t, names[k], json_integer((json_int_t)w->poly[k].terms.n));
      json_object_set_new(wj, "terms", t);
      json_object_set_new(wj, "ops_per_ray", json_integer((json_int_t)rtf_model_ops_per_ray(m, i)));
      json_object_set_new(wj, "raypass", json_string(w->raypass ? rtf_raypass_method_name(w->raypass) : "none"));
      if (w->raypass)
        json_object_set_new(wj, "raypass_bytes", json_integer((json_int_t)rtf_raypass_size_bytes(w->raypass)));
      json_array_append_new(wls, wj);
    }
    json_object_set_new(o, "wavelengths", wls);
    if (m->extension) json_object_set(o, "provenance", json_object_get(m->extension, "fit"));
    pbrt_check(path, m, o);
    json_dumpf(o, stdout, JSON_INDENT(2) | JSON_PRESERVE_ORDER | JSON_REAL_PRECISION(10));
    fputc('\n', stdout);
    json_decref(o);
  } else {
    printf("model           %s (%s)\n", m->name, path);
    printf("thickness       %.6g mm (scene-side vertex to sensor-side vertex)\n", m->thickness);
    printf("input plane     %.6g mm behind the sensor-side vertex\n", m->planeoffsetinput);
    printf("output plane    %.6g mm in front of the scene-side vertex%s\n", m->planeoffsetoutput,
           m->use_dz_polynomial ? " (dz from its polynomial: curved output surface)" : "");
    if (!isnan(m->domain.max_height))
      printf("domain          heights 0..%.6g mm, dx %.4g..%.4g, dy %.4g..%.4g\n",
             m->domain.max_height, m->domain.dx[0], m->domain.dx[1], m->domain.dy[0],
             m->domain.dy[1]);
    else
      printf("domain          not recorded (file from other software): nothing is refused\n");
    for (size_t i = 0; i < m->nwl; i++) {
      const rtf_model_wl *w = &m->wl[i];
      printf("wavelength      %g nm: terms", w->wavelength_nm);
      for (int k = 0; k < RTF_OUT_COUNT; k++)
        if (w->present[k]) printf(" %s %zu", names[k], w->poly[k].terms.n);
      printf("; %zu ops/ray\n", rtf_model_ops_per_ray(m, i));
      if (w->raypass)
        printf("ray-pass        %s, plane %g mm from the input plane, %zu parameters (%zu bytes)\n",
               rtf_raypass_method_name(w->raypass), rtf_raypass_plane_distance(w->raypass),
               rtf_raypass_nparams(w->raypass), rtf_raypass_size_bytes(w->raypass));
      else
        printf("ray-pass        none: every ray is sent through the polynomials\n");
    }
    printf("size            %zu bytes of parameters\n", rtf_model_size_bytes(m));
    json_t *fit = m->extension ? json_object_get(m->extension, "fit") : NULL;
    if (fit) {
      char *s = json_dumps(fit, JSON_COMPACT | JSON_PRESERVE_ORDER | JSON_REAL_PRECISION(6));
      printf("provenance      %s\n", s ? s : "?");
      free(s);
    }
    pbrt_check(path, m, NULL);
  }
  rtf_model_free(m);
  return RTF_EXIT_OK;
}

static int set_stop(int argc, char **argv) {
  const char *cmd = "model set-stop", *in = NULL, *out = NULL, *v;
  double f = NAN;
  int bad = 0;
  for (int i = 2; i < argc; i++) {
    const char *a = argv[i];
    if (cli_is(a, "--scale")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--scale", &bad)) ||
          cli_double(cmd, "--scale", v, 1e-6, 1e6, &f)) return 2;
    } else if (!strcmp(a, "-o")) {
      if (!(out = cli_value(cmd, argc, argv, &i, "-o", &bad))) return 2;
    } else if (a[0] == '-' && a[1]) {
      return cli_usage_error(cmd, "unknown option '%s'", a);
    } else if (!in) {
      in = a;
    } else {
      return cli_usage_error(cmd, "unexpected argument '%s'", a);
    }
  }
  if (!in || !out || isnan(f)) return cli_usage_error(cmd, "needs MODEL.json --scale F -o OUT.json");
  rtf_error err;
  rtf_model *m;
  if (rtf_model_load(in, &m, &err)) return cli_fail(cmd, &err);
  cli_model_warnings(cmd, m);
  int rc = RTF_EXIT_OK;
  for (size_t i = 0; i < m->nwl && rc == RTF_EXIT_OK; i++) {
    rtf_raypass *rp = m->wl[i].raypass;
    if (!rp || rtf_raypass_method_of(rp) != &rtf_raypass_circles) {
      rtf_error_set(&err, RTF_EINVAL, "%s: wavelength %g nm: ray-pass is %s, not circles: only a "
                    "circle model has a stop to scale", in, m->wl[i].wavelength_nm,
                    rp ? rtf_raypass_method_name(rp) : "none");
      rc = cli_fail(cmd, &err);
    } else if (rtf_raypass_circles_scale_stop(rp, f, &err)) {
      rc = cli_fail(cmd, &err);
    }
  }
  if (rc == RTF_EXIT_OK && rtf_model_save(m, out, &err)) rc = cli_fail(cmd, &err);
  rtf_model_free(m);
  return rc;
}

static int codegen(int argc, char **argv) {
  const char *cmd = "model codegen", *in = NULL, *out = NULL, *name = "rtf_poly", *v;
  double nm = NAN;
  int bad = 0, single = 0;
  for (int i = 2; i < argc; i++) {
    const char *a = argv[i];
    if (cli_is(a, "--wavelength")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--wavelength", &bad)) ||
          cli_double(cmd, "--wavelength", v, 1, 1e5, &nm)) return 2;
    } else if (cli_is(a, "--name")) {
      if (!(name = cli_value(cmd, argc, argv, &i, "--name", &bad))) return 2;
    } else if (!strcmp(a, "--float")) {
      single = 1;
    } else if (!strcmp(a, "-o")) {
      if (!(out = cli_value(cmd, argc, argv, &i, "-o", &bad))) return 2;
    } else if (a[0] == '-' && a[1]) {
      return cli_usage_error(cmd, "unknown option '%s'", a);
    } else if (!in) {
      in = a;
    } else {
      return cli_usage_error(cmd, "unexpected argument '%s'", a);
    }
  }
  if (!in || !out) return cli_usage_error(cmd, "needs MODEL.json -o FILE.c");
  rtf_error err;
  rtf_model *m;
  if (rtf_model_load(in, &m, &err)) return cli_fail(cmd, &err);
  cli_model_warnings(cmd, m);
  size_t wi = isnan(nm) ? 0 : rtf_model_wavelength_index(m, nm);
  const rtf_model_wl *w = &m->wl[wi];
  const char *labels[RTF_OUT_COUNT];
  for (int o = 0; o < RTF_OUT_COUNT; o++)
    if (w->slot[o] >= 0) labels[w->slot[o]] = rtf_output_name(o);
  rtf_outfile f;
  int rc = RTF_EXIT_OK;
  if (rtf_outfile_open(&f, out, &err)) {
    rc = cli_fail(cmd, &err);
  } else {
    fprintf(f.fp, "/* From %s, wavelength %g nm. */\n", in, w->wavelength_nm);
    int st = single ? rtf_polyeval_write_c_float(w->ev, name, labels, f.fp, &err)
                    : rtf_polyeval_write_c(w->ev, name, labels, f.fp, &err);
    if (st) {
      rtf_outfile_abort(&f);
      rc = cli_fail(cmd, &err);
    } else if (rtf_outfile_commit(&f, &err)) {
      rc = cli_fail(cmd, &err);
    }
  }
  rtf_model_free(m);
  return rc;
}

int rtf_cmd_model(int argc, char **argv) {
  if (argc >= 2 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"))) {
    fputs(usage, stdout);
    return RTF_EXIT_OK;
  }
  if (argc >= 2 && !strcmp(argv[1], "set-stop")) return set_stop(argc, argv);
  if (argc >= 2 && !strcmp(argv[1], "codegen")) return codegen(argc, argv);
  if (argc < 2 || strcmp(argv[1], "info"))
    return cli_usage_error("model", "expected 'info', 'set-stop' or 'codegen' (see 'rtf model --help')");
  const char *path = NULL;
  int json = 0;
  for (int i = 2; i < argc; i++) {
    if (!strcmp(argv[i], "--json")) json = 1;
    else if (!strcmp(argv[i], "--help")) {
      fputs(usage, stdout);
      return RTF_EXIT_OK;
    } else if (argv[i][0] == '-' && argv[i][1]) return cli_usage_error("model", "unknown option '%s'", argv[i]);
    else if (!path) path = argv[i];
    else return cli_usage_error("model", "one model only");
  }
  if (!path) return cli_usage_error("model", "no model given");
  return info(path, json);
}
