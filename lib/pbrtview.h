/* pbrtview.h: a raytransfer JSON file as pbrt-v4's `raytransfer` camera sees
 * it, and the one place that decides which ray-pass function goes under the
 * `raypass` key that camera reads.
 *
 * The pbrt view reads only the keys pbrt-v4 reads and maps a ray as its
 * RTFCamera::TraceLensesFromFilm does (facts taken from pbrt-v4's
 * src/pbrt/cameras.cpp and src/pbrt/rtf/passnopass.h in the fork kept by the
 * paper's authors, scienstanford/pbrt-v4):
 *  - single precision throughout, lengths converted to metres on load
 *    (value * 0.001f) and polynomial inputs back to mm (rho * 1000);
 *  - keys: thickness, planeoffsetinput, planeoffsetoutput (read, never used),
 *    useDZpolynomial (a JSON boolean; anything else counts as false),
 *    polynomials[].wavelength_nm, .raypass (else .passnopass) with method
 *    "minimalellipse" or "circles", .poly[] with outputname outx, outy, outz,
 *    outdx|outu, outdy|outv, outdz|outw and termr, termdx, termdy, coeff;
 *    no fitted domain, no "raytransfer" key;
 *  - rotation: by 90 - atan2(y, x) degrees about the axis (a ray exactly on
 *    the axis is turned by 90 degrees), through pbrt's Transform, which also
 *    moves a ray's origin to the edge of its rounding bounds;
 *  - ray-pass on the rotated ray, then the polynomials of
 *    (rho, normalised rotated direction), terms summed in file order, each
 *    ((r^a dx^b) dy^c) coeff with powers by repeated multiplication;
 *  - output z = thickness + outz (0 without an outz polynomial: the output
 *    offset is not used);
 *  - direction: dz = sqrt(|1 - dx^2 - dy^2|), with the sign of the outdz
 *    polynomial when useDZpolynomial is true; dx, dy kept as they are (the
 *    ray is normalised afterwards, when the camera hands it to the scene).
 * Coordinates in and out are the lens coordinates of trace.h (mm, z from the
 * sensor-side vertex); pbrt's film distance only shifts z, so it is taken as
 * zero. A view is immutable once loaded and safe to share between threads. */
#ifndef RTF_PBRTVIEW_H
#define RTF_PBRTVIEW_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "mapper.h"
#include "model.h"
#include "raypass.h"
#include "trace.h"

typedef struct rtf_pbrtview rtf_pbrtview;

/* Load as pbrt-v4 would. Errors: RTF_EIO; RTF_EPARSE naming the key when
 * pbrt-v4 could not load the file (it would stop or crash: no "raypass" nor
 * "passnopass", an unknown ray-pass method, a scalar where pbrt-v4 indexes an
 * array, an unknown output name, no polynomials); RTF_ENOMEM. */
int rtf_pbrtview_load(const char *path, rtf_pbrtview **view, rtf_error *err);
int rtf_pbrtview_parse(const char *text, size_t len, const char *source, rtf_pbrtview **view,
                       rtf_error *err);
/* jansson's object, declared as in raypass.h: a caller of from_json includes
 * <jansson.h> itself. */
struct json_t;
int rtf_pbrtview_from_json(const struct json_t *root, const char *source, rtf_pbrtview **view,
                           rtf_error *err);
/* The view of what rtf_model_save would write for `model`. */
int rtf_pbrtview_from_model(const rtf_model *model, rtf_pbrtview **view, rtf_error *err);
void rtf_pbrtview_free(rtf_pbrtview *view);

size_t rtf_pbrtview_nwavelengths(const rtf_pbrtview *view);
double rtf_pbrtview_wavelength(const rtf_pbrtview *view, size_t wl);
/* pbrt-v4's choice: the first wavelength of smallest |difference|. */
size_t rtf_pbrtview_wavelength_index(const rtf_pbrtview *view, double nm);
/* The ray-pass method pbrt-v4 builds for wavelength wl ("minimalellipse" or
 * "circles"). */
const char *rtf_pbrtview_raypass_method(const rtf_pbrtview *view, size_t wl);

