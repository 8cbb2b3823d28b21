/* rtf_fit.c: `rtf fit`: ray data sets in, an RTF model (pbrt-v4 JSON) out. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "build.h"
#include "recipe.h"
#include "cli.h"
#include "cli_out.h"
#include "rtf.h"

static const char *usage =
    "usage: rtf fit RAYS... (--dense DEG | --sparse ols|omp [--terms K]\n"
    "               [--tol-position UM] [--tol-direction MRAD] [--max-degree D])\n"
    "               [options] -o MODEL.json\n\n"
    "Fit a ray transfer function to ray data sets (one per wavelength; text or\n"
    "binary, as `rtf trace` writes them or a Zemax macro exports them). Only the\n"
    "data are read, never a lens. Each passing ray is rotated so that its origin\n"
    "lies on +y, mirrored to a symmetric domain, and fitted in scaled monomials;\n"
    "the file holds plain monomials as pbrt-v4's raytransfer camera reads them.\n\n"
    "  --dense DEG          all monomials of total degree <= DEG (1..30)\n"
    "  --sparse ols|omp     greedy selection per output: orthogonal least squares\n"
    "                       or orthogonal matching pursuit, from a dictionary of\n"
    "                       degree --max-degree (default %d), up to --terms K per\n"
    "                       output (default %zu), stopping early at the tolerances\n"
    "                       below or when the error on held-out field heights\n"
    "                       stops improving\n"
    "  --tol-position UM    stop out x, y, z at this training RMS (um), and\n"
    "  --tol-direction MRAD out dx, dy, dz at this one (mrad: 1e-3 of a direction\n"
    "                       cosine): each output gets only the terms it needs\n"
    "                       (--tol E, the old spelling, is both at 1000 E)\n"
    "  --prune F            with a tolerance: select forward down to F times it\n"
    "                       (0 < F < 1), then drop terms backward, the least useful\n"
    "                       first, while the training RMS stays within it, and\n"
    "                       exchange terms where that lowers it (then drop again):\n"
    "                       fewer terms for the same tolerance (forward selection\n"
    "                       keeps early terms that later ones make redundant)\n"
    "  --joint              with --tol-position / --tol-direction: hold x and y\n"
    "                       (and z) together to the position tolerance, as the RMS\n"
    "                       of the position error, and dx and dy (dz) to the\n"
    "                       direction one; terms go to the output where they\n"
    "                       help most, so fewer are needed than when each output\n"
    "                       meets the tolerance alone\n"
    "  --holdout-every K    hold out every K-th field height in sparse selection\n"
    "                       (default %zu; 0 = none)\n"
    "  --refine MM,...      after the fit, polish the coefficients with Ceres so that\n"
    "                       rays land right on planes at these object distances (from\n"
    "                       the scene-side vertex); reports the gain on held-out heights\n"
    "  --no-parity          use every monomial, not only those the lens's\n"
    "                       symmetries allow\n"
    "  --basis monomial|legendre   basis of a dense fit (default monomial)\n"
    "  --raypass NAME|auto|none  ray-pass function (default auto: ellipses, circles\n"
    "                       and radial are each fitted and the one misclassifying\n"
    "                       fewest held-out rays is kept, the choice and runners-up\n"
    "                       in the file's provenance), or a registered method such\n"
    "                       as %s (rtf --help lists them)\n"
    "  --boundary FILE      pupil boundary of the (first) data set (rtf trace writes\n"
    "                       DATA.boundary, read by default when it exists): ray-pass\n"
    "                       functions follow it instead of the hull of the passing\n"
    "                       rays; without one, radial estimates it from the samples\n"
    "  --no-boundary        ignore DATA.boundary\n"
    "  --raypass-distance MM  ray-pass plane from the input plane (default %g mm)\n"
    "  --output-surface auto|data  where the fitted rays end: auto (default) keeps\n"
    "                       the data's surface unless the data lie on a plane and\n"
    "                       their widest ray leaves more than 60 deg from the axis;\n"
    "                       then each ray is carried along its line in air to a\n"
    "                       sphere about the entrance pupil the data show (a plane\n"
    "                       that far off-axis lands rays centimetres off); data:\n"
    "                       fit the rays where the data set has them\n"
    "  --direction cartesian|stereographic|equal-area   fit the output direction as\n"
    "                       dx, dy (default; dz from the unit length, or its sign\n"
    "                       from a dz polynomial) or as the (u, v) of a projection\n"
    "                       that stays accurate near grazing angles; the file then\n"
    "                       holds both: (u, v) under its raytransfer key, which\n"
    "                       raytransfer evaluates, and dx, dy (dz) fitted directly\n"
    "                       in its polynomials for pbrt-v4; the direction error of\n"
    "                       each on the training rays is printed and recorded\n"
    "  --no-check           keep a model whose training error is absurd for its data\n"
    "                       (rays off by more than a quarter of the spread of the\n"
    "                       landing positions or half the largest field height);\n"
    "                       by default the fit stops and says why\n"
    "  --thickness MM, --input-offset MM, --output-offset MM, --wavelength NM\n"
    "                       metadata a bare Zemax dump lacks (override the file's)\n"
    "  --name NAME          model name (default: the lens name in the data)\n"
    "  --log FILE           write every selection step as CSV\n"
    "  --progress           show the sparse selection on stderr (default: when\n"
    "                       stderr is a terminal)\n"
    "  -o MODEL.json        output file (written atomically)\n\n"
    "With a tolerance, every output is reported against it; a tolerance the\n"
    "selection did not reach exits 1 (the model is still written).\n"
    "The recipe flags mean the same in rtf sweep and rtf choose; units in rtf --help.\n";

typedef struct steplog {
  FILE *fp;
  int progress;   /* show the selection on stderr */
  size_t budget;  /* --terms */
  int shown;      /* a progress line is open */
} steplog;

