"""Drive scalpel-emu over a real pseudo-terminal with pyserial, in both protocols."""

from __future__ import annotations

import itertools
import re
import time
from pathlib import Path

import pytest
import serial

from forceskill.instrument.emulator import EmulatorOptions, run_emulator
from forceskill.instrument.protocol import (
    Ack,
    DeviceInfo,
    Protocol,
    SampleRecord,
    StreamParser,
)

pytestmark = pytest.mark.timeout(60)

TEXT_LINE = re.compile(rb"A[0-9A-F]{7} R[0-9A-F]{7}\r\n")
QUIET = {"noise_counts": 0.0, "drift_counts_per_s": 0.0}
# Tests of what the emulator sends: it waits for this process however loaded the machine is
# (by default it drops what a slow host does not read, as the device does: tested last).
LOSSLESS = {"lossless": True}


def read_records(port: serial.Serial, parser: StreamParser, wanted: int, limit_s: float = 60.0):
    records: list[SampleRecord | DeviceInfo | Ack] = []
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline and len(records) < wanted:
        records += parser.feed(port.read(max(1, port.in_waiting)))
    return records


def write_script(tmp_path: Path, profiles: list[list[float]]) -> Path:
    rows = ["trial,incision,sample,force"]
    for incision, profile in enumerate(profiles, start=1):
        rows += [f"T1,{incision},{k},{force}" for k, force in enumerate(profile)]
        rows += [f"OTHER,{incision},{k},99" for k in range(3)]  # filtered out by --trial
    path = tmp_path / "script.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def test_framed_waits_for_start_then_streams_consecutive_samples() -> None:
    with run_emulator(EmulatorOptions(rate_hz=200, **LOSSLESS)) as emu:
        port = serial.Serial(emu.path, 9600, timeout=0.2)
        parser = StreamParser(Protocol.FRAMED)
        assert parser.feed(port.read(64)) == []  # nothing before the start byte
        port.write(b"i")
        (info,) = read_records(port, parser, 1)
        assert info == DeviceInfo(1, "1.0.0", "EMU-0001", 200, Protocol.FRAMED)
        port.write(b"2")
        records = read_records(port, parser, 41)
        port.close()
    assert records[0] == Ack("2", 0)
    samples = records[1:41]  # a read may bring more than asked for
    seqs = [s.device_seq for s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + 40))
    steps = {b.device_time_us - a.device_time_us for a, b in itertools.pairwise(samples)}
    assert steps <= {5000, 4999, 5001}


@pytest.mark.parametrize("speed", [1.0, 10.0])
def test_script_is_replayed_with_pauses_in_newtons(tmp_path: Path, speed: float) -> None:
    """The script's forces with its pauses, device times a sample period apart; --speed sends
    these same samples sooner, not other ones."""
    profiles = [[1.0, 2.0, 3.0], [0.5, 4.0]]
    options = EmulatorOptions(
        rate_hz=100,
        script=write_script(tmp_path, profiles),
        trial="T1",
        script_rate_hz=100,
        pause_s=0.2,
        speed=speed,
        counts_per_newton=1000.0,
        **QUIET,
        **LOSSLESS,
    )
    with run_emulator(options) as emu:
        port = serial.Serial(emu.path, 9600, timeout=0.2)
        port.write(b"2")
        records = read_records(port, StreamParser(Protocol.FRAMED), 1 + 20 + 3 + 20 + 2 + 20)
        assert emu.wait_for_event("script-end", timeout=60) == str(3 + 2 + 3 * 20)
        port.close()
    samples = [r for r in records if isinstance(r, SampleRecord)][: 20 + 3 + 20 + 2 + 20]
    rest = samples[0].active - samples[0].reference
    newtons = [round((s.active - s.reference - rest) / 1000.0, 2) for s in samples]
    expected = [0.0] * 20 + [1.0, 2.0, 3.0] + [0.0] * 20 + [0.5, 4.0] + [0.0] * 20
    assert newtons == expected
    # the firmware's tare (first 16 samples at rest) makes 'compensated' read the same
    assert [round(s.compensated / 1000.0, 2) for s in samples[16:]] == expected[16:]
    steps = {b.device_time_us - a.device_time_us for a, b in itertools.pairwise(samples)}
    assert steps <= {10_000, 9_999, 10_001}
    first = samples[0].device_seq
    assert [s.device_seq for s in samples] == list(range(first, first + len(samples)))


