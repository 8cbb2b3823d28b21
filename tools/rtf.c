/* rtf.c: the rtf command: dispatches to one subcommand per file in tools/. */
#include <stdio.h>
#include <string.h>

#include "cli.h"
#include "recipe.h"
#include "registry.h"
#include "rtf.h"
#include "config.h"

#define RTF_COMMAND(word, fn, summary) int fn(int argc, char **argv);
#include "commands.h"
#undef RTF_COMMAND

static const struct {
  const char *word;
  rtf_cmd_fn fn;
  const char *summary;
} commands[] = {
#define RTF_COMMAND(word, fn, summary) {word, fn, summary},
#include "commands.h"
#undef RTF_COMMAND
};

/* The words every command shares, each with one meaning and one unit:
 * documented here once, parsed by the same code (cli.c, recipe.c). */
static const char vocabulary[] =
    "Shared flags: the same meaning and unit in every command that takes them\n"
    "(commands in brackets):\n"
    "  --output-surface S    where data-set rays end: plane, front (the scene-side\n"
    "                        lens surface) or sphere:R[,C] (radius R mm, centre C mm\n"
    "                        beyond the scene-side vertex, default 0)\n"
    "                        [trace sweep choose]\n"
    "  --eval-rays N         held-out rays a model is judged on [eval sweep choose]\n"
    "  --distances MM[,MM]   object distances from the scene-side vertex toward the\n"
    "                        scene, mm [esf (one) sweep choose]\n"
    "  --film-distance MM    film to the sensor-side vertex, mm\n"
    "                        [esf relillum sweep choose render]\n"
    "  --tol-position UM     training RMS to stop out x, y, z at, um\n"
    "                        [fit sweep choose]\n"
    "  --tol-direction MRAD  training RMS to stop out dx, dy, dz at, mrad (1e-3 of a\n"
    "                        direction cosine) [fit sweep choose]\n"
    "  --tol-pixels PX       largest error on a sensor, pixels; only where a pixel\n"
    "                        pitch is given [choose]\n"
    "  --pixel-um UM         pixel pitch (side), um [esf choose]\n"
    "  --rays-per-pixel N    ESF rays per pixel, default %zu [esf sweep (--quick %zu)\n"
    "                        choose (starts at %zu and raises it fourfold until the\n"
    "                        exact ESF is steady to a quarter of its tolerance)]\n"
    "  --esf-points N        positions across an ESF [sweep choose]\n"
    "  --ri-grid N           relative-illumination pupil grid, points across,\n"
    "                        default %zu [relillum sweep (--quick %zu)]\n"
    "  --heights N, --rings N   data-set plan: field heights, pupil rings\n"
    "                        [trace sweep choose]\n"
    "  --seed N              seed of every random choice, default 1 [all that sample]\n"
    "  --compile             a loaded model's polynomials compiled as generated C\n"
    "                        (also RTF_COMPILE=1; compiler $RTF_CC, $CC or cc; cache\n"
    "                        $RTF_CACHE_DIR, $XDG_CACHE_HOME/raytransfer or\n"
    "                        ~/.cache/raytransfer); the built-in evaluator, said on\n"
    "                        stderr, where none works [eval esf relillum render]\n"
    "  --job N               sweep job number, from 0 as in --list-jobs, jobs/NNN.csv\n"
    "                        and the progress lines [sweep]\n\n"
    "Recipe flags: which model (fit; sweep and choose take lists for --dense,\n"
    "--sparse, --terms and --raypass and share the rest across their models):\n"
    "  --dense DEG             all monomials up to total degree DEG (1..30)\n"
    "  --sparse SELECTOR       greedy selection per output:\n"
    "%s"
    "  --max-degree D          dictionary degree of a sparse fit (default %d)\n"
    "  --terms K               term budget per output (default %zu)\n"
    "  --tol-position, --tol-direction   as above; --prune F, --joint: see rtf fit\n"
    "  --holdout-every K       held-out field heights in sparse selection (default %zu)\n"
    "  --no-parity             every monomial, not only the symmetry-allowed ones\n"
    "  --basis B               monomial (default) or legendre (dense only)\n"
    "  --raypass NAME|none     ray-pass function (default %s):\n"
    "%s"
    "  --raypass-distance MM   ray-pass plane from the input plane, mm (default %g)\n"
    "Models record their recipe as text (\"recipe\" in the raytransfer key; sweep.conf\n"
    "lists each job's), e.g. \"sparse=ols max-degree=15 terms=40 ... raypass=circles\".\n\n"
    "Old spellings still work and say what replaces them: --tol E (fit: both\n"
    "tolerances at 1000 E), --output-sphere R[,C] (trace), --rays (eval),\n"
    "--object-distance (esf), --grid (relillum), --tolerance (choose).\n";

