"""Sample blocks: raw rows <-> columns <-> bytes, every value checked, the first bad one named."""

from __future__ import annotations

import numpy as np
import pytest

from forceskill.instrument.sample_block import (
    BYTES_PER_SAMPLE,
    HEADER,
    SampleBlockError,
    block_from_rows,
    concatenate,
    decode_block,
    encode_block,
)

ROWS = [[4, None, 1, 2, 0], [6, 1_000, 2**28 - 1, 0, 0x10], [7, 2**62, 5, 6, 255]]


def test_rows_make_a_block_whose_bytes_read_back_as_the_same_rows() -> None:
    block = block_from_rows(ROWS, after_seq=3)
    data = encode_block(block)
    assert len(data) == HEADER.size + 3 * BYTES_PER_SAMPLE
    again = decode_block(data)
    assert again.rows() == ROWS
    assert (again.first_seq, again.last_seq, len(again)) == (4, 7, 3)
    assert encode_block(again) == data  # one encoding per block: resends compare as bytes
    assert np.allclose(again.times_s(2.0), [2.0, 0.001, 2**62 / 1e6])


def test_blocks_concatenate_and_select() -> None:
    first, second = block_from_rows(ROWS[:1]), block_from_rows(ROWS[1:])
    assert concatenate([first, second]).rows() == ROWS
    whole = block_from_rows(ROWS)
    assert whole.take(whole.errors == 0).rows() == ROWS[:1]
    assert whole.take(slice(1, None)).rows() == ROWS[1:]


@pytest.mark.parametrize(
    ("row", "message"),
    [
        ([0, 0, 1, 2], "fields"),
        ([0, 0, 1.5, 2, 0], "sample 0: active must be an integer"),
        ([0, "x", 1, 2, 0], "t_us"),
        ([0, -1, 1, 2, 0], "t_us must be a non-negative"),
        ([0, 0, 2**28, 2, 0], "28-bit"),
        ([0, 0, 1, 2, 256], "errors 8-bit"),
        ([-1, 0, 1, 2, 0], "outside 0"),
        ([2**31, 0, 1, 2, 0], "outside 0"),
        ([0, 0, True, 2, 0], "integer"),
        ([0, 2**64, 1, 2, 0], "64-bit"),
    ],
)
def test_malformed_rows_are_named(row: list, message: str) -> None:
    with pytest.raises(SampleBlockError, match=message):
        block_from_rows([[0, 0, 1, 2, 0], row] if len(row) == 5 and row[0] > 0 else [row])


def test_sequence_numbers_must_increase_after_the_stored_ones() -> None:
    with pytest.raises(SampleBlockError, match="sample 1: sequence number does not increase"):
        block_from_rows([[5, 0, 1, 2, 0], [5, 0, 1, 2, 0]])
    with pytest.raises(SampleBlockError, match="sample 0: sequence number does not increase"):
        block_from_rows([[5, 0, 1, 2, 0]], after_seq=5)
    with pytest.raises(SampleBlockError, match="at least one sample"):
        block_from_rows([])


def test_bytes_that_are_not_a_valid_block_are_refused() -> None:
    data = encode_block(block_from_rows(ROWS))
    with pytest.raises(SampleBlockError, match="header"):
        decode_block(data[:5])
    with pytest.raises(SampleBlockError, match="FSB1"):
        decode_block(b"XXXX" + data[4:])
    with pytest.raises(SampleBlockError, match="bytes, not"):
        decode_block(data[:-1])
    with pytest.raises(SampleBlockError, match="bytes, not"):
        decode_block(HEADER.pack(b"FSB1", 0))
    columns = bytearray(data)
    columns[HEADER.size : HEADER.size + 4] = (2**31 - 1).to_bytes(4, "little")  # seq 0 > seq 1
    with pytest.raises(SampleBlockError, match="sample 1: sequence number does not increase"):
        decode_block(bytes(columns))
    active = HEADER.size + 3 * 4 + 3 * 8
    columns = bytearray(data)
    columns[active : active + 4] = (2**28).to_bytes(4, "little")
    with pytest.raises(SampleBlockError, match="sample 0: channel codes must be 28-bit"):
        decode_block(bytes(columns))
