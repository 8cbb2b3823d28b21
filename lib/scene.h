/* scene.h: a documented subset of the pbrt-v4 scene format, parsed into an
 * immutable in-memory scene with a bounding volume hierarchy for ray queries.
 * A built scene is read-only and safe to share between threads.
 *
 * There is no pbrt-v4 here to test against: the subset follows pbrt-v4's file
 * format documentation and its source's meaning, and everything outside the
 * subset is an error naming file, line and directive (or parameter), never
 * silently ignored.
 *
 * Accepted:
 *   LookAt, Translate, Rotate (degrees), Scale, Transform and ConcatTransform
 *   (16 numbers, column-major as pbrt writes them), Identity, AttributeBegin /
 *   AttributeEnd (current transform, material and area light), WorldBegin,
 *   Include (path relative to the folder of the first file, as pbrt-v4);
 *   parameter types float, integer, string, bool, rgb, point2, point3 (point),
 *   vector3 (vector), normal (normal3), texture; single values or arrays [ ].
 *   Camera "perspective" (fov; lensradius 0 only), "realistic" (lensfile: lens
 *   JSON or .dat, aperturediameter mm, focusdistance), "raytransfer" (lensfile:
 *   RTF JSON, filmdistance). Film "rgb" (xresolution, yresolution, diagonal mm,
 *   cropwindow, filename: kept, rtf render writes where -o says). Sampler of any pbrt-v4 name (pixelsamples; stratified:
 *   xsamples, ysamples, jitter): all are drawn with independent random numbers,
 *   equal in expectation. Integrator "path" (maxdepth).
 *   Shape sphere (radius; full sphere only), disk (radius, height; full disk only),
 *   trianglemesh (indices, P, N, uv), bilinearmesh (indices, P, N, uv; planar
 *   patches only, drawn as two triangles). Material "diffuse" (reflectance rgb or
 *   texture). Texture "spectrum"/"float" "constant" (value) and "checkerboard"
 *   (dimension 2, uv mapping: uscale, vscale, udelta, vdelta; tex1, tex2 values
 *   or textures; point sampled, no filtering). LightSource "infinite" (uniform L,
 *   scale) and "distant" (L, from, to, scale). AreaLightSource "diffuse" (L,
 *   scale, twosided).
 *
 * Units and spaces: pbrt cameras look down +z of camera space (x right, y up in
 *   the image); LookAt builds camera-from-world as pbrt does. For the realistic
 *   and raytransfer cameras, scene units are metres: lens millimetres are
 *   divided by 1000, camera space has its origin at the centre of the film (so
 *   a LookAt eye is where the film is, the lens in front of it) and
 *   focusdistance / filmdistance are in metres (focusdistance measured from the
 *   film, as pbrt-v4's realistic camera focuses). Colour is RGB throughout: an
 *   emitter of L = (1, 1, 1) seen directly gives a pixel of 1 under the
 *   perspective camera (pbrt-v4 normalises illuminant spectra to that end). */
#ifndef RTF_SCENE_H
#define RTF_SCENE_H

#include <stddef.h>
#include <stdint.h>
#include "error.h"

typedef enum rtf_scene_camera_kind {
  RTF_SCENE_CAMERA_PERSPECTIVE = 0,
  RTF_SCENE_CAMERA_REALISTIC,
  RTF_SCENE_CAMERA_RAYTRANSFER
} rtf_scene_camera_kind;

typedef struct rtf_scene_camera {
  rtf_scene_camera_kind kind;
  double world_from_camera[16]; /* row-major 4x4 */
  double fov_deg;               /* perspective: field of view of the shorter image axis */
  char *lensfile;               /* realistic / raytransfer: path resolved against the scene folder */
  double aperture_diameter_mm;  /* realistic (pbrt-v4 default 1 mm) */
  double focus_distance_m;      /* realistic: from the film (pbrt-v4 default 10 m) */
  double film_distance_m;       /* raytransfer: film to the sensor-side vertex; 0 = not given */
  int declared;                 /* 0 when the file has no Camera (then perspective, fov 90) */
} rtf_scene_camera;

typedef struct rtf_scene_film {
  size_t xres, yres;            /* full resolution */
  double diagonal_mm;           /* physical film diagonal */
  size_t x0, x1, y0, y1;        /* crop window in pixels, [x0, x1) x [y0, y1) */
  char *filename;
} rtf_scene_film;

