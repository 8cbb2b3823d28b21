/* rtf_sweep.c: `rtf sweep`: dense and sparse models of one lens over ranges of
 * degrees and term budgets, judged against the exact lens, in a resumable
 * folder (lib/sweep.h); a table on stdout and gnuplot charts at the end. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "registry.h"
#include "rtf.h"
#include "sweep.h"

static const char *usage =
    "usage: rtf sweep LENS [--dense 1-16] [--sparse ols,omp] [--terms 5-200:5]\n"
    "                 [--raypass auto,circles,...] [--distances MM,MM]\n"
    "                 [--film-distance MM] [--rays-per-pixel N] [--quick] -o DIR\n"
    "                 [--list-jobs | --job N | --merge] [--no-plot] [--no-table]\n\n"
    "Fit dense models over the degrees and sparse models over the term budgets from\n"
    "one ray data set of LENS (DIR/rays.bin, traced unless it is there), and judge\n"
    "each against the exact lens: operation count per ray, held-out ray error\n"
    "(rtf eval), on-axis ESF RMSE at each object distance, relative-illumination\n"
    "RMSE, model size; and time it (batched, one thread) beside the exact trace.\n"
    "Writes DIR/sweep.csv (deterministic columns only), DIR/timings.csv,\n"
    "DIR/pareto.csv, DIR/models/NNN.json and the charts DIR/speed_accuracy.png,\n"
    "DIR/error_vs_degree.png, DIR/error_vs_terms.png (gnuplot). Every finished job\n"
    "is kept in DIR/jobs/NNN.csv: an interrupted sweep continues where it stopped\n"
    "and gives the same sweep.csv.\n\n"
    "  --dense LIST         dense degrees (default %s unless only sparse jobs are\n"
    "                       named)\n"
    "  --sparse LIST        greedy selectors, ols, omp (default %s unless only\n"
    "                       dense degrees are named)\n"
    "  --terms LIST         sparse term budgets per output (default %s)\n"
    "  --raypass LIST       ray-pass functions (default %s), comma-\n"
    "                       separated (rtf --help lists them): every job list is\n"
    "                       repeated for each\n"
    "  --max-degree D, --no-parity, --raypass-distance MM, --tol-position UM,\n"
    "  --tol-direction MRAD, --holdout-every K   shared by every job, as in rtf fit\n"
    "  --distances MM[,MM]  ESF object distances from the scene-side vertex\n"
    "                       (default %s)\n"
    "  --film-distance MM   film to the sensor-side vertex (default: focused at the\n"
    "                       first distance)\n"
    "  --rays-per-pixel N   ESF rays per pixel (default %zu; --quick %zu)\n"
    "  --heights N, --rings N   data-set plan (default %zu x %zu; --quick %zu x %zu)\n"
    "  --output-surface auto|plane|front|sphere:R[,C]  where the data set's rays end\n"
    "                       (front: on the scene-side lens surface, as the paper did\n"
    "                       for its wide-angle lens; sphere: radius R mm centred on\n"
    "                       the axis C mm beyond the scene-side vertex, default 0, as\n"
    "                       in rtf trace; both fit out z and dz too; default auto:\n"
    "                       plane unless the widest ray leaves more than 60 deg from\n"
    "                       the axis, then front, said on stderr)\n"
    "  --eval-rays N        held-out rays per model (default %zu; --quick %zu)\n"
    "  --esf-points N, --ri-heights N, --ri-grid N   sampling of the ESF and the\n"
    "                       relative illumination (default %zu, %zu, %zu;\n"
    "                       --quick %zu, %zu, %zu)\n"
    "  --timing-rays N, --timing-seconds S   the timed batch (default %zu rays,\n"
    "                       at least %g s each; --quick %zu, %g s)\n"
    "  --quick              smaller data set and metrics: minutes, not hours\n"
    "  --seed N             default %llu\n"
    "  --list-jobs          prepare DIR (data set, parameters) and print the job\n"
    "                       numbers, one a line, with what each fits\n"
    "  --job N              run job N only (skipped when done); jobs are numbered\n"
    "                       from 0 everywhere: --list-jobs, jobs/NNN.csv, models/,\n"
    "                       the progress lines and DIR/sweep.conf's recipes\n"
    "  --merge              combine the finished jobs into sweep.csv and the charts\n"
    "  --no-plot, --no-table   skip the charts / the table on stdout\n"
    "  --render SCENE.pbrt  after merging, render the scene through the exact lens and\n"
    "                       a model (the most accurate sparse one, or --render-job N)\n"
    "                       at full aperture: DIR/render.png = exact | RTF | 4 x\n"
    "                       difference, and both images as PFM\n"
    "  --spp N              render samples per pixel (default: the scene's)\n"
    "  -o DIR               the sweep folder\n\n"
    "Spreading a sweep (same options on every line):\n"
    "  rtf sweep L OPTS -o D --list-jobs | cut -f1 | parallel rtf sweep L OPTS -o D --job {}\n"
    "  rtf sweep L OPTS -o D --merge\n\n"
    "Shared flags and their units: rtf --help.\n";

/* "1-16", "5-200:5" or "1,2,7": a list as cli_range reads it. */
static void list_text(char *buf, size_t size, size_t n, long (*at)(const void *, size_t), const void *v) {
  buf[0] = '\0';
  if (n == 0) return;
  long a = at(v, 0), step = n > 1 ? at(v, 1) - a : 1;
  int arith = step > 0;
  for (size_t i = 1; i < n && arith; i++) arith = at(v, i) - at(v, i - 1) == step;
  if (arith && n > 2) {
    if (step == 1) snprintf(buf, size, "%ld-%ld", a, at(v, n - 1));
    else snprintf(buf, size, "%ld-%ld:%ld", a, at(v, n - 1), step);
    return;
  }
  for (size_t i = 0, k = 0; i < n && k < size; i++) {
    int w = snprintf(buf + k, size - k, "%s%ld", i ? "," : "", at(v, i));
    if (w > 0) k += (size_t)w;
  }
}
static long int_at(const void *v, size_t i) { return ((const int *)v)[i]; }
static long size_at(const void *v, size_t i) { return (long)((const size_t *)v)[i]; }

