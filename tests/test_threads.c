/* test_threads.c: thread counts never change a result. Batched model
 * evaluation split into OpenMP chunks (every thread its own workspace), and
 * renders through the exact lens and an RTF model, with 1, 2 and 8 threads,
 * must be bit-identical to the single-thread run; the batches also agree with
 * the scalar rtf_model_apply. Lenses, models and ray data sets loaded from
 * many threads at once are the same as loaded from one, and the shared
 * allocation count loses no allocation. Run under ThreadSanitizer by
 * `make check-tsan`. */
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#include "rtf.h"
#include "tcheck.h"

static const int thread_counts[] = {1, 2, 8};

static void set_threads(int n) {
#ifdef _OPENMP
  omp_set_num_threads(n);
#else
  (void)n;
#endif
}

typedef struct rays {
  size_t n;
  double *v[6]; /* ox oy oz dx dy dz */
} rays;

static void rays_alloc(rays *r, size_t n) {
  r->n = n;
  for (int k = 0; k < 6; k++) ck_assert_ptr_nonnull(r->v[k] = calloc(n, sizeof(double)));
}

static void rays_free(rays *r) {
  for (int k = 0; k < 6; k++) free(r->v[k]);
}

static rtf_raybatch batch_at(const rays *r, size_t off, size_t n) {
  rtf_raybatch b = {n, r->v[0] + off, r->v[1] + off, r->v[2] + off, r->v[3] + off, r->v[4] + off, r->v[5] + off};
  return b;
}

/* n sensor-side rays over the model's fitted domain (heights and direction
 * box), at every azimuth, from seed 7: also rays it refuses or vignettes. */
static void random_rays(const rtf_model *m, size_t n, rays *r) {
  rays_alloc(r, n);
  rtf_rng g;
  rtf_rng_seed(&g, 7, 0);
  double h = isfinite(m->domain.max_height) && m->domain.max_height > 0 ? m->domain.max_height : 10;
  for (size_t i = 0; i < n; i++) {
    double rad = 1.1 * h * sqrt(rtf_rng_uniform(&g)), phi = 2 * M_PI * rtf_rng_uniform(&g);
    double dx = 0.6 * (rtf_rng_uniform(&g) - 0.5), dy = 0.6 * (rtf_rng_uniform(&g) - 0.5);
    double s = sqrt(1 + dx * dx + dy * dy);
    r->v[0][i] = rad * cos(phi);
    r->v[1][i] = rad * sin(phi);
    r->v[2][i] = -m->planeoffsetinput;
    r->v[3][i] = dx / s;
    r->v[4][i] = dy / s;
    r->v[5][i] = 1 / s;
  }
}

/* Apply `m` to `in` in chunks of `chunk` rays spread over the threads. */
static void apply_chunked(const rtf_model *m, const rays *in, size_t chunk, rays *out, uint8_t *status) {
  size_t nchunks = (in->n + chunk - 1) / chunk;
  int bad = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(| : bad)
  for (size_t c = 0; c < nchunks; c++) {
    size_t off = c * chunk, n = off + chunk <= in->n ? chunk : in->n - off;
    double *ws = malloc(rtf_model_workspace_size(n) * sizeof *ws);
    if (!ws) {
      bad = 1;
      continue;
    }
    rtf_raybatch bi = batch_at(in, off, n), bo = batch_at(out, off, n);
    rtf_model_apply_batch(m, 0, &bi, &bo, status + off, ws);
    free(ws);
  }
  ck_assert(!bad);
}

