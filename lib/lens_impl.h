/* lens_impl.h: what the lens readers share inside the library. */
#ifndef RTF_LENS_IMPL_H
#define RTF_LENS_IMPL_H
#include "lens.h"

/* Validate and build a lens from surfaces in file order (copied), as the
 * parsers do: `src` names the file and rows[i] (or NULL) the line of surface i
 * in messages. */
int lens_new_rows(const rtf_surface *surf, size_t n, const char *src, const int *rows,
                  const char *name, rtf_lens **lens, rtf_error *err);

#endif
