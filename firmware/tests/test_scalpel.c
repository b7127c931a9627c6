/* The application: commands, streaming, sequence numbers and replies in both protocols. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "frame.h"
#include "scalpel.h"

typedef struct {
    uint8_t data[4096];
    size_t len;
    int refuse; /* simulate a full transport */
    uint16_t rate;
} sink_t;

static fs_status_t sink_write(void *context, const uint8_t *data, size_t len)
{
    sink_t *sink = context;
    if (sink->refuse || sink->len + len > sizeof sink->data) {
        return FS_ERR_NOSPACE;
    }
    memcpy(sink->data + sink->len, data, len);
    sink->len += len;
    return FS_OK;
}

static fs_status_t sink_rate(void *context, uint16_t rate_hz)
{
    ((sink_t *)context)->rate = rate_hz;
    return FS_OK;
}

static void start(scalpel_t *s, sink_t *sink, scalpel_protocol_t protocol)
{
    scalpel_config_t config;
    memset(sink, 0, sizeof *sink);
    config.protocol = protocol;
    config.rate_hz = 30;
    config.serial = "SN-1";
    config.sensor = sensor_default_config();
    config.write = sink_write;
    config.set_rate = sink_rate;
    config.context = sink;
    assert_int_equal(scalpel_init(s, &config), FS_OK);
}

static const scalpel_channel_raw_t ACTIVE = {0x0098, 0xD5A0};
static const scalpel_channel_raw_t REFERENCE = {0x0099, 0x16B8};

/* Decode the frames in sink; returns the number found, types and payloads in order. */
static size_t frames(const sink_t *sink, uint8_t types[], uint8_t payloads[][64])
{
    size_t start = 0, i, n = 0;
    for (i = 0; i < sink->len; ++i) {
        if (sink->data[i] == 0) {
            size_t payload_len = 0;
            assert_int_equal(frame_decode(sink->data + start, i - start, &types[n], payloads[n],
                                          64, &payload_len),
                             FS_OK);
            ++n;
            start = i + 1;
        }
    }
    return n;
}

static void nothing_is_sent_before_the_start_byte(void **state)
{
    scalpel_t s;
    sink_t sink;
    (void)state;
    start(&s, &sink, SCALPEL_PROTOCOL_FRAMED);
    assert_int_equal(scalpel_process_sample(&s, 0, ACTIVE, REFERENCE), FS_OK);
    assert_int_equal(sink.len, 0);
    assert_false(scalpel_is_streaming(&s));
}

static void framed_stream_has_consecutive_sequence_numbers(void **state)
{
    scalpel_t s;
    sink_t sink;
    uint8_t types[16];
    uint8_t payloads[16][64];
    size_t n, i;
    (void)state;
    start(&s, &sink, SCALPEL_PROTOCOL_FRAMED);
    assert_int_equal(scalpel_receive(&s, (const uint8_t *)"2", 1), FS_OK);
    for (i = 0; i < 3; ++i) {
        assert_int_equal(scalpel_process_sample(&s, 1000u * i, ACTIVE, REFERENCE), FS_OK);
    }
    sink.refuse = 1;
    assert_int_equal(scalpel_process_sample(&s, 3000u, ACTIVE, REFERENCE), FS_ERR_NOSPACE);
    sink.refuse = 0;
    assert_int_equal(scalpel_process_sample(&s, 4000u, ACTIVE, REFERENCE), FS_OK);
    n = frames(&sink, types, payloads);
    assert_int_equal(n, 5); /* ack + 4 samples */
    assert_int_equal(types[0], FRAME_TYPE_ACK);
    assert_int_equal(payloads[0][0], '2');
    assert_int_equal(payloads[1][0], 0);
    assert_int_equal(payloads[3][0], 2);
    assert_int_equal(payloads[4][0], 4); /* seq 3 was dropped by the transport */
    assert_int_equal(payloads[4][4] | (payloads[4][5] << 8), 4000);
    assert_int_equal(s.counters.samples_dropped, 1);
}

