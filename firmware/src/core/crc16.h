/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0x0000,
 * check value ("123456789") 0x29B1. */
#ifndef CRC16_H
#define CRC16_H

#include <stddef.h>
#include <stdint.h>

#define CRC16_INIT 0xFFFFu

/* Continue a CRC over len more bytes; start with crc = CRC16_INIT. */
uint16_t crc16_update(uint16_t crc, const uint8_t *data, size_t len);

/* CRC-16/CCITT-FALSE of a whole buffer. */
uint16_t crc16_ccitt_false(const uint8_t *data, size_t len);

#endif
