/* raydata.h: ray data sets, the only thing a fit may learn from: pairs of rays
 * on the input plane and on the output plane (or sphere) of a lens, with the
 * plan they were sampled on; read and written as the paper's Zemax-macro text
 * and as a compact binary file, and generated from the exact tracer.
 * A data set is plain data; nothing in it is shared, so one data set may be
 * read from many threads but written from one.
 *
 * Frames (mm, unit directions, z toward the scene as in trace.h):
 *   input rays  - z measured from the sensor-side lens vertex, so a ray on the
 *                 input plane has z = -planeoffsetinput;
 *   output rays - z measured from the scene-side lens vertex, so a ray on an
 *                 output plane has z = planeoffsetoutput (what the pbrt
 *                 raytransfer JSON calls output z).
 *
 * Invariants (rtf_raydata_check enforces them, every reader and
 * rtf_raydata_append keep them):
 *   - rays are grouped by field height: height[] starts at 0 and steps by 0 or
 *     1; all rays of one group share the input y, consecutive groups differ in
 *     it (so a text file, which only has y, gives the same groups back);
 *   - a passing ray has all twelve numbers finite;
 *   - a failed ray has a finite input position, all six outputs NaN, and its
 *     input direction finite when failed_have_input is set, NaN otherwise
 *     (Zemax dumps keep only "Count 0 y 0" of a vignetted ray);
 *   - a set with a plan (plan.heights > 0) holds every ray of it: plan.heights
 *     heights of rtf_raydata_plan_rays_per_height rays each, so a file cut
 *     short is refused rather than read as a smaller set. */
#ifndef RTF_RAYDATA_H
#define RTF_RAYDATA_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include "error.h"
#include "trace.h"

/* Where the output rays lie; numbers in rtf_raydata. */
typedef enum rtf_raydata_surface {
  RTF_RAYDATA_PLANE = 0,  /* plane z = planeoffsetoutput (output frame) */
  RTF_RAYDATA_SPHERE = 1, /* sphere radius sphere_radius_mm centred on the axis at
                             sphere_centre_mm (output frame) */
  RTF_RAYDATA_FRONT = 2   /* the scene-side lens surface itself */
} rtf_raydata_surface;

/* Progress report during generation: `done` of `total` steps are finished
 * (one step per field height to find its pupil, one to trace it). Called from
 * one thread at a time, never concurrently. */
typedef void (*rtf_raydata_progress)(void *user, size_t done, size_t total);

/* The sampling plan (paper section 4.2): `heights` field heights along +y on
 * the input plane, evenly from 0 to max_height_mm; at each a polar pupil grid
 * of the centre ray plus `rings` rings, ring k holding angle_factor * k rays.
 * Rays per height: 1 + angle_factor * rings * (rings + 1) / 2 (8371 for the
 * paper's 30 rings and factor 18, 426,921 rays over 51 heights). */
typedef struct rtf_raydata_plan {
  size_t heights;         /* number of field heights, >= 1 (default 51) */
  size_t rings;           /* pupil rings around the centre ray (default 30) */
  size_t angle_factor;    /* rays on ring k = angle_factor * k (default 18) */
  double max_height_mm;   /* largest field height; 0 = find the largest height at
                             which any ray passes (default 0) */
  double margin;          /* relative widening of each height's pupil disc beyond
                             the passing region found (default 0.05) */
  double input_offset_mm; /* planeoffsetinput: input plane this far in front of the
                             sensor-side vertex (toward the film), >= 0 (default 0) */
  /* Output surface, for the metadata of a generated set; generation traces to
   * the same surface (see rtf_raydata_generate). Default: plane, offset 0. */
  rtf_raydata_surface output;
  double output_offset_mm;  /* planeoffsetoutput (plane; recorded for all kinds) */
  double sphere_radius_mm;  /* sphere only, > 0 */
  double sphere_centre_mm;  /* sphere only: centre from the scene-side vertex */
  rtf_raydata_progress progress; /* optional */
  void *progress_user;
  /* Rays from a sensor only (default 0: the whole pupil of every height):
   * with film_radius_mm > 0, each height's pupil is searched among the rays
   * that come from the film disc of that radius (centred on the axis,
   * film_distance_mm behind the sensor-side vertex, beyond the input plane),
   * so the polar grid covers what such a sensor sends through the lens, with
   * the margin, and not the rays of film points beyond it. Every ray of the
   * grid is still traced and labelled by the lens. Rays steeper than any the
   * sensor sends may meet the lens where its map is singular (the Tessar's
   * pass beyond 31 degrees is bounded by total internal reflection at its
   * second element, where the exit angle turns with an infinite derivative),
   * which no polynomial follows. Recorded by both formats when set (the
   * text plan line's film_distance_mm and film_radius_mm, binary version 2);
   * a set without it is written as before. */
  double film_distance_mm;  /* film to the sensor-side vertex, > input_offset_mm */
  double film_radius_mm;    /* > 0: the sensor's half-diagonal; 0: no restriction */
} rtf_raydata_plan;

