/* bench/trace.c: exact-trace throughput for each shipped lens, one thread,
 * measured side by side in one process: the scalar trace ray by ray, the
 * batched trace as it was before the SIMD kernels (a copy kept here only as
 * the "before" reference), and today's batched trace on its portable and AVX2
 * kernels. Next to them, the machine's own limit for the same work: the
 * floating-point operations, square roots and divisions the AVX2 kernels spend
 * on these very rays, timed as bare FMA, sqrt and div streams in the same run.
 *
 * Two ray sets per lens. "bench": rays from the film at the paraxial focus
 * for infinity, heights up to 40 % of the sensor-side semi-aperture, aimed at
 * uniform points on that semi-aperture disc (a realistic mix of passing and
 * vignetted rays). "plan": the input rays of the paper's sampling plan, as
 * `rtf trace` generates them by default (51 heights x 8371 rays).
 *
 * Timing: each method runs chunk by chunk, interleaved with the others, and
 * keeps each chunk's best time over the repeats; on a shared machine that
 * discards preemptions that a whole-run time would carry. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "clock.h"
#include "rtf.h"

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#define HAVE_X86 1
#endif

enum { NBENCH = 1 << 16, CHUNK = 2048 };

/* ------------------------------------------------------------------------ */
/* The batched trace before the SIMD kernels, kept as the reference it was:
 * every surface over all rays, dead rays masked but still in the loop, three
 * square roots and three divisions per ray and surface. (With the vertex-cap
 * root, so that it computes what today's trace does.) */

typedef struct old_surf {
  double z, c, sa2, n_in, n_out;
  int file_index;
} old_surf;

typedef struct old_tracer {
  size_t n;
  old_surf *fwd;
  rtf_output out;
} old_tracer;

static int old_new(const rtf_lens *L, double wl, old_tracer *t) {
  t->n = L->nsurf;
  t->fwd = malloc(L->nsurf * sizeof *t->fwd);
  if (!t->fwd) return 1;
  t->out = (rtf_output){RTF_OUTPUT_PLANE, L->thickness, 0};
  for (size_t i = 0; i < L->nsurf; i++) {
    const rtf_surface *s = &L->surf[i];
    old_surf f = {s->z, -s->curvature, s->semi_aperture * s->semi_aperture,
                  rtf_lens_ior(L, i, wl), rtf_lens_ior_before(L, i, wl), (int)i};
    t->fwd[L->nsurf - 1 - i] = f;
  }
  return 0;
}

static inline double old_vertex_root(double c, double B, double Cq, double sq, double dz) {
  double s = dz < 0 ? -1.0 : 1.0;
  return s * B <= 0 ? Cq / (s * sq - B) : (-B - s * sq) / c;
}