static void check_batches(const char *file) {
  rtf_model *m;
  rtf_error e;
  ck_assert_msg(rtf_model_load(tcheck_reference(file), &m, &e) == RTF_OK, "%s", e.msg);
  const size_t n = 6000;
  rays in, ref, out;
  random_rays(m, n, &in);
  rays_alloc(&ref, n);
  rays_alloc(&out, n);
  uint8_t *sref = malloc(n), *s = malloc(n);
  set_threads(1);
  apply_chunked(m, &in, n, &ref, sref);
  size_t npass = 0;
  /* Against the scalar path: same arithmetic grouped for vectorisation,
   * 1e-9 mm / 1e-12 as in test_model. */
  for (size_t i = 0; i < n; i++) {
    rtf_ray a = {{in.v[0][i], in.v[1][i], in.v[2][i]}, {in.v[3][i], in.v[4][i], in.v[5][i]}}, b;
    int st = rtf_model_apply(m, 0, &a, &b);
    ck_assert_int_eq(st, sref[i]);
    if (st != RTF_MODEL_PASS) continue;
    npass++;
    for (int k = 0; k < 3; k++) {
      ck_assert_double_eq_tol(ref.v[k][i], b.o[k], 1e-9);
      ck_assert_double_eq_tol(ref.v[3 + k][i], b.d[k], 1e-12);
    }
  }
  /* The domain is covered with a margin: some pass, some do not. */
  ck_assert_uint_gt(npass, n / 10);
  ck_assert_uint_lt(npass, n);
  const size_t chunks[] = {3, 64, 1000, 4096};
  for (size_t t = 0; t < sizeof thread_counts / sizeof *thread_counts; t++)
    for (size_t c = 0; c < sizeof chunks / sizeof *chunks; c++) {
      set_threads(thread_counts[t]);
      for (int k = 0; k < 6; k++) memset(out.v[k], 0xff, n * sizeof(double));
      apply_chunked(m, &in, chunks[c], &out, s);
      ck_assert_msg(!memcmp(s, sref, n), "%s: %d threads, chunks of %zu: statuses differ", file,
                    thread_counts[t], chunks[c]);
      for (size_t i = 0; i < n; i++) {
        if (sref[i] != RTF_MODEL_PASS) continue;
        for (int k = 0; k < 6; k++)
          ck_assert_msg(!memcmp(&out.v[k][i], &ref.v[k][i], sizeof(double)),
                        "%s: %d threads, chunks of %zu: ray %zu output %d: %.17g vs %.17g", file,
                        thread_counts[t], chunks[c], i, k, out.v[k][i], ref.v[k][i]);
      }
    }
  set_threads(1);
  free(s);
  free(sref);
  rays_free(&in);
  rays_free(&ref);
  rays_free(&out);
  rtf_model_free(m);
}

START_TEST(batched_evaluation_ellipses) {
  check_batches("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json");
}
END_TEST

START_TEST(batched_evaluation_circles) {
  check_batches("rtf-json/petzval-5mminput-zemax-poly8-circles-raytransfer.json");
}
END_TEST

/* ---- rendering ---- */

static const char *scene_text =
    "LookAt 0 0 0  0 0 1  0 1 0\nCamera \"perspective\" \"float fov\" 30\n"
    "Film \"rgb\" \"integer xresolution\" 24 \"integer yresolution\" 16 \"float diagonal\" 43.3\n"
    "Sampler \"independent\" \"integer pixelsamples\" 4\n"
    "Integrator \"path\" \"integer maxdepth\" 2\nWorldBegin\n"
    "LightSource \"infinite\" \"rgb L\" [0.3 0.3 0.3]\n"
    "LightSource \"distant\" \"point3 from\" [1 1 -1] \"point3 to\" [0 0 0] \"rgb L\" [2 2 2]\n"
    "Texture \"c\" \"spectrum\" \"checkerboard\" \"float uscale\" 8 \"float vscale\" 8\n"
    "Material \"diffuse\" \"texture reflectance\" \"c\"\n"
    "AttributeBegin\nTranslate 0 0 5\nShape \"sphere\" \"float radius\" 1\nAttributeEnd\n";

