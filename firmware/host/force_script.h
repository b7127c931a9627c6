/* Force scripts for the emulator: incision force profiles (newtons, sampled at the script
 * rate) laid out on one timeline with rest (zero force) before, between and after them. */
#ifndef FORCE_SCRIPT_H
#define FORCE_SCRIPT_H

#include <stddef.h>

#include "rng.h"

typedef struct {
    double *force;     /* timeline, script samples */
    size_t length;
    size_t incisions;
    double rate_hz;    /* script sample rate */
} force_script_t;

/* Load a CSV with a header naming the columns incision, sample and force (newtons; other
 * columns, e.g. trial, are allowed). trial, when not NULL, keeps only rows whose 'trial'
 * column equals it. Rows are grouped by incision in order of appearance and sorted by
 * sample. Returns 0 on success, -1 with a message in error (size error_cap). */
int force_script_load_csv(force_script_t *script, const char *path, const char *trial,
                          double scale, double rate_hz, double pause_s, char *error,
                          size_t error_cap);

/* A synthetic trial: incisions profiles of 4 s, peak force 1.5-3.5 N drawn from rng. */
int force_script_synthetic(force_script_t *script, size_t incisions, double rate_hz,
                           double pause_s, rng_t *rng);

/* Force at script position pos (in script samples), linear interpolation, 0 outside. */
double force_script_at(const force_script_t *script, double pos);

void force_script_free(force_script_t *script);

#endif
