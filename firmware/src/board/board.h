/* MSP430F5528 board layer: the only code that touches registers. Built by `make target`
 * with msp430-elf-gcc; never compiled on the host. */
#ifndef BOARD_H
#define BOARD_H

#include <stdint.h>

#include "fs_status.h"
#include "sample_queue.h"

/* Vcore level 2, XT2 4 MHz (USB PLL reference), MCLK = SMCLK = 8 MHz from the FLL on REFO. */
fs_status_t board_clocks_init(void);

/* USCI_B1 as I2C master at 400 kHz on P4.1 (SDA) / P4.2 (SCL). */
fs_status_t board_i2c_init(void);
fs_status_t board_i2c_write_reg(uint8_t address, uint8_t reg, uint16_t value);
fs_status_t board_i2c_read_reg(uint8_t address, uint8_t reg, uint16_t *value);

/* TA0 free-running at 1 MHz: the CCR1 interrupt pushes the capture time (us since boot)
 * of every sample tick to queue and nothing else. */
fs_status_t board_timer_start(sample_queue_t *queue, uint16_t rate_hz);
fs_status_t board_timer_set_rate(uint16_t rate_hz);

/* Milliseconds since board_timer_start, from the same 1 MHz time base. */
uint32_t board_millis(void);

#endif
