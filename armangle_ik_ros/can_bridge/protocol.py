"""MRJ-style CAN protocol: frame types, enums and a cantools codec over config/mrj_style.dbc.

This is our own protocol, modelled on documented integrated-joint protocols; it is not the vendor's
MRJ protocol (that one is not public). The DBC file is the single source of truth for the layout;
this module only names the messages and checks that the fixed part (set-point bytes 0-3) is intact.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from pathlib import Path

import can
import cantools

N_JOINTS = 7
JOINTS = tuple(range(1, N_JOINTS + 1))

ESTOP_ID = 0x010
HEARTBEAT_ID = 0x011
COMMAND_BASE_ID = 0x100
SETPOINT_BASE_ID = 0x200
FEEDBACK_BASE_ID = 0x280
ACK_BASE_ID = 0x300

FRAME_DLC = 8
SET_ZERO_MAGIC = 0xA5
#: Limits of SET_WATCHDOG_MS accepted by a joint.
WATCHDOG_MS_RANGE = (10, 60000)
#: 0.001 deg per count on the set-point / feedback position.
MDEG_PER_RAD = 180_000.0 / math.pi
RAD_PER_MDEG = math.pi / 180_000.0
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
#: Feedback positions are int24 (bytes 0-2; byte 3 is the set-point sequence echo): +-8388.607 deg.
FB_POSITION_MIN_MDEG, FB_POSITION_MAX_MDEG = -(2**23), 2**23 - 1
SPEED_LIMIT_MAX_DEG_S = 6553.5  # uint16 at 0.1 deg/s
#: A joint repeats its feedback at this rate while no set-point or command comes (docs/can_protocol.md).
IDLE_FEEDBACK_HZ = 10.0
VELOCITY_MAX_DEG_S = 3276.7  # int16 at 0.1 deg/s


class CommandCode(enum.IntEnum):
    ENABLE = 1
    DISABLE = 2
    SET_ZERO = 3
    CLEAR_FAULT = 4
    SET_WATCHDOG_MS = 5


class AckResult(enum.IntEnum):
    OK = 0
    REJECTED_STATE = 1
    BAD_MAGIC = 2
    BAD_ARGUMENT = 3
    UNKNOWN_COMMAND = 4
    NOT_ZEROED = 5
    MOVING = 6


class JointMode(enum.IntEnum):
    DISABLED = 0
    ENABLED = 1
    FAULT = 2
    ESTOP = 3


class ErrorCode(enum.IntEnum):
    NONE = 0
    LIMIT = 1
    WATCHDOG = 2
    ESTOP = 3
    NOT_ZEROED = 4
    OVERCURRENT = 5
    ENCODER = 6
    OVERTEMP = 7
    INTERNAL = 8


def error_name(code: int) -> str:
    try:
        return ErrorCode(code).name
    except ValueError:
        return f"UNKNOWN_{code}"


class HostState(enum.IntEnum):
    DISABLED = 0
    ENABLED = 1
    FAULT = 2
    ESTOP = 3
    CLOSED = 4


class ProtocolError(ValueError):
    """A frame that is not a valid MRJ-style frame (unknown ID, wrong length, undecodable)."""


# Frame contents ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Estop:
    counter: int = 0
    source: int = 0
    remote: bool = False   # a remote (RTR) frame on the E-STOP ID: an E-STOP all the same


@dataclass(frozen=True)
class Heartbeat:
    counter: int
    host_state: int


@dataclass(frozen=True)
class Command:
    joint: int
    code: int
    seq: int
    magic: int = 0
    arg: int = 0


@dataclass(frozen=True)
class Setpoint:
    joint: int
    offset_mdeg: int
    speed_limit_deg_s: float
    seq: int
    first: bool = False


@dataclass(frozen=True)
class Feedback:
    joint: int
    position_mdeg: int
    velocity_deg_s: float
    enabled: bool
    zeroed: bool
    limit: bool
    watchdog: bool
    estop: bool
    fault: bool
    error: int
    seq: int = 0           # Sp_Seq of the last set-point the joint applied (data age, one master)


@dataclass(frozen=True)
class Ack:
    joint: int
    cmd: int
    seq: int
    result: int
    mode: int
    error: int
    arg: int = 0


Frame = Estop | Heartbeat | Command | Setpoint | Feedback | Ack


def default_dbc_path() -> Path:
    from ..config_paths import config_dir

    return config_dir() / "mrj_style.dbc"


class MrjCodec:
    """Encode/decode MRJ-style frames with cantools. One instance per thread is not required:
    cantools messages are stateless for encode/decode."""

    def __init__(self, dbc_path: str | Path | None = None):
        self.dbc_path = Path(dbc_path) if dbc_path is not None else default_dbc_path()
        self.db = cantools.database.load_file(str(self.dbc_path))
        self._by_id = {}
        names = {ESTOP_ID: "ESTOP", HEARTBEAT_ID: "HOST_HEARTBEAT"}
        for n in JOINTS:
            names[COMMAND_BASE_ID + n] = f"COMMAND_J{n}"
            names[SETPOINT_BASE_ID + n] = f"SETPOINT_J{n}"
            names[FEEDBACK_BASE_ID + n] = f"FEEDBACK_J{n}"
            names[ACK_BASE_ID + n] = f"ACK_J{n}"
        for frame_id, name in names.items():
            try:
                msg = self.db.get_message_by_frame_id(frame_id)
            except KeyError:
                raise ValueError(f"{self.dbc_path}: no message with ID 0x{frame_id:03X} ({name})") from None
            if msg.is_extended_frame or msg.length != FRAME_DLC:
                raise ValueError(f"{self.dbc_path}: 0x{frame_id:03X} must be a standard 8-byte frame")
            self._by_id[frame_id] = msg
        self._check_fixed_layout()

    def _check_fixed_layout(self) -> None:
        # Other tools rely on set-point bytes 0-3 = int32 LE offset in 0.001 deg; refuse a DBC that moved it.
        for n in JOINTS:
            sig = self._by_id[SETPOINT_BASE_ID + n].get_signal_by_name("Sp_Offset")
            if (sig.start, sig.length, sig.byte_order, sig.is_signed, sig.scale, sig.offset) != (
                    0, 32, "little_endian", True, 1, 0):
                raise ValueError(f"{self.dbc_path}: SETPOINT_J{n}.Sp_Offset must be bytes 0-3, int32 "
                                 "little-endian, 1 count = 0.001 deg")

    @property
    def known_ids(self) -> frozenset:
        return frozenset(self._by_id)

    # Encoding ----------------------------------------------------------------------------------
    def _message(self, frame_id: int, data: dict) -> can.Message:
        payload = self._by_id[frame_id].encode(data)
        return can.Message(arbitration_id=frame_id, data=payload, is_extended_id=False)

    def encode(self, frame: Frame) -> can.Message:
        if isinstance(frame, Setpoint):
            return self._message(SETPOINT_BASE_ID + _joint(frame.joint), {
                "Sp_Offset": int(frame.offset_mdeg), "Sp_SpeedLimit": float(frame.speed_limit_deg_s),
                "Sp_Seq": int(frame.seq) & 0xFF, "Sp_First": int(bool(frame.first))})
        if isinstance(frame, Feedback):
            return self._message(FEEDBACK_BASE_ID + _joint(frame.joint), {
                "Fb_Position": int(frame.position_mdeg), "Fb_Velocity": float(frame.velocity_deg_s),
                "Fb_Enabled": int(frame.enabled), "Fb_Zeroed": int(frame.zeroed), "Fb_Limit": int(frame.limit),
                "Fb_Watchdog": int(frame.watchdog), "Fb_Estop": int(frame.estop), "Fb_Fault": int(frame.fault),
                "Fb_Error": int(frame.error), "Fb_Seq": int(frame.seq) & 0xFF})
        if isinstance(frame, Command):
            return self._message(COMMAND_BASE_ID + _joint(frame.joint), {
                "Cmd_Code": int(frame.code), "Cmd_Seq": int(frame.seq) & 0xFF, "Cmd_Magic": int(frame.magic),
                "Cmd_Arg": int(frame.arg)})
        if isinstance(frame, Ack):
            return self._message(ACK_BASE_ID + _joint(frame.joint), {
                "Ack_Cmd": int(frame.cmd), "Ack_Seq": int(frame.seq) & 0xFF, "Ack_Result": int(frame.result),
                "Ack_Mode": int(frame.mode), "Ack_Error": int(frame.error), "Ack_Arg": int(frame.arg)})
        if isinstance(frame, Heartbeat):
            return self._message(HEARTBEAT_ID, {"Hb_Counter": int(frame.counter) & 0xFFFF,
                                                "Hb_HostState": int(frame.host_state)})
        if isinstance(frame, Estop):
            return self._message(ESTOP_ID, {"Estop_Counter": int(frame.counter) & 0xFF,
                                            "Estop_Source": int(frame.source)})
        raise TypeError(f"not an MRJ-style frame: {frame!r}")

    # Decoding ----------------------------------------------------------------------------------
    def decode(self, msg: can.Message) -> Frame:
        """Decode one received frame; raise ProtocolError for anything that is not a valid frame."""
        if msg.is_error_frame:
            raise ProtocolError("error frame")
        if msg.is_remote_frame and msg.arbitration_id == ESTOP_ID and not msg.is_extended_id:
            return Estop(0, 0, remote=True)      # any frame on the E-STOP ID is an E-STOP
        if msg.is_remote_frame:
            raise ProtocolError(f"remote frame on 0x{msg.arbitration_id:X}")
        if msg.is_extended_id:
            raise ProtocolError(f"extended ID 0x{msg.arbitration_id:X}")
        if getattr(msg, "is_fd", False):
            raise ProtocolError("CAN FD frame")
        frame_id = msg.arbitration_id
        spec = self._by_id.get(frame_id)
        if spec is None:
            raise ProtocolError(f"unknown ID 0x{frame_id:03X}")
        data = bytes(msg.data)
        if frame_id == ESTOP_ID:
            # Any frame on the E-STOP ID means E-STOP, whatever its length: fail towards safety.
            data = (data + bytes(FRAME_DLC))[:FRAME_DLC]
        elif msg.dlc != FRAME_DLC or len(data) != FRAME_DLC:
            raise ProtocolError(f"0x{frame_id:03X}: DLC {msg.dlc}, expected {FRAME_DLC}")
        try:
            s = spec.decode(data, decode_choices=False)
        except Exception as exc:
            raise ProtocolError(f"0x{frame_id:03X}: {exc}") from exc
        joint = frame_id & 0x07F  # n in 0x100+n, 0x200+n, 0x280+n, 0x300+n
        if frame_id == ESTOP_ID:
            return Estop(s["Estop_Counter"], s["Estop_Source"])
        if frame_id == HEARTBEAT_ID:
            return Heartbeat(s["Hb_Counter"], s["Hb_HostState"])
        if frame_id - joint == SETPOINT_BASE_ID:
            return Setpoint(joint, s["Sp_Offset"], s["Sp_SpeedLimit"], s["Sp_Seq"], bool(s["Sp_First"]))
        if frame_id - joint == COMMAND_BASE_ID:
            return Command(joint, s["Cmd_Code"], s["Cmd_Seq"], s["Cmd_Magic"], s["Cmd_Arg"])
        if frame_id - joint == ACK_BASE_ID:
            return Ack(joint, s["Ack_Cmd"], s["Ack_Seq"], s["Ack_Result"], s["Ack_Mode"], s["Ack_Error"],
                       s["Ack_Arg"])
        return Feedback(joint, s["Fb_Position"], s["Fb_Velocity"], bool(s["Fb_Enabled"]), bool(s["Fb_Zeroed"]),
                        bool(s["Fb_Limit"]), bool(s["Fb_Watchdog"]), bool(s["Fb_Estop"]), bool(s["Fb_Fault"]),
                        s["Fb_Error"], s["Fb_Seq"])


def _joint(n: int) -> int:
    n = int(n)
    if n not in JOINTS:
        raise ValueError(f"joint number must be 1..{N_JOINTS}, got {n}")
    return n


# Bus load ----------------------------------------------------------------------------------------
def frame_bits(dlc: int = FRAME_DLC, worst_case_stuffing: bool = False) -> int:
    """Bits a classic CAN 2.0A data frame occupies on the wire, interframe space included.

    47 overhead bits + 8 per data byte; bit stuffing adds at most one bit per 4 after the first
    of the 34 + 8*dlc stuffable bits.
    """
    bits = 47 + 8 * dlc
    if worst_case_stuffing:
        bits += (34 + 8 * dlc - 1) // 4
    return bits


def stream_bus_load(rate_hz: float, heartbeat_hz: float = 50.0, bitrate: int = 1_000_000,
                    worst_case_stuffing: bool = False) -> float:
    """Fraction of the bus a 7-joint stream takes: a set-point and a feedback per joint per cycle,
    plus heartbeats."""
    frames_per_s = 2 * N_JOINTS * rate_hz + heartbeat_hz
    return frames_per_s * frame_bits(FRAME_DLC, worst_case_stuffing) / float(bitrate)