static void old_trace_batch(const old_tracer *tr, const rtf_raybatch *in, rtf_raybatch *out,
                            uint8_t *status) {
  const size_t n = in->n;
  if (out != in) {
    memcpy(out->ox, in->ox, n * sizeof(double));
    memcpy(out->oy, in->oy, n * sizeof(double));
    memcpy(out->oz, in->oz, n * sizeof(double));
    memcpy(out->dx, in->dx, n * sizeof(double));
    memcpy(out->dy, in->dy, n * sizeof(double));
    memcpy(out->dz, in->dz, n * sizeof(double));
  }
  double *restrict ox = out->ox, *restrict oy = out->oy, *restrict oz = out->oz;
  double *restrict dx = out->dx, *restrict dy = out->dy, *restrict dz = out->dz;
  for (size_t i = 0; i < n; i++) status[i] = RTF_RAY_PASS;
  for (size_t k = 0; k < tr->n; k++) {
    size_t alive = 0;
    for (size_t i = 0; i < n; i++) alive += status[i] == RTF_RAY_PASS;
    if (!alive) break;
    const old_surf s = tr->fwd[k];
    const double eta = s.n_in / s.n_out, c = s.c;
    const int refract = s.n_in != s.n_out;
    for (size_t i = 0; i < n; i++) {
      if (status[i]) continue;
      double px = ox[i], py = oy[i], pz = oz[i] - s.z;
      double ddx = dx[i], ddy = dy[i], ddz = dz[i];
      double B = c * (px * ddx + py * ddy + pz * ddz) - ddz;
      double Cq = c * (px * px + py * py + pz * pz) - 2 * pz;
      double disc = B * B - c * Cq;
      double t = c == 0 ? -pz / ddz : old_vertex_root(c, B, Cq, sqrt(fabs(disc)), ddz);
      double x = px + t * ddx, y = py + t * ddy, z = pz + t * ddz;
      int st = (disc < 0 || !isfinite(t) || !(c * z < 1)) ? RTF_RAY_MISSED
               : (x * x + y * y > s.sa2) ? RTF_RAY_CLIPPED : RTF_RAY_PASS;
      double nx = c * x, ny = c * y, nz = c * z - 1;
      double inv = 1 / sqrt(nx * nx + ny * ny + nz * nz);
      nx *= inv;
      ny *= inv;
      nz *= inv;
      double ci = nx * ddx + ny * ddy + nz * ddz;
      double sg = ci < 0 ? -1.0 : 1.0;
      ci *= sg;
      double kk = 1 - eta * eta * (1 - ci * ci);
      if (st == RTF_RAY_PASS && refract && kk < 0) st = RTF_RAY_TIR;
      double a = (sqrt(fabs(kk)) - eta * ci) * sg;
      double ex = eta * ddx + a * nx, ey = eta * ddy + a * ny, ez = eta * ddz + a * nz;
      double dn = 1 / sqrt(ex * ex + ey * ey + ez * ez);
      ox[i] = x;
      oy[i] = y;
      oz[i] = z + s.z;
      if (refract && st == RTF_RAY_PASS) {
        dx[i] = ex * dn;
        dy[i] = ey * dn;
        dz[i] = ez * dn;
      }
      status[i] = (uint8_t)st;
    }
  }
  for (size_t i = 0; i < n; i++) {
    if (status[i]) continue;
    if (!(dz[i] > 0)) {
      status[i] = RTF_RAY_MISSED_OUTPUT;
      continue;
    }
    double t = (tr->out.z_mm - oz[i]) / dz[i];
    ox[i] += t * dx[i];
    oy[i] += t * dy[i];
    oz[i] = tr->out.z_mm;
  }
}

/* ------------------------------------------------------------------------ */
/* The machine's limit. Operation counts per ray of the AVX2 kernels
 * (lib/trace_avx2.c), counted from their source: arithmetic (add, sub, mul,
 * fma, max: the FMA and add pipes), square roots, divisions. Compares, blends
 * and sign masks are not counted, nor loads, stores and compaction: the floor
 * is what the arithmetic alone would cost. */
typedef struct opcount {
  double arith, sqrt, div;
} opcount;

static const opcount OPS_SPHERE = {42, 2, 1}, OPS_SPHERE_PASS = {23, 1, 1};
static const opcount OPS_FLAT = {13, 1, 1}, OPS_FLAT_PASS = {8, 0, 1};
static const opcount OPS_OUT_PLANE = {3, 0, 1};

/* ns per double lane of each operation kind, from bare streams. */
typedef struct machine {
  double fma, sqrt, div;
} machine;

#ifdef HAVE_X86
__attribute__((target("avx2,fma"))) static double time_fma(long iters) {
  /* Twelve independent chains: more than FMA latency (5) x 2 pipes. */
  __m256d a[12], m = _mm256_set1_pd(0.999999), c = _mm256_set1_pd(1e-6);
  for (int j = 0; j < 12; j++) a[j] = _mm256_set1_pd(1.0 + j);
  double t0 = bench_now();
  for (long i = 0; i < iters; i++)
    for (int j = 0; j < 12; j++) a[j] = _mm256_fmadd_pd(a[j], m, c);
  double t = bench_now() - t0;
  __m256d s = a[0];
  for (int j = 1; j < 12; j++) s = _mm256_add_pd(s, a[j]);
  volatile double sink = s[0];
  (void)sink;
  return t / ((double)iters * 12 * 4) * 1e9;
}

/* Square roots or divisions of values streamed from L1, summed: the adds are
 * free next to them. */
