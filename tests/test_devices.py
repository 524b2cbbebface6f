"""USB discovery: classification of pyusb-like devices (the seam), the real ``usb.core.find()``,
``edge-app devices [--json]``, and the udev rules file."""

from __future__ import annotations

import errno
import json
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

from drivers.errors import BackendUnavailable
from drivers.usb_discovery import LIBUSB_FIX, UDEV_FIX, classify, find_cameras, identify

RULES = Path(__file__).resolve().parents[1] / "systemd" / "99-edge-app-cameras.rules"
Cli = Callable[[Sequence[str]], int]


@dataclass
class FakeUsb:
    """What classify() reads from a pyusb ``usb.core.Device``."""

    idVendor: int  # pyusb's attribute names
    idProduct: int
    bus: int = 1
    address: int = 4
    iSerialNumber: int = 3
    serial: str | None = "SN1"
    error: Exception | None = None


def serial_of(dev: FakeUsb) -> str | None:
    if dev.error is not None:
        raise dev.error
    return dev.serial


def ok(bus: int, address: int) -> bool | None:
    return True


def test_known_vendors_map_to_their_backends() -> None:
    devices = [FakeUsb(0x1D27, 0x0601, serial="PS1"), FakeUsb(0x2BC5, 0x0401, serial="OB1"),
               FakeUsb(0x03E7, 0x2485, serial=None), FakeUsb(0x03E7, 0xF63B, serial="MX1"),
               FakeUsb(0x045E, 0x02AE, serial="K1"), FakeUsb(0x8086, 0x0B07, serial="RS1"),
               FakeUsb(0x045E, 0x0745), FakeUsb(0x8086, 0x1234), FakeUsb(0x1D6B, 0x0002)]
    cams = classify(devices, serial_of, ok)
    got = [(c.maker, c.backend.split(" ")[0], c.serial) for c in cams]
    assert got == [("PrimeSense", "openni2", "PS1"), ("Orbbec", "openni2", "OB1"),
                   ("Luxonis OAK (Movidius)", "oak", None),
                   ("Luxonis OAK (Movidius)", "oak", "MX1"),
                   ("Microsoft Kinect v1", "none", "K1"), ("Intel RealSense", "none", "RS1")]
    assert all(c.problem is None for c in cams)
    assert "unbooted" in (cams[2].note or "") and "booted" in (cams[3].note or "")
    assert cams[4].note == "camera"


def test_kinect_v1_parts_and_intel_non_cameras() -> None:
    assert identify(0x045E, 0x02AD) is not None and identify(0x045E, 0x02B0) is not None
    assert identify(0x045E, 0x07A5) is None  # a Microsoft mouse receiver
    assert identify(0x8086, 0x0AA5) is not None  # SR300
    assert identify(0x8086, 0x8087) is None  # an Intel hub


def test_no_permission_points_at_the_udev_rule() -> None:
    import usb.core

    denied = usb.core.USBError("[Errno 13] Access denied (insufficient permissions)",
                               errno=errno.EACCES)
    cams = classify([FakeUsb(0x1D27, 0x0601, error=denied),
                     FakeUsb(0x03E7, 0x2485, error=ValueError("The device has no langid")),
                     FakeUsb(0x2BC5, 0x0401)],
                    serial_of, lambda bus, addr: addr != 4 if bus == 1 else True)
    assert cams[0].problem == UDEV_FIX and cams[1].problem == UDEV_FIX
    assert cams[0].serial is None
    assert cams[2].problem == UDEV_FIX  # device node not writable although the serial was read
    assert "99-edge-app-cameras.rules" in UDEV_FIX and "udevadm" in UDEV_FIX


def test_other_read_errors_are_reported_not_raised() -> None:
    import usb.core

    cams = classify([FakeUsb(0x1D27, 0x0601, error=usb.core.USBError("Pipe error",
                                                                      errno=errno.EPIPE))],
                    serial_of, lambda bus, addr: None)
    assert cams[0].problem is not None and "Pipe error" in cams[0].problem
    assert "cable" in cams[0].problem


def test_real_pyusb_scan_finds_nothing_here() -> None:
    try:
        cams = find_cameras()
    except BackendUnavailable as exc:  # a machine without libusb
        assert str(exc) == LIBUSB_FIX
        pytest.skip(LIBUSB_FIX)
    assert cams == []


def test_devices_command_text_says_why_nothing_is_not_an_error(
        cli: Cli, capsys: pytest.CaptureFixture[str]) -> None:
    try:
        find_cameras()
    except BackendUnavailable:
        assert cli(["devices"]) == 1
        assert "libusb-1.0-0" in capsys.readouterr().err
        return
    assert cli(["devices"]) == 0
    out = capsys.readouterr().out
    assert "no depth camera found on USB" in out and "not an error" in out
    for vid in ("1d27", "2bc5", "03e7", "045e", "8086"):
        assert vid in out


def test_devices_command_json(cli: Cli, capsys: pytest.CaptureFixture[str]) -> None:
    try:
        find_cameras()
    except BackendUnavailable:
        pytest.skip(LIBUSB_FIX)
    assert cli(["devices", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == []


def test_udev_rules_cover_every_vendor() -> None:
    text = RULES.read_text()
    rules = [ln for ln in text.splitlines() if ln.startswith("ATTR{idVendor}")]
    vendors = {re.search(r'idVendor}=="(\w+)"', r).group(1) for r in rules}  # type: ignore[union-attr]
    assert vendors == {"1d27", "2bc5", "03e7", "045e", "8086"}
    for r in rules:
        assert 'MODE="0660"' in r and re.search(r'GROUP="(plugdev|video)"', r)
    oak = [r for r in rules if '"03e7"' in r]
    assert len(oak) == 1 and "idProduct" not in oak[0]  # product id changes after boot
    kinect = {re.search(r'idProduct}=="(\w+)"', r).group(1)  # type: ignore[union-attr]
              for r in rules if '"045e"' in r}
    assert kinect == {"02ae", "02ad", "02b0"}
    assert 'SUBSYSTEM!="usb"' in text and text.count("LABEL=") == 1