static void on_step(void *user, size_t wi, int output, const rtf_select_info *info) {
  steplog *l = user;
  if (l->progress) {
    /* One line, rewritten per step: which output, how many terms of the
     * budget, the training RMS so far (positions um, directions x 1e-3). */
    if (info->stop == RTF_SELECT_CONTINUE) {
      fprintf(stderr, "\rrtf fit: wavelength %zu, out %-2s %5zu of %zu terms, train RMS %-10.4g", wi + 1,
              rtf_output_name(output), info->nterms, l->budget, 1e3 * info->train_rms);
      l->shown = 1;
    } else if (l->shown) {
      fputc('\n', stderr);
      l->shown = 0;
    }
    fflush(stderr);
  }
  if (!l->fp || info->stop != RTF_SELECT_CONTINUE) return;
  fprintf(l->fp, "%zu,%s,%zu,%d,%d,%d,%.9g,%.9g\n", wi, rtf_output_name(output), info->nterms,
          info->a, info->b, info->c, info->train_rms, info->heldout_rms);
}

/* Under parity a dense fit of degree d may hold exactly the terms of degree
 * d - 1 (x, y, dx, dy take odd total degrees only; z, dz even ones): say so
 * rather than fit the same model under another name. Counts come from the
 * same parity term lists the fit uses. */
static void note_parity_degree(const rtf_build_options *o, int with_z) {
  if (o->method != RTF_BUILD_DENSE) return;
  if (cli_parity_same_as_below(o->degree, o->parity, with_z))
    fprintf(stderr,
            "rtf fit: note: under parity --dense %d holds the same terms as --dense %d (x, y, dx, dy "
            "take odd total degrees only%s): the same model; give an odd degree, or --no-parity\n",
            o->degree, o->degree - 1, with_z ? ", z and dz even ones" : " on a plane output");
}

/* Every fitted output against the tolerance asked for it (--tol, --tol-position,
 * --tol-direction; with --joint the combined position and direction RMS):
 * one line each, positions in um, directions in units of 1e-3. Returns how
 * many tolerances were missed (the term budget ran out first). */