__attribute__((target("avx2,fma"))) static double time_sqrtdiv(long iters, int div,
                                                               const double *x, const double *y) {
  __m256d s[4] = {_mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd(), _mm256_setzero_pd()};
  double t0 = bench_now();
  for (long i = 0; i < iters; i++)
    for (int j = 0; j < 256; j += 16)
      for (int q = 0; q < 4; q++) {
        __m256d v = _mm256_loadu_pd(x + j + 4 * q);
        __m256d r = div ? _mm256_div_pd(v, _mm256_loadu_pd(y + j + 4 * q)) : _mm256_sqrt_pd(v);
        s[q] = _mm256_add_pd(s[q], r);
      }
  double t = bench_now() - t0;
  volatile double sink = s[0][0] + s[1][1] + s[2][2] + s[3][3];
  (void)sink;
  return t / ((double)iters * 256) * 1e9;
}
#endif

/* One short run of each stream, keeping the best rates seen in *m. */
static void machine_sample(machine *m) {
#ifdef HAVE_X86
  if (rtf_trace_isa_best() != RTF_TRACE_ISA_AVX2) return;
  static double x[256], y[256];
  for (int i = 0; i < 256; i++) {
    x[i] = 1.5 + 0.37 * i;
    y[i] = 2.25 + 0.11 * i;
  }
  m->fma = fmin(m->fma, time_fma(4000));
  m->sqrt = fmin(m->sqrt, time_sqrtdiv(80, 0, x, y));
  m->div = fmin(m->div, time_sqrtdiv(80, 1, x, y));
#else
  (void)m;
#endif
}

/* Operations the AVX2 kernels spend on one traced set: every ray pays the
 * kernels of the surfaces it reaches, up to the one it stops at. */
static opcount count_ops(const rtf_lens *L, double wl, size_t n, const int16_t *sf) {
  opcount tot = {0, 0, 0};
  for (size_t i = 0; i < n; i++) {
    /* Trace order is file order reversed; a ray that stops at file index f
     * has met the surfaces nsurf-1 .. f. */
    size_t last = sf[i] >= 0 ? (size_t)sf[i] : 0;
    for (size_t f = L->nsurf; f-- > last;) {
      int refract = rtf_lens_ior(L, f, wl) != rtf_lens_ior_before(L, f, wl);
      const opcount *o = L->surf[f].curvature == 0 ? (refract ? &OPS_FLAT : &OPS_FLAT_PASS)
                                                   : (refract ? &OPS_SPHERE : &OPS_SPHERE_PASS);
      tot.arith += o->arith;
      tot.sqrt += o->sqrt;
      tot.div += o->div;
    }
    if (sf[i] < 0) {
      tot.arith += OPS_OUT_PLANE.arith;
      tot.div += OPS_OUT_PLANE.div;
    }
  }
  return tot;
}

/* ------------------------------------------------------------------------ */

enum { M_SCALAR, M_OLD, M_PORTABLE, M_AVX2, NMETHOD };
static const char *method_name[NMETHOD] = {"scalar", "before", "portable", "avx2"};

typedef struct rayset {
  size_t n;
  rtf_raybatch in, out;
  uint8_t *st;
  int16_t *sf;
} rayset;

static int rayset_alloc(rayset *r, size_t n) {
  double *buf = malloc(12 * n * sizeof *buf);
  r->st = malloc(n);
  r->sf = malloc(n * sizeof *r->sf);
  if (!buf || !r->st || !r->sf) return 1;
  r->n = n;
  double *a[12];
  for (int k = 0; k < 12; k++) a[k] = buf + (size_t)k * n;
  r->in = (rtf_raybatch){n, a[0], a[1], a[2], a[3], a[4], a[5]};
  r->out = (rtf_raybatch){n, a[6], a[7], a[8], a[9], a[10], a[11]};
  return 0;
}

static void rayset_free(rayset *r) {
  free(r->in.ox);
  free(r->st);
  free(r->sf);
}

static rtf_raybatch sub(const rtf_raybatch *b, size_t at, size_t n) {
  return (rtf_raybatch){n, b->ox + at, b->oy + at, b->oz + at, b->dx + at, b->dy + at, b->dz + at};
}

