/* raypass.h: ray-pass functions: does the lens let a rotated input ray through?
 * One interface, three methods chosen by const table: minimal ellipses
 * (rtf_raypass_ellipse), circle intersections (rtf_raypass_circles) and a
 * nearest-neighbour mask (rtf_raypass_nnmask). A fitted rtf_raypass is
 * immutable and safe to query from many threads.
 *
 * Geometry (DESIGN.md §1): a ray leaving the input plane is rotated about the
 * axis so its origin lies on +y at height r (mm); it is then followed to the
 * ray-pass plane, `plane_distance` mm in front of the input plane, where it
 * crosses at (px, py) (mm, absolute, so py includes the height). Every method
 * answers from (r, px, py) alone, the way pbrt-v4's raytransfer camera does. */
#ifndef RTF_RAYPASS_H
#define RTF_RAYPASS_H

#include <stddef.h>
#include <stdint.h>
#include "error.h"
#include "trace.h"

/* jansson's JSON value, declared but not defined here: only the two *_json
 * functions below and rtf_model's `extension` use it, so a program that
 * calls none of them needs neither <jansson.h> nor jansson's flags. One that
 * does includes <jansson.h> itself (the same type: jansson names it
 * `struct json_t` too) and links jansson (`pkg-config --cflags --libs
 * jansson`). */
struct json_t;

typedef struct rtf_raypass rtf_raypass;
typedef struct rtf_raypass_method rtf_raypass_method;

/* The methods. Their JSON "method" names are "minimalellipse",
 * "circles", "nnmask" and "radial" (raypass_radial.c: a boundary radius
 * about a centre that moves with field height; not read by pbrt-v4). */
extern const rtf_raypass_method rtf_raypass_ellipse;
extern const rtf_raypass_method rtf_raypass_circles;
extern const rtf_raypass_method rtf_raypass_nnmask;
extern const rtf_raypass_method rtf_raypass_radial;
/* Not a function of its own: rtf_raypass_fit with it fits every function of
 * rtf_raypass_auto_methods and returns the best (rtf_raypass_fit_auto). */
extern const rtf_raypass_method rtf_raypass_auto;

/* Training data: one entry per sampled ray (structure of arrays, borrowed for
 * the duration of the fit). Samples are grouped by field height: heights[k]
 * (increasing, >= 0) is the height of every sample with height_index k, and r
 * repeats it per sample. */
typedef struct rtf_raypass_samples {
  size_t n;
  const double *r;             /* input-plane height of each sample, mm */
  const double *px, *py;       /* crossing of the ray-pass plane, mm */
  const uint8_t *pass;         /* 1 passes, 0 vignetted */
  const size_t *height_index;  /* into heights[] */
  size_t nheights;
  const double *heights;
  double plane_distance;       /* input plane to ray-pass plane, mm (> 0) */
  /* Set when failed samples carry no position (Zemax dumps): px, py of failed
   * samples are ignored, and the mask becomes one-class. */
  int fail_has_no_position;
  /* Optional boundary points (boundary.h), placed on the ray-pass plane:
   * nboundary of them at (bpx, bpy), px >= 0, each with its height index;
   * bcentre_y (per height, NaN where none) the centre they were found from.
   * Functions fitted to them follow the boundary itself rather than the
   * hull of the passing samples (ellipses, radial). nboundary 0: none. */
  size_t nboundary;
  const double *bpx, *bpy;
  const size_t *bheight_index;
  const double *bcentre_y;
  /* Optional heights of the boundary's own (a boundary refined in height,
   * boundary.h): nbheights > 0 makes bheight_index and bcentre_y index
   * bheights (increasing), which holds every one of heights[] and more
   * between them. The radial function takes its positions from them; the
   * other methods see the boundary at heights[] only. 0: the boundary's
   * heights are heights[]. */
  size_t nbheights;
  const double *bheights;
  /* Optional labelled test rays between the heights (from the exact lens):
   * rtf_raypass_fit_auto scores on them when there are any. */
  size_t ntest;
  const double *test_r, *test_px, *test_py;
  const uint8_t *test_pass;
} rtf_raypass_samples;