static int tolerance_summary(const rtf_build_options *o, const rtf_model *m, const rtf_build_report *rep) {
  if (o->method == RTF_BUILD_DENSE) return 0;
  int asked = o->tol > 0;
  for (int k = 0; k < RTF_OUT_COUNT; k++) asked |= o->tol_out[k] > 0;
  if (!asked) return 0;
  int missed = 0;
  const double slack = 1 + 1e-9; /* the selection stops at the tolerance: rounding only */
  if (o->joint) {
    const int groups[2][3] = {{RTF_OUT_X, RTF_OUT_Y, RTF_OUT_Z}, {RTF_OUT_DX, RTF_OUT_DY, RTF_OUT_DZ}};
    for (int g = 0; g < 2; g++) {
      double tol = o->tol_out[groups[g][0]] > 0 ? o->tol_out[groups[g][0]] : o->tol, ss = 0;
      size_t terms = 0;
      for (int j = 0; j < 3; j++) {
        int k = groups[g][j];
        if (!m->wl[0].present[k]) continue;
        ss += rep->train_rms[k] * rep->train_rms[k];
        terms += rep->nterms[k];
      }
      if (!(tol > 0)) continue;
      int ok = sqrt(ss) <= tol * slack;
      missed += !ok;
      fprintf(stderr, "rtf fit: %s jointly: %zu terms, train RMS %.4g %s (tolerance %.4g): %s\n",
              g ? "directions" : "positions", terms, 1e3 * sqrt(ss), g ? "x 1e-3" : "um", 1e3 * tol,
              ok ? "met" : "MISSED");
    }
  } else {
    for (int k = 0; k < RTF_OUT_COUNT; k++) {
      if (!m->wl[0].present[k]) continue;
      double tol = o->tol_out[k] > 0 ? o->tol_out[k] : o->tol;
      int dir = k >= RTF_OUT_DX;
      if (!(tol > 0)) {
        fprintf(stderr, "rtf fit: out %s: %zu terms, train RMS %.4g %s (no tolerance asked)\n",
                rtf_output_name(k), rep->nterms[k], 1e3 * rep->train_rms[k], dir ? "x 1e-3" : "um");
        continue;
      }
      int ok = rep->train_rms[k] <= tol * slack;
      missed += !ok;
      fprintf(stderr, "rtf fit: out %s: %zu terms, train RMS %.4g %s (tolerance %.4g): %s\n",
              rtf_output_name(k), rep->nterms[k], 1e3 * rep->train_rms[k], dir ? "x 1e-3" : "um",
              1e3 * tol, ok ? "met" : "MISSED");
    }
  }
  if (missed)
    fprintf(stderr, "rtf fit: %d tolerance%s missed: the selection stopped first (at --terms %zu, or "
            "where the held-out error stopped improving); the model is written, but to meet %s "
            "raise --terms or --max-degree, or give --holdout-every 0\n", missed, missed > 1 ? "s" : "",
            o->terms, missed > 1 ? "them" : "it");
  return missed;
}

