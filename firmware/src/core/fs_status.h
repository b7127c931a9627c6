/* Status codes returned by every firmware function that can fail. */
#ifndef FS_STATUS_H
#define FS_STATUS_H

typedef enum {
    FS_OK = 0,          /* success */
    FS_ERR_ARG = 1,     /* null pointer or invalid argument */
    FS_ERR_RANGE = 2,   /* value outside the supported range (e.g. sample rate) */
    FS_ERR_NOSPACE = 3, /* output buffer or queue full */
    FS_ERR_EMPTY = 4,   /* queue empty, nothing to do */
    FS_ERR_SENSOR = 5,  /* LDC1612 reported an error bit or a saturated reading */
    FS_ERR_FORMAT = 6,  /* malformed input (frame, command argument) */
    FS_ERR_CRC = 7,     /* CRC mismatch */
    FS_ERR_UNKNOWN = 8, /* unknown command byte */
    FS_ERR_IO = 9       /* bus or transport failure (board layer) */
} fs_status_t;

#endif
