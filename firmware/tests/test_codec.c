/* CRC-16/CCITT-FALSE, COBS, framed and text encoders. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "cobs.h"
#include "crc16.h"
#include "frame.h"
#include "text_proto.h"

static void crc16_matches_the_catalogue_check_value(void **state)
{
    (void)state;
    assert_int_equal(crc16_ccitt_false((const uint8_t *)"123456789", 9), 0x29B1);
    assert_int_equal(crc16_ccitt_false(NULL, 0), 0xFFFF);
}

static void crc16_incremental_equals_whole(void **state)
{
    const uint8_t data[] = "incremental crc";
    uint16_t crc = crc16_update(CRC16_INIT, data, 5);
    (void)state;
    crc = crc16_update(crc, data + 5, sizeof data - 5);
    assert_int_equal(crc, crc16_ccitt_false(data, sizeof data));
}

static void cobs_round_trips_and_removes_zeros(void **state)
{
    uint8_t in[300];
    uint8_t enc[COBS_MAX_ENCODED(300)];
    uint8_t dec[300];
    size_t enc_len = 0, dec_len = 0, i;
    (void)state;
    for (i = 0; i < sizeof in; ++i) {
        in[i] = (uint8_t)(i % 7 == 0 ? 0 : i);
    }
    assert_int_equal(cobs_encode(in, sizeof in, enc, sizeof enc, &enc_len), FS_OK);
    for (i = 0; i < enc_len; ++i) {
        assert_int_not_equal(enc[i], 0);
    }
    assert_int_equal(cobs_decode(enc, enc_len, dec, sizeof dec, &dec_len), FS_OK);
    assert_int_equal(dec_len, sizeof in);
    assert_memory_equal(dec, in, sizeof in);
}

static void cobs_known_vectors(void **state)
{
    const uint8_t in[] = {0x11, 0x22, 0x00, 0x33};
    const uint8_t expected[] = {0x03, 0x11, 0x22, 0x02, 0x33};
    uint8_t out[8];
    size_t len = 0;
    (void)state;
    assert_int_equal(cobs_encode(in, sizeof in, out, sizeof out, &len), FS_OK);
    assert_int_equal(len, sizeof expected);
    assert_memory_equal(out, expected, sizeof expected);
}

static void cobs_rejects_bad_input(void **state)
{
    const uint8_t overrun[] = {0x05, 0x11};
    const uint8_t has_zero[] = {0x03, 0x00, 0x11};
    uint8_t out[8];
    size_t len = 0;
    (void)state;
    assert_int_equal(cobs_decode(overrun, sizeof overrun, out, sizeof out, &len), FS_ERR_FORMAT);
    assert_int_equal(cobs_decode(has_zero, sizeof has_zero, out, sizeof out, &len), FS_ERR_FORMAT);
    assert_int_equal(cobs_encode(overrun, sizeof overrun, out, 2, &len), FS_ERR_NOSPACE);
}

static void sample_frame_round_trips_little_endian(void **state)
{
    frame_sample_t sample = {0x01020304u, 0x1122334455667788ull, 0x8131C3A2u, 0x0131B0F0u, -42};
    uint8_t wire[FRAME_WIRE_MAX];
    uint8_t payload[64];
    size_t len = 0, payload_len = 0;
    uint8_t type = 0;
    (void)state;
    assert_int_equal(frame_encode_sample(&sample, wire, sizeof wire, &len), FS_OK);
    assert_int_equal(wire[len - 1], 0x00);
    assert_int_equal(frame_decode(wire, len - 1, &type, payload, sizeof payload, &payload_len),
                     FS_OK);
    assert_int_equal(type, FRAME_TYPE_SAMPLE);
    assert_int_equal(payload_len, FRAME_SAMPLE_PAYLOAD_LEN);
    assert_int_equal(payload[0], 0x04);
    assert_int_equal(payload[3], 0x01);
    assert_int_equal(payload[4], 0x88);
    assert_int_equal(payload[11], 0x11);
    assert_int_equal(payload[15], 0x81);
    assert_int_equal(payload[20], (uint8_t)-42);
    assert_int_equal(payload[23], 0xFF);
}

static void corrupted_frame_fails_crc(void **state)
{
    frame_sample_t sample = {7u, 1000u, 0x0131C3A2u, 0x0131B0F0u, 17};
    uint8_t wire[FRAME_WIRE_MAX];
    uint8_t payload[64];
    size_t len = 0, payload_len = 0, at;
    uint8_t type = 0;
    (void)state;
    assert_int_equal(frame_encode_sample(&sample, wire, sizeof wire, &len), FS_OK);
    for (at = 0; at + 1 < len; ++at) {
        uint8_t copy[FRAME_WIRE_MAX];
        fs_status_t status;
        memcpy(copy, wire, len);
        copy[at] ^= 0x10;
        status = frame_decode(copy, len - 1, &type, payload, sizeof payload, &payload_len);
        assert_true(status == FS_ERR_CRC || status == FS_ERR_FORMAT);
    }
}

static void info_and_ack_frames_decode(void **state)
{
    device_info_t info = {1, 2, 3, 1000, 0, "SN-42"};
    uint8_t wire[FRAME_WIRE_MAX];
    uint8_t payload[64];
    size_t len = 0, payload_len = 0;
    uint8_t type = 0;
    (void)state;
    assert_int_equal(frame_encode_info(&info, wire, sizeof wire, &len), FS_OK);
    assert_int_equal(frame_decode(wire, len - 1, &type, payload, sizeof payload, &payload_len),
                     FS_OK);
    assert_int_equal(type, FRAME_TYPE_INFO);
    assert_int_equal(payload_len, 7 + 5);
    assert_int_equal(payload[0], FRAME_PROTOCOL_VERSION);
    assert_int_equal(payload[4] | (payload[5] << 8), 1000);
    assert_memory_equal(payload + 7, "SN-42", 5);
    assert_int_equal(frame_encode_ack('t', 0, wire, sizeof wire, &len), FS_OK);
    assert_int_equal(frame_decode(wire, len - 1, &type, payload, sizeof payload, &payload_len),
                     FS_OK);
    assert_int_equal(type, FRAME_TYPE_ACK);
    assert_int_equal(payload[0], 't');
    assert_int_equal(frame_encode_ack('t', 0, wire, 3, &len), FS_ERR_NOSPACE);
}

static void text_lines_match_the_original_format(void **state)
{
    char line[TEXT_LINE_MAX];
    size_t len = 0;
    device_info_t info = {1, 0, 0, 30, 1, "EMU-1"};
    (void)state;
    assert_int_equal(text_format_sample(0xF131C3A2u, 0x0131B0F0u, line, sizeof line, &len), FS_OK);
    assert_string_equal(line, "A131C3A2 R131B0F0\r\n");
    assert_int_equal(len, strlen(line));
    assert_int_equal(text_format_sample(0x2Au, 0x1u, line, sizeof line, &len), FS_OK);
    assert_string_equal(line, "A000002A R0000001\r\n");
    assert_int_equal(text_format_ack('r', 2, line, sizeof line, &len), FS_OK);
    assert_string_equal(line, "#err r 2\r\n");
    assert_int_equal(text_format_info(&info, line, sizeof line, &len), FS_OK);
    assert_string_equal(line, "#info proto=1 fw=1.0.0 sn=EMU-1 rate=30 mode=text\r\n");
    assert_int_equal(text_format_sample(1u, 1u, line, 8, &len), FS_ERR_NOSPACE);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(crc16_matches_the_catalogue_check_value),
        cmocka_unit_test(crc16_incremental_equals_whole),
        cmocka_unit_test(cobs_round_trips_and_removes_zeros),
        cmocka_unit_test(cobs_known_vectors),
        cmocka_unit_test(cobs_rejects_bad_input),
        cmocka_unit_test(sample_frame_round_trips_little_endian),
        cmocka_unit_test(corrupted_frame_fails_crc),
        cmocka_unit_test(info_and_ack_frames_decode),
        cmocka_unit_test(text_lines_match_the_original_format),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
