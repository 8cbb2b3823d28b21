/* bench/measures.c: what mapping rays in blocks buys the measuring commands
 * (rtf eval, rtf esf, rtf relillum), side by side in one process on one
 * thread: each library function they call, run on the same rays ray by ray
 * (a copy of the mapper without its batched form; rtf_eval_options.ray_by_ray)
 * and in blocks of RTF_MAPPER_BATCH (the mapper's batched form), alternating
 * and keeping each one's best of REPS runs. Through the exact lens and
 * through a model of it: a dense fit (degree 7, minimal ellipses) made here
 * from a small data set, or the model file given. Prints ms per call, the
 * ratio, and the largest difference between the two paths' results (they
 * map the same rays in the same order; the batched trace and apply differ
 * from the one-ray ones by rounding only).
 *
 * usage: bench/measures [--quick] [--lens NAME] [--model MODEL.json] */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#include "clock.h"
#include "rtf.h"

static void die(const rtf_error *e) {
  fprintf(stderr, "bench/measures: %s\n", e->msg);
  exit(1);
}

/* One measure run both ways: run(ctx, batched, out) fills out[0..n). */
typedef int (*measure_fn)(const void *ctx, int batched, double *out, rtf_error *err);

static void bench(const char *name, measure_fn f, const void *ctx, size_t n, int reps) {
  double *a = calloc(n, sizeof *a), *b = calloc(n, sizeof *b);
  double best[2] = {INFINITY, INFINITY};
  rtf_error e;
  for (int r = 0; r < reps; r++)
    for (int w = 0; w < 2; w++) {
      double t0 = bench_now();
      if (f(ctx, w, w ? b : a, &e)) die(&e);
      best[w] = fmin(best[w], bench_now() - t0);
    }
  double dev = 0;
  for (size_t i = 0; i < n; i++) dev = fmax(dev, fabs(a[i] - b[i]));
  printf("%-34s %12.1f %12.1f %8.2f %12.3g\n", name, 1e3 * best[0], 1e3 * best[1], best[0] / best[1], dev);
  free(a);
  free(b);
}

typedef struct setup {
  const rtf_lens *L;
  const rtf_model *model;
  rtf_mapper batched, one; /* the same mapper, with and without its batched form */
  double film, object_z;
  size_t npos, rays_per_pixel, ri_heights, ri_grid, eval_rays;
  double half_width;
} setup;

static void mapper_pair(setup *s) {
  s->one = s->batched;
  s->one.batch = (rtf_mapper_batch){0};
}

static int run_esf(const void *ctx, int batched, double *out, rtf_error *err) {
  const setup *s = ctx;
  rtf_esf_opts o;
  rtf_esf_opts_default(&o);
  o.film_distance_mm = s->film;
  o.object_z_mm = s->object_z;
  o.rays_per_pixel = s->rays_per_pixel;
  double pos[256];
  for (size_t i = 0; i < s->npos; i++) pos[i] = s->half_width * (2.0 * (double)i / (double)(s->npos - 1) - 1);
  return rtf_esf_compute(batched ? &s->batched : &s->one, &o, pos, s->npos, out, err);
}

static int run_esf_disc(const void *ctx, int batched, double *out, rtf_error *err) {
  const setup *s = ctx;
  rtf_esf_opts o;
  rtf_esf_opts_default(&o);
  o.film_distance_mm = s->film;
  o.object_z_mm = s->object_z;
  o.rays_per_pixel = s->rays_per_pixel;
  double pos[256];
  for (size_t i = 0; i < s->npos; i++) pos[i] = s->half_width * (2.0 * (double)i / (double)(s->npos - 1) - 1);
  /* the lens's sensor-side aperture disc, for the model too (as rtf sweep) */
  return rtf_metrics_esf(batched ? &s->batched : &s->one, &o, 0, 1.1 * s->L->surf[s->L->nsurf - 1].semi_aperture,
                         pos, s->npos, out, err);
}

static int run_ri(const void *ctx, int batched, double *out, rtf_error *err) {
  const setup *s = ctx;
  double h[256];
  double hmax = 0.8 * s->L->surf[s->L->nsurf - 1].semi_aperture * 3;
  for (size_t i = 0; i < s->ri_heights; i++) h[i] = hmax * (double)i / (double)(s->ri_heights - 1);
  rtf_relillum_options ro;
  rtf_relillum_options_default(&ro);
  ro.grid = s->ri_grid;
  ro.normalise = 0;
  int st = rtf_relillum_mapper(batched ? &s->batched : &s->one, s->film, s->ri_heights, h, &ro, out, err);
  return st == RTF_ERANGE ? RTF_OK : st;
}

