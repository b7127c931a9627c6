/* USB descriptors for the scalpel's CDC-ACM interface (tinyusb callbacks). */
#include <string.h>

#include "tusb.h"

#ifndef SCALPEL_SERIAL
#define SCALPEL_SERIAL "FS-0001"
#endif

#define USB_VID 0x2047u /* TI's vendor id, as on TI's MSP430 USB examples */
#define USB_PID 0x0300u
#define EPNUM_CDC_NOTIF 0x81
#define EPNUM_CDC_OUT 0x02
#define EPNUM_CDC_IN 0x82
#define CONFIG_TOTAL_LEN (TUD_CONFIG_DESC_LEN + TUD_CDC_DESC_LEN)

static const tusb_desc_device_t device_descriptor = {
    .bLength = sizeof(tusb_desc_device_t),
    .bDescriptorType = TUSB_DESC_DEVICE,
    .bcdUSB = 0x0200,
    .bDeviceClass = TUSB_CLASS_MISC,
    .bDeviceSubClass = MISC_SUBCLASS_COMMON,
    .bDeviceProtocol = MISC_PROTOCOL_IAD,
    .bMaxPacketSize0 = CFG_TUD_ENDPOINT0_SIZE,
    .idVendor = USB_VID,
    .idProduct = USB_PID,
    .bcdDevice = 0x0100,
    .iManufacturer = 0x01,
    .iProduct = 0x02,
    .iSerialNumber = 0x03,
    .bNumConfigurations = 0x01};

static const uint8_t configuration_descriptor[] = {
    TUD_CONFIG_DESCRIPTOR(1, 2, 0, CONFIG_TOTAL_LEN, 0x00, 100),
    TUD_CDC_DESCRIPTOR(0, 4, EPNUM_CDC_NOTIF, 8, EPNUM_CDC_OUT, EPNUM_CDC_IN, 64)};

static const char *const strings[] = {"", "forceskill", "Sensorised scalpel", SCALPEL_SERIAL,
                                      "Scalpel CDC"};

uint8_t const *tud_descriptor_device_cb(void)
{
    return (uint8_t const *)&device_descriptor;
}

uint8_t const *tud_descriptor_configuration_cb(uint8_t index)
{
    (void)index;
    return configuration_descriptor;
}

uint16_t const *tud_descriptor_string_cb(uint8_t index, uint16_t langid)
{
    static uint16_t utf16[32];
    size_t n;
    size_t i;
    (void)langid;
    if (index == 0) {
        utf16[1] = 0x0409; /* English (US) */
        n = 1;
    } else {
        const char *text;
        if (index >= sizeof strings / sizeof strings[0]) {
            return NULL;
        }
        text = strings[index];
        n = strlen(text);
        if (n > 31) {
            n = 31;
        }
        for (i = 0; i < n; ++i) {
            utf16[1 + i] = (uint8_t)text[i];
        }
    }
    utf16[0] = (uint16_t)((TUSB_DESC_STRING << 8) | (2 * n + 2));
    return utf16;
}
