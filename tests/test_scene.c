/* test_scene.c: the pbrt-v4 subset parser (transforms against hand-worked
 * matrices, parameters, errors naming file, line and directive) and ray
 * queries through the BVH against brute force. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "rtf.h"
#include "scene.h"
#include "tcheck.h"

static rtf_scene *parse_ok(const char *text) {
  rtf_scene *s;
  rtf_error e;
  int st = rtf_scene_parse(text, strlen(text), "t.pbrt", &s, &e);
  if (st) ck_abort_msg("parse failed: %s", e.msg);
  return s;
}

static void parse_fails(const char *text, int status, const char *needle) {
  rtf_scene *s;
  rtf_error e;
  int st = rtf_scene_parse(text, strlen(text), "t.pbrt", &s, &e);
  ck_assert_msg(st == status, "status %d, wanted %d (%s)", st, status, e.msg);
  ck_assert_msg(strstr(e.msg, needle) != NULL, "message '%s' lacks '%s'", e.msg, needle);
  ck_assert_ptr_null(s);
}

START_TEST(defaults_and_settings) {
  rtf_scene *s = parse_ok(
      "Film \"rgb\" \"integer xresolution\" [ 64 ] \"integer yresolution\" 32\n"
      "  \"float diagonal\" 10 \"float cropwindow\" [0.25 0.75 0 0.5] \"string filename\" \"x.exr\"\n"
      "Sampler \"halton\" \"integer pixelsamples\" 8\n"
      "Integrator \"path\" \"integer maxdepth\" [3]\n"
      "Camera \"perspective\" \"float fov\" 45\n"
      "WorldBegin\n");
  ck_assert_uint_eq(s->film.xres, 64);
  ck_assert_uint_eq(s->film.yres, 32);
  ck_assert_double_eq(s->film.diagonal_mm, 10);
  /* pbrt: ceil(64 * 0.25) .. ceil(64 * 0.75), ceil(0) .. ceil(16) */
  ck_assert_uint_eq(s->film.x0, 16);
  ck_assert_uint_eq(s->film.x1, 48);
  ck_assert_uint_eq(s->film.y1, 16);
  ck_assert_str_eq(s->film.filename, "x.exr");
  ck_assert_uint_eq(s->spp, 8);
  ck_assert_int_eq(s->maxdepth, 3);
  ck_assert_double_eq(s->camera.fov_deg, 45);
  rtf_scene_free(s);
  s = parse_ok("WorldBegin");
  ck_assert_uint_eq(s->spp, 16); /* pbrt-v4 defaults */
  ck_assert_int_eq(s->maxdepth, 5);
  ck_assert_uint_eq(s->film.xres, 1280);
  ck_assert(!s->camera.declared);
  rtf_scene_free(s);
}
END_TEST

START_TEST(lookat_and_transforms) {
  /* Camera at (1,2,3) looking toward +x with y up: camera z -> world +x,
   * camera y -> world +y, camera x = up x dir = y x x = -z. */
  rtf_scene *s = parse_ok("LookAt 1 2 3  5 2 3  0 1 0\nCamera \"perspective\"\nWorldBegin\n");
  const double *m = s->camera.world_from_camera;
  const double want[16] = {0, 0, 1, 1, 0, 1, 0, 2, -1, 0, 0, 3, 0, 0, 0, 1};
  for (int i = 0; i < 16; i++) ck_assert_double_eq_tol(m[i], want[i], 1e-12);
  rtf_scene_free(s);
  /* Translate then Rotate 90 about z applied to the point (1,0,0):
   * rotate -> (0,1,0), translate -> (10,1,0). A 1-vertex-shape check uses a
   * triangle whose first vertex is (1,0,0). */
  s = parse_ok("WorldBegin\nTranslate 10 0 0\nRotate 90 0 0 1\n"
               "Shape \"trianglemesh\" \"point3 P\" [1 0 0  0 1 0  0 0 1] \"integer indices\" [0 1 2]\n");
  ck_assert_uint_eq(s->ntris, 1);
  ck_assert_double_eq_tol(s->tris[0].p[0][0], 10, 1e-12);
  ck_assert_double_eq_tol(s->tris[0].p[0][1], 1, 1e-12);
  rtf_scene_free(s);
  /* Transform is column-major: the translation is in elements 12..14;
   * AttributeEnd restores the transform. */
  s = parse_ok("WorldBegin\nAttributeBegin\nTransform [1 0 0 0  0 1 0 0  0 0 1 0  4 5 6 1]\n"
               "Shape \"sphere\" \"float radius\" 2\nAttributeEnd\nShape \"sphere\"\n");
  ck_assert_uint_eq(s->nquads, 2);
  ck_assert_double_eq(s->quads[0].world_from_object[3], 4);
  ck_assert_double_eq(s->quads[0].world_from_object[7], 5);
  ck_assert_double_eq(s->quads[0].world_from_object[11], 6);
  ck_assert_double_eq(s->quads[1].world_from_object[3], 0);
  ck_assert_double_eq(s->quads[0].radius, 2);
  ck_assert_double_eq(s->quads[1].radius, 1);
  rtf_scene_free(s);
}
END_TEST