/* The usage, its defaults from the library (so the text cannot drift). */
static void print_usage(void) {
  rtf_sweep_options d, q;
  rtf_sweep_options_default(&d);
  q = d;
  rtf_sweep_options_quick(&q);
  char deg[128], terms[128], sel[64] = "", dist[64] = "";
  list_text(deg, sizeof deg, d.ndegrees, int_at, d.degrees);
  list_text(terms, sizeof terms, d.nterms, size_at, d.terms);
  for (size_t k = 0, at = 0; k < d.nselectors && at < sizeof sel; k++) {
    int w = snprintf(sel + at, sizeof sel - at, "%s%s", k ? "," : "", d.selectors[k]->name);
    if (w > 0) at += (size_t)w;
  }
  for (size_t k = 0, at = 0; k < d.ndistances && at < sizeof dist; k++) {
    int w = snprintf(dist + at, sizeof dist - at, "%s%g", k ? "," : "", d.distances[k]);
    if (w > 0) at += (size_t)w;
  }
  printf(usage, deg, sel, terms, rtf_raypass_method_id(d.raypass[0]), dist, d.rays_per_pixel, q.rays_per_pixel,
         d.plan.heights, d.plan.rings, q.plan.heights, q.plan.rings, d.eval_rays, q.eval_rays, d.esf_points,
         d.ri_heights, d.ri_grid, q.esf_points, q.ri_heights, q.ri_grid, d.timing_rays, d.timing_seconds,
         q.timing_rays, q.timing_seconds, (unsigned long long)d.seed);
}

static void on_log(void *user, const char *line) {
  (void)user;
  fprintf(stderr, "rtf sweep: %s\n", line);
}


/* Append printf output to a malloc'ed string (*s NULL at first); -1 when out
 * of memory (*s freed). */
