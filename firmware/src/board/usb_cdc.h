/* USB CDC transport through tinyusb (https://github.com/hathach/tinyusb, referenced by the
 * target build through TINYUSB_DIR, not copied). */
#ifndef USB_CDC_H
#define USB_CDC_H

#include <stddef.h>
#include <stdint.h>

#include "fs_status.h"

/* USB PHY, VUSB and the PLL from XT2 (4 MHz), then tinyusb. Needs the timer running
 * (board_millis) for the datasheet's 2 ms settling waits. */
fs_status_t usb_cdc_init(void);

/* Run the tinyusb device task; call from the main loop. */
void usb_cdc_task(void);

/* Whole buffer or nothing: FS_ERR_NOSPACE when the host is not reading fast enough. */
fs_status_t usb_cdc_write(void *context, const uint8_t *data, size_t len);

/* Copy up to cap received bytes into buffer; returns how many. */
size_t usb_cdc_read(uint8_t *buffer, size_t cap);

#endif
