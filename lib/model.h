/* model.h: a whole ray transfer function: its planes, one set of polynomials
 * and one ray-pass function per wavelength, the domain it was fitted on and how
 * it was fitted; read from and written to the JSON of pbrt-v4's `raytransfer`
 * camera, and applied to rays exactly as that camera does. A model is
 * immutable once loaded or built, and safe to share between threads.
 *
 * Geometry, in the lens coordinates of trace.h (mm, z from the sensor-side
 * vertex toward the scene): the input plane is z = -planeoffsetinput, the
 * scene-side vertex z = thickness, the output plane z = thickness +
 * planeoffsetoutput; a polynomial "outz", when present, gives the output z
 * measured from the scene-side vertex (the paper's Petzval file holds the
 * constant 5, its output offset). pbrt-v4 places the output at thickness +
 * outz and never reads planeoffsetoutput, so the writer adds that constant
 * outz to a model without one; and it puts under "raypass" a method pbrt-v4
 * knows (rtf_raypass_pbrt_standin, pbrtview.h), keeping any other under the
 * extension key as raytransfer.raypass[i], which the reader prefers.
 * pbrtview.h evaluates a file exactly as pbrt-v4 does. */
#ifndef RTF_MODEL_H
#define RTF_MODEL_H

#include <stddef.h>

#include "dirparam.h"
#include "error.h"
#include "mapper.h"
#include "poly.h"
#include "raypass.h"
#include "trace.h"

/* The polynomials of one wavelength for n rays as rtf_polyeval_batch
 * evaluates them (out[k] is the k-th present output): the signature of the
 * C that rtf_polyeval_write_c and `rtf model codegen` write. */
typedef void (*rtf_poly_batch_fn)(size_t n, const double *y, const double *dx, const double *dy,
                                  double *const *out);

/* The polynomials and ray-pass function of one wavelength. */
typedef struct rtf_model_wl {
  double wavelength_nm;
  int present[RTF_OUT_COUNT]; /* which outputs the file holds */
  rtf_poly poly[RTF_OUT_COUNT];
  rtf_raypass *raypass;       /* NULL: the model carries none (every ray is tried) */
  /* What pbrt-v4 gets under "raypass" when it does not know raypass's method
   * or there is none (rtf_raypass_pbrt_standin), else NULL; owned. */
  rtf_raypass *pbrt_raypass;
  rtf_polyeval *ev;           /* evaluator over the present outputs */
  rtf_poly_batch_fn polyfn;   /* NULL, or rtf_model_set_poly_fn's */
  void *polylib;              /* shared object of rtf_model_compile, closed with the model */
  int slot[RTF_OUT_COUNT];    /* output -> evaluator slot, -1 if absent */
} rtf_model_wl;

/* Where a model was fitted: its input domain, so that queries outside it can
 * be refused instead of extrapolated. NAN where unknown (files from other
 * software); every query is then allowed. */
typedef struct rtf_model_domain {
  double max_height;   /* largest |y| on the input plane, mm */
  double dx[2], dy[2]; /* box of rotated input directions */
} rtf_model_domain;

typedef struct rtf_model {
  char *name, *description;
  double thickness;          /* scene-side vertex - sensor-side vertex, mm */
  double planeoffsetinput;   /* mm behind the sensor-side vertex */
  double planeoffsetoutput;  /* mm in front of the scene-side vertex */
  int use_dz_polynomial;     /* take dz from "outdz" (curved output surfaces) */
  size_t nwl;
  rtf_model_wl *wl;
  rtf_model_domain domain;
  struct json_t *extension;  /* the "raytransfer" key: fit metadata, kept verbatim
                                (jansson's type: see raypass.h) */
  /* What the reader saw but did not use (unknown keys), as messages naming
   * the file, the JSON path and the key; see rtf_model_warnings. */
  size_t nread_warnings;
  char (*read_warnings)[RTF_ERROR_MSG_MAX];
  /* The direction parametrisation (dirparam.h) read from the extension's
   * "direction" key: NULL for dx, dy (dz) from the file's polynomials, as
   * pbrt-v4 reads them; else the direction comes from these u, v polynomials
   * and the file's outdx, outdy, outdz are only pbrt-v4's view. */
  rtf_dirmodel *dir;
} rtf_model;

