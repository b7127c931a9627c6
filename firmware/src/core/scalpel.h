/* The scalpel application: command handling and the per-sample pipeline
 * (LDC1612 decode -> differential, tare, drift -> frame or text line -> transport).
 * The board layer (or the emulator) feeds it received bytes and raw register values and
 * supplies the transport write and the rate change as callbacks. */
#ifndef SCALPEL_H
#define SCALPEL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "command.h"
#include "frame.h"
#include "fs_status.h"
#include "sensor.h"

#define SCALPEL_FW_MAJOR 1u
#define SCALPEL_FW_MINOR 0u
#define SCALPEL_FW_PATCH 0u
#define SCALPEL_RATE_MIN_HZ 1u
#define SCALPEL_RATE_MAX_HZ 2000u
#define SCALPEL_RATE_DEFAULT_HZ 30u

typedef enum { SCALPEL_PROTOCOL_FRAMED = 0, SCALPEL_PROTOCOL_TEXT = 1 } scalpel_protocol_t;

/* Write len bytes to the host; FS_ERR_NOSPACE when the transport cannot take them now. */
typedef fs_status_t (*scalpel_write_fn)(void *context, const uint8_t *data, size_t len);
/* Reprogram sampling (timer period, LDC1612 RCOUNT) for a new rate. */
typedef fs_status_t (*scalpel_rate_fn)(void *context, uint16_t rate_hz);

typedef struct {
    scalpel_protocol_t protocol;
    uint16_t rate_hz;
    const char *serial; /* at most FRAME_SERIAL_MAX ASCII characters */
    sensor_config_t sensor;
    scalpel_write_fn write;
    scalpel_rate_fn set_rate; /* may be NULL when the rate is fixed */
    void *context;
} scalpel_config_t;

typedef struct {
    uint16_t msb; /* DATAx_MSB */
    uint16_t lsb; /* DATAx_LSB */
} scalpel_channel_raw_t;

typedef struct {
    uint32_t samples_sent;
    uint32_t samples_dropped; /* transport full: the host sees a sequence gap */
    uint32_t sensor_errors;
    uint32_t bad_commands;
    uint32_t tares; /* tare commands accepted (the emulator's --wait-for-tare reads it) */
} scalpel_counters_t;

typedef struct {
    scalpel_config_t config;
    device_info_t info;
    command_parser_t parser;
    sensor_state_t sensor;
    bool streaming;
    uint32_t next_seq;
    scalpel_counters_t counters;
} scalpel_t;

fs_status_t scalpel_init(scalpel_t *scalpel, const scalpel_config_t *config);

/* Parse and execute host bytes. Returns the first failure (the rest is still processed). */
fs_status_t scalpel_receive(scalpel_t *scalpel, const uint8_t *bytes, size_t len);

/* One sample captured at time_us. Sent only while streaming (seq then increments even if
 * the transport drops it). FS_ERR_SENSOR when the LDC1612 flagged an error (the sample is
 * still sent, with its error bits). */
fs_status_t scalpel_process_sample(scalpel_t *scalpel, uint64_t time_us,
                                   scalpel_channel_raw_t active, scalpel_channel_raw_t reference);

bool scalpel_is_streaming(const scalpel_t *scalpel);
uint16_t scalpel_rate_hz(const scalpel_t *scalpel);

#endif
