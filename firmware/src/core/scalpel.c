#include "scalpel.h"

#include <string.h>

#include "ldc1612.h"
#include "text_proto.h"

fs_status_t scalpel_init(scalpel_t *scalpel, const scalpel_config_t *config)
{
    fs_status_t status;

    if (scalpel == NULL || config == NULL || config->write == NULL || config->serial == NULL) {
        return FS_ERR_ARG;
    }
    if (config->rate_hz < SCALPEL_RATE_MIN_HZ || config->rate_hz > SCALPEL_RATE_MAX_HZ ||
        strlen(config->serial) > FRAME_SERIAL_MAX) {
        return FS_ERR_RANGE;
    }
    memset(scalpel, 0, sizeof *scalpel);
    scalpel->config = *config;
    status = sensor_init(&scalpel->sensor, &config->sensor);
    if (status != FS_OK) {
        return status;
    }
    command_parser_init(&scalpel->parser);
    scalpel->info.fw_major = SCALPEL_FW_MAJOR;
    scalpel->info.fw_minor = SCALPEL_FW_MINOR;
    scalpel->info.fw_patch = SCALPEL_FW_PATCH;
    scalpel->info.rate_hz = config->rate_hz;
    scalpel->info.text_mode = config->protocol == SCALPEL_PROTOCOL_TEXT ? 1u : 0u;
    strcpy(scalpel->info.serial, config->serial);
    return FS_OK;
}

static bool is_text(const scalpel_t *scalpel)
{
    return scalpel->config.protocol == SCALPEL_PROTOCOL_TEXT;
}

static fs_status_t send(scalpel_t *scalpel, const void *data, size_t len)
{
    return scalpel->config.write(scalpel->config.context, (const uint8_t *)data, len);
}

static fs_status_t reply_ack(scalpel_t *scalpel, uint8_t command, fs_status_t result)
{
    uint8_t buffer[FRAME_WIRE_MAX + TEXT_LINE_MAX];
    size_t len = 0;
    fs_status_t status;

    if (is_text(scalpel)) {
        status = text_format_ack(command, (uint8_t)result, (char *)buffer, sizeof buffer, &len);
    } else {
        status = frame_encode_ack(command, (uint8_t)result, buffer, sizeof buffer, &len);
    }
    return status == FS_OK ? send(scalpel, buffer, len) : status;
}

static fs_status_t reply_info(scalpel_t *scalpel)
{
    uint8_t buffer[FRAME_WIRE_MAX + TEXT_LINE_MAX];
    size_t len = 0;
    fs_status_t status;

    if (is_text(scalpel)) {
        status = text_format_info(&scalpel->info, (char *)buffer, sizeof buffer, &len);
    } else {
        status = frame_encode_info(&scalpel->info, buffer, sizeof buffer, &len);
    }
    return status == FS_OK ? send(scalpel, buffer, len) : status;
}

static fs_status_t set_rate(scalpel_t *scalpel, uint32_t rate_hz)
{
    fs_status_t status = FS_OK;

    if (rate_hz < SCALPEL_RATE_MIN_HZ || rate_hz > SCALPEL_RATE_MAX_HZ) {
        return FS_ERR_RANGE;
    }
    if (scalpel->config.set_rate != NULL) {
        status = scalpel->config.set_rate(scalpel->config.context, (uint16_t)rate_hz);
    }
    if (status == FS_OK) {
        scalpel->info.rate_hz = (uint16_t)rate_hz;
    }
    return status;
}

static fs_status_t execute(scalpel_t *scalpel, const command_t *command)
{
    fs_status_t result = FS_OK;

    switch (command->kind) {
    case CMD_START:
        scalpel->streaming = true;
        /* the original text protocol answers '2' with samples only */
        return is_text(scalpel) ? FS_OK : reply_ack(scalpel, CMD_BYTE_START, FS_OK);
    case CMD_STOP:
        scalpel->streaming = false;
        return reply_ack(scalpel, CMD_BYTE_STOP, FS_OK);
    case CMD_TARE:
        result = sensor_request_tare(&scalpel->sensor);
        if (result == FS_OK) {
            ++scalpel->counters.tares;
        }
        return reply_ack(scalpel, CMD_BYTE_TARE, result);
    case CMD_INFO:
        return reply_info(scalpel);
    case CMD_SET_RATE:
        result = set_rate(scalpel, command->rate_hz);
        (void)reply_ack(scalpel, CMD_BYTE_RATE, result);
        return result;
    case CMD_NONE:
    default:
        return FS_OK;
    }
}

fs_status_t scalpel_receive(scalpel_t *scalpel, const uint8_t *bytes, size_t len)
{
    fs_status_t first = FS_OK;
    size_t i;

    if (scalpel == NULL || (bytes == NULL && len > 0u)) {
        return FS_ERR_ARG;
    }
    for (i = 0; i < len; ++i) {
        command_t command;
        fs_status_t status = command_parser_feed(&scalpel->parser, bytes[i], &command);
        if (status == FS_OK) {
            status = execute(scalpel, &command);
        } else {
            ++scalpel->counters.bad_commands;
            /* tell the host about printable mistakes; stray control bytes are only counted */
            if (bytes[i] >= 0x20u && bytes[i] < 0x7Fu) {
                (void)reply_ack(scalpel, bytes[i], status);
            }
        }
        if (first == FS_OK) {
            first = status;
        }
    }
    return first;
}

fs_status_t scalpel_process_sample(scalpel_t *scalpel, uint64_t time_us,
                                   scalpel_channel_raw_t active, scalpel_channel_raw_t reference)
{
    ldc1612_reading_t act;
    ldc1612_reading_t ref;
    fs_status_t decode_active;
    fs_status_t decode_reference;
    fs_status_t status;
    frame_sample_t sample;
    int32_t differential = 0;
    uint8_t buffer[FRAME_WIRE_MAX + TEXT_LINE_MAX];
    size_t len = 0;

    if (scalpel == NULL) {
        return FS_ERR_ARG;
    }
    decode_active = ldc1612_decode(active.msb, active.lsb, &act);
    decode_reference = ldc1612_decode(reference.msb, reference.lsb, &ref);
    status = sensor_update(&scalpel->sensor, act.data, ref.data, &differential,
                           &sample.compensated);
    if (status != FS_OK) {
        return status;
    }
    if (!scalpel->streaming) {
        return FS_OK;
    }
    sample.seq = scalpel->next_seq++;
    sample.time_us = time_us;
    sample.active_word = ldc1612_word(&act);
    sample.reference_word = ldc1612_word(&ref);
    if (is_text(scalpel)) {
        status = text_format_sample(act.data, ref.data, (char *)buffer, sizeof buffer, &len);
    } else {
        status = frame_encode_sample(&sample, buffer, sizeof buffer, &len);
    }
    if (status == FS_OK) {
        status = send(scalpel, buffer, len);
    }
    if (status != FS_OK) {
        ++scalpel->counters.samples_dropped;
        return status;
    }
    ++scalpel->counters.samples_sent;
    if (decode_active != FS_OK || decode_reference != FS_OK) {
        ++scalpel->counters.sensor_errors;
        return FS_ERR_SENSOR;
    }
    return FS_OK;
}

bool scalpel_is_streaming(const scalpel_t *scalpel)
{
    return scalpel != NULL && scalpel->streaming;
}

uint16_t scalpel_rate_hz(const scalpel_t *scalpel)
{
    return scalpel == NULL ? 0u : scalpel->info.rate_hz;
}
