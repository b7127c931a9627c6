"""Local serial ports as records, for the trainee to pick the scalpel in the UI."""

from __future__ import annotations

from dataclasses import dataclass

from serial.tools import list_ports

__all__ = ["SCALPEL_USB_IDS", "SerialPortInfo", "list_serial_ports"]

# (vendor, product) of our firmware's USB CDC interface (firmware/src/board/usb_descriptors.c)
SCALPEL_USB_IDS = frozenset({(0x2047, 0x0300)})


@dataclass(frozen=True, slots=True)
class SerialPortInfo:
    """One local serial port; USB fields are ``None`` for non-USB ports."""

    device: str
    description: str
    hwid: str
    vid: int | None
    pid: int | None
    serial_number: str | None
    manufacturer: str | None
    product: str | None

    @property
    def is_usb(self) -> bool:
        """Whether the port is a USB device (it has a vendor id), where a scalpel plugs in;
        a built-in UART (``/dev/ttyS0``) is not: it may be a console or other equipment."""
        return self.vid is not None

    @property
    def looks_like_scalpel(self) -> bool:
        """Whether the USB ids are those of our scalpel firmware."""
        return (self.vid, self.pid) in SCALPEL_USB_IDS


def list_serial_ports(*, include_links: bool = False) -> list[SerialPortInfo]:
    """Serial ports on this machine, sorted by device path (scalpels first).

    Parameters
    ----------
    include_links : bool
        Also list symlinks such as ``/dev/serial/by-id/...``.
    """
    ports = [
        SerialPortInfo(
            device=port.device,
            description=port.description,
            hwid=port.hwid,
            vid=port.vid,
            pid=port.pid,
            serial_number=port.serial_number,
            manufacturer=port.manufacturer,
            product=port.product,
        )
        for port in list_ports.comports(include_links=include_links)
    ]
    return sorted(ports, key=lambda p: (not p.looks_like_scalpel, p.device))
