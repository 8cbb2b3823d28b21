/* rtf_render.c: `rtf render`: a pbrt-v4 subset scene through its own camera,
 * or with the camera swapped for an exact lens or an RTF model. Every lens
 * camera is made by render_through(), which sees only an rtf_mapper. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <time.h>

#include "cli.h"
#include "cli_out.h"
#include "cli_warn.h"
#include "rtf.h"
#include "render.h"

static const char *usage =
    "usage: rtf render SCENE.pbrt -o OUT.png [--pfm OUT.pfm] [--spp N]\n"
    "                  [--camera-lens LENS | --camera-rtf MODEL.json] [--film-distance MM]\n"
    "                  [--threads N] [--seed N] [--maxdepth N] [--exposure X|auto] [--progress]\n"
    "                  [--compile]\n\n"
    "Path-trace a scene in the pbrt-v4 subset (see lib/scene.h) through its Camera\n"
    "(perspective, realistic = exact lens, raytransfer = RTF model). Paths inside\n"
    "the scene (lensfile, Include) are relative to the scene file. A scene path that\n"
    "does not exist is looked up by its file name among the installed example\n"
    "scenes (demo.pbrt, step-edge.pbrt, white.pbrt), whose lensfile names the\n"
    "installed lens, and the one used is said on stderr.\n\n"
    "  -o OUT.png           sRGB PNG (for people); - for none\n"
    "  --pfm OUT.pfm        linear float image (for 'rtf compare')\n"
    "  --spp N              samples per pixel (overrides the Sampler)\n"
    "  --camera-lens LENS   swap the camera for this exact lens (its full aperture)\n"
    "  --camera-rtf MODEL   swap the camera for this RTF model\n"
    "  --film-distance MM   film to sensor-side vertex; default: the scene camera's\n"
    "                       (realistic: focused at focusdistance; raytransfer:\n"
    "                       filmdistance), else focused at 10 m as pbrt-v4's default\n"
    "  --threads N          default: all\n"
    "  --seed N             default 1 (same image for any thread count)\n"
    "  --maxdepth N         overrides the Integrator's\n"
    "  --exposure X|auto    PNG scale: linear values times X (default auto: the 99.5th\n"
    "                       percentile maps to 0.9); the PFM is never scaled\n"
    "  --progress           progress on stderr even when it is not a terminal\n"
    CLI_COMPILE_HELP "                    (an RTF camera only)\n";

/* A lens source for the camera: the mapper and what it owns. */
typedef struct cam_source {
  rtf_mapper m;
  double film_mm;       /* the source's own film distance (NAN: none) */
  rtf_lens *lens;
  rtf_tracer *tr;
  rtf_model *model;
  rtf_model_mapper_ctx mctx; /* the model mapper's context: lives as long as m */
} cam_source;

static void close_source(cam_source *s) {
  rtf_model_free(s->model);
  rtf_tracer_free(s->tr);
  rtf_lens_free(s->lens);
}

/* The exact lens; aperture_mm > 0 stops it down as pbrt-v4's aperturediameter
 * (never opened beyond the file's stop). */
static int open_lens(const char *name, double aperture_mm, double focus_mm, cam_source *s,
                     rtf_error *err) {
  rtf_lens *L;
  int st = rtf_lens_load(name, &L, err);
  if (st) return st;
  cli_lens_warnings("render", L);
  if (aperture_mm > 0 && aperture_mm / 2 < L->surf[L->stop].semi_aperture) {
    rtf_surface *sf = malloc(L->nsurf * sizeof *sf);
    if (!sf) {
      rtf_lens_free(L);
      return rtf_error_set(err, RTF_ENOMEM, "out of memory");
    }
    memcpy(sf, L->surf, L->nsurf * sizeof *sf);
    sf[L->stop].semi_aperture = aperture_mm / 2;
    rtf_lens *L2;
    st = rtf_lens_new(sf, L->nsurf, L->name, &L2, err);
    free(sf);
    rtf_lens_free(L);
    if (st) return st;
    L = L2;
  }
  s->lens = L;
  if ((st = rtf_tracer_new(L, RTF_LENS_REF_WAVELENGTH_NM, NULL, &s->tr, err))) return st;
  rtf_tracer_mapper(s->tr, &s->m);
  return rtf_camera_focus_lens(L, RTF_LENS_REF_WAVELENGTH_NM, focus_mm, &s->film_mm, err);
}

/* An RTF model at 550 nm (or its nearest wavelength). Its film distance is
 * the one that focuses 10 m in front of the film (pbrt-v4's default
 * focusdistance), found through the model's rays alone; the scene's
 * filmdistance or --film-distance replace it. */