/* Map a ray on the sensor side (moved to the input plane first, in double
 * precision) as pbrt-v4 does. Returns RTF_MODEL_PASS, RTF_MODEL_VIGNETTED or
 * RTF_MODEL_BACKWARD (d_z <= 0: no input-plane crossing); *problematic (may
 * be NULL) is set to 1 where pbrt-v4 warns "Problematic ray fitting"
 * (1 - dx^2 - dy^2 < 0) and still renders the ray. out->d is a unit vector. */
int rtf_pbrtview_apply(const rtf_pbrtview *view, size_t wl, const rtf_ray *in, rtf_ray *out,
                       int *problematic);

typedef struct rtf_pbrtview_mapper_ctx {
  const rtf_pbrtview *view;
  size_t wl;
  double planeoffsetinput; /* from the view; set by rtf_pbrtview_mapper */
} rtf_pbrtview_mapper_ctx;
/* The view as a mapper (mapper.h); ctx->view and ctx->wl set by the caller. */
void rtf_pbrtview_mapper(rtf_pbrtview_mapper_ctx *ctx, rtf_mapper *m);

/* rtf's view against the pbrt view of the same file on n random rays inside
 * the model's fitted domain (heights uniform over it, directions uniform over
 * its direction box), each turned by a random angle about the axis; for a
 * model without a recorded domain, heights up to `max_height_mm` when that is
 * positive, else the ray-pass function's last height (circles: the last where
 * anything passes, up to 1 m), and directions aimed uniformly into the box of
 * what passes there. Errors: RTF_EINVAL (no domain and no ray-pass function
 * to bound the heights).
 * Only rays rtf's view maps (passes, not refused) and rays both map are
 * compared. */
typedef struct rtf_pbrt_compare {
  size_t rays;          /* drawn */
  size_t both_pass;     /* mapped by both views */
  size_t pass_differ;   /* one view passes, the other vignettes: */
  size_t rtf_only, pbrt_only; /* ... rtf passes, pbrt not; pbrt passes, rtf not */
  size_t refused;       /* refused by rtf (not compared) */
  size_t problematic;   /* pbrt-v4 would warn "Problematic ray fitting" */
  double position_um_rms, position_um_max;
  double direction_urad_rms, direction_urad_max;
} rtf_pbrt_compare;
int rtf_pbrtview_compare(const rtf_model *model, const rtf_pbrtview *view, size_t wl, size_t n,
                         uint64_t seed, double max_height_mm, rtf_pbrt_compare *res,
                         rtf_error *err);

/* ---- the raypass key ---- */

/* 1 if pbrt-v4 knows rp's method (minimal ellipses, circles). */
int rtf_raypass_pbrt_knows(const rtf_raypass *rp);
/* The best pbrt-readable stand-in for the ray-pass function rp (the one
 * written under the "raypass" key; the writer keeps rp itself under the
 * extension):
 *  - a method pbrt-v4 knows (minimal ellipses, circles): *out = NULL, rp
 *    itself is written;
 *  - no ray-pass function (rp NULL): circles that pass everything (one
 *    circle of radius 1e9 mm about the axis);
 *  - any other method (the nearest-neighbour mask, representations added
 *    later): minimal ellipses fitted to what it passes, found by asking it on
 *    a grid over its pass region's bounding box at its own heights (its
 *    "positions", each gap split in four; else 33 heights up to its last one
 *    or max_height) -- so a new representation needs nothing but the
 *    raypass.h interface. Where it passes nothing at all, an ellipse below
 *    every height (pbrt-v4 vignettes every ray).
 * Computed once per wavelength when a model is built or loaded (kept in
 * rtf_model_wl.pbrt_raypass; a file's own stand-in is read, not refitted).
 * *out is the caller's (rtf_raypass_free). Errors: RTF_ENOMEM, RTF_EINVAL. */
int rtf_raypass_pbrt_standin(const rtf_raypass *rp, double max_height, rtf_raypass **out,
                             rtf_error *err);
/* What the writer puts under "raypass" for wavelength wl: the stand-in, or
 * the model's own ray-pass function when pbrt-v4 knows its method. */
const rtf_raypass *rtf_model_pbrt_raypass(const rtf_model *model, size_t wl);

#endif
