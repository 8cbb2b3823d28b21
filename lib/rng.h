/* rng.h: a small seeded random generator (xoshiro256**, seeded by splitmix64)
 * passed explicitly to everything random, so every run can be repeated. A
 * generator is plain data: copy it to fork a stream, never share one between
 * threads. */
#ifndef RTF_RNG_H
#define RTF_RNG_H

#include <stdint.h>

typedef struct rtf_rng {
  uint64_t s[4];
} rtf_rng;

/* Seed from a 64-bit value; `stream` selects an independent sub-stream
 * (e.g. a pixel or tile index) so that results do not depend on thread count. */
void rtf_rng_seed(rtf_rng *g, uint64_t seed, uint64_t stream);
uint64_t rtf_rng_next(rtf_rng *g);
/* Uniform double in [0, 1). */
double rtf_rng_uniform(rtf_rng *g);
/* Standard normal deviate (Box-Muller). */
double rtf_rng_normal(rtf_rng *g);

#endif
