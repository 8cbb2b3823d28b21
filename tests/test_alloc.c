/* test_alloc.c: every main entry point under allocation failure. For N = 0,
 * 1, 2, ... the N-th allocation (the library's own, jansson's and libpng's,
 * all through lib/alloc.h) fails; the entry point must return RTF_ENOMEM, and
 * once N is large enough it must succeed without having met a failure. Every
 * N runs twice, with an rtf_error and with NULL: a caller that passes no
 * rtf_error must see the same status, never a failure turned into RTF_OK.
 * Everything it built must be freed on every path: the sanitizer build
 * (.ci/run, LeakSanitizer) and `make check-valgrind` turn a leak into a
 * failure. One thread throughout, so that the N-th allocation is the same one
 * on every run. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#include "rtf.h"
#include "tcheck.h"

/* An entry point: runs from scratch and frees what it made, returns status. */
typedef int (*entry_fn)(void *ctx, rtf_error *err);

/* Largest N tried: far above any entry point here (the largest, a sparse
 * fit, makes a few hundred allocations), so reaching it means a loop that
 * never ends. */
#define MAX_N 20000

static char tmpdir[64];

static const char *tmp_path(const char *name) {
  static char buf[128];
  snprintf(buf, sizeof buf, "%s/%s", tmpdir, name);
  return buf;
}

/* Run `f` with the N-th allocation failing for every N until it succeeds;
 * returns how many N were tried (the entry point's allocation count + 1). */
static long sweep(const char *name, entry_fn f, void *ctx) {
  struct timespec t0, t1;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  for (long n = 0; n < MAX_N; n++) {
    rtf_error e;
    rtf_error_clear(&e);
    rtf_alloc_fail_after(n);
    int st = f(ctx, &e);
    long made = rtf_alloc_fail_after(-1);
    if (st == RTF_OK) {
      /* Success with a failed allocation behind it means an error was lost
       * (a result built halfway). `made` counts the failed attempt too. */
      ck_assert_msg(made <= n, "%s: N=%ld: succeeded although allocation %ld failed", name, n, n);
      clock_gettime(CLOCK_MONOTONIC, &t1);
      fprintf(stderr, "# alloc: %s: N = 0..%ld (%ld allocations), %.2f s\n", name, n, n,
              (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec));
      return n + 1;
    }
    ck_assert_msg(st == RTF_ENOMEM, "%s: N=%ld: status %s (%s), wanted RTF_ENOMEM", name, n,
                  rtf_strerror(st), e.msg);
    ck_assert_msg(strlen(e.msg) > 0, "%s: N=%ld: RTF_ENOMEM without a message", name, n);
    /* The same failure with no rtf_error: one thread, so the N-th allocation
     * is the same one and the status must be the same. */
    rtf_alloc_fail_after(n);
    int st_null = f(ctx, NULL);
    rtf_alloc_fail_after(-1);
    ck_assert_msg(st_null == RTF_ENOMEM, "%s: N=%ld: with a NULL rtf_error: status %s, wanted RTF_ENOMEM",
                  name, n, rtf_strerror(st_null));
  }
  ck_abort_msg("%s: still failing after %d allocations", name, MAX_N);
  return 0;
}

/* ---- lenses and the tracer ---- */

static int lens_load(void *ctx, rtf_error *err) {
  rtf_lens *L;
  int st = rtf_lens_load(ctx, &L, err);
  if (!st) rtf_lens_free(L);
  return st;
}

static int trace_batch(void *ctx, rtf_error *err) {
  const rtf_lens *L = ctx;
  rtf_tracer *tr;
  int st = rtf_tracer_new(L, 550, NULL, &tr, err);
  if (st) return st;
  enum { N = 16 };
  double v[6][N];
  uint8_t status[N];
  for (size_t i = 0; i < N; i++) {
    v[0][i] = 0, v[1][i] = 0.1 * (double)i, v[2][i] = 0;
    v[3][i] = 0, v[4][i] = 0.01 * (double)i, v[5][i] = 1;
  }
  rtf_raybatch b = {N, v[0], v[1], v[2], v[3], v[4], v[5]};
  rtf_tracer_trace_batch(tr, &b, &b, status, NULL);
  rtf_tracer_free(tr);
  return RTF_OK;
}

static void tiny_plan(rtf_raydata_plan *p, size_t heights, size_t rings) {
  rtf_raydata_plan_default(p);
  p->heights = heights;
  p->rings = rings;
}