int rtf_cmd_fit(int argc, char **argv) {
  const char *cmd = "fit";
  rtf_recipe recipe;
  rtf_recipe_default(&recipe);
  rtf_build_options o;
  const char *bpath = NULL;
  int use_boundary = 1, raypass_given = 0;
  const char *outpath = NULL, *logpath = NULL, *name = NULL;
  const char *files[64];
  size_t nfiles = 0;
  int have_method = 0, bad = 0, progress = 0;
  double thick = NAN, inoff = NAN, outoff = NAN, wl = NAN;
  double refine[8];
  size_t nrefine = 0;
  /* A fit reads the surface its data end on from the data. */
  static const char *const not_here[] = {"--output-surface", "--output-sphere", NULL};
  /* Wide fields (outsurf.h, dirparam.h): applied over the recipe's options. */
  int surf_auto = 1, no_check = 0, dirparam = RTF_DIRPARAM_CARTESIAN;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v;
#define VAL(flag) ((v = cli_value(cmd, argc, argv, &i, flag, &bad)) != NULL)
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      /* The defaults are the library's, so the text cannot drift from them. */
      rtf_recipe d;
      rtf_recipe_default(&d);
      printf(usage, d.dictionary_degree, d.terms, d.holdout_every, rtf_raypass_method_id(d.raypass),
             d.raypass_distance_mm);
      return RTF_EXIT_OK;
    }
    have_method += cli_is(a, "--dense") || cli_is(a, "--sparse");
    /* --raypass auto is this command's default and no recipe word */
    if (cli_is(a, "--raypass") && i + 1 < argc && !strcmp(argv[i + 1], "auto") && !strchr(a, '=')) {
      raypass_given = 2;
      i++;
      continue;
    }
    if (!strcmp(a, "--raypass=auto")) {
      raypass_given = 2;
      continue;
    }
    raypass_given |= cli_is(a, "--raypass");
    int rf = cli_recipe_flag(cmd, argc, argv, &i, &recipe, not_here);
    if (rf < 0) return RTF_EXIT_USAGE;
    if (rf > 0) continue;
    if (cli_is(a, "--refine")) {
      if (!VAL("--refine")) return 2;
      if (cli_doubles(cmd, "--refine", v, refine, 8, &nrefine)) return 2;
      for (size_t k = 0; k < nrefine; k++)
        if (!(refine[k] > 0))
          return cli_usage_error(cmd, "--refine: distance %g must be positive", refine[k]);
    } else if (cli_is(a, "--output-surface")) {
      if (!VAL("--output-surface")) return 2;
      if (!strcmp(v, "auto")) surf_auto = 1;
      else if (!strcmp(v, "data")) surf_auto = 0;
      else return cli_usage_error(cmd, "--output-surface: '%s' is not auto or data (a fit reads the "
                                  "surface its data end on from the data)", v);
    } else if (cli_is(a, "--direction")) {
      if (!VAL("--direction")) return 2;
      rtf_error e;
      if (rtf_dirparam_parse(v, &dirparam, &e)) return cli_usage_error(cmd, "--direction: %s", e.msg);
    } else if (!strcmp(a, "--no-check")) {
      no_check = 1;
    } else if (cli_is(a, "--thickness")) {
      if (!VAL("--thickness") || cli_double(cmd, "--thickness", v, 1e-9, 1e9, &thick)) return 2;
    } else if (cli_is(a, "--input-offset")) {
      if (!VAL("--input-offset") || cli_double(cmd, "--input-offset", v, 0, 1e9, &inoff)) return 2;
    } else if (cli_is(a, "--output-offset")) {
      if (!VAL("--output-offset") || cli_double(cmd, "--output-offset", v, -1e9, 1e9, &outoff)) return 2;
    } else if (cli_is(a, "--wavelength")) {
      if (!VAL("--wavelength") || cli_double(cmd, "--wavelength", v, 100, 10000, &wl)) return 2;
    } else if (cli_is(a, "--name")) {
      if (!VAL("--name")) return 2;
      name = v;
    } else if (cli_is(a, "--log")) {
      if (!VAL("--log")) return 2;
      logpath = v;
    } else if (cli_is(a, "--boundary")) {
      if (!VAL("--boundary")) return 2;
      bpath = v;
    } else if (!strcmp(a, "--no-boundary")) {
      use_boundary = 0;
    } else if (!strcmp(a, "--progress")) {
      progress = 1;
    } else if (!strcmp(a, "-o") || cli_is(a, "--output")) {
      if (!VAL(a)) return 2;
      outpath = v;
    } else if (a[0] == '-' && a[1]) {
      return cli_usage_error(cmd, "unknown option '%s' (see 'rtf fit --help')", a);
    } else {
      if (nfiles == sizeof files / sizeof *files) return cli_usage_error(cmd, "too many data sets");
      files[nfiles++] = a;
    }
