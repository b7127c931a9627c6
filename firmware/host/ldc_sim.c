#include "ldc_sim.h"

#include <math.h>

#include "ldc1612.h"

#define SIM_FREF_HZ 40000000u
#define ACTIVE_REST_MHZ 2985000000ull    /* 2.985 MHz, thesis 5.2 */
#define REFERENCE_REST_MHZ 2990000000ull /* reference coil, a little further from its target */
#define COMMON_DRIFT_PERIOD_S 60.0

fs_status_t ldc_sim_init(ldc_sim_t *sim, double counts_per_newton, double noise_counts,
                         double drift_counts_per_s, double common_drift_counts, uint64_t seed)
{
    uint32_t active = 0;
    uint32_t reference = 0;
    fs_status_t status;

    if (sim == NULL || !(counts_per_newton > 0.0) || noise_counts < 0.0) {
        return FS_ERR_ARG;
    }
    status = ldc1612_data_for_frequency(ACTIVE_REST_MHZ, SIM_FREF_HZ, &active);
    if (status == FS_OK) {
        status = ldc1612_data_for_frequency(REFERENCE_REST_MHZ, SIM_FREF_HZ, &reference);
    }
    if (status != FS_OK) {
        return status;
    }
    sim->counts_per_newton = counts_per_newton;
    sim->noise_counts = noise_counts;
    sim->drift_counts_per_s = drift_counts_per_s;
    sim->common_drift_counts = common_drift_counts;
    sim->active_data = (double)active;
    sim->reference_data = (double)reference;
    rng_seed(&sim->rng, seed);
    return FS_OK;
}

static scalpel_channel_raw_t to_registers(double value)
{
    scalpel_channel_raw_t raw;
    uint32_t data;
    uint16_t errors = 0;

    if (value < 1.0) {
        data = 0;
        errors = LDC1612_ERR_UNDER_RANGE;
    } else if (value >= (double)LDC1612_DATA_MASK) {
        data = LDC1612_DATA_MASK;
        errors = LDC1612_ERR_OVER_RANGE;
    } else {
        data = (uint32_t)lround(value);
    }
    raw.msb = (uint16_t)((errors << 12) | ((data >> 16) & 0x0FFFu));
    raw.lsb = (uint16_t)(data & 0xFFFFu);
    return raw;
}

void ldc_sim_sample(ldc_sim_t *sim, double force_n, double t_s, scalpel_channel_raw_t *active,
                    scalpel_channel_raw_t *reference)
{
    double common = sim->common_drift_counts * sin(6.283185307179586 * t_s / COMMON_DRIFT_PERIOD_S);
    double a = sim->active_data + common + sim->counts_per_newton * force_n +
               sim->drift_counts_per_s * t_s + sim->noise_counts * rng_normal(&sim->rng);
    double r = sim->reference_data + common + sim->noise_counts * rng_normal(&sim->rng);
    *active = to_registers(a);
    *reference = to_registers(r);
}
