/* rtf_choose.c: `rtf choose`: the cheapest model of a lens that meets a pixel
 * tolerance on a given sensor (lib/choose.h); says why, and what the
 * runners-up cost. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "choose.h"
#include "cli.h"
#include "cli_out.h"
#include "registry.h"
#include "rtf.h"

static const char *usage =
    "usage: rtf choose LENS --sensor-mm W,H --pixel-um P [--tol-pixels %g]\n"
    "                  [--distances MM[,MM...]] [--film-distance MM] -o MODEL.json\n\n"
    "Fit only the rays a W x H mm sensor sends (its half-diagonal mapped to the\n"
    "input plane, and at each height only the directions from film points within\n"
    "it) and return the cheapest model, by operation count per ray, whose errors\n"
    "stay below the tolerance in pixels: output-ray position RMS on held-out rays\n"
    "from the sensor (`rtf eval --sensor-mm`), and the shift of the 10 %%, 50 %% and\n"
    "90 %% points of on- and off-axis ESFs at each distance. Dense degrees are tried\n"
    "from 1 up, then sparse budgets (each selector in turn) while they are cheaper\n"
    "than the best so far; when none meets it and the sparse models' position RMS\n"
    "has stopped falling, the sparse budgets again over a dictionary of a degree\n"
    "raised by 6 at a time (--max-raised-degree), which the summary says.\n\n"
    "  --sensor-mm W,H      sensor size (centred on the axis)\n"
    "  --pixel-um P         pixel pitch\n"
    "  --tol-pixels T       largest error in pixels (default %g; old spelling\n"
    "                       --tolerance)\n"
    "  --distances LIST     ESF object distances from the scene-side vertex, mm\n"
    "                       (default %g)\n"
    "  --film-distance MM   default: focused at the first distance\n"
    "  --off-axis F         off-axis ESF at F x the half-diagonal (default %g)\n"
    "  --max-dense N        dense degrees 1..N (default %d)\n"
    "  --terms LIST         sparse budgets (default %s)\n"
    "  --sparse LIST        selectors tried in turn (default %s): ols, omp or\n"
    "                       ols,omp\n"
    "  --no-sparse          dense candidates only\n"
    "  --max-degree D       sparse dictionary degree (default %d)\n"
    "  --max-raised-degree D  the highest dictionary degree tried when the sparse\n"
    "                       models plateau above the tolerance (default %d; at or\n"
    "                       below --max-degree: none tried)\n"
    "  --no-parity, --raypass-distance MM   as in rtf fit\n"
    "  --output-surface auto|plane|front|sphere:R[,C]  where the data set's rays\n"
    "                       end (as in rtf trace; default auto: plane unless the\n"
    "                       widest ray leaves more than 60 deg from the axis, then\n"
    "                       the front lens surface; said on stderr)\n"
    "  --raypass LIST       ray-pass methods (default %s: every model gets the\n"
    "                       function among minimalellipse, circles and radial that\n"
    "                       misclassifies fewest held-out rays; see rtf --help),\n"
    "                       comma-separated: each is tried, the cheapest\n"
    "                       model over all wins, ties to the earlier one. They are\n"
    "                       fitted to the pupil boundary, bisected through the lens\n"
    "                       at every height of the data set\n"
    "  --heights N, --rings N   data set (default %zu x %zu)\n"
    "  --rays-per-pixel N   ESF rays per pixel to start with (default %zu). Model and\n"
    "                       lens are traced on the same random numbers at three\n"
    "                       seeds; while a verdict would rest on an ESF shift that\n"
    "                       moves by more than a quarter of the tolerance between\n"
    "                       seeds, the rays per pixel are raised fourfold\n"
    "  --max-rays-per-pixel N   the most it raises to (default 512000); beyond, it\n"
    "                       stops and says so rather than judge on noise\n"
    "  --esf-points N       positions per ESF (default %zu)\n"
    "  --eval-rays N        held-out rays from the sensor that the lens passes\n"
    "                       (default %zu; at most 1000 x N are drawn), traced\n"
    "                       through the exact lens once and every candidate\n"
    "                       judged on them\n"
    "  --seed N             default %llu\n"
    "  -o MODEL.json        the chosen model\n";

static void on_log(void *user, const char *line) {
  (void)user;
  fprintf(stderr, "rtf choose: %s\n", line);
}

int rtf_cmd_choose(int argc, char **argv) {
  const char *cmd = "choose", *lens = NULL, *outpath = NULL;
  rtf_choose_options o;
  rtf_choose_options_default(&o);
  double sensor[2];
  size_t nsensor = 0, nd;
  long *terms = NULL;
  size_t nterms = 0;
  size_t *budgets = NULL;
  int bad = 0, rc = RTF_EXIT_USAGE;
  const rtf_raypass_method *rp[16];
  size_t nrp = 0;
  const rtf_select_method *sel[8];
  size_t nsel = 0;
  int no_sparse = 0;
  static const char *const lists[] = {"--dense", "--sparse", "--terms", "--raypass", NULL};
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v = NULL;
    unsigned long u;
#define VAL(name) (cli_is(a, name) && (v = cli_value(cmd, argc, argv, &i, name, &bad)) != NULL)
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      /* The defaults are the library's, so the text cannot drift from them. */
      rtf_choose_options d;
      rtf_choose_options_default(&d);
      char blist[256] = "", slist[64] = "";
      for (size_t k = 0, at = 0; k < d.nbudgets && at < sizeof blist; k++) {
        int w = snprintf(blist + at, sizeof blist - at, "%s%zu", k ? "," : "", d.budgets[k]);
        if (w > 0) at += (size_t)w;
      }
      for (size_t k = 0, at = 0; k < d.nselectors && at < sizeof slist; k++) {
        int w = snprintf(slist + at, sizeof slist - at, "%s%s", k ? "," : "", d.selectors[k]->name);
        if (w > 0) at += (size_t)w;
      }
      printf(usage, d.tolerance_px, d.tolerance_px, d.distances[0], d.off_axis, d.max_dense_degree, blist,
             slist, d.base.dictionary_degree, d.max_dictionary_degree, rtf_raypass_method_id(d.raypass[0]), d.plan.heights, d.plan.rings,
             d.rays_per_pixel, d.esf_points, d.eval_rays, (unsigned long long)d.seed);
      rc = RTF_EXIT_OK;
      goto done;
    }
    int rf = cli_recipe_flag(cmd, argc, argv, &i, &o.base, lists);
    if (rf < 0) goto done;
    if (rf > 0) continue;
    if (VAL("--sensor-mm")) {
      if (cli_doubles(cmd, a, v, sensor, 2, &nsensor)) goto done;
      if (nsensor != 2 || !(sensor[0] > 0) || !(sensor[1] > 0)) {
        cli_usage_error(cmd, "--sensor-mm: '%s' must be two positive sizes W,H", v);
        goto done;
      }
      o.sensor_w_mm = sensor[0];
      o.sensor_h_mm = sensor[1];
    } else if (VAL("--pixel-um")) {
      if (cli_double(cmd, a, v, 1e-3, 1e4, &o.pixel_um)) goto done;
    } else if (VAL("--tol-pixels") || VAL("--tolerance")) {
      if (cli_is(a, "--tolerance")) cli_alias_note(cmd, "--tolerance", "--tol-pixels");
      if (cli_double(cmd, a, v, 1e-6, 1e6, &o.tolerance_px)) goto done;
    } else if (VAL("--distances")) {
      if (cli_doubles(cmd, a, v, o.distances, RTF_CHOOSE_MAX_DISTANCES, &nd)) goto done;
      for (size_t k = 0; k < nd; k++)
        if (!(o.distances[k] > 0)) { cli_usage_error(cmd, "--distances: %g must be positive", o.distances[k]); goto done; }
      o.ndistances = nd;
    } else if (VAL("--film-distance")) {
      if (cli_double(cmd, a, v, 1e-6, 1e9, &o.film_distance_mm)) goto done;
    } else if (VAL("--off-axis")) {
      if (cli_double(cmd, a, v, 0, 1, &o.off_axis)) goto done;
    } else if (VAL("--max-dense")) {
      if (cli_ulong(cmd, a, v, 1, RTF_POLY_MAX_DEGREE, &u)) goto done;
      o.max_dense_degree = (int)u;
    } else if (VAL("--max-raised-degree")) {
      if (cli_ulong(cmd, a, v, 1, RTF_POLY_MAX_DEGREE, &u)) goto done;
      o.max_dictionary_degree = (int)u;
    } else if (VAL("--terms")) {
      free(terms);
      terms = NULL;
      nterms = 0;
      if (cli_range(cmd, a, v, 1, 100000, &terms, &nterms)) goto done;
    } else if (!strcmp(a, "--no-sparse")) no_sparse = 1;
    else if (VAL("--sparse")) {
      if (cli_selector_list(cmd, v, sel, sizeof sel / sizeof *sel, &nsel)) goto done;
    } else if (VAL("--raypass")) {
      /* a comma-separated list, each tried in turn */
      if (cli_raypass_list(cmd, v, rp, sizeof rp / sizeof *rp, &nrp)) goto done;
    } else if (VAL("--heights")) {
      if (cli_ulong(cmd, a, v, 2, 100000, &u)) goto done;
      o.plan.heights = u;
    } else if (VAL("--rings")) {
      if (cli_ulong(cmd, a, v, 1, 100000, &u)) goto done;
      o.plan.rings = u;
    } else if (VAL("--rays-per-pixel")) {
      if (cli_ulong(cmd, a, v, 1, 100000000, &u)) goto done;
      o.rays_per_pixel = u;
    } else if (VAL("--max-rays-per-pixel")) {
      if (cli_ulong(cmd, a, v, 1, 100000000, &u)) goto done;
      o.max_rays_per_pixel = u;
    } else if (VAL("--esf-points")) {
      if (cli_ulong(cmd, a, v, 5, 1000000, &u)) goto done;
      o.esf_points = u;
    } else if (VAL("--eval-rays")) {
      if (cli_ulong(cmd, a, v, 1, 100000000, &u)) goto done;
      o.eval_rays = u;
    } else if (VAL("--seed")) {
      if (cli_ulong(cmd, a, v, 0, (unsigned long)-1, &u)) goto done;
      o.seed = u;
    } else if (VAL("-o") || VAL("--output")) outpath = v;
    else if (bad) goto done;
    else if (a[0] == '-' && a[1]) {
      cli_usage_error(cmd, "unknown option '%s' (see 'rtf choose --help')", a);
      goto done;
    } else if (lens) {
      cli_usage_error(cmd, "one lens only ('%s' and '%s')", lens, a);
      goto done;
    } else lens = a;
