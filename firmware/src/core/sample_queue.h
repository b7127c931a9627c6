/* Single-producer single-consumer ring of capture timestamps: the timer ISR pushes the
 * time of each sample tick, the main loop pops it, reads the LDC1612 and emits the frame.
 * Indices are 16-bit so that reads and writes are atomic on the MSP430. */
#ifndef SAMPLE_QUEUE_H
#define SAMPLE_QUEUE_H

#include <stdint.h>

#include "fs_status.h"

#define SAMPLE_QUEUE_CAPACITY 32u /* power of two */

typedef struct {
    uint64_t time_us[SAMPLE_QUEUE_CAPACITY];
    volatile uint16_t head; /* written by the producer only */
    volatile uint16_t tail; /* written by the consumer only */
    volatile uint16_t overflows;
} sample_queue_t;

void sample_queue_init(sample_queue_t *queue);

/* FS_ERR_NOSPACE (and the overflow counter incremented) when full. */
fs_status_t sample_queue_push(sample_queue_t *queue, uint64_t time_us);

/* FS_ERR_EMPTY when there is nothing to pop. */
fs_status_t sample_queue_pop(sample_queue_t *queue, uint64_t *time_us);

#endif
