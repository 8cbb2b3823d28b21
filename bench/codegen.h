/* bench/codegen.h: two evaluators' polynomials as generated C
 * (rtf_polyeval_write_c), compiled by the compiler this tree was configured
 * with and timed alternately against each other and against the built-in
 * evaluator, for the benches. Not part of the library. */
#ifndef RTF_BENCH_CODEGEN_H
#define RTF_BENCH_CODEGEN_H

#include <stddef.h>

#include "model.h"
#include "poly.h"

/* ev[0] and ev[1] as generated C compiled with flags (e.g. "-O3 -mavx2
 * -mfma") into one shared object, loaded: their functions into fn[], the
 * object's handle into *handle (dlclose it). Returns 0, or 1 after a
 * message on stderr. */
int bench_generated(const rtf_polyeval *const ev[2], const char *flags, rtf_poly_batch_fn fn[2],
                    void **handle);
/* The fastest flags this processor can run: AVX2 and FMA where it has them. */
const char *bench_generated_best_flags(void);

/* Prints one table: the built-in evaluator, then generated C at -O3 and (on
 * x86-64 with AVX2 and FMA) at -O3 -mavx2 -mfma; ns per ray of ev[0] (the
 * model) and ev[1] (the reference), their ratio, and the largest deviation of
 * generated from built-in results relative to each output's largest value.
 * The ratio of the two at their fastest generated variant each (reference
 * ns over model ns) goes to *best (may be NULL).
 * Returns 0, or 1 after a message on stderr when compiling or loading failed. */
int bench_codegen(const rtf_polyeval *const ev[2], const char *const label[2], size_t n,
                  const double *y, const double *dx, const double *dy, double *best);

#endif
