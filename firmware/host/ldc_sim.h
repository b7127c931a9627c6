/* Simulated LDC1612: force in newtons -> the DATA register words of both channels.
 * active = base_a + common(t) + k * F + drift * t + noise,
 * reference = base_r + common(t) + noise, so that active - reference = k * F + drift * t
 * + noise, as on the real scalpel where the reference coil cancels common-mode drift. */
#ifndef LDC_SIM_H
#define LDC_SIM_H

#include "rng.h"
#include "scalpel.h"

typedef struct {
    double counts_per_newton;
    double noise_counts;      /* standard deviation per channel */
    double drift_counts_per_s; /* differential drift left after the reference coil */
    double common_drift_counts; /* amplitude of the common-mode drift (60 s period) */
    double active_data;       /* rest value of channel 0 (from the 2.985 MHz resonance) */
    double reference_data;    /* rest value of channel 1 */
    rng_t rng;
} ldc_sim_t;

fs_status_t ldc_sim_init(ldc_sim_t *sim, double counts_per_newton, double noise_counts,
                         double drift_counts_per_s, double common_drift_counts, uint64_t seed);

/* Register words for force_n at device time t_s. */
void ldc_sim_sample(ldc_sim_t *sim, double force_n, double t_s, scalpel_channel_raw_t *active,
                    scalpel_channel_raw_t *reference);

#endif
