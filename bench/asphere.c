/* bench/asphere.c: what the Newton intersection costs. The exact trace per
 * ray of an aspheric lens against its spherical twin (the same prescription
 * with every conic and aspheric term set to zero: the same surface count,
 * radii, spacings and apertures): the scalar trace ray by ray and the batched
 * trace on its portable and AVX2 kernels, one thread, run side by side in one
 * process, chunk by chunk (1024 rays) in turn, each chunk's best time over the
 * repeats kept (on a shared machine that discards the preemptions a whole-run
 * time would carry); then the mean Newton steps per aspheric surface.
 * Rays start on the film at the paraxial focus for infinity, at heights up to
 * 80 % of the sensor-side semi-aperture, aimed at uniform points on the
 * paraxial exit pupil, so that most of them pass the whole lens. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "clock.h"
#include "rtf.h"

enum { N = 1 << 15, BLOCK = 256, CHUNK = 1024, NCHUNK = N / CHUNK, NMETH = 3 };

/* Methods: 0 scalar, 1 batch portable, 2 batch AVX2 (skipped without it). */
static const char *meth_name[NMETH] = {"scalar", "portable", "avx2"};

typedef struct {
  double ns[NMETH], pass;
} timing;

static void chunk_run(const rtf_tracer *tr, int meth, const rtf_raybatch *bi, rtf_raybatch *bo,
                      uint8_t *st, size_t c0, size_t c1) {
  if (meth == 0) {
    for (size_t i = c0; i < c1; i++) {
      rtf_ray a = {{bi->ox[i], bi->oy[i], bi->oz[i]}, {bi->dx[i], bi->dy[i], bi->dz[i]}}, o;
      st[i] = (uint8_t)rtf_tracer_trace(tr, &a, &o, NULL);
    }
    return;
  }
  rtf_trace_isa isa = meth == 1 ? RTF_TRACE_ISA_PORTABLE : RTF_TRACE_ISA_AVX2;
  for (size_t o = c0; o + BLOCK <= c1; o += BLOCK) {
    rtf_raybatch i2 = {BLOCK, bi->ox + o, bi->oy + o, bi->oz + o, bi->dx + o, bi->dy + o, bi->dz + o};
    rtf_raybatch o2 = {BLOCK, bo->ox + o, bo->oy + o, bo->oz + o, bo->dx + o, bo->dy + o, bo->dz + o};
    rtf_tracer_trace_batch_isa(tr, isa, &i2, &o2, st + o, NULL, NULL);
  }
}

/* Both tracers, every method, over the same rays, chunk by chunk in turn. */
static void run2(const rtf_tracer *tr[2], const rtf_raybatch *bi, rtf_raybatch *bo, uint8_t *st,
                 int reps, int nmeth, timing t[2]) {
  static double best[2][NMETH][NCHUNK];
  for (int k = 0; k < 2; k++)
    for (int q = 0; q < NMETH; q++)
      for (int c = 0; c < NCHUNK; c++) best[k][q][c] = INFINITY;
  for (int rep = 0; rep < reps; rep++)
    for (int c = 0; c < NCHUNK; c++)
      for (int k = 0; k < 2; k++)
        for (int q = 0; q < nmeth; q++) {
          size_t c0 = (size_t)c * CHUNK;
          double t0 = bench_now();
          chunk_run(tr[k], q, bi, bo, st, c0, c0 + CHUNK);
          double dt = bench_now() - t0;
          if (dt < best[k][q][c]) best[k][q][c] = dt;
        }
  for (int k = 0; k < 2; k++) {
    size_t np = 0;
    chunk_run(tr[k], 0, bi, bo, st, 0, N);
    for (size_t i = 0; i < N; i++) np += st[i] == RTF_RAY_PASS;
    t[k].pass = (double)np / N;
    for (int q = 0; q < NMETH; q++) {
      double sum = 0;
      for (int c = 0; c < NCHUNK; c++) sum += best[k][q][c];
      t[k].ns[q] = q < nmeth ? sum / N * 1e9 : NAN;
    }
  }
}

