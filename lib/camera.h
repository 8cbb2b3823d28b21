/* camera.h: cameras of the built-in renderer, one small interface: given a
 * point on the film (raster coordinates of the full film) and two uniform
 * numbers, produce a world-space ray and its weight. A pinhole (pbrt-v4's
 * "perspective", weight 1) and a lens camera over any rtf_mapper: the exact
 * lens (rtf_tracer_mapper) or an RTF model's mapper. A camera is read-only once
 * built and safe to share between threads; making rays allocates nothing.
 *
 * To plug in a new lens model: fill an rtf_mapper (mapper.h) and pass it to
 * rtf_camera_new_lens; nothing else in the renderer needs to know about it. */
#ifndef RTF_CAMERA_H
#define RTF_CAMERA_H

#include <stddef.h>
#include "error.h"
#include "mapper.h"

typedef struct rtf_camera rtf_camera;

/* Bounds of the rays that pass a mapper, per film radius, on the mapper's
 * aperture plane (z = aperture_z). Built by probing the mapper on a grid, as
 * pbrt-v4 bounds its exit pupil, so that sampling wastes few rays. */
typedef struct rtf_pupil rtf_pupil;

typedef struct rtf_pupil_opts {
  size_t nradii;     /* film-radius intervals (default 64) */
  size_t grid;       /* probe grid per side on the aperture plane (default 64) */
  size_t probes;     /* film radii probed per interval (default 3) */
} rtf_pupil_opts;

/* Probe `m` from film points at radii 0..max_film_radius_mm on the film at
 * z = -film_distance_mm. opts may be NULL (defaults). The mapper must outlive
 * the pupil. Errors: RTF_EINVAL, RTF_ENOMEM. */
int rtf_pupil_new(const rtf_mapper *m, double film_distance_mm, double max_film_radius_mm,
                  const rtf_pupil_opts *opts, rtf_pupil **p, rtf_error *err);
/* Free pupil bounds; NULL is a no-op. */
void rtf_pupil_free(rtf_pupil *p);

/* Sample a point q (lens coordinates) on the aperture plane for the film point
 * (fx, fy) from two uniform numbers; returns the area (mm^2) of the region
 * sampled uniformly, 0 when no ray from that film point passes. */
double rtf_pupil_sample(const rtf_pupil *p, double fx, double fy, double u, double v, double q[3]);

/* Film geometry shared by every camera: full resolution and physical
 * diagonal (mm) as pbrt-v4's film "rgb". */
typedef struct rtf_camera_film {
  size_t xres, yres;
  double diagonal_mm;
} rtf_camera_film;

/* pbrt-v4's perspective camera: fov (degrees) spans the shorter image axis. */
int rtf_camera_new_perspective(const double world_from_camera[16], double fov_deg,
                               const rtf_camera_film *film, rtf_camera **cam, rtf_error *err);

typedef struct rtf_lens_camera_opts {
  double film_distance_mm;    /* film to the sensor-side vertex */
  double units_per_mm;        /* scene units per lens millimetre (0.001 for metres) */
  rtf_pupil_opts pupil;       /* zeros: defaults */
} rtf_lens_camera_opts;

/* A camera looking through `m`: film points sampled on the film, directions
 * toward the pupil bounds, ray weight cos^4(theta) A / D^2 as pbrt-v4's
 * realistic camera (A the area sampled, D its distance from the film along
 * the axis). Camera space has its origin at the film centre and looks down +z;
 * the film image is inverted by the lens, so the picture comes out upright.
 * The mapper must outlive the camera. */
int rtf_camera_new_lens(const double world_from_camera[16], const rtf_mapper *m,
                        const rtf_camera_film *film, const rtf_lens_camera_opts *opts,
                        rtf_camera **cam, rtf_error *err);
/* Give a lens camera the same mapping for batches of rays
 * (rtf_model_mapper_batch, rtf_tracer_mapper_batch), for rtf_camera_rays and
 * so for rtf_render; without one it maps ray by ray through its mapper. b is
 * copied, its ctx must outlive the camera; set it before sharing the camera
 * between threads. Errors: RTF_EINVAL (not a lens camera, no function). */
int rtf_camera_set_batch(rtf_camera *cam, const rtf_mapper_batch *b, rtf_error *err);
/* Free a camera (not its mapper); NULL is a no-op. */
void rtf_camera_free(rtf_camera *cam);

/* Film distance (film to sensor-side vertex, mm) that focuses an exact lens
 * on an object `focus_mm` in front of the film, as pbrt-v4's realistic camera
 * reads focusdistance (from the film, not from the lens): the object lies
 * focus - film - thickness from the scene-side vertex, settled by fixed-point
 * steps over rtf_lens_focus. Errors: RTF_EINVAL (object inside the lens). */
/* n camera rays at once (n up to RTF_MAPPER_BATCH): raster[2 i], raster[2 i
 * + 1] and u[2 i], u[2 i + 1] as rtf_camera_ray takes them, o[3 i], d[3 i]
 * and w[i] what it gives. A lens camera built with a batch mapper maps them
 * in one batch (the same rays as rtf_camera_ray up to the batch mapper's
 * rounding); otherwise one by one. ws holds rtf_camera_workspace(cam)
 * doubles. */
size_t rtf_camera_workspace(const rtf_camera *cam);
void rtf_camera_rays(const rtf_camera *cam, size_t n, const double *raster, const double *u,
                     double *o, double *d, double *w, double *ws);

int rtf_camera_focus_lens(const rtf_lens *lens, double wavelength_nm, double focus_mm,
                          double *film_mm, rtf_error *err);

/* Generate a ray for raster position (x, y) of the full film (pixels, y down)
 * with lens sample u[2] in [0,1)^2. Returns the weight (0: no ray, e.g.
 * vignetted); o and d get the world-space origin and unit direction. */
double rtf_camera_ray(const rtf_camera *cam, const double raster[2], const double u[2],
                      double o[3], double d[3]);

#endif
