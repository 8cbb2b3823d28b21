/* sweep.h: speed against accuracy for one lens: fit dense models over a range
 * of degrees and sparse models over a range of term budgets from one ray data
 * set, and judge each against the exact lens (held-out ray error, edge-spread
 * and relative-illumination RMSE, operation count, size, timing). A sweep
 * lives in a folder; every job writes its own row atomically, so a sweep can be
 * interrupted, resumed, or spread over many processes, and the merged
 * sweep.csv never depends on how it was run.
 *
 * Folder layout: DIR/sweep.conf (the canonical parameters; a later run with
 * other parameters is refused), DIR/rays.bin (the data set), DIR/jobs/NNN.csv
 * (one job: its sweep row, then its timing row), DIR/models/NNN.json (the
 * model of job NNN), and after merging DIR/sweep.csv, DIR/timings.csv,
 * DIR/pareto.csv. Deterministic columns never mix with timings. A sweep
 * object is used from one thread; jobs themselves use OpenMP where the
 * library does. */
#ifndef RTF_SWEEP_H
#define RTF_SWEEP_H

#include <stddef.h>
#include <stdint.h>

#include "build.h"
#include "recipe.h"
#include "error.h"
#include "esf.h"
#include "image.h"
#include "lens.h"
#include "mapper.h"
#include "raydata.h"

#define RTF_SWEEP_MAX_DISTANCES 2

/* The header of sweep.csv and timings.csv (without newline). */
#define RTF_SWEEP_CSV_HEADER \
  "method,degree,terms,raypass,ops_per_ray,pos_rms_um,dir_rms_mrad,esf_rmse_1,esf_rmse_2,ri_rmse,size_bytes"
#define RTF_SWEEP_TIMINGS_HEADER "method,degree,terms,raypass,ns_per_ray,exact_ns_per_ray"

/* The jobs of a sweep are recipes (recipe.h): `base` with one dense degree,
 * or one selector and term budget, and one ray-pass method each. */
typedef struct rtf_sweep_options {
  /* What every job shares: dictionary degree, parity, ray-pass distance,
   * and the output surface the data set's rays end on (the data set is
   * traced to it; the plan's own output fields are ignored). */
  rtf_recipe base;
  const int *degrees;          /* dense degrees (may be empty) */
  size_t ndegrees;
  const rtf_select_method *const *selectors; /* greedy selectors (may be empty) */
  size_t nselectors;
  const size_t *terms;         /* sparse budgets */
  size_t nterms;
  const rtf_raypass_method *const *raypass; /* at least one */
  size_t nraypass;
  double distances[RTF_SWEEP_MAX_DISTANCES]; /* object distances from the scene-side vertex, mm */
  size_t ndistances;           /* 1 or 2 */
  double film_distance_mm;     /* NAN: focus the lens at distances[0] */
  size_t rays_per_pixel;       /* ESF (default RTF_ESF_RAYS_PER_PIXEL, esf.h) */
  size_t esf_points;           /* ESF positions across the edge (default 81) */
  size_t ri_heights;           /* relative-illumination heights (default 41) */
  size_t ri_grid;              /* relative-illumination grid (default RTF_RELILLUM_GRID) */
  size_t eval_rays;            /* held-out rays for rtf_eval_lens (default 20000) */
  size_t timing_rays;          /* fixed batch timed per model (default 65536) */
  double timing_seconds;       /* least time spent timing each (default 0.2) */
  rtf_raydata_plan plan;       /* data set, when DIR/rays.bin does not exist */
  uint64_t seed;               /* default 1 */
  /* The command line this sweep stands for, for the CSV files' "# command:"
   * comment (copied; NULL: no such line). Not part of DIR/sweep.conf, which
   * holds the parameters themselves: two spellings of one sweep share a
   * folder. */
  const char *command;
} rtf_sweep_options;

/* Defaults above, plus the paper's data-set plan, and the jobs of a sweep
 * nobody narrowed: dense degrees 1-16, OLS and OMP over budgets 5-200 in
 * steps of 5, one ray-pass method (minimal ellipses); distances 1000 and
 * 2000 mm. The lists are static: never free them. */
void rtf_sweep_options_default(rtf_sweep_options *o);
/* Smaller everything for a sweep of minutes: 21 heights x 12 rings, 500 rays
 * per pixel, 61 ESF positions, 25 RI heights on a 64 grid, 5000 held-out
 * rays. Keeps the job lists. */
void rtf_sweep_options_quick(rtf_sweep_options *o);

/* The jobs of a sweep in their fixed order: per ray-pass method, the dense
 * degrees, then each selector over the budgets. *jobs is rtf_malloc'ed.
 * Errors: RTF_EINVAL (no jobs, no ray-pass), RTF_ENOMEM. */
int rtf_sweep_jobs(const rtf_sweep_options *o, rtf_recipe **jobs, size_t *n, rtf_error *err);

/* What one job measured. NAN where not measured (a second ESF distance that
 * was not asked for, an ESF the model cannot produce). */
