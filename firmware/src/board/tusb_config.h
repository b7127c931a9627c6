/* tinyusb configuration: one CDC-ACM interface on the MSP430x5xx full-speed device port. */
#ifndef TUSB_CONFIG_H
#define TUSB_CONFIG_H

#define CFG_TUSB_MCU OPT_MCU_MSP430x5xx
#define CFG_TUSB_OS OPT_OS_NONE
#define CFG_TUD_ENABLED 1
#define BOARD_TUD_RHPORT 0
#define CFG_TUSB_RHPORT0_MODE (OPT_MODE_DEVICE | OPT_MODE_FULL_SPEED)
#define CFG_TUD_ENDPOINT0_SIZE 8 /* the MSP430x5xx USB module's EP0 is 8 bytes */
#define CFG_TUD_CDC 1
#define CFG_TUD_CDC_RX_BUFSIZE 64
#define CFG_TUD_CDC_TX_BUFSIZE 512 /* about 17 framed samples */
#define CFG_TUD_CDC_EP_BUFSIZE 64

#endif