static void run(int method, const rtf_tracer *tr, const old_tracer *ot, rayset *r, size_t at,
                size_t n) {
  rtf_raybatch in = sub(&r->in, at, n), out = sub(&r->out, at, n);
  switch (method) {
  case M_SCALAR:
    for (size_t i = at; i < at + n; i++) {
      rtf_ray a = {{r->in.ox[i], r->in.oy[i], r->in.oz[i]}, {r->in.dx[i], r->in.dy[i], r->in.dz[i]}}, o;
      r->st[i] = (uint8_t)rtf_tracer_trace(tr, &a, &o, NULL);
      r->out.ox[i] = o.o[0];
    }
    break;
  case M_OLD: old_trace_batch(ot, &in, &out, r->st + at); break;
  case M_PORTABLE:
    rtf_tracer_trace_batch_isa(tr, RTF_TRACE_ISA_PORTABLE, &in, &out, r->st + at, r->sf + at, NULL);
    break;
  default:
    rtf_tracer_trace_batch_isa(tr, RTF_TRACE_ISA_AVX2, &in, &out, r->st + at, r->sf + at, NULL);
    break;
  }
}

/* ns per ray of each method: chunk by chunk, interleaved, best per chunk. */
static void time_methods(const rtf_tracer *tr, const old_tracer *ot, rayset *r, int reps,
                         int have_avx2, double ns[NMETHOD], machine *mc) {
  size_t nch = (r->n + CHUNK - 1) / CHUNK;
  double *best = malloc(nch * NMETHOD * sizeof *best);
  if (!best) exit(1);
  for (size_t i = 0; i < nch * NMETHOD; i++) best[i] = INFINITY;
  *mc = (machine){INFINITY, INFINITY, INFINITY};
  for (int rep = 0; rep < reps; rep++)
    for (size_t c = 0; c < nch; c++) {
      size_t at = c * CHUNK, n = r->n - at < CHUNK ? r->n - at : CHUNK;
      if (c % 2 == 0) machine_sample(mc); /* the limit, measured between the methods */
      for (int m = 0; m < NMETHOD; m++) {
        if (m == M_AVX2 && !have_avx2) continue;
        if (m == M_SCALAR && rep % 4) continue; /* the slowest: fewer repeats */
        double t0 = bench_now();
        run(m, tr, ot, r, at, n);
        double t = bench_now() - t0;
        if (t < best[c * NMETHOD + m]) best[c * NMETHOD + m] = t;
      }
    }
  for (int m = 0; m < NMETHOD; m++) {
    double s = 0;
    for (size_t c = 0; c < nch; c++) s += best[c * NMETHOD + m];
    ns[m] = s / (double)r->n * 1e9;
  }
  if (!have_avx2) ns[M_AVX2] = NAN;
  free(best);
}

static void bench_rays(const rtf_lens *L, const rtf_paraxial *p, size_t li, rayset *r) {
  double sa = L->surf[L->nsurf - 1].semi_aperture, film = fabs(p->bfl_mm);
  rtf_rng g;
  rtf_rng_seed(&g, 1, li);
  for (size_t i = 0; i < r->n; i++) {
    double h = 0.4 * sa * rtf_rng_uniform(&g);
    double rr = sa * sqrt(rtf_rng_uniform(&g)), a = 2 * M_PI * rtf_rng_uniform(&g);
    double d[3] = {rr * cos(a), rr * sin(a) - h, film};
    double nn = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    r->in.ox[i] = 0;
    r->in.oy[i] = h;
    r->in.oz[i] = -film;
    r->in.dx[i] = d[0] / nn;
    r->in.dy[i] = d[1] / nn;
    r->in.dz[i] = d[2] / nn;
  }
}

