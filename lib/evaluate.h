/* evaluate.h: how far a model is from the lens: ray-space errors on rays the
 * model never saw, pass/fail confusion, and the error of the exported
 * monomials evaluated in single precision (as pbrt-v4 does by default). The
 * exact lens judges; it never builds (the black-box rule). */
#ifndef RTF_EVALUATE_H
#define RTF_EVALUATE_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "lens.h"
#include "model.h"
#include "raydata.h"

typedef struct rtf_eval_options {
  size_t rays;         /* random rays when judging against a lens; default 20,000 */
  uint64_t seed;       /* default 1 */
  double wavelength_nm;/* default: the model's first wavelength */
  /* Judging against a lens: sample heights over [0, S * max height] and each
   * direction component over S times its fitted interval about the interval's
   * centre, to see what the model does outside its domain (default 1). */
  double domain_scale;
  /* Apply the model without its domain check, as pbrt-v4's raytransfer camera
   * does: only the ray-pass function refuses rays (default 0). */
  int raypass_only;
  /* Judge the file as pbrt-v4's raytransfer camera maps rays (pbrtview.h)
   * instead of the model: the model still says where to sample, at which
   * wavelength and onto which output surface (default NULL). */
  const struct rtf_pbrtview *pbrt;
  /* Map the rays one at a time (rtf_model_apply, rtf_tracer_trace) instead
   * of in blocks of RTF_MAPPER_BATCH (rtf_model_apply_batch and _f,
   * rtf_tracer_trace_batch): the same rays in the same order, the reference
   * the blocks are tested and timed against (default 0). */
  int ray_by_ray;
  /* Judging against a lens: rays from a sensor instead of the direction box
   * (default film_w_mm = 0: the box). With film_w_mm, film_h_mm > 0, each
   * ray leaves a point uniform over the film rectangle (centred on the axis,
   * film_distance_mm behind the sensor-side vertex; points beyond
   * film_clip_mm from the axis drawn again, 0: none) toward a point uniform
   * over the input-plane disc of the model's fitted height: the rays a
   * renderer with that sensor asks the model for, and no others (rays of the
   * box that no film point sends may lie where the lens's map is singular,
   * raydata.h). domain_scale must be 1. */
  double film_distance_mm, film_w_mm, film_h_mm, film_clip_mm;
} rtf_eval_options;

void rtf_eval_options_default(rtf_eval_options *o);

typedef struct rtf_eval_stat {
  double rms, max;
} rtf_eval_stat;

typedef struct rtf_eval_result {
  size_t rays;                 /* rays judged */
  size_t both_pass;            /* rays the model and the lens both pass */
  rtf_eval_stat position_um;   /* distance of the landing points, µm */
  rtf_eval_stat direction_mrad;/* angle between the unit directions, mrad */
  /* Per output: x, y, z in µm; dx, dy, dz in 1e-3 (direction units). */
  rtf_eval_stat outputs[RTF_OUT_COUNT];
  size_t tp, fp, fn, tn;       /* pass/fail: model vs lens (positive = passes) */
  size_t refused;              /* of the model's fails, those refused (out of domain) */
  rtf_eval_stat float32_position_um; /* the model in single precision
                                        (rtf_model_apply_batch_f) vs the lens */
  /* Rays outside the fitted domain (only with domain_scale > 1): how many, how
   * many the lens and the model pass, and the position error of those both
   * pass (the model extrapolating). */
  size_t outside, outside_lens_pass, outside_model_pass, outside_both_pass;
  rtf_eval_stat outside_position_um;
  /* With opt->pbrt: rays for which pbrt-v4 warns "Problematic ray fitting"
   * (1 - dx^2 - dy^2 < 0; it renders them with |.| under the root). */
  size_t problematic;
} rtf_eval_result;

/* Judge against the exact lens: rays at heights uniform over the model's
 * fitted range and directions uniform over its fitted direction box (or, for a
 * model without a recorded domain, over what the lens passes), both widened
 * by opt->domain_scale, or rays from a film rectangle (opt->film_w_mm),
 * traced through both. Errors: RTF_EINVAL (no wavelength, no domain and no
 * way to find one, domain_scale below 1 or not finite, a film in front of
 * the input plane or a film with domain_scale above 1), RTF_ENOMEM. */
int rtf_eval_lens(const rtf_model *model, const rtf_lens *lens, const rtf_eval_options *opt,
                  rtf_eval_result *res, rtf_error *err);

