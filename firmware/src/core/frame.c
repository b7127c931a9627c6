#include "frame.h"

#include <string.h>

#include "crc16.h"

static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    put_u16(p, (uint16_t)(v & 0xFFFFu));
    put_u16(p + 2, (uint16_t)(v >> 16));
}

static void put_u64(uint8_t *p, uint64_t v)
{
    put_u32(p, (uint32_t)(v & 0xFFFFFFFFu));
    put_u32(p + 4, (uint32_t)(v >> 32));
}

/* body[0..n) holds type and payload; append CRC, COBS-encode into out, add delimiter. */
static fs_status_t finish_frame(uint8_t *body, size_t n, uint8_t *out, size_t cap, size_t *len)
{
    uint16_t crc;
    size_t encoded = 0;
    fs_status_t status;

    if (out == NULL || len == NULL) {
        return FS_ERR_ARG;
    }
    crc = crc16_ccitt_false(body, n);
    body[n] = (uint8_t)(crc >> 8);
    body[n + 1] = (uint8_t)(crc & 0xFFu);
    if (cap < 1u) {
        return FS_ERR_NOSPACE;
    }
    status = cobs_encode(body, n + 2u, out, cap - 1u, &encoded);
    if (status != FS_OK) {
        return status;
    }
    out[encoded] = 0x00u;
    *len = encoded + 1u;
    return FS_OK;
}

fs_status_t frame_encode_sample(const frame_sample_t *sample, uint8_t *out, size_t cap,
                                size_t *len)
{
    uint8_t body[FRAME_BODY_MAX];

    if (sample == NULL) {
        return FS_ERR_ARG;
    }
    body[0] = FRAME_TYPE_SAMPLE;
    put_u32(body + 1, sample->seq);
    put_u64(body + 5, sample->time_us);
    put_u32(body + 13, sample->active_word);
    put_u32(body + 17, sample->reference_word);
    put_u32(body + 21, (uint32_t)sample->compensated);
    return finish_frame(body, 1u + FRAME_SAMPLE_PAYLOAD_LEN, out, cap, len);
}

fs_status_t frame_encode_info(const device_info_t *info, uint8_t *out, size_t cap,
                              size_t *len)
{
    uint8_t body[FRAME_BODY_MAX];
    size_t serial_len;

    if (info == NULL) {
        return FS_ERR_ARG;
    }
    serial_len = strlen(info->serial);
    if (serial_len > FRAME_SERIAL_MAX) {
        return FS_ERR_RANGE;
    }
    body[0] = FRAME_TYPE_INFO;
    body[1] = FRAME_PROTOCOL_VERSION;
    body[2] = info->fw_major;
    body[3] = info->fw_minor;
    body[4] = info->fw_patch;
    put_u16(body + 5, info->rate_hz);
    body[7] = info->text_mode;
    memcpy(body + 8, info->serial, serial_len);
    return finish_frame(body, 8u + serial_len, out, cap, len);
}

fs_status_t frame_encode_ack(uint8_t command, uint8_t status, uint8_t *out, size_t cap,
                             size_t *len)
{
    uint8_t body[FRAME_BODY_MAX];

    body[0] = FRAME_TYPE_ACK;
    body[1] = command;
    body[2] = status;
    return finish_frame(body, 1u + FRAME_ACK_PAYLOAD_LEN, out, cap, len);
}

fs_status_t frame_decode(const uint8_t *wire, size_t len, uint8_t *type, uint8_t *payload,
                         size_t cap, size_t *payload_len)
{
    uint8_t body[FRAME_BODY_MAX];
    size_t body_len = 0;
    uint16_t crc;
    fs_status_t status;

    if (wire == NULL || type == NULL || payload == NULL || payload_len == NULL) {
        return FS_ERR_ARG;
    }
    status = cobs_decode(wire, len, body, sizeof body, &body_len);
    if (status == FS_ERR_NOSPACE) {
        return FS_ERR_FORMAT;
    }
    if (status != FS_OK) {
        return status;
    }
    if (body_len < 3u) {
        return FS_ERR_FORMAT;
    }
    crc = crc16_ccitt_false(body, body_len - 2u);
    if (body[body_len - 2u] != (uint8_t)(crc >> 8) || body[body_len - 1u] != (uint8_t)crc) {
        return FS_ERR_CRC;
    }
    if (body_len - 3u > cap) {
        return FS_ERR_NOSPACE;
    }
    *type = body[0];
    memcpy(payload, body + 1, body_len - 3u);
    *payload_len = body_len - 3u;
    return FS_OK;
}
