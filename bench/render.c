/* bench/render.c: camera cost on the demo scene, side by side in one process:
 * for each camera, camera rays per second (ray generation alone, including
 * the lens mapping, a tile of 256 rays at a time through rtf_camera_rays as
 * rtf_render sends them) and a whole preview render, with one thread and
 * with all. Cameras: a pinhole with the lens's field of view, the exact lens
 * (its batched trace), and one RTF camera per model given (default: the
 * paper's Double Gauss RTF, and a dense degree-8 and a sparse OLS 40-term
 * model fitted here to a small data set of the lens), each through its
 * batched apply (rtf_model_mapper_batch); the models once more ray by ray
 * (the rtf_mapper alone) to show what batching buys. Any other lens model
 * is one more row: build an rtf_mapper (and an rtf_mapper_batch), pass it to
 * rtf_camera_new_lens.
 *
 * usage: bench/render [SCENE.pbrt [SPP [MODEL.json...]]] */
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

/* Camera rays for every pixel of the film, `spp` each, in batches of
 * RTF_MAPPER_BATCH as rtf_render sends them; returns Mrays/s and the
 * fraction that passed. */
static double ray_rate(const rtf_camera *c, const rtf_scene *s, size_t spp, int threads,
                       double *pass) {
  const size_t w = s->film.xres, h = s->film.yres, n = w * h * spp, B = RTF_MAPPER_BATCH;
  const size_t nchunks = (n + B - 1) / B;
  size_t ok = 0;
  double t0 = bench_now();
#ifdef _OPENMP
#pragma omp parallel num_threads(threads) reduction(+ : ok)
#endif
  {
    double *ws = malloc((rtf_camera_workspace(c) + 1) * sizeof(double));
    double *ras = malloc(2 * B * sizeof(double)), *u = malloc(2 * B * sizeof(double));
    double *o = malloc(3 * B * sizeof(double)), *d = malloc(3 * B * sizeof(double));
    double *wt = malloc(B * sizeof(double));
#ifdef _OPENMP
#pragma omp for schedule(static)
#endif
    for (size_t ch = 0; ch < nchunks; ch++) {
      rtf_rng g;
      rtf_rng_seed(&g, 1, ch);
      size_t i0 = ch * B, m = n - i0 < B ? n - i0 : B;
      for (size_t q = 0; q < m; q++) {
        size_t pix = (i0 + q) / spp;
        ras[2 * q] = (double)(pix % w) + rtf_rng_uniform(&g);
        ras[2 * q + 1] = (double)(pix / w) + rtf_rng_uniform(&g);
        u[2 * q] = rtf_rng_uniform(&g), u[2 * q + 1] = rtf_rng_uniform(&g);
      }
      rtf_camera_rays(c, m, ras, u, o, d, wt, ws);
      for (size_t q = 0; q < m; q++) ok += wt[q] > 0;
    }
    free(ws), free(ras), free(u), free(o), free(d), free(wt);
  }
  double t = bench_now() - t0;
  (void)threads;
  *pass = (double)ok / (double)n;
  return (double)n / t / 1e6;
}

static double render_time(const rtf_camera *c, const rtf_scene *s, size_t spp, int threads) {
  rtf_render_opts o;
  rtf_render_opts_default(&o);
  o.spp = spp;
  o.threads = threads;
  rtf_image *img;
  rtf_error e;
  double t0 = bench_now();
  if (rtf_render(s, c, &o, &img, &e)) {
    fprintf(stderr, "bench/render: %s\n", e.msg);
    exit(1);
  }
  double t = bench_now() - t0;
  rtf_image_free(img);
  return t;
}

