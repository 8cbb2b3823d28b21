/* tcheck.h: shared test support: run a Check suite with TAP on stdout, and
 * locate the reference data and lenses. */
#ifndef RTF_TCHECK_H
#define RTF_TCHECK_H

#include <check.h>

/* Run the suite, TAP to stdout; returns the process exit status. */
int tcheck_run(Suite *s);
/* Path of a file under tests/reference (or $RTF_REFERENCE): static buffer. */
const char *tcheck_reference(const char *rel);
/* Path of a file under the source tree ($top_srcdir): static buffer. */
const char *tcheck_srcpath(const char *rel);

/* Write ev as C function `name` (rtf_polyeval_write_c, or with single
 * rtf_polyeval_write_c_float) in a fresh folder,
 * compile it into a shared object with the configured compiler and flags,
 * load it and return the function (the handle in *handle, for
 * tcheck_generated_close). Fails the test on any error. */
struct rtf_polyeval;
void *tcheck_generated(const struct rtf_polyeval *ev, const char *name, int single,
                       const char *flags, void **handle);
void tcheck_generated_close(void *handle);

/* An ideal thin lens at z = 0 with focal length F and aperture radius A, as a
 * mapper: slopes change by -height / F, exactly (the paraxial map applied to
 * any ray). ctx points to a tcheck_thin. */
typedef struct tcheck_thin {
  double F, A;
} tcheck_thin;
struct rtf_ray;
int tcheck_thin_map(const void *ctx, const struct rtf_ray *in, struct rtf_ray *out);
/* Fraction of a uniform disc of radius R left of the line at x: the
 * geometric ESF of a defocused ideal lens. */
double tcheck_disc_esf(double x, double R);

/* The circles' float rounding rule (raypass.h): the smallest |phi_i| over
 * the circles of rp for the double query at (r, x, y), with the rule's M
 * in *M; and whether the float answer s of query (r, x, y) keeps the rule
 * (the double query's answer on the widened values, or neither refuses
 * and some |phi_i| lies within the band). */
struct rtf_raypass;
double tcheck_circles_min_phi(const struct rtf_raypass *rp, double r, double x, double y, double *M);
int tcheck_circles_float_within_rule(const struct rtf_raypass *rp, float r, float x, float y, int s);

/* A radial ray-pass function enclosing the same region as the ellipses of
 * rp: per kept height the ellipse's centre and its distance from the
 * centre at m pseudo-angles; every third height dropped (unevenly spaced
 * positions). Fails the test on any error. */
struct rtf_raypass *tcheck_radial_from_ellipses(const struct rtf_raypass *rp, size_t m);
/* Radial's float rounding rule (raypass.h): the largest |position|,
 * |centre| and radius of rp's table; and whether the float answer s of
 * query (r, x, y) keeps the rule (tmax: the table's largest). */
double tcheck_radial_table_max(const struct rtf_raypass *rp);
int tcheck_radial_float_within_rule(const struct rtf_raypass *rp, double tmax, float r, float x, float y, int s);

#endif
