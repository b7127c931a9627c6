"""Wire protocol parsers and encoders (forceskill.instrument.protocol)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from forceskill.instrument.protocol import (
    Ack,
    ChannelError,
    DeviceInfo,
    FramedDecoder,
    InvalidCommandError,
    Protocol,
    SampleRecord,
    StreamParser,
    TextDecoder,
    cobs_decode,
    cobs_encode,
    crc16_ccitt_false,
    encode_ack_frame,
    encode_info_frame,
    encode_sample_frame,
    encode_sample_line,
    encode_set_rate,
)

# Bytes produced by the C core (firmware/src/core/frame.c) for the same records: the Python
# decoder must read what the firmware writes.
C_SAMPLE_FRAME = bytes.fromhex("0301290101048ada140101010104a0d5980bb816911958f1ffffff9e00")
C_INFO_FRAME = bytes.fromhex("0402010101021e010b454d552d30303031a0c100")

NONE = ChannelError.NONE


def sample(seq: int, active: int = 0x0131C3A2, reference: int = 0x0131B0F0) -> SampleRecord:
    return SampleRecord(seq, seq * 33333, active, reference, NONE, NONE, active - reference)


def test_crc_matches_the_catalogue_check_value() -> None:
    assert crc16_ccitt_false(b"123456789") == 0x29B1


def test_cobs_known_vector_and_invalid_input() -> None:
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_decode(b"\x05\x11") is None
    assert cobs_decode(b"\x03\x00\x11") is None


@given(st.binary(max_size=600))
def test_cobs_round_trips_without_zeros(data: bytes) -> None:
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data


def test_decodes_frames_written_by_the_c_core() -> None:
    records = StreamParser(Protocol.FRAMED).feed(C_SAMPLE_FRAME + C_INFO_FRAME)
    assert records == [
        SampleRecord(41, 1366666, 0x0098D5A0, 0x099116B8, NONE, ChannelError.AMPLITUDE, -3752),
        DeviceInfo(1, "1.0.0", "EMU-0001", 30, Protocol.FRAMED),
    ]
    assert encode_sample_frame(records[0]) == C_SAMPLE_FRAME
    assert encode_info_frame(records[1]) == C_INFO_FRAME


def test_byte_by_byte_equals_one_chunk() -> None:
    stream = b"".join(encode_sample_frame(sample(i)) for i in range(5))
    parser = StreamParser(Protocol.FRAMED)
    one_by_one = [record for byte in stream for record in parser.feed(bytes([byte]))]
    assert one_by_one == StreamParser(Protocol.FRAMED).feed(stream)
    assert [r.device_seq for r in one_by_one] == [0, 1, 2, 3, 4]


def test_corrupted_frame_is_counted_and_neighbours_survive() -> None:
    frames = [bytearray(encode_sample_frame(sample(i))) for i in range(3)]
    frames[1][6] ^= 0x04
    decoder = FramedDecoder()
    records = decoder.feed(b"".join(frames))
    assert [r.device_seq for r in records] == [0, 2]
    assert decoder.stats.crc_errors == 1
    assert decoder.stats.garbage_bytes == len(frames[1])


def test_garbage_before_a_frame_is_skipped() -> None:
    garbage = b"\xff\x13\x37noise"
    decoder = FramedDecoder()
    records = decoder.feed(garbage + encode_sample_frame(sample(7)))
    assert records == [sample(7)]
    assert decoder.stats.garbage_bytes == len(garbage)


def test_overlong_segment_is_trimmed_not_kept() -> None:
    decoder = FramedDecoder()
    decoder.feed(b"\x01" * 10_000)
    records = decoder.feed(encode_sample_frame(sample(3)))
    assert records == [sample(3)]
    assert decoder.stats.garbage_bytes == 10_000


def test_ack_frames() -> None:
    assert StreamParser(Protocol.FRAMED).feed(encode_ack_frame(Ack("r", 2))) == [Ack("r", 2)]
    assert not Ack("r", 2).ok


def test_text_samples_replies_and_garbage() -> None:
    decoder = TextDecoder()
    stream = (
        b"A131C3A2 R131B0F0\r\n"
        b"a1f\tb2\n"
        b"AF131C3A2 R131B0F0\r\n"  # 8 digits: error flags in the top nibble
        b"this is not a sample\r\n"
        b"#ok t\r\n#err r 2\r\n"
        b"#info proto=1 fw=1.0.0 sn=EMU-0001 rate=30 mode=text\r\n"
        b"A1 R"
    )
    records = decoder.feed(stream)
    assert records[0] == SampleRecord(None, None, 0x131C3A2, 0x131B0F0, NONE, NONE, None)
    assert (records[1].active, records[1].reference) == (0x1F, 0x2)
    assert records[2].active == 0x131C3A2
    assert records[2].active_errors == ChannelError(0xF)
    assert records[3:] == [
        Ack("t", 0),
        Ack("r", 2),
        DeviceInfo(1, "1.0.0", "EMU-0001", 30, Protocol.TEXT),
    ]
    assert decoder.stats.malformed == 1
    assert decoder.stats.garbage_bytes == len(b"this is not a sample\r")
    assert decoder.feed(b"2\r\n") == [SampleRecord(None, None, 1, 2, NONE, NONE, None)]


def test_text_line_encoder_matches_the_original_format() -> None:
    assert encode_sample_line(sample(0)) == b"A131C3A2 R131B0F0\r\n"


@pytest.mark.parametrize(
    ("stream", "protocol"),
    [
        (b"\x00\xffjunk" + encode_sample_frame(sample(1)), Protocol.FRAMED),
        (b"\xfe\xfd\r\nA131C3A2 R131B0F0\r\n", Protocol.TEXT),
    ],
)
def test_auto_detection_locks_on_the_first_valid_record(stream: bytes, protocol: Protocol) -> None:
    parser = StreamParser()
    assert parser.protocol is None
    records = parser.feed(stream)
    assert parser.protocol is protocol
    assert len(records) == 1
    assert isinstance(records[0], SampleRecord)


def test_auto_detection_waits_for_evidence() -> None:
    parser = StreamParser()
    frame = encode_sample_frame(sample(9))
    assert parser.feed(frame[:10]) == []
    assert parser.protocol is None
    assert parser.feed(frame[10:]) == [sample(9)]


def test_set_rate_encoding_and_validation() -> None:
    assert encode_set_rate(1000) == b"r1000\n"
    for bad in (0, 2001, 30.5, True):
        with pytest.raises(InvalidCommandError, match="rate"):
            encode_set_rate(bad)  # type: ignore[arg-type]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000), st.sampled_from([None, Protocol.FRAMED, Protocol.TEXT]))
def test_arbitrary_bytes_never_crash(data: bytes, protocol: Protocol | None) -> None:
    parser = StreamParser(protocol)
    for start in range(0, len(data), 97):
        records = parser.feed(data[start : start + 97])
        assert all(isinstance(r, SampleRecord | DeviceInfo | Ack) for r in records)
    stats = parser.stats
    assert stats.garbage_bytes <= stats.bytes_in == len(data)


records_strategy = st.builds(
    SampleRecord,
    device_seq=st.integers(0, 2**32 - 1),
    device_time_us=st.integers(0, 2**64 - 1),
    active=st.integers(0, 0x0FFFFFFF),
    reference=st.integers(0, 0x0FFFFFFF),
    active_errors=st.sampled_from(list(ChannelError)),
    reference_errors=st.sampled_from(list(ChannelError)),
    compensated=st.integers(-(2**31), 2**31 - 1),
)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(st.binary(max_size=80), records_strategy), min_size=1, max_size=12),
    st.binary(max_size=80),
    st.integers(1, 64),
)
def test_good_frames_embedded_in_garbage_are_decoded(
    pieces: list[tuple[bytes, SampleRecord]], tail: bytes, chunk: int
) -> None:
    stream = b"".join(garbage + encode_sample_frame(record) for garbage, record in pieces) + tail
    parser = StreamParser(Protocol.FRAMED)
    decoded = [r for i in range(0, len(stream), chunk) for r in parser.feed(stream[i : i + chunk])]
    assert [r for r in decoded if isinstance(r, SampleRecord)] == [r for _, r in pieces]
