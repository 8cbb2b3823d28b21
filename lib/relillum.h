/* relillum.h: relative illumination of a lens for a uniformly radiant
 * Lambertian scene: E(h) is the projected solid angle of the passing
 * directions seen from the film point at image height h, E = ∫ cos θ dω, which
 * for points on a plane parallel to the film at distance D is ∫ cos⁴θ / D² dA.
 * Computed on a deterministic square grid over a disc every passing ray
 * crosses, row by row with each row's pass/fail edges located by bisection
 * (so a boundary costs no area at random where it crosses a row, and the
 * estimate converges about as the cell's square), and normalised to the
 * curve's maximum (as Zemax does). Works on any
 * lens seen through rtf_mapper (the exact lens, an RTF model) or on a ray-pass
 * function alone. Reentrant; uses OpenMP across heights when built with it.
 * A mapper's rays go to it a block at a time, through its batched form where
 * it has one (mapper.h), summed in grid order either way.
 *
 * Lens coordinates (trace.h): the film lies at z = -film_distance; film points
 * are (0, h, -film_distance). */
#ifndef RTF_RELILLUM_H
#define RTF_RELILLUM_H

#include <stddef.h>
#include "error.h"
#include "mapper.h"
#include "raypass.h"

/* The relative-illumination grid every command starts from (rtf relillum,
 * rtf sweep): points across the sampling disc. On a sweep of Double Gauss
 * 28 deg models a 128 grid gave an RI RMSE 2 % above the 256 grid's
 * (0.0281 against 0.0275). */
#define RTF_RELILLUM_GRID 256

typedef struct rtf_relillum_options {
  /* Grid points across the sampling disc's diameter; the disc is covered by
   * about pi/4 grid^2 cells. Default RTF_RELILLUM_GRID. */
  size_t grid;
  /* The sampling disc is the mapper's aperture disc widened by this factor
   * (room for rays that cross curved last surfaces off the vertex plane);
   * default 1.15. */
  double margin;
  int normalise; /* divide by the maximum; default 1 */
} rtf_relillum_options;

void rtf_relillum_options_default(rtf_relillum_options *opt);

/* E at n image heights (mm) through a mapper, film at z = -film_distance.
 * ri (n values) gets E / max E (or E itself without normalise). Errors:
 * RTF_EINVAL (film on the wrong side of the mapper's input, n = 0, bad
 * options), RTF_ERANGE when no height lets any ray through (nothing to
 * normalise by). */
int rtf_relillum_mapper(const rtf_mapper *m, double film_distance, size_t n,
                        const double *heights, const rtf_relillum_options *opt, double *ri,
                        rtf_error *err);

/* Where a ray-pass function sits relative to the film. */
typedef struct rtf_relillum_geometry {
  double film_distance; /* film to the sensor-side vertex, mm */
  double input_z;       /* the input plane in lens coordinates (-planeoffsetinput) */
  /* Largest input-plane height whose pass region is searched for the sampling
   * disc; 0 means the ray-pass function's own max height (needed for circles
   * read from a file, whose domain is unbounded). */
  double max_input_height;
} rtf_relillum_geometry;

/* E judged by a ray-pass function alone: a ray from the film point passes if
 * the function passes it at the input plane. The sampling plane is the
 * ray-pass plane; its disc is the union of the pass regions' bounding boxes. */
int rtf_relillum_raypass(const rtf_raypass *rp, const rtf_relillum_geometry *g, size_t n,
                         const double *heights, const rtf_relillum_options *opt, double *ri,
                         rtf_error *err);

/* Root-mean-square difference between a curve (h, v; n points, h increasing)
 * and a reference (rh, rv; nr points), the curve interpolated linearly at the
 * reference heights; a reference height beyond the curve's last height counts
 * the curve as 0 there (nothing passes beyond the field), below its first as
 * its first value. */
double rtf_relillum_rmse(size_t n, const double *h, const double *v, size_t nr,
                         const double *rh, const double *rv);

#endif
