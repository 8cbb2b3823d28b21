/* fit_impl.h: pieces shared by the dense fit (fit.c) and the selector
 * (select.c): building design columns block by block and compressing a data
 * set into a least-squares triangle. Not installed. */
#ifndef RTF_FIT_IMPL_H
#define RTF_FIT_IMPL_H

#include "fit.h"
#include "lsq.h"

/* Shared between files of the library, never exported. */
#define RTF_INTERNAL __attribute__((visibility("hidden")))

/* Resolve defaults of opt (may be NULL) into *o, with the half-ranges from s
 * when opt gives none. */
RTF_INTERNAL void rtf_fitimpl_options(const rtf_fit_options *opt, const rtf_samples *s,
                                      rtf_fit_options *o);

/* Validate a fit of `terms` on s for the outputs in outmask: sizes, degrees,
 * presence and finiteness of the data. `what` names the data set in messages. */
RTF_INTERNAL int rtf_fitimpl_check(const rtf_samples *s, const rtf_terms *terms, unsigned outmask,
                                   int basis, const char *what, rtf_error *err);

/* Blocked QR of [basis columns of terms | the outputs in outmask, ascending]
 * over all rows of s. *q receives the accumulator (caller frees). */
RTF_INTERNAL int rtf_fitimpl_compress(const rtf_samples *s, const rtf_terms *terms,
                                      unsigned outmask, const rtf_fit_options *o, rtf_lsq **q,
                                      rtf_error *err);

/* Message for a rank failure at column j of terms. */
RTF_INTERNAL int rtf_fitimpl_rank_error(const rtf_terms *terms, size_t j, const rtf_error *lsq_err,
                                        rtf_error *err);

#endif