/* Read pbrt-v4 raytransfer JSON from a file or from memory. Accepts the older
 * key "passnopass" for "raypass", scalar numbers where arrays are expected
 * (one-term polynomials written by MATLAB), and files without the extension
 * key. Errors: RTF_EIO, RTF_EPARSE with file:line:column or the JSON path
 * (e.g. "polynomials[0].poly[2].termdx[4]: -1 is not a non-negative integer"),
 * RTF_ENOMEM. */
int rtf_model_load(const char *path, rtf_model **model, rtf_error *err);
int rtf_model_parse(const char *text, size_t len, const char *source, rtf_model **model,
                    rtf_error *err);
/* Write atomically (temporary file, then rename): numbers with 17 significant
 * digits, so that reading the file back gives the same model bit for bit. */
int rtf_model_save(const rtf_model *model, const char *path, rtf_error *err);
/* What a loaded model's reader did not use: keys it does not know at the top
 * level, in polynomials[] and in poly[] (a typo such as "coef" for "coeff"
 * would otherwise pass unseen, the key named with the nearest known one). The
 * "raytransfer" extension is kept verbatim and not checked. Writes up to
 * `max` messages into msgs; returns how many it wrote. */
size_t rtf_model_warnings(const rtf_model *model, char (*msgs)[RTF_ERROR_MSG_MAX], size_t max);
/* The JSON object itself (a new reference). */
int rtf_model_to_json(const rtf_model *model, struct json_t **root, rtf_error *err);

/* An empty model (no wavelengths) with its planes, to be filled with
 * rtf_model_add_wavelength. */
int rtf_model_new(const char *name, double thickness, double planeoffsetinput,
                  double planeoffsetoutput, int use_dz_polynomial, rtf_model **model,
                  rtf_error *err);
/* Add a wavelength: polys[k] for output k where present[k] (copied); raypass
 * (may be NULL) is taken over by the model (freed with it, also on error). */
int rtf_model_add_wavelength(rtf_model *model, double wavelength_nm, const int *present,
                             const rtf_poly *polys, rtf_raypass *raypass, rtf_error *err);
void rtf_model_free(rtf_model *model);
/* Replace the polynomial of one output at wavelength wl (copied) and rebuild
 * its evaluator; for refinement while a model is still being built, never on
 * a model other threads use. Errors: RTF_ENOMEM (the model is unchanged). */
int rtf_model_set_poly(rtf_model *model, size_t wl, int output, const rtf_poly *poly,
                       rtf_error *err);

/* (Re)read m->dir from m->extension's "direction" key (after building a
 * model and setting its extension). Errors: those of rtf_dirmodel_from_json
 * (the model keeps the direction model it had). */
int rtf_model_attach_direction(rtf_model *model, rtf_error *err);

/* Index of the wavelength nearest to `nm` (0 for a single-wavelength model). */
size_t rtf_model_wavelength_index(const rtf_model *model, double nm);

/* Why a ray did not come through. */
enum {
  RTF_MODEL_PASS = 0,
  RTF_MODEL_VIGNETTED,  /* the ray-pass function says no */
  RTF_MODEL_REFUSED,    /* outside the fitted domain, or a direction that is no
                           unit vector: never extrapolated */
  RTF_MODEL_BACKWARD    /* the input ray does not head toward the lens */
};