static void check_render(const rtf_scene *s, const rtf_mapper *m, double film_mm, const char *what) {
  rtf_camera *cam;
  rtf_error e;
  rtf_camera_film f = {s->film.xres, s->film.yres, s->film.diagonal_mm};
  if (m) {
    rtf_lens_camera_opts lo = {film_mm, 1e-3, {0, 0, 0}};
    ck_assert_msg(rtf_camera_new_lens(s->camera.world_from_camera, m, &f, &lo, &cam, &e) == RTF_OK, "%s", e.msg);
  } else {
    ck_assert_int_eq(rtf_camera_new_perspective(s->camera.world_from_camera, s->camera.fov_deg, &f, &cam, &e),
                     RTF_OK);
  }
  rtf_image *ref = NULL;
  for (size_t t = 0; t < sizeof thread_counts / sizeof *thread_counts; t++) {
    rtf_render_opts o;
    rtf_render_opts_default(&o);
    o.threads = thread_counts[t];
    o.tile = 4; /* many tiles, so 8 threads all get work */
    rtf_image *img;
    ck_assert_msg(rtf_render(s, cam, &o, &img, &e) == RTF_OK, "%s", e.msg);
    if (!ref) {
      ref = img;
      double sum = 0;
      for (size_t i = 0; i < 3 * img->width * img->height; i++) sum += img->px[i];
      ck_assert_msg(sum > 0 && isfinite(sum), "%s: the picture is black or not finite", what);
      continue;
    }
    ck_assert_msg(!memcmp(img->px, ref->px, 3 * img->width * img->height * sizeof *img->px),
                  "%s: %d threads differ from 1", what, thread_counts[t]);
    rtf_image_free(img);
  }
  rtf_image_free(ref);
  rtf_camera_free(cam);
}

START_TEST(render_any_thread_count) {
  rtf_scene *s;
  rtf_error e;
  ck_assert_int_eq(rtf_scene_parse(scene_text, strlen(scene_text), "t.pbrt", &s, &e), RTF_OK);
  check_render(s, NULL, 0, "pinhole");
  rtf_lens *L;
  ck_assert_msg(rtf_lens_load("dgauss28deg", &L, &e) == RTF_OK, "%s", e.msg);
  rtf_tracer *tr;
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, &e), RTF_OK);
  rtf_mapper mp;
  rtf_tracer_mapper(tr, &mp);
  double film;
  ck_assert_int_eq(rtf_camera_focus_lens(L, 550, 5000, &film, &e), RTF_OK);
  check_render(s, &mp, film, "exact lens");
  rtf_model *m;
  ck_assert_int_eq(rtf_model_load(tcheck_reference("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"), &m, &e),
                   RTF_OK);
  rtf_model_mapper_ctx mc = {m, 0};
  rtf_model_mapper(&mc, &mp);
  check_render(s, &mp, film, "RTF model");
  rtf_model_free(m);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  rtf_scene_free(s);
}
END_TEST

/* ---- loading from many threads at once ---- */

enum { LOADERS = 8, LOAD_ROUNDS = 12 };

typedef struct loader {
  pthread_barrier_t *start;
  const rtf_lens *lens;     /* loaded once on the main thread: the reference */
  const rtf_model *model;
  const rtf_raydata *rd;
  const char *model_path, *rays_path; /* resolved once: tcheck's buffers are static */
  int bad;                  /* first mismatch or failure, 0 if none */
  char msg[RTF_ERROR_MSG_MAX];
} loader;

static int same_surfaces(const rtf_lens *a, const rtf_lens *b) {
  if (a->nsurf != b->nsurf) return 0;
  for (size_t i = 0; i < a->nsurf; i++) {
    const rtf_surface *s = &a->surf[i], *t = &b->surf[i];
    if (s->radius != t->radius || s->thickness != t->thickness || s->ior != t->ior ||
        s->abbe != t->abbe || s->semi_aperture != t->semi_aperture || s->z != t->z)
      return 0;
  }
  return 1;
}

/* One round: a lens, a model and a ray data set, each through jansson or the
 * text reader and so through the shared allocator; compared field by field
 * with the reference copies. Returns 0 or a nonzero code, message in msg. */
