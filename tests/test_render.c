/* test_render.c: the renderer and cameras against independent answers: a
 * pinhole view of a Lambertian sphere under a distant light (closed form), the
 * exact-lens camera's on-axis weight against a brute-force integral through the
 * tracer, its falloff against Zemax's relative illumination, and bit-identical
 * images for any thread count. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "render.h"
#include "rtf.h"
#include "tcheck.h"

static rtf_scene *parse_ok(const char *text) {
  rtf_scene *s;
  rtf_error e;
  if (rtf_scene_parse(text, strlen(text), "t.pbrt", &s, &e)) ck_abort_msg("%s", e.msg);
  return s;
}

static rtf_camera *scene_pinhole(const rtf_scene *s) {
  rtf_camera *c;
  rtf_error e;
  rtf_camera_film f = {s->film.xres, s->film.yres, s->film.diagonal_mm};
  ck_assert_int_eq(rtf_camera_new_perspective(s->camera.world_from_camera, s->camera.fov_deg, &f, &c, &e),
                   RTF_OK);
  return c;
}

START_TEST(pinhole_lambert_sphere) {
  /* Unit sphere at the origin seen from z = -5 with a 30 degree fov; a
   * distant light from direction w with irradiance E = 2 and reflectance
   * 0.6: radiance 0.6 / pi * 2 * max(0, n . w). */
  rtf_scene *s = parse_ok(
      "LookAt 0 0 -5  0 0 0  0 1 0\nCamera \"perspective\" \"float fov\" 30\n"
      "Film \"rgb\" \"integer xresolution\" 64 \"integer yresolution\" 64\n"
      "Integrator \"path\" \"integer maxdepth\" 1\nWorldBegin\n"
      "LightSource \"distant\" \"point3 from\" [1 1 -1] \"point3 to\" [0 0 0] \"rgb L\" [2 2 2]\n"
      "Material \"diffuse\" \"rgb reflectance\" [0.6 0.6 0.6]\nShape \"sphere\"\n");
  rtf_camera *cam = scene_pinhole(s);
  rtf_render_opts o;
  rtf_render_opts_default(&o);
  o.spp = 16;
  rtf_image *img;
  rtf_error e;
  ck_assert_int_eq(rtf_render(s, cam, &o, &img, &e), RTF_OK);
  const double w[3] = {1 / sqrt(3), 1 / sqrt(3), -1 / sqrt(3)};
  size_t covered = 0, lit = 0, checked = 0;
  for (size_t y = 0; y < 64; y++)
    for (size_t x = 0; x < 64; x++) {
      double r[2] = {x + 0.5, y + 0.5}, u[2] = {0.5, 0.5}, ro[3], rd[3];
      rtf_camera_ray(cam, r, u, ro, rd);
      /* analytic ray-sphere hit */
      double b = ro[0] * rd[0] + ro[1] * rd[1] + ro[2] * rd[2];
      double c = ro[0] * ro[0] + ro[1] * ro[1] + ro[2] * ro[2] - 1, disc = b * b - c;
      float v = img->px[3 * (64 * y + x)];
      if (v > 0) covered++;
      if (disc < 0) continue;
      double t = -b - sqrt(disc), n[3];
      for (int i = 0; i < 3; i++) n[i] = ro[i] + t * rd[i];
      double cosl = n[0] * w[0] + n[1] * w[1] + n[2] * w[2];
      if (cosl > 0) lit++;
      if (disc < 0.05) continue; /* away from the silhouette, where pixels are partly covered */
      if (fabs(cosl) < 0.1) continue; /* and from the terminator */
      double want = 0.6 / M_PI * 2 * fmax(0, cosl);
      /* The pixel averages over its footprint: the shading changes by at most
       * 0.38 * (sphere gradient ~ 0.2 per pixel at these angles) -> 0.01. */
      ck_assert_msg(fabs(v - want) < 0.012, "pixel %zu,%zu: %g vs %g", x, y, v, want);
      checked++;
    }
  ck_assert_uint_gt(checked, 500);
  /* The lit part of the silhouette: pixels whose centre ray meets the lit
   * hemisphere by the closed form, against pixels the render lit; they differ
   * only along the rim and the terminator (about 2 * 24 * pi pixels of a
   * disc of radius tan(asin 0.2) / tan 15 deg * 32 = 24.4 pixels), so 8 %. */
  ck_assert_msg(fabs((double)covered - (double)lit) < 0.08 * (double)lit, "%zu vs %zu px", covered, lit);
  double rp = tan(asin(0.2)) / tan(M_PI / 12) * 32;
  /* the light is 54.7 degrees off the view axis: about (1 + cos 54.7) / 2 =
   * 0.79 of the visible disc is lit */
  ck_assert(lit > 0.7 * M_PI * rp * rp && lit < 0.9 * M_PI * rp * rp);
  /* Upright image: the light from +x, +y lights the upper right of the picture
   * (pbrt's camera x = up x dir = +x on screen right). */
  ck_assert(img->px[3 * (64 * 20 + 44)] > img->px[3 * (64 * 44 + 20)]);
  rtf_image_free(img);
  rtf_camera_free(cam);
  rtf_scene_free(s);
}
END_TEST

