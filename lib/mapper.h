/* mapper.h: the one interface through which cameras, edge-spread, relative
 * illumination and evaluation see a lens: something that maps a ray leaving the
 * film side to the ray leaving the scene side, or says it is vignetted. The
 * exact tracer (trace.h) and an RTF model (model.h) both provide one, so every
 * metric treats the exact lens and its models identically. A mapper is
 * read-only and safe to call from many threads.
 *
 * Coordinates are lens coordinates (trace.h): mm, z from the sensor-side
 * vertex toward the scene; the film lies at z = -film_distance. */
#ifndef RTF_MAPPER_H
#define RTF_MAPPER_H

#include <stddef.h>
#include <stdint.h>

#include "trace.h"

/* The same mapping for a batch of rays at once (structure of arrays, up to
 * RTF_MAPPER_BATCH rays; in and out may be one batch): pass[i] = 1 where ray
 * i passes, and out holds it; elsewhere out is unspecified. ws is a
 * workspace of at least `workspace` doubles. For renderers that send camera
 * rays a tile at a time, so that their cost is the model's batched cost,
 * and for the measures that map many rays (esf.h, relillum.h, metrics.h). */
enum { RTF_MAPPER_BATCH = 256 };
typedef struct rtf_mapper_batch {
  void (*map)(const void *ctx, const rtf_raybatch *in, rtf_raybatch *out, uint8_t *pass,
              double *ws);
  const void *ctx;
  size_t workspace; /* doubles, for RTF_MAPPER_BATCH rays */
} rtf_mapper_batch;

typedef struct rtf_mapper {
  /* Map `in` (any ray on the film side heading toward the lens; its origin may
   * be on the film) to the ray leaving the scene side. Returns 1 and fills
   * `out` when the ray passes, 0 when it is vignetted or refused. */
  int (*map)(const void *ctx, const rtf_ray *in, rtf_ray *out);
  const void *ctx;
  /* Sensor-side extent: rays are meaningful only if they start behind this z
   * (the input plane of a model; 0, the sensor-side vertex, for a lens). */
  double input_z;
  /* Half-width (mm) of a disc centred on the axis at z = `aperture_z` that every
   * passing ray crosses (a bound for sampling from the film; the largest
   * semi-aperture on the sensor side for a lens). */
  double aperture_z, aperture_radius;
  /* Optional: the same mapping in blocks (rtf_tracer_mapper and
   * rtf_model_mapper fill it), which the ESF, relative illumination and
   * evaluation use. It is used only when batch.map is set and
   * batch.ctx equals ctx, so a mapper copied and given another ctx goes
   * back to `map` ray by ray; a mapper built by hand leaves it zero (as an
   * initialiser that does not name it does). */
  rtf_mapper_batch batch;
} rtf_mapper;

/* The exact lens as a mapper; `tr` must outlive `m`. */
void rtf_tracer_mapper(const rtf_tracer *tr, rtf_mapper *m);

/* The exact lens's batched trace (rtf_tracer_trace_batch) as a batch mapper. */
void rtf_tracer_mapper_batch(const rtf_tracer *tr, rtf_mapper_batch *b);

#endif
