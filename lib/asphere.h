/* asphere.h: aspheric surfaces (the Zemax EVENASPH and ODDASPH forms): sag and slope,
 * the exact normal, and the ray intersection by Newton's method started from
 * the conic's closed-form root. Pure functions of plain data: safe from any
 * thread, no allocation.
 *
 * Local frame: z along the surface's axis measured from its vertex, r^2 = x^2 + y^2,
 *   z(r) = c r^2 / (1 + sqrt(1 - (1 + k) c^2 r^2)) + a[0] r^2 + a[1] r^4 + ... + a[7] r^16
 *          + b[0] r + b[1] r^2 + b[2] r^3 + ... + b[9] r^10
 * lengths in mm, c in 1/mm, a[i] (the coefficient of r^(2i+2)) in mm^-(2i+1),
 * b[j] (the coefficient of r^(j+1), Zemax ODDASPH's beta_(j+1)) in mm^-j.
 * A nonzero b[0] makes the vertex a cone (dz/d(r^2) infinite at r = 0); the
 * lens model refuses it (lens.c), these functions just report a non-finite slope.
 * The surface exists where 1 - (1 + k) c^2 r^2 >= 0 (its valid aperture). */
#ifndef RTF_ASPHERE_H
#define RTF_ASPHERE_H

/* Even polynomial terms: r^2 .. r^16, as Zemax EVENASPH parameters 1..8. */
#define RTF_ASPHERE_MAX_TERMS 8
/* Terms in r^1 .. r^10 of the odd (radial polynomial) form: Zemax ODDASPH has
 * beta_1 .. beta_8 as parameters 1..8; published phone lenses go to r^10. */
#define RTF_ASPHERE_MAX_ODD 10
/* Newton stops when the step along the (unit) ray is at most this (mm): a few
 * hundred ulps of a 10 mm coordinate, well below any optical tolerance. */
#define RTF_ASPHERE_TOL_MM 1e-12
/* Newton iteration cap. From the conic root a lens surface converges in 2-6
 * steps; 40 means the start was poor, and the ray is reported, not traced. */
#define RTF_ASPHERE_MAX_ITER 40

typedef struct rtf_asphere {
  double c;                           /* base curvature, 1/mm */
  double k;                           /* conic constant */
  double a[RTF_ASPHERE_MAX_TERMS];    /* a[i]: coefficient of r^(2i+2) */
  int nterms;                         /* a[nterms..] are zero */
  double b[RTF_ASPHERE_MAX_ODD];      /* b[j]: coefficient of r^(j+1) (all zero: even form) */
  int nodd;                           /* b[nodd..] are zero */
  double tol_mm;                      /* Newton tolerance (<= 0: RTF_ASPHERE_TOL_MM) */
  int max_iter;                       /* iteration cap (<= 0: RTF_ASPHERE_MAX_ITER) */
} rtf_asphere;

/* Outcomes of the intersection. */
enum rtf_asphere_status {
  RTF_ASPHERE_HIT = 0,
  RTF_ASPHERE_MISSED,  /* no start: the ray meets neither the conic nor the vertex plane */
  RTF_ASPHERE_OUTSIDE, /* the iteration left the valid aperture, 1 - (1+k) c^2 r^2 < 0 */
  RTF_ASPHERE_NOCONV   /* no convergence within max_iter steps */
};

/* Fill *s from base curvature, conic and up to RTF_ASPHERE_MAX_TERMS
 * coefficients (n of them; the rest zero), default tolerance and cap. */
void rtf_asphere_init(rtf_asphere *s, double c, double k, const double *a, int n);
/* Set the odd-form terms b[0..n-1] (coefficients of r^1 .. r^n, at most
 * RTF_ASPHERE_MAX_ODD; the rest zero). */
void rtf_asphere_set_odd(rtf_asphere *s, const double *b, int n);

/* Sag z at r^2 = r2 and its derivative dz/d(r^2). Returns RTF_ASPHERE_HIT, or
 * RTF_ASPHERE_OUTSIDE (z, dz unset) beyond the valid aperture. dz may be NULL. */
int rtf_asphere_sag(const rtf_asphere *s, double r2, double *z, double *dz);

/* Curvature of the osculating sphere at the vertex: c + 2 a[0] + 2 b[1] (the
 * paraxial curvature; the r^2 term of either form). */
double rtf_asphere_paraxial_curvature(const rtf_asphere *s);

/* The ray p + t d (d need not be unit; frame as above) on the conic alone
 * (the a[] terms left out), the root on the vertex branch (1 + k) c z < 1 chosen
 * by the direction of travel as for spheres; t may be negative (sequential
 * semantics). Returns RTF_ASPHERE_HIT or RTF_ASPHERE_MISSED. */
int rtf_asphere_conic_root(const rtf_asphere *s, const double p[3], const double d[3],
                           double *t);

/* The ray p + t d (d unit) on the full surface: Newton's method on
 * g(t) = z(t) - sag(r(t)^2), started from the conic root (or the vertex plane
 * where the ray misses the conic); steps that would leave the valid aperture
 * are halved back into it. *t gets the root, *iters (optional) the steps taken.
 * Returns an rtf_asphere_status. */
int rtf_asphere_intersect(const rtf_asphere *s, const double p[3], const double d[3],
                          double *t, int *iters);

/* Unit normal at the surface point (x, y, sag): along the gradient of
 * sag(r^2) - z, so its z component is negative. Valid inside the aperture. */
void rtf_asphere_normal(const rtf_asphere *s, double x, double y, double n[3]);

/* One sequential surface step of the exact tracer: meet the surface whose
 * vertex is at z0 on the axis (frame shifted by z0), clip at semi-aperture^2
 * sa2, refract from index n_in to n_out. p, d updated in place (d unit).
 * Returns an rtf_ray_status (trace.h): RTF_RAY_OUTSIDE for a ray whose
 * intersection lies beyond the valid aperture, RTF_RAY_NOCONV for no
 * convergence, RTF_RAY_MISSED when there is no start at all. */
int rtf_asphere_step(const rtf_asphere *s, double z0, double sa2, double n_in, double n_out,
                     double p[3], double d[3]);

#endif
