/* rng.c: xoshiro256** (Blackman and Vigna), state filled by splitmix64. */
#include "rng.h"

#include <math.h>

static uint64_t splitmix(uint64_t *x) {
  uint64_t z = (*x += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

void rtf_rng_seed(rtf_rng *g, uint64_t seed, uint64_t stream) {
  uint64_t x = seed ^ (stream * 0xd1342543de82ef95ULL + 0x632be59bd9b4e019ULL);
  for (int i = 0; i < 4; i++) g->s[i] = splitmix(&x);
}

static inline uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

uint64_t rtf_rng_next(rtf_rng *g) {
  uint64_t *s = g->s;
  uint64_t r = rotl(s[1] * 5, 7) * 9, t = s[1] << 17;
  s[2] ^= s[0];
  s[3] ^= s[1];
  s[1] ^= s[2];
  s[0] ^= s[3];
  s[2] ^= t;
  s[3] = rotl(s[3], 45);
  return r;
}

double rtf_rng_uniform(rtf_rng *g) { return (double)(rtf_rng_next(g) >> 11) * 0x1.0p-53; }

double rtf_rng_normal(rtf_rng *g) {
  double u = rtf_rng_uniform(g), v = rtf_rng_uniform(g);
  return sqrt(-2.0 * log1p(-u)) * cos(2.0 * M_PI * v);
}