typedef struct rtf_raypass_options {
  double ellipse_tolerance;   /* Khachiyan stopping tolerance; default 0.01 */
  size_t circles_max;         /* most circles to choose; default 8 */
  /* Stop adding circles when the next one would exclude fewer than this
   * fraction of the failing samples; default 0.002. */
  double circles_min_gain;
  double circles_s_min, circles_s_max; /* sensitivity search range; default -4, 4 */
  int circles_polish;         /* polish R, s with Ceres; default 1 */
  int circles_polish_iterations; /* Ceres iterations per polish round; default 100 */
  /* nnmask: refuse a query farther from its height's centre than the
   * samples reach plus mask_refuse x spacing (two-class mode), where spacing
   * is the median nearest-neighbour distance of the samples at that height;
   * default 3 (a polar grid's ring gap is about 2.9 of its angular
   * spacing). */
  double mask_refuse;
  /* nnmask one-class mode: pass when a passing sample lies within
   * mask_one_class x spacing; default 1.5 (half a ring gap). */
  double mask_one_class;
  /* radial: directions per height over the half plane (default 65). */
  size_t radial_angles;
  /* Circles learn the boundary points as sample pairs at (1 -+ this) of
   * their distance from the centre (default 0.002); the mask reads the
   * boundary points themselves. */
  double boundary_straddle;
} rtf_raypass_options;

void rtf_raypass_options_default(rtf_raypass_options *opt);

/* Fit `method` to the samples. opt NULL means defaults. *rp is owned by the
 * caller (rtf_raypass_free). Errors: RTF_EINVAL for inconsistent samples
 * (sizes, unsorted heights, non-finite values), RTF_EUNSUPPORTED for circles
 * from data without failed positions, RTF_ENOMEM, RTF_ENOCONV (circles: see
 * the message). Degenerate heights are not errors: see each method below and
 * rtf_raypass_fallbacks. */
int rtf_raypass_fit(const rtf_raypass_method *method, const rtf_raypass_samples *s,
                    const rtf_raypass_options *opt, rtf_raypass **rp, rtf_error *err);

/* Candidates of --raypass auto, cheapest first: minimal ellipses, circles,
 * radial (the mask is left out: on star-shaped regions radial matches it;
 * it is for regions that are not). */
#define RTF_RAYPASS_AUTO_MAX 4
extern const rtf_raypass_method *const rtf_raypass_auto_methods[];
extern const size_t rtf_raypass_auto_count;

/* How one candidate of the automatic choice did: the fraction of held-out
 * samples it misclassifies (NAN when it could not be fitted). */
typedef struct rtf_raypass_score {
  const rtf_raypass_method *method;
  double misclassified;
  size_t held_out;
} rtf_raypass_score;

/* With test rays in the samples (the lens known): fit each of the n methods
 * on everything and score it on the test rays. Without: fit each on every
 * other height (the even ones, and the last), score it on the samples of the
 * heights left out (which a function must interpolate between its
 * neighbours), then refit the winner on all heights. The winner misclassifies
 * the fewest; ties go to the earlier (cheaper) method. With fewer than 3
 * heights and no test rays the training samples score. score[n] (optional) gets every
 * candidate's result, *chosen (optional) the winner's index. A candidate that
 * cannot be fitted (circles without failed positions) is skipped. Errors: as
 * rtf_raypass_fit; RTF_EUNSUPPORTED when no candidate fits. */
int rtf_raypass_fit_auto(const rtf_raypass_method *const *methods, size_t n, const rtf_raypass_samples *s,
                         const rtf_raypass_options *opt, rtf_raypass **rp, rtf_raypass_score *score,
                         size_t *chosen, rtf_error *err);

/* Build directly from parameters (copied), as a pbrt file holds them.
 * Ellipses: per height positions[k] (increasing), radii, centres. */
int rtf_raypass_ellipse_new(size_t n, const double *positions, const double *radii_x,
                            const double *radii_y, const double *centers_x,
                            const double *centers_y, double plane_distance, rtf_raypass **rp,
                            rtf_error *err);