static int render_hash(const rtf_scene *s, const rtf_camera *c, int threads, rtf_image **img) {
  rtf_render_opts o;
  rtf_render_opts_default(&o);
  o.threads = threads;
  o.spp = 4;
  o.seed = 99;
  o.tile = 8;
  rtf_error e;
  return rtf_render(s, c, &o, img, &e);
}

START_TEST(thread_count_invariance) {
  rtf_scene *s;
  rtf_error e;
  ck_assert_int_eq(rtf_scene_load(tcheck_srcpath("experiments/scenes/demo.pbrt"), &s, &e), RTF_OK);
  /* a pinhole over the demo scene at low resolution: every feature of the
   * integrator (area light, infinite light, texture, bounces) */
  rtf_camera *c;
  rtf_camera_film f = {60, 40, 35};
  ck_assert_int_eq(rtf_camera_new_perspective(s->camera.world_from_camera, 25, &f, &c, &e), RTF_OK);
  rtf_scene_film keep = s->film;
  s->film.xres = 60, s->film.yres = 40, s->film.x0 = s->film.y0 = 0, s->film.x1 = 60, s->film.y1 = 40;
  rtf_image *a, *b, *d;
  ck_assert_int_eq(render_hash(s, c, 1, &a), RTF_OK);
  ck_assert_int_eq(render_hash(s, c, 2, &b), RTF_OK);
  ck_assert_int_eq(render_hash(s, c, 8, &d), RTF_OK);
  size_t n = 3 * 60 * 40 * sizeof(float);
  ck_assert(memcmp(a->px, b->px, n) == 0);
  ck_assert(memcmp(a->px, d->px, n) == 0);
  double sum = 0;
  for (size_t i = 0; i < 3 * 60 * 40; i++) sum += a->px[i];
  ck_assert(sum > 0);
  rtf_image_free(a);
  rtf_image_free(b);
  rtf_image_free(d);
  s->film = keep;
  rtf_camera_free(c);
  rtf_scene_free(s);
}
END_TEST

static int cancel_at_half(void *user, size_t done, size_t total) {
  (void)user;
  return done * 2 >= total;
}

