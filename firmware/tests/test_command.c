/* Command parsing and the ISR -> main loop sample queue. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "command.h"
#include "sample_queue.h"

static command_t feed_all(command_parser_t *p, const char *text, fs_status_t *last)
{
    command_t out = {CMD_NONE, 0};
    command_t seen = {CMD_NONE, 0};
    size_t i;
    for (i = 0; i < strlen(text); ++i) {
        *last = command_parser_feed(p, (uint8_t)text[i], &out);
        if (out.kind != CMD_NONE) {
            seen = out;
        }
    }
    return seen;
}

static void single_byte_commands(void **state)
{
    command_parser_t p;
    command_t out;
    (void)state;
    command_parser_init(&p);
    assert_int_equal(command_parser_feed(&p, '2', &out), FS_OK);
    assert_int_equal(out.kind, CMD_START);
    assert_int_equal(command_parser_feed(&p, 's', &out), FS_OK);
    assert_int_equal(out.kind, CMD_STOP);
    assert_int_equal(command_parser_feed(&p, 't', &out), FS_OK);
    assert_int_equal(out.kind, CMD_TARE);
    assert_int_equal(command_parser_feed(&p, 'i', &out), FS_OK);
    assert_int_equal(out.kind, CMD_INFO);
    assert_int_equal(command_parser_feed(&p, '\n', &out), FS_OK);
    assert_int_equal(out.kind, CMD_NONE);
    assert_int_equal(command_parser_feed(&p, 'Q', &out), FS_ERR_UNKNOWN);
    assert_int_equal(out.kind, CMD_NONE);
}

static void set_rate_parses_decimal_digits(void **state)
{
    command_parser_t p;
    command_t seen;
    fs_status_t last = FS_OK;
    (void)state;
    command_parser_init(&p);
    seen = feed_all(&p, "r1000\r", &last);
    assert_int_equal(last, FS_OK);
    assert_int_equal(seen.kind, CMD_SET_RATE);
    assert_int_equal(seen.rate_hz, 1000);
    seen = feed_all(&p, "r30\n2", &last);
    assert_int_equal(seen.kind, CMD_START);
}

static void malformed_rate_resets_the_parser(void **state)
{
    command_parser_t p;
    command_t out;
    fs_status_t last = FS_OK;
    (void)state;
    command_parser_init(&p);
    (void)feed_all(&p, "r12x", &last);
    assert_int_equal(last, FS_ERR_FORMAT);
    assert_int_equal(command_parser_feed(&p, '2', &out), FS_OK);
    assert_int_equal(out.kind, CMD_START);
    (void)feed_all(&p, "r123456", &last);
    assert_int_equal(last, FS_ERR_FORMAT);
    (void)feed_all(&p, "r\n", &last);
    assert_int_equal(last, FS_ERR_FORMAT);
}

static void queue_is_fifo_and_reports_overflow(void **state)
{
    sample_queue_t q;
    uint64_t t = 0;
    uint64_t i;
    (void)state;
    sample_queue_init(&q);
    assert_int_equal(sample_queue_pop(&q, &t), FS_ERR_EMPTY);
    for (i = 0; i < SAMPLE_QUEUE_CAPACITY; ++i) {
        assert_int_equal(sample_queue_push(&q, i * 1000u), FS_OK);
    }
    assert_int_equal(sample_queue_push(&q, 1u), FS_ERR_NOSPACE);
    assert_int_equal(q.overflows, 1);
    for (i = 0; i < SAMPLE_QUEUE_CAPACITY; ++i) {
        assert_int_equal(sample_queue_pop(&q, &t), FS_OK);
        assert_int_equal(t, i * 1000u);
    }
    assert_int_equal(sample_queue_pop(&q, &t), FS_ERR_EMPTY);
}

static void queue_indices_wrap(void **state)
{
    sample_queue_t q;
    uint64_t t = 0;
    uint32_t i;
    (void)state;
    sample_queue_init(&q);
    for (i = 0; i < 70000u; ++i) { /* beyond the 16-bit index range */
        assert_int_equal(sample_queue_push(&q, i), FS_OK);
        assert_int_equal(sample_queue_pop(&q, &t), FS_OK);
        assert_int_equal(t, i);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(single_byte_commands),
        cmocka_unit_test(set_rate_parses_decimal_digits),
        cmocka_unit_test(malformed_rate_resets_the_parser),
        cmocka_unit_test(queue_is_fifo_and_reports_overflow),
        cmocka_unit_test(queue_indices_wrap),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
