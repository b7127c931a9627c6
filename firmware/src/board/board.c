#include "board.h"

#include <msp430.h>
#include <stddef.h>

#define I2C_SPIN_LIMIT 20000u
#define SMCLK_HZ 8000000ul

static sample_queue_t *tick_queue;
static volatile uint32_t timer_overflows; /* high part of the 1 MHz time base */
static volatile uint64_t next_due_us;
static volatile uint32_t period_us;

static void set_vcore_up(uint16_t level)
{
    PMMCTL0_H = PMMPW_H;
    SVSMHCTL = SVSHE + SVSHRVL0 * level + SVMHE + SVSMHRRL0 * level;
    SVSMLCTL = SVSLE + SVMLE + SVSMLRRL0 * level;
    while ((PMMIFG & SVSMLDLYIFG) == 0) {
    }
    PMMIFG &= ~(SVMLVLRIFG + SVMLIFG);
    PMMCTL0_L = PMMCOREV0 * level;
    if (PMMIFG & SVMLIFG) {
        while ((PMMIFG & SVMLVLRIFG) == 0) {
        }
    }
    SVSMLCTL = SVSLE + SVSLRVL0 * level + SVMLE + SVSMLRRL0 * level;
    PMMCTL0_H = 0x00;
}

fs_status_t board_clocks_init(void)
{
    uint16_t spins = 0;

    WDTCTL = WDTPW | WDTHOLD;
    set_vcore_up(1);
    set_vcore_up(2);
    P5SEL |= BIT2 | BIT3; /* XT2 pins */
    UCSCTL6 &= ~XT2OFF;
    UCSCTL3 = SELREF__REFOCLK;
    __bis_SR_register(SCG0); /* FLL off while changing the DCO */
    UCSCTL0 = 0;
    UCSCTL1 = DCORSEL_5;
    UCSCTL2 = FLLD_1 | 243u; /* 32768 * (243 + 1) = 7.995 MHz */
    __bic_SR_register(SCG0);
    UCSCTL4 = SELA__REFOCLK | SELS__DCOCLKDIV | SELM__DCOCLKDIV;
    do {
        UCSCTL7 &= ~(XT2OFFG | XT1LFOFFG | DCOFFG);
        SFRIFG1 &= ~OFIFG;
        if (++spins == 0u) {
            return FS_ERR_IO; /* oscillator fault never cleared */
        }
    } while (SFRIFG1 & OFIFG);
    return FS_OK;
}

fs_status_t board_i2c_init(void)
{
    P4SEL |= BIT1 | BIT2;
    UCB1CTL1 |= UCSWRST;
    UCB1CTL0 = UCMST | UCMODE_3 | UCSYNC;
    UCB1CTL1 = UCSSEL_2 | UCSWRST;
    UCB1BR0 = (uint8_t)(SMCLK_HZ / 400000ul);
    UCB1BR1 = 0;
    UCB1CTL1 &= ~UCSWRST;
    return FS_OK;
}

static fs_status_t wait_flag(volatile uint8_t *reg, uint8_t flag)
{
    uint16_t spins;
    for (spins = 0; spins < I2C_SPIN_LIMIT; ++spins) {
        if (UCB1IFG & UCNACKIFG) {
            UCB1CTL1 |= UCTXSTP;
            UCB1IFG &= ~UCNACKIFG;
            return FS_ERR_IO;
        }
        if (*reg & flag) {
            return FS_OK;
        }
    }
    return FS_ERR_IO;
}

static fs_status_t wait_stop(void)
{
    uint16_t spins;
    for (spins = 0; spins < I2C_SPIN_LIMIT; ++spins) {
        if ((UCB1CTL1 & UCTXSTP) == 0) {
            return FS_OK;
        }
    }
    return FS_ERR_IO;
}

