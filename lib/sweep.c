/* sweep.c: dense and sparse fits of one lens judged against the exact lens, one
 * job per model, each job's row in its own atomically written file. The
 * invariant that makes resuming and spreading safe: a job's deterministic row
 * depends only on DIR/sweep.conf and DIR/rays.bin, never on which process ran
 * it or what ran before (the exact lens's curves are recomputed identically in
 * every process, and the held-out rays a process traces once judge every job
 * as tracing them per job would, to the bit: evaluate.h; timings go to a
 * separate line). */
#include "sweep.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

#include "alloc.h"
#include "evaluate.h"
#include "esf.h"
#include "fileio.h"
#include "mapper.h"
#include "metrics.h"
#include "model.h"
#include "registry.h"
#include "relillum.h"
#include "render.h"
#include "rng.h"
#include "scene.h"
#include "trace.h"

#ifdef HAVE_CONFIG_H
#include "config.h"
#endif
#ifndef PACKAGE_VERSION
#define PACKAGE_VERSION "unknown"
#endif

/* Bump when any measurement of a row (or its timing line) changes. */
#define RTF_SWEEP_MEASURES "6 (ESF by common random numbers over the input-plane disc about the axis that holds the exact lens's beam from the ESF's film points (rtf_esf_aim), positions from rtf_esf_half_width; chunked timing; Horner operation counts)"

struct rtf_sweep {
  char *dir, *lens_arg, *command, *conf;
  rtf_sweep_options o;
  int *degrees;
  size_t *terms;
  const rtf_raypass_method **raypass;
  const rtf_select_method **selectors;
  rtf_recipe *jobs;
  size_t njobs;
  rtf_lens *lens;
  rtf_tracer *tr;      /* to the plane through the scene-side vertex: the metrics */
  rtf_tracer *tr_out;  /* to the data set's output surface: the timing */
  rtf_raydata *rd;
  rtf_boundary *bd;    /* the pupil boundary at the data set's heights (rays.bin.boundary) */
  double film;
  rtf_sweep_log_fn log;
  void *user;
  /* The exact lens's curves, made by the first job run. */
  int have_ref;
  size_t nesf;
  double *esf_pos[RTF_SWEEP_MAX_DISTANCES], *esf_ref[RTF_SWEEP_MAX_DISTANCES];
  double esf_pixel[RTF_SWEEP_MAX_DISTANCES];
  double esf_noise[RTF_SWEEP_MAX_DISTANCES]; /* exact lens against itself, another seed */
  double disc_z, disc_r;  /* where ESF rays aim: the input plane, out to the data's largest height */
  double esf_r[RTF_SWEEP_MAX_DISTANCES]; /* per distance: the part of that disc the exact beam uses */
  double *ri_h, *ri_ref;
  /* The fixed timing batch. */
  rtf_raybatch tin, tout;
  double *tbuf;
  uint8_t *tstatus;
  /* The held-out rays, traced by the first job measured and judged again for
   * every job that shares them (evaluate.h: all fitted to the one data set,
   * they share its planes, output surface, wavelength and domain); drawn
   * again for a job that does not (rtf_eval_heldout_matches). */
  rtf_eval_heldout *heldout;
};

void rtf_sweep_options_default(rtf_sweep_options *o) {
  /* auto, as rtf fit and rtf choose: each job keeps the ray-pass function
   * with the lowest held-out misclassification (raypass.h). */
  static const rtf_raypass_method *const automatic[] = {&rtf_raypass_auto};
  static const int degrees[] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16};
  static const rtf_select_method *const selectors[] = {&rtf_select_ols, &rtf_select_omp};
  static const size_t terms[] = {
      5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 55, 60, 65, 70, 75, 80, 85, 90, 95, 100, 105,
      110, 115, 120, 125, 130, 135, 140, 145, 150, 155, 160, 165, 170, 175, 180, 185, 190,
      195, 200
  }; /* 5..200 by 5 */
  memset(o, 0, sizeof *o);
  o->degrees = degrees;
  o->ndegrees = sizeof degrees / sizeof *degrees;
  o->selectors = selectors;
  o->nselectors = sizeof selectors / sizeof *selectors;
  o->terms = terms;
  o->nterms = sizeof terms / sizeof *terms;
  rtf_recipe_default(&o->base);
  o->raypass = automatic;
  o->nraypass = 1;
  o->distances[0] = 1000;
  o->distances[1] = 2000;
  o->ndistances = 2;
  o->film_distance_mm = NAN;
  o->rays_per_pixel = RTF_ESF_RAYS_PER_PIXEL; /* esf.h: one default for every ESF */
  o->esf_points = 81;
  o->ri_heights = 41;
  o->ri_grid = RTF_RELILLUM_GRID;            /* relillum.h: likewise */
  o->eval_rays = 20000;
  o->timing_rays = 65536;
  o->timing_seconds = 0.2;
  rtf_raydata_plan_default(&o->plan);
  o->seed = 1;
}

void rtf_sweep_options_quick(rtf_sweep_options *o) {
  o->plan.heights = 21;
  o->plan.rings = 12;
  o->rays_per_pixel = 500;
  o->esf_points = 61;
  o->ri_heights = 25;
  o->ri_grid = 64;
  o->eval_rays = 5000;
  o->timing_rays = 16384;
  o->timing_seconds = 0.05;
}

int rtf_sweep_jobs(const rtf_sweep_options *o, rtf_recipe **jobs, size_t *n, rtf_error *err) {
  if (!o->nraypass) return rtf_error_set(err, RTF_EINVAL, "sweep: no ray-pass method");
  size_t per = o->ndegrees + o->nselectors * o->nterms;
  if (!per) return rtf_error_set(err, RTF_EINVAL, "sweep: no jobs (no dense degrees, no sparse budgets)");
  rtf_recipe *j = rtf_malloc_array(per * o->nraypass, sizeof *j);
  if (!j) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory for %zu jobs", per * o->nraypass);
  size_t k = 0;
  for (size_t r = 0; r < o->nraypass; r++) {
    rtf_recipe base = o->base;
    base.raypass = o->raypass[r];
    for (size_t i = 0; i < o->ndegrees; i++) rtf_recipe_dense(&base, o->degrees[i], &j[k++]);
    for (size_t s = 0; s < o->nselectors; s++)
      for (size_t i = 0; i < o->nterms; i++) rtf_recipe_sparse(&base, o->selectors[s], o->terms[i], &j[k++]);
  }
  for (size_t i = 0; i < k; i++) {
    int st = rtf_recipe_check(&j[i], err);
    if (st) {
      rtf_free(j);
      return rtf_error_prefix(err, st, "sweep: job %zu", i);
    }
  }
  *jobs = j;
  *n = k;
  return RTF_OK;
}

/* --- small helpers -------------------------------------------------------- */

static char *path_join(const char *dir, const char *name) {
  size_t n = strlen(dir) + strlen(name) + 2;
  char *p = rtf_malloc(n);
  if (p) snprintf(p, n, "%s/%s", dir, name);
  return p;
}

