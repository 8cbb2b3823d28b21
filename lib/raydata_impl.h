/* raydata_impl.h: what the container (raydata.c), the two file formats
 * (raydata_text.c, raydata_bin.c) and the pupil sampler (raydata_gen.c) share
 * privately. Not installed; the names carry no rtf_ prefix so they are not
 * exported from the library. */
#ifndef RTF_RAYDATA_IMPL_H
#define RTF_RAYDATA_IMPL_H

#include <stddef.h>
#include "raydata.h"

/* The twelve double columns in file order: in x..dz, out x..dz. */
void rd_columns(const rtf_raydata *rd, double *c[12]);

/* Length of a valid UTF-8 sequence at p (of at most n bytes), 0 if invalid. */
size_t rd_utf8_len(const unsigned char *p, size_t n);

/* A name goes on one "# lens:" line and must read back the same: valid
 * UTF-8, no control characters, not empty, no blanks at either end. */
int rd_name_ok(const char *s);

/* The first eight bytes of a binary ray data set ("RTFRAYS\0"). */
extern const unsigned char rd_bin_magic[8];

#endif