#undef VAL
    if (bad) goto done;
  }
  if (!lens) { cli_usage_error(cmd, "no lens given (see 'rtf choose --help')"); goto done; }
  if (!nsensor) { cli_usage_error(cmd, "--sensor-mm W,H is required"); goto done; }
  if (!(o.pixel_um > 0)) { cli_usage_error(cmd, "--pixel-um P is required"); goto done; }
  if (!outpath) { cli_usage_error(cmd, "no output file (-o MODEL.json)"); goto done; }
  if (no_sparse && nsel) { cli_usage_error(cmd, "--no-sparse and --sparse exclude each other"); goto done; }
  /* The output is checked before minutes of fitting, not after. */
  if (cli_output_ok(cmd, "-o", outpath)) {
    rc = RTF_EXIT_FAIL;
    goto done;
  }
  if (nsel) {
    o.selectors = sel;
    o.nselectors = nsel;
  }
  if (no_sparse) o.nselectors = 0;
  if (nrp) {
    o.raypass = rp;
    o.nraypass = nrp;
  }
  if (nterms) {
    if (!(budgets = malloc(nterms * sizeof *budgets))) { rc = RTF_EXIT_FAIL; goto done; }
    for (size_t k = 0; k < nterms; k++) budgets[k] = (size_t)terms[k];
    o.budgets = budgets;
    o.nbudgets = nterms;
  }
  rtf_error err;
  rtf_lens *L;
  if (rtf_lens_load(lens, &L, &err)) {
    rc = cli_fail(cmd, &err);
    goto done;
  }
  if ((rc = cli_output_surface_resolve_base(cmd, L, RTF_LENS_REF_WAVELENGTH_NM, cli_surface_auto(argc, argv),
                                            &o.base, &o.plan))) {
    rtf_lens_free(L);
    goto done;
  }
  rtf_model *m;
  rtf_choose_result res;
  int st = rtf_choose_model(L, &o, on_log, NULL, &m, &res, &err);
  rc = RTF_EXIT_OK;
  if (!st && (st = rtf_model_save(m, outpath, &err))) rc = cli_fail(cmd, &err);
  else if (st) rc = cli_fail(cmd, &err);
  else {
    const rtf_choose_candidate *c = &res.cand[res.chosen];
    char lab[128];
    rtf_recipe_label(&c->recipe, lab, sizeof lab);
    printf("chose %s (%s): %zu operations per ray, %zu bytes\n", outpath, lab, c->ops_per_ray, c->size_bytes);
    cli_print_raypass_auto(stdout, cmd, m);
    if (res.raised_degree)
      printf("note: nothing met the tolerance over the degree-%d dictionary (the sparse models' position RMS "
             "stopped falling): the sparse budgets were tried again over a degree-%d one\n",
             o.base.dictionary_degree, res.raised_degree);
    if (res.clipped)
      printf("note: the sensor's half-diagonal %.4g mm exceeds the lens's image circle; judged over its radius "
             "%.4g mm\n", res.sensor_half_diagonal_mm, res.half_diagonal_mm);
    printf("ESF judged at %zu rays per pixel, model and lens on the same random numbers: the shifts the "
           "verdicts rested on move by at most %.3g px with other seeds (a quarter of the tolerance is %.3g px; "
           "the exact ESF's own points move by %.3g px)\n", res.esf_rays_per_pixel, res.esf_noise_px,
           0.25 * o.tolerance_px, res.esf_seed_noise_px);
    printf("why: on a %g x %g mm sensor of %g um pixels (half-diagonal %.4g mm, fitted up to input height "
           "%.4g mm, film %.6g mm), its output-ray position RMS (held out) is %.3g px and its worst 10/50/90 %% ESF point "
           "shift %.3g px, both within %g px; nothing cheaper was\n",
           o.sensor_w_mm, o.sensor_h_mm, o.pixel_um, res.half_diagonal_mm, res.max_input_height_mm,
           res.film_distance_mm, c->pos_rms_px, c->esf_shift_px, o.tolerance_px);
    /* The held-out rays: traced once for all candidates, or (a set over the
     * memory bound) again for each (evaluate.h). */
    char ho[96];
    if (res.heldout_stored)
      snprintf(ho, sizeof ho, "of which tracing their held-out rays %.1f s, %s", res.heldout_seconds,
               res.heldout_builds == 1 ? "once" : "more than once");
    else
      snprintf(ho, sizeof ho, "their held-out rays traced for each");
    printf("time: %.1f s (image circle and field %.1f s, data set and boundary %.1f s, exact ESFs %.1f s, "
           "%zu candidates %.1f s, %s)\n", res.setup_seconds + res.data_seconds + res.reference_seconds +
           res.candidates_seconds, res.setup_seconds, res.data_seconds, res.reference_seconds, res.ncand,
           res.candidates_seconds, ho);
    printf("%-34s %8s %10s %12s %12s %s\n", "candidate (method,degree,terms,raypass)", "ops/ray", "position_px",
           "esf_shift_px", "esf_noise_px", "verdict");
    for (size_t i = 0; i < res.ncand; i++) {
      const rtf_choose_candidate *k = &res.cand[i];
      rtf_recipe_label(&k->recipe, lab, sizeof lab);
      printf("%-34s %8zu %10.3g %12.3g %12.3g %s\n", lab, k->ops_per_ray, k->pos_rms_px, k->esf_shift_px,
             k->esf_noise_px,
             i == res.chosen ? "chosen" : k->passes ? "meets, dearer" : "too coarse");
    }
  }
  if (st == RTF_ERANGE && res.ncand) {
    for (size_t i = 0; i < res.ncand; i++) {
      char lab[128];
      rtf_recipe_label(&res.cand[i].recipe, lab, sizeof lab);
      fprintf(stderr, "rtf choose:   %s: %zu ops, position %.3g px, ESF shift %.3g px\n", lab,
              res.cand[i].ops_per_ray, res.cand[i].pos_rms_px, res.cand[i].esf_shift_px);
    }
  }
  rtf_model_free(m);
  rtf_choose_result_free(&res);
  rtf_lens_free(L);
done:
  free(terms);
  free(budgets);
  return rc;
}