START_TEST(progress_and_cancel) {
  rtf_scene *s = parse_ok("Film \"rgb\" \"integer xresolution\" 40 \"integer yresolution\" 40\n"
                          "WorldBegin\nLightSource \"infinite\"\n");
  rtf_camera *c = scene_pinhole(s);
  rtf_render_opts o;
  rtf_render_opts_default(&o);
  o.spp = 1;
  o.progress = cancel_at_half;
  rtf_image *img;
  rtf_error e;
  ck_assert_int_eq(rtf_render(s, c, &o, &img, &e), RTF_EINVAL);
  ck_assert_ptr_null(img);
  ck_assert_ptr_nonnull(strstr(e.msg, "cancelled"));
  /* An infinite light of 1 seen by the pinhole (weight 1) is exactly 1. */
  o.progress = NULL;
  ck_assert_int_eq(rtf_render(s, c, &o, &img, &e), RTF_OK);
  for (size_t i = 0; i < 3 * 40 * 40; i++) ck_assert_float_eq(img->px[i], 1.0f);
  rtf_image_free(img);
  rtf_camera_free(c);
  rtf_scene_free(s);
}
END_TEST

/* Relative illumination of the Double Gauss focused at infinity, from a white
 * world through the exact-lens camera: one film row out to 45 mm. */