/* A ray data set, structure of arrays. Lengths are `n`; in.n == out.n == n.
 * Unknown metadata (a bare Zemax dump) is NaN for numbers, NULL for the name
 * and 0 for plan counts; a user fills it in before fitting. */
typedef struct rtf_raydata {
  size_t n;              /* rays */
  size_t cap;            /* allocated rays */
  rtf_raybatch in;       /* input rays: in.ox, in.oy, in.oz, in.dx, in.dy, in.dz */
  rtf_raybatch out;      /* output rays (NaN for failed rays) */
  uint8_t *pass;         /* 1 = the ray passes the lens, 0 = vignetted */
  uint32_t *height;      /* field-height index of each ray (see invariants) */
  size_t nheights;       /* number of height groups: height[n - 1] + 1, or 0 */
  int failed_have_input; /* failed rays keep their input direction */

  char *name;            /* lens name (rtf_malloc'ed) or NULL */
  double thickness_mm;   /* scene-side vertex to sensor-side vertex */
  double planeoffsetinput_mm, planeoffsetoutput_mm;
  rtf_raydata_surface output;
  double sphere_radius_mm, sphere_centre_mm; /* RTF_RAYDATA_SPHERE only, else NaN */
  double wavelength_nm;
  /* The plan the set was sampled on (heights, rings, angle_factor,
   * max_height_mm, margin); the geometry and callback fields are unused here. */
  rtf_raydata_plan plan;
} rtf_raydata;

/* Fill `plan` with the paper's defaults (above). */
void rtf_raydata_plan_default(rtf_raydata_plan *plan);
/* Rays one height of `plan` holds; 0 when the count overflows size_t. */
size_t rtf_raydata_plan_rays_per_height(const rtf_raydata_plan *plan);

/* An empty data set with room for `cap` rays and unknown metadata. Free with
 * rtf_raydata_free. Errors: RTF_ENOMEM. */
int rtf_raydata_new(size_t cap, rtf_raydata **rd, rtf_error *err);
void rtf_raydata_free(rtf_raydata *rd);
/* Grow the arrays to hold at least `cap` rays. Errors: RTF_ENOMEM (the set is
 * left as it was). */
int rtf_raydata_reserve(rtf_raydata *rd, size_t cap, rtf_error *err);
/* Set the lens name (copied; NULL clears). Errors: RTF_EINVAL for a name that
 * is empty, has blanks at an end, control characters or invalid UTF-8 (it
 * must fit one "# lens:" line and read back the same), RTF_ENOMEM. */
int rtf_raydata_set_name(rtf_raydata *rd, const char *name, rtf_error *err);

/* Append one ray: in = x y z dx dy dz (input frame); out = the six outputs,
 * or NULL for a failed ray (stored as NaN); `height` the field-height index,
 * which must equal the last ray's or be one more (0 for the first ray).
 * Errors: RTF_EINVAL when the ray would break an invariant (message says
 * which), RTF_ENOMEM. */
int rtf_raydata_append(rtf_raydata *rd, const double in[6], const double *out, size_t height,
                       rtf_error *err);

/* Check every invariant above and the metadata (wavelength > 0 or NaN, ...).
 * Errors: RTF_EINVAL naming the first offending ray. */
int rtf_raydata_check(const rtf_raydata *rd, rtf_error *err);

/* Rays of height group h are [*begin, *end) (binary search). Errors:
 * RTF_ERANGE when h >= nheights. */
int rtf_raydata_height_range(const rtf_raydata *rd, size_t h, size_t *begin, size_t *end,
                             rtf_error *err);
/* Number of passing rays. */
size_t rtf_raydata_count_pass(const rtf_raydata *rd);

