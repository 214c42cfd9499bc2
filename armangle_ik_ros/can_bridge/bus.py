"""Open a python-can bus from parameters; nothing here is specific to one back end."""
from __future__ import annotations

import time

import can

#: A bus timestamp more than this ahead of the clock, or TIMESTAMP_PAST_S behind it, is another clock's (some
#: adapters stamp from their own boot); a thread starved for a while sees frames seconds old, not minutes.
TIMESTAMP_FUTURE_S = 0.1
TIMESTAMP_PAST_S = 60.0

#: Back ends we document. Any other python-can interface name is passed through unchanged.
KNOWN_INTERFACES = ("virtual", "socketcan", "pcan", "slcan")


def open_bus(interface: str = "virtual", channel: str = "mrj0", bitrate: int = 1_000_000, **kwargs) -> can.BusABC:
    """Return ``can.Bus(interface=..., channel=..., bitrate=..., **kwargs)``.

    ``virtual`` (the default) connects every Bus opened on the same channel inside one process;
    ``socketcan`` (channel e.g. "can0"), ``pcan`` ("PCAN_USBBUS1") and ``slcan`` ("/dev/ttyACM0")
    are for real adapters. Extra keyword arguments go to python-can untouched.
    """
    if not isinstance(interface, str) or not interface:
        raise ValueError(f"interface must be a python-can interface name, got {interface!r}")
    if channel is None or channel == "":
        raise ValueError("channel must be given (e.g. 'mrj0' for virtual, 'can0' for socketcan)")
    bitrate = int(bitrate)
    if bitrate <= 0:
        raise ValueError(f"bitrate must be > 0 bit/s, got {bitrate}")
    try:
        return can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kwargs)
    except can.CanError:
        raise
    except Exception as exc:
        raise can.CanInitializationError(
            f"cannot open CAN bus interface={interface!r} channel={channel!r} bitrate={bitrate}: {exc}") from exc


def bus_clock_offset_s() -> float:
    """time.monotonic() - time.time(): python-can stamps frames with time.time() (virtual, slcan, SocketCAN),
    the driver's clock is monotonic. From the narrowest of a few reads, so that a thread switch between the two
    clock reads does not shift the estimate."""
    best = None
    for _ in range(5):
        t1 = time.monotonic()
        wall = time.time()
        t2 = time.monotonic()
        if best is None or t2 - t1 < best[0]:
            best = (t2 - t1, 0.5 * (t1 + t2) - wall)
        if best[0] < 20e-6:
            break
    return best[1]


def monotonic_stamp(msg: can.Message, now_s: float, offset_s: float) -> float:
    """When `msg` arrived on the time.monotonic() scale: its bus timestamp (plus offset_s, bus_clock_offset_s())
    where that is plausible, else now_s (when it was taken from the bus); never later than now_s."""
    if msg.timestamp:
        t = msg.timestamp + offset_s
        if now_s - TIMESTAMP_PAST_S <= t <= now_s + TIMESTAMP_FUTURE_S:
            return min(t, now_s)
    return now_s