START_TEST(exact_lens_white_world) {
  rtf_lens *L;
  rtf_tracer *tr;
  rtf_error e;
  ck_assert_int_eq(rtf_lens_load("dgauss28deg", &L, &e), RTF_OK);
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, &e), RTF_OK);
  rtf_mapper m;
  rtf_tracer_mapper(tr, &m);
  double fd;
  ck_assert_int_eq(rtf_lens_focus(L, 550, INFINITY, &fd, &e), RTF_OK);
  /* 60 x 2 pixels, 90 mm wide: pixel centres from 0.75 to 44.25 mm */
  rtf_scene *s = parse_ok("Film \"rgb\" \"integer xresolution\" 60 \"integer yresolution\" 2 "
                          "\"float diagonal\" 90.00111\nIntegrator \"path\" \"integer maxdepth\" 1\n"
                          "WorldBegin\nLightSource \"infinite\" \"rgb L\" [1 1 1]\n");
  rtf_camera *c;
  rtf_camera_film f = {60, 2, s->film.diagonal_mm};
  rtf_lens_camera_opts lo = {fd, 1e-3, {0, 0, 0}};
  double ident[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  ck_assert_int_eq(rtf_camera_new_lens(ident, &m, &f, &lo, &c, &e), RTF_OK);
  rtf_render_opts o;
  rtf_render_opts_default(&o);
  o.spp = 2048;
  rtf_image *img;
  ck_assert_int_eq(rtf_render(s, c, &o, &img, &e), RTF_OK);
  double prof[30]; /* image height (k + 0.5) * 1.5 mm, both sides and rows averaged */
  for (int k = 0; k < 30; k++)
    prof[k] = (img->px[3 * (30 + k)] + img->px[3 * (29 - k)] + img->px[3 * (60 + 30 + k)] +
               img->px[3 * (60 + 29 - k)]) / 4;
  /* Independent on-axis value: E / L = integral of cos(theta) over the
   * directions from the film centre that pass, by uniform sampling of a cone
   * around the axis (no pupil bounds, no camera weights involved). */
  rtf_rng g;
  rtf_rng_seed(&g, 3, 0);
  double R = 1.2 * m.aperture_radius, ca = fd / sqrt(fd * fd + R * R), sum = 0;
  const int N = 400000;
  for (int i = 0; i < N; i++) {
    double cz = 1 - rtf_rng_uniform(&g) * (1 - ca), sz = sqrt(1 - cz * cz), ph = 2 * M_PI * rtf_rng_uniform(&g);
    rtf_ray in = {{0, 0, -fd}, {sz * cos(ph), sz * sin(ph), cz}}, out;
    if (m.map(m.ctx, &in, &out)) sum += cz;
  }
  double E0 = 2 * M_PI * (1 - ca) * sum / N;
  /* the centre pixels (0.75 mm off axis) sit within 0.1 % of the axis value;
   * noise of 8192 samples on a box mostly inside the pupil is about 0.5 % */
  ck_assert_msg(fabs(prof[0] / E0 - 1) < 0.02, "centre %g vs integral %g", prof[0], E0);
  /* Off axis, the same brute force (uniform over a wide square on the vertex
   * plane, weight cos^4 A / D^2, no pupil bounds) must agree with the camera,
   * which samples only inside its probed bounds: bounds that lost rays would
   * show here. Heights 24.75 and 35.25 mm are pixel centres (bins 16, 23). */
  const int bins[2] = {16, 23};
  for (int b = 0; b < 2; b++) {
    double h = (bins[b] + 0.5) * 1.5, Rs = 3 * m.aperture_radius, acc = 0;
    for (int i = 0; i < N; i++) {
      double x = (2 * rtf_rng_uniform(&g) - 1) * Rs, y = (2 * rtf_rng_uniform(&g) - 1) * Rs;
      rtf_ray in = {{h, 0, -fd}, {x - h, y, fd}}, out;
      double l = sqrt(in.d[0] * in.d[0] + in.d[1] * in.d[1] + in.d[2] * in.d[2]);
      for (int j = 0; j < 3; j++) in.d[j] /= l;
      if (m.map(m.ctx, &in, &out)) acc += pow(in.d[2], 4);
    }
    double E = acc / N * 4 * Rs * Rs / (fd * fd);
    /* noise: the brute force keeps ~1/8 of its rays (0.5 %), the render 8192
     * samples per bin (~1 %) */
    ck_assert_msg(fabs(prof[bins[b]] / E - 1) < 0.04, "h %g: camera %g, brute force %g", h,
                  prof[bins[b]], E);
  }
  /* Against Zemax's relative illumination: the exact trace itself (the brute
   * force above, no camera) lies up to 0.035 below Zemax between 20 and 34 mm
   * (0.896 against 0.925 at 24 mm); Monte Carlo noise adds ~0.015 per bin. */
  FILE *zf = fopen(tcheck_reference("zemax-relative-illumination/dgauss28deg-relativeillum-zemax.csv"), "r");
  ck_assert_ptr_nonnull(zf);
  double zh[200], zr[200];
  int nz = 0;
  while (nz < 200 && fscanf(zf, "%lf,%lf", &zh[nz], &zr[nz]) == 2) nz++;
  fclose(zf);
  ck_assert_int_gt(nz, 10);
  double worst = 0;
  for (int k = 0; k < 30; k++) {
    double h = (k + 0.5) * 1.5, z = zr[nz - 1];
    for (int j = 0; j + 1 < nz; j++)
      if (h >= zh[j] && h <= zh[j + 1]) {
        z = zr[j] + (zr[j + 1] - zr[j]) * (h - zh[j]) / (zh[j + 1] - zh[j]);
        break;
      }
    double ri = prof[k] / E0;
    worst = fmax(worst, fabs(ri - z));
    ck_assert_msg(fabs(ri - z) < 0.05, "height %g mm: %g vs Zemax %g", h, ri, z);
  }
  printf("# dgauss28deg white world: on-axis E/L %.5f (integral %.5f), worst |RI - Zemax| %.4f\n",
         prof[0], E0, worst);
  /* Against the library's relative illumination (lib/relillum: a
   * deterministic grid over the aperture disc, unnormalised E = the pixel
   * value for L = 1): the render's Monte Carlo noise is ~1 % of E0 per bin
   * (8192 samples, 2/3 passing); allow 3 sigma. */
  double hs[30], E[30];
  for (int k = 0; k < 30; k++) hs[k] = (k + 0.5) * 1.5;
  rtf_relillum_options ro;
  rtf_relillum_options_default(&ro);
  ro.normalise = 0;
  ck_assert_int_eq(rtf_relillum_mapper(&m, fd, 30, hs, &ro, E, &e), RTF_OK);
  double worst_ri = 0;
  for (int k = 0; k < 30; k++) {
    worst_ri = fmax(worst_ri, fabs(prof[k] - E[k]) / E0);
    ck_assert_msg(fabs(prof[k] - E[k]) < 0.03 * E0, "height %g: render %g, relillum %g", hs[k], prof[k], E[k]);
  }
  printf("# white world vs rtf_relillum_mapper: worst |render - E| / E0 = %.4f\n", worst_ri);
  /* and the falloff is what a lens does: monotone beyond the noise */
  for (int k = 1; k < 30; k++) ck_assert(prof[k] <= prof[k - 1] + 0.03 * prof[0]);
  rtf_image_free(img);
  rtf_camera_free(c);
  rtf_scene_free(s);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
}
END_TEST

