/* Differential reading (active coil - reference coil), tare and slow drift tracking.
 * The reference coil sees the same temperature and supply drift as the active coil but
 * not the flexure's deflection, so the difference cancels common-mode drift; what drift
 * remains is tracked by a slow exponential average while the blade is at rest. */
#ifndef SENSOR_H
#define SENSOR_H

#include <stdbool.h>
#include <stdint.h>

#include "fs_status.h"

typedef struct {
    uint8_t tare_shift;  /* tare averages 2^tare_shift samples (0..10) */
    uint8_t drift_shift; /* drift average weight 2^-drift_shift per sample (1..20); 0 = off */
    int32_t rest_band;   /* |compensated| below this many counts counts as "at rest" */
} sensor_config_t;

typedef struct {
    sensor_config_t config;
    int64_t baseline_q8;     /* baseline in counts, 8 fractional bits */
    int64_t tare_sum;
    uint16_t tare_remaining; /* samples still to average; 0 = no tare running */
} sensor_state_t;

/* Defaults: tare over 16 samples, drift time constant 1024 samples, rest band 200 counts
 * (about 0.05 N at 3752 counts/N). */
sensor_config_t sensor_default_config(void);

/* Validate the configuration and start a tare on the first samples. */
fs_status_t sensor_init(sensor_state_t *state, const sensor_config_t *config);

/* Restart the tare: the next 2^tare_shift differentials are averaged into the baseline. */
fs_status_t sensor_request_tare(sensor_state_t *state);

/* Process one pair of 28-bit channel values. differential = active - reference (raw);
 * compensated = differential - baseline (after tare and drift tracking). */
fs_status_t sensor_update(sensor_state_t *state, uint32_t active, uint32_t reference,
                          int32_t *differential, int32_t *compensated);

/* Current baseline in whole counts. */
int32_t sensor_baseline(const sensor_state_t *state);

#endif