START_TEST(materials_textures_lights) {
  rtf_scene *s = parse_ok(
      "WorldBegin\n"
      "Texture \"c\" \"spectrum\" \"checkerboard\" \"float uscale\" 4 \"float vscale\" 4\n"
      "   \"rgb tex1\" [1 0 0] \"rgb tex2\" [0 0 1]\n"
      "LightSource \"infinite\" \"rgb L\" [0.5 0.5 0.5]\n"
      "LightSource \"distant\" \"point3 from\" [0 0 0] \"point3 to\" [0 0 -1] \"float scale\" 2\n"
      "AttributeBegin\n"
      "AreaLightSource \"diffuse\" \"rgb L\" [3 3 3] \"bool twosided\" true\n"
      "Material \"diffuse\" \"texture reflectance\" \"c\"\n"
      "Shape \"bilinearmesh\" \"point3 P\" [0 0 0 1 0 0 0 1 0 1 1 0]\n"
      "AttributeEnd\n"
      "Shape \"disk\" \"float radius\" 3 \"float height\" 1\n");
  ck_assert_uint_eq(s->ntris, 2);
  ck_assert_uint_eq(s->nemissive, 2);
  ck_assert(s->has_infinite);
  ck_assert_float_eq(s->infinite_L[0], 0.5f);
  ck_assert_uint_eq(s->ndistant, 1);
  ck_assert_double_eq(s->distant[0].w[2], 1); /* toward the light: from - to */
  ck_assert_float_eq(s->distant[0].L[1], 2.0f);
  /* The patch (0,0,0) (1,0,0) (0,1,0) (1,1,0): normal +z as (p10-p00) x (p01-p00). */
  ck_assert_double_eq_tol(s->tris[0].ng[2], 1, 1e-12);
  ck_assert_double_eq_tol(s->tris[1].ng[2], 1, 1e-12);
  float rgb[3];
  double uv[2] = {0.1, 0.1}; /* 0.4, 0.4 -> cell (0,0): tex1 */
  rtf_scene_reflectance(s, s->prims[0].material, uv, rgb);
  ck_assert_float_eq(rgb[0], 1.0f);
  uv[0] = 0.3; /* 1.2, 0.4 -> cell (1,0): tex2 */
  rtf_scene_reflectance(s, s->prims[0].material, uv, rgb);
  ck_assert_float_eq(rgb[2], 1.0f);
  ck_assert_int_eq(s->prims[2].emitter, -1); /* the disk is outside the block */
  ck_assert_int_eq(s->prims[2].material, 0);
  rtf_scene_free(s);
}
END_TEST

