/* rtf_fit.c: `rtf fit`: ray data sets in, an RTF model (pbrt-v4 JSON) out. */
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "build.h"
#include "cli.h"
#include "rtf.h"

static const char *usage =
    "usage: rtf fit RAYS... (--dense DEG | --sparse ols|omp [--terms K] [--tol E]\n"
    "               [--max-degree D]) [options] -o MODEL.json\n\n"
    "Fit a ray transfer function to ray data sets (one per wavelength; text or\n"
    "binary, as `rtf trace` writes them or a Zemax macro exports them). Only the\n"
    "data are read, never a lens. Each passing ray is rotated so that its origin\n"
    "lies on +y, mirrored to a symmetric domain, and fitted in scaled monomials;\n"
    "the file holds plain monomials as pbrt-v4's raytransfer camera reads them.\n\n"
    "  --dense DEG          all monomials of total degree <= DEG (1..30)\n"
    "  --sparse ols|omp     greedy selection per output: orthogonal least squares\n"
    "                       or orthogonal matching pursuit, from a dictionary of\n"
    "                       degree --max-degree (default 15), up to --terms K per\n"
    "                       output (default 60), stopping early at training RMS\n"
    "                       --tol E (output units) or when the error on held-out\n"
    "                       field heights stops improving\n"
    "  --tol-position UM    stop out x, y, z at this training RMS (um), and\n"
    "  --tol-direction U    out dx, dy, dz at this one (1e-3 direction units):\n"
    "                       each output gets only the terms it needs\n"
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
    "                       (default 5; 0 = none)\n"
    "  --refine MM,...      after the fit, polish the coefficients with Ceres so that\n"
    "                       rays land right on planes at these object distances (from\n"
    "                       the scene-side vertex); reports the gain on held-out heights\n"
    "  --no-parity          use every monomial, not only those the lens's\n"
    "                       symmetries allow\n"
    "  --basis monomial|legendre   basis of a dense fit (default monomial)\n"
    "  --raypass auto|minimalellipse|circles|nnmask|radial|none   ray-pass function\n"
    "                       (default auto: ellipses, circles and radial are each\n"
    "                       fitted and the one misclassifying fewest held-out rays is\n"
    "                       kept; the choice and the runners-up go into the file's\n"
    "                       provenance)\n"
    "  --boundary FILE      pupil boundary of the (first) data set (rtf trace writes\n"
    "                       DATA.boundary, read by default when it exists): ray-pass\n"
    "                       functions follow it instead of the hull of the passing\n"
    "                       rays; without one, radial estimates it from the samples\n"
    "  --no-boundary        ignore DATA.boundary\n"
    "  --raypass-distance MM  ray-pass plane from the input plane (default 17)\n"
    "  --thickness MM, --input-offset MM, --output-offset MM, --wavelength NM\n"
    "                       metadata a bare Zemax dump lacks (override the file's)\n"
    "  --name NAME          model name (default: the lens name in the data)\n"
    "  --log FILE           write every selection step as CSV\n"
    "  -o MODEL.json        output file (written atomically)\n";

typedef struct steplog {
  FILE *fp;
} steplog;

static void on_step(void *user, size_t wi, int output, const rtf_select_info *info) {
  steplog *l = user;
  if (!l->fp || info->stop != RTF_SELECT_CONTINUE) return;
  fprintf(l->fp, "%zu,%s,%zu,%d,%d,%d,%.9g,%.9g\n", wi, rtf_output_name(output), info->nterms,
          info->a, info->b, info->c, info->train_rms, info->heldout_rms);
}