/* A step edge rendered through the exact-lens camera against the ESF cast
 * directly through the same mapper (lib/esf.c: no scene, no camera): the two
 * share only the mapper, so this checks the camera's film geometry, its
 * orientation (bright side x < 0 in the world is left in the picture and lands
 * at positive film x) and its weights, through the scene and integrator. */
START_TEST(step_edge_matches_esf) {
  rtf_lens *L;
  rtf_tracer *tr;
  rtf_error e;
  ck_assert_int_eq(rtf_lens_load("dgauss28deg", &L, &e), RTF_OK);
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, &e), RTF_OK);
  rtf_mapper m;
  rtf_tracer_mapper(tr, &m);
  const double fd = 67.768; /* the paper's film distance for 1 m */
  enum { W = 64, H = 2 };
  const double pix = 0.004; /* 4 um pixels: the edge spreads over ~30 of them */
  char text[1024];
  snprintf(text, sizeof text,
           "Film \"rgb\" \"integer xresolution\" %d \"integer yresolution\" %d \"float diagonal\" %.9g\n"
           "Integrator \"path\" \"integer maxdepth\" 1\nWorldBegin\nLightSource \"infinite\"\n"
           "Translate 0 0 %.9g\n"
           "Shape \"bilinearmesh\" \"point3 P\" [-1 -1 0  0 -1 0  -1 1 0  0 1 0]\n"
           "Material \"diffuse\" \"rgb reflectance\" [0 0 0]\n"
           "Shape \"bilinearmesh\" \"point3 P\" [0 -1 0  1 -1 0  0 1 0  1 1 0]\n",
           W, H, pix * sqrt(W * W + H * H), (L->thickness + 1000 + fd) * 1e-3);
  /* The plane lies 1000 mm in front of the scene-side vertex: camera space
   * starts at the film, fd + thickness behind that vertex. With reflectance
   * 1 under a uniform light of 1 the white side has radiance 1 (the default
   * material is 0.5: set it). */
  char *p = strstr(text, "Translate");
  char buf[1200];
  snprintf(buf, sizeof buf, "%.*sMaterial \"diffuse\" \"rgb reflectance\" [1 1 1]\n%s", (int)(p - text), text, p);
  rtf_scene *s = parse_ok(buf);
  rtf_camera *c;
  rtf_camera_film f = {W, H, s->film.diagonal_mm};
  rtf_lens_camera_opts lo = {fd, 1e-3, {0, 0, 0}};
  double ident[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  ck_assert_int_eq(rtf_camera_new_lens(ident, &m, &f, &lo, &c, &e), RTF_OK);
  rtf_render_opts o;
  rtf_render_opts_default(&o);
  o.spp = 1024;
  rtf_image *img;
  ck_assert_int_eq(rtf_render(s, c, &o, &img, &e), RTF_OK);
  /* column i has its centre at film x = -((i + 0.5) / W - 0.5) W pix */
  double pos[W], esf[W], white = 0;
  for (int i = 0; i < W; i++) pos[i] = -((i + 0.5) / W - 0.5) * W * pix;
  rtf_esf_opts eo;
  rtf_esf_opts_default(&eo);
  eo.film_distance_mm = fd;
  eo.object_z_mm = L->thickness + 1000;
  eo.pixel_mm = pix;
  eo.rays_per_pixel = 4000;
  ck_assert_int_eq(rtf_esf_compute(&m, &eo, pos, W, esf, &e), RTF_OK);
  for (int i = 0; i < 4; i++) white += (img->px[3 * i] + img->px[3 * (W + i)]) / 8;
  ck_assert(white > 0);
  ck_assert(esf[0] > 0.999 && esf[W - 1] < 0.001); /* bright at the left */
  for (int i = 0; i < W; i++) {
    double v = (img->px[3 * i] + img->px[3 * (W + i)]) / 2 / white;
    /* 2048 samples per column over a partly bright pupil: noise ~0.02 */
    ck_assert_msg(fabs(v - esf[i]) < 0.05, "column %d: render %g, esf %g", i, v, esf[i]);
  }
  rtf_image_free(img);
  rtf_camera_free(c);
  rtf_scene_free(s);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
}
END_TEST