static void stop_tare_info_and_rate_are_answered(void **state)
{
    scalpel_t s;
    sink_t sink;
    uint8_t types[16];
    uint8_t payloads[16][64];
    (void)state;
    start(&s, &sink, SCALPEL_PROTOCOL_FRAMED);
    assert_int_equal(s.counters.tares, 0);
    assert_int_equal(scalpel_receive(&s, (const uint8_t *)"2str500\ni", 9), FS_OK);
    assert_false(scalpel_is_streaming(&s));
    assert_int_equal(s.counters.tares, 1); /* counted: the emulator's --wait-for-tare reads it */
    assert_int_equal(sink.rate, 500);
    assert_int_equal(scalpel_rate_hz(&s), 500);
    assert_int_equal(frames(&sink, types, payloads), 5);
    assert_int_equal(types[3], FRAME_TYPE_ACK);
    assert_int_equal(payloads[3][0], 'r');
    assert_int_equal(payloads[3][1], FS_OK);
    assert_int_equal(types[4], FRAME_TYPE_INFO);
    assert_int_equal(payloads[4][4] | (payloads[4][5] << 8), 500);
    assert_memory_equal(payloads[4] + 7, "SN-1", 4);
}

static void out_of_range_rate_is_refused(void **state)
{
    scalpel_t s;
    sink_t sink;
    uint8_t types[4];
    uint8_t payloads[4][64];
    (void)state;
    start(&s, &sink, SCALPEL_PROTOCOL_FRAMED);
    assert_int_equal(scalpel_receive(&s, (const uint8_t *)"r5000\n", 6), FS_ERR_RANGE);
    assert_int_equal(scalpel_rate_hz(&s), 30);
    assert_int_equal(frames(&sink, types, payloads), 1);
    assert_int_equal(payloads[0][1], FS_ERR_RANGE);
}

static void text_protocol_streams_lines_after_2(void **state)
{
    scalpel_t s;
    sink_t sink;
    (void)state;
    start(&s, &sink, SCALPEL_PROTOCOL_TEXT);
    assert_int_equal(scalpel_receive(&s, (const uint8_t *)"2", 1), FS_OK);
    assert_int_equal(sink.len, 0); /* the original device answers '2' with samples only */
    assert_int_equal(scalpel_process_sample(&s, 0, ACTIVE, REFERENCE), FS_OK);
    sink.data[sink.len] = 0;
    assert_string_equal((char *)sink.data, "A098D5A0 R09916B8\r\n");
    sink.len = 0;
    assert_int_equal(scalpel_receive(&s, (const uint8_t *)"Q", 1), FS_ERR_UNKNOWN);
    sink.data[sink.len] = 0;
    assert_string_equal((char *)sink.data, "#err Q 8\r\n");
}

static void sensor_errors_are_sent_and_reported(void **state)
{
    scalpel_t s;
    sink_t sink;
    uint8_t types[4];
    uint8_t payloads[4][64];
    scalpel_channel_raw_t over = {0x4FFF, 0xFFFF};
    (void)state;
    start(&s, &sink, SCALPEL_PROTOCOL_FRAMED);
    assert_int_equal(scalpel_receive(&s, (const uint8_t *)"2", 1), FS_OK);
    assert_int_equal(scalpel_process_sample(&s, 0, over, REFERENCE), FS_ERR_SENSOR);
    assert_int_equal(frames(&sink, types, payloads), 2);
    assert_int_equal(payloads[1][15] >> 4, 0x4); /* over-range flag in the active word */
    assert_int_equal(s.counters.sensor_errors, 1);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(nothing_is_sent_before_the_start_byte),
        cmocka_unit_test(framed_stream_has_consecutive_sequence_numbers),
        cmocka_unit_test(stop_tare_info_and_rate_are_answered),
        cmocka_unit_test(out_of_range_rate_is_refused),
        cmocka_unit_test(text_protocol_streams_lines_after_2),
        cmocka_unit_test(sensor_errors_are_sent_and_reported),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
