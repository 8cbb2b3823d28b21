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

#include "trace.h"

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
} rtf_mapper;

/* The exact lens as a mapper; `tr` must outlive `m`. */
void rtf_tracer_mapper(const rtf_tracer *tr, rtf_mapper *m);

#endif