/* The RTF camera: the paper's Double Gauss model (fitted to Zemax ray data of
 * the same lens) against the exact-lens camera on the demo scene at low
 * resolution, with the same random numbers. The model transmits about 6 %
 * less than our exact trace (a brute-force integral over the film-centre
 * hemisphere, 0.0742 against 0.0789, independent of the camera), and its
 * picture is otherwise the same. Bound: 6 % for the transmission plus the
 * noise of 16 samples where the two cameras pass different rays (a few %):
 * 12 % of the mean; a picture shifted by one pixel differs four times more. */
START_TEST(rtf_camera_matches_exact_camera) {
  rtf_scene *s;
  rtf_error e;
  ck_assert_int_eq(rtf_scene_load(tcheck_srcpath("experiments/scenes/demo.pbrt"), &s, &e), RTF_OK);
  s->film.xres = 60, s->film.yres = 40, s->film.x0 = s->film.y0 = 0, s->film.x1 = 60, s->film.y1 = 40;
  rtf_lens *L;
  rtf_tracer *tr;
  rtf_model *md;
  ck_assert_int_eq(rtf_lens_load("dgauss28deg", &L, &e), RTF_OK);
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, &e), RTF_OK);
  ck_assert_int_eq(rtf_model_load(tcheck_reference("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"),
                                  &md, &e), RTF_OK);
  rtf_mapper mx, mm;
  rtf_tracer_mapper(tr, &mx);
  rtf_model_mapper_ctx ctx = {md, 0};
  rtf_model_mapper(&ctx, &mm);
  double fd;
  ck_assert_int_eq(rtf_camera_focus_lens(L, 550, s->camera.focus_distance_m * 1000, &fd, &e), RTF_OK);
  rtf_camera_film f = {60, 40, s->film.diagonal_mm};
  rtf_lens_camera_opts lo = {fd, 1e-3, {0, 0, 0}};
  rtf_camera *cx, *cm;
  ck_assert_int_eq(rtf_camera_new_lens(s->camera.world_from_camera, &mx, &f, &lo, &cx, &e), RTF_OK);
  ck_assert_int_eq(rtf_camera_new_lens(s->camera.world_from_camera, &mm, &f, &lo, &cm, &e), RTF_OK);
  rtf_render_opts o;
  rtf_render_opts_default(&o);
  o.spp = 16;
  rtf_image *a, *b;
  ck_assert_int_eq(rtf_render(s, cx, &o, &a, &e), RTF_OK);
  ck_assert_int_eq(rtf_render(s, cm, &o, &b, &e), RTF_OK);
  double mad = 0, mean = 0, shifted = 0;
  size_t n = 0, ns = 0;
  for (size_t y = 0; y < 40; y++)
    for (size_t x = 0; x < 60; x++)
      for (int c = 0; c < 3; c++) {
        size_t i = 3 * (60 * y + x) + c;
        mad += fabs(a->px[i] - b->px[i]);
        mean += a->px[i];
        n++;
        if (x + 1 < 60) shifted += fabs(a->px[i] - a->px[i + 3]), ns++;
      }
  mad /= n, mean /= n, shifted /= ns;
  printf("# demo 60x40: exact mean %.5f, |exact - RTF| %.5f (%.1f %%), one-pixel shift %.5f\n", mean,
         mad, 100 * mad / mean, shifted);
  ck_assert_msg(mad < 0.12 * mean, "MAD %g, mean %g", mad, mean);
  ck_assert(2 * mad < shifted);
  rtf_image_free(a);
  rtf_image_free(b);
  rtf_camera_free(cx);
  rtf_camera_free(cm);
  rtf_model_free(md);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  rtf_scene_free(s);
}
END_TEST

