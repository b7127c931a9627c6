#include "ldc1612.h"

#define SWITCH_DELAY_NS 692u /* channel switch delay, datasheet */

fs_status_t ldc1612_rcount_for_rate(uint32_t fref_hz, uint16_t rate_hz, uint16_t *rcount)
{
    uint64_t budget;
    uint64_t overhead;
    uint64_t count;

    if (rcount == NULL || fref_hz == 0u || rate_hz == 0u) {
        return FS_ERR_ARG;
    }
    /* cycles of fref available per channel: 0.9 / (2 * rate) seconds */
    budget = ((uint64_t)fref_hz * 9u) / (20u * (uint64_t)rate_hz);
    overhead = (uint64_t)LDC1612_SETTLECOUNT * 16u +
               ((uint64_t)fref_hz * SWITCH_DELAY_NS) / 1000000000u + 5u + 4u;
    if (budget <= overhead) {
        return FS_ERR_RANGE;
    }
    count = (budget - overhead) / 16u;
    if (count < LDC1612_RCOUNT_MIN) {
        return FS_ERR_RANGE;
    }
    *rcount = (uint16_t)(count > 0xFFFFu ? 0xFFFFu : count);
    return FS_OK;
}

fs_status_t ldc1612_build_config(uint32_t fref_hz, uint16_t rate_hz,
                                 ldc1612_reg_write_t out[LDC1612_CONFIG_LEN])
{
    uint16_t rcount = 0;
    fs_status_t status;
    size_t n = 0;

    if (out == NULL) {
        return FS_ERR_ARG;
    }
    status = ldc1612_rcount_for_rate(fref_hz, rate_hz, &rcount);
    if (status != FS_OK) {
        return status;
    }
    out[n].reg = LDC1612_REG_CONFIG;
    out[n++].value = LDC1612_CONFIG_SLEEP;
    out[n].reg = LDC1612_REG_RCOUNT0;
    out[n++].value = rcount;
    out[n].reg = LDC1612_REG_RCOUNT1;
    out[n++].value = rcount;
    out[n].reg = LDC1612_REG_SETTLECOUNT0;
    out[n++].value = LDC1612_SETTLECOUNT;
    out[n].reg = LDC1612_REG_SETTLECOUNT1;
    out[n++].value = LDC1612_SETTLECOUNT;
    out[n].reg = LDC1612_REG_CLOCK_DIVIDERS0;
    out[n++].value = LDC1612_CLOCK_DIVIDERS;
    out[n].reg = LDC1612_REG_CLOCK_DIVIDERS1;
    out[n++].value = LDC1612_CLOCK_DIVIDERS;
    out[n].reg = LDC1612_REG_DRIVE_CURRENT0;
    out[n++].value = LDC1612_DRIVE_CURRENT;
    out[n].reg = LDC1612_REG_DRIVE_CURRENT1;
    out[n++].value = LDC1612_DRIVE_CURRENT;
    out[n].reg = LDC1612_REG_ERROR_CONFIG;
    out[n++].value = LDC1612_ERROR_CONFIG;
    out[n].reg = LDC1612_REG_MUX_CONFIG;
    out[n++].value = LDC1612_MUX_CONFIG;
    out[n].reg = LDC1612_REG_CONFIG;
    out[n++].value = LDC1612_CONFIG_ACTIVE;
    return n == LDC1612_CONFIG_LEN ? FS_OK : FS_ERR_ARG;
}

fs_status_t ldc1612_decode(uint16_t msb, uint16_t lsb, ldc1612_reading_t *out)
{
    if (out == NULL) {
        return FS_ERR_ARG;
    }
    out->errors = (uint8_t)((msb >> 12) & 0x0Fu);
    out->data = ((uint32_t)(msb & 0x0FFFu) << 16) | (uint32_t)lsb;
    if (out->errors != 0u || out->data == 0u || out->data == LDC1612_DATA_MASK) {
        return FS_ERR_SENSOR;
    }
    return FS_OK;
}

uint32_t ldc1612_word(const ldc1612_reading_t *reading)
{
    if (reading == NULL) {
        return 0u;
    }
    return ((uint32_t)(reading->errors & 0x0Fu) << 28) | (reading->data & LDC1612_DATA_MASK);
}

fs_status_t ldc1612_frequency_mhz(uint32_t data, uint32_t fref_hz, uint64_t *millihertz)
{
    if (millihertz == NULL || data > LDC1612_DATA_MASK) {
        return FS_ERR_ARG;
    }
    /* 28-bit data * 32-bit fref * 2 * 1000 does not fit in 64 bits: split the product. */
    *millihertz = (((uint64_t)data * fref_hz) >> 10) * (LDC1612_FIN_SEL * 1000u) >> 18;
    return FS_OK;
}

fs_status_t ldc1612_data_for_frequency(uint64_t millihertz, uint32_t fref_hz, uint32_t *data)
{
    uint64_t value;

    if (data == NULL || fref_hz == 0u) {
        return FS_ERR_ARG;
    }
    value = ((millihertz << 18) / (LDC1612_FIN_SEL * 1000u) << 10) / fref_hz;
    if (value > LDC1612_DATA_MASK) {
        return FS_ERR_RANGE;
    }
    *data = (uint32_t)value;
    return FS_OK;
}
