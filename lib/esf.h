/* esf.h: the geometric edge-spread function (paper section 5.2) by direct ray
 * casting through any rtf_mapper, no scene: from each film pixel of a row,
 * rays are sampled toward the mapper's pupil bounds, mapped to the scene side
 * and followed to the object plane, where a step edge decides bright or dark.
 * ESF(position) = weighted fraction of the pixel's passing rays that come from
 * the bright side (weights cos^4 theta, as the lens camera's), so it runs from
 * 0 to 1 whatever the vignetting. Reads nothing of a lens but the mapper:
 * an RTF model plugs in by passing its mapper. Reentrant (OpenMP inside).
 *
 * Orientation as Zemax's: the edge's bright side is at negative object x (or
 * y), which the lens images to positive film x (or y). Positions are film
 * coordinates (mm) along the profile, relative to the image of the edge. */
#ifndef RTF_ESF_H
#define RTF_ESF_H

#include <stddef.h>
#include <stdint.h>
#include "error.h"
#include "mapper.h"

typedef struct rtf_esf_opts {
  double film_distance_mm;  /* film to the sensor-side vertex (film at z = -this) */
  double object_z_mm;       /* the object plane in lens coordinates: for a lens, its
                               thickness plus the object distance from the scene-side vertex */
  double field_height_mm;   /* film y of the edge's image (0: on axis) */
  char orientation;         /* 'x': profile along film x (edge parallel to y); 'y' */
  double pixel_mm;          /* pixel side (default 0.001) */
  size_t rays_per_pixel;    /* default 10000 */
  uint64_t seed;            /* default 1 when 0 */
} rtf_esf_opts;

/* Defaults above; film_distance_mm and object_z_mm must still be set. */
void rtf_esf_opts_default(rtf_esf_opts *o);

/* ESF at n positions (mm, relative to the edge's image) into esf[n]. Same
 * result for any thread count. Errors: RTF_EINVAL (bad options, or no ray
 * passes from the field point), RTF_ENOMEM. */
int rtf_esf_compute(const rtf_mapper *m, const rtf_esf_opts *o, const double *positions,
                    size_t n, double *esf, rtf_error *err);

/* A half-width (mm) that holds the whole edge transition: the smallest W in a
 * doubling search from 2 um at which ESF(-W) < 0.001 and ESF(W) > 0.999 (at a
 * few thousand rays), times 1.25. Errors as rtf_esf_compute; RTF_ENOCONV when
 * the blur exceeds 50 mm. */
int rtf_esf_half_width(const rtf_mapper *m, const rtf_esf_opts *o, double *half_width_mm,
                       rtf_error *err);

/* Film distance (mm, film to sensor-side vertex) that focuses the plane
 * z = object_z_mm (lens coordinates) through `m`, found with the mapper alone
 * (so it works for a black-box model): a near-axis ray from the on-axis film
 * point, aimed at 2 % of the aperture radius, must cross the axis at the
 * object plane. Film distances are scanned from 10 m down to the mapper's
 * input plane for the first crossing, then bisected. Errors: RTF_EINVAL (no
 * aperture bound), RTF_ENOCONV (no film distance focuses there). */
int rtf_esf_focus(const rtf_mapper *m, double object_z_mm, double *film_mm, rtf_error *err);

#endif
