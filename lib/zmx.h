/* zmx.h: Zemax sequential lens files (.zmx) in, as rtf_lens prescriptions
 * (rtf_lens_parse_zmx is declared in lens.h). Pure functions: safe from any
 * thread.
 *
 * Read: MODE SEQ, UNIT MM; STANDARD, EVENASPH and ODDASPH surfaces with CURV,
 * DISZ, DIAM (the semi-diameter, used as the semi-aperture), CONI, PARM 1..8
 * (EVENASPH: r^2 .. r^16; ODDASPH: r^1 .. r^8, PARM 1 refused), STOP,
 * GLAS (a model glass ___BLANK with nd and Vd, a name from the built-in
 * table, glass.h, or any other name with the nd and Vd Zemax writes after it);
 * CLAP 0 R sets the semi-aperture to R. Display, tolerance,
 * field, wavelength and optimisation lines are skipped by name; any other
 * keyword, surface type or glass is refused with file:line. The object
 * surface (SURF 0) and the image surface (the last) are not lens surfaces; the
 * DISZ before the image is the file's image distance. A STOP on a curved,
 * aspheric or refracting surface becomes a flat stop of its semi-diameter at
 * its vertex, just in front of it. UTF-8 (with or without a byte-order mark)
 * and UTF-16 (little or big endian, with a byte-order mark) are read. */
#ifndef RTF_ZMX_H
#define RTF_ZMX_H

#include <stddef.h>
#include "error.h"

/* 1 if the text looks like a Zemax lens file (its first keyword is one a .zmx
 * file opens with, in any of the encodings above), else 0. */
int rtf_zmx_sniff(const char *text, size_t len);

/* Decode UTF-16 (by its byte-order mark) or UTF-8 text into NUL-terminated
 * UTF-8 without a byte-order mark; caller frees *out with rtf_free. */
int rtf_zmx_decode(const char *text, size_t len, const char *source, char **out, size_t *outlen,
                   rtf_error *err);

#endif
