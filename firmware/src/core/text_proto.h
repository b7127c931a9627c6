/* The original text protocol: one line per sample, "A<hex> R<hex>\r\n", active coil first,
 * reference coil second, each a one-character tag and the channel's 28-bit reading in
 * upper-case hexadecimal. Replies to our extra commands are lines starting with '#',
 * which original host scripts never ask for. */
#ifndef TEXT_PROTO_H
#define TEXT_PROTO_H

#include <stddef.h>
#include <stdint.h>

#include "frame.h"
#include "fs_status.h"

#define TEXT_TAG_ACTIVE 'A'
#define TEXT_TAG_REFERENCE 'R'
#define TEXT_LINE_MAX 64u

/* "A0131C3A2 R0131B0F0\r\n": 7 hex digits per channel (data only, error bits dropped). */
fs_status_t text_format_sample(uint32_t active, uint32_t reference, char *out, size_t cap,
                               size_t *len);

/* "#info proto=1 fw=1.0.0 sn=FS-0001 rate=30 mode=text\r\n" */
fs_status_t text_format_info(const device_info_t *info, char *out, size_t cap, size_t *len);

/* "#ok t\r\n" or "#err r 2\r\n" (status is an fs_status_t code). */
fs_status_t text_format_ack(uint8_t command, uint8_t status, char *out, size_t cap,
                            size_t *len);

#endif
