/* Consistent Overhead Byte Stuffing (Cheshire & Baker 1999): removes every 0x00 from a
 * buffer so that 0x00 can delimit frames on the wire and a receiver resynchronises at the
 * next 0x00 after any garbage. */
#ifndef COBS_H
#define COBS_H

#include <stddef.h>
#include <stdint.h>

#include "fs_status.h"

/* Worst-case encoded size of len bytes (without the trailing 0x00 delimiter). */
#define COBS_MAX_ENCODED(len) ((len) + ((len) / 254u) + 1u)

/* Encode len bytes of in into out (no delimiter appended). FS_ERR_NOSPACE if out_cap is
 * too small. */
fs_status_t cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap,
                        size_t *out_len);

/* Decode one encoded block (delimiter excluded). FS_ERR_FORMAT if it contains 0x00 or a
 * code byte points past the end; FS_ERR_NOSPACE if out_cap is too small. */
fs_status_t cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap,
                        size_t *out_len);

#endif
