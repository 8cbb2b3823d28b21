/* lens.h: lens prescriptions (ISET lens JSON, pbrt "realistic" .dat), paraxial
 * analysis and focusing. A loaded rtf_lens is immutable and safe to share
 * between threads.
 *
 * Conventions: surfaces are kept in file order, scene -> sensor. Positions on
 * the optical axis are measured from the sensor-side vertex (the last surface
 * in the file), positive toward the scene, in mm. */
#ifndef RTF_LENS_H
#define RTF_LENS_H

#include <stddef.h>
#include "asphere.h"
#include "error.h"

/* Radii at or beyond this magnitude mean a flat surface (the files use 1e5, 1e6). */
#define RTF_LENS_FLAT_RADIUS 1e5
/* The wavelength the files' indices are given at (the paper's RTFs say 550 nm). */
#define RTF_LENS_REF_WAVELENGTH_NM 550.0

typedef struct rtf_surface {
  double radius;        /* mm as in the file (0 for the stop; >= 1e5 flat) */
  double curvature;     /* 1/radius; 0 for flat surfaces and the stop */
  double thickness;     /* mm from this vertex to the next one toward the sensor */
  double ior;           /* index after this surface (toward the sensor) at 550 nm;
                           the stop's 0 in a file is resolved to the medium before */
  double abbe;          /* Abbe number of that medium; 0 = no dispersion */
  double semi_aperture; /* mm */
  double z;             /* vertex position: from the sensor-side vertex toward the scene */
  int is_stop;
  /* Even asphere (Zemax EVENASPH, asphere.h), sag positive toward the sensor
   * as the radius: conic constant k and asph[i], the coefficient of r^(2i+2)
   * in mm^-(2i+1). All zero for a sphere; the stop cannot be aspheric. */
  double conic;
  double asph[RTF_ASPHERE_MAX_TERMS];
  /* Odd asphere (Zemax ODDASPH, asphere.h): odd[j], the coefficient of
   * r^(j+1) in mm^-j, added to the same sag; odd[0] (a cone at the vertex)
   * must be zero. ISET JSON key "odd_aspheric". */
  double odd[RTF_ASPHERE_MAX_ODD];
} rtf_surface;

/* Nonzero when the surface has a conic constant or an aspheric term (even or odd). */
int rtf_surface_is_aspheric(const rtf_surface *s);
/* Paraxial curvature (1/mm, file sign): the base curvature plus 2 asph[0]
 * plus 2 odd[1] (the r^2 terms). */
double rtf_surface_paraxial_curvature(const rtf_surface *s);
/* The surface as an rtf_asphere in file orientation (sag toward the sensor). */
void rtf_surface_asphere(const rtf_surface *s, rtf_asphere *a);

typedef struct rtf_lens {
  char *name;           /* from the file, or its base name */
  char *description;
  char *path;           /* where it was loaded from (NULL if parsed from memory) */
  size_t nsurf;
  rtf_surface *surf;    /* file order: scene -> sensor */
  size_t stop;          /* index of the aperture stop in file order */
  double image_distance;/* the file's last thickness: sensor-side vertex to its image plane */
  double thickness;     /* scene-side vertex to sensor-side vertex, mm */
  /* What the reader saw but did not use (unknown keys), as messages naming
   * the file and the key; rtf_lens_warnings returns them first. */
  size_t nread_warnings;
  char (*read_warnings)[RTF_ERROR_MSG_MAX];
} rtf_lens;

/* Load a lens from a path, or from a short name (e.g. "dgauss28deg") looked up
 * as NAME, NAME.json, NAME.dat in ./lenses, $RTF_LENS_PATH (colon separated)
 * and the installed data folder. Format by content: JSON if the first
 * non-blank byte is '{', else pbrt .dat. */
int rtf_lens_load(const char *name_or_path, rtf_lens **lens, rtf_error *err);
/* Resolve a short name to a path as rtf_lens_load does; caller frees *path
 * with rtf_free. */
