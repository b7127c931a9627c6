/* Framed protocol (device -> host): body = type | payload | CRC-16/CCITT-FALSE (big-endian)
 * over type and payload; on the wire COBS(body) followed by one 0x00 delimiter.
 * Multi-byte payload fields are little-endian. Full description in PROTOCOL.md. */
#ifndef FRAME_H
#define FRAME_H

#include <stddef.h>
#include <stdint.h>

#include "cobs.h"
#include "fs_status.h"

#define FRAME_PROTOCOL_VERSION 1u

#define FRAME_TYPE_SAMPLE 0x01u
#define FRAME_TYPE_INFO 0x02u
#define FRAME_TYPE_ACK 0x03u

#define FRAME_SAMPLE_PAYLOAD_LEN 24u
#define FRAME_SERIAL_MAX 24u
#define FRAME_INFO_PAYLOAD_MAX (7u + FRAME_SERIAL_MAX)
#define FRAME_ACK_PAYLOAD_LEN 2u
#define FRAME_BODY_MAX (1u + FRAME_INFO_PAYLOAD_MAX + 2u)
/* Longest frame on the wire, delimiter included. */
#define FRAME_WIRE_MAX (COBS_MAX_ENCODED(FRAME_BODY_MAX) + 1u)

typedef struct {
    uint32_t seq;            /* increments by one per sample taken while streaming */
    uint64_t time_us;        /* device time of the capture, microseconds since power-up */
    uint32_t active_word;    /* LDC1612 errors << 28 | 28-bit data, channel 0 (active) */
    uint32_t reference_word; /* same for channel 1 (reference) */
    int32_t compensated;     /* active - reference - baseline (tare and drift), counts */
} frame_sample_t;

typedef struct {
    uint8_t fw_major;
    uint8_t fw_minor;
    uint8_t fw_patch;
    uint16_t rate_hz;
    uint8_t text_mode;   /* 1 when the device streams the text protocol */
    char serial[FRAME_SERIAL_MAX + 1u]; /* NUL-terminated ASCII serial number */
} device_info_t;

/* Each encoder writes one complete wire frame (COBS body and 0x00) into out. */
fs_status_t frame_encode_sample(const frame_sample_t *sample, uint8_t *out, size_t cap,
                                size_t *len);
fs_status_t frame_encode_info(const device_info_t *info, uint8_t *out, size_t cap,
                              size_t *len);
fs_status_t frame_encode_ack(uint8_t command, uint8_t status, uint8_t *out, size_t cap,
                             size_t *len);

/* Decode one wire frame without its 0x00 delimiter into type and payload.
 * FS_ERR_FORMAT for bad COBS or a body shorter than type + CRC, FS_ERR_CRC on mismatch. */
fs_status_t frame_decode(const uint8_t *wire, size_t len, uint8_t *type, uint8_t *payload,
                         size_t cap, size_t *payload_len);

#endif
