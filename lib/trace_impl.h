/* trace_impl.h: what the scalar tracer (trace.c) shares with the batched
 * kernels (trace_batch.c, portable; trace_avx2.c, AVX2 + FMA): the surface
 * table in trace order, each surface labelled with the kernel that handles
 * it, and the block of rays the kernels work on. Private to librtf. */
#ifndef RTF_TRACE_IMPL_H
#define RTF_TRACE_IMPL_H

#include <stddef.h>
#include <stdint.h>
#include "asphere.h"
#include "trace.h"

/* Which kernel traces a surface. Every kind but TSURF_GENERIC has a batched
 * kernel of its own; TSURF_GENERIC surfaces (any surface the kernels do not
 * know, e.g. a new surface type) go through the scalar surface step one ray at
 * a time, so the batched trace is right for every surface the scalar one is. */
typedef enum tsurf_kind {
  TSURF_SPHERE = 0,   /* sphere, different indices on its two sides */
  TSURF_SPHERE_PASS,  /* sphere between equal indices: meet and clip only */
  TSURF_FLAT,         /* plane, different indices */
  TSURF_FLAT_PASS,    /* plane between equal indices (the stop): meet and clip */
  TSURF_ASPHERE,      /* even asphere (tsurf.asph): Newton over the block, masked */
  TSURF_GENERIC       /* anything else: the scalar step, ray by ray */
} tsurf_kind;

typedef struct tsurf {
  double z;    /* vertex */
  double c;    /* curvature in lens coordinates (z toward the scene) */
  double sa2;  /* semi-aperture squared */
  double n_in, n_out; /* index before / after, in the direction of travel */
  double eta;  /* n_in / n_out */
  int file_index;
  tsurf_kind kind;
  const rtf_asphere *asph; /* NULL for a sphere; else the surface in lens coordinates */
} tsurf;

struct rtf_tracer {
  const rtf_lens *lens;
  double wl;
  rtf_output out;
  size_t n;
  tsurf *fwd; /* sensor -> scene order */
  tsurf *bwd; /* scene -> sensor order */
  rtf_asphere *asph; /* per file surface, used by the aspheric ones */
};

/* The scalar step through one surface (trace.c): p, d in place; returns an
 * rtf_ray_status. The batched path calls it for TSURF_GENERIC surfaces. */
int trace_surface_step(const tsurf *s, double p[3], double d[3]);
/* The scalar step onto the output surface (trace.c); p in place. */
int trace_output_step(const rtf_output *o, double p[3], const double d[3]);

/* Rays per block: its arrays (2 KiB each at 256) stay in L1 while every
 * surface runs over them, and the per-surface setup is shared by enough rays
 * (256 ran faster than 128 and 512 in bench/trace). A multiple of 4, the AVX2
 * width. */
#define TRACE_BLOCK 256

/* A block of live rays, structure of arrays, compacted: lanes [0, m) hold the
 * rays still travelling, idx their position in the caller's batch. Rays leave
 * the block when they stop and are written to the caller's arrays then. */
typedef struct trace_block {
  double x[TRACE_BLOCK] __attribute__((aligned(32)));
  double y[TRACE_BLOCK] __attribute__((aligned(32)));
  double z[TRACE_BLOCK] __attribute__((aligned(32)));
  double dx[TRACE_BLOCK] __attribute__((aligned(32)));
  double dy[TRACE_BLOCK] __attribute__((aligned(32)));
  double dz[TRACE_BLOCK] __attribute__((aligned(32)));
  int64_t idx[TRACE_BLOCK] __attribute__((aligned(32)));
  /* Scratch of the AVX2 kernels between their two passes over a surface. */
  double t[TRACE_BLOCK] __attribute__((aligned(32)));
  double a[TRACE_BLOCK] __attribute__((aligned(32)));
  uint8_t flags[TRACE_BLOCK / 4];
  size_t m;
} trace_block;

/* Where stopped rays go: the caller's output batch and status arrays. */
typedef struct trace_sink {
  rtf_raybatch *out;
  uint8_t *status;
  int16_t *surface; /* may be NULL */
} trace_sink;

/* Write one stopped ray (or, with status PASS or MISSED_OUTPUT, one finished
 * ray) to the sink. */
static inline void trace_sink_put(const trace_sink *k, int64_t i, double x, double y, double z,
                                  double dx, double dy, double dz, int status, int surface) {
  k->out->ox[i] = x;
  k->out->oy[i] = y;
  k->out->oz[i] = z;
  k->out->dx[i] = dx;
  k->out->dy[i] = dy;
  k->out->dz[i] = dz;
  k->status[i] = (uint8_t)status;
  if (k->surface) k->surface[i] = (int16_t)surface;
}

/* Trace the rays [at, at + n) of `in` (n <= TRACE_BLOCK) through the whole
 * lens and the output surface into the sink: portable C, and AVX2 + FMA (only
 * to be called where the CPU has both). */
void trace_block_portable(const rtf_tracer *tr, const rtf_raybatch *in, size_t at, size_t n,
                          const trace_sink *k);
void trace_block_avx2(const rtf_tracer *tr, const rtf_raybatch *in, size_t at, size_t n,
                      const trace_sink *k);
/* One surface over a block, portable (used by the AVX2 driver for
 * TSURF_GENERIC surfaces). */
void trace_surface_portable(const tsurf *s, trace_block *b, const trace_sink *k);

/* The batched asphere kernels (TSURF_ASPHERE) run Newton's method over the
 * whole block in passes: the start for every ray, then one step for every ray
 * still iterating, pass after pass, then the move, clip and refraction. The
 * rays of one pass are independent, so their square roots and divisions
 * overlap in the core where one ray's chain would leave it waiting. A ray
 * stays on this path only while its iteration is the plain one: it starts on
 * the conic (or the vertex plane) inside the valid aperture, no step has to be
 * halved back into the aperture, the slope never vanishes and it converges
 * within TRACE_ASPH_FAST_ITER steps. Any other ray (rare: rim rays, grazing
 * rays, poor starts) is traced again from its incoming state by the one-ray
 * step (rtf_asphere_step), so its status, failing surface and position are
 * the scalar trace's. */
#define TRACE_ASPH_FAST_ITER 8

/* Newton state of a block on an aspheric surface. */
typedef struct trace_asph_scratch {
  double t[TRACE_BLOCK] __attribute__((aligned(32)));  /* iterate (ray parameter) */
  uint8_t state[TRACE_BLOCK]; /* TRACE_ASPH_ITER, _DONE or _SCALAR per ray (portable) */
  uint16_t live[TRACE_BLOCK]; /* rays (portable) or vectors (AVX2) still iterating */
} trace_asph_scratch;

enum { TRACE_ASPH_ITER = 0, TRACE_ASPH_DONE = 1, TRACE_ASPH_SCALAR = 2 };

/* The aspheric surface over the block's live rays, portable C; stopped rays
 * go to the sink. */
void trace_asphere_portable(const tsurf *s, trace_block *b, const trace_sink *k);

#endif