int rtf_cmd_fit(int argc, char **argv) {
  const char *cmd = "fit";
  rtf_build_options o;
  rtf_build_options_default(&o);
  o.raypass = &rtf_raypass_auto;
  const char *bpath = NULL;
  int use_boundary = 1;
  const char *outpath = NULL, *logpath = NULL, *name = NULL;
  const char *files[64];
  size_t nfiles = 0;
  int have_method = 0, bad = 0;
  double thick = NAN, inoff = NAN, outoff = NAN, wl = NAN;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v;
    unsigned long u;
#define VAL(flag) ((v = cli_value(cmd, argc, argv, &i, flag, &bad)) != NULL)
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      fputs(usage, stdout);
      return RTF_EXIT_OK;
    } else if (cli_is(a, "--dense")) {
      if (!VAL("--dense") || cli_ulong(cmd, "--dense", v, 1, RTF_POLY_MAX_DEGREE, &u)) return 2;
      o.method = RTF_BUILD_DENSE;
      o.degree = (int)u;
      have_method++;
    } else if (cli_is(a, "--sparse")) {
      if (!VAL("--sparse")) return 2;
      if (!strcmp(v, "ols")) o.method = RTF_BUILD_SPARSE_OLS;
      else if (!strcmp(v, "omp")) o.method = RTF_BUILD_SPARSE_OMP;
      else return cli_usage_error(cmd, "--sparse: '%s' is not ols or omp", v);
      have_method++;
    } else if (cli_is(a, "--terms")) {
      if (!VAL("--terms") || cli_ulong(cmd, "--terms", v, 1, 100000, &u)) return 2;
      o.terms = u;
    } else if (cli_is(a, "--max-degree")) {
      if (!VAL("--max-degree") || cli_ulong(cmd, "--max-degree", v, 1, RTF_POLY_MAX_DEGREE, &u)) return 2;
      o.max_degree = (int)u;
    } else if (cli_is(a, "--tol")) {
      if (!VAL("--tol") || cli_double(cmd, "--tol", v, 0, 1e9, &o.tol)) return 2;
    } else if (cli_is(a, "--tol-position")) {
      double t;
      if (!VAL("--tol-position") || cli_double(cmd, "--tol-position", v, 0, 1e9, &t)) return 2;
      o.tol_out[RTF_OUT_X] = o.tol_out[RTF_OUT_Y] = o.tol_out[RTF_OUT_Z] = t * 1e-3;
    } else if (cli_is(a, "--tol-direction")) {
      double t;
      if (!VAL("--tol-direction") || cli_double(cmd, "--tol-direction", v, 0, 1e9, &t)) return 2;
      o.tol_out[RTF_OUT_DX] = o.tol_out[RTF_OUT_DY] = o.tol_out[RTF_OUT_DZ] = t * 1e-3;
    } else if (!strcmp(a, "--joint")) {
      o.joint = 1;
    } else if (cli_is(a, "--prune")) {
      if (!VAL("--prune") || cli_double(cmd, "--prune", v, 1e-6, 0.999999, &o.prune)) return 2;
    } else if (cli_is(a, "--holdout-every")) {
      if (!VAL("--holdout-every") || cli_ulong(cmd, "--holdout-every", v, 0, 1000000, &u)) return 2;
      if (u == 1) return cli_usage_error(cmd, "--holdout-every 1 would hold out every height");
      o.holdout_every = u;
    } else if (cli_is(a, "--refine")) {
      if (!VAL("--refine")) return 2;
      size_t nd;
      if (cli_doubles(cmd, "--refine", v, o.refine_distances, 8, &nd)) return 2;
      for (size_t k = 0; k < nd; k++)
        if (!(o.refine_distances[k] > 0))
          return cli_usage_error(cmd, "--refine: distance %g must be positive", o.refine_distances[k]);
      o.nrefine = nd;
    } else if (!strcmp(a, "--no-parity")) {
      o.parity = 0;
    } else if (cli_is(a, "--basis")) {
      if (!VAL("--basis")) return 2;
      if (!strcmp(v, "monomial")) o.basis = RTF_BASIS_MONOMIAL;
      else if (!strcmp(v, "legendre")) o.basis = RTF_BASIS_LEGENDRE;
      else return cli_usage_error(cmd, "--basis: '%s' is not monomial or legendre", v);
    } else if (cli_is(a, "--raypass")) {
      if (!VAL("--raypass")) return 2;
      if (!strcmp(v, "minimalellipse") || !strcmp(v, "ellipse")) o.raypass = &rtf_raypass_ellipse;
      else if (!strcmp(v, "circles")) o.raypass = &rtf_raypass_circles;
      else if (!strcmp(v, "nnmask")) o.raypass = &rtf_raypass_nnmask;
      else if (!strcmp(v, "radial")) o.raypass = &rtf_raypass_radial;
      else if (!strcmp(v, "auto")) o.raypass = &rtf_raypass_auto;
      else if (!strcmp(v, "none")) o.raypass = NULL;
      else return cli_usage_error(cmd, "--raypass: '%s' is not minimalellipse, circles, nnmask, radial, auto or none", v);
    } else if (cli_is(a, "--raypass-distance")) {
      if (!VAL("--raypass-distance") ||
          cli_double(cmd, "--raypass-distance", v, 1e-6, 1e6, &o.raypass_distance)) return 2;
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
  if (o.joint && (o.method == RTF_BUILD_DENSE || !(o.tol_out[RTF_OUT_X] > 0 || o.tol_out[RTF_OUT_DX] > 0)))
    return cli_usage_error(cmd, "--joint needs --sparse and --tol-position or --tol-direction");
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
      fprintf(stderr, "rtf fit: %s: %zu boundary points (%s)\n", bpath, bd->n,
              bd->traced ? "bisected through the lens" : "estimated");
      o.boundary = bd;
    }
  }
  steplog log = {0};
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
  if (log.fp) fclose(log.fp);
  if (st) {
    rc = cli_fail(cmd, &err);
    goto done;
  }
  if (rtf_model_save(m, outpath, &err)) rc = cli_fail(cmd, &err);
  else {
    fprintf(stderr, "rtf fit: %s: %zu rays fitted in %.2f s; terms", outpath, rep.rays_used,
            rep.seconds);
    for (int k = 0; k < RTF_OUT_COUNT; k++)
      if (m->wl[0].present[k]) fprintf(stderr, " %s %zu", rtf_output_name(k), rep.nterms[k]);
    fprintf(stderr, "; train RMS x %.3g um, y %.3g um; condition <= %.3g\n",
            1e3 * rep.train_rms[RTF_OUT_X], 1e3 * rep.train_rms[RTF_OUT_Y], rep.cond_max);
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