/* Circles: radius R_i > 0 and sensitivity s_i; the centre at height r is (0, s_i r). */
int rtf_raypass_circles_new(size_t n, const double *radii, const double *sensitivities,
                            double plane_distance, rtf_raypass **rp, rtf_error *err);

void rtf_raypass_free(rtf_raypass *rp);

/* Answers of rtf_raypass_classify. */
enum {
  RTF_RAYPASS_FAIL = 0,
  RTF_RAYPASS_PASS = 1,
  RTF_RAYPASS_REFUSED = 2 /* outside the domain the function was built on */
};

/* 1 if the ray (height r, crossing (px, py)) passes, 0 if it is vignetted or
 * refused. Allocates nothing. */
int rtf_raypass_pass(const rtf_raypass *rp, double r, double px, double py);
/* Same, saying why: RTF_RAYPASS_PASS, _FAIL or _REFUSED. Ellipses and
 * circles refuse r < 0 and r beyond their last height (ellipses; pbrt fails
 * those rays, which is what rtf_raypass_pass answers); the mask also refuses
 * points far from every sample (two-class mode). */
int rtf_raypass_classify(const rtf_raypass *rp, double r, double px, double py);
/* n queries; out[i] gets what rtf_raypass_classify answers, allocating
 * nothing (ellipses and the mask: branch-free vector code where the CPU
 * has AVX2, chosen at run time). */
void rtf_raypass_classify_batch(const rtf_raypass *rp, size_t n, const double *r,
                                const double *px, const double *py, uint8_t *out);
/* The same for queries in single precision (a float whole-model apply):
 * the interval and refusals as rtf_raypass_classify_batch decides them for
 * the same values, the ellipse test evaluated in float (its answer can
 * differ from the double one within float rounding of the boundary);
 * radial's and the mask's interpolation and test, and the circles' test,
 * in float (AVX2 and FMA; elsewhere their double query) by the rounding
 * rules below.
 *
 * Radial's rounding rule: its refusals are the double query's exactly, and
 * a float answer differs from rtf_raypass_classify on the widened values
 * only where the double answer is not constant over the box of half-width
 * RTF_RAYPASS_RADIAL_FLOAT_ULPS * 2^-24 * M about (r, px, py), M the
 * largest of |r|, |px|, |py| and the function's positions, |centres| and
 * radii: within that many float ulps of the boundary, in mm on the
 * ray-pass plane (the bound is derived from its operations in
 * raypass_radial.c). */
#define RTF_RAYPASS_RADIAL_FLOAT_ULPS 64
/* The mask's rounding rule: its refusals are the double query's exactly,
 * and a float answer differs from rtf_raypass_classify on the widened
 * values only where the double query's interpolated value phi (mm, pass
 * where phi >= 0) has |phi| < RTF_RAYPASS_MASK_FLOAT_ULPS * 2^-24 * M, M
 * the largest of the grid's largest |node distance|, its frame's larger
 * side and |px| + |py - centre| (scaled as the slice is read), times the
 * grid's largest slope where above 1 (the bound is derived from its
 * operations in raypass_nnmask.c). */
#define RTF_RAYPASS_MASK_FLOAT_ULPS 64
/* The circles' rounding rule: their refusals are the double query's
 * exactly, and a float answer differs from rtf_raypass_classify on the
 * widened values only where for some circle i |phi_i| <
 * RTF_RAYPASS_CIRCLES_FLOAT_ULPS * 2^-24 * M^2, phi_i = px^2 + (py - r s_i)^2
 * - R_i^2 (mm^2, pass where every phi_i < 0), M the largest of |r|, |px|,
 * |py|, the centres |r s_i| and the radii R_i (the bound is derived from
 * its operations in raypass_circles.c). Circles with some R_i or |s_i|
 * above 2^24, or every R_i below 2^-40, are answered by the double query
 * (where float could overflow or underflow). */
#define RTF_RAYPASS_CIRCLES_FLOAT_ULPS 32
void rtf_raypass_classify_batch_f(const rtf_raypass *rp, size_t n, const float *r,
                                  const float *px, const float *py, uint8_t *out);
/* A ray whose origin lies on the input plane (any rotation about the axis,
 * heading toward the lens): rotate, project and answer as rtf_raypass_pass. */
