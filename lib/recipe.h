/* recipe.h: "which model": one value that says how a model is made from a
 * data set — dense or sparse, degrees, term budget or tolerances, selector,
 * basis, parity, ray-pass method and the surface the data set's rays end on.
 * Every command parses it the same way, sweeps and model choice enumerate
 * recipes, and provenance, CSV labels and sweep.conf print it through
 * rtf_recipe_format. Plain data: copy it freely, share it between threads.
 *
 * The text form is a list of key=value words separated by blanks, the keys
 * being the command-line flags without their dashes, e.g.
 *   "dense=8 basis=monomial parity=on raypass=minimalellipse"
 *   "sparse=ols max-degree=15 terms=200 tol-position=0.8 prune=0.5"
 * Units are those of the command line (rtf --help): tol-position in um,
 * tol-direction in mrad (1e-3 of a direction cosine: the angle in mrad to
 * first order), raypass-distance in mm. */
#ifndef RTF_RECIPE_H
#define RTF_RECIPE_H

#include <stddef.h>

#include "build.h"
#include "error.h"
#include "fit.h"
#include "raydata.h"
#include "raypass.h"

typedef struct rtf_recipe {
  int sparse;                /* 0: dense (all monomials up to `degree`); 1: sparse */
  int degree;                /* dense: total degree (default 8) */
  int dictionary_degree;     /* sparse: degree of the dictionary (default 15) */
  size_t terms;              /* sparse: term budget per output (default 60); for a
                                dense model in a table: the terms it has, else 0 */
  double tol_position_um;    /* sparse: stop out x, y, z at this training RMS; 0: off */
  double tol_direction_mrad; /* sparse: stop out dx, dy, dz at this one; 0: off */
  double prune;              /* sparse, with a tolerance: 0 < prune < 1, 0: off */
  int joint;                 /* sparse, with a tolerance: x, y (z) held jointly */
  size_t holdout_every;      /* sparse: every k-th field height held out (default 5) */
  const rtf_select_method *selector; /* sparse: default rtf_select_ols */
  int parity;                /* symmetry-allowed terms only (default 1) */
  int basis;                 /* enum rtf_basis (default monomial) */
  const rtf_raypass_method *raypass; /* NULL: no ray-pass function (default ellipses) */
  double raypass_distance_mm;        /* ray-pass plane from the input plane (default 17) */
  rtf_raydata_surface output; /* where the data set's rays end (default plane) */
  double sphere_radius_mm, sphere_centre_mm; /* output sphere (RTF_RAYDATA_SPHERE) */
} rtf_recipe;

void rtf_recipe_default(rtf_recipe *r);

/* Set one key of the text form ("dense", "8"). Keys: dense=DEG,
 * sparse=SELECTOR, max-degree=D, terms=K, tol-position=UM,
 * tol-direction=MRAD, prune=F, joint=on|off, holdout-every=K,
 * parity=on|off, basis=monomial|legendre, raypass=NAME|none,
 * raypass-distance=MM, output-surface=plane|front|sphere:R[,C] (R mm, the
 * centre C mm beyond the scene-side vertex, default 0).
 * Errors: RTF_EINVAL naming the key and the value (r unchanged). */
int rtf_recipe_set(rtf_recipe *r, const char *key, const char *value, rtf_error *err);
/* Whether `key` is one of the keys above. */
int rtf_recipe_has_key(const char *key);
/* Parse the text form over r's current values (start from rtf_recipe_default
 * for a whole recipe). Errors: RTF_EINVAL naming the word; r may be
 * partly updated then. */
int rtf_recipe_parse(const char *text, rtf_recipe *r, rtf_error *err);
/* Check the combination (degrees in range, a tolerance for prune and joint,
 * prune in (0, 1), a sphere radius > 0). Errors: RTF_EINVAL saying which. */
int rtf_recipe_check(const rtf_recipe *r, rtf_error *err);

/* The canonical text form into buf: every key that matters for the kind, in
 * a fixed order, numbers with 17 significant digits so that parsing it back
 * gives the same recipe. Returns the length it needs (as snprintf). */
size_t rtf_recipe_format(const rtf_recipe *r, char *buf, size_t size);
/* The dense recipe of that degree built from r: what a sparse fit alone
 * reads (tolerances, prune, joint) cleared, everything shared kept. */
void rtf_recipe_dense(const rtf_recipe *r, int degree, rtf_recipe *out);
/* The sparse recipe with that selector and budget built from r. */
void rtf_recipe_sparse(const rtf_recipe *r, const rtf_select_method *selector, size_t terms,
                       rtf_recipe *out);

/* The method word of tables and CSV files: "dense" or the selector's name. */
const char *rtf_recipe_method(const rtf_recipe *r);
/* The CSV fields method,degree,terms,raypass (degree: the dictionary degree
 * of a sparse model). */
void rtf_recipe_label(const rtf_recipe *r, char *buf, size_t size);

/* The build options that make this recipe's model (everything else at its
 * default; the output surface is the data set's business, not the fit's). */
void rtf_recipe_build_options(const rtf_recipe *r, rtf_build_options *o);
/* The recipe that build options stand for; output plane. */
void rtf_recipe_from_build_options(const rtf_build_options *o, rtf_recipe *r);
/* Put the recipe's output surface into a data-set plan. */
void rtf_recipe_plan(const rtf_recipe *r, rtf_raydata_plan *plan);

#endif
