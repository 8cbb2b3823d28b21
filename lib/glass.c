/* glass.c: the built-in glass table (glass.h). Numbers are the catalogue
 * values of nd and Vd as their makers publish them; the source is named per
 * row. The table is small on purpose: a lens file with another glass names
 * it as a model glass (nd, Vd) instead. */
#include "glass.h"
#include "lens.h"

#include <strings.h>

/* Schott: SCHOTT optical glass data sheets / catalogue (nd, vd).
 * Plastics: the makers' data sheets as listed in Zemax's MISC catalogue
 * (PMMA, polycarbonate) and Zeon's ZEONEX E48R data sheet. */
static const rtf_glass table[] = {
    {"N-BK7", 1.51680, 64.17, "SCHOTT optical glass catalogue"},
    {"BK7", 1.51680, 64.17, "SCHOTT optical glass catalogue (BK7, now N-BK7)"},
    {"N-K5", 1.52249, 59.48, "SCHOTT optical glass catalogue"},
    {"N-FK5", 1.48749, 70.41, "SCHOTT optical glass catalogue"},
    {"N-BAK1", 1.57250, 57.55, "SCHOTT optical glass catalogue"},
    {"N-SK16", 1.62041, 60.32, "SCHOTT optical glass catalogue"},
    {"N-BAF10", 1.67003, 47.11, "SCHOTT optical glass catalogue"},
    {"N-LAK9", 1.69100, 54.71, "SCHOTT optical glass catalogue"},
    {"F2", 1.62004, 36.37, "SCHOTT optical glass catalogue"},
    {"N-F2", 1.62005, 36.43, "SCHOTT optical glass catalogue"},
    {"N-SF5", 1.67271, 32.25, "SCHOTT optical glass catalogue"},
    {"N-SF10", 1.72828, 28.53, "SCHOTT optical glass catalogue"},
    {"N-SF11", 1.78472, 25.68, "SCHOTT optical glass catalogue"},
    {"N-SF6", 1.80518, 25.36, "SCHOTT optical glass catalogue"},
    {"N-SF57", 1.84666, 23.78, "SCHOTT optical glass catalogue"},
    {"N-LASF9", 1.85025, 32.17, "SCHOTT optical glass catalogue"},
    {"PMMA", 1.49176, 57.44, "PMMA (acrylic), Zemax MISC catalogue"},
    {"POLYCARB", 1.58547, 29.91, "polycarbonate, Zemax MISC catalogue"},
    {"E48R", 1.53116, 56.04, "ZEONEX E48R (cyclo-olefin polymer), Zeon data sheet"},
};

const rtf_glass *rtf_glass_table(size_t *n) {
  *n = sizeof table / sizeof table[0];
  return table;
}

const rtf_glass *rtf_glass_find(const char *name) {
  if (!name) return NULL;
  for (size_t i = 0; i < sizeof table / sizeof table[0]; i++)
    if (!strcasecmp(name, table[i].name)) return &table[i];
  return NULL;
}

void rtf_glass_model(double nd, double vd, double *ior550, double *abbe) {
  if (!(vd > 0)) {
    *ior550 = nd;
    *abbe = 0;
    return;
  }
  /* Cauchy n = A + B / l^2 (l in um) with nF - nC = (nd - 1) / Vd, F = 486.1,
   * C = 656.3 nm, through nd at 587.56 nm; rtf_lens_ior uses the same model
   * with n(550) and (n(550) - 1) / abbe, so abbe is rescaled to keep B. */
  const double lf = 0.4861, lc = 0.6563, ld = 0.58756, l0 = RTF_LENS_REF_WAVELENGTH_NM * 1e-3;
  double B = (nd - 1) / vd / (1 / (lf * lf) - 1 / (lc * lc));
  double n0 = nd + B * (1 / (l0 * l0) - 1 / (ld * ld));
  *ior550 = n0;
  *abbe = vd * (n0 - 1) / (nd - 1);
}
