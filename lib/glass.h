/* glass.h: a small built-in table of catalogue glasses and optical plastics
 * by name (nd, Vd), for lens files that name their glasses, and the
 * conversion of (nd, Vd) to the lens model's index at 550 nm and Abbe number.
 * Constant data: safe from any thread. */
#ifndef RTF_GLASS_H
#define RTF_GLASS_H

#include <stddef.h>

typedef struct rtf_glass {
  const char *name;    /* catalogue name, upper case (matched without case) */
  double nd;           /* index at the helium d line, 587.56 nm */
  double vd;           /* Abbe number (nd - 1) / (nF - nC) */
  const char *source;  /* where the numbers come from */
} rtf_glass;

/* The glass called `name` (case-insensitive), or NULL. */
const rtf_glass *rtf_glass_find(const char *name);
/* The whole table: *n gets its length. */
const rtf_glass *rtf_glass_table(size_t *n);

/* The lens model's (index at 550 nm, Abbe number) for a glass given by nd and
 * Vd, so that rtf_lens_ior's two-term Cauchy model gives nd at 587.56 nm and
 * nF - nC = (nd - 1) / Vd. Vd = 0 means no dispersion (the index is nd at
 * every wavelength, and *abbe is 0). */
void rtf_glass_model(double nd, double vd, double *ior550, double *abbe);

#endif
