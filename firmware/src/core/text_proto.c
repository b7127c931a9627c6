#include "text_proto.h"

#include <stdio.h>
#include <string.h>

#include "ldc1612.h"

static fs_status_t checked(int written, size_t cap, size_t *len)
{
    if (written < 0) {
        return FS_ERR_FORMAT;
    }
    if ((size_t)written >= cap) {
        return FS_ERR_NOSPACE;
    }
    *len = (size_t)written;
    return FS_OK;
}

fs_status_t text_format_sample(uint32_t active, uint32_t reference, char *out, size_t cap,
                               size_t *len)
{
    if (out == NULL || len == NULL) {
        return FS_ERR_ARG;
    }
    return checked(snprintf(out, cap, "%c%07lX %c%07lX\r\n", TEXT_TAG_ACTIVE,
                            (unsigned long)(active & LDC1612_DATA_MASK), TEXT_TAG_REFERENCE,
                            (unsigned long)(reference & LDC1612_DATA_MASK)),
                   cap, len);
}

fs_status_t text_format_info(const device_info_t *info, char *out, size_t cap, size_t *len)
{
    if (info == NULL || out == NULL || len == NULL) {
        return FS_ERR_ARG;
    }
    return checked(snprintf(out, cap, "#info proto=%u fw=%u.%u.%u sn=%s rate=%u mode=%s\r\n",
                            (unsigned)FRAME_PROTOCOL_VERSION, (unsigned)info->fw_major,
                            (unsigned)info->fw_minor, (unsigned)info->fw_patch, info->serial,
                            (unsigned)info->rate_hz, info->text_mode ? "text" : "framed"),
                   cap, len);
}

fs_status_t text_format_ack(uint8_t command, uint8_t status, char *out, size_t cap,
                            size_t *len)
{
    if (out == NULL || len == NULL) {
        return FS_ERR_ARG;
    }
    if (status == FS_OK) {
        return checked(snprintf(out, cap, "#ok %c\r\n", (char)command), cap, len);
    }
    return checked(snprintf(out, cap, "#err %c %u\r\n", (char)command, (unsigned)status), cap,
                   len);
}