int rtf_lens_resolve(const char *name_or_path, char **path, rtf_error *err);
/* Parse from memory; `source` names the text in messages (file name). */
int rtf_lens_parse_json(const char *text, size_t len, const char *source, rtf_lens **lens,
                        rtf_error *err);
int rtf_lens_parse_dat(const char *text, size_t len, const char *source, rtf_lens **lens,
                       rtf_error *err);
/* Zemax sequential lens file (.zmx, UTF-8 or UTF-16, lens units mm): see zmx.h. */
int rtf_lens_parse_zmx(const char *text, size_t len, const char *source, rtf_lens **lens,
                       rtf_error *err);
/* Write ISET lens JSON atomically (with the asphere keys "conic" and
 * "aspheric" where a surface has them; numbers round-trip exactly). */
int rtf_lens_write_json(const rtf_lens *lens, const char *path, rtf_error *err);
/* Build from surfaces in file order (copied); validates like the parsers. */
int rtf_lens_new(const rtf_surface *surf, size_t n, const char *name, rtf_lens **lens,
                 rtf_error *err);
void rtf_lens_free(rtf_lens *lens);

/* Index of the medium after surface i (file order) at a wavelength: a two-term
 * Cauchy model n(l) = A + B / l^2 with n(550 nm) = the file's index and
 * n(486.1) - n(656.3) = (n - 1) / abbe; without an Abbe number, constant. */
double rtf_lens_ior(const rtf_lens *lens, size_t i, double wavelength_nm);
/* Index of the medium in front of surface i (toward the scene); 1 before surface 0. */
double rtf_lens_ior_before(const rtf_lens *lens, size_t i, double wavelength_nm);

typedef struct rtf_paraxial {
  double efl_mm;          /* effective focal length */
  double bfl_mm;          /* sensor-side vertex to rear focal point (positive behind the lens) */
  double ffl_mm;          /* scene-side vertex to front focal point (positive in front) */
  double fnumber;         /* efl / entrance-pupil diameter, object at infinity */
  double entrance_pupil_z_mm, entrance_pupil_diameter_mm; /* stop seen from the scene */
  double exit_pupil_z_mm, exit_pupil_diameter_mm;         /* stop seen from the sensor */
  double total_track_mm;  /* scene-side vertex to sensor-side vertex */
  size_t stop_surface;    /* 0-based, file order */
  double abcd[4];         /* system matrix scene-side vertex -> sensor-side vertex,
                             (height, reduced angle n*u), row major A B C D */
} rtf_paraxial;

/* Paraxial analysis by ABCD matrices at a wavelength. Fails with RTF_EINVAL for
 * an afocal lens (C = 0). */
int rtf_lens_paraxial(const rtf_lens *lens, double wavelength_nm, rtf_paraxial *p,
                      rtf_error *err);
/* Film distance (film to sensor-side vertex, mm) that focuses an object at
 * `object_distance_mm` from the scene-side vertex (INFINITY allowed). */
int rtf_lens_focus(const rtf_lens *lens, double wavelength_nm, double object_distance_mm,
                   double *film_distance_mm, rtf_error *err);

/* Warnings a prescription deserves but that do not stop its use: first what
 * its reader did not use (an unknown key, with the nearest known one: a typo
 * such as "abbe_number" for "abbe" is otherwise silently ignored), then two
 * neighbouring surfaces that cross inside both their semi-apertures (a lens
 * surface and the stop's plane: beyond the stop's opening). A meniscus whose
 * edge passes the next vertex plane is no fault and gets none. Writes up to
 * `max` messages of RTF_ERROR_MSG_MAX bytes into msgs; returns the count. */
size_t rtf_lens_warnings(const rtf_lens *lens, char (*msgs)[RTF_ERROR_MSG_MAX], size_t max);

#endif