START_TEST(errors_name_file_line_directive) {
  parse_fails("WorldBegin\n\nShape \"cone\"\n", RTF_EUNSUPPORTED, "t.pbrt:3: Shape: shape \"cone\"");
  parse_fails("WorldBegin\nShape \"sphere\" \"float radius\" 1\n  \"float radiuss\" 2\n",
              RTF_EUNSUPPORTED, "t.pbrt:3: Shape: parameter \"float radiuss\"");
  parse_fails("WorldBegin\nObjectBegin \"x\"\n", RTF_EUNSUPPORTED, "t.pbrt:2: ObjectBegin");
  parse_fails("Shape \"sphere\"\nWorldBegin\n", RTF_EPARSE, "t.pbrt:1: Shape: must come after WorldBegin");
  parse_fails("WorldBegin\nCamera \"perspective\"\n", RTF_EPARSE, "t.pbrt:2: Camera: must come before");
  parse_fails("WorldBegin\nAttributeEnd\n", RTF_EPARSE, "t.pbrt:2: AttributeEnd");
  parse_fails("WorldBegin\nAttributeBegin\n", RTF_EPARSE, "inside an AttributeBegin");
  parse_fails("Camera \"orthographic\"\nWorldBegin\n", RTF_EUNSUPPORTED, "t.pbrt:1: Camera");
  parse_fails("Film \"rgb\" \"integer xresolution\" 1.5\nWorldBegin", RTF_EPARSE, "not an integer");
  parse_fails("WorldBegin\nTranslate 1 2\n", RTF_EPARSE, "t.pbrt:2: Translate: needs 3 numbers");
  parse_fails("WorldBegin\nShape \"sphere\" \"float radius\" [ 1\n", RTF_EPARSE, "missing ']'");
  parse_fails("WorldBegin\nMaterial \"diffuse\" \"texture reflectance\" \"nope\"\n", RTF_EPARSE,
              "no texture named \"nope\"");
  parse_fails("WorldBegin\nShape \"trianglemesh\" \"point3 P\" [0 0 0 1 0 0 0 1 0] \"integer indices\" [0 1 3]\n",
              RTF_EPARSE, "index 3");
  parse_fails("WorldBegin\nShape \"bilinearmesh\" \"point3 P\" [0 0 0 1 0 0 0 1 0 1 1 1]\n",
              RTF_EUNSUPPORTED, "not planar");
  parse_fails("WorldBegin\nLightSource \"infinite\" \"spectrum L\" [400 1 700 1]\n", RTF_EUNSUPPORTED,
              "spectrum");
  parse_fails("Camera \"realistic\"\nWorldBegin\n", RTF_EPARSE, "lensfile");
  parse_fails("WorldBegin\nShape \"sphere\" \"string radius\" \"x\"\n", RTF_EUNSUPPORTED,
              "\"string radius\"");
  parse_fails("", RTF_EPARSE, "no WorldBegin");
  parse_fails("WorldBegin\n\"oops\"\n", RTF_EPARSE, "t.pbrt:2: expected a directive");
  parse_fails("WorldBegin\nShape \"sphere\" \"float radius\" \"1\n", RTF_EPARSE, "unterminated");
}
END_TEST

START_TEST(include_resolves_and_reports_its_file) {
  char dir[] = "/tmp/rtf-scene-XXXXXX";
  ck_assert_ptr_nonnull(mkdtemp(dir));
  char a[128], b[128];
  snprintf(a, sizeof a, "%s/main.pbrt", dir);
  snprintf(b, sizeof b, "%s/geo.pbrt", dir);
  FILE *f = fopen(b, "w");
  fputs("Shape \"sphere\"\n\nShape \"torus\"\n", f);
  fclose(f);
  f = fopen(a, "w");
  fputs("WorldBegin\nInclude \"geo.pbrt\"\n", f);
  fclose(f);
  rtf_scene *s;
  rtf_error e;
  ck_assert_int_eq(rtf_scene_load(a, &s, &e), RTF_EUNSUPPORTED);
  ck_assert_msg(strstr(e.msg, "geo.pbrt:3: Shape") != NULL, "%s", e.msg);
  f = fopen(b, "w");
  fputs("Shape \"sphere\"\n", f);
  fclose(f);
  ck_assert_int_eq(rtf_scene_load(a, &s, &e), RTF_OK);
  ck_assert_uint_eq(s->nquads, 1);
  rtf_scene_free(s);
  f = fopen(a, "w");
  fputs("WorldBegin\nInclude \"none.pbrt\"\n", f);
  fclose(f);
  ck_assert_int_eq(rtf_scene_load(a, &s, &e), RTF_EIO);
  ck_assert_msg(strstr(e.msg, "main.pbrt:2: Include") != NULL, "%s", e.msg);
  unlink(a);
  unlink(b);
  rmdir(dir);
}
END_TEST