/* Held-out rays traced once, for judging many models against one lens (model
 * choice, sweeps): rtf_eval_lens is rtf_eval_heldout_new (storing nothing:
 * one judge traces its rays as it goes), _judge and _free, and judging a
 * model on a stored set gives rtf_eval_lens's result for it to the bit in
 * every field (the same rays in the same blocks, one loop for both).
 *
 * A set depends on the lens, on the options that say which rays are drawn
 * (rays, seed, domain_scale, ray_by_ray, the film) and on four things of the
 * model it was built from: the wavelength it is traced at, its output
 * surface, its input plane (planeoffsetinput) and the box the rays are drawn
 * over (its fitted domain widened by domain_scale; from a film only the
 * input disc, the domain's max_height). Models that share these share a
 * set, whatever their polynomials, ray-pass function or thickness (the
 * thickness only shifts the exact output z, at judging). raypass_only and
 * pbrt act on the model's side and may differ from judge to judge.
 * rtf_eval_heldout_matches says whether a model and options fit a set;
 * rtf_eval_heldout_judge refuses (RTF_EINVAL, naming what differs) rather
 * than judge a model on rays drawn for another.
 *
 * Memory: the inputs are drawn again at every judge from the seed (cheap);
 * the set keeps one bit per drawn ray (passes the lens or not: what the
 * false-positive count needs) and the exact output of each passing ray (six
 * doubles). At most 48 bytes per `rays` and, from a film (where up to 1000
 * times `rays` are drawn), 125 bytes more: about 3.5 MB for the default
 * 20,000 rays. A set whose worst case exceeds max_bytes (0: the default
 * RTF_EVAL_HELDOUT_MAX_BYTES) stores nothing and traces the rays again at
 * every judge instead, with the same results. The lens must outlive the set.
 * A stored set is only read by judging: threads may judge on one at once. */
#define RTF_EVAL_HELDOUT_MAX_BYTES ((size_t)256 << 20)
typedef struct rtf_eval_heldout rtf_eval_heldout;

/* Draw and trace the held-out rays for `model` (as rtf_eval_lens would).
 * Errors: rtf_eval_lens's (before any ray is traced), RTF_ENOMEM. */
int rtf_eval_heldout_new(const rtf_model *model, const rtf_lens *lens, const rtf_eval_options *opt,
                         size_t max_bytes, rtf_eval_heldout **out, rtf_error *err);
void rtf_eval_heldout_free(rtf_eval_heldout *h);
/* 1 when judging `model` against `lens` with `opt` would draw the rays of
 * the set, 0 otherwise (also for options rtf_eval_lens refuses). */
int rtf_eval_heldout_matches(const rtf_eval_heldout *h, const rtf_model *model, const rtf_lens *lens,
                             const rtf_eval_options *opt);
/* rtf_eval_lens(model, the set's lens, opt) on the set's rays. Errors:
 * rtf_eval_lens's, and RTF_EINVAL when the model or options do not fit the
 * set. */
int rtf_eval_heldout_judge(const rtf_eval_heldout *h, const rtf_model *model, const rtf_eval_options *opt,
                           rtf_eval_result *res, rtf_error *err);

typedef struct rtf_eval_heldout_stats {
  int stored;       /* 0: over the bound, traced again at every judge */
  size_t drawn;     /* rays drawn */
  size_t passing;   /* of them, those the lens passes */
  size_t bytes;     /* memory the set holds for them */
  double seconds;   /* wall-clock: drawing and tracing them */
} rtf_eval_heldout_stats;
void rtf_eval_heldout_info(const rtf_eval_heldout *h, rtf_eval_heldout_stats *s);

/* Judge against a ray data set (its outputs are the truth). */
int rtf_eval_rays(const rtf_model *model, const rtf_raydata *rd, const rtf_eval_options *opt,
                  rtf_eval_result *res, rtf_error *err);

/* Thickness differences beyond this (mm, or this fraction of the lens's
 * thickness if larger) mean a model of another lens: far above the rounding
 * of published files (the paper's Double Gauss file says 75.67388 mm for the
 * prescription's 75.674 mm), far below any two different designs. */
#define RTF_EVAL_THICKNESS_TOL_MM 0.01
#define RTF_EVAL_THICKNESS_TOL_REL 1e-4

/* Why judging `model` against `lens` may be meaningless though it runs: the
 * model's planes are placed from its own thickness, so a model made from
 * another lens (16.55 mm against 102.78 mm) reports millimetres of "error"
 * that are the wrong lens, not the fit. Writes up to max messages into msgs;
 * returns how many it wrote (0: nothing to say). */
size_t rtf_eval_lens_warnings(const rtf_model *model, const rtf_lens *lens,
                              char (*msgs)[RTF_ERROR_MSG_MAX], size_t max);

#endif
