/* Seeded pseudo-random numbers for the emulator (xorshift64*, Box-Muller). */
#ifndef RNG_H
#define RNG_H

#include <stdint.h>

typedef struct {
    uint64_t state;
} rng_t;

void rng_seed(rng_t *rng, uint64_t seed);
uint64_t rng_next(rng_t *rng);
/* Uniform in [0, 1). */
double rng_uniform(rng_t *rng);
/* Standard normal. */
double rng_normal(rng_t *rng);

#endif
