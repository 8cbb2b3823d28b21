/* build.h: from ray data sets to a whole RTF model — the library entry point
 * behind `rtf fit`, sweeps and model choice. It reads only the data sets (the
 * black-box rule): rotates each passing ray to +y, mirrors, fits the
 * polynomials (dense or sparse), fits the ray-pass function, records the fitted
 * domain and how the model was made. One data set per wavelength. */
#ifndef RTF_BUILD_H
#define RTF_BUILD_H

#include <stddef.h>

#include "error.h"
#include "fit.h"
#include "model.h"
#include "raydata.h"
#include "outsurf.h"
#include "raypass.h"
#include "boundary.h"

typedef enum rtf_build_method {
  RTF_BUILD_DENSE = 0,
  RTF_BUILD_SPARSE_OLS,
  RTF_BUILD_SPARSE_OMP
} rtf_build_method;

/* A step of a sparse selection, for logs: output k, and the selector's info. */
typedef void (*rtf_build_step_fn)(void *user, size_t wavelength_index, int output,
                                  const rtf_select_info *info);

typedef struct rtf_build_options {
  /* Dense, or sparse. RTF_BUILD_SPARSE_OLS and _OMP name the two registered
   * selectors; `selector` (registry.h), when set, overrides that choice, so
   * any selector in the registry can run. */
  rtf_build_method method;
  const rtf_select_method *selector;
  int degree;            /* dense: total degree (1..RTF_POLY_MAX_DEGREE) */
  int max_degree;        /* sparse: dictionary degree; default 15 */
  size_t terms;          /* sparse: term budget per output; default 60 */
  double tol;            /* sparse: training RMS to stop at (output units); 0: off */
  double tol_out[6];     /* sparse: per-output stop (output units), overriding tol
                            where non-zero: e.g. the RMS a reference fit reaches */
  /* sparse, with a tolerance: select forward until the training RMS reaches
   * prune * tolerance (0 < prune < 1), then eliminate backward up to the
   * tolerance (rtf_select_prune); 0: forward selection only (default). */
  double prune;
  /* sparse, with tol_out: judge out x, y (and z) by their combined training
   * RMS sqrt(sum of squares), which must stay within tol_out of x, and dx,
   * dy (dz) by theirs within tol_out of dx; each output's share is chosen
   * after selecting all of them far enough, so that together they need the
   * fewest terms (rtf_build_allocate). 0: every output on its own (default). */
  int joint;
  int parity;            /* use the symmetry-allowed terms only (default 1) */
  int basis;             /* enum rtf_basis (dense only may be Legendre) */
  /* Sparse selection stops when the error on held-out field heights stops
   * improving: every holdout_every-th height (starting at the second) is held
   * out of the selection; 0 disables (default 5). */
  size_t holdout_every;
  const rtf_raypass_method *raypass; /* NULL: no ray-pass function */
  rtf_raypass_options raypass_opt;
  double raypass_distance;  /* ray-pass plane from the input plane, mm (default 17) */
  /* Boundary points of the (first) data set (boundary.h; borrowed): ray-pass
   * functions that can follow them are fitted to them. It must hold the data
   * set's heights (rtf_boundary_check); heights it was refined at between
   * them go to the radial function. NULL: none (default). */
  const rtf_boundary *boundary;
  int fit_z;             /* also fit out z and dz (output sphere or surface);
                            default: when the data set's output is not a plane */
  /* Image-space refinement with Ceres after the fit (refine.h): object
   * distances (mm from the scene-side vertex), 0 of them: none. */
  double refine_distances[8];
  size_t nrefine;
  rtf_build_step_fn on_step;
  void *user;
  /* Output surface (outsurf.h): 1 (default) moves wide data on a plane to a
   * sphere about their entrance pupil before fitting (rtf_outsurf_for_data;
   * the report says what was done); 0 fits the data where they are. */
  int output_auto;
  /* 1 (default): a fit whose training error is absurd for its data (out x, y
   * together off by more than RTF_BUILD_ABSURD of the spread of the outputs
   * themselves, or RTF_BUILD_ABSURD_FIELD of the field) stops with RTF_ENOCONV and a message naming the way out;
   * 0: keep such a model. */
  int check_fit;
  /* Direction parametrisation (dirparam.h; default cartesian): otherwise the
   * direction is also fitted as that projection's (u, v), by the same
   * method and term budget (tolerances scaled to angle: x0.5 for the
   * stereographic one), stored under the extension's "direction" key and used
   * by raytransfer; the file's outdx, outdy (outdz) stay the direct fit that
   * pbrt-v4 reads, and the report gives the error of each. Not with --refine. */
  int dirparam;
  /* 1 (default): the report's training-ray direction errors (dir_mrad_*,
   * pbrt_mrad_*) are measured after the fit, one more pass over the data
   * set; 0: skipped (left NAN) unless a direction parametrisation records
   * them in the model. Sweeps and choose, which judge models on held-out
   * rays, skip them (bench/build measures the cost). */
  int direction_report;
} rtf_build_options;

