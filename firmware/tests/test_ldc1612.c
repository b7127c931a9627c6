/* LDC1612 configuration values and DATA register conversion. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "ldc1612.h"

static void decode_joins_28_bits_and_splits_error_flags(void **state)
{
    ldc1612_reading_t r;
    (void)state;
    assert_int_equal(ldc1612_decode(0x0131, 0xC3A2, &r), FS_OK);
    assert_int_equal(r.data, 0x0131C3A2u);
    assert_int_equal(r.errors, 0);
    assert_int_equal(ldc1612_decode(0x8131, 0xC3A2, &r), FS_ERR_SENSOR);
    assert_int_equal(r.errors, LDC1612_ERR_UNDER_RANGE);
    assert_int_equal(r.data, 0x0131C3A2u);
    assert_int_equal(ldc1612_decode(0x3FFF, 0xFFFF, &r), FS_ERR_SENSOR);
    assert_int_equal(r.errors, LDC1612_ERR_WATCHDOG | LDC1612_ERR_AMPLITUDE);
    assert_int_equal(r.data, LDC1612_DATA_MASK);
    assert_int_equal(ldc1612_word(&r), 0x3FFFFFFFu);
    assert_int_equal(ldc1612_decode(0x0000, 0x0000, &r), FS_ERR_SENSOR);
    assert_int_equal(ldc1612_decode(0, 0, NULL), FS_ERR_ARG);
}

static void frequency_conversion_round_trips(void **state)
{
    uint32_t data = 0;
    uint64_t mhz = 0;
    (void)state;
    /* 2.985 MHz with FIN_SEL 2 and a 40 MHz reference: DATA = f / (2 fref) * 2^28 */
    assert_int_equal(ldc1612_data_for_frequency(2985000000ull, 40000000u, &data), FS_OK);
    assert_in_range(data, 10015997u - 2u, 10015997u + 2u);
    assert_int_equal(ldc1612_frequency_mhz(data, 40000000u, &mhz), FS_OK);
    assert_in_range(mhz, 2985000000ull - 2000ull, 2985000000ull + 2000ull);
    assert_int_equal(ldc1612_frequency_mhz(0x10000000u, 40000000u, &mhz), FS_ERR_ARG);
}

static void rcount_fits_both_channels_in_one_period(void **state)
{
    uint16_t rcount = 0;
    uint32_t rates[] = {1, 30, 100, 1000, 2000};
    size_t i;
    (void)state;
    for (i = 0; i < sizeof rates / sizeof rates[0]; ++i) {
        double conversion_s, period_s = 1.0 / rates[i];
        assert_int_equal(ldc1612_rcount_for_rate(40000000u, (uint16_t)rates[i], &rcount), FS_OK);
        conversion_s = 2.0 * ((16.0 * rcount + 4.0 + 16.0 * LDC1612_SETTLECOUNT) / 40e6 + 692e-9);
        assert_true(conversion_s < period_s);
        assert_true(rcount == 0xFFFF || conversion_s > 0.8 * period_s);
    }
    assert_int_equal(ldc1612_rcount_for_rate(40000000u, 30, &rcount), FS_OK);
    assert_int_equal(rcount, 37465);
    assert_int_equal(ldc1612_rcount_for_rate(40000000u, 60000u, &rcount), FS_ERR_RANGE);
    assert_int_equal(ldc1612_rcount_for_rate(40000000u, 0, &rcount), FS_ERR_ARG);
}

static void config_sequence_starts_asleep_and_ends_active(void **state)
{
    ldc1612_reg_write_t writes[LDC1612_CONFIG_LEN];
    (void)state;
    assert_int_equal(ldc1612_build_config(40000000u, 30, writes), FS_OK);
    assert_int_equal(writes[0].reg, LDC1612_REG_CONFIG);
    assert_true(writes[0].value & 0x2000u);
    assert_int_equal(writes[LDC1612_CONFIG_LEN - 1].reg, LDC1612_REG_CONFIG);
    assert_false(writes[LDC1612_CONFIG_LEN - 1].value & 0x2000u);
    assert_int_equal(writes[1].reg, LDC1612_REG_RCOUNT0);
    assert_int_equal(writes[1].value, 37465);
    assert_int_equal(writes[5].value, 0x2001);
    assert_int_equal(writes[10].reg, LDC1612_REG_MUX_CONFIG);
    assert_int_equal(writes[10].value & 0x8000u, 0x8000u);
    assert_int_equal(ldc1612_build_config(40000000u, 60000u, writes), FS_ERR_RANGE);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(decode_joins_28_bits_and_splits_error_flags),
        cmocka_unit_test(frequency_conversion_round_trips),
        cmocka_unit_test(rcount_fits_both_channels_in_one_period),
        cmocka_unit_test(config_sequence_starts_asleep_and_ends_active),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
