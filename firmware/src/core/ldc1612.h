/* TI LDC1612 inductance-to-digital converter: register map, the configuration the scalpel
 * uses (two channels in autoscan: CH0 active coil, CH1 reference coil) and conversion of
 * the 28-bit DATA registers. Pure values, no register access (that is the board layer). */
#ifndef LDC1612_H
#define LDC1612_H

#include <stddef.h>
#include <stdint.h>

#include "fs_status.h"

#define LDC1612_I2C_ADDR 0x2Au /* 7-bit address with ADDR pin low (0x2B when high) */

/* Register addresses (LDC1612 datasheet SNOSCY9, table 'Register List'). */
enum {
    LDC1612_REG_DATA0_MSB = 0x00,
    LDC1612_REG_DATA0_LSB = 0x01,
    LDC1612_REG_DATA1_MSB = 0x02,
    LDC1612_REG_DATA1_LSB = 0x03,
    LDC1612_REG_RCOUNT0 = 0x08,
    LDC1612_REG_RCOUNT1 = 0x09,
    LDC1612_REG_SETTLECOUNT0 = 0x10,
    LDC1612_REG_SETTLECOUNT1 = 0x11,
    LDC1612_REG_CLOCK_DIVIDERS0 = 0x14,
    LDC1612_REG_CLOCK_DIVIDERS1 = 0x15,
    LDC1612_REG_STATUS = 0x18,
    LDC1612_REG_ERROR_CONFIG = 0x19,
    LDC1612_REG_CONFIG = 0x1A,
    LDC1612_REG_MUX_CONFIG = 0x1B,
    LDC1612_REG_RESET_DEV = 0x1C,
    LDC1612_REG_DRIVE_CURRENT0 = 0x1E,
    LDC1612_REG_DRIVE_CURRENT1 = 0x1F,
    LDC1612_REG_MANUFACTURER_ID = 0x7E,
    LDC1612_REG_DEVICE_ID = 0x7F
};

#define LDC1612_MANUFACTURER_ID 0x5449u /* "TI" */
#define LDC1612_DEVICE_ID 0x3055u

/* Error flags in DATAx_MSB bits 15..12, kept in the same order (bit 3 = under-range). */
#define LDC1612_ERR_UNDER_RANGE 0x8u
#define LDC1612_ERR_OVER_RANGE 0x4u
#define LDC1612_ERR_WATCHDOG 0x2u
#define LDC1612_ERR_AMPLITUDE 0x1u

#define LDC1612_DATA_MASK 0x0FFFFFFFul /* 28-bit conversion result */

/* Fixed configuration values (see PROTOCOL.md, 'LDC1612 configuration'). */
#define LDC1612_SETTLECOUNT 0x0020u   /* 32*16/fref = 12.8 us at 40 MHz (coil Q < 35) */
#define LDC1612_FIN_SEL 2u            /* sensor clock / 2 (valid for 2.985 MHz) */
#define LDC1612_FREF_DIVIDER 1u       /* fref = CLKIN */
#define LDC1612_CLOCK_DIVIDERS ((uint16_t)((LDC1612_FIN_SEL << 12) | LDC1612_FREF_DIVIDER))
#define LDC1612_ERROR_CONFIG 0xF801u  /* UR/OR/WD/AH/AL to DATA, DRDY on INTB */
#define LDC1612_MUX_CONFIG 0x820Du    /* autoscan CH0,CH1; deglitch 10 MHz */
#define LDC1612_CONFIG_SLEEP 0x3601u  /* external CLKIN, RP override, sleep while configuring */
#define LDC1612_CONFIG_ACTIVE 0x1601u /* same, sleep cleared: starts conversions */
#define LDC1612_DRIVE_CURRENT 0x7C00u /* IDRIVE = 15; tune on the bench for 1.2-1.8 V */
#define LDC1612_RCOUNT_MIN 0x0008u
#define LDC1612_CONFIG_LEN 12u

typedef struct {
    uint8_t reg;
    uint16_t value;
} ldc1612_reg_write_t;

typedef struct {
    uint32_t data;  /* 28-bit conversion result */
    uint8_t errors; /* LDC1612_ERR_* flags */
} ldc1612_reading_t;

/* Reference count per channel so that both channels convert within 90 % of one sample
 * period at rate_hz (conversion (16*RCOUNT+4)/fref, plus settling and switching).
 * FS_ERR_RANGE when the rate is too high for RCOUNT >= LDC1612_RCOUNT_MIN. */
fs_status_t ldc1612_rcount_for_rate(uint32_t fref_hz, uint16_t rate_hz, uint16_t *rcount);

/* The register writes, in order, that configure both channels for rate_hz: sleep, per
 * channel RCOUNT/SETTLECOUNT/CLOCK_DIVIDERS/DRIVE_CURRENT, ERROR_CONFIG, MUX_CONFIG, and
 * finally CONFIG with sleep cleared. out must hold LDC1612_CONFIG_LEN entries. */
fs_status_t ldc1612_build_config(uint32_t fref_hz, uint16_t rate_hz,
                                 ldc1612_reg_write_t out[LDC1612_CONFIG_LEN]);

/* Split DATAx_MSB/DATAx_LSB (MSB read first) into the 28-bit value and error flags.
 * Returns FS_ERR_SENSOR when an error flag is set or the value is saturated (0 or
 * 0x0FFFFFFF); out is filled in every case. */
fs_status_t ldc1612_decode(uint16_t msb, uint16_t lsb, ldc1612_reading_t *out);

/* The channel word used on the wire: errors in bits 31..28, data in bits 27..0. */
uint32_t ldc1612_word(const ldc1612_reading_t *reading);

/* Sensor frequency in millihertz: f = FIN_SEL * fref * DATA / 2^28. */
fs_status_t ldc1612_frequency_mhz(uint32_t data, uint32_t fref_hz, uint64_t *millihertz);

/* Inverse of ldc1612_frequency_mhz, used by the emulator's simulated LDC1612. */
fs_status_t ldc1612_data_for_frequency(uint64_t millihertz, uint32_t fref_hz, uint32_t *data);

#endif
