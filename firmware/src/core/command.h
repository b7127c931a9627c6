/* Host -> device commands: unframed ASCII bytes, identical in both protocols.
 *   '2' start streaming (the original scalpel's start byte)
 *   's' stop streaming      't' tare      'i' info
 *   'r' <decimal digits> <CR or LF>   set the sample rate in Hz
 * CR, LF, space and tab between commands are ignored. */
#ifndef COMMAND_H
#define COMMAND_H

#include <stdint.h>

#include "fs_status.h"

#define CMD_BYTE_START '2'
#define CMD_BYTE_STOP 's'
#define CMD_BYTE_TARE 't'
#define CMD_BYTE_INFO 'i'
#define CMD_BYTE_RATE 'r'
#define CMD_RATE_MAX_DIGITS 5u

typedef enum {
    CMD_NONE = 0,
    CMD_START,
    CMD_STOP,
    CMD_TARE,
    CMD_INFO,
    CMD_SET_RATE
} command_kind_t;

typedef struct {
    command_kind_t kind;
    uint32_t rate_hz; /* CMD_SET_RATE only */
} command_t;

typedef struct {
    uint8_t in_rate;  /* collecting the digits of an 'r' command */
    uint8_t digits;
    uint32_t value;
} command_parser_t;

void command_parser_init(command_parser_t *parser);

/* Feed one byte. FS_OK with out->kind == CMD_NONE while a command is incomplete or on
 * ignored whitespace; FS_ERR_UNKNOWN for an unknown byte; FS_ERR_FORMAT for a rate
 * without digits, with a non-digit or with more than CMD_RATE_MAX_DIGITS digits (the
 * parser then resets). */
fs_status_t command_parser_feed(command_parser_t *parser, uint8_t byte, command_t *out);

#endif
