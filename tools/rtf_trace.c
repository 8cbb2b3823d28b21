/* rtf_trace.c: `rtf trace`: sample a lens with the exact tracer on the paper's
 * plan and write the ray data set (Zemax-macro text or binary). A thin layer
 * over rtf_raydata_generate. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cli.h"
#include "cli_out.h"
#include "cli_warn.h"
#include "rtf.h"

static const char *usage =
    "usage: rtf trace LENS [-o FILE] [options]\n\n"
    "Trace a ray data set through LENS with the exact sequential tracer, on the\n"
    "paper's sampling plan: field heights along +y on the input plane from 0 to a\n"
    "maximum height, and at each a polar grid over the pupil (the centre ray, then\n"
    "ring k with ANGLE_FACTOR * k rays) laid on an ellipse, in the plane of\n"
    "tangents (dx/dz, dy/dz), that holds every passing ray with a margin. The\n"
    "defaults (51 heights, 30 rings, factor 18) give 426,921 rays.\n\n"
    "LENS is a path (ISET lens JSON or pbrt .dat) or a short name (dgauss28deg).\n\n"
    "  -o FILE               output file ('-' or none: standard output); written\n"
    "                        atomically\n"
    "  --format text|bin     Zemax-macro text (default; '#' metadata lines, then\n"
    "                        'Count x y z dx dy dz x' y' z' dx' dy' dz' err', 14 fields\n"
    "                        per passing ray, 13 per vignetted one) or the compact\n"
    "                        binary format (default when FILE ends in .bin)\n"
    "  --heights N           field heights (default 51)\n"
    "  --rings N             pupil rings around the centre ray (default 30)\n"
    "  --angle-factor N      rays on ring k = N * k (default 18)\n"
    "  --max-height MM       largest field height on the input plane (default: the\n"
    "                        largest height at which any ray passes, by bisection)\n"
    "  --margin F            widen each height's pupil ellipse by this fraction\n"
    "                        beyond the passing region found (default 0.05)\n"
    "  --sensor-mm W,H       only the rays a W x H mm sensor (centred on the axis)\n"
    "                        sends: at each height the pupil is searched among the\n"
    "                        rays from film points within its half-diagonal (then\n"
    "                        widened by the margin), and the default --max-height is\n"
    "                        the largest height such rays pass at; recorded in the\n"
    "                        file's plan (what rtf choose fits: a lens may pass\n"
    "                        steeper rays that no film point sends, near grazing or\n"
    "                        total internal reflection, whose map no polynomial\n"
    "                        follows)\n"
    "  --film-distance MM    film to the sensor-side vertex with --sensor-mm\n"
    "                        (default: focused at 1000 mm from the scene-side vertex)\n"
    "  --input-offset MM     input plane this far in front of the sensor-side vertex,\n"
    "                        toward the film (planeoffsetinput, default 0)\n"
    "  --output-offset MM    output plane this far beyond the scene-side vertex\n"
    "                        (planeoffsetoutput, default 0)\n"
    "  --output-surface auto|plane|front|sphere:R[,C]  where the rays end: auto\n"
    "                        (default) takes the output plane unless the widest ray\n"
    "                        leaves more than 60 deg from the axis (a coarse trial\n"
    "                        trace tells), then front, and says so; plane: the output\n"
    "                        plane; front: the scene-side lens surface itself (the\n"
    "                        paper's choice for its wide-angle lens); or a sphere of\n"
    "                        radius R mm centred on the axis C mm from the scene-side\n"
    "                        vertex (default C = 0), for lenses whose rays would miss\n"
    "                        any plane (--output-sphere R[,C]: the old spelling)\n"
    "  --wavelength NM       wavelength (default 550)\n"
    "  --noise-um SIGMA      add Gaussian noise of standard deviation SIGMA um to the\n"
    "                        output x and y of every passing ray, as measurement\n"
    "                        noise would (directions and inputs stay exact; default 0)\n"
    "  --seed N              seed of that noise (default 1): the same seed gives the\n"
    "                        same data set\n"
    "  --no-boundary         do not write FILE.boundary: by default the pass/fail\n"
    "                        boundary of the pupil is bisected through the lens at\n"
    "                        every field height (65 directions, to 1e-5 of the\n"
    "                        pupil radius) and written beside the data set as\n"
    "                        FILE.boundary (text, lib/boundary.h), which rtf fit\n"
    "                        reads; the data set itself is unchanged\n"
    "  --progress            show progress on stderr even when it is not a terminal\n"
    "  -v, --verbose         print a summary (rays, passing rays, max height, time)\n\n"
    "Positions in the file: input z from the sensor-side vertex (-planeoffsetinput on\n"
    "the input plane), output z from the scene-side vertex.\n";

static void show_progress(void *user, size_t done, size_t total) {
  (void)user;
  fprintf(stderr, "\rrtf trace: %s %3zu%%", done * 2 <= total ? "finding pupils" : "tracing       ",
          100 * done / total);
  if (done == total) fputc('\n', stderr);
  fflush(stderr);
}

static int ends_with(const char *s, const char *tail) {
  size_t n = strlen(s), k = strlen(tail);
  return n >= k && !strcmp(s + n - k, tail);
}

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

int rtf_cmd_trace(int argc, char **argv) {
  const char *cmd = "trace";
  const char *lensname = NULL, *outpath = "-", *format = NULL;
  double wl = RTF_LENS_REF_WAVELENGTH_NM, film = NAN;
  int bad = 0, progress = 0, verbose = 0, have_sphere = 0, have_surface = 0, surface_auto = 1, boundary = 1;
  double noise_um = 0;
  unsigned long seed = 1;
  rtf_raydata_plan plan;
  rtf_raydata_plan_default(&plan);
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v;
    unsigned long u;
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      fputs(usage, stdout);
      return RTF_EXIT_OK;
    } else if (!strcmp(a, "-o") || cli_is(a, "--output")) {
      if (!(v = cli_value(cmd, argc, argv, &i, a[1] == 'o' ? "-o" : "--output", &bad)))
        return RTF_EXIT_USAGE;
      outpath = v;
    } else if (cli_is(a, "--format")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--format", &bad))) return RTF_EXIT_USAGE;
      if (strcmp(v, "text") && strcmp(v, "bin"))
        return cli_usage_error(cmd, "--format: '%s' is not 'text' or 'bin'", v);
      format = v;
    } else if (cli_is(a, "--heights")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--heights", &bad)) ||
          cli_ulong(cmd, "--heights", v, 1, 100000, &u))
        return RTF_EXIT_USAGE;
      plan.heights = u;
    } else if (cli_is(a, "--rings")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--rings", &bad)) ||
          cli_ulong(cmd, "--rings", v, 0, 10000, &u))
        return RTF_EXIT_USAGE;
      plan.rings = u;
    } else if (cli_is(a, "--angle-factor")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--angle-factor", &bad)) ||
          cli_ulong(cmd, "--angle-factor", v, 1, 10000, &u))
        return RTF_EXIT_USAGE;
      plan.angle_factor = u;
    } else if (cli_is(a, "--max-height")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--max-height", &bad)) ||
          cli_double(cmd, "--max-height", v, 1e-6, 1e6, &plan.max_height_mm))
        return RTF_EXIT_USAGE;
    } else if (cli_is(a, "--sensor-mm")) {
      double sz[2];
      size_t ns = 0;
      if (!(v = cli_value(cmd, argc, argv, &i, "--sensor-mm", &bad)) || cli_doubles(cmd, "--sensor-mm", v, sz, 2, &ns))
        return RTF_EXIT_USAGE;
      if (ns != 2 || !(sz[0] > 0) || !(sz[1] > 0))
        return cli_usage_error(cmd, "--sensor-mm: '%s' must be two positive sizes W,H", v);
      plan.film_radius_mm = 0.5 * hypot(sz[0], sz[1]);
    } else if (cli_is(a, "--film-distance")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--film-distance", &bad)) ||
          cli_double(cmd, "--film-distance", v, 1e-6, 1e9, &film))
        return RTF_EXIT_USAGE;
    } else if (cli_is(a, "--margin")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--margin", &bad)) ||
          cli_double(cmd, "--margin", v, 0, 10, &plan.margin))
        return RTF_EXIT_USAGE;
    } else if (cli_is(a, "--input-offset")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--input-offset", &bad)) ||
          cli_double(cmd, "--input-offset", v, 0, 1e6, &plan.input_offset_mm))
        return RTF_EXIT_USAGE;
    } else if (cli_is(a, "--output-offset")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--output-offset", &bad)) ||
          cli_double(cmd, "--output-offset", v, -1e6, 1e6, &plan.output_offset_mm))
        return RTF_EXIT_USAGE;
    } else if (cli_is(a, "--output-sphere")) {
      cli_alias_note(cmd, "--output-sphere R[,C]", "--output-surface sphere:R[,C]");
      double rc[2];
      size_t k;
      if (!(v = cli_value(cmd, argc, argv, &i, "--output-sphere", &bad)) ||
          cli_doubles(cmd, "--output-sphere", v, rc, 2, &k))
        return RTF_EXIT_USAGE;
      if (!(rc[0] > 0)) return cli_usage_error(cmd, "--output-sphere: radius %g must be > 0", rc[0]);
      plan.output = RTF_RAYDATA_SPHERE;
      plan.sphere_radius_mm = rc[0];
      plan.sphere_centre_mm = k > 1 ? rc[1] : 0;
      have_sphere = 1;
    } else if (cli_is(a, "--output-surface")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--output-surface", &bad))) return RTF_EXIT_USAGE;
      surface_auto = !strcmp(v, "auto");
      if (!surface_auto) {
        /* The recipe's spelling, so that trace, sweep and choose read it alike. */
        rtf_recipe rs;
        rtf_recipe_default(&rs);
        rtf_error e;
        if (rtf_recipe_set(&rs, "output-surface", v, &e)) return cli_usage_error(cmd, "--%s", e.msg);
        rtf_recipe_plan(&rs, &plan);
      }
      have_surface = 1;
    } else if (cli_is(a, "--wavelength")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--wavelength", &bad)) ||
          cli_double(cmd, "--wavelength", v, 100, 10000, &wl))
        return RTF_EXIT_USAGE;
    } else if (cli_is(a, "--noise-um")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--noise-um", &bad)) ||
          cli_double(cmd, "--noise-um", v, 0, 1e6, &noise_um))
        return RTF_EXIT_USAGE;
    } else if (cli_is(a, "--seed")) {
      if (!(v = cli_value(cmd, argc, argv, &i, "--seed", &bad)) ||
          cli_ulong(cmd, "--seed", v, 0, (unsigned long)-1, &seed))
        return RTF_EXIT_USAGE;
    } else if (!strcmp(a, "--progress")) {
      progress = 1;
    } else if (!strcmp(a, "--no-boundary")) {
      boundary = 0;
    } else if (!strcmp(a, "-v") || !strcmp(a, "--verbose")) {
      verbose = 1;
    } else if (a[0] == '-' && a[1]) {
      return cli_usage_error(cmd, "unknown option '%s' (see 'rtf trace --help')", a);
    } else if (lensname) {
      return cli_usage_error(cmd, "one lens only ('%s' and '%s')", lensname, a);
    } else {
      lensname = a;
    }
  }
  if (!lensname) return cli_usage_error(cmd, "no lens given (see 'rtf trace --help')");
  if (have_sphere && have_surface)
    return cli_usage_error(cmd, "--output-sphere and --output-surface exclude each other");
  if (!isnan(film) && !(plan.film_radius_mm > 0)) return cli_usage_error(cmd, "--film-distance needs --sensor-mm");
  int binary = format ? !strcmp(format, "bin") : ends_with(outpath, ".bin");
  if (cli_output_ok(cmd, "-o", outpath)) return RTF_EXIT_FAIL;

  rtf_error err;
  rtf_lens *L = NULL;
  rtf_tracer *tr = NULL;
  rtf_raydata *rd = NULL;
  if (rtf_lens_load(lensname, &L, &err) || rtf_tracer_new(L, wl, NULL, &tr, &err)) {
    rtf_lens_free(L);
    return cli_fail(cmd, &err);
  }
  cli_lens_warnings(cmd, L);
  if (plan.film_radius_mm > 0) {
    plan.film_distance_mm = film;
    if (isnan(film) && rtf_lens_focus(L, wl, 1000, &plan.film_distance_mm, &err)) {
      rtf_tracer_free(tr);
      rtf_lens_free(L);
      return cli_fail(cmd, &err);
    }
  }
  if (!have_sphere && cli_output_surface_resolve(cmd, L, wl, surface_auto, &plan)) {
    rtf_tracer_free(tr);
    rtf_lens_free(L);
    return RTF_EXIT_FAIL;
  }
  if (cli_progress_wanted(progress)) plan.progress = show_progress;
  double t0 = now();
  int st = rtf_raydata_generate(tr, &plan, &rd, &err);
  double t1 = now();
  if (st == RTF_OK && noise_um > 0) {
    /* One stream, rays in file order: the noise depends on the seed and the
     * plan only. */
    rtf_rng g;
    rtf_rng_seed(&g, seed, 0);
    for (size_t k = 0; k < rd->n; k++) {
      if (!rd->pass[k]) continue;
      rd->out.ox[k] += 1e-3 * noise_um * rtf_rng_normal(&g);
      rd->out.oy[k] += 1e-3 * noise_um * rtf_rng_normal(&g);
    }
  }
  if (st == RTF_OK)
    st = binary ? rtf_raydata_write_bin(rd, outpath, &err) : rtf_raydata_write_text(rd, outpath, &err);
  /* The boundary beside the data set (not for standard output: no name). */
  if (st == RTF_OK && boundary && strcmp(outpath, "-")) {
    rtf_boundary *b = NULL;
    size_t len = strlen(outpath);
    char *bpath = malloc(len + 10);
    if (!bpath) st = rtf_error_set(&err, RTF_ENOMEM, "out of memory");
    else {
      memcpy(bpath, outpath, len);
      memcpy(bpath + len, ".boundary", 10);
      st = rtf_boundary_trace(tr, rd, NULL, &b, &err);
      if (!st) st = rtf_boundary_save(b, bpath, &err);
      if (!st && verbose)
        fprintf(stderr, "rtf trace: %s: %zu boundary points over %zu heights (%zu between the data set's)%s\n", bpath,
                b->n, b->nheights, b->refined,
                b->nonstar ? " (some directions pass again beyond the boundary: not star-shaped)" : "");
    }
    rtf_boundary_free(b);
    free(bpath);
  }
  double t2 = now();
  if (st == RTF_OK && verbose)
    fprintf(stderr,
            "rtf trace: %s: %zu rays (%zu pass) over %zu heights to %.6g mm; traced in %.2f s, "
            "written in %.2f s\n",
            L->name, rd->n, rtf_raydata_count_pass(rd), rd->nheights, rd->plan.max_height_mm,
            t1 - t0, t2 - t1);
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  return st == RTF_OK ? RTF_EXIT_OK : cli_fail(cmd, &err);
}
