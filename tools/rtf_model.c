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
#include "rtf.h"

static const char *usage =
    "usage: rtf model info MODEL.json [--json]\n"
    "       rtf model set-stop MODEL.json --scale F -o OUT.json\n"
    "       rtf model codegen MODEL.json [--wavelength NM] [--name ID] [--float] -o FILE.c\n\n"
    "info: planes, fitted domain, wavelengths, terms per output, size, ray-pass\n"
    "method and provenance of an RTF model (any pbrt-v4 raytransfer JSON).\n"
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
    if (!rp || strcmp(rtf_raypass_method_name(rp), "circles")) {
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