/* --- Zemax-macro text format ---------------------------------------------
 * Optional "# key: value" lines (lens, thickness_mm, planeoffsetinput_mm,
 * planeoffsetoutput_mm, output, wavelength_nm, plan, failed_rays), then the
 * header "Count x y z dx dy dz x' y' z' dx' dy' dz' err", then one row per ray
 * separated by blanks or tabs: 14 fields for a passing ray, 13 for a failed
 * one (Count, x, y, z, dx, dy, dz, six NaN; a Zemax dump writes NaN for the
 * direction too). err = (dz' - dz'_chief) / dz'_chief, where the chief ray of
 * a height is its first ray (the pupil centre in the generator's order and
 * the macro's); NaN when that ray fails. Count and err are checked to be
 * numbers and recomputed on writing; nothing else is lost. Rays of one height
 * are consecutive rows with the same y. LF or CRLF line ends, ASCII/UTF-8
 * (an UTF-8 byte-order mark is skipped); UTF-16 and binary data are refused.
 * Numbers are read with strtod in the C locale. */

/* Parse `len` bytes of text (need not be NUL-terminated); `source` names it in
 * messages ("rays.txt:12: field 5 (dy): 'abc' is not a number"). Errors:
 * RTF_EPARSE (any malformed byte, line or field), RTF_ENOMEM. */
int rtf_raydata_parse_text(const char *text, size_t len, const char *source, rtf_raydata **rd,
                           rtf_error *err);
/* Write atomically (lib/fileio.h; "-" = stdout); numbers as %.17g, so reading
 * back gives the same doubles bit for bit. Errors: RTF_EINVAL (rtf_raydata_check
 * fails), RTF_EIO. */
int rtf_raydata_write_text(const rtf_raydata *rd, const char *path, rtf_error *err);
/* The same to an open stream (not atomic; the caller closes it). Errors:
 * RTF_EINVAL, RTF_EIO (the stream's error flag is set). */
int rtf_raydata_print_text(const rtf_raydata *rd, FILE *fp, rtf_error *err);

/* --- binary format --------------------------------------------------------
 * Little-endian: magic "RTFRAYS\0", u32 version (1, or 2 for a set of rays
 * from a film disc, whose header holds the plan's film distance and radius
 * too), u32 byte-order check 0x01020304, u64 rays, u64 height groups, the
 * metadata, u32 name length and the name, then the twelve double columns (in
 * x..dz, out x..dz), pass as u8 and height as u32, each column n long. See
 * raydata_bin.c for the offsets. */

/* Parse a binary image from memory. Errors: RTF_EPARSE (bad magic, version,
 * byte order, truncation, sizes that disagree with the counts, values that
 * break an invariant: message names the byte offset or ray), RTF_ENOMEM. */
int rtf_raydata_parse_bin(const void *data, size_t len, const char *source, rtf_raydata **rd,
                          rtf_error *err);
/* Write atomically. Errors: RTF_EINVAL (rtf_raydata_check fails), RTF_EIO. */
int rtf_raydata_write_bin(const rtf_raydata *rd, const char *path, rtf_error *err);
/* The same to an open stream. Errors: RTF_EINVAL, RTF_EIO. */
int rtf_raydata_print_bin(const rtf_raydata *rd, FILE *fp, rtf_error *err);

/* Read a file in either format, told apart by the binary magic. Errors:
 * RTF_EIO, RTF_EPARSE (messages start with the path), RTF_ENOMEM. */
int rtf_raydata_load(const char *path, rtf_raydata **rd, rtf_error *err);

/* --- generation ------------------------------------------------------------
 * Sample the exact lens on `plan`: field heights 0 .. max height along +y at
 * z = -input_offset_mm (0: the largest height at which any ray passes, found
 * by bisection), and at each a polar grid over an ellipse in the tangent
 * plane (dx/dz, dy/dz) that holds the whole passing region found there (its
 * boundary located by bisection from a passing seed in 128 directions, the
 * ellipse widened by plan->margin), so that rays just beyond the outermost ring
 * fail. Order within a height: the centre (0, cy) first (the chief ray of the
 * err column), then ring k = 1..rings at rho = k / rings with angle_factor * k
 * rays at theta_j = 2 pi j / (angle_factor * k), j = 0 along +x; the ray's
 * tangent is (a rho cos theta, cy + b rho sin theta). Traced to the plan's
 * output surface. The tracer supplies
 * the lens and the wavelength; its own output surface is not used (the
 * generator traces to the plan's, so that the metadata says what was done).
 * Heights are traced in parallel (OpenMP); the result does not depend on the
 * number of threads. Errors: RTF_EINVAL (bad plan; no axial ray passes),
 * RTF_ENOCONV (rays pass at every height tried), RTF_ENOMEM. */
int rtf_raydata_generate(const rtf_tracer *tr, const rtf_raydata_plan *plan, rtf_raydata **rd,
                         rtf_error *err);

#endif
