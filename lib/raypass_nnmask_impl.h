/* raypass_nnmask_impl.h: what the nearest-neighbour mask's query and JSON
 * (raypass_nnmask.c) and its builder (raypass_nnmask_build.c, FLANN) share:
 * the mask itself and the builder's input. The mask's invariant and its
 * JSON form are described in raypass_nnmask.c. */
#ifndef RTF_RAYPASS_NNMASK_IMPL_H
#define RTF_RAYPASS_NNMASK_IMPL_H

#include <stddef.h>
#include <stdint.h>

#include "raypass_impl.h"

/* Quantum: a node's value counts 1/RP_Q of the smaller cell side, so the
 * int16 range holds +-32 cells. */
#define RP_Q 1024.0
/* Interval rows: h_a, 1/(h_b - h_a), cy_a, cy_b - cy_a, the refusal radii
 * squared of a and b, ga, gb (below). */
enum { ROW = 8 };
/* A slice whose passing region spans less than this fraction of its
 * neighbour's (the field's edge, where a region shrinks to a point, or
 * nothing passes) is degenerate: between the two, the neighbour's region
 * shrinks about the moving centre in proportion (ga: b is degenerate, gb: a
 * is), as a boundary radius interpolated linearly would, instead of
 * interpolating the two distances (which would shrink an elongated region
 * by its narrow width). */
#define RP_DEGENERATE 0.2

/* The whole mask, memory and JSON alike, stays within this (64 KB); the
 * grid gets what the per-slice numbers leave. */
#define RTF_NNMASK_BYTES 65536

typedef struct mask {
  size_t nh;     /* slices (sampled heights) */
  size_t ns;     /* slices in g: nh, or 2 (a copy) when nh == 1 */
  int nu, nv;
  double *h;     /* nh + 1 heights, the last +inf */
  double *cy, *rr; /* per slice; rr: refusal radius (INFINITY: none) */
  double su, sv, q;  /* cell (mm) and value unit (mm) */
  double iu, iv;     /* 1 / su, 1 / sv */
  double *pbox;  /* 3 per slice: |px| max, py min, py max of passing nodes (NAN: none) */
  int16_t *g;    /* ns * nv * nu */
  double *row;   /* ni * ROW */
  size_t ni;     /* intervals: nh - 1, or 1 */
  int32_t *lo;   /* nb: first candidate interval of each height bucket */
  size_t nb;
  double iw;     /* buckets per mm */
  int cmax;      /* compares after the bucket */
  int uniform;   /* heights evenly spaced (to 1e-12): the interval by one product */
  double idh;    /* (nh - 1) / (last height - first), uniform only */
  int one_class;
  double refuse, one_class_radius;
  /* The float query's constants (classify_f_avx2): q, 1 / su, 1 / sv, su,
   * sv, (nv - 1) / 2, nu - 1, nv - 1 rounded to float (the int16 nodes
   * are exact in float and are read as they are); and the magnitudes of
   * its rounding rule (raypass.h): amax, the largest |node value| q (mm);
   * lip, the largest slope of the bilinear field (q times the largest
   * difference of neighbouring nodes over the cell side, mm per mm);
   * frame, the larger side of the frame (mm). */
  float qf, iuf, ivf, suf, svf, halff, umaxf, vmaxf;
  double amax, lip, frame;
  /* The float query's heights, so that it refuses heights and (uneven
   * heights) finds intervals as the double query does on the widened
   * height, by float compares: h0f, hlf the smallest float >= the first
   * height and the
   * largest <= the last (a float r lies in [h0, hl] exactly where it lies in
   * [h0f, hlf]); tf (ni + 1: -inf, then the smallest float of [h0f, hlf]
   * whose interval_of is >= k for k = 1 .. ni - 1 (+inf where none), then
   * +inf), so that a float rc in [h0f, hlf] has interval k exactly where
   * tf[k] <= rc < tf[k + 1] (interval_of is monotone in rc). */
  float h0f, hlf;
  float *tf;
} mask;

static inline size_t slice_size(const mask *m) { return (size_t)m->nu * (size_t)m->nv; }

/* A mask of nh slices of nu x nv nodes, its tables unset (NULL: out of
 * memory); nnmask_free frees one (NULL is fine). */
mask *nnmask_alloc(size_t nh, int nu, int nv);
void nnmask_free(void *p);
/* The derived tables (rows, height buckets, passing boxes) from the slices. */
void nnmask_finish(mask *m);


/* What the builder reads: labelled points per height (two-class: passing
 * and failing; one-class: passing only) and optional boundary points, each
 * in direction order per height, px >= 0. */
typedef struct src {
  size_t nh;
  const double *heights;
  size_t n;
  const double *px, *py;
  const uint8_t *lab;
  const size_t *hk;
  int one_class;
  size_t nb;
  const double *bx, *by;
  const size_t *bk;
  const double *bcy; /* per height or NULL */
  double refuse, ocr, straddle;
} src;

/* A mask from labelled points (and boundary points, if any). Errors:
 * RTF_EINVAL (nothing to build from), RTF_ENOMEM. */
int nnmask_build(const src *s, mask **out, rtf_error *err);
/* The method's fit: the samples as the builder reads them, then built. */
int nnmask_fit(const rtf_raypass_samples *s, const rtf_raypass_options *o, void **state, rtf_error *err);

#endif
