/* refine.h: polish a fitted model's polynomial coefficients against an
 * image-space objective with Ceres (lib/nlls.h): where rays land on planes at
 * given object distances, not where they cross the output plane. The least
 * squares fit weighs a direction error like a position error; an image lands a
 * direction error multiplied by the distance. Data only (the black-box rule):
 * the true landing points come from the data set's output rays. */
#ifndef RTF_REFINE_H
#define RTF_REFINE_H

#include <stddef.h>

#include "error.h"
#include "fit.h"
#include "model.h"

typedef struct rtf_refine_options {
  const double *distances;  /* object planes, mm in front of the scene-side vertex */
  size_t ndistances;        /* 1..8 */
  size_t max_rays;          /* rays in the objective (every k-th sample); default 4000 */
  int max_iterations;       /* default 50 */
} rtf_refine_options;

typedef struct rtf_refine_report {
  double before_um, after_um;       /* RMS landing error on the training rays */
  double heldout_before_um, heldout_after_um; /* on held-out rays (NaN without) */
  int iterations;
  int converged;
  size_t parameters, residuals;
} rtf_refine_report;

/* Refine out x, y, dx, dy of wavelength `wl` of `model` in place (its term
 * sets are kept; only coefficients change). `train` and `heldout` (may be
 * NULL) are rotated samples (build.h: rtf_build_samples). The model is changed
 * only if the training objective improved. Errors: RTF_EINVAL (no distance,
 * an output plane that is not flat: a model with an outz polynomial),
 * RTF_ENOMEM, and what Ceres reports (RTF_ENOCONV leaves the model as it was). */
int rtf_refine_model(rtf_model *model, size_t wl, const rtf_samples *train,
                     const rtf_samples *heldout, const rtf_refine_options *opt,
                     rtf_refine_report *rep, rtf_error *err);

#endif
