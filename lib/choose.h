/* choose.h: the model sized to the scene: the cheapest model (by operation
 * count per ray) whose errors, in pixels of a given sensor, stay below a
 * tolerance over the part of the image circle that sensor covers (paper
 * sections 6.2 and 6.4). The data set spans only the rays the sensor sends:
 * the input-plane heights they reach and, at each, the directions from film
 * points within the sensor's half-diagonal (raydata.h, film_radius_mm); the
 * held-out rays leave points of the sensor (rtf_eval_options.film_w_mm).
 * Candidates are tried from cheap to dear and the search stops as soon as
 * nothing cheaper can come; when none meets the tolerance and the sparse
 * ones have stopped improving, the sparse budgets are tried again over a
 * dictionary of a higher degree. The exact lens makes the data set and
 * judges; the fits read only the data (the black-box rule). */
#ifndef RTF_CHOOSE_H
#define RTF_CHOOSE_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "lens.h"
#include "model.h"
#include "raydata.h"
#include "recipe.h"

#define RTF_CHOOSE_MAX_DISTANCES 4

typedef struct rtf_choose_options {
  double sensor_w_mm, sensor_h_mm;  /* the sensor, centred on the axis */
  double pixel_um;                  /* pixel pitch */
  double tolerance_px;              /* largest error allowed, pixels (default 0.25) */
  double distances[RTF_CHOOSE_MAX_DISTANCES]; /* ESF object distances (default 1000 mm) */
  size_t ndistances;
  double film_distance_mm;          /* NAN: focused at distances[0] */
  double off_axis;                  /* off-axis ESF at this fraction of the half-diagonal
                                       (default 0.7) */
  int max_dense_degree;             /* dense candidates 1..this (default 15) */
  const size_t *budgets;            /* sparse budgets per output, ascending
                                       (default, and NULL: 5, 10, 15, 20, 30, 40, 60, 80,
                                       100, 120, 160: one greedy path serves them all) */
  size_t nbudgets;
  /* When no model meets the tolerance and the sparse models' position RMS
   * has stopped falling above it, the dictionary's degree is raised by 6 at
   * a time up to this, and the sparse budgets tried again (default 21; at or
   * below base.dictionary_degree: never raised). */
  int max_dictionary_degree;
  /* What every candidate shares (recipe.h): dictionary degree, parity,
   * ray-pass distance, and the output surface the data set is traced to.
   * Default: rtf_recipe_default. */
  rtf_recipe base;
  /* Greedy selectors tried after the dense degrees, in turn (default OLS
   * alone; none: dense candidates only). */
  const rtf_select_method *const *selectors;
  size_t nselectors;
  /* Ray-pass functions to try in turn: the cheapest model over all of them
   * wins, ties to the earlier function (default rtf_raypass_auto alone: each
   * model gets the function that misclassifies fewest held-out rays). */
  const rtf_raypass_method *const *raypass;
  size_t nraypass;
  size_t rays_per_pixel;            /* ESF, to start with (default 2000): raised fourfold
                                       while a verdict would rest on an ESF shift whose
                                       noise (common random numbers, three seeds)
                                       exceeds a quarter of the tolerance */
  size_t max_rays_per_pixel;        /* ... up to this (default 512000); beyond,
                                       RTF_ERANGE: no model is judged */
  size_t esf_points;                /* positions per ESF (default 101) */
  size_t eval_rays;                 /* held-out rays (default 20000) */
  rtf_raydata_plan plan;            /* heights and rings of the data set (default 31 x 16;
                                       max_height is set from the sensor) */
  uint64_t seed;                    /* default 1 */
} rtf_choose_options;

void rtf_choose_options_default(rtf_choose_options *o);

/* One model tried. Errors in pixels; esf_shift_px the largest shift of the
 * 10 %, 50 % or 90 % point over every ESF (distances x on/off axis). */
typedef struct rtf_choose_candidate {
  rtf_recipe recipe;          /* a dense one's `terms`: the terms its x polynomial has */
  size_t ops_per_ray, size_bytes;
  double pos_rms_px, esf_shift_px;
  double esf_noise_px;        /* how far its ESF shifts move with other random numbers
                                 (model and lens on the same ones); NAN: no ESF */
  size_t esf_rays_per_pixel;  /* judged at */
  int passes;
  double fit_seconds;         /* wall-clock: fitting it */
  double judge_seconds;       /* wall-clock: its held-out rays and ESFs */
} rtf_choose_candidate;

typedef struct rtf_choose_result {
  rtf_choose_candidate *cand; /* in the order tried */
  size_t ncand;
  size_t chosen;              /* index into cand; ncand when none passes */
  double half_diagonal_mm;    /* of the sensor as judged: clipped to the image circle */
  double sensor_half_diagonal_mm; /* of the sensor as given */
  int clipped;                /* 1: the sensor reaches beyond the image circle, whose
                                 radius half_diagonal_mm then is */
  double max_input_height_mm; /* the data set's largest field height */
  double film_distance_mm;
  size_t data_rays;
  double esf_noise_px;        /* the largest noise of the ESF shift a verdict rested on
                                 (candidates within the position tolerance): at most a
                                 quarter of the tolerance */
  double esf_seed_noise_px;   /* how far the exact ESF points move with other seeds */
  size_t esf_rays_per_pixel;  /* the rays per pixel the ESFs were judged at last */
  int raised_degree;          /* 0, or the highest dictionary degree the sparse
                                 budgets were tried again at (options'
                                 max_dictionary_degree) */
  /* Wall-clock seconds by stage: image circle and field, data set and
   * boundary, the exact ESFs and their noise floor, all candidates. */
  double setup_seconds, data_seconds, reference_seconds, candidates_seconds;
  /* The held-out rays (evaluate.h, rtf_eval_heldout): how often they were
   * drawn and traced (1 when every candidate shared them), the seconds that
   * took (part of candidates_seconds), and the bytes the last set kept (0
   * with heldout_stored 0: over the bound, traced at every judge). */
  size_t heldout_builds, heldout_bytes;
  int heldout_stored;
  double heldout_seconds;
} rtf_choose_result;

/* Log lines for people (as the sweep's). */
typedef void (*rtf_choose_log_fn)(void *user, const char *line);

/* Choose. *model (the chosen one) is the caller's; res->cand is filled
 * whether or not a model passes (free with rtf_choose_result_free). Errors:
 * RTF_EINVAL (bad options), RTF_ERANGE (no candidate meets the tolerance:
 * res says how close they came; *model is NULL), and what generating,
 * fitting and measuring return. */
int rtf_choose_model(const rtf_lens *lens, const rtf_choose_options *o, rtf_choose_log_fn log,
                     void *user, rtf_model **model, rtf_choose_result *res, rtf_error *err);
void rtf_choose_result_free(rtf_choose_result *res);

#endif
