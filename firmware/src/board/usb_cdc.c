#include "usb_cdc.h"

#include <msp430.h>

#include "board.h"
#include "tusb.h"

#define VUSB_TIMEOUT_MS 100u
#define PLL_LOCK_ATTEMPTS 50u

void usb_ubm_isr(void);

/* The USB interrupt only hands over to tinyusb, which queues the event for tud_task(). */
void __attribute__((interrupt(USB_UBM_VECTOR))) usb_ubm_isr(void)
{
    tud_int_handler(0);
}

static void wait_ms(uint32_t ms)
{
    uint32_t start = board_millis();
    while (board_millis() - start < ms) {
    }
}

fs_status_t usb_cdc_init(void)
{
    uint32_t start;
    uint16_t attempts = 0;

    USBKEYPID = USBKEY;
    USBPHYCTL |= PUSEL; /* D+/D- pins to the USB function */
    start = board_millis();
    while (!(USBPWRCTL & USBBGVBV)) {
        if (board_millis() - start > VUSB_TIMEOUT_MS) {
            USBKEYPID = 0;
            return FS_ERR_IO;
        }
    }
    wait_ms(2);
    USBPLLDIVB = USBPLL_SETCLK_4_0;
    USBPLLCTL = UPFDEN | UPLLEN;
    do {
        USBPLLIR &= ~USBOOLIFG;
        wait_ms(2);
        if (++attempts > PLL_LOCK_ATTEMPTS) {
            USBKEYPID = 0;
            return FS_ERR_IO;
        }
    } while (USBPLLIR & USBOOLIFG);
    USBKEYPID = 0;
    return tud_init(BOARD_TUD_RHPORT) ? FS_OK : FS_ERR_IO;
}

void usb_cdc_task(void)
{
    tud_task();
}

fs_status_t usb_cdc_write(void *context, const uint8_t *data, size_t len)
{
    (void)context;
    if (!tud_cdc_connected() || tud_cdc_write_available() < len) {
        return FS_ERR_NOSPACE;
    }
    if (tud_cdc_write(data, (uint32_t)len) != len) {
        return FS_ERR_IO;
    }
    (void)tud_cdc_write_flush();
    return FS_OK;
}

size_t usb_cdc_read(uint8_t *buffer, size_t cap)
{
    if (!tud_cdc_available()) {
        return 0;
    }
    return (size_t)tud_cdc_read(buffer, (uint32_t)cap);
}

uint32_t tusb_time_millis_api(void);

/* tinyusb's millisecond clock (CFG_TUSB_OS == OPT_OS_NONE). */
uint32_t tusb_time_millis_api(void)
{
    return board_millis();
}