int main(int argc, char **argv) {
  const char *path = argc > 1 ? argv[1] : "experiments/scenes/demo.pbrt";
  size_t spp = argc > 2 ? (size_t)atol(argv[2]) : 16;
  if (spp < 1) spp = 1;
  int all = 1;
#ifdef _OPENMP
  all = omp_get_max_threads();
#endif
  rtf_error e;
  rtf_scene *s;
  rtf_lens *L;
  rtf_tracer *tr;
  if (rtf_scene_load(path, &s, &e)) {
    fprintf(stderr, "bench/render: %s\n", e.msg);
    return 1;
  }
  const rtf_scene_camera *sc = &s->camera;
  if (sc->kind != RTF_SCENE_CAMERA_REALISTIC) {
    fprintf(stderr, "bench/render: %s: needs a realistic camera\n", path);
    return 1;
  }
  double fd;
  if (rtf_lens_load(sc->lensfile, &L, &e) || rtf_tracer_new(L, 550, NULL, &tr, &e) ||
      rtf_camera_focus_lens(L, 550, sc->focus_distance_m * 1000, &fd, &e)) {
    fprintf(stderr, "bench/render: %s\n", e.msg);
    return 1;
  }
  rtf_mapper exact;
  rtf_tracer_mapper(tr, &exact);
  rtf_camera_film f = {s->film.xres, s->film.yres, s->film.diagonal_mm};
  /* the pinhole sees the same field as the lens: the shorter film side at the
   * film distance */
  double shorter = sqrt(f.diagonal_mm * f.diagonal_mm /
                        (1 + pow((double)f.xres / (double)f.yres, 2)));
  if (f.yres > f.xres) shorter = shorter * (double)f.xres / (double)f.yres;
  double fov = 2 * atan(0.5 * shorter / fd) * 180 / M_PI;
  enum { MAXCAM = 16 };
  struct {
    const char *name;
    rtf_camera *cam;
  } cameras[MAXCAM];
  rtf_model *models[MAXCAM];
  rtf_model_mapper_ctx mctx[MAXCAM];
  rtf_mapper mmap[MAXCAM];
  size_t nmodels = 0;
  size_t nc = 0;
  rtf_lens_camera_opts lo = {fd, 1e-3, {0, 0, 0}};
  double t0 = bench_now();
  if (rtf_camera_new_perspective(sc->world_from_camera, fov, &f, &cameras[nc].cam, &e)) goto fail;
  cameras[nc++].name = "pinhole";
  double tp = bench_now();
  if (rtf_camera_new_lens(sc->world_from_camera, &exact, &f, &lo, &cameras[nc].cam, &e)) goto fail;
  cameras[nc++].name = "exact lens";
  double tl = bench_now();
  static const char *default_model = "tests/reference/rtf-json/dgauss28deg-zemax-poly5-raytransfer.json";
  int first_model = 3, last_model = argc;
  if (argc <= 3) first_model = 0, last_model = 1;
  const char *mnames[MAXCAM];
  for (int a = first_model; a < last_model && nmodels < MAXCAM / 2 - 2; a++) {
    const char *mp = argc <= 3 ? default_model : argv[a];
    if (rtf_model_load(mp, &models[nmodels], &e)) goto fail;
    const char *base = strrchr(mp, '/');
    mnames[nmodels++] = base ? base + 1 : mp;
  }
  if (argc <= 3) {
    /* a dense and a sparse model of the same lens, fitted here to a small
     * data set (21 heights, 16 rings), with ellipse ray-pass functions */
    rtf_raydata_plan plan;
    rtf_raydata_plan_default(&plan);
    plan.heights = 21, plan.rings = 16;
    rtf_raydata *rd;
    if (rtf_raydata_generate(tr, &plan, &rd, &e)) goto fail;
    const rtf_raydata *sets[1] = {rd};
    for (int k = 0; k < 2; k++) {
      rtf_build_options bo;
      rtf_build_options_default(&bo);
      bo.method = k ? RTF_BUILD_SPARSE_OLS : RTF_BUILD_DENSE;
      bo.degree = 8, bo.max_degree = 11, bo.terms = 40, bo.holdout_every = 0;
      bo.raypass = &rtf_raypass_ellipse;
      rtf_build_report rep;
      if (rtf_build_model(sets, 1, &bo, &models[nmodels], &rep, &e)) goto fail;
      mnames[nmodels++] = k ? "sparse OLS 40 (fitted here)" : "dense 8 (fitted here)";
    }
    rtf_raydata_free(rd);
  }
  rtf_mapper_batch xb, mb[MAXCAM];
  rtf_tracer_mapper_batch(tr, &xb);
  if (rtf_camera_set_batch(cameras[1].cam, &xb, &e)) goto fail;
  for (size_t k = 0; k < nmodels; k++) {
    mctx[k].model = models[k];
    mctx[k].wl = rtf_model_wavelength_index(models[k], 550);
    rtf_model_mapper(&mctx[k], &mmap[k]);
    rtf_model_mapper_batch(&mctx[k], &mb[k]);
    if (rtf_camera_new_lens(sc->world_from_camera, &mmap[k], &f, &lo, &cameras[nc].cam, &e))
      goto fail;
    if (rtf_camera_set_batch(cameras[nc].cam, &mb[k], &e)) goto fail;
    cameras[nc++].name = mnames[k];
  }
  /* the same models ray by ray, for comparison */
  static char rbr[MAXCAM][96];
  for (size_t k = 0; k < nmodels; k++) {
    if (rtf_camera_new_lens(sc->world_from_camera, &mmap[k], &f, &lo, &cameras[nc].cam, &e))
      goto fail;
    snprintf(rbr[k], sizeof rbr[k], "%.70s, ray by ray", mnames[k]);
    cameras[nc++].name = rbr[k];
  }
  printf("# raytransfer bench/render: %s, %zux%zu, %zu spp, maxdepth %d, %d threads max\n", path,
         s->film.xres, s->film.yres, spp, s->maxdepth, all);
  printf("# exact-lens camera set-up (pupil bounds by probing): %.3f s; pinhole %.6f s\n", tl - tp,
         tp - t0);
  int w = 28; /* the name column: as wide as the longest name */
  for (size_t i = 0; i < nc; i++)
    if ((int)strlen(cameras[i].name) > w) w = (int)strlen(cameras[i].name);
  printf("%-*s %7s %12s %12s %11s %11s %14s\n", w, "camera", "pass%", "Mrays/s_1t", "Mrays/s_all",
         "render_1t_s", "render_all_s", "rays_vs_exact");
  double exact_rate = 0;
  for (size_t i = 0; i < nc; i++) {
    double pass, pass2;
    double r1 = ray_rate(cameras[i].cam, s, spp, 1, &pass);
    double ra = ray_rate(cameras[i].cam, s, spp, all, &pass2);
    double t1 = render_time(cameras[i].cam, s, spp, 1), ta = render_time(cameras[i].cam, s, spp, all);
    if (i == 1) exact_rate = r1;
    printf("%-*s %7.1f %12.3f %12.3f %11.3f %11.3f %14.3f\n", w, cameras[i].name, 100 * pass, r1, ra,
           t1, ta, i ? r1 / exact_rate : NAN);
  }
  for (size_t i = 0; i < nc; i++) rtf_camera_free(cameras[i].cam);
  for (size_t i = 0; i < nmodels; i++) rtf_model_free(models[i]);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  rtf_scene_free(s);
  return 0;
fail:
  fprintf(stderr, "bench/render: %s\n", e.msg);
  return 1;
}