def test_wait_for_tare_holds_the_script_at_rest_until_the_host_tares(tmp_path: Path) -> None:
    options = EmulatorOptions(
        rate_hz=100,
        script=write_script(tmp_path, [[1.0, 2.0, 3.0]]),
        trial="T1",
        script_rate_hz=100,
        pause_s=0.2,
        counts_per_newton=1000.0,
        wait_for_tare=True,
        **QUIET,
        **LOSSLESS,
    )
    with run_emulator(options) as emu:
        port = serial.Serial(emu.path, 9600, timeout=0.2)
        parser = StreamParser(Protocol.FRAMED)
        port.write(b"2")
        waiting = read_records(port, parser, 1 + 100)  # a second: longer than pause + cut
        port.write(b"t")
        tared = read_records(port, parser, 1 + 20 + 3 + 20)
        port.close()
    before = [r for r in waiting if isinstance(r, SampleRecord)][:100]
    rest = before[0].active - before[0].reference
    assert {round((s.active - s.reference - rest) / 1000.0, 2) for s in before} == {0.0}
    assert Ack("t", 0) in tared
    after = [r for r in waiting[101:] + tared if isinstance(r, SampleRecord)]
    newtons = [round((s.active - s.reference - rest) / 1000.0, 2) for s in after]
    start = newtons.index(1.0)  # samples already queued when the tare arrived are at rest
    assert newtons[start : start + 3] == [1.0, 2.0, 3.0]
    assert set(newtons[:start]) == {0.0} and start >= 20  # then the script's pause first


def test_text_protocol_matches_the_original_format() -> None:
    options = EmulatorOptions(
        protocol="text", rate_hz=300, counts_per_newton=3752.0, **QUIET, **LOSSLESS
    )
    with run_emulator(options) as emu:
        port = serial.Serial(emu.path, 9600, timeout=0.2)
        port.write(b"2")
        deadline = time.monotonic() + 60
        data = b""
        while data.count(b"\n") < 20 and time.monotonic() < deadline:
            data += port.read(max(1, port.in_waiting))
        port.write(b"i")
        info = read_records(port, StreamParser(Protocol.TEXT), 200)
        port.close()
    lines = data.split(b"\n")[:-1]
    assert all(TEXT_LINE.fullmatch(line + b"\n") for line in lines[1:])  # first may be partial
    assert any(isinstance(r, DeviceInfo) and r.protocol is Protocol.TEXT for r in info)


def test_commands_stop_tare_and_set_rate() -> None:
    with run_emulator(EmulatorOptions(rate_hz=50, **LOSSLESS)) as emu:
        port = serial.Serial(emu.path, 9600, timeout=0.2)
        parser = StreamParser(Protocol.FRAMED)
        port.write(b"2r1000\n")
        records = read_records(port, parser, 60)
        assert Ack("r", 0) in records
        fast = [r for r in records[records.index(Ack("r", 0)) + 1 :] if isinstance(r, SampleRecord)]
        steps = {b.device_time_us - a.device_time_us for a, b in itertools.pairwise(fast)}
        assert steps <= {999, 1000, 1001}
        port.write(b"r5000\nt")
        replies = [r for r in read_records(port, parser, 400) if isinstance(r, Ack)]
        assert Ack("r", 2) in replies  # FS_ERR_RANGE
        assert Ack("t", 0) in replies
        port.write(b"s")
        after_stop: list[object] = []
        deadline = time.monotonic() + 60  # the ack follows whatever the pty still holds
        while Ack("s", 0) not in after_stop and time.monotonic() < deadline:
            after_stop += parser.feed(port.read(max(1, port.in_waiting)))
        assert Ack("s", 0) in after_stop
        assert read_records(port, parser, 1, limit_s=0.3) == []  # nothing once stopped
        port.close()


@pytest.mark.parametrize("lossless", [False, True])
def test_a_host_that_stops_reading_loses_samples_unless_lossless(lossless: bool) -> None:
    """3 s unread at 2 kHz is about 100 kB of frames, more than a pty buffers: the device (and
    the emulator by default) drops what does not fit; ``--lossless`` waits for the host."""
    with run_emulator(EmulatorOptions(rate_hz=2000, lossless=lossless, **QUIET)) as emu:
        port = serial.Serial(emu.path, 9600, timeout=0.2)
        parser = StreamParser(Protocol.FRAMED)
        port.write(b"2")
        time.sleep(3.0)  # not a measurement: only makes the backlog larger than the buffer
        records = read_records(port, parser, 8001, limit_s=120)
        port.close()
    seqs = [r.device_seq for r in records if isinstance(r, SampleRecord)][:8000]
    assert len(seqs) == 8000
    assert (seqs == list(range(8000))) is lossless
