/* rtf_sweep.c: `rtf sweep`: dense and sparse models of one lens over ranges of
 * degrees and term budgets, judged against the exact lens, in a resumable
 * folder (lib/sweep.h); a table on stdout and gnuplot charts at the end. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "rtf.h"
#include "sweep.h"

static const char *usage =
    "usage: rtf sweep LENS [--dense 1-16] [--sparse ols,omp] [--terms 5-200:5]\n"
    "                 [--raypass minimalellipse,circles,nnmask] [--distances MM,MM]\n"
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
    "  --dense LIST         dense degrees (default 1-16 when no method is named)\n"
    "  --sparse ols,omp     greedy selectors (default both)\n"
    "  --terms LIST         sparse term budgets per output (default 5-200:5)\n"
    "  --max-degree D       sparse dictionary degree (default 15)\n"
    "  --raypass LIST       minimalellipse, circles, nnmask (default minimalellipse)\n"
    "  --distances MM[,MM]  ESF object distances from the scene-side vertex\n"
    "                       (default 1000,2000)\n"
    "  --film-distance MM   film to the sensor-side vertex (default: focused at the\n"
    "                       first distance)\n"
    "  --rays-per-pixel N   ESF rays per pixel (default 2000; --quick 500)\n"
    "  --heights N, --rings N   data-set plan (default 51 x 30; --quick 21 x 12)\n"
    "  --output-surface plane|front|sphere:R[,C]  where the data set's rays end\n"
    "                       (front: on the scene-side lens surface, as the paper did\n"
    "                       for its wide-angle lens; sphere: radius R mm centred on\n"
    "                       the axis C mm beyond the scene-side vertex, default 0, as\n"
    "                       rtf trace --output-sphere; both fit out z and dz too;\n"
    "                       default plane)\n"
    "  --eval-rays N        held-out rays per model (default 20000; --quick 5000)\n"
    "  --esf-points N, --ri-heights N, --ri-grid N   sampling of the ESF and the\n"
    "                       relative illumination (default 81, 41, 128; --quick 61, 25, 64)\n"
    "  --timing-rays N, --timing-seconds S   the timed batch (default 65536 rays,\n"
    "                       at least 0.2 s each; --quick 16384, 0.05 s)\n"
    "  --quick              smaller data set and metrics: minutes, not hours\n"
    "  --seed N             default 1\n"
    "  --list-jobs          prepare DIR (data set, parameters) and print the job\n"
    "                       numbers, one a line, with what each fits\n"
    "  --job N              run job N only (skipped when done)\n"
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
    "  rtf sweep L OPTS -o D --merge\n";

static void on_log(void *user, const char *line) {
  (void)user;
  fprintf(stderr, "rtf sweep: %s\n", line);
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
    rtf_sweep_job_label(&r.job, lab, sizeof lab);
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
    rtf_sweep_job_label(&r.job, lab, sizeof lab);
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
        if (sparse_only && r.job.method == RTF_BUILD_DENSE) continue;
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
  rtf_sweep_job_label(rtf_sweep_job_at(sw, pick), lab, sizeof lab);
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
  int have_dense = 0, have_sparse = 0, have_terms = 0, quick = 0, ols = 1, omp = 1;
  int list = 0, merge = 0, noplot = 0, notable = 0, bad = 0;
  long job = -1, render_job = -1;
  const char *scene = NULL;
  unsigned long spp = 0;
  const rtf_raypass_method *rp[5] = {&rtf_raypass_ellipse};
  size_t nrp = 1;
  double dist[2] = {1000, 2000}, film = NAN;
  size_t ndist = 2;
  unsigned long rpp = 0, heights = 0, rings = 0, evalrays = 0, seed = 1, maxdeg = 15;
  unsigned long esfpts = 0, riheights = 0, rigrid = 0, trays = 0;
  int front = 0; /* 1 front surface, 2 sphere */
  double sphere[2] = {0, 0};
  double tsec = NAN;
  int rc = RTF_EXIT_USAGE;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v = NULL;
    unsigned long u;