int rtf_raypass_pass_ray(const rtf_raypass *rp, const rtf_ray *ray);
/* Rotate a ray on the input plane so its origin is on +y and follow it to a
 * plane `plane_distance` ahead: height r and crossing (px, py). Returns 0 if
 * the ray does not head forward (d_z <= 0). */
int rtf_raypass_project(double plane_distance, const rtf_ray *ray, double *r, double *px,
                        double *py);

/* Bounding box {xmin, xmax, ymin, ymax} on the ray-pass plane of what passes
 * at height r (for cameras that sample only there). Returns 1, or 0 (box
 * untouched) when nothing passes at r. */
int rtf_raypass_bounds(const rtf_raypass *rp, double r, double box[4]);

const char *rtf_raypass_method_name(const rtf_raypass *rp);
/* The JSON name of a method table ("auto" for rtf_raypass_auto). */
const char *rtf_raypass_method_label(const rtf_raypass_method *m);
const rtf_raypass_method *rtf_raypass_method_of(const rtf_raypass *rp);
/* Bytes of parameters (what a file or a GPU would hold) and their count. */
size_t rtf_raypass_size_bytes(const rtf_raypass *rp);
size_t rtf_raypass_nparams(const rtf_raypass *rp);
/* Largest input height the function was fitted to (INFINITY for circles
 * built from parameters or JSON, which extrapolate as pbrt does). */
double rtf_raypass_max_height(const rtf_raypass *rp);
double rtf_raypass_plane_distance(const rtf_raypass *rp);
/* Number of sampled heights where the fit fell back (ellipses: empty or
 * degenerate passing set; see raypass_ellipse.c), and the status of height k:
 * "khachiyan", "empty", "degenerate". NULL past the end or for other methods. */
size_t rtf_raypass_fallbacks(const rtf_raypass *rp);
const char *rtf_raypass_height_status(const rtf_raypass *rp, size_t k);

/* Circles: count, parameters of circle i, and the stop. The stop is taken to
 * be the circle that bounds the on-axis beam, the one of smallest radius (at
 * r = 0 every circle is centred on the axis, so the smallest one decides);
 * only a prescription could say more, and ray-pass functions never read one.
 * rtf_raypass_circles_scale multiplies R_i by factor (> 0): an aperture
 * stopped down about its own image keeps its sensitivity. */
size_t rtf_raypass_circles_count(const rtf_raypass *rp);
int rtf_raypass_circles_get(const rtf_raypass *rp, size_t i, double *radius, double *sensitivity);
size_t rtf_raypass_circles_stop_index(const rtf_raypass *rp);
int rtf_raypass_circles_scale(rtf_raypass *rp, size_t i, double factor, rtf_error *err);
int rtf_raypass_circles_scale_stop(rtf_raypass *rp, double factor, rtf_error *err);
/* How the polish went: "none" (not asked, or nothing failed), "converged",
 * "unconverged" (Ceres hit its iteration limit; its usable point is kept),
 * "failed" (the greedy circles were kept: Ceres failed, or the polished
 * circles misclassified more training samples). Also the JSON key "polish". */
const char *rtf_raypass_circles_polish(const rtf_raypass *rp);

/* The raypass object of pbrt-v4's raytransfer format, e.g.
 * {"method":"minimalellipse","positions":[..],"radiiX":[..],"radiiY":[..],
 *  "centersX":[..],"centersY":[..],"intersectPlaneDistance":17}
 * {"method":"circles","radii":[..],"sensitivities":[..],"intersectPlaneDistance":17}
 * and the extension {"method":"nnmask", ...} (raypass_nnmask.c). Numbers are
 * written with 17 significant digits so that write -> read is bit exact.
 * to_json: *obj is a new reference owned by the caller. from_json: obj is
 * borrowed; RTF_EPARSE with the key path in the message for a malformed
 * object, RTF_EUNSUPPORTED for an unknown method. */
int rtf_raypass_to_json(const rtf_raypass *rp, struct json_t **obj, rtf_error *err);
int rtf_raypass_from_json(const struct json_t *obj, rtf_raypass **rp, rtf_error *err);

#endif