typedef struct rtf_sweep_row {
  rtf_recipe recipe;    /* a dense one's `terms`: the terms its x polynomial has */
  size_t ops_per_ray, size_bytes;
  double pos_rms_um, dir_rms_mrad;
  double esf_rmse[RTF_SWEEP_MAX_DISTANCES];
  double ri_rmse;
  double ns_per_ray, exact_ns_per_ray;  /* wall clock: never in sweep.csv */
} rtf_sweep_row;

typedef struct rtf_sweep rtf_sweep;

/* Called after each step with a line of text for people (the tool prints it). */
typedef void (*rtf_sweep_log_fn)(void *user, const char *line);

/* Open (or start) the sweep in `dir` for `lens` (a path or short name): make
 * the folders, write or check DIR/sweep.conf (the lens, the measures, the
 * data-set plan and each job's recipe) against the options, load
 * DIR/rays.bin or generate and write it. `log` (optional) hears about the
 * data set. Options are copied. Errors: RTF_EINVAL (bad options; a folder
 * holding a sweep with other parameters, message names the first difference),
 * RTF_EIO, and what loading the lens and generating rays return. */
int rtf_sweep_open(const char *dir, const char *lens, const rtf_sweep_options *o,
                   rtf_sweep_log_fn log, void *user, rtf_sweep **sw, rtf_error *err);
void rtf_sweep_free(rtf_sweep *sw);

size_t rtf_sweep_njobs(const rtf_sweep *sw);
const rtf_recipe *rtf_sweep_job_at(const rtf_sweep *sw, size_t i);
/* The command line given in the options (NULL when none). */
const char *rtf_sweep_command(const rtf_sweep *sw);
/* The film distance used for every ESF and relative illumination (mm). */
double rtf_sweep_film_distance(const rtf_sweep *sw);
/* The data set (owned by the sweep). */
const rtf_raydata *rtf_sweep_data(const rtf_sweep *sw);
/* Whether job i has its row on disk (0 also when memory runs out). */
int rtf_sweep_job_done(const rtf_sweep *sw, size_t i);

/* Run job i: fit, judge, time, and write DIR/models/NNN.json and
 * DIR/jobs/NNN.csv atomically. The exact lens's ESF and relative
 * illumination are computed on the first job a sweep object runs and kept.
 * `row` (optional) gets the numbers. Errors: RTF_ERANGE (no such job), what
 * fitting and measuring return, RTF_EIO. */
int rtf_sweep_run_job(rtf_sweep *sw, size_t i, rtf_sweep_row *row, rtf_error *err);

/* Combine the job files into DIR/sweep.csv, DIR/timings.csv and
 * DIR/pareto.csv (the Pareto front of ESF RMSE at the first distance, and of
 * landing-position RMS, against ns per ray). `missing` (optional) gets the
 * number of jobs not yet run; sweep.csv is written only when it is 0.
 * Errors: RTF_EINVAL (jobs missing), RTF_EPARSE (a damaged job file), RTF_EIO. */
int rtf_sweep_merge(rtf_sweep *sw, size_t *missing, rtf_error *err);

/* Read row i back from its job file. Errors: RTF_EIO, RTF_EPARSE. */
int rtf_sweep_read_row(const rtf_sweep *sw, size_t i, rtf_sweep_row *row, rtf_error *err);

/* A scene rendered through the exact lens and through a model with the same
 * camera placement, film and samples, and the two side by side with their
 * difference: exact | model | 4 x |exact - model|. Both at the full aperture
 * the model was fitted on (the scene's aperture is not used: a model has no
 * stop to close). */
typedef struct rtf_sweep_render_opts {
  size_t spp;              /* 0: the scene's */
  uint64_t seed;           /* default 1 */
  int threads;             /* 0: all */
  double film_distance_mm; /* NAN: focused at the scene camera's focus distance
                              (measured from the film, as pbrt-v4's), else 10 m */
} rtf_sweep_render_opts;

void rtf_sweep_render_opts_default(rtf_sweep_render_opts *o);

/* Render `scene` (a pbrt-v4 subset file) both ways. *side (3 W + 2 gap pixels
 * wide) and, optionally, *exact and *approx are new images; *rmse (optional)
 * the RMS difference of the two linear images relative to the exact image's
 * RMS value; *film (optional) the film distance used. Errors: what loading
 * the scene, building the cameras and rendering return. */
int rtf_sweep_render(const rtf_lens *lens, const rtf_model *model, const char *scene,
                     const rtf_sweep_render_opts *o, rtf_image **side, rtf_image **exact,
                     rtf_image **approx, double *rmse, double *film, rtf_error *err);

/* The sampling noise of such a comparison: the scene through the exact lens
 * twice, with seeds o->seed and o->seed + 1, as a relative RMS difference
 * (what rtf_sweep_render's *rmse would be for a perfect model). */
int rtf_sweep_render_noise(const rtf_lens *lens, const char *scene, const rtf_sweep_render_opts *o,
                           double *rmse, rtf_error *err);

/* The lens of a sweep (owned by it). */
const rtf_lens *rtf_sweep_lens(const rtf_sweep *sw);
/* Path of job i's model (rtf_malloc'ed; the caller frees it). */
char *rtf_sweep_model_path(const rtf_sweep *sw, size_t i);

#endif