static int generate(void *ctx, rtf_error *err) {
  const rtf_tracer *tr = ctx;
  rtf_raydata_plan p;
  tiny_plan(&p, 3, 2);
  rtf_raydata *rd;
  int st = rtf_raydata_generate(tr, &p, &rd, err);
  if (!st) rtf_raydata_free(rd);
  return st;
}

static int raydata_load(void *ctx, rtf_error *err) {
  rtf_raydata *rd;
  int st = rtf_raydata_load(ctx, &rd, err);
  if (!st) rtf_raydata_free(rd);
  return st;
}

typedef struct save_ctx {
  const rtf_raydata *rd;
  const rtf_model *model;
  const rtf_image *img;
  const char *path;
} save_ctx;

static int raydata_save_text(void *ctx, rtf_error *err) {
  save_ctx *c = ctx;
  return rtf_raydata_write_text(c->rd, c->path, err);
}

static int raydata_save_bin(void *ctx, rtf_error *err) {
  save_ctx *c = ctx;
  return rtf_raydata_write_bin(c->rd, c->path, err);
}

/* ---- fits and models ---- */

typedef struct build_ctx {
  const rtf_raydata *rd;
  rtf_build_options opt;
} build_ctx;

static int build(void *ctx, rtf_error *err) {
  build_ctx *c = ctx;
  const rtf_raydata *sets[1] = {c->rd};
  rtf_model *m;
  rtf_build_report rep;
  int st = rtf_build_model(sets, 1, &c->opt, &m, &rep, err);
  if (!st) rtf_model_free(m);
  return st;
}

static int model_load(void *ctx, rtf_error *err) {
  rtf_model *m;
  int st = rtf_model_load(ctx, &m, err);
  if (!st) rtf_model_free(m);
  return st;
}

static int model_save(void *ctx, rtf_error *err) {
  save_ctx *c = ctx;
  return rtf_model_save(c->model, c->path, err);
}

/* ---- scenes, rendering, images ---- */

static const char *tiny_scene =
    "LookAt 0 0 -5  0 0 0  0 1 0\nCamera \"perspective\" \"float fov\" 30\n"
    "Film \"rgb\" \"integer xresolution\" 4 \"integer yresolution\" 4\n"
    "Sampler \"independent\" \"integer pixelsamples\" 2\n"
    "Integrator \"path\" \"integer maxdepth\" 2\nWorldBegin\n"
    "LightSource \"distant\" \"point3 from\" [1 1 -1] \"point3 to\" [0 0 0] \"rgb L\" [2 2 2]\n"
    "LightSource \"infinite\" \"rgb L\" [0.1 0.1 0.1]\n"
    "Texture \"checks\" \"spectrum\" \"checkerboard\" \"float uscale\" 4 \"float vscale\" 4\n"
    "Material \"diffuse\" \"texture reflectance\" \"checks\"\nShape \"sphere\"\n"
    "AttributeBegin\nTranslate 0 -1 0\nAreaLightSource \"diffuse\" \"rgb L\" [1 1 1]\n"
    "Shape \"trianglemesh\" \"integer indices\" [0 1 2] \"point3 P\" [-1 0 -1  1 0 -1  0 0 1]\n"
    "AttributeEnd\n";

static int scene_parse(void *ctx, rtf_error *err) {
  (void)ctx;
  rtf_scene *s;
  int st = rtf_scene_parse(tiny_scene, strlen(tiny_scene), "tiny.pbrt", &s, err);
  if (!st) rtf_scene_free(s);
  return st;
}

static int scene_load(void *ctx, rtf_error *err) {
  rtf_scene *s;
  int st = rtf_scene_load(ctx, &s, err);
  if (!st) rtf_scene_free(s);
  return st;
}

/* Parse the tiny scene, make its pinhole camera, render it. */
static int render_pinhole(void *ctx, rtf_error *err) {
  (void)ctx;
  rtf_scene *s;
  int st = rtf_scene_parse(tiny_scene, strlen(tiny_scene), "tiny.pbrt", &s, err);
  if (st) return st;
  rtf_camera *cam;
  rtf_camera_film f = {s->film.xres, s->film.yres, s->film.diagonal_mm};
  st = rtf_camera_new_perspective(s->camera.world_from_camera, s->camera.fov_deg, &f, &cam, err);
  if (!st) {
    rtf_render_opts o;
    rtf_render_opts_default(&o);
    o.threads = 1;
    rtf_image *img;
    st = rtf_render(s, cam, &o, &img, err);
    if (!st) rtf_image_free(img);
    rtf_camera_free(cam);
  }
  rtf_scene_free(s);
  return st;
}