/* Batched camera rays (rtf_camera_rays through rtf_model_mapper_batch or
 * rtf_tracer_mapper_batch) are the rays rtf_camera_ray gives one at a time:
 * the same weights exactly where the mapper is the same arithmetic (the
 * exact trace; the model outside its polynomials), positions to the
 * rounding of the batched polynomials (1e-9 in scene units of metres is
 * 1e-6 mm, far above a few units in the last place of mm-sized sums), the
 * same passing rays; a picture rendered with batches is the picture
 * rendered ray by ray (the same random numbers per pixel; rays differing in
 * the last bits may take another path only by chance: 1e-3 of the mean). */
START_TEST(camera_batches_equal_single_rays) {
  rtf_scene *s;
  rtf_error e;
  ck_assert_int_eq(rtf_scene_load(tcheck_srcpath("experiments/scenes/demo.pbrt"), &s, &e), RTF_OK);
  s->film.xres = 48, s->film.yres = 32, s->film.x0 = s->film.y0 = 0, s->film.x1 = 48, s->film.y1 = 32;
  rtf_lens *L;
  rtf_tracer *tr;
  rtf_model *md;
  ck_assert_int_eq(rtf_lens_load("dgauss28deg", &L, &e), RTF_OK);
  ck_assert_int_eq(rtf_tracer_new(L, 550, NULL, &tr, &e), RTF_OK);
  ck_assert_int_eq(rtf_model_load(tcheck_reference("rtf-json/dgauss28deg-zemax-poly5-raytransfer.json"),
                                  &md, &e), RTF_OK);
  rtf_mapper mx, mm;
  rtf_tracer_mapper(tr, &mx);
  rtf_model_mapper_ctx ctx = {md, 0};
  rtf_model_mapper(&ctx, &mm);
  rtf_mapper_batch bx, bm;
  rtf_tracer_mapper_batch(tr, &bx);
  rtf_model_mapper_batch(&ctx, &bm);
  double fd;
  ck_assert_int_eq(rtf_camera_focus_lens(L, 550, s->camera.focus_distance_m * 1000, &fd, &e), RTF_OK);
  rtf_camera_film f = {48, 32, s->film.diagonal_mm};
  rtf_lens_camera_opts lo = {fd, 1e-3, {0, 0, 0}};
  rtf_camera *cam[2], *plain[2];
  const rtf_mapper *maps[2] = {&mx, &mm};
  const rtf_mapper_batch *bat[2] = {&bx, &bm};
  for (int k = 0; k < 2; k++) {
    ck_assert_int_eq(rtf_camera_new_lens(s->camera.world_from_camera, maps[k], &f, &lo, &cam[k], &e), RTF_OK);
    ck_assert_int_eq(rtf_camera_new_lens(s->camera.world_from_camera, maps[k], &f, &lo, &plain[k], &e), RTF_OK);
    ck_assert_int_eq(rtf_camera_set_batch(cam[k], bat[k], &e), RTF_OK);
  }
  enum { N = 250 };
  double ras[2 * N], u[2 * N], o[3 * N], d[3 * N], w[N];
  double *ws = malloc((rtf_camera_workspace(cam[1]) + rtf_camera_workspace(cam[0]) + 1) * sizeof *ws);
  rtf_rng g;
  rtf_rng_seed(&g, 9, 0);
  for (int i = 0; i < N; i++) {
    ras[2 * i] = 48 * rtf_rng_uniform(&g), ras[2 * i + 1] = 32 * rtf_rng_uniform(&g);
    u[2 * i] = rtf_rng_uniform(&g), u[2 * i + 1] = rtf_rng_uniform(&g);
  }
  for (int k = 0; k < 2; k++) {
    rtf_camera_rays(cam[k], N, ras, u, o, d, w, ws);
    int npass = 0;
    for (int i = 0; i < N; i++) {
      double o1[3], d1[3];
      double w1 = rtf_camera_ray(cam[k], ras + 2 * i, u + 2 * i, o1, d1);
      ck_assert_msg((w[i] > 0) == (w1 > 0), "camera %d ray %d: batch %g, single %g", k, i, w[i], w1);
      if (!(w1 > 0)) continue;
      npass++;
      ck_assert_double_eq_tol(w[i], w1, 1e-15 * w1);
      for (int j = 0; j < 3; j++) {
        ck_assert_double_eq_tol(o[3 * i + j], o1[j], 1e-9);
        ck_assert_double_eq_tol(d[3 * i + j], d1[j], 1e-9);
      }
    }
    ck_assert_int_gt(npass, 50);
  }
  /* the pinhole has no batch mapper to take */
  rtf_camera *ph;
  ck_assert_int_eq(rtf_camera_new_perspective(s->camera.world_from_camera, 40, &f, &ph, &e), RTF_OK);
  ck_assert_int_eq(rtf_camera_set_batch(ph, &bm, &e), RTF_EINVAL);
  rtf_camera_free(ph);
  rtf_render_opts ro;
  rtf_render_opts_default(&ro);
  ro.spp = 4;
  rtf_image *a, *b;
  ck_assert_int_eq(rtf_render(s, cam[1], &ro, &a, &e), RTF_OK);
  ck_assert_int_eq(rtf_render(s, plain[1], &ro, &b, &e), RTF_OK);
  double mad = 0, mean = 0;
  for (size_t i = 0; i < 3 * 48 * 32; i++) mad += fabs(a->px[i] - b->px[i]), mean += a->px[i];
  ck_assert_double_gt(mean, 0);
  ck_assert_msg(mad <= 1e-3 * mean, "batched and single-ray pictures differ: %g of %g", mad, mean);
  rtf_image_free(a);
  rtf_image_free(b);
  for (int k = 0; k < 2; k++) rtf_camera_free(cam[k]), rtf_camera_free(plain[k]);
  free(ws);
  rtf_model_free(md);
  rtf_tracer_free(tr);
  rtf_lens_free(L);
  rtf_scene_free(s);
}
END_TEST