static int cat(char **s, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int cat(char **s, const char *fmt, ...) {
  if (!*s && !(*s = calloc(1, 1))) return -1;
  va_list ap;
  va_start(ap, fmt);
  int k = vsnprintf(NULL, 0, fmt, ap);
  va_end(ap);
  size_t n = strlen(*s);
  char *t = k < 0 ? NULL : realloc(*s, n + (size_t)k + 1);
  if (!t) {
    free(*s);
    *s = NULL;
    return -1;
  }
  va_start(ap, fmt);
  vsnprintf(t + n, (size_t)k + 1, fmt, ap);
  va_end(ap);
  *s = t;
  return 0;
}

/* The canonical command line of a sweep: every parameter a row depends on,
 * in the order and spelling of this command, so that the line reproduces the
 * sweep however it was typed (and whichever job a process ran). NULL when
 * out of memory. */
static char *canonical_command(const char *lens, const rtf_sweep_options *o) {
  char *c = NULL;
  int bad = cat(&c, "rtf sweep %s", lens);
  if (o->ndegrees) {
    bad |= cat(&c, " --dense ");
    for (size_t i = 0; i < o->ndegrees; i++) bad |= cat(&c, "%s%d", i ? "," : "", o->degrees[i]);
  }
  if (o->nselectors && o->nterms) {
    bad |= cat(&c, " --sparse ");
    for (size_t i = 0; i < o->nselectors; i++) bad |= cat(&c, "%s%s", i ? "," : "", o->selectors[i]->name);
    bad |= cat(&c, " --terms ");
    for (size_t i = 0; i < o->nterms; i++) bad |= cat(&c, "%s%zu", i ? "," : "", o->terms[i]);
  }
  bad |= cat(&c, " --raypass ");
  for (size_t i = 0; i < o->nraypass; i++) bad |= cat(&c, "%s%s", i ? "," : "", rtf_raypass_method_id(o->raypass[i]));
  bad |= cat(&c, " --distances %.17g", o->distances[0]);
  for (size_t k = 1; k < o->ndistances; k++) bad |= cat(&c, ",%.17g", o->distances[k]);
  if (!isnan(o->film_distance_mm)) bad |= cat(&c, " --film-distance %.17g", o->film_distance_mm);
  bad |= cat(&c, " --max-degree %d --heights %zu --rings %zu --rays-per-pixel %zu --esf-points %zu "
             "--ri-heights %zu --ri-grid %zu --eval-rays %zu --seed %llu",
             o->base.dictionary_degree, o->plan.heights, o->plan.rings, o->rays_per_pixel, o->esf_points,
             o->ri_heights, o->ri_grid, o->eval_rays, (unsigned long long)o->seed);
  /* The shared recipe keys that differ from their defaults. */
  rtf_recipe d;
  rtf_recipe_default(&d);
  const rtf_recipe *b = &o->base;
  if (!b->parity) bad |= cat(&c, " --no-parity");
  if (b->raypass_distance_mm != d.raypass_distance_mm) bad |= cat(&c, " --raypass-distance %.17g", b->raypass_distance_mm);
  if (b->tol_position_um > 0) bad |= cat(&c, " --tol-position %.17g", b->tol_position_um);
  if (b->tol_direction_mrad > 0) bad |= cat(&c, " --tol-direction %.17g", b->tol_direction_mrad);
  if (b->prune > 0) bad |= cat(&c, " --prune %.17g", b->prune);
  if (b->joint) bad |= cat(&c, " --joint");
  if (b->holdout_every != d.holdout_every) bad |= cat(&c, " --holdout-every %zu", b->holdout_every);
  if (b->basis != d.basis) bad |= cat(&c, " --basis legendre");
  if (b->output == RTF_RAYDATA_FRONT) bad |= cat(&c, " --output-surface front");
  if (b->output == RTF_RAYDATA_SPHERE)
    bad |= cat(&c, " --output-surface sphere:%.17g,%.17g", b->sphere_radius_mm, b->sphere_centre_mm);
  if (bad) {
    free(c);
    return NULL;
  }
  return c;
}

static int cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

/* The table for people, on stdout. */
static void print_table(const rtf_sweep *sw) {
  size_t n = rtf_sweep_njobs(sw);
  printf("%-6s %6s %6s %-15s %8s %10s %10s %11s %11s %9s %9s\n", "method", "degree", "terms",
         "raypass", "ops/ray", "ns/ray", "pos_um", "esf_rmse_1", "esf_rmse_2", "ri_rmse", "bytes");
  double *ex = malloc((n + 1) * sizeof *ex);
  size_t nex = 0;
  if (!ex) return;
  for (size_t i = 0; i < n; i++) {
    rtf_sweep_row r;
    rtf_error e;
    if (rtf_sweep_read_row(sw, i, &r, &e)) continue;
    char lab[128];
    rtf_recipe_label(&r.recipe, lab, sizeof lab);
    char *f[4], *save = NULL;
    f[0] = strtok_r(lab, ",", &save);
    for (int k = 1; k < 4; k++) f[k] = strtok_r(NULL, ",", &save);
    printf("%-6s %6s %6s %-15s %8zu %10.1f %10.3g %11.3g %11.3g %9.3g %9zu\n", f[0], f[1], f[2], f[3],
           r.ops_per_ray, r.ns_per_ray, r.pos_rms_um, r.esf_rmse[0], r.esf_rmse[1], r.ri_rmse,
           r.size_bytes);
    ex[nex++] = r.exact_ns_per_ray;
  }
  /* The exact trace was timed beside every model: show the median. */
  qsort(ex, nex, sizeof *ex, cmp_double);
  double exact = nex ? ex[nex / 2] : NAN;
  free(ex);
  printf("%-6s %6s %6s %-15s %8s %10.1f %10s %11s %11s %9s %9s\n", "exact", "-", "-", "-", "-", exact,
         "0", "0", "0", "0", "-");
}

/* Data for the charts (one CSV joining rows and timings) and the gnuplot
 * script; gnuplot runs in DIR. Returns 0 when the charts were drawn. */
static int plot(const rtf_sweep *sw, const char *dir) {
  char path[4096];
  snprintf(path, sizeof path, "%s/plot.csv", dir);
  FILE *fp = fopen(path, "w");
  if (!fp) return -1;
  fprintf(fp, "# joined from sweep.csv and timings.csv for sweep.gp\n"
          "method,degree,terms,raypass,ns_per_ray,pos_rms_um,esf_rmse_1,esf_rmse_2,ri_rmse,exact_ns_per_ray\n");
  size_t n = rtf_sweep_njobs(sw);
  double exact_sum = 0, nsmin = INFINITY;
  size_t ne = 0;
  for (size_t i = 0; i < n; i++) {
    rtf_sweep_row r;
    rtf_error e;
    if (rtf_sweep_read_row(sw, i, &r, &e)) continue;
    char lab[128];
    rtf_recipe_label(&r.recipe, lab, sizeof lab);
    fprintf(fp, "%s,%.4g,%.6g,%.6g,%.6g,%.6g,%.4g\n", lab, r.ns_per_ray, r.pos_rms_um, r.esf_rmse[0],
            r.esf_rmse[1], r.ri_rmse, r.exact_ns_per_ray);
    exact_sum += r.exact_ns_per_ray;
    if (r.ns_per_ray < nsmin) nsmin = r.ns_per_ray;
    ne++;
  }
  fclose(fp);
  snprintf(path, sizeof path, "%s/sweep.gp", dir);
  if (!(fp = fopen(path, "w"))) return -1;
  fprintf(fp,
          "# sweep.gp: charts of a sweep (written by rtf sweep; run in its folder)\n"
          "set datafile separator ','\nset terminal pngcairo size 1200,520 font ',10'\n"
          "exact = %.6g\nnsmin = %.6g\nset key top right\nset grid\n"
          "sel(m) = (strcol(1) eq m) ? 1 : NaN\n"
          "set output 'speed_accuracy.png'\nset multiplot layout 1,2 title '%s: error against "
          "evaluation cost (exact trace: %.0f ns per ray)'\n"
          "set logscale xy\nset xrange [nsmin / 1.3 : exact * 1.5]\nset xlabel 'ns per ray (batched, one thread)'\n"
          "set arrow 1 from exact, graph 0 to exact, graph 1 nohead dt 2 lc rgb 'black'\n"
          "set label 1 'exact trace' at exact, graph 0.5 rotate by 90 center offset -1,0\n"
          "set ylabel 'ESF RMSE (on axis, first distance)'\n"
          "plot 'plot.csv' u 5:($7*sel('dense')) w p pt 7 t 'dense', "
          "'' u 5:($7*sel('ols')) w p pt 5 t 'sparse OLS', '' u 5:($7*sel('omp')) w p pt 9 t 'sparse OMP', "
          "'< grep ^esf_rmse_1 pareto.csv' u 6:7 w steps lw 2 lc rgb 'black' t 'Pareto front'\n"
          "set ylabel 'output-ray position RMS, held out (um)'\n"
          "plot 'plot.csv' u 5:($6*sel('dense')) w p pt 7 t 'dense', "
          "'' u 5:($6*sel('ols')) w p pt 5 t 'sparse OLS', '' u 5:($6*sel('omp')) w p pt 9 t 'sparse OMP', "
          "'< grep ^pos_rms_um pareto.csv' u 6:7 w steps lw 2 lc rgb 'black' t 'Pareto front'\n"
          "unset multiplot\nunset arrow 1\nunset label 1\nunset logscale x\nset autoscale x\n"
          "set output 'error_vs_degree.png'\nset multiplot layout 1,2 title 'dense fits'\n"
          "set xlabel 'degree'\nset ylabel 'output-ray position RMS, held out (um)'\n"
          "plot 'plot.csv' u 2:($6*sel('dense')) w lp pt 7 t 'position'\n"
          "set ylabel 'RMSE'\n"
          "plot 'plot.csv' u 2:($7*sel('dense')) w lp pt 7 t 'ESF, distance 1', "
          "'' u 2:($8*sel('dense')) w lp pt 6 t 'ESF, distance 2', '' u 2:($9*sel('dense')) w lp pt 4 t 'relative illumination'\n"
          "unset multiplot\n"
          "set output 'error_vs_terms.png'\nset multiplot layout 1,2 title 'sparse fits'\n"
          "set xlabel 'term budget per output'\nset ylabel 'output-ray position RMS, held out (um)'\n"
          "plot 'plot.csv' u 3:($6*sel('ols')) w lp pt 5 t 'OLS', '' u 3:($6*sel('omp')) w lp pt 9 t 'OMP'\n"
          "set ylabel 'ESF RMSE (first distance)'\n"
          "plot 'plot.csv' u 3:($7*sel('ols')) w lp pt 5 t 'OLS', '' u 3:($7*sel('omp')) w lp pt 9 t 'OMP'\n"
          "unset multiplot\n",
          ne ? exact_sum / (double)ne : 1.0, isfinite(nsmin) ? nsmin : 1.0, rtf_sweep_data(sw)->name ? rtf_sweep_data(sw)->name : "lens",
          ne ? exact_sum / (double)ne : 1.0);
  fclose(fp);
  char cmdline[4200];
  snprintf(cmdline, sizeof cmdline, "cd '%s' && gnuplot sweep.gp 2>gnuplot.log", dir);
  return system(cmdline) == 0 ? 0 : -1;
}

static int cmp_float(const void *a, const void *b) {
  float x = *(const float *)a, y = *(const float *)b;
  return (x > y) - (x < y);
}

/* Render the scene through the exact lens and job `job`'s model, side by
 * side; the PNG's exposure maps the exact image's 99.5th percentile to 0.9. */
static int render_side(const rtf_sweep *sw, const char *dir, long job, const char *scene,
                       unsigned long spp, rtf_error *err) {
  size_t n = rtf_sweep_njobs(sw), pick = 0;
  if (job >= 0) pick = (size_t)job;
  else {
    /* The most accurate sparse model (landing position), else the most accurate. */
    double best = INFINITY;
    for (int sparse_only = 1; sparse_only >= 0 && !isfinite(best); sparse_only--)
      for (size_t i = 0; i < n; i++) {
        rtf_sweep_row r;
        if (rtf_sweep_read_row(sw, i, &r, err)) return RTF_EXIT_FAIL;
        if (sparse_only && !r.recipe.sparse) continue;
        if (r.pos_rms_um < best) best = r.pos_rms_um, pick = i;
      }
  }
  char *mp = rtf_sweep_model_path(sw, pick);
  rtf_model *m = NULL;
  if (!mp) return rtf_error_set(err, RTF_ENOMEM, "out of memory");
  int st = rtf_model_load(mp, &m, err);
  free(mp);
  if (st) return st;
  rtf_sweep_render_opts ro;
  rtf_sweep_render_opts_default(&ro);
  ro.spp = spp;
  rtf_image *side = NULL, *a = NULL, *b = NULL;
  double rel, film;
  char lab[128];
  rtf_recipe_label(rtf_sweep_job_at(sw, pick), lab, sizeof lab);
  fprintf(stderr, "rtf sweep: rendering %s through the exact lens and job %zu (%s)\n", scene, pick, lab);
  st = rtf_sweep_render(rtf_sweep_lens(sw), m, scene, &ro, &side, &a, &b, &rel, &film, err);
  rtf_model_free(m);
  if (st) return st;
  size_t np = a->width * a->height;
  float *v = malloc(np * sizeof *v);
  double scale = 1;
  if (v) {
    for (size_t i = 0; i < np; i++)
      v[i] = fmaxf(a->px[3 * i], fmaxf(a->px[3 * i + 1], a->px[3 * i + 2]));
    qsort(v, np, sizeof *v, cmp_float);
    float p = v[(size_t)(0.995 * (double)(np - 1))];
    if (p > 0) scale = 0.9 / p;
    free(v);
  }
  char path[4096], pa[4096], pb[4096];
  snprintf(path, sizeof path, "%s/render.png", dir);
  snprintf(pa, sizeof pa, "%s/render_exact.pfm", dir);
  snprintf(pb, sizeof pb, "%s/render_rtf.pfm", dir);
  if (!(st = rtf_image_write_png(side, path, scale, err)) && !(st = rtf_image_write_pfm(a, pa, err)))
    st = rtf_image_write_pfm(b, pb, err);
  double noise = NAN;
  if (!st) st = rtf_sweep_render_noise(rtf_sweep_lens(sw), scene, &ro, &noise, err);
  if (!st)
    fprintf(stderr, "rtf sweep: %s: exact | %s | 4 x difference (film %.4g mm, relative RMS "
            "difference %.3g; the exact lens against itself with another seed: %.3g; %s, %s)\n",
            path, lab, film, rel, noise, pa, pb);
  rtf_image_free(side);
  rtf_image_free(a);
  rtf_image_free(b);
  return st;
}

int rtf_cmd_sweep(int argc, char **argv) {
  const char *cmd = "sweep";
  const char *lens = NULL, *dir = NULL;
  long *deg = NULL, *terms = NULL;
  size_t ndeg = 0, nterms = 0;
  int have_dense = 0, have_sparse = 0, have_terms = 0, quick = 0;
  const rtf_select_method *sel[8]; /* when given; else the library's default */
  size_t nsel = 0;
  rtf_recipe base;
  rtf_recipe_default(&base);
  /* Lists here; every other recipe flag sets what all jobs share. */
  static const char *const lists[] = {"--dense", "--sparse", "--terms", "--raypass", NULL};
  int list = 0, merge = 0, noplot = 0, notable = 0, bad = 0;
  long job = -1, render_job = -1;
  const char *scene = NULL;
  unsigned long spp = 0;
  const rtf_raypass_method *rp[16]; /* when given; else the library's default */
  size_t nrp = 0;
  double dist[2] = {1000, 2000}, film = NAN;
  size_t ndist = 2;
  unsigned long rpp = 0, heights = 0, rings = 0, evalrays = 0, seed = 1;
  unsigned long esfpts = 0, riheights = 0, rigrid = 0, trays = 0;
  double tsec = NAN;
  int rc = RTF_EXIT_USAGE;
  char *canon = NULL;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v = NULL;
    unsigned long u;
#define VAL(name) (cli_is(a, name) && (v = cli_value(cmd, argc, argv, &i, name, &bad)) != NULL)
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      print_usage();
      rc = RTF_EXIT_OK;
      goto done;
    }
    int rf = cli_recipe_flag(cmd, argc, argv, &i, &base, lists);
    if (rf < 0) goto done;
    if (rf > 0) continue;
    if (VAL("--dense")) {
      free(deg);
      deg = NULL;
      ndeg = 0;
      if (cli_range(cmd, a, v, 1, RTF_POLY_MAX_DEGREE, &deg, &ndeg)) goto done;
      have_dense = 1;
    } else if (VAL("--sparse")) {
      if (cli_selector_list(cmd, v, sel, sizeof sel / sizeof *sel, &nsel)) goto done;
      have_sparse = 1;
    } else if (VAL("--terms")) {
      free(terms);
      terms = NULL;
      nterms = 0;
      if (cli_range(cmd, a, v, 1, 100000, &terms, &nterms)) goto done;
      have_terms = 1;
    } else if (VAL("--raypass")) {
      if (cli_raypass_list(cmd, v, rp, sizeof rp / sizeof *rp, &nrp)) goto done;
    } else if (VAL("--distances")) {
      if (cli_doubles(cmd, a, v, dist, 2, &ndist)) goto done;
      for (size_t k = 0; k < ndist; k++)
        if (!(dist[k] > 0)) { cli_usage_error(cmd, "--distances: %g must be positive", dist[k]); goto done; }
    } else if (VAL("--film-distance")) {
      if (cli_double(cmd, a, v, 1e-6, 1e9, &film)) goto done;
    } else if (VAL("--rays-per-pixel")) {
      if (cli_ulong(cmd, a, v, 1, 100000000, &rpp)) goto done;
    } else if (VAL("--heights")) {
      if (cli_ulong(cmd, a, v, 2, 100000, &heights)) goto done;
    } else if (VAL("--rings")) {
      if (cli_ulong(cmd, a, v, 1, 100000, &rings)) goto done;
    } else if (VAL("--eval-rays")) {
      if (cli_ulong(cmd, a, v, 1, 100000000, &evalrays)) goto done;
    } else if (VAL("--esf-points")) {
      if (cli_ulong(cmd, a, v, 3, 1000000, &esfpts)) goto done;
    } else if (VAL("--ri-heights")) {
      if (cli_ulong(cmd, a, v, 2, 100000, &riheights)) goto done;
    } else if (VAL("--ri-grid")) {
      if (cli_ulong(cmd, a, v, 8, 100000, &rigrid)) goto done;
    } else if (VAL("--timing-rays")) {
      if (cli_ulong(cmd, a, v, 1, 100000000, &trays)) goto done;
    } else if (VAL("--timing-seconds")) {
      if (cli_double(cmd, a, v, 0, 3600, &tsec)) goto done;
    } else if (VAL("--seed")) {
      if (cli_ulong(cmd, a, v, 0, (unsigned long)-1, &seed)) goto done;
    } else if (VAL("--job")) {
      if (cli_ulong(cmd, a, v, 0, 10000000, &u)) goto done;
      job = (long)u;
    } else if (VAL("--render")) scene = v;
    else if (VAL("--render-job")) {
      if (cli_ulong(cmd, a, v, 0, 10000000, &u)) goto done;
      render_job = (long)u;
    } else if (VAL("--spp")) {
      if (cli_ulong(cmd, a, v, 1, 1000000, &spp)) goto done;
    } else if (!strcmp(a, "--quick")) quick = 1;
    else if (!strcmp(a, "--list-jobs")) list = 1;
    else if (!strcmp(a, "--merge")) merge = 1;
    else if (!strcmp(a, "--no-plot")) noplot = 1;
    else if (!strcmp(a, "--no-table")) notable = 1;
    else if (VAL("-o") || VAL("--output")) {
      cli_trim_dir(argv[i]); /* "sweep/" names the folder "sweep": no "sweep//x" in messages */
      dir = v;
    }
    else if (bad) goto done;
    else if (a[0] == '-' && a[1]) {
      cli_usage_error(cmd, "unknown option '%s' (see 'rtf sweep --help')", a);
      goto done;
    } else if (lens) {
      cli_usage_error(cmd, "one lens only ('%s' and '%s')", lens, a);
      goto done;
    } else lens = a;
#undef VAL
    if (bad) goto done;
  }
  if (!lens) { cli_usage_error(cmd, "no lens given (see 'rtf sweep --help')"); goto done; }
  if (!dir) { cli_usage_error(cmd, "no sweep folder (-o DIR)"); goto done; }
  if (list + merge + (job >= 0) > 1) { cli_usage_error(cmd, "--list-jobs, --job and --merge exclude each other"); goto done; }

  /* The library's job lists unless narrowed: naming only dense degrees
   * drops the sparse jobs, naming only sparse ones drops the dense. */
  rtf_sweep_options o;
  rtf_sweep_options_default(&o);
  if (quick) rtf_sweep_options_quick(&o);
  int named_sparse = have_sparse || have_terms;
  int *degi = malloc((ndeg + 1) * sizeof *degi);
  size_t *termz = malloc((nterms + 1) * sizeof *termz);
  if (!degi || !termz) {
    free(degi);
    free(termz);
    rc = RTF_EXIT_FAIL;
    fprintf(stderr, "rtf sweep: out of memory\n");
    goto done;
  }
  for (size_t k = 0; k < ndeg; k++) degi[k] = (int)deg[k];
  for (size_t k = 0; k < nterms; k++) termz[k] = (size_t)terms[k];
  o.base = base;
  if (have_dense) {
    o.degrees = degi;
    o.ndegrees = ndeg;
  } else if (named_sparse) o.ndegrees = 0;
  if (have_sparse) {
    o.selectors = sel;
    o.nselectors = nsel;
  } else if (have_dense && !have_terms) o.nselectors = 0;
  if (have_terms) {
    o.terms = termz;
    o.nterms = nterms;
  }
  if (nrp) {
    o.raypass = rp;
    o.nraypass = nrp;
  }
  o.distances[0] = dist[0];
  o.distances[1] = dist[1];
  o.ndistances = ndist;
  o.film_distance_mm = film;
  o.seed = seed;
  if (rpp) o.rays_per_pixel = rpp;
  if (heights) o.plan.heights = heights;
  if (rings) o.plan.rings = rings;
  if (evalrays) o.eval_rays = evalrays;
  if (esfpts) o.esf_points = esfpts;
  if (riheights) o.ri_heights = riheights;
  if (rigrid) o.ri_grid = rigrid;
  if (trays) o.timing_rays = trays;
  if (!isnan(tsec)) o.timing_seconds = tsec;

  rtf_error err;
  rtf_sweep *sw = NULL;
  if (cli_surface_auto(argc, argv)) {
    rtf_lens *L;
    if (rtf_lens_load(lens, &L, &err)) {
      rc = cli_fail(cmd, &err);
      goto free_opts;
    }
    rc = cli_output_surface_resolve_base(cmd, L, RTF_LENS_REF_WAVELENGTH_NM, 1, &o.base, &o.plan);
    rtf_lens_free(L);
    if (rc) goto free_opts;
  }
  /* Under parity an even dense degree on a plane output is the odd one below
   * it again (rtf fit says the same of one degree): say which, once. */
  if (job < 0) {
    char same[512] = "";
    size_t at = 0, k = 0;
    for (size_t i = 0; i < o.ndegrees && at < sizeof same; i++)
      if (cli_parity_same_as_below(o.degrees[i], o.base.parity, o.base.output != RTF_RAYDATA_PLANE)) {
        int w = snprintf(same + at, sizeof same - at, "%s%d", k++ ? ", " : "", o.degrees[i]);
        if (w > 0) at += (size_t)w;
      }
    if (k)
      fprintf(stderr, "rtf sweep: note: under parity dense degree%s %s hold%s the same terms as the degree "
              "below%s (x, y, dx, dy take odd total degrees only on a plane output): the same model%s; "
              "--no-parity fits every monomial\n", k > 1 ? "s" : "", same, k > 1 ? "" : "s", k > 1 ? " each" : "",
              k > 1 ? "s" : "");
  }
  canon = canonical_command(lens, &o);
  if (!canon) {
    rc = RTF_EXIT_FAIL;
    fprintf(stderr, "rtf sweep: out of memory\n");
    goto free_opts;
  }
  o.command = canon;
  rc = RTF_EXIT_OK;
  if (rtf_sweep_open(dir, lens, &o, on_log, NULL, &sw, &err)) {
    rc = cli_fail(cmd, &err);
    goto free_opts;
  }
  size_t n = rtf_sweep_njobs(sw);
  if (list) {
    for (size_t i = 0; i < n; i++) {
      char lab[128];
      rtf_recipe_label(rtf_sweep_job_at(sw, i), lab, sizeof lab);
      printf("%zu\t%s%s\n", i, lab, rtf_sweep_job_done(sw, i) ? "\tdone" : "");
    }
    goto close;
  }
  if (job >= 0) {
    if ((size_t)job >= n) {
      rc = cli_usage_error(cmd, "--job %ld: the sweep has jobs 0..%zu", job, n - 1);
      goto close;
    }
    if (rtf_sweep_job_done(sw, (size_t)job)) fprintf(stderr, "rtf sweep: job %ld already done\n", job);
    else if (rtf_sweep_run_job(sw, (size_t)job, NULL, &err)) rc = cli_fail(cmd, &err);
    goto close;
  }
  if (!merge) {
    size_t done = 0;
    for (size_t i = 0; i < n; i++) done += rtf_sweep_job_done(sw, i);
    if (done) fprintf(stderr, "rtf sweep: %s: %zu of %zu jobs already done, continuing\n", dir, done, n);
    for (size_t i = 0; i < n; i++) {
      if (rtf_sweep_job_done(sw, i)) continue;
      if (rtf_sweep_run_job(sw, i, NULL, &err)) {
        rc = cli_fail(cmd, &err);
        goto close;
      }
    }
  }
  size_t missing;
  if (rtf_sweep_merge(sw, &missing, &err)) {
    rc = cli_fail(cmd, &err);
    goto close;
  }
  fprintf(stderr, "rtf sweep: %s/sweep.csv, %s/timings.csv, %s/pareto.csv written (%zu models)\n", dir,
          dir, dir, n);
  if (!notable) print_table(sw);
  if (!noplot) {
    if (plot(sw, dir) == 0)
      fprintf(stderr, "rtf sweep: charts %s/speed_accuracy.png, %s/error_vs_degree.png, "
              "%s/error_vs_terms.png\n", dir, dir, dir);
    else
      fprintf(stderr, "rtf sweep: warning: gnuplot failed (see %s/gnuplot.log); no charts\n", dir);
  }
  if (scene) {
    if (render_job >= 0 && (size_t)render_job >= n) {
      rc = cli_usage_error(cmd, "--render-job %ld: the sweep has jobs 0..%zu", render_job, n - 1);
      goto close;
    }
    if (render_side(sw, dir, render_job, scene, spp, &err)) rc = cli_fail(cmd, &err);
  }
close:
  rtf_sweep_free(sw);
free_opts:
  free(canon);
  free(degi);
  free(termz);
done:
  free(deg);
  free(terms);
  return rc;
}
