/* bench/asphere.c: what the Newton intersection costs. The exact trace per
 * ray of an aspheric lens against its spherical twin (the same prescription
 * with every conic and aspheric term set to zero: the same surface count,
 * radii, spacings and apertures), scalar and batched on one thread, run side
 * by side in one process; then the mean Newton steps per aspheric surface.
 * Rays start on the film at the paraxial focus for infinity, at heights up to
 * 80 % of the sensor-side semi-aperture, aimed at uniform points on the
 * paraxial exit pupil, so that most of them pass the whole lens. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "rtf.h"

static double now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

enum { N = 1 << 15, BLOCK = 256 };

typedef struct {
  double scalar_ns, batch_ns, pass;
} timing;

static timing run(const rtf_tracer *tr, const rtf_raybatch *bi, rtf_raybatch *bo, uint8_t *st,
                  int reps) {
  timing r = {0, 0, 0};
  size_t np = 0;
  double t0 = now();
  for (int rep = 0; rep < reps; rep++) {
    np = 0;
    for (size_t i = 0; i < bi->n; i++) {
      rtf_ray a = {{bi->ox[i], bi->oy[i], bi->oz[i]}, {bi->dx[i], bi->dy[i], bi->dz[i]}}, o;
      np += rtf_tracer_trace(tr, &a, &o, NULL) == RTF_RAY_PASS;
    }
  }
  r.scalar_ns = (now() - t0) / ((double)bi->n * reps) * 1e9;
  t0 = now();
  for (int rep = 0; rep < reps; rep++)
    for (size_t b = 0; b < bi->n / BLOCK; b++) {
      size_t o = b * BLOCK;
      rtf_raybatch i2 = {BLOCK, bi->ox + o, bi->oy + o, bi->oz + o, bi->dx + o, bi->dy + o, bi->dz + o};
      rtf_raybatch o2 = {BLOCK, bo->ox + o, bo->oy + o, bo->oz + o, bo->dx + o, bo->dy + o, bo->dz + o};
      rtf_tracer_trace_batch(tr, &i2, &o2, st + o, NULL);
    }
  r.batch_ns = (now() - t0) / ((double)bi->n * reps) * 1e9;
  r.pass = (double)np / bi->n;
  return r;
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
  /* Interleave the two lenses over three rounds, keeping each one's best,
   * so a burst of load on a shared machine does not favour either. */
  timing ba = {INFINITY, INFINITY, 0}, bs = {INFINITY, INFINITY, 0};
  for (int round = 0; round < 3; round++) {
    timing x = run(ta, &bi, &bo, st, reps), y = run(ts, &bi, &bo, st, reps);
    ba.scalar_ns = fmin(ba.scalar_ns, x.scalar_ns);
    ba.batch_ns = fmin(ba.batch_ns, x.batch_ns);
    ba.pass = x.pass;
    bs.scalar_ns = fmin(bs.scalar_ns, y.scalar_ns);
    bs.batch_ns = fmin(bs.batch_ns, y.batch_ns);
    bs.pass = y.pass;
  }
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
  printf("# raytransfer bench/asphere: exact trace, ns per ray, one thread (%d rays x %d reps, best of 3)\n",
         N, reps);
  printf("# %s: %zu surfaces, %zu aspheric; twin: the same with conics and terms zeroed\n",
         A->name, A->nsurf, nasph);
  printf("%-16s %6s %10s %10s\n", "lens", "pass%", "scalar_ns", "batch_ns");
  printf("%-16s %6.1f %10.1f %10.1f\n", "aspheric", 100 * ba.pass, ba.scalar_ns, ba.batch_ns);
  printf("%-16s %6.1f %10.1f %10.1f\n", "spherical twin", 100 * bs.pass, bs.scalar_ns, bs.batch_ns);
  printf("ratio aspheric/spherical: scalar %.2f, batch %.2f\n", ba.scalar_ns / bs.scalar_ns,
         ba.batch_ns / bs.batch_ns);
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
