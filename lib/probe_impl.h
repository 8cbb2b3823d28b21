/* probe_impl.h (internal): probing a mapper with blocks of rays. Two pieces
 * the camera's pupil bounds, the edge-spread functions and rtf_choose share:
 * a loop over items spread across OpenMP threads, each thread with a block of
 * its own (mapper_impl.h); and the search for the beam a film point sends
 * through a plane, on a grid refined where the beam is narrower than a cell. */
#ifndef RTF_PROBE_IMPL_H
#define RTF_PROBE_IMPL_H

#include <math.h>
#include <stddef.h>

#include "error.h"
#include "mapper_impl.h"

/* Queue the ray from o toward the point q; returns its index in the block. */
static inline size_t rtf_mapblock_push_toward(rtf_mapblock *b, const double o[3], const double q[3]) {
  double d[3] = {q[0] - o[0], q[1] - o[1], q[2] - o[2]};
  const double l = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
  for (int j = 0; j < 3; j++) d[j] /= l;
  return rtf_mapblock_push(b, o, d);
}

/* One item of rtf_mapblock_for: `b` is the calling thread's block, empty
 * (b->n == 0) when f is called; f leaves it empty too. */
typedef void (*rtf_mapblock_item_fn)(void *ctx, rtf_mapblock *b, size_t i);

/* f(ctx, b, i) for every i < n, spread over OpenMP threads (dynamic schedule,
 * an item at a time), each thread with its own block of m. Errors: RTF_ENOMEM
 * when a thread's block cannot be allocated, reported once; that thread's
 * items are then not run (what the caller set for them before stays). */
int rtf_mapblock_for(const rtf_mapper *m, size_t n, rtf_mapblock_item_fn f, void *ctx, rtf_error *err);

/* The beam search. From the film point `film`, a ray toward the centre of
 * every cell of a grid x grid lattice over the square [-R, R]^2 of the plane
 * z (lens coordinates); the beam is the cells whose ray passes. Where a
 * lattice sees fewer than min_hits of them, the next level probes a lattice
 * whose cell is eight times smaller: over the coarse hits' cells and two
 * cells around them when there are some; over the whole square when there
 * are none, for the first whole_levels such levels; and beyond them only a
 * window of grid x grid cells about the square's centre (the axis); with a
 * hint, the first level that sees nothing is followed by one over the hint.
 * Where the beam reaches the edge of the part of a lattice probed, that part
 * grows there by its own width and is probed again, until the beam lies
 * inside it (or the part reaches the square's edge).
 * A level's
 * lattice points are those of the whole square's lattice at that level, so
 * a refinement repeats no level's rays and finds what the whole finer
 * lattice would wherever the beam lies within the coarse hits' cells. */
typedef struct rtf_beam_opts {
  size_t grid;       /* cells per side of the first lattice (1..4096) */
  size_t min_hits;   /* fewer passing cells at a level: probe the next */
  int levels;        /* finer levels at most after the first (0..3) */
  int whole_levels;  /* of those, how many may search the whole square */
  int first_hit;     /* a yes/no question: stop at the first passing ray */
  const double *hint; /* or NULL: x0, x1, y0, y1 where the beam is likely (a neighbouring film
                         point's); the first level that sees nothing is followed by one over
                         these bounds and two cells of the level around them, before any other */
} rtf_beam_opts;

typedef struct rtf_beam {
  size_t hits;       /* passing cells at the last level probed */
  size_t rays;       /* rays probed at all levels */
  int level;         /* the last level probed (0: the first lattice) */
  double cell;       /* that level's cell (mm) */
  double box[4];     /* x0, x1, y0, y1 of every passing cell centre probed; x0 > x1 when none */
  double rmax;       /* their largest distance from the axis (0 when none) */
} rtf_beam;

/* Search the beam through b's mapper (b empty; left empty). Errors:
 * RTF_EINVAL for options out of range or a film point not behind the plane
 * (out is then cleared to no beam). */
int rtf_beam_search(rtf_mapblock *b, const double film[3], double z, double R, const rtf_beam_opts *o,
                    rtf_beam *out, rtf_error *err);

#endif
