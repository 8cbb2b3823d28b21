/* probe.c: probing a mapper with blocks of rays (probe_impl.h): items over
 * OpenMP threads with a block per thread, and the beam search. Invariant: a
 * beam's answer depends only on which lattice points pass, never on the
 * block size, the thread count or the order rays were mapped in. */
#include "probe_impl.h"

#include <float.h>
#include <math.h>

int rtf_mapblock_for(const rtf_mapper *m, size_t n, rtf_mapblock_item_fn f, void *ctx, rtf_error *err) {
  int nomem = 0;
#ifdef _OPENMP
#pragma omp parallel
#endif
  {
    rtf_mapblock bl;
    const int ok = rtf_mapblock_init(&bl, m, NULL) == RTF_OK;
    if (!ok) {
#ifdef _OPENMP
#pragma omp atomic write
#endif
      nomem = 1;
    }
#ifdef _OPENMP
#pragma omp for schedule(dynamic, 1)
#endif
    for (size_t i = 0; i < n; i++) {
      if (!ok) continue;
      bl.n = 0;
      f(ctx, &bl, i);
    }
    rtf_mapblock_free(&bl);
  }
  if (nomem) return rtf_error_set(err, RTF_ENOMEM, "map: out of memory for a block of rays");
  return RTF_OK;
}

/* Centre of cell a of a k-cell lattice over [-R, R]. */
static double cell_centre(double R, size_t k, size_t a) {
  const double cell = 2 * R / (double)k;
  return -R + cell * ((double)a + 0.5);
}

/* Index ranges [lo, hi] of the cells a level probes, per axis. */
typedef struct span {
  size_t lo[2], hi[2];
} span;

/* Map the queued rays and take in the passing ones; 1 when a passing ray
 * was seen and the search stops at the first. */
static int take(rtf_mapblock *b, double R, size_t k, const rtf_beam_opts *o, rtf_beam *out, span *hit) {
  rtf_mapblock_run(b);
  for (size_t j = 0; j < b->n; j++) {
    if (!b->pass[j]) continue;
    const size_t idx = (size_t)b->aux[j], ia = idx / k, ic = idx % k;
    const double x = cell_centre(R, k, ia), y = cell_centre(R, k, ic);
    out->box[0] = fmin(out->box[0], x);
    out->box[1] = fmax(out->box[1], x);
    out->box[2] = fmin(out->box[2], y);
    out->box[3] = fmax(out->box[3], y);
    out->rmax = fmax(out->rmax, hypot(x, y));
    if (out->hits++ == 0) hit->lo[0] = hit->hi[0] = ia, hit->lo[1] = hit->hi[1] = ic;
    if (ia < hit->lo[0]) hit->lo[0] = ia;
    if (ia > hit->hi[0]) hit->hi[0] = ia;
    if (ic < hit->lo[1]) hit->lo[1] = ic;
    if (ic > hit->hi[1]) hit->hi[1] = ic;
  }
  b->n = 0;
  return o->first_hit && out->hits > 0;
}

/* Probe the cells of span s of the k-cell lattice; 1 when the search stops
 * at a first hit. */
static int probe_span(rtf_mapblock *b, const double film[3], double z, double R, size_t k, const span *s,
                      const rtf_beam_opts *o, rtf_beam *out, span *hit) {
  for (size_t a = s->lo[0]; a <= s->hi[0]; a++)
    for (size_t c = s->lo[1]; c <= s->hi[1]; c++) {
      const double q[3] = {cell_centre(R, k, a), cell_centre(R, k, c), z};
      b->aux[rtf_mapblock_push_toward(b, film, q)] = (double)(a * k + c); /* its cell */
      out->rays++;
      if (b->n == RTF_MAPPER_BATCH && take(b, R, k, o, out, hit)) return 1;
    }
  return b->n && take(b, R, k, o, out, hit);
}

int rtf_beam_search(rtf_mapblock *b, const double film[3], double z, double R, const rtf_beam_opts *o,
                    rtf_beam *out, rtf_error *err) {
  *out = (rtf_beam){0, 0, 0, 0, {DBL_MAX, -DBL_MAX, DBL_MAX, -DBL_MAX}, 0};
  if (!o || o->grid < 1 || o->grid > 4096 || o->levels < 0 || o->levels > 3 || o->whole_levels < 0 ||
      o->whole_levels > o->levels)
    return rtf_error_set(err, RTF_EINVAL, "beam: grid %zu, %d levels (%d whole) out of range", o ? o->grid : 0,
                         o ? o->levels : 0, o ? o->whole_levels : 0);
  if (!(R > 0) || !isfinite(R) || !isfinite(z) || !(film[2] < z) || !isfinite(film[0]) || !isfinite(film[1]))
    return rtf_error_set(err, RTF_EINVAL, "beam: square half-width %g mm at z = %g mm from the film point "
                         "(%g, %g, %g) mm", R, z, film[0], film[1], film[2]);
  const size_t g = o->grid;
  size_t k = g;
  span s = {{0, 0}, {g - 1, g - 1}};
  int hinted = 0;
  for (int lev = 0;; lev++) {
    span hit;
    out->level = lev;
    out->cell = 2 * R / (double)k;
    /* A beam cut by the edge of a part of the lattice (a window, the cells
     * about a hint or coarse hits) goes on beyond it: probe again over a
     * part grown there by its own width, until the beam lies inside. */
    for (;;) {
      hit = (span){{0, 0}, {0, 0}};
      out->hits = 0;
      if (probe_span(b, film, z, R, k, &s, o, out, &hit)) return RTF_OK;
      int grown = 0;
      for (int q = 0; q < 2 && out->hits; q++) {
        const size_t w = s.hi[q] - s.lo[q] + 1;
        if (hit.lo[q] == s.lo[q] && s.lo[q] > 0) s.lo[q] = s.lo[q] > w ? s.lo[q] - w : 0, grown = 1;
        if (hit.hi[q] == s.hi[q] && s.hi[q] < k - 1) s.hi[q] = s.hi[q] + w < k - 1 ? s.hi[q] + w : k - 1, grown = 1;
      }
      if (!grown) break;
    }
    if (out->hits >= o->min_hits || lev == o->levels) return RTF_OK;
    /* the next level: the cells eight times smaller */
    const size_t k2 = 8 * k;
    if (out->hits > 0)
      for (int q = 0; q < 2; q++) {
        s.lo[q] = 8 * (hit.lo[q] >= 2 ? hit.lo[q] - 2 : 0);
        s.hi[q] = 8 * (hit.hi[q] + 2 < k ? hit.hi[q] + 2 : k - 1) + 7;
      }
    else if (o->hint && !hinted) {
      hinted = 1;
      const double cell2 = 2 * R / (double)k2;
      for (int q = 0; q < 2; q++) {
        const double lo = floor((o->hint[2 * q] + R) / cell2) - 16, hi = floor((o->hint[2 * q + 1] + R) / cell2) + 16;
        if (!(lo <= hi) || hi < 0 || lo > (double)(k2 - 1)) return RTF_OK; /* outside the square */
        s.lo[q] = lo > 0 ? (size_t)lo : 0;
        s.hi[q] = hi < (double)(k2 - 1) ? (size_t)hi : k2 - 1;
      }
    } else if (lev < o->whole_levels)
      s = (span){{0, 0}, {k2 - 1, k2 - 1}};
    else
      for (int q = 0; q < 2; q++) s.lo[q] = k2 / 2 - g / 2, s.hi[q] = s.lo[q] + g - 1;
    k = k2;
  }
}
