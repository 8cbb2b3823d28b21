/* trace.h: the exact sequential ray trace through a lens prescription, the
 * ground truth of raytransfer. Rays travel from the sensor side to the scene
 * side (or back). Sequential as in Zemax: every surface is met in order on its
 * vertex cap, even where that point lies behind the ray. A tracer is immutable
 * once built and safe to use from many threads; tracing allocates nothing.
 *
 * Coordinates: mm, z along the axis from the sensor-side vertex toward the
 * scene (lens.h); directions are unit vectors. */
#ifndef RTF_TRACE_H
#define RTF_TRACE_H

#include <stddef.h>
#include <stdint.h>
#include "error.h"
#include "lens.h"

typedef struct rtf_ray {
  double o[3]; /* origin */
  double d[3]; /* unit direction */
} rtf_ray;

/* Where a sensor-to-scene trace ends. */
typedef enum rtf_output_kind {
  RTF_OUTPUT_PLANE = 0,   /* plane z = z_mm */
  RTF_OUTPUT_SPHERE,      /* sphere of `radius_mm` centred on the axis at z_mm;
                             the intersection nearest the scene-side vertex is taken */
  RTF_OUTPUT_FRONT        /* the scene-side lens surface itself: the ray stops there */
} rtf_output_kind;

typedef struct rtf_output_surface {
  rtf_output_kind kind;
  double z_mm;      /* plane position, or sphere centre */
  double radius_mm; /* sphere only */
} rtf_output;

/* Outcome of one ray. */
typedef enum rtf_ray_status {
  RTF_RAY_PASS = 0,
  RTF_RAY_CLIPPED,       /* outside the semi-aperture of `surface` */
  RTF_RAY_MISSED,        /* does not meet the sphere of `surface` */
  RTF_RAY_TIR,           /* total internal reflection at `surface` */
  RTF_RAY_MISSED_OUTPUT, /* passed the lens but misses the output plane or sphere */
  RTF_RAY_NOCONV,        /* the intersection with the asphere `surface` did not converge */
  RTF_RAY_OUTSIDE        /* the ray meets the asphere `surface` only beyond its valid
                            aperture, 1 - (1 + k) c^2 r^2 < 0, where it has no sag */
} rtf_ray_status;

typedef struct rtf_tracer rtf_tracer;

/* Build a tracer for `lens` at a wavelength (nm), ending at `out` (NULL: the
 * plane through the scene-side vertex). The lens must outlive the tracer. */
int rtf_tracer_new(const rtf_lens *lens, double wavelength_nm, const rtf_output *out,
                   rtf_tracer **tr, rtf_error *err);
void rtf_tracer_free(rtf_tracer *tr);
const rtf_lens *rtf_tracer_lens(const rtf_tracer *tr);
double rtf_tracer_wavelength(const rtf_tracer *tr);

/* Trace one ray from the sensor side toward the scene. `in` may start anywhere
 * on the sensor side of the sensor-side vertex (z <= 0 is typical). On
 * RTF_RAY_PASS `out` holds the ray on the output surface; otherwise `out` is
 * the ray at the failing surface. `surface` (optional) gets the file index of
 * the failing surface (-1 on pass). Returns an rtf_ray_status. */
int rtf_tracer_trace(const rtf_tracer *tr, const rtf_ray *in, rtf_ray *out, int *surface);

/* Trace one ray from the scene side toward the sensor, ending on the plane
 * z = z_end_mm (behind the sensor-side vertex). Same statuses. */
int rtf_tracer_trace_back(const rtf_tracer *tr, const rtf_ray *in, double z_end_mm,
                          rtf_ray *out, int *surface);

/* A batch of rays, structure of arrays. */
typedef struct rtf_raybatch {
  size_t n;
  double *ox, *oy, *oz, *dx, *dy, *dz;
} rtf_raybatch;

/* Trace n rays sensor -> scene, with the same statuses, failing surfaces and
 * output rays as rtf_tracer_trace ray by ray, to within 1e-12 mm (the kernels
 * take shorter routes to the same numbers: see trace_batch.c). `in` and `out`
 * may be the same batch (in place); out holds in->n rays. status[i] gets an
 * rtf_ray_status; surface (optional) the failing surface (-1 when none).
 * Runs on the best instruction set of the CPU (rtf_trace_isa_best). */
void rtf_tracer_trace_batch(const rtf_tracer *tr, const rtf_raybatch *in, rtf_raybatch *out,
                            uint8_t *status, int16_t *surface);

/* Instruction sets of the batched trace, chosen at run time. */
typedef enum rtf_trace_isa {
  RTF_TRACE_ISA_AUTO = 0, /* the best this CPU has */
  RTF_TRACE_ISA_PORTABLE, /* plain C, any CPU */
  RTF_TRACE_ISA_AVX2      /* AVX2 + FMA, four rays per vector (x86-64) */
} rtf_trace_isa;

/* The instruction set RTF_TRACE_ISA_AUTO picks on this CPU, and a name. */
rtf_trace_isa rtf_trace_isa_best(void);
const char *rtf_trace_isa_name(rtf_trace_isa isa);

/* rtf_tracer_trace_batch on a given instruction set, for tests and benches
 * that compare them. Errors: RTF_EINVAL for a NULL argument, an output batch
 * shorter than the input, an unknown set or one this CPU lacks. */
int rtf_tracer_trace_batch_isa(const rtf_tracer *tr, rtf_trace_isa isa, const rtf_raybatch *in,
                               rtf_raybatch *out, uint8_t *status, int16_t *surface,
                               rtf_error *err);

/* Human-readable name of an rtf_ray_status. */
const char *rtf_ray_status_name(int status);

#endif