#define VAL(name) (cli_is(a, name) && (v = cli_value(cmd, argc, argv, &i, name, &bad)) != NULL)
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      fputs(usage, stdout);
      rc = RTF_EXIT_OK;
      goto done;
    } else if (VAL("--dense")) {
      free(deg);
      deg = NULL;
      ndeg = 0;
      if (cli_range(cmd, a, v, 1, RTF_POLY_MAX_DEGREE, &deg, &ndeg)) goto done;
      have_dense = 1;
    } else if (VAL("--sparse")) {
      ols = omp = 0;
      char buf[64];
      if (strlen(v) >= sizeof buf) { cli_usage_error(cmd, "--sparse: '%s' is too long", v); goto done; }
      strcpy(buf, v);
      for (char *t = strtok(buf, ","); t; t = strtok(NULL, ",")) {
        if (!strcmp(t, "ols")) ols = 1;
        else if (!strcmp(t, "omp")) omp = 1;
        else { cli_usage_error(cmd, "--sparse: '%s' is not ols or omp", t); goto done; }
      }
      if (!ols && !omp) { cli_usage_error(cmd, "--sparse: empty list"); goto done; }
      have_sparse = 1;
    } else if (VAL("--terms")) {
      free(terms);
      terms = NULL;
      nterms = 0;
      if (cli_range(cmd, a, v, 1, 100000, &terms, &nterms)) goto done;
      have_terms = 1;
    } else if (VAL("--max-degree")) {
      if (cli_ulong(cmd, a, v, 1, RTF_POLY_MAX_DEGREE, &maxdeg)) goto done;
    } else if (VAL("--raypass")) {
      if (cli_raypass_list(cmd, v, rp, 5, &nrp)) goto done;
    } else if (VAL("--distances")) {
      if (cli_doubles(cmd, a, v, dist, 2, &ndist)) goto done;
      for (size_t k = 0; k < ndist; k++)
        if (!(dist[k] > 0)) { cli_usage_error(cmd, "--distances: %g must be positive", dist[k]); goto done; }
    } else if (VAL("--film-distance")) {
      if (cli_double(cmd, a, v, 1e-6, 1e9, &film)) goto done;
    } else if (VAL("--rays-per-pixel")) {
      if (cli_ulong(cmd, a, v, 1, 100000000, &rpp)) goto done;
    } else if (VAL("--output-surface")) {
      if (!strcmp(v, "front")) front = 1;
      else if (!strncmp(v, "sphere:", 7)) {
        size_t k;
        if (cli_doubles(cmd, "--output-surface sphere", v + 7, sphere, 2, &k)) goto done;
        if (!(sphere[0] > 0)) { cli_usage_error(cmd, "--output-surface: sphere radius %g must be > 0", sphere[0]); goto done; }
        if (k < 2) sphere[1] = 0;
        front = 2;
      } else if (strcmp(v, "plane")) { cli_usage_error(cmd, "--output-surface: '%s' is not plane, front or sphere:R[,C]", v); goto done; }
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
    else if (VAL("-o") || VAL("--output")) dir = v;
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
  if (!have_dense && !have_sparse && !have_terms) {
    if (cli_range(cmd, "--dense", "1-16", 1, 16, &deg, &ndeg)) goto done;
    have_dense = have_sparse = 1;
  }
  if (!have_sparse && !have_terms) ols = omp = 0;
  if ((ols || omp) && !have_terms && cli_range(cmd, "--terms", "5-200:5", 1, 100000, &terms, &nterms))
    goto done;

  rtf_sweep_options o;
  rtf_sweep_options_default(&o);
  if (quick) rtf_sweep_options_quick(&o);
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
  o.degrees = degi;
  o.ndegrees = ndeg;
  o.sparse_ols = ols;
  o.sparse_omp = omp;
  o.terms = termz;
  o.nterms = (ols || omp) ? nterms : 0;
  o.raypass = rp;
  o.nraypass = nrp;
  o.distances[0] = dist[0];
  o.distances[1] = dist[1];
  o.ndistances = ndist;
  o.film_distance_mm = film;
  o.max_degree = (int)maxdeg;
  o.seed = seed;
  if (rpp) o.rays_per_pixel = rpp;
  if (heights) o.plan.heights = heights;
  if (front == 1) o.plan.output = RTF_RAYDATA_FRONT;
  if (front == 2) {
    o.plan.output = RTF_RAYDATA_SPHERE;
    o.plan.sphere_radius_mm = sphere[0];
    o.plan.sphere_centre_mm = sphere[1];
  }
  if (rings) o.plan.rings = rings;
  if (evalrays) o.eval_rays = evalrays;
  if (esfpts) o.esf_points = esfpts;
  if (riheights) o.ri_heights = riheights;
  if (rigrid) o.ri_grid = rigrid;
  if (trays) o.timing_rays = trays;
  if (!isnan(tsec)) o.timing_seconds = tsec;

  rtf_error err;
  rtf_sweep *sw = NULL;
  rc = RTF_EXIT_OK;
  if (rtf_sweep_open(dir, lens, &o, on_log, NULL, &sw, &err)) {
    rc = cli_fail(cmd, &err);
    goto free_opts;
  }
  size_t n = rtf_sweep_njobs(sw);
  if (list) {
    for (size_t i = 0; i < n; i++) {
      char lab[128];
      rtf_sweep_job_label(rtf_sweep_job_at(sw, i), lab, sizeof lab);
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
  free(degi);
  free(termz);
done:
  free(deg);
  free(terms);
  return rc;
}
