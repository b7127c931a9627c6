/* Differential reading, tare and drift tracking. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "sensor.h"

#define BASE_ACTIVE 10016000u
#define BASE_REFERENCE 10033000u

static void tare_zeroes_the_rest_differential(void **state)
{
    sensor_state_t s;
    sensor_config_t config = sensor_default_config();
    int32_t diff = 0, comp = 0;
    int i;
    (void)state;
    config.drift_shift = 0;
    assert_int_equal(sensor_init(&s, &config), FS_OK);
    for (i = 0; i < 16; ++i) {
        assert_int_equal(sensor_update(&s, BASE_ACTIVE + (i % 2 ? 3 : 0), BASE_REFERENCE, &diff,
                                       &comp),
                         FS_OK);
    }
    /* mean of -17000 and -16997 is -16998.5, whole counts toward zero */
    assert_int_equal(sensor_baseline(&s), -16998);
    assert_int_equal(sensor_update(&s, BASE_ACTIVE + 3752, BASE_REFERENCE, &diff, &comp), FS_OK);
    assert_int_equal(diff, 3752 - 17000);
    assert_int_equal(comp, 3752 - 2);
}

static void common_mode_shift_cancels(void **state)
{
    sensor_state_t s;
    sensor_config_t config = sensor_default_config();
    int32_t diff = 0, comp = 0;
    int i;
    (void)state;
    config.drift_shift = 0;
    assert_int_equal(sensor_init(&s, &config), FS_OK);
    for (i = 0; i < 16; ++i) {
        (void)sensor_update(&s, BASE_ACTIVE, BASE_REFERENCE, &diff, &comp);
    }
    assert_int_equal(sensor_update(&s, BASE_ACTIVE + 5000, BASE_REFERENCE + 5000, &diff, &comp),
                     FS_OK);
    assert_int_equal(comp, 0);
}

static void drift_is_tracked_at_rest_and_frozen_under_load(void **state)
{
    sensor_state_t s;
    sensor_config_t config = sensor_default_config();
    int32_t diff = 0, comp = 0;
    int i;
    (void)state;
    config.tare_shift = 0;
    config.drift_shift = 4;
    assert_int_equal(sensor_init(&s, &config), FS_OK);
    (void)sensor_update(&s, BASE_ACTIVE, BASE_REFERENCE, &diff, &comp);
    for (i = 0; i < 400; ++i) { /* slow drift of +100 counts at rest */
        (void)sensor_update(&s, BASE_ACTIVE + 100, BASE_REFERENCE, &diff, &comp);
    }
    assert_in_range(comp, 0, 1);
    for (i = 0; i < 400; ++i) { /* 2 N load: outside the rest band, baseline holds */
        (void)sensor_update(&s, BASE_ACTIVE + 100 + 7504, BASE_REFERENCE, &diff, &comp);
    }
    assert_in_range(comp, 7503, 7504);
}

static void negative_baselines_round_like_positive_ones(void **state)
{
    sensor_state_t s;
    sensor_config_t config = sensor_default_config();
    int32_t diff = 0, comp = 0;
    (void)state;
    config.tare_shift = 1;
    config.drift_shift = 0;
    assert_int_equal(sensor_init(&s, &config), FS_OK);
    (void)sensor_update(&s, 100, 200, &diff, &comp);
    (void)sensor_update(&s, 101, 200, &diff, &comp);
    assert_int_equal(sensor_baseline(&s), -99); /* -99.5 toward zero */
}

static void invalid_input_is_rejected(void **state)
{
    sensor_state_t s;
    sensor_config_t config = sensor_default_config();
    int32_t diff = 0, comp = 0;
    (void)state;
    config.tare_shift = 11;
    assert_int_equal(sensor_init(&s, &config), FS_ERR_RANGE);
    config = sensor_default_config();
    assert_int_equal(sensor_init(&s, &config), FS_OK);
    assert_int_equal(sensor_update(&s, 0x10000000u, 1, &diff, &comp), FS_ERR_RANGE);
    assert_int_equal(sensor_update(&s, 1, 1, NULL, &comp), FS_ERR_ARG);
    assert_int_equal(sensor_init(NULL, &config), FS_ERR_ARG);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(tare_zeroes_the_rest_differential),
        cmocka_unit_test(common_mode_shift_cancels),
        cmocka_unit_test(drift_is_tracked_at_rest_and_frozen_under_load),
        cmocka_unit_test(negative_baselines_round_like_positive_ones),
        cmocka_unit_test(invalid_input_is_rejected),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