/* Apply the model to a ray on the sensor side (lens coordinates), as pbrt-v4's
 * raytransfer camera does: move it to the input plane, rotate it about the
 * axis so its origin lies on +y (a ray exactly on the axis is turned by 90
 * degrees, as pbrt-v4's atan2(0, 0) = 0 does), ask the ray-pass function,
 * evaluate the polynomials, take dz = sqrt(1 - dx^2 - dy^2) with the sign of
 * the dz polynomial when there is one (pbrt-v4's rule: dx, dy are kept as
 * they are), rotate back. `out` is on the output plane (or the surface the
 * outz polynomial describes). Returns an RTF_MODEL_ code; 1 - dx^2 - dy^2 < 0
 * is refused (pbrt-v4 takes |.| there and warns). */
int rtf_model_apply(const rtf_model *model, size_t wl, const rtf_ray *in, rtf_ray *out);

/* The model's inputs for a ray: moved to the input plane and rotated about
 * the axis so that its origin lies on +y at height *r, with the rotated
 * direction (*dx, *dy) and the unit vector (*ux, *uy) of the original origin
 * (the rotation to undo: rtf_model_rotate_back). d_z must be positive. */
void rtf_model_input(const rtf_model *model, const rtf_ray *in, double *r, double *dx,
                     double *dy, double *ux, double *uy);
/* Undo that rotation for a point or direction (vx, vy) of the rotated frame. */
static inline void rtf_model_rotate_back(double ux, double uy, double vx, double vy, double *x,
                                         double *y) {
  *x = vx * uy + vy * ux;
  *y = -vx * ux + vy * uy;
}

/* The same for n rays (structure of arrays; in and out may be the same batch),
 * status[i] an RTF_MODEL_ code; the outputs of a ray that does not pass are
 * NAN. Status and the arithmetic outside the polynomials are rtf_model_apply's
 * (the polynomials differ from it by rounding). Vignetted and refused rays
 * are compacted out before the polynomials, so they cost little. `ws` is a
 * workspace of at least rtf_model_workspace_size(n) doubles (no allocation
 * inside): one block of 256 rays' arrays, the same size whatever n. */
size_t rtf_model_workspace_size(size_t n);
/* The rays per block rtf_model_apply_batch works in for wavelength wl on
 * this processor (256, or 128 where the ray-pass query keeps buffers of its
 * own): its polynomials see the passing rays of one block per call. For
 * benchmarks that time the parts of a batch on their own. */
size_t rtf_model_batch_block(const rtf_model *model, size_t wl);
/* Let rtf_model_apply_batch evaluate wavelength wl's polynomials with fn,
 * e.g. the model's own polynomials compiled from `rtf model codegen` (the
 * rest, rotation, domain and ray-pass tests and the direction, stays the
 * same); NULL goes back to the built-in evaluator. fn is checked at once
 * against the built-in evaluator on a grid over the fitted domain and
 * refused when any output differs by more than rounding (1e-7 of that
 * output's largest value there): code written for another model (the model
 * then keeps the function it had). Set it
 * before sharing the model between threads; rtf_model_apply (one ray) and
 * rtf_model_set_poly (which clears it) go on with the built-in evaluator.
 * Errors: RTF_EINVAL. */
int rtf_model_set_poly_fn(rtf_model *model, size_t wl, rtf_poly_batch_fn fn, rtf_error *err);
void rtf_model_apply_batch(const rtf_model *model, size_t wl, const rtf_raybatch *in,
                           rtf_raybatch *out, uint8_t *status, double *ws);

/* A batch of rays in single precision (structure of arrays), as renderers
 * that evaluate in float (pbrt-v4) hold them. */
typedef struct rtf_raybatch_f {
  size_t n;
  float *ox, *oy, *oz, *dx, *dy, *dz;
} rtf_raybatch_f;
/* rtf_model_apply_batch in single precision, every step in float as pbrt-v4
 * evaluates a model (the polynomials with their coefficients rounded to
 * float, rtf_polyeval_batch_f): the same statuses up to float rounding near
 * an edge (the domain bounds are widened by 1e-6 relative for it), outputs
 * NAN where a ray does not pass. `ws` holds at least
 * rtf_model_workspace_size_f(n) floats. rtf_eval_lens reports the position
 * error this costs (float32_position_um). */