static fs_status_t send_register(uint8_t address, uint8_t reg)
{
    UCB1I2CSA = address;
    UCB1CTL1 |= UCTR | UCTXSTT;
    if (wait_flag(&UCB1IFG, UCTXIFG) != FS_OK) {
        return FS_ERR_IO;
    }
    UCB1TXBUF = reg;
    return wait_flag(&UCB1IFG, UCTXIFG);
}

fs_status_t board_i2c_write_reg(uint8_t address, uint8_t reg, uint16_t value)
{
    if (send_register(address, reg) != FS_OK) {
        return FS_ERR_IO;
    }
    UCB1TXBUF = (uint8_t)(value >> 8); /* LDC1612 registers are big-endian on the bus */
    if (wait_flag(&UCB1IFG, UCTXIFG) != FS_OK) {
        return FS_ERR_IO;
    }
    UCB1TXBUF = (uint8_t)(value & 0xFFu);
    if (wait_flag(&UCB1IFG, UCTXIFG) != FS_OK) {
        return FS_ERR_IO;
    }
    UCB1CTL1 |= UCTXSTP;
    return wait_stop();
}

fs_status_t board_i2c_read_reg(uint8_t address, uint8_t reg, uint16_t *value)
{
    uint8_t high;

    if (value == NULL) {
        return FS_ERR_ARG;
    }
    if (send_register(address, reg) != FS_OK) {
        return FS_ERR_IO;
    }
    UCB1CTL1 &= ~UCTR;
    UCB1CTL1 |= UCTXSTT; /* repeated start, receive */
    if (wait_flag(&UCB1IFG, UCRXIFG) != FS_OK) {
        return FS_ERR_IO;
    }
    UCB1CTL1 |= UCTXSTP; /* stop after the second byte */
    high = UCB1RXBUF;
    if (wait_flag(&UCB1IFG, UCRXIFG) != FS_OK) {
        return FS_ERR_IO;
    }
    *value = (uint16_t)(((uint16_t)high << 8) | UCB1RXBUF);
    return wait_stop();
}

fs_status_t board_timer_set_rate(uint16_t rate_hz)
{
    if (rate_hz == 0u) {
        return FS_ERR_RANGE;
    }
    __disable_interrupt();
    period_us = 1000000ul / rate_hz;
    __enable_interrupt();
    return FS_OK;
}

fs_status_t board_timer_start(sample_queue_t *queue, uint16_t rate_hz)
{
    fs_status_t status;

    if (queue == NULL) {
        return FS_ERR_ARG;
    }
    tick_queue = queue;
    status = board_timer_set_rate(rate_hz);
    if (status != FS_OK) {
        return status;
    }
    timer_overflows = 0;
    next_due_us = period_us;
    TA0CCR1 = (uint16_t)next_due_us;
    TA0CCTL1 = CCIE;
    TA0EX0 = TAIDEX_0;
    TA0CTL = TASSEL_2 | ID_3 | MC_2 | TACLR | TAIE; /* SMCLK / 8 = 1 MHz, continuous */
    __enable_interrupt();
    return FS_OK;
}

uint32_t board_millis(void)
{
    uint32_t high;
    uint16_t low;
    do { /* re-read if the timer overflowed in between */
        high = timer_overflows;
        low = TA0R;
    } while (high != timer_overflows);
    return (uint32_t)((((uint64_t)high << 16) | low) / 1000u);
}

void timer0_a1_isr(void);

/* Capture and queue only; the main loop reads the LDC1612 and sends the sample. */
void __attribute__((interrupt(TIMER0_A1_VECTOR))) timer0_a1_isr(void)
{
    switch (TA0IV) { /* reading TA0IV clears the flag it reports */
    case TA0IV_TACCR1:
        if ((uint32_t)(next_due_us >> 16) == timer_overflows) {
            (void)sample_queue_push(tick_queue, next_due_us); /* overflow is counted */
            next_due_us += period_us;
        }
        TA0CCR1 = (uint16_t)next_due_us;
        break;
    case TA0IV_TAIFG:
        ++timer_overflows;
        break;
    default:
        break;
    }
}
