/* mapper_impl.h (internal): a block of rays mapped through an rtf_mapper in its
 * batched form (rtf_mapper.batch) where it has one, ray by ray through its
 * `map` otherwise, for the measures that map many rays (esf.c, metrics.c,
 * relillum.c). Rays are queued in order and come back in that order, so a
 * measure that sums over them in queue order gives the one-ray result
 * whichever way they were mapped (up to the batched mapping's own rounding:
 * trace.h, model.h). A block belongs to one thread. */
#ifndef RTF_MAPPER_IMPL_H
#define RTF_MAPPER_IMPL_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "mapper.h"

typedef struct rtf_mapblock {
  const rtf_mapper *m;
  size_t n;                        /* rays queued (at most RTF_MAPPER_BATCH) */
  rtf_raybatch in, out;            /* RTF_MAPPER_BATCH rays each */
  uint8_t pass[RTF_MAPPER_BATCH];  /* after rtf_mapblock_run: 1 where ray i passes */
  double aux[RTF_MAPPER_BATCH];    /* one number per ray for the caller (a weight) */
  double *ws;                      /* the batch mapper's workspace */
  double *mem;
} rtf_mapblock;

/* 1 when m's batched form is usable (set, and for this ctx). */
int rtf_mapper_has_batch(const rtf_mapper *m);

/* Errors: RTF_ENOMEM (b is then empty and safe to free). */
int rtf_mapblock_init(rtf_mapblock *b, const rtf_mapper *m, rtf_error *err);
void rtf_mapblock_free(rtf_mapblock *b);

/* Queue a ray (origin o, direction d); returns its index in the block.
 * The caller runs the block when it is full (n == RTF_MAPPER_BATCH). */
static inline size_t rtf_mapblock_push(rtf_mapblock *b, const double o[3], const double d[3]) {
  size_t i = b->n++;
  b->in.ox[i] = o[0], b->in.oy[i] = o[1], b->in.oz[i] = o[2];
  b->in.dx[i] = d[0], b->in.dy[i] = d[1], b->in.dz[i] = d[2];
  return i;
}

/* Map the queued rays: pass[i], and out ray i where it passes. */
void rtf_mapblock_run(rtf_mapblock *b);

#endif