/* The tiny scene through the exact Double Gauss (tracer mapper) or an RTF
 * model (model mapper): the lens camera's pupil and the render. */
typedef struct lens_render_ctx {
  rtf_mapper m;
  double film_mm;
} lens_render_ctx;

static int render_lens(void *ctx, rtf_error *err) {
  lens_render_ctx *c = ctx;
  rtf_scene *s;
  int st = rtf_scene_parse(tiny_scene, strlen(tiny_scene), "tiny.pbrt", &s, err);
  if (st) return st;
  rtf_camera *cam;
  rtf_camera_film f = {s->film.xres, s->film.yres, 43.3};
  rtf_lens_camera_opts lo = {c->film_mm, 1e-3, {0, 0, 0}};
  st = rtf_camera_new_lens(s->camera.world_from_camera, &c->m, &f, &lo, &cam, err);
  if (!st) {
    rtf_render_opts o;
    rtf_render_opts_default(&o);
    o.threads = 1;
    o.spp = 1;
    rtf_image *img;
    st = rtf_render(s, cam, &o, &img, err);
    if (!st) rtf_image_free(img);
    rtf_camera_free(cam);
  }
  rtf_scene_free(s);
  return st;
}

static int image_png(void *ctx, rtf_error *err) {
  save_ctx *c = ctx;
  return rtf_image_write_png(c->img, c->path, 1, err);
}

static int image_pfm(void *ctx, rtf_error *err) {
  save_ctx *c = ctx;
  return rtf_image_write_pfm(c->img, c->path, err);
}

static int image_pfm_read(void *ctx, rtf_error *err) {
  rtf_image *im;
  int st = rtf_image_read_pfm(ctx, &im, err);
  if (!st) rtf_image_free(im);
  return st;
}


/* ---- judging models ---- */

typedef struct eval_ctx {
  const rtf_model *model;
  const rtf_lens *lens;
  const rtf_raydata *rd;
} eval_ctx;

static int eval_lens(void *ctx, rtf_error *err) {
  eval_ctx *c = ctx;
  rtf_eval_options o;
  rtf_eval_options_default(&o);
  o.rays = 200;
  rtf_eval_result r;
  return rtf_eval_lens(c->model, c->lens, &o, &r, err);
}

static int eval_rays(void *ctx, rtf_error *err) {
  eval_ctx *c = ctx;
  rtf_eval_options o;
  rtf_eval_options_default(&o);
  rtf_eval_result r;
  return rtf_eval_rays(c->model, c->rd, &o, &r, err);
}

typedef struct esf_ctx {
  rtf_mapper m;
  rtf_esf_opts o;
} esf_ctx;

static int esf(void *ctx, rtf_error *err) {
  esf_ctx *c = ctx;
  const double pos[3] = {-0.01, 0, 0.01};
  double v[3];
  return rtf_esf_compute(&c->m, &c->o, pos, 3, v, err);
}

/* ---- the tests ---- */

static long total_points, total_n;

static void count(long n) {
  total_points++;
  total_n += n;
}

static rtf_lens *lens_ok(const char *name) {
  rtf_lens *L;
  rtf_error e;
  ck_assert_msg(rtf_lens_load(name, &L, &e) == RTF_OK, "%s", e.msg);
  return L;
}

START_TEST(lenses_and_tracer) {
  count(sweep("rtf_lens_load dgauss28deg", lens_load, "dgauss28deg"));
  count(sweep("rtf_lens_load wideangle200deg", lens_load, "wideangle200deg"));
  /* A pbrt .dat lens: a biconvex singlet, scene to film. */
  const char *dat = tmp_path("singlet.dat");
  FILE *fp = fopen(dat, "w");
  ck_assert_ptr_nonnull(fp);
  fputs("# radius thickness ior aperture\n0 1 0 6\n10 5 1.5 8\n-10 40 1 8\n", fp);
  fclose(fp);
  count(sweep("rtf_lens_load singlet.dat", lens_load, (void *)dat));
  rtf_lens *L = lens_ok("dgauss28deg");
  count(sweep("rtf_tracer_new + batch", trace_batch, L));
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, NULL), RTF_OK);
  count(sweep("rtf_raydata_generate 3x2", generate, tr));
  rtf_tracer_free(tr);
  rtf_lens_free(L);
}
END_TEST

