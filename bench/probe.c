/* bench/probe.c: what the shared beam search (lib/probe.c) costs rtf choose's
 * two probes against the loops they replace, side by side in one process on
 * one thread: "does any ray from film height h pass" (a 64-cell grid on the
 * vertex plane, the whole square 8x finer where it sees nothing) and "how far
 * from the axis the beam reaches on the input plane" (a 96-cell grid, 8x
 * finer where it sees under 16 cells). The reference traces each ray through
 * rtf_tracer_trace, as those loops did; the search maps blocks through the
 * batched exact trace. Alternating, best of REPS runs each; prints ms per
 * call, the ratio, and both answers (they must agree).
 *
 * usage: bench/probe [--quick] [LENS...]   (default dgauss28deg us7535658 petzval) */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "mapper_impl.h"
#include "probe_impl.h"
#include "rtf.h"
#include "clock.h"

static void die(const rtf_error *e) {
  fprintf(stderr, "bench/probe: %s\n", e->msg);
  exit(1);
}

typedef struct probe {
  const rtf_tracer *tr;
  double film, h, z, R;
  int yes_no; /* 1: any pass (64, then 512 where dark); 0: farthest (96, then 768 under 16) */
} probe;

/* The loops rtf choose ran before the beam search, ray by ray. */
static double reference(const probe *p) {
  const int k0 = p->yes_no ? 64 : 96, kmax = 8 * k0, enough = p->yes_no ? 1 : 16;
  double best = 0;
  for (int k = k0, seen = 0; k <= kmax && seen < enough; k *= 8) {
    seen = 0;
    for (int a = 0; a < k; a++)
      for (int b = 0; b < k; b++) {
        double qx = p->R * (2.0 * (a + 0.5) / k - 1), qy = p->R * (2.0 * (b + 0.5) / k - 1);
        rtf_ray in = {{0, p->h, -p->film}, {qx, qy - p->h, p->z + p->film}}, out;
        double l = sqrt(in.d[0] * in.d[0] + in.d[1] * in.d[1] + in.d[2] * in.d[2]);
        for (int j = 0; j < 3; j++) in.d[j] /= l;
        if (rtf_tracer_trace(p->tr, &in, &out, NULL) == RTF_RAY_PASS) {
          if (p->yes_no) return 1;
          best = fmax(best, hypot(qx, qy));
          seen++;
        }
      }
  }
  return p->yes_no ? 0 : best;
}

static double searched(const probe *p) {
  rtf_mapper m;
  rtf_tracer_mapper(p->tr, &m);
  rtf_mapblock bl;
  rtf_error e;
  if (rtf_mapblock_init(&bl, &m, &e)) die(&e);
  const rtf_beam_opts o = p->yes_no ? (rtf_beam_opts){64, 1, 1, 1, 1, NULL} : (rtf_beam_opts){96, 16, 1, 1, 0, NULL};
  const double film[3] = {0, p->h, -p->film};
  rtf_beam b;
  if (rtf_beam_search(&bl, film, p->z, p->R, &o, &b, &e)) die(&e);
  rtf_mapblock_free(&bl);
  return p->yes_no ? b.hits > 0 : b.rmax;
}

static void bench(const char *lens, const char *what, const probe *p, int reps) {
  double best[2] = {INFINITY, INFINITY}, v[2] = {0, 0};
  for (int r = 0; r < reps; r++)
    for (int w = 0; w < 2; w++) {
      double t0 = bench_now();
      v[w] = w ? searched(p) : reference(p);
      best[w] = fmin(best[w], bench_now() - t0);
    }
  printf("%-12s %-30s %10.2f %10.2f %7.2f %12.6g %12.6g\n", lens, what, 1e3 * best[0], 1e3 * best[1],
         best[0] / best[1], v[0], v[1]);
}

int main(int argc, char **argv) {
  int reps = 3, nl = 0;
  const char *lenses[16];
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--quick")) reps = 1;
    else if (nl < 16) lenses[nl++] = argv[i];
  }
  if (!nl) lenses[nl++] = "dgauss28deg", lenses[nl++] = "us7535658", lenses[nl++] = "petzval";
  printf("%-12s %-30s %10s %10s %7s %12s %12s\n", "lens", "probe", "ray ms", "batch ms", "ratio", "ray answer",
         "batch answer");
  for (int l = 0; l < nl; l++) {
    rtf_error e;
    rtf_lens *L;
    rtf_tracer *tr;
    double film;
    if (rtf_lens_load(lenses[l], &L, &e) || rtf_tracer_new(L, RTF_LENS_REF_WAVELENGTH_NM, NULL, &tr, &e) ||
        rtf_lens_focus(L, RTF_LENS_REF_WAVELENGTH_NM, 1000, &film, &e))
      die(&e);
    double sa = 0;
    for (size_t i = 0; i < L->nsurf; i++) sa = fmax(sa, L->surf[i].semi_aperture);
    /* film heights: the axis, half the widest aperture, and far beyond the
     * image (dark: the whole finer square is searched) */
    const double hs[3] = {0, 0.5 * sa, 4 * sa};
    for (int k = 0; k < 3; k++) {
      char what[64];
      probe p = {tr, film, hs[k], 0, 1.5 * sa + hs[k], 1};
      snprintf(what, sizeof what, "passes, h %.3g mm", hs[k]);
      bench(lenses[l], what, &p, reps);
    }
    for (int k = 0; k < 2; k++) {
      char what[64];
      const double z = -0.5 * fmin(film, 2.0); /* an input plane between film and lens */
      probe p = {tr, film, hs[k], z, 1.5 * sa + hs[k], 0};
      snprintf(what, sizeof what, "reach at z %.3g, h %.3g mm", z, hs[k]);
      bench(lenses[l], what, &p, reps);
    }
    rtf_tracer_free(tr);
    rtf_lens_free(L);
  }
  return 0;
}