/* Brute-force nearest hit: every primitive in turn, through a one-prim view
 * of the scene is not available, so compare the BVH against the analytic
 * answer on a grid of spheres instead. */
START_TEST(bvh_matches_analytic_spheres) {
  char buf[65536];
  size_t n = 0;
  n += (size_t)snprintf(buf + n, sizeof buf - n, "WorldBegin\n");
  for (int i = 0; i < 10; i++)
    for (int j = 0; j < 10; j++)
      n += (size_t)snprintf(buf + n, sizeof buf - n,
                            "AttributeBegin Translate %d %d %d Shape \"sphere\" \"float radius\" 0.3 AttributeEnd\n",
                            i, j, (i * 7 + j * 3) % 5);
  rtf_scene *s = parse_ok(buf);
  rtf_rng g;
  rtf_rng_seed(&g, 5, 0);
  for (int k = 0; k < 2000; k++) {
    double o[3] = {rtf_rng_uniform(&g) * 9, rtf_rng_uniform(&g) * 9, -10};
    double d[3] = {0, 0, 1};
    rtf_hit h;
    int hit = rtf_scene_intersect(s, o, d, 1e-9, INFINITY, &h);
    /* analytic: the nearest sphere centre within 0.3 in x, y */
    double best = INFINITY;
    for (int i = 0; i < 10; i++)
      for (int j = 0; j < 10; j++) {
        double dx = o[0] - i, dy = o[1] - j, r2 = 0.09 - dx * dx - dy * dy;
        if (r2 < 0) continue;
        double t = (i * 7 + j * 3) % 5 + 10 - sqrt(r2);
        if (t < best) best = t;
      }
    ck_assert_int_eq(hit, isfinite(best));
    if (hit) {
      ck_assert_double_eq_tol(h.t, best, 1e-9);
      double len = sqrt(h.ng[0] * h.ng[0] + h.ng[1] * h.ng[1] + h.ng[2] * h.ng[2]);
      ck_assert_double_eq_tol(len, 1, 1e-12);
      ck_assert(h.ng[2] < 0); /* outward, facing the ray */
    }
    ck_assert_int_eq(rtf_scene_occluded(s, o, d, 1e-9, INFINITY), hit);
  }
  rtf_scene_free(s);
}
END_TEST

/* A unit sphere tessellated into 2 * 120 * 240 = 57,600 triangles: rays from
 * outside hit it where the analytic sphere says, to within the tessellation's
 * sag (1 - cos(pi / 240) = 8.6e-5), so the BVH handles big meshes correctly. */
START_TEST(big_mesh_matches_sphere) {
  enum { NT = 120, NP = 240 };
  size_t nv = (NT + 1) * (NP + 1), nf = 2 * NT * NP;
  size_t cap = 64 + nv * 3 * 24 + nf * 3 * 8;
  char *buf = malloc(cap);
  size_t n = (size_t)snprintf(buf, cap, "WorldBegin\nShape \"trianglemesh\" \"point3 P\" [");
  for (int i = 0; i <= NT; i++)
    for (int j = 0; j <= NP; j++) {
      double th = M_PI * i / NT, ph = 2 * M_PI * j / NP;
      n += (size_t)snprintf(buf + n, cap - n, "%.12g %.12g %.12g ", sin(th) * cos(ph), sin(th) * sin(ph), cos(th));
    }
  n += (size_t)snprintf(buf + n, cap - n, "] \"integer indices\" [");
  for (int i = 0; i < NT; i++)
    for (int j = 0; j < NP; j++) {
      int a = i * (NP + 1) + j, b = a + 1, c = a + NP + 1, d = c + 1;
      n += (size_t)snprintf(buf + n, cap - n, "%d %d %d %d %d %d ", a, c, b, b, c, d);
    }
  n += (size_t)snprintf(buf + n, cap - n, "]\n");
  ck_assert_uint_lt(n, cap);
  rtf_scene *s = parse_ok(buf);
  free(buf);
  ck_assert_uint_ge(s->ntris, nf - 2 * NP); /* the poles' degenerate triangles are dropped */
  rtf_rng g;
  rtf_rng_seed(&g, 11, 0);
  int hits = 0;
  for (int k = 0; k < 5000; k++) {
    double o[3] = {2 * rtf_rng_uniform(&g) - 1, 2 * rtf_rng_uniform(&g) - 1, -3}, d[3] = {0, 0, 1};
    rtf_hit h;
    double r2 = o[0] * o[0] + o[1] * o[1];
    int hit = rtf_scene_intersect(s, o, d, 0, INFINITY, &h);
    if (r2 < 0.999) ck_assert(hit);
    if (r2 > 1.0) ck_assert(!hit);
    if (hit && r2 < 0.99) {
      hits++;
      ck_assert_double_eq_tol(h.t, 3 - sqrt(1 - r2), 2e-4 / sqrt(1 - r2));
    }
  }
  ck_assert_int_gt(hits, 3000);
  rtf_scene_free(s);
}
END_TEST

