#include "cobs.h"

fs_status_t cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap,
                        size_t *out_len)
{
    size_t read = 0;
    size_t write = 1;
    size_t code_at = 0;
    uint8_t code = 1;

    if ((in == NULL && len > 0) || out == NULL || out_len == NULL) {
        return FS_ERR_ARG;
    }
    if (out_cap < COBS_MAX_ENCODED(len)) {
        return FS_ERR_NOSPACE;
    }
    while (read < len) {
        if (in[read] == 0) {
            out[code_at] = code;
            code_at = write++;
            code = 1;
        } else {
            out[write++] = in[read];
            ++code;
            if (code == 0xFF) {
                out[code_at] = code;
                code_at = write++;
                code = 1;
            }
        }
        ++read;
    }
    out[code_at] = code;
    *out_len = write;
    return FS_OK;
}

fs_status_t cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t out_cap,
                        size_t *out_len)
{
    size_t read = 0;
    size_t write = 0;

    if ((in == NULL && len > 0) || out == NULL || out_len == NULL) {
        return FS_ERR_ARG;
    }
    while (read < len) {
        uint8_t code = in[read++];
        uint8_t i;
        if (code == 0 || read + code - 1u > len) {
            return FS_ERR_FORMAT;
        }
        for (i = 1; i < code; ++i) {
            if (in[read] == 0) {
                return FS_ERR_FORMAT;
            }
            if (write >= out_cap) {
                return FS_ERR_NOSPACE;
            }
            out[write++] = in[read++];
        }
        if (code != 0xFF && read < len) {
            if (write >= out_cap) {
                return FS_ERR_NOSPACE;
            }
            out[write++] = 0;
        }
    }
    *out_len = write;
    return FS_OK;
}