#undef VAL
    if (bad) return RTF_EXIT_USAGE;
  }
  if (!nfiles) return cli_usage_error(cmd, "no ray data set given");
  if (have_method != 1) return cli_usage_error(cmd, "give exactly one of --dense DEG or --sparse ols|omp");
  if (!outpath) return cli_usage_error(cmd, "no output file (-o MODEL.json)");
  if (cli_output_ok(cmd, "-o", outpath) || cli_output_ok(cmd, "--log", logpath)) return RTF_EXIT_FAIL;
  if (recipe.joint && !(recipe.sparse && (recipe.tol_position_um > 0 || recipe.tol_direction_mrad > 0)))
    return cli_usage_error(cmd, "--joint needs --sparse and --tol-position or --tol-direction");
  if (recipe.prune > 0 && !(recipe.sparse && (recipe.tol_position_um > 0 || recipe.tol_direction_mrad > 0)))
    return cli_usage_error(cmd, "--prune needs --sparse and --tol-position or --tol-direction");
  {
    rtf_error e;
    if (rtf_recipe_check(&recipe, &e)) return cli_usage_error(cmd, "%s", e.msg);
  }
  rtf_recipe_build_options(&recipe, &o);
  if (!raypass_given || raypass_given == 2) o.raypass = &rtf_raypass_auto;
  for (size_t k = 0; k < nrefine; k++) o.refine_distances[k] = refine[k];
  o.nrefine = nrefine;
  o.output_auto = surf_auto;
  o.check_fit = !no_check;
  o.dirparam = dirparam;
  if (!isnan(wl) && nfiles > 1)
    return cli_usage_error(cmd, "--wavelength applies to one data set; %zu given", nfiles);
  rtf_error err;
  rtf_raydata *sets[64] = {0};
  rtf_boundary *bd = NULL;
  char *side = NULL;
  int rc = RTF_EXIT_OK;
  for (size_t i = 0; i < nfiles; i++) {
    if (rtf_raydata_load(files[i], &sets[i], &err)) {
      rc = cli_fail(cmd, &err);
      goto done;
    }
    rtf_raydata *d = sets[i];
    if (!isnan(thick)) d->thickness_mm = thick;
    if (!isnan(inoff)) d->planeoffsetinput_mm = inoff;
    if (!isnan(outoff)) d->planeoffsetoutput_mm = outoff;
    if (!isnan(wl)) d->wavelength_nm = wl;
    if (name && rtf_raydata_set_name(d, name, &err)) {
      rc = cli_fail(cmd, &err);
      goto done;
    }
    size_t np = rtf_raydata_count_pass(d);
    fprintf(stderr, "rtf fit: %s: %zu rays, %zu pass, %zu field heights\n", files[i], d->n, np,
            d->nheights);
    /* The ray-pass plane sits a fixed distance from the input plane (17 mm in
     * the paper); for a lens whose field is far smaller the plane lies far
     * outside it and the pass regions become long and thin: say so. */
    double hmax = 0;
    for (size_t k = 0; k < d->n; k++) hmax = fmax(hmax, hypot(d->in.ox[k], d->in.oy[k]));
    if (o.raypass && hmax > 0 && o.raypass_distance > 20 * hmax)
      fprintf(stderr,
              "rtf fit: warning: the ray-pass plane (%g mm) is %.0f times the largest field "
              "height (%g mm); consider --raypass-distance near %g\n",
              o.raypass_distance, o.raypass_distance / hmax, hmax, 2 * hmax);
  }
  note_parity_degree(&o, o.fit_z >= 0 ? o.fit_z : sets[0]->output != RTF_RAYDATA_PLANE);
  /* The first data set's boundary: given, or beside it. */
  if (use_boundary && o.raypass) {
    if (!bpath && (side = malloc(strlen(files[0]) + 10))) {
      strcpy(side, files[0]);
      strcat(side, ".boundary");
      FILE *f = fopen(side, "r");
      if (f) fclose(f), bpath = side;
    }
    if (bpath) {
      int bst = rtf_boundary_load(bpath, &bd, &err);
      if (!bst) bst = rtf_boundary_check(bd, sets[0], &err);
      if (bst) {
        rtf_error_prefix(&err, bst, "%s", bpath);
        rc = cli_fail(cmd, &err);
        goto done;
      }
      fprintf(stderr, "rtf fit: %s: %zu boundary points over %zu heights (%s)\n", bpath, bd->n, bd->nheights,
              bd->traced ? "bisected through the lens" : "estimated");
      o.boundary = bd;
    }
  }
  steplog log = {0};
  if (o.method != RTF_BUILD_DENSE && cli_progress_wanted(progress)) {
    log.progress = 1;
    log.budget = o.terms;
    o.on_step = on_step;
    o.user = &log;
  }
  if (logpath) {
    if (!(log.fp = fopen(logpath, "w"))) {
      rtf_error_set(&err, RTF_EIO, "%s: cannot create", logpath);
      rc = cli_fail(cmd, &err);
      goto done;
    }
    cli_csv_header(log.fp, argc, argv);
    fprintf(log.fp, "wavelength_index,output,nterms,termr,termdx,termdy,train_rms,heldout_rms\n");
    o.on_step = on_step;
    o.user = &log;
  }
  rtf_model *m;
  rtf_build_report rep;
  int st = rtf_build_model((const rtf_raydata *const *)sets, nfiles, &o, &m, &rep, &err);
  if (log.shown) fputc('\n', stderr);
  if (log.fp) fclose(log.fp);
  if (st) {
    rc = cli_fail(cmd, &err);
    goto done;
  }
  fprintf(stderr, "rtf fit: output surface: %s%s\n", rep.surface.reason,
          rep.surface.changed ? ", chosen automatically (--output-surface data keeps the data's)" : "");
  if (rtf_model_save(m, outpath, &err)) rc = cli_fail(cmd, &err);
  else {
    fprintf(stderr, "rtf fit: %s: %zu rays fitted in %.2f s; terms", outpath, rep.rays_used,
            rep.seconds);
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if (m->wl[0].present[k]) fprintf(stderr, " %s %zu", rtf_output_name(k), rep.nterms[k]);
    fprintf(stderr, "; train RMS");
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if (m->wl[0].present[k])
        fprintf(stderr, " %s %.3g %s", rtf_output_name(k), 1e3 * rep.train_rms[k],
                k >= RTF_OUT_DX ? "(x 1e-3)" : "um");
    fprintf(stderr, " (x, y %.2g of the landing spread, %.2g of the field); condition <= %.3g\n",
            rep.position_ratio, rep.field_ratio, rep.cond_max);
    fprintf(stderr, "rtf fit: direction (training rays): %s %.4g mrad RMS, %.4g max; the file's "
            "dx, dy (dz) as pbrt-v4 reads them %.4g mrad RMS, %.4g max\n",
            rtf_dirparam_name(o.dirparam), rep.dir_mrad_rms, rep.dir_mrad_max, rep.pbrt_mrad_rms,
            rep.pbrt_mrad_max);
    if (tolerance_summary(&o, m, &rep)) rc = RTF_EXIT_FAIL;
    if (o.nrefine)
      fprintf(stderr, "rtf fit: refined: RMS landing error %.4g -> %.4g um on training heights, "
              "%.4g -> %.4g um on held-out heights\n", rep.refine_before_um, rep.refine_after_um,
              rep.refine_heldout_before_um, rep.refine_heldout_after_um);
    cli_print_raypass_auto(stderr, cmd, m);
  }
  rtf_model_free(m);
done:
  for (size_t i = 0; i < nfiles; i++) rtf_raydata_free(sets[i]);
  rtf_boundary_free(bd);
  free(side);
  return rc;
}
