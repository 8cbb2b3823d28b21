/* dirparam.h: how a model's output direction is parametrised. pbrt-v4's
 * format fits dx and dy and recovers dz = sqrt(1 - dx^2 - dy^2) (or takes its
 * sign from a dz polynomial): near grazing angles an error e in dx, dy turns
 * the ray by about e / dz, 11x at 85 degrees. A projection of the unit sphere
 * to the plane that stays regular there fits better behaved functions and
 * gives back a unit vector exactly:
 *   stereographic  (u, v) = (dx, dy) / (1 + dz)      any direction but -z
 *   equal-area     (u, v) = (dx, dy) sqrt(2 / (1 + dz))  (Lambert azimuthal)
 * Both keep the symmetries of dx and dy (odd/even in input dx, odd total
 * degree), so the same parity term sets apply.
 *
 * In a model file the parametrised polynomials live under the `raytransfer`
 * key ("direction"), which pbrt-v4 ignores; the file's own outdx, outdy
 * (outdz) polynomials stay what pbrt-v4 reads: the direction fitted directly
 * on the same data (the nearest form pbrt-v4 reads), with the error that
 * costs recorded beside them. raytransfer evaluates the parametrised ones.
 * Plain functions and immutable data: safe from any thread. */
#ifndef RTF_DIRPARAM_H
#define RTF_DIRPARAM_H

#include <stddef.h>

#include "error.h"
#include "poly.h"

typedef enum rtf_dirparam {
  RTF_DIRPARAM_CARTESIAN = 0, /* dx, dy (dz) as pbrt-v4 reads them */
  RTF_DIRPARAM_STEREO,        /* stereographic from -z */
  RTF_DIRPARAM_EQUALAREA      /* Lambert azimuthal equal-area about +z */
} rtf_dirparam;

/* "cartesian", "stereographic", "equal-area"; NULL for an unknown value. */
const char *rtf_dirparam_name(int p);
/* The value named s (the names above); RTF_EINVAL naming s otherwise. */
int rtf_dirparam_parse(const char *s, int *p, rtf_error *err);

/* Unit direction -> (u, v). Cartesian: (dx, dy). */
void rtf_dirparam_project(int p, double dx, double dy, double dz, double *u, double *v);
/* (u, v) -> unit direction d. Returns 1, or 0 when (u, v) names no
 * direction (equal-area beyond u^2 + v^2 = 4; cartesian beyond the unit
 * disc, then d gets dz = sqrt(|1 - dx^2 - dy^2|)). */
int rtf_dirparam_unproject(int p, double u, double v, double d[3]);

/* The parametrised direction polynomials of a model, per wavelength (what
 * model.h's rtf_model.dir points to); immutable once built. */
typedef struct rtf_dirmodel rtf_dirmodel;
/* jansson's object type, as in raypass.h: callers of the JSON functions
 * include <jansson.h> themselves. */
struct json_t;

/* From a model file's extension object (its `raytransfer` key; NULL or no
 * "direction" key: *dm = NULL, the model is cartesian), for nwl wavelengths
 * whose wavelengths are wl_nm[]. Errors: RTF_EPARSE naming the JSON path
 * ("raytransfer.direction.polynomials[0].poly[1].termdx[3]: ..."), RTF_ENOMEM. */
int rtf_dirmodel_from_json(const struct json_t *ext, size_t nwl, const double *wl_nm, rtf_dirmodel **dm,
                           rtf_error *err);
/* From polynomials: polys[2 * i], polys[2 * i + 1] are u, v at wavelength i
 * (copied). Errors: RTF_EINVAL (cartesian), RTF_ENOMEM. */
int rtf_dirmodel_new(int param, size_t nwl, const rtf_poly *polys, rtf_dirmodel **dm,
                     rtf_error *err);
void rtf_dirmodel_free(rtf_dirmodel *dm);
int rtf_dirmodel_param(const rtf_dirmodel *dm);
/* The u, v polynomials of wavelength index wl (k = 0 u, 1 v). */
const rtf_poly *rtf_dirmodel_poly(const rtf_dirmodel *dm, size_t wl, int k);

/* The "direction" object for a model extension: parametrisation and the
 * polynomials (wavelengths wl_nm[]), to which callers add their measures.
 * NULL when out of memory. */
struct json_t *rtf_dirmodel_to_json(const rtf_dirmodel *dm, const double *wl_nm);

/* One ray, rotated frame: the unit direction d from inputs (y, dx, dy).
 * Returns 0 when the polynomials give no direction. */
int rtf_dirmodel_eval(const rtf_dirmodel *dm, size_t wl, double y, double dx, double dy, double d[3]);
/* n rays: u, v into ou, ov (n each), then the unit direction in place: ou,
 * ov become dx, dy and oz gets dz; ok[i] = 1.0 or 0.0 (no direction). */
void rtf_dirmodel_eval_batch(const rtf_dirmodel *dm, size_t wl, size_t n, const double *y,
                             const double *dx, const double *dy, double *ou, double *ov, double *oz,
                             double *ok);

#endif