START_TEST(ray_files) {
  count(sweep("rtf_raydata_load zemax text", raydata_load,
              (void *)tcheck_srcpath("tests/data/rays/zemax-crlf.txt")));
  rtf_lens *L = lens_ok("petzval");
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, NULL), RTF_OK);
  rtf_raydata_plan p;
  tiny_plan(&p, 3, 2);
  rtf_raydata *rd;
  ck_assert_int_eq(rtf_raydata_generate(tr, &p, &rd, NULL), RTF_OK);
  save_ctx c = {rd, NULL, NULL, tmp_path("r.txt")};
  count(sweep("rtf_raydata_write_text", raydata_save_text, &c));
  count(sweep("rtf_raydata_load text", raydata_load, (void *)c.path));
  c.path = tmp_path("r.bin");
  count(sweep("rtf_raydata_write_bin", raydata_save_bin, &c));
  count(sweep("rtf_raydata_load bin", raydata_load, (void *)c.path));
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
}
END_TEST

START_TEST(fits) {
  rtf_lens *L = lens_ok("dgauss28deg");
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, NULL), RTF_OK);
  rtf_raydata_plan p;
  tiny_plan(&p, 6, 4);
  rtf_raydata *rd;
  ck_assert_int_eq(rtf_raydata_generate(tr, &p, &rd, NULL), RTF_OK);
  build_ctx c = {rd, {0}};
  rtf_build_options_default(&c.opt);
  c.opt.degree = 3;
  count(sweep("rtf_build_model dense 3 + ellipses", build, &c));
  c.opt.raypass = &rtf_raypass_circles;
  /* A short Ceres polish: the sweep reruns the fit once per allocation, and
   * what it must reach is every allocation, not a converged polish. */
  c.opt.raypass_opt.circles_max = 3;
  c.opt.raypass_opt.circles_polish_iterations = 3;
  count(sweep("rtf_build_model dense 3 + circles", build, &c));
  c.opt.raypass = &rtf_raypass_nnmask;
  count(sweep("rtf_build_model dense 3 + nnmask", build, &c));
  c.opt.raypass = NULL;
  c.opt.method = RTF_BUILD_SPARSE_OLS;
  c.opt.max_degree = 4;
  c.opt.terms = 4;
  count(sweep("rtf_build_model sparse OLS 4 terms", build, &c));
  c.opt.method = RTF_BUILD_SPARSE_OMP;
  c.opt.holdout_every = 0;
  count(sweep("rtf_build_model sparse OMP 4 terms", build, &c));
  rtf_raypass_options_default(&c.opt.raypass_opt);
  const rtf_raypass_method *kinds[] = {&rtf_raypass_ellipse, &rtf_raypass_circles, &rtf_raypass_nnmask};
  const char *names[] = {"rtf_model_save fitted, ellipses", "rtf_model_save fitted, circles",
                         "rtf_model_save fitted, nnmask"};
  c.opt.method = RTF_BUILD_DENSE;
  for (int k = 0; k < 3; k++) {
    /* A fitted model holds what the paper's files do not: the provenance
     * extension and the nearest-neighbour mask's samples. */
    c.opt.raypass = kinds[k];
    const rtf_raydata *one[1] = {rd};
    rtf_model *fitted;
    ck_assert_int_eq(rtf_build_model(one, 1, &c.opt, &fitted, NULL, NULL), RTF_OK);
    save_ctx sc = {NULL, fitted, NULL, tmp_path("fit.json")};
    count(sweep(names[k], model_save, &sc));
    rtf_model_free(fitted);
  }

  const rtf_raydata *sets[1] = {rd};
  rtf_model *m;
  c.opt.raypass = &rtf_raypass_ellipse;
  ck_assert_int_eq(rtf_build_model(sets, 1, &c.opt, &m, NULL, NULL), RTF_OK);
  eval_ctx ec = {m, L, rd};
  count(sweep("rtf_eval_lens 200 rays", eval_lens, &ec));
  count(sweep("rtf_eval_rays", eval_rays, &ec));
  esf_ctx sc;
  rtf_tracer_mapper(tr, &sc.m);
  rtf_esf_opts_default(&sc.o);
  sc.o.rays_per_pixel = 50;
  ck_assert_int_eq(rtf_camera_focus_lens(L, 550, 1000, &sc.o.film_distance_mm, NULL), RTF_OK);
  sc.o.object_z_mm = L->surf[0].z + 1000;
  count(sweep("rtf_esf_compute exact lens", esf, &sc));
  rtf_model_free(m);
  rtf_raydata_free(rd);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
}
END_TEST