/* A fit is absurd for its data when out x, y together are off (training
 * RMS) by more than RTF_BUILD_ABSURD of the spread of the landing positions,
 * or by more than RTF_BUILD_ABSURD_FIELD of the largest field height on the
 * input plane: rays would land farther off than half the image the model
 * covers. The poorest fits a sweep makes of an ordinary lens, dense degree 1
 * (a paraxial model), leave 3 to 18 % of the spread and 4 to 16 % of the
 * field (Petzval to Tessar, default plan), so sweeps over degrees 1-16 are
 * never stopped; the fisheye on a plane, dense 1, is off by 82 % of its
 * field, and on a plane 100 mm out, dense 5, by 120 %. */
#define RTF_BUILD_ABSURD 0.25
#define RTF_BUILD_ABSURD_FIELD 0.5

void rtf_build_options_default(rtf_build_options *opt);

/* Terms per output for a joint tolerance: g outputs (1..3) whose greedy
 * selection paths have training RMS path[i][j] after j + 1 terms (j < len[i],
 * non-increasing); k[i] (1..len[i]) gets the choice of fewest terms in all
 * with sum_i path[i][k[i] - 1]^2 <= limit^2 (ties: the earliest in
 * lexicographic order of k). Returns 1 when some choice meets the limit, 0
 * when none does (k[i] = len[i] then). */
int rtf_build_allocate(size_t g, const double *const *path, const size_t *len, double limit,
                       size_t *k);

typedef struct rtf_build_report {
  size_t rays_used;                 /* passing rays (before mirroring), all wavelengths */
  size_t nterms[RTF_OUT_COUNT];     /* of the first wavelength */
  double train_rms[RTF_OUT_COUNT];  /* of the first wavelength, output units */
  double cond_max;                  /* largest condition estimate solved */
  double seconds;                   /* wall-clock time of the fit */
  /* Refinement (first wavelength): RMS landing error at the refine distances
   * before and after, on training and held-out field heights, um. */
  double refine_before_um, refine_after_um, refine_heldout_before_um, refine_heldout_after_um;
  rtf_outsurf_choice surface;       /* where the fitted rays end, and why */
  /* First wavelength: training RMS of out x, y together over the RMS spread
   * of out x, y about their means, and over the largest input field height
   * (what check_fit compares with RTF_BUILD_ABSURD, _FIELD). */
  double position_ratio, field_ratio;
  /* First wavelength, training rays: angle between fitted and true output
   * direction, mrad, of the model raytransfer evaluates (dir_*) and of the
   * polynomials pbrt-v4 reads (pbrt_*: dz = sign(outdz) sqrt|1 - dx^2 - dy^2|
   * with a dz polynomial, else sqrt(1 - dx^2 - dy^2)); equal for cartesian.
   * NAN when the options' direction_report was 0 and none was needed. */
  double dir_mrad_rms, dir_mrad_max, pbrt_mrad_rms, pbrt_mrad_max;
} rtf_build_report;

/* Rotate a data set's passing rays to +y and gather them as fit samples
 * (inputs y = r >= 0, dx, dy; every output present in the set). Exposed for
 * experiments. Failed rays are skipped. `heights` (optional, n entries) gets
 * each sample's field-height index. */
int rtf_build_samples(const rtf_raydata *rd, int with_z, rtf_samples *s, size_t **heights,
                      rtf_error *err);

/* Build a model from nsets data sets (one per wavelength; they must agree on
 * thickness and plane offsets, which must be known). The model's extension key
 * records method, degree, terms, data-set size, errors and the domain.
 * Errors: RTF_EINVAL naming missing metadata (thickness, offsets, wavelength)
 * or bad options, and everything the fits and the ray-pass return. */
int rtf_build_model(const rtf_raydata *const *sets, size_t nsets, const rtf_build_options *opt,
                    rtf_model **model, rtf_build_report *rep, rtf_error *err);

/* The models of a sparse selection at several term budgets, from one greedy
 * path per output: every output's selector runs to the largest budget, and at
 * each budget in `budgets` (increasing) the current least-squares solution on
 * the chosen terms — exact on all training rows, from the compressed problem —
 * becomes a model handed to `fn` (borrowed for the call). Cheaper than one fit
 * per budget by the number of budgets. opt->method must be sparse; held-out
 * stopping is off (every budget is reached unless the dictionary runs out, in
 * which case the last models have fewer terms). One data set. */
typedef int (*rtf_build_path_fn)(void *user, size_t budget, const rtf_model *model,
                                 const rtf_build_report *rep);
int rtf_build_sparse_path(const rtf_raydata *rd, const rtf_build_options *opt,
                          const size_t *budgets, size_t nbudgets, rtf_build_path_fn fn,
                          void *user, rtf_error *err);

#endif