static int run_eval(const void *ctx, int batched, double *out, rtf_error *err) {
  const setup *s = ctx;
  rtf_eval_options o;
  rtf_eval_options_default(&o);
  o.rays = s->eval_rays;
  o.ray_by_ray = !batched;
  rtf_eval_result r;
  int st = rtf_eval_lens(s->model, s->L, &o, &r, err);
  out[0] = r.position_um.rms, out[1] = r.direction_mrad.rms, out[2] = r.float32_position_um.rms;
  out[3] = (double)(r.tp + 2 * r.fp + 3 * r.fn);
  return st;
}

int main(int argc, char **argv) {
  const char *lensname = "dgauss28deg", *modelpath = NULL;
  int quick = 0;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--quick")) quick = 1;
    else if (!strcmp(argv[i], "--lens") && i + 1 < argc) lensname = argv[++i];
    else if (!strcmp(argv[i], "--model") && i + 1 < argc) modelpath = argv[++i];
    else {
      fprintf(stderr, "usage: bench/measures [--quick] [--lens NAME] [--model MODEL.json]\n");
      return 2;
    }
  }
#ifdef _OPENMP
  omp_set_num_threads(1);
#endif
  rtf_error e;
  rtf_lens *L;
  rtf_tracer *tr;
  if (rtf_lens_load(lensname, &L, &e) || rtf_tracer_new(L, RTF_LENS_REF_WAVELENGTH_NM, NULL, &tr, &e)) die(&e);
  rtf_model *model;
  if (modelpath) {
    if (rtf_model_load(modelpath, &model, &e)) die(&e);
  } else {
    rtf_raydata_plan p;
    rtf_raydata_plan_default(&p);
    p.heights = 15;
    p.rings = 12;
    rtf_raydata *rd;
    if (rtf_raydata_generate(tr, &p, &rd, &e)) die(&e);
    rtf_build_options o;
    rtf_build_options_default(&o);
    o.degree = 7;
    o.raypass = rtf_raypass_method_find("minimalellipse");
    const rtf_raydata *sets[1] = {rd};
    rtf_build_report rep;
    if (rtf_build_model(sets, 1, &o, &model, &rep, &e)) die(&e);
    rtf_raydata_free(rd);
  }
  setup sx = {.L = L, .model = model};
  sx.npos = quick ? 11 : 41;
  sx.rays_per_pixel = quick ? 2000 : 10000;
  sx.ri_heights = quick ? 11 : 41;
  sx.ri_grid = quick ? 128 : 256;
  sx.eval_rays = 20000;
  sx.half_width = 0.05;
  if (rtf_lens_focus(L, RTF_LENS_REF_WAVELENGTH_NM, 1000, &sx.film, &e)) die(&e);
  sx.object_z = L->thickness + 1000;
  rtf_tracer_mapper(tr, &sx.batched);
  mapper_pair(&sx);
  setup sm = sx;
  rtf_model_mapper_ctx mc = {model, 0};
  rtf_model_mapper(&mc, &sm.batched);
  mapper_pair(&sm);
  const int reps = quick ? 3 : 5;
  printf("# raytransfer bench/measures: %s, %s; one thread, best of %d alternating runs\n", lensname,
         modelpath ? modelpath : "dense degree 7 fitted here (15 heights x 12 rings)", reps);
  printf("# esf: rtf_esf_compute, %zu positions x %zu rays per pixel, object at 1 m (rtf esf);\n"
         "# esf crn: rtf_metrics_esf, the same ray counts (rtf sweep); ri: rtf_relillum_mapper,\n"
         "# %zu heights on a %zu grid (rtf relillum); eval: rtf_eval_lens, %zu rays (rtf eval --lens)\n",
         sx.npos, sx.rays_per_pixel, sx.ri_heights, sx.ri_grid, sx.eval_rays);
  printf("%-34s %12s %12s %8s %12s\n", "measure", "ray_by_ray_ms", "blocks_ms", "ratio", "max_diff");
  bench("esf, exact lens", run_esf, &sx, sx.npos, reps);
  bench("esf, model", run_esf, &sm, sm.npos, reps);
  bench("esf crn, exact lens", run_esf_disc, &sx, sx.npos, reps);
  bench("esf crn, model", run_esf_disc, &sm, sm.npos, reps);
  bench("ri, exact lens", run_ri, &sx, sx.ri_heights, reps);
  bench("ri, model", run_ri, &sm, sm.ri_heights, reps);
  bench("eval, model against exact lens", run_eval, &sx, 4, reps);
  rtf_model_free(model);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  return 0;
}