int main(int argc, char **argv) {
  const char *lenses[] = {"dgauss28deg", "inversetelephoto", "petzval",
                          "cooke40deg",  "tessar",           "wideangle200deg"};
  int reps = argc > 1 ? atoi(argv[1]) : 12;
  if (reps < 1) reps = 1;
  const double wl = 550;
  int have_avx2 = rtf_trace_isa_best() == RTF_TRACE_ISA_AVX2;
  printf("# raytransfer bench/trace: exact sequential trace, one thread, ns per ray "
         "(best per %d-ray chunk over %d repeats; plan sets a quarter of that)\n", CHUNK, reps);
  printf("# before = the batch loop as it was before the SIMD kernels; portable, avx2 = today's "
         "batched trace on each instruction set (%s chosen here)\n",
         rtf_trace_isa_name(rtf_trace_isa_best()));
  printf("# limit: the arithmetic (add/mul/fma), sqrt and div the AVX2 kernels spend on these "
         "rays, at this machine's rates for bare AVX2 streams measured between the timed chunks; "
         "fma_fl and sd_fl apart, x_limit = avx2 / max(fma_fl, sd_fl)\n");
  printf("%-17s %-5s %6s %8s %8s %8s %8s %9s %9s %7s %7s %7s %8s %8s %7s\n", "lens", "set", "pass%",
         method_name[0], method_name[1], method_name[2], method_name[3], "old/avx2",
         "scal/avx2", "ns/fma", "ns/sqrt", "ns/div", "fma_fl", "sd_fl", "x_limit");
  int status = 0;
  for (size_t li = 0; li < sizeof lenses / sizeof *lenses; li++) {
    rtf_lens *L;
    rtf_tracer *tr;
    rtf_error e;
    rtf_paraxial p;
    old_tracer ot;
    if (rtf_lens_load(lenses[li], &L, &e) || rtf_lens_paraxial(L, wl, &p, &e) ||
        rtf_tracer_new(L, wl, NULL, &tr, &e)) {
      fprintf(stderr, "bench/trace: %s\n", e.msg);
      return 1;
    }
    if (old_new(L, wl, &ot)) return 1;
    for (int set = 0; set < 2; set++) {
      rayset r;
      rtf_raydata *rd = NULL;
      if (set == 0) {
        if (rayset_alloc(&r, NBENCH)) return 1;
        bench_rays(L, &p, li, &r);
      } else {
        rtf_raydata_plan plan;
        rtf_raydata_plan_default(&plan);
        if (rtf_raydata_generate(tr, &plan, &rd, &e)) {
          fprintf(stderr, "bench/trace: %s: %s\n", lenses[li], e.msg);
          return 1;
        }
        if (rayset_alloc(&r, rd->n)) return 1;
        memcpy(r.in.ox, rd->in.ox, rd->n * sizeof(double));
        memcpy(r.in.oy, rd->in.oy, rd->n * sizeof(double));
        memcpy(r.in.oz, rd->in.oz, rd->n * sizeof(double));
        memcpy(r.in.dx, rd->in.dx, rd->n * sizeof(double));
        memcpy(r.in.dy, rd->in.dy, rd->n * sizeof(double));
        memcpy(r.in.dz, rd->in.dz, rd->n * sizeof(double));
        rtf_raydata_free(rd);
      }
      double ns[NMETHOD];
      machine mc;
      time_methods(tr, &ot, &r, set ? (reps + 3) / 4 : reps, have_avx2, ns, &mc);
      /* Counts from a final run of today's trace (statuses, failing surfaces). */
      rtf_tracer_trace_batch(tr, &r.in, &r.out, r.st, r.sf);
      size_t pass = 0;
      for (size_t i = 0; i < r.n; i++) pass += r.st[i] == RTF_RAY_PASS;
      /* The "before" loop must agree on every status (same root, same tests). */
      uint8_t *st_old = malloc(r.n);
      if (!st_old) return 1;
      rtf_raybatch o2 = r.out;
      old_trace_batch(&ot, &r.in, &o2, st_old);
      size_t differ = 0;
      for (size_t i = 0; i < r.n; i++) differ += st_old[i] != r.st[i];
      free(st_old);
      if (differ) {
        fprintf(stderr, "bench/trace: %s: %zu statuses differ between before and now\n",
                lenses[li], differ);
        status = 1;
      }
      opcount oc = count_ops(L, wl, r.n, r.sf);
      double fma_fl = oc.arith / (double)r.n * mc.fma;
      double sd_fl = (oc.sqrt * mc.sqrt + oc.div * mc.div) / (double)r.n;
      double lim = fmax(fma_fl, sd_fl);
      printf("%-17s %-5s %6.1f %8.1f %8.1f %8.1f %8.1f %9.2f %9.2f %7.3f %7.3f %7.3f %8.1f %8.1f "
             "%7.2f\n",
             lenses[li], set ? "plan" : "bench", 100.0 * (double)pass / (double)r.n, ns[M_SCALAR],
             ns[M_OLD], ns[M_PORTABLE], ns[M_AVX2], ns[M_OLD] / ns[M_AVX2],
             ns[M_SCALAR] / ns[M_AVX2], mc.fma, mc.sqrt, mc.div, fma_fl, sd_fl, ns[M_AVX2] / lim);
      fflush(stdout);
      rayset_free(&r);
    }
    free(ot.fwd);
    rtf_tracer_free(tr);
    rtf_lens_free(L);
  }
  return status;
}
