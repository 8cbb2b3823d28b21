/* render.h: the built-in path tracer: Lambertian surfaces, next-event
 * estimation toward area and distant lights, uniform infinite light reached by
 * cosine-sampled bounces, OpenMP over tiles. Every pixel draws from its own
 * random stream (seed, pixel index), so the image is the same for any thread
 * count. The renderer never prints: progress goes to a callback. rtf_render
 * only reads the scene and camera, so several renders may run at once. Pixels
 * are filtered with a one-pixel box (pbrt-v4's default is a Gaussian of radius
 * 1.5: pictures are a little sharper here, with the same mean).
 *
 * This header also gathers the tracer area's other headers (scene, camera,
 * image, edge-spread function). */
#ifndef RTF_RENDER_H
#define RTF_RENDER_H

#include <stddef.h>
#include <stdint.h>
#include "camera.h"
#include "error.h"
#include "esf.h"
#include "image.h"
#include "rng.h"
#include "scene.h"

/* Called after each finished tile (from one thread at a time) with the number
 * of pixels done and the total; return nonzero to stop the render early
 * (rtf_render then returns RTF_EINVAL, "cancelled"). */
typedef int (*rtf_render_progress)(void *user, size_t done, size_t total);

typedef struct rtf_render_opts {
  size_t spp;                  /* samples per pixel; 0: the scene's */
  int maxdepth;                /* < 0: the scene's */
  uint64_t seed;
  int threads;                 /* 0: OpenMP's default */
  size_t tile;                 /* tile side in pixels; 0: 16 */
  rtf_render_progress progress;
  void *progress_user;
} rtf_render_opts;

/* Defaults: spp and maxdepth from the scene, seed 1, all threads. */
void rtf_render_opts_default(rtf_render_opts *o);

/* Render the scene's film crop window through `cam` (whose film must have the
 * scene's full resolution). *img gets a new linear RGB image of the crop size;
 * pixel values are radiance times the camera weight, averaged over samples
 * with a one-pixel box filter. Errors: RTF_EINVAL, RTF_ENOMEM. */
int rtf_render(const rtf_scene *s, const rtf_camera *cam, const rtf_render_opts *o,
               rtf_image **img, rtf_error *err);

/* Radiance along one world-space ray (for tests and experiments): `g` is the
 * caller's generator. */
void rtf_render_radiance(const rtf_scene *s, const double o[3], const double d[3], int maxdepth,
                         rtf_rng *g, float rgb[3]);

#endif
