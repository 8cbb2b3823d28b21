/* boundary.h: the pass/fail boundary of a lens's pupil, sampled for ray-pass
 * functions to fit. Per field height of a data set, rays from that height are
 * bisected, along directions about a centre, to where the lens stops passing
 * them; each boundary point is kept as a direction tangent (dx/dz, dy/dz) in
 * the frame rotated so the ray's origin lies on +y, which places it on a
 * ray-pass plane at any distance D as (D tx, r + D ty). Without the lens (a
 * Zemax dump), the boundary is estimated between neighbouring passing and
 * failing samples instead, and says so (`traced` = 0).
 *
 * Plain data: read from many threads, written from one.
 *
 * Traced, the boundary is also refined in height: between two of the data
 * set's heights the height halfway is traced, and kept where its boundary
 * departs from the linear interpolation of its neighbours' (what the
 * radial function would assume there) by more than a tolerance, then each
 * half is looked at again (rtf_boundary_options). The heights kept are the
 * data set's plus `refined` others, all sorted.
 *
 * Side file (next to a data set, e.g. rays.bin.boundary), text:
 *   # raytransfer boundary 2        (1 when no height was added)
 *   # traced: 1
 *   # tolerance: 1e-05
 *   # nonstar: 0
 *   # refined: 31                   (version 2: heights beyond the data set's)
 *   height_index height_mm centre_ty tx ty
 * then one row per boundary point; a height without points has one row with
 * tx, ty = nan (so every height is listed); height_index counts the
 * boundary's own heights, of which the data set's are those equal to one of
 * its heights. Test rays follow under their own header line
 * "test_height_mm tx ty pass". */
#ifndef RTF_BOUNDARY_H
#define RTF_BOUNDARY_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "raydata.h"
#include "trace.h"

typedef struct rtf_boundary {
  size_t nheights;
  double *heights;   /* input-plane height of each group (mm), as the data set's */
  double *centre_ty; /* per height: dy/dz of the centre the directions start from
                        (NaN when nothing passes there); the centre's dx/dz is 0 */
  size_t *begin;     /* nheights + 1: points of height k are [begin[k], begin[k + 1]) */
  size_t n;
  double *tx, *ty;   /* boundary tangents, px >= 0 half only (the lens is symmetric
                        about the meridional plane) */
  int traced;        /* 1: bisected through the exact lens; 0: estimated from samples */
  double tolerance;  /* bisection interval relative to the height's pupil radius
                        (traced), or half the sample spacing (estimated) */
  size_t refined;    /* heights traced beyond the data set's (between them) */
  size_t nonstar;    /* directions along which the lens passed again beyond the
                        boundary found: the pass region is not star-shaped about its
                        centre there, and the radial function cannot hold it */
  /* Test rays (traced only): between each pair of the data set's
   * neighbouring heights, rays at heights uniform in the gap and uniform over
   * a disc of 1.25 pupil radii about the interpolated centre, labelled by the
   * exact lens; what a ray-pass
   * function must get right between the heights it was fitted at
   * (rtf_raypass_fit_auto scores on them). */
  size_t ntest;
  double *test_r, *test_tx, *test_ty;
  unsigned char *test_pass;
} rtf_boundary;

typedef struct rtf_boundary_options {
  size_t angles;     /* directions per height over the half plane px >= 0 (default 65) */
  double tolerance;  /* bisection interval / pupil radius (default 1e-5) */
  size_t test_rays;  /* test rays per gap between heights (default 400; 0: none) */
  uint64_t seed;     /* of the test rays (default 1) */
  /* Height refinement (traced only): halvings of each gap between the data
   * set's heights (0: none; default 4, up to 15 heights per gap), and the
   * departure of a halfway boundary from its neighbours' interpolation, as
   * a fraction of its largest radius, above which it is kept (default 1e-3). */
  size_t refine_depth;
  double refine_tolerance;
} rtf_boundary_options;

void rtf_boundary_options_default(rtf_boundary_options *o);

/* Bisect the boundary through tracer `tr` at every field height of `rd`
 * (rays from (0, r, -planeoffsetinput) of the data set; the centre and the
 * pupil radius of each height come from its passing rays). o NULL: defaults.
 * *b is the caller's (rtf_boundary_free). Errors: RTF_EINVAL (options, a data
 * set with no rays), RTF_ENOMEM. */
int rtf_boundary_trace(const rtf_tracer *tr, const rtf_raydata *rd, const rtf_boundary_options *o,
                       rtf_boundary **b, rtf_error *err);

/* Estimate the boundary from the data set alone: per height and direction
 * bin about the centroid of the passing rays, halfway between the farthest
 * passing ray and the nearest failing ray beyond it (or, when failed rays
 * carry no direction, half a ring gap beyond the farthest passing ray).
 * traced = 0. Errors as rtf_boundary_trace. */
int rtf_boundary_estimate(const rtf_raydata *rd, const rtf_boundary_options *o, rtf_boundary **b,
                          rtf_error *err);

void rtf_boundary_free(rtf_boundary *b);

/* Side file (format above), written atomically; read back exactly (%.17g).
 * Errors: RTF_EIO, RTF_EPARSE naming the line, RTF_ENOMEM. */
int rtf_boundary_save(const rtf_boundary *b, const char *path, rtf_error *err);
int rtf_boundary_load(const char *path, rtf_boundary **b, rtf_error *err);

/* Does the boundary belong to the data set (every height of the data set
 * among the boundary's, bit for bit, and `refined` others)? RTF_OK, or
 * RTF_EINVAL naming the first height that is missing. */
int rtf_boundary_check(const rtf_boundary *b, const rtf_raydata *rd, rtf_error *err);

#endif
