/* mapper_batch.c: the exact lens as a batch mapper (mapper.h): its batched
 * trace, with the pass flags a camera needs. Invariant: pass[i] is 1 exactly
 * where rtf_tracer_trace_batch says RTF_RAY_PASS. */
#include "mapper.h"

#include <stdint.h>

static void tracer_batch(const void *ctx, const rtf_raybatch *in, rtf_raybatch *out,
                         uint8_t *pass, double *ws) {
  (void)ws;
  rtf_tracer_trace_batch((const rtf_tracer *)ctx, in, out, pass, NULL);
  for (size_t i = 0; i < in->n; i++) pass[i] = pass[i] == RTF_RAY_PASS;
}

void rtf_tracer_mapper_batch(const rtf_tracer *tr, rtf_mapper_batch *b) {
  b->map = tracer_batch;
  b->ctx = tr;
  b->workspace = 0;
}
