/* Scalpel firmware entry point: configure clocks, the LDC1612 and USB, then run the main
 * loop (USB task, host commands, one sample per queued timer tick). */
#include <stddef.h>

#include "board.h"
#include "ldc1612.h"
#include "sample_queue.h"
#include "scalpel.h"
#include "usb_cdc.h"

#ifndef SCALPEL_SERIAL
#define SCALPEL_SERIAL "FS-0001"
#endif
#ifdef SCALPEL_TEXT_PROTOCOL
#define SCALPEL_PROTOCOL SCALPEL_PROTOCOL_TEXT
#else
#define SCALPEL_PROTOCOL SCALPEL_PROTOCOL_FRAMED
#endif
#define LDC_FREF_HZ 40000000ul /* external oscillator on CLKIN */

static sample_queue_t ticks;
static scalpel_t scalpel;

static fs_status_t ldc_configure(uint16_t rate_hz)
{
    ldc1612_reg_write_t writes[LDC1612_CONFIG_LEN];
    fs_status_t status = ldc1612_build_config(LDC_FREF_HZ, rate_hz, writes);
    size_t i;
    for (i = 0; status == FS_OK && i < LDC1612_CONFIG_LEN; ++i) {
        status = board_i2c_write_reg(LDC1612_I2C_ADDR, writes[i].reg, writes[i].value);
    }
    return status;
}

static fs_status_t ldc_check_identity(void)
{
    uint16_t manufacturer = 0, device = 0;
    if (board_i2c_read_reg(LDC1612_I2C_ADDR, LDC1612_REG_MANUFACTURER_ID, &manufacturer) != FS_OK ||
        board_i2c_read_reg(LDC1612_I2C_ADDR, LDC1612_REG_DEVICE_ID, &device) != FS_OK) {
        return FS_ERR_IO;
    }
    return manufacturer == LDC1612_MANUFACTURER_ID && device == LDC1612_DEVICE_ID ? FS_OK
                                                                                    : FS_ERR_SENSOR;
}

static fs_status_t change_rate(void *context, uint16_t rate_hz)
{
    fs_status_t status;
    (void)context;
    status = ldc_configure(rate_hz);
    return status == FS_OK ? board_timer_set_rate(rate_hz) : status;
}

static fs_status_t read_channel(uint8_t msb_reg, uint8_t lsb_reg, scalpel_channel_raw_t *raw)
{
    /* MSB first: reading it latches the matching LSB */
    fs_status_t status = board_i2c_read_reg(LDC1612_I2C_ADDR, msb_reg, &raw->msb);
    return status == FS_OK ? board_i2c_read_reg(LDC1612_I2C_ADDR, lsb_reg, &raw->lsb) : status;
}

static void poll_host(void)
{
    uint8_t buffer[64];
    size_t n;
    while ((n = usb_cdc_read(buffer, sizeof buffer)) > 0) {
        (void)scalpel_receive(&scalpel, buffer, n); /* errors are answered to the host */
    }
}

static void process_ticks(void)
{
    uint64_t time_us;
    while (sample_queue_pop(&ticks, &time_us) == FS_OK) {
        scalpel_channel_raw_t active, reference;
        if (read_channel(LDC1612_REG_DATA0_MSB, LDC1612_REG_DATA0_LSB, &active) != FS_OK ||
            read_channel(LDC1612_REG_DATA1_MSB, LDC1612_REG_DATA1_LSB, &reference) != FS_OK) {
            /* a failed bus read becomes a sample with both error flags set, not silence */
            active.msb = reference.msb = (uint16_t)(LDC1612_ERR_WATCHDOG << 12);
            active.lsb = reference.lsb = 0;
        }
        (void)scalpel_process_sample(&scalpel, time_us, active, reference);
    }
}

int main(void)
{
    scalpel_config_t config;
    fs_status_t status = board_clocks_init();

    if (status == FS_OK) {
        status = board_i2c_init();
    }
    if (status == FS_OK) {
        status = ldc_check_identity();
    }
    if (status == FS_OK) {
        status = ldc_configure(SCALPEL_RATE_DEFAULT_HZ);
    }
    config.protocol = SCALPEL_PROTOCOL;
    config.rate_hz = SCALPEL_RATE_DEFAULT_HZ;
    config.serial = SCALPEL_SERIAL;
    config.sensor = sensor_default_config();
    config.write = usb_cdc_write;
    config.set_rate = change_rate;
    config.context = NULL;
    if (scalpel_init(&scalpel, &config) != FS_OK) {
        for (;;) {
            /* unreachable with the constants above; halt rather than run misconfigured */
        }
    }
    sample_queue_init(&ticks);
    if (board_timer_start(&ticks, SCALPEL_RATE_DEFAULT_HZ) != FS_OK || usb_cdc_init() != FS_OK) {
        for (;;) {
            /* no time base or no USB: nothing can be reported; the host sees no device */
        }
    }
    /* An LDC1612 fault at start-up (status != FS_OK) still streams: its reads fail and every
     * sample then carries the watchdog error flag, so the host sees the fault. */
    (void)status;
    for (;;) {
        usb_cdc_task();
        poll_host();
        process_ticks();
    }
}