static int load_round(const loader *ref, char *msg) {
  rtf_error e;
  rtf_lens *L;
  rtf_model *m;
  rtf_raydata *rd;
  if (rtf_lens_load("dgauss28deg", &L, &e)) return snprintf(msg, RTF_ERROR_MSG_MAX, "%s", e.msg), 1;
  int bad = !same_surfaces(L, ref->lens);
  rtf_lens_free(L);
  if (bad) return snprintf(msg, RTF_ERROR_MSG_MAX, "lens differs"), 2;
  if (rtf_model_load(ref->model_path, &m, &e)) return snprintf(msg, RTF_ERROR_MSG_MAX, "%s", e.msg), 3;
  const rtf_poly *p = &m->wl[0].poly[0], *q = &ref->model->wl[0].poly[0];
  bad = p->terms.n != q->terms.n || memcmp(p->coeff, q->coeff, p->terms.n * sizeof *p->coeff) != 0;
  rtf_model_free(m);
  if (bad) return snprintf(msg, RTF_ERROR_MSG_MAX, "model differs"), 4;
  if (rtf_raydata_load(ref->rays_path, &rd, &e)) return snprintf(msg, RTF_ERROR_MSG_MAX, "%s", e.msg), 5;
  bad = rd->n != ref->rd->n || memcmp(rd->out.oy, ref->rd->out.oy, rd->n * sizeof(double)) != 0 ||
        memcmp(rd->pass, ref->rd->pass, rd->n) != 0;
  rtf_raydata_free(rd);
  if (bad) return snprintf(msg, RTF_ERROR_MSG_MAX, "ray data set differs"), 6;
  return 0;
}

static void *loader_main(void *arg) {
  loader *l = arg;
  pthread_barrier_wait(l->start);
  for (int r = 0; r < LOAD_ROUNDS && !l->bad; r++) l->bad = load_round(l, l->msg);
  return NULL;
}

START_TEST(loads_from_many_threads) {
  rtf_error e;
  rtf_lens *L;
  rtf_model *m;
  rtf_raydata *rd;
  char model_path[4096], rays_path[4096];
  snprintf(model_path, sizeof model_path, "%s", tcheck_reference("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"));
  snprintf(rays_path, sizeof rays_path, "%s", tcheck_srcpath("tests/data/rays/zemax-crlf.txt"));
  ck_assert_msg(rtf_lens_load("dgauss28deg", &L, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_model_load(model_path, &m, &e) == RTF_OK, "%s", e.msg);
  ck_assert_msg(rtf_raydata_load(rays_path, &rd, &e) == RTF_OK, "%s", e.msg);
  loader ref = {NULL, L, m, rd, model_path, rays_path, 0, ""};
  /* What one round allocates, from one thread (the first call also routes
   * jansson through the counted allocator). */
  rtf_alloc_fail_after(-1);
  char msg[RTF_ERROR_MSG_MAX];
  ck_assert_msg(load_round(&ref, msg) == 0, "%s", msg);
  long one = rtf_alloc_fail_after(-1);
  ck_assert_int_gt(one, 100); /* a lens, a model and a set: hundreds of blocks */
  pthread_barrier_t start;
  ck_assert_int_eq(pthread_barrier_init(&start, NULL, LOADERS), 0);
  loader l[LOADERS];
  pthread_t th[LOADERS];
  for (int i = 0; i < LOADERS; i++) {
    l[i] = ref;
    l[i].start = &start;
    ck_assert_int_eq(pthread_create(&th[i], NULL, loader_main, &l[i]), 0);
  }
  for (int i = 0; i < LOADERS; i++) pthread_join(th[i], NULL);
  pthread_barrier_destroy(&start);
  long all = rtf_alloc_fail_after(-1);
  for (int i = 0; i < LOADERS; i++) ck_assert_msg(!l[i].bad, "thread %d: %s", i, l[i].msg);
  /* Every round allocates the same blocks, so the shared count must be
   * exactly threads x rounds x one round: an increment lost to a race
   * shows as a smaller number. */
  ck_assert_msg(all == (long)LOADERS * LOAD_ROUNDS * one, "%ld allocations counted, %d x %d x %ld made", all,
                LOADERS, LOAD_ROUNDS, one);
  rtf_raydata_free(rd);
  rtf_model_free(m);
  rtf_lens_free(L);
}
END_TEST

int main(void) {
  Suite *s = suite_create("threads");
  TCase *tc = tcase_create("threads");
  tcase_add_test(tc, batched_evaluation_ellipses);
  tcase_add_test(tc, batched_evaluation_circles);
  tcase_add_test(tc, render_any_thread_count);
  tcase_add_test(tc, loads_from_many_threads);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
