/* esf.h: the geometric edge-spread function (paper section 5.2) by direct ray
 * casting through any rtf_mapper, no scene: from each film pixel of a row,
 * rays are sampled toward the mapper's pupil bounds, mapped to the scene side
 * and followed to the object plane, where a step edge decides bright or dark.
 * ESF(position) = weighted fraction of the pixel's passing rays that come from
 * the bright side (weights cos^4 theta, as the lens camera's), so it runs from
 * 0 to 1 whatever the vignetting. Reads nothing of a lens but the mapper:
 * an RTF model plugs in by passing its mapper. Reentrant (OpenMP inside).
 * Rays go to the mapper a block at a time, through its batched form where it
 * has one (mapper.h), drawn and summed in the one-ray order: the batched
 * form changes the cost, not the curve.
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

/* The ESF sampling every command starts from (rtf esf, rtf sweep; rtf choose
 * starts lower and raises it, choose.h): rays per film pixel. At 2000, a
 * sweep's ESF RMSE of Double Gauss 28 deg models at its second distance was
 * mostly sampling noise (dense 9: 0.0018 at 2000, 0.00085 at 10000, 0.00111
 * and 0.00131 at the first distance), at the cost of about 4 s more for the
 * sweep's exact reference and 0.1 s per model. */
#define RTF_ESF_RAYS_PER_PIXEL 10000

typedef struct rtf_esf_opts {
  double film_distance_mm;  /* film to the sensor-side vertex (film at z = -this) */
  double object_z_mm;       /* the object plane in lens coordinates: for a lens, its
                               thickness plus the object distance from the scene-side vertex */
  double field_height_mm;   /* film y of the edge's image (0: on axis) */
  char orientation;         /* 'x': profile along film x (edge parallel to y); 'y' */
  double pixel_mm;          /* pixel side (default 0.001) */
  size_t rays_per_pixel;    /* default RTF_ESF_RAYS_PER_PIXEL */
  uint64_t seed;            /* default 1 when 0 */
} rtf_esf_opts;

/* Defaults above; film_distance_mm and object_z_mm must still be set. */
void rtf_esf_opts_default(rtf_esf_opts *o);

/* ESF at n positions (mm, relative to the edge's image) into esf[n]. Same
 * result for any thread count. Errors: RTF_EINVAL (bad options, or no ray
 * passes from the field point), RTF_ENOMEM. */
int rtf_esf_compute(const rtf_mapper *m, const rtf_esf_opts *o, const double *positions,
                    size_t n, double *esf, rtf_error *err);

/* The edge-spread function with common random numbers and low variance:
 * every mapper given the same options sees the very same rays, aimed at a
 * stratified polar grid (jittered in r^2 and angle) over a disc of radius
 * disc_radius_mm on the plane z = disc_z_mm. The pixel is integrated across
 * the profile analytically rather than sampled: for each pupil sample, the
 * rays from the pixel's two edges (film x = pos -+ pixel / 2, film y jittered
 * within the pixel) are followed to the object plane, where the object-plane
 * x of the ray from any film x between them is taken linear in film x, so the
 * bright fraction of the pixel is exact for that ray pair (an edge ray the
 * lens vignettes counts half the pixel, with its own side). What is left is
 * the pupil's sampling, stratified, whose error falls faster than 1/sqrt(n):
 * at a given rays_per_pixel (two rays per pupil sample), the seed-to-seed
 * noise of the ESF is several times below that of sampling film points at
 * random. The edge lies along y through x = 0 on the object plane (bright at
 * negative x); the profile runs along film x at film height
 * o->field_height_mm; weights cos^4 theta. Positions relative to x = 0.
 * Errors: RTF_EINVAL (bad options; no ray passes at some position). */
int rtf_esf_disc(const rtf_mapper *m, const rtf_esf_opts *o, double disc_z_mm, const double centre_mm[2],
                 double disc_radius_mm, const double *pos, size_t n, double *esf, rtf_error *err);

/* Where to aim rtf_esf_disc: the smallest disc about the centroid, on the
 * plane z = disc_z_mm, that holds every ray through `m` from the film points
 * of the profile (positions -half_width..half_width around film height
 * o->field_height_mm, film x 0) toward the disc of radius disc_radius_mm
 * about the axis, found on a 160 x 160 grid and widened by a margin (10 % of
 * its radius plus two grid cells). Aiming there instead of at the whole disc
 * spends the rays on the pupil, not on vignetted directions. Give it the
 * reference (the exact lens); a model compared with it is then judged on the
 * same disc, so rays it passes beyond that margin are not seen. Errors:
 * RTF_EINVAL (nothing passes). */
int rtf_esf_aim(const rtf_mapper *m, const rtf_esf_opts *o, double disc_z_mm, double disc_radius_mm,
                double half_width_mm, double centre_mm[2], double *radius_mm, rtf_error *err);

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
