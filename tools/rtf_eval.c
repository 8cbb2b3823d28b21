/* rtf_eval.c: `rtf eval`: a model's ray-space error on rays it never saw. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "cli.h"
#include "cli_warn.h"
#include "evaluate.h"
#include "rtf.h"

static const char *usage =
    "usage: rtf eval MODEL.json (--lens LENS | RAYS) [--json] [--eval-rays N] [--seed S]\n"
    "                [--wavelength NM] [--domain-scale S] [--raypass-only]\n"
    "                [--as rtf|pbrt] [--sensor-mm W,H [--film-distance MM]] [--compile]\n\n"
    "Judge an RTF model (any pbrt-v4 raytransfer JSON) against the exact lens, or\n"
    "against a ray data set. With --lens, N random rays (default 20,000, seed 1)\n"
    "start on the model's input plane at heights uniform over its fitted range and\n"
    "directions uniform over its fitted direction box; they are new rays, not the\n"
    "training grid. Reports, for rays both pass: landing-position error (um),\n"
    "direction error (mrad, angle between unit vectors), per-output errors (x, y, z\n"
    "in um; dx, dy, dz in 1e-3), the pass/fail confusion (model vs lens), and the\n"
    "position error of the whole model evaluated in single precision (float32,\n"
    "rtf_model_apply_batch_f), as pbrt-v4 does by default.\n\n"
    "  --domain-scale S  (with --lens) sample heights over [0, S x the fitted\n"
    "                    maximum] and each direction component over S times its\n"
    "                    fitted interval (about its centre), S >= 1 (default 1);\n"
    "                    rays outside the fitted box are counted apart (outside):\n"
    "                    how many the lens and the model pass, and the position\n"
    "                    error where both pass (the model extrapolating)\n"
    "  --raypass-only    apply the model without its domain check, as pbrt-v4's\n"
    "                    raytransfer camera does: only the ray-pass refuses rays\n"
    "  --as pbrt         evaluate the file exactly as pbrt-v4's raytransfer camera\n"
    "                    would: only the keys it reads (no fitted domain, no\n"
    "                    \"raytransfer\" key), single precision, its rotation and\n"
    "                    direction rules (see `rtf model info` for how far that is\n"
    "                    from rtf's view); fails, naming the key, when pbrt-v4\n"
    "                    could not load the file; counts the rays for which pbrt-v4\n"
    "                    warns \"Problematic ray fitting\" (problematic). --as rtf\n"
    "                    (default): rtf's view\n"
    "  --eval-rays N     random rays with --lens (default 20,000; --rays N: the old\n"
    "                    spelling)\n"
    "  --sensor-mm W,H   (with --lens) instead of the direction box, rays from\n"
    "                    points uniform over a W x H mm film centred on the axis\n"
    "                    toward points uniform over the input-plane disc of the\n"
    "                    fitted height: only the rays a renderer with that sensor\n"
    "                    asks for (the box also holds steeper rays that no film\n"
    "                    point sends, where a lens's map may be singular), as\n"
    "                    rtf choose judges; --eval-rays then counts the rays the\n"
    "                    lens passes (most from a film miss it)\n"
    "  --film-distance MM  film to the sensor-side vertex with --sensor-mm\n"
    "                    (default: the lens focused at 1000 mm, as rtf choose)\n" CLI_COMPILE_HELP;

static void stat_json(FILE *fp, const char *k, const rtf_eval_stat *s, int last) {
  fprintf(fp, "  \"%s\": {\"rms\": %.6g, \"max\": %.6g}%s\n", k, s->rms, s->max, last ? "" : ",");
}

int rtf_cmd_eval(int argc, char **argv) {
  const char *cmd = "eval", *mpath = NULL, *lens = NULL, *rays = NULL;
  int json = 0, bad = 0, as_pbrt = 0, compile = 0;
  double film = NAN;
  rtf_eval_options o;
  rtf_eval_options_default(&o);
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v;
    unsigned long u;
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      fputs(usage, stdout);
      return RTF_EXIT_OK;
    } else if (!strcmp(a, "--json")) {
      json = 1;
    } else if (!strcmp(a, "--compile")) {
      compile = 1;
    } else if (cli_is(a, "--lens")) {
      if (!(lens = cli_value(cmd, argc, argv, &i, "--lens", &bad))) return 2;
    } else if (cli_is(a, "--eval-rays") || cli_is(a, "--rays")) {
      const char *f = cli_is(a, "--rays") ? "--rays" : "--eval-rays";
      if (f[2] == 'r') cli_alias_note(cmd, "--rays", "--eval-rays");
      if (!(v = cli_value(cmd, argc, argv, &i, f, &bad)) ||
          cli_ulong(cmd, f, v, 1, 100000000, &u)) return 2;
      o.rays = u;
    } else if (cli_is(a, "--seed")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--seed", &bad)) ||
          cli_ulong(cmd, "--seed", v, 0, (unsigned long)-1, &u)) return 2;
      o.seed = u;
    } else if (cli_is(a, "--wavelength")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--wavelength", &bad)) ||
          cli_double(cmd, "--wavelength", v, 100, 10000, &o.wavelength_nm)) return 2;
    } else if (cli_is(a, "--domain-scale")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--domain-scale", &bad)) ||
          cli_double(cmd, "--domain-scale", v, 1, 100, &o.domain_scale)) return 2;
    } else if (cli_is(a, "--sensor-mm")) {
      double s[2];
      size_t ns = 0;
      if (!(v = cli_value(cmd, argc, argv, &i, "--sensor-mm", &bad)) || cli_doubles(cmd, "--sensor-mm", v, s, 2, &ns))
        return 2;
      if (ns != 2 || !(s[0] > 0) || !(s[1] > 0))
        return cli_usage_error(cmd, "--sensor-mm: '%s' must be two positive sizes W,H", v);
      o.film_w_mm = s[0];
      o.film_h_mm = s[1];
    } else if (cli_is(a, "--film-distance")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--film-distance", &bad)) ||
          cli_double(cmd, "--film-distance", v, 0, 1e9, &film)) return 2;
    } else if (!strcmp(a, "--raypass-only")) {
      o.raypass_only = 1;
    } else if (cli_is(a, "--as")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--as", &bad))) return 2;
      if (!strcmp(v, "pbrt")) as_pbrt = 1;
      else if (!strcmp(v, "rtf")) as_pbrt = 0;
      else return cli_usage_error(cmd, "--as: '%s' is neither 'rtf' nor 'pbrt'", v);
    } else if (a[0] == '-' && a[1]) {
      return cli_usage_error(cmd, "unknown option '%s'", a);
    } else if (!mpath) {
      mpath = a;
    } else if (!rays) {
      rays = a;
    } else {
      return cli_usage_error(cmd, "unexpected argument '%s'", a);
    }
  }
  if (!mpath) return cli_usage_error(cmd, "no model given");
  if (!!lens == !!rays) return cli_usage_error(cmd, "give either --lens LENS or a ray data set");
  if (rays && (o.domain_scale != 1 || o.raypass_only))
    return cli_usage_error(cmd, "--domain-scale and --raypass-only need --lens (a data set fixes its rays)");
  if (!isnan(film) && !(o.film_w_mm > 0)) return cli_usage_error(cmd, "--film-distance needs --sensor-mm");
  if (o.film_w_mm > 0 && !lens) return cli_usage_error(cmd, "--sensor-mm needs --lens (a data set fixes its rays)");
  if (o.film_w_mm > 0 && o.domain_scale != 1)
    return cli_usage_error(cmd, "--sensor-mm and --domain-scale exclude each other (rays from a film, or the box)");
  rtf_error err;
  rtf_model *m;
  if (cli_model_load(cmd, mpath, cli_compile_wanted(compile), &m, &err)) return cli_fail(cmd, &err);
  rtf_pbrtview *pv = NULL;
  if (as_pbrt && rtf_pbrtview_load(mpath, &pv, &err)) {
    rtf_model_free(m);
    rtf_error_prefix(&err, err.status, "pbrt-v4 could not load the file");
    return cli_fail(cmd, &err);
  }
  o.pbrt = pv;
  cli_model_warnings(cmd, m);
  rtf_eval_result r;
  int st = RTF_OK;
  if (lens) {
    rtf_lens *L;
    if ((st = rtf_lens_load(lens, &L, &err)) == RTF_OK) {
      cli_lens_warnings(cmd, L);
      cli_eval_lens_warnings(cmd, m, L);
      o.film_distance_mm = film;
      if (o.film_w_mm > 0 && isnan(film))
        st = rtf_lens_focus(L, m->wl[0].wavelength_nm, 1000, &o.film_distance_mm, &err);
      if (st == RTF_OK) st = rtf_eval_lens(m, L, &o, &r, &err);
      rtf_lens_free(L);
    }
  } else {
    rtf_raydata *rd;
    if ((st = rtf_raydata_load(rays, &rd, &err)) == RTF_OK) {
      st = rtf_eval_rays(m, rd, &o, &r, &err);
      rtf_raydata_free(rd);
    }
  }
  rtf_model_free(m);
  rtf_pbrtview_free(pv);
  if (st) return cli_fail(cmd, &err);
  static const char *names[RTF_OUT_COUNT] = {"x", "y", "z", "dx", "dy", "dz"};
  if (json) {
    printf("{\n  \"view\": \"%s\",\n  \"rays\": %zu,\n  \"both_pass\": %zu,\n",
           as_pbrt ? "pbrt" : "rtf", r.rays, r.both_pass);
    stat_json(stdout, "position_um", &r.position_um, 0);
    stat_json(stdout, "direction_mrad", &r.direction_mrad, 0);
    printf("  \"outputs\": {");
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      printf("%s\"%s\": {\"rms\": %.6g, \"max\": %.6g}", k ? ", " : "", names[k], r.outputs[k].rms,
             r.outputs[k].max);
    printf("},\n  \"confusion\": {\"tp\": %zu, \"fp\": %zu, \"fn\": %zu, \"tn\": %zu},\n", r.tp,
           r.fp, r.fn, r.tn);
    printf("  \"refused\": %zu,\n", r.refused);
    if (as_pbrt) printf("  \"problematic\": %zu,\n", r.problematic);
    printf("  \"outside\": {\"rays\": %zu, \"lens_pass\": %zu, \"model_pass\": %zu, "
           "\"both_pass\": %zu, \"position_um\": {\"rms\": %.6g, \"max\": %.6g}},\n",
           r.outside, r.outside_lens_pass, r.outside_model_pass, r.outside_both_pass,
           r.outside_both_pass ? r.outside_position_um.rms : 0, r.outside_position_um.max);
    stat_json(stdout, "float32_position_um", &r.float32_position_um, 1);
    printf("}\n");
  } else {
    if (as_pbrt) printf("view            pbrt-v4 (only the keys it reads, single precision)\n");
    printf("rays            %zu judged, %zu pass both\n", r.rays, r.both_pass);
    printf("position        rms %.4g um, max %.4g um\n", r.position_um.rms, r.position_um.max);
    printf("direction       rms %.4g mrad, max %.4g mrad\n", r.direction_mrad.rms,
           r.direction_mrad.max);
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      printf("  out %-3s       rms %.4g, max %.4g %s\n", names[k], r.outputs[k].rms,
             r.outputs[k].max, k < 3 ? "um" : "x 1e-3");
    double n = (double)r.rays;
    printf("pass/fail       tp %zu fp %zu fn %zu tn %zu: %.2f %% disagree (%zu refused)\n", r.tp,
           r.fp, r.fn, r.tn, 100.0 * (double)(r.fp + r.fn) / n, r.refused);
    printf("float32         position rms %.4g um, max %.4g um\n", r.float32_position_um.rms,
           r.float32_position_um.max);
    if (as_pbrt && r.problematic)
      printf("problematic     %zu rays: pbrt-v4 warns \"Problematic ray fitting\" (1 - dx^2 - "
             "dy^2 < 0) and renders them anyway\n", r.problematic);
    if (r.outside)
      printf("outside domain  %zu rays: lens passes %zu, model %zu, both %zu (position rms %.4g "
             "um, max %.4g um)\n", r.outside, r.outside_lens_pass, r.outside_model_pass,
             r.outside_both_pass, r.outside_position_um.rms, r.outside_position_um.max);
  }
  return RTF_EXIT_OK;
}
