#include "sensor.h"

#include <stddef.h>

#include "ldc1612.h"

sensor_config_t sensor_default_config(void)
{
    sensor_config_t config;
    config.tare_shift = 4;
    config.drift_shift = 10;
    config.rest_band = 200;
    return config;
}

fs_status_t sensor_init(sensor_state_t *state, const sensor_config_t *config)
{
    if (state == NULL || config == NULL) {
        return FS_ERR_ARG;
    }
    if (config->tare_shift > 10u || config->drift_shift > 20u || config->rest_band < 0) {
        return FS_ERR_RANGE;
    }
    state->config = *config;
    state->baseline_q8 = 0;
    return sensor_request_tare(state);
}

fs_status_t sensor_request_tare(sensor_state_t *state)
{
    if (state == NULL) {
        return FS_ERR_ARG;
    }
    state->tare_sum = 0;
    state->tare_remaining = (uint16_t)(1u << state->config.tare_shift);
    return FS_OK;
}

int32_t sensor_baseline(const sensor_state_t *state)
{
    if (state == NULL) {
        return 0;
    }
    /* division, not >>, so negative baselines round the same way as positive ones */
    return (int32_t)(state->baseline_q8 / 256);
}

static void track_drift(sensor_state_t *state, int32_t differential)
{
    int64_t error_q8 = (int64_t)differential * 256 - state->baseline_q8;
    int64_t rest_q8 = (int64_t)state->config.rest_band * 256;

    if (state->config.drift_shift == 0u || error_q8 > rest_q8 || error_q8 < -rest_q8) {
        return;
    }
    state->baseline_q8 += error_q8 / ((int64_t)1 << state->config.drift_shift);
}

fs_status_t sensor_update(sensor_state_t *state, uint32_t active, uint32_t reference,
                          int32_t *differential, int32_t *compensated)
{
    int32_t diff;

    if (state == NULL || differential == NULL || compensated == NULL) {
        return FS_ERR_ARG;
    }
    if (active > LDC1612_DATA_MASK || reference > LDC1612_DATA_MASK) {
        return FS_ERR_RANGE;
    }
    diff = (int32_t)active - (int32_t)reference;
    if (state->tare_remaining > 0u) {
        state->tare_sum += diff;
        --state->tare_remaining;
        if (state->tare_remaining == 0u) {
            state->baseline_q8 =
                (state->tare_sum * 256) / ((int64_t)1 << state->config.tare_shift);
        }
    } else {
        track_drift(state, diff);
    }
    *differential = diff;
    *compensated = diff - sensor_baseline(state);
    return FS_OK;
}
