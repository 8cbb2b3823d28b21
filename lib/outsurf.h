/* outsurf.h: where a model's output rays should end. On a plane, a ray that
 * leaves the lens at angle theta lands tan(theta) times its distance from the
 * plane off its exit point, and dz = sqrt(1 - dx^2 - dy^2) amplifies errors
 * in dx, dy by 1 / cos(theta): near grazing both blow up, and a fisheye or the
 * 200-degree lens fitted there lands rays centimetres off. This module picks
 * a surface the rays cross steeply, for a lens (before tracing) or for a data
 * set (black-box: from its rays alone), and says which and why. Plain data
 * and pure functions: safe from any thread.
 *
 * The rule, the same for every caller: when the widest passing ray of the
 * data leaves at more than RTF_OUTSURF_WIDE_DEG from the axis, a plane is
 * not used.
 *   - With the lens at hand (rtf sweep, rtf choose, rtf trace): the rays end
 *     on the scene-side lens surface itself (RTF_RAYDATA_FRONT), where they
 *     physically leave the glass.
 *   - With only a data set on a plane (rtf fit of a Zemax dump): its rays are
 *     carried as straight lines in air back to a sphere about the entrance
 *     pupil the data show (the axis crossing of the chief rays), which every
 *     ray line crosses steeply; nothing is read from a lens.
 * Data already on a sphere or on the front surface are kept. */
#ifndef RTF_OUTSURF_H
#define RTF_OUTSURF_H

#include "error.h"
#include "lens.h"
#include "raydata.h"

/* 60 degrees: the shipped lenses of ordinary field (exit angles 15 to 45
 * degrees) keep their plane; the fisheye (77) and the 200-degree lens (85)
 * do not. On a plane the position error grows as 1 / cos^2(theta) of the
 * direction error: 4x at 60 degrees, 20x at 77. */
#define RTF_OUTSURF_WIDE_DEG 60.0

typedef struct rtf_outsurf_choice {
  rtf_raydata_surface kind;   /* the surface to use */
  double sphere_radius_mm;    /* RTF_RAYDATA_SPHERE: radius and centre (output */
  double sphere_centre_mm;    /*   frame: from the scene-side vertex), else NAN */
  double max_angle_deg;       /* widest passing ray's angle to the axis */
  double pupil_mm;            /* chief-ray axis crossing (output frame), NAN if
                                 no chief ray is inclined enough to show it */
  int changed;                /* 1: not the surface the caller started from */
  char reason[200];           /* one line for people: what was chosen and why */
} rtf_outsurf_choice;

/* Judge a data set: the widest exit angle, and for wide data on a plane the
 * sphere to carry its rays to (centre: the mean axis crossing of the chief
 * rays that leave at more than 5 degrees; radius: twice the larger of the
 * centre's distance to the scene-side vertex and the largest distance of any
 * ray line from the centre, so that every line crosses it at 60 degrees or
 * more from tangency). Errors: RTF_EINVAL (no passing ray). */
int rtf_outsurf_for_data(const rtf_raydata *rd, rtf_outsurf_choice *c, rtf_error *err);

/* The data set on the chosen surface: a copy of rd, with every passing ray's
 * output moved along its line to the sphere (the crossing farther along the
 * ray) when c->kind is a sphere and rd's is a plane; otherwise a plain copy.
 * Metadata (output kind, sphere) updated. *out is the caller's (free with
 * rtf_raydata_free). Errors: RTF_EINVAL (a ray line that misses the sphere,
 * or a choice this data set cannot take: front from plane data), RTF_ENOMEM. */
int rtf_outsurf_apply(const rtf_raydata *rd, const rtf_outsurf_choice *c, rtf_raydata **out,
                      rtf_error *err);

/* Choose for a lens before tracing plan (the caller's plan when the user gave
 * no surface): a coarse data set traced to the front surface (11 heights,
 * 6 rings, the plan's input plane and height) gives the widest exit angle;
 * wide: plan->output becomes RTF_RAYDATA_FRONT, else plan is left alone.
 * Errors: those of rtf_tracer_new and rtf_raydata_generate. */
int rtf_outsurf_for_lens(const rtf_lens *lens, double wavelength_nm, rtf_raydata_plan *plan,
                         rtf_outsurf_choice *c, rtf_error *err);

/* Name of a surface kind: "plane", "sphere", "front". */
const char *rtf_outsurf_name(rtf_raydata_surface kind);

#endif