size_t rtf_model_workspace_size_f(size_t n);
void rtf_model_apply_batch_f(const rtf_model *model, size_t wl, const rtf_raybatch_f *in,
                             rtf_raybatch_f *out, uint8_t *status, float *ws);

/* Compile every wavelength's polynomials as generated C (what `rtf model
 * codegen` writes) with the C compiler found at run time ($RTF_CC, else $CC,
 * else "cc": a program name, looked up in PATH), load the object and set it
 * with rtf_model_set_poly_fn (so it is checked against the built-in
 * evaluator), for rtf_model_apply_batch at the speed of generated C. AVX2
 * and FMA flags are added where this processor has them. Objects are cached
 * in `cache_dir` (NULL: $RTF_CACHE_DIR, else $XDG_CACHE_HOME/raytransfer,
 * else $HOME/.cache/raytransfer; created 0700, keep it private: it holds
 * code that is loaded) under a hash of the source, compiler and flags, so a
 * model loaded again costs one dlopen. *ncompiled (may be NULL) gets the
 * number of wavelengths compiled. Call it before sharing the model between
 * threads. Errors: RTF_EUNSUPPORTED when no compiler can be run or it fails
 * (the model is unchanged and goes on with the built-in evaluator: callers
 * that only want speed may ignore it), RTF_EIO (cache folder), RTF_EINVAL
 * (an object that is not the model's own), RTF_ENOMEM. */
int rtf_model_compile(rtf_model *model, const char *cache_dir, size_t *ncompiled, rtf_error *err);
/* The cache folder rtf_model_compile uses for `cache_dir` (the same rule:
 * the argument, else $RTF_CACHE_DIR, else $XDG_CACHE_HOME/raytransfer, else
 * $HOME/.cache/raytransfer) into out (len bytes), for messages. Errors:
 * RTF_EUNSUPPORTED when none of them is set, RTF_EINVAL when the path does
 * not fit in len. */
int rtf_model_cache_dir(const char *cache_dir, char *out, size_t len, rtf_error *err);

/* A model as a mapper (mapper.h) at one wavelength index; `model` must outlive m. */
typedef struct rtf_model_mapper_ctx {
  const rtf_model *model;
  size_t wl;
} rtf_model_mapper_ctx;
void rtf_model_mapper(const rtf_model_mapper_ctx *ctx, rtf_mapper *m);
/* The same as a batch mapper (mapper.h): rtf_model_apply_batch, so a camera
 * that sends its rays in batches pays the model's batched cost. */
void rtf_model_mapper_batch(const rtf_model_mapper_ctx *ctx, rtf_mapper_batch *b);

/* The model's own paraxial matrix, from the linear terms of its polynomials:
 * (y, u) on the input plane to (y, u) on the output plane, u the direction
 * component (the sine of the angle; equal to it near the axis). Row major
 * A B C D. Errors: RTF_EINVAL when out y or out dy has no linear term in y or
 * dy (a model that cannot say where it focuses). */
int rtf_model_paraxial(const rtf_model *model, size_t wl, double abcd[4], rtf_error *err);
/* Film distance (film to the sensor-side vertex, mm) that focuses an object
 * `object_distance_mm` in front of the scene-side vertex (INFINITY allowed),
 * from rtf_model_paraxial alone: what a user of a black-box model can know.
 * Errors: as rtf_model_paraxial; RTF_ERANGE for a virtual image. */
int rtf_model_focus(const rtf_model *model, size_t wl, double object_distance_mm,
                    double *film_distance_mm, rtf_error *err);

/* Terms per output summed over wavelengths, and bytes of coefficients and
 * exponents (what a renderer holds) plus the ray-pass parameters. */
size_t rtf_model_size_bytes(const rtf_model *model);
/* Deterministic cost of one ray at wavelength wl: polynomial operations. */
size_t rtf_model_ops_per_ray(const rtf_model *model, size_t wl);

/* JSON names of the outputs: "outx" ... "outdz". */
const char *rtf_model_output_key(int output);

#endif