typedef struct rtf_scene_texture {
  int kind;                     /* 0 constant, 1 checkerboard */
  float value[3];               /* constant */
  float tex[2][3];              /* checkerboard values, used when ref[i] < 0 */
  int ref[2];                   /* checkerboard textures (index), or -1 */
  double uscale, vscale, udelta, vdelta;
} rtf_scene_texture;

typedef struct rtf_scene_material {
  float reflectance[3];
  int texture;                  /* index or -1 */
} rtf_scene_material;

typedef struct rtf_scene_emitter {
  float L[3];                   /* radiance (L times scale) */
  int twosided;
} rtf_scene_emitter;

enum { RTF_PRIM_TRIANGLE = 0, RTF_PRIM_SPHERE, RTF_PRIM_DISK };

typedef struct rtf_scene_triangle {
  double p[3][3];               /* world-space vertices */
  double n[3][3];               /* world-space shading normals (has_n) */
  double uv[3][2];
  double ng[3];                 /* unit geometric normal, oriented as pbrt-v4 orients it */
  double area;
  int has_n;
} rtf_scene_triangle;

/* A sphere (radius) or disk (radius, height) in its object space. */
typedef struct rtf_scene_quadric {
  double world_from_object[12]; /* row-major 3x4 */
  double object_from_world[12];
  double radius, height;
  double area_scale;            /* world area / object area (uniform scale squared), 0 if not uniform */
} rtf_scene_quadric;

typedef struct rtf_scene_prim {
  int kind;                     /* RTF_PRIM_* */
  uint32_t index;               /* into tris or quadrics */
  int32_t material;
  int32_t emitter;              /* index or -1 */
} rtf_scene_prim;

typedef struct rtf_scene_distant {
  double w[3];                  /* unit direction toward the light */
  float L[3];                   /* irradiance on a surface facing it */
} rtf_scene_distant;

typedef struct rtf_bvh rtf_bvh;

typedef struct rtf_scene {
  rtf_scene_camera camera;
  rtf_scene_film film;
  size_t spp;                   /* pixel samples */
  int maxdepth;                 /* path length, as pbrt-v4's path integrator */
  char *path;                   /* the main file */

  rtf_scene_triangle *tris;
  size_t ntris;
  rtf_scene_quadric *quads;
  size_t nquads;
  rtf_scene_prim *prims;
  size_t nprims;
  rtf_scene_material *mats;
  size_t nmats;
  rtf_scene_texture *texs;
  size_t ntexs;
  rtf_scene_emitter *emitters;
  size_t nemitters;
  rtf_scene_distant *distant;
  size_t ndistant;
  float infinite_L[3];          /* sum of the uniform infinite lights */
  int has_infinite;

  size_t *emissive;             /* prims that emit, with a CDF by power for light sampling */
  double *emissive_cdf;
  size_t nemissive;
  rtf_bvh *bvh;
  double bounds[2][3];
} rtf_scene;

/* Parse a scene file and build it. Errors: RTF_EIO (a file cannot be read),
 * RTF_EPARSE with "file:line: Directive: what is wrong", RTF_EUNSUPPORTED for
 * pbrt-v4 features outside the subset (same form), RTF_ENOMEM. */
int rtf_scene_load(const char *path, rtf_scene **scene, rtf_error *err);
/* Parse from memory: `source` names the text in messages and its folder is the
 * base of Include and lensfile paths (NULL: "<memory>", current folder). */
int rtf_scene_parse(const char *text, size_t len, const char *source, rtf_scene **scene,
                    rtf_error *err);
/* Free a scene and everything it owns; NULL is a no-op. */
void rtf_scene_free(rtf_scene *scene);

/* A ray hit. ng is the unit geometric normal as the shape orients it (not
 * flipped toward the ray), ns the shading normal on the same side. */
typedef struct rtf_hit {
  double t;
  double p[3];
  double ng[3], ns[3];
  double uv[2];
  size_t prim;
} rtf_hit;

/* Nearest hit along o + t d for t in (tmin, tmax); returns 1 and fills hit, or 0. */
int rtf_scene_intersect(const rtf_scene *s, const double o[3], const double d[3], double tmin,
                        double tmax, rtf_hit *hit);
/* Whether anything lies along o + t d for t in (tmin, tmax). */
int rtf_scene_occluded(const rtf_scene *s, const double o[3], const double d[3], double tmin,
                       double tmax);
/* Reflectance of a material at surface coordinates uv. */
void rtf_scene_reflectance(const rtf_scene *s, int material, const double uv[2], float rgb[3]);

#endif