int main(int argc, char **argv) {
  const char *name = argc > 1 ? argv[1] : "phone-asph-test";
  int reps = argc > 2 ? atoi(argv[2]) : 20;
  if (reps < 1) reps = 1;
  rtf_lens *A, *S;
  rtf_tracer *ta, *ts;
  rtf_error e;
  rtf_paraxial p;
  if (rtf_lens_load(name, &A, &e) || rtf_lens_paraxial(A, 550, &p, &e)) {
    fprintf(stderr, "bench/asphere: %s\n", e.msg);
    return 1;
  }
  rtf_surface *sf = malloc(A->nsurf * sizeof *sf);
  if (!sf) return 1;
  memcpy(sf, A->surf, A->nsurf * sizeof *sf);
  size_t nasph = 0;
  for (size_t i = 0; i < A->nsurf; i++) {
    nasph += (size_t)rtf_surface_is_aspheric(&sf[i]);
    sf[i].conic = 0;
    memset(sf[i].asph, 0, sizeof sf[i].asph);
  }
  if (rtf_lens_new(sf, A->nsurf, "spherical twin", &S, &e) ||
      rtf_tracer_new(A, 550, NULL, &ta, &e) || rtf_tracer_new(S, 550, NULL, &ts, &e)) {
    fprintf(stderr, "bench/asphere: %s\n", e.msg);
    return 1;
  }
  free(sf);
  double *buf = malloc(12 * (size_t)N * sizeof *buf);
  uint8_t *st = malloc(N);
  if (!buf || !st) return 1;
  double *c[12];
  for (int k = 0; k < 12; k++) c[k] = buf + (size_t)k * N;
  double sa = A->surf[A->nsurf - 1].semi_aperture, film = fabs(p.bfl_mm);
  double xz = p.exit_pupil_z_mm, xr = 0.5 * p.exit_pupil_diameter_mm;
  rtf_rng g;
  rtf_rng_seed(&g, 1, 0);
  for (int i = 0; i < N; i++) {
    double h = 0.8 * sa * rtf_rng_uniform(&g);
    double r = xr * sqrt(rtf_rng_uniform(&g)), a = 2 * M_PI * rtf_rng_uniform(&g);
    double d[3] = {r * cos(a), r * sin(a) - h, film + xz};
    double n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    c[0][i] = 0;
    c[1][i] = h;
    c[2][i] = -film;
    c[3][i] = d[0] / n;
    c[4][i] = d[1] / n;
    c[5][i] = d[2] / n;
  }
  rtf_raybatch bi = {N, c[0], c[1], c[2], c[3], c[4], c[5]};
  rtf_raybatch bo = {N, c[6], c[7], c[8], c[9], c[10], c[11]};
  const rtf_tracer *trs[2] = {ta, ts};
  timing tm[2];
  int nmeth = rtf_trace_isa_best() == RTF_TRACE_ISA_AVX2 ? 3 : 2;
  run2(trs, &bi, &bo, st, reps, nmeth, tm);
  timing ba = tm[0], bs = tm[1];
  /* Newton steps per aspheric surface met, along the passing rays' paths. */
  double steps = 0;
  size_t met = 0;
  for (int i = 0; i < N; i++) {
    double pp[3] = {c[0][i], c[1][i], c[2][i]}, d[3] = {c[3][i], c[4][i], c[5][i]};
    for (size_t k = A->nsurf; k-- > 0;) {
      const rtf_surface *s = &A->surf[k];
      rtf_asphere as;
      rtf_surface_asphere(s, &as);
      as.c = -as.c;
      for (int j = 0; j < RTF_ASPHERE_MAX_TERMS; j++) as.a[j] = -as.a[j];
      double nb = rtf_lens_ior_before(A, k, 550), na = rtf_lens_ior(A, k, 550);
      if (rtf_surface_is_aspheric(s)) {
        double q[3] = {pp[0], pp[1], pp[2] - s->z}, t;
        int it;
        if (rtf_asphere_intersect(&as, q, d, &t, &it) == RTF_ASPHERE_HIT) {
          steps += it;
          met++;
        }
      }
      if (rtf_surface_is_aspheric(s)) {
        if (rtf_asphere_step(&as, s->z, s->semi_aperture * s->semi_aperture, na, nb, pp, d)) break;
      } else {
        rtf_asphere sp;
        rtf_asphere_init(&sp, -s->curvature, 0, NULL, 0);
        if (rtf_asphere_step(&sp, s->z, s->semi_aperture * s->semi_aperture, na, nb, pp, d)) break;
      }
    }
  }
  printf("# raytransfer bench/asphere: exact trace, ns per ray, one thread (%d rays, best of %d "
         "per chunk of %d)\n", N, reps, CHUNK);
  printf("# %s: %zu surfaces, %zu aspheric; twin: the same with conics and terms zeroed\n",
         A->name, A->nsurf, nasph);
  printf("%-16s %6s", "lens", "pass%");
  for (int q = 0; q < nmeth; q++) printf(" %10s", meth_name[q]);
  printf("\n");
  for (int k = 0; k < 2; k++) {
    printf("%-16s %6.1f", k ? "spherical twin" : "aspheric", 100 * tm[k].pass);
    for (int q = 0; q < nmeth; q++) printf(" %10.1f", tm[k].ns[q]);
    printf("\n");
  }
  printf("ratio aspheric/spherical:");
  for (int q = 0; q < nmeth; q++) printf(" %s %.2f%s", meth_name[q], ba.ns[q] / bs.ns[q], q + 1 < nmeth ? "," : "\n");
  printf("aspheric, scalar/batch:");
  for (int q = 1; q < nmeth; q++) printf(" %s %.2f%s", meth_name[q], ba.ns[0] / ba.ns[q], q + 1 < nmeth ? "," : "\n");
  /* Agreement with the scalar trace on these rays: statuses, and the largest
   * distance of a passing ray (mm) and of its direction cosines. */
  for (int q = 1; q < nmeth; q++) {
    rtf_trace_isa isa = q == 1 ? RTF_TRACE_ISA_PORTABLE : RTF_TRACE_ISA_AVX2;
    rtf_tracer_trace_batch_isa(ta, isa, &bi, &bo, st, NULL, NULL);
    double dp = 0, dd = 0;
    size_t bad = 0;
    for (size_t i = 0; i < N; i++) {
      rtf_ray a = {{bi.ox[i], bi.oy[i], bi.oz[i]}, {bi.dx[i], bi.dy[i], bi.dz[i]}}, o;
      int s0 = rtf_tracer_trace(ta, &a, &o, NULL);
      if (s0 != st[i]) {
        bad++;
        continue;
      }
      if (s0 != RTF_RAY_PASS) continue;
      double bp[3] = {bo.ox[i], bo.oy[i], bo.oz[i]}, bd[3] = {bo.dx[i], bo.dy[i], bo.dz[i]};
      for (int j = 0; j < 3; j++) {
        dp = fmax(dp, fabs(bp[j] - o.o[j]));
        dd = fmax(dd, fabs(bd[j] - o.d[j]));
      }
    }
    printf("aspheric, %s batch against scalar: %zu statuses differ, max %.2g mm, %.2g in direction\n",
           meth_name[q], bad, dp, dd);
  }
  printf("mean Newton steps per aspheric surface met: %.2f (%zu intersections)\n",
         met ? steps / met : 0, met);
  rtf_tracer_free(ta);
  rtf_tracer_free(ts);
  rtf_lens_free(A);
  rtf_lens_free(S);
  free(buf);
  free(st);
  return 0;
}