START_TEST(camera_errors) {
  rtf_camera *c;
  rtf_error e;
  double ident[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  rtf_camera_film f = {0, 10, 35};
  ck_assert_int_eq(rtf_camera_new_perspective(ident, 40, &f, &c, &e), RTF_EINVAL);
  f.xres = 10;
  ck_assert_int_eq(rtf_camera_new_perspective(ident, 180, &f, &c, &e), RTF_EINVAL);
  ck_assert_ptr_nonnull(strstr(e.msg, "fov"));
  rtf_mapper m = {.map = NULL, .ctx = NULL, .aperture_radius = 10};
  rtf_lens_camera_opts lo = {50, 1e-3, {0, 0, 0}};
  ck_assert_int_eq(rtf_camera_new_lens(ident, &m, &f, &lo, &c, &e), RTF_EINVAL);
  ck_assert_ptr_null(c);
}
END_TEST

int main(void) {
  Suite *s = suite_create("render");
  TCase *tc = tcase_create("render");
  tcase_set_timeout(tc, 60);
  tcase_add_test(tc, pinhole_lambert_sphere);
  tcase_add_test(tc, thread_count_invariance);
  tcase_add_test(tc, progress_and_cancel);
  tcase_add_test(tc, exact_lens_white_world);
  tcase_add_test(tc, step_edge_matches_esf);
  tcase_add_test(tc, rtf_camera_matches_exact_camera);
  tcase_add_test(tc, camera_errors);
  tcase_add_test(tc, camera_batches_equal_single_rays);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
