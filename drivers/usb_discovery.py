"""Depth cameras on USB by vendor/product id (pyusb), and the field problems that hide them.

``classify(devices)`` is pure: it takes pyusb-like objects (``idVendor``, ``idProduct``, ``bus``,
``address``, ``iSerialNumber``) and callables for the two things that touch the system (reading
the serial string, checking access to the device node), so it is tested with fakes;
``find_cameras()`` feeds it ``usb.core.find()``.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.errors import BackendUnavailable

UDEV_RULES = "systemd/99-edge-app-cameras.rules"
UDEV_FIX = (f"no permission: install {UDEV_RULES} into /etc/udev/rules.d, run 'udevadm control "
            "--reload && udevadm trigger', replug the camera, and put the service user in the "
            "plugdev and video groups")
LIBUSB_FIX = "no libusb backend for pyusb; install it with 'apt-get install libusb-1.0-0'"

# vendor id -> (maker, backend that serves it)
VENDORS: dict[int, tuple[str, str]] = {
    0x1D27: ("PrimeSense", "openni2"),
    0x2BC5: ("Orbbec", "openni2"),
    0x03E7: ("Luxonis OAK (Movidius)", "oak"),
    0x8086: ("Intel RealSense", "none yet (pyrealsense2 is not wired in)"),
}
KINECT_VENDOR = 0x045E
KINECT_V1 = {0x02AE: "camera", 0x02AD: "audio", 0x02B0: "motor"}  # Microsoft Kinect v1
KINECT_BACKEND = "none (no Kinect driver in Debian's OpenNI2)"
# Intel makes far more than cameras: only RealSense product ids (0x0Axx, 0x0Bxx) count.
_REALSENSE_PIDS = range(0x0A00, 0x0C00)
# OAK before boot (Movidius MyriadX 2485, bootloader f63c) and after (f63b): all served.
_OAK_STATES = {0x2485: "unbooted", 0xF63B: "booted", 0xF63C: "bootloader"}


@dataclass(frozen=True)
class UsbCamera:
    """One depth camera on USB; ``problem`` says what stops a backend from using it."""

    vendor_id: int
    product_id: int
    maker: str
    backend: str
    bus: int
    address: int
    serial: str | None
    problem: str | None = None
    note: str | None = None


def _is_permission_error(exc: BaseException) -> bool:
    return (getattr(exc, "errno", None) in (errno.EACCES, errno.EPERM)
            or "Access denied" in str(exc) or "Errno 13" in str(exc))


def device_node(bus: int, address: int) -> Path:
    """The usbfs node libusb opens for a device (Linux)."""
    return Path(f"/dev/bus/usb/{bus:03d}/{address:03d}")


def node_writable(bus: int, address: int) -> bool | None:
    """True/False when the node exists and is (not) read-writable by us; None when unknown."""
    node = device_node(bus, address)
    if not node.exists():
        return None
    return os.access(node, os.R_OK | os.W_OK)


def read_serial(dev: Any) -> str | None:
    """The device's serial string via pyusb (needs permission to open the device)."""
    import usb.util

    index = getattr(dev, "iSerialNumber", 0)
    return str(usb.util.get_string(dev, index)) if index else None


def identify(vendor_id: int, product_id: int) -> tuple[str, str, str | None] | None:
    """(maker, backend, note) for a depth camera's ids, or None for anything else."""
    if vendor_id == KINECT_VENDOR:
        part = KINECT_V1.get(product_id)
        return ("Microsoft Kinect v1", KINECT_BACKEND, part) if part else None
    if vendor_id == 0x8086 and product_id not in _REALSENSE_PIDS:
        return None
    if vendor_id not in VENDORS:
        return None
    maker, backend = VENDORS[vendor_id]
    note = None
    if vendor_id == 0x03E7:
        state = _OAK_STATES.get(product_id)
        note = f"{state} (the product id changes after boot)" if state else None
    return maker, backend, note


def classify(devices: Iterable[Any],
             serial_of: Callable[[Any], str | None] = read_serial,
             writable: Callable[[int, int], bool | None] = node_writable) -> list[UsbCamera]:
    """The depth cameras among pyusb-like ``devices``, each with the problem that stops its
    backend (no permission → the udev rule), if any. Other USB devices are left out."""
    found = []
    for dev in devices:
        vid, pid = int(dev.idVendor), int(dev.idProduct)
        known = identify(vid, pid)
        if known is None:
            continue
        maker, backend, note = known
        bus, address = int(dev.bus), int(dev.address)
        serial, problem = None, None
        if writable(bus, address) is False:
            problem = UDEV_FIX
        try:
            serial = serial_of(dev)
        except (OSError, ValueError, NotImplementedError) as exc:
            # pyusb's USBError is an OSError; ValueError: "The device has no langid" (which
            # also means the device could not be opened, i.e. permission)
            if _is_permission_error(exc) or "langid" in str(exc):
                problem = UDEV_FIX
            elif problem is None:
                problem = f"cannot read its serial ({exc}); try another USB port or cable"
        found.append(UsbCamera(vid, pid, maker, backend, bus, address, serial, problem, note))
    return found


def find_cameras() -> list[UsbCamera]:
    """Connected depth cameras; BackendUnavailable when pyusb has no libusb to talk to."""
    try:
        import usb.core
    except ImportError as exc:  # pragma: no cover - pyusb is a runtime dependency
        raise BackendUnavailable(f"pyusb is not installed ({exc}); pip install pyusb") from None
    try:
        devices = list(usb.core.find(find_all=True) or [])
    except usb.core.NoBackendError:
        raise BackendUnavailable(LIBUSB_FIX) from None
    return classify(devices)


def environment_notes() -> list[str]:
    """Why a machine may see no camera although one is plugged in (shown with an empty list)."""
    notes = []
    if not Path("/dev/bus/usb").is_dir():
        notes.append("/dev/bus/usb does not exist: no USB devices are visible here (a container "
                     "needs '-v /dev/bus/usb:/dev/bus/usb --device-cgroup-rule=\"c 189:* rmw\"')")
    if not Path("/etc/udev/rules.d", Path(UDEV_RULES).name).exists():
        notes.append(f"the udev rule is not installed: copy {UDEV_RULES} to /etc/udev/rules.d "
                     "so the service user may open the cameras")
    return notes
