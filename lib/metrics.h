/* metrics.h: how far a model's answers are from the exact lens's, measured
 * one way for every command: the landing error and angle between two output
 * rays, the pass/fail confusion of a model against the lens, edge-spread
 * functions by common random numbers and the level crossings and RMSE that
 * compare them, and relative illumination that counts "nothing passes" as
 * zero light. rtf eval (through evaluate.c), rtf sweep and rtf choose all
 * measure through here, so a number means the same in each. Reentrant
 * (the ESF uses OpenMP inside). */
#ifndef RTF_METRICS_H
#define RTF_METRICS_H

#include <stddef.h>

#include "error.h"
#include "esf.h"
#include "mapper.h"
#include "trace.h"

/* Landing error: distance between the two rays' origins (on the same output
 * surface), um. */
double rtf_metrics_landing_um(const rtf_ray *model, const rtf_ray *truth);
/* Angle between two unit directions, mrad, by atan2(|a x b|, a.b) (accurate
 * at tiny angles, where acos is not). */
double rtf_metrics_angle_mrad(const double a[3], const double b[3]);

/* Pass/fail of a model against the lens; positive = passes. */
typedef struct rtf_metrics_confusion {
  size_t tp, fp, fn, tn;
} rtf_metrics_confusion;
void rtf_metrics_confusion_add(rtf_metrics_confusion *c, int model_pass, int lens_pass);
/* Share of rays the two classify differently, (fp + fn) / all; NAN when empty. */
double rtf_metrics_confusion_error(const rtf_metrics_confusion *c);

/* An edge-spread function by common random numbers: every mapper given the
 * same options sees the very same rays (film points jittered in the pixel,
 * aimed at a stratified polar grid over a disc of `disc_radius_mm` on the
 * plane z = disc_z_mm), so the difference of two mappers' curves is their
 * difference, not sampling noise. The edge lies along y through x = 0 on the
 * object plane (bright at negative x); the profile runs along film x at film
 * height o->field_height_mm; weights cos^4 theta. Positions relative to x = 0.
 * Errors: RTF_EINVAL (bad options; no ray passes at some position: those
 * entries are NAN). */
int rtf_metrics_esf(const rtf_mapper *m, const rtf_esf_opts *o, double disc_z_mm, double disc_radius_mm,
                    const double *pos, size_t n, double *esf, rtf_error *err);

/* Position (mm) where a rising curve v(pos) first reaches `level`, linearly
 * interpolated; NAN when it never does. */
double rtf_metrics_crossing(size_t n, const double *pos, const double *v, double level);

/* Root-mean-square difference of two curves of n points (NAN entries skipped
 * pairwise; NAN when none are left). */
double rtf_metrics_rmse(size_t n, const double *a, const double *b);

/* Relative illumination through a mapper at n film heights (mm), on a
 * pupil grid of `grid`, normalised to the axis when `normalise`; a mapper
 * through which nothing passes anywhere gives zeros (a model that vignettes
 * everything is dark, not an error). Errors: as rtf_relillum_mapper but
 * RTF_ERANGE. */
int rtf_metrics_relillum(const rtf_mapper *m, double film_distance_mm, size_t n, const double *heights,
                         size_t grid, int normalise, double *ri, rtf_error *err);

#endif