static int open_model(const char *path, int compile, cam_source *s, rtf_error *err) {
  int st = cli_model_load("render", path, cli_compile_wanted(compile), &s->model, err);
  if (st) return st;
  cli_model_warnings("render", s->model);
  if (s->model->nwl == 0) return rtf_error_set(err, RTF_EINVAL, "%s: the model has no wavelengths", path);
  s->mctx.model = s->model;
  s->mctx.wl = rtf_model_wavelength_index(s->model, RTF_LENS_REF_WAVELENGTH_NM);
  rtf_model_mapper(&s->mctx, &s->m);
  double fd = 50;
  for (int k = 0; k < 20; k++) {
    double nfd;
    if (rtf_esf_focus(&s->m, 10000 - fd, &nfd, NULL)) return RTF_OK; /* film_mm stays NAN */
    int done = fabs(nfd - fd) < 1e-9;
    fd = nfd;
    if (done) break;
  }
  s->film_mm = fd;
  return RTF_OK;
}

typedef struct progress_state {
  time_t start;
  int last;
} progress_state;

static int show_progress(void *user, size_t done, size_t total) {
  progress_state *p = user;
  int pct = (int)(100.0 * (double)done / (double)total);
  if (pct != p->last) {
    fprintf(stderr, "\rrtf render: %3d%% (%lds)", pct, (long)(time(NULL) - p->start));
    p->last = pct;
  }
  return 0;
}

static int cmp_float(const void *a, const void *b) {
  float x = *(const float *)a, y = *(const float *)b;
  return (x > y) - (x < y);
}

static double auto_exposure(const rtf_image *im) {
  size_t n = im->width * im->height;
  float *v = malloc(n * sizeof *v);
  if (!v) return 1;
  for (size_t i = 0; i < n; i++) {
    const float *p = im->px + 3 * i;
    v[i] = fmaxf(p[0], fmaxf(p[1], p[2]));
  }
  qsort(v, n, sizeof *v, cmp_float);
  double q = v[(size_t)(0.995 * (double)(n - 1))];
  free(v);
  return q > 0 ? 0.9 / q : 1;
}

int rtf_cmd_render(int argc, char **argv) {
  const char *cmd = "render";
  const char *scene_path = NULL, *png = NULL, *pfm = NULL, *cam_lens = NULL, *cam_rtf = NULL;
  double film = NAN, exposure = NAN;
  unsigned long spp = 0, threads = 0, seed = 1, maxdepth = (unsigned long)-1;
  int progress = 0, compile = 0, bad = 0, have_maxdepth = 0;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i], *v = NULL;
#define VAL(name) (cli_is(a, name) && (v = cli_value(cmd, argc, argv, &i, name, &bad)) != NULL)
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      fputs(usage, stdout);
      return RTF_EXIT_OK;
    } else if (VAL("-o")) png = v;
    else if (VAL("--pfm")) pfm = v;
    else if (VAL("--spp")) {
      if (cli_ulong(cmd, a, v, 1, 10000000, &spp)) return RTF_EXIT_USAGE;
    } else if (VAL("--camera-lens")) cam_lens = v;
    else if (VAL("--camera-rtf")) cam_rtf = v;
    else if (VAL("--film-distance")) {
      if (cli_double(cmd, a, v, 1e-6, 1e9, &film)) return RTF_EXIT_USAGE;
    } else if (VAL("--threads")) {
      if (cli_ulong(cmd, a, v, 1, 4096, &threads)) return RTF_EXIT_USAGE;
    } else if (VAL("--seed")) {
      if (cli_ulong(cmd, a, v, 0, (unsigned long)-1, &seed)) return RTF_EXIT_USAGE;
    } else if (VAL("--maxdepth")) {
      if (cli_ulong(cmd, a, v, 0, 1000, &maxdepth)) return RTF_EXIT_USAGE;
      have_maxdepth = 1;
    } else if (VAL("--exposure")) {
      if (strcmp(v, "auto") && cli_double(cmd, a, v, 0, 1e30, &exposure)) return RTF_EXIT_USAGE;
    } else if (!strcmp(a, "--progress")) progress = 1;
    else if (!strcmp(a, "--compile")) compile = 1;
    else if (bad) return RTF_EXIT_USAGE;
    else if (a[0] == '-' && a[1]) return cli_usage_error(cmd, "unknown option '%s'", a);
    else if (scene_path) return cli_usage_error(cmd, "one scene only ('%s' and '%s')", scene_path, a);
    else scene_path = a;