START_TEST(models) {
  const char *files[] = {"rtf-json/dgauss28deg-zemax-poly5-raytransfer.json",
                         "rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json"};
  for (size_t i = 0; i < 2; i++) {
    char path[4096];
    snprintf(path, sizeof path, "%s", tcheck_reference(files[i]));
    count(sweep(files[i], model_load, path));
    rtf_model *m;
    rtf_error e;
    ck_assert_msg(rtf_model_load(path, &m, &e) == RTF_OK, "%s", e.msg);
    save_ctx c = {NULL, m, NULL, tmp_path("m.json")};
    count(sweep("rtf_model_save", model_save, &c));
    rtf_model_free(m);
  }
}
END_TEST

START_TEST(render_and_images) {
  count(sweep("rtf_scene_parse", scene_parse, NULL));
  count(sweep("rtf_scene_load demo.pbrt", scene_load, (void *)tcheck_srcpath("experiments/scenes/demo.pbrt")));
  count(sweep("rtf_scene_load step-edge.pbrt", scene_load,
              (void *)tcheck_srcpath("experiments/scenes/step-edge.pbrt")));
  count(sweep("rtf_render pinhole 4x4", render_pinhole, NULL));

  rtf_lens *L = lens_ok("dgauss28deg");
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, NULL), RTF_OK);
  lens_render_ctx lc;
  rtf_tracer_mapper(tr, &lc.m);
  ck_assert_int_eq(rtf_camera_focus_lens(L, 550, 5000, &lc.film_mm, NULL), RTF_OK);
  count(sweep("rtf_render exact lens 4x4", render_lens, &lc));
  rtf_tracer_free(tr);
  rtf_lens_free(L);

  rtf_model *m;
  ck_assert_int_eq(rtf_model_load(tcheck_reference("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"), &m, NULL),
                   RTF_OK);
  rtf_model_mapper_ctx mc = {0};
  mc.model = m;
  mc.wl = 0;
  rtf_model_mapper(&mc, &lc.m);
  count(sweep("rtf_render RTF model 4x4", render_lens, &lc));
  rtf_model_free(m);

  rtf_image *img;
  ck_assert_int_eq(rtf_image_new(4, 3, &img, NULL), RTF_OK);
  for (size_t i = 0; i < 36; i++) img->px[i] = (float)i / 36;
  save_ctx c = {NULL, NULL, img, tmp_path("i.png")};
  count(sweep("rtf_image_write_png", image_png, &c));
  c.path = tmp_path("i.pfm");
  count(sweep("rtf_image_write_pfm", image_pfm, &c));
  count(sweep("rtf_image_read_pfm", image_pfm_read, (void *)c.path));
  rtf_image_free(img);
}
END_TEST

static void make_tmpdir(void) {
  snprintf(tmpdir, sizeof tmpdir, "/tmp/rtf-alloc-XXXXXX");
  ck_assert_ptr_nonnull(mkdtemp(tmpdir));
}

static void remove_tmpdir(void) {
  const char *names[] = {"singlet.dat", "fit.json", "r.txt", "r.bin", "m.json", "i.png", "i.pfm"};
  for (size_t i = 0; i < sizeof names / sizeof *names; i++) unlink(tmp_path(names[i]));
  rmdir(tmpdir);
  if (total_points) fprintf(stderr, "# alloc: %ld entry points, %ld failure points\n", total_points, total_n);
}

int main(void) {
  /* One thread: the failing allocation must be the same on every run (the
   * count is shared by all threads, so with several the N-th would be any
   * thread's). */
#ifdef _OPENMP
  omp_set_num_threads(1);
#endif
  Suite *s = suite_create("alloc");
  TCase *tc = tcase_create("alloc");
  tcase_add_checked_fixture(tc, make_tmpdir, remove_tmpdir);
  tcase_add_test(tc, lenses_and_tracer);
  tcase_add_test(tc, ray_files);
  tcase_add_test(tc, fits);
  tcase_add_test(tc, models);
  tcase_add_test(tc, render_and_images);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