START_TEST(allocation_failures_are_clean) {
  const char *text =
      "Film \"rgb\" \"integer xresolution\" 8 \"integer yresolution\" 8\nWorldBegin\n"
      "Texture \"c\" \"spectrum\" \"checkerboard\"\nMaterial \"diffuse\" \"texture reflectance\" \"c\"\n"
      "AttributeBegin AreaLightSource \"diffuse\" Shape \"sphere\" AttributeEnd\n"
      "Shape \"trianglemesh\" \"point3 P\" [0 0 0 1 0 0 0 1 0] \"integer indices\" [0 1 2]\n";
  for (long n = 0; n < 200; n++) {
    rtf_scene *s;
    rtf_error e;
    rtf_error_clear(&e);
    rtf_alloc_fail_after(n);
    int st = rtf_scene_parse(text, strlen(text), "t.pbrt", &s, &e);
    long made = rtf_alloc_fail_after(-1);
    if (st == RTF_OK) {
      /* Success is only right if allocation n was never reached: `made`
       * counts the attempts, the failed one included. A parser that dropped
       * a failed allocation and went on would succeed past it. */
      ck_assert_msg(made <= n, "N=%ld: succeeded although allocation %ld failed (%ld made)", n, n, made);
      ck_assert_msg(n > 0, "a scene parse that allocates nothing");
      rtf_scene_free(s);
      return;
    }
    ck_assert_msg(st == RTF_ENOMEM, "N=%ld: status %s (%s), wanted RTF_ENOMEM", n, rtf_strerror(st), e.msg);
    ck_assert_msg(strlen(e.msg) > 0, "N=%ld: RTF_ENOMEM without a message", n);
    ck_assert_ptr_null(s);
    /* The same failure with no rtf_error gives the same status. */
    rtf_alloc_fail_after(n);
    st = rtf_scene_parse(text, strlen(text), "t.pbrt", &s, NULL);
    rtf_alloc_fail_after(-1);
    ck_assert_msg(st == RTF_ENOMEM && !s, "N=%ld, NULL rtf_error: status %s", n, rtf_strerror(st));
  }
  ck_abort_msg("never succeeded in 200 allocations");
}
END_TEST

int main(void) {
  Suite *s = suite_create("scene");
  TCase *tc = tcase_create("scene");
  tcase_set_timeout(tc, 60); /* generous: machines running many builds at once */
  tcase_add_test(tc, defaults_and_settings);
  tcase_add_test(tc, lookat_and_transforms);
  tcase_add_test(tc, materials_textures_lights);
  tcase_add_test(tc, errors_name_file_line_directive);
  tcase_add_test(tc, include_resolves_and_reports_its_file);
  tcase_add_test(tc, bvh_matches_analytic_spheres);
  tcase_add_test(tc, big_mesh_matches_sphere);
  tcase_add_test(tc, allocation_failures_are_clean);
  suite_add_tcase(s, tc);
  return tcheck_run(s);
}