#undef VAL
    if (bad) return RTF_EXIT_USAGE;
  }
  if (!scene_path) return cli_usage_error(cmd, "no scene given (see 'rtf render --help')");
  if (!png) return cli_usage_error(cmd, "-o OUT.png is required ('-o -' for none)");
  if (cam_lens && cam_rtf) return cli_usage_error(cmd, "--camera-lens and --camera-rtf exclude each other");
  if (strcmp(png, "-") && cli_output_ok(cmd, "-o", png)) return RTF_EXIT_FAIL;
  if (cli_output_ok(cmd, "--pfm", pfm)) return RTF_EXIT_FAIL;
  /* The example scenes are installed: a scene path that does not exist here
   * (the README's experiments/scenes/demo.pbrt, run from another folder) is
   * looked for there by its file name, and the one used is named. */
  char installed[4096];
  if (access(scene_path, F_OK) != 0) {
    const char *base = strrchr(scene_path, '/');
    base = base ? base + 1 : scene_path;
    snprintf(installed, sizeof installed, "%s/scenes/%s", RTF_DATADIR, base);
    if (access(installed, R_OK) == 0) {
      fprintf(stderr, "rtf %s: %s is not here; using the installed %s\n", cmd, scene_path, installed);
      scene_path = installed;
    }
  }

  rtf_error err;
  rtf_scene *s;
  if (rtf_scene_load(scene_path, &s, &err)) return cli_fail(cmd, &err);
  const rtf_scene_camera *sc = &s->camera;
  cam_source src;
  memset(&src, 0, sizeof src);
  src.film_mm = NAN;
  int st = RTF_OK;
  /* The scene's own film distance, kept when the camera is swapped. */
  double scene_film = NAN;
  if (sc->kind == RTF_SCENE_CAMERA_REALISTIC) {
    st = open_lens(sc->lensfile, sc->aperture_diameter_mm, sc->focus_distance_m * 1000, &src, &err);
    scene_film = src.film_mm;
  } else if (sc->kind == RTF_SCENE_CAMERA_RAYTRANSFER) {
    if (sc->film_distance_m > 0) scene_film = sc->film_distance_m * 1000;
    if (!cam_lens && !cam_rtf) st = open_model(sc->lensfile, compile, &src, &err);
  }
  if (!st && (cam_lens || cam_rtf)) {
    close_source(&src);
    memset(&src, 0, sizeof src);
    src.film_mm = NAN;
    st = cam_lens ? open_lens(cam_lens, 0, 10000, &src, &err) : open_model(cam_rtf, compile, &src, &err);
    if (!st && !isnan(scene_film)) src.film_mm = scene_film;
  }
  int lens_camera = cam_lens || cam_rtf || sc->kind != RTF_SCENE_CAMERA_PERSPECTIVE;
  if (!st && lens_camera) {
    /* --film-distance, else the scene camera's, else the source's own focus */
    if (!isnan(film)) src.film_mm = film;
    else if (!isnan(scene_film)) src.film_mm = scene_film;
    if (isnan(src.film_mm))
      st = rtf_error_set(&err, RTF_EINVAL, "no film distance: give --film-distance");
  }
  rtf_camera *cam = NULL;
  rtf_camera_film cf = {s->film.xres, s->film.yres, s->film.diagonal_mm};
  if (!st) {
    if (lens_camera) {
      rtf_lens_camera_opts lo = {src.film_mm, 1e-3, {0, 0, 0}};
      st = rtf_camera_new_lens(sc->world_from_camera, &src.m, &cf, &lo, &cam, &err);
      /* camera rays a tile at a time through the model's (or the lens's)
       * batched path */
      rtf_mapper_batch mb = {0};
      if (src.model)
        rtf_model_mapper_batch(&src.mctx, &mb);
      else if (src.tr)
        rtf_tracer_mapper_batch(src.tr, &mb);
      if (!st && mb.map) st = rtf_camera_set_batch(cam, &mb, &err);
    } else {
      st = rtf_camera_new_perspective(sc->world_from_camera, sc->fov_deg, &cf, &cam, &err);
    }
  }
  if (st) {
    close_source(&src);
    rtf_scene_free(s);
    return cli_fail(cmd, &err);
  }
  rtf_render_opts ro;
  rtf_render_opts_default(&ro);
  ro.spp = spp;
  ro.seed = seed;
  ro.threads = (int)threads;
  if (have_maxdepth) ro.maxdepth = (int)maxdepth;
  progress_state ps = {time(NULL), -1};
  if (cli_progress_wanted(progress)) {
    ro.progress = show_progress;
    ro.progress_user = &ps;
  }
  struct timespec t0, t1;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  rtf_image *img;
  st = rtf_render(s, cam, &ro, &img, &err);
  clock_gettime(CLOCK_MONOTONIC, &t1);
  if (ro.progress) fputc('\n', stderr);
  rtf_camera_free(cam);
  close_source(&src);
  size_t used_spp = spp ? spp : s->spp;
  rtf_scene_free(s);
  if (st) return cli_fail(cmd, &err);
  if (ro.progress)
    fprintf(stderr, "rtf render: %zux%zu, %zu spp, %.2f s\n", img->width, img->height, used_spp,
            (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec));
  if (isnan(exposure)) exposure = auto_exposure(img);
  if ((strcmp(png, "-") && (st = rtf_image_write_png(img, png, exposure, &err))) ||
      (pfm && (st = rtf_image_write_pfm(img, pfm, &err)))) {
    rtf_image_free(img);
    return cli_fail(cmd, &err);
  }
  rtf_image_free(img);
  return RTF_EXIT_OK;
}
