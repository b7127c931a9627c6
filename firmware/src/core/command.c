#include "command.h"

#include <stddef.h>

void command_parser_init(command_parser_t *parser)
{
    if (parser != NULL) {
        parser->in_rate = 0;
        parser->digits = 0;
        parser->value = 0;
    }
}

static fs_status_t feed_rate_digit(command_parser_t *parser, uint8_t byte, command_t *out)
{
    if (byte >= '0' && byte <= '9') {
        if (parser->digits >= CMD_RATE_MAX_DIGITS) {
            command_parser_init(parser);
            return FS_ERR_FORMAT;
        }
        parser->value = parser->value * 10u + (uint32_t)(byte - '0');
        ++parser->digits;
        return FS_OK;
    }
    if ((byte == '\r' || byte == '\n') && parser->digits > 0u) {
        out->kind = CMD_SET_RATE;
        out->rate_hz = parser->value;
        command_parser_init(parser);
        return FS_OK;
    }
    command_parser_init(parser);
    return FS_ERR_FORMAT;
}

fs_status_t command_parser_feed(command_parser_t *parser, uint8_t byte, command_t *out)
{
    if (parser == NULL || out == NULL) {
        return FS_ERR_ARG;
    }
    out->kind = CMD_NONE;
    out->rate_hz = 0;
    if (parser->in_rate) {
        return feed_rate_digit(parser, byte, out);
    }
    switch (byte) {
    case CMD_BYTE_START:
        out->kind = CMD_START;
        return FS_OK;
    case CMD_BYTE_STOP:
        out->kind = CMD_STOP;
        return FS_OK;
    case CMD_BYTE_TARE:
        out->kind = CMD_TARE;
        return FS_OK;
    case CMD_BYTE_INFO:
        out->kind = CMD_INFO;
        return FS_OK;
    case CMD_BYTE_RATE:
        parser->in_rate = 1;
        return FS_OK;
    case '\r':
    case '\n':
    case ' ':
    case '\t':
        return FS_OK;
    default:
        return FS_ERR_UNKNOWN;
    }
}