/* The vocabulary's defaults, from the library's own definitions (esf.h,
 * relillum.h, sweep.h, choose.h), so that the text cannot drift from them. */
static void print_vocabulary(FILE *fp, const char *sel, const char *rp) {
  rtf_recipe d;
  rtf_recipe_default(&d);
  rtf_esf_opts esf;
  rtf_esf_opts_default(&esf);
  rtf_relillum_options ri;
  rtf_relillum_options_default(&ri);
  rtf_sweep_options q;
  rtf_sweep_options_default(&q);
  rtf_sweep_options_quick(&q);
  rtf_choose_options c;
  rtf_choose_options_default(&c);
  fprintf(fp, vocabulary, esf.rays_per_pixel, q.rays_per_pixel, c.rays_per_pixel, ri.grid, q.ri_grid, sel,
          d.dictionary_degree, d.terms, d.holdout_every, rtf_raypass_method_id(d.raypass), rp, d.raypass_distance_mm);
}

static void help(FILE *fp) {
  fprintf(fp,
          "usage: rtf COMMAND [ARGS...]\n\n"
          "raytransfer %s: ray transfer functions (RTFs) of camera lenses: polynomial\n"
          "models of how rays leaving the sensor side of a lens leave its scene side,\n"
          "with ray-pass functions for vignetting, and a tracer to compare them.\n\n"
          "commands:\n",
          PACKAGE_VERSION);
  for (size_t i = 0; i < sizeof commands / sizeof commands[0]; i++)
    fprintf(fp, "  %-10s %s\n", commands[i].word, commands[i].summary);
  fprintf(fp, "\n'rtf COMMAND --help' explains each. Lengths in mm, angles in degrees,\n"
              "wavelengths in nm.\n\n");
  /* The registered methods, from the registries themselves. */
  char sel[1024] = "", rp[2048] = "";
  size_t at = 0;
  for (size_t i = 0; i < rtf_select_method_count() && at < sizeof sel; i++) {
    const rtf_select_method *m = rtf_select_method_at(i);
    int k = snprintf(sel + at, sizeof sel - at, "      %-6s %s\n", m->name, rtf_select_method_summary(m));
    if (k > 0) at += (size_t)k;
  }
  at = 0;
  for (size_t i = 0; i < rtf_raypass_method_count() && at < sizeof rp; i++) {
    const rtf_raypass_method *m = rtf_raypass_method_at(i);
    const char *alias = rtf_raypass_method_alias(m);
    char name[64];
    snprintf(name, sizeof name, "%s%s%s", rtf_raypass_method_id(m), alias ? ", " : "", alias ? alias : "");
    int k = snprintf(rp + at, sizeof rp - at, "      %-23s %s\n", name, rtf_raypass_method_summary(m));
    if (k > 0) at += (size_t)k;
  }
  print_vocabulary(fp, sel, rp);
}

int main(int argc, char **argv) {
  if (argc < 2) {
    help(stderr);
    return RTF_EXIT_USAGE;
  }
  if (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h") || !strcmp(argv[1], "help")) {
    help(stdout);
    return RTF_EXIT_OK;
  }
  if (!strcmp(argv[1], "--version")) {
    printf("raytransfer %s\n", PACKAGE_VERSION);
    return RTF_EXIT_OK;
  }
  for (size_t i = 0; i < sizeof commands / sizeof commands[0]; i++)
    if (!strcmp(argv[1], commands[i].word)) {
      int rc = commands[i].fn(argc - 1, argv + 1);
      /* Data written to standard output that did not arrive (a full disk, a
       * closed pipe) is a failure, whatever the command thought. */
      if ((fflush(stdout) != 0 || ferror(stdout)) && rc == RTF_EXIT_OK) {
        fprintf(stderr, "rtf %s: write to standard output failed\n", argv[1]);
        rc = RTF_EXIT_FAIL;
      }
      return rc;
    }
  fprintf(stderr, "rtf: unknown command '%s' (see 'rtf --help')\n", argv[1]);
  return RTF_EXIT_USAGE;
}
