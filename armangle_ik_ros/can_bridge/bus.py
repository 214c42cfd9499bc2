"""Open a python-can bus from parameters; nothing here is specific to one back end."""
from __future__ import annotations

import time

import can

#: A bus timestamp more than this ahead of the clock, or TIMESTAMP_PAST_S behind it, is another clock's (some
#: adapters stamp from their own boot); a thread starved for a while sees frames seconds old, not minutes.
TIMESTAMP_FUTURE_S = 0.1
TIMESTAMP_PAST_S = 60.0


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


def measure_clock_offset() -> tuple[float, float]:
    """(time.monotonic() - time.time(), the width of the read it came from): python-can stamps frames with
    time.time() (virtual, slcan, SocketCAN), the driver's clock is monotonic. From the narrowest of a few reads:
    a thread switch between the clock reads widens one, and the estimate is off by up to half its width."""
    best = None
    for _ in range(5):
        t1 = time.monotonic()
        wall = time.time()
        t2 = time.monotonic()
        if best is None or t2 - t1 < best[0]:
            best = (t2 - t1, 0.5 * (t1 + t2) - wall)
        if best[0] < 20e-6:
            break
    return best[1], best[0]


def bus_clock_offset_s() -> float:
    """time.monotonic() - time.time() (see measure_clock_offset)."""
    return measure_clock_offset()[0]


class BusClock:
    """The offset between the bus timestamps' clock and time.monotonic(), re-read every REFRESH_S (the clocks drift
    slowly). A read wider than MAX_READ_WIDTH_S (the thread preempted between the clock reads: on a loaded machine
    every one of a few reads can be) keeps the previous estimate unless it is narrower still; a 20 ms error here
    dates every frame 20 ms off, which at speed is a following error of degrees."""

    REFRESH_S = 0.5
    MAX_READ_WIDTH_S = 0.001

    def __init__(self) -> None:
        self.offset_s, self.width_s = measure_clock_offset()
        self._due = time.monotonic() + self.REFRESH_S

    def offset(self, now_s: float) -> float:
        if now_s >= self._due:
            self._due = now_s + self.REFRESH_S
            offset_s, width_s = measure_clock_offset()
            if width_s <= self.MAX_READ_WIDTH_S or width_s < self.width_s:
                self.offset_s, self.width_s = offset_s, width_s
        return self.offset_s


def monotonic_stamp(msg: can.Message, now_s: float, offset_s: float) -> float:
    """When `msg` arrived on the time.monotonic() scale: its bus timestamp (plus offset_s, BusClock.offset())
    where that is plausible, else now_s (when it was taken from the bus); never later than now_s."""
    if msg.timestamp:
        t = msg.timestamp + offset_s
        if now_s - TIMESTAMP_PAST_S <= t <= now_s + TIMESTAMP_FUTURE_S:
            return min(t, now_s)
    return now_s
