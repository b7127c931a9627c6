"""Serial reader (forceskill.instrument.reader): sequencing, gaps, faults, reconnects."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

import pytest
import serial

from forceskill.instrument.emulator import EmulatorOptions, run_emulator
from forceskill.instrument.protocol import (
    ChannelError,
    DeviceInfo,
    Protocol,
    SampleRecord,
    encode_info_frame,
    encode_sample_frame,
    encode_sample_line,
)
from forceskill.instrument.reader import (
    ConnectionEvent,
    Gap,
    GapReason,
    ReaderEvent,
    Sample,
    ScalpelConnectionError,
    ScalpelReader,
)

pytestmark = pytest.mark.timeout(60)

NONE = ChannelError.NONE


def record(seq: int | None, active: int = 10_020_000, reference: int = 10_030_000) -> SampleRecord:
    time_us = None if seq is None else seq * 1000
    compensated = None if seq is None else 5
    return SampleRecord(seq, time_us, active, reference, NONE, NONE, compensated)


class FakePort:
    """A pyserial stand-in: serves scripted chunks; ``None`` in the script means unplugged."""

    def __init__(self, chunks: deque[bytes | None]) -> None:
        self.chunks = chunks
        self.written = bytearray()
        self.timeout: float | None = 0.1
        self.is_open = True

    @property
    def in_waiting(self) -> int:
        return 0

    def read(self, size: int = 1) -> bytes:
        if not self.chunks:
            return b""
        chunk = self.chunks.popleft()
        if chunk is None:
            raise serial.SerialException("device disconnected")
        return chunk

    def write(self, data: bytes) -> int:
        self.written += data
        return len(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.is_open = False


class FakeFactory:
    """Opens FakePorts from a list of scripts; ``failures`` opens fail first (port absent)."""

    def __init__(self, scripts: list[list[bytes | None]], failures: int = 0) -> None:
        self.scripts = deque(deque(s) for s in scripts)
        self.failures = failures
        self.opened: list[FakePort] = []

    def __call__(self, port: str, **kwargs: object) -> FakePort:
        if self.failures:
            self.failures -= 1
            raise serial.SerialException(f"could not open port {port}")
        fake = FakePort(self.scripts.popleft())
        self.opened.append(fake)
        return fake


def collect(reader: ScalpelReader, polls: int) -> list[ReaderEvent]:
    return [event for _ in range(polls) for event in reader.poll(0.01)]


def collect_until(
    reader: ScalpelReader, done: Callable[[list[ReaderEvent]], bool], limit_s: float = 60.0
) -> list[ReaderEvent]:
    """Poll until ``done(events)``; the limit only guards against a hang, however slow."""
    events: list[ReaderEvent] = []
    deadline = time.monotonic() + limit_s
    while not done(events) and time.monotonic() < deadline:
        events += reader.poll(0.01)
    return events


def reader_for(factory: FakeFactory, **kwargs: object) -> ScalpelReader:
    return ScalpelReader(
        "fake", serial_factory=factory, backoff_initial=0.001, backoff_max=0.004, **kwargs
    )


def test_sequence_jump_becomes_a_gap_and_host_seq_stays_aligned() -> None:
    frames = [encode_sample_frame(record(seq)) for seq in (100, 101, 104, 105)]
    factory = FakeFactory([frames])
    with reader_for(factory) as reader:
        events = collect(reader, 6)
    assert factory.opened[0].written == b"2"
    samples = [e for e in events if isinstance(e, Sample)]
    gaps = [e for e in events if isinstance(e, Gap)]
    assert [s.seq for s in samples] == [0, 1, 4, 5]
    assert [s.device_seq for s in samples] == [100, 101, 104, 105]
    assert gaps == [Gap(2, 2, GapReason.DROPPED)]
    assert samples[0].differential == -10_000
    assert reader.stats.dropped_samples == 2
    assert reader.protocol is Protocol.FRAMED


def test_text_protocol_gets_host_sequence_numbers() -> None:
    lines = [encode_sample_line(record(None)) for _ in range(3)]
    with reader_for(FakeFactory([lines])) as reader:
        samples = [e for e in collect(reader, 5) if isinstance(e, Sample)]
    assert [s.seq for s in samples] == [0, 1, 2]
    assert all(s.device_seq is None and s.compensated is None for s in samples)
    assert reader.protocol is Protocol.TEXT


def test_unplug_retries_with_backoff_and_records_the_gap() -> None:
    first = [encode_sample_frame(record(0)), encode_sample_frame(record(1)), None]
    second = [encode_sample_frame(record(7)), encode_sample_frame(record(8))]
    factory = FakeFactory([first, second])
    with reader_for(factory) as reader:
        events = collect(reader, 3)  # two samples, then the unplug
        factory.failures = 3  # the port is absent for three attempts
        events += collect(reader, 30)
    kinds = [type(e).__name__ for e in events]
    assert kinds == [
        "Sample",
        "Sample",
        "ConnectionEvent",
        "ConnectionEvent",
        "Gap",
        "Sample",
        "Sample",
    ]
    assert [e.kind for e in events if isinstance(e, ConnectionEvent)] == [
        "disconnected",
        "reconnected",
    ]
    assert Gap(2, 5, GapReason.DISCONNECT) in events
    assert factory.opened[1].written == b"2"  # streaming restarted after the reconnect
    assert reader.stats.reconnects == 1
    assert reader.stats.disconnects == 1


def test_device_restart_is_an_estimated_gap() -> None:
    first = [encode_sample_frame(record(50)), None]
    second = [encode_sample_frame(record(0))]
    started = time.monotonic()
    with reader_for(FakeFactory([first, second]), nominal_rate_hz=100.0) as reader:
        events = collect_until(reader, lambda got: any(isinstance(e, ConnectionEvent) for e in got))
        assert isinstance(events[-1], ConnectionEvent)  # a sample, then the unplug
        time.sleep(0.2)  # down for at least 0.2 s at 100 Hz: 20 samples lost or more
        events += collect_until(reader, lambda got: sum(isinstance(e, Sample) for e in got) > 0)
    elapsed = time.monotonic() - started
    gaps = [e for e in events if isinstance(e, Gap)]
    samples = [e for e in events if isinstance(e, Sample)]
    assert len(gaps) == 1
    assert gaps[0].reason is GapReason.DEVICE_RESTART
    assert gaps[0].estimated
    # estimated from the time the device was away (however long a busy machine made it)
    assert 19 <= gaps[0].count <= elapsed * 100 + 1
    assert samples[1].seq == 1 + gaps[0].count
    assert samples[1].device_seq == 0


def test_request_info_keeps_other_events() -> None:
    info = DeviceInfo(1, "1.0.0", "SN-9", 30, Protocol.FRAMED)
    factory = FakeFactory([[encode_sample_frame(record(0)), encode_info_frame(info)]])
    with reader_for(factory, start_streaming=False) as reader:
        assert reader.request_info(timeout=2.0) == info
        assert [type(e) for e in reader.poll(0.01)] == [Sample]
    assert factory.opened[0].written == b"i"
    assert reader.info == info


def test_request_info_keeps_events_that_follow_the_reply() -> None:
    info = DeviceInfo(1, "1.0.0", "SN-9", 30, Protocol.FRAMED)
    chunk = [
        encode_info_frame(info) + encode_sample_frame(record(0)) + encode_sample_frame(record(1))
    ]
    with reader_for(FakeFactory([chunk]), start_streaming=False) as reader:
        assert reader.request_info(timeout=2.0) == info
        assert [e.seq for e in reader.poll(0.01) if isinstance(e, Sample)] == [0, 1]


def test_request_info_times_out_with_a_clear_error() -> None:
    with reader_for(FakeFactory([[]])) as reader, pytest.raises(ScalpelConnectionError):
        reader.request_info(timeout=0.05)


def test_open_failure_is_a_connection_error() -> None:
    with pytest.raises(ScalpelConnectionError, match="cannot open"):
        ScalpelReader("/dev/does-not-exist-scalpel").open()


def test_invalid_settings_are_rejected() -> None:
    with pytest.raises(ValueError, match="nominal_rate_hz"):
        ScalpelReader("x", nominal_rate_hz=0)


# --- against the emulator over a real pseudo-terminal --------------------------------------


def run_reader(reader: ScalpelReader, samples_wanted: int, limit_s: float) -> list[ReaderEvent]:
    events: list[ReaderEvent] = []
    count = 0
    for event in reader.events(duration=limit_s):
        events.append(event)
        count += isinstance(event, Sample)
        if count >= samples_wanted:
            break
    return events


def assert_every_seq_accounted(events: list[ReaderEvent]) -> None:
    samples = [e.seq for e in events if isinstance(e, Sample)]
    missing = {
        s for g in events if isinstance(g, Gap) for s in range(g.first_missing, g.last_missing + 1)
    }
    assert samples == sorted(samples)
    assert set(samples).isdisjoint(missing)
    assert set(samples) | missing == set(range(samples[0], samples[-1] + 1))


def test_garbage_and_corrupted_frames_are_counted_and_good_frames_read() -> None:
    options = EmulatorOptions(rate_hz=500, garbage_rate=0.1, corrupt_rate=0.1, seed=3)
    with run_emulator(options) as emu, ScalpelReader(emu.path) as reader:
        events = run_reader(reader, 600, limit_s=120)
    samples = [e for e in events if isinstance(e, Sample)]
    stats = reader.stats
    assert len(samples) == 600
    assert stats.crc_errors > 0
    assert stats.garbage_bytes > 0
    assert stats.dropped_samples > 0
    assert_every_seq_accounted(events)
    # corruption never leaks through the CRC: every sample is a plausible reading
    assert all(abs(s.differential - samples[0].differential) < 40_000 for s in samples)


@pytest.mark.parametrize("protocol", ["framed", "text"])
def test_pty_closes_mid_stream_and_the_reader_reconnects(tmp_path, protocol: str) -> None:
    link = tmp_path / "scalpel"
    options = EmulatorOptions(
        protocol=protocol, rate_hz=200, link=link, close_after=150, reopen_ms=300
    )
    started = time.monotonic()
    with run_emulator(options) as emu:
        assert emu.path == str(link)
        reader = ScalpelReader(emu.path, backoff_initial=0.02, backoff_max=0.1, nominal_rate_hz=200)
        with reader:
            events = run_reader(reader, 300, limit_s=120)
    elapsed = time.monotonic() - started
    kinds = [e.kind for e in events if isinstance(e, ConnectionEvent)]
    gaps = [e for e in events if isinstance(e, Gap) and e.reason is GapReason.DISCONNECT]
    assert kinds == ["disconnected", "reconnected"]
    assert len(gaps) == 1
    # 300 ms down at 200 Hz: about 60 samples lost, more while the reader backs off or the
    # machine is busy; never more than the whole run
    assert 40 <= gaps[0].count <= elapsed * 200
    assert gaps[0].estimated is (protocol == "text")
    assert sum(isinstance(e, Sample) for e in events) == 300
    assert_every_seq_accounted(events)
