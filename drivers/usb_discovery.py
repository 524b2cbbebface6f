"""Depth cameras on USB by vendor/product id (pyusb), and the field problems that hide them."""

from __future__ import annotations

from dataclasses import dataclass

from drivers.errors import BackendUnavailable

# vendor id -> (maker, backend that serves it)
VENDORS: dict[int, tuple[str, str]] = {
    0x1D27: ("PrimeSense", "openni2"),
    0x2BC5: ("Orbbec", "openni2"),
    0x03E7: ("Luxonis OAK (Movidius)", "oak"),
    0x8086: ("Intel RealSense", "none yet"),
}
KINECT_V1 = {0x02AE, 0x02AD, 0x02B0}  # Microsoft 045e: camera, audio, motor


@dataclass(frozen=True)
class UsbCamera:
    vendor_id: int
    product_id: int
    maker: str
    backend: str
    bus: int
    address: int
    serial: str | None
    problem: str | None = None


def find_cameras() -> list[UsbCamera]:
    """Connected depth cameras; BackendUnavailable when pyusb has no libusb to talk to."""
    try:
        import usb.core
    except ImportError as exc:  # pragma: no cover - pyusb is a runtime dependency
        raise BackendUnavailable(f"pyusb is not installed ({exc}); pip install pyusb") from None
    try:
        devices = list(usb.core.find(find_all=True) or [])
    except usb.core.NoBackendError:
        raise BackendUnavailable("no libusb backend for pyusb; install it with "
                                 "'apt-get install libusb-1.0-0'") from None
    found = []
    for dev in devices:
        vid, pid = int(dev.idVendor), int(dev.idProduct)
        if vid in VENDORS:
            maker, backend = VENDORS[vid]
        elif vid == 0x045E and pid in KINECT_V1:
            maker, backend = "Microsoft Kinect v1", "none (no Kinect driver in Debian's OpenNI2)"
        else:
            continue
        serial, problem = None, None
        try:
            serial = usb.util.get_string(dev, dev.iSerialNumber) if dev.iSerialNumber else None
        except (usb.core.USBError, ValueError, NotImplementedError) as exc:
            if "Access denied" in str(exc) or "Errno 13" in str(exc):
                problem = ("no permission: install systemd/99-edge-app-cameras.rules into "
                           "/etc/udev/rules.d and run 'udevadm control --reload && udevadm "
                           "trigger'")
            else:
                problem = f"cannot read serial ({exc})"
        found.append(UsbCamera(vid, pid, maker, backend, int(dev.bus), int(dev.address), serial,
                               problem))
    return found
