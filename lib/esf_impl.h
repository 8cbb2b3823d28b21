/* esf_impl.h (internal): what the edge-spread functions of esf.c and
 * metrics.c share: the loop over profile positions, each position's rays
 * mapped in blocks (mapper_impl.h), and the tail that turns the weighted sums
 * into the curve, NAN and an error where no ray passed. */
#ifndef RTF_ESF_IMPL_H
#define RTF_ESF_IMPL_H

#include <stddef.h>

#include "error.h"
#include "mapper_impl.h"

/* One position's sums: *wa the weight of the pixel's passing rays, *wb that of
 * those from the bright side. `b` is the calling thread's empty block. */
typedef void (*rtf_esf_pixel_fn)(const void *ctx, rtf_mapblock *b, size_t i, double *wa, double *wb);

/* esf[i] = wb / wa for i < n (OpenMP across positions, a block per thread).
 * Errors: RTF_ENOMEM; RTF_EINVAL when no ray passes at some position (those
 * entries NAN), naming the first such position pos[i] and field_mm. */
int rtf_esf_over_positions(const rtf_mapper *m, size_t n, const double *pos, double field_mm,
                           rtf_esf_pixel_fn f, const void *ctx, double *esf, rtf_error *err);

#endif
