#include "sample_queue.h"

#include <stddef.h>

void sample_queue_init(sample_queue_t *queue)
{
    if (queue != NULL) {
        queue->head = 0;
        queue->tail = 0;
        queue->overflows = 0;
    }
}

fs_status_t sample_queue_push(sample_queue_t *queue, uint64_t time_us)
{
    uint16_t head;

    if (queue == NULL) {
        return FS_ERR_ARG;
    }
    head = queue->head;
    if ((uint16_t)(head - queue->tail) >= SAMPLE_QUEUE_CAPACITY) {
        queue->overflows = (uint16_t)(queue->overflows + 1u);
        return FS_ERR_NOSPACE;
    }
    queue->time_us[head & (SAMPLE_QUEUE_CAPACITY - 1u)] = time_us;
    queue->head = (uint16_t)(head + 1u);
    return FS_OK;
}

fs_status_t sample_queue_pop(sample_queue_t *queue, uint64_t *time_us)
{
    uint16_t tail;

    if (queue == NULL || time_us == NULL) {
        return FS_ERR_ARG;
    }
    tail = queue->tail;
    if (tail == queue->head) {
        return FS_ERR_EMPTY;
    }
    *time_us = queue->time_us[tail & (SAMPLE_QUEUE_CAPACITY - 1u)];
    queue->tail = (uint16_t)(tail + 1u);
    return FS_OK;
}
