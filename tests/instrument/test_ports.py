"""Serial port listing (forceskill.instrument.ports)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from forceskill.instrument import ports


def fake_port(device: str, vid: int | None = None, pid: int | None = None) -> SimpleNamespace:
    return SimpleNamespace(
        device=device,
        description="desc",
        hwid="hwid",
        vid=vid,
        pid=pid,
        serial_number=None,
        manufacturer=None,
        product=None,
    )


def test_ports_are_records_with_scalpels_first(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: dict[str, bool] = {}

    def comports(include_links: bool) -> list[SimpleNamespace]:
        seen["include_links"] = include_links
        return [
            fake_port("/dev/ttyS0"),
            fake_port("/dev/ttyACM1", 0x2047, 0x0300),
            fake_port("/dev/ttyACM0", 0x0403, 0x6001),
        ]

    monkeypatch.setattr(ports.list_ports, "comports", comports)
    listed = ports.list_serial_ports(include_links=True)
    assert seen == {"include_links": True}
    assert [p.device for p in listed] == ["/dev/ttyACM1", "/dev/ttyACM0", "/dev/ttyS0"]
    assert [p.looks_like_scalpel for p in listed] == [True, False, False]
    assert isinstance(listed[0], ports.SerialPortInfo)


def test_real_listing_returns_records() -> None:
    assert all(isinstance(p, ports.SerialPortInfo) for p in ports.list_serial_ports())


def test_only_ports_with_a_usb_vendor_id_are_usb(monkeypatch: pytest.MonkeyPatch) -> None:
    machine = [fake_port("/dev/ttyS0"), fake_port("/dev/ttyUSB0", 0x0403, 0x6001)]
    monkeypatch.setattr(ports.list_ports, "comports", lambda include_links: machine)
    listed = ports.list_serial_ports()
    assert [(p.device, p.is_usb) for p in listed] == [("/dev/ttyS0", False), ("/dev/ttyUSB0", True)]