static char *copy_string(const char *s) {
  size_t n = strlen(s) + 1;
  char *p = rtf_malloc(n);
  if (p) memcpy(p, s, n);
  return p;
}

static char *job_path(const rtf_sweep *sw, const char *sub, size_t i, const char *ext) {
  char name[64];
  snprintf(name, sizeof name, "%s/%03zu.%s", sub, i, ext);
  return path_join(sw->dir, name);
}

static int make_dir(const char *path, rtf_error *err) {
  if (mkdir(path, 0777) == 0 || errno == EEXIST) return RTF_OK;
  return rtf_error_set(err, RTF_EIO, "%s: cannot create folder: %s", path, strerror(errno));
}

static int file_exists(const char *path) {
  struct stat st;
  return stat(path, &st) == 0;
}

/* A growing string. */
typedef struct sbuf {
  char *s;
  size_t n, cap;
  int oom;
} sbuf;

static void sb_printf(sbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void sb_printf(sbuf *b, const char *fmt, ...) {
  if (b->oom) return;
  for (;;) {
    va_list ap;
    va_start(ap, fmt);
    int k = vsnprintf(b->s ? b->s + b->n : NULL, b->s ? b->cap - b->n : 0, fmt, ap);
    va_end(ap);
    if (k < 0) {
      b->oom = 1;
      return;
    }
    if (b->s && b->n + (size_t)k < b->cap) {
      b->n += (size_t)k;
      return;
    }
    size_t cap = b->cap ? 2 * b->cap : 256;
    while (cap < b->n + (size_t)k + 1) cap *= 2;
    char *s = rtf_realloc(b->s, cap);
    if (!s) {
      b->oom = 1;
      return;
    }
    b->s = s;
    b->cap = cap;
  }
}

static void logf_(rtf_sweep *sw, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void logf_(rtf_sweep *sw, const char *fmt, ...) {
  if (!sw->log) return;
  char line[512];
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(line, sizeof line, fmt, ap);
  va_end(ap);
  sw->log(sw->user, line);
}

static double now_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* --- opening -------------------------------------------------------------- */

/* The full parameter text (sweep.conf): everything a row depends on, in the
 * library's own words (no command line: that is the tool's business), and
 * every job's recipe in its text form. */
static int describe(rtf_sweep *sw, rtf_error *err) {
  const rtf_sweep_options *o = &sw->o;
  sbuf f = {0};
  sb_printf(&f, "lens: %s\n", sw->lens_arg);
  /* How rows are measured: a folder made by an older way of measuring must
   * not be resumed into a sweep.csv that mixes the two. */
  sb_printf(&f, "measures: %s\n", RTF_SWEEP_MEASURES);
  sb_printf(&f, "metrics: distances %.17g", o->distances[0]);
  for (size_t k = 1; k < o->ndistances; k++) sb_printf(&f, ",%.17g", o->distances[k]);
  if (isnan(o->film_distance_mm)) sb_printf(&f, " film_distance focused");
  else sb_printf(&f, " film_distance %.17g", o->film_distance_mm);
  sb_printf(&f, " rays_per_pixel %zu esf_points %zu ri_heights %zu ri_grid %zu eval_rays %zu seed %llu\n",
            o->rays_per_pixel, o->esf_points, o->ri_heights, o->ri_grid, o->eval_rays,
            (unsigned long long)o->seed);
  sb_printf(&f, "plan: heights %zu rings %zu angle_factor %zu max_height %.17g margin %.17g "
            "input_offset %.17g output_offset %.17g output %d\n",
            o->plan.heights, o->plan.rings, o->plan.angle_factor, o->plan.max_height_mm, o->plan.margin,
            o->plan.input_offset_mm, o->plan.output_offset_mm, (int)o->plan.output);
  /* Each job's recipe, as rtf_recipe_parse reads it. */
  for (size_t i = 0; i < sw->njobs; i++) {
    char text[1024];
    rtf_recipe_format(&sw->jobs[i], text, sizeof text);
    sb_printf(&f, "job %zu: %s\n", i, text);
  }
  if (f.oom) {
    rtf_free(f.s);
    return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  }
  sw->conf = f.s;
  return RTF_OK;
}

static int check_conf(rtf_sweep *sw, rtf_error *err) {
  char *path = path_join(sw->dir, "sweep.conf");
  if (!path) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  int st = RTF_OK;
  if (file_exists(path)) {
    char *text;
    if ((st = rtf_read_file(path, &text, NULL, err))) {
      rtf_free(path);
      return st;
    }
    if (strcmp(text, sw->conf)) {
      /* Name the first line that differs, so the user sees what changed. */
      const char *a = text, *b = sw->conf;
      while (*a && *b) {
        size_t la = strcspn(a, "\n"), lb = strcspn(b, "\n");
        if (la != lb || strncmp(a, b, la)) break;
        a += la + (a[la] != 0);
        b += lb + (b[lb] != 0);
      }
      st = rtf_error_set(err, RTF_EINVAL,
                         "%s: this folder holds a sweep with other parameters: it has '%.*s', "
                         "now '%.*s' (use another folder)",
                         path, (int)strcspn(a, "\n"), a, (int)strcspn(b, "\n"), b);
    }
    rtf_free(text);
  } else {
    rtf_outfile out;
    if (!(st = rtf_outfile_open(&out, path, err))) {
      fputs(sw->conf, out.fp);
      st = rtf_outfile_commit(&out, err);
    }
  }
  rtf_free(path);
  return st;
}

static int open_data(rtf_sweep *sw, rtf_error *err) {
  char *path = path_join(sw->dir, "rays.bin");
  if (!path) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  int st;
  if (file_exists(path)) {
    st = rtf_raydata_load(path, &sw->rd, err);
    if (!st) logf_(sw, "reusing %s: %zu rays over %zu heights", path, sw->rd->n, sw->rd->nheights);
  } else {
    double t0 = now_s();
    st = rtf_raydata_generate(sw->tr, &sw->o.plan, &sw->rd, err);
    if (!st) st = rtf_raydata_write_bin(sw->rd, path, err);
    if (!st)
      logf_(sw, "traced %s: %zu rays (%zu pass) over %zu heights in %.1f s", path, sw->rd->n,
            rtf_raydata_count_pass(sw->rd), sw->rd->nheights, now_s() - t0);
  }
  rtf_free(path);
  if (st) return st;
  /* The pupil boundary, bisected through the lens at the data set's heights,
   * for the ray-pass functions to fit; kept beside the data set. */
  if (!(path = path_join(sw->dir, "rays.bin.boundary"))) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  if (file_exists(path)) {
    st = rtf_boundary_load(path, &sw->bd, err);
    if (!st && (st = rtf_boundary_check(sw->bd, sw->rd, err))) rtf_error_prefix(err, st, "%s", path);
  } else {
    double t0 = now_s();
    st = rtf_boundary_trace(sw->tr, sw->rd, NULL, &sw->bd, err);
    if (!st) st = rtf_boundary_save(sw->bd, path, err);
    if (!st)
      logf_(sw, "bisected %s: %zu boundary points over %zu heights (%zu between the data set's) in %.1f s", path,
            sw->bd->n, sw->bd->nheights, sw->bd->refined, now_s() - t0);
  }
  rtf_free(path);
  return st;
}

int rtf_sweep_open(const char *dir, const char *lens, const rtf_sweep_options *o,
                   rtf_sweep_log_fn log, void *user, rtf_sweep **out, rtf_error *err) {
  if (!dir || !lens || !o) return rtf_error_set(err, RTF_EINVAL, "sweep: no folder or lens");
  if (o->ndistances < 1 || o->ndistances > RTF_SWEEP_MAX_DISTANCES)
    return rtf_error_set(err, RTF_EINVAL, "sweep: %zu object distances (give 1 or 2)", o->ndistances);
  for (size_t i = 0; i < o->ndistances; i++)
    if (!(o->distances[i] > 0))
      return rtf_error_set(err, RTF_EINVAL, "sweep: object distance %g mm must be positive", o->distances[i]);
  if (o->esf_points < 3 || o->ri_heights < 2 || o->ri_grid < 8 || o->eval_rays < 1 ||
      o->timing_rays < 1 || o->rays_per_pixel < 1)
    return rtf_error_set(err, RTF_EINVAL,
                         "sweep: too few ESF points (%zu), RI heights (%zu), RI grid (%zu), "
                         "evaluation rays, timing rays or rays per pixel",
                         o->esf_points, o->ri_heights, o->ri_grid);
  rtf_sweep *sw = rtf_calloc(1, sizeof *sw);
  if (!sw) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  sw->o = *o;
  sw->log = log;
  sw->user = user;
  int st = RTF_OK;
  sw->dir = copy_string(dir);
  sw->lens_arg = copy_string(lens);
  if (o->command && !(sw->command = copy_string(o->command))) {
    st = rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
    goto fail;
  }
  sw->o.command = sw->command;
  sw->degrees = rtf_malloc_array(o->ndegrees + 1, sizeof *sw->degrees);
  sw->terms = rtf_malloc_array(o->nterms + 1, sizeof *sw->terms);
  sw->raypass = rtf_malloc_array(o->nraypass + 1, sizeof *sw->raypass);
  sw->selectors = rtf_malloc_array(o->nselectors + 1, sizeof *sw->selectors);
  if (!sw->dir || !sw->lens_arg || !sw->degrees || !sw->terms || !sw->raypass || !sw->selectors) {
    st = rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
    goto fail;
  }
  for (size_t i = 0; i < o->ndegrees; i++) {
    if (o->degrees[i] < 1 || o->degrees[i] > RTF_POLY_MAX_DEGREE) {
      st = rtf_error_set(err, RTF_EINVAL, "sweep: dense degree %d outside 1..%d", o->degrees[i],
                         RTF_POLY_MAX_DEGREE);
      goto fail;
    }
    sw->degrees[i] = o->degrees[i];
  }
  for (size_t i = 0; i < o->nterms; i++) {
    if (o->terms[i] < 1) {
      st = rtf_error_set(err, RTF_EINVAL, "sweep: a term budget of 0");
      goto fail;
    }
    sw->terms[i] = o->terms[i];
  }
  for (size_t i = 0; i < o->nraypass; i++) sw->raypass[i] = o->raypass[i];
  for (size_t i = 0; i < o->nselectors; i++) sw->selectors[i] = o->selectors[i];
  sw->o.selectors = sw->selectors;
  sw->o.degrees = sw->degrees;
  sw->o.terms = sw->terms;
  sw->o.raypass = sw->raypass;
  sw->o.plan.progress = NULL;
  /* The data set ends where the recipes say. */
  rtf_recipe_plan(&sw->o.base, &sw->o.plan);
  if ((st = rtf_sweep_jobs(&sw->o, &sw->jobs, &sw->njobs, err))) goto fail;
  if ((st = describe(sw, err))) goto fail;
  if ((st = rtf_lens_load(lens, &sw->lens, err))) goto fail;
  if ((st = rtf_tracer_new(sw->lens, RTF_LENS_REF_WAVELENGTH_NM, NULL, &sw->tr, err))) goto fail;
  if (isnan(o->film_distance_mm)) {
    if ((st = rtf_lens_focus(sw->lens, RTF_LENS_REF_WAVELENGTH_NM, o->distances[0], &sw->film, err)))
      goto fail;
  } else {
    sw->film = o->film_distance_mm;
  }
  char *sub = NULL;
  if ((st = make_dir(sw->dir, err))) goto fail;
  for (int k = 0; k < 2 && !st; k++) {
    if (!(sub = path_join(sw->dir, k ? "models" : "jobs"))) {
      st = rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
      goto fail;
    }
    st = make_dir(sub, err);
    rtf_free(sub);
  }
  if (st || (st = check_conf(sw, err)) || (st = open_data(sw, err))) goto fail;
  /* The timing tracer ends where the data set's rays end, as the model does. */
  rtf_output to = {RTF_OUTPUT_PLANE, sw->lens->thickness + sw->rd->planeoffsetoutput_mm, 0};
  if (sw->rd->output == RTF_RAYDATA_SPHERE)
    to = (rtf_output){RTF_OUTPUT_SPHERE, sw->lens->thickness + sw->rd->sphere_centre_mm,
                      sw->rd->sphere_radius_mm};
  else if (sw->rd->output == RTF_RAYDATA_FRONT)
    to = (rtf_output){RTF_OUTPUT_FRONT, 0, 0};
  if ((st = rtf_tracer_new(sw->lens, RTF_LENS_REF_WAVELENGTH_NM, &to, &sw->tr_out, err))) goto fail;
  *out = sw;
  return RTF_OK;
fail:
  rtf_sweep_free(sw);
  return st;
}

void rtf_sweep_free(rtf_sweep *sw) {
  if (!sw) return;
  for (int k = 0; k < RTF_SWEEP_MAX_DISTANCES; k++) {
    rtf_free(sw->esf_pos[k]);
    rtf_free(sw->esf_ref[k]);
  }
  rtf_free(sw->ri_h);
  rtf_free(sw->ri_ref);
  rtf_free(sw->tbuf);
  rtf_free(sw->tstatus);
  rtf_eval_heldout_free(sw->heldout);
  rtf_raydata_free(sw->rd);
  rtf_boundary_free(sw->bd);
  rtf_tracer_free(sw->tr_out);
  rtf_tracer_free(sw->tr);
  rtf_lens_free(sw->lens);
  rtf_free(sw->jobs);
  rtf_free(sw->degrees);
  rtf_free(sw->terms);
  rtf_free(sw->raypass);
  rtf_free(sw->selectors);
  rtf_free(sw->command);
  rtf_free(sw->conf);
  rtf_free(sw->lens_arg);
  rtf_free(sw->dir);
  rtf_free(sw);
}

size_t rtf_sweep_njobs(const rtf_sweep *sw) { return sw->njobs; }
const rtf_recipe *rtf_sweep_job_at(const rtf_sweep *sw, size_t i) {
  return i < sw->njobs ? &sw->jobs[i] : NULL;
}
const char *rtf_sweep_command(const rtf_sweep *sw) { return sw->command; }
double rtf_sweep_film_distance(const rtf_sweep *sw) { return sw->film; }
const rtf_raydata *rtf_sweep_data(const rtf_sweep *sw) { return sw->rd; }

int rtf_sweep_job_done(const rtf_sweep *sw, size_t i) {
  char *p = job_path(sw, "jobs", i, "csv");
  int d = p && file_exists(p);
  rtf_free(p);
  return d;
}

/* --- the exact lens's curves ---------------------------------------------- */

static void esf_options(const rtf_sweep *sw, size_t k, rtf_esf_opts *e) {
  rtf_esf_opts_default(e);
  e->film_distance_mm = sw->film;
  e->object_z_mm = sw->lens->thickness + sw->o.distances[k];
  e->field_height_mm = 0;
  e->orientation = 'x';
  e->rays_per_pixel = sw->o.rays_per_pixel;
  e->seed = sw->o.seed;
}

/* Unnormalised illumination at one film height; 0 when nothing passes. */
static int illum_at(const rtf_mapper *m, double film, double h, size_t grid, double *e,
                    rtf_error *err) {
  return rtf_metrics_relillum(m, film, 1, &h, grid, 0, e, err);
}

static void csv_comments(const rtf_sweep *sw, FILE *fp);

/* DIR/reference.csv: the exact lens's curves, for charts and reports; every
 * process writes the same bytes. */
static int write_reference(rtf_sweep *sw, rtf_error *err) {
  char *p = path_join(sw->dir, "reference.csv");
  if (!p) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  rtf_outfile out;
  int st = rtf_outfile_open(&out, p, err);
  rtf_free(p);
  if (st) return st;
  csv_comments(sw, out.fp);
  fprintf(out.fp, "# exact lens; esf_noise = RMSE of the exact ESF against itself with another seed:");
  for (size_t k = 0; k < sw->o.ndistances; k++) fprintf(out.fp, " %.6g", sw->esf_noise[k]);
  fprintf(out.fp, "\ncurve,distance_mm,position_mm,value\n");
  for (size_t k = 0; k < sw->o.ndistances; k++)
    for (size_t i = 0; i < sw->nesf; i++)
      fprintf(out.fp, "esf,%.17g,%.9g,%.6g\n", sw->o.distances[k], sw->esf_pos[k][i], sw->esf_ref[k][i]);
  for (size_t i = 0; i < sw->o.ri_heights; i++)
    fprintf(out.fp, "ri,,%.9g,%.6g\n", sw->ri_h[i], sw->ri_ref[i]);
  return rtf_outfile_commit(&out, err);
}

static int make_reference(rtf_sweep *sw, rtf_error *err) {
  rtf_mapper m;
  rtf_tracer_mapper(sw->tr, &m);
  const rtf_sweep_options *o = &sw->o;
  double t0 = now_s();
  int st = RTF_OK;
  sw->nesf = o->esf_points;
  /* ESF rays aim at a disc on the input plane that holds every input height
   * of the data set, so the exact lens and every model meet the same rays
   * (common random numbers) and models are asked only where they were fitted. */
  sw->disc_z = -sw->rd->planeoffsetinput_mm;
  sw->disc_r = 0;
  for (size_t i = 0; i < sw->rd->n; i++)
    if (sw->rd->pass[i]) sw->disc_r = fmax(sw->disc_r, hypot(sw->rd->in.ox[i], sw->rd->in.oy[i]));
  sw->disc_r *= 1.02;
  for (size_t k = 0; k < o->ndistances; k++) {
    rtf_esf_opts e;
    esf_options(sw, k, &e);
    double hw = 0;
    if ((st = rtf_esf_half_width(&m, &e, &hw, err))) return rtf_error_prefix(err, st, "exact lens, %g mm", o->distances[k]);
    sw->esf_pos[k] = rtf_malloc_array(sw->nesf, sizeof(double));
    sw->esf_ref[k] = rtf_malloc_array(sw->nesf, sizeof(double));
    if (!sw->esf_pos[k] || !sw->esf_ref[k]) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
    double step = 2 * hw / (double)(sw->nesf - 1);
    for (size_t i = 0; i < sw->nesf; i++) sw->esf_pos[k][i] = -hw + step * (double)i;
    e.pixel_mm = step;
    sw->esf_pixel[k] = step;
    /* Only the part of the disc through which the exact lens passes rays
     * from the ESF's film points (about the axis, as the ESF is on axis):
     * a lens whose axial beam is a small part of the data's disc (a phone
     * lens's at its rear vertex) would otherwise leave pixels without rays. */
    double ac[2], ar;
    if ((st = rtf_esf_aim(&m, &e, sw->disc_z, sw->disc_r, hw, ac, &ar, err)))
      return rtf_error_prefix(err, st, "exact lens, %g mm", o->distances[k]);
    sw->esf_r[k] = fmin(sw->disc_r, hypot(ac[0], ac[1]) + ar);
    if ((st = rtf_metrics_esf(&m, &e, sw->disc_z, sw->esf_r[k], sw->esf_pos[k], sw->nesf, sw->esf_ref[k], err)))
      return rtf_error_prefix(err, st, "exact lens ESF at %g mm", o->distances[k]);
  }
  /* The film heights the lens images: grow until nothing passes, then bisect
   * the edge of the field, so the curve covers it all and no more. */
  double lo = 0, hi = sw->rd->plan.max_height_mm > 0 ? sw->rd->plan.max_height_mm : 1, e0;
  if ((st = illum_at(&m, sw->film, 0, o->ri_grid, &e0, err))) return st;
  if (!(e0 > 0)) return rtf_error_set(err, RTF_EINVAL, "sweep: no light reaches the film axis");
  for (int it = 0;; it++) {
    double e;
    if ((st = illum_at(&m, sw->film, hi, o->ri_grid, &e, err))) return st;
    if (!(e > 0)) break;
    lo = hi;
    hi *= 1.5;
    if (it > 40) return rtf_error_set(err, RTF_ENOCONV, "sweep: light reaches every film height tried");
  }
  for (int it = 0; it < 14; it++) { /* 1/16384 of the field: finer than any curve here */
    double mid = 0.5 * (lo + hi), e;
    if ((st = illum_at(&m, sw->film, mid, o->ri_grid, &e, err))) return st;
    if (e > 0) lo = mid;
    else hi = mid;
  }
  sw->ri_h = rtf_malloc_array(o->ri_heights, sizeof(double));
  sw->ri_ref = rtf_malloc_array(o->ri_heights, sizeof(double));
  if (!sw->ri_h || !sw->ri_ref) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  for (size_t i = 0; i < o->ri_heights; i++) sw->ri_h[i] = hi * (double)i / (double)(o->ri_heights - 1);
  if ((st = rtf_metrics_relillum(&m, sw->film, o->ri_heights, sw->ri_h, o->ri_grid, 1, sw->ri_ref, err)))
    return rtf_error_prefix(err, st, "exact lens relative illumination");

  /* The timing batch: rays of the data set drawn at random (passing and
   * vignetted alike, as a renderer meets them). */
  size_t T = o->timing_rays;
  sw->tbuf = rtf_malloc_array(12 * T, sizeof(double));
  sw->tstatus = rtf_malloc(T);
  if (!sw->tbuf || !sw->tstatus) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  double *b = sw->tbuf;
  sw->tin = (rtf_raybatch){T, b, b + T, b + 2 * T, b + 3 * T, b + 4 * T, b + 5 * T};
  b += 6 * T;
  sw->tout = (rtf_raybatch){T, b, b + T, b + 2 * T, b + 3 * T, b + 4 * T, b + 5 * T};
  rtf_rng g;
  rtf_rng_seed(&g, o->seed, 0x7153);
  const rtf_raydata *rd = sw->rd;
  for (size_t i = 0; i < T; i++) {
    size_t j;
    int tries = 0;
    do j = (size_t)(rtf_rng_uniform(&g) * (double)rd->n) % rd->n;
    while (!isfinite(rd->in.dx[j]) && ++tries < 1000);
    sw->tin.ox[i] = rd->in.ox[j];
    sw->tin.oy[i] = rd->in.oy[j];
    sw->tin.oz[i] = rd->in.oz[j];
    sw->tin.dx[i] = rd->in.dx[j];
    sw->tin.dy[i] = rd->in.dy[j];
    sw->tin.dz[i] = rd->in.dz[j];
  }
  /* The sampling noise of one ESF: the exact lens against itself with another
   * seed. Model and exact lens share their rays, so most of this cancels in
   * their difference; it says how far either curve is from the true ESF. */
  double *again = rtf_malloc_array(sw->nesf, sizeof(double));
  if (!again) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  for (size_t k = 0; k < o->ndistances && !st; k++) {
    rtf_esf_opts e;
    esf_options(sw, k, &e);
    e.pixel_mm = sw->esf_pixel[k];
    e.seed = o->seed + 1000003;
    if (!(st = rtf_metrics_esf(&m, &e, sw->disc_z, sw->esf_r[k], sw->esf_pos[k], sw->nesf, again, err)))
      sw->esf_noise[k] = rtf_metrics_rmse(sw->nesf, again, sw->esf_ref[k]);
  }
  rtf_free(again);
  if (st) return st;
  if ((st = write_reference(sw, err))) return st;
  sw->have_ref = 1;
  logf_(sw, "exact lens: film distance %.6g mm, ESF half-width %.3g um at %g mm (sampling noise of "
        "one ESF %.2g), field edge %.4g mm (%.1f s)",
        sw->film, 1e3 * sw->esf_pos[0][sw->nesf - 1], o->distances[0], sw->esf_noise[0], hi, now_s() - t0);
  return RTF_OK;
}

/* --- one job ---------------------------------------------------------------- */

/* Timing runs the fixed batch in chunks short enough to finish inside one
 * scheduler time slice, and keeps each chunk's best time over the repeats: on
 * a shared machine a whole-batch best still carries preemptions, a per-chunk
 * best rarely does. */
#define TIMING_CHUNK 1024

typedef void (*batch_fn)(const void *ctx, const rtf_raybatch *in, rtf_raybatch *out, uint8_t *st,
                         double *ws);

static void run_model(const void *ctx, const rtf_raybatch *in, rtf_raybatch *out, uint8_t *st, double *ws) {
  rtf_model_apply_batch(ctx, 0, in, out, st, ws);
}

static void run_exact(const void *ctx, const rtf_raybatch *in, rtf_raybatch *out, uint8_t *st, double *ws) {
  (void)ws;
  rtf_tracer_trace_batch(ctx, in, out, st, NULL);
}

static rtf_raybatch sub_batch(const rtf_raybatch *b, size_t at, size_t n) {
  return (rtf_raybatch){n, b->ox + at, b->oy + at, b->oz + at, b->dx + at, b->dy + at, b->dz + at};
}

/* ns per ray: the sum over chunks of each chunk's best time. `best` holds
 * one entry per chunk. */
static double time_batch(batch_fn f, const void *ctx, rtf_sweep *sw, double *ws, double *best) {
  size_t T = sw->o.timing_rays, nch = (T + TIMING_CHUNK - 1) / TIMING_CHUNK;
  for (size_t c = 0; c < nch; c++) best[c] = INFINITY;
  double spent = 0;
  for (int rep = 0; (rep < 5 || spent < sw->o.timing_seconds) && rep < 100000; rep++) {
    for (size_t c = 0; c < nch; c++) {
      size_t at = c * TIMING_CHUNK, n = T - at < TIMING_CHUNK ? T - at : TIMING_CHUNK;
      rtf_raybatch in = sub_batch(&sw->tin, at, n), out = sub_batch(&sw->tout, at, n);
      double t0 = now_s();
      f(ctx, &in, &out, sw->tstatus + at, ws);
      double dt = now_s() - t0;
      spent += dt;
      if (dt < best[c]) best[c] = dt;
    }
  }
  double sum = 0;
  for (size_t c = 0; c < nch; c++) sum += best[c];
  return 1e9 * sum / (double)T;
}

static void fmt_num(char *buf, size_t size, double v) {
  if (isnan(v)) buf[0] = '\0';
  else snprintf(buf, size, "%.6g", v);
}

static void format_row(const rtf_sweep_row *r, char *line, size_t size) {
  char lab[128], e1[32], e2[32], pos[32], dir[32], ri[32];
  rtf_recipe_label(&r->recipe, lab, sizeof lab);
  fmt_num(e1, sizeof e1, r->esf_rmse[0]);
  fmt_num(e2, sizeof e2, r->esf_rmse[1]);
  fmt_num(pos, sizeof pos, r->pos_rms_um);
  fmt_num(dir, sizeof dir, r->dir_rms_mrad);
  fmt_num(ri, sizeof ri, r->ri_rmse);
  snprintf(line, size, "%s,%zu,%s,%s,%s,%s,%s,%zu", lab, r->ops_per_ray, pos, dir, e1, e2, ri,
           r->size_bytes);
}

static int measure(rtf_sweep *sw, const rtf_model *m, rtf_sweep_row *r, rtf_error *err) {
  const rtf_sweep_options *o = &sw->o;
  r->ops_per_ray = rtf_model_ops_per_ray(m, 0);
  r->size_bytes = rtf_model_size_bytes(m);
  rtf_eval_options eo;
  rtf_eval_options_default(&eo);
  eo.rays = o->eval_rays;
  eo.seed = o->seed;
  rtf_eval_result ev;
  int st;
  if (!sw->heldout || !rtf_eval_heldout_matches(sw->heldout, m, sw->lens, &eo)) {
    rtf_eval_heldout_free(sw->heldout);
    sw->heldout = NULL;
    if ((st = rtf_eval_heldout_new(m, sw->lens, &eo, 0, &sw->heldout, err))) return st;
  }
  if ((st = rtf_eval_heldout_judge(sw->heldout, m, &eo, &ev, err))) return st;
  r->pos_rms_um = ev.position_um.rms;
  r->dir_rms_mrad = ev.direction_mrad.rms;
  rtf_model_mapper_ctx mc = {m, 0};
  rtf_mapper mm;
  rtf_model_mapper(&mc, &mm);
  double *buf = rtf_malloc_array(sw->nesf > o->ri_heights ? sw->nesf : o->ri_heights, sizeof(double));
  if (!buf) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  for (size_t k = 0; k < RTF_SWEEP_MAX_DISTANCES; k++) {
    r->esf_rmse[k] = NAN;
    if (k >= o->ndistances) continue;
    rtf_esf_opts e;
    esf_options(sw, k, &e);
    e.pixel_mm = sw->esf_pixel[k];
    rtf_error ignored;
    /* A model through which no ray passes from the axis has no ESF: its
     * row says so with an empty field rather than failing the sweep. */
    if (rtf_metrics_esf(&mm, &e, sw->disc_z, sw->esf_r[k], sw->esf_pos[k], sw->nesf, buf, &ignored) == RTF_OK)
      r->esf_rmse[k] = rtf_metrics_rmse(sw->nesf, buf, sw->esf_ref[k]);
  }
  rtf_error ignored;
  st = rtf_metrics_relillum(&mm, sw->film, o->ri_heights, sw->ri_h, o->ri_grid, 1, buf, &ignored);
  r->ri_rmse = st ? NAN : rtf_metrics_rmse(o->ri_heights, buf, sw->ri_ref);
  rtf_free(buf);

  double *ws = rtf_malloc_array(rtf_model_workspace_size(TIMING_CHUNK), sizeof(double));
  double *best = rtf_malloc_array(o->timing_rays / TIMING_CHUNK + 1, sizeof(double));
  if (!ws || !best) {
    rtf_free(ws);
    rtf_free(best);
    return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  }
  /* Interleaved, so that both meet the same machine. */
  r->exact_ns_per_ray = time_batch(run_exact, sw->tr_out, sw, ws, best);
  r->ns_per_ray = time_batch(run_model, m, sw, ws, best);
  r->exact_ns_per_ray = fmin(r->exact_ns_per_ray, time_batch(run_exact, sw->tr_out, sw, ws, best));
  rtf_free(ws);
  rtf_free(best);
  return RTF_OK;
}

int rtf_sweep_run_job(rtf_sweep *sw, size_t i, rtf_sweep_row *row, rtf_error *err) {
  if (i >= sw->njobs) return rtf_error_set(err, RTF_ERANGE, "sweep: no job %zu (0..%zu)", i, sw->njobs - 1);
  int st;
  if (!sw->have_ref && (st = make_reference(sw, err))) return st;
  const rtf_recipe *job = &sw->jobs[i];
  rtf_build_options bo;
  rtf_recipe_build_options(job, &bo);
  /* Sweeps and model choice chart and rank poor fits too (a dense degree 1
   * is a point of the curve, not an error); their data already end on the
   * surface chosen for the lens (outsurf.h), or the one the user named,
   * which is kept (the sparse paths and the timing tracer use it too). */
  bo.check_fit = 0;
  bo.output_auto = 0;
  bo.direction_report = 0; /* judged on held-out rays below; the training report is unused */
  bo.boundary = sw->bd;
  const rtf_raydata *sets[1] = {sw->rd};
  rtf_model *m;
  rtf_build_report rep;
  double t0 = now_s();
  if ((st = rtf_build_model(sets, 1, &bo, &m, &rep, err))) return rtf_error_prefix(err, st, "job %zu", i);
  double tfit = now_s() - t0;
  rtf_sweep_row r;
  memset(&r, 0, sizeof r);
  r.recipe = *job;
  if (!job->sparse) r.recipe.terms = rep.nterms[RTF_OUT_X];
  char *mpath = job_path(sw, "models", i, "json"), *jpath = job_path(sw, "jobs", i, "csv");
  if (!mpath || !jpath) st = rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  if (!st) st = measure(sw, m, &r, err);
  if (!st) st = rtf_model_save(m, mpath, err);
  if (!st) {
    char line[512], lab[128];
    format_row(&r, line, sizeof line);
    rtf_recipe_label(&r.recipe, lab, sizeof lab);
    rtf_outfile out;
    if (!(st = rtf_outfile_open(&out, jpath, err))) {
      fprintf(out.fp, "%s\n%s,%.4g,%.4g\n", line, lab, r.ns_per_ray, r.exact_ns_per_ray);
      st = rtf_outfile_commit(&out, err);
    }
  }
  if (!st) {
    char e1[32];
    fmt_num(e1, sizeof e1, r.esf_rmse[0]);
    /* Numbered as --job and jobs/NNN.csv number them: from 0. */
    logf_(sw, "job %zu (of 0..%zu) %s degree %d terms %zu %s: fit %.1f s, %zu ops, %.3g ns/ray (exact %.3g), "
          "pos %.3g um, ESF RMSE %s, RI RMSE %.3g",
          i, sw->njobs - 1, rtf_recipe_method(job), job->sparse ? job->dictionary_degree : job->degree,
          r.recipe.terms, rtf_raypass_method_id(job->raypass),
          tfit, r.ops_per_ray, r.ns_per_ray, r.exact_ns_per_ray, r.pos_rms_um, e1[0] ? e1 : "-",
          r.ri_rmse);
  }
  rtf_model_free(m);
  rtf_free(mpath);
  rtf_free(jpath);
  if (!st && row) *row = r;
  return st;
}

/* --- reading rows and merging -------------------------------------------------- */

static int parse_field(const char **s, double *v) {
  const char *p = *s;
  if (*p == ',' || *p == '\n' || !*p) *v = NAN;
  else {
    char *end;
    *v = strtod(p, &end);
    if (end == p) return -1;
    p = end;
  }
  if (*p == ',') p++;
  else if (*p && *p != '\n') return -1;
  *s = p;
  return 0;
}

static const char *skip_fields(const char *s, int n) {
  for (int k = 0; k < n && s; k++) {
    s = strchr(s, ',');
    if (s) s++;
  }
  return s;
}

/* The two lines of a job file (allocated text; *line2 points into it). */
static int read_job_file(const rtf_sweep *sw, size_t i, char **text, char **line2, rtf_error *err) {
  char *p = job_path(sw, "jobs", i, "csv");
  if (!p) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
  int st = rtf_read_file(p, text, NULL, err);
  if (!st) {
    char *nl = strchr(*text, '\n');
    if (!nl || !strchr(nl + 1, '\n')) {
      rtf_free(*text);
      st = rtf_error_set(err, RTF_EPARSE, "%s: a job file has two lines (row, timing)", p);
    } else {
      *nl = '\0';
      *line2 = nl + 1;
      (*line2)[strcspn(*line2, "\n")] = '\0';
    }
  }
  rtf_free(p);
  return st;
}

int rtf_sweep_read_row(const rtf_sweep *sw, size_t i, rtf_sweep_row *r, rtf_error *err) {
  if (i >= sw->njobs) return rtf_error_set(err, RTF_ERANGE, "sweep: no job %zu", i);
  char *text, *l2;
  int st = read_job_file(sw, i, &text, &l2, err);
  if (st) return st;
  memset(r, 0, sizeof *r);
  r->recipe = sw->jobs[i];
  double v[8];
  const char *s = skip_fields(text, 2);
  double terms;
  int bad = !s || parse_field(&s, &terms);
  s = skip_fields(s, 1);
  for (int k = 0; k < 7 && !bad; k++) bad = !s || parse_field(&s, &v[k]);
  const char *t = skip_fields(l2, 4);
  double ns = NAN, ens = NAN;
  bad = bad || !t || parse_field(&t, &ns) || parse_field(&t, &ens);
  if (bad) {
    rtf_free(text);
    return rtf_error_set(err, RTF_EPARSE, "%s/jobs/%03zu.csv: damaged row (delete it to rerun the job)",
                         sw->dir, i);
  }
  r->recipe.terms = (size_t)terms;
  r->ops_per_ray = (size_t)v[0];
  r->pos_rms_um = v[1];
  r->dir_rms_mrad = v[2];
  r->esf_rmse[0] = v[3];
  r->esf_rmse[1] = v[4];
  r->ri_rmse = v[5];
  r->size_bytes = (size_t)v[6];
  r->ns_per_ray = ns;
  r->exact_ns_per_ray = ens;
  rtf_free(text);
  return RTF_OK;
}

static void csv_comments(const rtf_sweep *sw, FILE *fp) {
  fprintf(fp, "# raytransfer %s\n", PACKAGE_VERSION);
  if (sw->command) fprintf(fp, "# command: %s\n", sw->command);
  fprintf(fp, "# seed: %llu\n", (unsigned long long)sw->o.seed);
  fprintf(fp, "# lens %s; data set %zu rays over %zu field heights; film distance %.6g mm; "
          "ESF on axis (common random numbers) at", sw->lens->name, sw->rd->n, sw->rd->nheights, sw->film);
  for (size_t k = 0; k < sw->o.ndistances; k++) fprintf(fp, " %g mm", sw->o.distances[k]);
  fprintf(fp, " (%zu positions, %zu rays per pixel); RI at %zu heights (grid %zu); "
          "%zu held-out rays\n", sw->o.esf_points, sw->o.rays_per_pixel, sw->o.ri_heights,
          sw->o.ri_grid, sw->o.eval_rays);
}

/* Pareto front of (ns, err): sorted by ns, each point better than every
 * faster one. */
typedef struct pt {
  double ns, e;
  size_t i;
} pt;

static int cmp_pt(const void *a, const void *b) {
  const pt *p = a, *q = b;
  if (p->ns != q->ns) return p->ns < q->ns ? -1 : 1;
  if (p->e != q->e) return p->e < q->e ? -1 : 1;
  return p->i < q->i ? -1 : p->i > q->i;
}

int rtf_sweep_merge(rtf_sweep *sw, size_t *missing, rtf_error *err) {
  size_t miss = 0;
  for (size_t i = 0; i < sw->njobs; i++) {
    char *p = job_path(sw, "jobs", i, "csv");
    if (!p) return rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
    miss += !file_exists(p);
    rtf_free(p);
  }
  if (missing) *missing = miss;
  if (miss) return rtf_error_set(err, RTF_EINVAL, "%s: %zu of %zu jobs not run yet", sw->dir, miss, sw->njobs);
  rtf_sweep_row *rows = rtf_malloc_array(sw->njobs, sizeof *rows);
  pt *pts = rtf_malloc_array(sw->njobs, sizeof *pts);
  char *p1 = path_join(sw->dir, "sweep.csv"), *p2 = path_join(sw->dir, "timings.csv"),
       *p3 = path_join(sw->dir, "pareto.csv");
  int st = RTF_OK;
  rtf_outfile o1 = {0}, o2 = {0}, o3 = {0};
  if (!rows || !pts || !p1 || !p2 || !p3) {
    st = rtf_error_set(err, RTF_ENOMEM, "sweep: out of memory");
    goto done;
  }
  for (size_t i = 0; i < sw->njobs && !st; i++) st = rtf_sweep_read_row(sw, i, &rows[i], err);
  if (st) goto done;
  if ((st = rtf_outfile_open(&o1, p1, err)) || (st = rtf_outfile_open(&o2, p2, err)) ||
      (st = rtf_outfile_open(&o3, p3, err)))
    goto done;
  csv_comments(sw, o1.fp);
  fprintf(o1.fp, "%s\n", RTF_SWEEP_CSV_HEADER);
  csv_comments(sw, o2.fp);
  fprintf(o2.fp, "# wall clock, single thread: a fixed batch of %zu data-set rays in chunks of %d, "
          "each chunk's best time over repeats; the exact trace timed before and after each model "
          "(the better of the two)\n%s\n",
          sw->o.timing_rays, TIMING_CHUNK, RTF_SWEEP_TIMINGS_HEADER);
  for (size_t i = 0; i < sw->njobs && !st; i++) {
    char *text, *l2;
    if ((st = read_job_file(sw, i, &text, &l2, err))) break;
    fprintf(o1.fp, "%s\n", text);
    fprintf(o2.fp, "%s\n", l2);
    rtf_free(text);
  }
  if (st) goto done;
  csv_comments(sw, o3.fp);
  for (size_t i = 0; i < sw->njobs; i++) pts[i] = (pt){rows[i].exact_ns_per_ray, 0, i};
  qsort(pts, sw->njobs, sizeof *pts, cmp_pt);
  fprintf(o3.fp, "# models no faster model beats, per error measure; exact trace %.4g ns per ray "
          "(median over the jobs)\nerror,method,degree,terms,raypass,ns_per_ray,value\n",
          pts[sw->njobs / 2].ns);
  for (int metric = 0; metric < 2; metric++) {
    size_t n = 0;
    for (size_t i = 0; i < sw->njobs; i++) {
      double e = metric ? rows[i].pos_rms_um : rows[i].esf_rmse[0];
      if (!isnan(e) && !isnan(rows[i].ns_per_ray)) pts[n++] = (pt){rows[i].ns_per_ray, e, i};
    }
    qsort(pts, n, sizeof *pts, cmp_pt);
    double best = INFINITY;
    for (size_t k = 0; k < n; k++) {
      if (!(pts[k].e < best)) continue;
      best = pts[k].e;
      char lab[128];
      rtf_recipe_label(&rows[pts[k].i].recipe, lab, sizeof lab);
      fprintf(o3.fp, "%s,%s,%.4g,%.6g\n", metric ? "pos_rms_um" : "esf_rmse_1", lab, pts[k].ns, pts[k].e);
    }
  }
  if (!(st = rtf_outfile_commit(&o1, err)) && !(st = rtf_outfile_commit(&o2, err)))
    st = rtf_outfile_commit(&o3, err);
done:
  if (st) {
    rtf_outfile_abort(&o1);
    rtf_outfile_abort(&o2);
    rtf_outfile_abort(&o3);
  }
  rtf_free(rows);
  rtf_free(pts);
  rtf_free(p1);
  rtf_free(p2);
  rtf_free(p3);
  return st;
}

/* --- renders ------------------------------------------------------------------ */

const rtf_lens *rtf_sweep_lens(const rtf_sweep *sw) { return sw->lens; }
char *rtf_sweep_model_path(const rtf_sweep *sw, size_t i) { return job_path(sw, "models", i, "json"); }

void rtf_sweep_render_opts_default(rtf_sweep_render_opts *o) {
  memset(o, 0, sizeof *o);
  o->seed = 1;
  o->film_distance_mm = NAN;
}

/* Film distance that focuses an object `focus_mm` from the film (pbrt-v4's
 * focusdistance): the object lies focus - film - thickness in front of the
 * scene-side vertex, so a few fixed-point steps settle it. */
static int focus_from_film(const rtf_lens *L, double focus_mm, double *film, rtf_error *err) {
  double fd = L->image_distance > 0 ? L->image_distance : 50;
  for (int k = 0; k < 50; k++) {
    double obj = focus_mm - fd - L->thickness, nfd;
    if (!(obj > 0))
      return rtf_error_set(err, RTF_EINVAL, "focus distance %g mm is inside the lens", focus_mm);
    int st = rtf_lens_focus(L, RTF_LENS_REF_WAVELENGTH_NM, obj, &nfd, err);
    if (st) return st;
    if (fabs(nfd - fd) < 1e-9) {
      fd = nfd;
      break;
    }
    fd = nfd;
  }
  *film = fd;
  return RTF_OK;
}

static int render_one(const rtf_scene *s, const rtf_mapper *m, double film, const rtf_sweep_render_opts *o,
                      rtf_image **img, rtf_error *err) {
  rtf_camera_film cf = {s->film.xres, s->film.yres, s->film.diagonal_mm};
  rtf_lens_camera_opts lo = {film, 1e-3, {0, 0, 0}};
  rtf_camera *cam;
  int st = rtf_camera_new_lens(s->camera.world_from_camera, m, &cf, &lo, &cam, err);
  if (st) return st;
  rtf_render_opts ro;
  rtf_render_opts_default(&ro);
  if (o->spp) ro.spp = o->spp;
  ro.seed = o->seed ? o->seed : 1;
  ro.threads = o->threads;
  st = rtf_render(s, cam, &ro, img, err);
  rtf_camera_free(cam);
  return st;
}

/* Load a scene and the film distance its renders use: the option's, or the
 * exact lens focused where the scene's camera focuses (10 m without one). */
static int open_scene(const rtf_lens *lens, const char *scene, const rtf_sweep_render_opts *o,
                      rtf_scene **sp, double *film, rtf_error *err) {
  int st = rtf_scene_load(scene, sp, err);
  if (st) return st;
  *film = o->film_distance_mm;
  if (isnan(*film)) {
    const rtf_scene *s = *sp;
    double focus_mm = s->camera.kind == RTF_SCENE_CAMERA_REALISTIC ? 1000 * s->camera.focus_distance_m : 10000;
    if ((st = focus_from_film(lens, focus_mm, film, err))) {
      rtf_scene_free(*sp);
      *sp = NULL;
    }
  }
  return st;
}

int rtf_sweep_render(const rtf_lens *lens, const rtf_model *model, const char *scene,
                     const rtf_sweep_render_opts *o, rtf_image **side, rtf_image **exact,
                     rtf_image **approx, double *rmse, double *film_out, rtf_error *err) {
  rtf_sweep_render_opts def;
  if (!o) {
    rtf_sweep_render_opts_default(&def);
    o = &def;
  }
  rtf_scene *s;
  double film;
  int st = open_scene(lens, scene, o, &s, &film, err);
  if (st) return st;
  rtf_tracer *tr = NULL;
  rtf_image *a = NULL, *b = NULL, *c = NULL;
  if (!(st = rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, NULL, &tr, err))) {
    rtf_mapper m;
    rtf_tracer_mapper(tr, &m);
    st = render_one(s, &m, film, o, &a, err);
  }
  if (!st) {
    rtf_model_mapper_ctx mc = {model, 0};
    rtf_mapper m;
    rtf_model_mapper(&mc, &m);
    st = render_one(s, &m, film, o, &b, err);
  }
  size_t w = a ? a->width : 0, h = a ? a->height : 0, gap = 2;
  if (!st) st = rtf_image_new(3 * w + 2 * gap, h, &c, err);
  if (!st) {
    double se = 0, sr = 0;
    for (size_t y = 0; y < h; y++)
      for (size_t x = 0; x < w; x++)
        for (int k = 0; k < 3; k++) {
          float va = a->px[3 * (y * w + x) + k], vb = b->px[3 * (y * w + x) + k];
          c->px[3 * (y * c->width + x) + k] = va;
          c->px[3 * (y * c->width + x + w + gap) + k] = vb;
          /* Four times the difference: small errors must show at the same exposure. */
          c->px[3 * (y * c->width + x + 2 * (w + gap)) + k] = 4 * fabsf(va - vb);
          se += (double)(va - vb) * (va - vb);
          sr += (double)va * va;
        }
    for (size_t y = 0; y < h; y++)
      for (size_t g = 0; g < gap; g++)
        for (int k = 0; k < 3; k++) {
          c->px[3 * (y * c->width + w + g) + k] = 1e9f; /* white separators */
          c->px[3 * (y * c->width + 2 * w + gap + g) + k] = 1e9f;
        }
    if (rmse) *rmse = sr > 0 ? sqrt(se / sr) : NAN;
    if (film_out) *film_out = film;
  }
  rtf_tracer_free(tr);
  rtf_scene_free(s);
  if (st || !exact) rtf_image_free(a);
  else *exact = a;
  if (st || !approx) rtf_image_free(b);
  else *approx = b;
  if (st) rtf_image_free(c);
  else *side = c;
  return st;
}

int rtf_sweep_render_noise(const rtf_lens *lens, const char *scene, const rtf_sweep_render_opts *o,
                           double *rmse, rtf_error *err) {
  rtf_sweep_render_opts def;
  if (!o) {
    rtf_sweep_render_opts_default(&def);
    o = &def;
  }
  rtf_scene *s;
  double film;
  int st = open_scene(lens, scene, o, &s, &film, err);
  if (st) return st;
  rtf_tracer *tr = NULL;
  rtf_image *a = NULL, *b = NULL;
  if (!st) st = rtf_tracer_new(lens, RTF_LENS_REF_WAVELENGTH_NM, NULL, &tr, err);
  if (!st) {
    rtf_mapper m;
    rtf_tracer_mapper(tr, &m);
    rtf_sweep_render_opts o2 = *o;
    o2.seed = (o->seed ? o->seed : 1) + 1;
    if (!(st = render_one(s, &m, film, o, &a, err))) st = render_one(s, &m, film, &o2, &b, err);
  }
  if (!st) {
    double se = 0, sr = 0;
    for (size_t i = 0; i < 3 * a->width * a->height; i++) {
      se += (double)(a->px[i] - b->px[i]) * (a->px[i] - b->px[i]);
      sr += (double)a->px[i] * a->px[i];
    }
    *rmse = sr > 0 ? sqrt(se / sr) : NAN;
  }
  rtf_image_free(a);
  rtf_image_free(b);
  rtf_tracer_free(tr);
  rtf_scene_free(s);
  return st;
}
