/* mapper_batch.c: the exact lens as a batch mapper (mapper.h): its batched
 * trace, with the pass flags a camera needs; and blocks of rays mapped
 * through any mapper (mapper_impl.h). Invariants: pass[i] is 1 exactly where
 * rtf_tracer_trace_batch says RTF_RAY_PASS; a block maps its rays in queue
 * order, through the batched form only when it belongs to the mapper's ctx. */
#include "mapper.h"

#include <stdint.h>
#include <string.h>

#include "alloc.h"
#include "mapper_impl.h"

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

int rtf_mapper_has_batch(const rtf_mapper *m) {
  return m && m->batch.map && m->batch.ctx == m->ctx;
}

int rtf_mapblock_init(rtf_mapblock *b, const rtf_mapper *m, rtf_error *err) {
  memset(b, 0, sizeof *b);
  b->m = m;
  size_t ws = rtf_mapper_has_batch(m) ? m->batch.workspace : 0;
  b->mem = rtf_malloc_array(12 * (size_t)RTF_MAPPER_BATCH + ws, sizeof(double));
  if (!b->mem) return rtf_error_set(err, RTF_ENOMEM, "map: out of memory for a block of rays");
  double *p = b->mem;
  double **f[12] = {&b->in.ox, &b->in.oy, &b->in.oz, &b->in.dx, &b->in.dy, &b->in.dz,
                    &b->out.ox, &b->out.oy, &b->out.oz, &b->out.dx, &b->out.dy, &b->out.dz};
  for (int k = 0; k < 12; k++, p += RTF_MAPPER_BATCH) *f[k] = p;
  b->ws = ws ? p : NULL;
  return RTF_OK;
}

void rtf_mapblock_free(rtf_mapblock *b) {
  rtf_free(b->mem);
  b->mem = b->ws = NULL;
  b->n = 0;
}

void rtf_mapblock_run(rtf_mapblock *b) {
  const rtf_mapper *m = b->m;
  const size_t n = b->n;
  b->in.n = b->out.n = n;
  if (n == 0) return;
  if (rtf_mapper_has_batch(m)) {
    m->batch.map(m->batch.ctx, &b->in, &b->out, b->pass, b->ws);
    return;
  }
  for (size_t i = 0; i < n; i++) {
    rtf_ray in = {{b->in.ox[i], b->in.oy[i], b->in.oz[i]}, {b->in.dx[i], b->in.dy[i], b->in.dz[i]}}, out;
    b->pass[i] = m->map(m->ctx, &in, &out) != 0;
    if (!b->pass[i]) continue;
    b->out.ox[i] = out.o[0], b->out.oy[i] = out.o[1], b->out.oz[i] = out.o[2];
    b->out.dx[i] = out.d[0], b->out.dy[i] = out.d[1], b->out.dz[i] = out.d[2];
  }
}
